//! Lockstep: tick n is integrated only once the command answering sample n
//! is in. Deterministic: the trace equals `balloon simulate`'s bit for bit.

use crate::exchange::Exchange;
use balloon::model::State;
use balloon::output::{IpcStats, Percentiles, RealtimeStats};
use balloon::sim::{Command, Drive, DriveStop, Held};
use std::time::{Duration, Instant};

pub struct Lockstep<'n> {
    exchange: Exchange<'n>,
    timeout: Duration,
    last: (u64, f64),
}

impl<'n> Lockstep<'n> {
    pub fn new(exchange: Exchange<'n>, timeout: Duration) -> Self {
        Self {
            exchange,
            timeout,
            last: (0, 0.0),
        }
    }

    /// Tell the controller the run is over; the link's figures.
    pub fn finish(self) -> (IpcStats, Option<RealtimeStats>) {
        self.exchange.end(self.last.0 + 1, self.last.1);
        let ipc = IpcStats {
            round_trip_ns: Percentiles::of(self.exchange.round_trips),
            ticks_per_second: 0.0,
        };
        (ipc, None)
    }
}

impl Drive for Lockstep<'_> {
    type Law = Held;

    fn command(&mut self, n: u64, t: f64, x: &State) -> Result<Command<Held>, DriveStop> {
        self.last = (n, t);
        self.exchange.publish(n, t, x)?;
        let deadline = Instant::now() + self.timeout;
        match self.exchange.answer(n, deadline, |_| {})? {
            Some(terms) => Ok(Command {
                law: Held(terms.voltage),
                control: Some(terms),
            }),
            None => Err(DriveStop::PeerLost(format!(
                "no valid command for sample {n} within {:?} (controller gone?)",
                self.timeout
            ))),
        }
    }
}
