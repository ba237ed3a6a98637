//! Constitutive laws of the dielectric elastomer membrane (paper Eq. 6).
//!
//! Each law gives the elastic part of the static balance `g` (the derivative of
//! the strain energy per unit reference volume, divided by μ1) and the energy
//! itself, for the equibiaxial stretch λ of a thin spherical membrane whose
//! first invariant is `I = 2λ² + λ⁻⁴ − 3`.

/// A hyperelastic law for the DE membrane, chosen once per scene so the
/// equation of motion is monomorphised over it.
pub trait ElastomerLaw: Copy + Send + Sync {
    /// `dW/dλ / μ1`: the elastic term of `g` in Eq. (11).
    fn stress(&self, stretch: f64) -> f64;
    /// `W / μ1`, zero in the reference state.
    fn energy(&self, stretch: f64) -> f64;
    /// The stretch at which the law locks up (infinite for neo-Hookean).
    fn limit_stretch(&self) -> f64;
}

/// First invariant of the equibiaxial stretch, `2λ² + λ⁻⁴ − 3`.
#[inline(always)]
pub fn invariant(stretch: f64) -> f64 {
    let inv2 = 1.0 / (stretch * stretch);
    2.0 * stretch * stretch + inv2 * inv2 - 3.0
}

/// Neo-Hookean membrane: `W/μ1 = I/2`, no strain stiffening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeoHookean;

impl ElastomerLaw for NeoHookean {
    #[inline(always)]
    fn stress(&self, l: f64) -> f64 {
        let inv = 1.0 / l;
        let inv2 = inv * inv;
        2.0 * (l - inv2 * inv2 * inv)
    }
    fn energy(&self, l: f64) -> f64 {
        0.5 * invariant(l)
    }
    fn limit_stretch(&self) -> f64 {
        f64::INFINITY
    }
}

/// Gent membrane: `W/μ1 = −(Jlim/2)·ln(1 − I/Jlim)`, stiffening without bound
/// as `I → Jlim`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gent {
    inv_jlim: f64,
    jlim: f64,
    limit: f64,
}

impl Gent {
    /// A Gent law with chain-extensibility limit `jlim > 0`.
    pub fn new(jlim: f64) -> Self {
        Self {
            inv_jlim: 1.0 / jlim,
            jlim,
            limit: gent_limit_stretch(jlim),
        }
    }
}

/// The stretch `λ > 1` where `2λ² + λ⁻⁴ − 3 = Jlim` (≈ 7.84 for Jlim = 120).
///
/// Solved by bisection: the invariant grows monotonically for λ > 1.
pub fn gent_limit_stretch(jlim: f64) -> f64 {
    let mut lo = 1.0;
    let mut hi = (0.5 * (jlim + 3.0)).sqrt() + 1.0;
    while invariant(hi) < jlim {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid == lo || mid == hi {
            break;
        }
        if invariant(mid) < jlim {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

impl ElastomerLaw for Gent {
    #[inline(always)]
    fn stress(&self, l: f64) -> f64 {
        let inv = 1.0 / l;
        let inv2 = inv * inv;
        let inv4 = inv2 * inv2;
        let den = 1.0 - (2.0 * l * l + inv4 - 3.0) * self.inv_jlim;
        // Past the lock-up the law has no meaning: NaN makes the integrator
        // reject the step (adaptive) or the run loop stop with a typed error.
        if den > 0.0 {
            2.0 * (l - inv4 * inv) / den
        } else {
            f64::NAN
        }
    }
    fn energy(&self, l: f64) -> f64 {
        -0.5 * self.jlim * (1.0 - invariant(l) * self.inv_jlim).ln()
    }
    fn limit_stretch(&self) -> f64 {
        self.limit
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gent_limit_for_paper_jlim() {
        let l = gent_limit_stretch(120.0);
        assert!((invariant(l) - 120.0).abs() < 1e-9);
        assert!((l - 7.842185).abs() < 1e-6);
    }

    #[test]
    fn stress_is_energy_derivative() {
        let laws: [&dyn Fn(f64) -> (f64, f64); 2] = [&|l| (NeoHookean.stress(l), NeoHookean.energy(l)), &|l| {
            (Gent::new(120.0).stress(l), Gent::new(120.0).energy(l))
        }];
        for law in laws {
            for l in [1.1, 2.0, 5.0, 7.5] {
                let h = 1e-6;
                let numeric = (law(l + h).1 - law(l - h).1) / (2.0 * h);
                assert!((numeric - law(l).0).abs() < 1e-6 * law(l).0.abs().max(1.0));
            }
        }
    }

    #[test]
    fn gent_tends_to_neo_hookean_for_large_jlim() {
        let g = Gent::new(1e12);
        assert!((g.stress(3.0) - NeoHookean.stress(3.0)).abs() < 1e-9);
    }

    #[test]
    fn gent_beyond_limit_is_nan() {
        assert!(Gent::new(120.0).stress(8.0).is_nan());
    }
}
