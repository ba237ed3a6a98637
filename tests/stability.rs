//! The sampled PD loop's largest stable tick for Table 1's gains: predicted
//! by the linearised discrete closed loop, and found by simulation (a run is
//! stable when it does not diverge and its error over the last periods stays
//! below A). The simulated limit is bracketed to 2 %. The simulation's
//! criterion is lenient near the limit (a barely unstable mode grows slowly,
//! and strain stiffening bounds it), so it may sit up to 40 % above the
//! linear prediction; below the prediction by more than 20 % would be wrong.

use balloon::control::metrics::PeriodErrors;
use balloon::scene::{DerivativeSource, Scene};
use balloon::simulate::observe;
use balloon::stability::linearise;

fn scene(g: u32, kp: f64, kd: f64, derivative: &str, tick: f64) -> Scene {
    Scene::builtin(&[
        format!("passive.g={g}"),
        "control.kind=pd".into(),
        format!("control.kp={kp}"),
        format!("control.kd={kd}"),
        format!("control.derivative={derivative}"),
        format!("run.tick={tick}"),
        "run.duration=300".into(),
        "metrics.steady_periods=[4, 6]".into(),
    ])
    .unwrap()
}

fn simulated_stable(g: u32, kp: f64, kd: f64, derivative: &str, tick: f64) -> bool {
    let s = scene(g, kp, kd, derivative, tick);
    let mut errors = PeriodErrors::new(s.load.period(), s.whole_periods());
    let report = observe(&s, &mut errors).unwrap();
    report.outcome.error.is_none() && errors.steady_max(4, 6).is_some_and(|e| e < s.control.amplitude)
}

/// The largest stable tick found by bisection between `lo` (stable) and `hi` (not).
fn simulated_limit(g: u32, kp: f64, kd: f64, derivative: &str, mut lo: f64, mut hi: f64) -> f64 {
    assert!(simulated_stable(g, kp, kd, derivative, lo) && !simulated_stable(g, kp, kd, derivative, hi));
    while hi / lo > 1.02 {
        let mid = (lo * hi).sqrt();
        if simulated_stable(g, kp, kd, derivative, mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[test]
fn predicted_and_simulated_stability_limits_agree() {
    for (g, kp, kd) in [(3, 5.0, 5.0), (5, 2.0, 8.0), (7, 3.0, 15.0)] {
        for (derivative, source) in [
            ("measured", DerivativeSource::Measured),
            ("estimated", DerivativeSource::Estimated),
        ] {
            let linear = linearise(&scene(g, kp, kd, derivative, 0.01)).unwrap();
            let predicted = linear.largest_stable_tick(kp, kd, source).unwrap();
            let simulated = simulated_limit(g, kp, kd, derivative, predicted / 3.0, (predicted * 3.0).min(40.0));
            eprintln!(
                "G = {g}, Kp = {kp}, Kd = {kd}, {derivative}: predicted {predicted:.4}, simulated {simulated:.4}"
            );
            let ratio = simulated / predicted;
            assert!(
                (0.8..1.4).contains(&ratio),
                "G = {g} {derivative}: {simulated} vs {predicted}"
            );
        }
    }
}
