//! Modbus RTU on a serial line: the transport of `plant.modbus.transport =
//! "rtu"`. A frame is the unit (slave address), the PDU and a CRC-16; the
//! line has no transaction id and no connection, so what keeps the master in
//! step is the line's timing:
//!
//! - each request waits for the inter-frame silence after the last frame
//!   (`Serial::silence`), then drops whatever came in meanwhile (a late
//!   answer, noise), so that no old byte is read as part of its answer;
//! - the request's own time at the baud is part of the round trip: the
//!   deadline is the request's last byte on the wire plus the timeout;
//! - an answer cut by a timeout may still come: the next request first waits
//!   until the line has been quiet for a whole timeout, discarding it.
//!
//! The port is `serialport`'s (blocking, no runtime); the frames of
//! functions 3, 4 and 16 are rmodbus's (which checks their CRC again), and
//! function 23's are laid out by the connection with [`crc16`].

use super::ConnectionError;
use balloon_core::scene::{Parity, Serial};
use serialport::{ClearBuffer, DataBits, FlowControl, SerialPort, StopBits, TTYPort};
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

/// The Modbus CRC-16 (polynomial 0xA001 reflected, initial 0xFFFF), sent low
/// byte first.
pub fn crc16(bytes: &[u8]) -> u16 {
    bytes.iter().fold(0xFFFF, |crc, &b| {
        (0..8).fold(
            crc ^ u16::from(b),
            |c, _| if c & 1 == 0 { c >> 1 } else { (c >> 1) ^ 0xA001 },
        )
    })
}

/// `frame` with its CRC appended.
pub fn seal(mut frame: Vec<u8>) -> Vec<u8> {
    let crc = crc16(&frame);
    frame.extend(crc.to_le_bytes());
    frame
}

/// Whether `frame` ends in the CRC of what precedes it.
pub fn sealed(frame: &[u8]) -> bool {
    match frame.len().checked_sub(2) {
        Some(n) if n > 0 => crc16(&frame[..n]).to_le_bytes() == frame[n..],
        _ => false,
    }
}

/// An answer's length from its first three bytes (unit, function, then the
/// byte count or the exception code), for the functions the driver sends.
fn answer_len(head: [u8; 3]) -> Option<usize> {
    match head[1] {
        f if f & 0x80 != 0 => Some(5),
        3 | 4 | 23 => Some(5 + usize::from(head[2])),
        6 | 16 => Some(8),
        _ => None,
    }
}

/// An open serial line to one slave.
pub struct Port {
    port: TTYPort,
    line: Serial,
    unit: u8,
    /// When the line last fell quiet (the end of the last answer).
    quiet: Instant,
    /// A timeout cut an answer, which may still come: wait it out first.
    stale: bool,
}

impl Port {
    /// Open `line.device` at the line's baud, parity and stop bits (8 data
    /// bits, no flow control, as the Modbus serial spec has it).
    pub fn open(line: &Serial, unit: u8) -> Result<Self, ConnectionError> {
        let port = serialport::new(&line.device, line.baud)
            .data_bits(DataBits::Eight)
            .parity(match line.parity {
                Parity::None => serialport::Parity::None,
                Parity::Even => serialport::Parity::Even,
                Parity::Odd => serialport::Parity::Odd,
            })
            .stop_bits(if line.stop_bits == 2 {
                StopBits::Two
            } else {
                StopBits::One
            })
            .flow_control(FlowControl::None)
            .open_native()
            .map_err(|e| ConnectionError::Lost(e.into()))?;
        Ok(Self {
            port,
            line: line.clone(),
            unit,
            quiet: Instant::now(),
            stale: false,
        })
    }

    /// How long `bytes` take on the line.
    pub fn wire(&self, bytes: usize) -> Duration {
        self.line.wire(bytes)
    }

    /// Send `frame` (sealed) and read the answer, CRC and unit checked.
    pub fn exchange(&mut self, frame: &[u8], timeout: Duration) -> Result<Vec<u8>, ConnectionError> {
        if self.stale {
            self.wait_out(timeout)?;
        }
        std::thread::sleep((self.quiet + self.line.silence()).saturating_duration_since(Instant::now()));
        self.port
            .clear(ClearBuffer::Input)
            .map_err(|e| ConnectionError::Lost(e.into()))?;
        self.port.write_all(frame).map_err(ConnectionError::Lost)?;
        let deadline = Instant::now() + self.line.wire(frame.len()) + timeout;
        let mut head = [0u8; 3];
        self.read_exact(&mut head, deadline, timeout)?;
        let Some(len) = answer_len(head) else {
            self.stale = true;
            return Err(ConnectionError::Refused(format!("an answer with function {}", head[1])));
        };
        let mut answer = vec![0u8; len];
        answer[..3].copy_from_slice(&head);
        self.read_exact(&mut answer[3..], deadline, timeout)?;
        self.quiet = Instant::now();
        if !sealed(&answer) {
            self.stale = true;
            return Err(ConnectionError::Refused("an answer with a bad CRC".into()));
        }
        if answer[0] != self.unit {
            return Err(ConnectionError::Refused(format!(
                "an answer from unit {} to a request to unit {}",
                answer[0], self.unit
            )));
        }
        Ok(answer)
    }

    /// Fill `buf` before `deadline`; a timeout leaves the line stale.
    fn read_exact(&mut self, mut buf: &mut [u8], deadline: Instant, timeout: Duration) -> Result<(), ConnectionError> {
        while !buf.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.stale = true;
                return Err(ConnectionError::Timeout(timeout));
            }
            self.port
                .set_timeout(left)
                .map_err(|e| ConnectionError::Lost(e.into()))?;
            match self.port.read(buf) {
                Ok(0) => return Err(ConnectionError::Lost(hung_up())),
                Ok(n) => buf = &mut buf[n..],
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    self.stale = true;
                    return Err(ConnectionError::Timeout(timeout));
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(ConnectionError::Lost(failed(e))),
            }
        }
        Ok(())
    }

    /// Discard what comes until the line has been quiet for `quiet_for`: a
    /// late answer. A line that never falls quiet (ten times as long) is
    /// not one a request can be sent on.
    fn wait_out(&mut self, quiet_for: Duration) -> Result<(), ConnectionError> {
        let give_up = Instant::now() + quiet_for * 10;
        let mut sink = [0u8; 256];
        self.port
            .set_timeout(quiet_for)
            .map_err(|e| ConnectionError::Lost(e.into()))?;
        loop {
            match self.port.read(&mut sink) {
                Ok(0) => return Err(ConnectionError::Lost(hung_up())),
                Ok(_) if Instant::now() > give_up => {
                    return Err(ConnectionError::Lost(io::Error::other(format!(
                        "the line did not fall quiet for {quiet_for:?} in {:?}",
                        quiet_for * 10
                    ))))
                }
                Ok(_) => {}
                Err(e) if e.kind() == io::ErrorKind::TimedOut => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(ConnectionError::Lost(failed(e))),
            }
        }
        self.stale = false;
        self.quiet = Instant::now();
        Ok(())
    }
}

/// The other end of the line is gone (a USB adapter unplugged, the
/// pseudo-terminal's box ended).
fn hung_up() -> io::Error {
    io::Error::new(io::ErrorKind::BrokenPipe, "the serial line hung up")
}

/// A read that failed otherwise: a hangup, or the port's own error (an
/// unplugged adapter or a closed pseudo-terminal is an I/O error), said so.
fn failed(e: io::Error) -> io::Error {
    match e.kind() {
        io::ErrorKind::BrokenPipe => hung_up(),
        kind => io::Error::new(kind, format!("the serial line failed ({e}): hung up or unplugged?")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crc_is_the_specs() {
        // Unit 1, function 3, 2 registers from 0: the widely quoted frame
        // `01 03 00 00 00 02 C4 0B` (CRC 0x0BC4, low byte first).
        let frame = seal(vec![0x01, 0x03, 0x00, 0x00, 0x00, 0x02]);
        assert_eq!(frame[6..], [0xC4, 0x0B]);
        assert!(sealed(&frame));
        let mut bad = frame.clone();
        bad[3] ^= 1;
        assert!(!sealed(&bad));
        assert!(!sealed(&[0x01]));
    }

    #[test]
    fn answers_are_measured_from_their_head() {
        assert_eq!(answer_len([1, 3, 4]), Some(9));
        assert_eq!(answer_len([1, 23, 4]), Some(9));
        assert_eq!(answer_len([1, 16, 0]), Some(8));
        assert_eq!(answer_len([1, 0x83, 2]), Some(5));
        assert_eq!(answer_len([1, 5, 0]), None);
    }
}
