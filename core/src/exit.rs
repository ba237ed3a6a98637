//! Process exit codes shared by every command (documented in docs/exit-codes.md).

/// The run finished.
pub const OK: u8 = 0;
/// An unexpected internal failure.
pub const INTERNAL: u8 = 1;
/// Bad input: a scene key, a `--set`, a command-line argument. Nothing was written.
pub const BAD_INPUT: u8 = 2;
/// The run started but the state left the model's domain or the integrator
/// failed; the outputs hold everything up to that point.
pub const DIVERGED: u8 = 3;
/// An output file could not be written.
pub const OUTPUT: u8 = 4;
/// The two-process loop failed: a daemon lost its peer or the link broke.
/// The outputs hold everything up to that point.
pub const LOOP: u8 = 5;
/// The run finished but missed an expectation of the scene's `[expect]`;
/// `summary.json`'s `expectations` says which.
pub const EXPECTATION: u8 = 6;
