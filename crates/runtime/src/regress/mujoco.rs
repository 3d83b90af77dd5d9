//! The MuJoCo tier: each scenario through hil-sim's MuJoCo plant, the unmodified controller
//! (`aplomb run --backend dynamixel`) driving the Dynamixel emulator in lock-step with MuJoCo
//! (`python -m plant SCENARIO --out DIR`, see `hil-sim/README.md`). It runs in real time: a
//! scenario of D seconds takes D plus about 4 s (export, settling, the stop ramp).
//!
//! **Finding hil-sim.** In this order: the folder given (`--hil-sim DIR`), `$APLOMB_HIL_SIM`,
//! a `hil-sim/` folder in the repository the running `aplomb` binary was built in (an ancestor
//! of the binary, as with `target/debug/aplomb`), then one in the current folder or an
//! ancestor of it. A folder counts when it holds `plant/__main__.py`. Its Python environment
//! is `hil-sim/.venv` (created by `hil-sim/setup.sh`, with MuJoCo from
//! `hil-sim/requirements.txt`); the emulator is `aplomb-dxl-emulator`, found beside the
//! `aplomb` binary (`cargo build -p aplomb-hal-dynamixel --bin aplomb-dxl-emulator` puts it
//! there). Each missing piece is named with the command that provides it.
//!
//! **The verdict**, from the plant's report (`report.json`) and the controller's report folder
//! (`aplomb/`), the same assertions as on the simulated backend measured on MuJoCo:
//! - `max_reach_error`: MuJoCo's effector site against the controller's target at the last
//!   tick of the scenario;
//! - `min_margin`: MuJoCo's contact margin (the CoM's ground projection against the hull of
//!   the foot–floor contacts) over the ticks the controller drove, soft start included,
//!   before any fall;
//! - `no_fault`: every servo error, stale state, fault or hold in the telemetry (on a loaded
//!   machine, replies that miss the emulator's timing count), and a run that did not end
//!   cleanly;
//! - and always: the robot falling (hil-sim's fall detector: trunk tilt or height) fails.
//!
//! A robot without Dynamixel servos is skipped: the emulator speaks Dynamixel only. hil-sim's
//! plant gives one run at most 120 s of wall time, so scenarios longer than about 110 s end
//! as plant errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use aplomb_description::{Backend, Robot};
use serde_json::Value;

use super::{ScenarioResult, Status};
use crate::run::TickTime;
use crate::scenario::Scenario;

/// hil-sim's MuJoCo plant and what it runs.
#[derive(Clone, Debug)]
pub struct Mujoco {
    /// The hil-sim folder.
    pub hil_sim: PathBuf,
    /// The Python of its environment.
    pub python: PathBuf,
    /// The `aplomb` binary the plant runs.
    pub aplomb: PathBuf,
    /// The Dynamixel emulator.
    pub emulator: PathBuf,
}

const SETUP: &str = "hil-sim/setup.sh creates it (Python 3.11 or newer with venv; it installs MuJoCo and the rest \
                     of hil-sim/requirements.txt from PyPI)";

impl Mujoco {
    /// Finds hil-sim (see the module docs): `given` is `--hil-sim`, `from_env` is
    /// `$APLOMB_HIL_SIM`, `aplomb` the running binary, `cwd` the current folder. Then checks
    /// that its Python environment imports MuJoCo and that the emulator is there.
    pub fn locate(given: Option<&Path>, from_env: Option<PathBuf>, aplomb: &Path, cwd: &Path) -> Result<Self, String> {
        let holds_plant = |dir: &Path| dir.join("plant").join("__main__.py").is_file();
        let hil_sim = if let Some(dir) = given {
            if !holds_plant(dir) {
                return Err(format!("--hil-sim {}: not hil-sim's folder (no plant/__main__.py)", dir.display()));
            }
            dir.to_path_buf()
        } else if let Some(dir) = from_env {
            if !holds_plant(&dir) {
                return Err(format!("APLOMB_HIL_SIM={}: not hil-sim's folder (no plant/__main__.py)", dir.display()));
            }
            dir
        } else {
            let exe = std::fs::canonicalize(aplomb).unwrap_or_else(|_| aplomb.to_path_buf());
            exe.ancestors()
                .skip(1)
                .chain(cwd.ancestors())
                .map(|dir| dir.join("hil-sim"))
                .find(|dir| holds_plant(dir))
                .ok_or_else(|| {
                format!(
                    "the MuJoCo tier needs hil-sim (the folder of the repository with plant/__main__.py): none \
                         beside the ancestors of {} or of {}; give it with --hil-sim DIR or APLOMB_HIL_SIM=DIR",
                    exe.display(),
                    cwd.display()
                )
            })?
        };
        let hil_sim = std::fs::canonicalize(&hil_sim).unwrap_or(hil_sim);
        let python = hil_sim.join(".venv").join("bin").join("python");
        if !python.exists() {
            return Err(format!(
                "the MuJoCo tier runs in hil-sim's Python environment, and {} is missing: {SETUP}; run `{}`",
                python.display(),
                hil_sim.join("setup.sh").display()
            ));
        }
        let check = Command::new(&python)
            .args(["-c", "import mujoco, numpy"])
            .current_dir(&hil_sim)
            .output()
            .map_err(|e| format!("{}: cannot start: {e}; {SETUP}", python.display()))?;
        if !check.status.success() {
            let why = String::from_utf8_lossy(&check.stderr);
            return Err(format!(
                "{} cannot import MuJoCo ({}): {SETUP}; run `{}`",
                python.display(),
                why.trim().lines().last().unwrap_or("no message"),
                hil_sim.join("setup.sh").display()
            ));
        }
        let emulator = aplomb.with_file_name(format!("aplomb-dxl-emulator{}", std::env::consts::EXE_SUFFIX));
        if !emulator.is_file() {
            return Err(format!(
                "the MuJoCo tier needs the Dynamixel emulator beside aplomb, and {} is missing: build it with \
                 `cargo build -p aplomb-hal-dynamixel --bin aplomb-dxl-emulator` (with --release for a release aplomb)",
                emulator.display()
            ));
        }
        Ok(Self { hil_sim, python, aplomb: aplomb.to_path_buf(), emulator })
    }

    /// Runs one scenario through the plant in `case` (or a temporary folder), which is kept
    /// unless the scenario passed.
    pub(super) fn run(
        &self,
        file: &str,
        scenario_path: &Path,
        scenario: &Scenario,
        robot: &Robot,
        robot_path: &Path,
        case: Option<&Path>,
    ) -> ScenarioResult {
        if !robot.servos.values().any(|s| s.backend == Backend::Dynamixel) {
            let why = format!(
                "{}: no Dynamixel servo; hil-sim's emulator, and so the MuJoCo plant, drives Dynamixel servos only",
                robot_path.display()
            );
            return ScenarioResult::new(file, Status::Skipped, vec![why]);
        }
        let temporary = std::env::temp_dir().join(format!(
            "aplomb-regress-mujoco-{}-{}",
            std::process::id(),
            file.replace('/', "_")
        ));
        let folder = case.map_or(temporary.clone(), Path::to_path_buf);
        let plant_error = |why: String| ScenarioResult::error(file, "plant", why);
        if let Err(e) = std::fs::create_dir_all(&folder) {
            return plant_error(format!("cannot create {}: {e}", folder.display()));
        }
        let absolute = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
        let (folder, scenario_path, robot_path) = (absolute(&folder), absolute(scenario_path), absolute(robot_path));
        let log_path = folder.join("plant.log");
        let log = match std::fs::File::create(&log_path) {
            Ok(f) => f,
            Err(e) => return plant_error(format!("cannot create {}: {e}", log_path.display())),
        };
        let mut command = Command::new(&self.python);
        command
            .args(["-m", "plant"])
            .arg(&scenario_path)
            .arg("--out")
            .arg(&folder)
            .arg("--robot")
            .arg(&robot_path)
            .arg("--aplomb")
            .arg(&self.aplomb)
            .arg("--emulator")
            .arg(&self.emulator)
            .args(["--rate", &scenario.rate.to_string()])
            .current_dir(&self.hil_sim)
            .stdin(Stdio::null());
        for effector in scenario.assertions.max_reach_error.keys() {
            command.args(["--checkpoint", &format!("final-{effector}:{}:{effector}", scenario.duration)]);
        }
        let status = match log.try_clone().map(|out| command.stdout(out).stderr(log).status()) {
            Ok(Ok(status)) => status,
            Ok(Err(e)) | Err(e) => {
                return plant_error(format!("the MuJoCo plant cannot start ({}): {e}", self.python.display()))
            }
        };
        let mut result = if status.success() {
            let read = |name: &str| std::fs::read_to_string(folder.join(name)).unwrap_or_default();
            let json = |name: &str| serde_json::from_str::<Value>(&read(name)).unwrap_or(Value::Null);
            judge(
                file,
                scenario,
                &json("report.json"),
                &json("aplomb/summary.json"),
                &read("aplomb/telemetry.jsonl"),
                &read("aplomb.log"),
            )
        } else {
            let log = std::fs::read_to_string(&log_path).unwrap_or_default();
            plant_error(format!(
                "the MuJoCo plant stopped ({status}): {}; see {}",
                log.trim().lines().last().unwrap_or("no message"),
                log_path.display()
            ))
        };
        if result.status == Status::Passed || case.is_none() {
            let _ = std::fs::remove_dir_all(&folder);
        } else {
            result.report = Some(folder.display().to_string());
        }
        result
    }
}

/// Event kinds that are not faults: the controller's own changes, and the normal stop.
const NOT_FAULTS: [&str; 6] =
    ["guard_engaged", "guard_released", "com_target_clamped", "mode_changed", "stance_changed", "torque_off"];

/// The verdict of a plant run from the plant's `report`, the controller's `summary.json`,
/// its telemetry (JSON lines) and its log.
pub fn judge(
    file: &str,
    scenario: &Scenario,
    report: &Value,
    summary: &Value,
    telemetry: &str,
    log: &str,
) -> ScenarioResult {
    let ticks = report["ticks"].as_u64().unwrap_or(0) as usize;
    if ticks == 0 {
        let why = log.trim().lines().last().unwrap_or("no message");
        return ScenarioResult::error(file, "plant", format!("the controller ran no tick in MuJoCo: {why}"));
    }
    let mut messages = Vec::new();
    let mut faults = Vec::new();
    let mut guard_engaged = 0;
    for line in telemetry.lines() {
        let Ok(record) = serde_json::from_str::<Value>(line) else { continue };
        let time = record["time"].as_f64().unwrap_or(f64::NAN);
        for event in record["events"].as_array().into_iter().flatten() {
            let kind = event["kind"].as_str().unwrap_or("?");
            let stop = kind == "policy_started" && event["reason"]["kind"] == "stop_requested";
            if kind == "guard_engaged" {
                guard_engaged += 1;
            }
            if !NOT_FAULTS.contains(&kind) && !stop {
                let mut what = kind.to_owned();
                for key in ["joint", "error", "flags", "bus"] {
                    if !event[key].is_null() {
                        what.push_str(&format!(" {}", event[key]).replace('"', ""));
                    }
                }
                faults.push(format!("t={time:.3} s: {what}"));
            }
        }
        if let Some(n) = record["events_dropped"].as_u64().filter(|&n| n > 0) {
            faults.push(format!("t={time:.3} s: {n} more events"));
        }
    }
    if summary["exit_code"].as_i64().is_some_and(|c| c != 0) {
        faults.push(format!(
            "the run did not end cleanly (ended by {}, fault {})",
            summary["ended_by"].as_str().unwrap_or("?"),
            summary["fault"].as_str().unwrap_or("none")
        ));
    }
    if let Some(t) = report["fall"]["time"].as_f64() {
        messages.push(format!("fell at {t:.2} s (MuJoCo: {})", report["fall"]["reason"].as_str().unwrap_or("?")));
    }
    let mut final_reach_error = std::collections::BTreeMap::new();
    let a = &scenario.assertions;
    for (effector, &limit) in &a.max_reach_error {
        let label = format!("final-{effector}");
        let hand = report["hand"].as_array().into_iter().flatten().find(|h| h["label"] == label.as_str());
        match hand.and_then(|h| h["error_world"].as_f64()) {
            Some(e) => {
                final_reach_error.insert(effector.clone(), e);
                if e > limit {
                    messages.push(format!(
                        "final reach error of `{effector}` {:.2} mm > {:.2} mm (in MuJoCo)",
                        e * 1e3,
                        limit * 1e3
                    ));
                }
            }
            None => messages.push(format!("effector `{effector}` never had a target")),
        }
    }
    let min_margin = report["margins"]["min_mujoco"].as_f64();
    if let Some(limit) = a.min_margin {
        match min_margin {
            Some(m) if m >= limit => {}
            Some(m) => {
                messages.push(format!("minimum margin {:.2} mm < {:.2} mm (MuJoCo's contacts)", m * 1e3, limit * 1e3))
            }
            None => messages.push("no MuJoCo margin: the soles never touched the floor".into()),
        }
    }
    if a.no_fault && !faults.is_empty() {
        messages.push(format!("{} faults (first: {})", faults.len(), faults[0]));
    }
    let compute = &summary["loop"]["compute"];
    let tick_time = compute["p50"].as_f64().map(|p50| TickTime {
        p50,
        p99: compute["p99"].as_f64().unwrap_or(f64::NAN),
        max: compute["max"].as_f64().unwrap_or(f64::NAN),
    });
    let status = if messages.is_empty() { Status::Passed } else { Status::Failed };
    ScenarioResult {
        ticks,
        final_reach_error,
        min_margin,
        fell: report["fall"]["time"].as_f64(),
        guard_engaged,
        faults: faults.len(),
        overruns: summary["loop"]["overruns"].as_u64().unwrap_or(0) as usize,
        tick_time,
        ..ScenarioResult::new(file, status, messages)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(assertions: &str) -> Scenario {
        Scenario::from_yaml_str(&format!("name: s\nduration: 4\nrate: 100\nassert: {assertions}\n"), "s.yaml").unwrap()
    }

    fn report(fall: Option<f64>, margin: f64, hand: Option<f64>) -> Value {
        serde_json::json!({
            "ticks": 597,
            "fall": {"time": fall, "reason": fall.map(|_| "trunk tilt 31.0° > 30°")},
            "margins": {"min_mujoco": margin},
            "hand": [{"label": "final-l_hand", "effector": "l_hand", "error_world": hand}],
        })
    }

    fn summary(exit_code: i64) -> Value {
        serde_json::json!({"exit_code": exit_code, "ended_by": "duration", "fault": null,
            "loop": {"overruns": 3, "compute": {"p50": 0.0006, "p99": 0.014, "max": 0.015}}})
    }

    const TELEMETRY: &str = r#"{"time": 0.5, "events": [{"kind": "mode_changed", "mode": "running"}], "events_dropped": 0}
{"time": 1.25, "events": [{"kind": "servo_error", "joint": "l_knee", "bus": "legs", "servo": 12, "error": "no_response"}, {"kind": "guard_engaged", "margin": 0.004}], "events_dropped": 0}
{"time": 4.5, "events": [{"kind": "policy_started", "reason": {"kind": "stop_requested"}}, {"kind": "torque_off"}], "events_dropped": 0}
"#;

    #[test]
    fn the_plant_run_is_judged_by_the_scenario_assertions_on_mujoco_figures() {
        let s = scenario("{max_reach_error: {l_hand: 0.005}, min_margin: 0.02}");
        let ok = judge("a.yaml", &s, &report(None, 0.049, Some(0.0007)), &summary(0), TELEMETRY, "");
        assert_eq!(
            (ok.status, ok.faults, ok.guard_engaged, ok.overruns),
            (Status::Passed, 1, 1, 3),
            "{:?}",
            ok.messages
        );
        assert_eq!(ok.final_reach_error["l_hand"], 0.0007);
        assert_eq!(ok.tick_time.unwrap().p99, 0.014);

        let far = judge("a.yaml", &s, &report(None, 0.011, Some(0.0062)), &summary(0), TELEMETRY, "");
        assert_eq!(
            far.messages,
            [
                "final reach error of `l_hand` 6.20 mm > 5.00 mm (in MuJoCo)",
                "minimum margin 11.00 mm < 20.00 mm (MuJoCo's contacts)"
            ]
        );
        let fell = judge("a.yaml", &scenario("{}"), &report(Some(2.25), 0.03, None), &summary(0), TELEMETRY, "");
        assert_eq!(
            (fell.status, fell.messages[0].as_str()),
            (Status::Failed, "fell at 2.25 s (MuJoCo: trunk tilt 31.0° > 30°)")
        );
        let untargeted = judge("a.yaml", &s, &report(None, 0.049, None), &summary(0), TELEMETRY, "");
        assert_eq!(untargeted.messages, ["effector `l_hand` never had a target"]);

        let strict = scenario("{no_fault: true}");
        let faulty = judge("a.yaml", &strict, &report(None, 0.049, None), &summary(1), TELEMETRY, "");
        assert_eq!(faulty.messages, ["2 faults (first: t=1.250 s: servo_error l_knee no_response legs)"]);
        let idle = judge(
            "a.yaml",
            &strict,
            &serde_json::json!({"ticks": 0}),
            &Value::Null,
            "",
            "Error: scenario `s`, events[0]: unknown effector `l_paw`\n",
        );
        assert_eq!((idle.status, idle.error.as_deref()), (Status::Error, Some("plant")));
        assert!(idle.messages[0].ends_with("unknown effector `l_paw`"), "{:?}", idle.messages);
    }

    #[test]
    fn hil_sim_is_found_where_it_is_asked_for_or_named_as_missing() {
        let nowhere = std::env::temp_dir().join(format!("aplomb-no-hil-sim-{}", std::process::id()));
        std::fs::create_dir_all(&nowhere).unwrap();
        let e = Mujoco::locate(Some(&nowhere), None, &nowhere.join("aplomb"), &nowhere).unwrap_err();
        assert!(e.starts_with("--hil-sim ") && e.contains("no plant/__main__.py"), "{e}");
        let e = Mujoco::locate(None, Some(nowhere.clone()), &nowhere.join("aplomb"), &nowhere).unwrap_err();
        assert!(e.starts_with("APLOMB_HIL_SIM="), "{e}");
        // a hil-sim folder without its Python environment: the error says how to create it
        let fake = nowhere.join("repo/hil-sim");
        std::fs::create_dir_all(fake.join("plant")).unwrap();
        std::fs::write(fake.join("plant/__main__.py"), "").unwrap();
        let e = Mujoco::locate(None, None, &nowhere.join("repo/target/debug/aplomb"), &nowhere).unwrap_err();
        assert!(e.contains(".venv/bin/python is missing") && e.contains("setup.sh"), "{e}");
        let e = Mujoco::locate(None, None, Path::new("/aplomb"), &nowhere).unwrap_err();
        assert!(e.contains("--hil-sim DIR or APLOMB_HIL_SIM=DIR"), "{e}");
        let _ = std::fs::remove_dir_all(&nowhere);
    }
}
