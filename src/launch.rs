//! `balloon launch`: a tokio supervisor for the two daemons.
//!
//! It writes the resolved scene where both daemons read it, starts
//! `balloon-controller` and `balloon-plant` as child processes, forwards their
//! logs to its stderr (prefixed with the daemon's name), forwards SIGINT and
//! SIGTERM to them, and reaps them. Tokio serves only this supervision; each
//! daemon's tick loop runs on its own thread.

use crate::exit;
use crate::scene::{RestartPolicy, Scene};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::signal::unix::{signal, SignalKind};

/// The main job's built-in scene (`balloon launch` without `--scene`):
/// ILC-PD at G = 5 with Table 1's gains, lockstep.
pub const DEFAULT_SCENE: [&str; 3] = ["control.kind=ilc-pd", "control.kp=2", "control.kd=8"];

/// How long a daemon may take to exit after its peer did, before it is
/// asked to (SIGTERM), and again before it is killed.
const GRACE: Duration = Duration::from_secs(2);

/// The longest `balloon launch` may take to end once its plant has ended
/// (or once it was asked to stop): the controller's `ipc.timeout` and a
/// grace to notice its plant has gone, a grace after SIGTERM, and one for
/// the daemons' last lines. A caller that waits for a launch to stop (the
/// test harness) waits at least this long before it kills.
pub fn wind_down(scene: &Scene) -> Duration {
    Duration::from_secs_f64(scene.ipc.timeout) + 3 * GRACE
}

/// Where the controller leaves what it did (its CPU share among it), in the
/// launch's folder; `summary.json` takes it in under `daemons.controller`.
pub const CONTROLLER_STATS: &str = "controller.json";

/// What to launch.
#[derive(Debug, Clone)]
pub struct Launch {
    pub scene: Scene,
    pub instance: String,
    pub out: PathBuf,
    /// Where `balloon-plant` and `balloon-controller` are.
    pub bin_dir: PathBuf,
}

/// How the daemons ended.
#[derive(Debug, Clone, PartialEq)]
pub struct DaemonExits {
    pub plant: Option<i32>,
    pub controller: Option<i32>,
    /// The signal the supervisor received and forwarded, if any.
    pub signal: Option<Signal>,
    /// What the supervisor did about daemons that died.
    pub restarts: Vec<Restart>,
}

/// The tasks that forward the daemons' lines to this process's log (stderr
/// and [`crate::daemon::log_tail`], with the supervisor's own lines in the
/// order they came).
#[derive(Debug, Default)]
struct Forwarders {
    /// A daemon's last lines are in only when its task has read to the end
    /// of its output.
    tasks: std::sync::Mutex<Vec<tokio::task::JoinHandle<()>>>,
}

impl Forwarders {
    /// Forward `name`'s `lines`, prefixed with its name, to stderr and the
    /// process's log tail.
    fn forward(&self, name: &str, mut lines: tokio::io::Lines<std::pin::Pin<Box<dyn tokio::io::AsyncBufRead + Send>>>) {
        let name = name.to_string();
        let task = tokio::spawn(async move {
            while let Ok(Some(line)) = lines.next_line().await {
                let line = format!("[{name}] {line}");
                eprintln!("{line}");
                crate::daemon::keep_in_tail(&line);
            }
        });
        self.tasks.lock().unwrap_or_else(|p| p.into_inner()).push(task);
    }

    /// Wait until every forwarder has read to the end (or, for one whose
    /// output stays open, a grace period): the daemons' last lines are then
    /// in the log.
    async fn finish(&self) {
        let tasks: Vec<_> = std::mem::take(&mut *self.tasks.lock().unwrap_or_else(|p| p.into_inner()));
        for task in tasks {
            let _ = tokio::time::timeout(GRACE, task).await;
        }
    }
}

impl DaemonExits {
    /// The supervisor's exit code: 0 after a forwarded signal or a clean run
    /// (a controller that was restarted and then finished cleanly counts as
    /// clean), else the plant's code, else [`exit::LOOP`] for a failed controller.
    pub fn exit_code(&self) -> u8 {
        let code = |c: Option<i32>| c.map_or(exit::LOOP, |c| u8::try_from(c).unwrap_or(exit::LOOP));
        // A restarted controller's earlier failure is in `restarts`; what
        // counts is how the last one ended.
        match (self.signal, code(self.plant), code(self.controller)) {
            (Some(_), _, _) => exit::OK,
            (None, 0, 0) => exit::OK,
            (None, 0, _) => exit::LOOP,
            (None, p, _) => p,
        }
    }
}

/// Why the daemons could not be started.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("cannot start {} (build the workspace: cargo build --release)", path.display())]
    Spawn {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {}", path.display())]
    Output {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the supervisor's runtime")]
    Runtime(#[source] std::io::Error),
}

impl LaunchError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Output { .. } => exit::OUTPUT,
            Self::Spawn { .. } | Self::Runtime(_) => exit::INTERNAL,
        }
    }
}

/// Run both daemons to the end of the scene (or a signal).
pub fn launch(launch: &Launch) -> Result<DaemonExits, LaunchError> {
    std::fs::create_dir_all(&launch.out).map_err(|e| output_error(&launch.out, e))?;
    let scene_path = launch.out.join("scene.toml");
    let text = toml::to_string(&launch.scene).map_err(|e| output_error(&scene_path, std::io::Error::other(e)))?;
    std::fs::write(&scene_path, text).map_err(|e| output_error(&scene_path, e))?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(LaunchError::Runtime)?;
    let exits = runtime.block_on(supervise(launch, &scene_path));
    // A daemon that died by a signal (killed from outside, or by the
    // supervisor after its grace) left its iceoryx2 node and services: a
    // launch that has ended leaves nothing of its instance.
    let cleaned = crate::ipc::clean_dead_nodes(&launch.instance);
    if cleaned > 0 {
        tracing::warn!(
            "removed what {cleaned} dead node(s) of instance `{}` left",
            launch.instance
        );
    }
    exits
}

fn output_error(path: &Path, source: std::io::Error) -> LaunchError {
    LaunchError::Output {
        path: path.to_path_buf(),
        source,
    }
}

fn spawn(bin_dir: &Path, name: &str, args: &[&str], forwarders: &Forwarders) -> Result<Child, LaunchError> {
    let path = bin_dir.join(name);
    let mut command = Command::new(&path);
    // Should the supervisor die (even by SIGKILL), its daemons get SIGTERM:
    // no orphan keeps driving the balloon.
    // SAFETY: only an async-signal-safe prctl runs between fork and exec.
    unsafe {
        command.pre_exec(|| nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(std::io::Error::from));
    }
    let mut child = command
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .map_err(|source| LaunchError::Spawn { path, source })?;
    // Forward the daemon's output, line by line, prefixed with its name.
    for stream in [
        child.stdout.take().map(Stream::Out),
        child.stderr.take().map(Stream::Err),
    ]
    .into_iter()
    .flatten()
    {
        let lines = match stream {
            Stream::Out(s) => Box::pin(BufReader::new(s)) as std::pin::Pin<Box<dyn tokio::io::AsyncBufRead + Send>>,
            Stream::Err(s) => Box::pin(BufReader::new(s)),
        }
        .lines();
        forwarders.forward(name, lines);
    }
    Ok(child)
}

enum Stream {
    Out(tokio::process::ChildStdout),
    Err(tokio::process::ChildStderr),
}

fn send(child: &Child, sig: Signal) {
    if let Some(pid) = child.id() {
        let _ = kill(Pid::from_raw(pid as i32), sig);
    }
}

/// Wait for `child` for `grace`, then SIGTERM it, then SIGKILL it.
async fn reap(child: &mut Child, grace: Duration) -> Option<i32> {
    if let Ok(status) = tokio::time::timeout(grace, child.wait()).await {
        return status.ok().and_then(|s| s.code());
    }
    tracing::warn!("balloon-controller still running {grace:?} after the plant ended: SIGTERM");
    send(child, Signal::SIGTERM);
    if let Ok(status) = tokio::time::timeout(GRACE, child.wait()).await {
        return status.ok().and_then(|s| s.code());
    }
    tracing::warn!("balloon-controller still running {GRACE:?} after SIGTERM: SIGKILL");
    let _ = child.kill().await;
    None
}

/// One restart (or refusal to restart) of a daemon by the supervisor.
#[derive(Debug, Clone, PartialEq)]
pub struct Restart {
    pub daemon: &'static str,
    /// How it ended: an exit code or the signal that killed it.
    pub ended: String,
    /// Seconds since the launch began.
    pub at_seconds: f64,
    /// The same instant, seconds since the UNIX epoch: where it falls among
    /// the plant's ticks.
    pub at_unix: f64,
    /// Whether it started the daemon again (else the plant ran on alone).
    pub restarted: bool,
    /// What the supervisor did.
    pub action: String,
}

fn describe(status: std::io::Result<std::process::ExitStatus>) -> (Option<i32>, String) {
    use std::os::unix::process::ExitStatusExt;
    match status {
        Ok(s) => match (s.code(), s.signal()) {
            (Some(c), _) => (Some(c), format!("exit code {c}")),
            (None, Some(sig)) => (None, format!("killed by signal {sig}")),
            _ => (None, "ended".into()),
        },
        Err(e) => (None, format!("unknown ({e})")),
    }
}

async fn supervise(launch: &Launch, scene_path: &Path) -> Result<DaemonExits, LaunchError> {
    let started = std::time::Instant::now();
    let forwarders = Forwarders::default();
    let scene_arg = scene_path.to_string_lossy().into_owned();
    let out_arg = launch.out.to_string_lossy().into_owned();
    let checkpoint = launch.out.join("ilc-checkpoint.json");
    // A fresh launch learns afresh; only restarts within it reload.
    let _ = std::fs::remove_file(&checkpoint);
    let checkpoint_arg = checkpoint.to_string_lossy().into_owned();
    let stats = launch.out.join(CONTROLLER_STATS);
    let _ = std::fs::remove_file(&stats);
    let stats_arg = stats.to_string_lossy().into_owned();
    let common = ["--scene", scene_arg.as_str(), "--instance", launch.instance.as_str()];
    let mut controller_args = common.to_vec();
    controller_args.extend(["--checkpoint", checkpoint_arg.as_str(), "--stats", stats_arg.as_str()]);
    let mut plant_args = common.to_vec();
    plant_args.extend(["--out", out_arg.as_str()]);
    let mut sigint = signal(SignalKind::interrupt()).map_err(LaunchError::Runtime)?;
    let mut sigterm = signal(SignalKind::terminate()).map_err(LaunchError::Runtime)?;
    let mut controller = Some(spawn(
        &launch.bin_dir,
        "balloon-controller",
        &controller_args,
        &forwarders,
    )?);
    let mut controller_code = None;
    let mut plant = spawn(&launch.bin_dir, "balloon-plant", &plant_args, &forwarders)?;
    // A controller left alone when its plant ended is noticed by the
    // controller within ipc.timeout at the latest.
    let peer_grace = Duration::from_secs_f64(launch.scene.ipc.timeout) + GRACE;
    let policy = &launch.scene.supervise;
    let mut signal_seen = None;
    let mut restarts: Vec<Restart> = Vec::new();
    // A restart decided and not yet due. The wait is a branch of the
    // select, not a sleep inside one: a signal or the plant's end during a
    // long backoff is served at once (the restart is then called off).
    let mut restart_due: Option<tokio::time::Instant> = None;
    loop {
        tokio::select! {
            status = plant.wait() => {
                let (plant_code, _) = describe(status);
                if restart_due.take().is_some() {
                    call_off(&mut restarts, "the plant ended first");
                }
                if let Some(mut c) = controller.take() {
                    // A signal while the controller winds down is passed on
                    // to it at once, not after its grace.
                    let reaped = tokio::select! {
                        code = reap(&mut c, peer_grace) => Ok(code),
                        sig = next_signal(&mut sigint, &mut sigterm) => Err(sig),
                    };
                    controller_code = match reaped {
                        Ok(code) => code,
                        Err(sig) => {
                            tracing::warn!("{}: stopping the controller", sig.as_str());
                            signal_seen.get_or_insert(sig);
                            send(&c, sig);
                            reap(&mut c, GRACE).await
                        }
                    };
                }
                forwarders.finish().await;
                return Ok(DaemonExits { plant: plant_code, controller: controller_code, signal: signal_seen, restarts });
            }
            status = wait_for(&mut controller) => {
                controller = None;
                let (code, ended) = describe(status);
                controller_code = code;
                if code == Some(0) {
                    continue; // it answered the plant's end of run
                }
                let count = restarts.iter().filter(|r| r.restarted).count() as u32;
                let (at_seconds, at_unix) = (started.elapsed().as_secs_f64(), crate::usage::unix_seconds());
                let allowed = policy.restart == RestartPolicy::OnFailure && count < policy.max_restarts;
                if !allowed || signal_seen.is_some() {
                    // The plant keeps ticking on the safe voltage to the end of its run.
                    let why = if signal_seen.is_some() { "stopping on a signal" } else { "supervise.restart or max_restarts" };
                    restarts.push(Restart { daemon: "balloon-controller", ended, at_seconds, at_unix, restarted: false, action: format!("not restarted ({why})") });
                    continue;
                }
                let backoff = policy.restart_delay(count);
                tracing::warn!("balloon-controller {ended}: restarting in {backoff:?} ({} of {})", count + 1, policy.max_restarts);
                restart_due = Some(tokio::time::Instant::now() + backoff);
                let action = format!("restarted after {:.3} s ({} of {})", backoff.as_secs_f64(), count + 1, policy.max_restarts);
                restarts.push(Restart { daemon: "balloon-controller", ended, at_seconds, at_unix, restarted: true, action });
            }
            _ = sleep_until(restart_due) => {
                restart_due = None;
                controller = Some(spawn(&launch.bin_dir, "balloon-controller", &controller_args, &forwarders)?);
            }
            sig = next_signal(&mut sigint, &mut sigterm) => {
                tracing::warn!("{}: stopping both daemons", sig.as_str());
                signal_seen = Some(sig);
                forward(&plant, &controller, sig);
                if restart_due.take().is_some() {
                    call_off(&mut restarts, "stopping on a signal");
                }
            }
        }
    }
}

/// The restart decided last was called off before it was due (`why`): the
/// controller stays down, and the record says so.
fn call_off(restarts: &mut [Restart], why: &str) {
    if let Some(last) = restarts.last_mut() {
        last.restarted = false;
        last.action = format!("not restarted ({why} during the backoff)");
    }
    tracing::warn!("balloon-controller not restarted: {why}");
}

/// The next SIGINT or SIGTERM.
async fn next_signal(sigint: &mut tokio::signal::unix::Signal, sigterm: &mut tokio::signal::unix::Signal) -> Signal {
    tokio::select! {
        _ = sigint.recv() => Signal::SIGINT,
        _ = sigterm.recv() => Signal::SIGTERM,
    }
}

/// The instant `due`, if there is one; otherwise never.
async fn sleep_until(due: Option<tokio::time::Instant>) {
    match due {
        Some(due) => tokio::time::sleep_until(due).await,
        None => std::future::pending().await,
    }
}

/// The exit of the controller, if one runs; otherwise never.
async fn wait_for(child: &mut Option<Child>) -> std::io::Result<std::process::ExitStatus> {
    match child {
        Some(c) => c.wait().await,
        None => std::future::pending().await,
    }
}

fn forward(plant: &Child, controller: &Option<Child>, sig: Signal) {
    send(plant, sig);
    if let Some(c) = controller {
        send(c, sig);
    }
}
