//! `compile` rejects every malformed spec with a message that names the field, what was
//! expected and what was found.

use aplomb_model::*;
use nalgebra::{Isometry3, Matrix3, Vector3};

fn chain() -> ModelSpec {
    let mut spec = ModelSpec { name: "chain".into(), source_file: Some("chain.yaml".into()), ..Default::default() };
    spec.bodies.push(BodySpec::fixed("base", None, Isometry3::identity()));
    for (i, parent) in [(1, "base"), (2, "l1")] {
        let mut body = BodySpec::fixed(&format!("l{i}"), Some(parent), Isometry3::translation(0.0, 0.0, 0.1));
        body.joint = JointSpec::revolute(&format!("j{i}"), Vector3::y()).with_limits(-1.0, 1.0);
        body.inertial = Inertial::solid_box(0.2, Vector3::new(0.0, 0.0, 0.05), Vector3::new(0.02, 0.02, 0.1));
        body.source = Some(SourceSpan { line: 10 * i, column: 3 });
        spec.bodies.push(body);
    }
    spec
}

fn message(spec: ModelSpec) -> String {
    spec.compile().expect_err("a broken spec must not compile").to_string()
}

fn assert_mentions(text: &str, words: &[&str]) {
    for word in words {
        assert!(text.contains(word), "`{text}` should mention `{word}`");
    }
}

#[test]
fn a_valid_chain_compiles() {
    let model = chain().compile().unwrap();
    assert_eq!((model.nbody, model.nq), (3, 2));
    assert!((model.mass - 0.4).abs() < 1e-15);
}

#[test]
fn missing_parent() {
    let mut spec = chain();
    spec.bodies[2].parent = Some("nowhere".into());
    assert_mentions(&message(spec), &["chain.yaml:20:3", "bodies[2].parent", "nowhere"]);
}

#[test]
fn cycle() {
    let mut spec = chain();
    spec.bodies[1].parent = Some("l2".into());
    assert_mentions(&message(spec), &["cycle", "bodies[1].parent"]);
}

#[test]
fn duplicate_names() {
    let mut spec = chain();
    spec.bodies[2].name = "l1".into();
    assert_mentions(&message(spec), &["duplicate body name `l1`", "bodies[2].name"]);
    let mut spec = chain();
    spec.bodies[2].joint.name = "j1".into();
    assert_mentions(&message(spec), &["duplicate joint name `j1`", "bodies[2].joint.name"]);
}

#[test]
fn negative_mass() {
    let mut spec = chain();
    spec.bodies[1].inertial.mass = -0.5;
    assert_mentions(&message(spec), &["bodies[1].inertial.mass", "≥ 0", "-0.5"]);
}

#[test]
fn inertia_that_is_not_positive_definite() {
    let mut spec = chain();
    spec.bodies[1].inertial.inertia = Matrix3::from_diagonal(&Vector3::new(1e-3, -1e-3, 1e-3));
    assert_mentions(&message(spec), &["bodies[1].inertial.inertia", "positive-definite"]);
    let mut spec = chain();
    spec.bodies[1].inertial.inertia = Matrix3::from_diagonal(&Vector3::new(1e-3, 1e-3, 5e-3));
    assert_mentions(&message(spec), &["triangle inequality"]);
    let mut spec = chain();
    spec.bodies[1].inertial.inertia[(0, 1)] = 1e-4;
    assert_mentions(&message(spec), &["symmetric"]);
}

#[test]
fn limits_out_of_order() {
    let mut spec = chain();
    spec.bodies[2].joint.limits = Some([1.2, 0.5]);
    assert_mentions(&message(spec), &["bodies[2].joint.limits", "lower ≤ upper", "1.2", "0.5"]);
}

#[test]
fn two_roots_and_zero_axis_and_nan() {
    let mut spec = chain();
    spec.bodies[2].parent = None;
    assert_mentions(&message(spec), &["exactly one root", "`base`", "`l2`"]);
    let mut spec = chain();
    spec.bodies[1].joint.axis = Vector3::zeros();
    assert_mentions(&message(spec), &["bodies[1].joint.axis", "non-zero"]);
    let mut spec = chain();
    spec.bodies[1].inertial.com.x = f64::NAN;
    assert_mentions(&message(spec), &["bodies[1].inertial.com", "finite"]);
}

#[test]
fn frames_must_name_a_body() {
    let mut spec = chain();
    spec.frames.push(FrameSpec {
        name: "tool".into(),
        body: "l9".into(),
        body_from_frame: Isometry3::identity(),
        source: None,
    });
    assert_mentions(&message(spec), &["frames[0]", "tool", "l9"]);
}
