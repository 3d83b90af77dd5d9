//! The simulated robot: one `SimBus` per bus of the robot file, loaded by the model's gravity
//! at the simulated posture, standing on whichever feet carry it, and able to fall.

use aplomb_balance::SupportPolygon;
use aplomb_hal::{Contact, ContactSet};
use aplomb_hal_sim::{ServoParams, SimBus, SimError, SimParams};
use aplomb_model::{
    center_of_mass, forward_kinematics, gravity_torques, lever_share, set_support, share_gravity_torques, BodyId, Data,
    Model, GRAVITY,
};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

use crate::assemble::BusPlan;

pub mod realtime;

pub use realtime::{sim_buses, SimPlant};

/// A sole vertex this close to the floor (or below it) touches it, m: the compliance of the
/// servos in a closed chain takes up about that much.
pub const CONTACT_BAND: f64 = 0.002;

/// Tipped this far over an edge of its support, rad, the robot has fallen (the trunk-tilt
/// rule of hil-sim's MuJoCo plant).
pub const FALL_ANGLE: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// A foot carrying less than this share of the weight hands the root to one carrying more
/// than `1 − ROOT_HANDOVER` (hysteresis, so that a foot at half load does not flip the root).
const ROOT_HANDOVER: f64 = 0.2;

/// A sole vertex this far below the floor during a tip has landed, m.
const LANDING_DEPTH: f64 = 1e-4;

/// Integration substeps of the tipping rotation per [`SimRobot::step`].
const TIP_SUBSTEPS: usize = 8;

/// The simulated servo of joint `j` of `robot`: the default OP3-class servo with the robot
/// file's `kp` and `torque_limit` where it gives them.
pub fn servo_params(robot: &aplomb_description::Robot, model: &Model, j: usize) -> ServoParams {
    let servo = robot.servo(&model.joint_name[j]);
    let mut p = ServoParams::default();
    if let Some(kp) = servo.and_then(|s| s.kp) {
        p.kp = kp;
    }
    if let Some(limit) = servo.and_then(|s| s.torque_limit) {
        p.torque_max = limit;
    }
    p
}

/// How the simulated robot fell.
#[derive(Clone, Debug, PartialEq)]
pub struct Fall {
    /// Simulated time of the fall, s.
    pub time: f64,
    /// What happened, in words.
    pub reason: String,
}

/// A rotation of the whole robot about an edge of its support on the floor.
#[derive(Clone, Debug)]
struct Tip {
    /// A point of the edge, on the floor (world frame).
    point: Vector3<f64>,
    /// Horizontal unit vector pointing out of the support across the edge.
    outward: Vector3<f64>,
    /// Angle tipped, rad, and its rate, rad/s.
    angle: f64,
    rate: f64,
    /// The root sole's pose when the tip began (world_from_body).
    base: (Matrix3<f64>, Vector3<f64>),
}

/// Simulated servos coupled through the robot's gravity load, standing on the floor.
///
/// The coupling is quasi-static: each servo is its own 1-dof system (inertia, damping,
/// friction, torque limit), loaded by the gravity torque of its augmented body at the
/// simulated posture. The tree is rooted at one sole, the *root*, held where it stands; the
/// other soles touch the floor where the posture puts them (within [`CONTACT_BAND`]).
///
/// - **Load.** With two soles on the floor the weight is shared by the lever rule on the CoM
///   between their centres (vertical forces, no internal moment between the feet), and the
///   holding torques are those of that split; the contacts report each sole vertex on the
///   floor with its share of the weight.
/// - **Root.** [`set_stance`](Self::set_stance) roots the tree at the most loaded sole of
///   the new stance, and a root that carries less than a fifth of the weight hands over to a
///   sole that carries more than four fifths. The new root is set flat on the floor.
/// - **Falls.** When the CoM's ground projection leaves the convex hull of the sole vertices
///   on the floor, the whole robot rotates about the hull edge it crossed, as a point mass at
///   the CoM pivoting on the edge (`θ̈ = g d / (d² + h²)`, d the CoM's horizontal distance
///   beyond the edge, h its height); brought back over the edge it settles flat again, and a
///   sole coming down onto the floor stops it (the robot then rests on both). Tipped
///   [`FALL_ANGLE`] it has fallen: [`fall`](Self::fall) says when and why, and the robot
///   stays where it lies.
#[derive(Debug)]
pub struct SimRobot {
    model: Model,
    data: Data,
    plans: Vec<BusPlan>,
    /// The simulated buses, in the order of the plans.
    pub buses: Vec<SimBus>,
    q: Vec<f64>,
    tau: Vec<f64>,
    load: Vec<Vec<f64>>,
    /// Every sole (body, vertices in the body frame).
    soles: Vec<(BodyId, Vec<Vector3<f64>>)>,
    /// The sole the tree is rooted at (`None`: the model's root, an arm on its base).
    root: Option<BodyId>,
    /// Height of the floor, m.
    floor: f64,
    /// Share of the weight per sole, and whether any vertex of it is on the floor.
    share: Vec<f64>,
    touching: Vec<bool>,
    polygon: SupportPolygon,
    tip: Option<Tip>,
    /// Height of every sole vertex when the tip began (soles in order).
    tip_start: Vec<f64>,
    fall: Option<Fall>,
    time: f64,
    contacts: ContactSet,
}

impl SimRobot {
    /// Simulated servos for `plans`, every joint starting at `q0`, the tree rooted at
    /// `support` (a sole's body, or the model's root for an arm) where `q0` puts it; its sole
    /// defines the floor. `params_of(joint)` gives each servo's parameters. `soles` are every
    /// sole of the robot (body, vertices in the body frame); those within [`CONTACT_BAND`] of
    /// the floor touch it.
    pub fn new(
        model: Model,
        plans: Vec<BusPlan>,
        sim: SimParams,
        params_of: impl Fn(usize) -> ServoParams,
        q0: &[f64],
        support: usize,
        soles: Vec<(BodyId, Vec<Vector3<f64>>)>,
    ) -> Result<Self, SimError> {
        let mut buses = Vec::with_capacity(plans.len());
        for (b, plan) in plans.iter().enumerate() {
            let servos: Vec<_> = plan.ids.iter().zip(&plan.joints).map(|(&id, &j)| (id, params_of(j))).collect();
            let mut bus = SimBus::new(SimParams { seed: sim.seed.wrapping_add(b as u64), ..sim.clone() }, &servos)?;
            for (slot, &j) in plan.joints.iter().enumerate() {
                bus.place(slot, q0[j]);
            }
            buses.push(bus);
        }
        let mut data = Data::new(&model);
        forward_kinematics(&model, &mut data, q0);
        let root = soles.iter().any(|(b, _)| *b == support).then_some(support);
        let floor = root.map_or(0.0, |r| sole_height(&data, &soles, r));
        let pose = (support, data.body_rotation[support], data.body_position[support]);
        set_support(&model, &mut data, Some(pose));
        let load = plans.iter().map(|p| vec![0.0; p.ids.len()]).collect();
        let n = soles.len();
        let mut robot = Self {
            q: q0.to_vec(),
            tau: vec![0.0; model.nq],
            data,
            model,
            plans,
            buses,
            load,
            soles,
            root,
            floor,
            share: vec![0.0; n],
            touching: vec![false; n],
            polygon: SupportPolygon::new(),
            tip: None,
            tip_start: Vec::with_capacity(n * 8),
            fall: None,
            time: 0.0,
            contacts: ContactSet::default(),
        };
        robot.refresh();
        Ok(robot)
    }

    /// The simulated (true) joint positions, rad (nq).
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Kinematics at the simulated posture.
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// The sole the tree is rooted at (`None` for an arm on its base).
    pub fn root(&self) -> Option<BodyId> {
        self.root
    }

    /// How far the robot is tipped over an edge of its support, rad (0 standing).
    pub fn tip_angle(&self) -> f64 {
        self.tip.as_ref().map_or(0.0, |t| t.angle)
    }

    /// The fall, once the robot has fallen.
    pub fn fall(&self) -> Option<&Fall> {
        self.fall.as_ref()
    }

    /// Advances the simulation by `dt` s: gravity torques at the simulated posture load the
    /// servos (held constant over `dt`), the root hands over if the load moved, the robot
    /// tips if its CoM left the support, then the contact set is refreshed.
    pub fn step(&mut self, dt: f64) {
        self.refresh();
        for (b, plan) in self.plans.iter().enumerate() {
            for (slot, &j) in plan.joints.iter().enumerate() {
                // gravity pulls against the holding torque
                self.load[b][slot] = -self.tau[j];
            }
            // lengths match by construction
            let _ = self.buses[b].step(dt, &self.load[b]);
        }
        self.time += dt;
        self.refresh();
        if self.fall.is_none() && self.root.is_some() {
            self.hand_over_root();
            self.tip(dt);
            self.refresh();
        }
    }

    /// The soles of a new stance (their bodies): the tree is rooted at the most loaded of
    /// them that touches the floor (the first, if none does).
    pub fn set_stance(&mut self, soles: &[BodyId]) {
        if self.fall.is_some() || self.tip.is_some() || self.root.is_none() {
            return;
        }
        let best = soles
            .iter()
            .filter_map(|b| self.sole_index(*b))
            .max_by(|&a, &b| (self.touching[a], self.share[a]).partial_cmp(&(self.touching[b], self.share[b])).unwrap())
            .map(|k| self.soles[k].0);
        if let Some(body) = best.filter(|&b| Some(b) != self.root) {
            self.reroot(body);
            self.refresh();
        }
    }

    fn sole_index(&self, body: BodyId) -> Option<usize> {
        self.soles.iter().position(|(b, _)| *b == body)
    }

    /// Kinematics, CoM, the soles on the floor, their shares and the holding torques.
    fn refresh(&mut self) {
        for (b, plan) in self.plans.iter().enumerate() {
            for (slot, &j) in plan.joints.iter().enumerate() {
                self.q[j] = self.buses[b].state(slot).position;
            }
        }
        forward_kinematics(&self.model, &mut self.data, &self.q);
        center_of_mass(&self.model, &mut self.data);
        gravity_torques(&self.model, &self.data, &GRAVITY, &mut self.tau);
        self.contacts.clear();
        self.polygon.clear();
        let Some(root) = self.root else { return };
        let floor = self.floor + CONTACT_BAND;
        for (k, (body, vertices)) in self.soles.iter().enumerate() {
            self.touching[k] = vertices.iter().any(|v| self.data.point_in_world(*body, v).z <= floor);
            self.share[k] = 0.0;
        }
        // the weight on the root and, by the lever rule, on one other sole on the floor
        let r = self.sole_index(root).expect("the root is a sole");
        self.share[r] = 1.0;
        if self.tip.is_none() {
            let other = (0..self.soles.len()).find(|&k| k != r && self.touching[k]);
            if let Some(o) = other {
                let (root_centre, other_centre) = (self.sole_centre(r), self.sole_centre(o));
                let s = lever_share(&self.data.com, &root_centre, &other_centre);
                let on_line = root_centre + s * (other_centre - root_centre);
                // the other sole's centre of pressure, moved off its centre by the CoM's offset
                let at = other_centre + Vector3::new(self.data.com.x - on_line.x, self.data.com.y - on_line.y, 0.0);
                share_gravity_torques(&self.model, &self.data, &GRAVITY, self.soles[o].0, &at, s, &mut self.tau);
                self.share[r] = 1.0 - s;
                self.share[o] = s;
            }
        }
        let weight = -self.model.mass * GRAVITY.z;
        for (k, (body, vertices)) in self.soles.iter().enumerate() {
            let on_floor = |v: &&Vector3<f64>| self.data.point_in_world(*body, v).z <= floor;
            let n = vertices.iter().filter(on_floor).count();
            for v in vertices.iter().filter(on_floor) {
                let p = self.data.point_in_world(*body, v);
                let force = self.share[k] * weight / n as f64;
                self.contacts.push(Contact { position: [p.x, p.y, p.z], normal_force: force, sole: None });
                self.polygon.add_point(&p);
            }
        }
        self.polygon.build();
    }

    fn sole_centre(&self, k: usize) -> Vector3<f64> {
        let (body, vertices) = &self.soles[k];
        let local = vertices.iter().sum::<Vector3<f64>>() / vertices.len().max(1) as f64;
        self.data.point_in_world(*body, &local)
    }

    /// Hands the root to the sole that carries the weight when the root no longer does.
    fn hand_over_root(&mut self) {
        let (Some(root), None) = (self.root, &self.tip) else { return };
        let r = self.sole_index(root).expect("the root is a sole");
        if self.share[r] >= ROOT_HANDOVER {
            return;
        }
        if let Some(k) = (0..self.soles.len()).find(|&k| k != r && self.share[k] > 1.0 - ROOT_HANDOVER) {
            self.reroot(self.soles[k].0);
        }
    }

    /// Roots the tree at `body`, set flat on the floor (turned about its sole's centre so
    /// that the sole's normal is vertical, then lowered or raised onto the floor).
    fn reroot(&mut self, body: BodyId) {
        let k = self.sole_index(body).expect("the new root is a sole");
        let (rotation, position) = (self.data.body_rotation[body], self.data.body_position[body]);
        let centre = self.sole_centre(k);
        let normal = rotation * sole_normal(&self.soles[k].1);
        let level = Rotation3::rotation_between(&normal, &Vector3::z()).unwrap_or_else(Rotation3::identity);
        let mut position = centre + level * (position - centre);
        position.z += self.floor - centre.z;
        set_support(&self.model, &mut self.data, Some((body, level * rotation, position)));
        self.root = Some(body);
    }

    /// Starts, advances or ends a rotation about an edge of the support.
    fn tip(&mut self, dt: f64) {
        let Some(root) = self.root else { return };
        if self.tip.is_none() {
            let Some((point, outward)) = crossed_edge(&self.polygon, &self.data.com, self.floor) else { return };
            let base = (self.data.body_rotation[root], self.data.body_position[root]);
            self.tip_start.clear();
            for (body, vertices) in &self.soles {
                self.tip_start.extend(vertices.iter().map(|v| self.data.point_in_world(*body, v).z));
            }
            self.tip = Some(Tip { point, outward, angle: 0.0, rate: 0.0, base });
        }
        let h = dt / TIP_SUBSTEPS as f64;
        for _ in 0..TIP_SUBSTEPS {
            let tip = self.tip.as_mut().expect("tipping");
            let arm = self.data.com - tip.point;
            let (d, height) = (arm.dot(&tip.outward), arm.z);
            tip.rate += -GRAVITY.z * d / (d * d + height * height).max(1e-6) * h;
            tip.angle += tip.rate * h;
            let settled = tip.angle <= 0.0;
            if settled {
                tip.angle = 0.0;
            }
            let fell = tip.angle >= FALL_ANGLE;
            let (axis, angle, point, base) = (Vector3::z().cross(&tip.outward), tip.angle, tip.point, tip.base);
            let turn = Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle);
            set_support(&self.model, &mut self.data, Some((root, turn * base.0, point + turn * (base.1 - point))));
            forward_kinematics(&self.model, &mut self.data, &self.q);
            center_of_mass(&self.model, &mut self.data);
            // a sole coming down onto the floor stops the rotation: the robot rests on it
            let mut landed = false;
            let heights = self.soles.iter().flat_map(|(body, vs)| vs.iter().map(|v| (*body, v)));
            for ((body, v), &start) in heights.zip(&self.tip_start) {
                let z = self.data.point_in_world(body, v).z;
                landed |= z < self.floor.min(start) - LANDING_DEPTH;
            }
            if settled || landed {
                self.tip = None;
                return;
            }
            if fell {
                let edge = Vector3::z().cross(&tip.outward);
                self.fall = Some(Fall {
                    time: self.time,
                    reason: format!(
                        "tipped {:.0}° over the edge of its support through ({:.3}, {:.3}) m along ({:.2}, {:.2}), \
                         the CoM {:.0} mm beyond it",
                        FALL_ANGLE.to_degrees(),
                        point.x,
                        point.y,
                        edge.x,
                        edge.y,
                        d * 1e3
                    ),
                });
                return;
            }
        }
    }

    /// Sole vertices on the floor at the simulated pose, each with its share of the weight.
    pub fn contacts(&self) -> &ContactSet {
        &self.contacts
    }
}

/// Mean height of a sole's vertices, m.
fn sole_height(data: &Data, soles: &[(BodyId, Vec<Vector3<f64>>)], body: BodyId) -> f64 {
    let (_, vertices) = soles.iter().find(|(b, _)| *b == body).expect("a sole");
    vertices.iter().map(|v| data.point_in_world(body, v).z).sum::<f64>() / vertices.len().max(1) as f64
}

/// Unit normal of a sole polygon in its body frame (Newell's method; +z for a degenerate
/// sole), pointing up out of the sole when the vertices run counter-clockwise from above.
fn sole_normal(vertices: &[Vector3<f64>]) -> Vector3<f64> {
    let mut n = Vector3::zeros();
    for (k, a) in vertices.iter().enumerate() {
        let b = vertices[(k + 1) % vertices.len()];
        n += Vector3::new((a.y - b.y) * (a.z + b.z), (a.z - b.z) * (a.x + b.x), (a.x - b.x) * (a.y + b.y));
    }
    let n = n.try_normalize(1e-12).unwrap_or_else(Vector3::z);
    // a sole is seen from above: its normal points up in its own frame
    if n.z < 0.0 {
        -n
    } else {
        n
    }
}

/// The hull edge the CoM's ground projection lies beyond, as a point of it on the floor and
/// the horizontal unit vector out across it; `None` inside the hull (or with no hull).
fn crossed_edge(polygon: &SupportPolygon, com: &Vector3<f64>, floor: f64) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let hull = polygon.hull();
    let report = polygon.margin(com);
    if hull.is_empty() || report.inside || report.margin >= 0.0 {
        return None;
    }
    let c = [com.x, com.y];
    let nearest = |a: [f64; 2], b: [f64; 2]| -> [f64; 2] {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 { (((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
        [a[0] + t * dx, a[1] + t * dy]
    };
    // the pivot is the nearest point of the hull; the robot falls away from it towards the CoM
    let pivot = match hull.len() {
        1 => hull[0],
        _ => (0..hull.len())
            .map(|k| nearest(hull[k], hull[(k + 1) % hull.len()]))
            .min_by(|p, q| {
                let d = |p: &[f64; 2]| (p[0] - c[0]).hypot(p[1] - c[1]);
                d(p).partial_cmp(&d(q)).unwrap()
            })
            .expect("a hull edge"),
    };
    let out = Vector3::new(c[0] - pivot[0], c[1] - pivot[1], 0.0).try_normalize(1e-12)?;
    Some((Vector3::new(pivot[0], pivot[1], floor), out))
}
