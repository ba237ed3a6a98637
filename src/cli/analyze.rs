//! `balloon analyze`.

use super::{fail, load_scene, AnalyzeArgs, Chain};
use crate::analysis::{self, report};

pub fn run(args: &AnalyzeArgs) -> u8 {
    let scene = match load_scene(&args.scene) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let a = match analysis::analyze(&scene) {
        Ok(a) => a,
        Err(e) => return fail(Chain(&e), e.exit_code()),
    };
    if let Err(e) = report::write(&args.out, &scene, &a) {
        return fail(Chain(&e), e.exit_code());
    }
    let show = |v: Option<f64>, digits: usize| v.map_or("-".into(), |v| format!("{v:.digits$}"));
    let c = &a.classification;
    let mut class = c.kind.name().to_string();
    if let Some(p) = c.period {
        class += &format!(" (period {p})");
    }
    if let Some(e) = c.envelope_period.filter(|_| c.beating) {
        class += &format!(", beating (envelope {e:.2} periods)");
    }
    println!(
        "largest Lyapunov exponent {} /t0 ({} per period), K = {}, {class}; {} periods after {}, {:.2} s wall → {}",
        show(a.largest_lyapunov, 6),
        show(a.largest_lyapunov.map(|l| l * a.period), 4),
        show(a.zero_one_k, 3),
        a.periods,
        a.transient_periods,
        a.wall_seconds,
        args.out.display()
    );
    if let Some(w) = report::compression_warning(&a) {
        eprintln!("warning: {w}");
    }
    if let Some(e) = &a.error {
        eprintln!("error: {e}");
    }
    report::exit_code(&a)
}
