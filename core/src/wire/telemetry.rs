//! The telemetry the plant publishes for anyone watching the loop live
//! (`balloon monitor`, a script, a bridge to another tool): every tick's
//! record, the faults and restarts as they happen, and a status of the
//! loop's counters — on `<instance>/telemetry`, read by up to
//! [`TELEMETRY_READERS`] at once. docs/wire.md gives every offset.
//!
//! One message type carries all three, so a reader opens one service and
//! each message stands on its own: up to [`TELEMETRY_RECORDS`] ticks, the
//! events since the message before, and the status as of its last tick.
//! The plant never waits for a reader: a reader that falls behind loses
//! whole messages (`batch` numbers then jump), never stalls the loop.

use crate::tick::{Event, EventKind};
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// The version of the telemetry layout ([`TelemetryMsg::version`]).
pub const TELEMETRY_VERSION: u32 = 1;

/// Ticks in one message at most.
pub const TELEMETRY_RECORDS: usize = 64;
/// Events in one message at most; more in one interval go in the next.
pub const TELEMETRY_EVENTS: usize = 8;
/// Periods whose max error the status carries: the last ones, the open one
/// included.
pub const TELEMETRY_PERIODS: usize = 32;
/// Readers the service admits at once.
pub const TELEMETRY_READERS: usize = 8;
/// Messages a reader that joins late receives at once (iceoryx2's history):
/// up to 64 × 64 ticks, and the latest status.
pub const TELEMETRY_HISTORY: usize = 64;

/// [`TelemetryMsg::flags`]: the run is over; this is the last message, and
/// its status holds the final figures.
pub const TELEMETRY_ENDED: u32 = 1;

/// [`RecordMsg::flags`]: the safe voltage was applied over the tick.
pub const RECORD_SAFE: u32 = 1;
/// No new command: the last one's plan, or the last one held.
pub const RECORD_HELD: u32 = 2;
/// An older sample's answer, come after its deadline.
pub const RECORD_LATE: u32 = 4;
/// The sensor dropped the reading: λ1 is the last good one again.
pub const RECORD_STALE: u32 = 8;
/// The tick started late against its schedule (realtime: more than half a
/// tick).
pub const RECORD_BEHIND: u32 = 16;

/// [`EventMsg::kind`]: a fault began (`text`: its kind).
pub const EVENT_FAULT_START: u32 = 1;
/// A fault ended (`text`: its kind and what the plant did meanwhile).
pub const EVENT_FAULT_END: u32 = 2;
/// Commands now come from another controller process than before.
pub const EVENT_CONTROLLER_RESTART: u32 = 3;
/// The run is over (`text`: how it ended).
pub const EVENT_RUN_END: u32 = 4;

/// [`StatusMsg::ilc`]: no learning law, or `K_ILC = 0` still.
pub const ILC_OFF: u32 = 0;
/// Learning, with `K_ILC` still ramping up (below 0.99).
pub const ILC_RAMPING: u32 = 1;
pub const ILC_LEARNING: u32 = 2;
/// The controller learns nothing from these ticks (an outage, the period
/// after one or after a restart, a dropped reading).
pub const ILC_FROZEN: u32 = 3;

/// One tick as the plant recorded it (the row `trace.csv` has for it).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct RecordMsg {
    pub seq: u64,
    pub t: f64,
    pub lambda1: f64,
    pub lambda1_dot: f64,
    /// The voltage applied over the tick.
    pub voltage: f64,
    /// λ1d and `λ1d − λ1` against the scene's reference (NaN open loop).
    pub lambda_d: f64,
    pub error: f64,
    /// The applied command's feedback and learned terms (NaN open loop).
    pub phi_pd: f64,
    pub phi_ilc: f64,
    /// `RECORD_*` bits.
    pub flags: u32,
    pub reserved: u32,
}

/// Something that happened, once.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct EventMsg {
    /// `EVENT_*`.
    pub kind: u32,
    pub reserved: u32,
    /// When it happened, t0.
    pub t: f64,
    /// A fault's start (for its end), t0; NaN otherwise.
    pub since: f64,
    /// UTF-8, NUL-padded.
    pub text: [u8; 104],
}

/// A latency distribution's p50, p99, p99.9 and max, ns: the one type of
/// them, in the status on the wire (its layout is docs/wire.md's), in
/// `summary.json` (serde, the same four names) and in what `balloon monitor`
/// shows ([`crate::output::Latency::percentiles`] takes them).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct Percentiles {
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

/// The loop's figures so far.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct StatusMsg {
    /// The scene in one line (UTF-8, NUL-padded): kind, G, gains, mode,
    /// tick rate, wait strategy, driver.
    pub scene: [u8; 128],
    /// Ticks per wall-clock second: scheduled (realtime) or measured so far (lockstep).
    pub tick_hz: f64,
    /// The tick and the excitation period, t0; the run's end, t0.
    pub tick: f64,
    pub period: f64,
    pub duration: f64,
    /// A, and the bound a period's max error is judged against (A: the
    /// paper's "stable"); NaN open loop.
    pub amplitude: f64,
    pub bound: f64,
    /// `K_ILC` at the last tick (0 without learning).
    pub k_ilc: f64,
    /// Share of a core the plant used since its first tick.
    pub cpu_share: f64,
    /// Ticks recorded (the last one's n + 1), and ticks by how their
    /// command was served — of the records the telemetry took, if it had to
    /// drop some (`records_dropped`), until the last message has the run's.
    pub ticks: u64,
    pub fresh: u64,
    pub late: u64,
    pub planned: u64,
    pub held: u64,
    pub safe: u64,
    /// Answers by when they came (realtime: on time, after their deadline,
    /// not before the next tick).
    pub on_time_commands: u64,
    pub late_commands: u64,
    pub missing_commands: u64,
    pub dropped_readings: u64,
    /// Ticks that started late against their schedule (more than half a tick).
    pub behind: u64,
    pub faults: u64,
    pub restarts: u64,
    /// Records the plant could not hand to its telemetry thread (it fell behind).
    pub records_dropped: u64,
    /// How late ticks started (realtime), and sample → answer.
    pub lateness_ns: Percentiles,
    pub round_trip_ns: Percentiles,
    /// `ILC_*`.
    pub ilc: u32,
    /// How many of `period_max_error` are set, the first being period
    /// `first_period` (1-based).
    pub periods_len: u32,
    pub first_period: u64,
    /// `max |e|` per period, the open period's so far last.
    pub period_max_error: [f64; TELEMETRY_PERIODS],
}

/// What the plant publishes on `<instance>/telemetry`, at most every
/// [`TELEMETRY_RECORDS`] ticks and at least every 20 ms of wall clock.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("balloon::Telemetry")]
pub struct TelemetryMsg {
    /// [`TELEMETRY_VERSION`].
    pub version: u32,
    /// [`TELEMETRY_ENDED`].
    pub flags: u32,
    /// Identifies the plant run (its start, ns since the Unix epoch): a new
    /// run on the same instance has another.
    pub run: u64,
    /// Messages of this run, from 0: a gap is messages this reader lost.
    pub batch: u64,
    pub status: StatusMsg,
    pub events_len: u32,
    pub records_len: u32,
    pub events: [EventMsg; TELEMETRY_EVENTS],
    pub records: [RecordMsg; TELEMETRY_RECORDS],
}

impl RecordMsg {
    pub const EMPTY: Self = Self {
        seq: 0,
        t: 0.0,
        lambda1: 0.0,
        lambda1_dot: 0.0,
        voltage: 0.0,
        lambda_d: f64::NAN,
        error: f64::NAN,
        phi_pd: f64::NAN,
        phi_ilc: f64::NAN,
        flags: 0,
        reserved: 0,
    };
}

impl EventMsg {
    /// The message of a loop's event.
    pub fn of(e: &Event) -> Self {
        let kind = match e.kind {
            EventKind::FaultStart => EVENT_FAULT_START,
            EventKind::FaultEnd => EVENT_FAULT_END,
            EventKind::ControllerRestart => EVENT_CONTROLLER_RESTART,
        };
        Self::new(kind, e.t, e.since, &e.text)
    }

    /// An event of `kind` at `t` (a fault's end: `since` its start).
    pub fn new(kind: u32, t: f64, since: Option<f64>, text: &str) -> Self {
        let mut e = Self {
            kind,
            reserved: 0,
            t,
            since: since.unwrap_or(f64::NAN),
            text: [0; 104],
        };
        put_text(&mut e.text, text);
        e
    }

    pub fn text(&self) -> &str {
        text(&self.text)
    }
}

impl StatusMsg {
    /// A status with the scene line `scene` and nothing counted yet.
    pub fn new(scene: &str) -> Self {
        let mut s = Self {
            scene: [0; 128],
            tick_hz: 0.0,
            tick: 0.0,
            period: 0.0,
            duration: 0.0,
            amplitude: f64::NAN,
            bound: f64::NAN,
            k_ilc: 0.0,
            cpu_share: 0.0,
            ticks: 0,
            fresh: 0,
            late: 0,
            planned: 0,
            held: 0,
            safe: 0,
            on_time_commands: 0,
            late_commands: 0,
            missing_commands: 0,
            dropped_readings: 0,
            behind: 0,
            faults: 0,
            restarts: 0,
            records_dropped: 0,
            lateness_ns: Percentiles::default(),
            round_trip_ns: Percentiles::default(),
            ilc: ILC_OFF,
            periods_len: 0,
            first_period: 1,
            period_max_error: [f64::NAN; TELEMETRY_PERIODS],
        };
        put_text(&mut s.scene, scene);
        s
    }

    pub fn scene(&self) -> &str {
        text(&self.scene)
    }

    /// `(k, max |e|)` of the periods carried, oldest first.
    pub fn periods(&self) -> impl Iterator<Item = (u64, f64)> + '_ {
        let len = (self.periods_len as usize).min(TELEMETRY_PERIODS);
        self.period_max_error[..len]
            .iter()
            .enumerate()
            .map(|(i, &e)| (self.first_period + i as u64, e))
    }
}

impl TelemetryMsg {
    /// An empty message `batch` of run `run`.
    pub fn new(run: u64, batch: u64, status: StatusMsg) -> Self {
        Self {
            version: TELEMETRY_VERSION,
            flags: 0,
            run,
            batch,
            status,
            events_len: 0,
            records_len: 0,
            events: [EventMsg::new(0, 0.0, None, ""); TELEMETRY_EVENTS],
            records: [RecordMsg::EMPTY; TELEMETRY_RECORDS],
        }
    }

    /// The records carried, in tick order.
    pub fn records(&self) -> &[RecordMsg] {
        &self.records[..(self.records_len as usize).min(TELEMETRY_RECORDS)]
    }

    /// The events carried, in order.
    pub fn events(&self) -> &[EventMsg] {
        &self.events[..(self.events_len as usize).min(TELEMETRY_EVENTS)]
    }

    /// Add a record; `false` if the message is full.
    pub fn push_record(&mut self, r: RecordMsg) -> bool {
        let n = self.records_len as usize;
        if n >= TELEMETRY_RECORDS {
            return false;
        }
        self.records[n] = r;
        self.records_len += 1;
        true
    }

    /// Add an event; `false` if the message is full.
    pub fn push_event(&mut self, e: EventMsg) -> bool {
        let n = self.events_len as usize;
        if n >= TELEMETRY_EVENTS {
            return false;
        }
        self.events[n] = e;
        self.events_len += 1;
        true
    }

    pub fn ended(&self) -> bool {
        self.flags & TELEMETRY_ENDED != 0
    }
}

/// `s` into `buf`, cut at a character boundary to fit, NUL-padded.
fn put_text(buf: &mut [u8], s: &str) {
    let mut end = s.len().min(buf.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    buf.fill(0);
    buf[..end].copy_from_slice(&s.as_bytes()[..end]);
}

/// The UTF-8 text up to the first NUL (what is not UTF-8 is left out).
fn text(buf: &[u8]) -> &str {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    match std::str::from_utf8(&buf[..end]) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&buf[..e.valid_up_to()]).unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// The layout documented in docs/wire.md.
    #[test]
    fn layout_is_as_documented() {
        assert_eq!(size_of::<RecordMsg>(), 80);
        assert_eq!(
            [
                offset_of!(RecordMsg, voltage),
                offset_of!(RecordMsg, phi_ilc),
                offset_of!(RecordMsg, flags)
            ],
            [32, 64, 72]
        );
        assert_eq!(size_of::<EventMsg>(), 128);
        assert_eq!(offset_of!(EventMsg, text), 24);
        assert_eq!(size_of::<Percentiles>(), 32);
        assert_eq!(
            [
                offset_of!(StatusMsg, tick_hz),
                offset_of!(StatusMsg, ticks),
                offset_of!(StatusMsg, records_dropped),
                offset_of!(StatusMsg, lateness_ns),
                offset_of!(StatusMsg, round_trip_ns),
                offset_of!(StatusMsg, ilc),
                offset_of!(StatusMsg, periods_len),
                offset_of!(StatusMsg, first_period),
                offset_of!(StatusMsg, period_max_error),
            ],
            [128, 192, 296, 304, 336, 368, 372, 376, 384]
        );
        assert_eq!(size_of::<StatusMsg>(), 384 + 8 * TELEMETRY_PERIODS);
        let status = size_of::<StatusMsg>();
        assert_eq!(offset_of!(TelemetryMsg, status), 24);
        assert_eq!(offset_of!(TelemetryMsg, events_len), 24 + status);
        assert_eq!(offset_of!(TelemetryMsg, events), 32 + status);
        assert_eq!(offset_of!(TelemetryMsg, records), 32 + status + 128 * TELEMETRY_EVENTS);
        assert_eq!(
            size_of::<TelemetryMsg>(),
            32 + status + 128 * TELEMETRY_EVENTS + 80 * TELEMETRY_RECORDS
        );
    }

    #[test]
    fn texts_are_cut_at_a_character_and_read_back() {
        let long = "λ".repeat(100);
        let e = EventMsg::new(EVENT_FAULT_START, 1.0, None, &long);
        assert_eq!(e.text(), "λ".repeat(52));
        assert!(e.since.is_nan());
        let s = StatusMsg::new("pd G=3");
        assert_eq!(s.scene(), "pd G=3");
        let mut bad = [0u8; 8];
        bad[..3].copy_from_slice(&[b'a', 0xff, b'b']);
        assert_eq!(text(&bad), "a");
    }

    #[test]
    fn a_message_holds_what_fits_and_says_when_full() {
        let mut m = TelemetryMsg::new(7, 0, StatusMsg::new(""));
        for n in 0..TELEMETRY_RECORDS as u64 {
            assert!(m.push_record(RecordMsg {
                seq: n,
                ..RecordMsg::EMPTY
            }));
        }
        assert!(!m.push_record(RecordMsg::EMPTY));
        assert_eq!(m.records().len(), TELEMETRY_RECORDS);
        assert_eq!(m.records()[63].seq, 63);
        for _ in 0..TELEMETRY_EVENTS {
            assert!(m.push_event(EventMsg::new(EVENT_RUN_END, 0.0, None, "")));
        }
        assert!(!m.push_event(EventMsg::new(EVENT_RUN_END, 0.0, None, "")));
        // A forged length reads no further than the arrays.
        m.records_len = u32::MAX;
        assert_eq!(m.records().len(), TELEMETRY_RECORDS);
        let mut s = StatusMsg::new("");
        s.periods_len = 2;
        s.first_period = 9;
        s.period_max_error[..2].copy_from_slice(&[0.1, 0.2]);
        assert_eq!(s.periods().collect::<Vec<_>>(), [(9, 0.1), (10, 0.2)]);
    }
}
