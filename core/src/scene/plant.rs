//! `[plant]`: what the plant daemon drives.

use super::checks::{at_least, positive};
use super::SceneError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// What the plant daemon drives: the model, the model seen through a
/// realistic rig, or a recorded run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriverKind {
    /// The balloon model, integrated tick by tick (its former name, `sim`, is
    /// still read).
    #[serde(alias = "sim")]
    Model,
    /// The model behind a sensor and an amplifier with the imperfections below.
    MockRig,
    /// The `lambda1`, `lambda1_dot` columns of a recorded `trace.csv`.
    Replay,
}

impl DriverKind {
    /// The name a scene gives it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Model => "model",
            Self::MockRig => "mock-rig",
            Self::Replay => "replay",
        }
    }
}

/// The plant daemon's driver (`balloon-plant`; `balloon simulate` always runs the model).
/// The imperfections are `mock-rig`'s; each is off by default. What the
/// driver asks of the other sections (a closed loop; the mock rig, an
/// estimated λ1' and a saturation above the safe voltage) is checked with
/// them (`scene/consistency.rs`), with `driver` and `saturation_kv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Plant {
    pub driver: DriverKind,
    /// Standard deviation of the stretch sensor's Gaussian noise (stretch).
    pub noise: f64,
    /// The stretch sensor's resolution: readings are whole multiples of it (0: none).
    pub quantisation: f64,
    /// Ticks between the stretch a sensor sees and the reading it delivers.
    pub delay_ticks: f64,
    /// Probability that a reading is dropped (the last good one is sent again, flagged).
    pub dropout: f64,
    /// The amplifier's largest output, kV; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saturation_kv: Option<f64>,
    /// The amplifier's slew-rate limit, kV/s; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slew_kv_per_s: Option<f64>,
    /// Seed of the rig's noise and dropouts: the same seed, the same run.
    pub seed: u64,
    /// The recorded `trace.csv` that `replay` plays.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<PathBuf>,
}

impl Default for Plant {
    fn default() -> Self {
        Self {
            driver: DriverKind::Model,
            noise: 0.0,
            quantisation: 0.0,
            delay_ticks: 0.0,
            dropout: 0.0,
            saturation_kv: None,
            slew_kv_per_s: None,
            seed: 1,
            replay: None,
        }
    }
}

impl Plant {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        if !(0.0..=1.0).contains(&self.noise) {
            return Err(SceneError::range(
                "plant.noise",
                self.noise,
                "must lie in [0, 1] (a standard deviation of stretch)",
            ));
        }
        if !(self.quantisation == 0.0 || (1e-12..=1.0).contains(&self.quantisation)) {
            return Err(SceneError::range(
                "plant.quantisation",
                self.quantisation,
                "must be 0 (none) or lie in [1e-12, 1] (the sensor's resolution in stretch)",
            ));
        }
        at_least(
            "plant.delay_ticks",
            self.delay_ticks,
            0.0,
            "must be a whole number of ticks ≥ 0",
        )?;
        if self.delay_ticks.fract() != 0.0 || self.delay_ticks > 1e6 {
            return Err(SceneError::range(
                "plant.delay_ticks",
                self.delay_ticks,
                "must be a whole number of ticks in [0, 1e6]",
            ));
        }
        if !(self.dropout >= 0.0 && self.dropout < 1.0) {
            return Err(SceneError::range(
                "plant.dropout",
                self.dropout,
                "must lie in [0, 1) (the probability a reading is lost)",
            ));
        }
        if let Some(v) = self.slew_kv_per_s {
            positive("plant.slew_kv_per_s", v)?;
        }
        match (self.driver, &self.replay) {
            (DriverKind::Replay, None) => Err(SceneError::range(
                "plant.replay",
                "(absent)",
                "plant.driver = \"replay\" needs plant.replay, the path of a recorded trace.csv",
            )),
            (DriverKind::Model | DriverKind::MockRig, Some(path)) => Err(SceneError::range(
                "plant.replay",
                path.display(),
                "is played only by plant.driver = \"replay\"",
            )),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    fn rig() -> Plant {
        Plant {
            driver: DriverKind::MockRig,
            ..Plant::default()
        }
    }

    #[test]
    fn imperfections_have_their_ranges() {
        let laser = Plant {
            noise: 1e-4,
            quantisation: 1e-5,
            delay_ticks: 1e6,
            dropout: 0.01,
            slew_kv_per_s: Some(500.0),
            ..rig()
        };
        assert_eq!(laser.validate(), Ok(()));
        for noise in [-1e-4, 2.0] {
            assert_refused(Plant { noise, ..rig() }.validate(), "plant.noise");
        }
        for quantisation in [-1.0, 1e-310] {
            assert_refused(Plant { quantisation, ..rig() }.validate(), "plant.quantisation");
        }
        for delay_ticks in [-1.0, 1.5, 1e6 + 1.0] {
            assert_refused(Plant { delay_ticks, ..rig() }.validate(), "plant.delay_ticks");
        }
        assert_refused(Plant { dropout: 1.0, ..rig() }.validate(), "plant.dropout");
        let stuck = Plant {
            slew_kv_per_s: Some(-5.0),
            ..rig()
        };
        assert_refused(stuck.validate(), "plant.slew_kv_per_s");
    }

    #[test]
    fn a_replay_and_its_trace_come_together() {
        let replay = Plant {
            driver: DriverKind::Replay,
            replay: Some(PathBuf::from("out/run/trace.csv")),
            ..Plant::default()
        };
        assert_eq!(replay.validate(), Ok(()));
        let without = Plant {
            replay: None,
            ..replay.clone()
        };
        assert_refused(without.validate(), "plant.replay");
        let model = Plant {
            driver: DriverKind::Model,
            ..replay
        };
        assert_refused(model.validate(), "plant.replay");
    }
}
