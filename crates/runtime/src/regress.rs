//! Regression runs: every scenario of a folder and its subfolders, in parallel, on the
//! simulated backend or through hil-sim's MuJoCo plant, with a JSON summary and a JUnit XML
//! report; shards of a large batch and their merge.
//!
//! - [`Batch::scan`] lists the scenario files (`*.yaml`, `*.yml`) of a folder, in its
//!   subfolders too unless asked not to (hidden entries are left out, links to folders are not
//!   followed), sorted by their path relative to the folder. The batch is identified by the
//!   SHA-256 of the listing `sha256sum` prints for those files in that order (content hash, two
//!   spaces, relative path, one line each): `cd DIR && sha256sum FILES… | sha256sum`.
//! - [`Shard`] `K/N`: file `i` (0-based) of the sorted list belongs to shard `i mod N + 1`; a
//!   shard without files is a pass with zero tests. [`Shard::from_env`] reads `APLOMB_SHARD` or
//!   the index variables of batch engines (Kubernetes Indexed Jobs, Slurm job arrays, GitLab,
//!   CircleCI and Buildkite parallel jobs).
//! - [`run_batch`] runs a shard's files on threads, calling back as each one finishes; a
//!   failing scenario keeps its report folder ([`write_report`]: summary, telemetry, plots).
//! - [`BatchSummary`] is the JSON summary: the build (aplomb version, git commit when known),
//!   the batch (its files and their hash), the shards it covers (host, start, wall time), and
//!   one [`ScenarioResult`] per file. [`BatchSummary::merge`] refuses parts that are not the
//!   shards of one batch run by one build, each shard once, and names what is missing,
//!   duplicated or mismatched. [`BatchSummary::junit`] writes JUnit XML (module [`junit`]).
//!
//! A scenario's verdict ([`Status`]): `passed`; `failed` (an assertion did not hold, or in
//! MuJoCo the robot fell); `error` (it could not run: a file that does not read or parse, a
//! robot that does not load, names the robot does not have, a plant that did not start);
//! `skipped` (the plant cannot drive that robot: hil-sim's emulator speaks Dynamixel only).
//! Compute-time overruns are reported (per scenario, in the summary), never asserted: they
//! measure the machine's load, not the controller, so `assert.max_overruns` is refused when
//! the scenario is read and such a file is an error.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::run::{run_sim, TickTime};
use crate::scenario::Scenario;
use crate::write_report;

pub mod junit;
pub mod mujoco;
mod shard;

pub use mujoco::Mujoco;
pub use shard::Shard;

/// The `format` of a summary this build writes and merges.
pub const FORMAT: &str = "aplomb-regress-summary/1";

/// The version of aplomb that ran a batch.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The git commit this build was made from, when the build knew it (see `build.rs`).
pub const GIT_COMMIT: Option<&str> = option_env!("APLOMB_GIT_COMMIT");

/// What a scenario came to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Every assertion held.
    Passed,
    /// An assertion did not hold (or the robot fell).
    Failed,
    /// The scenario could not be run.
    Error,
    /// The plant cannot run the scenario's robot.
    Skipped,
}

impl Status {
    /// `PASS`, `FAIL`, `ERROR`, `SKIP`.
    pub fn label(self) -> &'static str {
        match self {
            Status::Passed => "PASS",
            Status::Failed => "FAIL",
            Status::Error => "ERROR",
            Status::Skipped => "SKIP",
        }
    }
}

/// The outcome of one scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioResult {
    /// The file, relative to the batch folder (`/`-separated).
    pub file: String,
    /// Scenario name (empty when the file did not parse).
    pub name: String,
    /// The verdict.
    pub status: Status,
    /// The assertions that failed (`failed`), or why it did not run (`error`, `skipped`).
    pub messages: Vec<String>,
    /// For an `error`, what stopped it: `scenario` (unreadable, does not parse, refused, or
    /// names what the robot lacks), `robot` (does not load or cannot be driven), `plant` (the
    /// MuJoCo plant did not start or run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Wall-clock time of the scenario, s.
    pub wall_time: f64,
    /// Ticks run.
    pub ticks: usize,
    /// Final reach error per effector with a target, m.
    pub final_reach_error: BTreeMap<String, f64>,
    /// Smallest margin after the soft start, m (`null` without soles or without a run).
    pub min_margin: Option<f64>,
    /// Smallest margin of the extrapolated CoM after the soft start, m (the controller's
    /// estimate; `null` without soles or without a run).
    #[serde(default)]
    pub min_xcom_margin: Option<f64>,
    /// Time at which the robot fell, s (`null` when it stood).
    #[serde(default)]
    pub fell: Option<f64>,
    /// Balance-guard engagements.
    pub guard_engaged: usize,
    /// Faults, errors and holds.
    pub faults: usize,
    /// Ticks whose compute time exceeded the period (reported, never asserted).
    pub overruns: usize,
    /// Compute time per tick, s (`null` without a run).
    pub tick_time: Option<TickTime>,
    /// The report folder kept for a failing scenario (summary, telemetry, plots).
    pub report: Option<String>,
}

impl ScenarioResult {
    fn new(file: &str, status: Status, messages: Vec<String>) -> Self {
        Self {
            file: file.to_owned(),
            name: String::new(),
            status,
            messages,
            error: None,
            wall_time: 0.0,
            ticks: 0,
            final_reach_error: BTreeMap::new(),
            min_margin: None,
            min_xcom_margin: None,
            fell: None,
            guard_engaged: 0,
            faults: 0,
            overruns: 0,
            tick_time: None,
            report: None,
        }
    }

    /// An `error` of kind `kind` (see [`error`](Self::error)).
    pub fn error(file: &str, kind: &str, message: String) -> Self {
        Self { error: Some(kind.to_owned()), ..Self::new(file, Status::Error, vec![message]) }
    }
}

/// The scenario files of a batch, as every shard of it sees them.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BatchFiles {
    /// The folder's own name (the JUnit package and the root of the test classes).
    pub name: String,
    /// Every scenario file of the batch, relative to the folder, sorted.
    pub files: Vec<String>,
    /// SHA-256 of `sha256sum`'s listing of the files (see the module docs), hex.
    pub sha256: String,
}

/// A folder of scenarios.
#[derive(Clone, Debug)]
pub struct Batch {
    /// The folder, as given.
    pub dir: PathBuf,
    /// Its files and their identity.
    pub files: BatchFiles,
}

impl Batch {
    /// Lists the scenario files of `dir` (and of its subfolders when `recurse`) and hashes
    /// them. Errors name the file or folder.
    pub fn scan(dir: &Path, recurse: bool) -> io::Result<Self> {
        let named = |path: &Path, e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", path.display()));
        let mut files = Vec::new();
        let mut folders = vec![(dir.to_path_buf(), String::new())];
        while let Some((folder, prefix)) = folders.pop() {
            for entry in std::fs::read_dir(&folder).map_err(|e| named(&folder, e))? {
                let entry = entry.map_err(|e| named(&folder, e))?;
                let path = entry.path();
                let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
                    return Err(io::Error::new(
                        io::ErrorKind::InvalidData,
                        format!("{}: the name is not UTF-8; rename it", path.display()),
                    ));
                };
                if name.starts_with('.') {
                    continue;
                }
                let kind = entry.file_type().map_err(|e| named(&path, e))?;
                if kind.is_dir() {
                    if recurse {
                        folders.push((path, format!("{prefix}{name}/")));
                    }
                    continue;
                }
                let scenario = name.ends_with(".yaml") || name.ends_with(".yml");
                // a link to a file counts as the file; a link to a folder is not followed
                if scenario && (kind.is_file() || path.is_file()) {
                    files.push(format!("{prefix}{name}"));
                }
            }
        }
        files.sort();
        let mut listing = String::new();
        for file in &files {
            let path = dir.join(file);
            let bytes = std::fs::read(&path).map_err(|e| named(&path, e))?;
            let _ = writeln!(listing, "{}  {file}", hex(&Sha256::digest(&bytes)));
        }
        let name = std::fs::canonicalize(dir)
            .ok()
            .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "scenarios".into());
        let sha256 = hex(&Sha256::digest(listing.as_bytes()));
        Ok(Self { dir: dir.to_path_buf(), files: BatchFiles { name, files, sha256 } })
    }

    /// The files of shard `shard`, relative to the folder.
    pub fn shard(&self, shard: Shard) -> Vec<String> {
        shard_files(&self.files.files, shard)
    }
}

fn shard_files(files: &[String], shard: Shard) -> Vec<String> {
    files.iter().enumerate().filter(|(i, _)| shard.holds(*i)).map(|(_, f)| f.clone()).collect()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().fold(String::with_capacity(2 * bytes.len()), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// Which plant the scenarios run on.
#[derive(Debug)]
pub enum Plant {
    /// The simulated backend, in process ([`run_sim`]).
    Sim,
    /// hil-sim's MuJoCo plant behind the Dynamixel emulator, the unmodified `aplomb run` in
    /// lock-step with it (one process each per scenario; real time).
    Mujoco(Mujoco),
}

impl Plant {
    /// `sim` or `mujoco`.
    pub fn name(&self) -> &'static str {
        match self {
            Plant::Sim => "sim",
            Plant::Mujoco(_) => "mujoco",
        }
    }
}

/// One shard's run, as a summary (or a merge of summaries) covers it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardRun {
    /// Which shard.
    pub shard: Shard,
    /// Where the shard came from: `--shard`, an environment variable, or `whole batch`.
    pub source: String,
    /// The host it ran on.
    pub hostname: String,
    /// When it started, UTC (`YYYY-MM-DDTHH:MM:SS`).
    pub timestamp: String,
    /// When it started, s since the Unix epoch.
    pub started: f64,
    /// Its wall-clock time, s.
    pub wall_time: f64,
}

/// The summary of a batch, of a shard of one, or of a merge of shards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BatchSummary {
    /// [`FORMAT`].
    pub format: String,
    /// The aplomb version that ran it.
    pub aplomb_version: String,
    /// The git commit of that build, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub git_commit: Option<String>,
    /// `sim` or `mujoco`.
    pub plant: String,
    /// The whole batch this is (a part of).
    pub batch: BatchFiles,
    /// Number of shards the batch was split into.
    pub shard_count: usize,
    /// The shards covered, by index.
    pub shards: Vec<ShardRun>,
    /// Start of the earliest shard, UTC (`YYYY-MM-DDTHH:MM:SS`).
    pub timestamp: String,
    /// The hosts, comma-separated.
    pub hostname: String,
    /// From the earliest start to the latest end, s.
    pub wall_time: f64,
    /// Scenarios run (every status).
    pub tests: usize,
    /// Scenarios that passed.
    pub passed: usize,
    /// Scenarios that failed an assertion.
    pub failed: usize,
    /// Scenarios that could not run.
    pub errors: usize,
    /// Scenarios skipped.
    pub skipped: usize,
    /// Results, sorted by file.
    pub scenarios: Vec<ScenarioResult>,
}

impl BatchSummary {
    fn new(
        plant: &str,
        batch: BatchFiles,
        shard_count: usize,
        shards: Vec<ShardRun>,
        mut scenarios: Vec<ScenarioResult>,
    ) -> Self {
        scenarios.sort_by(|a, b| a.file.cmp(&b.file));
        let count = |s: Status| scenarios.iter().filter(|r| r.status == s).count();
        let started = shards.iter().map(|s| s.started).fold(f64::INFINITY, f64::min);
        let ended = shards.iter().map(|s| s.started + s.wall_time).fold(f64::NEG_INFINITY, f64::max);
        let hosts: BTreeSet<&str> = shards.iter().map(|s| s.hostname.as_str()).collect();
        Self {
            format: FORMAT.into(),
            aplomb_version: VERSION.into(),
            git_commit: GIT_COMMIT.map(str::to_owned),
            plant: plant.into(),
            batch,
            shard_count,
            timestamp: utc_timestamp(if started.is_finite() { started } else { 0.0 }),
            hostname: hosts.into_iter().collect::<Vec<_>>().join(","),
            wall_time: if ended >= started { ended - started } else { 0.0 },
            tests: scenarios.len(),
            passed: count(Status::Passed),
            failed: count(Status::Failed),
            errors: count(Status::Error),
            skipped: count(Status::Skipped),
            shards,
            scenarios,
        }
    }

    /// `true` when nothing failed and nothing was an error.
    pub fn ok(&self) -> bool {
        self.failed == 0 && self.errors == 0
    }

    /// Reads a summary written by [`FORMAT`]'s writer; `label` names it in errors.
    pub fn from_json(text: &str, label: &str) -> Result<Self, String> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("{label}: not JSON ({e})"))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            Some(other) => return Err(format!("{label}: a summary of format `{other}`; this build reads `{FORMAT}`")),
            None => return Err(format!("{label}: not an aplomb regress summary (no `format`)")),
        }
        serde_json::from_value(value).map_err(|e| format!("{label}: {e}"))
    }

    /// Merges the summaries of the shards of one batch; `parts` are (label, summary), the label
    /// naming the part in errors. Refused, with every problem named: parts of different
    /// batches, plants or builds; a shard given twice; a shard missing; a part whose results
    /// are not the files of its shards.
    pub fn merge(parts: Vec<(String, BatchSummary)>) -> Result<Self, String> {
        let Some((_, first)) = parts.first() else { return Err("no summaries to merge".into()) };
        let identity = |s: &BatchSummary| {
            format!(
                "batch {} ({} files of `{}`) in {} shards, plant {}, aplomb {}{}",
                &s.batch.sha256[..s.batch.sha256.len().min(12)],
                s.batch.files.len(),
                s.batch.name,
                s.shard_count,
                s.plant,
                s.aplomb_version,
                s.git_commit.as_deref().map_or(String::new(), |c| format!(" (commit {})", &c[..c.len().min(12)])),
            )
        };
        let mut groups: BTreeMap<String, Vec<&str>> = BTreeMap::new();
        for (label, part) in &parts {
            groups.entry(identity(part)).or_default().push(label);
        }
        if groups.len() > 1 {
            let mut message = String::from("the summaries are not shards of one batch run by one build:");
            for (id, labels) in &groups {
                let _ = write!(message, "\n  {}: {id}", labels.join(", "));
            }
            return Err(message);
        }
        let n = first.shard_count;
        let mut problems = Vec::new();
        let mut seen: BTreeMap<usize, Vec<&str>> = BTreeMap::new();
        for (label, part) in &parts {
            for run in &part.shards {
                seen.entry(run.shard.index).or_default().push(label);
            }
            let mut expected: Vec<String> =
                part.shards.iter().flat_map(|r| shard_files(&part.batch.files, r.shard)).collect();
            expected.sort();
            let got: Vec<String> = part.scenarios.iter().map(|s| s.file.clone()).collect();
            let shards: Vec<String> = part.shards.iter().map(|r| r.shard.to_string()).collect();
            let lacking: Vec<&String> = expected.iter().filter(|f| !got.contains(f)).collect();
            let extra: Vec<&String> = got.iter().filter(|f| !expected.contains(f)).collect();
            if !lacking.is_empty() {
                problems.push(format!("{label} (shard {}) has no result for {}", shards.join(", "), few(&lacking)));
            }
            if !extra.is_empty() {
                problems.push(format!(
                    "{label} (shard {}) has results outside its shard: {}",
                    shards.join(", "),
                    few(&extra)
                ));
            }
            if got.len() != got.iter().collect::<BTreeSet<_>>().len() {
                problems.push(format!("{label} has a file twice"));
            }
        }
        for (index, labels) in &seen {
            if labels.len() > 1 {
                problems.push(format!("shard {index}/{n} is given {} times: {}", labels.len(), labels.join(", ")));
            }
        }
        for index in 1..=n {
            if !seen.contains_key(&index) {
                let files = shard_files(&first.batch.files, Shard { index, count: n });
                let files: Vec<&String> = files.iter().collect();
                let what = if files.is_empty() { "no files".to_string() } else { few(&files) };
                problems.push(format!("shard {index}/{n} is missing (its files: {what})"));
            }
        }
        if !problems.is_empty() {
            return Err(format!("refusing to merge:\n  {}", problems.join("\n  ")));
        }
        let batch = first.batch.clone();
        let plant = first.plant.clone();
        let (version, commit) = (first.aplomb_version.clone(), first.git_commit.clone());
        let mut shards = Vec::new();
        let mut scenarios = Vec::new();
        for (_, part) in parts {
            shards.extend(part.shards);
            scenarios.extend(part.scenarios);
        }
        shards.sort_by_key(|r| r.shard.index);
        let mut merged = Self::new(&plant, batch, n, shards, scenarios);
        // the build that ran the shards, not the one merging
        (merged.aplomb_version, merged.git_commit) = (version, commit);
        Ok(merged)
    }

    /// The JUnit XML report (see [`junit`]).
    pub fn junit(&self) -> String {
        junit::write(self)
    }
}

/// Up to five names, then how many more.
fn few(names: &[&String]) -> String {
    let shown: Vec<&str> = names.iter().take(5).map(|s| s.as_str()).collect();
    match names.len() {
        n if n > 5 => format!("{} and {} more", shown.join(", "), n - 5),
        _ => shown.join(", "),
    }
}

/// How a batch runs.
#[derive(Debug)]
pub struct BatchOptions<'a> {
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// The plant.
    pub plant: &'a Plant,
    /// Where failing scenarios keep their report folder (`CASES/FILE/`); `None` keeps none.
    pub cases: Option<&'a Path>,
}

/// A scenario just finished, for progress reports.
#[derive(Debug)]
pub struct Finished<'a> {
    /// Scenarios finished so far, this one included.
    pub done: usize,
    /// Scenarios of the shard.
    pub total: usize,
    /// Its result.
    pub result: &'a ScenarioResult,
    /// Time since the shard started, s.
    pub elapsed: f64,
}

/// Runs the files of `shard` of `batch`; `source` says where the shard came from.
/// `finished` is called once per scenario as it ends, in order of `done`, never concurrently.
pub fn run_batch(
    batch: &Batch,
    shard: Shard,
    source: &str,
    options: &BatchOptions,
    finished: impl Fn(Finished) + Sync,
) -> BatchSummary {
    let files = batch.shard(shard);
    let threads = match options.threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    };
    let started_at = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
    let clock = Instant::now();
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(files.len()));
    std::thread::scope(|scope| {
        for _ in 0..threads.min(files.len()) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(file) = files.get(i) else { break };
                let result = run_file(&batch.dir, file, options);
                let mut results = results.lock().unwrap_or_else(|e| e.into_inner());
                results.push(result);
                let done = results.len();
                let elapsed = clock.elapsed().as_secs_f64();
                finished(Finished { done, total: files.len(), result: &results[done - 1], elapsed });
            });
        }
    });
    let run = ShardRun {
        shard,
        source: source.to_owned(),
        hostname: hostname(),
        timestamp: utc_timestamp(started_at),
        started: started_at,
        wall_time: clock.elapsed().as_secs_f64(),
    };
    let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    BatchSummary::new(options.plant.name(), batch.files.clone(), shard.count, vec![run], results)
}

/// Runs one scenario file (`file` relative to `dir`); its `robot:` is resolved relative to
/// the scenario file.
pub fn run_file(dir: &Path, file: &str, options: &BatchOptions) -> ScenarioResult {
    let clock = Instant::now();
    let mut result = run_file_timed(dir, file, options);
    result.wall_time = clock.elapsed().as_secs_f64();
    result
}

fn run_file_timed(dir: &Path, file: &str, options: &BatchOptions) -> ScenarioResult {
    let path = dir.join(file);
    let shown = path.display().to_string();
    let error = |name: &str, kind: &str, why: String| ScenarioResult {
        name: name.to_owned(),
        ..ScenarioResult::error(file, kind, why)
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => return error("", "scenario", format!("cannot read {shown}: {e}")),
    };
    let scenario = match Scenario::from_yaml_str(&text, &shown) {
        Ok(s) => s,
        Err(e) => return error("", "scenario", e.to_string()),
    };
    let Some(robot_file) = &scenario.robot else {
        let why = format!("{shown}: `robot:` is missing (a path relative to the scenario)");
        return error(&scenario.name, "scenario", why);
    };
    let robot_path = path.parent().unwrap_or(Path::new(".")).join(robot_file);
    let robot = match aplomb_description::load_robot(&robot_path) {
        Ok(r) => r,
        Err(e) => return error(&scenario.name, "robot", e.to_string()),
    };
    let case = options.cases.map(|c| c.join(file));
    if let Some(case) = &case {
        // a report folder left from an earlier run would pass for this run's
        if let Err(e) = std::fs::remove_dir_all(case) {
            if e.kind() != io::ErrorKind::NotFound {
                return error(&scenario.name, "scenario", format!("cannot clear {}: {e}", case.display()));
            }
        }
    }
    let mut result = match options.plant {
        Plant::Sim => run_on_sim(file, &scenario, &robot, case.as_deref()),
        Plant::Mujoco(m) => m.run(file, &path, &scenario, &robot, &robot_path, case.as_deref()),
    };
    result.name = scenario.name.clone();
    result
}

fn run_on_sim(
    file: &str,
    scenario: &Scenario,
    robot: &aplomb_description::Robot,
    case: Option<&Path>,
) -> ScenarioResult {
    let run = match run_sim(robot, scenario, |_| {}) {
        Ok(run) => run,
        Err(e) => {
            let kind = match e {
                crate::RunError::Scenario { .. } | crate::RunError::Reference { .. } => "scenario",
                _ => "robot",
            };
            return ScenarioResult::error(file, kind, e.to_string());
        }
    };
    let s = &run.summary;
    let status = if s.passed() { Status::Passed } else { Status::Failed };
    let mut result = ScenarioResult {
        ticks: s.ticks,
        final_reach_error: s.final_reach_error.clone(),
        min_margin: s.min_margin.is_finite().then_some(s.min_margin),
        min_xcom_margin: s.min_xcom_margin.is_finite().then_some(s.min_xcom_margin),
        fell: s.fell,
        guard_engaged: s.guard_engaged,
        faults: s.faults.len(),
        overruns: s.overruns,
        tick_time: Some(s.tick_time),
        ..ScenarioResult::new(file, status, s.failures.clone())
    };
    if let (Status::Failed, Some(case)) = (status, case) {
        match write_report(&run, case, aplomb_control::GuardParams::default().engage_margin) {
            Ok(()) => result.report = Some(case.display().to_string()),
            Err(e) => result.messages.push(format!("its report folder could not be written: {e}")),
        }
    }
    result
}

/// The name of this host: the kernel's, else `$HOSTNAME`, else `localhost`.
pub fn hostname() -> String {
    let from_file = |p: &str| std::fs::read_to_string(p).ok().map(|s| s.trim().to_owned()).filter(|s| !s.is_empty());
    from_file("/proc/sys/kernel/hostname")
        .or_else(|| from_file("/etc/hostname"))
        .or_else(|| std::env::var("HOSTNAME").ok().filter(|s| !s.is_empty()))
        .unwrap_or_else(|| "localhost".into())
}

/// `unix` s since the epoch as a UTC date and time, `YYYY-MM-DDTHH:MM:SS` (JUnit's form, no
/// zone), by the proleptic Gregorian calendar.
pub fn utc_timestamp(unix: f64) -> String {
    let secs = unix.floor() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // days since 1970-01-01 to a civil date, by eras of 400 years (146 097 days) from
    // 0000-03-01, so that the leap day ends a year
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let day_of_era = z.rem_euclid(146_097);
    let year_of_era = (day_of_era - day_of_era / 1460 + day_of_era / 36_524 - day_of_era / 146_096) / 365;
    let day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
    let month_from_march = (5 * day_of_year + 2) / 153;
    let day = day_of_year - (153 * month_from_march + 2) / 5 + 1;
    let month = if month_from_march < 10 { month_from_march + 3 } else { month_from_march - 9 };
    let year = year_of_era + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str, files: &[(&str, &str)]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("aplomb-regress-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for (file, text) in files {
            let path = dir.join(file);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, text).unwrap();
        }
        dir
    }

    #[test]
    fn utc_timestamps_are_civil_dates() {
        assert_eq!(utc_timestamp(0.0), "1970-01-01T00:00:00");
        assert_eq!(utc_timestamp(951_782_400.0), "2000-02-29T00:00:00");
        assert_eq!(utc_timestamp(1_709_210_096.9), "2024-02-29T12:34:56");
        assert_eq!(utc_timestamp(4_107_542_400.0), "2100-03-01T00:00:00"); // 2100 is not leap
        assert_eq!(utc_timestamp(-1.0), "1969-12-31T23:59:59");
    }

    #[test]
    fn a_batch_holds_the_scenarios_of_subfolders_sorted_and_hashes_them_as_sha256sum_does() {
        let dir = folder(
            "scan",
            &[("b.yaml", "B"), ("a.yml", "A"), ("sub/c.yaml", "C"), ("notes.txt", "x"), (".hidden/d.yaml", "D")],
        );
        let batch = Batch::scan(&dir, true).unwrap();
        assert_eq!(batch.files.files, ["a.yml", "b.yaml", "sub/c.yaml"]);
        // sha256sum a.yml b.yaml sub/c.yaml | sha256sum, with the digests of "A", "B", "C"
        let listing = "559aead08264d5795d3909718cdd05abd49572e84fe55590eef31a88a08fdffd  a.yml\n\
                       df7e70e5021544f4834bbee64a9e3789febc4be81470df629cad6ddb03320a5c  b.yaml\n\
                       6b23c0d5f35d1b11f9b683f0b0a617355deb11277d91ae091d399c655b87940d  sub/c.yaml\n";
        assert_eq!(batch.files.sha256, hex(&Sha256::digest(listing.as_bytes())));
        assert_eq!(Batch::scan(&dir, false).unwrap().files.files, ["a.yml", "b.yaml"]);
        // another content, another batch
        std::fs::write(dir.join("sub/c.yaml"), "C2").unwrap();
        assert_ne!(Batch::scan(&dir, true).unwrap().files.sha256, batch.files.sha256);
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn result(file: &str) -> ScenarioResult {
        ScenarioResult::new(file, Status::Passed, vec![])
    }

    fn part(files: &[&str], index: usize, count: usize) -> BatchSummary {
        let batch = BatchFiles {
            name: "s".into(),
            files: files.iter().map(|f| f.to_string()).collect(),
            sha256: "ab".repeat(32),
        };
        let shard = Shard { index, count };
        let run = ShardRun {
            shard,
            source: "--shard".into(),
            hostname: format!("node{index}"),
            timestamp: utc_timestamp(100.0 * index as f64),
            started: 100.0 * index as f64,
            wall_time: 10.0,
        };
        let results = shard_files(&batch.files, shard).iter().map(|f| result(f)).collect();
        BatchSummary::new("sim", batch, count, vec![run], results)
    }

    #[test]
    fn shards_merge_into_the_whole_batch_and_nothing_less() {
        let files = ["a.yaml", "b.yaml", "c.yaml"];
        let parts = || (1..=2).map(|k| (format!("{k}.json"), part(&files, k, 2))).collect::<Vec<_>>();
        let merged = BatchSummary::merge(parts()).unwrap();
        assert_eq!(merged.tests, 3);
        assert_eq!(merged.scenarios.iter().map(|s| s.file.as_str()).collect::<Vec<_>>(), files);
        assert_eq!(merged.hostname, "node1,node2");
        assert_eq!(merged.wall_time, 110.0); // 100 s → 210 s
                                             // a merge is itself a part: merging it again changes nothing
        assert_eq!(BatchSummary::merge(vec![("m.json".into(), merged.clone())]).unwrap(), merged);

        let missing = BatchSummary::merge(parts().into_iter().take(1).collect()).unwrap_err();
        assert!(missing.contains("shard 2/2 is missing (its files: b.yaml)"), "{missing}");
        let mut twice = parts();
        twice[1] = ("again.json".into(), part(&files, 1, 2));
        let twice = BatchSummary::merge(twice).unwrap_err();
        assert!(twice.contains("shard 1/2 is given 2 times: 1.json, again.json"), "{twice}");
        assert!(twice.contains("shard 2/2 is missing"), "{twice}");

        let mut other = parts();
        other[1].1.batch.sha256 = "cd".repeat(32);
        let other = BatchSummary::merge(other).unwrap_err();
        assert!(
            other.contains("not shards of one batch")
                && other.contains("1.json: batch abab")
                && other.contains("2.json: batch cdcd"),
            "{other}"
        );
        let mut counts = parts();
        counts[1] = ("of3.json".into(), part(&files, 2, 3));
        assert!(BatchSummary::merge(counts)
            .unwrap_err()
            .contains("of3.json: batch abababababab (3 files of `s`) in 3 shards"));

        let mut lacking = parts();
        lacking[0].1.scenarios.pop();
        let lacking = BatchSummary::merge(lacking).unwrap_err();
        assert!(lacking.contains("1.json (shard 1/2) has no result for c.yaml"), "{lacking}");
    }

    #[test]
    fn a_summary_reads_back_exactly_as_written() {
        // a figure the default float parser of serde_json reads one ulp off
        let mut summary = part(&["a.yaml"], 1, 1);
        summary.scenarios[0].min_margin = Some(0.000_389_170_559_275_670_36);
        let text = serde_json::to_string(&summary).unwrap();
        assert_eq!(BatchSummary::from_json(&text, "s.json").unwrap(), summary);
        let old = text.replace(FORMAT, "aplomb-regress-summary/0");
        assert!(BatchSummary::from_json(&old, "s.json").unwrap_err().contains("format `aplomb-regress-summary/0`"));
    }

    #[test]
    fn an_empty_shard_is_a_pass_with_zero_tests() {
        let dir = folder("empty", &[("a.yaml", "name: a\nduration: 1\n")]);
        let batch = Batch::scan(&dir, true).unwrap();
        let options = BatchOptions { threads: 0, plant: &Plant::Sim, cases: None };
        let summary = run_batch(&batch, Shard { index: 2, count: 2 }, "--shard", &options, |_| panic!("nothing runs"));
        assert_eq!((summary.tests, summary.ok(), summary.shards[0].shard.to_string()), (0, true, "2/2".to_string()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_that_does_not_parse_or_asserts_overruns_is_an_error_and_a_failing_one_keeps_its_report() {
        let configs = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
        let arm = format!("robot: {configs}/so_arm100.yaml\n");
        let dir = folder(
            "verdicts",
            &[
                ("broken.yaml", "name: broken\nduration: [1\n"),
                ("overruns.yaml", &format!("name: o\n{arm}duration: 1\nassert: {{max_overruns: 0}}\n")),
                ("sub/far.yaml", &format!("name: far\n{arm}duration: 2\nevents:\n  - {{at: 1.6, effector: tool, offset: [0.5, 0, 0], over: 0.2}}\nassert: {{max_reach_error: {{tool: 0.001}}}}\n")),
            ],
        );
        let cases = dir.join("cases");
        std::fs::create_dir_all(cases.join("sub/far.yaml")).unwrap();
        std::fs::write(cases.join("sub/far.yaml/stale.txt"), "from an earlier run").unwrap();
        let batch = Batch::scan(&dir, true).unwrap();
        let options = BatchOptions { threads: 2, plant: &Plant::Sim, cases: Some(&cases) };
        let lines = Mutex::new(Vec::new());
        let summary = run_batch(&batch, Shard::WHOLE, "whole batch", &options, |f| {
            lines.lock().unwrap().push((f.done, f.total, f.result.file.clone()));
        });
        let lines = lines.into_inner().unwrap();
        assert_eq!(lines.iter().map(|l| (l.0, l.1)).collect::<Vec<_>>(), [(1, 3), (2, 3), (3, 3)]);
        assert_eq!((summary.errors, summary.failed, summary.passed), (2, 1, 0));
        let [broken, overruns, far] = &summary.scenarios[..] else { panic!("{:?}", summary.scenarios) };
        assert_eq!((broken.status, broken.error.as_deref()), (Status::Error, Some("scenario")));
        assert!(broken.messages[0].contains("broken.yaml:"), "{:?}", broken.messages);
        assert!(overruns.messages[0].contains("max_overruns"), "{:?}", overruns.messages);
        assert_eq!(far.status, Status::Failed);
        assert!(far.messages[0].starts_with("final reach error of `tool`"), "{:?}", far.messages);
        let report = PathBuf::from(far.report.as_ref().unwrap());
        assert_eq!(report, cases.join("sub/far.yaml"));
        for kept in ["summary.json", "telemetry.jsonl", "telemetry.csv", "reach.svg", "joints.svg"] {
            assert!(report.join(kept).is_file(), "{kept} kept");
        }
        assert!(!report.join("stale.txt").exists(), "the earlier run's folder is cleared");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
