//! `driver.csv`: what crossed the driver boundary each tick, in SI units —
//! the reading as the sensor gave it and the voltage commanded and applied —
//! written for every driver but `model` (whose readings are the trace itself).
//! This is where a rig's imperfections show: compare `stretch` with the
//! trace's `lambda1`, `volts_applied` with `volts_commanded`. Like the trace,
//! it is written by a thread of its own ([`CsvFile`]): the tick only builds
//! the rows.

use crate::driver::{ReadStatus, Reading};
use balloon_core::output::CsvFile;
use std::io;
use std::path::Path;

pub struct DriverLog {
    out: CsvFile,
    /// The first write error; the run goes on, the log reports it at the end.
    error: Option<io::Error>,
}

impl DriverLog {
    pub fn create(dir: &Path) -> io::Result<Self> {
        let header = "read_time_s,stretch,stretch_rate_per_s,dropped,volts_commanded,volts_applied";
        let out = CsvFile::create(&dir.join("driver.csv"), header)?;
        Ok(Self { out, error: None })
    }

    pub fn row(&mut self, r: &Reading, commanded: f64, applied: f64) {
        if self.error.is_some() {
            return;
        }
        let dropped = u8::from(r.status == ReadStatus::Dropped);
        self.out.push(format_args!("{},{},", r.time, r.stretch));
        if let Some(rate) = r.stretch_rate {
            self.out.push(format_args!("{rate}"));
        }
        self.out.push(format_args!(",{dropped},{commanded},{applied}"));
        if let Err(e) = self.out.end_row() {
            self.error = Some(e);
        }
    }

    /// Flush what was written; the first error, if any.
    pub fn finish(mut self) -> io::Result<()> {
        match self.error.take() {
            Some(e) => Err(e),
            None => self.out.flush(),
        }
    }
}
