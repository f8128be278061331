//! `dapf`: the command-line front of the dapf runtime.
//!
//! Exit codes: 0 success; 1 the command ran but some input had no answer (an unreachable
//! pose); 2 bad arguments or input. A closed output pipe ends the command quietly.

mod apf_eval;
mod kin;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// dapf: dual artificial potential field control for collaborative robots.
#[derive(Parser, Debug)]
#[command(name = "dapf", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Kinematics tools: fk, ik, jacobian, singularity, singularity-study.
    Kin(kin::KinArgs),
    /// APF controller tools: eval (one step per JSON scene).
    Apf(apf_eval::ApfArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Kin(args) => kin::run(args),
        Command::Apf(args) => apf_eval::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            eprintln!("dapf: {e:#}");
            ExitCode::from(2)
        }
    }
}
