//! Voltage as a function of time over one tick.

/// The dimensionless voltage applied at time `t` within a tick.
pub trait VoltageLaw: Copy {
    fn at(&self, t: f64) -> f64;
}

/// The open-loop excitation `Φ(T) = v_dc + v_ac·sin(ΩT)`, paper Eq. (12).
/// Evaluated inside the integrator's stages: holding it per tick would cut
/// RK4 to first order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excitation {
    pub dc: f64,
    pub ac: f64,
    pub omega: f64,
}

impl VoltageLaw for Excitation {
    #[inline(always)]
    fn at(&self, t: f64) -> f64 {
        self.dc + self.ac * (self.omega * t).sin()
    }
}

/// A command held constant over the tick, as an amplifier holds its last input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held(pub f64);

impl VoltageLaw for Held {
    #[inline(always)]
    fn at(&self, _t: f64) -> f64 {
        self.0
    }
}
