//! The adaptive integrator agrees with an independent peer: SciPy's
//! solve_ivp (DOP853) on the same scene and tolerances, the equation written
//! again in Python (`benches/scipy_peer.py`; `.ci/run` installs SciPy). The
//! script also prints the time ratio; timings are not asserted here.

use crate::common::scratch;
use std::process::Command;

#[test]
fn dopri5_agrees_with_scipy_dop853() {
    for (rtol, atol) in [("1e-8", "1e-10"), ("1e-10", "1e-12")] {
        let dir = scratch(&format!("peer-{rtol}"));
        let sim = Command::new(env!("CARGO_BIN_EXE_balloon"))
            .args([
                "simulate",
                "--scene",
                "config/fig2-g8.toml",
                "--set",
                "run.integrator=dopri5",
            ])
            .args([
                "--set",
                &format!("run.rtol={rtol}"),
                "--set",
                &format!("run.atol={atol}"),
                "--set",
                "run.tick=50",
            ])
            .args(["--out", dir.to_str().unwrap()])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(sim.status.success());
        let peer = crate::common::python()
            .args(["benches/scipy_peer.py", dir.to_str().unwrap()])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("python3 runs");
        let report = String::from_utf8_lossy(&peer.stdout);
        eprintln!("rtol {rtol}: {report}");
        assert!(
            peer.status.success(),
            "{report} {}",
            String::from_utf8_lossy(&peer.stderr)
        );
        let v: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
        assert_eq!(v["agrees"], true);
        assert!(v["final_difference"].as_f64().unwrap() < 100.0 * rtol.parse::<f64>().unwrap() * 2.0);
    }
}
