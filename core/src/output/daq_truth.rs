//! `balloon-daq --truth FILE`: what the box's balloon did, on the clock
//! every process of the machine shares (CLOCK_MONOTONIC), so that a run
//! through the box can be judged against the balloon itself rather than
//! against what its sensor register said (`balloon truth`, docs/drivers.md).
//! The box writes it (daq/, `balloon-daq`), the application reads it
//! (src/truth.rs): the columns are defined here once.
//!
//! One row per event, `event,clock_ns,t,lambda1,lambda1_dot,volts,reading`:
//! - `state`: the balloon after each integration step (`t` its time in the
//!   model's units, λ1, dλ1/dT, and the volts it felt over the step);
//! - `write`: a setpoint landed in the DAC: `volts` at the balloon, as the
//!   driver decodes the same words (bit for bit what it logs as applied);
//! - `read`: the sensor register was read: the balloon's λ1 then, and in
//!   `reading` the λ1 the driver decodes from the words served (bit for bit
//!   the `stretch` of its `driver.csv`).
//!
//! It is written by a thread of its own ([`CsvFile`]), handed off at every
//! idle moment of the firmware, and flushed when the box stops on a signal.

use super::CsvFile;
use crate::model::State;
use std::io;
use std::path::Path;

/// The columns of the truth file; `balloon truth` reads them by name.
pub const HEADER: &str = "event,clock_ns,t,lambda1,lambda1_dot,volts,reading";

pub struct TruthLog {
    out: CsvFile,
    /// The first write error; the box goes on, and tells it when it stops.
    error: Option<io::Error>,
}

impl TruthLog {
    pub fn create(path: &Path) -> io::Result<Self> {
        Ok(Self {
            out: CsvFile::create(path, HEADER)?,
            error: None,
        })
    }

    /// The balloon at `t` (`clock_ns`) after a step under `volts`.
    pub fn state(&mut self, clock_ns: u64, t: f64, x: &State, volts: f64) {
        self.row(format_args!("state,{clock_ns},{t},{},{},{volts},", x[0], x[1]));
    }

    /// A setpoint of `volts` at the balloon landed at `clock_ns`.
    pub fn write(&mut self, clock_ns: u64, t: f64, x: &State, volts: f64) {
        self.row(format_args!("write,{clock_ns},{t},{},{},{volts},", x[0], x[1]));
    }

    /// The sensor was read at `clock_ns`, and served as `reading`.
    pub fn read(&mut self, clock_ns: u64, t: f64, x: &State, volts: f64, reading: f64) {
        self.row(format_args!("read,{clock_ns},{t},{},{},{volts},{reading}", x[0], x[1]));
    }

    fn row(&mut self, args: std::fmt::Arguments) {
        if self.error.is_some() {
            return;
        }
        self.out.push(args);
        if let Err(e) = self.out.end_row() {
            self.error = Some(e);
        }
    }

    /// Hand the rows so far to the writer (the firmware is idle).
    pub fn hand_off(&mut self) {
        if self.error.is_none() {
            if let Err(e) = self.out.hand_off() {
                self.error = Some(e);
            }
        }
    }

    /// Flush everything; the first error, if any.
    pub fn finish(mut self) -> io::Result<()> {
        match self.error.take() {
            Some(e) => Err(e),
            None => self.out.flush(),
        }
    }
}
