//! Nothing in the plant or the controller grows with the number of ticks:
//! their peak resident memory after 10⁷ lockstep ticks is that after 10⁶
//! (latencies go to fixed-size histograms, the plots keep a bounded thinned
//! copy, the trace and the Poincaré section stream to disk).

use crate::common;

use common::bins::{assert_nothing_left, instance, run, summary};
use common::scratch;

/// Peak RSS of (plant, controller), KiB, after a lockstep launch of `ticks`
/// PD ticks (tick 0.01), writing every 10 000th to the trace.
fn peak_rss(ticks: u64) -> (u64, u64) {
    let instance = instance(&format!("rss-{ticks}"));
    let dir = scratch(&format!("rss-{ticks}"));
    let duration = format!("run.duration={}", ticks as f64 * 0.01);
    let out = run(
        "balloon",
        &[
            "launch",
            "--scene",
            "config/fig3-pd-g5.toml",
            "--mode",
            "lockstep",
            "--instance",
            &instance,
            "--out",
            dir.to_str().unwrap(),
            "--set",
            &duration,
            "--set",
            "output.decimate=10000",
            "--set",
            "metrics.steady_periods=[1, 1]",
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_nothing_left(&instance);
    let s = summary(&dir);
    assert_eq!(s["ticks"], ticks);
    let kib = |v: &serde_json::Value| v.as_u64().unwrap();
    (
        kib(&s["plant_max_rss_kib"]),
        kib(&s["daemons"]["controller"]["max_rss_kib"]),
    )
}

#[test]
fn peak_memory_is_flat_from_a_million_to_ten_million_ticks() {
    let _file = common::file_turn(module_path!());
    let short = peak_rss(1_000_000);
    let long = peak_rss(10_000_000);
    eprintln!("peak RSS, KiB (plant, controller): 1e6 ticks {short:?}, 1e7 ticks {long:?}");
    // Kept per tick, 10⁷ ticks would add 80 MB at a single u64 each; allow
    // 2 MiB for the allocator's noise and the period figures (one f64 per
    // 50 time units: 16 kB at 10⁷ ticks).
    assert!(long.0 <= short.0 + 2048, "plant: {short:?} → {long:?}");
    assert!(long.1 <= short.1 + 2048, "controller: {short:?} → {long:?}");
}
