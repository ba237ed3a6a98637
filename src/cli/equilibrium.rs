//! `balloon equilibrium`: the static equilibria of a scene as a table.

use super::{load_scene, SceneArgs};
use crate::exit;
use crate::integrate::Integrator;
use crate::model::equilibrium::equilibria;
use crate::model::Dynamics;
use crate::scene::{dispatch, SceneVisitor};

pub fn run(args: &SceneArgs) -> u8 {
    let scene = match load_scene(args) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let phi = scene.load.v_dc;
    println!(
        "static balance under load.pressure = {}, load.v_dc = {} (G = {}, M = {})",
        scene.load.pressure, phi, scene.passive.g, scene.passive.m
    );
    dispatch(&scene, Table { phi })
}

struct Table {
    phi: f64,
}

impl SceneVisitor for Table {
    type Output = u8;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, _: I) -> u8 {
        let eqs = equilibria(&model, self.phi);
        println!(
            "{:>14} {:>14} {:>9} {:>14} {:>12}",
            "lambda1", "dg/dlambda1", "stable", "omega_n", "period"
        );
        for e in &eqs {
            let (w, period) = match e.natural_frequency {
                Some(w) => (format!("{w:.6}"), format!("{:.4}", std::f64::consts::TAU / w)),
                None => ("-".into(), "-".into()),
            };
            println!(
                "{:>14.9} {:>14.6} {:>9} {:>14} {:>12}",
                e.lambda1, e.stiffness, e.stable, w, period
            );
        }
        match eqs.iter().find(|e| e.stable) {
            Some(e) => println!("lambda_eq = {:.9} (smallest stable)", e.lambda1),
            None => println!("lambda_eq: none (no stable equilibrium)"),
        }
        let limit = model.stretch_limit();
        if limit.is_finite() {
            println!("Gent limit: lambda1 = {limit:.9}");
        }
        exit::OK
    }
}
