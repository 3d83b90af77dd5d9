//! The paper's walking case (sec. 4.2, figs. 17–19) on the OP3-class humanoid.

// frame- and joint-indexed loops run over several arrays at once
#![allow(clippy::needless_range_loop)]

use aplomb_description::{load_robot, Robot};
use aplomb_model::{forward_kinematics, Data, Model};
use aplomb_motion::gait::{foot_offsets, stance_phases, GaitParams};
use aplomb_motion::reduce::{hermite, reduce_motion};
use aplomb_motion::{base_offsets, Correction, CorrectionSpec, Corrector, Motion};
use nalgebra::Vector3;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

struct Case {
    robot: Robot,
    model: Model,
    motion: Motion,
    coach: Vec<Vec<f64>>,
    offsets: Vec<Vector3<f64>>,
}

fn case(robot_file: &str) -> Case {
    let robot = load_robot(format!("{ROOT}/configs/{robot_file}")).unwrap();
    let model = robot.spec.compile().unwrap();
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/op3_walk.csv")).unwrap();
    let motion = Motion::from_csv_str(&text, "op3_walk.csv").unwrap();
    let coach = motion.to_model_order(&model.joint_name, &model.zero_configuration()).unwrap();
    let offsets = base_offsets(&model, motion.base.as_deref(), motion.nframe());
    Case { robot, model, motion, coach, offsets }
}

fn correct(c: &Case, file: &str) -> (Corrector, Correction) {
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/{file}")).unwrap();
    let spec: CorrectionSpec = serde_yaml::from_str(&text).unwrap();
    let mut corrector = Corrector::new(&c.model, &spec).unwrap();
    let out = corrector.correct(&c.model, &c.motion.time, &c.coach, &c.offsets);
    (corrector, out)
}

/// Lowest z of the sole polygon corners of `sole` (0 left, 1 right) per frame, m.
fn sole_lowest(c: &Case, frames: &[Vec<f64>], sole: usize) -> Vec<f64> {
    let s = &c.robot.soles[sole];
    let body = c.model.body(&s.body).unwrap();
    let mut data = Data::new(&c.model);
    frames
        .iter()
        .zip(&c.offsets)
        .map(|(q, off)| {
            forward_kinematics(&c.model, &mut data, q);
            s.points().map(|p| (data.point_in_world(body, &p) + off).z).fold(f64::INFINITY, f64::min)
        })
        .collect()
}

/// Sole-centre x per frame.
fn sole_x(c: &Case, frames: &[Vec<f64>], body: &str, y: f64) -> Vec<f64> {
    let b = c.model.body(body).unwrap();
    let mut data = Data::new(&c.model);
    frames
        .iter()
        .zip(&c.offsets)
        .map(|(q, off)| {
            forward_kinematics(&c.model, &mut data, q);
            (data.point_in_world(b, &Vector3::new(0.024, y, -0.0305)) + off).x
        })
        .collect()
}

/// Largest backward travel of x within each stance of `foot`, m.
fn backward_slide(time: &[f64], x: &[f64], foot: usize) -> f64 {
    let mut worst: f64 = 0.0;
    for (t0, t1, f) in stance_phases(&GaitParams::default()) {
        if f != foot {
            continue;
        }
        let mut best = f64::NEG_INFINITY;
        for (t, &v) in time.iter().zip(x) {
            if *t >= t0 && *t <= t1 {
                best = best.max(v);
                worst = worst.max(best - v);
            }
        }
    }
    worst
}

fn lowest(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Largest |v(k+1) − v(k)| of any joint over frames where `keep(k)`, with v the finite-difference
/// velocity (rad/s).
fn velocity_jump(frames: &[Vec<f64>], dt: f64, keep: &dyn Fn(usize) -> bool) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 1..frames.len() - 1 {
        if keep(k) {
            for j in 0..frames[k].len() {
                let before = (frames[k][j] - frames[k - 1][j]) / dt;
                let after = (frames[k + 1][j] - frames[k][j]) / dt;
                worst = worst.max((after - before).abs());
            }
        }
    }
    worst
}

fn joint_dev(c: &Case, out: &Correction, name: &str) -> f64 {
    let j = c.model.joint(name).unwrap();
    out.trainee.iter().zip(&c.coach).map(|(a, b)| (a[j] - b[j]).abs()).fold(0.0, f64::max)
}

/// Largest lag of the trainee's sole centre behind the coach's along x, m.
fn lag(c: &Case, out: &Correction, body: &str, y: f64) -> f64 {
    let xt = sole_x(c, &out.trainee, body, y);
    let xc = sole_x(c, &c.coach, body, y);
    xt.iter().zip(&xc).map(|(t, c)| c - t).fold(0.0, f64::max)
}

#[test]
fn the_reference_walk_is_a_plausible_walk_on_the_robot_it_was_made_for() {
    let c = case("op3.yaml");
    let params = GaitParams::default();
    let phases = stance_phases(&params);
    let feet = [("l_ank_roll_link", 0.0125, 0), ("r_ank_roll_link", -0.0125, 1)];
    let mut lift = [0.0f64; 2];
    for (body, y, foot) in feet {
        let low = sole_lowest(&c, &c.coach, foot);
        let x = sole_x(&c, &c.coach, body, y);
        for (k, &t) in c.motion.time.iter().enumerate() {
            let standing = phases.iter().any(|p| p.2 == foot && t >= p.0 && t <= p.1);
            if standing {
                // the support foot is flat on the floor: every sole corner at z = 0
                assert!(low[k].abs() < 1e-9, "{body} at {t} s: lowest corner {}", low[k]);
            } else {
                assert!(low[k] > 0.0, "{body} at {t} s swings but touches: {}", low[k]);
            }
            lift[foot] = lift[foot].max(low[k]);
        }
        // and still: no slide during a stance
        assert!(backward_slide(&c.motion.time, &x, foot) < 1e-9);
        // the sole centre follows the footprints of the generator (checked from FK, not the solve)
        let rest_x = sole_x(&c, &[c.model.zero_configuration()], body, y)[0] - c.offsets[0].x;
        for (k, &t) in c.motion.time.iter().enumerate() {
            assert!((x[k] - rest_x - foot_offsets(&params, t)[foot].x).abs() < 1e-9, "{body} at {t} s");
        }
    }
    // the feet alternate: each swings twice, never both at once, and lifts by about the lift
    for t in c.motion.time.iter() {
        assert!(phases.iter().any(|p| *t >= p.0 && *t <= p.1), "no foot on the floor at {t} s");
    }
    for foot in 0..2 {
        assert_eq!(phases.iter().filter(|p| p.2 == foot).count(), if foot == 0 { 2 } else { 3 });
        assert!(lift[foot] > 0.03, "foot {foot} lifts only {:.4} m", lift[foot]);
    }
    // the torso moves forward 20 cm in 2 s
    let base = c.motion.base.as_ref().unwrap();
    assert!((base.last().unwrap().x - base[0].x - 0.2).abs() < 1e-12);
}

#[test]
fn the_walk_csv_is_the_generator_output() {
    let c = case("op3.yaml");
    let feet = ["l_ank_roll_link", "r_ank_roll_link"].map(|n| c.model.body(n).unwrap());
    let left = aplomb_motion::gait::Foot { body: feet[0], point: Vector3::new(0.024, 0.0125, -0.0305) };
    let right = aplomb_motion::gait::Foot { body: feet[1], point: Vector3::new(0.024, -0.0125, -0.0305) };
    let again = aplomb_motion::gait::walk(&c.model, [&left, &right], &c.coach[0], &GaitParams::default()).unwrap();
    let worst = again
        .angles
        .iter()
        .zip(&c.motion.angles)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-8, "configs/motions/op3_walk.csv differs from the generator by {worst} rad");
}

#[test]
fn on_the_long_shank_robot_the_walk_enters_the_floor_by_more_than_a_centimetre() {
    let c = case("op3_long_shank.yaml");
    for foot in 0..2 {
        let pen = -lowest(&sole_lowest(&c, &c.coach, foot));
        println!("coach penetration, foot {foot}: {:.2} mm", pen * 1e3);
        assert!(pen >= 0.01, "only {pen} m");
    }
}

#[test]
fn floor_plane_alone_fig17b() {
    let c = case("op3_long_shank.yaml");
    let (corrector, out) = correct(&c, "walk_floor_left.yaml");
    let before = -lowest(&sole_lowest(&c, &c.coach, 0));
    let after = (-lowest(&sole_lowest(&c, &out.trainee, 0))).max(0.0);
    let slide = backward_slide(&c.motion.time, &sole_x(&c, &out.trainee, "l_ank_roll_link", 0.0125), 0);
    let coach_slide = backward_slide(&c.motion.time, &sole_x(&c, &c.coach, "l_ank_roll_link", 0.0125), 0);
    let dev = ["l_hip_pitch", "l_knee", "l_ank_pitch"].map(|n| joint_dev(&c, &out, n));
    println!(
        "floor only: penetration {:.2} mm -> {:.4} mm; backward slide {:.2} mm (coach {:.2} mm); \
         max deviation hip {:.4} knee {:.4} ankle {:.4} rad; lag {:.2} mm",
        before * 1e3,
        after * 1e3,
        slide * 1e3,
        coach_slide * 1e3,
        dev[0],
        dev[1],
        dev[2],
        lag(&c, &out, "l_ank_roll_link", 0.0125) * 1e3
    );
    assert!(before >= 0.01);
    assert!(lowest(&sole_lowest(&c, &out.trainee, 0)) >= -0.0005, "penetration after {after}");
    // the vertical correction alone slides the support foot backward (the paper's fig. 17b)
    assert!(slide > 0.01, "slide {slide}");
    // fig. 18: the correction is spread over hip, knee and ankle, not dumped on one joint
    let total: f64 = dev.iter().sum();
    for (name, d) in ["hip", "knee", "ankle"].iter().zip(dev) {
        assert!(d > 0.15 * total && d < 0.5 * total, "{name}: {d} of {total}");
    }
    // every frame converged
    assert!(out.last_step.iter().all(|&s| s < 1e-10), "a frame did not converge");
    assert_eq!(corrector.rows.len(), 3);
}

#[test]
fn floor_and_slide_planes_fig17c() {
    let c = case("op3_long_shank.yaml");
    let (_, floor) = correct(&c, "walk_floor_left.yaml");
    let (corrector, out) = correct(&c, "walk_floor_slide_left.yaml");
    let x = sole_x(&c, &out.trainee, "l_ank_roll_link", 0.0125);
    let slide = backward_slide(&c.motion.time, &x, 0);
    let slide_floor = backward_slide(&c.motion.time, &sole_x(&c, &floor.trainee, "l_ank_roll_link", 0.0125), 0);
    let lag_plane = lag(&c, &out, "l_ank_roll_link", 0.0125);
    let lag_floor = lag(&c, &floor, "l_ank_roll_link", 0.0125);
    let pen = -lowest(&sole_lowest(&c, &out.trainee, 0));
    println!(
        "floor + slide plane: penetration {:.4} mm, backward slide {:.4} mm (floor only {:.2} mm), \
         lag behind the coach {:.3} mm (floor only {:.2} mm)",
        pen.max(0.0) * 1e3,
        slide * 1e3,
        slide_floor * 1e3,
        lag_plane * 1e3,
        lag_floor * 1e3
    );
    assert!(pen <= 0.0005);
    // the backward slide is removed …
    assert!(slide < 1e-4, "slide {slide}");
    assert!(slide_floor > 100.0 * slide.max(1e-6));
    // … without holding the foot back: it never lags the coach's by more than the plane's
    // transition zone (the floor-only trainee lags by centimetres)
    let zone = corrector.constraints[corrector.constraint("slide_left").unwrap()].thickness;
    assert!(lag_plane <= zone, "lag {lag_plane}");
    assert!(lag_floor > 0.01, "{lag_floor}");
    // each stance of the left foot has its plane placed
    let s = &corrector.constraints[corrector.constraint("slide_left").unwrap()];
    assert!(s.starts[..2].iter().all(|&k| k < c.motion.nframe()), "{:?}", s.starts);
}

#[test]
fn two_effectors_at_once_fig19() {
    let c = case("op3_long_shank.yaml");
    let (_, left_only) = correct(&c, "walk_floor_slide_left.yaml");
    let (corrector, out) = correct(&c, "walk_both_feet.yaml");
    for (foot, body, y) in [(0, "l_ank_roll_link", 0.0125), (1, "r_ank_roll_link", -0.0125)] {
        let before = -lowest(&sole_lowest(&c, &c.coach, foot));
        let after = -lowest(&sole_lowest(&c, &out.trainee, foot));
        let slide = backward_slide(&c.motion.time, &sole_x(&c, &out.trainee, body, y), foot);
        println!(
            "both feet, foot {foot}: penetration {:.2} mm -> {:.4} mm, slide {:.4} mm",
            before * 1e3,
            after.max(0.0) * 1e3,
            slide * 1e3
        );
        assert!(before >= 0.01 && after <= 0.0005 && slide < 1e-4, "foot {foot}: {before} {after} {slide}");
    }
    // the legs are independent chains: the left leg comes out as when corrected alone
    for name in ["l_hip_pitch", "l_knee", "l_ank_pitch", "l_hip_roll"] {
        let j = c.model.joint(name).unwrap();
        let d = out.trainee.iter().zip(&left_only.trainee).map(|(a, b)| (a[j] - b[j]).abs()).fold(0.0, f64::max);
        assert!(d < 1e-8, "{name}: {d}");
    }
    let max_dev = out
        .trainee
        .iter()
        .zip(&c.coach)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    println!("both feet: largest deviation from the coach {max_dev:.4} rad, {} rows", corrector.rows.len());
}

#[test]
fn where_no_constraint_acts_the_trainee_is_the_coach() {
    let c = case("op3_long_shank.yaml");
    let (corrector, out) = correct(&c, "walk_both_feet.yaml");
    for (body, leg) in [("l_ank_roll_link", "l_"), ("r_ank_roll_link", "r_")] {
        let b = c.model.body(body).unwrap();
        let rows: Vec<usize> = (0..corrector.rows.len()).filter(|&r| corrector.rows[r].body == b).collect();
        let free: Vec<usize> =
            (0..c.motion.nframe()).filter(|&k| rows.iter().all(|&r| out.factor[k][r] == 0.0)).collect();
        let joints: Vec<usize> = (0..c.model.nq).filter(|&j| c.model.joint_name[j].starts_with(leg)).collect();
        let worst = free
            .iter()
            .flat_map(|&k| joints.iter().map(move |&j| (k, j)))
            .map(|(k, j)| (out.trainee[k][j] - c.coach[k][j]).abs())
            .fold(0.0, f64::max);
        println!("{body}: {} free frames, largest |trainee - coach| {worst:.1e} rad", free.len());
        assert!(free.len() >= 10, "{body}: only {} frames without correction", free.len());
        assert!(worst <= 1e-6, "{body}: {worst}");
        // and the deviation is real elsewhere: the check can fail
        let most = (0..c.motion.nframe())
            .flat_map(|k| joints.iter().map(move |&j| (k, j)))
            .map(|(k, j)| (out.trainee[k][j] - c.coach[k][j]).abs())
            .fold(0.0, f64::max);
        assert!(most > 0.05);
    }
}

#[test]
fn joint_velocities_stay_continuous_across_the_transition_zone() {
    let c = case("op3_long_shank.yaml");
    let dt = 1.0 / GaitParams::default().rate;
    let coach_jump = velocity_jump(&c.coach, dt, &|_| true);
    let (_, out) = correct(&c, "walk_both_feet.yaml");
    let in_zone = |k: usize| (k - 1..=k + 1).any(|i| out.factor[i].iter().any(|&f| f > 0.0 && f < 1.0));
    let zone_jump = velocity_jump(&out.trainee, dt, &in_zone);
    let all_jump = velocity_jump(&out.trainee, dt, &|_| true);
    // the same correction with a 1 mm floor zone instead of 20 mm: the jump the zone removes
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/walk_both_feet.yaml")).unwrap();
    let mut spec: CorrectionSpec = serde_yaml::from_str(&text).unwrap();
    for k in spec.constraints.iter_mut().filter(|k| k.name.starts_with("floor")) {
        k.thickness = 0.001;
    }
    let thin = Corrector::new(&c.model, &spec).unwrap().correct(&c.model, &c.motion.time, &c.coach, &c.offsets);
    let thin_jump = velocity_jump(&thin.trainee, dt, &|_| true);
    println!(
        "largest joint velocity change between frames: coach {coach_jump:.2} rad/s, trainee {all_jump:.2} rad/s \
         ({zone_jump:.2} in the transition zones), with a 1 mm zone {thin_jump:.2} rad/s"
    );
    // stated bound: 3 rad/s per 10 ms frame, three times the coach's own
    assert!(all_jump <= 3.0, "{all_jump}");
    assert!(all_jump <= 3.0 * coach_jump);
    assert!(thin_jump > 1.5 * all_jump, "a thin zone should jump: {thin_jump}");
}

#[test]
fn data_reduction_keeps_every_sample_within_tolerance() {
    let c = case("op3_long_shank.yaml");
    let (_, out) = correct(&c, "walk_both_feet.yaml");
    let mut corrected = c.motion.clone();
    corrected.joints = c.model.joint_name.clone();
    corrected.angles = out.trainee.clone();
    let tolerance = 1e-3;
    let (smooth, reductions) = reduce_motion(&corrected, tolerance);
    let samples = corrected.nframe() * corrected.joints.len();
    let linear: usize = reductions.iter().map(|r| r.linear_keys).sum();
    let keys: usize = reductions.iter().map(|r| r.keys.len()).sum();
    println!("data reduction at {tolerance} rad: {samples} samples, {linear} linear keys, {keys} smooth keys");
    for (j, r) in reductions.iter().enumerate() {
        // re-evaluate the keys independently of the reduction's own re-sampling
        let kt: Vec<f64> = r.keys.iter().map(|&k| corrected.time[k]).collect();
        let kv: Vec<f64> = r.keys.iter().map(|&k| corrected.angles[k][j]).collect();
        let again = hermite(&kt, &kv, &corrected.time);
        for k in 0..corrected.nframe() {
            let e = (again[k] - corrected.angles[k][j]).abs();
            assert!(e <= tolerance, "{} at frame {k}: {e}", corrected.joints[j]);
            assert_eq!(again[k], smooth.angles[k][j]);
        }
    }
    assert!(keys < samples / 5, "{keys} keys of {samples}");
    // the re-sampled motion moves each joint by at most the tolerance: the sole may sink by
    // that much times the leg's lever arm, still within the 0.5 mm of the correction
    let low = lowest(&sole_lowest(&c, &smooth.angles, 0)).min(lowest(&sole_lowest(&c, &smooth.angles, 1)));
    println!("after reduction, lowest sole corner {:.3} mm", low * 1e3);
    assert!(low >= -0.0005, "{low}");
}

#[test]
fn the_committed_corrected_walk_is_the_correction() {
    let c = case("op3_long_shank.yaml");
    let (_, out) = correct(&c, "walk_both_feet.yaml");
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/op3_long_shank_walk_corrected.csv")).unwrap();
    let committed = Motion::from_csv_str(&text, "op3_long_shank_walk_corrected.csv").unwrap();
    let frames = committed.to_model_order(&c.model.joint_name, &c.model.zero_configuration()).unwrap();
    let worst = frames
        .iter()
        .zip(&out.trainee)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "configs/motions/op3_long_shank_walk_corrected.csv is off by {worst} rad");
    assert_eq!(committed.base, c.motion.base);
}

/// The walk written as a BVH of the common skeleton (Y up, Z forward, cm, degrees) through the
/// inverse of `mapping`, joints the mapping does not name at 0.
fn walk_as_bvh(c: &Case, mapping: &aplomb_motion::BvhMapping) -> String {
    let segments = [
        ("Hips", None),
        ("LeftUpLeg", Some(0)),
        ("LeftLeg", Some(1)),
        ("LeftFoot", Some(2)),
        ("RightUpLeg", Some(0)),
        ("RightLeg", Some(4)),
        ("RightFoot", Some(5)),
    ];
    let mut text = String::from("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    // a chain per leg: open each joint, close them after the foot's End Site
    for leg in [[1, 2, 3], [4, 5, 6]] {
        for &s in &leg {
            text.push_str(&format!(
                "JOINT {}\n{{\n OFFSET 0 -10 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n",
                segments[s].0
            ));
        }
        text.push_str("End Site\n{\n OFFSET 0 -3 0\n}\n}\n}\n}\n");
    }
    text.push_str("}\n");
    text.push_str(&format!("MOTION\nFrames: {}\nFrame Time: 0.01\n", c.motion.nframe()));
    let base = c.motion.base.as_ref().unwrap();
    let deg = 180.0 / std::f64::consts::PI;
    for k in 0..c.motion.nframe() {
        let mut row = vec![base[k].y * 100.0, base[k].z * 100.0, base[k].x * 100.0, 0.0, 0.0, 0.0];
        for &(name, _) in &segments[1..] {
            for ch in ["Zrotation", "Xrotation", "Yrotation"] {
                let m = mapping.channels.iter().find(|m| m.bvh_joint == name && format!("{:?}", m.channel) == ch);
                row.push(m.map_or(0.0, |m| {
                    let j = c.motion.joint_index(&m.joint).unwrap();
                    (c.motion.angles[k][j] - m.offset) / m.scale * deg
                }));
            }
        }
        let line: Vec<String> = row.iter().map(|v| v.to_string()).collect();
        text.push_str(&line.join(" "));
        text.push('\n');
    }
    text
}

#[test]
fn the_walk_comes_back_through_bvh_and_the_op3_mapping() {
    // a round trip of the format and the mapping mechanics (units, channel order, signs,
    // root axes); the mapping's signs themselves are read off op3.yaml's joint axes
    let c = case("op3.yaml");
    let text = std::fs::read_to_string(format!("{ROOT}/configs/motions/op3_bvh_mapping.yaml")).unwrap();
    let mapping: aplomb_motion::BvhMapping = serde_yaml::from_str(&text).unwrap();
    let bvh = aplomb_motion::Bvh::from_str(&walk_as_bvh(&c, &mapping), "walk.bvh").unwrap();
    assert_eq!(bvh.joints.len(), 7);
    let back = bvh.to_motion(&mapping).unwrap();
    let frames = back.to_model_order(&c.model.joint_name, &c.model.zero_configuration()).unwrap();
    let worst =
        frames.iter().zip(&c.coach).flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs())).fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst} rad");
    let base = c.motion.base.as_ref().unwrap();
    let path = back.base.as_ref().unwrap();
    assert!(path.iter().zip(base).all(|(a, b)| (a - b).norm() < 1e-12));
}
