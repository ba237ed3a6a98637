//! `[geometry]`: the membrane's proportions.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Geometry {
    /// `a = R1/H1`, the membrane's radius over its thickness.
    pub r1_over_h1: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Self { r1_over_h1: 10.0 }
    }
}

impl Geometry {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("geometry.r1_over_h1", self.r1_over_h1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn the_ratio_must_be_positive() {
        assert_eq!(Geometry { r1_over_h1: 40.0 }.validate(), Ok(()));
        assert_refused(Geometry { r1_over_h1: 0.0 }.validate(), "geometry.r1_over_h1");
        assert_refused(
            Geometry {
                r1_over_h1: f64::INFINITY,
            }
            .validate(),
            "geometry.r1_over_h1",
        );
    }
}
