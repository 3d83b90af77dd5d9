//! slcan (Lawicel ASCII) over a serial port: CANable-style USB adapters and the emulator.
//!
//! Commands end with CR; a Lawicel adapter answers CR for OK and BEL (0x07) for an error, the
//! stock CANable firmware answers nothing (see [`AckMode`]). Frames
//! travel as `tIIIL<data>` (standard), `TIIIIIIIIL<data>` (extended), `rIIIL` / `RIIIIIIIIL`
//! (remote), with an optional 4-hex-digit millisecond timestamp on received frames after `Z1`.
//!
//! # The S7 conflict
//! `S7` means 800 kbit/s in the Lawicel/CanHacker documentation and Nakakiyo092's CANable 2
//! firmware, but 750 kbit/s in normaldotcom's CANable 2 firmware and python-can. It is
//! therefore never implied: [`SlcanConfig::s7_bitrate`] says what the adapter's S7 means, and
//! asking for the other rate is an error rather than a silently wrong bus.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::frame::CanFrame;
use crate::transport::{CanTransport, TransportError};

/// How to open an slcan adapter.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlcanConfig {
    /// Serial device path (`/dev/ttyACM0`, or the emulator's `/dev/pts/N`).
    pub port: String,
    /// CAN bitrate in bit/s; must be one of the `Sn` rates.
    pub bitrate: u32,
    /// What this adapter's `S7` means: 800 000 (Lawicel, default) or 750 000 (CANable 2 by
    /// normaldotcom, python-can).
    #[serde(default = "default_s7")]
    pub s7_bitrate: u32,
    /// Serial line rate in baud; USB CDC adapters and ptys ignore it.
    #[serde(default = "default_serial_baud")]
    pub serial_baud: u32,
    /// Ask for receive timestamps (`Z1`). Received timestamps are parsed either way.
    #[serde(default)]
    pub timestamps: bool,
    /// How long to wait for the adapter's answer to a set-up command, in s.
    #[serde(default = "default_setup_timeout")]
    pub setup_timeout: f64,
    /// CAN FD: the data-phase bitrate, set with `Yn` (CANable 2.0 firmware); `None` for
    /// classic CAN.
    #[serde(default)]
    pub data_bitrate: Option<u32>,
}

fn default_s7() -> u32 {
    800_000
}
fn default_serial_baud() -> u32 {
    115_200
}
fn default_setup_timeout() -> f64 {
    0.5
}

impl SlcanConfig {
    /// A configuration with defaults for everything but the port and bitrate.
    pub fn new(port: impl Into<String>, bitrate: u32) -> Self {
        Self {
            port: port.into(),
            bitrate,
            s7_bitrate: default_s7(),
            serial_baud: default_serial_baud(),
            timestamps: false,
            setup_timeout: default_setup_timeout(),
            data_bitrate: None,
        }
    }
}

fn check_data_bitrate(config: &SlcanConfig) -> Result<(), TransportError> {
    match config.data_bitrate {
        Some(rate) if data_bitrate_command(rate).is_none() => {
            Err(TransportError::Bitrate { bitrate: rate, s7: config.s7_bitrate })
        }
        _ => Ok(()),
    }
}

/// The `Yn` command for a CAN-FD data bitrate (normaldotcom canable2-fw README: Y1 1 M, Y2 2 M,
/// Y4 4 M, Y5 5 M; Nakakiyo092's fork adds Y0 500 k and Y8 8 M).
pub fn data_bitrate_command(data_bitrate: u32) -> Option<&'static str> {
    Some(match data_bitrate {
        500_000 => "Y0",
        1_000_000 => "Y1",
        2_000_000 => "Y2",
        4_000_000 => "Y4",
        5_000_000 => "Y5",
        8_000_000 => "Y8",
        _ => return None,
    })
}

/// The `Sn` command for `bitrate`, given what `S7` means on this adapter.
pub fn bitrate_command(bitrate: u32, s7_bitrate: u32) -> Result<&'static str, TransportError> {
    const CODES: [(u32, &str); 9] = [
        (10_000, "S0"),
        (20_000, "S1"),
        (50_000, "S2"),
        (100_000, "S3"),
        (125_000, "S4"),
        (250_000, "S5"),
        (500_000, "S6"),
        (1_000_000, "S8"),
        (83_333, "S9"),
    ];
    let error = TransportError::Bitrate { bitrate, s7: s7_bitrate };
    if s7_bitrate != 750_000 && s7_bitrate != 800_000 {
        return Err(error);
    }
    if bitrate == s7_bitrate {
        return Ok("S7");
    }
    CODES.iter().find(|(rate, _)| *rate == bitrate).map(|(_, cmd)| *cmd).ok_or(error)
}

/// The bitrate of code `n` of an `Sn` command, given what `S7` means.
pub fn bitrate_of_code(n: u8, s7_bitrate: u32) -> Option<u32> {
    Some(match n {
        b'0' => 10_000,
        b'1' => 20_000,
        b'2' => 50_000,
        b'3' => 100_000,
        b'4' => 125_000,
        b'5' => 250_000,
        b'6' => 500_000,
        b'7' => s7_bitrate,
        b'8' => 1_000_000,
        b'9' => 83_333,
        _ => return None,
    })
}

/// Bytes an slcan frame line can take: `T` + 8 id + 1 DLC + 16 data + 4 timestamp + CR.
pub const MAX_LINE: usize = 31;

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn put_hex(out: &mut [u8], value: u32, digits: usize) {
    for (k, slot) in out[..digits].iter_mut().enumerate() {
        *slot = HEX[((value >> (4 * (digits - 1 - k))) & 0xF) as usize];
    }
}

/// Writes `frame` as an slcan line (with `timestamp` in ms if given, and the closing CR)
/// into `out`; returns its length.
pub fn encode_frame(frame: &CanFrame, timestamp: Option<u16>, out: &mut [u8; 32]) -> usize {
    let (kind, id_digits) = match (frame.is_extended(), frame.is_remote(), frame.is_fd(), frame.is_brs()) {
        (false, false, false, _) => (b't', 3),
        (true, false, false, _) => (b'T', 8),
        (false, true, _, _) => (b'r', 3),
        (true, true, _, _) => (b'R', 8),
        // CAN FD (CANable 2.0 firmware): d/D without, b/B with the bit-rate switch.
        (false, false, true, false) => (b'd', 3),
        (true, false, true, false) => (b'D', 8),
        (false, false, true, true) => (b'b', 3),
        (true, false, true, true) => (b'B', 8),
    };
    out[0] = kind;
    let mut n = 1;
    put_hex(&mut out[n..], frame.id(), id_digits);
    n += id_digits;
    out[n] = b'0' + frame.len() as u8;
    n += 1;
    for b in frame.data() {
        put_hex(&mut out[n..], *b as u32, 2);
        n += 2;
    }
    if let Some(ts) = timestamp {
        put_hex(&mut out[n..], ts as u32, 4);
        n += 4;
    }
    out[n] = b'\r';
    n + 1
}

/// Why a line is not an slcan frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameParseError {
    /// The first byte is not `t`, `T`, `r`, `R` or (CAN FD) `d`, `D`, `b`, `B`.
    #[error("slcan line does not start with t/T/r/R/d/D/b/B")]
    NotAFrame,
    /// A hex digit was expected at this byte offset.
    #[error("slcan frame: bad hex digit at byte {0}")]
    BadHex(usize),
    /// The DLC digit is above 8.
    #[error("slcan frame: DLC {0} above 8")]
    BadLength(u8),
    /// The id does not fit its format (standard id above 0x7FF).
    #[error("slcan frame: id {0:#X} out of range")]
    BadId(u32),
    /// The line is shorter or longer than its DLC (and an optional timestamp) allow.
    #[error("slcan frame: {got} bytes where {expected} (or +4 with a timestamp) were expected")]
    Truncated {
        /// Bytes the frame needs without a timestamp.
        expected: usize,
        /// Bytes the line has.
        got: usize,
    },
}

fn hex_value(line: &[u8], at: usize, digits: usize) -> Result<u32, FrameParseError> {
    let mut value = 0u32;
    for k in at..at + digits {
        let digit = match line.get(k) {
            Some(c @ b'0'..=b'9') => c - b'0',
            Some(c @ b'A'..=b'F') => c - b'A' + 10,
            Some(c @ b'a'..=b'f') => c - b'a' + 10,
            _ => return Err(FrameParseError::BadHex(k)),
        };
        value = value << 4 | digit as u32;
    }
    Ok(value)
}

/// Parses one slcan frame line (without its CR): the frame and its timestamp in ms, if any.
/// CAN FD lines (`d`/`D`, `b`/`B` with the bit-rate switch) parse up to DLC 8; a longer FD
/// frame is refused with [`FrameParseError::BadLength`].
pub fn parse_frame(line: &[u8]) -> Result<(CanFrame, Option<u16>), FrameParseError> {
    let (extended, remote, fd, brs) = match line.first() {
        Some(b't') => (false, false, false, false),
        Some(b'T') => (true, false, false, false),
        Some(b'r') => (false, true, false, false),
        Some(b'R') => (true, true, false, false),
        Some(b'd') => (false, false, true, false),
        Some(b'D') => (true, false, true, false),
        Some(b'b') => (false, false, true, true),
        Some(b'B') => (true, false, true, true),
        _ => return Err(FrameParseError::NotAFrame),
    };
    let id_digits = if extended { 8 } else { 3 };
    if line.len() < 1 + id_digits + 1 {
        return Err(FrameParseError::Truncated { expected: 1 + id_digits + 1, got: line.len() });
    }
    let id = hex_value(line, 1, id_digits)?;
    let len = hex_value(line, 1 + id_digits, 1)? as u8;
    if len > 8 {
        return Err(FrameParseError::BadLength(len));
    }
    let data_at = 2 + id_digits;
    let data_digits = if remote { 0 } else { 2 * len as usize };
    let expected = data_at + data_digits;
    let timestamp = match line.len() {
        n if n == expected => None,
        n if n == expected + 4 => Some(hex_value(line, expected, 4)? as u16),
        got => return Err(FrameParseError::Truncated { expected, got }),
    };
    let mut data = [0u8; 8];
    for (k, byte) in data[..len as usize].iter_mut().enumerate().take(if remote { 0 } else { 8 }) {
        *byte = hex_value(line, data_at + 2 * k, 2)? as u8;
    }
    let frame = if remote {
        CanFrame::remote(id, extended, len)
    } else {
        CanFrame::new(id, extended, false, &data[..len as usize])
    };
    frame.map(|f| (f.with_format(fd, brs), timestamp)).ok_or(FrameParseError::BadId(id))
}

/// A serial port an slcan adapter sits on: a byte stream with a settable read timeout.
pub trait SlcanPort: Read + Write {
    /// Sets how long one `read` may block.
    fn set_read_timeout(&mut self, timeout: Duration) -> std::io::Result<()>;
}

/// A serial port opened, set to raw 8N1 at its baud rate and read and written with `rustix`
/// (`open`, `termios`, `poll`, `read`, `write`): no `unsafe`, and no allocation per call
/// (`serialport`'s own `Read` builds a boxed error on every timeout, which would allocate in
/// the control loop).
pub struct SerialLine {
    fd: rustix::fd::OwnedFd,
    timeout: Duration,
}

impl SerialLine {
    /// Opens `path` at `baud` in raw mode (8N1, no flow control), for this process only
    /// (`TIOCEXCL`, as `serialport` does).
    pub fn open(path: &str, baud: u32) -> Result<Self, TransportError> {
        use rustix::fs::{Mode, OFlags};
        use rustix::termios::{self, ControlModes, InputModes, OptionalActions, SpecialCodeIndex};
        let fail = |e: rustix::io::Errno| TransportError::Open { interface: path.into(), source: e.into() };
        let flags = OFlags::RDWR | OFlags::NOCTTY | OFlags::NONBLOCK | OFlags::CLOEXEC;
        let fd = rustix::fs::open(path, flags, Mode::empty()).map_err(fail)?;
        termios::ioctl_tiocexcl(&fd).map_err(fail)?;
        let mut tio = termios::tcgetattr(&fd).map_err(fail)?;
        tio.make_raw();
        tio.control_modes |= ControlModes::CLOCAL | ControlModes::CREAD;
        tio.control_modes -= ControlModes::CRTSCTS | ControlModes::CSTOPB | ControlModes::PARENB;
        tio.input_modes -= InputModes::IXON | InputModes::IXOFF | InputModes::IXANY;
        tio.special_codes[SpecialCodeIndex::VMIN] = 0;
        tio.special_codes[SpecialCodeIndex::VTIME] = 0;
        tio.set_speed(baud).map_err(fail)?;
        termios::tcsetattr(&fd, OptionalActions::Now, &tio).map_err(fail)?;
        // Whatever the adapter sent before we opened it is not an answer to us.
        let _ = termios::tcflush(&fd, termios::QueueSelector::IFlush);
        Ok(Self { fd, timeout: Duration::from_millis(10) })
    }

    /// Waits until the port is ready for `events`; `false` on timeout.
    fn wait(&self, events: rustix::event::PollFlags, timeout: Duration) -> std::io::Result<bool> {
        use rustix::event::{PollFd, PollFlags, Timespec};
        let spec =
            Timespec { tv_sec: timeout.as_secs().min(i32::MAX as u64) as _, tv_nsec: timeout.subsec_nanos() as _ };
        let mut fds = [PollFd::new(&self.fd, events)];
        match rustix::event::poll(&mut fds, Some(&spec)) {
            Err(rustix::io::Errno::INTR) => Ok(false),
            Err(e) => Err(e.into()),
            Ok(0) => Ok(false),
            Ok(_) => {
                let revents = fds[0].revents();
                if revents.intersects(PollFlags::HUP | PollFlags::ERR | PollFlags::NVAL) && !revents.intersects(events)
                {
                    Err(std::io::ErrorKind::BrokenPipe.into())
                } else {
                    Ok(true)
                }
            }
        }
    }
}

impl Read for SerialLine {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if !self.wait(rustix::event::PollFlags::IN, self.timeout)? {
            return Err(std::io::ErrorKind::TimedOut.into());
        }
        match rustix::io::read(&self.fd, buf) {
            Err(rustix::io::Errno::AGAIN) => Err(std::io::ErrorKind::WouldBlock.into()),
            other => other.map_err(Into::into),
        }
    }
}

impl Write for SerialLine {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let deadline = Instant::now() + Duration::from_millis(100);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if !self.wait(rustix::event::PollFlags::OUT, left)? {
                return Err(std::io::ErrorKind::TimedOut.into());
            }
            match rustix::io::write(&self.fd, buf) {
                Err(rustix::io::Errno::AGAIN | rustix::io::Errno::INTR) => continue,
                other => return other.map_err(Into::into),
            }
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SlcanPort for SerialLine {
    fn set_read_timeout(&mut self, timeout: Duration) -> std::io::Result<()> {
        self.timeout = timeout;
        Ok(())
    }
}

/// Counters of what the receive path skipped, for reports outside the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SlcanStats {
    /// BEL answers during operation (a frame the adapter refused to send).
    pub refused: u64,
    /// CR / `z` / `Z` acknowledgements skipped.
    pub acks: u64,
    /// Lines that were neither frames nor answers, or frames that did not parse.
    pub garbage: u64,
}

/// Whether the adapter answers its commands.
///
/// Lawicel adapters (and Nakakiyo092's CANable 2 firmware) answer every command with CR (OK) or
/// BEL (error). The stock CANable 2.0 firmware (normaldotcom/canable2-fw, `src/usbd_cdc_if.c`,
/// the `CDC_Transmit_FS("\n", 1)` / `("\a", 1)` lines are commented out) answers nothing
/// but `V`, and neither does python-can wait for an answer. aplomb finds out at start-up and
/// never depends on the answer afterwards: frames are sent without waiting for one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AckMode {
    /// The adapter answered `C` with CR or BEL: every set-up command must answer CR.
    Acknowledging,
    /// Nothing answered `C` within the set-up timeout: commands are sent and not waited for
    /// (a refused bitrate then shows as motors that do not answer).
    Silent,
}

/// An open slcan adapter.
pub struct SlcanTransport<P: SlcanPort = SerialLine> {
    port: P,
    rx: [u8; 256],
    start: usize,
    end: usize,
    stats: SlcanStats,
    last_timestamp: Option<u16>,
    ack_mode: AckMode,
    firmware: Option<String>,
}

/// One unit the adapter sent: a line ended by CR, or a BEL.
enum Token {
    Line(usize, usize),
    Bell,
}

impl SlcanTransport<SerialLine> {
    /// Opens the port, finds out whether the adapter acknowledges (`C`), asks its firmware
    /// version (`V`), sets the bitrate and opens the CAN channel (`Sn`, `Z1` if asked for, `O`).
    pub fn open(config: &SlcanConfig) -> Result<Self, TransportError> {
        let command = bitrate_command(config.bitrate, config.s7_bitrate)?;
        check_data_bitrate(config)?;
        let port = SerialLine::open(&config.port, config.serial_baud)?;
        Self::start(port, command, config)
    }
}

impl<P: SlcanPort> SlcanTransport<P> {
    /// Takes an already opened port and runs the set-up sequence of [`SlcanTransport::open`].
    pub fn with_port(port: P, config: &SlcanConfig) -> Result<Self, TransportError> {
        let command = bitrate_command(config.bitrate, config.s7_bitrate)?;
        check_data_bitrate(config)?;
        Self::start(port, command, config)
    }

    fn start(port: P, bitrate: &'static str, config: &SlcanConfig) -> Result<Self, TransportError> {
        let mut t = Self {
            port,
            rx: [0; 256],
            start: 0,
            end: 0,
            stats: SlcanStats::default(),
            last_timestamp: None,
            ack_mode: AckMode::Silent,
            firmware: None,
        };
        let timeout = Duration::from_secs_f64(config.setup_timeout.max(0.001));
        // Close first: an adapter left open refuses a bitrate change. CR or BEL both say that
        // the adapter answers (BEL is normal for a channel already closed); silence says it
        // does not.
        t.send_command("C")?;
        t.ack_mode = match t.answer(timeout)? {
            Some(_) => AckMode::Acknowledging,
            None => AckMode::Silent,
        };
        t.firmware = t.version(timeout)?;
        t.command(bitrate, timeout)?;
        if let Some(command) = config.data_bitrate.and_then(data_bitrate_command) {
            t.command(command, timeout)?;
        }
        if config.timestamps {
            t.command("Z1", timeout)?;
        }
        t.command("O", timeout)?;
        t.stats = SlcanStats::default();
        Ok(t)
    }

    /// Whether the adapter acknowledges its commands, as found at start-up.
    pub fn ack_mode(&self) -> AckMode {
        self.ack_mode
    }

    /// The adapter's answer to `V` (Lawicel `Vhhff`; the CANable firmwares answer their git
    /// version and remote), if it gave one.
    pub fn firmware(&self) -> Option<&str> {
        self.firmware.as_deref()
    }

    fn send_command(&mut self, command: &str) -> Result<(), TransportError> {
        let mut line = [0u8; 8];
        line[..command.len()].copy_from_slice(command.as_bytes());
        line[command.len()] = b'\r';
        self.write_all(&line[..command.len() + 1])
    }

    /// The next CR (`Some(true)`) or BEL (`Some(false)`) within `timeout`, skipping frames and
    /// other lines.
    fn answer(&mut self, timeout: Duration) -> Result<Option<bool>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.next_token(deadline)? {
                Some(Token::Bell) => return Ok(Some(false)),
                Some(Token::Line(a, b)) if a == b => return Ok(Some(true)),
                Some(Token::Line(..)) => {} // a frame or another answer: not ours
                None => return Ok(None),
            }
        }
    }

    /// Sends `V` and returns the first line that is not a frame nor an empty answer.
    fn version(&mut self, timeout: Duration) -> Result<Option<String>, TransportError> {
        self.send_command("V")?;
        let deadline = Instant::now() + timeout;
        loop {
            match self.next_token(deadline)? {
                Some(Token::Bell) | None => return Ok(None),
                Some(Token::Line(a, b)) => {
                    let line = &self.rx[a..b];
                    if line.is_empty() || parse_frame(line).is_ok() {
                        continue;
                    }
                    return Ok(Some(String::from_utf8_lossy(line).trim().to_string()));
                }
            }
        }
    }

    /// Sends one set-up command; an acknowledging adapter must answer CR (BEL or silence is
    /// an error), a silent one is not waited for.
    fn command(&mut self, command: &'static str, timeout: Duration) -> Result<(), TransportError> {
        self.send_command(command)?;
        if self.ack_mode == AckMode::Silent {
            return Ok(());
        }
        match self.answer(timeout)? {
            Some(true) => Ok(()),
            Some(false) => Err(TransportError::Refused { command, reason: "BEL" }),
            None => Err(TransportError::Refused { command, reason: "no answer" }),
        }
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.port.write_all(bytes).map_err(|source| TransportError::Io { doing: "writing to the slcan port", source })
    }

    /// The next complete token, reading from the port until `deadline`.
    fn next_token(&mut self, deadline: Instant) -> Result<Option<Token>, TransportError> {
        loop {
            if let Some(k) = self.rx[self.start..self.end].iter().position(|b| *b == b'\r' || *b == 0x07) {
                let (a, b) = (self.start, self.start + k);
                self.start = b + 1;
                return Ok(Some(if self.rx[b] == 0x07 { Token::Bell } else { Token::Line(a, b) }));
            }
            // Make room: keep the partial line, drop a line too long to be anything.
            if self.start > 0 {
                self.rx.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            if self.end == self.rx.len() {
                self.stats.garbage += 1;
                self.end = 0;
            }
            let got = self.fill(deadline.saturating_duration_since(Instant::now()))?;
            if !got && Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    /// Reads what is available within `timeout`; `true` when bytes arrived.
    fn fill(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let timeout = timeout.max(Duration::from_micros(1));
        self.port
            .set_read_timeout(timeout)
            .map_err(|source| TransportError::Io { doing: "setting the slcan read timeout", source })?;
        match self.port.read(&mut self.rx[self.end..]) {
            Ok(0) => Ok(false),
            Ok(n) => {
                self.end += n;
                Ok(true)
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => Ok(false),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(false),
            Err(source) => Err(TransportError::Io { doing: "reading the slcan port", source }),
        }
    }

    /// What the receive path skipped so far.
    pub fn stats(&self) -> SlcanStats {
        self.stats
    }

    /// The timestamp in ms of the last received frame, if the adapter sent one.
    pub fn last_timestamp(&self) -> Option<u16> {
        self.last_timestamp
    }
}

impl<P: SlcanPort> CanTransport for SlcanTransport<P> {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let mut line = [0u8; 32];
        let n = encode_frame(frame, None, &mut line);
        self.write_all(&line[..n])
    }

    fn receive(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.next_token(deadline)? {
                None => return Ok(None),
                Some(Token::Bell) => self.stats.refused += 1,
                Some(Token::Line(a, b)) => match &self.rx[a..b] {
                    [] | [b'z'] | [b'Z'] => self.stats.acks += 1,
                    line => match parse_frame(line) {
                        Ok((frame, ts)) => {
                            self.last_timestamp = ts;
                            return Ok(Some(frame));
                        }
                        Err(_) => self.stats.garbage += 1,
                    },
                },
            }
        }
    }
}

impl<P: SlcanPort> Drop for SlcanTransport<P> {
    fn drop(&mut self) {
        let _ = self.port.write_all(b"C\r");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn s7_means_what_the_configuration_says_and_nothing_else() {
        assert_eq!(bitrate_command(800_000, 800_000).unwrap(), "S7");
        assert_eq!(bitrate_command(750_000, 750_000).unwrap(), "S7");
        assert!(matches!(bitrate_command(750_000, 800_000), Err(TransportError::Bitrate { .. })));
        assert!(matches!(bitrate_command(800_000, 750_000), Err(TransportError::Bitrate { .. })));
        assert!(bitrate_command(1_000_000, 700_000).is_err());
        assert_eq!(bitrate_command(1_000_000, 750_000).unwrap(), "S8");
        for rate in [10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 1_000_000, 83_333] {
            let cmd = bitrate_command(rate, 800_000).unwrap();
            assert_eq!(bitrate_of_code(cmd.as_bytes()[1], 800_000), Some(rate));
        }
    }

    #[test]
    fn frames_encode_to_the_documented_syntax_and_parse_back() {
        // python-can's enable frame for motor 1, as an slcan adapter receives it.
        let enable = CanFrame::standard(0x001, &crate::mit::ENABLE).unwrap();
        let mut out = [0u8; 32];
        let n = encode_frame(&enable, None, &mut out);
        assert_eq!(&out[..n], b"t0018FFFFFFFFFFFFFFFC\r");
        assert_eq!(parse_frame(&out[..n - 1]).unwrap(), (enable, None));

        let ext = CanFrame::new(0x1ABC_DEF0, true, false, &[1, 2, 3]).unwrap();
        let n = encode_frame(&ext, Some(0xEA5F), &mut out);
        assert_eq!(&out[..n], b"T1ABCDEF03010203EA5F\r");
        assert_eq!(parse_frame(&out[..n - 1]).unwrap(), (ext, Some(0xEA5F)));

        let rtr = CanFrame::remote(0x7FF, false, 4).unwrap();
        let n = encode_frame(&rtr, None, &mut out);
        assert_eq!(&out[..n], b"r7FF4\r");
        assert_eq!(parse_frame(b"r7FF4").unwrap().0, rtr);
        assert_eq!(parse_frame(b"R000000014").unwrap().0, CanFrame::remote(1, true, 4).unwrap());
        // Lower-case hex is accepted on receive.
        assert_eq!(parse_frame(b"t0112abcd").unwrap().0.data(), &[0xAB, 0xCD]);
    }

    #[test]
    fn malformed_lines_are_named() {
        assert_eq!(parse_frame(b"x123"), Err(FrameParseError::NotAFrame));
        assert_eq!(parse_frame(b"t8000"), Err(FrameParseError::BadId(0x800)));
        assert_eq!(parse_frame(b"t0019"), Err(FrameParseError::BadLength(9)));
        assert_eq!(parse_frame(b"t0012AB"), Err(FrameParseError::Truncated { expected: 9, got: 7 }));
        assert_eq!(parse_frame(b"t0011G0"), Err(FrameParseError::BadHex(5)));
        assert_eq!(parse_frame(b"t00"), Err(FrameParseError::Truncated { expected: 5, got: 3 }));
    }
}
