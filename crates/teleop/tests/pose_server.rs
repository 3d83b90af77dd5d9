//! The pose server driven through real WebSocket and TCP clients, on the OP3-class humanoid
//! of `configs/op3.yaml` in the real-time loop: once on the simulated backend, once on the
//! Dynamixel emulator on two pseudo-terminals (the hardware code path: Protocol 2.0 sync
//! read/write). Each run: lock one hand and nudge the other (the locked hand stays within
//! 0.1 mm while the other reaches its target), 1 000 malformed messages (each refused, nothing
//! changed), save poses, add a sequence to the file, reload and play it, and the watchdog hold
//! of a silent client and of a client that disconnects.

mod rig;

use std::time::{Duration, Instant};

use aplomb_control::ControlParams;
use aplomb_description::poses::{PoseSet, SequenceStep};
use aplomb_teleop::client::Client;
use aplomb_teleop::server::{PoseServer, ServerOptions};
use rig::{op3, Backend, Rig};
use serde_json::{json, Value};

fn ok(client: &mut Client, request: Value) -> Value {
    let reply = client.request(&request).unwrap();
    assert_eq!(reply["ok"], json!(true), "{request} → {reply}");
    reply
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not a vector: {v}"));
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Pings (to feed the watchdog) and polls the status until `done` or `timeout` s.
fn poll_until(client: &mut Client, timeout: f64, mut done: impl FnMut(&Value) -> bool) -> Value {
    let started = Instant::now();
    loop {
        let status = ok(client, json!({"op": "status"}));
        if done(&status) || started.elapsed().as_secs_f64() > timeout {
            return status;
        }
        std::thread::sleep(Duration::from_millis(40));
    }
}

/// The persistent state a malformed request must not change.
fn persistent(status: &Value) -> Value {
    let mut effectors = serde_json::Map::new();
    for (name, e) in status["effectors"].as_object().unwrap() {
        effectors.insert(
            name.clone(),
            json!({"target": e["target"], "orientation_target": e["orientation_target"], "locked": e["locked"]}),
        );
    }
    json!({"effectors": effectors, "posture": status["posture"], "playing": status["playing"],
           "holds": status["holds"], "poses": status["poses"], "sequences": status["sequences"]})
}

/// 1 000 malformed, unknown or out-of-range requests, deterministic.
fn malformed(k: usize) -> String {
    let mut x = (k as u64).wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let garbage: String = (0..(next() % 40)).map(|_| (b' ' + (next() % 94) as u8) as char).collect();
    match k % 20 {
        0 => garbage,
        1 => format!("{{\"op\": \"set\", \"effector\": \"l_hand\", \"position\": [0.1, {garbage}"),
        2 => json!({"op": "set", "effector": "l_hand", "position": [1e300, 0, 0]}).to_string(),
        3 => r#"{"op": "set", "effector": "l_hand", "position": [1e999, 0, 0]}"#.to_string(),
        4 => json!({"op": "set", "effector": format!("hand{}", next() % 100), "position": [0, 0, 0]}).to_string(),
        5 => json!({"op": "nudge", "effector": "l_hand", "translate": [0.2, 0, 0]}).to_string(),
        6 => json!({"op": "nudge", "effector": "l_hand", "rotate": [0, 2.0, 0]}).to_string(),
        7 => json!({"op": "set", "effector": "l_hand", "orientation": [2.0, 0, 0, 0]}).to_string(),
        8 => json!({"op": "posture", "joints": {"l_knee_x": 0.1}}).to_string(),
        9 => json!({"op": "posture", "joints": {"l_el": 5.0}}).to_string(),
        10 => json!({"op": "posture", "pose": "nowhere"}).to_string(),
        11 => json!({"op": "posture", "pose": "a", "fraction": 1.5}).to_string(),
        12 => json!({"op": "play", "sequence": format!("seq{}", next() % 10)}).to_string(),
        13 => json!({"op": "save", "name": "../../etc/passwd"}).to_string(),
        14 => json!({"op": "guard", "mode": "sometimes"}).to_string(),
        15 => json!({"op": "teleport", "effector": "l_hand"}).to_string(),
        16 => json!({"op": "set", "effector": "l_hand"}).to_string(),
        17 => json!({"op": "nudge", "effector": "l_hand", "translate": [0.01, 0.0], "extra": true}).to_string(),
        18 => json!([{"op": "ping"}]).to_string(),
        _ => json!({"op": "set", "effector": "r_hand", "position": [0.0, 0.0, 0.0]}).to_string(), // r_hand is locked
    }
}

fn drive(backend: Backend, tag: &str, check_lock: bool) {
    let rig = Rig::start(backend, tag, 0.5);
    let mut ws = Client::connect(&rig.url("ws")).unwrap();
    let mut tcp = Client::connect(&rig.url("tcp")).unwrap();
    let status = poll_until(&mut ws, 20.0, |s| s["mode"] == "running");
    assert_eq!(status["mode"], "running", "{status}");

    // lock the right hand, nudge the left one
    ok(&mut ws, json!({"op": "lock", "effector": "r_hand", "id": 1}));
    let status = ok(&mut ws, json!({"op": "status"}));
    let lock_time = status["time"].as_f64().unwrap();
    let locked_at = vec3(&status["effectors"]["r_hand"]["target"]);
    assert_eq!(status["effectors"]["r_hand"]["locked"], json!(true));
    let left0 = vec3(&status["effectors"]["l_hand"]["position"]);
    // the watchdog is per client: the client that moves is the one that polls (and so pings)
    let reply = ok(&mut ws, json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, -0.01, 0.03]}));
    assert!(reply["latency"].as_f64().unwrap() > 0.0);
    let reply = ok(&mut tcp, json!({"op": "guard", "mode": "auto"}));
    assert!(reply["latency"].as_f64().unwrap() > 0.0);
    let goal = [left0[0], left0[1] - 0.01, left0[2] + 0.03];
    let mut worst_locked: f64 = 0.0;
    let status = poll_until(&mut ws, 8.0, |s| {
        let right = vec3(&s["effectors"]["r_hand"]["position"]);
        worst_locked = worst_locked.max(dist(right, locked_at));
        dist(vec3(&s["effectors"]["l_hand"]["position"]), goal) < 1e-3
    });
    let reached = dist(vec3(&status["effectors"]["l_hand"]["position"]), goal);
    let reach_time = status["time"].as_f64().unwrap();
    println!(
        "[{tag}] left hand {:.3} mm from its target; locked right hand moved at most {:.4} mm",
        reached * 1e3,
        worst_locked * 1e3
    );

    // malformed messages: each refused, nothing changed
    // let the pings of the polling above reach the loop, then take the reference state
    ok(&mut ws, json!({"op": "ping"}));
    let before = ok(&mut ws, json!({"op": "status"}));
    for k in 0..1000 {
        let client = if k % 2 == 0 { &mut ws } else { &mut tcp };
        let text = malformed(k);
        let reply: Value = serde_json::from_str(&client.send_text(&text).unwrap()).unwrap();
        assert_eq!(reply["ok"], json!(false), "{text} → {reply}");
        assert!(reply["error"].is_string() && reply["message"].is_string(), "{reply}");
        if k % 100 == 0 {
            ok(&mut ws, json!({"op": "ping"})); // feed the watchdog
        }
    }
    let after = ok(&mut ws, json!({"op": "status"}));
    assert_eq!(persistent(&before), persistent(&after));
    // status and ping are the only commands that reached the loop: 1 status ping + 10 pings
    assert_eq!(after["applied"].as_u64().unwrap(), before["applied"].as_u64().unwrap() + 11, "{after}");

    // save two poses, add a sequence to the file by hand, reload, play it
    ok(&mut ws, json!({"op": "unlock", "effector": "r_hand"}));
    ok(&mut ws, json!({"op": "release", "effector": "l_hand"}));
    ok(&mut ws, json!({"op": "save", "name": "start"}));
    let reply = ok(&mut ws, json!({"op": "posture", "joints": {"l_sho_pitch": 0.25, "r_sho_pitch": -0.25}}));
    assert!(reply["ok"].as_bool().unwrap());
    let status = poll_until(&mut ws, 8.0, |s| {
        let at = s["joints"]["l_sho_pitch"].as_f64().unwrap();
        let want = s["posture"]["l_sho_pitch"].as_f64().unwrap();
        (at - want).abs() < 0.01
    });
    let moved = status["joints"]["l_sho_pitch"].as_f64().unwrap();
    ok(&mut ws, json!({"op": "save", "name": "arms"}));
    let file = rig.dir.join("poses.yaml");
    let mut pose_set = PoseSet::load(&file).unwrap();
    assert_eq!(pose_set.poses.len(), 2);
    // the posture reference started at rest (0): the arm followed it to 0.25 rad
    let arms = pose_set.poses["arms"]["l_sho_pitch"];
    assert!((arms - 0.25).abs() < 0.03, "arms pose l_sho_pitch {arms}");
    pose_set.sequences.insert(
        "swing".into(),
        vec![
            SequenceStep { pose: "start".into(), duration: 0.8 },
            SequenceStep { pose: "arms".into(), duration: 0.8 },
            SequenceStep { pose: "start".into(), duration: 0.8 },
        ],
    );
    pose_set.save(&file).unwrap();
    let reply = ok(&mut ws, json!({"op": "reload"}));
    assert_eq!(reply["sequences"], json!(["swing"]));
    ok(&mut ws, json!({"op": "play", "sequence": "swing"}));
    let mut seen_arms = false;
    let start_angle = pose_set.poses["start"]["l_sho_pitch"];
    let status = poll_until(&mut ws, 10.0, |s| {
        let at = s["joints"]["l_sho_pitch"].as_f64().unwrap();
        seen_arms |= (at - moved).abs() < 0.03;
        s["playing"].is_null() && (at - start_angle).abs() < 0.01
    });
    assert!(seen_arms, "the sequence went through `arms`");
    let end = status["joints"]["l_sho_pitch"].as_f64().unwrap();
    assert!(status["playing"].is_null() && (end - start_angle).abs() < 0.01, "{status}");

    // the watchdog: a silent client leaves the robot holding its pose
    let holds = status["holds"].as_u64().unwrap();
    let status = ok(&mut ws, json!({"op": "status"}));
    let left0 = vec3(&status["effectors"]["l_hand"]["position"]);
    ok(&mut ws, json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, -0.01, 0.02]}));
    std::thread::sleep(Duration::from_millis(900));
    let held = ok(&mut ws, json!({"op": "status"}));
    assert_eq!(held["holds"].as_u64().unwrap(), holds + 1, "{held}");
    let target = vec3(&held["effectors"]["l_hand"]["target"]);
    assert!(
        dist(target, [left0[0], left0[1] - 0.01, left0[2] + 0.02]) > 1e-4,
        "the target was replaced by where the hand was"
    );
    std::thread::sleep(Duration::from_millis(300));
    let later = ok(&mut ws, json!({"op": "status"}));
    let drift = dist(vec3(&later["effectors"]["l_hand"]["position"]), target);
    println!("[{tag}] after the hold the hand is {:.3} mm from the held target", drift * 1e3);
    assert!(drift < 2e-3, "holding: {:.2} mm from the held target", drift * 1e3);

    // a client that disconnects after moving: held as well
    let mut gone = Client::connect(&rig.url("ws")).unwrap();
    ok(&mut gone, json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, 0.02, 0.0]}));
    drop(gone);
    let status = poll_until(&mut ws, 3.0, |s| s["holds"].as_u64().unwrap() >= holds + 2);
    assert_eq!(status["holds"].as_u64().unwrap(), holds + 2);

    let latency = &status["latency"];
    println!(
        "[{tag}] received → servo write over {} commands: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        rig.server.latencies().len(),
        latency["p50"].as_f64().unwrap() * 1e6,
        latency["p99"].as_f64().unwrap() * 1e6,
        latency["max"].as_f64().unwrap() * 1e6
    );
    drop((ws, tcp));
    let mut rig = rig;
    let stats = rig.finish();
    println!("[{tag}] {stats}");
    assert_eq!(stats.records_dropped, 0);
    // the locked hand, from the telemetry, relative to the right foot (the stance root, fixed
    // in the world), in the posture the solver holds; the command adds the sag compensation
    // (gravity at the measured posture over the servo stiffness), the measured posture the
    // 12-bit encoder steps (about 0.4 mm at the hand per count)
    let [solved, commanded, measured] = hand_motion(&rig.dir.join("telemetry.jsonl"), lock_time, reach_time);
    println!(
        "[{tag}] locked hand from {lock_time:.2} s to {reach_time:.2} s moved at most: solved posture {:.4} mm, \
         commanded {:.4} mm, measured {:.4} mm",
        solved * 1e3,
        commanded * 1e3,
        measured * 1e3
    );
    // checked last so that a failure here still runs (and reports) every other phase
    assert!(solved < 1e-4, "the solver moved the locked hand {:.4} mm", solved * 1e3);
    if check_lock {
        assert!(reached < 1e-3, "the nudged hand reached its target: {:.2} mm off", reached * 1e3);
        // as measured, through 12-bit encoders (≈ 0.4 mm per count at the hand) and the sag
        // compensation computed from those readings: the 0.1 mm of the solved posture is below
        // what the servos can report, so the measured bound is a few counts
        assert!(worst_locked < 1.5e-3, "the locked hand moved {:.4} mm as measured", worst_locked * 1e3);
    }
    rig.clean();
}

/// Largest motion of the right hand, relative to the right foot, over the telemetry records
/// from `from` s to `to` s: in the solved, the commanded and the measured posture, m.
fn hand_motion(telemetry: &std::path::Path, from: f64, to: f64) -> [f64; 3] {
    use aplomb_model::{forward_kinematics, Data};
    let (robot, _) = op3();
    let model = robot.compile().unwrap();
    let mut data = Data::new(&model);
    let (hand, foot) = (model.body("r_el_link").unwrap(), model.body("r_ank_roll_link").unwrap());
    let point = nalgebra::Vector3::new(-0.019, -0.12, 0.0);
    let mut in_foot = |q: &serde_json::Map<String, Value>| {
        let q: Vec<f64> = model.joint_name.iter().map(|n| q[n].as_f64().unwrap()).collect();
        forward_kinematics(&model, &mut data, &q);
        let p = data.point_in_world(hand, &point);
        data.body_rotation[foot].transpose() * (p - data.body_position[foot])
    };
    let text = std::fs::read_to_string(telemetry).unwrap();
    let (mut first, mut worst) = (None, [0.0f64; 3]);
    for line in text.lines() {
        let record: Value = serde_json::from_str(line).unwrap();
        let t = record["time"].as_f64().unwrap();
        // the lock takes effect in the tick after the status that reported it
        if t < from + 0.05 || t > to {
            continue;
        }
        let now = ["q_solution", "q_command", "q_measured"].map(|key| in_foot(record[key].as_object().unwrap()));
        let start = *first.get_or_insert(now);
        for k in 0..3 {
            worst[k] = worst[k].max((now[k] - start[k]).norm());
        }
    }
    assert!(first.is_some(), "no telemetry between {from} s and {to} s");
    worst
}

#[test]
fn pose_server_on_the_simulated_backend() {
    drive(Backend::Sim, "sim", true);
}

#[test]
fn pose_server_on_the_dynamixel_emulator() {
    drive(Backend::Dynamixel, "dxl", true);
}

#[test]
fn binding_beyond_loopback_needs_a_token() {
    let (robot, _) = op3();
    let model = robot.compile().unwrap();
    let (spec, _) = aplomb_runtime::assemble(&robot, &model, ControlParams::default()).unwrap();
    let options = ServerOptions { bind: "0.0.0.0:0".parse().unwrap(), ..ServerOptions::default() };
    let err = PoseServer::start(&model, &spec, options).unwrap_err();
    assert!(err.to_string().contains("needs a token"), "{err}");
}

#[test]
fn a_token_must_come_first() {
    let (robot, _) = op3();
    let model = robot.compile().unwrap();
    let (spec, _) = aplomb_runtime::assemble(&robot, &model, ControlParams::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-teleop-token-{}", std::process::id()));
    let options = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        token: Some("s3cret".into()),
        pose_file: dir.join("poses.yaml"),
        ..ServerOptions::default()
    };
    let (server, _hook) = PoseServer::start(&model, &spec, options).unwrap();
    let mut client = Client::connect(&format!("ws://{}", server.local_addr())).unwrap();
    let reply = client.request(&json!({"op": "status"})).unwrap();
    assert_eq!(reply["error"], "unauthorised");
    let reply = client.request(&json!({"op": "auth", "token": "guess"})).unwrap();
    assert_eq!(reply["error"], "unauthorised");
    let reply = client.request(&json!({"op": "auth", "token": "s3cret", "id": 4})).unwrap();
    assert_eq!(reply, json!({"id": 4, "ok": true}));
    // no loop runs behind this server: status answers from the (empty) snapshot
    let reply = client.request(&json!({"op": "status"})).unwrap();
    assert_eq!(reply["ok"], json!(true), "{reply}");
    assert_eq!(reply["mode"], "waiting");
}
