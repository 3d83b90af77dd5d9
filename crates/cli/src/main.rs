//! `aplomb`: the command-line tool of the aplomb robot controller.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod check;
mod correct;
mod export;
mod feetech;
mod ik;
mod jobs;
mod kinematics;
mod numbers;
mod ports;
mod pose;
mod rig;
mod scan;

/// Reach, pose and move servo robots while keeping their balance.
#[derive(Parser)]
#[command(name = "aplomb", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The OP3-class humanoid on the simulated backend shifts onto one foot and reaches front-left while balanced.
    Demo(jobs::DemoArgs),
    /// Run a robot with a scenario (progress, summary, report folder).
    Run(jobs::RunArgs),
    /// Run every scenario of a folder on the simulated backend or in MuJoCo (JSON + JUnit reports; shards; merge).
    Regress(jobs::RegressArgs),
    /// Validate robot files and print their tree, dof, mass, buses and null-space dimensions.
    Check(check::Args),
    /// Forward kinematics, Jacobians and centre of mass of a robot at given configurations, as JSON.
    Kinematics(kinematics::Args),
    /// Solve a task set with the cascaded IK solver and print the result as JSON.
    Ik(ik::Args),
    /// List serial ports and ping every servo id on them.
    Scan(scan::Args),
    /// Write a robot file as MJCF for MuJoCo (free-floating base, floor, position actuators).
    Export(export::Args),
    /// Serve teleoperated posing on the control loop (JSON lines over WebSocket or TCP), or connect to a server.
    Pose(pose::Args),
    /// Calibrate a rig held by hand: zero offsets in a reference posture, then joint ranges.
    Calibrate(rig::CalibrateArgs),
    /// Record poses while the rig is moved by hand, into a pose set.
    Record(rig::RecordArgs),
    /// Drive a follower rig from a leader rig's effector poses (leader–follower retargeting).
    Follow(rig::FollowArgs),
    /// Correct a joint motion under Cartesian half-space constraints (coach–trainee).
    Correct(correct::Args),
}

fn main() -> ExitCode {
    let ok = |r: anyhow::Result<()>| r.map(|()| ExitCode::SUCCESS);
    let result = match Cli::parse().command {
        Command::Check(args) => ok(check::run(args)),
        Command::Demo(args) => ok(jobs::demo(args)),
        Command::Run(args) => jobs::run(args),
        Command::Regress(args) => ok(jobs::regress(args)),
        Command::Kinematics(args) => ok(kinematics::run(args)),
        Command::Ik(args) => ok(ik::run(args)),
        Command::Scan(args) => ok(scan::run(args)),
        Command::Export(args) => ok(export::run(args)),
        Command::Pose(args) => pose::run(args),
        Command::Calibrate(args) => ok(rig::calibrate(args)),
        Command::Record(args) => ok(rig::record(args)),
        Command::Follow(args) => rig::follow(args),
        Command::Correct(args) => ok(correct::run(args)),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("Error: {e:?}");
            ExitCode::FAILURE
        }
    }
}
