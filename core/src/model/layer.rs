//! The protective passive layer (neo-Hookean, paper Eq. 7) and the way it
//! enters the equation of motion.
//!
//! With `k = r1/r2 = λ1/(G·λ2)` and incompressibility
//! `G³(λ2³ − 1) = λ1³ − 1`, the layer adds to Eq. (11):
//! - a static force `M·a·λ1(λ1 − λ2)/(2λ2)·[4 + (1/λ1 + 1/λ2)(1/λ1² + 1/λ2²)]`,
//! - an added mass `ρ·a·λ1³(1 − k)` (relative to the membrane's own),
//! - a velocity-squared term `ρ·a·λ1²(k⁴/2 − 2k + 3/2)·λ1'²`, which is half the
//!   derivative of that added mass (the Lagrangian form `m·λ'' + ½m'·λ'² + U' = 0`).
//!
//! Each variant finishes the acceleration itself, so a scene without a layer, or
//! with a massless one, runs none of the arithmetic it does not need.

/// How the passive layer turns the membrane's static force into λ1''.
pub trait PassiveLayer: Copy + Send + Sync {
    /// λ1'' given the membrane's own static force `g_membrane` (elastic,
    /// pressure and voltage terms of Eq. 11).
    fn accel(&self, l: f64, ldot: f64, g_membrane: f64) -> f64;
    /// The layer's static force (its term of `g`).
    fn force(&self, l: f64) -> f64;
    /// The generalised mass `m(λ1)` in units of the membrane's mass.
    fn mass(&self, l: f64) -> f64;
    /// The layer's elastic energy in units of `4πR1²H1·μ1`.
    fn energy(&self, l: f64) -> f64;
}

/// No layer: the bare balloon, `λ1'' = −g`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoLayer;

impl PassiveLayer for NoLayer {
    #[inline(always)]
    fn accel(&self, _l: f64, _ldot: f64, g: f64) -> f64 {
        -g
    }
    fn force(&self, _l: f64) -> f64 {
        0.0
    }
    fn mass(&self, _l: f64) -> f64 {
        1.0
    }
    fn energy(&self, _l: f64) -> f64 {
        0.0
    }
}

/// An elastic layer whose inertia is neglected (`ρ2/ρ1 = 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElasticLayer {
    g: f64,
    g3_minus_1: f64,
    /// `M·a`, the layer's stiffness relative to the membrane.
    m_a: f64,
}

impl ElasticLayer {
    /// A layer of radius ratio `g = R2/R1 ≥ 1`, modulus ratio `m = μ2/μ1`,
    /// on a membrane of aspect `a = R1/H1`.
    pub fn new(g: f64, m: f64, a: f64) -> Self {
        Self {
            g,
            g3_minus_1: g * g * g - 1.0,
            m_a: m * a,
        }
    }

    /// `k = λ1/(G·λ2)` from `k³ = λ1³/(λ1³ + G³ − 1)`: one cube root, no λ2.
    #[inline(always)]
    fn k(&self, l: f64) -> f64 {
        let l3 = l * l * l;
        (l3 / (l3 + self.g3_minus_1)).cbrt()
    }

    #[inline(always)]
    fn force_with_k(&self, l: f64, k: f64) -> f64 {
        // λ1/λ2 = G·k, so λ1(λ1 − λ2)/λ2 = λ1(G·k − 1): exactly zero at G = 1.
        let gk = self.g * k;
        let inv1 = 1.0 / l;
        let inv2 = gk * inv1; // 1/λ2
        0.5 * self.m_a * l * (gk - 1.0) * (4.0 + (inv1 + inv2) * (inv1 * inv1 + inv2 * inv2))
    }

    /// The outer stretch λ2 for a given λ1.
    pub fn outer_stretch(&self, l: f64) -> f64 {
        l / (self.g * self.k(l))
    }
}

impl PassiveLayer for ElasticLayer {
    #[inline(always)]
    fn accel(&self, l: f64, _ldot: f64, g: f64) -> f64 {
        -(g + self.force(l))
    }
    #[inline(always)]
    fn force(&self, l: f64) -> f64 {
        self.force_with_k(l, self.k(l))
    }
    fn mass(&self, _l: f64) -> f64 {
        1.0
    }
    /// `(M·a/2)(λ1³ − 1)[F(λ1) − F(λ2)]` with `F(λ) = −(2λ² + 2λ + 1)/(λ(λ² + λ + 1))`,
    /// the closed form of `∫ (μ2/2)(2λ² + λ⁻⁴ − 3) dV` over the layer.
    fn energy(&self, l: f64) -> f64 {
        let f = |x: f64| -(2.0 * x * x + 2.0 * x + 1.0) / (x * (x * x + x + 1.0));
        0.5 * self.m_a * (l * l * l - 1.0) * (f(l) - f(self.outer_stretch(l)))
    }
}

/// An elastic layer with inertia, density ratio `ρ = ρ2/ρ1 > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InertialLayer {
    elastic: ElasticLayer,
    /// `ρ·a`, the layer's mass relative to the membrane's.
    rho_a: f64,
}

impl InertialLayer {
    /// A massive layer; see [`ElasticLayer::new`] for `g`, `m`, `a`.
    pub fn new(g: f64, m: f64, a: f64, density_ratio: f64) -> Self {
        Self {
            elastic: ElasticLayer::new(g, m, a),
            rho_a: density_ratio * a,
        }
    }
}

impl PassiveLayer for InertialLayer {
    #[inline(always)]
    fn accel(&self, l: f64, ldot: f64, g: f64) -> f64 {
        let k = self.elastic.k(l);
        let force = self.elastic.force_with_k(l, k);
        let k2 = k * k;
        let ra_l2 = self.rho_a * l * l;
        let mass = 1.0 + ra_l2 * l * (1.0 - k);
        let quad = ra_l2 * (0.5 * k2 * k2 - 2.0 * k + 1.5);
        -(quad * ldot * ldot + g + force) / mass
    }
    fn force(&self, l: f64) -> f64 {
        self.elastic.force(l)
    }
    fn mass(&self, l: f64) -> f64 {
        1.0 + self.rho_a * l * l * l * (1.0 - self.elastic.k(l))
    }
    fn energy(&self, l: f64) -> f64 {
        self.elastic.energy(l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_force_is_energy_derivative() {
        for g in [1.5, 3.0, 5.0, 8.0] {
            let layer = ElasticLayer::new(g, 0.11, 10.0);
            for l in [1.2, 2.0, 5.0] {
                let h = 1e-6;
                let numeric = (layer.energy(l + h) - layer.energy(l - h)) / (2.0 * h);
                let rel = (numeric - layer.force(l)).abs() / layer.force(l).abs();
                assert!(rel < 1e-7, "g={g} l={l} rel={rel}");
            }
        }
    }

    #[test]
    fn velocity_term_is_half_mass_derivative() {
        // λ'' = −(½m'·λ'² + g)/m, so with g = 0 and λ' = 1: λ'' = −½m'/m.
        let layer = InertialLayer::new(5.0, 0.0, 10.0, 1.0);
        for l in [1.2, 2.0, 5.0] {
            let h = 1e-6;
            let dm = (layer.mass(l + h) - layer.mass(l - h)) / (2.0 * h);
            let expected = -0.5 * dm / layer.mass(l);
            assert!((layer.accel(l, 1.0, 0.0) - expected).abs() < 1e-7 * expected.abs());
        }
    }

    #[test]
    fn unit_radius_ratio_is_no_layer() {
        let layer = InertialLayer::new(1.0, 0.11, 10.0, 1.0);
        for l in [1.0, 1.5, 4.0, 7.0] {
            assert_eq!(layer.accel(l, 0.3, 2.0), NoLayer.accel(l, 0.3, 2.0));
            assert_eq!(layer.mass(l), 1.0);
            assert_eq!(layer.energy(l), 0.0);
        }
    }
}
