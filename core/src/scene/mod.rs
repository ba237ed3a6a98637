//! Scenes: what to simulate, read from TOML with every key checked.
//!
//! A scene is parsed with serde (unknown keys rejected), then `--set key=value`
//! overrides are applied to the parsed table, then every value is checked
//! against its range ([`validate`]). `config/README.md` documents each key.

mod assemble;
mod error;
mod overrides;
mod validate;

pub use assemble::{dispatch, SceneVisitor};
pub use error::SceneError;
pub use validate::{MAX_ANALYSIS_PERIODS, MAX_TICKS, MIN_ANALYSIS_PERIODS};

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// The whole scene. Every section has defaults: the paper's parameters, G = 5.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    pub material: Material,
    pub geometry: Geometry,
    pub passive: Passive,
    pub load: Load,
    pub initial: Initial,
    pub run: Run,
    pub control: Control,
    pub metrics: Metrics,
    pub realtime: Realtime,
    pub ipc: Ipc,
    pub safety: Safety,
    pub supervise: Supervise,
    pub output: Output,
    pub units: Units,
    pub plant: Plant,
    pub analysis: Analysis,
}

/// The membrane's hyperelastic law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    Gent,
    NeoHookean,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    pub law: Law,
    /// Gent chain-extensibility limit `Jlim` (ignored by neo-Hookean).
    pub jlim: f64,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            law: Law::Gent,
            jlim: 120.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Geometry {
    /// `a = R1/H1`, the membrane's radius over its thickness.
    pub r1_over_h1: f64,
}

impl Default for Geometry {
    fn default() -> Self {
        Self { r1_over_h1: 10.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Passive {
    /// Whether the balloon wears a passive layer at all.
    pub enabled: bool,
    /// `G = R2/R1`; 1 means a layer of zero thickness (no effect).
    pub g: f64,
    /// `M = μ2/μ1`.
    pub m: f64,
    /// `ρ2/ρ1`; 0 neglects the layer's inertia.
    pub density_ratio: f64,
}

impl Default for Passive {
    fn default() -> Self {
        Self {
            enabled: true,
            g: 5.0,
            m: 0.11,
            density_ratio: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Load {
    /// Dimensionless pressure `(p − pa)·R1/(μ1·H1)`.
    pub pressure: f64,
    /// Dimensionless DC voltage `Φdc·sqrt(ε/μ1)/H1`.
    pub v_dc: f64,
    /// Dimensionless AC amplitude.
    pub v_ac: f64,
    /// Dimensionless excitation frequency `Ω`; its period `2π/Ω` is also the
    /// stroboscopic (Poincaré) period.
    pub omega: f64,
}

impl Default for Load {
    fn default() -> Self {
        Self {
            pressure: 2.5,
            v_dc: 0.1,
            v_ac: 0.05,
            omega: 2.0 * PI / 50.0,
        }
    }
}

impl Load {
    /// The excitation period `2π/Ω`.
    pub fn period(&self) -> f64 {
        2.0 * PI / self.omega
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Initial {
    /// Starting stretch; absent means rest at λ_eq.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda1: Option<f64>,
    /// Starting rate dλ1/dT.
    pub lambda1_dot: f64,
}

/// Which control law closes the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControlKind {
    /// Open loop: the excitation alone.
    None,
    Pd,
    IlcPd,
}

/// Where the controller's λ1' comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DerivativeSource {
    /// The plant's λ1' (the paper's assumption).
    Measured,
    /// Estimated from the λ1 samples alone, as a stretch sensor gives them.
    Estimated,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Control {
    pub kind: ControlKind,
    pub kp: f64,
    pub kd: f64,
    /// A in `λ1d = λ_eq + A·sin(ΩT)`.
    pub amplitude: f64,
    /// Time learning switches on (ILC-PD).
    pub ilc_start: f64,
    /// Time constant of the learning ramp (ILC-PD).
    pub ilc_ramp: f64,
    /// Upper voltage limit; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v_max: Option<f64>,
    pub derivative: DerivativeSource,
    /// ILC-PD's learning gain γ: the memory learns `Φ_ILC + γ·Φ_PD` each period.
    pub learning_gain: f64,
    /// ILC-PD's robustness filter Q: cut-off of a zero-phase low-pass over the
    /// period memory, in harmonics of Ω; absent: no filter.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_filter: Option<f64>,
    /// Cut-off of a first-order low-pass on the estimated λ1', in harmonics
    /// of Ω; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate_filter: Option<f64>,
}

impl Default for Control {
    fn default() -> Self {
        Self {
            kind: ControlKind::None,
            kp: 0.0,
            kd: 0.0,
            amplitude: 0.05,
            ilc_start: 100.0,
            ilc_ramp: 50.0,
            v_max: None,
            derivative: DerivativeSource::Measured,
            learning_gain: 1.0,
            q_filter: None,
            rate_filter: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Metrics {
    /// First and last period (1-based, inclusive) of the steady-state window;
    /// absent: [10, 20] for pd, [15, 20] for ilc-pd.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady_periods: Option<[u32; 2]>,
}

impl Scene {
    /// The steady-state window in periods, defaulted by controller kind.
    pub fn steady_periods(&self) -> [u32; 2] {
        self.metrics.steady_periods.unwrap_or(match self.control.kind {
            ControlKind::IlcPd => [15, 20],
            _ => [10, 20],
        })
    }

    /// Whole excitation periods in the run.
    pub fn whole_periods(&self) -> usize {
        (self.run.duration / self.load.period() * (1.0 + 1e-12)).floor() as usize
    }

    /// Ticks per excitation period, when that is a whole number (to 1e-9).
    pub fn ticks_per_period(&self) -> Option<usize> {
        let n = self.load.period() / self.run.tick;
        ((n - n.round()).abs() < 1e-9 * n && n.round() >= 1.0).then(|| n.round() as usize)
    }
}

/// How the two-process loop paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LoopMode {
    /// Tick k is integrated only once the command answering sample k is in:
    /// as fast as the machine allows, deterministic.
    Lockstep,
    /// Ticks follow the wall clock; late commands are held over.
    Realtime,
}

/// How a daemon waits for its peer's message or its next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitStrategy {
    /// Sleep in the kernel until woken: no CPU, slow to wake (tens of µs).
    Block,
    /// Poll without pause: a full core, the fastest answer.
    Spin,
    /// Poll briefly, then block: fast when the peer answers at once.
    Hybrid,
    /// Sleep until shortly before the message or tick is due, then poll: the
    /// controller learns when samples come (one tick apart) and is polling
    /// when the next one lands; the margin follows the measured oversleep.
    Paced,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Realtime {
    /// Wall-clock seconds per tick = `run.tick · t0 · time_scale`.
    pub time_scale: f64,
    /// How the daemons wait (in both modes).
    pub wait: WaitStrategy,
    /// Fraction of a tick the plant waits for the answer to its sample
    /// before it holds the previous command (realtime mode).
    pub deadline: f64,
}

impl Default for Realtime {
    fn default() -> Self {
        Self {
            time_scale: 100.0,
            wait: WaitStrategy::Hybrid,
            deadline: 0.5,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ipc {
    /// Seconds a daemon waits for its peer (to connect, or to answer in
    /// lockstep) before it gives up.
    pub timeout: f64,
}

impl Default for Ipc {
    fn default() -> Self {
        Self { timeout: 5.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// Seconds of the balloon's time (`T·t0`; the wall clock on a rig, at
    /// `time_scale = 1`) without a fresh command after which the plant
    /// applies the safe voltage (it holds the last command until then).
    /// Counted in ticks, `ceil(command_timeout / (tick·t0))`, so lockstep
    /// runs stay deterministic.
    pub command_timeout: f64,
    /// The voltage applied when the controller is silent, or at a stop.
    pub safe_voltage: f64,
    /// Seconds the controller waits for a fresh sample before it publishes
    /// the safe voltage and freezes learning.
    pub sample_timeout: f64,
    /// Seconds a lockstep plant waits for each answer before it counts the
    /// command as missing and goes on.
    pub lockstep_wait: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Self {
            command_timeout: 0.01,
            safe_voltage: 0.0,
            sample_timeout: 0.5,
            lockstep_wait: 0.2,
        }
    }
}

/// What the supervisor does when a daemon dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    Never,
    /// Restart a controller that exited with an error or was killed.
    OnFailure,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervise {
    pub restart: RestartPolicy,
    /// Seconds before the first restart; doubled for each further one.
    pub backoff: f64,
    /// Restarts allowed over the run.
    pub max_restarts: u32,
}

impl Default for Supervise {
    fn default() -> Self {
        Self {
            restart: RestartPolicy::OnFailure,
            backoff: 0.2,
            max_restarts: 3,
        }
    }
}

/// The integrator stepping each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorKind {
    Rk4,
    Dopri5,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// How the two-process loop paces itself (`balloon launch`).
    pub mode: LoopMode,
    /// Simulated span in dimensionless time.
    pub duration: f64,
    /// The loop's tick (sampling and control period), dimensionless.
    pub tick: f64,
    /// RK4 steps per tick.
    pub substeps: u32,
    pub integrator: IntegratorKind,
    /// Relative tolerance of the adaptive integrator.
    pub rtol: f64,
    /// Absolute tolerance of the adaptive integrator.
    pub atol: f64,
}

impl Default for Run {
    fn default() -> Self {
        Self {
            mode: LoopMode::Lockstep,
            duration: 1000.0,
            tick: 0.01,
            substeps: 1,
            integrator: IntegratorKind::Rk4,
            rtol: 1e-9,
            atol: 1e-12,
        }
    }
}

impl Run {
    /// Number of whole ticks in the run.
    pub fn ticks(&self) -> u64 {
        (self.duration / self.tick * (1.0 + 1e-12)).floor() as u64
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write every Nth tick to `trace.csv` (the last tick always).
    pub decimate: u64,
}

impl Default for Output {
    fn default() -> Self {
        Self { decimate: 1 }
    }
}

/// Physical units: used only at the edges (real time, hardware), never by the core.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Units {
    /// Permittivity ε of the DE, F/m.
    pub permittivity: f64,
    /// Shear modulus μ1 of the DE, Pa.
    pub shear_modulus: f64,
    /// Density ρ1 of the DE, kg/m³.
    pub density: f64,
    /// Radius R1 of the undeformed membrane, m.
    pub r1: f64,
    /// Thickness H1, m; absent means `r1 / geometry.r1_over_h1`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub h1: Option<f64>,
}

impl Default for Units {
    fn default() -> Self {
        Self {
            permittivity: 3.98e-11,
            shear_modulus: 65e3,
            density: 960.0,
            r1: 0.01,
            h1: None,
        }
    }
}

impl Scene {
    /// Read a scene file and apply `--set` overrides; every value is checked.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml(&text, &path.display().to_string(), overrides)
    }

    /// Parse scene text (named `origin` in errors) and apply overrides.
    pub fn from_toml(text: &str, origin: &str, overrides: &[String]) -> Result<Self, SceneError> {
        let scene = overrides::parse_file(text, origin)?;
        let scene = overrides::apply(scene, text, overrides)?;
        validate::validate(&scene)?;
        Ok(scene)
    }

    /// Check every value against its range (done by every constructor; call
    /// again after changing fields in code).
    pub fn validate(&self) -> Result<(), SceneError> {
        validate::validate(self)
    }

    /// The built-in default scene with overrides applied.
    pub fn builtin(overrides: &[String]) -> Result<Self, SceneError> {
        Self::from_toml("", "built-in scene", overrides)
    }

    /// The membrane thickness H1 in metres.
    pub fn h1(&self) -> f64 {
        self.units.h1.unwrap_or(self.units.r1 / self.geometry.r1_over_h1)
    }

    /// Seconds per unit of dimensionless time, `t0 = R1·sqrt(ρ1/μ1)`.
    pub fn time_unit_seconds(&self) -> f64 {
        self.units.r1 * (self.units.density / self.units.shear_modulus).sqrt()
    }

    /// `safety.command_timeout` in ticks (at least one).
    pub fn command_timeout_ticks(&self) -> u64 {
        let tick_seconds = self.run.tick * self.time_unit_seconds();
        ((self.safety.command_timeout / tick_seconds) * (1.0 - 1e-12))
            .ceil()
            .max(1.0) as u64
    }

    /// Wall-clock period of a realtime tick, seconds.
    pub fn realtime_period_seconds(&self) -> f64 {
        self.run.tick * self.time_unit_seconds() * self.realtime.time_scale
    }

    /// Volts per unit of dimensionless voltage, `Φ0 = H1·sqrt(μ1/ε)`.
    pub fn voltage_unit_volts(&self) -> f64 {
        self.h1() * (self.units.shear_modulus / self.units.permittivity).sqrt()
    }
}

/// What the plant daemon drives: the model, the model seen through a
/// realistic rig, or a recorded run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriverKind {
    /// The balloon model, integrated tick by tick (its former name, `sim`, is
    /// still read).
    #[serde(alias = "sim")]
    Model,
    /// The model behind a sensor and an amplifier with the imperfections below.
    MockRig,
    /// The `lambda1`, `lambda1_dot` columns of a recorded `trace.csv`.
    Replay,
}

impl DriverKind {
    /// The name a scene gives it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Model => "model",
            Self::MockRig => "mock-rig",
            Self::Replay => "replay",
        }
    }
}

/// The plant daemon's driver (`balloon-plant`; `balloon simulate` always runs the model).
/// The imperfections are `mock-rig`'s; each is off by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Plant {
    pub driver: DriverKind,
    /// Standard deviation of the stretch sensor's Gaussian noise (stretch).
    pub noise: f64,
    /// The stretch sensor's resolution: readings are whole multiples of it (0: none).
    pub quantisation: f64,
    /// Ticks between the stretch a sensor sees and the reading it delivers.
    pub delay_ticks: f64,
    /// Probability that a reading is dropped (the last good one is sent again, flagged).
    pub dropout: f64,
    /// The amplifier's largest output, kV; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saturation_kv: Option<f64>,
    /// The amplifier's slew-rate limit, kV/s; absent: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slew_kv_per_s: Option<f64>,
    /// Seed of the rig's noise and dropouts: the same seed, the same run.
    pub seed: u64,
    /// The recorded `trace.csv` that `replay` plays.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<std::path::PathBuf>,
}

impl Default for Plant {
    fn default() -> Self {
        Self {
            driver: DriverKind::Model,
            noise: 0.0,
            quantisation: 0.0,
            delay_ticks: 0.0,
            dropout: 0.0,
            saturation_kv: None,
            slew_kv_per_s: None,
            seed: 1,
            replay: None,
        }
    }
}

/// The open-loop dynamics analysis (`balloon analyze`, `balloon bifurcation`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Analysis {
    /// Time run before anything is measured, t0 (whole excitation periods).
    pub transient: f64,
    /// Time over which the exponent, K and the section are measured, t0
    /// (whole excitation periods).
    pub duration: f64,
    /// States sampled per excitation period: the tangent is renormalised
    /// and λ1 checked for compression at each.
    pub samples_per_period: u32,
    /// Periods `balloon bifurcation` measures each value over, after the
    /// transient: its Poincaré points, exponent, K and class.
    pub section: u64,
    /// The integrator; `dopri5` at `run.rtol`, `run.atol` by default, `rk4`
    /// with steps no longer than `run.tick / run.substeps`.
    pub integrator: IntegratorKind,
    /// Seed of the 0-1 test's random frequencies.
    pub seed: u64,
}

impl Default for Analysis {
    fn default() -> Self {
        Self {
            transient: 10_000.0,
            duration: 100_000.0,
            samples_per_period: 50,
            section: 500,
            integrator: IntegratorKind::Dopri5,
            seed: 1,
        }
    }
}

impl Scene {
    /// Whole excitation periods in `analysis.transient` and `analysis.duration`.
    pub fn analysis_periods(&self) -> (u64, u64) {
        // `as` saturates: a huge or negative span gives u64::MAX or 0, which validation refuses.
        let whole = |t: f64| (t / self.load.period() * (1.0 + 1e-12)).floor() as u64;
        (whole(self.analysis.transient), whole(self.analysis.duration))
    }
}
