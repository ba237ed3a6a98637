//! `[ipc]`: how long the daemons wait for each other.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ipc {
    /// Seconds a daemon waits for its peer (to connect, or to answer in
    /// lockstep) before it gives up.
    pub timeout: f64,
    /// Whether the plant publishes `<instance>/telemetry` (docs/wire.md):
    /// off, its thread and its ring are not there at all.
    pub telemetry: bool,
}

impl Default for Ipc {
    fn default() -> Self {
        Self {
            timeout: 5.0,
            telemetry: true,
        }
    }
}

impl Ipc {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("ipc.timeout", self.timeout)?;
        if self.timeout > 3600.0 {
            return Err(SceneError::range(
                "ipc.timeout",
                self.timeout,
                "must be at most 3600 seconds",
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
    fn the_timeout_is_at_most_an_hour() {
        let ipc = |timeout| Ipc {
            timeout,
            ..Ipc::default()
        };
        assert_eq!(ipc(3600.0).validate(), Ok(()));
        assert_refused(ipc(0.0).validate(), "ipc.timeout");
        assert_refused(ipc(3601.0).validate(), "ipc.timeout");
    }
}
