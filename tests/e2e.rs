//! End-to-end tests of the `aplomb` binary on the simulated backend: the demo's assertions,
//! regression runs with a passing and a failing scenario (its report kept), shards from the
//! command line and the environment and their merge (refused when incomplete), subfolders,
//! progress without a terminal, seeds, `check`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The variables a batch engine sets for `aplomb regress --shard`: cleared for the tests, which
/// may run inside such a job.
const SHARD_VARIABLES: [&str; 13] = [
    "APLOMB_SHARD",
    "APLOMB_SHARD_COUNT",
    "JOB_COMPLETION_INDEX",
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_MAX",
    "SLURM_ARRAY_TASK_STEP",
    "SLURM_ARRAY_TASK_COUNT",
    "CI_NODE_INDEX",
    "CI_NODE_TOTAL",
    "CIRCLE_NODE_INDEX",
    "BUILDKITE_PARALLEL_JOB",
    "APLOMB_HIL_SIM",
];

/// `aplomb` in the repository, without the shard variables of the environment.
fn command() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_aplomb"));
    command.current_dir(repo());
    for v in SHARD_VARIABLES {
        command.env_remove(v);
    }
    command
}

fn aplomb(args: &[&str]) -> Output {
    command().args(args).output().expect("the aplomb binary runs")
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
    assert_mcap_complete(&dir.join("telemetry.mcap"));
    for plot in ["margin.svg", "support.svg", "reach.svg", "joints.svg"] {
        let svg = std::fs::read_to_string(dir.join(plot)).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{plot}");
    }
}

/// An MCAP file that was finished: the format's magic at both ends (a file cut short has no
/// footer). hil-sim/tests/test_mcap.py reads the channels and messages back with the `mcap`
/// Python package.
fn assert_mcap_complete(path: &Path) {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 2 * MAGIC.len(), "{}: {} bytes", path.display(), bytes.len());
    assert!(bytes.starts_with(MAGIC) && bytes.ends_with(MAGIC), "{}: not a finished MCAP file", path.display());
}

/// The summary without what differs from run to run: times, hosts, shards, report paths.
fn strip_timing(mut v: serde_json::Value) -> serde_json::Value {
    for s in v["scenarios"].as_array_mut().unwrap() {
        for key in ["tick_time", "wall_time", "overruns", "report"] {
            s.as_object_mut().unwrap().remove(key);
        }
    }
    for key in ["shards", "shard_count", "timestamp", "hostname", "wall_time"] {
        v.as_object_mut().unwrap().remove(key);
    }
    v
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn regress_reports_the_failing_scenario_keeps_its_report_and_shards_merge_to_the_same_summary() {
    let dir = temp("regress");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let cases = path("cases");
    let full = aplomb(&[
        "regress",
        "tests/scenarios",
        "--json",
        &path("all.json"),
        "--junit",
        &path("all.xml"),
        "--cases",
        &cases,
    ]);
    assert!(!full.status.success(), "a failing scenario must fail the run");
    let stdout = text(&full.stdout);
    assert!(stdout.contains("FAIL reach-too-far.yaml: final reach error of `l_hand`"), "{stdout}");
    assert!(stdout.contains("FAIL reach-too-far-mirror.yaml: final reach error of `r_hand`"), "{stdout}");
    assert!(stdout.contains("4 passed, 2 failed, 0 errors, 0 skipped"), "{stdout}");
    let junit = std::fs::read_to_string(dir.join("all.xml")).unwrap();
    assert_eq!(junit.matches("<testcase").count(), 6);
    assert_eq!(junit.matches("<failure type=\"assertion\"").count(), 2);
    // the failing scenario keeps its telemetry and plots; the passing ones keep nothing
    let kept = dir.join("cases/reach-too-far.yaml");
    for file in
        ["summary.json", "telemetry.jsonl", "telemetry.csv", "margin.svg", "reach.svg", "joints.svg", "support.svg"]
    {
        assert!(kept.join(file).is_file(), "{file} kept");
    }
    assert_mcap_complete(&kept.join("telemetry.mcap"));
    assert!(dir.join("cases/reach-too-far-mirror.yaml/summary.json").is_file());
    assert!(!dir.join("cases/stand.yaml").exists() && !dir.join("cases/reach-arm.yaml").exists());
    let all = read_json(&dir.join("all.json"));
    let too_far = all["scenarios"].as_array().unwrap().iter().find(|s| s["file"] == "reach-too-far.yaml").unwrap();
    assert_eq!(too_far["report"].as_str(), Some(kept.to_str().unwrap()));
    for key in ["p50", "p99", "max"] {
        assert!(all["scenarios"][0]["tick_time"][key].as_f64().unwrap() > 0.0, "tick_time.{key}");
    }
    assert_eq!(all["aplomb_version"].as_str(), Some(env!("CARGO_PKG_VERSION")));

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
            "--cases",
            &cases,
        ]);
        assert!(out.status.code().is_some(), "shard {k} ran");
    }
    let merge = |parts: &[&str]| {
        let mut args = vec!["regress", "merge"];
        args.extend(parts);
        let (json, junit) = (path("merged.json"), path("merged.xml"));
        args.extend(["--json", &json, "--junit", &junit]);
        let _ = std::fs::remove_file(&json);
        aplomb(&args)
    };
    let merged = merge(&[&path("1of2.json"), &path("2of2.json")]);
    assert!(!merged.status.success(), "the merge keeps the failure");
    assert!(text(&merged.stdout).contains("4 passed, 2 failed"), "{}", text(&merged.stdout));
    assert_eq!(
        strip_timing(read_json(&dir.join("merged.json"))),
        strip_timing(all),
        "deterministic runs, same summary"
    );
    assert_eq!(read_json(&dir.join("merged.json"))["shards"].as_array().unwrap().len(), 2);

    // one shard of two, a shard twice, a shard of another split: refused, named, nothing written
    let half = merge(&[&path("1of2.json")]);
    assert!(!half.status.success() && !dir.join("merged.json").exists());
    assert!(
        text(&half.stderr).contains(
            "shard 2/2 is missing (its files: reach-one-foot-mirror.yaml, reach-too-far-mirror.yaml, stand.yaml)"
        ),
        "{}",
        text(&half.stderr)
    );
    let twice = merge(&[&path("1of2.json"), &path("1of2.json"), &path("2of2.json")]);
    assert!(text(&twice.stderr).contains("shard 1/2 is given 2 times"), "{}", text(&twice.stderr));
    let mixed = merge(&[&path("1of2.json"), &path("all.json")]);
    assert!(text(&mixed.stderr).contains("not shards of one batch"), "{}", text(&mixed.stderr));
}

#[test]
fn an_empty_shard_passes_with_zero_tests_and_the_shard_can_come_from_the_environment() {
    let dir = temp("empty-shard");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let out = aplomb(&[
        "regress",
        "tests/scenarios",
        "--shard",
        "9/9",
        "--json",
        &path("9.json"),
        "--junit",
        &path("9.xml"),
        "--cases",
        &path("cases"),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("0 passed, 0 failed, 0 errors, 0 skipped"), "{}", text(&out.stdout));
    assert!(std::fs::read_to_string(dir.join("9.xml"))
        .unwrap()
        .contains(r#"tests="0" failures="0" errors="0" skipped="0""#));

    // a Slurm array task 2 of --array=1-3 runs shard 2/3: the second and fifth files
    let out = command()
        .args([
            "regress",
            "tests/scenarios",
            "--json",
            &path("slurm.json"),
            "--junit",
            &path("slurm.xml"),
            "--cases",
            &path("cases"),
        ])
        .envs([("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_MIN", "1"), ("SLURM_ARRAY_TASK_MAX", "3")])
        .output()
        .unwrap();
    assert!(!out.status.success(), "reach-too-far.yaml is the fifth file and fails");
    let summary = read_json(&dir.join("slurm.json"));
    let files: Vec<&str> =
        summary["scenarios"].as_array().unwrap().iter().map(|s| s["file"].as_str().unwrap()).collect();
    assert_eq!(files, ["reach-one-foot-mirror.yaml", "reach-too-far.yaml"]);
    assert_eq!(summary["shards"][0]["source"], "SLURM_ARRAY_TASK_ID=2, SLURM_ARRAY_TASK_MIN=1, SLURM_ARRAY_TASK_MAX=3");
}

#[test]
fn regress_recurses_into_subfolders_unless_told_not_to() {
    let dir = temp("recurse");
    std::fs::create_dir_all(dir.join("arm/left")).unwrap();
    let arm = std::fs::read_to_string(repo().join("tests/scenarios/reach-arm.yaml")).unwrap();
    let robot = repo().join("configs/so_arm100.yaml");
    let arm = arm.replace("../../configs/so_arm100.yaml", robot.to_str().unwrap());
    std::fs::write(dir.join("top.yaml"), &arm).unwrap();
    std::fs::write(dir.join("arm/left/deep.yml"), &arm).unwrap();
    let scenarios = dir.to_str().unwrap();
    let json = dir.join("out/s.json");
    let junit = dir.join("out/j.xml");
    let cases = dir.join("out/cases");
    let run = |extra: &[&str]| {
        let mut args = vec!["regress", scenarios, "--json", json.to_str().unwrap(), "--junit", junit.to_str().unwrap()];
        args.extend(["--cases", cases.to_str().unwrap()]);
        args.extend(extra);
        aplomb(&args)
    };
    let out = run(&[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let summary = read_json(&json);
    let files: Vec<&str> = summary["batch"]["files"].as_array().unwrap().iter().map(|f| f.as_str().unwrap()).collect();
    assert_eq!(files, ["arm/left/deep.yml", "top.yaml"]);
    // the folder's name (here the test's temporary folder) and the subfolders, dot-separated
    let package = dir.file_name().unwrap().to_str().unwrap();
    let report = std::fs::read_to_string(&junit).unwrap();
    assert!(report.contains(&format!(r#"classname="{package}.arm.left" name="arm/left/deep.yml""#)), "{report}");
    assert!(report.contains(&format!(r#"classname="{package}" name="top.yaml""#)), "{report}");
    let out = run(&["--no-recurse"]);
    assert!(out.status.success());
    assert_eq!(read_json(&json)["tests"], 1);
}

#[test]
fn without_a_terminal_regress_prints_a_line_per_scenario_as_it_finishes() {
    use std::io::BufRead as _;
    let dir = temp("progress");
    let mut child = command()
        .args(["regress", "tests/scenarios", "--threads", "1", "--json"])
        .arg(dir.join("s.json"))
        .arg("--junit")
        .arg(dir.join("j.xml"))
        .arg("--cases")
        .arg(dir.join("cases"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    let _ = lines.next(); // what runs where
    let first = lines.next().unwrap().unwrap();
    // one file finished, five more to run on one thread: the process is still at work
    let running = child.try_wait().unwrap().is_none();
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    let _ = child.wait();
    assert!(first.starts_with("[1/6] PASS reach-arm.yaml (") && first.contains("ETA"), "{first}");
    assert!(running, "the first line came only when the batch had ended");
    let order = [
        "[2/6] PASS reach-one-foot-mirror.yaml",
        "[3/6] PASS reach-one-foot.yaml",
        "[4/6] FAIL reach-too-far-mirror.yaml",
        "[5/6] FAIL reach-too-far.yaml",
        "[6/6] PASS stand.yaml",
    ];
    assert!(order.iter().zip(&rest).all(|(want, line)| line.starts_with(want)), "{rest:?}");
}

#[test]
fn a_seed_changes_the_simulated_noise_and_reproduces_the_run_bit_for_bit() {
    let dir = temp("seeds");
    std::fs::create_dir_all(&dir).unwrap();
    let telemetry = |seed: u64, tag: &str| -> Vec<serde_json::Value> {
        let file = dir.join(format!("seed{seed}.yaml"));
        std::fs::write(&file, format!("name: seed\nduration: 1.0\nseed: {seed}\n")).unwrap();
        let report = dir.join(format!("{tag}{seed}"));
        let out = aplomb(&[
            "run",
            "configs/op3.yaml",
            "--scenario",
            file.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        std::fs::read_to_string(report.join("telemetry.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("compute_time"); // wall clock, not the simulation
                v
            })
            .collect()
    };
    let (one, again, two) = (telemetry(1, "a"), telemetry(1, "b"), telemetry(2, "a"));
    assert_eq!(one.len(), 200);
    assert_eq!(one, again, "the same seed, the same run");
    let differ = one.iter().zip(&two).filter(|(a, b)| a["q_measured"] != b["q_measured"]).count();
    println!("seeds 1 and 2: measured joints differ on {differ} of {} ticks", one.len());
    assert!(differ > 100, "{differ}");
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
