//! `plant.driver = "modbus"` against a real Modbus TCP server: `balloon-daq`
//! (tokio-modbus's server, plant/src/daq_emulator.rs) laid out as a LabJack
//! T7, with the balloon model integrated on the wall clock behind its
//! registers. A closed ILC-PD loop through the registers at 823 Hz (the
//! rig scene's real-time scheduling, the box at a priority above it) with
//! either exchange, compared with the same loop on the model driver, its
//! recorded error recomputed from the driver's log; the server killed
//! mid-run (exit 5, the fault recorded, the trace kept); a slow server
//! (late readings counted, the loop survives); and the addresses and
//! registers that cannot work (exit 2, one line naming the key).

mod common;
#[path = "modbus/rtu.rs"]
mod rtu;

use common::bins::{instance, run, summary, Csv};
use common::scratch;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SCENE: &str = "config/rig-modbus-labjack.toml";

/// The DAQ box answers function 23, so that a tick takes one round trip:
/// with two (the LabJack's write, then read) the loop at 1.6 kHz gets a
/// reading every 1.3 ticks on this machine (docs/drivers.md).
const ONE_ROUND_TRIP: &str = "plant.modbus.exchange=\"read-write\"";

/// The loop at 51 Hz, the balloon slowed with it (a 19 ms tick). At the
/// balloon's own time scale (1.6 kHz, benches/modbus.sh) a stall of this VM
/// (tens of ms, some minutes and not others) holds the box's input for
/// dozens of ticks and throws λ1 out of the sensor's range in a third of
/// the runs or more; at 206 Hz it still did in a busy quarter of an hour
/// (4 runs in 6); at 51 Hz the same stall is a tick or two.
const SLOWED: &str = "realtime.time_scale=32";

/// A rig's rate: the loop at 823 Hz (a 1.2 ms tick), the balloon at half
/// its own speed. The rig scene's keys run both loops at SCHED_FIFO 80 on
/// CPUs of their own, which is what lets the VM's stalls pass them by
/// (docs/loop-bench.md); at the normal scheduler this rate lost 10 runs in
/// 12 in a busy quarter of an hour.
const RIG_RATE: &str = "realtime.time_scale=2";

/// With [`RIG_RATE`]: 20 ms a request (16 ticks) before it counts as timed
/// out, not the LabJack scene's 5 ms (4 ticks).
const RIG_PATIENT: &str = "plant.modbus.timeout=0.02";

/// The box's own priority, above the loop's: hardware does not slow down
/// when the PC is busy, and the box in software stands in for it.
const BOX_PRIORITY: [&str; 2] = ["--priority", "90"];

/// With [`SLOWED`]: 100 ms a request before it counts as timed out (five
/// ticks), not the LabJack scene's 5 ms, which a stall of this VM exceeds
/// three times in a row now and then.
const PATIENT: &str = "plant.modbus.timeout=0.1";

/// The tests take turns: each runs a server, a plant and a controller on
/// the wall clock, and two cores do not hold two such loops at 1.6 kHz.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

/// A DAQ server, killed when the test ends however it ends.
struct Daq {
    child: Child,
    address: String,
}

impl Daq {
    /// A box for the scene with `sets` (as the plant gets them), and
    /// `extra` arguments of `balloon-daq`.
    fn start(dir: &Path, sets: &[&str], extra: &[&str]) -> Self {
        Self::serve(dir, SCENE, &["--listen", "127.0.0.1:0"], sets, extra)
    }

    /// A box for `scene` served `at` (`--listen ADDRESS`, or `--pty LINK`:
    /// then `address` is the serial device its ready file names).
    fn serve(dir: &Path, scene: &str, at: &[&str], sets: &[&str], extra: &[&str]) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let ready = dir.join("daq.ready");
        let _ = std::fs::remove_file(&ready);
        let mut command = Command::new(common::bins::bin("balloon-daq"));
        command
            .args(["--scene", scene, "--ready", ready.to_str().unwrap()])
            .args(at);
        for set in sets {
            command.args(["--set", set]);
        }
        let child = command
            .args(extra)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("balloon-daq runs");
        let mut daq = Self {
            child,
            address: String::new(),
        };
        let started = Instant::now();
        while daq.address.is_empty() {
            if let Ok(Some(status)) = daq.child.try_wait() {
                panic!("the DAQ box ended before listening: {status}");
            }
            assert!(
                started.elapsed() < Duration::from_secs(30),
                "the DAQ box did not start in 30 s"
            );
            std::thread::sleep(Duration::from_millis(20));
            // Written whole once the box listens: its address, a newline.
            let text = std::fs::read_to_string(&ready).unwrap_or_default();
            if text.ends_with('\n') {
                daq.address = text.trim().to_string();
            }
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

/// A whole run of the scene with `sets` against a server started for it
/// with `daq_args`: its folder, summary and exit code.
fn run_against(test: &str, sets: &[&str], daq_args: &[&str]) -> (PathBuf, serde_json::Value, Option<i32>) {
    let daq = Daq::start(&scratch(&format!("modbus-{test}-daq")), sets, daq_args);
    let extra: Vec<&str> = sets.iter().flat_map(|s| ["--set", s]).collect();
    let (dir, out) = launch(test, &daq.address, &extra);
    let s = summary(&dir);
    (dir, s, out.status.code())
}

/// A run the VM disturbed may end only as a device fault (exit 5): a stall
/// of tens of ms holds the balloon's input that long and λ1 leaves the
/// sensor's range, or the box does not answer in time.
fn assert_disturbed(test: &str, s: &serde_json::Value, code: Option<i32>) {
    let error = s["error"].as_str().unwrap_or("");
    assert_eq!(code, Some(5), "{test}: {error}");
    assert!(
        error.contains("stretch_range") || error.contains("requests in a row"),
        "{test}: {error}"
    );
    assert!(!kept_deadlines(s), "{test}: {error}, with the deadlines kept");
    eprintln!("{test}: stopped by the VM's stalls: {error}");
}

/// Whether the loop kept its deadlines, by its own record: the plant woke
/// within half a tick of each tick (p99) and never applied the safe voltage.
/// A DAQ box runs on the wall clock, so a VM that stalls the loop stalls the
/// balloon's input: this VM does, for milliseconds at a time, in some
/// minutes and not in others (lateness p99 17–240 µs in quiet ones,
/// 2.9–4 ms in busy ones, with the same build).
fn kept_deadlines(s: &serde_json::Value) -> bool {
    let period_ns = s["realtime"]["period_seconds"].as_f64().unwrap() * 1e9;
    let p99 = s["realtime"]["lateness_ns"]["p99"].as_f64().unwrap();
    p99 < 0.5 * period_ns && s["served"]["safe"].as_u64() == Some(0)
}

/// The percentage of A of each period's worst error, from summary.json.
fn periods_pct(s: &serde_json::Value) -> Vec<f64> {
    let a = s["amplitude"].as_f64().unwrap();
    s["period_max_error"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_f64().unwrap() / a * 100.0)
        .collect()
}

/// The median and the worst of periods 10–20's errors, % of A: a stall of
/// the box spoils the period it falls in, and the median is the measure of
/// the tracking that does not hang on where the stalls fell.
fn late_periods(s: &serde_json::Value) -> (f64, f64) {
    let mut late = periods_pct(s)[9..20].to_vec();
    late.sort_by(f64::total_cmp);
    (late[late.len() / 2], late[late.len() - 1])
}

/// ILC-PD on the model driver, in real time: what the loop through the
/// registers is measured against (PD phase, % of A; steady error, % of A).
fn on_the_model() -> (f64, f64) {
    let (_, dir, out) = common::bins::launch(
        "modbus-track-model",
        "config/rig-realtime-g5.toml",
        &["--set", "control.derivative=\"estimated\""],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    (periods_pct(&s)[1], s["steady_max_error_pct"].as_f64().unwrap())
}

/// Every tick's recorded error, recomputed from what the driver logged (the
/// decoded register and when the box took it) with the paper's reference
/// λ1d = λ_eq + A·sin(Ω·t): the error in the trace is the balloon's at the
/// instant measured, not the reading's against a later reference.
fn assert_error_is_the_readings(dir: &Path, s: &serde_json::Value) {
    let (a, lambda_eq) = (s["amplitude"].as_f64().unwrap(), s["lambda_eq"].as_f64().unwrap());
    let (omega, t0) = (
        s["scene"]["load"]["omega"].as_f64().unwrap(),
        s["time_unit_seconds"].as_f64().unwrap(),
    );
    let log = Csv::read(&dir.join("driver.csv"));
    let trace = Csv::read(&dir.join("trace.csv"));
    let (at, stretch, error) = (log.column("read_time_s"), log.column("stretch"), trace.column("error"));
    assert_eq!(at.len(), error.len());
    for n in 0..error.len() {
        let expected = lambda_eq + a * (omega * at[n] / t0).sin() - stretch[n];
        assert!(
            (error[n] - expected).abs() < 1e-9,
            "tick {n}: recorded error {}, the reading's {expected}",
            error[n]
        );
    }
}

#[test]
fn at_823_hz_ilc_pd_tracks_through_the_registers_with_either_exchange() {
    let _turn = turn();
    // The LabJack scene at 823 Hz ([`RIG_RATE`]; its own 1.6 kHz is
    // benches/modbus.sh's), through either exchange (function 23 in one
    // round trip, or 16 then 3), the box at [`BOX_PRIORITY`].
    // Up to three runs each, until one completes: every run, whatever the
    // VM did, records the error of its readings and ends cleanly or as a
    // device fault the VM's stalls explain; the tight bound is for a run
    // whose loop kept its deadlines.
    let (model_pd, model_steady) = on_the_model();
    for exchange in ["read-write", "separate"] {
        let set = format!("plant.modbus.exchange=\"{exchange}\"");
        let mut completed = false;
        for attempt in 1..=3 {
            let (dir, s, code) = run_against(
                &format!("track-{exchange}"),
                &[&set, RIG_RATE, RIG_PATIENT],
                &BOX_PRIORITY,
            );
            let ticks = s["ticks"].as_u64().unwrap();
            let trace = Csv::read(&dir.join("trace.csv"));
            // A row for every integrated tick and T = 0's, however it ended.
            assert_eq!(trace.rows.len() as u64, ticks + 1);
            assert_error_is_the_readings(&dir, &s);
            if code != Some(0) {
                assert_disturbed(exchange, &s, code);
                continue;
            }
            let periods = periods_pct(&s);
            let pd = periods[1];
            let (median, worst) = late_periods(&s);
            let dropped = s["driver"]["dropped_readings"].as_u64().unwrap();
            eprintln!(
                "{exchange} at 823 Hz, run {attempt}: PD phase {pd:.2} % of A, periods 10–20 median {median:.2} %, \
                 worst {worst:.2} %, {dropped} of {ticks} ticks without a new reading, lateness p99 {} ns, \
                 exchange {}; on the model: {model_pd:.2} %, {model_steady:.4} %",
                s["realtime"]["lateness_ns"]["p99"], s["driver"]["request_ns"]
            );
            // PD alone does what it does on the model: the registers carry
            // λ1 and the volts at their scale (a wrong gain, map or word
            // order moves it far or trips the sensor's range). Measured
            // 44.5–46.7 % of A against 45.5 % on the model, busy VM or not.
            assert!(
                (0.9 * model_pd..1.15 * model_pd).contains(&pd),
                "{exchange}: PD phase {pd} % of A, {model_pd} % on the model"
            );
            if kept_deadlines(&s) {
                // Learning takes it to a few % of A, not to the model's
                // 0.10 %: the reading's instant is known to half a round trip
                // (0.05–0.1 ms: A·Ω·δ is 0.6 % of A at 1.6 kHz), the setpoint
                // reaches the box 0.1–0.3 ms into the tick, and some ticks
                // get no new reading, at random, which no period repeats.
                // Measured in runs that kept their deadlines: the median of
                // periods 10–20 at 1.29–1.35 % of A at 206–823 Hz with either
                // exchange (benches/modbus.sh); here at 823 Hz with the rig
                // keys 1.29–1.30 %, one tick in 2000 without a new reading,
                // while another build kept the machine busy.
                assert!(median < 5.0, "{exchange}: median of periods 10–20 {median} % of A");
                assert!(
                    dropped * 10 <= ticks,
                    "{exchange}: {dropped} of {ticks} ticks without a new reading"
                );
            }
            // Busy or not, learning works through the registers: it at
            // least halves the PD phase's error (measured at 206 Hz on a busy
            // VM: to 1/35–0.30 of it, the median of periods 10–20 at
            // 1.3–13.4 % of A).
            assert!(
                median < pd / 2.0,
                "{exchange}: {median} % of A after learning, {pd} % before"
            );
            completed = true;
            break;
        }
        assert!(completed, "{exchange}: in three runs the VM never let the loop through");
    }
}
#[test]
fn a_server_killed_mid_run_ends_it_with_exit_5_and_the_trace_kept() {
    let _turn = turn();
    let root = scratch("modbus-kill");
    let mut daq = Daq::start(&root, &[ONE_ROUND_TRIP, SLOWED, PATIENT], &[]);
    let dir = scratch("modbus-kill-run");
    let instance = instance("modbus-kill");
    let set = format!("plant.modbus.address=\"{}\"", daq.address);
    let mut launch = common::bins::spawn_launch(
        &instance,
        &dir,
        &[
            "--scene",
            SCENE,
            "--set",
            &set,
            "--set",
            ONE_ROUND_TRIP,
            "--set",
            SLOWED,
            "--set",
            PATIENT,
            "--set",
            "run.duration=100000",
        ],
    );
    common::bins::await_trace_rows(&dir, 500);
    daq.kill();
    let status = launch.wait().unwrap();
    let s = summary(&dir);
    let error = s["error"].as_str().unwrap_or("");
    assert_eq!(status.code(), Some(5), "{error}");
    assert!(error.contains(&daq.address), "{error}");
    // Everything up to the fault is kept: a row per tick run, in both files.
    let trace = Csv::read(&dir.join("trace.csv"));
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    assert!(trace.rows.len() >= 500, "{} rows", trace.rows.len());
    assert!(
        (ticks..=ticks + 1).contains(&trace.rows.len()),
        "{} rows, {ticks} ticks",
        trace.rows.len()
    );
    let log = Csv::read(&dir.join("driver.csv"));
    assert_eq!(log.rows.len(), trace.rows.len());
    eprintln!("killed: {error}; driver at the end: {}", s["driver"]);
}

#[test]
fn a_slow_server_gives_dropped_readings_and_the_loop_goes_on() {
    let _turn = turn();
    // At 51 Hz (a 19 ms tick), every 100th reading answered 45 ms late
    // (within the 100 ms plant.modbus.timeout set here, two ticks and more
    // past the tick): two ticks or more without a new one, about 20 times in
    // the run.
    // Up to three runs: one the VM disturbed may end as a device fault.
    let (dir, s) = (1..=3)
        .find_map(|_| {
            let (dir, s, code) = run_against(
                "slow",
                &[ONE_ROUND_TRIP, SLOWED, PATIENT],
                &["--slow-every", "100", "--slow-ms", "45"],
            );
            if code == Some(0) {
                return Some((dir, s));
            }
            assert_disturbed("slow", &s, code);
            None
        })
        .expect("in three runs the VM never let the loop through");
    let dropped = s["driver"]["dropped_readings"].as_u64().unwrap();
    let pct = s["steady_max_error_pct"].as_f64().unwrap();
    // Stalls: two or more ticks in a row without a new reading, which the
    // link alone rarely gives at this rate.
    let flags = Csv::read(&dir.join("driver.csv")).column("dropped");
    let stalls = flags.split(|&d| d == 0.0).filter(|run| run.len() >= 2).count();
    eprintln!("slow server: {stalls} stalls, {dropped} ticks without a new reading, {pct:.2} % of A");
    assert!(stalls >= 10, "{stalls} stalls");
    assert_eq!(flags.iter().filter(|&&d| d == 1.0).count() as u64, dropped);
    // It survives: no fault, no divergence, every tick recorded. It does not
    // track well, and how well depends on the VM as much as on the stalls:
    // each is a disturbance at a random phase that learning cannot
    // anticipate. Measured 19–41 stalls and 8–130 % of A (1.4–2.6 % without).
    assert_eq!(s["diverged"], serde_json::Value::Bool(false));
    let ticks = s["ticks"].as_u64().unwrap();
    assert_eq!(flags.len() as u64, ticks + 1);
}

#[test]
fn addresses_and_registers_that_cannot_work_exit_2_naming_the_key() {
    let _turn = turn();
    let root = scratch("modbus-bad");
    let daq = Daq::start(&root, &[], &[]);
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
            // AIN0 is a float: read as one unsigned register it is its high
            // word, 16 000 and more, far outside any stretch.
            vec!["--set", "plant.modbus.sensor.format=\"u16\""],
            "plant.modbus.sensor",
        ),
        (
            daq.address.as_str(),
            vec!["--set", "run.mode=\"lockstep\""],
            "plant.driver",
        ),
        (
            daq.address.as_str(),
            vec!["--set", ONE_ROUND_TRIP, "--set", "plant.modbus.sensor.kind=\"input\""],
            "plant.modbus.exchange",
        ),
    ] {
        let (_, out) = launch("bad", address, &extra);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{address} {extra:?}: {err}");
        let last = err.trim_end().lines().last().unwrap_or("");
        assert!(last.contains(key), "{address} {extra:?}: {err}");
    }
}
