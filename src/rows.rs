//! The CSV files a run leaves (`trace.csv`, `poincare.csv`, `driver.csv`,
//! the box's record), read back with the `csv` crate into typed rows
//! (serde, each field by its header's name). A field that is not what its
//! column holds is an error naming the file, the line, the column, the text
//! and what the column allows: never a NaN or a default in its place, which
//! would draw or judge a damaged file as if it were whole.

use csv::{DeserializeErrorKind, StringRecord};
use serde::de::DeserializeOwned;
use std::fs::File;
use std::path::{Path, PathBuf};

/// One CSV file with a header, open, its rows not read yet.
pub struct Table {
    path: PathBuf,
    header: StringRecord,
    records: csv::StringRecordsIntoIter<File>,
}

impl Table {
    /// Open `path` and read its header.
    pub fn open(path: &Path) -> Result<Self, String> {
        let fault = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
        let mut reader = csv::Reader::from_path(path).map_err(|e| fault(&e))?;
        let header = reader.headers().map_err(|e| fault(&e))?.clone();
        Ok(Self {
            path: path.to_path_buf(),
            header,
            records: reader.into_records(),
        })
    }

    /// The header's column names.
    pub fn header(&self) -> &StringRecord {
        &self.header
    }

    /// Each row as a `T`, its fields taken by the header's names, in file
    /// order; a row that is not one (or one the csv crate cannot read: a
    /// row of another length than the header's) is an error saying why.
    pub fn rows<T: DeserializeOwned>(self) -> impl Iterator<Item = Result<T, String>> {
        let Self { path, header, records } = self;
        records.map(move |record| {
            let record = record.map_err(|e| format!("{}: {e}", path.display()))?;
            record
                .deserialize(Some(&header))
                .map_err(|e| refused(&path, &header, &record, &e))
        })
    }
}

/// Why `record` (of the file `path` with `header`) could not be a row:
/// `file:line: what`.
fn refused(path: &Path, header: &StringRecord, record: &StringRecord, e: &csv::Error) -> String {
    let line = record.position().map_or(0, csv::Position::line);
    let at = format!("{}:{line}", path.display());
    let csv::ErrorKind::Deserialize { err, .. } = e.kind() else {
        return format!("{at}: {e}");
    };
    let field = err.field().and_then(|i| usize::try_from(i).ok());
    let column = field.and_then(|i| header.get(i)).unwrap_or("?");
    let text = field.and_then(|i| record.get(i)).unwrap_or("");
    let allowed = match err.kind() {
        DeserializeErrorKind::ParseFloat(_) => "a number".to_string(),
        DeserializeErrorKind::ParseInt(_) => "a whole number".to_string(),
        DeserializeErrorKind::ParseBool(_) => "true or false".to_string(),
        // serde's own words: a missing column, an unknown event, ...
        _ if field.is_none() => return format!("{at}: {err}"),
        other => format!("valid here ({other})"),
    };
    format!("{at}: `{column}` = `{text}` is not {allowed}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize, PartialEq)]
    struct Row {
        t: f64,
        n: u64,
        note: Option<String>,
    }

    fn read(text: &str) -> Vec<Result<Row, String>> {
        let path = std::env::temp_dir().join(format!("balloon-rows-{}-{}.csv", std::process::id(), text.len()));
        std::fs::write(&path, text).unwrap();
        let rows = Table::open(&path).unwrap().rows().collect();
        let _ = std::fs::remove_file(&path);
        rows
    }

    #[test]
    fn a_bad_field_is_named_by_line_column_text_and_what_is_allowed() {
        let rows = read("t,n,note\n0.5,1,\n0.x,2,\"a, b\"\n1,-3,c\n");
        assert_eq!(
            rows[0],
            Ok(Row {
                t: 0.5,
                n: 1,
                note: None
            })
        );
        let e = rows[1].as_ref().unwrap_err();
        assert!(e.ends_with(":3: `t` = `0.x` is not a number"), "{e}");
        let e = rows[2].as_ref().unwrap_err();
        assert!(e.ends_with(":4: `n` = `-3` is not a whole number"), "{e}");
    }

    #[test]
    fn a_missing_column_and_a_short_row_are_named() {
        let e = read("t,note\n0.5,a\n").remove(0).unwrap_err();
        assert!(e.contains(":2: ") && e.contains("missing field `n`"), "{e}");
        let e = read("t,n,note\n0.5,1,a\n0.5,1\n").remove(1).unwrap_err();
        assert!(e.contains("found record with 2 fields"), "{e}");
    }
}
