//! `balloon study` from Python: the CLI's engine over a grid, on a pool of
//! `jobs` threads, with the GIL released while the runs go on.
//!
//! The calling thread waits outside the GIL and takes it back every
//! [`POLL`] to hand Python the progress and to run its signal handlers: a
//! Ctrl-C (SIGINT) there raises `KeyboardInterrupt`, which stops the study
//! (no worker takes another run; those running finish theirs, at most one
//! run's time) and is then raised to the caller, the interpreter as usable
//! as before.

use crate::run::columns;
use crate::scene::PyScene;
use balloon::study::grid::Grid;
use balloon::study::results::{header, row};
use balloon::study::shard::Shard;
use balloon::study::{Study, StudyError};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyList;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// How often the waiting thread looks at Python's signals and progress.
const POLL: Duration = Duration::from_millis(20);

fn study_error(e: StudyError) -> PyErr {
    match e {
        StudyError::Output { .. } => PyOSError::new_err(crate::message(&e)),
        other => PyValueError::new_err(crate::message(&other)),
    }
}

/// Every run of `grid` (`KEY=VALUES` as `--grid` takes them) over `scene`:
/// results.csv's header and its columns (see `read_table`), the rows in run
/// order. `jobs` threads (default: one per core); `progress(done, total)` is
/// called from the calling thread as runs finish.
#[pyfunction]
#[pyo3(signature = (scene, grid, jobs = None, progress = None))]
pub fn study<'py>(
    py: Python<'py>,
    scene: &Bound<'py, PyScene>,
    grid: Vec<String>,
    jobs: Option<i64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(Vec<String>, Bound<'py, PyList>)> {
    let jobs = match jobs.map(usize::try_from) {
        None => 0,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            return Err(PyValueError::new_err(format!(
                "jobs = {}: the number of threads is at least 1 (None: one per core)",
                jobs.unwrap_or_default()
            )))
        }
    };
    let grid = Grid::parse(&grid).map_err(study_error)?;
    // A copy: the scene is not borrowed while the GIL is released, so
    // another thread may change it meanwhile.
    let study = Study::new(scene.borrow().scene.clone(), grid).map_err(study_error)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| PyOSError::new_err(format!("cannot start the study's threads: {e}")))?;
    let total = study.runs();
    let done = AtomicU64::new(0);
    let cancelled = AtomicBool::new(false);
    let mut text = header(&study.grid) + "\n";
    let mut raised: Option<PyErr> = None;
    let outcome = py.detach(|| {
        std::thread::scope(|s| {
            let worker = s.spawn(|| {
                pool.install(|| study.check(Shard::WHOLE))?;
                study.run_shard_on(
                    Some(&pool),
                    Some(&cancelled),
                    Shard::WHOLE,
                    0,
                    |i, figures| {
                        text.push_str(&row(&study.grid, i, figures));
                        Ok(())
                    },
                    || {
                        done.fetch_add(1, Ordering::Relaxed);
                    },
                )
            });
            let mut shown = u64::MAX;
            loop {
                let finished = worker.is_finished();
                Python::attach(|py| {
                    let now = done.load(Ordering::Relaxed);
                    let told = match &progress {
                        Some(callback) if now != shown && raised.is_none() => {
                            callback.call1(py, (now, total)).map(drop)
                        }
                        _ => Ok(()),
                    };
                    shown = now;
                    // A second Ctrl-C while the runs in flight finish is
                    // taken here too, not left pending for the caller's
                    // `except KeyboardInterrupt:` block.
                    if let Err(e) = told.and_then(|()| py.check_signals()) {
                        cancelled.store(true, Ordering::Relaxed);
                        raised.get_or_insert(e);
                    }
                });
                if finished {
                    break;
                }
                std::thread::sleep(POLL);
            }
            worker.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
        })
    });
    if let Some(e) = raised {
        return Err(e);
    }
    outcome.map_err(study_error)?;
    let (names, cells) =
        crate::run::parse_csv(csv::Reader::from_reader(text.as_bytes()), "results.csv").map_err(PyOSError::new_err)?;
    // The reason a run failed is text, even in a study where none did.
    let columns = columns(py, &names, cells, &["error"])?;
    Ok((names, columns))
}
