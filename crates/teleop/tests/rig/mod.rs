//! The pose server and the real-time loop on the OP3-class humanoid of `configs/op3.yaml`,
//! on the simulated backend or on the Dynamixel emulator: shared by the pose-server tests and
//! the latency example (`#[path]`-included there).
#![allow(dead_code)]

use aplomb_control::{ControlParams, Controller};
use aplomb_description::{load_robot, Robot};
use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
use aplomb_runtime::realtime::{LoopOptions, LoopStats, Stop};
use aplomb_runtime::{run_to_folder, BusOptions, Buses, SessionOptions};
use aplomb_teleop::server::{PoseServer, ServerOptions};
use std::collections::BTreeMap;
use std::path::PathBuf;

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
    stop: Stop,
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
            // the OP3 as it ships: its 20 servos and its OpenCR (id 200) on one bus
            let ids: Vec<u8> = UPPER.iter().chain(&LEGS).copied().collect();
            let config = EmulatorConfig::new(&ids, model).with_opencr(200);
            let pty = PtyServer::spawn(Emulator::new(config), PtyServerConfig::default()).unwrap();
            ports.insert("dxl".to_string(), pty.path().to_string());
            ptys.push(pty);
        }
        let stop = Stop::new();
        let loop_stop = stop.clone();
        let folder = dir.clone();
        let thread = std::thread::spawn(move || {
            let mut controller = Controller::new(model.clone(), spec.clone()).unwrap();
            let options = LoopOptions { rate: RATE, stop_grace: 3.0, ..LoopOptions::default() };
            let backend = match backend {
                Backend::Sim => aplomb_runtime::Backend::Sim,
                Backend::Dynamixel => aplomb_runtime::Backend::Dynamixel,
            };
            let bus_options = BusOptions { ports, ..BusOptions::default() };
            let mut buses = Buses::open(&robot, &model, &spec, &plans, backend, &bus_options, RATE).unwrap();
            let names = aplomb_runtime::names(&model, &spec, &plans);
            let session = SessionOptions::new(folder);
            run_to_folder(&mut controller, &mut buses, &names, None, &loop_stop, &options, &session, &mut hook)
                .unwrap()
                .stats
        });
        Rig { server, stop, thread: Some(thread), dir, _ptys: ptys }
    }

    pub fn url(&self, scheme: &str) -> String {
        format!("{scheme}://{}", self.server.local_addr())
    }

    /// Stops the loop; the folder (telemetry) stays until [`Rig::clean`].
    pub fn finish(&mut self) -> LoopStats {
        self.stop.request();
        self.thread.take().unwrap().join().unwrap()
    }

    pub fn clean(self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
