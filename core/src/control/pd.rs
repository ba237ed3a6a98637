//! PD control of the stretch, paper Eqs. (14)–(16).

use super::{Clamp, ControlTerms, Controller, RateEstimator, Sample};
use crate::model::{Excitation, VoltageLaw};

/// The desired trajectory `λ1d = λ_eq + A·sin(ΩT)` (Eq. 14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub lambda_eq: f64,
    pub amplitude: f64,
    pub omega: f64,
}

impl Reference {
    /// The scene's reference about the equilibrium `lambda_eq`: what the
    /// controller tracks and what the recorded error is measured against.
    pub fn of(scene: &crate::scene::Scene, lambda_eq: f64) -> Self {
        Self {
            lambda_eq,
            amplitude: scene.control.amplitude,
            omega: scene.load.omega,
        }
    }

    /// `(λ1d, dλ1d/dT)` at `t`.
    #[inline]
    pub fn at(&self, t: f64) -> (f64, f64) {
        let (s, c) = (self.omega * t).sin_cos();
        (self.lambda_eq + self.amplitude * s, self.amplitude * self.omega * c)
    }
}

/// `Φ_in = clamp(Φ_E + Kp·e + Kd·e')` with `Φ_E` the open-loop excitation.
#[derive(Debug, Clone, PartialEq)]
pub struct Pd {
    pub kp: f64,
    pub kd: f64,
    pub reference: Reference,
    /// The excitation `Φ_E = v_dc + v_ac·sin(ΩT)` the feedback adds to.
    pub excitation: Excitation,
    pub clamp: Clamp,
    rate: RateEstimator,
    /// The sampling period: the time of tick n is `n·tick`.
    tick: f64,
}

/// The PD part of a command, before clamping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdTerms {
    pub lambda_d: f64,
    pub error: f64,
    pub phi_e: f64,
    pub phi_pd: f64,
}

impl Pd {
    /// A PD controller; `tick` is the sampling period the rate estimator uses
    /// when the samples carry no measured rate.
    pub fn new(kp: f64, kd: f64, reference: Reference, excitation: Excitation, clamp: Clamp, tick: f64) -> Self {
        Self {
            kp,
            kd,
            reference,
            excitation,
            clamp,
            rate: RateEstimator::new(tick),
            tick,
        }
    }

    /// Low-pass the estimated rate (not a measured one) with cut-off `omega_c`.
    pub fn with_rate_filter(mut self, omega_c: f64) -> Self {
        self.rate = self.rate.with_low_pass(omega_c);
        self
    }

    /// The sampling period.
    pub fn tick(&self) -> f64 {
        self.tick
    }

    /// The time of the `k`-th tick after sample `s`.
    pub fn time_after(&self, s: &Sample, k: usize) -> f64 {
        s.n.saturating_add(k as u64) as f64 * self.tick
    }

    /// Error, excitation and feedback for this sample.
    pub fn terms(&mut self, s: &Sample) -> PdTerms {
        let (lambda_d, lambda_d_dot) = self.reference.at(s.t);
        let rate = match s.lambda1_dot {
            Some(rate) => rate,
            None if s.stale => self.rate.hold(),
            None => self.rate.update(s.lambda1),
        };
        let error = lambda_d - s.lambda1;
        let error_dot = lambda_d_dot - rate;
        PdTerms {
            lambda_d,
            error,
            phi_e: self.excitation.at(s.t),
            phi_pd: self.kp * error + self.kd * error_dot,
        }
    }
}

impl Controller for Pd {
    fn command(&mut self, s: &Sample) -> ControlTerms {
        let p = self.terms(s);
        ControlTerms {
            voltage: self.clamp.apply(p.phi_e + p.phi_pd),
            lambda_d: p.lambda_d,
            error: p.error,
            phi_pd: p.phi_pd,
            phi_ilc: 0.0,
            safe: false,
        }
    }

    /// The excitation ahead, with this sample's feedback held.
    fn plan(&self, s: &Sample, terms: &ControlTerms, plan: &mut [f64]) {
        let ahead = self.excitation.ahead(self.time_after(s, 1), self.tick);
        for (v, phi_e) in plan.iter_mut().zip(ahead) {
            *v = self.clamp.apply(phi_e + terms.phi_pd);
        }
    }
}
