//! `model`: the balloon model as a device. Reading n integrates the tick
//! before it under the voltage written last; the readings are exact and
//! carry λ1', as the paper's controller assumes.

use super::{Driver, DriverError, ReadStatus, Reading};
use balloon_core::integrate::{Integrator, StepCounts};
use balloon_core::model::Held;
use balloon_core::model::{Dynamics, State};
use balloon_core::tick;
use balloon_core::units::Scales;

pub struct ModelDriver<M, I> {
    model: M,
    integrator: I,
    scales: Scales,
    tick: f64,
    safe_volts: f64,
    x: State,
    /// Ticks integrated so far.
    n: u64,
    /// The voltage held over the next tick, dimensionless.
    applied: f64,
    /// Whether the next read starts a new tick (every read but the first).
    started: bool,
}

impl<M: Dynamics, I: Integrator> ModelDriver<M, I> {
    pub fn new(model: M, integrator: I, x0: State, tick: f64, scales: Scales, safe_volts: f64) -> Self {
        Self {
            model,
            integrator,
            scales,
            tick,
            safe_volts,
            x: x0,
            n: 0,
            applied: scales.from_volts(safe_volts),
            started: false,
        }
    }

    /// The integrator's work so far.
    pub fn counts(&self) -> StepCounts {
        self.integrator.counts()
    }

    /// The model's stretch limit (∞ for neo-Hookean).
    pub fn stretch_limit(&self) -> f64 {
        self.model.stretch_limit()
    }
}

impl<M: Dynamics, I: Integrator + Clone> Driver for ModelDriver<M, I> {
    fn activate(&mut self) -> Result<(), DriverError> {
        self.write(self.safe_volts).map(|_| ())
    }

    fn read(&mut self) -> Result<Reading, DriverError> {
        if self.started {
            let t = self.n as f64 * self.tick;
            let law = Held(self.applied);
            self.x = tick::advance(&self.model, &mut self.integrator, law, t, self.x, self.tick)?;
            self.n += 1;
        }
        self.started = true;
        Ok(Reading {
            stretch: self.x[0],
            stretch_rate: Some(self.scales.rate_to_si(self.x[1])),
            time: self.scales.to_seconds(self.n as f64 * self.tick),
            status: ReadStatus::Fresh,
        })
    }

    fn write(&mut self, volts: f64) -> Result<f64, DriverError> {
        self.applied = self.scales.from_volts(volts);
        Ok(volts)
    }

    fn deactivate(&mut self) -> Result<f64, DriverError> {
        self.write(self.safe_volts)
    }

    fn truth(&self) -> Option<State> {
        Some(self.x)
    }

    fn truth_ahead(&self, dt: f64) -> Option<State> {
        let t = self.n as f64 * self.tick;
        let mut copy = self.integrator.clone();
        tick::advance(&self.model, &mut copy, Held(self.applied), t, self.x, dt).ok()
    }
}
