//! `balloon-controller`: parse the command line, serve the plant, exit with its code.

use balloon::cli::DaemonArgs;
use clap::Parser;
use std::process::ExitCode;

/// The controller daemon: answers each stretch sample from the plant with
/// the scene's control law's clamped voltage, over iceoryx2.
#[derive(Debug, Parser)]
#[command(name = "balloon-controller", version, about)]
struct Args {
    #[command(flatten)]
    daemon: DaemonArgs,
}

fn main() -> ExitCode {
    balloon::cli::init_logging();
    let args = Args::parse();
    let scene = match args.daemon.scene() {
        Ok(s) => s,
        Err(e) => return balloon::cli::report_failure(e, balloon::exit::BAD_INPUT),
    };
    match balloon_controller::run(&scene, &args.daemon.instance) {
        Ok(served) => {
            tracing::info!(
                answered = served.answered,
                refused = served.refused,
                interrupted = served.interrupted,
                "controller done"
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = e.exit_code();
            balloon::cli::report_failure(e, code)
        }
    }
}
