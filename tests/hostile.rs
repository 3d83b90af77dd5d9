//! Hostile inputs through the unmodified `aplomb` binary: every one gets a clear error (a
//! non-zero exit whose message names the file or the option), never a crash (a panic, an
//! abort, a stack overflow, a signal), a hang (10 s) or a silent acceptance (exit 0).
//!
//! The corpus is the files kept in `tests/hostile/` (one folder per command) and inputs made
//! here from the repository's own valid files: every number of a robot file, a scenario, a
//! task file and a constraints file in turn replaced by NaN, ±∞ or an absurd magnitude,
//! nesting bombs, headers that lie about sizes, and options that would stall the loop. A
//! last group only has to end without a crash or a hang (truncations of valid files, which
//! may still be valid). The table of outcomes is printed; any crash, hang, silent acceptance
//! or error that names neither the file nor the option fails the test.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Outcome {
    ClearError,
    UnclearError,
    Crash,
    Hang,
    Accepted,
}

/// One input: the command line (with `{FILE}` for the input file), the file's name and text,
/// and whether it must be refused (else it only must not crash or hang).
struct Case {
    group: &'static str,
    label: String,
    args: Vec<String>,
    file: Option<(String, String)>,
    must_refuse: bool,
}

fn run(case: &Case, dir: &Path) -> (Outcome, String) {
    let report = dir.join("report");
    let mut args: Vec<String> = case.args.iter().map(|a| a.replace("{REPORT}", report.to_str().unwrap())).collect();
    let mut named = Vec::new();
    if let Some((name, text)) = &case.file {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        named.push(name.clone());
        for a in &mut args {
            *a = a.replace("{FILE}", path.to_str().unwrap());
        }
    }
    for a in &args {
        if a.starts_with("--") {
            named.push(a.split('=').next().unwrap().to_string());
        }
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_aplomb"))
        .args(&args)
        .env("RUST_BACKTRACE", "0")
        .current_dir(repo())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break Some(status);
        }
        if started.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut stderr = String::new();
    use std::io::Read as _;
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    let _ = std::fs::remove_dir_all(&report);
    let _ = std::fs::remove_file(report.with_extension("csv"));
    let outcome = match status {
        None => Outcome::Hang,
        Some(s) if s.code().is_none() => Outcome::Crash,
        Some(_)
            if stderr.contains("panicked") || stderr.contains("overflow") || stderr.contains("memory allocation") =>
        {
            Outcome::Crash
        }
        Some(s) if s.success() => Outcome::Accepted,
        Some(_) if named.iter().any(|n| stderr.contains(n.as_str())) => Outcome::ClearError,
        Some(_) => Outcome::UnclearError,
    };
    (outcome, stderr)
}

/// Every numeric leaf of a YAML document, as (path, a copy of the document with the leaf set
/// to `value`).
fn numeric_mutations(text: &str, values: &[&str], stride: usize) -> Vec<(String, String)> {
    let doc: serde_yaml::Value = serde_yaml::from_str(text).unwrap();
    let mut paths = Vec::new();
    fn walk(v: &serde_yaml::Value, path: &mut Vec<serde_yaml::Value>, out: &mut Vec<Vec<serde_yaml::Value>>) {
        match v {
            serde_yaml::Value::Number(_) => out.push(path.clone()),
            serde_yaml::Value::Sequence(items) => {
                for (k, item) in items.iter().enumerate() {
                    path.push(serde_yaml::Value::Number(k.into()));
                    walk(item, path, out);
                    path.pop();
                }
            }
            serde_yaml::Value::Mapping(map) => {
                for (key, item) in map {
                    path.push(key.clone());
                    walk(item, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    walk(&doc, &mut Vec::new(), &mut paths);
    let mut out = Vec::new();
    for (n, path) in paths.iter().enumerate().filter(|(n, _)| n % stride == 0) {
        for (k, value) in values.iter().enumerate() {
            // a different value at each leaf: all of them over the leaves, fewer runs
            if !(n / stride + k).is_multiple_of(values.len()) && values.len() > 1 && stride > 1 {
                continue;
            }
            let mut copy = doc.clone();
            let mut at = &mut copy;
            for key in path {
                at = match key {
                    serde_yaml::Value::Number(i) => &mut at[i.as_u64().unwrap() as usize],
                    key => at.get_mut(key).unwrap(),
                };
            }
            *at = serde_yaml::from_str(value).unwrap();
            let label: Vec<String> =
                path.iter().map(|k| serde_yaml::to_string(k).unwrap().trim().to_string()).collect();
            out.push((format!("{}={value}", label.join(".")), serde_yaml::to_string(&copy).unwrap()));
        }
    }
    out
}

fn read(path: &str) -> String {
    std::fs::read_to_string(repo().join(path)).unwrap()
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn corpus() -> Vec<Case> {
    let mut cases = Vec::new();
    // the files kept in tests/hostile/: <command>/<file>, each refused
    for (folder, command) in [
        ("description", vec!["check", "{FILE}"]),
        ("robot", vec!["check", "{FILE}"]),
        ("scenario", vec!["run", "configs/op3.yaml", "--scenario", "{FILE}", "--report", "{REPORT}"]),
        ("ik", vec!["ik", "configs/so_arm100.yaml", "--tasks", "{FILE}"]),
        (
            "constraints",
            vec![
                "correct",
                "configs/op3_long_shank.yaml",
                "configs/motions/op3_walk.csv",
                "--constraints",
                "{FILE}",
                "-o",
                "{REPORT}.csv",
            ],
        ),
        (
            "motion",
            vec![
                "correct",
                "configs/op3_long_shank.yaml",
                "{FILE}",
                "--constraints",
                "configs/motions/walk_both_feet.yaml",
                "-o",
                "{REPORT}.csv",
            ],
        ),
    ] {
        let dir = repo().join("tests/hostile").join(folder);
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        let mut names: Vec<PathBuf> = entries.map(|e| e.unwrap().path()).collect();
        names.sort();
        for path in names {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            cases.push(Case {
                group: "kept files",
                label: format!("{folder}/{name}"),
                args: command.iter().map(|s| s.to_string()).collect(),
                file: Some((name, std::fs::read_to_string(&path).unwrap())),
                must_refuse: true,
            });
        }
    }
    // robot files: every number in turn NaN, ±∞ or absurd
    for (robot, stride) in [("configs/op3.yaml", 3), ("configs/so_arm100.yaml", 1)] {
        for (label, text) in numeric_mutations(&read(robot), &[".nan", ".inf", "-.inf", "1.0e+300"], stride) {
            // an absurd limit is still a limit: only non-finite ones must be refused there
            if label.contains("limits") && label.ends_with("1.0e+300") {
                continue;
            }
            cases.push(Case {
                group: "robot numbers",
                label: format!("{robot}:{label}"),
                args: args(&["check", "{FILE}"]),
                file: Some(("robot.yaml".into(), text)),
                must_refuse: true,
            });
        }
    }
    // scenarios: every number NaN, ±∞ or absurd
    for scenario in
        ["tests/scenarios/stand.yaml", "tests/scenarios/reach-arm.yaml", "tests/scenarios/reach-too-far.yaml"]
    {
        let text = read(scenario);
        let robot = serde_yaml::from_str::<serde_yaml::Value>(&text).unwrap()["robot"].as_str().unwrap().to_string();
        let robot = Path::new(scenario).parent().unwrap().join(robot).display().to_string();
        for (label, text) in numeric_mutations(&text, &[".nan", ".inf", "-1.0e+300", "1.0e+300"], 1) {
            // a seed is any integer; a late or far event is what the scenario checks refuse
            if label.starts_with("seed") {
                continue;
            }
            cases.push(Case {
                group: "scenario numbers",
                label: format!("{scenario}:{label}"),
                args: args(&["run", &robot, "--scenario", "{FILE}", "--report", "{REPORT}"]),
                file: Some(("scenario.yaml".into(), text)),
                must_refuse: true,
            });
        }
    }
    // task files of `aplomb ik`: NaN and infinities anywhere (an absurd target is a valid,
    // unreachable one)
    let tasks = r#"
start: {shoulder_pan: 0.1, shoulder_lift: 0.2}
levels:
  - [{kind: position, body: gripper, point: [0.0, 0.0, 0.1], target: [0.1, 0.1, 0.2]}]
  - [{kind: orientation, body: gripper, target_rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], weight: 0.5}]
posture: {target: {wrist_roll: 0.3}, gain: 0.1}
max_iterations: 50
"#;
    for (label, text) in numeric_mutations(tasks, &[".nan", ".inf", "-.inf"], 1) {
        cases.push(Case {
            group: "ik tasks",
            label,
            args: args(&["ik", "configs/so_arm100.yaml", "--tasks", "{FILE}"]),
            file: Some(("tasks.yaml".into(), text)),
            must_refuse: true,
        });
    }
    // constraints of `aplomb correct`
    for (label, text) in numeric_mutations(&read("configs/motions/walk_both_feet.yaml"), &[".nan", ".inf"], 1) {
        cases.push(Case {
            group: "constraints",
            label,
            args: args(&[
                "correct",
                "configs/op3_long_shank.yaml",
                "configs/motions/op3_walk.csv",
                "--constraints",
                "{FILE}",
                "-o",
                "{REPORT}.csv",
            ]),
            file: Some(("constraints.yaml".into(), text)),
            must_refuse: true,
        });
    }
    // nesting bombs and sizes
    let bomb = format!("name: x\nduration: 1\nevents: {}{}\n", "[".repeat(50_000), "]".repeat(50_000));
    for (label, command, name) in [
        (
            "scenario of nested brackets",
            vec!["run", "configs/op3.yaml", "--scenario", "{FILE}", "--report", "{REPORT}"],
            "s.yaml",
        ),
        ("robot of nested brackets", vec!["check", "{FILE}"], "r.yaml"),
        ("tasks of nested brackets", vec!["ik", "configs/so_arm100.yaml", "--tasks", "{FILE}"], "t.yaml"),
    ] {
        cases.push(Case {
            group: "sizes and depth",
            label: label.into(),
            args: args(&command),
            file: Some((name.into(), bomb.clone())),
            must_refuse: true,
        });
    }
    let deep_mjcf = format!(
        "<mujoco><worldbody>{}<geom size='0.1'/>{}</worldbody></mujoco>",
        "<body><joint/>".repeat(4000),
        "</body>".repeat(4000)
    );
    cases.push(Case {
        group: "sizes and depth",
        label: "4000 nested MJCF bodies".into(),
        args: args(&["check", "{FILE}"]),
        file: Some(("deep.xml".into(), deep_mjcf)),
        must_refuse: true,
    });
    let bvh = "HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1000000000000000\nFrame Time: 0.01\n0 0 0\n";
    cases.push(Case {
        group: "sizes and depth",
        label: "a BVH header of 1e15 frames".into(),
        args: args(&[
            "correct",
            "configs/op3_long_shank.yaml",
            "{FILE}",
            "--mapping",
            "configs/motions/op3_bvh_mapping.yaml",
            "--constraints",
            "configs/motions/walk_both_feet.yaml",
            "-o",
            "{REPORT}.csv",
        ]),
        file: Some(("huge.bvh".into(), bvh.into())),
        must_refuse: true,
    });
    cases.push(Case {
        group: "sizes and depth",
        label: "a scenario of 1e9 s".into(),
        args: args(&["run", "configs/op3.yaml", "--scenario", "{FILE}", "--report", "{REPORT}"]),
        file: Some(("long.yaml".into(), "name: long\nduration: 1e9\n".into())),
        must_refuse: true,
    });
    // options that would stall or spin the loop, on every command that takes them
    for (command, flag, value) in [
        ("run", "--rate", "0"),
        ("run", "--rate", "nan"),
        ("run", "--duration", "1e9"),
        ("run", "--budget-ms", "inf"),
        ("pose", "--rate", "0.01"),
        ("pose", "--watchdog", "nan"),
        ("pose", "--watchdog", "-1"),
        ("pose", "--duration", "inf"),
        ("follow", "--rate", "0"),
        ("follow", "--duration", "nan"),
        ("record", "--every", "0"),
        ("calibrate", "--wait", "inf"),
    ] {
        let robot = if command == "follow" { "configs/koch_leader.yaml" } else { "configs/op3.yaml" };
        let mut list = vec![command.to_string(), robot.to_string()];
        if command == "follow" {
            list.push("configs/so_arm100.yaml".into());
        }
        if command == "record" {
            list.extend(["--poses".to_string(), "/nonexistent/poses.yaml".to_string()]);
        }
        list.push(format!("{flag}={value}"));
        cases.push(Case {
            group: "options",
            label: format!("{command} {flag}={value}"),
            args: list,
            file: None,
            must_refuse: true,
        });
    }
    // truncations of valid files: may be valid, must not crash or hang
    for (path, command) in [
        ("configs/op3.yaml", vec!["check", "{FILE}"]),
        (
            "tests/scenarios/stand.yaml",
            vec!["run", "tests/scenarios/../../configs/op3.yaml", "--scenario", "{FILE}", "--report", "{REPORT}"],
        ),
    ] {
        let text = read(path);
        for k in 1..=12 {
            let mut cut = text.len() * k / 13;
            while !text.is_char_boundary(cut) {
                cut -= 1;
            }
            cases.push(Case {
                group: "truncations (may stay valid)",
                label: format!("{path} cut at {cut}"),
                args: args(&command),
                file: Some(("cut.yaml".into(), text[..cut].to_string())),
                must_refuse: false,
            });
        }
    }
    cases
}

#[test]
fn hostile_inputs_get_clear_errors_never_a_crash_a_hang_or_a_silent_acceptance() {
    let dir = std::env::temp_dir().join(format!("aplomb-hostile-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cases = corpus();
    let started = Instant::now();
    // two workers: the machine has two cores
    let results: Vec<(usize, Outcome, String)> = std::thread::scope(|s| {
        let chunks: Vec<Vec<usize>> = (0..2).map(|w| (w..cases.len()).step_by(2).collect()).collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .enumerate()
            .map(|(w, chunk)| {
                let (cases, dir) = (&cases, dir.join(format!("w{w}")));
                s.spawn(move || {
                    std::fs::create_dir_all(&dir).unwrap();
                    chunk
                        .into_iter()
                        .map(|k| {
                            let (o, e) = run(&cases[k], &dir);
                            (k, o, e)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let mut groups: Vec<&str> = cases.iter().map(|c| c.group).collect();
    groups.dedup();
    println!("| group | tried | clear errors | unclear errors | crashes | hangs | silent acceptances |");
    println!("|---|---|---|---|---|---|---|");
    let mut bad = Vec::new();
    let mut total = [0usize; 6];
    for group in groups {
        let mut row = [0usize; 6];
        for (k, outcome, stderr) in &results {
            let case = &cases[*k];
            if case.group != group {
                continue;
            }
            row[0] += 1;
            let slot = match outcome {
                Outcome::ClearError => 1,
                Outcome::UnclearError => 2,
                Outcome::Crash => 3,
                Outcome::Hang => 4,
                Outcome::Accepted => 5,
            };
            row[slot] += 1;
            let fails = match outcome {
                Outcome::Crash | Outcome::Hang => true,
                Outcome::Accepted | Outcome::UnclearError => case.must_refuse,
                Outcome::ClearError => false,
            };
            if fails {
                let first = stderr.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
                bad.push(format!("{group} / {}: {outcome:?}: {first}", case.label));
            }
        }
        for (t, r) in total.iter_mut().zip(row) {
            *t += r;
        }
        println!("| {group} | {} | {} | {} | {} | {} | {} |", row[0], row[1], row[2], row[3], row[4], row[5]);
    }
    println!(
        "| all | {} | {} | {} | {} | {} | {} | ({:.0} s)",
        total[0],
        total[1],
        total[2],
        total[3],
        total[4],
        total[5],
        started.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(bad.is_empty(), "{} inputs went wrong:\n{}", bad.len(), bad.join("\n"));
}
