//! `aplomb calibrate`, `aplomb record`, `aplomb follow`: servo rigs moved by hand.

use std::io::BufRead as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use crate::ports::port_map;
use anyhow::{bail, Context as _, Result};
use aplomb_control::Bus;
use aplomb_description::{load_robot, Robot};
use aplomb_model::Model;
use aplomb_rig::calibrate::{capture_range, capture_reference, results, CalibrateOptions};
use aplomb_rig::follow::{follow_sim, ready_posture, FollowOptions, LeaderHook, Retarget, SimFollower};
use aplomb_rig::record::{capture, save_to_pose_set, Captured};
use aplomb_rig::rig::{open_hardware, open_sim};
use aplomb_rig::{write_calibration, Angles, AnyBus, CalibrationPlan, JointCalibration, Rig};

/// Where a rig's servos are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RigBackend {
    /// Simulated servos (nobody moves them by hand: for trying the workflow).
    Sim,
    /// Dynamixel Protocol 2.0 servos on serial ports.
    Dynamixel,
    /// Feetech STS/SCS servos on serial ports (the SO-100/SO-101 arms).
    Feetech,
}

/// The buses of a rig on the command line.
#[derive(clap::Args, Clone, Debug)]
pub struct RigPorts {
    /// Where the servos are.
    #[arg(long, value_enum, default_value = "dynamixel")]
    backend: RigBackend,
    /// Serial port of a bus, `BUS=PATH` (repeat per bus; a bare PATH for a robot with one bus).
    #[arg(long = "port")]
    ports: Vec<String>,
    /// Baud rate of the Dynamixel or Feetech buses.
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
}

/// The simulated, Dynamixel or Feetech rig of `ports`, torque off.
fn open_rig(robot: &Robot, model: &Model, ports: &RigPorts, flag: &str, angles: Angles) -> Result<Rig<AnyBus>> {
    let backend = match ports.backend {
        RigBackend::Sim => return Ok(open_sim(robot, model, &vec![0.0; model.nq])?),
        RigBackend::Dynamixel => aplomb_runtime::Backend::Dynamixel,
        RigBackend::Feetech => aplomb_runtime::Backend::Feetech,
    };
    let options = aplomb_runtime::BusOptions {
        ports: port_map(robot, &ports.ports, flag)?,
        baud: ports.baud,
        ..Default::default()
    };
    Ok(open_hardware(robot, model, backend, &options, angles)?)
}

/// Waits `wait` s, or for Enter on stdin when `wait` is `None`; returns the line typed.
fn wait_for(prompt: &str, wait: Option<f64>) -> Result<String> {
    match wait {
        Some(s) => {
            eprintln!("{prompt} (in {s} s)");
            std::thread::sleep(Duration::from_secs_f64(s.max(0.0)));
            Ok(String::new())
        }
        None => {
            eprintln!("{prompt} (press Enter)");
            let mut line = String::new();
            std::io::stdin().lock().read_line(&mut line)?;
            Ok(line.trim().to_string())
        }
    }
}

fn parse_reference(model: &Model, entries: &[String]) -> Result<Vec<f64>> {
    let mut q = vec![0.0; model.nq];
    for entry in entries {
        let Some((joint, value)) = entry.split_once('=') else {
            bail!("--reference {entry}: expected JOINT=RAD");
        };
        let j = model.joint(joint).with_context(|| format!("--reference {entry}: no joint `{joint}`"))?;
        q[j] = value.parse().with_context(|| format!("--reference {entry}: `{value}` is not a number"))?;
    }
    Ok(q)
}

/// Arguments of `aplomb calibrate`.
#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// The YAML robot file to calibrate (rewritten in place; a copy goes to ROBOT.yaml.bak).
    robot: PathBuf,
    #[command(flatten)]
    rig: RigPorts,
    /// The reference posture, `JOINT=RAD` per joint that is not at 0 in it (repeat).
    #[arg(long = "reference")]
    reference: Vec<String>,
    /// Read the reference posture after this many seconds instead of on Enter.
    #[arg(long, value_parser = crate::numbers::seconds_or_off)]
    wait: Option<f64>,
    /// Seconds for moving every joint through its range by hand (0: offsets only, limits kept).
    #[arg(long, default_value_t = 20.0, value_parser = crate::numbers::seconds_or_off)]
    range: f64,
    /// Margin inside the observed range, rad (the limits keep clear of where the hand stopped).
    #[arg(long, default_value_t = 0.05, value_parser = crate::numbers::small_angle)]
    margin: f64,
    /// A joint moved through less than this, rad, keeps its limits.
    #[arg(long, default_value_t = 0.2, value_parser = crate::numbers::small_angle)]
    min_travel: f64,
    /// Write the file without asking.
    #[arg(long)]
    yes: bool,
    /// Print the result, do not write the file.
    #[arg(long)]
    dry_run: bool,
    /// Take the zero offsets and limits from LeRobot's calibration file of this arm (JSON,
    /// Feetech servos) instead of moving the rig: no servo is opened. `--reference` then gives
    /// the joint angles of LeRobot's zero, the middle of each recorded range.
    #[arg(long, conflicts_with_all = ["wait", "range"])]
    from_lerobot: Option<PathBuf>,
}

/// Runs `aplomb calibrate`.
pub fn calibrate(args: CalibrateArgs) -> Result<()> {
    let robot = Robot::from_yaml_file(&args.robot)?;
    let model = robot.compile()?;
    let reference = parse_reference(&model, &args.reference)?;
    if let Some(file) = &args.from_lerobot {
        let calibration = crate::feetech::from_lerobot(&robot, &model, file, &reference, args.margin)?;
        return report_and_write(&args, &model, &calibration);
    }
    let plan = CalibrationPlan::new(&robot, &model, &reference)?;
    calibrate_rig(&args, &model, &plan, open_rig(&robot, &model, &args.rig, "--port", Angles::Servo)?)
}

/// `aplomb calibrate` on an open rig, torque off.
fn calibrate_rig<B: Bus>(args: &CalibrateArgs, model: &Model, plan: &CalibrationPlan, mut rig: Rig<B>) -> Result<()> {
    eprintln!("torque is OFF on every servo of {} and stays off: move the rig by hand", model.name);
    wait_for("hold the rig in its reference posture", args.wait)?;
    let servo = capture_reference(&mut rig, model.nq, 9, Duration::from_millis(10))?;
    let zero = plan.zero_offsets(&servo);
    let options = CalibrateOptions {
        range_duration: args.range,
        margin: args.margin,
        min_travel: args.min_travel,
        ..CalibrateOptions::default()
    };
    let range = if args.range > 0.0 {
        eprintln!("now move every joint through its whole range, for {} s", args.range);
        let mut last_print = 0.0;
        let range = capture_range(&mut rig, plan, &zero, args.range, options.range_rate, |capture, t| {
            if t - last_print >= 1.0 {
                last_print = t;
                let spans: Vec<String> = (0..model.nq)
                    .map(|j| format!("{} {:.2}", model.joint_name[j], capture.upper[j] - capture.lower[j]))
                    .collect();
                eprintln!("{:>4.0} s  travel (rad): {}", t, spans.join("  "));
            }
        })?;
        if range.missed > 0 {
            eprintln!(
                "{} of {} reads missed a servo's reply and were left out",
                range.missed,
                range.samples + range.missed
            );
        }
        Some(range)
    } else {
        None
    };
    let calibration = results(plan, &zero, range.as_ref(), &options);
    report_and_write(args, model, &calibration)
}

/// Prints a calibration and writes it into the robot file (unless a dry run, or not confirmed).
fn report_and_write(args: &CalibrateArgs, model: &Model, calibration: &[JointCalibration]) -> Result<()> {
    println!("{:<16} {:>12} {:>22} {:>22}", "joint", "zero (rad)", "observed (rad)", "limits (rad)");
    for (j, c) in calibration.iter().enumerate() {
        let observed = c.observed.map_or("-".to_string(), |[lo, hi]| format!("[{:.4}, {:.4}]", lo + 0.0, hi + 0.0));
        let limits = c.limits.map_or_else(
            || {
                let [lo, hi] = model.joint_limits[j];
                format!("kept [{lo:.4}, {hi:.4}]")
            },
            |[lo, hi]| format!("[{lo:.4}, {hi:.4}]"),
        );
        println!("{:<16} {:>12.6} {:>22} {:>22}", c.name, c.zero_offset, observed, limits);
    }
    if args.dry_run {
        println!("dry run: {} not written", args.robot.display());
        return Ok(());
    }
    if !args.yes {
        let answer = wait_for(&format!("write these into {}? [y/N]", args.robot.display()), None)?;
        if !answer.eq_ignore_ascii_case("y") {
            println!("not written");
            return Ok(());
        }
    }
    let written = write_calibration(&args.robot, calibration)?;
    println!(
        "wrote {} ({} lines changed; the previous file is {})",
        written.path.display(),
        written.lines_changed,
        written.backup.display()
    );
    Ok(())
}

/// Arguments of `aplomb record`.
#[derive(clap::Args)]
pub struct RecordArgs {
    /// The robot file of the rig.
    robot: PathBuf,
    /// The pose set to add the poses to (created when missing).
    #[arg(long)]
    poses: PathBuf,
    #[command(flatten)]
    rig: RigPorts,
    /// Names of the poses: PREFIX_0, PREFIX_1, … (interactively, a typed name replaces it).
    #[arg(long, default_value = "pose")]
    name: String,
    /// Capture a pose every this many seconds instead of on Enter.
    #[arg(long, value_parser = crate::numbers::seconds)]
    every: Option<f64>,
    /// Number of poses to capture (default with --every: 5; interactively: until `q`).
    #[arg(long)]
    count: Option<usize>,
    /// Also save the poses as a sequence of this name, timed as they were captured.
    #[arg(long)]
    sequence: Option<String>,
    /// Reads per pose (the median is kept), 1–1000.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u16).range(1..=1000))]
    samples: u16,
}

/// Runs `aplomb record`.
pub fn record(args: RecordArgs) -> Result<()> {
    let robot = load_robot(&args.robot)?;
    let model = robot.compile()?;
    record_rig(&args, &model, open_rig(&robot, &model, &args.rig, "--port", Angles::Joint)?)
}

/// `aplomb record` on an open rig, torque off.
fn record_rig<B: Bus>(args: &RecordArgs, model: &Model, mut rig: Rig<B>) -> Result<()> {
    eprintln!("torque is OFF on every servo of {} and stays off: move the rig by hand", model.name);
    let start = Instant::now();
    let mut captured: Vec<Captured> = Vec::new();
    let count = args.count.unwrap_or(if args.every.is_some() { 5 } else { usize::MAX });
    while captured.len() < count {
        let k = captured.len();
        let mut name = format!("{}_{k}", args.name);
        match args.every {
            Some(every) => {
                let due = Duration::from_secs_f64(every * (k + 1) as f64);
                if let Some(wait) = due.checked_sub(start.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            None => {
                let typed =
                    wait_for(&format!("pose the rig, then Enter to record `{name}` (or type a name; `q` ends)"), None)?;
                if typed == "q" {
                    break;
                }
                if !typed.is_empty() {
                    name = typed;
                }
            }
        }
        let c = capture(&mut rig, model, &name, start.elapsed().as_secs_f64(), args.samples.into())?;
        for (joint, read) in &c.clamped {
            eprintln!("  {joint}: {read:.4} rad is outside its limits; recorded on the limit");
        }
        println!("recorded {name} at {:.2} s", c.at);
        captured.push(c);
    }
    if captured.is_empty() {
        println!("no pose recorded");
        return Ok(());
    }
    let saved = save_to_pose_set(&args.poses, model, &captured, args.sequence.as_deref(), 1.0)?;
    println!(
        "{} poses saved to {} ({} poses, {} sequences in the file)",
        captured.len(),
        args.poses.display(),
        saved.poses.len(),
        saved.sequences.len()
    );
    Ok(())
}

/// Arguments of `aplomb follow`.
#[derive(clap::Args)]
pub struct FollowArgs {
    /// The leader's robot file (read with torque off).
    leader: PathBuf,
    /// The follower's robot file (driven by its controller).
    follower: PathBuf,
    /// Where the leader's servos are; `sim` moves the leader through built-in held postures.
    #[arg(long, value_enum, default_value = "dynamixel")]
    leader_backend: RigBackend,
    /// Serial port of a leader bus, `BUS=PATH` (repeat; a bare PATH for one bus).
    #[arg(long = "leader-port")]
    leader_ports: Vec<String>,
    /// Where the follower's servos are.
    #[arg(long, value_enum, default_value = "sim")]
    backend: RigBackend,
    /// Serial port of a follower bus, `BUS=PATH` (repeat; a bare PATH for one bus).
    #[arg(long = "port")]
    ports: Vec<String>,
    /// Baud rate of the Dynamixel or Feetech buses (leader and follower).
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// The leader's effector.
    #[arg(long, default_value = "tool")]
    leader_effector: String,
    /// The follower's effector.
    #[arg(long, default_value = "tool")]
    effector: String,
    /// Follower length per leader length (default: the ratio of the arms' chain lengths).
    #[arg(long, value_parser = crate::numbers::positive)]
    scale: Option<f64>,
    /// Loop rate, Hz (1–2000).
    #[arg(long, default_value_t = 200.0, value_parser = crate::numbers::rate)]
    rate: f64,
    /// Seconds to run (simulated follower: default 16; hardware: until Ctrl-C).
    #[arg(long, value_parser = crate::numbers::seconds)]
    duration: Option<f64>,
    /// Folder for summary.json (and the follower's telemetry on hardware).
    #[arg(long, default_value = "reports/follow")]
    report: PathBuf,
}

/// Held postures a simulated leader is moved through: the middle of its ranges, then three
/// postures a quarter of each half-range away from it, each reached in 0.5 s and held 3.5 s.
fn demo_hand(model: &Model) -> impl FnMut(f64, &mut Rig<AnyBus>) -> bool {
    let mid = ready_posture(model);
    let half: Vec<f64> =
        model.joint_limits.iter().map(|&[lo, hi]| if (hi - lo).is_finite() { 0.5 * (hi - lo) } else { 1.0 }).collect();
    let pattern = [[0.0; 3], [0.25, -0.2, 0.15], [-0.25, 0.1, -0.2], [0.1, 0.25, 0.1]];
    let holds: Vec<Vec<f64>> =
        pattern.iter().map(|p| (0..model.nq).map(|j| mid[j] + p[j % 3] * half[j]).collect()).collect();
    let mut q = vec![0.0; model.nq];
    move |t, rig| {
        let k = ((t / 4.0) as usize).min(holds.len() - 1);
        let s = ((t - 4.0 * k as f64) / 0.5).min(1.0);
        let from = &holds[k.saturating_sub(1)];
        for j in 0..q.len() {
            q[j] = from[j] + s * (holds[k][j] - from[j]);
        }
        rig.place(&q);
        s >= 1.0
    }
}

/// Runs `aplomb follow`.
pub fn follow(args: FollowArgs) -> Result<ExitCode> {
    let leader_robot = load_robot(&args.leader)?;
    let leader_model = leader_robot.compile()?;
    let follower_robot = load_robot(&args.follower)?;
    let follower_model = follower_robot.compile()?;
    let retarget = Retarget::new(
        (&leader_robot, &leader_model),
        &args.leader_effector,
        (&follower_robot, &follower_model),
        &args.effector,
        args.scale,
    )?;
    let leader_ports = RigPorts { backend: args.leader_backend, ports: args.leader_ports.clone(), baud: args.baud };
    let mut leader = open_rig(&leader_robot, &leader_model, &leader_ports, "--leader-port", Angles::Joint)?;
    let hand = (args.leader_backend == RigBackend::Sim).then(|| demo_hand(&leader_model));
    follow_from(&args, &leader_model, (&follower_robot, &follower_model), &mut leader, retarget, hand)
}

/// `aplomb follow` from an open leader: `hand` moves a simulated leader; without one the
/// loop of a simulated follower is paced by the wall clock (a real leader is never reported
/// as held).
fn follow_from<B: Bus>(
    args: &FollowArgs,
    leader_model: &Model,
    (follower_robot, follower_model): (&Robot, &Model),
    leader: &mut Rig<B>,
    mut retarget: Retarget,
    hand: Option<impl FnMut(f64, &mut Rig<B>) -> bool>,
) -> Result<ExitCode> {
    eprintln!(
        "leader {} torque OFF (move it by hand); follower {} on {:?}; scale {:.4} (arm lengths {:.4} m → {:.4} m)",
        leader_model.name, follower_model.name, args.backend, retarget.scale, retarget.lengths[0], retarget.lengths[1]
    );
    std::fs::create_dir_all(&args.report).with_context(|| format!("creating {}", args.report.display()))?;
    let summary = match args.backend {
        RigBackend::Sim => {
            let mut follower = SimFollower::new(follower_robot, &args.effector)?;
            let options = FollowOptions { rate: args.rate, duration: args.duration.unwrap_or(16.0) };
            match hand {
                Some(hand) => follow_sim(leader, &mut retarget, &mut follower, &options, hand)?,
                None => {
                    let start = Instant::now();
                    let period = 1.0 / args.rate;
                    let mut k = 0u64;
                    follow_sim(leader, &mut retarget, &mut follower, &options, |_, _| {
                        k += 1;
                        let due = Duration::from_secs_f64(k as f64 * period);
                        if let Some(wait) = due.checked_sub(start.elapsed()) {
                            std::thread::sleep(wait);
                        }
                        false
                    })?
                }
            }
        }
        RigBackend::Dynamixel | RigBackend::Feetech => {
            // the session writes the report folder and its summary itself
            return follow_hardware(args, follower_robot, follower_model, leader, retarget);
        }
    };
    std::fs::write(args.report.join("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
    print!("{}", summary.table());
    Ok(ExitCode::SUCCESS)
}

fn follow_hardware<B: Bus>(
    args: &FollowArgs,
    robot: &Robot,
    model: &Model,
    leader: &mut Rig<B>,
    retarget: Retarget,
) -> Result<ExitCode> {
    use aplomb_control::Controller;
    use aplomb_runtime::realtime::{stop_on_signals, LoopOptions, Stop};
    use aplomb_runtime::{run_to_folder, Backend, BusOptions, Buses, SessionOptions};

    let (spec, plans) = aplomb_runtime::assemble(robot, model, Default::default())?;
    let effector = spec
        .effectors
        .iter()
        .position(|e| e.name == args.effector)
        .with_context(|| format!("{}: no effector `{}`", model.name, args.effector))?;
    let options = LoopOptions { rate: args.rate, duration: args.duration, ..LoopOptions::default() };
    options.check().map_err(anyhow::Error::msg)?;
    let bus_options =
        BusOptions { ports: port_map(robot, &args.ports, "--port")?, baud: args.baud, ..Default::default() };
    let names = aplomb_runtime::names(model, &spec, &plans);
    let mut controller = Controller::new(model.clone(), spec.clone())?;
    controller.set_posture(&ready_posture(model));
    let stop = Stop::new();
    stop_on_signals(&stop)?;
    let backend = if args.backend == RigBackend::Feetech { Backend::Feetech } else { Backend::Dynamixel };
    let mut buses = Buses::open(robot, model, &spec, &plans, backend, &bus_options, args.rate)?;
    let ticks = (args.duration.unwrap_or(3600.0) * args.rate) as usize + 1;
    let mut hook = LeaderHook::new(leader, retarget, effector, ticks.min(1 << 22));
    eprintln!("following at {} Hz; Ctrl-C, SIGTERM or SIGHUP stops safely", args.rate);
    let session = SessionOptions::new(&args.report);
    let summary = run_to_folder(&mut controller, &mut buses, &names, None, &stop, &options, &session, &mut hook)?;
    if hook.failed_reads > 0 {
        let last = hook.last_fault.map(|f| hook.leader.describe(f).to_string()).unwrap_or_default();
        eprintln!("{} leader reads failed; the last: {last}", hook.failed_reads);
    }
    print!("{}", hook.follow_summary().table());
    crate::jobs::report_session(&summary, &buses.board_figures(), &args.report)
}
