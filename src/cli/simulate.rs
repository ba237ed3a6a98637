//! `balloon simulate`.

use super::{fail, print_expectations, Chain, CommandOutcome, SimulateArgs};
use crate::exit;

pub fn run(args: &SimulateArgs) -> CommandOutcome {
    let scene = match args.scene.load() {
        Ok(s) => s,
        Err(e) => return CommandOutcome::failed(None, e, exit::BAD_INPUT),
    };
    let expect = Some(scene.expect.clone());
    let summary = match crate::job::simulate(&scene, &args.out) {
        Ok(summary) => summary,
        Err(e) => return CommandOutcome::failed(expect, Chain(&e), e.exit_code()),
    };
    let lambda_eq = summary.lambda_eq.map_or("none".into(), |l| format!("{l:.6}"));
    let range = match (summary.lambda1_min, summary.lambda1_max) {
        (Some(lo), Some(hi)) => format!("[{lo:.4}, {hi:.4}]"),
        _ => "none (no tick recorded)".into(),
    };
    println!(
        "λ_eq = {lambda_eq}, {} ticks to T = {}, λ1 in {range}, {:.3} s wall → {}",
        summary.ticks,
        crate::units::Time(summary.t_end),
        summary.wall_seconds,
        args.out.display()
    );
    print_expectations(&summary);
    let code = u8::try_from(summary.exit_code).unwrap_or(exit::INTERNAL);
    if let Some(e) = &summary.error {
        fail(e, code);
    }
    super::plotted(&args.out, code, summary, None)
}
