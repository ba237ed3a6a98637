//! `balloon simulate`.

use super::{fail, load_scene, Chain, SimulateArgs};
use crate::exit;

pub fn run(args: &SimulateArgs) -> u8 {
    let scene = match load_scene(&args.scene) {
        Ok(s) => s,
        Err(code) => return code,
    };
    match crate::simulate::simulate(&scene, &args.out) {
        Ok(summary) => {
            let lambda_eq = summary.lambda_eq.map_or("none".into(), |l| format!("{l:.6}"));
            let range = match (summary.lambda1_min, summary.lambda1_max) {
                (Some(lo), Some(hi)) => format!("[{lo:.4}, {hi:.4}]"),
                _ => "none (no tick recorded)".into(),
            };
            println!(
                "λ_eq = {lambda_eq}, {} ticks to T = {}, λ1 in {range}, {:.3} s wall → {}",
                summary.ticks,
                summary.t_end,
                summary.wall_seconds,
                args.out.display()
            );
            if let Some(e) = &summary.error {
                eprintln!("error: {e}");
            }
            u8::try_from(summary.exit_code).unwrap_or(exit::INTERNAL)
        }
        Err(e) => fail(Chain(&e), e.exit_code()),
    }
}
