//! `balloon launch`: both daemons under the supervisor, then a short table.

use super::{fail, Chain, CommandOutcome, LaunchArgs};
use crate::exit;
use crate::job;
use crate::launch::{launch, DaemonExits, Launch, DEFAULT_SCENE};
use crate::live::Live;
use crate::output::{expectations, write_json_atomic, ControllerStats, Daemons, Fault, Percentiles, Summary};
use crate::scene::{ControlKind, LoopMode, Scene};
use crate::units::Time;

/// Ask the plant whether it could start (`balloon-plant --check`): its
/// driver may have inputs of its own to refuse, such as a replay file. A
/// refusal is the plant's last line (printed here) and its exit code.
fn preflight(bin_dir: &std::path::Path, args: &LaunchArgs) -> Result<(), (String, u8)> {
    let path = bin_dir.join("balloon-plant");
    let mut command = std::process::Command::new(&path);
    command.arg("--check");
    match &args.scene.scene {
        Some(scene) => {
            command.arg("--scene").arg(scene);
        }
        None => {
            for set in DEFAULT_SCENE {
                command.args(["--set", set]);
            }
        }
    }
    for set in &args.scene.overrides {
        command.args(["--set", set]);
    }
    // The plant checks the scene the daemons will run: with `--mode`.
    if let Some(mode) = args.mode.map(LoopMode::from) {
        command.args(["--mode", mode.name()]);
    }
    let out = command.output().map_err(|e| {
        let message = format!(
            "cannot start {}: {e} (build the workspace: cargo build --release)",
            path.display()
        );
        (message.clone(), fail(message, exit::INTERNAL))
    })?;
    if out.status.success() {
        return Ok(());
    }
    // The plant's one-line error, as it printed it.
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprint!("{stderr}");
    stderr.lines().for_each(crate::daemon::keep_in_tail);
    let last = stderr.lines().last().unwrap_or_default();
    let message = last.strip_prefix("error: ").unwrap_or(last).to_string();
    let code = out
        .status
        .code()
        .and_then(|c| u8::try_from(c).ok())
        .unwrap_or(exit::INTERNAL);
    Err((message, code))
}

pub fn run(args: &LaunchArgs) -> CommandOutcome {
    let defaults: &[&str] = if args.scene.scene.is_some() {
        &[]
    } else {
        &DEFAULT_SCENE
    };
    let scene = match args.scene.load_with(defaults, args.mode.map(LoopMode::from)) {
        Ok(s) => s,
        Err(e) => return CommandOutcome::failed(None, e, exit::BAD_INPUT),
    };
    let expect = || Some(scene.expect.clone());
    // Refuse what cannot start before anything is written or spawned.
    let checked = job::start(&scene).and_then(|start| match scene.control.kind {
        ControlKind::None => Ok(()),
        _ => start.require_lambda_eq(&scene).map(|_| ()),
    });
    if let Err(e) = checked {
        return CommandOutcome::failed(expect(), Chain(&e), e.exit_code());
    }
    let bin_dir = match std::env::current_exe() {
        Ok(exe) => exe.parent().map(|p| p.to_path_buf()).unwrap_or_default(),
        Err(e) => return CommandOutcome::failed(expect(), format!("cannot locate the daemons: {e}"), exit::INTERNAL),
    };
    if let Err((message, code)) = preflight(&bin_dir, args) {
        return CommandOutcome::reported(expect(), message, code);
    }
    // Listen before anything starts: an address that cannot be bound stops here.
    let mut live = match args
        .foxglove
        .as_deref()
        .map(|addr| Live::start(addr, &scene, &args.instance))
    {
        None => None,
        Some(Ok(live)) => {
            eprintln!("Foxglove live view on {} (docs/foxglove.md)", live.url);
            Some(live)
        }
        Some(Err(e)) => return CommandOutcome::failed(expect(), Chain(&e), e.exit_code()),
    };
    let expect = expect();
    let job = Launch {
        scene,
        instance: args.instance.clone(),
        out: args.out.clone(),
        bin_dir,
    };
    let exits = match launch(&job) {
        Ok(exits) => exits,
        Err(e) => return CommandOutcome::failed(expect, Chain(&e), e.exit_code()),
    };
    if let Some(live) = &mut live {
        live.end_of_run();
    }
    let path = job.out.join("summary.json");
    let Some(mut summary) = read_json::<Summary>(&path) else {
        let message = format!("the plant left no summary in {}", job.out.display());
        return CommandOutcome::failed(expect, message, exits.exit_code());
    };
    add_restarts(&mut summary, &exits);
    summary.daemons = Some(Daemons {
        plant_exit_code: exits.plant,
        controller_exit_code: exits.controller,
        signal: exits.signal.map(|s| s.as_str().to_string()),
        restarts: exits.restarts.iter().filter(|r| r.restarted).count() as u64,
        controller: read_json::<ControllerStats>(&job.out.join(crate::launch::CONTROLLER_STATS)),
    });
    // The expectations are evaluated if the plant ran to the end (its own
    // code 0, no error), also when the controller died on the way and was
    // not restarted: the plant's record is whole, and the death is a fault
    // that `max_faults` judges. A missed bound is then exit 6, and a launch
    // that failed otherwise keeps its code (a dead controller is exit 5 if
    // every bound held); the JUnit report's run case is an error either way.
    expectations::apply(&job.scene, &mut summary);
    let code = match (summary.exit_code, exits.exit_code()) {
        (6, _) => exit::EXPECTATION,
        (_, launched) => launched,
    };
    let lost = (exits.plant == Some(0) && exits.exit_code() != exit::OK).then(|| {
        let message = lost_controller(&exits);
        fail(&message, exit::LOOP);
        message
    });
    if let Err(e) = write_json_atomic(&path, &summary) {
        return CommandOutcome::failed(expect, format!("cannot write {}: {e}", path.display()), exit::OUTPUT);
    }
    if let (Some(live), Ok(json)) = (&mut live, std::fs::read(&path)) {
        live.publish_summary(&json);
    }
    print_table(&job.scene, &summary, &exits);
    super::print_expectations(&summary);
    // The plant links no plotting: its run's plots are drawn here, from its files.
    super::plotted(&job.out, code, summary, lost)
}

/// Why a launch whose plant finished still failed: its controller did not
/// end cleanly, and the plant ran on without it.
fn lost_controller(exits: &DaemonExits) -> String {
    match exits.restarts.iter().rfind(|r| !r.restarted) {
        Some(r) => format!(
            "{} {}, {:.3} s into the launch, {}: the plant finished on the safe voltage",
            r.daemon, r.ended, r.at_seconds, r.action
        ),
        None => match exits.controller {
            Some(c) => format!("balloon-controller ended with exit code {c} after the plant"),
            None => "balloon-controller did not end with the plant and was killed".to_string(),
        },
    }
}

/// A JSON file a daemon wrote, typed; `None` if it is missing or unreadable
/// (the daemon died before writing it).
fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Option<T> {
    let text = std::fs::read_to_string(path).ok()?;
    match serde_json::from_str(&text) {
        Ok(value) => Some(value),
        Err(e) => {
            eprintln!("warning: {} cannot be read: {e}", path.display());
            None
        }
    }
}

/// The supervisor's restarts join the plant's faults in `summary.json`,
/// each with the times of the controller outage it caused. In realtime that
/// is the outage nearest to the death on the plant's ticks (the supervisor's
/// wall clock against tick 0's, `realtime.started_unix`): the plant records
/// every silence of two ticks or more, and a busy machine's short ones come
/// before, between and after the deaths. In lockstep, where ticks keep no
/// wall clock, the i-th restart takes the i-th outage.
fn add_restarts(summary: &mut Summary, exits: &DaemonExits) {
    let tick = summary.scene.run.tick;
    let Some(stats) = summary.loop_stats.as_mut() else {
        return;
    };
    let outages: Vec<(Option<f64>, Option<f64>)> = stats
        .faults
        .iter()
        .filter(|f| f.kind == "controller-silent")
        .map(|f| (f.start_t, f.end_t))
        .collect();
    let clock = stats
        .realtime
        .as_ref()
        .and_then(|rt| Some((rt.started_unix?, rt.period_seconds)))
        .filter(|(_, period)| *period > 0.0);
    let entries = exits.restarts.iter().enumerate().map(|(i, r)| {
        let at_t = clock.map(|(t0, period)| (r.at_unix - t0) / period * tick);
        let (start_t, end_t) = match at_t {
            Some(at) => nearest_outage(&outages, at),
            None => outages.get(i).copied(),
        }
        .unwrap_or((None, None));
        Fault {
            kind: format!("{}-exit", r.daemon.trim_start_matches("balloon-")),
            start_t,
            end_t,
            action: format!("{} ({}), {:.3} s into the launch", r.action, r.ended, r.at_seconds),
        }
    });
    stats.faults.extend(entries.collect::<Vec<_>>());
}

/// The outage (start, end; an open end lasted to the end of the run)
/// nearest to time `at`: one that spans it, else the one with an end
/// closest to it.
fn nearest_outage(outages: &[(Option<f64>, Option<f64>)], at: f64) -> Option<(Option<f64>, Option<f64>)> {
    let distance = |&(start, end): &(Option<f64>, Option<f64>)| {
        let start = start.unwrap_or(f64::NEG_INFINITY);
        let end = end.unwrap_or(f64::INFINITY);
        if (start..=end).contains(&at) {
            0.0
        } else {
            (start - at).abs().min((end - at).abs())
        }
    };
    outages
        .iter()
        .min_by(|a, b| distance(a).total_cmp(&distance(b)))
        .copied()
}

fn print_table(scene: &Scene, s: &Summary, exits: &DaemonExits) {
    let pct = |e: f64| 100.0 * e / scene.control.amplitude;
    let kind = match scene.control.kind {
        ControlKind::None => "open loop (held excitation)",
        ControlKind::Pd => "PD",
        ControlKind::IlcPd => "ILC-PD",
    };
    println!(
        "{kind}, G = {}, {}, wait {}: {} ticks to T = {} in {:.2} s",
        scene.passive.g,
        scene.run.mode.name(),
        scene.realtime.wait.name(),
        s.ticks,
        Time(s.t_end),
        s.wall_seconds
    );
    let periods = s.period_max_error.as_deref().unwrap_or_default();
    if scene.control.kind == ControlKind::IlcPd {
        // The PD phase: the last whole period before learning starts.
        let k = ((scene.control.ilc_start / scene.load.period()).floor() as usize).max(1);
        if let Some(e) = periods.get(k - 1) {
            println!(
                "  steady error, PD phase (period {k}):     {e:.3e} ({:.4} % of A)",
                pct(*e)
            );
        }
    }
    if let (Some(e), Some([a, b])) = (
        s.steady_max_error,
        scene.metrics.steady_periods.or(Some(scene.steady_periods())),
    ) {
        println!(
            "  steady error, periods {a}–{b}:            {e:.3e} ({:.4} % of A)",
            pct(e)
        );
    }
    let Some(stats) = &s.loop_stats else {
        return;
    };
    println!(
        "  ticks per second:                     {:.0}",
        stats.ipc.ticks_per_second
    );
    println!("  round trip: {}", us(&stats.ipc.round_trip_ns));
    if let Some(rt) = &stats.realtime {
        let controller_cpu = s
            .daemons
            .as_ref()
            .and_then(|d| d.controller.as_ref())
            .map_or(f64::NAN, |c| c.cpu_share);
        println!(
            "  realtime: period {:.1} µs, late {} / missing {} of {} ticks, longest gap {} ticks, CPU plant {:.2} controller {:.2}",
            rt.period_seconds * 1e6,
            rt.late_commands,
            rt.missing_commands,
            rt.ticks,
            rt.longest_gap_ticks,
            rt.cpu_share,
            controller_cpu
        );
        if let Some(n) = s.steady_unserved_ticks.filter(|n| *n > 0) {
            println!("  steady window: {n} ticks served by a late, held or safe command");
        }
        println!("  tick lateness: {}", us(&rt.lateness_ns));
    }
    let controller = s.daemons.as_ref().and_then(|d| d.controller.as_ref());
    for (daemon, granted) in [
        ("plant", stats.scheduling.as_ref()),
        ("controller", controller.and_then(|c| c.scheduling.as_ref())),
    ] {
        if let Some(g) = granted {
            println!("  {daemon} loop thread: {}", crate::scheduling::describe(g));
        }
    }
    if let Some(e) = &s.error {
        println!("  stopped: {e}");
    }
    if !stats.faults.is_empty() {
        println!("  faults:");
        let t = |v: Option<f64>| v.map_or("null".to_string(), |v| Time(v).to_string());
        for f in &stats.faults {
            println!(
                "    \"{}\" from T = {} to T = {}: \"{}\"",
                f.kind,
                t(f.start_t),
                t(f.end_t),
                f.action
            );
        }
    }
    if let Some(sig) = exits.signal {
        println!("  {} forwarded to both daemons", sig.as_str());
    }
}

fn us(p: &Percentiles) -> String {
    let u = |ns: u64| ns as f64 / 1000.0;
    format!(
        "p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
        u(p.p50),
        u(p.p99),
        u(p.p999),
        u(p.max)
    )
}

#[cfg(test)]
mod tests {
    use super::nearest_outage;

    #[test]
    fn a_death_takes_the_outage_it_falls_in_not_the_first_of_the_run() {
        // A busy machine's short silences at T = 0.1 and 10, the death's at
        // 250 (to 260), another short one at 300.
        let outages = [
            (Some(0.1), Some(0.2)),
            (Some(10.0), Some(10.5)),
            (Some(250.0), Some(260.0)),
            (Some(300.0), Some(300.5)),
        ];
        // The supervisor sees the death a little after the plant's first
        // silent tick, or (a hung controller) before it.
        assert_eq!(nearest_outage(&outages, 250.4), Some((Some(250.0), Some(260.0))));
        assert_eq!(nearest_outage(&outages, 249.0), Some((Some(250.0), Some(260.0))));
        // A controller not restarted: its outage lasts to the end.
        let open = [(Some(0.1), Some(0.2)), (Some(250.0), None)];
        assert_eq!(nearest_outage(&open, 900.0), Some((Some(250.0), None)));
        assert_eq!(nearest_outage(&[], 1.0), None);
    }
}
