//! `balloon study`: a grid over any scene keys, sharded, resumed, merged,
//! or submitted to Slurm as a job array.

use super::{fail, load_scene, progress_bar, set_jobs, MergeArgs, StudyArgs, StudyCommand, StudyRunArgs};
use crate::exit;
use crate::study::grid::Grid;
use crate::study::results::{ResultsFile, StudyFile};
use crate::study::shard::Shard;
use crate::study::slurm::{self, Request};
use crate::study::{merge, plots, spread, RunFigures, Study, StudyError};
use std::path::Path;
use std::time::{Duration, Instant};

pub fn run(args: &StudyArgs) -> u8 {
    let result = match &args.command {
        Some(StudyCommand::Merge(m)) => run_merge(m),
        None => run_study(&args.run),
    };
    match result {
        Ok(code) => code,
        Err(e) => fail(&e, e.exit_code()),
    }
}

fn run_merge(args: &MergeArgs) -> Result<u8, StudyError> {
    let merged = merge::merge(&args.dirs, &args.out)?;
    println!(
        "merged {} shards of study {}: {} runs",
        args.dirs.len(),
        merged.fingerprint,
        merged.runs
    );
    finish(&merged.study()?, &args.out)?;
    Ok(exit::OK)
}

fn run_study(args: &StudyRunArgs) -> Result<u8, StudyError> {
    let scene = match load_scene(&args.scene) {
        Ok(s) => s,
        Err(code) => return Ok(code),
    };
    let grid = Grid::parse(&args.grid)?;
    let shard = args.shard.as_deref().map_or(Ok(Shard::WHOLE), Shard::parse)?;
    if let Err(code) = set_jobs(args.jobs) {
        return Ok(code);
    }
    let study = Study::new(scene, grid)?.over(args.over.as_deref())?;
    if args.slurm {
        return submit(&study, args);
    }
    study.check(shard)?;
    std::fs::create_dir_all(&args.out).map_err(|e| StudyError::output(&args.out, e))?;
    let file = StudyFile::of(&study, shard);
    let (mut results, done) = if args.resume {
        if let Ok(old) = StudyFile::read(&args.out) {
            if old.fingerprint != study.fingerprint || old.shard != shard {
                return Err(StudyError::Refused(format!(
                    "{} holds shard {} of study {}, not shard {shard} of study {}: nothing to resume",
                    args.out.display(),
                    old.shard,
                    old.fingerprint,
                    study.fingerprint
                )));
            }
        }
        ResultsFile::resume(&args.out, &study, shard)?
    } else {
        (ResultsFile::create(&args.out, &study.grid)?, 0)
    };
    file.write(&args.out)?;
    let total = file.shard_runs;
    let bar = progress_bar(total - done, "runs");
    let started = Instant::now();
    let mut tally = Tally::default();
    study.run_shard(
        shard,
        done,
        |i, o| {
            tally.add(i, o);
            results.push(&study.grid, i, o)
        },
        || bar.inc(1),
    )?;
    results.flush()?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let ran = total - done;
    print!("shard {shard} of study {}: {total} runs", study.fingerprint);
    if done > 0 {
        print!(" ({done} resumed from {})", args.out.join("results.csv").display());
    }
    println!(
        "; {ran} run in {wall:.2} s wall ({:.1} runs/s): {} stable, {} diverged",
        ran as f64 / wall.max(1e-9),
        tally.stable,
        tally.diverged
    );
    if let Some((e, i)) = tally.best {
        println!(
            "best: {}: steady error {e:.3e} % of A (run {i})",
            study.grid.describe(i)
        );
    }
    if shard == Shard::WHOLE {
        finish(&study, &args.out)?;
    } else {
        println!("→ {} (merge the shards with `balloon study merge`)", args.out.display());
    }
    Ok(exit::OK)
}

/// A complete study's plots, its statistics over `--over`'s key, and where
/// it is.
fn finish(study: &Study, dir: &Path) -> Result<(), StudyError> {
    let results = dir.join("results.csv");
    let mut drawn = vec![plots::draw(dir, &study.grid, &results)?];
    if let Some(over) = study.over {
        let spreads = spread::write(dir, &study.grid, over, &results)?;
        println!(
            "spread over {} ({} points): {}",
            study.grid.dims[over].key,
            spreads.len(),
            dir.join(spread::FILE).display()
        );
        drawn.push(plots::draw_spread(dir, &study.grid, over, &spreads));
    }
    for plotted in drawn {
        match plotted {
            Ok(files) => {
                for f in files {
                    println!("plot: {}", f.display());
                }
            }
            Err(why) => println!("no plot: {why}"),
        }
    }
    println!("→ {}", dir.display());
    Ok(())
}

/// What the printed line counts, as rows go by.
#[derive(Default)]
struct Tally {
    stable: u64,
    diverged: u64,
    best: Option<(f64, u64)>,
}

impl Tally {
    fn add(&mut self, i: u64, o: &RunFigures) {
        self.stable += u64::from(o.stable);
        self.diverged += u64::from(o.diverged);
        if let Some(e) = o.steady_max_error_pct {
            if self.best.is_none_or(|(b, _)| e < b) {
                self.best = Some((e, i));
            }
        }
    }
}

fn submit(study: &Study, args: &StudyRunArgs) -> Result<u8, StudyError> {
    let request = Request {
        tasks: args.tasks.unwrap_or_else(|| study.runs().min(16)),
        cpus: args.jobs.unwrap_or(1),
        partition: args.partition.clone(),
        time: args.time.clone(),
    };
    request.check(study)?;
    // Every run checked here, before a node is asked for.
    study.check(Shard::WHOLE)?;
    let dir = std::path::absolute(&args.out).map_err(|e| StudyError::output(&args.out, e))?;
    let script = slurm::prepare(study, &dir, &request)?;
    if args.dry_run {
        println!(
            "wrote {}: submit it with `sbatch {}`",
            script.display(),
            script.display()
        );
        return Ok(exit::OK);
    }
    let id = slurm::submit(&script)?;
    println!(
        "submitted job {id}: {} runs in {} tasks → {}",
        study.runs(),
        request.tasks,
        dir.join("shards").display()
    );
    if !args.wait {
        println!(
            "merge when done: balloon study merge {}/shards/* --out {}",
            dir.display(),
            dir.display()
        );
        return Ok(exit::OK);
    }
    let started = Instant::now();
    slurm::wait(&id, Duration::from_secs(1), |_| {})?;
    println!("job {id} ended after {:.1} s", started.elapsed().as_secs_f64());
    // The shards' files say what completed; only when the merge refuses are
    // they read again to name each shard that failed with its log.
    let merged = slurm::merge_into(&dir, request.tasks).inspect_err(|_| {
        for (shard, log) in slurm::failed_shards(study, &dir, request.tasks) {
            eprintln!("shard {shard} did not complete: see {}", log.display());
        }
    })?;
    println!("merged {} shards: {} runs", request.tasks, merged.runs);
    finish(study, &dir)?;
    Ok(exit::OK)
}
