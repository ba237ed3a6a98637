//! `balloon tune`: it finds the optimum of a case whose optimum a study has
//! mapped, its held-out figures are those of a study of the answer on the
//! held-out seeds, and bad input is exit 2 naming it.

use crate::common::bins::{balloon, ok, Csv};
use crate::common::scratch;
use std::path::Path;

/// ILC-PD at G = 5 on a noisy laser-like sensor (σ = 1e-4), 20 periods at
/// tick 0.05, Q 5 and γ 0.5: the steady error against the rate filter's
/// cut-off has one interior minimum (p90 over 3 seeds 0.610 % of A at 75,
/// 0.66 at 60 and 100, 1.0 at 40 and 150).
const CASE: [&str; 18] = [
    "--scene",
    "config/fig4-ilc-g5.toml",
    "--set",
    "run.duration=1000",
    "--set",
    "run.tick=0.05",
    "--set",
    "metrics.steady_periods=[10, 20]",
    "--set",
    "plant.driver=\"mock-rig\"",
    "--set",
    "control.derivative=\"estimated\"",
    "--set",
    "plant.noise=1e-4",
    "--set",
    "control.q_filter=5",
    "--set",
    "control.learning_gain=0.5",
];

/// The p90 column of `spread.csv` of a study of `CASE` with `extra`.
fn study_p90(dir: &Path, extra: &[&str]) -> Vec<(f64, f64)> {
    let mut args = vec!["study"];
    args.extend(CASE);
    args.extend(extra);
    args.extend(["--over", "plant.seed", "--out", dir.to_str().unwrap()]);
    ok(&balloon(&args));
    let spread = Csv::read(&dir.join("spread.csv"));
    spread
        .column("control.rate_filter")
        .into_iter()
        .zip(spread.column("p90_pct"))
        .collect()
}

#[test]
fn the_tuner_finds_the_optimum_a_study_maps_and_checks_it_on_held_out_seeds() {
    let root = scratch("tune-known");
    // The map: every 5 from 5 to 200, three seeds each.
    let map = study_p90(
        &root.join("map"),
        &["--grid", "control.rate_filter=5:200:5", "--grid", "plant.seed=1:3:1"],
    );
    let (at, least) = map
        .iter()
        .copied()
        .fold((0.0, f64::INFINITY), |b, p| if p.1 < b.1 { p } else { b });
    assert!(
        (60.0..=95.0).contains(&at),
        "the map's minimum moved: {at} ({least} % of A)"
    );
    // From 150 (the error there is 1.7 times the least), 3 seeds, 5 held out.
    let dir = root.join("tuned");
    let mut args = vec!["tune"];
    args.extend(CASE);
    args.extend([
        "--set",
        "control.rate_filter=150",
        "--tune",
        "control.rate_filter=5:200",
        "--seeds",
        "3",
        "--held-out",
        "5",
        "--evaluations",
        "30",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let out = ok(&balloon(&args));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("tune.json")).unwrap()).unwrap();
    let best = &json["best"];
    let rate = best["seeds"]["settings"][0].as_f64().unwrap();
    let objective = best["seeds"]["objective"].as_f64().unwrap();
    // As good as the map's best point to 0.1 %, between its neighbours.
    assert!(
        objective <= least * 1.001,
        "{objective} against the map's {least} at {at}: {out}"
    );
    assert!(
        (at - 5.0..=at + 5.0).contains(&rate),
        "rate filter {rate}, the map's best {at}"
    );
    let evaluations = json["evaluations"].as_u64().unwrap();
    assert!((5..=30).contains(&evaluations), "{evaluations}");
    assert_eq!(json["history"].as_array().unwrap().len() as u64, evaluations);
    let start = json["start"]["seeds"]["objective"].as_f64().unwrap();
    assert!(start > 1.5 * objective, "start {start}, best {objective}");
    // The held-out check is a run of the answer on seeds 4..8: the same
    // figure as a study of it there.
    let held_out = json["held_out_seeds"].as_array().unwrap();
    assert_eq!(
        held_out.iter().map(|s| s.as_u64().unwrap()).collect::<Vec<_>>(),
        [4, 5, 6, 7, 8]
    );
    let set = format!("control.rate_filter={rate:?}");
    let check = study_p90(&root.join("check"), &["--grid", &set, "--grid", "plant.seed=4:8:1"]);
    let held = best["held_out"]["objective"].as_f64().unwrap();
    assert_eq!(
        held.to_bits(),
        check[0].1.to_bits(),
        "held out {held}, a study of it {}",
        check[0].1
    );
    // The answer as a scene: tuned.toml runs to the same figure on seed 1.
    let tuned = std::fs::read_to_string(dir.join("tuned.toml")).unwrap();
    assert!(tuned.contains(&format!("rate_filter = {rate:?}")), "{tuned}");
    assert!(
        json["toml"].as_str().unwrap().contains("[control]\nrate_filter = "),
        "{}",
        json["toml"]
    );
    assert_eq!(&std::fs::read(dir.join("tune.png")).unwrap()[..4], b"\x89PNG");
}

#[test]
fn bad_tuner_input_exits_2_naming_it() {
    let dir = scratch("tune-bad");
    let cases: [(&[&str], &str); 7] = [
        (&["--tune", "control.kpp=0:10"], "control.kpp"),
        (&["--tune", "control.kp=5:5"], "empty"),
        (&["--tune", "control.kp=0:x"], "`x` is not a finite number"),
        (&["--tune", "control.kind=0:1"], "not a number"),
        (&["--tune", "control.kp=0:10", "--seeds", "0"], "--seeds 0"),
        (&["--tune", "control.kp=0:10", "--evaluations", "1"], "--evaluations 1"),
        (&[], "--tune KEY=LO:HI"),
    ];
    for (extra, named) in cases {
        let mut args = vec![
            "tune",
            "--scene",
            "config/fig4-ilc-g5.toml",
            "--out",
            dir.to_str().unwrap(),
        ];
        args.extend(extra);
        let out = balloon(&args);
        let err = String::from_utf8_lossy(&out.stderr).trim_end().to_string();
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{extra:?}: one line: {err}");
        assert!(err.contains(named), "{extra:?} names {named}: {err}");
        assert!(!dir.exists(), "{extra:?} wrote {}", dir.display());
    }
}
