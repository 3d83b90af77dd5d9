//! The Feetech side of the commands: opening a robot file's Feetech buses (`run`, `pose`,
//! `follow`), a Feetech rig read by hand (`calibrate`, `record`, `follow`'s leader), LeRobot's
//! calibration file as a calibration (`calibrate --from-lerobot`), and the scan of a port for
//! Feetech servos (`scan --protocol feetech`).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Result};
use aplomb_description::Robot;
use aplomb_hal_feetech::table::{Model as FeetechModel, BAUD_RATES};
use aplomb_hal_feetech::{bus, FeetechBus, Link, LinkConfig, SerialTransport};
use aplomb_model::Model;
use aplomb_rig::rig::neutral;
use aplomb_rig::{Angles, JointCalibration, Rig, RigError};
use aplomb_runtime::feetech::{feetech_configs, open_feetech};
use aplomb_runtime::BusPlan;

/// The Feetech buses of `robot` on `ports` at `baud`, torque off; `reply_timeout_ms`
/// replaces the backend's cycle reply timeout.
pub fn open_buses(
    robot: &Robot,
    model: &Model,
    plans: &[BusPlan],
    ports: &BTreeMap<String, String>,
    baud: u32,
    reply_timeout_ms: Option<f64>,
) -> Result<Vec<FeetechBus>> {
    let mut configs = feetech_configs(robot, model, plans, ports, baud)?;
    if let Some(ms) = reply_timeout_ms {
        if !(ms.is_finite() && ms > 0.0) {
            bail!("--reply-timeout-ms {ms}: expected a positive number of milliseconds");
        }
        configs.iter_mut().for_each(|c| c.reply_timeout = Duration::from_secs_f64(ms * 1e-3));
    }
    Ok(open_feetech(plans, configs)?)
}

/// The Feetech buses of `robot` as a rig read by hand: torque off (and checked off), reading
/// `angles` (joint angles through the file's calibration, or servo angles from the centre step).
pub fn open_rig(
    robot: &Robot,
    model: &Model,
    ports: &BTreeMap<String, String>,
    baud: u32,
    angles: Angles,
) -> Result<Rig<FeetechBus>, RigError> {
    let (_, plans) = aplomb_runtime::assemble(robot, model, Default::default())?;
    let source = match angles {
        Angles::Joint => robot.clone(),
        Angles::Servo => neutral(robot),
    };
    let mut configs = feetech_configs(&source, model, &plans, ports, baud)?;
    for config in &mut configs {
        // not a fast loop: a loaded machine or a slow adapter must not fail the reading
        config.reply_timeout = Duration::from_millis(20);
    }
    let buses = open_feetech(&plans, configs)?;
    let mut rig = Rig::new(model, plans, buses);
    rig.torque_off()?;
    Ok(rig)
}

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
