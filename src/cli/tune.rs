//! `balloon tune`: search the keys' ranges for the settings with the least
//! 90th percentile of the steady error over the rig's seeds, check them on
//! held-out seeds, and write tune.json, tuned.toml and tune.png.

use super::{fail, load_scene, set_jobs, TuneArgs};
use crate::exit;
use crate::output::write_json_atomic;
use crate::plot::{self, Frame, Series, Style};
use crate::scene::DriverKind;
use crate::tune::{Evaluation, Knob, Tuned, Tuner};
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// `tune.json`.
#[derive(Serialize)]
struct Report<'a> {
    knobs: &'a [Knob],
    seeds: &'a [u64],
    held_out_seeds: &'a [u64],
    evaluations: usize,
    wall_seconds: f64,
    /// The scene's own settings and the best found: on the seeds searched
    /// over, and on the held-out ones.
    start: Judged<'a>,
    best: Judged<'a>,
    /// The best settings as TOML, to paste into a scene file.
    toml: String,
    history: &'a [Evaluation],
}

#[derive(Serialize)]
struct Judged<'a> {
    seeds: &'a Evaluation,
    held_out: &'a Evaluation,
}

pub fn run(args: &TuneArgs) -> u8 {
    let scene = match load_scene(&args.scene) {
        Ok(s) => s,
        Err(code) => return code,
    };
    if let Err(code) = set_jobs(args.jobs) {
        return code;
    }
    let plain = scene.plant.driver != DriverKind::MockRig;
    let tuner = match Tuner::new(scene, &args.tune, args.seeds, args.held_out, args.evaluations) {
        Ok(t) => t,
        Err(e) => return fail(e, exit::BAD_INPUT),
    };
    if plain {
        println!("note: the scene's plant is not the mock rig (plant.driver = \"mock-rig\"): every seed runs alike");
    }
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        return fail(format!("cannot create {}: {e}", args.out.display()), exit::OUTPUT);
    }
    let started = Instant::now();
    let done = AtomicUsize::new(0);
    let tuned = tuner.run(|e| {
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        eprintln!(
            "evaluation {n}: {} → {}",
            settings(&tuner.knobs, &e.settings),
            figure(e.objective)
        );
    });
    let wall = started.elapsed().as_secs_f64();
    match write(&args.out, &tuner, &tuned, wall) {
        Ok(()) => {
            let (start, best) = (&tuned.history[0], &tuned.history[tuned.best]);
            println!(
                "{} evaluations of {} seeds in {wall:.1} s wall",
                tuned.history.len(),
                tuner.seeds.len()
            );
            judged(&tuner, "start:", start, &tuned.start_held_out);
            judged(&tuner, "best: ", best, &tuned.best_held_out);
            println!("→ {}", args.out.display());
            exit::OK
        }
        Err(message) => fail(message, exit::OUTPUT),
    }
}

/// `label` settings, then their p90 on the searched and the held-out seeds.
fn judged(tuner: &Tuner, label: &str, searched: &Evaluation, held_out: &Evaluation) {
    println!("{label} {}", settings(&tuner.knobs, &searched.settings));
    println!(
        "  p90 {} on its seeds, {} on {} held-out seeds",
        figure(searched.objective),
        figure(held_out.objective),
        tuner.held_out.len()
    );
}

/// `control.kp = 2.000000, control.kd = 8.000000`.
fn settings(knobs: &[Knob], values: &[f64]) -> String {
    knobs
        .iter()
        .zip(values)
        .map(|(k, v)| format!("{} = {v:.6}", k.key))
        .collect::<Vec<_>>()
        .join(", ")
}

/// An objective in % of A, or "lost".
fn figure(objective: Option<f64>) -> String {
    objective.map_or("lost".into(), |v| format!("{v:.4} % of A"))
}

/// The settings `values` of `knobs` as a TOML table, nested by the keys' dots.
fn as_toml(knobs: &[Knob], values: &[f64]) -> String {
    let mut table = toml::Table::new();
    for (k, &v) in knobs.iter().zip(values) {
        let mut at = &mut table;
        let mut parts: Vec<&str> = k.key.split('.').collect();
        let last = parts.pop().unwrap_or_default();
        for part in parts {
            at = match at.entry(part).or_insert_with(|| toml::Value::Table(toml::Table::new())) {
                toml::Value::Table(t) => t,
                _ => unreachable!("a key's parts are tables"),
            };
        }
        let value = if k.integer {
            toml::Value::Integer(v as i64)
        } else {
            toml::Value::Float(v)
        };
        at.insert(last.to_string(), value);
    }
    toml::to_string(&table).unwrap_or_default()
}

fn write(dir: &Path, tuner: &Tuner, tuned: &Tuned, wall: f64) -> Result<(), String> {
    let best = &tuned.history[tuned.best];
    let report = Report {
        knobs: &tuner.knobs,
        seeds: &tuner.seeds,
        held_out_seeds: &tuner.held_out,
        evaluations: tuned.history.len(),
        wall_seconds: wall,
        start: Judged {
            seeds: &tuned.history[0],
            held_out: &tuned.start_held_out,
        },
        best: Judged {
            seeds: best,
            held_out: &tuned.best_held_out,
        },
        toml: as_toml(&tuner.knobs, &best.settings),
        history: &tuned.history,
    };
    let json = dir.join("tune.json");
    write_json_atomic(&json, &report).map_err(|e| format!("cannot write {}: {e}", json.display()))?;
    let scene = tuner
        .scene_with(&best.settings, None)
        .map_err(|e| format!("the best settings: {e}"))?;
    let text = toml::to_string(&scene).map_err(|e| format!("the tuned scene as TOML: {e}"))?;
    let path = dir.join("tuned.toml");
    std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    let evaluations: Vec<(f64, f64)> = tuned
        .history
        .iter()
        .enumerate()
        .filter_map(|(i, e)| Some(((i + 1) as f64, e.objective.filter(|&v| v > 0.0)?.log10())))
        .collect();
    let mut best_so_far = Vec::new();
    for &(i, v) in &evaluations {
        let low = best_so_far.last().map_or(v, |&(_, b): &(f64, f64)| b.min(v));
        best_so_far.push((i, low));
    }
    let frame = Frame {
        caption: "90th percentile over the seeds of the steady max error (lost evaluations left out)",
        x_label: "evaluation",
        y_label: "log10 steady max error, % of A",
    };
    let series = [
        Series {
            label: "evaluation",
            points: evaluations,
            color: plotters::style::RGBColor(31, 119, 180),
        },
        Series {
            label: "best so far",
            points: best_so_far,
            color: plotters::style::RGBColor(214, 39, 40),
        },
    ];
    plot::draw(&dir.join("tune.png"), &frame, Style::Line, &series)
}
