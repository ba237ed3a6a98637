//! The box on Modbus RTU: the scene's registers served on the master of a
//! pseudo-terminal pair, whose slave the plant opens as its serial device
//! (`balloon-daq --pty LINK` makes LINK a symlink to it).
//!
//! The framing is the box's own, not tokio-modbus's RTU server: a pty has
//! no baud, so the box must pace the line itself, and that takes sleeps of
//! tens of microseconds, which tokio's timer (1 ms) cannot give. A request
//! is what comes until the line is silent for the inter-frame silence
//! (`Serial::silence`), as an RTU device frames it; one with a bad CRC or
//! for another unit is dropped, as on a bus. Its PDU becomes a tokio-modbus
//! `Request` for the TCP box's [`Service`], so the firmware and its
//! register map are the same whichever the transport.
//!
//! The wire is emulated from the scene's `[plant.modbus.serial]`: the
//! request is taken as arrived its wire time after its first byte (each
//! byte 10 or 11 bit times at the baud) plus the silence that ends it, then
//! the firmware reads its input, and the answer is held for its own wire
//! time before it is written whole. A round trip therefore takes what it
//! takes on a real line (less the line's own jitter): request bytes, a
//! silence, the answer's bytes; the plant adds the silence before its next
//! request.

use super::{EmulatorError, Options, Service};
use balloon_core::scene::Serial;
use balloon_plant::driver::modbus::rtu::{seal, sealed};
use serialport::{SerialPort, TTYPort};
use std::io::{self, Read, Write};
use std::path::Path;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_modbus::prelude::{ExceptionCode, Request, Response};
use tokio_modbus::server::Service as _;

/// Serve `service` as slave `unit` on a new pseudo-terminal, linked at
/// `options.pty`, until the process is stopped.
pub(super) fn serve(
    runtime: &tokio::runtime::Runtime,
    line: &Serial,
    unit: u8,
    options: &Options,
    service: Service,
) -> Result<(), EmulatorError> {
    let pty_error = |error: io::Error| EmulatorError::Pty {
        path: options.pty.clone().unwrap_or_default(),
        error,
    };
    let link = options.pty.as_deref().ok_or(EmulatorError::NoPty)?;
    // The box keeps the slave open (neither locked nor exclusive), so that
    // the master never hangs up between the plant's runs; the plant opens
    // it again by its path.
    let (mut master, slave) = TTYPort::pair().map_err(|e| pty_error(e.into()))?;
    let device = slave
        .name()
        .ok_or_else(|| pty_error(io::Error::other("the pseudo-terminal has no name")))?;
    link_to(link, Path::new(&device)).map_err(pty_error)?;
    if let Some(path) = &options.ready {
        std::fs::write(path, format!("{device}\n")).map_err(|error| EmulatorError::Ready {
            path: path.clone(),
            error,
        })?;
    }
    tracing::info!("DAQ box on {device} ({}), unit {unit}", link.display());
    loop {
        let (frame, arrived) = next_frame(&mut master, line.silence()).map_err(pty_error)?;
        // A frame with a bad CRC, for another unit or a broadcast: no answer.
        if frame.len() < 4 || !sealed(&frame) || frame[0] != unit {
            continue;
        }
        let pdu = &frame[1..frame.len() - 2];
        sleep_until(arrived + line.wire(frame.len()) + line.silence());
        let answered = match parse(pdu) {
            Ok(request) => runtime.block_on(service.call(request)),
            Err(e) => Err(e),
        };
        let answer = encode(unit, pdu[0], answered);
        std::thread::sleep(line.wire(answer.len()));
        master.write_all(&answer).map_err(pty_error)?;
    }
}

/// A [`Service`] for the one line (its `slow_every` counts this line's readings).
pub(super) fn service(requests: std::sync::mpsc::Sender<super::Op>, options: &Options) -> Service {
    Service {
        requests,
        slow_every: options.slow_every,
        slow_by: options.slow_by,
        readings: Arc::new(AtomicU64::new(0)),
    }
}

/// Make `link` a symlink to `device`, replacing an old symlink there (and
/// nothing else: a file at `link` is an error).
fn link_to(link: &Path, device: &Path) -> io::Result<()> {
    if link.symlink_metadata().is_ok_and(|m| m.file_type().is_symlink()) {
        std::fs::remove_file(link)?;
    }
    std::os::unix::fs::symlink(device, link)
}

fn sleep_until(at: Instant) {
    std::thread::sleep(at.saturating_duration_since(Instant::now()));
}

/// The next frame: the bytes up to a silence of `silence`, and when the
/// first came.
fn next_frame(master: &mut TTYPort, silence: Duration) -> io::Result<(Vec<u8>, Instant)> {
    let mut frame = vec![0u8; 256];
    master.set_timeout(Duration::from_secs(3600))?;
    let mut n = loop {
        match master.read(&mut frame) {
            Ok(n) if n > 0 => break n,
            Ok(_) => return Err(io::Error::new(io::ErrorKind::BrokenPipe, "the line hung up")),
            Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::Interrupted) => {}
            Err(e) => return Err(e),
        }
    };
    let arrived = Instant::now();
    master.set_timeout(silence)?;
    while n < frame.len() {
        match master.read(&mut frame[n..]) {
            Ok(0) => return Err(io::Error::new(io::ErrorKind::BrokenPipe, "the line hung up")),
            Ok(more) => n += more,
            Err(e) if e.kind() == io::ErrorKind::TimedOut => break,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    frame.truncate(n);
    Ok((frame, arrived))
}

/// A request's PDU (function code first) as tokio-modbus's request, or the
/// exception a device answers it with.
fn parse(pdu: &[u8]) -> Result<Request<'static>, ExceptionCode> {
    let word = |i: usize| {
        pdu.get(i..i + 2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .ok_or(ExceptionCode::IllegalDataValue)
    };
    // Registers from byte `at`, `count` of them after a byte count that must say so.
    let words = |at: usize, count: u16| {
        let data = pdu.get(at..).ok_or(ExceptionCode::IllegalDataValue)?;
        if data.len() != 2 * usize::from(count) || pdu[at - 1] as usize != data.len() {
            return Err(ExceptionCode::IllegalDataValue);
        }
        Ok(data
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect::<Vec<u16>>())
    };
    let fixed = |len: usize| {
        if pdu.len() == len {
            Ok(())
        } else {
            Err(ExceptionCode::IllegalDataValue)
        }
    };
    match pdu.first() {
        Some(3) => fixed(5).and(Ok(Request::ReadHoldingRegisters(word(1)?, word(3)?))),
        Some(4) => fixed(5).and(Ok(Request::ReadInputRegisters(word(1)?, word(3)?))),
        Some(6) => fixed(5).and(Ok(Request::WriteSingleRegister(word(1)?, word(3)?))),
        Some(16) => Ok(Request::WriteMultipleRegisters(word(1)?, words(6, word(3)?)?.into())),
        Some(23) => Ok(Request::ReadWriteMultipleRegisters(
            word(1)?,
            word(3)?,
            word(5)?,
            words(10, word(7)?)?.into(),
        )),
        _ => Err(ExceptionCode::IllegalFunction),
    }
}

/// The answer frame of unit `unit` to function `function`.
fn encode(unit: u8, function: u8, answered: Result<Response, ExceptionCode>) -> Vec<u8> {
    let be = |words: &[u16]| words.iter().flat_map(|w| w.to_be_bytes()).collect::<Vec<u8>>();
    let pdu = match answered {
        Ok(
            Response::ReadHoldingRegisters(words)
            | Response::ReadInputRegisters(words)
            | Response::ReadWriteMultipleRegisters(words),
        ) => {
            let data = be(&words);
            [vec![function, u8::try_from(data.len()).unwrap_or(u8::MAX)], data].concat()
        }
        Ok(Response::WriteMultipleRegisters(a, n) | Response::WriteSingleRegister(a, n)) => {
            [vec![function], be(&[a, n])].concat()
        }
        // The service answers only the requests above.
        Ok(_) => vec![function | 0x80, u8::from(ExceptionCode::ServerDeviceFailure)],
        Err(e) => vec![function | 0x80, u8::from(e)],
    };
    seal([vec![unit], pdu].concat())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_and_answers_encode_as_on_the_wire() {
        // Function 16: two registers from 1000, the float 2.5.
        let pdu = [16, 0x03, 0xE8, 0, 2, 4, 0x40, 0x20, 0, 0];
        assert_eq!(
            parse(&pdu),
            Ok(Request::WriteMultipleRegisters(1000, vec![0x4020, 0].into()))
        );
        // A byte count that is not twice the register count.
        assert_eq!(
            parse(&[16, 0x03, 0xE8, 0, 2, 3, 0x40, 0x20, 0]),
            Err(ExceptionCode::IllegalDataValue)
        );
        assert_eq!(
            parse(&[23, 0, 0, 0, 2, 0x03, 0xE8, 0, 1, 2, 0, 7]),
            Ok(Request::ReadWriteMultipleRegisters(0, 2, 1000, vec![7].into()))
        );
        assert_eq!(parse(&[3, 0, 0, 0]), Err(ExceptionCode::IllegalDataValue));
        assert_eq!(parse(&[5, 0, 0, 0xFF, 0]), Err(ExceptionCode::IllegalFunction));
        // `01 03 04 40 20 00 00` and its CRC; an exception is function | 0x80.
        let answer = encode(1, 3, Ok(Response::ReadHoldingRegisters(vec![0x4020, 0])));
        assert_eq!(answer[..7], [1, 3, 4, 0x40, 0x20, 0, 0]);
        assert!(sealed(&answer));
        let refused = encode(1, 3, Err(ExceptionCode::IllegalDataAddress));
        assert_eq!(refused[..3], [1, 0x83, 2]);
        assert_eq!(
            encode(1, 16, Ok(Response::WriteMultipleRegisters(1000, 2)))[..6],
            [1, 16, 0x03, 0xE8, 0, 2]
        );
    }
}
