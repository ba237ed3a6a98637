//! From a scene to concrete, monomorphised model and integrator types.
//!
//! The choice of law, layer and integrator is made once here; everything
//! downstream is generic, so the tick loop contains only the arithmetic the
//! scene needs (no branches on "is there a layer?" per step).

use super::{IntegratorKind, Law, RawScene};
use crate::integrate::{Dopri5, Integrator, Rk4};
use crate::model::{Balloon, Dynamics, ElasticLayer, ElastomerLaw, Gent, InertialLayer, NeoHookean, NoLayer};

/// Work to do once the scene's concrete types are known.
pub trait SceneVisitor {
    type Output;
    fn visit<M: Dynamics, I: Integrator + Clone>(self, model: M, integrator: I) -> Self::Output;
}

/// Every scene value [`dispatch`] builds the model from, as bits (the law,
/// the passive layer, the geometry, the pressure; not the integrator): two
/// scenes with one key have one model. What the equilibria are cached by
/// ([`crate::job::start`]); a value `with_layer` comes to read belongs here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ModelKey([u64; 8]);

impl ModelKey {
    pub fn of(scene: &RawScene) -> Self {
        let (m, p) = (&scene.material, &scene.passive);
        Self([
            m.law as u64,
            m.jlim.to_bits(),
            u64::from(p.enabled),
            p.g.to_bits(),
            p.m.to_bits(),
            p.density_ratio.to_bits(),
            scene.geometry.r1_over_h1.to_bits(),
            scene.load.pressure.to_bits(),
        ])
    }
}

/// Build the scene's model and integrator and hand them to `visitor`.
pub fn dispatch<V: SceneVisitor>(scene: &RawScene, visitor: V) -> V::Output {
    match scene.material.law {
        Law::Gent => with_layer(scene, Gent::new(scene.material.jlim), visitor),
        Law::NeoHookean => with_layer(scene, NeoHookean, visitor),
    }
}

fn with_layer<L: ElastomerLaw, V: SceneVisitor>(scene: &RawScene, law: L, visitor: V) -> V::Output {
    let p = &scene.passive;
    let a = scene.geometry.r1_over_h1;
    let pressure = scene.load.pressure;
    if !p.enabled || p.g == 1.0 {
        with_integrator(
            scene,
            Balloon {
                law,
                layer: NoLayer,
                pressure,
            },
            visitor,
        )
    } else if p.density_ratio == 0.0 {
        let layer = ElasticLayer::new(p.g, p.m, a);
        with_integrator(scene, Balloon { law, layer, pressure }, visitor)
    } else {
        let layer = InertialLayer::new(p.g, p.m, a, p.density_ratio);
        with_integrator(scene, Balloon { law, layer, pressure }, visitor)
    }
}

fn with_integrator<M: Dynamics, V: SceneVisitor>(scene: &RawScene, model: M, visitor: V) -> V::Output {
    match scene.run.integrator {
        IntegratorKind::Rk4 => visitor.visit(model, Rk4::new(scene.run.substeps)),
        IntegratorKind::Dopri5 => visitor.visit(model, Dopri5::new(scene.run.rtol, scene.run.atol)),
    }
}
