//! `[output]`: what is written to the run's folder.

use super::SceneError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write every Nth tick to `trace.csv` (the last tick always).
    pub decimate: u64,
}

impl Default for Output {
    fn default() -> Self {
        Self { decimate: 1 }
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
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn decimation_keeps_at_least_every_tick() {
        assert_eq!(Output { decimate: 100 }.validate(), Ok(()));
        assert_refused(Output { decimate: 0 }.validate(), "output.decimate");
    }
}
