//! `balloon-daq`: serve a scene's `[plant.modbus]` registers with the balloon
//! behind them (the `balloon_daq` library), until stopped.

use balloon_args::SceneArgs;
use balloon_daq::Options;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// A DAQ box in software: the Modbus TCP registers of the scene's
/// `[plant.modbus]`, with the scene's balloon behind them in real time
/// (slowed by `realtime.time_scale`). Rehearse a rig's scene against it:
/// `balloon-daq --scene S --listen 127.0.0.1:1502`, then `balloon launch
/// --scene S --set plant.modbus.address='"127.0.0.1:1502"'`. A scene with
/// `plant.modbus.transport = "rtu"` is served on a pseudo-terminal paced at
/// its baud: `--pty /tmp/daq-line`, then `--set
/// plant.modbus.serial.device='"/tmp/daq-line"'`.
#[derive(Debug, Parser)]
#[command(name = "balloon-daq", version, about)]
struct Args {
    #[command(flatten)]
    scene: SceneArgs,
    /// Listen here (`host:port`, port 0 for any) instead of at the scene's
    /// `plant.modbus.address`.
    #[arg(long, value_name = "ADDRESS")]
    listen: Option<String>,
    /// Write the address listened on (RTU: the serial device) to FILE once
    /// the box is up.
    #[arg(long, value_name = "FILE")]
    ready: Option<PathBuf>,
    /// For plant.modbus.transport = "rtu": serve a new pseudo-terminal,
    /// paced at the scene's baud, and make LINK a symlink to its slave
    /// device (the plant's plant.modbus.serial.device).
    #[arg(long, value_name = "LINK")]
    pty: Option<PathBuf>,
    /// Answer every N-th reading late (a busy box); 0 for never.
    #[arg(long, value_name = "N", default_value_t = 0)]
    slow_every: u64,
    /// How late, in milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    slow_ms: f64,
    /// Run the box at SCHED_FIFO this priority (1-99; 0: the normal
    /// scheduler): hardware is not slowed by the PC's load, and a box in
    /// software stands in for it best above the loop's own priority.
    #[arg(long, value_name = "P", default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    priority: u8,
    /// Record what the box's balloon did to FILE (CSV, CLOCK_MONOTONIC
    /// stamps): every integration step, every setpoint that landed, every
    /// reading taken. `balloon truth --run DIR --box FILE` judges a run
    /// against it.
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Make the box's clock counter (`plant.modbus.clock`) run this many
    /// parts per million fast, as a crystal's error does.
    #[arg(long, value_name = "PPM", default_value_t = 0.0, allow_hyphen_values = true)]
    clock_ppm: f64,
    /// Run the box on these CPUs only (comma-separated, e.g. `1` or `0,1`).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    cpus: Vec<usize>,
}

fn main() -> ExitCode {
    balloon_core::daemon::init_logging();
    let args = Args::parse();
    let scene = match args.scene.load() {
        Ok(s) => s,
        Err(e) => return balloon_core::daemon::report_failure(&e, balloon_core::exit::BAD_INPUT),
    };
    if !(args.slow_ms.is_finite() && args.slow_ms >= 0.0) {
        eprintln!(
            "error: --slow-ms {}: must be a finite number of milliseconds ≥ 0",
            args.slow_ms
        );
        return ExitCode::from(balloon_core::exit::BAD_INPUT);
    }
    if !(args.clock_ppm.is_finite() && args.clock_ppm.abs() <= 1000.0) {
        eprintln!(
            "error: --clock-ppm {}: must be a number of parts per million in [-1000, 1000]",
            args.clock_ppm
        );
        return ExitCode::from(balloon_core::exit::BAD_INPUT);
    }
    // Before any thread of the box exists: they all inherit it.
    if let Err(e) = balloon_core::scheduling::whole_process(("--priority", "--cpus"), args.priority, &args.cpus) {
        return balloon_core::daemon::report_failure(&e, balloon_core::exit::BAD_INPUT);
    }
    let options = Options {
        listen: args.listen,
        ready: args.ready,
        slow_every: args.slow_every,
        slow_by: Duration::from_secs_f64(args.slow_ms / 1000.0),
        truth: args.truth,
        clock_ppm: args.clock_ppm,
        pty: args.pty,
    };
    match balloon_daq::serve(&scene, &options) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => balloon_core::daemon::report_failure(&e, balloon_core::exit::BAD_INPUT),
    }
}
