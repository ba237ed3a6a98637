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

/// iceoryx2 service names are ASCII and at most this long.
const MAX_SERVICE_NAME: usize = 255;

pub fn run(args: &MonitorArgs) -> u8 {
    let service = ServiceNames::new(&args.instance).telemetry;
    if let Err(why) = check_instance(&args.instance, &service) {
        return fail(format!("--instance `{}`: {why}", args.instance), exit::BAD_INPUT);
    }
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

/// What iceoryx2 takes for a service name, checked before anything opens
/// (printable ASCII only, so no name reaches iceoryx2 that it would refuse).
fn check_instance(instance: &str, service: &str) -> Result<(), String> {
    if instance.is_empty() {
        return Err("must not be empty".into());
    }
    if !instance.bytes().all(|b| b.is_ascii_graphic()) {
        return Err("must be printable ASCII without spaces (an iceoryx2 service name)".into());
    }
    if service.len() > MAX_SERVICE_NAME {
        return Err(format!(
            "too long: `{service}` has {} characters, iceoryx2 takes {MAX_SERVICE_NAME}",
            service.len()
        ));
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_names_iceoryx2_would_refuse_are_refused() {
        let ok = |i: &str| check_instance(i, &ServiceNames::new(i).telemetry);
        assert!(ok("balloon").is_ok());
        assert!(ok("rig-2_a.b").is_ok());
        assert!(ok("").is_err());
        assert!(ok("λ").unwrap_err().contains("ASCII"));
        assert!(ok("a b").is_err());
        assert!(ok(&"x".repeat(245)).is_ok());
        assert!(ok(&"x".repeat(246)).unwrap_err().contains("too long"));
    }
}
