//! What every process of the service shares at its edge: the scene
//! arguments, the daemons' command line, logging to stderr and the one-line
//! failure report (so `balloon` and both daemons read and fail alike).

use crate::scene::{LoopMode, Scene, SceneError};
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

/// Which scene to use.
#[derive(Debug, Clone, Args)]
pub struct SceneArgs {
    /// Scene file (TOML, see config/README.md); without it the built-in
    /// default scene runs (paper parameters, G = 5, open loop, 20 periods).
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// Override a scene key, e.g. `--set passive.g=3` (repeatable, applied in order).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl SceneArgs {
    /// Load the scene file or the built-in scene, with overrides.
    pub fn load(&self) -> Result<Scene, SceneError> {
        match &self.scene {
            Some(path) => Scene::load(path, &self.overrides),
            None => Scene::builtin(&self.overrides),
        }
    }
}

/// What both daemons take on their command lines.
#[derive(Debug, Clone, Args)]
pub struct DaemonArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Prefix of every service name, so several loops run side by side.
    #[arg(long, value_name = "NAME", default_value = "balloon")]
    pub instance: String,
    /// Override run.mode.
    #[arg(long, value_enum)]
    pub mode: Option<LoopMode>,
}

impl DaemonArgs {
    /// The scene with `--mode` applied.
    pub fn scene(&self) -> Result<Scene, SceneError> {
        let scene = self.scene.load()?;
        match self.mode {
            Some(mode) => scene.edit(|s| s.run.mode = mode),
            None => Ok(scene),
        }
    }
}

/// Logs (ours and iceoryx2's, through tracing) to stderr; `RUST_LOG` sets the
/// level, `warn` by default.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .init();
}

/// Print a one-line error with its causes and turn `code` into the process's exit code.
pub fn report_failure(error: &(dyn std::error::Error + 'static), code: u8) -> ExitCode {
    ExitCode::from(fail(Chain(error), code))
}

/// An error and its causes on one line, `error: cause: cause`, so that a
/// report keeps what iceoryx2 or the file system said.
pub struct Chain<'a>(pub &'a (dyn std::error::Error + 'static));

impl std::fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(e) = cause {
            write!(f, ": {e}")?;
            cause = e.source();
        }
        Ok(())
    }
}

/// Print a one-line error; returns `code`, the process's exit code.
pub fn fail(message: impl std::fmt::Display, code: u8) -> u8 {
    eprintln!("error: {message}");
    code
}
