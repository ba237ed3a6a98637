//! `balloon latency` as a user runs it: a short run's figures are whole and
//! consistent (never how large they are: that is the machine's, and
//! docs/latency.md's), its files are there, it leaves nothing behind, and
//! bad flags are refused by name.

use crate::common::bins::{bin, processes_of};
use crate::common::scratch;
use balloon::latency::percent;
use serde_json::Value;
use std::process::{Command, Output, Stdio};

fn run(args: &[&str]) -> (Output, u32) {
    let child = Command::new(bin("balloon"))
        .arg("latency")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    (child.wait_with_output().unwrap(), pid)
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_short_run_takes_every_tick_of_both_measurements_and_writes_its_files() {
    let dir = scratch("latency-short");
    let (out, pid) = run(&[
        "--seconds",
        "1",
        "--rate",
        "500",
        "--json",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    let on_disk: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("latency.json")).unwrap()).unwrap();
    assert_eq!(json, on_disk, "--json prints what latency.json holds");
    assert_eq!(json["ticks"], 500);
    assert_eq!(json["interrupted"], false);
    let verdict = json["verdict"].as_str().unwrap();
    for (name, words) in [("timed", "timed wake-ups"), ("event", "event wake-ups")] {
        let f = &json[name];
        let n = |key: &str| f[key].as_u64().unwrap_or_else(|| panic!("{name}.{key}: {f}"));
        // A fixed number of ticks: rate × seconds, every one measured.
        assert_eq!(n("count"), 500, "{name}");
        let (min, max) = (n("min_ns"), n("max_ns"));
        let mean = f["mean_ns"].as_f64().unwrap();
        assert!(min as f64 <= mean && mean <= max as f64, "{name}: {f}");
        assert!(
            min <= n("p50_ns") && n("p50_ns") <= n("p99_ns") && n("p99_ns") <= n("p999_ns") && n("p999_ns") <= max,
            "{name}: {f}"
        );
        let late = n("late");
        assert!(late <= 500, "{name}: {f}");
        assert_eq!(f["late_fraction"].as_f64().unwrap(), late as f64 / 500.0, "{name}");
        let said = format!("{} of the 500 {words}", percent(late, 500));
        assert!(verdict.contains(&said), "{said:?} in {verdict:?}");
    }
    assert!(
        verdict.starts_with("at 500 Hz with a half-tick deadline (1.0 ms)"),
        "{verdict}"
    );
    // A PNG of the plots' size: the signature, then IHDR's width and height.
    let png = std::fs::read(dir.join("latency.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&png[12..16], b"IHDR");
    let size = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
    assert_eq!((size(16), size(20)), (1000, 600));
    // The peer has gone with the run, and so have the run's nodes and services.
    let prefix = format!("balloon-latency-{pid}");
    assert_eq!(processes_of(&format!("{prefix}-")), Vec::<String>::new());
    assert_eq!(balloon::ipc::leftovers(&prefix).unwrap(), vec![]);
}

#[test]
fn bad_flags_are_refused_by_name_with_exit_code_2_and_write_nothing() {
    let dir = scratch("latency-refused");
    let missing = balloon::scheduling::machine::allowed_cpus().last().unwrap() + 1;
    let missing = missing.to_string();
    let cases: &[(&[&str], &str)] = &[
        (&["--rate", "0"], "--rate"),
        (&["--rate=-5"], "--rate"),
        (&["--rate", "0.5"], "--rate"),
        (&["--seconds", "0"], "--seconds"),
        (&["--cpus", "4096"], "--cpus"),
        (&["--cpus", &missing], "--cpus"),
        (&["--cpus", "1-"], "--cpus"),
        (&["--peer-cpus", &missing], "--peer-cpus"),
        (&["--deadline", "2"], "--deadline"),
        (&["--deadline", "0"], "--deadline"),
        (&["--priority", "100"], "--priority"),
    ];
    for (args, flag) in cases {
        let mut all = vec!["--out", dir.to_str().unwrap()];
        all.extend(args.iter());
        let (out, _) = run(&all);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: one line: {err}");
        assert!(
            err.starts_with(&format!("error: {flag} ")),
            "{args:?}: names {flag}: {err}"
        );
        assert!(!dir.exists(), "{args:?} wrote {}", dir.display());
    }
}

/// A run killed outright (SIGKILL: no handler, no cleanup) takes its peer
/// with it: the peer's stdin ends with the run, and it leaves.
#[test]
fn the_peer_leaves_when_the_run_is_killed() {
    use std::time::{Duration, Instant};
    let dir = scratch("latency-killed");
    let mut child = Command::new(bin("balloon"))
        .args(["latency", "--seconds", "3", "--rate", "500", "--json", "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let peer = format!("balloon-latency-{}-", child.id());
    // The peer starts once the timed sleeps are done (3 s); the run is
    // killed while it measures the event (were it too slow to see it, the
    // peer would have left on its own, and the test would still hold).
    let started = Instant::now();
    while processes_of(&peer).is_empty() {
        assert!(started.elapsed() < Duration::from_secs(30), "no peer started");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let killed = Instant::now();
    while !processes_of(&peer).is_empty() {
        assert!(killed.elapsed() < Duration::from_secs(10), "the peer outlived its run");
        std::thread::sleep(Duration::from_millis(20));
    }
}
