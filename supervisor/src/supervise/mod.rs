//! The process supervisor: `dapf start|stop|status|reload|logs|config`, and the daemon
//! they control.
//!
//! The daemon (`dapf start`, or `dapf start --foreground`) keeps its state in the
//! configuration's `supervisor.state_dir`:
//!
//! | file | what |
//! |---|---|
//! | `supervisor.lock` | `flock`ed by the running daemon: at most one per state dir |
//! | `supervisor.pid` | the daemon's pid |
//! | `status.json` | the daemon's view of every process, rewritten every 50 ms |
//! | `running.toml` | the accepted configuration the processes are started with |
//!
//! The commands read `status.json` and signal the daemon: SIGTERM stops it, SIGHUP makes it
//! reload its configuration file.

pub mod cli;
mod daemon;
mod spawn;
mod state;
