//! `balloon launch --foxglove` with real daemons and real WebSocket clients
//! (tests/foxglove_client.py, the Python `websockets` package speaking
//! the Foxglove WebSocket protocol as `foxglove.sdk.v1`): what a reading client gets is the run's, a
//! client that never reads does not slow the loop nor the other clients, an
//! address that cannot be bound starts nothing, and SIGINT still stops the
//! launch; and the layout of docs/foxglove/ names only fields that exist.

use crate::common;

use balloon::output::channels::CHANNELS;
use common::bins::{assert_nothing_left, bin, instance, run, summary, Csv};
use common::scratch;
use serde_json::Value;
use std::collections::HashMap;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The realtime rig: 2001 ticks at 1.6 kHz, about 1.3 s.
const RIG: &str = "config/rig-realtime-g5.toml";

/// Realtime launches one at a time: on two cores, two at once would make
/// each other late.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A port nothing listens on now (the kernel's pick, released).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A test's served launch of the rig: its instance, folder and address.
struct Served {
    instance: String,
    dir: PathBuf,
    addr: String,
}

impl Served {
    fn new(test: &str) -> Self {
        Self {
            instance: instance(test),
            dir: scratch(test),
            addr: format!("127.0.0.1:{}", free_port()),
        }
    }

    fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// `balloon launch --scene RIG --set SET… --foxglove ADDR` in the
    /// background, its stderr to a file beside the folder (the plant logs
    /// every fault: more than a pipe holds).
    fn start(&self, sets: &[&str]) -> Child {
        Command::new(bin("balloon"))
            .args([
                "launch",
                "--instance",
                &self.instance,
                "--out",
                self.dir.to_str().unwrap(),
            ])
            .args(["--scene", RIG, "--foxglove", &self.addr])
            .args(sets.iter().flat_map(|s| ["--set", s]))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(self.stderr_path()).unwrap())
            .spawn()
            .unwrap()
    }

    fn stderr_path(&self) -> PathBuf {
        self.dir.with_extension("stderr")
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(self.stderr_path()).unwrap()
    }

    /// Wait for `launch` to exit 0, sampling the CPU time of its live view's
    /// threads (`foxglove`, `foxglove-feed`) every 20 ms: those seconds.
    fn wait(&self, mut launch: Child) -> f64 {
        let task = format!("/proc/{}/task", launch.id());
        let mut cpu: HashMap<String, u64> = HashMap::new();
        let status = loop {
            for t in std::fs::read_dir(&task).into_iter().flatten().flatten() {
                let read = |f: &str| std::fs::read_to_string(t.path().join(f)).unwrap_or_default();
                if read("comm").starts_with("foxglove") {
                    let ns = read("schedstat").split(' ').next().and_then(|v| v.parse().ok());
                    cpu.insert(t.file_name().to_string_lossy().into_owned(), ns.unwrap_or(0));
                }
            }
            if let Some(status) = launch.try_wait().unwrap() {
                break status;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(status.success(), "balloon launch: {status:?}\n{}", self.stderr());
        cpu.values().sum::<u64>() as f64 * 1e-9
    }
}

/// tests/foxglove_client.py on `url` with `args`, its JSON on stdout
/// (`stall` goes on reading when its stdin is closed).
fn start_client(url: &str, args: &[&str]) -> Child {
    common::python()
        .arg("tests/foxglove_client.py")
        .arg(url)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Python's start-up (imports: half a second of a core) is over before the
/// loop starts; then the clients wait for the server, polling every 20 ms.
fn let_clients_start() {
    std::thread::sleep(Duration::from_millis(700));
}

fn finished(child: Child, what: &str) -> Output {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{what}: {:?}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn client_json(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn messages<'a>(got: &'a Value, topic: &str) -> &'a Vec<Value> {
    got["messages"][topic].as_array().unwrap()
}

fn f64s<'a>(values: impl IntoIterator<Item = &'a Value>, field: &str) -> Vec<f64> {
    values.into_iter().map(|m| m[field].as_f64().unwrap()).collect()
}

/// The server says what our channels are, and offers nothing to write.
fn check_handshake(got: &Value) {
    let info = &got["server_info"];
    assert!(info["name"].as_str().unwrap().starts_with("balloon"), "{info}");
    let caps: Vec<&str> = info["capabilities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    for write in [
        "clientPublish",
        "services",
        "parameters",
        "parametersSubscribe",
        "assets",
    ] {
        assert!(!caps.contains(&write), "capability {write}: {caps:?}");
    }
    let mut channels: Vec<&Value> = got["channels"].as_array().unwrap().iter().collect();
    channels.sort_by_key(|c| CHANNELS.iter().position(|k| k.topic == c["topic"]));
    assert_eq!(channels.len(), CHANNELS.len());
    for (c, k) in channels.iter().zip(CHANNELS) {
        assert_eq!(c["topic"], k.topic);
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaName"], k.schema_name);
        assert_eq!(c["schemaEncoding"], "jsonschema");
        assert_eq!(c["schema"], k.schema);
    }
}

#[test]
fn a_client_gets_the_channels_and_the_runs_values_during_a_realtime_launch() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let served = Served::new("foxglove-read");
    let started = Instant::now();
    // The rig slowed 20×: 12 ms ticks, 401 of them (4 periods) in about 5 s.
    // At 1.6 kHz (and at 410 Hz) this VM stalls the controller for two ticks
    // in a row (a "controller-silent" fault) several times a run, with or
    // without the live view (docs/foxglove.md, "Cost"); over 12 ms ticks it
    // does not, so a fault here would be the live view's.
    let client = start_client(&served.url(), &["read"]);
    let_clients_start();
    let launch = served.start(&[
        "realtime.time_scale=20",
        "run.duration=200",
        "metrics.steady_periods=[3, 4]",
    ]);
    served.wait(launch);
    let got = client_json(&finished(client, "the client"));
    eprintln!("launch and client: {:.1} s", started.elapsed().as_secs_f64());
    let stderr = served.stderr();
    assert!(
        stderr.contains(&format!("Foxglove live view on {}", served.url())),
        "{stderr}"
    );
    assert_eq!(got["subprotocol"], "foxglove.sdk.v1");
    // The SDK knows the protocol by its new name only (docs/foxglove.md).
    assert_eq!(got["legacy_status"], 400);
    check_handshake(&got);

    let s = summary(&served.dir);
    assert_eq!(s["faults"].as_array().map(Vec::len), Some(0), "{}", s["faults"]);
    let ticks = s["ticks"].as_u64().unwrap();
    let (lo, hi) = (s["lambda1_min"].as_f64().unwrap(), s["lambda1_max"].as_f64().unwrap());

    // State: the loop's own values, in tick order, decimated to 60 a second
    // (of 82 ticks a second), the last tick (n = ticks) among them; log
    // times on the wall clock.
    let states = messages(&got, "/balloon/state");
    let n: Vec<u64> = states.iter().map(|m| m["n"].as_u64().unwrap()).collect();
    assert!(n.windows(2).all(|w| w[0] < w[1]), "ticks out of order");
    assert_eq!(n.last().copied(), Some(ticks), "the last tick is sent");
    assert!(
        (n.len() as u64) < ticks * 9 / 10,
        "{} of {ticks} ticks: not decimated",
        n.len()
    );
    for l in f64s(states, "lambda1") {
        assert!((lo..=hi).contains(&l), "λ1 {l} outside [{lo}, {hi}]");
    }
    assert!(states.iter().all(|m| m["lambda_d"].is_f64() && m["safe"].is_boolean()));
    let connected = got["connected_unix_ns"].as_u64().unwrap();
    let closed = got["closed_unix_ns"].as_u64().unwrap();
    let wall = (closed - connected) as f64 * 1e-9;
    // The rate's messages, the bucket's 6 at the start and the last tick.
    assert!(
        states.len() as f64 <= 60.0 * wall + 7.0,
        "{} state messages in {wall:.2} s",
        states.len()
    );
    assert!(states.len() >= 100, "{} state messages", states.len());
    let times: Vec<u64> = got["log_times"]["/balloon/state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_u64().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    assert!(
        times.iter().all(|t| (connected..=closed).contains(t)),
        "log times off the wall clock"
    );

    // Poincaré: every k·period of this scene falls on a tick (100 ticks a
    // period), so the live samples are poincare.csv's rows exactly.
    let csv = Csv::read(&served.dir.join("poincare.csv"));
    let rows: Vec<[f64; 3]> = (0..csv.rows.len())
        .map(|i| ["t", "lambda1", "lambda1_dot"].map(|c| csv.column(c)[i]))
        .collect();
    let poincare = messages(&got, "/balloon/poincare");
    assert!(
        poincare.len() + 2 >= rows.len(),
        "{} of {} samples",
        poincare.len(),
        rows.len()
    );
    for p in poincare {
        let k = p["k"].as_u64().unwrap() as usize;
        let live = ["t", "lambda1", "lambda1_dot"].map(|c| p[c].as_f64().unwrap());
        assert_eq!(live, rows[k], "Poincaré k = {k}");
    }

    // Faults: none, and the run's end.
    let faults = messages(&got, "/balloon/faults");
    let events: Vec<&str> = faults.iter().map(|f| f["event"].as_str().unwrap()).collect();
    assert_eq!(events, ["run-end"], "{faults:?}");
    assert_eq!(faults[0]["text"], "the run is complete (exit 0)");

    // The summary, once: summary.json as the launch left it.
    let summaries = messages(&got, "/balloon/summary");
    assert_eq!(summaries.len(), 1);
    assert_eq!(summaries[0]["ticks"].as_u64(), Some(ticks));
    assert_eq!(summaries[0], s);
    assert_nothing_left(&served.instance);
}

/// Late answers the stall test's run may have: twice the most that
/// benches/foxglove.sh measured without --foxglove in that run (640 in
/// 20 001 ticks, docs/foxglove.md "Cost"). The spread is the VM's, and it
/// moves by that much from one run of the bench to the next (the most
/// without --foxglove in five runs one evening: 640, 307, 82, 570, 215).
const LATE_OFF: f64 = 640.0;
const LATE_OFF_TICKS: f64 = 20_001.0;

#[test]
fn a_client_that_never_reads_slows_neither_the_loop_nor_the_other_client() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let served = Served::new("foxglove-stall");
    // Every tick (10 000 a second allowed, 1 640 come) for 20 001 ticks,
    // about 12 s: 5 MB to each client, more than the kernel buffers of the
    // stalled one's connection (4 MB here) and the server's queue hold.
    let mut stalled = start_client(&served.url(), &["stall"]);
    let reader = start_client(&served.url(), &["read"]);
    let_clients_start();
    let launch = served.start(&["output.foxglove_rate=10000", "run.duration=10000"]);
    let started = Instant::now();
    let live_cpu = served.wait(launch);
    let launch_seconds = started.elapsed().as_secs_f64();
    // Now it reads what got through.
    drop(stalled.stdin.take());
    let got = client_json(&finished(reader, "the reading client"));
    let stall = client_json(&finished(stalled, "the stalled client"));
    check_handshake(&stall);
    assert!(stall["rcvbuf"].as_u64().unwrap() <= 16384, "{}", stall["rcvbuf"]);

    let s = summary(&served.dir);
    let ticks = s["ticks"].as_u64().unwrap();
    let late = s["realtime"]["late_commands"].as_u64().unwrap();
    let bound = (2.0 * LATE_OFF / LATE_OFF_TICKS * (ticks + 1) as f64).ceil() as u64;
    let n: Vec<u64> = messages(&got, "/balloon/state")
        .iter()
        .map(|m| m["n"].as_u64().unwrap())
        .collect();
    let through = stall["states"].as_array().unwrap().len();
    let share = live_cpu / s["wall_seconds"].as_f64().unwrap();
    eprintln!(
        "{ticks} ticks: {late} late (bound {bound}), {} missing; launch {launch_seconds:.1} s; \
         the reader got {} states, the stalled client {through}; the live view took {:.1} % of a core",
        s["realtime"]["missing_commands"],
        n.len(),
        100.0 * share
    );
    assert!(late <= bound, "{late} late answers, more than {bound}");
    // Nothing spins on the stalled connection (the bench: 2–4 % of a core).
    assert!(share < 0.10, "the live view took {:.1} % of a core", 100.0 * share);
    // The stalled client did stall: the server dropped what it could not send it.
    assert!(
        (through as u64) < ticks * 9 / 10,
        "{through} of {ticks} states reached the stalled client"
    );
    // The reader got (nearly) every tick to the end, the run's end, the summary.
    assert_eq!(n.last().copied(), Some(ticks));
    assert!(n.len() as u64 >= ticks * 9 / 10, "{} of {ticks} ticks", n.len());
    assert!(n.windows(2).all(|w| w[0] < w[1]));
    assert_eq!(messages(&got, "/balloon/faults").last().unwrap()["event"], "run-end");
    assert_eq!(messages(&got, "/balloon/summary").len(), 1);
    assert_nothing_left(&served.instance);
}

#[test]
fn an_address_that_cannot_be_bound_starts_nothing() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let in_use = format!("127.0.0.1:{}", taken.local_addr().unwrap().port());
    let cases = [
        (in_use.as_str(), vec![], "cannot listen there: "),
        ("not-an-address", vec![], "not an address (host:port"),
        // TEST-NET-1: an address of no interface here.
        ("192.0.2.1:8765", vec![], "cannot listen there: "),
        (
            "127.0.0.1:8765",
            vec!["--set", "ipc.telemetry=false"],
            "ipc.telemetry = false",
        ),
    ];
    for (i, (addr, sets, why)) in cases.iter().enumerate() {
        let instance = instance(&format!("foxglove-bad{i}"));
        let dir = scratch(&format!("foxglove-bad{i}"));
        let mut args = vec![
            "launch",
            "--scene",
            RIG,
            "--instance",
            &instance,
            "--out",
            dir.to_str().unwrap(),
            "--foxglove",
            addr,
        ];
        args.extend(sets);
        let out = run("balloon", &args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{addr}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{addr}: {stderr}");
        assert!(stderr.starts_with("error: --foxglove "), "{stderr}");
        assert!(stderr.contains(why), "{addr}: {stderr}");
        if sets.is_empty() {
            assert!(stderr.contains(&format!("--foxglove {addr}: ")), "{stderr}");
        }
        assert!(!dir.exists(), "{addr}: {} was written", dir.display());
        assert_nothing_left(&instance);
    }
}

#[test]
fn sigint_still_stops_a_served_launch() {
    let _file = common::file_turn(module_path!());
    let _serial = serial();
    let served = Served::new("foxglove-sigint");
    let launch = served.start(&["run.duration=20000"]);
    std::thread::sleep(Duration::from_secs(2));
    let pid = nix::unistd::Pid::from_raw(launch.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
    let started = Instant::now();
    // Exit 0: a forwarded signal is a clean stop.
    served.wait(launch);
    assert!(
        started.elapsed() < Duration::from_secs(8),
        "{:?} to stop",
        started.elapsed()
    );
    let s = summary(&served.dir);
    assert_eq!(s["daemons"]["signal"], "SIGINT");
    assert!(s["ticks"].as_u64().unwrap() < 40_000, "the run went to its end");
    assert_nothing_left(&served.instance);
}

/// Every message path a panel of `config` names.
fn paths_of(config: &Value) -> Vec<String> {
    let mut paths: Vec<String> = config["paths"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| p["value"].as_str().unwrap().to_string())
        .collect();
    paths.extend(config["topicPath"].as_str().map(str::to_string));
    paths
}

/// The panels of a layout tree.
fn panels_of(node: &Value, out: &mut Vec<String>) {
    match node {
        Value::String(id) => out.push(id.clone()),
        _ => {
            panels_of(&node["first"], out);
            panels_of(&node["second"], out);
        }
    }
}

#[test]
fn the_layout_names_only_our_topics_and_their_fields() {
    let _file = common::file_turn(module_path!());
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/foxglove/balloon-layout.json");
    let layout: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    for key in ["configById", "layout", "globalVariables", "userNodes", "playbackConfig"] {
        assert!(!layout[key].is_null(), "no {key}");
    }
    let configs = layout["configById"].as_object().unwrap();
    let mut panels = Vec::new();
    panels_of(&layout["layout"], &mut panels);
    panels.sort();
    let mut ids: Vec<String> = configs.keys().cloned().collect();
    ids.sort();
    assert_eq!(
        panels, ids,
        "every panel laid out has a configuration and the other way round"
    );

    let mut named = Vec::new();
    for (id, config) in configs {
        for p in paths_of(config) {
            let (topic, field) = match p.find('.') {
                Some(i) => (&p[..i], Some(&p[i + 1..])),
                None => (p.as_str(), None),
            };
            let channel = CHANNELS
                .iter()
                .find(|c| c.topic == topic)
                .unwrap_or_else(|| panic!("{id}: {p}: no channel {topic}"));
            if let Some(field) = field {
                let schema: Value = serde_json::from_str(channel.schema).unwrap();
                assert!(
                    schema["properties"][field].is_object(),
                    "{id}: {p}: {} has no field {field}",
                    channel.schema_name
                );
            }
            named.push((id.split('!').next().unwrap().to_string(), p));
        }
    }
    let has = |panel: &str, path: &str| named.iter().any(|(k, p)| k == panel && p == path);
    for path in ["lambda1", "lambda_d", "voltage", "error"] {
        assert!(has("Plot", &format!("/balloon/state.{path}")), "no plot of {path}");
    }
    assert!(
        named.iter().any(|(_, p)| p.starts_with("/balloon/faults")),
        "no fault panel"
    );
}
