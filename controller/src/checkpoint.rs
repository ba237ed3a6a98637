//! ILC-PD's learned feed-forward on disk, so a restarted controller picks up
//! where the last one left off.
//!
//! Written at each completed period, atomically (a temporary file, then a
//! rename). A file is used only if it is well-formed, carries a matching
//! checksum, and was written for the same instance and the same scene (an
//! FNV-1a fingerprint of the resolved scene); anything else is refused with
//! the reason, and the controller starts without it.

use balloon_core::control::Controller;
use balloon_core::scene::Scene;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

const FORMAT: &str = "balloon-ilc-checkpoint/1";

/// Where and for what a controller keeps its checkpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checkpoint {
    path: PathBuf,
    instance: String,
    fingerprint: String,
}

/// Why a checkpoint file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckpointError {
    #[error("unreadable: {0}")]
    Unreadable(String),
    #[error("corrupt: {0}")]
    Corrupt(String),
    #[error("written for another {0}")]
    Mismatched(&'static str),
}

/// Saves snapshots off the control loop's thread; dropping it waits for the
/// last one to reach the disk.
pub struct CheckpointWriter {
    checkpoint: Checkpoint,
    tx: Option<std::sync::mpsc::Sender<File>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl CheckpointWriter {
    /// Queue what `law` has learned over `period` completed periods.
    pub fn save(&self, law: &dyn Controller, period: u64) {
        if let (Some(file), Some(tx)) = (self.checkpoint.snapshot(law, period), &self.tx) {
            let _ = tx.send(file);
        }
    }
}

impl Drop for CheckpointWriter {
    fn drop(&mut self) {
        drop(self.tx.take());
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[derive(Debug, Serialize, Deserialize)]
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

/// FNV-1a, 64 bits: a fingerprint, not a defence against forgery.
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
    pub fn new(path: PathBuf, scene: &Scene, instance: &str) -> Self {
        let text = toml::to_string(scene).unwrap_or_default();
        Self {
            path,
            instance: instance.to_string(),
            fingerprint: fnv1a(text.into_bytes()),
        }
    }

    /// The snapshot of what `law` has learned over `period` completed
    /// periods, ready to write (`None` if the law does not learn).
    fn snapshot(&self, law: &dyn Controller, period: u64) -> Option<File> {
        let memory = law.learned()?;
        Some(File {
            format: FORMAT.into(),
            instance: self.instance.clone(),
            scene_fingerprint: self.fingerprint.clone(),
            period,
            checksum: checksum(memory),
            memory: memory.to_vec(),
        })
    }

    /// Save what `law` has learned, in this thread (tests, and the writer).
    pub fn save(&self, law: &dyn Controller, period: u64) {
        if let Some(file) = self.snapshot(law, period) {
            self.write(&file);
        }
    }

    fn write(&self, file: &File) {
        if let Err(e) = balloon_core::output::write_json_atomic(&self.path, file) {
            tracing::warn!("cannot write the checkpoint {}: {e}", self.path.display());
        }
    }

    /// A writer that saves snapshots on its own thread, so the control loop
    /// never waits for the disk (an fsync can take tens of milliseconds).
    pub fn writer(&self) -> CheckpointWriter {
        let (tx, rx) = std::sync::mpsc::channel::<File>();
        let target = self.clone();
        let thread = std::thread::spawn(move || {
            for file in rx {
                target.write(&file);
            }
        });
        CheckpointWriter {
            checkpoint: self.clone(),
            tx: Some(tx),
            thread: Some(thread),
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
                    "refusing the checkpoint {}: {e}; starting without it",
                    self.path.display()
                );
                None
            }
        }
    }

    fn load(&self) -> Result<File, CheckpointError> {
        let text = std::fs::read_to_string(&self.path).map_err(|e| CheckpointError::Unreadable(e.to_string()))?;
        let file: File = serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt(e.to_string()))?;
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

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("balloon-checkpoint-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn learn(law: &mut dyn Controller, ticks: u64) {
        for n in 0..ticks {
            let t = n as f64 * 0.01;
            law.command(&Sample {
                n,
                t,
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
        let path = dir("round").join("ilc.json");
        let cp = Checkpoint::new(path.clone(), &scene, "i1");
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
        let cp = Checkpoint::new(path.clone(), &scene, "i1");
        let mut law = ilc_law(&scene);
        learn(law.as_mut(), 6000);
        cp.save(law.as_ref(), 1);
        let good = std::fs::read_to_string(&path).unwrap();
        // Another instance, another scene: refused.
        let other_instance = Checkpoint::new(path.clone(), &scene, "i2");
        assert_eq!(
            other_instance.load().unwrap_err(),
            CheckpointError::Mismatched("instance")
        );
        let other_scene = Scene::builtin(&["control.kind=ilc-pd".into(), "control.kp=3".into()]).unwrap();
        let other = Checkpoint::new(path.clone(), &other_scene, "i1");
        assert_eq!(other.load().unwrap_err(), CheckpointError::Mismatched("scene"));
        // A flipped digit in the memory: the checksum catches it.
        let idx = good.find("\"memory\"").unwrap() + 20;
        let mut bytes = good.clone().into_bytes();
        bytes[idx] = if bytes[idx] == b'1' { b'2' } else { b'1' };
        std::fs::write(&path, &bytes).unwrap();
        assert!(matches!(cp.load(), Err(CheckpointError::Corrupt(_))), "{:?}", cp.load());
        // Truncated: not JSON.
        std::fs::write(&path, &good[..good.len() / 2]).unwrap();
        assert!(matches!(cp.load(), Err(CheckpointError::Corrupt(_))));
        let mut fresh = ilc_law(&scene);
        assert_eq!(cp.restore(fresh.as_mut()), None);
        assert!(
            fresh.learned().unwrap().iter().all(|&v| v == 0.0),
            "a refused file is never used"
        );
    }
}
