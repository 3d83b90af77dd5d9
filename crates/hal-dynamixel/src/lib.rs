//! Dynamixel Protocol 2.0 for aplomb: a [`ServoBus`](aplomb_hal::ServoBus) backend for
//! X-series and MX(2.0) servos on serial buses (with an OP3's OpenCR on the bus), and, behind
//! the feature `emulator`, an emulator of those devices on a pseudo-terminal.
//!
//! It **is** the code that talks to the models of [`table::Model::ALL`] — XM430, XH430, XL430,
//! XM540, XL330, XC330, MX-28/64/106 with Protocol 2.0 firmware — through a U2D2-style USB
//! adapter: one Sync Write of goals and one Fast Sync Read, Sync Read or Bulk Read of states
//! per cycle per bus, chosen from what the servos' firmware answers; each servo's failure
//! reported in its own slot, calibration from pulses to joint radians; a start-up that reads
//! before it writes and leaves a standing robot's torque on; recovery of a faulted servo by
//! reboot with its set-up applied again. It is **not** a joint abstraction (the controller
//! maps joints to servo ids), not a Protocol 1.0 backend, and not an async API: a bus blocks
//! its thread for one transaction; [`MultiBus`] runs several buses in parallel threads.
//!
//! # Module tour
//! - [`protocol`]: packet codec — CRC-16/BUYPASS (poly 0x8005), byte stuffing both ways,
//!   framing that never panics, Fast Sync Read block checks.
//! - [`table`]: control-table addresses, models, units, firmware-dependent layouts.
//! - [`transport`]: the byte pipe ([`Transport`]); [`SerialTransport`] on `rustix`.
//! - [`latency`]: the USB adapter's latency timer, read and lowered at every open.
//! - [`Link`]: packet-level transactions — ping, broadcast ping, read, write (acknowledged
//!   or not), reboot, Sync Write, Sync Read, Fast Sync Read and Bulk Read with per-servo
//!   outcomes.
//! - [`DynamixelBus`]: the `ServoBus` of one bus, its start-up ([`bus`] module doc,
//!   [`bus::SetUpReport`]) and [`DynamixelBus::reboot_servo`]; [`MultiBus`]: several at once.
//! - [`opencr`]: the OP3's OpenCR — the servos' power switch ([`opencr::power_up`]) and the
//!   trunk's IMU ([`opencr::ImuSample`]).
//! - [`contact_board`]: a foot-sensor board on the bus (its register map; read after the
//!   servos in every cycle when attached).
//! - `emulator` (feature `emulator`): the devices behind a pty — servos with per-servo
//!   firmware, Status Return Level, RAM reset on reboot and Bus Watchdog, the OpenCR, a USB
//!   adapter's latency timer, fault injection, a write log and a pluggable plant; the
//!   `aplomb-dxl-emulator` binary serves it to other processes.
//!
//! # What uses `dynamixel2` and what is written here
//! Every operation is this crate's own code; `dynamixel2` 0.9.1 is not a dependency (nor
//! declared by the workspace). Its group operations are the ones a control loop needs and the
//! ones it gets wrong: `sync_read` drops per-servo errors and, after a missing reply, consumes
//! the next servo's reply as an error; a Bulk Read of more than one entry is mis-encoded
//! (every entry written at the start of the parameters), which a mixed bus needs; there is no
//! Fast Sync Read; buffers default to 128 bytes (too small for a 20-servo Sync Write of 8
//! bytes each). What it does right (ping, read, write, reboot) would be usable, but it opens
//! the port with `serial2`, so it cannot share the one exclusive handle of a bus with the
//! group operations, offers no transport hook for tests, and waits a fixed 34 ms beyond the
//! wire time for every reply (a missing servo at start-up costs 34 ms per attempt). Keeping
//! one packet codec for every operation also keeps one place where stuffing, CRC and
//! resynchronisation are right. The emulator is tested against an independent client
//! instead: the official ROBOTIS Python SDK (`hil-sim/tests`).
//!
//! # Dependencies beyond the design's list
//! `rustix` opens and configures the port and runs `poll`/`read`/`write`/`tcflush` on its
//! descriptor, safe code on an owned descriptor (µs timeouts, and no allocation on a timeout,
//! which `serialport`'s `Read` does allocate for); `serialport` still lists ports and makes
//! the emulator's ptys. With the feature `emulator`: `aplomb-hal-sim` for the simulator's
//! servo model behind the emulator, `serde_json` for its plant protocol, `clap` for its binary.
//!
//! # Timing
//! A group read waits until every expected byte is in, or until the line has been silent for
//! [`LinkConfig::reply_timeout`] beyond the wire time of what is still expected: one missing
//! servo costs one timeout per cycle, not one per servo. Protocol 2.0 has no sequence
//! numbers, so a reply later than the timeout could pass for the next transaction's; input is
//! flushed before every instruction and such bytes are counted in [`LinkStats::late_bytes`]
//! (non-zero means: raise the timeout or lower the adapter's latency timer).
//!
//! # The state block
//! Each cycle reads 16 bytes per servo through indirect addresses, written at start-up
//! ([`bus::STATE_SOURCES`]): Hardware Error Status (70), Torque Enable (64), Present Current
//! (126–127), Velocity (128–131), Position (132–135), Input Voltage (144–145), Temperature
//! (146), Bus Watchdog (98, −1 once tripped). The contiguous alternative, 126–146, is 21 bytes
//! and still needs a second read for the Hardware Error Status; the indirect block is smaller
//! and gets every fault every cycle. [`StateBlock::Compact`] drops Torque Enable, voltage and
//! temperature (12 bytes).
//!
//! # Example
//! Two emulated servos on a pty, read and commanded through the trait:
//!
//! ```
//! # #[cfg(feature = "emulator")] {
//! use aplomb_hal::{ServoBus, ServoCommand, ServoReading, ErrorKind};
//! use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, PtyServer, PtyServerConfig};
//! use aplomb_hal_dynamixel::{BusConfig, DynamixelBus, table::Model};
//!
//! let server = PtyServer::spawn(Emulator::new(EmulatorConfig::new(&[1, 2], Model::XM430_W350)),
//!                               PtyServerConfig::default()).unwrap();
//! let mut config = BusConfig::new(server.path(), 1_000_000, &[1, 2], Model::XM430_W350);
//! config.reply_timeout = std::time::Duration::from_millis(50); // a pty on a busy machine
//! let mut bus = DynamixelBus::open(config).unwrap();
//! bus.set_torque(true).unwrap();
//! bus.write_targets(&[ServoCommand::position(0.5), ServoCommand::position(-0.5)]).unwrap();
//! let mut readings: [ServoReading; 2] = [Err(ErrorKind::NoResponse); 2];
//! bus.read_states(&mut readings).unwrap();
//! let state = readings[0].unwrap();
//! assert!(state.torque_enabled && state.fault.is_empty());
//! assert!(state.position.abs() < 0.51); // joint zero is pulse 2048, where the servo started
//! # }
//! ```

#![deny(missing_docs)]

pub mod bus;
pub mod contact_board;
#[cfg(feature = "emulator")]
pub mod emulator;
mod error;
pub mod latency;
pub mod link;
pub mod multibus;
pub mod opencr;
pub mod protocol;
pub mod table;
pub mod transport;

pub use bus::{
    BusConfig, Calibration, DynamixelBus, ReadMode, RebootReport, ServoConfig, ServoSetUp, SetUpReport, StateBlock,
};
pub use contact_board::{BoardContact, BoardReading, ContactBoard};
pub use error::{fault_flags, Error};
pub use latency::{LatencyOutcome, LatencyTimer};
pub use link::{Link, LinkConfig, LinkStats, SlotResult};
pub use multibus::MultiBus;
pub use opencr::{ImuReading, ImuSample, OpenCrConfig};
pub use transport::{SerialTransport, Transport};

/// The serial-port crate, for port listing by callers.
pub use serialport;
