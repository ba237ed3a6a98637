//! Bad input everywhere, generated: scene text, `--set` overrides and wire
//! commands. Nothing may panic; what is accepted must be usable. The case
//! counts are fixed so a run reports how many inputs it tried.

use balloon::control::Clamp;
use balloon::scene::{RawScene, Scene};
use balloon::wire::CommandMsg;
use proptest::prelude::*;

/// Every dotted key a scene has.
const KEYS: &[&str] = &[
    "material.law",
    "material.jlim",
    "geometry.r1_over_h1",
    "passive.enabled",
    "passive.g",
    "passive.m",
    "passive.density_ratio",
    "load.pressure",
    "load.v_dc",
    "load.v_ac",
    "load.omega",
    "initial.lambda1",
    "initial.lambda1_dot",
    "run.mode",
    "run.duration",
    "run.tick",
    "run.substeps",
    "run.integrator",
    "run.rtol",
    "run.atol",
    "control.kind",
    "control.kp",
    "control.kd",
    "control.amplitude",
    "control.ilc_start",
    "control.ilc_ramp",
    "control.v_max",
    "control.derivative",
    "metrics.steady_periods",
    "realtime.time_scale",
    "realtime.wait",
    "realtime.deadline",
    "ipc.timeout",
    "safety.command_timeout",
    "safety.safe_voltage",
    "safety.sample_timeout",
    "safety.lockstep_wait",
    "supervise.restart",
    "supervise.backoff",
    "supervise.max_restarts",
    "output.decimate",
    "units.permittivity",
    "units.shear_modulus",
    "units.density",
    "units.r1",
    "units.h1",
    "analysis.transient",
    "analysis.duration",
    "analysis.section",
    "analysis.samples_per_period",
    "analysis.integrator",
    "analysis.seed",
    "passive.colour",
    "nosuch.key",
    "run",
];

/// Values of every kind, good and bad.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:e}")),
        (-1e6f64..1e6).prop_map(|v| v.to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("true".to_string()),
        Just("[1, 2]".to_string()),
        Just("[15, 20]".to_string()),
        Just("\"pd\"".to_string()),
        Just("ilc-pd".to_string()),
        Just("gent".to_string()),
        Just("{ a = 1 }".to_string()),
        "[ -~]{0,12}",
    ]
}

/// Every accepted scene is fully finite and passes its own checks.
fn assert_usable(scene: &Scene) {
    RawScene::clone(scene).validate().expect("an accepted scene validates");
    let json = serde_json::to_value(scene).unwrap();
    fn finite(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
            serde_json::Value::Array(a) => a.iter().all(finite),
            serde_json::Value::Object(o) => o.values().all(finite),
            _ => true,
        }
    }
    assert!(finite(&json), "{json}");
    assert!(scene.run.ticks() >= 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    /// 20 000 random texts: parsed or refused, never a panic.
    #[test]
    fn scene_text_never_panics(text in "\\PC{0,200}") {
        if let Ok(scene) = Scene::from_toml(&text, "fuzz", &[]) {
            assert_usable(&scene);
        }
    }

    /// 20 000 TOML files of known sections and keys with random values.
    #[test]
    fn scene_files_of_known_keys_never_panic(entries in prop::collection::vec((0..KEYS.len(), value()), 0..6)) {
        let text: String = entries.iter().map(|(k, v)| {
            let (section, key) = KEYS[*k].split_once('.').unwrap_or(("run", KEYS[*k]));
            format!("[{section}]\n{key} = {v}\n")
        }).collect();
        if let Ok(scene) = Scene::from_toml(&text, "fuzz", &[]) {
            assert_usable(&scene);
        }
    }

    /// 20 000 lists of `--set key=value`.
    #[test]
    fn overrides_never_panic(sets in prop::collection::vec((0..KEYS.len(), value()), 0..5)) {
        let sets: Vec<String> = sets.iter().map(|(k, v)| format!("{}={v}", KEYS[*k])).collect();
        if let Ok(scene) = Scene::builtin(&sets) {
            assert_usable(&scene);
        }
    }

    /// 20 000 commands with arbitrary bits: what is accepted, once clamped as
    /// the plant does, is a finite voltage in [0, v_max].
    #[test]
    fn wire_commands_decode_safely(
        seq in any::<u64>(), t in any::<f64>(), voltage in any::<f64>(), diag in any::<[f64; 4]>(),
        flags in any::<u32>(), v_max in prop::option::of(0.0f64..10.0),
    ) {
        let msg = CommandMsg {
            seq, t, voltage, lambda_d: diag[0], error: diag[1], phi_pd: diag[2], phi_ilc: diag[3], flags, plan_len: flags, plan: [diag[0]; balloon::wire::PLAN_TICKS],
        };
        match msg.terms() {
            Ok(terms) => {
                let applied = Clamp { v_max }.apply(terms.voltage);
                prop_assert!(applied.is_finite() && applied >= 0.0 && v_max.is_none_or(|m| applied <= m));
                prop_assert!([terms.lambda_d, terms.error, terms.phi_pd, terms.phi_ilc].iter().all(|v| v.is_finite()));
                let planned = msg.planned(seq.wrapping_add(1 + u64::from(flags % 80)));
                prop_assert!(planned.is_none_or(f64::is_finite));
            }
            Err(_) => prop_assert!(!voltage.is_finite()),
        }
    }
}
