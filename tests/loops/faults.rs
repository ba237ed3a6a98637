//! Faults across the two-process loop, with real signals to real processes:
//! a killed controller (with and without restart), a killed plant, SIGTERM to
//! the supervisor, a launch after a crashed one, a second controller, another
//! user. Runs are realtime at tick 0.05 and 2 kHz (20 000 ticks, 10 s for 20
//! periods) with blocking waits, so that a kill after a few seconds lands
//! mid-run whatever the machine's speed.

use crate::common;

use balloon::ipc::{self, LinkError, PeerWait, PlantLink, Received};
use balloon::scene::WaitStrategy;
use balloon::testing::{HarnessError, Run, Scenario};
use balloon::wire::{Applied, SampleMsg, ServiceNames, COMMAND_SAFE};
use common::bins::{
    assert_nothing_left, await_dead, await_start, await_trace_rows, bin, instance, pids, signal_all, summary,
};
use common::scratch;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// Realtime runs are timed: one at a time, so that they do not share the
/// two cores with each other.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Realtime at tick 0.05 and 2 kHz: 20 periods take 10 s of wall clock.
const REALTIME: [&str; 6] = [
    "--mode",
    "realtime",
    "--set",
    "run.tick=0.05",
    "--set",
    "realtime.time_scale=8.23",
];

/// Lockstep: deterministic; with blocking waits 10 000–80 000 ticks/s.
const LOCKSTEP: [&str; 2] = ["--mode", "lockstep"];

/// fig4's ILC-PD loop with blocking waits, in `mode`, with `sets`, into
/// `dir`: through `balloon::testing`, as a lab's own fault test would run it.
fn scenario(dir: &Path, mode: &[&str], sets: &[&str]) -> Scenario {
    Scenario::new("config/fig4-ilc-g5.toml")
        .out(dir)
        .args(mode)
        .set("realtime.wait=block")
        .sets(sets.iter().copied())
}

fn trace(dir: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

/// The launch exited 0, or its log says why not.
fn assert_succeeded(run: &Run) {
    assert_eq!(run.exit_code, 0, "{}", run.stderr);
}

#[test]
fn killed_controller_is_restarted_and_learning_resumes_from_the_checkpoint() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-restart");
    // safety.lockstep_wait below supervise.backoff (0.2 s), so that the
    // outage has begun before the restarted controller can answer
    // (tests/loops/mcap.rs's restart test says why).
    let running = scenario(
        &dir,
        &LOCKSTEP,
        &[
            "run.duration=2000",
            "metrics.steady_periods=[35, 40]",
            "safety.lockstep_wait=0.05",
        ],
    )
    .spawn()
    .unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-controller", &instance);
    // Kill once learning is well under way: past T = 400 (period 9).
    await_trace_rows(&dir, 40_000);
    assert_eq!(signal_all("balloon-controller", &instance, Signal::SIGKILL), 1);
    let run = running.wait().unwrap();
    assert_succeeded(&run);
    let s = summary(&dir);
    let faults = s["faults"].as_array().unwrap();
    let span = |f: &Value| f["end_t"].as_f64().unwrap_or(1e9) - f["start_t"].as_f64().unwrap_or(0.0);
    let outage = faults
        .iter()
        .filter(|f| f["kind"] == "controller-silent")
        .max_by(|a, b| span(a).total_cmp(&span(b)))
        .expect("the outage is recorded");
    let restart = faults
        .iter()
        .find(|f| f["kind"] == "controller-exit")
        .expect("the restart is recorded");
    assert!(restart["action"].as_str().unwrap().contains("restarted"), "{restart}");
    assert_eq!(
        s["daemons"]["controller_exit_code"], 0,
        "the restarted controller finished the run"
    );
    assert_eq!(trace(&dir).len(), 200_001, "every tick recorded");
    assert!(
        run.stderr.contains("restored the learned feed-forward"),
        "the restarted controller read the checkpoint"
    );
    // Learning resumed from the checkpoint: two periods after the restart the
    // error is back below 0.1 % of A (PD alone: 45 %), and the steady error of
    // periods 35–40 is below 1e-5 (undisturbed: 3.8e-6 in period 20 already).
    let end = outage["end_t"].as_f64().unwrap();
    let errors: Vec<f64> = s["period_max_error"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let first = (end / 50.0).ceil() as usize + 2;
    eprintln!("outage {outage}; period errors {errors:?}");
    assert!(first <= 33, "the kill landed too late in the run: T = {end}");
    for (k, e) in errors.iter().enumerate().skip(first - 1) {
        assert!(*e < 0.001 * 0.05, "period {}: {e}", k + 1);
    }
    assert!(
        s["steady_max_error"].as_f64().unwrap() < 1e-5,
        "{}",
        s["steady_max_error"]
    );
    assert_nothing_left(&instance);
}

#[test]
fn killed_controller_without_restart_leaves_the_safe_voltage_within_the_timeout() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-norestart");
    let running = scenario(
        &dir,
        &REALTIME,
        &[
            "supervise.restart=never",
            "run.duration=300",
            "metrics.steady_periods=[1, 6]",
            // 10 ticks of 0.05 t0 (the value is in seconds of the balloon's time).
            "safety.command_timeout=0.0006",
        ],
    )
    .spawn()
    .unwrap();
    await_start("balloon-controller", running.instance());
    std::thread::sleep(Duration::from_millis(1200));
    assert_eq!(signal_all("balloon-controller", running.instance(), Signal::SIGKILL), 1);
    let run = running.wait().unwrap();
    assert_eq!(
        run.exit_code, 5,
        "a controller that failed and stayed down: {:?}",
        run.summary.error
    );
    let s = summary(&dir);
    assert_eq!(s["daemons"]["plant_exit_code"], 0, "the plant kept ticking to the end");
    let rows = trace(&dir);
    assert_eq!(rows.len(), 6001);
    let outage = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["end_t"].is_null())
        .unwrap()
        .clone();
    assert!(
        outage["end_t"].is_null() && outage["action"].as_str().unwrap().contains("safe voltage"),
        "{outage}"
    );
    let start = outage["start_t"].as_f64().unwrap();
    let first_silent = rows.iter().position(|r| (r[0] - start).abs() < 1e-9).unwrap();
    // Columns: t, λ1, λ1', voltage, λd, e, φpd, φilc, safe. Until the
    // timeout the plant applies what the last command planned for each tick:
    // the excitation there, the learned memory of that tick (what the tick a
    // period earlier applied beyond the excitation: its Φ_ILC + Φ_PD) ramped
    // by K_ILC, and the last command's feedback held.
    let last = &rows[first_silent - 1];
    let scene = &s["scene"];
    let (v_dc, v_ac) = (
        scene["load"]["v_dc"].as_f64().unwrap(),
        scene["load"]["v_ac"].as_f64().unwrap(),
    );
    let omega = scene["load"]["omega"].as_f64().unwrap();
    let per_period = (50.0 / 0.05) as usize;
    let mut checked = 0;
    for (i, r) in rows[first_silent..].iter().enumerate() {
        if i < 9 {
            assert_eq!(r[8], 0.0, "tick {i} of the outage is not yet safe");
            assert_eq!((r[6], r[7]), (last[6], last[7]), "tick {i}: the last command's terms");
            let j = first_silent + i - per_period;
            // A period earlier the tick was served fresh (its terms are its own).
            if rows[j][6] != rows[j - 1][6] {
                let k = ((r[0] - 100.0) / 50.0).tanh().max(0.0);
                let planned = v_dc + v_ac * (omega * r[0]).sin() + last[6] + k * (rows[j][7] + rows[j][6]);
                assert!(
                    (r[3] - planned.max(0.0)).abs() < 1e-9,
                    "tick {i}: {} vs planned {planned}",
                    r[3]
                );
                checked += 1;
            }
        } else {
            assert_eq!((r[3], r[8]), (0.0, 1.0), "tick {i} of the outage: the safe voltage");
        }
    }
    assert!(checked >= 5, "the plan was checked at {checked} ticks only");
    // The error recorded at every tick of the outage is the balloon's own,
    // λ1d(t) − λ1 with λ1d from the scene (not the 0 of a safe command), and
    // the steady error over a window holding the outage is that large.
    let (eq, a, omega) = (
        s["lambda_eq"].as_f64().unwrap(),
        s["amplitude"].as_f64().unwrap(),
        s["scene"]["load"]["omega"].as_f64().unwrap(),
    );
    let mut worst: f64 = 0.0;
    for r in &rows[first_silent..] {
        let own = eq + a * (omega * r[0]).sin() - r[1];
        assert!((r[5] - own).abs() < 1e-9, "T = {}: error {} vs {own}", r[0], r[5]);
        worst = worst.max(own.abs());
    }
    let steady = s["steady_max_error"].as_f64().unwrap();
    eprintln!(
        "dead controller: steady error {steady} ({} % of A)",
        s["steady_max_error_pct"]
    );
    assert!(worst > a, "at 0 V the balloon is far from λ1d: {worst}");
    assert!(steady >= worst, "{steady} vs {worst}");
    assert!(s["steady_unserved_ticks"].as_u64().unwrap() > 0);
    assert_nothing_left(run.instance.as_deref().unwrap());
}

#[test]
fn killed_plant_gets_the_safe_voltage_and_a_new_plant_is_served() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-plantkill");
    let running = scenario(&dir, &REALTIME, &["safety.sample_timeout=0.3"])
        .spawn()
        .unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-plant", &instance);
    std::thread::sleep(Duration::from_secs(3));
    // Stand in for a restarted plant on the same instance, once the plant is
    // dead (a node made while it is still dying finds it alive). Its ports
    // are released by the dead-node cleanup of whichever process comes first,
    // and on a loaded machine that can take a moment: the sample publisher
    // was still taken 35–175 ms after the plant's death in 7 runs of 8 with
    // two busy loops beside (and the test failed on it in 1 CI run and in
    // half of the loaded runs before it waited). A restarted plant waits.
    let plant = pids("balloon-plant", &instance);
    assert_eq!(signal_all("balloon-plant", &instance, Signal::SIGKILL), 1);
    await_dead(&plant);
    {
        let names = ServiceNames::new(&instance);
        let started = std::time::Instant::now();
        let (node, link) = loop {
            let node = ipc::node("test-plant").unwrap();
            match PlantLink::open_plant(&node, &names, true) {
                Ok(link) => break (node, link),
                Err(e @ LinkError::PortTaken { .. }) if started.elapsed() < Duration::from_secs(10) => {
                    eprintln!("after {:?}: {e}", started.elapsed());
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("{e:?}"),
            }
        };
        assert_eq!(
            link.wait_for_peer(&node, Duration::from_secs(3)).unwrap(),
            PeerWait::Connected
        );
        let safe = match link.recv(&node, WaitStrategy::Block, Duration::from_secs(2)).unwrap() {
            Received::Message(cmd) => cmd,
            other => panic!("no command from the controller: {other:?}"),
        };
        assert_eq!(
            (safe.voltage, safe.flags & COMMAND_SAFE),
            (0.0, COMMAND_SAFE),
            "{safe:?}"
        );
        let start = Applied {
            seq: None,
            voltage: 0.0,
        };
        link.send(SampleMsg::new(0, 0.0, 1.8172245977215, Some(0.0), 0, start))
            .unwrap();
        let answer = loop {
            match link.recv(&node, WaitStrategy::Block, Duration::from_secs(2)).unwrap() {
                Received::Message(cmd) if cmd.seq == 0 && cmd.flags & COMMAND_SAFE == 0 => break cmd,
                Received::Message(_) => continue,
                other => panic!("the new plant was not served: {other:?}"),
            }
        };
        // At rest at λ_eq at T = 0: e = 0, e' = A·Ω, so Φ = v_dc + Kd·A·Ω.
        let expected = 0.1 + 8.0 * 0.05 * std::f64::consts::TAU / 50.0;
        assert!((answer.voltage - expected).abs() < 1e-9, "{answer:?}");
    }
    // The killed plant wrote no summary: the harness says so, with the code.
    match running.wait() {
        Err(HarnessError::Summary { exit_code: 5, .. }) => {}
        other => panic!("exit 5 without a summary expected: {other:?}"),
    }
    assert!(trace(&dir).len() >= 4096, "what the killed plant had flushed is kept");
    assert_nothing_left(&instance);
}

#[test]
fn sigterm_to_launch_stops_cleanly_and_keeps_every_tick() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-sigterm");
    let running = scenario(&dir, &REALTIME, &[]).spawn().unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-plant", &instance);
    std::thread::sleep(Duration::from_secs(2));
    kill(Pid::from_raw(running.pid() as i32), Signal::SIGTERM).unwrap();
    assert_succeeded(&running.wait().unwrap());
    let s = summary(&dir);
    assert!(s["error"].as_str().unwrap().contains("interrupted"), "{}", s["error"]);
    assert_eq!(s["daemons"]["signal"], "SIGTERM");
    let ticks = s["ticks"].as_u64().unwrap();
    assert!(ticks > 1000 && ticks < 20_000, "stopped mid-run: {ticks}");
    let rows = trace(&dir);
    assert_eq!(
        rows.len() as u64,
        ticks + 1,
        "a row for every integrated tick, and T = 0's"
    );
    assert_eq!(
        rows.last().unwrap()[0],
        s["t_end"].as_f64().unwrap(),
        "the summary ends where the trace does"
    );
    assert_nothing_left(&instance);
}

#[test]
fn a_launch_right_after_a_crashed_one_starts_and_passes() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let instance = instance("crash");
    let dir = scratch("fault-crash");
    let running = scenario(&dir, &REALTIME, &[]).instance(&instance).spawn().unwrap();
    await_start("balloon-plant", &instance);
    await_start("balloon-controller", &instance);
    std::thread::sleep(Duration::from_millis(500));
    // Everything dies at once, as in a power cut: nothing cleans up (a
    // dropped `Running` stops cleanly: a restarted controller's new node
    // then cleaned the dead ones' services, and the precondition failed).
    running.power_cut();
    assert!(
        !ipc::services_with_prefix(&instance).unwrap().is_empty(),
        "a crash leaves its services behind"
    );
    let again = Scenario::new("config/fig3-pd-g5.toml")
        .instance(&instance)
        .out(&dir)
        .launch()
        .unwrap();
    assert_succeeded(&again);
    let pct = again.summary.steady_max_error_pct.unwrap();
    assert!((pct - 45.4552).abs() < 0.003, "{pct}");
    assert_nothing_left(&instance);
}

#[test]
fn a_second_controller_is_refused_and_the_loop_is_undisturbed() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-second");
    let running = scenario(
        &dir,
        &LOCKSTEP,
        &["run.duration=2000", "metrics.steady_periods=[15, 20]"],
    )
    .spawn()
    .unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-controller", &instance);
    // The first controller serves once the trace grows (a fixed wait was
    // too short on a busy machine: the second one then took the loop).
    await_trace_rows(&dir, 4096);
    let second = Command::new(bin("balloon-controller"))
        .args(["--scene", "config/fig4-ilc-g5.toml", "--instance", &instance])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert_eq!(second.status.code(), Some(5));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("another controller already serves this instance"), "{err}");
    assert_succeeded(&running.wait().unwrap());
    let s = summary(&dir);
    assert!(
        !s["faults"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["kind"] == "controller-exit"),
        "{}",
        s["faults"]
    );
    let pct = s["steady_max_error_pct"].as_f64().unwrap();
    // Lockstep: exactly the undisturbed loop's figure (the window 15–20 of 40).
    assert!((pct - 0.011493).abs() < 0.0005, "{pct}");
    assert_nothing_left(&instance);
}

#[test]
fn another_user_cannot_open_the_loop() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    // Not skipped without it: scripts/test installs it (util-linux).
    assert!(
        Command::new("runuser").arg("--help").output().is_ok(),
        "runuser is missing: install Debian's util-linux (scripts/test does)"
    );
    let dir = scratch("fault-nobody");
    let running = scenario(&dir, &REALTIME, &["run.duration=300", "metrics.steady_periods=[1, 6]"])
        .spawn()
        .unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-controller", &instance);
    let exe = bin("balloon-controller");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/fig4-ilc-g5.toml");
    let intruder = Command::new("runuser")
        .args([
            "-u",
            "nobody",
            "--",
            exe.to_str().unwrap(),
            "--scene",
            scene.to_str().unwrap(),
            "--instance",
            &instance,
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&intruder.stderr);
    eprintln!("nobody: {}", err.trim());
    // Refused by iceoryx2's permissions (the node or the services), with the
    // loop's exit code: not a crash, not a mistaken "already served".
    assert_eq!(intruder.status.code(), Some(5), "user nobody: {err}");
    assert!(
        err.contains(&format!("cannot create the iceoryx2 node `{instance}-controller`"))
            || err.contains(&format!("cannot open the service `{instance}/")),
        "{err}"
    );
    assert!(!err.contains("already serves"), "{err}");
    assert_succeeded(&running.wait().unwrap());
    assert!(!summary(&dir)["faults"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f["kind"] == "controller-exit"));
    assert_nothing_left(&instance);
}

/// Kill the controller of `instance` and wait until the supervisor has
/// reaped it (its process is gone, not only a zombie): it has then decided
/// what to do, and with `supervise.backoff` a restart is pending.
fn kill_controller_and_await_the_supervisor(instance: &str) {
    let controller = pids("balloon-controller", instance);
    assert_eq!(signal_all("balloon-controller", instance, Signal::SIGKILL), 1);
    let started = std::time::Instant::now();
    while controller.iter().any(|pid| Path::new(&format!("/proc/{pid}")).exists()) {
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "the supervisor did not reap {controller:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The fault of the controller's death, from `summary.json`.
fn controller_exit(dir: &Path) -> Value {
    summary(dir)["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "controller-exit")
        .cloned()
        .expect("the controller's death is recorded")
}

/// fig4's loop in realtime with a minute-long restart backoff and `sets`,
/// its controller killed once `rows` ticks are on disk, and the supervisor
/// then waiting out the backoff: the launch and its instance.
fn in_a_restart_backoff(dir: &Path, sets: &[&str], rows: usize) -> (balloon::testing::Running, String) {
    let sets: Vec<&str> = ["supervise.backoff=60"].iter().chain(sets).copied().collect();
    let running = scenario(dir, &REALTIME, &sets).spawn().unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-controller", &instance);
    await_trace_rows(dir, rows);
    kill_controller_and_await_the_supervisor(&instance);
    (running, instance)
}

/// The backoff's restart was called off (`why`): no restart, and the
/// controller's death is recorded so.
fn assert_called_off(dir: &Path, why: &str) {
    assert_eq!(summary(dir)["daemons"]["restarts"], 0);
    let fault = controller_exit(dir);
    let action = fault["action"].as_str().unwrap();
    assert!(
        action.contains(&format!("not restarted ({why} during the backoff)")),
        "{fault}"
    );
}

/// A restart's backoff is a branch of the supervisor's loop, not a sleep
/// inside one: SIGTERM during a minute-long backoff stops the launch at
/// once (the supervisor slept through it, deaf, before: a minute), and the
/// record says the restart was called off.
#[test]
fn a_signal_during_a_restart_backoff_stops_the_launch_at_once() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-backoff-signal");
    // 40 periods: 20 s of wall clock, longer than the test waits.
    let (running, instance) = in_a_restart_backoff(&dir, &["run.duration=2000"], 4096);
    let asked = std::time::Instant::now();
    kill(Pid::from_raw(running.pid() as i32), Signal::SIGTERM).unwrap();
    let run = running.wait().unwrap();
    let took = asked.elapsed();
    assert!(took < Duration::from_secs(10), "stopped {took:?} after SIGTERM");
    assert_succeeded(&run);
    assert_eq!(summary(&dir)["daemons"]["signal"], "SIGTERM");
    assert_called_off(&dir, "stopping on a signal");
    assert_nothing_left(&instance);
}

/// The plant's end during a restart's backoff ends the launch when the
/// plant ends (it waited out the backoff before), with the controller lost:
/// exit 5.
#[test]
fn the_plant_ending_during_a_restart_backoff_ends_the_launch() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-backoff-end");
    let started = std::time::Instant::now();
    // 12 periods: 6 s of wall clock; the kill lands after 2 s (the first
    // 4096 ticks on disk).
    let sets = ["run.duration=600", "metrics.steady_periods=[1, 6]"];
    let (running, instance) = in_a_restart_backoff(&dir, &sets, 4000);
    let run = running.wait().unwrap();
    let took = started.elapsed();
    assert!(took < Duration::from_secs(30), "ended {took:?} after the start");
    assert_eq!(run.exit_code, 5, "{}", run.stderr);
    assert_eq!(
        summary(&dir)["daemons"]["plant_exit_code"],
        0,
        "the plant ran to its end"
    );
    assert_called_off(&dir, "the plant ended first");
    assert_nothing_left(&instance);
}

/// A controller the supervisor has to kill (hung: SIGSTOPped after its
/// plant was killed, so it can answer neither its grace nor SIGTERM)
/// leaves a dead node, and nobody else of the instance is left to clean
/// it: the supervisor removes what it left before it ends.
#[test]
fn a_hung_controller_the_supervisor_kills_leaves_nothing_behind() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let dir = scratch("fault-hung-controller");
    let running = scenario(&dir, &REALTIME, &[]).spawn().unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-controller", &instance);
    await_trace_rows(&dir, 4096);
    let plant = pids("balloon-plant", &instance);
    assert_eq!(signal_all("balloon-controller", &instance, Signal::SIGSTOP), 1);
    assert_eq!(signal_all("balloon-plant", &instance, Signal::SIGKILL), 1);
    await_dead(&plant);
    match running.wait() {
        Err(HarnessError::Summary { exit_code: 5, tail, .. }) => {
            assert!(tail.contains("after SIGTERM: SIGKILL"), "{tail}");
            assert!(tail.contains("dead node(s)"), "{tail}");
        }
        other => panic!("exit 5 without a summary expected: {other:?}"),
    }
    assert_nothing_left(&instance);
}

/// The short fault campaign (docs/campaign.md): seed 1's first 11 runs of
/// the rig's scene, every kind of fault among them, and every invariant
/// after every run. The long one is `benches/campaign.sh`.
#[test]
fn a_short_fault_campaign_of_every_kind_keeps_every_invariant() {
    let _file = common::file_turn(module_path!());
    use balloon::testing::campaign::Rig;
    let _serial = serial();
    short_campaign(Rig::Model, 1, 11, "campaign");
}

/// The same through a Modbus box (`balloon-daq`) at 51 Hz: seed 60's first
/// 8 runs hold every kind of the box rig, the box stalled, killed and
/// restarted among the others.
#[test]
fn a_short_fault_campaign_through_the_modbus_box_keeps_every_invariant() {
    let _file = common::file_turn(module_path!());
    use balloon::testing::campaign::{Kind, Rig};
    let _serial = serial();
    let reports = short_campaign(Rig::Box, 60, 8, "campaign-box");
    // The box was checked after a restart: the new box got the safe voltage.
    let restarted = reports
        .iter()
        .find(|r| {
            r.faults
                .iter()
                .any(|f| f.fault.kind == Kind::BoxRestart && f.injected_ms.is_some())
        })
        .expect("a box-restart was injected");
    assert_eq!(restarted.box_voltage_after, Some(0.0), "{restarted:?}");
}

/// Run `runs` runs of `seed` on `rig`, every kind of the rig's among them;
/// fails on any violated invariant or lost row.
fn short_campaign(
    rig: balloon::testing::campaign::Rig,
    seed: u64,
    runs: u32,
    name: &str,
) -> Vec<balloon::testing::campaign::RunReport> {
    use balloon::testing::campaign::{self, Campaign};
    let campaign = Campaign {
        seed,
        runs,
        mix: rig.kinds(),
        rig,
        scene: rig.scene().into(),
        out: scratch(name),
        only: None,
        sets: Vec::new(),
        keep: false,
    };
    let reports = campaign::run(&campaign, |r| eprintln!("{}", serde_json::to_string(r).unwrap())).unwrap();
    let table = campaign::table(&campaign, &reports);
    eprintln!("{table}");
    for kind in rig.kinds() {
        let injected = reports
            .iter()
            .flat_map(|r| &r.faults)
            .any(|f| f.fault.kind == kind && f.injected_ms.is_some());
        assert!(injected, "no {} was injected:\n{table}", kind.name());
    }
    assert!(reports.iter().all(|r| r.ok), "invariants violated:\n{table}");
    assert_eq!(reports.iter().map(|r| r.rows_lost).sum::<u64>(), 0, "{table}");
    reports
}
