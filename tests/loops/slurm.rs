//! `balloon study --slurm` on a real Slurm: Debian's 22.05 daemons brought
//! up on this machine by scripts/slurm-localhost (munged, slurmctld and
//! slurmd on localhost, one node with every CPU), a study submitted as a
//! 4-task job array with `--wait`, merged and compared row for row with the
//! same study run in one process; then one shard made to fail, which the
//! wait reports with its log and the merge refuses by name. Where Slurm
//! cannot start, the test fails with the script's reason.

use crate::common;

use common::scratch;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const GRID: [&str; 3] = ["control.kind=pd,ilc-pd", "control.kp=1:3:1", "control.kd=6:9:1"];

/// The cluster, stopped when the test ends however it ends.
struct Slurm {
    dir: PathBuf,
    conf: String,
}

impl Slurm {
    fn start(dir: PathBuf) -> Self {
        let out = Command::new("scripts/slurm-localhost")
            .arg("start")
            .arg(&dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            // Ports of their own, clear of a Slurm the machine may run.
            .env("SLURM_LOCALHOST_PORT", "16817")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "Slurm did not start on this machine:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let conf = stdout
            .lines()
            .filter_map(|l| l.strip_prefix("export SLURM_CONF="))
            .next_back()
            .unwrap_or_else(|| panic!("no SLURM_CONF in {stdout}"))
            .to_string();
        Self { dir, conf }
    }

    fn balloon(&self, args: &[&str]) -> Output {
        Command::new(env!("CARGO_BIN_EXE_balloon"))
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("SLURM_CONF", &self.conf)
            .output()
            .unwrap()
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = Command::new("scripts/slurm-localhost")
            .arg("stop")
            .arg(&self.dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output();
    }
}

fn study_args<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["study", "--scene", "config/fig5-g5.toml"];
    for g in GRID {
        args.extend(["--grid", g]);
    }
    args.extend(extra);
    args.extend(["--out", out]);
    args
}

/// `results.csv` without its `wall_seconds` column.
fn rows(dir: &Path) -> Vec<String> {
    let keys = GRID.len();
    std::fs::read_to_string(dir.join("results.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.splitn(keys + 8, ',').collect();
            f.remove(keys + 6);
            f.join(",")
        })
        .collect()
}

#[test]
fn a_study_as_a_slurm_job_array_is_the_study_run_in_one_process() {
    let _file = common::file_turn(module_path!());
    let root = scratch("slurm");
    let slurm = Slurm::start(root.join("cluster"));

    let whole = root.join("whole");
    let out = slurm.balloon(&study_args(whole.to_str().unwrap(), &[]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let array = root.join("array");
    let out = slurm.balloon(&study_args(
        array.to_str().unwrap(),
        &["--slurm", "--tasks", "4", "--wait"],
    ));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("submitted job ") && stdout.contains("24 runs in 4 tasks"),
        "{stdout}"
    );
    assert!(stdout.contains("merged 4 shards: 24 runs"), "{stdout}");
    for k in 1..=4 {
        // Shard K/4 holds runs K-1, K+3, ...: 6 of them.
        assert_eq!(
            rows(&array.join("shards").join(k.to_string())).len(),
            1 + 6,
            "shard {k}"
        );
        assert!(array.join("logs").join(format!("shard-{k}.log")).exists());
    }
    assert_eq!(rows(&array), rows(&whole));
    assert_eq!(rows(&whole).len(), 1 + 24);
    assert_eq!(&std::fs::read(array.join("study.png")).unwrap()[..4], b"\x89PNG");

    // Shard 3 cannot write its folder (a file stands in its way).
    let broken = root.join("broken");
    std::fs::create_dir_all(broken.join("shards")).unwrap();
    std::fs::write(broken.join("shards").join("3"), "in the way").unwrap();
    let out = slurm.balloon(&study_args(
        broken.to_str().unwrap(),
        &["--slurm", "--tasks", "4", "--wait"],
    ));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let log = broken.join("logs").join("shard-3.log");
    assert!(
        stderr.contains(&format!("shard 3/4 did not complete: see {}", log.display())),
        "{stderr}"
    );
    assert!(stderr.contains("missing shard 3/4 of study"), "{stderr}");
    assert_eq!(stderr.matches("did not complete").count(), 1, "{stderr}");
    let task_log = std::fs::read_to_string(&log).unwrap();
    assert!(task_log.contains("error: cannot write"), "{task_log}");
    assert!(!broken.join("results.csv").exists());
}
