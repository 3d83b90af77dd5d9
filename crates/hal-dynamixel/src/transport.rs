//! The byte pipe under a bus: a serial port, a pty, or a test double.

use std::io;
use std::os::fd::AsRawFd;
use std::time::Duration;

use serialport::{SerialPort, TTYPort};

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

/// A serial port (or pty) opened with `serialport`, read and written through its file
/// descriptor so that timeouts and errors never allocate.
pub struct SerialTransport {
    port: TTYPort,
}

impl SerialTransport {
    /// Opens `path` at `baud`, 8N1, raw, exclusive.
    pub fn open(path: &str, baud: u32) -> Result<Self, serialport::Error> {
        let port = serialport::new(path, baud).timeout(Duration::from_millis(100)).open_native()?;
        Ok(Self { port })
    }

    /// The port, for settings this type does not cover.
    pub fn port(&self) -> &TTYPort {
        &self.port
    }

    /// Changes the baud rate.
    pub fn set_baud_rate(&mut self, baud: u32) -> Result<(), serialport::Error> {
        self.port.set_baud_rate(baud)
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, mut bytes: &[u8]) -> io::Result<()> {
        let fd = self.port.as_raw_fd();
        while !bytes.is_empty() {
            // SAFETY: `bytes` is valid for reads of its length for the duration of the call.
            let n = unsafe { libc::write(fd, bytes.as_ptr().cast(), bytes.len()) };
            if n < 0 {
                let error = io::Error::last_os_error();
                match error.kind() {
                    io::ErrorKind::Interrupted => continue,
                    io::ErrorKind::WouldBlock => {
                        poll(fd, libc::POLLOUT, Duration::from_millis(100))?;
                        continue;
                    }
                    _ => return Err(error),
                }
            }
            bytes = &bytes[n as usize..];
        }
        Ok(())
    }

    fn receive(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let fd = self.port.as_raw_fd();
        if !poll(fd, libc::POLLIN, timeout)? {
            return Ok(0);
        }
        loop {
            // SAFETY: `buf` is valid for writes of its length for the duration of the call.
            let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n >= 0 {
                return Ok(n as usize);
            }
            let error = io::Error::last_os_error();
            match error.kind() {
                io::ErrorKind::Interrupted => continue,
                io::ErrorKind::WouldBlock => return Ok(0),
                _ => return Err(error),
            }
        }
    }

    fn discard_input(&mut self) -> io::Result<()> {
        // SAFETY: plain ioctl on an owned descriptor.
        if unsafe { libc::tcflush(self.port.as_raw_fd(), libc::TCIFLUSH) } != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(())
    }
}

/// `true` when `fd` has `events` within `timeout` (µs resolution, `ppoll`).
fn poll(fd: i32, events: libc::c_short, timeout: Duration) -> io::Result<bool> {
    let mut pfd = libc::pollfd { fd, events, revents: 0 };
    let ts = libc::timespec { tv_sec: timeout.as_secs() as libc::time_t, tv_nsec: timeout.subsec_nanos() as _ };
    loop {
        // SAFETY: one valid pollfd and timespec for the duration of the call.
        let n = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if n >= 0 {
            if n > 0 && pfd.revents & (libc::POLLERR | libc::POLLNVAL) != 0 && pfd.revents & events == 0 {
                return Err(io::Error::from(io::ErrorKind::BrokenPipe));
            }
            return Ok(n > 0 && pfd.revents & events != 0);
        }
        let error = io::Error::last_os_error();
        if error.kind() != io::ErrorKind::Interrupted {
            return Err(error);
        }
    }
}
