//! The unit boundary: where the dimensionless core meets volts and seconds.
//!
//! Hardware speaks SI, the core does not. Every crossing goes through one
//! [`Scales`], so a value that leaves and comes back takes the same two
//! roundings wherever it crosses: that is what keeps `balloon simulate` and
//! the plant daemon's `sim` driver equal bit for bit.

use crate::scene::Scene;

/// Seconds per unit of time and volts per unit of voltage of a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scales {
    /// `t0 = R1·sqrt(ρ1/μ1)`, s.
    pub seconds: f64,
    /// `Φ0 = H1·sqrt(μ1/ε)`, V.
    pub volts: f64,
}

impl Scales {
    pub fn of(scene: &Scene) -> Self {
        Self {
            seconds: scene.time_unit_seconds(),
            volts: scene.voltage_unit_volts(),
        }
    }

    pub fn to_volts(&self, v: f64) -> f64 {
        v * self.volts
    }

    pub fn from_volts(&self, volts: f64) -> f64 {
        volts / self.volts
    }

    pub fn to_seconds(&self, t: f64) -> f64 {
        t * self.seconds
    }

    /// A stretch rate dλ1/dT in 1/s.
    pub fn rate_to_si(&self, rate: f64) -> f64 {
        rate / self.seconds
    }

    pub fn rate_from_si(&self, per_second: f64) -> f64 {
        per_second * self.seconds
    }

    /// A voltage as it arrives after a trip to volts and back.
    pub fn voltage_round_trip(&self, v: f64) -> f64 {
        self.from_volts(self.to_volts(v))
    }

    /// A stretch rate as it arrives after a trip to 1/s and back.
    pub fn rate_round_trip(&self, rate: f64) -> f64 {
        self.rate_from_si(self.rate_to_si(rate))
    }
}
