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
use super::spread::Spread;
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
    let points = read(grid, results)?;
    let layout = Layout {
        stem: "study",
        caption: "log10 steady max error, % of A (outline: error < A; grey: diverged)".into(),
        over: None,
    };
    let drawn = match numeric(grid, None)[..] {
        [] => Err("no key of the grid holds numbers: nothing to plot".to_string()),
        [x] => lines(dir, grid, x, &points),
        [.., x, y] => heat_maps(dir, grid, x, y, &points, &layout),
    };
    Ok(drawn)
}

/// Draw the statistics over the dimension `over` ([`spread`](super::spread))
/// into `dir`: over two numeric keys of the others, heat maps of the 90th
/// percentile (outlined where it is below A); over one, the median as a
/// line in the band from the 10th to the 90th percentile, one per
/// combination of the rest. Returns the files written, or why there is none.
pub fn draw_spread(dir: &Path, grid: &Grid, over: usize, spreads: &[Spread]) -> Result<Vec<PathBuf>, String> {
    let key = &grid.dims[over].key;
    match numeric(grid, Some(over))[..] {
        [] => Err(format!("no key of the grid but {key} holds numbers: no spread to plot")),
        [x] => bands(dir, grid, x, over, spreads),
        [.., x, y] => {
            let points: Vec<Point> = spreads
                .iter()
                .map(|s| Point {
                    run: s.run,
                    pct: s.p90.is_finite().then_some(s.p90),
                    stable: s.p90 < 100.0,
                })
                .collect();
            let layout = Layout {
                stem: "spread",
                caption: format!(
                    "log10 90th percentile over {key} of the steady max error, % of A (outline: < A; grey: lost)"
                ),
                over: Some(over),
            };
            heat_maps(dir, grid, x, y, &points, &layout)
        }
    }
}

/// The dimensions whose every value is a number, `over` left out.
fn numeric(grid: &Grid, over: Option<usize>) -> Vec<usize> {
    (0..grid.dims.len())
        .filter(|&d| Some(d) != over && grid.dims[d].values.iter().all(|v| v.number().is_some()))
        .collect()
}

/// What a set of heat maps is of: its files' stem (`study.png`,
/// `study-2.png`, ...), its caption, and the dimension its values were
/// taken over (not a panel's).
struct Layout {
    stem: &'static str,
    caption: String,
    over: Option<usize>,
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

fn heat_maps(
    dir: &Path,
    grid: &Grid,
    x: usize,
    y: usize,
    points: &[Point],
    layout: &Layout,
) -> Result<Vec<PathBuf>, String> {
    let axes: Vec<usize> = [x, y].into_iter().chain(layout.over).collect();
    let groups = facets(grid, &axes, points);
    let last = (0..grid.dims.len()).rev().find(|d| !axes.contains(d));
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
                    value: p.pct.and_then(log_pct),
                    outlined: p.stable,
                })
                .collect(),
        })
        .collect();
    let mut written = Vec::new();
    for (n, panels) in panels.chunks(page).enumerate() {
        let path = if pages == 1 {
            dir.join(format!("{}.png", layout.stem))
        } else {
            dir.join(format!("{}-{}.png", layout.stem, n + 1))
        };
        plot::heat_maps(
            &path,
            &layout.caption,
            (&grid.dims[x].key, &grid.dims[y].key),
            panels,
            cols,
        )?;
        written.push(path);
    }
    Ok(written)
}

/// The colours of the lines of one plot, in turn.
const COLOURS: [plotters::style::RGBColor; 6] = [
    plotters::style::RGBColor(31, 119, 180),
    plotters::style::RGBColor(214, 39, 40),
    plotters::style::RGBColor(44, 160, 44),
    plotters::style::RGBColor(148, 103, 189),
    plotters::style::RGBColor(255, 127, 14),
    plotters::style::RGBColor(23, 190, 207),
];

/// `points` grouped into the lines over dimension `x` (and `over`'s, not a
/// line's), or why there are too many for one plot.
fn line_groups(grid: &Grid, axes: &[usize], points: &[Point]) -> Result<Vec<(String, Vec<Point>)>, String> {
    let groups = facets(grid, axes, points);
    if groups.len() > MAX_LINES {
        return Err(format!(
            "{} lines are too many for one plot (at most {MAX_LINES}): plot a slice of the study",
            groups.len()
        ));
    }
    Ok(groups)
}

/// log10 of a positive, finite error (% of A); `None` draws nothing.
fn log_pct(pct: f64) -> Option<f64> {
    (pct > 0.0 && pct.is_finite()).then(|| pct.log10())
}

fn bands(dir: &Path, grid: &Grid, x: usize, over: usize, spreads: &[Spread]) -> Result<Vec<PathBuf>, String> {
    let by_run: std::collections::HashMap<u64, &Spread> = spreads.iter().map(|s| (s.run, s)).collect();
    // Each point by its first run, for the grouping into lines; the
    // figures come from `by_run`.
    let points: Vec<Point> = spreads
        .iter()
        .map(|s| Point {
            run: s.run,
            pct: None,
            stable: false,
        })
        .collect();
    let groups = line_groups(grid, &[x, over], &points)?;
    let value = |p: &Point| grid.point(p.run)[x].number().map(|v| (v, by_run[&p.run]));
    let series: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(n, (title, pts))| Series {
            label: if title.is_empty() { "median" } else { title },
            points: pts
                .iter()
                .filter_map(|p| {
                    let (v, s) = value(p)?;
                    Some((v, log_pct(s.median)?))
                })
                .collect(),
            color: COLOURS[n % COLOURS.len()],
        })
        .collect();
    let bands: Vec<plot::Band> = groups
        .iter()
        .map(|(_, pts)| {
            pts.iter()
                .filter_map(|p| {
                    let (v, s) = value(p)?;
                    Some((v, log_pct(s.p10)?, log_pct(s.p90)?))
                })
                .collect()
        })
        .collect();
    let path = dir.join("spread.png");
    let caption = format!(
        "steady max error over {}: median, band 10th to 90th percentile (lost points left out)",
        grid.dims[over].key
    );
    let frame = Frame {
        caption: &caption,
        x_label: &grid.dims[x].key,
        y_label: "log10 steady max error, % of A",
    };
    plot::draw_with_bands(&path, &frame, Style::Line, &series, &bands)?;
    Ok(vec![path])
}

fn lines(dir: &Path, grid: &Grid, x: usize, points: &[Point]) -> Result<Vec<PathBuf>, String> {
    let groups = line_groups(grid, &[x], points)?;
    let series: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(n, (title, pts))| Series {
            label: if title.is_empty() { "steady error" } else { title },
            points: pts
                .iter()
                .filter_map(|p| {
                    let value = grid.point(p.run)[x].number()?;
                    Some((value, log_pct(p.pct?)?))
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
