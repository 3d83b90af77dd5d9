//! Serving an [`Emulator`] on a pseudo-terminal (the design of `aplomb-hal-dynamixel`'s).

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::TTYPort;

use super::Emulator;

/// How a [`PtyServer`] behaves on the wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PtyServerConfig {
    /// Simulate the wire time of this baud rate (10 bit times per byte, instruction and reply,
    /// plus the replying servos' return delay, 2 µs per unit); `None` answers as fast as the
    /// pty goes.
    pub wire_baud: Option<u32>,
    /// A partial instruction older than this is dropped (a pty delivers in bursts, so this is
    /// more lenient than a servo's receiver).
    pub inter_byte_timeout: Duration,
}

impl Default for PtyServerConfig {
    fn default() -> Self {
        Self { wire_baud: None, inter_byte_timeout: Duration::from_millis(50) }
    }
}

/// An [`Emulator`] served on a pseudo-terminal by a background thread.
///
/// Open [`path`](PtyServer::path) like a serial port. Dropping the server stops the thread.
pub struct PtyServer {
    path: String,
    emulator: Arc<Mutex<Emulator>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PtyServer {
    /// Creates a pty and serves `emulator` on it.
    pub fn spawn(emulator: Emulator, config: PtyServerConfig) -> std::io::Result<Self> {
        let (master, slave) = TTYPort::pair().map_err(std::io::Error::from)?;
        let path =
            serialport::SerialPort::name(&slave).ok_or_else(|| std::io::Error::other("pty slave has no name"))?;
        let emulator = Arc::new(Mutex::new(emulator));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (emulator, stop) = (Arc::clone(&emulator), Arc::clone(&stop));
            std::thread::Builder::new()
                .name(format!("sts-emulator {path}"))
                .spawn(move || serve(master, slave, &emulator, &stop, config))?
        };
        Ok(Self { path, emulator, stop, thread: Some(thread) })
    }

    /// The pty path clients open (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The emulator, to inject faults or read counters while it serves.
    pub fn emulator(&self) -> &Arc<Mutex<Emulator>> {
        &self.emulator
    }
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Waits up to `timeout` for `fd` to be readable.
fn wait_readable(fd: i32, timeout: Duration) -> bool {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: one valid pollfd for the duration of the call.
    let n = unsafe { libc::poll(&mut pfd, 1, ms) };
    n > 0 && pfd.revents & libc::POLLIN != 0
}

fn serve(mut master: TTYPort, slave: TTYPort, emulator: &Mutex<Emulator>, stop: &AtomicBool, config: PtyServerConfig) {
    // The slave stays open here so that the master never sees a hang-up between clients.
    let _slave = slave;
    let fd = master.as_raw_fd();
    let mut rx = [0u8; 4096];
    let mut tx = Vec::with_capacity(8192);
    let mut last_rx = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if !wait_readable(fd, Duration::from_millis(20)) {
            let mut emulator = emulator.lock().unwrap_or_else(|e| e.into_inner());
            if emulator.has_partial_instruction() && last_rx.elapsed() > config.inter_byte_timeout {
                emulator.reset_receiver();
            }
            continue;
        }
        let n = match master.read(&mut rx) {
            Ok(n) => n,
            // EIO while no client holds the port, EAGAIN on a spurious wake-up: wait again.
            Err(_) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
        };
        last_rx = Instant::now();
        tx.clear();
        let delay = {
            let mut emulator = emulator.lock().unwrap_or_else(|e| e.into_inner());
            emulator.handle_bytes(&rx[..n], &mut tx);
            config.wire_baud.map(|baud| {
                let bytes = n + tx.len();
                let delay_units = if tx.is_empty() { 0 } else { emulator.return_delay_units() };
                Duration::from_secs_f64(bytes as f64 * 10.0 / baud as f64) + Duration::from_micros(2 * delay_units)
            })
        };
        if let Some(delay) = delay {
            spin_sleep(delay);
        }
        if !tx.is_empty() {
            let _ = master.write_all(&tx);
        }
    }
}

/// Sleeps accurately for short waits (a thread sleep overshoots by ~50–100 µs).
fn spin_sleep(duration: Duration) {
    let end = Instant::now() + duration;
    if duration > Duration::from_micros(500) {
        std::thread::sleep(duration - Duration::from_micros(200));
    }
    while Instant::now() < end {
        std::hint::spin_loop();
    }
}
