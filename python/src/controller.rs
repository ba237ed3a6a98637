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
    msg: SampleMsg,
}

#[pymethods]
impl PySample {
    /// `lambda1_dot`: a measured rate (None: the controller estimates it,
    /// if the scene's derivative source is not `measured`). `reading_t`: when
    /// the stretch was read, if before `t`. `applied_voltage`: what the plant
    /// applied over the tick before when it was not the last answer (a held
    /// command, the safe voltage), with `applied_seq` the command it held.
    /// `stale`: the sensor dropped this reading (the stretch is the last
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
        let msg = SampleMsg::new(seq, t, lambda1, lambda1_dot, flags, applied);
        Self {
            msg: msg.reading_at(reading_t.unwrap_or(t)),
        }
    }

    #[getter]
    fn seq(&self) -> u64 {
        self.msg.seq
    }
    #[getter]
    fn t(&self) -> f64 {
        self.msg.t
    }
    #[getter]
    fn lambda1(&self) -> f64 {
        self.msg.lambda1
    }
    #[getter]
    fn lambda1_dot(&self) -> Option<f64> {
        self.msg.rate()
    }
    #[getter]
    fn reading_t(&self) -> f64 {
        self.msg.reading_t
    }

    fn __repr__(&self) -> String {
        format!(
            "Sample(seq={}, t={}, lambda1={}, flags={})",
            self.msg.seq, self.msg.t, self.msg.lambda1, self.msg.flags
        )
    }
}

/// The controller's answer to a sample.
#[pyclass(name = "Command", module = "balloon._balloon", frozen)]
pub struct PyCommand {
    msg: CommandMsg,
}

#[pymethods]
impl PyCommand {
    /// The sample it answers.
    #[getter]
    fn seq(&self) -> u64 {
        self.msg.seq
    }
    #[getter]
    fn t(&self) -> f64 {
        self.msg.t
    }
    /// The input voltage to apply until the next command, clamped to `[0, v_max]`.
    #[getter]
    fn voltage(&self) -> f64 {
        self.msg.voltage
    }
    /// The desired stretch λ1d (NaN for the safe voltage).
    #[getter]
    fn lambda_d(&self) -> f64 {
        self.msg.lambda_d
    }
    /// `λ1d − λ1`.
    #[getter]
    fn error(&self) -> f64 {
        self.msg.error
    }
    /// The feedback term.
    #[getter]
    fn phi_pd(&self) -> f64 {
        self.msg.phi_pd
    }
    /// The learned feed-forward term.
    #[getter]
    fn phi_ilc(&self) -> f64 {
        self.msg.phi_ilc
    }
    /// The safe voltage, not the law's (a sample the law cannot use, a timeout).
    #[getter]
    fn safe(&self) -> bool {
        self.msg.flags & COMMAND_SAFE != 0
    }
    /// Learning is frozen at this sample (after an outage or a restart).
    #[getter]
    fn frozen(&self) -> bool {
        self.msg.flags & COMMAND_FROZEN != 0
    }
    /// The voltages for the ticks after this one should no newer command come
    /// (realtime scenes only; empty in lockstep).
    #[getter]
    fn plan(&self) -> Vec<f64> {
        self.msg.plan[..(self.msg.plan_len as usize).min(PLAN_TICKS)].to_vec()
    }

    fn __repr__(&self) -> String {
        format!(
            "Command(seq={}, voltage={}, safe={}, frozen={})",
            self.msg.seq,
            self.msg.voltage,
            self.safe(),
            self.frozen()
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
            Step::Answer { command, .. } => Some(PyCommand { msg: command }),
            Step::End => None,
        }
    }

    /// No sample came within the scene's `safety.sample_timeout`: the safe
    /// voltage (learning stays frozen for a period once samples come back).
    fn timeout(&self) -> PyCommand {
        PyCommand {
            msg: self.session().on_timeout(),
        }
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
