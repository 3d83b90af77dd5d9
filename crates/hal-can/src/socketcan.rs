//! Linux SocketCAN (`can0`, …) through the `socketcan` crate, kept thin: it cannot be tested on
//! a machine without CAN sockets, so it only converts frames and errors.
//!
//! Set the bitrate with the operating system (`ip link set can0 type can bitrate 1000000`);
//! [`CanBusConfig::bitrate`](crate::config::CanBusConfig::bitrate) must say the same, since
//! the bus-time budget is computed from it.

use std::time::Duration;

use socketcan::{CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, StandardId};

use crate::frame::CanFrame;
use crate::transport::{CanTransport, TransportError};

/// An open SocketCAN raw socket.
pub struct SocketCanTransport {
    socket: CanSocket,
}

impl SocketCanTransport {
    /// Opens interface `interface` (`"can0"`).
    pub fn open(interface: &str) -> Result<Self, TransportError> {
        let socket = CanSocket::open(interface)
            .map_err(|source| TransportError::Open { interface: interface.into(), source })?;
        Ok(Self { socket })
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<socketcan::CanFrame> {
    let id: Id = if frame.is_extended() {
        ExtendedId::new(frame.id())?.into()
    } else {
        StandardId::new(frame.id() as u16)?.into()
    };
    if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, frame.len())
    } else {
        socketcan::CanFrame::new(id, frame.data())
    }
}

fn from_socketcan(frame: &socketcan::CanFrame) -> Option<CanFrame> {
    let (id, extended) = match frame.id() {
        Id::Standard(id) => (id.as_raw() as u32, false),
        Id::Extended(id) => (id.as_raw(), true),
    };
    match frame {
        socketcan::CanFrame::Data(_) => CanFrame::new(id, extended, false, frame.data()),
        socketcan::CanFrame::Remote(_) => CanFrame::remote(id, extended, frame.dlc() as u8),
        socketcan::CanFrame::Error(_) => None,
    }
}

impl CanTransport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let out = to_socketcan(frame).ok_or(TransportError::Unsendable(*frame))?;
        self.socket.write_frame(&out).map_err(|source| TransportError::Io { doing: "sending a CAN frame", source })
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.socket.read_frame_timeout(left) {
                Ok(frame) => {
                    if let Some(frame) = from_socketcan(&frame) {
                        return Ok(Some(frame));
                    }
                    // An error frame: skip it (the error filter is off by default).
                }
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {
                    return Ok(None)
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => return Err(TransportError::Io { doing: "receiving a CAN frame", source }),
            }
            if std::time::Instant::now() >= deadline {
                return Ok(None);
            }
        }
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
        ];
        for frame in frames {
            assert_eq!(from_socketcan(&to_socketcan(&frame).unwrap()), Some(frame));
        }
    }

    #[test]
    fn opening_a_missing_interface_names_it() {
        match SocketCanTransport::open("aplomb-no-such-can") {
            Err(e) => assert!(e.to_string().contains("aplomb-no-such-can"), "{e}"),
            Ok(_) => panic!("an interface that does not exist opened"),
        }
    }
}
