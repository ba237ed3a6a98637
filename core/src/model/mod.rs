//! The DE balloon's equation of motion, paper Eq. (11), in dimensionless form:
//!
//! `m(λ1)·λ1'' + ½·m'(λ1)·λ1'² + g(λ1, P, Φ) = 0`
//!
//! with `g = W'(λ1) − P·λ1² − 2Φ²·λ1³ + (layer force)` and `m` the generalised
//! mass. Dividing by `m` gives the paper's `λ1'' + q·λ1'² + r = 0`.
//!
//! A [`Balloon`] is generic over its membrane law and its layer, so that a scene
//! is assembled once ([`crate::scene::assemble`]) and the integrator then runs
//! code containing only the terms that scene uses.

pub mod equilibrium;
pub mod law;
pub mod layer;
mod voltage;

use nalgebra::Vector2;

pub use law::{ElastomerLaw, Gent, NeoHookean};
pub use layer::{ElasticLayer, InertialLayer, NoLayer, PassiveLayer};
pub use voltage::{Excitation, Held, VoltageLaw};

/// The state `(λ1, λ1')` in dimensionless time.
pub type State = Vector2<f64>;

/// What the run loop, the integrators and the analyses need of a model.
pub trait Dynamics: Copy + Send + Sync {
    /// λ1'' at stretch `l`, rate `ldot`, dimensionless voltage `phi`.
    fn accel(&self, l: f64, ldot: f64, phi: f64) -> f64;
    /// The static balance `g(λ1)` at voltage `phi`: its roots are equilibria,
    /// and `dg/dλ1 > 0` there means stable.
    fn static_force(&self, l: f64, phi: f64) -> f64;
    /// Generalised mass `m(λ1)` (1 for a massless layer or none).
    fn mass(&self, l: f64) -> f64;
    /// Potential `U(λ1)` at constant voltage and pressure: stored elastic
    /// energy minus the work of pressure and voltage, zero at λ1 = 1 unloaded.
    fn potential(&self, l: f64, phi: f64) -> f64;
    /// The stretch beyond which the model is undefined (Gent lock-up).
    fn stretch_limit(&self) -> f64;

    /// `d(λ1, λ1')/dT`.
    #[inline(always)]
    fn deriv(&self, x: &State, phi: f64) -> State {
        State::new(x[1], self.accel(x[0], x[1], phi))
    }

    /// `½·m·λ1'² + U(λ1)`: conserved when voltage and pressure are constant.
    fn energy(&self, x: &State, phi: f64) -> f64 {
        0.5 * self.mass(x[0]) * x[1] * x[1] + self.potential(x[0], phi)
    }
}

/// A DE balloon with membrane law `L` and passive layer `Y` under pressure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Balloon<L, Y> {
    pub law: L,
    pub layer: Y,
    /// Dimensionless pressure `P = (p − pa)·R1/(μ1·H1)`.
    pub pressure: f64,
}

impl<L: ElastomerLaw, Y: PassiveLayer> Balloon<L, Y> {
    /// Elastic, pressure and voltage terms of `g`, without the layer.
    #[inline(always)]
    fn membrane_force(&self, l: f64, phi: f64) -> f64 {
        let l2 = l * l;
        self.law.stress(l) - l2 * (self.pressure + 2.0 * phi * phi * l)
    }
}

impl<L: ElastomerLaw, Y: PassiveLayer> Dynamics for Balloon<L, Y> {
    #[inline(always)]
    fn accel(&self, l: f64, ldot: f64, phi: f64) -> f64 {
        self.layer.accel(l, ldot, self.membrane_force(l, phi))
    }
    fn static_force(&self, l: f64, phi: f64) -> f64 {
        self.membrane_force(l, phi) + self.layer.force(l)
    }
    fn mass(&self, l: f64) -> f64 {
        self.layer.mass(l)
    }
    fn potential(&self, l: f64, phi: f64) -> f64 {
        let l3 = l * l * l;
        self.law.energy(l) + self.layer.energy(l) - self.pressure * (l3 - 1.0) / 3.0 - 0.5 * phi * phi * (l3 * l - 1.0)
    }
    fn stretch_limit(&self) -> f64 {
        self.law.limit_stretch()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coupled(g: f64) -> Balloon<Gent, InertialLayer> {
        Balloon {
            law: Gent::new(120.0),
            layer: InertialLayer::new(g, 0.11, 10.0, 1.0),
            pressure: 2.5,
        }
    }

    #[test]
    fn static_force_is_potential_derivative() {
        let model = coupled(5.0);
        for l in [1.3, 2.5, 6.0] {
            let h = 1e-6;
            let numeric = (model.potential(l + h, 0.1) - model.potential(l - h, 0.1)) / (2.0 * h);
            let exact = model.static_force(l, 0.1);
            assert!((numeric - exact).abs() < 1e-6 * exact.abs().max(1.0));
        }
    }

    #[test]
    fn accel_matches_paper_q_and_r() {
        // Paper Eq. (11) written out literally with ρ = 1, a = 10.
        let (g_ratio, m, a, rho, jlim, p, phi) = (5.0_f64, 0.11, 10.0, 1.0, 120.0, 2.5, 0.1);
        let model = coupled(g_ratio);
        for (l1, v) in [(1.8_f64, 0.2_f64), (3.0, -0.5), (6.5, 1.0)] {
            let l2 = (1.0 + (l1.powi(3) - 1.0) / g_ratio.powi(3)).cbrt();
            let k = l1 / (g_ratio * l2);
            let q = (k.powi(4) / 2.0 - 2.0 * k + 1.5) / (1.0 / (rho * a * l1 * l1) + l1 * (1.0 - k));
            let gent = 2.0 * (l1 - l1.powi(-5)) / (1.0 - (2.0 * l1 * l1 + l1.powi(-4) - 3.0) / jlim);
            let layer = m * a * l1 * (l1 - l2) / (2.0 * l2)
                * (4.0 + (1.0 / l1 + 1.0 / l2) * (1.0 / (l1 * l1) + 1.0 / (l2 * l2)));
            let g = gent - p * l1 * l1 - 2.0 * phi * phi * l1.powi(3) + layer;
            let r = g / (1.0 + rho * a * l1.powi(3) * (1.0 - k));
            let paper = -q * v * v - r;
            let ours = model.accel(l1, v, phi);
            assert!((ours - paper).abs() < 1e-12 * paper.abs().max(1.0), "{ours} vs {paper}");
        }
    }
}
