//! The unmodified `aplomb run --backend dynamixel` on the OP3 as it ships (`configs/op3.yaml`):
//! its 20 servos and its OpenCR on one emulated bus (a pseudo-terminal) at 2 Mbps wire time,
//! the servos unpowered until the OpenCR's `dynamixel_power` is written, at the 8 ms cycle of
//! the ROBOTIS framework (125 Hz). On the way: the adapter's latency timer at 16 ms (lowered to
//! 1 ms by the run, and said so), a servo that stops answering (the watchdog holds, then the
//! robot resumes), an overload (the fault policy reboots the servo, its set-up applied again,
//! and the robot soft-starts from where it is), the trunk's IMU tilted (the estimate's margin
//! follows), the same overload again (the run stops safely), and every servo without torque
//! at the end; the telemetry log has one record per tick, none missing.

use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use aplomb_hal_dynamixel::emulator::{
    Emulator, EmulatorConfig, Faults, FirstOrderPlant, ImuState, Plant, PlantInput, PlantOutput, PtyServer,
    PtyServerConfig, STANDARD_GRAVITY,
};
use aplomb_hal_dynamixel::table::Model;

/// The emulator's servo model, with a trunk the test can roll about its x axis.
struct RollableTrunk {
    servos: FirstOrderPlant,
    roll: Arc<Mutex<f64>>,
}

impl Plant for RollableTrunk {
    fn step(&mut self, dt: f64, inputs: &[PlantInput], outputs: &mut [PlantOutput]) {
        self.servos.step(dt, inputs, outputs);
    }
    fn imu(&self) -> ImuState {
        // still, rolled by `roll`: gravity seen from the trunk is Rx(roll)ᵀ·(0, 0, g)
        let roll = *self.roll.lock().unwrap();
        ImuState {
            angular_velocity: [0.0; 3],
            specific_force: [0.0, STANDARD_GRAVITY * roll.sin(), STANDARD_GRAVITY * roll.cos()],
            orientation: [(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0],
        }
    }
}

fn summary_field(dir: &std::path::Path, key: &str) -> String {
    let text = std::fs::read_to_string(dir.join("report/summary.json")).unwrap();
    serde_json::from_str::<serde_json::Value>(&text).unwrap()[key].as_str().unwrap_or_default().to_string()
}

#[test]
fn the_op3_as_shipped_one_bus_through_its_opencr_reboot_imu_and_a_safe_stop() {
    let ids: Vec<u8> = (1..=20).collect();
    let roll = Arc::new(Mutex::new(0.0f64));
    let plant = RollableTrunk { servos: FirstOrderPlant::default(), roll: Arc::clone(&roll) };
    let emulator = Emulator::with_plant(EmulatorConfig::new(&ids, Model::XM430_W350).with_opencr(200), Box::new(plant));
    let bus = PtyServer::spawn(emulator, PtyServerConfig { wire_baud: Some(2_000_000), ..PtyServerConfig::default() })
        .unwrap();
    assert!(!bus.emulator().lock().unwrap().servo_power(), "the servos start unpowered");
    let dir = std::env::temp_dir().join(format!("aplomb-e2e-dxl-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // the adapter's latency timer, as an FTDI adapter ships it (16 ms), where the run looks
    let sysfs = dir.join("sysfs");
    let tty = std::path::Path::new(bus.path()).file_name().unwrap().to_owned();
    std::fs::create_dir_all(sysfs.join(&tty)).unwrap();
    let timer = sysfs.join(&tty).join("latency_timer");
    std::fs::write(&timer, "16\n").unwrap();
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["run", "configs/op3.yaml", "--backend", "dynamixel", "--rate", "125", "--duration", "10"])
        .args(["--port", bus.path(), "--report", dir.join("report").to_str().unwrap()])
        .env("APLOMB_USB_SERIAL_SYSFS", &sysfs)
        .current_dir(&repo)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let at = |s: f64| {
        if let Some(wait) = Duration::from_secs_f64(s).checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
    };
    // r_sho_roll (id 3) stops answering for 12 reads: > 50 ms of stale state at 125 Hz, less
    // than the four watchdog timeouts after which it would be rebooted
    at(2.0);
    bus.emulator().lock().unwrap().set_faults(3, Faults { drop_next: 12, ..Faults::default() });
    // r_knee (id 13) reports an overload: rebooted once
    at(3.0);
    bus.emulator().lock().unwrap().set_hardware_error(13, 0x20);
    // the trunk rolls 0.15 rad towards its right foot
    at(5.5);
    *roll.lock().unwrap() = 0.15;
    // the same overload again: the run stops safely
    at(7.5);
    bus.emulator().lock().unwrap().set_hardware_error(13, 0x20);
    let output = loop {
        if child.try_wait().unwrap().is_some() {
            break child.wait_with_output().unwrap();
        }
        assert!(started.elapsed() < Duration::from_secs(60), "the run did not end");
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}\n{stderr}");
    // the second fault ended it: safe stop done, but not as asked
    assert_eq!(output.status.code(), Some(1), "aplomb run:\n{stdout}\n{stderr}");
    assert_eq!(summary_field(&dir, "ended_by"), "fault policy (torque off)");
    assert!(stderr.contains("USB latency timer was 16 ms, set to 1 ms"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&timer).unwrap().trim(), "1");

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/summary.json")).unwrap()).unwrap();
    // the set-up: one bus, at the file's 2 Mbps, powered through the OpenCR, the timer lowered
    let set_up = summary["set_up"].as_array().unwrap();
    assert_eq!(set_up.len(), 1, "{set_up:?}");
    let s = &set_up[0];
    assert_eq!((s["bus"].as_str(), s["baud"].as_u64()), (Some("dxl"), Some(2_000_000)));
    assert_eq!(s["power_up"]["opencr"], 200);
    assert_eq!(s["power_up"]["was_on"], false);
    assert!(s["power_up"]["elapsed_s"].as_f64().unwrap() >= 0.1, "the 100 ms wait after the power write");
    assert_eq!((s["latency_timer"]["ms"].as_u64(), s["latency_timer"]["warning"].as_bool()), (Some(1), Some(false)));
    assert_eq!(s["servos"].as_array().unwrap().len(), 20);
    assert!(bus.emulator().lock().unwrap().servo_power());
    assert_eq!(summary["realtime"]["requested"], false);

    let figures = &summary["loop"];
    assert_eq!(figures["final_mode"], "torque-off");
    assert_eq!(figures["records_dropped"], 0);
    let ticks = figures["ticks"].as_u64().unwrap();
    assert_eq!(figures["records_written"].as_u64(), Some(ticks));
    println!(
        "{ticks} ticks at 125 Hz, {} skipped; tick time (bus and compute) p50 {} / p99 {} / max {} s",
        figures["skipped"], figures["compute"]["p50"], figures["compute"]["p99"], figures["compute"]["max"]
    );
    assert!(summary["fault"].as_str().unwrap().contains("r_knee"), "{summary}");
    let servos = figures["faults"]["servos"].as_array().unwrap();
    let knee = servos.iter().find(|s| s["joint"] == "r_knee").expect("r_knee's overloads are counted");
    assert_eq!((knee["reboots"].as_u64(), knee["reboots_failed"].as_u64()), (Some(1), Some(0)), "{knee}");
    assert_eq!((knee["bus"].as_str(), knee["servo"].as_u64()), (Some("dxl"), Some(13)));
    let roll_servo = servos.iter().find(|s| s["joint"] == "r_sho_roll").expect("r_sho_roll's silence is counted");
    assert!(roll_servo["errors"].as_u64().unwrap() >= 10, "{roll_servo}");
    assert_eq!(roll_servo["reboots"].as_u64(), Some(0), "a short silence is held, not rebooted");
    // the IMU was read every cycle and its tilt turned the estimate
    let imu = &summary["imu"][0];
    assert_eq!(imu["bus"], "dxl");
    // a read lost now and then on a loaded machine (counted, its sample not used), no more
    let (reads, errors, samples) =
        (imu["reads"].as_u64().unwrap(), imu["errors"].as_u64().unwrap(), imu["samples"].as_u64().unwrap());
    println!("IMU: {reads} reads, {errors} failed, {samples} samples to the estimate");
    assert!(reads + 5 >= ticks && errors * 20 < reads && samples + errors + 5 >= reads, "{imu}");
    // the chain registers → decode → filter: the trunk's tilt is the roll the OpenCR reports
    let tilt = imu["last_tilt"].as_f64().unwrap();
    println!("trunk tilt from the IMU at the end {tilt:.4} rad; largest correction {} rad", imu["max_correction"]);
    assert!((tilt - 0.15).abs() < 0.005, "{imu}");

    // one record per tick, numbered without a gap; the events in order
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("report/telemetry.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, ticks);
    for (k, line) in lines.iter().enumerate() {
        assert_eq!(line["tick"].as_u64(), Some(k as u64));
        for q in line["q_command"].as_object().unwrap().values() {
            let q = q.as_f64().unwrap();
            assert!(q.is_finite() && q.abs() <= 2.8274, "command {q} out of range");
        }
    }
    let events: Vec<(f64, serde_json::Value)> = lines
        .iter()
        .flat_map(|l| {
            let t = l["time"].as_f64().unwrap();
            l["events"].as_array().unwrap().iter().map(move |e| (t, e.clone())).collect::<Vec<_>>()
        })
        .collect();
    let first_after = |after: f64, is: &dyn Fn(&serde_json::Value) -> bool| {
        events.iter().find(|(t, e)| *t >= after && is(e)).map(|(t, _)| *t)
    };
    let stale =
        first_after(0.0, &|e| e["kind"] == "stale" && e["servo"] == 3).expect("the silent servo held the robot");
    let resumed = first_after(stale, &|e| e["kind"] == "mode_changed" && e["mode"] == "running").expect("resumed");
    let fault = first_after(0.0, &|e| e["kind"] == "servo_fault" && e["servo"] == 13).expect("the overload");
    let reboot = first_after(fault, &|e| e["kind"] == "servo_rebooted" && e["joint"] == "r_knee" && e["ok"] == true)
        .expect("r_knee rebooted");
    let restart = first_after(reboot, &|e| e["kind"] == "mode_changed" && e["mode"] == "soft-start")
        .expect("the soft start after the reboot");
    let running = first_after(restart, &|e| e["kind"] == "mode_changed" && e["mode"] == "running").expect("running");
    let again = first_after(running, &|e| e["kind"] == "servo_fault" && e["servo"] == 13).expect("the second fault");
    let ramp = first_after(again, &|e| e["kind"] == "mode_changed" && e["mode"] == "ramping-to-rest")
        .expect("the second fault ramps to rest");
    let off = first_after(ramp, &|e| e["kind"] == "torque_off").expect("torque went off");
    println!(
        "stale {stale:.2} s, resumed {resumed:.2} s, fault {fault:.2} s, rebooted {reboot:.2} s, soft start {restart:.2} s, \
         running {running:.2} s, fault again {again:.2} s, ramp {ramp:.2} s, torque off {off:.2} s"
    );
    assert!(resumed < fault && restart - reboot < 0.1);
    // the soft start after the reboot begins where the servo is: no jump in its command
    let knee_at = |t: f64| {
        let line = lines.iter().find(|l| l["time"].as_f64().unwrap() >= t).unwrap();
        (line["q_command"]["r_knee"].as_f64().unwrap(), line["q_measured"]["r_knee"].as_f64().unwrap())
    };
    let (command, measured) = knee_at(restart);
    assert!((command - measured).abs() < 0.06, "r_knee restarts at {command} rad, measured at {measured} rad");
    // (the emulator's trunk does not follow its servos, so its IMU disagrees with the joints
    // whenever they tilt the trunk: the estimate's margin is checked against geometry where the
    // IMU is consistent, in crates/runtime/tests/op3_imu.rs, not here)
    // every emulated servo has its torque off
    let emulator = bus.emulator().lock().unwrap();
    for &id in &ids {
        assert_eq!(emulator.peek(id, 64, 1), Some(vec![0]), "servo {id} still has torque on");
    }
}
