//! Errors of the Dynamixel backend, each naming the port and, where it applies, the servo.

use std::sync::Arc;

use aplomb_hal::{ErrorKind, FaultFlags};

/// What went wrong on a Dynamixel bus.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The port could not be opened or configured.
    #[error("{port}: cannot open: {source}")]
    Open {
        /// The port path.
        port: Arc<str>,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Reading or writing the port failed.
    #[error("{port}: i/o error: {source}")]
    Io {
        /// The port path.
        port: Arc<str>,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The servo did not answer.
    #[error("{port}: servo {id} did not answer")]
    NoResponse {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
    },
    /// A reply started but did not complete in time.
    #[error("{port}: servo {id}: reply incomplete at the timeout")]
    Timeout {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
    },
    /// A reply arrived with a bad CRC.
    #[error("{port}: servo {id}: reply has a bad CRC")]
    Checksum {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
    },
    /// The servo answered with an error number in its status.
    #[error("{port}: servo {id}: status error {number:#04x}{}", if *alert { " (hardware alert)" } else { "" })]
    Status {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
        /// The error number (bits 6–0 of ERR).
        number: u8,
        /// The Alert bit.
        alert: bool,
    },
    /// A reply that parses but does not fit the request.
    #[error("{port}: servo {id}: {what}")]
    Protocol {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
        /// What did not fit.
        what: &'static str,
    },
    /// The servo found is not the model configured.
    #[error("{port}: servo {id} reports model {found}, configured as {expected}")]
    ModelMismatch {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
        /// Model number found.
        found: u16,
        /// Model number configured.
        expected: u16,
    },
    /// Torque is on at start and the EEPROM holds other values than the bus needs: writing
    /// them needs torque off, which drops a standing robot.
    #[error("{port}: servo {id} has torque on and its EEPROM differs ({differences}): writing it needs torque off, which drops a standing robot; set the values by hand, or switch torque off at start (BusConfig::torque_off_at_start)")]
    TorqueOnMismatch {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
        /// What differs, register by register.
        differences: String,
    },
    /// A servo did not come back from its reboots without error.
    #[error("{port}: servo {id}: {tries} reboot(s) did not clear it: {reason}")]
    RebootFailed {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
        /// Reboots tried.
        tries: u32,
        /// The last attempt's failure.
        reason: String,
    },
    /// The configuration cannot work.
    #[error("{port}: configuration: {what}")]
    Config {
        /// The port path.
        port: Arc<str>,
        /// What is wrong.
        what: String,
    },
    /// The id is not one of this bus's servos.
    #[error("{port}: servo {id} is not on this bus")]
    UnknownServo {
        /// The port path.
        port: Arc<str>,
        /// The id asked for.
        id: u16,
    },
    /// A worker thread of a [`MultiBus`](crate::MultiBus) is gone.
    #[error("bus worker {index} stopped")]
    WorkerGone {
        /// The bus index.
        index: usize,
    },
}

impl aplomb_hal::Error for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Error::Open { .. } | Error::Io { .. } | Error::WorkerGone { .. } => ErrorKind::Bus,
            Error::NoResponse { .. } => ErrorKind::NoResponse,
            Error::Timeout { .. } => ErrorKind::Timeout,
            Error::Checksum { .. } => ErrorKind::Checksum,
            Error::Status { alert, .. } => {
                ErrorKind::ServoFault(if *alert { FaultFlags::OTHER } else { FaultFlags::NONE })
            }
            Error::Protocol { .. } | Error::ModelMismatch { .. } => ErrorKind::Protocol,
            Error::TorqueOnMismatch { .. } | Error::Config { .. } | Error::UnknownServo { .. } => ErrorKind::Other,
            Error::RebootFailed { .. } => ErrorKind::ServoFault(FaultFlags::OTHER),
        }
    }
}

/// The [`FaultFlags`] of a Hardware Error Status byte (same bit layout; bits this crate has
/// no flag for map to [`FaultFlags::OTHER`]).
pub fn fault_flags(hardware_error: u8) -> FaultFlags {
    let known = 0b0011_1101;
    let mut flags = FaultFlags((hardware_error & known) as u16);
    if hardware_error & !known != 0 {
        flags |= FaultFlags::OTHER;
    }
    flags
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::table::hw_error;

    #[test]
    fn hardware_error_bits_map_to_their_flags() {
        assert_eq!(fault_flags(hw_error::OVERLOAD), FaultFlags::OVERLOAD);
        assert_eq!(
            fault_flags(hw_error::OVERHEATING | hw_error::INPUT_VOLTAGE),
            FaultFlags::OVERHEAT | FaultFlags::INPUT_VOLTAGE
        );
        assert_eq!(fault_flags(hw_error::ENCODER), FaultFlags::ENCODER);
        assert_eq!(fault_flags(hw_error::ELECTRICAL_SHOCK), FaultFlags::ELECTRICAL);
        assert_eq!(fault_flags(0x02), FaultFlags::OTHER);
        assert!(fault_flags(0).is_empty());
    }
}
