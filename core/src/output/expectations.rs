//! A scene's `[expect]` checked against what its run observed: one
//! [`Expectation`] per key the scene states, in `summary.json`'s
//! `expectations`, a line each in the printed table, and exit 6
//! ([`crate::exit::EXPECTATION`]) for a run that finished but missed one. A
//! run that failed for another reason, or was stopped by a signal before
//! its end, keeps its own code, and its expectations are reported as not
//! evaluated (`met: null`), never as met: a part of a run says nothing of
//! the bounds of the whole.

use super::Summary;
use crate::scene::Expect;
use serde::{Deserialize, Serialize};

/// A bound, or what a run showed against it: one number, or a range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Value {
    One(f64),
    Range([f64; 2]),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::One(v) => write!(f, "{v}"),
            Self::Range([lo, hi]) => write!(f, "[{lo}, {hi}]"),
        }
    }
}

/// One key of `[expect]`, and how the run did against it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expectation {
    /// The key, e.g. `steady_max_error_pct`.
    pub key: String,
    /// The bound the scene states: an upper bound, or `[lo, hi]`.
    pub bound: Value,
    /// What the run showed; null if it has no such thing (an open loop has
    /// no steady error, a lockstep run no late commands). `measured` in
    /// summary.json, as it always was: in the code that word is the
    /// derivative source's alone.
    #[serde(rename = "measured")]
    pub observed: Option<Value>,
    /// Whether the bound was met; null if it was not evaluated (the run
    /// failed for another reason, or was stopped before its end).
    pub met: Option<bool>,
}

impl Expectation {
    /// `key: observed value against bound — met / MISSED / not evaluated`, for the
    /// printed table.
    pub fn line(&self) -> String {
        let observed = self.observed.map_or("not measured".to_string(), |m| m.to_string());
        let verdict = match self.met {
            Some(true) => "met",
            Some(false) => "MISSED",
            None => "not evaluated (the run did not finish)",
        };
        let relation = if matches!(self.bound, Value::Range(_)) {
            "within"
        } else {
            "≤"
        };
        format!(
            "{}: {observed}, expected {relation} {}: {verdict}",
            self.key, self.bound
        )
    }
}

/// The expectations of `expect` against `summary`, evaluated only if the
/// run finished: exit 0 and no error (a run stopped by SIGINT or SIGTERM
/// exits 0 too, with its `error` saying so).
pub fn evaluate(expect: &Expect, summary: &Summary) -> Vec<Expectation> {
    let finished = summary.exit_code == 0 && summary.error.is_none();
    against(expect, Some(summary))
        .into_iter()
        .map(|(key, bound, observed, met)| Expectation {
            key,
            bound,
            observed,
            // Not observed is not met: a bound the run cannot show it kept.
            met: finished.then_some(met.unwrap_or(false)),
        })
        .collect()
}

/// The expectations of `expect` for a run that ended without a summary (it
/// failed before it could write one): every key stated, none evaluated.
pub fn not_evaluated(expect: &Expect) -> Vec<Expectation> {
    against(expect, None)
        .into_iter()
        .map(|(key, bound, _, _)| Expectation {
            key,
            bound,
            observed: None,
            met: None,
        })
        .collect()
}

/// A key, its bound, what was observed, and whether that is within it.
type Row = (String, Value, Option<Value>, Option<bool>);

/// Each key `expect` states, in the order of config/README.md: its bound,
/// what `summary` observed, and whether that is within the bound.
fn against(expect: &Expect, summary: Option<&Summary>) -> Vec<Row> {
    let loop_stats = summary.and_then(|s| s.loop_stats.as_ref());
    let realtime = loop_stats.and_then(|l| l.realtime.as_ref());
    let faults = loop_stats.map_or(0, |l| l.faults.len() as u64 + l.faults_unlisted);
    // In process there is no supervisor, and so no restart: 0.
    let restarts = summary.map(|s| s.daemons.as_ref().map_or(0, |d| d.restarts));
    let upper = |key: &str, bound: Option<f64>, observed: Option<f64>| {
        bound.map(|b| {
            (
                key.to_string(),
                Value::One(b),
                observed.map(Value::One),
                observed.map(|m| m <= b),
            )
        })
    };
    let count = |key: &str, bound: Option<u64>, observed: Option<u64>| {
        upper(key, bound.map(|b| b as f64), observed.map(|m| m as f64))
    };
    let late_fraction = realtime.map(|r| r.late_commands as f64 / r.ticks.max(1) as f64);
    let range = expect.lambda1_range.map(|[lo, hi]| {
        let observed = summary.and_then(|s| s.lambda1_min.zip(s.lambda1_max));
        (
            "lambda1_range".to_string(),
            Value::Range([lo, hi]),
            observed.map(|(a, b)| Value::Range([a, b])),
            observed.map(|(a, b)| lo <= a && b <= hi),
        )
    });
    let field = |f: fn(&Summary) -> Option<f64>| summary.and_then(f);
    [
        upper(
            "steady_max_error_pct",
            expect.steady_max_error_pct,
            field(|s| s.steady_max_error_pct),
        ),
        upper(
            "steady_max_error",
            expect.steady_max_error,
            field(|s| s.steady_max_error),
        ),
        upper("max_late_fraction", expect.max_late_fraction, late_fraction),
        count("max_missing", expect.max_missing, realtime.map(|r| r.missing_commands)),
        count("max_faults", expect.max_faults, summary.map(|_| faults)),
        count("max_restarts", expect.max_restarts, restarts),
        range,
        upper("max_voltage", expect.max_voltage, field(|s| s.voltage_max)),
        upper(
            "max_wall_seconds",
            expect.max_wall_seconds,
            field(|s| Some(s.wall_seconds)),
        ),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// Whether a finished run missed any of `expectations`.
pub fn missed(expectations: &[Expectation]) -> bool {
    expectations.iter().any(|e| e.met == Some(false))
}

/// Check `scene`'s `[expect]` against `summary` and record the result in it:
/// `expectations` (none for a scene without the section), and exit 6 for a
/// finished run that missed one.
pub fn apply(scene: &crate::scene::Scene, summary: &mut Summary) {
    if scene.expect.is_empty() {
        return;
    }
    let expectations = evaluate(&scene.expect, summary);
    if summary.exit_code == 0 && missed(&expectations) {
        summary.exit_code = i32::from(crate::exit::EXPECTATION);
    }
    summary.expectations = Some(expectations);
}
