//! The controller's answer to arbitrary samples: never a panic, always a
//! finite, non-negative voltage, now and in its plan (20 000 generated
//! samples per law).

use balloon_core::control::{from_scene, ControlTerms};
use balloon_core::scene::Scene;
use balloon_core::wire::SampleMsg;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn any_sample_gets_a_safe_answer(
        kind in prop_oneof![Just("none"), Just("pd"), Just("ilc-pd")],
        seq in prop_oneof![any::<u64>(), (u64::MAX - 300)..=u64::MAX], t in any::<f64>(), lambda1 in any::<f64>(), rate in any::<f64>(), flags in any::<u32>(),
        use_rate in any::<bool>(), learn in any::<bool>(), applied_seq in any::<u64>(), applied_voltage in any::<f64>(), reading_t in any::<f64>(),
    ) {
        let scene = Scene::builtin(&[format!("control.kind={kind}"), "control.kp=2".into(), "control.kd=8".into()]).unwrap();
        let mut law = from_scene(&scene, 1.817);
        let msg = SampleMsg { seq, t, lambda1, lambda1_dot: rate, flags, version: 2, applied_seq, applied_voltage, reading_t };
        // Twice: the second sample learns what the first one's tick was said to apply.
        for msg in [msg, SampleMsg { seq: seq.wrapping_add(1), applied_seq: applied_seq.wrapping_add(7), ..msg }] {
            let cmd = balloon_controller::answer(law.as_mut(), &msg, use_rate, learn, &ControlTerms::safe(0.0), true);
            prop_assert!(cmd.voltage.is_finite() && cmd.voltage >= 0.0, "{cmd:?}");
            // So is every voltage it plans for the ticks after.
            let plan = &cmd.plan[..cmd.plan_len as usize];
            prop_assert!(plan.iter().all(|v| v.is_finite() && *v >= 0.0), "{plan:?}");
        }
    }
}
