//! The YAML robot-file loader (format: [`crate::format`]).

use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::marker::PhantomData;
use std::path::Path;

use aplomb_model::{BodySpec, FrameSpec, Inertial, JointKind, JointSpec, ModelSpec, SourceSpan};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;

use crate::error::{DescriptionError, ErrorKind};
use crate::locate::locate;
use crate::robot::{Backend, ContactSensor, Effector, OpenCr, Robot, Servo, Sole};
use crate::rotation::{from_rpy, from_wxyz};

/// A YAML mapping kept in file order; a repeated key is an error.
struct Ordered<T>(Vec<(String, T)>);

impl<T> Default for Ordered<T> {
    fn default() -> Self {
        Self(Vec::new())
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Ordered<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Ordered<T>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a mapping of names to entries")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
                let mut out: Vec<(String, T)> = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    if out.iter().any(|(k, _)| *k == key) {
                        return Err(de::Error::custom(format!("expected unique names, found `{key}` twice")));
                    }
                    let value = map.next_value()?;
                    out.push((key, value));
                }
                Ok(Ordered(out))
            }
            fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
                Ok(Ordered(Vec::new()))
            }
        }
        deserializer.deserialize_map(V(PhantomData))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileY {
    name: Option<String>,
    urdf: Option<String>,
    mjcf: Option<String>,
    #[serde(default)]
    links: Ordered<LinkY>,
    #[serde(default)]
    soles: Vec<SoleY>,
    #[serde(default)]
    servos: Ordered<ServoY>,
    #[serde(default)]
    effectors: Ordered<EffectorY>,
    #[serde(default)]
    contact_sensors: Vec<ContactSensorY>,
    #[serde(default)]
    buses: Ordered<BusY>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BusY {
    baud: Option<u32>,
    opencr: Option<OpenCrY>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct OpenCrY {
    id: u32,
    #[serde(default)]
    body: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ContactSensorY {
    name: Option<String>,
    backend: Backend,
    bus: String,
    id: u32,
    soles: Vec<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkY {
    parent: Option<String>,
    joint: Option<JointY>,
    inertial: Option<InertialY>,
}

#[derive(Deserialize, Default, Clone, Copy, PartialEq)]
#[serde(rename_all = "lowercase")]
enum KindY {
    Revolute,
    Prismatic,
    #[default]
    Fixed,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointY {
    name: Option<String>,
    #[serde(rename = "type", default)]
    kind: KindY,
    origin: Option<PoseY>,
    axis: Option<[f64; 3]>,
    anchor: Option<[f64; 3]>,
    limits: Option<[f64; 2]>,
    velocity_limit: Option<f64>,
    effort_limit: Option<f64>,
    damping: Option<f64>,
    armature: Option<f64>,
    friction: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseY {
    xyz: Option<[f64; 3]>,
    rpy: Option<[f64; 3]>,
    quat: Option<[f64; 4]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InertialY {
    mass: f64,
    com: Option<[f64; 3]>,
    inertia: Option<InertiaY>,
}

/// `{ixx, iyy, izz, ixy, ixz, iyz}` or a 3 × 3 list.
struct InertiaY(Matrix3<f64>);

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InertiaMapY {
    ixx: f64,
    iyy: f64,
    izz: f64,
    #[serde(default)]
    ixy: f64,
    #[serde(default)]
    ixz: f64,
    #[serde(default)]
    iyz: f64,
}

impl<'de> Deserialize<'de> for InertiaY {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = InertiaY;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("{ixx, iyy, izz, ixy, ixz, iyz} or a 3 × 3 list [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<InertiaY, A::Error> {
                let m = InertiaMapY::deserialize(de::value::MapAccessDeserializer::new(map))?;
                Ok(InertiaY(Matrix3::new(m.ixx, m.ixy, m.ixz, m.ixy, m.iyy, m.iyz, m.ixz, m.iyz, m.izz)))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<InertiaY, A::Error> {
                let mut rows = Vec::new();
                while let Some(row) = seq.next_element::<[f64; 3]>()? {
                    rows.push(row);
                }
                if rows.len() != 3 {
                    return Err(de::Error::invalid_length(rows.len(), &"3 rows of 3 numbers"));
                }
                Ok(InertiaY(Matrix3::from_fn(|r, c| rows[r][c])))
            }
        }
        deserializer.deserialize_any(V)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SoleY {
    name: Option<String>,
    body: String,
    #[serde(default)]
    z: f64,
    polygon: Vec<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ServoY {
    backend: Option<Backend>,
    bus: Option<String>,
    id: Option<u32>,
    model: Option<String>,
    kp: Option<f64>,
    kv: Option<f64>,
    torque_limit: Option<f64>,
    zero_offset: Option<f64>,
    direction: Option<i8>,
    gear_ratio: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EffectorY {
    body: String,
    position: Option<[f64; 3]>,
    rpy: Option<[f64; 3]>,
    quat: Option<[f64; 4]>,
}

/// Builds errors that point into the YAML text.
struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, path: &str, message: impl Into<String>) -> DescriptionError {
        DescriptionError::invalid(self.file, locate(self.text, path), path, message)
    }
}

fn rotation(
    ctx: &Ctx,
    path: &str,
    rpy: Option<[f64; 3]>,
    quat: Option<[f64; 4]>,
) -> Result<UnitQuaternion<f64>, DescriptionError> {
    match (rpy, quat) {
        (Some(_), Some(_)) => Err(ctx.err(path, "expected either `rpy` or `quat`, found both")),
        (Some(rpy), None) => Ok(from_rpy(rpy)),
        (None, Some(q)) => from_wxyz(q).ok_or_else(|| {
            ctx.err(&format!("{path}.quat"), format!("expected a non-zero quaternion [w, x, y, z], found {q:?}"))
        }),
        (None, None) => Ok(UnitQuaternion::identity()),
    }
}

fn pose(ctx: &Ctx, path: &str, pose: &PoseY) -> Result<Isometry3<f64>, DescriptionError> {
    let xyz = pose.xyz.unwrap_or_default();
    let rot = rotation(ctx, path, pose.rpy, pose.quat)?;
    Ok(Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), rot))
}

/// Converts a serde_yaml error: its path prefix and location become fields.
fn syntax_error(file: &str, error: &serde_yaml::Error) -> DescriptionError {
    let span = error.location().map(|l| SourceSpan { line: l.line(), column: l.column() });
    let mut message = error.to_string();
    if let Some(l) = error.location() {
        let suffix = format!(" at line {} column {}", l.line(), l.column());
        if let Some(stripped) = message.strip_suffix(&suffix) {
            message = stripped.to_owned();
        }
    }
    let (mut path, mut kind) = (String::new(), ErrorKind::Syntax);
    if let Some((prefix, rest)) = message.split_once(": ") {
        if !prefix.is_empty() && !prefix.contains(' ') {
            path = prefix.to_owned();
            message = rest.to_owned();
            kind = ErrorKind::Invalid;
        }
    }
    if let Some(field) = message.strip_prefix("missing field ") {
        message = format!("expected the field {field}, found none");
    }
    if message.starts_with("invalid") || message.starts_with("expected the field") || message.starts_with("unknown") {
        kind = ErrorKind::Invalid;
    }
    DescriptionError::new(kind, file, span, path, message)
}

/// Points a duplicate-key error at the second occurrence of the key.
fn duplicate_at_second(text: &str, mut error: DescriptionError) -> DescriptionError {
    let Some(key) =
        error.message.strip_prefix("expected unique names, found `").and_then(|m| m.strip_suffix("` twice"))
    else {
        return error;
    };
    let path = format!("{}.{key}", error.path);
    if let Some(first) = locate(text, &path) {
        let indent = first.column - 1;
        let second = text.lines().enumerate().skip(first.line).find(|(_, l)| {
            let t = l.trim_start();
            l.len() - t.len() == indent && crate::locate::key_at(t, key)
        });
        if let Some((n, _)) = second {
            error.span = Some(SourceSpan { line: n + 1, column: first.column });
        }
    }
    error.path = path;
    error
}

/// Loads a robot file from `text`; `base` resolves `urdf:` / `mjcf:` paths.
pub(crate) fn load(text: &str, file: &str, base: Option<&Path>) -> Result<Robot, DescriptionError> {
    crate::nesting::check_yaml_nesting(text, file)?;
    let parsed: FileY = serde_yaml::from_str(text).map_err(|e| duplicate_at_second(text, syntax_error(file, &e)))?;
    let ctx = Ctx { text, file };

    // the imported tree, if any
    let mut robot = match (&parsed.urdf, &parsed.mjcf) {
        (Some(_), Some(_)) => return Err(ctx.err("mjcf", "expected at most one of `urdf` and `mjcf`, found both")),
        (Some(p), None) => Robot::from_urdf_file(base.unwrap_or(Path::new(".")).join(p))?,
        (None, Some(p)) => Robot::from_mjcf_file(base.unwrap_or(Path::new(".")).join(p))?,
        (None, None) => {
            if parsed.links.0.is_empty() {
                return Err(ctx.err("links", "expected `links`, `urdf` or `mjcf`, found none of them"));
            }
            Robot { spec: ModelSpec { source_file: Some(file.to_owned()), ..Default::default() }, ..Default::default() }
        }
    };
    let imported = robot.spec.bodies.len();
    let default_name = Path::new(file).file_stem().and_then(|s| s.to_str()).unwrap_or("robot").to_owned();
    robot.spec.name =
        parsed.name.clone().unwrap_or_else(|| if imported > 0 { robot.spec.name.clone() } else { default_name });

    // inline links
    for (name, link) in &parsed.links.0 {
        let path = format!("links.{name}");
        let span = locate(text, &path);
        let mut body = BodySpec::fixed(name, link.parent.as_deref(), Isometry3::identity());
        body.source = span.clone();
        if let Some(j) = &link.joint {
            let jp = format!("{path}.joint");
            if let Some(o) = &j.origin {
                body.parent_from_body = pose(&ctx, &format!("{jp}.origin"), o)?;
            }
            let kind = match j.kind {
                KindY::Revolute => JointKind::Revolute,
                KindY::Prismatic => JointKind::Prismatic,
                KindY::Fixed => JointKind::Fixed,
            };
            let axis = j.axis.map_or(Vector3::z(), Vector3::from);
            let mut joint = JointSpec::new(j.name.as_deref().unwrap_or(name), kind, axis);
            joint.anchor = j.anchor.map_or(Vector3::zeros(), Vector3::from);
            if let Some(l) = j.limits.filter(|l| l.iter().any(|x| !x.is_finite())) {
                return Err(ctx.err(
                    &format!("{jp}.limits"),
                    format!(
                        "expected finite limits (leave `limits` out for an unlimited joint), found [{}, {}]",
                        l[0], l[1]
                    ),
                ));
            }
            for (field, value, max) in
                [("velocity_limit", j.velocity_limit, 1e4), ("effort_limit", j.effort_limit, 1e5)]
            {
                if let Some(v) = value.filter(|v| !(v.is_finite() && *v > 0.0 && *v <= max)) {
                    return Err(ctx.err(&format!("{jp}.{field}"), format!("expected a value in (0, {max}], found {v}")));
                }
            }
            joint.limits = j.limits;
            joint.velocity_limit = j.velocity_limit;
            joint.effort_limit = j.effort_limit;
            joint.damping = j.damping.unwrap_or(0.0);
            joint.armature = j.armature.unwrap_or(0.0);
            joint.friction = j.friction.unwrap_or(0.0);
            joint.source = locate(text, &jp);
            if kind == JointKind::Fixed && j.name.is_none() {
                joint.name.clear();
            }
            body.joint = joint;
        }
        if let Some(i) = &link.inertial {
            body.inertial = Inertial {
                mass: i.mass,
                com: i.com.map_or(Vector3::zeros(), Vector3::from),
                inertia: i.inertia.as_ref().map_or(Matrix3::zeros(), |m| m.0),
            };
        }
        robot.spec.bodies.push(body);
    }

    // a cycle of parents, named link by link
    let parent_of: std::collections::HashMap<&str, Option<&str>> =
        robot.spec.bodies.iter().map(|b| (b.name.as_str(), b.parent.as_deref())).collect();
    for (name, _) in &parsed.links.0 {
        let mut chain = vec![name.as_str()];
        let mut cur = name.as_str();
        while let Some(Some(p)) = parent_of.get(cur) {
            chain.push(p);
            if *p == name.as_str() {
                return Err(ctx.err(
                    &format!("links.{name}.parent"),
                    format!("expected a chain of parents that ends at the root, found a cycle {}", chain.join(" → ")),
                ));
            }
            if chain.len() > parent_of.len() {
                break;
            }
            cur = p;
        }
    }

    // check the tree now, so that its errors point at the YAML lines
    let yaml_path = |field: &str| match field {
        "origin" => "joint.origin".to_owned(),
        "inertial.inertia" => "inertial.inertia".to_owned(),
        other => other.to_owned(),
    };
    let model = robot.spec.compile().map_err(|e| {
        let index =
            e.path.strip_prefix("bodies[").and_then(|t| t.split_once(']')).and_then(|(i, _)| i.parse::<usize>().ok());
        match index {
            Some(i) if i >= imported => {
                let name = &robot.spec.bodies[i].name;
                let rest = e.path.split_once("].").map_or("", |(_, r)| r);
                let path =
                    if rest.is_empty() { format!("links.{name}") } else { format!("links.{name}.{}", yaml_path(rest)) };
                DescriptionError::invalid(file, locate(text, &path).or(e.span), path, e.message)
            }
            Some(i) => {
                let src = robot.spec.source_file.clone().unwrap_or_default();
                DescriptionError::from_compile(&src, e, |_, rest| {
                    format!("body `{}`.{rest}", robot.spec.bodies[i].name)
                })
            }
            None => DescriptionError::invalid(
                file,
                locate(text, "links").or(e.span),
                if imported > 0 { e.path } else { "links".into() },
                e.message,
            ),
        }
    })?;

    // soles
    for (k, s) in parsed.soles.iter().enumerate() {
        let path = format!("soles[{k}]");
        if model.body(&s.body).is_none() {
            return Err(ctx.err(
                &format!("{path}.body"),
                format!("expected the name of a body, found `{}`, which no body has", s.body),
            ));
        }
        if s.polygon.len() < 3 {
            return Err(
                ctx.err(&format!("{path}.polygon"), format!("expected at least 3 vertices, found {}", s.polygon.len()))
            );
        }
        if !s.z.is_finite() || s.polygon.iter().flatten().any(|x| !x.is_finite()) {
            return Err(ctx.err(&path, "expected finite numbers, found NaN or infinity"));
        }
        if s.z.abs() > MAX_SOLE_EXTENT || s.polygon.iter().flatten().any(|x| x.abs() > MAX_SOLE_EXTENT) {
            return Err(ctx.err(
                &format!("{path}.polygon"),
                format!("expected vertices within {MAX_SOLE_EXTENT} m of the foot's origin"),
            ));
        }
        if let Err(message) = check_sole_polygon(&s.polygon) {
            return Err(ctx.err(&format!("{path}.polygon"), message));
        }
        let name = s.name.clone().unwrap_or_else(|| s.body.clone());
        if robot.soles.iter().any(|o| o.name == name) {
            return Err(ctx.err(&format!("{path}.name"), format!("expected unique sole names, found `{name}` twice")));
        }
        robot.soles.push(Sole {
            name,
            body: s.body.clone(),
            vertices: s.polygon.iter().map(|v| Vector2::new(v[0], v[1])).collect(),
            z: s.z,
        });
    }

    // servos
    for (joint, s) in &parsed.servos.0 {
        let path = format!("servos.{joint}");
        if model.joint(joint).is_none() {
            return Err(ctx.err(
                &path,
                format!("expected the name of a moving joint, found `{joint}`, which no moving joint has"),
            ));
        }
        let imported_servo = robot.servos.get(joint).cloned();
        if imported_servo.is_none() && s.id.is_none() {
            return Err(ctx.err(&path, "expected an `id` for a servo not imported from the MJCF actuators, found none"));
        }
        let mut servo = imported_servo.unwrap_or_default();
        if let Some(v) = s.backend {
            servo.backend = v;
        }
        if let Some(v) = &s.bus {
            servo.bus = v.clone();
        }
        if let Some(v) = s.id {
            servo.id = v;
        }
        if let Some(v) = &s.model {
            servo.model = v.clone();
        }
        servo.kp = s.kp.or(servo.kp);
        servo.kv = s.kv.or(servo.kv);
        servo.torque_limit = s.torque_limit.or(servo.torque_limit);
        servo.zero_offset = s.zero_offset.unwrap_or(servo.zero_offset);
        servo.direction = s.direction.unwrap_or(servo.direction);
        servo.gear_ratio = s.gear_ratio.unwrap_or(servo.gear_ratio);
        check_servo(&servo).map_err(|(field, message)| ctx.err(&format!("{path}.{field}"), message))?;
        robot.servos.insert(joint.clone(), servo);
    }
    let mut backends: BTreeMap<&str, (Backend, &str)> = BTreeMap::new();
    for (joint, servo) in &robot.servos {
        match backends.get(servo.bus.as_str()) {
            Some(&(backend, other)) if backend != servo.backend => {
                return Err(ctx.err(
                    &format!("servos.{joint}.backend"),
                    format!(
                        "expected one backend per bus: bus `{}` has `{}` servos (`{other}`) and a `{}` one",
                        servo.bus,
                        backend.as_str(),
                        servo.backend.as_str()
                    ),
                ))
            }
            _ => {
                backends.insert(servo.bus.as_str(), (servo.backend, joint.as_str()));
            }
        }
    }
    let mut ids = HashSet::new();
    for (joint, servo) in &robot.servos {
        if !ids.insert((servo.bus.clone(), servo.id)) {
            return Err(ctx.err(
                &format!("servos.{joint}.id"),
                format!("expected a servo id unique on bus `{}`, found id {} used twice", servo.bus, servo.id),
            ));
        }
    }

    // effectors
    for (name, e) in &parsed.effectors.0 {
        let path = format!("effectors.{name}");
        if model.body(&e.body).is_none() {
            return Err(ctx.err(
                &format!("{path}.body"),
                format!("expected the name of a body, found `{}`, which no body has", e.body),
            ));
        }
        let p = e.position.unwrap_or_default();
        let rot = rotation(&ctx, &path, e.rpy, e.quat)?;
        let body_from_frame = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot);
        if p.iter().any(|x| !x.is_finite()) {
            return Err(ctx.err(&format!("{path}.position"), "expected finite numbers, found NaN or infinity"));
        }
        if p.iter().any(|x| x.abs() > MAX_SOLE_EXTENT) {
            return Err(ctx.err(
                &format!("{path}.position"),
                format!("expected a point within {MAX_SOLE_EXTENT} m of its body's origin"),
            ));
        }
        robot.spec.frames.retain(|f| f.name != *name);
        robot.spec.frames.push(FrameSpec {
            name: name.clone(),
            body: e.body.clone(),
            body_from_frame,
            source: locate(text, &path),
        });
        robot.effectors.push(Effector { name: name.clone(), body: e.body.clone(), body_from_frame });
    }

    // foot-sensor boards
    for (k, c) in parsed.contact_sensors.iter().enumerate() {
        let path = format!("contact_sensors[{k}]");
        if c.backend != Backend::Dynamixel {
            return Err(ctx.err(
                &format!("{path}.backend"),
                format!("expected `dynamixel` (the only foot-sensor board so far), found `{}`", c.backend.as_str()),
            ));
        }
        if c.id > 252 {
            return Err(ctx.err(&format!("{path}.id"), format!("expected an id 0-252, found {}", c.id)));
        }
        if let Some((joint, _)) = robot.servos.iter().find(|(_, s)| s.bus == c.bus && s.id == c.id) {
            return Err(ctx.err(
                &format!("{path}.id"),
                format!("expected an id no servo uses on bus `{}`, found {} (servo of `{joint}`)", c.bus, c.id),
            ));
        }
        if c.soles.is_empty() || c.soles.len() > 255 {
            return Err(ctx.err(&format!("{path}.soles"), format!("expected 1 to 255 soles, found {}", c.soles.len())));
        }
        for (i, sole) in c.soles.iter().enumerate() {
            if !robot.soles.iter().any(|s| s.name == *sole) {
                return Err(ctx.err(
                    &format!("{path}.soles[{i}]"),
                    format!("expected the name of a sole, found `{sole}`, which no sole has"),
                ));
            }
        }
        robot.contact_sensors.push(ContactSensor {
            name: c.name.clone().unwrap_or_else(|| format!("board {}", c.id)),
            backend: c.backend,
            bus: c.bus.clone(),
            id: c.id,
            soles: c.soles.clone(),
        });
    }

    // devices of a bus other than its servos: an OpenCR
    for (name, bus) in &parsed.buses.0 {
        let path = format!("buses.{name}");
        let servo_on_bus = robot.servos.values().find(|s| s.bus == *name);
        let Some(servo) = servo_on_bus else {
            let known: std::collections::BTreeSet<&str> = robot.servos.values().map(|s| s.bus.as_str()).collect();
            return Err(ctx.err(
                &path,
                format!(
                    "expected the name of a bus the servos use ({}), found `{name}`",
                    known.into_iter().collect::<Vec<_>>().join(", ")
                ),
            ));
        };
        if let Some(baud) = bus.baud {
            if baud == 0 || baud > 10_500_000 {
                return Err(
                    ctx.err(&format!("{path}.baud"), format!("expected a baud rate from 1 to 10500000, found {baud}"))
                );
            }
            robot.bus_bauds.insert(name.clone(), baud);
        }
        if let Some(o) = &bus.opencr {
            if servo.backend != Backend::Dynamixel {
                return Err(ctx.err(
                    &format!("{path}.opencr"),
                    format!("an OpenCR sits on a Dynamixel bus; bus `{name}` is `{}`", servo.backend.as_str()),
                ));
            }
            if o.id > 252 {
                return Err(ctx.err(&format!("{path}.opencr.id"), format!("expected an id 0-252, found {}", o.id)));
            }
            if let Some((joint, _)) = robot.servos.iter().find(|(_, s)| s.bus == *name && s.id == o.id) {
                return Err(ctx.err(
                    &format!("{path}.opencr.id"),
                    format!("expected an id no servo uses on bus `{name}`, found {} (servo of `{joint}`)", o.id),
                ));
            }
            if let Some(c) = robot.contact_sensors.iter().find(|c| c.bus == *name && c.id == o.id) {
                return Err(ctx.err(
                    &format!("{path}.opencr.id"),
                    format!(
                        "expected an id no device uses on bus `{name}`, found {} (contact sensor `{}`)",
                        o.id, c.name
                    ),
                ));
            }
            let body =
                o.body.clone().unwrap_or_else(|| robot.spec.bodies.first().map(|b| b.name.clone()).unwrap_or_default());
            if !robot.spec.bodies.iter().any(|b| b.name == body) {
                return Err(ctx.err(
                    &format!("{path}.opencr.body"),
                    format!("expected the name of a link, found `{body}`, which no link has"),
                ));
            }
            robot.opencrs.push(OpenCr { bus: name.clone(), id: o.id, body });
        }
    }
    Ok(robot)
}

/// How far from its body's origin a sole vertex or an effector point may be, m: a foot or a
/// hand is not ten metres across.
pub const MAX_SOLE_EXTENT: f64 = 10.0;

/// The largest calibration offset a servo entry takes, rad: beyond a few turns it is a typo,
/// and a backend would turn it into commands far outside every joint's range.
pub const MAX_ZERO_OFFSET: f64 = 8.0 * std::f64::consts::TAU;

/// A sole polygon must enclose an area (at least 1 cm²) and must not cross itself: the support
/// polygon and the margin are taken from it.
fn check_sole_polygon(polygon: &[[f64; 2]]) -> Result<(), String> {
    let n = polygon.len();
    let area = 0.5
        * (0..n)
            .map(|i| {
                let (p, q) = (polygon[i], polygon[(i + 1) % n]);
                p[0] * q[1] - q[0] * p[1]
            })
            .sum::<f64>();
    if area.abs() < 1e-4 {
        return Err(format!("expected a polygon enclosing at least 1 cm², found {:.3} cm²", area.abs() * 1e4));
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    for i in 0..n {
        for j in i + 1..n {
            // edges that share a vertex cannot cross
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (a, b, c, d) = (polygon[i], polygon[(i + 1) % n], polygon[j], polygon[(j + 1) % n]);
            let (d1, d2, d3, d4) = (cross(c, d, a), cross(c, d, b), cross(a, b, c), cross(a, b, d));
            if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
                return Err(format!("expected a simple polygon, found edges {i} and {j} crossing"));
            }
        }
    }
    Ok(())
}

/// Checks the ranges of a servo's parameters; on failure, the field and the message.
pub(crate) fn check_servo(s: &Servo) -> Result<(), (&'static str, String)> {
    let positive = |field: &'static str, v: Option<f64>| match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err((field, format!("expected a value > 0, found {x}"))),
        _ => Ok(()),
    };
    positive("kp", s.kp)?;
    positive("torque_limit", s.torque_limit)?;
    positive("gear_ratio", Some(s.gear_ratio))?;
    if let Some(kv) = s.kv {
        if !(kv.is_finite() && kv >= 0.0) {
            return Err(("kv", format!("expected a value ≥ 0, found {kv}")));
        }
    }
    if !(s.zero_offset.is_finite() && s.zero_offset.abs() <= MAX_ZERO_OFFSET) {
        return Err((
            "zero_offset",
            format!(
                "expected an angle within ±{MAX_ZERO_OFFSET} rad (a few turns of the servo), found {}",
                s.zero_offset
            ),
        ));
    }
    if s.gear_ratio > 1000.0 {
        return Err(("gear_ratio", format!("expected a gear ratio of at most 1000, found {}", s.gear_ratio)));
    }
    for (field, value, max) in [("kp", s.kp, 1e5), ("kv", s.kv, 1e4), ("torque_limit", s.torque_limit, 1e4)] {
        if let Some(v) = value.filter(|&v| v > max) {
            return Err((field, format!("expected at most {max}, found {v}")));
        }
    }
    if s.direction != 1 && s.direction != -1 {
        return Err(("direction", format!("expected 1 or -1, found {}", s.direction)));
    }
    if s.backend == Backend::Feetech {
        if s.id > crate::robot::FEETECH_MAX_ID {
            return Err(("id", format!("expected a Feetech id 0–{}, found {}", crate::robot::FEETECH_MAX_ID, s.id)));
        }
        if !crate::robot::FEETECH_MODELS.iter().any(|m| m.eq_ignore_ascii_case(&s.model)) {
            return Err((
                "model",
                format!("expected a Feetech model ({}), found `{}`", crate::robot::FEETECH_MODELS.join(", "), s.model),
            ));
        }
    }
    Ok(())
}
