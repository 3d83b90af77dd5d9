//! Linux SocketCAN (`can0`, …): error frames, error-passive and bus-off, restart, send pacing
//! and `ENOBUFS`, classic and CAN FD frames.
//!
//! Set the bitrate with the operating system (`ip link set can0 type can bitrate 1000000`, or
//! for CAN FD `… bitrate 1000000 dbitrate 5000000 fd on`);
//! [`CanBusConfig::bitrate`](crate::config::CanBusConfig::bitrate) must say the same, since
//! the bus-time budget and the send pacing are computed from it.
//!
//! # What the transport watches
//! The socket receives the kernel's error frames (`include/uapi/linux/can/error.h`): each is
//! counted by class, error-warning / error-passive / bus-off move [`BusState`], and the error
//! counters are kept when the driver reports them. A bus-off controller sends nothing, so
//! [`CanTransport::send`] then fails at once with [`TransportError::BusOff`] instead of
//! queueing frames. Recovery: with `restart-ms` set the kernel restarts the controller and
//! says so (`CAN_ERR_RESTARTED`); without it the transport asks for one restart through
//! netlink (`ip link set can0 type can restart`, which needs `CAP_NET_ADMIN`); when that is
//! refused the error names the setting that makes the kernel do it (can-utils issue 262):
//! `ip link set can0 type can restart-ms 100`.
//!
//! # Pacing and `ENOBUFS`
//! An interface queues at most `txqueuelen` frames (10 by default); a burst beyond that is
//! refused with `ENOBUFS` (python-can issue 2004). The transport keeps an estimate of the
//! frames still queued (each leaves after its worst-case wire time) and waits before a frame
//! that would make more than [`PACING_WINDOW`] of them; a frame refused all the same is
//! retried after one frame time until [`QUEUE_WAIT`] has passed, then
//! [`TransportError::QueueFull`] names `txqueuelen`. Six motors send six frames a cycle: no
//! wait at all.
//!
//! # Testing without a CAN socket
//! All of this runs over the [`CanSocketIo`] seam: [`KernelSocket`] is the real socket, and a
//! test injects a fake that plays error frames, a bus-off and a full queue.

use std::io;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::frame::{CanFrame, Stuffing};
use crate::transport::{CanTransport, TransportError};

/// What the socket delivered: a frame, or an error frame (`CAN_ERR_FLAG` set).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SocketFrame {
    /// A data or remote frame, classic or FD.
    Frame(CanFrame),
    /// An error frame: its class bits (`can_id & CAN_ERR_MASK`) and data.
    Error(ErrorFrame),
}

/// A kernel error frame (`include/uapi/linux/can/error.h`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ErrorFrame {
    /// The error classes, `can_id & CAN_ERR_MASK` (see [`error_class`]).
    pub class: u32,
    /// The error details: `data[1]` controller status, `data[2..4]` protocol error, `data[6]`
    /// / `data[7]` the TX / RX error counters (with [`error_class::CNT`]).
    pub data: [u8; 8],
}

/// Error classes of the error frame's id (`CAN_ERR_*` of `linux/can/error.h`).
pub mod error_class {
    /// TX timeout (by netdevice driver).
    pub const TX_TIMEOUT: u32 = 0x001;
    /// Lost arbitration.
    pub const LOSTARB: u32 = 0x002;
    /// Controller problems, details in `data[1]`.
    pub const CRTL: u32 = 0x004;
    /// Protocol violations, details in `data[2]`, `data[3]`.
    pub const PROT: u32 = 0x008;
    /// Transceiver status.
    pub const TRX: u32 = 0x010;
    /// No acknowledgement on transmission (nobody else on the bus, or it is unpowered).
    pub const ACK: u32 = 0x020;
    /// Bus off.
    pub const BUSOFF: u32 = 0x040;
    /// Bus error (may flood).
    pub const BUSERROR: u32 = 0x080;
    /// The controller restarted.
    pub const RESTARTED: u32 = 0x100;
    /// `data[6]` / `data[7]` hold the TX / RX error counters.
    pub const CNT: u32 = 0x200;
    /// All classes (the socket's error filter).
    pub const ALL: u32 = 0x1FFF_FFFF;
}

/// Controller status bits of an error frame's `data[1]` (`CAN_ERR_CRTL_*`).
pub mod controller_status {
    /// RX buffer overflow.
    pub const RX_OVERFLOW: u8 = 0x01;
    /// TX buffer overflow.
    pub const TX_OVERFLOW: u8 = 0x02;
    /// Reached the warning level for RX errors (96).
    pub const RX_WARNING: u8 = 0x04;
    /// Reached the warning level for TX errors (96).
    pub const TX_WARNING: u8 = 0x08;
    /// Reached error-passive for RX (128).
    pub const RX_PASSIVE: u8 = 0x10;
    /// Reached error-passive for TX (128).
    pub const TX_PASSIVE: u8 = 0x20;
    /// Back to error-active.
    pub const ACTIVE: u8 = 0x40;
}

/// The CAN controller's fault-confinement state, as the error frames report it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BusState {
    /// Normal operation.
    #[default]
    ErrorActive,
    /// An error counter reached 96.
    ErrorWarning,
    /// An error counter reached 128: the controller may only send passive error flags.
    ErrorPassive,
    /// The TX error counter passed 255: the controller has left the bus.
    BusOff,
}

/// The socket the transport runs over. Implemented by [`KernelSocket`]; tests inject a fake.
pub trait CanSocketIo {
    /// Queues one frame. An `ENOBUFS` error means the interface's queue is full.
    fn write(&mut self, frame: &CanFrame) -> io::Result<()>;
    /// The next frame or error frame, waiting at most `timeout` (zero polls).
    fn read(&mut self, timeout: Duration) -> io::Result<Option<SocketFrame>>;
    /// Asks the kernel to restart a bus-off controller (netlink; needs `CAP_NET_ADMIN`).
    fn restart(&mut self) -> io::Result<()>;
    /// The interface's automatic restart delay `restart-ms` (0 or `None`: no automatic restart).
    fn restart_ms(&mut self) -> io::Result<Option<u32>>;
}

/// Frames the transport lets be queued at once: below the default `txqueuelen` of 10.
pub const PACING_WINDOW: usize = 8;
/// How long a frame refused with `ENOBUFS` is retried before the send fails.
pub const QUEUE_WAIT: Duration = Duration::from_millis(5);

/// What the transport counted, for reports outside the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SocketCanStats {
    /// The controller state now.
    pub state: BusState,
    /// Error frames received.
    pub error_frames: u64,
    /// Entries into error-warning.
    pub warnings: u64,
    /// Entries into error-passive.
    pub passive: u64,
    /// Bus-off events.
    pub bus_off: u64,
    /// Restarts the kernel reported (`CAN_ERR_RESTARTED`).
    pub restarts: u64,
    /// Restarts this transport asked for.
    pub restart_requests: u64,
    /// Restarts refused (no `CAP_NET_ADMIN`, or `restart-ms` already set).
    pub restart_refusals: u64,
    /// Error frames of class ACK (no other node acknowledged: motors unpowered, bus open).
    pub no_ack: u64,
    /// Error frames of class PROT or BUSERROR.
    pub protocol: u64,
    /// Error frames of class LOSTARB.
    pub lost_arbitration: u64,
    /// Controller RX / TX overflows.
    pub overflows: u64,
    /// The last TX / RX error counters reported.
    pub tx_errors: u8,
    /// See `tx_errors`.
    pub rx_errors: u8,
    /// Sends refused with `ENOBUFS` (each then retried).
    pub enobufs: u64,
    /// Sends that waited for the queue to drain.
    pub paced: u64,
    /// Sends refused because the controller was bus-off.
    pub refused_bus_off: u64,
}

/// How many received frames the transport holds while it looks for error frames in `send`.
const HELD: usize = 16;

/// A SocketCAN interface with error tracking and paced sends, over any [`CanSocketIo`].
pub struct SocketCanTransport<S: CanSocketIo = KernelSocket> {
    socket: S,
    interface: Arc<str>,
    bitrate: u32,
    data_bitrate: u32,
    stats: SocketCanStats,
    /// When the frames queued so far will all have left, by the wire-time estimate.
    busy_until: Instant,
    /// Frames received while `send` looked for a restart, handed out by `receive` first.
    held: [CanFrame; HELD],
    held_start: usize,
    held_len: usize,
    /// Whether a restart was asked for in the current bus-off.
    restart_asked: bool,
    /// Whether the interface restarts by itself (`restart-ms`), read once per bus-off.
    automatic_restart: Option<bool>,
}

impl SocketCanTransport<KernelSocket> {
    /// Opens interface `interface` (`"can0"`) running at `bitrate` bit/s (and, for CAN FD,
    /// `data_bitrate`; otherwise pass `bitrate`), with every error class subscribed.
    pub fn open(interface: &str, bitrate: u32, data_bitrate: u32) -> Result<Self, TransportError> {
        let socket = KernelSocket::open(interface)?;
        Ok(Self::with_socket(socket, interface, bitrate, data_bitrate))
    }
}

impl<S: CanSocketIo> SocketCanTransport<S> {
    /// A transport over an opened socket.
    pub fn with_socket(socket: S, interface: &str, bitrate: u32, data_bitrate: u32) -> Self {
        Self {
            socket,
            interface: interface.into(),
            bitrate: bitrate.max(1),
            data_bitrate: data_bitrate.max(1),
            stats: SocketCanStats::default(),
            busy_until: Instant::now(),
            held: [CanFrame::default(); HELD],
            held_start: 0,
            held_len: 0,
            restart_asked: false,
            automatic_restart: None,
        }
    }

    /// What the transport counted so far, and the controller state.
    pub fn stats(&self) -> SocketCanStats {
        self.stats
    }

    /// The socket, e.g. for a test's fake.
    pub fn socket(&self) -> &S {
        &self.socket
    }

    /// Updates the state and counters from one error frame.
    fn on_error(&mut self, error: &ErrorFrame) {
        use controller_status as cs;
        use error_class as ec;
        let s = &mut self.stats;
        s.error_frames += 1;
        let before = s.state;
        if error.class & ec::CNT != 0 {
            (s.tx_errors, s.rx_errors) = (error.data[6], error.data[7]);
        }
        if error.class & ec::ACK != 0 {
            s.no_ack += 1;
        }
        if error.class & (ec::PROT | ec::BUSERROR) != 0 {
            s.protocol += 1;
        }
        if error.class & ec::LOSTARB != 0 {
            s.lost_arbitration += 1;
        }
        let mut state = before;
        if error.class & ec::CRTL != 0 {
            let status = error.data[1];
            if status & (cs::RX_OVERFLOW | cs::TX_OVERFLOW) != 0 {
                s.overflows += 1;
            }
            if status & (cs::RX_PASSIVE | cs::TX_PASSIVE) != 0 {
                state = state.max(BusState::ErrorPassive);
            } else if status & (cs::RX_WARNING | cs::TX_WARNING) != 0 {
                state = state.max(BusState::ErrorWarning);
            }
            if status & cs::ACTIVE != 0 && state != BusState::BusOff {
                state = BusState::ErrorActive;
            }
        }
        if error.class & ec::BUSOFF != 0 {
            state = BusState::BusOff;
        }
        if error.class & ec::RESTARTED != 0 {
            state = BusState::ErrorActive;
            s.restarts += 1;
        }
        if state != before {
            match state {
                BusState::ErrorWarning => s.warnings += 1,
                BusState::ErrorPassive => s.passive += 1,
                BusState::BusOff => {
                    s.bus_off += 1;
                    self.restart_asked = false;
                    self.automatic_restart = None;
                }
                BusState::ErrorActive => {}
            }
        }
        s.state = state;
    }

    /// Reads the socket within `timeout`: data frames are returned, error frames consumed.
    fn read_socket(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.socket.read(left) {
                Ok(Some(SocketFrame::Frame(frame))) => {
                    // Frames arrive: whatever the driver said, the controller is on the bus.
                    if self.stats.state == BusState::BusOff {
                        self.stats.state = BusState::ErrorActive;
                    }
                    return Ok(Some(frame));
                }
                Ok(Some(SocketFrame::Error(error))) => self.on_error(&error),
                Ok(None) => return Ok(None),
                Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock) => return Ok(None),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(source) => return Err(TransportError::Io { doing: "receiving a CAN frame", source }),
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn hold(&mut self, frame: CanFrame) {
        if self.held_len == HELD {
            // Full: the oldest goes (it is a late reply by now).
            self.held_start = (self.held_start + 1) % HELD;
            self.held_len -= 1;
        }
        self.held[(self.held_start + self.held_len) % HELD] = frame;
        self.held_len += 1;
    }

    /// While bus-off: looks for the kernel's restart, asks for one if nobody will.
    fn recover(&mut self) -> Result<(), TransportError> {
        while let Some(frame) = self.read_socket(Duration::ZERO)? {
            self.hold(frame);
        }
        if self.stats.state != BusState::BusOff {
            return Ok(());
        }
        let automatic = match self.automatic_restart {
            Some(automatic) => automatic,
            None => {
                let automatic = matches!(self.socket.restart_ms(), Ok(Some(ms)) if ms > 0);
                *self.automatic_restart.insert(automatic)
            }
        };
        if !automatic && !self.restart_asked {
            self.restart_asked = true;
            self.stats.restart_requests += 1;
            if self.socket.restart().is_err() {
                self.stats.restart_refusals += 1;
            }
            while let Some(frame) = self.read_socket(Duration::from_millis(1))? {
                self.hold(frame);
            }
            if self.stats.state != BusState::BusOff {
                return Ok(());
            }
        }
        self.stats.refused_bus_off += 1;
        Err(TransportError::BusOff { interface: self.interface.clone(), automatic_restart: automatic })
    }
}

fn is_enobufs(e: &io::Error) -> bool {
    e.raw_os_error() == Some(rustix::io::Errno::NOBUFS.raw_os_error())
}

impl<S: CanSocketIo> CanTransport for SocketCanTransport<S> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        if self.stats.state == BusState::BusOff {
            self.recover()?;
        }
        let frame_time = Duration::from_secs_f64(frame.wire_time(self.bitrate, self.data_bitrate, Stuffing::WorstCase));
        let now = Instant::now();
        self.busy_until = self.busy_until.max(now);
        // Pacing: at most PACING_WINDOW frames in the queue by the estimate.
        let queued = self.busy_until - now;
        let allowed = frame_time * (PACING_WINDOW as u32 - 1);
        if queued > allowed {
            self.stats.paced += 1;
            std::thread::sleep(queued - allowed);
        }
        let start = Instant::now();
        loop {
            match self.socket.write(frame) {
                Ok(()) => {
                    self.busy_until = self.busy_until.max(Instant::now()) + frame_time;
                    return Ok(());
                }
                Err(e) if is_enobufs(&e) => {
                    self.stats.enobufs += 1;
                    if start.elapsed() >= QUEUE_WAIT {
                        return Err(TransportError::QueueFull { interface: self.interface.clone() });
                    }
                    std::thread::sleep(frame_time);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(source) => {
                    // A driver may refuse sends of a bus-off controller before its error frame
                    // is read: look for one before reporting the I/O error.
                    while let Some(frame) = self.read_socket(Duration::ZERO)? {
                        self.hold(frame);
                    }
                    if self.stats.state == BusState::BusOff {
                        return self.recover();
                    }
                    return Err(TransportError::Io { doing: "sending a CAN frame", source });
                }
            }
        }
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        if self.held_len > 0 {
            let frame = self.held[self.held_start];
            self.held_start = (self.held_start + 1) % HELD;
            self.held_len -= 1;
            return Ok(Some(frame));
        }
        self.read_socket(timeout)
    }
}

/// The kernel's raw CAN socket (`socketcan::CanFdSocket`: classic and FD frames), with every
/// error class subscribed, and the interface's netlink control for restarts.
pub struct KernelSocket {
    socket: socketcan::CanFdSocket,
    interface: String,
}

impl KernelSocket {
    /// Opens `interface` and subscribes to its error frames.
    pub fn open(interface: &str) -> Result<Self, TransportError> {
        use socketcan::{Socket, SocketOptions};
        let fail = |source: io::Error| TransportError::Open { interface: interface.into(), source };
        let socket = socketcan::CanFdSocket::open(interface).map_err(fail)?;
        socket.set_error_filter(error_class::ALL).map_err(fail)?;
        Ok(Self { socket, interface: interface.into() })
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanAnyFrame> {
    use socketcan::{EmbeddedFrame, ExtendedId, Id, StandardId};
    let id: Id = if frame.is_extended() {
        ExtendedId::new(frame.id())?.into()
    } else {
        StandardId::new(frame.id() as u16)?.into()
    };
    Some(if frame.is_fd() {
        let mut fd = socketcan::CanFdFrame::new(id, frame.data())?;
        fd.set_brs(frame.is_brs());
        socketcan::CanAnyFrame::Fd(fd)
    } else if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, frame.len())?.into()
    } else {
        socketcan::CanFrame::new(id, frame.data())?.into()
    })
}

fn from_socketcan(frame: &socketcan::CanAnyFrame) -> Option<SocketFrame> {
    use socketcan::{EmbeddedFrame, Id};
    let id_of = |id: Id| match id {
        Id::Standard(id) => (id.as_raw() as u32, false),
        Id::Extended(id) => (id.as_raw(), true),
    };
    Some(match frame {
        socketcan::CanAnyFrame::Normal(f) => {
            let (id, extended) = id_of(f.id());
            SocketFrame::Frame(CanFrame::new(id, extended, false, f.data())?)
        }
        socketcan::CanAnyFrame::Remote(f) => {
            let (id, extended) = id_of(f.id());
            SocketFrame::Frame(CanFrame::remote(id, extended, f.dlc() as u8)?)
        }
        // FD frames longer than 8 bytes are not MIT-mode frames: `None`, skipped.
        socketcan::CanAnyFrame::Fd(f) => {
            let (id, extended) = id_of(f.id());
            SocketFrame::Frame(CanFrame::fd(id, extended, f.is_brs(), f.data())?)
        }
        socketcan::CanAnyFrame::Error(f) => {
            let mut data = [0u8; 8];
            let n = f.data().len().min(8);
            data[..n].copy_from_slice(&f.data()[..n]);
            SocketFrame::Error(ErrorFrame { class: f.error_bits(), data })
        }
    })
}

impl CanSocketIo for KernelSocket {
    fn write(&mut self, frame: &CanFrame) -> io::Result<()> {
        use socketcan::Socket;
        let out = to_socketcan(frame).ok_or_else(|| io::Error::from(io::ErrorKind::InvalidInput))?;
        self.socket.write_frame(&out)
    }

    fn read(&mut self, timeout: Duration) -> io::Result<Option<SocketFrame>> {
        use socketcan::Socket;
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.socket.read_frame_timeout(left.max(Duration::from_micros(1))) {
                Ok(frame) => match from_socketcan(&frame) {
                    Some(frame) => return Ok(Some(frame)),
                    None if Instant::now() < deadline => {}
                    None => return Ok(None),
                },
                Err(e) if matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock) => return Ok(None),
                Err(e) => return Err(e),
            }
        }
    }

    fn restart(&mut self) -> io::Result<()> {
        let iface = socketcan::CanInterface::open(&self.interface).map_err(io::Error::other)?;
        iface.restart().map_err(io::Error::other)
    }

    fn restart_ms(&mut self) -> io::Result<Option<u32>> {
        let iface = socketcan::CanInterface::open(&self.interface).map_err(io::Error::other)?;
        iface.restart_ms().map_err(io::Error::other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways_without_loss() {
        let frames = [
            CanFrame::standard(0x123, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            CanFrame::new(0x1234_5678, true, false, &[9]).unwrap(),
            CanFrame::remote(0x7FF, false, 8).unwrap(),
            CanFrame::fd(0x001, false, true, &[0xFF; 8]).unwrap(),
            CanFrame::fd(0x011, false, false, &[1, 2]).unwrap(),
        ];
        for frame in frames {
            assert_eq!(from_socketcan(&to_socketcan(&frame).unwrap()), Some(SocketFrame::Frame(frame)));
        }
        let error =
            socketcan::CanErrorFrame::new_error(error_class::BUSOFF | error_class::CNT, &[0, 0, 0, 0, 0, 0, 255, 3]);
        let any = socketcan::CanAnyFrame::Error(error.unwrap());
        let Some(SocketFrame::Error(e)) = from_socketcan(&any) else { panic!("not an error frame") };
        assert_eq!((e.class, e.data[6], e.data[7]), (error_class::BUSOFF | error_class::CNT, 255, 3));
    }

    #[test]
    fn opening_a_missing_interface_names_it() {
        match SocketCanTransport::open("aplomb-no-such-can", 1_000_000, 1_000_000) {
            Err(e) => assert!(e.to_string().contains("aplomb-no-such-can"), "{e}"),
            Ok(_) => panic!("an interface that does not exist opened"),
        }
    }
}

/// A SocketCAN interface in memory, for tests (feature `emulator`): a transmit queue of
/// `txqueuelen` frames that drains at the wire rate, MIT-mode motors that answer what reaches
/// the bus, and the kernel's fault handling — error frames, bus-off (the queue stops), the
/// automatic restart after `restart-ms` and the manual one (refused without `CAP_NET_ADMIN`,
/// and when `restart-ms` is set, as `drivers/net/can/dev/dev.c` does).
#[cfg(feature = "emulator")]
pub mod simulated {
    use std::collections::VecDeque;
    use std::io;
    use std::sync::{Arc, Mutex, MutexGuard};
    use std::time::{Duration, Instant};

    use super::{error_class, BusState, CanSocketIo, ErrorFrame, SocketFrame};
    use crate::config::MotorConfig;
    use crate::frame::{CanFrame, Stuffing};
    use crate::mit::{self, MitFrame, MitReply};
    use crate::motor::ReplyFormat;

    struct Motor {
        config: MotorConfig,
        enabled: bool,
        position: f64,
    }

    struct Sim {
        bitrate: u32,
        data_bitrate: u32,
        txqueuelen: usize,
        /// Frames queued, each with the time it leaves (once the bus is up).
        queue: VecDeque<CanFrame>,
        /// When the frame at the head of the queue has left.
        head_leaves: Option<Instant>,
        rx: VecDeque<SocketFrame>,
        motors: Vec<Motor>,
        state: BusState,
        bus_off_at: Option<Instant>,
        restart_ms: Option<u32>,
        may_restart: bool,
        /// Frames that reached the bus, and of them those queued before a bus-off.
        delivered: u64,
        fd_delivered: u64,
        stale: u64,
        queued_at_bus_off: u64,
    }

    impl Sim {
        fn frame_time(&self, frame: &CanFrame) -> Duration {
            Duration::from_secs_f64(frame.wire_time(self.bitrate, self.data_bitrate, Stuffing::None))
        }

        /// Moves time to `now`: the queue drains while the controller is on the bus, the
        /// kernel restarts a bus-off controller after `restart-ms`.
        fn run(&mut self, now: Instant) {
            if let (BusState::BusOff, Some(at), Some(ms)) = (self.state, self.bus_off_at, self.restart_ms) {
                if ms > 0 && now >= at + Duration::from_millis(ms as u64) {
                    self.restarted();
                }
            }
            if self.state == BusState::BusOff {
                return;
            }
            while let Some(frame) = self.queue.front().copied() {
                let leaves = *self.head_leaves.get_or_insert(now + self.frame_time(&frame));
                if leaves > now {
                    break;
                }
                self.queue.pop_front();
                self.head_leaves = self.queue.front().map(|f| leaves + self.frame_time(f));
                self.delivered += 1;
                self.fd_delivered += frame.is_fd() as u64;
                if self.queued_at_bus_off > 0 {
                    self.queued_at_bus_off -= 1;
                    self.stale += 1;
                }
                self.answer(&frame);
            }
        }

        fn restarted(&mut self) {
            self.state = BusState::ErrorActive;
            self.bus_off_at = None;
            self.head_leaves = None;
            self.rx.push_back(SocketFrame::Error(ErrorFrame { class: error_class::RESTARTED, data: [0; 8] }));
        }

        /// The addressed motor acts on a frame and answers it.
        fn answer(&mut self, frame: &CanFrame) {
            let data = frame.data();
            if frame.id() == mit::DAMIAO_PARAMETER_ID as u32 && data.len() == 8 {
                let id = u16::from_le_bytes([data[0], data[1]]);
                let Some(m) = self.motors.iter().find(|m| m.config.id == id) else { return };
                let r = m.config.ranges();
                let value = match data[3] {
                    mit::damiao::CTRL_MODE => mit::damiao::MIT_MODE.to_le_bytes(),
                    mit::damiao::PMAX => (r.position.max as f32).to_le_bytes(),
                    mit::damiao::VMAX => (r.velocity.max as f32).to_le_bytes(),
                    mit::damiao::TMAX => (r.torque.max as f32).to_le_bytes(),
                    _ => [data[4], data[5], data[6], data[7]],
                };
                let reply = mit::damiao_register_request(id, data[2], data[3], value);
                let reply = CanFrame::standard(m.config.reply_id(), &reply).expect("a standard id");
                self.rx.push_back(SocketFrame::Frame(reply.with_format(frame.is_fd(), frame.is_brs())));
                return;
            }
            let Some(m) = self.motors.iter_mut().find(|m| m.config.id as u32 == frame.id()) else { return };
            let ranges = m.config.ranges();
            match mit::decode_command(data, &ranges) {
                Ok(MitFrame::Enable) => m.enabled = true,
                Ok(MitFrame::Disable) => m.enabled = false,
                Ok(MitFrame::Command(c)) if m.enabled && c.kp > 0.0 => m.position = c.position,
                Ok(_) => {}
                Err(_) => return,
            }
            let reply = MitReply {
                motor_id: m.config.id as u8,
                state: Some(m.enabled as u8),
                position: m.position,
                temperature: Some(30.0),
                rotor_temperature: Some(30.0),
                error_code: Some(0),
                vbus_raw: Some(24),
                ..MitReply::default()
            };
            let format = m.config.reply_format();
            let (bytes, len) = mit::encode_reply(format, &ranges, &reply, format != ReplyFormat::MiniCheetah);
            let reply = CanFrame::standard(m.config.reply_id(), &bytes[..len]).expect("a standard id");
            self.rx.push_back(SocketFrame::Frame(reply.with_format(frame.is_fd(), frame.is_brs())));
        }
    }

    /// The socket side, handed to [`SocketCanTransport::with_socket`](super::SocketCanTransport::with_socket).
    pub struct SimulatedInterface(Arc<Mutex<Sim>>);

    /// The test's side: faults in, figures out.
    #[derive(Clone)]
    pub struct SimulatedHandle(Arc<Mutex<Sim>>);

    /// What happened on the simulated interface.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
    pub struct SimulatedFigures {
        /// Frames that reached the bus.
        pub delivered: u64,
        /// Of them, CAN FD frames.
        pub fd_delivered: u64,
        /// Of them, frames queued before a bus-off and sent after the restart (stale commands).
        pub stale: u64,
        /// Frames in the queue now.
        pub queued: usize,
    }

    fn lock(sim: &Mutex<Sim>) -> MutexGuard<'_, Sim> {
        sim.lock().unwrap_or_else(|e| e.into_inner())
    }

    impl SimulatedInterface {
        /// An interface at `bitrate` (data phase `data_bitrate`) with a queue of `txqueuelen`
        /// frames and `motors` on the bus; `restart_ms` as `ip link … restart-ms`, `may_restart`
        /// whether this process may restart it by netlink (`CAP_NET_ADMIN`).
        pub fn new(
            bitrate: u32,
            data_bitrate: u32,
            txqueuelen: usize,
            motors: &[MotorConfig],
            restart_ms: Option<u32>,
            may_restart: bool,
        ) -> (Self, SimulatedHandle) {
            let sim = Arc::new(Mutex::new(Sim {
                bitrate,
                data_bitrate,
                txqueuelen,
                // Sized once: a test counting allocations on its thread sees none from here.
                queue: VecDeque::with_capacity(txqueuelen.max(1)),
                head_leaves: None,
                rx: VecDeque::with_capacity(1024),
                motors: motors.iter().map(|m| Motor { config: m.clone(), enabled: false, position: 0.0 }).collect(),
                state: BusState::ErrorActive,
                bus_off_at: None,
                restart_ms,
                may_restart,
                delivered: 0,
                fd_delivered: 0,
                stale: 0,
                queued_at_bus_off: 0,
            }));
            (Self(sim.clone()), SimulatedHandle(sim))
        }
    }

    impl SimulatedHandle {
        /// The controller reports an error counter at `tx_errors` (≥ 96 warning, ≥ 128 passive).
        pub fn error_counters(&self, tx_errors: u8, rx_errors: u8) {
            use super::controller_status as cs;
            let mut sim = lock(&self.0);
            let status = match tx_errors.max(rx_errors) {
                128.. => cs::TX_PASSIVE,
                96.. => cs::TX_WARNING,
                _ => cs::ACTIVE,
            };
            let data = [0, status, 0, 0, 0, 0, tx_errors, rx_errors];
            sim.rx.push_back(SocketFrame::Error(ErrorFrame { class: error_class::CRTL | error_class::CNT, data }));
            if sim.state != BusState::BusOff {
                sim.state = match status {
                    cs::TX_PASSIVE => BusState::ErrorPassive,
                    cs::TX_WARNING => BusState::ErrorWarning,
                    _ => BusState::ErrorActive,
                };
            }
        }

        /// The controller goes bus-off now: the queue stops until a restart.
        pub fn bus_off(&self) {
            let mut sim = lock(&self.0);
            sim.run(Instant::now());
            sim.state = BusState::BusOff;
            sim.bus_off_at = Some(Instant::now());
            sim.queued_at_bus_off = sim.queue.len() as u64;
            let data = [0, 0, 0, 0, 0, 0, 255, 0];
            let class = error_class::BUSOFF | error_class::CNT;
            sim.rx.push_back(SocketFrame::Error(ErrorFrame { class, data }));
        }

        /// What happened so far.
        pub fn figures(&self) -> SimulatedFigures {
            let mut sim = lock(&self.0);
            sim.run(Instant::now());
            SimulatedFigures {
                delivered: sim.delivered,
                fd_delivered: sim.fd_delivered,
                stale: sim.stale,
                queued: sim.queue.len(),
            }
        }
    }

    impl CanSocketIo for SimulatedInterface {
        fn write(&mut self, frame: &CanFrame) -> io::Result<()> {
            let mut sim = lock(&self.0);
            sim.run(Instant::now());
            if sim.queue.len() >= sim.txqueuelen {
                return Err(io::Error::from_raw_os_error(rustix::io::Errno::NOBUFS.raw_os_error()));
            }
            sim.queue.push_back(*frame);
            Ok(())
        }

        fn read(&mut self, timeout: Duration) -> io::Result<Option<SocketFrame>> {
            let deadline = Instant::now() + timeout;
            loop {
                {
                    let mut sim = lock(&self.0);
                    sim.run(Instant::now());
                    if let Some(frame) = sim.rx.pop_front() {
                        return Ok(Some(frame));
                    }
                }
                let now = Instant::now();
                if now >= deadline {
                    return Ok(None);
                }
                std::thread::sleep((deadline - now).min(Duration::from_micros(50)));
            }
        }

        fn restart(&mut self) -> io::Result<()> {
            let mut sim = lock(&self.0);
            if sim.restart_ms.is_some_and(|ms| ms > 0) {
                return Err(io::Error::from_raw_os_error(rustix::io::Errno::INVAL.raw_os_error()));
            }
            if !sim.may_restart {
                return Err(io::Error::from_raw_os_error(rustix::io::Errno::PERM.raw_os_error()));
            }
            if sim.state != BusState::BusOff {
                return Err(io::Error::from_raw_os_error(rustix::io::Errno::BUSY.raw_os_error()));
            }
            sim.restarted();
            Ok(())
        }

        fn restart_ms(&mut self) -> io::Result<Option<u32>> {
            Ok(lock(&self.0).restart_ms)
        }
    }
}
