//! What every process of the service shares at its edge: logging to stderr
//! and the one-line failure report (so `balloon` and both daemons fail
//! alike; what they read on their command lines is the `balloon-args`
//! crate's).

use std::process::ExitCode;

/// Logs (ours and iceoryx2's, through tracing) to stderr; `RUST_LOG` sets the
/// level, `warn` by default. The last [`LOG_TAIL_LINES`] lines are kept for
/// [`log_tail`] (a `--junit` report of a run in this process holds them).
///
/// `RUST_LOG` takes `level` and `target=level` directives, comma-separated
/// (`warn,balloon_plant=info`), as `EnvFilter` does, without its span and
/// field filters: [`Targets`](tracing_subscriber::filter::Targets) needs no
/// regular-expression engine, whose compilation `EnvFilter` added to every
/// build (docs/build-profile.md). A value that does not parse is `warn`, as
/// before.
pub fn init_logging() {
    use tracing_subscriber::filter::{LevelFilter, Targets};
    use tracing_subscriber::prelude::*;
    let filter = std::env::var("RUST_LOG")
        .ok()
        .filter(|s| !s.trim().is_empty())
        .and_then(|s| s.parse::<Targets>().ok())
        .unwrap_or_else(|| Targets::new().with_default(LevelFilter::WARN));
    tracing_subscriber::fmt()
        .with_writer(TeeToTail::default)
        .finish()
        .with(filter)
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
