//! `balloon latency`'s plot: the two wake-up latencies' histograms on one
//! axis, counts on a log scale (the tail that decides a verdict is a few
//! samples in thousands), with the deadline drawn across them.

use super::{register_font, SIZE};
use crate::latency::{duration, Report, Tally};
use plotters::prelude::*;
use std::path::Path;

/// Bins across the widest latency, about (a few µs each at 1 ms).
const BINS: u64 = 300;

/// Draw `timed` and `event` (the tallies `report` was made of) into a PNG at `path`.
pub fn latency(path: &Path, report: &Report, timed: &Tally, event: &Tally) -> Result<(), String> {
    register_font()?;
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let widest = report.timed.max_ns.max(report.event.max_ns).max(report.deadline_ns);
    // Bins of whole 100 ns, so that the axis reads in round µs.
    let width = (widest / BINS).div_ceil(100).max(1) * 100;
    let series = [
        ("timed sleep", timed.bins(width), RGBColor(31, 119, 180)),
        ("iceoryx2 event", event.bins(width), RGBColor(255, 127, 14)),
    ];
    let top = series.iter().flat_map(|s| s.1.iter().map(|b| b.1)).max().unwrap_or(1) as f64;
    let us = |ns: u64| ns as f64 / 1e3;
    let x_max = us(widest + width) * 1.05;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let caption = format!(
        "wake-up latency at {} Hz, priority {}: {} wake-ups each",
        report.rate_hz, report.priority, report.ticks
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..x_max, (0.5..top * 2.0).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("latency, µs")
        .y_desc("wake-ups per bin")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 20))
        .draw()
        .map_err(|e| err(&e))?;
    for (label, bins, color) in &series {
        let color = *color;
        chart
            .draw_series(bins.iter().map(|&(low, n)| {
                Rectangle::new([(us(low), 0.5), (us(low + width), n as f64)], color.mix(0.6).filled())
            }))
            .map_err(|e| err(&e))?
            .label(*label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.filled()));
    }
    let deadline = us(report.deadline_ns);
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(deadline, 0.5), (deadline, top * 2.0)],
            RED.stroke_width(2),
        )))
        .map_err(|e| err(&e))?
        .label(format!("deadline, {}", duration(report.deadline_ns)))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}
