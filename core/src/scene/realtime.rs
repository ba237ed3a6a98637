//! `[realtime]`: the wall clock of the two-process loop.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// How a daemon waits for its peer's message or its next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Sleep in the kernel until woken: no CPU, slow to wake (tens of µs).
    Block,
    /// Poll without pause: a full core, the fastest answer.
    Spin,
    /// Poll briefly, then block: fast when the peer answers at once.
    Hybrid,
    /// Sleep until shortly before the message or tick is due, then poll: the
    /// controller learns when samples come (one tick apart) and is polling
    /// when the next one lands; the margin follows the measured oversleep.
    Paced,
}

impl WaitStrategy {
    /// The name a scene gives it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Block => "block",
            Self::Spin => "spin",
            Self::Hybrid => "hybrid",
            Self::Paced => "paced",
        }
    }
}

/// How a daemon keeps its loop's CPUs from falling into deep idle between
/// ticks (a halted CPU takes tens of µs to ms to wake).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CpuIdle {
    /// Whatever the machine does.
    #[default]
    Os,
    /// Hold `/dev/cpu_dma_latency` at 0 for the run, as cyclictest does:
    /// the cpuidle governor then keeps to the shallowest state. Does nothing
    /// on a machine without a cpuidle driver (a VM that halts its CPUs).
    Shallow,
    /// A thread at `SCHED_IDLE` on each of the loop's CPUs polls whenever
    /// nothing else runs there, so the CPU never halts: the fastest wake-up,
    /// at the cost of those CPUs shown 100 % busy. Needs pinned loops.
    Poll,
}

/// The highest SCHED_FIFO priority Linux gives.
pub const MAX_PRIORITY: u8 = 99;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Realtime {
    /// Wall-clock seconds per tick = `run.tick · t0 · time_scale`.
    pub time_scale: f64,
    /// How the daemons wait (in both modes).
    pub wait: WaitStrategy,
    /// Fraction of a tick the plant waits for the answer to its sample
    /// before it holds the previous command (realtime mode).
    pub deadline: f64,
    /// The loop threads' scheduling: 0 the normal scheduler, 1–99
    /// SCHED_FIFO at that priority (both daemons, and the Modbus I/O thread
    /// the plant waits on).
    pub priority: u8,
    /// CPUs the plant's loop thread runs on (empty: wherever the process may).
    pub plant_cpus: Vec<usize>,
    /// CPUs the controller's loop thread runs on (empty: wherever the process may).
    pub controller_cpus: Vec<usize>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` in both daemons before their
    /// loops start: no page of theirs is ever paged out or faulted in on a tick.
    pub lock_memory: bool,
    /// How the loop's CPUs are kept awake between ticks.
    pub cpu_idle: CpuIdle,
}

impl Default for Realtime {
    fn default() -> Self {
        Self {
            time_scale: 100.0,
            wait: WaitStrategy::Hybrid,
            deadline: 0.5,
            priority: 0,
            plant_cpus: Vec::new(),
            controller_cpus: Vec::new(),
            lock_memory: false,
            cpu_idle: CpuIdle::Os,
        }
    }
}

/// A CPU index Linux can name (its `CPU_SETSIZE`).
pub const CPU_LIMIT: usize = 1024;

impl Realtime {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("realtime.time_scale", self.time_scale)?;
        check_deadline("realtime.deadline", self.deadline)?;
        check_priority("realtime.priority", self.priority)?;
        for (key, cpus) in [
            ("realtime.plant_cpus", &self.plant_cpus),
            ("realtime.controller_cpus", &self.controller_cpus),
        ] {
            check_cpus(key, cpus)?;
            if self.cpu_idle == CpuIdle::Poll && cpus.is_empty() {
                return Err(SceneError::range(
                    key,
                    "[]",
                    "must name the loop's CPUs with realtime.cpu_idle = \"poll\" (the poll threads go there)",
                ));
            }
        }
        if self.priority > 0 && self.wait == WaitStrategy::Spin && !self.loops_apart() {
            return Err(SceneError::range(
                "realtime.wait",
                "\"spin\"",
                format!(
                    "spins without pause, and with realtime.priority = {} two spinning loops that may share a CPU \
                     lock each other out; pin them apart (realtime.plant_cpus and realtime.controller_cpus \
                     with no CPU in common), or wait \"hybrid\" or \"paced\"",
                    self.priority
                ),
            ));
        }
        Ok(())
    }

    /// Whether both loops are pinned and share no CPU.
    pub fn loops_apart(&self) -> bool {
        !self.plant_cpus.is_empty()
            && !self.controller_cpus.is_empty()
            && self.plant_cpus.iter().all(|c| !self.controller_cpus.contains(c))
    }
}

/// A deadline `key` may give: a fraction of the tick in (0, 1] (`balloon
/// latency`'s `--deadline` is checked as the scene's is).
pub fn check_deadline(key: &str, deadline: f64) -> Result<(), SceneError> {
    if deadline > 0.0 && deadline <= 1.0 {
        Ok(())
    } else {
        Err(SceneError::range(
            key,
            deadline,
            "must lie in (0, 1] (a fraction of the tick)",
        ))
    }
}

/// A priority `key` may give: 0 or a SCHED_FIFO priority.
pub fn check_priority(key: &str, priority: u8) -> Result<(), SceneError> {
    if priority <= MAX_PRIORITY {
        Ok(())
    } else {
        Err(SceneError::range(
            key,
            priority,
            "must be 0 (the normal scheduler) or 1-99 (SCHED_FIFO)",
        ))
    }
}

/// CPUs `key` may name: each once, each one Linux can name (`balloon
/// latency`'s `--cpus` are checked as the scene's are).
pub fn check_cpus(key: &str, cpus: &[usize]) -> Result<(), SceneError> {
    let shown = || format!("{cpus:?}");
    if let Some(cpu) = cpus.iter().find(|&&c| c >= CPU_LIMIT) {
        return Err(SceneError::range(
            key,
            shown(),
            format!("names CPU {cpu}: CPUs are numbered 0-{}", CPU_LIMIT - 1),
        ));
    }
    if let Some((i, cpu)) = cpus.iter().enumerate().find(|(i, c)| cpus[..*i].contains(c)) {
        return Err(SceneError::range(
            key,
            shown(),
            format!("names CPU {cpu} twice (at {i}): each CPU once"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn the_clock_runs_and_the_deadline_is_within_the_tick() {
        let rig = Realtime {
            time_scale: 1.0,
            wait: WaitStrategy::Paced,
            deadline: 1.0,
            ..Realtime::default()
        };
        assert_eq!(rig.validate(), Ok(()));
        let stopped = Realtime {
            time_scale: 0.0,
            ..Realtime::default()
        };
        assert_refused(stopped.validate(), "realtime.time_scale");
        for deadline in [0.0, 1.5, f64::NAN] {
            let late = Realtime {
                deadline,
                ..Realtime::default()
            };
            assert_refused(late.validate(), "realtime.deadline");
        }
    }

    #[test]
    fn scheduling_keys_are_checked_before_any_machine_is_asked() {
        let fifo = |wait, plant: &[usize], controller: &[usize]| Realtime {
            priority: 80,
            wait,
            plant_cpus: plant.to_vec(),
            controller_cpus: controller.to_vec(),
            ..Realtime::default()
        };
        assert_eq!(fifo(WaitStrategy::Hybrid, &[], &[]).validate(), Ok(()));
        assert_eq!(fifo(WaitStrategy::Spin, &[1], &[0]).validate(), Ok(()));
        for (plant, controller) in [(&[][..], &[0][..]), (&[1], &[]), (&[0, 1], &[1])] {
            assert_refused(fifo(WaitStrategy::Spin, plant, controller).validate(), "realtime.wait");
        }
        let too_high = Realtime {
            priority: 100,
            ..Realtime::default()
        };
        assert_refused(too_high.validate(), "realtime.priority");
        assert_refused(
            fifo(WaitStrategy::Hybrid, &[1, 1], &[]).validate(),
            "realtime.plant_cpus",
        );
        assert_refused(
            fifo(WaitStrategy::Hybrid, &[], &[CPU_LIMIT]).validate(),
            "realtime.controller_cpus",
        );
        let poll_unpinned = Realtime {
            cpu_idle: CpuIdle::Poll,
            plant_cpus: vec![1],
            ..Realtime::default()
        };
        assert_refused(poll_unpinned.validate(), "realtime.controller_cpus");
    }
}
