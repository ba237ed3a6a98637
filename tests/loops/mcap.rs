//! `run.mcap` read back by the reference Python reader (the `mcap` package,
//! tests/mcap_read.py), against the run's own CSV files and summary: every
//! state message is its trace row, every Poincaré message its
//! `poincare.csv` row, the faults are summary.json's, the log times are the
//! clock docs/foxglove.md names, and a run killed part-way leaves a file the
//! reader reads to its last complete chunk.

use crate::common;

use balloon::output::channels::CHANNELS;
use common::bins::{await_start, bin, instance, pids, run, signal_all, spawn_launch, summary, Csv};
use common::{python, scratch};
use nix::sys::signal::Signal;
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// What the reader printed: channels, messages by topic, and how the file ended.
struct Read {
    channels: Vec<Value>,
    state: Vec<Value>,
    poincare: Vec<Value>,
    faults: Vec<Value>,
    summary: Vec<Value>,
    end: Value,
}

/// Lines of a file as far as it is written (0 before it exists).
fn lines(path: &Path) -> usize {
    std::fs::read(path).map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count())
}

fn read(file: &Path, mode: &str) -> Read {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_read.py");
    let out = python().arg(script).arg(file).arg(mode).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut read = Read {
        channels: Vec::new(),
        state: Vec::new(),
        poincare: Vec::new(),
        faults: Vec::new(),
        summary: Vec::new(),
        end: Value::Null,
    };
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        if v.get("channel").is_some() {
            read.channels.push(v);
        } else if v.get("end").is_some() {
            read.end = v;
        } else {
            match v["topic"].as_str().unwrap() {
                "/balloon/state" => read.state.push(v),
                "/balloon/poincare" => read.poincare.push(v),
                "/balloon/faults" => read.faults.push(v),
                "/balloon/summary" => read.summary.push(v),
                other => panic!("a message on {other}"),
            }
        }
    }
    read
}

/// Each state message is the trace row of its tick, number for number (both
/// print the shortest text that reads back to the same f64), and its log
/// time is `log_time(t)`; the trace's rows come in the messages' order.
fn assert_states_are_trace_rows(messages: &[Value], trace: &Csv, log_time: impl Fn(&Value, f64) -> u64) {
    let closed_loop = trace.header.len() > 4;
    for (i, (m, row)) in messages.iter().zip(&trace.rows).enumerate() {
        let d = &m["data"];
        let cell = |c: usize| row[c].parse::<f64>().unwrap();
        let t = cell(0);
        let mut expected = vec![
            ("t", t),
            ("lambda1", cell(1)),
            ("lambda1_dot", cell(2)),
            ("voltage", cell(3)),
        ];
        if closed_loop {
            expected.extend([
                ("lambda_d", cell(4)),
                ("error", cell(5)),
                ("phi_pd", cell(6)),
                ("phi_ilc", cell(7)),
            ]);
            assert_eq!(d["safe"].as_bool().unwrap(), row[8] == "1", "row {i}: safe");
        }
        for (field, value) in expected {
            assert_eq!(d[field].as_f64(), Some(value), "row {i} (T = {t}): {field} in {d}");
        }
        assert_eq!(m["log_time"].as_u64().unwrap(), log_time(d, t), "row {i}: log time");
        assert_eq!(m["sequence"].as_u64().unwrap(), i as u64, "row {i}: sequence");
    }
}

/// Physical time: `t·t0` in nanoseconds.
fn physical(t0: f64) -> impl Fn(&Value, f64) -> u64 {
    move |_, t| (t * t0 * 1e9).round() as u64
}

fn assert_channels_are_ours(read: &Read) {
    for c in &read.channels {
        let ours = CHANNELS
            .iter()
            .find(|o| o.topic == c["channel"])
            .unwrap_or_else(|| panic!("{c}"));
        assert_eq!(c["schema"], ours.schema_name);
        assert_eq!(c["schema_text"], ours.schema);
        assert_eq!(
            (c["schema_encoding"].as_str(), c["message_encoding"].as_str()),
            (Some("jsonschema"), Some("json"))
        );
    }
}

#[test]
fn a_closed_loop_simulation_reads_back_as_its_trace_poincare_rows_and_summary() {
    let _file = common::file_turn(module_path!());
    // ILC-PD at G = 5 over 8 periods, every 3rd tick recorded (and the last):
    // the decimation and the last row are the trace's.
    let dir = scratch("mcap-simulate");
    let sets = [
        "--set",
        "run.duration=400",
        "--set",
        "output.decimate=3",
        "--set",
        "metrics.steady_periods=[6, 8]",
        // A bound it misses: the summary message has the verdict and exit 6.
        "--set",
        "expect.max_wall_seconds=0",
    ];
    let mut args = vec![
        "simulate",
        "--scene",
        "config/fig4-ilc-g5.toml",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend(sets);
    args.extend(["--set", "output.mcap=true"]);
    let out = run("balloon", &args);
    assert_eq!(out.status.code(), Some(6), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    assert_eq!(s["expectations"][0]["met"], false, "{}", s["expectations"]);
    let read = read(&dir.join("run.mcap"), "indexed");
    assert_eq!(read.end["end"], "complete");
    assert_channels_are_ours(&read);
    let trace = Csv::read(&dir.join("trace.csv"));
    assert_eq!(trace.rows.len(), 13_335, "40 000 ticks, every 3rd and the last");
    assert_eq!(read.state.len(), trace.rows.len());
    let t0 = s["time_unit_seconds"].as_f64().unwrap();
    assert_states_are_trace_rows(&read.state, &trace, physical(t0));
    assert_eq!(read.state.last().unwrap()["data"]["n"], 40_000);
    let poincare = Csv::read(&dir.join("poincare.csv"));
    assert_eq!(read.poincare.len(), poincare.rows.len());
    assert_eq!(poincare.rows.len(), 9);
    for (m, row) in read.poincare.iter().zip(&poincare.rows) {
        let d = &m["data"];
        assert_eq!(d["k"].as_u64().unwrap().to_string(), row[0]);
        for (field, c) in [("t", 1), ("lambda1", 2), ("lambda1_dot", 3)] {
            assert_eq!(d[field].as_f64(), Some(row[c].parse().unwrap()), "{d}");
        }
    }
    // The summary message is summary.json, and comes last.
    assert_eq!(read.summary.len(), 1);
    assert_eq!(read.summary[0]["data"], s);
    assert_eq!(
        read.summary[0]["log_time"].as_u64(),
        Some((s["t_end"].as_f64().unwrap() * t0 * 1e9).round() as u64)
    );
    assert!(read.faults.is_empty());
    let counts = &read.end["statistics"]["channel_message_counts"];
    assert_eq!(counts["/balloon/state"], 13_335);
    assert_eq!(read.end["statistics"]["channel_count"], 4);

    // Off (the default): no run.mcap, and the CSV files and summary are what
    // they were with it, byte for byte (wall time aside).
    let plain = scratch("mcap-simulate-off");
    let mut args = vec![
        "simulate",
        "--scene",
        "config/fig4-ilc-g5.toml",
        "--out",
        plain.to_str().unwrap(),
    ];
    args.extend(sets);
    let out = run("balloon", &args);
    assert_eq!(out.status.code(), Some(6), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!plain.join("run.mcap").exists());
    for file in ["trace.csv", "poincare.csv"] {
        assert!(
            std::fs::read(plain.join(file)).unwrap() == std::fs::read(dir.join(file)).unwrap(),
            "{file} differs"
        );
    }
    let text = std::fs::read_to_string(plain.join("summary.json")).unwrap();
    assert!(!text.contains("\"mcap\"") && !text.contains("foxglove_rate"), "{text}");
    let (mut on, mut off) = (s, summary(&plain));
    for v in [&mut on, &mut off] {
        v["wall_seconds"] = Value::Null;
        v["expectations"][0]["measured"] = Value::Null;
        v["scene"]["output"]["mcap"] = Value::Null;
    }
    assert_eq!(on, off);
}

#[test]
fn a_lockstep_launch_with_a_killed_controller_records_the_outage_as_it_starts_and_ends() {
    let _file = common::file_turn(module_path!());
    // Lockstep ILC-PD, the controller SIGKILLed mid-run and restarted: the
    // faults channel has the outage's start and end and the restart, at the
    // times summary.json gives, and the states are the trace's rows.
    let instance = instance("mcap-restart");
    let dir = scratch("mcap-restart");
    let args = [
        "--scene",
        "config/fig4-ilc-g5.toml",
        "--mode",
        "lockstep",
        "--set",
        "realtime.wait=block",
        "--set",
        "output.mcap=true",
        "--set",
        "run.duration=2000",
        // The plant gives up on an answer after safety.lockstep_wait, the
        // supervisor restarts after supervise.backoff: both 0.2 s by
        // default, so a controller back within a few ms of its backoff could
        // answer before the outage began (it did, once in CI: a round trip
        // of 201 ms and no silence recorded). At 0.05 s the outage starts
        // 150 ms before any restart can answer.
        "--set",
        "safety.lockstep_wait=0.05",
    ];
    let mut launch = spawn_launch(&instance, &dir, &args);
    await_start("balloon-controller", &instance);
    let started = Instant::now();
    while lines(&dir.join("trace.csv")) < 40_000 {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the run did not reach 40 000 ticks"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(signal_all("balloon-controller", &instance, Signal::SIGKILL), 1);
    assert!(launch.wait().unwrap().success());
    let s = summary(&dir);
    let read = read(&dir.join("run.mcap"), "indexed");
    assert_channels_are_ours(&read);
    let trace = Csv::read(&dir.join("trace.csv"));
    assert_eq!((read.state.len(), trace.rows.len()), (200_001, 200_001));
    let t0 = s["time_unit_seconds"].as_f64().unwrap();
    assert_states_are_trace_rows(&read.state, &trace, physical(t0));

    // The longest outage: a stall of the loop before the kill (longer than
    // lockstep_wait) records a short one of its own.
    let span = |f: &&Value| f["end_t"].as_f64().unwrap_or(1e9) - f["start_t"].as_f64().unwrap_or(0.0);
    let outage = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "controller-silent")
        .max_by(|a, b| span(a).total_cmp(&span(b)))
        .unwrap_or_else(|| panic!("{}", s["faults"]))
        .clone();
    let (start, end) = (outage["start_t"].as_f64().unwrap(), outage["end_t"].as_f64().unwrap());
    let events: Vec<(&str, f64, Option<f64>)> = read
        .faults
        .iter()
        .map(|m| {
            let d = &m["data"];
            (
                d["event"].as_str().unwrap(),
                d["t"].as_f64().unwrap(),
                d["since"].as_f64(),
            )
        })
        .collect();
    eprintln!("outage {outage}; events {events:?}");
    assert!(events.contains(&("fault-start", start, None)), "{events:?}");
    assert!(events.contains(&("fault-end", end, Some(start))), "{events:?}");
    assert!(events
        .iter()
        .any(|e| e.0 == "controller-restart" && e.1 >= start && e.1 <= end + 0.01));
    for m in &read.faults {
        let t = m["data"]["t"].as_f64().unwrap();
        assert_eq!(m["log_time"].as_u64().unwrap(), (t * t0 * 1e9).round() as u64);
    }
    // The plant's summary: summary.json before the supervisor added the
    // daemons' exits and the restart to it.
    let plant = &read.summary[0]["data"];
    for key in [
        "ticks",
        "t_end",
        "period_max_error",
        "steady_max_error",
        "served",
        "realtime",
    ] {
        assert_eq!(plant[key], s[key], "{key}");
    }
    assert!(plant.get("daemons").is_none() && s.get("daemons").is_some());
    assert!(pids("balloon-plant", &instance).is_empty());
}

#[test]
fn a_realtime_recording_is_logged_on_the_schedules_wall_clock() {
    let _file = common::file_turn(module_path!());
    // 2001 ticks at 1.6 kHz (tick 0.5 at time_scale 1): log time n is the
    // run's start plus n periods, and the start is within the launch.
    let instance = instance("mcap-realtime");
    let dir = scratch("mcap-realtime");
    let unix = || SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as u64;
    let before = unix();
    let args = [
        "--scene",
        "config/rig-realtime-g5.toml",
        "--mode",
        "realtime",
        "--set",
        "output.mcap=true",
    ];
    assert!(spawn_launch(&instance, &dir, &args).wait().unwrap().success());
    let after = unix();
    let s = summary(&dir);
    let read = read(&dir.join("run.mcap"), "indexed");
    let trace = Csv::read(&dir.join("trace.csv"));
    assert_eq!(read.state.len(), 2001);
    let start = read.state[0]["log_time"].as_u64().unwrap();
    assert!(before < start && start < after, "{before} < {start} < {after}");
    let t0 = s["time_unit_seconds"].as_f64().unwrap();
    let scale = s["scene"]["realtime"]["time_scale"].as_f64().unwrap();
    assert_states_are_trace_rows(&read.state, &trace, |_, t| {
        start + (t * t0 * scale * 1e9).round() as u64
    });
    let period_ns = (read.state[1]["log_time"].as_u64().unwrap() - start) as f64;
    assert!((period_ns - 1e9 / 1646.0).abs() < 1e3, "a tick every {period_ns} ns");
}

#[test]
fn a_simulation_killed_part_way_leaves_a_file_read_to_its_last_complete_chunk() {
    let _file = common::file_turn(module_path!());
    // 10⁷ ticks, SIGKILLed once 100 000 rows are on disk: no summary section,
    // no footer, but every message up to the last complete chunk reads, in
    // tick order from tick 0, each equal to its trace row; what is lost is
    // bounded by what the blocks hold (docs/foxglove.md).
    let dir = scratch("mcap-killed");
    let mut child = std::process::Command::new(bin("balloon"))
        .args([
            "simulate",
            "--scene",
            "config/fig4-ilc-g5.toml",
            "--out",
            dir.to_str().unwrap(),
        ])
        .args(["--set", "run.duration=100000", "--set", "output.mcap=true"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while lines(&dir.join("trace.csv")) < 100_000 {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the run did not reach 100 000 ticks"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!dir.join("summary.json").exists(), "killed before its end");
    let read = read(&dir.join("run.mcap"), "stream");
    assert_eq!(read.end["end"], "truncated", "{}", read.end);
    assert!(read.summary.is_empty());
    let trace = Csv::read(&dir.join("trace.csv"));
    let (kept, rows) = (read.state.len(), trace.rows.len());
    eprintln!(
        "killed at {rows} trace rows: {kept} state messages read ({})",
        read.end["error"]
    );
    // Both files were written as the run went; the shorter is compared.
    let n = kept.min(rows);
    assert!(n >= 50_000, "{kept} messages, {rows} rows");
    let head = Csv {
        header: trace.header.clone(),
        rows: trace.rows[..n].to_vec(),
    };
    let t0 = common::scene("fig4-ilc-g5.toml", &[]).time_unit_seconds();
    assert_states_are_trace_rows(&read.state[..n], &head, physical(t0));
    // At most the blocks in flight (32 of 512 messages) and the ticks since
    // the last hand-off (4096) behind the trace.
    assert!(rows <= kept + 32 * 512 + 4096, "{kept} messages for {rows} rows");
}
