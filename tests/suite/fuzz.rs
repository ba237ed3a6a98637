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

/// A study's files as two shards write them, with made-up outcomes (merge
/// reads files; nothing needs to run).
mod study_files {
    use balloon::scene::Scene;
    use balloon::study::grid::Grid;
    use balloon::study::merge::merge;
    use balloon::study::results::{check_row, ResultsFile, StudyFile};
    use balloon::study::shard::Shard;
    use balloon::study::{RunFigures, Study};
    use proptest::prelude::*;
    use std::path::{Path, PathBuf};

    pub fn study() -> Study {
        let grid = Grid::parse(&["control.kp=1:3:1".into(), "control.kd=0.5,2".into()]).unwrap();
        Study::new(Scene::builtin(&[]).unwrap(), grid).unwrap()
    }

    fn outcome(i: u64) -> RunFigures {
        let diverged = i.is_multiple_of(3);
        RunFigures {
            steady_max_error: (!diverged).then_some(1e-3 * i as f64),
            steady_max_error_pct: (!diverged).then_some(0.1 * i as f64),
            stable: i.is_multiple_of(2),
            diverged,
            error: diverged.then(|| format!("run {i}: \"non-finite\", at T = {i}")),
            ticks: 100 * i,
            wall_seconds: 0.25,
        }
    }

    /// Shards 1/2 and 2/2 of [`study`] under `root`, complete.
    pub fn shards(root: &Path) -> Vec<PathBuf> {
        let study = study();
        (1..=2)
            .map(|k| {
                let shard = Shard { k, n: 2 };
                let dir = root.join(format!("s{k}"));
                std::fs::create_dir_all(&dir).unwrap();
                StudyFile::of(&study, shard).write(&dir).unwrap();
                let mut results = ResultsFile::create(&dir, &study.grid).unwrap();
                for j in 0..shard.len(study.runs()) {
                    let i = shard.run(j);
                    results.push(&study.grid, i, &outcome(i)).unwrap();
                }
                results.flush().unwrap();
                dir
            })
            .collect()
    }

    pub fn root(name: &str) -> PathBuf {
        let root = std::env::temp_dir().join(format!(
            "balloon-fuzz-{name}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        root
    }

    /// One edit of one shard's files.
    #[derive(Debug, Clone)]
    pub enum Edit {
        /// A field of study.json (a dotted path) replaced by a JSON value.
        Json(usize, String),
        /// A byte of study.json replaced.
        JsonByte(usize, u8),
        /// A line of results.csv dropped, doubled or replaced.
        DropRow(usize),
        DoubleRow(usize),
        Row(usize, String),
        /// A field of a row of results.csv replaced.
        Field(usize, usize, String),
        /// results.csv cut at a byte.
        Cut(usize),
    }

    const JSON_FIELDS: [&str; 8] = [
        "shard.k",
        "shard.n",
        "runs",
        "fingerprint",
        "grid.0",
        "grid.1",
        "scene.run.tick",
        "scene.control.kp",
    ];

    fn token() -> impl Strategy<Value = String> {
        prop_oneof![
            any::<u64>().prop_map(|v| v.to_string()),
            (0..4u64).prop_map(|v| v.to_string()),
            any::<f64>().prop_map(|v| format!("{v:e}")),
            Just("nan".to_string()),
            Just("true".to_string()),
            Just("\"\"".to_string()),
            Just("\"control.kp=1,2,3\"".to_string()),
            Just("\"a,\"\"b\"".to_string()),
            "[ -~]{0,10}",
        ]
    }

    pub fn edit() -> impl Strategy<Value = Edit> {
        prop_oneof![
            (0..JSON_FIELDS.len(), token()).prop_map(|(f, t)| Edit::Json(f, t)),
            (any::<usize>(), any::<u8>()).prop_map(|(at, b)| Edit::JsonByte(at, b)),
            (0..8usize).prop_map(Edit::DropRow),
            (0..8usize).prop_map(Edit::DoubleRow),
            (0..8usize, token()).prop_map(|(l, t)| Edit::Row(l, t)),
            (0..8usize, 0..10usize, token()).prop_map(|(l, f, t)| Edit::Field(l, f, t)),
            (0..400usize).prop_map(Edit::Cut),
        ]
    }

    pub fn apply(dir: &Path, edit: &Edit) {
        let (json, csv) = (dir.join("study.json"), dir.join("results.csv"));
        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let at = |l: usize| l % lines.len();
        match edit {
            Edit::Json(f, token) => {
                // A file an earlier edit spoiled is left as it is.
                let Ok(mut doc) = serde_json::from_slice::<serde_json::Value>(&std::fs::read(&json).unwrap()) else {
                    return;
                };
                let pointer = format!("/{}", JSON_FIELDS[*f].replace('.', "/"));
                let value = serde_json::from_str(token).unwrap_or(serde_json::Value::String(token.clone()));
                if let Some(slot) = doc.pointer_mut(&pointer) {
                    *slot = value;
                }
                std::fs::write(&json, doc.to_string()).unwrap();
                return;
            }
            Edit::JsonByte(at, byte) => {
                let mut bytes = std::fs::read(&json).unwrap();
                let i = at % bytes.len();
                bytes[i] = *byte;
                std::fs::write(&json, bytes).unwrap();
                return;
            }
            // Nothing left to edit in a file an earlier edit emptied.
            Edit::DropRow(_) | Edit::DoubleRow(_) | Edit::Row(..) | Edit::Field(..) if lines.is_empty() => return,
            Edit::DropRow(l) => {
                lines.remove(at(*l));
            }
            Edit::DoubleRow(l) => {
                let line = lines[at(*l)].clone();
                lines.insert(at(*l), line);
            }
            Edit::Row(l, t) => {
                let i = at(*l);
                lines[i] = t.clone();
            }
            Edit::Field(l, f, t) => {
                let i = at(*l);
                let mut fields: Vec<String> = lines[i].split(',').map(String::from).collect();
                let j = f % fields.len();
                fields[j] = t.clone();
                lines[i] = fields.join(",");
            }
            Edit::Cut(b) => {
                std::fs::write(&csv, &text.as_bytes()[..(*b).min(text.len())]).unwrap();
                return;
            }
        }
        let text: String = lines.iter().map(|l| format!("{l}\n")).collect();
        std::fs::write(&csv, text).unwrap();
    }

    /// The merged study's rows, each checked as a row of its run.
    pub fn merged_rows(out: &Path, study: &Study) -> Vec<String> {
        let text = std::fs::read_to_string(out.join("results.csv")).unwrap();
        let rows: Vec<String> = text.lines().skip(1).map(String::from).collect();
        assert_eq!(rows.len() as u64, study.runs());
        for (i, row) in rows.iter().enumerate() {
            check_row(&study.grid, i as u64, row).unwrap_or_else(|e| panic!("merged row {i}: {e}"));
        }
        rows
    }

    #[test]
    fn good_shards_merge_to_rows_that_pass_their_check() {
        let root = root("good");
        let dirs = shards(&root);
        merge(&dirs, &root.join("out")).unwrap();
        let rows = merged_rows(&root.join("out"), &study());
        assert!(
            rows[0].ends_with(",\"run 0: \"\"non-finite\"\", at T = 0\""),
            "{}",
            rows[0]
        );
        let _ = std::fs::remove_dir_all(root);
    }

    /// Found while writing the fuzzing below: a study.json of shard 1/0 divided by
    /// zero, and one of shard 1/18446744073709551615 listed every missing
    /// shard (the process ran out of memory).
    #[test]
    fn a_study_json_of_an_impossible_shard_is_refused() {
        for (n, expected) in [
            ("0", "shard 1/0: K and N must be 1 ≤ K ≤ N"),
            (
                "18446744073709551615",
                "10/18446744073709551615 and 18446744073709551605 more",
            ),
        ] {
            let root = root("shard");
            let dirs = shards(&root);
            for d in &dirs {
                apply(d, &Edit::Json(1, n.into()));
            }
            let e = merge(&dirs, &root.join("out")).unwrap_err().to_string();
            assert!(e.contains(expected), "{e}");
            let _ = std::fs::remove_dir_all(root);
        }
    }

    #[test]
    fn a_shard_row_that_is_not_as_written_is_refused_naming_its_column() {
        let root = root("row");
        let dirs = shards(&root);
        apply(&dirs[1], &Edit::Field(1, 3, "nan".into()));
        let e = merge(&dirs, &root.join("out")).unwrap_err().to_string();
        assert!(
            e.contains("s2/results.csv): run 1: `steady_max_error` = `nan` is not empty or a finite number ≥ 0"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(root);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]

        /// 500 pairs of shards with up to 3 edits: merged into rows that
        /// each pass their check, or refused; never a panic, and a merge
        /// that is refused leaves no results behind it.
        #[test]
        fn edited_shards_merge_whole_or_are_refused(edits in prop::collection::vec((0..2usize, edit()), 1..4)) {
            let root = root("edits");
            let dirs = shards(&root);
            for (d, e) in &edits {
                apply(&dirs[*d], e);
            }
            let out = root.join("out");
            match merge(&dirs, &out) {
                Ok(file) => {
                    let study = file.study().unwrap();
                    merged_rows(&out, &study);
                    prop_assert_eq!(StudyFile::read(&out).unwrap().fingerprint, study.fingerprint.clone());
                }
                Err(e) => {
                    prop_assert!(!e.to_string().is_empty());
                    prop_assert!(!out.join("results.csv").exists(), "{e}");
                }
            }
            // Resuming an edited shard: continued or refused, never a panic.
            for d in &dirs {
                if let Ok(file) = StudyFile::read(d) {
                    if let Ok(study) = file.study() {
                        let _ = ResultsFile::resume(d, &study, file.shard);
                    }
                }
            }
            let _ = std::fs::remove_dir_all(root);
        }
    }
}
