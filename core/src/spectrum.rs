//! The FFT for the crates above this one.
//!
//! rustfft's planners are generic, and a generic function is compiled again
//! in every crate that calls it: `FftPlanner` (the SIMD planner, every
//! butterfly for SSE and AVX, in f32 and f64) was more than a quarter of the
//! application crate's machine code (docs/build-profile.md, "Build time").
//! [`forward`] is not generic, so rustfft is compiled once, here, beside the
//! Q-filter's. It plans with the scalar planner as the Q-filter does: its
//! results do not depend on which SIMD extensions the machine has.

pub use rustfft::num_complex::Complex;
use rustfft::FftPlannerScalar;

/// The forward DFT of `buf`, in place, unnormalised:
/// `X_k = Σ_j x_j·e^{−2πi·jk/n}`.
pub fn forward(buf: &mut [Complex<f64>]) {
    FftPlannerScalar::new().plan_fft_forward(buf.len()).process(buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cosine of 3 cycles in 16 samples puts n/2 in bins 3 and 13 and
    /// nothing elsewhere.
    #[test]
    fn a_cosine_lands_in_its_bin() {
        let n = 16;
        let mut buf: Vec<Complex<f64>> = (0..n)
            .map(|j| Complex::new((2.0 * std::f64::consts::PI * 3.0 * j as f64 / n as f64).cos(), 0.0))
            .collect();
        forward(&mut buf);
        for (k, c) in buf.iter().enumerate() {
            let want = if k == 3 || k == 13 { n as f64 / 2.0 } else { 0.0 };
            assert!((c.re - want).abs() < 1e-12 && c.im.abs() < 1e-12, "bin {k}: {c}");
        }
    }
}
