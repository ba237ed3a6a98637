//! `balloon latency`, and the hidden peer it runs itself as.

use super::{fail, progress_bar, LatencyArgs, LatencyPeerArgs};
use crate::exit;
use crate::latency::{self, Figures, PeerSettings, Report, Settings};
use crate::output::write_json_atomic;
use crate::scene::{check_cpus, check_deadline, check_priority, SceneError};
use crate::scheduling::machine::parse_cpu_list;

/// The most ticks a second the loops are measured at (a 10 µs tick: well
/// beyond what a timed sleep can pace).
const MAX_RATE: f64 = 100_000.0;

/// The fewest: a peer silent for longer than its wait for the other side
/// (10 s) is taken as gone, so a tick must be shorter than that.
const MIN_RATE: f64 = 1.0;

pub fn run(args: &LatencyArgs) -> u8 {
    let settings = match settings(args) {
        Ok(s) => s,
        Err(e) => return fail(e, exit::BAD_INPUT),
    };
    let bar = progress_bar(2 * settings.ticks(), "wake-ups");
    let measured = latency::measure(&settings, &|n| bar.set_position(n));
    bar.finish_and_clear();
    let (report, timed, event) = match measured {
        Ok(m) => (m.report, m.timed, m.event),
        Err(e) => return fail(crate::daemon::Chain(&e), e.exit_code()),
    };
    // Only now: a request the machine refuses is bad input, and writes nothing.
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        return fail(format!("--out {}: {e}", args.out.display()), exit::OUTPUT);
    }
    if let Err(e) = write_json_atomic(&args.out.join("latency.json"), &report) {
        return fail(
            format!("{}: {e}", args.out.join("latency.json").display()),
            exit::OUTPUT,
        );
    }
    if let Err(e) = crate::plot::latency(&args.out.join("latency.png"), &report, &timed, &event) {
        return fail(format!("cannot draw the plot: {e}"), exit::OUTPUT);
    }
    if args.json {
        // Numbers and strings only: serialising cannot fail.
        println!("{}", serde_json::to_string_pretty(&report).unwrap_or_default());
    } else {
        print_table(&report);
        println!("→ {}", args.out.display());
    }
    if report.interrupted {
        eprintln!(
            "warning: interrupted: the figures are of {} of the {} ticks",
            report.timed.count + report.event.count,
            2 * report.ticks
        );
    }
    exit::OK
}

/// The flags checked: each refusal names its flag, the value and what is allowed.
fn settings(args: &LatencyArgs) -> Result<Settings, SceneError> {
    if !(MIN_RATE..=MAX_RATE).contains(&args.rate) {
        return Err(SceneError::range(
            "--rate",
            args.rate,
            format!("must be a number of ticks per second in [{MIN_RATE}, {MAX_RATE}]"),
        ));
    }
    if !(args.seconds > 0.0 && args.seconds.is_finite()) {
        return Err(SceneError::range(
            "--seconds",
            args.seconds,
            "must be a number of seconds > 0",
        ));
    }
    if (args.rate * args.seconds).round() < 1.0 {
        return Err(SceneError::range(
            "--seconds",
            args.seconds,
            format!("at --rate {} that is no tick at all: at least 1 / rate", args.rate),
        ));
    }
    check_deadline("--deadline", args.deadline)?;
    check_priority("--priority", args.priority)?;
    Ok(Settings {
        rate: args.rate,
        seconds: args.seconds,
        priority: args.priority,
        cpus: cpus("--cpus", &args.cpus)?,
        peer_cpus: cpus("--peer-cpus", &args.peer_cpus)?,
        deadline: args.deadline,
    })
}

fn cpus(flag: &str, text: &str) -> Result<Vec<usize>, SceneError> {
    let cpus = parse_cpu_list(text)
        .ok_or_else(|| SceneError::range(flag, format!("`{text}`"), "must list CPUs as Linux does: `1`, `0-2,5`"))?;
    check_cpus(flag, &cpus)?;
    Ok(cpus)
}

fn print_table(r: &Report) {
    let us = |ns: f64| format!("{:.1}", ns / 1e3);
    println!(
        "{:<16}{:>8}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>8}",
        "µs", "count", "min", "mean", "p50", "p99", "p99.9", "max", "late"
    );
    let row = |name: &str, f: &Figures| {
        println!(
            "{name:<16}{:>8}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}{:>8}",
            f.count,
            us(f.min_ns as f64),
            us(f.mean_ns),
            us(f.p50_ns as f64),
            us(f.p99_ns as f64),
            us(f.p999_ns as f64),
            us(f.max_ns as f64),
            f.late
        );
    };
    row("timed sleep", &r.timed);
    row("iceoryx2 event", &r.event);
    println!("{}", r.verdict);
    println!("measuring thread: {}", crate::scheduling::describe(&r.scheduling));
}

pub fn peer(args: &LatencyPeerArgs) -> u8 {
    let lists = parse_cpu_list(&args.cpus).zip(parse_cpu_list(&args.other_cpus));
    let Some((cpus, other_cpus)) = lists else {
        return fail(
            format!("--cpus {} / --other-cpus {}: not CPU lists", args.cpus, args.other_cpus),
            exit::BAD_INPUT,
        );
    };
    let settings = PeerSettings {
        service: args.service.clone(),
        ticks: args.ticks,
        period_ns: args.period_ns,
        priority: args.priority,
        cpus,
        other_cpus,
    };
    match latency::peer(&settings) {
        Ok(()) => exit::OK,
        Err(e) => fail(crate::daemon::Chain(&e), e.exit_code()),
    }
}
