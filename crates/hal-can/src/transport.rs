//! The transport seam: anything that sends and receives classic CAN frames.
//!
//! Two transports ship: [`SlcanTransport`](crate::slcan::SlcanTransport) (a Lawicel-ASCII USB
//! adapter such as CANable, or the emulator's pseudo-terminal) and, on Linux with the
//! `socketcan` feature, [`SocketCanTransport`](crate::socketcan::SocketCanTransport). A third
//! (gs_usb / candleLight) implements [`CanTransport`] and nothing else changes.

use std::time::Duration;

use crate::frame::CanFrame;

/// Why a transport failed. Every variant is a bus-level failure ([`aplomb_hal::ErrorKind::Bus`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// Opening the interface or port failed.
    #[error("cannot open CAN interface {interface}: {source}")]
    Open {
        /// The interface name or port path.
        interface: String,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Reading or writing failed after opening.
    #[error("CAN interface I/O failed while {doing}: {source}")]
    Io {
        /// `"sending a frame"`, `"receiving"`, …
        doing: &'static str,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// The slcan adapter answered a set-up command with BEL (error) or not at all.
    #[error("slcan adapter refused command {command:?} ({reason})")]
    Refused {
        /// The command as sent, without CR (`"S8"`, `"O"`).
        command: &'static str,
        /// `"BEL"` or `"no answer"`.
        reason: &'static str,
    },
    /// The configured bitrate has no code in the adapter's table.
    #[error("slcan has no bitrate code for {bitrate} bit/s (S7 is configured as {s7} bit/s)")]
    Bitrate {
        /// Requested bitrate in bit/s.
        bitrate: u32,
        /// What S7 means for this adapter.
        s7: u32,
    },
    /// The frame cannot be sent on this transport (e.g. the interface rejects its id).
    #[error("frame {0:?} cannot be sent on this transport")]
    Unsendable(CanFrame),
    /// The CAN controller is bus-off and no restart has brought it back yet.
    #[error("{}", bus_off_message(interface, *automatic_restart))]
    BusOff {
        /// The interface name.
        interface: std::sync::Arc<str>,
        /// Whether the interface has `restart-ms` set.
        automatic_restart: bool,
    },
    /// The interface's transmit queue stayed full (`ENOBUFS`).
    #[error(
        "CAN interface {interface}: transmit queue full (ENOBUFS) for 5 ms; raise it with \
         `ip link set {interface} txqueuelen 1000`, or check that the bus is acknowledging frames"
    )]
    QueueFull {
        /// The interface name.
        interface: std::sync::Arc<str>,
    },
}

fn bus_off_message(interface: &str, automatic_restart: bool) -> String {
    if automatic_restart {
        format!("CAN interface {interface} is bus-off; the kernel restarts it after its restart-ms")
    } else {
        format!(
            "CAN interface {interface} is bus-off and could not be restarted from here (that needs \
             CAP_NET_ADMIN): let the kernel restart it with `ip link set {interface} type can restart-ms 100`, \
             and check the wiring, the termination and the bitrate"
        )
    }
}

/// Sends and receives CAN frames.
///
/// Neither method allocates. `receive` returns `Ok(None)` when no frame arrived within
/// `timeout` (a zero timeout polls).
pub trait CanTransport {
    /// Queues one frame for transmission.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;
    /// The next received frame, waiting at most `timeout`.
    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError>;
}

impl<T: CanTransport + ?Sized> CanTransport for &mut T {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        T::send(self, frame)
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        T::receive(self, timeout)
    }
}

impl<T: CanTransport + ?Sized> CanTransport for Box<T> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        T::send(self, frame)
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        T::receive(self, timeout)
    }
}

/// One of the transports this crate ships, chosen by configuration
/// ([`InterfaceConfig`](crate::config::InterfaceConfig)).
// The slcan variant holds its receive buffer inline: one value per bus, made once, so the
// size difference costs nothing and boxing would add an indirection per frame.
#[allow(clippy::large_enum_variant)]
pub enum AnyTransport {
    /// An slcan adapter on a serial port.
    Slcan(crate::slcan::SlcanTransport),
    /// A Linux SocketCAN interface.
    #[cfg(all(feature = "socketcan", target_os = "linux"))]
    SocketCan(crate::socketcan::SocketCanTransport),
}

impl AnyTransport {
    /// Opens the interface `interface` describes, at `bitrate` (the slcan set-up sets it; a
    /// SocketCAN interface must already run at it).
    pub fn open(interface: &crate::config::InterfaceConfig, bitrate: u32) -> Result<Self, TransportError> {
        use crate::config::InterfaceConfig;
        match interface {
            InterfaceConfig::Slcan { .. } | InterfaceConfig::SlcanFd { .. } => {
                let slcan = interface.slcan(bitrate).expect("an slcan interface");
                Ok(AnyTransport::Slcan(crate::slcan::SlcanTransport::open(&slcan)?))
            }
            #[cfg(all(feature = "socketcan", target_os = "linux"))]
            InterfaceConfig::Socketcan { interface: name } | InterfaceConfig::SocketcanFd { interface: name, .. } => {
                let (data_bitrate, _) = interface.fd().unwrap_or((bitrate, false));
                Ok(AnyTransport::SocketCan(crate::socketcan::SocketCanTransport::open(name, bitrate, data_bitrate)?))
            }
            #[cfg(not(all(feature = "socketcan", target_os = "linux")))]
            InterfaceConfig::Socketcan { interface: name } | InterfaceConfig::SocketcanFd { interface: name, .. } => {
                Err(TransportError::Open {
                    interface: name.clone(),
                    source: std::io::Error::other(
                        "SocketCAN needs Linux and the `socketcan` feature of aplomb-hal-can",
                    ),
                })
            }
        }
    }
}

impl CanTransport for AnyTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        match self {
            AnyTransport::Slcan(t) => t.send(frame),
            #[cfg(all(feature = "socketcan", target_os = "linux"))]
            AnyTransport::SocketCan(t) => t.send(frame),
        }
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        match self {
            AnyTransport::Slcan(t) => t.receive(timeout),
            #[cfg(all(feature = "socketcan", target_os = "linux"))]
            AnyTransport::SocketCan(t) => t.receive(timeout),
        }
    }
}
