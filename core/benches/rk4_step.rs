//! One RK4 step of the coupled model against the bare balloon, through the
//! project's `Integrator` trait and written out by hand.
//!
//! `cargo bench --bench rk4_step`. In the core, so that it is built at the
//! core's opt-level 3, as the daemons are, not at the application's 1.

use balloon_core::integrate::{Integrator, Rk4};
use balloon_core::model::{Balloon, Dynamics, Gent, InertialLayer, NeoHookean, NoLayer, State};
use balloon_core::model::{Excitation, VoltageLaw};
use criterion::{black_box, criterion_group, criterion_main, Criterion};

const TICK: f64 = 0.01;
const EXCITATION: Excitation = Excitation {
    dc: 0.1,
    ac: 0.05,
    omega: std::f64::consts::TAU / 50.0,
};

fn coupled() -> Balloon<Gent, InertialLayer> {
    Balloon {
        law: Gent::new(120.0),
        layer: InertialLayer::new(8.0, 0.11, 10.0, 1.0),
        pressure: 2.5,
    }
}

fn step_through_trait<M: Dynamics>(c: &mut Criterion, name: &str, model: M, x0: State) {
    c.bench_function(name, |b| {
        let mut rk4 = Rk4::new(1);
        let mut x = x0;
        let mut t = 0.0;
        b.iter(|| {
            let m = black_box(&model);
            x = rk4.advance(|s, y| m.deriv(y, EXCITATION.at(s)), t, x, TICK).unwrap();
            t += TICK;
            if t > 1000.0 {
                (t, x) = (0.0, x0);
            }
            black_box(x)
        })
    });
}

/// The coupled model's parameters, as the plain loop reads them.
#[derive(Clone, Copy)]
struct Params {
    g: f64,
    m_a: f64,
    rho_a: f64,
    p: f64,
    inv_j: f64,
}

/// The same coupled step as plain arithmetic on two floats, no traits, no
/// vectors. The parameters come through `black_box`, as the model's do in
/// the trait bench, so neither side folds them into constants.
fn plain_coupled_step(prm: &Params, t: f64, l: f64, v: f64) -> (f64, f64) {
    let Params {
        g,
        m_a,
        rho_a,
        p,
        inv_j,
    } = *prm;
    let g3m1 = g * g * g - 1.0;
    let f = |t: f64, l: f64, v: f64| -> (f64, f64) {
        let phi = 0.1 + 0.05 * (std::f64::consts::TAU / 50.0 * t).sin();
        let inv = 1.0 / l;
        let inv4 = inv * inv * inv * inv;
        let gent = 2.0 * (l - inv4 * inv) / (1.0 - (2.0 * l * l + inv4 - 3.0) * inv_j);
        let l3 = l * l * l;
        let k = (l3 / (l3 + g3m1)).cbrt();
        let gk = g * k;
        let inv2 = gk * inv;
        let layer = 0.5 * m_a * l * (gk - 1.0) * (4.0 + (inv + inv2) * (inv * inv + inv2 * inv2));
        let gs = gent - l * l * (p + 2.0 * phi * phi * l) + layer;
        let mass = 1.0 + rho_a * l3 * (1.0 - k);
        let quad = rho_a * l * l * (0.5 * k * k * k * k - 2.0 * k + 1.5);
        (v, -(quad * v * v + gs) / mass)
    };
    let h = TICK;
    let (a1, b1) = f(t, l, v);
    let (a2, b2) = f(t + 0.5 * h, l + 0.5 * h * a1, v + 0.5 * h * b1);
    let (a3, b3) = f(t + 0.5 * h, l + 0.5 * h * a2, v + 0.5 * h * b2);
    let (a4, b4) = f(t + h, l + h * a3, v + h * b3);
    (
        l + h / 6.0 * (a1 + 2.0 * (a2 + a3) + a4),
        v + h / 6.0 * (b1 + 2.0 * (b2 + b3) + b4),
    )
}

fn benches(c: &mut Criterion) {
    let x0 = State::new(1.6987183085039665, 0.0);
    step_through_trait(c, "rk4 step, coupled (Gent + inertial layer, G = 8)", coupled(), x0);
    let bare = Balloon {
        law: NeoHookean,
        layer: NoLayer,
        pressure: 0.5,
    };
    step_through_trait(
        c,
        "rk4 step, bare balloon (neo-Hookean, no layer)",
        bare,
        State::new(1.1, 0.0),
    );
    let gent_bare = Balloon {
        law: Gent::new(120.0),
        layer: NoLayer,
        pressure: 0.5,
    };
    step_through_trait(
        c,
        "rk4 step, bare balloon (Gent, no layer)",
        gent_bare,
        State::new(1.1, 0.0),
    );
    c.bench_function("rk4 step, coupled, the step function without the trait", |b| {
        let model = coupled();
        let (mut t, mut x) = (0.0, x0);
        b.iter(|| {
            let m = black_box(&model);
            let mut f = |s: f64, y: &State| m.deriv(y, EXCITATION.at(s));
            x = balloon_core::integrate::rk4_step(&mut f, t, &x, TICK);
            t += TICK;
            if t > 1000.0 {
                (t, x) = (0.0, x0);
            }
            black_box(x)
        })
    });
    c.bench_function("rk4 step, coupled, plain arithmetic", |b| {
        let (mut t, mut l, mut v) = (0.0, x0[0], 0.0);
        let params = Params {
            g: 8.0,
            m_a: 1.1,
            rho_a: 10.0,
            p: 2.5,
            inv_j: 1.0 / 120.0,
        };
        b.iter(|| {
            (l, v) = plain_coupled_step(black_box(&params), black_box(t), l, v);
            t += TICK;
            if t > 1000.0 {
                (t, l, v) = (0.0, x0[0], 0.0);
            }
            black_box(l)
        })
    });
}

criterion_group!(rk4, benches);
criterion_main!(rk4);
