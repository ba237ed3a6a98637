//! Parsing scene text and applying `--set key=value` overrides.

use super::{RawScene, SceneError};

/// Deserialise the file itself, reporting syntax and key errors with the
/// line and column where they sit.
pub fn parse_file(text: &str, origin: &str) -> Result<RawScene, SceneError> {
    let de = toml::Deserializer::parse(text).map_err(|err| located(text, origin, String::new(), err))?;
    serde_path_to_error::deserialize(de).map_err(|err| {
        let path = err.path().to_string();
        located(text, origin, path, err.into_inner())
    })
}

/// The file's error at `path` (empty: the syntax), with its line and
/// column where the parser knows them.
fn located(text: &str, origin: &str, path: String, inner: toml::de::Error) -> SceneError {
    let message = first_line(inner.message());
    match inner.span() {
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

fn first_line(message: &str) -> String {
    message.lines().next().unwrap_or(message).trim().to_string()
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}
