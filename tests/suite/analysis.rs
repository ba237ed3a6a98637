//! The dynamics analysis: the exponent and the 0-1 test on systems with
//! published values (test-only dynamics), then the balloon itself, then the
//! two commands' files and their refusal of bad input.

use crate::common::bins::{self, Csv};
use balloon::analysis::classify::Kind;
use balloon::analysis::lyapunov::{flow_exponent, map_exponent, Flow, Map, Sampling, Watch};
use balloon::analysis::{analyze, zero_one};
use balloon::integrate::{Dopri5, Rk4};
use balloon::scene::Scene;
use nalgebra::{SVector, Vector1, Vector2, Vector3};

/// Lorenz (1963) at σ = 10, ρ = 28, β = 8/3.
struct Lorenz;

impl Flow<3> for Lorenz {
    fn rhs(&self, _t: f64, x: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            10.0 * (x[1] - x[0]),
            x[0] * (28.0 - x[2]) - x[1],
            x[0] * x[1] - 8.0 / 3.0 * x[2],
        )
    }
}

/// Van der Pol at μ = 1: a stable limit cycle, so the largest exponent is 0
/// (the direction along the cycle) and the motion regular.
struct VanDerPol;

impl Flow<2> for VanDerPol {
    fn rhs(&self, _t: f64, x: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(x[1], (1.0 - x[0] * x[0]) * x[1] - x[0])
    }
}

/// The logistic map `x → r·x·(1 − x)`.
struct Logistic(f64);

impl Map<1> for Logistic {
    fn step(&self, x: &Vector1<f64>) -> Vector1<f64> {
        Vector1::new(self.0 * x[0] * (1.0 - x[0]))
    }
}

/// Keeps the first coordinate at each Poincaré sample, and the last running estimate.
#[derive(Default)]
struct PoincareSamples {
    first: Vec<f64>,
    running: Vec<f64>,
}

impl<const N: usize> Watch<N> for PoincareSamples {
    fn sample(&mut self, _t: f64, _x: &SVector<f64, N>) {}
    fn poincare(&mut self, _k: u64, _t: f64, x: &SVector<f64, N>, exponent: f64) {
        self.first.push(x[0]);
        self.running.push(exponent);
    }
}

fn sampling(period: f64, samples_per_period: u32, transient_periods: u64, periods: u64) -> Sampling {
    Sampling {
        period,
        samples_per_period,
        transient_periods,
        periods,
    }
}

#[test]
fn lorenz_largest_exponent_is_0_906() {
    // Published: 0.9056 (Sprott, *Chaos and Time-Series Analysis*, 2003).
    let mut w = PoincareSamples::default();
    let x0 = Vector3::new(1.0, 1.0, 1.0);
    let l = flow_exponent(
        &Lorenz,
        &mut Dopri5::new(1e-9, 1e-12),
        x0,
        &sampling(1.0, 10, 20, 5000),
        &mut w,
    )
    .unwrap();
    println!(
        "Lorenz: λ = {l:.4} (T = 5000), running at T = 500: {:.4}, 2000: {:.4}",
        w.running[499], w.running[1999]
    );
    assert!((l - 0.9056).abs() < 0.015, "λ = {l}");
    // The same with fixed-step RK4 at h = 0.005.
    let l_rk4 = flow_exponent(
        &Lorenz,
        &mut Rk4::new(20),
        x0,
        &sampling(1.0, 10, 20, 5000),
        &mut PoincareSamples::default(),
    )
    .unwrap();
    println!("Lorenz, RK4 h = 0.005: λ = {l_rk4:.4}");
    assert!((l_rk4 - 0.9056).abs() < 0.015, "λ = {l_rk4}");
}

#[test]
fn limit_cycle_has_zero_exponent_and_k() {
    let mut w = PoincareSamples::default();
    let l = flow_exponent(
        &VanDerPol,
        &mut Dopri5::new(1e-9, 1e-12),
        Vector2::new(2.0, 0.0),
        &sampling(1.0, 10, 100, 2000),
        &mut w,
    )
    .unwrap();
    let k = zero_one::k_statistic(&w.first, 1).unwrap();
    println!("Van der Pol: λ = {l:.2e}, K = {k:.4}");
    assert!(l.abs() < 5e-3, "λ = {l}");
    assert!(k < 0.1, "K = {k}");
}

#[test]
fn logistic_map_at_r_4_has_exponent_ln_2_and_k_1() {
    let (l, orbit) = map_exponent(&Logistic(4.0), Vector1::new(0.1234), 1000, 100_000);
    let series: Vec<f64> = orbit[..2000].iter().map(|x| x[0]).collect();
    let k = zero_one::k_statistic(&series, 1).unwrap();
    println!("logistic r = 4: λ = {l:.5} (ln 2 = {:.5}), K = {k:.4}", 2f64.ln());
    assert!((l - 2f64.ln()).abs() < 0.01, "λ = {l}");
    assert!(k > 0.95, "K = {k}");
}

#[test]
fn logistic_map_period_4_is_regular() {
    // r = 3.5: an attracting 4-cycle, exponent ln|Π f'(x_i)|/4 < 0.
    let (l, orbit) = map_exponent(&Logistic(3.5), Vector1::new(0.1234), 1000, 10_000);
    let series: Vec<f64> = orbit[..2000].iter().map(|x| x[0]).collect();
    let k = zero_one::k_statistic(&series, 1).unwrap();
    let cycle: Vec<f64> = orbit[..4].iter().map(|x| x[0]).collect();
    let exact = cycle.iter().map(|x| (3.5 * (1.0 - 2.0 * x)).abs().ln()).sum::<f64>() / 4.0;
    println!("logistic r = 3.5: λ = {l:.5} (cycle: {exact:.5}), K = {k:.4}");
    assert!((l - exact).abs() < 1e-6, "λ = {l}, cycle {exact}");
    assert!(l < -0.5);
    assert!(k.abs() < 0.1, "K = {k}");
}

/// A built-in scene with a short analysis (50 periods of transient, 300
/// measured), so the test stays fast.
fn short(overrides: &[&str]) -> Scene {
    let mut all = vec!["analysis.transient=2500", "analysis.duration=15000"];
    all.extend_from_slice(overrides);
    let all: Vec<String> = all.iter().map(|s| s.to_string()).collect();
    Scene::builtin(&all).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn constant_voltage_exponent_tends_to_zero() {
    // v_ac = 0: a conservative one-degree-of-freedom system, every orbit a
    // closed curve; a tangent grows at most linearly (the period depends on
    // the amplitude), so the estimate falls like ln(T)/T.
    for periods in [100u64, 400, 1600] {
        let duration = format!("analysis.duration={}", periods * 50);
        let scene = short(&["passive.g=8", "load.v_ac=0", "initial.lambda1=2.2", &duration]);
        let a = analyze(&scene).unwrap();
        let l = a.largest_lyapunov.unwrap();
        let t = periods as f64 * scene.load.period();
        println!(
            "v_ac = 0, {periods} periods: λ = {l:.3e}, λ·T/ln T = {:.3}",
            l * t / t.ln()
        );
        // The bound 2·ln(T)/T itself falls to 0: 3.4e-3, 1.0e-3, 2.8e-4.
        assert!(l.abs() * t < 2.0 * t.ln(), "λ = {l} over T = {t}");
        assert_ne!(a.classification.kind, Kind::Chaotic);
    }
    // From rest at λ_eq the state stays on the fixed point: period 1.
    let a = analyze(&short(&["load.v_ac=0"])).unwrap();
    assert_eq!(
        (a.classification.kind, a.classification.period),
        (Kind::Periodic, Some(1))
    );
    assert!(a.largest_lyapunov.unwrap().abs() < 1e-3);
}

#[test]
fn paper_fig2_g3_and_g8_regular_g5_chaotic() {
    let mut seen = Vec::new();
    for g in [3.0, 5.0, 8.0] {
        let a = analyze(&short(&[&format!("passive.g={g}")])).unwrap();
        let (l, k) = (a.largest_lyapunov.unwrap(), a.zero_one_k.unwrap());
        let per_period = l * a.period;
        println!(
            "G = {g}: λ = {l:.3e} /t0 ({per_period:.4} per period), K = {k:.4}, {:?}, compression {:.4}, λ1 in [{:.4}, {:.4}]",
            a.classification, a.compression_fraction, a.lambda1_min, a.lambda1_max
        );
        seen.push((g, per_period, k, a));
    }
    for (g, per_period, k, a) in &seen {
        if *g == 5.0 {
            // Chaotic: about 0.9 per period; the membrane snaps down to λ1 ≈ 0.39.
            assert!(*per_period > 0.5, "G = 5: λ·P = {per_period}");
            assert!(*k > 0.9, "G = 5: K = {k}");
            assert_eq!(a.classification.kind, Kind::Chaotic);
            assert!(a.compression_fraction > 0.005 && a.compression_fraction < 0.05);
            assert!(a.lambda1_min > 0.3 && a.lambda1_min < 0.5, "λ1 min {}", a.lambda1_min);
        } else {
            assert!(per_period.abs() < 0.01, "G = {g}: λ·P = {per_period}");
            assert!(k.abs() < 0.2, "G = {g}: K = {k}");
            assert_eq!(a.classification.kind, Kind::QuasiPeriodic);
            assert_eq!(a.compression_fraction, 0.0);
        }
    }
    // G = 8 beats (paper Fig. 2g), with an envelope of about 2.8 periods; G = 3 does not.
    let g8 = &seen[2].3.classification;
    assert!(g8.beating);
    let envelope = g8.envelope_period.unwrap();
    assert!((envelope - 2.8).abs() < 0.15, "envelope {envelope}");
    assert!(!seen[0].3.classification.beating);
}

/// Run `balloon` with `args`; its exit code, stdout and stderr.
fn balloon(args: &[&str]) -> (i32, String, String) {
    let out = bins::run("balloon", args);
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code().unwrap_or(-1), text(&out.stdout), text(&out.stderr))
}

#[test]
fn analyze_writes_its_files_and_warns_of_compression() {
    let dir = crate::common::scratch("analyze-g5");
    let d = dir.to_str().unwrap();
    let (code, stdout, stderr) = balloon(&[
        "analyze",
        "--set",
        "analysis.transient=2500",
        "--set",
        "analysis.duration=10000",
        "--out",
        d,
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("chaotic"), "{stdout}");
    assert!(stderr.contains("warning: λ1 < 1 for"), "{stderr}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("analysis.json")).unwrap()).unwrap();
    assert!(json["largest_lyapunov"].as_f64().unwrap() > 0.01);
    assert!(json["zero_one_k"].as_f64().unwrap() > 0.9);
    assert_eq!(json["classification"]["kind"], "chaotic");
    assert!(json["compression_fraction"].as_f64().unwrap() > 0.0);
    assert_eq!(json["warnings"].as_array().unwrap().len(), 1);
    assert_eq!(json["periods"], 200);
    assert_eq!(json["integrator"], "dopri5");
    let running = Csv::read(&dir.join("lyapunov.csv"));
    assert_eq!(running.header, ["k", "t", "largest_lyapunov"]);
    let last = running.column("largest_lyapunov");
    assert_eq!(last.len(), 200);
    assert_eq!(*last.last().unwrap(), json["largest_lyapunov"].as_f64().unwrap());
    let section = Csv::read(&dir.join("poincare.csv"));
    assert_eq!(section.header, ["k", "t", "lambda1", "lambda1_dot"]);
    assert_eq!(section.rows.len(), 200);
    assert!(section.column("lambda1").iter().all(|v| v.is_finite()));
    for png in ["lyapunov.png", "poincare.png"] {
        assert!(dir.join(png).metadata().unwrap().len() > 1000, "{png}");
    }
}

#[test]
fn analyze_reports_a_diverged_run() {
    let dir = crate::common::scratch("analyze-diverged");
    let (code, _, stderr) = balloon(&[
        "analyze",
        "--set",
        "load.v_ac=1",
        "--set",
        "analysis.duration=5000",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 3, "{stderr}");
    let text = std::fs::read_to_string(dir.join("analysis.json")).unwrap();
    assert!(!text.contains("NaN"));
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["classification"]["kind"], "diverged");
    assert!(json["largest_lyapunov"].is_null() && json["zero_one_k"].is_null());
    assert!(json["error"].as_str().unwrap().contains("T = "), "{}", json["error"]);
}

#[test]
fn bifurcation_writes_points_summary_and_plot() {
    let dir = crate::common::scratch("bifurcation-vac");
    let d = dir.to_str().unwrap();
    let (code, stdout, stderr) = balloon(&[
        "bifurcation",
        "--over",
        "load.v_ac=0.04:0.06:0.01",
        "--set",
        "passive.g=8",
        "--set",
        "analysis.transient=2500",
        "--set",
        "analysis.section=300",
        "--out",
        d,
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("3 values: 0 periodic, 3 quasi-periodic"), "{stdout}");
    let points = Csv::read(&dir.join("bifurcation.csv"));
    assert_eq!(points.header, ["value", "k", "lambda1", "lambda1_dot"]);
    assert_eq!(points.rows.len(), 900);
    assert_eq!(points.text("value")[..1], ["0.04"]);
    assert_eq!(points.text("value")[899], "0.06");
    let summary = Csv::read(&dir.join("bifurcation-summary.csv"));
    assert_eq!(summary.rows.len(), 3);
    assert_eq!(summary.text("classification"), ["quasi-periodic"; 3]);
    assert!(summary
        .column("largest_lyapunov")
        .iter()
        .all(|l| (l * 50.0).abs() < 0.01));
    assert!(dir.join("bifurcation.png").metadata().unwrap().len() > 1000);
}

#[test]
fn bad_input_exits_2_with_one_line_naming_it() {
    for (over, named) in [
        ("passive.gg=2:3:1", "passive.gg"),
        ("passive.g=3:2:1", "empty"),
        ("material.law=1:2:1", "material.law"),
        ("passive.enabled=0:1:1", "passive.enabled"),
        ("passive.g=0.5:1:0.5", "passive.g = 0.5"),
        ("passive.g=2:3", "start:stop:step"),
        ("passive.g", "KEY=start:stop:step"),
    ] {
        let dir = crate::common::scratch("bifurcation-bad");
        let (code, _, stderr) = balloon(&["bifurcation", "--over", over, "--out", dir.to_str().unwrap()]);
        assert_eq!(code, 2, "{over}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{over}: {stderr}");
        assert!(
            stderr.starts_with("error: ") && stderr.contains(named),
            "{over}: {stderr}"
        );
        assert!(!dir.exists(), "{over}: wrote {}", dir.display());
    }
    // A value with no equilibrium to start from is refused before any runs.
    let dir = crate::common::scratch("bifurcation-no-equilibrium");
    let (code, _, stderr) = balloon(&[
        "bifurcation",
        "--set",
        "material.law=neo-hookean",
        "--over",
        "load.pressure=1:2.5:1.5",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("no stable equilibrium for load.pressure = 2.5"),
        "{stderr}"
    );
    assert!(!dir.exists());
    let dir = crate::common::scratch("analyze-bad");
    let (code, _, stderr) = balloon(&[
        "analyze",
        "--set",
        "analysis.duration=100",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("analysis.duration = 100"), "{stderr}");
    assert!(!dir.exists());
}

#[test]
fn over_range_gives_141_clean_values() {
    let values = balloon::study::grid::parse_values("--over passive.g", "2:9:0.05").unwrap();
    assert_eq!(values.len(), 141);
    assert_eq!((values[1], values[70], values[140]), (2.05, 5.5, 9.0));
}
