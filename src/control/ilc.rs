//! ILC-PD, paper Eqs. (17)–(19): PD plus a feed-forward learned from the
//! previous period.
//!
//! `Φ_ILC(T) = K_ILC(T)·[Φ_ILC(T − P) + Φ_PD(T − P)]`, with `P = 2π/Ω` and
//! `K_ILC = 0` before `ilc_start`, `tanh((T − ilc_start)/ilc_ramp)` after.
//! The plant is never reset between periods: this is a repetitive controller.
//! The memory holds one value per tick of the period, so the period must be a
//! whole number of ticks (checked when the scene is read).
//!
//! Two robustness tools of learning control (Bristow, Tharayil & Alleyne
//! 2006, `u_{j+1} = Q(u_j + L·e_j)`) shape the update:
//! - the learning gain γ: the memory learns `Φ_ILC + γ·Φ_PD` (γ = 1: the paper's law);
//! - the filter Q ([`QFilter`]): the memory written over a period is filtered
//!   once, when the period closes, and the next period reads the result.
//!   Without Q the memory is updated in place, tick by tick, as in the paper.

use super::{ControlTerms, Controller, Pd, QFilter, StretchSample};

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
    /// γ: the memory learns `Φ_ILC + γ·Φ_PD`.
    learning_gain: f64,
    /// What this period reads, by tick within the period: `Φ_ILC + γ·Φ_PD`
    /// one period ago (through Q, when it is set).
    memory: Vec<f64>,
    q: Option<Filtered>,
}

/// The state of the Q-filtered update: the period being written apart from
/// the memory being read, filtered into it when the period closes.
#[derive(Debug, Clone, PartialEq)]
struct Filtered {
    filter: QFilter,
    /// `Φ_ILC + γ·Φ_PD` as written, by tick. A tick not learned keeps the
    /// value of the last period that learned it, so a period learned in part
    /// changes the memory only through the ticks it learned.
    written: Vec<f64>,
    /// The period (`n / N`) whose ticks are being written, if one is open.
    open: Option<u64>,
    /// Whether any tick of the open period was learned: a period that learned
    /// nothing (learning frozen) leaves the memory exactly as it was.
    learned: bool,
}

impl Filtered {
    /// Filter what was written into `memory` if the open period learned
    /// anything; no period is open afterwards.
    fn close(&mut self, memory: &mut [f64]) {
        if self.learned {
            self.filter.apply(&self.written, memory);
        }
        self.open = None;
        self.learned = false;
    }
}

impl IlcPd {
    /// `ticks_per_period` = P / tick, a whole number. γ = 1, no Q: the paper's law.
    pub fn new(pd: Pd, schedule: LearningSchedule, ticks_per_period: usize) -> Self {
        Self {
            pd,
            schedule,
            learning_gain: 1.0,
            memory: vec![0.0; ticks_per_period],
            q: None,
        }
    }

    /// Learn `Φ_ILC + γ·Φ_PD` each period (γ in (0, 2]).
    pub fn with_learning_gain(mut self, gamma: f64) -> Self {
        self.learning_gain = gamma;
        self
    }

    /// Filter the memory by Q once per period, cut-off `cutoff` in harmonics
    /// of Ω (FFT bins of the period). Plans the FFT: not for the real-time path.
    pub fn with_q_filter(mut self, cutoff: f64) -> Self {
        self.q = Some(Filtered {
            filter: QFilter::new(self.memory.len(), cutoff),
            written: self.memory.clone(),
            open: None,
            learned: false,
        });
        self
    }
}

impl Controller for IlcPd {
    /// What the next period reads: read at the sample closing a period (as
    /// the checkpoints are), it is already filtered by Q.
    fn learned(&self) -> Option<&[f64]> {
        Some(&self.memory)
    }

    /// The restored memory is what the next period reads, and with Q it also
    /// stands for what was written: a tick not learned in the period that
    /// follows keeps its restored value (filtered once more with the rest), and
    /// a period that learns nothing leaves it exactly as restored.
    fn restore_learned(&mut self, memory: &[f64]) -> bool {
        if memory.len() != self.memory.len() {
            return false;
        }
        self.memory.copy_from_slice(memory);
        if let Some(q) = &mut self.q {
            q.written.copy_from_slice(memory);
            q.open = None;
            q.learned = false;
        }
        true
    }

    fn command(&mut self, s: &StretchSample) -> ControlTerms {
        let p = self.pd.terms(s);
        let ticks = self.memory.len() as u64;
        let slot = (s.n % ticks) as usize;
        if let Some(q) = &mut self.q {
            // A period left without its closing tick (samples missed, or a
            // run restarted): close it before this one reads.
            let period = s.n / ticks;
            if q.open.is_some_and(|open| open != period) {
                q.close(&mut self.memory);
            }
            q.open = Some(period);
        }
        let phi_ilc = self.schedule.gain(s.t) * self.memory[slot];
        if s.learn {
            let learned = phi_ilc + self.learning_gain * p.phi_pd;
            match &mut self.q {
                None => self.memory[slot] = learned,
                Some(q) => {
                    q.written[slot] = learned;
                    q.learned = true;
                }
            }
        }
        if let Some(q) = &mut self.q {
            if slot + 1 == self.memory.len() {
                q.close(&mut self.memory);
            }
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
