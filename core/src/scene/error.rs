//! Errors in a scene: each one line, naming the file or key, the value and
//! what is allowed.

/// Why a scene could not be used. Every variant maps to exit code 2.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read scene {path}: {message}")]
    Io { path: String, message: String },
    #[error("{origin}:{line}:{column}: {message}")]
    Syntax {
        origin: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{origin}: `{key}`: {message}")]
    Key {
        origin: String,
        key: String,
        message: String,
    },
    #[error("--set {arg}: {message}")]
    Override { arg: String, message: String },
    #[error("{key} = {value}: {allowed}")]
    Range {
        key: String,
        value: String,
        allowed: String,
    },
}

impl SceneError {
    /// A value out of its range.
    pub fn range(key: &str, value: impl std::fmt::Display, allowed: impl Into<String>) -> Self {
        Self::Range {
            key: key.to_string(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}
