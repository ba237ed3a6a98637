//! Q, the robustness filter of ILC-PD's period memory (Bristow, Tharayil &
//! Alleyne 2006: `u_{j+1} = Q(u_j + L·e_j)`).
//!
//! The memory is one period of a periodic signal, so Q is applied circularly,
//! in the frequency domain: an FFT of the period, each harmonic `k` of Ω
//! (bin `k`, and bin `N − k` for its negative frequency) scaled by
//!
//! ```text
//! H(k) = 1 / (1 + (k/k_c)^4)
//! ```
//!
//! then the inverse FFT. That is the magnitude squared of a 2nd-order
//! Butterworth low-pass with cut-off `k_c` (`H(k_c) = ½`), i.e. what running
//! that Butterworth forward then backward over the period would give, without
//! its start-up transients (the circular form has none).
//!
//! Why this response:
//! - zero phase (real, non-negative `H`): the filter delays nothing. A causal
//!   low-pass would shift the learned input by its group delay once per
//!   period, and that lag would accumulate period after period;
//! - `H(0) = 1` and `H ≈ 1 − (k/k_c)^4` well below the cut-off: the DC level
//!   and the low harmonics the reference and the nonlinearity call for are
//!   learned (almost) fully;
//! - a smooth roll-off, `H ≈ (k_c/k)^4` above the cut-off: the learning stops
//!   integrating sensor noise and the unmodelled high-frequency dynamics it
//!   cannot track anyway (each period would otherwise add them up again),
//!   and no sharp edge rings over the period (a brick-wall cut would).
//!
//! The FFT is planned once, in [`QFilter::new`], with rustfft's scalar planner:
//! its results do not depend on which SIMD extensions the machine has, so a
//! run reproduces bit for bit on any machine. [`QFilter::apply`] allocates nothing.

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlannerScalar};
use std::sync::Arc;

/// A zero-phase circular low-pass over one period of `len` samples.
#[derive(Clone)]
pub struct QFilter {
    cutoff: f64,
    /// `H(k)/N` by bin, the inverse FFT's `1/N` folded in.
    gain: Vec<f64>,
    forward: Arc<dyn Fft<f64>>,
    inverse: Arc<dyn Fft<f64>>,
    buffer: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl QFilter {
    /// The filter for a period of `len` samples (ticks), cut-off `cutoff`
    /// in harmonics of the period (harmonic `k` is FFT bin `k`), `cutoff > 0`.
    pub fn new(len: usize, cutoff: f64) -> Self {
        assert!(len > 0 && cutoff > 0.0, "QFilter::new({len}, {cutoff})");
        let mut planner = FftPlannerScalar::new();
        let forward = planner.plan_fft_forward(len);
        let inverse = planner.plan_fft_inverse(len);
        let scratch_len = forward.get_inplace_scratch_len().max(inverse.get_inplace_scratch_len());
        let gain = (0..len)
            .map(|bin| response(cutoff, bin.min(len - bin) as f64) / len as f64)
            .collect();
        Self {
            cutoff,
            gain,
            forward,
            inverse,
            buffer: vec![Complex::default(); len],
            scratch: vec![Complex::default(); scratch_len],
        }
    }

    /// Samples per period.
    pub fn len(&self) -> usize {
        self.gain.len()
    }

    /// Never: a period has at least one sample.
    pub fn is_empty(&self) -> bool {
        self.gain.is_empty()
    }

    /// The cut-off in harmonics of the period.
    pub fn cutoff(&self) -> f64 {
        self.cutoff
    }

    /// `H(k)`, the gain at harmonic `k` (the same for `−k`).
    pub fn response(&self, harmonic: f64) -> f64 {
        response(self.cutoff, harmonic)
    }

    /// `output = Q(input)`, both one period long.
    pub fn apply(&mut self, input: &[f64], output: &mut [f64]) {
        assert!(input.len() == self.len() && output.len() == self.len());
        for (b, &x) in self.buffer.iter_mut().zip(input) {
            *b = Complex::new(x, 0.0);
        }
        self.forward.process_with_scratch(&mut self.buffer, &mut self.scratch);
        for (b, &g) in self.buffer.iter_mut().zip(&self.gain) {
            *b *= g;
        }
        self.inverse.process_with_scratch(&mut self.buffer, &mut self.scratch);
        // H is real and even, so the result is real: the imaginary parts are rounding.
        for (y, b) in output.iter_mut().zip(&self.buffer) {
            *y = b.re;
        }
    }
}

/// `H(k) = 1 / (1 + (k/k_c)^4)`.
fn response(cutoff: f64, harmonic: f64) -> f64 {
    1.0 / (1.0 + (harmonic / cutoff).powi(4))
}

impl std::fmt::Debug for QFilter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QFilter")
            .field("len", &self.len())
            .field("cutoff", &self.cutoff)
            .finish_non_exhaustive()
    }
}

/// Two filters are equal when they filter alike (same period, same cut-off).
impl PartialEq for QFilter {
    fn eq(&self, other: &Self) -> bool {
        self.len() == other.len() && self.cutoff == other.cutoff
    }
}
