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
        // Read with the csv crate (quoted fields too), each field trimmed;
        // rows may be short (a missing field is named below, not a
        // count of fields). The crate does not skip a byte-order mark.
        let mut reader = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(text.strip_prefix('\u{feff}').unwrap_or(&text).as_bytes());
        let unreadable = |e: csv::Error| ReplayError(format!("{name}: {e}"));
        let header: Vec<String> = reader.headers().map_err(unreadable)?.iter().map(String::from).collect();
        let mut index = [0; 3];
        for (slot, column) in index.iter_mut().zip(COLUMNS) {
            *slot = header.iter().position(|h| h == column).ok_or_else(|| {
                ReplayError(format!(
                    "{name}:1: no column `{column}` (a replay needs {}; the header is `{}`)",
                    COLUMNS.join(", "),
                    header.join(",")
                ))
            })?;
        }
        let needed = usize::try_from(ticks).map_or(usize::MAX, |t| t.saturating_add(1));
        // Room for the rows the file can hold, not for the rows the scene
        // asks for: a scene of 1e10 ticks must be refused by the count
        // below, not abort the plant in an allocation of 240 GB.
        let mut rows = Vec::with_capacity(needed.min(text.len() / 6));
        let mut records = reader.records();
        while rows.len() < needed {
            let Some(record) = records.next() else { break };
            let record = record.map_err(unreadable)?;
            let line_no = record.position().map_or(0, csv::Position::line);
            // A blank line (or one of blanks only): one empty field.
            if record.len() == 1 && record[0].is_empty() {
                continue;
            }
            let mut row = [0.0; 3];
            for ((value, &at), column) in row.iter_mut().zip(&index).zip(COLUMNS) {
                let field = record.get(at).unwrap_or("");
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const TICK: f64 = 0.25;
    const TICKS: u64 = 12;
    const SCALES: Scales = Scales {
        seconds: 1e-3,
        volts: 1e3,
    };

    /// A trace of `rows` ticks as the plant writes it, with a column a
    /// replay does not read.
    fn trace(rows: u64) -> String {
        let mut text = String::from("t,lambda1,lambda1_dot,voltage\n");
        for n in 0..rows {
            let t = n as f64 * TICK;
            text.push_str(&format!("{t},{},{},0.1\n", 1.8 + 0.01 * t.sin(), 0.01 * t.cos()));
        }
        text
    }

    fn open(text: &str, ticks: u64) -> Result<Replay, ReplayError> {
        let dir = std::env::temp_dir().join(format!("balloon-replay-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{:?}.csv", std::thread::current().id()));
        std::fs::write(&path, text).unwrap();
        let replay = Replay::open(&path, TICK, ticks, SCALES, 0.0);
        let _ = std::fs::remove_file(&path);
        replay
    }

    /// One edit of a good trace: a line dropped, doubled or replaced, a
    /// field replaced, the file cut at a byte.
    #[derive(Debug, Clone)]
    enum Edit {
        Drop(usize),
        Double(usize),
        Line(usize, String),
        Field(usize, usize, String),
        Cut(usize),
    }

    fn edit() -> impl Strategy<Value = Edit> {
        let token = prop_oneof![
            any::<f64>().prop_map(|v| format!("{v:e}")),
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just("-1e400".to_string()),
            Just("\u{feff}".to_string()),
            Just("".to_string()),
            "[ -~]{0,10}",
            "\\PC{0,10}",
        ];
        prop_oneof![
            (0..20usize).prop_map(Edit::Drop),
            (0..20usize).prop_map(Edit::Double),
            (0..20usize, token.clone()).prop_map(|(l, t)| Edit::Line(l, t)),
            (0..20usize, 0..5usize, token).prop_map(|(l, f, t)| Edit::Field(l, f, t)),
            (0..600usize).prop_map(Edit::Cut),
        ]
    }

    fn apply(text: &str, edit: &Edit) -> String {
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let at = |l: usize| l % lines.len().max(1);
        match edit {
            Edit::Drop(l) if !lines.is_empty() => {
                lines.remove(at(*l));
            }
            Edit::Double(l) if !lines.is_empty() => {
                let line = lines[at(*l)].clone();
                lines.insert(at(*l), line);
            }
            Edit::Line(l, t) if !lines.is_empty() => {
                let i = at(*l);
                lines[i] = t.clone();
            }
            Edit::Field(l, f, t) if !lines.is_empty() => {
                let i = at(*l);
                let mut fields: Vec<String> = lines[i].split(',').map(String::from).collect();
                let j = f % fields.len();
                fields[j] = t.clone();
                lines[i] = fields.join(",");
            }
            Edit::Cut(b) => {
                let mut cut = (*b).min(text.len());
                while !text.is_char_boundary(cut) {
                    cut -= 1;
                }
                return text[..cut].to_string();
            }
            _ => {}
        }
        lines.iter().map(|l| format!("{l}\n")).collect()
    }

    /// What a replay that opened plays: `ticks + 1` finite readings at
    /// their ticks, then a device error, never a panic or a NaN.
    fn assert_plays(mut replay: Replay, ticks: u64) -> Result<(), TestCaseError> {
        for n in 0..=ticks {
            let r = replay
                .read()
                .map_err(|e| TestCaseError::fail(format!("tick {n}: {e}")))?;
            prop_assert!(r.stretch.is_finite() && r.stretch_rate.is_some_and(f64::is_finite));
            prop_assert!((r.time - SCALES.to_seconds(n as f64 * TICK)).abs() <= 1e-6 * TICK * SCALES.seconds);
        }
        prop_assert!(replay.read().is_err());
        Ok(())
    }

    #[test]
    fn a_good_trace_plays_its_rows_and_a_short_one_is_refused_with_its_count() {
        let replay = open(&trace(TICKS + 1), TICKS).unwrap();
        assert_plays(replay, TICKS).unwrap();
        let e = open(&trace(TICKS), TICKS).err().unwrap().to_string();
        assert!(e.contains(": 12 rows (ticks 0 to 11), the scene needs 13"), "{e}");
    }

    /// Found while writing the fuzzing below: the rows were allocated for
    /// the scene before the file was read, and a scene of the most ticks
    /// allowed (1e10) aborted the plant in that allocation.
    #[test]
    fn a_scene_of_the_most_ticks_gets_the_row_count_not_an_abort() {
        let e = open(&trace(TICKS + 1), 10_000_000_000).err().unwrap().to_string();
        assert!(
            e.contains("13 rows (ticks 0 to 12), the scene needs 10000000001"),
            "{e}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(3_000))]

        /// 3 000 good traces with up to 4 edits: played in full or refused
        /// with the file's name, never a panic.
        #[test]
        fn edited_traces_play_in_full_or_are_refused_by_name(
            extra in 0..4u64, edits in prop::collection::vec(edit(), 0..4), ticks in prop_oneof![Just(TICKS), 0..20u64, Just(u64::MAX)],
        ) {
            let text = edits.iter().fold(trace(TICKS + 1 + extra), |t, e| apply(&t, e));
            match open(&text, ticks) {
                Ok(replay) => assert_plays(replay, ticks)?,
                Err(e) => prop_assert!(e.to_string().contains("balloon-replay-fuzz-"), "{e}"),
            }
        }

        /// 3 000 texts of any characters.
        #[test]
        fn any_text_is_played_or_refused(text in "\\PC{0,300}") {
            if let Ok(replay) = open(&text, 2) {
                assert_plays(replay, 2)?;
            }
        }
    }
}
