//! `dapf`: the command-line front of the dapf runtime.
//!
//! Exit codes: one table for every subcommand, [`exit::TABLE`] (`dapf --help` prints it).
//! A closed output pipe ends the command quietly.

mod apf_eval;
mod camera_check;
mod exit;
mod input;
mod kin;
mod pose;
mod record;
mod recording;
mod scenario;
mod supervise;
mod ur;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// dapf: dual artificial potential field control for collaborative robots.
#[derive(Parser, Debug)]
#[command(name = "dapf", version, about, long_about = None, after_help = exit::TABLE)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Kinematics tools: fk, ik, jacobian, singularity, singularity-study.
    Kin(kin::KinArgs),
    /// Starts the supervisor and every process of the configuration.
    Start(supervise::StartArgs),
    /// Stops every process (driver first) and the supervisor.
    Stop(supervise::StopArgs),
    /// One row per supervised process, from its heartbeat.
    Status(supervise::StatusArgs),
    /// Validates and applies the supervisor's configuration file.
    Reload(supervise::ReloadArgs),
    /// Prints (or follows) a process's log.
    Logs(supervise::LogsArgs),
    /// Configuration tools: check.
    Config(supervise::ConfigArgs),
    /// Runs the supervisor daemon (used by `dapf start`).
    #[command(hide = true)]
    Supervise(supervise::SuperviseArgs),
    /// APF controller tools: eval (one step per JSON scene).
    Apf(apf_eval::ApfArgs),
    /// Camera tools: record (a running camera's frames, for replay), check (each camera's
    /// configured pose against its live depth).
    Camera(record::CameraArgs),
    /// Records the running instance to MCAP (Foxglove): `record --out F --seconds N`,
    /// `record start|stop`, `record info FILE`.
    Record(recording::RecordArgs),
    /// Serves the running instance live to Foxglove (WebSocket) until Ctrl-C.
    View(recording::ViewArgs),
    /// Runs an experiment of the thesis's chapter 8 in the lockstep simulator.
    Scenario(scenario::ScenarioArgs),
    /// Universal Robots tools: sim (a simulated UR controller), check, script.
    Ur(ur::UrArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit::finish(match cli.command {
        Command::Kin(args) => kin::run(args),
        Command::Start(args) => supervise::start(args),
        Command::Stop(args) => supervise::stop(args),
        Command::Status(args) => supervise::status(args),
        Command::Reload(args) => supervise::reload(args),
        Command::Logs(args) => supervise::logs(args),
        Command::Config(args) => supervise::config(args),
        Command::Supervise(args) => supervise::supervise(args),
        Command::Apf(args) => apf_eval::run(args),
        Command::Camera(args) => record::run(args),
        Command::Record(args) => recording::run(args),
        Command::View(args) => recording::view(args),
        Command::Scenario(args) => scenario::run(args),
        Command::Ur(args) => ur::run(args),
    })
}
