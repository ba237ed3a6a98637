//! The `balloon` application on the core ([`balloon_core`], re-exported
//! here so that `balloon::model` and the rest read as one library):
//!
//! - [`plot`]: the paper-style PNG plots, drawn from a run's files.
//! - [`study`]: grids over any scene keys, sharded, merged, on Slurm.
//! - [`sweep`]: the Fig. 5 grid of gains, a study over kind × Kp × Kd.
//! - [`tune`]: the gains with the least error over the rig's noise, checked on held-out seeds.
//! - [`stability`]: the sampled PD loop's stability limit, linearised.
//! - [`tradeoff`]: the speed-against-accuracy tables.
//! - [`analysis`]: Lyapunov exponents, the 0-1 test, classification, bifurcation diagrams.
//! - [`launch`]: the supervisor of the two daemons.
//! - [`latency`]: how late this machine wakes a loop, before a rig runs on it.
//! - [`monitor`]: the live dashboard of a running loop's telemetry.
//! - [`live`]: `balloon launch --foxglove`, the running loop served to Foxglove.
//! - [`cli`]: the `balloon` command line.
//!
//! The daemons (`balloon-plant`, `balloon-controller`) link the core only.

pub use balloon_core::{
    control, daemon, exit, integrate, ipc, job, model, output, pacing, rig, scene, scheduling, spectrum, tick, units,
    usage, wire,
};

pub mod analysis;
pub mod cli;
pub mod junit;
pub mod latency;
pub mod launch;
pub mod live;
pub mod monitor;
pub mod plot;
pub mod procfs;
pub mod rows;
pub mod stability;
pub mod study;
pub mod sweep;
pub mod testing;
pub mod tradeoff;
pub mod truth;
pub mod tune;
