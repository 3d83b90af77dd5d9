//! Any valid tree survives MJCF export and import: same masses, inertias and forward
//! kinematics at random configurations.

use aplomb_description::{to_mjcf, MjcfOptions, Robot};
use aplomb_model::{forward_kinematics, BodySpec, Data, Inertial, JointKind, JointSpec, ModelSpec};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;

fn vec3(range: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-range..range, -range..range, -range..range).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

/// Parent seed, placement, joint kind, axis, anchor (also the com), mass, principal moments,
/// rpy of the principal axes.
type RandomBody = (usize, Isometry3<f64>, u8, Vector3<f64>, Vector3<f64>, f64, Vector3<f64>, Vector3<f64>);

fn body() -> impl Strategy<Value = RandomBody> {
    (
        0usize..100,
        (vec3(0.3), vec3(3.0)),
        0u8..3,
        vec3(1.0),
        vec3(0.05),
        0.0f64..2.0,
        (0.1f64..1.0, 0.1f64..1.0, 0.1f64..1.0).prop_map(|(a, b, c)| Vector3::new(a + b, b + c, a + c) * 1e-3),
        vec3(3.0),
    )
        .prop_map(|(p, (t, rpy), kind, axis, anchor, mass, moments, irot)| {
            let place =
                Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z));
            (p, place, kind, axis + Vector3::new(0.0, 0.0, 1.5), anchor, mass, moments, irot)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_trees_round_trip(bodies in prop::collection::vec(body(), 1..8), q in prop::collection::vec(-2.0f64..2.0, 8)) {
        let mut spec = ModelSpec { name: "random".into(), ..Default::default() };
        spec.bodies.push(BodySpec::fixed("b0", None, Isometry3::translation(0.0, 0.0, 0.5)));
        for (i, (p, place, kind, axis, anchor, mass, moments, irot)) in bodies.iter().enumerate() {
            let parent = format!("b{}", p % (i + 1));
            let mut b = BodySpec::fixed(&format!("b{}", i + 1), Some(&parent), *place);
            let kind = [JointKind::Fixed, JointKind::Revolute, JointKind::Prismatic][*kind as usize];
            b.joint = JointSpec::new(&format!("j{}", i + 1), kind, *axis);
            b.joint.anchor = *anchor;
            if i % 2 == 0 {
                b.joint.limits = Some([-1.0, 1.5]);
            }
            let r = Rotation3::from_euler_angles(irot.x, irot.y, irot.z).into_inner();
            b.inertial = Inertial { mass: *mass, com: *anchor, inertia: if *mass > 0.0 { r * Matrix3::from_diagonal(moments) * r.transpose() } else { Matrix3::zeros() } };
            spec.bodies.push(b);
        }
        let robot = Robot { spec, ..Default::default() };
        let a = robot.spec.compile().unwrap();
        let text = to_mjcf(&robot, &MjcfOptions::default()).unwrap();
        let back = Robot::from_mjcf_str(&text, "random.xml").unwrap();
        let b = back.spec.compile().unwrap();
        // the export's boundmass (1e-9 kg), honoured on import, lifts each massless body
        let raised = b.body_mass.iter().filter(|&&m| m == 1e-9).count() as f64;
        prop_assert!((a.mass + 1e-9 * raised - b.mass).abs() < 1e-12);
        prop_assert_eq!(a.nq, b.nq);
        let qa = &q[..a.nq];
        // joints in b may be numbered differently: map by name
        let mut qb = vec![0.0; b.nq];
        for j in 0..a.nq {
            qb[b.joint(&a.joint_name[j]).unwrap()] = qa[j];
        }
        let (mut da, mut db) = (Data::new(&a), Data::new(&b));
        forward_kinematics(&a, &mut da, qa);
        forward_kinematics(&b, &mut db, &qb);
        for (i, name) in a.body_name.iter().enumerate() {
            let k = b.body(name).unwrap();
            prop_assert!((da.body_position[i] - db.body_position[k]).norm() < 1e-9, "{}", name);
            prop_assert!((da.body_rotation[i] - db.body_rotation[k]).amax() < 1e-9, "{}", name);
            // boundinertia (1e-12 kg·m²) lifts the principal moments of point masses
            prop_assert!((a.body_inertia[i] - b.body_inertia[k]).amax() < 2e-12, "{}", name);
        }
    }
}
