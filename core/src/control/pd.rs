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
    /// The feedback of the last fresh sample, held over stale ones.
    held: Option<f64>,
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
            held: None,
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
        // The reference where the stretch was read: with a reading a
        // tick old, the error against the reference at the tick would be
        // A·Ω·tick that feedback and learning cannot remove (6.2 % of A on
        // the mock rig with a tick of delay; 0.14 % this way).
        let (lambda_d, lambda_d_dot) = self.reference.at(s.reading_t);
        let rate = match s.lambda1_dot {
            Some(rate) => rate,
            None if s.stale => self.rate.hold(),
            None => self.rate.update(s.lambda1, s.reading_t - s.t),
        };
        let error = lambda_d - s.lambda1;
        let error_dot = lambda_d_dot - rate;
        // A stale sample carries no news of the balloon: the feedback of the
        // last fresh one is held (the feed-forward goes on), rather than one
        // computed from the old stretch against a reference that has moved
        // on, which over a stall of a dozen ticks is feedback on nothing.
        let phi_pd = match self.held {
            Some(held) if s.stale => held,
            _ => self.kp * error + self.kd * error_dot,
        };
        self.held = Some(phi_pd);
        PdTerms {
            lambda_d,
            error,
            phi_e: self.excitation.at(s.t),
            phi_pd,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Clamp;
    use crate::model::VoltageLaw;

    fn sample(n: u64, lambda1: f64, stale: bool) -> Sample {
        Sample {
            n,
            t: n as f64 * 0.5,
            reading_t: n as f64 * 0.5,
            lambda1,
            lambda1_dot: None,
            learn: !stale,
            stale,
        }
    }

    #[test]
    fn a_stale_sample_holds_the_feedback_and_reports_its_error() {
        let reference = Reference {
            lambda_eq: 1.8,
            amplitude: 0.05,
            omega: 0.1,
        };
        let excitation = Excitation {
            dc: 0.1,
            ac: 0.05,
            omega: 0.1,
        };
        let mut pd = Pd::new(2.0, 8.0, reference, excitation, Clamp { v_max: None }, 0.5);
        let fresh = [pd.terms(&sample(0, 1.80, false)), pd.terms(&sample(1, 1.81, false))];
        // Ticks 2 and 3 repeat tick 1's stretch, flagged: the reference has
        // moved on, the feedback has not.
        let held = [pd.terms(&sample(2, 1.81, true)), pd.terms(&sample(3, 1.81, true))];
        for h in held {
            assert_eq!(h.phi_pd, fresh[1].phi_pd);
        }
        let (lambda_d, _) = reference.at(1.5);
        assert_eq!(held[1].error, lambda_d - 1.81);
        assert_ne!(held[1].error, fresh[1].error);
        assert_eq!(held[1].phi_e, excitation.at(1.5));
        // The next fresh sample is fed back again.
        let next = pd.terms(&sample(4, 1.84, false));
        assert_ne!(next.phi_pd, fresh[1].phi_pd);
    }
}
