//! The loaded robot: a model spec plus what URDF and MJCF lack.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use aplomb_model::ModelSpec;
use nalgebra::{Isometry3, Vector2, Vector3};

use crate::error::{DescriptionError, ErrorKind};

/// A robot as loaded from a YAML, URDF or MJCF file.
#[derive(Clone, Debug, Default)]
pub struct Robot {
    /// The kinematic and inertial tree, ready for [`ModelSpec::compile`]. Its `frames`
    /// include the effectors and, for MJCF, the sites.
    pub spec: ModelSpec,
    /// Foot soles, in file order.
    pub soles: Vec<Sole>,
    /// The servo of each actuated joint, by joint name.
    pub servos: BTreeMap<String, Servo>,
    /// Named effector frames declared in the YAML file (also present in `spec.frames`).
    pub effectors: Vec<Effector>,
    /// Foot-sensor boards that measure the contacts of some soles.
    pub contact_sensors: Vec<ContactSensor>,
    /// OpenCR sub-controllers (servo power switch and trunk IMU), at most one per bus.
    pub opencrs: Vec<OpenCr>,
    /// The baud rate of a serial bus as the robot ships, by bus name (`buses.NAME.baud`).
    pub bus_bauds: BTreeMap<String, u32>,
    /// The file the robot was loaded from (the YAML file when it points at a URDF or MJCF).
    pub source: Option<PathBuf>,
    /// Visual and collision shapes read from a URDF or MJCF file, for the MJCF export (YAML
    /// robots have none).
    pub geoms: Vec<Geom>,
    /// What the loader read but did not import although it changes the physics, or could not
    /// read and skipped (a visual without a mesh file): file, line and what.
    pub warnings: Vec<Warning>,
}

/// A note of a loader about its file: something ignored or skipped that the user should know.
#[derive(Clone, Debug, PartialEq)]
pub struct Warning {
    /// The file, as given to the loader.
    pub file: String,
    /// 1-based line and column, when known.
    pub span: Option<aplomb_model::SourceSpan>,
    /// The element or field, e.g. `actuator/motor[m1]` or `link[hand]/visual`.
    pub path: String,
    /// What was ignored and what it means.
    pub message: String,
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(span) = &self.span {
            write!(f, ":{}:{}", span.line, span.column)?;
        }
        write!(f, ": ")?;
        if !self.path.is_empty() {
            write!(f, "{}: ", self.path)?;
        }
        write!(f, "{}", self.message)
    }
}

/// A visual or collision shape fixed on a body.
#[derive(Clone, Debug, PartialEq)]
pub struct Geom {
    /// Name; empty when the source gave none.
    pub name: String,
    /// The body it is fixed on.
    pub body: String,
    /// Its frame in the body frame. For a mesh, the frame of the mesh file's coordinates.
    pub placement: Isometry3<f64>,
    /// The shape, in that frame.
    pub shape: Shape,
    /// `true` for collision geometry (an MJCF geom with a non-zero `contype` or
    /// `conaffinity`, a URDF `<collision>`), `false` for visual only.
    pub collision: bool,
    /// Colour (red, green, blue, alpha in 0–1), when the source gave one.
    pub rgba: Option<[f64; 4]>,
}

/// The shape of a [`Geom`] (sizes in m).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A capsule along the frame's z axis.
    Capsule {
        /// Radius.
        radius: f64,
        /// Half the length of the cylindrical part.
        half_length: f64,
    },
    /// A cylinder along the frame's z axis.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Half its length.
        half_length: f64,
    },
    /// A box.
    Box {
        /// Half the side lengths.
        half: Vector3<f64>,
    },
    /// An ellipsoid.
    Ellipsoid {
        /// The three radii.
        radii: Vector3<f64>,
    },
    /// A triangle mesh from a file (STL or OBJ).
    Mesh {
        /// The mesh file, as resolved by the loader.
        file: PathBuf,
        /// Scale per axis.
        scale: [f64; 3],
    },
}

/// The contact polygon of a foot, in the plane z = `z` of its body frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Sole {
    /// Sole name.
    pub name: String,
    /// The body the sole is fixed on.
    pub body: String,
    /// Polygon vertices (x, y) in the body frame, in m, in order around the polygon.
    pub vertices: Vec<Vector2<f64>>,
    /// Height of the sole plane in the body frame, in m.
    pub z: f64,
}

impl Sole {
    /// The vertices as 3-D points in the body frame, in m.
    pub fn points(&self) -> impl Iterator<Item = Vector3<f64>> + '_ {
        self.vertices.iter().map(|v| Vector3::new(v.x, v.y, self.z))
    }
}

/// A foot-sensor board on a servo bus: it measures the ground contacts of `soles`, its
/// channel `k` being `soles[k]`, each contact in the frame of that sole's body.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactSensor {
    /// Name, for messages.
    pub name: String,
    /// The bus protocol (only `dynamixel` boards exist so far).
    pub backend: Backend,
    /// The bus it sits on (the name the servos use).
    pub bus: String,
    /// Its id on that bus.
    pub id: u32,
    /// The soles it measures, by name, in channel order.
    pub soles: Vec<String>,
}

/// An OpenCR sub-controller on a Dynamixel bus (the ROBOTIS OP3's): it switches the servos'
/// power and carries an IMU fixed on `body`.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenCr {
    /// The bus it sits on (the name the servos use).
    pub bus: String,
    /// Its id on that bus (200 as the OP3 ships).
    pub id: u32,
    /// The link its IMU is fixed on (default: the first link, the trunk of a humanoid).
    pub body: String,
}

/// Which servo backend drives a joint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The in-process simulated servo (`aplomb-hal-sim`).
    #[default]
    Sim,
    /// A Dynamixel Protocol 2.0 servo.
    Dynamixel,
    /// A CAN (MIT-mode) servo.
    Can,
    /// A Feetech SCS/STS serial-bus servo (the SO-100/SO-101 arms' STS3215).
    Feetech,
}

impl Backend {
    /// The name used in robot files: `sim`, `dynamixel`, `can` or `feetech`.
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::Dynamixel => "dynamixel",
            Backend::Can => "can",
            Backend::Feetech => "feetech",
        }
    }
}

/// The Feetech models a `feetech` servo entry may name (those of `aplomb-hal-feetech`, whose
/// tests check the two lists agree).
pub const FEETECH_MODELS: [&str; 4] = ["STS3215", "STS3250", "SM8512BL", "SCS0009"];

/// The highest Feetech servo id (254 is the broadcast id).
pub const FEETECH_MAX_ID: u32 = 253;

/// The servo driving one joint.
///
/// servo angle = `zero_offset` + `direction` · `gear_ratio` · joint angle.
#[derive(Clone, Debug, PartialEq)]
pub struct Servo {
    /// Backend kind.
    pub backend: Backend,
    /// Name of the bus the servo is on.
    pub bus: String,
    /// Servo id on its bus.
    pub id: u32,
    /// Servo model, e.g. `XM430-W350`; empty when unknown.
    pub model: String,
    /// Position stiffness in N·m/rad (N/m for a prismatic joint).
    pub kp: Option<f64>,
    /// Velocity gain in N·m·s/rad.
    pub kv: Option<f64>,
    /// Torque limit in N·m (N for a prismatic joint).
    pub torque_limit: Option<f64>,
    /// Servo angle at joint angle 0, in rad.
    pub zero_offset: f64,
    /// +1 or −1.
    pub direction: i8,
    /// Servo turns per joint turn.
    pub gear_ratio: f64,
    /// The range of the commanded position in rad (m for a prismatic joint) when it differs
    /// from the joint limits (an MJCF actuator's `ctrlrange`); `None`: the joint limits.
    pub ctrl_range: Option<[f64; 2]>,
}

impl Default for Servo {
    fn default() -> Self {
        Self {
            backend: Backend::Sim,
            bus: "main".into(),
            id: 0,
            model: String::new(),
            kp: None,
            kv: None,
            torque_limit: None,
            zero_offset: 0.0,
            direction: 1,
            gear_ratio: 1.0,
            ctrl_range: None,
        }
    }
}

/// A named frame fixed on a body (a hand, a tool point).
#[derive(Clone, Debug, PartialEq)]
pub struct Effector {
    /// Frame name.
    pub name: String,
    /// The body it is fixed on.
    pub body: String,
    /// Its placement in the body frame.
    pub body_from_frame: Isometry3<f64>,
}

impl Robot {
    /// Loads a YAML robot file (see [`format`](mod@crate::format)).
    pub fn from_yaml_file(path: impl AsRef<Path>) -> Result<Robot, DescriptionError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        crate::yaml::load(&text, &path.display().to_string(), path.parent())
            .map(|robot| Robot { source: Some(path.to_owned()), ..robot })
    }

    /// Loads a YAML robot from `text`; `name_for_errors` names it in error messages. A `urdf:`
    /// or `mjcf:` path in it is resolved relative to the current directory.
    pub fn from_yaml_str(text: &str, name_for_errors: &str) -> Result<Robot, DescriptionError> {
        crate::yaml::load(text, name_for_errors, None)
    }

    /// Loads a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Robot, DescriptionError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        crate::urdf::load(&text, &path.display().to_string())
            .map(|robot| Robot { source: Some(path.to_owned()), ..robot })
    }

    /// Loads a URDF robot from `text`; `name_for_errors` names it in error messages.
    pub fn from_urdf_str(text: &str, name_for_errors: &str) -> Result<Robot, DescriptionError> {
        crate::urdf::load(text, name_for_errors)
    }

    /// Loads an MJCF file; `<include file>` is resolved relative to it.
    pub fn from_mjcf_file(path: impl AsRef<Path>) -> Result<Robot, DescriptionError> {
        let path = path.as_ref();
        crate::mjcf::load_file(path).map(|robot| Robot { source: Some(path.to_owned()), ..robot })
    }

    /// Loads an MJCF robot from `text`; `name_for_errors` names it in error messages and
    /// `<include file>` is resolved relative to the current directory.
    pub fn from_mjcf_str(text: &str, name_for_errors: &str) -> Result<Robot, DescriptionError> {
        crate::mjcf::load_str(text, name_for_errors, Path::new("."))
    }

    /// The servo of joint `joint`, if it has one.
    pub fn servo(&self, joint: &str) -> Option<&Servo> {
        self.servos.get(joint)
    }

    /// The sole called `name`.
    pub fn sole(&self, name: &str) -> Option<&Sole> {
        self.soles.iter().find(|s| s.name == name)
    }

    /// Compiles the spec, mapping a compile error to a [`DescriptionError`] that names the
    /// source file and the body by name.
    pub fn compile(&self) -> Result<aplomb_model::Model, DescriptionError> {
        let file = self.spec.source_file.clone().unwrap_or_default();
        self.spec.compile().map_err(|e| {
            DescriptionError::from_compile(&file, e, |i, rest| match self.spec.bodies.get(i) {
                Some(b) => format!("body `{}`.{rest}", b.name),
                None => format!("bodies[{i}].{rest}"),
            })
        })
    }
}

/// Loads a robot file, choosing the format by extension: `.yaml`/`.yml` (robot file),
/// `.urdf`, `.xml`/`.mjcf` (MJCF).
pub fn load_robot(path: impl AsRef<Path>) -> Result<Robot, DescriptionError> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "yaml" | "yml" => Robot::from_yaml_file(path),
        "urdf" => Robot::from_urdf_file(path),
        "xml" | "mjcf" => Robot::from_mjcf_file(path),
        _ => Err(DescriptionError::new(
            ErrorKind::Unsupported,
            &path.display().to_string(),
            None,
            "",
            format!("expected a file ending in .yaml, .yml, .urdf, .xml or .mjcf, found extension `{ext}`"),
        )),
    }
}

pub(crate) fn read_text(path: &Path) -> Result<String, DescriptionError> {
    std::fs::read_to_string(path).map_err(|e| DescriptionError::io(&path.display().to_string(), &e))
}
