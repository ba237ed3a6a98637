//! Core of the DE balloon controller service.
//!
//! - [`model`]: the physics (paper Eq. 11), assembled from a scene's terms.
//! - [`integrate`]: time integrators behind one trait.
//! - [`control`]: PD and ILC-PD controllers and their error metrics.
//! - [`scene`]: TOML scenes, overrides and range checks.
//! - [`sim`]: the tick loop shared by every mode.
//! - [`output`]: traces, summaries and plots.
//! - [`wire`]: the messages between plant and controller; [`ipc`]: the iceoryx2 link.
//! - [`simulate`]: one scene run in this process, written to a folder.
//! - [`sweep`]: grids of gains run in parallel (Fig. 5).
//! - [`stability`]: the sampled PD loop's stability limit, linearised.
//! - [`tradeoff`]: the speed-against-accuracy tables.
//! - [`analysis`]: Lyapunov exponents, the 0-1 test, classification, bifurcation diagrams.
//! - [`launch`]: the supervisor of the two daemons.
//! - [`cli`]: the `balloon` command line.
//! - [`units`]: the one crossing between the core's units and SI.
//!
//! Everything here is dimensionless (time in `t0 = R1·sqrt(ρ1/μ1)`, voltage in
//! `Φ0 = H1·sqrt(μ1/ε)`); physical units appear only at the edges.

pub mod analysis;
pub mod cli;
pub mod control;
pub mod exit;
pub mod integrate;
pub mod ipc;
pub mod launch;
pub mod model;
pub mod output;
pub mod scene;
pub mod sim;
pub mod simulate;
pub mod stability;
pub mod sweep;
pub mod tradeoff;
pub mod units;
pub mod usage;
pub mod wire;
