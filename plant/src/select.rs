//! `plant.driver` → the driver the scene asks for, run through the [`cycle`](crate::cycle).

use crate::cycle::{self, Attachments, CycleOutcome, TickExchange};
use crate::driver::mock_rig::MockRig;
use crate::driver::modbus::ModbusDriver;
use crate::driver::model::ModelDriver;
use crate::driver::replay::Replay;
use balloon_core::integrate::{Integrator, StepCounts};
use balloon_core::job::{self, Findings, Start};
use balloon_core::model::Dynamics;
use balloon_core::output::{DriverStats, Recorder};
use balloon_core::rig::Rig;
use balloon_core::scene::{dispatch, PlantDriver, Scene, SceneVisitor};
use balloon_core::units::Scales;
use std::time::Instant;

/// A driver that must be opened before the loop connects (its input is
/// checked first, so that bad input starts nothing).
pub enum Prepared {
    /// The model is built when the run starts.
    Model,
    Replay(Replay),
    /// Connected, its registers read once.
    Modbus(Box<ModbusDriver>),
}

/// A driver's input that cannot be used: exit 2, before anything runs.
#[derive(Debug, thiserror::Error)]
pub enum PrepareError {
    #[error(transparent)]
    Replay(#[from] crate::driver::replay::ReplayError),
    #[error("{key}: {message}")]
    Modbus { key: &'static str, message: String },
}

/// The scene's unit scales and its safe voltage in volts: what every driver
/// is built with.
fn boundary(scene: &Scene) -> (Scales, f64) {
    let scales = Scales::of(scene);
    (scales, scales.to_volts(scene.safety.safe_voltage))
}

/// Open what `scene.plant` needs; a replay file is read and checked here,
/// a DAQ box connected to and its registers read once.
pub fn prepare(scene: &Scene) -> Result<Prepared, PrepareError> {
    match scene.plant_driver() {
        PlantDriver::Replay { trace } => {
            let (scales, safe) = boundary(scene);
            Ok(Replay::open(trace, scene.run.tick, scene.run.ticks(), scales, safe).map(Prepared::Replay)?)
        }
        PlantDriver::Modbus(cfg) => {
            let (_, safe) = boundary(scene);
            let tick = std::time::Duration::from_secs_f64(scene.realtime_period_seconds());
            ModbusDriver::connect(cfg, safe, tick, scene.realtime.time_scale)
                .map(|d| Prepared::Modbus(Box::new(d.at_priority(scene.realtime.priority))))
                .map_err(|(key, message)| PrepareError::Modbus { key, message })
        }
        PlantDriver::Model | PlantDriver::MockRig => Ok(Prepared::Model),
    }
}

/// Run `scene` from `start` through its driver, exchanging with the
/// controller over `link`.
///
/// The cycle gets the driver and the link as trait objects: one copy of the
/// loop for every driver (each model and integrator, with or without the
/// mock rig) and both exchanges, instead of 52 compiled into the plant. A
/// tick calls them about ten times; what a call does (an integration, a
/// wait on the controller) is compiled in the driver's or the link's own
/// code as before (docs/build-profile.md, "Three more cuts").
pub fn run(
    scene: &Scene,
    start: &Start,
    prepared: Prepared,
    link: &mut dyn TickExchange,
    recorder: &mut Recorder,
    attached: Attachments<'_>,
) -> (Findings<std::io::Error>, DriverStats) {
    let started = Instant::now();
    let (scales, safe) = boundary(scene);
    let context = Context {
        scene,
        start,
        link,
        recorder,
        attached,
        scales,
        safe,
    };
    let (mut request_ns, mut box_clock_drift_ppm) = (None, None);
    let (finished, counts, stretch_limit) = match prepared {
        Prepared::Replay(mut replay) => (context.cycle(&mut replay), StepCounts::default(), f64::INFINITY),
        Prepared::Modbus(mut daq) => {
            let finished = context.cycle(daq.as_mut());
            request_ns = Some(daq.request_latency());
            box_clock_drift_ppm = daq.clock_drift_ppm();
            (finished, StepCounts::default(), f64::INFINITY)
        }
        Prepared::Model => dispatch(scene, context),
    };
    let stats = DriverStats {
        kind: scene.plant.driver,
        dropped_readings: finished.dropped,
        volts_after_stop: finished.left_volts,
        request_ns,
        box_clock_drift_ppm,
    };
    let report = Findings {
        equilibria: start.equilibria.clone(),
        outcome: finished.outcome,
        counts,
        stretch_limit,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    (report, stats)
}

struct Context<'a, 's> {
    scene: &'a Scene,
    start: &'a Start,
    link: &'a mut dyn TickExchange,
    recorder: &'a mut Recorder,
    attached: Attachments<'s>,
    scales: Scales,
    /// The safe voltage, V.
    safe: f64,
}

impl Context<'_, '_> {
    fn cycle(self, driver: &mut dyn crate::driver::Driver) -> CycleOutcome<std::io::Error> {
        let setup = cycle::Setup {
            schedule: job::schedule(self.scene),
            scales: self.scales,
            safe_volts: self.safe,
        };
        cycle::run(driver, self.link, self.recorder, self.attached, &setup)
    }
}

impl SceneVisitor for Context<'_, '_> {
    type Output = (CycleOutcome<std::io::Error>, StepCounts, f64);

    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, integrator: I) -> Self::Output {
        let (scene, scales, safe) = (self.scene, self.scales, self.safe);
        let sim = ModelDriver::new(model, integrator, self.start.x0, scene.run.tick, scales, safe);
        let limit = sim.stretch_limit();
        match Rig::of(scene) {
            Some(rig) => {
                let mut rig = MockRig::new(sim, rig, safe);
                let finished = self.cycle(&mut rig);
                (finished, rig.inner().counts(), limit)
            }
            None => {
                let mut sim = sim;
                let finished = self.cycle(&mut sim);
                (finished, sim.counts(), limit)
            }
        }
    }
}
