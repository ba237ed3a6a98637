//! `[supervise]`: what `balloon launch` does when a daemon dies.

use super::checks::at_least;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// What the supervisor does when a daemon dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    /// Restart a controller that exited with an error or was killed.
    OnFailure,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervise {
    pub restart: RestartPolicy,
    /// Seconds before the first restart; doubled for each further one, up
    /// to [`MAX_BACKOFF`].
    pub backoff: f64,
    /// Restarts allowed over the run.
    pub max_restarts: u32,
}

impl Default for Supervise {
    fn default() -> Self {
        Self {
            restart: RestartPolicy::OnFailure,
            backoff: 0.2,
            max_restarts: 3,
        }
    }
}

/// The longest wait before a restart, however many came before: the
/// doubling stops here (the most `supervise.backoff` itself may be), so a
/// long-lived rig's hundredth restart waits a minute, not years.
pub const MAX_BACKOFF: f64 = 60.0;

impl Supervise {
    /// How long to wait before restart number `count + 1` (`count` restarts
    /// came before it): `backoff · 2^count`, at most [`MAX_BACKOFF`].
    pub fn restart_delay(&self, count: u32) -> std::time::Duration {
        // 2^60 · the smallest positive backoff is already past the cap; a
        // larger exponent only risks overflow to infinity.
        let doubled = self.backoff * 2f64.powi(count.min(60) as i32);
        std::time::Duration::from_secs_f64(doubled.min(MAX_BACKOFF))
    }

    pub(super) fn validate(&self) -> Result<(), SceneError> {
        at_least("supervise.backoff", self.backoff, 0.0, "must be ≥ 0 seconds")?;
        if self.backoff > MAX_BACKOFF {
            return Err(SceneError::range(
                "supervise.backoff",
                self.backoff,
                "must be at most 60 seconds",
            ));
        }
        if self.max_restarts > 100 {
            return Err(SceneError::range(
                "supervise.max_restarts",
                self.max_restarts,
                "must be at most 100",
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
    fn backoff_and_restarts_are_bounded() {
        let eager = Supervise {
            restart: RestartPolicy::Never,
            backoff: 0.0,
            max_restarts: 100,
        };
        assert_eq!(eager.validate(), Ok(()));
        for backoff in [-1.0, 61.0] {
            let slow = Supervise {
                backoff,
                ..Supervise::default()
            };
            assert_refused(slow.validate(), "supervise.backoff");
        }
        let endless = Supervise {
            max_restarts: 1000,
            ..Supervise::default()
        };
        assert_refused(endless.validate(), "supervise.max_restarts");
    }

    #[test]
    fn the_restart_delay_doubles_up_to_a_minute_for_every_count_allowed() {
        let policy = |backoff| Supervise {
            backoff,
            max_restarts: 100,
            ..Supervise::default()
        };
        let delay = |backoff, count| policy(backoff).restart_delay(count).as_secs_f64();
        assert_eq!(delay(0.2, 0), 0.2);
        assert_eq!(delay(0.2, 3), 1.6);
        // 0.2 · 2^8 = 51.2 s; 0.2 · 2^9 = 102.4 s is past the cap.
        assert_eq!(delay(0.2, 8), 51.2);
        assert_eq!(delay(0.2, 9), MAX_BACKOFF);
        // Every count up to the last restart allowed (and far past it: the
        // doubling alone overflows a Duration after about 60 of them).
        for backoff in [0.0, 1e-9, 0.2, MAX_BACKOFF] {
            for count in [0, 59, 60, 64, 99, 100, 1000, u32::MAX] {
                let d = delay(backoff, count);
                assert!((0.0..=MAX_BACKOFF).contains(&d), "{backoff} · 2^{count}: {d}");
            }
        }
        assert_eq!(delay(0.0, 100), 0.0);
    }
}
