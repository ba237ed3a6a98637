//! `summary.json`: what a run found, and the scene as it was resolved.

use crate::integrate::StepCounts;
use crate::model::equilibrium::Equilibrium;
use crate::scene::Scene;
use serde::Serialize;
use std::io::{self, Write};
use std::path::Path;

/// Everything `balloon simulate` reports about a run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The smallest stable equilibrium under the DC voltage (null if none).
    pub lambda_eq: Option<f64>,
    pub equilibria: Vec<Equilibrium>,
    /// The Gent limit stretch (null for neo-Hookean).
    pub stretch_limit: Option<f64>,
    /// Ticks fully integrated.
    pub ticks: u64,
    /// Integrator steps taken (RK4 substeps count one each).
    pub steps: u64,
    pub rejected_steps: u64,
    pub rhs_evals: u64,
    /// Accepted adaptive steps that stability, not accuracy, limited.
    pub stiff_steps: u64,
    /// The time reached.
    pub t_end: f64,
    pub lambda1_min: f64,
    pub lambda1_max: f64,
    /// Closed loop: A of the desired trajectory.
    pub amplitude: Option<f64>,
    /// Closed loop: max |e| in each whole period k = 1..n reached.
    pub period_max_error: Option<Vec<f64>>,
    /// Closed loop: the steady-state window, periods first..=last.
    pub steady_periods: Option<[u32; 2]>,
    /// Closed loop: max |e| over the steady window (null if not reached).
    pub steady_max_error: Option<f64>,
    /// `100 · steady_max_error / amplitude`.
    pub steady_max_error_pct: Option<f64>,
    pub diverged: bool,
    pub error: Option<String>,
    pub exit_code: i32,
    pub wall_seconds: f64,
    /// Seconds per unit of dimensionless time.
    pub time_unit_seconds: f64,
    /// Volts per unit of dimensionless voltage.
    pub voltage_unit_volts: f64,
    /// The two-process loop's own figures (`balloon launch` only).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub loop_stats: Option<LoopStats>,
    pub scene: Scene,
}

/// Percentiles of a latency, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct Percentiles {
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

impl Percentiles {
    /// From raw samples (sorted here); all zero for none.
    pub fn of(mut samples: Vec<u64>) -> Self {
        if samples.is_empty() {
            return Self::default();
        }
        samples.sort_unstable();
        let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
        Self {
            p50: at(0.5),
            p99: at(0.99),
            p999: at(0.999),
            max: samples[samples.len() - 1],
        }
    }
}

/// What the plant measured of the link.
#[derive(Debug, Clone, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct IpcStats {
    /// Sample published → its command received.
    pub round_trip_ns: Percentiles,
    pub ticks_per_second: f64,
}

/// What the plant measured of its wall-clock ticks (realtime mode).
#[derive(Debug, Clone, PartialEq, Default, Serialize, serde::Deserialize)]
pub struct RealtimeStats {
    pub ticks: u64,
    /// Commands that arrived after the tick's deadline (the previous one was held).
    pub late_commands: u64,
    /// Samples never answered before the next tick.
    pub missing_commands: u64,
    /// How late each tick started against its wall-clock schedule.
    pub lateness_ns: Percentiles,
    /// The tick period on the wall clock, seconds.
    pub period_seconds: f64,
    /// Plant CPU time over wall time (1 = a full core).
    pub cpu_share: f64,
}

/// Something that went wrong during a run, and what was done about it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Fault {
    pub kind: String,
    /// When it began (dimensionless time), if known.
    pub start_t: Option<f64>,
    /// When it ended; null if it lasted to the end of the run.
    pub end_t: Option<f64>,
    pub action: String,
}

/// The loop's figures in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct LoopStats {
    pub mode: crate::scene::LoopMode,
    pub wait: crate::scene::WaitStrategy,
    pub ipc: IpcStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub realtime: Option<RealtimeStats>,
    /// Outages and other faults the plant saw (the supervisor adds its restarts).
    pub faults: Vec<Fault>,
    pub driver: DriverStats,
}

/// What the plant's driver did.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct DriverStats {
    pub kind: crate::scene::DriverKind,
    /// Readings the driver dropped (sent again as the last good one, flagged).
    pub dropped_readings: u64,
    /// The voltage left applied when the driver was deactivated, V; null if
    /// its deactivation failed.
    pub volts_after_stop: Option<f64>,
}

impl Summary {
    /// Fill in the integrator's work.
    pub fn with_counts(mut self, c: StepCounts) -> Self {
        self.steps = c.accepted;
        self.rejected_steps = c.rejected;
        self.rhs_evals = c.rhs_evals;
        self.stiff_steps = c.stiff;
        self
    }
}

/// Write JSON to `path` by writing a sibling temporary file and renaming it,
/// so a reader never sees half a file.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    {
        let mut f = io::BufWriter::new(std::fs::File::create(&tmp)?);
        serde_json::to_writer_pretty(&mut f, value).map_err(io::Error::other)?;
        f.write_all(b"\n")?;
        f.flush()?;
    }
    // The rename makes the switch atomic: no fsync, which can stall for tens
    // of milliseconds here (a power cut may lose the newest file, never
    // leave half of one).
    std::fs::rename(&tmp, path)
}
