//! `balloon sweep`: the Fig. 5 gain grid.

use super::{fail, load_scene, progress_bar, set_jobs, Chain, SweepArgs};
use crate::exit;
use crate::scene::{ControlKind, Scene, SceneError};
use crate::sweep::{self, Grid, Row};
use std::time::Instant;

pub fn run(args: &SweepArgs) -> u8 {
    let scene = match load_scene(&args.scene) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let grid = match parse(args, &scene) {
        Ok(v) => v,
        Err(e) => return fail(e, exit::BAD_INPUT),
    };
    if let Err(code) = set_jobs(args.jobs) {
        return code;
    }
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        return fail(format!("cannot create {}: {e}", args.out.display()), exit::OUTPUT);
    }
    let bar = progress_bar(grid.len() as u64, "runs");
    let started = Instant::now();
    let rows = match sweep::run_grid(&scene, &grid, || bar.inc(1)) {
        Ok(rows) => rows,
        Err(e) => return fail(Chain(&e), e.exit_code()),
    };
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let amplitude = scene.control.amplitude;
    let csv = args.out.join("sweep.csv");
    if let Err(e) = sweep::write_csv(&csv, &rows, amplitude) {
        return fail(format!("cannot write {}: {e}", csv.display()), exit::OUTPUT);
    }
    for &kind in &grid.kinds {
        let png = args.out.join(format!("sweep-{}.png", kind.name()));
        if let Err(e) = sweep::draw_heat_map(&png, &rows, kind, amplitude) {
            return fail(format!("cannot draw {e}"), exit::OUTPUT);
        }
    }
    report(&rows, &grid.kinds, wall, amplitude);
    println!("→ {}", args.out.display());
    exit::OK
}

fn parse(args: &SweepArgs, scene: &Scene) -> Result<Grid, SceneError> {
    let mut kinds = Vec::new();
    for name in args.kinds.split(',').map(str::trim) {
        let Some(kind) = [ControlKind::Pd, ControlKind::IlcPd]
            .into_iter()
            .find(|k| k.name() == name)
        else {
            return Err(SceneError::range("--kinds", name, "each kind must be pd or ilc-pd"));
        };
        // Each kind must make a valid scene (ILC-PD needs whole ticks per period).
        scene.edit(|s| s.control.kind = kind)?;
        kinds.push(kind);
    }
    Ok(Grid {
        kinds,
        kp: sweep::parse_range("--kp", &args.kp)?,
        kd: sweep::parse_range("--kd", &args.kd)?,
    })
}

fn report(rows: &[Row], kinds: &[ControlKind], wall: f64, amplitude: f64) {
    println!(
        "{:>8} {:>6} {:>7} {:>9} {:>28}",
        "kind", "runs", "stable", "diverged", "best (kp, kd): error % of A"
    );
    for &kind in kinds {
        let of_kind: Vec<&Row> = rows.iter().filter(|r| r.kind == kind).collect();
        let stable = of_kind.iter().filter(|r| r.stable).count();
        let diverged = of_kind.iter().filter(|r| r.diverged).count();
        let best = of_kind
            .iter()
            .filter_map(|r| r.steady_max_error.map(|e| (e, r)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map_or("-".to_string(), |(e, r)| {
                format!("({}, {}): {:.4}", r.kp, r.kd, 100.0 * e / amplitude)
            });
        println!(
            "{:>8} {:>6} {:>7} {:>9} {:>28}",
            kind.name(),
            of_kind.len(),
            stable,
            diverged,
            best
        );
    }
    println!(
        "{} runs in {wall:.2} s wall ({:.1} runs/s)",
        rows.len(),
        rows.len() as f64 / wall
    );
}
