//! A CSV file that reaches the disk whole lines at a time, written by a
//! thread of its own ([`Blocks`] of [`BLOCK_BYTES`]).
//!
//! Each row is formatted into a line buffer and appended whole to the block
//! being filled, so the kernel is only ever passed whole lines: a process
//! killed outright (SIGKILL) leaves every row it wrote complete (formatting
//! straight into a buffered file would let a full buffer cut a row in the
//! middle). (The kernel itself could still stop a write that spans pages at
//! a page boundary if the process died inside that very call, as it could
//! with any buffered file.)

use std::fmt::{self, Write as _};
use std::fs::File;
use std::io::{self, Write};
use std::path::Path;

use super::blocks::{Blocks, Sink};

/// The size of a block handed to the writer: about 500 trace rows.
pub const BLOCK_BYTES: usize = 64 * 1024;

pub struct CsvFile {
    line: String,
    blocks: Blocks<u8>,
}

/// A CSV file's writer: the blocks as they are, and how long the file is.
struct Lines<F = File> {
    file: F,
    len: u64,
}

/// What [`Lines`] writes to: a file, which can be cut back.
trait Truncate: Write {
    fn set_len(&mut self, len: u64) -> io::Result<()>;
}

impl Truncate for File {
    fn set_len(&mut self, len: u64) -> io::Result<()> {
        File::set_len(self, len)
    }
}

impl<F: Truncate + Send + 'static> Sink<u8> for Lines<F> {
    /// Write `block`; if the disk refuses part of it (full, or a quota),
    /// cut the file back to the last whole row that reached it, so that
    /// what is kept is whole rows only (a full disk is the one way a live
    /// process leaves a row cut in the middle).
    fn write(&mut self, block: &[u8]) -> io::Result<()> {
        let mut done = 0;
        while done < block.len() {
            match self.file.write(&block[done..]) {
                Ok(0) => return self.cut(block, done, io::ErrorKind::WriteZero.into()),
                Ok(n) => done += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return self.cut(block, done, e),
            }
        }
        self.len += block.len() as u64;
        Ok(())
    }
}

impl<F: Truncate> Lines<F> {
    /// After `done` bytes of `block` reached the file and the rest failed
    /// with `error`: keep the whole rows among them, and tell `error`.
    fn cut(&mut self, block: &[u8], done: usize, error: io::Error) -> io::Result<()> {
        let whole = block[..done].iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        self.len += whole as u64;
        // Shrinking needs no room; if even that fails, the file's own error
        // is the one to tell.
        let _ = self.file.set_len(self.len);
        Err(error)
    }
}

impl CsvFile {
    /// Create `path` with its header row, and its writer thread.
    pub fn create(path: &Path, header: &str) -> io::Result<Self> {
        let file = File::create(path)?;
        let name = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let mut csv = Self {
            line: String::with_capacity(256),
            blocks: Blocks::spawn(name, BLOCK_BYTES, Lines { file, len: 0 })?,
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
        let added = self
            .blocks
            .room_for(self.line.len())
            .map(|block| block.extend_from_slice(self.line.as_bytes()));
        self.line.clear();
        added
    }

    /// Hand the rows built so far to the writer, without waiting for it.
    pub fn hand_off(&mut self) -> io::Result<()> {
        self.blocks.hand_off()
    }

    /// Hand over what is built and wait until the writer has passed every
    /// row to the kernel; the writer's error, if it stopped on one.
    pub fn flush(&mut self) -> io::Result<()> {
        self.blocks.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::blocks::BLOCKS;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    use std::thread;
    use std::time::Duration;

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
        assert!(expected.len() > 30 * BLOCK_BYTES && csv.blocks.blocks <= BLOCKS);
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

    /// A disk that takes `room` bytes, then refuses as a full one does.
    struct Small {
        bytes: Vec<u8>,
        room: usize,
    }

    impl Write for Small {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            let n = buf.len().min(self.room - self.bytes.len());
            if n == 0 {
                return Err(io::ErrorKind::StorageFull.into());
            }
            self.bytes.extend_from_slice(&buf[..n]);
            Ok(n)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Truncate for Small {
        fn set_len(&mut self, len: u64) -> io::Result<()> {
            self.bytes.truncate(len as usize);
            Ok(())
        }
    }

    /// A file on a disk with `room` bytes.
    fn small(room: usize) -> Lines<Small> {
        Lines {
            file: Small {
                bytes: Vec::new(),
                room,
            },
            len: 0,
        }
    }

    #[test]
    fn a_full_disk_keeps_whole_rows_only() {
        let mut lines = small(12);
        lines.write(b"h\n1,2\n").unwrap();
        // The second block reaches the disk up to the middle of `5,6`.
        let e = lines.write(b"3,4\n5,6\n7,8\n").unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::StorageFull);
        assert_eq!(String::from_utf8(lines.file.bytes.clone()).unwrap(), "h\n1,2\n3,4\n");
        // Nothing of a block fits: the file stays as it was.
        let mut lines = small(6);
        lines.write(b"h\n1,2\n").unwrap();
        assert!(lines.write(b"3,4\n").is_err());
        assert_eq!(lines.file.bytes, b"h\n1,2\n");
        // A row cut in the middle of the first block: not even the header.
        let mut lines = small(1);
        assert!(lines.write(b"h\n").is_err());
        assert!(lines.file.bytes.is_empty());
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
        assert_eq!((csv.blocks.blocks, csv.blocks.waited), (BLOCKS, true));
        csv.flush().unwrap();
        drop(csv);
        assert_eq!(reader.join().unwrap(), expected);
        let _ = std::fs::remove_dir_all(fifo.parent().unwrap());
    }
}
