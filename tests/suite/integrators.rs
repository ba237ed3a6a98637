//! Convergence of the integrators on the coupled model (G = 8, open loop,
//! non-chaotic), and energy conservation at constant voltage and pressure.

use crate::common::{final_state, scene, Keep};
use balloon::integrate::{Integrator, Rk4};
use balloon::model::Excitation;
use balloon::model::{Balloon, Dynamics, Gent, InertialLayer, State};
use balloon::tick::{self, OpenLoop, Schedule};

/// One excitation period of the Fig. 2 G = 8 scene.
const HORIZON: &str = "run.duration=50";

fn reference() -> State {
    final_state(&scene(
        "fig2-g8.toml",
        &[
            HORIZON,
            "run.integrator=dopri5",
            "run.rtol=1e-13",
            "run.atol=1e-15",
            "run.tick=0.5",
        ],
    ))
}

#[test]
fn rk4_is_fourth_order() {
    let exact = reference();
    let errors: Vec<f64> = ["0.1", "0.05", "0.025"]
        .iter()
        .map(|tick| {
            let x = final_state(&scene("fig2-g8.toml", &[HORIZON, &format!("run.tick={tick}")]));
            (x - exact).norm()
        })
        .collect();
    eprintln!("RK4 errors at T = 50 for ticks 0.1, 0.05, 0.025: {errors:?}");
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        // 2^4 = 16; the next term of the error expansion moves it by a few %.
        assert!((14.5..17.5).contains(&ratio), "errors {errors:?}: ratio {ratio}");
    }
    // Substeps are the same steps: tick 0.1 with 4 substeps equals tick 0.025.
    let sub = final_state(&scene("fig2-g8.toml", &[HORIZON, "run.tick=0.1", "run.substeps=4"]));
    assert!(((sub - exact).norm() - errors[2]).abs() < 1e-3 * errors[2]);
}

#[test]
fn dopri5_meets_its_tolerance() {
    let exact = reference();
    for rtol in [1e-6, 1e-8, 1e-10] {
        let x = final_state(&scene(
            "fig2-g8.toml",
            &[
                HORIZON,
                "run.integrator=dopri5",
                &format!("run.rtol={rtol}"),
                "run.atol=1e-14",
                "run.tick=0.5",
            ],
        ));
        // Tolerances bound the local error per step; over one period the
        // global error stays within rtol·|x| here.
        let err = (x - exact).norm();
        eprintln!("dopri5 rtol {rtol:e}: error {err:e}");
        assert!(err < rtol * exact.norm(), "rtol {rtol}: error {err:e}");
        assert!(
            err > 1e-4 * rtol * exact.norm(),
            "rtol {rtol}: error {err:e} suspiciously small"
        );
    }
}

#[test]
fn energy_is_conserved_at_constant_voltage() {
    let model = Balloon {
        law: Gent::new(120.0),
        layer: InertialLayer::new(5.0, 0.11, 10.0, 1.0),
        pressure: 2.5,
    };
    let phi = 0.1;
    let drift = |tick: f64| {
        let schedule = Schedule {
            tick,
            ticks: (500.0 / tick).round() as u64,
            period: 50.0,
        };
        let mut keep = Keep::default();
        let mut source = OpenLoop(Excitation {
            dc: phi,
            ac: 0.0,
            omega: 1.0,
        });
        // Released from rest well away from λ_eq ≈ 1.817: a large oscillation.
        let x0 = State::new(2.6, 0.0);
        let out = tick::run(&model, &mut Rk4::new(1), &mut source, &mut keep, &schedule, x0);
        assert!(out.error.is_none());
        let e0 = model.energy(&x0, phi);
        let lambdas = keep.samples.iter().map(|s| s.state[0]);
        let (lo, hi) = lambdas.fold((f64::MAX, f64::MIN), |(a, b), l| (a.min(l), b.max(l)));
        assert!(lo < 1.5 && hi > 2.5, "the test wants a large oscillation: {lo}..{hi}");
        keep.samples
            .iter()
            .map(|s| (model.energy(&s.state, phi) - e0).abs())
            .fold(0.0, f64::max)
    };
    let (coarse, fine) = (drift(0.02), drift(0.01));
    eprintln!("energy drift over T = 500: tick 0.02 → {coarse:e}, tick 0.01 → {fine:e}");
    // The potential's scale here is O(1): twelve digits kept over 10 periods.
    assert!(fine < 1e-12, "energy drift {fine:e}");
    // And the drift is the integrator's: it shrinks as h^4.
    assert!((12.0..20.0).contains(&(coarse / fine)), "drift {coarse:e} → {fine:e}");
}

#[test]
fn integrator_counts_its_work() {
    let mut rk4 = Rk4::new(3);
    let x = rk4
        .advance(|_, y| State::new(y[1], -y[0]), 0.0, State::new(1.0, 0.0), 0.3)
        .unwrap();
    assert!((x[0] - 0.3f64.cos()).abs() < 1e-7);
    assert_eq!(rk4.counts().accepted, 3);
    assert_eq!(rk4.counts().rhs_evals, 12);
}
