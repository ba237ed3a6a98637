//! `balloon simulate`: one scene, in this process, written to a folder (its
//! plots are drawn from the folder afterwards, by the command: a plot that
//! cannot be drawn does not take the run's verdict with it).

use crate::job::{self, JobError};
use crate::output::Summary;
use crate::scene::{ControlKind, Scene};
use std::path::Path;

/// Run `scene` and write `trace.csv`, `poincare.csv`, `summary.json` and
/// `run.mcap` into `dir`. The scene's
/// `[expect]` is checked before the summary is written (exit 6 in it for a
/// missed bound), so `summary.json` and `run.mcap`'s summary message agree.
pub fn simulate(scene: &Scene, dir: &Path) -> Result<Summary, JobError> {
    job::in_process(scene)?;
    let start = job::start(scene)?;
    if scene.control.kind != ControlKind::None {
        start.require_lambda_eq(scene)?;
    }
    let summary = job::record(scene, &start, dir, job::Expectations::Evaluate, |recorder| {
        Ok((job::observe_from(scene, &start, recorder)?, None))
    })?;
    Ok(summary)
}
