//! `[passive]`: the passive layer around the membrane.

use super::checks::at_least;
use super::SceneError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Passive {
    /// Whether the balloon wears a passive layer at all.
    pub enabled: bool,
    /// `G = R2/R1`; 1 means a layer of zero thickness (no effect).
    pub g: f64,
    /// `M = μ2/μ1`.
    pub m: f64,
    /// `ρ2/ρ1`; 0 neglects the layer's inertia.
    pub density_ratio: f64,
}

impl Default for Passive {
    fn default() -> Self {
        Self {
            enabled: true,
            g: 5.0,
            m: 0.11,
            density_ratio: 1.0,
        }
    }
}

impl Passive {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        at_least(
            "passive.g",
            self.g,
            1.0,
            "must be ≥ 1 (G = R2/R1: the layer lies outside the membrane)",
        )?;
        at_least("passive.m", self.m, 0.0, "must be ≥ 0 (M = μ2/μ1)")?;
        at_least(
            "passive.density_ratio",
            self.density_ratio,
            0.0,
            "must be ≥ 0 (ρ2/ρ1; 0 neglects the layer's inertia)",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn the_layer_lies_outside_the_membrane() {
        let bare = Passive {
            g: 1.0,
            m: 0.0,
            density_ratio: 0.0,
            ..Passive::default()
        };
        assert_eq!(bare.validate(), Ok(()));
        let inside = Passive {
            g: 0.5,
            ..Passive::default()
        };
        assert_refused(inside.validate(), "passive.g");
        assert_refused(
            Passive {
                m: -1.0,
                ..Passive::default()
            }
            .validate(),
            "passive.m",
        );
        let negative = Passive {
            density_ratio: -0.1,
            ..Passive::default()
        };
        assert_refused(negative.validate(), "passive.density_ratio");
    }
}
