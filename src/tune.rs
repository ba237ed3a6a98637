//! `balloon tune`: the settings of chosen scene keys (gains, filters) that
//! minimise a robust objective on a rig with noise: the 90th percentile of
//! the steady error over seeds of the rig's noise (`plant.seed`), a run that
//! diverges counting as lost. Nelder–Mead (argmin's) searches the box of
//! the keys' ranges, starting from the scene's own settings, each
//! evaluation one run per seed through the study engine, in parallel; the
//! answer is then run on seeds it never saw.
//!
//! Every evaluation runs the same seeds (common random numbers), so the
//! objective is a deterministic function of the settings and a simplex
//! method does not chase the noise of the draws.

use crate::scene::{RawScene, Scene, SceneError};
use crate::study::run_scene;
use crate::study::spread::Spread;
use argmin::core::{CostFunction, Executor};
use argmin::solver::neldermead::NelderMead;
use rayon::prelude::*;
use serde::Serialize;
use std::sync::Mutex;

/// Bad input to the tuner: exit 2, one line naming it.
#[derive(Debug, thiserror::Error)]
pub enum TuneError {
    #[error("--tune {arg}: {message}")]
    Knob { arg: String, message: String },
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Scene(#[from] SceneError),
}

/// One key to tune over its range.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Knob {
    pub key: String,
    pub lo: f64,
    pub hi: f64,
    /// The scene holds the key as an integer: settings are rounded.
    pub integer: bool,
    /// The scene's own setting.
    pub start: f64,
}

impl Knob {
    /// `KEY=LO:HI` of a key of `table` (the scene's) that holds a number.
    pub fn parse(arg: &str, table: &toml::Table) -> Result<Self, TuneError> {
        let fail = |message: String| TuneError::Knob {
            arg: arg.to_string(),
            message,
        };
        let (key, range) = arg
            .split_once('=')
            .ok_or_else(|| fail("expected KEY=LO:HI, e.g. control.kp=0:20".into()))?;
        let (lo, hi) = range
            .split_once(':')
            .ok_or_else(|| fail(format!("`{range}` is not a range LO:HI")))?;
        let number = |text: &str| {
            text.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| fail(format!("`{text}` is not a finite number")))
        };
        let (lo, hi) = (number(lo)?, number(hi)?);
        if lo >= hi {
            return Err(fail(format!("the range {lo}:{hi} is empty: LO must be below HI")));
        }
        let value = key
            .split('.')
            .try_fold(None::<&toml::Value>, |at, part| {
                let table = match at {
                    None => Some(table),
                    Some(toml::Value::Table(t)) => Some(t),
                    Some(_) => None,
                };
                table.and_then(|t| t.get(part)).map(Some)
            })
            .flatten();
        let (integer, start) = match value {
            Some(&toml::Value::Integer(i)) => (true, i as f64),
            Some(&toml::Value::Float(f)) => (false, f),
            Some(other) => {
                return Err(fail(format!(
                    "`{key}` holds {} `{other}`, not a number",
                    other.type_str()
                )))
            }
            // An optional key the scene leaves out (a filter that is off):
            // a number if the scene takes one there, from LO.
            None => {
                let takes = |v: toml::Value| RawScene::from_table_with(table, &[(key, &v)]);
                match takes(toml::Value::Float(lo)) {
                    Ok(_) => (false, lo),
                    Err(e) => match takes(toml::Value::Integer(lo as i64)) {
                        Ok(_) => (true, lo),
                        Err(_) => return Err(fail(e.to_string())),
                    },
                }
            }
        };
        Ok(Self {
            key: key.to_string(),
            lo,
            hi,
            integer,
            start,
        })
    }

    /// The setting at `u` of the unit interval (clamped into it).
    fn at(&self, u: f64) -> f64 {
        let v = self.lo + u.clamp(0.0, 1.0) * (self.hi - self.lo);
        if self.integer {
            v.round()
        } else {
            v
        }
    }

    /// Where `v` lies in the unit interval of the range (clamped).
    fn unit(&self, v: f64) -> f64 {
        ((v - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0)
    }

    fn value(&self, v: f64) -> toml::Value {
        if self.integer {
            toml::Value::Integer(v as i64)
        } else {
            toml::Value::Float(v)
        }
    }
}

/// What to tune, on which seeds, with how many evaluations.
pub struct Tuner {
    table: toml::Table,
    pub knobs: Vec<Knob>,
    /// The seeds the objective is taken over.
    pub seeds: Vec<u64>,
    /// The seeds the answer is checked on, none of them among `seeds`.
    pub held_out: Vec<u64>,
    /// The most evaluations of the objective.
    pub budget: usize,
}

/// One evaluation: the settings and how the steady error spread over the seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    pub settings: Vec<f64>,
    /// The 90th percentile of the steady error over the seeds, % of A;
    /// `None`: lost (more runs lost than the percentile allows).
    pub objective: Option<f64>,
    pub median: Option<f64>,
    pub worst: Option<f64>,
    pub diverged: usize,
}

impl Evaluation {
    fn of(settings: Vec<f64>, spread: &Spread) -> Self {
        let finite = |v: f64| v.is_finite().then_some(v);
        Self {
            settings,
            objective: finite(spread.p90),
            median: finite(spread.median),
            worst: finite(spread.worst),
            diverged: spread.diverged,
        }
    }

    /// The figure Nelder–Mead minimises: the objective, a lost one above
    /// every error a run can have.
    fn cost(&self) -> f64 {
        self.objective.unwrap_or(LOST)
    }
}

/// The cost of a lost evaluation: above any steady error in % of A (a run
/// is clamped to its voltage range, so its error is bounded far below).
const LOST: f64 = 1e9;

/// What the search found.
#[derive(Debug, Clone, Serialize)]
pub struct Tuned {
    /// Every evaluation, in order.
    pub history: Vec<Evaluation>,
    /// The index in `history` of the best (the start, the scene's own
    /// settings, is the first).
    pub best: usize,
    /// The start and the best on the held-out seeds.
    pub start_held_out: Evaluation,
    pub best_held_out: Evaluation,
}

impl Tuner {
    /// A tuner of `knobs` (each `KEY=LO:HI`) of `scene` over seeds
    /// `1..=seeds`, checked on the next `held_out`.
    pub fn new(scene: Scene, knobs: &[String], seeds: u64, held_out: u64, budget: usize) -> Result<Self, TuneError> {
        let table = scene.to_table()?;
        if knobs.is_empty() {
            return Err(TuneError::Input(
                "give a key to tune and its range: --tune KEY=LO:HI, e.g. --tune control.kp=0:20".into(),
            ));
        }
        let knobs = knobs
            .iter()
            .map(|k| Knob::parse(k, &table))
            .collect::<Result<Vec<_>, _>>()?;
        for (i, k) in knobs.iter().enumerate() {
            if knobs[..i].iter().any(|o| o.key == k.key) {
                return Err(TuneError::Input(format!("--tune {}: given twice", k.key)));
            }
            if k.key == "plant.seed" {
                return Err(TuneError::Input(
                    "--tune plant.seed: the seeds are --seeds and --held-out, not a key to tune".into(),
                ));
            }
        }
        if seeds == 0 {
            return Err(TuneError::Input(
                "--seeds 0: the objective needs at least one seed".into(),
            ));
        }
        if budget < knobs.len() + 1 {
            return Err(TuneError::Input(format!(
                "--evaluations {budget}: the search needs at least {} for {} keys (a simplex)",
                knobs.len() + 1,
                knobs.len()
            )));
        }
        let tuner = Self {
            table,
            knobs,
            seeds: (1..=seeds).collect(),
            held_out: (seeds + 1..=seeds + held_out).collect(),
            budget,
        };
        // Both ends of every range, on their own: a value the scene refuses
        // is bad input named now, not a lost run later.
        for k in &tuner.knobs {
            for end in [0.0, 1.0] {
                RawScene::from_table_with(&tuner.table, &[(&k.key, &k.value(k.at(end)))]).map_err(|e| {
                    TuneError::Knob {
                        arg: format!("{}={}:{}", k.key, k.lo, k.hi),
                        message: e.to_string(),
                    }
                })?;
            }
        }
        Ok(tuner)
    }

    /// The scene's own settings of the knobs, into their ranges.
    pub fn start(&self) -> Vec<f64> {
        self.knobs.iter().map(|k| k.at(k.unit(k.start))).collect()
    }

    /// The scene with `settings` applied (and `plant.seed` if given).
    pub fn scene_with(&self, settings: &[f64], seed: Option<u64>) -> Result<Scene, SceneError> {
        let mut sets: Vec<(&str, toml::Value)> = self
            .knobs
            .iter()
            .zip(settings)
            .map(|(k, &v)| (k.key.as_str(), k.value(v)))
            .collect();
        if let Some(seed) = seed {
            sets.push(("plant.seed", toml::Value::Integer(seed as i64)));
        }
        let refs: Vec<(&str, &toml::Value)> = sets.iter().map(|(k, v)| (*k, v)).collect();
        Scene::from_table_with(&self.table, &refs)
    }

    /// `settings` run on every seed of `seeds`, in parallel.
    pub fn evaluate(&self, settings: &[f64], seeds: &[u64]) -> Evaluation {
        let errors: Vec<Option<f64>> = seeds
            .par_iter()
            .map(|&seed| {
                let outcome = self.scene_with(settings, Some(seed)).ok().map(|s| run_scene(&s))?;
                outcome.steady_max_error_pct.filter(|_| !outcome.diverged)
            })
            .collect();
        Evaluation::of(settings.to_vec(), &Spread::of(0, &errors))
    }

    /// Search from the scene's own settings: Nelder–Mead in the unit box of
    /// the ranges, restarted from the best with a smaller simplex while the
    /// budget lasts (three times at most); `each` sees every evaluation.
    pub fn run(&self, each: impl Fn(&Evaluation) + Sync) -> Tuned {
        let history = Mutex::new(Vec::<Evaluation>::new());
        let problem = Problem {
            tuner: self,
            history: &history,
            each: &each,
        };
        let start = self.start();
        let _ = (&problem).cost(&self.knobs.iter().zip(&start).map(|(k, &v)| k.unit(v)).collect());
        for size in [0.25, 0.1, 0.04] {
            let (from, left) = {
                let h = history.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                let best = &h[best_of(&h)].settings;
                let from: Vec<f64> = self.knobs.iter().zip(best).map(|(k, &v)| k.unit(v)).collect();
                (from, self.budget.saturating_sub(h.len()))
            };
            if left <= self.knobs.len() {
                break;
            }
            let simplex = simplex(&from, size);
            let Ok(solver) = NelderMead::new(simplex).with_sd_tolerance(1e-6) else {
                break;
            };
            // The budget's end is an error of the cost function: the search
            // stops there, and the history holds what it found.
            let _ = Executor::new(&problem, solver)
                .configure(|state| state.max_iters(self.budget as u64))
                .run();
        }
        let history = history.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
        let best = best_of(&history);
        // The first evaluation is the start.
        let start_held_out = self.evaluate(&history[0].settings, &self.held_out);
        let best_held_out = self.evaluate(&history[best].settings, &self.held_out);
        Tuned {
            history,
            best,
            start_held_out,
            best_held_out,
        }
    }
}

/// The index of the lowest cost (the first of equals).
fn best_of(history: &[Evaluation]) -> usize {
    (0..history.len())
        .min_by(|&a, &b| history[a].cost().total_cmp(&history[b].cost()))
        .unwrap_or(0)
}

/// A simplex of `from` and a step of `size` along each axis, inward where
/// the step would leave the unit box.
fn simplex(from: &[f64], size: f64) -> Vec<Vec<f64>> {
    let mut vertices = vec![from.to_vec()];
    for i in 0..from.len() {
        let mut v = from.to_vec();
        v[i] = if from[i] + size <= 1.0 {
            from[i] + size
        } else {
            from[i] - size
        };
        vertices.push(v);
    }
    vertices
}

/// The objective as argmin sees it: a point of the unit box to the cost.
struct Problem<'a, F> {
    tuner: &'a Tuner,
    history: &'a Mutex<Vec<Evaluation>>,
    each: &'a F,
}

impl<F: Fn(&Evaluation) + Sync> CostFunction for &Problem<'_, F> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> Result<f64, argmin::core::Error> {
        let settings: Vec<f64> = self.tuner.knobs.iter().zip(u).map(|(k, &u)| k.at(u)).collect();
        {
            let h = self.history.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            // A point seen before (the box's edge, a rounded integer key)
            // costs what it cost, without running it again.
            if let Some(seen) = h.iter().find(|e| e.settings == settings) {
                return Ok(seen.cost());
            }
            if h.len() >= self.tuner.budget {
                return Err(argmin::core::Error::msg("the budget of evaluations is spent"));
            }
        }
        let evaluation = self.tuner.evaluate(&settings, &self.tuner.seeds);
        (self.each)(&evaluation);
        let cost = evaluation.cost();
        self.history
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .push(evaluation);
        Ok(cost)
    }
}
