//! The hardware interface of the plant daemon, in the shape of ros2_control's
//! `SystemInterface`: the loop activates a driver, then each tick reads a
//! measurement and writes a voltage, each returning a result, and at the end
//! (or on any failure) deactivates it, which always leaves the safe voltage
//! applied.
//!
//! Units at this boundary are SI — volts, seconds, 1/s — as a real amplifier
//! and stretch sensor speak them; the loop converts with the scene's
//! [`Scales`](balloon_core::units::Scales) and stays dimensionless. Drivers:
//! [`model`] (the model as a device), [`mock_rig`] (the model behind an imperfect sensor
//! and amplifier), [`replay`] (a recorded trace). `docs/drivers.md` tells how
//! to write one for a real rig.

pub mod mock_rig;
pub mod modbus;
pub mod model;
pub mod replay;

use balloon_core::model::State;
use balloon_core::tick::ModelStop;

/// A driver's measurement, the same type as the in-process rig's.
pub use balloon_core::rig::{ReadStatus, Reading};

/// Why a driver could not go on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// A simulated balloon left the model's domain.
    #[error(transparent)]
    Model(#[from] ModelStop),
    /// The device failed (lost the sensor, the amplifier tripped, ...).
    #[error("{0}")]
    Device(String),
}

/// A plant the loop can drive: a model or a real rig.
pub trait Driver {
    /// Bring the device up with the safe voltage applied.
    fn activate(&mut self) -> Result<(), DriverError>;
    /// In realtime, before each `read`: when the loop's clock meant the tick
    /// to start. A driver that stamps its readings on the wall clock counts
    /// their time from it, so that a tick the loop starts late does not make
    /// its reading look older than it is.
    fn due(&mut self, _at: std::time::Instant) {}
    /// The measurement at the start of the tick. Time moves on between reads
    /// by one tick (a simulated device advances itself; a real one is read
    /// when the loop's clock says so).
    fn read(&mut self) -> Result<Reading, DriverError>;
    /// Apply `volts` until the next write; returns the voltage the device
    /// applies, as far as it knows (after saturation and slew limits).
    fn write(&mut self, volts: f64) -> Result<f64, DriverError>;
    /// Apply the safe voltage and stop; returns the voltage left applied.
    /// Called once at the end of every run, also after a failure.
    fn deactivate(&mut self) -> Result<f64, DriverError>;
    /// The exact state of a simulated device, in the core's units, for the
    /// trace; `None` for a real one (it only has its readings).
    fn truth(&self) -> Option<State> {
        None
    }
    /// A simulated device's exact state `dt` after the last read under the
    /// voltage written since, without advancing it: the Poincaré section at
    /// instants between ticks. `None` for a real one (the plant then takes
    /// the next tick's sample).
    fn truth_ahead(&self, _dt: f64) -> Option<State> {
        None
    }
}
