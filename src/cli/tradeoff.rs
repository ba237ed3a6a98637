//! `balloon tradeoff`: regenerate the speed-against-accuracy tables.

use super::{fail, Chain, TradeoffArgs};
use crate::exit;
use crate::plot::{self, Frame, Series, Style};
use crate::scene::Scene;
use crate::tradeoff::{self, ClosedLoopRow, Precision, StabilityRow};
use plotters::style::{BLUE, RED};
use std::fmt::Write as _;

pub fn run(args: &TradeoffArgs) -> u8 {
    let scene = match &args.scene.scene {
        Some(path) => Scene::load(path, &args.scene.overrides),
        // The work-precision scene is non-chaotic: Fig. 2's G = 8.
        None => Scene::builtin(&[&["passive.g=8".to_string()], args.scene.overrides.as_slice()].concat()),
    };
    let scene = match scene {
        Ok(s) => s,
        Err(e) => return fail(e, exit::BAD_INPUT),
    };
    let tables = tradeoff::work_precision(&scene)
        .and_then(|wp| Ok((wp, tradeoff::closed_loop(&scene)?, tradeoff::stability(&scene)?)));
    let (wp, cl, st) = match tables {
        Ok(t) => t,
        Err(e) => return fail(Chain(&e), e.exit_code()),
    };
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        return fail(format!("cannot create {}: {e}", args.out.display()), exit::OUTPUT);
    }
    let markdown = render(&wp, &cl, &st);
    let csv = |rows: Vec<String>, header: &str| format!("{header}\n{}\n", rows.join("\n"));
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
    let files = [
        (
            "work-precision.csv",
            csv(
                wp.iter()
                    .map(|p| {
                        format!(
                            "{},{},{},{},{},{}",
                            p.integrator, p.setting, p.error, p.seconds_per_period, p.steps, p.energy_drift
                        )
                    })
                    .collect(),
                "integrator,setting,error,seconds_per_period,steps,energy_drift",
            ),
        ),
        (
            "closed-loop.csv",
            csv(
                cl.iter()
                    .map(|r| format!("{},{},{},{},{}", r.g, r.kind, r.derivative, r.tick, opt(r.steady_pct)))
                    .collect(),
                "g,kind,derivative,tick,steady_max_error_pct",
            ),
        ),
        (
            "stability.csv",
            csv(
                st.iter()
                    .map(|r| {
                        format!(
                            "{},{},{},{},{},{}",
                            r.g,
                            r.kp,
                            r.kd,
                            r.derivative,
                            opt(r.predicted),
                            opt(r.simulated)
                        )
                    })
                    .collect(),
                "g,kp,kd,derivative,predicted_tick,simulated_tick",
            ),
        ),
        ("tradeoffs.md", markdown.clone()),
    ];
    for (name, text) in files {
        let path = args.out.join(name);
        if let Err(e) = std::fs::write(&path, text) {
            return fail(format!("cannot write {}: {e}", path.display()), exit::OUTPUT);
        }
    }
    let series = |name: &'static str, color| Series {
        label: name,
        points: wp
            .iter()
            .filter(|p| p.integrator == name && p.error > 0.0)
            .map(|p| (p.seconds_per_period.log10(), p.error.log10()))
            .collect(),
        color,
    };
    let frame = Frame {
        caption: "Work-precision (G = 8)",
        x_label: "log10 CPU s per period",
        y_label: "log10 |error| in λ1",
    };
    let png = args.out.join("work-precision.png");
    if let Err(e) = plot::draw(&png, &frame, Style::Line, &[series("rk4", BLUE), series("dopri5", RED)]) {
        return fail(e, exit::OUTPUT);
    }
    print!("{markdown}");
    if args.realtime {
        let bin_dir = std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(|p| p.to_path_buf()))
            .unwrap_or_default();
        let rows = match tradeoff::realtime(&scene, &bin_dir, &args.out) {
            Ok(rows) => rows,
            Err(e) => return fail(format!("realtime table: {e}"), exit::LOOP),
        };
        let mut md = String::from("\n### Realtime: PD, G = 5, 5 s per row\n\n| rate | wait | ticks | late | missing | lateness p50 µs | p99 µs | RTT p50 µs | plant CPU |\n|---|---|---|---|---|---|---|---|---|\n");
        let mut csv = String::from(
            "rate_hz,wait,ticks,late,missing,lateness_p50_us,lateness_p99_us,round_trip_p50_us,plant_cpu\n",
        );
        for r in &rows {
            // One row, shown rounded in the table and in full in the CSV.
            let cols = [
                (r.rate_hz.to_string(), format!("{} Hz", r.rate_hz)),
                (r.wait.name().to_string(), r.wait.name().to_string()),
                (r.ticks.to_string(), r.ticks.to_string()),
                (r.late.to_string(), r.late.to_string()),
                (r.missing.to_string(), r.missing.to_string()),
                (r.lateness_p50_us.to_string(), format!("{:.1}", r.lateness_p50_us)),
                (r.lateness_p99_us.to_string(), format!("{:.1}", r.lateness_p99_us)),
                (r.round_trip_p50_us.to_string(), format!("{:.1}", r.round_trip_p50_us)),
                (r.plant_cpu.to_string(), format!("{:.2}", r.plant_cpu)),
            ];
            let (full, shown): (Vec<String>, Vec<String>) = cols.into_iter().unzip();
            let _ = writeln!(csv, "{}", full.join(","));
            let _ = writeln!(md, "| {} |", shown.join(" | "));
        }
        for (name, text) in [("realtime.csv", &csv), ("realtime.md", &md)] {
            let path = args.out.join(name);
            if let Err(e) = std::fs::write(&path, text) {
                return fail(format!("cannot write {}: {e}", path.display()), exit::OUTPUT);
            }
        }
        print!("{md}");
    }
    exit::OK
}

fn render(wp: &[Precision], cl: &[ClosedLoopRow], st: &[StabilityRow]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "### Work-precision (open loop, error in λ1 at the horizon)\n");
    let _ = writeln!(
        md,
        "| integrator | tick / rtol | error | CPU µs per period | steps | energy drift |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    for p in wp {
        let _ = writeln!(
            md,
            "| {} | {} | {:.2e} | {:.1} | {} | {:.1e} |",
            p.integrator,
            if p.integrator == "rk4" {
                format!("tick {}", p.setting)
            } else {
                format!("rtol {:e}", p.setting)
            },
            p.error,
            p.seconds_per_period * 1e6,
            p.steps,
            p.energy_drift
        );
    }
    let _ = writeln!(md, "\n### Closed loop: max steady error, % of A (blank: diverged)\n");
    let _ = write!(md, "| G | kind | rate |");
    for t in tradeoff::TICKS {
        let _ = write!(md, " tick {t} |");
    }
    let _ = writeln!(md, "\n|---|---|---|{}", "---|".repeat(tradeoff::TICKS.len()));
    for chunk in cl.chunks(tradeoff::TICKS.len()) {
        let r = &chunk[0];
        let _ = write!(md, "| {} | {} | {} |", r.g, r.kind, r.derivative);
        for c in chunk {
            let _ = write!(md, " {} |", c.steady_pct.map_or(String::new(), |p| format!("{p:.4}")));
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(md, "\n### Largest stable tick of the sampled PD loop\n");
    let _ = writeln!(md, "| G | Kp | Kd | rate | predicted (linearised) | simulated |");
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    let f = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
    for r in st {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} |",
            r.g,
            r.kp,
            r.kd,
            r.derivative,
            f(r.predicted),
            f(r.simulated)
        );
    }
    md
}
