//! `balloon sweep`: a grid of gains, each a full closed-loop run, in parallel
//! on every core (paper Fig. 5).

use crate::control::metrics::PeriodErrors;
use crate::job::{observe, JobError};
use crate::plot::{self, HeatCell};
use crate::scene::{ControlKind, Scene, SceneError};
use rayon::prelude::*;
use std::io::{self, Write};
use std::path::Path;

/// One run of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub kind: ControlKind,
    pub kp: f64,
    pub kd: f64,
    /// Max |e| over the steady window; `None` if the run diverged before
    /// the window closed.
    pub steady_max_error: Option<f64>,
    pub diverged: bool,
    /// Max error below the amplitude A (the paper's criterion).
    pub stable: bool,
}

/// The gains and kinds to run: every combination of them.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub kinds: Vec<ControlKind>,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
}

impl Grid {
    /// Number of runs.
    pub fn len(&self) -> usize {
        self.kinds.len() * self.kp.len() * self.kd.len()
    }

    /// Whether the grid has no run.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// An inclusive range `start:stop:step` (or one value) of gains.
pub fn parse_range(flag: &str, text: &str) -> Result<Vec<f64>, SceneError> {
    let values = parse_values(flag, text)?;
    if values[0] < 0.0 {
        return Err(SceneError::range(flag, text, "gains must be ≥ 0"));
    }
    Ok(values)
}

/// An inclusive range `start:stop:step` (or one value) of finite numbers,
/// `start ≤ stop`, at most 10000 of them. Each value is rounded to 13
/// significant digits, so `2:9:0.05` gives 9, not 9.000000000000002.
pub fn parse_values(flag: &str, text: &str) -> Result<Vec<f64>, SceneError> {
    let bad = |allowed: &str| SceneError::range(flag, text, allowed.to_string());
    let syntax = "expected start:stop:step or a single number, e.g. 0:20:1";
    let parts: Vec<f64> = text
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad(syntax))?;
    let (start, stop, step) = match parts[..] {
        [v] => (v, v, 1.0),
        [a, b, s] => (a, b, s),
        _ => return Err(bad(syntax)),
    };
    if !(start.is_finite() && stop.is_finite() && step.is_finite()) || step <= 0.0 {
        return Err(bad("start, stop and step must be finite, step > 0"));
    }
    if stop < start {
        return Err(bad("the range is empty: stop must be ≥ start"));
    }
    let n = ((stop - start) / step + 1e-9).floor() as usize + 1;
    if n > 10_000 {
        return Err(bad("at most 10000 values"));
    }
    let round = |v: f64| format!("{v:.12e}").parse().unwrap_or(v);
    Ok((0..n).map(|i| round(start + i as f64 * step)).collect())
}

/// Run every `(kind, kp, kd)` of `grid` on `scene`; `progress` is called
/// once per finished run. Rows come back in grid order.
pub fn run_grid(scene: &Scene, grid: &Grid, progress: impl Fn() + Sync) -> Result<Vec<Row>, JobError> {
    let jobs: Vec<(ControlKind, f64, f64)> = grid
        .kinds
        .iter()
        .flat_map(|&k| {
            grid.kp
                .iter()
                .flat_map(move |&kp| grid.kd.iter().map(move |&kd| (k, kp, kd)))
        })
        .collect();
    jobs.par_iter()
        .map(|&(kind, kp, kd)| {
            let row = run_one(scene, kind, kp, kd);
            progress();
            row
        })
        .collect()
}

fn run_one(base: &Scene, kind: ControlKind, kp: f64, kd: f64) -> Result<Row, JobError> {
    let scene = base.edit(|s| {
        s.control.kind = kind;
        s.control.kp = kp;
        s.control.kd = kd;
    })?;
    let mut errors = PeriodErrors::new(scene.load.period(), scene.whole_periods());
    let report = observe(&scene, &mut errors)?;
    let [first, last] = scene.steady_periods();
    let steady_max_error = errors.steady_max(first, last);
    let diverged = report.outcome.error.is_some();
    let stable = !diverged && steady_max_error.is_some_and(|e| e < scene.control.amplitude);
    Ok(Row {
        kind,
        kp,
        kd,
        steady_max_error,
        diverged,
        stable,
    })
}

/// `sweep.csv`: one row per run; a diverged run leaves the error fields empty.
pub fn write_csv(path: &Path, rows: &[Row], amplitude: f64) -> io::Result<()> {
    let mut f = io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(f, "kind,kp,kd,steady_max_error,steady_max_error_pct,stable,diverged")?;
    for r in rows {
        let (e, pct) = match r.steady_max_error {
            Some(e) => (e.to_string(), (100.0 * e / amplitude).to_string()),
            None => (String::new(), String::new()),
        };
        writeln!(
            f,
            "{},{},{},{e},{pct},{},{}",
            kind_name(r.kind),
            r.kp,
            r.kd,
            r.stable,
            r.diverged
        )?;
    }
    f.flush()
}

/// The kind as written in scenes and CSV.
pub fn kind_name(kind: ControlKind) -> &'static str {
    match kind {
        ControlKind::None => "none",
        ControlKind::Pd => "pd",
        ControlKind::IlcPd => "ilc-pd",
    }
}

/// The heat map of one kind: log10 of the steady error, stable region outlined.
pub fn draw_heat_map(path: &Path, rows: &[Row], kind: ControlKind, amplitude: f64) -> Result<(), String> {
    let cells: Vec<HeatCell> = rows
        .iter()
        .filter(|r| r.kind == kind)
        .map(|r| HeatCell {
            x: r.kp,
            y: r.kd,
            value: r.steady_max_error.map(f64::log10),
            outlined: r.stable,
        })
        .collect();
    let caption = format!(
        "{}: log10 max steady error (outline: error < A = {amplitude})",
        if kind == ControlKind::IlcPd { "ILC-PD" } else { "PD" }
    );
    plot::heat_map(path, &caption, "Kp", "Kd", &cells)
}
