//! How a daemon waits for an instant (its next tick, a sample's due time):
//! the [`Pacer`] sleeps and polls as the scene's [`WaitStrategy`] says and
//! learns how late its sleeps wake. Beside the link, not in it: it keeps
//! that in the outputs' latency histogram, and the link, below the outputs,
//! knows nothing of them.

use crate::ipc::SIGNAL_CHECK_POLLS;
use crate::output::{Latency, Percentiles};
use crate::scene::WaitStrategy;
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// How a wait for an instant ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The instant has come.
    Due,
    /// SIGINT or SIGTERM arrived: stop, keep what was recorded.
    Interrupted,
}

/// How long before a tick a hybrid wait stops sleeping and starts to spin:
/// about the oversleep of a timed sleep on these machines (50 µs of default
/// timer slack and the VM's wake-up).
pub const HYBRID_SLEEP_MARGIN: Duration = Duration::from_micros(150);

/// The paced margin never falls below this, nor rises above [`PACED_MAX_MARGIN`].
const PACED_MIN_MARGIN: Duration = Duration::from_micros(10);
const PACED_MAX_MARGIN: Duration = Duration::from_millis(1);

/// A paced wait sleeps only when it can sleep this long: a timed sleep on
/// these VMs now and then wakes milliseconds late (p99.9 of the oversleep
/// about 1 ms), and at 8 kHz one such wake-up costs a dozen ticks without a
/// command; shorter waits poll (a core, as `spin`).
pub const PACED_MIN_SLEEP: Duration = Duration::from_micros(200);

/// The paced margin tracks the 99th percentile of the oversleep: it falls by
/// [`PACED_STEP_DOWN`] at each wake-up that came within it and rises by 99
/// times that at each one that did not (a stochastic quantile estimate in
/// constant memory; from the start value it settles within about a second).
const PACED_STEP_DOWN: Duration = Duration::from_nanos(200);
const PACED_QUANTILE_RATIO: u32 = 99;

/// Waits to an instant the way a [`WaitStrategy`] says: block sleeps (waking
/// tens of µs late), spin polls the clock, hybrid sleeps until
/// [`HYBRID_SLEEP_MARGIN`] before and spins the rest, paced does the same
/// with a margin that follows the oversleep it measures (its 99th
/// percentile): awake in time at little CPU.
#[derive(Debug, Clone)]
pub struct Pacer {
    strategy: WaitStrategy,
    margin: Duration,
    /// The paced margin stays below half the period it paces: it has to
    /// sleep to learn, and a margin above the period would never sleep.
    max_margin: Duration,
    /// How late each timed sleep woke, ns.
    oversleep: Latency,
    /// At real-time priority, the longest it polls before an instant.
    spin_cap: Option<Duration>,
}

impl Pacer {
    /// A pacer for instants `period` apart.
    pub fn new(strategy: WaitStrategy, period: Duration) -> Self {
        let max_margin = (period / 2).clamp(PACED_MIN_MARGIN, PACED_MAX_MARGIN);
        Self {
            strategy,
            margin: HYBRID_SLEEP_MARGIN.min(max_margin),
            max_margin,
            oversleep: Latency::new(),
            spin_cap: None,
        }
    }

    /// For a loop at real-time `priority` (0: the normal scheduler, no
    /// change): poll at most half the period before an instant, and sleep
    /// however short the sleep. The kernel
    /// lets real-time threads have 95 % of each second of a CPU
    /// (`sched_rt_runtime_us`), then stops them for the rest: a loop that
    /// polls nearly all of its period (hybrid's 150 µs margin at 8 kHz, a
    /// 122 µs tick) loses 50 ms at once every second. At that priority a
    /// timed sleep wakes within tens of µs, so the sleep costs little.
    pub fn at_priority(mut self, priority: u8, period: Duration) -> Self {
        if priority > 0 {
            self.spin_cap = Some(period / 2);
        }
        self
    }

    /// The longest a wait paced by this pacer polls in one go.
    pub fn spin_cap(&self) -> Duration {
        self.spin_cap.unwrap_or(Duration::MAX)
    }

    /// How late the timed sleeps woke (what the margin has to cover).
    pub fn oversleep(&self) -> Percentiles {
        self.oversleep.percentiles()
    }

    /// How long before an instant the pacer wakes now.
    pub fn margin(&self) -> Duration {
        match self.strategy {
            WaitStrategy::Block => Duration::ZERO,
            WaitStrategy::Spin => Duration::MAX,
            WaitStrategy::Hybrid => HYBRID_SLEEP_MARGIN.min(self.spin_cap()),
            WaitStrategy::Paced => self.margin,
        }
    }

    /// Sleep until [`Pacer::margin`] before `target` (not at all when that
    /// has passed, nor, paced, when it is less than [`PACED_MIN_SLEEP`] away);
    /// `Interrupted` if SIGINT or SIGTERM came meanwhile.
    pub fn sleep_before(&mut self, node: &Node<ipc::Service>, target: Instant) -> Wake {
        let min_sleep = match self.strategy {
            WaitStrategy::Paced if self.spin_cap.is_none() => PACED_MIN_SLEEP,
            _ => Duration::ZERO,
        };
        if let Some(wake) = target.checked_sub(self.margin()) {
            // A plain timed sleep (node.wait sleeps in coarse steps); a
            // signal arriving meanwhile is seen by the check below.
            let now = Instant::now();
            if wake > now + min_sleep {
                std::thread::sleep(wake - now);
                self.learn(Instant::now().saturating_duration_since(wake));
            }
        }
        if node.wait(Duration::ZERO).is_err() {
            return Wake::Interrupted;
        }
        Wake::Due
    }

    /// Wait until `target`: sleep before it, spin the rest.
    pub fn wait_until(&mut self, node: &Node<ipc::Service>, target: Instant) -> Wake {
        if self.strategy != WaitStrategy::Spin && self.sleep_before(node, target) == Wake::Interrupted {
            return Wake::Interrupted;
        }
        let mut polls: u32 = 0;
        while Instant::now() < target {
            polls = polls.wrapping_add(1);
            if polls.is_multiple_of(SIGNAL_CHECK_POLLS) && node.wait(Duration::ZERO).is_err() {
                return Wake::Interrupted;
            }
            std::hint::spin_loop();
        }
        Wake::Due
    }

    fn learn(&mut self, oversleep: Duration) {
        self.oversleep.record(oversleep.as_nanos() as u64);
        let margin = if oversleep >= self.margin {
            self.margin + PACED_STEP_DOWN * PACED_QUANTILE_RATIO
        } else {
            self.margin.saturating_sub(PACED_STEP_DOWN)
        };
        self.margin = margin.clamp(PACED_MIN_MARGIN, self.max_margin);
    }
}
