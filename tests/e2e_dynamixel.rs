//! The unmodified `aplomb run --backend dynamixel` through the Dynamixel emulator on two
//! pseudo-terminals: the OP3-class humanoid's 20 servos on two buses at 200 Hz, a servo that
//! stops answering (the watchdog holds, then the robot resumes), an overload bit (the fault
//! policy holds), and a SIGTERM in the middle (the safe stop ramps to rest and switches torque
//! off); the telemetry log has one record per tick, none missing.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, Faults, PtyServer, PtyServerConfig};
use aplomb_hal_dynamixel::table::Model;

const UPPER: [u8; 8] = [1, 2, 3, 4, 5, 6, 19, 20];
const LEGS: [u8; 12] = [7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18];

#[test]
fn twenty_servos_on_two_emulated_buses_faults_and_a_sigterm() {
    let spawn = |ids: &[u8]| {
        PtyServer::spawn(Emulator::new(EmulatorConfig::new(ids, Model::XM430_W350)), PtyServerConfig::default())
            .unwrap()
    };
    let (upper, legs) = (spawn(&UPPER), spawn(&LEGS));
    let dir = std::env::temp_dir().join(format!("aplomb-e2e-dxl-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(["run", "configs/op3.yaml", "--backend", "dynamixel", "--rate", "200", "--duration", "10"])
        .args(["--budget-ms", "4"])
        .args(["--port", &format!("upper={}", upper.path()), "--port", &format!("legs={}", legs.path())])
        .args(["--report", dir.to_str().unwrap()])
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
    // r_sho_roll (id 3) stops answering for 40 reads: > 50 ms of stale state at 200 Hz
    at(2.0);
    upper.emulator().lock().unwrap().set_faults(3, Faults { drop_next: 40, ..Faults::default() });
    // r_knee (id 13) reports an overload
    at(3.5);
    legs.emulator().lock().unwrap().set_hardware_error(13, 0x20);
    at(5.0);
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let output = loop {
        if child.try_wait().unwrap().is_some() {
            break child.wait_with_output().unwrap();
        }
        assert!(started.elapsed() < Duration::from_secs(40), "the run did not stop after SIGTERM");
        std::thread::sleep(Duration::from_millis(50));
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}");
    // a servo fault ran the fault policy: the run completed its safe stop but did not go as asked
    assert_eq!(output.status.code(), Some(1), "aplomb run:\n{stdout}\n{stderr}");

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ended_by"], "signal SIGTERM");
    assert_eq!(summary["safe_stop"], "ramped to rest, then torque off");
    assert!(
        summary["fault"].as_str().unwrap().contains("hardware fault FaultFlags(overload) of `r_knee`"),
        "{summary}"
    );
    let figures = &summary["loop"];
    assert_eq!(figures["budget"].as_f64(), Some(0.004), "the configured tick budget");
    assert_eq!(figures["final_mode"], "torque-off");
    assert_eq!(figures["records_dropped"], 0);
    let ticks = figures["ticks"].as_u64().unwrap();
    assert_eq!(figures["records_written"].as_u64(), Some(ticks));
    assert!(ticks > 500, "{ticks} ticks in 5 s at 200 Hz");
    // the silent servo and the overloaded one, per servo, by name and id
    let servos = figures["faults"]["servos"].as_array().unwrap();
    let roll = servos.iter().find(|s| s["joint"] == "r_sho_roll").expect("r_sho_roll's silence is counted");
    assert_eq!((roll["bus"].as_str(), roll["servo"].as_u64()), (Some("upper"), Some(3)));
    assert!(roll["errors"].as_u64().unwrap() >= 30, "{roll}");
    let knee = servos.iter().find(|s| s["joint"] == "r_knee").expect("r_knee's overload is counted");
    assert_eq!(knee["fault_flags"], serde_json::json!(["overload"]));

    // one record per tick, numbered without a gap, and every fault handled in order
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("telemetry.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, ticks);
    let csv = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, ticks + 1, "the CSV export has every record");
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
    let first = |is: &dyn Fn(&serde_json::Value) -> bool| events.iter().find(|(_, e)| is(e)).map(|(t, _)| *t);
    let stale = first(&|e| e["kind"] == "stale" && e["joint"] == "r_sho_roll" && e["servo"] == 3)
        .expect("the silent servo made the watchdog hold");
    let resumed = events
        .iter()
        .find(|(t, e)| *t > stale && e["kind"] == "mode_changed" && e["mode"] == "running")
        .map(|(t, _)| *t);
    let fault = first(&|e| e["kind"] == "servo_fault" && e["joint"] == "r_knee" && e["servo"] == 13)
        .expect("the overload bit was reported, on r_knee (servo 13)");
    let policy = first(&|e| e["kind"] == "policy_started" && e["reason"]["kind"] == "servo_fault")
        .expect("the fault policy ran");
    let stop = first(&|e| e["kind"] == "policy_started" && e["reason"]["kind"] == "stop_requested")
        .expect("SIGTERM asked for the safe stop");
    let off = first(&|e| e["kind"] == "torque_off").expect("torque went off");
    println!("stale {stale:.2} s, resumed {resumed:?}, fault {fault:.2} s, policy {policy:.2} s, stop {stop:.2} s, torque off {off:.2} s");
    assert!(resumed.is_some_and(|t| t < fault), "the robot resumed after the stale servo answered again");
    assert!(stale < fault && fault <= policy && policy < stop && stop < off);
    // every emulated servo has its torque off
    for (server, ids) in [(&upper, &UPPER[..]), (&legs, &LEGS[..])] {
        let emulator = server.emulator().lock().unwrap();
        for &id in ids {
            assert_eq!(emulator.peek(id, 64, 1), Some(vec![0]), "servo {id} still has torque on");
        }
    }
}
