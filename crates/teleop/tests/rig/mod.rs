//! The pose server and the real-time loop on the OP3-class humanoid of `configs/op3.yaml`,
//! on the simulated backend or on the Dynamixel emulator: shared by the pose-server tests and
//! the latency example (`#[path]`-included there).
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use aplomb_control::{Bus, ControlParams, Controller};
use aplomb_description::{load_robot, Robot};
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_runtime::realtime::{run_realtime, LoopOptions, LoopStats};
use aplomb_teleop::server::{PoseServer, ServerOptions};
use aplomb_teleop::sim::sim_buses;

pub const UPPER: [u8; 8] = [1, 2, 3, 4, 5, 6, 19, 20];
pub const LEGS: [u8; 12] = [7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18];
pub const RATE: f64 = 200.0;

#[derive(Clone, Copy, PartialEq)]
pub enum Backend {
    /// `aplomb-hal-sim`'s servos on the simulated robot.
    Sim,
    /// The Dynamixel emulator on two pseudo-terminals.
    Dynamixel,
}

pub struct Rig {
    pub server: PoseServer,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<LoopStats>>,
    pub dir: PathBuf,
    _ptys: Vec<PtyServer>,
}

pub fn op3() -> (Robot, PathBuf) {
    let path = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml"));
    (load_robot(&path).unwrap(), path)
}

impl Rig {
    /// Starts the pose server (client silence beyond `watchdog` s holds the robot; 0: off)
    /// and the real-time loop on `backend`, in a fresh temporary folder named after `tag`.
    pub fn start(backend: Backend, tag: &str, watchdog: f64) -> Rig {
        let (robot, _) = op3();
        let model = robot.compile().unwrap();
        // the emulator's servos carry no gravity load: compensating a sag they do not have would
        // put every command off by gravity / stiffness
        let params = ControlParams { sag_compensation: backend == Backend::Sim, ..ControlParams::default() };
        let (spec, plans) = aplomb_runtime::assemble(&robot, &model, params).unwrap();
        let dir = std::env::temp_dir().join(format!("aplomb-teleop-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let options = ServerOptions {
            bind: "127.0.0.1:0".parse().unwrap(),
            pose_file: dir.join("poses.yaml"),
            watchdog,
            ..ServerOptions::default()
        };
        let (server, mut hook) = PoseServer::start(&model, &spec, options).unwrap();
        let mut ptys = Vec::new();
        let mut ports = BTreeMap::new();
        if backend == Backend::Dynamixel {
            let model = aplomb_hal_dynamixel::table::Model::XM430_W350;
            for (name, ids) in [("upper", &UPPER[..]), ("legs", &LEGS[..])] {
                let pty = PtyServer::spawn(Emulator::new(EmulatorConfig::new(ids, model)), PtyServerConfig::default())
                    .unwrap();
                ports.insert(name.to_string(), pty.path().to_string());
                ptys.push(pty);
            }
        }
        let stop = Arc::new(AtomicBool::new(false));
        let loop_stop = stop.clone();
        let telemetry = dir.join("telemetry.jsonl");
        let thread = std::thread::spawn(move || {
            let mut controller = Controller::new(model.clone(), spec.clone()).unwrap();
            let options = LoopOptions { rate: RATE, stop_grace: 3.0, ..LoopOptions::default() };
            match backend {
                Backend::Sim => {
                    let mut plants = sim_buses(&robot, &model, &spec, &plans, RATE).unwrap();
                    let mut hook = aplomb_teleop::sim::WithSimContacts::new(hook, &plants);
                    let mut buses: Vec<&mut dyn Bus> = plants.iter_mut().map(|b| b as &mut dyn Bus).collect();
                    run_realtime(&mut controller, &mut buses, None, &loop_stop, &options, &telemetry, &mut hook)
                        .unwrap()
                }
                Backend::Dynamixel => {
                    use aplomb_runtime::hardware::{dynamixel_configs, open_dynamixel};
                    let configs = dynamixel_configs(&robot, &model, &plans, &ports, 1_000_000).unwrap();
                    let mut dxl = open_dynamixel(&plans, configs).unwrap();
                    let mut buses: Vec<&mut dyn Bus> = dxl.iter_mut().map(|b| b as &mut dyn Bus).collect();
                    run_realtime(&mut controller, &mut buses, None, &loop_stop, &options, &telemetry, &mut hook)
                        .unwrap()
                }
            }
        });
        Rig { server, stop, thread: Some(thread), dir, _ptys: ptys }
    }

    pub fn url(&self, scheme: &str) -> String {
        format!("{scheme}://{}", self.server.local_addr())
    }

    /// Stops the loop; the folder (telemetry) stays until [`Rig::clean`].
    pub fn finish(&mut self) -> LoopStats {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().unwrap().join().unwrap()
    }

    pub fn clean(self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
