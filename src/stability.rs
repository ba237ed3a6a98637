//! The sampled PD loop's stability limit: the largest tick at which it stays
//! stable, predicted by linearising the closed loop about λ_eq and checked by
//! simulation.
//!
//! About rest at λ_eq under the DC voltage, with δλ the deviation and δΦ the
//! voltage's, the plant is `x' = A·x + B·δΦ`, `x = (δλ, δλ')`, with
//! `A = [[0, 1], [−g'/m, 0]]` and `B = (0, 4·v_dc·λ³/m)` (the λ'² term is of
//! second order). The controller samples every tick h and holds
//! `δΦ = −Kp·δλ − Kd·δλ'` (the reference and the excitation are inputs, not
//! feedback); with `estimated` the rate is the backward difference of the
//! last three samples, which adds two delayed stretches to the state. The
//! discrete closed loop is `z_{k+1} = M(h)·z_k` with the zero-order-hold
//! discretisation `Φ = e^{Ah}`, `Γ = ∫₀ʰ e^{Aτ}dτ·B`; it is stable while the
//! spectral radius of M(h) is below 1.

use crate::integrate::Integrator;
use crate::job::{start, JobError};
use crate::model::Dynamics;
use crate::scene::{dispatch, DerivativeSource, Scene, SceneVisitor};
use nalgebra::{Matrix3, Matrix4};

/// The linearised plant about λ_eq.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear {
    /// `g'(λ_eq)/m`: the squared natural frequency.
    pub stiffness: f64,
    /// `4·v_dc·λ_eq³/m`: stretch acceleration per unit voltage.
    pub gain: f64,
}

/// The linearisation of `scene` about its λ_eq.
pub fn linearise(scene: &Scene) -> Result<Linear, JobError> {
    let lambda_eq = start(scene)?.require_lambda_eq(scene)?;
    Ok(dispatch(
        scene,
        LineariseVisitor {
            lambda_eq,
            phi: scene.load.v_dc,
        },
    ))
}

struct LineariseVisitor {
    lambda_eq: f64,
    phi: f64,
}

impl SceneVisitor for LineariseVisitor {
    type Output = Linear;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, _: I) -> Linear {
        let (l, phi) = (self.lambda_eq, self.phi);
        let h = 1e-6 * l;
        let dg = (model.static_force(l + h, phi) - model.static_force(l - h, phi)) / (2.0 * h);
        let dphi = 1e-6;
        let dg_dphi = (model.static_force(l, phi + dphi) - model.static_force(l, phi - dphi)) / (2.0 * dphi);
        let m = model.mass(l);
        Linear {
            stiffness: dg / m,
            gain: -dg_dphi / m,
        }
    }
}

impl Linear {
    /// Spectral radius of the sampled closed loop at tick `h`.
    pub fn spectral_radius(&self, kp: f64, kd: f64, h: f64, derivative: DerivativeSource) -> f64 {
        // e^{[[A, B], [0, 0]]·h} = [[Φ, Γ], [0, 1]].
        let aug = Matrix3::new(0.0, 1.0, 0.0, -self.stiffness, 0.0, self.gain, 0.0, 0.0, 0.0) * h;
        let e = aug.exp();
        let (p11, p12, p21, p22) = (e[(0, 0)], e[(0, 1)], e[(1, 0)], e[(1, 1)]);
        let (g1, g2) = (e[(0, 2)], e[(1, 2)]);
        let m = match derivative {
            // z = (δλ, δλ', 0, 0): u = −Kp·δλ − Kd·δλ'.
            DerivativeSource::Measured => Matrix4::new(
                p11 - g1 * kp,
                p12 - g1 * kd,
                0.0,
                0.0,
                p21 - g2 * kp,
                p22 - g2 * kd,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ),
            // z = (δλ_k, δλ'_k, δλ_{k−1}, δλ_{k−2}):
            // u = −Kp·δλ_k − Kd·(3δλ_k − 4δλ_{k−1} + δλ_{k−2})/(2h).
            DerivativeSource::Estimated => {
                let (c0, c1, c2) = (kp + kd * 1.5 / h, -kd * 2.0 / h, kd * 0.5 / h);
                Matrix4::new(
                    p11 - g1 * c0,
                    p12,
                    -g1 * c1,
                    -g1 * c2,
                    p21 - g2 * c0,
                    p22,
                    -g2 * c1,
                    -g2 * c2,
                    1.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    0.0,
                )
            }
        };
        m.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
    }

    /// The largest tick below `h_max` at which the loop is stable, by a scan
    /// refined by bisection; `None` if it is unstable already at `h_min`.
    pub fn largest_stable_tick(&self, kp: f64, kd: f64, derivative: DerivativeSource) -> Option<f64> {
        let stable = |h: f64| self.spectral_radius(kp, kd, h, derivative) < 1.0;
        let (h_min, h_max) = (1e-4, 50.0);
        if !stable(h_min) {
            return None;
        }
        let mut lo = h_min;
        let mut hi = lo;
        while hi < h_max {
            hi = (hi * 1.05).min(h_max);
            if !stable(hi) {
                break;
            }
            lo = hi;
        }
        if stable(hi) {
            return Some(h_max);
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if stable(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(lo)
    }
}

/// Whether `scene` (closed loop) stays stable when simulated at tick `h`: no
/// divergence, and the max error over its steady window below A.
pub fn simulated_stable(scene: &Scene, h: f64) -> Result<bool, JobError> {
    let s = scene.edit(|s| s.run.tick = h)?;
    let mut errors = crate::control::metrics::PeriodErrors::new(s.load.period(), s.whole_periods());
    let report = crate::job::observe_infallible(&s, &mut errors)?;
    let [first, last] = s.steady_periods();
    Ok(report.outcome.error.is_none() && errors.steady_max(first, last).is_some_and(|e| e < s.control.amplitude))
}

/// The largest stable tick by simulation, bisected to 2 % between `lo`
/// (stable) and `hi` (not); `None` if the bracket does not hold.
pub fn simulated_limit(scene: &Scene, mut lo: f64, mut hi: f64) -> Result<Option<f64>, JobError> {
    if !simulated_stable(scene, lo)? || simulated_stable(scene, hi)? {
        return Ok(None);
    }
    while hi / lo > 1.02 {
        let mid = (lo * hi).sqrt();
        if simulated_stable(scene, mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some(lo))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_undamped_spring_under_pd_at_small_tick_is_stable() {
        let plant = Linear {
            stiffness: 1.0,
            gain: 1.0,
        };
        assert!(plant.spectral_radius(1.0, 1.0, 0.01, DerivativeSource::Measured) < 1.0);
        // Without damping the sampled loop has |z| = 1 to first order.
        let r = plant.spectral_radius(1.0, 0.0, 0.01, DerivativeSource::Measured);
        assert!((r - 1.0).abs() < 1e-3, "{r}");
    }

    #[test]
    fn stiff_gains_need_short_ticks() {
        // The faster the loop, the shorter the tick it tolerates.
        let plant = Linear {
            stiffness: 1.0,
            gain: 1.0,
        };
        let slow = plant.largest_stable_tick(1.0, 2.0, DerivativeSource::Measured).unwrap();
        let fast = plant
            .largest_stable_tick(1.0, 20.0, DerivativeSource::Measured)
            .unwrap();
        assert!(fast < slow && fast > 0.05 && fast < 0.2, "{fast} vs {slow}");
        // The estimated rate lags: it tolerates less.
        let est = plant
            .largest_stable_tick(1.0, 20.0, DerivativeSource::Estimated)
            .unwrap();
        assert!(est < fast, "{est} vs {fast}");
    }
}
