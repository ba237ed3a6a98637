//! `[plant]`: what the plant daemon drives.

use super::checks::positive;
use super::modbus::Modbus;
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
    /// A DAQ box on Modbus TCP or RTU: the sensor on an ADC, the amplifier on
    /// a DAC (`[plant.modbus]`).
    Modbus,
}

impl DriverKind {
    /// The name a scene gives it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Model => "model",
            Self::MockRig => "mock-rig",
            Self::Replay => "replay",
            Self::Modbus => "modbus",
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
    pub delay_ticks: u32,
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
    /// The DAQ box that `modbus` drives.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub modbus: Option<Modbus>,
}

impl Default for Plant {
    fn default() -> Self {
        Self {
            driver: DriverKind::Model,
            noise: 0.0,
            quantisation: 0.0,
            delay_ticks: 0,
            dropout: 0.0,
            saturation_kv: None,
            slew_kv_per_s: None,
            seed: 1,
            replay: None,
            modbus: None,
        }
    }
}

/// The most ticks a reading may be delayed by (the rig keeps that many).
const MAX_DELAY_TICKS: u32 = 1_000_000;

impl Plant {
    /// Check the plant's own keys; the driver they make, with the trace a
    /// replay plays.
    pub(super) fn validate(&self) -> Result<PlantDriver, SceneError> {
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
        if self.delay_ticks > MAX_DELAY_TICKS {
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
        if let Some(m) = &self.modbus {
            if self.driver != DriverKind::Modbus {
                return Err(SceneError::range(
                    "plant.modbus",
                    "(set)",
                    "is the DAQ box of plant.driver = \"modbus\" only",
                ));
            }
            m.validate()?;
        }
        match (self.driver, &self.replay) {
            (DriverKind::Model, None) => Ok(PlantDriver::Model),
            (DriverKind::MockRig, None) => Ok(PlantDriver::MockRig),
            (DriverKind::Modbus, None) => Ok(PlantDriver::Modbus(Box::new(self.modbus.clone().unwrap_or_default()))),
            (DriverKind::Replay, Some(trace)) => Ok(PlantDriver::Replay { trace: trace.clone() }),
            (DriverKind::Replay, None) => Err(SceneError::range(
                "plant.replay",
                "(absent)",
                "plant.driver = \"replay\" needs plant.replay, the path of a recorded trace.csv",
            )),
            (DriverKind::Model | DriverKind::MockRig | DriverKind::Modbus, Some(path)) => Err(SceneError::range(
                "plant.replay",
                path.display(),
                "is played only by plant.driver = \"replay\"",
            )),
        }
    }
}

/// The driver of a validated scene, with what it needs: a replay's trace
/// comes with it, so the plant never meets a replay without one.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantDriver {
    Model,
    MockRig,
    /// Drives the DAQ box of `[plant.modbus]` (defaults where it is absent).
    Modbus(Box<Modbus>),
    /// Plays `trace`, the recorded `trace.csv` of `plant.replay`.
    Replay {
        trace: PathBuf,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;
    use crate::scene::Scene;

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
            delay_ticks: MAX_DELAY_TICKS,
            dropout: 0.01,
            slew_kv_per_s: Some(500.0),
            ..rig()
        };
        assert_eq!(laser.validate(), Ok(PlantDriver::MockRig));
        for noise in [-1e-4, 2.0] {
            assert_refused(Plant { noise, ..rig() }.validate(), "plant.noise");
        }
        for quantisation in [-1.0, 1e-310] {
            assert_refused(Plant { quantisation, ..rig() }.validate(), "plant.quantisation");
        }
        let late = Plant {
            delay_ticks: MAX_DELAY_TICKS + 1,
            ..rig()
        };
        assert_refused(late.validate(), "plant.delay_ticks");
        assert_refused(Plant { dropout: 1.0, ..rig() }.validate(), "plant.dropout");
        let stuck = Plant {
            slew_kv_per_s: Some(-5.0),
            ..rig()
        };
        assert_refused(stuck.validate(), "plant.slew_kv_per_s");
    }

    #[test]
    fn a_replay_and_its_trace_come_together() {
        let trace = PathBuf::from("out/run/trace.csv");
        let replay = Plant {
            driver: DriverKind::Replay,
            replay: Some(trace.clone()),
            ..Plant::default()
        };
        assert_eq!(replay.validate(), Ok(PlantDriver::Replay { trace }));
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

    /// A closed loop the mock rig can drive, with `set` on top.
    fn rig_scene(set: &str) -> Result<Scene, SceneError> {
        let sets = [
            "plant.driver=mock-rig",
            "control.kind=pd",
            "control.derivative=estimated",
            set,
        ];
        Scene::builtin(&sets.map(String::from))
    }

    #[test]
    fn delay_ticks_is_a_whole_number_of_ticks() {
        assert_eq!(rig_scene("plant.delay_ticks=3").map(|s| s.plant.delay_ticks), Ok(3));
        let file =
            "[plant]\ndriver = \"mock-rig\"\ndelay_ticks = 7\n[control]\nkind = \"pd\"\nderivative = \"estimated\"\n";
        assert_eq!(
            Scene::from_toml(file, "rig.toml", &[]).map(|s| s.plant.delay_ticks),
            Ok(7)
        );
        // Refused as every integer key is, naming the key, the value and the type.
        for (value, refused) in [("2.5", "floating point `2.5`"), ("-1", "integer `-1`")] {
            let err = rig_scene(&format!("plant.delay_ticks={value}"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("`plant.delay_ticks`") && err.contains(refused) && err.contains("expected u32"),
                "{err}"
            );
            let text = format!("[plant]\ndelay_ticks = {value}\n");
            let err = Scene::from_toml(&text, "rig.toml", &[]).unwrap_err().to_string();
            assert!(
                err.starts_with("rig.toml:2:15: `plant.delay_ticks`") && err.contains(refused),
                "{err}"
            );
        }
        let err = rig_scene("plant.delay_ticks=2000000").unwrap_err().to_string();
        assert_eq!(
            err,
            "plant.delay_ticks = 2000000: must be a whole number of ticks in [0, 1e6]"
        );
    }
}
