//! ILC-PD's learned feed-forward on disk, so a restarted controller picks up
//! where the last one left off.
//!
//! Written at each completed period, atomically (a temporary file, then a
//! rename: `write_json_atomic`), by a thread of its own ([`CheckpointWriter`]).
//! A file is used only if it is well-formed, carries a matching checksum,
//! and was written for the same instance and the same scene (the resolved
//! scene's fingerprint, [`Scene::fingerprint`], the one a study's shards
//! are matched by); anything else is refused with the reason, and the
//! controller starts without it.
//!
//! Format 2 (this one) took that fingerprint in place of format 1's FNV-1a
//! of the scene's TOML text: a format-1 file, left by a controller of
//! before, is refused for its format, and the controller it would have
//! served starts afresh (its learning is not carried across the upgrade).
//!
//! What is guaranteed: a controller that dies at any point (killed
//! mid-write too) leaves the last complete file or the new one, never a
//! mix, and the controller restarted after it reads that at once. What is
//! not: durability. There is no fsync (`write_json_atomic` has none), so
//! after a power cut or a kernel crash the file may hold an older period
//! or, on a filesystem that does not write a file's data before its rename,
//! be damaged: the checksum then refuses it and the controller starts
//! afresh. The checkpoint serves a restarted controller, not a rebooted
//! machine; an fsync, harmless to the loop on the writer's thread, would
//! still make the disk the plant's trace goes to commit at every period.

use balloon_core::control::Controller;
use balloon_core::scene::{Scene, SceneError};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use triple_buffer::{triple_buffer, Input, Output};

const FORMAT: &str = "balloon-ilc-checkpoint/2";

/// Where and for what a controller keeps its checkpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checkpoint {
    path: PathBuf,
    instance: String,
    fingerprint: String,
}

/// Why a checkpoint file was refused.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("unreadable")]
    Unreadable(#[source] std::io::Error),
    #[error("not a checkpoint")]
    Malformed(#[source] serde_json::Error),
    #[error("corrupt: {0}")]
    Corrupt(String),
    #[error("written for another {0}")]
    Mismatched(&'static str),
}

/// Saves snapshots off the control loop's thread, without allocating or
/// waiting on it; dropping it waits for the newest one to reach the file.
///
/// The hand-off is a triple buffer (the `triple_buffer` crate): three
/// preallocated snapshots, one the loop fills, one the writer thread
/// writes, one pending between them, exchanged by a single atomic swap on
/// either side. So [`CheckpointWriter::save`] is a copy of the memory
/// into a buffer it owns, a swap, and a wake-up of the writer; it never
/// waits for the writer, whatever the writer is doing, and a snapshot saved
/// while the writer is still busy replaces the pending one (the newest
/// period wins, and period and memory always travel together). A channel
/// would allocate or block (or drop the newest snapshot when full), and a
/// mutex would let a descheduled writer thread holding it stall the loop;
/// the crate is small, dependency-light (`crossbeam-utils`, already in the
/// tree) and widely used, which a hand-rolled lock-free exchange is not.
pub struct CheckpointWriter {
    input: Input<Snapshot>,
    /// Set when the loop is done: the writer writes what is pending and ends.
    closed: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// What the loop hands over: the memory after `period` completed periods.
#[derive(Debug, Clone)]
struct Snapshot {
    period: u64,
    memory: Vec<f64>,
}

impl CheckpointWriter {
    /// Hand what `law` has learned over `period` completed periods to the
    /// writer: a copy into a preallocated buffer (no allocation, no lock).
    pub fn save(&mut self, law: &dyn Controller, period: u64) {
        let Some(memory) = law.learned() else {
            return;
        };
        let snapshot = self.input.input_buffer_mut();
        snapshot.period = period;
        // The law's memory keeps its length, and every buffer was made with
        // that capacity: this copies, never grows.
        snapshot.memory.clear();
        snapshot.memory.extend_from_slice(memory);
        self.input.publish();
        if let Some(thread) = &self.thread {
            thread.thread().unpark();
        }
    }
}

impl Drop for CheckpointWriter {
    fn drop(&mut self) {
        // After the last publish: the writer sees the flag, then what is pending.
        self.closed.store(true, Ordering::Release);
        if let Some(thread) = self.thread.take() {
            thread.thread().unpark();
            let _ = thread.join();
        }
    }
}

/// The writer thread: write each snapshot handed over (the newest, when
/// several came while it was writing), sleep between them, and when the
/// loop is done write what is still pending and end.
fn write_snapshots(target: &Checkpoint, mut output: Output<Snapshot>, closed: &AtomicBool) {
    loop {
        // The flag first: set after the last publish, so once it is seen
        // the update below sees that publish.
        let closing = closed.load(Ordering::Acquire);
        if output.update() {
            let snapshot = output.output_buffer();
            target.write(snapshot.period, &snapshot.memory);
        } else if closing {
            return;
        } else {
            // An unpark between the update and here is not lost: park returns at once.
            std::thread::park();
        }
    }
}

/// The file as read.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    format: String,
    instance: String,
    scene_fingerprint: String,
    /// The number of completed periods the memory was learned over.
    period: u64,
    memory: Vec<f64>,
    checksum: String,
}

/// The file as written: [`File`]'s fields in its order, borrowed from the
/// snapshot rather than copied.
#[derive(Serialize)]
struct FileRef<'a> {
    format: &'a str,
    instance: &'a str,
    scene_fingerprint: &'a str,
    period: u64,
    memory: &'a [f64],
    checksum: String,
}

/// FNV-1a, 64 bits: the memory's checksum, against a damaged file (not a
/// defence against a forged one).
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> String {
    let hash = bytes.into_iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    });
    format!("{hash:016x}")
}

fn checksum(memory: &[f64]) -> String {
    fnv1a(memory.iter().flat_map(|v| v.to_le_bytes()))
}

impl Checkpoint {
    /// The checkpoint at `path` of `instance` serving `scene`; an error
    /// only for a scene that cannot be written as TOML to fingerprint it.
    pub fn new(path: PathBuf, scene: &Scene, instance: &str) -> Result<Self, SceneError> {
        Ok(Self {
            path,
            instance: instance.to_string(),
            fingerprint: scene.fingerprint()?,
        })
    }

    /// Save what `law` has learned over `period` completed periods, in this
    /// thread (nothing for a law that learns nothing).
    pub fn save(&self, law: &dyn Controller, period: u64) {
        if let Some(memory) = law.learned() {
            self.write(period, memory);
        }
    }

    fn write(&self, period: u64, memory: &[f64]) {
        let file = FileRef {
            format: FORMAT,
            instance: &self.instance,
            scene_fingerprint: &self.fingerprint,
            period,
            memory,
            checksum: checksum(memory),
        };
        if let Err(e) = balloon_core::output::write_json_atomic(&self.path, &file) {
            tracing::warn!("cannot write the checkpoint {}: {e}", self.path.display());
        }
    }

    /// A writer that saves `law`'s snapshots on its own thread, so the
    /// control loop never waits for the serialisation, the checksum and
    /// the write (milliseconds, and more when the disk is busy). `None` for
    /// a law that learns nothing, or when no thread can be had (logged: the
    /// run goes on without checkpoints).
    pub fn writer(&self, law: &dyn Controller) -> Option<CheckpointWriter> {
        let empty = Snapshot {
            period: 0,
            memory: law.learned()?.to_vec(),
        };
        let (input, output) = triple_buffer(&empty);
        let closed = Arc::new(AtomicBool::new(false));
        let target = self.clone();
        let flag = Arc::clone(&closed);
        let spawned = std::thread::Builder::new()
            .name("checkpoint".into())
            .spawn(move || write_snapshots(&target, output, &flag));
        match spawned {
            Ok(thread) => Some(CheckpointWriter {
                input,
                closed,
                thread: Some(thread),
            }),
            Err(e) => {
                tracing::error!("no checkpoint writer ({e}): {} is not kept", self.path.display());
                None
            }
        }
    }

    /// Read the file, check it, and hand the memory to `law`: the completed
    /// periods it holds, or `None` (no file, or a refused one: logged).
    pub fn restore(&self, law: &mut dyn Controller) -> Option<u64> {
        if !self.path.exists() {
            return None;
        }
        match self.load().and_then(|file| {
            if law.restore_learned(&file.memory) {
                Ok(file.period)
            } else {
                Err(CheckpointError::Mismatched(
                    "controller (its period has another number of ticks)",
                ))
            }
        }) {
            Ok(period) => {
                tracing::warn!(
                    "restored the learned feed-forward of {period} periods from {}",
                    self.path.display()
                );
                Some(period)
            }
            Err(e) => {
                tracing::error!(
                    "refusing the checkpoint {}: {}; starting without it",
                    self.path.display(),
                    balloon_core::daemon::Chain(&e)
                );
                None
            }
        }
    }

    fn load(&self) -> Result<File, CheckpointError> {
        let text = std::fs::read_to_string(&self.path).map_err(CheckpointError::Unreadable)?;
        let file: File = serde_json::from_str(&text).map_err(CheckpointError::Malformed)?;
        if file.format != FORMAT {
            return Err(CheckpointError::Corrupt(format!(
                "format {:?}, expected {FORMAT:?}",
                file.format
            )));
        }
        if checksum(&file.memory) != file.checksum || file.memory.iter().any(|v| !v.is_finite()) {
            return Err(CheckpointError::Corrupt(
                "the checksum does not match the memory".into(),
            ));
        }
        if file.instance != self.instance {
            return Err(CheckpointError::Mismatched("instance"));
        }
        if file.scene_fingerprint != self.fingerprint {
            return Err(CheckpointError::Mismatched("scene"));
        }
        Ok(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use balloon_core::control::Sample;
    use proptest::prelude::*;

    fn ilc_law(scene: &Scene) -> Box<dyn Controller> {
        balloon_core::control::from_scene(scene, 1.817)
    }

    fn scene() -> Scene {
        Scene::builtin(&[
            "control.kind=ilc-pd".into(),
            "control.kp=2".into(),
            "control.kd=8".into(),
        ])
        .unwrap()
    }

    /// A fresh folder for one test, removed when the test ends.
    struct Scratch(PathBuf);

    impl Scratch {
        fn join(&self, file: impl AsRef<std::path::Path>) -> PathBuf {
            self.0.join(file)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn dir(name: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("balloon-checkpoint-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        Scratch(d)
    }

    fn learn(law: &mut dyn Controller, ticks: u64) {
        for n in 0..ticks {
            let t = n as f64 * 0.01;
            law.command(&Sample {
                n,
                t,
                reading_t: t,
                lambda1: 1.8 + 0.01 * (t * 0.3).sin(),
                lambda1_dot: Some(0.0),
                learn: true,
                stale: false,
            });
        }
    }

    #[test]
    fn round_trip_restores_the_memory_exactly() {
        let scene = scene();
        let scratch = dir("round");
        let path = scratch.join("ilc.json");
        let cp = Checkpoint::new(path.clone(), &scene, "i1").unwrap();
        let mut law = ilc_law(&scene);
        learn(law.as_mut(), 12_000);
        cp.save(law.as_ref(), 2);
        let mut fresh = ilc_law(&scene);
        assert_eq!(cp.restore(fresh.as_mut()), Some(2));
        assert_eq!(fresh.learned(), law.learned());
    }

    #[test]
    fn corrupt_or_mismatched_files_are_refused() {
        let scene = scene();
        let d = dir("refuse");
        let path = d.join("ilc.json");
        let cp = Checkpoint::new(path.clone(), &scene, "i1").unwrap();
        let mut law = ilc_law(&scene);
        learn(law.as_mut(), 6000);
        cp.save(law.as_ref(), 1);
        let good = std::fs::read_to_string(&path).unwrap();
        // Another instance, another scene: refused.
        let other_instance = Checkpoint::new(path.clone(), &scene, "i2").unwrap();
        assert!(matches!(
            other_instance.load(),
            Err(CheckpointError::Mismatched("instance"))
        ));
        let other_scene = Scene::builtin(&["control.kind=ilc-pd".into(), "control.kp=3".into()]).unwrap();
        let other = Checkpoint::new(path.clone(), &other_scene, "i1").unwrap();
        assert!(matches!(other.load(), Err(CheckpointError::Mismatched("scene"))));
        // A file of format 1 (its scene fingerprinted by FNV-1a), left by a
        // controller of before: refused for its format.
        std::fs::write(&path, good.replace(FORMAT, "balloon-ilc-checkpoint/1")).unwrap();
        assert!(matches!(cp.load(), Err(CheckpointError::Corrupt(e)) if e.contains("checkpoint/1")));
        // A flipped digit in the memory: the checksum catches it.
        let idx = good.find("\"memory\"").unwrap() + 20;
        let mut bytes = good.clone().into_bytes();
        bytes[idx] = if bytes[idx] == b'1' { b'2' } else { b'1' };
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(cp.load(), Err(CheckpointError::Corrupt(_))), "{:?}", cp.load());
        // Truncated: not JSON.
        std::fs::write(&path, &good[..good.len() / 2]).unwrap();
        assert!(matches!(cp.load(), Err(CheckpointError::Malformed(_))));
        let mut fresh = ilc_law(&scene);
        assert_eq!(cp.restore(fresh.as_mut()), None);
        assert!(
            fresh.learned().unwrap().iter().all(|&v| v == 0.0),
            "a refused file is never used"
        );
    }

    #[test]
    fn the_writer_leaves_whole_files_and_the_newest_period_last() {
        let scene = scene();
        let scratch = dir("writer");
        let path = scratch.join("ilc.json");
        let cp = Checkpoint::new(path.clone(), &scene, "i1").unwrap();
        let mut law = ilc_law(&scene);
        let ticks = law.learned().unwrap().len();
        let mut writer = cp.writer(law.as_ref()).expect("ILC-PD learns");
        // A reader all along: every file it finds is whole, its memory the
        // one saved with its period (each save k fills the memory with k).
        let done = Arc::new(AtomicBool::new(false));
        // The newest period the reader has found, as it goes.
        let found = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let reader = {
            let (cp, done, found) = (cp.clone(), Arc::clone(&done), Arc::clone(&found));
            std::thread::spawn(move || {
                let mut seen = 0;
                while !done.load(Ordering::Acquire) {
                    match cp.load() {
                        Ok(file) => {
                            assert!(
                                file.memory.iter().all(|&v| v == file.period as f64),
                                "period {}",
                                file.period
                            );
                            assert!(file.period >= seen, "{} after {seen}", file.period);
                            seen = file.period;
                            found.store(seen, Ordering::Release);
                        }
                        Err(CheckpointError::Unreadable(_)) => assert_eq!(seen, 0, "the file went away"),
                        Err(e) => panic!("{e}"),
                    }
                }
                seen
            })
        };
        let mut memory = vec![0.0; ticks];
        let mut save = |writer: &mut CheckpointWriter, periods: std::ops::RangeInclusive<u64>| {
            for period in periods {
                memory.fill(period as f64);
                assert!(law.restore_learned(&memory));
                writer.save(law.as_ref(), period);
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        };
        save(&mut writer, 1..=50);
        // Written while the loop goes on, not only at its end.
        let asked = std::time::Instant::now();
        while cp.load().map(|f| f.period).ok() != Some(50) {
            assert!(asked.elapsed().as_secs() < 20, "period 50 never reached the file");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        // The reader reads while the writes go on: it has found period 50
        // (on a loaded machine its thread may start late; wait for it).
        while found.load(Ordering::Acquire) < 50 {
            assert!(asked.elapsed().as_secs() < 20, "the reader never found period 50");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        save(&mut writer, 51..=100);
        // Dropped: the last snapshot is written before the drop returns.
        drop(writer);
        done.store(true, Ordering::Release);
        let last = reader.join().unwrap();
        assert!((50..=100).contains(&last), "the reader's newest period: {last}");
        let mut fresh = ilc_law(&scene);
        assert_eq!(cp.restore(fresh.as_mut()), Some(100));
        assert_eq!(fresh.learned(), Some(&vec![100.0; ticks][..]));
    }

    #[test]
    fn a_law_that_learns_nothing_gets_no_writer() {
        let scene = Scene::builtin(&["control.kind=pd".into()]).unwrap();
        let scratch = dir("pd");
        let path = scratch.join("pd.json");
        let cp = Checkpoint::new(path.clone(), &scene, "i1").unwrap();
        let law = balloon_core::control::from_scene(&scene, 1.817);
        assert!(cp.writer(law.as_ref()).is_none());
        cp.save(law.as_ref(), 1);
        assert!(!path.exists());
    }

    /// A checkpoint file as a fuzzer writes it: each field right or wrong,
    /// the checksum computed over the memory or not.
    #[derive(Debug, Clone)]
    struct Forged {
        format: bool,
        instance: bool,
        scene: bool,
        period: u64,
        /// The law's length, plus this (mod 3) minus 1.
        length: usize,
        values: Vec<f64>,
        checksum: bool,
        /// A byte of the text replaced, if any.
        flip: Option<(usize, u8)>,
    }

    fn forged() -> impl Strategy<Value = Forged> {
        let value = prop_oneof![
            4 => -1.0f64..1.0,
            1 => any::<f64>(),
            1 => Just(f64::MAX),
            1 => Just(f64::NAN),
        ];
        (
            [prop::bool::weighted(0.8); 4],
            any::<u64>(),
            0..3usize,
            prop::collection::vec(value, 1..8),
            prop::option::weighted(0.2, (any::<usize>(), any::<u8>())),
        )
            .prop_map(
                |([format, instance, scene, checksum], period, length, values, flip)| Forged {
                    format,
                    instance,
                    scene,
                    period,
                    length,
                    values,
                    checksum,
                    flip,
                },
            )
    }

    impl Forged {
        fn memory(&self, ticks: usize) -> Vec<f64> {
            let n = (ticks + self.length).saturating_sub(1);
            (0..n).map(|i| self.values[i % self.values.len()]).collect()
        }

        /// The file's text (numbers as serde_json writes them; a NaN is
        /// written as Rust prints it, which is not JSON).
        fn text(&self, cp: &Checkpoint, memory: &[f64]) -> Vec<u8> {
            let numbers: Vec<String> = memory
                .iter()
                .map(|v| {
                    if v.is_finite() {
                        serde_json::to_string(v).unwrap()
                    } else {
                        v.to_string()
                    }
                })
                .collect();
            let text = format!(
                r#"{{"format":"{}","instance":"{}","scene_fingerprint":"{}","period":{},"memory":[{}],"checksum":"{}"}}"#,
                if self.format {
                    FORMAT
                } else {
                    "balloon-ilc-checkpoint/0"
                },
                if self.instance { &cp.instance } else { "i2" },
                if self.scene {
                    cp.fingerprint.clone()
                } else {
                    fnv1a(*b"another scene")
                },
                self.period,
                numbers.join(","),
                if self.checksum { checksum(memory) } else { fnv1a(*b"x") },
            );
            let mut bytes = text.into_bytes();
            if let Some((at, byte)) = self.flip {
                let i = at % bytes.len();
                bytes[i] = byte;
            }
            bytes
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2_000))]

        /// 2 000 forged files: one is used only if every field is right and
        /// its memory finite and of the law's length, and then exactly as
        /// written; a refused one leaves the law as it was. Either way the
        /// law's commands over the next period are finite and clamped.
        #[test]
        fn a_checkpoint_is_used_only_whole_and_right(forged in forged()) {
            let scene = scene();
            let scratch = dir("fuzz");
            let path = scratch.join(format!("{:?}.json", std::thread::current().id()));
            let cp = Checkpoint::new(path.clone(), &scene, "i1").unwrap();
            let mut law = ilc_law(&scene);
            let ticks = law.learned().unwrap().len();
            let memory = forged.memory(ticks);
            let bytes = forged.text(&cp, &memory);
            std::fs::write(&path, &bytes).unwrap();
            let restored = cp.restore(law.as_mut());
            let right = forged.format && forged.instance && forged.scene && forged.checksum
                && memory.len() == ticks && memory.iter().all(|v| v.is_finite());
            if restored.is_some() {
                prop_assert!(right, "a wrong file was used: {forged:?}");
                prop_assert_eq!(restored, Some(forged.period));
                prop_assert_eq!(law.learned(), Some(&memory[..]));
            } else {
                // Only a flipped byte may spoil a right file.
                prop_assert!(!right || forged.flip.is_some());
                prop_assert!(law.learned().unwrap().iter().all(|&v| v == 0.0));
            }
            let v_max = scene.control.v_max;
            for n in 0..ticks as u64 {
                let t = n as f64 * scene.run.tick;
                let terms = law.command(&Sample { n, t, reading_t: t, lambda1: 1.8, lambda1_dot: Some(0.0), learn: true, stale: false });
                prop_assert!(
                    terms.voltage.is_finite() && terms.voltage >= 0.0 && v_max.is_none_or(|m| terms.voltage <= m),
                    "tick {n}: {}", terms.voltage
                );
            }
        }
    }
}
