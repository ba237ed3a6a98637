//! The plant daemon: the balloon (the model, or a rig's amplifier and
//! stretch sensor) in a tick loop, publishing each stretch sample over
//! iceoryx2 and applying the controller's voltage.
//!
//! Each tick it reads its [`driver`] (`plant.driver`: the model, a mock rig,
//! a replay, or a DAQ box on Modbus TCP or RTU with a rig's sensor and
//! amplifier on its inputs and outputs), exchanges the reading for a command
//! with the controller, and writes the command to the driver ([`cycle`]).
//! With the `model` driver a lockstep run reproduces the single-process
//! `balloon simulate` bit for bit.

pub mod cycle;
pub mod driver;
mod driver_log;
mod exchange;
mod ledger;
mod lockstep;
mod realtime;
mod select;
pub mod telemetry;
mod watchdog;

use balloon_core::ipc::{self, LinkError, PeerWait};
use balloon_core::job::{self, JobError};
use balloon_core::output::{IpcStats, LoopStats, Summary};
use balloon_core::scene::{DriverKind, LoopMode, Scene};
use balloon_core::scheduling::{Claim, Request, Role, SchedulingError};
use balloon_core::wire::{NodeNames, ServiceNames};
use cycle::Attachments;
use driver_log::DriverLog;
use exchange::IpcPort;
use std::path::PathBuf;
use std::time::Duration;
use telemetry::{EndOfRun, Telemetry};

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
    #[error(transparent)]
    Prepare(#[from] select::PrepareError),
    #[error(transparent)]
    Scheduling(#[from] SchedulingError),
    #[error("interrupted before the controller connected")]
    Interrupted,
}

impl PlantError {
    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Job(e) => e.exit_code(),
            Self::Link(_) => balloon_core::exit::LOOP,
            Self::Prepare(_) | Self::Scheduling(_) => balloon_core::exit::BAD_INPUT,
            Self::Interrupted => balloon_core::exit::OK,
        }
    }
}

/// Check that `scene` can start — its equilibrium, its driver's inputs (a
/// replay file is read and checked), what both loops ask of the machine
/// (`[realtime]`'s scheduling, claimed and let go) — without connecting to
/// anything.
pub fn check(scene: &Scene) -> Result<(), PlantError> {
    job::start(scene)?;
    for role in [Role::Plant, Role::Controller] {
        let request = Request::new(&scene.realtime, role);
        // On a thread of its own: the claim changes the thread that makes it.
        std::thread::scope(|s| s.spawn(|| Claim::new(&request).map(drop)).join())
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))?;
    }
    select::prepare(scene)?;
    Ok(())
}

/// Run the scene against the controller of `options.instance`; the outputs
/// are written as the run goes.
pub fn run(options: &Options) -> Result<Summary, PlantError> {
    let scene = &options.scene;
    // First, before any other thread: the threads started from here on
    // (telemetry, the writers) are not the loop's.
    let claim = Claim::new(&Request::new(&scene.realtime, Role::Plant))?;
    let start = job::start(scene)?;
    let prepared = select::prepare(scene)?;
    let nodes = NodeNames::new(&options.instance);
    let node = ipc::node(&nodes.plant)?;
    let names = ServiceNames::new(&options.instance);
    let port = IpcPort::open(&node, &names, scene)?;
    let timeout = Duration::from_secs_f64(scene.ipc.timeout);
    if port.wait_for_peer(timeout)? == PeerWait::Interrupted {
        return Err(PlantError::Interrupted);
    }
    tracing::info!(instance = %options.instance, mode = ?scene.run.mode, "controller connected");
    let mut telemetry = scene
        .ipc
        .telemetry
        .then(|| Telemetry::start(scene, &start, &names.telemetry, &nodes.telemetry));
    // The supervisor checks [expect] once it knows the whole run.
    let recorded = job::record(scene, &start, &options.out, job::Expectations::Leave, |recorder| {
        let mut log = match scene.plant.driver {
            DriverKind::Model => None,
            _ => Some(
                DriverLog::create(&options.out).map_err(|e| JobError::output(&options.out.join("driver.csv"), e))?,
            ),
        };
        let thread = claim.enter_loop();
        let attached = Attachments {
            log: log.as_mut(),
            watcher: telemetry.as_mut().map(|t| t as &mut dyn cycle::Watcher),
            thread: Some(&thread),
        };
        let (report, driver, stats) = match scene.run.mode {
            LoopMode::Lockstep => {
                let mut link = lockstep::Lockstep::new(port, scene);
                let (report, driver) = select::run(scene, &start, prepared, &mut link, recorder, attached);
                (report, driver, link.finish())
            }
            LoopMode::Realtime => {
                let mut link = realtime::Realtime::new(port, scene);
                recorder.start_wall_clock(1e9 * scene.time_unit_seconds() * scene.realtime.time_scale);
                let (report, driver) = select::run(scene, &start, prepared, &mut link, recorder, attached);
                (report, driver, link.finish())
            }
        };
        if let Some(log) = log {
            log.finish()
                .map_err(|e| JobError::output(&options.out.join("driver.csv"), e))?;
        }
        let (ipc, realtime, (faults, faults_unlisted)) = stats;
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
            faults_unlisted,
            driver,
            plant_max_rss_kib: balloon_core::usage::max_rss_kib(),
            scheduling: Some(claim.report(&thread)),
        };
        Ok((report, Some(loop_stats)))
    });
    if let Some(telemetry) = telemetry {
        telemetry.end(end_of_run(&recorded));
    }
    Ok(recorded?)
}

/// How the run ended, as the telemetry's last message says it.
fn end_of_run(recorded: &Result<Summary, JobError>) -> EndOfRun {
    match recorded {
        Ok(summary) => EndOfRun {
            text: match &summary.error {
                None => format!("the run is complete (exit {})", summary.exit_code),
                Some(e) => format!("the run stopped: {e} (exit {})", summary.exit_code),
            },
            summary: Some(summary.clone()),
        },
        Err(e) => EndOfRun {
            text: format!("the run failed: {}", balloon_core::daemon::Chain(e)),
            summary: None,
        },
    }
}
