//! `[load]`: the pressure and the voltage that excite the balloon.

use super::checks::{at_least, positive};
use super::SceneError;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Load {
    /// Dimensionless pressure `(p − pa)·R1/(μ1·H1)`.
    pub pressure: f64,
    /// Dimensionless DC voltage `Φdc·sqrt(ε/μ1)/H1`.
    pub v_dc: f64,
    /// Dimensionless AC amplitude.
    pub v_ac: f64,
    /// Dimensionless excitation frequency `Ω`; its period `2π/Ω` is also the
    /// stroboscopic (Poincaré) period.
    pub omega: f64,
}

impl Default for Load {
    fn default() -> Self {
        Self {
            pressure: 2.5,
            v_dc: 0.1,
            v_ac: 0.05,
            omega: 2.0 * PI / 50.0,
        }
    }
}

impl Load {
    /// The excitation period `2π/Ω`.
    pub fn period(&self) -> f64 {
        2.0 * PI / self.omega
    }

    pub(super) fn validate(&self) -> Result<(), SceneError> {
        at_least(
            "load.pressure",
            self.pressure,
            0.0,
            "must be ≥ 0 (dimensionless inner overpressure)",
        )?;
        at_least("load.v_dc", self.v_dc, 0.0, "must be ≥ 0 (dimensionless voltage)")?;
        at_least(
            "load.v_ac",
            self.v_ac,
            0.0,
            "must be ≥ 0 (dimensionless voltage amplitude)",
        )?;
        positive("load.omega", self.omega)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn loads_are_not_negative_and_the_excitation_oscillates() {
        let dc_only = Load {
            pressure: 0.0,
            v_ac: 0.0,
            ..Load::default()
        };
        assert_eq!(dc_only.validate(), Ok(()));
        let infinite = Load {
            pressure: f64::INFINITY,
            ..Load::default()
        };
        assert_refused(infinite.validate(), "load.pressure");
        assert_refused(
            Load {
                v_dc: -0.1,
                ..Load::default()
            }
            .validate(),
            "load.v_dc",
        );
        assert_refused(
            Load {
                v_ac: -0.1,
                ..Load::default()
            }
            .validate(),
            "load.v_ac",
        );
        assert_refused(
            Load {
                omega: 0.0,
                ..Load::default()
            }
            .validate(),
            "load.omega",
        );
    }
}
