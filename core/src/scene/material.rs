//! `[material]`: the membrane's hyperelastic law.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// The membrane's hyperelastic law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    Gent,
    NeoHookean,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    pub law: Law,
    /// Gent chain-extensibility limit `Jlim` (ignored by neo-Hookean).
    pub jlim: f64,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            law: Law::Gent,
            jlim: 120.0,
        }
    }
}

impl Material {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("material.jlim", self.jlim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn jlim_must_be_positive() {
        let neo_hookean = Material {
            law: Law::NeoHookean,
            jlim: 30.0,
        };
        assert_eq!(neo_hookean.validate(), Ok(()));
        for jlim in [0.0, -3.0, f64::NAN] {
            assert_refused(
                Material {
                    jlim,
                    ..Material::default()
                }
                .validate(),
                "material.jlim",
            );
        }
    }
}
