//! `aplomb follow` between two emulated SO-101 arms: the leader's six STS3215 on one pty,
//! moved by a "hand" (this test) with their torque off, drive the follower's six STS3215 on
//! another, through the unmodified command (Feetech backend on both sides, the real-time loop,
//! the leader hook). The follower's servos are the simulated servos of its robot file under
//! gravity (`aplomb_runtime::SimRobot`), stepped in lock-step with its Sync Writes.
//!
//! Checked: the follower's effector, from the joints its emulated servos hold, is where the
//! leader's effector is at the end of each hold (both by the model computed here); the
//! command's own latency and tracking figures; the leader's torque never on, the follower's
//! off after the safe stop.

use std::f64::consts::PI;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use aplomb_description::Robot;
use aplomb_hal::{ServoBus, ServoCommand};
use aplomb_hal_feetech::emulator::{
    Emulator, EmulatorConfig, Plant, PlantInput, PlantOutput, PtyServer, PtyServerConfig, StepMode,
};
use aplomb_hal_feetech::table::{sts, Model as Sts};
use aplomb_model::{forward_kinematics, Data, Model};
use aplomb_runtime::SimRobot;
use nalgebra::Vector3;

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];
/// STS servo angle 0 (step 2048) as a motor-side angle from step 0.
const CENTRE: f64 = PI;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn load(name: &str) -> (Robot, Model) {
    let robot = Robot::from_yaml_file(repo().join("configs").join(name)).unwrap();
    let model = robot.compile().unwrap();
    (robot, model)
}

/// The follower's plant: the simulated servos of its robot file (kp, torque limit), loaded by
/// gravity at the simulated posture, as the simulated backend runs them. Slot k is servo id
/// k + 1 is joint k (the file's order; zero offset 0, direction 1).
struct GravityPlant {
    sim: SimRobot,
    commands: Vec<ServoCommand>,
}

impl Plant for GravityPlant {
    fn step(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]) {
        let on = inputs.iter().any(|i| i.torque_enabled);
        let bus = &mut self.sim.buses[0];
        let _ = bus.set_torque(on);
        for (k, (input, command)) in inputs.iter().zip(self.commands.iter_mut()).enumerate() {
            command.position = if input.torque_enabled { input.goal_position - CENTRE } else { bus.state(k).position };
        }
        let _ = bus.write_targets(&self.commands);
        if dt > 0.0 {
            self.sim.step(dt);
        }
        for (k, output) in outputs.iter_mut().enumerate() {
            let state = self.sim.buses[0].state(k);
            output.position = state.position + CENTRE;
            output.velocity = state.velocity;
            output.torque = state.torque;
            output.voltage = 7.4;
            output.temperature = 35.0;
        }
    }
}

fn follower_server() -> PtyServer {
    let (robot, model) = load("so101_follower.yaml");
    let (_, plans) = aplomb_runtime::assemble(&robot, &model, Default::default()).unwrap();
    let params_of = |j: usize| aplomb_runtime::sim::servo_params(&robot, &model, j);
    let sim = SimRobot::new(model.clone(), plans, Default::default(), params_of, &vec![0.0; model.nq], 0, Vec::new())
        .unwrap();
    let plant = GravityPlant { sim, commands: vec![ServoCommand::default(); 6] };
    let mut config = EmulatorConfig::new(&IDS, Sts::STS3215);
    config.step_mode = StepMode::PerGroupWriteTimed { dt: 0.01 };
    PtyServer::spawn(Emulator::with_plant(config, Box::new(plant)), PtyServerConfig::default()).unwrap()
}

/// Joint angles of an emulated arm from its servos' plant positions.
fn joints(server: &PtyServer) -> Vec<f64> {
    let emulator = server.emulator().lock().unwrap();
    IDS.iter().map(|&id| emulator.plant_position(id).unwrap() - CENTRE).collect()
}

fn tool(model: &Model, q: &[f64]) -> Vector3<f64> {
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data.point_in_world(model.body("gripper_body").unwrap(), &Vector3::new(0.0, 0.0, 0.1))
}

#[test]
fn an_so101_leader_drives_an_so101_follower_over_two_emulated_feetech_buses() {
    let (_, model) = load("so101_leader.yaml");
    let leader =
        PtyServer::spawn(Emulator::new(EmulatorConfig::new(&IDS, Sts::STS3215)), PtyServerConfig::default()).unwrap();
    let follower = follower_server();
    // the hand's postures: the middle of the ranges, then a quarter of each half-range away
    let mid: Vec<f64> = model.joint_limits.iter().map(|&[lo, hi]| 0.5 * (lo + hi)).collect();
    let half: Vec<f64> = model.joint_limits.iter().map(|&[lo, hi]| 0.5 * (hi - lo)).collect();
    let posture =
        |p: [f64; 3]| -> Vec<f64> { (0..model.nq).map(|j| mid[j] + p[j % 3] * half[j]).collect::<Vec<f64>>() };
    let holds = [posture([0.0; 3]), posture([0.25, -0.2, 0.15]), posture([-0.25, 0.1, -0.2])];
    let place = |q: &[f64]| {
        let mut emulator = leader.emulator().lock().unwrap();
        for (&id, &qj) in IDS.iter().zip(q) {
            emulator.set_plant_position(id, qj + CENTRE);
        }
    };
    place(&holds[0]);

    let dir = std::env::temp_dir().join(format!("aplomb-follow-feetech-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["follow", "configs/so101_leader.yaml", "configs/so101_follower.yaml"])
        .args(["--leader-backend", "feetech", "--leader-port", leader.path()])
        .args(["--backend", "feetech", "--port", follower.path()])
        .args(["--rate", "100", "--duration", "10.5", "--report", dir.to_str().unwrap()])
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    // the hand: hold (3.5 s, the follower's set-up and soft start), then move in 0.5 s and hold
    // 2.5 s, twice; at the end of each hold, where both tools are
    let started = Instant::now();
    let at = |s: f64| {
        if let Some(wait) = Duration::from_secs_f64(s).checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
    };
    let leader_torque = Arc::new(Mutex::new(Vec::new()));
    let mut ends = Vec::new();
    for (k, hold) in holds.iter().enumerate() {
        if k > 0 {
            let from = holds[k - 1].clone();
            let t0 = started.elapsed().as_secs_f64();
            for i in 1..=25 {
                at(t0 + 0.02 * i as f64);
                let s = i as f64 / 25.0;
                let q: Vec<f64> = from.iter().zip(hold).map(|(a, b)| a + s * (b - a)).collect();
                place(&q);
            }
        }
        at(3.5 + 3.0 * k as f64);
        let (q_leader, q_follower) = (joints(&leader), joints(&follower));
        let torque: Vec<u8> = {
            let emulator = leader.emulator().lock().unwrap();
            IDS.iter().map(|&id| emulator.peek(id, sts::TORQUE_ENABLE, 1).unwrap()[0]).collect()
        };
        leader_torque.lock().unwrap().push(torque);
        ends.push((tool(&model, &q_leader), tool(&model, &q_follower)));
    }
    let output = loop {
        if child.try_wait().unwrap().is_some() {
            break child.wait_with_output().unwrap();
        }
        assert!(started.elapsed() < Duration::from_secs(60), "aplomb follow did not end");
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "aplomb follow failed:\n{stdout}\n{stderr}");
    println!("{stdout}");

    // the leader was read with torque off throughout; the follower is off after the safe stop
    assert!(leader_torque.lock().unwrap().iter().flatten().all(|&t| t == 0));
    {
        let emulator = follower.emulator().lock().unwrap();
        for id in IDS {
            assert_eq!(emulator.peek(id, sts::TORQUE_ENABLE, 1).unwrap(), [0], "follower servo {id} still on");
        }
    }
    // the follower's tool where the leader's is at the end of each hold, by the model (not the controller)
    for (k, (leader_tool, follower_tool)) in ends.iter().enumerate() {
        let gap = (leader_tool - follower_tool).norm();
        println!("hold {k}: leader tool {leader_tool:?}, follower tool {follower_tool:?}: {:.2} mm", gap * 1e3);
        assert!(gap < 5e-3, "hold {k}: the follower's tool is {gap} m from the leader's");
    }
    // the command's figures
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let figure =
        |key: &str| -> Vec<f64> { summary[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
    let (latency, error) = (figure("latency"), figure("tracking_error"));
    let ticks = summary["ticks"].as_u64().unwrap();
    assert!(ticks > 800, "{ticks} ticks in 10.5 s at 100 Hz");
    assert!(latency.iter().all(|l| l.is_finite() && *l > 0.0 && *l < 0.05), "latency {latency:?}");
    assert!(error[0] < 5e-3, "median tracking error {} m", error[0]);
    println!(
        "ticks {ticks}, rate {:.1} Hz; latency p50 {:.2} ms p99 {:.2} ms max {:.2} ms; tracking error p50 {:.2} mm p99 {:.2} mm max {:.2} mm",
        summary["rate"].as_f64().unwrap(),
        latency[0] * 1e3,
        latency[1] * 1e3,
        latency[2] * 1e3,
        error[0] * 1e3,
        error[1] * 1e3,
        error[2] * 1e3
    );
    let _ = std::fs::remove_dir_all(&dir);
}
