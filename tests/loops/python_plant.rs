//! A plant written in Python from docs/wire.md alone (`examples/python_plant.py`:
//! the PyPI `iceoryx2` package and the standard library, nothing of this
//! repository) takes the Rust plant's place against the Rust controller on
//! Fig. 4's ILC-PD scene, G = 5: both processes exit 0, the loop meets the
//! steady error bound, and it agrees with the Rust plant (`balloon launch`)
//! on the same scene to round-off. `.ci/run` installs the Python package.

use crate::common;

use common::bins::{assert_nothing_left, bin, instance, run, summary, Csv};
use common::scratch;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, ChildStderr, Command, Stdio};

const SCENE: &str = "config/fig4-ilc-g5.toml";

/// The Python plant's steady error (periods 15–20) must stay below this, in %
/// of A. Measured: 0.011493 % (the Rust plant's figure, as tests/loops/daemons.rs
/// has it; the paper reports 0.068 %). The bound leaves a factor 4 for
/// changes to the control law, and sits far below PD alone (45 % of A): a
/// loop that loses the learned feed-forward on the way fails it.
const STEADY_BOUND_PCT: f64 = 0.05;

/// Relative difference allowed between the two plants' steady errors.
/// Measured: 3.9e-11. Both integrate the same equations with RK4 in the
/// same operation order; what differs is round-off: glibc's `cbrt` behind
/// Python's `math.cbrt` is 1 ulp off for about half its arguments (Rust's
/// is correctly rounded), and the Rust plant's voltage and rate take a trip
/// through volts and back at its driver boundary. With a correctly rounded
/// cube root in Python the two steady errors are the same bits. The
/// tolerance is 250 times the measured difference; a modelling difference
/// moves the error by percent (measured: without the layer's λ1'² term 3.4 %,
/// with M 0.1 % larger 11 %).
const STEADY_REL_TOL: f64 = 1e-8;

/// Largest difference in λ1 allowed between the two traces, tick by tick.
/// Measured: 4.9e-15 (a few ulps of λ1 ≈ 1.8) over 100 001 ticks: the closed
/// loop does not amplify round-off. Tolerance 200 times that.
const TRACE_TOL: f64 = 1e-12;

/// A child process that is killed if the test fails before it is reaped:
/// a controller left without a plant would wait for samples forever.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn python_plant(scene: &Path, instance: &str, out: &Path) -> Reaped {
    let child = common::python()
        .arg("examples/python_plant.py")
        .args(["--scene", scene.to_str().unwrap(), "--instance", instance])
        .args(["--out", out.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    Reaped(child)
}

/// Read the plant's log until it says its ports are open (what it wrote so far).
fn await_ready(stderr: &mut BufReader<ChildStderr>) -> String {
    let mut seen = String::new();
    loop {
        let mut line = String::new();
        if stderr.read_line(&mut line).unwrap() == 0 {
            panic!("the Python plant ended before opening its ports:\n{seen}");
        }
        seen.push_str(&line);
        if line.contains("waiting for the controller") {
            return seen;
        }
    }
}

fn require_iceoryx2() {
    let probe = common::python()
        .args(["-c", "import iceoryx2"])
        .output()
        .expect("python3 runs");
    assert!(
        probe.status.success(),
        "the tests' Python cannot import iceoryx2 (run the tests with scripts/test, which \
         sets up tests/python-requirements.txt): {}",
        String::from_utf8_lossy(&probe.stderr)
    );
}

/// The scene as `balloon scene` resolves it, written where both plants read it.
fn resolve(dir: &Path, overrides: &[&str]) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let mut args = vec!["scene", "--scene", SCENE];
    for o in overrides {
        args.extend(["--set", o]);
    }
    let out = run("balloon", &args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let path = dir.join("scene.toml");
    std::fs::write(&path, &out.stdout).unwrap();
    path
}

#[test]
fn python_plant_meets_the_bound_and_agrees_with_the_rust_plant() {
    let _file = common::file_turn(module_path!());
    require_iceoryx2();
    let dir = scratch("python-plant");
    let scene = resolve(&dir, &[]);
    let scene_arg = scene.to_str().unwrap();

    // The plant first, the controller once the plant's ports are open: a
    // controller that hears nothing for safety.sample_timeout publishes the
    // safe voltage and freezes its learning for a period.
    let py = instance("python-plant");
    let py_out = dir.join("python");
    let mut plant = python_plant(&scene, &py, &py_out);
    let mut plant_log = BufReader::new(plant.0.stderr.take().unwrap());
    let mut log = await_ready(&mut plant_log);
    let controller = Command::new(bin("balloon-controller"))
        .args(["--scene", scene_arg, "--instance", &py])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut controller = Reaped(controller);
    let mut controller_stderr = controller.0.stderr.take().unwrap();
    let controller_log = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = controller_stderr.read_to_string(&mut text);
        text
    });
    plant_log.read_to_string(&mut log).unwrap();
    let plant_status = plant.0.wait().unwrap();
    let controller_status = controller.0.wait().unwrap();
    let controller_log = controller_log.join().unwrap();
    assert!(plant_status.success(), "Python plant: {plant_status}\n{log}");
    assert!(
        controller_status.success(),
        "controller: {controller_status}\n{controller_log}"
    );
    assert_nothing_left(&py);

    // The Rust plant on the same resolved scene (its trace equals `balloon
    // simulate`'s bit for bit, tests/loops/daemons.rs).
    let rs = instance("rust-plant");
    let rs_out = dir.join("rust");
    let out = run(
        "balloon",
        &[
            "launch",
            "--scene",
            scene_arg,
            "--mode",
            "lockstep",
            "--instance",
            &rs,
            "--out",
            rs_out.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&rs);

    let (p, r) = (summary(&py_out), summary(&rs_out));
    assert_eq!(r["daemons"]["plant_exit_code"], 0);
    assert_eq!(r["daemons"]["controller_exit_code"], 0);
    assert_eq!(p["exit_code"], 0);
    assert_eq!(p["ticks"], r["ticks"]);
    assert_eq!(p["steady_periods"], r["steady_periods"]);
    let (py_pct, rs_pct) = (
        p["steady_max_error_pct"].as_f64().unwrap(),
        r["steady_max_error_pct"].as_f64().unwrap(),
    );
    let rel = (py_pct - rs_pct).abs() / rs_pct;
    let (py_trace, rs_trace) = (
        Csv::read(&py_out.join("trace.csv")),
        Csv::read(&rs_out.join("trace.csv")),
    );
    let (py_l, rs_l) = (py_trace.column("lambda1"), rs_trace.column("lambda1"));
    assert_eq!(py_l.len(), rs_l.len(), "trace lengths");
    let trace_diff = py_l.iter().zip(&rs_l).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!(
        "steady error: Python plant {py_pct} %, Rust plant {rs_pct} % of A (relative difference {rel:e}); \
         max |Δλ1| {trace_diff:e}; Python plant {:.2} s, {:.0} ticks/s, round trip {}; Rust plant {:.0} ticks/s",
        p["wall_seconds"].as_f64().unwrap(),
        p["ticks_per_second"].as_f64().unwrap(),
        p["round_trip_us"],
        r["ipc"]["ticks_per_second"].as_f64().unwrap(),
    );
    assert!(py_pct < STEADY_BOUND_PCT, "steady error {py_pct} % of A");
    assert!(rel < STEADY_REL_TOL, "Python {py_pct} % vs Rust {rs_pct} %");
    assert!(trace_diff < TRACE_TOL, "traces differ by {trace_diff:e} in λ1");
}

#[test]
fn python_plant_refuses_what_it_does_not_implement_with_exit_2() {
    let _file = common::file_turn(module_path!());
    require_iceoryx2();
    for (name, overrides) in [
        ("realtime", &["run.mode=realtime"][..]),
        ("dopri5", &["run.integrator=dopri5"][..]),
        (
            "mock-rig",
            &["plant.driver=mock-rig", "control.derivative=estimated"][..],
        ),
    ] {
        let dir = scratch(&format!("python-plant-refuses-{name}"));
        let scene = resolve(&dir, overrides);
        let out_dir = dir.join("out");
        let instance = instance(&format!("python-refuses-{name}"));
        let mut plant = python_plant(&scene, &instance, &out_dir);
        let mut stderr = String::new();
        plant.0.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
        let status = plant.0.wait().unwrap();
        assert_eq!(status.code(), Some(2), "{name}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{name}: one line: {stderr}");
        assert!(
            stderr.starts_with("error: ") && stderr.contains("not supported"),
            "{name}: {stderr}"
        );
        assert!(!out_dir.exists(), "{name}: wrote output");
        assert_nothing_left(&instance);
    }
}
