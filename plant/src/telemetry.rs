//! The plant's telemetry on `<instance>/telemetry`: every tick's record,
//! the faults and restarts as they come, and the loop's status, for any
//! reader (`balloon monitor`).
//!
//! The tick's part is one push onto a wait-free ring (a copy of the record
//! and of the link's figures, no system call, no lock): the loop never
//! waits for telemetry, and with the ring full the record is dropped and
//! counted. A thread of its own drains the ring every few milliseconds,
//! keeps the figures a watcher wants — the recorder's own [`Tracking`] (so a
//! record's λ1d and error are `trace.csv`'s), the latency histograms — and
//! publishes a message when it holds [`TELEMETRY_RECORDS`] ticks or
//! [`FLUSH_EVERY`] has passed. Readers never reach the tick thread at all.

use crate::cycle::{self, LinkStatus, Watcher};
use balloon_core::control::LearningSchedule;
use balloon_core::ipc::{self, telemetry::TelemetryPublisher};
use balloon_core::job::{self, Start};
use balloon_core::output::{Latency, ServedCounts, Summary, Tracking};
use balloon_core::scene::{ControlKind, LoopMode, Scene};
use balloon_core::tick::{Record, Served};
use balloon_core::usage::cpu_time;
use balloon_core::wire::telemetry::*;
use std::collections::VecDeque;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

/// A message goes out at least this often while ticks come.
pub const FLUSH_EVERY: Duration = Duration::from_millis(20);
/// The status's percentiles are recomputed at most this often (a quantile
/// of the histogram walks its buckets: tens of µs, off the tick).
const PERCENTILES_EVERY: Duration = Duration::from_millis(100);
/// How long the thread sleeps when the ring is empty.
const IDLE: Duration = Duration::from_millis(2);
/// Ticks the ring holds: 13 ms of a lockstep run at full speed (300 000
/// ticks/s), six times the thread's idle sleep; small enough (about 1 MB)
/// to stay in cache.
pub const RING: usize = 1 << 12;

/// One tick, as the cycle handed it over.
#[derive(Debug, Clone, Copy)]
pub struct TickEntry {
    pub record: Record,
    pub stale: bool,
    pub dropped_readings: u64,
    pub link: LinkStatus,
    /// Ticks the ring had no room for before this one.
    pub lost: u64,
}

// The ring's slots are sized for ticks, its common entry; boxing a tick
// would allocate on the tick thread.
#[allow(clippy::large_enum_variant)]
enum Entry {
    Tick(TickEntry),
    /// The run is over: how it ended, and the final figures.
    End(Box<EndOfRun>, HandoffCounts),
}

/// How the run ended, for the last message.
#[derive(Debug, Clone)]
pub struct EndOfRun {
    pub text: String,
    pub summary: Option<Summary>,
}

/// What the tick thread handed over in all: the ticks recorded, and those
/// the ring had no room for (the last ones among them, too).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HandoffCounts {
    pub ticks: u64,
    pub lost: u64,
}

/// The tick thread's end: hands each tick to the telemetry thread.
pub struct Telemetry {
    tx: rtrb::Producer<Entry>,
    handed: HandoffCounts,
    thread: Option<JoinHandle<()>>,
}

impl Telemetry {
    /// Start the telemetry of `scene`'s run on the service `name`. A service
    /// that cannot be opened is logged and leaves the loop without telemetry.
    pub fn start(scene: &Scene, start: &Start, name: &str, node_name: &str) -> Self {
        let (tx, rx) = rtrb::RingBuffer::new(RING);
        let composer = TelemetryComposer::new(scene, start);
        let (name, node_name) = (name.to_string(), node_name.to_string());
        let thread = std::thread::Builder::new()
            .name("telemetry".into())
            .spawn(move || publish(rx, composer, &name, &node_name));
        let thread = match thread {
            Ok(t) => Some(t),
            Err(e) => {
                tracing::warn!("no telemetry for this run: cannot start its thread: {e}");
                None
            }
        };
        Self {
            tx,
            handed: HandoffCounts::default(),
            thread,
        }
    }

    /// End the telemetry: the last message says how the run ended, with the
    /// figures of its summary.
    pub fn end(mut self, ending: EndOfRun) {
        self.finish(ending);
    }

    fn finish(&mut self, ending: EndOfRun) {
        let Some(thread) = self.thread.take() else {
            return;
        };
        let mut entry = Entry::End(Box::new(ending), self.handed);
        // The thread drains the ring within milliseconds; the end waits for room.
        loop {
            match self.tx.push(entry) {
                Ok(()) => break,
                Err(rtrb::PushError::Full(e)) if !thread.is_finished() => {
                    entry = e;
                    std::thread::sleep(IDLE);
                }
                Err(_) => break,
            }
        }
        let _ = thread.join();
    }
}

impl Drop for Telemetry {
    fn drop(&mut self) {
        self.finish(EndOfRun {
            text: "the plant stopped".into(),
            summary: None,
        });
    }
}

impl Watcher for Telemetry {
    fn tick(&mut self, record: &Record, stale: bool, dropped_readings: u64, link: &LinkStatus) {
        let entry = Entry::Tick(TickEntry {
            record: *record,
            stale,
            dropped_readings,
            link: *link,
            lost: self.handed.lost,
        });
        self.handed.ticks = record.n + 1;
        if self.tx.push(entry).is_err() {
            self.handed.lost += 1;
        }
    }
}

/// The telemetry thread: open the service, serve the run, say what it cost.
fn publish(rx: rtrb::Consumer<Entry>, composer: TelemetryComposer, name: &str, node_name: &str) {
    yield_to_the_loop();
    let (_node, publisher) = match open(name, node_name) {
        Ok(opened) => opened,
        Err(e) => return tracing::warn!("no telemetry for this run: {}", balloon_core::daemon::Chain(&e)),
    };
    let opened = thread_cpu();
    let ticks = serve(rx, composer, |msg| {
        if let Err(e) = publisher.send(msg) {
            tracing::debug!("telemetry message lost: {e}");
        }
    });
    let cpu = thread_cpu().saturating_sub(opened).as_secs_f64();
    tracing::info!(
        ticks,
        readers = publisher.readers(),
        "telemetry thread: {:.1} ms of CPU, {:.0} ns per tick (and {:.1} ms to open the service)",
        1e3 * cpu,
        1e9 * cpu / ticks.max(1) as f64,
        1e3 * opened.as_secs_f64()
    );
}

fn open(
    name: &str,
    node_name: &str,
) -> Result<
    (
        iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
        TelemetryPublisher,
    ),
    ipc::LinkError,
> {
    let node = ipc::node(node_name)?;
    let publisher = TelemetryPublisher::open(&node, name)?;
    Ok((node, publisher))
}

/// Give this thread the lowest priority (nice 19): on a machine whose cores
/// the daemons keep busy (lockstep polls without pause) the telemetry then
/// takes only what they leave, and drops ticks (counted) rather than slow
/// the loop. Best effort: a refusal is logged and changes nothing else.
fn yield_to_the_loop() {
    // SAFETY: plain system calls on this thread's own id, no memory passed.
    let done = unsafe { libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, 19) };
    if done != 0 {
        tracing::debug!(
            "telemetry thread left at its priority: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// The CPU time this thread has used.
fn thread_cpu() -> Duration {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID).map_or(Duration::ZERO, Duration::from)
}

/// Drain `rx` into `composer` and publish through `send` until the run ends
/// (or the plant is gone without saying so); the ticks taken.
fn serve(mut rx: rtrb::Consumer<Entry>, mut composer: TelemetryComposer, mut send: impl FnMut(&TelemetryMsg)) -> u64 {
    let mut last_flush = Instant::now();
    loop {
        let mut got = false;
        while let Ok(entry) = rx.pop() {
            got = true;
            match entry {
                Entry::Tick(tick) => {
                    if composer.tick(&tick) {
                        composer.flush(Instant::now(), &mut send);
                        last_flush = Instant::now();
                    }
                }
                Entry::End(ending, handed) => {
                    composer.end(&ending, handed, &mut send);
                    return composer.msg.status.ticks;
                }
            }
        }
        let now = Instant::now();
        if now.duration_since(last_flush) >= FLUSH_EVERY && composer.pending() {
            composer.flush(now, &mut send);
            last_flush = now;
        }
        if rx.is_abandoned() && rx.is_empty() {
            let ending = EndOfRun {
                text: "the plant stopped".into(),
                summary: None,
            };
            let status = &composer.msg.status;
            let handed = HandoffCounts {
                ticks: status.ticks,
                lost: status.records_dropped,
            };
            composer.end(&ending, handed, &mut send);
            return composer.msg.status.ticks;
        }
        if !got {
            std::thread::sleep(IDLE);
        }
    }
}

/// What composes the telemetry's messages: the figures it keeps and the
/// message being filled; pure, fed ticks and told when to flush (the unit
/// tests below drive it directly).
pub struct TelemetryComposer {
    msg: Box<TelemetryMsg>,
    tracking: Option<Tracking>,
    learning: Option<LearningSchedule>,
    lateness: Latency,
    round_trip: Latency,
    /// Events not yet in a message (more than a message holds).
    events: VecDeque<EventMsg>,
    /// The link's figures at the last tick, to see what changed.
    last: LinkStatus,
    last_t: f64,
    realtime: bool,
    started: Option<(Instant, std::time::Duration)>,
    percentiles_at: Option<Instant>,
}

impl TelemetryComposer {
    pub fn new(scene: &Scene, start: &Start) -> Self {
        let closed = scene.control.kind != ControlKind::None;
        let tracking = job::tracking(scene, start);
        let mut status = StatusMsg::new(&scene_line(scene));
        let realtime = scene.run.mode == LoopMode::Realtime;
        status.tick = scene.run.tick;
        status.period = scene.load.period();
        status.duration = scene.run.duration;
        status.tick_hz = if realtime {
            1.0 / scene.realtime_period_seconds()
        } else {
            0.0
        };
        if closed {
            status.amplitude = scene.control.amplitude;
            status.bound = scene.control.amplitude;
        }
        let learning = (scene.control.kind == ControlKind::IlcPd).then(|| LearningSchedule::of(scene));
        let run = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Self {
            msg: Box::new(TelemetryMsg::new(run, 0, status)),
            tracking,
            learning,
            lateness: Latency::new(),
            round_trip: Latency::new(),
            events: VecDeque::new(),
            last: LinkStatus::default(),
            last_t: 0.0,
            realtime,
            started: None,
            percentiles_at: None,
        }
    }

    /// Take one tick; `true` when the message is full and must go out.
    pub fn tick(&mut self, e: &TickEntry) -> bool {
        let r = &e.record;
        self.started.get_or_insert_with(|| (Instant::now(), cpu_time()));
        let (lambda_d, error) = match &mut self.tracking {
            Some(tracking) => tracking.track(r),
            None => (f64::NAN, f64::NAN),
        };
        let mut flags = match r.served {
            Served::Fresh => 0,
            Served::Late => RECORD_LATE,
            Served::Planned | Served::Held => RECORD_HELD,
            Served::Safe => RECORD_SAFE,
        };
        if e.stale {
            flags |= RECORD_STALE;
        }
        let half_tick = 0.5e9 * self.msg.status.tick_hz.recip();
        let behind = self.realtime && e.link.lateness_ns.is_some_and(|ns| ns as f64 > half_tick);
        if behind {
            flags |= RECORD_BEHIND;
        }
        let control = r.control.as_ref();
        self.msg.push_record(RecordMsg {
            seq: r.n,
            t: r.t,
            lambda1: r.state[0],
            lambda1_dot: r.state[1],
            voltage: r.voltage,
            lambda_d,
            error,
            phi_pd: control.map_or(f64::NAN, |c| c.phi_pd),
            phi_ilc: control.map_or(f64::NAN, |c| c.phi_ilc),
            flags,
            reserved: 0,
        });
        if let Some(ns) = e.link.lateness_ns {
            self.lateness.record(ns);
        }
        if let Some(ns) = e.link.round_trip_ns {
            self.round_trip.record(ns);
        }
        cycle::events(&self.last, &e.link, r.t, |event| {
            self.events.push_back(EventMsg::of(&event))
        });
        let s = &mut self.msg.status;
        // The loop's ticks, also those the ring had no room for.
        s.ticks = r.n + 1;
        s.behind += u64::from(behind);
        s.dropped_readings = e.dropped_readings;
        s.records_dropped = e.lost;
        s.on_time_commands = e.link.on_time;
        s.late_commands = e.link.late;
        s.missing_commands = e.link.missing;
        s.restarts = e.link.peer_restarts;
        s.faults = e.link.faults + u64::from(e.link.outage.is_some());
        if let Some(t) = &self.tracking {
            set_served(s, &t.served);
        }
        s.k_ilc = self.learning.map_or(0.0, |l| l.gain(r.t));
        s.ilc = match self.learning {
            None => ILC_OFF,
            Some(_) if e.stale || e.link.frozen || e.link.outage.is_some_and(|(_, safe)| safe) => ILC_FROZEN,
            Some(_) if s.k_ilc == 0.0 => ILC_OFF,
            Some(_) if s.k_ilc < 0.99 => ILC_RAMPING,
            Some(_) => ILC_LEARNING,
        };
        self.last = e.link;
        self.last_t = r.t;
        self.msg.records_len as usize >= TELEMETRY_RECORDS
    }

    /// Whether there is anything to publish.
    pub fn pending(&self) -> bool {
        self.msg.records_len > 0 || !self.events.is_empty()
    }

    /// Publish the message through `send` with the status as of now, and
    /// start the next one.
    pub fn flush(&mut self, now: Instant, send: &mut impl FnMut(&TelemetryMsg)) {
        self.take_events();
        self.refresh(now);
        send(&self.msg);
        self.msg.batch += 1;
        self.msg.records_len = 0;
        self.msg.events_len = 0;
    }

    fn take_events(&mut self) {
        while (self.msg.events_len as usize) < TELEMETRY_EVENTS {
            let Some(e) = self.events.pop_front() else { break };
            self.msg.push_event(e);
        }
    }

    /// The figures that cost more to compute than a tick should pay: the
    /// periods' errors, the rate, the CPU share, and now and then the percentiles.
    fn refresh(&mut self, now: Instant) {
        let s = &mut self.msg.status;
        if let Some(t) = &self.tracking {
            set_periods(s, &t.errors.max_error);
        }
        if let Some((origin, cpu)) = self.started {
            let wall = now.duration_since(origin).as_secs_f64();
            if wall > 0.0 {
                s.cpu_share = cpu_time().saturating_sub(cpu).as_secs_f64() / wall;
                if !self.realtime {
                    s.tick_hz = s.ticks as f64 / wall;
                }
            }
        }
        if self
            .percentiles_at
            .is_none_or(|at| now.duration_since(at) >= PERCENTILES_EVERY)
        {
            s.lateness_ns = self.lateness.percentiles();
            s.round_trip_ns = self.round_trip.percentiles();
            self.percentiles_at = Some(now);
        }
    }

    /// The last message: the run's end, with the summary's figures where
    /// there is one (so the last status says what summary.json says).
    pub fn end(&mut self, ending: &EndOfRun, handed: HandoffCounts, send: &mut impl FnMut(&TelemetryMsg)) {
        let end = EventMsg::new(EVENT_RUN_END, self.last_t, None, &ending.text);
        self.events.push_back(end);
        // Events that do not fit go out in messages before the last.
        while self.events.len() > TELEMETRY_EVENTS {
            self.flush(Instant::now(), send);
        }
        self.take_events();
        self.percentiles_at = None;
        self.refresh(Instant::now());
        self.msg.status.ticks = handed.ticks;
        self.msg.status.records_dropped = handed.lost;
        if let Some(summary) = &ending.summary {
            let s = &mut self.msg.status;
            if let Some(stats) = &summary.loop_stats {
                s.round_trip_ns = stats.ipc.round_trip_ns;
                s.faults = stats.faults.len() as u64 + stats.faults_unlisted;
                s.dropped_readings = stats.driver.dropped_readings;
                if let Some(rt) = &stats.realtime {
                    s.on_time_commands = rt.on_time_commands;
                    s.late_commands = rt.late_commands;
                    s.missing_commands = rt.missing_commands;
                    s.lateness_ns = rt.lateness_ns;
                    s.cpu_share = rt.cpu_share;
                }
            }
            if let Some(errors) = &summary.period_max_error {
                set_periods(s, errors);
            }
            if let Some(c) = &summary.served {
                set_served(s, c);
            }
        }
        self.msg.flags |= TELEMETRY_ENDED;
        send(&self.msg);
    }
}

/// Ticks by how their command was served into `s`.
fn set_served(s: &mut StatusMsg, c: &ServedCounts) {
    (s.fresh, s.late, s.planned, s.held, s.safe) = (c.fresh, c.late, c.planned, c.held, c.safe);
}

/// The last [`TELEMETRY_PERIODS`] of `errors` (max |e| by period) into `s`.
fn set_periods(s: &mut StatusMsg, errors: &[f64]) {
    let first = errors.len().saturating_sub(TELEMETRY_PERIODS);
    let shown = &errors[first..];
    s.period_max_error[..shown.len()].copy_from_slice(shown);
    s.periods_len = shown.len() as u32;
    s.first_period = first as u64 + 1;
}

/// The scene in one line: law, G, gains, mode, tick rate, wait, driver.
pub fn scene_line(scene: &Scene) -> String {
    let c = &scene.control;
    let law = match c.kind {
        ControlKind::None => "open loop".to_string(),
        ControlKind::Pd => format!("PD Kp={} Kd={}", c.kp, c.kd),
        ControlKind::IlcPd => format!("ILC-PD Kp={} Kd={}", c.kp, c.kd),
    };
    let mode = match scene.run.mode {
        LoopMode::Lockstep => "lockstep".to_string(),
        LoopMode::Realtime => format!("realtime {:.0} Hz", 1.0 / scene.realtime_period_seconds()),
    };
    let wait = scene.realtime.wait.name();
    let layer = if scene.passive.enabled {
        format!("G={}", scene.passive.g)
    } else {
        "no layer".to_string()
    };
    format!(
        "{law} · {layer} · {mode} · wait {wait} · driver {}",
        scene.plant.driver.name()
    )
}

#[cfg(test)]
mod tests {
    //! The composer by plain calls: what each message carries for known ticks.

    use super::*;
    use balloon_core::control::ControlTerms;
    use balloon_core::job;
    use balloon_core::model::State;
    use balloon_core::scene::RawScene;

    /// ILC-PD at G = 5 (Table 1's gains), realtime at 1 kHz-ish, tick 0.5.
    fn scene() -> Scene {
        let mut raw = RawScene::default();
        raw.passive.g = 5.0;
        raw.control.kind = ControlKind::IlcPd;
        raw.control.kp = 2.0;
        raw.control.kd = 8.0;
        raw.run.tick = 0.5;
        raw.run.mode = LoopMode::Realtime;
        raw.realtime.time_scale = 1.0;
        raw.validate().unwrap()
    }

    fn record(n: u64, served: Served) -> Record {
        let t = n as f64 * 0.5;
        Record {
            n,
            t,
            state: State::new(1.5 + 1e-3 * n as f64, -0.25),
            state_t: t,
            voltage: 0.1,
            control: Some(ControlTerms {
                voltage: 0.1,
                phi_pd: 0.01 * n as f64,
                phi_ilc: 0.02,
                ..ControlTerms::safe(0.0)
            }),
            served,
        }
    }

    fn entry(n: u64, served: Served, link: LinkStatus) -> TickEntry {
        TickEntry {
            record: record(n, served),
            stale: n == 7,
            dropped_readings: u64::from(n >= 7),
            link,
            lost: 0,
        }
    }

    fn feed(composer: &mut TelemetryComposer, entries: impl IntoIterator<Item = TickEntry>) -> Vec<TelemetryMsg> {
        let mut sent = Vec::new();
        let mut send = |m: &TelemetryMsg| sent.push(*m);
        for e in entries {
            if composer.tick(&e) {
                composer.flush(Instant::now(), &mut send);
            }
        }
        if composer.pending() {
            composer.flush(Instant::now(), &mut send);
        }
        sent
    }

    #[test]
    fn records_carry_the_tick_and_the_scenes_reference() {
        let scene = scene();
        let start = job::start(&scene).unwrap();
        let lambda_eq = start.lambda_eq().unwrap();
        let mut composer = TelemetryComposer::new(&scene, &start);
        let served = |n: u64| match n % 5 {
            0 => Served::Late,
            1 => Served::Planned,
            2 => Served::Safe,
            _ => Served::Fresh,
        };
        let sent = feed(
            &mut composer,
            (0..150).map(|n| entry(n, served(n), LinkStatus::default())),
        );
        // 150 ticks: two full messages and the rest, numbered in order.
        let lens: Vec<_> = sent.iter().map(|m| (m.batch, m.records_len)).collect();
        assert_eq!(lens, [(0, 64), (1, 64), (2, 22)]);
        let records: Vec<RecordMsg> = sent.iter().flat_map(|m| m.records().to_vec()).collect();
        assert!(records.iter().enumerate().all(|(n, r)| r.seq == n as u64));
        // λ1d = λ_eq + A·sin(Ωt), worked out here from the scene's numbers.
        let r = &records[100];
        let lambda_d = lambda_eq + 0.05 * (scene.load.omega * 50.0).sin();
        assert!((r.lambda_d - lambda_d).abs() < 1e-15, "{} vs {lambda_d}", r.lambda_d);
        assert!((r.error - (lambda_d - 1.6)).abs() < 1e-12);
        assert_eq!((r.t, r.lambda1_dot, r.phi_pd, r.phi_ilc), (50.0, -0.25, 1.0, 0.02));
        assert_eq!(records[100].flags, RECORD_LATE);
        assert_eq!(records[101].flags, RECORD_HELD);
        assert_eq!(records[102].flags, RECORD_SAFE);
        assert_eq!(records[7].flags, RECORD_SAFE | RECORD_STALE);
        let s = &sent[2].status;
        assert_eq!(
            (s.ticks, s.fresh, s.late, s.planned, s.held, s.safe),
            (150, 60, 30, 30, 0, 30)
        );
        assert_eq!(s.dropped_readings, 1);
        // A tick is 0.5 t0 of the balloon's own time: 1/(0.5 · 1.215 ms).
        assert!((s.tick_hz - 1.0 / (0.5 * scene.time_unit_seconds())).abs() < 1e-9);
        assert_eq!(
            s.scene(),
            "ILC-PD Kp=2 Kd=8 · G=5 · realtime 1646 Hz · wait hybrid · driver model"
        );
        // One period (50 t0) is 100 ticks: period 1 closed, period 2 open.
        assert_eq!((s.first_period, s.periods_len), (1, 2));
        let max1 = records[..=100].iter().map(|r| r.error.abs()).fold(0.0, f64::max);
        assert_eq!(s.period_max_error[0], max1);
        // K_ILC is 0 until T = 100 (tick 200): learning is off.
        assert_eq!((s.ilc, s.k_ilc), (ILC_OFF, 0.0));
    }

    #[test]
    fn outages_and_restarts_become_events_with_their_times() {
        let scene = scene();
        let mut composer = TelemetryComposer::new(&scene, &job::start(&scene).unwrap());
        let link = |n: u64| LinkStatus {
            outage: match n {
                10..=14 => Some((4.5, false)),
                15..=19 => Some((4.5, true)),
                _ => None,
            },
            faults: u64::from(n >= 20),
            peer_restarts: u64::from(n >= 18),
            on_time: n,
            ..LinkStatus::default()
        };
        let sent = feed(&mut composer, (0..30).map(|n| entry(n, Served::Fresh, link(n))));
        let events: Vec<(u32, f64, String)> = sent
            .iter()
            .flat_map(|m| m.events().iter().map(|e| (e.kind, e.t, e.text().to_string())))
            .collect();
        let kinds: Vec<u32> = events.iter().map(|e| e.0).collect();
        assert_eq!(
            kinds,
            [
                EVENT_FAULT_START,
                EVENT_FAULT_START,
                EVENT_CONTROLLER_RESTART,
                EVENT_FAULT_END
            ]
        );
        assert_eq!(
            (events[0].1, events[1].1, events[2].1, events[3].1),
            (4.5, 7.5, 9.0, 10.0)
        );
        assert!(events[1].2.contains("safe voltage applied"), "{}", events[1].2);
        let end = sent
            .iter()
            .flat_map(|m| m.events())
            .find(|e| e.kind == EVENT_FAULT_END)
            .unwrap();
        assert_eq!(end.since, 4.5);
        let s = &sent.last().unwrap().status;
        assert_eq!((s.faults, s.restarts, s.on_time_commands), (1, 1, 29));
    }

    #[test]
    fn the_ilc_state_follows_the_ramp_and_freezes_when_nothing_is_learned() {
        let scene = scene();
        let mut composer = TelemetryComposer::new(&scene, &job::start(&scene).unwrap());
        let state = |composer: &mut TelemetryComposer, n: u64, link: LinkStatus| {
            let mut e = entry(n, Served::Fresh, link);
            e.stale = false;
            composer.tick(&e);
            (composer.msg.status.ilc, composer.msg.status.k_ilc)
        };
        let quiet = LinkStatus::default();
        // T = 125: K_ILC = tanh(0.5).
        assert_eq!(state(&mut composer, 250, quiet), (ILC_RAMPING, 0.5f64.tanh()));
        assert_eq!(state(&mut composer, 600, quiet).0, ILC_LEARNING);
        let frozen = LinkStatus { frozen: true, ..quiet };
        assert_eq!(state(&mut composer, 601, frozen).0, ILC_FROZEN);
        let safe = LinkStatus {
            outage: Some((300.0, true)),
            ..quiet
        };
        assert_eq!(state(&mut composer, 602, safe).0, ILC_FROZEN);
    }

    #[test]
    fn the_last_message_says_the_run_ended_with_the_summarys_figures() {
        let scene = scene();
        let mut composer = TelemetryComposer::new(&scene, &job::start(&scene).unwrap());
        let mut sent = Vec::new();
        composer.tick(&entry(0, Served::Fresh, LinkStatus::default()));
        let ending = EndOfRun {
            text: "the run is complete (exit 0)".into(),
            summary: None,
        };
        let handed = HandoffCounts { ticks: 3, lost: 2 };
        composer.end(&ending, handed, &mut |m: &TelemetryMsg| sent.push(*m));
        let last = sent.last().unwrap();
        assert!(last.ended());
        // The last ticks may not have fitted in the ring: the end counts them.
        assert_eq!((last.status.ticks, last.status.records_dropped), (3, 2));
        assert_eq!(last.records_len, 1);
        let end = last.events().last().unwrap();
        assert_eq!((end.kind, end.text()), (EVENT_RUN_END, "the run is complete (exit 0)"));
    }
}
