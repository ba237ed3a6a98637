//! `balloon study`: the Cartesian product of any scene keys, each point a
//! full closed-loop run, numbered in a fixed order, sharded, streamed to
//! `results.csv`, resumed, merged, and run on a Slurm cluster as a job
//! array (docs/studies.md). `balloon sweep` is a study over kind × Kp × Kd.
//!
//! - [`grid`]: the dimensions and the run numbering.
//! - [`shard`]: which runs shard K of N takes.
//! - [`results`]: `results.csv` and `study.json`, written as runs finish.
//! - [`merge`]: shards checked against each other and joined in run order.
//! - [`plots`]: heat maps of the steady error, small multiples beyond two keys.
//! - [`spread`]: statistics over one key (`--over plant.seed`).
//! - [`slurm`]: the job array script, its submission and the wait.

pub mod grid;
pub mod merge;
pub mod plots;
pub mod results;
pub mod shard;
pub mod slurm;
pub mod spread;

use crate::exit;
use crate::job;
use crate::scene::{Fingerprint, RawScene, Scene, SceneError};
use grid::Grid;
use rayon::prelude::*;
use shard::Shard;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;

/// Why a study could not run, merge or be submitted.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error("--grid {arg}: {message}")]
    Grid { arg: String, message: String },
    #[error("--shard {value}: expected K/N with 1 ≤ K ≤ N, e.g. 2/8")]
    Shard { value: String },
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("run {run} ({point}): {message}")]
    Run { run: u64, point: String, message: String },
    /// Folders that do not make one complete study, or results that are not
    /// this study's: what and where, in one line.
    #[error("{0}")]
    Refused(String),
    #[error("cannot write {}: {source}", path.display())]
    Output {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Slurm(String),
}

impl StudyError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Output { .. } => exit::OUTPUT,
            _ => exit::BAD_INPUT,
        }
    }

    pub(crate) fn output(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Output {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// What one run found: a row of `results.csv` (tick::Outcome is how
/// its loop ended).
#[derive(Debug, Clone, PartialEq)]
pub struct RunFigures {
    /// Max |e| over the steady window; `None` if the run diverged before the
    /// window closed (or could not start).
    pub steady_max_error: Option<f64>,
    pub steady_max_error_pct: Option<f64>,
    /// The steady error is below the amplitude A (the paper's criterion).
    pub stable: bool,
    pub diverged: bool,
    /// Why the run stopped early or could not start, if it did.
    pub error: Option<String>,
    pub ticks: u64,
    pub wall_seconds: f64,
}

/// A scene, a grid over its keys, and the fingerprint of both.
#[derive(Debug, Clone)]
pub struct Study {
    pub scene: Scene,
    pub grid: Grid,
    /// The scene's [`Fingerprint`] with the grid added: shards with the
    /// same fingerprint ran the same study (the same digits as before the
    /// checkpoint took the same fingerprint, so an older study resumes).
    pub fingerprint: String,
    /// The dimension the statistics of `spread.csv` are taken over
    /// (`--over`), if any.
    pub over: Option<usize>,
    table: toml::Table,
}

impl Study {
    /// A study of `grid` over `scene`. Every key of the grid must be one of
    /// the scene's; the runs themselves are checked by [`Study::check`].
    pub fn new(scene: Scene, grid: Grid) -> Result<Self, StudyError> {
        let table = scene.to_table()?;
        let fingerprint = fingerprint(&scene, &grid, None)?;
        let study = Self {
            scene,
            grid,
            fingerprint,
            over: None,
            table,
        };
        // Each value on its own, so that a key the scene does not have or a
        // value of the wrong type is named by its --grid. Ranges depend on
        // the other keys (ILC-PD's whole ticks per period), so they are
        // checked per run.
        for dim in &study.grid.dims {
            for value in &dim.values {
                RawScene::from_table_with(&study.table, &[(&dim.key, &value.toml)])
                    .map_err(|e| grid_error(&dim.key, &value.text, e))?;
            }
        }
        Ok(study)
    }

    /// The study with the statistics of its steady error over the grid's
    /// key `key` ([`spread`]; `None`: none). Part of its fingerprint, so
    /// that shards with and without them do not merge.
    pub fn over(mut self, key: Option<&str>) -> Result<Self, StudyError> {
        let Some(key) = key else {
            return Ok(self);
        };
        let Some(d) = self.grid.dims.iter().position(|d| d.key == key) else {
            return Err(StudyError::Refused(format!(
                "--over {key}: not a key of the grid (give it a --grid {key}=..., e.g. --grid {key}=1:20:1)"
            )));
        };
        self.fingerprint = fingerprint(&self.scene, &self.grid, Some(key))?;
        self.over = Some(d);
        Ok(self)
    }

    /// Number of runs.
    pub fn runs(&self) -> u64 {
        self.grid.len()
    }

    /// The scene of run `i`.
    pub fn scene_of(&self, i: u64) -> Result<Scene, StudyError> {
        let scene = Scene::from_table_with(&self.table, &self.grid.sets(i)).map_err(|e| self.run_error(i, e))?;
        job::in_process(&scene).map_err(|e| self.run_error(i, e))?;
        Ok(scene)
    }

    fn run_error(&self, i: u64, e: impl std::fmt::Display) -> StudyError {
        StudyError::Run {
            run: i,
            point: self.grid.describe(i),
            message: e.to_string(),
        }
    }

    /// Check the scene of every run of `shard` (in parallel, keeping
    /// nothing), so that a combination out of range is bad input reported
    /// before anything runs, not a row that failed. The run named is the
    /// first that fails, whatever the threads.
    pub fn check(&self, shard: Shard) -> Result<(), StudyError> {
        match (0..shard.len(self.runs()))
            .into_par_iter()
            .find_map_first(|j| self.scene_of(shard.run(j)).err())
        {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Run `i`: a full run of its scene in this process.
    pub fn run(&self, i: u64) -> Result<RunFigures, StudyError> {
        let scene = self.scene_of(i)?;
        Ok(run_scene(&scene))
    }

    /// Run the shard's runs `from..` (counted within the shard) in parallel,
    /// one worker per thread of rayon's global pool, handing each `(run,
    /// outcome)` to `sink` in run order as soon as every run before it is
    /// done. The workers take runs from one counter in order, so the few that
    /// finish early wait in a small reorder buffer: memory does not grow with
    /// the grid, and no run waits for a batch to fill. A `sink` that fails
    /// stops the study: no worker takes another run.
    pub fn run_shard(
        &self,
        shard: Shard,
        from: u64,
        sink: impl FnMut(u64, &RunFigures) -> Result<(), StudyError>,
        progress: impl Fn() + Sync,
    ) -> Result<(), StudyError> {
        self.run_shard_on(None, None, shard, from, sink, progress)
    }

    /// [`Study::run_shard`] on the workers of `pool` (`None`: rayon's global
    /// pool), stopped early once `cancel` is set: no worker takes another
    /// run, the runs in flight finish, and what the sink took stays. A caller
    /// such as the Python package, which cannot size the global pool more
    /// than once a process and hears Ctrl-C on another thread, brings both.
    pub fn run_shard_on(
        &self,
        pool: Option<&rayon::ThreadPool>,
        cancel: Option<&AtomicBool>,
        shard: Shard,
        from: u64,
        mut sink: impl FnMut(u64, &RunFigures) -> Result<(), StudyError>,
        progress: impl Fn() + Sync,
    ) -> Result<(), StudyError> {
        let total = shard.len(self.runs());
        let next = AtomicU64::new(from);
        let stop = AtomicBool::new(false);
        let workers = pool.map_or_else(rayon::current_num_threads, rayon::ThreadPool::current_num_threads);
        let (tx, rx) = mpsc::sync_channel::<(u64, Result<RunFigures, StudyError>)>(1024);
        std::thread::scope(|s| {
            s.spawn(|| {
                let work = || {
                    rayon::scope(|scope| {
                        for _ in 0..workers {
                            let tx = tx.clone();
                            let (next, stop, progress) = (&next, &stop, &progress);
                            scope.spawn(move |_| loop {
                                let j = next.fetch_add(1, Ordering::Relaxed);
                                let cancelled = cancel.is_some_and(|c| c.load(Ordering::Relaxed));
                                if j >= total || stop.load(Ordering::Relaxed) || cancelled {
                                    return;
                                }
                                let outcome = self.run(shard.run(j));
                                progress();
                                // The receiver is gone only once it has failed.
                                let _ = tx.send((j, outcome));
                            });
                        }
                    })
                };
                // On a pool thread, rayon::scope spawns into that pool.
                match pool {
                    Some(pool) => pool.install(work),
                    None => work(),
                }
                drop(tx);
            });
            let mut waiting = BTreeMap::new();
            let mut due = from;
            let mut result = Ok(());
            for (j, outcome) in rx {
                if result.is_err() {
                    continue;
                }
                waiting.insert(j, outcome);
                while let Some(outcome) = waiting.remove(&due) {
                    if let Err(e) = outcome.and_then(|o| sink(shard.run(due), &o)) {
                        stop.store(true, Ordering::Relaxed);
                        result = Err(e);
                        break;
                    }
                    due += 1;
                }
            }
            result
        })
    }
}

/// The study's fingerprint: the scene's, then each `--grid`, then `--over`
/// if given (without it, the digits of the studies before it existed).
fn fingerprint(scene: &Scene, grid: &Grid, over: Option<&str>) -> Result<String, StudyError> {
    let mut fingerprint = Fingerprint::of("balloon study 1", scene)?;
    for arg in grid.args() {
        fingerprint.add("\n--grid ");
        fingerprint.add(&arg);
    }
    if let Some(key) = over {
        fingerprint.add("\n--over ");
        fingerprint.add(key);
    }
    Ok(fingerprint.hex())
}

/// A grid value that makes the scene invalid on its own.
fn grid_error(key: &str, value: &str, e: SceneError) -> StudyError {
    let message = match e {
        SceneError::Override { message, .. } => message,
        other => other.to_string(),
    };
    StudyError::Grid {
        arg: format!("{key}={value}"),
        message,
    }
}

/// One full run of `scene`, measured as its summary measures it: the max
/// error of the balloon (not of what a rig's sensor reads) over the steady
/// window, stable when below the amplitude.
pub fn run_scene(scene: &Scene) -> RunFigures {
    let started = std::time::Instant::now();
    let begun = job::start(scene).and_then(|start| job::run_tracked(scene, &start));
    let (report, tracking) = match begun {
        Ok(begun) => begun,
        // A point of the grid with no equilibrium to start from is a result
        // of the physics, not bad input: a row with its reason.
        Err(e) => {
            return RunFigures {
                steady_max_error: None,
                steady_max_error_pct: None,
                stable: false,
                diverged: false,
                error: Some(e.to_string()),
                ticks: 0,
                wall_seconds: started.elapsed().as_secs_f64(),
            }
        }
    };
    let [first, last] = scene.steady_periods();
    let steady = tracking.and_then(|t| t.errors.steady_max(first, last));
    let diverged = report.outcome.error.is_some();
    let amplitude = scene.control.amplitude;
    RunFigures {
        steady_max_error: steady,
        steady_max_error_pct: steady.map(|e| 100.0 * e / amplitude),
        stable: !diverged && steady.is_some_and(|e| e < amplitude),
        diverged,
        error: report.outcome.error.as_ref().map(|e| e.to_string()),
        ticks: report.outcome.ticks,
        wall_seconds: started.elapsed().as_secs_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The digits a study was matched by before the checkpoint took the
    /// same fingerprint (`balloon study --slurm --dry-run` of the commit
    /// before): shards and study.json files written then still resume and
    /// merge. (An edit of the scene file changes them, as it should.)
    #[test]
    fn a_study_fingerprints_as_it_did_before_there_was_one_fingerprint() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/fig4-ilc-g5.toml");
        let scene = Scene::load(std::path::Path::new(path), &[]).unwrap();
        let grid = Grid::parse(&["control.kp=1,2".into(), "control.kd=3:5:1".into()]).unwrap();
        assert_eq!(Study::new(scene, grid).unwrap().fingerprint, "6b365acb70091ff1");
    }
}
