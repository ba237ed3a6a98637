//! One controller session as a state machine without I/O: what the daemon
//! sends for each sample, timeout and interrupt, and when learning pauses.
//!
//! The daemon ([`crate::run`]) receives, hands what it got to the
//! [`Session`], sends the command it returns and saves the checkpoints it
//! asks for; the session reads no clock and touches no port or file (it logs
//! through `tracing`), so every rule here is tested without processes or
//! sleeps.
//!
//! Learning pauses for a period after an outage, a silent plant, or joining
//! a run mid-way (a restart): the transient then is not the law's to learn.
//! A fresh run from tick 0 learns from the start.

use balloon_core::control::{ControlTerms, Controller, Sample};
use balloon_core::output::ControllerStats;
use balloon_core::scene::{DerivativeSource, LoopMode, Scene};
use balloon_core::wire::{
    CommandMsg, SampleMsg, APPLIED_NONE, COMMAND_FROZEN, COMMAND_SAFE, PLAN_TICKS, SAMPLE_END, SAMPLE_OUTAGE,
    SAMPLE_STALE, WIRE_VERSION,
};
use std::time::Duration;

/// What the session knows of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Plant {
    /// Neither a sample nor a timeout yet.
    NotSeen,
    /// Samples are coming; `last` is the newest.
    Live { last: Tick },
    /// No sample came for a sample timeout (before the first one, or after
    /// `last`): the safe voltage goes out at each timeout, and the sample
    /// that ends the silence starts a frozen period.
    Silent { last: Option<Tick> },
}

impl Plant {
    fn last(self) -> Option<Tick> {
        match self {
            Plant::NotSeen => None,
            Plant::Live { last } => Some(last),
            Plant::Silent { last } => last,
        }
    }
}

/// Where a sample stood: the safe commands that follow carry on from it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Tick {
    seq: u64,
    t: f64,
}

/// What to do with a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
#[expect(
    clippy::large_enum_variant,
    reason = "the command goes by value to the daemon's stack; boxed, it would allocate at every sample"
)]
pub enum Step {
    /// Send `command`. `period_closed`: the sample closed period `k` (its
    /// seq + 1 is `k` periods), so what was learned over it is to be saved.
    Answer {
        command: CommandMsg,
        period_closed: Option<u64>,
    },
    /// The plant ended the run: nothing to send, the session is over.
    End,
}

/// The controller's side of one run: the law, what it is allowed to learn,
/// and the counters the daemon reports.
pub struct Session {
    law: Box<dyn Controller>,
    safe: ControlTerms,
    use_rate: bool,
    /// Only a realtime plant goes on without an answer; in lockstep a plan
    /// would cost the round trip for nothing.
    plans: bool,
    period_ticks: Option<u64>,
    /// Only for the log of a silent plant.
    sample_timeout: Duration,
    plant: Plant,
    /// Samples before this seq teach the law nothing. It is only ever moved,
    /// never cleared: a sequence that starts again below it (a restarted
    /// plant the controller did not see go silent) stays frozen until it.
    frozen_until: Option<u64>,
    /// The bumpless transfer after an outage.
    ramp: Ramp,
    served: ControllerStats,
}

/// Back from the safe voltage, the voltage ramps from it to the law's over
/// `ticks` ticks, counted from the last sample of the outage
/// (`safety.resume_ramp`, a bumpless transfer): the law's own answer then
/// carries the whole error the outage built up (the balloon sagged on the
/// safe voltage while its reference went on), and one tick of it can throw
/// the balloon past its snap-through, from where no voltage brings it back
/// (a voltage only inflates). The law itself runs on unchanged, and learns
/// nothing meanwhile: learning is frozen for a period after an outage.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    ticks: u64,
    /// The voltage the plant applied in the outage, and its last sample.
    from: Option<(f64, u64)>,
}

impl Ramp {
    /// The voltage at tick `n`: `law`'s, or on the way to it. The first
    /// tick after the outage's last sample gets `1/ticks` of the way.
    fn at(&self, n: u64, law: f64) -> f64 {
        match self.from {
            Some((from, last)) if n < last => from,
            Some((from, last)) if n - last + 1 < self.ticks => {
                from + (law - from) * ((n - last + 1) as f64 / self.ticks as f64)
            }
            _ => law,
        }
    }

    /// Ramp `command` for the ticks it covers; the ramp ends at the command
    /// whose tick it reaches. Its plan goes no further up the ramp than its
    /// own tick: the plan holds the law's feedback, and on the way back that
    /// is the large feedback of the error the outage built up. Ramped up
    /// open loop while the controller is silent again, it drove the balloon
    /// past its snap-through in the fault campaign (docs/campaign.md).
    fn apply(&mut self, command: &mut CommandMsg) {
        let Some((_, last)) = self.from else {
            return;
        };
        let share = |v: f64| self.at(command.seq, v);
        command.voltage = share(command.voltage);
        let len = (command.plan_len as usize).min(PLAN_TICKS);
        for v in &mut command.plan[..len] {
            *v = share(*v);
        }
        if command.seq + 1 >= last + self.ticks {
            self.from = None;
        }
    }
}

impl Session {
    /// A session running `law` (restored from a checkpoint of
    /// `restored_period` periods, if any) on `scene`'s plant.
    pub fn new(scene: &Scene, law: Box<dyn Controller>, restored_period: Option<u64>) -> Self {
        Self {
            law,
            safe: ControlTerms::safe(scene.safety.safe_voltage),
            use_rate: scene.control.derivative == DerivativeSource::Measured,
            plans: scene.run.mode == LoopMode::Realtime,
            period_ticks: scene.control_law().learning_period().map(|n| n as u64),
            sample_timeout: Duration::from_secs_f64(scene.safety.sample_timeout),
            plant: Plant::NotSeen,
            frozen_until: None,
            ramp: Ramp {
                ticks: scene.resume_ramp_ticks(),
                from: None,
            },
            served: ControllerStats {
                restored_period,
                ..ControllerStats::default()
            },
        }
    }

    /// The law, for the checkpoint of what it learned.
    pub fn law(&self) -> &dyn Controller {
        self.law.as_ref()
    }

    /// The counters so far (the daemon adds its measurements).
    pub fn served(&self) -> ControllerStats {
        self.served.clone()
    }

    /// A sample came: its answer, or the end of the run.
    pub fn on_sample(&mut self, msg: &SampleMsg) -> Step {
        if msg.flags & SAMPLE_END != 0 {
            return Step::End;
        }
        let before = self.plant;
        let was_silent = matches!(before, Plant::Silent { .. });
        if was_silent {
            tracing::warn!(seq = msg.seq, "the plant is back");
        }
        self.plant = Plant::Live {
            last: Tick { seq: msg.seq, t: msg.t },
        };
        let joined_mid_run = before.last().is_none() && msg.seq > 0;
        if msg.flags & SAMPLE_OUTAGE != 0 || joined_mid_run || was_silent {
            // Wrapping, as the release build always did: a seq that close
            // to u64::MAX is no plant's.
            self.frozen_until = Some(msg.seq.wrapping_add(self.period_ticks.unwrap_or(0)));
        }
        if msg.flags & SAMPLE_OUTAGE != 0 && self.ramp.ticks > 0 && msg.applied_voltage.is_finite() {
            self.ramp.from = Some((msg.applied_voltage, msg.seq));
        }
        let learn = self.frozen_until.is_none_or(|f| msg.seq >= f) && msg.flags & SAMPLE_STALE == 0;
        self.served.replaced_inputs += u64::from(msg.replaced_input().is_some());
        let mut command = answer(self.law.as_mut(), msg, self.use_rate, learn, &self.safe, self.plans);
        if command.flags & COMMAND_SAFE != 0 {
            self.served.safe += 1;
        } else {
            self.ramp.apply(&mut command);
            self.served.answered += 1;
        }
        let period_closed = self.period_ticks.and_then(|n| {
            let done = msg.seq.wrapping_add(1);
            done.is_multiple_of(n).then_some(done / n)
        });
        Step::Answer { command, period_closed }
    }

    /// No sample for the sample timeout: the safe voltage, and the plant is
    /// silent (said once; learning is frozen by not feeding the law, and for
    /// a period after it is back).
    pub fn on_timeout(&mut self) -> CommandMsg {
        if !matches!(self.plant, Plant::Silent { .. }) {
            tracing::warn!(
                "no sample from the plant for {:?}: safe voltage published, learning frozen",
                self.sample_timeout
            );
            self.plant = Plant::Silent {
                last: self.plant.last(),
            };
        }
        self.safe_command()
    }

    /// A signal: the safe voltage, then the session is over.
    pub fn on_interrupt(&mut self) -> CommandMsg {
        self.served.interrupted = true;
        self.safe_command()
    }

    /// The safe voltage for the tick after the last sample (tick 0 if none came).
    fn safe_command(&mut self) -> CommandMsg {
        let (seq, t) = self.plant.last().map_or((0, 0.0), |l| (l.seq.wrapping_add(1), l.t));
        self.served.safe += 1;
        CommandMsg::from_terms(seq, t, &self.safe)
    }
}

/// The command answering `msg`: the law's, with its plan for the ticks
/// after if `plan`, or the safe voltage (no plan) for a sample that cannot be used (a
/// non-finite stretch or time): a bad sample never reaches the law. With
/// `learn` false a learning law applies what it learned but learns nothing;
/// what the plant applied over the tick before, if it was not this law's
/// answer, is learned first ([`Controller::replaced`]).
pub fn answer(
    law: &mut dyn Controller,
    msg: &SampleMsg,
    use_rate: bool,
    learn: bool,
    safe: &ControlTerms,
    plan: bool,
) -> CommandMsg {
    if !(msg.lambda1.is_finite() && msg.lambda1 > 0.0 && msg.t.is_finite() && msg.reading_t.is_finite()) {
        tracing::warn!(
            seq = msg.seq,
            "unusable sample (λ1 = {}, t = {}, measured at {}): safe voltage",
            msg.lambda1,
            msg.t,
            msg.reading_t
        );
        return CommandMsg::from_terms(msg.seq, msg.t, safe);
    }
    if msg.version != WIRE_VERSION {
        tracing::warn!(
            seq = msg.seq,
            version = msg.version,
            "sample of another wire version: safe voltage"
        );
        return CommandMsg::from_terms(msg.seq, msg.t, safe);
    }
    // The plant held or replaced the command over the tick before: learn
    // from what it applied (the law ignores it if it did not learn then) —
    // unless this sample learns nothing (an outage, a frozen period) or the
    // input was the safe voltage: what the loop did then is not the law's.
    if let Some(voltage) = msg
        .replaced_input()
        .filter(|_| learn && msg.applied_seq != APPLIED_NONE)
    {
        law.replaced(msg.seq - 1, voltage);
    }
    let sample = Sample {
        n: msg.seq,
        t: msg.t,
        reading_t: msg.reading_t,
        lambda1: msg.lambda1,
        lambda1_dot: if use_rate { msg.rate() } else { None },
        learn,
        stale: msg.flags & SAMPLE_STALE != 0,
    };
    let terms = law.command(&sample);
    let mut command = CommandMsg::from_terms(msg.seq, msg.t, &terms);
    if !learn {
        command.flags |= COMMAND_FROZEN;
    }
    if !plan {
        return command;
    }
    let mut ahead = [0.0; PLAN_TICKS];
    law.plan(&sample, &terms, &mut ahead);
    command.with_plan(&ahead)
}

#[cfg(test)]
mod tests {
    use super::*;
    use balloon_core::control;
    use balloon_core::scene::Safety;
    use std::sync::{Arc, Mutex};

    /// The default period: 50 t0 of 0.01 t0 ticks.
    const PERIOD: u64 = 5000;
    const SAFE_VOLTAGE: f64 = 0.05;

    fn scene(mode: &str) -> Scene {
        Scene::builtin(&[
            "control.kind=ilc-pd".into(),
            "control.kp=2".into(),
            "control.kd=8".into(),
            format!("safety.safe_voltage={SAFE_VOLTAGE}"),
            format!("run.mode={mode}"),
        ])
        .unwrap()
    }

    fn session_in(mode: &str) -> Session {
        let scene = scene(mode);
        assert_eq!(scene.control_law().learning_period(), Some(PERIOD as usize));
        Session::new(&scene, control::from_scene(&scene, 1.8172), None)
    }

    fn session() -> Session {
        session_in("lockstep")
    }

    /// Sample `seq` after the law's own answer to `seq − 1` (off the
    /// reference, so a tick learned is a tick whose memory is no longer 0).
    fn sample(seq: u64, flags: u32) -> SampleMsg {
        SampleMsg {
            seq,
            t: seq as f64 * 0.01,
            lambda1: 1.8,
            lambda1_dot: 0.0,
            flags,
            version: WIRE_VERSION,
            applied_seq: seq.wrapping_sub(1),
            applied_voltage: 0.1,
            reading_t: seq as f64 * 0.01,
        }
    }

    /// The learned memory at tick `n`'s slot of the period.
    fn learned(s: &Session, n: u64) -> f64 {
        s.law().learned().unwrap()[(n % PERIOD) as usize]
    }

    fn command(step: Step) -> CommandMsg {
        match step {
            Step::Answer { command, .. } => command,
            Step::End => panic!("the session ended"),
        }
    }

    fn counters(s: &Session) -> (u64, u64, u64) {
        let served = s.served();
        (served.answered, served.safe, served.replaced_inputs)
    }

    /// What the session logs while `f` runs.
    fn logged(f: impl FnOnce()) -> String {
        #[derive(Clone, Default)]
        struct Log(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Log {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(buf);
                Ok(buf.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let log = Log::default();
        let writer = log.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .finish();
        tracing::subscriber::with_default(subscriber, f);
        let bytes = log.0.lock().unwrap().clone();
        String::from_utf8(bytes).unwrap()
    }

    #[test]
    fn a_fresh_run_learns_from_tick_0() {
        let mut s = session();
        let cmd = command(s.on_sample(&sample(0, 0)));
        assert_eq!((cmd.seq, cmd.flags & COMMAND_SAFE), (0, 0));
        assert_ne!(learned(&s, 0), 0.0, "tick 0 is learned");
        assert_eq!(s.frozen_until, None);
        assert_eq!(
            s.plant,
            Plant::Live {
                last: Tick { seq: 0, t: 0.0 }
            }
        );
        command(s.on_sample(&sample(1, 0)));
        assert_ne!(learned(&s, 1), 0.0);
        assert_eq!(counters(&s), (2, 0, 0));
    }

    #[test]
    fn joining_a_run_mid_way_freezes_learning_for_a_period() {
        let mut s = session();
        let cmd = command(s.on_sample(&sample(7000, 0)));
        // Answered by the law, not learned, and the command says so.
        assert_eq!((cmd.seq, cmd.flags), (7000, COMMAND_FROZEN));
        assert_eq!(learned(&s, 7000), 0.0);
        assert_eq!(s.frozen_until, Some(7000 + PERIOD));
        let cmd = command(s.on_sample(&sample(7000 + PERIOD - 1, 0)));
        assert_eq!(
            learned(&s, 7000 + PERIOD - 1),
            0.0,
            "the period's last tick is frozen too"
        );
        assert_eq!(cmd.flags, COMMAND_FROZEN);
        let cmd = command(s.on_sample(&sample(7000 + PERIOD, 0)));
        assert_ne!(learned(&s, 7000 + PERIOD), 0.0, "learning resumes a period later");
        assert_eq!(cmd.flags, 0);
        assert_eq!(counters(&s), (3, 0, 0));
    }

    #[test]
    fn an_outage_sample_freezes_learning_for_a_period_from_it() {
        let mut s = session();
        for seq in 0..3 {
            command(s.on_sample(&sample(seq, 0)));
        }
        let cmd = command(s.on_sample(&sample(3, SAMPLE_OUTAGE)));
        assert_eq!((cmd.seq, cmd.flags & COMMAND_SAFE), (3, 0), "answered by the law");
        assert_eq!(learned(&s, 3), 0.0, "the outage sample is not learned");
        assert_eq!(s.frozen_until, Some(3 + PERIOD));
        // Tick 2's slot, learned at tick 2, is left as it is a period later.
        let slot_2 = learned(&s, 2);
        assert_ne!(slot_2, 0.0);
        command(s.on_sample(&sample(2 + PERIOD, 0)));
        assert_eq!(learned(&s, 2), slot_2);
        command(s.on_sample(&sample(3 + PERIOD, 0)));
        assert_ne!(learned(&s, 3), 0.0, "learning resumes at the outage's tick a period on");
        assert_eq!(counters(&s), (6, 0, 0));
    }

    #[test]
    fn a_timeout_publishes_the_safe_voltage_for_the_next_tick_once_told() {
        let mut s = session();
        command(s.on_sample(&sample(0, 0)));
        command(s.on_sample(&sample(1, 0)));
        let mut timeouts = Vec::new();
        let log = logged(|| timeouts.extend([s.on_timeout(), s.on_timeout()]));
        for cmd in &timeouts {
            assert_eq!(
                (cmd.seq, cmd.t, cmd.voltage, cmd.flags, cmd.plan_len),
                (2, 0.01, SAFE_VOLTAGE, COMMAND_SAFE, 0)
            );
        }
        assert_eq!(log.matches("no sample from the plant for 500ms").count(), 1, "{log}");
        assert_eq!(
            s.plant,
            Plant::Silent {
                last: Some(Tick { seq: 1, t: 0.01 })
            }
        );
        assert_eq!(counters(&s), (2, 2, 0));
    }

    #[test]
    fn a_timeout_before_any_sample_is_the_safe_voltage_at_tick_0() {
        let mut s = session();
        let cmd = s.on_timeout();
        assert_eq!(
            (cmd.seq, cmd.t, cmd.voltage, cmd.flags),
            (0, 0.0, SAFE_VOLTAGE, COMMAND_SAFE)
        );
        assert_eq!(s.plant, Plant::Silent { last: None });
        // Then even a sample 0 ends a silence: its period is not learned.
        let log = logged(|| {
            command(s.on_sample(&sample(0, 0)));
        });
        assert!(log.contains("the plant is back"), "{log}");
        assert_eq!(learned(&s, 0), 0.0);
        assert_eq!(s.frozen_until, Some(PERIOD));
    }

    #[test]
    fn the_plant_back_after_a_silence_freezes_learning_for_a_period() {
        let mut s = session();
        command(s.on_sample(&sample(0, 0)));
        command(s.on_sample(&sample(1, 0)));
        s.on_timeout();
        let log = logged(|| {
            command(s.on_sample(&sample(2, 0)));
        });
        assert_eq!(log.matches("the plant is back").count(), 1, "{log}");
        assert_eq!(
            s.plant,
            Plant::Live {
                last: Tick { seq: 2, t: 0.02 }
            }
        );
        assert_eq!(learned(&s, 2), 0.0, "the sample after the silence is not learned");
        assert_eq!(s.frozen_until, Some(2 + PERIOD));
        let slot_1 = learned(&s, 1);
        command(s.on_sample(&sample(1 + PERIOD, 0)));
        assert_eq!(learned(&s, 1), slot_1, "still frozen a tick before the period is over");
        let log = logged(|| {
            command(s.on_sample(&sample(2 + PERIOD, 0)));
        });
        assert_ne!(learned(&s, 2), 0.0, "learning resumes a period after the plant is back");
        assert_eq!(log, "", "being back is said once");
        assert_eq!(counters(&s), (5, 1, 0));
    }

    #[test]
    fn a_stale_sample_is_answered_but_not_learned() {
        let mut s = session();
        command(s.on_sample(&sample(0, 0)));
        let cmd = command(s.on_sample(&sample(1, SAMPLE_STALE)));
        assert_eq!((cmd.seq, cmd.flags & COMMAND_SAFE), (1, 0));
        assert_eq!(learned(&s, 1), 0.0);
        // A stale reading freezes nothing after it.
        assert_eq!(s.frozen_until, None);
        command(s.on_sample(&sample(2, 0)));
        assert_ne!(learned(&s, 2), 0.0);
        assert_eq!(counters(&s), (3, 0, 0));
    }

    #[test]
    fn the_end_of_the_run_ends_the_session_and_changes_nothing() {
        let mut s = session();
        command(s.on_sample(&sample(0, 0)));
        s.on_timeout();
        let log = logged(|| assert_eq!(s.on_sample(&sample(1, SAMPLE_END)), Step::End));
        assert_eq!(log, "", "an end of run is not the plant coming back");
        assert_eq!(learned(&s, 1), 0.0);
        assert_eq!(
            s.plant,
            Plant::Silent {
                last: Some(Tick { seq: 0, t: 0.0 })
            }
        );
        assert_eq!(counters(&s), (1, 1, 0));
        assert!(!s.served().interrupted);
    }

    #[test]
    fn an_interrupt_publishes_the_safe_voltage_and_marks_the_session_interrupted() {
        let mut s = session();
        for seq in 0..5 {
            command(s.on_sample(&sample(seq, 0)));
        }
        let cmd = s.on_interrupt();
        assert_eq!(
            (cmd.seq, cmd.t, cmd.voltage, cmd.flags),
            (5, 0.04, SAFE_VOLTAGE, COMMAND_SAFE)
        );
        assert!(s.served().interrupted);
        assert_eq!(counters(&s), (5, 1, 0));
        let mut early = session();
        assert_eq!(early.on_interrupt().seq, 0, "before any sample: tick 0");
        assert!(early.served().interrupted);
    }

    #[test]
    fn a_sample_of_another_wire_version_gets_the_safe_voltage() {
        let mut s = session_in("realtime");
        let own = command(s.on_sample(&sample(0, 0)));
        assert_eq!(own.plan_len as usize, PLAN_TICKS, "a realtime plant gets plans");
        let mut other = sample(1, 0);
        other.version = WIRE_VERSION - 1;
        let cmd = command(s.on_sample(&other));
        assert_eq!(
            (cmd.seq, cmd.voltage, cmd.flags, cmd.plan_len),
            (1, SAFE_VOLTAGE, COMMAND_SAFE, 0)
        );
        assert_eq!(learned(&s, 1), 0.0, "it reached no law");
        assert_eq!(counters(&s), (1, 1, 0));
    }

    #[test]
    fn lockstep_commands_carry_no_plan() {
        let mut s = session();
        assert_eq!(command(s.on_sample(&sample(0, 0))).plan_len, 0);
    }

    #[test]
    fn replaced_inputs_are_counted_and_learned_only_when_learning() {
        // Tick 2 was served with command 1 held at 0.5: sample 3 says so.
        let held = |flags| SampleMsg {
            applied_seq: 1,
            applied_voltage: 0.5,
            ..sample(3, flags)
        };
        let run = |flags| {
            let mut s = session();
            for seq in 0..3 {
                command(s.on_sample(&sample(seq, 0)));
            }
            let own = learned(&s, 2);
            command(s.on_sample(&held(flags)));
            (s, own)
        };
        let (mut learning, own) = run(0);
        assert_ne!(learned(&learning, 2), own, "learned as applied");
        assert_eq!(counters(&learning), (4, 0, 1));
        let (frozen, own) = run(SAMPLE_OUTAGE);
        assert_eq!(learned(&frozen, 2), own, "an outage sample corrects nothing");
        assert_eq!(counters(&frozen), (4, 0, 1), "but the replaced input is counted");
        // The safe voltage over tick 3: counted, never learned.
        let slot_3 = learned(&learning, 3);
        command(learning.on_sample(&SampleMsg {
            applied_seq: APPLIED_NONE,
            applied_voltage: 0.0,
            ..sample(4, 0)
        }));
        assert_eq!(learned(&learning, 3), slot_3);
        assert_eq!(counters(&learning), (5, 0, 2));
    }

    #[test]
    fn the_sample_closing_a_period_asks_for_its_checkpoint() {
        let mut s = session();
        let closed = |step: Step| match step {
            Step::Answer { period_closed, .. } => period_closed,
            Step::End => panic!("the session ended"),
        };
        assert_eq!(closed(s.on_sample(&sample(0, 0))), None);
        assert_eq!(closed(s.on_sample(&sample(PERIOD - 2, 0))), None);
        assert_eq!(closed(s.on_sample(&sample(PERIOD - 1, 0))), Some(1));
        assert_eq!(closed(s.on_sample(&sample(PERIOD, 0))), None);
        // Even a sample answered with the safe voltage closes its period.
        let mut bad = sample(2 * PERIOD - 1, 0);
        bad.lambda1 = f64::NAN;
        let step = s.on_sample(&bad);
        assert_eq!(command(step).flags, COMMAND_SAFE);
        assert_eq!(closed(step), Some(2));
        assert_eq!(s.on_sample(&sample(3 * PERIOD - 1, SAMPLE_END)), Step::End);
    }

    #[test]
    fn the_safe_voltage_and_outage_samples_teach_a_learning_law_nothing() {
        let scene = Scene::builtin(&["control.kind=ilc-pd".into(), "control.ilc_start=0".into()]).unwrap();
        let safe = ControlTerms::safe(0.0);
        let mut law = control::from_scene(&scene, 1.8172);
        answer(law.as_mut(), &sample(7, 0), true, true, &safe, false);
        let learned = law.learned().unwrap().to_vec();
        // Tick 7 got the safe voltage; sample 8 is an outage sample: no learning.
        let outage = SampleMsg {
            applied_seq: APPLIED_NONE,
            applied_voltage: 0.0,
            ..sample(8, SAMPLE_OUTAGE)
        };
        answer(law.as_mut(), &outage, true, false, &safe, false);
        assert_eq!(law.learned().unwrap()[7], learned[7]);
        // A sample of another wire version gets the safe voltage and reaches no law.
        let mut other = sample(9, 0);
        other.version = 1;
        let cmd = answer(law.as_mut(), &other, true, true, &ControlTerms::safe(0.25), true);
        assert_eq!(
            (cmd.voltage, cmd.flags & COMMAND_SAFE, cmd.plan_len),
            (0.25, COMMAND_SAFE, 0)
        );
    }

    /// The rig's loop (`config/rig-realtime-g5.toml`) in this process: the
    /// balloon, a session, and the plant's handling of a controller that
    /// stalls for `len` ticks from tick `start` (its answers stop; the plant
    /// applies the last command's plan for `safety.command_timeout`, then
    /// the safe voltage, and flags its samples `OUTAGE`; the controller's
    /// first sample after it is the outage's last). The largest λ1 from the
    /// outage on, or ∞ if the balloon left the model's domain (the run's
    /// exit 3).
    fn peak_after_outage(resume_ramp: f64, start: u64, len: u64) -> f64 {
        peak_after_outages(resume_ramp, &[(start, len)])
    }

    /// [`peak_after_outage`] with several outages, `(start, len)` in order.
    fn peak_after_outages(resume_ramp: f64, outages: &[(u64, u64)]) -> f64 {
        use balloon_core::model::{Dynamics, Held, State};
        use balloon_core::scene::{dispatch, SceneVisitor};
        use balloon_core::wire::Applied;
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/rig-realtime-g5.toml");
        let scene = Scene::load(
            std::path::Path::new(path),
            &[format!("safety.resume_ramp={resume_ramp}")],
        )
        .unwrap();
        let begin = balloon_core::job::start(&scene).unwrap();
        let lambda_eq = begin.lambda_eq().unwrap();
        struct Loop<'a> {
            scene: &'a Scene,
            x0: State,
            lambda_eq: f64,
            outages: &'a [(u64, u64)],
        }
        impl SceneVisitor for Loop<'_> {
            type Output = f64;
            fn visit<M: Dynamics, I: balloon_core::integrate::Integrator + Clone>(
                self,
                model: M,
                mut integrator: I,
            ) -> f64 {
                let scene = self.scene;
                let mut session = Session::new(scene, control::from_scene(scene, self.lambda_eq), None);
                let (tick, timeout) = (scene.run.tick, scene.command_timeout_ticks());
                let safe = scene.safety.safe_voltage;
                let (mut x, mut last, mut applied) = (
                    self.x0,
                    None::<CommandMsg>,
                    Applied {
                        seq: None,
                        voltage: safe,
                    },
                );
                let mut peak: f64 = 0.0;
                let (first, &(last_start, last_len)) = (self.outages[0].0, self.outages.last().expect("an outage"));
                for n in 0..last_start + last_len + 1000 {
                    // The outage tick n is in, and the one whose end it is.
                    let within = self.outages.iter().find(|(s, l)| (*s..s + l).contains(&n));
                    let ending = self.outages.iter().find(|(s, l)| n == s + l);
                    let on_safe = within.or(ending).is_some_and(|(s, _)| n > s + timeout);
                    let flags = if on_safe { SAMPLE_OUTAGE } else { 0 };
                    let msg = SampleMsg::new(n, n as f64 * tick, x[0], Some(x[1]), flags, applied);
                    let voltage = if let Some((start, _)) = within {
                        let c = last.expect("a command before the outage");
                        if n - start < timeout {
                            c.planned(n).unwrap_or(c.voltage)
                        } else {
                            safe
                        }
                    } else {
                        let Step::Answer { command, .. } = session.on_sample(&msg) else {
                            panic!("no end sample here")
                        };
                        last = Some(command);
                        command.voltage
                    }
                    .clamp(0.0, scene.control.v_max.unwrap_or(f64::INFINITY));
                    applied = Applied {
                        seq: within.is_none().then_some(n),
                        voltage,
                    };
                    x = match balloon_core::tick::advance(
                        &model,
                        &mut integrator,
                        Held(voltage),
                        n as f64 * tick,
                        x,
                        tick,
                    ) {
                        Ok(next) => next,
                        Err(_) => return f64::INFINITY,
                    };
                    if n >= first {
                        peak = peak.max(x[0]);
                    }
                }
                peak
            }
        }
        dispatch(
            &scene,
            Loop {
                scene: &scene,
                x0: begin.x0,
                lambda_eq,
                outages,
            },
        )
    }

    #[test]
    fn after_an_outage_the_ramp_takes_the_kick_out_of_the_return() {
        // Outages of 30 to 200 ticks (18–120 ms at 1.6 kHz) from every
        // sixth tick of a period, once ILC-PD has converged (period 20). The
        // balloon at rest on its reference peaks at 1.888; the law's first
        // answer without a ramp throws it to 2.03, a third of the way to the
        // unstable equilibrium at the safe voltage (3.10, `balloon
        // equilibrium --set load.v_dc=0`), past which it snaps through.
        let worst = |ramp: f64| {
            let mut worst = (0.0f64, 0, 0);
            for len in [30, 45, 61, 78, 100, 140, 200] {
                for phase in (0..100).step_by(6) {
                    let peak = peak_after_outage(ramp, 2000 + phase, len);
                    if peak > worst.0 {
                        worst = (peak, len, phase);
                    }
                }
            }
            worst
        };
        let (without, with) = (worst(0.0), worst(Safety::default().resume_ramp));
        eprintln!("worst peaks (λ1, outage ticks, phase): without a ramp {without:?}, with {with:?}");
        assert!(without.0 > 2.0, "without a ramp: {without:?}");
        assert!(with.0 < 1.9, "with the ramp: {with:?}");
    }

    #[test]
    fn the_ramp_goes_from_the_safe_voltage_to_the_law_in_its_ticks_plan_included() {
        let mut ramp = Ramp {
            ticks: 4,
            from: Some((0.0, 10)),
        };
        let mut cmd = CommandMsg::from_terms(10, 0.1, &ControlTerms::safe(0.0));
        cmd.voltage = 0.4;
        cmd.flags = 0;
        let cmd = cmd.with_plan(&[0.4; 5]);
        let mut first = cmd;
        ramp.apply(&mut first);
        // Ticks 10, 11, 12 get 1/4, 2/4, 3/4 of the way; 13 on, the law.
        // Tick 10's plan stays at its share: it holds the law's feedback.
        assert_eq!(first.voltage, 0.1);
        assert_eq!(&first.plan[..5], &[0.1; 5]);
        assert!(ramp.from.is_some(), "the ramp goes on to tick 13");
        let mut later = CommandMsg { seq: 13, ..cmd };
        ramp.apply(&mut later);
        assert_eq!((later.voltage, ramp.from), (0.4, None));
        // Once over, nothing is changed.
        let mut after = CommandMsg { seq: 14, ..cmd };
        ramp.apply(&mut after);
        assert_eq!(after, CommandMsg { seq: 14, ..cmd });
    }

    #[test]
    fn an_outage_sample_starts_the_ramp_and_without_outage_the_law_goes_out_unchanged() {
        let mut plain = session_in("realtime");
        let mut ramped = session_in("realtime");
        let law = command(plain.on_sample(&sample(100, 0)));
        let first = command(ramped.on_sample(&SampleMsg {
            applied_voltage: SAFE_VOLTAGE,
            ..sample(100, SAMPLE_OUTAGE)
        }));
        let ticks = scene("realtime").resume_ramp_ticks() as f64;
        assert!(ticks > 1.0);
        let expected = SAFE_VOLTAGE + (law.voltage - SAFE_VOLTAGE) / ticks;
        assert!(
            (first.voltage - expected).abs() < 1e-12,
            "{} vs {expected}",
            first.voltage
        );
        // A session that saw no outage answers as its law does.
        let mut again = session_in("realtime");
        assert_eq!(command(again.on_sample(&sample(100, 0))), law);
    }

    #[test]
    fn a_second_outage_during_the_ramp_does_not_drive_the_balloon_up_open_loop() {
        // The fault campaign's run 98 (seed 28): the controller back from an outage,
        // ramping, then silent again for a few ticks. The plant applies the
        // last command's plan: were it to go on up the ramp towards the
        // law's large held feedback, it would drive the rising balloon on.
        let mut worst = (0.0f64, 0, 0, 0);
        for first in [30, 45, 61] {
            for gap in [3, 6, 10, 15] {
                for second in [13, 20, 30] {
                    for phase in (0..100).step_by(12) {
                        let start = 2000 + phase;
                        let outages = [(start, first), (start + first + gap, second)];
                        let peak = peak_after_outages(Safety::default().resume_ramp, &outages);
                        if peak > worst.0 {
                            worst = (peak, first, gap, second);
                        }
                    }
                }
            }
        }
        // Measured: 2.18 (45, 10, 20); no ramp, 2.24; the ramp's first
        // version, whose plan went on up the ramp, 7.58: the snap-through
        // to the stable large stretch the campaign's run 98 ended on (7.58).
        eprintln!("worst peak (λ1, first outage, ticks between, second outage): {worst:?}");
        assert!(worst.0 < 2.3, "{worst:?}");
    }
}
