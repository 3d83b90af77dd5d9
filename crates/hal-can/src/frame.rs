//! CAN frames (classic, and CAN FD of up to 8 data bytes) and their time on the wire.

/// A CAN frame of at most 8 data bytes, copied by value: no allocation.
///
/// Classic CAN 2.0, or CAN FD (`fd`, with the bit-rate switch `brs`) of the same size: MIT-mode
/// motors run on CAN FD put their 8-byte frames in FD format (Damiao on a CAN-FD bus), they do
/// not send longer ones. A longer FD frame on the bus is not one of ours and does not parse.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CanFrame {
    id: u32,
    extended: bool,
    remote: bool,
    fd: bool,
    brs: bool,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// The largest standard (11-bit) id.
    pub const MAX_STANDARD_ID: u32 = 0x7FF;
    /// The largest extended (29-bit) id.
    pub const MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

    /// A standard-id data frame; `None` when `id > 0x7FF` or `data` is longer than 8 bytes.
    pub fn standard(id: u16, data: &[u8]) -> Option<Self> {
        Self::new(id as u32, false, false, data)
    }

    /// A data or remote frame; `None` when the id does not fit its format or `data` is longer
    /// than 8 bytes. A remote frame carries `data.len()` as its DLC and no data.
    pub fn new(id: u32, extended: bool, remote: bool, data: &[u8]) -> Option<Self> {
        let max = if extended { Self::MAX_EXTENDED_ID } else { Self::MAX_STANDARD_ID };
        if id > max || data.len() > 8 {
            return None;
        }
        let mut frame = Self { id, extended, remote, fd: false, brs: false, len: data.len() as u8, data: [0; 8] };
        if !remote {
            frame.data[..data.len()].copy_from_slice(data);
        }
        Some(frame)
    }

    /// A remote frame with data length code `len` (≤ 8).
    pub fn remote(id: u32, extended: bool, len: u8) -> Option<Self> {
        if len > 8 {
            return None;
        }
        let max = if extended { Self::MAX_EXTENDED_ID } else { Self::MAX_STANDARD_ID };
        (id <= max).then_some(Self { id, extended, remote: true, fd: false, brs: false, len, data: [0; 8] })
    }

    /// A CAN FD data frame of at most 8 bytes, with or without the bit-rate switch; `None`
    /// when the id does not fit or `data` is longer than 8 bytes.
    pub fn fd(id: u32, extended: bool, brs: bool, data: &[u8]) -> Option<Self> {
        Self::new(id, extended, false, data).map(|f| Self { fd: true, brs, ..f })
    }

    /// This frame's data and id in the other format: FD (with `brs`) or classic.
    pub fn with_format(self, fd: bool, brs: bool) -> Self {
        if self.remote {
            return self;
        }
        Self { fd, brs: fd && brs, ..self }
    }

    /// `true` for a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        self.fd
    }
    /// `true` for a CAN FD frame sent with the bit-rate switch (data phase at the data rate).
    pub fn is_brs(&self) -> bool {
        self.brs
    }

    /// The 11- or 29-bit identifier.
    pub fn id(&self) -> u32 {
        self.id
    }
    /// `true` for a 29-bit identifier.
    pub fn is_extended(&self) -> bool {
        self.extended
    }
    /// `true` for a remote (RTR) frame.
    pub fn is_remote(&self) -> bool {
        self.remote
    }
    /// The data length code (0–8).
    pub fn len(&self) -> usize {
        self.len as usize
    }
    /// `true` when the frame carries no data.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The data bytes (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.len as usize]
        }
    }
    /// Bits on the wire of this classic frame, see [`frame_bits`] (for an FD frame, see
    /// [`fd_frame_time`]).
    pub fn bits(&self, stuffing: Stuffing) -> u32 {
        frame_bits(self.extended, if self.remote { 0 } else { self.len as usize }, stuffing)
    }

    /// Time on the wire of this frame in s, classic or FD.
    pub fn wire_time(&self, bitrate: u32, data_bitrate: u32, stuffing: Stuffing) -> f64 {
        if self.fd {
            fd_frame_time(
                self.extended,
                self.len as usize,
                bitrate,
                if self.brs { data_bitrate } else { bitrate },
                stuffing,
            )
        } else {
            self.bits(stuffing) as f64 / bitrate as f64
        }
    }
}

impl core::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let kind = match (self.fd, self.brs) {
            (false, _) => "",
            (true, false) => "FD ",
            (true, true) => "FD+BRS ",
        };
        if self.extended {
            write!(f, "CanFrame({kind}{:08X}", self.id)?;
        } else {
            write!(f, "CanFrame({kind}{:03X}", self.id)?;
        }
        if self.remote {
            write!(f, " R{})", self.len)
        } else {
            write!(f, " [{}]", self.len)?;
            for b in self.data() {
                write!(f, " {b:02X}")?;
            }
            write!(f, ")")
        }
    }
}

/// Which bit-stuffing assumption a bit count makes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stuffing {
    /// No stuff bits (the best case).
    None,
    /// One stuff bit per 4 bits after the first of the stuffed region (the worst case).
    WorstCase,
}

/// Bits on the wire of a classic CAN data frame with `len` data bytes, including the
/// 3-bit interframe space.
///
/// Standard frame: SOF 1, id 11, RTR 1, IDE 1, r0 1, DLC 4, data 8·len and CRC 15 make
/// 34 + 8·len stuffed bits; CRC delimiter 1, ACK 2, EOF 7 and IFS 3 make 13 unstuffed bits:
/// 111 bits for 8 bytes. Extended: SOF 1, id 11, SRR 1, IDE 1, id 18, RTR 1, r1 r0 2, DLC 4,
/// data and CRC 15 make 54 + 8·len stuffed bits. Worst-case stuffing adds ⌊(n − 1) / 4⌋ bits
/// to a stuffed region of n bits (135 bits for a standard 8-byte frame).
pub const fn frame_bits(extended: bool, len: usize, stuffing: Stuffing) -> u32 {
    let stuffed = if extended { 54 } else { 34 } + 8 * len as u32;
    let stuff = match stuffing {
        Stuffing::None => 0,
        Stuffing::WorstCase => (stuffed - 1) / 4,
    };
    stuffed + stuff + 13
}

/// Time on the wire in s of a CAN FD data frame with `len` ≤ 8 data bytes: the arbitration
/// phase at `bitrate`, the data phase at `data_bitrate` (equal to `bitrate` without the
/// bit-rate switch).
///
/// Arbitration phase (nominal rate): SOF 1, id 11 (extended: 11 + SRR 1 + IDE 1 + 18), RRS 1,
/// IDE 1 (standard), FDF 1, res 1, BRS 1 — 17 bits standard, 36 extended, dynamically stuffed;
/// after the data phase CRC delimiter 1, ACK 2, EOF 7 and IFS 3 make 13 unstuffed bits. Data
/// phase (data rate): ESI 1, DLC 4 and the data, dynamically stuffed; then the stuff count 4
/// and the 17-bit CRC (≤ 16 bytes) with their fixed stuff bits, one before the stuff count
/// and one after every 4 bits: 21 + 6 = 27 bits. Worst-case dynamic stuffing adds ⌊(n − 1)/4⌋
/// to each stuffed region of n bits.
pub fn fd_frame_time(extended: bool, len: usize, bitrate: u32, data_bitrate: u32, stuffing: Stuffing) -> f64 {
    let arbitration = if extended { 36 } else { 17 };
    let data = 5 + 8 * len as u32;
    let stuff = |n: u32| match stuffing {
        Stuffing::None => 0,
        Stuffing::WorstCase => (n - 1) / 4,
    };
    let nominal_bits = arbitration + stuff(arbitration) + 13;
    let data_bits = data + stuff(data) + 27;
    nominal_bits as f64 / bitrate as f64 + data_bits as f64 / data_bitrate as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_bit_counts_match_the_can_2_0_layout() {
        // The CAN 2.0A layout: 111 bits unstuffed, 135 worst case for 8 bytes.
        assert_eq!(frame_bits(false, 8, Stuffing::None), 111);
        assert_eq!(frame_bits(false, 8, Stuffing::WorstCase), 135);
        assert_eq!(frame_bits(false, 0, Stuffing::None), 47);
        // Extended 8-byte frame: 131 bits + ⌊117/4⌋ = 29 stuff bits.
        assert_eq!(frame_bits(true, 8, Stuffing::None), 131);
        assert_eq!(frame_bits(true, 8, Stuffing::WorstCase), 160);
    }

    #[test]
    fn frames_refuse_ids_and_lengths_that_do_not_fit() {
        assert!(CanFrame::standard(0x800, &[]).is_none());
        assert!(CanFrame::standard(0x7FF, &[0; 9]).is_none());
        assert!(CanFrame::new(0x1FFF_FFFF, true, false, &[1, 2]).is_some());
        let rtr = CanFrame::remote(0x123, false, 8).unwrap();
        assert!(rtr.data().is_empty());
        assert_eq!(rtr.len(), 8);
        assert_eq!(format!("{:?}", CanFrame::standard(0x1, &[0xAB]).unwrap()), "CanFrame(001 [1] AB)");
        let fd = CanFrame::fd(0x1, false, true, &[0xAB]).unwrap();
        assert!(fd.is_fd() && fd.is_brs() && fd != CanFrame::standard(0x1, &[0xAB]).unwrap());
        assert_eq!(format!("{fd:?}"), "CanFrame(FD+BRS 001 [1] AB)");
    }

    #[test]
    fn an_fd_frame_with_the_bit_rate_switch_is_shorter_than_a_classic_one() {
        // 8 bytes standard, no stuffing: 30 nominal bits + 69 + 27 = 96 data-phase bits.
        let t = fd_frame_time(false, 8, 1_000_000, 5_000_000, Stuffing::None);
        assert!((t - (30e-6 + 96.0 / 5e6)).abs() < 1e-12, "{t}");
        // Without the switch the FD frame is 126 bits at 1 Mbit/s: longer than classic (111).
        let slow = fd_frame_time(false, 8, 1_000_000, 1_000_000, Stuffing::None);
        assert!((slow - 126e-6).abs() < 1e-12, "{slow}");
        let classic = CanFrame::standard(1, &[0; 8]).unwrap();
        assert!(t < classic.wire_time(1_000_000, 5_000_000, Stuffing::None));
    }
}
