//! The core of the DE balloon controller service: everything the real-time
//! daemons link, and nothing they do not need (no plots, no thread pools, no
//! async runtime).
//!
//! - [`model`]: the physics (paper Eq. 11), assembled from a scene's terms,
//!   and its input, the voltage (the excitation of Eq. 12 or a held command).
//! - [`integrate`]: time integrators behind one trait.
//! - [`control`]: PD and ILC-PD control laws and their error metrics.
//! - [`tick`]: the tick loop shared by every mode, and the closed loop where
//!   a law meets the model.
//! - [`job`]: one run of a scene: its start, the loop, its recording;
//!   `balloon simulate`'s run and a study's, not generic, so that the
//!   application (at opt-level 1) does not compile the loop again.
//! - [`scene`]: TOML scenes, overrides and range checks.
//! - [`output`]: traces and summaries, written as the run goes.
//! - [`wire`]: the messages between plant and controller; [`ipc`]: the iceoryx2 link;
//!   [`pacing`]: how a daemon waits for its next instant.
//! - [`units`]: the one crossing between the core's units and SI.
//! - [`scheduling`]: the loop thread's claim on the machine (real-time
//!   priority, pinned CPUs, locked memory).
//! - [`daemon`], [`exit`], [`usage`]: what every process shares at its edge
//!   (the command lines are the `balloon-args` crate's: the core has no clap).
//!
//! Dependencies point one way: `model` ← `integrate` ← `control` ← `tick` ←
//! `job`; `output` records what the loop and the job give it, `wire` carries
//! the loop's values (`tick` knows no message), `ipc` carries `wire`'s
//! messages (and knows no output) and `pacing` waits beside it; `scene`
//! describes them all and `units` only converts numbers.
//! Everything is dimensionless (time in `t0 = R1·sqrt(ρ1/μ1)`, voltage in
//! `Φ0 = H1·sqrt(μ1/ε)`); physical units appear only at the edges.

pub mod control;
pub mod daemon;
pub mod exit;
pub mod integrate;
pub mod ipc;
pub mod job;
pub mod model;
pub mod output;
pub mod pacing;
pub mod rig;
pub mod scene;
pub mod scheduling;
pub mod spectrum;
pub mod tick;
pub mod units;
pub mod usage;
pub mod wire;
