//! Static equilibria: roots of `g(λ1) = 0` at constant pressure and voltage.

use super::Dynamics;
use serde::Serialize;

/// Upper end of the search where the law never locks up (neo-Hookean).
pub const UNBOUNDED_SEARCH_LIMIT: f64 = 100.0;

/// One root of the static balance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Equilibrium {
    pub lambda1: f64,
    /// `dg/dλ1` at the root: the linear stiffness.
    pub stiffness: f64,
    /// `dg/dλ1 > 0`: a minimum of the potential.
    pub stable: bool,
    /// Linear natural angular frequency `sqrt(g'/m)` (stable roots only).
    pub natural_frequency: Option<f64>,
}

/// Every root of `g(λ1) = 0` on `[1, limit)`, in increasing order.
///
/// The interval is scanned on a grid that is fine near both ends (where the
/// roots of weak loads and of stiff, nearly locked states sit), and each sign
/// change is refined by bisection to machine precision. A tangent (double)
/// root, where `g` touches zero without changing sign, is not reported: it is
/// the boundary of existence, structurally unstable anyway.
pub fn equilibria<D: Dynamics>(model: &D, phi: f64) -> Vec<Equilibrium> {
    let limit = model.stretch_limit().min(UNBOUNDED_SEARCH_LIMIT);
    let g = |l: f64| model.static_force(l, phi);
    let grid: Vec<(f64, f64)> = scan_grid(limit).into_iter().map(|l| (l, g(l))).collect();
    let mut roots = Vec::new();
    if g(1.0) == 0.0 {
        roots.push(1.0);
    }
    for (i, pair) in grid.windows(2).enumerate() {
        let ((a, ga), (b, gb)) = (pair[0], pair[1]);
        if !(ga.is_finite() && gb.is_finite()) {
            continue;
        }
        if ga * gb < 0.0 {
            roots.push(bisect(&g, a, b, ga));
        } else if let Some(&(c, gc)) = grid.get(i + 2) {
            // A local extremum between a and c that does not cross zero on the
            // grid may still cross between grid points (two roots close to a fold).
            if gc.is_finite() && ga * gc > 0.0 && (gb - ga) * (gc - gb) < 0.0 {
                let (x, gx) = extremum(&g, a, c, gb > ga);
                if gx * ga < 0.0 {
                    roots.push(bisect(&g, a, x, ga));
                    roots.push(bisect(&g, x, c, gx));
                }
            }
        }
    }
    roots.sort_by(f64::total_cmp);
    roots.dedup();
    roots.into_iter().map(|l| classify(model, phi, l, limit)).collect()
}

/// Golden-section search for the maximum (or minimum) of `g` on `[a, b]`.
fn extremum(g: &impl Fn(f64) -> f64, mut a: f64, mut b: f64, maximum: bool) -> (f64, f64) {
    let sign = if maximum { 1.0 } else { -1.0 };
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..200 {
        if b - a <= 1e-15 * b.abs() {
            break;
        }
        let x1 = b - ratio * (b - a);
        let x2 = a + ratio * (b - a);
        if sign * g(x1) > sign * g(x2) {
            b = x2;
        } else {
            a = x1;
        }
    }
    let x = 0.5 * (a + b);
    (x, g(x))
}

/// The paper's λ_eq: the smallest stable equilibrium, the one reached by
/// loading quasi-statically from λ1 = 1.
pub fn lambda_eq<D: Dynamics>(model: &D, phi: f64) -> Option<f64> {
    equilibria(model, phi).into_iter().find(|e| e.stable).map(|e| e.lambda1)
}

fn scan_grid(limit: f64) -> Vec<f64> {
    const LOG_POINTS: usize = 400;
    const LINEAR_POINTS: usize = 20_000;
    let span = limit - 1.0;
    let mut grid = Vec::with_capacity(2 * LOG_POINTS + LINEAR_POINTS);
    // Geometric in (λ − 1) from 1e-12·span up to 1 % of the span ...
    for i in 0..LOG_POINTS {
        let s = 1e-12 * (1e10_f64).powf(i as f64 / LOG_POINTS as f64);
        grid.push(1.0 + s * span);
    }
    // ... linear across the middle ...
    for i in 0..=LINEAR_POINTS {
        grid.push(1.0 + span * (0.01 + 0.98 * i as f64 / LINEAR_POINTS as f64));
    }
    // ... and geometric in (limit − λ) up to 1e-12·span short of the limit.
    for i in (0..LOG_POINTS).rev() {
        let s = 1e-12 * (1e10_f64).powf(i as f64 / LOG_POINTS as f64);
        grid.push(limit - s * span);
    }
    grid
}

fn bisect(g: &impl Fn(f64) -> f64, mut a: f64, mut b: f64, mut ga: f64) -> f64 {
    loop {
        let mid = 0.5 * (a + b);
        if mid <= a || mid >= b {
            return if ga.abs() < g(b).abs() { a } else { b };
        }
        let gm = g(mid);
        if gm == 0.0 {
            return mid;
        }
        if ga * gm < 0.0 {
            b = mid;
        } else {
            a = mid;
            ga = gm;
        }
    }
}

fn classify<D: Dynamics>(model: &D, phi: f64, l: f64, limit: f64) -> Equilibrium {
    let h = 1e-6 * l;
    let hi = (l + h).min(0.5 * (l + limit));
    let lo = l - h;
    let stiffness = (model.static_force(hi, phi) - model.static_force(lo, phi)) / (hi - lo);
    let stable = stiffness > 0.0;
    Equilibrium {
        lambda1: l,
        stiffness,
        stable,
        natural_frequency: stable.then(|| (stiffness / model.mass(l)).sqrt()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Balloon, NeoHookean, NoLayer};

    #[test]
    fn unloaded_balloon_rests_at_one() {
        let model = Balloon {
            law: NeoHookean,
            layer: NoLayer,
            pressure: 0.0,
        };
        assert_eq!(lambda_eq(&model, 0.0), Some(1.0));
    }

    #[test]
    fn neo_hookean_pressure_beyond_peak_has_no_equilibrium() {
        // The peak of P = 2(λ⁻¹ − λ⁻⁷) is 2(7^(-1/6) − 7^(-7/6)) ≈ 1.2370.
        let model = Balloon {
            law: NeoHookean,
            layer: NoLayer,
            pressure: 1.25,
        };
        assert_eq!(lambda_eq(&model, 0.0), None);
    }
}
