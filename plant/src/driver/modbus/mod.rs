//! `plant.driver = "modbus"`: a DAQ box on Modbus TCP (LabJack T4/T7,
//! Advantech ADAM-6000, WAGO) with the stretch sensor on an ADC input and
//! the high-voltage amplifier on a DAC output (`[plant.modbus]`), or on
//! Modbus RTU over a serial line (`transport = "rtu"`, `rtu.rs`).
//!
//! A round trip to such a box takes a quarter of a millisecond on loopback
//! and milliseconds on a network, longer than a tick at the balloon's own
//! time scale, so the tick loop never waits for the network: an I/O thread
//! owns the connection. Each `write` hands it the new setpoint and wakes it;
//! it writes the DAC register, then reads the sensor, and leaves the newest
//! reading in a slot. `read` takes what is there: a reading the thread has
//! not replaced since the last tick comes back flagged `Dropped`, as the
//! mock rig flags a lost one, and its timestamp says how old it is.
//!
//! A lost connection, `max_timeouts` timeouts in a row, an exception from
//! the device or a reading outside `stretch_range` is a device fault: the
//! next `read` or `write` fails, and the loop stops (exit 5). `deactivate`
//! then makes one attempt to write the safe voltage, and reads it back
//! where `amplifier.read_back` says the register allows. A real amplifier
//! needs its own hardware interlock as well (docs/drivers.md).

mod clock;
mod connection;
/// The RTU transport; its CRC framing ([`rtu::seal`], [`rtu::sealed`]) is the
/// DAQ box's too (daq/), so a box and the driver seal a frame one way.
pub mod rtu;

pub use clock::BoxClock;
pub use connection::{Connection, ConnectionError};

use super::{Driver, DriverError, ReadStatus, Reading};
use balloon_core::output::{Latency, Percentiles};
use balloon_core::scene::{Modbus, ModbusExchange, RegisterFormat};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// One sensor reading: λ1, dλ1/dt in 1/s if there is a rate register, and
/// when the box took it: by the box's own clock where the scene names one
/// ([`BoxClock`]), else the middle of the request's round trip (the box
/// reads its input when the request arrives; on a symmetric link that is
/// half the round trip after it went out).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    stretch: f64,
    rate: Option<f64>,
    at: Instant,
}

/// How long the probes of [`ModbusDriver::connect`] may take: nothing runs
/// yet, so a busy box or network is not a fault there.
const PROBE_TIMEOUT: Duration = Duration::from_secs(1);

/// What the tick loop and the I/O thread share.
#[derive(Default)]
struct Slot {
    /// Readings taken so far; the newest is `sample`.
    taken: u64,
    sample: Option<Sample>,
    /// The DAC words to write next, if the loop wrote since.
    setpoint: Option<Vec<u16>>,
    /// The loop asked for an exchange.
    nudged: bool,
    stop: bool,
    /// Why the device cannot go on.
    fault: Option<String>,
    /// The connection, handed back when the thread ends.
    connection: Option<Connection>,
    /// How long each exchange that got a reading took.
    latency: Latency,
    /// The box's clock against the loop's, as last fitted (ppm fast).
    clock_drift_ppm: Option<f64>,
}

struct Shared {
    slot: Mutex<Slot>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // A panic in the I/O thread poisons the lock; the slot stays usable.
        self.slot.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The driver of a DAQ box on Modbus TCP.
pub struct ModbusDriver {
    cfg: Modbus,
    safe_volts: f64,
    timeout: Duration,
    tick: Duration,
    connection: Option<Connection>,
    shared: Arc<Shared>,
    io: Option<JoinHandle<()>>,
    /// Reads so far: the next one is tick `reads`.
    reads: u64,
    /// Wall seconds per second of the balloon's time (`realtime.time_scale`).
    time_scale: f64,
    last: Sample,
    seen: u64,
    /// The loop's real-time priority (`realtime.priority`), which the I/O
    /// thread the loop waits on runs at too.
    priority: u8,
    /// When the tick about to be read was due, if the loop said.
    due: Option<Instant>,
    /// The box's clock, mapped, until the I/O thread takes it over.
    clock: Option<BoxClock>,
}

impl ModbusDriver {
    /// Run the I/O thread at the loop's real-time priority (0: the normal
    /// scheduler); its CPUs are the loop's, which it inherits.
    pub fn at_priority(mut self, priority: u8) -> Self {
        self.priority = priority;
        self
    }

    /// Connect to the box and read the sensor and the DAC register once, so
    /// that an address nothing listens on or a register the device does not
    /// have is found before the loop starts. `tick` is the loop's period,
    /// `time_scale` its wall seconds per second of the balloon's time.
    pub fn connect(
        cfg: &Modbus,
        safe_volts: f64,
        tick: Duration,
        time_scale: f64,
    ) -> Result<Self, (&'static str, String)> {
        let timeout = Duration::from_secs_f64(cfg.timeout);
        // The messages name the box by `address`: on a serial line, its device.
        let cfg = &Modbus {
            address: cfg.peer(),
            ..cfg.clone()
        };
        let mut connection = Connection::connect(cfg, PROBE_TIMEOUT.max(timeout))
            .map_err(|e| (cfg.peer_key(), format!("cannot connect to {}: {e}", cfg.address)))?;
        let mut clock = cfg.clock.as_ref().map(|c| BoxClock::new(c.hz));
        let sample = read_sample(&mut connection, cfg, &mut clock).map_err(|f| match (f, cfg.line()) {
            // Nothing at all on a serial line: most often the wrong slave
            // address or line settings, which no register can be blamed for.
            (Failure::Timeout(m), Some(line)) => (
                "plant.modbus.unit",
                format!(
                    "{m}: no slave answers unit {} at {} baud, parity {}, {} stop bit(s)",
                    cfg.unit,
                    line.baud,
                    line.parity.name(),
                    line.stop_bits
                ),
            ),
            (f, _) if cfg.clock.is_some() => ("plant.modbus.clock.register", f.message()),
            (f, _) => ("plant.modbus.sensor.register", f.message()),
        })?;
        let held = if cfg.amplifier.read_back {
            Some(
                connection
                    .read(
                        balloon_core::scene::RegisterKind::Holding,
                        cfg.amplifier.register,
                        cfg.amplifier.format.words(),
                    )
                    .map_err(|e| {
                        (
                            "plant.modbus.amplifier.register",
                            format!("{}: holding register {}: {e}", cfg.address, cfg.amplifier.register),
                        )
                    })?,
            )
        } else {
            None
        };
        let mut driver = Self {
            cfg: cfg.clone(),
            safe_volts,
            timeout,
            tick,
            connection: Some(connection),
            shared: Arc::new(Shared {
                slot: Mutex::new(Slot::default()),
                wake: Condvar::new(),
            }),
            io: None,
            reads: 0,
            time_scale,
            last: sample,
            seen: 0,
            priority: 0,
            due: None,
            clock,
        };
        if cfg.exchange == ModbusExchange::ReadWrite {
            // Try function 23 now, writing what the DAC holds (or, unread,
            // the safe voltage), so that a device without it is found before
            // the loop starts.
            let words = held.unwrap_or_else(|| driver.setpoint(safe_volts).0);
            if let Some(connection) = driver.connection.as_mut() {
                write_read_sample(connection, cfg, &words, &mut driver.clock).map_err(|f| {
                    (
                        "plant.modbus.exchange",
                        format!("read-write (function 23): {}", f.message()),
                    )
                })?;
            }
        }
        if let Some(connection) = driver.connection.as_mut() {
            connection.set_timeout(timeout);
        }
        Ok(driver)
    }

    /// The DAC words for `volts` at the balloon, saturated to what the
    /// register holds, and the volts they make.
    fn setpoint(&self, volts: f64) -> (Vec<u16>, f64) {
        let amp = &self.cfg.amplifier;
        let units = amp.units(volts);
        let units = match amp.format {
            RegisterFormat::I16 => units.clamp(f64::from(i16::MIN), f64::from(i16::MAX)),
            RegisterFormat::U16 => units.clamp(0.0, f64::from(u16::MAX)),
            RegisterFormat::F32 | RegisterFormat::F32Swapped => units.clamp(-f64::from(f32::MAX), f64::from(f32::MAX)),
        };
        // Always encodable once clamped and finite (volts are checked finite by the loop).
        let words = amp
            .format
            .encode(units)
            .unwrap_or_else(|| vec![0; usize::from(amp.format.words())]);
        let applied = amp.format.decode(&words).map_or(0.0, |u| amp.volts(u));
        (words, applied)
    }

    fn fault(&self) -> Result<(), DriverError> {
        match &self.shared.lock().fault {
            Some(f) => Err(DriverError::Device(f.clone())),
            None => Ok(()),
        }
    }

    /// How long the run's exchanges took (setpoint and reading), ns.
    pub fn request_latency(&self) -> Percentiles {
        self.shared.lock().latency.percentiles()
    }

    /// How many ppm fast the box's clock ran against the loop's, as fitted
    /// (`plant.modbus.clock`).
    pub fn clock_drift_ppm(&self) -> Option<f64> {
        self.shared.lock().clock_drift_ppm
    }

    /// Stop the I/O thread and take the connection back, if it still has one.
    fn stop_io(&mut self) {
        if let Some(io) = self.io.take() {
            self.shared.lock().stop = true;
            self.shared.wake.notify_all();
            let _ = io.join();
            self.connection = self.shared.lock().connection.take();
        }
    }
}

/// `a − b` in seconds, negative where `a` is earlier.
fn signed_seconds(a: Instant, b: Instant) -> f64 {
    match a.checked_duration_since(b) {
        Some(d) => d.as_secs_f64(),
        None => -b.duration_since(a).as_secs_f64(),
    }
}

/// `request`'s answer, when it was sent and when it was answered.
fn timed<T>(request: impl FnOnce() -> T) -> (T, Instant, Instant) {
    let sent = Instant::now();
    let answer = request();
    (answer, sent, Instant::now())
}

/// Read the sensor (with the box's clock, and the rate register) once,
/// mapped and range-checked.
fn read_sample(connection: &mut Connection, cfg: &Modbus, clock: &mut Option<BoxClock>) -> Result<Sample, Failure> {
    let (first, count) = cfg.reading_span();
    let (words, sent, answered) = timed(|| connection.read(cfg.sensor.kind, first, count));
    let words = words.map_err(|e| classify(cfg, e, first))?;
    sample(connection, cfg, &words, (sent, answered), clock).map_err(Failure::Fatal)
}

/// Write the DAC and read the sensor (with the box's clock) in one request
/// (function 23), then the rate register if there is one.
fn write_read_sample(
    connection: &mut Connection,
    cfg: &Modbus,
    setpoint: &[u16],
    clock: &mut Option<BoxClock>,
) -> Result<Sample, Failure> {
    let (first, count) = cfg.reading_span();
    let (words, sent, answered) = timed(|| connection.write_read(cfg.amplifier.register, setpoint, first, count));
    let words = words.map_err(|e| classify(cfg, e, first))?;
    sample(connection, cfg, &words, (sent, answered), clock).map_err(Failure::Fatal)
}

/// The reading's `words` as λ1, range-checked, with the rate register read
/// if there is one; `exchange` is when its request was sent and answered,
/// which with the box's count says when the box took it.
fn sample(
    connection: &mut Connection,
    cfg: &Modbus,
    words: &[u16],
    (sent, answered): (Instant, Instant),
    clock: &mut Option<BoxClock>,
) -> Result<Sample, String> {
    let map = |input: &balloon_core::scene::Input, words: &[u16]| {
        input.scale * input.format.decode(words).unwrap_or(f64::NAN) + input.offset
    };
    let estimate = connection.taken(words.len(), sent, answered);
    let (words, count) = cfg.split_reading(words);
    let at = match (clock.as_mut(), count) {
        (Some(clock), Some(count)) => clock.stamp(count, estimate, answered.saturating_duration_since(sent)),
        _ => estimate,
    };
    let stretch = map(&cfg.sensor, words);
    let [lo, hi] = cfg.stretch_range;
    if !(stretch.is_finite() && (lo..=hi).contains(&stretch)) {
        return Err(format!(
            "{}: the sensor reads λ1 = {stretch}, outside plant.modbus.stretch_range [{lo}, {hi}]",
            cfg.address
        ));
    }
    let rate = match &cfg.rate {
        Some(r) => {
            let words = connection
                .read(r.kind, r.register, r.format.words())
                .map_err(|e| format!("{}: register {}: {e}", cfg.address, r.register))?;
            let v = map(r, &words);
            if !v.is_finite() {
                return Err(format!("{}: the rate register reads {v}", cfg.address));
            }
            Some(v)
        }
        None => None,
    };
    Ok(Sample { stretch, rate, at })
}

/// The I/O thread: one exchange (setpoint, then sensor) each time the loop
/// wakes it, until told to stop or the device fails.
fn serve(mut connection: Connection, cfg: Modbus, shared: Arc<Shared>, idle: Duration, mut clock: Option<BoxClock>) {
    let mut timeouts = 0u32;
    loop {
        let setpoint = {
            let mut slot = shared.lock();
            while !slot.stop && !slot.nudged {
                slot = shared
                    .wake
                    .wait_timeout(slot, idle)
                    .map_or_else(|p| p.into_inner().0, |(s, _)| s);
            }
            if slot.stop {
                slot.connection = Some(connection);
                return;
            }
            slot.nudged = false;
            slot.setpoint.take()
        };
        let began = Instant::now();
        let result = match (&setpoint, cfg.exchange) {
            (Some(words), ModbusExchange::ReadWrite) => write_read_sample(&mut connection, &cfg, words, &mut clock),
            (Some(words), ModbusExchange::Separate) => connection
                .write(cfg.amplifier.register, words)
                .map_err(|e| classify(&cfg, e, cfg.amplifier.register))
                .and_then(|()| read_sample(&mut connection, &cfg, &mut clock)),
            (None, _) => read_sample(&mut connection, &cfg, &mut clock),
        };
        let failure = match result {
            Ok(sample) => {
                timeouts = 0;
                let took = u64::try_from(began.elapsed().as_nanos()).unwrap_or(u64::MAX);
                let mut slot = shared.lock();
                slot.taken += 1;
                slot.sample = Some(sample);
                slot.latency.record(took);
                slot.clock_drift_ppm = clock.as_ref().and_then(BoxClock::drift_ppm);
                continue;
            }
            Err(f) => f,
        };
        match failure {
            Failure::Timeout(_) => {
                timeouts += 1;
                if setpoint.is_some() {
                    // Not known to be applied: write it again next time,
                    // unless the loop has a newer one.
                    let mut slot = shared.lock();
                    if slot.setpoint.is_none() {
                        slot.setpoint = setpoint;
                    }
                }
                // The late answer may still come (Connection::recover).
                let why = match connection.recover() {
                    Err(e) => Some(format!("lost the connection to {}: {e}", cfg.address)),
                    Ok(()) if timeouts >= cfg.max_timeouts => Some(format!(
                        "no answer from {} to {timeouts} requests in a row (plant.modbus.timeout = {} s)",
                        cfg.address, cfg.timeout
                    )),
                    Ok(()) => None,
                };
                if let Some(why) = why {
                    shared.lock().fault = Some(why);
                    return;
                }
            }
            Failure::Fatal(why) => {
                shared.lock().fault = Some(why);
                return;
            }
        }
    }
}

/// Why an exchange failed: a timeout (the I/O thread tries again, up to
/// `max_timeouts` in a row) or anything else (the run stops).
enum Failure {
    Timeout(String),
    Fatal(String),
}

impl Failure {
    fn message(self) -> String {
        match self {
            Self::Timeout(m) | Self::Fatal(m) => m,
        }
    }
}

fn classify(cfg: &Modbus, e: ConnectionError, register: u16) -> Failure {
    match e {
        ConnectionError::Timeout(_) => Failure::Timeout(format!("{}: register {register}: {e}", cfg.address)),
        ConnectionError::Lost(e) => Failure::Fatal(format!("lost the connection to {}: {e}", cfg.address)),
        ConnectionError::Refused(e) => Failure::Fatal(format!("{}: register {register}: {e}", cfg.address)),
    }
}

impl Driver for ModbusDriver {
    fn activate(&mut self) -> Result<(), DriverError> {
        let (words, _) = self.setpoint(self.safe_volts);
        let connection = self
            .connection
            .as_mut()
            .ok_or_else(|| DriverError::Device(format!("{}: not connected", self.cfg.address)))?;
        connection
            .write(self.cfg.amplifier.register, &words)
            .map_err(|e| DriverError::Device(format!("{}: writing the safe voltage: {e}", self.cfg.address)))?;
        self.last =
            read_sample(connection, &self.cfg, &mut self.clock).map_err(|f| DriverError::Device(f.message()))?;
        let Some(connection) = self.connection.take() else {
            return Err(DriverError::Device(format!("{}: not connected", self.cfg.address)));
        };
        let (cfg, shared) = (self.cfg.clone(), Arc::clone(&self.shared));
        // The thread sleeps between exchanges; the idle wait only bounds how
        // long it takes to notice a stop if the loop never writes.
        let idle = self.tick.max(Duration::from_millis(1)) * 4;
        let (priority, clock) = (self.priority, self.clock.take());
        self.io = Some(
            std::thread::Builder::new()
                .name("modbus-io".into())
                .spawn(move || {
                    // The loop's claim was granted this priority already.
                    if let Err(e) = balloon_core::scheduling::join_loop(priority) {
                        tracing::warn!("the Modbus I/O thread stays at the normal scheduler: {e}");
                    }
                    serve(connection, cfg, shared, idle, clock)
                })
                .map_err(|e| DriverError::Device(format!("cannot start the Modbus I/O thread: {e}")))?,
        );
        Ok(())
    }

    fn due(&mut self, at: Instant) {
        self.due = Some(at);
    }

    fn read(&mut self) -> Result<Reading, DriverError> {
        self.fault()?;
        // The loop reads at its tick: this read is tick n, due at n·tick of
        // the balloon's time, and the reading is of when the box took it,
        // counted from that instant (from now where the loop gives none), so
        // that the controller compares it with its reference where it was
        // taken. Counted from the read itself, a tick the loop starts late
        // made its reading look that much older than it was.
        let now = Instant::now();
        let due = self.due.take().unwrap_or(now);
        let n = self.reads;
        self.reads += 1;
        let status = {
            let slot = self.shared.lock();
            match slot.sample {
                Some(s) if slot.taken > self.seen => {
                    self.seen = slot.taken;
                    self.last = s;
                    ReadStatus::Fresh
                }
                // Nothing new since the last tick: the last reading again, flagged.
                _ => ReadStatus::Dropped,
            }
        };
        let since_due = signed_seconds(self.last.at, due);
        let tick = self.tick.as_secs_f64();
        Ok(Reading {
            stretch: self.last.stretch,
            stretch_rate: self.last.rate,
            time: (n as f64 * tick + since_due) / self.time_scale,
            status,
        })
    }

    fn write(&mut self, volts: f64) -> Result<f64, DriverError> {
        self.fault()?;
        let (words, applied) = self.setpoint(volts);
        let mut slot = self.shared.lock();
        slot.setpoint = Some(words);
        slot.nudged = true;
        drop(slot);
        self.shared.wake.notify_one();
        Ok(applied)
    }

    fn deactivate(&mut self) -> Result<f64, DriverError> {
        self.stop_io();
        let (words, _) = self.setpoint(self.safe_volts);
        let device = |what: &str, e: ConnectionError| DriverError::Device(format!("{}: {what}: {e}", self.cfg.address));
        // One attempt: on the connection the thread handed back, or a new one.
        let mut connection = match self.connection.take() {
            Some(l) if !l.broken() => l,
            _ => Connection::connect(&self.cfg, self.timeout)
                .map_err(|e| device("reconnecting to write the safe voltage", e))?,
        };
        connection
            .write(self.cfg.amplifier.register, &words)
            .map_err(|e| device("writing the safe voltage", e))?;
        let amp = &self.cfg.amplifier;
        let left = if amp.read_back {
            let back = connection
                .read(
                    balloon_core::scene::RegisterKind::Holding,
                    amp.register,
                    amp.format.words(),
                )
                .map_err(|e| device("reading the safe voltage back", e))?;
            amp.format.decode(&back).map_or(f64::NAN, |u| amp.volts(u))
        } else {
            amp.format.decode(&words).map_or(f64::NAN, |u| amp.volts(u))
        };
        self.connection = Some(connection);
        Ok(left)
    }
}

impl Drop for ModbusDriver {
    fn drop(&mut self) {
        self.stop_io();
    }
}
