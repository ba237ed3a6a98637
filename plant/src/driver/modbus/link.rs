//! One Modbus TCP connection, request by request, each within a deadline:
//! the frames are rmodbus's (built and checked there), the socket is std's,
//! so no runtime sits in the plant. An answer that comes after its request
//! timed out is recognised by its transaction id and skipped, so the
//! connection never falls one answer behind.

use balloon_core::scene::RegisterKind;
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
pub enum LinkError {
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

/// A connection to `address`, unit `unit`.
pub struct Link {
    stream: TcpStream,
    unit: u8,
    next_id: u16,
    timeout: Duration,
    /// A timeout cut an answer in the middle: the stream is out of frame
    /// and the link must be connected again.
    broken: bool,
    pub address: SocketAddr,
}

impl Link {
    /// Resolve `address` (host:port) and connect within `timeout`.
    pub fn connect(address: &str, unit: u8, timeout: Duration) -> Result<Self, LinkError> {
        let addrs: Vec<SocketAddr> = address.to_socket_addrs().map_err(LinkError::Lost)?.collect();
        let mut last = io::Error::new(io::ErrorKind::NotFound, "the host has no address");
        for a in addrs {
            match TcpStream::connect_timeout(&a, timeout) {
                Ok(stream) => {
                    stream.set_nodelay(true).map_err(LinkError::Lost)?;
                    return Ok(Self {
                        stream,
                        unit,
                        next_id: 1,
                        timeout,
                        broken: false,
                        address: a,
                    });
                }
                Err(e) => last = e,
            }
        }
        Err(match last.kind() {
            io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock => LinkError::Timeout(timeout),
            _ => LinkError::Lost(last),
        })
    }

    /// How long each request may take from now on.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    /// Whether a timeout left the stream out of frame (connect again).
    pub fn broken(&self) -> bool {
        self.broken
    }

    fn request(&mut self) -> ModbusRequest {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        ModbusRequest::new_tcp_udp(self.unit, id)
    }

    /// Read `count` registers from `register` of table `kind`.
    pub fn read(&mut self, kind: RegisterKind, register: u16, count: u16) -> Result<Vec<u16>, LinkError> {
        let mut req = self.request();
        let mut frame = Vec::new();
        let built = match kind {
            RegisterKind::Holding => req.generate_get_holdings(register, count, &mut frame),
            RegisterKind::Input => req.generate_get_inputs(register, count, &mut frame),
        };
        built.map_err(|e| LinkError::Refused(format!("{e:?}")))?;
        let answer = self.exchange(&req, &frame)?;
        let mut words = Vec::new();
        req.parse_u16(&answer, &mut words)
            .map_err(|e| LinkError::Refused(format!("{e:?}")))?;
        if words.len() != usize::from(count) {
            return Err(LinkError::Refused(format!(
                "{} registers for {count} asked",
                words.len()
            )));
        }
        Ok(words)
    }

    /// Write `words` to the holding registers from `register` (function 16,
    /// which LabJack applies atomically to a 32-bit value).
    pub fn write(&mut self, register: u16, words: &[u16]) -> Result<(), LinkError> {
        let mut req = self.request();
        let mut frame = Vec::new();
        req.generate_set_holdings_bulk(register, words, &mut frame)
            .map_err(|e| LinkError::Refused(format!("{e:?}")))?;
        let answer = self.exchange(&req, &frame)?;
        req.parse_ok(&answer).map_err(|e| LinkError::Refused(format!("{e:?}")))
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
    ) -> Result<Vec<u16>, LinkError> {
        let req = self.request();
        let pdu_len = 10 + 2 * words.len();
        let mut frame = Vec::with_capacity(7 + pdu_len);
        frame.extend(req.tr_id.to_be_bytes());
        frame.extend([0, 0]);
        frame.extend(u16::try_from(1 + pdu_len).unwrap_or(u16::MAX).to_be_bytes());
        frame.push(self.unit);
        frame.push(READ_WRITE_MULTIPLE);
        frame.extend(read_at.to_be_bytes());
        frame.extend(count.to_be_bytes());
        frame.extend(write_at.to_be_bytes());
        frame.extend(u16::try_from(words.len()).unwrap_or(u16::MAX).to_be_bytes());
        frame.push(u8::try_from(2 * words.len()).unwrap_or(u8::MAX));
        for w in words {
            frame.extend(w.to_be_bytes());
        }
        let answer = self.exchange(&req, &frame)?;
        // MBAP (7 bytes), function, then a byte count and the registers, or
        // function | 0x80 and an exception code.
        match answer.get(7..) {
            Some([f, code, ..]) if *f == READ_WRITE_MULTIPLE | 0x80 => Err(LinkError::Refused(format!(
                "exception {code} ({}) to function 23",
                exception(*code)
            ))),
            Some([f, n, data @ ..]) if *f == READ_WRITE_MULTIPLE && usize::from(*n) == data.len() => {
                let words: Vec<u16> = data.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
                if words.len() == usize::from(count) {
                    Ok(words)
                } else {
                    Err(LinkError::Refused(format!(
                        "{} registers for {count} asked",
                        words.len()
                    )))
                }
            }
            _ => Err(LinkError::Refused("a malformed answer to function 23".into())),
        }
    }

    /// Send `frame` and read frames until the one answering `req` (older
    /// answers are dropped), all within the timeout.
    fn exchange(&mut self, req: &ModbusRequest, frame: &[u8]) -> Result<Vec<u8>, LinkError> {
        let deadline = Instant::now() + self.timeout;
        self.stream.write_all(frame).map_err(LinkError::Lost)?;
        loop {
            let mut head = [0u8; 6];
            self.read_exact(&mut head, deadline, false)?;
            let len = guess_response_frame_len(&head, ModbusProto::TcpUdp).map_err(|e| {
                self.broken = true;
                LinkError::Refused(format!("{e:?}"))
            })?;
            let mut answer = vec![0u8; usize::from(len)];
            answer[..6].copy_from_slice(&head);
            self.read_exact(&mut answer[6..], deadline, true)?;
            if u16::from_be_bytes([answer[0], answer[1]]) == req.tr_id {
                return Ok(answer);
            }
        }
    }

    /// Fill `buf` before `deadline`; `in_frame` says a frame's first bytes
    /// were read already, so that a timeout now leaves the stream broken.
    fn read_exact(&mut self, mut buf: &mut [u8], deadline: Instant, in_frame: bool) -> Result<(), LinkError> {
        let whole = buf.len();
        while !buf.is_empty() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.broken |= in_frame || buf.len() < whole;
                return Err(LinkError::Timeout(self.timeout));
            }
            self.stream.set_read_timeout(Some(left)).map_err(LinkError::Lost)?;
            match self.stream.read(buf) {
                Ok(0) => {
                    return Err(LinkError::Lost(io::Error::new(
                        io::ErrorKind::ConnectionAborted,
                        "the device closed the connection",
                    )))
                }
                Ok(n) => buf = &mut buf[n..],
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {
                    self.broken |= in_frame || buf.len() < whole;
                    return Err(LinkError::Timeout(self.timeout));
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(LinkError::Lost(e)),
            }
        }
        Ok(())
    }
}
