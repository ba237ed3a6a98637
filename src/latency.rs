//! `balloon latency`: qualify a PC before a rig runs on it. A loop is only
//! as punctual as the machine wakes it: a VM's halted CPU, a deep C-state, a
//! busy core at the normal scheduler each add their wake-up to every tick.
//! This measures the two wake-ups a daemon's tick waits on, with the
//! scheduling the scene would ask for ([`crate::scheduling`]):
//!
//! 1. a timed sleep to an absolute instant (the plant's tick, as cyclictest
//!    measures it), and
//! 2. an iceoryx2 event from another process (the controller woken by the
//!    plant's sample): this command runs itself again as a hidden peer that
//!    sleeps to each tick and notifies, while this process blocks on the
//!    listener ([`crate::ipc::probe`]).
//!
//! Each loop does a fixed number of ticks (rate × seconds), so a run's
//! sample counts are known before it starts; how late each wake-up was goes
//! into an HDR histogram for its percentiles, and is compared with the
//! deadline one by one for the exact count of late ones.

use crate::ipc::probe::{self, Sleeper, Waker, Woken};
use crate::ipc::{self, IpcNode as Node, LinkError};
use crate::output::Latency;
use crate::scene::CpuIdle;
use crate::scheduling::machine::cpu_list;
use crate::scheduling::{Claim, Keys, LoopScheduling, Request, SchedulingError};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What a run measures, its flags checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub rate: f64,
    pub seconds: f64,
    pub priority: u8,
    pub cpus: Vec<usize>,
    pub peer_cpus: Vec<usize>,
    /// Fraction of a tick a wake-up may take.
    pub deadline: f64,
}

impl Settings {
    /// Ticks of each measurement.
    pub fn ticks(&self) -> u64 {
        (self.rate * self.seconds).round() as u64
    }

    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate).round() as u64
    }

    pub fn deadline_ns(&self) -> u64 {
        (self.deadline * self.period_ns() as f64).round() as u64
    }
}

/// The refusals name the flags the user gave.
const KEYS: Keys = Keys {
    priority: "--priority",
    cpus: "--cpus",
    other_cpus: "--peer-cpus",
};

/// The peer's CPUs are its own, this process's the other's.
const PEER_KEYS: Keys = Keys {
    priority: "--priority",
    cpus: "--peer-cpus",
    other_cpus: "--cpus",
};

fn request(keys: Keys, priority: u8, cpus: &[usize], other_cpus: &[usize]) -> Request {
    Request {
        keys,
        priority,
        cpus: cpus.to_vec(),
        other_cpus: other_cpus.to_vec(),
        lock_memory: false,
        cpu_idle: CpuIdle::Os,
        spins: false,
    }
}

/// One measurement's figures, ns. min, mean, max and the late count are
/// exact; the percentiles are the histogram's (within 0.1 %, never above the
/// exact max).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Figures {
    pub count: u64,
    pub min_ns: u64,
    pub mean_ns: f64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    /// Wake-ups later than the deadline.
    pub late: u64,
    /// `late / count` (0 for no samples).
    pub late_fraction: f64,
}

/// How late each wake-up of one measurement was.
#[derive(Debug, Clone)]
pub struct Tally {
    histogram: Latency,
    deadline_ns: u64,
    count: u64,
    late: u64,
    min: u64,
    max: u64,
    sum: u128,
}

impl Tally {
    pub fn new(deadline_ns: u64) -> Self {
        Self {
            histogram: Latency::new(),
            deadline_ns,
            count: 0,
            late: 0,
            min: u64::MAX,
            max: 0,
            sum: 0,
        }
    }

    pub fn record(&mut self, ns: u64) {
        self.histogram.record(ns);
        self.count += 1;
        self.late += u64::from(ns > self.deadline_ns);
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
        self.sum += u128::from(ns);
    }

    pub fn figures(&self) -> Figures {
        if self.count == 0 {
            return Figures::default();
        }
        let p = self.histogram.percentiles();
        Figures {
            count: self.count,
            min_ns: self.min,
            mean_ns: self.sum as f64 / self.count as f64,
            p50_ns: p.p50.min(self.max),
            p99_ns: p.p99.min(self.max),
            p999_ns: p.p999.min(self.max),
            max_ns: self.max,
            late: self.late,
            late_fraction: self.late as f64 / self.count as f64,
        }
    }

    /// The histogram's bins on a log axis (see [`Latency::log_bins`]).
    pub fn log_bins(&self, first: u64, ratio: f64) -> Vec<(u64, u64, u64)> {
        self.histogram.log_bins(first, ratio)
    }
}

/// `DIR/latency.json`, and what `--json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub rate_hz: f64,
    pub seconds: f64,
    /// Ticks each measurement was to take (its `count` unless interrupted).
    pub ticks: u64,
    pub period_ns: u64,
    /// The deadline as a fraction of the tick, and in ns.
    pub deadline: f64,
    pub deadline_ns: u64,
    /// As asked: the priority, the measuring thread's CPUs and the peer's
    /// (as Linux lists them; empty: any).
    pub priority: u8,
    pub cpus: String,
    pub peer_cpus: String,
    /// What the measuring thread was granted, and what the run cost it.
    pub scheduling: LoopScheduling,
    /// Timed sleeps to each tick instant.
    pub timed: Figures,
    /// iceoryx2 event wake-ups from the peer process.
    pub event: Figures,
    /// SIGINT or SIGTERM ended the run early: the figures are of the
    /// wake-ups before it.
    pub interrupted: bool,
    pub verdict: String,
}

/// Why a run could not measure.
#[derive(Debug, thiserror::Error)]
pub enum LatencyError {
    #[error(transparent)]
    Scheduling(#[from] SchedulingError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("the peer process: {0}")]
    Peer(String),
}

impl LatencyError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Scheduling(_) => crate::exit::BAD_INPUT,
            Self::Link(_) | Self::Peer(_) => crate::exit::LOOP,
        }
    }
}

/// How long either side waits for the other to appear, or to go.
const PEER_WAIT: Duration = Duration::from_secs(10);

/// How often the loops look for SIGINT/SIGTERM and move the progress bar:
/// ten times a second (each look is a system call, kept off most ticks).
fn check_every(settings: &Settings) -> u64 {
    ((settings.rate / 10.0) as u64).max(1)
}

/// A run: its report, and the wake-ups it was made of (for the plot).
#[derive(Debug, Clone)]
pub struct Measured {
    pub report: Report,
    pub timed: Tally,
    pub event: Tally,
}

/// Measure both wake-ups as `settings` asks, on the calling thread (which
/// takes the requested scheduling: call it before any other thread exists).
/// `progress` is told the wake-ups measured so far, of 2 × ticks.
pub fn measure(settings: &Settings, progress: &dyn Fn(u64)) -> Result<Measured, LatencyError> {
    // The CPUs this process was started with: the peer starts on them, not
    // on the measuring thread's.
    let allowed = crate::scheduling::machine::allowed_cpus();
    let claim = Claim::new(&request(KEYS, settings.priority, &settings.cpus, &settings.peer_cpus))?;
    let node = ipc::node(&node_name())?;
    let thread = claim.enter_loop();
    let mut interrupted = false;
    let timed = sleep_to_ticks(settings, &node, progress, &mut interrupted);
    let event = if interrupted {
        Tally::new(settings.deadline_ns())
    } else {
        woken_by_peer(settings, &node, &allowed, progress, &mut interrupted)?
    };
    let (timed_figures, event_figures) = (timed.figures(), event.figures());
    let report = Report {
        verdict: verdict(settings, &timed_figures, &event_figures),
        rate_hz: settings.rate,
        seconds: settings.seconds,
        ticks: settings.ticks(),
        period_ns: settings.period_ns(),
        deadline: settings.deadline,
        deadline_ns: settings.deadline_ns(),
        priority: settings.priority,
        cpus: cpu_list(&settings.cpus),
        peer_cpus: cpu_list(&settings.peer_cpus),
        scheduling: claim.report(&thread),
        timed: timed_figures,
        event: event_figures,
        interrupted,
    };
    Ok(Measured { report, timed, event })
}

/// Measurement 1: sleep to each tick instant; lateness = now − instant.
fn sleep_to_ticks(settings: &Settings, node: &Node, progress: &dyn Fn(u64), interrupted: &mut bool) -> Tally {
    let mut tally = Tally::new(settings.deadline_ns());
    let period = settings.period_ns();
    let start = probe::monotonic_ns() + period;
    for tick in 0..settings.ticks() {
        let instant = start + tick * period;
        probe::sleep_until(instant);
        tally.record(probe::monotonic_ns().saturating_sub(instant));
        if (tick + 1).is_multiple_of(check_every(settings)) {
            progress(tick + 1);
            if node.wait(Duration::ZERO).is_err() {
                *interrupted = true;
                break;
            }
        }
    }
    tally
}

/// The peer process, ended when this is dropped: its stdin closes (what it
/// takes as this process gone, as it would if this one were killed), and it
/// is waited for, killed if it has not gone in [`PEER_WAIT`].
struct Peer {
    child: Child,
    stdin: Option<ChildStdin>,
}

impl Peer {
    /// Why the peer is no use: it has exited, or has not done `what` in time.
    fn check(&mut self, since: Instant, what: &str) -> Result<(), LatencyError> {
        if let Ok(Some(status)) = self.child.try_wait() {
            return Err(LatencyError::Peer(format!("exited ({status}) before it {what}")));
        }
        if since.elapsed() > PEER_WAIT {
            return Err(LatencyError::Peer(format!("has not {what} in {PEER_WAIT:?}")));
        }
        Ok(())
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        drop(self.stdin.take());
        let until = Instant::now() + PEER_WAIT;
        while matches!(self.child.try_wait(), Ok(None)) {
            if Instant::now() > until {
                let _ = self.child.kill();
                let _ = self.child.wait();
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// The probe's services: this process's node name ([`node_name`]) and the
/// time, so that two runs never meet.
fn service_name() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!("{}-{nanos}", node_name())
}

/// The measuring process's node: every node and service of a run starts with it.
fn node_name() -> String {
    format!("balloon-latency-{}", std::process::id())
}

fn spawn_peer(settings: &Settings, service: &str, allowed: &[usize]) -> Result<Peer, LatencyError> {
    use std::os::unix::process::CommandExt;
    let exe = std::env::current_exe().map_err(|e| LatencyError::Peer(format!("cannot find this program: {e}")))?;
    let mut command = Command::new(exe);
    command
        .arg(PEER_COMMAND)
        .args(["--service", service])
        .args(["--ticks", &settings.ticks().to_string()])
        .args(["--period-ns", &settings.period_ns().to_string()])
        .args(["--priority", &settings.priority.to_string()])
        .args(["--cpus", &cpu_list(&settings.peer_cpus)])
        .args(["--other-cpus", &cpu_list(&settings.cpus)])
        .stdin(Stdio::piped())
        .stdout(Stdio::null());
    let mut set = nix::sched::CpuSet::new();
    for &c in allowed {
        let _ = set.set(c);
    }
    // SAFETY: between fork and exec only sched_setaffinity runs, a system
    // call (async-signal-safe), on memory made before the fork.
    unsafe {
        command.pre_exec(move || {
            let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
            Ok(())
        });
    }
    let mut child = command
        .spawn()
        .map_err(|e| LatencyError::Peer(format!("cannot start: {e}")))?;
    let stdin = child.stdin.take();
    Ok(Peer { child, stdin })
}

/// Measurement 2: the peer sleeps to each tick and notifies; this thread
/// blocks on the listener and takes each wake-up's lateness.
fn woken_by_peer(
    settings: &Settings,
    node: &Node,
    allowed: &[usize],
    progress: &dyn Fn(u64),
    interrupted: &mut bool,
) -> Result<Tally, LatencyError> {
    let mut tally = Tally::new(settings.deadline_ns());
    let service = service_name();
    let sleeper = Sleeper::open(node, &service)?;
    let mut peer = spawn_peer(settings, &service, allowed)?;
    let started = Instant::now();
    while !sleeper.waker_connected() {
        peer.check(started, "connected")?;
        if node.wait(Duration::from_millis(1)).is_err() {
            *interrupted = true;
            return Ok(tally);
        }
    }
    // The first tick one period from now: this thread is blocked on the
    // listener by then, as it is between any two ticks.
    let first = probe::monotonic_ns() + settings.period_ns();
    if let Some(stdin) = peer.stdin.as_mut() {
        writeln!(stdin, "{first}")
            .and_then(|()| stdin.flush())
            .map_err(|e| LatencyError::Peer(format!("cannot be started: {e}")))?;
    }
    let (ticks, every) = (settings.ticks(), check_every(settings));
    let mut last_tick = None;
    let mut heard = Instant::now();
    let mut next_check = every;
    while last_tick.is_none_or(|t| t + 1 < ticks) {
        let woken = sleeper.wait(node, Duration::from_secs(1), |stamp, late| {
            tally.record(late);
            last_tick = Some(stamp.tick);
        })?;
        match woken {
            Woken::Notified => heard = Instant::now(),
            Woken::TimedOut => peer.check(heard, "sent its wake-ups")?,
            Woken::Interrupted => {
                *interrupted = true;
                break;
            }
        }
        let n = tally.count;
        if n >= next_check {
            next_check = n + every;
            progress(ticks + n);
            // A signal that came while this thread was awake interrupted no wait.
            if node.wait(Duration::ZERO).is_err() {
                *interrupted = true;
                break;
            }
        }
    }
    Ok(tally)
}

/// The hidden subcommand the peer runs as.
pub const PEER_COMMAND: &str = "latency-peer";

/// What the peer is told on its command line.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerSettings {
    pub service: String,
    pub ticks: u64,
    pub period_ns: u64,
    pub priority: u8,
    pub cpus: Vec<usize>,
    pub other_cpus: Vec<usize>,
}

/// The peer: sleep to each tick from the instant the parent writes on
/// stdin, and wake the parent. It ends after its ticks once the parent has
/// closed stdin (it has every stamp), when stdin ends early (the parent has
/// gone, even killed), on SIGINT/SIGTERM, or [`PEER_WAIT`] after its last tick.
pub fn peer(settings: &PeerSettings) -> Result<(), LatencyError> {
    let claim = Claim::new(&request(
        PEER_KEYS,
        settings.priority,
        &settings.cpus,
        &settings.other_cpus,
    ))?;
    let gone = Arc::new(AtomicBool::new(false));
    let (start_tx, start_rx) = std::sync::mpsc::channel();
    {
        let gone = Arc::clone(&gone);
        std::thread::spawn(move || {
            let mut stdin = std::io::stdin().lock();
            let mut line = String::new();
            let _ = stdin.read_line(&mut line);
            let _ = start_tx.send(line.trim().parse::<u64>().ok());
            let _ = stdin.read_to_end(&mut Vec::new());
            gone.store(true, Ordering::Relaxed);
        });
    }
    // Named after the parent's service: a run's nodes and services share its prefix.
    let node = ipc::node(&format!("{}-peer", settings.service))?;
    let waker = Waker::open(&node, &settings.service)?;
    let first = match start_rx.recv_timeout(PEER_WAIT) {
        Ok(Some(first)) => first,
        Ok(None) => return Ok(()),
        Err(_) => return Err(LatencyError::Peer(format!("no start from the parent in {PEER_WAIT:?}"))),
    };
    let _thread = claim.enter_loop();
    for tick in 0..settings.ticks {
        probe::sleep_until(first + tick * settings.period_ns);
        waker.wake(tick)?;
        if tick % 64 == 63 && (gone.load(Ordering::Relaxed) || node.wait(Duration::ZERO).is_err()) {
            return Ok(());
        }
    }
    let until = Instant::now() + PEER_WAIT;
    while !gone.load(Ordering::Relaxed) && Instant::now() < until && node.wait(Duration::from_millis(5)).is_ok() {}
    Ok(())
}

/// `part` of `whole` as a percentage with two significant digits (`0.02 %`,
/// `1.5 %`, `100 %`), as the verdict says it.
pub fn percent(part: u64, whole: u64) -> String {
    if part == 0 || whole == 0 {
        return "0 %".into();
    }
    let p = 100.0 * part as f64 / whole as f64;
    let digits = (1 - p.log10().floor() as i32).max(0) as usize;
    format!("{p:.digits$} %")
}

/// A count with its thousands apart: `16 000`.
fn grouped(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// A duration for a person: `850 ns`, `305 µs`, `1.2 ms`.
pub fn duration(ns: u64) -> String {
    match ns {
        0..1_000 => format!("{ns} ns"),
        1_000..1_000_000 => format!("{} µs", (ns as f64 / 1e3).round()),
        1_000_000..1_000_000_000 => format!("{:.1} ms", ns as f64 / 1e6),
        _ => format!("{:.2} s", ns as f64 / 1e9),
    }
}

fn rate(hz: f64) -> String {
    if hz >= 1000.0 {
        format!("{} kHz", hz / 1000.0)
    } else {
        format!("{hz} Hz")
    }
}

/// In the words a user needs: "at 1.6 kHz with a half-tick deadline
/// (312 µs), 0.02 % of the 16 000 timed wake-ups and 0.1 % of the 16 000
/// event wake-ups would have been late; worst 1.2 ms".
pub fn verdict(settings: &Settings, timed: &Figures, event: &Figures) -> String {
    let deadline = if settings.deadline == 0.5 {
        "a half-tick deadline".to_string()
    } else if settings.deadline == 1.0 {
        "a whole-tick deadline".to_string()
    } else {
        format!("a deadline of {} of a tick", settings.deadline)
    };
    format!(
        "at {} with {deadline} ({}), {} of the {} timed wake-ups and {} of the {} event wake-ups would have been \
         late; worst {}",
        rate(settings.rate),
        duration(settings.deadline_ns()),
        percent(timed.late, timed.count),
        grouped(timed.count),
        percent(event.late, event.count),
        grouped(event.count),
        duration(timed.max_ns.max(event.max_ns)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_verdict_says_fractions_counts_and_durations_as_a_person_reads_them() {
        assert_eq!(percent(0, 16_000), "0 %");
        assert_eq!(percent(3, 16_000), "0.019 %");
        assert_eq!(percent(16, 16_000), "0.10 %");
        assert_eq!(percent(240, 16_000), "1.5 %");
        assert_eq!(percent(16_000, 16_000), "100 %");
        assert_eq!(grouped(16_000), "16 000");
        assert_eq!(grouped(999), "999");
        assert_eq!(grouped(1_234_567), "1 234 567");
        assert_eq!(duration(850), "850 ns");
        assert_eq!(duration(312_500), "313 µs");
        assert_eq!(duration(1_234_000), "1.2 ms");
        let settings = Settings {
            rate: 1600.0,
            seconds: 10.0,
            priority: 0,
            cpus: vec![],
            peer_cpus: vec![],
            deadline: 0.5,
        };
        assert_eq!(settings.deadline_ns(), 312_500);
        let mut timed = Tally::new(settings.deadline_ns());
        for ns in [1_000, 312_500, 312_501, 1_200_000] {
            timed.record(ns);
        }
        let f = timed.figures();
        // Late is strictly after the deadline, counted one by one.
        assert_eq!((f.count, f.late, f.min_ns, f.max_ns), (4, 2, 1_000, 1_200_000));
        assert!(f.p50_ns <= f.p99_ns && f.p99_ns <= f.p999_ns && f.p999_ns <= f.max_ns);
        assert_eq!(
            verdict(&settings, &f, &Figures::default()),
            "at 1.6 kHz with a half-tick deadline (313 µs), 50 % of the 4 timed wake-ups and 0 % of the 0 event \
             wake-ups would have been late; worst 1.2 ms"
        );
    }
}
