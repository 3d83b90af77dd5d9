//! Robot descriptions of aplomb: YAML robot files, URDF and MJCF import into one
//! [`ModelSpec`](aplomb_model::ModelSpec), and MJCF export for MuJoCo.
//!
//! What it is: the loaders that turn a file into a [`Robot`] — the kinematic and inertial
//! tree plus what URDF and MJCF lack (foot [`Sole`]s, [`Servo`] parameters, named
//! [`Effector`] frames) — with errors that name the file, the line, the field and what was
//! expected. What it is not: a kinematics crate (see `aplomb-model`), a simulator, or a
//! mesh/collision pipeline.
//!
//! # Tour
//! - [`format`](mod@crate::format) — the YAML robot format, documented with a complete example.
//! - [`load_robot`] — loads `.yaml`/`.yml`, `.urdf` or `.xml` (MJCF) by extension;
//!   [`Robot::from_yaml_file`], [`Robot::from_yaml_str`], [`Robot::from_urdf_file`],
//!   [`Robot::from_urdf_str`], [`Robot::from_mjcf_file`], [`Robot::from_mjcf_str`] load one
//!   format.
//! - [`Robot`] — `spec` (a [`ModelSpec`](aplomb_model::ModelSpec)), `soles`, `servos`,
//!   `effectors`, `source`.
//! - [`to_mjcf`] / [`write_mjcf`] with [`MjcfOptions`] — MJCF export for MuJoCo (fixed or
//!   floating base, foot contact boxes from the soles, the robot's geometry ([`Geometry`]),
//!   a position actuator per servo).
//! - [`DescriptionError`] — file, line and column, field path, message.
//! - [`poses`] — pose sets: named joint-space poses and timed sequences of them in a YAML
//!   file, validated against a model (what `aplomb pose` saves and plays and `aplomb record`
//!   writes).
//!
//! # Example
//! ```
//! use aplomb_description::Robot;
//! use aplomb_model::{forward_kinematics, Data};
//!
//! let text = "
//! links:
//!   base: {}
//!   arm:
//!     parent: base
//!     joint: {name: shoulder, type: revolute, axis: [0, 1, 0], origin: {xyz: [0, 0, 0.1]}, limits: [-1.5, 1.5]}
//!     inertial: {mass: 0.2, com: [0.05, 0, 0]}
//! servos:
//!   shoulder: {backend: dynamixel, bus: arm, id: 1, kp: 10.0, torque_limit: 1.5}
//! ";
//! let robot = Robot::from_yaml_str(text, "arm.yaml").unwrap();
//! let model = robot.spec.compile().unwrap();
//! let mut data = Data::new(&model);
//! forward_kinematics(&model, &mut data, &[0.0]);
//! let arm = model.body("arm").unwrap();
//! assert!((data.body_position[arm].z - 0.1).abs() < 1e-12);
//! assert_eq!(robot.servo("shoulder").unwrap().id, 1);
//!
//! // a mistake names the file, the line, the field and what was expected
//! let err = Robot::from_yaml_str("links:\n  base:\n    inertial: {mass: -1}\n", "bad.yaml").unwrap_err();
//! assert_eq!(err.to_string(), "bad.yaml:3:16: links.base.inertial.mass: expected a mass ≥ 0 kg, found -1");
//! ```

//! # Conventions
//! A body frame moves as `parent_from_body · M(q)` (see `aplomb_model::JointSpec`).
//! - URDF: link frames are the body frames; `parent_from_body` is the joint origin; every
//!   anchor is 0; the inertial origin (xyz and rpy) is applied, so the inertia is rotated into
//!   the link frame.
//! - MJCF: `parent_from_body` is the body's `pos` and orientation (any of `quat`, `axisangle`,
//!   `euler`, `xyaxes`, `zaxis`, honouring `<compiler angle eulerseq>`; the MJCF default angle
//!   unit is degree), composed with enclosing `<frame>`s; a joint's `pos` is its anchor and its
//!   `axis` is normalised. A body with several joints becomes a chain: one massless body per
//!   joint but the last, named `<body>/<joint>`, placed at the identity, so the joints act in
//!   MuJoCo's order; the body itself carries the last joint and the mass. Unnamed joints are
//!   called `<body>_joint<k>`, unnamed bodies `body<k>`. A `<freejoint>` (or
//!   `type="free"`) leaves its body fixed at its initial pose, like MuJoCo's `qpos0`. Several
//!   top-level bodies, or one with a hinge or slide, hang from an implicit massless root
//!   `world`; named sites of `<worldbody>` become frames of the root. Joint `range` counts only
//!   when `limited="true"`, or when `limited` is absent and `autolimits` is on (the default).
//!   A body without `<inertial>` takes its mass from its geoms (`inertiafromgeom="auto"`, the
//!   default; `"true"` and `"false"` are honoured) as MuJoCo's compiler does: sphere, box,
//!   ellipsoid, cylinder and capsule (with `size` or `fromto`, solid or `shellinertia`),
//!   meshes (STL or OBJ files, or inline `vertex`/`face`, with the asset's `scale`, `refpos`,
//!   `refquat` and `inertia` = `legacy` (the default), `exact` or `shell`; `meshdir`,
//!   `assetdir` and `strippath` honoured), and primitives fitted to a mesh (`type="capsule"
//!   mesh="…"`, by the equivalent inertia box or, with `fitaabb`, the bounding box, scaled by
//!   `fitscale`); `mass` or `density` (default 1000 kg/m³), the geoms of
//!   `inertiagrouprange` (default 0–5). The mesh algorithm is described in the `mesh` module
//!   (volume and inertia of the pyramids on the face centroid, MuJoCo's principal axes); a
//!   body with several geoms gets the principal moments and axes MuJoCo's 3 × 3 Jacobi
//!   iteration finds, so that the result is MuJoCo's compiled inertia (agreement 1e-12
//!   relative on the shared SO-ARM100 and OpenManipulator-X). Then `boundmass` and
//!   `boundinertia`, and last `settotalmass` (every mass and inertia scaled; a warning says
//!   by how much).
//!   Actuators on joints give the servos when they are position servos: `<position>` (kp,
//!   default 1; kv or `dampratio`), or `<general>` with `gaintype="fixed"`,
//!   `biastype="affine"`, `gainprm="kp"`, `biasprm="0 -kp -kv"`. Actuator defaults are one
//!   set per class, shared by every actuator kind, as in MuJoCo (a `<general>` default gives
//!   a `<position>` its kp). `dampratio` becomes kv = 2 ζ √(kp m), m = 1 / (gear² (M⁻¹)ⱼⱼ)
//!   the reflected inertia at q = 0 (M the joint-space inertia with armature, with the
//!   6 dofs of a free root). The torque limit comes from `forcerange` (when limited) or the
//!   joint's `actuatorfrcrange`, `gear` is the gear ratio, `ctrlrange` (when limited) or
//!   `inheritrange` × the joint range the servo's control range; id = 1 + the actuator's
//!   index, bus `main`, backend `sim`. A joint's `actuatorfrcrange` (else its position
//!   actuator's `forcerange`) gives its effort limit. Geoms are kept as
//!   [`Robot::geoms`] for the export (meshes by file, fitted primitives as primitives).
//!   What changes the physics and is not imported is listed in [`Robot::warnings`] with file
//!   and line (`aplomb check` prints them): other actuators (motor, velocity, …, actuators on
//!   tendons or sites), `<equality>`, `<tendon>`, a non-default `gravity`, joint `stiffness`
//!   and `springref`, body `gravcomp` and `mocap`, `<composite>`, `<flexcomp>`,
//!   `<replicate>`, `<attach>`, actuator dynamics (`timeconst`), `balanceinertia`.
//!
//! # Limitations
//! Ignored by the URDF importer: `<visual>`, `<collision>`, `<material>`, `<gazebo>`,
//! `<transmission>`, `<mimic>` (the mimicking joint moves on its own), `<calibration>`,
//! `<safety_controller>`, the URDF 1.2 limit attributes `acceleration`, `deceleration` and
//! `jerk`. A `<limit>` with effort or velocity 0 leaves that limit unknown; a `continuous`
//! joint is a revolute joint without limits. `floating`, `planar` and `spherical` joints are
//! refused ([`ErrorKind::Unsupported`]). Positions: URDF errors point at the element (or the
//! attribute value, for numbers); urdf-rs's own errors, after those checks, carry no line.
//!
//! Ignored by the MJCF importer: `<option>` (but `gravity`, warned), `<size>`, `<visual>`,
//! `<statistic>`, `<extension>`, `<custom>`, `<keyframe>`, `<contact>` (pairs and excludes),
//! `<sensor>`, `<light>`, `<camera>`, `<skin>`, textures, materials and height fields; geom
//! contact parameters (friction, `solref`, `solimp`, `margin`…); unnamed sites; joint
//! `margin`, `solreflimit`, `solimplimit`, `solreffriction`, `solimpfriction`; and, with a
//! warning each, the physics listed under Conventions. `fusestatic` and `discardvisual` change
//! nothing that is imported. Refused with an error: `ball` joints, a joint `ref` other than
//! 0, a free joint on a nested body, mesh inertia `convex` (the hull is not computed) and
//! meshes MuJoCo itself refuses (too small a volume, moments violating A + B ≥ C), a
//! `shellinertia` mesh geom (MuJoCo wants it on the `<mesh>`), and an XML tree nested deeper
//! than [`MAX_DEPTH`] elements.
//!
//! Not written by the MJCF exporter: velocity limits (MJCF has none), servo bus, id, model,
//! direction, zero offset and gear ratio (hardware mapping, not physics), mesh assets' own
//! `refpos`/`refquat` (folded into the geom frames; a mesh with both `refquat` and a
//! non-uniform scale is skipped with a warning) and contact parameters of the geometry (see
//! [`Geometry`] for how geoms collide). A body with zero mass is written without
//! `<inertial>`; a point mass gets principal moments of 1e-12 kg·m²; the compiler's
//! `boundmass="1e-9" boundinertia="1e-12"` lets MuJoCo accept massless moving bodies.

#![deny(missing_docs)]

mod error;
mod export;
pub mod format;
mod locate;
mod mesh;
mod mjcf;
mod nesting;
pub mod poses;
mod robot;
mod rotation;
mod urdf;
mod yaml;

pub use error::{DescriptionError, ErrorKind};
pub use nesting::{check_yaml_nesting, first_non_finite, MAX_YAML_BYTES, MAX_YAML_DEPTH};

/// The line and column of a field path (`servos.elbow.model`, `soles[0].polygon`) in the text
/// of a YAML robot file, or of its innermost part found: for checks made after loading (a
/// backend that does not know a servo model) to name the line as the loader's errors do.
pub fn locate_field(text: &str, path: &str) -> Option<aplomb_model::SourceSpan> {
    locate::locate(text, path)
}

/// The deepest nesting of XML elements a URDF or MJCF file may have (a `<body>` in a `<body>`
/// … or `<frame>`s in `<frame>`s count one level each). Real robots stay far below (a
/// 40-link chain nests about 45 deep); a deeper file is refused before it is walked, so that
/// no input can exhaust the stack.
pub const MAX_DEPTH: usize = 200;

/// Refuses a document nested deeper than [`MAX_DEPTH`], naming the first element too deep.
pub(crate) fn check_depth(doc: &roxmltree::Document, file: &str) -> Result<(), DescriptionError> {
    // the ends of the open elements, innermost last: an element is inside every one that
    // ends after it starts (document order, no recursion)
    let mut open: Vec<usize> = Vec::new();
    for node in doc.descendants().filter(|n| n.is_element()) {
        let range = node.range();
        while open.last().is_some_and(|&end| end <= range.start) {
            open.pop();
        }
        open.push(range.end);
        if open.len() > MAX_DEPTH {
            let p = doc.text_pos_at(range.start);
            return Err(DescriptionError::new(
                ErrorKind::Invalid,
                file,
                Some(aplomb_model::SourceSpan { line: p.row as usize, column: p.col as usize }),
                node.tag_name().name(),
                format!("expected elements nested at most {MAX_DEPTH} deep, found deeper"),
            ));
        }
    }
    Ok(())
}
pub use export::{to_mjcf, write_mjcf, Geometry, MjcfOptions};
pub use robot::{
    load_robot, Backend, ContactSensor, Effector, Geom, OpenCr, Robot, Servo, Shape, Sole, Warning, FEETECH_MAX_ID,
    FEETECH_MODELS,
};
