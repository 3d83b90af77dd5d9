//! Dynamixel Protocol 2.0 packet codec: CRC, byte stuffing, framing.
//!
//! Shared by the backend (which encodes instructions and decodes status packets) and the
//! emulator (the other way round). Every function here is pure and allocation-free when the
//! output `Vec` already has the capacity it needs; [`decode`] never panics on any input.
//!
//! ```
//! use aplomb_hal_dynamixel::protocol::{self, Decoded, Instruction};
//!
//! let mut packet = Vec::with_capacity(16);
//! protocol::encode(&mut packet, 1, Instruction::Ping as u8, &[]);
//! assert_eq!(packet, [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E]);
//!
//! let mut params = [0u8; 16];
//! match protocol::decode(&packet, &mut params) {
//!     Decoded::Packet { consumed, id, instruction, param_len } => {
//!         assert_eq!((consumed, id, instruction, param_len), (10, 1, 0x01, 0));
//!     }
//!     other => panic!("{other:?}"),
//! }
//! ```

/// The four header bytes of every packet.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id.
pub const BROADCAST_ID: u8 = 0xFE;
/// Bytes before the instruction byte: header (4), id, length (2).
pub const PREFIX_LEN: usize = 7;
/// Bytes of a packet besides its parameters: prefix, instruction, CRC.
pub const OVERHEAD: usize = PREFIX_LEN + 1 + 2;

/// Instruction codes (E-P2 instruction table).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Instruction {
    /// Ping: who are you.
    Ping = 0x01,
    /// Read `len` bytes at `addr`.
    Read = 0x02,
    /// Write bytes at `addr`.
    Write = 0x03,
    /// Write, applied on Action.
    RegWrite = 0x04,
    /// Apply a registered write.
    Action = 0x05,
    /// Factory reset.
    FactoryReset = 0x06,
    /// Reboot.
    Reboot = 0x08,
    /// Clear the multi-turn counter.
    Clear = 0x10,
    /// The instruction byte of a status packet.
    Status = 0x55,
    /// Same block from several ids, one status each.
    SyncRead = 0x82,
    /// Same block to several ids, no reply.
    SyncWrite = 0x83,
    /// Same block from several ids, one combined status.
    FastSyncRead = 0x8A,
    /// Different blocks from several ids, one status each.
    BulkRead = 0x92,
    /// Different blocks to several ids, no reply.
    BulkWrite = 0x93,
    /// Different blocks from several ids, one combined status.
    FastBulkRead = 0x9A,
}

/// The CRC-16 table for polynomial 0x8005 (CRC-16/BUYPASS: init 0, no reflection, no xor-out).
const CRC_TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x8005 } else { crc << 1 };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// Continues a CRC-16/BUYPASS over `bytes` from the register value `crc` (start with 0).
///
/// The register equals the CRC of everything fed so far, so a Fast Sync Read block can be
/// checked by continuing from the previous block's stated CRC.
pub fn crc_update(mut crc: u16, bytes: &[u8]) -> u16 {
    for &byte in bytes {
        let index = ((crc >> 8) as u8 ^ byte) as usize;
        crc = (crc << 8) ^ CRC_TABLE[index];
    }
    crc
}

/// The CRC-16/BUYPASS of `bytes`.
pub fn crc(bytes: &[u8]) -> u16 {
    crc_update(0, bytes)
}

/// Encodes one packet into `out` (cleared first): header, id, length, instruction, the
/// parameters byte-stuffed, CRC. Allocation-free when `out` has capacity for the result.
pub fn encode(out: &mut Vec<u8>, id: u8, instruction: u8, params: &[u8]) {
    begin(out, id, instruction);
    out.extend_from_slice(params);
    finish(out);
}

/// Starts a packet in `out` (cleared first); push the raw parameters, then call [`finish`].
pub fn begin(out: &mut Vec<u8>, id: u8, instruction: u8) {
    out.clear();
    out.extend_from_slice(&HEADER);
    out.extend_from_slice(&[id, 0, 0, instruction]);
}

/// Completes a packet started with [`begin`]: stuffs the parameters, sets the length, appends
/// the CRC.
pub fn finish(out: &mut Vec<u8>) {
    stuff_from(out, PREFIX_LEN + 1);
    set_length_and_crc(out);
}

/// Sets the length field and appends the CRC, without stuffing. Fast Sync Read replies are
/// sent this way (E-P2: they are not byte-stuffed).
pub fn set_length_and_crc(out: &mut Vec<u8>) {
    let length = (out.len() - PREFIX_LEN + 2) as u16;
    out[5..7].copy_from_slice(&length.to_le_bytes());
    let crc = crc(out);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Inserts an `FD` after every `FF FF FD` that ends at index `start` or later.
fn stuff_from(out: &mut Vec<u8>, start: usize) {
    let mut i = start.max(2);
    while i < out.len() {
        if out[i] == 0xFD && out[i - 1] == 0xFF && out[i - 2] == 0xFF && i >= PREFIX_LEN {
            out.insert(i + 1, 0xFD);
            i += 2;
        } else {
            i += 1;
        }
    }
}

/// What [`decode`] found at the start of its input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decoded {
    /// Not enough bytes yet for a whole packet (the input may start with a header).
    NeedMore,
    /// The first `skip` bytes cannot start a packet; drop them and decode again.
    Garbage {
        /// Bytes to drop.
        skip: usize,
    },
    /// A whole packet whose CRC does not match; `consumed` bytes make it up.
    BadCrc {
        /// Bytes of the packet.
        consumed: usize,
        /// The id byte as received.
        id: u8,
    },
    /// A whole, valid packet of `consumed` bytes; its de-stuffed parameters are the first
    /// `param_len` bytes of the `params` buffer.
    Packet {
        /// Bytes of the packet.
        consumed: usize,
        /// The packet id.
        id: u8,
        /// Its instruction byte (`0x55` for a status).
        instruction: u8,
        /// Number of parameters written into `params`.
        param_len: usize,
    },
    /// A valid packet with more parameters than `params` holds.
    TooLong {
        /// Bytes of the packet.
        consumed: usize,
    },
}

/// Decodes the packet at the start of `input`, de-stuffing its parameters into `params`.
///
/// Leading bytes that are not a header are reported as [`Decoded::Garbage`]. A packet whose
/// parameters contain an *unstuffed* `FF FF FD xx` (as the ROBOTIS Python SDK 4.1.0 sends,
/// see servo-buses.md 2.2) decodes to those bytes unchanged, since only `FF FF FD FD` is
/// de-stuffed. Never panics.
pub fn decode(input: &[u8], params: &mut [u8]) -> Decoded {
    // Find the header.
    let Some(start) = find_header(input) else {
        // Keep a possible partial header at the end.
        let keep = partial_header_suffix(input);
        return if input.len() > keep { Decoded::Garbage { skip: input.len() - keep } } else { Decoded::NeedMore };
    };
    if start > 0 {
        return Decoded::Garbage { skip: start };
    }
    if input.len() < PREFIX_LEN {
        return Decoded::NeedMore;
    }
    let id = input[4];
    let length = u16::from_le_bytes([input[5], input[6]]) as usize;
    if length < 3 {
        // Cannot hold an instruction and a CRC: not a packet start.
        return Decoded::Garbage { skip: 1 };
    }
    let total = PREFIX_LEN + length;
    if input.len() < total {
        return Decoded::NeedMore;
    }
    let stated = u16::from_le_bytes([input[total - 2], input[total - 1]]);
    if crc(&input[..total - 2]) != stated {
        return Decoded::BadCrc { consumed: total, id };
    }
    let instruction = input[PREFIX_LEN];
    let raw = &input[PREFIX_LEN + 1..total - 2];
    match destuff(input, PREFIX_LEN + 1, raw.len(), params) {
        Some(param_len) => Decoded::Packet { consumed: total, id, instruction, param_len },
        None => Decoded::TooLong { consumed: total },
    }
}

/// Copies `count` bytes of `packet` from `start` into `out`, dropping the stuffed `FD` of
/// every `FF FF FD FD`; `None` if `out` is too small.
fn destuff(packet: &[u8], start: usize, count: usize, out: &mut [u8]) -> Option<usize> {
    let end = start + count;
    let mut written = 0;
    let mut i = start;
    while i < end {
        let byte = packet[i];
        *out.get_mut(written)? = byte;
        written += 1;
        if byte == 0xFD
            && i >= 2
            && packet[i - 1] == 0xFF
            && packet[i - 2] == 0xFF
            && i + 1 < end
            && packet[i + 1] == 0xFD
        {
            i += 2;
        } else {
            i += 1;
        }
    }
    Some(written)
}

/// Index of the first complete `FF FF FD 00` in `input`.
pub fn find_header(input: &[u8]) -> Option<usize> {
    input.windows(4).position(|w| w == HEADER)
}

/// Length of the longest suffix of `input` that is a proper prefix of the header.
fn partial_header_suffix(input: &[u8]) -> usize {
    (1..HEADER.len()).rev().find(|&n| input.len() >= n && input[input.len() - n..] == HEADER[..n]).unwrap_or(0)
}

/// Status ERR byte: bit 7 (Alert) means "read Hardware Error Status".
pub const ERR_ALERT: u8 = 0x80;
/// Status error numbers (bits 6–0 of ERR).
pub mod error_number {
    /// Result Fail.
    pub const RESULT_FAIL: u8 = 0x01;
    /// Undefined instruction, or Action without Reg Write.
    pub const INSTRUCTION: u8 = 0x02;
    /// The servo received a packet with a bad CRC.
    pub const CRC: u8 = 0x03;
    /// Value out of range.
    pub const DATA_RANGE: u8 = 0x04;
    /// Too short for the instruction.
    pub const DATA_LENGTH: u8 = 0x05;
    /// Value beyond a limit.
    pub const DATA_LIMIT: u8 = 0x06;
    /// Read-only, write-only, undefined or EEPROM while torque on.
    pub const ACCESS: u8 = 0x07;
}

/// Bytes on the wire of a Fast Sync Read reply from `count` servos of `data_len` bytes each.
pub const fn fast_sync_reply_len(count: usize, data_len: usize) -> usize {
    8 + count * (data_len + 4)
}

/// Checks one Fast Sync Read block (`ERR ID data CRC`, `block.len() = data_len + 4`).
///
/// `anchor` is the CRC register before the block's `ERR` byte: for the first block, the CRC
/// of the 8 reply-header bytes; for a later block, the previous block's CRC continued over
/// that CRC's two bytes (see [`fast_block_anchors`]). Returns the computed CRC if it matches.
pub fn check_fast_block(anchor: u16, block: &[u8]) -> Option<u16> {
    if block.len() < 4 {
        return None;
    }
    let (body, crc_bytes) = block.split_at(block.len() - 2);
    let computed = crc_update(anchor, body);
    (computed == u16::from_le_bytes([crc_bytes[0], crc_bytes[1]])).then_some(computed)
}

/// The two candidate anchors for the block after `previous`: continuing from its stated CRC
/// (right when its data was corrupted but its CRC arrived intact), and continuing from the
/// CRC computed over what arrived (right when only its CRC bytes were corrupted). The sender
/// of the next block computed its cumulative CRC over the bytes as sent, so one of the two
/// is right whenever a single field of `previous` was damaged.
pub fn fast_block_anchors(previous_anchor: u16, previous: &[u8]) -> [u16; 2] {
    let n = previous.len().saturating_sub(2);
    let stated = match previous.get(n..n + 2) {
        Some(b) => u16::from_le_bytes([b[0], b[1]]),
        None => 0,
    };
    let computed = crc_update(previous_anchor, &previous[..n]);
    [crc_update(stated, &stated.to_le_bytes()), crc_update(computed, &computed.to_le_bytes())]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_buypass_check_value_and_the_manual_examples() {
        assert_eq!(crc(b"123456789"), 0xFEE8);
        // Bitwise reference implementation, independent of the table.
        let bitwise = |bytes: &[u8]| {
            let mut crc: u16 = 0;
            for &b in bytes {
                crc ^= (b as u16) << 8;
                for _ in 0..8 {
                    crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x8005 } else { crc << 1 };
                }
            }
            crc
        };
        for sample in [&b"123456789"[..], &[0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x03], &[0u8; 40]] {
            assert_eq!(crc(sample), bitwise(sample));
        }
        // E-P2 ping status example: FF FF FD 00 01 07 00 55 00 06 04 26 → CRC 65 5D.
        assert_eq!(crc(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26]), 0x5D65);
    }

    #[test]
    fn stuffing_round_trips_and_grows_the_length() {
        let params = [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD];
        let mut packet = Vec::new();
        encode(&mut packet, 1, Instruction::Write as u8, &params);
        // Two stuffed FDs: length = 9 params + 2 + 3.
        assert_eq!(u16::from_le_bytes([packet[5], packet[6]]), 14);
        assert_eq!(&packet[8..20], &[0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, packet[19]]);
        let mut out = [0u8; 32];
        let Decoded::Packet { param_len, consumed, .. } = decode(&packet, &mut out) else { panic!() };
        assert_eq!(consumed, packet.len());
        assert_eq!(&out[..param_len], &params);
    }

    #[test]
    fn an_unstuffed_header_inside_parameters_is_accepted_as_is() {
        // What the Python SDK sends for write4(116, 0x00FDFFFF): LEN 9, no stuffing.
        let mut packet = vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x09, 0x00, 0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00];
        let c = crc(&packet);
        packet.extend_from_slice(&c.to_le_bytes());
        let mut out = [0u8; 16];
        let Decoded::Packet { param_len, .. } = decode(&packet, &mut out) else { panic!() };
        assert_eq!(&out[..param_len], &[0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]);
    }

    #[test]
    fn garbage_before_a_header_is_skipped_and_a_partial_header_is_kept() {
        let mut out = [0u8; 8];
        assert_eq!(decode(&[1, 2, 3, 0xFF, 0xFF], &mut out), Decoded::Garbage { skip: 3 });
        assert_eq!(decode(&[0xFF, 0xFF, 0xFD], &mut out), Decoded::NeedMore);
        let mut packet = Vec::new();
        encode(&mut packet, 3, 0x01, &[]);
        packet[9] ^= 1;
        assert_eq!(decode(&packet, &mut out), Decoded::BadCrc { consumed: 10, id: 3 });
    }

    #[test]
    fn fast_sync_read_example_crcs_chain_as_the_manual_shows() {
        // E-P2 Fast Sync Read example: ids 3, 7, 4 each return 4 bytes of present position.
        let mut reply = vec![0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x19, 0x00, 0x55];
        let blocks: [(u8, [u8; 4]); 3] =
            [(3, [0xA6, 0x00, 0x00, 0x00]), (7, [0x1F, 0x08, 0x00, 0x00]), (4, [0xFF, 0x03, 0x00, 0x00])];
        let mut crcs = Vec::new();
        for (id, data) in blocks {
            reply.push(0x00);
            reply.push(id);
            reply.extend_from_slice(&data);
            let c = crc(&reply);
            crcs.push(c);
            reply.extend_from_slice(&c.to_le_bytes());
        }
        assert_eq!(crcs, [0x0884, 0xCA16, 0x9ED1]);
        // Block-wise check with anchors agrees.
        let mut anchor = crc(&reply[..8]);
        for k in 0..3 {
            let block = &reply[8 + k * 8..16 + k * 8];
            assert!(check_fast_block(anchor, block).is_some());
            anchor = fast_block_anchors(anchor, block)[0];
        }
    }
}
