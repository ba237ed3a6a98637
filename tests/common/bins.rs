//! The workspace's binaries as the tests run them, and their output files.

pub use balloon::testing::{pids, processes_of, signal_all};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// A binary of the workspace (`balloon`, `balloon-plant`, `balloon-controller`).
pub fn bin(name: &str) -> PathBuf {
    Path::new(env!("CARGO_BIN_EXE_balloon")).with_file_name(name)
}

/// Run `name` with `args` from the repository root, to the end.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(bin(name))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

/// `balloon` with `args` from the repository root, to the end.
pub fn balloon(args: &[&str]) -> Output {
    run("balloon", args)
}

/// The stdout of a run that succeeded (else its stderr is the failure).
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A service-name prefix no other test (or run) uses.
pub fn instance(test: &str) -> String {
    format!("balloon-test-{test}-{}", std::process::id())
}

/// No process, no iceoryx2 service and no iceoryx2 node of `instance` is
/// left.
pub fn assert_nothing_left(instance: &str) {
    assert_eq!(processes_of(instance), Vec::<String>::new(), "processes left");
    let left = balloon::ipc::leftovers(instance).unwrap();
    assert!(left.is_empty(), "iceoryx2 resources left: {left:?}");
}

/// `balloon launch --scene SCENE` on an instance and a scratch folder of the
/// test's own, with `extra` arguments: the instance, the folder, the output.
pub fn launch(test: &str, scene: &str, extra: &[&str]) -> (String, PathBuf, Output) {
    let instance = instance(test);
    let dir = super::scratch(&format!("launch-{test}"));
    let mut args = vec![
        "launch",
        "--scene",
        scene,
        "--instance",
        &instance,
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend(extra);
    let out = run("balloon", &args);
    (instance, dir, out)
}

/// `balloon launch --instance INSTANCE --out DIR ARGS` started in the
/// background, from the repository root.
pub fn spawn_launch(instance: &str, dir: &Path, args: &[&str]) -> std::process::Child {
    Command::new(bin("balloon"))
        .args(["launch", "--instance", instance, "--out", dir.to_str().unwrap()])
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .spawn()
        .unwrap()
}

pub fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// A CSV file with a header row, as text fields.
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    pub fn read(path: &Path) -> Self {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut lines = text.lines();
        let split = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
        let header = split(lines.next().unwrap());
        Self {
            header,
            rows: lines.map(split).collect(),
        }
    }

    /// One column, as written.
    pub fn text(&self, name: &str) -> Vec<&str> {
        let i = self
            .header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name}"));
        self.rows.iter().map(|r| r[i].as_str()).collect()
    }

    /// One column, as numbers.
    pub fn column(&self, name: &str) -> Vec<f64> {
        self.text(name).iter().map(|v| v.parse().unwrap()).collect()
    }
}

/// Wait until `program` serves `instance` (it has started), at most 10 s.
pub fn await_start(program: &str, instance: &str) {
    let started = Instant::now();
    while pids(program, instance).is_empty() {
        assert!(started.elapsed() < Duration::from_secs(10), "{program} did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Wait until every process of `dying` (PIDs taken before they were
/// signalled) has died, within [`balloon::testing::STOP_MARGIN`]
/// ([`balloon::testing::await_death`]).
pub fn await_dead(dying: &[i32]) {
    assert!(balloon::testing::await_death(dying), "{dying:?} did not exit");
}

/// Wait until the trace has `rows` rows on disk (it is flushed every 4096 ticks).
pub fn await_trace_rows(dir: &Path, rows: usize) {
    let started = Instant::now();
    loop {
        let n = std::fs::read_to_string(dir.join("trace.csv")).map_or(0, |t| t.lines().count());
        if n > rows {
            return;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the run did not reach {rows} ticks"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}
