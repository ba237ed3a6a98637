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

use super::{ControlTerms, Controller, Pd, QFilter, Sample};

/// When learning switches on, and how gently.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningSchedule {
    /// `K_ILC = 0` before this time.
    pub start: f64,
    /// Time constant of the tanh ramp after `start`.
    pub ramp: f64,
}

impl LearningSchedule {
    /// The scene's `control.ilc_start` and `control.ilc_ramp`.
    pub fn of(scene: &crate::scene::Scene) -> Self {
        Self {
            start: scene.control.ilc_start,
            ramp: scene.control.ilc_ramp,
        }
    }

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
    /// The last tick learned from, to correct if the plant replaced its command.
    learned_last: Option<Learned>,
}

/// What the law learned at one tick, and the terms it learned it from.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Learned {
    n: u64,
    phi_e: f64,
    phi_ilc: f64,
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
            learned_last: None,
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

impl IlcPd {
    /// Write what tick slot `slot` learned: into the memory (the paper's
    /// law), or into the period being written (with Q).
    fn write(&mut self, slot: usize, learned: f64) {
        match &mut self.q {
            None => self.memory[slot] = learned,
            Some(q) => {
                q.written[slot] = learned;
                q.learned = true;
            }
        }
    }
}

impl Controller for IlcPd {
    /// The feedback actually applied at tick `n` is `voltage − Φ_E − Φ_ILC`
    /// (the feed-forward is what the law added there): the memory learns
    /// `Φ_ILC + γ·(that)` instead of its own answer's `Φ_ILC + γ·Φ_PD`.
    /// With Q, a correction to the period's last tick, already filtered into
    /// the memory, filters it again.
    fn replaced(&mut self, n: u64, voltage: f64) {
        let Some(l) = self.learned_last.filter(|l| l.n == n) else {
            return;
        };
        let slot = (n % self.memory.len() as u64) as usize;
        self.write(slot, l.phi_ilc + self.learning_gain * (voltage - l.phi_e - l.phi_ilc));
        if let Some(q) = &mut self.q {
            if slot + 1 == self.memory.len() {
                q.filter.apply(&q.written, &mut self.memory);
                q.learned = false;
            }
        }
        self.learned_last = None;
    }

    /// The excitation and the learned feed-forward ahead (known: the memory
    /// of those ticks is the last period's), with this sample's feedback held.
    fn plan(&self, s: &Sample, terms: &ControlTerms, plan: &mut [f64]) {
        let t1 = self.pd.time_after(s, 1);
        let ahead = self.pd.excitation.ahead(t1, self.pd.tick());
        // K_ILC only grows: once it is 1 (tanh saturates), it is 1 throughout.
        let saturated = self.schedule.gain(t1) == 1.0;
        let mut slot = (s.n.wrapping_add(1) % self.memory.len() as u64) as usize;
        for (k, (v, phi_e)) in plan.iter_mut().zip(ahead).enumerate() {
            let gain = if saturated {
                1.0
            } else {
                self.schedule.gain(self.pd.time_after(s, k + 1))
            };
            *v = self.pd.clamp.apply(phi_e + terms.phi_pd + gain * self.memory[slot]);
            slot = if slot + 1 == self.memory.len() { 0 } else { slot + 1 };
        }
    }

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

    fn command(&mut self, s: &Sample) -> ControlTerms {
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
        self.learned_last = None;
        if s.learn {
            self.write(slot, phi_ilc + self.learning_gain * p.phi_pd);
            self.learned_last = Some(Learned {
                n: s.n,
                phi_e: p.phi_e,
                phi_ilc,
            });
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

#[cfg(test)]
mod tests_support {
    use super::*;
    use crate::control::{Clamp, Reference};
    use crate::model::Excitation;

    /// ILC-PD with Kp = 2, Kd = 0, learning from T = 0, four ticks a period.
    pub fn law(gamma: f64) -> IlcPd {
        let reference = Reference {
            lambda_eq: 2.0,
            amplitude: 0.0,
            omega: 1.0,
        };
        let excitation = Excitation {
            dc: 0.1,
            ac: 0.0,
            omega: 1.0,
        };
        let pd = Pd::new(2.0, 0.0, reference, excitation, Clamp { v_max: None }, 0.25);
        let schedule = LearningSchedule { start: 0.0, ramp: 1e-9 };
        IlcPd::new(pd, schedule, 4).with_learning_gain(gamma)
    }

    pub fn sample(n: u64, lambda1: f64) -> Sample {
        Sample {
            n,
            t: n as f64 * 0.25,
            reading_t: n as f64 * 0.25,
            lambda1,
            lambda1_dot: Some(0.0),
            learn: true,
            stale: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::*;
    use super::*;

    #[test]
    fn a_replaced_command_is_learned_as_applied() {
        let mut ilc = law(0.5);
        // Tick 1: e = 0.1, Φ_PD = 0.2, Φ_ILC = 0: the memory learns γ·Φ_PD = 0.1.
        let own = ilc.command(&sample(1, 1.9));
        assert!((ilc.learned().unwrap()[1] - 0.1).abs() < 1e-15);
        assert!((own.voltage - 0.3).abs() < 1e-15);
        // A correction for another tick changes nothing.
        ilc.replaced(0, 0.0);
        assert!((ilc.learned().unwrap()[1] - 0.1).abs() < 1e-15);
        // The plant held 0.25 V over tick 1 instead: the feedback that reached
        // the balloon is 0.25 − Φ_E = 0.15, and the memory learns γ·0.15.
        ilc.replaced(1, 0.25);
        assert!((ilc.learned().unwrap()[1] - 0.075).abs() < 1e-15);
        // Had the plant applied the law's own answer, nothing would change.
        let mut same = law(0.5);
        same.command(&sample(1, 1.9));
        same.replaced(1, own.voltage);
        assert!((same.learned().unwrap()[1] - 0.1).abs() < 1e-15);
    }

    #[test]
    fn with_q_a_correction_of_the_closing_tick_filters_the_memory_again() {
        let mut ilc = law(1.0).with_q_filter(1.0);
        for n in 0..4 {
            ilc.command(&sample(n, 1.9 + 0.01 * n as f64));
        }
        let closed = ilc.learned().unwrap().to_vec();
        ilc.replaced(3, 0.05);
        let q = ilc.q.as_mut().unwrap();
        // What the closing tick learned is now the applied input's.
        assert!((q.written[3] - (0.05 - 0.1)).abs() < 1e-15);
        let mut expected = vec![0.0; 4];
        let written = q.written.clone();
        q.filter.apply(&written, &mut expected);
        assert_eq!(ilc.learned().unwrap(), &expected[..]);
        assert_ne!(ilc.learned().unwrap(), &closed[..]);
    }

    #[test]
    fn a_tick_not_learned_is_not_corrected() {
        let mut ilc = law(1.0);
        ilc.command(&Sample {
            learn: false,
            ..sample(2, 1.9)
        });
        ilc.replaced(2, 5.0);
        assert_eq!(ilc.learned().unwrap()[2], 0.0);
    }
}

#[cfg(test)]
mod plan_tests {
    use super::tests_support::*;
    use super::*;

    #[test]
    fn the_plan_is_the_feed_forward_ahead_with_the_feedback_held() {
        let mut ilc = law(1.0);
        for n in 0..4 {
            ilc.command(&sample(n, 1.9 + 0.01 * n as f64));
        }
        let memory = ilc.learned().unwrap().to_vec();
        let s = sample(4, 1.95);
        let terms = ilc.command(&s);
        let mut plan = [0.0; 6];
        ilc.plan(&s, &terms, &mut plan);
        // Ticks 5..=10: slots 1, 2, 3, then 0 (just written at tick 4), 1, 2.
        let memory_now = ilc.learned().unwrap();
        for (k, v) in plan.iter().enumerate() {
            let slot = (5 + k) % 4;
            let m = if slot == 0 { memory_now[0] } else { memory[slot] };
            let expected = 0.1 + terms.phi_pd + m;
            assert!((v - expected).abs() < 1e-15, "k = {}: {v} vs {expected}", k + 1);
        }
    }
}
