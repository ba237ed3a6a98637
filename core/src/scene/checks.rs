//! The range checks the sections share: each error names the key, the value
//! and what is allowed.

use super::SceneError;

pub fn finite(key: &str, v: f64) -> Result<(), SceneError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SceneError::range(key, v, "must be a finite number"))
    }
}

pub fn positive(key: &str, v: f64) -> Result<(), SceneError> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(SceneError::range(key, v, "must be > 0"))
    }
}

pub fn at_least(key: &str, v: f64, min: f64, allowed: &str) -> Result<(), SceneError> {
    finite(key, v)?;
    if v >= min {
        Ok(())
    } else {
        Err(SceneError::range(key, v, allowed))
    }
}

/// For the sections' tests: `result` is a range error naming `key`.
#[cfg(test)]
pub fn assert_refused<T: std::fmt::Debug>(result: Result<T, SceneError>, key: &str) {
    match result {
        Err(SceneError::Range { key: named, .. }) => assert_eq!(named, key),
        other => panic!("expected {key} to be refused, got {other:?}"),
    }
}
