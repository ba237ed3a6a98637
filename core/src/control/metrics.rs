//! Tracking-error metrics per excitation period.

use serde::Serialize;

/// Max |e| in each whole period k = 1..n of a run; period k spans
/// `[(k−1)·P, k·P]` (a sample on a boundary counts in both periods it closes
/// and opens). A trailing partial period is not counted.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct PeriodErrors {
    period: f64,
    periods: usize,
    /// `max_error[k − 1]` for period k, over the periods reached so far.
    pub max_error: Vec<f64>,
}

impl PeriodErrors {
    /// Metrics for `periods` whole periods of length `period`.
    pub fn new(period: f64, periods: usize) -> Self {
        Self {
            period,
            periods,
            max_error: Vec::new(),
        }
    }

    /// The period's length.
    pub fn period(&self) -> f64 {
        self.period
    }

    /// Take the error `e` of the sample at `t`.
    pub fn record(&mut self, t: f64, e: f64) {
        let x = t / self.period;
        let k = x.floor() as usize; // period k + 1 (0-based k)
        let on_boundary = (x - x.round()).abs() < 1e-9 && x.round() >= 1.0;
        self.bump(k, e.abs());
        if on_boundary {
            self.bump(x.round() as usize - 1, e.abs());
        }
    }

    fn bump(&mut self, k: usize, e: f64) {
        if k >= self.periods {
            return;
        }
        if self.max_error.len() <= k {
            self.max_error.resize(k + 1, 0.0);
        }
        self.max_error[k] = self.max_error[k].max(e);
    }

    /// Max error over periods `first..=last` (1-based), if all were recorded.
    pub fn steady_max(&self, first: u32, last: u32) -> Option<f64> {
        let (a, b) = (first as usize, last as usize);
        if a == 0 || b < a || b > self.max_error.len() {
            return None;
        }
        Some(self.max_error[a - 1..b].iter().copied().fold(0.0, f64::max))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periods_are_closed_intervals() {
        let mut m = PeriodErrors::new(50.0, 2);
        m.record(0.0, 0.1);
        m.record(49.0, 0.2);
        m.record(50.0, 0.5); // closes period 1, opens period 2
        m.record(51.0, 0.3);
        m.record(100.0, 0.05); // closes period 2; period 3 is not in the run
        assert_eq!(m.max_error, vec![0.5, 0.5]);
        assert_eq!(m.steady_max(2, 2), Some(0.5));
        assert_eq!(m.steady_max(1, 2), Some(0.5));
        assert_eq!(m.steady_max(2, 3), None);
    }
}
