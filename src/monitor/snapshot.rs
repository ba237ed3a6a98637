//! `balloon monitor --once`: the latest status as JSON, with readable names
//! and units (µs), and `null` wherever the loop has no such figure (open
//! loop's bound, a period with no error yet), never a NaN.

use super::model::{ilc_name, LoopState, Model};
use crate::wire::telemetry::Percentiles;
use serde::ser::SerializeStruct;
use serde::{Serialize, Serializer};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    pub instance: String,
    /// The plant run (ns since the Unix epoch at its start).
    pub run: Option<u64>,
    /// `running`, `ended`, `gone` (no publisher, no last message),
    /// `silent` (no message for a second) or `attached` (no message yet).
    pub state: &'static str,
    pub scene: String,
    /// The last record's t, t0.
    pub t: Option<f64>,
    pub tick: Option<f64>,
    pub period: Option<f64>,
    pub duration: Option<f64>,
    pub tick_hz: Option<f64>,
    pub amplitude: Option<f64>,
    pub bound: Option<f64>,
    pub ticks: u64,
    pub counters: Counters,
    /// Messages this reader lost since it joined (gaps in `batch`).
    pub messages_lost: u64,
    /// The telemetry's percentiles (ns), written in µs as `lateness_us`.
    #[serde(rename = "lateness_us", serialize_with = "in_us")]
    pub lateness: Percentiles,
    #[serde(rename = "round_trip_us", serialize_with = "in_us")]
    pub round_trip: Percentiles,
    pub cpu_share: Option<f64>,
    pub ilc: &'static str,
    pub k_ilc: Option<f64>,
    pub period_max_error: Vec<PeriodError>,
    pub ended: bool,
    /// How the run ended (the RUN_END event's text), when it did.
    pub end: Option<String>,
    /// The daemons' loop threads as the kernel has them (running daemons only).
    pub loop_threads: Vec<super::threads::LoopThread>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Counters {
    pub fresh: u64,
    pub late: u64,
    pub planned: u64,
    pub held: u64,
    pub safe: u64,
    pub on_time_commands: u64,
    pub late_commands: u64,
    pub missing_commands: u64,
    pub dropped_readings: u64,
    pub behind: u64,
    pub faults: u64,
    pub restarts: u64,
    pub records_dropped: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeriodError {
    pub period: u64,
    pub max_error: Option<f64>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Percentiles as the snapshot writes them: their four names, in µs (the
/// wire's ns / 1000) for a reader's eye.
fn in_us<S: Serializer>(p: &Percentiles, serializer: S) -> Result<S::Ok, S::Error> {
    let us = |ns: u64| ns as f64 / 1000.0;
    let mut s = serializer.serialize_struct("Percentiles", 4)?;
    s.serialize_field("p50", &us(p.p50))?;
    s.serialize_field("p99", &us(p.p99))?;
    s.serialize_field("p999", &us(p.p999))?;
    s.serialize_field("max", &us(p.max))?;
    s.end()
}

impl Snapshot {
    /// What `model` holds; `None` before its first message.
    pub fn of(model: &Model, instance: &str) -> Option<Self> {
        let s = model.status.as_ref()?;
        let (state, end) = match model.state() {
            LoopState::Ended(text) => ("ended", Some(text)),
            LoopState::Gone => ("gone", None),
            LoopState::Running => ("running", None),
            LoopState::Silent(_) => ("silent", None),
            LoopState::Attached | LoopState::Waiting => ("attached", None),
        };
        Some(Self {
            instance: instance.to_string(),
            run: model.run(),
            state,
            scene: s.scene().to_string(),
            t: model.t.and_then(finite),
            tick: finite(s.tick),
            period: finite(s.period),
            duration: finite(s.duration),
            tick_hz: finite(s.tick_hz),
            amplitude: finite(s.amplitude),
            bound: finite(s.bound),
            ticks: s.ticks,
            counters: Counters {
                fresh: s.fresh,
                late: s.late,
                planned: s.planned,
                held: s.held,
                safe: s.safe,
                on_time_commands: s.on_time_commands,
                late_commands: s.late_commands,
                missing_commands: s.missing_commands,
                dropped_readings: s.dropped_readings,
                behind: s.behind,
                faults: s.faults,
                restarts: s.restarts,
                records_dropped: s.records_dropped,
            },
            messages_lost: model.messages_lost,
            lateness: s.lateness_ns,
            round_trip: s.round_trip_ns,
            cpu_share: finite(s.cpu_share),
            ilc: ilc_name(s.ilc),
            k_ilc: finite(s.k_ilc),
            period_max_error: s
                .periods()
                .map(|(period, e)| PeriodError {
                    period,
                    max_error: finite(e),
                })
                .collect(),
            ended: end.is_some(),
            end: end.filter(|t| !t.is_empty()),
            loop_threads: model.loop_threads.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::monitor::model::tests::msg;
    use crate::wire::telemetry::*;

    #[test]
    fn the_snapshot_names_the_figures_and_has_no_nan() {
        let mut m = Model::default();
        assert_eq!(Snapshot::of(&m, "x"), None);
        m.set_plant(Some(true));
        let mut x = msg(9, 0, 0, 64);
        x.status.round_trip_ns = Percentiles {
            p50: 1500,
            p99: 2500,
            p999: 3500,
            max: 40_000,
        };
        x.status.periods_len = 2;
        x.status.first_period = 4;
        x.status.period_max_error[..2].copy_from_slice(&[0.25, f64::NAN]);
        x.status.ilc = ILC_FROZEN;
        x.status.late_commands = 17;
        m.apply(&x);
        let s = Snapshot::of(&m, "x").unwrap();
        assert_eq!((s.state, s.ilc, s.ended, s.run), ("running", "frozen", false, Some(9)));
        assert_eq!(s.round_trip.max, 40_000);
        assert_eq!(s.counters.late_commands, 17);
        assert_eq!(s.t, Some(63.0 * 0.1));
        let json = serde_json::to_string(&s).unwrap();
        assert!(!json.contains("NaN") && !json.to_lowercase().contains("nan"), "{json}");
        assert!(json.contains(r#""period_max_error":[{"period":4,"max_error":0.25},{"period":5,"max_error":null}]"#));
        assert!(json.contains(r#""bound":null"#), "open loop: {json}");
        assert!(
            json.contains(r#""round_trip_us":{"p50":1.5,"p99":2.5,"p999":3.5,"max":40.0}"#),
            "{json}"
        );
    }
}
