//! A scene's `[expect]`: each key met and missed in `balloon simulate` and
//! `balloon launch` (the exit code, `summary.json`'s `expectations`, the
//! printed line), bounds out of range refused, a run that fails otherwise
//! keeping its code with nothing evaluated, a killed controller with
//! `max_faults = 0` exiting 6 with the fault counted, and the `--junit`
//! report read by junitparser with a failure per missed bound.

use crate::common;

use balloon::testing::{HarnessError, Run, Scenario};
use common::bins::{await_start, pids, run, signal_all, summary};
use common::scratch;
use nix::sys::signal::Signal;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::time::Duration;

/// ILC-PD at G = 5 with Table 1's gains, at tick 0.05 (20 periods in 20 000
/// ticks: a second in this process).
const ILC: [&str; 8] = [
    "--set",
    "control.kind=ilc-pd",
    "--set",
    "control.kp=2",
    "--set",
    "control.kd=8",
    "--set",
    "run.tick=0.05",
];

fn simulate(test: &str, sets: &[String]) -> (PathBuf, Output) {
    let dir = scratch(&format!("expect-{test}"));
    let mut args = vec!["simulate", "--out", dir.to_str().unwrap()];
    args.extend(ILC);
    for s in sets {
        args.extend(["--set", s]);
    }
    let out = run("balloon", &args);
    (dir, out)
}

/// The expectation of `key` in `summary.json`.
fn expectation<'a>(s: &'a Value, key: &str) -> &'a Value {
    s["expectations"]
        .as_array()
        .unwrap_or_else(|| panic!("no expectations in {s}"))
        .iter()
        .find(|e| e["key"] == key)
        .unwrap_or_else(|| panic!("no expectation {key}"))
}

/// What the run measured for each key, from summary.json's own fields.
fn measured(s: &Value, key: &str) -> f64 {
    match key {
        "steady_max_error_pct" | "steady_max_error" | "voltage_max" | "wall_seconds" => s[key].as_f64().unwrap(),
        other => panic!("{other}"),
    }
}

#[test]
fn each_bound_met_and_missed_in_simulate_sets_the_exit_code_the_summary_and_the_line() {
    let _file = common::file_turn(module_path!());
    let (dir, out) = simulate("none", &[]);
    assert_eq!(out.status.code(), Some(0));
    let plain = summary(&dir);
    assert!(plain.get("expectations").is_none(), "no [expect], no expectations");
    // Bounds half and one and a half times what the run measures.
    for (key, field) in [
        ("steady_max_error_pct", "steady_max_error_pct"),
        ("steady_max_error", "steady_max_error"),
        ("max_voltage", "voltage_max"),
    ] {
        let value = measured(&plain, field);
        assert!(value > 0.0, "{field} = {value}");
        for (factor, met) in [(1.5, true), (0.5, false)] {
            let bound = factor * value;
            let (dir, out) = simulate(&format!("{key}-{met}"), &[format!("expect.{key}={bound}")]);
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert_eq!(
                out.status.code(),
                Some(if met { 0 } else { 6 }),
                "{key} ≤ {bound}: {stdout}"
            );
            let s = summary(&dir);
            assert_eq!(s["exit_code"], if met { 0 } else { 6 });
            let e = expectation(&s, key);
            assert_eq!(e["bound"].as_f64(), Some(bound), "{e}");
            // What the expectation measured is the run's own figure, bit for bit
            // (the run is deterministic: the same as the run without [expect]).
            assert_eq!(e["measured"].as_f64(), Some(value), "{e}");
            assert_eq!(e["met"], met, "{e}");
            let verdict = if met { "met" } else { "MISSED" };
            assert!(
                stdout
                    .lines()
                    .any(|l| l.contains(&format!("expect {key}:")) && l.ends_with(verdict)),
                "{stdout}"
            );
        }
    }
    // λ1's range: the run's own, widened and narrowed.
    let (lo, hi) = (
        plain["lambda1_min"].as_f64().unwrap(),
        plain["lambda1_max"].as_f64().unwrap(),
    );
    for (range, met) in [([lo - 0.01, hi + 0.01], true), ([lo + 0.01, hi + 0.01], false)] {
        let set = format!("expect.lambda1_range=[{}, {}]", range[0], range[1]);
        let (dir, out) = simulate(&format!("range-{met}"), &[set]);
        assert_eq!(out.status.code(), Some(if met { 0 } else { 6 }));
        let e = expectation(&summary(&dir), "lambda1_range").clone();
        assert_eq!(e["measured"], serde_json::json!([lo, hi]));
        assert_eq!(e["met"], met);
    }
    // Wall time: no run takes 0 s, and none of these takes an hour.
    for (bound, met) in [(3600.0, true), (0.0, false)] {
        let (dir, out) = simulate(&format!("wall-{met}"), &[format!("expect.max_wall_seconds={bound}")]);
        assert_eq!(out.status.code(), Some(if met { 0 } else { 6 }));
        let s = summary(&dir);
        let e = expectation(&s, "max_wall_seconds");
        assert_eq!(e["measured"], s["wall_seconds"]);
        assert_eq!(e["met"], met);
    }
    // A run in this process has no faults and no restarts; it measures no
    // late commands, and a bound it cannot show it kept is not met.
    let (dir, out) = simulate(
        "counts",
        &["expect.max_faults=0".into(), "expect.max_restarts=0".into()],
    );
    assert_eq!(out.status.code(), Some(0));
    let s = summary(&dir);
    assert_eq!(expectation(&s, "max_faults")["measured"], 0.0);
    assert_eq!(expectation(&s, "max_restarts")["met"], true);
    let (dir, out) = simulate("late", &["expect.max_late_fraction=1".into()]);
    assert_eq!(out.status.code(), Some(6));
    let e = expectation(&summary(&dir), "max_late_fraction").clone();
    assert_eq!(
        (e["measured"].clone(), e["met"].clone()),
        (Value::Null, Value::Bool(false))
    );
}

#[test]
fn bounds_out_of_range_are_refused_with_exit_2_naming_the_key() {
    let _file = common::file_turn(module_path!());
    for (set, key) in [
        ("expect.steady_max_error_pct=-1", "expect.steady_max_error_pct"),
        ("expect.max_late_fraction=1.5", "expect.max_late_fraction"),
        ("expect.lambda1_range=[2.0, 1.0]", "expect.lambda1_range"),
        ("expect.max_missing=-3", "expect.max_missing"),
        ("expect.no_such_bound=1", "no_such_bound"),
    ] {
        let (dir, out) = simulate("bad", &[set.into()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{set}: {err}");
        assert!(
            err.trim_end().lines().last().unwrap_or("").contains(key),
            "{set}: {err}"
        );
        assert!(!dir.join("summary.json").exists(), "{set}: nothing is written");
    }
}

#[test]
fn a_run_that_fails_otherwise_keeps_its_code_and_evaluates_nothing() {
    let _file = common::file_turn(module_path!());
    // Thrown at the Gent limit with a large rate and a coarse tick: RK4
    // overshoots and the run stops diverged (exit 3, as tests/suite/cli.rs).
    let dir = scratch("expect-diverged");
    let out = run(
        "balloon",
        &[
            "simulate",
            "--out",
            dir.to_str().unwrap(),
            "--set",
            "initial.lambda1=7.0",
            "--set",
            "initial.lambda1_dot=3",
            "--set",
            "run.tick=0.15",
            "--set",
            "expect.max_wall_seconds=3600",
            "--junit",
            dir.join("report.xml").to_str().unwrap(),
        ],
    );
    assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    assert_eq!(expectation(&s, "max_wall_seconds")["met"], Value::Null);
    let report = read_junit(&dir.join("report.xml"));
    let suite = &report["suites"][0];
    // The run's own case is an error; the bound, not evaluated, is one too.
    assert_eq!(suite["errors"], 2, "{suite}");
    assert_eq!(suite["failures"], 0, "{suite}");
}

#[test]
fn a_plot_that_cannot_be_drawn_is_exit_4_and_keeps_the_verdict() {
    let _file = common::file_turn(module_path!());
    // The run finishes and is judged; its plot then meets a folder where
    // its file should go.
    let dir = scratch("expect-plot-blocked");
    std::fs::create_dir_all(dir.join("response.png")).unwrap();
    let out = run(
        "balloon",
        &[
            "simulate",
            "--out",
            dir.to_str().unwrap(),
            "--set",
            "expect.max_wall_seconds=3600",
            "--set",
            "expect.max_voltage=0",
            "--junit",
            dir.join("report.xml").to_str().unwrap(),
        ],
    );
    assert_eq!(out.status.code(), Some(4), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    assert_eq!(expectation(&s, "max_wall_seconds")["met"], true);
    assert_eq!(expectation(&s, "max_voltage")["met"], false);
    let report = read_junit(&dir.join("report.xml"));
    let got = cases(&report);
    assert_eq!(
        (got[0].1.as_str(), got[1].1.as_str(), got[2].1.as_str()),
        ("error", "failure", "passed"),
        "{got:?}"
    );
    assert!(got[0].2.starts_with("exit 4: cannot draw the plots"), "{got:?}");
}

/// `balloon launch` of fig4's ILC-PD scene (tick 0.05, lockstep unless
/// `mode` says) with `sets`, and `--junit` into its folder, through
/// `balloon::testing`.
fn scenario(test: &str, mode: &str, sets: &[&str]) -> Scenario {
    let dir = scratch(&format!("expect-launch-{test}"));
    let junit = dir.join("report.xml");
    Scenario::new("config/fig4-ilc-g5.toml")
        .out(&dir)
        .args(["--mode", mode])
        .arg("--junit")
        .arg(junit)
        .set("run.tick=0.05")
        .sets(sets.iter().copied())
}

fn launch(test: &str, mode: &str, sets: &[&str]) -> Run {
    scenario(test, mode, sets).launch().unwrap()
}

/// Start `scenario`, SIGKILL its controller 1.2 s in, and wait for the end.
fn kill_controller_of(scenario: Scenario) -> Run {
    let running = scenario.spawn().unwrap();
    await_start("balloon-controller", running.instance());
    std::thread::sleep(Duration::from_millis(1200));
    assert_eq!(signal_all("balloon-controller", running.instance(), Signal::SIGKILL), 1);
    running.wait().unwrap()
}

fn read_junit(path: &Path) -> Value {
    let out = common::python()
        .arg("tests/junit_read.py")
        .arg(path)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("python runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_launch_reports_its_bounds_in_the_summary_the_table_and_a_junit_report() {
    let _file = common::file_turn(module_path!());
    let run = launch("none", "lockstep", &[]);
    assert_eq!(run.exit_code, 0, "{}", run.stderr);
    let pct = run.summary.steady_max_error_pct.unwrap();
    let run = launch(
        "missed",
        "lockstep",
        &[
            &format!("expect.steady_max_error_pct={}", 2.0 * pct),
            &format!("expect.steady_max_error={}", 0.5 * pct / 100.0 * 0.05),
            "expect.max_faults=0",
            "expect.max_restarts=0",
            // A lockstep run has no deadlines: not measured, not met.
            "expect.max_missing=0",
        ],
    );
    let (dir, stdout) = (&run.dir, &run.stdout);
    assert_eq!(run.exit_code, 6, "{stdout}");
    let s = summary(dir);
    let met: Vec<(String, Value)> = s["expectations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["key"].as_str().unwrap().to_string(), e["met"].clone()))
        .collect();
    let expected = [
        ("steady_max_error_pct", true),
        ("steady_max_error", false),
        ("max_missing", false),
        ("max_faults", true),
        ("max_restarts", true),
    ];
    for (key, ok) in expected {
        assert!(met.contains(&(key.to_string(), Value::Bool(ok))), "{key}: {met:?}");
        let verdict = if ok { "met" } else { "MISSED" };
        assert!(
            stdout
                .lines()
                .any(|l| l.contains(&format!("expect {key}:")) && l.ends_with(verdict)),
            "{key}: {stdout}"
        );
    }
    let report = read_junit(&dir.join("report.xml"));
    let suite = &report["suites"][0];
    assert_eq!(suite["name"], "fig4-ilc-g5");
    // A case per bound and the run's own; a failure per missed bound.
    assert_eq!(suite["tests"], 6, "{suite}");
    assert_eq!(suite["failures"], 2, "{suite}");
    assert_eq!(suite["errors"], 0, "{suite}");
    let failed: Vec<&str> = suite["cases"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["result"] == "failure")
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(failed, ["steady_max_error", "max_missing"]);
    let message = suite["cases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "steady_max_error")
        .unwrap()["message"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(message.contains("expected ≤"), "{message}");
}

#[test]
fn a_killed_controller_with_max_faults_0_exits_6_with_the_fault_counted() {
    let _file = common::file_turn(module_path!());
    let scenario = scenario(
        "killed",
        "realtime",
        &[
            "realtime.time_scale=8.23",
            "supervise.restart=never",
            "run.duration=300",
            "metrics.steady_periods=[1, 6]",
            "expect.max_faults=0",
            "expect.max_restarts=0",
        ],
    );
    let run = kill_controller_of(scenario);
    let (dir, junit) = (&run.dir, run.dir.join("report.xml"));
    assert_eq!(run.exit_code, 6, "a dead controller never passes");
    let s = summary(dir);
    let e = expectation(&s, "max_faults");
    assert_eq!(e["met"], false, "{e}");
    let faults = s["faults"].as_array().unwrap().len() as f64;
    assert!(faults >= 1.0);
    assert_eq!(e["measured"].as_f64(), Some(faults), "{e}");
    // A controller the supervisor did not restart is a fault, not a restart.
    let e = expectation(&s, "max_restarts");
    assert_eq!(
        (e["measured"].as_f64(), &e["met"]),
        (Some(0.0), &Value::Bool(true)),
        "{e}"
    );
    assert_eq!(s["daemons"]["restarts"], 0);
    let report = read_junit(&junit);
    let suite = &report["suites"][0];
    assert_eq!(suite["failures"], 1, "{suite}");
    // The run's own case is an error although the exit code is 6: the loop
    // failed, and the report says how.
    assert_eq!(suite["errors"], 1, "{suite}");
    let run_case = &cases(&report)[0];
    assert_eq!(
        (run_case.0.as_str(), run_case.1.as_str()),
        ("run", "error"),
        "{run_case:?}"
    );
    assert!(run_case.2.starts_with("exit 6: balloon-controller"), "{run_case:?}");
    assert!(run_case.2.contains("not restarted"), "{run_case:?}");
    // The daemons' last lines: the plant's warning of the outage among them.
    let log = suite["system_err"].as_str().unwrap();
    assert!(log.contains("[balloon-plant]"), "{log}");
    // The harness kept the launch's log, in plain text.
    assert!(run.stderr.contains("[balloon-plant]"), "{}", run.stderr);
    assert!(!run.stderr.contains('\u{1b}'), "colour codes in {}", run.stderr);
}

/// The realtime figures of `s`: the late commands over the ticks, and the
/// ticks no command answered.
fn realtime_figures(s: &Value) -> (f64, f64) {
    let r = &s["realtime"];
    let ticks = r["ticks"].as_f64().unwrap();
    (
        r["late_commands"].as_f64().unwrap() / ticks,
        r["missing_commands"].as_f64().unwrap(),
    )
}

#[test]
fn a_realtime_launch_measures_its_deadlines_range_voltage_and_wall_time_met_and_missed() {
    let _file = common::file_turn(module_path!());
    let base = [
        "realtime.time_scale=8.23",
        "run.duration=100",
        "metrics.steady_periods=[1, 2]",
    ];
    let met = [
        "expect.max_late_fraction=1",
        "expect.max_missing=1000000",
        "expect.lambda1_range=[1.0, 3.0]",
        "expect.max_voltage=10",
        "expect.max_wall_seconds=600",
    ];
    let mut sets = base.to_vec();
    sets.extend(met);
    let run = launch("realtime-met", "realtime", &sets);
    assert_eq!(run.exit_code, 0, "{}", run.stdout);
    let s = summary(&run.dir);
    let (late, missing) = realtime_figures(&s);
    for (key, measured) in [
        ("max_late_fraction", serde_json::json!(late)),
        ("max_missing", serde_json::json!(missing)),
        ("lambda1_range", serde_json::json!([s["lambda1_min"], s["lambda1_max"]])),
        ("max_voltage", s["voltage_max"].clone()),
        ("max_wall_seconds", s["wall_seconds"].clone()),
    ] {
        let e = expectation(&s, key);
        assert_eq!(e["measured"], measured, "{key}: {e}");
        assert_eq!(e["met"], true, "{key}: {e}");
    }
    // The same run with each bound too tight: exit 6, that bound missed.
    for tight in [
        "expect.lambda1_range=[1.0, 1.5]",
        "expect.max_voltage=0",
        "expect.max_wall_seconds=0",
    ] {
        let mut sets = base.to_vec();
        sets.push(tight);
        let run = launch("realtime-missed", "realtime", &sets);
        assert_eq!(run.exit_code, 6, "{tight}");
        let key = tight.trim_start_matches("expect.").split('=').next().unwrap();
        assert_eq!(expectation(&summary(&run.dir), key)["met"], false, "{tight}");
    }
    // A loop ticking faster than a round trip (a 6 µs tick; a blocking
    // round trip takes 10–50 µs here): commands come late or not at all, so
    // both deadline bounds at 0 are missed (measured over 6 runs: 14–199
    // late, 526–1906 missing of 2001), at the run's own figures.
    let run = launch(
        "realtime-overrun",
        "realtime",
        &[
            "realtime.time_scale=0.1",
            "run.duration=100",
            "metrics.steady_periods=[1, 2]",
            "expect.max_late_fraction=0",
            "expect.max_missing=0",
        ],
    );
    assert_eq!(run.exit_code, 6, "{}", run.stdout);
    let s = summary(&run.dir);
    let (late, missing) = realtime_figures(&s);
    assert!(late > 0.0 && missing > 0.0, "{}", s["realtime"]);
    for (key, measured) in [("max_late_fraction", late), ("max_missing", missing)] {
        let e = expectation(&s, key);
        assert_eq!(
            (e["measured"].as_f64(), &e["met"]),
            (Some(measured), &Value::Bool(false)),
            "{key}: {e}"
        );
    }
}

#[test]
fn a_restarted_controller_misses_max_restarts_0() {
    let _file = common::file_turn(module_path!());
    let scenario = scenario(
        "restarted",
        "realtime",
        &[
            "realtime.time_scale=8.23",
            "run.duration=300",
            "metrics.steady_periods=[1, 6]",
            "expect.max_restarts=0",
        ],
    );
    let run = kill_controller_of(scenario);
    assert_eq!(run.exit_code, 6, "{:?}", run.summary.error);
    let e = run
        .summary
        .expectations
        .as_ref()
        .unwrap()
        .iter()
        .find(|e| e.key == "max_restarts")
        .unwrap();
    assert_eq!(e.met, Some(false), "{e:?}");
    assert_eq!(
        e.observed,
        Some(balloon::output::expectations::Value::One(1.0)),
        "{e:?}"
    );
    assert_eq!(run.summary.daemons.as_ref().map(|d| d.restarts), Some(1));
    // The supervisor's own lines are in the report's log, with the daemons'.
    let report = read_junit(&run.dir.join("report.xml"));
    let log = report["suites"][0]["system_err"].as_str().unwrap();
    assert!(log.contains(": restarting in"), "{log}");
    assert!(log.contains("[balloon-controller]"), "{log}");
    // The assertion users call says which bound and by how much.
    let message = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run.assert_expectations())).unwrap_err();
    let message = message.downcast_ref::<String>().unwrap();
    assert!(message.contains("max_restarts: 1, expected ≤ 0: MISSED"), "{message}");
}

/// The cases of a report's only suite: (name, result, message).
fn cases(report: &Value) -> Vec<(String, String, String)> {
    report["suites"][0]["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let text = |k: &str| c[k].as_str().unwrap_or_default().to_string();
            (text("name"), text("result"), text("message"))
        })
        .collect()
}

#[test]
fn a_run_that_ends_without_a_summary_still_writes_its_report_with_nothing_evaluated() {
    let _file = common::file_turn(module_path!());
    // simulate into a folder it cannot create: exit 4 before any summary.
    let dir = scratch("expect-no-summary");
    std::fs::create_dir_all(&dir).unwrap();
    let junit = dir.join("simulate.xml");
    let blocked = dir.join("a-file");
    std::fs::write(&blocked, "").unwrap();
    let out = run(
        "balloon",
        &[
            "simulate",
            "--out",
            blocked.join("out").to_str().unwrap(),
            "--set",
            "expect.max_wall_seconds=3600",
            "--set",
            "expect.lambda1_range=[1, 3]",
            "--junit",
            junit.to_str().unwrap(),
        ],
    );
    assert_eq!(out.status.code(), Some(4), "{}", String::from_utf8_lossy(&out.stderr));
    let report = read_junit(&junit);
    assert_eq!(report["suites"][0]["errors"], 3, "{report}");
    let got = cases(&report);
    let names: Vec<&str> = got.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(names, ["run", "lambda1_range", "max_wall_seconds"]);
    assert!(got.iter().all(|c| c.1 == "error"), "{got:?}");
    assert!(got[0].2.starts_with("exit 4: cannot write"), "{got:?}");
    assert!(got[1].2.contains("not evaluated"), "{got:?}");
    // A refused scene: its one case says why, in the words stderr gave.
    for command in ["simulate", "launch"] {
        let junit = dir.join(format!("refused-{command}.xml"));
        let out = run(
            "balloon",
            &[
                command,
                "--out",
                dir.join(format!("refused-{command}")).to_str().unwrap(),
                "--set",
                "expect.max_late_fraction=1.5",
                "--junit",
                junit.to_str().unwrap(),
            ],
        );
        assert_eq!(out.status.code(), Some(2), "{command}");
        let report = read_junit(&junit);
        let got = cases(&report);
        assert_eq!(got.len(), 1, "{command}: {got:?}");
        assert_eq!((got[0].0.as_str(), got[0].1.as_str()), ("run", "error"), "{command}");
        assert!(got[0].2.starts_with("exit 2: "), "{command}: {got:?}");
        assert!(got[0].2.contains("expect.max_late_fraction"), "{command}: {got:?}");
        assert!(got[0].2.contains("1.5"), "{command}: {got:?}");
    }
    // A plant killed mid-launch leaves no summary: the report says so.
    let running = scenario(
        "plant-killed",
        "realtime",
        &["realtime.time_scale=8.23", "expect.max_faults=0"],
    )
    .spawn()
    .unwrap();
    await_start("balloon-plant", running.instance());
    std::thread::sleep(Duration::from_millis(1000));
    assert_eq!(signal_all("balloon-plant", running.instance(), Signal::SIGKILL), 1);
    let dir = running.dir().to_path_buf();
    assert!(running.wait().is_err(), "no summary to read");
    let report = read_junit(&dir.join("report.xml"));
    let got = cases(&report);
    assert_eq!(got.len(), 2, "{got:?}");
    assert_eq!((got[0].0.as_str(), got[0].1.as_str()), ("run", "error"));
    assert!(got[0].2.starts_with("exit 5: the plant left no summary"), "{got:?}");
    assert_eq!((got[1].0.as_str(), got[1].1.as_str()), ("max_faults", "error"));
    let log = report["suites"][0]["system_err"].as_str().unwrap();
    assert!(log.contains("[balloon-controller]"), "{log}");
}

#[test]
fn a_launch_past_its_timeout_is_stopped_with_its_daemons_and_says_where_it_was() {
    let _file = common::file_turn(module_path!());
    // A hung plant (SIGSTOP: the SIGTERM it is sent waits) must not outlive
    // the harness's timeout; a 12 s run, stopped at 3 s.
    let running = scenario(
        "timeout",
        "realtime",
        &["run.duration=100", "metrics.steady_periods=[1, 2]"],
    )
    .timeout(Duration::from_secs(3))
    .spawn()
    .unwrap();
    let instance = running.instance().to_string();
    await_start("balloon-plant", &instance);
    assert_eq!(signal_all("balloon-plant", &instance, Signal::SIGSTOP), 1);
    let err = running.wait().unwrap_err();
    let message = err.to_string();
    assert!(matches!(err, HarnessError::Timeout { .. }), "{message}");
    // The launch's own last lines: the harness's SIGTERM reached it.
    assert!(message.contains("SIGTERM: stopping both daemons"), "{message}");
    // By exact instance (another test's may have this one's as a prefix).
    for program in ["balloon", "balloon-plant", "balloon-controller"] {
        assert_eq!(pids(program, &instance), Vec::<i32>::new(), "{program}: {message}");
    }
}

#[test]
fn a_launch_stopped_by_sigterm_exits_0_with_nothing_evaluated_and_its_report_says_so() {
    let _file = common::file_turn(module_path!());
    // Bounds a part of the run would meet (and one it would miss): a run
    // stopped before its end is judged on none of them.
    let running = scenario(
        "sigterm",
        "realtime",
        &[
            "run.duration=100",
            "metrics.steady_periods=[1, 2]",
            "expect.max_faults=0",
            "expect.lambda1_range=[1.0, 3.0]",
            "expect.max_wall_seconds=0",
        ],
    )
    .spawn()
    .unwrap();
    await_start("balloon-plant", running.instance());
    std::thread::sleep(Duration::from_millis(1000));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(running.pid() as i32), Signal::SIGTERM).unwrap();
    let run = running.wait().unwrap();
    assert_eq!(run.exit_code, 0, "a signal's stop exits 0: {}", run.stderr);
    assert!(run.summary.t_end < 100.0, "stopped early: T = {}", run.summary.t_end);
    let expectations = run.summary.expectations.as_ref().unwrap();
    assert_eq!(expectations.len(), 3);
    assert!(expectations.iter().all(|e| e.met.is_none()), "{expectations:?}");
    assert!(
        run.stdout.contains("max_wall_seconds") && run.stdout.contains("not evaluated (the run did not finish)"),
        "{}",
        run.stdout
    );
    let report = read_junit(&run.dir.join("report.xml"));
    assert_eq!(report["suites"][0]["errors"], 4, "{report}");
    assert_eq!(report["suites"][0]["failures"], 0, "{report}");
    let got = cases(&report);
    assert!(
        got[0].2.starts_with("exit 0: ") && got[0].2.contains("interrupted"),
        "{got:?}"
    );
    let message = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run.assert_expectations())).unwrap_err();
    let message = message.downcast_ref::<String>().unwrap();
    assert!(
        message.contains("max_faults: 0, expected ≤ 0: not evaluated"),
        "{message}"
    );
}
