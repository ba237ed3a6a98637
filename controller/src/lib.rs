//! The controller daemon: answers each stretch sample from the plant with a
//! clamped input voltage, running the scene's control law (PD, ILC-PD, or
//! the held excitation for `control.kind = none`).
//!
//! Faults: a plant silent for `safety.sample_timeout` gets the safe voltage
//! published (again every timeout while it stays silent) and the law is not
//! fed, so learning is frozen; the controller keeps waiting and picks up a
//! restarted plant. A signal publishes the safe voltage and ends the loop.
//! ILC-PD's learned feed-forward is checkpointed at each completed period.
//!
//! Those rules live in the [`Session`], a state machine without I/O; [`run`]
//! only receives, asks the session, sends and saves.

mod arrivals;
mod checkpoint;
mod session;

pub use arrivals::Arrivals;
pub use checkpoint::{Checkpoint, CheckpointError, CheckpointWriter};
pub use session::{answer, Session, Step};

use balloon_core::control;
use balloon_core::ipc::{self, ControllerLink, LinkError, Received, HYBRID_SPIN};
use balloon_core::job::{self, JobError};
use balloon_core::output::ControllerStats;
use balloon_core::pacing::{Pacer, Wake};
use balloon_core::scene::{LoopMode, Scene, WaitStrategy};
use balloon_core::scheduling::{Claim, Request, Role, SchedulingError};
use balloon_core::usage::{cpu_time, max_rss_kib};
use balloon_core::wire::{NodeNames, SampleMsg, ServiceNames};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What the controller is asked to do.
#[derive(Debug, Clone)]
pub struct Options {
    pub scene: Scene,
    pub instance: String,
    /// Where ILC-PD keeps its learned feed-forward between restarts.
    pub checkpoint: Option<PathBuf>,
}

/// Why the controller stopped in error.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error(transparent)]
    Link(LinkError),
    #[error(transparent)]
    Scheduling(#[from] SchedulingError),
    /// Only a port of the instance's services already taken, not any failure
    /// to open one.
    #[error("another controller already serves this instance")]
    Refused(#[source] LinkError),
}

impl ControllerError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Job(e) => e.exit_code(),
            Self::Link(_) | Self::Refused(_) => balloon_core::exit::LOOP,
            Self::Scheduling(_) => balloon_core::exit::BAD_INPUT,
        }
    }
}

impl From<LinkError> for ControllerError {
    fn from(e: LinkError) -> Self {
        match e {
            LinkError::PortTaken { .. } => Self::Refused(e),
            other => Self::Link(other),
        }
    }
}

/// Serve the plant of `options.instance` until it ends the run or a signal
/// arrives: receive, let the [`Session`] decide, send, save the checkpoints
/// it asks for.
pub fn run(options: &Options) -> Result<ControllerStats, ControllerError> {
    let scene = &options.scene;
    // First, before any other thread: the checkpoint writer is not the loop's.
    let claim = Claim::new(&Request::new(&scene.realtime, Role::Controller))?;
    let start = job::start(scene)?;
    let mut law = control::from_scene(scene, start.require_lambda_eq(scene)?);
    let checkpoint = options
        .checkpoint
        .as_ref()
        .map(|path| Checkpoint::new(path.clone(), scene, &options.instance))
        .transpose()
        .map_err(JobError::Scene)?;
    let restored_period = checkpoint.as_ref().and_then(|cp| cp.restore(law.as_mut()));
    let mut writer = checkpoint.as_ref().and_then(|cp| cp.writer(law.as_ref()));
    let mut session = Session::new(scene, law, restored_period);
    let node = ipc::node(&NodeNames::new(&options.instance).controller)?;
    let names = ServiceNames::new(&options.instance);
    let wait = scene.realtime.wait;
    let link = ControllerLink::open_controller(&node, &names, wait.notifies())?;
    // Paced: sleep until shortly before the next sample is due, then poll.
    // Only realtime samples come on a schedule; lockstep's come back to back.
    let mut pacing = (wait == WaitStrategy::Paced && scene.run.mode == LoopMode::Realtime).then(|| {
        let period = Duration::from_secs_f64(scene.realtime_period_seconds());
        (
            Arrivals::new(period),
            Pacer::new(wait, period).at_priority(scene.realtime.priority, period),
        )
    });
    let sample_timeout = Duration::from_secs_f64(scene.safety.sample_timeout);
    // Wall and CPU time at the first sample answered, for the CPU share.
    let mut started: Option<(Instant, Duration)> = None;
    let thread = claim.enter_loop();
    loop {
        let received = match &mut pacing {
            Some((arrivals, pacer)) => paced_recv(&link, &node, arrivals, pacer, sample_timeout)?,
            None => link.recv(&node, wait, sample_timeout)?,
        };
        match received {
            Received::Message(msg) => {
                let arrived = Instant::now();
                let Step::Answer { command, period_closed } = session.on_sample(&msg) else {
                    break;
                };
                link.send(command)?;
                started.get_or_insert_with(|| (arrived, cpu_time()));
                if let Some((arrivals, _)) = &mut pacing {
                    arrivals.saw(msg.seq, arrived);
                }
                if let (Some(cp), Some(period)) = (&mut writer, period_closed) {
                    cp.save(session.law(), period);
                }
            }
            Received::TimedOut => link.send(session.on_timeout())?,
            Received::Interrupted => {
                link.send(session.on_interrupt())?;
                break;
            }
        }
    }
    let mut served = session.served();
    served.max_rss_kib = max_rss_kib();
    served.scheduling = Some(claim.report(&thread));
    if let Some((_, pacer)) = &pacing {
        served.oversleep_ns = Some(pacer.oversleep());
        tracing::debug!(margin = ?pacer.margin(), "paced wait's margin at the end");
    }
    if let Some((wall, cpu)) = started {
        let wall = wall.elapsed().as_secs_f64();
        served.cpu_share = if wall > 0.0 {
            (cpu_time() - cpu).as_secs_f64() / wall
        } else {
            0.0
        };
    }
    // The last period's checkpoint is in the file before the daemon says it is done.
    drop(writer);
    Ok(served)
}

/// The paced wait for the next sample: sleep until the pacer's margin before
/// it is due (when that is worth a sleep), then poll until the margin and
/// [`HYBRID_SPIN`] past it, then block.
/// A sample already waiting, or one whose time is not known yet, is taken as
/// the hybrid wait would.
fn paced_recv(
    link: &ControllerLink,
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    arrivals: &Arrivals,
    pacer: &mut Pacer,
    timeout: Duration,
) -> Result<Received<SampleMsg>, LinkError> {
    if let Some(msg) = link.try_recv()? {
        return Ok(Received::Message(msg));
    }
    let Some(due) = arrivals.next_due() else {
        return link.recv(node, WaitStrategy::Hybrid, timeout);
    };
    // Never sleep past the sample timeout, whatever a sample's seq said.
    let due = due.min(Instant::now() + timeout);
    let slept_from = Instant::now();
    if pacer.sleep_before(node, due) == Wake::Interrupted {
        return Ok(Received::Interrupted);
    }
    let left = timeout.saturating_sub(slept_from.elapsed());
    let spin = (due.saturating_duration_since(Instant::now()) + pacer.margin() + HYBRID_SPIN).min(pacer.spin_cap());
    link.spin_then_block(node, spin, left)
}
