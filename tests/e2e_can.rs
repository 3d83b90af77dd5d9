//! The unmodified `aplomb run --backend can` through the slcan + MIT-motor emulator on a
//! pseudo-terminal: the CAN arm of `configs/` (five Damiao DM-J4310, one CubeMars AK60-6 on one
//! bus) plays a reach scenario at 200 Hz, then stops safely; every tick is in the log. It runs
//! twice: behind an adapter that acknowledges every command (Lawicel) and behind the stock
//! CANable 2.0 firmware, which acknowledges none.

use std::process::Command;

use aplomb_hal_can::config::MotorConfig;
use aplomb_hal_can::emulator::{AdapterFirmware, Emulator, EmulatorConfig};
use aplomb_hal_can::motor::MotorModel;

#[test]
fn the_can_arm_reaches_through_an_acknowledging_slcan_adapter() {
    reach(AdapterFirmware::Lawicel);
}

#[test]
fn the_can_arm_reaches_through_a_stock_canable_that_acknowledges_nothing() {
    reach(AdapterFirmware::CanableStock);
}

fn reach(adapter: AdapterFirmware) {
    let models = ["dm-j4310", "dm-j4310", "dm-j4310", "dm-j4310", "dm-j4310", "ak60-6"];
    let motors: Vec<MotorConfig> = models
        .iter()
        .enumerate()
        .map(|(k, m)| MotorConfig::new(k as u16 + 1, MotorModel::from_name(m).unwrap(), 20.0, 0.8))
        .collect();
    let mut config = EmulatorConfig::for_motors(&motors);
    config.adapter = adapter;
    if adapter == AdapterFirmware::CanableStock {
        config.s7_bitrate = 750_000; // canable2-fw `inc/can.h`
    }
    let emulator = Emulator::spawn(config).unwrap();
    let dir = std::env::temp_dir().join(format!("aplomb-e2e-can-{adapter:?}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // the emulator's motors carry no gravity load, so the sag compensation stays off
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("reach.yaml");
    std::fs::write(
        &scenario,
        "name: can arm reach\nduration: 4.0\nrate: 200\nsag_compensation: false\n\
         events:\n  - {at: 1.6, effector: tool, offset: [0.04, 0.0, -0.03], over: 1.5}\n",
    )
    .unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["run", "configs/can_arm.yaml", "--backend", "can", "--scenario", scenario.to_str().unwrap()])
        .args(["--port", &format!("arm=slcan:{}", emulator.pty_path()), "--report", dir.to_str().unwrap()])
        .current_dir(&repo)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    println!("{stdout}");
    assert!(output.status.success(), "aplomb run failed:\n{stdout}\n{}", String::from_utf8_lossy(&output.stderr));

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ended_by"], "duration");
    assert_eq!(summary["loop"]["final_mode"], "torque-off");
    assert_eq!(summary["safe_stop"], "ramped to rest, then torque off");
    let ticks = summary["loop"]["ticks"].as_u64().unwrap();
    assert_eq!(summary["loop"]["records_written"].as_u64(), Some(ticks));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("telemetry.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, ticks);
    // the reach, measured from the motors' replies, just before the safe stop began
    let before_stop = lines.iter().rev().find(|l| l["mode"] == "running").expect("the arm ran");
    let error = before_stop["reach_error"]["tool"].as_f64().expect("the tool had a target");
    println!("tool reach error before the stop: {:.2} mm", error * 1e3);
    assert!(error < 0.003, "tool error {error}");
    let missing: usize = lines.iter().map(|l| l["joint_errors"].as_object().unwrap().len()).sum();
    println!("joint readings missing over the run: {missing}");
    // The adapter saw the set-up as aplomb sends it, acknowledged or not.
    let commands = emulator.take_commands();
    assert_eq!(commands[..4], ["C", "V", "S8", "O"], "{commands:?}");
}
