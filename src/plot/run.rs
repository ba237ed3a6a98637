//! The plots of a run folder, drawn from the files the run left there
//! (`trace.csv`, `poincare.csv`): the same for a run in this process and for
//! the plant daemon's, which draws nothing itself (it links no plotting).

use super::{draw, Frame, Series, Style};
use plotters::style::{BLUE, RED};
use std::io::{BufRead, BufReader};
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

/// The series the plots are drawn from.
struct PlotData {
    /// `(T, λ1, λ1', voltage, λ1d, e)`; the last two are NaN in open loop.
    trace: Vec<[f64; 6]>,
    /// `(T, λ1, λ1')` at the stroboscopic instants.
    strobes: Vec<[f64; 3]>,
}

/// Draw the run in `dir`: open loop, Fig. 2's three panels (response, phase
/// path, Poincaré map); closed loop (a trace with a `lambda_d` column), the
/// response against λ1d and the error, as in Figs. 3–4.
pub fn draw_run(dir: &Path) -> Result<(), String> {
    let (header, trace) = read_rows(&dir.join("trace.csv"), |cols: &[f64]| {
        let at = |i: usize| cols.get(i).copied().unwrap_or(f64::NAN);
        [at(0), at(1), at(2), at(3), at(4), at(5)]
    })?;
    let (_, strobes) = read_rows(&dir.join("poincare.csv"), |cols: &[f64]| {
        let at = |i: usize| cols.get(i).copied().unwrap_or(f64::NAN);
        [at(1), at(2), at(3)]
    })?;
    let data = PlotData { trace, strobes };
    if header.split(',').any(|c| c == "lambda_d") {
        draw_closed_loop(dir, &data)
    } else {
        draw_open_loop(dir, &data)
    }
}

/// The header and the thinned rows of a CSV file of numbers.
fn read_rows<T, F: Fn(&[f64]) -> T>(path: &Path, row: F) -> Result<(String, Vec<T>), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = std::fs::File::open(path).map_err(|e| err(&e))?;
    let mut lines = BufReader::new(file).lines();
    let header = lines.next().transpose().map_err(|e| err(&e))?.unwrap_or_default();
    let mut kept = Thinned::default();
    let mut cols = Vec::with_capacity(16);
    for line in lines {
        let line = line.map_err(|e| err(&e))?;
        cols.clear();
        cols.extend(line.split(',').map(|c| c.parse::<f64>().unwrap_or(f64::NAN)));
        kept.push(row(&cols));
    }
    Ok((header, kept.rows))
}

/// Figs. 3–4's two panels: response against the desired trajectory, and the error.
fn draw_closed_loop(dir: &Path, data: &PlotData) -> Result<(), String> {
    let t = || data.trace.iter().map(|p| p[0]);
    let lambda = Series {
        label: "λ1",
        points: t().zip(data.trace.iter().map(|p| p[1])).collect(),
        color: BLUE,
    };
    let desired = Series {
        label: "λ1d",
        points: t().zip(data.trace.iter().map(|p| p[4])).collect(),
        color: RED,
    };
    let error = Series {
        label: "e",
        points: t().zip(data.trace.iter().map(|p| p[5])).collect(),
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
fn draw_open_loop(dir: &Path, data: &PlotData) -> Result<(), String> {
    let trace = |f: fn(&[f64; 6]) -> (f64, f64)| data.trace.iter().map(f).collect::<Vec<_>>();
    let panels = [
        (
            "response.png",
            Frame {
                caption: "Dynamic response",
                x_label: "T",
                y_label: "λ1",
            },
            Style::Line,
            trace(|p| (p[0], p[1])),
        ),
        (
            "phase.png",
            Frame {
                caption: "Phase path",
                x_label: "λ1",
                y_label: "dλ1/dT",
            },
            Style::Line,
            trace(|p| (p[1], p[2])),
        ),
        (
            "poincare.png",
            Frame {
                caption: "Poincaré map (T = k·2π/Ω)",
                x_label: "λ1",
                y_label: "dλ1/dT",
            },
            Style::Dots,
            data.strobes.iter().map(|p| (p[1], p[2])).collect(),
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
}
