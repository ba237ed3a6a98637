//! `[analysis]`: the open-loop dynamics analysis (`balloon analyze`,
//! `balloon bifurcation`).

use super::checks::{at_least, positive};
use super::{IntegratorKind, RawScene, SceneError};
use serde::{Deserialize, Serialize};

/// The fewest periods the analysis measures over: the 0-1 test needs them
/// (`balloon::analysis::zero_one::MIN_POINTS` is this number).
pub const MIN_ANALYSIS_PERIODS: u64 = 100;
/// The most periods it measures over: each keeps its Poincaré point in memory.
pub const MAX_ANALYSIS_PERIODS: u64 = 1_000_000;

/// The open-loop dynamics analysis. How many periods its times make depends
/// on `load.omega`, and is checked by the analysis itself, so that a scene
/// with a slow excitation still simulates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Analysis {
    /// Time run before anything is measured, t0 (whole excitation periods).
    pub transient: f64,
    /// Time over which the exponent, K and the section are measured, t0
    /// (whole excitation periods).
    pub duration: f64,
    /// States sampled per excitation period: the tangent is renormalised
    /// and λ1 checked for compression at each.
    pub samples_per_period: u32,
    /// Periods `balloon bifurcation` measures each value over, after the
    /// transient: its Poincaré points, exponent, K and class.
    pub section: u64,
    /// The integrator; `dopri5` at `run.rtol`, `run.atol` by default, `rk4`
    /// with steps no longer than `run.tick / run.substeps`.
    pub integrator: IntegratorKind,
    /// Seed of the 0-1 test's random frequencies.
    pub seed: u64,
}

impl Default for Analysis {
    fn default() -> Self {
        Self {
            transient: 10_000.0,
            duration: 100_000.0,
            samples_per_period: 50,
            section: 500,
            integrator: IntegratorKind::Dopri5,
            seed: 1,
        }
    }
}

impl Analysis {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        at_least(
            "analysis.transient",
            self.transient,
            0.0,
            "must be ≥ 0 (time before measuring)",
        )?;
        positive("analysis.duration", self.duration)?;
        if !(1..=100_000).contains(&self.samples_per_period) {
            return Err(SceneError::range(
                "analysis.samples_per_period",
                self.samples_per_period,
                "must be a whole number in [1, 100000]",
            ));
        }
        if !(MIN_ANALYSIS_PERIODS..=MAX_ANALYSIS_PERIODS).contains(&self.section) {
            return Err(SceneError::range(
                "analysis.section",
                self.section,
                format!("must be a whole number of periods in [{MIN_ANALYSIS_PERIODS}, {MAX_ANALYSIS_PERIODS:e}] (the 0-1 test needs {MIN_ANALYSIS_PERIODS})"),
            ));
        }
        Ok(())
    }
}

impl RawScene {
    /// Whole excitation periods in `analysis.transient` and `analysis.duration`.
    pub fn analysis_periods(&self) -> (u64, u64) {
        // `as` saturates: a huge or negative span gives u64::MAX or 0, which validation refuses.
        let whole = |t: f64| (t / self.load.period() * (1.0 + 1e-12)).floor() as u64;
        (whole(self.analysis.transient), whole(self.analysis.duration))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn times_samples_and_the_section_have_their_ranges() {
        let short = Analysis {
            transient: 0.0,
            samples_per_period: 1,
            section: MIN_ANALYSIS_PERIODS,
            ..Analysis::default()
        };
        assert_eq!(short.validate(), Ok(()));
        let early = Analysis {
            transient: -1.0,
            ..Analysis::default()
        };
        assert_refused(early.validate(), "analysis.transient");
        let empty = Analysis {
            duration: 0.0,
            ..Analysis::default()
        };
        assert_refused(empty.validate(), "analysis.duration");
        for samples_per_period in [0, 100_001] {
            let sampled = Analysis {
                samples_per_period,
                ..Analysis::default()
            };
            assert_refused(sampled.validate(), "analysis.samples_per_period");
        }
        for section in [MIN_ANALYSIS_PERIODS - 1, MAX_ANALYSIS_PERIODS + 1] {
            let sectioned = Analysis {
                section,
                ..Analysis::default()
            };
            assert_refused(sectioned.validate(), "analysis.section");
        }
    }
}
