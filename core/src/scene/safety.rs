//! `[safety]`: what the loop does when a command or a sample does not come.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// The loop's fallbacks. `safe_voltage` must not exceed `control.v_max`, so
/// it is checked with the other sections (`scene/consistency.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Seconds of the balloon's time (`T·t0`; the wall clock on a rig, at
    /// `time_scale = 1`) without a fresh command after which the plant
    /// applies the safe voltage (it holds the last command until then).
    /// Counted in ticks, `ceil(command_timeout / (tick·t0))`, so lockstep
    /// runs stay deterministic.
    pub command_timeout: f64,
    /// The voltage applied when the controller is silent, or at a stop.
    pub safe_voltage: f64,
    /// Seconds the controller waits for a fresh sample before it publishes
    /// the safe voltage and freezes learning.
    pub sample_timeout: f64,
    /// Seconds a lockstep plant waits for each answer before it counts the
    /// command as missing and goes on.
    pub lockstep_wait: f64,
    /// Seconds of the balloon's time over which the controller's voltage
    /// ramps from the safe voltage back to its law's after an outage (a
    /// bumpless transfer): the law's first answer after the safe voltage
    /// carries the whole error the outage built up, and at once it can throw
    /// the balloon past its snap-through. Counted in ticks as
    /// `command_timeout` is; 0 turns it off.
    pub resume_ramp: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Self {
            command_timeout: 0.01,
            safe_voltage: 0.0,
            sample_timeout: 0.5,
            lockstep_wait: 0.2,
            resume_ramp: 0.02,
        }
    }
}

impl Safety {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        let timeout = self.command_timeout;
        if !(timeout > 0.0 && timeout <= 1.0) {
            return Err(SceneError::range(
                "safety.command_timeout",
                timeout,
                "must be in (0, 1] seconds of the balloon's time (it was a number of ticks before wire version 2: 10 ticks at tick 0.01 are 0.0012)",
            ));
        }
        positive("safety.sample_timeout", self.sample_timeout)?;
        positive("safety.lockstep_wait", self.lockstep_wait)?;
        let ramp = self.resume_ramp;
        if !(0.0..=1.0).contains(&ramp) {
            return Err(SceneError::range(
                "safety.resume_ramp",
                ramp,
                "must be in [0, 1] seconds of the balloon's time (0: no ramp)",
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
    fn timeouts_are_positive_and_the_command_timeout_at_most_a_second() {
        let patient = Safety {
            command_timeout: 1.0,
            sample_timeout: 10.0,
            ..Safety::default()
        };
        assert_eq!(patient.validate(), Ok(()));
        for command_timeout in [0.0, 10.0] {
            let ticks = Safety {
                command_timeout,
                ..Safety::default()
            };
            assert_refused(ticks.validate(), "safety.command_timeout");
        }
        let never = Safety {
            sample_timeout: 0.0,
            ..Safety::default()
        };
        assert_refused(never.validate(), "safety.sample_timeout");
        let negative = Safety {
            lockstep_wait: -1.0,
            ..Safety::default()
        };
        assert_refused(negative.validate(), "safety.lockstep_wait");
        for resume_ramp in [-0.1, 1.5, f64::NAN] {
            let ramp = Safety {
                resume_ramp,
                ..Safety::default()
            };
            assert_refused(ramp.validate(), "safety.resume_ramp");
        }
        let off = Safety {
            resume_ramp: 0.0,
            ..Safety::default()
        };
        assert_eq!(off.validate(), Ok(()));
    }
}
