//! `[initial]`: where the run starts.

use super::checks::finite;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// The starting state. `lambda1`'s range is the material's (below the Gent
/// limit), so it is checked with the other sections (`scene/consistency.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Initial {
    /// Starting stretch; absent means rest at λ_eq.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda1: Option<f64>,
    /// Starting rate dλ1/dT.
    pub lambda1_dot: f64,
}

impl Initial {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        finite("initial.lambda1_dot", self.lambda1_dot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn the_starting_rate_is_finite() {
        let thrown = Initial {
            lambda1_dot: -3.0,
            ..Initial::default()
        };
        assert_eq!(thrown.validate(), Ok(()));
        let wild = Initial {
            lambda1_dot: f64::NAN,
            ..Initial::default()
        };
        assert_refused(wild.validate(), "initial.lambda1_dot");
    }
}
