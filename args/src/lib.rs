//! The command-line arguments every process of the service shares: which
//! scene (`--scene`, `--set`), `--instance` and `--mode`, so that `balloon`
//! and both daemons read them alike. Here, not in the core: the core is what
//! the loops run on, and has no command line (nor clap).

use balloon_core::scene::{LoopMode, Scene, SceneError};
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Which scene to use.
#[derive(Debug, Clone, Args)]
pub struct SceneArgs {
    /// Scene file (TOML, see config/README.md); without it the built-in
    /// default scene runs (paper parameters, G = 5, 20 periods; open loop
    /// unless the command's description says otherwise).
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// Override a scene key, e.g. `--set passive.g=3` (repeatable, applied in order).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl SceneArgs {
    /// Load the scene file or the built-in scene, with overrides.
    pub fn load(&self) -> Result<Scene, SceneError> {
        self.load_with(&[], None)
    }

    /// Load it with `defaults` before the overrides (the built-in scene's
    /// of a command) and `--mode` after them: `run.mode` is then the last
    /// override, so the scene is checked as it will run (a scene that is
    /// valid only in realtime, such as one with a Modbus driver, is not
    /// refused for the mode in its file).
    pub fn load_with(&self, defaults: &[&str], mode: Option<LoopMode>) -> Result<Scene, SceneError> {
        let mut overrides: Vec<String> = defaults.iter().map(|s| s.to_string()).collect();
        overrides.extend(self.overrides.iter().cloned());
        if let Some(mode) = mode {
            overrides.push(format!("run.mode=\"{}\"", mode.name()));
        }
        match &self.scene {
            Some(path) => Scene::load(path, &overrides),
            None => Scene::builtin(&overrides),
        }
    }
}

/// `--instance`, as clap parses it: a name iceoryx2 takes for every
/// service and node made of it ([`balloon_core::ipc::check_instance`]), or a
/// usage error (exit 2) that names the flag, the value and what is allowed.
pub fn instance_name(value: &str) -> Result<String, String> {
    balloon_core::ipc::check_instance(value).map(|()| value.to_string())
}

/// `--mode`: [`LoopMode`] as the command line spells and documents it (the
/// scene's enum stays free of clap; a test keeps the two in step).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Tick k is integrated only once the command answering sample k is in:
    /// as fast as the machine allows, deterministic.
    Lockstep,
    /// Ticks follow the wall clock; late commands are held over.
    Realtime,
}

impl From<Mode> for LoopMode {
    fn from(mode: Mode) -> Self {
        match mode {
            Mode::Lockstep => LoopMode::Lockstep,
            Mode::Realtime => LoopMode::Realtime,
        }
    }
}

/// What both daemons take on their command lines.
#[derive(Debug, Clone, Args)]
pub struct DaemonArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Prefix of every service name, so several loops run side by side.
    #[arg(long, value_name = "NAME", default_value = "balloon", value_parser = instance_name)]
    pub instance: String,
    /// Override run.mode.
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
}

impl DaemonArgs {
    /// The scene with `--mode` applied.
    pub fn scene(&self) -> Result<Scene, SceneError> {
        self.scene.load_with(&[], self.mode.map(LoopMode::from))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_mode_is_spelled_as_the_scene_spells_it() {
        for mode in Mode::value_variants() {
            let value = mode.to_possible_value().unwrap();
            assert_eq!(value.get_name(), LoopMode::from(*mode).name());
        }
    }
}
