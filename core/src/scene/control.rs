//! `[control]`: the law that closes the loop.

use super::checks::{at_least, positive};
use super::SceneError;
use serde::{Deserialize, Serialize};
use std::num::NonZeroUsize;

/// Which control law closes the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlKind {
    /// Open loop: the excitation alone.
    None,
    Pd,
    IlcPd,
}

impl ControlKind {
    /// The name a scene gives it (serde's spelling, in CSV and file names too).
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Pd => "pd",
            Self::IlcPd => "ilc-pd",
        }
    }
}

/// Where the controller's λ1' comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeSource {
    /// The plant's λ1' (the paper's assumption).
    Measured,
    /// Estimated from the λ1 samples alone, as a stretch sensor gives them.
    Estimated,
}

/// The control law. `q_filter` and `rate_filter` are cut-offs below the
/// tick's Nyquist limit, so they are checked with the other sections
/// (`scene/consistency.rs`), as is what a driver asks of `derivative`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Control {
    pub kind: ControlKind,
    pub kp: f64,
    pub kd: f64,
    /// A in `λ1d = λ_eq + A·sin(ΩT)`.
    pub amplitude: f64,
    /// Time learning switches on (ILC-PD).
    pub ilc_start: f64,
    /// Time constant of the learning ramp (ILC-PD).
    pub ilc_ramp: f64,
    /// Upper voltage limit; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
    pub derivative: DerivativeSource,
    /// ILC-PD's learning gain γ: the memory learns `Φ_ILC + γ·Φ_PD` each period.
    pub learning_gain: f64,
    /// ILC-PD's robustness filter Q: cut-off of a zero-phase low-pass over the
    /// period memory, in harmonics of Ω; absent: no filter.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_filter: Option<f64>,
    /// Cut-off of a first-order low-pass on the estimated λ1', in harmonics
    /// of Ω; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_filter: Option<f64>,
}

impl Default for Control {
    fn default() -> Self {
        Self {
            kind: ControlKind::None,
            kp: 0.0,
            kd: 0.0,
            amplitude: 0.05,
            ilc_start: 100.0,
            ilc_ramp: 50.0,
            v_max: None,
            derivative: DerivativeSource::Measured,
            learning_gain: 1.0,
            q_filter: None,
            rate_filter: None,
        }
    }
}

impl Control {
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        at_least(
            "control.kp",
            self.kp,
            0.0,
            "must be ≥ 0 (a negative gain is positive feedback)",
        )?;
        at_least(
            "control.kd",
            self.kd,
            0.0,
            "must be ≥ 0 (a negative gain is positive feedback)",
        )?;
        positive("control.amplitude", self.amplitude)?;
        at_least(
            "control.ilc_start",
            self.ilc_start,
            0.0,
            "must be ≥ 0 (the time learning starts)",
        )?;
        positive("control.ilc_ramp", self.ilc_ramp)?;
        if !(self.learning_gain > 0.0 && self.learning_gain <= 2.0) {
            return Err(SceneError::range(
                "control.learning_gain",
                self.learning_gain,
                "must lie in (0, 2] (beyond 2 the learning update overshoots even on a perfect model)",
            ));
        }
        if self.kind != ControlKind::IlcPd {
            let learning = [
                ("control.q_filter", self.q_filter.is_some()),
                ("control.learning_gain", self.learning_gain != 1.0),
            ];
            if let Some((key, _)) = learning.iter().find(|(_, set)| *set) {
                return Err(SceneError::range(
                    "control.kind",
                    self.kind.name(),
                    format!("{key} shapes the learning of ilc-pd only: set control.kind = \"ilc-pd\" or leave it out"),
                ));
            }
        }
        if let Some(v) = self.v_max {
            at_least("control.v_max", v, 0.0, "must be ≥ 0 (the amplifier's upper limit)")?;
        }
        Ok(())
    }
}

/// The control law of a validated scene, with what its checks found out:
/// code that builds or serves the law reads it here rather than work it out
/// (and guess when it does not work out).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlLaw {
    /// Open loop: the excitation alone.
    None,
    Pd,
    /// ILC-PD, whose period is a whole number of ticks: its memory holds a
    /// value for each.
    IlcPd {
        period_ticks: NonZeroUsize,
    },
}

impl ControlLaw {
    /// The ticks of the period a learning law learns over; `None` for the
    /// laws that learn nothing.
    pub fn learning_period(self) -> Option<usize> {
        match self {
            Self::IlcPd { period_ticks } => Some(period_ticks.get()),
            Self::None | Self::Pd => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::checks::assert_refused;

    #[test]
    fn gains_are_not_negative_and_learning_keys_need_ilc_pd() {
        let ilc = Control {
            kind: ControlKind::IlcPd,
            kp: 2.0,
            kd: 8.0,
            learning_gain: 2.0,
            q_filter: Some(10.0),
            v_max: Some(0.0),
            ..Control::default()
        };
        assert_eq!(ilc.validate(), Ok(()));
        assert_refused(
            Control {
                kp: -1.0,
                ..Control::default()
            }
            .validate(),
            "control.kp",
        );
        assert_refused(
            Control {
                kd: -0.5,
                ..Control::default()
            }
            .validate(),
            "control.kd",
        );
        let flat = Control {
            amplitude: 0.0,
            ..Control::default()
        };
        assert_refused(flat.validate(), "control.amplitude");
        let late = Control {
            ilc_start: -1.0,
            ..Control::default()
        };
        assert_refused(late.validate(), "control.ilc_start");
        let sudden = Control {
            ilc_ramp: 0.0,
            ..Control::default()
        };
        assert_refused(sudden.validate(), "control.ilc_ramp");
        let overshooting = Control {
            learning_gain: 3.0,
            ..ilc.clone()
        };
        assert_refused(overshooting.validate(), "control.learning_gain");
        let unlearned = Control {
            kind: ControlKind::Pd,
            ..ilc.clone()
        };
        assert_refused(unlearned.validate(), "control.kind");
        let negative = Control {
            v_max: Some(-1.0),
            ..Control::default()
        };
        assert_refused(negative.validate(), "control.v_max");
    }

    #[test]
    fn only_ilc_pd_learns_over_a_period() {
        let period_ticks = NonZeroUsize::new(5000).unwrap();
        assert_eq!(ControlLaw::IlcPd { period_ticks }.learning_period(), Some(5000));
        assert_eq!(ControlLaw::Pd.learning_period(), None);
        assert_eq!(ControlLaw::None.learning_period(), None);
    }
}
