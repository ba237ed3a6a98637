//! Realtime: ticks follow the wall clock, `run.tick · t0 · time_scale`
//! seconds apart. Each tick the plant publishes its sample, waits up to
//! `realtime.deadline` of a tick from then for the answer, and integrates the
//! tick with the newest command it has (held, as an amplifier holds its last
//! input); the [`Ledger`] counts each answer on time, late or missing, and
//! the [`Watchdog`] applies the safe voltage after `safety.command_timeout`
//! without a fresh command. A plant that fell behind its schedule (the
//! machine stalled it) runs the missed ticks back to back until it has caught
//! up; their lateness is recorded. The clock starts at the controller's
//! first answer (sample 0 waits up to `safety.lockstep_wait` for it).
//!
//! Everything here sees the clock and the link through a [`Port`]: the unit
//! tests below drive it with a fake clock and a scripted controller.

use crate::cycle::{LinkStatus, TickCommand, TickExchange};
use crate::exchange::{self, Answers, Port};
use crate::ledger::Ledger;
use crate::watchdog::Watchdog;
use balloon_core::control::ControlTerms;
use balloon_core::output::{Fault, IpcStats, Latency, RealtimeStats};
use balloon_core::scene::Scene;
use balloon_core::tick::{Served, SourceStop};
use balloon_core::usage::cpu_time;
use balloon_core::wire::{CommandMsg, SampleMsg};
use std::time::{Duration, Instant};

pub struct Realtime<P> {
    port: P,
    answers: Answers,
    period: Duration,
    deadline: Duration,
    /// The instant of tick 0, and the CPU time used by then.
    started: Option<(Instant, Duration)>,
    /// That instant on CLOCK_MONOTONIC, ns, for the summary.
    origin_monotonic_ns: Option<u64>,
    /// How long sample 0 waits for its answer: the clock starts once the
    /// controller has answered (`safety.lockstep_wait`), so a controller
    /// still warming up costs no ticks at the safe voltage.
    first_wait: Duration,
    watchdog: Watchdog,
    ledger: Ledger,
    /// Samples published. Not the ticks awaited: a run stopped by its
    /// driver awaited a tick whose reading never came, and no sample went
    /// out for it.
    published: u64,
    /// The command applied last (its plan covers the ticks after it).
    applied: Option<CommandMsg>,
    /// How late each tick started against its schedule (the last one's, ns).
    lateness: Latency,
    /// When the tick awaited last was due.
    last_due: Option<Instant>,
    last_lateness: u64,
    /// Ticks in a row without a fresh command, now and at most.
    gap: (u64, u64),
    last: Option<SampleMsg>,
}

/// An answer to an older sample: counted by the ledger, and a command to
/// apply if nothing newer comes.
fn older(ledger: &mut Ledger, newest: &mut Option<(ControlTerms, CommandMsg)>, cmd: &CommandMsg) {
    ledger.answer(cmd.seq);
    if let Ok(terms) = cmd.terms() {
        if newest.is_none_or(|(_, c)| cmd.seq > c.seq) {
            *newest = Some((terms, *cmd));
        }
    }
}

impl<P: Port> Realtime<P> {
    pub fn new(port: P, scene: &Scene) -> Self {
        let period = Duration::from_secs_f64(scene.realtime_period_seconds());
        Self {
            port,
            answers: Answers::new(),
            period,
            deadline: period.mul_f64(scene.realtime.deadline),
            started: None,
            origin_monotonic_ns: None,
            first_wait: Duration::from_secs_f64(scene.safety.lockstep_wait),
            watchdog: Watchdog::new(scene),
            ledger: Ledger::default(),
            published: 0,
            applied: None,
            lateness: Latency::new(),
            last_due: None,
            last_lateness: 0,
            gap: (0, 0),
            last: None,
        }
    }

    /// When tick `n` is due.
    fn scheduled(&mut self, n: u64) -> Instant {
        let now = self.port.now();
        let (origin, _) = *self.started.get_or_insert_with(|| (now, cpu_time()));
        origin + self.period.mul_f64(n as f64)
    }

    /// Count the answers to the last sample that came after its deadline,
    /// close the books and tell the controller the run is over; the link's
    /// and the clock's figures, and the faults.
    pub fn finish(mut self) -> (IpcStats, Option<RealtimeStats>, (Vec<Fault>, u64)) {
        if let Some(last) = self.last {
            let (ledger, mut newest) = (&mut self.ledger, None);
            if let Err(e) = self.answers.drain(&mut self.port, |c| older(ledger, &mut newest, c)) {
                tracing::warn!("the last answers were not counted: {e}");
            }
            self.answers.end(&mut self.port, &last);
        }
        self.ledger.finish();
        let (wall, cpu) = self.started.map_or((Duration::ZERO, Duration::ZERO), |(origin, c)| {
            (self.port.now().duration_since(origin), cpu_time().saturating_sub(c))
        });
        let realtime = RealtimeStats {
            ticks: self.published,
            on_time_commands: self.ledger.on_time,
            late_commands: self.ledger.late,
            missing_commands: self.ledger.missing,
            longest_gap_ticks: self.gap.1,
            lateness_ns: self.lateness.percentiles(),
            period_seconds: self.period.as_secs_f64(),
            cpu_share: if wall.is_zero() {
                0.0
            } else {
                cpu.as_secs_f64() / wall.as_secs_f64()
            },
            started_unix: self
                .started
                .map(|_| balloon_core::usage::unix_seconds() - wall.as_secs_f64()),
            origin_monotonic_ns: self.origin_monotonic_ns,
        };
        let ipc = IpcStats {
            round_trip_ns: self.answers.round_trips.percentiles(),
            ticks_per_second: 0.0,
        };
        (ipc, Some(realtime), self.watchdog.finish())
    }
}

impl<P: Port> TickExchange for Realtime<P> {
    /// The driver is read at the tick's instant, not before.
    fn await_tick(&mut self, n: u64) -> Result<(), SourceStop> {
        let scheduled = self.scheduled(n);
        self.last_due = Some(scheduled);
        self.port.sleep_until(scheduled)?;
        let late = self.port.now().saturating_duration_since(scheduled);
        self.last_lateness = late.as_nanos() as u64;
        self.lateness.record(self.last_lateness);
        Ok(())
    }

    fn due(&self) -> Option<Instant> {
        self.last_due
    }

    fn link_status(&self) -> LinkStatus {
        LinkStatus {
            on_time: self.ledger.on_time,
            late: self.ledger.late,
            missing: self.ledger.missing,
            lateness_ns: Some(self.last_lateness),
            ..exchange::link_status(&self.port, &self.answers, &self.watchdog, self.applied.as_ref())
        }
    }

    fn exchange(&mut self, sample: &SampleMsg) -> Result<TickCommand, SourceStop> {
        let (n, t) = (sample.seq, sample.t);
        self.last = Some(*sample);
        let scheduled = self.scheduled(n);
        // Answers that came in since the last deadline, before this tick:
        // late ones to the last sample, or older.
        let mut newest = None;
        let ledger = &mut self.ledger;
        self.answers.drain(&mut self.port, |c| older(ledger, &mut newest, c))?;
        self.ledger.publish(n);
        self.published += 1;
        self.answers
            .publish(&mut self.port, sample, self.watchdog.safe_applied())?;
        // The controller has `deadline` of a tick from the moment the sample
        // goes out, also when the plant itself is behind its schedule.
        let wait = if n == 0 { self.first_wait } else { self.deadline };
        let deadline = self.port.now().max(scheduled) + wait;
        let ledger = &mut self.ledger;
        let answer = self
            .answers
            .await_answer(&mut self.port, n, deadline, |c| older(ledger, &mut newest, c))?;
        if answer.is_some() {
            self.ledger.answer(n);
        }
        if n == 0 {
            // Tick 1 is due a period after the controller's first answer (or
            // after the wait for it).
            self.started = Some((self.port.now(), cpu_time()));
            self.origin_monotonic_ns = Some(balloon_core::ipc::probe::monotonic_ns());
        }
        self.ledger.deadline_passed();
        // Fresh only from the wait for this sample's answer: a command
        // numbered n drained before n went out (a timed-out controller's safe
        // voltage) is an older answer.
        let (command, fresh) = match answer.and_then(|cmd| Some((self.answers.usable(&cmd)?, cmd))) {
            Some(own) => (Some(own), true),
            None => (
                newest.filter(|(_, c)| self.applied.is_none_or(|a| c.seq > a.seq)),
                false,
            ),
        };
        let chosen = match command {
            Some((mut terms, cmd)) => {
                self.applied = Some(cmd);
                // A late answer was meant for an earlier tick: what it planned
                // for this one, if it did.
                terms.voltage = cmd.planned(n).unwrap_or(terms.voltage);
                TickCommand {
                    terms: self.watchdog.fresh(t, terms),
                    served: if fresh { Served::Fresh } else { Served::Late },
                    seq: Some(cmd.seq),
                }
            }
            None => self.watchdog.silent(n, t, self.applied.as_ref()),
        };
        self.gap.0 = if chosen.served == Served::Fresh {
            0
        } else {
            self.gap.0 + 1
        };
        self.gap.1 = self.gap.1.max(self.gap.0);
        Ok(chosen)
    }
}

#[cfg(test)]
mod tests {
    //! The realtime exchange against a fake clock and a scripted controller:
    //! answers on time, late, after the next tick, or never, counted and
    //! applied as the loop's contract says.

    use super::*;
    use crate::exchange::fake::{FakePort, Reply};
    use balloon_core::scene::RawScene;
    use balloon_core::wire::{Applied, APPLIED_NONE, SAMPLE_END};

    /// 1 ms ticks (time_scale chosen for tick 0.01), deadline at half a tick.
    fn scene() -> Scene {
        let mut s = RawScene::default();
        s.run.tick = 0.01;
        s.realtime.time_scale = 1e-3 / (0.01 * s.time_unit_seconds());
        s.realtime.deadline = 0.5;
        s.safety.command_timeout = 3.5 * 0.01 * s.time_unit_seconds();
        s.validate().unwrap()
    }

    fn sample(n: u64) -> SampleMsg {
        let applied = Applied {
            seq: None,
            voltage: 0.0,
        };
        SampleMsg::new(n, n as f64 * 0.01, 1.5, None, 0, applied)
    }

    const US: Duration = Duration::from_micros(1);

    /// Run ticks 0..ticks through `script`, the plant's own work taking
    /// 20 µs a tick and `stall` more at the ticks it names; what each tick
    /// applied, the figures, and the samples published.
    fn run(
        ticks: u64,
        script: impl FnMut(u64) -> Reply,
        stall: impl Fn(u64) -> Duration,
    ) -> (Vec<TickCommand>, RealtimeStats, IpcStats, Vec<SampleMsg>) {
        let port = FakePort::new(script);
        let published = port.published.clone();
        let mut rt = Realtime::new(port, &scene());
        let mut applied = Vec::new();
        for n in 0..ticks {
            rt.await_tick(n).unwrap();
            applied.push(rt.exchange(&sample(n)).unwrap());
            rt.port.advance(20 * US + stall(n));
        }
        let (ipc, stats, _) = rt.finish();
        let published = published.borrow().clone();
        (applied, stats.unwrap(), ipc, published)
    }

    /// The histograms' resolution: three significant digits.
    fn within_resolution(got: u64, exact: u64) -> bool {
        (got as f64 - exact as f64).abs() <= 1e-3 * exact as f64
    }

    fn no_stall(_: u64) -> Duration {
        Duration::ZERO
    }

    #[test]
    fn prompt_answers_are_all_on_time_and_fresh() {
        let (applied, stats, ipc, published) = run(100, |_| Reply::After(5 * US), no_stall);
        assert_eq!(
            (stats.on_time_commands, stats.late_commands, stats.missing_commands),
            (100, 0, 0)
        );
        assert!(applied.iter().all(|c| c.served == Served::Fresh));
        assert_eq!(applied[42].seq, Some(42));
        assert_eq!(stats.longest_gap_ticks, 0);
        assert!(within_resolution(ipc.round_trip_ns.p50, 5000) && within_resolution(ipc.round_trip_ns.max, 5000));
        assert_eq!(stats.lateness_ns.max, 0);
        assert_eq!(stats.ticks, 100);
        // 100 samples and the end of the run, in order.
        assert_eq!(published.len(), 101);
        assert_eq!(published[100].flags & SAMPLE_END, SAMPLE_END);
        assert_eq!(published[100].seq, 100);
    }

    /// Found by the fault campaign on the box rig: a run its driver stopped
    /// (the box gone) awaited one tick more than it published, and counted
    /// that tick as a sample the three counts did not add up to.
    #[test]
    fn a_tick_awaited_without_its_reading_is_no_sample() {
        let mut rt = Realtime::new(FakePort::new(|_| Reply::After(5 * US)), &scene());
        for n in 0..10 {
            rt.await_tick(n).unwrap();
            rt.exchange(&sample(n)).unwrap();
            rt.port.advance(20 * US);
        }
        // Tick 10's instant comes; its reading fails, and the run stops.
        rt.await_tick(10).unwrap();
        let (_, stats, _) = rt.finish();
        let stats = stats.unwrap();
        assert_eq!(stats.ticks, 10);
        assert_eq!(
            stats.on_time_commands + stats.late_commands + stats.missing_commands,
            10
        );
    }

    #[test]
    fn late_missing_and_never_are_counted_apart_and_applied_as_they_come() {
        // n % 4: 0 on time; 1 after the deadline, before the next tick (late);
        // 2 never (missing); 3 after the next tick's answer (missing, and too
        // old to apply when it comes).
        let script = |n: u64| match n % 4 {
            0 => Reply::After(5 * US),
            1 => Reply::After(700 * US),
            2 => Reply::Never,
            _ => Reply::After(1200 * US),
        };
        let (applied, stats, _, _) = run(40, script, no_stall);
        assert_eq!(
            (stats.on_time_commands, stats.late_commands, stats.missing_commands),
            (10, 10, 20)
        );
        for (n, c) in applied.iter().enumerate() {
            let n = n as u64;
            // (how, the command's seq, the k of its plan used: 0 its own voltage)
            let expected = match n % 4 {
                0 => (Served::Fresh, n, 0),
                // Nothing new by the deadline: what the last command planned.
                1 => (Served::Planned, n - 1, 1),
                // Its own answer never comes; the late answer to n − 1 is newer
                // than the one applied: applied now, as it planned for n.
                2 => (Served::Late, n - 1, 1),
                _ => (Served::Planned, n - 2, 2),
            };
            let (served, seq, k) = expected;
            assert_eq!((c.served, c.seq), (served, Some(seq)), "tick {n}");
            let voltage = 0.01 * seq as f64 + 0.001 * k as f64;
            assert!(
                (c.terms.voltage - voltage).abs() < 1e-15,
                "tick {n}: {}",
                c.terms.voltage
            );
        }
        assert_eq!(stats.longest_gap_ticks, 3);
    }

    #[test]
    fn a_silent_controller_is_served_its_plan_then_held_then_the_safe_voltage() {
        // command_timeout = 3.5 ticks: 4 silent ticks; the plan covers 2 of
        // them, the last command is held over the third, then safe.
        let script = |n: u64| if n < 10 { Reply::After(5 * US) } else { Reply::Never };
        let (applied, stats, _, published) = run(20, script, no_stall);
        let served: Vec<Served> = applied[9..15].iter().map(|c| c.served).collect();
        use Served::*;
        assert_eq!(served, [Fresh, Planned, Planned, Held, Safe, Safe]);
        let volts: Vec<f64> = applied[10..13].iter().map(|c| c.terms.voltage).collect();
        assert_eq!(volts, [0.091, 0.092, 0.09]);
        assert_eq!(applied[12].seq, Some(9));
        assert_eq!(applied[13].seq, None);
        assert!(applied[13].terms.safe);
        assert_eq!((stats.on_time_commands, stats.missing_commands), (10, 10));
        assert_eq!(stats.longest_gap_ticks, 10);
        // The samples after the first safe tick are flagged, the ones before not.
        let outage = |n: usize| published[n].flags & balloon_core::wire::SAMPLE_OUTAGE != 0;
        assert!(!outage(13) && outage(14) && outage(19));
        assert_eq!(published[0].applied_seq, APPLIED_NONE);
    }

    #[test]
    fn a_stalled_plant_catches_up_and_its_lateness_is_recorded() {
        // A 3.2 ms stall after tick 5: ticks 6..=8 start late, back to back,
        // and their answers (5 µs) are still on time from their publication.
        let stall = |n: u64| if n == 5 { 3200 * US } else { Duration::ZERO };
        let (applied, stats, _, _) = run(20, |_| Reply::After(5 * US), stall);
        assert_eq!(
            (stats.on_time_commands, stats.late_commands, stats.missing_commands),
            (20, 0, 0)
        );
        assert!(applied.iter().all(|c| c.served == Served::Fresh));
        // Tick 6 was due at 6 ms and starts at 5 ms + 5 + 20 + 3200 µs.
        assert!(
            within_resolution(stats.lateness_ns.max, 2_225_000),
            "{:?}",
            stats.lateness_ns
        );
    }
}
