//! The largest Lyapunov exponent, generic over the dynamics: the state and a
//! tangent vector are integrated as one system (the variational equation),
//! and the tangent is renormalised at every sample (Benettin et al. 1980).
//!
//! The tangent's derivative `J(T, x)·v` is a forward difference of the
//! right-hand side along `v`: it needs nothing of a system but its
//! right-hand side, so the balloon (Gent law, layer, any scene's terms), the
//! Lorenz system and a map are all served by the same code. It costs one
//! evaluation beyond `f(x)`, which the state needs anyway (a central
//! difference costs two, a third more work per step for the balloon), and
//! its error, relative 1e-8, is far below what an exponent needs and below
//! the integrator's tolerance on the tangent (`h·1e-8` per step).
//! Integrating state and tangent together lets an adaptive integrator
//! control the error of both, which two nearby trajectories stepped apart
//! could not.

use balloon_core::integrate::{IntegrationError, Integrator};
use balloon_core::tick::DivergenceKind;
use nalgebra::{SMatrix, SVector};

/// A continuous-time system `x' = f(T, x)` in `N` dimensions.
pub trait Flow<const N: usize> {
    fn rhs(&self, t: f64, x: &SVector<f64, N>) -> SVector<f64, N>;
    /// Why `x` lies outside the system's domain, if it does.
    fn leaves_domain(&self, x: &SVector<f64, N>) -> Option<DivergenceKind> {
        (!x.iter().all(|v| v.is_finite())).then_some(DivergenceKind::NonFinite)
    }
}

/// A discrete-time system `x(k+1) = f(x(k))` in `N` dimensions.
pub trait Map<const N: usize> {
    fn step(&self, x: &SVector<f64, N>) -> SVector<f64, N>;
}

/// Relative size of the difference step: the square root of the machine
/// epsilon, where a forward difference's truncation and rounding errors balance.
const DIFFERENCE_STEP: f64 = 1.5e-8;

/// `J·v` for the function `f` at `x`, where `f(x) = fx`, by a forward
/// difference along `v`.
#[inline(always)]
fn directional<const N: usize>(
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, N>,
    x: &SVector<f64, N>,
    fx: &SVector<f64, N>,
    v: &SVector<f64, N>,
) -> SVector<f64, N> {
    let size = v.norm();
    if size == 0.0 {
        return SVector::zeros();
    }
    let eps = DIFFERENCE_STEP * (1.0 + x.norm());
    (f(&(x + v * (eps / size))) - fx) * (size / eps)
}

/// How often a flow is sampled and how long it is followed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Poincaré period: one sample of the section each.
    pub period: f64,
    /// Samples per period: the tangent is renormalised at each.
    pub samples_per_period: u32,
    /// Periods run before the exponent starts to be measured.
    pub transient_periods: u64,
    /// Periods over which it is measured.
    pub periods: u64,
}

/// What a run hands its watcher.
pub trait Watch<const N: usize> {
    /// Every sample after the transient (the Poincaré samples included).
    fn sample(&mut self, t: f64, x: &SVector<f64, N>);
    /// The Poincaré sample at `t = k·period` after the transient, with the running
    /// estimate of the exponent (measured since the transient ended).
    fn poincare(&mut self, k: u64, t: f64, x: &SVector<f64, N>, exponent: f64);
}

/// Why a flow could not be followed to the end.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowStop {
    #[error("left the domain ({kind:?}) between T = {} and T = {}", balloon_core::units::Time(*.t_from), balloon_core::units::Time(*.t_to))]
    Diverged {
        kind: DivergenceKind,
        t_from: f64,
        t_to: f64,
    },
    #[error(transparent)]
    Integration(IntegrationError),
}

/// Follow `flow` from `x0` at `T = 0` under `sampling`, integrating each sample
/// interval in one call of `integrator`; returns the largest exponent.
pub fn flow_exponent<const N: usize, F, I, W>(
    flow: &F,
    integrator: &mut I,
    x0: SVector<f64, N>,
    sampling: &Sampling,
    watch: &mut W,
) -> Result<f64, FlowStop>
where
    F: Flow<N>,
    I: Integrator,
    W: Watch<N>,
{
    let m = u64::from(sampling.samples_per_period.max(1));
    let dt = sampling.period / m as f64;
    let rhs = |t: f64, y: &SMatrix<f64, N, 2>| {
        let x: SVector<f64, N> = y.column(0).into();
        let v: SVector<f64, N> = y.column(1).into();
        let fx = flow.rhs(t, &x);
        let dv = directional(|z| flow.rhs(t, z), &x, &fx, &v);
        SMatrix::<f64, N, 2>::from_columns(&[fx, dv])
    };
    // Any start direction will do: the transient turns it to the most unstable one.
    let mut y = SMatrix::<f64, N, 2>::from_columns(&[x0, SVector::repeat(1.0 / (N as f64).sqrt())]);
    let mut log_growth = 0.0;
    let total = (sampling.transient_periods + sampling.periods) * m;
    let start = sampling.transient_periods * m;
    for i in 0..total {
        let t = i as f64 * dt;
        let t_next = (i + 1) as f64 * dt;
        y = integrator
            .advance(rhs, t, y, t_next - t)
            .map_err(FlowStop::Integration)?;
        let x: SVector<f64, N> = y.column(0).into();
        let size = y.column(1).norm();
        if let Some(kind) = flow
            .leaves_domain(&x)
            .or((!(size.is_finite() && size > 0.0)).then_some(DivergenceKind::NonFinite))
        {
            return Err(FlowStop::Diverged {
                kind,
                t_from: t,
                t_to: t_next,
            });
        }
        y.set_column(1, &(y.column(1) / size));
        if i < start {
            continue;
        }
        log_growth += size.ln();
        let measured = t_next - start as f64 * dt;
        watch.sample(t_next, &x);
        if (i + 1) % m == 0 {
            watch.poincare((i + 1) / m, t_next, &x, log_growth / measured);
        }
    }
    Ok(log_growth / (sampling.periods as f64 * sampling.period))
}

/// The largest exponent of `map` (per iteration) over `n` iterations after
/// `transient` ones from `x0`, and the orbit measured.
pub fn map_exponent<const N: usize, M: Map<N>>(
    map: &M,
    x0: SVector<f64, N>,
    transient: usize,
    n: usize,
) -> (f64, Vec<SVector<f64, N>>) {
    let mut x = x0;
    let mut v = SVector::<f64, N>::repeat(1.0 / (N as f64).sqrt());
    let mut log_growth = 0.0;
    let mut orbit = Vec::with_capacity(n);
    for i in 0..transient + n {
        let next = map.step(&x);
        let dv = directional(|z| map.step(z), &x, &next, &v);
        x = next;
        let size = dv.norm();
        // A zero derivative (the logistic map's crest) keeps the old direction
        // and counts as the smallest growth a float holds, not −∞.
        if size > 0.0 {
            v = dv / size;
        }
        if i >= transient {
            log_growth += size.max(f64::MIN_POSITIVE).ln();
            orbit.push(x);
        }
    }
    (log_growth / n as f64, orbit)
}
