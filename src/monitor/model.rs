//! What the monitor knows of the loop, built from its telemetry messages
//! alone: pure (no clock, no I/O), so the tests feed it messages and read
//! it back.
//!
//! Memory is bounded whatever the run's length or tick rate: the records
//! kept span at most [`MAX_WINDOW_PERIODS`] periods and [`MAX_POINTS`]
//! points (a dense run keeps every k-th tick), the event log
//! [`EVENT_LOG`] entries.

use crate::wire::telemetry::*;
use std::collections::VecDeque;

/// The widest time window the charts offer, in periods.
pub const MAX_WINDOW_PERIODS: u32 = 32;
/// Points kept for the charts at most: a few times the columns of any
/// terminal over the widest window, so thinning never shows.
pub const MAX_POINTS: usize = 1 << 15;
/// Events kept in the log; older ones scroll away.
pub const EVENT_LOG: usize = 256;
/// A ticking plant publishes at least every 20 ms; this long without a
/// message, the loop is said to be silent.
pub const SILENT: std::time::Duration = std::time::Duration::from_secs(1);

/// One tick as the charts draw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub t: f64,
    pub lambda1: f64,
    /// NaN open loop.
    pub lambda_d: f64,
    pub voltage: f64,
}

/// An entry of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogLine {
    pub t: f64,
    pub kind: LogKind,
    pub text: String,
}

/// What a log line tells, as the telemetry's event kinds read (the loop's
/// own kinds, `tick::EventKind`, and the end of the run; a newer plant's
/// unknown ones kept by number).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogKind {
    FaultStart,
    FaultEnd,
    ControllerRestart,
    RunEnd,
    /// A kind this monitor does not know (a newer plant).
    Other(u32),
}

impl LogKind {
    fn of(kind: u32) -> Self {
        match kind {
            EVENT_FAULT_START => Self::FaultStart,
            EVENT_FAULT_END => Self::FaultEnd,
            EVENT_CONTROLLER_RESTART => Self::ControllerRestart,
            EVENT_RUN_END => Self::RunEnd,
            k => Self::Other(k),
        }
    }

    pub fn label(self) -> String {
        match self {
            Self::FaultStart => "fault".into(),
            Self::FaultEnd => "fault end".into(),
            Self::ControllerRestart => "restart".into(),
            Self::RunEnd => "run end".into(),
            Self::Other(k) => format!("event {k}"),
        }
    }
}

/// The ILC state of [`StatusMsg::ilc`], by name.
pub fn ilc_name(ilc: u32) -> &'static str {
    match ilc {
        ILC_OFF => "off",
        ILC_RAMPING => "ramping",
        ILC_LEARNING => "learning",
        ILC_FROZEN => "frozen",
        _ => "unknown",
    }
}

/// Where the loop stands, as far as the monitor can tell.
#[derive(Debug, Clone, PartialEq)]
pub enum LoopState {
    /// No service of the instance (yet).
    Waiting,
    /// Attached; no message yet (the plant sends once it ticks).
    Attached,
    Running,
    /// No message for [`SILENT`] or more, and no last message: the plant
    /// stalled (waiting for its controller) or died without its node being
    /// cleaned up yet (then the publisher still counts). How long, seconds.
    Silent(u64),
    /// The last message came (`TELEMETRY_ENDED`); how the run ended.
    Ended(String),
    /// No publisher any more, and no last message: the plant died.
    Gone,
}

/// The loop as its messages told it.
#[derive(Debug, Clone, Default)]
pub struct Model {
    run: Option<u64>,
    /// The batch the next message should carry.
    next_batch: u64,
    /// Messages this reader lost (batch gaps) in this run.
    pub messages_lost: u64,
    /// Messages taken in this run.
    pub messages: u64,
    pub status: Option<StatusMsg>,
    /// The last record's t.
    pub t: Option<f64>,
    points: VecDeque<Point>,
    events: VecDeque<LogLine>,
    /// Whether the last message has come, and the run's end text.
    ended: Option<String>,
    /// `None` while no reader is attached; then whether a publisher is there.
    plant: Option<bool>,
    /// How long since the last message (the feed's clock).
    silence: std::time::Duration,
    /// The daemons' loop threads, as last read from the kernel.
    pub loop_threads: Vec<super::threads::LoopThread>,
}

impl Model {
    /// Take one message. Another run's message starts the model afresh;
    /// a message of this run older than the last one is ignored.
    pub fn apply(&mut self, msg: &TelemetryMsg) {
        if self.run != Some(msg.run) {
            *self = Self {
                plant: self.plant,
                loop_threads: std::mem::take(&mut self.loop_threads),
                run: Some(msg.run),
                next_batch: msg.batch,
                ..Self::default()
            };
        }
        if msg.batch < self.next_batch {
            return;
        }
        self.messages_lost += msg.batch - self.next_batch;
        self.next_batch = msg.batch + 1;
        self.messages += 1;
        self.status = Some(msg.status);
        let stride = self.stride();
        for r in msg.records() {
            self.t = Some(r.t);
            if r.seq % stride == 0 {
                self.points.push_back(Point {
                    t: r.t,
                    lambda1: r.lambda1,
                    lambda_d: r.lambda_d,
                    voltage: r.voltage,
                });
            }
        }
        self.trim();
        for e in msg.events() {
            let kind = LogKind::of(e.kind);
            if kind == LogKind::RunEnd {
                self.ended = Some(e.text().to_string());
            }
            if self.events.len() == EVENT_LOG {
                self.events.pop_front();
            }
            self.events.push_back(LogLine {
                t: e.t,
                kind,
                text: e.text().to_string(),
            });
        }
        if msg.ended() && self.ended.is_none() {
            self.ended = Some(String::new());
        }
    }

    /// Whether a reader is attached and, if so, a publisher is there.
    pub fn set_plant(&mut self, plant: Option<bool>) {
        self.plant = plant;
    }

    /// How long since the last message came.
    pub fn set_silence(&mut self, silence: std::time::Duration) {
        self.silence = silence;
    }

    pub fn state(&self) -> LoopState {
        match (&self.ended, self.plant, &self.status) {
            (Some(text), _, _) => LoopState::Ended(text.clone()),
            (None, None, _) => LoopState::Waiting,
            (None, Some(false), Some(_)) => LoopState::Gone,
            (None, Some(_), None) => LoopState::Attached,
            (None, Some(true), Some(_)) if self.silence >= SILENT => LoopState::Silent(self.silence.as_secs()),
            (None, Some(true), Some(_)) => LoopState::Running,
        }
    }

    pub fn run(&self) -> Option<u64> {
        self.run
    }

    /// The points of the last `periods` periods (all kept when the period
    /// is not known yet), oldest first.
    pub fn window(&self, periods: u32) -> impl Iterator<Item = &Point> + '_ {
        let span = self.period().map_or(f64::INFINITY, |p| p * f64::from(periods));
        let from = self.t.unwrap_or(0.0) - span;
        let start = self.points.partition_point(|p| p.t < from);
        self.points.range(start..)
    }

    /// The event log, oldest first.
    pub fn events(&self) -> impl DoubleEndedIterator<Item = &LogLine> + ExactSizeIterator + '_ {
        self.events.iter()
    }

    pub fn points_kept(&self) -> usize {
        self.points.len()
    }

    fn period(&self) -> Option<f64> {
        self.status.map(|s| s.period).filter(|p| p.is_finite() && *p > 0.0)
    }

    /// Keep every `stride`-th tick, so that the widest window fits in
    /// [`MAX_POINTS`] (1 when the tick or the period is not known).
    fn stride(&self) -> u64 {
        let Some(s) = &self.status else { return 1 };
        let ticks = f64::from(MAX_WINDOW_PERIODS) * s.period / s.tick;
        if ticks.is_finite() && ticks > MAX_POINTS as f64 {
            (ticks / MAX_POINTS as f64).ceil() as u64
        } else {
            1
        }
    }

    /// Drop what is older than the widest window, or beyond [`MAX_POINTS`].
    fn trim(&mut self) {
        if let (Some(p), Some(t)) = (self.period(), self.t) {
            let from = t - p * f64::from(MAX_WINDOW_PERIODS);
            while self.points.front().is_some_and(|q| q.t < from) {
                self.points.pop_front();
            }
        }
        while self.points.len() > MAX_POINTS {
            self.points.pop_front();
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A status with a period of 10 and a tick of 0.1: 100 ticks a period.
    pub fn status() -> StatusMsg {
        let mut s = StatusMsg::new("ilc-pd G=5 Kp=2 Kd=8 lockstep 0 Hz wait=hybrid driver=model");
        s.tick = 0.1;
        s.period = 10.0;
        s
    }

    /// Message `batch` of `run` with the ticks `from..from + n`.
    pub fn msg(run: u64, batch: u64, from: u64, n: u64) -> TelemetryMsg {
        let mut m = TelemetryMsg::new(run, batch, status());
        for seq in from..from + n {
            m.push_record(RecordMsg {
                seq,
                t: seq as f64 * 0.1,
                lambda1: 1.5,
                voltage: 0.2,
                ..RecordMsg::EMPTY
            });
        }
        m.status.ticks = from + n;
        m
    }

    #[test]
    fn batch_gaps_count_as_lost_but_not_a_late_join() {
        let mut m = Model::default();
        m.apply(&msg(1, 40, 0, 64));
        assert_eq!(m.messages_lost, 0, "history starts where it starts");
        m.apply(&msg(1, 41, 64, 64));
        m.apply(&msg(1, 44, 256, 64));
        assert_eq!(m.messages_lost, 2);
        m.apply(&msg(1, 43, 192, 64));
        assert_eq!(m.messages, 3, "an older message is ignored");
        assert_eq!(m.status.unwrap().ticks, 320);
    }

    #[test]
    fn a_new_run_resets_everything() {
        let mut m = Model::default();
        m.set_plant(Some(true));
        let mut first = msg(1, 0, 0, 64);
        first.push_event(EventMsg::new(EVENT_FAULT_START, 1.0, None, "sensor-dropout"));
        first.push_event(EventMsg::new(EVENT_RUN_END, 6.3, None, "duration reached"));
        first.flags = TELEMETRY_ENDED;
        m.apply(&first);
        m.apply(&msg(1, 5, 64, 64));
        assert_eq!(m.state(), LoopState::Ended("duration reached".into()));
        assert_eq!((m.events().len(), m.messages_lost), (2, 4));
        m.apply(&msg(2, 3, 0, 10));
        assert_eq!(m.run(), Some(2));
        assert_eq!(m.state(), LoopState::Running);
        assert_eq!((m.events().len(), m.messages_lost, m.messages), (0, 0, 1));
        assert_eq!(m.points_kept(), 10);
        assert_eq!(m.t, Some(9.0 * 0.1));
    }

    #[test]
    fn records_are_bounded_by_the_widest_window() {
        let mut m = Model::default();
        // 100 ticks a period: 32 periods are 3200 points.
        for b in 0..100 {
            m.apply(&msg(1, b, b * 64, 64));
        }
        assert_eq!(m.t, Some(6399.0 * 0.1));
        assert!(m.points_kept() <= 3201, "{}", m.points_kept());
        assert!(m.points_kept() >= 3199, "{}", m.points_kept());
        let w: Vec<_> = m.window(3).collect();
        assert!((w.len() as i64 - 300).abs() <= 1, "{}", w.len());
        assert!(w[0].t >= 639.9 - 30.0 - 1e-9);
    }

    #[test]
    fn a_dense_run_is_thinned_to_fit() {
        let mut m = Model::default();
        let mut dense = msg(1, 0, 0, 0);
        dense.status.tick = 1e-4; // 100 000 ticks a period
        for b in 0..2000u64 {
            dense.batch = b;
            dense.records_len = 0;
            for seq in b * 64..(b + 1) * 64 {
                dense.push_record(RecordMsg {
                    seq,
                    t: seq as f64 * 1e-4,
                    ..RecordMsg::EMPTY
                });
            }
            m.apply(&dense);
        }
        // 128 000 ticks seen, one in ceil(3.2e6 / 32768) = 98 kept.
        assert_eq!(m.points_kept(), 128_000usize.div_ceil(98));
        assert!(m.points_kept() <= MAX_POINTS);
    }

    #[test]
    fn the_event_log_is_bounded_and_states_follow_the_plant() {
        let mut m = Model::default();
        assert_eq!(m.state(), LoopState::Waiting);
        m.set_plant(Some(true));
        assert_eq!(m.state(), LoopState::Attached);
        for b in 0..100 {
            let mut x = msg(1, b, b * 64, 64);
            for i in 0..4 {
                x.push_event(EventMsg::new(
                    EVENT_FAULT_START,
                    b as f64,
                    None,
                    &format!("fault {b}.{i}"),
                ));
            }
            m.apply(&x);
        }
        assert_eq!(m.state(), LoopState::Running);
        m.set_silence(std::time::Duration::from_millis(2500));
        assert_eq!(m.state(), LoopState::Silent(2));
        m.set_silence(std::time::Duration::from_millis(20));
        assert_eq!(m.state(), LoopState::Running);
        assert_eq!(m.events().len(), EVENT_LOG);
        assert_eq!(m.events().last().unwrap().text, "fault 99.3");
        m.set_plant(Some(false));
        assert_eq!(m.state(), LoopState::Gone);
    }
}
