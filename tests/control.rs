//! Closed loop: the Table 1 scenes' steady errors, the gain of learning, the
//! clamp, and the estimated derivative's convergence to the measured one.
//!
//! The expected values are this implementation's, converged in the tick: the
//! tolerances are about three times the change when the tick halves from 0.01
//! to 0.005 (README, "Reproduction"). Where they differ from the paper, the
//! README says why.

mod common;

use balloon::control::metrics::PeriodErrors;
use balloon::scene::Scene;
use balloon::simulate::observe;
use common::{scene, Keep};

/// The steady max error in % of A for a scene.
fn steady_pct(s: &Scene) -> f64 {
    let mut errors = PeriodErrors::new(s.load.period(), s.whole_periods());
    let report = observe(s, &mut errors).unwrap();
    assert!(report.outcome.error.is_none(), "{:?}", report.outcome.error);
    let [first, last] = s.steady_periods();
    100.0 * errors.steady_max(first, last).unwrap() / s.control.amplitude
}

#[test]
fn table1_pd_steady_errors() {
    for (file, expected, tolerance) in [
        ("fig3-pd-g3.toml", 10.5410, 0.002),
        ("fig3-pd-g5.toml", 45.4552, 0.003),
        ("fig3-pd-g7.toml", 21.4197, 0.001),
    ] {
        let pct = steady_pct(&scene(file, &[]));
        eprintln!("{file}: {pct:.5} % of A");
        assert!((pct - expected).abs() < tolerance, "{file}: {pct} % vs {expected} %");
    }
}

#[test]
fn table1_ilc_pd_steady_errors() {
    for (file, expected, tolerance) in [
        ("fig4-ilc-g3.toml", 8.0936, 0.002),
        ("fig4-ilc-g5.toml", 0.011493, 0.0005),
        ("fig4-ilc-g7.toml", 0.0005761, 0.00002),
    ] {
        let pct = steady_pct(&scene(file, &[]));
        eprintln!("{file}: {pct:.7} % of A");
        assert!((pct - expected).abs() < tolerance, "{file}: {pct} % vs {expected} %");
    }
}

#[test]
fn learning_lowers_the_error_by_two_orders_of_magnitude() {
    for g in [5, 7] {
        let pd = steady_pct(&scene(&format!("fig3-pd-g{g}.toml"), &[]));
        let ilc = steady_pct(&scene(&format!("fig4-ilc-g{g}.toml"), &[]));
        assert!(pd / ilc > 100.0, "G = {g}: PD {pd} %, ILC-PD {ilc} %");
    }
}

#[test]
fn pd_phase_of_ilc_pd_equals_pd() {
    // Before ilc_start the learned term is zero: the two runs coincide.
    let mut pd = Keep::default();
    let mut ilc = Keep::default();
    let short = ["run.duration=100", "metrics.steady_periods=[1, 2]"];
    observe(&scene("fig3-pd-g5.toml", &short), &mut pd).unwrap();
    observe(&scene("fig4-ilc-g5.toml", &short), &mut ilc).unwrap();
    assert_eq!(pd.samples.len(), ilc.samples.len());
    for (a, b) in pd.samples.iter().zip(&ilc.samples) {
        assert_eq!(a.state, b.state, "T = {}", a.t);
    }
}

#[test]
fn no_negative_voltage_ever_reaches_the_plant() {
    for file in [
        "fig3-pd-g3.toml",
        "fig4-ilc-g3.toml",
        "fig4-ilc-g5.toml",
        "fig3-pd-g7.toml",
    ] {
        let mut keep = Keep::default();
        observe(&scene(file, &[]), &mut keep).unwrap();
        let min = keep.samples.iter().map(|s| s.voltage).fold(f64::MAX, f64::min);
        assert!(min >= 0.0, "{file}: {min}");
        if file == "fig4-ilc-g3.toml" {
            // Here the controller asks for less than zero (README): the clamp acts.
            let clamped = keep.samples.iter().filter(|s| s.voltage == 0.0).count();
            assert!(clamped > 1000, "{file}: the clamp acted on {clamped} ticks only");
        }
    }
    // With an upper limit, nothing above it either.
    let mut keep = Keep::default();
    observe(&scene("fig3-pd-g5.toml", &["control.v_max=0.12"]), &mut keep).unwrap();
    let max = keep.samples.iter().map(|s| s.voltage).fold(f64::MIN, f64::max);
    assert!(max <= 0.12 && max > 0.119, "max {max}");
}

#[test]
fn estimated_derivative_converges_to_measured() {
    for file in ["fig3-pd-g5.toml", "fig4-ilc-g7.toml"] {
        let gaps: Vec<f64> = ["0.02", "0.01", "0.005"]
            .iter()
            .map(|tick| {
                let tick = format!("run.tick={tick}");
                let measured = steady_pct(&scene(file, &[&tick]));
                let estimated = steady_pct(&scene(file, &[&tick, "control.derivative=estimated"]));
                (estimated - measured).abs()
            })
            .collect();
        eprintln!("{file}: |estimated − measured| in % of A for ticks 0.02, 0.01, 0.005: {gaps:?}");
        assert!(gaps[1] < 0.6 * gaps[0] && gaps[2] < 0.6 * gaps[1], "{file}: {gaps:?}");
    }
}
