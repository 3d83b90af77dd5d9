//! One Protocol 2.0 bus at the packet level: unicast transactions and group operations,
//! each servo's reply (or the lack of one) reported on its own.

use std::sync::Arc;
use std::time::{Duration, Instant};

use aplomb_hal::{ErrorKind, ServoInfo};

use crate::protocol::{self, Decoded, Instruction, BROADCAST_ID};
use crate::transport::Transport;
use crate::Error;

/// Largest packet handled, in bytes (a Fast Sync Read of 253 servos × 60 bytes fits).
const MAX_PACKET: usize = 16 * 1024;

/// Timing of a [`Link`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkConfig {
    /// Baud rate, to compute the wire time of expected replies.
    pub baud: u32,
    /// How long the line may stay silent, beyond the wire time of what is still expected,
    /// before a missing reply is declared missing. Covers the servos' Return Delay Time and
    /// the USB adapter's latency timer (1 ms when set as recommended, 16 ms by default).
    pub reply_timeout: Duration,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self { baud: 1_000_000, reply_timeout: Duration::from_millis(5) }
    }
}

/// What one servo's slot of a group read holds: the ERR byte and its data, or why not.
pub type SlotResult<'a> = Result<(u8, &'a [u8]), ErrorKind>;

/// Counters of a link, updated in every transaction, never reset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Instructions sent.
    pub instructions: u64,
    /// Valid status packets or Fast blocks received for a slot.
    pub replies: u64,
    /// Expected replies that never came.
    pub no_response: u64,
    /// Replies that started and did not complete.
    pub timeouts: u64,
    /// Replies with a bad CRC.
    pub checksum_errors: u64,
    /// Bytes dropped while looking for a header.
    pub garbage_bytes: u64,
    /// Bytes that arrived after their transaction had stopped waiting, or beyond the replies
    /// a group read expected (replies later than the reply timeout: raise it, or lower the
    /// adapter's latency timer). Protocol 2.0 has no sequence numbers: a reply this late may
    /// have been taken for the next transaction's.
    pub late_bytes: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Bytes received.
    pub bytes_received: u64,
}

/// A Protocol 2.0 bus over a [`Transport`], without knowledge of servo models or units.
///
/// Buffers are sized at construction; no method allocates except [`Link::broadcast_ping`]
/// (which pushes into the caller's `Vec`).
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
            rx: vec![0; MAX_PACKET].into_boxed_slice(),
            rx_start: 0,
            rx_end: 0,
            params: vec![0; MAX_PACKET].into_boxed_slice(),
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

    /// Changes the timing (after a baud-rate change, for example).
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

    /// Sends one instruction to `id` and waits for its status; returns the ERR byte and the
    /// number of data bytes now at the start of the parameter buffer.
    fn unicast(&mut self, id: u8, instruction: u8, params: &[u8], expected_data: usize) -> Result<(u8, usize), Error> {
        protocol::encode(&mut self.tx, id, instruction, params);
        self.send_tx()?;
        let expected = protocol::OVERHEAD + 1 + expected_data;
        loop {
            match protocol::decode(&self.rx[self.rx_start..self.rx_end], &mut self.params) {
                Decoded::Packet { consumed, id: got, instruction: ins, param_len } => {
                    self.rx_start += consumed;
                    // A status of the wrong length is a late reply to something else.
                    let fits = param_len == 1 + expected_data || (param_len == 1 && self.params[0] & 0x7F != 0);
                    if got == id && ins == Instruction::Status as u8 && fits {
                        self.stats.replies += 1;
                        let err = self.params[0];
                        self.params.copy_within(1..param_len, 0);
                        return Ok((err, param_len - 1));
                    }
                }
                Decoded::BadCrc { consumed, id: got } => {
                    self.rx_start += consumed;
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

    /// Sends `instruction` to `id`, expects an error-free status with exactly
    /// `expected_data` data bytes, and returns them.
    fn checked(&mut self, id: u8, instruction: u8, params: &[u8], expected_data: usize) -> Result<&[u8], Error> {
        let (err, n) = self.unicast(id, instruction, params, expected_data)?;
        if err & 0x7F != 0 {
            return Err(Error::Status { port: Arc::clone(&self.port), id, number: err & 0x7F, alert: err & 0x80 != 0 });
        }
        if n != expected_data {
            return Err(Error::Protocol {
                port: Arc::clone(&self.port),
                id,
                what: "reply length does not match the request",
            });
        }
        Ok(&self.params[..n])
    }

    /// Pings `id`.
    pub fn ping(&mut self, id: u8) -> Result<ServoInfo, Error> {
        let data = self.checked(id, Instruction::Ping as u8, &[], 3)?;
        Ok(ServoInfo { id: id as u16, model: u16::from_le_bytes([data[0], data[1]]), firmware: data[2] })
    }

    /// Reads `out.len()` bytes at `address` of servo `id`.
    pub fn read(&mut self, id: u8, address: u16, out: &mut [u8]) -> Result<(), Error> {
        let a = address.to_le_bytes();
        let l = (out.len() as u16).to_le_bytes();
        let data = self.checked(id, Instruction::Read as u8, &[a[0], a[1], l[0], l[1]], out.len())?;
        out.copy_from_slice(data);
        Ok(())
    }

    /// Writes `data` at `address` of servo `id` and waits for its acknowledgement.
    pub fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<(), Error> {
        let mut params = [0u8; 64];
        let Some(slot) = params.get_mut(2..2 + data.len()) else {
            return Err(Error::Config { port: Arc::clone(&self.port), what: format!("write of {} bytes", data.len()) });
        };
        slot.copy_from_slice(data);
        params[..2].copy_from_slice(&address.to_le_bytes());
        self.checked(id, Instruction::Write as u8, &params[..2 + data.len()], 0)?;
        Ok(())
    }

    /// Reboots servo `id` (it acknowledges, then restarts with torque off).
    pub fn reboot(&mut self, id: u8) -> Result<(), Error> {
        self.checked(id, Instruction::Reboot as u8, &[], 0)?;
        Ok(())
    }

    /// Writes `data` at `address` of servo `id` without waiting for a status: what a servo
    /// at Status Return Level 0 or 1 sends back to a Write is nothing (e-manual
    /// `_includes/en/dxl/control_table_status_return_lv.md`), so waiting would only cost the
    /// timeout. Check the effect with a [`Link::read`] where it matters.
    pub fn write_unacknowledged(&mut self, id: u8, address: u16, data: &[u8]) -> Result<(), Error> {
        let mut params = [0u8; 64];
        let Some(slot) = params.get_mut(2..2 + data.len()) else {
            return Err(Error::Config { port: Arc::clone(&self.port), what: format!("write of {} bytes", data.len()) });
        };
        slot.copy_from_slice(data);
        params[..2].copy_from_slice(&address.to_le_bytes());
        protocol::encode(&mut self.tx, id, Instruction::Write as u8, &params[..2 + data.len()]);
        self.send_tx()
    }

    /// Sends a Reboot to servo `id` without waiting for its status (Status Return Level
    /// below 2: none comes).
    pub fn reboot_unacknowledged(&mut self, id: u8) -> Result<(), Error> {
        protocol::encode(&mut self.tx, id, Instruction::Reboot as u8, &[]);
        self.send_tx()
    }

    /// Pings the broadcast id and pushes every servo that answers before `wait` has passed
    /// (253 ping replies take ≈ 35 ms at 1 Mbps and 0.6 s at 57600 baud). Returns the number
    /// of damaged packets seen (answers that collided or were corrupted).
    pub fn broadcast_ping(&mut self, wait: Duration, found: &mut Vec<ServoInfo>) -> Result<usize, Error> {
        protocol::encode(&mut self.tx, BROADCAST_ID, Instruction::Ping as u8, &[]);
        self.send_tx()?;
        let deadline = Instant::now() + wait;
        let mut damaged = 0;
        loop {
            match protocol::decode(&self.rx[self.rx_start..self.rx_end], &mut self.params) {
                Decoded::Packet { consumed, id, instruction, param_len } => {
                    self.rx_start += consumed;
                    if instruction == Instruction::Status as u8 && param_len == 4 {
                        let p = &self.params;
                        found.push(ServoInfo {
                            id: id as u16,
                            model: u16::from_le_bytes([p[1], p[2]]),
                            firmware: p[3],
                        });
                    } else {
                        damaged += 1;
                    }
                }
                Decoded::BadCrc { consumed, .. } | Decoded::TooLong { consumed } => {
                    self.rx_start += consumed;
                    damaged += 1;
                }
                Decoded::Garbage { skip } => {
                    self.rx_start += skip;
                    damaged += 1;
                }
                Decoded::NeedMore => {
                    let now = Instant::now();
                    if now >= deadline {
                        break;
                    }
                    if self.rx_end == self.rx.len() {
                        break;
                    }
                    let n =
                        self.transport.receive(&mut self.rx[self.rx_end..], deadline - now).map_err(|e| self.io(e))?;
                    self.rx_end += n;
                }
            }
        }
        found.sort_by_key(|info| info.id);
        found.dedup_by_key(|info| info.id);
        Ok(damaged)
    }

    /// Sync Write of `len` bytes at `address` to every id of `ids`; `fill(k, data)` writes
    /// the `k`-th servo's bytes. No reply is expected.
    pub fn sync_write(
        &mut self,
        address: u16,
        len: u16,
        ids: &[u8],
        mut fill: impl FnMut(usize, &mut [u8]),
    ) -> Result<(), Error> {
        protocol::begin(&mut self.tx, BROADCAST_ID, Instruction::SyncWrite as u8);
        self.tx.extend_from_slice(&address.to_le_bytes());
        self.tx.extend_from_slice(&len.to_le_bytes());
        for (k, &id) in ids.iter().enumerate() {
            self.tx.push(id);
            let start = self.tx.len();
            self.tx.resize(start + len as usize, 0);
            fill(k, &mut self.tx[start..]);
        }
        protocol::finish(&mut self.tx);
        self.send_tx()
    }

    /// Sync Read (one status per servo) or Fast Sync Read (one combined status) of `len`
    /// bytes at `address` from every id of `ids`; `slot(k, result)` receives the `k`-th
    /// servo's outcome exactly once, in whatever order the replies arrive.
    ///
    /// A missing reply costs one [`LinkConfig::reply_timeout`] of silence for the whole
    /// transaction, not one per servo; a later servo's reply is never taken for an earlier
    /// one's (replies are matched by id).
    pub fn group_read(
        &mut self,
        fast: bool,
        address: u16,
        len: u16,
        ids: &[u8],
        mut slot: impl FnMut(usize, SlotResult<'_>),
    ) -> Result<(), Error> {
        let instruction = if fast { Instruction::FastSyncRead } else { Instruction::SyncRead };
        protocol::begin(&mut self.tx, BROADCAST_ID, instruction as u8);
        self.tx.extend_from_slice(&address.to_le_bytes());
        self.tx.extend_from_slice(&len.to_le_bytes());
        self.tx.extend_from_slice(ids);
        protocol::finish(&mut self.tx);
        self.send_tx()?;

        let mut slot_of = [u8::MAX; 256];
        for (k, &id) in ids.iter().enumerate() {
            slot_of[id as usize] = k as u8;
        }
        let mut done = [false; 256];
        let n = len as usize;
        let partial = if fast {
            let mut partial = false;
            let mut report = |k: usize, result: SlotResult<'_>| {
                if !done[k] {
                    done[k] = true;
                    slot(k, result);
                }
            };
            self.fast_reply(ids.len(), n, &slot_of, &mut report, &mut partial)?;
            partial
        } else {
            self.statuses(&slot_of, ids.len(), &|_| n, &mut done, &mut slot)?
        };
        self.finish_group(ids.len(), partial, &mut done, &mut slot);
        Ok(())
    }

    /// Bulk Read (0x92): `entries[k] = (id, address, len)`, one status per servo in list order
    /// (E-P2 "Bulk Read"); `slot(k, result)` receives the `k`-th entry's outcome exactly once.
    /// Each id at most once. Used where one Sync Read cannot cover the servos (their indirect
    /// data at different addresses, XL330 at 208 and X430 at 224).
    ///
    /// This crate's own encoding: `dynamixel2` 0.9.1 writes every entry at the start of the
    /// parameters (`buffer[i..][..5]` instead of `buffer[i * 5..]`, its
    /// `src/instructions/bulk_read.rs`; fixed upstream after that release).
    pub fn bulk_read(
        &mut self,
        entries: &[(u8, u16, u16)],
        mut slot: impl FnMut(usize, SlotResult<'_>),
    ) -> Result<(), Error> {
        protocol::begin(&mut self.tx, BROADCAST_ID, Instruction::BulkRead as u8);
        for &(id, address, len) in entries {
            self.tx.push(id);
            self.tx.extend_from_slice(&address.to_le_bytes());
            self.tx.extend_from_slice(&len.to_le_bytes());
        }
        protocol::finish(&mut self.tx);
        self.send_tx()?;
        let mut slot_of = [u8::MAX; 256];
        let mut lens = [0usize; 256];
        for (k, &(id, _, len)) in entries.iter().enumerate() {
            slot_of[id as usize] = k as u8;
            lens[k] = len as usize;
        }
        let mut done = [false; 256];
        let partial = self.statuses(&slot_of, entries.len(), &|k| lens[k], &mut done, &mut slot)?;
        self.finish_group(entries.len(), partial, &mut done, &mut slot);
        Ok(())
    }

    /// Receives one status per slot (Sync Read, Bulk Read), matched by id, until each of the
    /// `count` slots has one or the line goes silent; `len(k)` is slot `k`'s data length.
    /// Returns whether bytes of an incomplete reply were left.
    fn statuses(
        &mut self,
        slot_of: &[u8; 256],
        count: usize,
        len: &dyn Fn(usize) -> usize,
        done: &mut [bool; 256],
        slot: &mut dyn FnMut(usize, SlotResult<'_>),
    ) -> Result<bool, Error> {
        let status_len = |k: usize| protocol::OVERHEAD + 1 + len(k);
        let mut remaining = (0..count).filter(|&k| !done[k]).count();
        let mut still: usize = (0..count).filter(|&k| !done[k]).map(status_len).sum();
        while remaining > 0 {
            match protocol::decode(&self.rx[self.rx_start..self.rx_end], &mut self.params) {
                Decoded::Packet { consumed, id, instruction, param_len } => {
                    self.rx_start += consumed;
                    let k = slot_of[id as usize] as usize;
                    if instruction != Instruction::Status as u8 || k >= count || param_len == 0 || done[k] {
                        continue;
                    }
                    let err = self.params[0];
                    let result = if param_len == 1 + len(k) || err & 0x7F != 0 {
                        self.stats.replies += 1;
                        Ok((err, &self.params[1..param_len]))
                    } else {
                        Err(ErrorKind::Protocol)
                    };
                    done[k] = true;
                    remaining -= 1;
                    still = still.saturating_sub(status_len(k));
                    slot(k, result);
                }
                Decoded::BadCrc { consumed, id } => {
                    self.rx_start += consumed;
                    let k = slot_of[id as usize] as usize;
                    if k < count && !done[k] {
                        self.stats.checksum_errors += 1;
                        done[k] = true;
                        remaining -= 1;
                        still = still.saturating_sub(status_len(k));
                        slot(k, Err(ErrorKind::Checksum));
                    }
                }
                Decoded::Garbage { skip } => {
                    self.stats.garbage_bytes += skip as u64;
                    self.rx_start += skip;
                }
                Decoded::TooLong { consumed } => self.rx_start += consumed,
                Decoded::NeedMore => {
                    let have = self.rx_end - self.rx_start;
                    if !self.receive_more(still.saturating_sub(have))? {
                        return Ok(have > 0);
                    }
                }
            }
        }
        Ok(false)
    }

    /// After a group read: counts what arrived beyond the replies expected, and reports every
    /// slot still without a reply (the first of them timed out mid-reply if bytes were left).
    fn finish_group(
        &mut self,
        count: usize,
        mut partial: bool,
        done: &mut [bool; 256],
        slot: &mut dyn FnMut(usize, SlotResult<'_>),
    ) {
        // Bytes beyond the replies expected (a late reply to an earlier transaction, or a
        // second copy) are counted, not parsed.
        if !partial {
            self.stats.late_bytes += (self.rx_end - self.rx_start) as u64;
            self.rx_start = self.rx_end;
        }
        for (k, done) in done.iter_mut().enumerate().take(count) {
            if *done {
                continue;
            }
            let kind = if partial {
                partial = false;
                self.stats.timeouts += 1;
                ErrorKind::Timeout
            } else {
                self.stats.no_response += 1;
                ErrorKind::NoResponse
            };
            *done = true;
            slot(k, Err(kind));
        }
    }

    /// Receives and splits a Fast Sync Read reply of `count` blocks of `n` data bytes.
    fn fast_reply(
        &mut self,
        count: usize,
        n: usize,
        slot_of: &[u8; 256],
        report: &mut dyn FnMut(usize, SlotResult<'_>),
        partial: &mut bool,
    ) -> Result<(), Error> {
        let total = protocol::fast_sync_reply_len(count, n);
        let block_len = n + 4;
        // Find the reply header: FF FF FD 00 FE LEN LEN 55.
        let header_at = loop {
            let window = &self.rx[self.rx_start..self.rx_end];
            if let Some(at) = protocol::find_header(window) {
                if window.len() >= at + 8 {
                    if window[at + 4] == BROADCAST_ID && window[at + 7] == Instruction::Status as u8 {
                        break Some(self.rx_start + at);
                    }
                    self.stats.garbage_bytes += (at + 1) as u64;
                    self.rx_start += at + 1;
                    continue;
                }
            }
            let have = self.rx_end - self.rx_start;
            if !self.receive_more(total.saturating_sub(have))? {
                *partial = have > 0;
                break None;
            }
        };
        let Some(start) = header_at else { return Ok(()) };
        // Receive until every block is in or the line goes silent.
        while self.rx_end - start < total {
            if !self.receive_more(total - (self.rx_end - start))? {
                break;
            }
        }
        let reply = &self.rx[start..self.rx_end];
        // Candidate CRC registers before the next block: exactly one after a valid block;
        // after a damaged one, every register it may have started from (see
        // `protocol::fast_block_anchors`), at most four.
        let mut anchors = [protocol::crc(&reply[..8]); 4];
        let mut candidates = 1;
        let mut offset = 8;
        let mut seen = 0;
        while offset + block_len <= reply.len() && seen < count {
            let block = &reply[offset..offset + block_len];
            let valid = anchors[..candidates].iter().find_map(|&a| protocol::check_fast_block(a, block).map(|_| a));
            let k = slot_of[block[1] as usize];
            match valid {
                Some(anchor) => {
                    if k != u8::MAX {
                        self.stats.replies += 1;
                        report(k as usize, Ok((block[0], &block[2..2 + n])));
                    }
                    anchors[0] = protocol::fast_block_anchors(anchor, block)[0];
                    candidates = 1;
                }
                None => {
                    if k != u8::MAX {
                        self.stats.checksum_errors += 1;
                        report(k as usize, Err(ErrorKind::Checksum));
                    }
                    // The data or the CRC of this block was damaged: keep both possibilities.
                    let mut next = [0u16; 4];
                    let mut m = 0;
                    for &a in &anchors[..candidates] {
                        for candidate in protocol::fast_block_anchors(a, block) {
                            if m < next.len() && !next[..m].contains(&candidate) {
                                next[m] = candidate;
                                m += 1;
                            }
                        }
                    }
                    anchors = next;
                    candidates = m;
                }
            }
            offset += block_len;
            seen += 1;
        }
        *partial = offset < reply.len() && seen < count;
        self.rx_start = (start + offset).min(self.rx_end);
        Ok(())
    }
}
