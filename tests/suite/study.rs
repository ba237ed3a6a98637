//! `balloon study`: numbering, shards merged back to the unsharded study,
//! resume after a kill, merge's refusals, the Slurm script run by hand, bad
//! input, and the sweep as a study.

use crate::common::bins::{balloon, ok};
use crate::common::scratch;
use std::path::Path;
use std::process::{Command, Output};

const SCENE: &str = "config/fig5-g5.toml";

/// A one-line error and exit 2.
fn refused(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).trim_end().to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    err
}

fn study(grid: &[&str], extra: &[&str], out: &Path) -> Output {
    let mut args = vec!["study", "--scene", SCENE];
    for g in grid {
        args.extend(["--grid", g]);
    }
    args.extend(extra);
    args.extend(["--out", out.to_str().unwrap()]);
    balloon(&args)
}

/// The rows of `results.csv` with `wall_seconds` (which no two runs share)
/// taken out; `keys` is the number of grid keys.
fn rows(dir: &Path, keys: usize) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    text.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.splitn(keys + 8, ',').collect();
            f.remove(keys + 6);
            f.join(",")
        })
        .collect()
}

fn fingerprint(dir: &Path) -> String {
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("study.json")).unwrap()).unwrap();
    json["fingerprint"].as_str().unwrap().to_string()
}

const GRID: [&str; 4] = [
    "control.kind=pd,ilc-pd",
    "run.tick=0.05,0.1",
    "control.kp=1:3:1",
    "control.kd=6:8:1",
];

#[test]
fn a_study_row_is_the_run_simulate_makes_of_its_point() {
    let dir = scratch("study-point");
    ok(&study(
        &["control.kind=pd,ilc-pd", "control.kp=2", "control.kd=7,8"],
        &[],
        &dir,
    ));
    let rows = rows(&dir, 3);
    assert_eq!(
        rows[0],
        "run,control.kind,control.kp,control.kd,steady_max_error,steady_max_error_pct,stable,diverged,ticks,error"
    );
    // Run 3 = (ilc-pd, 2, 8): the last key varies fastest.
    let f: Vec<&str> = rows[4].split(',').collect();
    assert_eq!(&f[..4], ["3", "ilc-pd", "2", "8"]);
    // Table 1 (G = 5, ILC-PD): 0.0115 % of A, as `simulate` measures it
    // with its own tracking (the recorder's, not the study's observer).
    let sim = scratch("study-point-simulate");
    ok(&balloon(&[
        "simulate",
        "--scene",
        SCENE,
        "--set",
        "control.kind=ilc-pd",
        "--set",
        "control.kp=2",
        "--set",
        "control.kd=8",
        "--out",
        sim.to_str().unwrap(),
    ]));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sim.join("summary.json")).unwrap()).unwrap();
    let e: f64 = f[4].parse().unwrap();
    let expected = summary["steady_max_error"].as_f64().unwrap();
    assert!((e - expected).abs() <= 1e-12 * expected, "{e} vs simulate's {expected}");
    let pct: f64 = f[5].parse().unwrap();
    assert!((pct - 0.011493).abs() < 0.0005, "{pct}");
    assert_eq!(&f[6..9], ["true", "false", &summary["ticks"].to_string()]);
    assert_eq!(f[9], "");
    assert_eq!(&std::fs::read(dir.join("study.png")).unwrap()[..4], b"\x89PNG");
}

#[test]
fn shards_merged_in_any_order_are_the_unsharded_study() {
    let root = scratch("study-shards");
    let whole = root.join("whole");
    ok(&study(&GRID, &[], &whole));
    let shard = |k: u64| root.join(format!("shard-{k}"));
    for k in 1..=4 {
        let out = ok(&study(&GRID, &["--shard", &format!("{k}/4")], &shard(k)));
        // 36 runs over 4 shards: 9 each, K-1, K-1+4, ...
        assert!(
            out.contains(&format!("shard {k}/4 of study")) && out.contains(": 9 runs"),
            "{out}"
        );
        let own = rows(&shard(k), 4);
        assert_eq!(own.len(), 1 + 9);
        for (j, r) in own[1..].iter().enumerate() {
            assert!(r.starts_with(&format!("{},", k - 1 + 4 * j as u64)), "{r}");
        }
    }
    let merged = root.join("merged");
    let dirs: Vec<String> = [3, 1, 4, 2].iter().map(|&k| shard(k).display().to_string()).collect();
    let mut args = vec!["study", "merge"];
    args.extend(dirs.iter().map(String::as_str));
    args.extend(["--out", merged.to_str().unwrap()]);
    let out = ok(&balloon(&args));
    assert!(out.contains("merged 4 shards") && out.contains("36 runs"), "{out}");
    assert_eq!(rows(&merged, 4), rows(&whole, 4));
    assert_eq!(rows(&whole, 4).len(), 1 + 36);
    assert_eq!(fingerprint(&merged), fingerprint(&whole));
    // Two kinds × two ticks: four small multiples on one page.
    assert_eq!(&std::fs::read(merged.join("study.png")).unwrap()[..4], b"\x89PNG");

    // Merge refuses, naming what is wrong.
    let merge = |dirs: &[&Path]| {
        let mut args: Vec<String> = vec!["study".into(), "merge".into()];
        args.extend(dirs.iter().map(|d| d.display().to_string()));
        args.extend(["--out".into(), root.join("refused").display().to_string()]);
        balloon(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let (s1, s2, s3, s4) = (shard(1), shard(2), shard(3), shard(4));
    let e = refused(&merge(&[&s1, &s2, &s4]));
    assert!(e.contains("missing shard 3/4"), "{e}");
    let e = refused(&merge(&[&s1, &s2, &s2, &s3, &s4]));
    assert!(e.contains("shard 2/4 is given twice"), "{e}");
    let other = root.join("other-1");
    ok(&study(&GRID, &["--shard", "1/4", "--set", "passive.g=4"], &other));
    let e = refused(&merge(&[&other, &s2, &s3, &s4]));
    assert!(
        e.contains("two different studies") && e.contains(&fingerprint(&other)),
        "{e}"
    );
    let e = refused(&merge(&[&whole, &s2]));
    assert!(e.contains("split two ways"), "{e}");
    // A shard cut short (as a kill leaves it) is incomplete.
    let text = std::fs::read_to_string(s3.join("results.csv")).unwrap();
    let cut: Vec<&str> = text.lines().take(6).collect();
    std::fs::write(s3.join("results.csv"), cut.join("\n") + "\n").unwrap();
    let e = refused(&merge(&[&s1, &s2, &s3, &s4]));
    assert!(e.contains("shard 3/4") && e.contains("incomplete: 5 of 9 runs"), "{e}");
    assert!(!root.join("refused").join("results.csv").exists());
    let e = refused(&balloon(&[
        "study",
        "merge",
        whole.to_str().unwrap(),
        "--out",
        whole.to_str().unwrap(),
    ]));
    assert!(e.contains("is one of the shards"), "{e}");
}

#[test]
fn a_killed_study_resumes_after_its_last_whole_row() {
    let root = scratch("study-resume");
    let grid = ["control.kind=ilc-pd", "control.kp=1:3:1", "control.kd=6:9:1"];
    let whole = root.join("whole");
    ok(&study(&grid, &[], &whole));
    // What a kill leaves: five whole rows and one cut off mid-write.
    let killed = root.join("killed");
    ok(&study(&grid, &[], &killed));
    let text = std::fs::read_to_string(killed.join("results.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let left = format!("{}\n{}", lines[..6].join("\n"), &lines[6][..lines[6].len() / 2]);
    std::fs::write(killed.join("results.csv"), &left).unwrap();
    // Without --resume the rows are not replaced.
    let e = refused(&study(&grid, &[], &killed));
    assert!(e.contains("--resume"), "{e}");
    assert_eq!(std::fs::read_to_string(killed.join("results.csv")).unwrap(), left);
    // Another study is not resumed into this one.
    let e = refused(&study(
        &["control.kind=ilc-pd", "control.kp=1:3:1", "control.kd=6:8:1"],
        &["--resume"],
        &killed,
    ));
    assert!(e.contains("nothing to resume"), "{e}");
    let out = ok(&study(&grid, &["--resume"], &killed));
    assert!(out.contains("12 runs (5 resumed"), "{out}");
    assert!(out.contains("7 run in"), "{out}");
    assert_eq!(rows(&killed, 3), rows(&whole, 3));
    // Resuming a complete study runs nothing.
    let out = ok(&study(&grid, &["--resume"], &killed));
    assert!(out.contains("(12 resumed") && out.contains("; 0 run in"), "{out}");
    assert_eq!(rows(&killed, 3), rows(&whole, 3));
}

#[test]
fn the_slurm_script_run_task_by_task_is_the_study() {
    let root = scratch("study-sbatch");
    let dir = root.join("array");
    let grid = ["control.kind=pd,ilc-pd", "control.kp=1,2", "control.kd=7:9:1"];
    let out = ok(&study(
        &grid,
        &[
            "--slurm",
            "--dry-run",
            "--tasks",
            "3",
            "--partition",
            "debug",
            "--time",
            "00:10:00",
        ],
        &dir,
    ));
    assert!(out.contains("study.sbatch"), "{out}");
    let script = std::fs::read_to_string(dir.join("study.sbatch")).unwrap();
    for line in [
        "#SBATCH --array=1-3",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --partition=debug",
        "#SBATCH --time=00:10:00",
        "--shard \"$SLURM_ARRAY_TASK_ID/3\"",
    ] {
        assert!(script.contains(line), "{line} not in\n{script}");
    }
    assert!(
        script.contains(&format!("#SBATCH --output={}/logs/shard-%a.log", dir.display())),
        "{script}"
    );
    // Each task as Slurm would start it, then the merge.
    for k in 1..=3 {
        let status = Command::new("bash")
            .arg(dir.join("study.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .env("SLURM_CPUS_PER_TASK", "1")
            .current_dir("/")
            .output()
            .unwrap();
        ok(&status);
    }
    let shards: Vec<String> = (1..=3)
        .map(|k| dir.join("shards").join(k.to_string()).display().to_string())
        .collect();
    let mut args = vec!["study", "merge"];
    args.extend(shards.iter().map(String::as_str));
    args.extend(["--out", dir.to_str().unwrap()]);
    ok(&balloon(&args));
    let whole = root.join("whole");
    ok(&study(&grid, &[], &whole));
    assert_eq!(rows(&dir, 3), rows(&whole, 3));
    assert_eq!(fingerprint(&dir), fingerprint(&whole));
}

#[test]
fn bad_study_input_exits_2_naming_it() {
    let dir = scratch("study-bad");
    for (grid, extra, says) in [
        (
            vec!["control.kpp=1,2"],
            vec![],
            "--grid control.kpp=1: `control.kpp`: unknown field",
        ),
        (vec!["nosuch.key=1"], vec![], "--grid nosuch.key=1"),
        (
            vec!["control.kp=3:1:1"],
            vec![],
            "--grid control.kp=3:1:1: the range is empty",
        ),
        (vec!["control.kp=,"], vec![], "the list is empty"),
        (
            vec!["control.kp=a,b"],
            vec![],
            "--grid control.kp=a: `control.kp`: invalid type",
        ),
        (
            vec!["control.kp=1:2:1"],
            vec!["--shard", "2"],
            "--shard 2: expected K/N",
        ),
        (vec!["control.kp=1:2:1"], vec!["--shard", "5/4"], "--shard 5/4"),
        (vec!["control.kp=1:2:1"], vec!["--shard", "0/4"], "--shard 0/4"),
        (vec!["control.kp=-1,1"], vec![], "control.kp = -1"),
        (
            // Runs 1, 2 and 3 are out of range: the first is named.
            vec!["control.kind=ilc-pd", "run.tick=0.05,0.03,0.07,0.09"],
            vec![],
            "run 1 (control.kind=ilc-pd, run.tick=0.03): run.tick = 0.03",
        ),
        (vec![], vec![], "at least one --grid"),
        (
            vec!["control.kp=1,2"],
            vec!["--slurm", "--tasks", "3", "--dry-run"],
            "--tasks = 3",
        ),
        (
            vec!["control.kp=1,2"],
            vec!["--slurm", "--time", "1h", "--dry-run"],
            "--time = 1h",
        ),
        (vec!["control.kp=1,2"], vec!["--jobs", "0"], "--jobs = 0"),
    ] {
        let out = study(&grid, &extra, &dir);
        let e = refused(&out);
        assert!(e.contains(says), "{grid:?} {extra:?}: {e}");
        assert!(!dir.join("results.csv").exists(), "{grid:?}");
    }
}

#[test]
fn the_sweep_is_a_study_over_kind_kp_kd() {
    let root = scratch("study-sweep");
    let sweep = root.join("sweep");
    ok(&balloon(&[
        "sweep",
        "--scene",
        SCENE,
        "--kp",
        "1:2:1",
        "--kd",
        "8:9:1",
        "--out",
        sweep.to_str().unwrap(),
    ]));
    let as_study = root.join("study");
    ok(&study(
        &["control.kind=pd,ilc-pd", "control.kp=1:2:1", "control.kd=8:9:1"],
        &[],
        &as_study,
    ));
    let sweep_rows: Vec<String> = std::fs::read_to_string(sweep.join("sweep.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(String::from)
        .collect();
    let study_rows = rows(&as_study, 3);
    assert_eq!(sweep_rows.len(), study_rows.len() - 1);
    for (s, r) in sweep_rows.iter().zip(&study_rows[1..]) {
        // kind,kp,kd,error,pct,stable,diverged against run,kind,kp,kd,error,pct,stable,diverged,...
        let r: Vec<&str> = r.split(',').collect();
        assert_eq!(s, &r[1..8].join(","));
    }
}

#[test]
fn slurm_without_sbatch_is_refused_in_one_line() {
    let dir = scratch("study-no-slurm");
    let out = Command::new(env!("CARGO_BIN_EXE_balloon"))
        .args([
            "study",
            "--scene",
            SCENE,
            "--grid",
            "control.kp=1,2",
            "--slurm",
            "--tasks",
            "2",
        ])
        .args(["--out", dir.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    let e = refused(&out);
    assert!(
        e.contains("cannot run sbatch") && e.contains("scripts/slurm-localhost"),
        "{e}"
    );
    // The script is there to submit by hand once Slurm is.
    assert!(dir.join("study.sbatch").exists());
}

/// A short PD run of the mock rig with sensor noise, λ1' estimated.
const NOISY: [&str; 12] = [
    "--set",
    "plant.driver=\"mock-rig\"",
    "--set",
    "plant.noise=1e-4",
    "--set",
    "control.derivative=\"estimated\"",
    "--set",
    "run.tick=0.05",
    "--set",
    "run.duration=500",
    "--set",
    "metrics.steady_periods=[5, 10]",
];

/// NumPy's linear quantile of ascending `v`, written out here as the
/// check of the study's own.
fn numpy_quantile(v: &[f64], q: f64) -> f64 {
    let h = (v.len() - 1) as f64 * q;
    let (i, frac) = (h.floor() as usize, h - h.floor());
    if frac == 0.0 {
        v[i]
    } else {
        v[i] * (1.0 - frac) + v[i + 1] * frac
    }
}

#[test]
fn the_spread_over_seeds_is_the_statistics_of_the_rows_and_merges_alike() {
    use crate::common::bins::Csv;
    let root = scratch("study-spread");
    let grid = ["control.kp=1,2", "plant.seed=1:5:1"];
    let mut args = NOISY.to_vec();
    args.extend(["--over", "plant.seed"]);
    let whole = root.join("whole");
    let out = ok(&study(&grid, &args, &whole));
    assert!(out.contains("spread over plant.seed (2 points)"), "{out}");
    let results = Csv::read(&whole.join("results.csv"));
    let (kp, pct) = (results.column("control.kp"), results.column("steady_max_error_pct"));
    let spread = Csv::read(&whole.join("spread.csv"));
    assert_eq!(
        spread.header,
        [
            "control.kp",
            "runs",
            "diverged",
            "best_pct",
            "p10_pct",
            "median_pct",
            "p90_pct",
            "worst_pct"
        ]
    );
    assert_eq!(spread.rows.len(), 2);
    for (row, gain) in spread.rows.iter().zip([1.0, 2.0]) {
        let mut seeds: Vec<f64> = kp
            .iter()
            .zip(&pct)
            .filter(|(k, _)| **k == gain)
            .map(|(_, p)| *p)
            .collect();
        seeds.sort_by(f64::total_cmp);
        assert_eq!(seeds.len(), 5);
        // The seeds' errors differ: the noise reached each run.
        assert!(seeds.windows(2).all(|w| w[0] < w[1]), "{seeds:?}");
        let field = |i: usize| row[i].parse::<f64>().unwrap();
        assert_eq!((field(0), &row[1][..], &row[2][..]), (gain, "5", "0"));
        for (i, q) in [(3, 0.0), (4, 0.1), (5, 0.5), (6, 0.9), (7, 1.0)] {
            let want = numpy_quantile(&seeds, q);
            assert!(
                (field(i) - want).abs() <= 1e-12 * want,
                "kp {gain} q {q}: {} vs {want}",
                field(i)
            );
        }
    }
    assert_eq!(&std::fs::read(whole.join("spread.png")).unwrap()[..4], b"\x89PNG");
    // Two shards merged: the same statistics, byte for byte.
    let shard = |k: u64| root.join(format!("shard-{k}"));
    for k in 1..=2 {
        let mut sharded = args.clone();
        let part = format!("{k}/2");
        sharded.extend(["--shard", &part]);
        ok(&study(&grid, &sharded, &shard(k)));
    }
    let merged = root.join("merged");
    ok(&balloon(&[
        "study",
        "merge",
        shard(2).to_str().unwrap(),
        shard(1).to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]));
    assert_eq!(
        std::fs::read(merged.join("spread.csv")).unwrap(),
        std::fs::read(whole.join("spread.csv")).unwrap()
    );
    // A shard without --over is of another study.
    ok(&study(&grid, &[&NOISY[..], &["--shard", "2/2"]].concat(), &shard(3)));
    let e = refused(&balloon(&[
        "study",
        "merge",
        shard(1).to_str().unwrap(),
        shard(3).to_str().unwrap(),
        "--out",
        root.join("mixed").to_str().unwrap(),
    ]));
    assert!(e.contains("shards of two different studies"), "{e}");
    let e = refused(&study(
        &["control.kp=1,2"],
        &["--over", "plant.seed"],
        &root.join("bad"),
    ));
    assert!(e.contains("--over plant.seed: not a key of the grid"), "{e}");
}
