//! The two daemons as separate processes under `balloon launch`: lockstep
//! traces equal `balloon simulate`'s bit for bit and meet the controller
//! issue's error bounds (both runs through `balloon::testing`, the harness
//! users' tests take); a realtime run completes with its lateness figures;
//! nothing is left behind.

use crate::common;

use balloon::testing::Scenario;
use common::bins::{assert_nothing_left, instance, run};
use common::scratch;

fn lockstep_equals_simulate(test: &str, scene: &str, expected_pct: f64, tolerance: f64) {
    let dir = scratch(&format!("launch-{test}"));
    let launched = Scenario::new(scene)
        .set("run.mode=\"lockstep\"")
        .out(&dir)
        .launch()
        .unwrap();
    assert_eq!(launched.exit_code, 0, "{scene}: {:?}", launched.summary.error);
    let s = &launched.summary;
    let pct = s.steady_max_error_pct.unwrap();
    assert!(
        (pct - expected_pct).abs() < tolerance,
        "{scene}: {pct} % vs {expected_pct} %"
    );
    let daemons = s.daemons.as_ref().unwrap();
    assert_eq!(
        (daemons.plant_exit_code, daemons.controller_exit_code),
        (Some(0), Some(0))
    );
    let ipc = &s.loop_stats.as_ref().unwrap().ipc;
    assert!(ipc.round_trip_ns.p50 > 0);
    assert!(ipc.ticks_per_second > 1000.0);
    let instance = launched.instance.unwrap();
    let single = scratch(&format!("simulate-{test}"));
    let sim = Scenario::new(scene).out(&single).simulate().unwrap();
    assert_eq!(sim.exit_code, 0);
    let (a, b) = (
        std::fs::read(dir.join("trace.csv")).unwrap(),
        std::fs::read(single.join("trace.csv")).unwrap(),
    );
    assert!(a == b, "{scene}: the lockstep trace differs from simulate's");
    assert_eq!(
        std::fs::read(dir.join("poincare.csv")).unwrap(),
        std::fs::read(single.join("poincare.csv")).unwrap()
    );
    assert_nothing_left(&instance);
}

#[test]
fn lockstep_pd_g5_equals_simulate() {
    let _file = common::file_turn(module_path!());
    lockstep_equals_simulate("pd5", "config/fig3-pd-g5.toml", 45.4552, 0.003);
}

#[test]
fn lockstep_ilc_g5_equals_simulate() {
    let _file = common::file_turn(module_path!());
    lockstep_equals_simulate("ilc5", "config/fig4-ilc-g5.toml", 0.011493, 0.0005);
}

#[test]
fn lockstep_ilc_g7_equals_simulate() {
    let _file = common::file_turn(module_path!());
    lockstep_equals_simulate("ilc7", "config/fig4-ilc-g7.toml", 0.0005761, 0.00002);
}

#[test]
fn realtime_completes_within_a_factor_of_lockstep() {
    let _file = common::file_turn(module_path!());
    // Tick 0.05 (1000 per period) at time_scale 40: a 2.4 ms wall-clock tick,
    // 2001 ticks in about 5 s, with room on two busy cores.
    let pd = |test: &str, mode: &str| {
        let run = Scenario::new("config/fig3-pd-g5.toml")
            .out(scratch(&format!("launch-{test}")))
            .args(["--mode", mode])
            .sets(["run.tick=0.05", "run.duration=100", "metrics.steady_periods=[2, 2]"])
            .set("realtime.time_scale=40")
            .launch()
            .unwrap();
        assert_eq!(run.exit_code, 0, "{}", run.stderr);
        assert_nothing_left(run.instance.as_deref().unwrap());
        run.summary
    };
    let rt = pd("realtime", "realtime");
    let lockstep = pd("realtime-ref", "lockstep").steady_max_error.unwrap();
    let realtime = rt.steady_max_error.unwrap();
    let r = rt.loop_stats.as_ref().unwrap().realtime.as_ref().unwrap();
    eprintln!("realtime: {realtime:e} against lockstep {lockstep:e}; {r:?}");
    assert_eq!(r.ticks, 2001);
    assert!((r.period_seconds - 0.05 * 40.0 * 1.2152872405e-3).abs() < 1e-9);
    // The lateness percentiles, in order (a histogram read the wrong way round would not be).
    let late = &r.lateness_ns;
    let late = [late.p50, late.p99, late.p999, late.max];
    assert!(late.windows(2).all(|w| w[0] <= w[1]) && late[3] > 0, "{late:?}");
    // Each sample's answer is on time, late or missing, exactly one of them.
    assert_eq!(r.on_time_commands + r.late_commands + r.missing_commands, 2001);
    // Late commands are held over a tick at most now and then: the error stays
    // within a factor 1.5 of lockstep's.
    assert!(
        realtime < 1.5 * lockstep && realtime > lockstep / 1.5,
        "{realtime} vs {lockstep}"
    );
}

#[test]
fn a_plant_without_controller_gives_up_with_exit_5() {
    let _file = common::file_turn(module_path!());
    let dir = scratch("lonely-plant");
    let instance = instance("lonely");
    let out = run(
        "balloon-plant",
        &[
            "--scene",
            "config/fig3-pd-g5.toml",
            "--instance",
            &instance,
            "--set",
            "ipc.timeout=0.3",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    assert_eq!(out.status.code(), Some(5), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no peer"));
    assert_nothing_left(&instance);
}

#[test]
fn bad_input_to_launch_and_daemons_exits_2_and_starts_nothing() {
    let _file = common::file_turn(module_path!());
    let dir = scratch("launch-bad");
    let instance = instance("bad");
    for (program, args) in [
        ("balloon", vec!["launch", "--set", "passive.g=0.5"]),
        (
            "balloon",
            vec!["launch", "--set", "control.kind=ilc-pd", "--set", "run.tick=0.03"],
        ),
        ("balloon-plant", vec!["--set", "control.kp=-1"]),
        ("balloon-controller", vec!["--set", "realtime.wait=sometimes"]),
    ] {
        let mut args = args.clone();
        args.extend(["--instance", &instance, "--out", dir.to_str().unwrap()]);
        if program == "balloon-controller" {
            args.truncate(args.len() - 2);
        }
        let out = run(program, &args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{program} {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!dir.exists(), "{program} {args:?} wrote output");
    }
    assert_nothing_left(&instance);
}
