//! Parsing scene text and applying `--set key=value` overrides.
//!
//! A file, its overrides and a study's values are all deserialised from a
//! `toml::Value`: the scene's serde code is compiled for that one
//! deserialiser, not also for toml's document deserialiser (which would
//! double it, some 200 000 of the core's LLVM lines). A file's error is
//! placed afterwards, on the key or value its path names.

use serde_path_to_error::Segment;
use toml::de::{DeArray, DeTable, DeValue};

use super::{RawScene, SceneError};

/// Deserialise the file itself, reporting syntax and key errors with the
/// line and column where they sit.
pub fn parse_file(text: &str, origin: &str) -> Result<RawScene, SceneError> {
    let table: toml::Table = text.parse().map_err(|err: toml::de::Error| {
        let span = err.span();
        located(text, origin, String::new(), first_line(err.message()), span)
    })?;
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|err| {
        let message = first_line(err.inner().message());
        // serde names an unknown key as it reads the key: the error is the key's.
        let span = span_of(text, err.path(), message.starts_with("unknown field"));
        located(text, origin, err.path().to_string(), message, span)
    })
}

/// The file's error at `path` (empty: the syntax), with its line and
/// column where they are known.
fn located(
    text: &str,
    origin: &str,
    path: String,
    message: String,
    span: Option<std::ops::Range<usize>>,
) -> SceneError {
    match span {
        Some(span) => {
            let (line, column) = line_column(text, span.start);
            let message = if path.is_empty() || path == "." {
                with_snippet(message, text.get(span))
            } else {
                format!("`{path}`: {message}")
            };
            SceneError::Syntax {
                origin: origin.to_string(),
                line,
                column,
                message,
            }
        }
        None => SceneError::Key {
            origin: origin.to_string(),
            key: path,
            message,
        },
    }
}

/// Where in `text` (which parses) the value at `path` is written, or its
/// key if `key`; as deep as the path can be followed (an enum's buffered
/// content has no path within it). None if not even its first key is there.
fn span_of(text: &str, path: &serde_path_to_error::Path, key: bool) -> Option<std::ops::Range<usize>> {
    let root = DeTable::parse(text).ok()?;
    let mut span = root.span();
    let mut table = Some(root.get_ref());
    let mut array: Option<&DeArray> = None;
    let mut segments = path.iter().peekable();
    let mut followed = 0;
    while let Some(segment) = segments.next() {
        let last = segments.peek().is_none();
        let found = match (segment, table, array) {
            (Segment::Map { key: name } | Segment::Enum { variant: name }, Some(t), _) => t
                .iter()
                .find(|(k, _)| k.get_ref() == name)
                .map(|(k, v)| (if key && last { k.span() } else { v.span() }, v.get_ref())),
            (Segment::Seq { index }, _, Some(a)) => a.get(*index).map(|v| (v.span(), v.get_ref())),
            _ => None,
        };
        let Some((at, value)) = found else { break };
        span = at;
        followed += 1;
        (table, array) = match value {
            DeValue::Table(t) => (Some(t), None),
            DeValue::Array(a) => (None, Some(a)),
            _ => (None, None),
        };
    }
    (followed > 0 || path.iter().next().is_none()).then_some(span)
}

/// Apply overrides in order to the file's table and deserialise again. Each
/// override is checked on its own, so an error names the one at fault.
pub fn apply(scene: RawScene, text: &str, overrides: &[String]) -> Result<RawScene, SceneError> {
    if overrides.is_empty() {
        return Ok(scene);
    }
    // The file parsed above, so it parses as a table too.
    let mut table: toml::Table = text.parse().unwrap_or_default();
    let mut scene = scene;
    for arg in overrides {
        let fail = |message: String| SceneError::Override {
            arg: arg.clone(),
            message,
        };
        let (key, value) = split(arg)?;
        insert(&mut table, key, value).map_err(fail)?;
        scene = serde_path_to_error::deserialize(toml::Value::Table(table.clone())).map_err(|err| {
            let key = err.path().to_string();
            fail(format!("`{key}`: {}", first_line(err.into_inner().message())))
        })?;
    }
    Ok(scene)
}

/// Put each `key = value` in `table` and deserialise it once; an error
/// names the pair as `key=value` (the first unknown key if several).
pub fn with_values(mut table: toml::Table, sets: &[(&str, &toml::Value)]) -> Result<RawScene, SceneError> {
    let arg = |key: &str, value: &toml::Value| format!("{key}={value}");
    for &(key, value) in sets {
        insert(&mut table, key, value.clone()).map_err(|message| SceneError::Override {
            arg: arg(key, value),
            message,
        })?;
    }
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|err| {
        let key = err.path().to_string();
        let pair = sets
            .iter()
            .find(|(k, _)| key == *k || key.starts_with(&format!("{k}.")) || k.starts_with(&format!("{key}.")))
            .map_or(key.clone(), |(k, v)| arg(k, v));
        SceneError::Override {
            arg: pair,
            message: format!("`{key}`: {}", first_line(err.into_inner().message())),
        }
    })
}

fn split(arg: &str) -> Result<(&str, toml::Value), SceneError> {
    let bad = |message: &str| SceneError::Override {
        arg: arg.to_string(),
        message: message.to_string(),
    };
    let (key, raw) = split_key(arg, "expected key=value, e.g. passive.g=3").map_err(bad)?;
    Ok((key, parse_value(raw)))
}

/// `KEY=VALUE` split at its first `=`, both trimmed, the key a dotted path
/// (what `--set`, `--over` and `--grid` take); `expected` is the message
/// for an argument without `=`.
pub fn split_key<'a>(arg: &'a str, expected: &'static str) -> Result<(&'a str, &'a str), &'static str> {
    let (key, value) = arg.split_once('=').ok_or(expected)?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(|part| part.is_empty()) {
        return Err("the key must be a dotted path such as passive.g");
    }
    Ok((key, value.trim()))
}

/// A TOML literal (number, boolean, array, quoted string, `nan`, `inf`), or
/// else the raw text as a string, so `--set material.law=gent` needs no quotes.
pub fn parse_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()))
}

fn insert(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or(key);
    let mut node = table;
    for (i, part) in parts.iter().enumerate() {
        let entry = node
            .entry(part.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        node = entry
            .as_table_mut()
            .ok_or_else(|| format!("`{}` is a value, not a section", parts[..=i].join(".")))?;
    }
    node.insert(last.to_string(), value);
    Ok(())
}

/// A syntax error names what it found where that is a word on one line
/// (toml's "duplicate key" does not say which).
fn with_snippet(message: String, found: Option<&str>) -> String {
    match found.map(str::trim) {
        Some(found) if !found.is_empty() && !found.contains('\n') && !message.contains(&format!("`{found}`")) => {
            format!("{message}: `{found}`")
        }
        _ => message,
    }
}

/// The message's first line, in words a user can act on: `toml::Value`
/// refuses a number or an array for a named choice (an enum) as a "unit
/// variant", which it is not.
fn first_line(message: &str) -> String {
    let line = message.lines().next().unwrap_or(message).trim();
    if line == "invalid type: unit variant, expected string only" {
        return "invalid type: expected one of its names, as a string".to_string();
    }
    line.to_string()
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error `text` gives, as the command line prints it.
    fn error(text: &str) -> String {
        parse_file(text, "s.toml").unwrap_err().to_string()
    }

    #[test]
    fn a_files_error_is_placed_on_the_key_or_value_its_path_names() {
        // line:column of what toml's document deserialiser placed them on
        // (before the scene was read through `toml::Value`).
        let cases = [
            // an unknown key: the key, in a header, a nested section, at the root
            (
                "[passive]\ng = 3.0\n[passive.x]\ny=1\n",
                "s.toml:3:10: `passive.x`: unknown field `x`",
            ),
            (
                "[plant.modbus.serial]\nwhat = 1\n",
                "s.toml:2:1: `plant.modbus.serial.what`: unknown field",
            ),
            ("a.b.c = 1\n", "s.toml:1:1: `a`: unknown field `a`"),
            // a bad value: the value, inline, dotted, in an array, indented
            (
                "[plant]\nmodbus = { serial = { baud = \"x\" } }\n",
                "s.toml:2:30: `plant.modbus.serial.baud`",
            ),
            (
                "passive.g = \"x\"\n",
                "s.toml:1:13: `passive.g`: invalid type: string \"x\", expected f64",
            ),
            (
                "[metrics]\nsteady_periods = [1, \"x\"]\n",
                "s.toml:2:22: `metrics.steady_periods[1]`",
            ),
            (
                "\n\n[load]\n\n    v_dc = [ ]\n",
                "s.toml:5:12: `load.v_dc`: invalid type: sequence",
            ),
            (
                "[control]\nkind = \"foo\"\n",
                "s.toml:2:8: `control.kind`: unknown variant `foo`",
            ),
            // a section that is a value
            ("passive = 3\n", "s.toml:1:11: `passive`: invalid type: integer `3`"),
            // a missing key: the section's header; an array of tables
            (
                "[plant]\ndriver = \"modbus\"\n[plant.modbus]\n[plant.modbus.clock]\n",
                "s.toml:4:1: `plant.modbus.clock`: missing field `register`",
            ),
            (
                "[[metrics]]\nsteady_periods = [1, 2]\n",
                "s.toml:1:1: `metrics[0]`: invalid type: map",
            ),
            (
                "[[plant.modbus.sensor]]\nx = 1\n",
                "s.toml:1:1: `plant.modbus.sensor[0]`: invalid type: map, expected u16",
            ),
            // the syntax, as the parser placed it
            ("[passive]\ng = = 3\n", "s.toml:2:5: extra `=`"),
            ("[control]\nkp = 1\nkp = 2\n", "s.toml:3:1: duplicate key: `kp`"),
        ];
        for (text, expected) in cases {
            let got = error(text);
            assert!(got.starts_with(expected), "{text:?}: {got}");
        }
    }

    #[test]
    fn a_number_for_a_named_choice_asks_for_a_name() {
        assert_eq!(
            error("[control]\nkind = 3\n"),
            "s.toml:2:8: `control.kind`: invalid type: expected one of its names, as a string"
        );
        let over = apply(parse_file("", "s.toml").unwrap(), "", &["run.integrator=3".into()]).unwrap_err();
        assert_eq!(
            over.to_string(),
            "--set run.integrator=3: `run.integrator`: invalid type: expected one of its names, as a string"
        );
    }
}
