//! What the live view sends, made from the plant's telemetry messages
//! (pure: no clock but the one handed in, no I/O), so the decimation and
//! the stroboscopic samples are tested on their own.
//!
//! - State: at most `output.foxglove_rate` messages a wall-clock second
//!   ([`Throttle`]): each time a slot opens, the newest tick received. The
//!   telemetry comes in messages of up to 64 ticks (at least every 20 ms),
//!   so several slots may open between two of them: those are filled with
//!   ticks evenly spaced among the ones the message brought, the newest
//!   last. The run's last tick is always sent.
//! - Poincaré: from every tick received, before decimation ([`PoincareSampler`]).
//! - Faults: every event, as it comes.

use crate::model::State;
use crate::output::channels::{FaultMessage, PoincareMessage, StateMessage};
use crate::wire::telemetry::{RecordMsg, TelemetryMsg};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Slots that may pile up while no tick comes: a tenth of a second's worth
/// (at least one), more than the longest gap between two telemetry messages.
const BURST: Duration = Duration::from_millis(100);
/// Ticks kept for the next slot at most (the newest ones).
const PENDING: usize = 4096;

/// A message to publish: its channel's payload and the run's time `t` (t0)
/// it belongs to.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    State(StateMessage),
    Poincare(PoincareMessage),
    Fault(FaultMessage),
}

impl Outgoing {
    pub fn t(&self) -> f64 {
        match self {
            Outgoing::State(m) => m.t,
            Outgoing::Poincare(m) => m.t,
            Outgoing::Fault(m) => m.t,
        }
    }
}

/// Slots at `rate` a second: a token bucket that fills with one slot every
/// `1/rate` seconds up to [`BURST`]'s worth (at least one), and starts full.
#[derive(Debug, Clone)]
pub struct Throttle {
    rate: f64,
    cap: f64,
    slots: f64,
    last: Instant,
}

impl Throttle {
    pub fn new(rate: f64, now: Instant) -> Self {
        let cap = (rate * BURST.as_secs_f64()).max(1.0).floor();
        Self {
            rate,
            cap,
            slots: cap,
            last: now,
        }
    }

    /// Up to `wanted` of the slots open at `now`, taken.
    pub fn take(&mut self, now: Instant, wanted: usize) -> usize {
        let elapsed = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = self.last.max(now);
        self.slots = (self.slots + elapsed * self.rate).min(self.cap);
        let n = (self.slots.floor() as usize).min(wanted);
        self.slots -= n as f64;
        n
    }
}

/// The stroboscopic samples `k·period` from the ticks as they come: one on
/// a tick is that tick's state; one between two consecutive ticks is λ1 and
/// λ1' interpolated linearly between them (the recording integrates the
/// model to the instant instead, so the live values differ slightly); one
/// between two ticks of which one was not received is left out.
#[derive(Debug, Clone)]
pub struct PoincareSampler {
    period: f64,
    /// Instants this close to a tick are on it.
    eps: f64,
    next: u64,
    last: Option<RecordMsg>,
}

impl PoincareSampler {
    pub fn new(period: f64, tick: f64) -> Self {
        Self {
            period,
            eps: 1e-9 * tick,
            next: 0,
            last: None,
        }
    }

    /// The samples up to tick `r`, which comes after every tick pushed before.
    pub fn push(&mut self, r: &RecordMsg, out: &mut Vec<Outgoing>) {
        loop {
            let ts = self.next as f64 * self.period;
            if ts > r.t + self.eps {
                break;
            }
            if ts >= r.t - self.eps {
                out.push(Outgoing::Poincare(PoincareMessage::of(
                    self.next,
                    r.t,
                    &State::new(r.lambda1, r.lambda1_dot),
                )));
            } else if let Some(a) = self.last.filter(|a| a.seq + 1 == r.seq && a.t < ts) {
                let f = (ts - a.t) / (r.t - a.t);
                let x = State::new(
                    a.lambda1 + f * (r.lambda1 - a.lambda1),
                    a.lambda1_dot + f * (r.lambda1_dot - a.lambda1_dot),
                );
                out.push(Outgoing::Poincare(PoincareMessage::of(self.next, ts, &x)));
            }
            self.next += 1;
        }
        self.last = Some(*r);
    }
}

/// The live view of one run: telemetry messages in, messages to publish out.
#[derive(Debug, Clone)]
pub struct Feed {
    /// Messages of runs started before this (UNIX ns) are an earlier run's
    /// history on the same instance: left out.
    since_unix_ns: u64,
    /// The run followed: the first one at or after `since_unix_ns`.
    run: Option<u64>,
    throttle: Throttle,
    poincare: PoincareSampler,
    /// Ticks received and not sent yet, oldest first.
    pending: VecDeque<RecordMsg>,
    ended: bool,
}

impl Feed {
    /// `rate`: state messages a second; `period`, `tick`: the scene's, t0.
    pub fn new(rate: f64, period: f64, tick: f64, since_unix_ns: u64, now: Instant) -> Self {
        Self {
            since_unix_ns,
            run: None,
            throttle: Throttle::new(rate, now),
            poincare: PoincareSampler::new(period, tick),
            pending: VecDeque::new(),
            ended: false,
        }
    }

    /// Take in one telemetry message: its Poincaré samples and events go to
    /// `out` at once, its ticks wait for their slots ([`Feed::due`]).
    pub fn take(&mut self, msg: &TelemetryMsg, out: &mut Vec<Outgoing>) {
        if self.ended || msg.run < self.since_unix_ns || self.run.is_some_and(|r| r != msg.run) {
            return;
        }
        self.run = Some(msg.run);
        for r in msg.records() {
            self.poincare.push(r, out);
            if self.pending.len() == PENDING {
                self.pending.pop_front();
            }
            self.pending.push_back(*r);
        }
        out.extend(msg.events().iter().map(|e| Outgoing::Fault(FaultMessage::of_event(e))));
        self.ended = msg.ended();
    }

    /// The state messages whose slots are open at `now` (after the run's end
    /// its last tick at least, slot or not).
    pub fn due(&mut self, now: Instant, out: &mut Vec<Outgoing>) {
        let mut n = self.throttle.take(now, self.pending.len());
        if self.ended && n == 0 {
            n = self.pending.len().min(1);
        }
        if n == 0 {
            return;
        }
        // n ticks evenly spaced among the pending ones, the newest last.
        let len = self.pending.len();
        for j in 1..=n {
            let r = &self.pending[len * j / n - 1];
            out.push(Outgoing::State(StateMessage::of_telemetry(r)));
        }
        self.pending.clear();
    }

    /// The run's last message came (and was taken).
    pub fn ended(&self) -> bool {
        self.ended
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::telemetry::EventMsg;
    use crate::wire::telemetry::{StatusMsg, EVENT_FAULT_START, TELEMETRY_ENDED, TELEMETRY_RECORDS};

    const TICK: f64 = 0.5;

    fn record(seq: u64) -> RecordMsg {
        let t = seq as f64 * TICK;
        RecordMsg {
            seq,
            t,
            lambda1: 1.0 + t,
            lambda1_dot: 2.0 * t,
            ..RecordMsg::EMPTY
        }
    }

    /// Message `batch` of run `run` with ticks `seqs`.
    fn message(run: u64, batch: u64, seqs: impl IntoIterator<Item = u64>) -> TelemetryMsg {
        let mut m = TelemetryMsg::new(run, batch, StatusMsg::new("test"));
        for s in seqs {
            assert!(m.push_record(record(s)));
        }
        m
    }

    fn states(out: &[Outgoing]) -> Vec<u64> {
        out.iter()
            .filter_map(|o| match o {
                Outgoing::State(s) => Some(s.n),
                _ => None,
            })
            .collect()
    }

    fn poincare_samples(out: &[Outgoing]) -> Vec<PoincareMessage> {
        out.iter()
            .filter_map(|o| match o {
                Outgoing::Poincare(p) => Some(*p),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn the_throttle_opens_rate_slots_a_second_and_keeps_a_tenth_of_a_second_of_them() {
        let t0 = Instant::now();
        let mut th = Throttle::new(100.0, t0);
        assert_eq!(th.take(t0, 4), 4, "full at the start: 10 slots");
        assert_eq!(th.take(t0, 100), 6);
        assert_eq!(th.take(t0 + Duration::from_millis(5), 5), 0);
        assert_eq!(th.take(t0 + Duration::from_millis(30), 5), 3);
        // Idle for a second: 10 slots kept (100 ms), not 100.
        assert_eq!(th.take(t0 + Duration::from_millis(1030), 1000), 10);
        // A clock that went back takes nothing and opens nothing.
        assert_eq!(th.take(t0, 1000), 0);
        // Below one slot in a tenth of a second: one is kept.
        let mut slow = Throttle::new(0.5, t0);
        assert_eq!(slow.take(t0, 1), 1);
        assert_eq!(slow.take(t0 + Duration::from_secs(60), 5), 1);
    }

    #[test]
    fn a_slot_sends_the_newest_tick_and_several_slots_spread_over_the_message() {
        let t0 = Instant::now();
        let mut feed = Feed::new(100.0, 50.0, TICK, 0, t0);
        let mut out = Vec::new();
        feed.take(&message(7, 0, 0..32), &mut out);
        // 10 slots (100 ms at 100/s) are open at the start: ticks evenly
        // spaced, the newest last.
        feed.due(t0, &mut out);
        assert_eq!(states(&out), [2, 5, 8, 11, 15, 18, 21, 24, 27, 31]);
        out.clear();
        // 40 ms later: 4 slots for the 32 ticks that came meanwhile.
        feed.take(&message(7, 1, 32..64), &mut out);
        feed.due(t0 + Duration::from_millis(40), &mut out);
        assert_eq!(states(&out), [39, 47, 55, 63]);
        out.clear();
        // Slots with nothing new send nothing; the next tick takes one.
        feed.due(t0 + Duration::from_millis(50), &mut out);
        assert!(out.is_empty());
        feed.take(&message(7, 2, 64..65), &mut out);
        feed.due(t0 + Duration::from_millis(51), &mut out);
        assert_eq!(states(&out), [64]);
        out.clear();
        // The run's end: its last tick goes out without a slot.
        let mut last = message(7, 3, 65..66);
        last.flags = TELEMETRY_ENDED;
        feed.take(&last, &mut out);
        assert!(feed.ended());
        feed.due(t0 + Duration::from_millis(51), &mut out);
        assert_eq!(states(&out), [65]);
        // Nothing after the end.
        out.clear();
        feed.due(t0 + Duration::from_secs(1), &mut out);
        feed.take(&message(7, 4, 66..67), &mut out);
        feed.due(t0 + Duration::from_secs(1), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn state_messages_stay_within_the_rate_over_a_run() {
        let t0 = Instant::now();
        let rate = 60.0;
        let mut feed = Feed::new(rate, 50.0, TICK, 0, t0);
        let mut out = Vec::new();
        // 10 s of a 1.6 kHz loop: a message of 32 ticks every 20 ms, drained every 2 ms.
        let mut seq = 0;
        for ms in (0..10_000u64).step_by(2) {
            if ms % 20 == 0 {
                feed.take(&message(1, ms / 20, seq..seq + 32), &mut out);
                seq += 32;
            }
            feed.due(t0 + Duration::from_millis(ms), &mut out);
        }
        let sent = states(&out);
        assert!(sent.windows(2).all(|w| w[0] < w[1]));
        // The bucket starts full: 6 slots (100 ms) more than the rate's.
        assert!(sent.len() as f64 <= rate * 10.0 + 6.0, "{}", sent.len());
        assert!(sent.len() >= 450, "{}", sent.len());
        // At a rate above the ticks' own every tick is sent.
        let mut all = Feed::new(10_000.0, 50.0, TICK, 0, t0);
        let mut out = Vec::new();
        for b in 0..50u64 {
            all.take(&message(1, b, b * 32..(b + 1) * 32), &mut out);
            all.due(t0 + Duration::from_millis(20 * b), &mut out);
        }
        // The last message too, whole, though the run ends with it.
        let mut last = message(1, 50, 50 * 32..51 * 32);
        last.flags = TELEMETRY_ENDED;
        all.take(&last, &mut out);
        all.due(t0 + Duration::from_millis(1000), &mut out);
        assert_eq!(states(&out), (0..51 * 32).collect::<Vec<_>>());
    }

    #[test]
    fn poincare_samples_come_from_every_tick_on_or_between_ticks_and_skip_gaps() {
        let mut out = Vec::new();
        // Period 1.25 = 2.5 ticks: k = 0 on tick 0, k = 1 between ticks 2 and 3, k = 2 on tick 5.
        let mut sampler = PoincareSampler::new(1.25, TICK);
        for s in 0..6 {
            sampler.push(&record(s), &mut out);
        }
        let p = poincare_samples(&out);
        assert_eq!(
            p.iter().map(|p| (p.k, p.t)).collect::<Vec<_>>(),
            [(0, 0.0), (1, 1.25), (2, 2.5)]
        );
        // Linear between ticks 2 (t 1.0) and 3 (t 1.5): λ1 = 1 + t, λ1' = 2t.
        assert!((p[1].lambda1 - 2.25).abs() < 1e-12 && (p[1].lambda1_dot - 2.5).abs() < 1e-12);
        assert_eq!((p[2].lambda1, p[2].lambda1_dot), (3.5, 5.0));
        // k = 3 (t 3.75) falls between ticks 7 and 8; tick 7 was lost: left out.
        out.clear();
        sampler.push(&record(6), &mut out);
        sampler.push(&record(8), &mut out);
        sampler.push(&record(10), &mut out);
        assert_eq!(poincare_samples(&out).iter().map(|p| p.k).collect::<Vec<_>>(), [4]);
    }

    #[test]
    fn the_feed_follows_one_run_and_passes_every_event() {
        let t0 = Instant::now();
        let mut feed = Feed::new(60.0, 50.0, TICK, 1_000, t0);
        let mut out = Vec::new();
        // An earlier run's history on the same instance: left out.
        feed.take(&message(999, 0, 0..TELEMETRY_RECORDS as u64), &mut out);
        assert!(out.is_empty());
        let mut m = message(1_000, 0, 0..4);
        assert!(m.push_event(EventMsg::new(EVENT_FAULT_START, 1.5, None, "sensor-dropout")));
        feed.take(&m, &mut out);
        feed.take(&message(2_000, 0, 0..4), &mut out);
        feed.due(t0, &mut out);
        let faults: Vec<&FaultMessage> = out
            .iter()
            .filter_map(|o| match o {
                Outgoing::Fault(f) => Some(f),
                _ => None,
            })
            .collect();
        assert_eq!(faults.len(), 1);
        assert_eq!(
            (faults[0].event, faults[0].text.as_str(), faults[0].t),
            ("fault-start", "sensor-dropout", 1.5)
        );
        assert_eq!(states(&out), [0, 1, 2, 3], "another run's ticks are not taken");
        assert_eq!(poincare_samples(&out).len(), 1);
    }
}
