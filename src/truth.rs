//! `balloon truth`: a run through `balloon-daq` judged against the box's
//! balloon itself, not against what its sensor register said.
//!
//! The run's own figures (summary.json, the trace) are what the sensor saw,
//! stamped with the driver's estimate of when each reading was taken: a
//! stamping error shows there as a tracking error and a tracking error can
//! hide behind one. The box's record (`balloon-daq --truth FILE`,
//! core/src/output/daq_truth.rs) has the balloon at every integration
//! step, every setpoint that landed and every reading taken, on the clock
//! the plant's schedule is also on (CLOCK_MONOTONIC; summary.json's
//! `realtime.origin_monotonic_ns`: tick n ≥ 1 was due at that plus
//! n·`period_seconds`). From the two:
//! - the **true error**: the reference at each tick's instant against the
//!   box's λ1 at that instant (cubic Hermite between its steps, which are
//!   at most an eighth of a tick apart), in the run's own metrics (the worst
//!   error of each period, the median of periods 10–20, the steady window);
//! - the **stamping error** of each fresh reading: its `driver.csv`
//!   `read_time_s` against the instant the box took it (the readings are
//!   matched in order by their value, which the box records as the driver
//!   decodes it);
//! - the **input timing**: when each tick's setpoint landed in the DAC
//!   against the instant the tick was due (matched in order by the volts).

use crate::control::metrics::PeriodErrors;
use crate::control::Reference;
use crate::output::daq_truth::HEADER as TRUTH_HEADER;
use crate::rows::Table;
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How long after its tick was due a setpoint may land and still be taken
/// as that tick's (later ones were superseded before the box saw them).
const LANDING_WINDOW_TICKS: f64 = 4.0;

/// A run judged against its box.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Judgement {
    /// The balloon's error: the reference against the box's λ1 at the ticks.
    pub true_error: Tracking,
    /// What the run recorded: the sensor's readings against the reference
    /// at their stamps (summary.json's figures).
    pub sensed_error: Tracking,
    pub stamping: Stamping,
    pub input: InputTiming,
    /// The loop's tick on the wall clock, µs.
    pub tick_us: f64,
}

/// Tracking figures, % of the reference's amplitude A.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tracking {
    /// The worst |e| of each whole period.
    pub period_max_error_pct: Vec<f64>,
    /// The median of periods 10–20's (the figure docs/drivers.md tabulates).
    pub median_10_20_pct: Option<f64>,
    /// The worst over the scene's `metrics.steady_periods`.
    pub steady_pct: Option<f64>,
}

/// How a set of signed errors spreads, µs of wall-clock time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    pub count: usize,
    pub mean_us: f64,
    pub p50_abs_us: f64,
    pub p99_abs_us: f64,
    pub max_abs_us: f64,
}

impl Spread {
    fn of(mut errors_us: Vec<f64>) -> Option<Self> {
        if errors_us.is_empty() {
            return None;
        }
        let count = errors_us.len();
        let mean_us = errors_us.iter().sum::<f64>() / count as f64;
        errors_us.iter_mut().for_each(|e| *e = e.abs());
        errors_us.sort_by(f64::total_cmp);
        let at = |q: f64| errors_us[((q * count as f64).ceil() as usize).clamp(1, count) - 1];
        Some(Self {
            count,
            mean_us,
            p50_abs_us: at(0.5),
            p99_abs_us: at(0.99),
            max_abs_us: errors_us[count - 1],
        })
    }
}

/// Each fresh reading's stamp against when the box took it (stamp − truth).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stamping {
    /// Fresh readings in driver.csv.
    pub readings: usize,
    /// Of them, found in the box's record.
    pub matched: usize,
    pub error: Option<Spread>,
}

/// When each tick's setpoint landed, after the tick was due.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InputTiming {
    pub ticks: usize,
    /// Ticks whose setpoint the box received (the others were superseded
    /// by the next one before the I/O thread wrote them, or lost).
    pub landed: usize,
    pub delay: Option<Spread>,
}

/// Why a run cannot be judged.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    #[error("{path}: {why}")]
    File { path: PathBuf, why: String },
    #[error("{0}")]
    Run(String),
}

/// The box's record, by event.
#[derive(Debug, Default)]
struct Record {
    /// `(clock_ns, t, λ1, dλ1/dT)` after each step.
    states: Vec<(u64, f64, f64, f64)>,
    /// `(clock_ns, volts)` of each setpoint landed.
    writes: Vec<(u64, f64)>,
    /// `(clock_ns, reading)` of each sensor read.
    reads: Vec<(u64, f64)>,
}

/// One row of driver.csv, the columns the judgement reads.
#[derive(Debug, Deserialize)]
struct DriverRow {
    read_time_s: f64,
    stretch: f64,
    /// Not 0 when the reading was dropped (the driver had no fresh one).
    dropped: u8,
    volts_applied: f64,
}

/// One row of the box's record ([`TRUTH_HEADER`]); `reading` is a read's only.
#[derive(Debug, Deserialize)]
struct TruthRow {
    event: Event,
    clock_ns: u64,
    t: f64,
    lambda1: f64,
    lambda1_dot: f64,
    volts: f64,
    reading: Option<f64>,
}

/// What a row of the box's record is of.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Event {
    State,
    Write,
    Read,
}

/// Judge the run in `run` against the box's record `truth`.
pub fn judge(run: &Path, truth: &Path) -> Result<Judgement, TruthError> {
    let scene_path = run.join("scene.toml");
    let scene = Scene::load(&scene_path, &[]).map_err(|e| file_error(&scene_path, e))?;
    let summary_path = run.join("summary.json");
    let summary: serde_json::Value = std::fs::read_to_string(&summary_path)
        .map_err(|e| e.to_string())
        .and_then(|text| serde_json::from_str(&text).map_err(|e| e.to_string()))
        .map_err(|why| file_error(&summary_path, why))?;
    let realtime = &summary["realtime"];
    let (Some(origin), Some(period)) = (
        realtime["origin_monotonic_ns"].as_u64(),
        realtime["period_seconds"].as_f64(),
    ) else {
        return Err(TruthError::Run(format!(
            "{}: no realtime.origin_monotonic_ns: not a realtime run, or one that never started its clock",
            summary_path.display()
        )));
    };
    let driver = read_driver(&run.join("driver.csv"))?;
    let record = read_truth(truth)?;
    let lambda_eq = crate::job::start(&scene)
        .and_then(|s| s.require_lambda_eq(&scene))
        .map_err(|e| TruthError::Run(e.to_string()))?;
    let reference = Reference::of(&scene, lambda_eq);
    let tick = scene.run.tick;
    // Wall nanoseconds per unit of the balloon's time, and per balloon second.
    let ns_per_unit = period / tick * 1e9;
    let due_ns = |n: usize| origin as f64 + n as f64 * tick * ns_per_unit;
    let percent = |e: f64| 100.0 * e / scene.control.amplitude;

    let mut truth_errors = PeriodErrors::new(scene.load.period(), scene.whole_periods());
    for n in 1..driver.len() {
        let t = n as f64 * tick;
        if let Some(lambda) = record.stretch_at(due_ns(n)) {
            truth_errors.record(t, reference.at(t).0 - lambda);
        }
    }
    let sensed = summary["period_max_error"]
        .as_array()
        .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect::<Vec<_>>())
        .unwrap_or_default();

    // Readings: a stamp is balloon seconds since tick 0; on the wall clock
    // that is `time_scale` times as long.
    let wall_per_balloon_second = period / (tick * crate::units::Scales::of(&scene).seconds);
    let fresh: Vec<(usize, f64, f64)> = driver
        .iter()
        .enumerate()
        .filter(|(_, r)| r.dropped == 0)
        .map(|(n, r)| (n, r.read_time_s, r.stretch))
        .collect();
    let mut stamp_errors = Vec::with_capacity(fresh.len());
    let mut next = 0;
    for &(_, stamp, stretch) in &fresh {
        let Some(k) = record.reads[next..].iter().position(|r| r.1 == stretch) else {
            continue;
        };
        let (clock, _) = record.reads[next + k];
        next += k + 1;
        let stamp_ns = origin as f64 + stamp * wall_per_balloon_second * 1e9;
        stamp_errors.push((stamp_ns - clock as f64) / 1e3);
    }

    // Setpoints: tick n's, from n = 1 (tick 0 ran before the clock's origin).
    let mut delays = Vec::with_capacity(driver.len());
    let mut next = 0;
    for (n, row) in driver.iter().enumerate().skip(1) {
        let (due, window) = (due_ns(n), LANDING_WINDOW_TICKS * tick * ns_per_unit);
        let found = record.writes[next..]
            .iter()
            .take_while(|w| (w.0 as f64) < due + window)
            .position(|w| w.1 == row.volts_applied && w.0 as f64 >= due);
        if let Some(k) = found {
            delays.push((record.writes[next + k].0 as f64 - due) / 1e3);
            next += k + 1;
        }
    }

    let ticks = driver.len().saturating_sub(1);
    Ok(Judgement {
        true_error: tracking(&truth_errors.max_error, &scene, percent),
        sensed_error: tracking(&sensed, &scene, percent),
        stamping: Stamping {
            readings: fresh.len(),
            matched: stamp_errors.len(),
            error: Spread::of(stamp_errors),
        },
        input: InputTiming {
            ticks,
            landed: delays.len(),
            delay: Spread::of(delays),
        },
        tick_us: period * 1e6,
    })
}

/// The run's metrics of per-period worst errors `max_error` (absolute).
fn tracking(max_error: &[f64], scene: &Scene, percent: impl Fn(f64) -> f64) -> Tracking {
    let pct: Vec<f64> = max_error.iter().map(|&e| percent(e)).collect();
    let median_10_20_pct = pct.get(9..20).map(|w| {
        let mut w = w.to_vec();
        w.sort_by(f64::total_cmp);
        w[w.len() / 2]
    });
    let [first, last] = scene.steady_periods();
    let (a, b) = (first as usize, last as usize);
    let steady_pct = (a >= 1 && b >= a && b <= pct.len()).then(|| pct[a - 1..b].iter().copied().fold(0.0, f64::max));
    Tracking {
        period_max_error_pct: pct,
        median_10_20_pct,
        steady_pct,
    }
}

impl Record {
    /// The box's λ1 at `clock_ns`: cubic Hermite between the two steps
    /// around it, in the balloon's time (linear in the clock within a step);
    /// `None` outside the record.
    fn stretch_at(&self, clock_ns: f64) -> Option<f64> {
        let k = self.states.partition_point(|s| (s.0 as f64) < clock_ns);
        let (b, a) = (self.states.get(k)?, self.states.get(k.checked_sub(1)?)?);
        let span = (b.0 - a.0) as f64;
        let s = if span > 0.0 {
            (clock_ns - a.0 as f64) / span
        } else {
            1.0
        };
        let h = b.1 - a.1;
        let (s2, s3) = (s * s, s * s * s);
        Some(
            (2.0 * s3 - 3.0 * s2 + 1.0) * a.2
                + (s3 - 2.0 * s2 + s) * h * a.3
                + (-2.0 * s3 + 3.0 * s2) * b.2
                + (s3 - s2) * h * b.3,
        )
    }
}

/// The box's record, or why it cannot be read.
fn read_truth(path: &Path) -> Result<Record, TruthError> {
    let err = |why: String| file_error(path, why);
    let table = Table::open(path).map_err(TruthError::Run)?;
    if table.header().iter().collect::<Vec<_>>().join(",") != TRUTH_HEADER {
        return Err(err(format!(
            "not a record of balloon-daq --truth (its header is `{TRUTH_HEADER}`)"
        )));
    }
    let mut record = Record::default();
    for row in table.rows::<TruthRow>() {
        let row = row.map_err(TruthError::Run)?;
        let clock = row.clock_ns;
        match row.event {
            Event::State => record.states.push((clock, row.t, row.lambda1, row.lambda1_dot)),
            Event::Write => record.writes.push((clock, row.volts)),
            Event::Read => {
                let reading = row
                    .reading
                    .ok_or_else(|| err(format!("a read at clock_ns = {clock} without its reading")))?;
                record.reads.push((clock, reading));
            }
        }
    }
    if record.states.len() < 2 {
        return Err(err(
            "fewer than two states of the balloon: the box recorded nothing".into()
        ));
    }
    Ok(record)
}

/// driver.csv's rows, tick by tick.
fn read_driver(path: &Path) -> Result<Vec<DriverRow>, TruthError> {
    Table::open(path)
        .and_then(|table| table.rows().collect())
        .map_err(TruthError::Run)
}

/// A file's fault, named by its path.
fn file_error(path: &Path, why: impl std::fmt::Display) -> TruthError {
    TruthError::File {
        path: path.to_path_buf(),
        why: why.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_stretch_between_its_steps_is_exact_for_a_cubic() {
        // λ(t) = 1.8 + 0.1t − 0.02t² + 0.003t³ recorded at uneven steps,
        // its clock 2 µs a unit of the balloon's time from 1e9 ns.
        let f = |t: f64| 1.8 + 0.1 * t - 0.02 * t * t + 0.003 * t * t * t;
        let df = |t: f64| 0.1 - 0.04 * t + 0.009 * t * t;
        let clock = |t: f64| (1e9 + t * 2e3).round() as u64;
        let steps = [0.0, 0.0625, 0.125, 0.2, 0.3125, 0.375];
        let record = Record {
            states: steps.iter().map(|&t| (clock(t), t, f(t), df(t))).collect(),
            ..Record::default()
        };
        for t in [0.01, 0.1, 0.2, 0.25, 0.37] {
            let got = record.stretch_at(1e9 + t * 2e3).unwrap();
            assert!((got - f(t)).abs() < 1e-12, "t {t}: {got} vs {}", f(t));
        }
        assert_eq!(record.stretch_at(1e9 - 1.0), None);
        assert_eq!(record.stretch_at(1e9 + 0.4 * 2e3), None);
    }

    #[test]
    fn a_spread_is_of_the_signed_errors_and_their_sizes() {
        let s = Spread::of(vec![-3.0, 1.0, 2.0, -1.0]).unwrap();
        assert_eq!((s.count, s.mean_us, s.p50_abs_us, s.max_abs_us), (4, -0.25, 1.0, 3.0));
        assert_eq!(s.p99_abs_us, 3.0);
        assert_eq!(Spread::of(Vec::new()), None);
    }
}
