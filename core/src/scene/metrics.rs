//! `[metrics]`: how a closed loop is scored.

use serde::{Deserialize, Serialize};

/// The scoring window. It is checked with the other sections
/// (`scene/consistency.rs`): it must fit in the run, and only a closed loop
/// is scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Metrics {
    /// First and last period (1-based, inclusive) of the steady-state window;
    /// absent: [10, 20] for pd, [15, 20] for ilc-pd.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steady_periods: Option<[u32; 2]>,
}
