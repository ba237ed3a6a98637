//! Dormand–Prince 5(4): an embedded explicit Runge–Kutta pair with adaptive
//! step size, for reference runs with `rtol`/`atol`.
//!
//! Written here rather than taken from a crate: the run loop needs to advance
//! exactly one tick at a time (the voltage may jump at every tick in closed
//! loop), keep the step size it learned across ticks, stay allocation-free, and
//! report a typed error where the Gent limit makes the problem singular. It
//! detects stiffness as Hairer's DOPRI5 does (an accepted step whose h·|λ|,
//! estimated from the last two stages, exceeds 3.25) and counts such steps. The
//! method is seven stages with the classical coefficients (Dormand & Prince
//! 1980; Hairer, Nørsett & Wanner, *Solving ODEs I*, Table 5.2).

use super::{IntegrationError, Integrator, StepCounts};
use nalgebra::SMatrix;

const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
// Fifth-order weights minus the embedded fourth-order ones.
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// Step-size controller constants (Hairer's defaults).
const SAFETY: f64 = 0.9;
const MIN_FACTOR: f64 = 0.2;
const MAX_FACTOR: f64 = 5.0;
/// Steps allowed within one tick before giving up.
const MAX_STEPS_PER_TICK: u64 = 1_000_000;

/// Adaptive Dormand–Prince 5(4) with a mixed error tolerance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dopri5 {
    rtol: f64,
    atol: f64,
    /// The step the controller proposes next, kept across ticks.
    h_next: Option<f64>,
    counts: StepCounts,
}

impl Dopri5 {
    /// An integrator keeping the local error below `atol + rtol·|x|` per component.
    pub fn new(rtol: f64, atol: f64) -> Self {
        Self {
            rtol,
            atol,
            h_next: None,
            counts: StepCounts::default(),
        }
    }

    /// One trial step: the fifth-order solution and the scaled error norm.
    #[inline(always)]
    fn trial<const R: usize, const C: usize, F>(
        &self,
        f: &mut F,
        t: f64,
        x: &SMatrix<f64, R, C>,
        k1: &SMatrix<f64, R, C>,
        h: f64,
    ) -> Trial<R, C>
    where
        F: FnMut(f64, &SMatrix<f64, R, C>) -> SMatrix<f64, R, C>,
    {
        let k2 = f(t + C2 * h, &(x + k1 * (A21 * h)));
        let k3 = f(t + C3 * h, &(x + (k1 * A31 + k2 * A32) * h));
        let k4 = f(t + C4 * h, &(x + (k1 * A41 + k2 * A42 + k3 * A43) * h));
        let k5 = f(t + C5 * h, &(x + (k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54) * h));
        let y6 = x + (k1 * A61 + k2 * A62 + k3 * A63 + k4 * A64 + k5 * A65) * h;
        let k6 = f(t + h, &y6);
        let x_new = x + (k1 * B1 + k3 * B3 + k4 * B4 + k5 * B5 + k6 * B6) * h;
        let k7 = f(t + h, &x_new);
        let err = (k1 * E1 + k3 * E3 + k4 * E4 + k5 * E5 + k6 * E6 + k7 * E7) * h;
        let mut sum = 0.0;
        for i in 0..R * C {
            let scale = self.atol + self.rtol * x[i].abs().max(x_new[i].abs());
            sum += (err[i] / scale).powi(2);
        }
        // Hairer's stiffness estimate: h·|λ| from the last two stages, both at t + h.
        let h_lambda = h * (k7 - k6).norm() / (x_new - y6).norm();
        Trial {
            x_new,
            k7,
            err: (sum / (R * C) as f64).sqrt(),
            h_lambda,
        }
    }
}

/// One trial step's result.
struct Trial<const R: usize, const C: usize> {
    x_new: SMatrix<f64, R, C>,
    k7: SMatrix<f64, R, C>,
    /// Scaled error norm (accept at ≤ 1).
    err: f64,
    /// Estimate of h·|λ| for the dominant eigenvalue λ of the Jacobian.
    h_lambda: f64,
}

/// Beyond this h·|λ| the step sits at the edge of Dormand–Prince's stability
/// region: stability, not accuracy, limits it (Hairer, Nørsett & Wanner).
const STIFF_H_LAMBDA: f64 = 3.25;

impl Integrator for Dopri5 {
    fn advance<const R: usize, const C: usize, F>(
        &mut self,
        mut f: F,
        t0: f64,
        mut x: SMatrix<f64, R, C>,
        span: f64,
    ) -> Result<SMatrix<f64, R, C>, IntegrationError>
    where
        F: FnMut(f64, &SMatrix<f64, R, C>) -> SMatrix<f64, R, C>,
    {
        let t_end = t0 + span;
        let mut t = t0;
        let mut h = self.h_next.unwrap_or(span).min(span);
        // The voltage may jump at a tick boundary, so the first stage is
        // always evaluated afresh (no first-same-as-last across ticks).
        let mut k1 = f(t, &x);
        self.counts.rhs_evals += 1;
        let mut steps = 0;
        while t < t_end {
            let remaining = t_end - t;
            let last = h >= remaining;
            let h_try = if last { remaining } else { h };
            let Trial {
                x_new,
                k7,
                err,
                h_lambda,
            } = self.trial(&mut f, t, &x, &k1, h_try);
            self.counts.rhs_evals += 6;
            steps += 1;
            if steps > MAX_STEPS_PER_TICK {
                return Err(IntegrationError::TooManySteps {
                    t,
                    limit: MAX_STEPS_PER_TICK,
                });
            }
            if err <= 1.0 && x_new.iter().all(|v| v.is_finite()) {
                self.counts.accepted += 1;
                if h_lambda > STIFF_H_LAMBDA {
                    self.counts.stiff += 1;
                }
                t = if last { t_end } else { t + h_try };
                x = x_new;
                k1 = k7;
                let factor = if err == 0.0 {
                    MAX_FACTOR
                } else {
                    (SAFETY * err.powf(-0.2)).clamp(MIN_FACTOR, MAX_FACTOR)
                };
                // A step cut short to land on the tick end says little about
                // the step the solution allows: keep the longer proposal.
                h = if last { h.max(h_try * factor) } else { h_try * factor };
            } else {
                self.counts.rejected += 1;
                let factor = if err.is_finite() {
                    (SAFETY * err.powf(-0.2)).clamp(MIN_FACTOR, 1.0)
                } else {
                    MIN_FACTOR
                };
                h = h_try * factor;
                if h <= 1e-14 * t.abs().max(1.0) {
                    return Err(IntegrationError::StepSizeUnderflow { t, h });
                }
            }
        }
        self.h_next = Some(h);
        Ok(x)
    }

    fn counts(&self) -> StepCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::State;

    #[test]
    fn harmonic_oscillator_to_tolerance() {
        // x'' = −x from (1, 0): exact solution (cos T, −sin T).
        let mut dp = Dopri5::new(1e-10, 1e-12);
        let mut x = State::new(1.0, 0.0);
        for n in 0..100 {
            x = dp
                .advance(|_, y| State::new(y[1], -y[0]), n as f64 * 0.1, x, 0.1)
                .unwrap();
        }
        let t: f64 = 10.0;
        assert!((x[0] - t.cos()).abs() < 1e-8, "{}", x[0] - t.cos());
        assert!((x[1] + t.sin()).abs() < 1e-8);
        let c = dp.counts();
        assert_eq!(c.rhs_evals, 100 + 6 * (c.accepted + c.rejected));
    }
}
