//! `plant.driver = "modbus"` against a real Modbus TCP server: pymodbus
//! (tests/modbus_daq.py) laid out as a LabJack T7, with the balloon model
//! integrated in real time behind its registers. A closed ILC-PD loop at
//! the balloon's own time scale through the registers, compared with the
//! same loop on the model driver; the server killed mid-run (exit 5, the
//! fault recorded, the trace kept); a slow server (late readings counted,
//! the loop survives); and the addresses and registers that cannot work
//! (exit 2, one line naming the key).

mod common;

use common::bins::{instance, run, summary, Csv};
use common::scratch;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SCENE: &str = "config/rig-modbus-labjack.toml";

/// A DAQ server, killed when the test ends however it ends.
struct Daq {
    child: Child,
    address: String,
}

impl Daq {
    fn start(dir: &Path, extra: &[&str]) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let port = free_port();
        let address = format!("127.0.0.1:{port}");
        // The server reads the scene as the plant will run it.
        let scene = dir.join("daq-scene.toml");
        let out = run(
            "balloon",
            &[
                "scene",
                "--scene",
                SCENE,
                "--set",
                &format!("plant.modbus.address=\"{address}\""),
            ],
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        std::fs::write(&scene, &out.stdout).unwrap();
        let ready = dir.join("daq.ready");
        let _ = std::fs::remove_file(&ready);
        let child = common::python()
            .arg("tests/modbus_daq.py")
            .args(["--scene", scene.to_str().unwrap(), "--port", &port.to_string()])
            .args(["--ready", ready.to_str().unwrap()])
            .args(extra)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("python runs");
        let mut daq = Self { child, address };
        let started = Instant::now();
        while !ready.exists() {
            if let Ok(Some(status)) = daq.child.try_wait() {
                panic!("the DAQ server ended before listening: {status}");
            }
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "the DAQ server did not start in 30 s"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        daq
    }

    fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Daq {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A port nothing listens on now (the OS's pick, closed again).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn launch(test: &str, address: &str, extra: &[&str]) -> (PathBuf, std::process::Output) {
    let dir = scratch(&format!("modbus-{test}"));
    let instance = instance(&format!("modbus-{test}"));
    let mut args = vec![
        "launch",
        "--scene",
        SCENE,
        "--instance",
        &instance,
        "--out",
        dir.to_str().unwrap(),
    ];
    let set = format!("plant.modbus.address=\"{address}\"");
    args.extend(["--set", &set]);
    args.extend(extra);
    (dir.clone(), run("balloon", &args))
}

#[test]
fn ilc_pd_through_the_registers_tracks_as_on_the_model() {
    let root = scratch("modbus-track");
    let daq = Daq::start(&root, &[]);
    let (dir, out) = launch("track", &daq.address, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let s = summary(&dir);
    let pct = s["steady_max_error_pct"].as_f64().unwrap();
    // The same loop with the model as the plant daemon's driver.
    let sim_dir = scratch("modbus-track-sim");
    let instance = instance("modbus-track-sim");
    let out = run(
        "balloon",
        &[
            "launch",
            "--scene",
            "config/rig-realtime-g5.toml",
            "--set",
            "control.derivative=\"estimated\"",
            "--instance",
            &instance,
            "--out",
            sim_dir.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let sim_pct = summary(&sim_dir)["steady_max_error_pct"].as_f64().unwrap();
    eprintln!("steady error: modbus {pct} % of A, model driver {sim_pct} %");
    let dropped = s["loop_stats"]["driver"]["dropped_readings"].as_u64().unwrap_or(0);
    let ticks = s["ticks"].as_u64().unwrap();
    eprintln!("dropped readings: {dropped} of {ticks}");
    assert!(pct < 1.0, "{pct} % of A through Modbus (model driver: {sim_pct} %)");
    let trace = Csv::read(&dir.join("trace.csv"));
    assert_eq!(trace.rows.len() as u64, ticks + 1);
}

#[test]
fn a_server_killed_mid_run_ends_it_with_exit_5_and_the_trace_kept() {
    let root = scratch("modbus-kill");
    let mut daq = Daq::start(&root, &[]);
    let dir = scratch("modbus-kill-run");
    let instance = instance("modbus-kill");
    let set = format!("plant.modbus.address=\"{}\"", daq.address);
    let launch = Command::new(common::bins::bin("balloon"))
        .args([
            "launch",
            "--scene",
            SCENE,
            "--instance",
            &instance,
            "--out",
            dir.to_str().unwrap(),
        ])
        .args(["--set", &set, "--set", "run.duration=100000"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    common::bins::await_trace_rows(&dir, 500);
    daq.kill();
    let out = launch.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "{stderr}");
    let s = summary(&dir);
    let error = s["error"].as_str().unwrap_or("");
    assert!(error.contains(&daq.address), "{error}");
    let trace = Csv::read(&dir.join("trace.csv"));
    assert!(trace.rows.len() >= 500, "{} rows", trace.rows.len());
}

#[test]
fn a_slow_server_gives_dropped_readings_and_the_loop_goes_on() {
    let root = scratch("modbus-slow");
    // Every 50th request answered 2 ms late: three ticks without a reading.
    let daq = Daq::start(&root, &["--slow-every", "50", "--slow-seconds", "0.002"]);
    let (dir, out) = launch("slow", &daq.address, &[]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    let dropped = s["loop_stats"]["driver"]["dropped_readings"].as_u64().unwrap();
    assert!(dropped > 20, "{dropped} dropped readings");
    assert!(s["steady_max_error_pct"].as_f64().unwrap() < 5.0);
}

#[test]
fn addresses_and_registers_that_cannot_work_exit_2_naming_the_key() {
    let root = scratch("modbus-bad");
    let daq = Daq::start(&root, &[]);
    let nobody = format!("127.0.0.1:{}", free_port());
    for (address, extra, key) in [
        (nobody.as_str(), vec![], "plant.modbus.address"),
        ("no-port-here", vec![], "plant.modbus.address"),
        (
            daq.address.as_str(),
            vec!["--set", "plant.modbus.sensor.register=5000"],
            "plant.modbus.sensor.register",
        ),
        (
            daq.address.as_str(),
            vec!["--set", "run.mode=\"lockstep\""],
            "plant.driver",
        ),
    ] {
        let (_, out) = launch("bad", address, &extra);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{address} {extra:?}: {err}");
        let last = err.trim_end().lines().last().unwrap_or("");
        assert!(last.contains(key), "{address} {extra:?}: {err}");
    }
}
