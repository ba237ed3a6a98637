//! `balloon tradeoff`: the speed-against-accuracy tables — work-precision of
//! the integrators, the closed loop's steady error against the tick and the
//! rate source, and the sampled loop's stability limit.

use crate::control::metrics::PeriodErrors;
use crate::integrate::Integrator;
use crate::job::{observe, observe_infallible, schedule, start, JobError};
use crate::model::Excitation;
use crate::model::{Dynamics, State};
use crate::scene::{
    dispatch, ControlKind, DerivativeSource, IntegratorKind, RawScene, Scene, SceneError, SceneVisitor,
};
use crate::stability::{linearise, simulated_limit};
use crate::tick::{self, Observer, OpenLoop, Record};
use rayon::prelude::*;
use serde::Serialize;
use std::convert::Infallible;

/// One integrator setting on the open-loop scene.
#[derive(Debug, Clone, Serialize)]
pub struct Precision {
    pub integrator: &'static str,
    /// The tick (RK4) or the relative tolerance (dopri5).
    pub setting: f64,
    /// |Δλ1| at the horizon against a dopri5 run at rtol 1e-13.
    pub error: f64,
    /// CPU seconds per excitation period (best of five runs).
    pub seconds_per_period: f64,
    pub steps: u64,
    /// max |E − E0| at constant voltage over the same span, from λ_eq + 0.2.
    pub energy_drift: f64,
}

/// RK4 ticks and dopri5 tolerances measured.
pub const RK4_TICKS: [f64; 6] = [0.2, 0.1, 0.05, 0.02, 0.01, 0.005];
pub const DOPRI5_RTOLS: [f64; 5] = [1e-4, 1e-6, 1e-8, 1e-10, 1e-12];

struct Last(State);

impl Observer for Last {
    type Error = Infallible;
    fn record(&mut self, s: &Record) -> Result<(), Infallible> {
        self.0 = s.state;
        Ok(())
    }
    fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Infallible> {
        Ok(())
    }
}

fn with_integrator(base: &Scene, kind: IntegratorKind, setting: f64) -> Result<Scene, SceneError> {
    base.edit(|s| {
        s.control.kind = ControlKind::None;
        s.run.integrator = kind;
        match kind {
            IntegratorKind::Rk4 => s.run.tick = setting,
            IntegratorKind::Dopri5 => {
                s.run.tick = s.load.period();
                s.run.rtol = setting;
                s.run.atol = setting * 1e-2;
            }
        }
    })
}

/// Final state, best wall time of five runs, and steps.
fn timed(scene: &Scene) -> Result<(State, f64, u64), JobError> {
    let mut best = f64::INFINITY;
    let mut result = (State::zeros(), 0);
    for _ in 0..5 {
        let mut last = Last(State::zeros());
        let report = observe(scene, &mut last)?;
        best = best.min(report.wall_seconds);
        result = (last.0, report.counts.accepted);
    }
    Ok((result.0, best, result.1))
}

/// The work-precision table of the open-loop `base` scene.
pub fn work_precision(base: &Scene) -> Result<Vec<Precision>, JobError> {
    let reference = timed(&with_integrator(base, IntegratorKind::Dopri5, 1e-13)?)?.0;
    let periods = base.run.duration / base.load.period();
    let settings = RK4_TICKS
        .iter()
        .map(|&h| (IntegratorKind::Rk4, h))
        .chain(DOPRI5_RTOLS.iter().map(|&r| (IntegratorKind::Dopri5, r)));
    settings
        .map(|(kind, setting)| {
            let scene = with_integrator(base, kind, setting)?;
            let (x, seconds, steps) = timed(&scene)?;
            Ok(Precision {
                integrator: if kind == IntegratorKind::Rk4 { "rk4" } else { "dopri5" },
                setting,
                error: (x[0] - reference[0]).abs(),
                seconds_per_period: seconds / periods,
                steps,
                energy_drift: energy_drift(&scene)?,
            })
        })
        .collect()
}

/// max |E − E0| along the scene at constant voltage (v_ac = 0), from λ_eq + 0.2.
pub fn energy_drift(scene: &Scene) -> Result<f64, JobError> {
    let s = scene.edit(|s| s.load.v_ac = 0.0)?;
    let x0 = State::new(start(&s)?.require_lambda_eq(&s)? + 0.2, 0.0);
    Ok(dispatch(&s, Drift { scene: &s, x0 }))
}

struct Drift<'a> {
    scene: &'a Scene,
    x0: State,
}

struct EnergyObserver<'m, M> {
    model: &'m M,
    phi: f64,
    e0: f64,
    max: f64,
}

impl<M: Dynamics> Observer for EnergyObserver<'_, M> {
    type Error = Infallible;
    fn record(&mut self, s: &Record) -> Result<(), Infallible> {
        self.max = self.max.max((self.model.energy(&s.state, self.phi) - self.e0).abs());
        Ok(())
    }
    fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Infallible> {
        Ok(())
    }
}

impl SceneVisitor for Drift<'_> {
    type Output = f64;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, mut integrator: I) -> f64 {
        let phi = self.scene.load.v_dc;
        let mut obs = EnergyObserver {
            model: &model,
            phi,
            e0: model.energy(&self.x0, phi),
            max: 0.0,
        };
        let mut source = OpenLoop(Excitation {
            dc: phi,
            ac: 0.0,
            omega: self.scene.load.omega,
        });
        let out = tick::run(
            &model,
            &mut integrator,
            &mut source,
            &mut obs,
            &schedule(self.scene),
            self.x0,
        );
        if out.error.is_some() {
            f64::INFINITY
        } else {
            obs.max
        }
    }
}

/// One closed-loop run of the tick table.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoopRow {
    pub g: f64,
    pub kind: &'static str,
    pub derivative: &'static str,
    pub tick: f64,
    /// Max steady error in % of A; `None` if the run diverged.
    pub steady_pct: Option<f64>,
}

/// Table 1's gains by G.
pub const TABLE1: [(f64, f64, f64); 3] = [(3.0, 5.0, 5.0), (5.0, 2.0, 8.0), (7.0, 3.0, 15.0)];
/// Ticks of the closed-loop table (each divides the period 50).
pub const TICKS: [f64; 7] = [0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5];

fn closed_scene(
    base: &Scene,
    g: f64,
    kp: f64,
    kd: f64,
    kind: ControlKind,
    rate: DerivativeSource,
    tick: f64,
) -> RawScene {
    let mut s = RawScene::clone(base);
    s.passive.g = g;
    s.control.kind = kind;
    s.control.kp = kp;
    s.control.kd = kd;
    s.control.derivative = rate;
    s.run.tick = tick;
    s.run.integrator = IntegratorKind::Rk4;
    s.metrics.steady_periods = None;
    s
}

/// Steady error against the tick and rate source, PD and ILC-PD, G = 3, 5, 7.
pub fn closed_loop(base: &Scene) -> Result<Vec<ClosedLoopRow>, JobError> {
    let mut jobs = Vec::new();
    for &(g, kp, kd) in &TABLE1 {
        for kind in [ControlKind::Pd, ControlKind::IlcPd] {
            for rate in [DerivativeSource::Measured, DerivativeSource::Estimated] {
                for &tick in &TICKS {
                    jobs.push((g, kp, kd, kind, rate, tick));
                }
            }
        }
    }
    jobs.par_iter()
        .map(|&(g, kp, kd, kind, rate, tick)| {
            let s = closed_scene(base, g, kp, kd, kind, rate, tick).validate()?;
            let mut errors = PeriodErrors::new(s.load.period(), s.whole_periods());
            let report = observe_infallible(&s, &mut errors)?;
            let [a, b] = s.steady_periods();
            let steady = errors.steady_max(a, b).filter(|_| report.outcome.error.is_none());
            Ok(ClosedLoopRow {
                g,
                kind: if kind == ControlKind::Pd { "pd" } else { "ilc-pd" },
                derivative: if rate == DerivativeSource::Measured {
                    "measured"
                } else {
                    "estimated"
                },
                tick,
                steady_pct: steady.map(|e| 100.0 * e / s.control.amplitude),
            })
        })
        .collect()
}

/// The largest stable tick of Table 1's PD loops, predicted and simulated.
#[derive(Debug, Clone, Serialize)]
pub struct StabilityRow {
    pub g: f64,
    pub kp: f64,
    pub kd: f64,
    pub derivative: &'static str,
    pub predicted: Option<f64>,
    pub simulated: Option<f64>,
}

pub fn stability(base: &Scene) -> Result<Vec<StabilityRow>, JobError> {
    let mut rows = Vec::new();
    for &(g, kp, kd) in &TABLE1 {
        for rate in [DerivativeSource::Measured, DerivativeSource::Estimated] {
            let mut s = closed_scene(base, g, kp, kd, ControlKind::Pd, rate, 0.01);
            s.run.duration = 6.0 * s.load.period();
            s.metrics.steady_periods = Some([4, 6]);
            let s = s.validate()?;
            let predicted = linearise(&s)?.largest_stable_tick(kp, kd, rate);
            let simulated = match predicted {
                Some(p) => simulated_limit(&s, p / 3.0, (p * 3.0).min(s.run.duration / 4.0))?,
                None => None,
            };
            let derivative = if rate == DerivativeSource::Measured {
                "measured"
            } else {
                "estimated"
            };
            rows.push(StabilityRow {
                g,
                kp,
                kd,
                derivative,
                predicted,
                simulated,
            });
        }
    }
    Ok(rows)
}

/// One realtime launch of the rate table.
#[derive(Debug, Clone, Serialize)]
pub struct RealtimeRow {
    pub rate_hz: f64,
    pub wait: crate::scene::WaitStrategy,
    pub ticks: u64,
    pub late: u64,
    pub missing: u64,
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub round_trip_p50_us: f64,
    pub plant_cpu: f64,
}

/// Rates of the realtime table.
pub const RATES_HZ: [f64; 2] = [1000.0, 10_000.0];

/// Realtime launches of `base` (5 s of ticks each) at each rate and wait
/// strategy, with the daemons found in `bin_dir`.
pub fn realtime(base: &Scene, bin_dir: &std::path::Path, out: &std::path::Path) -> Result<Vec<RealtimeRow>, String> {
    use crate::scene::{LoopMode, WaitStrategy};
    let mut rows = Vec::new();
    for rate in RATES_HZ {
        for wait in [
            WaitStrategy::Spin,
            WaitStrategy::Hybrid,
            WaitStrategy::Block,
            WaitStrategy::Paced,
        ] {
            let s = base
                .edit(|s| {
                    s.passive.g = 5.0;
                    s.control.kind = ControlKind::Pd;
                    (s.control.kp, s.control.kd) = (2.0, 8.0);
                    s.run.mode = LoopMode::Realtime;
                    s.run.tick = 0.01;
                    s.run.duration = 5.0 * rate * s.run.tick;
                    s.metrics.steady_periods = Some([1, 1]);
                    s.realtime.wait = wait;
                    s.realtime.time_scale = 1.0 / (rate * s.run.tick * s.time_unit_seconds());
                })
                .map_err(|e| e.to_string())?;
            let dir = out.join(format!("realtime-{rate}-{}", wait.name()));
            let instance = format!("tradeoff-{}-{rate}-{}", std::process::id(), wait.name());
            let job = crate::launch::Launch {
                scene: s,
                instance,
                out: dir.clone(),
                bin_dir: bin_dir.to_path_buf(),
            };
            crate::launch::launch(&job).map_err(|e| e.to_string())?;
            let text = std::fs::read_to_string(dir.join("summary.json")).map_err(|e| e.to_string())?;
            let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
            let (rt, ipc) = (&v["realtime"], &v["ipc"]);
            let us = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN) / 1000.0;
            rows.push(RealtimeRow {
                rate_hz: rate,
                wait,
                ticks: rt["ticks"].as_u64().unwrap_or(0),
                late: rt["late_commands"].as_u64().unwrap_or(0),
                missing: rt["missing_commands"].as_u64().unwrap_or(0),
                lateness_p50_us: us(&rt["lateness_ns"]["p50"]),
                lateness_p99_us: us(&rt["lateness_ns"]["p99"]),
                round_trip_p50_us: us(&ipc["round_trip_ns"]["p50"]),
                plant_cpu: rt["cpu_share"].as_f64().unwrap_or(f64::NAN),
            });
        }
    }
    Ok(rows)
}
