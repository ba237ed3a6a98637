//! One run of a scene (`balloon simulate`), its analysis (`balloon
//! analyze`), and the CSV files a run leaves, read into columns.

use crate::scene::PyScene;
use balloon::analysis::{self, report};
use numpy::IntoPyArray;
use pyo3::exceptions::PyOSError;
use pyo3::prelude::*;
use pyo3::types::PyList;
use std::path::PathBuf;

/// Run `scene` as `balloon simulate --out DIR` does, without the plots:
/// `trace.csv`, `poincare.csv`, `summary.json` (and `run.mcap` if the scene
/// asks for it) in `dir`, which the package then reads. A run that diverges
/// is a result, not an error.
#[pyfunction]
pub fn simulate(py: Python<'_>, scene: &Bound<'_, PyScene>, dir: PathBuf) -> PyResult<()> {
    // A copy: the scene is not borrowed while the GIL is released.
    let scene = scene.borrow().scene.clone();
    py.detach(move || balloon::job::simulate(&scene, &dir).map(drop))
        .map_err(crate::job_error)
}

/// A table of `header` (a CSV header line) and its columns, as [`read_table`] gives one.
type Columns<'py> = (Vec<String>, Bound<'py, PyList>);

/// `balloon analyze` of `scene` without its files: analysis.json's text,
/// then the Poincaré section and the running exponent as the tables
/// poincare.csv and lyapunov.csv hold.
#[pyfunction]
pub fn analyze<'py>(py: Python<'py>, scene: &Bound<'py, PyScene>) -> PyResult<(String, Columns<'py>, Columns<'py>)> {
    let scene = scene.borrow().scene.clone();
    let (json, a) = py
        .detach(move || {
            let a = analysis::analyze(&scene)?;
            Ok::<_, balloon::job::JobError>((report::json(&scene, &a), a))
        })
        .map_err(crate::job_error)?;
    let names = |header: &str| header.split(',').map(String::from).collect::<Vec<_>>();
    // Counts are int64 in every table (NumPy's default integer).
    let k: Vec<i64> = a.section.iter().map(|s| s.0 as i64).collect();
    let t: Vec<f64> = a.section.iter().map(|s| s.1).collect();
    let lambda1: Vec<f64> = a.section.iter().map(|s| s.2[0]).collect();
    let lambda1_dot: Vec<f64> = a.section.iter().map(|s| s.2[1]).collect();
    let section = PyList::new(
        py,
        [
            k.into_pyarray(py).into_any(),
            t.into_pyarray(py).into_any(),
            lambda1.into_pyarray(py).into_any(),
            lambda1_dot.into_pyarray(py).into_any(),
        ],
    )?;
    let rk: Vec<i64> = (0..a.running.len() as u64)
        .map(|i| (a.transient_periods + 1 + i) as i64)
        .collect();
    let rt: Vec<f64> = a.running.iter().map(|r| r.0).collect();
    let rl: Vec<f64> = a.running.iter().map(|r| r.1).collect();
    let running = PyList::new(
        py,
        [
            rk.into_pyarray(py).into_any(),
            rt.into_pyarray(py).into_any(),
            rl.into_pyarray(py).into_any(),
        ],
    )?;
    Ok((
        json,
        (names(report::SECTION_COLUMNS), section),
        (names(report::RUNNING_COLUMNS), running),
    ))
}

/// Columns whose cells are counts: read as int64 where every cell is one.
const COUNTS: [&str; 7] = ["run", "k", "seq", "ticks", "clock_ns", "applied_seq", "n"];

/// The CSV file at `path` as `(header, columns)`: a column of numbers is a
/// float64 array (an empty cell, a number a run did not have, is NaN), a
/// count column an int64 array, `true`/`false` a bool array, anything else
/// a list of str (an empty cell `None`). Every number is parsed as the file
/// spells it, so a column equals the CSV bit for bit.
#[pyfunction]
pub fn read_table<'py>(py: Python<'py>, path: PathBuf) -> PyResult<(Vec<String>, Bound<'py, PyList>)> {
    let (header, cells) = py
        .detach(|| {
            let reader = csv::Reader::from_path(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            parse_csv(reader, &path.display().to_string())
        })
        .map_err(PyOSError::new_err)?;
    let columns = columns(py, &header, cells, &[])?;
    Ok((header, columns))
}

/// A CSV file's header and its cells, column by column; `origin` names it in errors.
pub fn parse_csv<R: std::io::Read>(
    mut reader: csv::Reader<R>,
    origin: &str,
) -> Result<(Vec<String>, Vec<Vec<String>>), String> {
    let fault = |e: csv::Error| format!("{origin}: {e}");
    let header: Vec<String> = reader.headers().map_err(fault)?.iter().map(String::from).collect();
    let mut cells = vec![Vec::new(); header.len()];
    for record in reader.records() {
        for (column, cell) in cells.iter_mut().zip(record.map_err(fault)?.iter()) {
            column.push(cell.to_string());
        }
    }
    Ok((header, cells))
}

/// Each column of `cells` as [`read_table`] gives it, those named in
/// `texts` as text whatever their cells look like.
pub fn columns<'py>(
    py: Python<'py>,
    header: &[String],
    cells: Vec<Vec<String>>,
    texts: &[&str],
) -> PyResult<Bound<'py, PyList>> {
    let columns = PyList::empty(py);
    for (name, cells) in header.iter().zip(cells) {
        let column = if texts.contains(&name.as_str()) {
            text(py, cells)?
        } else {
            column(py, name, cells)?
        };
        columns.append(column)?;
    }
    Ok(columns)
}

fn column<'py>(py: Python<'py>, name: &str, cells: Vec<String>) -> PyResult<Bound<'py, PyAny>> {
    if COUNTS.contains(&name) {
        if let Ok(counts) = cells.iter().map(|c| c.parse::<i64>()).collect::<Result<Vec<_>, _>>() {
            return Ok(counts.into_pyarray(py).into_any());
        }
    }
    if !cells.is_empty() && cells.iter().all(|c| c == "true" || c == "false") {
        let flags: Vec<bool> = cells.iter().map(|c| c == "true").collect();
        return Ok(flags.into_pyarray(py).into_any());
    }
    let number = |c: &String| if c.is_empty() { Ok(f64::NAN) } else { c.parse::<f64>() };
    if let Ok(numbers) = cells.iter().map(number).collect::<Result<Vec<_>, _>>() {
        return Ok(numbers.into_pyarray(py).into_any());
    }
    text(py, cells)
}

fn text<'py>(py: Python<'py>, cells: Vec<String>) -> PyResult<Bound<'py, PyAny>> {
    let texts: Vec<Option<String>> = cells.into_iter().map(|c| (!c.is_empty()).then_some(c)).collect();
    Ok(PyList::new(py, texts)?.into_any())
}
