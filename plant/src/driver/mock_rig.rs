//! `mock-rig`: another driver (the model, in practice) seen through the
//! imperfections of a real rig ([`balloon_core::rig`]): a stretch sensor
//! with noise, a resolution, a delay and dropped readings, and an amplifier
//! with a saturation and a slew-rate limit. The same [`Rig`] runs between
//! the model and the controller in the in-process engine, so a study of the
//! rig's keys gives what a lockstep launch of this driver gives.

use super::{Driver, DriverError, Reading};
use balloon_core::model::State;
use balloon_core::rig::Rig;

pub struct MockRig<D> {
    inner: D,
    rig: Rig,
    safe_volts: f64,
}

impl<D: Driver> MockRig<D> {
    /// `inner` behind `rig`, whose amplifier goes to `safe_volts` on activation.
    pub fn new(inner: D, rig: Rig, safe_volts: f64) -> Self {
        Self { inner, rig, safe_volts }
    }

    pub fn inner(&self) -> &D {
        &self.inner
    }
}

impl<D: Driver> Driver for MockRig<D> {
    fn activate(&mut self) -> Result<(), DriverError> {
        self.inner.activate()?;
        self.rig.settle(self.safe_volts);
        Ok(())
    }

    fn read(&mut self) -> Result<Reading, DriverError> {
        Ok(self.rig.sense(self.inner.read()?))
    }

    fn write(&mut self, volts: f64) -> Result<f64, DriverError> {
        let applied = self.inner.write(self.rig.amplify(volts))?;
        self.rig.settle(applied);
        Ok(applied)
    }

    /// The safe voltage goes on at once, past the slew limit and the
    /// saturation: a real amplifier's disable input switches its output
    /// stage to the discharge path rather than ramping it.
    fn deactivate(&mut self) -> Result<f64, DriverError> {
        let left = self.inner.deactivate()?;
        self.rig.settle(left);
        Ok(left)
    }

    fn truth(&self) -> Option<State> {
        self.inner.truth()
    }

    fn truth_ahead(&self, dt: f64) -> Option<State> {
        self.inner.truth_ahead(dt)
    }
}
