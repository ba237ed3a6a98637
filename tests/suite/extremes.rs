//! Numerics at the extremes: every scene either finishes with finite,
//! physically bounded values or stops with a typed error that says what
//! happened (no equilibrium, Gent limit, divergence at T = …). Never a NaN,
//! never a panic, never a hang (each run is bounded in ticks and steps).

use crate::common::Keep;
use balloon::job::{observe, JobError};
use balloon::scene::Scene;
use balloon::tick::RunError;

/// How a run ended.
#[derive(Debug, PartialEq)]
enum End {
    Finished,
    Diverged,
    NoEquilibrium,
}

fn run(sets: &[&str]) -> End {
    let mut all = vec!["run.duration=100".to_string()];
    all.extend(sets.iter().map(|s| s.to_string()));
    let scene = Scene::builtin(&all).unwrap_or_else(|e| panic!("{sets:?}: {e}"));
    let mut keep = Keep::default();
    let report = match observe(&scene, &mut keep) {
        Ok(r) => r,
        Err(JobError::NoEquilibrium { .. }) => return End::NoEquilibrium,
        Err(e) => panic!("{sets:?}: {e}"),
    };
    let limit = report.stretch_limit;
    for s in &keep.samples {
        assert!(
            s.state.iter().all(|v| v.is_finite()) && s.voltage.is_finite(),
            "{sets:?}: non-finite sample {s:?}"
        );
        assert!(
            s.state[0] > 0.0 && s.state[0] < limit,
            "{sets:?}: λ1 = {} outside (0, {limit})",
            s.state[0]
        );
        if let Some(c) = s.control {
            assert!(c.voltage >= 0.0 && [c.lambda_d, c.error, c.phi_pd, c.phi_ilc].iter().all(|v| v.is_finite()));
        }
    }
    match &report.outcome.error {
        None => End::Finished,
        Some(e @ RunError::Model(_)) => {
            assert!(
                e.to_string().contains("T = "),
                "{sets:?}: the error names the time: {e}"
            );
            End::Diverged
        }
        Some(e) => panic!("{sets:?}: {e}"),
    }
}

#[test]
fn radius_ratio_from_none_to_huge() {
    for g in ["1", "1.0001", "3", "1000"] {
        for integrator in ["rk4", "dopri5"] {
            let end = run(&[&format!("passive.g={g}"), &format!("run.integrator={integrator}")]);
            assert_ne!(end, End::Diverged, "G = {g}, {integrator}");
        }
    }
    // G = 1.0001 is the bare balloon to within the layer's tiny effect.
    let bare = Scene::builtin(&["passive.g=1".into(), "run.duration=50".into()]).unwrap();
    let thin = Scene::builtin(&["passive.g=1.0001".into(), "run.duration=50".into()]).unwrap();
    let (a, b) = (crate::common::final_state(&bare), crate::common::final_state(&thin));
    assert!((a - b).norm() < 1e-2 * a.norm(), "{a} vs {b}");
}

#[test]
fn layer_stiffness_and_density_extremes() {
    for sets in [
        ["passive.m=0", "passive.density_ratio=1"],
        ["passive.m=10", "passive.density_ratio=1"],
        ["passive.m=0.11", "passive.density_ratio=0"],
        ["passive.m=0.11", "passive.density_ratio=1000"],
        ["passive.m=10", "passive.density_ratio=1000"],
    ] {
        assert_ne!(run(&sets), End::Diverged, "{sets:?}");
    }
}

#[test]
fn chain_limit_extremes() {
    // Jlim = 3.5: lock-up at λ ≈ 1.45, far below λ_eq of the default load:
    // the equilibrium sits against the limit, a stiff problem.
    for integrator in ["rk4", "dopri5"] {
        let end = run(&["material.jlim=3.5", &format!("run.integrator={integrator}")]);
        assert!(end != End::NoEquilibrium, "Jlim = 3.5, {integrator}: {end:?}");
    }
    // Jlim = 1e9 is neo-Hookean: no stiffening, so P = 2.5 (beyond the bare
    // balloon's peak 1.237) has no equilibrium, with or without the layer.
    assert_eq!(run(&["material.jlim=1e9"]), End::NoEquilibrium);
    assert_eq!(run(&["material.jlim=1e9", "passive.enabled=false"]), End::NoEquilibrium);
    assert_eq!(run(&["material.jlim=1e9", "load.pressure=1"]), End::Finished);
}

#[test]
fn pressure_from_zero_to_beyond_snap_through() {
    for p in ["0", "0.5", "1", "2.5", "4", "6", "10", "50"] {
        let end = run(&[&format!("load.pressure={p}")]);
        assert_ne!(end, End::Diverged, "P = {p}");
    }
    // The bare neo-Hookean balloon beyond its pressure peak has no equilibrium.
    assert_eq!(
        run(&["material.law=neo-hookean", "passive.enabled=false", "load.pressure=1.3"]),
        End::NoEquilibrium
    );
}

#[test]
fn dc_voltage_to_beyond_pull_in() {
    // The bare Gent balloon: beyond the neo-Hookean pull-in (0.687) it finds a
    // stiffened equilibrium near the lock-up. There fixed-step RK4 at tick
    // 0.01 overshoots the Gent limit (a typed divergence), while the adaptive
    // Dormand–Prince shrinks its steps and finishes.
    let bare = ["load.pressure=0", "passive.enabled=false"];
    for v in ["0", "0.2", "0.5", "0.687", "1", "2"] {
        let dc = format!("load.v_dc={v}");
        let mut sets = bare.to_vec();
        sets.push(&dc);
        let rk4 = run(&sets);
        assert_ne!(rk4, End::NoEquilibrium, "v_dc = {v}");
        sets.push("run.integrator=dopri5");
        assert_eq!(run(&sets), End::Finished, "v_dc = {v}, dopri5");
    }
    let mut sets = bare.to_vec();
    sets.push("load.v_dc=2");
    assert_eq!(run(&sets), End::Diverged, "RK4 at tick 0.01 fails against the lock-up");
    assert_eq!(
        run(&[
            "material.law=neo-hookean",
            "passive.enabled=false",
            "load.pressure=0",
            "load.v_dc=0.7"
        ]),
        End::NoEquilibrium,
        "the neo-Hookean balloon beyond pull-in"
    );
}

#[test]
fn sampled_loop_at_and_beyond_its_stability_limit() {
    // PD at G = 5 with Kp = Kd = 20: fine at tick 0.5, and a coarse enough
    // tick makes the sampled loop unstable — reported as a divergence.
    let pd = [
        "control.kind=pd",
        "control.kp=20",
        "control.kd=20",
        "metrics.steady_periods=[1, 2]",
    ];
    let with = |extra: &[&str]| {
        let mut sets = pd.to_vec();
        sets.extend(extra);
        run(&sets)
    };
    assert_eq!(with(&["run.tick=0.5"]), End::Finished);
    assert_eq!(with(&["run.tick=0.5", "control.derivative=estimated"]), End::Finished);
    assert_eq!(with(&["run.tick=2"]), End::Diverged);
    assert_eq!(with(&["run.tick=2", "control.derivative=estimated"]), End::Diverged);
}

#[test]
fn the_adaptive_integrator_detects_stiffness_against_the_lock_up() {
    let stiff_steps = |sets: &[&str]| {
        let scene = Scene::builtin(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
        let report = observe(&scene, &mut crate::common::Last::default()).unwrap();
        assert!(report.outcome.error.is_none());
        (report.counts.stiff, report.counts.accepted)
    };
    // Pressed against the Gent lock-up, many steps sit at the stability edge.
    let (stiff, steps) = stiff_steps(&[
        "run.duration=100",
        "load.v_dc=2",
        "load.pressure=0",
        "passive.enabled=false",
        "run.integrator=dopri5",
    ]);
    assert!(stiff > 1000 && stiff < steps, "{stiff} of {steps}");
    // The Fig. 2 scene at G = 8 is not stiff.
    let (stiff, _) = stiff_steps(&["passive.g=8", "run.integrator=dopri5", "run.tick=50"]);
    assert_eq!(stiff, 0);
}
