//! The fixed-rate loop on the simulated backend, in real time: the benchmark of the control
//! loop's timing (tick compute time, start jitter, skipped deadlines, overruns).
//!
//! `cargo run --release -p aplomb-runtime --example realtime_sim -- [RATE_HZ] [SECONDS]`
//! (default 1000 Hz for 60 s). The OP3-class humanoid of `configs/` holds its pose in double
//! support while the left hand's target circles; each bus steps its servos by one period on
//! every write.

use aplomb_control::{Bus, ControlParams, Controller};
use aplomb_description::load_robot;
use aplomb_hal::{ServoBus, ServoCommand, ServoReading};
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
use aplomb_runtime::realtime::{run_realtime, LoopOptions, Stop};
use aplomb_runtime::session::TelemetryFiles;
use aplomb_runtime::{assemble, names, Scenario};

/// A simulated bus that advances its servos by one period on every group write.
struct SteppedBus {
    bus: SimBus,
    dt: f64,
    load: Vec<f64>,
}

impl aplomb_control::Bus for SteppedBus {
    fn servo_ids(&self) -> &[u16] {
        ServoBus::servo_ids(&self.bus)
    }
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), aplomb_hal::ErrorKind> {
        ServoBus::read_states(&mut self.bus, out).map_err(|e| aplomb_hal::Error::kind(&e))
    }
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), aplomb_hal::ErrorKind> {
        ServoBus::write_targets(&mut self.bus, targets).map_err(|e| aplomb_hal::Error::kind(&e))?;
        self.bus.step(self.dt, &self.load).map_err(|e| aplomb_hal::Error::kind(&e))
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), aplomb_hal::ErrorKind> {
        ServoBus::set_torque(&mut self.bus, enable).map_err(|e| aplomb_hal::Error::kind(&e))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let rate: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1000.0);
    let seconds: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml"))?;
    let model = robot.compile()?;
    let (spec, plans) = assemble(&robot, &model, ControlParams::default())?;
    let names = names(&model, &spec, &plans);
    let mut buses: Vec<SteppedBus> = plans
        .iter()
        .map(|p| SteppedBus {
            bus: SimBus::uniform(SimParams::default(), &p.ids, ServoParams::default()).unwrap(),
            dt: 1.0 / rate,
            load: vec![0.0; p.ids.len()],
        })
        .collect();
    let mut controller = Controller::new(model, spec)?;
    let mut events = String::new();
    let turns = (seconds / 4.0).floor().max(1.0) as usize;
    for k in 0..turns {
        let t = 2.0 + 4.0 * k as f64;
        let (dx, dy) = if k % 2 == 0 { (0.03, 0.02) } else { (-0.03, -0.02) };
        events.push_str(&format!("  - {{at: {t}, effector: l_hand, offset: [{dx}, {dy}, 0.02], over: 2.0}}\n"));
    }
    let scenario = Scenario::from_yaml_str(
        &format!("name: timing\nduration: {seconds}\nrate: {rate}\nevents:\n{events}"),
        "timing",
    )?;
    let stop = Stop::new();
    let options = LoopOptions { rate, duration: Some(seconds), ..LoopOptions::default() };
    let folder = std::env::temp_dir().join(format!("aplomb-realtime-sim-{}", std::process::id()));
    std::fs::create_dir_all(&folder)?;
    let sink = TelemetryFiles::create(&folder, names.clone(), 2 << 30)?;
    let mut dyn_buses: Vec<&mut dyn Bus> = buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
    let (stats, _) = run_realtime(
        &mut controller,
        &mut dyn_buses,
        Some(&scenario),
        &stop,
        &options,
        &names,
        sink,
        &mut aplomb_runtime::realtime::NoHook,
    )?;
    println!("{stats} ({})", folder.display());
    Ok(())
}
