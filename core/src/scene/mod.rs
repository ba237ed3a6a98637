//! Scenes: what to simulate, read from TOML with every key checked.
//!
//! A scene is parsed with serde into a [`RawScene`] (unknown keys rejected),
//! `--set key=value` overrides are applied to the parsed table, and then every
//! value is checked against its range ([`RawScene::validate`]), which makes a
//! [`Scene`]: what the rest of the code takes, so that none of it checks a
//! key again or guesses what a check would have found.
//! `config/README.md` documents each key.
//!
//! Each section checks its own keys beside its struct, one file each; a key
//! whose allowed values depend on another section is checked, with all its
//! checks, in `consistency.rs`. The span of the dynamics analysis, which only
//! the analysis commands need, is checked when one asks
//! ([`Scene::analysis_periods`]).

mod analysis;
mod assemble;
mod checks;
mod consistency;
mod control;
mod error;
mod expect;
mod fingerprint;
mod geometry;
mod initial;
mod ipc;
mod load;
mod material;
mod metrics;
mod modbus;
mod output;
mod overrides;
mod passive;
mod plant;
mod realtime;
mod run;
mod safety;
mod serial;
mod supervise;
mod units;

pub use analysis::{Analysis, AnalysisPeriods, AnalysisSpan, MIN_ANALYSIS_PERIODS};
pub use assemble::{dispatch, ModelKey, SceneVisitor};
pub use control::{Control, ControlKind, ControlLaw, DerivativeSource};
pub use error::SceneError;
pub use expect::Expect;
pub use fingerprint::Fingerprint;
pub use geometry::Geometry;
pub use initial::Initial;
pub use ipc::Ipc;
pub use load::Load;
pub use material::{Law, Material};
pub use metrics::Metrics;
pub use modbus::{
    Clock as ModbusClock, Input, Modbus, ModbusExchange, Output as ModbusOutput, RegisterFormat, RegisterKind,
};
pub use output::Output;
pub use overrides::{parse_value, split_key};
pub use passive::Passive;
pub use plant::{DriverKind, Plant, PlantDriver};
pub use realtime::{check_cpus, check_deadline, check_priority, CpuIdle, Realtime, WaitStrategy, CPU_LIMIT};
pub use run::{IntegratorKind, LoopMode, Run};
pub use safety::Safety;
pub use serial::{Parity, Serial, Transport as ModbusTransport};
pub use supervise::{RestartPolicy, Supervise};
pub use units::Units;

use serde::{Deserialize, Serialize, Serializer};
use std::path::Path;

/// A scene as written: the file with its overrides, every section with its
/// defaults (the paper's parameters, G = 5), nothing checked yet. Code that
/// changes a scene changes one of these and validates it again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RawScene {
    pub material: Material,
    pub geometry: Geometry,
    pub passive: Passive,
    pub load: Load,
    pub initial: Initial,
    pub run: Run,
    pub control: Control,
    pub metrics: Metrics,
    pub realtime: Realtime,
    pub ipc: Ipc,
    pub safety: Safety,
    pub supervise: Supervise,
    pub output: Output,
    pub units: Units,
    pub plant: Plant,
    pub analysis: Analysis,
    /// The bounds the run must meet (exit 6 if it finishes and misses one).
    #[serde(skip_serializing_if = "Expect::is_empty")]
    pub expect: Expect,
}

impl RawScene {
    /// [`Scene::from_table_with`] before the ranges are checked: the keys
    /// and the types of their values only.
    pub fn from_table_with(table: &toml::Table, sets: &[(&str, &toml::Value)]) -> Result<Self, SceneError> {
        overrides::with_values(table.clone(), sets)
    }

    /// Check every value, the sections' own keys first, then the keys that
    /// depend on another section; the first one out of range is reported.
    pub fn validate(self) -> Result<Scene, SceneError> {
        self.material.validate()?;
        self.geometry.validate()?;
        self.passive.validate()?;
        self.load.validate()?;
        self.initial.validate()?;
        self.run.validate()?;
        self.control.validate()?;
        self.realtime.validate()?;
        self.ipc.validate()?;
        self.safety.validate()?;
        self.supervise.validate()?;
        self.output.validate()?;
        self.units.validate()?;
        self.analysis.validate()?;
        self.expect.validate()?;
        let driver = self.plant.validate()?;
        let law = consistency::check(&self)?;
        Ok(Scene { raw: self, law, driver })
    }

    /// The steady-state window in periods, defaulted by controller kind.
    pub fn steady_periods(&self) -> [u32; 2] {
        self.metrics.steady_periods.unwrap_or(match self.control.kind {
            ControlKind::IlcPd => [15, 20],
            _ => [10, 20],
        })
    }

    /// Whole excitation periods in the run.
    pub fn whole_periods(&self) -> usize {
        (self.run.duration / self.load.period() * (1.0 + 1e-12)).floor() as usize
    }

    /// The membrane thickness H1 in metres.
    pub fn h1(&self) -> f64 {
        self.units.h1.unwrap_or(self.units.r1 / self.geometry.r1_over_h1)
    }

    /// Seconds per unit of dimensionless time, `t0 = R1·sqrt(ρ1/μ1)`.
    pub fn time_unit_seconds(&self) -> f64 {
        self.units.r1 * (self.units.density / self.units.shear_modulus).sqrt()
    }

    /// `safety.command_timeout` in ticks (at least one).
    pub fn command_timeout_ticks(&self) -> u64 {
        self.ticks_of(self.safety.command_timeout).max(1)
    }

    /// `safety.resume_ramp` in ticks (0: no ramp).
    pub fn resume_ramp_ticks(&self) -> u64 {
        self.ticks_of(self.safety.resume_ramp)
    }

    /// Seconds of the balloon's time as whole ticks, rounded up (a
    /// relative 1e-12 under a whole number counts as it).
    fn ticks_of(&self, seconds: f64) -> u64 {
        let tick_seconds = self.run.tick * self.time_unit_seconds();
        ((seconds / tick_seconds) * (1.0 - 1e-12)).ceil() as u64
    }

    /// Wall-clock period of a realtime tick, seconds.
    pub fn realtime_period_seconds(&self) -> f64 {
        self.run.tick * self.time_unit_seconds() * self.realtime.time_scale
    }

    /// Volts per unit of dimensionless voltage, `Φ0 = H1·sqrt(μ1/ε)`.
    pub fn voltage_unit_volts(&self) -> f64 {
        self.h1() * (self.units.shear_modulus / self.units.permittivity).sqrt()
    }
}

/// A scene whose every key passed its checks, with what the checks found
/// out. Only [`RawScene::validate`] makes one (the loaders call it), so code
/// given a `Scene` trusts its values as they are. It reads as the
/// [`RawScene`] it holds and is written out as that; there is no changing it
/// in place, only a checked copy ([`Scene::edit`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    raw: RawScene,
    law: ControlLaw,
    driver: PlantDriver,
}

impl std::ops::Deref for Scene {
    type Target = RawScene;

    fn deref(&self) -> &RawScene {
        &self.raw
    }
}

impl Serialize for Scene {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.raw.serialize(serializer)
    }
}

/// A scene read back (from a `summary.json`) is checked like any other.
impl<'de> Deserialize<'de> for Scene {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        RawScene::deserialize(deserializer)?
            .validate()
            .map_err(serde::de::Error::custom)
    }
}

impl Scene {
    /// Read a scene file and apply `--set` overrides; every value is checked.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml(&text, &path.display().to_string(), overrides)
    }

    /// Parse scene text (named `origin` in errors) and apply overrides.
    pub fn from_toml(text: &str, origin: &str, overrides: &[String]) -> Result<Self, SceneError> {
        let scene = overrides::parse_file(text, origin)?;
        overrides::apply(scene, text, overrides)?.validate()
    }

    /// The built-in default scene with overrides applied.
    pub fn builtin(overrides: &[String]) -> Result<Self, SceneError> {
        Self::from_toml("", "built-in scene", overrides)
    }

    /// The scene as a TOML table, every key spelled out: the base a study
    /// sets its grid values in ([`Scene::from_table_with`]).
    pub fn to_table(&self) -> Result<toml::Table, SceneError> {
        toml::Table::try_from(&self.raw).map_err(|e| SceneError::Key {
            origin: "scene".into(),
            key: String::new(),
            message: e.to_string(),
        })
    }

    /// The scene of `table` with each `key = value` of `sets` put in it,
    /// checked as `--set` overrides are: an unknown key or a value of the
    /// wrong type names the pair (as `key=value`), a value out of range names
    /// the key.
    pub fn from_table_with(table: &toml::Table, sets: &[(&str, &toml::Value)]) -> Result<Self, SceneError> {
        RawScene::from_table_with(table, sets)?.validate()
    }

    /// A copy with `change` made to it, checked again.
    pub fn edit(&self, change: impl FnOnce(&mut RawScene)) -> Result<Self, SceneError> {
        let mut raw = self.raw.clone();
        change(&mut raw);
        raw.validate()
    }

    /// The control law, with ILC-PD's whole number of ticks per period.
    pub fn control_law(&self) -> ControlLaw {
        self.law
    }

    /// The plant daemon's driver, with the trace a replay plays.
    pub fn plant_driver(&self) -> &PlantDriver {
        &self.driver
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use checks::assert_refused;

    #[test]
    fn the_defaults_are_a_valid_open_loop_of_the_model() {
        let scene = RawScene::default().validate().unwrap();
        assert_eq!(scene.control_law(), ControlLaw::None);
        assert_eq!(scene.plant_driver(), &PlantDriver::Model);
        assert_eq!(Scene::builtin(&[]), Ok(scene));
    }

    #[test]
    fn an_edited_scene_is_checked_again() {
        let scene = Scene::builtin(&[]).unwrap();
        let ilc = scene.edit(|s| s.control.kind = ControlKind::IlcPd).unwrap();
        assert_eq!(ilc.control_law().learning_period(), Some(5000));
        assert_refused(scene.edit(|s| s.passive.g = 0.5), "passive.g");
        assert_refused(ilc.edit(|s| s.run.tick = 0.03), "run.tick");
    }

    #[test]
    fn a_scene_is_written_out_as_its_keys() {
        let scene = Scene::builtin(&["control.kind=ilc-pd".into()]).unwrap();
        let text = toml::to_string(&scene).unwrap();
        assert_eq!(text, toml::to_string(&*scene).unwrap());
        assert!(text.contains("\n[plant]\ndriver = \"model\"\n"), "{text}");
        assert!(text.contains("\ndelay_ticks = 0\n"), "an integer: {text}");
        let read = Scene::from_toml(&text, "written", &[]);
        assert_eq!(read, Ok(scene), "read back, the same scene");
    }

    #[test]
    fn an_enum_s_name_is_its_spelling_in_a_scene() {
        fn spelling(value: impl Serialize) -> String {
            serde_json::to_value(value).unwrap().as_str().unwrap().to_string()
        }
        for k in [ControlKind::None, ControlKind::Pd, ControlKind::IlcPd] {
            assert_eq!(k.name(), spelling(k));
        }
        for w in [
            WaitStrategy::Block,
            WaitStrategy::Spin,
            WaitStrategy::Hybrid,
            WaitStrategy::Paced,
        ] {
            assert_eq!(w.name(), spelling(w));
        }
        for m in [LoopMode::Lockstep, LoopMode::Realtime] {
            assert_eq!(m.name(), spelling(m));
        }
        for d in [
            DriverKind::Model,
            DriverKind::MockRig,
            DriverKind::Replay,
            DriverKind::Modbus,
        ] {
            assert_eq!(d.name(), spelling(d));
        }
    }
}
