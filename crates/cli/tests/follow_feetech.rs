//! `aplomb follow` from an emulated SO-101 leader (six STS3215 on a pty, moved by a "hand" —
//! this test — with their torque off) through the unmodified command (Feetech backend, the
//! real-time loop, the leader hook): to an emulated SO-101 follower (six STS3215 on another
//! pty), and to a Dynamixel arm (six XL330 of the koch leader's file) through the Cartesian
//! retargeting. Each follower's servos are the simulated servos of its robot file under gravity
//! (`aplomb_runtime::SimRobot`), stepped in lock-step with its Sync Writes.
//!
//! Checked: the follower's effector, from the joints its emulated servos hold, is at the
//! (scaled) leader's effector at the end of each hold, both by the model computed here; the
//! command's own latency and tracking figures; the leader's torque never on, the follower's
//! off after the safe stop.

use std::f64::consts::PI;
use std::path::Path;
use std::process::{Child, Command, Stdio};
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
/// Servo angle 0 (step or pulse 2048 of 4096) as a motor-side angle from step 0.
const CENTRE: f64 = PI;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn load(name: &str) -> (Robot, Model) {
    let robot = Robot::from_yaml_file(repo().join("configs").join(name)).unwrap();
    let model = robot.compile().unwrap();
    (robot, model)
}

/// A follower's plant: the simulated servos of its robot file (kp, torque limit), loaded by
/// gravity at the simulated posture, as the simulated backend runs them. Slot k is servo id
/// k + 1 is joint k (the files' order; zero offsets 0); the sim's joint is the motor angle, so
/// a reversed joint's gravity load is taken at its mirror angle (the koch file's gripper, last
/// in the chain and past its tool).
struct GravityPlant {
    sim: SimRobot,
    commands: Vec<ServoCommand>,
}

impl GravityPlant {
    /// The arm of robot file `file` resting folded at the middle of its ranges, as an arm is
    /// found (straight up, an arm without an elbow offset is at a singular posture).
    fn new(file: &str) -> Self {
        let (robot, model) = load(file);
        let (_, plans) = aplomb_runtime::assemble(&robot, &model, Default::default()).unwrap();
        let params_of = |j: usize| aplomb_runtime::sim::servo_params(&robot, &model, j);
        let ready = aplomb_rig::follow::ready_posture(&model);
        let q0: Vec<f64> =
            model.joint_name.iter().zip(&ready).map(|(j, q)| robot.servo(j).unwrap().direction as f64 * q).collect();
        let sim = SimRobot::new(model.clone(), plans, Default::default(), params_of, &q0, 0, Vec::new()).unwrap();
        Self { sim, commands: vec![ServoCommand::default(); model.nq] }
    }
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

/// A follower of emulated servos behind a pty: its motor-side angles and torque flags.
trait Arm {
    fn path(&self) -> String;
    fn motor(&self, id: u8) -> f64;
    fn torque(&self, id: u8) -> u8;
}

impl Arm for PtyServer {
    fn path(&self) -> String {
        PtyServer::path(self).to_string()
    }
    fn motor(&self, id: u8) -> f64 {
        self.emulator().lock().unwrap().plant_position(id).unwrap()
    }
    fn torque(&self, id: u8) -> u8 {
        self.emulator().lock().unwrap().peek(id, sts::TORQUE_ENABLE, 1).unwrap()[0]
    }
}

impl Arm for aplomb_hal_dynamixel::emulator::PtyServer {
    fn path(&self) -> String {
        aplomb_hal_dynamixel::emulator::PtyServer::path(self).to_string()
    }
    fn motor(&self, id: u8) -> f64 {
        let pulses = self.emulator().lock().unwrap().present_position(id).unwrap();
        pulses as f64 * aplomb_hal_dynamixel::table::RAD_PER_PULSE
    }
    fn torque(&self, id: u8) -> u8 {
        self.emulator().lock().unwrap().peek(id, 64, 1).unwrap()[0]
    }
}

/// Joint angles of an arm of `robot` from its servos' motor angles (zero offsets 0).
fn joints(arm: &dyn Arm, robot: &Robot, model: &Model) -> Vec<f64> {
    model
        .joint_name
        .iter()
        .zip(IDS)
        .map(|(name, id)| robot.servo(name).unwrap().direction as f64 * (arm.motor(id) - CENTRE))
        .collect()
}

/// The `tool` effector of `robot` at `q`.
fn tool(robot: &Robot, model: &Model, q: &[f64]) -> Vector3<f64> {
    let e = robot.effectors.iter().find(|e| e.name == "tool").unwrap();
    let mut data = Data::new(model);
    forward_kinematics(model, &mut data, q);
    data.point_in_world(model.body(&e.body).unwrap(), &e.body_from_frame.translation.vector)
}

/// The hand's postures for the SO-101 leader: the middle of the ranges, then a quarter of each
/// half-range away from it, twice (a tight fold, which a smaller arm cannot always reach).
fn folded_holds(model: &Model) -> [Vec<f64>; 3] {
    let mid: Vec<f64> = model.joint_limits.iter().map(|&[lo, hi]| 0.5 * (lo + hi)).collect();
    let half: Vec<f64> = model.joint_limits.iter().map(|&[lo, hi]| 0.5 * (hi - lo)).collect();
    let posture = |p: [f64; 3]| -> Vec<f64> { (0..model.nq).map(|j| mid[j] + p[j % 3] * half[j]).collect() };
    [posture([0.0; 3]), posture([0.25, -0.2, 0.15]), posture([-0.25, 0.1, -0.2])]
}

/// The leader on a pty, its servos at `q`.
fn leader_server(q: &[f64]) -> PtyServer {
    let leader =
        PtyServer::spawn(Emulator::new(EmulatorConfig::new(&IDS, Sts::STS3215)), PtyServerConfig::default()).unwrap();
    place(&leader, q);
    leader
}

fn place(leader: &PtyServer, q: &[f64]) {
    let mut emulator = leader.emulator().lock().unwrap();
    for (&id, &qj) in IDS.iter().zip(q) {
        emulator.set_plant_position(id, qj + CENTRE);
    }
}

/// Moves the leader as a hand would: `holds[0]` until 3.5 s after `started` (the follower's
/// set-up and soft start), then to each next posture in 0.5 s, held until 3 s after the last
/// end; `at_end()` runs at the end of each hold.
fn hand(leader: &PtyServer, holds: &[Vec<f64>], started: Instant, mut at_end: impl FnMut()) {
    let at = |s: f64| {
        if let Some(wait) = Duration::from_secs_f64(s).checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
    };
    for (k, hold) in holds.iter().enumerate() {
        if k > 0 {
            let from = &holds[k - 1];
            let t0 = started.elapsed().as_secs_f64();
            for i in 1..=25 {
                at(t0 + 0.02 * i as f64);
                let s = i as f64 / 25.0;
                let q: Vec<f64> = from.iter().zip(hold).map(|(a, b)| a + s * (b - a)).collect();
                place(leader, &q);
            }
        }
        at(3.5 + 3.0 * k as f64);
        at_end();
    }
}

fn follow(follower_file: &str, backend: &str, leader: &PtyServer, follower: &dyn Arm, report: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["follow", "configs/so101_leader.yaml", follower_file])
        .args(["--leader-backend", "feetech", "--leader-port", leader.path()])
        .args(["--backend", backend, "--port", &follower.path()])
        .args(["--rate", "100", "--duration", "10.5", "--report", report.to_str().unwrap()])
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn wait_for(mut child: Child, started: Instant) {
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
}

/// Where the (scaled) leader's tool and the follower's are at the end of a hold, m.
type Ends = (Vector3<f64>, Vector3<f64>);

/// Runs `aplomb follow` from the SO-101 leader, moved through `holds`, to `follower` (robot
/// file `follower_file`), checks it, and returns the follower's tool distance to the scaled
/// leader tool and the follower's tool at the end of each hold, and the command's median
/// tracking error, m.
fn run(follower_file: &str, backend: &str, follower: &dyn Arm, holds: &[Vec<f64>], tag: &str) -> (Vec<Ends>, f64) {
    let (leader_robot, leader_model) = load("so101_leader.yaml");
    let (follower_robot, follower_model) = load(follower_file.trim_start_matches("configs/"));
    let leader = leader_server(&holds[0]);
    let holds = holds.to_vec();
    let dir = std::env::temp_dir().join(format!("aplomb-follow-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let started = Instant::now();
    let child = follow(follower_file, backend, &leader, follower, &dir);
    let mut ends = Vec::new();
    let mut leader_torque = Vec::new();
    hand(&leader, &holds, started, || {
        let q_leader = joints(&leader, &leader_robot, &leader_model);
        let q_follower = joints(follower, &follower_robot, &follower_model);
        leader_torque.extend(IDS.map(|id| leader.torque(id)));
        ends.push((tool(&leader_robot, &leader_model, &q_leader), tool(&follower_robot, &follower_model, &q_follower)));
    });
    wait_for(child, started);

    // the leader was read with torque off throughout; the follower is off after the safe stop
    assert!(leader_torque.iter().all(|&t| t == 0), "{leader_torque:?}");
    for id in IDS {
        assert_eq!(follower.torque(id), 0, "follower servo {id} still on");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let figure = |key: &str| -> Vec<f64> {
        summary["follow"][key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()
    };
    let (latency, error, scale) =
        (figure("latency"), figure("tracking_error"), summary["follow"]["scale"].as_f64().unwrap());
    let ticks = summary["follow"]["ticks"].as_u64().unwrap();
    assert!(ticks > 800, "{ticks} ticks in 10.5 s at 100 Hz");
    // figures, not a timed assertion (the machine is shared): each is a time
    assert!(latency.iter().all(|l| l.is_finite() && *l > 0.0), "latency {latency:?}");
    println!(
        "{tag}: ticks {ticks}, rate {:.1} Hz; latency p50 {:.2} ms p99 {:.2} ms max {:.2} ms; tracking error p50 {:.2} mm \
         p99 {:.2} mm max {:.2} mm; scale {scale:.4}",
        summary["follow"]["rate"].as_f64().unwrap(),
        latency[0] * 1e3,
        latency[1] * 1e3,
        latency[2] * 1e3,
        error[0] * 1e3,
        error[1] * 1e3,
        error[2] * 1e3
    );
    let _ = std::fs::remove_dir_all(&dir);
    // both bases sit at the origin, unrotated: the target is the leader's tool, scaled
    let ends: Vec<Ends> = ends.into_iter().map(|(l, f)| (scale * l, f)).collect();
    for (k, (target, reached)) in ends.iter().enumerate() {
        println!(
            "{tag}, hold {k}: scaled leader tool {target:?}, follower tool {reached:?}: {:.2} mm",
            (target - reached).norm() * 1e3
        );
    }
    (ends, error[0])
}

#[test]
fn an_so101_leader_drives_an_so101_follower_over_two_emulated_feetech_buses() {
    let mut config = EmulatorConfig::new(&IDS, Sts::STS3215);
    config.step_mode = StepMode::PerGroupWriteTimed { dt: 0.01 };
    let mut emulator = Emulator::with_plant(config, Box::new(GravityPlant::new("so101_follower.yaml")));
    // the servos report where the plant rests
    emulator.step(0.0);
    let follower = PtyServer::spawn(emulator, PtyServerConfig::default()).unwrap();
    let (_, model) = load("so101_leader.yaml");
    let (ends, median) = run("configs/so101_follower.yaml", "feetech", &follower, &folded_holds(&model), "so101");
    let gaps: Vec<f64> = ends.iter().map(|(target, reached)| (target - reached).norm()).collect();
    assert!(gaps.iter().all(|&g| g < 5e-3), "the follower's tool off the leader's: {gaps:?} m");
    assert!(median < 5e-3, "median tracking error {median} m");
}

#[test]
fn an_so101_leader_drives_a_dynamixel_arm_through_the_cartesian_retargeting() {
    use aplomb_hal_dynamixel::emulator as dxl;
    let mut config = dxl::EmulatorConfig::new(&IDS, aplomb_hal_dynamixel::table::Model::XL330_M288);
    config.step_mode = dxl::StepMode::PerGroupWriteTimed { dt: 0.01 };
    let mut emulator = dxl::Emulator::with_plant(config, Box::new(GravityPlant::new("koch_leader.yaml")));
    emulator.step(0.0);
    let follower = dxl::PtyServer::spawn(emulator, dxl::PtyServerConfig::default()).unwrap();
    // postures of an arm reaching forward, whose scaled tool the smaller arm reaches
    let holds = [
        vec![0.0, -0.4, 0.9, 0.4, 0.0, 0.5],
        vec![0.4, -0.6, 1.1, 0.2, 0.3, 0.5],
        vec![-0.3, -0.2, 0.6, 0.6, -0.3, 0.5],
    ];
    let (ends, median) = run("configs/koch_leader.yaml", "dynamixel", &follower, &holds, "koch");
    // the koch file's servos are weak (kp 2 N·m/rad): friction holds them some mm off their goal
    let gaps: Vec<f64> = ends.iter().map(|(target, reached)| (target - reached).norm()).collect();
    assert!(gaps.iter().all(|&g| g < 1e-2), "the follower's tool off the scaled leader's: {gaps:?} m");
    assert!(median < 2e-2, "median tracking error {median} m");
    // and it moves with the leader: each move of the scaled leader's tool, by the follower's
    for k in 1..ends.len() {
        let (wanted, made) = (ends[k].0 - ends[k - 1].0, ends[k].1 - ends[k - 1].1);
        assert!((made - wanted).norm() < 0.25 * wanted.norm(), "move {k}: {made:?} for {wanted:?}");
    }
}
