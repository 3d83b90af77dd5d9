//! The paper's cases (Boulic & Mas sec. 4.1) on the robots in `configs/`. Each writes a CSV
//! into `$CARGO_TARGET_DIR/ik-figures` (or the temp directory), and runs on the solver's fast
//! route and on the reference SVD route, whose final postures must agree.

mod common;

use std::fmt::Write as _;

use aplomb_ik::{support_torque_cost, Axes, Behaviour, Boundary, Solver, SolverParams, Task};
use aplomb_model::{center_of_mass, fix_support_here, forward_kinematics, Data, Model};
use common::{configs, figure_dir, load};
use nalgebra::{Rotation3, Vector2, Vector3};

fn frame_point(model: &Model, name: &str) -> (usize, Vector3<f64>) {
    let f = model.frame(name).unwrap_or_else(|| panic!("frame {name}"));
    (model.frame_body[f], model.frame_translation[f])
}

/// Runs a case on the fast route and on the reference SVD route ([`SolverParams::fast_route`]);
/// their final postures must agree to 1e-9 (rounding, over all the case's iterations).
/// Returns the fast route's result.
fn on_both_routes<T>(what: &str, run: impl Fn(bool) -> (Vec<f64>, T)) -> (Vec<f64>, T) {
    let (reference, _) = run(false);
    let (q, out) = run(true);
    let diff = q.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    println!("{what}: the routes' final postures differ by {diff:.1e} rad");
    assert!(diff < 1e-9, "{what}: the fast route ends {diff:e} rad from the reference");
    (q, out)
}

/// Signed distance of `p` to the convex polygon `poly` (counter-clockwise), positive inside.
fn polygon_margin(poly: &[Vector2<f64>], p: Vector2<f64>) -> f64 {
    let mut margin = f64::INFINITY;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let edge = b - a;
        let inward = Vector2::new(-edge.y, edge.x).normalize();
        margin = margin.min(inward.dot(&(p - a)));
    }
    margin
}

#[test]
fn fern_unrolls_under_support_torque_minimisation_alone() {
    let (_, model) = load(&configs().join("fern.yaml"));
    let mut data = Data::new(&model);
    // a straight stem of 3 segments carrying the fiddle head rolled up (13 joints at 0.9 rad)
    let mut q0 = vec![0.9; model.nq];
    q0[..3].fill(0.0);
    let gain = 20.0;
    forward_kinematics(&model, &mut data, &q0);
    center_of_mass(&model, &mut data);
    let support = data.joint_origin[0];
    let start_cost = support_torque_cost(&model, &data, &support);
    let start_height = data.com.z;
    let (q, (cost, data, csv)) = on_both_routes("fern", |fast_route| {
        let params = SolverParams { max_iterations: 1, max_joint_step: 0.05, fast_route, ..Default::default() };
        let mut solver =
            Solver::new(&model, vec![], vec![Behaviour::SupportTorque { gain, support_point: support }], params)
                .unwrap();
        let (mut q, mut data) = (q0.clone(), data.clone());
        let mut csv = String::from("tick,cost_n2m2,com_x,com_z,tip_x,tip_z\n");
        let tip = frame_point(&model, "tip");
        let mut cost = start_cost;
        for tick in 0..3000 {
            solver.solve(&model, &mut data, &mut q);
            center_of_mass(&model, &mut data);
            cost = support_torque_cost(&model, &data, &support);
            let t = data.point_in_world(tip.0, &tip.1);
            writeln!(csv, "{tick},{cost:.9e},{:.6},{:.6},{:.6},{:.6}", data.com.x, data.com.z, t.x, t.z).unwrap();
            if cost < 1e-4 * start_cost {
                break;
            }
        }
        (q, (cost, data, csv))
    });
    std::fs::write(figure_dir().join("fern_support_torque.csv"), csv).unwrap();
    println!("fern: C_S {start_cost:.4e} → {cost:.4e} N²m², CoM height {start_height:.4} → {:.4} m", data.com.z);
    assert!(cost < 0.01 * start_cost, "C_S fell only to {:.2} % of its start", 100.0 * cost / start_cost);
    assert!(data.com.z > start_height + 0.02, "the centre of mass rises: {start_height} → {}", data.com.z);
    for (j, x) in q.iter().enumerate() {
        let [lo, hi] = model.joint_limits[j];
        assert!(*x >= lo && *x <= hi);
    }
}

/// Where the water is, from the beak's rest position: 4 cm forward, 3 cm above the toes (m).
const WX: f64 = 0.04;
const WZ: f64 = 0.03;

/// The bird drinks: beak down to the water, oriented down; with or without the CoM level.
fn bird_drinks(cascaded: bool, fast_route: bool) -> (Vec<f64>, (f64, f64, f64, String)) {
    let (_, model) = load(&configs().join("bird.yaml"));
    let mut data = Data::new(&model);
    let mut q = model.zero_configuration();
    forward_kinematics(&model, &mut data, &q);
    center_of_mass(&model, &mut data);
    let palm = data.joint_origin[model.joint("palm").unwrap()];
    let rest_offset = data.com.x - palm.x;
    let (head, beak) = frame_point(&model, "beak");
    let start = data.point_in_world(head, &beak);
    let water = Vector3::new(start.x + WX, 0.0, WZ);
    let down = Rotation3::from_axis_angle(&Vector3::y_axis(), 1.2).into_inner() * data.body_rotation[head];
    let reach = vec![
        Task::position(head, beak, water).with_axes(Axes::X | Axes::Z),
        Task::orientation(head, down).with_axes(Axes::RY).with_weight(0.05),
    ];
    let mut levels = vec![reach];
    if cascaded {
        // the centre of mass over the palm joint (the support), below the reach
        levels.push(vec![Task::center_of_mass(Axes::X, Vector3::new(palm.x, 0.0, 0.0))]);
    }
    let params = SolverParams { max_iterations: 1, fast_route, ..Default::default() };
    let mut solver = Solver::new(&model, levels, vec![], params).unwrap();
    let mut csv = String::from("tick,beak_error_m,com_offset_from_palm_m\n");
    let mut report = None;
    for tick in 0..1500 {
        let r = solver.solve(&model, &mut data, &mut q);
        center_of_mass(&model, &mut data);
        writeln!(csv, "{tick},{:.9e},{:.9e}", r.residuals()[0], data.com.x - palm.x).unwrap();
        report = Some(r);
    }
    let beak_error = (data.point_in_world(head, &beak) - water).xz().norm();
    let _ = report;
    let offset = data.com.x - palm.x;
    (q, (beak_error, rest_offset, offset, csv))
}

#[test]
fn bird_drinking_keeps_its_balance_only_with_cascaded_control() {
    let (_, (beak_c, rest, offset_c, csv_c)) = on_both_routes("bird, cascaded", |fast| bird_drinks(true, fast));
    let (_, (beak_ik, _, offset_ik, csv_ik)) = on_both_routes("bird, IK alone", |fast| bird_drinks(false, fast));
    std::fs::write(figure_dir().join("bird_cascaded.csv"), csv_c).unwrap();
    std::fs::write(figure_dir().join("bird_ik_alone.csv"), csv_ik).unwrap();
    println!(
        "bird: rest CoM offset from the palm {:.2} mm; cascaded {:.3} mm (beak {:.2e} m), IK alone {:.1} mm (beak {:.2e} m)",
        rest * 1e3,
        offset_c * 1e3,
        beak_c,
        offset_ik * 1e3,
        beak_ik
    );
    assert!(beak_c < 1e-4 && beak_ik < 1e-4, "both reach the water: {beak_c}, {beak_ik}");
    assert!(offset_c.abs() < 1e-3, "cascaded: CoM {offset_c} m from the palm joint");
    assert!((offset_ik - rest).abs() > 1e-2, "IK alone moves the CoM by centimetres, found {} m", offset_ik - rest);
}

#[test]
fn op3_on_the_right_foot_reaches_far_front_left_and_keeps_its_centre_of_mass_over_the_sole() {
    let (robot, model) = load(&configs().join("op3.yaml"));
    let mut data = Data::new(&model);
    let mut q = model.zero_configuration();
    for (name, v) in
        [("r_knee", 0.4), ("r_hip_pitch", -0.2), ("r_ank_pitch", -0.2), ("l_sho_roll", 1.2), ("l_el", -1.0)]
    {
        q[model.joint(name).unwrap()] = v;
    }
    forward_kinematics(&model, &mut data, &q);
    let right = model.body("r_ank_roll_link").unwrap();
    fix_support_here(&model, &mut data, right);
    center_of_mass(&model, &mut data);
    let sole = robot.sole("right").expect("right sole");
    let poly: Vec<Vector2<f64>> = sole.points().map(|p| data.point_in_world(right, &p).xy()).collect();
    let centre = poly.iter().fold(Vector2::zeros(), |a, p| a + p) / poly.len() as f64;
    let (hand_body, hand_point) = frame_point(&model, "l_hand");
    let start = data.point_in_world(hand_body, &hand_point);
    let target = start + Vector3::new(0.12, 0.08, 0.0);
    let (lfoot, lpoint) = frame_point(&model, "l_foot");
    let ground = data.point_in_world(right, &Vector3::new(0.0, 0.0, sole.z)).z;
    let levels = vec![
        vec![
            Task::center_of_mass(Axes::X | Axes::Y, Vector3::new(centre.x, centre.y, 0.0)),
            // the free foot stays above the ground
            Task::half_space(
                lfoot,
                lpoint,
                Boundary::Plane { point: Vector3::new(0.0, 0.0, ground + 0.01), normal: Vector3::z() },
                0.005,
            ),
        ],
        vec![Task::position(hand_body, hand_point, target)],
    ];
    let (_, (margin, data, csv)) = on_both_routes("op3", |fast_route| {
        let params = SolverParams { max_iterations: 1, fast_route, ..Default::default() };
        let mut solver =
            Solver::new(&model, levels.clone(), vec![Behaviour::posture(0.02, q.clone())], params).unwrap();
        let (mut q, mut data) = (q.clone(), data.clone());
        let mut csv = String::from("tick,hand_error_m,com_margin_m\n");
        let mut margin = 0.0;
        for tick in 0..600 {
            let r = solver.solve(&model, &mut data, &mut q);
            center_of_mass(&model, &mut data);
            margin = polygon_margin(&poly, data.com.xy());
            writeln!(csv, "{tick},{:.9e},{margin:.6}", r.residuals()[1]).unwrap();
            assert!(margin >= 0.005, "tick {tick}: CoM margin {margin} m");
        }
        (q, (margin, data, csv))
    });
    std::fs::write(figure_dir().join("op3_reach_front_left.csv"), csv).unwrap();
    let reached = data.point_in_world(hand_body, &hand_point);
    let error = (reached - target).norm();
    println!(
        "op3: hand error {:.1} mm of {:.1} mm, CoM margin {:.1} mm",
        error * 1e3,
        (target - start).norm() * 1e3,
        margin * 1e3
    );
    assert!(error < 0.002, "hand {error} m from the target");
}

#[test]
fn shoe_lacing_two_hands_and_a_foot_attracted_converges() {
    let (robot, model) = load(&configs().join("human.yaml"));
    let mut data = Data::new(&model);
    let q = model.zero_configuration();
    forward_kinematics(&model, &mut data, &q);
    let right = model.body("r_foot").unwrap();
    fix_support_here(&model, &mut data, right);
    center_of_mass(&model, &mut data);
    let sole = robot.sole("r_foot").expect("r_foot sole");
    let poly: Vec<Vector2<f64>> = sole.points().map(|p| data.point_in_world(right, &p).xy()).collect();
    let centre = poly.iter().fold(Vector2::zeros(), |a, p| a + p) / poly.len() as f64;
    let (lh, lhp) = frame_point(&model, "l_hand");
    let (rh, rhp) = frame_point(&model, "r_hand");
    let (lf, lfp) = frame_point(&model, "l_foot");
    let foot_start = data.point_in_world(lf, &lfp);
    // the left foot comes up and forward; both hands meet on its instep (foot frame)
    let levels = vec![
        vec![Task::center_of_mass(Axes::X | Axes::Y, Vector3::new(centre.x, centre.y, 0.0))],
        vec![
            Task::position(lf, lfp, foot_start + Vector3::new(0.25, 0.0, 0.45)),
            Task::position(lh, lhp, Vector3::new(0.05, 0.05, 0.05)).relative_to(lf),
            Task::position(rh, rhp, Vector3::new(0.05, -0.05, 0.05)).relative_to(lf),
        ],
    ];
    let (_, (r, mut data, csv)) = on_both_routes("shoe lacing", |fast_route| {
        let params = SolverParams { max_iterations: 1, fast_route, ..Default::default() };
        let mut solver =
            Solver::new(&model, levels.clone(), vec![Behaviour::posture(0.02, q.clone())], params).unwrap();
        let (mut q, mut data) = (q.clone(), data.clone());
        let mut csv = String::from("tick,com_error_m,effectors_error_m\n");
        let mut last = None;
        for tick in 0..800 {
            let r = solver.solve(&model, &mut data, &mut q);
            writeln!(csv, "{tick},{:.9e},{:.9e}", r.residuals()[0], r.residuals()[1]).unwrap();
            last = Some(r);
        }
        (q, (last.unwrap(), data, csv))
    });
    std::fs::write(figure_dir().join("shoe_lacing.csv"), csv).unwrap();
    center_of_mass(&model, &mut data);
    let margin = polygon_margin(&poly, data.com.xy());
    println!(
        "shoe lacing: residuals {:?}, CoM margin {:.1} mm, {} joints at limits",
        r.residuals(),
        margin * 1e3,
        r.joints_at_limits
    );
    assert!(r.residuals()[0] < 1e-6 && r.residuals()[1] < 1e-4, "{r:?}");
    assert!(margin > 0.005);
}
