//! The plant's tick: read the driver, exchange with the controller, write
//! the driver — ros2_control's read → update → write, with the controller
//! across the wire. The same cycle runs the model, a mock rig, a replay or a
//! real device; it records what it saw and always deactivates the driver,
//! whatever stopped the run.

use crate::driver::{Driver, DriverError, ReadStatus};
use crate::driver_log::DriverLog;
use balloon::control::ControlTerms;
use balloon::model::State;
use balloon::sim::{DriveStop, Observer, Outcome, RunError, Sample, Schedule};
use balloon::units::Scales;

/// A measurement as the controller gets it, dimensionless.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measured {
    pub lambda1: f64,
    /// λ1', when the driver measures it.
    pub lambda1_dot: Option<f64>,
    /// The driver dropped the reading: this is the last good one again.
    pub stale: bool,
}

/// The plant's side of the exchange with the controller (lockstep or realtime).
pub trait Exchanger {
    /// Wait for tick `n`'s instant (realtime); lockstep goes on at once.
    fn await_tick(&mut self, n: u64) -> Result<(), DriveStop>;
    /// Send tick `n`'s measurement; the terms to apply over the tick.
    fn exchange(&mut self, n: u64, t: f64, m: &Measured) -> Result<ControlTerms, DriveStop>;
}

/// How a run through a driver ended.
pub struct Finished<E> {
    pub outcome: Outcome<E>,
    /// The voltage the driver left applied when deactivated, V (`None`: its
    /// deactivation failed, which is logged).
    pub left_volts: Option<f64>,
    /// Readings the driver dropped.
    pub dropped: u64,
}

/// Run `schedule.ticks` ticks through `driver`; every sample goes to
/// `observer`, and to `log` if there is one.
pub fn run<D: Driver, X: Exchanger, O: Observer>(
    driver: &mut D,
    link: &mut X,
    observer: &mut O,
    mut log: Option<&mut DriverLog>,
    schedule: &Schedule,
    scales: &Scales,
) -> Finished<O::Error> {
    let mut dropped = 0;
    let outcome = ticks(driver, link, observer, &mut log, &mut dropped, schedule, scales);
    let left_volts = match driver.deactivate() {
        Ok(v) => Some(v),
        Err(e) => {
            tracing::error!("the driver could not be deactivated: {e}");
            None
        }
    };
    Finished {
        outcome,
        left_volts,
        dropped,
    }
}

fn ticks<D: Driver, X: Exchanger, O: Observer>(
    driver: &mut D,
    link: &mut X,
    observer: &mut O,
    log: &mut Option<&mut DriverLog>,
    dropped: &mut u64,
    schedule: &Schedule,
    scales: &Scales,
) -> Outcome<O::Error> {
    let tick = schedule.tick;
    let eps = 1e-9 * tick;
    let mut last: Option<(u64, f64, State)> = None;
    // `ticks`: those fully integrated, as `sim::run` counts them — n for a
    // stop at tick n, n − 1 when the model failed integrating towards n. The
    // time and state are the last recorded sample's.
    let stop = |ticks: u64, last: Option<(u64, f64, State)>, error: RunError<O::Error>| {
        let (_, t, state) = last.unwrap_or_default();
        Outcome {
            ticks,
            t,
            state,
            error: Some(error),
        }
    };
    let device = |t, e: DriverError| match e {
        DriverError::Model(stop) => stop.into(),
        DriverError::Device(message) => RunError::Drive {
            t,
            reason: DriveStop::Device(message),
        },
    };
    if let Err(e) = driver.activate() {
        return stop(0, None, device(0.0, e));
    }
    let mut next_strobe = 0u64;
    for n in 0..=schedule.ticks {
        let t = n as f64 * tick;
        if let Err(reason) = link.await_tick(n) {
            return stop(n, last, RunError::Drive { t, reason });
        }
        let reading = match driver.read() {
            Ok(r) => r,
            Err(DriverError::Model(e)) => return stop(n.saturating_sub(1), last, e.into()),
            Err(e) => return stop(n, last, device(t, e)),
        };
        let measured = Measured {
            lambda1: reading.stretch,
            lambda1_dot: reading.stretch_rate.map(|r| scales.rate_from_si(r)),
            stale: reading.status == ReadStatus::Dropped,
        };
        *dropped += u64::from(measured.stale);
        let terms = match link.exchange(n, t, &measured) {
            Ok(terms) => terms,
            Err(reason) => return stop(n, last, RunError::Drive { t, reason }),
        };
        let commanded = scales.to_volts(terms.voltage);
        let applied = match driver.write(commanded) {
            Ok(v) => v,
            Err(e) => return stop(n, last, device(t, e)),
        };
        // A real device knows only its readings; a driver without λ1' records 0.
        let state = driver
            .truth()
            .unwrap_or_else(|| State::new(measured.lambda1, measured.lambda1_dot.unwrap_or(0.0)));
        let sample = Sample {
            n,
            t,
            state,
            voltage: scales.from_volts(applied),
            control: Some(tracking(terms, &state)),
        };
        let recorded = observer.sample(&sample).and_then(|()| {
            // A closed loop's period is whole ticks, so each stroboscopic
            // instant k·P falls on a tick (the first at or after it otherwise).
            while next_strobe as f64 * schedule.period <= t + eps {
                observer.strobe(next_strobe, t, &state)?;
                next_strobe += 1;
            }
            Ok(())
        });
        if let Err(error) = recorded {
            return stop(n, Some((n, t, state)), RunError::Observer { t, error });
        }
        if let Some(log) = log.as_deref_mut() {
            log.row(&reading, commanded, applied);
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

/// The terms as the trace records them: the error is the balloon's own,
/// `λ1d − λ1` of the recorded state, not the controller's view through a
/// noisy or late sensor (for an exact reading the two are the same number).
fn tracking(mut terms: ControlTerms, state: &State) -> ControlTerms {
    if !terms.safe {
        terms.error = terms.lambda_d - state[0];
    }
    terms
}
