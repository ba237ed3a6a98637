//! `run.mcap` (`output.mcap = true`): the run for Foxglove and the MCAP
//! tools, on the [`channels`](super::channels) the live connection also uses.
//!
//! The tick thread only copies each message's numbers into a block
//! ([`Blocks`], as `trace.csv`'s rows); the file's writer thread prints the
//! JSON, compresses and writes. Each block the writer takes becomes one
//! chunk of its own, finished and flushed to the kernel before the next:
//! MCAP's streaming readers read a file up to its last complete chunk, so a
//! run killed part-way loses what a killed `trace.csv` loses (the block
//! being filled, and the blocks handed over that the writer had not picked
//! up yet, at most [`FLUSH_TICKS`](super::recorder) ticks and
//! [`WRITER_POLL`](super::blocks::WRITER_POLL) of writing), plus the
//! summary section and footer that a clean close writes (the index a
//! seeking reader uses, and the counts).
//!
//! The `mcap` crate is Foxglove's reference writer (the one its own SDK
//! uses). Chunks are LZ4-compressed on the writer thread: one of the two
//! compressions the MCAP format names, read by every MCAP reader. The other,
//! zstd (the `mcap` CLI's default), packs this JSON of full-precision
//! numbers tighter, 2.6:1 at level 1 against LZ4's 1.6:1 (fig4-ilc-g5's
//! 100 001 ticks: 9.6 MB against 15.8 MB), but its C library was the
//! longest unit of the release build, 74 s of a core (docs/build-profile.md);
//! LZ4's builds in a few seconds, and costs the writer 2.5 µs a message
//! against zstd's 3.0 (docs/foxglove.md).

use super::blocks::{Blocks, Sink};
use super::channels::{
    FaultMessage, LogClock, PoincareMessage, StateMessage, CHANNELS, MESSAGE_ENCODING, SCHEMA_ENCODING,
};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io;
use std::path::Path;

/// Messages in a block: one chunk of about 100 KiB of JSON.
pub const BLOCK_MESSAGES: usize = 512;

/// A message on its way to the writer.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    State(StateMessage),
    Poincare(PoincareMessage),
    Fault(FaultMessage),
    /// The summary, as summary.json prints it.
    Summary(Vec<u8>),
}

impl Message {
    /// Its channel's place in [`CHANNELS`].
    fn channel(&self) -> usize {
        match self {
            Message::State(_) => 0,
            Message::Poincare(_) => 1,
            Message::Fault(_) => 2,
            Message::Summary(_) => 3,
        }
    }
}

/// `run.mcap` while a run writes it.
pub struct McapFile {
    /// The messages with their log times (ns).
    blocks: Blocks<(Message, u64)>,
    clock: LogClock,
}

impl McapFile {
    /// Create `path` with its channels and schemas, and its writer thread;
    /// the messages are logged on `clock`.
    pub fn create(path: &Path, clock: LogClock) -> io::Result<Self> {
        // Unbuffered: the writer hands the file whole chunks (it builds each in
        // memory), and each block's chunk must reach the kernel at once.
        let file = File::create(path)?;
        let options = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("balloon ", env!("CARGO_PKG_VERSION")))
            // LZ4's default level, its fastest; on the writer thread itself
            // (LZ4 in the `mcap` crate has no threads of its own to compete
            // with the plant's tick for the cores).
            .compression(Some(mcap::Compression::Lz4))
            // Chunks end where blocks end (`Channels::write`), not by size.
            .chunk_size(None);
        let mut writer = options.create(file).map_err(mcap_error)?;
        let mut ids = [0; CHANNELS.len()];
        for (id, c) in ids.iter_mut().zip(CHANNELS) {
            let schema = writer
                .add_schema(c.schema_name, SCHEMA_ENCODING, c.schema.as_bytes())
                .map_err(mcap_error)?;
            *id = writer
                .add_channel(schema, c.topic, MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mcap_error)?;
        }
        let sink = Channels {
            writer,
            ids,
            sequence: [0; CHANNELS.len()],
            json: Vec::with_capacity(512),
        };
        Ok(Self {
            blocks: Blocks::spawn("run.mcap".into(), BLOCK_MESSAGES, sink)?,
            clock,
        })
    }

    /// Realtime: log on the wall clock from now, the run's start, at
    /// `ns_per_t0` nanoseconds of wall time per unit of `t`. Call before the
    /// first tick.
    pub fn start_wall_clock(&mut self, ns_per_t0: f64) {
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
        self.clock = LogClock::Wall {
            start_unix_ns: now.map_or(0, |d| d.as_nanos() as u64),
            ns_per_t0,
        };
    }

    /// Add a message about time `t` of the run (handing the block to the
    /// writer first if it is full).
    pub fn push(&mut self, message: Message, t: f64) -> io::Result<()> {
        let log_time = self.clock.at(t);
        self.blocks.room_for(1)?.push((message, log_time));
        Ok(())
    }

    /// Hand the messages so far to the writer, without waiting for it.
    pub fn hand_off(&mut self) -> io::Result<()> {
        self.blocks.hand_off()
    }

    /// Wait until every message so far is in a complete chunk in the file.
    pub fn flush(&mut self) -> io::Result<()> {
        self.blocks.flush()
    }

    /// Write the rest, then the summary section and the footer.
    pub fn close(&mut self) -> io::Result<()> {
        self.blocks.close()
    }
}

/// The writer thread's side: the MCAP writer and its channels.
struct Channels {
    writer: mcap::Writer<File>,
    /// Channel ids, in the order of [`CHANNELS`].
    ids: [u16; CHANNELS.len()],
    sequence: [u32; CHANNELS.len()],
    json: Vec<u8>,
}

impl Channels {
    fn message(&mut self, channel: usize, log_time: u64) -> io::Result<()> {
        let header = MessageHeader {
            channel_id: self.ids[channel],
            sequence: self.sequence[channel],
            log_time,
            publish_time: log_time,
        };
        self.sequence[channel] = self.sequence[channel].wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, &self.json)
            .map_err(mcap_error)
    }
}

impl Sink<(Message, u64)> for Channels {
    fn write(&mut self, block: &[(Message, u64)]) -> io::Result<()> {
        for (m, log_time) in block {
            self.json.clear();
            match m {
                Message::State(s) => s.print(&mut self.json)?,
                Message::Poincare(p) => p.print(&mut self.json)?,
                Message::Fault(f) => f.print(&mut self.json)?,
                Message::Summary(text) => self.json.extend_from_slice(text),
            }
            self.message(m.channel(), *log_time)?;
        }
        // One block, one chunk, in the kernel's hands before the next.
        self.writer.flush().map_err(mcap_error)
    }

    fn end(&mut self) -> io::Result<()> {
        self.writer.finish().map_err(mcap_error).map(drop)
    }
}

fn mcap_error(e: mcap::McapError) -> io::Error {
    match e {
        mcap::McapError::Io(e) => e,
        other => io::Error::other(other.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::channels::{FAULTS, POINCARE, STATE, SUMMARY};

    #[test]
    fn each_message_goes_to_its_channel() {
        let f = FaultMessage {
            t: 0.0,
            event: "fault-start",
            since: None,
            text: String::new(),
        };
        let cases = [
            (Message::State(StateMessage::of_telemetry(&open_loop_record())), STATE),
            (
                Message::Poincare(PoincareMessage::of(0, 0.0, &crate::model::State::new(1.0, 0.0))),
                POINCARE,
            ),
            (Message::Fault(f), FAULTS),
            (Message::Summary(Vec::new()), SUMMARY),
        ];
        for (m, c) in cases {
            assert_eq!(CHANNELS[m.channel()], c);
        }
    }

    fn open_loop_record() -> crate::wire::telemetry::RecordMsg {
        crate::wire::telemetry::RecordMsg {
            lambda1: 1.0,
            ..crate::wire::telemetry::RecordMsg::EMPTY
        }
    }
}
