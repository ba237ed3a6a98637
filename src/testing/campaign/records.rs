//! What a run left, read back whole or refused: `trace.csv` row by row,
//! `run.mcap`'s state messages against it, the voltages against the limits.

use super::Verdict;
use crate::output::channels::STATE;
use crate::rows::Table;
use std::path::Path;

/// `trace.csv` read whole, or why it is not.
pub struct Trace {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Trace {
    fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }
}

/// Every row whole (a line ended by a newline, a field per column, each a
/// finite number), and T advancing by one tick a row from 0.
pub fn read_trace(path: &Path, tick: f64) -> Result<Trace, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if !text.is_empty() && !text.ends_with('\n') {
        let last = text.lines().last().unwrap_or_default();
        return Err(format!("a torn last row: `{last}`"));
    }
    let table = Table::open(path)?;
    let header: Vec<String> = table.header().iter().map(str::to_string).collect();
    let mut rows = Vec::new();
    for (i, row) in table.rows::<Vec<f64>>().enumerate() {
        let row = row?;
        if row.iter().any(|v| !v.is_finite()) {
            return Err(format!("row {} is not {} finite numbers: {row:?}", i + 1, header.len()));
        }
        let t = row[0];
        let expected = i as f64 * tick;
        if (t - expected).abs() > 1e-9 * expected.max(1.0) {
            return Err(format!(
                "row {} has T = {t}, T = {expected} expected (a row lost or twice)",
                i + 1
            ));
        }
        rows.push(row);
    }
    Ok(Trace { header, rows })
}

pub fn check_voltage(trace: &Trace, v_max: f64, safe: f64) -> Verdict {
    let (Some(v), Some(s)) = (trace.column("voltage"), trace.column("safe")) else {
        return Some("no voltage or safe column".into());
    };
    for (i, row) in trace.rows.iter().enumerate() {
        if !(0.0..=v_max).contains(&row[v]) {
            return Some(format!("row {}: voltage {} outside [0, {v_max}]", i + 1, row[v]));
        }
        if row[s] == 1.0 && row[v] != safe {
            return Some(format!(
                "row {}: flagged safe with voltage {}, not {safe}",
                i + 1,
                row[v]
            ));
        }
    }
    None
}

/// Check `run.mcap` against the trace: a `/balloon/state` message per tick,
/// in order, of the trace row's tick and time, and exactly the trace's
/// rows when the plant ended the run itself and closed both (`closed`).
/// After a kill or a full disk each file ends where its last write reached
/// the disk, the two apart (the writers are two threads): each must still be
/// whole, ticks from 0 on, a message past the trace's end at its own tick.
/// Read with Foxglove's `mcap` crate, a reader of its own: the campaign
/// does not read back through the writer.
pub fn check_mcap(path: &Path, trace: &Trace, tick: f64, closed: bool) -> (u64, Verdict) {
    let bytes = match std::fs::read(path) {
        Ok(bytes) => bytes,
        Err(e) => return (0, Some(format!("{}: {e}", path.display()))),
    };
    let stream = match mcap::MessageStream::new(&bytes) {
        Ok(stream) => stream,
        Err(e) => return (0, Some(format!("{}: {e}", path.display()))),
    };
    let mut states = 0usize;
    let mut ended = None;
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                ended = Some(e.to_string());
                break;
            }
        };
        if message.channel.topic != STATE.topic {
            continue;
        }
        let value: serde_json::Value = match serde_json::from_slice(&message.data) {
            Ok(v) => v,
            Err(e) => return (states as u64, Some(format!("state message {states}: {e}"))),
        };
        let (n, t) = (value["n"].as_u64(), value["t"].as_f64());
        let at_its_tick = match trace.rows.get(states) {
            Some(row) => t == Some(row[0]),
            None if closed => {
                let why = format!("a state message past the trace's {} rows", trace.rows.len());
                return (states as u64, Some(why));
            }
            None => t.is_some_and(|t| (t - states as f64 * tick).abs() <= 1e-9 * t.abs().max(1.0)),
        };
        if n != Some(states as u64) || !at_its_tick {
            let row = trace.rows.get(states).map(|r| r[0]);
            let why = format!("state message {states} is tick {n:?} at T = {t:?}, the trace's row at T = {row:?}");
            return (states as u64, Some(why));
        }
        states += 1;
    }
    let verdict = match ended {
        Some(e) if closed => Some(format!("the plant closed it, yet it ends in an error: {e}")),
        _ if closed && states != trace.rows.len() => {
            Some(format!("{states} state messages for {} trace rows", trace.rows.len()))
        }
        _ => None,
    };
    (states as u64, verdict)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::channels::{MESSAGE_ENCODING, SCHEMA_ENCODING};

    /// An MCAP of state messages at `ts`, written with the `mcap` crate
    /// itself; the trace of rows at `rows`.
    fn files(ts: &[f64], rows: &[f64]) -> (Vec<u8>, Trace) {
        let mut writer = mcap::Writer::new(std::io::Cursor::new(Vec::new())).unwrap();
        let schema = writer
            .add_schema(STATE.schema_name, SCHEMA_ENCODING, STATE.schema.as_bytes())
            .unwrap();
        let channel = writer
            .add_channel(schema, STATE.topic, MESSAGE_ENCODING, &Default::default())
            .unwrap();
        for (n, t) in ts.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: n as u32,
                log_time: n as u64,
                publish_time: n as u64,
            };
            let data = format!(r#"{{"n":{n},"t":{t},"lambda1":1.8,"lambda1_dot":0,"voltage":0.1}}"#);
            writer.write_to_known_channel(&header, data.as_bytes()).unwrap();
        }
        writer.finish().unwrap();
        let bytes = writer.into_inner().into_inner();
        let trace = Trace {
            header: vec!["t".into()],
            rows: rows.iter().map(|&t| vec![t]).collect(),
        };
        (bytes, trace)
    }

    fn check(bytes: &[u8], trace: &Trace, closed: bool) -> (u64, Verdict) {
        let path = std::env::temp_dir().join(format!("campaign-mcap-{}-{closed}.mcap", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        let verdict = check_mcap(&path, trace, 0.5, closed);
        let _ = std::fs::remove_file(&path);
        verdict
    }

    #[test]
    fn run_mcap_is_held_to_the_trace_whole_when_closed_and_a_prefix_when_cut() {
        let ts = [0.0, 0.5, 1.0, 1.5];
        let (bytes, whole) = files(&ts, &ts);
        assert_eq!(check(&bytes, &whole, true), (4, None));
        // One row short of the messages: lost from the trace of a closed run,
        // the other file ahead of it after a kill.
        let (_, short) = files(&ts, &ts[..3]);
        assert!(check(&bytes, &short, true)
            .1
            .unwrap()
            .contains("past the trace's 3 rows"));
        assert_eq!(check(&bytes, &short, false), (4, None));
        // A message at another time than its row.
        let (bytes, _) = files(&[0.0, 0.5, 1.25, 1.5], &ts);
        assert!(check(&bytes, &whole, true).1.unwrap().contains("state message 2"));
        // Cut off mid-file: an error at its end, a fault only in a closed run.
        let (bytes, _) = files(&ts, &ts);
        let cut = &bytes[..bytes.len() - 40];
        assert!(check(cut, &whole, true).1.unwrap().contains("yet it ends in an error"));
        assert_eq!(check(cut, &whole, false).1, None);
    }
}
