//! Open-loop dynamics beyond the paper's eye: the largest Lyapunov exponent
//! ([`lyapunov`]), the 0-1 test for chaos ([`zero_one`]) and a
//! classification ([`classify`]) of a scene's run ([`analyze`]).
//!
//! The exponent and the 0-1 code know nothing of the balloon; this crate
//! adapts the balloon to them ([`Forced`]). It is a crate of its own, beside
//! the core (the daemons need none of it) and below the application, which
//! writes the report and draws the diagrams: these numerics, which `balloon
//! analyze` and `balloon bifurcation` run many times over, are compiled at
//! full optimisation, the application at a lower one (docs/build-profile.md).

pub mod classify;
pub mod lyapunov;
pub mod zero_one;

use balloon_core::integrate::{Integrator, StepCounts};
use balloon_core::job::{self, JobError};
use balloon_core::model::{Dynamics, State};
use balloon_core::model::{Excitation, VoltageLaw};
use balloon_core::scene::{dispatch, AnalysisSpan, IntegratorKind, RawScene, Scene, SceneVisitor};
use balloon_core::tick::{self, DivergenceKind};
use classify::{Classification, Kind};
use lyapunov::{Flow, FlowStop, Sampling, Watch};
use std::time::Instant;

/// The balloon under the open-loop excitation, as a flow in `(λ1, λ1')`.
#[derive(Debug, Clone, Copy)]
pub struct Forced<M> {
    pub model: M,
    pub excitation: Excitation,
}

impl<M: Dynamics> Flow<2> for Forced<M> {
    #[inline(always)]
    fn rhs(&self, t: f64, x: &State) -> State {
        self.model.deriv(x, self.excitation.at(t))
    }
    fn leaves_domain(&self, x: &State) -> Option<DivergenceKind> {
        tick::check_domain(&self.model, x)
    }
}

/// What one analysis of a scene found.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// Largest Lyapunov exponent, 1/t0; `None` if the run diverged.
    pub largest_lyapunov: Option<f64>,
    /// The 0-1 test's K on the Poincaré λ1; `None` if the run diverged.
    pub zero_one_k: Option<f64>,
    pub classification: Classification,
    /// Share of the measured samples with λ1 < 1 (compressive hoop stress).
    pub compression_fraction: f64,
    /// λ1's range over the measured samples.
    pub lambda1_min: f64,
    pub lambda1_max: f64,
    pub transient_periods: u64,
    pub periods: u64,
    /// The excitation period `2π/Ω`.
    pub period: f64,
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
    pub counts: StepCounts,
    pub wall_seconds: f64,
    /// The Poincaré section after the transient: `(k, T, state)`.
    pub section: Vec<(u64, f64, State)>,
    /// The running estimate of the exponent at each Poincaré sample: `(T, λ)`.
    pub running: Vec<(f64, f64)>,
}

/// Run `scene` open loop (whatever `control.kind` says) for
/// `analysis.transient`, then measure it over `analysis.duration`.
pub fn analyze(scene: &Scene) -> Result<Analysis, JobError> {
    measure(scene, AnalysisSpan::Duration)
}

/// Run `scene` open loop for `analysis.transient`, then measure it over `span`.
pub fn measure(scene: &Scene, span: AnalysisSpan) -> Result<Analysis, JobError> {
    let periods = scene.analysis_periods(span)?;
    let start = job::start(scene)?;
    let sampling = Sampling {
        period: scene.load.period(),
        samples_per_period: scene.analysis.samples_per_period,
        transient_periods: periods.transient,
        periods: periods.analysed,
    };
    Ok(dispatch(
        &integration_scene(scene),
        Job {
            scene,
            sampling,
            x0: start.x0,
        },
    ))
}

/// The scene whose integrator the analysis uses: `analysis.integrator`,
/// advancing one sample interval per call; RK4 then takes as many steps in
/// it as keep each no longer than `run.tick / run.substeps`.
fn integration_scene(scene: &Scene) -> RawScene {
    let mut s = RawScene::clone(scene);
    s.run.integrator = scene.analysis.integrator;
    if s.run.integrator == IntegratorKind::Rk4 {
        s.run.substeps = rk4_steps_per_sample(scene);
    }
    s
}

/// The sample interval `2π/Ω / analysis.samples_per_period`.
fn sample_interval(scene: &Scene) -> f64 {
    scene.load.period() / f64::from(scene.analysis.samples_per_period)
}

/// RK4 steps per sample interval: the fewest that keep each no longer than
/// `run.tick / run.substeps`.
fn rk4_steps_per_sample(scene: &Scene) -> u32 {
    let per_tick = (sample_interval(scene) / scene.run.tick * (1.0 - 1e-12))
        .ceil()
        .max(1.0);
    (per_tick * f64::from(scene.run.substeps)).min(f64::from(u32::MAX)) as u32
}

/// The step RK4 takes in the analysis.
pub fn rk4_step(scene: &Scene) -> f64 {
    sample_interval(scene) / f64::from(rk4_steps_per_sample(scene))
}

struct Job<'a> {
    scene: &'a Scene,
    sampling: Sampling,
    x0: State,
}

/// Collects what the run hands out after its transient.
struct Measure {
    section: Vec<(u64, f64, State)>,
    running: Vec<(f64, f64)>,
    samples: u64,
    compressed: u64,
    range: (f64, f64),
    /// `max λ1 − min λ1` of each measured period, and the open period's extremes.
    amplitudes: Vec<f64>,
    period_range: (f64, f64),
}

impl Watch<2> for Measure {
    fn sample(&mut self, _t: f64, x: &State) {
        self.samples += 1;
        self.compressed += u64::from(x[0] < 1.0);
        self.range = (self.range.0.min(x[0]), self.range.1.max(x[0]));
        self.period_range = (self.period_range.0.min(x[0]), self.period_range.1.max(x[0]));
    }
    fn poincare(&mut self, k: u64, t: f64, x: &State, exponent: f64) {
        self.amplitudes.push(self.period_range.1 - self.period_range.0);
        // The Poincaré sample is the last sample of one period and the first of the next.
        self.period_range = (x[0], x[0]);
        self.section.push((k, t, *x));
        self.running.push((t, exponent));
    }
}

impl SceneVisitor for Job<'_> {
    type Output = Analysis;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, mut integrator: I) -> Analysis {
        let started = Instant::now();
        let load = &self.scene.load;
        let flow = Forced {
            model,
            excitation: Excitation {
                dc: load.v_dc,
                ac: load.v_ac,
                omega: load.omega,
            },
        };
        let mut m = Measure {
            section: Vec::with_capacity(self.sampling.periods as usize),
            running: Vec::with_capacity(self.sampling.periods as usize),
            samples: 0,
            compressed: 0,
            range: (f64::INFINITY, f64::NEG_INFINITY),
            amplitudes: Vec::with_capacity(self.sampling.periods as usize),
            period_range: (f64::INFINITY, f64::NEG_INFINITY),
        };
        let result = lyapunov::flow_exponent(&flow, &mut integrator, self.x0, &self.sampling, &mut m);
        let (largest_lyapunov, zero_one_k, classification, error) = match result {
            Ok(exponent) => {
                let lambda1: Vec<f64> = m.section.iter().map(|s| s.2[0]).collect();
                let k = zero_one::k_statistic(&lambda1, self.scene.analysis.seed);
                let states: Vec<State> = m.section.iter().map(|s| s.2).collect();
                let class = classify::classify(
                    &states,
                    exponent * self.sampling.period,
                    k.unwrap_or(0.0),
                    &m.amplitudes,
                );
                (Some(exponent), k, class, None)
            }
            Err(stop) => (None, None, Classification::diverged(), Some(describe(&stop, &flow))),
        };
        let (lambda1_min, lambda1_max) = if m.samples > 0 {
            m.range
        } else {
            (self.x0[0], self.x0[0])
        };
        Analysis {
            largest_lyapunov,
            zero_one_k,
            classification,
            compression_fraction: if m.samples > 0 {
                m.compressed as f64 / m.samples as f64
            } else {
                0.0
            },
            lambda1_min,
            lambda1_max,
            transient_periods: self.sampling.transient_periods,
            periods: self.sampling.periods,
            period: self.sampling.period,
            error,
            counts: integrator.counts(),
            wall_seconds: started.elapsed().as_secs_f64(),
            section: m.section,
            running: m.running,
        }
    }
}

/// A flow's stop in the words of the tick loop's errors.
fn describe<M: Dynamics>(stop: &FlowStop, flow: &Forced<M>) -> String {
    match *stop {
        FlowStop::Diverged { kind, t_from, t_to } => tick::ModelStop::Diverged {
            kind,
            t_from,
            t_to,
            limit: flow.model.stretch_limit(),
        }
        .to_string(),
        FlowStop::Integration(e) => e.to_string(),
    }
}

impl Analysis {
    /// Whether the run diverged.
    pub fn diverged(&self) -> bool {
        self.classification.kind == Kind::Diverged
    }
}
