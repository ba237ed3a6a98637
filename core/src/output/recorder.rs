//! The observer that streams a run to CSV (and MCAP) and sums up its
//! tracking error.

use super::channels::{FaultMessage, LogClock, PoincareMessage, StateMessage};
use super::{CsvFile, McapFile, Message, Summary};
use crate::control::metrics::PeriodErrors;
use crate::control::Reference;
use crate::model::State;
use crate::tick::{Event, Observer, Record, Served};
use crate::wire::telemetry::EventMsg;
use serde::Serialize;
use std::io;
use std::path::Path;

/// Ticks between hand-offs of the rows built so far to the CSV writer
/// threads (a block fills sooner at a row every tick or few).
const FLUSH_TICKS: u64 = 4096;

/// In realtime, wall time between hand-offs as well: a block of 64 KiB is a
/// third of a second of rows at 1.6 kHz but ten seconds at 51 Hz, and a
/// plant killed outright loses what was not handed off. Ten hand-offs a
/// second cost the tick thread nothing it does not already do (a ring push).
const HAND_OFF_WALL_SECONDS: f64 = 0.1;

/// Closed loop: what the recorded error is measured against, and where it
/// is summed up.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracking {
    /// The scene's λ1d: evaluated at every recorded tick, so the error is the
    /// balloon's whatever command was applied (fresh, late, held or safe).
    pub reference: Reference,
    pub errors: PeriodErrors,
    /// The steady window `[T_first, T_last]` (its periods' bounds).
    pub steady: (f64, f64),
    /// Ticks in the steady window not served by a fresh command (late,
    /// planned, held or safe).
    pub steady_unserved: u64,
    /// Every recorded tick, by how its command was served.
    pub served: ServedCounts,
}

/// Recorded ticks by how their command reached the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
pub struct ServedCounts {
    /// By the answer to the tick's own sample, in time.
    pub fresh: u64,
    /// By an older sample's answer that came late.
    pub late: u64,
    /// By the voltage the last command planned for the tick.
    pub planned: u64,
    /// By the last command, held.
    pub held: u64,
    /// By the safe voltage.
    pub safe: u64,
}

impl Tracking {
    /// Tracking of `reference` with per-period metrics over `periods` whole
    /// periods of length `period`, steady over periods `first..=last`.
    pub fn new(reference: Reference, period: f64, periods: usize, [first, last]: [u32; 2]) -> Self {
        Self {
            reference,
            errors: PeriodErrors::new(period, periods),
            steady: (f64::from(first - 1) * period, f64::from(last) * period),
            steady_unserved: 0,
            served: ServedCounts::default(),
        }
    }

    /// `(λ1d, λ1d − λ1)` of the sample, counted in the metrics.
    pub fn track(&mut self, s: &Record) -> (f64, f64) {
        let (lambda_d, _) = self.reference.at(s.state_t);
        let error = lambda_d - s.state[0];
        self.errors.record(s.t, error);
        let counter = match s.served {
            Served::Fresh => &mut self.served.fresh,
            Served::Late => &mut self.served.late,
            Served::Planned => &mut self.served.planned,
            Served::Held => &mut self.served.held,
            Served::Safe => &mut self.served.safe,
        };
        *counter += 1;
        let eps = 1e-9 * self.errors.period();
        if s.served != Served::Fresh && s.t >= self.steady.0 - eps && s.t <= self.steady.1 + eps {
            self.steady_unserved += 1;
        }
        (lambda_d, error)
    }
}

/// Streams `trace.csv` (every `decimate`-th tick and the last),
/// `poincare.csv` and, if asked, `run.mcap` (the same ticks and samples, and
/// the faults as they start and end). The rows are built on the caller's
/// thread (the plant's tick) and written by each file's own thread
/// ([`CsvFile`], [`McapFile`]): recording makes no `write(2)` on the tick.
pub struct Recorder {
    trace: CsvFile,
    poincare: CsvFile,
    mcap: Option<McapFile>,
    decimate: u64,
    last_tick: u64,
    /// Realtime: units of `t` between hand-offs ([`HAND_OFF_WALL_SECONDS`]),
    /// and the `t` of the next.
    hand_off_every: Option<f64>,
    next_hand_off: f64,
    /// λ1's range over the recorded samples.
    pub lambda_range: Option<(f64, f64)>,
    /// The largest voltage applied over the recorded samples.
    pub voltage_max: Option<f64>,
    /// Closed loop: the tracking error per period and how ticks were served.
    pub tracking: Option<Tracking>,
}

impl Recorder {
    /// Create both CSV files in `dir` with their header rows, and `run.mcap`
    /// with its channels if there is a `mcap` clock for its log times. With
    /// `tracking` (closed loop) the trace gains the controller's columns.
    pub fn create(
        dir: &Path,
        decimate: u64,
        last_tick: u64,
        tracking: Option<Tracking>,
        mcap: Option<LogClock>,
    ) -> io::Result<Self> {
        let control_columns = if tracking.is_some() {
            ",lambda_d,error,phi_pd,phi_ilc,safe"
        } else {
            ""
        };
        let header = format!("t,lambda1,lambda1_dot,voltage{control_columns}");
        let trace = CsvFile::create(&dir.join("trace.csv"), &header)?;
        let poincare = CsvFile::create(&dir.join("poincare.csv"), "k,t,lambda1,lambda1_dot")?;
        let mcap = mcap
            .map(|clock| McapFile::create(&dir.join("run.mcap"), clock))
            .transpose()?;
        Ok(Self {
            trace,
            poincare,
            mcap,
            decimate,
            last_tick,
            hand_off_every: None,
            next_hand_off: 0.0,
            lambda_range: None,
            voltage_max: None,
            tracking,
        })
    }

    /// Realtime: log the MCAP messages on the wall clock from now, the run's
    /// start, at `ns_per_t0` nanoseconds of wall time per unit of `t`, and
    /// hand the records to the writers every [`HAND_OFF_WALL_SECONDS`] of it.
    /// Call before the first tick.
    pub fn start_wall_clock(&mut self, ns_per_t0: f64) {
        self.hand_off_every = Some(HAND_OFF_WALL_SECONDS * 1e9 / ns_per_t0);
        if let Some(mcap) = &mut self.mcap {
            mcap.start_wall_clock(ns_per_t0);
        }
    }

    /// Write everything recorded to every file and wait for it (the first
    /// error of any writer, also one from earlier in the run); call at the
    /// end of a run, complete or not.
    pub fn finish(&mut self) -> io::Result<()> {
        let trace = self.trace.flush();
        let poincare = self.poincare.flush();
        let mcap = self.mcap.as_mut().map_or(Ok(()), McapFile::flush);
        trace.and(poincare).and(mcap)
    }

    /// Close `run.mcap`, if there is one, with the run's summary as its last
    /// message (at the run's end time).
    pub fn close(&mut self, summary: &Summary) -> io::Result<()> {
        let Some(mcap) = self.mcap.as_mut() else {
            return Ok(());
        };
        let text = serde_json::to_vec(summary).map_err(io::Error::other)?;
        mcap.push(Message::Summary(text), summary.t_end)?;
        mcap.close()
    }
}

impl Observer for Recorder {
    type Error = io::Error;

    fn record(&mut self, s: &Record) -> io::Result<()> {
        let (l, v) = (s.state[0], s.state[1]);
        let (lo, hi) = self.lambda_range.unwrap_or((l, l));
        self.lambda_range = Some((lo.min(l), hi.max(l)));
        self.voltage_max = Some(self.voltage_max.map_or(s.voltage, |m| m.max(s.voltage)));
        let written = s.n.is_multiple_of(self.decimate) || s.n == self.last_tick;
        if written {
            self.trace.push(format_args!("{},{},{},{}", s.t, l, v, s.voltage));
        }
        let mut tracked = None;
        if let (Some(c), Some(tracking)) = (&s.control, &mut self.tracking) {
            let (lambda_d, error) = tracking.track(s);
            tracked = Some((lambda_d, error));
            if written {
                self.trace.push(format_args!(
                    ",{},{},{},{},{}",
                    lambda_d,
                    error,
                    c.phi_pd,
                    c.phi_ilc,
                    u8::from(c.safe)
                ));
            }
        }
        if written {
            self.trace.end_row()?;
            if let Some(mcap) = &mut self.mcap {
                mcap.push(Message::State(StateMessage::of(s, tracked)), s.t)?;
            }
        }
        // Hand the rows to the writers now and then, not waiting for them: a
        // process killed outright (SIGKILL) loses at most the last
        // FLUSH_TICKS ticks, in realtime the last HAND_OFF_WALL_SECONDS (and
        // what its writers had not written yet).
        let due = self.hand_off_every.is_some_and(|_| s.t >= self.next_hand_off);
        if due || s.n.is_multiple_of(FLUSH_TICKS) {
            if let Some(every) = self.hand_off_every {
                self.next_hand_off = s.t + every;
            }
            self.trace.hand_off()?;
            self.poincare.hand_off()?;
            if let Some(mcap) = &mut self.mcap {
                mcap.hand_off()?;
            }
        }
        Ok(())
    }

    fn poincare(&mut self, k: u64, t: f64, x: &State) -> io::Result<()> {
        self.poincare.push(format_args!("{k},{t},{},{}", x[0], x[1]));
        self.poincare.end_row()?;
        if let Some(mcap) = &mut self.mcap {
            mcap.push(Message::Poincare(PoincareMessage::of(k, t, x)), t)?;
        }
        Ok(())
    }

    fn event(&mut self, e: &Event) -> io::Result<()> {
        match &mut self.mcap {
            // Through the telemetry's message: the same events in the same words.
            Some(mcap) => mcap.push(Message::Fault(FaultMessage::of_event(&EventMsg::of(e))), e.t),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::job;
    use crate::scene::Scene;
    use crate::tick::RunError;

    /// Rows of `trace.csv` on disk before `finish`, once the writer has had
    /// time to write what it was handed (it looks every 10 ms).
    fn rows_on_disk(dir: &Path) -> usize {
        std::thread::sleep(std::time::Duration::from_millis(300));
        let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
        text.lines().count() - 1
    }

    /// Found by the fault campaign on the box rig: a plant killed at 51 Hz
    /// had handed its writers nothing for up to ten seconds (a block fills at
    /// about 500 rows), and its trace held 1 row where `run.mcap` held 503.
    #[test]
    fn in_realtime_the_rows_are_handed_off_every_tenth_of_a_second() {
        let scene = Scene::builtin(&["run.duration=30".into()]).unwrap();
        let ticks = scene.run.ticks();
        let dir = std::env::temp_dir().join(format!("balloon-recorder-handoff-{}", std::process::id()));
        let mut on_disk = Vec::new();
        for wall in [false, true] {
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            let mut recorder = Recorder::create(&dir, 1, ticks, None, None).unwrap();
            if wall {
                // 0.1 s of wall time every 20 ticks.
                recorder.start_wall_clock(0.1e9 / (20.0 * scene.run.tick));
            }
            job::observe_from(&scene, &job::start(&scene).unwrap(), &mut recorder).unwrap();
            // What a SIGKILL now would leave.
            on_disk.push(rows_on_disk(&dir));
            recorder.finish().unwrap();
            assert_eq!(rows_on_disk(&dir) as u64, ticks + 1);
        }
        let _ = std::fs::remove_dir_all(&dir);
        assert!(ticks > 1000 && ticks < 4096, "{ticks} ticks");
        // Without the wall clock only whole blocks of 64 KiB were handed off
        // (here all but 52 rows); with it, all but the last 20 ticks.
        assert!(on_disk[1] as u64 >= ticks + 1 - 20, "{on_disk:?} of {ticks}");
        assert!(on_disk[0] < on_disk[1], "{on_disk:?} of {ticks}");
    }

    #[test]
    fn a_write_error_on_the_writer_thread_stops_the_run_and_is_the_recorders_error() {
        // trace.csv on a full disk: its writer fails on the first block,
        // handed over at tick 0; the tick thread sees it on a row soon after
        // (a recording error stops the run), and `finish` says it again.
        let dir = std::env::temp_dir().join(format!("balloon-recorder-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::os::unix::fs::symlink("/dev/full", dir.join("trace.csv")).unwrap();
        let scene = Scene::builtin(&["run.duration=1e4".into()]).unwrap();
        let ticks = scene.run.ticks();
        let mut recorder = Recorder::create(&dir, 1, ticks, None, None).unwrap();
        let report = job::observe_from(&scene, &job::start(&scene).unwrap(), &mut recorder).unwrap();
        let outcome = report.outcome;
        match &outcome.error {
            Some(RunError::Observer { error, .. }) => assert_eq!(error.kind(), io::ErrorKind::StorageFull),
            other => panic!("{other:?}"),
        }
        assert!(outcome.ticks < ticks, "stopped at tick {} of {ticks}", outcome.ticks);
        assert_eq!(recorder.finish().unwrap_err().kind(), io::ErrorKind::StorageFull);
        // The other file is unharmed, and complete.
        let poincare = std::fs::read_to_string(dir.join("poincare.csv")).unwrap();
        assert!(poincare.starts_with("k,t,lambda1,lambda1_dot\n0,0,") && poincare.ends_with('\n'));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
