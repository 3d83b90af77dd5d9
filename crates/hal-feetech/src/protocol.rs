//! Feetech SCS/STS packet codec: framing, checksum, status error bits, words and
//! sign-magnitude fields.
//!
//! Shared by the backend (which encodes instructions and decodes status packets) and the
//! emulator (the other way round). Every function here is pure and allocation-free when the
//! output `Vec` already has the capacity it needs; [`decode`] never panics on any input.
//!
//! # The packet
//! `FF FF ID LEN X PARAMS… CHK`, where `X` is the instruction of an instruction packet and the
//! error byte of a status packet, `LEN` counts `X`, the parameters and `CHK`, and
//! `CHK = ~(ID + LEN + X + ΣPARAMS) & 0xFF` (vendor SDK `feetech-servo-sdk` 1.0.0,
//! `scservo_sdk/protocol_packet_handler.py`, `txPacket` and `rxPacket`). There is no byte
//! stuffing and no CRC: a header can appear inside the parameters, so a reader resynchronises
//! on the checksum, not on the header alone.
//!
//! ```
//! use aplomb_hal_feetech::protocol::{self, Decoded, Instruction};
//!
//! let mut packet = Vec::with_capacity(16);
//! // Read 2 bytes at address 56 (Present Position) of servo 1.
//! protocol::encode(&mut packet, 1, Instruction::Read as u8, &[56, 2]);
//! assert_eq!(packet, [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x38, 0x02, 0xBE]);
//!
//! let mut params = [0u8; 8];
//! match protocol::decode(&packet, &mut params) {
//!     Decoded::Packet { consumed, id, first, param_len } => {
//!         assert_eq!((consumed, id, first, param_len), (8, 1, 0x02, 2));
//!         assert_eq!(&params[..2], &[56, 2]);
//!     }
//!     other => panic!("{other:?}"),
//! }
//! ```

use aplomb_hal::FaultFlags;

/// The two header bytes of every packet.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// The broadcast id (`BROADCAST_ID = 0xFE`, `scservo_sdk/scservo_def.py`).
pub const BROADCAST_ID: u8 = 0xFE;
/// The highest id a servo can have: a status with an id above `0xFD` is rejected by the SDK's
/// `rxPacket`, and the STS memory table gives ID (address 5) the range 0–253.
pub const MAX_ID: u8 = 0xFD;
/// Bytes of a packet besides its parameters: header (2), id, length, instruction or error,
/// checksum.
pub const OVERHEAD: usize = 6;
/// The longest packet, in bytes (`TXPACKET_MAX_LEN = 250`, `protocol_packet_handler.py`):
/// the SDK refuses to send a longer one, and a servo is not known to accept one.
pub const MAX_PACKET: usize = 250;
/// The most parameters one packet carries.
pub const MAX_PARAMS: usize = MAX_PACKET - OVERHEAD;

/// Instruction codes.
///
/// Ping to Sync Write as `INST_*` in `scservo_sdk/scservo_def.py` (`feetech-servo-sdk` 1.0.0);
/// Reset as `INST_RESET = 10` in the vendor's newer SDK (github.com/ftservo/FTServo_Python,
/// `scservo_sdk/scservo_def.py`, and its `hls/reset.py`: "servo state reset, clears the turn
/// count").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Instruction {
    /// Ping: a status without data.
    Ping = 0x01,
    /// Read `len` bytes at `addr`.
    Read = 0x02,
    /// Write bytes at `addr`.
    Write = 0x03,
    /// Write, applied on Action.
    RegWrite = 0x04,
    /// Apply a registered write.
    Action = 0x05,
    /// Reset the servo's state (clears the multi-turn count).
    Reset = 0x0A,
    /// Same block from several ids, one status each, in list order.
    SyncRead = 0x82,
    /// Same block to several ids, no reply.
    SyncWrite = 0x83,
}

/// Status error bits (`ERRBIT_*`, `scservo_sdk/protocol_packet_handler.py`); the Status
/// register (address 65 of the STS memory table) has the same layout.
pub mod error_bit {
    /// Input voltage out of range (`ERRBIT_VOLTAGE`).
    pub const VOLTAGE: u8 = 1 << 0;
    /// Angle (magnetic encoder) sensor error (`ERRBIT_ANGLE`).
    pub const ANGLE_SENSOR: u8 = 1 << 1;
    /// Overheating (`ERRBIT_OVERHEAT`).
    pub const OVERHEAT: u8 = 1 << 2;
    /// Over-current (`ERRBIT_OVERELE`).
    pub const OVER_CURRENT: u8 = 1 << 3;
    /// Overload (`ERRBIT_OVERLOAD`).
    pub const OVERLOAD: u8 = 1 << 5;
}

/// The [`FaultFlags`] of a status error byte or Status register value; bits the SDK does not
/// name (4 and 6) map to [`FaultFlags::OTHER`]. Bit 7 never reaches here: the SDK's
/// `rxPacket` rejects a status whose error byte is above `0x7F`, and so does
/// [`crate::Link`].
pub fn fault_flags(bits: u8) -> FaultFlags {
    let mut flags = FaultFlags::NONE;
    for (bit, flag) in [
        (error_bit::VOLTAGE, FaultFlags::INPUT_VOLTAGE),
        (error_bit::ANGLE_SENSOR, FaultFlags::ENCODER),
        (error_bit::OVERHEAT, FaultFlags::OVERHEAT),
        (error_bit::OVER_CURRENT, FaultFlags::ELECTRICAL),
        (error_bit::OVERLOAD, FaultFlags::OVERLOAD),
    ] {
        if bits & bit != 0 {
            flags |= flag;
        }
    }
    if bits
        & !(error_bit::VOLTAGE
            | error_bit::ANGLE_SENSOR
            | error_bit::OVERHEAT
            | error_bit::OVER_CURRENT
            | error_bit::OVERLOAD)
        != 0
    {
        flags |= FaultFlags::OTHER;
    }
    flags
}

/// The checksum of a packet's body (id, length, instruction or error, parameters):
/// `~Σ & 0xFF`.
pub fn checksum(body: &[u8]) -> u8 {
    !body.iter().fold(0u8, |sum, &b| sum.wrapping_add(b))
}

/// Encodes one packet into `out` (cleared first). Allocation-free when `out` has capacity
/// for the result. `params` longer than [`MAX_PARAMS`] is the caller's error (debug assert).
pub fn encode(out: &mut Vec<u8>, id: u8, first: u8, params: &[u8]) {
    begin(out, id, first);
    out.extend_from_slice(params);
    finish(out);
}

/// Starts a packet in `out` (cleared first); push the parameters, then call [`finish`].
pub fn begin(out: &mut Vec<u8>, id: u8, first: u8) {
    out.clear();
    out.extend_from_slice(&[0xFF, 0xFF, id, 0, first]);
}

/// Completes a packet started with [`begin`]: sets the length, appends the checksum.
pub fn finish(out: &mut Vec<u8>) {
    debug_assert!(out.len() < MAX_PACKET, "a Feetech packet holds at most {MAX_PARAMS} parameters");
    // LEN counts the byte after it, the parameters and the checksum to come.
    out[3] = (out.len() - 4 + 1) as u8;
    let chk = checksum(&out[2..]);
    out.push(chk);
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
    /// A whole frame whose checksum does not match: `consumed` bytes if its length byte is
    /// right. Its length may be what was damaged, so a reader that wants every later packet
    /// drops only the header (2 bytes) and decodes again.
    BadChecksum {
        /// Bytes of the frame by its length byte.
        consumed: usize,
        /// The id byte as received.
        id: u8,
    },
    /// A whole, valid packet of `consumed` bytes; its parameters are the first `param_len`
    /// bytes of the `params` buffer.
    Packet {
        /// Bytes of the packet.
        consumed: usize,
        /// The packet id.
        id: u8,
        /// The instruction (instruction packet) or the error byte (status packet).
        first: u8,
        /// Number of parameters written into `params`.
        param_len: usize,
    },
    /// A valid packet with more parameters than `params` holds.
    TooLong {
        /// Bytes of the packet.
        consumed: usize,
    },
}

/// Decodes the packet at the start of `input`, copying its parameters into `params`.
///
/// Leading bytes that are not a header are reported as [`Decoded::Garbage`]; so is a header
/// followed by an id above [`MAX_ID`] other than the broadcast id (a third `FF`, say) or by a
/// length below 2, as the SDK's `rxPacket` drops them. Never panics.
pub fn decode(input: &[u8], params: &mut [u8]) -> Decoded {
    let Some(start) = input.windows(2).position(|w| w == HEADER) else {
        // Keep a trailing FF: it may be the first header byte.
        let keep = usize::from(input.last() == Some(&0xFF));
        return if input.len() > keep { Decoded::Garbage { skip: input.len() - keep } } else { Decoded::NeedMore };
    };
    if start > 0 {
        return Decoded::Garbage { skip: start };
    }
    if input.len() < 4 {
        return Decoded::NeedMore;
    }
    let (id, length) = (input[2], input[3] as usize);
    if (id > MAX_ID && id != BROADCAST_ID) || length < 2 {
        return Decoded::Garbage { skip: 1 };
    }
    let total = 4 + length;
    if input.len() < total {
        return Decoded::NeedMore;
    }
    if checksum(&input[2..total - 1]) != input[total - 1] {
        return Decoded::BadChecksum { consumed: total, id };
    }
    let raw = &input[5..total - 1];
    match params.get_mut(..raw.len()) {
        Some(out) => {
            out.copy_from_slice(raw);
            Decoded::Packet { consumed: total, id, first: input[4], param_len: raw.len() }
        }
        None => Decoded::TooLong { consumed: total },
    }
}

/// Byte order of two-byte fields: STS and SMS servos little-endian, SCS servos big-endian
/// (`PacketHandler(protocol_end)` and `SCS_MAKEWORD` in `scservo_sdk/scservo_def.py`: end 0
/// puts the low byte first, end 1 the high byte; LeRobot's `MODEL_PROTOCOL` in
/// `lerobot/motors/feetech/tables.py` gives 0 for the STS/SMS series and 1 for SCS).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endian {
    /// Low byte first (STS, SMS).
    Little,
    /// High byte first (SCS).
    Big,
}

impl Endian {
    /// The word of two bytes as they come on the wire.
    pub fn word(self, bytes: [u8; 2]) -> u16 {
        match self {
            Endian::Little => u16::from_le_bytes(bytes),
            Endian::Big => u16::from_be_bytes(bytes),
        }
    }

    /// The two bytes of `word` in wire order.
    pub fn bytes(self, word: u16) -> [u8; 2] {
        match self {
            Endian::Little => word.to_le_bytes(),
            Endian::Big => word.to_be_bytes(),
        }
    }
}

/// The value of a sign-magnitude field whose sign is bit `sign_bit`: bits below it are the
/// magnitude, bits above it are ignored (`decode_sign_magnitude`,
/// `lerobot/motors/encoding_utils.py`; the bits per register in `STS_SMS_SERIES_ENCODINGS_TABLE`
/// of `lerobot/motors/feetech/tables.py`: positions and speeds 15, Homing Offset 11, load 10).
pub fn from_sign_magnitude(raw: u16, sign_bit: u8) -> i32 {
    let magnitude = (raw & ((1u16 << sign_bit) - 1)) as i32;
    if raw & (1 << sign_bit) != 0 {
        -magnitude
    } else {
        magnitude
    }
}

/// The sign-magnitude field of `value`, its magnitude clamped to the field
/// (`(1 << sign_bit) − 1`; LeRobot's `encode_sign_magnitude` refuses a larger one instead).
pub fn to_sign_magnitude(value: i32, sign_bit: u8) -> u16 {
    let max = (1u32 << sign_bit) - 1;
    let magnitude = value.unsigned_abs().min(max) as u16;
    if value < 0 {
        magnitude | (1 << sign_bit)
    } else {
        magnitude
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_match_the_vendor_formula_written_out() {
        // ~(ID + LEN + INST + Σparams) & 0xFF, summed in a wide integer.
        let reference = |body: &[u8]| (!body.iter().map(|&b| b as u32).sum::<u32>() & 0xFF) as u8;
        for body in [&[1u8, 2, 1][..], &[0xFE, 0x0A, 0x83, 42, 2, 1, 0x00, 0x08, 2, 0xFF, 0x0F], &[0xFD; 200]] {
            assert_eq!(checksum(body), reference(body));
        }
        // Ping of id 1: FF FF 01 02 01 FB.
        let mut packet = Vec::new();
        encode(&mut packet, 1, Instruction::Ping as u8, &[]);
        assert_eq!(packet, [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB]);
    }

    #[test]
    fn a_header_inside_the_parameters_does_not_break_the_frame() {
        let mut packet = Vec::new();
        encode(&mut packet, 3, 0x00, &[0xFF, 0xFF, 0x01, 0x02]);
        let mut out = [0u8; 8];
        assert_eq!(decode(&packet, &mut out), Decoded::Packet { consumed: 10, id: 3, first: 0, param_len: 4 });
        assert_eq!(&out[..4], &[0xFF, 0xFF, 0x01, 0x02]);
    }

    #[test]
    fn garbage_is_skipped_a_partial_header_kept_and_a_bad_checksum_named() {
        let mut out = [0u8; 8];
        assert_eq!(decode(&[1, 2, 3, 0xFF], &mut out), Decoded::Garbage { skip: 3 });
        assert_eq!(decode(&[0xFF], &mut out), Decoded::NeedMore);
        assert_eq!(decode(&[0xFF, 0xFF, 0x01], &mut out), Decoded::NeedMore);
        // FF FF FF 01 …: the first FF is a preamble byte, the id cannot be 0xFF.
        assert_eq!(decode(&[0xFF, 0xFF, 0xFF, 0x01, 0x02], &mut out), Decoded::Garbage { skip: 1 });
        let mut packet = Vec::new();
        encode(&mut packet, 7, 0x01, &[]);
        packet[5] ^= 1;
        assert_eq!(decode(&packet, &mut out), Decoded::BadChecksum { consumed: 6, id: 7 });
    }

    #[test]
    fn words_and_sign_magnitude_fields_as_the_tables_define_them() {
        assert_eq!(Endian::Little.word([0x09, 0x03]), 777);
        assert_eq!(Endian::Big.word([0x05, 0x04]), 1284);
        assert_eq!(Endian::Big.bytes(0x1234), [0x12, 0x34]);
        // Homing Offset −1470 has bit 11 set and magnitude 1470.
        assert_eq!(to_sign_magnitude(-1470, 11), 0x0800 | 1470);
        assert_eq!(from_sign_magnitude(0x0800 | 1470, 11), -1470);
        // A load with bit 10 set is negative; bits above the sign bit are ignored.
        assert_eq!(from_sign_magnitude(0x0400 | 300, 10), -300);
        assert_eq!(from_sign_magnitude(0xF000 | 300, 10), 300);
        // A position beyond 15 bits is clamped, not wrapped into the sign.
        assert_eq!(to_sign_magnitude(40_000, 15), 0x7FFF);
        assert_eq!(to_sign_magnitude(-5, 15), 0x8005);
        for v in [-2047, -1, 0, 1, 2047] {
            assert_eq!(from_sign_magnitude(to_sign_magnitude(v, 11), 11), v);
        }
    }

    #[test]
    fn status_bits_map_to_their_flags() {
        assert_eq!(fault_flags(error_bit::OVERLOAD), FaultFlags::OVERLOAD);
        assert_eq!(fault_flags(error_bit::ANGLE_SENSOR), FaultFlags::ENCODER);
        assert_eq!(
            fault_flags(error_bit::OVER_CURRENT | error_bit::VOLTAGE),
            FaultFlags::ELECTRICAL | FaultFlags::INPUT_VOLTAGE
        );
        assert_eq!(fault_flags(error_bit::OVERHEAT), FaultFlags::OVERHEAT);
        assert_eq!(fault_flags(1 << 4), FaultFlags::OTHER);
        assert!(fault_flags(0).is_empty());
    }
}
