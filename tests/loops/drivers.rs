//! The plant's drivers under `balloon launch` (lockstep): each imperfection
//! of `mock-rig` alone shows in `driver.csv` as set and the driver is left at
//! the safe voltage; `replay` of a recorded run draws the same commands from
//! the controller bit for bit; bad replay files are refused before anything
//! starts.

use crate::common;

use common::bins::{instance, run, summary, Csv};
use common::scratch;
use serde_json::Value;
use std::path::PathBuf;

/// ILC-PD at G = 5 over four periods, λ1' estimated (the rig's sensor reads
/// λ1 only), a safe voltage of 0.05 (2 kV) so that "left at the safe
/// voltage" is not just "left at zero".
const RIG: [&str; 6] = [
    "run.duration=200",
    "metrics.steady_periods=[3, 4]",
    "control.derivative=estimated",
    "plant.driver=mock-rig",
    "safety.safe_voltage=0.05",
    "plant.seed=7",
];

/// `balloon launch` of `config/fig4-ilc-g5.toml` in lockstep with `sets`.
fn launch(test: &str, sets: &[&str]) -> (PathBuf, Value) {
    launch_scene(test, "config/fig4-ilc-g5.toml", sets)
}

/// `balloon launch` of `scene` in lockstep with `sets`.
fn launch_scene(test: &str, scene: &str, sets: &[&str]) -> (PathBuf, Value) {
    let dir = scratch(&format!("drivers-{test}"));
    let instance = instance(test);
    let mut args = vec![
        "launch",
        "--scene",
        scene,
        "--mode",
        "lockstep",
        "--instance",
        &instance,
    ];
    for set in sets {
        args.extend(["--set", set]);
    }
    let out_dir = dir.to_str().unwrap().to_string();
    args.extend(["--out", &out_dir]);
    let out = run("balloon", &args);
    assert!(out.status.success(), "{test}: {}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    assert!(s["error"].is_null(), "{test}: {}", s["error"]);
    (dir, s)
}

/// A mock-rig run with `extra` on top of [`RIG`]: the trace, the driver log,
/// the summary. The driver must have been left at the safe voltage.
fn rig(test: &str, extra: &[&str]) -> (Csv, Csv, Value) {
    let mut sets = RIG.to_vec();
    sets.extend(extra);
    let (dir, s) = launch(test, &sets);
    let safe_volts = 0.05 * s["voltage_unit_volts"].as_f64().unwrap();
    let left = s["driver"]["volts_after_stop"].as_f64().unwrap();
    assert!(
        (left - safe_volts).abs() < 1e-9 * safe_volts,
        "{test}: left at {left} V"
    );
    let trace = Csv::read(&dir.join("trace.csv"));
    let log = Csv::read(&dir.join("driver.csv"));
    assert_eq!(trace.rows.len(), 20_001, "{test}: every tick recorded");
    assert_eq!(log.rows.len(), 20_001);
    (trace, log, s)
}

#[test]
fn sensor_noise_has_the_standard_deviation_set() {
    let _file = common::file_turn(module_path!());
    let sigma = 1e-5;
    let (trace, log, _) = rig("noise", &["plant.noise=1e-5"]);
    let residuals: Vec<f64> = log
        .column("stretch")
        .iter()
        .zip(trace.column("lambda1"))
        .map(|(m, l)| m - l)
        .collect();
    let n = residuals.len() as f64;
    let mean = residuals.iter().sum::<f64>() / n;
    let sd = (residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    println!("noise: σ set {sigma:e}, measured {sd:e}, mean {mean:e} over {n} readings");
    // The sample standard deviation of N Gaussian draws is within 3/√(2N)
    // (≈ 1.5 % here) of σ with probability > 99.7 %; the mean within 4σ/√N.
    assert!((sd / sigma - 1.0).abs() < 3.0 / (2.0 * n).sqrt(), "σ {sd}");
    assert!(mean.abs() < 4.0 * sigma / n.sqrt(), "mean {mean}");
}

#[test]
fn quantised_readings_are_whole_steps_within_half_a_step() {
    let _file = common::file_turn(module_path!());
    let q = 1e-4;
    let (trace, log, _) = rig("quantisation", &["plant.quantisation=1e-4"]);
    let mut levels = std::collections::BTreeSet::new();
    for (m, l) in log.column("stretch").iter().zip(trace.column("lambda1")) {
        let steps = m / q;
        assert!((steps - steps.round()).abs() < 1e-6, "{m} is not a multiple of {q}");
        assert!((m - l).abs() <= 0.5 * q * (1.0 + 1e-9), "{m} vs λ1 = {l}");
        levels.insert(steps.round() as i64);
    }
    // The reference swings ±0.05: some hundreds of distinct levels.
    assert!(levels.len() > 500, "{} levels", levels.len());
}

#[test]
fn delayed_readings_are_the_stretch_of_ticks_before() {
    let _file = common::file_turn(module_path!());
    let d = 7;
    let (trace, log, s) = rig("delay", &["plant.delay_ticks=7"]);
    let (stretch, lambda1) = (log.text("stretch"), trace.text("lambda1"));
    for n in 0..stretch.len() {
        assert_eq!(stretch[n], lambda1[n.saturating_sub(d)], "tick {n}");
    }
    // The timestamp tells when the stretch was seen.
    let t0 = s["time_unit_seconds"].as_f64().unwrap();
    let read_time = log.column("read_time_s");
    let t = trace.column("t");
    assert!((read_time[1000] - t[1000 - d] * t0).abs() < 1e-15);
}

#[test]
fn a_saturated_amplifier_applies_at_most_its_limit() {
    let _file = common::file_turn(module_path!());
    let limit = 5000.0;
    let (trace, log, s) = rig("saturation", &["plant.saturation_kv=5"]);
    let (commanded, applied) = (log.column("volts_commanded"), log.column("volts_applied"));
    let mut saturated = 0;
    for (c, a) in commanded.iter().zip(&applied) {
        assert_eq!(*a, c.min(limit));
        saturated += usize::from(*c > limit);
    }
    assert!(saturated > 100, "the limit was hit {saturated} times");
    // The trace records the applied voltage, in the core's units.
    let unit = s["voltage_unit_volts"].as_f64().unwrap();
    let max = trace.column("voltage").iter().fold(0.0f64, |m, v| m.max(*v));
    assert!((max * unit - limit).abs() < 1e-9 * limit, "{}", max * unit);
}

#[test]
fn a_slew_limited_amplifier_never_moves_faster_than_its_rate() {
    let _file = common::file_turn(module_path!());
    let (_, log, s) = rig("slew", &["plant.slew_kv_per_s=100"]);
    let tick_seconds = 0.01 * s["time_unit_seconds"].as_f64().unwrap();
    let step = 100e3 * tick_seconds;
    let applied = log.column("volts_applied");
    let mut limited = 0;
    for w in applied.windows(2) {
        let change = (w[1] - w[0]).abs();
        assert!(change <= step * (1.0 + 1e-9), "{change} V in one tick, limit {step}");
        limited += usize::from(change > 0.999 * step);
    }
    assert!(limited > 100, "the limit was hit {limited} times");
}

#[test]
fn dropped_readings_come_at_the_rate_set_and_repeat_the_last_good_one() {
    let _file = common::file_turn(module_path!());
    let p = 0.2;
    let (_, log, s) = rig("dropout", &["plant.dropout=0.2"]);
    let (stretch, dropped) = (log.text("stretch"), log.column("dropped"));
    let mut count = 0;
    for n in 1..stretch.len() {
        if dropped[n] == 1.0 {
            assert_eq!(stretch[n], stretch[n - 1], "a dropped reading repeats the last one");
            count += 1;
        }
    }
    let n = (stretch.len() - 1) as f64;
    let rate = count as f64 / n;
    println!("dropout: {count} of {n} readings ({rate:.4}, set {p})");
    assert!((rate - p).abs() < 4.0 * (p * (1.0 - p) / n).sqrt(), "rate {rate}");
    assert_eq!(s["driver"]["dropped_readings"].as_u64().unwrap(), count as u64);
}

#[test]
fn a_replayed_run_draws_the_same_commands_bit_for_bit() {
    let _file = common::file_turn(module_path!());
    // ILC-PD learning from T = 100 on, λ1' measured: the replay must hand the
    // controller exactly the λ1 and λ1' the model gave it.
    let scene = ["run.duration=300", "metrics.steady_periods=[5, 6]"];
    let (original, _) = launch("replay-original", &scene);
    let file = original.join("trace.csv");
    let replay_set = format!("plant.replay={}", file.display());
    let mut sets = scene.to_vec();
    sets.extend(["plant.driver=replay", &replay_set]);
    let (replayed, s) = launch("replay", &sets);
    assert_eq!(s["driver"]["kind"], "replay");
    let (a, b) = (Csv::read(&file), Csv::read(&replayed.join("trace.csv")));
    assert_eq!(a.rows.len(), 30_001);
    for column in [
        "t", "lambda1", "voltage", "lambda_d", "error", "phi_pd", "phi_ilc", "safe",
    ] {
        assert!(a.text(column) == b.text(column), "column {column} differs");
    }
    assert!(a.column("phi_ilc").iter().any(|v| *v != 0.0), "learning was on");
}

#[test]
fn bad_replay_files_are_refused_with_file_and_line_and_start_nothing() {
    let _file = common::file_turn(module_path!());
    let files = scratch("drivers-bad-replay");
    std::fs::create_dir_all(&files).unwrap();
    let cases = [
        (
            "no-rate.csv",
            "t,lambda1\n0,1.8\n",
            "no-rate.csv:1: no column `lambda1_dot`",
        ),
        (
            "nan.csv",
            "t,lambda1,lambda1_dot\n0,1.8,0\n0.01,NaN,0\n",
            "nan.csv:3: `lambda1` = `NaN` is not a finite number",
        ),
        (
            "empty-field.csv",
            "t,lambda1,lambda1_dot\n0,1.8,\n",
            "empty-field.csv:2: `lambda1_dot` = `` is not a finite number",
        ),
        (
            "decimated.csv",
            "t,lambda1,lambda1_dot\n0,1.8,0\n0.02,1.8,0\n",
            "decimated.csv:3: t = 0.02 where tick 1",
        ),
        (
            "short.csv",
            "t,lambda1,lambda1_dot\n0,1.8,0\n\n",
            "short.csv: 1 rows (ticks 0 to 0), the scene needs 20001",
        ),
    ];
    let out_dir = scratch("drivers-bad-replay-out");
    for (name, text, expected) in cases {
        let path = files.join(name);
        std::fs::write(&path, text).unwrap();
        let replay = format!("plant.replay={}", path.display());
        let args = [
            "launch",
            "--scene",
            "config/fig4-ilc-g5.toml",
            "--set",
            "run.duration=200",
            "--set",
            "metrics.steady_periods=[3, 4]",
            "--set",
            "plant.driver=replay",
            "--set",
            &replay,
            "--out",
            out_dir.to_str().unwrap(),
        ];
        let out = run("balloon", &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{name}: one line: {err}");
        assert!(err.contains(expected), "{name}: {err}");
        assert!(!out_dir.exists(), "{name}: wrote {}", out_dir.display());
    }
}

#[test]
fn under_sensor_noise_the_q_filter_keeps_the_learning_bounded() {
    let _file = common::file_turn(module_path!());
    // σ = 1e-5 of stretch, λ1' estimated, 50 periods. The paper's law adds
    // the noise its PD term sees into the memory every period and never
    // forgets it: the error creeps up period after period. With Q (cut-off
    // at the 10th harmonic) the noise above it is forgotten each period and
    // the error settles (docs/noise.md has the whole table).
    let common = [
        "run.duration=2500",
        "metrics.steady_periods=[10, 50]",
        "control.derivative=estimated",
        "plant.driver=mock-rig",
        "plant.noise=1e-5",
    ];
    let errors = |test: &str, extra: &[&str]| {
        let mut sets = common.to_vec();
        sets.extend(extra);
        let (_, s) = launch(test, &sets);
        let e: Vec<f64> = s["period_max_error"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(e.len(), 50);
        let mean = |r: std::ops::Range<usize>| e[r.clone()].iter().sum::<f64>() / r.len() as f64;
        (mean(10..30), mean(30..50))
    };
    let (plain_early, plain_late) = errors("noise-unfiltered", &[]);
    let (q_early, q_late) = errors("noise-filtered", &["control.q_filter=10"]);
    println!(
        "mean of periods 11–30 → 31–50: unfiltered {plain_early:.3e} → {plain_late:.3e}, Q = 10: {q_early:.3e} → {q_late:.3e}"
    );
    // Measured: unfiltered 2.7e-3 → 6.1e-3 (and still growing); Q: 2.2e-4 →
    // 2.6e-4, and 2.2e-4 to 2.8e-4 in every 20 periods up to period 200.
    assert!(plain_late > 1.8 * plain_early, "the unfiltered error grows");
    assert!(q_late < 1.4 * q_early, "the filtered error is bounded");
    assert!(q_late < 5e-4, "and small: {q_late} (1 % of A)");
    assert!(q_late < plain_late / 10.0);
}

#[test]
fn the_laser_rig_scene_tracks_within_its_bound() {
    let _file = common::file_turn(module_path!());
    // config/rig-laser-g5.toml: every imperfection at once (σ = 1e-4, 1e-5
    // resolution, a tick of delay, 0.1 % dropped, 8 kV, 2000 kV/s) with
    // docs/noise.md's filters. Measured 1.54 % of A over periods 50–60; the
    // paper's law on the same rig is lost (> 1000 %).
    let dir = scratch("drivers-laser-rig");
    let instance = instance("laser-rig");
    let out = run(
        "balloon",
        &[
            "launch",
            "--scene",
            "config/rig-laser-g5.toml",
            "--instance",
            &instance,
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = summary(&dir);
    let pct = s["steady_max_error_pct"].as_f64().unwrap();
    println!(
        "laser rig: {pct:.4} % of A, {} readings dropped",
        s["driver"]["dropped_readings"]
    );
    assert!(pct < 2.5, "{pct} % of A");
    assert_eq!(s["driver"]["volts_after_stop"].as_f64(), Some(0.0));
}

#[test]
fn the_model_driver_takes_poincare_points_between_ticks_as_simulate_does() {
    let _file = common::file_turn(module_path!());
    // PD with Ω = 0.12345: the period 50.897… is no whole number of ticks,
    // so each stroboscopic instant lies between two; the model driver
    // integrates a copy to it, as `balloon simulate` does.
    let sets = [
        "load.omega=0.12345",
        "run.duration=300",
        "metrics.steady_periods=[1, 5]",
    ];
    let (dir, _) = launch_scene("poincare", "config/fig3-pd-g5.toml", &sets);
    let single = scratch("drivers-poincare-simulate");
    let mut args = vec!["simulate", "--scene", "config/fig3-pd-g5.toml"];
    for set in &sets {
        args.extend(["--set", set]);
    }
    let single_dir = single.to_str().unwrap().to_string();
    args.extend(["--out", &single_dir]);
    assert!(run("balloon", &args).status.success());
    let read = |d: &PathBuf, f: &str| std::fs::read(d.join(f)).unwrap();
    assert!(read(&dir, "trace.csv") == read(&single, "trace.csv"));
    assert!(read(&dir, "poincare.csv") == read(&single, "poincare.csv"));
    let poincare = Csv::read(&dir.join("poincare.csv"));
    assert!(
        poincare.column("t")[1] > 50.89 && poincare.column("t")[1] < 50.9,
        "between ticks"
    );
}

#[test]
fn dropped_readings_cost_the_learning_almost_nothing() {
    let _file = common::file_turn(module_path!());
    // 1 % of the readings dropped, no noise: the controller carries its rate
    // estimate over each gap and learns nothing from the stale samples.
    // Measured 0.0114 % of A (0.0115 % with none dropped; 0.0111 % before
    // a stale reading held the feedback); a repeated stretch fed to the
    // rate estimate instead cost 1.98 %.
    let (_, s) = launch(
        "dropout-learning",
        &[
            "control.derivative=estimated",
            "plant.driver=mock-rig",
            "plant.dropout=0.01",
        ],
    );
    let pct = s["steady_max_error_pct"].as_f64().unwrap();
    assert!(pct < 0.02, "{pct} % of A");
    assert!(s["driver"]["dropped_readings"].as_u64().unwrap() > 800);
}

#[test]
fn every_other_reading_dropped_costs_the_pd_loop_little() {
    let _file = common::file_turn(module_path!());
    // A link that needs about two ticks per reading drops every other one.
    // The rate estimate then differences the real readings over the ticks
    // between them. Filling the gaps with its own prediction, as it once did,
    // made each estimate −2× the one before: this loop diverged at T ≈ 44.
    // Measured (PD phase, period 2): 43.2 % of A with every reading, 43.6 %
    // with half of them dropped (48.4 % before stale readings held the
    // feedback).
    let base = [
        "run.duration=150",
        "metrics.steady_periods=[2, 3]",
        "control.derivative=\"estimated\"",
        "plant.driver=\"mock-rig\"",
        "plant.delay_ticks=1",
    ];
    let pd_phase = |test: &str, dropout: &str| {
        let mut sets = base.to_vec();
        sets.push(dropout);
        let (_, s) = launch_scene(test, "config/rig-realtime-g5.toml", &sets);
        s["period_max_error"][1].as_f64().unwrap() / s["amplitude"].as_f64().unwrap() * 100.0
    };
    let all = pd_phase("every-reading", "plant.dropout=0");
    let half = pd_phase("half-dropped", "plant.dropout=0.5");
    println!("PD phase: {all:.2} % of A with every reading, {half:.2} % with half dropped");
    assert!((40.0..46.0).contains(&all), "{all} % of A");
    assert!(half < 1.15 * all, "{half} % of A against {all} %");
}

#[test]
fn a_stale_reading_holds_the_feedback_and_the_learning_keeps_its_accuracy() {
    let _file = common::file_turn(module_path!());
    // ILC-PD at 1.6 kHz's tick (0.5) with 30 % of the readings dropped.
    // Answering a stale reading with feedback computed from the old stretch
    // against a reference that has moved on cost 5.57 % of A; holding the
    // last fresh feedback (the feed-forward goes on) gives 0.32 %, against
    // 0.10 % with every reading.
    let sets = [
        "control.derivative=\"estimated\"",
        "plant.driver=\"mock-rig\"",
        "plant.dropout=0.3",
    ];
    let (_, s) = launch_scene("stale-hold", "config/rig-realtime-g5.toml", &sets);
    let pct = s["steady_max_error_pct"].as_f64().unwrap();
    println!("30 % dropped: {pct:.4} % of A");
    assert!(pct < 0.5, "{pct} % of A");
}

/// Every imperfection of the mock rig at once.
const EVERY_IMPERFECTION: [&str; 6] = [
    "plant.noise=1e-4",
    "plant.quantisation=2e-5",
    "plant.delay_ticks=2",
    "plant.dropout=0.05",
    "plant.saturation_kv=5.5",
    "plant.slew_kv_per_s=2000",
];

/// `balloon simulate` of fig4-ilc-g5 with `sets`, into a fresh folder.
fn simulate(test: &str, sets: &[&str]) -> PathBuf {
    let dir = scratch(&format!("drivers-{test}"));
    let out_dir = dir.to_str().unwrap().to_string();
    let mut args = vec!["simulate", "--scene", "config/fig4-ilc-g5.toml", "--out", &out_dir];
    for set in sets {
        args.extend(["--set", set]);
    }
    let out = run("balloon", &args);
    assert!(out.status.success(), "{test}: {}", String::from_utf8_lossy(&out.stderr));
    dir
}

#[test]
fn simulate_runs_the_mock_rig_as_the_plant_daemon_does() {
    let _file = common::file_turn(module_path!());
    // One `balloon_core::rig::Rig` sits between the model and the controller
    // in process and inside the plant daemon's mock-rig driver: with every
    // imperfection on, the traces are the same bit for bit. The run reads
    // 5 % of its readings dropped and is clipped by the amplifier, so a
    // sensor or amplifier that differed in one draw or one limit would show.
    let mut sets = RIG.to_vec();
    sets.extend(EVERY_IMPERFECTION);
    let (launched, s) = launch("rig-launched", &sets);
    let dropped = s["driver"]["dropped_readings"].as_u64().unwrap();
    assert!((600..1400).contains(&dropped), "{dropped} of 20 001 readings dropped");
    let simulated = simulate("rig-simulated", &sets);
    for file in ["trace.csv", "poincare.csv"] {
        let (a, b) = (
            std::fs::read(launched.join(file)).unwrap(),
            std::fs::read(simulated.join(file)).unwrap(),
        );
        assert!(a == b, "{file}: the lockstep run differs from simulate's");
    }
    let volts = Csv::read(&launched.join("driver.csv"));
    let applied = volts.column("volts_applied");
    let peak = applied.iter().copied().fold(0.0, f64::max);
    assert_eq!(peak, 5500.0, "the amplifier's saturation was reached");
    // Without the rig in process the trace would be the model's own.
    let bare = simulate("rig-bare", &RIG[..4]);
    assert!(std::fs::read(bare.join("trace.csv")).unwrap() != std::fs::read(simulated.join("trace.csv")).unwrap());
}

#[test]
fn a_study_of_the_rigs_noise_and_seed_equals_its_launches_cell_for_cell() {
    let _file = common::file_turn(module_path!());
    let dir = scratch("drivers-rig-study");
    let out_dir = dir.to_str().unwrap().to_string();
    let mut args = vec!["study", "--scene", "config/fig4-ilc-g5.toml"];
    for set in RIG {
        args.extend(["--set", set]);
    }
    args.extend([
        "--set",
        "plant.delay_ticks=1",
        "--grid",
        "plant.noise=1e-5,1e-4",
        "--grid",
        "plant.seed=1,2",
        "--out",
        &out_dir,
    ]);
    let out = run("balloon", &args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let results = Csv::read(&dir.join("results.csv"));
    let (noise, seed, error) = (
        results.column("plant.noise"),
        results.column("plant.seed"),
        results.column("steady_max_error"),
    );
    assert_eq!(error.len(), 4);
    let mut errors = Vec::new();
    for i in 0..4 {
        let (n, s) = (format!("plant.noise={:e}", noise[i]), format!("plant.seed={}", seed[i]));
        let mut sets = RIG.to_vec();
        sets.extend(["plant.delay_ticks=1", &n, &s]);
        let (_, summary) = launch(&format!("rig-cell-{i}"), &sets);
        let launched = summary["steady_max_error"].as_f64().unwrap();
        assert_eq!(
            error[i].to_bits(),
            launched.to_bits(),
            "{n} {s}: study {} vs launch {launched}",
            error[i]
        );
        errors.push(launched);
    }
    // The cells differ: the noise and the seed reached the runs.
    errors.sort_by(f64::total_cmp);
    errors.dedup();
    assert_eq!(errors.len(), 4, "{errors:?}");
}
