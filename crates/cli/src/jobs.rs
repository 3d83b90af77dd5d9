//! `aplomb demo`, `aplomb run` (on the simulated backend or hardware) and `aplomb regress` (on
//! the simulated backend or hil-sim's MuJoCo plant).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use aplomb_control::GuardParams;
use aplomb_description::{load_robot, Robot};
use aplomb_runtime::regress::{run_batch, Batch, BatchOptions, BatchSummary, Finished, Mujoco, Plant, Shard, Status};
use aplomb_runtime::{run_sim, scenario::DEMO, summary_table, write_report_for, Scenario};

/// The OP3-class humanoid of `configs/`, built into the binary.
const OP3: &str = include_str!("../../../configs/op3.yaml");

/// Arguments of `aplomb demo`.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// Folder for the report (summary, telemetry, plots).
    #[arg(long, default_value = "reports/demo")]
    report: PathBuf,
    /// Switch servo sag compensation off.
    #[arg(long)]
    no_sag_compensation: bool,
}

/// The OP3-class humanoid on the simulated backend shifts onto its right foot and reaches
/// front-left with its left hand while balanced.
pub fn demo(args: DemoArgs) -> Result<()> {
    let robot = Robot::from_yaml_str(OP3, "configs/op3.yaml (built in)").map_err(anyhow::Error::new)?;
    let mut scenario = Scenario::from_yaml_str(DEMO, "built-in demo scenario")?;
    scenario.sag_compensation = !args.no_sag_compensation;
    run_and_report(&robot, &scenario, &args.report)
}

fn run_and_report(robot: &Robot, scenario: &Scenario, report: &Path) -> Result<()> {
    let started = std::time::Instant::now();
    let run = run_sim(robot, scenario, progress_line)?;
    eprintln!();
    write_report_for(robot, &run, report, GuardParams::default().engage_margin)
        .with_context(|| format!("writing the report to {}", report.display()))?;
    print!("{}", summary_table(&run.summary));
    println!("report        {} ({:.1} s)", report.display(), started.elapsed().as_secs_f64());
    if !run.summary.passed() {
        bail!(
            "scenario `{}`: {} assertion(s) failed: {}",
            scenario.name,
            run.summary.failures.len(),
            run.summary.failures.join("; ")
        );
    }
    Ok(())
}

/// A progress bar on standard error, drawn only when it is a terminal.
fn progress_line(fraction: f64) {
    use std::io::IsTerminal as _;
    if !std::io::stderr().is_terminal() {
        return;
    }
    let width = 30;
    let filled = (fraction * width as f64).round() as usize;
    eprint!("\r[{}{}] {:3.0} %", "#".repeat(filled), "-".repeat(width - filled), fraction * 100.0);
    let _ = std::io::stderr().flush();
}

/// The backend a run drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The in-process simulated servos.
    Sim,
    /// Dynamixel Protocol 2.0 servos on serial ports.
    Dynamixel,
    /// MIT-mode CAN motors.
    Can,
    /// Feetech STS/SCS servos on serial ports (the SO-100/SO-101 arms).
    Feetech,
}

impl From<Backend> for aplomb_runtime::Backend {
    fn from(b: Backend) -> Self {
        match b {
            Backend::Sim => aplomb_runtime::Backend::Sim,
            Backend::Dynamixel => aplomb_runtime::Backend::Dynamixel,
            Backend::Can => aplomb_runtime::Backend::Can,
            Backend::Feetech => aplomb_runtime::Backend::Feetech,
        }
    }
}

/// Arguments of `aplomb run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The robot file.
    robot: PathBuf,
    /// Which servos to drive.
    #[arg(long, value_enum, default_value = "sim")]
    backend: Backend,
    /// A scenario file; without one the robot stands still for 5 s.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Folder for the report.
    #[arg(long, default_value = "reports/run")]
    report: PathBuf,
    /// Where the buses are.
    #[command(flatten)]
    buses: crate::ports::BusArgs,
    /// Stop safely after this many seconds (hardware backends); default: the scenario's
    /// duration, or until Ctrl-C / SIGTERM without a scenario.
    #[arg(long, value_parser = crate::numbers::seconds)]
    duration: Option<f64>,
    /// Control rate in Hz for hardware backends, 1–2000 (default: the scenario's, else 200).
    #[arg(long, value_parser = crate::numbers::rate)]
    rate: Option<f64>,
    /// Compute-time budget of one tick in ms, for the overrun count (default: the period).
    #[arg(long, value_parser = crate::numbers::millis)]
    budget_ms: Option<f64>,
    /// Silence in ms after which a Dynamixel or Feetech servo counts as not answering (default: the backend's).
    #[arg(long, value_parser = crate::numbers::millis)]
    reply_timeout_ms: Option<f64>,
    /// Most telemetry kept on disk, MiB (JSON lines and CSV; older records rotate out).
    #[arg(long, default_value_t = 2048)]
    telemetry_max_mib: u64,
    /// Run the control loop real-time: SCHED_FIFO at this priority (1–99, 50 when given
    /// without a value), memory locked, on `--cpus`; refused with the fix when not permitted.
    #[arg(long, num_args = 0..=1, default_missing_value = "50", value_name = "PRIORITY")]
    realtime: Option<i32>,
    /// With --realtime: the CPUs the loop runs on, e.g. `1` or `2,3`.
    #[arg(long, value_delimiter = ',', requires = "realtime")]
    cpus: Vec<usize>,
    /// Test hook: panic inside tick N of the loop, to check the safe stop after a panic.
    #[arg(long, hide = true)]
    panic_at_tick: Option<u64>,
}

/// Runs a robot file with a scenario.
pub fn run(args: RunArgs) -> Result<ExitCode> {
    let robot = load_robot(&args.robot).map_err(anyhow::Error::new)?;
    let scenario = match &args.scenario {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            Scenario::from_yaml_str(&text, &path.display().to_string())?
        }
        None => Scenario::from_yaml_str("name: stand\nduration: 5.0\n", "built-in standing scenario")?,
    };
    match args.backend {
        Backend::Sim => run_and_report(&robot, &scenario, &args.report).map(|()| ExitCode::SUCCESS),
        backend => run_hardware(&robot, args.scenario.is_some().then_some(&scenario), &args, backend),
    }
}

fn run_hardware(robot: &Robot, scenario: Option<&Scenario>, args: &RunArgs, backend: Backend) -> Result<ExitCode> {
    use aplomb_control::{ControlParams, Controller};
    use aplomb_runtime::realtime::{stop_on_signals, LoopOptions, Stop};
    use aplomb_runtime::{run_to_folder, BusOptions, Buses, SessionOptions};

    let model = robot.compile().map_err(anyhow::Error::new)?;
    let mut params = ControlParams::default();
    if let Some(s) = scenario {
        params.sag_compensation = s.sag_compensation;
        params.guard.enabled = s.balance_guard;
    }
    // a servo that faults or stops answering is rebooted once, then the run stops safely
    params.safety.fault_policy = aplomb_control::FaultPolicy::RebootOnce;
    let (spec, plans) = aplomb_runtime::assemble(robot, &model, params)?;
    let options = LoopOptions {
        rate: args.rate.or(scenario.map(|s| s.rate)).unwrap_or(200.0),
        duration: args.duration.or(scenario.map(|s| s.duration)),
        budget: args.budget_ms.map(|ms| ms * 1e-3),
        panic_at_tick: args.panic_at_tick,
        ..LoopOptions::default()
    };
    options.check().map_err(anyhow::Error::msg)?;
    let bus_options = BusOptions {
        reply_timeout: args.reply_timeout_ms.map(|ms| std::time::Duration::from_secs_f64(ms * 1e-3)),
        ..args.buses.options(robot)?
    };
    // everything is checked before a port is opened
    let names = aplomb_runtime::names(&model, &spec, &plans);
    let mut controller = Controller::new(model.clone(), spec.clone())?;
    let stop = Stop::new();
    stop_on_signals(&stop)?;
    // real-time before any port is opened: a refusal moves nothing
    let realtime = match args.realtime {
        Some(priority) => {
            let outcome =
                aplomb_runtime::rt::apply(&aplomb_runtime::rt::RealtimeOptions { priority, cpus: args.cpus.clone() })
                    .map_err(anyhow::Error::msg)?;
            eprintln!(
                "real-time: {} priority {}, memory locked, CPU(s) {:?}",
                outcome.policy, outcome.priority, outcome.cpus
            );
            serde_json::to_value(&outcome)?
        }
        None => serde_json::json!({"policy": "SCHED_OTHER", "requested": false}),
    };
    let mut buses = Buses::open(robot, &model, &spec, &plans, backend.into(), &bus_options, options.rate)?;
    for line in buses.set_up_messages() {
        eprintln!("aplomb: {line}");
    }
    let mut session = SessionOptions::new(&args.report);
    session.telemetry_cap = args.telemetry_max_mib.max(1) << 20;
    session.plots = aplomb_report::PlotOptions {
        engage_margin: GuardParams::default().engage_margin,
        limits: model.joint_limits.clone(),
    };
    eprintln!(
        "running at {} Hz on {} bus(es); Ctrl-C, SIGTERM or SIGHUP stops safely",
        options.rate,
        buses.names().len()
    );
    let summary = run_to_folder(
        &mut controller,
        &mut buses,
        &names,
        scenario,
        &stop,
        &options,
        &session,
        &mut Extra(serde_json::json!({"realtime": realtime})),
    )?;
    report_session(&summary, &buses.board_figures(), &args.report)
}

/// A hook that only adds entries to the summary.
struct Extra(serde_json::Value);

impl aplomb_runtime::realtime::LoopHook for Extra {
    fn summary(&self) -> Option<serde_json::Value> {
        Some(self.0.clone())
    }
}

/// Prints a session's summary and returns its exit code.
pub fn report_session(
    summary: &aplomb_runtime::SessionSummary,
    boards: &[aplomb_runtime::hardware::BoardFigures],
    folder: &Path,
) -> Result<ExitCode> {
    for b in boards {
        println!(
            "contact board `{}`: {} reads, {} failed, {} without a new measurement, {} ticks without contacts, {} contacts on unknown channels",
            b.name, b.reads, b.errors, b.unchanged, b.ticks_without, b.unknown_channel
        );
    }
    println!("{}", summary.stats);
    match &summary.summary_file {
        Ok(path) => println!("report        {} ({})", folder.display(), path.display()),
        Err(e) => {
            eprintln!("aplomb: the summary could not be written: {e}; it is:");
            println!("{}", serde_json::to_string_pretty(&summary.json)?);
        }
    }
    let code = summary.exit_code();
    if code != 0 {
        eprintln!("aplomb: the run did not end cleanly ({}; exit code {code})", summary.stats.ended_by);
    }
    Ok(ExitCode::from(code.clamp(0, 255) as u8))
}

/// Arguments of `aplomb regress`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct RegressArgs {
    #[command(subcommand)]
    merge: Option<RegressCommand>,
    /// Folder of scenario files (`*.yaml`, `*.yml`; subfolders too), each naming its `robot:`.
    dir: Option<PathBuf>,
    /// Run only shard K of N (`K/N`, 1-based). Default: from the environment (`APLOMB_SHARD=K/N`,
    /// a Kubernetes Indexed Job's JOB_COMPLETION_INDEX with APLOMB_SHARD_COUNT, a Slurm array's
    /// SLURM_ARRAY_TASK_ID, GitLab's CI_NODE_INDEX, CircleCI's, Buildkite's), else the whole batch.
    #[arg(long, value_parser = Shard::parse)]
    shard: Option<Shard>,
    /// Only the folder's own files, not its subfolders'.
    #[arg(long)]
    no_recurse: bool,
    /// Where the scenarios run: the simulated backend, or hil-sim's MuJoCo plant behind the
    /// Dynamixel emulator (real time; the nightly tier).
    #[arg(long, value_enum, default_value = "sim")]
    plant: PlantArg,
    /// hil-sim's folder, for `--plant mujoco` (default: $APLOMB_HIL_SIM, else the hil-sim/ of the
    /// repository the binary was built in, else of the current folder or an ancestor).
    #[arg(long)]
    hil_sim: Option<PathBuf>,
    /// Where to write the JSON summary.
    #[arg(long, default_value = "reports/regress/summary.json")]
    json: PathBuf,
    /// Where to write the JUnit XML report.
    #[arg(long, default_value = "reports/regress/junit.xml")]
    junit: PathBuf,
    /// Where a failing scenario keeps its report folder (summary, telemetry, plots), at
    /// CASES/FILE/ with FILE its path in the batch.
    #[arg(long, default_value = "reports/regress/cases")]
    cases: PathBuf,
    /// Worker threads (0: one per core on the simulated backend, one with MuJoCo, whose runs
    /// are real time).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

/// The plant of `aplomb regress`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum PlantArg {
    /// The in-process simulated backend.
    Sim,
    /// hil-sim's MuJoCo plant through the Dynamixel emulator.
    Mujoco,
}

#[derive(clap::Subcommand)]
enum RegressCommand {
    /// Merge the JSON summaries of every shard of one batch into one summary and JUnit report;
    /// refuses a missing, duplicated or mismatched shard.
    Merge {
        /// The shards' JSON summaries.
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        /// Where to write the merged JSON summary.
        #[arg(long, default_value = "reports/regress/summary.json")]
        json: PathBuf,
        /// Where to write the merged JUnit XML report.
        #[arg(long, default_value = "reports/regress/junit.xml")]
        junit: PathBuf,
    },
}

/// Runs every scenario of a folder, or merges shard reports.
pub fn regress(args: RegressArgs) -> Result<()> {
    let summary = match args.merge {
        Some(RegressCommand::Merge { parts, json, junit }) => {
            let mut summaries = Vec::new();
            for part in &parts {
                let label = part.display().to_string();
                let text = std::fs::read_to_string(part).with_context(|| format!("reading {label}"))?;
                summaries.push((label.clone(), BatchSummary::from_json(&text, &label).map_err(anyhow::Error::msg)?));
            }
            let merged = BatchSummary::merge(summaries).map_err(anyhow::Error::msg)?;
            write_batch(&merged, &json, &junit)?;
            merged
        }
        None => {
            let Some(dir) = args.dir else { bail!("give a folder of scenarios, or `merge` and the shards' summaries") };
            let (shard, source) = match args.shard {
                Some(shard) => (shard, "--shard".to_string()),
                None => Shard::from_env(|name| std::env::var(name).ok())
                    .map_err(anyhow::Error::msg)?
                    .unwrap_or((Shard::WHOLE, "whole batch".into())),
            };
            let plant = match args.plant {
                PlantArg::Sim => Plant::Sim,
                PlantArg::Mujoco => {
                    let exe = std::env::current_exe().context("finding the aplomb binary")?;
                    let cwd = std::env::current_dir().context("reading the current folder")?;
                    let from_env = std::env::var_os("APLOMB_HIL_SIM").filter(|v| !v.is_empty()).map(PathBuf::from);
                    Plant::Mujoco(
                        Mujoco::locate(args.hil_sim.as_deref(), from_env, &exe, &cwd).map_err(anyhow::Error::msg)?,
                    )
                }
            };
            let batch = Batch::scan(&dir, !args.no_recurse).with_context(|| format!("reading {}", dir.display()))?;
            if batch.files.files.is_empty() {
                bail!(
                    "{}: no scenario files (*.yaml, *.yml){}",
                    dir.display(),
                    if args.no_recurse { "" } else { " in it or its subfolders" }
                );
            }
            let threads = match (args.threads, &plant) {
                (0, Plant::Mujoco(_)) => 1,
                (n, _) => n,
            };
            let files = batch.shard(shard).len();
            eprintln!(
                "aplomb regress: {files} of {} scenarios (shard {shard}, {source}) on {}",
                batch.files.files.len(),
                plant.name()
            );
            let options = BatchOptions { threads, plant: &plant, cases: Some(&args.cases) };
            let progress = Progress::new();
            let summary = run_batch(&batch, shard, &source, &options, |f| progress.show(&f));
            progress.end();
            write_batch(&summary, &args.json, &args.junit)?;
            summary
        }
    };
    for s in &summary.scenarios {
        let why = if s.status == Status::Passed { String::new() } else { format!(": {}", s.messages.join("; ")) };
        let report = s.report.as_ref().map_or(String::new(), |r| format!(" (report: {r})"));
        println!("{} {}{why}{report}", s.status.label(), s.file);
    }
    println!(
        "{} passed, {} failed, {} errors, {} skipped ({:.1} s)",
        summary.passed, summary.failed, summary.errors, summary.skipped, summary.wall_time
    );
    if !summary.ok() {
        bail!("{} scenario(s) failed, {} could not run", summary.failed, summary.errors);
    }
    Ok(())
}

/// Progress of a batch on standard error: a bar redrawn in place on a terminal; otherwise (a
/// CI log, a file) one line per finished scenario, as it finishes.
struct Progress {
    terminal: bool,
    failed: std::sync::atomic::AtomicUsize,
}

impl Progress {
    fn new() -> Self {
        use std::io::IsTerminal as _;
        Self { terminal: std::io::stderr().is_terminal(), failed: 0.into() }
    }

    fn show(&self, f: &Finished) {
        use std::sync::atomic::Ordering;
        let eta = f.elapsed / f.done as f64 * (f.total - f.done) as f64;
        let mut err = std::io::stderr().lock();
        if self.terminal {
            if f.result.status != Status::Passed && f.result.status != Status::Skipped {
                self.failed.fetch_add(1, Ordering::Relaxed);
            }
            let width = 30;
            let filled = f.done * width / f.total.max(1);
            let _ = write!(
                err,
                "\r[{}{}] {}/{}, {} not passed, {:.0} s, ETA {:.0} s ",
                "#".repeat(filled),
                "-".repeat(width - filled),
                f.done,
                f.total,
                self.failed.load(Ordering::Relaxed),
                f.elapsed,
                eta
            );
        } else {
            let _ = writeln!(
                err,
                "[{}/{}] {} {} ({:.1} s); elapsed {:.1} s, ETA {:.0} s",
                f.done,
                f.total,
                f.result.status.label(),
                f.result.file,
                f.result.wall_time,
                f.elapsed,
                eta
            );
        }
        let _ = err.flush();
    }

    fn end(&self) {
        if self.terminal {
            eprintln!();
        }
    }
}

fn write_batch(summary: &BatchSummary, json: &Path, junit: &Path) -> Result<()> {
    for path in [json, junit] {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
    }
    std::fs::write(json, serde_json::to_string_pretty(summary)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    std::fs::write(junit, summary.junit()).with_context(|| format!("writing {}", junit.display()))?;
    Ok(())
}
