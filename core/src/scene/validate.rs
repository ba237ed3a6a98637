//! Range checks on every numeric key of a scene.

use super::{ControlKind, DerivativeSource, DriverKind, Law, Scene, SceneError};
use crate::model::law::gent_limit_stretch;

/// The most ticks a run may ask for (about 30 minutes of RK4 at full speed).
pub const MAX_TICKS: f64 = 1e10;

/// Check every value; the first one out of range is reported.
pub fn validate(s: &Scene) -> Result<(), SceneError> {
    positive("material.jlim", s.material.jlim)?;
    positive("geometry.r1_over_h1", s.geometry.r1_over_h1)?;
    at_least(
        "passive.g",
        s.passive.g,
        1.0,
        "must be ≥ 1 (G = R2/R1: the layer lies outside the membrane)",
    )?;
    at_least("passive.m", s.passive.m, 0.0, "must be ≥ 0 (M = μ2/μ1)")?;
    at_least(
        "passive.density_ratio",
        s.passive.density_ratio,
        0.0,
        "must be ≥ 0 (ρ2/ρ1; 0 neglects the layer's inertia)",
    )?;
    at_least(
        "load.pressure",
        s.load.pressure,
        0.0,
        "must be ≥ 0 (dimensionless inner overpressure)",
    )?;
    at_least("load.v_dc", s.load.v_dc, 0.0, "must be ≥ 0 (dimensionless voltage)")?;
    at_least(
        "load.v_ac",
        s.load.v_ac,
        0.0,
        "must be ≥ 0 (dimensionless voltage amplitude)",
    )?;
    positive("load.omega", s.load.omega)?;
    if let Some(l) = s.initial.lambda1 {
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
    }
    finite("initial.lambda1_dot", s.initial.lambda1_dot)?;
    positive("run.duration", s.run.duration)?;
    positive("run.tick", s.run.tick)?;
    if s.run.tick > s.run.duration {
        return Err(SceneError::range(
            "run.tick",
            s.run.tick,
            format!("must not exceed run.duration = {}", s.run.duration),
        ));
    }
    if s.run.duration / s.run.tick > MAX_TICKS {
        return Err(SceneError::range(
            "run.tick",
            s.run.tick,
            format!(
                "gives {:e} ticks over run.duration = {}; at most {MAX_TICKS:e} are allowed",
                s.run.duration / s.run.tick,
                s.run.duration
            ),
        ));
    }
    if s.run.substeps == 0 {
        return Err(SceneError::range("run.substeps", 0, "must be a whole number ≥ 1"));
    }
    positive("run.rtol", s.run.rtol)?;
    if s.run.rtol >= 1.0 || s.run.rtol < 1e-14 {
        return Err(SceneError::range("run.rtol", s.run.rtol, "must lie in [1e-14, 1)"));
    }
    positive("run.atol", s.run.atol)?;
    validate_control(s)?;
    positive("realtime.time_scale", s.realtime.time_scale)?;
    if !(s.realtime.deadline > 0.0 && s.realtime.deadline <= 1.0) {
        return Err(SceneError::range(
            "realtime.deadline",
            s.realtime.deadline,
            "must lie in (0, 1] (a fraction of the tick)",
        ));
    }
    positive("ipc.timeout", s.ipc.timeout)?;
    validate_safety(s)?;
    if s.ipc.timeout > 3600.0 {
        return Err(SceneError::range(
            "ipc.timeout",
            s.ipc.timeout,
            "must be at most 3600 seconds",
        ));
    }
    if s.output.decimate == 0 {
        return Err(SceneError::range(
            "output.decimate",
            0,
            "must be a whole number ≥ 1 (1 writes every tick)",
        ));
    }
    positive("units.permittivity", s.units.permittivity)?;
    positive("units.shear_modulus", s.units.shear_modulus)?;
    positive("units.density", s.units.density)?;
    positive("units.r1", s.units.r1)?;
    if let Some(h1) = s.units.h1 {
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
    }
    validate_analysis(s)?;
    // Last: it reads the units and the safety section.
    validate_plant(s)
}

/// The fewest periods the analysis measures over: the 0-1 test needs them
/// (`balloon::analysis::zero_one::MIN_POINTS` is this number).
pub const MIN_ANALYSIS_PERIODS: u64 = 100;
/// The most periods it measures over: each keeps its Poincaré point in memory.
pub const MAX_ANALYSIS_PERIODS: u64 = 1_000_000;

/// The analysis keys on their own; how many periods they make depends on
/// `load.omega` and is checked by the analysis itself, so that a scene with
/// a slow excitation still simulates.
fn validate_analysis(s: &Scene) -> Result<(), SceneError> {
    let a = &s.analysis;
    at_least(
        "analysis.transient",
        a.transient,
        0.0,
        "must be ≥ 0 (time before measuring)",
    )?;
    positive("analysis.duration", a.duration)?;
    if !(1..=100_000).contains(&a.samples_per_period) {
        return Err(SceneError::range(
            "analysis.samples_per_period",
            a.samples_per_period,
            "must be a whole number in [1, 100000]",
        ));
    }
    if !(MIN_ANALYSIS_PERIODS..=MAX_ANALYSIS_PERIODS).contains(&a.section) {
        return Err(SceneError::range(
            "analysis.section",
            a.section,
            format!("must be a whole number of periods in [{MIN_ANALYSIS_PERIODS}, {MAX_ANALYSIS_PERIODS:e}] (the 0-1 test needs {MIN_ANALYSIS_PERIODS})"),
        ));
    }
    Ok(())
}

fn validate_plant(s: &Scene) -> Result<(), SceneError> {
    let p = &s.plant;
    if !(0.0..=1.0).contains(&p.noise) {
        return Err(SceneError::range(
            "plant.noise",
            p.noise,
            "must lie in [0, 1] (a standard deviation of stretch)",
        ));
    }
    if !(p.quantisation == 0.0 || (1e-12..=1.0).contains(&p.quantisation)) {
        return Err(SceneError::range(
            "plant.quantisation",
            p.quantisation,
            "must be 0 (none) or lie in [1e-12, 1] (the sensor's resolution in stretch)",
        ));
    }
    at_least(
        "plant.delay_ticks",
        p.delay_ticks,
        0.0,
        "must be a whole number of ticks ≥ 0",
    )?;
    if p.delay_ticks.fract() != 0.0 || p.delay_ticks > 1e6 {
        return Err(SceneError::range(
            "plant.delay_ticks",
            p.delay_ticks,
            "must be a whole number of ticks in [0, 1e6]",
        ));
    }
    if !(p.dropout >= 0.0 && p.dropout < 1.0) {
        return Err(SceneError::range(
            "plant.dropout",
            p.dropout,
            "must lie in [0, 1) (the probability a reading is lost)",
        ));
    }
    if let Some(v) = p.saturation_kv {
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
    }
    if let Some(v) = p.slew_kv_per_s {
        positive("plant.slew_kv_per_s", v)?;
    }
    let rig_keys = [
        ("plant.noise", p.noise != 0.0),
        ("plant.quantisation", p.quantisation != 0.0),
        ("plant.delay_ticks", p.delay_ticks != 0.0),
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
    match (p.driver, &p.replay) {
        (DriverKind::Replay, None) => Err(SceneError::range(
            "plant.replay",
            "(absent)",
            "plant.driver = \"replay\" needs plant.replay, the path of a recorded trace.csv",
        )),
        (DriverKind::Model | DriverKind::MockRig, Some(path)) => Err(SceneError::range(
            "plant.replay",
            path.display(),
            "is played only by plant.driver = \"replay\"",
        )),
        _ => Ok(()),
    }?;
    if p.driver != DriverKind::Model && s.control.kind == ControlKind::None {
        return Err(SceneError::range(
            "plant.driver",
            p.driver.name(),
            "drives a closed loop: set control.kind = \"pd\" or \"ilc-pd\"",
        ));
    }
    if p.driver == DriverKind::MockRig && s.control.derivative == DerivativeSource::Measured {
        return Err(SceneError::range(
            "control.derivative",
            "measured",
            "the mock rig's sensor reads λ1 only: set control.derivative = \"estimated\"",
        ));
    }
    Ok(())
}

fn validate_control(s: &Scene) -> Result<(), SceneError> {
    let c = &s.control;
    at_least(
        "control.kp",
        c.kp,
        0.0,
        "must be ≥ 0 (a negative gain is positive feedback)",
    )?;
    at_least(
        "control.kd",
        c.kd,
        0.0,
        "must be ≥ 0 (a negative gain is positive feedback)",
    )?;
    positive("control.amplitude", c.amplitude)?;
    at_least(
        "control.ilc_start",
        c.ilc_start,
        0.0,
        "must be ≥ 0 (the time learning starts)",
    )?;
    positive("control.ilc_ramp", c.ilc_ramp)?;
    if !(c.learning_gain > 0.0 && c.learning_gain <= 2.0) {
        return Err(SceneError::range(
            "control.learning_gain",
            c.learning_gain,
            "must lie in (0, 2] (beyond 2 the learning update overshoots even on a perfect model)",
        ));
    }
    if let Some(r) = c.rate_filter {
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
    }
    if c.kind != ControlKind::IlcPd {
        let learning = [
            ("control.q_filter", c.q_filter.is_some()),
            ("control.learning_gain", c.learning_gain != 1.0),
        ];
        if let Some((key, _)) = learning.iter().find(|(_, set)| *set) {
            return Err(SceneError::range(
                "control.kind",
                format!("{:?}", c.kind).to_lowercase(),
                format!("{key} shapes the learning of ilc-pd only: set control.kind = \"ilc-pd\" or leave it out"),
            ));
        }
    }
    if let Some(q) = c.q_filter {
        let nyquist = s.ticks_per_period().map_or(f64::INFINITY, |n| n as f64 / 2.0);
        if !(1.0..=nyquist).contains(&q) {
            return Err(SceneError::range(
                "control.q_filter",
                q,
                format!("must lie in [1, {nyquist}]: a cut-off in harmonics of Ω, from the fundamental to the tick's Nyquist limit"),
            ));
        }
    }
    if let Some(v) = c.v_max {
        at_least("control.v_max", v, 0.0, "must be ≥ 0 (the amplifier's upper limit)")?;
    }
    if c.kind == ControlKind::None {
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
    if c.kind == ControlKind::IlcPd && s.ticks_per_period().is_none() {
        return Err(SceneError::range(
            "run.tick",
            s.run.tick,
            format!(
                "ilc-pd learns per tick of the period, so the period 2π/Ω = {} must be a whole number of ticks",
                s.load.period()
            ),
        ));
    }
    Ok(())
}

fn validate_safety(s: &Scene) -> Result<(), SceneError> {
    let safety = &s.safety;
    let timeout = safety.command_timeout;
    if !(timeout > 0.0 && timeout <= 1.0) {
        return Err(SceneError::range(
            "safety.command_timeout",
            timeout,
            "must be in (0, 1] seconds of the balloon's time (it was a number of ticks before wire version 2: 10 ticks at tick 0.01 are 0.0012)",
        ));
    }
    at_least(
        "safety.safe_voltage",
        safety.safe_voltage,
        0.0,
        "must be ≥ 0 (a voltage the amplifier can hold)",
    )?;
    if let Some(max) = s.control.v_max {
        if safety.safe_voltage > max {
            return Err(SceneError::range(
                "safety.safe_voltage",
                safety.safe_voltage,
                format!("must not exceed control.v_max = {max}"),
            ));
        }
    }
    positive("safety.sample_timeout", safety.sample_timeout)?;
    positive("safety.lockstep_wait", safety.lockstep_wait)?;
    at_least("supervise.backoff", s.supervise.backoff, 0.0, "must be ≥ 0 seconds")?;
    if s.supervise.backoff > 60.0 {
        return Err(SceneError::range(
            "supervise.backoff",
            s.supervise.backoff,
            "must be at most 60 seconds",
        ));
    }
    if s.supervise.max_restarts > 100 {
        return Err(SceneError::range(
            "supervise.max_restarts",
            s.supervise.max_restarts,
            "must be at most 100",
        ));
    }
    Ok(())
}

fn finite(key: &str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SceneError::range(key, v, "must be a finite number"))
    }
}

fn positive(key: &str, v: f64) -> Result<(), SceneError> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(SceneError::range(key, v, "must be > 0"))
    }
}

fn at_least(key: &str, v: f64, min: f64, allowed: &str) -> Result<(), SceneError> {
    finite(key, v)?;
    if v >= min {
        Ok(())
    } else {
        Err(SceneError::range(key, v, allowed))
    }
}
