//! The wire format between the plant and the controller: the contract a
//! driver in another language speaks (`docs/wire.md` gives every field's
//! offset, unit and meaning).
//!
//! Both messages are `#[repr(C)]`, fixed size, little-endian on these
//! machines, with explicit `type_name`s so that a C or Python peer opening the
//! service by the same name and layout is accepted by iceoryx2. All
//! quantities are dimensionless (time in t0, voltage in Φ0).

pub mod telemetry;

use crate::control::ControlTerms;
use iceoryx2::prelude::ZeroCopySend;

/// The version of this wire format (docs/wire.md), carried by every sample.
/// 2 added what the plant applied over the previous tick (a version-1 peer's
/// 40-byte sample is refused by iceoryx2 itself: another payload size); 3
/// renamed the sample's type (`balloon::Sample`) and service (`<instance>/sample`)
/// with the layout unchanged, so a version-2 peer is refused by name; 4 added
/// when the stretch was measured (a reading older than its tick: a sensor's
/// delay, a network's round trip), so a version-3 peer's 56-byte sample is
/// refused by iceoryx2 (another payload size).
pub const WIRE_VERSION: u32 = 4;

/// [`SampleMsg::applied_seq`] when the previous tick's voltage answered no
/// sample: the safe voltage (or, at tick 0, the driver's start-up voltage).
pub const APPLIED_NONE: u64 = u64::MAX;

/// Sample flag: the run is over; no command is expected for this sample.
pub const SAMPLE_END: u32 = 1;

/// Sample flag: the plant is in an outage and applies the safe voltage, not
/// the controller's command: do not learn from it.
pub const SAMPLE_OUTAGE: u32 = 2;
/// [`SampleMsg::flags`] bit: the sensor dropped this tick's reading and
/// `lambda1` is the last good one again; answer it, but learn nothing from it.
pub const SAMPLE_STALE: u32 = 4;

/// How many ticks ahead a command plans: the voltages its law would apply
/// at ticks seq + 1 ..= seq + 128 if no newer sample came (128 ticks: the
/// default `safety.command_timeout` of 10 ms up to 12.8 kHz; this VM stalls
/// a process for up to 7 ms now and then).
pub const PLAN_TICKS: usize = 128;

/// Command flag: the voltage is the safe voltage, not a control law's output.
pub const COMMAND_SAFE: u32 = 1;
/// Command flag: the law learned nothing from the sample this answers (an
/// outage, the period after one, a dropped reading); telemetry shows a
/// learning law as frozen then.
pub const COMMAND_FROZEN: u32 = 2;

/// Plant → controller, once per tick.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("balloon::Sample")]
pub struct SampleMsg {
    /// Tick index n, from 0; the command answering it carries the same number.
    pub seq: u64,
    /// Time of the sample, `n·tick`.
    pub t: f64,
    /// Stretch λ1.
    pub lambda1: f64,
    /// dλ1/dT, or NaN where the source cannot measure it.
    pub lambda1_dot: f64,
    /// [`SAMPLE_END`], [`SAMPLE_OUTAGE`], [`SAMPLE_STALE`]; unknown bits are ignored.
    pub flags: u32,
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// The `seq` of the command whose voltage the plant applied over the
    /// previous tick (n − 1), or [`APPLIED_NONE`]. Anything but n − 1 means the
    /// plant held an older command or applied the safe voltage: a learning
    /// controller then learns from `applied_voltage`, not from its own answer.
    pub applied_seq: u64,
    /// The voltage applied over the previous tick, as the driver reported it.
    pub applied_voltage: f64,
    /// When `lambda1` was read: `t` for a device read at the tick,
    /// earlier for one whose reading is older (a sensor's delay, a DAQ
    /// box's round trip). A controller compares the stretch with its
    /// reference at this instant, not at `t`: with a reading a tick old,
    /// comparing it with the reference at `t` is an error of A·Ω·tick that
    /// no feedback or learning removes.
    pub reading_t: f64,
}

/// What the plant applied over a tick: the command's `seq` (`None`: the safe
/// voltage) and the voltage the driver reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    pub seq: Option<u64>,
    pub voltage: f64,
}

/// Controller → plant, answering one sample.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("balloon::VoltageCommand")]
pub struct CommandMsg {
    /// The `seq` of the sample this answers.
    pub seq: u64,
    /// That sample's time.
    pub t: f64,
    /// The input voltage, already clamped to `[0, v_max]`.
    pub voltage: f64,
    /// Diagnostics for the trace, NaN where a controller does not provide
    /// them: desired stretch λ1d,
    pub lambda_d: f64,
    /// error `λ1d − λ1`,
    pub error: f64,
    /// feedback term,
    pub phi_pd: f64,
    /// learned feed-forward term.
    pub phi_ilc: f64,
    /// [`COMMAND_SAFE`], [`COMMAND_FROZEN`]; unknown bits are ignored.
    pub flags: u32,
    /// How many of `plan` are set (0 to [`PLAN_TICKS`]).
    pub plan_len: u32,
    /// `plan[k − 1]`: the voltage the law would apply at tick seq + k had it
    /// no newer sample (its feed-forward there, the feedback held), clamped.
    /// A plant whose next answer is late applies it instead of holding this
    /// command's voltage.
    pub plan: [f64; PLAN_TICKS],
}

/// Why a received command cannot be applied.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("command voltage {0} is not a finite number")]
    NonFiniteVoltage(f64),
}

impl SampleMsg {
    /// A sample of tick `seq`, after `applied` over the tick before;
    /// `lambda1_dot` `None` goes out as NaN.
    pub fn new(seq: u64, t: f64, lambda1: f64, lambda1_dot: Option<f64>, flags: u32, applied: Applied) -> Self {
        Self {
            seq,
            t,
            lambda1,
            lambda1_dot: lambda1_dot.unwrap_or(f64::NAN),
            flags,
            version: WIRE_VERSION,
            applied_seq: applied.seq.unwrap_or(APPLIED_NONE),
            applied_voltage: applied.voltage,
            reading_t: t,
        }
    }

    /// The same sample, its stretch read at `reading_t`.
    pub fn reading_at(self, reading_t: f64) -> Self {
        Self { reading_t, ..self }
    }

    /// The measured rate, if the source measured one.
    pub fn rate(&self) -> Option<f64> {
        self.lambda1_dot.is_finite().then_some(self.lambda1_dot)
    }

    /// The voltage applied over tick `seq − 1` if it was not the answer to
    /// sample `seq − 1` (a held command or the safe voltage); `None` when it
    /// was, at tick 0, or when the voltage is not a number.
    pub fn replaced_input(&self) -> Option<f64> {
        let replaced = self.seq > 0 && self.applied_seq != self.seq - 1;
        (replaced && self.applied_voltage.is_finite()).then_some(self.applied_voltage)
    }
}

impl CommandMsg {
    /// A command answering sample `seq` with a controller's terms.
    pub fn from_terms(seq: u64, t: f64, terms: &ControlTerms) -> Self {
        Self {
            seq,
            t,
            voltage: terms.voltage,
            lambda_d: terms.lambda_d,
            error: terms.error,
            phi_pd: terms.phi_pd,
            phi_ilc: terms.phi_ilc,
            flags: if terms.safe { COMMAND_SAFE } else { 0 },
            plan_len: 0,
            plan: [0.0; PLAN_TICKS],
        }
    }

    /// With the voltages planned for the ticks after this one (at most
    /// [`PLAN_TICKS`] of them).
    pub fn with_plan(mut self, plan: &[f64]) -> Self {
        let len = plan.len().min(PLAN_TICKS);
        self.plan[..len].copy_from_slice(&plan[..len]);
        self.plan_len = len as u32;
        self
    }

    /// The voltage planned for tick `n` (after this command's own), if the
    /// plan reaches it and it is a number.
    pub fn planned(&self, n: u64) -> Option<f64> {
        let k = n.checked_sub(self.seq)?;
        let v = *self.plan.get(usize::try_from(k).ok()?.checked_sub(1)?)?;
        (k <= u64::from(self.plan_len.min(PLAN_TICKS as u32)) && v.is_finite()).then_some(v)
    }

    /// The command as controller terms, refusing a non-finite voltage (the
    /// plant treats it as a missing command; it clamps the range itself).
    /// Missing diagnostics (NaN) become 0 so no NaN reaches a file.
    pub fn terms(&self) -> Result<ControlTerms, WireError> {
        if !self.voltage.is_finite() {
            return Err(WireError::NonFiniteVoltage(self.voltage));
        }
        let or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
        Ok(ControlTerms {
            voltage: self.voltage,
            lambda_d: or_zero(self.lambda_d),
            error: or_zero(self.error),
            phi_pd: or_zero(self.phi_pd),
            phi_ilc: or_zero(self.phi_ilc),
            safe: self.flags & COMMAND_SAFE != 0,
        })
    }
}

/// The services of one loop instance. Each name is used twice: once for the
/// publish-subscribe service carrying the messages, once for the event
/// service whose notifications wake a blocked reader.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// Plant → controller samples.
    pub sample: String,
    /// Controller → plant commands.
    pub command: String,
    /// Plant → any reader: the loop's telemetry ([`telemetry`]).
    pub telemetry: String,
}

impl ServiceNames {
    /// `<instance>/sample`, `<instance>/command` and `<instance>/telemetry`.
    pub fn new(instance: &str) -> Self {
        Self {
            sample: format!("{instance}/sample"),
            command: format!("{instance}/command"),
            telemetry: format!("{instance}/telemetry"),
        }
    }
}

/// The iceoryx2 node names of a loop's processes on one instance (a node
/// name has no `/`, so an instance's are dashes there).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeNames {
    pub plant: String,
    pub controller: String,
    /// The plant's telemetry thread.
    pub telemetry: String,
    /// `balloon launch --foxglove`'s bridge, without its process id.
    foxglove: String,
}

impl NodeNames {
    /// `<instance>-plant`, `<instance>-controller`,
    /// `<instance>-plant-telemetry` and `<instance>-foxglove-<pid>`.
    pub fn new(instance: &str) -> Self {
        let base = instance.replace('/', "-");
        Self {
            plant: format!("{base}-plant"),
            controller: format!("{base}-controller"),
            telemetry: format!("{base}-plant-telemetry"),
            foxglove: format!("{base}-foxglove"),
        }
    }

    /// The Foxglove bridge's node in process `pid`.
    pub fn foxglove(&self, pid: u32) -> String {
        format!("{}-{pid}", self.foxglove)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// The layout documented in docs/wire.md.
    #[test]
    fn layout_is_as_documented() {
        assert_eq!(size_of::<SampleMsg>(), 64);
        assert_eq!(
            [
                offset_of!(SampleMsg, seq),
                offset_of!(SampleMsg, t),
                offset_of!(SampleMsg, lambda1)
            ],
            [0, 8, 16]
        );
        assert_eq!(
            [
                offset_of!(SampleMsg, lambda1_dot),
                offset_of!(SampleMsg, flags),
                offset_of!(SampleMsg, version),
                offset_of!(SampleMsg, applied_seq),
                offset_of!(SampleMsg, applied_voltage),
                offset_of!(SampleMsg, reading_t)
            ],
            [24, 32, 36, 40, 48, 56]
        );
        assert_eq!(size_of::<CommandMsg>(), 64 + 8 * PLAN_TICKS);
        assert_eq!(
            [
                offset_of!(CommandMsg, seq),
                offset_of!(CommandMsg, t),
                offset_of!(CommandMsg, voltage)
            ],
            [0, 8, 16]
        );
        assert_eq!(
            [
                offset_of!(CommandMsg, lambda_d),
                offset_of!(CommandMsg, error),
                offset_of!(CommandMsg, phi_pd),
                offset_of!(CommandMsg, phi_ilc),
                offset_of!(CommandMsg, flags),
                offset_of!(CommandMsg, plan_len),
                offset_of!(CommandMsg, plan)
            ],
            [24, 32, 40, 48, 56, 60, 64]
        );
    }

    #[test]
    fn a_replaced_input_is_told_apart_from_the_own_answer() {
        let own = Applied {
            seq: Some(6),
            voltage: 0.1,
        };
        let at = |seq, applied| SampleMsg::new(seq, 0.0, 1.5, None, 0, applied);
        assert_eq!(at(7, own).replaced_input(), None);
        assert_eq!(at(8, own).replaced_input(), Some(0.1));
        let safe = Applied {
            seq: None,
            voltage: 0.0,
        };
        assert_eq!(at(8, safe).applied_seq, APPLIED_NONE);
        assert_eq!(at(8, safe).replaced_input(), Some(0.0));
        assert_eq!(at(0, safe).replaced_input(), None);
        assert_eq!(at(0, safe).version, WIRE_VERSION);
    }

    #[test]
    fn a_plan_covers_the_ticks_after_its_command_and_no_others() {
        let cmd = CommandMsg::from_terms(10, 0.1, &ControlTerms::safe(0.3)).with_plan(&[0.4, 0.5, f64::NAN]);
        assert_eq!(cmd.plan_len, 3);
        assert_eq!([cmd.planned(11), cmd.planned(12)], [Some(0.4), Some(0.5)]);
        assert_eq!(
            [cmd.planned(10), cmd.planned(9), cmd.planned(13), cmd.planned(14)],
            [None; 4]
        );
        let long = CommandMsg::from_terms(0, 0.0, &ControlTerms::safe(0.3)).with_plan(&[0.1; PLAN_TICKS + 36]);
        assert_eq!(long.plan_len as usize, PLAN_TICKS);
        assert_eq!(long.planned(PLAN_TICKS as u64), Some(0.1));
        assert_eq!(long.planned(PLAN_TICKS as u64 + 1), None);
        let mut forged = long;
        forged.plan_len = u32::MAX;
        assert_eq!(forged.planned(u64::MAX), None);
    }

    #[test]
    fn non_finite_voltages_are_refused() {
        let terms = ControlTerms {
            voltage: 0.1,
            lambda_d: 1.0,
            error: 0.0,
            phi_pd: 0.0,
            phi_ilc: 0.0,
            safe: false,
        };
        let mut msg = CommandMsg::from_terms(3, 0.03, &terms);
        assert_eq!(msg.terms().unwrap(), terms);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            msg.voltage = bad;
            assert!(msg.terms().is_err());
        }
        msg.voltage = 0.2;
        msg.phi_ilc = f64::NAN;
        assert_eq!(msg.terms().unwrap().phi_ilc, 0.0);
        let safe = CommandMsg::from_terms(4, 0.04, &ControlTerms::safe(0.0));
        assert_eq!(safe.flags, COMMAND_SAFE);
        assert!(safe.terms().unwrap().safe);
    }
}
