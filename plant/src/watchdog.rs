//! The plant's last line of defence: every command is clamped to
//! `[0, v_max]`, a tick without a usable command gets what the last one
//! planned for it (or that command held, beyond its plan), and
//! after `safety.command_timeout` (in ticks) of such ticks in a row the safe voltage is
//! applied until a controller answers again. Each outage is recorded as a
//! [`Fault`]; the first [`LOGGED_OUTAGES`] are logged when they start and
//! when they end, later ones only when they reach the safe voltage (a busy
//! machine's stalls would otherwise fill the log, and a `--junit` report's
//! tail of it, with lines summary.json lists anyway).

use crate::cycle::TickCommand;
use balloon_core::control::{Clamp, ControlTerms};
use balloon_core::output::Fault;
use balloon_core::scene::Scene;
use balloon_core::tick::Served;
use balloon_core::wire::CommandMsg;

/// A single tick without a command is a late command (counted by the
/// realtime figures), not yet an outage to log and record.
const MIN_OUTAGE_TICKS: u64 = 2;

/// Outages listed one by one in `summary.json`; later ones are only
/// counted, so a day of scheduler stalls at 8 kHz (about 25 a second here)
/// does not grow the plant's memory.
pub const LISTED_FAULTS: usize = 1000;

/// Outages logged when they start and end; after them, only those that
/// reach the safe voltage.
pub const LOGGED_OUTAGES: u64 = 20;

pub struct Watchdog {
    timeout_ticks: u64,
    safe_voltage: f64,
    clamp: Clamp,
    held: Option<ControlTerms>,
    /// Consecutive ticks without a usable command.
    silent_ticks: u64,
    /// When the current outage began, and whether the safe voltage is on.
    outage: Option<(f64, bool)>,
    clamped: u64,
    /// Outages whose start was logged, and whether the current one's was.
    logged: u64,
    logging: bool,
    faults: Vec<Fault>,
    /// Outages past [`LISTED_FAULTS`], counted only.
    unlisted: u64,
}

impl Watchdog {
    pub fn new(scene: &Scene) -> Self {
        Self {
            timeout_ticks: scene.command_timeout_ticks(),
            safe_voltage: scene.safety.safe_voltage,
            clamp: Clamp {
                v_max: scene.control.v_max,
            },
            held: None,
            silent_ticks: 0,
            outage: None,
            clamped: 0,
            logged: 0,
            logging: false,
            faults: Vec::new(),
            unlisted: 0,
        }
    }

    /// Whether the plant is in an outage (no usable command lately).
    pub fn in_outage(&self) -> bool {
        self.outage.is_some()
    }

    /// The outage going on, once it is one (two silent ticks): when it
    /// began, and whether the safe voltage is on.
    pub fn outage(&self) -> Option<(f64, bool)> {
        self.outage.filter(|_| self.silent_ticks >= MIN_OUTAGE_TICKS)
    }

    /// The outages recorded so far (listed or only counted).
    pub fn faults(&self) -> u64 {
        self.faults.len() as u64 + self.unlisted
    }

    /// Whether the safe voltage is on: the samples then are flagged, and the
    /// controller learns nothing from them or the transient after.
    pub fn safe_applied(&self) -> bool {
        self.outage.is_some_and(|(_, safe)| safe)
    }

    /// A usable command arrived for the tick at `t`: clamp it, close any outage.
    pub fn fresh(&mut self, t: f64, mut terms: ControlTerms) -> ControlTerms {
        let clamped = self.clamp.apply(terms.voltage);
        if clamped != terms.voltage {
            self.clamped += 1;
            if self.clamped == 1 {
                tracing::warn!(
                    t,
                    voltage = terms.voltage,
                    applied = clamped,
                    "command out of [0, v_max]: clamped (logged once)"
                );
            }
            terms.voltage = clamped;
        }
        if let Some((start, safe_applied)) = self.outage.take().filter(|_| self.silent_ticks >= MIN_OUTAGE_TICKS) {
            if self.logging || safe_applied {
                tracing::warn!(t, "controller answering again after {} silent ticks", self.silent_ticks);
            }
            let action = if safe_applied {
                format!(
                    "applied the last command's plan (held it beyond) for {} ticks, then the safe voltage {} until the controller answered",
                    self.timeout_ticks - 1,
                    self.safe_voltage
                )
            } else {
                "applied the last command's plan (held it beyond) until the controller answered".to_string()
            };
            self.record(Fault {
                kind: "controller-silent".into(),
                start_t: Some(start),
                end_t: Some(t),
                action,
            });
        }
        self.silent_ticks = 0;
        self.held = Some(terms);
        terms
    }

    /// No usable command for tick `n` at `t`: what `last`, the command
    /// applied last, planned for it (clamped), else that command held, or
    /// after the timeout the safe voltage.
    pub fn silent(&mut self, n: u64, t: f64, last: Option<&CommandMsg>) -> TickCommand {
        let (held_seq, planned) = (last.map(|c| c.seq), last.and_then(|c| c.planned(n)));
        self.silent_ticks += 1;
        let silent_ticks = self.silent_ticks;
        let outage = self.outage.get_or_insert((t, false));
        if silent_ticks == MIN_OUTAGE_TICKS {
            self.logging = self.logged < LOGGED_OUTAGES;
            if self.logging {
                self.logged += 1;
                tracing::warn!(
                    t = outage.0,
                    "no command from the controller: applying the last one's plan"
                );
                if self.logged == LOGGED_OUTAGES {
                    tracing::warn!(
                        "{LOGGED_OUTAGES} outages logged: later ones are logged only if they reach the safe voltage (summary.json lists them all)"
                    );
                }
            }
        }
        match self.held {
            Some(held) if self.silent_ticks < self.timeout_ticks => match planned {
                Some(v) => TickCommand {
                    terms: ControlTerms {
                        voltage: self.clamp.apply(v),
                        ..held
                    },
                    served: Served::Planned,
                    seq: held_seq,
                },
                None => TickCommand {
                    terms: held,
                    served: Served::Held,
                    seq: held_seq,
                },
            },
            _ => {
                if !outage.1 {
                    outage.1 = true;
                    tracing::warn!(
                        t,
                        voltage = self.safe_voltage,
                        "controller silent for {} ticks: safe voltage applied",
                        self.silent_ticks
                    );
                }
                TickCommand {
                    terms: ControlTerms::safe(self.safe_voltage),
                    served: Served::Safe,
                    seq: None,
                }
            }
        }
    }

    fn record(&mut self, fault: Fault) {
        if self.faults.len() < LISTED_FAULTS {
            self.faults.push(fault);
        } else {
            self.unlisted += 1;
        }
    }

    /// Close the books at the end of the run (an outage still open is
    /// recorded): the outages listed, and how many more there were.
    pub fn finish(&mut self) -> (Vec<Fault>, u64) {
        if let Some((start, safe_applied)) = self.outage.take().filter(|_| self.silent_ticks >= MIN_OUTAGE_TICKS) {
            let action = if safe_applied {
                "safe voltage applied until the end of the run"
            } else {
                "applied the last command's plan (held it beyond) until the end of the run"
            };
            self.record(Fault {
                kind: "controller-silent".into(),
                start_t: Some(start),
                end_t: None,
                action: action.into(),
            });
        }
        (std::mem::take(&mut self.faults), self.unlisted)
    }
}

#[cfg(test)]
mod tests {
    //! The watchdog by plain calls: each transition with the values it must give.

    use super::*;
    use balloon_core::scene::RawScene;
    use rusty_fork::rusty_fork_test;

    const SAFE: f64 = 0.05;
    const V_MAX: f64 = 0.3;

    /// Tick 0.01; the safe voltage after 5 silent ticks (4.5 ticks' worth of
    /// seconds, rounded up); commands clamped to [0, 0.3].
    fn watchdog() -> Watchdog {
        let mut raw = RawScene::default();
        raw.safety.command_timeout = 4.5 * raw.run.tick * raw.time_unit_seconds();
        raw.safety.safe_voltage = SAFE;
        raw.control.v_max = Some(V_MAX);
        let s = raw.validate().unwrap();
        assert_eq!(s.command_timeout_ticks(), 5);
        Watchdog::new(&s)
    }

    fn terms(voltage: f64) -> ControlTerms {
        ControlTerms {
            voltage,
            lambda_d: 1.9,
            error: 0.01,
            phi_pd: 0.02,
            phi_ilc: 0.03,
            safe: false,
        }
    }

    /// Command `seq`: 0.2, planning 0.21 and 0.22 for the two ticks after it.
    fn last(seq: u64) -> CommandMsg {
        CommandMsg::from_terms(seq, 0.0, &terms(0.2)).with_plan(&[0.21, 0.22])
    }

    fn served(c: &TickCommand) -> (Served, Option<u64>, f64) {
        (c.served, c.seq, c.terms.voltage)
    }

    #[test]
    fn a_fresh_command_is_clamped_into_zero_to_v_max_and_keeps_its_terms() {
        let mut w = watchdog();
        assert_eq!(w.fresh(0.0, terms(0.2)), terms(0.2));
        assert_eq!(w.fresh(0.1, terms(1.2)), terms(V_MAX));
        assert_eq!(w.fresh(0.2, terms(-0.4)), terms(0.0));
        assert_eq!(w.clamped, 2);
        assert!(!w.in_outage() && !w.safe_applied());
        assert_eq!(w.finish(), (vec![], 0));
    }

    #[test]
    fn a_silent_controller_gets_its_plan_then_its_command_held_then_the_safe_voltage() {
        let mut w = watchdog();
        let cmd = last(10);
        w.fresh(0.1, terms(0.2));
        let got: Vec<_> = (11..=16)
            .map(|n| {
                let c = w.silent(n, 0.01 * n as f64, Some(&cmd));
                (served(&c), w.safe_applied())
            })
            .collect();
        use Served::*;
        assert_eq!(
            got,
            [
                ((Planned, Some(10), 0.21), false),
                ((Planned, Some(10), 0.22), false),
                ((Held, Some(10), 0.2), false),
                ((Held, Some(10), 0.2), false),
                // The fifth silent tick: command_timeout.
                ((Safe, None, SAFE), true),
                ((Safe, None, SAFE), true),
            ]
        );
        assert!(w.in_outage());
        // Held and planned keep the last command's terms; the safe voltage has none.
        assert_eq!(w.silent(17, 0.17, Some(&cmd)).terms, ControlTerms::safe(SAFE));
        let mut fresh = watchdog();
        fresh.fresh(0.1, terms(0.2));
        assert_eq!(fresh.silent(11, 0.11, Some(&cmd)).terms, terms(0.21));
        assert_eq!(fresh.silent(12, 0.12, Some(&cmd)).terms, terms(0.22));
        assert_eq!(fresh.silent(13, 0.13, Some(&cmd)).terms, terms(0.2));
    }

    /// A writer for a test's own subscriber: what it logs, kept.
    #[derive(Clone, Default)]
    struct Captured(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl std::io::Write for Captured {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Captured {
        fn lines(&self) -> usize {
            String::from_utf8_lossy(&self.0.lock().unwrap()).lines().count()
        }
    }

    // In a process of its own (rusty-fork runs this one test alone in a
    // child of the test binary): tracing caches each call site's interest
    // process-wide, and a call site first hit by a parallel test's thread
    // while no subscriber was set can stay "never" for this test's
    // subscriber too (20 of 41 lines captured, in one fresh-clone run).
    rusty_fork_test! {
    #[test]
    fn short_outages_past_the_first_twenty_are_recorded_but_not_logged_long_ones_always_are() {
        let log = Captured::default();
        let writer = log.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .finish();
        let _logging = tracing::subscriber::set_default(subscriber);
        let mut w = watchdog();
        let cmd = last(0);
        let mut n = 0;
        let mut outage = |w: &mut Watchdog, ticks: u64| {
            w.fresh(0.01 * n as f64, terms(0.2));
            for _ in 0..ticks {
                n += 1;
                w.silent(n, 0.01 * n as f64, Some(&cmd));
            }
            n += 1;
            w.fresh(0.01 * n as f64, terms(0.2));
        };
        for _ in 0..50 {
            outage(&mut w, 2);
        }
        // A start and an end line each for the first 20, and the note.
        assert_eq!(log.lines() as u64, 2 * LOGGED_OUTAGES + 1);
        // One that reaches the safe voltage (5 ticks): that line and its end.
        outage(&mut w, 6);
        assert_eq!(log.lines() as u64, 2 * LOGGED_OUTAGES + 3);
        // A single silent tick is a late command, not an outage.
        outage(&mut w, 1);
        assert_eq!(log.lines() as u64, 2 * LOGGED_OUTAGES + 3);
        assert_eq!(w.faults(), 51, "every outage recorded");
    }
    }

    #[test]
    fn a_planned_voltage_is_clamped_too() {
        let mut w = watchdog();
        let cmd = CommandMsg::from_terms(0, 0.0, &terms(0.2)).with_plan(&[0.9, -1.0]);
        w.fresh(0.0, terms(0.2));
        assert_eq!(
            served(&w.silent(1, 0.01, Some(&cmd))),
            (Served::Planned, Some(0), V_MAX)
        );
        assert_eq!(served(&w.silent(2, 0.02, Some(&cmd))), (Served::Planned, Some(0), 0.0));
    }

    #[test]
    fn silence_before_any_command_is_the_safe_voltage_at_once() {
        let mut w = watchdog();
        let c = w.silent(0, 0.0, None);
        assert_eq!(served(&c), (Served::Safe, None, SAFE));
        assert!(c.terms.safe && w.safe_applied());
    }

    #[test]
    fn an_outage_is_recorded_from_its_first_silent_tick_to_the_answer() {
        let mut w = watchdog();
        let cmd = last(10);
        w.fresh(0.10, terms(0.2));
        w.silent(11, 0.11, Some(&cmd));
        w.silent(12, 0.12, Some(&cmd));
        w.fresh(0.13, terms(0.2));
        assert!(!w.in_outage());
        let (faults, unlisted) = w.finish();
        assert_eq!(unlisted, 0);
        assert_eq!(
            faults,
            [Fault {
                kind: "controller-silent".into(),
                start_t: Some(0.11),
                end_t: Some(0.13),
                action: "applied the last command's plan (held it beyond) until the controller answered".into(),
            }]
        );
    }

    #[test]
    fn an_outage_that_reached_the_safe_voltage_says_so_and_the_answer_ends_it() {
        let mut w = watchdog();
        let cmd = last(10);
        w.fresh(0.10, terms(0.2));
        for n in 11..=17 {
            w.silent(n, 0.01 * n as f64, Some(&cmd));
        }
        assert!(w.safe_applied());
        assert_eq!(w.fresh(0.18, terms(0.25)), terms(0.25));
        assert!(!w.safe_applied() && !w.in_outage());
        let (faults, _) = w.finish();
        assert_eq!(
            (faults.len(), faults[0].start_t, faults[0].end_t),
            (1, Some(0.11), Some(0.18))
        );
        assert_eq!(
            faults[0].action,
            "applied the last command's plan (held it beyond) for 4 ticks, then the safe voltage 0.05 until the controller answered"
        );
    }

    #[test]
    fn a_single_silent_tick_is_a_late_command_not_an_outage() {
        let mut w = watchdog();
        let cmd = last(10);
        w.fresh(0.10, terms(0.2));
        assert!(w.silent(11, 0.11, Some(&cmd)).served == Served::Planned && w.in_outage());
        w.fresh(0.12, terms(0.2));
        assert!(!w.in_outage());
        assert_eq!(w.finish(), (vec![], 0));
    }

    #[test]
    fn after_the_controller_returns_the_next_outage_starts_afresh() {
        // Resync: the answer closes the outage, resets the count of silent
        // ticks and holds the new command; the next outage is timed and
        // served from there.
        let mut w = watchdog();
        w.fresh(0.10, terms(0.2));
        for n in 11..=17 {
            w.silent(n, 0.01 * n as f64, Some(&last(10)));
        }
        w.fresh(0.18, terms(0.1));
        let next = CommandMsg::from_terms(18, 0.18, &terms(0.1)).with_plan(&[0.11]);
        let got: Vec<_> = (19..=23)
            .map(|n| served(&w.silent(n, 0.01 * n as f64, Some(&next))))
            .collect();
        use Served::*;
        assert_eq!(
            got,
            [
                (Planned, Some(18), 0.11),
                (Held, Some(18), 0.1),
                (Held, Some(18), 0.1),
                (Held, Some(18), 0.1),
                (Safe, None, SAFE),
            ]
        );
        let (faults, _) = w.finish();
        let times: Vec<_> = faults.iter().map(|f| (f.start_t, f.end_t)).collect();
        assert_eq!(times, [(Some(0.11), Some(0.18)), (Some(0.19), None)]);
    }

    #[test]
    fn an_outage_open_at_the_end_is_recorded_without_an_end() {
        let mut held = watchdog();
        held.fresh(0.10, terms(0.2));
        held.silent(11, 0.11, Some(&last(10)));
        held.silent(12, 0.12, Some(&last(10)));
        let (faults, _) = held.finish();
        assert_eq!((faults[0].start_t, faults[0].end_t), (Some(0.11), None));
        assert_eq!(
            faults[0].action,
            "applied the last command's plan (held it beyond) until the end of the run"
        );
        let mut safe = watchdog();
        safe.silent(0, 0.0, None);
        safe.silent(1, 0.01, None);
        let (faults, _) = safe.finish();
        assert_eq!((faults[0].start_t, faults[0].end_t), (Some(0.0), None));
        assert_eq!(faults[0].action, "safe voltage applied until the end of the run");
        // The books are closed: a second finish has nothing more.
        assert_eq!(safe.finish(), (vec![], 0));
    }

    #[test]
    fn outages_past_the_listed_ones_are_counted_not_kept() {
        let mut w = Watchdog::new(&Scene::builtin(&[]).unwrap());
        let command = ControlTerms {
            voltage: 0.1,
            safe: false,
            ..ControlTerms::safe(0.0)
        };
        let extra = 5;
        let last = CommandMsg::from_terms(0, 0.0, &command).with_plan(&[0.2]);
        for k in 0..(LISTED_FAULTS + extra) {
            let t = 10.0 * k as f64;
            w.fresh(t, command);
            w.silent(1, t + 1.0, Some(&last));
            w.silent(2, t + 2.0, Some(&last));
        }
        w.fresh(1e9, command);
        let (listed, unlisted) = w.finish();
        assert_eq!((listed.len(), unlisted), (LISTED_FAULTS, extra as u64));
        assert_eq!((listed[0].start_t, listed[0].end_t), (Some(1.0), Some(10.0)));
        // The first thousand are the ones kept, in order.
        let last = &listed[LISTED_FAULTS - 1];
        assert_eq!((last.start_t, last.end_t), (Some(9991.0), Some(10_000.0)));
    }

    #[test]
    fn an_outage_open_at_the_end_past_the_cap_is_counted() {
        let mut w = watchdog();
        for k in 0..LISTED_FAULTS {
            let t = 10.0 * k as f64;
            w.silent(0, t + 1.0, None);
            w.silent(1, t + 2.0, None);
            w.fresh(t + 3.0, terms(0.2));
        }
        w.silent(2, 1e6, None);
        w.silent(3, 1e6 + 1.0, None);
        let (listed, unlisted) = w.finish();
        assert_eq!((listed.len(), unlisted), (LISTED_FAULTS, 1));
        assert!(listed.iter().all(|f| f.end_t.is_some()));
    }
}
