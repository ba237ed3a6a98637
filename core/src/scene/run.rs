//! `[run]`: the span, the tick and the integrator.

use super::checks::positive;
use super::SceneError;
use serde::{Deserialize, Serialize};

/// The most ticks a run may ask for (about 30 minutes of RK4 at full speed);
/// an analysis, as many samples.
pub const MAX_TICKS: f64 = 1e10;

/// How the two-process loop paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LoopMode {
    /// Tick k is integrated only once the command answering sample k is in:
    /// as fast as the machine allows, deterministic.
    Lockstep,
    /// Ticks follow the wall clock; late commands are held over.
    Realtime,
}

impl LoopMode {
    /// The name a scene gives it (and `--mode`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

/// The integrator stepping each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorKind {
    Rk4,
    Dopri5,
}

/// The run. Its tick is checked with the other sections
/// (`scene/consistency.rs`): ILC-PD needs a whole number of ticks per period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// How the two-process loop paces itself (`balloon launch`).
    pub mode: LoopMode,
    /// Simulated span in dimensionless time.
    pub duration: f64,
    /// The loop's tick (sampling and control period), dimensionless.
    pub tick: f64,
    /// RK4 steps per tick.
    pub substeps: u32,
    pub integrator: IntegratorKind,
    /// Relative tolerance of the adaptive integrator.
    pub rtol: f64,
    /// Absolute tolerance of the adaptive integrator.
    pub atol: f64,
}

impl Default for Run {
    fn default() -> Self {
        Self {
            mode: LoopMode::Lockstep,
            duration: 1000.0,
            tick: 0.01,
            substeps: 1,
            integrator: IntegratorKind::Rk4,
            rtol: 1e-9,
            atol: 1e-12,
        }
    }
}

impl Run {
    /// Number of whole ticks in the run.
    pub fn ticks(&self) -> u64 {
        (self.duration / self.tick * (1.0 + 1e-12)).floor() as u64
    }

    pub(super) fn validate(&self) -> Result<(), SceneError> {
        positive("run.duration", self.duration)?;
        if self.substeps == 0 {
            return Err(SceneError::range("run.substeps", 0, "must be a whole number ≥ 1"));
        }
        positive("run.rtol", self.rtol)?;
        if self.rtol >= 1.0 || self.rtol < 1e-14 {
            return Err(SceneError::range("run.rtol", self.rtol, "must lie in [1e-14, 1)"));
        }
        positive("run.atol", self.atol)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn span_substeps_and_tolerances_have_their_ranges() {
        let adaptive = Run {
            integrator: IntegratorKind::Dopri5,
            substeps: 4,
            rtol: 1e-14,
            ..Run::default()
        };
        assert_eq!(adaptive.validate(), Ok(()));
        assert_refused(
            Run {
                duration: 0.0,
                ..Run::default()
            }
            .validate(),
            "run.duration",
        );
        assert_refused(
            Run {
                substeps: 0,
                ..Run::default()
            }
            .validate(),
            "run.substeps",
        );
        for rtol in [1.0, 1e-15, -1e-9] {
            assert_refused(Run { rtol, ..Run::default() }.validate(), "run.rtol");
        }
        assert_refused(
            Run {
                atol: 0.0,
                ..Run::default()
            }
            .validate(),
            "run.atol",
        );
    }
}
