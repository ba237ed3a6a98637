//! The observer that streams a run to CSV and keeps a thinned copy for plots.

use super::CsvFile;
use crate::control::metrics::PeriodErrors;
use crate::model::State;
use crate::sim::{Observer, Sample};
use std::io;
use std::path::Path;

/// Ticks between flushes of the CSV buffers to the kernel.
const FLUSH_TICKS: u64 = 4096;

/// At most this many trace points are kept in memory for the plots.
const PLOT_POINTS: u64 = 20_000;

/// The series the plots are drawn from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlotData {
    /// `(T, λ1, λ1', voltage)`, thinned to at most [`PLOT_POINTS`].
    pub trace: Vec<[f64; 4]>,
    /// `(λ1d, e)` beside each `trace` point, in closed loop.
    pub control: Vec<[f64; 2]>,
    /// `(T, λ1, λ1')` at every stroboscopic instant.
    pub strobes: Vec<[f64; 3]>,
}

/// Streams `trace.csv` (every `decimate`-th tick and the last) and `poincare.csv`.
pub struct Recorder {
    trace: CsvFile,
    poincare: CsvFile,
    decimate: u64,
    last_tick: u64,
    plot_stride: u64,
    pub plots: PlotData,
    /// λ1's range over the recorded samples.
    pub lambda_range: (f64, f64),
    /// Tracking error per period, in closed loop.
    pub errors: Option<PeriodErrors>,
}

impl Recorder {
    /// Create both CSV files in `dir` with their header rows. With `errors`
    /// (closed loop) the trace gains the controller's columns.
    pub fn create(dir: &Path, decimate: u64, last_tick: u64, errors: Option<PeriodErrors>) -> io::Result<Self> {
        let control_columns = if errors.is_some() {
            ",lambda_d,error,phi_pd,phi_ilc,safe"
        } else {
            ""
        };
        let header = format!("t,lambda1,lambda1_dot,voltage{control_columns}");
        let trace = CsvFile::create(&dir.join("trace.csv"), &header)?;
        let poincare = CsvFile::create(&dir.join("poincare.csv"), "k,t,lambda1,lambda1_dot")?;
        Ok(Self {
            trace,
            poincare,
            decimate,
            last_tick,
            plot_stride: (last_tick / PLOT_POINTS).max(1),
            plots: PlotData::default(),
            lambda_range: (f64::INFINITY, f64::NEG_INFINITY),
            errors,
        })
    }

    /// Flush both files; call at the end of a run, complete or not.
    pub fn finish(&mut self) -> io::Result<()> {
        self.trace.flush()?;
        self.poincare.flush()
    }
}

impl Observer for Recorder {
    type Error = io::Error;

    fn sample(&mut self, s: &Sample) -> io::Result<()> {
        let (l, v) = (s.state[0], s.state[1]);
        self.lambda_range = (self.lambda_range.0.min(l), self.lambda_range.1.max(l));
        let written = s.n.is_multiple_of(self.decimate) || s.n == self.last_tick;
        if written {
            self.trace.push(format_args!("{},{},{},{}", s.t, l, v, s.voltage));
        }
        let plotted = s.n.is_multiple_of(self.plot_stride);
        if plotted {
            self.plots.trace.push([s.t, l, v, s.voltage]);
        }
        if let (Some(c), Some(errors)) = (&s.control, &mut self.errors) {
            errors.record(s.t, c.error);
            if written {
                self.trace.push(format_args!(
                    ",{},{},{},{},{}",
                    c.lambda_d,
                    c.error,
                    c.phi_pd,
                    c.phi_ilc,
                    u8::from(c.safe)
                ));
            }
            if plotted {
                self.plots.control.push([c.lambda_d, c.error]);
            }
        }
        if written {
            self.trace.end_row()?;
        }
        // Hand the buffer to the kernel now and then: a process killed
        // outright (SIGKILL) loses at most the last FLUSH_TICKS ticks.
        if s.n.is_multiple_of(FLUSH_TICKS) {
            self.trace.flush()?;
            self.poincare.flush()?;
        }
        Ok(())
    }

    fn strobe(&mut self, k: u64, t: f64, x: &State) -> io::Result<()> {
        self.poincare.push(format_args!("{k},{t},{},{}", x[0], x[1]));
        self.poincare.end_row()?;
        self.plots.strobes.push([t, x[0], x[1]]);
        Ok(())
    }
}
