//! A study's files: `study.json` (what was run) and `results.csv` (one row
//! per run, in run order, appended block by block as runs finish, so that a
//! killed shard keeps every complete row and `--resume` carries on after
//! the last one).

use super::grid::Grid;
use super::shard::Shard;
use super::{RunFigures, Study, StudyError};
use crate::output::write_json_atomic;
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The columns after the grid's keys; `error` is last, quoted where it
/// needs to be, so that every other field splits on commas.
pub const COLUMNS: [&str; 7] = [
    "steady_max_error",
    "steady_max_error_pct",
    "stable",
    "diverged",
    "ticks",
    "wall_seconds",
    "error",
];

/// `study.json`: the scene, the grid, their fingerprint and the shard.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyFile {
    pub fingerprint: String,
    /// Runs in the whole study.
    pub runs: u64,
    pub shard: Shard,
    /// Runs in this shard.
    pub shard_runs: u64,
    /// One `KEY=v1,v2,...` per dimension, in numbering order.
    pub grid: Vec<String>,
    pub columns: Vec<String>,
    /// `--over`: the key `spread.csv`'s statistics are taken over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub over: Option<String>,
    pub version: String,
    pub scene: Scene,
}

impl StudyFile {
    /// What `study` over `shard` writes.
    pub fn of(study: &Study, shard: Shard) -> Self {
        Self {
            fingerprint: study.fingerprint.clone(),
            runs: study.runs(),
            shard,
            shard_runs: shard.len(study.runs()),
            grid: study.grid.args(),
            columns: header(&study.grid).split(',').map(String::from).collect(),
            over: study.over.map(|d| study.grid.dims[d].key.clone()),
            version: env!("CARGO_PKG_VERSION").to_string(),
            scene: study.scene.clone(),
        }
    }

    /// Read `DIR/study.json`, naming the folder if it is not a study's.
    pub fn read(dir: &Path) -> Result<Self, StudyError> {
        let path = dir.join("study.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| StudyError::Refused(format!("{}: {e}: not a study's output folder", path.display())))?;
        serde_json::from_str(&text).map_err(|e| StudyError::Refused(format!("{}: {e}", path.display())))
    }

    /// The study it describes (grid and fingerprint recomputed, so that an
    /// edited file does not pass for the study it names).
    pub fn study(&self) -> Result<Study, StudyError> {
        Study::new(self.scene.clone(), Grid::parse(&self.grid)?)?.over(self.over.as_deref())
    }

    /// Write it as `DIR/study.json`.
    pub fn write(&self, dir: &Path) -> Result<(), StudyError> {
        let path = dir.join("study.json");
        write_json_atomic(&path, self).map_err(|e| StudyError::output(&path, e))
    }
}

/// `run,<keys...>,steady_max_error,...,error`.
pub fn header(grid: &Grid) -> String {
    let keys = grid.dims.iter().map(|d| d.key.as_str());
    std::iter::once("run")
        .chain(keys)
        .chain(COLUMNS)
        .collect::<Vec<_>>()
        .join(",")
}

/// Run `i`'s row, newline included.
pub fn row(grid: &Grid, i: u64, o: &RunFigures) -> String {
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    let mut line = i.to_string();
    for v in grid.point(i) {
        line.push(',');
        line.push_str(&v.text);
    }
    let error = o.error.as_deref().map_or(String::new(), quote);
    line.push_str(&format!(
        ",{},{},{},{},{},{},{error}\n",
        opt(o.steady_max_error),
        opt(o.steady_max_error_pct),
        o.stable,
        o.diverged,
        o.ticks,
        o.wall_seconds
    ));
    line
}

/// A CSV field, quoted (RFC 4180) if it holds a comma, a quote or a newline.
fn quote(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\"").replace(['\n', '\r'], " "))
    } else {
        text.to_string()
    }
}

/// The run number a row starts with.
pub fn run_of(line: &str) -> Option<u64> {
    line.split(',').next()?.parse().ok()
}

/// Check that `text` is a row [`row`] could have written for run `i` of
/// `grid`: its number, its point of the grid, finite figures and a
/// well-quoted error. A shard's rows are copied into the merged study as
/// they are, so a row edited or damaged on its way back from a cluster is
/// refused here, naming the column, rather than carried into the results.
pub fn check_row(grid: &Grid, i: u64, text: &str) -> Result<(), String> {
    let keys = grid.dims.len();
    // Every column but the last (the error, which may hold commas).
    let mut fields = text.splitn(1 + keys + COLUMNS.len(), ',');
    let mut next = |column: &str| fields.next().ok_or_else(|| format!("run {i}: no `{column}` column"));
    let run = next("run")?;
    if run.parse::<u64>().ok() != Some(i) {
        return Err(format!("`run` = `{run}` where run {i} belongs"));
    }
    for (dim, value) in grid.dims.iter().zip(grid.point(i)) {
        let field = next(&dim.key)?;
        if field != value.text {
            return Err(format!(
                "run {i}: `{}` = `{field}`, where the study's grid has {}",
                dim.key, value.text
            ));
        }
    }
    let bad = |column: &str, field: &str, allowed: &str| format!("run {i}: `{column}` = `{field}` is not {allowed}");
    for column in &COLUMNS[..2] {
        let field = next(column)?;
        if !(field.is_empty() || field.parse::<f64>().is_ok_and(|v| v.is_finite() && v >= 0.0)) {
            return Err(bad(column, field, "empty or a finite number ≥ 0"));
        }
    }
    for column in &COLUMNS[2..4] {
        let field = next(column)?;
        if field != "true" && field != "false" {
            return Err(bad(column, field, "true or false"));
        }
    }
    let field = next(COLUMNS[4])?;
    if field.parse::<u64>().is_err() {
        return Err(bad(COLUMNS[4], field, "a whole number ≥ 0"));
    }
    let field = next(COLUMNS[5])?;
    if !field.parse::<f64>().is_ok_and(|v| v.is_finite() && v >= 0.0) {
        return Err(bad(COLUMNS[5], field, "a finite number ≥ 0"));
    }
    let error = next(COLUMNS[6])?;
    let quoted = error.starts_with('"');
    let well_quoted = if quoted {
        error.len() >= 2 && error.ends_with('"') && !error[1..error.len() - 1].replace("\"\"", "").contains('"')
    } else {
        !error.contains(['"', ','])
    };
    if !well_quoted {
        return Err(bad(
            COLUMNS[6],
            error,
            "a CSV field (quoted where it holds a comma or a quote)",
        ));
    }
    Ok(())
}

/// What [`scan`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scan {
    /// The header line is complete.
    pub header: bool,
    /// Complete rows after it.
    pub rows: u64,
    /// Bytes up to the end of the last complete line.
    pub bytes: u64,
}

/// Read the complete lines of a `results.csv` whose header must be `head`,
/// handing `row` each row's number (from 0) and text; a last line without
/// its newline (cut off by a kill) is not a row.
pub fn scan(path: &Path, head: &str, mut row: impl FnMut(u64, &str) -> Result<(), String>) -> Result<Scan, StudyError> {
    let refused = |what: String| StudyError::Refused(format!("{}: {what}", path.display()));
    let mut reader = BufReader::new(File::open(path).map_err(|e| refused(e.to_string()))?);
    let mut line = String::new();
    let mut scan = Scan {
        header: false,
        rows: 0,
        bytes: 0,
    };
    loop {
        line.clear();
        let n = reader.read_line(&mut line).map_err(|e| refused(e.to_string()))?;
        if n == 0 || !line.ends_with('\n') {
            return Ok(scan);
        }
        let text = line.trim_end_matches(['\n', '\r']);
        if !scan.header {
            if text != head {
                return Err(refused("its header is not this study's".into()));
            }
            scan.header = true;
        } else {
            row(scan.rows, text).map_err(refused)?;
            scan.rows += 1;
        }
        scan.bytes += n as u64;
    }
}

/// `results.csv` open for appending rows.
pub struct ResultsFile {
    path: PathBuf,
    file: File,
    block: String,
    written: std::time::Instant,
}

impl ResultsFile {
    /// Start `DIR/results.csv` with its header; refuses to replace rows a
    /// previous run left (they are hours of work: `--resume` continues them).
    pub fn create(dir: &Path, grid: &Grid) -> Result<Self, StudyError> {
        let path = dir.join("results.csv");
        if std::fs::metadata(&path).is_ok_and(|m| m.len() > 0) {
            return Err(StudyError::Refused(format!(
                "{} exists: pass --resume to continue that study, or choose another --out",
                path.display()
            )));
        }
        let mut file = File::create(&path).map_err(|e| StudyError::output(&path, e))?;
        writeln!(file, "{}", header(grid)).map_err(|e| StudyError::output(&path, e))?;
        Ok(Self {
            path,
            file,
            block: String::new(),
            written: std::time::Instant::now(),
        })
    }

    /// Reopen `DIR/results.csv` of `study`'s `shard` after its last complete
    /// row (a row cut off by a kill is dropped); returns the file and how
    /// many of the shard's runs it holds. A missing file starts afresh.
    pub fn resume(dir: &Path, study: &Study, shard: Shard) -> Result<(Self, u64), StudyError> {
        let path = dir.join("results.csv");
        if !path.exists() {
            return Ok((Self::create(dir, &study.grid)?, 0));
        }
        let total = shard.len(study.runs());
        let scan = scan(&path, &header(&study.grid), |j, text| {
            let expected = shard.run(j);
            if run_of(text) == Some(expected) && j < total {
                check_row(&study.grid, expected, text).map_err(|e| format!("row {}: {e}", j + 1))
            } else {
                Err(format!(
                    "row {} is not run {expected} of shard {shard}: not this shard's results",
                    j + 1
                ))
            }
        })?;
        let (first, kept, done) = (!scan.header, scan.bytes, scan.rows);
        let mut file = OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(|e| StudyError::output(&path, e))?;
        if first {
            // Not even a whole header: start again.
            file.set_len(0).map_err(|e| StudyError::output(&path, e))?;
            writeln!(file, "{}", header(&study.grid)).map_err(|e| StudyError::output(&path, e))?;
        } else {
            file.set_len(kept).map_err(|e| StudyError::output(&path, e))?;
            file.seek(SeekFrom::End(0)).map_err(|e| StudyError::output(&path, e))?;
        }
        Ok((
            Self {
                path,
                file,
                block: String::new(),
                written: std::time::Instant::now(),
            },
            done,
        ))
    }

    /// Append run `i`'s row; the rows reach the disk at least once a second
    /// (and at [`ResultsFile::flush`]), so a killed shard loses about a
    /// second of runs (a row cut off mid-write is dropped by resume).
    pub fn push(&mut self, grid: &Grid, i: u64, o: &RunFigures) -> Result<(), StudyError> {
        self.block.push_str(&row(grid, i, o));
        if self.block.len() >= 1 << 16 || self.written.elapsed() >= std::time::Duration::from_secs(1) {
            self.flush()?;
        }
        Ok(())
    }

    /// Write the rows pushed since the last write, in one go.
    pub fn flush(&mut self) -> Result<(), StudyError> {
        self.file
            .write_all(self.block.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|e| StudyError::output(&self.path, e))?;
        self.block.clear();
        self.written = std::time::Instant::now();
        Ok(())
    }
}
