/*
 * The coupled RK4 run in plain C: 10 M steps of the model
 * Balloon<Gent, InertialLayer> (Gent Jlim = 120, layer G = 8, m = 0.11,
 * a = 10, rho = 1, P = 2.5) under the excitation 0.1 + 0.05 sin(2 pi T / 50),
 * tick 0.01, from the bench's x0, printing the final state.
 *
 * It is the reference that benches/rk4_vs_c.sh times the Rust code path
 * against (core/examples/rk4_coupled.rs). Every operation is the one
 * core/src/model and core/src/integrate/rk4.rs perform, in the same order
 * (Gent's lock-up branch included), so the comparison is of the same work.
 * One thing differs: the cube root. glibc's cbrt is 1 ulp off for about half
 * its arguments, Rust's f64::cbrt is correctly rounded, so the final states
 * agree to about 1e-13, not to the bit (tests/loops/python_plant.rs meets the same
 * difference). Build with -ffp-contract=off, as rustc never fuses a multiply
 * and an add by itself: with -march=native GCC would otherwise contract into
 * FMAs and compute something else.
 *
 * The parameters are read through volatile, as the Rust side reads the
 * model through black_box, so neither compiler folds them into constants.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>

/* The model's fields, as its constructors store them. */
static volatile double v_inv_jlim = 1.0 / 120.0;
static volatile double v_g = 8.0;
static volatile double v_g3_minus_1 = 8.0 * 8.0 * 8.0 - 1.0;
static volatile double v_m_a = 0.11 * 10.0;
static volatile double v_rho_a = 1.0 * 10.0;
static volatile double v_pressure = 2.5;
static volatile double v_dc = 0.1;
static volatile double v_ac = 0.05;
static volatile double v_omega = 6.283185307179586 / 50.0; /* TAU / 50 */

struct model {
    double inv_jlim, g, g3_minus_1, m_a, rho_a, pressure, dc, ac, omega;
};

/* Gent::stress */
static inline double gent_stress(const struct model *m, double l) {
    double inv = 1.0 / l;
    double inv2 = inv * inv;
    double inv4 = inv2 * inv2;
    double den = 1.0 - (2.0 * l * l + inv4 - 3.0) * m->inv_jlim;
    return den > 0.0 ? 2.0 * (l - inv4 * inv) / den : NAN;
}

/* Balloon::accel = InertialLayer::accel(l, ldot, membrane_force(l, phi)) */
static inline double accel(const struct model *m, double l, double ldot, double phi) {
    double l2 = l * l;
    double g = gent_stress(m, l) - l2 * (m->pressure + 2.0 * phi * phi * l);
    /* ElasticLayer::k */
    double l3 = l * l * l;
    double k = cbrt(l3 / (l3 + m->g3_minus_1));
    /* ElasticLayer::force_with_k */
    double gk = m->g * k;
    double inv1 = 1.0 / l;
    double inv2 = gk * inv1;
    double force = 0.5 * m->m_a * l * (gk - 1.0) * (4.0 + (inv1 + inv2) * (inv1 * inv1 + inv2 * inv2));
    double k2 = k * k;
    double ra_l2 = m->rho_a * l * l;
    double mass = 1.0 + ra_l2 * l * (1.0 - k);
    double quad = ra_l2 * (0.5 * k2 * k2 - 2.0 * k + 1.5);
    return -(quad * ldot * ldot + g + force) / mass;
}

/* Dynamics::deriv with Excitation::at(t) */
static inline void deriv(const struct model *m, double t, double l, double v, double *dl, double *dv) {
    double phi = m->dc + m->ac * sin(m->omega * t);
    *dl = v;
    *dv = accel(m, l, v, phi);
}

/* rk4_step, componentwise as nalgebra evaluates it */
static inline void rk4_step(const struct model *m, double t, double *l, double *v, double h) {
    double half = 0.5 * h;
    double a1, b1, a2, b2, a3, b3, a4, b4;
    deriv(m, t, *l, *v, &a1, &b1);
    deriv(m, t + half, *l + a1 * half, *v + b1 * half, &a2, &b2);
    deriv(m, t + half, *l + a2 * half, *v + b2 * half, &a3, &b3);
    deriv(m, t + h, *l + a3 * h, *v + b3 * h, &a4, &b4);
    double w = h / 6.0;
    *l = *l + (a1 + (a2 + a3) * 2.0 + a4) * w;
    *v = *v + (b1 + (b2 + b3) * 2.0 + b4) * w;
}

int main(void) {
    const struct model m = {v_inv_jlim, v_g, v_g3_minus_1, v_m_a, v_rho_a, v_pressure, v_dc, v_ac, v_omega};
    const uint64_t steps = 10000000;
    const double tick = 0.01;
    double l = 1.6987183085039665, v = 0.0;
    for (uint64_t n = 0; n < steps; n++) {
        /* the tick loop's t = n·tick; Rk4::new(1) takes one step per tick */
        rk4_step(&m, (double)n * tick, &l, &v, tick);
    }
    printf("%.17e %.17e\n", l, v);
    return 0;
}
