//! `balloon tradeoff` regenerates its tables, and they say what they should:
//! tighter settings are more accurate, every Table 1 loop has both limits.

use crate::common::scratch;
use std::process::Command;

fn rows(path: &std::path::Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

#[test]
fn tradeoff_tables_are_complete_and_ordered() {
    let dir = scratch("tradeoff");
    let out = Command::new(env!("CARGO_BIN_EXE_balloon"))
        .args(["tradeoff", "--out", dir.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("### Work-precision"));
    for f in ["work-precision.png", "tradeoffs.md"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let wp = rows(&dir.join("work-precision.csv"));
    let num = |r: &Vec<String>, i: usize| r[i].parse::<f64>().unwrap();
    let dopri: Vec<&Vec<String>> = wp.iter().filter(|r| r[0] == "dopri5").collect();
    assert_eq!(dopri.len(), 5);
    for pair in dopri.windows(2) {
        assert!(
            num(pair[1], 2) < num(pair[0], 2),
            "a tighter rtol is more accurate: {pair:?}"
        );
        assert!(num(pair[1], 3) > num(pair[0], 3), "and costs more");
    }
    for r in &dopri {
        assert!(
            num(r, 2) < 100.0 * num(r, 1),
            "global error within 100·rtol over 20 periods: {r:?}"
        );
    }
    let rk4: Vec<&Vec<String>> = wp.iter().filter(|r| r[0] == "rk4").collect();
    assert_eq!(rk4.len(), 6);
    for pair in rk4.windows(2).take(3) {
        assert!(
            num(pair[1], 5) < num(pair[0], 5) / 10.0,
            "energy drift shrinks with the tick: {pair:?}"
        );
    }
    let cl = rows(&dir.join("closed-loop.csv"));
    assert_eq!(cl.len(), 3 * 2 * 2 * 7);
    // At tick 0.01 the table reproduces the controller issue's figures.
    let at = |g: &str, kind: &str| {
        let r = cl
            .iter()
            .find(|r| r[0] == g && r[1] == kind && r[2] == "measured" && r[3] == "0.01")
            .unwrap();
        r[4].parse::<f64>().unwrap()
    };
    assert!((at("5", "pd") - 45.4552).abs() < 0.003 && (at("5", "ilc-pd") - 0.011493).abs() < 0.0005);
    let st = rows(&dir.join("stability.csv"));
    assert_eq!(st.len(), 6);
    assert!(st.iter().all(|r| !r[4].is_empty() && !r[5].is_empty()), "{st:?}");
}
