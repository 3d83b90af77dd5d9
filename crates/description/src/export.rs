//! MJCF export of a loaded [`Robot`], for MuJoCo (hil-sim) and for inspection.

use std::fmt::Write as _;
use std::path::Path;

use aplomb_model::{JointKind, Model};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

use crate::error::{DescriptionError, ErrorKind};
use crate::robot::{Robot, Shape, Sole};
use crate::rotation::to_wxyz;

/// Options of [`to_mjcf`].
#[derive(Clone, Debug, PartialEq)]
pub struct MjcfOptions {
    /// `true`: a `<freejoint>` on the root, so the robot can fall (hil-sim of a humanoid);
    /// `false`: the root is welded to the world at its placement (an arm, a robot on a bench).
    pub floating_base: bool,
    /// Adds a floor plane at z = 0 and a directional light.
    pub scene: bool,
    /// Thickness of the foot contact boxes made from the soles, in m. Their lower face lies
    /// in the sole plane.
    pub sole_thickness: f64,
    /// Stiffness given to the actuator of a servo that has no `kp`, in N·m/rad.
    pub default_kp: f64,
    /// `true`: a servo's `kv` is added to its joint's `damping` and the actuator has no
    /// `kv` (damping that the force range does not clip, like a real servo's back-EMF);
    /// `false`: it becomes the actuator's `kv`.
    pub kv_as_joint_damping: bool,
    /// What geometry besides the soles is written.
    pub geometry: Geometry,
}

/// The geometry the export writes besides the sole boxes.
///
/// The soles are the robot's contact model (aplomb's support polygon is made of them), so
/// with [`Geometry::FloorContact`], the default, every other collision geom collides with the
/// floor only (`contype="2" conaffinity="0"`, the floor `conaffinity="3"`): never with the
/// robot itself or its soles, and while the robot stands on its soles nothing but the soles
/// touches the floor, so its contacts are the soles' alone; once it falls, its body lands on
/// the floor instead of sinking through it. Geoms on a body that carries a sole are written
/// visual only (the sole is that body's contact model).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Geometry {
    /// Collision geoms collide with the floor only; visual geoms are visual.
    #[default]
    FloorContact,
    /// Every geom is visual only (`contype="0" conaffinity="0"`): the soles alone collide.
    Visual,
    /// No geometry but the soles (the export of earlier versions).
    None,
}

impl Default for MjcfOptions {
    fn default() -> Self {
        Self {
            floating_base: false,
            scene: false,
            sole_thickness: 0.002,
            default_kp: 10.0,
            kv_as_joint_damping: true,
            geometry: Geometry::FloorContact,
        }
    }
}

/// Writes `robot` as an MJCF document (see [`to_mjcf`]) to `path`.
pub fn write_mjcf(robot: &Robot, path: impl AsRef<Path>, options: &MjcfOptions) -> Result<(), DescriptionError> {
    let path = path.as_ref();
    let text = to_mjcf(robot, options)?;
    std::fs::write(path, text).map_err(|e| DescriptionError::io(&path.display().to_string(), &e))
}

/// The MJCF document of `robot`: bodies with `pos`/`quat`, hinge and slide joints with
/// `range`, `damping`, `armature`, `frictionloss` and `actuatorfrcrange` (from the effort
/// limit), inertials (`pos`, `mass`, `fullinertia`), a `<position>` actuator per servo (kp,
/// forcerange from the torque limit, ctrlrange from the servo's control range or else the
/// joint limits), a thin box per sole (the minimum-area rectangle around its polygon), a site
/// per frame, the robot's geometry (see [`Geometry`]: primitives copied, meshes referenced by
/// their file's absolute path; a robot without any, like a YAML robot, gets capsules from
/// each body's origin to its children's), and optionally a `<freejoint>` on the root and a
/// floor with a light.
///
/// With `floating_base`, the body that floats is the root, or the one body under an
/// implicit `world` root that has mass or joints (bodies there without either, like an empty
/// static top body, stay welded to the world). A floating body that already has joints of
/// its own (a planar robot's root slides and hinge) keeps them and gets no free joint, which
/// MuJoCo would refuse beside them.
///
/// Angles are in radian (`<compiler angle="radian">`), masses come from the inertials only
/// (`inertiafromgeom="false"`), and `boundmass="1e-9" boundinertia="1e-12"` lets MuJoCo
/// accept the massless or point-mass moving bodies that aplomb allows. The chain of massless
/// `<body>/<joint>` bodies that the MJCF importer makes of a body with several joints is
/// written back as one body with several joints. A root called
/// `world` (the implicit root of an MJCF with several top-level bodies) is not written:
/// its children go straight into `<worldbody>`.
///
/// ```
/// use aplomb_description::{to_mjcf, MjcfOptions, Robot};
///
/// let robot = Robot::from_yaml_str(
///     "links:\n  base: {inertial: {mass: 1}}\n  arm: {parent: base, joint: {name: j, type: revolute, limits: [-1, 1]}, inertial: {mass: 0.5}}\nservos:\n  j: {id: 1, kp: 5, torque_limit: 2}\n",
///     "arm.yaml",
/// )
/// .unwrap();
/// let xml = to_mjcf(&robot, &MjcfOptions { floating_base: true, ..Default::default() }).unwrap();
/// assert!(xml.contains("<freejoint name=\"root\"/>"));
/// assert!(xml.contains("<position name=\"j\" joint=\"j\" kp=\"5\" forcerange=\"-2 2\" ctrlrange=\"-1 1\"/>"));
/// // and it reads back
/// let back = Robot::from_mjcf_str(&xml, "arm.xml").unwrap();
/// assert_eq!(back.servo("j").unwrap().kp, Some(5.0));
/// ```
pub fn to_mjcf(robot: &Robot, options: &MjcfOptions) -> Result<String, DescriptionError> {
    let model = robot.compile()?;
    let file = robot.spec.source_file.clone().unwrap_or_default();
    for sole in &robot.soles {
        if model.body(&sole.body).is_none() {
            return Err(DescriptionError::invalid(
                &file,
                None,
                format!("soles[{}].body", sole.name),
                format!("expected the name of a body, found `{}`", sole.body),
            ));
        }
    }
    let mut meshes: Vec<(std::path::PathBuf, [f64; 3])> = Vec::new();
    if options.geometry != Geometry::None {
        for g in &robot.geoms {
            if let Shape::Mesh { file, scale } = &g.shape {
                let file = file.canonicalize().unwrap_or_else(|_| file.clone());
                if !meshes.iter().any(|(f, s)| *f == file && s == scale) {
                    meshes.push((file, *scale));
                }
            }
        }
    }
    let mut w = Writer { model: &model, robot, options, out: String::new(), meshes };
    w.document()?;
    Ok(w.out)
}

struct Writer<'a> {
    model: &'a Model,
    robot: &'a Robot,
    options: &'a MjcfOptions,
    out: String,
    /// the mesh assets: absolute file and scale, written as `mesh{index}`
    meshes: Vec<(std::path::PathBuf, [f64; 3])>,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn nums(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(" ")
}

fn quat_of(r: &Matrix3<f64>) -> [f64; 4] {
    to_wxyz(&UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)))
}

fn is_identity(r: &Matrix3<f64>) -> bool {
    (r - Matrix3::identity()).amax() < 1e-15
}

impl Writer<'_> {
    fn children(&self, b: usize) -> Vec<usize> {
        (b + 1..self.model.subtree_end[b]).filter(|&c| self.model.body_parent[c] == b).collect()
    }

    /// `b` is a massless joint carrier that the MJCF importer made of a body with several
    /// joints (named `<body>/<joint>`), and its only child continues the same MJCF body
    /// (the next carrier of the chain, or the body itself).
    fn merges_into_child(&self, b: usize) -> Option<usize> {
        let m = self.model;
        let kids = self.children(b);
        let &[c] = kids.as_slice() else { return None };
        let j = m.body_joint[b]?;
        let owner = m.body_name[b].strip_suffix(&format!("/{}", m.joint_name[j]))?;
        let continues = m.body_name[c] == owner
            || m.body_joint[c].is_some_and(|k| m.body_name[c] == format!("{owner}/{}", m.joint_name[k]));
        let empty = continues
            && m.body_mass[b] == 0.0
            && m.body_joint[c].is_some()
            && is_identity(&m.body_rotation0[c])
            && m.body_translation0[c] == Vector3::zeros()
            && !m.frame_body.contains(&b)
            && !self.robot.soles.iter().any(|s| s.body == m.body_name[b]);
        empty.then_some(c)
    }

    /// The body at the end of `b`'s chain of merged carriers and the joints of the chain.
    fn merged(&self, b: usize) -> (usize, Vec<usize>) {
        let m = self.model;
        let mut joints = Vec::new();
        let mut last = b;
        while let Some(c) = self.merges_into_child(last) {
            joints.extend(m.body_joint[last]);
            last = c;
        }
        joints.extend(m.body_joint[last]);
        (last, joints)
    }

    /// A subtree with mass or joints (not an empty static body).
    fn carries_something(&self, b: usize) -> bool {
        let m = self.model;
        (b..m.subtree_end[b]).any(|k| m.body_mass[k] > 0.0 || m.body_joint[k].is_some())
    }

    fn document(&mut self) -> Result<(), DescriptionError> {
        let m = self.model;
        let mut o = String::new();
        let _ = writeln!(o, "<mujoco model=\"{}\">", esc(&m.name));
        let _ = writeln!(o, "  <compiler angle=\"radian\" autolimits=\"true\" inertiafromgeom=\"false\" boundmass=\"1e-9\" boundinertia=\"1e-12\"/>");
        if !self.meshes.is_empty() {
            let _ = writeln!(o, "  <asset>");
            for (k, (file, scale)) in self.meshes.iter().enumerate() {
                // `shell`: the mesh is only shown and collided with here, its mass is in the inertials
                let _ = writeln!(
                    o,
                    "    <mesh name=\"mesh{k}\" file=\"{}\" scale=\"{}\" inertia=\"shell\"/>",
                    esc(&file.display().to_string()),
                    nums(scale)
                );
            }
            let _ = writeln!(o, "  </asset>");
        }
        let _ = writeln!(o, "  <worldbody>");
        if self.options.scene {
            let _ = writeln!(o, "    <light name=\"sun\" pos=\"0 0 3\" dir=\"0 0 -1\" directional=\"true\"/>");
            let affinity = if self.options.geometry == Geometry::FloorContact { " conaffinity=\"3\"" } else { "" };
            let _ = writeln!(
                o,
                "    <geom name=\"floor\" type=\"plane\" size=\"0 0 0.05\" rgba=\"0.6 0.6 0.6 1\"{affinity}/>"
            );
        }
        self.out = o;
        let flatten_world = m.body_name[0] == "world" && m.body_mass[0] == 0.0;
        if flatten_world {
            let kids = self.children(0);
            // the body that floats: the one under `world` with mass or joints
            let moving: Vec<usize> = kids.iter().copied().filter(|&c| self.carries_something(c)).collect();
            if self.options.floating_base && moving.len() != 1 {
                return Err(DescriptionError::new(
                    ErrorKind::Unsupported,
                    &self.robot.spec.source_file.clone().unwrap_or_default(),
                    None,
                    "floating_base",
                    format!(
                        "expected one body with mass or joints under the root `world` to float, found {} ({})",
                        moving.len(),
                        moving.iter().map(|&c| m.body_name[c].as_str()).collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
            let (r0, p0) = (m.body_rotation0[0], m.body_translation0[0]);
            self.sites(0, 2, (r0, p0));
            for c in kids {
                let (r, p) = (r0 * m.body_rotation0[c], r0 * m.body_translation0[c] + p0);
                let free = self.options.floating_base && moving.contains(&c);
                self.body(c, 2, Some((r, p)), free);
            }
        } else {
            self.body(0, 2, None, self.options.floating_base);
        }
        let o = &mut self.out;
        let _ = writeln!(o, "  </worldbody>");
        self.actuators();
        self.out.push_str("</mujoco>\n");
        Ok(())
    }

    /// Writes body `b` (and the bodies merged into it) at indent `depth`.
    fn body(&mut self, b: usize, depth: usize, placement: Option<(Matrix3<f64>, Vector3<f64>)>, free: bool) {
        let m = self.model;
        let pad = "  ".repeat(depth);
        let (r, p) = placement.unwrap_or((m.body_rotation0[b], m.body_translation0[b]));
        // the joints carried by a chain of merged bodies, then the body that ends it
        let (last, joints) = self.merged(b);
        // a body that moves on its own joints already cannot also have a free joint
        let free = free && joints.is_empty();
        let name = &m.body_name[last];
        let mut line = format!("{pad}<body name=\"{}\" pos=\"{}\"", esc(name), nums(p.as_slice()));
        if !is_identity(&r) {
            let _ = write!(line, " quat=\"{}\"", nums(&quat_of(&r)));
        }
        line.push_str(">\n");
        self.out.push_str(&line);
        let inner = "  ".repeat(depth + 1);
        if free {
            let _ = writeln!(self.out, "{inner}<freejoint name=\"root\"/>");
        }
        if m.body_mass[last] > 0.0 {
            let i = m.body_inertia[last];
            let full = if i.amax() == 0.0 {
                [1e-12, 1e-12, 1e-12, 0.0, 0.0, 0.0]
            } else {
                [i[(0, 0)], i[(1, 1)], i[(2, 2)], i[(0, 1)], i[(0, 2)], i[(1, 2)]]
            };
            let _ = writeln!(
                self.out,
                "{inner}<inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{}\"/>",
                nums(m.body_com[last].as_slice()),
                m.body_mass[last],
                nums(&full)
            );
        }
        for j in joints {
            self.joint(j, &inner);
        }
        for sole in self.robot.soles.iter().filter(|s| s.body == *name) {
            let line = sole_box(sole, self.options.sole_thickness);
            let _ = writeln!(self.out, "{inner}{line}");
        }
        self.geoms(last, &inner);
        self.sites(last, depth + 1, (Matrix3::identity(), Vector3::zeros()));
        for c in self.children(last) {
            self.body(c, depth + 1, None, false);
        }
        let _ = writeln!(self.out, "{pad}</body>");
    }

    /// The geoms of body `b` (or, for a robot without geometry, capsules to its children).
    fn geoms(&mut self, b: usize, pad: &str) {
        let m = self.model;
        if self.options.geometry == Geometry::None {
            return;
        }
        let name = &m.body_name[b];
        let on_sole = self.robot.soles.iter().any(|s| s.body == *name);
        let contact = |collision: bool| {
            if collision && !on_sole && self.options.geometry == Geometry::FloorContact {
                " contype=\"2\" conaffinity=\"0\" group=\"3\""
            } else {
                " contype=\"0\" conaffinity=\"0\" group=\"2\""
            }
        };
        let mut lines = Vec::new();
        if self.robot.geoms.is_empty() {
            // a skeleton: a capsule from the body origin to each child origin (merged bodies
            // included), on the parent
            for c in self.children(b) {
                let p = m.body_translation0[c];
                let length = p.norm();
                if length < 1e-3 {
                    continue;
                }
                let radius = (0.08 * length).clamp(0.004, 0.015);
                lines.push(format!(
                    "<geom type=\"capsule\" fromto=\"0 0 0 {}\" size=\"{radius}\" rgba=\"0.7 0.7 0.75 1\"{}/>",
                    nums(p.as_slice()),
                    contact(true)
                ));
            }
        }
        for g in self.robot.geoms.iter().filter(|g| g.body == *name) {
            let (r, p) = (g.placement.rotation.to_rotation_matrix().into_inner(), g.placement.translation.vector);
            let mut line = String::from("<geom");
            if !g.name.is_empty() {
                let _ = write!(line, " name=\"{}\"", esc(&g.name));
            }
            match &g.shape {
                Shape::Sphere { radius } => {
                    let _ = write!(line, " type=\"sphere\" size=\"{radius}\"");
                }
                Shape::Capsule { radius, half_length } => {
                    let _ = write!(line, " type=\"capsule\" size=\"{radius} {half_length}\"");
                }
                Shape::Cylinder { radius, half_length } => {
                    let _ = write!(line, " type=\"cylinder\" size=\"{radius} {half_length}\"");
                }
                Shape::Box { half } => {
                    let _ = write!(line, " type=\"box\" size=\"{}\"", nums(half.as_slice()));
                }
                Shape::Ellipsoid { radii } => {
                    let _ = write!(line, " type=\"ellipsoid\" size=\"{}\"", nums(radii.as_slice()));
                }
                Shape::Mesh { file, scale } => {
                    let file = file.canonicalize().unwrap_or_else(|_| file.clone());
                    let Some(k) = self.meshes.iter().position(|(f, s)| *f == file && s == scale) else { continue };
                    let _ = write!(line, " type=\"mesh\" mesh=\"mesh{k}\"");
                }
            }
            let _ = write!(line, " pos=\"{}\"", nums(p.as_slice()));
            if !is_identity(&r) {
                let _ = write!(line, " quat=\"{}\"", nums(&quat_of(&r)));
            }
            if let Some(c) = g.rgba {
                let _ = write!(line, " rgba=\"{}\"", nums(&c));
            }
            line.push_str(contact(g.collision));
            line.push_str("/>");
            lines.push(line);
        }
        for line in lines {
            let _ = writeln!(self.out, "{pad}{line}");
        }
    }

    fn joint(&mut self, j: usize, pad: &str) {
        let m = self.model;
        let kind = if m.joint_kind[j] == JointKind::Prismatic { "slide" } else { "hinge" };
        let mut line = format!(
            "{pad}<joint name=\"{}\" type=\"{kind}\" axis=\"{}\"",
            esc(&m.joint_name[j]),
            nums(m.joint_axis[j].as_slice())
        );
        if m.joint_anchor[j] != Vector3::zeros() {
            let _ = write!(line, " pos=\"{}\"", nums(m.joint_anchor[j].as_slice()));
        }
        let [lo, hi] = m.joint_limits[j];
        if lo.is_finite() && hi.is_finite() {
            let _ = write!(line, " range=\"{lo} {hi}\"");
        }
        let mut damping = m.joint_damping[j];
        if self.options.kv_as_joint_damping {
            if let Some(kv) = self.robot.servo(&m.joint_name[j]).and_then(|s| s.kv) {
                damping += kv;
            }
        }
        if damping > 0.0 {
            let _ = write!(line, " damping=\"{damping}\"");
        }
        if m.joint_armature[j] > 0.0 {
            let _ = write!(line, " armature=\"{}\"", m.joint_armature[j]);
        }
        if m.joint_friction[j] > 0.0 {
            let _ = write!(line, " frictionloss=\"{}\"", m.joint_friction[j]);
        }
        let e = m.joint_effort_limit[j];
        if e.is_finite() {
            let _ = write!(line, " actuatorfrcrange=\"{} {e}\"", -e);
        }
        line.push_str("/>\n");
        self.out.push_str(&line);
    }

    /// The sites of the frames on body `b`, placed by `(rotation, translation)` · frame.
    fn sites(&mut self, b: usize, depth: usize, (r0, p0): (Matrix3<f64>, Vector3<f64>)) {
        let m = self.model;
        let pad = "  ".repeat(depth);
        for f in (0..m.frame_name.len()).filter(|&f| m.frame_body[f] == b) {
            let (r, p) = (r0 * m.frame_rotation[f], r0 * m.frame_translation[f] + p0);
            let mut line = format!("{pad}<site name=\"{}\" pos=\"{}\"", esc(&m.frame_name[f]), nums(p.as_slice()));
            if !is_identity(&r) {
                let _ = write!(line, " quat=\"{}\"", nums(&quat_of(&r)));
            }
            line.push_str(" size=\"0.005\"/>\n");
            self.out.push_str(&line);
        }
    }

    fn actuators(&mut self) {
        let m = self.model;
        let servos: Vec<usize> = (0..m.nq).filter(|&j| self.robot.servo(&m.joint_name[j]).is_some()).collect();
        if servos.is_empty() {
            return;
        }
        self.out.push_str("  <actuator>\n");
        for j in servos {
            let s = &self.robot.servos[&m.joint_name[j]];
            let name = esc(&m.joint_name[j]);
            let mut line = format!(
                "    <position name=\"{name}\" joint=\"{name}\" kp=\"{}\"",
                s.kp.unwrap_or(self.options.default_kp)
            );
            if !self.options.kv_as_joint_damping {
                if let Some(kv) = s.kv {
                    let _ = write!(line, " kv=\"{kv}\"");
                }
            }
            if let Some(t) = s.torque_limit {
                let _ = write!(line, " forcerange=\"{} {t}\"", -t);
            }
            let [lo, hi] = s.ctrl_range.unwrap_or(m.joint_limits[j]);
            if lo.is_finite() && hi.is_finite() {
                let _ = write!(line, " ctrlrange=\"{lo} {hi}\"");
            }
            line.push_str("/>\n");
            self.out.push_str(&line);
        }
        self.out.push_str("  </actuator>\n");
    }
}

/// The thin box around a sole polygon: the minimum-area rectangle of its vertices, lower
/// face in the sole plane.
fn sole_box(sole: &Sole, thickness: f64) -> String {
    let (angle, center, half) = min_area_rectangle(&sole.vertices);
    let (c, s) = ((angle / 2.0).cos(), (angle / 2.0).sin());
    format!(
        "<geom name=\"{}_sole\" type=\"box\" pos=\"{} {} {}\" quat=\"{c} 0 0 {s}\" size=\"{} {} {}\"/>",
        esc(&sole.name),
        center.x,
        center.y,
        sole.z + thickness / 2.0,
        half.x.max(1e-4),
        half.y.max(1e-4),
        thickness / 2.0
    )
}

/// The rectangle of least area around `points`, aligned with one of their edges: its angle
/// about z (rad), centre and half sizes.
pub(crate) fn min_area_rectangle(points: &[Vector2<f64>]) -> (f64, Vector2<f64>, Vector2<f64>) {
    let mut best = (f64::INFINITY, 0.0, Vector2::zeros(), Vector2::zeros());
    let n = points.len();
    // axis-aligned first, so that it wins a tie
    let angles = std::iter::once(0.0).chain((0..n).filter_map(|i| {
        let d = points[(i + 1) % n] - points[i];
        (d.norm() > 1e-12).then(|| d.y.atan2(d.x))
    }));
    for angle in angles {
        let (c, s) = (angle.cos(), angle.sin());
        // coordinates along the rectangle axes
        let local: Vec<Vector2<f64>> =
            points.iter().map(|p| Vector2::new(c * p.x + s * p.y, -s * p.x + c * p.y)).collect();
        let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
        for p in &local {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let area = (hi.x - lo.x) * (hi.y - lo.y);
        if area < best.0 * (1.0 - 1e-9) {
            let mid = (lo + hi) / 2.0;
            let center = Vector2::new(c * mid.x - s * mid.y, s * mid.x + c * mid.y);
            best = (area, angle, center, (hi - lo) / 2.0);
        }
    }
    (best.1, best.2, best.3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_area_rectangle_of_a_rotated_rectangle_is_itself() {
        let a = 0.4f64;
        let (c, s) = (a.cos(), a.sin());
        let rect = [(0.1, 0.05), (-0.1, 0.05), (-0.1, -0.05), (0.1, -0.05)];
        let pts: Vec<Vector2<f64>> =
            rect.iter().map(|&(x, y)| Vector2::new(c * x - s * y + 0.3, s * x + c * y - 0.2)).collect();
        let (angle, center, half) = min_area_rectangle(&pts);
        assert!((center - Vector2::new(0.3, -0.2)).norm() < 1e-12);
        let area = 4.0 * half.x * half.y;
        assert!((area - 0.02).abs() < 1e-12, "area {area}");
        // the rectangle's axes are the polygon's, up to quarter turns
        let k = (angle - a) / std::f64::consts::FRAC_PI_2;
        assert!((k - k.round()).abs() < 1e-9);
    }
}
