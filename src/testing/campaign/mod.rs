//! A fault campaign: many real launches of one scene, each hit by faults
//! drawn from a seeded schedule at random instants, and after every run the
//! invariants a lab relies on, checked from what the run left behind.
//!
//! Faults one at a time have their tests (`tests/loops/faults.rs`); a rig left
//! running for hours meets them mixed, at moments nobody chose. This is the
//! Jepsen way of asking what that costs: the same seed gives the same
//! schedule (`--seed S --only K` replays run K alone), and a violated
//! invariant names the run and its seed. `tests/loops/faults.rs` runs a short
//! campaign of every kind; `benches/campaign.sh` the long one behind the
//! table in `docs/campaign.md`.
//!
//! On the model rig each run is the rig's scene
//! (`config/rig-realtime-g5.toml`: ILC-PD at the balloon's own time scale,
//! 1.6 kHz) for 130 periods, 8 s of wall clock, with a voltage limit. On the
//! box rig it is the LabJack scene (`config/rig-modbus-labjack.toml`)
//! through `balloon-daq`, the DAQ box in software, at 51 Hz (the rate
//! `tests/loops/modbus.rs` holds on these machines) for 14 periods, 27 s; there
//! the box itself is stalled, killed and restarted too. Run 0 has no
//! faults: its error over the last periods is what a recovery is held to.

mod daq_box;
mod records;

use super::{pids, processes_of, Running, Scenario, STOP_MARGIN};
use crate::output::Summary;
use daq_box::DaqBox;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use records::{check_mcap, check_voltage, read_trace};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// What a campaign injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// The controller stopped (SIGSTOP, then SIGCONT) for 1–200 ms.
    ControllerStall,
    /// The controller killed (SIGKILL); the run restarts it or not.
    ControllerKill,
    /// The plant stopped for 1–200 ms.
    PlantStall,
    /// The plant killed: the run ends, exit 5.
    PlantKill,
    /// The supervisor killed: its daemons follow it (parent-death signal).
    SupervisorKill,
    /// `stress-ng --cpu` on every core for 1–2 s.
    CpuLoad,
    /// The output folder (a small tmpfs) filled up: the run ends, exit 4.
    DiskFull,
    /// 1–12 telemetry readers attached for 0.2–2 s (8 slots).
    Readers,
    /// The Modbus box stopped for 1–200 ms (the box rig only).
    BoxStall,
    /// The Modbus box killed: the plant loses its device, exit 5.
    BoxKill,
    /// The Modbus box killed and started again on its address: to the
    /// plant a lost connection as well (exit 5), and the new box gets the
    /// safe voltage.
    BoxRestart,
}

impl Kind {
    /// The kinds of the model rig.
    pub const ALL: [Kind; 8] = [
        Kind::ControllerStall,
        Kind::ControllerKill,
        Kind::PlantStall,
        Kind::PlantKill,
        Kind::SupervisorKill,
        Kind::CpuLoad,
        Kind::DiskFull,
        Kind::Readers,
    ];
    /// The kinds only the box rig has.
    pub const BOX: [Kind; 3] = [Kind::BoxStall, Kind::BoxKill, Kind::BoxRestart];

    pub fn name(self) -> &'static str {
        match self {
            Kind::ControllerStall => "controller-stall",
            Kind::ControllerKill => "controller-kill",
            Kind::PlantStall => "plant-stall",
            Kind::PlantKill => "plant-kill",
            Kind::SupervisorKill => "supervisor-kill",
            Kind::CpuLoad => "cpu-load",
            Kind::DiskFull => "disk-full",
            Kind::Readers => "readers",
            Kind::BoxStall => "box-stall",
            Kind::BoxKill => "box-kill",
            Kind::BoxRestart => "box-restart",
        }
    }

    /// A fault after which the run cannot go on: at most one a run, its last.
    pub fn ends_run(self) -> bool {
        matches!(
            self,
            Kind::PlantKill | Kind::SupervisorKill | Kind::DiskFull | Kind::BoxKill | Kind::BoxRestart
        )
    }

    /// `all` (every kind `rig` has), or names separated by commas.
    pub fn parse_mix(text: &str, rig: Rig) -> Result<Vec<Kind>, String> {
        let kinds = rig.kinds();
        if text == "all" {
            return Ok(kinds);
        }
        let mut mix = Vec::new();
        for name in text.split(',').map(str::trim) {
            let kind = kinds.iter().copied().find(|k| k.name() == name).ok_or_else(|| {
                let names: Vec<_> = kinds.iter().map(|k| k.name()).collect();
                let other = Kind::BOX.iter().any(|k| k.name() == name);
                let hint = if other {
                    " (the box's faults need --rig box)"
                } else {
                    ""
                };
                format!(
                    "unknown fault `{name}`{hint}: allowed on the {} rig are `all` or {}",
                    rig.name(),
                    names.join(", ")
                )
            })?;
            if !mix.contains(&kind) {
                mix.push(kind);
            }
        }
        Ok(mix)
    }
}

/// What the runs drive: the model in the plant daemon, or a Modbus box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rig {
    /// `plant.driver = "model"`: the loop at the balloon's own time, 1.6 kHz.
    Model,
    /// `plant.driver = "modbus"` through `balloon-daq`, at 51 Hz.
    Box,
}

impl Rig {
    pub fn name(self) -> &'static str {
        match self {
            Rig::Model => "model",
            Rig::Box => "box",
        }
    }

    /// `model` or `box`.
    pub fn parse(text: &str) -> Result<Self, String> {
        [Rig::Model, Rig::Box]
            .into_iter()
            .find(|r| r.name() == text)
            .ok_or_else(|| format!("unknown rig `{text}`: allowed are `model` and `box`"))
    }

    /// The scene its runs launch unless told otherwise.
    pub fn scene(self) -> &'static str {
        match self {
            Rig::Model => "config/rig-realtime-g5.toml",
            Rig::Box => "config/rig-modbus-labjack.toml",
        }
    }

    /// Every kind of fault it has.
    pub fn kinds(self) -> Vec<Kind> {
        match self {
            Rig::Model => Kind::ALL.to_vec(),
            Rig::Box => Kind::ALL.iter().chain(&Kind::BOX).copied().collect(),
        }
    }

    /// Periods of 100 ticks a run has; the recovery is judged over the last two.
    fn periods(self) -> usize {
        match self {
            Rig::Model => 130,
            // ILC-PD through the box is still converging at period 8 (2.6 %
            // of A, halving a period): a run that lost a period or two of
            // learning to a fault late in 8 could not be back within 4× of
            // it in the two periods left (two controller kills at periods
            // 3 and 4 left 23 % at period 7, in seed 30's first campaign).
            Rig::Box => 14,
        }
    }

    /// The wall-clock frame of a run, ms after both daemons started: faults
    /// that the run survives fall in `[first, last]` and are over by
    /// `quiet`, which leaves the last periods to judge the recovery by.
    fn frame(self) -> Frame {
        match self {
            Rig::Model => Frame {
                first: 1_000,
                last: 4_500,
                quiet: 5_500,
            },
            // 27 s a run, a period 1.95 s: over by 11 s leaves eight
            // periods to recover in.
            Rig::Box => Frame {
                first: 2_000,
                last: 9_000,
                quiet: 11_000,
            },
        }
    }
}

/// See [`Rig::frame`].
#[derive(Debug, Clone, Copy)]
struct Frame {
    first: u64,
    last: u64,
    quiet: u64,
}

/// One fault of a run's schedule.
#[derive(Debug, Clone, Serialize)]
pub struct Fault {
    pub kind: Kind,
    /// When, ms after both daemons had started.
    pub at_ms: u64,
    /// How long (a stall, a load, the readers); 0 for a kill.
    pub ms: u64,
    /// Readers to attach.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub readers: Option<u32>,
}

/// One run's schedule, a function of the campaign's seed and the run's
/// number alone (a run replays without the ones before it).
#[derive(Debug, Clone, Serialize)]
pub struct FaultPlan {
    pub run: u32,
    /// `supervise.restart = on-failure` (else `never`).
    pub restart: bool,
    pub faults: Vec<Fault>,
}

/// SplitMix64 (Steele, Lea & Flood 2014): a schedule that stays the same
/// across crate versions, which a library generator does not promise.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi]`.
    fn between(&mut self, lo: u64, hi: u64) -> u64 {
        lo + self.next() % (hi - lo + 1)
    }

    /// Log-uniform in `[lo, hi]`: short stalls as often as long ones.
    fn log_between(&mut self, lo: u64, hi: u64) -> u64 {
        let u = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
        ((lo as f64).ln() + u * ((hi as f64).ln() - (lo as f64).ln()))
            .exp()
            .round() as u64
    }

    fn chance(&mut self, p: f64) -> bool {
        ((self.next() >> 11) as f64 / (1u64 << 53) as f64) < p
    }
}

/// Controller kills a run may take (the scene allows 3 restarts).
const MAX_KILLS: usize = 2;

/// The schedule of run `run` of the campaign `seed` over `mix` on `rig`.
/// Run 0 has none: it is the fault-free reference.
pub fn plan(seed: u64, run: u32, mix: &[Kind], rig: Rig) -> FaultPlan {
    let Frame { first, last, quiet } = rig.frame();
    let mut rng = SplitMix(seed ^ (u64::from(run) << 32) ^ 0x6261_6c6c_6f6f_6e21);
    let mut plan = FaultPlan {
        run,
        restart: rng.chance(0.75),
        faults: Vec::new(),
    };
    let survivable: Vec<Kind> = mix.iter().copied().filter(|k| !k.ends_run()).collect();
    let ending: Vec<Kind> = mix.iter().copied().filter(|k| k.ends_run()).collect();
    if run == 0 {
        return plan;
    }
    let count = if ending.is_empty() {
        rng.between(1, 4)
    } else {
        rng.between(0, 4)
    };
    // Drawn whatever the mix, so that a schedule depends on the seed alone.
    let count = if survivable.is_empty() { 0 } else { count };
    for _ in 0..count {
        let kind = survivable[rng.between(0, survivable.len() as u64 - 1) as usize];
        let kills = plan.faults.iter().filter(|f| f.kind == Kind::ControllerKill).count();
        if kind == Kind::ControllerKill && kills >= MAX_KILLS {
            continue;
        }
        let at_ms = rng.between(first, last);
        let (ms, readers) = match kind {
            Kind::ControllerStall | Kind::PlantStall | Kind::BoxStall => (rng.log_between(1, 200), None),
            // stress-ng's timeout is in whole seconds.
            Kind::CpuLoad => (rng.between(1, 2) * 1000, None),
            Kind::Readers => (rng.between(200, 2000), Some(rng.between(1, 12) as u32)),
            _ => (0, None),
        };
        // Over by `quiet`, whatever it is.
        let at_ms = at_ms.min(quiet.saturating_sub(ms));
        plan.faults.push(Fault {
            kind,
            at_ms,
            ms,
            readers,
        });
    }
    if !ending.is_empty() && (plan.faults.is_empty() || rng.chance(0.35)) {
        let kind = ending[rng.between(0, ending.len() as u64 - 1) as usize];
        let after = plan.faults.iter().map(|f| f.at_ms + f.ms).max().unwrap_or(first);
        plan.faults.push(Fault {
            kind,
            at_ms: rng.between(after + 100, quiet + 500),
            ms: 0,
            readers: None,
        });
    }
    plan.faults.sort_by_key(|f| f.at_ms);
    plan
}

/// What a campaign runs.
#[derive(Debug, Clone)]
pub struct Campaign {
    pub seed: u64,
    /// Runs 0..runs (run 0 is the fault-free reference).
    pub runs: u32,
    pub mix: Vec<Kind>,
    pub rig: Rig,
    /// The scene every run launches.
    pub scene: PathBuf,
    /// Where the JSON lines, the table and the folders of failed runs go.
    pub out: PathBuf,
    /// Only this run (and run 0 for the reference).
    pub only: Option<u32>,
    /// More overrides, after the campaign's own (`KEY=VALUE`, as `--set`).
    pub sets: Vec<String>,
    /// Keep every run's folder (else only those of run 0 and of failed runs).
    pub keep: bool,
}

/// A fault as it was injected.
#[derive(Debug, Clone, Serialize)]
pub struct Injected {
    #[serde(flatten)]
    pub fault: Fault,
    /// When it was injected, ms after both daemons started; none if it
    /// could not be (its target was not running).
    pub injected_ms: Option<u64>,
    pub outcome: String,
}

/// An invariant's verdict: `None` when it held.
pub type Verdict = Option<String>;

/// The invariants checked after every run (docs/campaign.md).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Invariants {
    /// The exit code is the one documented for what happened.
    pub exit_code: Verdict,
    /// Every integrated tick is a whole row of `trace.csv`: no torn row,
    /// no NaN, no row twice, none missing.
    pub trace: Verdict,
    /// `on_time + late + missing = ticks`.
    pub ledger: Verdict,
    /// The applied voltage within `[0, v_max]`, and the safe voltage
    /// wherever the plant flags it.
    pub voltage: Verdict,
    /// No fault ends in exit 3.
    pub no_divergence: Verdict,
    /// After the faults, the error back within the bound from run 0.
    pub recovery: Verdict,
    /// No process and no iceoryx2 resource of the instance left, and a new
    /// launch on it starts at once.
    pub nothing_left: Verdict,
    /// The box rig: where the plant lived to stop the run and a box serves
    /// at the end, the box's DAC holds the safe voltage (read from the box).
    pub box_safe: Verdict,
}

impl Invariants {
    fn all(&self) -> [(&'static str, &Verdict); 8] {
        [
            ("exit_code", &self.exit_code),
            ("trace", &self.trace),
            ("ledger", &self.ledger),
            ("voltage", &self.voltage),
            ("no_divergence", &self.no_divergence),
            ("recovery", &self.recovery),
            ("nothing_left", &self.nothing_left),
            ("box_safe", &self.box_safe),
        ]
    }

    /// The invariants that failed, each with what was found.
    pub fn violated(&self) -> Vec<(&'static str, &str)> {
        self.all()
            .into_iter()
            .filter_map(|(name, v)| v.as_deref().map(|why| (name, why)))
            .collect()
    }
}

/// One run's JSON line.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    pub run: u32,
    pub seed: u64,
    pub rig: Rig,
    pub restart: bool,
    pub faults: Vec<Injected>,
    /// The launch's exit code; null if it was killed by a signal.
    pub exit_code: Option<i32>,
    pub expected_exit_code: Option<i32>,
    /// Ticks the plant integrated (its summary; none if it left none).
    pub ticks: Option<u64>,
    /// Whole rows of `trace.csv` (the row at T = 0 included).
    pub rows: u64,
    /// Integrated ticks without their row (0 unless a row was lost).
    pub rows_lost: u64,
    /// `run.mcap`'s state messages, whole, in order (after a kill or a full
    /// disk it may end before or after the trace).
    pub mcap_messages: Option<u64>,
    /// Max error over the last two periods, fraction of A.
    pub end_error: Option<f64>,
    /// The largest stretch and voltage of the run (how near the balloon came
    /// to its snap-through).
    pub lambda1_max: Option<f64>,
    pub voltage_max: Option<f64>,
    /// The controller's restarts (`summary.json`).
    pub restarts: Option<u64>,
    /// The box rig: the voltage the box's DAC held after the run, read from
    /// the box (where it was checked).
    pub box_voltage_after: Option<f64>,
    /// How long the next launch on the instance took to start and finish, ms.
    pub next_launch_ms: Option<u64>,
    pub wall_seconds: f64,
    pub invariants: Invariants,
    pub ok: bool,
}

/// Why a campaign could not run (a violated invariant is not one: it is in
/// the report).
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("cannot write {}: {source}", path.display())]
    Output { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Harness(#[from] super::HarnessError),
    #[error("the fault-free run 0 did not finish cleanly (exit {exit_code:?}): {why}")]
    Reference { exit_code: Option<i32>, why: String },
    #[error("cannot {what}: {why}")]
    Tool { what: String, why: String },
}

/// Every run's tick (the trace's rows are held to it) and voltage limit.
const TICK: f64 = 0.5;
const V_MAX: f64 = 0.5;

/// The overrides every run on `rig` has: its periods, a voltage limit,
/// `run.mcap` beside the trace (its messages are checked against it), short
/// timeouts so that a killed plant's launch ends soon. On the model rig the
/// scene is the rig's (ILC-PD at the balloon's own time, 1.6 kHz, hybrid
/// waits: 8 s of wall clock); on the box rig the LabJack scene slowed 32×
/// (51 Hz, 27 s) with one round trip a tick and 100 ms a request, as
/// `tests/loops/modbus.rs` runs it.
fn sets(rig: Rig) -> Vec<String> {
    let periods = rig.periods();
    let mut sets = vec![
        "run.mode=realtime".into(),
        format!("run.tick={TICK}"),
        format!("run.duration={}", periods * 50),
        format!("metrics.steady_periods=[{}, {periods}]", periods - 1),
        format!("control.v_max={V_MAX}"),
        "ipc.timeout=2".into(),
        "safety.sample_timeout=0.3".into(),
        "output.mcap=true".into(),
    ];
    if rig == Rig::Box {
        sets.extend([
            "realtime.time_scale=32".into(),
            "plant.modbus.exchange=\"read-write\"".into(),
            "plant.modbus.timeout=0.1".into(),
        ]);
    }
    sets
}

/// The whole campaign: a JSON line per run into `runs.jsonl` as each ends
/// (`on_run` sees it too), then the table into `summary.md`.
pub fn run(campaign: &Campaign, mut on_run: impl FnMut(&RunReport)) -> Result<Vec<RunReport>, CampaignError> {
    std::fs::create_dir_all(&campaign.out).map_err(|e| output(&campaign.out, e))?;
    check_tools(&campaign.mix)?;
    let lines_path = campaign.out.join("runs.jsonl");
    let mut lines = std::fs::File::create(&lines_path).map_err(|e| output(&lines_path, e))?;
    let mut reports: Vec<RunReport> = Vec::new();
    let mut bound = None;
    let numbers: Vec<u32> = match campaign.only {
        Some(k) if k > 0 => vec![0, k],
        _ => (0..campaign.runs).collect(),
    };
    for k in numbers {
        let plan = plan(campaign.seed, k, &campaign.mix, campaign.rig);
        let report = one_run(campaign, &plan, bound)?;
        if k == 0 {
            let why = report.invariants.violated();
            match report.end_error {
                Some(e) if why.is_empty() => bound = Some(campaign.rig.recovery_bound(e)),
                _ => {
                    return Err(CampaignError::Reference {
                        exit_code: report.exit_code,
                        why: format!("{why:?}"),
                    })
                }
            }
        }
        use std::io::Write;
        let line = serde_json::to_string(&report).expect("a report serialises");
        writeln!(lines, "{line}").map_err(|e| output(&lines_path, e))?;
        on_run(&report);
        reports.push(report);
    }
    let table_path = campaign.out.join("summary.md");
    std::fs::write(&table_path, table(campaign, &reports)).map_err(|e| output(&table_path, e))?;
    Ok(reports)
}

impl Rig {
    /// The error a run must be back within after its faults: a multiple of
    /// the fault-free run's over the same periods, and no tighter than 0.2 %
    /// of A (the fault-free realtime run's own spread from one run to the
    /// next on a busy machine). Four times on the model. Eight through the
    /// box, whose 14 periods are still converging: seed 60's run 5 (a
    /// controller killed in period 2, then a CPU load and a stall) ended at
    /// 7× its fault-free run's 0.15 %, its learning some three periods
    /// behind (a loops run of 2026-12-24). A run whose learning stopped at
    /// its faults would stay at least at period 8's 2.6 %, 17× that.
    pub fn recovery_bound(self, reference: f64) -> f64 {
        let times = match self {
            Rig::Model => 4.0,
            Rig::Box => 8.0,
        };
        (times * reference).max(0.002)
    }
}

fn output(path: &Path, source: std::io::Error) -> CampaignError {
    CampaignError::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// What the mix needs from the machine, there before the first run.
fn check_tools(mix: &[Kind]) -> Result<(), CampaignError> {
    if mix.contains(&Kind::CpuLoad) && Command::new("stress-ng").arg("--version").output().is_err() {
        return Err(CampaignError::Tool {
            what: "run stress-ng for the cpu-load faults".into(),
            why: "not found: install Debian's stress-ng package".into(),
        });
    }
    if mix.contains(&Kind::DiskFull) {
        // Tried, not guessed from the user: a container may refuse root.
        let probe = std::env::temp_dir().join(format!("balloon-campaign-probe-{}", std::process::id()));
        std::fs::create_dir_all(&probe).map_err(|e| output(&probe, e))?;
        let mounted = Tmpfs::mount(&probe);
        if let Ok(m) = mounted.as_ref() {
            m.unmount();
        }
        let _ = std::fs::remove_dir(&probe);
        mounted.map_err(|e| CampaignError::Tool {
            what: "mount a small tmpfs for the disk-full faults (as root)".into(),
            why: e.to_string(),
        })?;
    }
    Ok(())
}

/// A unique instance name per run: the campaign's pid and the run.
fn instance_of(run: u32) -> String {
    format!("balloon-campaign-{}-{run:06}", std::process::id())
}

fn one_run(campaign: &Campaign, plan: &FaultPlan, bound: Option<f64>) -> Result<RunReport, CampaignError> {
    let started = Instant::now();
    let dir = campaign.out.join(format!("run-{:06}", plan.run));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).map_err(|e| output(&dir, e))?;
    let disk_full = plan.faults.iter().any(|f| f.kind == Kind::DiskFull);
    let mount = disk_full.then(|| Tmpfs::mount(&dir)).transpose()?;
    let instance = instance_of(plan.run);
    let mut sets = sets(campaign.rig);
    sets.extend(campaign.sets.iter().cloned());
    let daq = match campaign.rig {
        Rig::Box => Some(DaqBox::start(
            &campaign.scene,
            &sets,
            &campaign.out.join(format!("box-{:06}", plan.run)),
        )?),
        Rig::Model => None,
    };
    if let Some(daq) = &daq {
        sets.push(format!("plant.modbus.address=\"{}\"", daq.address));
    }
    let restart = if plan.restart {
        "supervise.restart=on-failure"
    } else {
        "supervise.restart=never"
    };
    let scenario = Scenario::new(&campaign.scene)
        .out(&dir)
        .instance(&instance)
        .set(restart)
        .sets(sets.iter().map(String::as_str))
        .timeout(Duration::from_secs(60));
    let running = scenario.spawn()?;
    let t0 = await_daemons(&instance);
    let faults = inject(&running, daq.as_ref(), &dir, &instance, t0, &plan.faults);
    let exit_code = match running.wait() {
        Ok(run) => Some(run.exit_code),
        Err(super::HarnessError::Summary { exit_code, .. }) => Some(exit_code),
        Err(e) => return Err(e.into()),
    }
    .filter(|&c| c >= 0);
    let site = Site {
        dir: &dir,
        instance: &instance,
        daq: daq.as_ref(),
    };
    let mut report = judge(campaign, plan, &site, exit_code, &faults, bound);
    drop(daq);
    report.faults = faults;
    report.wall_seconds = started.elapsed().as_secs_f64();
    if let Some(mount) = &mount {
        // What a failed run left is kept; the tmpfs goes.
        if !report.ok || campaign.keep {
            let _ = copy_dir(&dir, &campaign.out.join(format!("run-{:06}-kept", plan.run)));
        }
        mount.unmount();
        let _ = std::fs::remove_dir(&dir);
    } else if report.ok && plan.run != 0 && !campaign.keep {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(report)
}

/// The wall-clock instant both daemons were seen running (at most 20 s).
fn await_daemons(instance: &str) -> Instant {
    let given_up = Instant::now() + Duration::from_secs(20);
    while Instant::now() < given_up
        && (pids("balloon-plant", instance).is_empty() || pids("balloon-controller", instance).is_empty())
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    Instant::now()
}

/// Inject each fault of the schedule on a thread of its own at its instant
/// (stalls may overlap loads and readers), and return them as injected,
/// once all are done.
fn inject(
    running: &Running,
    daq: Option<&DaqBox>,
    dir: &Path,
    instance: &str,
    t0: Instant,
    faults: &[Fault],
) -> Vec<Injected> {
    let supervisor = running.pid() as i32;
    std::thread::scope(|scope| {
        let handles: Vec<_> = faults
            .iter()
            .map(|fault| {
                scope.spawn(move || {
                    let at = t0 + Duration::from_millis(fault.at_ms);
                    std::thread::sleep(at.saturating_duration_since(Instant::now()));
                    let injected_ms = t0.elapsed().as_millis() as u64;
                    let outcome = act(fault, supervisor, daq, dir, instance);
                    Injected {
                        fault: fault.clone(),
                        injected_ms: outcome.is_ok().then_some(injected_ms),
                        outcome: outcome.unwrap_or_else(|why| why),
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("an injector thread does not panic"))
            .collect()
    })
}

/// Do `fault`; what happened, or why it could not be done.
fn act(fault: &Fault, supervisor: i32, daq: Option<&DaqBox>, dir: &Path, instance: &str) -> Result<String, String> {
    let daq = || daq.ok_or_else(|| "not injected: the run has no box".to_string());
    let daemon = |program: &str| {
        pids(program, instance)
            .first()
            .copied()
            .ok_or_else(|| format!("not injected: no {program} was running"))
    };
    let signal = |pid: i32, s: Signal| kill(Pid::from_raw(pid), s).map_err(|e| format!("not injected: {s}: {e}"));
    let ms = Duration::from_millis(fault.ms);
    match fault.kind {
        Kind::ControllerStall | Kind::PlantStall => {
            let program = if fault.kind == Kind::PlantStall {
                "balloon-plant"
            } else {
                "balloon-controller"
            };
            stop_for(daemon(program)?, fault.ms)?;
            Ok(format!("{program} stopped for {} ms", fault.ms))
        }
        Kind::ControllerKill => signal(daemon("balloon-controller")?, Signal::SIGKILL).map(|()| "killed".into()),
        Kind::PlantKill => signal(daemon("balloon-plant")?, Signal::SIGKILL).map(|()| "killed".into()),
        Kind::SupervisorKill => signal(supervisor, Signal::SIGKILL).map(|()| "killed".into()),
        Kind::CpuLoad => {
            let status = Command::new("stress-ng")
                .args(["--cpu", "0", "--timeout"])
                .arg(format!("{}s", fault.ms / 1000))
                .arg("--quiet")
                .status()
                .map_err(|e| format!("not injected: stress-ng: {e}"))?;
            Ok(format!("stress-ng --cpu 0 for {} s: {status}", fault.ms / 1000))
        }
        Kind::DiskFull => fill(dir),
        Kind::Readers => Ok(attach_readers(instance, fault.readers.unwrap_or(1), ms)),
        Kind::BoxStall => daq()?.stall(fault.ms),
        Kind::BoxKill => daq()?.kill(),
        Kind::BoxRestart => daq()?.restart(),
    }
}

/// SIGSTOP to `pid`, then SIGCONT after `ms`: a stall.
fn stop_for(pid: i32, ms: u64) -> Result<(), String> {
    let pid = Pid::from_raw(pid);
    kill(pid, Signal::SIGSTOP).map_err(|e| format!("not injected: SIGSTOP: {e}"))?;
    std::thread::sleep(Duration::from_millis(ms));
    let _ = kill(pid, Signal::SIGCONT);
    Ok(())
}

/// Fill the folder's file system: a file that grows until the next write
/// fails.
fn fill(dir: &Path) -> Result<String, String> {
    use std::io::Write;
    let path = dir.join("filler");
    let mut file = std::fs::File::create(&path).map_err(|e| format!("not injected: {e}"))?;
    let block = vec![0u8; 64 * 1024];
    let mut written = 0u64;
    while file.write_all(&block).is_ok() {
        written += block.len() as u64;
    }
    let _ = file.sync_all();
    Ok(format!("filled with {} KiB", written / 1024))
}

/// `count` readers attach to the loop's telemetry, each on a node of its
/// own, read for `hold`, and detach; past the 8 slots they must be refused.
fn attach_readers(instance: &str, count: u32, hold: Duration) -> String {
    use crate::ipc::telemetry::TelemetryReader;
    let name = crate::wire::ServiceNames::new(instance).telemetry;
    let mut attached = Vec::new();
    let mut refused = Vec::new();
    for i in 0..count {
        let node = match crate::ipc::observer_node(&format!("campaign-reader-{}-{i}", std::process::id())) {
            Ok(node) => node,
            Err(e) => {
                refused.push(format!("node: {e}"));
                continue;
            }
        };
        match TelemetryReader::open(&node, &name) {
            Ok(reader) => attached.push((node, reader)),
            Err(e) => refused.push(e.to_string()),
        }
    }
    let until = Instant::now() + hold;
    let mut messages = 0u64;
    while Instant::now() < until {
        for (_, reader) in &attached {
            while let Ok(Some(_)) = reader.try_recv() {
                messages += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let first_refusal = refused.first().map_or(String::new(), |r| format!(" ({r})"));
    format!(
        "{} attached, {} refused{first_refusal}, {messages} messages read",
        attached.len(),
        refused.len()
    )
}

/// A tmpfs over a run's folder, small enough to fill in a moment.
struct Tmpfs(PathBuf);

impl Tmpfs {
    const SIZE: &'static str = "size=48m";

    fn mount(dir: &Path) -> Result<Self, CampaignError> {
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", Self::SIZE, "tmpfs"])
            .arg(dir)
            .status();
        match status {
            Ok(s) if s.success() => Ok(Self(dir.to_path_buf())),
            other => Err(CampaignError::Tool {
                what: format!("mount a tmpfs on {}", dir.display()),
                why: format!("{other:?}"),
            }),
        }
    }

    fn unmount(&self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)?.flatten() {
        if entry.file_name() != "filler" && entry.path().is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name()))?;
        }
    }
    Ok(())
}

/// The exit code docs say `faults` must end in: `None` for a launch killed
/// by a signal.
fn expected_exit(plan: &FaultPlan, faults: &[Injected]) -> Option<i32> {
    let done = |kind: Kind| {
        faults
            .iter()
            .filter(|f| f.fault.kind == kind && f.injected_ms.is_some())
            .count()
    };
    if done(Kind::SupervisorKill) > 0 {
        None
    } else if done(Kind::PlantKill) + done(Kind::BoxKill) + done(Kind::BoxRestart) > 0 {
        // A box that went away is a lost connection: a device fault.
        Some(i32::from(crate::exit::LOOP))
    } else if done(Kind::DiskFull) > 0 {
        Some(i32::from(crate::exit::OUTPUT))
    } else if done(Kind::ControllerKill) > 0 && !plan.restart {
        // The plant finishes on the safe voltage; the launch says the
        // controller was lost.
        Some(i32::from(crate::exit::LOOP))
    } else {
        Some(i32::from(crate::exit::OK))
    }
}

/// Check every invariant against what the run left in `dir`.
/// Where a run ran: its folder, its instance, its box (the box rig).
struct Site<'a> {
    dir: &'a Path,
    instance: &'a str,
    daq: Option<&'a DaqBox>,
}

fn judge(
    campaign: &Campaign,
    plan: &FaultPlan,
    site: &Site,
    exit_code: Option<i32>,
    faults: &[Injected],
    bound: Option<f64>,
) -> RunReport {
    let Site { dir, instance, daq } = *site;
    let periods = campaign.rig.periods();
    let mut inv = Invariants::default();
    // The daemons of a killed supervisor end on their own (parent-death
    // signal): wait for that before reading their files.
    let gone = await_gone(instance);
    let summary: Option<Summary> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let expected = expected_exit(plan, faults);
    if exit_code != expected {
        inv.exit_code = Some(format!("exit {exit_code:?}, documented {expected:?}"));
    }
    if exit_code == Some(i32::from(crate::exit::DIVERGED)) || summary.as_ref().is_some_and(|s| s.diverged) {
        let error = summary.as_ref().and_then(|s| s.error.clone()).unwrap_or_default();
        inv.no_divergence = Some(format!("diverged: {error}"));
    }
    let ticks = summary.as_ref().map(|s| s.ticks);
    let trace = read_trace(&dir.join("trace.csv"), TICK);
    let rows = trace.as_ref().map_or(0, |t| t.rows.len() as u64);
    let mut rows_lost = 0;
    match (&trace, ticks) {
        (Err(why), _) => inv.trace = Some(why.clone()),
        (Ok(_), Some(ticks)) if rows != ticks + 1 => {
            rows_lost = (ticks + 1).saturating_sub(rows);
            inv.trace = Some(format!("{rows} rows for {ticks} ticks (and T = 0)"));
        }
        (Ok(_), None) if expected == Some(0) => {
            inv.trace = Some("no summary.json from a run that should have finished".into())
        }
        _ => {}
    }
    // Held to the scene as it ran (the campaign's overrides and the user's).
    if let (Ok(trace), Some(s)) = (&trace, &summary) {
        inv.voltage = check_voltage(
            trace,
            s.scene.control.v_max.unwrap_or(f64::INFINITY),
            s.scene.safety.safe_voltage,
        );
    }
    let delivered = |kind: Kind| faults.iter().any(|f| f.fault.kind == kind && f.injected_ms.is_some());
    // The plant ended the run itself, and closed its files.
    let plant_ended = summary.is_some() && !delivered(Kind::PlantKill) && !delivered(Kind::SupervisorKill);
    let mut mcap_messages = None;
    if let (Ok(trace), None) = (&trace, &inv.trace) {
        // A full disk stops the files where it stops them.
        let closed = plant_ended && !delivered(Kind::DiskFull);
        let (messages, verdict) = check_mcap(&dir.join("run.mcap"), trace, TICK, closed);
        mcap_messages = Some(messages);
        inv.trace = verdict.map(|why| format!("run.mcap: {why}"));
    }
    let mut box_after = None;
    if let (Some(daq), Some(s)) = (daq, &summary) {
        if plant_ended && daq.alive() {
            let safe = s.scene.safety.safe_voltage;
            inv.box_safe = match daq.applied(&s.scene) {
                Ok(v) => {
                    box_after = Some(v);
                    // The register is an f32.
                    let off = (v - safe).abs() > 1e-6 * safe.abs().max(1e-3);
                    off.then(|| format!("the box's DAC holds {v} after the run, the safe voltage is {safe}"))
                }
                Err(e) => Some(format!("cannot read the box's DAC: {e}")),
            };
        }
    }
    if let Some(s) = &summary {
        inv.ledger = match s.loop_stats.as_ref().and_then(|l| l.realtime.as_ref()) {
            Some(rt) => {
                // The ledger counts samples, one a row: T = 0's and one
                // per integrated tick.
                let sum = rt.on_time_commands + rt.late_commands + rt.missing_commands;
                (rt.ticks != s.ticks + 1 || sum != rt.ticks).then(|| {
                    format!(
                        "on time {} + late {} + missing {} = {sum}, samples {} ({} ticks and T = 0 expected)",
                        rt.on_time_commands, rt.late_commands, rt.missing_commands, rt.ticks, s.ticks
                    )
                })
            }
            None => Some("a summary without the realtime ledger".into()),
        };
    }
    let errors = summary
        .as_ref()
        .and_then(|s| s.period_max_error.clone())
        .unwrap_or_default();
    let amplitude = summary.as_ref().and_then(|s| s.amplitude).unwrap_or(f64::NAN);
    let end_error = (errors.len() == periods).then(|| errors[periods - 2].max(errors[periods - 1]) / amplitude);
    let controller_lost = !plan.restart && delivered(Kind::ControllerKill);
    let ran_out = plan.faults.iter().all(|f| !f.kind.ends_run());
    if let (Some(bound), true, false) = (bound, ran_out, controller_lost) {
        inv.recovery = match end_error {
            Some(e) if e <= bound => None,
            Some(e) => Some(format!(
                "error {:.4} % of A over periods {}–{periods}, bound {:.4} %",
                e * 100.0,
                periods - 1,
                bound * 100.0
            )),
            None => Some(format!("{} period errors, {periods} expected", errors.len())),
        };
    }
    // On the model whatever the rig (lockstep has no box): it checks the instance.
    let next_scene = match campaign.rig {
        Rig::Model => campaign.scene.clone(),
        Rig::Box => Rig::Model.scene().into(),
    };
    let (left, next_launch_ms) = nothing_left(&next_scene, instance, dir, gone);
    inv.nothing_left = left;
    let ok = inv.violated().is_empty();
    RunReport {
        run: plan.run,
        seed: campaign.seed,
        rig: campaign.rig,
        restart: plan.restart,
        faults: Vec::new(),
        exit_code,
        expected_exit_code: expected,
        ticks,
        rows,
        rows_lost,
        mcap_messages,
        end_error,
        lambda1_max: summary.as_ref().and_then(|s| s.lambda1_max),
        voltage_max: summary.as_ref().and_then(|s| s.voltage_max),
        restarts: summary.as_ref().and_then(|s| s.daemons.as_ref()).map(|d| d.restarts),
        box_voltage_after: box_after,
        next_launch_ms,
        wall_seconds: 0.0,
        invariants: inv,
        ok,
    }
}

/// Wait until no process of `instance` is left, at most 8 s (the wind-down
/// of the campaign's `ipc.timeout = 2` and the supervisor's graces) and
/// [`STOP_MARGIN`]; whether they went (those left are killed).
fn await_gone(instance: &str) -> Result<(), Vec<String>> {
    let given_up = Instant::now() + Duration::from_secs(8) + STOP_MARGIN;
    loop {
        let left = processes_of(instance);
        if left.is_empty() {
            return Ok(());
        }
        if Instant::now() > given_up {
            for program in ["balloon-plant", "balloon-controller"] {
                super::signal_all(program, instance, Signal::SIGKILL);
            }
            return Err(left);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Nothing of `instance` left, and a short launch on it starts and ends at
/// once (its time, ms).
fn nothing_left(scene: &Path, instance: &str, dir: &Path, gone: Result<(), Vec<String>>) -> (Verdict, Option<u64>) {
    if let Err(left) = gone {
        return (Some(format!("processes left: {left:?}")), None);
    }
    match crate::ipc::leftovers(instance) {
        Ok(left) if !left.is_empty() => return (Some(format!("iceoryx2 resources left: {left:?}")), None),
        Err(e) => return (Some(format!("cannot list iceoryx2 resources: {e}")), None),
        Ok(_) => {}
    }
    let started = Instant::now();
    let next = Scenario::new(scene)
        .out(dir.with_extension("next"))
        .instance(instance)
        .args(["--mode", "lockstep"])
        .sets(["run.duration=50", "metrics.steady_periods=[1, 1]"])
        .timeout(Duration::from_secs(30))
        .launch();
    let ms = started.elapsed().as_millis() as u64;
    let _ = std::fs::remove_dir_all(dir.with_extension("next"));
    match next {
        Ok(run) if run.exit_code == 0 => (None, Some(ms)),
        Ok(run) => (
            Some(format!("the next launch exited {}: {}", run.exit_code, run.stderr)),
            Some(ms),
        ),
        Err(e) => (Some(format!("the next launch failed: {e}")), Some(ms)),
    }
}

/// The campaign's table: runs, faults by kind, survivals, violations by
/// invariant, rows lost.
pub fn table(campaign: &Campaign, reports: &[RunReport]) -> String {
    let mut t = String::new();
    let mix: Vec<_> = campaign.mix.iter().map(|k| k.name()).collect();
    let _ = writeln!(
        t,
        "seed {}, the {} rig, {} runs, faults: {}\n",
        campaign.seed,
        campaign.rig.name(),
        reports.len(),
        mix.join(", ")
    );
    let _ = writeln!(t, "| fault | scheduled | injected | runs with it | runs ok |");
    let _ = writeln!(t, "|---|---|---|---|---|");
    for kind in &campaign.mix {
        let with: Vec<&RunReport> = reports
            .iter()
            .filter(|r| r.faults.iter().any(|f| f.fault.kind == *kind))
            .collect();
        let all = |r: &&RunReport| r.faults.iter().filter(|f| f.fault.kind == *kind).count();
        let done = |r: &&RunReport| {
            r.faults
                .iter()
                .filter(|f| f.fault.kind == *kind && f.injected_ms.is_some())
                .count()
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} |",
            kind.name(),
            with.iter().map(all).sum::<usize>(),
            with.iter().map(done).sum::<usize>(),
            with.len(),
            with.iter().filter(|r| r.ok).count()
        );
    }
    let survived = reports.iter().filter(|r| r.exit_code == Some(0) && r.ok).count();
    let ok = reports.iter().filter(|r| r.ok).count();
    let _ = writeln!(
        t,
        "\nruns: {}, all invariants held: {ok}, ran to the end with exit 0: {survived}",
        reports.len()
    );
    let _ = writeln!(t, "\n| invariant | violations | runs |");
    let _ = writeln!(t, "|---|---|---|");
    let names = Invariants::default().all().map(|(n, _)| n);
    for name in names {
        let bad: Vec<String> = reports
            .iter()
            .filter(|r| r.invariants.violated().iter().any(|(n, _)| *n == name))
            .map(|r| r.run.to_string())
            .collect();
        let _ = writeln!(t, "| {name} | {} | {} |", bad.len(), bad.join(" "));
    }
    let lost: u64 = reports.iter().map(|r| r.rows_lost).sum();
    let _ = writeln!(t, "\nrows lost (integrated ticks without their row): {lost}");
    for r in reports.iter().filter(|r| !r.ok) {
        for (name, why) in r.invariants.violated() {
            let _ = writeln!(t, "- run {} (seed {}): {name}: {why}", r.run, r.seed);
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_schedule_and_another_seed_another() {
        let a: Vec<String> = (0..50)
            .map(|k| format!("{:?}", plan(7, k, &Kind::ALL, Rig::Model)))
            .collect();
        let b: Vec<String> = (0..50)
            .map(|k| format!("{:?}", plan(7, k, &Kind::ALL, Rig::Model)))
            .collect();
        let c: Vec<String> = (0..50)
            .map(|k| format!("{:?}", plan(8, k, &Kind::ALL, Rig::Model)))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn schedules_keep_their_frame() {
        for rig in [Rig::Model, Rig::Box] {
            schedules_keep_the_frame_of(rig);
        }
    }

    fn schedules_keep_the_frame_of(rig: Rig) {
        let Frame { first, last, quiet } = rig.frame();
        let kinds = rig.kinds();
        let mut seen = std::collections::BTreeSet::new();
        for k in 1..2000 {
            let p = plan(1, k, &kinds, rig);
            let ending: Vec<_> = p.faults.iter().filter(|f| f.kind.ends_run()).collect();
            assert!(ending.len() <= 1, "{p:?}");
            if let Some(last) = ending.first() {
                assert_eq!(p.faults.last().map(|f| f.kind), Some(last.kind), "{p:?}");
            }
            for f in &p.faults {
                seen.insert(f.kind);
                if !f.kind.ends_run() {
                    assert!((first.min(quiet - 200)..=last).contains(&f.at_ms), "{f:?}");
                    assert!(f.at_ms + f.ms <= quiet, "{f:?}");
                }
                if matches!(f.kind, Kind::ControllerStall | Kind::PlantStall | Kind::BoxStall) {
                    assert!((1..=200).contains(&f.ms), "{f:?}");
                }
            }
            assert!(p.faults.iter().filter(|f| f.kind == Kind::ControllerKill).count() <= MAX_KILLS);
        }
        assert_eq!(seen.len(), kinds.len(), "every kind is drawn on the {} rig", rig.name());
        assert!(plan(1, 0, &kinds, rig).faults.is_empty());
    }

    #[test]
    fn a_mix_is_read_by_name() {
        assert_eq!(Kind::parse_mix("all", Rig::Model).unwrap(), Kind::ALL.to_vec());
        assert_eq!(
            Kind::parse_mix("all", Rig::Box).unwrap().len(),
            Kind::ALL.len() + Kind::BOX.len()
        );
        assert_eq!(
            Kind::parse_mix("plant-stall, readers", Rig::Model).unwrap(),
            vec![Kind::PlantStall, Kind::Readers]
        );
        let e = Kind::parse_mix("plant-stal", Rig::Model).unwrap_err();
        assert!(e.contains("`plant-stal`") && e.contains("plant-stall"), "{e}");
        let e = Kind::parse_mix("box-kill", Rig::Model).unwrap_err();
        assert!(e.contains("need --rig box"), "{e}");
        assert_eq!(Kind::parse_mix("box-kill", Rig::Box).unwrap(), vec![Kind::BoxKill]);
    }

    #[test]
    fn a_trace_with_a_torn_row_a_nan_or_a_row_twice_is_refused() {
        let dir = std::env::temp_dir().join(format!("campaign-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trace.csv");
        let header = "t,voltage,safe\n";
        let check = |body: &str| {
            std::fs::write(&path, format!("{header}{body}")).unwrap();
            read_trace(&path, 0.05).map(|t| t.rows.len())
        };
        assert_eq!(check("0,0.1,0\n0.05,0.1,0\n0.1,0.05,1\n"), Ok(3));
        assert!(check("0,0.1,0\n0.05,0.1").unwrap_err().contains("torn"));
        assert!(check("0,0.1,0\n0.05,NaN,0\n").unwrap_err().contains("finite"));
        assert!(check("0,0.1,0\n0.05,0.1,0\n0.05,0.1,0\n")
            .unwrap_err()
            .contains("twice"));
        assert!(check("0,0.1,0\n0.1,0.1,0\n").unwrap_err().contains("lost"));
        std::fs::write(&path, format!("{header}0,0.1,0\n0.05,0.5,0\n")).unwrap();
        let t = read_trace(&path, 0.05).unwrap();
        assert!(check_voltage(&t, 0.4, 0.05).unwrap().contains("outside"));
        std::fs::write(&path, format!("{header}0,0.1,0\n0.05,0.1,1\n")).unwrap();
        let t = read_trace(&path, 0.05).unwrap();
        assert!(check_voltage(&t, 0.4, 0.05).unwrap().contains("flagged safe"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
