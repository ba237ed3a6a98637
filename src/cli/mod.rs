//! The `balloon` command line: parsing, then one function per command.

mod analyze;
mod bifurcation;
mod equilibrium;
mod latency;
mod launch;
mod monitor;
mod scene;
mod simulate;
mod study;
mod sweep;
mod tradeoff;
mod truth;
mod tune;

use crate::daemon::{fail, init_logging, Chain};
use crate::exit;
use crate::scene::{Scene, SceneError};
use balloon_args::{Mode, SceneArgs};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Real-time controller service for dielectric elastomer balloon actuators.
///
/// All quantities are dimensionless unless named otherwise: time in units of
/// t0 = R1·sqrt(ρ1/μ1), voltage in units of H1·sqrt(μ1/ε).
#[derive(Debug, Parser)]
#[command(name = "balloon", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a scene in this process and write trace, Poincaré samples,
    /// summary and plots.
    Simulate(SimulateArgs),
    /// Print every static equilibrium of a scene and its stability.
    Equilibrium(SceneArgs),
    /// Run the plant and controller daemons over iceoryx2 under a supervisor
    /// (default: ILC-PD, G = 5, lockstep) and print a short table.
    Launch(LaunchArgs),
    /// Regenerate the speed-against-accuracy tables: work-precision of the
    /// integrators, steady error against the tick, the stability limit
    /// (without --scene: the built-in scene at G = 8, Fig. 2's non-chaotic
    /// case).
    Tradeoff(TradeoffArgs),
    /// Run a grid of PD / ILC-PD gains in parallel and map the steady error
    /// (paper Fig. 5).
    Sweep(SweepArgs),
    /// Run the Cartesian product of any scene keys (`--grid`), each point a
    /// full closed-loop run, into results.csv: sharded, resumable, merged
    /// (`study merge`), or as a Slurm job array (`--slurm`).
    Study(StudyArgs),
    /// Find the settings of scene keys (gains, filters) with the least 90th
    /// percentile of the steady error over seeds of the rig's noise, a
    /// diverged run counting as lost; check them on held-out seeds; write
    /// tune.json, tuned.toml and tune.png.
    Tune(TuneArgs),
    /// Print the scene as it will run (file, defaults and overrides
    /// resolved) as TOML, every key spelled out.
    Scene(SceneArgs),
    /// Run a scene open loop and measure its dynamics: largest Lyapunov
    /// exponent, the 0-1 test's K, a classification, a long Poincaré section.
    Analyze(AnalyzeArgs),
    /// Sweep one numeric scene key and analyse every value in parallel: a
    /// bifurcation diagram of the Poincaré λ1, with exponents and K.
    Bifurcation(BifurcationArgs),
    /// Watch a running loop live: a terminal dashboard of its telemetry
    /// (`q` quits, `p` pauses, `+`/`-` change the time window), or with
    /// `--once` its latest status as JSON.
    Monitor(MonitorArgs),
    /// Qualify this PC before a rig runs on it: how late a timed sleep and
    /// an iceoryx2 event from another process wake a loop at a tick rate,
    /// priority and CPUs, against a deadline; a table (or --json), DIR/
    /// latency.json and DIR/latency.png.
    Latency(LatencyArgs),
    /// Judge a run through `balloon-daq` against the box's own record of its
    /// balloon (`balloon-daq --truth FILE`): the true tracking error beside
    /// the sensed one, each reading's stamp against when the box took it,
    /// and when each setpoint landed; a table (or --json) and DIR/truth.json.
    Truth(TruthArgs),
    /// The peer process of `balloon latency` (it runs itself as this).
    #[command(name = crate::latency::PEER_COMMAND, hide = true)]
    LatencyPeer(LatencyPeerArgs),
}

#[derive(Debug, Clone, Args)]
pub struct LatencyArgs {
    /// Ticks per second of both loops.
    #[arg(long, value_name = "HZ", default_value_t = 1600.0)]
    pub rate: f64,
    /// How long each of the two measurements runs: rate × seconds wake-ups each.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub seconds: f64,
    /// The waking threads' scheduling, as realtime.priority: 0 the normal
    /// scheduler, 1-99 SCHED_FIFO.
    #[arg(long, value_name = "0-99", default_value_t = 0)]
    pub priority: u8,
    /// CPUs of the thread that is woken, as realtime.plant_cpus and as Linux
    /// lists them (`1`, `0-2,5`); default: any.
    #[arg(long, value_name = "LIST", default_value = "")]
    pub cpus: String,
    /// CPUs of the peer process that sleeps and notifies, as
    /// realtime.controller_cpus; default: any.
    #[arg(long, value_name = "LIST", default_value = "")]
    pub peer_cpus: String,
    /// The deadline, as realtime.deadline: the fraction of a tick a wake-up
    /// may take before it counts as late.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.5)]
    pub deadline: f64,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/latency")]
    pub out: PathBuf,
    /// Print the result as JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
pub struct TruthArgs {
    /// The run's folder (`balloon launch --out DIR` through the box).
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// The box's record of the same run (`balloon-daq --truth FILE`).
    #[arg(long = "box", value_name = "FILE")]
    pub truth: PathBuf,
    /// Print the judgement as JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Args)]
pub struct LatencyPeerArgs {
    /// The probe's iceoryx2 services.
    #[arg(long)]
    pub service: String,
    #[arg(long)]
    pub ticks: u64,
    #[arg(long)]
    pub period_ns: u64,
    #[arg(long)]
    pub priority: u8,
    /// The peer's CPUs (empty: any).
    #[arg(long)]
    pub cpus: String,
    /// The measuring thread's CPUs.
    #[arg(long)]
    pub other_cpus: String,
}

#[derive(Debug, Clone, Args)]
pub struct MonitorArgs {
    /// The loop's instance (the prefix of its service names); the monitor
    /// waits for it to start.
    #[arg(long, value_name = "NAME", default_value = "balloon", value_parser = balloon_args::instance_name)]
    pub instance: String,
    /// Print the latest status as JSON and exit, instead of the dashboard.
    #[arg(long)]
    pub once: bool,
    /// With --once: how long to wait for the loop and its first message.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0, requires = "once")]
    pub wait: f64,
}

#[derive(Debug, Clone, Args)]
pub struct LaunchArgs {
    /// Scene file; without it: the built-in scene with control.kind=ilc-pd,
    /// control.kp=2, control.kd=8 (Table 1, G = 5), lockstep.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Override run.mode.
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Prefix of every service name, so several loops run side by side.
    #[arg(long, value_name = "NAME", default_value = "balloon", value_parser = balloon_args::instance_name)]
    pub instance: String,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/launch")]
    pub out: PathBuf,
    /// Serve the running loop to Foxglove over its WebSocket protocol on
    /// ADDR (host:port; without a value 127.0.0.1:8765): the channels of
    /// run.mcap, read-only, no authentication (docs/foxglove.md).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::live::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// Also write a JUnit XML report of the scene's `[expect]` to FILE, the
    /// daemons' last lines in its system-err.
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
}

#[derive(Debug, Clone, Args)]
pub struct TradeoffArgs {
    /// Scene file; without it the built-in scene with passive.g=8 (Fig. 2's
    /// non-chaotic case) for the work-precision table.
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/tradeoff")]
    pub out: PathBuf,
    /// Also run the realtime table: the two daemons at 1 kHz and 10 kHz for
    /// each wait strategy (spin, hybrid, block, paced), 5 s each: eight
    /// launches, about 40 s more.
    #[arg(long)]
    pub realtime: bool,
}

#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Proportional gains, `start:stop:step` (inclusive) or one value.
    #[arg(long, value_name = "RANGE", default_value = "0:20:1")]
    pub kp: String,
    /// Derivative gains, `start:stop:step` (inclusive) or one value.
    #[arg(long, value_name = "RANGE", default_value = "0:20:1")]
    pub kd: String,
    /// Controller kinds to sweep, comma-separated.
    #[arg(long, value_name = "KINDS", default_value = "pd,ilc-pd")]
    pub kinds: String,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/sweep")]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct StudyArgs {
    #[command(subcommand)]
    pub command: Option<StudyCommand>,
    #[command(flatten)]
    pub run: StudyRunArgs,
}

#[derive(Debug, Clone, Subcommand)]
pub enum StudyCommand {
    /// Check that the shards belong to one study, are complete and do not
    /// overlap, and write its results.csv in run order with its plots.
    Merge(MergeArgs),
}

#[derive(Debug, Clone, Args)]
pub struct MergeArgs {
    /// The shards' output folders (each with study.json and results.csv).
    #[arg(value_name = "DIR", required = true)]
    pub dirs: Vec<PathBuf>,
    /// Folder of the merged study (created if missing; not one of the shards).
    #[arg(long, value_name = "DIR", required = true)]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
pub struct StudyRunArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// A dimension: a scene key and its values, `KEY=start:stop:step`
    /// (inclusive) or `KEY=v1,v2,...` (repeatable; runs are numbered with
    /// the last --grid varying fastest).
    #[arg(long = "grid", value_name = "KEY=VALUES")]
    pub grid: Vec<String>,
    /// Also the statistics over the values of this --grid key, for every
    /// point of the others: median, 90th percentile and worst steady error,
    /// and the runs that diverged (spread.csv, spread.png), e.g. `--over plant.seed`.
    #[arg(long, value_name = "KEY")]
    pub over: Option<String>,
    /// Run only shard K of N: runs K-1, K-1+N, K-1+2N, ...
    #[arg(long, value_name = "K/N", conflicts_with = "slurm")]
    pub shard: Option<String>,
    /// Continue the study in --out: skip the runs its results.csv holds.
    #[arg(long, conflicts_with = "slurm")]
    pub resume: bool,
    /// Worker threads (default: one per core); with --slurm, the CPUs of each task (default 1).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/study")]
    pub out: PathBuf,
    /// Write DIR/study.sbatch, a Slurm job array with one task per shard, and
    /// submit it with sbatch (DIR must be on a filesystem every node sees).
    #[arg(long)]
    pub slurm: bool,
    /// With --slurm: tasks in the array, the study's N (default: the runs, at most 16).
    #[arg(long, value_name = "N", requires = "slurm")]
    pub tasks: Option<u64>,
    /// With --slurm: the partition to submit to.
    #[arg(long, value_name = "P", requires = "slurm")]
    pub partition: Option<String>,
    /// With --slurm: each task's time limit.
    #[arg(long, value_name = "HH:MM:SS", requires = "slurm")]
    pub time: Option<String>,
    /// With --slurm: wait for the array, then merge its shards into DIR.
    #[arg(long, requires = "slurm", conflicts_with = "dry_run")]
    pub wait: bool,
    /// With --slurm: write the script only, do not submit it.
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
}

#[derive(Debug, Clone, Args)]
pub struct TuneArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// A key to tune and its range, `KEY=LO:HI` (repeatable), e.g.
    /// `--tune control.kp=0:20`; the search starts from the scene's own value.
    #[arg(long = "tune", value_name = "KEY=LO:HI")]
    pub tune: Vec<String>,
    /// Seeds of the rig's noise the objective is taken over: plant.seed = 1..=N.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub seeds: u64,
    /// Seeds the answer is checked on afterwards, none of them searched
    /// over: plant.seed = N+1..=N+M.
    #[arg(long, value_name = "M", default_value_t = 20)]
    pub held_out: u64,
    /// The most evaluations of the objective (each one run per seed).
    #[arg(long, value_name = "N", default_value_t = 120)]
    pub evaluations: usize,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/tune")]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/simulate")]
    pub out: PathBuf,
    /// Also write a JUnit XML report of the scene's `[expect]` to FILE.
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
}

/// Parse the process's arguments, set up logging, run the command.
pub fn main() -> ExitCode {
    end_quietly_on_a_closed_pipe();
    init_logging();
    ExitCode::from(run(Cli::parse()))
}

/// A reader that goes away (`balloon study … | head -1`) ends the command
/// as it ends Unix tools: by SIGPIPE at the next write, quietly. Rust
/// ignores SIGPIPE, so that write would fail, and `println!` panics on the
/// failure (exit 101). What the command wrote to its files stays: results
/// and traces go out a whole row at a time, and a study resumes from them.
/// The daemons keep Rust's default: they must outlive a closed log pipe
/// long enough to stop cleanly.
fn end_quietly_on_a_closed_pipe() {
    use nix::sys::signal::{signal, SigHandler, Signal};
    // SAFETY: restores the default disposition at start-up, before any
    // thread or handler exists.
    let _ = unsafe { signal(Signal::SIGPIPE, SigHandler::SigDfl) };
}

/// Run a parsed command line; returns the exit code.
pub fn run(cli: Cli) -> u8 {
    match cli.command {
        Command::Simulate(args) => {
            write_junit(args.junit.as_deref(), args.scene.scene.as_deref(), simulate::run(&args))
        }
        Command::Equilibrium(args) => equilibrium::run(&args),
        Command::Sweep(args) => sweep::run(&args),
        Command::Study(args) => study::run(&args),
        Command::Tune(args) => tune::run(&args),
        Command::Launch(args) => write_junit(args.junit.as_deref(), args.scene.scene.as_deref(), launch::run(&args)),
        Command::Tradeoff(args) => tradeoff::run(&args),
        Command::Scene(args) => scene::run(&args),
        Command::Analyze(args) => analyze::run(&args),
        Command::Bifurcation(args) => bifurcation::run(&args),
        Command::Monitor(args) => monitor::run(&args),
        Command::Latency(args) => latency::run(&args),
        Command::LatencyPeer(args) => latency::peer(&args),
        Command::Truth(args) => truth::run(&args),
    }
}

/// A line per expectation of the scene's `[expect]` (none without one).
fn print_expectations(summary: &crate::output::Summary) {
    for e in summary.expectations.iter().flatten() {
        println!("  expect {}", e.line());
    }
}

/// How `simulate` or `launch` ended, for its `--junit` report.
pub struct CommandOutcome {
    code: u8,
    /// The scene's `[expect]`; none if the scene was refused.
    expect: Option<crate::scene::Expect>,
    /// The summary, if the run got that far.
    summary: Option<crate::output::Summary>,
    /// Why it failed, when its summary does not say (or there is none).
    error: Option<String>,
}

impl CommandOutcome {
    /// A run with a summary (whose `error` says why it failed, unless
    /// `error` overrides it: a failure after the summary was written).
    fn with_summary(code: u8, summary: crate::output::Summary, error: Option<String>) -> Self {
        Self {
            code,
            expect: None,
            summary: Some(summary),
            error,
        }
    }

    /// A run that failed before it had a summary: the error printed.
    fn failed(expect: Option<crate::scene::Expect>, message: impl std::fmt::Display, code: u8) -> Self {
        let message = message.to_string();
        fail(&message, code);
        Self::reported(expect, message, code)
    }

    /// A run that failed before it had a summary, its error printed already.
    fn reported(expect: Option<crate::scene::Expect>, message: String, code: u8) -> Self {
        Self {
            code,
            expect,
            summary: None,
            error: Some(message),
        }
    }
}

/// A run that has its summary, ended with `code` (and `error`, if one came
/// after the summary), once its plots are drawn into `dir` from its files:
/// plots that cannot be drawn are exit 4 unless the run failed already, and
/// its verdict stays as its summary has it.
fn plotted(dir: &std::path::Path, code: u8, summary: crate::output::Summary, error: Option<String>) -> CommandOutcome {
    match crate::plot::draw_run(dir) {
        Ok(()) => CommandOutcome::with_summary(code, summary, error),
        Err(e) => {
            let message = format!("cannot draw the plots: {e}");
            let code = unless_failed(code, fail(&message, exit::OUTPUT));
            CommandOutcome::with_summary(code, summary, Some(message))
        }
    }
}

/// Write `--junit FILE` if asked, for every way the run ended (a report
/// never goes missing, so CI never reads a failed run as one without
/// tests): the exit code, or 4 if the report cannot be written.
fn write_junit(junit: Option<&std::path::Path>, scene: Option<&std::path::Path>, finished: CommandOutcome) -> u8 {
    let code = finished.code;
    let Some(path) = junit else {
        return code;
    };
    let not_evaluated = finished
        .expect
        .as_ref()
        .map(crate::output::expectations::not_evaluated)
        .unwrap_or_default();
    let ran = match &finished.summary {
        Some(summary) => crate::junit::Ran {
            code,
            error: finished.error.as_deref().or(summary.error.as_deref()),
            expectations: summary.expectations.as_deref().unwrap_or_default(),
            wall_seconds: summary.wall_seconds,
        },
        None => crate::junit::Ran {
            code,
            error: finished.error.as_deref(),
            expectations: &not_evaluated,
            wall_seconds: 0.0,
        },
    };
    let log = crate::daemon::log_tail();
    let written = crate::junit::report(&crate::junit::scene_name(scene), &ran, &log)
        .map_err(|e| e.to_string())
        .and_then(|xml| std::fs::write(path, xml).map_err(|e| e.to_string()));
    match written {
        Ok(()) => code,
        Err(e) => unless_failed(code, fail(format!("--junit {}: {e}", path.display()), exit::OUTPUT)),
    }
}

/// `later`, a failure after the run (an output it cannot write), replaces a
/// `code` that says the run went well (0, or 6: it ran and was judged); a
/// failure of the run itself keeps its code.
fn unless_failed(code: u8, later: u8) -> u8 {
    if code == exit::OK || code == exit::EXPECTATION {
        later
    } else {
        code
    }
}

/// Load a scene or report why not.
fn load_scene(args: &SceneArgs) -> Result<Scene, u8> {
    args.load().map_err(|e| fail(e, exit::BAD_INPUT))
}

#[derive(Debug, Clone, Args)]
pub struct AnalyzeArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/analyze")]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
pub struct BifurcationArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// The numeric scene key to sweep and its inclusive range, e.g.
    /// `passive.g=2:9:0.05`.
    #[arg(long, value_name = "KEY=START:STOP:STEP")]
    pub over: String,
    /// Worker threads (default: one per core).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out/bifurcation")]
    pub out: PathBuf,
}

/// A progress bar of `total` `unit`s on stderr when it is a terminal, else hidden.
fn progress_bar(total: u64, unit: &str) -> indicatif::ProgressBar {
    let bar = if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        indicatif::ProgressBar::new(total)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let template = format!("{{bar:40}} {{pos}}/{{len}} {unit}, {{elapsed}} elapsed, ETA {{eta}}");
    bar.set_style(
        indicatif::ProgressStyle::with_template(&template).unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Size rayon's pool to `--jobs`, or report a bad value.
fn set_jobs(jobs: Option<usize>) -> Result<(), u8> {
    if let Some(n) = jobs {
        if n == 0 {
            return Err(fail(SceneError::range("--jobs", 0, "must be ≥ 1"), exit::BAD_INPUT));
        }
        // Only fails if a global pool exists already, which it cannot here.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n).build_global();
    }
    Ok(())
}
