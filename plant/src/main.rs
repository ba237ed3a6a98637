//! `balloon-plant`: the plant daemon.
//!
//! Not done yet: the iceoryx2 tick loop arrives with the daemons issue. Today
//! it checks its scene like every other command and says so, with a non-zero
//! exit, rather than pretend to run.

use balloon::cli::SceneArgs;
use clap::Parser;
use std::process::ExitCode;

/// The plant daemon (not implemented yet: use `balloon simulate`).
#[derive(Debug, Parser)]
#[command(name = "balloon-plant", version, about)]
struct Args {
    #[command(flatten)]
    scene: SceneArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match args.scene.load() {
        Ok(_) => {
            eprintln!("balloon-plant: the two-process loop is not implemented yet; use `balloon simulate`");
            ExitCode::from(balloon::exit::INTERNAL)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(balloon::exit::BAD_INPUT)
        }
    }
}
