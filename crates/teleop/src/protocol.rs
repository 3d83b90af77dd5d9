//! The pose server's protocol: one JSON object per line (plain TCP) or per text message
//! (WebSocket), one reply per request.
//!
//! Every request is an object with an `op` and, optionally, an `id` (any JSON value) that the
//! reply echoes. Units: m, rad, s; positions and rotations in the world frame of the
//! controller (the support foot, or an arm's base, where the robot started).
//!
//! | request | effect |
//! |---|---|
//! | `{"op":"auth","token":T}` | required first when the server was started with a token |
//! | `{"op":"ping"}` | nothing; keeps the watchdog fed |
//! | `{"op":"status"}` | mode and hold reason, margin, CoM, stance, support polygon, guard, joints, posture, effectors (position, rotation, targets, lock), sequence, watchdog, latency |
//! | `{"op":"model"}` | the robot as the page draws it: bodies (parent, mass, CoM), joints (body, axis, anchor, limits), soles (body, vertices), effectors (body, point), stances, limits of requests |
//! | `{"op":"subscribe","rate":R}` / `{"op":"unsubscribe"}` | unsolicited `{"event":"state",…}` lines at R Hz (1–60, 30 by default): the status as arrays in the model's order plus every body's pose; a subscription does not feed the watchdog |
//! | `{"op":"set","effector":E,"position":[x,y,z],"orientation":[w,x,y,z]}` | target of E (either or both); the orientation is a unit quaternion world_from_body of E's body |
//! | `{"op":"nudge","effector":E,"translate":[dx,dy,dz],"rotate":[rx,ry,rz]}` | moves E's target (or its measured pose) by a translation and a rotation vector, world frame |
//! | `{"op":"release","effector":E}` | E has no target any more |
//! | `{"op":"lock","effector":E,"orientation":false}` / `{"op":"unlock","effector":E}` | E keeps its position (and, with `"orientation":true`, its orientation) at a priority level above the reach and the centre of mass while the others move / is free again |
//! | `{"op":"posture","joints":{J:delta,…}}` | moves the null-space posture reference of joints J by delta rad |
//! | `{"op":"posture","pose":P,"fraction":f}` | moves the posture reference a fraction f ∈ (0, 1] (default 1) of the way to pose P of the pose set |
//! | `{"op":"guard","mode":"auto"\|"on"\|"off"}` | the balance guard decides by the margin / is forced on / off |
//! | `{"op":"save","name":P}` | once the commands sent before it are applied and the robot has settled (at most 3 s), the measured posture becomes pose P, merged into the pose file as it is on disk now (poses and comments added by hand kept; angles rounded to 1e-4 rad); the reply says whether it settled |
//! | `{"op":"reload"}` | reads the pose file again (validated against the robot) |
//! | `{"op":"play","sequence":S}` / `{"op":"stop"}` | plays sequence S of the pose set / stops where it is |
//!
//! Replies: `{"id":…,"ok":true,…}` or `{"id":…,"ok":false,"error":CODE,"message":TEXT}` with
//! CODE one of [`ErrorCode`]. A request with an error changes nothing. Limits (largest
//! nudge, farthest target) are the server's [`Limits`](crate::server::Limits).
//!
//! Watchdog, per client: once a client has moved anything, some request of *that* client (a
//! `ping` will do) must arrive at least every `watchdog` seconds (0.5 s by default; another
//! client's requests do not count); otherwise, or when that client disconnects, the robot
//! holds its pose: every effector target becomes the measured pose, the posture reference the
//! measured posture, and a playing sequence stops. The client held by its silence and every
//! subscriber get an unsolicited `{"event":"hold","cause":"silence"|"disconnect","yours":…,
//! "time":…,"message":…}` line, and every client's next reply carries the same object as
//! `"hold"` (once per hold).
//!
//! Limits of the transport: a request (a line, a WebSocket message or frame) is at most
//! [`MAX_REQUEST`] bytes, refused before it is buffered; with a token, a connection reads at
//! most [`PRE_AUTH_BYTES`] before a successful `auth` and is closed when it has not
//! authenticated within the server's `auth_timeout`; a wrong token is answered after a delay
//! that grows with each failure, the connection is closed after [`MAX_AUTH_FAILURES`], and an
//! address with [`MAX_ADDRESS_FAILURES`] failures within a minute is refused for that minute.
//! Browsers' WebSocket connections are accepted from the server's own page only (the
//! `Origin` must name the host the page was served from).

use std::collections::BTreeMap;

use serde::Deserialize;
use serde_json::{json, Value};

/// Why a request was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorCode {
    /// Not JSON, not an object, unknown `op`, unknown or missing field, wrong type.
    BadRequest,
    /// `auth` is needed first, or the token is wrong.
    Unauthorised,
    /// No effector of that name.
    UnknownEffector,
    /// No joint of that name.
    UnknownJoint,
    /// No pose of that name in the pose set.
    UnknownPose,
    /// No sequence of that name in the pose set.
    UnknownSequence,
    /// A number is NaN/infinite, outside a joint's limits, too large a nudge or too far a target.
    OutOfRange,
    /// The effector is locked: unlock it first.
    Locked,
    /// The pose file could not be read or written.
    PoseFile,
    /// The control loop did not take the command in time (it is stopping or stalled).
    Timeout,
}

impl ErrorCode {
    /// The code as it appears in replies.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::BadRequest => "bad_request",
            ErrorCode::Unauthorised => "unauthorised",
            ErrorCode::UnknownEffector => "unknown_effector",
            ErrorCode::UnknownJoint => "unknown_joint",
            ErrorCode::UnknownPose => "unknown_pose",
            ErrorCode::UnknownSequence => "unknown_sequence",
            ErrorCode::OutOfRange => "out_of_range",
            ErrorCode::Locked => "locked",
            ErrorCode::PoseFile => "pose_file",
            ErrorCode::Timeout => "timeout",
        }
    }
}

/// A refused request: code and message.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    /// What kind of refusal.
    pub code: ErrorCode,
    /// What was wrong, naming the field.
    pub message: String,
}

impl Refusal {
    /// A refusal.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self { code, message: message.into() }
    }
}

/// The balance guard setting of a `guard` request.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GuardMode {
    /// The margin decides.
    Auto,
    /// Forced on.
    On,
    /// Forced off.
    Off,
}

/// A request, as parsed (not yet validated against the robot).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// Authenticate.
    Auth {
        /// The server's token.
        token: String,
    },
    /// Nothing but a sign of life.
    Ping {},
    /// The state of the robot and the server.
    Status {},
    /// The robot's model, as the page draws it.
    Model {},
    /// Stream the state at `rate` Hz.
    Subscribe {
        /// Messages per second, 1–60 (30 by default).
        #[serde(default)]
        rate: Option<f64>,
    },
    /// Stop the state stream.
    Unsubscribe {},
    /// Set an effector target.
    Set {
        /// Effector name.
        effector: String,
        /// Position, world frame, m.
        #[serde(default)]
        position: Option<[f64; 3]>,
        /// Orientation of the effector's body, unit quaternion `[w, x, y, z]`, world frame.
        #[serde(default)]
        orientation: Option<[f64; 4]>,
    },
    /// Move an effector target by a small amount.
    Nudge {
        /// Effector name.
        effector: String,
        /// Translation, world frame, m.
        #[serde(default)]
        translate: Option<[f64; 3]>,
        /// Rotation vector (axis × angle), world frame, rad.
        #[serde(default)]
        rotate: Option<[f64; 3]>,
    },
    /// Clear an effector's targets.
    Release {
        /// Effector name.
        effector: String,
    },
    /// Lock an effector at its measured position (and orientation, when asked).
    Lock {
        /// Effector name.
        effector: String,
        /// Lock the orientation of its body too (false by default: a 3-joint arm cannot hold
        /// both).
        #[serde(default)]
        orientation: Option<bool>,
    },
    /// Unlock an effector (and clear its targets).
    Unlock {
        /// Effector name.
        effector: String,
    },
    /// Move the posture reference of the null-space attraction.
    Posture {
        /// Per-joint offsets, rad.
        #[serde(default)]
        joints: Option<BTreeMap<String, f64>>,
        /// A pose of the pose set to move towards.
        #[serde(default)]
        pose: Option<String>,
        /// How far towards `pose`, in (0, 1]; 1 by default.
        #[serde(default)]
        fraction: Option<f64>,
    },
    /// Switch the balance guard.
    Guard {
        /// auto, on or off.
        mode: GuardMode,
    },
    /// Save the measured posture as a pose of the pose set.
    Save {
        /// Pose name.
        name: String,
    },
    /// Read the pose file again.
    Reload {},
    /// Play a sequence of the pose set.
    Play {
        /// Sequence name.
        sequence: String,
    },
    /// Stop a playing sequence.
    Stop {},
}

/// Largest request accepted, in bytes.
pub const MAX_REQUEST: usize = 16 * 1024;

/// Bytes a connection may send before it has authenticated (servers with a token).
pub const PRE_AUTH_BYTES: usize = 4096;

/// Failed `auth` requests after which a connection is closed.
pub const MAX_AUTH_FAILURES: u32 = 3;

/// Failed `auth` requests from one address within a minute after which that address is
/// refused for the rest of the minute.
pub const MAX_ADDRESS_FAILURES: usize = 10;

/// Parses one request: its `id` (when the text is an object that has one) and the request
/// or why it is malformed.
pub fn parse(text: &str) -> (Value, Result<Request, Refusal>) {
    if text.len() > MAX_REQUEST {
        return (
            Value::Null,
            Err(Refusal::new(ErrorCode::BadRequest, format!("request longer than {MAX_REQUEST} bytes"))),
        );
    }
    let value: Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return (Value::Null, Err(Refusal::new(ErrorCode::BadRequest, format!("not JSON: {e}")))),
    };
    let Value::Object(mut object) = value else {
        return (Value::Null, Err(Refusal::new(ErrorCode::BadRequest, "expected a JSON object")));
    };
    let id = object.remove("id").unwrap_or(Value::Null);
    let request = serde_json::from_value::<Request>(Value::Object(object))
        .map_err(|e| Refusal::new(ErrorCode::BadRequest, e.to_string()));
    (id, request)
}

/// The reply to a successful request, with `extra` fields (an object) merged in.
pub fn ok_reply(id: &Value, extra: Value) -> String {
    let mut reply = json!({"id": id, "ok": true});
    if let (Value::Object(r), Value::Object(e)) = (&mut reply, extra) {
        r.extend(e);
    }
    reply.to_string()
}

/// The reply to a refused request.
pub fn error_reply(id: &Value, refusal: &Refusal) -> String {
    json!({"id": id, "ok": false, "error": refusal.code.as_str(), "message": refusal.message}).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_parse_with_their_id() {
        let (id, r) = parse(r#"{"id": 7, "op": "set", "effector": "l_hand", "position": [0.1, 0.2, 0.3]}"#);
        assert_eq!(id, json!(7));
        assert_eq!(
            r.unwrap(),
            Request::Set { effector: "l_hand".into(), position: Some([0.1, 0.2, 0.3]), orientation: None }
        );
        let (_, r) = parse(r#"{"op": "guard", "mode": "off"}"#);
        assert_eq!(r.unwrap(), Request::Guard { mode: GuardMode::Off });
        let (id, r) = parse(r#"{"op": "ping", "id": "a"}"#);
        assert_eq!((id, r.unwrap()), (json!("a"), Request::Ping {}));
    }

    #[test]
    fn malformed_requests_are_bad_requests() {
        for text in [
            "",
            "nonsense",
            "[1, 2]",
            r#"{"op": "fly"}"#,
            r#"{"effector": "l_hand"}"#,
            r#"{"op": "set", "effector": "l_hand", "position": [0.1, 0.2]}"#,
            r#"{"op": "set", "effector": "l_hand", "position": [0.1, 0.2, "x"]}"#,
            r#"{"op": "set", "effector": "l_hand", "speed": 3}"#,
            r#"{"op": "guard", "mode": "maybe"}"#,
            r#"{"op": "ping", "extra": 1}"#,
            r#"{"op": "set", "effector": "l_hand", "position": [1e999, 0, 0]}"#,
        ] {
            let (_, r) = parse(text);
            assert_eq!(r.unwrap_err().code, ErrorCode::BadRequest, "{text}");
        }
        let long = format!(r#"{{"op": "ping", "id": "{}"}}"#, "x".repeat(MAX_REQUEST));
        assert_eq!(parse(&long).1.unwrap_err().code, ErrorCode::BadRequest);
    }

    #[test]
    fn replies_echo_the_id() {
        let ok: Value = serde_json::from_str(&ok_reply(&json!(3), json!({"mode": "running"}))).unwrap();
        assert_eq!(ok, json!({"id": 3, "ok": true, "mode": "running"}));
        let err: Value =
            serde_json::from_str(&error_reply(&json!("x"), &Refusal::new(ErrorCode::Locked, "l_hand is locked")))
                .unwrap();
        assert_eq!(err, json!({"id": "x", "ok": false, "error": "locked", "message": "l_hand is locked"}));
    }
}
