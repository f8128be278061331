//! The exit codes of every `dapf` subcommand, one table for the whole CLI ([`TABLE`], which
//! `dapf --help` prints and the README repeats), and the error that carries one.

use std::process::ExitCode;

/// The command did what was asked.
pub const OK: u8 = 0;
/// The command ran and the answer is "no": a pose without IK solution, a check that fails
/// (`camera check` below `--min-overlap`, `ur check` not ready), a scenario run that failed.
pub const NO: u8 = 1;
/// Bad arguments or input: the message names the argument, file, line or key.
pub const BAD_INPUT: u8 = 2;
/// Nothing to talk to: no running instance (no supervisor, no frames, no joint states), no
/// background recording, an unreachable robot controller.
pub const NO_INSTANCE: u8 = 3;
/// The instance refused or failed the operation: already running, start-up failed or timed
/// out, a reload rejected by a process, a stop that timed out.
pub const FAILED: u8 = 4;

/// The table, as `dapf --help` prints it.
pub const TABLE: &str = "\
Exit codes (every subcommand):
  0  ok
  1  the answer is no: no IK solution, a check that fails, a failed scenario run
  2  bad arguments or input (the message names the argument, file:line:column or key)
  3  nothing to talk to: no running instance, no frames, robot controller not reachable
  4  the instance refused or failed: already running, start-up failed, reload rejected";

/// An error that carries its exit code; [`finish`] prints it and exits with that code.
#[derive(Debug)]
struct Exit(u8, String);

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.1)
    }
}

impl std::error::Error for Exit {}

/// An error with exit code `code` and `message`.
pub(crate) fn fail(code: u8, message: impl Into<String>) -> anyhow::Error {
    Exit(code, message.into()).into()
}

/// The exit code of a command's result: its own, the one a [`fail`] error carries,
/// [`OK`] for a closed output pipe (the reader went away), else [`BAD_INPUT`]. Prints the
/// error.
pub fn finish(result: anyhow::Result<ExitCode>) -> ExitCode {
    let e = match result {
        Ok(code) => return code,
        Err(e) => e,
    };
    if e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    }) {
        return ExitCode::from(OK);
    }
    match e.downcast_ref::<Exit>() {
        Some(Exit(code, message)) => {
            eprintln!("dapf: {message}");
            ExitCode::from(*code)
        }
        None => {
            eprintln!("dapf: {e:#}");
            ExitCode::from(BAD_INPUT)
        }
    }
}
