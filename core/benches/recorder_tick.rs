//! What recording costs the tick thread: one closed-loop record into
//! `trace.csv` alone, and into `trace.csv` and `run.mcap` (`output.mcap`),
//! with the files' writer threads writing meanwhile. The row is formatted on
//! the tick (CSV); an MCAP message is only copied into its block there, and
//! printed, compressed and written on its own thread (whose CPU per message
//! is `benches/mcap.sh`'s).
//!
//! `cargo bench -p balloon-core --bench recorder_tick`

use balloon_core::control::ControlTerms;
use balloon_core::job;
use balloon_core::model::State;
use balloon_core::output::channels::LogClock;
use balloon_core::output::Recorder;
use balloon_core::scene::{ControlKind, RawScene};
use balloon_core::tick::{Observer, Record, Served};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};

/// Records between pauses: half an MCAP block, written in the pause.
const BURST: u64 = 256;

fn record(c: &mut Criterion) {
    let mut raw = RawScene::default();
    raw.control.kind = ControlKind::IlcPd;
    let scene = raw.validate().unwrap();
    let start = job::start(&scene).unwrap();
    let clock = LogClock::Physical {
        t0_seconds: scene.time_unit_seconds(),
    };
    for (name, mcap) in [("trace.csv", None), ("trace.csv + run.mcap", Some(clock))] {
        let dir = std::env::temp_dir().join(format!("balloon-bench-recorder-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut recorder = Recorder::create(&dir, 1, u64::MAX, job::tracking(&scene, &start), mcap).unwrap();
        let mut n = 0u64;
        c.bench_function(&format!("record one tick into {name}"), |b| {
            b.iter_custom(|iters| {
                let mut spent = Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    let burst = left.min(BURST);
                    let started = Instant::now();
                    for _ in 0..burst {
                        let t = n as f64 * 0.01;
                        let record = Record {
                            n,
                            t,
                            state: State::new(1.8 + 0.05 * t.sin(), 0.05 * t.cos()),
                            state_t: t,
                            voltage: 0.1 + 1e-3 * t.sin(),
                            control: Some(ControlTerms {
                                phi_pd: 1e-3 * t.cos(),
                                ..ControlTerms::safe(0.1)
                            }),
                            served: Served::Fresh,
                        };
                        recorder.record(black_box(&record)).unwrap();
                        n += 1;
                    }
                    spent += started.elapsed();
                    left -= burst;
                    std::thread::sleep(Duration::from_millis(3));
                }
                spent
            })
        });
        recorder.finish().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}

criterion_group! {
    name = benches;
    // Short: each burst of records is followed by a pause that is not measured.
    config = Criterion::default().measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(300));
    targets = record
}
criterion_main!(benches);
