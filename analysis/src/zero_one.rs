//! Gottwald and Melbourne's 0-1 test for chaos, correlation method, as in
//! *On the implementation of the 0-1 test for chaos* (SIAM J. Appl. Dyn.
//! Syst. 8, 2009):
//!
//! - the series `φ(j)` drives the plane `p_c(n) = Σ φ(j)·cos(jc)`,
//!   `q_c(n) = Σ φ(j)·sin(jc)`, which stays bounded for a regular series and
//!   diffuses for a chaotic one;
//! - its mean square displacement `M_c(n)` for `n ≤ N/10`, less the
//!   oscillatory term `V_osc = (Eφ)²·(1 − cos nc)/(1 − cos c)`, is the
//!   modified displacement `D_c(n)` (the authors' regularisation: it keeps
//!   the growth and removes the bounded oscillation that slows the test);
//! - `K_c` is the correlation of `D_c(n)` with `n`, and `K` the median of
//!   `K_c` over 100 frequencies `c` drawn uniformly from `(π/5, 4π/5)`
//!   (random, to avoid resonances with the series' own frequencies; this
//!   interval avoids the resonances at `c = 0` and `c = π`).
//!
//! `K` near 0 means regular, near 1 chaotic.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use std::f64::consts::PI;

/// Frequencies `c` over which `K_c` is taken (the authors' 100).
const FREQUENCIES: usize = 100;

/// The fewest points the test is run on: with fewer, `N/10` lags are too
/// few for a correlation to mean anything.
pub const MIN_POINTS: usize = balloon_core::scene::MIN_ANALYSIS_PERIODS as usize;

/// `K` of the series `phi`, with the frequencies drawn from `seed`; `None`
/// for fewer than [`MIN_POINTS`] points or non-finite ones.
pub fn k_statistic(phi: &[f64], seed: u64) -> Option<f64> {
    let n = phi.len();
    if n < MIN_POINTS || !phi.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut k: Vec<f64> = (0..FREQUENCIES)
        .map(|_| {
            let c = PI / 5.0 + rng.random::<f64>() * (3.0 * PI / 5.0);
            k_c(phi, c)
        })
        .collect();
    k.sort_by(f64::total_cmp);
    Some(0.5 * (k[FREQUENCIES / 2 - 1] + k[FREQUENCIES / 2]))
}

/// `K_c` for one frequency `c`.
fn k_c(phi: &[f64], c: f64) -> f64 {
    let n = phi.len();
    let ncut = n / 10;
    let mean = phi.iter().sum::<f64>() / n as f64;
    // p(j), q(j) for j = 1..=n (index 0 holds j = 1).
    let (mut p, mut q) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let (mut sp, mut sq) = (0.0, 0.0);
    for (j, &v) in phi.iter().enumerate() {
        let (s, co) = (((j + 1) as f64) * c).sin_cos();
        sp += v * co;
        sq += v * s;
        p.push(sp);
        q.push(sq);
    }
    // The mean over j = 1..N − ncut for every lag, so that each lag averages
    // the same stretch of the series.
    let terms = n - ncut;
    let d: Vec<f64> = (1..=ncut)
        .map(|lag| {
            let m = (0..terms)
                .map(|j| {
                    let (dp, dq) = (p[j + lag] - p[j], q[j + lag] - q[j]);
                    dp * dp + dq * dq
                })
                .sum::<f64>()
                / terms as f64;
            m - mean * mean * (1.0 - (lag as f64 * c).cos()) / (1.0 - c.cos())
        })
        .collect();
    correlation_with_index(&d)
}

/// Pearson correlation of `d` with `1, 2, …`; 0 when `d` does not vary (a
/// constant displacement is no growth at all).
fn correlation_with_index(d: &[f64]) -> f64 {
    let n = d.len() as f64;
    let mean_i = (n + 1.0) / 2.0;
    let mean_d = d.iter().sum::<f64>() / n;
    let (mut cov, mut var_i, mut var_d) = (0.0, 0.0, 0.0);
    for (i, &v) in d.iter().enumerate() {
        let (a, b) = ((i + 1) as f64 - mean_i, v - mean_d);
        cov += a * b;
        var_i += a * a;
        var_d += b * b;
    }
    if var_d > 0.0 && cov.is_finite() {
        cov / (var_i * var_d).sqrt()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlation_of_a_line_is_one() {
        let d: Vec<f64> = (0..50).map(|i| 3.0 * i as f64 - 2.0).collect();
        assert!((correlation_with_index(&d) - 1.0).abs() < 1e-12);
        assert_eq!(correlation_with_index(&[2.0; 10]), 0.0);
    }

    #[test]
    fn too_short_or_non_finite_gives_none() {
        assert_eq!(k_statistic(&[0.5; 50], 1), None);
        let mut phi = vec![0.5; 500];
        phi[3] = f64::NAN;
        assert_eq!(k_statistic(&phi, 1), None);
    }
}
