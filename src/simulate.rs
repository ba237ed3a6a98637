//! `balloon simulate`: one scene, in this process, written to a folder.

use crate::control::{self, metrics::PeriodErrors};
use crate::exit;
use crate::integrate::{Integrator, StepCounts};
use crate::model::equilibrium::{equilibria, Equilibrium};
use crate::model::{Dynamics, State};
use crate::output::plot::{self, Frame, Series, Style};
use crate::output::{write_json_atomic, PlotData, Recorder, Summary};
use crate::scene::{dispatch, ControlKind, DerivativeSource, Scene, SceneError, SceneVisitor};
use crate::sim::{self, ClosedLoop, Excitation, Observer, OpenLoop, Schedule};
use plotters::style::{BLUE, RED};
use std::path::Path;
use std::time::Instant;

/// Why a job could not run (as opposed to a run that diverged, which is a
/// result with `diverged: true`).
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("no stable equilibrium for load.pressure = {pressure} and load.v_dc = {v_dc}: the balloon would inflate without bound; lower either, or set initial.lambda1")]
    NoEquilibrium { pressure: f64, v_dc: f64 },
    #[error("cannot write {path}: {message}")]
    Output { path: String, message: String },
}

impl JobError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Scene(_) | Self::NoEquilibrium { .. } => exit::BAD_INPUT,
            Self::Output { .. } => exit::OUTPUT,
        }
    }

    fn output(path: &Path, e: impl std::fmt::Display) -> Self {
        Self::Output {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}

/// The static equilibria under the DC voltage, and the starting state the
/// scene asks for (rest at λ_eq unless `initial.lambda1` is set).
pub fn starting_point<M: Dynamics>(model: &M, scene: &Scene) -> Result<(Vec<Equilibrium>, State), JobError> {
    let eqs = equilibria(model, scene.load.v_dc);
    let lambda_eq = eqs.iter().find(|e| e.stable).map(|e| e.lambda1);
    let l0 = scene.initial.lambda1.or(lambda_eq).ok_or(JobError::NoEquilibrium {
        pressure: scene.load.pressure,
        v_dc: scene.load.v_dc,
    })?;
    Ok((eqs, State::new(l0, scene.initial.lambda1_dot)))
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
pub struct Report<E> {
    pub equilibria: Vec<Equilibrium>,
    pub outcome: sim::Outcome<E>,
    pub counts: StepCounts,
    pub stretch_limit: f64,
    pub wall_seconds: f64,
}

impl<E> Report<E> {
    /// The smallest stable equilibrium, λ_eq.
    pub fn lambda_eq(&self) -> Option<f64> {
        self.equilibria.iter().find(|e| e.stable).map(|e| e.lambda1)
    }
}

/// Run `scene` (open or closed loop), handing every sample to `observer`.
pub fn observe<O: Observer>(scene: &Scene, observer: &mut O) -> Result<Report<O::Error>, JobError> {
    dispatch(scene, Job { scene, observer })
}

struct Job<'a, O> {
    scene: &'a Scene,
    observer: &'a mut O,
}

impl<O: Observer> SceneVisitor for Job<'_, O> {
    type Output = Result<Report<O::Error>, JobError>;

    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, mut integrator: I) -> Self::Output {
        let scene = self.scene;
        let (equilibria, x0) = starting_point(&model, scene)?;
        let lambda_eq = equilibria.iter().find(|e| e.stable).map(|e| e.lambda1);
        let schedule = schedule(scene);
        // The reference oscillates about λ_eq: closed loop needs one.
        let reference_centre = match scene.control.kind {
            ControlKind::None => None,
            _ => Some(lambda_eq.ok_or(JobError::NoEquilibrium {
                pressure: scene.load.pressure,
                v_dc: scene.load.v_dc,
            })?),
        };
        let started = Instant::now();
        let outcome = match reference_centre.and_then(|l| control::from_scene(scene, l)) {
            None => {
                let excitation = Excitation {
                    dc: scene.load.v_dc,
                    ac: scene.load.v_ac,
                    omega: scene.load.omega,
                };
                sim::run(
                    &model,
                    &mut integrator,
                    &mut OpenLoop(excitation),
                    self.observer,
                    &schedule,
                    x0,
                )
            }
            Some(controller) => {
                let measured_rate = scene.control.derivative == DerivativeSource::Measured;
                let mut drive = ClosedLoop {
                    controller,
                    measured_rate,
                };
                sim::run(&model, &mut integrator, &mut drive, self.observer, &schedule, x0)
            }
        };
        Ok(Report {
            equilibria,
            outcome,
            counts: integrator.counts(),
            stretch_limit: model.stretch_limit(),
            wall_seconds: started.elapsed().as_secs_f64(),
        })
    }
}

/// Run `scene` and write `trace.csv`, `poincare.csv`, `summary.json` and the
/// plots into `dir` (open loop: Fig. 2's three panels; closed loop: the
/// response against λ1d and the error, as in Figs. 3–4).
pub fn simulate(scene: &Scene, dir: &Path) -> Result<Summary, JobError> {
    // Check the scene has a starting point before anything is written.
    dispatch(scene, StartCheck { scene })?;
    std::fs::create_dir_all(dir).map_err(|e| JobError::output(dir, e))?;
    let closed_loop = scene.control.kind != ControlKind::None;
    let errors = closed_loop.then(|| PeriodErrors::new(scene.load.period(), scene.whole_periods()));
    let mut recorder = Recorder::create(dir, scene.output.decimate, scene.run.ticks(), errors)
        .map_err(|e| JobError::output(dir, e))?;
    let report = observe(scene, &mut recorder)?;
    recorder.finish().map_err(|e| JobError::output(dir, e))?;
    let outcome = &report.outcome;
    if let Some(sim::RunError::Observer { error, .. }) = &outcome.error {
        return Err(JobError::output(dir, error));
    }
    let limit = report.stretch_limit;
    let [first, last] = scene.steady_periods();
    let steady = recorder.errors.as_ref().and_then(|e| e.steady_max(first, last));
    let amplitude = closed_loop.then_some(scene.control.amplitude);
    let summary = Summary {
        lambda_eq: report.lambda_eq(),
        equilibria: report.equilibria.clone(),
        stretch_limit: limit.is_finite().then_some(limit),
        ticks: outcome.ticks,
        steps: 0,
        rejected_steps: 0,
        rhs_evals: 0,
        t_end: outcome.t,
        lambda1_min: recorder.lambda_range.0,
        lambda1_max: recorder.lambda_range.1,
        amplitude,
        period_max_error: recorder.errors.as_ref().map(|e| e.max_error.clone()),
        steady_periods: closed_loop.then_some([first, last]),
        steady_max_error: steady,
        steady_max_error_pct: steady.zip(amplitude).map(|(e, a)| 100.0 * e / a),
        diverged: outcome.error.is_some(),
        error: outcome.error.as_ref().map(|e| e.to_string()),
        exit_code: i32::from(if outcome.error.is_some() {
            exit::DIVERGED
        } else {
            exit::OK
        }),
        wall_seconds: report.wall_seconds,
        time_unit_seconds: scene.time_unit_seconds(),
        voltage_unit_volts: scene.voltage_unit_volts(),
        scene: scene.clone(),
    }
    .with_counts(report.counts);
    let path = dir.join("summary.json");
    write_json_atomic(&path, &summary).map_err(|e| JobError::output(&path, e))?;
    if closed_loop {
        draw_closed_loop(dir, &recorder.plots)?;
    } else {
        draw_open_loop(dir, &recorder.plots)?;
    }
    Ok(summary)
}

struct StartCheck<'a> {
    scene: &'a Scene,
}

impl SceneVisitor for StartCheck<'_> {
    type Output = Result<(), JobError>;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, _: I) -> Self::Output {
        starting_point(&model, self.scene).map(|_| ())
    }
}

/// Figs. 3–4's two panels: response against the desired trajectory, and the error.
fn draw_closed_loop(dir: &Path, data: &PlotData) -> Result<(), JobError> {
    let t = || data.trace.iter().map(|p| p[0]);
    let lambda = Series {
        label: "λ1",
        points: t().zip(data.trace.iter().map(|p| p[1])).collect(),
        color: BLUE,
    };
    let desired = Series {
        label: "λ1d",
        points: t().zip(data.control.iter().map(|c| c[0])).collect(),
        color: RED,
    };
    let error = Series {
        label: "e",
        points: t().zip(data.control.iter().map(|c| c[1])).collect(),
        color: BLUE,
    };
    let response = Frame {
        caption: "Controlled response",
        x_label: "T",
        y_label: "λ1",
    };
    let err_frame = Frame {
        caption: "Control error e = λ1d − λ1",
        x_label: "T",
        y_label: "e",
    };
    for (name, frame, series) in [
        ("response.png", response, vec![lambda, desired]),
        ("error.png", err_frame, vec![error]),
    ] {
        let path = dir.join(name);
        plot::draw(&path, &frame, Style::Line, &series).map_err(|e| JobError::output(&path, e))?;
    }
    Ok(())
}

/// Fig. 2's three panels: response, phase path, Poincaré map.
fn draw_open_loop(dir: &Path, data: &PlotData) -> Result<(), JobError> {
    let trace = |f: fn(&[f64; 4]) -> (f64, f64)| data.trace.iter().map(f).collect::<Vec<_>>();
    let panels = [
        (
            "response.png",
            Frame {
                caption: "Dynamic response",
                x_label: "T",
                y_label: "λ1",
            },
            Style::Line,
            trace(|p| (p[0], p[1])),
        ),
        (
            "phase.png",
            Frame {
                caption: "Phase path",
                x_label: "λ1",
                y_label: "dλ1/dT",
            },
            Style::Line,
            trace(|p| (p[1], p[2])),
        ),
        (
            "poincare.png",
            Frame {
                caption: "Poincaré map (T = k·2π/Ω)",
                x_label: "λ1",
                y_label: "dλ1/dT",
            },
            Style::Dots,
            data.strobes.iter().map(|p| (p[1], p[2])).collect(),
        ),
    ];
    for (name, frame, style, points) in panels {
        let color = if style == Style::Dots { RED } else { BLUE };
        let path = dir.join(name);
        plot::draw(
            &path,
            &frame,
            style,
            &[Series {
                label: name,
                points,
                color,
            }],
        )
        .map_err(|e| JobError::output(&path, e))?;
    }
    Ok(())
}
