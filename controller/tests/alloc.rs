//! The answering path allocates nothing, the period's checkpoint included:
//! a session answering an ILC-PD run's samples, its plans and its snapshot
//! handed to the writer, counted by an allocator that counts this thread's
//! allocations (its own test binary, so the count is no other test's).

use balloon_controller::{Checkpoint, Session, Step};
use balloon_core::scene::Scene;
use balloon_core::wire::{SampleMsg, WIRE_VERSION};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // Not during the thread's teardown (no count to keep then).
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: every call is passed on to the system allocator as it came.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn answering_and_checkpointing_allocate_nothing() {
    let scene = Scene::builtin(&[
        "control.kind=ilc-pd".into(),
        "control.kp=2".into(),
        "control.kd=8".into(),
        "run.mode=realtime".into(),
    ])
    .unwrap();
    let period = scene.control_law().learning_period().unwrap() as u64;
    let dir = std::env::temp_dir().join(format!("balloon-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let checkpoint = Checkpoint::new(dir.join("ilc.json"), &scene, "alloc").unwrap();
    let law = balloon_core::control::from_scene(&scene, 1.8172);
    let mut writer = checkpoint.writer(law.as_ref()).unwrap();
    let mut session = Session::new(&scene, law, None);
    let mut tick = |seq: u64| {
        let msg = SampleMsg {
            seq,
            t: seq as f64 * 0.01,
            lambda1: 1.8 + 0.01 * (seq as f64 * 0.003).sin(),
            lambda1_dot: 0.0,
            flags: 0,
            version: WIRE_VERSION,
            applied_seq: seq.wrapping_sub(1),
            applied_voltage: 0.1,
            reading_t: seq as f64 * 0.01,
        };
        match session.on_sample(&msg) {
            Step::Answer { command, period_closed } => {
                assert!(command.plan_len > 0);
                if let Some(k) = period_closed {
                    writer.save(session.law(), k);
                }
                period_closed
            }
            Step::End => panic!("no end sent"),
        }
    };
    // A first period, so whatever is set up once is.
    (0..period).for_each(|seq| {
        tick(seq);
    });
    let mut closed = Vec::with_capacity(3 * period as usize);
    let probe = allocations();
    drop(std::hint::black_box(Box::new(period)));
    assert_eq!(allocations(), probe + 1, "the count counts");
    let start = allocations();
    for seq in period..4 * period {
        closed.push(tick(seq));
    }
    assert_eq!(allocations() - start, 0, "allocations over 3 periods of answers");
    assert_eq!(closed.iter().flatten().copied().collect::<Vec<_>>(), [2, 3, 4]);
    drop(writer);
    let _ = std::fs::remove_dir_all(&dir);
}
