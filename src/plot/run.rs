//! The plots of a run folder, drawn from the files the run left there
//! (`trace.csv`, `poincare.csv`): the same for a run in this process and for
//! the plant daemon's, which draws nothing itself (it links no plotting).

use super::{draw, Frame, Series, Style};
use crate::rows::Table;
use plotters::style::{BLUE, RED};
use serde::Deserialize;
use std::path::Path;

/// At most this many trace rows (and as many stroboscopic instants) are
/// drawn, however long the run: beyond it the rows are thinned evenly.
pub const PLOT_POINTS: usize = 20_000;

/// Rows kept evenly thinned: every one up to [`PLOT_POINTS`], then every
/// 2nd, 4th, ... (when full, every other kept row goes and the stride doubles).
#[derive(Debug)]
struct Thinned<T> {
    rows: Vec<T>,
    stride: u64,
    seen: u64,
}

impl<T> Default for Thinned<T> {
    fn default() -> Self {
        Self {
            rows: Vec::new(),
            stride: 1,
            seen: 0,
        }
    }
}

impl<T> Thinned<T> {
    fn push(&mut self, row: T) {
        let stride = self.stride.max(1);
        if self.seen.is_multiple_of(stride) {
            if self.rows.len() >= PLOT_POINTS {
                let mut i = 0;
                self.rows.retain(|_| {
                    i += 1;
                    i % 2 == 1
                });
                self.stride = 2 * stride;
            }
            if self.seen.is_multiple_of(self.stride.max(1)) {
                self.rows.push(row);
            }
        }
        self.seen += 1;
    }
}

/// A row of an open loop's `trace.csv`, as the plots need it.
#[derive(Deserialize)]
struct OpenRow {
    t: f64,
    lambda1: f64,
    lambda1_dot: f64,
}

/// A row of a closed loop's `trace.csv`, as the plots need it.
#[derive(Deserialize)]
struct ClosedRow {
    t: f64,
    lambda1: f64,
    lambda_d: f64,
    error: f64,
}

/// A row of `poincare.csv`, as the plots need it.
#[derive(Deserialize)]
struct PoincareRow {
    lambda1: f64,
    lambda1_dot: f64,
}

/// Draw the run in `dir`: open loop, Fig. 2's three panels (response, phase
/// path, Poincaré map); closed loop (a trace with a `lambda_d` column), the
/// response against λ1d and the error, as in Figs. 3–4. A field that is not
/// a number is an error naming it, never a gap in a plot.
pub fn draw_run(dir: &Path) -> Result<(), String> {
    let trace = Table::open(&dir.join("trace.csv"))?;
    if trace.header().iter().any(|c| c == "lambda_d") {
        let rows = thinned(trace.rows::<ClosedRow>())?;
        draw_closed_loop(dir, &rows)
    } else {
        let rows = thinned(trace.rows::<OpenRow>())?;
        let strobes = thinned(Table::open(&dir.join("poincare.csv"))?.rows::<PoincareRow>())?;
        draw_open_loop(dir, &rows, &strobes)
    }
}

/// Every row, thinned to [`PLOT_POINTS`]; the first bad row is the error.
fn thinned<T>(rows: impl Iterator<Item = Result<T, String>>) -> Result<Vec<T>, String> {
    let mut kept = Thinned::default();
    for row in rows {
        kept.push(row?);
    }
    Ok(kept.rows)
}

/// Figs. 3–4's two panels: response against the desired trajectory, and the error.
fn draw_closed_loop(dir: &Path, trace: &[ClosedRow]) -> Result<(), String> {
    let lambda = Series {
        label: "λ1",
        points: trace.iter().map(|r| (r.t, r.lambda1)).collect(),
        color: BLUE,
    };
    let desired = Series {
        label: "λ1d",
        points: trace.iter().map(|r| (r.t, r.lambda_d)).collect(),
        color: RED,
    };
    let error = Series {
        label: "e",
        points: trace.iter().map(|r| (r.t, r.error)).collect(),
        color: BLUE,
    };
    let response = Frame {
        caption: "Controlled response",
        x_label: "T",
        y_label: "λ1",
    };
    let err_frame = Frame {
        caption: "Control error e = λ1d − λ1",
        x_label: "T",
        y_label: "e",
    };
    for (name, frame, series) in [
        ("response.png", response, vec![lambda, desired]),
        ("error.png", err_frame, vec![error]),
    ] {
        let path = dir.join(name);
        draw(&path, &frame, Style::Line, &series)?;
    }
    Ok(())
}

/// Fig. 2's three panels: response, phase path, Poincaré map.
fn draw_open_loop(dir: &Path, trace: &[OpenRow], strobes: &[PoincareRow]) -> Result<(), String> {
    let trace = |f: fn(&OpenRow) -> (f64, f64)| trace.iter().map(f).collect::<Vec<_>>();
    let panels = [
        (
            "response.png",
            Frame {
                caption: "Dynamic response",
                x_label: "T",
                y_label: "λ1",
            },
            Style::Line,
            trace(|r| (r.t, r.lambda1)),
        ),
        (
            "phase.png",
            Frame {
                caption: "Phase path",
                x_label: "λ1",
                y_label: "dλ1/dT",
            },
            Style::Line,
            trace(|r| (r.lambda1, r.lambda1_dot)),
        ),
        (
            "poincare.png",
            Frame {
                caption: "Poincaré map (T = k·2π/Ω)",
                x_label: "λ1",
                y_label: "dλ1/dT",
            },
            Style::Dots,
            strobes.iter().map(|r| (r.lambda1, r.lambda1_dot)).collect(),
        ),
    ];
    for (name, frame, style, points) in panels {
        let color = if style == Style::Dots { RED } else { BLUE };
        let path = dir.join(name);
        draw(
            &path,
            &frame,
            style,
            &[Series {
                label: name,
                points,
                color,
            }],
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinned_rows_stay_bounded_and_even() {
        let mut kept = Thinned::default();
        let n = 5 * PLOT_POINTS as u64 + 3;
        for k in 0..n {
            kept.push(k);
        }
        let len = kept.rows.len();
        assert!(len <= PLOT_POINTS && len > PLOT_POINTS / 2, "{len}");
        // Evenly thinned: every 8th row from the first.
        assert_eq!(kept.stride, 8);
        assert!(kept.rows.iter().enumerate().all(|(i, k)| *k == 8 * i as u64));
    }

    /// Found by issue 31: a field that was not a number was drawn as NaN
    /// (a gap in the plot) without a word.
    #[test]
    fn a_bad_field_is_an_error_naming_it_not_a_gap_drawn() {
        let dir = std::env::temp_dir().join(format!("balloon-plot-bad-field-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let trace = "t,lambda1,lambda1_dot,voltage\n0,1.8,0,0.1\n0.05,1.8x,0,0.1\n";
        std::fs::write(dir.join("trace.csv"), trace).unwrap();
        std::fs::write(dir.join("poincare.csv"), "k,t,lambda1,lambda1_dot\n").unwrap();
        let e = draw_run(&dir).unwrap_err();
        assert!(e.ends_with("trace.csv:3: `lambda1` = `1.8x` is not a number"), "{e}");
        assert!(!dir.join("response.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
