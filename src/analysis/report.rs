//! What `balloon analyze` leaves on disk: `analysis.json`, the running
//! exponent (`lyapunov.csv`, `lyapunov.png`) and the long Poincaré section
//! (`poincare.csv`, `poincare.png`).

use super::Analysis;
use crate::exit;
use crate::job::JobError;
use crate::output::{write_json_atomic, CsvFile};
use crate::plot::{self, Frame, Series, Style};
use crate::scene::{IntegratorKind, Scene};
use plotters::style::{BLUE, RED};
use serde::Serialize;
use std::path::Path;

/// `analysis.json`.
#[derive(Debug, Serialize)]
struct Json<'a> {
    /// 1/t0.
    largest_lyapunov: Option<f64>,
    /// The same per excitation period, `λ·2π/Ω`.
    lyapunov_per_period: Option<f64>,
    zero_one_k: Option<f64>,
    classification: super::classify::Classification,
    compression_fraction: f64,
    lambda1_min: f64,
    lambda1_max: f64,
    warnings: Vec<String>,
    transient_periods: u64,
    periods: u64,
    samples_per_period: u32,
    integrator: IntegratorKind,
    /// `dopri5`'s tolerances (`rk4`: none).
    rtol: Option<f64>,
    atol: Option<f64>,
    /// `rk4`'s step.
    step: Option<f64>,
    steps: u64,
    rejected_steps: u64,
    rhs_evals: u64,
    diverged: bool,
    error: Option<String>,
    exit_code: u8,
    wall_seconds: f64,
    time_unit_seconds: f64,
    scene: &'a Scene,
}

/// The warning a run with compressed stretches deserves, if any.
pub fn compression_warning(a: &Analysis) -> Option<String> {
    (a.compression_fraction > 0.0).then(|| {
        format!(
            "λ1 < 1 for {:.3} % of the time (down to λ1 = {:.4}): the membrane's hoop stress is compressive there, a real membrane wrinkles, and the model leaves its validity",
            100.0 * a.compression_fraction,
            a.lambda1_min
        )
    })
}

/// The exit code of an analysis: diverged runs exit 3, as `simulate` does.
pub fn exit_code(a: &Analysis) -> u8 {
    if a.diverged() {
        exit::DIVERGED
    } else {
        exit::OK
    }
}

/// lyapunov.csv's header: the running exponent at each Poincaré sample.
pub const RUNNING_COLUMNS: &str = "k,t,largest_lyapunov";
/// poincare.csv's header: the section after the transient.
pub const SECTION_COLUMNS: &str = "k,t,lambda1,lambda1_dot";

/// analysis.json's text: the figures, how they were computed, and the scene.
pub fn json(scene: &Scene, a: &Analysis) -> String {
    // Plain numbers, options and strings: nothing here fails to serialise.
    serde_json::to_string_pretty(&report(scene, a)).expect("analysis.json serialises")
}

fn report<'a>(scene: &'a Scene, a: &Analysis) -> Json<'a> {
    let period = scene.load.period();
    let adaptive = scene.analysis.integrator == IntegratorKind::Dopri5;
    Json {
        largest_lyapunov: a.largest_lyapunov,
        lyapunov_per_period: a.largest_lyapunov.map(|l| l * period),
        zero_one_k: a.zero_one_k,
        classification: a.classification,
        compression_fraction: a.compression_fraction,
        lambda1_min: a.lambda1_min,
        lambda1_max: a.lambda1_max,
        warnings: compression_warning(a).into_iter().collect(),
        transient_periods: a.transient_periods,
        periods: a.periods,
        samples_per_period: scene.analysis.samples_per_period,
        integrator: scene.analysis.integrator,
        rtol: adaptive.then_some(scene.run.rtol),
        atol: adaptive.then_some(scene.run.atol),
        step: (!adaptive).then(|| super::rk4_step(scene)),
        steps: a.counts.accepted,
        rejected_steps: a.counts.rejected,
        rhs_evals: a.counts.rhs_evals,
        diverged: a.diverged(),
        error: a.error.clone(),
        exit_code: exit_code(a),
        wall_seconds: a.wall_seconds,
        time_unit_seconds: scene.time_unit_seconds(),
        scene,
    }
}

/// Write every file of `balloon analyze` into `dir`.
pub fn write(dir: &Path, scene: &Scene, a: &Analysis) -> Result<(), JobError> {
    std::fs::create_dir_all(dir).map_err(|e| JobError::output(dir, e))?;
    let path = dir.join("analysis.json");
    write_json_atomic(&path, &report(scene, a)).map_err(|e| JobError::output(&path, e))?;
    write_csv(
        &dir.join("lyapunov.csv"),
        RUNNING_COLUMNS,
        a.running.iter().enumerate(),
        |f, (i, &(t, l))| f.push(format_args!("{},{t},{l}", a.transient_periods + 1 + i as u64)),
    )?;
    write_csv(
        &dir.join("poincare.csv"),
        SECTION_COLUMNS,
        a.section.iter(),
        |f, &(k, t, x)| f.push(format_args!("{k},{t},{},{}", x[0], x[1])),
    )?;
    let running = Series {
        label: "λ_max",
        points: a.running.clone(),
        color: BLUE,
    };
    draw(
        &dir.join("lyapunov.png"),
        &Frame {
            caption: "Running estimate of the largest Lyapunov exponent",
            x_label: "T",
            y_label: "λ_max (1/t0)",
        },
        Style::Line,
        running,
    )?;
    let section = Series {
        label: "section",
        points: a.section.iter().map(|&(_, _, x)| (x[0], x[1])).collect(),
        color: RED,
    };
    draw(
        &dir.join("poincare.png"),
        &Frame {
            caption: "Poincaré section (T = k·2π/Ω, after the transient)",
            x_label: "λ1",
            y_label: "dλ1/dT",
        },
        Style::Dots,
        section,
    )
}

/// A CSV of `rows`, each written by `row`; every value is finite (the run
/// stops at the first non-finite state), so none is NaN.
pub(super) fn write_csv<T>(
    path: &Path,
    header: &str,
    rows: impl Iterator<Item = T>,
    mut row: impl FnMut(&mut CsvFile, T),
) -> Result<(), JobError> {
    let fail = |e: std::io::Error| JobError::output(path, e);
    let mut f = CsvFile::create(path, header).map_err(fail)?;
    for r in rows {
        row(&mut f, r);
        f.end_row().map_err(fail)?;
    }
    f.flush().map_err(fail)
}

fn draw(path: &Path, frame: &Frame, style: Style, series: Series) -> Result<(), JobError> {
    plot::draw(path, frame, style, &[series]).map_err(|e| JobError::output(path, std::io::Error::other(e)))
}
