//! The Feetech side of the commands (the buses themselves open through
//! `aplomb_runtime::Buses` like every backend's): LeRobot's calibration file as a calibration
//! (`calibrate --from-lerobot`), and the scan of a port for Feetech servos (`scan --protocol
//! feetech`).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Result};
use aplomb_description::Robot;
use aplomb_hal_feetech::table::{Model as FeetechModel, BAUD_RATES};
use aplomb_hal_feetech::{bus, Link, LinkConfig, SerialTransport};
use aplomb_model::Model;
use aplomb_rig::JointCalibration;

/// The baud rates `--baud` names for Feetech servos: one rate, or `all` (1 Mbps first).
pub fn bauds(text: &str) -> Result<Vec<u32>> {
    if text.eq_ignore_ascii_case("all") {
        return Ok(BAUD_RATES.to_vec());
    }
    let baud: u32 = text.parse().map_err(|_| anyhow::anyhow!("--baud {text}: not a number or `all`"))?;
    if !BAUD_RATES.contains(&baud) {
        bail!("--baud {text}: Feetech servos run at {}", BAUD_RATES.map(|b| b.to_string()).join(", "));
    }
    Ok(vec![baud])
}

/// Scans `port` at each of `bauds` for Feetech servos with ids `ids`: broadcast ping, then
/// one ping per id if needed; prints each servo's id, model and firmware. Returns how many
/// were found.
pub fn scan_port(port: &str, bauds: &[u32], ids: core::ops::RangeInclusive<u16>, timeout_ms: u64) -> usize {
    let mut total = 0;
    for &baud in bauds {
        let transport = match SerialTransport::open(port, baud) {
            Ok(transport) => transport,
            Err(e) => {
                println!("{port} @ {baud}: cannot open: {e}");
                continue;
            }
        };
        let config = LinkConfig { baud, reply_timeout: Duration::from_millis(timeout_ms) };
        let mut link = Link::new(transport, port, config);
        let found = bus::scan(&mut link, ids.clone());
        println!("{port} @ {baud} baud: {} servo(s)", found.len());
        for info in &found {
            let name = FeetechModel::from_number(info.model).map_or("unknown model", |m| m.name);
            println!("  id {:3}  model {:5} {:<14} firmware {}  baud {baud}", info.id, info.model, name, info.firmware);
        }
        total += found.len();
    }
    total
}

/// The calibration of `robot` from LeRobot's calibration file of the arm at `file`
/// ([`aplomb_hal_feetech::lerobot`]): each joint's motor by name, its id checked against the
/// robot file's, LeRobot's zero (the middle of the range) at joint angle `reference[j]`, the
/// range less `margin` as the limits. A motor inverted in LeRobot (drive mode 1) must be
/// `direction: -1` in the robot file already: the file's direction is not rewritten.
pub fn from_lerobot(
    robot: &Robot,
    model: &Model,
    file: &Path,
    reference: &[f64],
    margin: f64,
) -> Result<Vec<JointCalibration>> {
    let name = file.display().to_string();
    let text = std::fs::read_to_string(file).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let motors = aplomb_hal_feetech::lerobot::parse(&text, &name)?;
    let mut calibration = Vec::with_capacity(model.nq);
    for (j, joint) in model.joint_name.iter().enumerate() {
        let servo = robot.servo(joint).ok_or_else(|| anyhow::anyhow!("joint `{joint}` has no servo"))?;
        let Some(ft) = FeetechModel::from_name(&servo.model) else {
            bail!("joint `{joint}`: `{}` is not a Feetech model; LeRobot's file is for Feetech arms", servo.model);
        };
        if servo.gear_ratio != 1.0 {
            bail!(
                "joint `{joint}`: gear ratio {}: LeRobot's ranges are servo angles of a direct drive",
                servo.gear_ratio
            );
        }
        let Some(motor) = motors.get(joint) else {
            bail!("{name}: no motor `{joint}` (it has {})", motors.keys().cloned().collect::<Vec<_>>().join(", "));
        };
        let one = BTreeMap::from([(joint.clone(), *motor)]);
        let entry = aplomb_hal_feetech::lerobot::servo_entries(&one, &ft, |_| reference[j], &name)?[joint];
        if entry.id as u32 != servo.id {
            bail!("{name}: motor `{joint}` is id {}, the robot file's servo id {}", entry.id, servo.id);
        }
        if entry.direction != servo.direction {
            bail!(
                "{name}: motor `{joint}` has drive mode {} (direction {}); set `direction: {}` for it in the robot file",
                motor.drive_mode,
                entry.direction,
                entry.direction
            );
        }
        let [lo, hi] = entry.limits;
        calibration.push(JointCalibration {
            name: joint.clone(),
            zero_offset: entry.zero_offset,
            observed: Some(entry.limits),
            limits: (hi - lo > 2.0 * margin).then_some([lo + margin, hi - margin]),
        });
    }
    Ok(calibration)
}
