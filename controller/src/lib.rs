//! The controller daemon: answers each stretch sample from the plant with a
//! clamped input voltage, running the scene's control law (PD, ILC-PD, or
//! the held excitation for `control.kind = none`).
//!
//! Faults: a plant silent for `safety.sample_timeout` gets the safe voltage
//! published (again every timeout while it stays silent) and the law is not
//! fed, so learning is frozen; the controller keeps waiting and picks up a
//! restarted plant. A signal publishes the safe voltage and ends the loop.
//! ILC-PD's learned feed-forward is checkpointed at each completed period.

mod arrivals;
mod checkpoint;

pub use arrivals::Arrivals;
pub use checkpoint::{Checkpoint, CheckpointError, CheckpointWriter};

use balloon_core::control::{self, ControlTerms, Controller, StretchSample};
use balloon_core::ipc::{self, Link, LinkError, Pacer, Received, HYBRID_SPIN};
use balloon_core::job::{self, JobError};
use balloon_core::scene::{DerivativeSource, LoopMode, Scene, WaitStrategy};
use balloon_core::usage::{cpu_time, max_rss_kib};
use balloon_core::wire::{
    CommandMsg, ServiceNames, StretchMsg, APPLIED_NONE, COMMAND_SAFE, PLAN_TICKS, SAMPLE_END, SAMPLE_OUTAGE,
    SAMPLE_STALE, WIRE_VERSION,
};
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

/// What the controller did.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Served {
    /// Samples answered by the control law.
    pub answered: u64,
    /// Safe-voltage commands published (unusable samples, silent plant, stop).
    pub safe: u64,
    /// Samples whose previous tick the plant served with another input than
    /// this controller's answer (held, late or safe): learned as applied.
    pub replaced_inputs: u64,
    /// Whether a signal ended the loop (rather than the plant's end of run).
    pub interrupted: bool,
    /// The period the learned feed-forward was restored from, if any.
    pub restored_period: Option<u64>,
    /// CPU time over wall time from the first sample to the end (1 = a core).
    pub cpu_share: f64,
    /// Paced waits: how late the timed sleeps before each sample woke.
    pub oversleep_ns: Option<balloon_core::output::Percentiles>,
    /// The controller's peak resident memory, KiB.
    pub max_rss_kib: u64,
}

/// Why the controller stopped in error.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error("{0}")]
    Link(LinkError),
    #[error("another controller already serves this instance: {0}")]
    Refused(LinkError),
}

impl ControllerError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Job(e) => e.exit_code(),
            Self::Link(_) | Self::Refused(_) => balloon_core::exit::LOOP,
        }
    }
}

impl From<LinkError> for ControllerError {
    fn from(e: LinkError) -> Self {
        match e {
            LinkError::PortTaken(_) => Self::Refused(e),
            other => Self::Link(other),
        }
    }
}

/// Serve the plant of `options.instance` until it ends the run or a signal arrives.
pub fn run(options: &Options) -> Result<Served, ControllerError> {
    let scene = &options.scene;
    let start = job::start(scene)?;
    let mut law = control::from_scene(scene, start.require_lambda_eq(scene)?);
    let mut served = Served::default();
    let checkpoint = options
        .checkpoint
        .as_ref()
        .map(|path| Checkpoint::new(path.clone(), scene, &options.instance));
    if let Some(cp) = &checkpoint {
        served.restored_period = cp.restore(law.as_mut());
    }
    let writer = checkpoint.as_ref().map(Checkpoint::writer);
    let node = ipc::node(&format!("{}-controller", options.instance.replace('/', "-")))?;
    let names = ServiceNames::new(&options.instance);
    let wait = scene.realtime.wait;
    let link: Link<CommandMsg, StretchMsg> = Link::open(&node, &names.command, &names.stretch, wait.notifies())?;
    // Paced: sleep until shortly before the next sample is due, then poll.
    // Only realtime samples come on a schedule; lockstep's come back to back.
    let mut pacing = (wait == WaitStrategy::Paced && scene.run.mode == LoopMode::Realtime).then(|| {
        let period = Duration::from_secs_f64(scene.realtime_period_seconds());
        (Arrivals::new(period), Pacer::new(wait, period))
    });
    let mut started: Option<(Instant, Duration)> = None;
    let safe = ControlTerms::safe(scene.safety.safe_voltage);
    let sample_timeout = Duration::from_secs_f64(scene.safety.sample_timeout);
    let use_rate = scene.control.derivative == DerivativeSource::Measured;
    let period_ticks = scene.control_law().learning_period();
    // Only a realtime plant goes on without an answer; in lockstep a plan
    // would cost the round trip for nothing.
    let plans = scene.run.mode == LoopMode::Realtime;
    let mut last: Option<StretchMsg> = None;
    let mut plant_silent = false;
    let mut freeze_until: Option<u64> = None;
    let finish = |mut served: Served, started: Option<(Instant, Duration)>, pacing: &Option<(Arrivals, Pacer)>| {
        served.max_rss_kib = max_rss_kib();
        if let Some((_, pacer)) = pacing {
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
        served
    };
    loop {
        let received = match &mut pacing {
            Some((arrivals, pacer)) => paced_recv(&link, &node, arrivals, pacer, sample_timeout)?,
            None => link.recv(&node, wait, sample_timeout)?,
        };
        let msg = match received {
            Received::Message(msg) => msg,
            Received::TimedOut => {
                if !plant_silent {
                    tracing::warn!(
                        "no sample from the plant for {sample_timeout:?}: safe voltage published, learning frozen"
                    );
                    plant_silent = true;
                }
                let (seq, t) = last.map_or((0, 0.0), |m| (m.seq + 1, m.t));
                link.send(CommandMsg::from_terms(seq, t, &safe))?;
                served.safe += 1;
                continue;
            }
            Received::Interrupted => {
                let (seq, t) = last.map_or((0, 0.0), |m| (m.seq + 1, m.t));
                link.send(CommandMsg::from_terms(seq, t, &safe))?;
                served.safe += 1;
                served.interrupted = true;
                return Ok(finish(served, started, &pacing));
            }
        };
        if msg.flags & SAMPLE_END != 0 {
            return Ok(finish(served, started, &pacing));
        }
        started.get_or_insert_with(|| (Instant::now(), cpu_time()));
        if let Some((arrivals, _)) = &mut pacing {
            arrivals.saw(msg.seq, Instant::now());
        }
        let plant_was_silent = plant_silent;
        if plant_silent {
            tracing::warn!(seq = msg.seq, "the plant is back");
            plant_silent = false;
        }
        // Learning pauses for a period after an outage, a silent plant, or
        // joining a run mid-way (a restart): the transient then is not the
        // law's to learn. A fresh run from tick 0 learns from the start.
        let joined_mid_run = last.is_none() && msg.seq > 0;
        if msg.flags & SAMPLE_OUTAGE != 0 || joined_mid_run || plant_was_silent {
            freeze_until = Some(msg.seq + period_ticks.unwrap_or(0) as u64);
        }
        let learn = freeze_until.is_none_or(|f| msg.seq >= f) && msg.flags & SAMPLE_STALE == 0;
        served.replaced_inputs += u64::from(msg.replaced_input().is_some());
        let command = answer(law.as_mut(), &msg, use_rate, learn, &safe, plans);
        if command.flags & COMMAND_SAFE != 0 {
            served.safe += 1;
        } else {
            served.answered += 1;
        }
        link.send(command)?;
        // The sample closing a period: save what was learned over it.
        if let (Some(cp), Some(n)) = (&writer, period_ticks) {
            if (msg.seq + 1) % n as u64 == 0 {
                cp.save(law.as_ref(), (msg.seq + 1) / n as u64);
            }
        }
        last = Some(msg);
    }
}

/// The paced wait for the next sample: sleep until the pacer's margin before
/// it is due (when that is worth a sleep), then poll until the margin and
/// [`HYBRID_SPIN`] past it, then block.
/// A sample already waiting, or one whose time is not known yet, is taken as
/// the hybrid wait would.
fn paced_recv(
    link: &Link<CommandMsg, StretchMsg>,
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    arrivals: &Arrivals,
    pacer: &mut Pacer,
    timeout: Duration,
) -> Result<Received<StretchMsg>, LinkError> {
    if let Some(msg) = link.try_recv()? {
        return Ok(Received::Message(msg));
    }
    let Some(due) = arrivals.next_due() else {
        return link.recv(node, WaitStrategy::Hybrid, timeout);
    };
    // Never sleep past the sample timeout, whatever a sample's seq said.
    let due = due.min(Instant::now() + timeout);
    let slept_from = Instant::now();
    if pacer.sleep_before(node, due) == Received::Interrupted {
        return Ok(Received::Interrupted);
    }
    let left = timeout.saturating_sub(slept_from.elapsed());
    let spin = due.saturating_duration_since(Instant::now()) + pacer.margin() + HYBRID_SPIN;
    link.spin_then_block(node, spin, left)
}

/// The command answering `msg`: the law's, with its plan for the ticks
/// after if `plan`, or the safe voltage (no plan) for a sample that cannot be used (a
/// non-finite stretch or time): a bad sample never reaches the law. With
/// `learn` false a learning law applies what it learned but learns nothing;
/// what the plant applied over the tick before, if it was not this law's
/// answer, is learned first ([`Controller::replaced`]).
pub fn answer(
    law: &mut dyn Controller,
    msg: &StretchMsg,
    use_rate: bool,
    learn: bool,
    safe: &ControlTerms,
    plan: bool,
) -> CommandMsg {
    if !(msg.lambda1.is_finite() && msg.lambda1 > 0.0 && msg.t.is_finite()) {
        tracing::warn!(
            seq = msg.seq,
            "unusable sample (λ1 = {}, t = {}): safe voltage",
            msg.lambda1,
            msg.t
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
    let sample = StretchSample {
        n: msg.seq,
        t: msg.t,
        lambda1: msg.lambda1,
        lambda1_dot: if use_rate { msg.rate() } else { None },
        learn,
        stale: msg.flags & SAMPLE_STALE != 0,
    };
    let terms = law.command(&sample);
    let command = CommandMsg::from_terms(msg.seq, msg.t, &terms);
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

    fn sample(seq: u64, flags: u32, applied_seq: u64, applied_voltage: f64) -> StretchMsg {
        StretchMsg {
            seq,
            t: seq as f64 * 0.01,
            lambda1: 1.8,
            lambda1_dot: 0.0,
            flags,
            version: WIRE_VERSION,
            applied_seq,
            applied_voltage,
        }
    }

    #[test]
    fn the_safe_voltage_and_outage_samples_teach_a_learning_law_nothing() {
        let scene = Scene::builtin(&["control.kind=ilc-pd".into(), "control.ilc_start=0".into()]).unwrap();
        let safe = ControlTerms::safe(0.0);
        let mut law = control::from_scene(&scene, 1.8172);
        answer(law.as_mut(), &sample(7, 0, 6, 0.1), true, true, &safe, false);
        let learned = law.learned().unwrap().to_vec();
        // Tick 7 got the safe voltage; sample 8 is an outage sample: no learning.
        answer(
            law.as_mut(),
            &sample(8, SAMPLE_OUTAGE, APPLIED_NONE, 0.0),
            true,
            false,
            &safe,
            false,
        );
        assert_eq!(law.learned().unwrap()[7], learned[7]);
        // A sample of another wire version gets the safe voltage and reaches no law.
        let mut other = sample(9, 0, 8, 0.1);
        other.version = 1;
        let cmd = answer(law.as_mut(), &other, true, true, &ControlTerms::safe(0.25), true);
        assert_eq!(
            (cmd.voltage, cmd.flags & COMMAND_SAFE, cmd.plan_len),
            (0.25, COMMAND_SAFE, 0)
        );
    }
}
