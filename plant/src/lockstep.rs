//! Lockstep: tick n is integrated only once the command answering sample n
//! is in. Deterministic: the trace equals `balloon simulate`'s bit for bit.
//!
//! A controller that does not answer within `safety.lockstep_wait` leaves the
//! tick to the [`Watchdog`] (hold, then the safe voltage); while it stays
//! silent the plant polls for only [`OUTAGE_POLL`] per tick, so the run goes
//! on at a useful pace, and any answer (even to an older sample) brings the
//! full wait back.

use crate::cycle::{Exchanger, TickCommand};
use crate::exchange::{Answers, Port};
use crate::watchdog::Watchdog;
use balloon_core::output::{Fault, IpcStats, RealtimeStats};
use balloon_core::scene::Scene;
use balloon_core::tick::{Served, SourceStop};
use balloon_core::wire::{CommandMsg, SampleMsg};
use std::time::Duration;

/// How long a lockstep plant waits for each answer during an outage.
pub const OUTAGE_POLL: Duration = Duration::from_micros(200);

pub struct Lockstep<P> {
    port: P,
    answers: Answers,
    wait: Duration,
    watchdog: Watchdog,
    /// An answer to an older sample came in: the controller is back.
    resync: bool,
    /// The command applied last (its plan covers the ticks after it).
    applied: Option<CommandMsg>,
    last: Option<SampleMsg>,
}

impl<P: Port> Lockstep<P> {
    pub fn new(port: P, scene: &Scene) -> Self {
        Self {
            port,
            answers: Answers::new(),
            wait: Duration::from_secs_f64(scene.safety.lockstep_wait),
            watchdog: Watchdog::new(scene),
            resync: false,
            applied: None,
            last: None,
        }
    }

    /// Tell the controller the run is over; the link's figures and the faults.
    pub fn finish(mut self) -> (IpcStats, Option<RealtimeStats>, (Vec<Fault>, u64)) {
        if let Some(last) = self.last {
            self.answers.end(&mut self.port, &last);
        }
        let ipc = IpcStats {
            round_trip_ns: self.answers.round_trips.percentiles(),
            ticks_per_second: 0.0,
        };
        (ipc, None, self.watchdog.finish())
    }
}

impl<P: Port> Exchanger for Lockstep<P> {
    fn await_tick(&mut self, _n: u64) -> Result<(), SourceStop> {
        Ok(())
    }

    fn exchange(&mut self, sample: &SampleMsg) -> Result<TickCommand, SourceStop> {
        let (n, t) = (sample.seq, sample.t);
        self.last = Some(*sample);
        let mut alive = false;
        self.answers.drain(&mut self.port, |_| alive = true)?;
        self.answers
            .publish(&mut self.port, sample, self.watchdog.safe_applied())?;
        let wait = if self.watchdog.in_outage() && !self.resync {
            OUTAGE_POLL
        } else {
            self.wait
        };
        let deadline = self.port.now() + wait;
        let answer = self
            .answers
            .await_answer(&mut self.port, n, deadline, |_| alive = true)?;
        self.resync = alive;
        Ok(match answer.and_then(|cmd| Some((self.answers.usable(&cmd)?, cmd))) {
            Some((terms, cmd)) => {
                self.applied = Some(cmd);
                TickCommand {
                    terms: self.watchdog.fresh(t, terms),
                    served: Served::Fresh,
                    seq: Some(n),
                }
            }
            None => self.watchdog.silent(n, t, self.applied.as_ref()),
        })
    }
}
