//! Reply matching against a scripted transport: replies out of order, foreign frames,
//! duplicates, malformed and late replies — each lands in its own motor's slot or nowhere.

use std::collections::VecDeque;
use std::time::Duration;

use aplomb_hal::{ErrorKind, ServoBus, ServoCommand, ServoReading};
use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{EmulatedMotorConfig, Emulator, EmulatorConfig, Plant};
use aplomb_hal_can::mit::{self, MitReply};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::{CanBus, CanFrame, CanTransport, TransportError};

/// Answers every frame addressed to one of `motors` with a reply whose position encodes the
/// motor and the transaction (`0.1·id + 0.01·transaction`), delivered in reverse order after a
/// foreign frame and a duplicate; motor `malformed` answers 5 bytes; motor `late` answers only
/// after the transaction is over.
struct Scripted {
    motors: Vec<MotorConfig>,
    queue: VecDeque<CanFrame>,
    withheld: Option<CanFrame>,
    transaction: u32,
    batch_open: bool,
    malformed: u16,
    late: u16,
}

impl Scripted {
    fn reply(&self, motor: &MotorConfig) -> CanFrame {
        let reply = MitReply {
            motor_id: motor.id as u8,
            state: Some(1),
            position: 0.1 * motor.id as f64 + 0.01 * self.transaction as f64,
            temperature: Some(30.0),
            rotor_temperature: Some(30.0),
            error_code: Some(0),
            ..MitReply::default()
        };
        let (data, len) = mit::encode_reply(motor.reply_format(), &motor.ranges(), &reply, true);
        let len = if motor.id == self.malformed { 5 } else { len };
        CanFrame::standard(motor.reply_id(), &data[..len]).unwrap()
    }
}

impl CanTransport for Scripted {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        // A Damiao register request (the bus opening): answered at once, as a DM-J in MIT mode.
        if frame.id() == mit::DAMIAO_PARAMETER_ID as u32 {
            let d = frame.data();
            let id = u16::from_le_bytes([d[0], d[1]]);
            let motor = self.motors.iter().find(|m| m.id == id).expect("a configured motor");
            let ranges = motor.ranges();
            let value = match d[3] {
                mit::damiao::CTRL_MODE => mit::damiao::MIT_MODE.to_le_bytes(),
                mit::damiao::PMAX => (ranges.position.max as f32).to_le_bytes(),
                mit::damiao::VMAX => (ranges.velocity.max as f32).to_le_bytes(),
                mit::damiao::TMAX => (ranges.torque.max as f32).to_le_bytes(),
                _ => [d[4], d[5], d[6], d[7]],
            };
            let data = mit::damiao_register_request(id, d[2], d[3], value);
            self.queue.push_back(CanFrame::standard(motor.reply_id(), &data).unwrap());
            return Ok(());
        }
        if !self.batch_open {
            self.batch_open = true;
            self.transaction += 1;
            self.queue.push_back(CanFrame::standard(0x123, &[1, 2, 3]).unwrap());
            // nobody's
        }
        let Some(motor) = self.motors.iter().find(|m| m.id as u32 == frame.id()) else { return Ok(()) };
        let reply = self.reply(motor);
        if motor.id == self.late {
            self.withheld = Some(reply);
        } else {
            if motor.id == 1 {
                self.queue.push_back(reply); // a duplicate
            }
            self.queue.push_back(reply);
        }
        Ok(())
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        self.batch_open = false;
        if let Some(frame) = self.queue.pop_back() {
            return Ok(Some(frame));
        }
        Ok(if timeout.is_zero() { self.withheld.take() } else { None })
    }
}

fn config(motors: Vec<MotorConfig>) -> CanBusConfig {
    CanBusConfig {
        name: "scripted".into(),
        interface: InterfaceConfig::Socketcan { interface: "unused".into() },
        bitrate: 1_000_000,
        cycle_rate: 200.0,
        max_bus_load: 0.8,
        // Long: the scripted transport answers at once, so only a withheld reply ever waits.
        reply_timeout: Some(1.0),
        max_temperature: 80.0,
        motors,
    }
}

#[test]
fn replies_land_in_their_own_slot_whatever_the_order_and_stale_values_never_reappear() {
    // Three layouts; CubeMars and mini-cheetah share reply id 0 and differ by data byte 0.
    let motors = vec![
        MotorConfig::new(1, MotorModel::DmJ4310, 10.0, 0.2),
        MotorConfig::new(2, MotorModel::Ak80_9, 10.0, 0.2),
        MotorConfig::new(3, MotorModel::MiniCheetah, 10.0, 0.2),
        MotorConfig::new(4, MotorModel::Ak70_10, 10.0, 0.2),
    ];
    let transport = Scripted {
        motors: motors.clone(),
        queue: VecDeque::new(),
        withheld: None,
        transaction: 0,
        batch_open: false,
        malformed: 4,
        late: 3,
    };
    let mut bus = CanBus::new(transport, &config(motors.clone())).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 4] = [Err(ErrorKind::Other); 4];
    for cycle in 0..5 {
        bus.write_targets(&[ServoCommand::position(0.0); 4]).unwrap();
        bus.read_states(&mut readings).unwrap();
        let transaction = cycle as f64 + 2.0; // set_torque was the first
        for (k, motor) in motors.iter().enumerate().take(2) {
            let expected = 0.1 * motor.id as f64 + 0.01 * transaction;
            let q = mit::quantum(motor.ranges().position, 16);
            let got = readings[k].unwrap().position;
            assert!((got - expected).abs() <= q, "cycle {cycle} motor {}: {got} vs {expected}", motor.id);
        }
        assert_eq!(readings[2], Err(ErrorKind::NoResponse), "a late reply is never used, cycle {cycle}");
        assert_eq!(readings[3], Err(ErrorKind::Protocol), "cycle {cycle}");
    }
    let stats = bus.stats();
    // Per transaction: one foreign frame and one duplicate; one late reply drained before
    // each transaction after the first; one malformed reply. Opening read four registers of
    // the Damiao and wrote one: five transactions more.
    assert_eq!(stats.transactions, 6 + 5);
    assert_eq!(stats.unexpected, 12, "{stats:?}");
    assert_eq!(stats.late, 5, "{stats:?}");
    assert_eq!(stats.malformed, 6, "{stats:?}");
    assert_eq!(stats.missing, 6, "{stats:?}");
}

/// A pendulum-like load: a constant gravity torque `−m·g·l` on an inertia.
struct Loaded {
    position: f64,
    velocity: f64,
    load: f64,
}

impl Plant for Loaded {
    fn step(&mut self, torque: f64, dt: f64) {
        let acceleration = (torque - self.load - 0.2 * self.velocity) / 0.01;
        self.velocity += acceleration * dt;
        self.position += self.velocity * dt;
    }
    fn position(&self) -> f64 {
        self.position
    }
    fn velocity(&self) -> f64 {
        self.velocity
    }
}

#[test]
fn a_pluggable_plant_sags_by_load_over_kp_as_a_pd_law_predicts() {
    // Steady state of kp·(p* − p) = load: p = p* − load / kp, read back over the wire.
    let (kp, load, target) = (10.0, 1.5, 0.4);
    let motors = vec![MotorConfig::new(1, MotorModel::Ak80_9, kp, 0.5)];
    let emulated = EmulatorConfig {
        motors: vec![EmulatedMotorConfig::new(1, MotorModel::Ak80_9)],
        ..EmulatorConfig::for_motors(&motors)
    };
    let emulator =
        Emulator::spawn_with_plants(emulated, |_| Box::new(Loaded { position: 0.0, velocity: 0.0, load })).unwrap();
    let mut config = config(motors);
    config.interface = InterfaceConfig::Slcan {
        port: emulator.pty_path().into(),
        s7_bitrate: 800_000,
        serial_baud: 115_200,
        timestamps: false,
    };
    config.reply_timeout = Some(0.1);
    let mut bus = CanBus::open(&config).unwrap();
    bus.set_torque(true).unwrap();
    let mut readings: [ServoReading; 1] = [Err(ErrorKind::Other)];
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_millis(600) {
        bus.write_targets(&[ServoCommand::position(target)]).unwrap();
        bus.read_states(&mut readings).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    let state = readings[0].unwrap();
    let expected = target - load / kp;
    // Kp and position are quantised (500/4095 N·m/rad, 25/65535 rad): allow a few quanta.
    assert!((state.position - expected).abs() < 3e-3, "read {} rad, PD law says {expected}", state.position);
    let torque = state.torque.unwrap();
    assert!((torque - load).abs() < 0.05, "read {torque} N·m, the load is {load}");
}
