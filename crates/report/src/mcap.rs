//! Telemetry as MCAP (`telemetry.mcap`), for Foxglove and every MCAP reader: one message per
//! tick on each channel, log time = publish time = the tick's time.
//!
//! | topic | schema (JSON) | what |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms` | every body's pose in its parent (`world` for the root), at the measured posture |
//! | `/scene` | `foxglove.SceneUpdate` | the links (parent to child origins) and soles, the support polygon coloured by the margin, the CoM and its ground projection, world frame |
//! | `/joints/measured`, `/joints/commanded`, `/joints/solved` | `aplomb.JointPositions` | joint positions by name, rad |
//! | `/margin` | `aplomb.Balance` | the signed margin (m), CoM, stance, mode, guard |
//! | `/reach_error` | `aplomb.ReachErrors` | each effector's distance to its target (m; `null` without one) |
//! | `/events` | `aplomb.Events` | the tick's events as data (the JSON lines' schema), often none |
//!
//! The world frame is the controller's: the stance's root body held where the measured
//! posture put it at the start and at each stance change. The records carry joint positions,
//! not body poses; [`McapWriter`] computes them with [`forward_kinematics`] on the writer's
//! thread (never the control loop's) from the [`Kinematics`] it is given — without one it
//! writes every channel but `/tf` and the links.
//!
//! Foxglove's schemas are JSON Schemas of the message fields used here, in Foxglove's names
//! (`timestamp` as `{sec, nsec}`, quaternions `{x, y, z, w}`, colours `{r, g, b, a}` in 0–1,
//! line types 0 strip, 1 loop, 2 list). Chunks are zstd-compressed.

use std::collections::BTreeMap;
use std::io::{self, Seek, Write};

use aplomb_control::TickRecord;
use aplomb_model::{fix_support_here, forward_kinematics, set_support, BodyId, Data, Model};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use crate::telemetry::{EventView, Names};

/// The topics of a telemetry MCAP file, in the order of their channels.
pub const TOPICS: [&str; 8] =
    ["/tf", "/scene", "/joints/measured", "/joints/commanded", "/joints/solved", "/margin", "/reach_error", "/events"];

/// What the writer needs to place every body: the model, each stance's root body and the
/// soles (body, vertices in the body frame).
#[derive(Clone, Debug)]
pub struct Kinematics {
    /// The robot's model.
    pub model: Model,
    /// The root body of each stance, in the controller's order.
    pub stance_roots: Vec<BodyId>,
    /// Soles: body and vertices in its frame, m.
    pub soles: Vec<(BodyId, Vec<Vector3<f64>>)>,
    /// The soles' names (a sole's own stance, or `sole K`).
    pub sole_names: Vec<String>,
}

impl Kinematics {
    /// The kinematics of a controller built from `model` and `spec`.
    pub fn new(model: &Model, spec: &aplomb_control::ControllerSpec) -> Self {
        Self {
            model: model.clone(),
            stance_roots: spec.stances.iter().map(|s| s.root).collect(),
            soles: spec.soles.iter().map(|s| (s.body, s.vertices.clone())).collect(),
            sole_names: (0..spec.soles.len())
                .map(|k| {
                    spec.stances.iter().find(|s| s.soles == [k]).map_or_else(|| format!("sole {k}"), |s| s.name.clone())
                })
                .collect(),
        }
    }
}

const TIME: &str =
    r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0}}}"#;

fn schema_frame_transforms() -> String {
    let vec3 = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
    let quat = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;
    format!(
        r#"{{"title":"foxglove.FrameTransforms","description":"A list of transforms between frames","type":"object","properties":{{"transforms":{{"type":"array","items":{{"title":"foxglove.FrameTransform","type":"object","properties":{{"timestamp":{TIME},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{vec3},"rotation":{quat}}}}}}}}}}}"#
    )
}

fn schema_scene_update() -> String {
    let vec3 = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
    let quat = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;
    let color = r#"{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"#;
    let pose = format!(r#"{{"type":"object","properties":{{"position":{vec3},"orientation":{quat}}}}}"#);
    let line = format!(
        r#"{{"title":"foxglove.LinePrimitive","type":"object","properties":{{"type":{{"type":"integer","description":"0 line strip, 1 line loop, 2 line list"}},"pose":{pose},"thickness":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"points":{{"type":"array","items":{vec3}}},"color":{color},"colors":{{"type":"array","items":{color}}},"indices":{{"type":"array","items":{{"type":"integer"}}}}}}}}"#
    );
    let sphere = format!(
        r#"{{"title":"foxglove.SpherePrimitive","type":"object","properties":{{"pose":{pose},"size":{vec3},"color":{color}}}}}"#
    );
    let any = r#"{"type":"array","items":{"type":"object"}}"#;
    format!(
        r#"{{"title":"foxglove.SceneUpdate","description":"An update to the entities of a 3D scene","type":"object","properties":{{"deletions":{any},"entities":{{"type":"array","items":{{"title":"foxglove.SceneEntity","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"metadata":{any},"arrows":{any},"cubes":{any},"spheres":{{"type":"array","items":{sphere}}},"cylinders":{any},"lines":{{"type":"array","items":{line}}},"triangles":{any},"texts":{any},"models":{any}}}}}}}}}}}"#
    )
}

fn schema_of(title: &str, properties: &str) -> String {
    format!(r#"{{"title":"{title}","type":"object","properties":{{"timestamp":{TIME},{properties}}}}}"#)
}

/// The schema name and JSON Schema of each topic of [`TOPICS`].
fn schemas() -> [(&'static str, String); 8] {
    let by_name = r#"{"type":"object","additionalProperties":{"type":["number","null"]}}"#;
    let joints = schema_of("aplomb.JointPositions", &format!(r#""position":{by_name}"#));
    [
        ("foxglove.FrameTransforms", schema_frame_transforms()),
        ("foxglove.SceneUpdate", schema_scene_update()),
        ("aplomb.JointPositions", joints.clone()),
        ("aplomb.JointPositions", joints.clone()),
        ("aplomb.JointPositions", joints),
        (
            "aplomb.Balance",
            schema_of(
                "aplomb.Balance",
                r#""margin":{"type":["number","null"]},"com":{"type":"object"},"stance":{"type":"string"},"mode":{"type":"string"},"guard":{"type":"boolean"}"#,
            ),
        ),
        ("aplomb.ReachErrors", schema_of("aplomb.ReachErrors", &format!(r#""error":{by_name}"#))),
        (
            "aplomb.Events",
            schema_of(
                "aplomb.Events",
                r#""events":{"type":"array","items":{"type":"object"}},"dropped":{"type":"integer"}"#,
            ),
        ),
    ]
}

fn mcap_error(e: mcap::McapError) -> io::Error {
    match e {
        mcap::McapError::Io(e) => e,
        e => io::Error::other(e.to_string()),
    }
}

/// The bodies' world poses the controller would see, from the records' joint positions.
pub(crate) struct Placer {
    kinematics: Kinematics,
    pub(crate) data: Data,
    /// The stance whose root is held, once the controller started.
    fixed: Option<usize>,
}

impl Placer {
    pub(crate) fn new(kinematics: Kinematics) -> Self {
        let data = Data::new(&kinematics.model);
        Self { kinematics, data, fixed: None }
    }

    /// Places every body at `record`'s measured posture (records in order).
    pub(crate) fn place(&mut self, record: &TickRecord) {
        let q = &record.q_measured;
        if q.len() != self.kinematics.model.nq || q.iter().any(|x| !x.is_finite()) {
            return; // keep the last poses
        }
        let model = &self.kinematics.model;
        let started = !matches!(record.mode, aplomb_control::Mode::WaitingForStates);
        if !started {
            set_support(model, &mut self.data, None);
            self.fixed = None;
            forward_kinematics(model, &mut self.data, q);
            return;
        }
        forward_kinematics(model, &mut self.data, q);
        if self.fixed != Some(record.stance) {
            // as the controller does: the new stance's root stays where this posture puts it
            if let Some(&root) = self.kinematics.stance_roots.get(record.stance) {
                fix_support_here(model, &mut self.data, root);
                forward_kinematics(model, &mut self.data, q);
            }
            self.fixed = Some(record.stance);
        }
    }
}

/// Writes [`TOPICS`] into an MCAP file, one message per record on each.
pub struct McapWriter<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: [u16; 8],
    sequence: u32,
    placer: Option<Placer>,
    buf: Vec<u8>,
}

impl<W: Write + Seek> std::fmt::Debug for McapWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter").field("sequence", &self.sequence).finish()
    }
}

fn stamp(time: f64) -> (u64, Value) {
    let t = if time.is_finite() && time > 0.0 { time } else { 0.0 };
    let ns = (t * 1e9).round() as u64;
    (ns, json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000}))
}

fn xyz(v: &Vector3<f64>) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

fn xyzw(r: &Matrix3<f64>) -> Value {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    json!({"x": q.i, "y": q.j, "z": q.k, "w": q.w})
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

/// Green well inside, yellow near the edge (within 1 cm), red outside.
fn margin_colour(margin: f64) -> Value {
    let (r, g, b) = if !margin.is_finite() {
        (0.5, 0.5, 0.5)
    } else if margin <= 0.0 {
        (0.85, 0.15, 0.15)
    } else if margin < 0.01 {
        (0.95, 0.75, 0.1)
    } else {
        (0.15, 0.7, 0.3)
    };
    json!({"r": r, "g": g, "b": b, "a": 1.0})
}

fn entity(time: &Value, id: &str, spheres: Vec<Value>, lines: Vec<Value>) -> Value {
    json!({
        "timestamp": time, "frame_id": "world", "id": id, "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": false, "metadata": [], "arrows": [], "cubes": [], "spheres": spheres,
        "cylinders": [], "lines": lines, "triangles": [], "texts": [], "models": [],
    })
}

fn line(kind: u8, points: Vec<Value>, thickness: f64, colour: Value) -> Value {
    json!({
        "type": kind,
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "thickness": thickness, "scale_invariant": false, "points": points, "color": colour,
        "colors": [], "indices": [],
    })
}

fn sphere(at: Value, size: f64, colour: Value) -> Value {
    json!({
        "pose": {"position": at, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "size": {"x": size, "y": size, "z": size}, "color": colour,
    })
}

impl<W: Write + Seek> McapWriter<W> {
    /// A writer into `out` for records named by `names`; `kinematics` places the bodies.
    pub fn new(out: W, names: &Names, kinematics: Option<Kinematics>) -> io::Result<Self> {
        let options =
            mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).compression_threads(0).profile("");
        let mut writer = options.create(out).map_err(mcap_error)?;
        let mut metadata = BTreeMap::new();
        // which build wrote the file (the header's writer field stays the mcap crate's default)
        metadata.insert("aplomb_version".to_string(), env!("CARGO_PKG_VERSION").to_string());
        metadata.insert("joints".to_string(), names.joints.join(","));
        let mut channels = [0u16; 8];
        for (k, (topic, (name, schema))) in TOPICS.iter().zip(schemas()).enumerate() {
            let schema_id = writer.add_schema(name, "jsonschema", schema.as_bytes()).map_err(mcap_error)?;
            let meta = if topic.starts_with("/joints") { metadata.clone() } else { BTreeMap::new() };
            channels[k] = writer.add_channel(schema_id, topic, "json", &meta).map_err(mcap_error)?;
        }
        let placer = kinematics.map(Placer::new);
        Ok(Self { writer, channels, sequence: 0, placer, buf: Vec::with_capacity(16 * 1024) })
    }

    fn put(&mut self, channel: usize, log_time: u64, message: &Value) -> io::Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, message)?;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[channel],
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.writer.write_to_known_channel(&header, &self.buf).map_err(mcap_error)
    }

    /// Writes one record: a message on every topic.
    pub fn write(&mut self, names: &Names, record: &TickRecord) -> io::Result<()> {
        let (ns, time) = stamp(record.time);
        let mut link_lines = Vec::new();
        let mut transforms = Vec::new();
        if let Some(placer) = &mut self.placer {
            placer.place(record);
            let (model, data) = (&placer.kinematics.model, &placer.data);
            for b in 0..model.nbody {
                let (parent, translation, rotation) = if b == 0 {
                    ("world", data.body_position[0], data.body_rotation[0])
                } else {
                    let p = model.body_parent[b];
                    let rp = data.body_rotation[p];
                    (
                        model.body_name[p].as_str(),
                        rp.transpose() * (data.body_position[b] - data.body_position[p]),
                        rp.transpose() * data.body_rotation[b],
                    )
                };
                transforms.push(json!({
                    "timestamp": time, "parent_frame_id": parent, "child_frame_id": model.body_name[b],
                    "translation": xyz(&translation), "rotation": xyzw(&rotation),
                }));
            }
            let mut segments = Vec::new();
            for b in 1..model.nbody {
                segments.push(xyz(&data.body_position[model.body_parent[b]]));
                segments.push(xyz(&data.body_position[b]));
            }
            link_lines.push(line(2, segments, 0.006, json!({"r": 0.45, "g": 0.5, "b": 0.6, "a": 1.0})));
            for (body, vertices) in &placer.kinematics.soles {
                let points = vertices.iter().map(|v| xyz(&data.point_in_world(*body, v))).collect();
                link_lines.push(line(1, points, 0.003, json!({"r": 0.2, "g": 0.3, "b": 0.8, "a": 1.0})));
            }
        }
        self.put(0, ns, &json!({"transforms": transforms}))?;

        let colour = margin_colour(record.margin);
        let support: Vec<Value> = record.support.iter().map(|p| json!({"x": p[0], "y": p[1], "z": 0.0})).collect();
        let com = json!({"x": record.com[0], "y": record.com[1], "z": record.com[2]});
        let ground = json!({"x": record.com[0], "y": record.com[1], "z": 0.0});
        let com_ok = record.com.iter().all(|x| x.is_finite());
        let (com_spheres, com_lines) = if com_ok {
            (
                vec![sphere(com.clone(), 0.02, colour.clone()), sphere(ground.clone(), 0.01, colour.clone())],
                vec![line(0, vec![com.clone(), ground], 0.002, colour.clone())],
            )
        } else {
            (vec![], vec![])
        };
        let mut entities = vec![
            entity(&time, "support", vec![], vec![line(1, support, 0.004, colour.clone())]),
            entity(&time, "com", com_spheres, com_lines),
        ];
        if !link_lines.is_empty() {
            entities.push(entity(&time, "links", vec![], link_lines));
        }
        self.put(1, ns, &json!({"deletions": [], "entities": entities}))?;

        for (k, q) in [(2, &record.q_measured), (3, &record.q_command), (4, &record.q_solution)] {
            let position: serde_json::Map<String, Value> =
                names.joints.iter().zip(q.iter()).map(|(n, &x)| (n.clone(), finite_or_null(x))).collect();
            self.put(k, ns, &json!({"timestamp": time, "position": position}))?;
        }
        let stance = names.stances.get(record.stance).map_or("?", String::as_str);
        self.put(
            5,
            ns,
            &json!({"timestamp": time, "margin": finite_or_null(record.margin),
                    "com": com, "stance": stance, "mode": record.mode.name(), "guard": record.guard_active}),
        )?;
        let error: serde_json::Map<String, Value> =
            names.effectors.iter().zip(&record.reach_error).map(|(n, &e)| (n.clone(), finite_or_null(e))).collect();
        self.put(6, ns, &json!({"timestamp": time, "error": error}))?;
        let events: Vec<Value> = record
            .events
            .iter()
            .map(|e| serde_json::to_value(EventView { names, event: e }).unwrap_or(Value::Null))
            .collect();
        self.put(7, ns, &json!({"timestamp": time, "events": events, "dropped": record.events_dropped}))?;
        self.sequence = self.sequence.wrapping_add(1);
        Ok(())
    }

    /// Writes the summary and the footer; the file is complete after this.
    pub fn finish(&mut self) -> io::Result<()> {
        self.writer.finish().map(|_| ()).map_err(mcap_error)
    }

    /// The underlying writer (after [`finish`](Self::finish)).
    pub fn into_inner(self) -> W {
        self.writer.into_inner()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_message_per_record_on_every_topic_at_the_ticks_time() {
        let names = Names {
            joints: vec!["knee".into()],
            effectors: vec!["foot".into()],
            stances: vec!["base".into()],
            buses: vec!["legs".into()],
            servos: vec![(0, 1)],
        };
        let mut out = std::io::Cursor::new(Vec::new());
        let mut writer = McapWriter::new(&mut out, &names, None).unwrap();
        let mut record = TickRecord::new(1, 1, 1);
        for k in 0..3 {
            record.tick = k;
            record.time = 0.005 * k as f64;
            record.q_measured[0] = f64::NAN; // written as null, never dropped
            writer.write(&names, &record).unwrap();
        }
        writer.finish().unwrap();
        drop(writer);
        let bytes = out.into_inner();
        let mut seen: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let message = message.unwrap();
            seen.entry(message.channel.topic.clone()).or_default().push(message.log_time);
            let body: Value = serde_json::from_slice(&message.data).unwrap();
            if message.channel.topic == "/joints/measured" {
                assert!(body["position"]["knee"].is_null(), "{body}");
            }
        }
        assert_eq!(seen.keys().map(String::as_str).collect::<Vec<_>>().len(), TOPICS.len());
        for topic in TOPICS {
            assert_eq!(seen[topic], [0, 5_000_000, 10_000_000], "{topic}");
        }
    }

    #[test]
    fn the_schemas_are_json() {
        for (name, schema) in schemas() {
            let value: Value = serde_json::from_str(&schema).unwrap_or_else(|e| panic!("{name}: {e}\n{schema}"));
            assert_eq!(value["title"], name);
        }
    }
}
