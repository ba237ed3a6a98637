//! Bad input everywhere, generated: scene text, `--set` overrides and wire
//! commands. Nothing may panic; what is accepted must be usable. The case
//! counts are fixed so a run reports how many inputs it tried.

use balloon::control::Clamp;
use balloon::scene::{RawScene, Scene};
use balloon::wire::CommandMsg;
use proptest::prelude::*;

/// Every dotted key a scene has, asked of the scene's own definition: a
/// key it does not know is refused with the list of those it does
/// (`deny_unknown_fields`), and a key that is a table answers the same way
/// one level down. A key added to a section is fuzzed without a word here.
fn scene_keys() -> Vec<String> {
    fn known(section: &str) -> Option<Vec<String>> {
        let text = if section.is_empty() {
            "[nosuch]\nx = 1\n".to_string()
        } else {
            format!("[{section}]\nnosuch = 1\n")
        };
        let message = Scene::from_toml(&text, "keys", &[]).err()?.to_string();
        let probe = if section.is_empty() {
            "`nosuch`".to_string()
        } else {
            format!("`{section}.nosuch`")
        };
        // serde says "expected `a`", "expected `a` or `b`" or "expected one
        // of `a`, `b`, …".
        let (_, list) = message.split_once(&format!("{probe}: unknown field `nosuch`, expected "))?;
        let list = list.lines().next()?.trim_start_matches("one of ");
        Some(
            list.split(", ")
                .flat_map(|k| k.split(" or "))
                .map(|k| k.trim_matches('`').to_string())
                .collect(),
        )
    }
    fn walk(section: &str, keys: &mut Vec<String>) {
        for key in known(section).unwrap_or_default() {
            let dotted = if section.is_empty() {
                key
            } else {
                format!("{section}.{key}")
            };
            match known(&dotted) {
                Some(_) => walk(&dotted, keys),
                None => keys.push(dotted),
            }
        }
    }
    let mut keys = Vec::new();
    walk("", &mut keys);
    keys
}

/// [`scene_keys`], and a few no scene has.
fn keys() -> &'static [String] {
    static KEYS: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    KEYS.get_or_init(|| {
        let mut keys = scene_keys();
        keys.extend(["passive.colour", "nosuch.key", "run"].map(String::from));
        keys
    })
}

#[test]
fn the_fuzzed_keys_are_every_key_of_the_scene() {
    let keys = scene_keys();
    // Keys of every section, nested tables' among them, that a hand-kept
    // list had lost.
    for key in [
        "material.law",
        "plant.noise",
        "plant.modbus.address",
        "plant.modbus.sensor.register",
        "expect.max_faults",
        "control.q_filter",
        "control.learning_gain",
        "control.rate_filter",
        "output.mcap",
        "ipc.telemetry",
        "safety.resume_ramp",
        "analysis.seed",
    ] {
        assert!(keys.iter().any(|k| k == key), "{key} is not in {keys:?}");
    }
    assert!(keys.len() > 90, "{} keys: {keys:?}", keys.len());
    assert!(
        !keys.iter().any(|k| k.ends_with(".nosuch") || k.contains('`')),
        "{keys:?}"
    );
}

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
    fn scene_files_of_known_keys_never_panic(entries in prop::collection::vec((0..keys().len(), value()), 0..6)) {
        let text: String = entries.iter().map(|(k, v)| {
            let dotted = keys()[*k].as_str();
            let (section, key) = dotted.rsplit_once('.').unwrap_or(("run", dotted));
            format!("[{section}]\n{key} = {v}\n")
        }).collect();
        if let Ok(scene) = Scene::from_toml(&text, "fuzz", &[]) {
            assert_usable(&scene);
        }
    }

    /// 20 000 lists of `--set key=value`.
    #[test]
    fn overrides_never_panic(sets in prop::collection::vec((0..keys().len(), value()), 0..5)) {
        let sets: Vec<String> = sets.iter().map(|(k, v)| format!("{}={v}", keys()[*k])).collect();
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
