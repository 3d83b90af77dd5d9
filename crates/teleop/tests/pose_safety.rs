//! The pose server's safety against its clients, and what it tells them: the watchdog per
//! client, options refused, sizes capped before buffering, the authentication deadline and
//! the failed-token limits, the page on the same port, `status` and the state stream, and
//! `save` (after the pending commands, merged into the file as it is on disk).

mod rig;

use std::io::{Read as _, Write as _};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use aplomb_control::ControlParams;
use aplomb_description::poses::PoseSet;
use aplomb_teleop::client::Client;
use aplomb_teleop::server::{PoseServer, ServerOptions};
use rig::{op3, Backend, Rig};
use serde_json::{json, Value};

fn ok(client: &mut Client, request: Value) -> Value {
    let reply = client.request(&request).unwrap();
    assert_eq!(reply["ok"], json!(true), "{request} → {reply}");
    reply
}

fn wait_running(client: &mut Client) -> Value {
    let started = Instant::now();
    loop {
        let status = ok(client, json!({"op": "status"}));
        if status["mode"] == "running" || started.elapsed() > Duration::from_secs(20) {
            assert_eq!(status["mode"], "running", "{status}");
            return status;
        }
        std::thread::sleep(Duration::from_millis(40));
    }
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not a vector: {v}"));
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

/// A server without a loop behind it (the network side alone).
fn bare(token: Option<&str>, auth_timeout: f64, tag: &str) -> (PoseServer, aplomb_teleop::server::PoseHook) {
    let (robot, _) = op3();
    let model = robot.compile().unwrap();
    let (spec, _) = aplomb_runtime::assemble(&robot, &model, ControlParams::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-teleop-{tag}-{}", std::process::id()));
    let options = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        token: token.map(String::from),
        pose_file: dir.join("poses.yaml"),
        auth_timeout,
        ..ServerOptions::default()
    };
    PoseServer::start(&model, &spec, options).unwrap()
}

#[test]
fn the_watchdog_is_per_client_and_tells_who_was_held() {
    let mut rig = Rig::start(Backend::Sim, "per-client", 0.3);
    let mut mover = Client::connect(&rig.url("ws")).unwrap();
    let mut other = Client::connect(&rig.url("tcp")).unwrap();
    wait_running(&mut mover);
    let before = ok(&mut other, json!({"op": "status"}));
    assert_eq!(before["holds"], json!(0), "{before}");
    ok(&mut mover, json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, 0.0, 0.01]}));
    // the other client keeps talking; the mover is silent: its command must not stay in force
    let started = Instant::now();
    let mut told = None;
    while started.elapsed() < Duration::from_millis(1200) {
        let reply = ok(&mut other, json!({"op": "ping"}));
        if reply.get("hold").is_some() {
            told = Some(reply["hold"].clone());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = ok(&mut other, json!({"op": "status"}));
    assert_eq!(status["holds"], json!(1), "another client's pings kept the silent client's command: {status}");
    assert_eq!(status["last_hold"]["cause"], "silence", "{status}");
    let told = told.expect("the other client's next reply says that the robot was held");
    assert_eq!((told["cause"].as_str(), told["yours"].as_bool()), (Some("silence"), Some(false)), "{told}");
    // the silent client itself got the unsolicited event
    let event = mover.wait_event("hold", Duration::from_secs(2)).unwrap();
    assert_eq!((event["cause"].as_str(), event["yours"].as_bool()), (Some("silence"), Some(true)), "{event}");
    assert!(event["message"].as_str().unwrap().contains("holds"), "{event}");
    // a client that keeps talking is not held
    ok(&mut other, json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, 0.0, 0.005]}));
    for _ in 0..16 {
        ok(&mut other, json!({"op": "ping"}));
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = ok(&mut other, json!({"op": "status"}));
    assert_eq!(status["holds"], json!(1), "{status}");
    drop((mover, other));
    rig.finish();
    rig.clean();
}

#[test]
fn bad_watchdog_and_limits_are_refused_when_built_from_code() {
    let (robot, _) = op3();
    let model = robot.compile().unwrap();
    let (spec, _) = aplomb_runtime::assemble(&robot, &model, ControlParams::default()).unwrap();
    for watchdog in [f64::NAN, -1.0, f64::INFINITY, 4000.0] {
        let options = ServerOptions { bind: "127.0.0.1:0".parse().unwrap(), watchdog, ..ServerOptions::default() };
        let err = PoseServer::start(&model, &spec, options).unwrap_err().to_string();
        assert!(err.contains("--watchdog"), "{watchdog}: {err}");
    }
    let mut options = ServerOptions { bind: "127.0.0.1:0".parse().unwrap(), ..ServerOptions::default() };
    options.limits.max_nudge = f64::NAN;
    let err = PoseServer::start(&model, &spec, options).unwrap_err().to_string();
    assert!(err.contains("max_nudge"), "{err}");
}

/// A WebSocket handshake on a raw stream; returns the stream after the 101.
fn raw_websocket(addr: std::net::SocketAddr) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    s.write_all(
        format!(
            "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        .as_bytes(),
    )
    .unwrap();
    let mut head = Vec::new();
    let mut byte = [0u8];
    while !head.ends_with(b"\r\n\r\n") {
        s.read_exact(&mut byte).unwrap();
        head.push(byte[0]);
    }
    assert!(head.starts_with(b"HTTP/1.1 101"), "{}", String::from_utf8_lossy(&head));
    s
}

/// A masked client frame (mask key 0) of `len` bytes of `x`.
fn frame(opcode: u8, fin: bool, len: usize) -> Vec<u8> {
    let mut f = vec![(fin as u8) << 7 | opcode];
    if len < 126 {
        f.push(0x80 | len as u8);
    } else if len < 65536 {
        f.push(0x80 | 126);
        f.extend_from_slice(&(len as u16).to_be_bytes());
    } else {
        f.push(0x80 | 127);
        f.extend_from_slice(&(len as u64).to_be_bytes());
    }
    f.extend_from_slice(&[0, 0, 0, 0]);
    f.resize(f.len() + len, b'x');
    f
}

/// Writes 64 fragments of 1 MiB (one 64 MiB message); returns the bytes the server took
/// before the connection failed.
fn flood(mut s: TcpStream) -> usize {
    s.set_write_timeout(Some(Duration::from_secs(3))).unwrap();
    let mut written = 0;
    for k in 0..64 {
        let f = frame(if k == 0 { 1 } else { 0 }, false, 1 << 20);
        match s.write_all(&f) {
            Ok(()) => written += f.len(),
            Err(_) => break,
        }
    }
    written
}

#[test]
fn websocket_messages_are_capped_before_buffering_and_before_auth() {
    // unauthenticated, with a token: a few KiB at most, then the connection goes
    let (server, _hook) = bare(Some("s3cret"), 5.0, "cap-token");
    let written = flood(raw_websocket(server.local_addr()));
    println!("unauthenticated: {:.1} MiB written before the server closed", written as f64 / (1 << 20) as f64);
    assert!(written < 16 << 20, "the server took {written} bytes of an unauthenticated 64 MiB message");
    // without a token: one frame over the protocol's limit closes the connection
    let (server, _hook) = bare(None, 5.0, "cap-open");
    let written = flood(raw_websocket(server.local_addr()));
    println!("authorised: {:.1} MiB written before the server closed", written as f64 / (1 << 20) as f64);
    assert!(written < 16 << 20, "the server took {written} bytes of a 64 MiB message");
    // and the server still answers
    let mut client = Client::connect(&format!("ws://{}", server.local_addr())).unwrap();
    assert_eq!(client.request(&json!({"op": "ping"})).unwrap()["ok"], json!(false)); // no loop: timeout
    assert_eq!(client.request(&json!({"op": "model"})).unwrap()["ok"], json!(true));
}

#[test]
fn a_connection_that_does_not_authenticate_in_time_is_closed() {
    let (server, _hook) = bare(Some("s3cret"), 0.3, "deadline");
    let started = Instant::now();
    let mut s = TcpStream::connect(server.local_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    assert!(text.contains("no `auth` in time"), "{text}");
    assert!(started.elapsed() < Duration::from_secs(4), "closed after {:?}", started.elapsed());
}

#[test]
fn failed_auth_is_slowed_closed_and_limited_per_address() {
    let (server, _hook) = bare(Some("s3cret"), 30.0, "auth-limit");
    let url = format!("tcp://{}", server.local_addr());
    let mut failures = 0;
    for _connection in 0..4 {
        let mut client = Client::connect(&url).unwrap();
        // at most three wrong tokens per connection, then it is closed
        let mut closed = false;
        for k in 0..5 {
            match client.request(&json!({"op": "auth", "token": format!("guess{k}")})) {
                Ok(reply) => {
                    assert_eq!(reply["error"], "unauthorised", "{reply}");
                    failures += 1;
                    if reply["message"].as_str().unwrap().contains("closed") {
                        assert_eq!(k, 2, "closed after the third failure");
                    }
                }
                Err(_) => {
                    closed = true;
                    break;
                }
            }
        }
        assert!(closed, "the connection stays open after 5 wrong tokens");
    }
    assert!(failures >= 10, "{failures}");
    // ten failures within a minute from this address: even the right token is refused now
    let mut client = Client::connect(&url).unwrap();
    let reply = client.request(&json!({"op": "auth", "token": "s3cret"})).unwrap();
    assert_eq!(reply["error"], "unauthorised", "{reply}");
    assert!(reply["message"].as_str().unwrap().contains("refused for a minute"), "{reply}");
}

fn http_get(addr: std::net::SocketAddr, path: &str, origin: Option<&str>, upgrade: bool) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut head = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n");
    if let Some(o) = origin {
        head += &format!("Origin: {o}\r\n");
    }
    if upgrade {
        head += "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n";
    }
    s.write_all((head + "\r\n").as_bytes()).unwrap();
    let mut text = Vec::new();
    let mut buf = [0u8; 4096];
    // read what comes until the server closes or stops (a WebSocket stays open)
    while let Ok(n) = s.read(&mut buf) {
        if n == 0 {
            break;
        }
        text.extend_from_slice(&buf[..n]);
        if upgrade && text.windows(4).any(|w| w == b"\r\n\r\n") {
            break;
        }
    }
    String::from_utf8_lossy(&text).into_owned()
}

#[test]
fn the_page_is_served_on_the_same_port_and_browsers_must_come_from_it() {
    let (server, _hook) = bare(None, 5.0, "page");
    let addr = server.local_addr();
    let page = http_get(addr, "/", None, false);
    assert!(page.starts_with("HTTP/1.1 200 OK") && page.contains("text/html") && page.contains("app.js"), "{page}");
    let script = http_get(addr, "/app.js", None, false);
    assert!(script.contains("text/javascript") && script.contains("requestAnimationFrame"));
    assert!(http_get(addr, "/style.css", None, false).contains("text/css"));
    assert!(http_get(addr, "/../Cargo.toml", None, false).starts_with("HTTP/1.1 404"));
    // a WebSocket from the page's own origin is accepted, from another site refused
    assert!(http_get(addr, "/", Some(&format!("http://{addr}")), true).starts_with("HTTP/1.1 101"));
    assert!(http_get(addr, "/", Some("http://evil.example"), true).starts_with("HTTP/1.1 403"));
    // JSON lines over plain TCP still work on the port
    let mut tcp = Client::connect(&format!("tcp://{addr}")).unwrap();
    assert_eq!(tcp.request(&json!({"op": "model"})).unwrap()["robot"], "op3");
}

#[test]
fn status_the_model_and_the_state_stream_say_what_matters() {
    let mut rig = Rig::start(Backend::Sim, "stream", 0.0);
    let mut client = Client::connect(&rig.url("ws")).unwrap();
    let status = wait_running(&mut client);
    for key in ["margin", "com", "stance", "support", "mode", "reason", "guard_mode", "watchdog", "last_hold"] {
        assert!(status.get(key).is_some(), "status has no `{key}`: {status}");
    }
    assert!(status["margin"].as_f64().unwrap() > 0.0, "{status}");
    assert_eq!(status["stance"], "double");
    assert!(status["support"].as_array().unwrap().len() >= 4, "{status}");
    let model = ok(&mut client, json!({"op": "model"}));
    assert_eq!(model["joints"].as_array().unwrap().len(), 20);
    assert_eq!(model["soles"].as_array().unwrap().len(), 2);
    let nbody = model["bodies"].as_array().unwrap().len();
    ok(&mut client, json!({"op": "subscribe", "rate": 50}));
    let started = Instant::now();
    let mut states = Vec::new();
    while started.elapsed() < Duration::from_millis(1000) {
        states.push(client.wait_event("state", Duration::from_secs(2)).unwrap());
    }
    println!("{} state messages in {:.2} s", states.len(), started.elapsed().as_secs_f64());
    assert!(states.len() >= 10, "{}", states.len());
    // the stream's body poses place the effector where the status says it is
    let state = states.last().unwrap();
    assert_eq!(state["bodies"].as_array().unwrap().len(), nbody);
    for e in model["effectors"].as_array().unwrap() {
        let pose: Vec<f64> = state["bodies"][e["body"].as_u64().unwrap() as usize]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let q =
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(pose[3], pose[4], pose[5], pose[6]));
        let point = nalgebra::Vector3::from(vec3(&e["point"]));
        let at = nalgebra::Vector3::new(pose[0], pose[1], pose[2]) + q * point;
        let reported = nalgebra::Vector3::from(vec3(&state["effectors"][e["name"].as_str().unwrap()]["position"]));
        assert!((at - reported).norm() < 1e-5, "{}: {at} vs {reported}", e["name"]);
    }
    ok(&mut client, json!({"op": "unsubscribe"}));
    drop(client);
    rig.finish();
    rig.clean();
}

#[test]
fn save_stores_the_posture_after_the_pending_commands_and_keeps_hand_edits() {
    let mut rig = Rig::start(Backend::Sim, "save", 0.0);
    let mut client = Client::connect(&rig.url("ws")).unwrap();
    let before = wait_running(&mut client);
    // the pose file edited by hand while the server runs
    let file = rig.dir.join("poses.yaml");
    std::fs::write(
        &file,
        "# my poses\nposes:\n  by_hand: {head_pan: 0.1}  # keep\nsequences:\n  nod: [{pose: by_hand, duration: 0.5}]\n",
    )
    .unwrap();
    ok(&mut client, json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, 0.0, 0.02]}));
    let reply = ok(&mut client, json!({"op": "save", "name": "moved"}));
    assert_eq!(reply["settled"], json!(true), "{reply}");
    std::thread::sleep(Duration::from_millis(300));
    let after = ok(&mut client, json!({"op": "status"}));
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(
        text.contains("# my poses") && text.contains("by_hand: {head_pan: 0.1}  # keep") && text.contains("nod:"),
        "{text}"
    );
    assert!(!text.contains("-0.0,") && !text.contains("-0.0}"), "no -0: {text}");
    let saved = &PoseSet::load(&file).unwrap().poses["moved"];
    let (mut moved, mut off) = (0.0f64, 0.0f64);
    for (name, &q) in saved {
        let was = before["joints"][name].as_f64().unwrap();
        let now = after["joints"][name].as_f64().unwrap();
        moved = moved.max((now - was).abs());
        off = off.max((q - now).abs());
        assert_eq!((q * 1e4).round() / 1e4, q, "{name}: {q} not rounded to 1e-4");
    }
    println!("the nudge moved the joints up to {moved:.4} rad; the saved pose is {off:.4} rad from where they settled");
    assert!(moved > 0.02, "the nudge moved nothing: {moved}");
    // the servos still creep towards the solution after the save (less than a tenth of the move)
    assert!(off < 5e-3, "the saved pose is {off} rad from the posture after the nudge");
    // the README's wave from the shipped pose set plays on the robot
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/poses/op3.yaml");
    std::fs::copy(shipped, &file).unwrap();
    let reply = ok(&mut client, json!({"op": "reload"}));
    assert!(reply["sequences"].as_array().unwrap().contains(&json!("wave")), "{reply}");
    ok(&mut client, json!({"op": "play", "sequence": "wave"}));
    let status = ok(&mut client, json!({"op": "status"}));
    assert!(!status["playing"].is_null(), "{status}");
    drop(client);
    rig.finish();
    rig.clean();
}
