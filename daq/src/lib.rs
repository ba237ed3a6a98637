//! A DAQ box in software: the registers of a scene's `[plant.modbus]` on a
//! Modbus TCP server (tokio-modbus's), with the scene's balloon behind them
//! integrated on the wall clock. It is what `plant.driver = "modbus"` talks
//! to when there is no hardware: a lab rehearses its scene against it, and
//! tests/loops/modbus.rs runs the driver through it.
//!
//! The box answers as a LabJack or an ADAM module does: the sensor register
//! holds λ1 mapped back through `sensor.scale` and `sensor.offset` (and the
//! rate register λ1' in 1/s, where the scene has one); the amplifier
//! register holds the DAC's setpoint, and the balloon feels
//! `amplifier.volts(setpoint)`. Any other address is an exception
//! (illegal data address), as on a device. The balloon runs in the box's own
//! thread — its firmware — which advances it to the present on every request
//! and every 5 ms between them, in steps of at most an eighth of a tick,
//! under the setpoint held since the last write; the wall clock is slowed by
//! `realtime.time_scale` as the loop is. Before the plant takes over, the DAC
//! holds the DC voltage, so the balloon rests at λ_eq, as a rig is readied
//! before a run.
//!
//! `--slow-every N --slow-ms MS` answers every N-th reading MS late, with
//! the stretch of when it is answered: a busy box. `--truth FILE` records
//! what the balloon did ([`balloon_core::output::daq_truth`]). SIGTERM or
//! SIGINT stops the box with that record flushed.
//!
//! With `plant.modbus.transport = "rtu"` the box serves a pseudo-terminal
//! instead, at the pace of the scene's serial line (`rtu.rs`).

mod rtu;

use balloon_core::integrate::Integrator;
use balloon_core::ipc::probe::monotonic_ns;
use balloon_core::job;
use balloon_core::model::{Dynamics, Held, State};
use balloon_core::output::daq_truth::TruthLog;
use balloon_core::scene::{dispatch, PlantDriver, Scene, SceneVisitor};
use balloon_core::scene::{Input, Modbus, RegisterFormat, RegisterKind};
use balloon_core::tick;
use balloon_core::units::Scales;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use tokio::sync::oneshot;
use tokio_modbus::prelude::{ExceptionCode, Request, Response};

/// How the box is served.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Where to listen; the scene's `plant.modbus.address` if `None`.
    pub listen: Option<String>,
    /// A file written with the address once the box listens.
    pub ready: Option<PathBuf>,
    /// Every n-th reading is answered late (0: none).
    pub slow_every: u64,
    /// How late.
    pub slow_by: Duration,
    /// Where to record the balloon's truth ([`TruthLog`]), if anywhere.
    pub truth: Option<PathBuf>,
    /// How many parts per million the box's clock counter
    /// (`plant.modbus.clock`) runs fast: a crystal's error.
    pub clock_ppm: f64,
    /// RTU: the symlink to the slave of the pseudo-terminal served.
    pub pty: Option<PathBuf>,
}

/// Why the box could not be served.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error(
        "plant.driver: the emulator serves the registers of plant.driver = \"modbus\", the scene has another driver"
    )]
    NotModbus,
    #[error("{0}")]
    Start(String),
    #[error("--listen {address}: {error}")]
    Listen { address: String, error: std::io::Error },
    #[error("--ready {path}: {error}")]
    Ready { path: PathBuf, error: std::io::Error },
    #[error("--truth {path}: {error}")]
    Truth { path: PathBuf, error: std::io::Error },
    #[error("--pty: plant.modbus.transport = \"rtu\" is served on a pseudo-terminal: give --pty LINK")]
    NoPty,
    #[error(
        "--pty: the box serves a pseudo-terminal for plant.modbus.transport = \"rtu\" only, the scene's is \"tcp\""
    )]
    PtyForTcp,
    #[error("--pty {path}: {error}")]
    Pty { path: PathBuf, error: std::io::Error },
}

/// Serve the box of `scene` until the process is stopped (SIGTERM or
/// SIGINT: the truth record is flushed first).
pub fn serve(scene: &Scene, options: &Options) -> Result<(), EmulatorError> {
    let PlantDriver::Modbus(cfg) = scene.plant_driver() else {
        return Err(EmulatorError::NotModbus);
    };
    let cfg = (**cfg).clone();
    let (line, unit) = (cfg.line(), cfg.unit);
    if line.is_none() && options.pty.is_some() {
        return Err(EmulatorError::PtyForTcp);
    }
    let address = options.listen.clone().unwrap_or_else(|| cfg.address.clone());
    let x0 = job::start(scene).map_err(|e| EmulatorError::Start(e.to_string()))?.x0;
    let truth = match &options.truth {
        Some(path) => Some(TruthLog::create(path).map_err(|error| EmulatorError::Truth {
            path: path.clone(),
            error,
        })?),
        None => None,
    };
    let (requests, inbox) = mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let firmware = Firmware {
        truth,
        cfg,
        scales: Scales::of(scene),
        tick: scene.run.tick,
        wall_per_unit: scene.realtime_period_seconds() / scene.run.tick,
        x0,
        dc_volts: Scales::of(scene).to_volts(scene.load.v_dc),
        inbox,
        started_ns: monotonic_ns(),
        clock_ppm: options.clock_ppm,
        stop: Arc::clone(&stop),
    };
    let scene = scene.clone();
    let firmware = std::thread::Builder::new()
        .name("daq-firmware".into())
        .spawn(move || dispatch(&scene, firmware))
        .map_err(|e| EmulatorError::Start(e.to_string()))?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| EmulatorError::Start(e.to_string()))?;
    let served = match line {
        Some(line) => {
            // The line blocks its thread on the pseudo-terminal: it is served
            // on one of its own, and this one waits for the stop.
            let (done, served) = oneshot::channel();
            let (options, service) = (options.clone(), rtu::service(requests, options));
            std::thread::Builder::new()
                .name("daq-rtu".into())
                .spawn(move || {
                    let served = tokio::runtime::Builder::new_current_thread()
                        .enable_all()
                        .build()
                        .map_err(|e| EmulatorError::Start(e.to_string()))
                        .and_then(|runtime| rtu::serve(&runtime, &line, unit, &options, service));
                    let _ = done.send(served);
                })
                .map_err(|e| EmulatorError::Start(e.to_string()))?;
            runtime.block_on(async {
                tokio::select! {
                    served = served => served.unwrap_or(Ok(())),
                    () = stopped() => Ok(()),
                }
            })
        }
        None => runtime.block_on(async {
            tokio::select! {
                served = listen(address, options.clone(), requests) => served,
                () = stopped() => Ok(()),
            }
        }),
    };
    // The firmware finishes its record and ends.
    stop.store(true, Ordering::Relaxed);
    let recorded = firmware.join().unwrap_or(Ok(()));
    served?;
    recorded.map_err(|error| EmulatorError::Truth {
        path: options.truth.clone().unwrap_or_default(),
        error,
    })
}

/// SIGTERM or SIGINT.
async fn stopped() {
    use tokio::signal::unix::{signal, SignalKind};
    match (signal(SignalKind::terminate()), signal(SignalKind::interrupt())) {
        (Ok(mut term), Ok(mut int)) => {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
        }
        // No handler: the default action (the process ends) stands.
        _ => std::future::pending().await,
    }
}

async fn listen(address: String, options: Options, requests: mpsc::Sender<Op>) -> Result<(), EmulatorError> {
    use tokio_modbus::server::tcp::{accept_tcp_connection, Server};
    let listener = tokio::net::TcpListener::bind(&address)
        .await
        .map_err(|error| EmulatorError::Listen {
            address: address.clone(),
            error,
        })?;
    let bound = listener.local_addr().map_err(|error| EmulatorError::Listen {
        address: address.clone(),
        error,
    })?;
    if let Some(path) = &options.ready {
        std::fs::write(path, format!("{bound}\n")).map_err(|error| EmulatorError::Ready {
            path: path.clone(),
            error,
        })?;
    }
    tracing::info!("DAQ box on {bound}");
    let readings = Arc::new(AtomicU64::new(0));
    let new_service = move |_: SocketAddr| {
        Ok(Some(Service {
            requests: requests.clone(),
            slow_every: options.slow_every,
            slow_by: options.slow_by,
            readings: readings.clone(),
        }))
    };
    let on_connected = |stream, peer| {
        let service = accept_tcp_connection(stream, peer, &new_service);
        async move { service }
    };
    Server::new(listener)
        .serve(&on_connected, |e| tracing::debug!("a client's connection ended: {e}"))
        .await
        .map_err(|error| EmulatorError::Listen { address, error })
}

/// One request, as the firmware sees it: a write (address, words) and then
/// a read (table, address, count), either optional.
struct Op {
    write: Option<(u16, Vec<u16>)>,
    read: Option<(RegisterKind, u16, u16)>,
    reply: oneshot::Sender<Result<Vec<u16>, ExceptionCode>>,
}

/// A connection's view of the box: it turns requests into [`Op`]s.
struct Service {
    requests: mpsc::Sender<Op>,
    slow_every: u64,
    slow_by: Duration,
    /// Readings answered so far, over all connections (for `slow_every`).
    readings: Arc<AtomicU64>,
}

/// The answer a request takes, once the firmware has the words.
enum Answer {
    Holding,
    Input,
    ReadWrite,
    WroteMany(u16, u16),
    WroteOne(u16, u16),
}

impl Answer {
    fn with(self, words: Vec<u16>) -> Response {
        match self {
            Self::Holding => Response::ReadHoldingRegisters(words),
            Self::Input => Response::ReadInputRegisters(words),
            Self::ReadWrite => Response::ReadWriteMultipleRegisters(words),
            Self::WroteMany(address, count) => Response::WriteMultipleRegisters(address, count),
            Self::WroteOne(address, word) => Response::WriteSingleRegister(address, word),
        }
    }
}

type Answered = Result<Response, ExceptionCode>;

impl tokio_modbus::server::Service for Service {
    type Request = Request<'static>;
    type Response = Response;
    type Exception = ExceptionCode;
    type Future = Pin<Box<dyn Future<Output = Answered> + Send>>;

    fn call(&self, req: Self::Request) -> Self::Future {
        let (write, read, answer) = match req {
            Request::ReadHoldingRegisters(a, n) => (None, Some((RegisterKind::Holding, a, n)), Answer::Holding),
            Request::ReadInputRegisters(a, n) => (None, Some((RegisterKind::Input, a, n)), Answer::Input),
            Request::WriteMultipleRegisters(a, words) => {
                let n = words.len() as u16;
                (Some((a, words.into_owned())), None, Answer::WroteMany(a, n))
            }
            Request::WriteSingleRegister(a, word) => (Some((a, vec![word])), None, Answer::WroteOne(a, word)),
            Request::ReadWriteMultipleRegisters(ra, n, wa, words) => (
                Some((wa, words.into_owned())),
                Some((RegisterKind::Holding, ra, n)),
                Answer::ReadWrite,
            ),
            _ => return Box::pin(std::future::ready(Err(ExceptionCode::IllegalFunction))),
        };
        let late = read.is_some()
            && self.slow_every > 0
            && (self.readings.fetch_add(1, Ordering::Relaxed) + 1).is_multiple_of(self.slow_every);
        let (slow_by, requests) = (self.slow_by, self.requests.clone());
        Box::pin(async move {
            if late {
                tokio::time::sleep(slow_by).await;
            }
            let (reply, words) = oneshot::channel();
            requests
                .send(Op { write, read, reply })
                .map_err(|_| ExceptionCode::ServerDeviceFailure)?;
            let words = words.await.map_err(|_| ExceptionCode::ServerDeviceFailure)??;
            Ok(answer.with(words))
        })
    }
}

/// The box's own thread: it owns the balloon and answers [`Op`]s.
struct Firmware {
    truth: Option<TruthLog>,
    cfg: Modbus,
    scales: Scales,
    tick: f64,
    /// Wall seconds per unit of the balloon's time.
    wall_per_unit: f64,
    x0: State,
    dc_volts: f64,
    inbox: mpsc::Receiver<Op>,
    /// When the box came up: its clock counter's zero.
    started_ns: u64,
    clock_ppm: f64,
    /// The box is stopping: the record is to be finished.
    stop: Arc<AtomicBool>,
}

/// How often the firmware brings the balloon to the present between
/// requests, so that a request after a pause integrates little.
const FOLLOW: Duration = Duration::from_millis(5);

impl SceneVisitor for Firmware {
    /// What became of the truth record.
    type Output = std::io::Result<()>;

    fn visit<M: Dynamics, I: Integrator + Clone>(mut self, model: M, integrator: I) -> Self::Output {
        let mut balloon = Balloon {
            model,
            integrator,
            x: Ok(self.x0),
            t: 0.0,
            last_ns: monotonic_ns(),
            setpoint: self.cfg.amplifier.units(self.dc_volts),
            truth: self.truth.take(),
        };
        loop {
            if self.stop.load(Ordering::Relaxed) {
                return balloon.truth.map_or(Ok(()), TruthLog::finish);
            }
            let op = match self.inbox.recv_timeout(FOLLOW) {
                Ok(op) => op,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    balloon.follow(&self);
                    if let Some(log) = &mut balloon.truth {
                        log.hand_off();
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return balloon.truth.map_or(Ok(()), TruthLog::finish),
            };
            balloon.follow(&self);
            let answer = self.apply(&mut balloon, op.write, op.read);
            let _ = op.reply.send(answer);
        }
    }
}

impl Firmware {
    /// A request's write, then its read, against the register map.
    fn apply<M: Dynamics, I: Integrator>(
        &self,
        balloon: &mut Balloon<M, I>,
        write: Option<(u16, Vec<u16>)>,
        read: Option<(RegisterKind, u16, u16)>,
    ) -> Result<Vec<u16>, ExceptionCode> {
        let amp = &self.cfg.amplifier;
        if let Some((address, words)) = write {
            // Only the DAC's registers, all of them, are writable.
            if address != amp.register || words.len() != usize::from(amp.format.words()) {
                return Err(ExceptionCode::IllegalDataAddress);
            }
            balloon.setpoint = amp.format.decode(&words).ok_or(ExceptionCode::IllegalDataValue)?;
            if let (Some(log), Ok(x)) = (&mut balloon.truth, balloon.x) {
                log.write(balloon.last_ns, balloon.t, &x, amp.volts(balloon.setpoint));
            }
        }
        let Some((kind, address, count)) = read else {
            return Ok(Vec::new());
        };
        let x = balloon.x.map_err(|()| ExceptionCode::ServerDeviceFailure)?;
        let mut map: Vec<(u16, Vec<u16>)> = Vec::with_capacity(3);
        let mut input = |input: &Input, value: f64| {
            if input.kind == kind {
                map.push((input.register, registers(input, value)));
            }
        };
        input(&self.cfg.sensor, x[0]);
        if let Some(rate) = &self.cfg.rate {
            input(rate, self.scales.rate_to_si(x[1]));
        }
        if let Some(clock) = self.cfg.clock.as_ref().filter(|_| kind == self.cfg.sensor.kind) {
            // A 32-bit counter, high word first, as LabJack's CORE_TIMER.
            let seconds = (balloon.last_ns - self.started_ns) as f64 * 1e-9;
            let count = (seconds * clock.hz * (1.0 + self.clock_ppm * 1e-6)) as u64 as u32;
            map.push((clock.register, vec![(count >> 16) as u16, count as u16]));
        }
        if kind == RegisterKind::Holding {
            let words = amp.format.encode(balloon.setpoint).unwrap_or_default();
            map.push((amp.register, words));
        }
        let words: Vec<u16> = (address..address.saturating_add(count))
            .map(|a| {
                map.iter()
                    .find_map(|(first, words)| words.get(usize::from(a.wrapping_sub(*first))).filter(|_| a >= *first))
                    .copied()
                    .ok_or(ExceptionCode::IllegalDataAddress)
            })
            .collect::<Result<_, _>>()?;
        let sensor = &self.cfg.sensor;
        if let Some(log) = &mut balloon.truth {
            if kind == sensor.kind && (address, count) == self.cfg.reading_span() {
                // As the driver maps the words it is served.
                let (words, _) = self.cfg.split_reading(&words);
                let reading = sensor.scale * sensor.format.decode(words).unwrap_or(f64::NAN) + sensor.offset;
                log.read(balloon.last_ns, balloon.t, &x, amp.volts(balloon.setpoint), reading);
            }
        }
        Ok(words)
    }
}

/// `value` in `input`'s registers: mapped back through its scale and offset,
/// and saturated at a 16-bit format's ends as an ADC saturates.
fn registers(input: &Input, value: f64) -> Vec<u16> {
    let raw = (value - input.offset) / input.scale;
    let raw = match input.format.words() {
        1 => {
            let (lo, hi) = match input.format {
                RegisterFormat::I16 => (f64::from(i16::MIN), f64::from(i16::MAX)),
                _ => (0.0, f64::from(u16::MAX)),
            };
            raw.clamp(lo, hi)
        }
        _ => raw,
    };
    input.format.encode(raw).unwrap_or_default()
}

/// The balloon behind the registers.
struct Balloon<M, I> {
    model: M,
    integrator: I,
    /// The state, or `Err` once it left the model's domain (the box then
    /// answers every reading with a device failure).
    x: Result<State, ()>,
    /// Its time, in the model's units.
    t: f64,
    /// The instant `t` stands for, CLOCK_MONOTONIC ns.
    last_ns: u64,
    /// The DAC's register value.
    setpoint: f64,
    truth: Option<TruthLog>,
}

impl<M: Dynamics, I: Integrator> Balloon<M, I> {
    /// Integrate from `t` to the present, with the scene's integrator in steps of at most an eighth
    /// of a tick: the box's balloon stands for a continuous one, and where
    /// the requests split its steps must not show.
    fn follow(&mut self, fw: &Firmware) {
        let (from_ns, now_ns) = (self.last_ns, monotonic_ns().max(self.last_ns));
        let mut left = (now_ns - from_ns) as f64 * 1e-9 / fw.wall_per_unit;
        self.last_ns = now_ns;
        let volts = fw.cfg.amplifier.volts(self.setpoint);
        let phi = fw.scales.from_volts(volts);
        let (t0, mut done) = (self.t, 0.0);
        while left > 0.0 {
            let Ok(x) = self.x else { return };
            let step = left.min(fw.tick / 8.0);
            self.x = tick::advance(&self.model, &mut self.integrator, Held(phi), t0 + done, x, step).map_err(|stop| {
                tracing::warn!("the balloon behind the box: {stop}");
            });
            done += step;
            left -= step;
            if let (Some(log), Ok(x)) = (&mut self.truth, self.x) {
                // Where this step ends on the clock the whole follow spans.
                let at = from_ns + ((done * fw.wall_per_unit * 1e9) as u64).min(now_ns - from_ns);
                log.state(if left > 0.0 { at } else { now_ns }, t0 + done, &x, volts);
            }
        }
        self.t = t0 + done;
    }
}
