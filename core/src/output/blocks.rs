//! Files written by a thread of their own, fed in blocks: the thread that
//! builds the records (the plant's tick) makes no `write(2)`, and in the
//! steady state no system call at all, for them. [`CsvFile`](super::CsvFile)
//! feeds one with text rows, [`McapFile`](super::McapFile) with messages.
//!
//! Records are appended whole to a block of at most a given size; a block
//! that has no room for the next record, and on [`Blocks::hand_off`] the
//! partial one, goes to the file's writer thread, which owns the file and
//! hands each block to its [`Sink`]. A block only ever holds whole records,
//! so a sink only ever writes whole ones: a process killed outright
//! (SIGKILL) leaves every record it wrote complete, never half of one. What
//! is lost is what the kernel had not been given yet: the block being
//! filled, and the blocks handed over that the writer had not picked up (it
//! looks every [`WRITER_POLL`]).
//!
//! The hand-off is two wait-free single-producer single-consumer rings from
//! the `rtrb` crate: full blocks to the writer, written ones back, so the
//! steady state allocates nothing. `rtrb` rather than
//! `std::sync::mpsc::sync_channel` (or `crossbeam-channel`, which std's is
//! built from): their send takes a mutex to wake a sleeping receiver, so the
//! tick thread could wait on the writer's lock; a push on an `rtrb` ring is a
//! few atomic operations, it has no dependencies, and it is made for this (a
//! realtime thread feeding a non-realtime one). Handing a block over makes
//! no system call at all: the writer is not woken for it, it looks at its
//! ring every [`WRITER_POLL`] by itself. (Waking it per block with
//! `Thread::unpark`, a futex wake, measured a worse p99.9 for the row
//! builder: the woken writer can take the CPU from the tick thread right
//! then.) Only the cold paths wake it: a flush, the end, and waiting for it.
//!
//! When the writer falls behind (the disk stalls), up to [`BLOCKS`] blocks
//! wait for it; only when all of them are full does the thread building
//! records wait for the writer to give one back (logged once). At the
//! plant's heaviest recording (a trace row of about 130 bytes every tick at
//! 16 kHz) that is a disk stalled for about a second. Dropping records would
//! break the trace, and growing without bound would break a daemon that runs
//! for days: waiting is the only choice that keeps every record in bounded
//! memory, and the bound makes it the rare one.
//!
//! The writer stops at its first error; the error is returned by the next
//! call that adds or hands over records, by [`Blocks::flush`] and
//! [`Blocks::close`], and by every one after.

use std::io;
use std::thread::{self, JoinHandle};
use std::time::Duration;

use nix::sys::signal::{SigSet, SigmaskHow, Signal};
use rtrb::{Consumer, Producer, RingBuffer};

/// Blocks a file may have at most: the one being filled and those waiting
/// for, or being written by, the writer.
pub const BLOCKS: usize = 32;

/// How often the writer looks for blocks to write: far sooner than the
/// blocks can fill up (2 MiB at a few MB/s of rows), and 100 wake-ups a
/// second of next to nothing while there are none.
pub const WRITER_POLL: Duration = Duration::from_millis(10);

/// How often a thread waiting for the writer looks again (a full set of
/// blocks, or a flush).
const WAIT_POLL: Duration = Duration::from_micros(100);

/// What the writer thread does with the blocks: the file's own format.
pub trait Sink<T>: Send + 'static {
    /// Write a block's records, in order.
    fn write(&mut self, block: &[T]) -> io::Result<()>;
    /// After the last block: complete the file (a footer, an index).
    fn end(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// The records of one file on their way to its writer thread.
pub struct Blocks<T: Send + 'static> {
    /// The block being filled: whole records only.
    block: Vec<T>,
    /// Records a block takes before the next one is handed over.
    capacity: usize,
    /// Blocks made so far (at most [`BLOCKS`]): `block`, those on their way
    /// to the writer or being written, and those back in `written`.
    pub(super) blocks: usize,
    /// Full blocks to the writer; an empty one tells it to stop.
    to_write: Producer<Vec<T>>,
    /// Blocks the writer has written, to fill again.
    written: Consumer<Vec<T>>,
    /// The writer thread while it runs.
    writer: Option<JoinHandle<io::Result<()>>>,
    /// Why the writer stopped (its first error, or the close), told to every call after.
    failure: Option<(io::ErrorKind, String)>,
    /// Whether the record builder has waited for the writer yet (logged once).
    pub(super) waited: bool,
}

impl<T: Send + 'static> Blocks<T> {
    /// Start the writer thread `name` over `sink`, with blocks of `capacity` records.
    pub fn spawn(name: String, capacity: usize, sink: impl Sink<T>) -> io::Result<Self> {
        // Each ring can hold every block there is: a push never finds it full.
        let (to_write, pending) = RingBuffer::new(BLOCKS);
        let (done, written) = RingBuffer::new(BLOCKS);
        let writer = spawn_quiet(thread::Builder::new().name(name), move || {
            write_blocks(sink, pending, done)
        })?;
        Ok(Self {
            block: Vec::with_capacity(capacity),
            capacity,
            blocks: 1,
            to_write,
            written,
            writer: Some(writer),
            failure: None,
            waited: false,
        })
    }

    /// The block to append `n` records to, whole: the one being filled if
    /// they fit, else a fresh one (a record larger than a block gets one of
    /// its own, which grows).
    pub fn room_for(&mut self, n: usize) -> io::Result<&mut Vec<T>> {
        if self.block.len() + n > self.capacity {
            self.hand_off()?;
        } else {
            self.running()?;
        }
        Ok(&mut self.block)
    }

    /// Hand the records built so far to the writer, without waiting for it
    /// (unless all [`BLOCKS`] are waiting for the disk).
    pub fn hand_off(&mut self) -> io::Result<()> {
        self.running()?;
        if self.block.is_empty() {
            return Ok(());
        }
        let next = self.empty_block()?;
        let full = std::mem::replace(&mut self.block, next);
        // Cannot fail: the ring has room for every block.
        self.to_write
            .push(full)
            .map_err(|_| io::Error::other("the writer's ring is full"))
    }

    /// Hand over what is built and wait until the writer has passed every
    /// record to its sink; the writer's error, if it stopped on one.
    pub fn flush(&mut self) -> io::Result<()> {
        self.hand_off()?;
        self.wake();
        while self.written.slots() + 1 < self.blocks {
            self.running()?;
            thread::sleep(WAIT_POLL);
        }
        self.running()
    }

    /// Hand over what is built, let the sink complete the file, and stop the
    /// writer; the first error on the way. Nothing can be added after.
    pub fn close(&mut self) -> io::Result<()> {
        let handed = self.hand_off();
        let Some(writer) = self.writer.take() else {
            return handed;
        };
        let _ = self.to_write.push(Vec::new());
        writer.thread().unpark();
        let ended = writer
            .join()
            .unwrap_or_else(|_| Err(io::Error::other("the writer thread panicked")));
        let result = handed.and(ended);
        self.failure = Some(match &result {
            Err(e) => (e.kind(), e.to_string()),
            Ok(()) => (io::ErrorKind::Other, "the file is closed".into()),
        });
        result
    }

    /// A block to fill: a written one, a new one while there are fewer than
    /// [`BLOCKS`], else the next one the writer gives back.
    fn empty_block(&mut self) -> io::Result<Vec<T>> {
        loop {
            if let Ok(block) = self.written.pop() {
                return Ok(block);
            }
            if self.blocks < BLOCKS {
                self.blocks += 1;
                return Ok(Vec::with_capacity(self.capacity));
            }
            if !self.waited {
                self.waited = true;
                let file = self.writer.as_ref().and_then(|w| w.thread().name()).unwrap_or_default();
                tracing::warn!(file, "the disk is {BLOCKS} blocks behind: waiting for it (logged once)");
            }
            self.wake();
            thread::sleep(WAIT_POLL);
            self.running()?;
        }
    }

    /// `Ok` while the writer runs; once it has stopped, the error it stopped on.
    fn running(&mut self) -> io::Result<()> {
        if let Some(writer) = self.writer.take_if(|w| w.is_finished()) {
            let error = match writer.join() {
                Ok(Err(e)) => e,
                // It ends without an error only when told to, by `close`.
                Ok(Ok(())) => io::Error::other("the writer thread ended"),
                Err(_) => io::Error::other("the writer thread panicked"),
            };
            self.failure = Some((error.kind(), error.to_string()));
        }
        match &self.failure {
            Some((kind, message)) => Err(io::Error::new(*kind, message.clone())),
            None => Ok(()),
        }
    }

    fn wake(&self) {
        if let Some(writer) = &self.writer {
            writer.thread().unpark();
        }
    }
}

impl<T: Send + 'static> Drop for Blocks<T> {
    /// Write what was built and stop the writer (as a buffered file's drop
    /// flushes it: an error has nowhere to go here; [`Blocks::close`] first
    /// to see it).
    fn drop(&mut self) {
        let _ = self.close();
    }
}

/// Spawn a thread that SIGINT and SIGTERM never go to: a signal for the
/// process then reaches the thread that builds the records, whose blocked
/// waits it interrupts (the loop stops at once instead of at its next
/// timeout). The new thread inherits the mask it is spawned under.
fn spawn_quiet<T: Send + 'static>(
    builder: thread::Builder,
    f: impl FnOnce() -> T + Send + 'static,
) -> io::Result<JoinHandle<T>> {
    let stop: SigSet = [Signal::SIGINT, Signal::SIGTERM].into_iter().collect();
    let mask = stop.thread_swap_mask(SigmaskHow::SIG_BLOCK).map_err(io::Error::from)?;
    let spawned = builder.spawn(f);
    mask.thread_set_mask().map_err(io::Error::from)?;
    spawned
}

/// The writer thread: hand each block to the sink as it comes and give it
/// back, until an empty block says stop (then the sink ends the file) or the
/// sink fails.
fn write_blocks<T, S: Sink<T>>(
    mut sink: S,
    mut pending: Consumer<Vec<T>>,
    mut done: Producer<Vec<T>>,
) -> io::Result<()> {
    loop {
        match pending.pop() {
            Ok(block) if block.is_empty() => return sink.end(),
            Ok(mut block) => {
                sink.write(&block)?;
                block.clear();
                // Cannot fail: the ring has room for every block.
                let _ = done.push(block);
            }
            // An `unpark` since the pop above (a flush, the end) is not
            // lost: it ends this wait at once.
            Err(_) => thread::park_timeout(WRITER_POLL),
        }
    }
}
