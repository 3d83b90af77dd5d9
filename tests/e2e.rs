//! End-to-end tests of the `aplomb` binary on the simulated backend: the demo's assertions,
//! regression runs with a passing and a failing scenario, shards and their merge, `check`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn aplomb(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aplomb")).args(args).current_dir(repo()).output().expect("the aplomb binary runs")
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aplomb-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn text(out: &[u8]) -> String {
    String::from_utf8_lossy(out).into_owned()
}

#[test]
fn demo_meets_its_assertions_and_writes_a_complete_report() {
    let dir = temp("demo");
    let out = aplomb(&["demo", "--report", dir.to_str().unwrap()]);
    assert!(out.status.success(), "demo failed:\n{}\n{}", text(&out.stdout), text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("verdict       PASS"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let reach = summary["final_reach_error"]["l_hand"].as_f64().unwrap();
    let margin = summary["min_margin"].as_f64().unwrap();
    println!("demo: final l_hand error {:.2} mm, min margin {:.1} mm", reach * 1e3, margin * 1e3);
    assert!(reach < 0.005 && margin > 0.005);
    assert_eq!(summary["ticks"].as_u64(), Some(2000));
    // one telemetry record per tick, ticks numbered without a gap
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("telemetry.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("each telemetry line is JSON"))
        .collect();
    assert_eq!(lines.len(), 2000);
    for (k, line) in lines.iter().enumerate() {
        assert_eq!(line["tick"].as_u64(), Some(k as u64));
    }
    assert_eq!(std::fs::read_to_string(dir.join("telemetry.csv")).unwrap().lines().count(), 2001);
    for plot in ["margin.svg", "support.svg", "reach.svg", "joints.svg"] {
        let svg = std::fs::read_to_string(dir.join(plot)).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{plot}");
    }
}

fn strip_timing(mut v: serde_json::Value) -> serde_json::Value {
    for s in v["scenarios"].as_array_mut().unwrap() {
        s.as_object_mut().unwrap().remove("tick_time");
    }
    v.as_object_mut().unwrap().remove("shard");
    v
}

#[test]
fn regress_reports_the_failing_scenario_and_shards_merge_to_the_same_summary() {
    let dir = temp("regress");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let full = aplomb(&["regress", "tests/scenarios", "--json", &path("all.json"), "--junit", &path("all.xml")]);
    assert!(!full.status.success(), "a failing scenario must fail the run");
    let stdout = text(&full.stdout);
    assert!(stdout.contains("FAIL tests/scenarios/reach-too-far.yaml"), "{stdout}");
    assert!(stdout.contains("2 passed, 1 failed"), "{stdout}");
    let junit = std::fs::read_to_string(dir.join("all.xml")).unwrap();
    assert_eq!(junit.matches("<testcase").count(), 3);
    assert_eq!(junit.matches("<failure").count(), 1);

    for k in ["1/2", "2/2"] {
        let name = k.replace('/', "of");
        let out = aplomb(&[
            "regress",
            "tests/scenarios",
            "--shard",
            k,
            "--json",
            &path(&format!("{name}.json")),
            "--junit",
            &path(&format!("{name}.xml")),
        ]);
        assert!(out.status.code().is_some(), "shard {k} ran");
    }
    let merged = aplomb(&[
        "regress",
        "merge",
        &path("1of2.json"),
        &path("2of2.json"),
        "--json",
        &path("merged.json"),
        "--junit",
        &path("merged.xml"),
    ]);
    assert!(!merged.status.success(), "the merge keeps the failure");
    let read = |n: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(n)).unwrap()).unwrap()
    };
    assert_eq!(strip_timing(read("merged.json")), strip_timing(read("all.json")), "deterministic runs, same summary");
}

#[test]
fn check_validates_every_config_and_names_the_broken_file() {
    let out = aplomb(&[
        "check",
        "configs/op3.yaml",
        "configs/so_arm100.yaml",
        "configs/fern.yaml",
        "configs/bird.yaml",
        "configs/human.yaml",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("20 joints (dof)") && stdout.contains("null space"), "{stdout}");

    let dir = temp("check");
    std::fs::create_dir_all(&dir).unwrap();
    let broken = dir.join("broken.yaml");
    std::fs::write(&broken, "name: broken\nlinks:\n  base: {}\n  arm:\n    parent: nowhere\n").unwrap();
    let out = aplomb(&["check", broken.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(stderr.contains("broken.yaml") && stderr.contains("nowhere"), "{stderr}");
}

#[test]
fn a_scenario_naming_an_unknown_effector_is_refused_before_anything_runs() {
    let dir = temp("scenario");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.yaml");
    std::fs::write(&file, "name: bad\nduration: 1.0\nevents:\n  - {at: 0.5, effector: l_paw, offset: [0, 0, 0.01]}\n")
        .unwrap();
    let out = aplomb(&[
        "run",
        "configs/op3.yaml",
        "--scenario",
        file.to_str().unwrap(),
        "--report",
        dir.join("r").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = text(&out.stderr);
    assert!(stderr.contains("unknown effector `l_paw`") && stderr.contains("events[0]"), "{stderr}");
    assert!(!dir.join("r").exists(), "no report for a run that did not start");

    // a hardware run with a bus left without a port, or a port for a bus the robot does not
    // have, is refused before any port is opened
    let out = aplomb(&["run", "configs/op3.yaml", "--backend", "dynamixel"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("bus `dxl` has no port"), "{}", text(&out.stderr));
    let out = aplomb(&["run", "configs/op3.yaml", "--backend", "dynamixel", "--port", "upper=/dev/null"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("the robot has no bus `upper`"), "{}", text(&out.stderr));
}
