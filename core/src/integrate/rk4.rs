//! The classical fourth-order Runge–Kutta method with a fixed step.

use super::{IntegrationError, Integrator, StepCounts};
use nalgebra::SMatrix;

/// Classical RK4, splitting each interval into `substeps` equal steps.
/// No allocation, four right-hand-side evaluations per step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rk4 {
    substeps: u32,
    counts: StepCounts,
}

impl Rk4 {
    /// RK4 taking `substeps ≥ 1` steps per call of [`Integrator::advance`].
    pub fn new(substeps: u32) -> Self {
        Self {
            substeps: substeps.max(1),
            counts: StepCounts::default(),
        }
    }
}

/// One classical RK4 step of size `h`.
#[inline(always)]
pub fn rk4_step<const R: usize, const C: usize, F>(
    f: &mut F,
    t: f64,
    x: &SMatrix<f64, R, C>,
    h: f64,
) -> SMatrix<f64, R, C>
where
    F: FnMut(f64, &SMatrix<f64, R, C>) -> SMatrix<f64, R, C>,
{
    let half = 0.5 * h;
    let k1 = f(t, x);
    let k2 = f(t + half, &(x + k1 * half));
    let k3 = f(t + half, &(x + k2 * half));
    let k4 = f(t + h, &(x + k3 * h));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

impl Integrator for Rk4 {
    #[inline]
    fn advance<const R: usize, const C: usize, F>(
        &mut self,
        mut f: F,
        t: f64,
        mut x: SMatrix<f64, R, C>,
        h: f64,
    ) -> Result<SMatrix<f64, R, C>, IntegrationError>
    where
        F: FnMut(f64, &SMatrix<f64, R, C>) -> SMatrix<f64, R, C>,
    {
        let n = self.substeps;
        let hs = h / f64::from(n);
        for i in 0..n {
            x = rk4_step(&mut f, t + f64::from(i) * hs, &x, hs);
        }
        self.counts.accepted += u64::from(n);
        self.counts.rhs_evals += 4 * u64::from(n);
        Ok(x)
    }

    fn counts(&self) -> StepCounts {
        self.counts
    }
}
