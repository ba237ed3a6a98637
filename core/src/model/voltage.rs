//! The model's input: the voltage as a function of time over one tick, the
//! paper's open-loop excitation (Eq. 12) or a command held over the tick.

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

impl Excitation {
    /// The excitation at `t0`, `t0 + dt`, `t0 + 2·dt`, … by rotating one
    /// `sin_cos` (a command's plan takes 128 of them within the round trip;
    /// the rotation drifts by about 1e-16 a step).
    pub fn ahead(&self, t0: f64, dt: f64) -> impl Iterator<Item = f64> + '_ {
        let (mut s, mut c) = (self.omega * t0).sin_cos();
        let (ds, dc) = (self.omega * dt).sin_cos();
        std::iter::repeat_with(move || {
            let v = self.dc + self.ac * s;
            (s, c) = (s * dc + c * ds, c * dc - s * ds);
            v
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rotated_excitation_is_the_excitation() {
        let e = Excitation {
            dc: 0.1,
            ac: 0.05,
            omega: std::f64::consts::TAU / 50.0,
        };
        for (k, v) in e.ahead(123.4, 0.1).take(128).enumerate() {
            let exact = e.at(123.4 + k as f64 * 0.1);
            assert!((v - exact).abs() < 1e-15, "k = {k}: {v} vs {exact}");
        }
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
