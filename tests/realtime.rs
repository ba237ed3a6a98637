//! The loop at the balloon's own time scale (`realtime.time_scale = 1`), with
//! real daemons: its true steady error against lockstep at the same tick, and
//! late and missing answers injected by a stand-in controller, counted exactly
//! and recorded with the balloon's own error.
//!
//! The error every test checks is computed here, independently: λ1d(t) − λ1
//! with λ1d = λ_eq + A·sin(Ωt) from the summary's λ_eq and the scene.

mod common;

use balloon::ipc::{self, Link, Received};
use balloon::scene::WaitStrategy;
use balloon::wire::{CommandMsg, SampleMsg, ServiceNames, APPLIED_NONE, SAMPLE_END};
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

/// Realtime at time_scale 1 against lockstep at the same tick: the true
/// steady error over periods 15–20, each.
/// The watchdog's timeout is raised to 15 ms (the plan still covers it: 128
/// ticks are 16 ms at 8 kHz): this VM stalls a process for over 10 ms about
/// once in twenty such runs, and the safe voltage then going on is the
/// watchdog's job (tests/faults.rs), not a loss of tracking.
fn physical_time_against_lockstep(test: &str, sets: &[&str]) -> (f64, f64, Value) {
    let mut sets = sets.to_vec();
    sets.push("safety.command_timeout=0.015");
    let mut args: Vec<&str> = sets.iter().flat_map(|s| ["--set", *s]).collect();
    args.extend(["--mode", "realtime"]);
    let (dir, rt) = launched(test, "config/rig-realtime-g5.toml", &args);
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
    let _serial = serial();
    let (realtime, lockstep, rt) = physical_time_against_lockstep("rig-1k6", &[]);
    assert_eq!(rt["realtime"]["ticks"], 2001);
    assert!(realtime < 1.5 * lockstep, "{realtime} vs {lockstep}");
}

#[test]
fn at_8_khz_the_true_steady_error_is_within_2x_of_lockstep() {
    let _serial = serial();
    let (realtime, lockstep, rt) = physical_time_against_lockstep("rig-8k", &["run.tick=0.1", "run.substeps=2"]);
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
    let link: Link<CommandMsg, SampleMsg> = Link::open(&node, &names.command, &names.sample, true).unwrap();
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
