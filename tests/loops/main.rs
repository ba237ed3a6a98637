//! The integration tests that run the loops (the daemons, the drivers and
//! their boxes, the dashboard, the recorders, Slurm), in one harness: one
//! binary to build and link instead of thirteen.
//!
//! They were a binary each so that a file's loops ran alone, as their timing
//! needs; here every test first takes its file's turn
//! ([`common::file_turn`]), so tests of one file may still run side by side
//! as before and tests of two files never do. Within a file, the timed runs
//! still take the file's own lock (`serial()`, `turn()`).

#[path = "../common/mod.rs"]
mod common;

mod daemons;
mod drivers;
mod expect;
mod faults;
mod foxglove;
mod mcap;
mod memory;
mod modbus;
mod monitor;
mod python_plant;
mod realtime;
mod slurm;
mod telemetry;
