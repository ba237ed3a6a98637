//! `balloon monitor` as a user runs it: the dashboard in a real terminal
//! (tmux) and `--once`, fed by a synthetic publisher in this process
//! (`TelemetryPublisher` on an instance of the test's own, at about 50 Hz)
//! whose figures are known, so what is shown can be checked against what
//! was sent.

use crate::common;

use balloon::ipc::telemetry::TelemetryPublisher;
use balloon::wire::telemetry::*;
use balloon::wire::ServiceNames;
use common::bins::{bin, instance, spawn_launch};
use common::tmux;
use std::f64::consts::TAU;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

const SCENE: &str = "ilc-pd G=5 Kp=2 Kd=8, lockstep, wait hybrid, driver model (synthetic)";
/// Ticks in each synthetic message.
const TICKS: u64 = 20;
const END_TEXT: &str = "synthetic run over";

/// Message `batch`: `TICKS` ticks more, and figures tied to the batch so a
/// screen can be checked for consistency: `late_commands = batch + 1`,
/// `missing_commands = 2 (batch + 1)`, `ticks = TICKS (batch + 1)`.
fn message(batch: u64) -> TelemetryMsg {
    let n = batch + 1;
    let mut s = StatusMsg::new(SCENE);
    s.tick = 0.01;
    s.period = 1.0;
    s.duration = 1000.0;
    s.tick_hz = 1000.0;
    s.amplitude = 0.05;
    s.bound = 0.05;
    s.k_ilc = 1.0;
    s.ilc = ILC_LEARNING;
    s.ticks = TICKS * n;
    s.on_time_commands = TICKS * n - 3 * n;
    s.late_commands = n;
    s.missing_commands = 2 * n;
    s.cpu_share = 0.25;
    s.lateness_ns = Percentiles {
        p50: 1_500,
        p99: 22_500,
        p999: 33_300,
        max: 444_400,
    };
    s.round_trip_ns = Percentiles {
        p50: 7_000,
        p99: 8_000,
        p999: 9_000,
        max: 10_000,
    };
    s.periods_len = 2;
    s.first_period = 1;
    s.period_max_error[..2].copy_from_slice(&[0.125, 0.0625]);
    let mut m = TelemetryMsg::new(42, batch, s);
    for seq in batch * TICKS..n * TICKS {
        let t = seq as f64 * 0.01;
        m.push_record(RecordMsg {
            seq,
            t,
            lambda1: 1.6 + 0.048 * (TAU * t - 0.1).sin(),
            lambda_d: 1.6 + 0.05 * (TAU * t).sin(),
            voltage: 0.3,
            error: 0.0,
            ..RecordMsg::EMPTY
        });
    }
    if batch == 3 {
        m.push_event(EventMsg::new(EVENT_FAULT_START, 0.6, None, "sensor-dropout: synthetic"));
    }
    m
}

/// A publisher thread on `instance`, 50 messages a second until stopped;
/// then a last message (`TELEMETRY_ENDED`, the RUN_END event).
struct Publisher {
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl Publisher {
    fn start(instance: &str) -> Self {
        let (stop, sent) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicU64::new(0)));
        let service = ServiceNames::new(instance).telemetry;
        let node_name = format!("{instance}-publisher");
        let (s, n) = (stop.clone(), sent.clone());
        let thread = std::thread::spawn(move || {
            let node = balloon::ipc::node(&node_name).unwrap();
            let publisher = TelemetryPublisher::open(&node, &service).unwrap();
            let mut batch = 0;
            while !s.load(Ordering::SeqCst) {
                publisher.send(&message(batch)).unwrap();
                batch += 1;
                n.store(batch, Ordering::SeqCst);
                std::thread::sleep(Duration::from_millis(20));
            }
            let mut last = message(batch);
            last.flags = TELEMETRY_ENDED;
            last.push_event(EventMsg::new(EVENT_RUN_END, batch as f64 * 0.2, None, END_TEXT));
            publisher.send(&last).unwrap();
            // A reader polls; leave it the time to take the last message.
            std::thread::sleep(Duration::from_millis(500));
        });
        Self {
            stop,
            sent,
            thread: Some(thread),
        }
    }

    fn sent(&self) -> u64 {
        self.sent.load(Ordering::SeqCst)
    }

    /// Send the last message and close.
    fn end(mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

impl Drop for Publisher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// The number after `label` on the screen.
fn number_after(screen: &str, label: &str) -> u64 {
    let at = screen
        .find(label)
        .unwrap_or_else(|| panic!("no `{label}` on the screen:\n{screen}"));
    screen[at + label.len()..]
        .trim_start()
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number after `{label}`:\n{screen}"))
}

/// The ticks and commands shown, checked against the publisher's rule.
fn shown_batch(screen: &str) -> u64 {
    let ticks = number_after(screen, "ticks ");
    let late = number_after(screen, "cmds on time ");
    let late_commands = number_after(&screen[screen.find("cmds on time").unwrap()..], " late ");
    let missing = number_after(screen, " missing ");
    assert_eq!(ticks, TICKS * late_commands, "{screen}");
    assert_eq!(missing, 2 * late_commands, "{screen}");
    assert_eq!(late, ticks - 3 * late_commands, "on time: {screen}");
    late_commands
}

#[test]
fn the_dashboard_waits_then_shows_live_figures_and_the_end_and_quits_on_q() {
    let _file = common::file_turn(module_path!());
    let instance = instance("monitor-tui");
    let term = tmux::monitor(&instance, 80, 24);
    term.wait_for(Duration::from_secs(10), |s| {
        s.contains(&format!("waiting for a loop on {instance}"))
    });
    let publisher = Publisher::start(&instance);
    let first = term.wait_for(Duration::from_secs(10), |s| {
        s.contains("running") && s.contains("ticks ")
    });
    let n1 = shown_batch(&first);
    assert!(n1 <= publisher.sent(), "shows batch {n1} of {} sent", publisher.sent());
    assert!(first.contains(SCENE), "{first}");
    assert!(first.contains("lateness      1.5   22.5   33.3  444.4"), "{first}");
    assert!(first.contains("round trip    7.0    8.0    9.0   10.0"), "{first}");
    assert!(first.contains("ILC learning  K_ILC 1.000"), "{first}");
    assert!(first.contains("CPU 25.0 %"), "{first}");
    std::thread::sleep(Duration::from_millis(300));
    let second = term.wait_for(Duration::from_secs(5), |s| s.contains("sensor-dropout: synthetic"));
    let n2 = shown_batch(&second);
    assert!(n2 > n1, "the figures did not move: {n1} then {n2}");
    assert!(n2 <= publisher.sent());
    // Time window keys: 3 periods at start, + widens to 4.
    term.send("+");
    term.wait_for(Duration::from_secs(5), |s| s.contains("window 4 periods"));
    // Paused, the figures stand still while telemetry still comes.
    term.send("p");
    let paused = term.wait_for(Duration::from_secs(5), |s| s.contains("PAUSED"));
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(shown_batch(&term.capture()), shown_batch(&paused), "paused");
    term.send("p");
    term.wait_for(Duration::from_secs(5), |s| !s.contains("PAUSED"));

    publisher.end();
    let ended = term.wait_for(Duration::from_secs(10), |s| s.contains(&format!("ended: {END_TEXT}")));
    assert!(ended.contains("run end"), "{ended}");
    // The final figures stay until q.
    std::thread::sleep(Duration::from_millis(500));
    assert!(term.capture().contains(&format!("ended: {END_TEXT}")));
    term.send("q");
    assert_eq!(term.wait_exit(Duration::from_secs(5)), 0);
    // The alternate screen is left: the dashboard is gone from the terminal.
    let after = term.capture();
    assert!(!after.contains("figures"), "{after}");
}

/// Also the monitor's own CPU share while it redraws (printed; the bound
/// only catches a busy loop), and SIGTERM ending it as `q` does.
#[test]
fn a_larger_terminal_shows_the_same_figures_and_sigterm_quits() {
    let _file = common::file_turn(module_path!());
    let instance = instance("monitor-large");
    let publisher = Publisher::start(&instance);
    let term = tmux::monitor(&instance, 160, 50);
    let screen = term.wait_for(Duration::from_secs(10), |s| s.contains("sensor-dropout: synthetic"));
    shown_batch(&screen);
    assert_eq!(screen.lines().count(), 50, "{screen}");
    assert!(screen.contains("lateness      1.5   22.5   33.3  444.4"), "{screen}");
    let (cpu, wall) = (term.cpu_seconds(), std::time::Instant::now());
    std::thread::sleep(Duration::from_secs(3));
    let share = (term.cpu_seconds() - cpu) / wall.elapsed().as_secs_f64();
    eprintln!(
        "balloon monitor at 160x50, 50 messages/s: {:.1} % of a core",
        100.0 * share
    );
    assert!(share < 0.5, "{share}");
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(term.pid()),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    assert_eq!(term.wait_exit(Duration::from_secs(5)), 0);
    assert!(!term.capture().contains("figures"), "the alternate screen is left");
    drop(publisher);
}

fn once(instance: &str, wait: &str) -> std::process::Output {
    std::process::Command::new(bin("balloon"))
        .args(["monitor", "--once", "--instance", instance, "--wait", wait])
        .output()
        .unwrap()
}

#[test]
fn once_prints_the_published_figures_as_json() {
    let _file = common::file_turn(module_path!());
    let instance = instance("monitor-once");
    let publisher = Publisher::start(&instance);
    // Let some messages go by: --once joins late and takes the history. On a
    // busy machine the publisher's node can take longer than a fixed wait to
    // come up (once it had sent 3 after 300 ms), so wait for its count.
    let started = std::time::Instant::now();
    while publisher.sent() < 15 {
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "the publisher sent {}",
            publisher.sent()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = once(&instance, "5");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(!text.to_lowercase().contains("nan"), "{text}");
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let n = json["counters"]["late_commands"].as_u64().unwrap();
    assert!(
        n >= 10 && n <= publisher.sent() + 1,
        "batch {n} of {}",
        publisher.sent()
    );
    assert_eq!(json["ticks"].as_u64(), Some(TICKS * n));
    assert_eq!(json["counters"]["missing_commands"].as_u64(), Some(2 * n));
    assert_eq!(json["t"].as_f64(), Some((TICKS * n - 1) as f64 * 0.01));
    assert_eq!(json["scene"], SCENE);
    assert_eq!(json["state"], "running");
    assert_eq!(json["ilc"], "learning");
    assert_eq!(json["k_ilc"].as_f64(), Some(1.0));
    assert_eq!(json["lateness_us"]["p99"].as_f64(), Some(22.5));
    assert_eq!(json["lateness_us"]["max"].as_f64(), Some(444.4));
    assert_eq!(json["round_trip_us"]["p50"].as_f64(), Some(7.0));
    assert_eq!(json["cpu_share"].as_f64(), Some(0.25));
    assert_eq!(
        json["period_max_error"],
        serde_json::json!([{"period": 1, "max_error": 0.125}, {"period": 2, "max_error": 0.0625}])
    );
    assert_eq!(json["ended"], false);
    assert_eq!(json["end"], serde_json::Value::Null);
    assert_eq!(json["messages_lost"].as_u64(), Some(0));
    publisher.end();
}

#[test]
fn once_without_a_loop_fails_naming_the_instance() {
    let _file = common::file_turn(module_path!());
    let instance = instance("monitor-none");
    let out = once(&instance, "0.3");
    assert_eq!(out.status.code(), Some(5));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&instance) && err.contains("no loop"), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn bad_input_is_refused_naming_the_value() {
    let _file = common::file_turn(module_path!());
    for (args, named) in [
        (vec!["monitor", "--once", "--instance", "rig λ"], "rig λ"),
        (vec!["monitor", "--once", "--wait=-1"], "`-1`"),
        (
            vec!["monitor", "--once", "--instance", ""],
            "invalid value '' for '--instance <NAME>'",
        ),
    ] {
        let out = std::process::Command::new(bin("balloon")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(named), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    // The dashboard needs a terminal: with stdout a pipe it says so.
    let out = std::process::Command::new(bin("balloon"))
        .args(["monitor"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--once"));
}

/// The dashboard on a real loop: a realtime launch at the balloon's own time
/// (1646 ticks/s, 12 s), watched in an 80×24 terminal.
#[test]
fn the_dashboard_follows_a_real_realtime_launch_and_quits_on_q() {
    let _file = common::file_turn(module_path!());
    let instance = instance("monitor-live");
    let dir = common::scratch("monitor-live");
    let mut launch = spawn_launch(
        &instance,
        &dir,
        &["--scene", "config/rig-realtime-g5.toml", "--set", "run.duration=10000"],
    );
    let tm = tmux::monitor(&instance, 80, 24);
    let live = |s: &str| s.contains("running") && s.contains("ticks ") && number_after(s, "ticks ") > 0;
    let first = tm.wait_for(Duration::from_secs(30), live);
    assert!(
        first.contains("ILC-PD Kp=2 Kd=8 · G=5 · realtime 1646 Hz · wait paced · driver model"),
        "{first}"
    );
    let ticks = number_after(&first, "ticks ");
    std::thread::sleep(Duration::from_secs(1));
    let second = tm.wait_for(Duration::from_secs(10), |s| {
        live(s) && number_after(s, "ticks ") > ticks
    });
    // A second of a 1646 Hz loop, give or take the captures' own timing.
    let more = number_after(&second, "ticks ") - ticks;
    assert!(
        (800..=4000).contains(&more),
        "{more} ticks in about a second:\n{second}"
    );
    assert!(number_after(&second, "ticks ") <= 20_001);
    // The rig scene's loop threads, as the kernel granted them: FIFO 80,
    // the plant on CPU 1 and the controller on CPU 0, memory locked.
    let out = once(&instance, "5");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let snapshot: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let threads = snapshot["loop_threads"].as_array().unwrap();
    for (daemon, cpu) in [("plant", "1"), ("controller", "0")] {
        let t = threads
            .iter()
            .find(|t| t["daemon"] == daemon)
            .unwrap_or_else(|| panic!("{snapshot}"));
        assert_eq!(
            (t["policy"].as_str(), t["priority"].as_u64()),
            (Some("fifo"), Some(80)),
            "{t}"
        );
        assert_eq!(t["cpus"], cpu, "{t}");
        assert!(t["locked_kib"].as_u64().unwrap() > 1024, "{t}");
    }
    tm.send("q");
    assert_eq!(tm.wait_exit(Duration::from_secs(10)), 0);
    assert!(launch.wait().unwrap().success());
    assert_eq!(common::bins::summary(&dir)["ticks"], 20_000);
}

/// A monitor killed outright (SIGKILL) while attached to a lockstep loop:
/// the loop runs on to its end, and its trace is still `simulate`'s, byte
/// for byte.
#[test]
fn a_monitor_killed_outright_leaves_a_lockstep_loop_undisturbed() {
    let _file = common::file_turn(module_path!());
    let instance = instance("monitor-kill");
    let dir = common::scratch("monitor-kill");
    let set = ["--set", "run.duration=4000", "--set", "output.decimate=10"];
    let scene = ["--scene", "config/fig4-ilc-g5.toml"];
    let args: Vec<&str> = scene
        .iter()
        .chain(&set)
        .chain(&["--mode", "lockstep"])
        .copied()
        .collect();
    let mut launch = spawn_launch(&instance, &dir, &args);
    let tm = tmux::monitor(&instance, 80, 24);
    tm.wait_for(Duration::from_secs(30), |s| {
        s.contains("running") && s.contains("lockstep") && number_after(s, "ticks ") > 0
    });
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(tm.pid()), nix::sys::signal::Signal::SIGKILL).unwrap();
    assert_eq!(tm.wait_exit(Duration::from_secs(10)), 128 + 9);
    assert!(launch.wait().unwrap().success());
    let single = common::scratch("monitor-kill-simulate");
    let mut sim = vec!["simulate", "--out", single.to_str().unwrap()];
    sim.extend(scene.iter().chain(&set));
    assert!(common::bins::run("balloon", &sim).status.success());
    assert!(
        std::fs::read(dir.join("trace.csv")).unwrap() == std::fs::read(single.join("trace.csv")).unwrap(),
        "the lockstep trace with a monitor killed mid-run differs from simulate's"
    );
}
