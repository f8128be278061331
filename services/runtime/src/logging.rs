//! `tracing` to a per-process, rotated log file.

use std::path::Path;

use tracing_appender::non_blocking::WorkerGuard;
use tracing_appender::rolling::{RollingFileAppender, Rotation};
use tracing_subscriber::EnvFilter;

/// Suffix of every log file: `<dir>/<process>.<date>.log`.
pub const LOG_SUFFIX: &str = "log";

/// Keeps the log writer alive; logs written before it is dropped are flushed.
#[derive(Debug)]
#[must_use = "logging stops when the guard is dropped"]
pub struct LogGuard {
    _worker: Option<WorkerGuard>,
}

/// Sends `tracing` events (filter from `RUST_LOG`, default `info`) of process `name` to
/// `<dir>/<name>.<YYYY-MM-DD>.log`, rotated daily, keeping `max_files`; without a `dir`,
/// to stderr. A failure to open the directory falls back to stderr with a message.
pub fn init_logging(name: &str, dir: Option<&Path>, max_files: usize) -> LogGuard {
    let filter = || EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let appender = dir.map(|dir| {
        RollingFileAppender::builder()
            .rotation(Rotation::DAILY)
            .filename_prefix(name)
            .filename_suffix(LOG_SUFFIX)
            .max_log_files(max_files.max(1))
            .build(dir)
    });
    match appender {
        Some(Ok(appender)) => {
            let (writer, guard) = tracing_appender::non_blocking(appender);
            let _ = tracing_subscriber::fmt()
                .with_env_filter(filter())
                .with_writer(writer)
                .with_ansi(false)
                .try_init();
            LogGuard {
                _worker: Some(guard),
            }
        }
        other => {
            if let Some(Err(e)) = other {
                eprintln!("{name}: cannot log to files ({e}), logging to stderr");
            }
            let _ = tracing_subscriber::fmt()
                .with_env_filter(filter())
                .with_writer(std::io::stderr)
                .try_init();
            LogGuard { _worker: None }
        }
    }
}
