//! `[plant.modbus.serial]`: the serial line of `plant.modbus.transport =
//! "rtu"` (RS-485, RS-232 or a USB serial adapter), and the line's timing:
//! how long a character and a frame take at the baud, and the silence that
//! ends a frame. The plant's driver waits that silence before each request
//! and counts the request's wire time into its deadline; `balloon-daq`,
//! serving on a pseudo-terminal (which has no baud), paces its answers by
//! the same arithmetic, so both sides time the line alike.

use super::SceneError;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// How the plant reaches the DAQ box.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// Modbus TCP to `plant.modbus.address`.
    #[default]
    Tcp,
    /// Modbus RTU on the serial line of `[plant.modbus.serial]`.
    Rtu,
}

impl Transport {
    /// Whether this is the default (TCP): then the key is left out of a
    /// scene written back, which stays as it was before RTU existed.
    pub fn is_tcp(&self) -> bool {
        *self == Self::Tcp
    }
}

/// A character's parity bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Parity {
    None,
    Even,
    Odd,
}

impl Parity {
    /// As the scene spells it.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Even => "even",
            Self::Odd => "odd",
        }
    }
}

/// The serial line's keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Serial {
    /// The device the plant opens (`/dev/ttyUSB0`, `/dev/ttyS1`, or the
    /// pseudo-terminal `balloon-daq --pty` links to).
    pub device: String,
    /// Bits per second.
    pub baud: u32,
    pub parity: Parity,
    /// 1 or 2.
    pub stop_bits: u8,
    /// The inter-frame silence, s; absent: the spec's 3.5 character times,
    /// and 1.75 ms above 19 200 baud.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub silence: Option<f64>,
}

impl Default for Serial {
    /// The Modbus serial line spec's default: 19 200 baud, even parity.
    fn default() -> Self {
        Self {
            device: "/dev/ttyUSB0".into(),
            baud: 19_200,
            parity: Parity::Even,
            stop_bits: 1,
            silence: None,
        }
    }
}

/// The spec's fixed inter-frame silence above 19 200 baud, s (3.5
/// characters would be too short a gap for a UART's timer to resolve).
const FIXED_SILENCE: f64 = 1.75e-3;

impl Serial {
    /// Bits on the wire per byte: start, 8 data, parity (if any), stop.
    pub fn bits_per_byte(&self) -> u32 {
        1 + 8 + u32::from(self.parity != Parity::None) + u32::from(self.stop_bits)
    }

    /// How long `bytes` take on the line, back to back.
    pub fn wire(&self, bytes: usize) -> Duration {
        let bits = bytes as f64 * f64::from(self.bits_per_byte());
        Duration::from_secs_f64(bits / f64::from(self.baud))
    }

    /// The silence that ends a frame: `silence`, or the spec's 3.5
    /// character times (1.75 ms above 19 200 baud).
    pub fn silence(&self) -> Duration {
        Duration::from_secs_f64(self.silence.unwrap_or(if self.baud > 19_200 {
            FIXED_SILENCE
        } else {
            3.5 * f64::from(self.bits_per_byte()) / f64::from(self.baud)
        }))
    }

    /// Check every key; the device is opened when the plant starts.
    pub(super) fn validate(&self) -> Result<(), SceneError> {
        if self.device.trim().is_empty() {
            return Err(SceneError::range(
                "plant.modbus.serial.device",
                "\"\"",
                "must be the path of a serial device, e.g. /dev/ttyUSB0",
            ));
        }
        if !(300..=4_000_000).contains(&self.baud) {
            return Err(SceneError::range(
                "plant.modbus.serial.baud",
                self.baud,
                "must be a whole number of bits per second in [300, 4000000]",
            ));
        }
        if !(1..=2).contains(&self.stop_bits) {
            return Err(SceneError::range(
                "plant.modbus.serial.stop_bits",
                self.stop_bits,
                "must be 1 or 2",
            ));
        }
        if let Some(s) = self.silence {
            if !(s.is_finite() && s > 0.0 && s <= 0.1) {
                return Err(SceneError::range(
                    "plant.modbus.serial.silence",
                    s,
                    "must lie in (0, 0.1] s (absent: 3.5 characters, 1.75 ms above 19200 baud)",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_times_characters_and_silences_as_the_spec_does() {
        let line = |baud, parity, stop_bits| Serial {
            baud,
            parity,
            stop_bits,
            ..Serial::default()
        };
        // 8N1: 10 bits; with parity or a second stop bit, 11.
        assert_eq!(line(9600, Parity::None, 1).bits_per_byte(), 10);
        assert_eq!(line(9600, Parity::Even, 1).bits_per_byte(), 11);
        assert_eq!(line(9600, Parity::None, 2).bits_per_byte(), 11);
        // 3.5 characters of 11 bits at 9600 baud: 4.01 ms; 1.75 ms above 19 200.
        assert!((line(9600, Parity::Even, 1).silence().as_secs_f64() - 3.5 * 11.0 / 9600.0).abs() < 1e-9);
        assert_eq!(line(115_200, Parity::None, 1).silence(), Duration::from_micros(1750));
        // Function 16 with two registers: 13 bytes, 1.13 ms at 115 200 8N1.
        assert_eq!(line(115_200, Parity::None, 1).wire(13).as_nanos(), 1_128_472);
    }

    #[test]
    fn every_key_is_checked_by_name() {
        for (bad, key) in [
            (
                Serial {
                    device: " ".into(),
                    ..Serial::default()
                },
                "plant.modbus.serial.device",
            ),
            (
                Serial {
                    baud: 0,
                    ..Serial::default()
                },
                "plant.modbus.serial.baud",
            ),
            (
                Serial {
                    stop_bits: 3,
                    ..Serial::default()
                },
                "plant.modbus.serial.stop_bits",
            ),
            (
                Serial {
                    silence: Some(0.0),
                    ..Serial::default()
                },
                "plant.modbus.serial.silence",
            ),
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
        assert!(Serial::default().validate().is_ok());
    }
}
