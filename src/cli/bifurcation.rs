//! `balloon bifurcation`: one scene key swept, each value analysed.

use super::{fail, progress_bar, set_jobs, BifurcationArgs, Chain};
use crate::analysis::bifurcation::{self, Row};
use crate::analysis::classify::Kind;
use crate::exit;
use crate::job::JobError;
use crate::scene::{AnalysisSpan, Scene, SceneError};
use std::time::Instant;

pub fn run(args: &BifurcationArgs) -> u8 {
    let scenes = match scenes(args) {
        Ok(s) => s,
        Err(e) => return fail(Chain(&e), e.exit_code()),
    };
    if let Err(code) = set_jobs(args.jobs) {
        return code;
    }
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        return fail(format!("cannot create {}: {e}", args.out.display()), exit::OUTPUT);
    }
    let bar = progress_bar(scenes.len() as u64, "values");
    let started = Instant::now();
    let rows = match bifurcation::run(&scenes, || bar.inc(1)) {
        Ok(rows) => rows,
        Err(e) => return fail(Chain(&e), e.exit_code()),
    };
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let key = args.over.split_once('=').map_or(args.over.as_str(), |(k, _)| k.trim());
    let written = bifurcation::write_points(&args.out.join("bifurcation.csv"), &rows)
        .and_then(|()| bifurcation::write_summary(&args.out.join("bifurcation-summary.csv"), &rows))
        .and_then(|()| bifurcation::draw(&args.out.join("bifurcation.png"), key, &rows));
    if let Err(e) = written {
        return fail(Chain(&e), e.exit_code());
    }
    report(&rows, wall);
    println!("→ {}", args.out.display());
    exit::OK
}

/// The scene of every value, each checked before anything runs (its keys,
/// its analysis span, and that it has an equilibrium to start from).
fn scenes(args: &BifurcationArgs) -> Result<Vec<(f64, Scene)>, JobError> {
    let (key, values) = bifurcation::parse_over(&args.over)?;
    bifurcation::check_numeric(&args.scene.load()?, &key)?;
    values
        .into_iter()
        .map(|v| {
            let mut with_value = args.scene.clone();
            with_value.overrides.push(format!("{key}={v}"));
            let scene = with_value.load().map_err(|e| match e {
                // Name the flag the user typed, not the --set it became.
                SceneError::Override { message, .. } => SceneError::range(&format!("--over {key}"), v, message),
                other => other,
            })?;
            scene.analysis_periods(AnalysisSpan::Section)?;
            crate::job::start(&scene)?;
            Ok((v, scene))
        })
        .collect()
}

fn report(rows: &[Row], wall: f64) {
    let count = |kind| rows.iter().filter(|r| r.analysis.classification.kind == kind).count();
    println!(
        "{} values: {} periodic, {} quasi-periodic, {} chaotic, {} diverged; {wall:.2} s wall",
        rows.len(),
        count(Kind::Periodic),
        count(Kind::QuasiPeriodic),
        count(Kind::Chaotic),
        count(Kind::Diverged)
    );
}
