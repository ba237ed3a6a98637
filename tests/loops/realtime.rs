//! The loop at the balloon's own time scale (`realtime.time_scale = 1`), with
//! real daemons: its true steady error against lockstep at the same tick, and
//! late and missing answers injected by a stand-in controller, counted exactly
//! and recorded with the balloon's own error.
//!
//! The error every test checks is computed here, independently: λ1d(t) − λ1
//! with λ1d = λ_eq + A·sin(Ωt) from the summary's λ_eq and the scene.
//!
//! The rig scene claims real-time scheduling (`[realtime]` priority, CPUs,
//! locked memory): what the kernel granted each thread is read here from
//! `/proc` and `sched_getscheduler`, not from the daemons' own report, and
//! the loop is run under `stress-ng` on every CPU.

use crate::common;

use balloon::ipc::{self, ControllerLink, Received};
use balloon::scene::WaitStrategy;
use balloon::wire::{CommandMsg, ServiceNames, APPLIED_NONE, SAMPLE_END};
use common::bins::{assert_nothing_left, bin, instance, launch, summary, Csv};
use common::scratch;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// Timed runs one at a time: they must not share the two cores.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A launch that must succeed and leave nothing behind; its folder and summary.
fn launched(test: &str, scene: &str, args: &[&str]) -> (PathBuf, Value) {
    let (instance, dir, out) = launch(test, scene, args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&instance);
    let s = summary(&dir);
    (dir, s)
}

/// The largest |λ1d(t) − λ1| of the trace over `[from, to]`, after checking
/// that the trace's `error` column is that number at every tick.
fn true_error(dir: &Path, s: &Value, from: f64, to: f64) -> f64 {
    let (eq, a, omega) = (
        s["lambda_eq"].as_f64().unwrap(),
        s["amplitude"].as_f64().unwrap(),
        s["scene"]["load"]["omega"].as_f64().unwrap(),
    );
    let trace = Csv::read(&dir.join("trace.csv"));
    let (t, l, e) = (trace.column("t"), trace.column("lambda1"), trace.column("error"));
    let mut worst: f64 = 0.0;
    for i in 0..t.len() {
        let own = eq + a * (omega * t[i]).sin() - l[i];
        assert!(
            (e[i] - own).abs() < 1e-9,
            "T = {}: error {} vs λ1d − λ1 = {own}",
            t[i],
            e[i]
        );
        if t[i] >= from - 1e-9 && t[i] <= to + 1e-9 {
            worst = worst.max(own.abs());
        }
    }
    worst
}

/// `stress-ng --cpu` on every CPU while it lives.
struct CpuLoad(std::process::Child);

impl CpuLoad {
    fn start() -> Self {
        // Not skipped without it: scripts/test installs it.
        let child = Command::new("stress-ng")
            .args(["--cpu", "0", "--timeout", "300s", "--quiet"])
            .stdout(Stdio::null())
            .spawn()
            .expect("stress-ng is missing: install Debian's stress-ng (scripts/test does)");
        // Its workers are up once they use the CPUs: wait for them, not for a time.
        let workers = || {
            let children = std::fs::read_to_string(format!("/proc/{0}/task/{0}/children", child.id()));
            children.map_or(0, |c| c.split_whitespace().count())
        };
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while workers() < cpus {
            assert!(
                std::time::Instant::now() < deadline,
                "stress-ng started no workers in 30 s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        Self(child)
    }
}

impl Drop for CpuLoad {
    fn drop(&mut self) {
        let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
        let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        let _ = self.0.wait();
    }
}

/// Realtime at time_scale 1 against lockstep at the same tick: the true
/// steady error over periods 15–20, each (the realtime run under `load`
/// while it lasts, if it is given).
/// The watchdog's timeout is raised to 15 ms (the plan still covers it: 128
/// ticks are 16 ms at 8 kHz): this VM stalls a process for over 10 ms about
/// once in twenty such runs, and the safe voltage then going on is the
/// watchdog's job (tests/loops/faults.rs), not a loss of tracking.
fn physical_time_against_lockstep(test: &str, sets: &[&str], load: Option<fn() -> CpuLoad>) -> (f64, f64, Value) {
    let mut sets = sets.to_vec();
    sets.push("safety.command_timeout=0.015");
    let mut args: Vec<&str> = sets.iter().flat_map(|s| ["--set", *s]).collect();
    args.extend(["--mode", "realtime"]);
    let loaded = load.map(|start| start());
    let (dir, rt) = launched(test, "config/rig-realtime-g5.toml", &args);
    drop(loaded);
    let window = (14.0 * 50.0, 20.0 * 50.0);
    let realtime = true_error(&dir, &rt, window.0, window.1);
    assert!((realtime - rt["steady_max_error"].as_f64().unwrap()).abs() < 1e-12);
    args.truncate(args.len() - 2);
    args.extend(["--mode", "lockstep"]);
    let (dir, ls) = launched(&format!("{test}-ls"), "config/rig-realtime-g5.toml", &args);
    let lockstep = true_error(&dir, &ls, window.0, window.1);
    let r = &rt["realtime"];
    eprintln!(
        "{test}: realtime {realtime:.4e} against lockstep {lockstep:.4e} ({:.2}×); late {} missing {} of {}, \
         longest gap {} ticks, {} steady ticks not served fresh",
        realtime / lockstep,
        r["late_commands"],
        r["missing_commands"],
        r["ticks"],
        r["longest_gap_ticks"],
        rt["steady_unserved_ticks"]
    );
    (realtime, lockstep, rt)
}

#[test]
fn at_1_6_khz_the_true_steady_error_is_within_1_5x_of_lockstep() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let (realtime, lockstep, rt) = physical_time_against_lockstep("rig-1k6", &[], None);
    assert_eq!(rt["realtime"]["ticks"], 2001);
    assert!(realtime < 1.5 * lockstep, "{realtime} vs {lockstep}");
}

/// The rig scene's scheduling keys (FIFO 80, the loops on CPUs of their
/// own, memory locked) hold the loop to lockstep's error while `stress-ng`
/// keeps every CPU busy at the normal scheduler. Late and missing answers
/// are bounded loosely here (5 % of the ticks; without the keys this VM
/// lost about 10 %): their figures belong to benches/loop.sh.
#[test]
fn under_stress_on_every_cpu_the_rig_keys_keep_the_1_6_khz_loop_at_lockstep_error() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let (realtime, lockstep, rt) = physical_time_against_lockstep("rig-1k6-stress", &[], Some(CpuLoad::start));
    let r = &rt["realtime"];
    assert_eq!(r["ticks"], 2001);
    let lost = r["late_commands"].as_u64().unwrap() + r["missing_commands"].as_u64().unwrap();
    assert!(lost <= 100, "{lost} late or missing answers of 2001");
    assert!(realtime < 1.5 * lockstep, "{realtime} vs {lockstep}");
    assert_eq!(rt["scheduling"]["policy"], "fifo");
}

#[test]
fn at_8_khz_the_true_steady_error_is_within_2x_of_lockstep() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let (realtime, lockstep, rt) = physical_time_against_lockstep("rig-8k", &["run.tick=0.1", "run.substeps=2"], None);
    assert_eq!(rt["realtime"]["ticks"], 10001);
    assert!(realtime < 2.0 * lockstep, "{realtime} vs {lockstep}");
}

/// How the stand-in controller answers sample `n`: at once, 30 ms later
/// (after the 20 ms deadline, before the next tick at 40 ms), or never.
fn script(n: u64) -> Option<Duration> {
    match n % 10 {
        3 => Some(Duration::from_millis(30)),
        7 => None,
        _ => Some(Duration::ZERO),
    }
}

/// The stand-in's voltage for sample `n`: each command tells which it was.
fn voltage(n: u64) -> f64 {
    0.1 + 1e-4 * n as f64
}

#[test]
fn injected_late_and_missing_answers_are_counted_exactly_and_recorded_truly() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    // PD at G = 5 on 40 ms ticks (tick 0.5, time_scale 65.8): 101 ticks in 4 s.
    let instance = instance("injected");
    let dir = scratch("rt-injected");
    let period = 0.04;
    let time_scale = format!("realtime.time_scale={}", period / (0.5 * 1.2152872405e-3));
    let mut plant = Command::new(bin("balloon-plant"))
        .args([
            "--scene",
            "config/fig3-pd-g5.toml",
            "--mode",
            "realtime",
            "--instance",
            &instance,
        ])
        .args(["--out", dir.to_str().unwrap()])
        .args([
            "--set",
            "run.tick=0.5",
            "--set",
            "run.duration=50",
            "--set",
            "metrics.steady_periods=[1, 1]",
        ])
        .args([
            "--set",
            &time_scale,
            "--set",
            "realtime.wait=block",
            "--set",
            "safety.command_timeout=1",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let node = ipc::node("test-standin-controller").unwrap();
    let names = ServiceNames::new(&instance);
    let link = ControllerLink::open_controller(&node, &names, true).unwrap();
    let mut applied_seqs = Vec::new();
    loop {
        let msg = match link.recv(&node, WaitStrategy::Block, Duration::from_secs(10)).unwrap() {
            Received::Message(msg) => msg,
            other => panic!("the plant went silent: {other:?}"),
        };
        if msg.flags & SAMPLE_END != 0 {
            break;
        }
        applied_seqs.push((msg.seq, msg.applied_seq));
        if let Some(delay) = script(msg.seq) {
            std::thread::sleep(delay);
            let terms = balloon::control::ControlTerms {
                voltage: voltage(msg.seq),
                safe: false,
                ..balloon::control::ControlTerms::safe(0.0)
            };
            link.send(CommandMsg::from_terms(msg.seq, msg.t, &terms)).unwrap();
        }
    }
    let status = plant.wait().unwrap();
    assert!(status.success());
    drop(link);
    drop(node);
    assert_nothing_left(&instance);

    let s = summary(&dir);
    let r = &s["realtime"];
    let count = |k: &str| r[k].as_u64().unwrap();
    // Ticks 0..=100: n % 10 = 3 late (10 of them), = 7 missing (10).
    assert_eq!(
        (
            count("on_time_commands"),
            count("late_commands"),
            count("missing_commands")
        ),
        (81, 10, 10),
        "{r}"
    );
    // A late answer is too old to apply once the next sample's answer is in:
    // both kinds of tick hold the command before.
    assert_eq!(s["served"]["held"], 20);
    assert_eq!(s["served"]["fresh"], 81);
    // Each sample reports the command applied over the tick before it.
    for &(n, applied) in &applied_seqs {
        let expected = match n {
            0 => APPLIED_NONE,
            n if n % 10 == 4 || n % 10 == 8 => n - 2,
            n => n - 1,
        };
        assert_eq!(applied, expected, "sample {n}");
    }
    assert_eq!(applied_seqs.len(), 101);
    // At the held ticks the trace holds the voltage before and the balloon's
    // own error (checked at every tick by true_error).
    let trace = Csv::read(&dir.join("trace.csv"));
    let v = trace.column("voltage");
    for n in 1..=100u64 {
        let source = if script(n).is_some_and(|d| d.is_zero()) {
            n
        } else {
            n - 1
        };
        assert!(
            (v[n as usize] - voltage(source)).abs() < 1e-12,
            "tick {n}: {}",
            v[n as usize]
        );
    }
    true_error(&dir, &s, 0.0, 50.0);
    assert_eq!(s["steady_unserved_ticks"], 20);
}

/// One thread of a process as the kernel has it: its name, its policy and
/// real-time priority (from `/proc/PID/task/TID/stat`, checked against
/// `sched_getscheduler` and `sched_getparam`) and the CPUs it may run on.
#[derive(Debug)]
struct Task {
    tid: i32,
    name: String,
    policy: i32,
    priority: i32,
    cpus: String,
}

fn tasks(pid: i32) -> Vec<Task> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let dir = entry.unwrap().path();
        let tid: i32 = dir.file_name().unwrap().to_str().unwrap().parse().unwrap();
        let Ok(stat) = std::fs::read_to_string(dir.join("stat")) else {
            continue; // the thread ended meanwhile
        };
        let (head, rest) = stat.rsplit_once(") ").unwrap();
        let name = head.split_once(" (").unwrap().1.to_string();
        // Fields from the 3rd (state) on: rt_priority is the 40th, policy the 41st.
        let fields: Vec<&str> = rest.split_whitespace().collect();
        let (priority, policy): (i32, i32) = (fields[37].parse().unwrap(), fields[38].parse().unwrap());
        // SAFETY: a query of a thread id; -1 if it ended meanwhile. The
        // policy carries SCHED_RESET_ON_FORK where it was set with it.
        let asked = unsafe { libc::sched_getscheduler(tid) } & !libc::SCHED_RESET_ON_FORK;
        let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
        // SAFETY: `param` is a valid out-parameter.
        let got = unsafe { libc::sched_getparam(tid, &mut param) };
        if asked >= 0 && got == 0 {
            assert_eq!((asked, param.sched_priority), (policy, priority), "thread {name}");
        }
        let status = std::fs::read_to_string(dir.join("status")).unwrap_or_default();
        let cpus = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap_or_default()
            .trim()
            .to_string();
        found.push(Task {
            tid,
            name,
            policy,
            priority,
            cpus,
        });
    }
    found
}

/// A kB figure of `/proc/PID/status`.
fn status_kb(pid: i32, key: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find_map(|l| l.strip_prefix(key)).unwrap();
    line.trim().trim_end_matches("kB").trim().parse().unwrap()
}

/// While the rig loop runs with both loops on one CPU, each daemon's loop
/// thread is at SCHED_FIFO 80 on that CPU, and every other thread (the
/// telemetry, the trace and MCAP writers, the checkpoint writer) at the
/// normal scheduler on the other CPUs; both daemons' memory is locked. The
/// daemons' own report agrees, and neither loop had a major page fault.
#[test]
fn the_loop_threads_get_what_the_scene_asks_and_the_other_threads_do_not() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let allowed: Vec<usize> = {
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let list = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .unwrap();
        parse_cpu_list(list.trim())
    };
    let cpu = *allowed.last().unwrap();
    let rest: Vec<usize> = allowed.iter().copied().filter(|&c| c != cpu).collect();
    let helpers_on = if rest.is_empty() { allowed.clone() } else { rest };
    let instance = instance("granted");
    let dir = scratch("rt-granted");
    let pinned = format!("realtime.plant_cpus=[{cpu}]");
    let pinned_too = format!("realtime.controller_cpus=[{cpu}]");
    let mut launch = common::bins::spawn_launch(
        &instance,
        &dir,
        &[
            "--scene",
            "config/rig-realtime-g5.toml",
            "--set",
            &pinned,
            "--set",
            &pinned_too,
            "--set",
            "run.duration=3000",
            "--set",
            "ipc.telemetry=true",
        ],
    );
    // The loops run once the trace grows (it is handed to its writer every
    // 0.1 s of the run).
    let trace = dir.join("trace.csv");
    let started = std::time::Instant::now();
    while std::fs::read_to_string(&trace).map_or(0, |t| t.lines().count()) < 100 {
        assert!(started.elapsed() < Duration::from_secs(60), "the loop did not start");
        assert!(
            launch.try_wait().unwrap().is_none(),
            "the launch ended before its loop ran"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    for program in ["balloon-plant", "balloon-controller"] {
        let pid = *common::bins::pids(program, &instance).first().expect(program);
        let threads = tasks(pid);
        eprintln!("{program}: {threads:?}");
        let main = threads.iter().find(|t| t.tid == pid).unwrap();
        assert_eq!(
            (main.policy, main.priority),
            (libc::SCHED_FIFO, 80),
            "{program}'s loop thread"
        );
        assert_eq!(parse_cpu_list(&main.cpus), [cpu], "{program}'s loop thread");
        let others: Vec<&Task> = threads.iter().filter(|t| t.tid != pid).collect();
        assert!(!others.is_empty(), "{program} has no other thread");
        for t in others {
            assert_eq!(
                (t.policy, t.priority),
                (libc::SCHED_OTHER, 0),
                "{program}: thread {}",
                t.name
            );
            assert_eq!(parse_cpu_list(&t.cpus), helpers_on, "{program}: {t:?}");
        }
        assert!(status_kb(pid, "VmLck:") > 1024, "{program} locked no memory");
    }
    let status = launch.wait().unwrap();
    assert!(status.success(), "{status}");
    assert_nothing_left(&instance);
    let s = summary(&dir);
    let controller = &s["daemons"]["controller"]["scheduling"];
    for granted in [&s["scheduling"], controller] {
        assert_eq!(granted["policy"], "fifo", "{granted}");
        assert_eq!(granted["priority"], 80, "{granted}");
        assert_eq!(granted["cpus"], cpu.to_string(), "{granted}");
        assert!(granted["locked_bytes"].as_u64().unwrap() > 1 << 20, "{granted}");
        assert_eq!(granted["major_faults"], 0, "{granted}");
    }
}

/// `0-2,5` as Linux writes CPU lists (`Cpus_allowed_list`).
fn parse_cpu_list(list: &str) -> Vec<usize> {
    balloon::scheduling::machine::parse_cpu_list(list).unwrap_or_else(|| panic!("not a CPU list: {list}"))
}

/// What the machine refuses is exit 2 before any loop starts, with the key
/// and the way to allow it: real-time priority and locked memory for a
/// user without the limits (`nobody`: RLIMIT_RTPRIO 0, 8 MiB of
/// RLIMIT_MEMLOCK, no capabilities), a CPU the machine does not have for
/// anyone. The launch, the plant and the controller each refuse alike.
#[test]
fn a_request_the_machine_refuses_is_exit_2_with_the_way_to_allow_it() {
    let _file = common::file_turn(module_path!());
    // Not skipped without it: scripts/test installs it (util-linux).
    assert!(
        Command::new("runuser").arg("--help").output().is_ok(),
        "runuser is missing: install Debian's util-linux (scripts/test does)"
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = root.join("config/rig-realtime-g5.toml");
    let out = std::env::temp_dir().join(format!("balloon-refused-{}", std::process::id()));
    let as_nobody = |program: &str, sets: &[&str], extra: &[&str]| {
        let mut command = Command::new("runuser");
        command.args(["-u", "nobody", "--"]).arg(bin(program));
        command.args(extra).arg("--scene").arg(&scene);
        for set in sets {
            command.args(["--set", set]);
        }
        command.current_dir("/").output().unwrap()
    };
    let normal = ["realtime.priority=0", "realtime.lock_memory=false"];
    let cases: [(&[&str], &[&str]); 2] = [
        (
            &["realtime.lock_memory=false"],
            &["realtime.priority = 80", "rtprio 80", "cap_sys_nice"],
        ),
        (
            &["realtime.priority=0"],
            &["realtime.lock_memory = true", "memlock", "cap_ipc_lock"],
        ),
    ];
    let out_arg = out.to_str().unwrap();
    for (sets, said) in cases {
        let launch_args = ["launch", "--out", out_arg, "--instance", "balloon-test-refused"];
        for (program, extra) in [
            ("balloon", &launch_args[..]),
            ("balloon-plant", &["--check"][..]),
            ("balloon-controller", &["--instance", "balloon-test-refused"][..]),
        ] {
            let run = as_nobody(program, sets, extra);
            let err = String::from_utf8_lossy(&run.stderr);
            assert_eq!(run.status.code(), Some(2), "{program} {sets:?}: {err}");
            let last = err.lines().last().unwrap_or_default();
            for words in said {
                assert!(last.contains(words), "{program} {sets:?}: no `{words}` in {last}");
            }
        }
    }
    assert!(!out.exists(), "a refused launch wrote {}", out.display());
    // The same user at the normal scheduler, unlocked: the check passes.
    let fine = as_nobody("balloon-plant", &normal, &["--check"]);
    assert!(fine.status.success(), "{}", String::from_utf8_lossy(&fine.stderr));
    // A CPU nobody has.
    let missing = run_plant_check(root, "realtime.controller_cpus=[1023]");
    let err = String::from_utf8_lossy(&missing.stderr);
    assert_eq!(missing.status.code(), Some(2), "{err}");
    assert!(
        err.contains("realtime.controller_cpus = [1023]: CPU 1023 is not one this process may run on"),
        "{err}"
    );
}

fn run_plant_check(root: &Path, set: &str) -> std::process::Output {
    Command::new(bin("balloon-plant"))
        .args(["--check", "--scene"])
        .arg(root.join("config/rig-realtime-g5.toml"))
        .args(["--set", set])
        .output()
        .unwrap()
}
