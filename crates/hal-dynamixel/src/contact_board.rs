//! A foot-sensor board on a Dynamixel bus: a Protocol 2.0 device that reports the ground
//! contacts of the robot's feet, each in the frame of its foot.
//!
//! Foot pressure boards for hobby humanoids (FSR cells under each sole, a load-cell
//! plate) sit on the servo bus and answer Ping and Read like a servo. This is the register
//! map aplomb reads; the emulator serves the same map (fed by its plant, e.g. MuJoCo's
//! foot–floor contacts), and a board's firmware can implement it.
//!
//! | address | size | name | unit |
//! |---|---|---|---|
//! | 0 | 2 | Model Number = [`MODEL_NUMBER`] | |
//! | 6 | 1 | Firmware Version | |
//! | 7 | 1 | ID | |
//! | 64 | 2 | Sequence: +1 per new measurement (wraps) | |
//! | 66 | 1 | Count: contacts held, ≤ [`MAX_BOARD_CONTACTS`] | |
//! | 67 | 1 | reserved (0) | |
//! | 68 + 10 k | 1 | contact k: channel (which foot) | |
//! | 69 + 10 k | 1 | reserved (0) | |
//! | 70 + 10 k | 2 × 3 | x, y, z in the channel's foot frame, signed | 0.1 mm |
//! | 76 + 10 k | 2 | normal force, unsigned | 0.1 N |
//!
//! One measurement costs two Reads: the 4-byte header, then `10 · count` bytes (at 1 Mbps
//! with 8 contacts ≈ 0.35 ms of wire time with both status packets).

use std::sync::Arc;

use crate::link::Link;
use crate::transport::Transport;
use crate::Error;

/// Model Number of an aplomb foot-sensor board.
pub const MODEL_NUMBER: u16 = 0x5AB0;
/// Address of the Sequence register.
pub const SEQUENCE: u16 = 64;
/// Address of the Count register.
pub const COUNT: u16 = 66;
/// Address of the first contact.
pub const CONTACTS: u16 = 68;
/// Bytes per contact.
pub const CONTACT_BYTES: usize = 10;
/// The most contacts a board holds.
pub const MAX_BOARD_CONTACTS: usize = 32;
/// Size of the register map.
pub const TABLE_BYTES: usize = CONTACTS as usize + CONTACT_BYTES * MAX_BOARD_CONTACTS;

/// One contact as the board reports it.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BoardContact {
    /// Which foot (the board's channel).
    pub channel: u8,
    /// Contact point in m, in the frame of the channel's foot.
    pub position: [f64; 3],
    /// Normal force in N.
    pub force: f64,
}

impl BoardContact {
    /// The register bytes of this contact (0.1 mm, 0.1 N; out-of-range values saturate).
    pub fn encode(&self) -> [u8; CONTACT_BYTES] {
        let mut out = [0u8; CONTACT_BYTES];
        out[0] = self.channel;
        for (k, x) in self.position.iter().enumerate() {
            let units = (x * 1e4).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
            out[2 + 2 * k..4 + 2 * k].copy_from_slice(&units.to_le_bytes());
        }
        let force = (self.force * 10.0).round().clamp(0.0, u16::MAX as f64) as u16;
        out[8..10].copy_from_slice(&force.to_le_bytes());
        out
    }

    /// A contact from its register bytes.
    pub fn decode(bytes: &[u8; CONTACT_BYTES]) -> Self {
        let i = |k: usize| i16::from_le_bytes([bytes[2 + 2 * k], bytes[3 + 2 * k]]) as f64 * 1e-4;
        Self {
            channel: bytes[0],
            position: [i(0), i(1), i(2)],
            force: u16::from_le_bytes([bytes[8], bytes[9]]) as f64 * 0.1,
        }
    }
}

/// The latest measurement read from a board.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardReading {
    /// The contacts; the first `count` are valid.
    pub contacts: [BoardContact; MAX_BOARD_CONTACTS],
    /// Valid contacts.
    pub count: usize,
    /// The board's Sequence register at this reading.
    pub sequence: u16,
    /// Readings whose Sequence had not moved since the previous one (a stuck board).
    pub unchanged: u64,
    /// Reads that failed (no reply, CRC, bad count), the last one's error kept in `last_error`.
    pub errors: u64,
    /// Readings taken.
    pub reads: u64,
    /// The last read's outcome: `None` when it succeeded.
    pub last_error: Option<aplomb_hal::ErrorKind>,
}

impl Default for BoardReading {
    fn default() -> Self {
        Self {
            contacts: [BoardContact::default(); MAX_BOARD_CONTACTS],
            count: 0,
            sequence: 0,
            unchanged: 0,
            errors: 0,
            reads: 0,
            last_error: Some(aplomb_hal::ErrorKind::NoResponse),
        }
    }
}

impl BoardReading {
    /// The valid contacts.
    pub fn contacts(&self) -> &[BoardContact] {
        &self.contacts[..self.count]
    }
}

/// A board attached to a [`DynamixelBus`](crate::DynamixelBus): read after the servos in
/// every `read_states`, its latest reading shared through [`ContactBoard::reading`].
pub struct ContactBoard {
    id: u8,
    reading: Arc<std::sync::Mutex<BoardReading>>,
    buffer: [u8; CONTACT_BYTES * MAX_BOARD_CONTACTS],
}

impl ContactBoard {
    /// A board with `id`.
    pub fn new(id: u8) -> Self {
        Self {
            id,
            reading: Arc::new(std::sync::Mutex::new(BoardReading::default())),
            buffer: [0; CONTACT_BYTES * MAX_BOARD_CONTACTS],
        }
    }

    /// The board's id.
    pub fn id(&self) -> u8 {
        self.id
    }

    /// A handle on the latest reading (shared with whoever turns it into contacts).
    pub fn reading(&self) -> Arc<std::sync::Mutex<BoardReading>> {
        Arc::clone(&self.reading)
    }

    /// Pings the board and checks its model number.
    pub fn check<T: Transport>(&self, link: &mut Link<T>) -> Result<(), Error> {
        let info = link.ping(self.id)?;
        if info.model != MODEL_NUMBER {
            return Err(Error::Config {
                port: Arc::clone(link.port()),
                what: format!(
                    "id {} answers with model number {}, not a foot-sensor board ({MODEL_NUMBER})",
                    self.id, info.model
                ),
            });
        }
        Ok(())
    }

    /// Reads one measurement into the shared reading; a failure is counted there and the
    /// previous contacts are cleared (a reading that cannot be trusted is no reading).
    pub fn read<T: Transport>(&mut self, link: &mut Link<T>) {
        let result = self.read_into(link);
        let mut reading = self.reading.lock().unwrap_or_else(|e| e.into_inner());
        reading.reads += 1;
        match result {
            Ok((sequence, count)) => {
                if reading.last_error.is_none() && sequence == reading.sequence {
                    reading.unchanged += 1;
                }
                for (k, slot) in reading.contacts[..count].iter_mut().enumerate() {
                    let bytes: &[u8; CONTACT_BYTES] =
                        self.buffer[k * CONTACT_BYTES..(k + 1) * CONTACT_BYTES].try_into().expect("contact bytes");
                    *slot = BoardContact::decode(bytes);
                }
                reading.count = count;
                reading.sequence = sequence;
                reading.last_error = None;
            }
            Err(kind) => {
                reading.errors += 1;
                reading.count = 0;
                reading.last_error = Some(kind);
            }
        }
    }

    fn read_into<T: Transport>(&mut self, link: &mut Link<T>) -> Result<(u16, usize), aplomb_hal::ErrorKind> {
        use aplomb_hal::Error as _;
        let mut header = [0u8; 4];
        link.read(self.id, SEQUENCE, &mut header).map_err(|e| e.kind())?;
        let sequence = u16::from_le_bytes([header[0], header[1]]);
        let count = header[2] as usize;
        if count > MAX_BOARD_CONTACTS {
            return Err(aplomb_hal::ErrorKind::Protocol);
        }
        if count > 0 {
            link.read(self.id, CONTACTS, &mut self.buffer[..count * CONTACT_BYTES]).map_err(|e| e.kind())?;
        }
        Ok((sequence, count))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contacts_survive_their_register_encoding_to_the_unit() {
        let c = BoardContact { channel: 1, position: [0.0875, -0.0265, -0.0305], force: 7.34 };
        let back = BoardContact::decode(&c.encode());
        assert_eq!(back.channel, 1);
        for k in 0..3 {
            assert!((back.position[k] - c.position[k]).abs() <= 0.5e-4);
        }
        assert!((back.force - c.force).abs() <= 0.05);
        // saturation, not wrap-around
        let far = BoardContact { channel: 0, position: [5.0, -5.0, 0.0], force: -1.0 };
        let back = BoardContact::decode(&far.encode());
        assert!(back.position[0] > 3.2 && back.position[1] < -3.2 && back.force == 0.0);
    }
}
