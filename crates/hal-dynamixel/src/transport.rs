//! The byte pipe under a bus: a serial port, a pty, or a test double.

use std::io;
use std::os::fd::{AsFd, BorrowedFd, OwnedFd};
use std::path::Path;
use std::time::Duration;

use rustix::event::{PollFd, PollFlags, Timespec};
use rustix::fs::{FlockOperation, Mode, OFlags};
use rustix::termios::{self, ControlModes, OptionalActions, QueueSelector};

use crate::latency::{LatencyOutcome, LatencyTimer};

/// A half-duplex byte pipe. Implement it to run a [`Link`](crate::Link) over anything.
///
/// Implementations must not allocate in these methods on success or timeout.
pub trait Transport: Send {
    /// Sends every byte of `bytes`.
    fn send(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Waits at most `timeout` for bytes, then reads what is available into `buf`;
    /// `Ok(0)` when nothing arrived in time.
    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
    /// Drops every byte received and not yet read (a late reply of an earlier transaction).
    fn discard_input(&mut self) -> io::Result<()>;
}

/// A serial port (or pty) opened and configured with `rustix`: one owned descriptor, raw
/// 8N1 at any baud rate, exclusive (TIOCEXCL and an exclusive `flock`, as `serialport`
/// opens ports), read and written with `poll`/`read`/`write` so that timeouts have µs
/// resolution and neither a timeout nor an error allocates.
pub struct SerialTransport {
    fd: OwnedFd,
    latency: LatencyOutcome,
}

impl SerialTransport {
    /// Opens `path` at `baud`, 8N1, raw, exclusive. For a USB-serial adapter the latency
    /// timer is read from sysfs and lowered to 1 ms where the kernel lets this process write it
    /// (see [`LatencyTimer`]); the outcome is [`SerialTransport::latency`].
    pub fn open(path: &str, baud: u32) -> io::Result<Self> {
        Self::open_with(path, baud, &LatencyTimer::default())
    }

    /// [`SerialTransport::open`] with the latency timer looked up through `latency` (a sysfs
    /// root other than `/sys`, or no change).
    pub fn open_with(path: &str, baud: u32, latency: &LatencyTimer) -> io::Result<Self> {
        let fd =
            rustix::fs::open(path, OFlags::RDWR | OFlags::NOCTTY | OFlags::NONBLOCK | OFlags::CLOEXEC, Mode::empty())?;
        termios::ioctl_tiocexcl(&fd)?;
        rustix::fs::flock(&fd, FlockOperation::NonBlockingLockExclusive).map_err(|e| {
            io::Error::new(io::ErrorKind::ResourceBusy, format!("another process holds the port ({e})"))
        })?;
        let mut settings = termios::tcgetattr(&fd)?;
        settings.make_raw();
        settings.control_modes |= ControlModes::CREAD | ControlModes::CLOCAL | ControlModes::CS8;
        settings.control_modes -= ControlModes::CSTOPB | ControlModes::PARENB | ControlModes::CRTSCTS;
        settings.set_speed(baud)?;
        termios::tcsetattr(&fd, OptionalActions::Now, &settings)?;
        let outcome = latency.apply(Path::new(path), baud);
        Ok(Self { fd, latency: outcome })
    }

    /// The port's descriptor, for settings this type does not cover.
    pub fn fd(&self) -> BorrowedFd<'_> {
        self.fd.as_fd()
    }

    /// What was found (and done) about the adapter's latency timer when the port was opened.
    pub fn latency(&self) -> &LatencyOutcome {
        &self.latency
    }

    /// Changes the baud rate.
    pub fn set_baud_rate(&mut self, baud: u32) -> io::Result<()> {
        let mut settings = termios::tcgetattr(&self.fd)?;
        settings.set_speed(baud)?;
        termios::tcsetattr(&self.fd, OptionalActions::Now, &settings)?;
        Ok(())
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, mut bytes: &[u8]) -> io::Result<()> {
        while !bytes.is_empty() {
            match rustix::io::write(&self.fd, bytes) {
                Ok(n) => bytes = &bytes[n..],
                Err(rustix::io::Errno::INTR) => {}
                Err(rustix::io::Errno::AGAIN) => {
                    poll(self.fd.as_fd(), PollFlags::OUT, Duration::from_millis(100))?;
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if !poll(self.fd.as_fd(), PollFlags::IN, timeout)? {
            return Ok(0);
        }
        loop {
            match rustix::io::read(&self.fd, &mut *buf) {
                Ok(n) => return Ok(n),
                Err(rustix::io::Errno::INTR) => {}
                Err(rustix::io::Errno::AGAIN) => return Ok(0),
                Err(e) => return Err(e.into()),
            }
        }
    }

    fn discard_input(&mut self) -> io::Result<()> {
        termios::tcflush(&self.fd, QueueSelector::IFlush)?;
        Ok(())
    }
}

/// `true` when `fd` has `events` within `timeout` (µs resolution: `ppoll` on Linux).
fn poll(fd: BorrowedFd<'_>, events: PollFlags, timeout: Duration) -> io::Result<bool> {
    let ts = Timespec { tv_sec: timeout.as_secs() as _, tv_nsec: timeout.subsec_nanos() as _ };
    let mut fds = [PollFd::from_borrowed_fd(fd, events)];
    loop {
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(n) => {
                let revents = fds[0].revents();
                if n > 0 && revents.intersects(PollFlags::ERR | PollFlags::NVAL) && !revents.intersects(events) {
                    return Err(io::Error::from(io::ErrorKind::BrokenPipe));
                }
                return Ok(n > 0 && revents.intersects(events));
            }
            Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(e.into()),
        }
    }
}
