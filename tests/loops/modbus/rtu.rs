//! `plant.modbus.transport = "rtu"` over a pseudo-terminal pair that
//! `balloon-daq --pty` opens and paces at the scene's baud
//! (config/rig-modbus-rtu.toml, 115 200 baud 8N1, the spec's 1.75 ms
//! silences): ILC-PD tracks through the line with either exchange as it does
//! through TCP, each exchange takes at least the line's own time, and the
//! recorded error is the readings'; a box killed mid-run is exit 5 with every
//! tick kept; a device that does not exist, a key the line cannot take, or
//! a unit no slave answers, is exit 2 naming the key.
//!
//! The loop runs at 51 Hz (the scene's `time_scale = 32`): two requests a
//! tick take about 10 ms on the line, and a stall of this VM is a tick or
//! two there (tests/loops/modbus.rs, [`super::SLOWED`]).

use super::common::bins::{spawn_launch, summary, Csv};
use super::common::scratch;
use super::{
    assert_disturbed, assert_error_is_the_readings, assert_judged, assert_kept_to_the_fault,
    assert_tracks_as_on_the_model, instance, kept_deadlines, late_periods, on_the_model, periods_pct, turn, Daq,
    BOX_PRIORITY, PATIENT,
};
use crate::common;
use std::path::{Path, PathBuf};

const RTU_SCENE: &str = "config/rig-modbus-rtu.toml";

/// A box on a new pseudo-terminal, linked at `dir/line`, for the RTU scene
/// with `sets` (as the plant gets them) and `extra` arguments; and the
/// plant's `--set` for that device.
fn rtu_box(dir: &Path, sets: &[&str], extra: &[&str]) -> (Daq, PathBuf, String) {
    let link = dir.join("line");
    let daq = Daq::serve(dir, RTU_SCENE, &["--pty", link.to_str().unwrap()], sets, extra);
    assert!(daq.address.starts_with("/dev/"), "the box's device: {}", daq.address);
    let device = format!("plant.modbus.serial.device=\"{}\"", link.display());
    (daq, link, device)
}

/// `balloon launch` of the RTU scene with `sets`, in the foreground: its
/// folder, summary and exit code.
fn launch_rtu(test: &str, sets: &[&str]) -> (PathBuf, std::process::Output) {
    let extra: Vec<&str> = sets.iter().flat_map(|s| ["--set", s]).collect();
    let (_, dir, out) = super::common::bins::launch(&format!("modbus-rtu-{test}"), RTU_SCENE, &extra);
    (dir, out)
}

/// The bytes of a tick's requests and answers at 115 200 baud 8N1 (10 bits a
/// byte), and the silences between frames (each request's, each answer's),
/// µs: what the line alone takes for an exchange, however fast the box.
fn line_time_us(exchange: &str) -> f64 {
    let (bytes, silences) = match exchange {
        // Function 23 writing 2 registers and reading 2: 17 + 9 bytes.
        "read-write" => (17.0 + 9.0, 1.0),
        // Function 16 (13 + 8 bytes), then 3 (8 + 9); the plant waits the
        // silence after the first answer before the second request.
        _ => (13.0 + 8.0 + 8.0 + 9.0, 3.0),
    };
    bytes * 10.0 / 115_200.0 * 1e6 + silences * 1750.0
}

#[test]
fn rtu_ilc_pd_tracks_through_a_paced_serial_line_with_either_exchange() {
    let _file = common::file_turn(module_path!());
    let _turn = turn();
    // Up to three runs each, until one completes, as the TCP test does:
    // every run records the error of its readings and ends cleanly or as a
    // device fault the VM's stalls explain.
    let (model_pd, model_steady) = on_the_model();
    for exchange in ["read-write", "separate"] {
        let set = format!("plant.modbus.exchange=\"{exchange}\"");
        let mut completed = false;
        for attempt in 1..=3 {
            let root = scratch(&format!("modbus-rtu-track-{exchange}-daq"));
            let truth = root.join("box.csv");
            let mut extra = vec!["--truth", truth.to_str().unwrap()];
            extra.extend(BOX_PRIORITY);
            let (mut daq, _link, device) = rtu_box(&root, &[&set, PATIENT], &extra);
            let (dir, out) = launch_rtu(&format!("track-{exchange}"), &[&set, PATIENT, &device]);
            daq.stop();
            let (s, code) = (summary(&dir), out.status.code());
            let ticks = s["ticks"].as_u64().unwrap();
            let trace = Csv::read(&dir.join("trace.csv"));
            assert_eq!(trace.rows.len() as u64, ticks + 1);
            assert_error_is_the_readings(&dir, &s);
            if code != Some(0) {
                assert_disturbed(exchange, &s, code);
                continue;
            }
            let pd = periods_pct(&s)[1];
            let (median, worst) = late_periods(&s);
            let true_median = assert_judged(&format!("RTU {exchange}"), &dir, &s, &truth).true_median;
            let dropped = s["driver"]["dropped_readings"].as_u64().unwrap();
            let p50_us = s["driver"]["request_ns"]["p50"].as_f64().unwrap() / 1e3;
            eprintln!(
                "RTU {exchange} at 51 Hz, run {attempt}: PD phase {pd:.2} % of A, periods 10–20 median {median:.2} %, \
                 worst {worst:.2} %, {dropped} of {ticks} ticks without a new reading, exchange p50 {p50_us:.0} µs \
                 (the line: {:.0} µs), lateness p99 {} ns; on the model: {model_pd:.2} %, {model_steady:.4} %",
                line_time_us(exchange),
                s["realtime"]["lateness_ns"]["p99"]
            );
            // The box paces the line: no exchange is faster than its bytes
            // at the baud and its silences (a lower bound the sleeps make
            // sure of; the upper is the VM's).
            assert!(
                p50_us >= 0.95 * line_time_us(exchange),
                "{exchange}: exchange p50 {p50_us} µs, the line alone takes {} µs",
                line_time_us(exchange)
            );
            assert_tracks_as_on_the_model(&format!("RTU {exchange}"), &s, model_pd, true_median);
            if kept_deadlines(&s) {
                assert!(median < 5.0, "{exchange}: median of periods 10–20 {median} % of A");
            }
            completed = true;
            break;
        }
        assert!(completed, "{exchange}: in three runs the VM never let the loop through");
    }
}

#[test]
fn an_rtu_box_killed_mid_run_ends_it_with_exit_5_and_every_tick_kept() {
    let _file = common::file_turn(module_path!());
    let _turn = turn();
    let root = scratch("modbus-rtu-kill");
    let (mut daq, link, device) = rtu_box(&root, &[PATIENT], &[]);
    let dir = scratch("modbus-rtu-kill-run");
    let instance = instance("modbus-rtu-kill");
    let mut launch = spawn_launch(
        &instance,
        &dir,
        &[
            "--scene",
            RTU_SCENE,
            "--set",
            &device,
            "--set",
            PATIENT,
            "--set",
            "run.duration=100000",
        ],
    );
    super::common::bins::await_trace_rows(&dir, 200);
    daq.kill();
    let status = launch.wait().unwrap();
    let s = summary(&dir);
    let error = s["error"].as_str().unwrap_or("");
    assert_eq!(status.code(), Some(5), "{error}");
    // The fault names the device as the scene gave it.
    assert!(error.contains(link.to_str().unwrap()), "{error}");
    assert_kept_to_the_fault(&dir, &s, 200);
    eprintln!("RTU box killed: {error}; driver at the end: {}", s["driver"]);
}

#[test]
fn serial_devices_and_keys_that_cannot_work_exit_2_naming_the_key() {
    let _file = common::file_turn(module_path!());
    let _turn = turn();
    let missing = scratch("modbus-rtu-bad").join("no-such-tty");
    let nowhere = format!("plant.modbus.serial.device=\"{}\"", missing.display());
    for (sets, key) in [
        (vec![nowhere.as_str()], "plant.modbus.serial.device"),
        (vec![nowhere.as_str(), "plant.modbus.unit=0"], "plant.modbus.unit"),
        (
            vec![nowhere.as_str(), "plant.modbus.serial.stop_bits=3"],
            "plant.modbus.serial.stop_bits",
        ),
        // 50 ms is not long enough for an answer at 300 baud.
        (
            vec![nowhere.as_str(), "plant.modbus.serial.baud=300"],
            "plant.modbus.timeout",
        ),
        (vec!["plant.modbus.transport=\"tcp\""], "plant.modbus.serial"),
    ] {
        assert_refused(&sets, key);
    }
    // A box that is slave 1: unit 2 gets no answer, which the plant says
    // is the unit (or the line's settings), not the sensor's register.
    let (_daq, _link, device) = rtu_box(&scratch("modbus-rtu-bad-daq"), &[], &[]);
    assert_refused(&[device.as_str(), "plant.modbus.unit=2"], "plant.modbus.unit");
}

/// `balloon launch` of the RTU scene with `sets` is exit 2, its last line
/// naming `key`.
fn assert_refused(sets: &[&str], key: &str) {
    let (_, out) = launch_rtu("bad", sets);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{sets:?}: {err}");
    let last = err.trim_end().lines().last().unwrap_or("");
    assert!(last.contains(key), "{sets:?}: {err}");
    assert!(!err.contains("panicked"), "{sets:?}: {err}");
}
