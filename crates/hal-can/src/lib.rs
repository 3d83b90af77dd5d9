//! MIT-mode CAN servos for aplomb: CubeMars AK, Damiao DM-J and mini-cheetah-style drivers
//! on one [`aplomb_hal::ServoBus`].
//!
//! `aplomb-hal-can` turns position targets into MIT-mode frames (16-bit position, 12-bit
//! velocity, Kp, Kd and torque; per-model value ranges from configuration), sends one command
//! per motor per cycle over a CAN transport, matches the replies by id and reports each motor's
//! state or fault in SI units. It is **not** a CAN stack: it speaks classic 8-byte CAN only
//! (no CAN-FD, so no moteus), no ODrive CANSimple or MyActuator RMD protocol, and it knows
//! servo ids, not joints.
//!
//! # Module tour
//! - [`motor`]: the motor-model table (value ranges, reply layout) and range overrides.
//! - [`mit`]: the MIT-mode codec: commands, enable / disable / set-zero frames, the reply
//!   variants (mini-cheetah 7 bytes, CubeMars 6 or 8, Damiao 8).
//! - [`frame`]: classic CAN frames and their bit counts (for the bus-time budget).
//! - [`transport`]: the [`CanTransport`] seam; [`slcan`] (Lawicel ASCII over a serial port)
//!   and, on Linux with the default `socketcan` feature, `socketcan` implement it.
//! - [`config`]: serde configuration of a bus and its motors.
//! - [`bus`]: [`CanBus`], the `ServoBus` implementation: scheduling, budget, faults.
//! - [`emulator`]: an slcan adapter with MIT motors on a pseudo-terminal, for tests and
//!   hil-sim (also the `aplomb-can-emulator` binary).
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
//! motor, with and without worst-case bit stuffing), checked against the configured cycle rate
//! at start-up. The host-side cost of a cycle over the emulator's pty (no wire time) is
//! measured by `cargo run --release -p aplomb-hal-can --example cycle_time` and by the
//! criterion bench `cargo bench -p aplomb-hal-can --bench cycle`.
//!
//! # Limitations
//! - The emulator and the tests cover slcan only: this machine has no CAN sockets, so the
//!   SocketCAN transport is compiled and its frame conversion unit-tested, nothing more.
//! - Reply layouts follow `reference/servo-buses.md` 3.1; the CubeMars temperature byte is
//!   read as plain °C and the mini-cheetah bus-voltage byte is passed on unscaled.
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
