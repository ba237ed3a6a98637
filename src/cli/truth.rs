//! `balloon truth`: a run through the box judged against the box's balloon.

use super::{fail, TruthArgs};
use crate::exit;
use crate::output::write_json_atomic;
use crate::truth::{judge, Judgement, Spread, TruthError};

pub fn run(args: &TruthArgs) -> u8 {
    let judgement = match judge(&args.run, &args.truth) {
        Ok(j) => j,
        Err(e @ (TruthError::File { .. } | TruthError::Run(_))) => return fail(e, exit::BAD_INPUT),
    };
    let path = args.run.join("truth.json");
    if let Err(e) = write_json_atomic(&path, &judgement) {
        return fail(format!("{}: {e}", path.display()), exit::OUTPUT);
    }
    if args.json {
        // Numbers only: serialising cannot fail.
        println!("{}", serde_json::to_string_pretty(&judgement).unwrap_or_default());
    } else {
        print_table(&judgement);
        println!("→ {}", path.display());
    }
    exit::OK
}

fn print_table(j: &Judgement) {
    let pct = |v: Option<f64>| v.map_or_else(|| "–".to_string(), |v| format!("{v:.3} %"));
    println!("                    periods 10–20 (median)   steady window (worst)");
    for (name, t) in [
        ("true (the box's λ1)", &j.true_error),
        ("sensed (the run's)", &j.sensed_error),
    ] {
        println!(
            "  {name:<20} {:>22}   {:>20}",
            pct(t.median_10_20_pct),
            pct(t.steady_pct)
        );
    }
    let spread = |s: &Option<Spread>| match s {
        Some(s) => format!(
            "mean {:+.1} µs, |·| p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            s.mean_us, s.p50_abs_us, s.p99_abs_us, s.max_abs_us
        ),
        None => "–".into(),
    };
    println!(
        "  stamping: {} of {} fresh readings found in the box's record; stamp − truth {} (a tick is {:.0} µs)",
        j.stamping.matched,
        j.stamping.readings,
        spread(&j.stamping.error),
        j.tick_us
    );
    println!(
        "  input: {} of {} setpoints landed; after their tick was due {}",
        j.input.landed,
        j.input.ticks,
        spread(&j.input.delay)
    );
}
