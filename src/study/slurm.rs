//! `balloon study --slurm`: the study as a Slurm job array, one task per
//! shard, on the scheduler itself. The script, the resolved scene and every
//! shard's output live in the study's folder, which every node must see
//! (a shared filesystem: docs/studies.md).

use super::merge;
use super::results::{header, StudyFile};
use super::shard::Shard;
use super::{Study, StudyError};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// How the array is asked for.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Tasks in the array: the study's N.
    pub tasks: u64,
    /// CPUs per task (each task's `--jobs`).
    pub cpus: usize,
    pub partition: Option<String>,
    pub time: Option<String>,
}

impl Request {
    /// Check the request against `study`, naming the flag at fault.
    pub fn check(&self, study: &Study) -> Result<(), StudyError> {
        let bad = |flag: &str, value: &str, allowed: &str| {
            StudyError::Scene(crate::scene::SceneError::range(flag, value, allowed.to_string()))
        };
        if self.tasks == 0 || self.tasks > study.runs() {
            return Err(bad(
                "--tasks",
                &self.tasks.to_string(),
                &format!("must be between 1 and the study's {} runs", study.runs()),
            ));
        }
        if let Some(p) = &self.partition {
            if p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c)) {
                return Err(bad("--partition", p, "a partition name: letters, digits, _ . -"));
            }
        }
        if let Some(t) = &self.time {
            if !valid_time(t) {
                return Err(bad(
                    "--time",
                    t,
                    "Slurm's time limit: HH:MM:SS, MM:SS, MM or D-HH:MM:SS",
                ));
            }
        }
        Ok(())
    }
}

/// `[D-]HH:MM:SS`, `MM:SS`, `MM` or `D-HH[:MM]`, as sbatch takes them.
fn valid_time(t: &str) -> bool {
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    let number = |s: &str| !s.is_empty() && s.len() <= 4 && s.bytes().all(|b| b.is_ascii_digit());
    let parts: Vec<&str> = rest.split(':').collect();
    days.is_none_or(number) && parts.len() <= 3 && parts.iter().all(|p| number(p))
}

/// A word for the shell, single-quoted.
fn sh(word: &str) -> String {
    format!("'{}'", word.replace('\'', r"'\''"))
}

/// The job array script: task K runs shard K/N of the study into
/// `DIR/shards/K`, resuming whatever a previous attempt of it left.
pub fn script(study: &Study, dir: &Path, exe: &Path, request: &Request) -> String {
    let n = request.tasks;
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# balloon study {}: {} runs in {n} shards, written by `balloon study --slurm`.\n",
        study.fingerprint,
        study.runs()
    );
    s += "# Task K runs shard K/N into shards/K and resumes what an earlier attempt left,\n";
    s += "# so resubmitting this script (or one task: sbatch --array=K) finishes the study.\n";
    s += &format!("#SBATCH --job-name=balloon-study-{}\n", study.fingerprint);
    s += &format!("#SBATCH --array=1-{n}\n");
    s += &format!("#SBATCH --cpus-per-task={}\n", request.cpus);
    s += "#SBATCH --ntasks=1\n";
    s += &format!("#SBATCH --output={}/logs/shard-%a.log\n", dir.display());
    if let Some(p) = &request.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &request.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    s += "set -eu\n";
    s += &format!(
        "exec {} study --scene {}",
        sh(&exe.display().to_string()),
        sh(&dir.join("scene.toml").display().to_string())
    );
    for arg in study.grid.args() {
        s += &format!(" \\\n  --grid {}", sh(&arg));
    }
    if let Some(d) = study.over {
        s += &format!(" \\\n  --over {}", sh(&study.grid.dims[d].key));
    }
    s += &format!(
        " \\\n  --shard \"$SLURM_ARRAY_TASK_ID/{n}\" --jobs \"${{SLURM_CPUS_PER_TASK:-{}}}\" --resume \\\n  --out {}/\"$SLURM_ARRAY_TASK_ID\"\n",
        request.cpus,
        sh(&dir.join("shards").display().to_string())
    );
    s
}

/// Write `DIR/scene.toml` (the resolved scene, so that every task runs the
/// same one whatever happens to the original file), `DIR/study.sbatch`,
/// and the `shards/` and `logs/` folders. Returns the script's path.
pub fn prepare(study: &Study, dir: &Path, request: &Request) -> Result<PathBuf, StudyError> {
    fn out(p: &Path) -> impl FnOnce(std::io::Error) -> StudyError + '_ {
        move |e| StudyError::output(p, e)
    }
    for sub in ["shards", "logs"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).map_err(out(&d))?;
    }
    let scene = dir.join("scene.toml");
    let text = toml::to_string(&study.scene).map_err(|e| StudyError::Slurm(format!("the scene as TOML: {e}")))?;
    std::fs::write(&scene, text).map_err(out(&scene))?;
    let exe = std::env::current_exe()
        .and_then(std::fs::canonicalize)
        .map_err(|e| StudyError::Slurm(format!("cannot find this program's path for the tasks: {e}")))?;
    let path = dir.join("study.sbatch");
    std::fs::write(&path, script(study, dir, &exe, request)).map_err(out(&path))?;
    Ok(path)
}

/// `sbatch --parsable SCRIPT`: the job id.
pub fn submit(script: &Path) -> Result<String, StudyError> {
    let output = Command::new("sbatch")
        .arg("--parsable")
        .arg(script)
        .output()
        .map_err(|e| {
            StudyError::Slurm(format!(
                "cannot run sbatch ({e}): --slurm needs a Slurm client on PATH (scripts/slurm-localhost start brings up one on this machine)"
            ))
        })?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        return Err(StudyError::Slurm(format!(
            "sbatch refused {}: {}",
            script.display(),
            err.trim().lines().last().unwrap_or("no message")
        )));
    }
    // `--parsable` prints `ID` or `ID;CLUSTER`.
    let text = String::from_utf8_lossy(&output.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
        return Err(StudyError::Slurm(format!("sbatch printed no job id: {text:?}")));
    }
    Ok(id)
}

/// Wait until no task of job `id` is pending or running (`squeue`, polled
/// every `poll`); calls `progress` with the tasks still queued or running.
pub fn wait(id: &str, poll: Duration, mut progress: impl FnMut(usize)) -> Result<(), StudyError> {
    loop {
        let output = Command::new("squeue")
            .args(["--noheader", "--array", "--jobs", id, "--format=%T"])
            .output()
            .map_err(|e| StudyError::Slurm(format!("cannot run squeue: {e}")))?;
        let text = String::from_utf8_lossy(&output.stdout);
        // A job Slurm has forgotten (done longer than MinJobAge) is an error
        // to squeue: nothing of it is left to wait for.
        let active = if output.status.success() {
            text.lines()
                .filter(|state| {
                    matches!(
                        state.trim(),
                        "PENDING" | "RUNNING" | "CONFIGURING" | "COMPLETING" | "SUSPENDED" | "REQUEUED" | "RESIZING"
                    )
                })
                .count()
        } else {
            0
        };
        if active == 0 {
            return Ok(());
        }
        progress(active);
        std::thread::sleep(poll);
    }
}

/// After the array: the shards that did not finish, each with its log.
pub fn failed_shards(study: &Study, dir: &Path, n: u64) -> Vec<(Shard, PathBuf)> {
    (1..=n)
        .map(|k| Shard { k, n })
        .filter(|shard| !complete(study, &dir.join("shards").join(shard.k.to_string()), *shard))
        .map(|shard| (shard, dir.join("logs").join(format!("shard-{}.log", shard.k))))
        .collect()
}

fn complete(study: &Study, dir: &Path, shard: Shard) -> bool {
    let rows = merge::count_rows(&dir.join("results.csv"), &header(&study.grid));
    StudyFile::read(dir).is_ok_and(|f| f.fingerprint == study.fingerprint && f.shard == shard)
        && rows.is_ok_and(|rows| rows == shard.len(study.runs()))
}

/// Merge the array's shards into `dir`.
pub fn merge_into(dir: &Path, n: u64) -> Result<StudyFile, StudyError> {
    let shards: Vec<PathBuf> = (1..=n).map(|k| dir.join("shards").join(k.to_string())).collect();
    let present: Vec<PathBuf> = shards.into_iter().filter(|d| d.join("study.json").exists()).collect();
    merge::merge(&present, dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_limits_are_those_sbatch_takes() {
        for ok in ["01:00:00", "30", "10:00", "2-00:00:00", "1-12", "1-12:30"] {
            assert!(valid_time(ok), "{ok}");
        }
        for bad in ["", "1h", "1:2:3:4", "-1", "a-01:00", "01::00", "1-"] {
            assert!(!valid_time(bad), "{bad}");
        }
    }

    #[test]
    fn shell_words_survive_quotes() {
        assert_eq!(sh("a b"), "'a b'");
        assert_eq!(sh("it's"), r"'it'\''s'");
    }
}
