//! Errors of the Feetech backend, each naming the port and, where it applies, the servo.

use std::sync::Arc;

use aplomb_hal::ErrorKind;

/// What went wrong on a Feetech bus.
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
    /// A reply arrived with a bad checksum.
    #[error("{port}: servo {id}: reply has a bad checksum")]
    Checksum {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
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
        /// Model number found (read little-endian).
        found: u16,
        /// Model number configured.
        expected: u16,
    },
    /// A register written during set-up does not read back as written.
    #[error("{port}: servo {id}: register {address} reads {found} after writing {written}")]
    NotWritten {
        /// The port path.
        port: Arc<str>,
        /// The servo id.
        id: u8,
        /// The register address.
        address: u8,
        /// Value written.
        written: u16,
        /// Value read back.
        found: u16,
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
}

impl aplomb_hal::Error for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Error::Open { .. } | Error::Io { .. } => ErrorKind::Bus,
            Error::NoResponse { .. } => ErrorKind::NoResponse,
            Error::Timeout { .. } => ErrorKind::Timeout,
            Error::Checksum { .. } => ErrorKind::Checksum,
            Error::Protocol { .. } | Error::ModelMismatch { .. } | Error::NotWritten { .. } => ErrorKind::Protocol,
            Error::Config { .. } | Error::UnknownServo { .. } => ErrorKind::Other,
        }
    }
}
