//! The sampled PD loop's largest stable tick for Table 1's gains: predicted
//! by the linearised discrete closed loop, and found by simulation (a run is
//! stable when it does not diverge and its error over the last periods stays
//! below A), bracketed to 2 %. The simulation's criterion is lenient near the
//! limit (a barely unstable mode grows slowly, and strain stiffening bounds
//! it), so it may sit up to 40 % above the linear prediction; below the
//! prediction by more than 20 % would be wrong.

use balloon::scene::{DerivativeSource, Scene};
use balloon::stability::{linearise, simulated_limit};

fn scene(g: u32, kp: f64, kd: f64, derivative: &str) -> Scene {
    Scene::builtin(&[
        format!("passive.g={g}"),
        "control.kind=pd".into(),
        format!("control.kp={kp}"),
        format!("control.kd={kd}"),
        format!("control.derivative={derivative}"),
        "run.duration=300".into(),
        "metrics.steady_periods=[4, 6]".into(),
    ])
    .unwrap()
}

#[test]
fn predicted_and_simulated_stability_limits_agree() {
    for (g, kp, kd) in [(3, 5.0, 5.0), (5, 2.0, 8.0), (7, 3.0, 15.0)] {
        for (derivative, source) in [
            ("measured", DerivativeSource::Measured),
            ("estimated", DerivativeSource::Estimated),
        ] {
            let s = scene(g, kp, kd, derivative);
            let predicted = linearise(&s).unwrap().largest_stable_tick(kp, kd, source).unwrap();
            let simulated = simulated_limit(&s, predicted / 3.0, (predicted * 3.0).min(40.0))
                .unwrap()
                .unwrap();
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
