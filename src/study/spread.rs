//! Statistics over one key of a study (`balloon study --over plant.seed`):
//! for every point of the other keys, how the steady error spreads over that
//! key's values. A study of a noisy rig over twenty seeds then answers
//! "which gains" with how much of the answer is luck, not with one draw of
//! the noise.
//!
//! `spread.csv` has a row per point of the other keys, in run order:
//! `<other keys...>,runs,diverged,best_pct,p10_pct,median_pct,p90_pct,worst_pct`
//! (steady max error, % of A). A run that diverged, or ended without a
//! steady error, counts as an infinite error: a statistic it reaches is lost
//! and its cell is empty (the 90th percentile of twenty seeds survives one
//! lost seed, not two). Quantiles interpolate linearly between the order
//! statistics (NumPy's default). A merge of shards computes them from the
//! merged `results.csv`, so they are the same as the whole study's.

use super::grid::Grid;
use super::StudyError;
use crate::rows::Table;
use serde::Deserialize;
use std::io::Write;
use std::path::Path;

/// The file the statistics go to, beside `results.csv`.
pub const FILE: &str = "spread.csv";

/// The statistics' columns after the other keys.
const COLUMNS: [&str; 7] = [
    "runs",
    "diverged",
    "best_pct",
    "p10_pct",
    "median_pct",
    "p90_pct",
    "worst_pct",
];

/// How the steady error of one point of the other keys spreads over the
/// values of the key the statistics are taken over (% of A; infinite: lost).
#[derive(Debug, Clone, PartialEq)]
pub struct Spread {
    /// The first run of the point (its values of the other keys).
    pub run: u64,
    pub runs: usize,
    /// Runs that diverged or ended without a steady error.
    pub diverged: usize,
    pub best: f64,
    pub p10: f64,
    pub median: f64,
    pub p90: f64,
    pub worst: f64,
}

impl Spread {
    /// The statistics of the steady errors `errors` (`None`: lost).
    pub fn of(run: u64, errors: &[Option<f64>]) -> Self {
        let mut sorted: Vec<f64> = errors.iter().map(|e| e.unwrap_or(f64::INFINITY)).collect();
        sorted.sort_by(f64::total_cmp);
        Self {
            run,
            runs: errors.len(),
            diverged: errors.iter().filter(|e| e.is_none()).count(),
            best: quantile(&sorted, 0.0),
            p10: quantile(&sorted, 0.1),
            median: quantile(&sorted, 0.5),
            p90: quantile(&sorted, 0.9),
            worst: quantile(&sorted, 1.0),
        }
    }
}

/// The `q`-quantile of `sorted` (ascending, not empty), linear between the
/// order statistics; infinite values sort last and make what reaches them
/// infinite.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    if sorted[lo] == sorted[hi] {
        sorted[lo]
    } else {
        sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
    }
}

/// One row of `results.csv`, the columns the statistics read.
#[derive(Debug, Deserialize)]
struct Row {
    run: u64,
    steady_max_error_pct: Option<f64>,
    diverged: bool,
}

/// The statistics of the study of `grid` in `results` over its dimension
/// `over`, written to `dir/spread.csv`; returned in the file's order.
pub fn write(dir: &Path, grid: &Grid, over: usize, results: &Path) -> Result<Vec<Spread>, StudyError> {
    let mut groups: Vec<(u64, Vec<Option<f64>>)> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for row in Table::open(results).map_err(StudyError::Refused)?.rows::<Row>() {
        let row = row.map_err(StudyError::Refused)?;
        let key = others(grid, over, row.run);
        let at = *index.entry(key).or_insert_with(|| {
            groups.push((row.run, Vec::new()));
            groups.len() - 1
        });
        groups[at].1.push(row.steady_max_error_pct.filter(|_| !row.diverged));
    }
    let spreads: Vec<Spread> = groups.iter().map(|(run, errors)| Spread::of(*run, errors)).collect();
    let path = dir.join(FILE);
    let fault = |e: std::io::Error| StudyError::output(&path, e);
    let mut out = std::io::BufWriter::new(std::fs::File::create(&path).map_err(fault)?);
    let keys = (0..grid.dims.len())
        .filter(|&d| d != over)
        .map(|d| grid.dims[d].key.as_str());
    writeln!(out, "{}", keys.chain(COLUMNS).collect::<Vec<_>>().join(",")).map_err(fault)?;
    let cell = |v: f64| if v.is_finite() { v.to_string() } else { String::new() };
    for s in &spreads {
        let mut fields = others(grid, over, s.run);
        fields.extend([s.runs.to_string(), s.diverged.to_string()]);
        fields.extend([s.best, s.p10, s.median, s.p90, s.worst].map(cell));
        writeln!(out, "{}", fields.join(",")).map_err(fault)?;
    }
    out.flush().map_err(fault)?;
    Ok(spreads)
}

/// Run `run`'s values of every dimension but `over`, as text.
fn others(grid: &Grid, over: usize, run: u64) -> Vec<String> {
    grid.point(run)
        .into_iter()
        .enumerate()
        .filter(|&(d, _)| d != over)
        .map(|(_, v)| v.text.clone())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NumPy: np.quantile([1, 2, 3, 4, 10], [0, .1, .5, .9, 1]) =
    /// [1, 1.4, 3, 7.6, 10].
    #[test]
    fn quantiles_are_numpys_linear_ones() {
        let s = Spread::of(0, &[Some(4.0), Some(1.0), Some(10.0), Some(3.0), Some(2.0)]);
        assert_eq!((s.best, s.median, s.worst), (1.0, 3.0, 10.0));
        assert!((s.p10 - 1.4).abs() < 1e-12 && (s.p90 - 7.6).abs() < 1e-12, "{s:?}");
        assert_eq!((s.runs, s.diverged), (5, 0));
    }

    /// p90 of twenty lies between the 18th and the 19th (h = 19·0.9 =
    /// 17.1): one lost seed reaches the worst only, two reach the 90th
    /// percentile too.
    #[test]
    fn a_lost_run_is_an_infinite_error() {
        let mut errors: Vec<Option<f64>> = (1..=19).map(|e| Some(f64::from(e))).collect();
        errors.push(None);
        let one = Spread::of(0, &errors);
        assert_eq!((one.worst, one.diverged), (f64::INFINITY, 1));
        assert!((one.p90 - 18.1).abs() < 1e-12, "{one:?}");
        assert_eq!(one.median, 10.5);
        errors[18] = None;
        let two = Spread::of(0, &errors);
        assert_eq!((two.p90, two.diverged), (f64::INFINITY, 2));
    }
}
