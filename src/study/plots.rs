//! The plots of a complete study, from its `results.csv`: log10 of the
//! steady error (percent of A) with the stable region (error < A) outlined.
//!
//! The last two keys of the grid that hold numbers are the axes (for
//! kind × Kp × Kd, the Fig. 5 map); every other key makes the small
//! multiples, one panel per combination of its values: a row per value of
//! the keys before the last, a column per value of the last (up to six;
//! four columns beyond), at most six rows to a page (`study-1.png`, ...). A
//! grid with one numeric key is drawn as lines over it, one per combination
//! of the others.

use super::grid::Grid;
use super::StudyError;
use crate::plot::{self, Frame, HeatCell, Panel, Series, Style};
use crate::rows::Table;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Rows of panels on one page of small multiples.
const ROWS: usize = 6;
/// The most pages drawn; beyond that a study is better plotted in slices.
const MAX_PAGES: usize = 16;
/// The most lines on one line plot.
const MAX_LINES: usize = 12;

/// One run as the plots need it: a row of `results.csv`, the columns the
/// plots read.
#[derive(Debug, Clone, Copy, Deserialize)]
struct Point {
    run: u64,
    #[serde(rename = "steady_max_error_pct")]
    pct: Option<f64>,
    stable: bool,
}

/// Draw the plots of the study of `grid` whose rows are in `results`, into
/// `dir`. Returns the files written, or why there is none.
pub fn draw(dir: &Path, grid: &Grid, results: &Path) -> Result<Result<Vec<PathBuf>, String>, StudyError> {
    let numeric: Vec<usize> = (0..grid.dims.len())
        .filter(|&d| grid.dims[d].values.iter().all(|v| v.number().is_some()))
        .collect();
    let points = read(grid, results)?;
    let drawn = match numeric[..] {
        [] => Err("no key of the grid holds numbers: nothing to plot".to_string()),
        [x] => lines(dir, grid, x, &points),
        [.., x, y] => heat_maps(dir, grid, x, y, &points),
    };
    Ok(drawn)
}

fn read(grid: &Grid, results: &Path) -> Result<Vec<Point>, StudyError> {
    let mut points = Vec::with_capacity(grid.len().min(1 << 24) as usize);
    for point in Table::open(results).map_err(StudyError::Refused)?.rows() {
        points.push(point.map_err(StudyError::Refused)?);
    }
    Ok(points)
}

/// The values of every dimension but `axes`, for run `run`, as a title.
fn facet(grid: &Grid, axes: &[usize], run: u64) -> String {
    grid.dims
        .iter()
        .zip(grid.point(run))
        .enumerate()
        .filter(|(d, _)| !axes.contains(d))
        .map(|(_, (dim, v))| format!("{} = {}", dim.key, v.text))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Group `points` by their facet, in run order of each facet's first run.
fn facets(grid: &Grid, axes: &[usize], points: &[Point]) -> Vec<(String, Vec<Point>)> {
    let mut groups: Vec<(String, Vec<Point>)> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for p in points {
        let title = facet(grid, axes, p.run);
        let at = *index.entry(title.clone()).or_insert_with(|| {
            groups.push((title, Vec::new()));
            groups.len() - 1
        });
        groups[at].1.push(*p);
    }
    groups
}

fn heat_maps(dir: &Path, grid: &Grid, x: usize, y: usize, points: &[Point]) -> Result<Vec<PathBuf>, String> {
    let groups = facets(grid, &[x, y], points);
    let last = (0..grid.dims.len()).rev().find(|d| ![x, y].contains(d));
    let cols = match last.map(|d| grid.dims[d].values.len()) {
        Some(n) if n <= 6 => n,
        Some(_) => 4,
        None => 1,
    };
    let page = cols * ROWS;
    let pages = groups.len().div_ceil(page);
    if pages > MAX_PAGES {
        return Err(format!(
            "{} small multiples are too many to draw (at most {}): plot a slice of the study",
            groups.len(),
            page * MAX_PAGES
        ));
    }
    let number = |d: usize, run: u64| grid.point(run)[d].number().unwrap_or(f64::NAN);
    let panels: Vec<Panel> = groups
        .iter()
        .map(|(title, pts)| Panel {
            title: title.clone(),
            cells: pts
                .iter()
                .map(|p| HeatCell {
                    x: number(x, p.run),
                    y: number(y, p.run),
                    value: p.pct.filter(|&e| e > 0.0).map(f64::log10),
                    outlined: p.stable,
                })
                .collect(),
        })
        .collect();
    let caption = "log10 steady max error, % of A (outline: error < A; grey: diverged)";
    let mut written = Vec::new();
    for (n, panels) in panels.chunks(page).enumerate() {
        let path = if pages == 1 {
            dir.join("study.png")
        } else {
            dir.join(format!("study-{}.png", n + 1))
        };
        plot::heat_maps(&path, caption, (&grid.dims[x].key, &grid.dims[y].key), panels, cols)?;
        written.push(path);
    }
    Ok(written)
}

fn lines(dir: &Path, grid: &Grid, x: usize, points: &[Point]) -> Result<Vec<PathBuf>, String> {
    let groups = facets(grid, &[x], points);
    if groups.len() > MAX_LINES {
        return Err(format!(
            "{} lines are too many for one plot (at most {MAX_LINES}): plot a slice of the study",
            groups.len()
        ));
    }
    const COLOURS: [plotters::style::RGBColor; 6] = [
        plotters::style::RGBColor(31, 119, 180),
        plotters::style::RGBColor(214, 39, 40),
        plotters::style::RGBColor(44, 160, 44),
        plotters::style::RGBColor(148, 103, 189),
        plotters::style::RGBColor(255, 127, 14),
        plotters::style::RGBColor(23, 190, 207),
    ];
    let series: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(n, (title, pts))| Series {
            label: if title.is_empty() { "steady error" } else { title },
            points: pts
                .iter()
                .filter_map(|p| {
                    let value = grid.point(p.run)[x].number()?;
                    Some((value, p.pct.filter(|&e| e > 0.0)?.log10()))
                })
                .collect(),
            color: COLOURS[n % COLOURS.len()],
        })
        .collect();
    let path = dir.join("study.png");
    let frame = Frame {
        caption: "steady max error (diverged runs left out)",
        x_label: &grid.dims[x].key,
        y_label: "log10 steady max error, % of A",
    };
    plot::draw(&path, &frame, Style::Line, &series)?;
    Ok(vec![path])
}
