//! MIT-mode CAN servos for aplomb: CubeMars AK, Damiao DM-J and mini-cheetah-style drivers
//! on one [`aplomb_hal::ServoBus`].
//!
//! `aplomb-hal-can` turns position targets into MIT-mode frames (16-bit position, 12-bit
//! velocity, Kp, Kd and torque; per-model value ranges from configuration), sends one command
//! per motor per cycle over a CAN transport, matches the replies by id and reports each motor's
//! state or fault in SI units. It is **not** a CAN stack: it speaks classic CAN and CAN FD
//! frames of up to 8 bytes (what MIT-mode motors send; not moteus, whose FD frames are longer),
//! no ODrive CANSimple or MyActuator RMD protocol, and it knows servo ids, not joints.
//!
//! # The devices as they ship
//! - slcan adapters that acknowledge every command (Lawicel) and those that acknowledge none
//!   (the stock CANable 2.0 firmware): found out at start-up, never waited for
//!   ([`slcan::AckMode`]); the firmware's answer to `V` is kept. `S7` is 800 kbit/s for Lawicel,
//!   750 kbit/s for the CANable 2: configured, never guessed.
//! - SocketCAN: error frames counted, error-passive and bus-off tracked, bus-off recovered by
//!   the kernel's `restart-ms`, by a netlink restart, or refused with the `ip link` setting to
//!   make; sends paced below `txqueuelen` and retried on `ENOBUFS` ([`socketcan`], Linux).
//! - CubeMars AK positions wrap at ±P_MAX: read as multiple turns; zeroing stalls the motor's
//!   CAN for about a second: [`CanBus::set_zero`] waits for it and says how long.
//! - bgkatz firmware packs its reply torque over ±I_MAX·KT·GR
//!   ([`motor::MitRanges::reply_torque`]); forks' 8-byte replies are read.
//! - Damiao: CTRL_MODE (must be MIT) and PMAX / VMAX / TMAX (must be the configured ranges) are
//!   read at open, TIMEOUT is written so that the motor stops by itself when the commands stop
//!   ([`config::MotorConfig::command_timeout`]); its error states map onto
//!   [`aplomb_hal::FaultFlags`]. When commands stop, a CubeMars AK holds its last command, a
//!   bgkatz driver goes limp after its own `CAN_TIMEOUT` (if set), a Damiao disables itself
//!   after TIMEOUT: the crate's `motor_quirks` test measures each on the emulator.
//!
//! # Module tour
//! - [`motor`]: the motor-model table (value ranges, reply layout) and range overrides.
//! - [`mit`]: the MIT-mode codec: commands, enable / disable / set-zero frames, the reply
//!   variants (mini-cheetah 6–8 bytes, CubeMars 6 or 8, Damiao 8), Damiao's registers.
//! - [`frame`]: CAN frames (classic, FD up to 8 bytes) and their wire time (for the budget).
//! - [`transport`]: the [`CanTransport`] seam; [`slcan`] (Lawicel ASCII over a serial port)
//!   and, on Linux with the default `socketcan` feature, `socketcan` implement it.
//! - [`config`]: serde configuration of a bus and its motors.
//! - [`bus`]: [`CanBus`], the `ServoBus` implementation: scheduling, budget, faults, set-up.
//! - [`scan`]: finding the motors on a bus without knowing them (`aplomb scan --can`).
//! - `emulator` (feature `emulator`): an slcan adapter (Lawicel or stock CANable firmware)
//!   with MIT motors on a pseudo-terminal, for tests and hil-sim, also the
//!   `aplomb-can-emulator` binary; with `socketcan`, `socketcan::simulated`, a SocketCAN
//!   interface in memory with its faults.
//!
//! # Example
//! Six motors of three kinds on an emulated slcan adapter, one cycle:
//!
//! ```
//! use aplomb_hal::{ServoBus, ServoCommand, ServoReading, ErrorKind};
//! use aplomb_hal_can::config::{CanBusConfig, InterfaceConfig, MotorConfig};
//! use aplomb_hal_can::emulator::{Emulator, EmulatorConfig};
//! use aplomb_hal_can::motor::MotorModel;
//! use aplomb_hal_can::CanBus;
//!
//! let motors: Vec<MotorConfig> = [MotorModel::DmJ4310, MotorModel::Ak80_9, MotorModel::MiniCheetah]
//!     .into_iter()
//!     .enumerate()
//!     .map(|(k, model)| MotorConfig::new(k as u16 + 1, model, 20.0, 0.5))
//!     .collect();
//! let emulator = Emulator::spawn(EmulatorConfig::for_motors(&motors)).unwrap();
//! let config = CanBusConfig {
//!     name: "arm".into(),
//!     interface: InterfaceConfig::Slcan {
//!         port: emulator.pty_path().into(),
//!         s7_bitrate: 800_000,
//!         serial_baud: 115_200,
//!         timestamps: false,
//!     },
//!     bitrate: 1_000_000,
//!     cycle_rate: 500.0,
//!     max_bus_load: 0.8,
//!     reply_timeout: Some(0.25), // a pty on a busy machine; real adapters need ~2 ms
//!     max_temperature: 80.0,
//!     motors,
//! };
//! let mut bus = CanBus::open(&config).unwrap();
//! bus.set_torque(true).unwrap();
//! let mut readings: [ServoReading; 3] = [Err(ErrorKind::NoResponse); 3];
//! bus.write_targets(&[ServoCommand::position(0.1); 3]).unwrap();
//! bus.read_states(&mut readings).unwrap();
//! assert!(readings.iter().all(|r| r.is_ok()));
//! ```
//!
//! # Timing
//! [`CanBus::budget`] gives the CAN wire time of one cycle (one command and one reply per
//! motor, with and without worst-case bit stuffing; FD frames with their two bitrates), checked
//! against the configured cycle rate at start-up. The host-side cost of a cycle over the
//! emulator's pty (no wire time) is measured by `cargo run --release -p aplomb-hal-can
//! --features emulator --example cycle_time [-- --adapter canable-stock | --fd 5000000]` and
//! by the criterion bench `cargo bench -p aplomb-hal-can --bench cycle`.
//!
//! # Limitations
//! - This crate's tests run SocketCAN over an in-memory interface; the one test on a real
//!   `vcan0` is ignored unless asked for (`-- --ignored`), as machines without CAN sockets
//!   cannot run it.
//! - A silent (stock CANable) adapter cannot refuse a command: a bitrate it does not take shows
//!   as motors that do not answer. Its start-up waits the set-up timeout once (0.5 s) to learn
//!   that it is silent.
//! - The CubeMars temperature byte is read as plain °C and the mini-cheetah bus-voltage byte
//!   (and a fork's eighth byte) are passed on unscaled.
//! - CubeMars targets are sent in the motor's wrapped frame: while the motor crosses ±P_MAX a
//!   target beyond it is held at P_MAX (counted in [`BusStats::clamped`]).
//! - A symmetric 12-bit range has no code for 0: a "zero" feed-forward torque or velocity is
//!   sent as half a quantum (±0.0044 N·m on an AK80-9).
//! - The budget counts CAN wire time only; an slcan adapter's serial link and USB latency
//!   come on top (about 1 ms per direction on USB full speed).
//! - MIT motors report no model number: [`aplomb_hal::ServoInfo::model`] is aplomb's own
//!   [`motor::MotorModel::code`], `firmware` is 0.

#![deny(missing_docs)]

pub mod bus;
pub mod config;
#[cfg(feature = "emulator")]
pub mod emulator;
pub mod frame;
pub mod mit;
pub mod motor;
pub mod scan;
pub mod slcan;
#[cfg(all(feature = "socketcan", target_os = "linux"))]
pub mod socketcan;
pub mod transport;

pub use bus::{BusBudget, BusStats, CanBus, CanError};
pub use frame::CanFrame;
pub use transport::{CanTransport, TransportError};
