//! `balloon-plant`: parse the command line, run the plant, exit with its code.

use balloon_args::DaemonArgs;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// The plant daemon: integrates the balloon in fixed ticks, publishes each
/// stretch sample over iceoryx2 and applies the controller's voltage.
#[derive(Debug, Parser)]
#[command(name = "balloon-plant", version, about)]
struct Args {
    #[command(flatten)]
    daemon: DaemonArgs,
    /// Output folder for trace.csv, poincare.csv, summary.json, driver.csv
    /// (a driver other than `model`) and run.mcap (`output.mcap`); the plant
    /// draws no plots (`balloon launch` draws them from these files).
    #[arg(long, value_name = "DIR", default_value = "out/launch")]
    out: PathBuf,
    /// Only check the scene and the driver's inputs (a replay file), then
    /// exit: 0 if the plant could start, 2 with the reason if not.
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    balloon_core::daemon::init_logging();
    let args = Args::parse();
    let scene = match args.daemon.scene() {
        Ok(s) => s,
        Err(e) => return balloon_core::daemon::report_failure(&e, balloon_core::exit::BAD_INPUT),
    };
    if args.check {
        return match balloon_plant::check(&scene) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                let code = e.exit_code();
                balloon_core::daemon::report_failure(&e, code)
            }
        };
    }
    let options = balloon_plant::Options {
        scene,
        instance: args.daemon.instance,
        out: args.out,
    };
    match balloon_plant::run(&options) {
        Ok(summary) => {
            if let Some(e) = &summary.error {
                tracing::warn!("{e}");
            }
            ExitCode::from(u8::try_from(summary.exit_code).unwrap_or(balloon_core::exit::INTERNAL))
        }
        Err(e) => {
            let code = e.exit_code();
            balloon_core::daemon::report_failure(&e, code)
        }
    }
}
