//! A harness for a lab's own integration tests: run a scene (in this
//! process, or as the two daemons under `balloon launch`), wait for its
//! summary with a timeout, get it typed, and assert the scene's `[expect]`
//! with a message that says which bound was missed and by how much.
//!
//! ```no_run
//! use balloon::testing::Scenario;
//! let run = Scenario::new("config/my-rig.toml").set("run.tick=0.05").launch().unwrap();
//! run.assert_expectations();
//! assert!(run.summary.steady_max_error_pct.unwrap() < 0.05);
//! ```
//!
//! `launch` runs the `balloon` binary found next to the test binary (a
//! workspace's `target/<profile>/`, where cargo puts it) or else on `PATH`;
//! the daemons are found next to it, as `balloon launch` finds them. What it
//! prints is kept in the [`Run`] (the table on stdout, the daemons' lines on
//! stderr), so that a failed assertion can show it: cargo's test runner does
//! not capture a child's output, it would be lost among other tests' output.

pub mod campaign;

use crate::output::expectations::Expectation;
use crate::output::Summary;
use crate::procfs::processes;
pub use crate::procfs::{pids, processes_of, signal_all};
use crate::scene::Scene;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What a scenario could not do.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    #[error("the scene cannot be used: {0}")]
    Scene(#[from] crate::scene::SceneError),
    #[error("the run could not start: {0}")]
    Job(#[from] crate::job::JobError),
    #[error("cannot run {binary}: {source}")]
    Spawn { binary: PathBuf, source: std::io::Error },
    /// The launch had not ended within the scenario's timeout; it was
    /// stopped (its daemons too), and its last lines say where it was.
    #[error("no summary in {dir} after {seconds} s (the run was stopped); its last lines:\n{tail}")]
    Timeout { dir: PathBuf, seconds: f64, tail: String },
    /// The launch ended without a summary it could read (a plant killed
    /// mid-run writes none): its exit code and its last lines say why.
    #[error("{path}: {message} (the launch exited {exit_code}); its last lines:\n{tail}")]
    Summary {
        path: PathBuf,
        message: String,
        exit_code: i32,
        tail: String,
    },
}

/// A scene to run, with overrides, an output folder and a time limit.
#[derive(Debug, Clone)]
pub struct Scenario {
    scene: Option<PathBuf>,
    sets: Vec<String>,
    /// More arguments of `balloon launch` (`--mode`, `--junit FILE`).
    args: Vec<std::ffi::OsString>,
    out: Option<PathBuf>,
    /// The iceoryx2 instance (a new one per launch otherwise).
    instance: Option<String>,
    timeout: Duration,
}

/// A finished run: its folder, its exit code and its typed summary.
#[derive(Debug, Clone)]
pub struct Run {
    pub dir: PathBuf,
    /// The command's exit code (`balloon launch`), or the summary's (in process).
    pub exit_code: i32,
    pub summary: Summary,
    /// The iceoryx2 instance the daemons ran on (`launch` only).
    pub instance: Option<String>,
    /// What `balloon launch` printed on stdout (the table), and on stderr
    /// (its own lines and the daemons', each prefixed with its name);
    /// empty in process.
    pub stdout: String,
    pub stderr: String,
}

impl Scenario {
    /// The scene file at `path` (relative to the working directory).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            scene: Some(path.into()),
            sets: Vec::new(),
            args: Vec::new(),
            out: None,
            instance: None,
            timeout: Duration::from_secs(600),
        }
    }

    /// The built-in scene.
    pub fn builtin() -> Self {
        Self {
            scene: None,
            ..Self::new("")
        }
    }

    /// Override a key, as `--set` does.
    pub fn set(mut self, key_value: &str) -> Self {
        self.sets.push(key_value.to_string());
        self
    }

    /// Override each of `key_values`.
    pub fn sets<'a>(self, key_values: impl IntoIterator<Item = &'a str>) -> Self {
        key_values.into_iter().fold(self, Self::set)
    }

    /// Another argument of `balloon launch` (`--mode realtime`, `--junit
    /// FILE`); `simulate` takes none.
    pub fn arg(mut self, arg: impl Into<std::ffi::OsString>) -> Self {
        self.args.push(arg.into());
        self
    }

    /// More arguments of `balloon launch`.
    pub fn args<A: Into<std::ffi::OsString>>(self, args: impl IntoIterator<Item = A>) -> Self {
        args.into_iter().fold(self, Self::arg)
    }

    /// Launch on this iceoryx2 instance (a test of what a crashed run
    /// leaves behind uses the crashed one's).
    pub fn instance(mut self, name: &str) -> Self {
        self.instance = Some(name.to_string());
        self
    }

    /// Where the run's files go (a temporary folder of its own otherwise).
    pub fn out(mut self, dir: impl Into<PathBuf>) -> Self {
        self.out = Some(dir.into());
        self
    }

    /// How long `launch` waits for the summary before it stops the run.
    pub fn timeout(mut self, limit: Duration) -> Self {
        self.timeout = limit;
        self
    }

    /// The scene with its overrides after `defaults`.
    fn load(&self, defaults: &[&str]) -> Result<Scene, HarnessError> {
        let mut sets: Vec<String> = defaults.iter().map(|s| s.to_string()).collect();
        sets.extend(self.sets.iter().cloned());
        Ok(match &self.scene {
            Some(path) => Scene::load(path, &sets)?,
            None => Scene::builtin(&sets)?,
        })
    }

    /// The output folder: the one asked for, or a new one under the
    /// system's temporary folder.
    fn dir(&self) -> PathBuf {
        self.out.clone().unwrap_or_else(|| {
            let name = self
                .scene
                .as_deref()
                .and_then(Path::file_stem)
                .map_or("builtin".into(), |s| s.to_string_lossy().into_owned());
            std::env::temp_dir().join(format!("balloon-testing-{name}-{}-{}", std::process::id(), unique()))
        })
    }

    /// Run the scene in this process (`balloon simulate`: the model only),
    /// its expectations evaluated.
    pub fn simulate(&self) -> Result<Run, HarnessError> {
        let scene = self.load(&[])?;
        let dir = self.dir();
        let summary = crate::job::simulate(&scene, &dir)?;
        // The plots `balloon simulate` draws, so the folder is the same.
        crate::plot::draw_run(&dir).map_err(|e| crate::job::JobError::output(&dir, std::io::Error::other(e)))?;
        Ok(Run {
            dir,
            exit_code: summary.exit_code,
            summary,
            instance: None,
            stdout: String::new(),
            stderr: String::new(),
        })
    }

    /// Run the scene as the two daemons under `balloon launch`, on an
    /// iceoryx2 instance of its own, to the end; stopped if it has not ended
    /// within the timeout (see [`Running::wait`]).
    pub fn launch(&self) -> Result<Run, HarnessError> {
        self.spawn()?.wait()
    }

    /// Start [`Scenario::launch`] and return at once, for a test that acts
    /// on the running loop (kills a daemon, reads its telemetry) before it
    /// waits for the end.
    pub fn spawn(&self) -> Result<Running, HarnessError> {
        // Loaded here as the launch will load it: bad keys fail at once, and
        // the stop's grace follows the scene's ipc.timeout.
        let defaults: &[&str] = if self.scene.is_some() {
            &[]
        } else {
            &crate::launch::DEFAULT_SCENE
        };
        let scene = self.load(defaults)?;
        let binary = balloon_binary();
        let dir = self.dir();
        // The counter in a fixed width: no instance's name is the start of
        // another's (`-1` of `-10`), for those who look for theirs by prefix,
        // as iceoryx2's service list is searched.
        let instance = self
            .instance
            .clone()
            .unwrap_or_else(|| format!("balloon-testing-{}-{:06}", std::process::id(), unique()));
        let mut command = Command::new(&binary);
        command
            .arg("launch")
            .arg("--out")
            .arg(&dir)
            .args(["--instance", &instance]);
        if let Some(scene) = &self.scene {
            command.arg("--scene").arg(scene);
        }
        for set in &self.sets {
            command.args(["--set", set]);
        }
        command.args(&self.args);
        // Plain text (no terminal colours) in the log it keeps.
        let mut child = command
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| HarnessError::Spawn {
                binary: binary.clone(),
                source,
            })?;
        let stdout = child.stdout.take().map(read_all);
        let stderr = child.stderr.take().map(read_all);
        Ok(Running {
            child,
            stdout,
            stderr,
            binary,
            dir,
            instance,
            deadline: Instant::now() + self.timeout,
            timeout: self.timeout,
            grace: crate::launch::wind_down(&scene) + STOP_MARGIN,
        })
    }
}

/// A launch under way ([`Scenario::spawn`]); killed if dropped unwaited.
#[derive(Debug)]
pub struct Running {
    child: std::process::Child,
    /// Readers of its stdout and stderr, to the end.
    stdout: Option<JoinHandle<String>>,
    stderr: Option<JoinHandle<String>>,
    binary: PathBuf,
    dir: PathBuf,
    instance: String,
    deadline: Instant,
    timeout: Duration,
    /// How long it may take to stop once asked ([`Running::wait`]).
    grace: Duration,
}

impl Running {
    /// The iceoryx2 instance its daemons run on (their command lines carry
    /// it: a test finds their processes by it).
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// Its output folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The process id of `balloon launch` (the supervisor: a signal to it
    /// stops both daemons).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Wait for the end, and read the summary. At the scenario's timeout the
    /// launch is stopped: SIGTERM (it stops both daemons, which keep what
    /// they recorded), then, if it has not ended within the time the
    /// supervisor may take to stop its daemons ([`crate::launch::wind_down`]
    /// of the scene, and [`STOP_MARGIN`] for the plant's own end), SIGKILL
    /// to it and to its daemons, so that a hung daemon does not outlive the
    /// test.
    pub fn wait(mut self) -> Result<Run, HarnessError> {
        let status = loop {
            let polled = self.child.try_wait().map_err(|source| HarnessError::Spawn {
                binary: self.binary.clone(),
                source,
            })?;
            if let Some(status) = polled {
                break status;
            }
            if Instant::now() > self.deadline {
                self.stop();
                return Err(HarnessError::Timeout {
                    dir: self.dir.clone(),
                    seconds: self.timeout.as_secs_f64(),
                    tail: tail(&self.output().1, 20),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let (stdout, stderr) = self.output();
        let exit_code = status.code().unwrap_or(-1);
        let path = self.dir.join("summary.json");
        let read = |e: String| HarnessError::Summary {
            path: path.clone(),
            message: e,
            exit_code,
            tail: tail(&stderr, 20),
        };
        let text = std::fs::read_to_string(&path).map_err(|e| read(e.to_string()))?;
        let summary: Summary = serde_json::from_str(&text).map_err(|e| read(e.to_string()))?;
        Ok(Run {
            dir: self.dir.clone(),
            exit_code,
            summary,
            instance: Some(self.instance.clone()),
            stdout,
            stderr,
        })
    }
}

impl Running {
    /// Cut the power: the supervisor and its daemons die at once by
    /// SIGKILL, and none of them cleans up what it had open (a crash test's
    /// starting point; dropping a `Running` stops it cleanly instead). The
    /// supervisor is stopped first (SIGSTOP), so that it neither restarts a
    /// daemon nor forwards a signal while they die. Returns once all of
    /// them are dead (gone or zombies: their files, and with them the locks
    /// by which iceoryx2 tells a live node from a dead one, are closed).
    pub fn power_cut(mut self) {
        use nix::sys::signal::{kill, Signal};
        use nix::unistd::Pid;
        let pid = self.child.id();
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGSTOP);
        let daemons = children_of(pid);
        for &daemon in &daemons {
            let _ = kill(Pid::from_raw(daemon), Signal::SIGSTOP);
        }
        for &daemon in &daemons {
            let _ = kill(Pid::from_raw(daemon), Signal::SIGKILL);
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        await_death(&daemons);
        self.output();
    }
}

/// Whether process `pid` has died: gone, or a zombie (not merely without a
/// command line: a dying process loses that before its files).
pub fn dead(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |stat| {
        // pid (comm) STATE ...: the state follows the last ')'.
        let state = stat.rsplit(')').next().unwrap_or_default().trim_start();
        state.starts_with('Z') || state.starts_with('X')
    })
}

impl Running {
    /// What the launch printed on stdout and stderr, once it has exited
    /// (the daemons write to it, not to these pipes, so both are at their
    /// end; a daemon that outlived it would hold them open).
    fn output(&mut self) -> (String, String) {
        let joined = |reader: Option<JoinHandle<String>>| reader.and_then(|r| r.join().ok()).unwrap_or_default();
        (joined(self.stdout.take()), joined(self.stderr.take()))
    }

    /// Stop the launch and its daemons (see [`Running::wait`]).
    fn stop(&mut self) {
        use nix::sys::signal::{kill, Signal};
        use nix::unistd::Pid;
        let pid = self.child.id();
        let daemons = children_of(pid);
        let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
        let given_up = Instant::now() + self.grace;
        while Instant::now() < given_up {
            if let Ok(Some(_)) = self.child.try_wait() {
                // A daemon it gave up on (SIGKILL, on drop) may still be dying.
                await_death(&daemons);
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let daemons = children_of(pid);
        for &daemon in &daemons {
            let _ = kill(Pid::from_raw(daemon), Signal::SIGKILL);
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        // SIGKILL is delivered, not done: a daemon unmaps its locked memory
        // before it dies, and is an orphan by then. Return once it has.
        await_death(&daemons);
    }
}

/// Wait until each of `pids` has died ([`dead`]), for [`STOP_MARGIN`] at
/// most; whether they all did.
pub fn await_death(pids: &[i32]) -> bool {
    let given_up = Instant::now() + STOP_MARGIN;
    loop {
        if pids.iter().all(|&p| dead(p)) {
            return true;
        }
        if Instant::now() >= given_up {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// What a launch has beyond its supervisor's [`crate::launch::wind_down`]
/// to end after SIGTERM: the plant's own stop (its last blocks written,
/// its summary), and what dies within a power cut.
pub const STOP_MARGIN: Duration = Duration::from_secs(10);

/// The processes whose parent is `parent` (from `/proc/PID/stat`).
fn children_of(parent: u32) -> Vec<i32> {
    processes(|pid, dir| {
        let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
        // pid (comm) state ppid ...: the fields after the last ')'.
        let ppid: u32 = stat.rsplit_once(')')?.1.split_whitespace().nth(1)?.parse().ok()?;
        (ppid == parent).then_some(pid)
    })
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.stop();
        }
    }
}

impl Run {
    /// The expectations the run missed, or did not evaluate.
    pub fn unmet(&self) -> Vec<&Expectation> {
        self.summary
            .expectations
            .iter()
            .flatten()
            .filter(|e| e.met != Some(true))
            .collect()
    }

    /// Panic, with a line per bound, unless the run finished and met every
    /// bound of its scene's `[expect]`.
    pub fn assert_expectations(&self) {
        let unmet = self.unmet();
        let finished = self.exit_code == 0 || self.exit_code == i32::from(crate::exit::EXPECTATION);
        if finished && unmet.is_empty() {
            return;
        }
        let mut message = format!("{}: exit {}", self.dir.display(), self.exit_code);
        if let Some(e) = &self.summary.error {
            message.push_str(&format!(" ({e})"));
        }
        for e in unmet {
            message.push_str(&format!("\n  {}", e.line()));
        }
        if !finished && !self.stderr.is_empty() {
            message.push_str(&format!("\nits last lines:\n{}", tail(&self.stderr, 20)));
        }
        panic!("{message}");
    }
}

/// `balloon` next to the running test binary (cargo puts test binaries in
/// `target/<profile>/deps/`, the workspace's binaries one folder up), or on
/// `PATH`.
pub fn balloon_binary() -> PathBuf {
    let beside = std::env::current_exe().ok().and_then(|exe| {
        let dir = exe.parent()?;
        [dir.join("balloon"), dir.parent()?.join("balloon")]
            .into_iter()
            .find(|p| p.is_file())
    });
    beside.unwrap_or_else(|| PathBuf::from("balloon"))
}

/// Read `pipe` to its end on a thread of its own (a full pipe would stop
/// the writer), as text.
fn read_all(mut pipe: impl Read + Send + 'static) -> JoinHandle<String> {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        let _ = pipe.read_to_end(&mut bytes);
        String::from_utf8_lossy(&bytes).into_owned()
    })
}

/// The last `n` lines of `text`.
fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// A number no other scenario of this process has had.
fn unique() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}
