//! Estimating dλ1/dT from stretch samples alone, as a real stretch sensor
//! gives them.
//!
//! Second-order backward difference `(3λn − 4λn−1 + λn−2)/(2h)`: exact for
//! quadratics, error `h²·λ'''/3`, and no half-tick lag, unlike the first-order
//! difference `(λn − λn−1)/h` whose O(h) error is a delay of half a tick —
//! phase lag inside the loop that the derivative gain then amplifies. The price
//! is noise: white sensor noise of deviation σ reaches the estimate as
//! `σ·sqrt(26)/(2h)` instead of `σ·sqrt(2)/h` (a 1.8× larger gain), which the
//! learning filter of a later issue addresses. The first sample assumes rest
//! (every scene starts at rest unless `initial.lambda1_dot` says otherwise);
//! the second uses the first-order difference.

/// Rate from the last three stretch samples, one tick apart.
#[derive(Debug, Clone, PartialEq)]
pub struct RateEstimator {
    tick: f64,
    history: [f64; 2],
    seen: u8,
}

impl RateEstimator {
    pub fn new(tick: f64) -> Self {
        Self {
            tick,
            history: [0.0; 2],
            seen: 0,
        }
    }

    /// Take the newest sample and return the rate estimate at its instant.
    pub fn update(&mut self, lambda: f64) -> f64 {
        let [prev, prev2] = self.history;
        let rate = match self.seen {
            0 => 0.0,
            1 => (lambda - prev) / self.tick,
            _ => (3.0 * lambda - 4.0 * prev + prev2) / (2.0 * self.tick),
        };
        self.history = [lambda, prev];
        self.seen = self.seen.saturating_add(1).min(2);
        rate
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
            last = est.update(f(n as f64 * h));
        }
        let t = 9.0 * h;
        assert!((last - (2.0 - 6.0 * t)).abs() < 1e-12);
    }

    #[test]
    fn second_order_on_a_sine() {
        let err = |h: f64| {
            let mut est = RateEstimator::new(h);
            let n = (1.0 / h).round() as usize;
            let mut last = 0.0;
            for i in 0..=n {
                last = est.update((i as f64 * h).sin());
            }
            (last - 1f64.cos()).abs()
        };
        let ratio = err(0.01) / err(0.005);
        assert!((3.8..4.2).contains(&ratio), "ratio {ratio}");
    }
}
