//! The coupled RK4 run through the project's own code path: the `Rk4`
//! integrator behind the `Integrator` trait on `Balloon<Gent, InertialLayer>`,
//! 10 M ticks of 0.01 under the open-loop excitation, printing the final state.
//!
//! `benches/rk4_vs_c.sh` times it against the same run in plain C
//! (`benches/rk4_c/coupled.c`) and checks that both print the same state.
//! An example of balloon-core, so building it under another profile compiles
//! the core and its dependencies only, not the application.
//!
//! `cargo run --release -p balloon-core --example rk4_coupled`

use balloon_core::integrate::{Integrator, Rk4};
use balloon_core::model::{Balloon, Dynamics, Excitation, Gent, InertialLayer, State, VoltageLaw};
use std::hint::black_box;

const STEPS: u64 = 10_000_000;
const TICK: f64 = 0.01;

fn main() {
    // Through black_box, as the C reference reads its parameters through
    // volatile: neither compiler may fold the model into constants.
    let model = black_box(Balloon {
        law: Gent::new(120.0),
        layer: InertialLayer::new(8.0, 0.11, 10.0, 1.0),
        pressure: 2.5,
    });
    let excitation = black_box(Excitation {
        dc: 0.1,
        ac: 0.05,
        omega: std::f64::consts::TAU / 50.0,
    });
    let mut rk4 = Rk4::new(1);
    let mut x = State::new(1.6987183085039665, 0.0);
    for n in 0..STEPS {
        // The tick loop's time, t = n·tick (core/src/tick).
        let t = n as f64 * TICK;
        x = rk4
            .advance(|s, y| model.deriv(y, excitation.at(s)), t, x, TICK)
            .expect("a fixed-step method does not fail");
    }
    println!("{:.17e} {:.17e}", x[0], x[1]);
}
