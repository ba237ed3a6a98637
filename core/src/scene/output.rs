//! `[output]`: what is written to the run's folder.

use super::SceneError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write every Nth tick to `trace.csv` (the last tick always).
    pub decimate: u64,
    /// Also write `run.mcap` (the same ticks, for Foxglove and the MCAP tools).
    /// Left out of `summary.json`'s scene when off, as the rate at its
    /// default: a scene without them resolves to what it did before them.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub mcap: bool,
    /// State messages per second of wall time over `balloon launch
    /// --foxglove`: what a browser's plot can draw.
    #[serde(skip_serializing_if = "is_default_rate")]
    pub foxglove_rate: f64,
}

/// `output.foxglove_rate`'s default, messages per second.
const DEFAULT_FOXGLOVE_RATE: f64 = 60.0;

fn is_default_rate(rate: &f64) -> bool {
    *rate == DEFAULT_FOXGLOVE_RATE
}

/// The most state messages a second `output.foxglove_rate` allows.
pub const MAX_FOXGLOVE_RATE: f64 = 10_000.0;

impl Default for Output {
    fn default() -> Self {
        Self {
            decimate: 1,
            mcap: false,
            foxglove_rate: DEFAULT_FOXGLOVE_RATE,
        }
    }
}

impl Output {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        if self.decimate == 0 {
            return Err(SceneError::range(
                "output.decimate",
                0,
                "must be a whole number ≥ 1 (1 writes every tick)",
            ));
        }
        if !(self.foxglove_rate.is_finite() && self.foxglove_rate > 0.0 && self.foxglove_rate <= MAX_FOXGLOVE_RATE) {
            return Err(SceneError::range(
                "output.foxglove_rate",
                self.foxglove_rate,
                format!("must be a rate in (0, {MAX_FOXGLOVE_RATE}] messages per second"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn decimation_keeps_at_least_every_tick() {
        let output = |decimate| Output {
            decimate,
            ..Output::default()
        };
        assert_eq!(output(100).validate(), Ok(()));
        assert_refused(output(0).validate(), "output.decimate");
    }

    #[test]
    fn the_live_rate_is_a_positive_rate_a_browser_can_take() {
        let output = |foxglove_rate| Output {
            foxglove_rate,
            ..Output::default()
        };
        assert_eq!(output(MAX_FOXGLOVE_RATE).validate(), Ok(()));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 2.0 * MAX_FOXGLOVE_RATE] {
            assert_refused(output(bad).validate(), "output.foxglove_rate");
        }
    }
}
