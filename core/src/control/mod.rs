//! Controllers: each tick they answer a stretch sample with an input voltage.
//!
//! The paper's laws (section 4): PD (Eqs. 14–16) and ILC-PD (Eqs. 17–19),
//! both clamped to `[0, v_max]` because a negative voltage stretches the
//! balloon just as a positive one does. They run in sampled-data fashion, as
//! they will over the wire: once per tick, the command held until the next.

mod derivative;
mod ilc;
pub mod metrics;
mod pd;
mod q_filter;

pub use derivative::RateEstimator;
pub use ilc::{IlcPd, LearningSchedule};
pub use pd::{Pd, Reference};
pub use q_filter::QFilter;

use crate::model::{Excitation, VoltageLaw};
use crate::scene::{ControlLaw, Scene};
use serde::Serialize;

/// What a controller sees each tick: the sensor's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Tick index since the start of the run.
    pub n: u64,
    /// Dimensionless time of the sample, `n·tick`.
    pub t: f64,
    /// When `lambda1` was read: `t`, or earlier for a reading older
    /// than its tick. The reference is compared with the stretch here.
    pub reading_t: f64,
    pub lambda1: f64,
    /// dλ1/dT where the source measures it; `None` for a plain stretch sensor.
    pub lambda1_dot: Option<f64>,
    /// Whether a learning law may learn from this sample (false around an
    /// outage: what the loop did then was not the law's doing).
    pub learn: bool,
    /// The sensor dropped this reading: `lambda1` is the last good one again,
    /// so it says nothing about the rate (the estimate is carried on).
    pub stale: bool,
}

/// A controller's answer, with the terms that made it (for the trace).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControlTerms {
    /// The clamped input voltage Φ_in.
    pub voltage: f64,
    /// The desired stretch λ1d.
    pub lambda_d: f64,
    /// `e = λ1d − λ1`.
    pub error: f64,
    /// The feedback term `Kp·e + Kd·e'`.
    pub phi_pd: f64,
    /// The learned feed-forward term (0 for PD).
    pub phi_ilc: f64,
    /// Whether this is the safe voltage applied for want of a command.
    pub safe: bool,
}

impl ControlTerms {
    /// The safe voltage, applied when no usable command is at hand.
    pub fn safe(voltage: f64) -> Self {
        Self {
            voltage,
            lambda_d: 0.0,
            error: 0.0,
            phi_pd: 0.0,
            phi_ilc: 0.0,
            safe: true,
        }
    }
}

/// A control law in sampled-data form.
pub trait Controller: Send {
    /// Answer the sample taken at tick `sample.n`; called once per tick, in order.
    fn command(&mut self, sample: &Sample) -> ControlTerms;

    /// What the law has learned, one value per tick of the period (ILC-PD only).
    fn learned(&self) -> Option<&[f64]> {
        None
    }

    /// Take over learned values saved from [`Controller::learned`]; false if
    /// they do not fit this law (it keeps its own then).
    fn restore_learned(&mut self, _memory: &[f64]) -> bool {
        false
    }

    /// Over tick `n` the plant applied `voltage`, not this law's answer to
    /// sample `n` (it held an older command or applied the safe voltage): a
    /// learning law learns from what the balloon received. Called before the
    /// sample after `n` is answered.
    fn replaced(&mut self, _n: u64, _voltage: f64) {}

    /// The voltages this law would apply at the `plan.len()` ticks after
    /// sample `s` (answered with `terms`) if no newer sample came: for a plant
    /// whose next answers are late. The default holds the answer.
    fn plan(&self, _s: &Sample, terms: &ControlTerms, plan: &mut [f64]) {
        plan.fill(terms.voltage);
    }
}

/// The input limits every controller applies: `max(0, ·)`, and `v_max` when set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clamp {
    pub v_max: Option<f64>,
}

impl Clamp {
    /// `v` limited to `[0, v_max]`; a non-finite request becomes 0 (no
    /// voltage rather than an undefined one).
    #[inline]
    pub fn apply(&self, v: f64) -> f64 {
        if !v.is_finite() {
            return 0.0;
        }
        let v = v.max(0.0);
        self.v_max.map_or(v, |max| v.min(max))
    }
}

impl<C: Controller + ?Sized> Controller for Box<C> {
    fn command(&mut self, sample: &Sample) -> ControlTerms {
        (**self).command(sample)
    }
    fn learned(&self) -> Option<&[f64]> {
        (**self).learned()
    }
    fn restore_learned(&mut self, memory: &[f64]) -> bool {
        (**self).restore_learned(memory)
    }
    fn replaced(&mut self, n: u64, voltage: f64) {
        (**self).replaced(n, voltage)
    }
    fn plan(&self, s: &Sample, terms: &ControlTerms, plan: &mut [f64]) {
        (**self).plan(s, terms, plan)
    }
}

/// `control.kind = none` across the wire: the open-loop excitation sampled at
/// each tick and held (in one process, open loop evaluates it continuously instead).
#[derive(Debug, Clone, PartialEq)]
pub struct HeldExcitation {
    pub excitation: Excitation,
    pub reference: Reference,
    pub clamp: Clamp,
    pub tick: f64,
}

impl Controller for HeldExcitation {
    fn command(&mut self, s: &Sample) -> ControlTerms {
        let (lambda_d, _) = self.reference.at(s.reading_t);
        ControlTerms {
            voltage: self.clamp.apply(self.excitation.at(s.t)),
            lambda_d,
            error: lambda_d - s.lambda1,
            phi_pd: 0.0,
            phi_ilc: 0.0,
            safe: false,
        }
    }

    /// The excitation is known ahead: the plan is exact.
    fn plan(&self, s: &Sample, _: &ControlTerms, plan: &mut [f64]) {
        let ahead = self
            .excitation
            .ahead(s.n.saturating_add(1) as f64 * self.tick, self.tick);
        for (v, phi_e) in plan.iter_mut().zip(ahead) {
            *v = self.clamp.apply(phi_e);
        }
    }
}

/// The scene's controller around the equilibrium `lambda_eq` (for
/// `control.kind = none`, the held excitation).
pub fn from_scene(scene: &Scene, lambda_eq: f64) -> Box<dyn Controller> {
    let c = &scene.control;
    let load = &scene.load;
    let reference = Reference::of(scene, lambda_eq);
    let excitation = Excitation {
        dc: load.v_dc,
        ac: load.v_ac,
        omega: load.omega,
    };
    let pd = Pd::new(
        c.kp,
        c.kd,
        reference,
        excitation,
        Clamp { v_max: c.v_max },
        scene.run.tick,
    );
    let pd = match c.rate_filter {
        Some(harmonic) => pd.with_rate_filter(harmonic * load.omega),
        None => pd,
    };
    match scene.control_law() {
        ControlLaw::None => Box::new(HeldExcitation {
            excitation,
            reference,
            clamp: Clamp { v_max: c.v_max },
            tick: scene.run.tick,
        }),
        ControlLaw::Pd => Box::new(pd),
        ControlLaw::IlcPd { period_ticks } => {
            let law =
                IlcPd::new(pd, LearningSchedule::of(scene), period_ticks.get()).with_learning_gain(c.learning_gain);
            // Harmonic k of Ω is bin k of the period's FFT: the cut-off carries over as is.
            match c.q_filter {
                Some(cutoff) => Box::new(law.with_q_filter(cutoff)),
                None => Box::new(law),
            }
        }
    }
}
