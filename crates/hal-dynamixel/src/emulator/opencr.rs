//! The OP3's OpenCR as the emulator serves it: the servo bus's power switch and the trunk's
//! IMU, fed by the plant.
//!
//! Everything here follows the OP3 firmware of ROBOTIS-GIT/OpenCR
//! (`arduino/opencr_arduino/opencr/libraries/OP3/examples/opencr_op3/`):
//! - the table (`dxl_node_op3.h`, `dxl_mem_op3_t`): model 0x7400, firmware 2, id 200, baud
//!   code 4, return delay 0, status return level 2 after a factory reset
//!   (`dxl_node_op3_factory_reset`); RAM cleared at start (`dxl_node_op3_reset` clears the whole
//!   table, so `dynamixel_power` starts at 0: the servos are off);
//! - Read of an address past the table, or Write there, gets a Data Length Error; a Write
//!   is acknowledged whatever the status return level (`write()` sends its status before it
//!   writes; the level is stored and never consulted), bytes marked read-only are skipped
//!   silently (`processWrite` writes only `DXL_MEM_ATTR_RW` bytes);
//! - writing `dynamixel_power` switches the servos' supply (`dxl_node_write_byte` →
//!   `dxl_hw_power_enable/disable`);
//! - gyro and accelerometer registers hold the raw sensor counts (`dxl_hw_op3_gyro_get_x` and
//!   friends return `gyroADC` / `accRAW` unchanged), the IMU set to ±2000 °/s and ±2 g
//!   (`libraries/IMU/MPU9250.cpp`, `ICM20648.cpp`: `..._2000DPS`, `..._2G`); roll/pitch/yaw are
//!   the fusion's angles × 10 (`dxl_hw_op3_get_rpy`);
//! - the sensor frame is the trunk's turned half a turn about z: the ROBOTIS framework negates
//!   x and y to get the trunk's (ROBOTIS-OP3 `open_cr_module.cpp`).
//!
//! Not modelled: the IMU calibration requests of `imu_control`, the buzzer and LEDs (stored
//! only), the firmware's low-pass filtering of the supply voltage.

use crate::opencr::{reg, MODEL_NUMBER, TABLE_BYTES};
use crate::protocol::error_number;

use super::plant::{ImuState, STANDARD_GRAVITY};

/// Firmware version the ROBOTIS-GIT/OpenCR OP3 firmware reports (`DXL_NODE_OP3_FW_VER`).
pub const FIRMWARE_VERSION: u8 = 2;

/// Which bytes a Write may change (`dxl_node_op3_reset`'s `DXL_MEM_ATTR_RW`).
fn writable(address: u16) -> bool {
    matches!(address, 3..=5 | 16 | 18..=29 | 50)
}

/// The emulated OpenCR.
pub(super) struct OpenCr {
    pub table: [u8; TABLE_BYTES],
}

impl OpenCr {
    pub fn new(id: u8) -> Self {
        let mut table = [0u8; TABLE_BYTES];
        table[0..2].copy_from_slice(&MODEL_NUMBER.to_le_bytes());
        table[reg::FIRMWARE_VERSION as usize] = FIRMWARE_VERSION;
        table[reg::ID as usize] = id;
        table[reg::BAUD_RATE as usize] = 4;
        table[reg::STATUS_RETURN_LEVEL as usize] = 2;
        Self { table }
    }

    pub fn id(&self) -> u8 {
        self.table[reg::ID as usize]
    }

    pub fn power(&self) -> bool {
        self.table[reg::DYNAMIXEL_POWER as usize] == 1
    }

    pub fn set_power(&mut self, on: bool) {
        self.table[reg::DYNAMIXEL_POWER as usize] = on as u8;
    }

    /// A Read: an error number, or the bytes.
    pub fn read(&self, address: u16, len: u16, out: &mut Vec<u8>) -> Result<(), u8> {
        if address as usize >= TABLE_BYTES || len == 0 {
            return Err(error_number::DATA_LENGTH);
        }
        // bytes past the structure read as zero (the firmware reads its larger buffer)
        out.extend((address..address + len).map(|a| self.table.get(a as usize).copied().unwrap_or(0)));
        Ok(())
    }

    /// A Write: an error number, or Ok with read-only bytes skipped.
    pub fn write(&mut self, address: u16, data: &[u8]) -> Result<(), u8> {
        if address as usize >= TABLE_BYTES || data.is_empty() {
            return Err(error_number::DATA_LENGTH);
        }
        for (k, &byte) in data.iter().enumerate() {
            let a = address + k as u16;
            if (a as usize) < TABLE_BYTES && writable(a) {
                self.table[a as usize] = byte;
            }
        }
        Ok(())
    }

    /// Publishes the trunk's state in the sensor registers, and the supply voltage.
    pub fn publish(&mut self, imu: &ImuState, voltage: f64) {
        let mut put = |address: u16, value: f64| {
            let raw = value.round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
            let a = address as usize;
            self.table[a..a + 2].copy_from_slice(&raw.to_le_bytes());
        };
        // trunk → sensor frame: x and y change sign
        let sensor = |v: [f64; 3]| [-v[0], -v[1], v[2]];
        // ±2000 °/s in ±32800 counts: 16.4 counts per °/s (MPU9250 datasheet scale at FS_SEL 3)
        for (k, w) in sensor(imu.angular_velocity).into_iter().enumerate() {
            put(reg::GYRO_X + 2 * k as u16, w.to_degrees() * 16.4);
        }
        // ±2 g in ±32768 counts
        for (k, f) in sensor(imu.specific_force).into_iter().enumerate() {
            put(reg::ACC_X + 2 * k as u16, f / STANDARD_GRAVITY * 16384.0);
        }
        // the fusion's angles of the sensor frame, 0.1 °: conjugating by the half turn about z
        // maps (roll, pitch, yaw) to (−roll, −pitch, yaw)
        let [roll, pitch, yaw] = imu.roll_pitch_yaw();
        for (k, angle) in [-roll, -pitch, yaw].into_iter().enumerate() {
            put(reg::ROLL + 2 * k as u16, angle.to_degrees() * 10.0);
        }
        self.table[reg::PRESENT_VOLTAGE as usize] = (voltage * 10.0).round().clamp(0.0, 255.0) as u8;
    }

    /// Buttons held (bits 0–3).
    pub fn set_buttons(&mut self, bits: u8) {
        self.table[reg::BUTTON as usize] = bits & 0x0F;
    }
}
