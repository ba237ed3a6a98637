//! The controller daemon: answers each stretch sample from the plant with a
//! clamped input voltage, running the scene's control law (PD, ILC-PD, or
//! the held excitation for `control.kind = none`).

use balloon::control::{self, Controller, StretchSample};
use balloon::ipc::{self, Link, LinkError, Received};
use balloon::scene::{DerivativeSource, Scene, WaitStrategy};
use balloon::simulate::{self, JobError};
use balloon::wire::{CommandMsg, ServiceNames, StretchMsg, COMMAND_SAFE, SAMPLE_END};
use std::time::Duration;

/// What the controller did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Served {
    /// Samples answered.
    pub answered: u64,
    /// Samples answered with the safe voltage because they could not be used.
    pub refused: u64,
    /// Whether a signal ended the loop (rather than the plant's end of run).
    pub interrupted: bool,
}

/// Why the controller stopped in error.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("no stretch sample for {0:?}: the plant is gone")]
    PlantSilent(Duration),
}

impl ControllerError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Job(e) => e.exit_code(),
            Self::Link(_) | Self::PlantSilent(_) => balloon::exit::LOOP,
        }
    }
}

/// Serve the plant of `instance` until it ends the run or a signal arrives.
pub fn run(scene: &Scene, instance: &str) -> Result<Served, ControllerError> {
    let start = simulate::start(scene)?;
    let mut law = control::from_scene(scene, start.require_lambda_eq(scene)?);
    let node = ipc::node(&format!("{}-controller", instance.replace('/', "-")))?;
    let names = ServiceNames::new(instance);
    let wait = scene.realtime.wait;
    let link: Link<CommandMsg, StretchMsg> =
        Link::open(&node, &names.command, &names.stretch, wait != WaitStrategy::Spin)?;
    let timeout = Duration::from_secs_f64(scene.ipc.timeout);
    let mut served = Served {
        answered: 0,
        refused: 0,
        interrupted: false,
    };
    if link.wait_for_peer(&node, timeout)? == Received::Interrupted {
        served.interrupted = true;
        return Ok(served);
    }
    let use_rate = scene.control.derivative == DerivativeSource::Measured;
    loop {
        let msg = match link.recv(&node, wait, timeout)? {
            Received::Message(msg) => msg,
            Received::TimedOut => return Err(ControllerError::PlantSilent(timeout)),
            Received::Interrupted => {
                served.interrupted = true;
                return Ok(served);
            }
        };
        if msg.flags & SAMPLE_END != 0 {
            return Ok(served);
        }
        link.send(answer(law.as_mut(), &msg, use_rate, &mut served))?;
    }
}

/// The command answering `msg`: the law's, or the safe voltage 0 for a
/// sample that cannot be used (a non-finite stretch).
fn answer(law: &mut dyn Controller, msg: &StretchMsg, use_rate: bool, served: &mut Served) -> CommandMsg {
    if !(msg.lambda1.is_finite() && msg.t.is_finite()) {
        served.refused += 1;
        if served.refused == 1 {
            tracing::warn!(
                seq = msg.seq,
                "sample with a non-finite stretch or time: answering with the safe voltage"
            );
        }
        let safe = control::ControlTerms {
            voltage: 0.0,
            lambda_d: 0.0,
            error: 0.0,
            phi_pd: 0.0,
            phi_ilc: 0.0,
        };
        return CommandMsg {
            flags: COMMAND_SAFE,
            ..CommandMsg::from_terms(msg.seq, msg.t, &safe)
        };
    }
    let sample = StretchSample {
        n: msg.seq,
        t: msg.t,
        lambda1: msg.lambda1,
        lambda1_dot: if use_rate { msg.rate() } else { None },
    };
    served.answered += 1;
    CommandMsg::from_terms(msg.seq, msg.t, &law.command(&sample))
}
