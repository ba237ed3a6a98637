//! `[plant.modbus]`: a DAQ box on Modbus TCP (LabJack T4/T7, Advantech
//! ADAM-6000, WAGO) or on Modbus RTU over a serial line (`serial.rs`): where the stretch sensor and the amplifier sit in its
//! registers, and how their values map to λ1 and to volts at the balloon.
//! The driver is `plant/src/driver/modbus.rs`; docs/drivers.md has a LabJack
//! T7 and a 16-bit module as examples.

use super::checks::{finite, positive};
use super::serial::{Serial, Transport};
use super::SceneError;
use serde::{Deserialize, Serialize};

/// Which register table a value is read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegisterKind {
    /// Holding registers (function code 3; LabJack's whole map).
    Holding,
    /// Input registers (function code 4; read-only inputs of many modules).
    Input,
}

/// How a value is laid out in registers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegisterFormat {
    /// IEEE 754 single in two registers, high word first (LabJack, most devices).
    F32,
    /// IEEE 754 single in two registers, low word first ("word swapped").
    F32Swapped,
    /// One register, two's complement.
    I16,
    /// One register, unsigned.
    U16,
}

impl RegisterFormat {
    /// Registers the value takes.
    pub fn words(self) -> u16 {
        match self {
            Self::F32 | Self::F32Swapped => 2,
            Self::I16 | Self::U16 => 1,
        }
    }

    /// The value of `words` (as many as [`RegisterFormat::words`]).
    pub fn decode(self, words: &[u16]) -> Option<f64> {
        match (self, words) {
            (Self::F32, [hi, lo]) => Some(f32::from_bits(u32::from(*hi) << 16 | u32::from(*lo)) as f64),
            (Self::F32Swapped, [lo, hi]) => Some(f32::from_bits(u32::from(*hi) << 16 | u32::from(*lo)) as f64),
            (Self::I16, [w]) => Some(*w as i16 as f64),
            (Self::U16, [w]) => Some(*w as f64),
            _ => None,
        }
    }

    /// `value` in registers, if the format holds it (rounded to the nearest
    /// whole number for the 16-bit formats).
    pub fn encode(self, value: f64) -> Option<Vec<u16>> {
        if !value.is_finite() {
            return None;
        }
        let bits = (value as f32).to_bits();
        let (hi, lo) = ((bits >> 16) as u16, bits as u16);
        match self {
            Self::F32 => Some(vec![hi, lo]),
            Self::F32Swapped => Some(vec![lo, hi]),
            Self::I16 => {
                let v = value.round();
                (f64::from(i16::MIN)..=f64::from(i16::MAX))
                    .contains(&v)
                    .then(|| vec![v as i16 as u16])
            }
            Self::U16 => {
                let v = value.round();
                (0.0..=f64::from(u16::MAX)).contains(&v).then(|| vec![v as u16])
            }
        }
    }
}

/// How a tick's setpoint and reading go over the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModbusExchange {
    /// Write the DAC (function 16), then read the sensor (3 or 4): two round
    /// trips. Every Modbus device does this (LabJack, ADAM-6000).
    Separate,
    /// Both in one request, function 23 (read/write multiple registers): one
    /// round trip, the write applied before the read. WAGO and many PLCs
    /// have it; LabJack and ADAM-6000 do not. Holding registers only.
    ReadWrite,
}

/// A measured value: its registers and the linear map `value = scale · raw + offset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Input {
    /// The first register's address (0-based, as on the wire).
    pub register: u16,
    pub kind: RegisterKind,
    pub format: RegisterFormat,
    pub scale: f64,
    pub offset: f64,
}

impl Default for Input {
    fn default() -> Self {
        Self {
            register: 0,
            kind: RegisterKind::Holding,
            format: RegisterFormat::F32,
            scale: 1.0,
            offset: 0.0,
        }
    }
}

/// The amplifier's input: a DAC register, the DAC volts per register unit
/// and the amplifier's gain (volts at the balloon per DAC volt).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    pub register: u16,
    pub format: RegisterFormat,
    /// DAC volts per register unit (1 for a float register in volts).
    pub volts_per_unit: f64,
    /// Volts at the balloon per DAC volt (e.g. 1000 for a 1 kV/V amplifier).
    pub gain: f64,
    /// Read the register back after the safe voltage is written at the end.
    pub read_back: bool,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            register: 1000,
            format: RegisterFormat::F32,
            volts_per_unit: 1.0,
            gain: 1000.0,
            read_back: true,
        }
    }
}

impl Output {
    /// The register value that makes `volts` at the balloon.
    pub fn units(&self, volts: f64) -> f64 {
        volts / self.gain / self.volts_per_unit
    }

    /// The volts at the balloon that register value `units` makes.
    pub fn volts(&self, units: f64) -> f64 {
        units * self.volts_per_unit * self.gain
    }
}

/// The box's own clock: a 32-bit counter (two registers, high word first,
/// as LabJack's `CORE_TIMER`) counting `hz` a second, in the registers right
/// before or right after the sensor's, so that one request reads both and
/// the count is of the instant the sensor was read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clock {
    pub register: u16,
    /// Counts a second (LabJack T7: 40e6, half its 80 MHz core clock).
    pub hz: f64,
}

/// `[plant.modbus]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Modbus {
    /// TCP (`address`) or RTU (`serial`).
    #[serde(skip_serializing_if = "Transport::is_tcp")]
    pub transport: Transport,
    /// The server, `host:port` (TCP only).
    pub address: String,
    /// The serial line (RTU only; absent: its defaults).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub serial: Option<Serial>,
    /// The unit id (slave id) of the device: on a serial line its address.
    pub unit: u8,
    /// How long one request may take, s, before it counts as timed out.
    pub timeout: f64,
    /// Consecutive timeouts that end the run as a lost device.
    pub max_timeouts: u32,
    /// Two requests a tick, or one (function 23).
    pub exchange: ModbusExchange,
    /// The stretch sensor: its value mapped to λ1.
    pub sensor: Input,
    /// Readings outside `[lo, hi]` (λ1) are a device fault, not a stretch.
    pub stretch_range: [f64; 2],
    /// A second sensor for dλ1/dt in 1/s, where the hardware has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rate: Option<Input>,
    /// The amplifier.
    pub amplifier: Output,
    /// The box's own clock, where it has one next to the sensor: readings
    /// are then stamped with it rather than with the middle of the round trip.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clock: Option<Clock>,
}

impl Default for Modbus {
    fn default() -> Self {
        Self {
            transport: Transport::Tcp,
            address: "127.0.0.1:502".into(),
            serial: None,
            unit: 1,
            timeout: 0.05,
            max_timeouts: 3,
            exchange: ModbusExchange::Separate,
            sensor: Input::default(),
            stretch_range: [0.5, 20.0],
            rate: None,
            amplifier: Output::default(),
            clock: None,
        }
    }
}

impl Modbus {
    /// The serial line, if the transport is RTU.
    pub fn line(&self) -> Option<Serial> {
        (self.transport == Transport::Rtu).then(|| self.serial.clone().unwrap_or_default())
    }

    /// What the box is reached at, as messages name it: the address (TCP)
    /// or the serial device (RTU).
    pub fn peer(&self) -> String {
        self.line().map_or_else(|| self.address.clone(), |l| l.device)
    }

    /// The key that says where the box is: the one a box that cannot be
    /// reached is reported under.
    pub fn peer_key(&self) -> &'static str {
        match self.transport {
            Transport::Tcp => "plant.modbus.address",
            Transport::Rtu => "plant.modbus.serial.device",
        }
    }

    /// Check every key; the address (or the device) is checked for its form
    /// here and connected to when the plant starts.
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        match (self.transport, &self.serial) {
            (Transport::Tcp, None) => self.validate_address()?,
            (Transport::Tcp, Some(_)) => {
                return Err(SceneError::range(
                    "plant.modbus.serial",
                    "(set)",
                    "is the serial line of plant.modbus.transport = \"rtu\" only",
                ))
            }
            (Transport::Rtu, _) => self.validate_line()?,
        }
        self.validate_registers()
    }

    fn validate_address(&self) -> Result<(), SceneError> {
        let (host, port) = self.address.rsplit_once(':').unwrap_or(("", ""));
        if host.is_empty() || port.parse::<u16>().map_or(true, |p| p == 0) {
            return Err(SceneError::range(
                "plant.modbus.address",
                &self.address,
                "must be host:port, e.g. 192.168.1.207:502",
            ));
        }
        Ok(())
    }

    /// The serial keys, the unit as a slave address, and a timeout the
    /// line's own time fits in.
    fn validate_line(&self) -> Result<(), SceneError> {
        let line = self.line().unwrap_or_default();
        line.validate()?;
        if !(1..=247).contains(&self.unit) {
            return Err(SceneError::range(
                "plant.modbus.unit",
                self.unit,
                "must be a slave address in [1, 247] on a serial line (0 is a broadcast, which no device answers)",
            ));
        }
        // The longest answer: a read of the sensor's registers (5 bytes and
        // 2 a register), after the silence that ends the request.
        let words = self
            .sensor
            .format
            .words()
            .max(self.rate.as_ref().map_or(0, |r| r.format.words()));
        let answer = line.silence() + line.wire(5 + 2 * usize::from(words));
        if self.timeout <= answer.as_secs_f64() {
            return Err(SceneError::range(
                "plant.modbus.timeout",
                self.timeout,
                format!(
                    "must be longer than an answer takes on the line at {} baud ({:.3} ms with the silence before it)",
                    line.baud,
                    answer.as_secs_f64() * 1e3
                ),
            ));
        }
        Ok(())
    }

    fn validate_registers(&self) -> Result<(), SceneError> {
        if !(1e-4..=10.0).contains(&self.timeout) {
            return Err(SceneError::range(
                "plant.modbus.timeout",
                self.timeout,
                "must lie in [1e-4, 10] s",
            ));
        }
        if !(1..=1000).contains(&self.max_timeouts) {
            return Err(SceneError::range(
                "plant.modbus.max_timeouts",
                self.max_timeouts,
                "must be a whole number in [1, 1000]",
            ));
        }
        input("plant.modbus.sensor", &self.sensor)?;
        if let Some(rate) = &self.rate {
            input("plant.modbus.rate", rate)?;
        }
        let [lo, hi] = self.stretch_range;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo < hi) {
            return Err(SceneError::range(
                "plant.modbus.stretch_range",
                format!("[{lo}, {hi}]"),
                "must be [lo, hi] with 0 < lo < hi, finite",
            ));
        }
        positive("plant.modbus.amplifier.volts_per_unit", self.amplifier.volts_per_unit)?;
        positive("plant.modbus.amplifier.gain", self.amplifier.gain)?;
        if self.exchange == ModbusExchange::ReadWrite && self.sensor.kind == RegisterKind::Input {
            return Err(SceneError::range(
                "plant.modbus.exchange",
                "read-write",
                "function 23 reads holding registers only: plant.modbus.sensor.kind = \"input\" needs exchange = \"separate\"",
            ));
        }
        if let Some(clock) = &self.clock {
            self.validate_clock(clock)?;
        }
        Ok(())
    }

    fn validate_clock(&self, clock: &Clock) -> Result<(), SceneError> {
        if !(clock.hz.is_finite() && (1e3..=1e10).contains(&clock.hz)) {
            return Err(SceneError::range(
                "plant.modbus.clock.hz",
                clock.hz,
                "must lie in [1e3, 1e10] counts a second (a LabJack T7's CORE_TIMER: 40e6)",
            ));
        }
        let (s, words) = (u32::from(self.sensor.register), u32::from(self.sensor.format.words()));
        let c = u32::from(clock.register);
        if c != s + words && c + 2 != s {
            return Err(SceneError::range(
                "plant.modbus.clock.register",
                clock.register,
                format!(
                    "must be right after the sensor's registers ({}) or right before them ({}), \
                     so that one request reads both",
                    s + words,
                    s.saturating_sub(2)
                ),
            ));
        }
        Ok(())
    }

    /// The registers one reading takes: the sensor's, and the clock's where
    /// there is one (first address, count).
    pub fn reading_span(&self) -> (u16, u16) {
        let (s, words) = (self.sensor.register, self.sensor.format.words());
        match &self.clock {
            Some(c) => (s.min(c.register), words + 2),
            None => (s, words),
        }
    }

    /// A reading's words split into the sensor's and the clock's count.
    pub fn split_reading<'w>(&self, words: &'w [u16]) -> (&'w [u16], Option<u32>) {
        let n = usize::from(self.sensor.format.words());
        match &self.clock {
            Some(c) if words.len() == n + 2 => {
                let (sensor, count) = if c.register < self.sensor.register {
                    (&words[2..], &words[..2])
                } else {
                    (&words[..n], &words[n..])
                };
                (sensor, Some(u32::from(count[0]) << 16 | u32::from(count[1])))
            }
            _ => (words, None),
        }
    }
}

fn input(section: &str, i: &Input) -> Result<(), SceneError> {
    let scale = format!("{section}.scale");
    finite(&scale, i.scale)?;
    if i.scale == 0.0 {
        return Err(SceneError::range(&scale, 0, "must not be 0"));
    }
    finite(&format!("{section}.offset"), i.offset)?;
    if u32::from(i.register) + u32::from(i.format.words()) > 65_536 {
        return Err(SceneError::range(
            &format!("{section}.register"),
            i.register,
            "the value must end within the 65 536 registers",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_round_trip_and_refuse_what_they_cannot_hold() {
        for f in [RegisterFormat::F32, RegisterFormat::F32Swapped] {
            let words = f.encode(2.5).unwrap();
            assert_eq!(f.decode(&words), Some(2.5));
        }
        // LabJack's 2.5 V on AIN0: 0x4020 0x0000, high word first.
        assert_eq!(RegisterFormat::F32.encode(2.5), Some(vec![0x4020, 0]));
        assert_eq!(RegisterFormat::F32Swapped.encode(2.5), Some(vec![0, 0x4020]));
        assert_eq!(RegisterFormat::I16.decode(&[0xFFFF]), Some(-1.0));
        assert_eq!(RegisterFormat::U16.decode(&[0xFFFF]), Some(65535.0));
        assert_eq!(RegisterFormat::U16.encode(-1.0), None);
        assert_eq!(RegisterFormat::I16.encode(40000.0), None);
        assert_eq!(RegisterFormat::U16.encode(f64::NAN), None);
        assert_eq!(RegisterFormat::U16.encode(4094.6), Some(vec![4095]));
    }

    #[test]
    fn function_23_is_refused_for_input_registers() {
        let m = Modbus {
            exchange: ModbusExchange::ReadWrite,
            sensor: Input {
                kind: RegisterKind::Input,
                ..Input::default()
            },
            ..Modbus::default()
        };
        let e = m.validate().unwrap_err().to_string();
        assert!(e.contains("plant.modbus.exchange"), "{e}");
        let m = Modbus {
            exchange: ModbusExchange::ReadWrite,
            ..Modbus::default()
        };
        assert!(m.validate().is_ok());
    }

    #[test]
    fn the_clock_must_sit_next_to_the_sensor_and_splits_from_it() {
        let with = |register| Modbus {
            clock: Some(Clock { register, hz: 40e6 }),
            sensor: Input {
                register: 10,
                ..Input::default()
            },
            ..Modbus::default()
        };
        // Right after AIN's two registers, or right before them.
        for register in [12, 8] {
            assert!(with(register).validate().is_ok(), "{register}");
        }
        for register in [11, 13, 9, 61520] {
            let e = with(register).validate().unwrap_err().to_string();
            assert!(
                e.contains("plant.modbus.clock.register") && e.contains(&register.to_string()),
                "{e}"
            );
        }
        let mut slow = with(12);
        slow.clock.as_mut().unwrap().hz = 10.0;
        assert!(slow
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plant.modbus.clock.hz"));
        // One read of four registers; the count high word first.
        let after = with(12);
        assert_eq!(after.reading_span(), (10, 4));
        let words = [0x4020, 0, 0x0001, 0x0002];
        assert_eq!(after.split_reading(&words), (&words[..2], Some(0x0001_0002)));
        let before = with(8);
        assert_eq!(before.reading_span(), (8, 4));
        assert_eq!(before.split_reading(&words), (&words[2..], Some(0x4020_0000)));
        assert_eq!(Modbus::default().reading_span(), (0, 2));
    }

    #[test]
    fn rtu_checks_its_line_the_unit_and_the_timeout_by_name() {
        let rtu = Modbus {
            transport: Transport::Rtu,
            address: "not used".into(),
            ..Modbus::default()
        };
        assert!(rtu.validate().is_ok(), "RTU does not read the address");
        assert_eq!(rtu.peer(), "/dev/ttyUSB0");
        assert_eq!(rtu.peer_key(), "plant.modbus.serial.device");
        for (bad, key) in [
            (Modbus { unit: 0, ..rtu.clone() }, "plant.modbus.unit"),
            (
                Modbus {
                    unit: 248,
                    ..rtu.clone()
                },
                "plant.modbus.unit",
            ),
            // 19 200 baud 8E1: the silence (2.0 ms) and a 9-byte answer (5.2 ms).
            (
                Modbus {
                    timeout: 0.005,
                    ..rtu.clone()
                },
                "plant.modbus.timeout",
            ),
            (
                Modbus {
                    serial: Some(Serial::default()),
                    ..Modbus::default()
                },
                "plant.modbus.serial",
            ),
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn the_amplifier_maps_volts_both_ways() {
        let out = Output {
            format: RegisterFormat::U16,
            volts_per_unit: 10.0 / 4095.0,
            ..Output::default()
        };
        assert!((out.volts(out.units(5000.0)) - 5000.0).abs() < 1e-9);
        assert!((out.units(10_000.0) - 4095.0).abs() < 1e-9);
    }
}
