//! The server's state as JSON: the `model` reply, the `status` reply, the `state` stream and
//! the watchdog's `hold` notices. Network side only (these allocate).

use aplomb_control::{ControllerSpec, HoldReason, Mode};
use aplomb_model::{JointKind, Model};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde_json::{json, Map, Value};

use crate::server::{HoldNotice, ServerOptions, Snapshot};

/// Rounded to 1e-6 (µm, µrad): what a viewer needs, a third of the text.
fn r6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

fn v3(v: &Vector3<f64>) -> Value {
    json!([r6(v.x), r6(v.y), r6(v.z)])
}

fn quat(r: &Matrix3<f64>) -> [f64; 4] {
    let q = UnitQuaternion::from_matrix(r);
    [q.w, q.i, q.j, q.k]
}

/// The robot as the page draws it, sent once (`{"op":"model"}`).
pub(crate) fn model_json(model: &Model, spec: &ControllerSpec, options: &ServerOptions) -> Value {
    let bodies: Vec<Value> = (0..model.nbody)
        .map(|b| {
            json!({
                "name": model.body_name[b],
                "parent": if b == 0 { Value::Null } else { json!(model.body_parent[b]) },
                "mass": model.body_mass[b],
                "com": v3(&model.body_com[b]),
            })
        })
        .collect();
    let joints: Vec<Value> = (0..model.nq)
        .map(|j| {
            let [lo, hi] = model.joint_limits[j];
            json!({
                "name": model.joint_name[j],
                "body": model.joint_body[j],
                "kind": if model.joint_kind[j] == JointKind::Prismatic { "prismatic" } else { "revolute" },
                "axis": v3(&model.joint_axis[j]),
                "anchor": v3(&model.joint_anchor[j]),
                "limits": [lo, hi],
            })
        })
        .collect();
    let soles: Vec<Value> = spec
        .soles
        .iter()
        .map(|s| json!({"body": s.body, "vertices": s.vertices.iter().map(v3).collect::<Vec<_>>()}))
        .collect();
    let effectors: Vec<Value> =
        spec.effectors.iter().map(|e| json!({"name": e.name, "body": e.body, "point": v3(&e.point)})).collect();
    let l = &options.limits;
    json!({
        "robot": model.name,
        "nq": model.nq,
        "bodies": bodies,
        "joints": joints,
        "soles": soles,
        "effectors": effectors,
        "stances": spec.stances.iter().map(|s| s.name.clone()).collect::<Vec<_>>(),
        "balance": spec.balance,
        "watchdog": options.watchdog,
        "token": options.token.as_deref().is_some_and(|t| !t.is_empty()),
        "limits": {
            "max_nudge": l.max_nudge,
            "max_nudge_rotation": l.max_nudge_rotation,
            "max_target_distance": l.max_target_distance,
            "max_posture_step": l.max_posture_step,
        },
    })
}

/// Why the controller holds or stops, as data.
fn reason_json(mode: Mode, model: &Model) -> Value {
    let reason = match mode {
        Mode::Holding(r) | Mode::RampingToRest(r) | Mode::TorqueOff(r) => r,
        _ => return Value::Null,
    };
    let joint = |j: usize| model.joint_name.get(j).cloned().unwrap_or_else(|| format!("joint {j}"));
    match reason {
        HoldReason::StaleStates { joint: j } => json!({"kind": "stale_states", "joint": joint(j)}),
        HoldReason::ServoFault { joint: j, flags } => {
            json!({"kind": "servo_fault", "joint": joint(j), "flags": flags.names().collect::<Vec<_>>()})
        }
        HoldReason::BusErrors { bus } => json!({"kind": "bus_errors", "bus": bus}),
        HoldReason::StopRequested => json!({"kind": "stop_requested"}),
    }
}

/// A watchdog hold as told to `client`.
pub(crate) fn hold_json(notice: &HoldNotice, client: usize) -> Value {
    let yours = notice.client == client;
    let whose = if yours { "this client" } else { "another client" };
    let message = match notice.cause {
        crate::server::HoldCause::Silence => {
            format!("the robot holds its pose: {whose} moved it and was silent for longer than the watchdog")
        }
        crate::server::HoldCause::Disconnect => {
            format!("the robot holds its pose: {whose} moved it and disconnected")
        }
    };
    json!({"cause": notice.cause.as_str(), "time": notice.time, "yours": yours, "message": message})
}

fn guard_mode(forced: Option<bool>) -> &'static str {
    match forced {
        None => "auto",
        Some(true) => "on",
        Some(false) => "off",
    }
}

/// What `status` and the stream share: mode, balance, watchdog.
fn common(s: &Snapshot, model: &Model, stances: &[String], watchdog: f64) -> Map<String, Value> {
    let armed = s.clients.iter().filter(|c| c.armed).count();
    let silent = s.clients.iter().filter(|c| c.armed).map(|c| s.time - c.last_heard).fold(f64::NEG_INFINITY, f64::max);
    let mut m = Map::new();
    m.insert("time".into(), json!(s.time));
    m.insert("mode".into(), json!(s.mode.name()));
    m.insert("reason".into(), reason_json(s.mode, model));
    m.insert("guard_active".into(), json!(s.guard_active));
    m.insert("guard_mode".into(), json!(guard_mode(s.guard_forced)));
    m.insert("stance".into(), json!(stances.get(s.stance)));
    m.insert("margin".into(), json!(if s.margin.is_finite() { Some(r6(s.margin)) } else { None }));
    m.insert("com".into(), json!([r6(s.com[0]), r6(s.com[1]), r6(s.com[2])]));
    m.insert("support".into(), json!(s.support.iter().map(|p| [r6(p[0]), r6(p[1])]).collect::<Vec<_>>()));
    m.insert("playing".into(), json!(s.playing.map(|(step, n)| json!({"step": step, "steps": n}))));
    m.insert("holds".into(), json!(s.holds));
    m.insert("last_hold".into(), json!(s.last_hold.map(|h| json!({"cause": h.cause.as_str(), "time": h.time}))));
    m.insert(
        "watchdog".into(),
        json!({
            "timeout": watchdog,
            "armed_clients": armed,
            "longest_silence": if armed > 0 { Some(silent) } else { None },
        }),
    );
    m.insert("applied".into(), json!(s.applied));
    m
}

fn effector_json(s: &Snapshot, e: usize) -> Value {
    json!({
        "position": v3(&s.position[e]),
        "orientation": quat(&s.rotation[e]),
        "target": s.target[e].as_ref().map(v3),
        "orientation_target": s.orientation[e].as_ref().map(quat),
        "locked": s.locked[e],
    })
}

/// The reply to `status`, joints and effectors by name.
pub(crate) fn status_json(
    s: &Snapshot,
    model: &Model,
    effectors: &[String],
    stances: &[String],
    watchdog: f64,
) -> Value {
    let mut m = common(s, model, stances, watchdog);
    let by_name = |v: &[f64]| -> Map<String, Value> {
        model.joint_name.iter().zip(v).map(|(n, &q)| (n.clone(), json!(q))).collect()
    };
    m.insert("joints".into(), Value::Object(by_name(&s.q)));
    m.insert("posture".into(), Value::Object(by_name(&s.posture)));
    let eff: Map<String, Value> =
        effectors.iter().enumerate().map(|(e, name)| (name.clone(), effector_json(s, e))).collect();
    m.insert("effectors".into(), Value::Object(eff));
    Value::Object(m)
}

/// One message of the state stream: arrays in the model's order, every body's pose as
/// `[x, y, z, qw, qx, qy, qz]`.
pub(crate) fn state_json(
    s: &Snapshot,
    model: &Model,
    effectors: &[String],
    stances: &[String],
    watchdog: f64,
) -> Value {
    let mut m = Map::new();
    m.insert("event".into(), json!("state"));
    m.extend(common(s, model, stances, watchdog));
    m.insert("q".into(), json!(s.q.iter().map(|&x| r6(x)).collect::<Vec<_>>()));
    m.insert("posture".into(), json!(s.posture.iter().map(|&x| r6(x)).collect::<Vec<_>>()));
    let bodies: Vec<[f64; 7]> = s
        .body_position
        .iter()
        .zip(&s.body_rotation)
        .map(|(p, r)| {
            let q = quat(r);
            [r6(p.x), r6(p.y), r6(p.z), r6(q[0]), r6(q[1]), r6(q[2]), r6(q[3])]
        })
        .collect();
    m.insert("bodies".into(), json!(bodies));
    let eff: Map<String, Value> =
        effectors.iter().enumerate().map(|(e, name)| (name.clone(), effector_json(s, e))).collect();
    m.insert("effectors".into(), Value::Object(eff));
    Value::Object(m)
}
