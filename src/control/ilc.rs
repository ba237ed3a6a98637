//! ILC-PD, paper Eqs. (17)–(19): PD plus a feed-forward learned from the
//! previous period.
//!
//! `Φ_ILC(T) = K_ILC(T)·[Φ_ILC(T − P) + Φ_PD(T − P)]`, with `P = 2π/Ω` and
//! `K_ILC = 0` before `ilc_start`, `tanh((T − ilc_start)/ilc_ramp)` after.
//! The plant is never reset between periods: this is a repetitive controller.
//! The memory holds one value per tick of the period, so the period must be a
//! whole number of ticks (checked when the scene is read).

use super::{ControlTerms, Controller, Pd, StretchSample};

/// When learning switches on, and how gently.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningSchedule {
    /// `K_ILC = 0` before this time.
    pub start: f64,
    /// Time constant of the tanh ramp after `start`.
    pub ramp: f64,
}

impl LearningSchedule {
    /// `K_ILC(T)` (Eq. 19).
    pub fn gain(&self, t: f64) -> f64 {
        if t < self.start {
            0.0
        } else {
            ((t - self.start) / self.ramp).tanh()
        }
    }
}

/// PD with a per-tick learned feed-forward.
#[derive(Debug, Clone, PartialEq)]
pub struct IlcPd {
    pd: Pd,
    schedule: LearningSchedule,
    /// `Φ_ILC + Φ_PD` one period ago, by tick within the period.
    memory: Vec<f64>,
}

impl IlcPd {
    /// `ticks_per_period` = P / tick, a whole number.
    pub fn new(pd: Pd, schedule: LearningSchedule, ticks_per_period: usize) -> Self {
        Self {
            pd,
            schedule,
            memory: vec![0.0; ticks_per_period],
        }
    }
}

impl Controller for IlcPd {
    fn learned(&self) -> Option<&[f64]> {
        Some(&self.memory)
    }

    fn restore_learned(&mut self, memory: &[f64]) -> bool {
        if memory.len() != self.memory.len() {
            return false;
        }
        self.memory.copy_from_slice(memory);
        true
    }

    fn command(&mut self, s: &StretchSample) -> ControlTerms {
        let p = self.pd.terms(s);
        let slot = (s.n % self.memory.len() as u64) as usize;
        let phi_ilc = self.schedule.gain(s.t) * self.memory[slot];
        if s.learn {
            self.memory[slot] = phi_ilc + p.phi_pd;
        }
        ControlTerms {
            voltage: self.pd.clamp.apply(p.phi_e + p.phi_pd + phi_ilc),
            lambda_d: p.lambda_d,
            error: p.error,
            phi_pd: p.phi_pd,
            phi_ilc,
            safe: false,
        }
    }
}
