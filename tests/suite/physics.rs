//! The physics against facts known independently of the code under test:
//! the bare balloon's closed forms, λ_eq from an independent energy
//! computation, and Fig. 2's behaviour classes.

use crate::common::{scene, Keep};
use balloon::model::equilibrium::{equilibria, lambda_eq};
use balloon::model::{Balloon, NeoHookean, NoLayer};
use balloon::scene::Scene;

fn bare(pressure: f64) -> Balloon<NeoHookean, NoLayer> {
    Balloon {
        law: NeoHookean,
        layer: NoLayer,
        pressure,
    }
}

#[test]
fn bare_balloon_pressure_peaks_at_seventh_root() {
    // P = 2(λ⁻¹ − λ⁻⁷) peaks at λ = 7^(1/6).
    let peak_l = 7f64.powf(1.0 / 6.0);
    let peak_p = 2.0 * (1.0 / peak_l - peak_l.powi(-7));
    let below = lambda_eq(&bare(peak_p * (1.0 - 1e-8)), 0.0).expect("an equilibrium below the peak");
    // Near a fold the root moves as the square root of the distance.
    assert!((below - peak_l).abs() < 1e-3, "{below} vs {peak_l}");
    assert_eq!(lambda_eq(&bare(peak_p * (1.0 + 1e-8)), 0.0), None);
    let eqs = equilibria(&bare(0.9 * peak_p), 0.0);
    assert_eq!(eqs.len(), 2, "a stable and an unstable branch: {eqs:?}");
    assert!(eqs[0].stable && !eqs[1].stable);
    assert!(eqs[0].lambda1 < peak_l && eqs[1].lambda1 > peak_l);
}

#[test]
fn bare_balloon_voltage_peaks_at_fourth_root() {
    // Φ² = λ⁻² − λ⁻⁸ peaks at λ = 4^(1/6), Φ ≈ 0.687.
    let peak_l = 4f64.powf(1.0 / 6.0);
    let peak_phi = (peak_l.powi(-2) - peak_l.powi(-8)).sqrt();
    assert!((peak_phi - 0.687).abs() < 5e-4);
    let below = lambda_eq(&bare(0.0), peak_phi * (1.0 - 1e-8)).unwrap();
    assert!((below - peak_l).abs() < 1e-3, "{below} vs {peak_l}");
    assert_eq!(lambda_eq(&bare(0.0), peak_phi * (1.0 + 1e-8)), None);
}

#[test]
fn bare_balloon_small_oscillation_has_frequency_sqrt_12() {
    let s = Scene::builtin(&[
        "material.law=neo-hookean".into(),
        "passive.enabled=false".into(),
        "load.pressure=0".into(),
        "load.v_dc=0".into(),
        "load.v_ac=0".into(),
        "initial.lambda1=1.0001".into(),
        "run.duration=20".into(),
        "run.tick=0.001".into(),
    ])
    .unwrap();
    let mut keep = Keep::default();
    balloon::job::observe(&s, &mut keep).unwrap();
    // Downward crossings of λ = 1, located by linear interpolation.
    let crossings: Vec<f64> = keep
        .samples
        .windows(2)
        .filter(|w| w[0].state[0] > 1.0 && w[1].state[0] <= 1.0)
        .map(|w| {
            let (a, b) = (w[0].state[0] - 1.0, w[1].state[0] - 1.0);
            w[0].t + (w[1].t - w[0].t) * a / (a - b)
        })
        .collect();
    let periods = crossings.len() - 1;
    assert!(periods >= 9);
    let omega = std::f64::consts::TAU * periods as f64 / (crossings[periods] - crossings[0]);
    // Amplitude 1e-4: the nonlinear shift is O(amplitude), ~1e-4 relative.
    assert!((omega - 12f64.sqrt()).abs() < 5e-4 * 12f64.sqrt(), "ω = {omega}");
}

/// λ_eq computed from the energy alone (paper Eqs. 6–10), with the layer's
/// energy integrated numerically over its reference radius — none of the
/// project's force terms.
fn independent_lambda_eq(g: f64) -> f64 {
    let (a, m, jlim, p, phi) = (10.0, 0.11, 120.0, 2.5, 0.1);
    let energy = |l1: f64| {
        let i1 = |l: f64| 2.0 * l * l + l.powi(-4) - 3.0;
        let gent = -0.5 * jlim * (1.0 - i1(l1) / jlim).ln();
        // ∫_{R1}^{R2} ψ2 dV in units of 4πR1²H1·μ1, R1 = 1, H1 = 1/a:
        // (M·a/2)·∫_1^G (2λ² + λ⁻⁴ − 3) R² dR with r³ = R³ + λ1³ − 1 (Simpson).
        let n = 4000;
        let h = (g - 1.0) / n as f64;
        let psi = |r_ref: f64| {
            let r = (r_ref.powi(3) + l1.powi(3) - 1.0).cbrt();
            i1(r / r_ref) * r_ref * r_ref
        };
        let mut sum = psi(1.0) + psi(g);
        for k in 1..n {
            sum += psi(1.0 + k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        let layer = 0.5 * m * a * sum * h / 3.0;
        // Work of pressure (Eq. 10) and voltage (Eq. 9 less its stored energy).
        gent + layer - p * (l1.powi(3) - 1.0) / 3.0 - 0.5 * phi * phi * l1.powi(4)
    };
    let force = |l: f64| (energy(l + 1e-5) - energy(l - 1e-5)) / 2e-5;
    // First upward zero crossing of dU/dλ1 from λ1 = 1: the first minimum.
    let mut l = 1.0001;
    while !(force(l) < 0.0 && force(l + 0.001) >= 0.0) {
        l += 0.001;
    }
    let (mut lo, mut hi) = (l, l + 0.001);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if force(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn lambda_eq_matches_an_independent_energy_computation() {
    for (g, expected) in [(3.0, 7.31407), (5.0, 1.81722), (8.0, 1.69872)] {
        let s = scene("fig2-g5.toml", &[&format!("passive.g={g}")]);
        let report = balloon::job::observe(&s, &mut crate::common::Last::default()).unwrap();
        let ours = report.lambda_eq().unwrap();
        let theirs = independent_lambda_eq(g);
        // Simpson and the central difference are good to ~1e-8 here.
        assert!((ours - theirs).abs() < 1e-6, "G = {g}: {ours} vs {theirs}");
        assert!((ours - expected).abs() < 1e-5, "G = {g}: {ours}");
    }
}

/// Poincaré points as (λ1, λ1'), over `periods` excitation periods.
fn poincare(file: &str, periods: u32) -> (Vec<(f64, f64)>, Keep) {
    let s = scene(file, &[&format!("run.duration={}", 50 * periods)]);
    let mut keep = Keep::default();
    let report = balloon::job::observe(&s, &mut keep).unwrap();
    assert!(report.outcome.error.is_none());
    let points = keep.poincare.iter().skip(1).map(|(_, _, x)| (x[0], x[1])).collect();
    (points, keep)
}

/// How far the points are from lying on one smooth closed curve around their
/// centre: after scaling both axes to unit spread and sorting by angle, the
/// largest angular gap (radians) and the largest jump in radius between
/// neighbours (relative to the mean radius).
fn closed_curve_defects(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    let (cx, cy) = points.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let sx = (points.iter().map(|p| (p.0 - cx).powi(2)).sum::<f64>() / n).sqrt();
    let sy = (points.iter().map(|p| (p.1 - cy).powi(2)).sum::<f64>() / n).sqrt();
    let mut polar: Vec<(f64, f64)> = points
        .iter()
        .map(|p| {
            let (x, y) = ((p.0 - cx) / sx, (p.1 - cy) / sy);
            (y.atan2(x), x.hypot(y))
        })
        .collect();
    polar.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mean_r = polar.iter().map(|p| p.1).sum::<f64>() / n;
    let mut gap: f64 = polar[0].0 + std::f64::consts::TAU - polar[polar.len() - 1].0;
    let mut jump: f64 = (polar[0].1 - polar[polar.len() - 1].1).abs();
    for w in polar.windows(2) {
        gap = gap.max(w[1].0 - w[0].0);
        jump = jump.max((w[1].1 - w[0].1).abs());
    }
    (gap, jump / mean_r)
}

#[test]
fn fig2_g8_poincare_points_lie_on_a_closed_curve() {
    let (points, _) = poincare("fig2-g8.toml", 300);
    let (gap, jump) = closed_curve_defects(&points);
    assert!(gap < 0.1, "angular gap {gap}");
    assert!(jump < 0.02, "radius jump {jump}");
    // Not a periodic orbit: the points spread along the curve.
    let spread =
        points.iter().map(|p| p.0).fold(f64::MIN, f64::max) - points.iter().map(|p| p.0).fold(f64::MAX, f64::min);
    assert!(spread > 0.1, "λ1 spread {spread}");
}

#[test]
fn fig2_g5_snaps_through_aperiodically_below_the_gent_limit() {
    let (points, keep) = poincare("fig2-g5.toml", 300);
    let (_, jump) = closed_curve_defects(&points);
    // Scattered: neighbours in angle are far apart in radius.
    assert!(jump > 0.5, "radius jump {jump}");
    let lambdas: Vec<f64> = points.iter().map(|p| p.0).collect();
    let spread = lambdas.iter().copied().fold(f64::MIN, f64::max) - lambdas.iter().copied().fold(f64::MAX, f64::min);
    assert!(spread > 3.0, "Poincaré λ1 spread {spread}");
    // Bounded above by strain stiffening, below the Gent limit 7.842.
    let max = keep.samples.iter().map(|s| s.state[0]).fold(f64::MIN, f64::max);
    assert!(max < 7.8 && max > 7.0, "max λ1 {max}");
    // Snap-through: many passages between a slightly (< 2.5) and a largely
    // (> 6) stretched state.
    let mut high = false;
    let mut snaps = 0;
    for s in &keep.samples {
        if !high && s.state[0] > 6.0 {
            high = true;
            snaps += 1;
        } else if high && s.state[0] < 2.5 {
            high = false;
        }
    }
    assert!(snaps >= 10, "{snaps} snaps");
}
