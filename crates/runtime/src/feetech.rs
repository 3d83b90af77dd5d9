//! Feetech buses of a robot file (the STS3215 servos of the SO-100 / SO-101 arms) on serial
//! ports, as [`crate::hardware`] opens Dynamixel and CAN buses.

use std::collections::BTreeMap;

use aplomb_description::{Backend, Robot};
use aplomb_hal_feetech::table::Model as FeetechModel;
use aplomb_hal_feetech::{BusConfig, Calibration, FeetechBus, ServoConfig};
use aplomb_model::Model;

use crate::assemble::BusPlan;
use crate::hardware::{ports_of, HardwareError};

/// The Feetech bus configurations for `plans`, with ports from `ports` (bus name → path) at
/// `baud`, and the calibration of the robot file: zero step = the model's centre (2048 on
/// the STS series) + `zero_offset` in steps, direction and gear ratio as given. The servos'
/// own Homing Offset is kept (a LeRobot calibration stays valid). Checks everything before
/// anything is opened.
pub fn feetech_configs(
    robot: &Robot,
    model: &Model,
    plans: &[BusPlan],
    ports: &BTreeMap<String, String>,
    baud: u32,
) -> Result<Vec<BusConfig>, HardwareError> {
    let ports = ports_of(plans, ports)?;
    let mut configs = Vec::new();
    for (plan, port) in plans.iter().zip(ports) {
        let mut servos = Vec::new();
        for (&id, &j) in plan.ids.iter().zip(&plan.joints) {
            let joint = &model.joint_name[j];
            let servo = robot.servo(joint).cloned().unwrap_or_default();
            if servo.backend != Backend::Feetech {
                return Err(HardwareError::WrongBackend {
                    joint: joint.clone(),
                    found: servo.backend.as_str(),
                    wanted: "feetech",
                });
            }
            let ft = FeetechModel::from_name(&servo.model).ok_or_else(|| HardwareError::UnknownModel {
                joint: joint.clone(),
                model: servo.model.clone(),
                backend: "Feetech",
                known: crate::hardware::known_models(Backend::Feetech),
            })?;
            let id = u8::try_from(id)
                .ok()
                .filter(|&i| i <= aplomb_hal_feetech::protocol::MAX_ID)
                .ok_or(HardwareError::BadFeetechId { joint: joint.clone(), id })?;
            let calibration = Calibration {
                zero: ft.centre() + (servo.zero_offset / ft.rad_per_step()).round() as i32,
                direction: if servo.direction < 0 { -1.0 } else { 1.0 },
                gear_ratio: servo.gear_ratio,
            };
            servos.push(ServoConfig { id, model: ft, calibration, homing_offset: None });
        }
        let mut config = BusConfig::new(port, baud, &[], FeetechModel::STS3215);
        config.servos = servos;
        configs.push(config);
    }
    Ok(configs)
}

/// Opens every bus: reads each servo's model and checks it, writes the EEPROM set-up that
/// differs (return delay, position mode, gains, single-turn positions) under the Lock
/// protocol. Torque stays off (the controller's soft start reads the present pose first).
pub fn open_feetech(plans: &[BusPlan], configs: Vec<BusConfig>) -> Result<Vec<FeetechBus>, HardwareError> {
    plans
        .iter()
        .zip(configs)
        .map(|(plan, config)| {
            let port = config.port.clone();
            FeetechBus::open(config).map_err(|e| HardwareError::Open {
                bus: plan.name.clone(),
                port,
                message: e.to_string(),
            })
        })
        .collect()
}
