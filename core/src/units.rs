//! The unit boundary: where the dimensionless core meets volts and seconds.
//!
//! Hardware speaks SI, the core does not. Every crossing goes through one
//! [`Scales`], so a value that leaves and comes back takes the same two
//! roundings wherever it crosses: that is what keeps `balloon simulate` and
//! the plant daemon's `model` driver equal bit for bit.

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

/// An instant of the core's time, printed at the precision it carries: a
/// tick's instant is `n · tick`, exact to about 1e-13 of itself, so its last
/// digits are rounding (`175.17000000000002`). Twelve significant digits,
/// trailing zeros dropped: `175.17`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Time(pub f64);

impl std::fmt::Display for Time {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const DIGITS: i32 = 12;
        let t = self.0;
        if !t.is_finite() || t == 0.0 {
            return write!(f, "{t}");
        }
        let decimals = (DIGITS - 1 - t.abs().log10().floor() as i32).max(0) as usize;
        let text = format!("{t:.decimals$}");
        let text = if text.contains('.') {
            text.trim_end_matches('0').trim_end_matches('.')
        } else {
            &text
        };
        f.write_str(text)
    }
}

#[cfg(test)]
mod tests {
    use super::Time;

    #[test]
    fn an_instant_prints_at_the_precision_it_carries() {
        let shown = |t: f64| Time(t).to_string();
        assert_eq!(shown(17517.0 * 0.01), "175.17");
        assert_eq!(17517.0 * 0.01, 175.17000000000002, "the rounding this is for");
        assert_eq!(shown(0.0), "0");
        assert_eq!(shown(1000.0), "1000");
        assert_eq!(shown(0.05), "0.05");
        assert_eq!(shown(3.0 * 0.1), "0.3");
        assert_eq!(shown(-2.5), "-2.5");
        assert_eq!(shown(1234567.891), "1234567.891");
        assert_eq!(shown(1.0e-7 * 3.0), "0.0000003");
        assert_eq!(shown(f64::NAN), "NaN");
        // What it drops is below 1e-11 of the value.
        for t in [0.123456789012345, 98765.4321012345, 7.0 / 3.0] {
            let back: f64 = shown(t).parse().unwrap();
            assert!((back - t).abs() <= 1e-11 * t.abs(), "{t} → {back}");
        }
    }
}
