//! From the measured numbers to a name: periodic (with its period),
//! quasi-periodic, chaotic, diverged; and whether a slow envelope (beating)
//! is present. The rule and where it can be wrong: docs/dynamics.md.

use balloon_core::model::State;
use balloon_core::spectrum::{self, Complex};
use serde::Serialize;

/// The longest period, in excitation periods, looked for.
pub const MAX_PERIOD: usize = 64;
/// Poincaré points that must repeat for a period to be accepted.
const PERIODIC_WINDOW: usize = 128;
/// Two Poincaré points are "the same" within this, relative to `1 + |x|`
/// per coordinate: far above the integrator's error (rtol 1e-9), far below
/// any quasi-periodic drift over 128 periods.
const PERIODIC_TOLERANCE: f64 = 1e-6;
/// An exponent above this, per excitation period (λ·2π/Ω), is growth.
pub const CHAOTIC_EXPONENT_PER_PERIOD: f64 = 0.01;
/// ... provided the tangent grew by more than `e^20` over the measured run:
/// along a regular orbit it grows at most like a power of T, and its
/// logarithm wanders by a few units, which over a short run is a sizeable
/// finite-time "exponent".
pub const CHAOTIC_LOG_GROWTH: f64 = 20.0;
/// K above this is the 0-1 test's verdict "chaotic" (ChaosTools' threshold).
pub const CHAOTIC_K: f64 = 0.5;
/// The per-period amplitude of λ1 must vary by at least this share of its
/// mean for its envelope to count as a beat rather than a ripple.
const BEATING_MIN_DEPTH: f64 = 0.2;

/// The sign of a measured exponent, with its resolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sign {
    Positive,
    /// Within the resolution of zero.
    Zero,
    Negative,
}

/// The sign of an exponent of `per_period` per excitation period measured
/// over `periods`: it must exceed [`CHAOTIC_EXPONENT_PER_PERIOD`] in size
/// and its growth (or decay) over the run [`CHAOTIC_LOG_GROWTH`].
pub fn sign(per_period: f64, periods: usize) -> Sign {
    let clear =
        per_period.abs() > CHAOTIC_EXPONENT_PER_PERIOD && (per_period * periods as f64).abs() > CHAOTIC_LOG_GROWTH;
    match (clear, per_period > 0.0) {
        (false, _) => Sign::Zero,
        (true, true) => Sign::Positive,
        (true, false) => Sign::Negative,
    }
}

/// The kind of response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    Periodic,
    QuasiPeriodic,
    Chaotic,
    Diverged,
}

impl Kind {
    /// The name written in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Periodic => "periodic",
            Self::QuasiPeriodic => "quasi-periodic",
            Self::Chaotic => "chaotic",
            Self::Diverged => "diverged",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Classification {
    pub kind: Kind,
    /// Periodic: the period in excitation periods.
    pub period: Option<usize>,
    pub beating: bool,
    /// Beating: the envelope's period in excitation periods.
    pub envelope_period: Option<f64>,
    /// Whether the exponent and K point the same way (both above or both
    /// below their thresholds).
    pub indicators_agree: bool,
}

impl Classification {
    /// A run that diverged.
    pub fn diverged() -> Self {
        Self {
            kind: Kind::Diverged,
            period: None,
            beating: false,
            envelope_period: None,
            indicators_agree: true,
        }
    }
}

/// Classify a response from its Poincaré section (one point per measured
/// period), its exponent per excitation period, its K and the amplitude
/// `max λ1 − min λ1` of each measured period.
pub fn classify(section: &[State], exponent_per_period: f64, k: f64, amplitudes: &[f64]) -> Classification {
    let grows = sign(exponent_per_period, section.len()) == Sign::Positive;
    let diffuses = k > CHAOTIC_K;
    let indicators_agree = grows == diffuses;
    let regular = |kind, period| Classification {
        kind,
        period,
        beating: false,
        envelope_period: None,
        indicators_agree,
    };
    if let Some(p) = period(section) {
        return regular(Kind::Periodic, Some(p));
    }
    if grows && diffuses {
        return regular(Kind::Chaotic, None);
    }
    let envelope = envelope(amplitudes);
    Classification {
        kind: Kind::QuasiPeriodic,
        period: None,
        beating: envelope.is_some(),
        envelope_period: envelope,
        indicators_agree,
    }
}

/// The smallest `p ≤ MAX_PERIOD` with `x(k + p) = x(k)` over the section's
/// last points.
pub fn period(section: &[State]) -> Option<usize> {
    let n = section.len();
    (1..=MAX_PERIOD).find(|&p| {
        n >= PERIODIC_WINDOW + p
            && (n - PERIODIC_WINDOW..n).all(|k| {
                let (a, b) = (section[k], section[k - p]);
                (0..2).all(|i| (a[i] - b[i]).abs() <= PERIODIC_TOLERANCE * (1.0 + a[i].abs()))
            })
    })
}

/// The envelope of a quasi-periodic response, in excitation periods: the
/// strongest period of the per-period amplitudes, when they vary by at
/// least [`BEATING_MIN_DEPTH`] of their mean. Sampled once a period, an
/// envelope frequency `f` cannot be told from `1 − f`: the slower alias is
/// reported, so the envelope period is at least 2.
pub fn envelope(amplitudes: &[f64]) -> Option<f64> {
    let n = amplitudes.len();
    if n < 16 {
        return None;
    }
    let (lo, hi) = amplitudes
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let mean = amplitudes.iter().sum::<f64>() / n as f64;
    if hi - lo < BEATING_MIN_DEPTH * mean {
        return None;
    }
    // A Hann window keeps a strong line from leaking into its neighbours.
    let mut buf: Vec<Complex<f64>> = amplitudes
        .iter()
        .enumerate()
        .map(|(j, &v)| {
            let w = 0.5 - 0.5 * (2.0 * std::f64::consts::PI * j as f64 / (n - 1) as f64).cos();
            Complex::new((v - mean) * w, 0.0)
        })
        .collect();
    spectrum::forward(&mut buf);
    let power: Vec<f64> = buf[..n / 2 + 1].iter().map(|c| c.norm_sqr()).collect();
    let peak = (1..power.len()).max_by(|&a, &b| power[a].total_cmp(&power[b]))?;
    // Parabolic interpolation of the log power around the peak bin.
    let shift = if peak + 1 < power.len() {
        let (a, b, c) = (power[peak - 1].ln(), power[peak].ln(), power[peak + 1].ln());
        let denom = a - 2.0 * b + c;
        if denom.is_finite() && denom != 0.0 {
            (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    let periods = n as f64 / (peak as f64 + shift);
    periods.is_finite().then_some(periods)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_smallest_period() {
        let cycle = [State::new(1.0, 0.1), State::new(2.0, -0.1), State::new(1.5, 0.0)];
        let section: Vec<State> = (0..300).map(|k| cycle[k % 3]).collect();
        assert_eq!(period(&section), Some(3));
        let drifting: Vec<State> = (0..300).map(|k| State::new((k as f64 * 0.7).sin(), 0.0)).collect();
        assert_eq!(period(&drifting), None);
    }

    #[test]
    fn envelope_of_a_modulated_amplitude() {
        // Amplitudes 1 + 0.5·cos(2πk/7.5): a beat of 7.5 periods.
        let beat: Vec<f64> = (0..1000)
            .map(|k| 1.0 + 0.5 * (2.0 * std::f64::consts::PI * k as f64 / 7.5).cos())
            .collect();
        let e = envelope(&beat).unwrap();
        assert!((e - 7.5).abs() < 0.01, "{e}");
        // A ripple of 5 % is no beat.
        let ripple: Vec<f64> = beat.iter().map(|a| 1.0 + 0.1 * (a - 1.0)).collect();
        assert_eq!(envelope(&ripple), None);
    }
}
