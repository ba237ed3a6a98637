//! `balloon sweep`: a grid of gains, each a full closed-loop run, in parallel
//! on every core (paper Fig. 5): a [`crate::study`] over `control.kind` ×
//! `control.kp` × `control.kd`, written as `sweep.csv` and one heat map per
//! kind.

use crate::plot::{self, HeatCell};
use crate::scene::{ControlKind, Scene, SceneError};
use crate::study::{self, grid::parse_values, grid::Dimension, grid::Value, shard::Shard, Study, StudyError};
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

    /// The study's grid: `control.kind` × `control.kp` × `control.kd`, in
    /// that order, so that run numbers follow the sweep's rows.
    pub fn study_grid(&self) -> study::grid::Grid {
        let numbers = |key: &str, values: &[f64]| Dimension {
            key: key.to_string(),
            values: values.iter().map(|&v| Value::new(toml::Value::Float(v))).collect(),
        };
        let kinds = Dimension {
            key: "control.kind".into(),
            values: self
                .kinds
                .iter()
                .map(|&k| Value::new(toml::Value::String(k.name().into())))
                .collect(),
        };
        study::grid::Grid {
            dims: vec![kinds, numbers("control.kp", &self.kp), numbers("control.kd", &self.kd)],
        }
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

/// Run every `(kind, kp, kd)` of `grid` on `scene` as a study held in
/// memory (the sweep's grids are small); `progress` is called once per
/// finished run. Rows come back in grid order.
pub fn run_grid(scene: &Scene, grid: &Grid, progress: impl Fn() + Sync) -> Result<Vec<Row>, StudyError> {
    let study = Study::new(scene.clone(), grid.study_grid())?;
    study.check(Shard::WHOLE)?;
    let mut rows = Vec::with_capacity(grid.len());
    study.run_shard(
        Shard::WHOLE,
        0,
        |i, o| {
            let at = study.grid.indices(i);
            rows.push(Row {
                kind: grid.kinds[at[0]],
                kp: grid.kp[at[1]],
                kd: grid.kd[at[2]],
                steady_max_error: o.steady_max_error,
                diverged: o.diverged,
                stable: o.stable,
            });
            Ok(())
        },
        progress,
    )?;
    Ok(rows)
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
            r.kind.name(),
            r.kp,
            r.kd,
            r.stable,
            r.diverged
        )?;
    }
    f.flush()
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
