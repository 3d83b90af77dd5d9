//! The servo-bus boundary of aplomb.
//!
//! `aplomb-hal` is the one trait every servo backend implements (the in-process simulator,
//! Dynamixel Protocol 2.0, MIT-mode CAN) and every controller calls. It is shaped like
//! embedded-hal: it does I/O only, it has few required methods, every method is fallible,
//! and every error maps onto a small, non-exhaustive [`ErrorKind`].
//!
//! It is **not** a joint abstraction: it knows servo ids, not joint names. The joint ↔ servo
//! map with calibration lives in the controller. Everything crossing this boundary is in SI
//! units: rad, rad/s, N·m, A, V, °C, s. Raw registers, ticks and counts stay inside a backend.
//!
//! # For controller authors
//!
//! One cycle is one group read and one group write per bus, never one servo at a time:
//!
//! ```
//! use aplomb_hal::{ServoBus, ServoCommand, ServoReading, ErrorKind};
//!
//! fn one_cycle<B: ServoBus>(bus: &mut B, readings: &mut [ServoReading], targets: &[ServoCommand])
//!     -> Result<usize, B::Error>
//! {
//!     bus.read_states(readings)?;                 // bus-level failure → Err
//!     let mut faulted = 0;
//!     for reading in readings.iter() {
//!         match reading {
//!             Ok(state) if state.fault.is_empty() => {}  // fresh data
//!             Ok(_) => faulted += 1,                      // data valid, but the servo reports a fault
//!             Err(ErrorKind::NoResponse) | Err(_) => faulted += 1, // no valid data from this servo
//!         }
//!     }
//!     bus.write_targets(targets)?;
//!     Ok(faulted)
//! }
//! ```
//!
//! - `readings[k]` and `targets[k]` belong to `bus.servo_ids()[k]`; the order never changes.
//! - A per-servo failure is an `Err(kind)` in that servo's slot; the other slots keep their
//!   fresh data. A slot is never left holding a previous cycle's value: a backend that could
//!   not read a servo writes an error into its slot.
//! - `Ok(state)` with a non-empty [`FaultFlags`] means the data is fresh but the servo reports
//!   a hardware fault (overload, overheating, …); it is the controller's policy that decides.
//! - `Err` from a method means the whole transaction failed (port closed, bus off).
//!
//! # For backend authors
//!
//! - Implement [`ErrorType`], [`ServoBus`] and, where the hardware reports contacts (foot
//!   pressure boards, a simulator), [`ContactSource`]. Configuration is your constructor.
//! - Convert units at the boundary: positions are joint-side radians after the servo's own
//!   calibration (zero offset, direction, gear ratio), which the backend owns.
//! - Never allocate in [`ServoBus::read_states`] or [`ServoBus::write_targets`]: size buffers
//!   in the constructor.
//! - Emulate what the hardware lacks rather than answering "unsupported": a bus without a
//!   velocity limit clamps in software, one without a reboot instruction disables and
//!   re-enables.
//! - Map every error onto an [`ErrorKind`] so that controllers can act without knowing you.

#![deny(missing_docs)]

use core::fmt;

/// A servo's id on its bus (Dynamixel 0–252, CAN 11-bit ids).
pub type ServoId = u16;

/// Hardware fault flags reported by a servo, as a bit set.
///
/// The bits are the union of what Dynamixel's Hardware Error Status and the MIT-mode CAN
/// motors' error states report.
#[derive(Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct FaultFlags(pub u16);

impl FaultFlags {
    /// No fault.
    pub const NONE: Self = Self(0);
    /// Input voltage out of range (over- or under-voltage).
    pub const INPUT_VOLTAGE: Self = Self(1 << 0);
    /// Over-temperature (driver or motor).
    pub const OVERHEAT: Self = Self(1 << 2);
    /// Motor encoder or position sensor error.
    pub const ENCODER: Self = Self(1 << 3);
    /// Electrical shock, short circuit or over-current.
    pub const ELECTRICAL: Self = Self(1 << 4);
    /// Sustained load beyond the servo's capacity.
    pub const OVERLOAD: Self = Self(1 << 5);
    /// The servo lost communication with the host (its own watchdog tripped).
    pub const COMM_LOST: Self = Self(1 << 8);
    /// The servo reports an error this set has no bit for.
    pub const OTHER: Self = Self(1 << 15);

    /// `true` when no bit is set.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// `true` when every bit of `other` is set in `self`.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }
    /// The union of both sets.
    pub const fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
    /// The names of the set bits, for reports.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        const NAMES: [(FaultFlags, &str); 7] = [
            (FaultFlags::INPUT_VOLTAGE, "input-voltage"),
            (FaultFlags::OVERHEAT, "overheat"),
            (FaultFlags::ENCODER, "encoder"),
            (FaultFlags::ELECTRICAL, "electrical"),
            (FaultFlags::OVERLOAD, "overload"),
            (FaultFlags::COMM_LOST, "comm-lost"),
            (FaultFlags::OTHER, "other"),
        ];
        NAMES.into_iter().filter(move |(flag, _)| self.contains(*flag)).map(|(_, name)| name)
    }
}

impl core::ops::BitOr for FaultFlags {
    type Output = Self;
    fn bitor(self, rhs: Self) -> Self {
        self.union(rhs)
    }
}

impl core::ops::BitOrAssign for FaultFlags {
    fn bitor_assign(&mut self, rhs: Self) {
        *self = self.union(rhs);
    }
}

impl fmt::Debug for FaultFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FaultFlags(")?;
        let mut first = true;
        for name in self.names() {
            if !first {
                write!(f, "|")?;
            }
            write!(f, "{name}")?;
            first = false;
        }
        if first {
            write!(f, "none")?;
        }
        write!(f, ")")
    }
}

impl fmt::Display for FaultFlags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// What went wrong, in terms a controller can act on without knowing the backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// A reply started but did not complete in time.
    Timeout,
    /// The servo did not answer at all.
    NoResponse,
    /// A reply arrived with a bad checksum or CRC.
    Checksum,
    /// The servo answered with an error status; the flags say which hardware fault, if any.
    ServoFault(FaultFlags),
    /// The bus itself failed: port closed, adapter error, bus-off.
    Bus,
    /// A reply that parses but makes no sense (wrong id, wrong length, out-of-range value).
    Protocol,
    /// Anything else.
    Other,
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ErrorKind::Timeout => write!(f, "timeout"),
            ErrorKind::NoResponse => write!(f, "no response"),
            ErrorKind::Checksum => write!(f, "checksum error"),
            ErrorKind::ServoFault(flags) => write!(f, "servo fault {flags}"),
            ErrorKind::Bus => write!(f, "bus error"),
            ErrorKind::Protocol => write!(f, "protocol error"),
            ErrorKind::Other => write!(f, "other error"),
        }
    }
}

/// A backend's error type: anything that maps onto an [`ErrorKind`].
pub trait Error: fmt::Debug + fmt::Display {
    /// The kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

impl std::error::Error for ErrorKind {}

/// Associates a backend with its error type.
pub trait ErrorType {
    /// The error type of every fallible method.
    type Error: Error;
}

/// The state of one servo as read in one group read, in SI units, joint side.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoState {
    /// Position in rad, after the backend's calibration.
    pub position: f64,
    /// Velocity in rad/s.
    pub velocity: f64,
    /// Output torque in N·m, estimated from load or current where the servo reports one.
    pub torque: Option<f64>,
    /// Motor current in A, where the servo reports it.
    pub current: Option<f64>,
    /// Temperature in °C, where the servo reports it.
    pub temperature: Option<f64>,
    /// Input voltage in V, where the servo reports it.
    pub voltage: Option<f64>,
    /// Hardware fault flags; empty when the servo is healthy.
    pub fault: FaultFlags,
    /// Torque enabled, as the servo reports it (or as last commanded, if it cannot report).
    pub torque_enabled: bool,
}

/// The result of reading one servo: fresh state, or why there is none.
pub type ServoReading = Result<ServoState, ErrorKind>;

/// One servo's target for one group write, in SI units, joint side.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ServoCommand {
    /// Goal position in rad.
    pub position: f64,
    /// Maximum speed towards the goal in rad/s; `None` keeps the servo's setting.
    pub velocity_limit: Option<f64>,
    /// Maximum output torque in N·m; `None` keeps the servo's setting.
    pub torque_limit: Option<f64>,
}

impl ServoCommand {
    /// A plain position target.
    pub const fn position(position: f64) -> Self {
        Self { position, velocity_limit: None, torque_limit: None }
    }
}

/// What a ping returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServoInfo {
    /// The servo's id.
    pub id: ServoId,
    /// The model number as the servo reports it.
    pub model: u16,
    /// Firmware version.
    pub firmware: u8,
}

/// A group of servos on one bus (a serial port, a CAN interface, a simulator).
///
/// The servo order of [`servo_ids`](ServoBus::servo_ids) is the order of every slice the other
/// methods take.
pub trait ServoBus: ErrorType {
    /// The servos this bus drives, in slot order.
    fn servo_ids(&self) -> &[ServoId];

    /// Reads every servo's state in one group transaction.
    ///
    /// `out.len()` must equal `servo_ids().len()`. Each slot receives either fresh data or the
    /// reason there is none; a slot never keeps stale data.
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), Self::Error>;

    /// Writes every servo's target in one group transaction. `targets.len()` must equal
    /// `servo_ids().len()`. Servos whose torque is off ignore their target.
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), Self::Error>;

    /// Switches torque on or off for every servo of the bus.
    fn set_torque(&mut self, enable: bool) -> Result<(), Self::Error>;

    /// Asks one servo who it is.
    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, Self::Error>;

    /// Restarts one servo, clearing a latched hardware fault. Torque is off afterwards.
    fn reboot(&mut self, id: ServoId) -> Result<(), Self::Error>;

    /// Pings every id in `ids` and collects those that answer.
    fn scan(&mut self, ids: core::ops::RangeInclusive<ServoId>) -> Vec<ServoInfo> {
        ids.filter_map(|id| self.ping(id).ok()).collect()
    }
}

impl<T: ServoBus + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}

impl<T: ServoBus + ?Sized> ServoBus for &mut T {
    fn servo_ids(&self) -> &[ServoId] {
        T::servo_ids(self)
    }
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), Self::Error> {
        T::read_states(self, out)
    }
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), Self::Error> {
        T::write_targets(self, targets)
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), Self::Error> {
        T::set_torque(self, enable)
    }
    fn ping(&mut self, id: ServoId) -> Result<ServoInfo, Self::Error> {
        T::ping(self, id)
    }
    fn reboot(&mut self, id: ServoId) -> Result<(), Self::Error> {
        T::reboot(self, id)
    }
}

/// One measured ground contact.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// Contact point in m, in the world frame, or in the frame of sole `sole` when given.
    pub position: [f64; 3],
    /// Normal force in N (≥ 0); 0 where the sensor reports presence only.
    pub normal_force: f64,
    /// `Some(k)`: `position` is expressed in the body frame of the foot that carries the
    /// user's sole `k` (a foot-sensor board knows where its cells sit on the foot, not where
    /// the foot is); the user places it with its own estimate of that foot's pose. `None`:
    /// the world frame.
    pub sole: Option<u16>,
}

/// The most contacts one [`ContactSet`] holds.
pub const MAX_CONTACTS: usize = 64;

/// A fixed-capacity set of contacts, filled by a [`ContactSource`] without allocating.
#[derive(Clone, Debug)]
pub struct ContactSet {
    points: [Contact; MAX_CONTACTS],
    len: usize,
    /// Time of the measurement in s, on the source's clock.
    pub stamp: f64,
}

impl Default for ContactSet {
    fn default() -> Self {
        Self { points: [Contact::default(); MAX_CONTACTS], len: 0, stamp: 0.0 }
    }
}

impl ContactSet {
    /// Removes every contact.
    pub fn clear(&mut self) {
        self.len = 0;
    }
    /// Adds a contact; returns `false` (and drops nothing already held) when full.
    pub fn push(&mut self, contact: Contact) -> bool {
        if self.len == MAX_CONTACTS {
            return false;
        }
        self.points[self.len] = contact;
        self.len += 1;
        true
    }
    /// The contacts held.
    pub fn as_slice(&self) -> &[Contact] {
        &self.points[..self.len]
    }
    /// Number of contacts held.
    pub fn len(&self) -> usize {
        self.len
    }
    /// `true` when no contact is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// A device that measures ground contacts (foot pressure boards, a simulator).
pub trait ContactSource: ErrorType {
    /// Replaces `out` with the latest measured contacts, in the world frame of the robot
    /// (its support foot fixed) or in a sole's frame (see [`Contact::sole`]). `Ok(false)` when no new measurement is available.
    fn read_contacts(&mut self, out: &mut ContactSet) -> Result<bool, Self::Error>;
}

/// A source of time in s, monotonic. Backends and controllers take one so tests can mock it.
pub trait Clock {
    /// Seconds since an arbitrary, fixed origin.
    fn now(&self) -> f64;
}

/// The operating system's monotonic clock.
#[derive(Clone, Copy, Debug)]
pub struct SystemClock {
    origin: std::time::Instant,
}

impl Default for SystemClock {
    fn default() -> Self {
        Self { origin: std::time::Instant::now() }
    }
}

impl Clock for SystemClock {
    fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_flags_name_every_bit_they_hold() {
        let flags = FaultFlags::OVERLOAD | FaultFlags::OVERHEAT;
        assert_eq!(flags.names().collect::<Vec<_>>(), ["overheat", "overload"]);
        assert!(flags.contains(FaultFlags::OVERLOAD));
        assert!(!flags.contains(FaultFlags::ENCODER));
        assert_eq!(format!("{:?}", FaultFlags::NONE), "FaultFlags(none)");
    }

    #[test]
    fn contact_set_is_bounded_and_keeps_what_it_has() {
        let mut set = ContactSet::default();
        for i in 0..MAX_CONTACTS {
            assert!(set.push(Contact { position: [i as f64, 0.0, 0.0], normal_force: 1.0, sole: None }));
        }
        assert!(!set.push(Contact::default()));
        assert_eq!(set.len(), MAX_CONTACTS);
        assert_eq!(set.as_slice()[MAX_CONTACTS - 1].position[0], (MAX_CONTACTS - 1) as f64);
    }
}
