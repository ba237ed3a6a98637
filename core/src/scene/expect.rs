//! `[expect]`: the bounds a run must meet, part of the scene. A lab's CI
//! states its spec here (the steady error, the realtime figures, the faults)
//! and `balloon simulate` / `balloon launch` check it at the end of the run:
//! exit 6 when the run finished but missed one (`output/expectations.rs`).
//! Every key is optional; a scene without the section expects nothing.

use super::checks::{at_least, finite};
use super::SceneError;
use serde::{Deserialize, Serialize};

/// Upper bounds (and one range) on what a run measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Expect {
    /// The steady error, % of A (closed loop only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady_max_error_pct: Option<f64>,
    /// The steady error in λ1 (closed loop only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady_max_error: Option<f64>,
    /// Commands that came after their tick's deadline, as a fraction of the
    /// ticks (`run.mode = "realtime"` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_late_fraction: Option<f64>,
    /// Ticks no command answered (`run.mode = "realtime"` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_missing: Option<u64>,
    /// Faults in `summary.json`'s `faults` (0: none); 0 in process, where
    /// there is no link to fail.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_faults: Option<u64>,
    /// Daemon restarts by the supervisor (`daemons.restarts`); 0 in
    /// process, where there is no supervisor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_restarts: Option<u64>,
    /// λ1 stays within `[lo, hi]` over the whole run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda1_range: Option<[f64; 2]>,
    /// The largest voltage applied, in units of Φ0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_voltage: Option<f64>,
    /// The run's wall-clock time, s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_wall_seconds: Option<f64>,
}

impl Expect {
    pub fn validate(&self) -> Result<(), SceneError> {
        let fraction = |key: &str, v: f64| {
            at_least(key, v, 0.0, "must be a fraction in [0, 1]")?;
            if v <= 1.0 {
                Ok(())
            } else {
                Err(SceneError::range(key, v, "must be a fraction in [0, 1]"))
            }
        };
        let bound = |key: &str, v: Option<f64>| v.map_or(Ok(()), |v| at_least(key, v, 0.0, "must be ≥ 0"));
        bound("expect.steady_max_error_pct", self.steady_max_error_pct)?;
        bound("expect.steady_max_error", self.steady_max_error)?;
        bound("expect.max_voltage", self.max_voltage)?;
        bound("expect.max_wall_seconds", self.max_wall_seconds)?;
        if let Some(f) = self.max_late_fraction {
            fraction("expect.max_late_fraction", f)?;
        }
        if let Some([lo, hi]) = self.lambda1_range {
            finite("expect.lambda1_range", lo)?;
            finite("expect.lambda1_range", hi)?;
            if !(lo > 0.0 && lo < hi) {
                return Err(SceneError::range(
                    "expect.lambda1_range",
                    format!("[{lo}, {hi}]"),
                    "must be [lo, hi] with 0 < lo < hi",
                ));
            }
        }
        Ok(())
    }

    /// Whether the section states anything.
    pub fn is_empty(&self) -> bool {
        self == &Self::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn bounds_out_of_range_are_refused_by_key() {
        let with = |f: fn(&mut Expect)| {
            let mut e = Expect::default();
            f(&mut e);
            e.validate()
        };
        assert!(with(|_| ()).is_ok());
        assert!(with(|e| e.steady_max_error_pct = Some(0.0)).is_ok());
        assert_refused(
            with(|e| e.steady_max_error_pct = Some(-1.0)),
            "expect.steady_max_error_pct",
        );
        assert_refused(with(|e| e.steady_max_error = Some(f64::NAN)), "expect.steady_max_error");
        assert_refused(with(|e| e.max_late_fraction = Some(1.5)), "expect.max_late_fraction");
        assert_refused(with(|e| e.lambda1_range = Some([2.0, 1.0])), "expect.lambda1_range");
        assert_refused(with(|e| e.lambda1_range = Some([0.0, 1.0])), "expect.lambda1_range");
        assert_refused(with(|e| e.max_voltage = Some(f64::INFINITY)), "expect.max_voltage");
        assert_refused(with(|e| e.max_wall_seconds = Some(-0.5)), "expect.max_wall_seconds");
    }
}
