//! Helpers shared by the integration tests.
// Each test binary uses a part of them: the rest is unused there.
#![allow(dead_code, unused_imports)]

pub mod bins;
pub mod tmux;

use balloon::model::State;
use balloon::scene::Scene;
use balloon::tick::{Observer, Record};
use std::convert::Infallible;
use std::path::PathBuf;
use std::sync::{Condvar, Mutex};

/// The Python the tests run: `BALLOON_PYTHON` (the environment `scripts/test`
/// sets up, with tests/python-requirements.txt), else `python3`.
pub fn python() -> std::process::Command {
    std::process::Command::new(std::env::var_os("BALLOON_PYTHON").unwrap_or_else(|| "python3".into()))
}

/// A scene file from `config/`, with overrides.
pub fn scene(name: &str, overrides: &[&str]) -> Scene {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config").join(name);
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Scene::load(&path, &overrides).unwrap_or_else(|e| panic!("{e}"))
}

/// Keeps every sample and stroboscopic point in memory.
#[derive(Default)]
pub struct Keep {
    pub samples: Vec<Record>,
    pub poincare: Vec<(u64, f64, State)>,
}

impl Observer for Keep {
    type Error = Infallible;
    fn record(&mut self, s: &Record) -> Result<(), Infallible> {
        self.samples.push(*s);
        Ok(())
    }
    fn poincare(&mut self, k: u64, t: f64, x: &State) -> Result<(), Infallible> {
        self.poincare.push((k, t, *x));
        Ok(())
    }
}

/// Keeps only the last sample.
#[derive(Default)]
pub struct Last(pub Option<Record>);

impl Observer for Last {
    type Error = Infallible;
    fn record(&mut self, s: &Record) -> Result<(), Infallible> {
        self.0 = Some(*s);
        Ok(())
    }
    fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Infallible> {
        Ok(())
    }
}

/// The state at the end of a run of `scene`.
pub fn final_state(scene: &Scene) -> State {
    let mut last = Last::default();
    let report = balloon::job::observe(scene, &mut last).unwrap();
    assert!(report.outcome.error.is_none(), "{:?}", report.outcome.error);
    last.0.unwrap().state
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Which test file has the loops' harness (tests/loops/), and how many of
/// its tests hold it.
static FILE: Mutex<(&str, usize)> = Mutex::new(("", 0));
static FILE_FREED: Condvar = Condvar::new();

/// A test file's turn in a harness of several files: held by any number of
/// the file's tests at once, never by two files. The loops' tests were a
/// binary each, so that one file's daemons never shared the two cores with
/// another's; this keeps that in one binary. Taken before any lock of the
/// file's own, so that no two tests wait on each other.
pub fn file_turn(file: &'static str) -> FileTurn {
    let mut held = FILE.lock().unwrap_or_else(|e| e.into_inner());
    while held.1 > 0 && held.0 != file {
        held = FILE_FREED.wait(held).unwrap_or_else(|e| e.into_inner());
    }
    *held = (file, held.1 + 1);
    FileTurn
}

/// Gives the file's turn back when the test ends, passed or panicked.
pub struct FileTurn;

impl Drop for FileTurn {
    fn drop(&mut self) {
        let mut held = FILE.lock().unwrap_or_else(|e| e.into_inner());
        held.1 -= 1;
        if held.1 == 0 {
            FILE_FREED.notify_all();
        }
    }
}
