//! `balloon monitor`: a live view of a running loop from its telemetry
//! (`<instance>/telemetry`).
//!
//! - [`model`]: the state built from the messages (pure).

pub mod model;
