//! Time integrators behind one trait: the run loop advances a tick and does
//! not care how.
//!
//! The right-hand side is a closure `f(T, x) -> x'`, so each call site is
//! monomorphised and inlined: the trait costs nothing at run time (the
//! `rk4_step` bench compares it against the same step written out by hand).

mod dopri5;
mod rk4;

pub use dopri5::Dopri5;
pub use rk4::{rk4_step, Rk4};

use nalgebra::SMatrix;
use serde::Serialize;

/// Work done by an integrator so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StepCounts {
    /// Steps taken and kept.
    pub accepted: u64,
    /// Steps tried and thrown away (adaptive methods only).
    pub rejected: u64,
    /// Evaluations of the right-hand side.
    pub rhs_evals: u64,
    /// Accepted steps limited by stability rather than accuracy (the problem
    /// is stiff there; adaptive methods only).
    pub stiff: u64,
}

/// Why an integrator could not advance.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IntegrationError {
    #[error("step size underflow (h = {h:e}) at T = {}: the problem is too stiff or singular here", crate::units::Time(*.t))]
    StepSizeUnderflow { t: f64, h: f64 },
    #[error("more than {limit} steps in one tick at T = {}", crate::units::Time(*.t))]
    TooManySteps { t: f64, limit: u64 },
}

/// One way of advancing `x' = f(T, x)` over an interval.
///
/// The state is any fixed-size matrix: the model's `(λ1, λ1')`, or that state
/// together with tangent vectors (the Lyapunov analysis integrates both in one
/// system, so an adaptive method controls the error of both).
pub trait Integrator {
    /// Advance `x` from `t` to `t + h`. A fixed-step method may return a
    /// non-finite state; the caller checks the result against the model.
    fn advance<const R: usize, const C: usize, F>(
        &mut self,
        f: F,
        t: f64,
        x: SMatrix<f64, R, C>,
        h: f64,
    ) -> Result<SMatrix<f64, R, C>, IntegrationError>
    where
        F: FnMut(f64, &SMatrix<f64, R, C>) -> SMatrix<f64, R, C>;

    /// Work done so far.
    fn counts(&self) -> StepCounts;
}
