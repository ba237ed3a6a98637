//! The plant's tick: read the driver, exchange with the controller, write
//! the driver — ros2_control's read → update → write, with the controller
//! across the wire. The same cycle runs the model, a mock rig, a replay or a
//! real device; it records what it saw and always deactivates the driver,
//! whatever stopped the run.

use crate::driver::{Driver, DriverError, ReadStatus, Reading};
use crate::driver_log::DriverLog;
use balloon_core::control::ControlTerms;
use balloon_core::model::State;
use balloon_core::tick::{
    self, Between, Event, EventKind, Observer, Outcome, Record, RunError, Schedule, Served, SourceStop,
};
use balloon_core::units::Scales;
#[cfg(doc)]
use balloon_core::wire::COMMAND_FROZEN;
use balloon_core::wire::{Applied, SampleMsg, SAMPLE_STALE};
use std::time::Instant;

/// What the plant applies over a tick, and how it came by it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickCommand {
    /// The command's terms (clamped by the watchdog).
    pub terms: ControlTerms,
    pub served: Served,
    /// The sample the command answered (`None`: the safe voltage).
    pub seq: Option<u64>,
}

/// The plant's side of each tick's exchange with the controller, paced and
/// accounted as the loop mode says ([`Lockstep`](crate::lockstep::Lockstep)
/// or [`Realtime`](crate::realtime::Realtime), over a
/// [`Port`](crate::exchange::Port)).
pub trait TickExchange {
    /// Wait for tick `n`'s instant (realtime); lockstep goes on at once.
    fn await_tick(&mut self, n: u64) -> Result<(), SourceStop>;
    /// Send tick `sample.seq`'s sample (as it goes on the wire, without the
    /// link's own flags); what to apply over the tick.
    fn exchange(&mut self, sample: &SampleMsg) -> Result<TickCommand, SourceStop>;
    /// The link's status after the last exchange, for the telemetry.
    fn link_status(&self) -> LinkStatus {
        LinkStatus::default()
    }
    /// When the tick awaited last was due on the wall clock (realtime; a
    /// lockstep tick has no instant).
    fn due(&self) -> Option<Instant> {
        None
    }
}

/// The link's status after a tick's exchange, as counts so far: what the
/// telemetry shows live (summary.json has the whole run's figures at the end).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkStatus {
    /// Answers so far: on time, late, missing (realtime: closed samples).
    pub on_time: u64,
    pub late: u64,
    pub missing: u64,
    /// How late this tick started against its schedule, ns (realtime).
    pub lateness_ns: Option<u64>,
    /// This tick's sample → answer, ns, if it was answered in time.
    pub round_trip_ns: Option<u64>,
    /// Commands from another controller process than before, so far.
    pub peer_restarts: u64,
    /// The outage going on: since when, and whether the safe voltage is on.
    pub outage: Option<(f64, bool)>,
    /// Outages recorded so far.
    pub faults: u64,
    /// The controller learned nothing from the sample the applied command
    /// answered ([`COMMAND_FROZEN`]).
    pub frozen: bool,
}

/// The faults and restarts that `now` shows against `before`, the link's
/// status a tick earlier, as events at `t`: for the telemetry and the
/// recording (`run.mcap`), in the same words.
pub fn events(before: &LinkStatus, now: &LinkStatus, t: f64, mut emit: impl FnMut(Event)) {
    let event = |kind, t, since, text: &str| Event {
        kind,
        t,
        since,
        text: text.to_string(),
    };
    if now.peer_restarts > before.peer_restarts {
        let text = format!("controller restarted ({} so far)", now.peer_restarts);
        emit(event(EventKind::ControllerRestart, t, None, &text));
    }
    let safe_voltage = |since: f64| {
        let text = "controller-silent: safe voltage applied (safety.command_timeout)";
        event(EventKind::FaultStart, t, Some(since), text)
    };
    match (before.outage, now.outage) {
        (None, Some((since, safe))) => {
            let text = "controller-silent: applying the last command's plan";
            emit(event(EventKind::FaultStart, since, None, text));
            if safe {
                emit(safe_voltage(since));
            }
        }
        (Some((_, false)), Some((since, true))) => emit(safe_voltage(since)),
        (Some((since, safe)), None) => {
            let text = if safe {
                "controller-silent: answering again (the safe voltage was applied)"
            } else {
                "controller-silent: answering again"
            };
            emit(event(EventKind::FaultEnd, t, Some(since), text));
        }
        _ => {}
    }
}

/// Who watches the cycle live: each tick's record, how its reading was, and
/// the link's status (the plant's [`Telemetry`](crate::telemetry::Telemetry)).
pub trait Watcher {
    fn tick(&mut self, record: &Record, stale: bool, dropped_readings: u64, link: &LinkStatus);
}

/// How a run through a driver ended.
pub struct CycleOutcome<E> {
    pub outcome: Outcome<E>,
    /// The voltage the driver left applied when deactivated, V (`None`: its
    /// deactivation failed, which is logged).
    pub left_volts: Option<f64>,
    /// Readings the driver dropped.
    pub dropped: u64,
}

/// How far from the safe voltage a deactivated driver may say it is (a
/// monitor output's reading error), V.
pub const SAFE_TOLERANCE_VOLTS: f64 = 1.0;

/// How a cycle is set up: its ticks, the crossing to the driver's SI units
/// and the safe voltage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setup {
    pub schedule: Schedule,
    pub scales: Scales,
    /// The safe voltage, V: where activation and deactivation leave the driver.
    pub safe_volts: f64,
}

/// Run `setup.schedule.ticks` ticks through `driver`; every sample goes to
/// `observer`, and to `log` if there is one. The driver is deactivated at
/// the end whatever happened; if that fails or leaves another voltage than
/// the safe voltage, a run that had not failed yet fails with it.
pub fn run<D: Driver + ?Sized, X: TickExchange + ?Sized, O: Observer>(
    driver: &mut D,
    link: &mut X,
    observer: &mut O,
    mut attached: Attachments<'_>,
    setup: &Setup,
) -> CycleOutcome<O::Error> {
    let mut dropped = 0;
    let mut outcome = ticks(driver, link, observer, &mut attached, &mut dropped, setup);
    let safe_volts = setup.safe_volts;
    let deactivated = driver.deactivate();
    let left_volts = deactivated.as_ref().ok().copied();
    let fault = match deactivated {
        Ok(v) if (v - safe_volts).abs() <= SAFE_TOLERANCE_VOLTS => None,
        Ok(v) => Some(format!("deactivated at {v} V, not at the safe voltage {safe_volts} V")),
        Err(e) => Some(format!("could not be deactivated: {e}")),
    };
    if let Some(fault) = fault {
        tracing::error!("the driver {fault}");
        if outcome.error.is_none() {
            outcome.error = Some(RunError::Source {
                t: outcome.t,
                reason: SourceStop::Device(fault),
            });
        }
    }
    CycleOutcome {
        outcome,
        left_volts,
        dropped,
    }
}

/// What is attached to a cycle besides its observer: the driver's log and
/// the telemetry it feeds, the loop thread whose usage it counts.
#[derive(Default)]
pub struct Attachments<'a> {
    pub log: Option<&'a mut DriverLog>,
    pub watcher: Option<&'a mut dyn Watcher>,
    /// The loop thread's usage, counted from the first tick on.
    pub thread: Option<&'a balloon_core::scheduling::LoopThread>,
}

fn ticks<D: Driver + ?Sized, X: TickExchange + ?Sized, O: Observer>(
    driver: &mut D,
    link: &mut X,
    observer: &mut O,
    attached: &mut Attachments<'_>,
    dropped: &mut u64,
    setup: &Setup,
) -> Outcome<O::Error> {
    let (schedule, scales) = (&setup.schedule, &setup.scales);
    let tick = schedule.tick;
    let mut last: Option<(u64, f64, State)> = None;
    // `ticks`: those integrated, as `tick::run` counts them, each with its
    // row: the trace has `ticks + 1` rows (T = 0's, then one a tick) however
    // the run stopped. A stop before tick n's reading (a signal, the model
    // failing towards n, a device that gave none) leaves n − 1; a stop after
    // it (the link lost mid-exchange, a refused write) records the reading
    // first. The time and state are the last recorded sample's.
    let stop = |last: Option<(u64, f64, State)>, error: RunError<O::Error>| {
        let (ticks, t, state) = last.unwrap_or_default();
        Outcome {
            ticks,
            t,
            state,
            error: Some(error),
        }
    };
    // Tick n's reading, recorded when the run stops before a command is
    // applied for it: from there on the driver's deactivation applies the
    // safe voltage. Whether it could be recorded.
    let last_row = |observer: &mut O, n: u64, t: f64, state: State, state_t: f64| {
        let safe = scales.from_volts(setup.safe_volts);
        let record = Record {
            n,
            t,
            state,
            state_t,
            voltage: safe,
            control: Some(ControlTerms::safe(safe)),
            served: Served::Safe,
        };
        observer.record(&record).is_ok()
    };
    let device = |t, e: DriverError| match e {
        DriverError::Model(stop) => stop.into(),
        DriverError::Device(message) => RunError::Source {
            t,
            reason: SourceStop::Device(message),
        },
    };
    if let Err(e) = driver.activate() {
        return stop(None, device(0.0, e));
    }
    let mut next_poincare = 0u64;
    let mut last_status = LinkStatus::default();
    // Before tick 0 the driver holds what activation left: the safe voltage.
    let mut applied = Applied {
        seq: None,
        voltage: scales.from_volts(setup.safe_volts),
    };
    if let Some(thread) = attached.thread {
        thread.ticks_begin();
    }
    for n in 0..=schedule.ticks {
        let t = n as f64 * tick;
        if let Err(reason) = link.await_tick(n) {
            return stop(last, RunError::Source { t, reason });
        }
        if let Some(due) = link.due() {
            driver.due(due);
        }
        let reading = match driver.read().and_then(finite) {
            Ok(r) => r,
            Err(e) => return stop(last, device(t, e)),
        };
        let stale = reading.status == ReadStatus::Dropped;
        let rate = reading.stretch_rate.map(|r| scales.rate_from_si(r));
        let flags = if stale { SAMPLE_STALE } else { 0 };
        let reading_t = reading.taken_at(t, scales);
        let sample = SampleMsg::new(n, t, reading.stretch, rate, flags, applied).reading_at(reading_t);
        *dropped += u64::from(stale);
        // A real device knows only its readings, of when they were taken; a
        // driver without λ1' records 0.
        let (state, state_t) = match driver.truth() {
            Some(truth) => (truth, t),
            None => (State::new(sample.lambda1, rate.unwrap_or(0.0)), reading_t),
        };
        let stopped_here = |observer: &mut O| {
            last_row(observer, n, t, state, state_t)
                .then_some((n, t, state))
                .or(last)
        };
        let command = match link.exchange(&sample) {
            Ok(command) => command,
            Err(reason) => return stop(stopped_here(observer), RunError::Source { t, reason }),
        };
        let commanded = scales.to_volts(command.terms.voltage);
        let volts = match driver.write(commanded) {
            Ok(v) => v,
            Err(e) => return stop(stopped_here(observer), device(t, e)),
        };
        applied = Applied {
            seq: command.seq,
            voltage: scales.from_volts(volts),
        };
        let record = Record {
            n,
            t,
            state,
            state_t,
            voltage: applied.voltage,
            control: Some(command.terms),
            served: command.served,
        };
        // Stroboscopic instants between ticks: where the driver can tell (a
        // simulated one), else at the next tick.
        let between = |dt| driver.truth_ahead(dt).map_or(Between::NextTick, Between::At);
        let status = link.link_status();
        let recorded = observer.record(&record).and_then(|()| {
            tick::poincare_tick(
                observer,
                &mut next_poincare,
                schedule,
                t,
                &state,
                n == schedule.ticks,
                between,
            )?;
            let mut told = Ok(());
            events(&last_status, &status, t, |e| {
                if told.is_ok() {
                    told = observer.event(&e);
                }
            });
            told
        });
        last_status = status;
        if let Err(error) = recorded {
            // The row did not reach the trace (a full disk): the last whole
            // one is the previous tick's.
            return stop(last, RunError::Observer { t, error });
        }
        if let Some(log) = attached.log.as_deref_mut() {
            log.row(&reading, commanded, volts);
        }
        if let Some(watcher) = attached.watcher.as_deref_mut() {
            watcher.tick(&record, stale, *dropped, &status);
        }
        last = Some((n, t, state));
    }
    let (ticks, t, state) = last.unwrap_or_default();
    Outcome {
        ticks,
        t,
        state,
        error: None,
    }
}

/// A reading that is not a number stops the run as a device fault: it must
/// reach neither the controller nor a file.
fn finite(r: Reading) -> Result<Reading, DriverError> {
    let rate_ok = r.stretch_rate.is_none_or(f64::is_finite);
    if r.stretch.is_finite() && r.stretch > 0.0 && rate_ok && r.time.is_finite() {
        Ok(r)
    } else {
        Err(DriverError::Device(format!(
            "unusable reading: stretch {}, rate {:?} 1/s, time {} s",
            r.stretch, r.stretch_rate, r.time
        )))
    }
}

#[cfg(test)]
mod tests {
    //! The cycle against a fault-injecting device and link (ros2_control's
    //! mock hardware, in spirit): whatever fails, the driver is deactivated
    //! once and left at the safe voltage, and what was recorded is kept.

    use super::*;
    use crate::driver::mock_rig::MockRig;
    use crate::driver::Reading;
    use balloon_core::rig::{Imperfections, Rig};
    use std::convert::Infallible;

    const SAFE_VOLTS: f64 = 1500.0;

    /// A device that reads a fixed stretch, fails its read at `fail_at`,
    /// reads an infinite stretch at `inf_at`, ignores its deactivation if
    /// `stuck`, and remembers what it was told.
    struct FakeDevice {
        reads: u64,
        fail_at: Option<u64>,
        inf_at: Option<u64>,
        stuck: bool,
        applied: f64,
        deactivations: u32,
    }

    impl FakeDevice {
        fn new(fail_at: Option<u64>) -> Self {
            Self {
                reads: 0,
                fail_at,
                inf_at: None,
                stuck: false,
                applied: f64::NAN,
                deactivations: 0,
            }
        }
    }

    impl Driver for FakeDevice {
        fn activate(&mut self) -> Result<(), DriverError> {
            self.applied = SAFE_VOLTS;
            Ok(())
        }
        fn read(&mut self) -> Result<Reading, DriverError> {
            if Some(self.reads) == self.fail_at {
                return Err(DriverError::Device("sensor unplugged".into()));
            }
            self.reads += 1;
            Ok(Reading {
                stretch: if Some(self.reads) == self.inf_at {
                    f64::INFINITY
                } else {
                    1.8
                },
                stretch_rate: None,
                time: 0.0,
                status: ReadStatus::Fresh,
            })
        }
        fn write(&mut self, volts: f64) -> Result<f64, DriverError> {
            self.applied = volts;
            Ok(volts)
        }
        fn deactivate(&mut self) -> Result<f64, DriverError> {
            self.deactivations += 1;
            if self.stuck {
                Ok(self.applied)
            } else {
                self.write(SAFE_VOLTS)
            }
        }
    }

    /// A controller that answers 0.2 (8 kV) until `lost_at`; a signal
    /// before tick `interrupted_at`.
    struct FakeLink {
        lost_at: Option<u64>,
        interrupted_at: Option<u64>,
    }

    impl TickExchange for FakeLink {
        fn await_tick(&mut self, n: u64) -> Result<(), SourceStop> {
            match self.interrupted_at {
                Some(at) if at == n => Err(SourceStop::Interrupted),
                _ => Ok(()),
            }
        }
        fn exchange(&mut self, sample: &SampleMsg) -> Result<TickCommand, SourceStop> {
            let n = sample.seq;
            if Some(n) == self.lost_at {
                return Err(SourceStop::PeerLost("controller gone".into()));
            }
            Ok(TickCommand {
                terms: ControlTerms {
                    voltage: 0.2,
                    ..ControlTerms::safe(0.0)
                },
                served: Served::Fresh,
                seq: Some(n),
            })
        }
    }

    #[derive(Default)]
    struct Count(u64);

    impl Observer for Count {
        type Error = Infallible;
        fn record(&mut self, _: &Record) -> Result<(), Infallible> {
            self.0 += 1;
            Ok(())
        }
        fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Infallible> {
            Ok(())
        }
    }

    const SCALES: Scales = Scales {
        seconds: 1e-3,
        volts: 40e3,
    };
    const SETUP: Setup = Setup {
        schedule: Schedule {
            tick: 0.01,
            ticks: 1000,
            period: 50.0,
        },
        scales: SCALES,
        safe_volts: SAFE_VOLTS,
    };

    fn cycle<D: Driver>(driver: &mut D, link: &mut FakeLink) -> (CycleOutcome<Infallible>, u64) {
        let mut count = Count::default();
        let finished = run(driver, link, &mut count, Attachments::default(), &SETUP);
        (finished, count.0)
    }

    #[test]
    fn a_complete_run_ends_at_the_safe_voltage() {
        let mut device = FakeDevice::new(None);
        let (finished, recorded) = cycle(
            &mut device,
            &mut FakeLink {
                lost_at: None,
                interrupted_at: None,
            },
        );
        assert!(finished.outcome.error.is_none());
        assert_eq!((finished.outcome.ticks, recorded), (1000, 1001));
        assert_eq!((device.deactivations, device.applied), (1, SAFE_VOLTS));
        assert_eq!(finished.left_volts, Some(SAFE_VOLTS));
    }

    #[test]
    fn a_failed_read_stops_the_run_keeps_the_record_and_deactivates() {
        let mut device = FakeDevice::new(Some(300));
        let (finished, recorded) = cycle(
            &mut device,
            &mut FakeLink {
                lost_at: None,
                interrupted_at: None,
            },
        );
        let error = finished.outcome.error.expect("stopped");
        assert!(
            matches!(&error, RunError::Source { reason: SourceStop::Device(m), .. } if m == "sensor unplugged"),
            "{error}"
        );
        assert_eq!((finished.outcome.ticks, recorded), (299, 300));
        assert_eq!((device.deactivations, device.applied), (1, SAFE_VOLTS));
    }

    #[test]
    fn a_signal_before_a_tick_leaves_a_row_for_every_integrated_tick() {
        // Stopped waiting for tick 300: ticks 1..=299 integrated, and the
        // trace has their rows and T = 0's.
        let mut device = FakeDevice::new(None);
        let link = &mut FakeLink {
            lost_at: None,
            interrupted_at: Some(300),
        };
        let (finished, recorded) = cycle(&mut device, link);
        assert!(matches!(
            finished.outcome.error,
            Some(RunError::Source {
                reason: SourceStop::Interrupted,
                ..
            })
        ));
        assert_eq!((finished.outcome.ticks, recorded), (299, 300));
        assert_eq!(finished.outcome.t, 299.0 * 0.01);
    }

    #[test]
    fn a_lost_controller_stops_the_run_and_deactivates() {
        let mut device = FakeDevice::new(None);
        let (finished, recorded) = cycle(
            &mut device,
            &mut FakeLink {
                lost_at: Some(42),
                interrupted_at: None,
            },
        );
        assert!(matches!(
            finished.outcome.error,
            Some(RunError::Source {
                reason: SourceStop::PeerLost(_),
                ..
            })
        ));
        assert_eq!((finished.outcome.ticks, recorded), (42, 43));
        assert_eq!((device.deactivations, device.applied), (1, SAFE_VOLTS));
    }

    #[test]
    fn a_driver_that_cannot_reach_the_safe_voltage_fails_the_run() {
        let mut stuck = FakeDevice {
            stuck: true,
            ..FakeDevice::new(None)
        };
        let (finished, _) = cycle(
            &mut stuck,
            &mut FakeLink {
                lost_at: None,
                interrupted_at: None,
            },
        );
        assert_eq!(finished.left_volts, Some(8000.0));
        let error = finished.outcome.error.expect("the run fails").to_string();
        assert!(
            error.contains("deactivated at 8000 V, not at the safe voltage 1500 V"),
            "{error}"
        );
    }

    #[test]
    fn a_non_finite_reading_stops_the_run_before_it_reaches_anything() {
        let mut broken = FakeDevice {
            inf_at: Some(7),
            ..FakeDevice::new(None)
        };
        let (finished, recorded) = cycle(
            &mut broken,
            &mut FakeLink {
                lost_at: None,
                interrupted_at: None,
            },
        );
        assert_eq!(recorded, 6);
        assert!(finished
            .outcome
            .error
            .unwrap()
            .to_string()
            .contains("unusable reading: stretch inf"));
        assert_eq!(broken.applied, SAFE_VOLTS);
    }

    #[test]
    fn a_slew_limited_rig_still_drops_to_the_safe_voltage_at_once() {
        // 8 kV commanded through a 1 kV/s amplifier at 10 µs ticks: when the
        // sensor fails at tick 500 the output has crept 5 V above the safe
        // voltage; deactivation goes straight back, it does not creep.
        let rig = Imperfections {
            noise: 0.0,
            quantisation: 0.0,
            delay_ticks: 0,
            dropout: 0.0,
            saturation_volts: None,
            slew_volts_per_second: Some(1e3),
            seed: 1,
        };
        let tick_seconds = SCALES.to_seconds(SETUP.schedule.tick);
        let rig = Rig::new(rig, tick_seconds, SAFE_VOLTS);
        let mut mock = MockRig::new(FakeDevice::new(Some(500)), rig, SAFE_VOLTS);
        let (finished, _) = cycle(
            &mut mock,
            &mut FakeLink {
                lost_at: None,
                interrupted_at: None,
            },
        );
        assert!(finished.outcome.error.is_some());
        assert_eq!(finished.left_volts, Some(SAFE_VOLTS));
        assert_eq!(mock.inner().applied, SAFE_VOLTS);
        assert_eq!(mock.inner().deactivations, 1);
    }
}
