//! `aplomb-hal-sim-step`: the step response of one simulated servo, as JSON.
//!
//! Reads a JSON request from the file named by the first argument (or from stdin when there is
//! none), simulates one servo through the public `SimBus` API and prints the trajectory as JSON
//! on stdout. `hil-sim/tests/test_servo_step.py` uses it to compare hal-sim against MuJoCo.
//!
//! Request (every field optional, SI units):
//! ```json
//! { "servo": { "kp": 21.1, "load_inertia": 0.0035 },   // ServoParams, defaults = OP3
//!   "sim": { "timestep": 0.001 },                        // SimParams
//!   "initial_position": 0.0, "target": 0.5, "duration": 1.0, "tick": 0.001,
//!   "gravity": { "sin": -0.287, "cos": -0.036 },         // load τ(q) = sin·sin q + cos·cos q
//!   "constant_load": 0.0 }
//! ```
//! Reply: `{ "t": [...], "position": [...], "measured": [...], "torque": [...] }`, one sample per
//! tick after the step (exact position, quantised reading, actuator torque).

use std::io::Read;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand};
use aplomb_hal_sim::{ServoParams, SimBus, SimParams};
use serde::{Deserialize, Serialize};

#[derive(Deserialize, Default, Clone, Copy)]
#[serde(default, deny_unknown_fields)]
struct Gravity {
    sin: f64,
    cos: f64,
}

#[derive(Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Request {
    servo: ServoParams,
    sim: SimParams,
    initial_position: f64,
    target: f64,
    duration: f64,
    tick: f64,
    gravity: Gravity,
    constant_load: f64,
}

impl Default for Request {
    fn default() -> Self {
        Self {
            servo: ServoParams::default(),
            sim: SimParams::default(),
            initial_position: 0.0,
            target: 0.1,
            duration: 1.0,
            tick: 0.001,
            gravity: Gravity::default(),
            constant_load: 0.0,
        }
    }
}

#[derive(Serialize)]
struct Reply {
    t: Vec<f64>,
    position: Vec<f64>,
    measured: Vec<f64>,
    torque: Vec<f64>,
}

fn run(request: &Request) -> Result<Reply, String> {
    if !(request.tick > 0.0 && request.duration >= 0.0) {
        return Err(format!("tick {} s must be > 0 and duration {} s ≥ 0", request.tick, request.duration));
    }
    let mut bus = SimBus::uniform(request.sim.clone(), &[1], request.servo.clone()).map_err(|e| e.to_string())?;
    bus.place(0, request.initial_position);
    bus.write_targets(&[ServoCommand::position(request.target)]).map_err(|e| e.to_string())?;
    let ticks = (request.duration / request.tick).round() as usize;
    let mut reply = Reply {
        t: Vec::with_capacity(ticks),
        position: Vec::with_capacity(ticks),
        measured: Vec::with_capacity(ticks),
        torque: Vec::with_capacity(ticks),
    };
    let (gravity, constant) = (request.gravity, request.constant_load);
    let mut readings = [Err(ErrorKind::NoResponse)];
    for _ in 0..ticks {
        bus.step_with(request.tick, |_, state| {
            constant + gravity.sin * state.position.sin() + gravity.cos * state.position.cos()
        });
        bus.read_states(&mut readings).map_err(|e| e.to_string())?;
        let reading = readings[0].map_err(|kind| format!("servo 1: {kind}"))?;
        reply.t.push(bus.time());
        reply.position.push(bus.state(0).position);
        reply.measured.push(reading.position);
        reply.torque.push(bus.state(0).torque);
    }
    Ok(reply)
}

fn main() {
    let mut text = String::new();
    let source = std::env::args().nth(1);
    let read = match &source {
        Some(path) => std::fs::read_to_string(path).map(|t| text = t),
        None => std::io::stdin().read_to_string(&mut text).map(|_| ()),
    };
    let name = source.as_deref().unwrap_or("stdin");
    if let Err(err) = read {
        eprintln!("aplomb-hal-sim-step: cannot read {name}: {err}");
        std::process::exit(2);
    }
    let request: Request = match serde_json::from_str(&text) {
        Ok(request) => request,
        Err(err) => {
            eprintln!("aplomb-hal-sim-step: {name}: {err}");
            std::process::exit(2);
        }
    };
    match run(&request) {
        Ok(reply) => println!("{}", serde_json::to_string(&reply).expect("a reply of plain numbers serialises")),
        Err(err) => {
            eprintln!("aplomb-hal-sim-step: {err}");
            std::process::exit(1);
        }
    }
}
