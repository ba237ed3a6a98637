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
/// service and node made of it ([`crate::ipc::check_instance`]), or a usage
/// error (exit 2) that names the flag, the value and what is allowed.
pub fn instance_name(value: &str) -> Result<String, String> {
    crate::ipc::check_instance(value).map(|()| value.to_string())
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
    pub mode: Option<LoopMode>,
}

impl DaemonArgs {
    /// The scene with `--mode` applied.
    pub fn scene(&self) -> Result<Scene, SceneError> {
        self.scene.load_with(&[], self.mode)
    }
}

/// Logs (ours and iceoryx2's, through tracing) to stderr; `RUST_LOG` sets the
/// level, `warn` by default. The last [`LOG_TAIL_LINES`] lines are kept for
/// [`log_tail`] (a `--junit` report of a run in this process holds them).
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_writer(TeeToTail::default)
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .init();
}

/// How many lines of its log a process keeps for [`log_tail`].
pub const LOG_TAIL_LINES: usize = 200;

static TAIL: std::sync::Mutex<std::collections::VecDeque<String>> =
    std::sync::Mutex::new(std::collections::VecDeque::new());

/// The last lines this process logged (through [`init_logging`]'s
/// subscriber, [`fail`] and [`keep_in_tail`]), oldest first.
pub fn log_tail() -> Vec<String> {
    TAIL.lock().unwrap_or_else(|p| p.into_inner()).iter().cloned().collect()
}

/// Keep `line` in the tail, dropping the oldest beyond [`LOG_TAIL_LINES`].
pub fn keep_in_tail(line: &str) {
    let mut tail = TAIL.lock().unwrap_or_else(|p| p.into_inner());
    if tail.len() == LOG_TAIL_LINES {
        tail.pop_front();
    }
    tail.push_back(line.to_string());
}

/// Stderr, with each line written also kept in the tail. One is made per
/// event; a line written in pieces is kept whole, once its end (or the
/// writer's) comes.
#[derive(Default)]
struct TeeToTail {
    pending: Vec<u8>,
}

impl std::io::Write for TeeToTail {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        std::io::stderr().write_all(buf)?;
        self.pending.extend_from_slice(buf);
        if let Some(end) = self.pending.iter().rposition(|&b| b == b'\n') {
            let whole: Vec<u8> = self.pending.drain(..=end).collect();
            String::from_utf8_lossy(&whole).lines().for_each(keep_in_tail);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

impl Drop for TeeToTail {
    fn drop(&mut self) {
        if !self.pending.is_empty() {
            keep_in_tail(&String::from_utf8_lossy(&self.pending));
        }
    }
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

/// Print a one-line error (kept in the log tail too); returns `code`, the
/// process's exit code.
pub fn fail(message: impl std::fmt::Display, code: u8) -> u8 {
    let line = format!("error: {message}");
    eprintln!("{line}");
    keep_in_tail(&line);
    code
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write as _;

    #[test]
    fn the_tail_keeps_the_last_lines_written_in_pieces_or_several_at_once() {
        let mut out = TeeToTail::default();
        for i in 0..LOG_TAIL_LINES {
            writeln!(out, "line {i}").unwrap();
        }
        out.write_all(b"two\nlines\nand a partial").unwrap();
        drop(out);
        let tail = log_tail();
        assert_eq!(tail.len(), LOG_TAIL_LINES);
        assert_eq!(tail[0], "line 3", "the three oldest dropped");
        assert_eq!(&tail[LOG_TAIL_LINES - 3..], ["two", "lines", "and a partial"]);
    }
}
