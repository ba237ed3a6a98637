//! `balloon latency`'s plot: the two wake-up latencies' histograms on one
//! plot, both axes on a log scale (the body of a few µs and a tail of
//! milliseconds on one axis; the tail that decides a verdict is a few
//! samples in thousands), with the deadline drawn across them.

use super::{png, register_font, SIZE};
use crate::latency::{duration, Report, Tally};
use plotters::prelude::*;
use std::path::Path;

/// The first bin: 0 to 1 µs.
const FIRST_BIN_NS: u64 = 1_000;
/// Each bin 5 % wider than the one before: about 190 bins from 1 µs to 10 ms.
const BIN_RATIO: f64 = 1.05;

/// Draw `timed` and `event` (the tallies `report` was made of) into a PNG at `path`.
pub fn latency(path: &Path, report: &Report, timed: &Tally, event: &Tally) -> Result<(), String> {
    register_font()?;
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let series = [
        (
            "timed sleep",
            timed.log_bins(FIRST_BIN_NS, BIN_RATIO),
            RGBColor(31, 119, 180),
        ),
        (
            "iceoryx2 event",
            event.log_bins(FIRST_BIN_NS, BIN_RATIO),
            RGBColor(255, 127, 14),
        ),
    ];
    let top = series.iter().flat_map(|s| s.1.iter().map(|b| b.2)).max().unwrap_or(1) as f64;
    let us = |ns: u64| ns as f64 / 1e3;
    // The first bin starts at 0, which a log axis has not: it is drawn from 0.5 µs.
    let x_min = 0.5;
    let widest = report.timed.max_ns.max(report.event.max_ns).max(report.deadline_ns);
    let x_max = us(widest) * 1.5;
    png(path, SIZE, |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let caption = format!(
            "wake-up latency at {} Hz, priority {}: {} wake-ups each",
            report.rate_hz, report.priority, report.ticks
        );
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 24))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((x_min..x_max).log_scale(), (0.5..top * 2.0).log_scale())
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("latency, µs")
            .y_desc("wake-ups per bin (bins 5 % wide)")
            .x_label_formatter(&|v| format!("{v}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 20))
            .draw()
            .map_err(|e| err(&e))?;
        for (label, bins, color) in &series {
            let color = *color;
            chart
                .draw_series(bins.iter().map(|&(low, high, n)| {
                    Rectangle::new(
                        [(us(low).max(x_min), 0.5), (us(high + 1), n as f64)],
                        color.mix(0.6).filled(),
                    )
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
        super::draw_legend(&mut chart).map_err(|e| err(&e))?;
        Ok(())
    })
}
