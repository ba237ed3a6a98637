//! A CSV file that reaches the disk whole lines at a time.
//!
//! Each row is formatted into a line buffer and handed to the file's
//! `BufWriter` in one piece, so the writer only ever passes whole lines to the
//! kernel: a process killed outright (SIGKILL) leaves every row it wrote
//! complete, never half of one (formatting straight into the `BufWriter`
//! would let a full buffer cut a row in the middle).

use std::fmt::{self, Write as _};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

pub struct CsvFile {
    out: BufWriter<File>,
    line: String,
}

impl CsvFile {
    /// Create `path` with its header row.
    pub fn create(path: &Path, header: &str) -> io::Result<Self> {
        let mut file = Self {
            out: BufWriter::new(File::create(path)?),
            line: String::with_capacity(256),
        };
        file.push(format_args!("{header}"));
        file.end_row()?;
        Ok(file)
    }

    /// Append to the row being built.
    pub fn push(&mut self, args: fmt::Arguments) {
        // Formatting into a String fails only if a Display impl does; ours are f64s and integers.
        let _ = self.line.write_fmt(args);
    }

    /// End the row and hand it to the buffer whole.
    pub fn end_row(&mut self) -> io::Result<()> {
        self.line.push('\n');
        let written = self.out.write_all(self.line.as_bytes());
        self.line.clear();
        written
    }

    /// Hand what is buffered to the kernel.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}
