//! The constants WGSL and Rust both hold (J bounds, stats slots, collider limits, enum codes),
//! read out of the shaders with naga and compared with the host's values, so the two can never
//! drift apart silently.

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use crate::sim::gpu::layout::{
        pack_collider, return_map_code, MAX_COLLIDERS, STAT_ACTIVE_BLOCKS, STAT_BAD, STAT_BAD_MATERIAL,
        STAT_BATCH_MAX_SPEED, STAT_FIRST_BAD_SUBSTEP, STAT_MAX_ACTIVE, STAT_MAX_SPEED, STAT_NONFINITE, STAT_OVERFLOW,
        STAT_WORDS,
    };
    use crate::sim::host::{J_MAX, J_MIN};
    use crate::sim::params::{BoundaryMode, ColliderParams, ColliderShape, ModelKind, Motion, ReturnMap};

    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Value {
        U32(u32),
        F32(f32),
    }

    /// Every named `const` of a WGSL file whose value is a scalar literal.
    fn constants(source: &str) -> HashMap<String, Value> {
        let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{}", e.emit_to_string(source)));
        let mut out = HashMap::new();
        for (_, c) in module.constants.iter() {
            let Some(name) = &c.name else { continue };
            let value = match module.global_expressions[c.init] {
                naga::Expression::Literal(naga::Literal::U32(v)) => Value::U32(v),
                naga::Expression::Literal(naga::Literal::F32(v)) => Value::F32(v),
                _ => continue,
            };
            out.insert(name.clone(), value);
        }
        out
    }

    /// The constants of p2g's composed module, which includes common.wgsl and nacc.wgsl.
    fn shader() -> HashMap<String, Value> {
        constants(
            &crate::sim::gpu::shaders::compose("p2g.wgsl", crate::sim::gpu::AtomicsMode::CompareExchange).unwrap(),
        )
    }

    #[test]
    fn wgsl_and_rust_share_the_same_constants() {
        let common = shader();
        let u = |name: &str| match common.get(name) {
            Some(Value::U32(v)) => *v,
            other => panic!("common.wgsl: `{name}` is {other:?}, expected a u32 constant"),
        };
        let f = |name: &str| match common.get(name) {
            Some(Value::F32(v)) => *v,
            other => panic!("common.wgsl: `{name}` is {other:?}, expected an f32 constant"),
        };
        assert_eq!(f("J_MIN"), J_MIN);
        assert_eq!(f("J_MAX"), J_MAX);
        assert_eq!(f("SIGMA_MIN"), crate::sim::models::SIGMA_MIN);
        assert_eq!(f("CONTACT_TOLERANCE"), crate::sim::colliders::CONTACT_TOLERANCE as f32);
        assert_eq!(u("INACTIVE"), crate::sim::gpu::layout::INACTIVE);
        assert_eq!(u("MAX_COLLIDERS") as usize, MAX_COLLIDERS);
        for (name, slot) in [
            ("STAT_ACTIVE_BLOCKS", STAT_ACTIVE_BLOCKS),
            ("STAT_OVERFLOW", STAT_OVERFLOW),
            ("STAT_MAX_SPEED", STAT_MAX_SPEED),
            ("STAT_NONFINITE", STAT_NONFINITE),
            ("STAT_BAD", STAT_BAD),
            ("STAT_BAD_MATERIAL", STAT_BAD_MATERIAL),
            ("STAT_FIRST_BAD_SUBSTEP", STAT_FIRST_BAD_SUBSTEP),
            ("STAT_BATCH_MAX_SPEED", STAT_BATCH_MAX_SPEED),
            ("STAT_MAX_ACTIVE", STAT_MAX_ACTIVE),
            ("STAT_WORDS", STAT_WORDS),
        ] {
            assert_eq!(u(name) as usize, slot, "{name}");
        }
        for kind in ModelKind::ALL {
            let name = format!("MODEL_{}", kind.name().to_uppercase());
            assert_eq!(u(&name), kind.code(), "{name}");
        }
        let collider = |shape, mode| ColliderParams { shape, mode, friction: 0.0, motion: Motion::Static };
        let ground = ColliderShape::Ground { height: 0.0 };
        let (v, t) = crate::sim::mesh_sdf::tests::box_mesh([0.0; 3], [0.1; 3]);
        let mesh = crate::sim::mesh_sdf::MeshCollider::new([0.0; 3], t, vec![v], vec![0.0], 0).unwrap().with_grid(0.05);
        for (name, shape) in [
            ("COLLIDER_GROUND", ground.clone()),
            ("COLLIDER_WALLS", ColliderShape::Walls { cells: 3 }),
            ("COLLIDER_SPHERE", ColliderShape::Sphere { center: [0.0; 3], radius: 1.0 }),
            ("COLLIDER_BOX", ColliderShape::aligned_box([0.0; 3], [1.0; 3])),
            ("COLLIDER_MESH", ColliderShape::Mesh(std::sync::Arc::new(mesh))),
        ] {
            assert_eq!(u(name), pack_collider(&collider(shape, BoundaryMode::Sticky), 0.0, [0; 3]).kind[0], "{name}");
        }
        for (name, mode) in [
            ("MODE_STICKY", BoundaryMode::Sticky),
            ("MODE_SLIP", BoundaryMode::Slip),
            ("MODE_SEPARATE", BoundaryMode::Separate),
        ] {
            assert_eq!(u(name), pack_collider(&collider(ground.clone(), mode), 0.0, [0; 3]).kind[1], "{name}");
        }
        let nacc = &common;
        for (name, map) in [
            ("RETURN_PSEUDO_CENTER", ReturnMap::PseudoCenter),
            ("RETURN_CENTER", ReturnMap::Center),
            ("RETURN_CLOSEST_POINT", ReturnMap::ClosestPoint),
        ] {
            assert_eq!(nacc.get(name), Some(&Value::U32(return_map_code(map))), "nacc.wgsl {name}");
        }
    }

    #[test]
    fn the_reader_sees_a_changed_constant() {
        let c = constants("const J_MIN: f32 = 2.0e-6;\nconst STAT_BAD: u32 = 5u;\n");
        assert_eq!(c.get("J_MIN"), Some(&Value::F32(2.0e-6)));
        assert_ne!(c.get("STAT_BAD"), Some(&Value::U32(STAT_BAD as u32)));
    }
}
