//! `[analysis]`: the open-loop dynamics analysis (`balloon analyze`,
//! `balloon bifurcation`), and the span it measures over.

use super::checks::{at_least, positive};
use super::run::MAX_TICKS;
use super::{IntegratorKind, Scene, SceneError};
use serde::{Deserialize, Serialize};

/// The fewest periods the analysis measures over: the 0-1 test needs them
/// (`balloon_analysis::zero_one::MIN_POINTS` is this number).
pub const MIN_ANALYSIS_PERIODS: u64 = 100;
/// The most periods it measures over: each keeps its Poincaré point in memory.
const MAX_ANALYSIS_PERIODS: u64 = 1_000_000;

/// The open-loop dynamics analysis. How many periods its times make depends
/// on `load.omega`, and is checked only when an analysis asks
/// ([`Scene::analysis_periods`]), so that a scene with a slow excitation
/// still simulates.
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

/// What an analysis measures over, after `analysis.transient`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AnalysisSpan {
    /// `analysis.duration` (`balloon analyze`).
    Duration,
    /// `analysis.section` periods (each value of `balloon bifurcation`).
    Section,
}

/// The whole excitation periods an analysis runs through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AnalysisPeriods {
    /// Run first, unmeasured (`analysis.transient`).
    pub transient: u64,
    /// Analysed, after the transient (the span).
    pub analysed: u64,
}

impl Scene {
    /// The periods of an analysis over `span`, checked: enough for the 0-1
    /// test, few enough to keep in memory, and at most `MAX_TICKS` (1e10) samples
    /// with the transient. (`analysis.section` is a number of periods, in
    /// that range already.)
    pub fn analysis_periods(&self, span: AnalysisSpan) -> Result<AnalysisPeriods, SceneError> {
        // `as` saturates: a huge span gives u64::MAX periods, which is refused below.
        let whole = |t: f64| (t / self.load.period() * (1.0 + 1e-12)).floor() as u64;
        let transient = whole(self.analysis.transient);
        let analysed = match span {
            AnalysisSpan::Duration => {
                let periods = whole(self.analysis.duration);
                if !(MIN_ANALYSIS_PERIODS..=MAX_ANALYSIS_PERIODS).contains(&periods) {
                    return Err(SceneError::range(
                        "analysis.duration",
                        self.analysis.duration,
                        format!(
                            "must hold {MIN_ANALYSIS_PERIODS} to {MAX_ANALYSIS_PERIODS:e} excitation periods of 2π/Ω = {} (the 0-1 test needs {MIN_ANALYSIS_PERIODS}; the section is kept in memory)",
                            self.load.period()
                        ),
                    ));
                }
                periods
            }
            AnalysisSpan::Section => self.analysis.section,
        };
        let samples = (transient as f64 + analysed as f64) * f64::from(self.analysis.samples_per_period);
        if samples > MAX_TICKS {
            return Err(SceneError::range(
                "analysis.samples_per_period",
                self.analysis.samples_per_period,
                format!("makes {samples:e} samples with the transient; at most {MAX_TICKS:e} are allowed"),
            ));
        }
        Ok(AnalysisPeriods { transient, analysed })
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

    fn scene(sets: &[&str]) -> Scene {
        Scene::builtin(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn the_span_is_checked_in_whole_periods_when_an_analysis_asks() {
        // The defaults: 10 000 and 100 000 t0 at a period of 50.
        let periods = scene(&[]).analysis_periods(AnalysisSpan::Duration);
        assert_eq!(
            periods,
            Ok(AnalysisPeriods {
                transient: 200,
                analysed: 2000
            })
        );
        let periods = scene(&["analysis.section=300"]).analysis_periods(AnalysisSpan::Section);
        assert_eq!(
            periods,
            Ok(AnalysisPeriods {
                transient: 200,
                analysed: 300
            })
        );
        // Too short to analyse, yet a scene that simulates.
        let slow = scene(&["load.omega=1e-4"]);
        assert_refused(slow.analysis_periods(AnalysisSpan::Duration), "analysis.duration");
        let dense = scene(&["analysis.samples_per_period=100000", "analysis.duration=1e7"]);
        assert_refused(
            dense.analysis_periods(AnalysisSpan::Duration),
            "analysis.samples_per_period",
        );
    }
}
