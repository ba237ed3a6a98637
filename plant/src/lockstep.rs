//! Lockstep: tick n is integrated only once the command answering sample n
//! is in. Deterministic: the trace equals `balloon simulate`'s bit for bit.
//!
//! A controller that does not answer within `safety.lockstep_wait` leaves the
//! tick to the [`Watchdog`] (hold, then the safe voltage); while it stays
//! silent the plant polls for only [`OUTAGE_POLL`] per tick, so the run goes
//! on at a useful pace, and any answer (even to an older sample) brings the
//! full wait back.

use crate::cycle::{Exchanger, Measured};
use crate::exchange::Exchange;
use crate::watchdog::Watchdog;
use balloon::control::ControlTerms;
use balloon::output::{Fault, IpcStats, Percentiles, RealtimeStats};
use balloon::scene::Scene;
use balloon::sim::DriveStop;
use std::time::{Duration, Instant};

/// How long a lockstep plant waits for each answer during an outage.
pub const OUTAGE_POLL: Duration = Duration::from_micros(200);

pub struct Lockstep<'n> {
    exchange: Exchange<'n>,
    wait: Duration,
    watchdog: Watchdog,
    /// An answer to an older sample came in: the controller is back.
    resync: bool,
    last: (u64, f64),
}

impl<'n> Lockstep<'n> {
    pub fn new(exchange: Exchange<'n>, scene: &Scene) -> Self {
        Self {
            exchange,
            wait: Duration::from_secs_f64(scene.safety.lockstep_wait),
            watchdog: Watchdog::new(scene),
            resync: false,
            last: (0, 0.0),
        }
    }

    /// Tell the controller the run is over; the link's figures and the faults.
    pub fn finish(mut self) -> (IpcStats, Option<RealtimeStats>, Vec<Fault>) {
        self.exchange.end(self.last.0 + 1, self.last.1);
        let round_trips = std::mem::take(&mut self.exchange.round_trips);
        let ipc = IpcStats {
            round_trip_ns: Percentiles::of(round_trips),
            ticks_per_second: 0.0,
        };
        (ipc, None, self.watchdog.finish())
    }
}

impl Exchanger for Lockstep<'_> {
    fn await_tick(&mut self, _n: u64) -> Result<(), DriveStop> {
        Ok(())
    }

    fn exchange(&mut self, n: u64, t: f64, m: &Measured) -> Result<ControlTerms, DriveStop> {
        self.last = (n, t);
        let mut alive = false;
        self.exchange.drain(|_| alive = true)?;
        self.exchange.publish(n, t, m, self.watchdog.safe_applied())?;
        let wait = if self.watchdog.in_outage() && !self.resync {
            OUTAGE_POLL
        } else {
            self.wait
        };
        let answer = self.exchange.answer(n, Instant::now() + wait, |_| alive = true)?;
        self.resync = alive;
        Ok(match answer {
            Some(terms) => self.watchdog.fresh(t, terms),
            None => self.watchdog.silent(t),
        })
    }
}
