//! The plant daemon: the balloon model (today; an amplifier and a stretch
//! sensor tomorrow) in a tick loop, publishing each stretch sample over
//! iceoryx2 and applying the controller's voltage.
//!
//! It runs the same tick loop as `balloon simulate` (`balloon::sim::run`) with
//! a drive that asks the controller across the wire, so a lockstep run
//! reproduces the single-process run bit for bit.

mod exchange;
mod lockstep;
mod realtime;
mod watchdog;

use balloon::ipc::{self, LinkError, Received};
use balloon::output::{IpcStats, LoopStats, Summary};
use balloon::scene::{LoopMode, Scene};
use balloon::simulate::{self, JobError};
use balloon::wire::ServiceNames;
use exchange::Exchange;
use std::path::PathBuf;
use std::time::Duration;

/// What the plant is asked to do.
#[derive(Debug, Clone)]
pub struct Options {
    pub scene: Scene,
    /// Prefix of every service name: loops with different instances never meet.
    pub instance: String,
    /// Where the trace, summary and plots go.
    pub out: PathBuf,
}

/// Why the plant could not run.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("interrupted before the controller connected")]
    Interrupted,
}

impl PlantError {
    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Job(e) => e.exit_code(),
            Self::Link(_) => balloon::exit::LOOP,
            Self::Interrupted => balloon::exit::OK,
        }
    }
}

/// Run the scene against the controller of `options.instance`; the outputs
/// are written as the run goes.
pub fn run(options: &Options) -> Result<Summary, PlantError> {
    let scene = &options.scene;
    let start = simulate::start(scene)?;
    let node = ipc::node(&format!("{}-plant", options.instance.replace('/', "-")))?;
    let names = ServiceNames::new(&options.instance);
    let exchange = Exchange::open(&node, &names, scene)?;
    let timeout = Duration::from_secs_f64(scene.ipc.timeout);
    if exchange.wait_for_peer(timeout)? == Received::Interrupted {
        return Err(PlantError::Interrupted);
    }
    tracing::info!(instance = %options.instance, mode = ?scene.run.mode, "controller connected");
    let summary = simulate::record(scene, &options.out, |recorder| {
        let (report, stats) = match scene.run.mode {
            LoopMode::Lockstep => {
                let mut drive = lockstep::Lockstep::new(exchange, scene);
                let report = simulate::run_drive(scene, &start, &mut drive, recorder);
                (report, drive.finish())
            }
            LoopMode::Realtime => {
                let mut drive = realtime::Realtime::new(exchange, scene);
                let report = simulate::run_drive(scene, &start, &mut drive, recorder);
                (report, drive.finish())
            }
        };
        let (ipc, realtime, faults) = stats;
        let ipc = IpcStats {
            ticks_per_second: report.outcome.ticks as f64 / report.wall_seconds,
            ..ipc
        };
        let loop_stats = LoopStats {
            mode: scene.run.mode,
            wait: scene.realtime.wait,
            ipc,
            realtime,
            faults,
        };
        Ok((report, Some(loop_stats)))
    })?;
    Ok(summary)
}
