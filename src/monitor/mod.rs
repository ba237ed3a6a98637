//! `balloon monitor`: a live view of a running loop from its telemetry
//! (`<instance>/telemetry`).
//!
//! - [`model`]: the state built from the messages (pure).
//! - [`view`]: the dashboard drawn from it (pure, rendered by `TestBackend` in tests).
//! - [`snapshot`]: the JSON of `--once`.

pub mod model;
pub mod snapshot;
pub mod view;
