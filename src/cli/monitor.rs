//! `balloon monitor`: the dashboard of a running loop, or `--once` its
//! latest status as JSON.

use super::{fail, Chain, MonitorArgs};
use crate::exit;
use crate::ipc::telemetry::TelemetryReader;
use crate::monitor::snapshot::Snapshot;
use crate::monitor::{self, Feed, MonitorError};
use crate::wire::ServiceNames;
use std::io::IsTerminal;
use std::time::Duration;

pub fn run(args: &MonitorArgs) -> u8 {
    let service = ServiceNames::new(&args.instance).telemetry;
    let wait = match Duration::try_from_secs_f64(args.wait) {
        Ok(w) => w,
        Err(_) => {
            return fail(
                format!("--wait `{}`: must be a number of seconds ≥ 0", args.wait),
                exit::BAD_INPUT,
            )
        }
    };
    if !args.once && !std::io::stdout().is_terminal() {
        return fail(
            "balloon monitor draws on a terminal and stdout is not one (--once prints JSON)",
            exit::BAD_INPUT,
        );
    }
    let node = match crate::ipc::node(&format!("balloon-monitor-{}", std::process::id())) {
        Ok(n) => n,
        Err(e) => return fail(Chain(&e), exit::LOOP),
    };
    let mut feed = Feed::new(|| TelemetryReader::open(&node, &service));
    let result = if args.once {
        monitor::once(&args.instance, &mut feed, wait).and_then(|model| print_snapshot(&model, &args.instance))
    } else {
        // SIGINT / SIGTERM from outside (in raw mode Ctrl-C is a key) end it
        // as `q` does.
        monitor::dashboard(&args.instance, &mut feed, || node.wait(Duration::ZERO).is_err())
    };
    match result {
        Ok(()) => exit::OK,
        Err(e @ MonitorError::Terminal(_)) => fail(Chain(&e), exit::INTERNAL),
        Err(e) => fail(Chain(&e), exit::LOOP),
    }
}

fn print_snapshot(model: &monitor::model::Model, instance: &str) -> Result<(), MonitorError> {
    let snapshot = Snapshot::of(model, instance).ok_or_else(|| MonitorError::Silent {
        instance: instance.to_string(),
        wait: Duration::ZERO,
    })?;
    // A struct of numbers, strings and options: serialising cannot fail.
    let json = serde_json::to_string_pretty(&snapshot).unwrap_or_default();
    println!("{json}");
    Ok(())
}
