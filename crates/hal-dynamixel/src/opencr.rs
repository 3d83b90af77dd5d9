//! The OpenCR sub-controller of a ROBOTIS OP3: the servos' power switch and the trunk's IMU,
//! a Protocol 2.0 device on the servo bus (id 200 as it ships).
//!
//! Its control table is the one of the OP3 firmware (ROBOTIS-GIT/OpenCR
//! `arduino/opencr_arduino/opencr/libraries/OP3/examples/opencr_op3/dxl_node_op3.h`,
//! `dxl_mem_op3_t`), which the ROBOTIS framework reads as `OPEN-CR.device`
//! (ROBOTIS-GIT/ROBOTIS-Framework `robotis_device/devices/sensor/OPEN-CR.device`):
//!
//! | address | size | name | unit |
//! |---|---|---|---|
//! | 0 | 2 | model number (0x7400) | |
//! | 2 | 1 | firmware version | |
//! | 3 | 1 | id | |
//! | 4 | 1 | baud rate code (0 = 9600 … 3 = 1 M, 4 = 2 M, …) | |
//! | 5 | 1 | return delay time | 2 µs |
//! | 16 | 1 | status return level | |
//! | 24 | 1 | dynamixel_power: 1 powers the servo bus | |
//! | 25 | 1 | LED (3 bits) | |
//! | 26 | 2 | LED_RGB (5 bits each) | |
//! | 28 | 2 | buzzer (tone, Hz) | |
//! | 30 | 1 | buttons (bits 0–3: S1–S4) | |
//! | 31 | 1 | present voltage | 0.1 V |
//! | 32, 34, 36 | 2 each | gyro x, y, z, signed | 1/16.4 °/s |
//! | 38, 40, 42 | 2 each | accelerometer x, y, z, signed | 1/16384 g |
//! | 44, 46, 48 | 2 each | roll, pitch, yaw, signed | 0.1 ° |
//! | 50 | 1 | imu_control (calibration requests) | |
//!
//! The servos have no power until 1 is written to `dynamixel_power`: the OP3 manager writes it
//! (up to 5 tries) and waits 100 ms before it talks to them (ROBOTIS-GIT/ROBOTIS-OP3
//! `op3_manager/src/op3_manager.cpp`; the users' reports in ROBOTIS-OP3 #136 and OpenCR #173).
//! [`power_up`] does the same.
//!
//! The scaling and axes are the framework's (ROBOTIS-OP3 `open_cr_module/src/open_cr_module.cpp`:
//! `GYRO_FACTOR = 2000 / 32800` °/s, `ACCEL_FACTOR = 2 / 32768` g, x and y negated, z kept):
//! the sensor sits on the trunk turned half a turn about its z axis. The firmware's
//! roll/pitch/yaw (`dxl_hw_op3.cpp`, `dxl_hw_op3_get_rpy`: its fusion's angles × 10) are in
//! that sensor frame too, so roll and pitch change sign the same way.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use aplomb_hal::ErrorKind;

use crate::link::Link;
use crate::transport::Transport;
use crate::Error;

/// Model number of the OP3's OpenCR firmware (`DXL_NODE_OP3_MODLE_NUMBER`).
pub const MODEL_NUMBER: u16 = 0x7400;
/// Its id as it ships.
pub const DEFAULT_ID: u8 = 200;
/// Bytes of its control table (`sizeof(dxl_mem_op3_t)`).
pub const TABLE_BYTES: usize = 51;

/// Register addresses.
pub mod reg {
    /// Model number (2).
    pub const MODEL_NUMBER: u16 = 0;
    /// Firmware version (1).
    pub const FIRMWARE_VERSION: u16 = 2;
    /// Id (1).
    pub const ID: u16 = 3;
    /// Baud rate code (1).
    pub const BAUD_RATE: u16 = 4;
    /// Return delay time (1).
    pub const RETURN_DELAY_TIME: u16 = 5;
    /// Status return level (1).
    pub const STATUS_RETURN_LEVEL: u16 = 16;
    /// Servo power switch (1).
    pub const DYNAMIXEL_POWER: u16 = 24;
    /// LEDs (1).
    pub const LED: u16 = 25;
    /// RGB LED (2).
    pub const LED_RGB: u16 = 26;
    /// Buzzer (2).
    pub const BUZZER: u16 = 28;
    /// Buttons (1).
    pub const BUTTON: u16 = 30;
    /// Present voltage (1).
    pub const PRESENT_VOLTAGE: u16 = 31;
    /// Gyro x (2); y at 34, z at 36.
    pub const GYRO_X: u16 = 32;
    /// Accelerometer x (2); y at 40, z at 42.
    pub const ACC_X: u16 = 38;
    /// Roll (2); pitch at 46, yaw at 48.
    pub const ROLL: u16 = 44;
    /// IMU control (1).
    pub const IMU_CONTROL: u16 = 50;
}

/// The block read every cycle: buttons (30) through yaw (48–49).
pub const SENSOR_BLOCK: (u16, u16) = (reg::BUTTON, 20);

/// Gyro counts per °/s (the framework's `32800 / 2000`).
const GYRO_COUNTS_PER_DEG_S: f64 = 32800.0 / 2000.0;
/// Accelerometer counts per g (the framework's `32768 / 2`).
const ACC_COUNTS_PER_G: f64 = 32768.0 / 2.0;
/// One g in m/s² (standard gravity).
const G: f64 = 9.80665;

/// How a bus treats its OpenCR.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpenCrConfig {
    /// Its id (200 as it ships).
    pub id: u8,
    /// Write 1 to `dynamixel_power` at start when it reads 0 (the servos answer nothing
    /// before). `false` refuses to start with the servos unpowered instead.
    pub power_up: bool,
    /// Read the IMU block after the servos in every cycle.
    pub read_imu: bool,
}

impl Default for OpenCrConfig {
    fn default() -> Self {
        Self { id: DEFAULT_ID, power_up: true, read_imu: true }
    }
}

/// Tries of the power write, and the wait after it, as the OP3 manager does.
pub const POWER_WRITE_TRIES: u32 = 5;
/// Wait after switching the servos on before talking to them (the OP3 manager's 100 ms).
pub const POWER_UP_WAIT: Duration = Duration::from_millis(100);

/// What [`power_up`] found and did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PowerUp {
    /// The OpenCR's id.
    pub id: u8,
    /// Its firmware version.
    pub firmware: u8,
    /// The servos were already powered (`dynamixel_power` read 1): nothing written, no wait.
    pub was_on: bool,
    /// Writes of 1 sent (0 when it was on).
    pub writes: u32,
    /// Time from the first write to the end of the wait.
    pub elapsed: Duration,
}

/// Pings the OpenCR `id`, checks its model, reads `dynamixel_power` and, when it is 0 and
/// `switch_on`, writes 1 (up to [`POWER_WRITE_TRIES`] times, until a status without error
/// comes back) and waits [`POWER_UP_WAIT`].
pub fn power_up<T: Transport>(link: &mut Link<T>, id: u8, switch_on: bool) -> Result<PowerUp, Error> {
    let info = retried(|| link.ping(id))?;
    if info.model != MODEL_NUMBER {
        return Err(Error::Config {
            port: Arc::clone(link.port()),
            what: format!("id {id} answers with model number {}, not an OpenCR ({MODEL_NUMBER})", info.model),
        });
    }
    let mut power = [0u8];
    retried(|| link.read(id, reg::DYNAMIXEL_POWER, &mut power))?;
    if power[0] == 1 {
        return Ok(PowerUp { id, firmware: info.firmware, was_on: true, writes: 0, elapsed: Duration::ZERO });
    }
    if !switch_on {
        return Err(Error::Config {
            port: Arc::clone(link.port()),
            what: format!(
                "the servos are unpowered (OpenCR {id}: dynamixel_power is {}) and powering up is off",
                power[0]
            ),
        });
    }
    let started = Instant::now();
    let mut writes = 0;
    let mut last = None;
    while writes < POWER_WRITE_TRIES {
        writes += 1;
        match link.write(id, reg::DYNAMIXEL_POWER, &[1]) {
            Ok(()) => {
                last = None;
                break;
            }
            Err(e) => last = Some(e),
        }
    }
    if let Some(e) = last {
        return Err(e);
    }
    std::thread::sleep(POWER_UP_WAIT);
    Ok(PowerUp { id, firmware: info.firmware, was_on: false, writes, elapsed: started.elapsed() })
}

fn retried<R>(mut op: impl FnMut() -> Result<R, Error>) -> Result<R, Error> {
    let mut attempt = 0;
    loop {
        match op() {
            Err(Error::NoResponse { .. } | Error::Timeout { .. } | Error::Checksum { .. }) if attempt < 2 => {
                attempt += 1
            }
            result => return result,
        }
    }
}

/// One decoded IMU sample, in the trunk's frame (the sensor's x and y turned back), SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuSample {
    /// Angular velocity in rad/s.
    pub angular_velocity: [f64; 3],
    /// Specific force in m/s² (+g along z when upright and still).
    pub specific_force: [f64; 3],
    /// The firmware's own roll, pitch, yaw in rad.
    pub roll_pitch_yaw: [f64; 3],
    /// Supply voltage in V.
    pub voltage: f64,
    /// Buttons pressed (bits 0–3: S1–S4).
    pub buttons: u8,
}

impl ImuSample {
    /// Decodes the [`SENSOR_BLOCK`] (buttons through yaw, 20 bytes).
    pub fn decode(block: &[u8; 20]) -> Self {
        let word = |address: u16| {
            let at = (address - reg::BUTTON) as usize;
            i16::from_le_bytes([block[at], block[at + 1]]) as f64
        };
        let axes = |first: u16| [-word(first), -word(first + 2), word(first + 4)];
        let gyro = axes(reg::GYRO_X);
        let acc = axes(reg::ACC_X);
        let rpy = axes(reg::ROLL);
        Self {
            angular_velocity: gyro.map(|c| (c / GYRO_COUNTS_PER_DEG_S).to_radians()),
            specific_force: acc.map(|c| c / ACC_COUNTS_PER_G * G),
            roll_pitch_yaw: rpy.map(|c| (c / 10.0).to_radians()),
            voltage: block[(reg::PRESENT_VOLTAGE - reg::BUTTON) as usize] as f64 * 0.1,
            buttons: block[0] & 0x0F,
        }
    }
}

/// The latest IMU reading of a bus's OpenCR, shared with whoever turns it into an estimate.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImuReading {
    /// The last sample read (valid when `last_error` is `None`).
    pub sample: ImuSample,
    /// Samples read.
    pub reads: u64,
    /// Reads that failed (no reply, CRC, status error), the last one's kind in `last_error`.
    pub errors: u64,
    /// The last read's outcome: `None` when it succeeded.
    pub last_error: Option<ErrorKind>,
}

/// An OpenCR attached to a bus: read after the servos in every cycle.
pub struct OpenCr {
    id: u8,
    reading: Arc<Mutex<ImuReading>>,
}

impl OpenCr {
    /// The OpenCR `id`, no reading yet.
    pub fn new(id: u8) -> Self {
        let reading = ImuReading { last_error: Some(ErrorKind::NoResponse), ..ImuReading::default() };
        Self { id, reading: Arc::new(Mutex::new(reading)) }
    }

    /// Its id.
    pub fn id(&self) -> u8 {
        self.id
    }

    /// A handle on the latest reading.
    pub fn reading(&self) -> Arc<Mutex<ImuReading>> {
        Arc::clone(&self.reading)
    }

    /// Reads one sample into the shared reading (a failure is counted there and the previous
    /// sample kept, marked stale by `last_error`). Allocation-free.
    pub fn read<T: Transport>(&mut self, link: &mut Link<T>) {
        use aplomb_hal::Error as _;
        let mut block = [0u8; 20];
        let result = link.read(self.id, SENSOR_BLOCK.0, &mut block);
        let mut reading = self.reading.lock().unwrap_or_else(|e| e.into_inner());
        reading.reads += 1;
        match result {
            Ok(()) => {
                reading.sample = ImuSample::decode(&block);
                reading.last_error = None;
            }
            Err(e) => {
                reading.errors += 1;
                reading.last_error = Some(e.kind());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_framework_s_scaling_and_axes_turn_counts_into_the_trunk_frame() {
        let mut block = [0u8; 20];
        let put = |block: &mut [u8; 20], address: u16, value: i16| {
            let at = (address - reg::BUTTON) as usize;
            block[at..at + 2].copy_from_slice(&value.to_le_bytes());
        };
        block[0] = 0b1001;
        block[1] = 121; // 12.1 V
                        // 1640 counts = 100 °/s about the sensor's x: −100 °/s about the trunk's x
        put(&mut block, reg::GYRO_X, 1640);
        put(&mut block, reg::GYRO_X + 4, -164);
        // upright and still: +1 g on z
        put(&mut block, reg::ACC_X + 4, 16384);
        put(&mut block, reg::ROLL, 105); // 10.5° in the sensor frame
        let s = ImuSample::decode(&block);
        assert!((s.angular_velocity[0] + 100f64.to_radians()).abs() < 1e-12);
        assert!((s.angular_velocity[2] + 10f64.to_radians()).abs() < 1e-12);
        assert_eq!(s.specific_force, [0.0, 0.0, G]);
        assert!((s.roll_pitch_yaw[0] + 10.5f64.to_radians()).abs() < 1e-12);
        assert!((s.voltage - 12.1).abs() < 1e-12);
        assert_eq!(s.buttons, 0b1001);
    }
}
