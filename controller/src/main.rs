//! `balloon-controller`: parse the command line, serve the plant, exit with its code.

use balloon_args::DaemonArgs;
use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// The controller daemon: answers each stretch sample from the plant with
/// the scene's control law's clamped voltage, over iceoryx2.
#[derive(Debug, Parser)]
#[command(name = "balloon-controller", version, about)]
struct Args {
    #[command(flatten)]
    daemon: DaemonArgs,
    /// Keep ILC-PD's learned feed-forward in this file (written at each
    /// completed period, read at start).
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// Write what the controller did (samples answered, inputs learned as
    /// applied, CPU share) to this JSON file when it stops.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    balloon_core::daemon::init_logging();
    let args = Args::parse();
    let scene = match args.daemon.scene() {
        Ok(s) => s,
        Err(e) => return balloon_core::daemon::report_failure(&e, balloon_core::exit::BAD_INPUT),
    };
    let options = balloon_controller::Options {
        scene,
        instance: args.daemon.instance,
        checkpoint: args.checkpoint,
    };
    match balloon_controller::run(&options) {
        Ok(served) => {
            tracing::info!(
                answered = served.answered,
                safe = served.safe,
                replaced_inputs = served.replaced_inputs,
                cpu_share = served.cpu_share,
                interrupted = served.interrupted,
                "controller done"
            );
            if let Some(path) = &args.stats {
                if let Err(e) = balloon_core::output::write_json_atomic(path, &served) {
                    tracing::warn!("cannot write {}: {e}", path.display());
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = e.exit_code();
            balloon_core::daemon::report_failure(&e, code)
        }
    }
}
