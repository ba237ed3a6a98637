//! The checks that relate sections: keys whose allowed values depend on
//! another section's, and what one section's choice asks of another (ILC-PD
//! of the tick, a rig driver of the control law).
//!
//! Each key met here is checked here only, every check of it, so that a
//! key's range reads in one place; the sections check the rest
//! ([`super::RawScene::validate`] runs them first, so the values read here
//! are each in their own range).

use super::checks::{at_least, finite, positive};
use super::run::MAX_TICKS;
use super::{ControlKind, ControlLaw, DerivativeSource, DriverKind, Law, LoopMode, RawScene, SceneError};
use crate::model::law::gent_limit_stretch;
use std::num::NonZeroUsize;

/// Check every key that depends on another section; the control law, with
/// what its checks found.
pub fn check(s: &RawScene) -> Result<ControlLaw, SceneError> {
    initial_lambda1(s)?;
    units_h1(s)?;
    run_tick(s)?;
    rate_filter(s)?;
    steady_periods(s)?;
    let law = control_law(s)?;
    safe_voltage(s)?;
    saturation(s)?;
    driver(s)?;
    derivative(s)?;
    Ok(law)
}

/// Below the material's limit stretch.
fn initial_lambda1(s: &RawScene) -> Result<(), SceneError> {
    let Some(l) = s.initial.lambda1 else {
        return Ok(());
    };
    let limit = match s.material.law {
        Law::Gent => gent_limit_stretch(s.material.jlim),
        Law::NeoHookean => f64::INFINITY,
    };
    finite("initial.lambda1", l)?;
    if !(l > 0.0 && l < limit) {
        return Err(SceneError::range(
            "initial.lambda1",
            l,
            format!("must lie in (0, {limit}) (the Gent limit)"),
        ));
    }
    Ok(())
}

/// The thickness the geometry gives the radius.
fn units_h1(s: &RawScene) -> Result<(), SceneError> {
    let Some(h1) = s.units.h1 else {
        return Ok(());
    };
    positive("units.h1", h1)?;
    let a = s.units.r1 / h1;
    if ((a - s.geometry.r1_over_h1) / s.geometry.r1_over_h1).abs() > 1e-9 {
        return Err(SceneError::range(
            "units.h1",
            h1,
            format!(
                "units.r1/units.h1 = {a} must equal geometry.r1_over_h1 = {} (or leave units.h1 out)",
                s.geometry.r1_over_h1
            ),
        ));
    }
    Ok(())
}

/// Within the run and not too fine; ILC-PD asks more ([`control_law`]).
fn run_tick(s: &RawScene) -> Result<(), SceneError> {
    let run = &s.run;
    positive("run.tick", run.tick)?;
    if run.tick > run.duration {
        return Err(SceneError::range(
            "run.tick",
            run.tick,
            format!("must not exceed run.duration = {}", run.duration),
        ));
    }
    if run.duration / run.tick > MAX_TICKS {
        return Err(SceneError::range(
            "run.tick",
            run.tick,
            format!(
                "gives {:e} ticks over run.duration = {}; at most {MAX_TICKS:e} are allowed",
                run.duration / run.tick,
                run.duration
            ),
        ));
    }
    Ok(())
}

/// Below the tick's Nyquist limit, on an estimated λ1' that a law uses.
fn rate_filter(s: &RawScene) -> Result<(), SceneError> {
    let c = &s.control;
    let Some(r) = c.rate_filter else {
        return Ok(());
    };
    let nyquist = std::f64::consts::PI / (s.run.tick * s.load.omega);
    if !(r > 0.0 && r <= nyquist) {
        return Err(SceneError::range(
            "control.rate_filter",
            r,
            format!("must lie in (0, {nyquist}]: a cut-off in harmonics of Ω, below the tick's Nyquist limit"),
        ));
    }
    if c.derivative != DerivativeSource::Estimated || c.kind == ControlKind::None {
        return Err(SceneError::range(
            "control.rate_filter",
            r,
            "smooths the estimated λ1' of pd and ilc-pd: set control.derivative = \"estimated\"",
        ));
    }
    Ok(())
}

/// A closed loop's window lies within the run's whole periods (an open
/// loop is not scored).
fn steady_periods(s: &RawScene) -> Result<(), SceneError> {
    if s.control.kind == ControlKind::None {
        return Ok(());
    }
    let [first, last] = s.steady_periods();
    let whole = s.whole_periods();
    if first < 1 || last < first || last as usize > whole {
        return Err(SceneError::range(
            "metrics.steady_periods",
            format!("[{first}, {last}]"),
            format!(
                "must be [first, last] with 1 ≤ first ≤ last ≤ {whole}, the whole periods in run.duration = {}",
                s.run.duration
            ),
        ));
    }
    Ok(())
}

/// ILC-PD learns per tick of the period: the period must be a whole number
/// of ticks, and its Q filter's cut-off below their Nyquist limit.
fn control_law(s: &RawScene) -> Result<ControlLaw, SceneError> {
    match s.control.kind {
        ControlKind::None => Ok(ControlLaw::None),
        ControlKind::Pd => Ok(ControlLaw::Pd),
        ControlKind::IlcPd => {
            let period_ticks = ticks_per_period(s).ok_or_else(|| {
                SceneError::range(
                    "run.tick",
                    s.run.tick,
                    format!(
                        "ilc-pd learns per tick of the period, so the period 2π/Ω = {} must be a whole number of ticks",
                        s.load.period()
                    ),
                )
            })?;
            if let Some(q) = s.control.q_filter {
                let nyquist = period_ticks.get() as f64 / 2.0;
                if !(1.0..=nyquist).contains(&q) {
                    return Err(SceneError::range(
                        "control.q_filter",
                        q,
                        format!("must lie in [1, {nyquist}]: a cut-off in harmonics of Ω, from the fundamental to the tick's Nyquist limit"),
                    ));
                }
            }
            Ok(ControlLaw::IlcPd { period_ticks })
        }
    }
}

/// Ticks per excitation period, when that is a whole number (to 1e-9).
fn ticks_per_period(s: &RawScene) -> Option<NonZeroUsize> {
    let n = s.load.period() / s.run.tick;
    ((n - n.round()).abs() < 1e-9 * n && n.round() >= 1.0)
        .then(|| n.round() as usize)
        .and_then(NonZeroUsize::new)
}

/// A voltage the amplifier can hold, within the control's limit.
fn safe_voltage(s: &RawScene) -> Result<(), SceneError> {
    let safe = s.safety.safe_voltage;
    at_least(
        "safety.safe_voltage",
        safe,
        0.0,
        "must be ≥ 0 (a voltage the amplifier can hold)",
    )?;
    if let Some(max) = s.control.v_max {
        if safe > max {
            return Err(SceneError::range(
                "safety.safe_voltage",
                safe,
                format!("must not exceed control.v_max = {max}"),
            ));
        }
    }
    Ok(())
}

/// The rig's amplifier reaches the safe voltage (in kV, by the units).
fn saturation(s: &RawScene) -> Result<(), SceneError> {
    let Some(v) = s.plant.saturation_kv else {
        return Ok(());
    };
    positive("plant.saturation_kv", v)?;
    let safe_kv = s.safety.safe_voltage * s.voltage_unit_volts() / 1e3;
    if safe_kv > v {
        return Err(SceneError::range(
            "plant.saturation_kv",
            v,
            format!(
                "must be at least the safe voltage, safety.safe_voltage = {} ({safe_kv} kV)",
                s.safety.safe_voltage
            ),
        ));
    }
    Ok(())
}

/// Only the mock rig has imperfections, and a driver other than the model
/// drives a closed loop.
fn driver(s: &RawScene) -> Result<(), SceneError> {
    let p = &s.plant;
    let rig_keys = [
        ("plant.noise", p.noise != 0.0),
        ("plant.quantisation", p.quantisation != 0.0),
        ("plant.delay_ticks", p.delay_ticks != 0),
        ("plant.dropout", p.dropout != 0.0),
        ("plant.saturation_kv", p.saturation_kv.is_some()),
        ("plant.slew_kv_per_s", p.slew_kv_per_s.is_some()),
    ];
    if p.driver != DriverKind::MockRig {
        if let Some((key, _)) = rig_keys.iter().find(|(_, set)| *set) {
            return Err(SceneError::range(
                "plant.driver",
                p.driver.name(),
                format!("{key} is an imperfection of the mock rig: set plant.driver = \"mock-rig\" or leave {key} out"),
            ));
        }
    }
    if p.driver == DriverKind::Modbus && s.run.mode == LoopMode::Lockstep {
        return Err(SceneError::range(
            "plant.driver",
            "modbus",
            "the hardware runs in its own time, not in lockstep: set run.mode = \"realtime\"",
        ));
    }
    if p.driver == DriverKind::Modbus
        && s.control.derivative == DerivativeSource::Measured
        && p.modbus.as_ref().is_none_or(|m| m.rate.is_none())
    {
        return Err(SceneError::range(
            "control.derivative",
            "measured",
            "the DAQ box reads λ1 only: set control.derivative = \"estimated\", or give plant.modbus.rate",
        ));
    }
    if p.driver != DriverKind::Model && s.control.kind == ControlKind::None {
        return Err(SceneError::range(
            "plant.driver",
            p.driver.name(),
            "drives a closed loop: set control.kind = \"pd\" or \"ilc-pd\"",
        ));
    }
    Ok(())
}

/// The mock rig's sensor gives no rate to measure.
fn derivative(s: &RawScene) -> Result<(), SceneError> {
    if s.plant.driver == DriverKind::MockRig && s.control.derivative == DerivativeSource::Measured {
        return Err(SceneError::range(
            "control.derivative",
            "measured",
            "the mock rig's sensor reads λ1 only: set control.derivative = \"estimated\"",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;
    use crate::scene::Scene;

    fn scene(sets: &[&str]) -> Result<Scene, SceneError> {
        Scene::builtin(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())
    }

    #[test]
    fn the_start_lies_below_the_materials_limit() {
        assert!(scene(&["initial.lambda1=1.5"]).is_ok());
        assert!(scene(&["material.law=neo-hookean", "initial.lambda1=9"]).is_ok());
        for l in ["9", "0", "nan"] {
            assert_refused(scene(&[&format!("initial.lambda1={l}")]), "initial.lambda1");
        }
    }

    #[test]
    fn the_thickness_agrees_with_the_geometry() {
        assert!(scene(&["units.h1=0.001"]).is_ok());
        assert_refused(scene(&["units.h1=0.002"]), "units.h1");
        assert_refused(scene(&["units.h1=0"]), "units.h1");
    }

    #[test]
    fn the_tick_fits_the_run() {
        assert!(scene(&["run.tick=0.5"]).is_ok());
        for tick in ["0", "-0.01", "2000", "1e-9"] {
            assert_refused(scene(&[&format!("run.tick={tick}")]), "run.tick");
        }
    }

    #[test]
    fn the_rate_filter_smooths_an_estimate_below_nyquist() {
        let pd = ["control.kind=pd", "control.derivative=estimated"];
        assert!(scene(&[&pd[..], &["control.rate_filter=10"]].concat()).is_ok());
        // π/(0.01·2π/50) = 2500 harmonics.
        for cutoff in ["0", "2501"] {
            let set = format!("control.rate_filter={cutoff}");
            assert_refused(scene(&[&pd[..], &[&set]].concat()), "control.rate_filter");
        }
        let measured = ["control.kind=pd", "control.rate_filter=10"];
        assert_refused(scene(&measured), "control.rate_filter");
        let open = ["control.derivative=estimated", "control.rate_filter=10"];
        assert_refused(scene(&open), "control.rate_filter");
    }

    #[test]
    fn a_closed_loops_window_lies_in_the_run() {
        assert!(scene(&["control.kind=pd", "metrics.steady_periods=[1, 20]"]).is_ok());
        assert!(
            scene(&["metrics.steady_periods=[0, 50]"]).is_ok(),
            "an open loop is not scored"
        );
        for window in ["[10, 30]", "[0, 5]", "[6, 5]"] {
            let set = format!("metrics.steady_periods={window}");
            assert_refused(scene(&["control.kind=pd", &set]), "metrics.steady_periods");
        }
    }

    #[test]
    fn ilc_pd_learns_over_a_whole_number_of_ticks() {
        let law = scene(&["control.kind=ilc-pd", "run.tick=0.1"]).map(|s| s.control_law());
        let period_ticks = NonZeroUsize::new(500).unwrap();
        assert_eq!(law, Ok(ControlLaw::IlcPd { period_ticks }));
        assert_eq!(
            scene(&["control.kind=pd", "run.tick=0.03"]).map(|s| s.control_law()),
            Ok(ControlLaw::Pd)
        );
        assert_refused(scene(&["control.kind=ilc-pd", "run.tick=0.03"]), "run.tick");
        // 5000 ticks per period: cut-offs up to harmonic 2500.
        assert!(scene(&["control.kind=ilc-pd", "control.q_filter=2500"]).is_ok());
        for cutoff in ["0.5", "2501"] {
            let set = format!("control.q_filter={cutoff}");
            assert_refused(scene(&["control.kind=ilc-pd", &set]), "control.q_filter");
        }
    }

    #[test]
    fn the_safe_voltage_is_within_the_controls_limit() {
        assert!(scene(&["control.v_max=0.2", "safety.safe_voltage=0.1"]).is_ok());
        assert_refused(scene(&["safety.safe_voltage=-0.1"]), "safety.safe_voltage");
        let above = ["control.v_max=0.1", "safety.safe_voltage=0.2"];
        assert_refused(scene(&above), "safety.safe_voltage");
    }

    const RIG: [&str; 3] = [
        "plant.driver=mock-rig",
        "control.kind=pd",
        "control.derivative=estimated",
    ];

    #[test]
    fn the_rigs_amplifier_reaches_the_safe_voltage() {
        // The safe voltage 0.1 is 4.04 kV.
        let holds = [&RIG[..], &["safety.safe_voltage=0.1", "plant.saturation_kv=5"]].concat();
        assert!(scene(&holds).is_ok());
        let short = [&RIG[..], &["safety.safe_voltage=0.1", "plant.saturation_kv=1"]].concat();
        assert_refused(scene(&short), "plant.saturation_kv");
        assert_refused(
            scene(&[&RIG[..], &["plant.saturation_kv=0"]].concat()),
            "plant.saturation_kv",
        );
    }

    #[test]
    fn a_driver_other_than_the_model_closes_the_loop_and_only_the_rig_is_imperfect() {
        assert!(scene(&[&RIG[..], &["plant.noise=1e-4"]].concat()).is_ok());
        assert_refused(scene(&["plant.noise=1e-4"]), "plant.driver");
        assert_refused(scene(&["control.kind=pd", "plant.delay_ticks=2"]), "plant.driver");
        let open = ["plant.driver=mock-rig", "control.derivative=estimated"];
        assert_refused(scene(&open), "plant.driver");
        let measured = ["plant.driver=mock-rig", "control.kind=pd"];
        assert_refused(scene(&measured), "control.derivative");
    }
}
