//! The integration tests that need no running loop, in one harness (one
//! binary to build and link instead of eleven): the physics against published
//! and independent values, the integrators' orders, the control laws against
//! Table 1 and Fig. 5, the command line's refusals, `balloon latency`,
//! fuzzing, the sweeps, the tuner and trade-off tables, the SciPy peer, the
//! dynamics analysis and the lock file's patch. The tests that run the loops
//! are the other harness, tests/loops/.

#[path = "../common/mod.rs"]
mod common;

mod analysis;
mod cli;
mod commands_doc;
mod control;
mod extremes;
mod fuzz;
mod integrators;
mod latency;
mod manifest;
mod peer;
mod physics;
mod stability;
mod study;
mod sweep;
mod tradeoff;
mod tune;
