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
}

impl Default for Realtime {
    fn default() -> Self {
        Self {
            time_scale: 100.0,
            wait: WaitStrategy::Hybrid,
            deadline: 0.5,
        }
    }
}

impl Realtime {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("realtime.time_scale", self.time_scale)?;
        if !(self.deadline > 0.0 && self.deadline <= 1.0) {
            return Err(SceneError::range(
                "realtime.deadline",
                self.deadline,
                "must lie in (0, 1] (a fraction of the tick)",
            ));
        }
        Ok(())
    }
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
}
