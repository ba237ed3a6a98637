//! `balloon sweep` on small grids: the CSV, the heat maps, diverged rows.

use crate::common::scratch;
use std::process::Command;

fn sweep(dir: &std::path::Path, extra: &[&str]) -> (std::process::Output, Vec<Vec<String>>) {
    let mut args = vec![
        "sweep",
        "--scene",
        "config/fig5-g5.toml",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend(extra);
    let out = Command::new(env!("CARGO_BIN_EXE_balloon"))
        .args(&args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let rows = std::fs::read_to_string(dir.join("sweep.csv"))
        .map(|t| t.lines().map(|l| l.split(',').map(String::from).collect()).collect())
        .unwrap_or_default();
    (out, rows)
}

#[test]
fn sweep_grid_matches_single_runs() {
    let dir = scratch("sweep-small");
    let (out, rows) = sweep(&dir, &["--kp", "1:2:1", "--kd", "8:9:1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(
        rows[0].join(","),
        "kind,kp,kd,steady_max_error,steady_max_error_pct,stable,diverged"
    );
    assert_eq!(rows.len(), 1 + 2 * 2 * 2);
    // (pd, 2, 8) is Table 1's G = 5 scene: the same number as `simulate` gives.
    let pd = rows
        .iter()
        .find(|r| r[0] == "pd" && r[1] == "2" && r[2] == "8")
        .unwrap();
    let pct: f64 = pd[4].parse().unwrap();
    assert!((pct - 45.4552).abs() < 0.003, "{pct}");
    assert_eq!((pd[5].as_str(), pd[6].as_str()), ("true", "false"));
    let ilc = rows
        .iter()
        .find(|r| r[0] == "ilc-pd" && r[1] == "2" && r[2] == "8")
        .unwrap();
    let pct: f64 = ilc[4].parse().unwrap();
    assert!((pct - 0.011493).abs() < 0.0005, "{pct}");
    for png in ["sweep-pd.png", "sweep-ilc-pd.png"] {
        assert_eq!(&std::fs::read(dir.join(png)).unwrap()[..4], b"\x89PNG");
    }
}

#[test]
fn diverged_runs_are_rows_not_crashes() {
    let dir = scratch("sweep-diverged");
    // A tick of 2 (40 % of the natural period) with Kp = 20 makes the sampled loop blow up.
    let (out, rows) = sweep(&dir, &["--kp", "20", "--kd", "0:20:10", "--set", "run.tick=2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(rows.len(), 1 + 6);
    for r in &rows[1..] {
        assert_eq!(r[6], "true", "{r:?}");
        assert_eq!((r[3].as_str(), r[4].as_str(), r[5].as_str()), ("", "", "false"));
    }
}

#[test]
fn bad_sweep_arguments_exit_2() {
    let dir = scratch("sweep-bad");
    for args in [
        vec!["--kp", "3:1:1"],
        vec!["--kd", "0:20:0"],
        vec!["--kp=-1:2:1"],
        vec!["--kp", "a:b:c"],
        vec!["--kinds", "pid"],
        vec!["--kinds", "ilc-pd", "--set", "run.tick=0.03"],
        vec!["--jobs", "0"],
    ] {
        let (out, _) = sweep(&dir, &args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(!dir.join("sweep.csv").exists());
    }
}
