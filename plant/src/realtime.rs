//! Realtime: ticks follow the wall clock, `run.tick · t0 · time_scale`
//! seconds apart. Each tick the plant publishes its sample, waits up to
//! `realtime.deadline` of a tick from then for the answer, and integrates the
//! tick with the newest command it has (held, as an amplifier holds its last
//! input), counting the commands that came late or never; the [`Watchdog`]
//! applies the safe voltage when none came for `safety.command_timeout` ticks.
//! A plant that fell behind its schedule (the machine stalled it) runs the
//! missed ticks back to back until it has caught up; their lateness is recorded.

use crate::cycle::{Exchanger, Measured};
use crate::exchange::Exchange;
use crate::watchdog::Watchdog;
use balloon::control::ControlTerms;
use balloon::ipc::{self, Received};
use balloon::output::{Fault, IpcStats, Percentiles, RealtimeStats};
use balloon::scene::Scene;
use balloon::sim::DriveStop;
use nix::sys::resource::{getrusage, UsageWho};
use std::time::{Duration, Instant};

pub struct Realtime<'n> {
    exchange: Exchange<'n>,
    period: Duration,
    deadline: Duration,
    started: Option<(Instant, Duration)>,
    watchdog: Watchdog,
    /// The sample answered by the command applied last.
    applied: Option<u64>,
    received: Vec<bool>,
    late: u64,
    missing: u64,
    lateness: Vec<u64>,
    last: (u64, f64),
}

/// User plus system CPU time of this process.
fn cpu_time() -> Duration {
    getrusage(UsageWho::RUSAGE_SELF).map_or(Duration::ZERO, |u| {
        let tv = |t: nix::sys::time::TimeVal| Duration::new(t.tv_sec() as u64, t.tv_usec() as u32 * 1000);
        tv(u.user_time()) + tv(u.system_time())
    })
}

impl<'n> Realtime<'n> {
    pub fn new(exchange: Exchange<'n>, scene: &Scene) -> Self {
        let period = Duration::from_secs_f64(scene.realtime_period_seconds());
        let ticks = scene.run.ticks() as usize + 1;
        Self {
            exchange,
            period,
            deadline: period.mul_f64(scene.realtime.deadline),
            started: None,
            watchdog: Watchdog::new(scene),
            applied: None,
            received: vec![false; ticks],
            late: 0,
            missing: 0,
            lateness: Vec::with_capacity(ticks),
            last: (0, 0.0),
        }
    }

    /// Tell the controller the run is over; the link's and the clock's
    /// figures, and the faults.
    pub fn finish(mut self) -> (IpcStats, Option<RealtimeStats>, Vec<Fault>) {
        let (n, t) = self.last;
        self.exchange.end(n + 1, t);
        if !self.received.get(n as usize).copied().unwrap_or(true) {
            self.missing += 1;
        }
        let (wall, cpu) = self
            .started
            .map_or((Duration::ZERO, Duration::ZERO), |(w, c)| (w.elapsed(), cpu_time() - c));
        let realtime = RealtimeStats {
            ticks: self.lateness.len() as u64,
            late_commands: self.late,
            missing_commands: self.missing,
            lateness_ns: Percentiles::of(std::mem::take(&mut self.lateness)),
            period_seconds: self.period.as_secs_f64(),
            cpu_share: if wall.is_zero() {
                0.0
            } else {
                cpu.as_secs_f64() / wall.as_secs_f64()
            },
        };
        let round_trips = std::mem::take(&mut self.exchange.round_trips);
        let ipc = IpcStats {
            round_trip_ns: Percentiles::of(round_trips),
            ticks_per_second: 0.0,
        };
        (ipc, Some(realtime), self.watchdog.finish())
    }
}

impl Realtime<'_> {
    /// When tick `n` is due.
    fn scheduled(&mut self, n: u64) -> Instant {
        let (origin, _) = *self.started.get_or_insert_with(|| (Instant::now(), cpu_time()));
        origin + self.period.mul_f64(n as f64)
    }
}

impl Exchanger for Realtime<'_> {
    /// The driver is read at the tick's instant, not before.
    fn await_tick(&mut self, n: u64) -> Result<(), DriveStop> {
        let scheduled = self.scheduled(n);
        if ipc::wait_until(self.exchange.node, scheduled, self.exchange.wait) == Received::Interrupted {
            return Err(DriveStop::Interrupted);
        }
        self.lateness.push(scheduled.elapsed().as_nanos() as u64);
        Ok(())
    }

    fn exchange(&mut self, n: u64, t: f64, m: &Measured) -> Result<ControlTerms, DriveStop> {
        self.last = (n, t);
        let scheduled = self.scheduled(n);
        if n > 0 && !self.received[n as usize - 1] {
            self.missing += 1;
        }
        self.exchange.publish(n, t, m, self.watchdog.safe_applied())?;
        // The controller has `deadline` of a tick from the moment the sample
        // goes out, also when the plant itself is behind its schedule.
        let published = Instant::now().max(scheduled);
        // Answers to older samples arriving now: the newest is a command too.
        let received = &mut self.received;
        let mut newest_late: Option<(u64, ControlTerms)> = None;
        let answer = self.exchange.answer(n, published + self.deadline, |late| {
            if let Some(r) = received.get_mut(late.seq as usize) {
                *r = true;
            }
            if let Ok(terms) = late.terms() {
                if newest_late.is_none_or(|(s, _)| late.seq > s) {
                    newest_late = Some((late.seq, terms));
                }
            }
        })?;
        let command = match answer {
            Some(terms) => {
                self.received[n as usize] = true;
                Some((n, terms))
            }
            None => {
                self.late += 1;
                newest_late.filter(|(seq, _)| self.applied.is_none_or(|a| *seq > a))
            }
        };
        Ok(match command {
            Some((seq, terms)) => {
                self.applied = Some(seq);
                self.watchdog.fresh(t, terms)
            }
            None => self.watchdog.silent(t),
        })
    }
}
