//! `balloon._balloon`: the engine's Python bindings, the extension module
//! of the `balloon` package (python/balloon/, which adds the tables, the
//! runs and pandas on top; docs/python.md).
//!
//! Every entry point is the CLI's own code with Python at its edges: a scene
//! is checked by the core's loader (`scene.set` is `--set`), a run is
//! `balloon simulate`'s, a study is `balloon study`'s engine, the controller
//! is the controller daemon's session. Errors carry the CLI's one-line
//! message: bad input is `ValueError`, a file that cannot be written or read
//! is `OSError`.
//!
//! - [`scene`]: `Scene`, loaded, set and written out.
//! - [`run`]: `simulate`, `analyze` and the CSV columns of a run's files.
//! - [`study`]: a grid of runs in parallel, the GIL released, Ctrl-C heard.
//! - [`controller`]: the PD/ILC-PD law stepped sample by sample.

mod controller;
mod run;
mod scene;
mod study;

use balloon::daemon::Chain;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

/// The CLI's message for `error` and its causes, on one line.
fn message(error: &(dyn std::error::Error + 'static)) -> String {
    Chain(error).to_string()
}

/// Bad input: a scene key, a value, a grid.
fn value_error(error: &(dyn std::error::Error + 'static)) -> PyErr {
    PyValueError::new_err(message(error))
}

/// A run's error as Python sees it: the files it could not write are
/// `OSError`, everything else is bad input.
fn job_error(error: balloon::job::JobError) -> PyErr {
    match error {
        balloon::job::JobError::Output { .. } => PyOSError::new_err(message(&error)),
        other => value_error(&other),
    }
}

#[pymodule]
fn _balloon(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<scene::PyScene>()?;
    m.add_class::<controller::PySample>()?;
    m.add_class::<controller::PyCommand>()?;
    m.add_class::<controller::PyController>()?;
    m.add_function(wrap_pyfunction!(run::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(run::analyze, m)?)?;
    m.add_function(wrap_pyfunction!(run::read_table, m)?)?;
    m.add_function(wrap_pyfunction!(study::study, m)?)?;
    Ok(())
}
