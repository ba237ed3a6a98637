//! `[units]`: the physical units, used only at the edges (real time,
//! hardware), never by the core.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// Physical units. `h1` must agree with `geometry.r1_over_h1`, so it is
/// checked with the other sections (`scene/consistency.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Units {
    /// Permittivity ε of the DE, F/m.
    pub permittivity: f64,
    /// Shear modulus μ1 of the DE, Pa.
    pub shear_modulus: f64,
    /// Density ρ1 of the DE, kg/m³.
    pub density: f64,
    /// Radius R1 of the undeformed membrane, m.
    pub r1: f64,
    /// Thickness H1, m; absent means `r1 / geometry.r1_over_h1`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub h1: Option<f64>,
}

impl Default for Units {
    fn default() -> Self {
        Self {
            permittivity: 3.98e-11,
            shear_modulus: 65e3,
            density: 960.0,
            r1: 0.01,
            h1: None,
        }
    }
}

impl Units {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("units.permittivity", self.permittivity)?;
        positive("units.shear_modulus", self.shear_modulus)?;
        positive("units.density", self.density)?;
        positive("units.r1", self.r1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn physical_constants_are_positive() {
        let larger = Units {
            r1: 0.05,
            ..Units::default()
        };
        assert_eq!(larger.validate(), Ok(()));
        let vacuum = Units {
            permittivity: 0.0,
            ..Units::default()
        };
        assert_refused(vacuum.validate(), "units.permittivity");
        let liquid = Units {
            shear_modulus: -1.0,
            ..Units::default()
        };
        assert_refused(liquid.validate(), "units.shear_modulus");
        let weightless = Units {
            density: 0.0,
            ..Units::default()
        };
        assert_refused(weightless.validate(), "units.density");
        assert_refused(
            Units {
                r1: f64::NAN,
                ..Units::default()
            }
            .validate(),
            "units.r1",
        );
    }
}
