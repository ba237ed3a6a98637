//! What a run leaves on disk: `trace.csv`, `poincare.csv`, `summary.json`
//! and, with `output.mcap`, `run.mcap` (the application draws the plots
//! from them). Files are written as the run goes, so a run that stops early
//! keeps every tick it recorded.

mod blocks;
pub mod channels;
mod csv;
pub mod daq_truth;
pub mod expectations;
mod mcap;
mod recorder;
mod summary;

/// The latencies' percentiles `summary.json` holds: the telemetry's type.
pub use crate::wire::telemetry::Percentiles;
pub use csv::CsvFile;
pub use mcap::{McapFile, Message};
pub use recorder::{Recorder, ServedCounts, Tracking};
pub use summary::{
    write_json_atomic, ControllerStats, Daemons, DriverStats, Fault, IpcStats, Latency, LoopStats, RealtimeStats,
    Summary,
};
