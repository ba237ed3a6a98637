//! `summary.json`: what a run found, and the scene as it was resolved.

use crate::integrate::StepCounts;
use crate::model::equilibrium::Equilibrium;
use crate::scene::Scene;
use crate::wire::telemetry::Percentiles;
use serde::{Deserialize, Serialize};
use std::io::{self, Write};
use std::path::Path;

/// Everything `balloon simulate` reports about a run (and, with the loop's
/// figures, the plant daemon; `balloon launch` reads it back and adds the
/// supervisor's).
#[derive(Debug, Clone, Serialize, Deserialize)]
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
    /// λ1's range over the recorded ticks (null if none was recorded).
    pub lambda1_min: Option<f64>,
    pub lambda1_max: Option<f64>,
    /// The largest voltage applied over the recorded ticks, Φ0 (null if none
    /// was recorded).
    #[serde(default)]
    pub voltage_max: Option<f64>,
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
    /// Closed loop: ticks of the steady window whose command was not a fresh
    /// answer (late, held or safe): 0 is a clean window.
    pub steady_unserved_ticks: Option<u64>,
    /// Closed loop: every recorded tick by how its command was served.
    pub served: Option<super::ServedCounts>,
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
    /// How the daemons ended (`balloon launch` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub daemons: Option<Daemons>,
    /// The scene's `[expect]`, key by key (absent without the section).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expectations: Option<Vec<super::expectations::Expectation>>,
    pub scene: Scene,
}

/// What the supervisor of `balloon launch` saw of its daemons.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Daemons {
    pub plant_exit_code: Option<i32>,
    pub controller_exit_code: Option<i32>,
    /// The signal the supervisor received and forwarded to both, if any.
    pub signal: Option<String>,
    /// How many times the supervisor restarted a daemon (a daemon it did
    /// not restart is a fault, not a restart).
    #[serde(default)]
    pub restarts: u64,
    /// The controller's own figures (`balloon-controller --stats`).
    pub controller: Option<ControllerStats>,
}

/// What the controller daemon did over a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ControllerStats {
    /// Samples answered by the control law.
    pub answered: u64,
    /// Safe-voltage commands published (unusable samples, silent plant, stop).
    pub safe: u64,
    /// Samples whose previous tick the plant served with another input than
    /// this controller's answer (held, late or safe): learned as applied.
    pub replaced_inputs: u64,
    /// Whether a signal ended the loop (rather than the plant's end of run).
    pub interrupted: bool,
    /// The period the learned feed-forward was restored from, if any.
    pub restored_period: Option<u64>,
    /// CPU time over wall time from the first sample to the end (1 = a core).
    pub cpu_share: f64,
    /// Paced waits: how late the timed sleeps before each sample woke.
    pub oversleep_ns: Option<Percentiles>,
    /// The controller's peak resident memory, KiB.
    pub max_rss_kib: u64,
    /// What the controller's loop thread was granted and what the run cost it.
    #[serde(default)]
    pub scheduling: Option<crate::scheduling::LoopScheduling>,
}

/// A latency distribution in fixed memory, however long the run: an HDR
/// histogram from 1 ns to [`Latency::HIGHEST_NS`] at three significant digits
/// (each percentile within 0.1 % of the exact sample's value; about 200 kB).
#[derive(Debug, Clone)]
pub struct Latency(hdrhistogram::Histogram<u64>);

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    /// Larger latencies are recorded as this (a minute).
    pub const HIGHEST_NS: u64 = 60_000_000_000;

    pub fn new() -> Self {
        Self(hdrhistogram::Histogram::new_with_bounds(1, Self::HIGHEST_NS, 3).expect("valid histogram bounds"))
    }

    /// Take one sample, ns.
    pub fn record(&mut self, ns: u64) {
        self.0.saturating_record(ns);
    }

    /// Samples taken.
    pub fn len(&self) -> u64 {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The samples in bins whose edges grow by `ratio` from `first` ns (the
    /// first bin is 0..=first), as (lowest ns, highest ns, samples), the
    /// empty bins left out: what a histogram plot on a log axis draws.
    pub fn log_bins(&self, first: u64, ratio: f64) -> Vec<(u64, u64, u64)> {
        if self.0.is_empty() {
            return Vec::new();
        }
        let mut low = 0;
        let mut bins = Vec::new();
        for v in self.0.iter_log(first.max(1), ratio) {
            let high = v.value_iterated_to();
            if v.count_since_last_iteration() > 0 {
                bins.push((low, high, v.count_since_last_iteration()));
            }
            low = high + 1;
        }
        bins
    }

    /// p50, p99, p99.9 and max; all zero for no samples.
    pub fn percentiles(&self) -> Percentiles {
        if self.0.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            p50: self.0.value_at_quantile(0.5),
            p99: self.0.value_at_quantile(0.99),
            p999: self.0.value_at_quantile(0.999),
            max: self.0.max(),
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
    /// Samples published: T = 0's and one per integrated tick (a tick
    /// whose reading never came is not one).
    pub ticks: u64,
    /// Samples answered before their deadline.
    pub on_time_commands: u64,
    /// Samples answered after their deadline but before the next tick (the
    /// tick was integrated with an older command).
    pub late_commands: u64,
    /// Samples not answered before the next tick (each sample is on time,
    /// late or missing: the three add up to `ticks`).
    pub missing_commands: u64,
    /// The longest run of consecutive ticks without a fresh command.
    pub longest_gap_ticks: u64,
    /// How late each tick started against its wall-clock schedule.
    pub lateness_ns: Percentiles,
    /// The tick period on the wall clock, seconds.
    pub period_seconds: f64,
    /// Plant CPU time over wall time (1 = a full core).
    pub cpu_share: f64,
    /// When tick 0 was, seconds since the UNIX epoch: the supervisor places
    /// a daemon's death on the run's ticks by it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started_unix: Option<f64>,
    /// The same instant on CLOCK_MONOTONIC, ns, the clock every process of
    /// the machine shares: tick n ≥ 1 was due at this + n·`period_seconds`.
    /// `balloon truth` places a DAQ box's own records on the run's ticks by it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub origin_monotonic_ns: Option<u64>,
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
    /// Outages and other faults the plant saw (the supervisor adds its
    /// restarts), the first thousand.
    pub faults: Vec<Fault>,
    /// Outages past the first thousand, counted only.
    pub faults_unlisted: u64,
    pub driver: DriverStats,
    /// The plant's peak resident memory, KiB (flat in the run's length).
    pub plant_max_rss_kib: u64,
    /// What the plant's loop thread was granted (`[realtime]`'s scheduling)
    /// and what the run cost it.
    #[serde(default)]
    pub scheduling: Option<crate::scheduling::LoopScheduling>,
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
    /// A device on a network: how long each tick's exchange with it took
    /// (setpoint written and sensor read), ns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub request_ns: Option<Percentiles>,
    /// A box with its own clock (`plant.modbus.clock`): how many parts per
    /// million it ran fast against the loop's clock, as the driver fitted it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub box_clock_drift_ppm: Option<f64>,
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
/// so that a reader, or a process killed at any point, never sees half a file.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    {
        let mut f = io::BufWriter::new(std::fs::File::create(&tmp)?);
        serde_json::to_writer_pretty(&mut f, value).map_err(io::Error::other)?;
        f.write_all(b"\n")?;
        f.flush()?;
    }
    // The rename makes the switch atomic for every process. There is no
    // fsync (it can stall for tens of milliseconds here), so the file is not
    // durable: after a power cut or a kernel crash the disk may hold the
    // previous file, or, on a filesystem that does not order the data before
    // the rename, an empty one.
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_percentiles_are_within_the_stated_resolution() {
        // 1..=100 000 ns, once each: p50 is 50 000, p99 99 000, p99.9 99 900.
        let mut l = Latency::new();
        for ns in 1..=100_000 {
            l.record(ns);
        }
        let p = l.percentiles();
        for (got, exact) in [
            (p.p50, 50_000.0),
            (p.p99, 99_000.0),
            (p.p999, 99_900.0),
            (p.max, 100_000.0),
        ] {
            assert!((got as f64 - exact).abs() <= 1e-3 * exact, "{got} vs {exact}");
        }
        assert_eq!(l.len(), 100_000);
        // Bins doubling from 10 µs: 0..=10, ..=20, ..=40, ..=80, ..=160 µs
        // (each edge within the histogram's 0.1 %), none lost.
        let bins = l.log_bins(10_000, 2.0);
        assert_eq!(bins.len(), 5, "{bins:?}");
        assert_eq!(bins.iter().map(|b| b.2).sum::<u64>(), 100_000);
        assert_eq!(bins[0].0, 0);
        for (i, w) in bins.windows(2).enumerate() {
            assert_eq!(w[1].0, w[0].1 + 1, "{bins:?}");
            let edge = 10_000u64 << (i + 1);
            assert!(w[1].1.abs_diff(edge) <= edge / 1000, "{bins:?}");
        }
        // Out of range: kept as the highest value, never lost.
        l.record(u64::MAX);
        assert_eq!(l.len(), 100_001);
    }
}
