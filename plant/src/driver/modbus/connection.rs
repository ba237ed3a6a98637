//! One Modbus connection, request by request, each within a deadline:
//! the frames are rmodbus's (built and checked there), the transport a
//! choice of the scene's (`plant.modbus.transport`): a TCP socket (std's)
//! or a serial line (`rtu.rs`, serialport's), so no runtime sits in the
//! plant. On TCP an answer that comes after its request timed out is
//! recognised by its transaction id and skipped, so the connection never
//! falls one answer behind; RTU has no transaction id, and waits a late
//! answer out instead (`rtu.rs`).

use super::rtu;
use balloon_core::scene::{Modbus, RegisterKind};
use rmodbus::client::ModbusRequest;
use rmodbus::{guess_response_frame_len, ModbusProto};
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

/// Modbus's "read/write multiple registers".
const READ_WRITE_MULTIPLE: u8 = 0x17;

/// The name of a Modbus exception code, as rmodbus spells those it parses.
fn exception(code: u8) -> &'static str {
    match code {
        1 => "IllegalFunction",
        2 => "IllegalDataAddress",
        3 => "IllegalDataValue",
        4 => "ServerDeviceFailure",
        _ => "unknown",
    }
}

/// Why a request failed.
#[derive(Debug, thiserror::Error)]
pub enum ConnectionError {
    /// No (whole) answer within the timeout.
    #[error("no answer within {0:?}")]
    Timeout(Duration),
    /// The connection is gone (refused, reset, closed by the device).
    #[error("{0}")]
    Lost(io::Error),
    /// The device answered with an exception or a frame that is not Modbus.
    #[error("the device refused: {0}")]
    Refused(String),
}

/// What the frames travel on.
enum Wire {
    Tcp(Tcp),
    Rtu(rtu::Port),
}

/// A connection to the box of `[plant.modbus]`, unit `unit`.
pub struct Connection {
    wire: Wire,
    unit: u8,
    timeout: Duration,
    /// Where a TCP connection connects again.
    address: String,
}

impl Connection {
    /// Connect to the box within `timeout`: resolve `cfg.address`
    /// (host:port) and connect, or open the serial line of RTU.
    pub fn connect(cfg: &Modbus, timeout: Duration) -> Result<Self, ConnectionError> {
        let wire = match cfg.line() {
            Some(line) => Wire::Rtu(rtu::Port::open(&line, cfg.unit)?),
            None => Wire::Tcp(Tcp::connect(&cfg.address, timeout)?),
        };
        Ok(Self {
            wire,
            unit: cfg.unit,
            timeout,
            address: cfg.address.clone(),
        })
    }

    /// Get back in step after a timeout: TCP connects again (the late
    /// answer may still come, and some servers, pymodbus, then stamp two
    /// answers with the newer transaction id: only a new connection is
    /// surely in step); RTU's next request waits the late answer out.
    pub fn recover(&mut self) -> Result<(), ConnectionError> {
        if let Wire::Tcp(_) = self.wire {
            self.wire = Wire::Tcp(Tcp::connect(&self.address, self.timeout)?);
        }
        Ok(())
    }

    /// When the box took a reading of `registers` whose request went out
    /// at `sent` and was answered at `answered`, as the exchange alone
    /// tells it. On a network, the middle of the round trip (the box reads
    /// its input when the request arrives). On a serial line, just before
    /// its answer went out: a slave reads once the request's last byte and
    /// the silence after it are in, and then sends, so only the answer's
    /// bytes on the wire (function 3 or 23: 5 + 2 a register) come after the
    /// reading; the middle of the round trip put the reading 1.1–1.7 ms
    /// early at 115 200 baud, and the sensed error 0.4–0.5 % of A below the
    /// balloon's.
    pub fn taken(&self, registers: usize, sent: Instant, answered: Instant) -> Instant {
        match &self.wire {
            Wire::Rtu(p) => answered
                .checked_sub(p.wire(5 + 2 * registers))
                .unwrap_or(sent)
                .max(sent),
            Wire::Tcp(_) => sent + answered.saturating_duration_since(sent) / 2,
        }
    }

    /// How long each request may take from now on.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    /// Whether a timeout left a TCP stream out of frame (connect again; a
    /// serial line waits the rest out on its next request instead).
    pub fn broken(&self) -> bool {
        matches!(&self.wire, Wire::Tcp(t) if t.broken)
    }

    fn request(&mut self) -> ModbusRequest {
        match &mut self.wire {
            Wire::Tcp(t) => {
                let id = t.next_id;
                t.next_id = t.next_id.wrapping_add(1).max(1);
                ModbusRequest::new_tcp_udp(self.unit, id)
            }
            Wire::Rtu(_) => ModbusRequest::new(self.unit, ModbusProto::Rtu),
        }
    }

    /// Read `count` registers from `register` of table `kind`.
    pub fn read(&mut self, kind: RegisterKind, register: u16, count: u16) -> Result<Vec<u16>, ConnectionError> {
        let mut req = self.request();
        let mut frame = Vec::new();
        let built = match kind {
            RegisterKind::Holding => req.generate_get_holdings(register, count, &mut frame),
            RegisterKind::Input => req.generate_get_inputs(register, count, &mut frame),
        };
        built.map_err(|e| ConnectionError::Refused(format!("{e:?}")))?;
        let answer = self.exchange(&req, &frame)?;
        let mut words = Vec::new();
        req.parse_u16(&answer, &mut words)
            .map_err(|e| ConnectionError::Refused(format!("{e:?}")))?;
        if words.len() != usize::from(count) {
            return Err(ConnectionError::Refused(format!(
                "{} registers for {count} asked",
                words.len()
            )));
        }
        Ok(words)
    }

    /// Write `words` to the holding registers from `register` (function 16,
    /// which LabJack applies atomically to a 32-bit value).
    pub fn write(&mut self, register: u16, words: &[u16]) -> Result<(), ConnectionError> {
        let mut req = self.request();
        let mut frame = Vec::new();
        req.generate_set_holdings_bulk(register, words, &mut frame)
            .map_err(|e| ConnectionError::Refused(format!("{e:?}")))?;
        let answer = self.exchange(&req, &frame)?;
        req.parse_ok(&answer)
            .map_err(|e| ConnectionError::Refused(format!("{e:?}")))
    }

    /// Write `words` to the holding registers from `write_at` and read
    /// `count` holding registers from `read_at`, in one request (function
    /// 23, the write done first). rmodbus has no builder for it: the frame
    /// is laid out here, the answer checked as rmodbus checks its own.
    pub fn write_read(
        &mut self,
        write_at: u16,
        words: &[u16],
        read_at: u16,
        count: u16,
    ) -> Result<Vec<u16>, ConnectionError> {
        let req = self.request();
        let mut pdu = Vec::with_capacity(10 + 2 * words.len());
        pdu.push(READ_WRITE_MULTIPLE);
        pdu.extend(read_at.to_be_bytes());
        pdu.extend(count.to_be_bytes());
        pdu.extend(write_at.to_be_bytes());
        pdu.extend(u16::try_from(words.len()).unwrap_or(u16::MAX).to_be_bytes());
        pdu.push(u8::try_from(2 * words.len()).unwrap_or(u8::MAX));
        for w in words {
            pdu.extend(w.to_be_bytes());
        }
        let frame = match self.wire {
            // MBAP: transaction id, protocol 0, length, unit.
            Wire::Tcp(_) => {
                let mut frame = Vec::with_capacity(7 + pdu.len());
                frame.extend(req.tr_id.to_be_bytes());
                frame.extend([0, 0]);
                frame.extend(u16::try_from(1 + pdu.len()).unwrap_or(u16::MAX).to_be_bytes());
                frame.push(self.unit);
                frame.extend(pdu);
                frame
            }
            Wire::Rtu(_) => rtu::seal([vec![self.unit], pdu].concat()),
        };
        let answer = self.exchange(&req, &frame)?;
        // After the MBAP (7 bytes) or the unit (1; the CRC, 2, at the end,
        // checked by the line): function, then a byte count and the
        // registers, or function | 0x80 and an exception code.
        let pdu = match self.wire {
            Wire::Tcp(_) => answer.get(7..),
            Wire::Rtu(_) => answer.get(1..answer.len().saturating_sub(2)),
        };
        match pdu {
            Some([f, code, ..]) if *f == READ_WRITE_MULTIPLE | 0x80 => Err(ConnectionError::Refused(format!(
                "exception {code} ({}) to function 23",
                exception(*code)
            ))),
            Some([f, n, data @ ..]) if *f == READ_WRITE_MULTIPLE && usize::from(*n) == data.len() => {
                let words: Vec<u16> = data.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
                if words.len() == usize::from(count) {
                    Ok(words)
                } else {
                    Err(ConnectionError::Refused(format!(
                        "{} registers for {count} asked",
                        words.len()
                    )))
                }
            }
            _ => Err(ConnectionError::Refused("a malformed answer to function 23".into())),
        }
    }

    /// Send `frame` and read the answer to `req`, within the timeout.
    fn exchange(&mut self, req: &ModbusRequest, frame: &[u8]) -> Result<Vec<u8>, ConnectionError> {
        match &mut self.wire {
            Wire::Tcp(t) => t.exchange(req.tr_id, frame, self.timeout),
            Wire::Rtu(p) => p.exchange(frame, self.timeout),
        }
    }
}

/// A Modbus TCP connection.
struct Tcp {
    stream: TcpStream,
    next_id: u16,
    /// A timeout cut an answer in the middle: the stream is out of frame
    /// and the connection must be made again.
    broken: bool,
}

impl Tcp {
    /// Resolve `address` (host:port) and connect within `timeout`.
    fn connect(address: &str, timeout: Duration) -> Result<Self, ConnectionError> {
        let addrs: Vec<SocketAddr> = address.to_socket_addrs().map_err(ConnectionError::Lost)?.collect();
        let mut last = io::Error::new(io::ErrorKind::NotFound, "the host has no address");
        for a in addrs {
            match TcpStream::connect_timeout(&a, timeout) {
                Ok(stream) => {
                    stream.set_nodelay(true).map_err(ConnectionError::Lost)?;
                    return Ok(Self {
                        stream,
                        next_id: 1,
                        broken: false,
                    });
                }
                Err(e) => last = e,
            }
        }
        Err(match last.kind() {
            io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock => ConnectionError::Timeout(timeout),
            _ => ConnectionError::Lost(last),
        })
    }

    /// Send `frame` and read frames until the one with transaction id
    /// `tr_id` (older answers are dropped), all within `timeout`.
    fn exchange(&mut self, tr_id: u16, frame: &[u8], timeout: Duration) -> Result<Vec<u8>, ConnectionError> {
        let deadline = Instant::now() + timeout;
        self.stream.write_all(frame).map_err(ConnectionError::Lost)?;
        loop {
            let mut head = [0u8; 6];
            self.read_exact(&mut head, deadline, timeout, false)?;
            let len = guess_response_frame_len(&head, ModbusProto::TcpUdp).map_err(|e| {
                self.broken = true;
                ConnectionError::Refused(format!("{e:?}"))
            })?;
            let mut answer = vec![0u8; usize::from(len)];
            answer[..6].copy_from_slice(&head);
            self.read_exact(&mut answer[6..], deadline, timeout, true)?;
            if u16::from_be_bytes([answer[0], answer[1]]) == tr_id {
                return Ok(answer);
            }
        }
    }

    /// Fill `buf` before `deadline`; `in_frame` says a frame's first bytes
    /// were read already, so that a timeout now leaves the stream broken.
    fn read_exact(
        &mut self,
        mut buf: &mut [u8],
        deadline: Instant,
        timeout: Duration,
        in_frame: bool,
    ) -> Result<(), ConnectionError> {
        let whole = buf.len();
        while !buf.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.broken |= in_frame || buf.len() < whole;
                return Err(ConnectionError::Timeout(timeout));
            }
            self.stream
                .set_read_timeout(Some(left))
                .map_err(ConnectionError::Lost)?;
            match self.stream.read(buf) {
                Ok(0) => {
                    return Err(ConnectionError::Lost(io::Error::new(
                        io::ErrorKind::ConnectionAborted,
                        "the device closed the connection",
                    )))
                }
                Ok(n) => buf = &mut buf[n..],
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {
                    self.broken |= in_frame || buf.len() < whole;
                    return Err(ConnectionError::Timeout(timeout));
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(ConnectionError::Lost(e)),
            }
        }
        Ok(())
    }
}
