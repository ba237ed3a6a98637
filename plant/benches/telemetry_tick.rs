//! What the telemetry costs the tick thread itself: one record handed to the
//! telemetry thread (a push onto its ring), with that thread draining and
//! publishing meanwhile. The loop-level cost, readers attached, is
//! `benches/telemetry.sh`'s.
//!
//! `cargo bench -p balloon-plant --bench telemetry_tick`

use balloon_core::control::ControlTerms;
use balloon_core::job;
use balloon_core::model::State;
use balloon_core::scene::{ControlKind, RawScene};
use balloon_core::tick::{Record, Served};
use balloon_plant::cycle::{LinkStatus, Watcher};
use balloon_plant::telemetry::{Telemetry, RING};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};

/// Pushes between pauses: fewer than the ring holds, so that every push
/// measured finds room (the thread drains it in the pause).
const BURST: u64 = (RING * 3 / 4) as u64;

fn push(c: &mut Criterion) {
    let mut raw = RawScene::default();
    raw.control.kind = ControlKind::IlcPd;
    let scene = raw.validate().unwrap();
    let start = job::start(&scene).unwrap();
    let instance = format!("bench-telemetry-tick-{}", std::process::id());
    let mut telemetry = Telemetry::start(&scene, &start, &format!("{instance}/telemetry"), &instance);
    let link = LinkStatus {
        round_trip_ns: Some(2000),
        ..LinkStatus::default()
    };
    let mut n = 0u64;
    c.bench_function("telemetry tick (push one record)", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let burst = left.min(BURST);
                let started = Instant::now();
                for _ in 0..burst {
                    let record = Record {
                        n,
                        t: n as f64 * 0.01,
                        state: State::new(1.8, 0.0),
                        state_t: n as f64 * 0.01,
                        voltage: 0.1,
                        control: Some(ControlTerms::safe(0.1)),
                        served: Served::Fresh,
                    };
                    telemetry.tick(black_box(&record), false, 0, &link);
                    n += 1;
                }
                spent += started.elapsed();
                left -= burst;
                std::thread::sleep(Duration::from_millis(2));
            }
            spent
        })
    });
}

criterion_group! {
    name = benches;
    // Short: each burst of pushes is followed by a pause that is not measured.
    config = Criterion::default().measurement_time(Duration::from_secs(1)).warm_up_time(Duration::from_millis(300));
    targets = push
}
criterion_main!(benches);
