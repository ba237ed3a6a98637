//! `replay`: a recorded run played back as measurements, so a controller can
//! be exercised with no plant. It plays the `lambda1` and `lambda1_dot`
//! columns of a `trace.csv` written with every tick (`output.decimate = 1`),
//! one row per read; the commands it receives are what the plant's trace and
//! `driver.csv` record. Played in lockstep, a controller that answered the
//! original run answers the replay with the same commands bit for bit (the
//! trace's numbers round-trip exactly, and they cross the unit boundary as
//! the original readings did).

use super::{Driver, DriverError, ReadStatus, Reading};
use balloon_core::units::Scales;
use std::path::Path;

/// A replay file that cannot be played: `file:line: what is wrong`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ReplayError(String);

pub struct Replay {
    /// `(t, λ1, λ1')` per tick, dimensionless.
    rows: Vec<[f64; 3]>,
    next: usize,
    scales: Scales,
    safe_volts: f64,
}

/// The columns a replay needs.
const COLUMNS: [&str; 3] = ["t", "lambda1", "lambda1_dot"];

impl Replay {
    /// Read and check `path` for a run of `ticks` ticks of `tick`: the
    /// columns are there, every value is a finite number, row n is at
    /// `T = n·tick`, and there are at least `ticks + 1` rows (rows after
    /// those are not read; blank lines and a byte-order mark are skipped).
    pub fn open(path: &Path, tick: f64, ticks: u64, scales: Scales, safe_volts: f64) -> Result<Self, ReplayError> {
        let name = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| ReplayError(format!("cannot read {name}: {e}")))?;
        let mut lines = text.strip_prefix('\u{feff}').unwrap_or(&text).lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
        let mut index = [0; 3];
        for (slot, column) in index.iter_mut().zip(COLUMNS) {
            *slot = header.iter().position(|h| *h == column).ok_or_else(|| {
                ReplayError(format!(
                    "{name}:1: no column `{column}` (a replay needs {}; the header is `{}`)",
                    COLUMNS.join(", "),
                    header.join(",")
                ))
            })?;
        }
        let needed = ticks as usize + 1;
        let mut rows = Vec::with_capacity(needed);
        for (i, line) in lines.enumerate() {
            let line_no = i + 2;
            if rows.len() == needed {
                break;
            }
            if line.trim().is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let mut row = [0.0; 3];
            for ((value, &at), column) in row.iter_mut().zip(&index).zip(COLUMNS) {
                let field = fields.get(at).copied().unwrap_or("");
                *value = field.parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| {
                    ReplayError(format!(
                        "{name}:{line_no}: `{column}` = `{field}` is not a finite number"
                    ))
                })?;
            }
            let expected = rows.len() as f64 * tick;
            if (row[0] - expected).abs() > 1e-6 * tick {
                return Err(ReplayError(format!(
                    "{name}:{line_no}: t = {} where tick {} of run.tick = {tick} is at {expected}: the trace must hold every tick (output.decimate = 1) of a run with the same run.tick",
                    row[0],
                    rows.len()
                )));
            }
            rows.push(row);
        }
        if rows.len() < needed {
            return Err(ReplayError(format!(
                "{name}: {} rows (ticks 0 to {}), the scene needs {needed} (run.duration / run.tick + 1): shorten run.duration or record a longer run",
                rows.len(),
                rows.len().saturating_sub(1),
            )));
        }
        Ok(Self {
            rows,
            next: 0,
            scales,
            safe_volts,
        })
    }
}

impl Driver for Replay {
    fn activate(&mut self) -> Result<(), DriverError> {
        self.write(self.safe_volts).map(|_| ())
    }

    fn read(&mut self) -> Result<Reading, DriverError> {
        let [t, lambda1, lambda1_dot] = *self
            .rows
            .get(self.next)
            .ok_or_else(|| DriverError::Device(format!("the replay ended after {} ticks", self.rows.len())))?;
        self.next += 1;
        Ok(Reading {
            stretch: lambda1,
            stretch_rate: Some(self.scales.rate_to_si(lambda1_dot)),
            time: self.scales.to_seconds(t),
            status: ReadStatus::Fresh,
        })
    }

    /// Nothing to drive: the command is taken as applied.
    fn write(&mut self, volts: f64) -> Result<f64, DriverError> {
        Ok(volts)
    }

    fn deactivate(&mut self) -> Result<f64, DriverError> {
        self.write(self.safe_volts)
    }
}
