//! Every way out of `aplomb run` leaves the robot without torque, says which way it took, and
//! exits non-zero when something went wrong: the unmodified binary drives the OP3-class
//! humanoid's 20 servos on two emulated Dynamixel buses (pseudo-terminals; `configs/op3.yaml`
//! with its arms and head moved to a second bus, written to the test's folder, so that one bus
//! can be lost), and each case reads every emulated servo's Torque Enable (address 64) at the
//! end.
//!
//! Cases: SIGHUP (an SSH session dropping), SIGQUIT, a panic injected inside a tick (a hidden
//! test option), a bus lost in the middle of the run (its emulator killed), 30 % corrupted
//! replies from one servo (counted per servo in the summary), and rates that would stall or
//! spin the loop (refused before any byte is sent).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use aplomb_hal_dynamixel::emulator::{Emulator, EmulatorConfig, Faults, PtyServer, PtyServerConfig};
use aplomb_hal_dynamixel::table::Model;

const UPPER: [u8; 8] = [1, 2, 3, 4, 5, 6, 19, 20];
const LEGS: [u8; 12] = [7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18];

struct Robot {
    upper: Option<PtyServer>,
    legs: PtyServer,
    dir: PathBuf,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `configs/op3.yaml` with the servos of `UPPER` on bus `upper` and those of `LEGS` on bus
/// `legs`, at 1 Mbps, without the OpenCR (two plain buses).
fn two_buses() -> String {
    let text = std::fs::read_to_string(repo().join("configs/op3.yaml")).unwrap();
    let mut out = String::new();
    let mut in_buses = false;
    for line in text.lines() {
        if line.starts_with("buses:") {
            in_buses = true;
            continue;
        }
        if in_buses && line.starts_with("  ") {
            continue;
        }
        in_buses = false;
        let id = line
            .split("id: ")
            .nth(1)
            .and_then(|rest| rest.split(',').next())
            .and_then(|id| id.trim().parse::<u8>().ok());
        let line = match id {
            Some(id) if line.contains("bus: dxl") => {
                line.replace("bus: dxl", if UPPER.contains(&id) { "bus: upper" } else { "bus: legs" })
            }
            _ => line.to_string(),
        };
        out.push_str(&line);
        out.push('\n');
    }
    assert_eq!(out.matches("bus: upper").count() + out.matches("bus: legs").count(), 20, "{out}");
    out
}

impl Robot {
    fn new(tag: &str) -> Self {
        let spawn = |ids: &[u8]| {
            PtyServer::spawn(Emulator::new(EmulatorConfig::new(ids, Model::XM430_W350)), PtyServerConfig::default())
                .unwrap()
        };
        let dir = std::env::temp_dir().join(format!("aplomb-e2e-safety-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("op3_two_buses.yaml"), two_buses()).unwrap();
        Robot { upper: Some(spawn(&UPPER)), legs: spawn(&LEGS), dir }
    }

    fn command(&self, extra: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_aplomb"));
        c.args(["run", self.dir.join("op3_two_buses.yaml").to_str().unwrap(), "--backend", "dynamixel"])
            .args(if extra.iter().any(|a| a.starts_with("--rate")) { &[][..] } else { &["--rate", "200"][..] })
            .args(["--port", &format!("upper={}", self.upper.as_ref().unwrap().path())])
            .args(["--port", &format!("legs={}", self.legs.path())])
            .args(["--report", self.dir.to_str().unwrap()])
            .args(extra)
            .current_dir(repo())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    fn summary(&self) -> serde_json::Value {
        let text = std::fs::read_to_string(self.dir.join("summary.json")).expect("summary.json");
        serde_json::from_str(&text).unwrap()
    }

    /// The emulated servos whose Torque Enable is not 0 (those of a bus still there).
    fn torqued(&self) -> Vec<u8> {
        let mut on = Vec::new();
        for (server, ids) in [(self.upper.as_ref(), &UPPER[..]), (Some(&self.legs), &LEGS[..])] {
            let Some(server) = server else { continue };
            let emulator = server.emulator().lock().unwrap();
            on.extend(ids.iter().copied().filter(|&id| emulator.peek(id, 64, 1) != Some(vec![0])));
        }
        on
    }

    /// Waits until every emulated servo has torque on (the controller has started).
    fn wait_torque_on(&self, child: &mut std::process::Child) {
        let started = Instant::now();
        while self.torqued().len() < 20 {
            assert!(child.try_wait().unwrap().is_none(), "aplomb ended before it started");
            assert!(started.elapsed() < Duration::from_secs(20), "torque never went on");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn finish(mut child: std::process::Child, limit: Duration) -> Output {
    let started = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        assert!(started.elapsed() < limit, "aplomb did not end within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn signal(child: &std::process::Child, name: &str) {
    assert!(Command::new("kill").args([&format!("-{name}"), &child.id().to_string()]).status().unwrap().success());
}

fn show(output: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

fn signal_case(name: &str, code: i32) {
    let robot = Robot::new(name);
    let mut child = robot.command(&["--duration", "60"]).spawn().unwrap();
    robot.wait_torque_on(&mut child);
    std::thread::sleep(Duration::from_millis(500));
    signal(&child, name);
    let output = finish(child, Duration::from_secs(20));
    let summary = robot.summary();
    println!("{name}: exit {:?}, {} / {}", output.status.code(), summary["ended_by"], summary["safe_stop"]);
    assert_eq!(output.status.code(), Some(code), "{}", show(&output));
    assert_eq!(summary["ended_by"], format!("signal SIG{name}"));
    assert_eq!(summary["safe_stop"], "ramped to rest, then torque off");
    assert_eq!(summary["exit_code"], code);
    assert!(String::from_utf8_lossy(&output.stdout).contains(&format!("ended by      signal SIG{name}")));
    assert_eq!(robot.torqued(), Vec::<u8>::new(), "servos left with torque on");
}

#[test]
fn sighup_runs_the_safe_stop() {
    signal_case("HUP", 129);
}

#[test]
fn sigquit_runs_the_safe_stop() {
    signal_case("QUIT", 131);
}

#[test]
fn sigterm_runs_the_safe_stop_and_exits_zero() {
    signal_case("TERM", 0);
}

#[test]
fn a_panic_in_the_loop_still_ramps_to_rest_and_switches_torque_off() {
    let robot = Robot::new("panic");
    let child = robot.command(&["--duration", "60", "--panic-at-tick", "400"]).spawn().unwrap();
    let output = finish(child, Duration::from_secs(40));
    let summary = robot.summary();
    println!("panic: exit {:?}, {} / {}", output.status.code(), summary["ended_by"], summary["safe_stop"]);
    assert_eq!(output.status.code(), Some(1), "{}", show(&output));
    assert!(summary["ended_by"].as_str().unwrap().starts_with("panic: injected panic at tick 400"), "{summary}");
    assert_eq!(summary["safe_stop"], "ramped to rest, then torque off");
    assert_eq!(summary["loop"]["panicked_ticks"], 1);
    // every tick but the one that panicked has its record
    let ticks = summary["loop"]["ticks"].as_u64().unwrap();
    assert_eq!(summary["loop"]["records_written"].as_u64(), Some(ticks - 1));
    assert_eq!(robot.torqued(), Vec::<u8>::new(), "servos left with torque on");
}

/// The emulator as its own process (`aplomb-dxl-emulator`, built with the workspace beside
/// `aplomb`), so that killing it takes its pseudo-terminal away as a pulled adapter would.
struct EmulatorProcess {
    child: std::process::Child,
    port: String,
}

impl EmulatorProcess {
    fn spawn(ids: &str) -> Self {
        use std::io::BufRead as _;
        let binary = Path::new(env!("CARGO_BIN_EXE_aplomb")).with_file_name("aplomb-dxl-emulator");
        assert!(binary.exists(), "{} is missing: build the workspace (cargo build --workspace)", binary.display());
        let mut child = Command::new(binary)
            .args(["--bus", ids])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.as_mut().unwrap()).read_line(&mut line).unwrap();
        let ports: serde_json::Value = serde_json::from_str(&line).unwrap();
        EmulatorProcess { port: ports["ports"][0].as_str().unwrap().to_string(), child }
    }
}

impl Drop for EmulatorProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn a_lost_bus_ends_non_zero_with_the_fault_per_bus_in_the_summary() {
    let robot = Robot::new("lost");
    let upper = EmulatorProcess::spawn("1,2,3,4,5,6,19,20");
    let command = robot.command(&["--duration", "6"]);
    // the upper bus on the emulator process instead of the in-process one
    let args: Vec<String> = command
        .get_args()
        .map(|a| a.to_string_lossy().into_owned())
        .map(|a| if a.starts_with("upper=") { format!("upper={}", upper.port) } else { a })
        .collect();
    let mut child = Command::new(command.get_program())
        .args(&args)
        .current_dir(repo())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(command);
    let started = Instant::now();
    while robot.torqued().len() < 12 {
        assert!(child.try_wait().unwrap().is_none(), "aplomb ended before it started");
        assert!(started.elapsed() < Duration::from_secs(20), "torque never went on");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(800));
    // the upper bus goes away: its emulator is killed
    drop(upper);
    let output = finish(child, Duration::from_secs(40));
    let summary = robot.summary();
    let stdout = String::from_utf8_lossy(&output.stdout);
    println!(
        "lost bus: exit {:?}, fault {}, safe stop {}",
        output.status.code(),
        summary["fault"],
        summary["safe_stop"]
    );
    println!("{stdout}");
    assert_eq!(output.status.code(), Some(1), "{}", show(&output));
    let fault = summary["fault"].as_str().expect("the fault is in the summary");
    assert!(fault.contains("bus `upper`"), "{fault}");
    let buses = summary["loop"]["faults"]["buses"].as_array().unwrap();
    let lost = buses.iter().find(|b| b["bus"] == "upper").expect("the upper bus's errors are counted");
    assert!(lost["errors"].as_u64().unwrap() >= 5, "{lost}");
    assert!(lost["first"].as_f64().unwrap() <= lost["last"].as_f64().unwrap());
    assert!(!buses.iter().any(|b| b["bus"] == "legs"), "the legs bus had no error: {buses:?}");
    // the lost bus could not be told to switch torque off, and the summary says so
    assert!(summary["safe_stop"].as_str().unwrap().contains("FAILED on bus `upper`"), "{}", summary["safe_stop"]);
    assert!(stdout.contains("bus errors    `upper`"), "{stdout}");
    // the bus that is still there has its torque off (the upper one's emulator is gone)
    let legs = robot.legs.emulator().lock().unwrap();
    let on: Vec<u8> = LEGS.iter().copied().filter(|&id| legs.peek(id, 64, 1) != Some(vec![0])).collect();
    assert_eq!(on, Vec::<u8>::new(), "servos of the legs bus left with torque on");
}

#[test]
fn corrupted_replies_are_counted_per_servo_in_the_summary() {
    let robot = Robot::new("corrupt");
    let mut child = robot.command(&["--duration", "4"]).spawn().unwrap();
    robot.wait_torque_on(&mut child);
    // r_knee (id 13): 30 % of its replies arrive with a bad CRC
    let faults = Faults { corrupt_probability: 0.3, ..Faults::default() };
    robot.legs.emulator().lock().unwrap().set_faults(13, faults);
    let output = finish(child, Duration::from_secs(40));
    let corrupted = robot.legs.emulator().lock().unwrap().counts(13).corrupted;
    let summary = robot.summary();
    let servos = summary["loop"]["faults"]["servos"].as_array().unwrap();
    let knee = servos.iter().find(|s| s["joint"] == "r_knee").expect("r_knee's errors are counted");
    println!("corrupted replies sent {corrupted}, counted {knee}");
    assert_eq!(knee["servo"], 13);
    assert_eq!(knee["bus"], "legs");
    let counted = knee["kinds"]["checksum"].as_u64().unwrap();
    assert!(corrupted > 50, "{corrupted} corrupted replies");
    // every corrupted reply is counted as one, unless it came too late and counted as missing
    assert!(counted <= corrupted && counted * 10 >= corrupted * 9, "{counted} counted, {corrupted} sent");
    assert!(output.status.code().is_some(), "{}", show(&output));
    assert_eq!(robot.torqued(), Vec::<u8>::new());
}

#[test]
fn rates_that_would_stall_or_spin_the_loop_are_refused_before_any_byte_is_sent() {
    let robot = Robot::new("rates");
    for (flag, value) in [
        ("--rate", "0"),
        ("--rate", "NaN"),
        ("--rate", "inf"),
        ("--rate", "0.01"),
        ("--duration", "1e9"),
        ("--duration", "-1"),
        ("--budget-ms", "nan"),
        ("--reply-timeout-ms", "0"),
    ] {
        let started = Instant::now();
        let arg = format!("{flag}={value}");
        let output = finish(robot.command(&[&arg]).spawn().unwrap(), Duration::from_secs(20));
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_ne!(output.status.code(), Some(0), "{flag} {value} was accepted");
        assert!(stderr.contains(flag), "{flag} {value}: {stderr}");
        assert!(started.elapsed() < Duration::from_secs(5), "{flag} {value} took {:?}", started.elapsed());
    }
    let counts = |s: &PtyServer| s.emulator().lock().unwrap().instruction_counts();
    assert_eq!(counts(robot.upper.as_ref().unwrap()), (0, 0), "an instruction reached the upper bus");
    assert_eq!(counts(&robot.legs), (0, 0), "an instruction reached the legs bus");
}

#[test]
fn realtime_is_applied_and_reported_or_refused_with_the_fix_before_any_byte_is_sent() {
    let robot = Robot::new("realtime");
    let counts = |s: &PtyServer| s.emulator().lock().unwrap().instruction_counts();
    // a CPU this machine does not have: refused, with the step and the error, nothing sent
    let output =
        finish(robot.command(&["--realtime", "10", "--cpus", "1000"]).spawn().unwrap(), Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_ne!(output.status.code(), Some(0), "{}", show(&output));
    assert!(stderr.contains("CPU affinity [1000]") && stderr.contains("CPU(s) online"), "{stderr}");
    assert_eq!(counts(robot.upper.as_ref().unwrap()), (0, 0), "an instruction reached the upper bus");
    assert_eq!(counts(&robot.legs), (0, 0), "an instruction reached the legs bus");
    // SCHED_FIFO 10 on CPU 0: where it is permitted, the run is real-time and says so; where
    // not, it is refused with the limit and the fix, and nothing is sent
    let output = finish(
        robot.command(&["--realtime", "10", "--cpus", "0", "--duration", "1.5"]).spawn().unwrap(),
        Duration::from_secs(30),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    if output.status.code() == Some(0) {
        let realtime = &robot.summary()["realtime"];
        println!("real-time run: {realtime}");
        assert_eq!(realtime["policy"], "SCHED_FIFO");
        assert_eq!((realtime["priority"].as_i64(), realtime["memory_locked"].as_bool()), (Some(10), Some(true)));
        assert_eq!(realtime["cpus"], serde_json::json!([0]));
        assert!(stderr.contains("real-time: SCHED_FIFO priority 10, memory locked, CPU(s) [0]"), "{stderr}");
    } else {
        println!("real-time refused here: {stderr}");
        assert!(stderr.contains("refused") && stderr.contains("ulimit"), "{stderr}");
        assert_eq!(counts(&robot.legs), (0, 0), "an instruction reached the legs bus");
    }
    assert_eq!(robot.torqued(), Vec::<u8>::new());
}
