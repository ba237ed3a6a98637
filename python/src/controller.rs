//! The controller daemon's law, stepped from Python: a lab's own plant loop
//! hands each reading to [`PyController::step`] and applies the voltage it
//! returns. Underneath is `balloon_controller::Session`, the daemon's state
//! machine without its port: the same law built from the same scene, the
//! same learning schedule, freezes, ramps and safe voltage.

use crate::scene::PyScene;
use balloon::control;
use balloon::job;
use balloon::wire::{
    Applied, CommandMsg, SampleMsg, COMMAND_FROZEN, COMMAND_SAFE, PLAN_TICKS, SAMPLE_END, SAMPLE_OUTAGE, SAMPLE_STALE,
};
use balloon_controller::{Session, Step};
use pyo3::prelude::*;
use std::sync::Mutex;

/// One reading of the balloon at tick `seq` (time `t = seq·tick`), as the
/// plant daemon sends it (docs/wire.md).
#[pyclass(name = "Sample", module = "balloon._balloon", frozen)]
#[derive(Clone)]
pub struct PySample {
    /// The tick.
    #[pyo3(get)]
    seq: u64,
    /// Its time, `seq·tick`.
    #[pyo3(get)]
    t: f64,
    /// The stretch λ1.
    #[pyo3(get)]
    lambda1: f64,
    /// The measured rate dλ1/dT, 1/t0 (None: none measured).
    #[pyo3(get)]
    lambda1_dot: Option<f64>,
    /// When the stretch was read (`t` unless older).
    #[pyo3(get)]
    reading_t: f64,
    msg: SampleMsg,
}

#[pymethods]
impl PySample {
    /// `lambda1_dot`: a measured rate in 1/t0 (None: the controller estimates
    /// it, if the scene's derivative source is not `measured`). `reading_t`:
    /// when the stretch was read, if before `t`. `applied_voltage`: what the
    /// plant applied over the tick before when it was not the last answer (a
    /// held command, the safe voltage), with `applied_seq` the command it
    /// held. `stale`: the sensor dropped this reading (the stretch is the last
    /// good one). `outage`: the first sample after a plant-side outage.
    /// `end`: the plant ends the run.
    #[new]
    #[pyo3(signature = (seq, t, lambda1, *, lambda1_dot = None, reading_t = None, applied_voltage = None, applied_seq = None, stale = false, outage = false, end = false))]
    #[expect(
        clippy::too_many_arguments,
        reason = "Python's keyword arguments, one per field of the wire's sample"
    )]
    fn new(
        seq: u64,
        t: f64,
        lambda1: f64,
        lambda1_dot: Option<f64>,
        reading_t: Option<f64>,
        applied_voltage: Option<f64>,
        applied_seq: Option<u64>,
        stale: bool,
        outage: bool,
        end: bool,
    ) -> Self {
        let flag = |on: bool, bit: u32| if on { bit } else { 0 };
        let flags = flag(stale, SAMPLE_STALE) | flag(outage, SAMPLE_OUTAGE) | flag(end, SAMPLE_END);
        let applied = Applied {
            seq: applied_seq,
            voltage: applied_voltage.unwrap_or(f64::NAN),
        };
        let reading_t = reading_t.unwrap_or(t);
        Self {
            seq,
            t,
            lambda1,
            // NaN is "not measured" on the wire too.
            lambda1_dot: lambda1_dot.filter(|v| v.is_finite()),
            reading_t,
            msg: SampleMsg::new(seq, t, lambda1, lambda1_dot, flags, applied).reading_at(reading_t),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Sample(seq={}, t={}, lambda1={}, flags={})",
            self.seq, self.t, self.lambda1, self.msg.flags
        )
    }
}

/// The controller's answer to a sample.
#[pyclass(name = "Command", module = "balloon._balloon", frozen)]
pub struct PyCommand {
    /// The sample it answers.
    #[pyo3(get)]
    seq: u64,
    /// That sample's time.
    #[pyo3(get)]
    t: f64,
    /// The input voltage to apply until the next command, clamped to `[0, v_max]`.
    #[pyo3(get)]
    voltage: f64,
    /// The desired stretch λ1d.
    #[pyo3(get)]
    lambda_d: f64,
    /// `λ1d − λ1`.
    #[pyo3(get)]
    error: f64,
    /// The feedback term.
    #[pyo3(get)]
    phi_pd: f64,
    /// The learned feed-forward term.
    #[pyo3(get)]
    phi_ilc: f64,
    /// The safe voltage, not the law's (a sample the law cannot use, a timeout).
    #[pyo3(get)]
    safe: bool,
    /// Learning is frozen at this sample (after an outage or a restart).
    #[pyo3(get)]
    frozen: bool,
    /// The voltages for the ticks after this one should no newer command come
    /// (realtime scenes only; empty in lockstep).
    #[pyo3(get)]
    plan: Vec<f64>,
}

impl From<CommandMsg> for PyCommand {
    fn from(msg: CommandMsg) -> Self {
        Self {
            seq: msg.seq,
            t: msg.t,
            voltage: msg.voltage,
            lambda_d: msg.lambda_d,
            error: msg.error,
            phi_pd: msg.phi_pd,
            phi_ilc: msg.phi_ilc,
            safe: msg.flags & COMMAND_SAFE != 0,
            frozen: msg.flags & COMMAND_FROZEN != 0,
            plan: msg.plan[..(msg.plan_len as usize).min(PLAN_TICKS)].to_vec(),
        }
    }
}

#[pymethods]
impl PyCommand {
    fn __repr__(&self) -> String {
        let python = |b: bool| if b { "True" } else { "False" };
        format!(
            "Command(seq={}, voltage={}, safe={}, frozen={})",
            self.seq,
            self.voltage,
            python(self.safe),
            python(self.frozen)
        )
    }
}

/// The scene's PD or ILC-PD law, as the controller daemon runs it.
#[pyclass(name = "Controller", module = "balloon._balloon", frozen)]
pub struct PyController {
    /// Locked for each step: the object is Python's to share between threads.
    session: Mutex<Session>,
    lambda_eq: f64,
}

impl PyController {
    fn session(&self) -> std::sync::MutexGuard<'_, Session> {
        // A step that panicked left a whole session behind: each step
        // changes it in place and completes.
        self.session.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[pymethods]
impl PyController {
    /// The law of `scene` about its equilibrium λ_eq (`ValueError` if the
    /// scene has none to track about).
    #[new]
    fn new(scene: &PyScene) -> PyResult<Self> {
        let scene = &scene.scene;
        let start = job::start(scene).map_err(crate::job_error)?;
        let lambda_eq = start.require_lambda_eq(scene).map_err(crate::job_error)?;
        let law = control::from_scene(scene, lambda_eq);
        Ok(Self {
            session: Mutex::new(Session::new(scene, law, None)),
            lambda_eq,
        })
    }

    /// The answer to `sample`, or None if the sample ends the run.
    fn step(&self, sample: &PySample) -> Option<PyCommand> {
        match self.session().on_sample(&sample.msg) {
            Step::Answer { command, .. } => Some(command.into()),
            Step::End => None,
        }
    }

    /// No sample came within the scene's `safety.sample_timeout`: the safe
    /// voltage (learning stays frozen for a period once samples come back).
    fn timeout(&self) -> PyCommand {
        self.session().on_timeout().into()
    }

    /// The equilibrium stretch the reference oscillates about.
    #[getter]
    fn lambda_eq(&self) -> f64 {
        self.lambda_eq
    }

    /// What ILC-PD has learned, one value per tick of the period (None for PD).
    #[getter]
    fn learned(&self) -> Option<Vec<f64>> {
        self.session().law().learned().map(<[f64]>::to_vec)
    }
}
