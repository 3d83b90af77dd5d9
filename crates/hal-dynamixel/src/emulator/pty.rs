//! Serving an [`Emulator`] on a pseudo-terminal.

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use super::Emulator;

/// An FTDI-like USB adapter between the bus and the host: bytes from the servos reach the
/// host only in full USB packets or when the latency timer runs out (FTDI AN232B-04, "Data
/// Throughput, Latency and Handshaking": the chip sends when its buffer holds a full packet
/// — 62 data bytes and 2 status bytes on full-speed parts — or when the latency timer,
/// 16 ms by default, expires; the timer restarts with every packet sent).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UsbLatency {
    /// The latency timer (16 ms as the adapters ship, 1 ms when set as recommended).
    pub timer: Duration,
    /// Data bytes per USB packet (62 on full-speed FTDI parts).
    pub packet_bytes: usize,
}

impl UsbLatency {
    /// An adapter with latency timer `timer` and 62-byte packets.
    pub fn ftdi(timer: Duration) -> Self {
        Self { timer, packet_bytes: 62 }
    }
}

/// How a [`PtyServer`] behaves on the wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PtyServerConfig {
    /// Simulate the wire time of this baud rate (10 bit times per byte, instruction and reply,
    /// plus each replying servo's Return Delay Time); `None` answers as fast as the pty goes.
    pub wire_baud: Option<u32>,
    /// A partial instruction older than this is dropped, as a servo drops one after a 1.5 ms
    /// gap (a pty delivers in bursts, so the default is more lenient).
    pub inter_byte_timeout: Duration,
    /// Hold replies as a USB adapter with this latency timer does; `None`: no adapter.
    pub usb_latency: Option<UsbLatency>,
}

impl Default for PtyServerConfig {
    fn default() -> Self {
        Self { wire_baud: None, inter_byte_timeout: Duration::from_millis(50), usb_latency: None }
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
        let path = SerialPort::name(&slave).ok_or_else(|| std::io::Error::other("pty slave has no name"))?;
        let emulator = Arc::new(Mutex::new(emulator));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (emulator, stop) = (Arc::clone(&emulator), Arc::clone(&stop));
            std::thread::Builder::new()
                .name(format!("dxl-emulator {path}"))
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

/// Bytes on their way to the host through a USB adapter.
struct Adapter {
    latency: UsbLatency,
    pending: Vec<u8>,
    last_packet: Instant,
}

impl Adapter {
    /// Sends every full packet now, the rest when the timer runs out; returns when to look again.
    fn pump(&mut self, master: &mut impl Write, now: Instant) -> Duration {
        while self.pending.len() >= self.latency.packet_bytes {
            let _ = master.write_all(&self.pending[..self.latency.packet_bytes]);
            self.pending.drain(..self.latency.packet_bytes);
            self.last_packet = now;
        }
        let due = self.last_packet + self.latency.timer;
        if now >= due {
            // the timer ran out: whatever is held goes (an empty buffer sends the status bytes
            // only, which also restarts the timer)
            if !self.pending.is_empty() {
                let _ = master.write_all(&self.pending);
                self.pending.clear();
            }
            self.last_packet = now;
            return self.latency.timer;
        }
        due - now
    }
}

fn serve(mut master: TTYPort, slave: TTYPort, emulator: &Mutex<Emulator>, stop: &AtomicBool, config: PtyServerConfig) {
    // The slave stays open here so that the master never sees a hang-up between clients.
    let _slave = slave;
    let mut rx = [0u8; 4096];
    let mut tx = Vec::with_capacity(8192);
    let mut last_rx = Instant::now();
    let mut adapter = config.usb_latency.map(|latency| Adapter {
        latency,
        pending: Vec::with_capacity(8192),
        last_packet: Instant::now(),
    });
    while !stop.load(Ordering::Relaxed) {
        let mut wait = Duration::from_millis(20);
        if let Some(adapter) = &mut adapter {
            wait = wait.min(adapter.pump(&mut master, Instant::now()));
        }
        let _ = master.set_timeout(wait.max(Duration::from_micros(100)));
        let n = match master.read(&mut rx) {
            Ok(n) if n > 0 => n,
            // a timeout (serialport's read polls with the timeout set above), EIO while no
            // client holds the port, EAGAIN on a spurious wake-up: look at the clock, wait again
            result => {
                let mut emulator = emulator.lock().unwrap_or_else(|e| e.into_inner());
                emulator.idle();
                if emulator.has_partial_instruction() && last_rx.elapsed() > config.inter_byte_timeout {
                    emulator.reset_receiver();
                }
                if !matches!(result, Err(ref e) if e.kind() == std::io::ErrorKind::TimedOut) {
                    drop(emulator);
                    std::thread::sleep(Duration::from_millis(5));
                }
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
            match &mut adapter {
                Some(adapter) => {
                    adapter.pending.extend_from_slice(&tx);
                    adapter.pump(&mut master, Instant::now());
                }
                None => {
                    let _ = master.write_all(&tx);
                }
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_usb_adapter_sends_full_packets_at_once_and_the_rest_when_its_timer_runs_out() {
        let t0 = Instant::now();
        let mut adapter =
            Adapter { latency: UsbLatency::ftdi(Duration::from_millis(16)), pending: Vec::new(), last_packet: t0 };
        let mut host = Vec::new();
        // a 100-byte reply arrives 3 ms into a timer period: one packet of 62 goes at once
        adapter.pending.extend_from_slice(&[7u8; 100]);
        let next = adapter.pump(&mut host, t0 + Duration::from_millis(3));
        assert_eq!(host.len(), 62);
        // the timer restarted with that packet: the 38 left wait its full 16 ms
        assert_eq!(next, Duration::from_millis(16));
        adapter.pump(&mut host, t0 + Duration::from_millis(18));
        assert_eq!(host.len(), 62);
        adapter.pump(&mut host, t0 + Duration::from_millis(19));
        assert_eq!(host.len(), 100);
        // a short status alone waits for the timer too, however early it came
        adapter.pending.extend_from_slice(&[1u8; 15]);
        assert_eq!(adapter.pump(&mut host, t0 + Duration::from_millis(20)), Duration::from_millis(15));
        assert_eq!(host.len(), 100);
        adapter.pump(&mut host, t0 + Duration::from_millis(35));
        assert_eq!(host.len(), 115);
    }
}
