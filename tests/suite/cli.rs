//! The `balloon` binary as a user meets it: outputs, bad input, divergence.

use crate::common::scratch;
use std::path::Path;
use std::process::{Command, Output};

fn balloon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_balloon"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the balloon binary runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Every number in every CSV and JSON file of `dir` is finite.
fn assert_all_finite(dir: &Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        if ext == "csv" || ext == "json" {
            let text = std::fs::read_to_string(&path).unwrap().to_lowercase();
            assert!(
                !text.contains("nan") && !text.contains("inf"),
                "{} holds a non-finite value",
                path.display()
            );
        }
    }
}

#[test]
fn simulate_writes_trace_poincare_summary_and_plots() {
    let dir = scratch("simulate-g8");
    let out = balloon(&[
        "simulate",
        "--scene",
        "config/fig2-g8.toml",
        "--set",
        "run.duration=200",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    assert_eq!(lines.next(), Some("t,lambda1,lambda1_dot,voltage"));
    assert_eq!(trace.lines().count(), 1 + 20_001, "a row per tick, both ends included");
    let row: Vec<f64> = lines.next().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(row[0], 0.0);
    assert!((row[1] - 1.698718).abs() < 1e-6, "starts at rest at λ_eq");
    assert_eq!(row[2], 0.0);
    let poincare = std::fs::read_to_string(dir.join("poincare.csv")).unwrap();
    assert_eq!(poincare.lines().next(), Some("k,t,lambda1,lambda1_dot"));
    assert_eq!(poincare.lines().count(), 1 + 5, "T = 0, 50, ..., 200");
    let last: Vec<f64> = poincare
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!((last[0], last[1]), (4.0, 200.0));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert!((summary["lambda_eq"].as_f64().unwrap() - 1.698718).abs() < 1e-6);
    assert_eq!(summary["steps"], 20_000);
    assert_eq!(summary["diverged"], false);
    assert!(summary["error"].is_null());
    assert!(summary["wall_seconds"].as_f64().unwrap() > 0.0);
    assert_eq!(summary["scene"]["passive"]["g"], 8.0);
    assert_eq!(
        summary["scene"]["run"]["duration"], 200.0,
        "the scene as resolved after overrides"
    );
    for png in ["response.png", "phase.png", "poincare.png"] {
        let bytes = std::fs::read(dir.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
        assert!(bytes.len() > 10_000, "{png} has content");
    }
    assert_all_finite(&dir);
}

#[test]
fn decimation_keeps_every_nth_tick_and_the_last() {
    let dir = scratch("simulate-decimate");
    let out = balloon(&[
        "simulate",
        "--set",
        "run.duration=10.05",
        "--set",
        "output.decimate=100",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let times: Vec<&str> = trace.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(times.first(), Some(&"0"));
    assert_eq!(times.len(), 11 + 1, "ticks 0, 100, ..., 1000 and the last, 1005");
    assert!(times.last().unwrap().starts_with("10.05"));
}

/// Bad scene input: exit code 2, one line naming the key, nothing written.
#[test]
fn bad_input_is_refused_with_exit_code_2_and_writes_nothing() {
    let dir = std::env::temp_dir().join("balloon-bad-input-never-written");
    let _ = std::fs::remove_dir_all(&dir);
    let cases: &[(&[&str], &str)] = &[
        (&["passive.g=0.5"], "passive.g"),
        (&["passive.m=-1"], "passive.m"),
        (&["passive.density_ratio=-0.1"], "passive.density_ratio"),
        (&["material.jlim=0"], "material.jlim"),
        (&["material.jlim=-3"], "material.jlim"),
        (&["run.tick=0"], "run.tick"),
        (&["run.tick=-0.01"], "run.tick"),
        (&["passive.g=nan"], "passive.g"),
        (&["load.pressure=inf"], "load.pressure"),
        (&["load.v_dc=-0.1"], "load.v_dc"),
        (&["load.omega=0"], "load.omega"),
        (&["passive.gg=3"], "passive.gg"),
        (&["nosuch.key=1"], "nosuch"),
        (&["passive.g=abc"], "passive.g"),
        (&["run.substeps=0"], "run.substeps"),
        (&["run.substeps=-1"], "run.substeps"),
        (&["run.substeps=2.5"], "run.substeps"),
        (&["material.law=mooney-rivlin"], "material.law"),
        (&["run.integrator=euler"], "run.integrator"),
        (&["output.decimate=0"], "output.decimate"),
        (&["initial.lambda1=9"], "initial.lambda1"),
        (&["run.duration=0"], "run.duration"),
        (&["run.rtol=2"], "run.rtol"),
        (&["units.h1=0.002"], "units.h1"),
        (&["passive=3"], "passive"),
        (&["novalue"], "novalue"),
        (&["control.kp=-1"], "control.kp"),
        (&["control.kd=-0.5"], "control.kd"),
        (&["control.amplitude=0"], "control.amplitude"),
        (&["control.v_max=-1"], "control.v_max"),
        (&["control.ilc_ramp=0"], "control.ilc_ramp"),
        (&["control.kind=pid"], "control.kind"),
        (&["control.derivative=guessed"], "control.derivative"),
        (
            &["control.kind=pd", "metrics.steady_periods=[10, 30]"],
            "metrics.steady_periods",
        ),
        (
            &["control.kind=pd", "metrics.steady_periods=[0, 5]"],
            "metrics.steady_periods",
        ),
        (&["control.kind=ilc-pd", "run.tick=0.03"], "run.tick"),
        (&["safety.command_timeout=0"], "safety.command_timeout"),
        (&["safety.safe_voltage=-0.1"], "safety.safe_voltage"),
        (&["control.v_max=0.1", "safety.safe_voltage=0.2"], "safety.safe_voltage"),
        (&["safety.sample_timeout=0"], "safety.sample_timeout"),
        (&["safety.lockstep_wait=-1"], "safety.lockstep_wait"),
        (&["supervise.restart=always"], "supervise.restart"),
        (&["supervise.backoff=-1"], "supervise.backoff"),
        (&["supervise.max_restarts=1000"], "supervise.max_restarts"),
        (&["realtime.time_scale=0"], "realtime.time_scale"),
        (&["realtime.deadline=1.5"], "realtime.deadline"),
        (&["realtime.wait=sometimes"], "realtime.wait"),
        (&["run.mode=fast"], "run.mode"),
        (&["ipc.timeout=0"], "ipc.timeout"),
        (&["plant.driver=amplifier"], "plant.driver"),
        (&["plant.driver=mock-rig", "plant.noise=-1e-4"], "plant.noise"),
        (&["plant.driver=mock-rig", "plant.delay_ticks=1.5"], "plant.delay_ticks"),
        (&["plant.driver=mock-rig", "plant.dropout=1"], "plant.dropout"),
        (
            &["plant.driver=mock-rig", "plant.quantisation=-1"],
            "plant.quantisation",
        ),
        (
            &["plant.driver=mock-rig", "plant.saturation_kv=0"],
            "plant.saturation_kv",
        ),
        (
            &["plant.driver=mock-rig", "plant.slew_kv_per_s=-5"],
            "plant.slew_kv_per_s",
        ),
        (&["plant.noise=1e-4"], "plant.noise"),
        (&["plant.driver=mock-rig", "plant.noise=2"], "plant.noise"),
        (
            &["plant.driver=mock-rig", "plant.quantisation=1e-310"],
            "plant.quantisation",
        ),
        (
            &[
                "plant.driver=mock-rig",
                "safety.safe_voltage=0.1",
                "plant.saturation_kv=1",
            ],
            "plant.saturation_kv",
        ),
        (&["plant.driver=replay", "control.kind=ilc-pd"], "plant.replay"),
        (
            &[
                "plant.driver=mock-rig",
                "control.kind=ilc-pd",
                "control.derivative=measured",
            ],
            "control.derivative",
        ),
        (&["control.kind=ilc-pd", "control.q_filter=0.5"], "control.q_filter"),
        (
            &["control.kind=ilc-pd", "control.learning_gain=3"],
            "control.learning_gain",
        ),
        (&["control.kind=pd", "control.q_filter=10"], "control.q_filter"),
        (
            // The mock rig runs in process; a recorded trace does not.
            &[
                "control.kind=ilc-pd",
                "plant.driver=replay",
                "plant.replay=\"out/some-run/trace.csv\"",
            ],
            "balloon launch",
        ),
        (
            &[
                "control.kind=pd",
                "control.derivative=measured",
                "control.rate_filter=10",
            ],
            "control.rate_filter",
        ),
        (
            &[
                "control.kind=pd",
                "control.derivative=estimated",
                "control.rate_filter=0",
            ],
            "control.rate_filter",
        ),
    ];
    for (sets, key) in cases {
        let mut args = vec!["simulate", "--out", dir.to_str().unwrap()];
        for set in sets.iter() {
            args.extend(["--set", set]);
        }
        let out = balloon(&args);
        let set = sets.join(" ");
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "--set {set}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "--set {set}: one line: {err}");
        assert!(err.contains(key), "--set {set}: names {key}: {err}");
        assert!(!dir.exists(), "--set {set} wrote {}", dir.display());
    }
    // A bare neo-Hookean balloon past its pressure peak (≈ 1.237) has no equilibrium to start from.
    let d = dir.to_str().unwrap();
    let args = [
        "simulate",
        "--set",
        "material.law=neo-hookean",
        "--set",
        "passive.enabled=false",
        "--set",
        "load.pressure=1.3",
        "--out",
        d,
    ];
    let out = balloon(&args);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("no stable equilibrium for load.pressure = 1.3"),
        "{}",
        stderr(&out)
    );
    assert!(!dir.exists());
}

#[test]
fn bad_scene_files_are_reported_with_line_and_column() {
    let dir = scratch("bad-files");
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("unknown.toml", "[passive]\ng = 3.0\ncolour = 2\n", "unknown.toml:3:1"),
        ("malformed.toml", "[passive]\ng = = 3\n", "malformed.toml:2:5"),
        ("wrongtype.toml", "[load]\npressure = \"high\"\n", "wrongtype.toml:2:12"),
        ("range.toml", "[passive]\ng = 0.9\n", "passive.g = 0.9"),
    ];
    for (name, text, expected) in cases {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out_dir = dir.join("out");
        let out = balloon(&[
            "simulate",
            "--scene",
            path.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(expected), "{name}: expected {expected} in {err}");
        assert!(!out_dir.exists());
    }
    let out = balloon(&["simulate", "--scene", "no/such/scene.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("no/such/scene.toml"));
}

#[test]
fn divergence_keeps_the_record_and_exits_3() {
    let dir = scratch("diverged");
    // Thrown at the Gent limit with a large rate and a coarse tick: RK4 overshoots.
    let out = balloon(&[
        "simulate",
        "--set",
        "initial.lambda1=7.0",
        "--set",
        "initial.lambda1_dot=3",
        "--set",
        "run.tick=0.15",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["diverged"], true);
    assert_eq!(summary["exit_code"], 3);
    let error = summary["error"].as_str().unwrap();
    assert!(error.contains("T = "), "{error}");
    let ticks = summary["ticks"].as_u64().unwrap();
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    assert_eq!(
        trace.lines().count() as u64,
        1 + ticks + 1,
        "every tick up to the failure is kept"
    );
    assert!(stderr(&out).contains("diverged"));
    assert_all_finite(&dir);
}

#[test]
fn equilibrium_prints_every_root_with_its_stability() {
    let out = balloon(&["equilibrium", "--scene", "config/fig2-g5.toml"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    assert_eq!(rows.len(), 3, "{text}");
    assert!(rows[0].contains("1.817224") && rows[0].contains("true"));
    assert!(rows[1].contains("2.662833") && rows[1].contains("false"));
    assert!(rows[2].contains("7.055240") && rows[2].contains("true"));
    assert!(text.contains("lambda_eq = 1.817224"));
}

#[test]
fn every_command_has_help() {
    for cmd in [
        vec!["--help"],
        vec!["simulate", "--help"],
        vec!["equilibrium", "--help"],
    ] {
        let out = balloon(&cmd);
        assert!(out.status.success());
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(text.contains("Usage"), "{cmd:?}");
    }
    let out = balloon(&["simulate", "--help"]);
    assert!(String::from_utf8(out.stdout).unwrap().contains("--set"));
}

/// `balloon scene … | head -0`: a reader that has gone away ends the
/// command quietly, by SIGPIPE as it ends Unix tools, not by a panic (exit
/// 101 and a backtrace hint on stderr, as before).
#[test]
fn a_closed_pipe_ends_a_command_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let (read, write) = std::io::pipe().unwrap();
    // The reader is gone before the command writes its first line.
    drop(read);
    let out = Command::new(env!("CARGO_BIN_EXE_balloon"))
        .args(["scene", "--scene", "config/fig4-ilc-g5.toml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::from(write))
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err, "", "nothing on stderr");
    assert_eq!(out.status.signal(), Some(nix::libc::SIGPIPE), "{:?}", out.status);
}

/// An `--instance` iceoryx2 would refuse stops `balloon launch` (and the
/// daemons, and the monitor) before anything starts: exit 2, naming the
/// flag and the longest allowed. It was exit 5 from inside the daemons
/// ("cannot create the iceoryx2 node …: ExceedsMaximumLength"), after a
/// controller restart.
#[test]
fn an_instance_iceoryx2_would_refuse_is_a_usage_error_before_anything_starts() {
    let dir = scratch("launch-long-instance");
    let long = "x".repeat(300);
    let out = balloon(&["launch", "--instance", &long, "--out", dir.to_str().unwrap()]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--instance"), "{err}");
    assert!(err.contains("too long: 300 characters, at most 111"), "{err}");
    assert!(!dir.exists(), "nothing was written");
    for daemon in ["balloon-plant", "balloon-controller"] {
        let out = Command::new(Path::new(env!("CARGO_BIN_EXE_balloon")).with_file_name(daemon))
            .args(["--instance", &long])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{daemon}: {}", stderr(&out));
        assert!(stderr(&out).contains("too long"), "{daemon}: {}", stderr(&out));
    }
    let out = balloon(&["monitor", "--once", "--instance", "a b"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("printable ASCII"), "{}", stderr(&out));
}

/// `--mode realtime` holds for the whole launch, the plant's preflight
/// (`balloon-plant --check`) included: a Modbus scene whose file says
/// lockstep is not refused for the mode (it was: "set run.mode =
/// \"realtime\"", although `--mode realtime` was given). With no box at the
/// address, the launch gets as far as the connection, and fails there.
#[test]
fn mode_given_on_the_command_line_is_the_mode_the_preflight_checks() {
    let dir = scratch("launch-mode-preflight");
    let closed = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let address = format!("plant.modbus.address=\"{closed}\"");
    let out = balloon(&[
        "launch",
        "--scene",
        "config/rig-modbus-16bit.toml",
        "--set",
        "run.mode=\"lockstep\"",
        "--mode",
        "realtime",
        "--set",
        &address,
        "--instance",
        &format!("balloon-test-mode-preflight-{}", std::process::id()),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let err = stderr(&out);
    assert!(!err.contains("set run.mode"), "{err}");
    assert_eq!(out.status.code(), Some(2), "{err}");
    let last = err.trim_end().lines().last().unwrap_or("");
    assert!(last.contains("plant.modbus.address"), "{err}");
}
