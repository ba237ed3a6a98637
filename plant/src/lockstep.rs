//! Lockstep: tick n is integrated only once the command answering sample n
//! is in. Deterministic: the trace equals `balloon simulate`'s bit for bit.
//!
//! A controller that does not answer within `safety.lockstep_wait` leaves the
//! tick to the [`Watchdog`] (hold, then the safe voltage); while it stays
//! silent the plant polls for only [`OUTAGE_POLL`] per tick, so the run goes
//! on at a useful pace, and any answer (even to an older sample) brings the
//! full wait back.

use crate::cycle::{LinkStatus, TickCommand, TickExchange};
use crate::exchange::{self, Answers, Port};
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

impl<P: Port> TickExchange for Lockstep<P> {
    fn await_tick(&mut self, _n: u64) -> Result<(), SourceStop> {
        Ok(())
    }

    /// Lockstep keeps no schedule and counts no late answers: a tick waits
    /// for its own.
    fn link_status(&self) -> LinkStatus {
        exchange::link_status(&self.port, &self.answers, &self.watchdog, self.applied.as_ref())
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

#[cfg(test)]
mod tests {
    //! Lockstep against a fake clock and a scripted controller: what each
    //! tick applies, how long it waits for it, and what the run's end tells.

    use super::*;
    use crate::exchange::fake::{FakePort, Reply};
    use balloon_core::scene::RawScene;
    use balloon_core::wire::{Applied, SAMPLE_END, SAMPLE_OUTAGE};
    use std::cell::RefCell;
    use std::rc::Rc;

    const US: Duration = Duration::from_micros(1);
    /// `safety.lockstep_wait`'s default.
    const WAIT: Duration = Duration::from_millis(200);

    /// Tick 0.01; the safe voltage (0) from the fourth silent tick on.
    fn scene() -> Scene {
        let mut raw = RawScene::default();
        raw.safety.command_timeout = 3.5 * raw.run.tick * raw.time_unit_seconds();
        let s = raw.validate().unwrap();
        assert_eq!(s.command_timeout_ticks(), 4);
        assert_eq!(Duration::from_secs_f64(s.safety.lockstep_wait), WAIT);
        s
    }

    fn sample(n: u64) -> SampleMsg {
        let applied = Applied {
            seq: None,
            voltage: 0.0,
        };
        SampleMsg::new(n, n as f64 * 0.01, 1.5, None, 0, applied)
    }

    type Link<S> = Lockstep<FakePort<S>>;

    fn lockstep<S: FnMut(u64) -> Reply>(script: S) -> (Link<S>, Rc<RefCell<Vec<SampleMsg>>>) {
        let port = FakePort::new(script);
        let published = port.published.clone();
        (Lockstep::new(port, &scene()), published)
    }

    /// What a tick applied: how, the command's seq, the voltage.
    type Applies = (Served, Option<u64>, f64);

    /// Ticks `0..ticks`: what each applied and how long its exchange took
    /// on the fake clock, the plant's own work taking 10 µs a tick.
    fn run<S: FnMut(u64) -> Reply>(link: &mut Link<S>, ticks: u64) -> Vec<(Applies, Duration)> {
        (0..ticks)
            .map(|n| {
                let before = link.port.now();
                let c = link.exchange(&sample(n)).unwrap();
                let waited = link.port.now() - before;
                link.port.advance(10 * US);
                ((c.served, c.seq, c.terms.voltage), waited)
            })
            .collect()
    }

    /// The fake controller's voltage for sample `seq`, or what it planned
    /// `k` ticks after it.
    fn volts(seq: u64, k: u64) -> f64 {
        0.01 * seq as f64 + 0.001 * k as f64
    }

    #[test]
    fn prompt_answers_are_applied_fresh_and_their_round_trips_measured() {
        let (mut link, published) = lockstep(|_| Reply::After(50 * US));
        let ticks = run(&mut link, 10);
        for (n, (applied, waited)) in ticks.into_iter().enumerate() {
            let n = n as u64;
            assert_eq!(applied, (Served::Fresh, Some(n), volts(n, 0)), "tick {n}");
            assert_eq!(waited, 50 * US, "tick {n}");
        }
        let (ipc, realtime, faults) = link.finish();
        let rtt = ipc.round_trip_ns;
        assert!(
            (rtt.p50 as f64 - 50e3).abs() <= 50.0 && (rtt.max as f64 - 50e3).abs() <= 50.0,
            "{rtt:?}"
        );
        assert_eq!((realtime, faults), (None, (vec![], 0)));
        assert!(published.borrow()[..10].iter().all(|s| s.flags == 0));
    }

    #[test]
    fn a_silent_controller_is_waited_for_once_then_polled_through_plan_hold_and_safe() {
        let (mut link, published) = lockstep(|n| if n < 5 { Reply::After(50 * US) } else { Reply::Never });
        let ticks = run(&mut link, 10);
        use Served::*;
        let expected = [
            // The first silent tick waits `lockstep_wait` in full ...
            ((Planned, Some(4), volts(4, 1)), WAIT),
            // ... the others of the outage only poll.
            ((Planned, Some(4), volts(4, 2)), OUTAGE_POLL),
            ((Held, Some(4), volts(4, 0)), OUTAGE_POLL),
            ((Safe, None, 0.0), OUTAGE_POLL),
            ((Safe, None, 0.0), OUTAGE_POLL),
        ];
        assert_eq!(ticks[5..], expected);
        // The samples after the first safe tick (8) are flagged, not before.
        let flagged: Vec<bool> = published.borrow()[..10]
            .iter()
            .map(|s| s.flags & SAMPLE_OUTAGE != 0)
            .collect();
        assert_eq!(
            flagged,
            [false, false, false, false, false, false, false, false, false, true]
        );
        let (_, _, (faults, unlisted)) = link.finish();
        assert_eq!(unlisted, 0);
        assert_eq!(
            (faults.len(), faults[0].start_t, faults[0].end_t),
            (1, Some(0.05), None)
        );
        assert_eq!(faults[0].action, "safe voltage applied until the end of the run");
    }

    #[test]
    fn any_answer_during_an_outage_brings_the_full_wait_back() {
        // Silent over samples 3..=5, then answering in 500 µs: slower than
        // the outage's poll, so each answer comes only after its tick. The
        // answer to 6 arrives while tick 8 polls; tick 9 then waits in full
        // and gets its own answer: the outage is over.
        let script = |n: u64| match n {
            3..=5 => Reply::Never,
            0..=2 => Reply::After(50 * US),
            _ => Reply::After(500 * US),
        };
        let (mut link, _) = lockstep(script);
        let ticks = run(&mut link, 11);
        use Served::*;
        let expected = [
            ((Fresh, Some(2), volts(2, 0)), 50 * US),
            ((Planned, Some(2), volts(2, 1)), WAIT),
            ((Planned, Some(2), volts(2, 2)), OUTAGE_POLL),
            ((Held, Some(2), volts(2, 0)), OUTAGE_POLL),
            ((Safe, None, 0.0), OUTAGE_POLL),
            ((Safe, None, 0.0), OUTAGE_POLL),
            ((Safe, None, 0.0), OUTAGE_POLL),
            ((Fresh, Some(9), volts(9, 0)), 500 * US),
            ((Fresh, Some(10), volts(10, 0)), 500 * US),
        ];
        assert_eq!(ticks[2..], expected);
        let (_, _, (faults, _)) = link.finish();
        assert_eq!(faults.len(), 1);
        assert_eq!((faults[0].start_t, faults[0].end_t), (Some(0.03), Some(0.09)));
        assert_eq!(
            faults[0].action,
            "applied the last command's plan (held it beyond) for 3 ticks, then the safe voltage 0 until the controller answered"
        );
    }

    #[test]
    fn a_non_finite_answer_is_refused_counted_and_served_as_none() {
        let script = |n: u64| match n {
            0 | 2 | 5 => Reply::NotANumber(50 * US),
            _ => Reply::After(50 * US),
        };
        let (mut link, _) = lockstep(script);
        let applied: Vec<Applies> = run(&mut link, 7).into_iter().map(|(a, _)| a).collect();
        use Served::*;
        assert_eq!(
            applied,
            [
                // No command yet: the safe voltage.
                (Safe, None, 0.0),
                (Fresh, Some(1), volts(1, 0)),
                // Not applied: what the last command applied planned.
                (Planned, Some(1), volts(1, 1)),
                (Fresh, Some(3), volts(3, 0)),
                (Fresh, Some(4), volts(4, 0)),
                (Planned, Some(4), volts(4, 1)),
                (Fresh, Some(6), volts(6, 0)),
            ]
        );
        assert_eq!(link.answers.refused, 3);
        // One silent tick at a time: late commands, no outage.
        let (_, _, faults) = link.finish();
        assert_eq!(faults, (vec![], 0));
    }

    #[test]
    fn the_end_of_the_run_is_told_under_the_next_seq() {
        let (mut link, published) = lockstep(|_| Reply::After(50 * US));
        run(&mut link, 5);
        link.finish();
        let published = published.borrow();
        assert_eq!(published.len(), 6);
        let end = published[5];
        assert_eq!((end.seq, end.flags, end.t), (5, SAMPLE_END, 0.04));
        assert!(end.lambda1.is_nan() && end.lambda1_dot.is_nan());
        // No sample, no end to tell.
        let (link, published) = lockstep(|_| Reply::After(50 * US));
        link.finish();
        assert!(published.borrow().is_empty());
    }
}
