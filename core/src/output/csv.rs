//! A CSV file that reaches the disk whole lines at a time, written by a
//! thread of its own: the thread building the rows (the plant's tick) makes
//! no `write(2)`, and in the steady state no system call at all, for it.
//!
//! Each row is formatted into a line buffer and appended whole to a block of
//! [`BLOCK_BYTES`]; a block that has no room for the next row, and on
//! [`CsvFile::hand_off`] the partial one, goes to the file's writer thread,
//! which owns the `File` and writes each block with one `write_all`. A block
//! only ever holds whole rows, so the kernel is only ever passed whole lines:
//! a process killed outright (SIGKILL) leaves every row it wrote complete,
//! never half of one (formatting straight into a buffered file would let a
//! full buffer cut a row in the middle). What is lost is what the kernel had
//! not been given yet: the block being filled, and the blocks handed over
//! that the writer had not picked up (it looks every [`WRITER_POLL`]). (The
//! kernel itself could still stop a write that spans pages at a page
//! boundary if the process died inside that very call, as it could with any
//! buffered file.)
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
//! (2 MiB) wait for it; only when all of them are full does the thread
//! building rows wait for the writer to give one back (logged once). At the
//! plant's heaviest recording (a row of about 130 bytes every tick at
//! 16 kHz) that is a disk stalled for about a second. Dropping rows would
//! break the trace, and growing without bound would break a daemon that runs
//! for days: waiting is the only choice that keeps every row in bounded
//! memory, and the bound makes it the rare one.
//!
//! The writer stops at its first error; the error is returned by the next
//! [`CsvFile::end_row`], [`CsvFile::hand_off`] or [`CsvFile::flush`], and by
//! every one after.

use std::fmt::{self, Write as _};
use std::fs::File;
use std::io::{self, Write};
use std::path::Path;
use std::thread::{self, JoinHandle};
use std::time::Duration;

use nix::sys::signal::{SigSet, SigmaskHow, Signal};
use rtrb::{Consumer, Producer, RingBuffer};

/// The size of a block handed to the writer: about 500 trace rows.
pub const BLOCK_BYTES: usize = 64 * 1024;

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

pub struct CsvFile {
    line: String,
    /// The block being filled: whole rows only.
    block: Vec<u8>,
    /// Blocks made so far (at most [`BLOCKS`]): `block`, those on their way
    /// to the writer or being written, and those back in `written`.
    blocks: usize,
    /// Full blocks to the writer; an empty one tells it to stop.
    to_write: Producer<Vec<u8>>,
    /// Blocks the writer has written, to fill again.
    written: Consumer<Vec<u8>>,
    /// The writer thread while it runs.
    writer: Option<JoinHandle<io::Result<()>>>,
    /// Why the writer stopped (its first error), told to every call after.
    failure: Option<(io::ErrorKind, String)>,
    /// Whether the row builder has waited for the writer yet (logged once).
    waited: bool,
}

impl CsvFile {
    /// Create `path` with its header row, and its writer thread.
    pub fn create(path: &Path, header: &str) -> io::Result<Self> {
        let file = File::create(path)?;
        // Each ring can hold every block there is: a push never finds it full.
        let (to_write, pending) = RingBuffer::new(BLOCKS);
        let (done, written) = RingBuffer::new(BLOCKS);
        let name = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let writer = spawn_quiet(thread::Builder::new().name(name), move || {
            write_blocks(file, pending, done)
        })?;
        let mut csv = Self {
            line: String::with_capacity(256),
            block: Vec::with_capacity(BLOCK_BYTES),
            blocks: 1,
            to_write,
            written,
            writer: Some(writer),
            failure: None,
            waited: false,
        };
        csv.push(format_args!("{header}"));
        csv.end_row()?;
        Ok(csv)
    }

    /// Append to the row being built.
    pub fn push(&mut self, args: fmt::Arguments) {
        // Formatting into a String fails only if a Display impl does; ours are f64s and integers.
        let _ = self.line.write_fmt(args);
    }

    /// End the row and add it to the block whole (handing the block to the
    /// writer first if the row does not fit in it).
    pub fn end_row(&mut self) -> io::Result<()> {
        self.line.push('\n');
        let ready = if self.block.len() + self.line.len() > BLOCK_BYTES {
            self.hand_off()
        } else {
            self.running()
        };
        // A row longer than a block gets one of its own (which grows).
        if ready.is_ok() {
            self.block.extend_from_slice(self.line.as_bytes());
        }
        self.line.clear();
        ready
    }

    /// Hand the rows built so far to the writer, without waiting for it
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
    /// row to the kernel; the writer's error, if it stopped on one.
    pub fn flush(&mut self) -> io::Result<()> {
        self.hand_off()?;
        self.wake();
        while self.written.slots() + 1 < self.blocks {
            self.running()?;
            thread::sleep(WAIT_POLL);
        }
        self.running()
    }

    /// A block to fill: a written one, a new one while there are fewer than
    /// [`BLOCKS`], else the next one the writer gives back.
    fn empty_block(&mut self) -> io::Result<Vec<u8>> {
        loop {
            if let Ok(block) = self.written.pop() {
                return Ok(block);
            }
            if self.blocks < BLOCKS {
                self.blocks += 1;
                return Ok(Vec::with_capacity(BLOCK_BYTES));
            }
            if !self.waited {
                self.waited = true;
                let file = self.writer.as_ref().and_then(|w| w.thread().name()).unwrap_or_default();
                tracing::warn!(
                    file,
                    "the disk is {} MiB behind: waiting for it (logged once)",
                    (BLOCKS * BLOCK_BYTES) >> 20
                );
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
                // It ends without an error only when told to, by `drop`.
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

impl Drop for CsvFile {
    /// Write what was built and stop the writer (as a buffered file's drop
    /// flushes it: an error has nowhere to go here; [`CsvFile::flush`] first
    /// to see it).
    fn drop(&mut self) {
        let _ = self.hand_off();
        if self.to_write.push(Vec::new()).is_ok() {
            self.wake();
        }
        if let Some(writer) = self.writer.take() {
            let _ = writer.join();
        }
    }
}

/// Spawn a thread that SIGINT and SIGTERM never go to: a signal for the
/// process then reaches the thread that builds the rows, whose blocked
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

/// The writer thread: write each block as it comes and give it back, until
/// an empty block says stop or a write fails.
fn write_blocks(mut file: File, mut pending: Consumer<Vec<u8>>, mut done: Producer<Vec<u8>>) -> io::Result<()> {
    loop {
        match pending.pop() {
            Ok(block) if block.is_empty() => return Ok(()),
            Ok(mut block) => {
                file.write_all(&block)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("balloon-csv-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Rows `0..n` as the test writes them, and the file's text expected.
    fn rows(csv: &mut CsvFile, n: u64) -> String {
        let mut expected = String::from("k,x\n");
        for k in 0..n {
            let x = k as f64 / 7.0;
            csv.push(format_args!("{k},"));
            csv.push(format_args!("{x}"));
            csv.end_row().unwrap();
            expected.push_str(&format!("{k},{x}\n"));
            // Now and then, a partial block, as the recorder hands them over.
            if k % 1000 == 0 {
                csv.hand_off().unwrap();
            }
        }
        expected
    }

    #[test]
    fn rows_reach_the_file_in_order_and_whole_across_blocks() {
        let path = scratch("order").join("rows.csv");
        let mut csv = CsvFile::create(&path, "k,x").unwrap();
        // About 3 MB: dozens of full blocks and partial ones.
        let expected = rows(&mut csv, 120_000);
        csv.flush().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), expected);
        // Blocks are recycled: never more than BLOCKS of them for 30 blocks' worth.
        assert!(expected.len() > 30 * BLOCK_BYTES && csv.blocks <= BLOCKS);
        // After a flush the file goes on.
        csv.push(format_args!("end"));
        csv.end_row().unwrap();
        drop(csv);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), expected + "end\n");
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }

    #[test]
    fn a_row_longer_than_a_block_is_written_whole() {
        let path = scratch("long").join("long.csv");
        let mut csv = CsvFile::create(&path, "h").unwrap();
        let long = "x".repeat(3 * BLOCK_BYTES);
        csv.push(format_args!("{long}"));
        csv.end_row().unwrap();
        csv.push(format_args!("short"));
        csv.end_row().unwrap();
        csv.flush().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), format!("h\n{long}\nshort\n"));
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }

    #[test]
    fn a_write_error_is_told_at_the_latest_by_flush_and_by_every_call_after() {
        let mut csv = CsvFile::create(Path::new("/dev/full"), "h").unwrap();
        csv.hand_off().unwrap();
        let full = |r: io::Result<()>| r.unwrap_err().kind() == io::ErrorKind::StorageFull;
        assert!(full(csv.flush()));
        csv.push(format_args!("1"));
        assert!(full(csv.end_row()));
        assert!(full(csv.hand_off()));
        assert!(full(csv.flush()));
    }

    #[test]
    fn a_stalled_disk_holds_the_row_builder_at_the_block_limit_and_loses_nothing() {
        // A FIFO nobody reads stands in for a stalled disk: it takes 64 KiB,
        // then the writer waits in `write`. The reader starts only once 30
        // blocks' worth of rows are built, and 300 ms later: by then the
        // builder has made every block it may and waits for the writer.
        let fifo = scratch("fifo").join("stalled.csv");
        let _ = std::fs::remove_file(&fifo);
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().unwrap();
        assert!(made.success());
        let built = Arc::new(AtomicUsize::new(0));
        let reader = {
            let (fifo, built) = (fifo.clone(), built.clone());
            thread::spawn(move || {
                let mut f = File::open(&fifo).unwrap();
                while built.load(Ordering::SeqCst) < 30 * BLOCK_BYTES {
                    thread::sleep(Duration::from_millis(1));
                }
                thread::sleep(Duration::from_millis(300));
                let mut text = String::new();
                io::Read::read_to_string(&mut f, &mut text).unwrap();
                text
            })
        };
        let mut csv = CsvFile::create(&fifo, "k,x").unwrap();
        let mut expected = String::from("k,x\n");
        for k in 0..200_000u64 {
            let x = k as f64 / 7.0;
            csv.push(format_args!("{k},{x}"));
            csv.end_row().unwrap();
            expected.push_str(&format!("{k},{x}\n"));
            built.store(expected.len(), Ordering::SeqCst);
        }
        // 4 MiB and more through 2 MiB of blocks and the FIFO's 64 KiB.
        assert!(expected.len() > 4 << 20);
        assert_eq!((csv.blocks, csv.waited), (BLOCKS, true));
        csv.flush().unwrap();
        drop(csv);
        assert_eq!(reader.join().unwrap(), expected);
        let _ = std::fs::remove_dir_all(fifo.parent().unwrap());
    }
}
