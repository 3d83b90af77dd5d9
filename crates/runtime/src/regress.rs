//! Regression runs: every scenario of a folder on the simulated backend, in parallel, with a
//! JSON summary and a JUnit XML report; shards of a large batch and their merge. Each case that
//! ran can get its own report folder (summary, telemetry as JSON lines, CSV and MCAP, plots).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use aplomb_control::GuardParams;

use crate::report::write_report_for;
use crate::run::run_sim;
use crate::scenario::Scenario;

/// The outcome of one scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioResult {
    /// The scenario file, as given.
    pub file: String,
    /// Scenario name.
    pub name: String,
    /// Whether every assertion held (and the run could start).
    pub passed: bool,
    /// Failed assertions, or why the run could not start.
    pub failures: Vec<String>,
    /// Final reach error per effector, m.
    pub final_reach_error: std::collections::BTreeMap<String, f64>,
    /// Smallest margin after the soft start, m (`null` without soles).
    pub min_margin: Option<f64>,
    /// Balance-guard engagements.
    pub guard_engaged: usize,
    /// Number of faults.
    pub faults: usize,
    /// Ticks run.
    pub ticks: usize,
    /// Compute time per tick, s (median, p99, max): the only figures that vary between runs.
    pub tick_time: [f64; 3],
    /// The case's report folder, when one was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<String>,
}

/// The summary of a batch (or of a shard of one).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BatchSummary {
    /// Results, sorted by file.
    pub scenarios: Vec<ScenarioResult>,
    /// Scenarios that passed.
    pub passed: usize,
    /// Scenarios that failed.
    pub failed: usize,
    /// Shard `[k, n]` this summary covers; `[1, 1]` for a whole batch or a merge.
    pub shard: [usize; 2],
}

impl BatchSummary {
    fn from_results(mut scenarios: Vec<ScenarioResult>, shard: [usize; 2]) -> Self {
        scenarios.sort_by(|a, b| a.file.cmp(&b.file));
        let passed = scenarios.iter().filter(|s| s.passed).count();
        Self { failed: scenarios.len() - passed, passed, scenarios, shard }
    }

    /// Merges shard summaries into one; a scenario present twice is an error.
    pub fn merge(parts: Vec<BatchSummary>) -> Result<Self, String> {
        let mut all: Vec<ScenarioResult> = Vec::new();
        for part in parts {
            for s in part.scenarios {
                if all.iter().any(|a| a.file == s.file) {
                    return Err(format!("scenario `{}` appears in two partial reports", s.file));
                }
                all.push(s);
            }
        }
        Ok(Self::from_results(all, [1, 1]))
    }

    /// JUnit XML, one test case per scenario.
    pub fn junit(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
        let _ = writeln!(
            s,
            r#"<testsuite name="aplomb regress" tests="{}" failures="{}" errors="0">"#,
            self.scenarios.len(),
            self.failed
        );
        for r in &self.scenarios {
            let time = r.tick_time[0] * r.ticks as f64;
            let _ = write!(s, r#"  <testcase classname="aplomb.regress" name="{}" time="{time:.3}""#, xml(&r.file));
            if r.passed {
                let _ = writeln!(s, "/>");
            } else {
                let _ = writeln!(s, ">");
                let _ = writeln!(s, r#"    <failure message="{}"/>"#, xml(&r.failures.join("; ")));
                let _ = writeln!(s, "  </testcase>");
            }
        }
        let _ = writeln!(s, "</testsuite>");
        s
    }
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// The scenario files (`*.yaml`, `*.yml`) of `dir`, sorted, restricted to shard `k` of `n`
/// (1-based: file `i` belongs to shard `i mod n + 1`).
pub fn scenario_files(dir: &Path, shard: [usize; 2]) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "yaml" || x == "yml"))
        .collect();
    files.sort();
    let [k, n] = shard;
    Ok(files.into_iter().enumerate().filter(|(i, _)| i % n == k - 1).map(|(_, p)| p).collect())
}

/// The report folder of scenario file `path` under `reports`: the file's stem.
pub fn case_folder(reports: &Path, path: &Path) -> PathBuf {
    reports.join(path.file_stem().unwrap_or(path.as_os_str()))
}

/// Runs one scenario file: its `robot:` is resolved relative to the file. With `reports`, a
/// run that could start writes its report into [`case_folder`] (a report that cannot be
/// written fails the case, naming the file).
pub fn run_file(path: &Path, reports: Option<&Path>) -> ScenarioResult {
    let file = path.display().to_string();
    let fail = |name: String, why: String| ScenarioResult {
        file: file.clone(),
        name,
        passed: false,
        failures: vec![why],
        final_reach_error: Default::default(),
        min_margin: None,
        guard_engaged: 0,
        faults: 0,
        ticks: 0,
        tick_time: [0.0; 3],
        report: None,
    };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return fail(String::new(), format!("cannot read {file}: {e}")),
    };
    let scenario = match Scenario::from_yaml_str(&text, &file) {
        Ok(s) => s,
        Err(e) => return fail(String::new(), e.to_string()),
    };
    let Some(robot_path) = &scenario.robot else {
        return fail(scenario.name.clone(), format!("{file}: `robot:` is missing (a path relative to the scenario)"));
    };
    let robot_path = path.parent().unwrap_or(Path::new(".")).join(robot_path);
    let robot = match aplomb_description::load_robot(&robot_path) {
        Ok(r) => r,
        Err(e) => return fail(scenario.name.clone(), e.to_string()),
    };
    match run_sim(&robot, &scenario, |_| {}) {
        Ok(run) => {
            let mut report = None;
            let mut failures = run.summary.failures.clone();
            if let Some(reports) = reports {
                let folder = case_folder(reports, path);
                match write_report_for(&robot, &run, &folder, GuardParams::default().engage_margin) {
                    Ok(()) => report = Some(folder.display().to_string()),
                    Err(e) => failures.push(format!("the report could not be written: {e}")),
                }
            }
            let s = run.summary;
            ScenarioResult {
                file,
                name: s.scenario.clone(),
                passed: failures.is_empty(),
                failures,
                final_reach_error: s.final_reach_error,
                min_margin: s.min_margin.is_finite().then_some(s.min_margin),
                guard_engaged: s.guard_engaged,
                faults: s.faults.len(),
                ticks: s.ticks,
                tick_time: s.tick_time,
                report,
            }
        }
        Err(e) => fail(scenario.name.clone(), e.to_string()),
    }
}

/// Runs `files` on `threads` threads (0: one per core), each case's report under `reports`
/// when given; `progress(done, total)` after each.
pub fn run_batch(
    files: &[PathBuf],
    threads: usize,
    shard: [usize; 2],
    reports: Option<&Path>,
    progress: impl Fn(usize, usize) + Sync,
) -> BatchSummary {
    let threads = if threads == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { threads };
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(files.len()));
    std::thread::scope(|scope| {
        for _ in 0..threads.min(files.len()).max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(path) = files.get(i) else { break };
                let result = run_file(path, reports);
                results.lock().unwrap_or_else(|e| e.into_inner()).push(result);
                progress(done.fetch_add(1, Ordering::SeqCst) + 1, files.len());
            });
        }
    });
    BatchSummary::from_results(results.into_inner().unwrap_or_else(|e| e.into_inner()), shard)
}
