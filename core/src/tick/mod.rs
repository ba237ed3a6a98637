//! The tick loop shared by every way of running a scene.
//!
//! Each tick: the [`VoltageSource`] answers the state at the tick's start with
//! the voltage law for the tick, the [`Observer`] takes the tick's [`Record`], and the
//! integrator advances the model across the tick under that law. Open loop
//! evaluates the excitation inside the integrator's stages; closed loop holds
//! the controller's command over the tick (zero-order hold).

use crate::control::metrics::PeriodErrors;
use crate::control::{ControlTerms, Controller, Sample};
use crate::integrate::{IntegrationError, Integrator};
use crate::model::{Dynamics, Excitation, Held, State, VoltageLaw};
use crate::rig::{ReadStatus, Reading, Rig};
use crate::scene::{DerivativeSource, Scene};
use crate::units::{Scales, Time};
use std::convert::Infallible;

/// The voltage for one tick, and the controller's terms when there is one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command<L> {
    pub law: L,
    pub control: Option<ControlTerms>,
}

/// Why a voltage source could not supply the next command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SourceStop {
    /// SIGINT or SIGTERM: a requested stop.
    #[error("interrupted by a signal")]
    Interrupted,
    /// The peer across the link went silent or refused the exchange.
    #[error("{0}")]
    PeerLost(String),
    /// The plant's device (its driver) failed.
    #[error("the plant's driver failed: {0}")]
    Device(String),
}

/// What supplies the voltage: the open-loop excitation or a controller.
pub trait VoltageSource {
    type Law: VoltageLaw;
    /// The voltage law applied from `t` until the next tick, answering the
    /// sample `x` taken at tick `n`, `t = n·tick`.
    /// An error stops the run; what was recorded is kept.
    fn command(&mut self, n: u64, t: f64, x: &State) -> Result<Command<Self::Law>, SourceStop>;
}

/// The open loop: the scene's excitation `v_dc + v_ac·sin(ΩT)` at all times.
#[derive(Debug, Clone, Copy)]
pub struct OpenLoop(pub Excitation);

impl VoltageSource for OpenLoop {
    type Law = Excitation;
    fn command(&mut self, _n: u64, _t: f64, _x: &State) -> Result<Command<Excitation>, SourceStop> {
        Ok(Command {
            law: self.0,
            control: None,
        })
    }
}

/// The closed loop: a controller answers each sample, its command is held
/// over the tick (zero-order hold, as an amplifier holds its input).
///
/// λ1' and the voltage cross the unit boundary as they do between the plant
/// daemon's loop and its `model` driver (to SI and back), so this loop and the
/// daemons compute the same numbers bit for bit. With the mock rig's
/// imperfections (`plant.driver = "mock-rig"`), the sample passes through its
/// sensor and the command through its amplifier, as the plant daemon's
/// `mock-rig` driver passes them.
pub struct ClosedLoop<C> {
    pub controller: C,
    /// Whether the controller is given the plant's λ1' (`measured`) or only
    /// λ1, to estimate λ1' from.
    pub derivative: DerivativeSource,
    pub scales: Scales,
    /// The mock rig's sensor and amplifier, if the scene's plant is the mock rig.
    pub rig: Option<Rig>,
}

impl<C: Controller> ClosedLoop<C> {
    /// `controller` closing the loop of `scene`, through its rig if it has one.
    pub fn new(controller: C, scene: &Scene) -> Self {
        Self {
            controller,
            derivative: scene.control.derivative,
            scales: Scales::of(scene),
            rig: Rig::of(scene),
        }
    }

    /// The sample of tick `n` at `t` the controller sees of the state `x`:
    /// exact, or what the rig's sensor makes of the device's reading (no
    /// rate, perhaps old, perhaps a dropped one again), which the controller
    /// learns nothing from when dropped, as in the controller daemon.
    fn sample(&mut self, n: u64, t: f64, x: &State) -> Sample {
        let Some(rig) = &mut self.rig else {
            return Sample {
                n,
                t,
                reading_t: t,
                lambda1: x[0],
                lambda1_dot: (self.derivative == DerivativeSource::Measured).then(|| self.scales.rate_round_trip(x[1])),
                learn: true,
                stale: false,
            };
        };
        let reading = rig.sense(Reading {
            stretch: x[0],
            stretch_rate: None,
            time: self.scales.to_seconds(t),
            status: ReadStatus::Fresh,
        });
        let stale = reading.status == ReadStatus::Dropped;
        Sample {
            n,
            t,
            reading_t: reading.taken_at(t, &self.scales),
            lambda1: reading.stretch,
            lambda1_dot: None,
            learn: !stale,
            stale,
        }
    }
}

impl<C: Controller> VoltageSource for ClosedLoop<C> {
    type Law = Held;
    fn command(&mut self, n: u64, t: f64, x: &State) -> Result<Command<Held>, SourceStop> {
        let sample = self.sample(n, t, x);
        let terms = self.controller.command(&sample);
        let voltage = match &mut self.rig {
            None => self.scales.voltage_round_trip(terms.voltage),
            Some(rig) => {
                let volts = rig.amplify(self.scales.to_volts(terms.voltage));
                rig.settle(volts);
                self.scales.from_volts(volts)
            }
        };
        Ok(Command {
            law: Held(voltage),
            control: Some(terms),
        })
    }
}

/// How the command applied over a tick reached the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Served {
    /// The answer to this tick's own sample, in time (every tick, in one process).
    #[default]
    Fresh,
    /// No answer in time; the answer to an older sample, come late since.
    Late,
    /// No new command: the voltage the last one planned for this tick.
    Planned,
    /// No new command: the last one held (its plan did not reach this tick).
    Held,
    /// The safe voltage, for want of a command.
    Safe,
}

/// One recorded instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// Tick index.
    pub n: u64,
    pub t: f64,
    pub state: State,
    /// When `state` was there: `t` for a simulated device's exact state, the
    /// instant it was measured for a real device's reading (older than the
    /// tick). The tracking error compares it with the reference there.
    pub state_t: f64,
    /// The voltage applied at `t`.
    pub voltage: f64,
    /// The controller's terms (closed loop only): what it computed for the
    /// command applied, which need not answer this tick's sample.
    pub control: Option<ControlTerms>,
    /// How that command reached the plant.
    pub served: Served,
}

/// Receives the records of a run; an error stops the run.
pub trait Observer {
    type Error;
    /// A record at every tick, in order, the final instant included.
    fn record(&mut self, s: &Record) -> Result<(), Self::Error>;
    /// A Poincaré sample (the stroboscopic section) at `t = k·period`.
    fn poincare(&mut self, k: u64, t: f64, x: &State) -> Result<(), Self::Error>;
    /// Something the loop saw happen, after the record of the tick it was
    /// seen at.
    fn event(&mut self, _event: &Event) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Something a loop saw happen besides its ticks. The loop's own type: the
/// telemetry's message and the recording's channel are made from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub kind: EventKind,
    /// When it happened, t0.
    pub t: f64,
    /// A fault's start (for its end, or for the safe voltage coming on).
    pub since: Option<f64>,
    /// What happened, in words.
    pub text: String,
}

/// What kind of thing happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    FaultStart,
    FaultEnd,
    /// Commands now come from another controller process than before.
    ControllerRestart,
}

/// On their own, the period errors are an observer: what a sweep needs of a
/// run. (Here, not in `control`: the loop knows the metrics, not they the loop.)
impl Observer for PeriodErrors {
    type Error = Infallible;
    fn record(&mut self, s: &Record) -> Result<(), Infallible> {
        if let Some(c) = &s.control {
            self.record(s.t, c.error);
        }
        Ok(())
    }
    fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Infallible> {
        Ok(())
    }
}

/// The timing of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    pub tick: f64,
    pub ticks: u64,
    /// Stroboscopic period (the excitation's, `2π/Ω`).
    pub period: f64,
}

/// Why the state left the model's domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DivergenceKind {
    /// λ1 reached the stretch where the Gent law locks up.
    GentLimit,
    /// The state became NaN or infinite.
    NonFinite,
    /// λ1 fell to zero or below.
    Collapsed,
}

/// Why the model could not be advanced across a tick.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelStop {
    #[error("diverged between T = {} and T = {}: {}", Time(*.t_from), Time(*.t_to), describe(*.kind, *.limit))]
    Diverged {
        kind: DivergenceKind,
        t_from: f64,
        t_to: f64,
        limit: f64,
    },
    #[error(transparent)]
    Integration(IntegrationError),
}

/// Advance `x` from `t` across one tick under `law`; the new state lies in
/// the model's domain, or the error says how it left it.
pub fn advance<M: Dynamics, I: Integrator, L: VoltageLaw>(
    model: &M,
    integrator: &mut I,
    law: L,
    t: f64,
    x: State,
    tick: f64,
) -> Result<State, ModelStop> {
    let f = |s: f64, y: &State| model.deriv(y, law.at(s));
    let next = integrator.advance(f, t, x, tick).map_err(ModelStop::Integration)?;
    match check_domain(model, &next) {
        None => Ok(next),
        Some(kind) => Err(ModelStop::Diverged {
            kind,
            t_from: t,
            t_to: t + tick,
            limit: model.stretch_limit(),
        }),
    }
}

/// How a run ended early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError<E> {
    /// The model diverged or its integrator failed.
    #[error(transparent)]
    Model(#[from] ModelStop),
    #[error("stopped at T = {}: {reason}", Time(*.t))]
    Source { t: f64, reason: SourceStop },
    #[error("recording failed at T = {}: {error}", Time(*.t))]
    Observer { t: f64, error: E },
}

fn describe(kind: DivergenceKind, limit: f64) -> String {
    match kind {
        DivergenceKind::GentLimit => format!("λ1 reached the Gent limit λ = {limit:.6}"),
        DivergenceKind::NonFinite => {
            "the state became non-finite (a step overshot the Gent limit or the loop is unstable)".into()
        }
        DivergenceKind::Collapsed => "λ1 fell to zero".into(),
    }
}

/// The result of a run: how far it got, and why it stopped if it stopped early.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome<E> {
    /// Ticks fully integrated.
    pub ticks: u64,
    /// The last recorded sample's time and state (for a run stopped by its
    /// source, the sample before the one that found no command).
    pub t: f64,
    pub state: State,
    pub error: Option<RunError<E>>,
}

/// Where `x` stands against the model's domain.
pub fn check_domain<M: Dynamics>(model: &M, x: &State) -> Option<DivergenceKind> {
    if !(x[0].is_finite() && x[1].is_finite()) {
        Some(DivergenceKind::NonFinite)
    } else if x[0] >= model.stretch_limit() {
        Some(DivergenceKind::GentLimit)
    } else if x[0] <= 0.0 {
        Some(DivergenceKind::Collapsed)
    } else {
        None
    }
}

/// What a stroboscopic instant between two ticks is.
pub enum Between {
    /// The state at the instant.
    At(State),
    /// None to be had (the model failed on the way): leave the instant out.
    Skip,
    /// Not known here (a real device): take the next tick's sample.
    NextTick,
}

/// Hand `observer` the stroboscopic instants `k·period` from `*next` on that
/// fall in the tick starting at `t` with sample `x` (only `t` itself on the
/// `last` tick). An instant on the tick is the sample; one between ticks is
/// what `between(dt)` says, `dt` after `t`.
pub fn poincare_tick<O: Observer + ?Sized>(
    observer: &mut O,
    next: &mut u64,
    schedule: &Schedule,
    t: f64,
    x: &State,
    last: bool,
    mut between: impl FnMut(f64) -> Between,
) -> Result<(), O::Error> {
    let eps = 1e-9 * schedule.tick;
    let window_end = if last { t + eps } else { t + schedule.tick - eps };
    loop {
        let ts = *next as f64 * schedule.period;
        if ts >= window_end {
            return Ok(());
        }
        if ts <= t + eps {
            observer.poincare(*next, t, x)?;
        } else {
            match between(ts - t) {
                Between::At(xs) => observer.poincare(*next, ts, &xs)?,
                Between::Skip => {}
                Between::NextTick => return Ok(()),
            }
        }
        *next += 1;
    }
}

/// Run `schedule.ticks` ticks from `x0`. Every sample handed to the observer
/// lies inside the model's domain (finite, below the Gent limit).
pub fn run<M, I, D, O>(
    model: &M,
    integrator: &mut I,
    source: &mut D,
    observer: &mut O,
    schedule: &Schedule,
    x0: State,
) -> Outcome<O::Error>
where
    M: Dynamics,
    I: Integrator + Clone,
    D: VoltageSource,
    O: Observer + ?Sized,
{
    let tick = schedule.tick;
    let mut x = x0;
    let mut next_poincare = 0u64;
    let mut n = 0u64;
    let mut last_recorded = (0.0, x0);
    let stop = |n, t, state, error| Outcome {
        ticks: n,
        t,
        state,
        error,
    };
    loop {
        let t = n as f64 * tick;
        let last = n == schedule.ticks;
        let Command { law, control } = match source.command(n, t, &x) {
            Ok(c) => c,
            // Sample n has no command, so it is not recorded: the outcome
            // is the last recorded sample, n − 1.
            Err(reason) => {
                let (t_last, x_last) = last_recorded;
                return stop(n, t_last, x_last, Some(RunError::Source { t, reason }));
            }
        };
        let record = Record {
            n,
            t,
            state: x,
            state_t: t,
            voltage: law.at(t),
            control,
            served: Served::Fresh,
        };
        if let Err(error) = observer.record(&record) {
            return stop(n, t, x, Some(RunError::Observer { t, error }));
        }
        last_recorded = (t, x);
        // Integrate a copy up to an instant between ticks; the trajectory is
        // untouched. A copy that fails is skipped: the tick's own step below
        // reports the failure.
        let between = |dt| match advance(model, &mut integrator.clone(), law, t, x, dt) {
            Ok(xs) => Between::At(xs),
            Err(_) => Between::Skip,
        };
        if let Err(error) = poincare_tick(observer, &mut next_poincare, schedule, t, &x, last, between) {
            return stop(n, t, x, Some(RunError::Observer { t, error }));
        }
        if last {
            return stop(n, t, x, None);
        }
        x = match advance(model, integrator, law, t, x, tick) {
            Ok(next) => next,
            Err(e) => return stop(n, t, x, Some(e.into())),
        };
        n += 1;
    }
}
