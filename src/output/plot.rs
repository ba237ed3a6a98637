//! PNG plots in the style of the paper's figures, drawn with plotters.

use plotters::prelude::*;
use std::path::Path;

/// A named series of `(x, y)` points.
pub struct Series<'a> {
    pub label: &'a str,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
}

/// How to draw the series.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    Line,
    Dots,
}

/// Axis labels and caption of one plot.
pub struct Frame<'a> {
    pub caption: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
}

const SIZE: (u32, u32) = (1000, 600);

/// Draw `series` into a PNG at `path`.
pub fn draw(path: &Path, frame: &Frame, style: Style, series: &[Series]) -> Result<(), String> {
    let (x_range, y_range) = bounds(series);
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(frame.caption, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range, y_range)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(frame.x_label)
        .y_desc(frame.y_label)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 20))
        .draw()
        .map_err(|e| err(&e))?;
    for s in series {
        let color = s.color;
        let drawn = match style {
            Style::Line => chart.draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(1))),
            Style::Dots => chart.draw_series(s.points.iter().map(|&p| Circle::new(p, 2, color.filled()))),
        }
        .map_err(|e| err(&e))?;
        if series.len() > 1 {
            drawn
                .label(s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
    }
    if series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// Data bounds with a 5 % margin; a degenerate range is widened.
fn bounds(series: &[Series]) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for &(px, py) in series.iter().flat_map(|s| s.points.iter()) {
        x = (x.0.min(px), x.1.max(px));
        y = (y.0.min(py), y.1.max(py));
    }
    (pad(x), pad(y))
}

fn pad((lo, hi): (f64, f64)) -> std::ops::Range<f64> {
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    let span = (hi - lo).max(1e-9 * lo.abs().max(1.0));
    (lo - 0.05 * span)..(hi + 0.05 * span)
}
