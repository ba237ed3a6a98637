//! `plant.driver = "modbus"` against a real Modbus TCP server: `balloon-daq`
//! (tokio-modbus's server, daq/) laid out as a LabJack
//! T7, with the balloon model integrated on the wall clock behind its
//! registers. A closed ILC-PD loop through the registers at 823 Hz (the
//! rig scene's real-time scheduling, the box at a priority above it) with
//! either exchange, compared with the same loop on the model driver, its
//! recorded error recomputed from the driver's log, and its true error
//! judged against the box's own record of its balloon (`balloon truth`,
//! itself checked against the box's readings); the box's own clock
//! stamping the readings, through a crystal 200 ppm fast; the server killed
//! mid-run (exit 5, the fault recorded, the trace kept); a slow server
//! (late readings counted, the loop survives); and the addresses and
//! registers that cannot work (exit 2, one line naming the key).

use crate::common;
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

    /// Stop the box as a user does (SIGTERM): it flushes its truth record
    /// and ends with 0.
    fn stop(&mut self) {
        let pid = i32::try_from(self.child.id()).unwrap();
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
        let started = Instant::now();
        let status = loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                break status;
            }
            assert!(started.elapsed() < Duration::from_secs(30), "the box ignored SIGTERM");
            std::thread::sleep(Duration::from_millis(10));
        };
        assert!(status.success(), "the box stopped with {status}");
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
/// with `daq_args`, recording its truth: the run's folder, summary and exit
/// code, and the box's record (stopped and flushed once the run ended).
fn run_against(test: &str, sets: &[&str], daq_args: &[&str]) -> (PathBuf, serde_json::Value, Option<i32>, PathBuf) {
    let root = scratch(&format!("modbus-{test}-daq"));
    let truth = root.join("box.csv");
    let mut args = vec!["--truth", truth.to_str().unwrap()];
    args.extend(daq_args);
    let mut daq = Daq::start(&root, sets, &args);
    let extra: Vec<&str> = sets.iter().flat_map(|s| ["--set", s]).collect();
    let (dir, out) = launch(test, &daq.address, &extra);
    daq.stop();
    let s = summary(&dir);
    (dir, s, out.status.code(), truth)
}

/// `balloon truth --json` of a run against its box's record.
fn judge(dir: &Path, truth: &Path) -> serde_json::Value {
    let out = run(
        "balloon",
        &[
            "truth",
            "--run",
            dir.to_str().unwrap(),
            "--box",
            truth.to_str().unwrap(),
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        std::fs::read_to_string(dir.join("truth.json"))
            .map(|t| serde_json::from_str::<serde_json::Value>(&t).unwrap())
            .ok(),
        Some(j.clone())
    );
    j
}

/// Each of the first 20 periods' worst true error, % of A, computed here
/// from the box's `read` rows alone (the balloon's λ1 when each reading was
/// taken, against the reference at that instant placed on the run's clock),
/// not from the steps `balloon truth` interpolates at the ticks: an
/// independent computation of the same figures at other instants.
fn true_periods_at_the_readings(s: &serde_json::Value, truth: &Path) -> [f64; 20] {
    let (a, lambda_eq) = (s["amplitude"].as_f64().unwrap(), s["lambda_eq"].as_f64().unwrap());
    let omega = s["scene"]["load"]["omega"].as_f64().unwrap();
    let tick = s["scene"]["run"]["tick"].as_f64().unwrap();
    let origin = s["realtime"]["origin_monotonic_ns"].as_u64().unwrap() as f64;
    let ns_per_unit = s["realtime"]["period_seconds"].as_f64().unwrap() / tick * 1e9;
    let period = std::f64::consts::TAU / omega;
    let text = std::fs::read_to_string(truth).unwrap();
    let mut worst = [0.0f64; 20];
    for row in text.lines().filter(|l| l.starts_with("read,")) {
        let cols: Vec<&str> = row.split(',').collect();
        let t = (cols[1].parse::<f64>().unwrap() - origin) / ns_per_unit;
        let k = (t / period).floor();
        if (0.0..20.0).contains(&k) {
            let e = lambda_eq + a * (omega * t).sin() - cols[3].parse::<f64>().unwrap();
            worst[k as usize] = worst[k as usize].max(100.0 * e.abs() / a);
        }
    }
    worst
}

/// The share of each of the first 20 periods' ticks that went without a
/// new reading, from driver.csv's flags.
fn dropped_by_period(dir: &Path, s: &serde_json::Value) -> [f64; 20] {
    let omega = s["scene"]["load"]["omega"].as_f64().unwrap();
    let tick = s["scene"]["run"]["tick"].as_f64().unwrap();
    let ticks_per_period = std::f64::consts::TAU / omega / tick;
    let mut dropped = [0.0; 20];
    let flags = Csv::read(&dir.join("driver.csv")).column("dropped");
    for (n, flag) in flags.iter().enumerate() {
        let k = (n as f64 / ticks_per_period).floor() as usize;
        if k < 20 && *flag != 0.0 {
            dropped[k] += 1.0;
        }
    }
    dropped.map(|n| n / ticks_per_period)
}

/// Periods counted from 1, as the docs count them.
fn numbered(periods: &[usize]) -> Vec<usize> {
    periods.iter().map(|k| k + 1).collect()
}

/// The median of `periods`' figures among `pct` (% of A).
fn median_of(pct: &[f64], periods: &[usize]) -> f64 {
    let mut w: Vec<f64> = periods.iter().map(|&k| pct[k]).collect();
    w.sort_by(f64::total_cmp);
    w[w.len() / 2]
}

/// `balloon truth`'s figures of a completed run, as [`assert_judged`]
/// checked them.
struct Judged {
    /// The median of periods 10–20's worst true error, % of A.
    true_median: f64,
    /// Each period's worst true error, % of A.
    true_pct: Vec<f64>,
    /// The stamping error's worst, µs.
    worst_stamp_us: f64,
    /// Periods 10–20 whose readings cover their ticks (from 0): at most 5 %
    /// of their ticks went without a new reading.
    covered: Vec<usize>,
}

/// What `balloon truth` says of a completed run, checked against what the
/// run and the box recorded.
fn assert_judged(test: &str, dir: &Path, s: &serde_json::Value, truth: &Path) -> Judged {
    let j = judge(dir, truth);
    let (median, sensed) = (
        j["true_error"]["median_10_20_pct"].as_f64().unwrap(),
        j["sensed_error"]["median_10_20_pct"].as_f64().unwrap(),
    );
    // The judge's figures, from the box's steps at the ticks, and this
    // test's, from its readings, over the periods 10–20 whose readings
    // cover their ticks (at most 5 % of them dropped): their medians
    // measured 0.001–0.005 % of A apart, quiet or beside stress-ng. Placing
    // the box's record a tick off on the run's clock moves them by A·Ω·tick,
    // 6 %. A period a stall fell in is left out: its worst error may be
    // where there was no reading (300 ms of the VM beside stress-ng: two
    // periods without one, 36 and 71 % of A at the ticks).
    let at_the_readings = true_periods_at_the_readings(s, truth);
    let at_the_ticks: Vec<f64> = j["true_error"]["period_max_error_pct"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let dropped_in = dropped_by_period(dir, s);
    let covered: Vec<usize> = (9..20).filter(|&k| dropped_in[k] <= 0.05).collect();
    assert!(
        !covered.is_empty(),
        "{test}: every one of periods 10–20 lost more than 5 % of its readings: {dropped_in:?}"
    );
    let (judged, independent) = (
        median_of(&at_the_ticks, &covered),
        median_of(&at_the_readings, &covered),
    );
    assert!(
        (judged - independent).abs() < 0.05,
        "{test}: over periods {:?}, true median {judged} % of A at the ticks, {independent} % at the readings",
        numbered(&covered)
    );
    // The sensed figure is the run's own.
    assert_eq!(sensed, late_periods(s).0, "{test}");
    // Every fresh reading is in the box's record, by its value bit for bit
    // (the box logs the words it served as the driver decodes them).
    assert_eq!(
        j["stamping"]["matched"], j["stamping"]["readings"],
        "{test}: {}",
        j["stamping"]
    );
    let tick_us = j["tick_us"].as_f64().unwrap();
    let stamp = &j["stamping"]["error"];
    // A reading's stamp is where the box took it to a few µs (measured
    // p50 5–9 µs of a 1215 µs tick); one a tick off would be 1215.
    assert!(stamp["p50_abs_us"].as_f64().unwrap() < 0.1 * tick_us, "{test}: {stamp}");
    // Every setpoint that did not land is one the I/O thread was behind
    // for: a stall of k ticks (of the VM, the box or the thread) leaves k
    // ticks without a new reading and k − 1 setpoints superseded. Tick 0's
    // reading is always dropped (the thread has none yet) and the last
    // setpoint may never land (the run ends): the two offset each other.
    // Measured not landed against dropped: 1/1, 12/12, 1/2 quiet; 148/150,
    // 83/87, 68/68, 55/56 beside stress-ng --cpu 2 --vm 1, where from 1 % to
    // 7.4 % of the setpoints did not land (1919 of 2000 landed on a busy CI
    // machine, a run that still completed). A driver that wrote every other
    // setpoint, or a judge that matched them to the wrong tick, fails both.
    let (landed, ticks, dropped) = (
        j["input"]["landed"].as_u64().unwrap(),
        j["input"]["ticks"].as_u64().unwrap(),
        s["driver"]["dropped_readings"].as_u64().unwrap(),
    );
    assert!(
        ticks - landed <= dropped,
        "{test}: {landed} of {ticks} setpoints landed, yet only {dropped} ticks went without a new reading"
    );
    assert!(landed * 4 > ticks * 3, "{test}: {landed} of {ticks} setpoints landed");
    // They land after their tick was due, within it (measured p50 95–120 µs).
    let delay = j["input"]["delay"]["p50_abs_us"].as_f64().unwrap();
    assert!((0.0..0.5 * tick_us).contains(&delay), "{test}: {}", j["input"]);
    eprintln!(
        "{test}: true {median:.3} % of A, sensed {sensed:.3} %; over periods {:?}, {judged:.3} % at the ticks, \
         {independent:.3} % at the readings; stamping {stamp}; input {}",
        numbered(&covered),
        j["input"]["delay"]
    );
    Judged {
        true_median: median,
        true_pct: at_the_ticks,
        worst_stamp_us: stamp["max_abs_us"].as_f64().unwrap(),
        covered,
    }
}

/// The sensed figure is the true one but for the stamps' errors, and by no
/// more than they account for. A reading y stamped s but taken at t has the
/// sensed error ref(s) − y and the true one ref(t) − y, so they differ by at
/// most |ref'|·|s − t| ≤ A·Ω·|s − t|: 100·Ω·|s − t| in % of A, for each
/// period's worst and so for their median. 0.1 % of A more covers the true
/// figure's being taken at the ticks and a reading near a period's edge.
/// A bound from the run's own worst stamp, not a fixed one: one round trip
/// a VM stalls 200 µs moves a period's worst by 1 % of A at 823 Hz
/// (measured: sensed 0.37 %, true 0.13 %, worst stamp 205 µs, on a busy CI
/// machine), where a quiet run's stamps keep it within 0.03–0.08 %. A sensed
/// error against the wrong reference (a tick off: 6 % of A) fails it.
/// Over the periods whose readings cover their ticks: where a stall left
/// ticks without a reading, the sensed error holds the last one's while the
/// balloon goes its own way (beside stress-ng: sensed 6.8 % of A, true
/// 7.9 % over all of periods 10–20, with the stamps within 18 µs).
fn assert_sensed_is_the_truth_but_for_the_stamps(test: &str, s: &serde_json::Value, judged: &Judged) {
    let omega = s["scene"]["load"]["omega"].as_f64().unwrap();
    let tick = s["scene"]["run"]["tick"].as_f64().unwrap();
    let us_per_unit = s["realtime"]["period_seconds"].as_f64().unwrap() / tick * 1e6;
    let worst_stamp_us = judged.worst_stamp_us;
    let bound = 0.1 + 100.0 * omega * worst_stamp_us / us_per_unit;
    let periods = &judged.covered;
    let (sensed, truth) = (
        median_of(&periods_pct(s), periods),
        median_of(&judged.true_pct, periods),
    );
    assert!(
        (sensed - truth).abs() < bound,
        "{test}: over periods {:?}, sensed {sensed} % of A, true {truth} %, more apart than the worst stamp \
         ({worst_stamp_us} µs) allows: {bound} %",
        numbered(periods)
    );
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
    let pct = periods_pct(s);
    let late: Vec<usize> = (9..20).collect();
    (median_of(&pct, &late), pct[9..20].iter().copied().fold(0.0, f64::max))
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

/// What a completed run through the box must show, TCP or RTU: PD alone
/// does what it does on the model (the registers carry λ1 and the volts at
/// their scale: a wrong gain, map or word order moves it far or trips the
/// sensor's range; measured 44.5–46.7 % of A against 45.5 %, busy VM or
/// not); learning at least halves the PD phase's error, busy or not
/// (measured at 206 Hz on a busy VM: to 1/35–0.30 of it); and a run whose
/// loop kept its deadlines takes the balloon's true error to about the
/// model's 0.10 % (measured true medians 0.10–0.15 % of A at 823 Hz through
/// TCP, 0.075–0.093 % at 51 Hz through RTU; 0.55 % in one run a 2 ms stall
/// of the VM hit: the law keeps a disturbance it learned for some periods,
/// config/rig-realtime-g5.toml; 1.26 % with the scene's former filters,
/// q_filter 3 and learning gain 0.5) with at most a tenth of the ticks
/// without a new reading.
fn assert_tracks_as_on_the_model(test: &str, s: &serde_json::Value, model_pd: f64, true_median: f64) {
    let pd = periods_pct(s)[1];
    let (median, _) = late_periods(s);
    assert!(
        (0.9 * model_pd..1.15 * model_pd).contains(&pd),
        "{test}: PD phase {pd} % of A, {model_pd} % on the model"
    );
    if kept_deadlines(s) {
        assert!(
            true_median < 1.0,
            "{test}: true median of periods 10–20 {true_median} % of A"
        );
        let (dropped, ticks) = (
            s["driver"]["dropped_readings"].as_u64().unwrap(),
            s["ticks"].as_u64().unwrap(),
        );
        assert!(
            dropped * 10 <= ticks,
            "{test}: {dropped} of {ticks} ticks without a new reading"
        );
    }
    assert!(
        median < pd / 2.0,
        "{test}: {median} % of A after learning, {pd} % before"
    );
}

#[test]
fn at_823_hz_ilc_pd_tracks_through_the_registers_with_either_exchange() {
    let _file = common::file_turn(module_path!());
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
            let (dir, s, code, truth) = run_against(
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
            let judged = assert_judged(exchange, &dir, &s, &truth);
            let dropped = s["driver"]["dropped_readings"].as_u64().unwrap();
            eprintln!(
                "{exchange} at 823 Hz, run {attempt}: PD phase {pd:.2} % of A, periods 10–20 median {median:.2} %, \
                 worst {worst:.2} %, {dropped} of {ticks} ticks without a new reading, lateness p99 {} ns, \
                 exchange {}; on the model: {model_pd:.2} %, {model_steady:.4} %",
                s["realtime"]["lateness_ns"]["p99"], s["driver"]["request_ns"]
            );
            assert_tracks_as_on_the_model(exchange, &s, model_pd, judged.true_median);
            assert_sensed_is_the_truth_but_for_the_stamps(exchange, &s, &judged);
            completed = true;
            break;
        }
        assert!(completed, "{exchange}: in three runs the VM never let the loop through");
    }
}
#[test]
fn the_box_clock_stamps_each_reading_where_the_box_took_it_through_a_crystal_200_ppm_fast() {
    let _file = common::file_turn(module_path!());
    let _turn = turn();
    // The box's clock in the two registers after AIN0's, counting 40 MHz as
    // a T7's CORE_TIMER does, but 200 ppm fast: unmapped, its stamps would
    // drift 0.5 ms (0.4 tick) over the run; mapped with offset and drift from
    // the fastest exchanges, they stay within a few µs of the box's instants
    // however long each round trip took (measured worst 11–32 µs; the
    // midpoint of each round trip, without the clock: 80–260 µs).
    let clock = "plant.modbus.clock={register = 2, hz = 40e6}";
    let (dir, s, truth) = (1..=3)
        .find_map(|_| {
            let (dir, s, code, truth) = run_against(
                "clock",
                &[ONE_ROUND_TRIP, RIG_RATE, RIG_PATIENT, clock],
                &[BOX_PRIORITY[0], BOX_PRIORITY[1], "--clock-ppm", "200"],
            );
            if code == Some(0) {
                return Some((dir, s, truth));
            }
            assert_disturbed("clock", &s, code);
            None
        })
        .expect("in three runs the VM never let the loop through");
    let judged = assert_judged("clock", &dir, &s, &truth);
    let (true_median, worst_stamp) = (judged.true_median, judged.worst_stamp_us);
    let tick_us = s["realtime"]["period_seconds"].as_f64().unwrap() * 1e6;
    assert!(
        worst_stamp < 0.1 * tick_us,
        "worst stamp {worst_stamp} µs of a {tick_us} µs tick"
    );
    // The driver found the crystal's error (measured 199.6–200.4 ppm).
    let drift = s["driver"]["box_clock_drift_ppm"]
        .as_f64()
        .expect("the box clock was fitted");
    assert!(
        (drift - 200.0).abs() < 20.0,
        "fitted {drift} ppm for a box 200 ppm fast"
    );
    if kept_deadlines(&s) {
        // Measured 0.096–0.104 % of A true.
        assert!(true_median < 1.0, "true median {true_median} % of A");
    }
    // Measured sensed 0.03 % above the true figure.
    assert_sensed_is_the_truth_but_for_the_stamps("clock", &s, &judged);
}

#[test]
fn a_server_killed_mid_run_ends_it_with_exit_5_and_the_trace_kept() {
    let _file = common::file_turn(module_path!());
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
    assert_kept_to_the_fault(&dir, &s, 500);
    eprintln!("killed: {error}; driver at the end: {}", s["driver"]);
}

/// Everything up to a device fault is kept: a row per tick run (and
/// T = 0's), at least `rows` of them, in trace.csv and driver.csv alike.
fn assert_kept_to_the_fault(dir: &Path, s: &serde_json::Value, rows: usize) {
    let trace = Csv::read(&dir.join("trace.csv"));
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    assert!(trace.rows.len() >= rows, "{} rows", trace.rows.len());
    assert!(
        (ticks..=ticks + 1).contains(&trace.rows.len()),
        "{} rows, {ticks} ticks",
        trace.rows.len()
    );
    let log = Csv::read(&dir.join("driver.csv"));
    assert_eq!(log.rows.len(), trace.rows.len());
}

#[test]
fn a_slow_server_gives_dropped_readings_and_the_loop_goes_on() {
    let _file = common::file_turn(module_path!());
    let _turn = turn();
    // At 51 Hz (a 19 ms tick), every 100th reading answered 45 ms late
    // (within the 100 ms plant.modbus.timeout set here, two ticks and more
    // past the tick): two ticks or more without a new one, about 20 times in
    // the run.
    // Up to three runs: one the VM disturbed may end as a device fault.
    let (dir, s) = (1..=3)
        .find_map(|_| {
            let (dir, s, code, _) = run_against(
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
    let _file = common::file_turn(module_path!());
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
