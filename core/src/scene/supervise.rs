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
    /// Seconds before the first restart; doubled for each further one.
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

impl Supervise {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        at_least("supervise.backoff", self.backoff, 0.0, "must be ≥ 0 seconds")?;
        if self.backoff > 60.0 {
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
}
