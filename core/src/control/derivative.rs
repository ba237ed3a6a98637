//! Estimating dλ1/dT from stretch samples alone, as a real stretch sensor
//! gives them.
//!
//! Second-order backward difference `(3λn − 4λn−1 + λn−2)/(2h)`: exact for
//! quadratics, error `h²·λ'''/3`, and no half-tick lag, unlike the first-order
//! difference `(λn − λn−1)/h` whose O(h) error is a delay of half a tick —
//! phase lag inside the loop that the derivative gain then amplifies. The price
//! is noise: white sensor noise of deviation σ reaches the estimate as
//! `σ·sqrt(26)/(2h)` instead of `σ·sqrt(2)/h` (a 1.8× larger gain): at
//! `h = 0.01` a sensor noise of 1e-4 becomes a rate noise of 0.025, which the
//! derivative gain turns into voltage noise. `control.rate_filter` puts a
//! first-order low-pass after the difference, `y ← y + α·(r − y)` with
//! `α = 1 − exp(−ω_c·h)`: it divides white noise's deviation by about
//! `sqrt(2/(ω_c·h))` at the price of a lag `atan(Ω/ω_c)` at the excitation's
//! frequency (5.7° for `ω_c = 10·Ω`), which the learning then compensates.
//! The first sample assumes rest (every scene starts at rest unless
//! `initial.lambda1_dot` says otherwise); the second uses the first-order
//! difference.
//!
//! The spacing is that of the instants the stretches were measured at, not
//! of the ticks: a DAQ box's readings are taken a varying fraction of a tick
//! after the tick that asked for them (0.1–0.3 ms of a 1.2 ms tick through
//! Modbus on loopback), and differencing them as if they were a tick apart
//! makes the rate wrong by that fraction, which the derivative gain then
//! feeds back. A reading of its own tick (a model, a mock rig) has an offset
//! of exactly 0 and the spacing is the ticks' to the bit.

/// Rate from the last three stretch samples, low-passed when a cut-off is
/// set.
///
/// A tick without a new stretch (the sensor dropped it) does not enter the
/// difference: the next real sample is differenced against the last two real
/// ones over the ticks that actually separate them (the three-point backward
/// difference on an uneven grid, exact for quadratics as the even one is).
/// An earlier version filled the gap with the stretch its own estimate
/// predicted; with every other reading dropped, as a link slower than the
/// tick gives, that made each estimate minus twice the one before, an error
/// doubling at every reading, and the loop diverged within a few dozen ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct RateEstimator {
    tick: f64,
    /// The last two real stretch samples, newest first.
    history: [f64; 2],
    /// How far from its tick's instant each of `history` was measured.
    offsets: [f64; 2],
    /// Ticks between the two samples of `history`.
    gap: u32,
    /// Ticks from the newest sample of `history` to the next one.
    since: u32,
    seen: u8,
    /// The last estimate returned.
    last: f64,
    /// `(ω_c, filtered rate)` of the low-pass, if any.
    low_pass: Option<(f64, f64)>,
}

impl RateEstimator {
    pub fn new(tick: f64) -> Self {
        Self {
            tick,
            history: [0.0; 2],
            offsets: [0.0; 2],
            gap: 1,
            since: 1,
            seen: 0,
            last: 0.0,
            low_pass: None,
        }
    }

    /// Low-pass the estimate with cut-off `omega_c` (rad per unit time).
    pub fn with_low_pass(mut self, omega_c: f64) -> Self {
        self.low_pass = Some((omega_c, 0.0));
        self
    }

    /// Take the newest sample, measured `offset` from its tick's instant
    /// (`reading_t − t`: 0 for a reading of its own tick, negative for an
    /// older one), and return the rate estimate at its instant.
    pub fn update(&mut self, lambda: f64, offset: f64) -> f64 {
        let [prev, prev2] = self.history;
        let [off1, off2] = self.offsets;
        // `+ 0.0` leaves a tick multiple as it is: on the tick grid the
        // spacing is bit for bit the ticks'.
        let h1 = f64::from(self.gap) * self.tick + (off1 - off2);
        let h2 = f64::from(self.since) * self.tick + (offset - off1);
        if self.seen > 0 && h2 <= 0.0 {
            // Measured no later than the last one (a delayed sensor showing
            // its first stretch again): no news of the rate.
            return self.hold();
        }
        let rate = match self.seen {
            0 => 0.0,
            1 => (lambda - prev) / h2,
            // Even spacing, in the even formula's own operation order.
            _ if h1 == h2 => (3.0 * lambda - 4.0 * prev + prev2) / (2.0 * h2),
            _ => {
                let h = h1 + h2;
                lambda * (2.0 * h2 + h1) / (h2 * h) - prev * h / (h1 * h2) + prev2 * h2 / (h1 * h)
            }
        };
        self.history = [lambda, prev];
        self.offsets = [offset, off1];
        self.gap = self.since;
        self.since = 1;
        self.seen = self.seen.saturating_add(1).min(2);
        self.last = match &mut self.low_pass {
            None => rate,
            Some((omega_c, filtered)) => {
                // The filter steps over the whole gap since the last sample.
                let alpha = 1.0 - (-*omega_c * h2).exp();
                *filtered += alpha * (rate - *filtered);
                *filtered
            }
        };
        self.last
    }

    /// A tick without a new stretch (the sensor dropped it): the last
    /// estimate is held, and the next sample is differenced over the gap.
    pub fn hold(&mut self) -> f64 {
        if self.seen > 0 {
            self.since = self.since.saturating_add(1);
        }
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_for_quadratics() {
        let h = 0.1;
        let mut est = RateEstimator::new(h);
        let f = |t: f64| 1.0 + 2.0 * t - 3.0 * t * t;
        let mut last = 0.0;
        for n in 0..10 {
            last = est.update(f(n as f64 * h), 0.0);
        }
        let t = 9.0 * h;
        assert!((last - (2.0 - 6.0 * t)).abs() < 1e-12);
    }

    #[test]
    fn the_low_pass_lags_a_sine_by_its_phase_and_divides_white_noise() {
        let (h, omega, omega_c) = (0.01, 0.5, 5.0);
        let mut est = RateEstimator::new(h).with_low_pass(omega_c);
        // Past the transient, the filtered rate of sin(ωt) is
        // ω·|H|·cos(ωt − φ) with |H| = 1/sqrt(1 + (ω/ω_c)²), φ = atan(ω/ω_c).
        let (gain, phase) = (1.0 / (1.0 + (omega / omega_c).powi(2)).sqrt(), (omega / omega_c).atan());
        let mut worst: f64 = 0.0;
        for n in 0..20_000 {
            let t = n as f64 * h;
            let r = est.update((omega * t).sin(), 0.0);
            if t > 20.0 {
                worst = worst.max((r - omega * gain * (omega * t - phase).cos()).abs());
            }
        }
        // The discrete filter and the backward difference deviate from the
        // continuous response by O(ω_c·h) of the amplitude.
        assert!(worst < 0.03 * omega, "worst {worst}");
        // Alternating ±σ (the highest frequency) is attenuated to α·σ·4/(2 − α)/h order.
        let mut est = RateEstimator::new(h).with_low_pass(omega_c);
        let mut raw = RateEstimator::new(h);
        let (mut a, mut b): (f64, f64) = (0.0, 0.0);
        for n in 0..1000 {
            let x = if n % 2 == 0 { 1e-4 } else { -1e-4 };
            a = a.max(est.update(x, 0.0).abs());
            b = b.max(raw.update(x, 0.0).abs());
        }
        assert!(a < 0.05 * b, "filtered {a}, raw {b}");
    }

    #[test]
    fn a_held_tick_carries_the_rate_of_a_line_exactly() {
        let h = 0.1;
        let (mut est, mut gapped) = (RateEstimator::new(h), RateEstimator::new(h));
        let f = |n: usize| 2.0 + 0.5 * n as f64 * h;
        for n in 0..20 {
            let exact = est.update(f(n), 0.0);
            let held = if n == 10 || n == 11 {
                gapped.hold()
            } else {
                gapped.update(f(n), 0.0)
            };
            if n > 2 {
                assert!((held - exact).abs() < 1e-12, "tick {n}: {held} vs {exact}");
            }
        }
    }

    #[test]
    fn uneven_gaps_are_exact_for_quadratics() {
        let h = 0.5;
        let f = |n: usize| 1.8 + 0.3 * n as f64 * h - 0.07 * (n as f64 * h).powi(2);
        let df = |n: usize| 0.3 - 0.14 * n as f64 * h;
        let mut est = RateEstimator::new(h);
        // Readings at ticks 0, 1, 3, 4, 7, 9, 10: gaps of 1, 2, 1, 3, 2, 1.
        let fresh = [0, 1, 3, 4, 7, 9, 10];
        for n in 0..=10 {
            if fresh.contains(&n) {
                let r = est.update(f(n), 0.0);
                if n >= 3 {
                    assert!((r - df(n)).abs() < 1e-12, "tick {n}: {r} vs {}", df(n));
                }
            } else {
                est.hold();
            }
        }
    }

    #[test]
    fn readings_off_their_ticks_are_differenced_over_their_real_spacing() {
        // A box's readings, taken 0.1–0.3 of a tick after their ticks, with
        // one dropped: the estimate is the quadratic's exact rate where each
        // was taken. Differenced as if a tick apart, it is off by about the
        // jitter's share of the rate (asserted below, so the case can tell).
        let h = 0.5;
        let f = |t: f64| 1.8 + 0.3 * t - 0.07 * t * t;
        let df = |t: f64| 0.3 - 0.14 * t;
        let jitter = [0.1, 0.3, 0.15, 0.25, 0.1, 0.2, 0.3, 0.12];
        let (mut est, mut naive) = (RateEstimator::new(h), RateEstimator::new(h));
        let mut naive_worst: f64 = 0.0;
        for (n, j) in jitter.iter().enumerate() {
            if n == 4 {
                est.hold();
                naive.hold();
                continue;
            }
            let offset = -h * (1.0 - j);
            let t = n as f64 * h + offset;
            let r = est.update(f(t), offset);
            let r0 = naive.update(f(t), 0.0);
            if n >= 2 {
                assert!((r - df(t)).abs() < 1e-12, "tick {n}: {r} vs {}", df(t));
                naive_worst = naive_worst.max((r0 - df(t)).abs());
            }
        }
        assert!(naive_worst > 0.05, "{naive_worst}");
    }

    #[test]
    fn a_reading_of_the_same_instant_again_holds_the_estimate() {
        // A sensor two ticks late shows its first stretch at ticks 0–2.
        let h = 0.5;
        let mut est = RateEstimator::new(h);
        let f = |t: f64| 1.8 + 0.2 * t;
        for n in 0..8 {
            let t = (n as f64 - 2.0).max(0.0) * h;
            let r = est.update(f(t), t - n as f64 * h);
            assert!(r.is_finite(), "tick {n}: {r}");
            if n >= 5 {
                assert!((r - 0.2).abs() < 1e-12, "tick {n}: {r}");
            }
        }
    }

    #[test]
    fn with_every_other_reading_dropped_an_error_leaves_after_three_readings() {
        // A sensor error of 1e-3 in one reading of a balloon at rest, with
        // every other tick dropped (a link that needs two ticks per reading).
        // The estimate is a difference of the last three readings, so the
        // error is gone once three clean ones followed; filling the gaps with
        // the estimate's own prediction made each estimate −2× the one before.
        let mut est = RateEstimator::new(0.5);
        let mut worst_after: f64 = 0.0;
        for n in 0..40 {
            if n % 2 == 1 {
                est.hold();
                continue;
            }
            let r = est.update(if n == 10 { 1.801 } else { 1.8 }, 0.0);
            if n >= 16 {
                worst_after = worst_after.max(r.abs());
            }
        }
        // Rounding of 3·1.8 − 4·1.8 + 1.8 aside; the old estimator reached 74.
        assert!(worst_after < 1e-15, "{worst_after}");
    }

    #[test]
    fn second_order_on_a_sine() {
        let err = |h: f64| {
            let mut est = RateEstimator::new(h);
            let n = (1.0 / h).round() as usize;
            let mut last = 0.0;
            for i in 0..=n {
                last = est.update((i as f64 * h).sin(), 0.0);
            }
            (last - 1f64.cos()).abs()
        };
        let ratio = err(0.01) / err(0.005);
        assert!((3.8..4.2).contains(&ratio), "ratio {ratio}");
    }
}
