//! PNG plots in the style of the paper's figures, drawn with plotters.
//!
//! Text is drawn with a font built into the binary (DejaVu Sans, under
//! `font/` with its licence) through plotters' `ab_glyph` renderer, rather
//! than looked up with fontconfig: the plots need no system library, no
//! `-dev` package to build and no installed font, on any machine.

mod latency;
mod run;

pub use latency::latency;
pub use run::draw_run;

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

/// The built-in font, registered under the one family the plots use.
static SANS: &[u8] = include_bytes!("font/DejaVuSans.ttf");

/// Register [`SANS`] as "sans-serif" (once per process).
fn register_font() -> Result<(), String> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, SANS).is_ok());
    ok.then_some(())
        .ok_or_else(|| "the built-in font cannot be read".to_string())
}

/// A shaded band `(x, low, high)` behind the series of the same index.
pub type Band = Vec<(f64, f64, f64)>;

/// Draw `series` into a PNG at `path`.
pub fn draw(path: &Path, frame: &Frame, style: Style, series: &[Series]) -> Result<(), String> {
    draw_with_bands(path, frame, style, series, &[])
}

/// Draw `series` into a PNG at `path`, each over its band of `bands` (the
/// same index; fewer bands than series leave the rest without), shaded in
/// the series' colour: a spread, not one run.
pub fn draw_with_bands(
    path: &Path,
    frame: &Frame,
    style: Style,
    series: &[Series],
    bands: &[Band],
) -> Result<(), String> {
    register_font()?;
    let band_edges = bands.iter().flatten().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]);
    let (x_range, y_range) = bounds(series.iter().flat_map(|s| s.points.iter().copied()).chain(band_edges));
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    png(path, SIZE, |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(root)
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
        for (band, s) in bands.iter().zip(series) {
            let outline: Vec<(f64, f64)> = band
                .iter()
                .map(|&(x, _, hi)| (x, hi))
                .chain(band.iter().rev().map(|&(x, lo, _)| (x, lo)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(outline, s.color.mix(0.2).filled())))
                .map_err(|e| err(&e))?;
        }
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
            draw_legend(&mut chart).map_err(|e| err(&e))?;
        }
        Ok(())
    })
}

/// The legend as every plot draws it: on a white box with a black border,
/// in 16 px text.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
}

/// Data bounds with a 5 % margin; a degenerate range is widened.
fn bounds(points: impl Iterator<Item = (f64, f64)>) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for (px, py) in points {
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

/// One cell of a heat map on a regular grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatCell {
    pub x: f64,
    pub y: f64,
    /// The colour's value; `None` draws the cell grey (no value: diverged).
    pub value: Option<f64>,
    /// Whether the cell belongs to the outlined region.
    pub outlined: bool,
}

/// A viridis-like colour for `u` in [0, 1].
fn colour(u: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let u = u.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (u.floor() as usize).min(STOPS.len() - 2);
    let f = u - i as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// The smallest spacing between distinct values, or 1 for a single value.
fn spacing(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.dedup();
    let min = v.windows(2).map(|w| w[1] - w[0]).fold(f64::INFINITY, f64::min);
    if min.is_finite() {
        min
    } else {
        1.0
    }
}

/// A heat map of `cells` with a colour bar; the border of the outlined region
/// is drawn in black.
pub fn heat_map(path: &Path, caption: &str, x_label: &str, y_label: &str, cells: &[HeatCell]) -> Result<(), String> {
    let panel = Panel {
        title: caption.to_string(),
        cells: cells.to_vec(),
    };
    heat_maps(path, "", (x_label, y_label), &[panel], 1)
}

/// One heat map among small multiples.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub cells: Vec<HeatCell>,
}

/// Small multiples: a heat map per panel, `cols` to a row, on one colour
/// scale (one bar), under `caption`.
pub fn heat_maps(
    path: &Path,
    caption: &str,
    (x_label, y_label): (&str, &str),
    panels: &[Panel],
    cols: usize,
) -> Result<(), String> {
    register_font()?;
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let values = panels.iter().flat_map(|p| p.cells.iter().filter_map(|c| c.value));
    let (v_lo, v_hi) = values.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    let v_range = if v_lo <= v_hi {
        (v_lo, v_hi.max(v_lo + 1e-9))
    } else {
        (0.0, 1.0)
    };
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(cols).max(1);
    let single = panels.len() == 1;
    let (w, h) = if single {
        (860, 800)
    } else {
        (cols as u32 * 420, rows as u32 * 380 + 50)
    };
    png(path, (w + 140, h), |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let (main, bar) = root.split_horizontally(w);
        let main = if caption.is_empty() {
            main
        } else {
            main.titled(caption, ("sans-serif", 24)).map_err(|e| err(&e))?
        };
        for (area, panel) in main.split_evenly((rows, cols)).iter().zip(panels) {
            let size = if single { 20 } else { 16 };
            draw_panel(area, panel, size, x_label, y_label, v_range).map_err(|e| err(&e))?;
        }
        colour_bar(&bar, v_range).map_err(|e| err(&e))?;
        Ok(())
    })
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Draw a picture of `size` with `draw` and write it to `path` as a PNG.
///
/// plotters draws into memory and the `png` crate encodes it: plotters' own
/// file output goes through the `image` crate (and its JPEG decoder), the
/// longest of the plotting dependencies to build, for PNGs alone
/// (docs/build-profile.md).
fn png(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> Result<(), String>) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| err(&e))?;
    }
    let file = std::fs::File::create(path).map_err(|e| err(&e))?;
    let mut encoder = ::png::Encoder::new(std::io::BufWriter::new(file), size.0, size.1);
    encoder.set_color(::png::ColorType::Rgb);
    encoder.set_depth(::png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| err(&e))?;
    writer.write_image_data(&pixels).map_err(|e| err(&e))?;
    writer.finish().map_err(|e| err(&e))
}
type DrawResult = Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

/// One heat map in `area`, coloured over `v_range`, its outlined region's
/// border in black.
fn draw_panel(area: &Area, panel: &Panel, size: u32, x_label: &str, y_label: &str, v_range: (f64, f64)) -> DrawResult {
    let cells = &panel.cells;
    let dx = spacing(cells.iter().map(|c| c.x).collect());
    let dy = spacing(cells.iter().map(|c| c.y).collect());
    let (x_lo, x_hi) = cells
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.x), b.max(c.x)));
    let (y_lo, y_hi) = cells
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.y), b.max(c.y)));
    let (v_lo, v_hi) = v_range;
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", size))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(
            (x_lo - dx / 2.0)..(x_hi + dx / 2.0),
            (y_lo - dy / 2.0)..(y_hi + dy / 2.0),
        )?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", size))
        .draw()?;
    let rect = |c: &HeatCell| [(c.x - dx / 2.0, c.y - dy / 2.0), (c.x + dx / 2.0, c.y + dy / 2.0)];
    chart.draw_series(cells.iter().map(|c| {
        let fill = c
            .value
            .map_or(RGBColor(150, 150, 150), |v| colour((v - v_lo) / (v_hi - v_lo)));
        Rectangle::new(rect(c), fill.filled())
    }))?;
    // The outline: every edge between an outlined cell and one that is not.
    let inside = |x: f64, y: f64| {
        cells
            .iter()
            .any(|c| c.outlined && (c.x - x).abs() < dx / 4.0 && (c.y - y).abs() < dy / 4.0)
    };
    let mut edges = Vec::new();
    for c in cells.iter().filter(|c| c.outlined) {
        let (l, r, b, t) = (c.x - dx / 2.0, c.x + dx / 2.0, c.y - dy / 2.0, c.y + dy / 2.0);
        for (nx, ny, a, z) in [
            (c.x - dx, c.y, (l, b), (l, t)),
            (c.x + dx, c.y, (r, b), (r, t)),
            (c.x, c.y - dy, (l, b), (r, b)),
            (c.x, c.y + dy, (l, t), (r, t)),
        ] {
            if !inside(nx, ny) {
                edges.push(PathElement::new(vec![a, z], BLACK.stroke_width(3)));
            }
        }
    }
    chart.draw_series(edges)?;
    Ok(())
}

/// The colour scale of `v_range`, bottom to top.
fn colour_bar(area: &Area, (v_lo, v_hi): (f64, f64)) -> DrawResult {
    let mut scale = ChartBuilder::on(area)
        .margin_top(60)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, v_lo..v_hi)?;
    scale
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style(("sans-serif", 14))
        .draw()?;
    let steps = 100;
    scale.draw_series((0..steps).map(|i| {
        let (a, b) = (i as f64 / steps as f64, (i + 1) as f64 / steps as f64);
        let (lo, hi) = (v_lo + a * (v_hi - v_lo), v_lo + b * (v_hi - v_lo));
        Rectangle::new([(0.0, lo), (1.0, hi)], colour(a).filled())
    }))?;
    Ok(())
}
