//! The loop side of the pose server allocates nothing: `before_tick` (commands applied, the
//! sequence player, the watchdog, the published snapshot), the controller's tick and
//! `after_tick` (the acknowledgements), counted on the loop's thread while a WebSocket client
//! on another thread asks for the model and the state stream (published by the loop every
//! tick: body poses, CoM, support polygon, the watchdog of each client), locks, nudges, sets
//! orientations, moves the posture, switches the guard, plays and stops a sequence, saves a
//! pose, goes silent long enough for the watchdog to hold, and a second client moves the
//! robot and disconnects (held again).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use aplomb_control::{Bus, ControlParams, Controller};
use aplomb_description::load_robot;
use aplomb_description::poses::{PoseSet, SequenceStep};
use aplomb_runtime::realtime::LoopHook;
use aplomb_teleop::client::Client;
use aplomb_teleop::server::{PoseServer, ServerOptions};
use serde_json::json;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn counted() -> bool {
    COUNTED.try_with(Cell::get).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counted() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counted() {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_counter_sees_this_threads_allocations_only_when_asked() {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), before);
    COUNTED.with(|c| c.set(true));
    drop(std::hint::black_box(Vec::<u8>::with_capacity(8)));
    COUNTED.with(|c| c.set(false));
    assert!(ALLOCATIONS.load(Ordering::SeqCst) > before);
}

#[test]
fn the_loop_side_allocates_nothing() {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let (spec, plans) = aplomb_runtime::assemble(&robot, &model, ControlParams::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-teleop-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let pose_path = dir.join("poses.yaml");
    let mut pose_set = PoseSet::default();
    pose_set.insert_pose("rest", [("l_sho_pitch".to_string(), 0.0), ("r_sho_pitch".to_string(), 0.0)].into());
    pose_set.insert_pose("up", [("l_sho_pitch".to_string(), 0.3), ("r_sho_pitch".to_string(), -0.3)].into());
    pose_set.sequences.insert(
        "nod".into(),
        vec![SequenceStep { pose: "up".into(), duration: 0.3 }, SequenceStep { pose: "rest".into(), duration: 0.3 }],
    );
    pose_set.save(&pose_path).unwrap();
    let options = ServerOptions {
        bind: "127.0.0.1:0".parse().unwrap(),
        pose_file: pose_path,
        watchdog: 0.3,
        ..ServerOptions::default()
    };
    let (server, mut hook) = PoseServer::start(&model, &spec, options).unwrap();
    let rate = 200.0;
    let mut plants = aplomb_runtime::sim::sim_buses(&robot, &model, &spec, &plans, rate).unwrap();
    let mut controller = Controller::new(model, spec).unwrap();
    let stop = aplomb_runtime::realtime::Stop::new();

    let url = format!("ws://{}", server.local_addr());
    let client_done = Arc::new(AtomicBool::new(false));
    let done = client_done.clone();
    let started = Arc::new(AtomicBool::new(false));
    let go = started.clone();
    let client = std::thread::spawn(move || {
        let mut client = Client::connect(&url).unwrap();
        while !go.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut replies = Vec::new();
        for request in [
            json!({"op": "model"}),
            json!({"op": "subscribe", "rate": 60}),
            json!({"op": "lock", "effector": "r_hand"}),
            json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, -0.01, 0.02], "rotate": [0.0, 0.0, 0.1]}),
            json!({"op": "set", "effector": "l_foot", "orientation": [1.0, 0.0, 0.0, 0.0]}),
            json!({"op": "release", "effector": "l_foot"}),
            json!({"op": "posture", "joints": {"head_pan": 0.2, "head_tilt": -0.1}}),
            json!({"op": "posture", "pose": "up", "fraction": 0.5}),
            json!({"op": "guard", "mode": "on"}),
            json!({"op": "guard", "mode": "auto"}),
            json!({"op": "play", "sequence": "nod"}),
            json!({"op": "status"}),
            json!({"op": "ping"}),
            json!({"op": "stop"}),
            json!({"op": "play", "sequence": "nod"}),
            json!({"op": "unlock", "effector": "r_hand"}),
            json!({"op": "save", "name": "alloc"}),
            json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, 0.0, 0.01]}),
        ] {
            replies.push(client.request(&request).unwrap());
            std::thread::sleep(Duration::from_millis(20));
        }
        // silence: the watchdog holds
        std::thread::sleep(Duration::from_millis(600));
        replies.push(client.request(&json!({"op": "status"})).unwrap());
        // a second client moves the robot and goes away: held again
        let mut other = Client::connect(&url).unwrap();
        replies
            .push(other.request(&json!({"op": "nudge", "effector": "l_hand", "translate": [0.0, 0.0, 0.01]})).unwrap());
        drop(other);
        std::thread::sleep(Duration::from_millis(200));
        replies.push(client.request(&json!({"op": "status"})).unwrap());
        let streamed = client.take_events().iter().filter(|e| e["event"] == "state").count();
        assert!(streamed > 10, "{streamed} state messages");
        done.store(true, Ordering::SeqCst);
        replies
    });

    let dt = 1.0 / rate;
    let mut before = 0;
    let mut counted_ticks = 0;
    for k in 0.. {
        // warm-up (soft start) for 400 ticks, then the client starts and every tick is counted
        let counting = k >= 400;
        if k == 400 {
            started.store(true, Ordering::SeqCst);
            before = ALLOCATIONS.load(Ordering::SeqCst);
        }
        if counting && (client_done.load(Ordering::SeqCst) || counted_ticks >= 3000) {
            break;
        }
        let now = k as f64 * dt;
        // the bus list is the caller's, built outside the counted window
        let mut buses: Vec<&mut dyn Bus> = plants.iter_mut().map(|b| b as &mut dyn Bus).collect();
        COUNTED.with(|c| c.set(counting));
        hook.before_tick(&mut controller, now, &stop);
        let record = controller.tick(&mut buses, None, now);
        hook.after_tick(record);
        COUNTED.with(|c| c.set(false));
        drop(buses);
        std::thread::sleep(Duration::from_secs_f64(dt));
        counted_ticks += counting as usize;
    }
    let allocations = ALLOCATIONS.load(Ordering::SeqCst) - before;
    let replies = client.join().unwrap();
    for reply in &replies {
        assert_eq!(reply["ok"], json!(true), "{reply}");
    }
    let silent = &replies[replies.len() - 3];
    assert_eq!(silent["holds"], json!(1), "the silent client was held: {silent}");
    let last = replies.last().unwrap();
    assert_eq!(last["holds"], json!(2), "the client that left was held: {last}");
    println!("{counted_ticks} ticks with {} requests: {allocations} allocations", replies.len());
    assert_eq!(allocations, 0, "the loop side allocated {allocations} times in {counted_ticks} ticks");
    let _ = std::fs::remove_dir_all(&dir);
}
