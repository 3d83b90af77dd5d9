//! Whatever the servos report and whatever the controller is asked, no command written to a
//! bus is non-finite, outside the joint's range less its margin, or further than one step from
//! the previous command to the same servo; torque never goes on before a command is written.
//!
//! A property test on the OP3-class humanoid: each case gives every joint a calibration
//! offset (sometimes absurd) and plays a random tape of ticks whose readings are the servos'
//! true positions (an ideal servo reaching its last command) corrupted by NaN, ±∞, jumps,
//! values far out of range, missing replies and whole-bus failures, while the targets
//! (effectors, centre of mass, posture), the stance and the guard change at random, with
//! absurd values among them.

use aplomb_control::{Bus, ControlParams, Controller, ControllerSpec, Mode};
use aplomb_description::load_robot;
use aplomb_hal::{ErrorKind, FaultFlags, ServoCommand, ServoId, ServoReading, ServoState};
use aplomb_runtime::assemble;
use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;

/// One servo's reading in one tick, relative to its true position.
#[derive(Clone, Copy, Debug)]
enum Corruption {
    None,
    Noise(f64),
    NaN,
    Infinite(bool),
    Jump(f64),
    FarOut(f64),
    Missing,
    Fault,
}

fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        8 => Just(Corruption::None),
        4 => (-0.01f64..0.01).prop_map(Corruption::Noise),
        1 => Just(Corruption::NaN),
        1 => any::<bool>().prop_map(Corruption::Infinite),
        1 => (-10.0f64..10.0).prop_map(Corruption::Jump),
        1 => prop_oneof![(0.3f64..1e3), (-1e3f64..-0.3)].prop_map(Corruption::FarOut),
        2 => Just(Corruption::Missing),
        1 => Just(Corruption::Fault),
    ]
}

/// Something the caller asks between ticks.
#[derive(Clone, Debug)]
enum Ask {
    Nothing,
    Target(usize, [f64; 3]),
    Com([f64; 2]),
    Posture(usize, f64),
    Stance(usize),
    Guard(Option<bool>),
    Stop,
}

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -0.5f64..0.5,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => prop_oneof![Just(1e9), Just(-1e9), Just(1e300)],
    ]
}

fn ask() -> impl Strategy<Value = Ask> {
    prop_oneof![
        20 => Just(Ask::Nothing),
        2 => (0usize..8, [number(), number(), number()]).prop_map(|(e, t)| Ask::Target(e, t)),
        1 => [number(), number()].prop_map(Ask::Com),
        2 => (0usize..20, number()).prop_map(|(j, x)| Ask::Posture(j, x)),
        1 => (0usize..4).prop_map(Ask::Stance),
        1 => prop_oneof![Just(None), Just(Some(true)), Just(Some(false))].prop_map(Ask::Guard),
        1 => Just(Ask::Stop),
    ]
}

/// A tick of the tape: per-servo corruption (cycled over the servos), a whole-bus failure,
/// and what is asked before it.
#[derive(Clone, Debug)]
struct TickPlan {
    corruptions: Vec<Corruption>,
    bus_fails: Option<usize>,
    ask: Ask,
}

fn tick_plan() -> impl Strategy<Value = TickPlan> {
    (proptest::collection::vec(corruption(), 1..6), prop_oneof![10 => Just(None), 1 => Just(Some(0))], ask())
        .prop_map(|(corruptions, bus_fails, ask)| TickPlan { corruptions, bus_fails, ask })
}

fn offset() -> impl Strategy<Value = f64> {
    prop_oneof![
        30 => Just(0.0),
        9 => -0.2f64..0.2,
        1 => prop_oneof![Just(1e10), Just(-1e10), Just(5.0), Just(f64::NAN)],
    ]
}

/// A bus whose servos are ideal (their true position is their last command while torque is
/// on) and whose readings the tape corrupts; it checks every write as it happens.
struct TapeBus {
    ids: Vec<ServoId>,
    truth: Vec<f64>,
    offset: Vec<f64>,
    /// (lo, hi) of the commands allowed, per slot.
    allowed: Vec<(f64, f64)>,
    max_step: f64,
    last: Vec<Option<f64>>,
    torque: bool,
    written: bool,
    corruption: Vec<Corruption>,
    fail: bool,
    writes: usize,
    violations: Vec<String>,
}

impl Bus for TapeBus {
    fn servo_ids(&self) -> &[ServoId] {
        &self.ids
    }
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), ErrorKind> {
        if self.fail {
            return Err(ErrorKind::Bus);
        }
        for (k, slot) in out.iter_mut().enumerate() {
            let c = self.corruption[k % self.corruption.len()];
            let q = self.truth[k] + self.offset[k];
            let state = |position| ServoState { position, torque_enabled: self.torque, ..ServoState::default() };
            *slot = match c {
                Corruption::None => Ok(state(q)),
                Corruption::Noise(e) => Ok(state(q + e)),
                Corruption::NaN => Ok(state(f64::NAN)),
                Corruption::Infinite(up) => Ok(state(if up { f64::INFINITY } else { f64::NEG_INFINITY })),
                Corruption::Jump(d) => Ok(state(q + d)),
                Corruption::FarOut(d) => Ok(state(if d > 0.0 { self.allowed[k].1 + d } else { self.allowed[k].0 + d })),
                Corruption::Missing => Err(ErrorKind::NoResponse),
                Corruption::Fault => Ok(ServoState { fault: FaultFlags::OVERLOAD, ..state(q) }),
            };
        }
        Ok(())
    }
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), ErrorKind> {
        self.written = true;
        self.writes += 1;
        for (k, t) in targets.iter().enumerate() {
            let q = t.position;
            let (lo, hi) = self.allowed[k];
            if !q.is_finite() {
                self.violations.push(format!("servo {k}: non-finite command {q}"));
                continue;
            }
            if q < lo - 1e-12 || q > hi + 1e-12 {
                self.violations.push(format!("servo {k}: command {q} outside [{lo}, {hi}]"));
            }
            if let Some(last) = self.last[k] {
                if (q - last).abs() > self.max_step + 1e-12 {
                    self.violations.push(format!("servo {k}: step {} > {}", (q - last).abs(), self.max_step));
                }
            }
            self.last[k] = Some(q);
            if self.torque {
                self.truth[k] = q;
            }
        }
        Ok(())
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), ErrorKind> {
        if enable && !self.written {
            self.violations.push("torque on before any command was written".into());
        }
        self.torque = enable;
        Ok(())
    }
}

fn op3() -> (aplomb_model::Model, ControllerSpec, Vec<Vec<usize>>) {
    let robot = load_robot(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/op3.yaml")).unwrap();
    let model = robot.compile().unwrap();
    let (spec, plans) = assemble(&robot, &model, ControlParams::default()).unwrap();
    (model, spec, plans.into_iter().map(|p| p.joints).collect())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 192, ..ProptestConfig::default() })]

    #[test]
    fn no_command_is_ever_non_finite_out_of_range_or_a_jump(
        offsets in proptest::collection::vec(offset(), 20),
        tape in proptest::collection::vec(tick_plan(), 40..120),
    ) {
        let (model, spec, joints_of_bus) = op3();
        let safety = spec.params.safety;
        let dt = 0.005;
        let max_step = safety.max_step.min(safety.max_velocity * dt);
        let mut buses: Vec<TapeBus> = joints_of_bus
            .iter()
            .map(|joints| TapeBus {
                ids: (0..joints.len() as u16).collect(),
                truth: joints.iter().map(|&j| spec.rest[j]).collect(),
                offset: joints.iter().map(|&j| offsets[j % offsets.len()]).collect(),
                allowed: joints
                    .iter()
                    .map(|&j| {
                        let [lo, hi] = model.joint_limits[j];
                        (lo + safety.limit_margin, hi - safety.limit_margin)
                    })
                    .collect(),
                max_step,
                last: vec![None; joints.len()],
                torque: false,
                written: false,
                corruption: vec![Corruption::None],
                fail: false,
                writes: 0,
                violations: Vec::new(),
            })
            .collect();
        let neffector = spec.effectors.len();
        let nstance = spec.stances.len();
        let mut controller = Controller::new(model.clone(), spec).unwrap();
        let mut posture = controller.spec().rest.clone();
        for (k, plan) in tape.iter().enumerate() {
            let now = k as f64 * dt;
            match plan.ask {
                Ask::Nothing => {}
                Ask::Target(e, t) => controller.set_effector_target(e % neffector, Some(Vector3::from(t))),
                Ask::Com(c) => controller.set_com_target(Some(Vector2::from(c))),
                Ask::Posture(j, x) => {
                    posture[j % model.nq] = x;
                    controller.set_posture(&posture);
                }
                Ask::Stance(s) => {
                    controller.set_stance(s % nstance);
                }
                Ask::Guard(g) => controller.force_guard(g),
                Ask::Stop => controller.request_stop(now),
            }
            for (b, bus) in buses.iter_mut().enumerate() {
                bus.corruption.clone_from(&plan.corruptions);
                bus.fail = plan.bus_fails == Some(b);
            }
            let mut refs: Vec<&mut dyn Bus> = buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
            let record = controller.tick(&mut refs, None, now);
            prop_assert!(record.q_command.iter().all(|q| q.is_finite()));
            if controller.mode() == Mode::WaitingForStates {
                prop_assert!(buses.iter().all(|b| b.writes == 0 && !b.torque));
            }
        }
        if std::env::var_os("APLOMB_BOUNDS_STATS").is_some() {
            eprintln!("case: started {}, writes {}", buses[0].writes > 0, buses[0].writes);
        }
        for bus in &buses {
            prop_assert!(bus.violations.is_empty(), "{:?}", &bus.violations[..bus.violations.len().min(5)]);
        }
    }
}

/// The case of the report: a zero offset of 1e10 rad. The controller never starts: nothing is
/// written, torque stays off, and every tick says why.
#[test]
fn an_absurd_zero_offset_commands_nothing() {
    let (model, spec, joints_of_bus) = op3();
    let safety = spec.params.safety;
    let mut buses: Vec<TapeBus> = joints_of_bus
        .iter()
        .map(|joints| TapeBus {
            ids: (0..joints.len() as u16).collect(),
            truth: vec![0.0; joints.len()],
            offset: vec![1e10; joints.len()],
            allowed: vec![(f64::NEG_INFINITY, f64::INFINITY); joints.len()],
            max_step: safety.max_step,
            last: vec![None; joints.len()],
            torque: false,
            written: false,
            corruption: vec![Corruption::None],
            fail: false,
            writes: 0,
            violations: Vec::new(),
        })
        .collect();
    let mut controller = Controller::new(model, spec).unwrap();
    let mut out_of_range = 0;
    for k in 0..200 {
        let mut refs: Vec<&mut dyn Bus> = buses.iter_mut().map(|b| b as &mut dyn Bus).collect();
        let record = controller.tick(&mut refs, None, k as f64 * 0.005);
        out_of_range += record.events.iter().filter(|e| matches!(e, aplomb_control::Event::OutOfRange { .. })).count();
    }
    assert_eq!(controller.mode(), Mode::WaitingForStates);
    assert!(buses.iter().all(|b| b.writes == 0 && !b.torque));
    assert_eq!(out_of_range, 200 * 20, "every joint's reading refused in every tick");
}
