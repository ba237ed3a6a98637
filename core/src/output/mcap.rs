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
//! uses). Chunks are zstd-compressed (MCAP's default, read by every MCAP
//! reader) on the writer thread.

use super::blocks::{Blocks, Sink};
use super::channels::{
    FaultMessage, PoincareMessage, StateMessage, CHANNELS, FAULTS, MESSAGE_ENCODING, POINCARE, SCHEMA_ENCODING, STATE,
    SUMMARY,
};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io;
use std::path::Path;

/// zstd level 1, its fastest strategy: against the default 3, a fifth less
/// of the writer's CPU and a file 7 % smaller (full-precision numbers in
/// JSON compress about 1.6:1 at any level).
const LEVEL: u32 = 1;

/// Messages in a block: one chunk of about 100 KiB of JSON.
pub const BLOCK_MESSAGES: usize = 512;

/// A message on its way to the writer, with its log time (ns).
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    State(StateMessage, u64),
    Poincare(PoincareMessage, u64),
    Fault(FaultMessage, u64),
    /// The summary, as summary.json prints it.
    Summary(Vec<u8>, u64),
}

/// `run.mcap` while a run writes it.
pub struct McapFile {
    blocks: Blocks<Message>,
}

impl McapFile {
    /// Create `path` with its channels and schemas, and its writer thread.
    pub fn create(path: &Path) -> io::Result<Self> {
        // Unbuffered: the writer hands the file whole chunks (it builds each in
        // memory), and each block's chunk must reach the kernel at once.
        let file = File::create(path)?;
        let options = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("balloon ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            // On the writer thread itself: the crate's default, a thread per
            // core, would compete with the plant's tick for the cores.
            .compression_threads(0)
            .compression_level(LEVEL)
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
        })
    }

    /// Add a message (handing the block to the writer first if it is full).
    pub fn push(&mut self, message: Message) -> io::Result<()> {
        self.blocks.room_for(1)?.push(message);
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

/// A channel's place in [`CHANNELS`].
fn index(topic: &str) -> usize {
    CHANNELS.iter().position(|c| c.topic == topic).unwrap_or_default()
}

impl Sink<Message> for Channels {
    fn write(&mut self, block: &[Message]) -> io::Result<()> {
        for m in block {
            self.json.clear();
            let (channel, log_time) = match m {
                Message::State(s, at) => (index(STATE.topic), print(&mut self.json, s, *at)?),
                Message::Poincare(p, at) => (index(POINCARE.topic), print(&mut self.json, p, *at)?),
                Message::Fault(f, at) => (index(FAULTS.topic), print(&mut self.json, f, *at)?),
                Message::Summary(text, at) => {
                    self.json.extend_from_slice(text);
                    (index(SUMMARY.topic), *at)
                }
            };
            self.message(channel, log_time)?;
        }
        // One block, one chunk, in the kernel's hands before the next.
        self.writer.flush().map_err(mcap_error)
    }

    fn end(&mut self) -> io::Result<()> {
        self.writer.finish().map_err(mcap_error).map(drop)
    }
}

fn print(json: &mut Vec<u8>, message: &impl serde::Serialize, log_time: u64) -> io::Result<u64> {
    serde_json::to_writer(&mut *json, message).map_err(io::Error::other)?;
    Ok(log_time)
}

fn mcap_error(e: mcap::McapError) -> io::Error {
    match e {
        mcap::McapError::Io(e) => e,
        other => io::Error::other(other.to_string()),
    }
}
