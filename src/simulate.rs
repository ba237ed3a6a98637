//! `balloon simulate`: one scene, in this process, written to a folder with
//! its plots.

use crate::job::{self, JobError};
use crate::output::Summary;
use crate::plot;
use crate::scene::{ControlKind, Scene};
use std::path::Path;

/// Run `scene` and write `trace.csv`, `poincare.csv`, `summary.json` and the
/// plots into `dir` (open loop: Fig. 2's three panels; closed loop: the
/// response against λ1d and the error, as in Figs. 3–4). The scene's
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
    plot::draw_run(dir).map_err(|e| JobError::output(dir, std::io::Error::other(e)))?;
    Ok(summary)
}
