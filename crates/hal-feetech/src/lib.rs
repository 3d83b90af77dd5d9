//! Feetech SCS/STS servos for aplomb: a [`ServoBus`](aplomb_hal::ServoBus) backend for the
//! STS3215 of the SO-100 / SO-101 arms (and its STS, SMS and SCS siblings) on serial buses,
//! and an emulator of those servos on a pseudo-terminal (feature `emulator`).
//!
//! It **is** the code that talks to STS3215 servos through the CH34x USB adapters these arms
//! ship with: one Sync Write of goals and one Sync Read of the present block per cycle per
//! bus, each servo's failure reported in its own slot, calibration from steps to joint
//! radians, the EEPROM set up under the Lock protocol. It is **not** a joint abstraction (the
//! controller maps joints to servo ids) and not an async API: a bus blocks its thread for one
//! transaction.
//!
//! # Module tour
//! - [`protocol`]: packet codec — `FF FF ID LEN X PARAMS CHK` framing with the one-byte
//!   checksum, status error bits, byte order, sign-magnitude fields; never panics.
//! - [`table`]: control-table addresses (STS/SMS and SCS), models, units, baud codes.
//! - [`transport`]: the byte pipe, shared with `aplomb-hal-dynamixel` (a serial port is a
//!   serial port).
//! - [`Link`]: packet-level transactions — ping, broadcast ping, read, write, reg write,
//!   action, reset, Sync Write, Sync Read with per-servo outcomes.
//! - [`FeetechBus`]: the `ServoBus` of one bus.
//! - [`lerobot`]: LeRobot's calibration file of an arm, as the servo entries of a robot file.
//! - `emulator` (feature `emulator`): STS/SCS servos behind a pty, with fault injection and
//!   the plants of `aplomb-hal-dynamixel`; the `aplomb-sts-emulator` binary serves it to
//!   other processes.
//!
//! # Sources
//! Every register and bit is cited where it is defined: the vendor's Python SDK on PyPI
//! (`feetech-servo-sdk` 1.0.0, module `scservo_sdk`: instructions, framing, checksum, error
//! bits, byte order), the vendor's newer SDK (github.com/ftservo/FTServo_Python: Reset), and
//! LeRobot's Feetech tables (`lerobot/motors/feetech/tables.py` of lerobot 0.4.4: addresses,
//! models, resolutions, sign bits, baud codes) with its bus (`feetech.py`: Lock handling,
//! timeouts, return delay) and its SO-arm set-up (`robots/so_follower/so_follower.py`: gains).
//!
//! # Dependencies beyond the design's list
//! `aplomb-hal-dynamixel` for its [`transport`] (the `serialport` port read through its
//! descriptor, µs timeouts, no allocation) and, in the emulator, its plants (first-order,
//! `aplomb-hal-sim`'s servo model, a plant in another process) and step modes; `libc` for
//! the emulator's pty.
//!
//! # Timing
//! A Sync Read waits until every expected byte is in, or until the line has been silent for
//! [`LinkConfig::reply_timeout`] (8 ms by default, 50 ms while setting up) beyond the wire
//! time of what is still expected: one missing servo costs one timeout per cycle, not one
//! per servo. The protocol has no sequence numbers, so input is flushed before every
//! instruction and late bytes are counted in [`LinkStats::late_bytes`].
//!
//! # Example
//! Two emulated STS3215 on a pty, read and commanded through the trait:
//!
//! ```
//! # #[cfg(feature = "emulator")] {
//! use aplomb_hal::{ServoBus, ServoCommand, ServoReading, ErrorKind};
//! use aplomb_hal_feetech::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
//! use aplomb_hal_feetech::{BusConfig, FeetechBus, table::Model};
//!
//! let server = PtyServer::spawn(Emulator::new(EmulatorConfig::new(&[1, 2], Model::STS3215)),
//!                               PtyServerConfig::default()).unwrap();
//! let mut config = BusConfig::new(server.path(), 1_000_000, &[1, 2], Model::STS3215);
//! config.reply_timeout = std::time::Duration::from_millis(50); // a pty on a busy machine
//! let mut bus = FeetechBus::open(config).unwrap();
//! bus.write_targets(&[ServoCommand::position(0.0), ServoCommand::position(0.0)]).unwrap();
//! bus.set_torque(true).unwrap();
//! bus.write_targets(&[ServoCommand::position(0.5), ServoCommand::position(-0.5)]).unwrap();
//! let mut readings: [ServoReading; 2] = [Err(ErrorKind::NoResponse); 2];
//! bus.read_states(&mut readings).unwrap();
//! let state = readings[0].unwrap();
//! assert!(state.torque_enabled && state.fault.is_empty());
//! assert!(state.position.abs() < 0.51); // joint zero is step 2048, where the servo started
//! # }
//! ```

#![deny(missing_docs)]

pub mod bus;
#[cfg(feature = "emulator")]
pub mod emulator;
mod error;
pub mod lerobot;
pub mod link;
pub mod protocol;
pub mod table;

/// The byte pipe under a bus (shared with `aplomb-hal-dynamixel`).
pub mod transport {
    pub use aplomb_hal_dynamixel::transport::{SerialTransport, Transport};
}

pub use bus::{BusConfig, Calibration, FeetechBus, Gains, ServoConfig, ServoSetUp};
pub use error::Error;
pub use link::{Link, LinkConfig, LinkStats, SlotResult};
pub use transport::{SerialTransport, Transport};

/// The serial-port crate this backend is built on, for port listing by callers.
pub use serialport;
