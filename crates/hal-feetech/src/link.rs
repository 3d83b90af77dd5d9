//! One Feetech bus at the packet level: unicast transactions and group operations, each
//! servo's reply (or the lack of one) reported on its own.

use std::sync::Arc;
use std::time::{Duration, Instant};

use aplomb_hal::{ErrorKind, ServoInfo};

use crate::protocol::{self, Decoded, Instruction, BROADCAST_ID, MAX_PACKET, OVERHEAD};
use crate::table::{sts, Model};
use crate::transport::Transport;
use crate::Error;

/// Receive buffer, in bytes: a Sync Read of 253 servos × 15 bytes fits.
const RX_LEN: usize = 8 * 1024;

/// Timing of a [`Link`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkConfig {
    /// Baud rate, to compute the wire time of expected replies.
    pub baud: u32,
    /// How long the line may stay silent, beyond the wire time of what is still expected,
    /// before a missing reply is declared missing. Covers the servos' return delay and the
    /// USB adapter: the CH34x adapters of these arms have no latency timer to lower (an FTDI
    /// adapter defaults to 16 ms), but hand replies over in USB frames, and a loaded host
    /// adds its own delay.
    pub reply_timeout: Duration,
}

/// The cycle's reply timeout by default.
pub const DEFAULT_REPLY_TIMEOUT: Duration = Duration::from_millis(8);

impl Default for LinkConfig {
    fn default() -> Self {
        Self { baud: 1_000_000, reply_timeout: DEFAULT_REPLY_TIMEOUT }
    }
}

/// What one servo's slot of a group read holds: the error byte and its data, or why not.
pub type SlotResult<'a> = Result<(u8, &'a [u8]), ErrorKind>;

/// Counters of a link, updated in every transaction, never reset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Instructions sent.
    pub instructions: u64,
    /// Valid status packets received for a request.
    pub replies: u64,
    /// Expected replies that never came.
    pub no_response: u64,
    /// Replies that started and did not complete.
    pub timeouts: u64,
    /// Replies with a bad checksum.
    pub checksum_errors: u64,
    /// Bytes dropped while looking for a header.
    pub garbage_bytes: u64,
    /// Bytes that arrived after their transaction had stopped waiting, or beyond the replies
    /// a group read expected. The protocol has no sequence numbers: non-zero means raise the
    /// reply timeout.
    pub late_bytes: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Bytes received.
    pub bytes_received: u64,
}

/// A Feetech bus over a [`Transport`], without knowledge of units.
///
/// Buffers are sized at construction; no method allocates except [`Link::broadcast_ping`]
/// (which pushes into the caller's `Vec`) and the error values of failed transactions.
pub struct Link<T> {
    transport: T,
    port: Arc<str>,
    config: LinkConfig,
    tx: Vec<u8>,
    rx: Box<[u8]>,
    rx_start: usize,
    rx_end: usize,
    params: Box<[u8]>,
    stats: LinkStats,
}

impl<T: Transport> Link<T> {
    /// A link on `transport`, named `port` in errors.
    pub fn new(transport: T, port: &str, config: LinkConfig) -> Self {
        Self {
            transport,
            port: Arc::from(port),
            config,
            tx: Vec::with_capacity(2 * MAX_PACKET),
            rx: vec![0; RX_LEN].into_boxed_slice(),
            rx_start: 0,
            rx_end: 0,
            params: vec![0; 256].into_boxed_slice(),
            stats: LinkStats::default(),
        }
    }

    /// The port name used in errors.
    pub fn port(&self) -> &Arc<str> {
        &self.port
    }

    /// The timing in use.
    pub fn config(&self) -> LinkConfig {
        self.config
    }

    /// Changes the timing.
    pub fn set_config(&mut self, config: LinkConfig) {
        self.config = config;
    }

    /// The counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The transport.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }

    /// Wire time of `bytes` at the link's baud rate (10 bit times per byte).
    pub fn wire_time(&self, bytes: usize) -> Duration {
        Duration::from_nanos((bytes as u64 * 10 * 1_000_000_000) / self.config.baud.max(1) as u64)
    }

    fn io(&self, source: std::io::Error) -> Error {
        Error::Io { port: Arc::clone(&self.port), source }
    }

    fn config_error(&self, what: String) -> Error {
        Error::Config { port: Arc::clone(&self.port), what }
    }

    /// Sends the packet in `tx` after dropping stale input.
    fn send_tx(&mut self) -> Result<(), Error> {
        // Count what arrived after the previous transaction stopped waiting, then drop it.
        loop {
            let n = self.transport.receive(&mut self.rx, Duration::ZERO).map_err(|e| self.io(e))?;
            if n == 0 {
                break;
            }
            self.stats.late_bytes += n as u64;
        }
        self.transport.discard_input().map_err(|e| self.io(e))?;
        self.rx_start = 0;
        self.rx_end = 0;
        self.transport.send(&self.tx).map_err(|e| self.io(e))?;
        self.stats.instructions += 1;
        self.stats.bytes_sent += self.tx.len() as u64;
        Ok(())
    }

    /// Waits for more bytes, at most the reply timeout plus the wire time of `still_expected`
    /// bytes; `false` when the line stayed silent or the buffer is full.
    fn receive_more(&mut self, still_expected: usize) -> Result<bool, Error> {
        if self.rx_end == self.rx.len() {
            if self.rx_start == 0 {
                return Ok(false);
            }
            self.rx.copy_within(self.rx_start..self.rx_end, 0);
            self.rx_end -= self.rx_start;
            self.rx_start = 0;
        }
        let timeout = self.config.reply_timeout + self.wire_time(still_expected);
        let n = self.transport.receive(&mut self.rx[self.rx_end..], timeout).map_err(|e| self.io(e))?;
        self.rx_end += n;
        self.stats.bytes_received += n as u64;
        Ok(n > 0)
    }

    /// Sends one instruction to `id` and waits for its status with `expected_data` data
    /// bytes; returns the error byte, the data now at the start of the parameter buffer.
    fn unicast(&mut self, id: u8, instruction: u8, params: &[u8], expected_data: usize) -> Result<u8, Error> {
        if params.len() > protocol::MAX_PARAMS {
            return Err(self.config_error(format!("instruction of {} parameters", params.len())));
        }
        protocol::encode(&mut self.tx, id, instruction, params);
        self.send_tx()?;
        let expected = OVERHEAD + expected_data;
        loop {
            match protocol::decode(&self.rx[self.rx_start..self.rx_end], &mut self.params) {
                Decoded::Packet { consumed, id: got, first, param_len } => {
                    self.rx_start += consumed;
                    // A status of the wrong length or from another id is a late reply to
                    // something else; an error byte above 0x7F is refused as the SDK does.
                    if got == id && param_len == expected_data && first <= 0x7F {
                        self.stats.replies += 1;
                        return Ok(first);
                    }
                }
                Decoded::BadChecksum { id: got, .. } => {
                    self.rx_start += 2;
                    if got == id {
                        self.stats.checksum_errors += 1;
                        return Err(Error::Checksum { port: Arc::clone(&self.port), id });
                    }
                }
                Decoded::Garbage { skip } => {
                    self.stats.garbage_bytes += skip as u64;
                    self.rx_start += skip;
                }
                Decoded::TooLong { consumed } => self.rx_start += consumed,
                Decoded::NeedMore => {
                    let have = self.rx_end - self.rx_start;
                    if !self.receive_more(expected.saturating_sub(have))? {
                        let port = Arc::clone(&self.port);
                        return Err(if have == 0 {
                            self.stats.no_response += 1;
                            Error::NoResponse { port, id }
                        } else {
                            self.stats.timeouts += 1;
                            Error::Timeout { port, id }
                        });
                    }
                }
            }
        }
    }

    /// Pings `id`; returns the error byte of its status.
    pub fn ping(&mut self, id: u8) -> Result<u8, Error> {
        self.unicast(id, Instruction::Ping as u8, &[], 0)
    }

    /// Reads `out.len()` bytes at `address` of servo `id`; returns the error byte of its
    /// status (the data is valid whatever the error bits: they report hardware faults).
    pub fn read(&mut self, id: u8, address: u8, out: &mut [u8]) -> Result<u8, Error> {
        let len = u8::try_from(out.len()).map_err(|_| self.config_error(format!("read of {} bytes", out.len())))?;
        let err = self.unicast(id, Instruction::Read as u8, &[address, len], out.len())?;
        out.copy_from_slice(&self.params[..out.len()]);
        Ok(err)
    }

    /// Writes `data` at `address` of servo `id` and waits for its status; returns its error
    /// byte.
    pub fn write(&mut self, id: u8, address: u8, data: &[u8]) -> Result<u8, Error> {
        self.write_like(Instruction::Write, id, address, data)
    }

    /// Registers a write of `data` at `address` of servo `id`, applied on [`Link::action`].
    pub fn reg_write(&mut self, id: u8, address: u8, data: &[u8]) -> Result<u8, Error> {
        self.write_like(Instruction::RegWrite, id, address, data)
    }

    fn write_like(&mut self, instruction: Instruction, id: u8, address: u8, data: &[u8]) -> Result<u8, Error> {
        let mut params = [0u8; 64];
        let Some(slot) = params.get_mut(1..1 + data.len()) else {
            return Err(self.config_error(format!("write of {} bytes", data.len())));
        };
        slot.copy_from_slice(data);
        params[0] = address;
        self.unicast(id, instruction as u8, &params[..1 + data.len()], 0)
    }

    /// Applies the registered writes of every servo (broadcast: no reply).
    pub fn action(&mut self) -> Result<(), Error> {
        protocol::encode(&mut self.tx, BROADCAST_ID, Instruction::Action as u8, &[]);
        self.send_tx()
    }

    /// Resets servo `id`'s state (its multi-turn count); returns the error byte.
    pub fn reset(&mut self, id: u8) -> Result<u8, Error> {
        self.unicast(id, Instruction::Reset as u8, &[], 0)
    }

    /// Reads who servo `id` is: firmware (address 0) and model number (address 3) in one
    /// read, the model's byte order resolved by [`Model::from_wire`] (an unknown model is
    /// reported by its little-endian reading).
    pub fn identify(&mut self, id: u8) -> Result<ServoInfo, Error> {
        let mut head = [0u8; 5];
        self.read(id, sts::FIRMWARE_MAJOR, &mut head)?;
        let model = Model::from_wire([head[3], head[4]]).map_or_else(|raw| raw, |m| m.number);
        Ok(ServoInfo { id: id as u16, model, firmware: head[0] })
    }

    /// Pings the broadcast id and pushes every servo that answers before `wait` has passed.
    /// Returns the number of damaged packets seen (answers that collided or were corrupted).
    /// STS servos answer; SCS servos do not (see [`crate::table::Series::Scs`]).
    pub fn broadcast_ping(&mut self, wait: Duration, found: &mut Vec<u8>) -> Result<usize, Error> {
        protocol::encode(&mut self.tx, BROADCAST_ID, Instruction::Ping as u8, &[]);
        self.send_tx()?;
        let deadline = Instant::now() + wait;
        let mut damaged = 0;
        loop {
            match protocol::decode(&self.rx[self.rx_start..self.rx_end], &mut self.params) {
                Decoded::Packet { consumed, id, first, param_len } => {
                    self.rx_start += consumed;
                    if param_len == 0 && first <= 0x7F && id != BROADCAST_ID {
                        found.push(id);
                    } else {
                        damaged += 1;
                    }
                }
                Decoded::BadChecksum { .. } => {
                    self.rx_start += 2;
                    damaged += 1;
                }
                Decoded::TooLong { consumed } => {
                    self.rx_start += consumed;
                    damaged += 1;
                }
                Decoded::Garbage { skip } => {
                    self.rx_start += skip;
                    damaged += 1;
                }
                Decoded::NeedMore => {
                    let now = Instant::now();
                    if now >= deadline || self.rx_end == self.rx.len() {
                        break;
                    }
                    let n =
                        self.transport.receive(&mut self.rx[self.rx_end..], deadline - now).map_err(|e| self.io(e))?;
                    self.rx_end += n;
                    self.stats.bytes_received += n as u64;
                }
            }
        }
        found.sort_unstable();
        found.dedup();
        Ok(damaged)
    }

    /// Sync Write of `len` bytes at `address` to every id of `ids`; `fill(k, data)` writes
    /// the `k`-th servo's bytes. No reply is expected.
    pub fn sync_write(
        &mut self,
        address: u8,
        len: u8,
        ids: &[u8],
        mut fill: impl FnMut(usize, &mut [u8]),
    ) -> Result<(), Error> {
        let total = OVERHEAD + 2 + ids.len() * (1 + len as usize);
        if total > MAX_PACKET {
            return Err(self.config_error(format!(
                "a Sync Write of {len} bytes to {} servos is {total} bytes, above the {MAX_PACKET} a packet holds",
                ids.len()
            )));
        }
        protocol::begin(&mut self.tx, BROADCAST_ID, Instruction::SyncWrite as u8);
        self.tx.extend_from_slice(&[address, len]);
        for (k, &id) in ids.iter().enumerate() {
            self.tx.push(id);
            let start = self.tx.len();
            self.tx.resize(start + len as usize, 0);
            fill(k, &mut self.tx[start..]);
        }
        protocol::finish(&mut self.tx);
        self.send_tx()
    }

    /// Sync Read of `len` bytes at `address` from every id of `ids` (one status per servo);
    /// `slot(k, result)` receives the `k`-th servo's outcome exactly once, in whatever order
    /// the replies arrive.
    ///
    /// A missing reply costs one [`LinkConfig::reply_timeout`] of silence for the whole
    /// transaction, not one per servo; a later servo's reply is never taken for an earlier
    /// one's (replies are matched by id and length).
    pub fn sync_read(
        &mut self,
        address: u8,
        len: u8,
        ids: &[u8],
        mut slot: impl FnMut(usize, SlotResult<'_>),
    ) -> Result<(), Error> {
        if OVERHEAD + 2 + ids.len() > MAX_PACKET || OVERHEAD + len as usize > MAX_PACKET {
            return Err(self.config_error(format!("a Sync Read of {len} bytes from {} servos", ids.len())));
        }
        protocol::begin(&mut self.tx, BROADCAST_ID, Instruction::SyncRead as u8);
        self.tx.extend_from_slice(&[address, len]);
        self.tx.extend_from_slice(ids);
        protocol::finish(&mut self.tx);
        self.send_tx()?;

        let mut slot_of = [u8::MAX; 256];
        for (k, &id) in ids.iter().enumerate() {
            slot_of[id as usize] = k as u8;
        }
        let mut done = [false; 256];
        let mut remaining = ids.len();
        let mut report = |k: usize, result: SlotResult<'_>, done: &mut [bool; 256], remaining: &mut usize| {
            if !done[k] {
                done[k] = true;
                *remaining -= 1;
                slot(k, result);
            }
        };
        let n = len as usize;
        let per_status = OVERHEAD + n;
        let mut partial = false;
        while remaining > 0 {
            match protocol::decode(&self.rx[self.rx_start..self.rx_end], &mut self.params) {
                Decoded::Packet { consumed, id, first, param_len } => {
                    self.rx_start += consumed;
                    let k = slot_of[id as usize];
                    if k == u8::MAX || done[k as usize] {
                        continue;
                    }
                    let result = if param_len == n && first <= 0x7F {
                        self.stats.replies += 1;
                        Ok((first, &self.params[..n]))
                    } else {
                        Err(ErrorKind::Protocol)
                    };
                    report(k as usize, result, &mut done, &mut remaining);
                }
                Decoded::BadChecksum { id, .. } => {
                    // Drop the header only: the length byte may be what was damaged.
                    self.rx_start += 2;
                    let k = slot_of[id as usize];
                    if k != u8::MAX && !done[k as usize] {
                        self.stats.checksum_errors += 1;
                        report(k as usize, Err(ErrorKind::Checksum), &mut done, &mut remaining);
                    }
                }
                Decoded::Garbage { skip } => {
                    self.stats.garbage_bytes += skip as u64;
                    self.rx_start += skip;
                }
                Decoded::TooLong { consumed } => self.rx_start += consumed,
                Decoded::NeedMore => {
                    let have = self.rx_end - self.rx_start;
                    if !self.receive_more((remaining * per_status).saturating_sub(have))? {
                        partial = have > 0;
                        break;
                    }
                }
            }
        }
        // Bytes beyond the replies expected (a late reply to an earlier transaction, or a
        // second copy) are counted, not parsed.
        if !partial {
            self.stats.late_bytes += (self.rx_end - self.rx_start) as u64;
            self.rx_start = self.rx_end;
        }
        // Whoever did not answer: the first of them timed out mid-reply if bytes were left.
        for k in 0..ids.len() {
            if !done[k] {
                let kind = if partial {
                    partial = false;
                    self.stats.timeouts += 1;
                    ErrorKind::Timeout
                } else {
                    self.stats.no_response += 1;
                    ErrorKind::NoResponse
                };
                report(k, Err(kind), &mut done, &mut remaining);
            }
        }
        Ok(())
    }
}
