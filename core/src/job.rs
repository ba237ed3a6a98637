//! One run of a scene (a job): where it starts, the tick loop under a source
//! of voltage, and its recording into a folder. `balloon simulate`, the
//! sweeps and the plant daemon all run scenes through here.

use crate::control::{self, Reference};
use crate::exit;
use crate::integrate::{Integrator, StepCounts};
use crate::model::equilibrium::{equilibria, Equilibrium};
use crate::model::{Dynamics, Excitation, State};
use crate::output::channels::LogClock;
use crate::output::{write_json_atomic, LoopStats, Recorder, Summary, Tracking};
use crate::scene::{dispatch, ControlKind, DriverKind, ModelKey, Scene, SceneError, SceneVisitor};
use crate::tick::{self, ClosedLoop, Observer, OpenLoop, Schedule, SourceStop, VoltageSource};
use std::collections::HashMap;
use std::convert::Infallible;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

/// Why a job could not run (as opposed to a run that diverged, which is a
/// result with `diverged: true`).
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("no stable equilibrium for load.pressure = {pressure} and load.v_dc = {v_dc}: the balloon would inflate without bound; lower either, or set initial.lambda1")]
    NoEquilibrium { pressure: f64, v_dc: f64 },
    #[error("cannot write {}", path.display())]
    Output {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl JobError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Scene(_) | Self::NoEquilibrium { .. } => exit::BAD_INPUT,
            Self::Output { .. } => exit::OUTPUT,
        }
    }

    /// An output file or folder that could not be written.
    pub fn output(path: &Path, source: std::io::Error) -> Self {
        Self::Output {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Where a run starts: the static equilibria under the DC voltage and the
/// initial state (rest at λ_eq unless `initial.lambda1` is set).
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    pub equilibria: Vec<Equilibrium>,
    pub x0: State,
}

impl Start {
    /// The smallest stable equilibrium, λ_eq.
    pub fn lambda_eq(&self) -> Option<f64> {
        self.equilibria.iter().find(|e| e.stable).map(|e| e.lambda1)
    }

    /// λ_eq, required by a closed loop (its reference oscillates about it).
    pub fn require_lambda_eq(&self, scene: &Scene) -> Result<f64, JobError> {
        self.lambda_eq().ok_or(JobError::NoEquilibrium {
            pressure: scene.load.pressure,
            v_dc: scene.load.v_dc,
        })
    }
}

/// The equilibria and starting state of `scene`.
pub fn start(scene: &Scene) -> Result<Start, JobError> {
    dispatch(scene, StartVisitor { scene })
}

struct StartVisitor<'a> {
    scene: &'a Scene,
}

impl SceneVisitor for StartVisitor<'_> {
    type Output = Result<Start, JobError>;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, _: I) -> Self::Output {
        let scene = self.scene;
        let equilibria = cached_equilibria(scene, &model);
        let start = Start {
            x0: State::default(),
            equilibria,
        };
        let l0 = match scene.initial.lambda1 {
            Some(l) => l,
            None => start.require_lambda_eq(scene)?,
        };
        Ok(Start {
            x0: State::new(l0, scene.initial.lambda1_dot),
            ..start
        })
    }
}

/// The static equilibria of `scene`'s model under its DC voltage, found
/// once per process for each model and voltage. Finding them scans 20 800
/// points of the static force: most of a short run's time, the runs a study
/// or the tuner makes by the thousand over the gains of one balloon. The
/// answer is the one computed, so a run is the same bit for bit either way.
fn cached_equilibria<M: Dynamics>(scene: &Scene, model: &M) -> Vec<Equilibrium> {
    type Cache = Mutex<HashMap<(ModelKey, u64), Vec<Equilibrium>>>;
    /// Models kept; past it the cache starts again (a sweep over the
    /// balloon itself gains nothing from it anyway).
    const MODELS: usize = 4096;
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let cache = CACHE.get_or_init(Cache::default);
    let key = (ModelKey::of(scene), scene.load.v_dc.to_bits());
    // A panic elsewhere while the lock was held leaves a whole map behind:
    // entries are inserted whole.
    let lock = || cache.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(found) = lock().get(&key) {
        return found.clone();
    }
    let found = equilibria(model, scene.load.v_dc);
    let mut map = lock();
    if map.len() >= MODELS {
        map.clear();
    }
    map.insert(key, found.clone());
    found
}

/// The stroboscopic schedule of a scene.
pub fn schedule(scene: &Scene) -> Schedule {
    Schedule {
        tick: scene.run.tick,
        ticks: scene.run.ticks(),
        period: scene.load.period(),
    }
}

/// What one run of a scene found, whatever observed it.
#[derive(Debug)]
pub struct Findings<E> {
    pub equilibria: Vec<Equilibrium>,
    pub outcome: tick::Outcome<E>,
    pub counts: StepCounts,
    pub stretch_limit: f64,
    pub wall_seconds: f64,
}

impl<E> Findings<E> {
    /// The smallest stable equilibrium, λ_eq.
    pub fn lambda_eq(&self) -> Option<f64> {
        self.equilibria.iter().find(|e| e.stable).map(|e| e.lambda1)
    }
}

/// Run `scene` from `start` under `source` (any source of voltage: the
/// excitation, a controller in this process, or one across the wire),
/// handing every sample to `observer`.
pub fn run_source<D: VoltageSource, O: Observer + ?Sized>(
    scene: &Scene,
    start: &Start,
    source: &mut D,
    observer: &mut O,
) -> Findings<O::Error> {
    dispatch(
        scene,
        Job {
            scene,
            start,
            source,
            observer,
        },
    )
}

/// Run `scene` in this process, open or closed loop as it says.
pub fn observe<O: Observer + ?Sized>(scene: &Scene, observer: &mut O) -> Result<Findings<O::Error>, JobError> {
    in_process(scene)?;
    observe_from(scene, &start(scene)?, observer)
}

/// [`observe`] for an observer that cannot fail, taken as a trait object: the
/// loop is compiled here once, at the core's optimisation, for the
/// application's tables and searches (a virtual call a tick), not again in
/// each crate at its own (docs/build-profile.md).
pub fn observe_infallible(
    scene: &Scene,
    observer: &mut dyn Observer<Error = Infallible>,
) -> Result<Findings<Infallible>, JobError> {
    observe(scene, observer)
}

/// This process runs the model, bare or through the mock rig's sensor and
/// amplifier: a scene asking for another driver of the plant daemon (a
/// recorded trace, a DAQ box) is refused rather than run without it.
pub fn in_process(scene: &Scene) -> Result<(), JobError> {
    match scene.plant.driver {
        DriverKind::Model | DriverKind::MockRig => Ok(()),
        other => Err(JobError::Scene(SceneError::range(
            "plant.driver",
            other.name(),
            "is the plant daemon's: run it with `balloon launch` (this command runs the model, plant.driver = \"model\" or \"mock-rig\")",
        ))),
    }
}

/// [`observe`] from a start already found.
pub fn observe_from<O: Observer + ?Sized>(
    scene: &Scene,
    start: &Start,
    observer: &mut O,
) -> Result<Findings<O::Error>, JobError> {
    if scene.control.kind == ControlKind::None {
        let excitation = Excitation {
            dc: scene.load.v_dc,
            ac: scene.load.v_ac,
            omega: scene.load.omega,
        };
        return Ok(run_source(scene, start, &mut OpenLoop(excitation), observer));
    }
    let controller = control::from_scene(scene, start.require_lambda_eq(scene)?);
    Ok(run_source(
        scene,
        start,
        &mut ClosedLoop::new(controller, scene),
        observer,
    ))
}

struct Job<'a, D, O: ?Sized> {
    scene: &'a Scene,
    start: &'a Start,
    source: &'a mut D,
    observer: &'a mut O,
}

impl<D: VoltageSource, O: Observer + ?Sized> SceneVisitor for Job<'_, D, O> {
    type Output = Findings<O::Error>;

    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, mut integrator: I) -> Self::Output {
        let started = Instant::now();
        let schedule = schedule(self.scene);
        let outcome = tick::run(
            &model,
            &mut integrator,
            self.source,
            self.observer,
            &schedule,
            self.start.x0,
        );
        Findings {
            equilibria: self.start.equilibria.clone(),
            outcome,
            counts: integrator.counts(),
            stretch_limit: model.stretch_limit(),
            wall_seconds: started.elapsed().as_secs_f64(),
        }
    }
}

/// Closed loop: the tracking of the scene's reference about λ_eq, as the
/// recorder (and the plant's telemetry) measure the error.
pub fn tracking(scene: &Scene, start: &Start) -> Option<Tracking> {
    let closed_loop = scene.control.kind != ControlKind::None;
    match (closed_loop, start.lambda_eq()) {
        (true, Some(lambda_eq)) => Some(Tracking::new(
            Reference::of(scene, lambda_eq),
            scene.load.period(),
            scene.whole_periods(),
            scene.steady_periods(),
        )),
        _ => None,
    }
}

/// `balloon simulate`: run `scene` in this process and write `trace.csv`,
/// `poincare.csv`, `summary.json` and `run.mcap` into `dir`. The scene's
/// `[expect]` is checked before the summary is written (exit 6 in it for a
/// missed bound), so `summary.json` and `run.mcap`'s summary message agree.
/// (The command draws the plots from the folder afterwards: a plot that
/// cannot be drawn does not take the run's verdict with it.) Here, not in
/// the application, for the reason [`run_tracked`] is.
pub fn simulate(scene: &Scene, dir: &Path) -> Result<Summary, JobError> {
    in_process(scene)?;
    let start = start(scene)?;
    if scene.control.kind != ControlKind::None {
        start.require_lambda_eq(scene)?;
    }
    record(scene, &start, dir, Expectations::Evaluate, |recorder| {
        Ok((observe_from(scene, &start, recorder)?, None))
    })
}

/// Run `scene` from `start`, recording nothing but the balloon's error
/// against the reference at every tick, as the summary measures it
/// ([`tracking`]; none in open loop): what a study's run needs of it. Not
/// generic, so this loop is compiled here at the core's optimisation and
/// not again in each crate that runs studies (docs/build-profile.md).
pub fn run_tracked(scene: &Scene, start: &Start) -> Result<(Findings<Infallible>, Option<Tracking>), JobError> {
    let mut error = TrueError(tracking(scene, start));
    observe_from(scene, start, &mut error).map(|report| (report, error.0))
}

/// The balloon's error against the reference at every tick, the summary's
/// [`Tracking`] (none in open loop).
struct TrueError(Option<Tracking>);

impl Observer for TrueError {
    type Error = Infallible;
    fn record(&mut self, s: &tick::Record) -> Result<(), Infallible> {
        if let Some(t) = &mut self.0 {
            t.track(s);
        }
        Ok(())
    }
    fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Infallible> {
        Ok(())
    }
}

/// Whether [`record`] checks the scene's `[expect]` before it writes the
/// summary (and `run.mcap`'s summary message), or leaves that to whoever
/// knows the whole run: the supervisor of `balloon launch`, which adds the
/// daemons' exit codes and restarts after the plant has written its files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expectations {
    Evaluate,
    Leave,
}

/// Create `dir`, run `run` with a [`Recorder`] streaming into it, then write
/// `summary.json` (with the loop's own figures, if any, and the
/// `expectations` if asked). The caller checks the scene can start from
/// `start` before calling, so that bad input writes nothing.
pub fn record<F>(scene: &Scene, start: &Start, dir: &Path, expect: Expectations, run: F) -> Result<Summary, JobError>
where
    F: FnOnce(&mut Recorder) -> Result<(Findings<std::io::Error>, Option<LoopStats>), JobError>,
{
    std::fs::create_dir_all(dir).map_err(|e| JobError::output(dir, e))?;
    let closed_loop = scene.control.kind != ControlKind::None;
    let mcap = scene.output.mcap.then_some(LogClock::Physical {
        t0_seconds: scene.time_unit_seconds(),
    });
    let mut recorder = Recorder::create(
        dir,
        scene.output.decimate,
        scene.run.ticks(),
        tracking(scene, start),
        mcap,
    )
    .map_err(|e| JobError::output(dir, e))?;
    let result = run(&mut recorder);
    // Whatever happened, what was recorded reaches the disk.
    recorder.finish().map_err(|e| JobError::output(dir, e))?;
    let (mut report, loop_stats) = result?;
    match report.outcome.error.take() {
        Some(tick::RunError::Observer { error, .. }) => return Err(JobError::output(dir, error)),
        other => report.outcome.error = other,
    }
    let outcome = &report.outcome;
    let limit = report.stretch_limit;
    let [first, last] = scene.steady_periods();
    let tracking = recorder.tracking.as_ref();
    let steady = tracking.and_then(|t| t.errors.steady_max(first, last));
    let amplitude = closed_loop.then_some(scene.control.amplitude);
    let diverged = matches!(outcome.error, Some(tick::RunError::Model(_)));
    let exit_code = match &outcome.error {
        None
        | Some(tick::RunError::Source {
            reason: SourceStop::Interrupted,
            ..
        }) => exit::OK,
        Some(tick::RunError::Source { .. }) => exit::LOOP,
        Some(_) => exit::DIVERGED,
    };
    let mut summary = Summary {
        lambda_eq: report.lambda_eq(),
        equilibria: report.equilibria.clone(),
        stretch_limit: limit.is_finite().then_some(limit),
        ticks: outcome.ticks,
        steps: 0,
        rejected_steps: 0,
        rhs_evals: 0,
        stiff_steps: 0,
        t_end: outcome.t,
        lambda1_min: recorder.lambda_range.map(|r| r.0),
        lambda1_max: recorder.lambda_range.map(|r| r.1),
        voltage_max: recorder.voltage_max,
        amplitude,
        period_max_error: tracking.map(|t| t.errors.max_error.clone()),
        steady_periods: closed_loop.then_some([first, last]),
        steady_max_error: steady,
        steady_max_error_pct: steady.zip(amplitude).map(|(e, a)| 100.0 * e / a),
        steady_unserved_ticks: tracking.map(|t| t.steady_unserved),
        served: tracking.map(|t| t.served),
        diverged,
        error: outcome.error.as_ref().map(|e| e.to_string()),
        exit_code: i32::from(exit_code),
        wall_seconds: report.wall_seconds,
        time_unit_seconds: scene.time_unit_seconds(),
        voltage_unit_volts: scene.voltage_unit_volts(),
        loop_stats,
        daemons: None,
        expectations: None,
        scene: scene.clone(),
    }
    .with_counts(report.counts);
    if expect == Expectations::Evaluate {
        crate::output::expectations::apply(scene, &mut summary);
    }
    let path = dir.join("summary.json");
    write_json_atomic(&path, &summary).map_err(|e| JobError::output(&path, e))?;
    recorder
        .close(&summary)
        .map_err(|e| JobError::output(&dir.join("run.mcap"), e))?;
    Ok(summary)
}
