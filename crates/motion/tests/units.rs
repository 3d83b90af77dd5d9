//! The pieces one by one: CSV and BVH reading, the reduction against brute force, the
//! correction against a direct minimisation on a two-link leg.

use aplomb_model::{forward_kinematics, BodySpec, Data, Inertial, JointSpec, Model, ModelSpec};
use aplomb_motion::reduce::{fewest_linear_keys, reduce};
use aplomb_motion::{Bvh, BvhMapping, CorrectionSpec, Corrector, Motion, MotionError};
use nalgebra::{Isometry3, Vector3};

#[test]
fn csv_round_trips_and_names_bad_input() {
    let text = "# a comment\ntime,base_x,base_y,base_z,a,b\n0,0,0,0.3,0.1,-0.2\n0.5,0.01,0,0.3,0.15,-0.25\n";
    let m = Motion::from_csv_str(text, "m.csv").unwrap();
    assert_eq!(m.joints, ["a", "b"]);
    assert_eq!(m.base.as_ref().unwrap()[1], Vector3::new(0.01, 0.0, 0.3));
    let again = Motion::from_csv_str(&m.to_csv(), "again.csv").unwrap();
    assert_eq!(again, m);
    let mut q = [0.0; 2];
    m.sample_into(0.25, &mut q);
    assert!((q[0] - 0.125).abs() < 1e-15 && (q[1] + 0.225).abs() < 1e-15);
    let bad = [
        ("time,a\n0,1\n0,2\n", "m.csv:3: time: expected more than 0 s, found 0"),
        ("t,a\n0,1\n", "m.csv:1: expected the first column `time`, found `t`"),
        ("time,base_x,a\n0,1,2\n", "m.csv:1: expected all of base_x, base_y, base_z or none"),
        ("time,a\n0,1,2\n", "m.csv:2: expected 2 values, found 3"),
    ];
    for (text, message) in bad {
        assert_eq!(Motion::from_csv_str(text, "m.csv").unwrap_err().to_string(), message);
    }
    let unknown = m.to_model_order(&["a".to_string()], &[0.0]).unwrap_err();
    assert!(matches!(unknown, MotionError::Unknown { ref name, .. } if name == "b"), "{unknown}");
}

const BVH: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -40 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 80 0 0 0 0   0 -20 0   0 30 0
0 80 2 0 0 0   0 -25 0   0 40 0
0 80 4 0 0 0   0 -30 0   0 50 0
";

#[test]
fn bvh_maps_channels_onto_robot_joints() {
    let bvh = Bvh::from_str(BVH, "walk.bvh").unwrap();
    assert_eq!(bvh.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>(), ["Hips", "LeftUpLeg", "LeftLeg"]);
    assert_eq!(bvh.joints[2].parent, Some(1));
    assert_eq!(bvh.joints[2].first_channel, 9);
    let mapping: BvhMapping = serde_yaml::from_str(
        "channels:
  - {bvh_joint: LeftUpLeg, channel: Xrotation, joint: l_hip_pitch}
  - {bvh_joint: LeftLeg, channel: Xrotation, joint: l_knee, scale: -1, offset: 0.1}
root: {bvh_joint: Hips, axes: [[Zposition, 1], [Xposition, -1], [Yposition, 1]], scale: 0.01}",
    )
    .unwrap();
    let m = bvh.to_motion(&mapping).unwrap();
    assert_eq!(m.joints, ["l_hip_pitch", "l_knee"]);
    let deg = std::f64::consts::PI / 180.0;
    assert!((m.angles[2][0] - (-30.0 * deg)).abs() < 1e-12);
    assert!((m.angles[1][1] - (-40.0 * deg + 0.1)).abs() < 1e-12);
    let base = m.base.as_ref().unwrap();
    assert!((base[2] - Vector3::new(0.04, 0.0, 0.8)).norm() < 1e-12, "{}", base[2]);
    assert!((m.time[2] - 0.0666666).abs() < 1e-9);
    m.validate("walk.bvh").unwrap();

    // mistakes name the line and the token
    let broken = BVH.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation\n    JOINT",
        "CHANNELS 3 Zrotation Xrot Yrotation\n    JOINT",
    );
    let e = Bvh::from_str(&broken, "walk.bvh").unwrap_err().to_string();
    assert_eq!(e, "walk.bvh:9: expected a channel (Xposition … Zrotation), found `Xrot`");
    let short = BVH.replace("0 80 4 0 0 0   0 -30 0   0 50 0\n", "0 80 4\n");
    let e = Bvh::from_str(&short, "walk.bvh").unwrap_err().to_string();
    assert!(e.contains("frames of") && e.contains("the file holds"), "{e}");
    let wrong = BvhMapping {
        channels: vec![aplomb_motion::ChannelMap {
            bvh_joint: "LeftFoot".into(),
            channel: aplomb_motion::BvhChannel::Xrotation,
            joint: "l_ank_pitch".into(),
            scale: 1.0,
            offset: 0.0,
        }],
        root: None,
    };
    assert_eq!(bvh.to_motion(&wrong).unwrap_err().to_string(), "BVH joint `LeftFoot` not found in the BVH hierarchy");
}

/// Whether linear interpolation between keys `i` and `j` keeps every sample between within `tol`.
fn segment_ok(t: &[f64], y: &[f64], i: usize, j: usize, tol: f64) -> bool {
    (i + 1..j).all(|k| {
        let u = (t[k] - t[i]) / (t[j] - t[i]);
        (y[i] + u * (y[j] - y[i]) - y[k]).abs() <= tol
    })
}

#[test]
fn fewest_linear_keys_matches_a_brute_force_search() {
    // a deterministic wiggly curve, 14 samples: every subset of interior keys is tried
    let t: Vec<f64> = (0..14).map(|i| i as f64 * 0.1).collect();
    let y: Vec<f64> = t.iter().map(|&x| (2.0 * x).sin() + 0.3 * (7.0 * x).cos()).collect();
    for tol in [0.01, 0.05, 0.2] {
        let keys = fewest_linear_keys(&t, &y, tol);
        assert!(keys.windows(2).all(|w| segment_ok(&t, &y, w[0], w[1], tol)));
        let mut best = usize::MAX;
        for mask in 0u32..(1 << 12) {
            let mut set = vec![0];
            set.extend((0..12).filter(|b| mask & (1 << b) != 0).map(|b| b + 1));
            set.push(13);
            if set.len() < best && set.windows(2).all(|w| segment_ok(&t, &y, w[0], w[1], tol)) {
                best = set.len();
            }
        }
        assert_eq!(keys.len(), best, "tolerance {tol}");
    }
}

#[test]
fn smooth_reduction_is_within_tolerance_and_smaller() {
    let t: Vec<f64> = (0..300).map(|i| i as f64 * 0.01).collect();
    let y: Vec<f64> = t.iter().map(|&x| (2.0 * x).sin() * (0.5 * x).cos()).collect();
    for tol in [1e-2, 1e-3, 1e-4] {
        let r = reduce(&t, &y, tol);
        assert!(r.max_error <= tol);
        assert!(r.resampled.iter().zip(&y).all(|(a, b)| (a - b).abs() <= tol));
        assert!(r.keys.len() <= r.linear_keys && r.keys.len() < t.len() / 4, "{tol}: {} keys", r.keys.len());
        assert_eq!((r.keys[0], *r.keys.last().unwrap()), (0, 299));
    }
}

/// A hanging two-link leg (thigh 0.3 m, shank 0.3 m, both about y) with a point foot.
fn leg() -> Model {
    let mut spec = ModelSpec { name: "leg".into(), ..Default::default() };
    spec.bodies.push(BodySpec::fixed("hip", None, Isometry3::translation(0.0, 0.0, 0.55)));
    let mut thigh = BodySpec::fixed("thigh", Some("hip"), Isometry3::identity());
    thigh.joint = JointSpec::revolute("hip_pitch", Vector3::y());
    thigh.inertial = Inertial::point(1.0, Vector3::new(0.0, 0.0, -0.15));
    let mut shank = BodySpec::fixed("shank", Some("thigh"), Isometry3::translation(0.0, 0.0, -0.3));
    shank.joint = JointSpec::revolute("knee", Vector3::y());
    shank.inertial = Inertial::point(0.5, Vector3::new(0.0, 0.0, -0.15));
    spec.bodies.extend([thigh, shank]);
    spec.compile().unwrap()
}

fn foot_z(model: &Model, q: &[f64]) -> f64 {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data.point_in_world(model.body("shank").unwrap(), &Vector3::new(0.0, 0.0, -0.3)).z
}

#[test]
fn a_foot_below_the_floor_comes_out_at_the_closest_posture() {
    // the coach's foot is 0.55 − 0.6 cos… below z = 0; the trainee must end on the floor at
    // the posture closest to the coach's (the fixed point of eq. 17 with f = 1)
    let model = leg();
    let spec: CorrectionSpec = serde_yaml::from_str(
        "constraints:
  - {name: floor, body: shank, points: [[0, 0, -0.3]], plane: {point: [0, 0, 0], normal: [0, 0, 1]}, thickness: 0.01}",
    )
    .unwrap();
    let coach = vec![vec![0.1, 0.1]];
    assert!(foot_z(&model, &coach[0]) < -0.02, "the coach is in the floor");
    let mut corrector = Corrector::new(&model, &spec).unwrap();
    let out = corrector.correct(&model, &[0.0], &coach, &[Vector3::zeros()]);
    let q = &out.trainee[0];
    assert!(foot_z(&model, q).abs() < 1e-12, "foot at {}", foot_z(&model, q));
    // brute force: on the floor curve (knee from the hip angle by bisection), the nearest posture
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for i in 0..=20000 {
        let hip = -0.2 + 0.8 * i as f64 / 20000.0;
        let (mut lo, mut hi) = (0.0, 2.5);
        if foot_z(&model, &[hip, lo]).signum() == foot_z(&model, &[hip, hi]).signum() {
            continue;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if foot_z(&model, &[hip, mid]).signum() == foot_z(&model, &[hip, lo]).signum() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let knee = 0.5 * (lo + hi);
        let d = (hip - 0.1).powi(2) + (knee - 0.1).powi(2);
        if d < best.0 {
            best = (d, hip, knee);
        }
    }
    assert!((q[0] - best.1).abs() < 1e-4 && (q[1] - best.2).abs() < 1e-4, "{q:?} vs {best:?}");
    assert_eq!(out.factor[0][0], 1.0);
}

#[test]
fn through_the_zone_the_trainee_joins_the_coach_smoothly() {
    // the coach's foot descends through the zone to the floor: the trainee's height is a C¹
    // function of the coach's, 0 at the floor and equal at the top of the zone
    let model = leg();
    let th = 0.02;
    let spec: CorrectionSpec = serde_yaml::from_str(&format!(
        "constraints:
  - {{name: floor, body: shank, points: [[0, 0, -0.3]], plane: {{point: [0, 0, 0], normal: [0, 0, 1]}}, thickness: {th}}}"
    ))
    .unwrap();
    // coach postures: knee bend for foot heights from 0.03 down to −0.01 (bisection on the knee)
    let heights: Vec<f64> = (0..=400).map(|i| 0.03 - 0.04 * i as f64 / 400.0).collect();
    let coach: Vec<Vec<f64>> = heights
        .iter()
        .map(|&h| {
            let (mut lo, mut hi) = (0.0, 2.0);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if foot_z(&model, &[-mid / 2.0, mid]) < h {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let k = 0.5 * (lo + hi);
            vec![-k / 2.0, k]
        })
        .collect();
    let time: Vec<f64> = (0..coach.len()).map(|k| k as f64 * 0.001).collect();
    let mut corrector = Corrector::new(&model, &spec).unwrap();
    let out = corrector.correct(&model, &time, &coach, &vec![Vector3::zeros(); coach.len()]);
    let z: Vec<f64> = out.trainee.iter().map(|q| foot_z(&model, q)).collect();
    for (k, &h) in heights.iter().enumerate() {
        if h >= th {
            assert!((z[k] - h).abs() < 1e-9, "above the zone the trainee is the coach: {} vs {h}", z[k]);
            assert!((out.trainee[k][1] - coach[k][1]).abs() < 1e-9);
        }
        if h <= 0.0 {
            assert!(z[k].abs() < 1e-9, "on the floor: {}", z[k]);
        }
        assert!(z[k] >= -1e-12 && z[k] <= h.max(0.0) + 1e-12, "{k}: {} vs coach {h}", z[k]);
    }
    // to first order the fixed point puts the trainee at (1 − s(h)) · h: f = s(h) of the blend
    let predicted = |h: f64| (1.0 - aplomb_ik::transition(h, th)) * h.max(0.0);
    let off = heights.iter().zip(&z).map(|(&h, &z)| (z - predicted(h)).abs()).fold(0.0, f64::max);
    println!("largest distance to the first-order prediction: {off:.2e} m");
    assert!(off < 2e-4, "{off}");
    // slope dz_trainee/dz_coach: 1 at the top of the zone, 0 at the floor, no jump in between;
    // the first-order curve u²(9 − 8u) peaks at 1.69 (u = 3/4)
    let slope: Vec<f64> = (0..heights.len() - 1).map(|k| (z[k + 1] - z[k]) / (heights[k + 1] - heights[k])).collect();
    let biggest_change = slope.windows(2).map(|w| (w[1] - w[0]).abs()).fold(0.0, f64::max);
    assert!(biggest_change < 0.05, "slope jumps by {biggest_change}");
    let (lo, hi) = slope.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &s| (a.min(s), b.max(s)));
    assert!(lo > -1e-6 && hi < 1.75, "slope from {lo} to {hi}");
    assert!((slope[0] - 1.0).abs() < 1e-6 && slope.last().unwrap().abs() < 1e-6);
}

#[test]
fn constraint_files_are_checked() {
    let model = leg();
    let bad = [
        ("constraints: [{name: f, body: foot, points: [[0,0,0]], plane: {point: [0,0,0], normal: [0,0,1]}, thickness: 0.01}]", "body `foot` not found"),
        ("constraints: [{name: f, body: shank, points: [[0,0,0]], thickness: 0.01}]", "exactly one of plane, cylinder, sphere"),
        ("constraints: [{name: f, body: shank, points: [[0,0,0]], plane: {point: [0,0,0], normal: [0,0,0]}, thickness: 0.01}]", "constraints[0] (f).plane.normal: expected a non-zero direction"),
        ("constraints: [{name: f, body: shank, points: [[0,0,0]], sphere: {center: [0,0,0], radius: 0.1, allowed: out}, thickness: 0.01}]", "constraints[0] (f).sphere.allowed: expected `inside` or `outside`, found out"),
        ("constraints: [{name: f, body: shank, points: [[0,0,0]], plane: {point: [0,0,0], normal: [0,0,1]}, thickness: 0.01, gate: g}]", "gate constraint (ungated) `g` not found"),
        ("constraints: [{name: f, body: shank, points: [[0,0,0]], plane: {point: [0,0,0], normal: [0,0,1]}, thickness: 0.01, windows: [[1, 0]]}]", "windows[0]: expected start < end"),
    ];
    for (text, message) in bad {
        let spec: CorrectionSpec = serde_yaml::from_str(text).unwrap();
        let e = Corrector::new(&model, &spec).unwrap_err().to_string();
        assert!(e.contains(message), "{e}");
    }
}

#[test]
fn cylinder_and_sphere_half_spaces_hold_a_point_out() {
    // the foot of the leg, swung by the coach through a spherical obstacle, goes around it
    let model = leg();
    let spec: CorrectionSpec = serde_yaml::from_str(
        "constraints:
  - {name: ball, body: shank, points: [[0, 0, -0.3]], sphere: {center: [0.0, 0, -0.09], radius: 0.05, allowed: outside}, thickness: 0.01}
  - {name: pipe, body: shank, points: [[0, 0, -0.3]], cylinder: {point: [0, 0, 0.55], axis: [0, 1, 0], radius: 0.58, allowed: inside}, thickness: 0.005}",
    )
    .unwrap();
    let coach: Vec<Vec<f64>> = (0..=200).map(|i| vec![-0.4 + 0.8 * i as f64 / 200.0, 0.1]).collect();
    let time: Vec<f64> = (0..coach.len()).map(|k| k as f64 * 0.005).collect();
    let mut corrector = Corrector::new(&model, &spec).unwrap();
    let out = corrector.correct(&model, &time, &coach, &vec![Vector3::zeros(); coach.len()]);
    let mut data = Data::new(&model);
    let shank = model.body("shank").unwrap();
    for q in &out.trainee {
        forward_kinematics(&model, &mut data, q);
        let p = data.point_in_world(shank, &Vector3::new(0.0, 0.0, -0.3));
        assert!((p - Vector3::new(0.0, 0.0, -0.09)).norm() >= 0.05 - 1e-9, "inside the ball: {p}");
        let radial = (p - Vector3::new(0.0, 0.0, 0.55)).xz().norm();
        assert!(radial <= 0.58 + 1e-9, "outside the pipe: {radial} {q:?} {:?}", out.factor);
    }
    // the coach's leg (0.5985 m) passes both: the ball at the bottom, the pipe everywhere
    assert!(out.coach_distance.iter().any(|d| d[0] < 0.0) && out.coach_distance.iter().all(|d| d[1] < 0.0));
}
