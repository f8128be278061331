//! The commands: `start`, `stop`, `status`, `reload`, `logs`, `config check`, and the
//! hidden `supervise` that runs the daemon.
//!
//! Exit codes ([`crate::exit`]): 2 an invalid configuration or argument, 3 no supervisor
//! running, 4 start-up failed, already running, a reload rejected.

use std::io::{IsTerminal, Read, Seek, SeekFrom, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use dapf_config::{Config, SupervisorSection};
use dapf_runtime::{cleanup_dead_nodes, iceoryx2_config, list_nodes};
use dapf_scenario::SCHEMAS;
use nix::sys::signal::{kill, killpg, Signal};
use nix::unistd::Pid;

use dapf_supervisor::daemon::{self, DaemonError, EXIT_ALREADY_RUNNING};
use dapf_supervisor::state::{self, Paths, Phase, RowState, Status};

use crate::exit::{fail, BAD_INPUT, FAILED, NO_INSTANCE};

/// The default configuration file.
const DEFAULT_CONFIG: &str = "config/default.toml";

/// Which instance a command talks to.
#[derive(Args, Debug, Clone)]
pub struct Instance {
    /// Configuration file; its `[supervisor] state_dir` identifies the instance. Default
    /// config/default.toml, or, where there is none, the instance running in the default
    /// state directory.
    #[arg(short = 'c', long = "config", value_name = "FILE")]
    config: Option<PathBuf>,
}

impl Instance {
    /// The file `-c` gives, else [`DEFAULT_CONFIG`].
    pub(crate) fn given(&self) -> PathBuf {
        self.config
            .clone()
            .unwrap_or_else(|| PathBuf::from(DEFAULT_CONFIG))
    }

    /// The configuration of the instance to talk to: the file `-c` gives, else
    /// [`DEFAULT_CONFIG`] when it exists here, else (run from another directory) the file
    /// of the supervisor running in the default state directory; none of them is
    /// [`NO_INSTANCE`].
    pub(crate) fn running(&self) -> Result<PathBuf> {
        let default = self.given();
        if self.config.is_some() || default.exists() {
            return Ok(default);
        }
        let paths = Paths::new(&default, &SupervisorSection::default())?;
        if paths.running_daemon()?.is_some() {
            if let Ok(status) = Status::read(&paths) {
                return Ok(status.supervisor.config);
            }
        }
        let here = std::env::current_dir().unwrap_or_default();
        Err(fail(
            NO_INSTANCE,
            format!(
                "no supervisor is running in the default state dir {}, and {} has no \
                 {DEFAULT_CONFIG}: pass -c FILE with the instance's configuration",
                paths.state_dir.display(),
                here.display()
            ),
        ))
    }
}

/// `dapf start`.
#[derive(Args, Debug)]
pub struct StartArgs {
    #[command(flatten)]
    instance: Instance,
    /// Run the supervisor in this process instead of detaching it.
    #[arg(long)]
    foreground: bool,
}

/// `dapf stop`.
#[derive(Args, Debug)]
pub struct StopArgs {
    #[command(flatten)]
    instance: Instance,
}

/// `dapf status`.
#[derive(Args, Debug)]
pub struct StatusArgs {
    #[command(flatten)]
    instance: Instance,
    /// One JSON object: {"supervisor":{..},"processes":[..]}.
    #[arg(long)]
    json: bool,
    /// Refresh every 500 ms until interrupted.
    #[arg(long)]
    watch: bool,
}

/// `dapf reload`.
#[derive(Args, Debug)]
pub struct ReloadArgs {
    #[command(flatten)]
    instance: Instance,
}

/// The reason of the "start-up failed" that the supervisor `pid` logged in the newest
/// supervisor log of `dir`.
fn logged_start_failure(dir: &Path, pid: u32) -> Option<String> {
    const MARK: &str = "start-up failed: ";
    let text = std::fs::read_to_string(newest_log(dir, "supervisor").ok()?).ok()?;
    let start = text.rfind(&format!("supervisor starting pid={pid} "))?;
    let line = text[start..].lines().find(|l| l.contains(MARK))?;
    Some(line[line.find(MARK)? + MARK.len()..].trim().to_owned())
}

/// `dapf logs`.
#[derive(Args, Debug)]
pub struct LogsArgs {
    #[command(flatten)]
    instance: Instance,
    /// Process whose log to show; `supervisor` by default.
    #[arg(default_value = "supervisor")]
    process: String,
    /// Keep printing what is appended.
    #[arg(short = 'f', long)]
    follow: bool,
}

/// `dapf config`.
#[derive(Args, Debug)]
pub struct ConfigArgs {
    #[command(subcommand)]
    command: ConfigCommand,
}

#[derive(Subcommand, Debug)]
enum ConfigCommand {
    /// Validates a configuration file and prints its processes in start order.
    Check(CheckArgs),
}

/// `dapf config check`.
#[derive(Args, Debug)]
struct CheckArgs {
    #[command(flatten)]
    instance: Instance,
    /// The file (the same as `-c FILE`).
    #[arg(conflicts_with = "config", value_name = "FILE")]
    file: Option<PathBuf>,
    /// One JSON object: {"file", "valid", "start_order"} or {"file", "valid", "error"}.
    #[arg(long)]
    json: bool,
}

/// `dapf supervise` (hidden): the daemon itself.
#[derive(Args, Debug)]
pub struct SuperviseArgs {
    #[command(flatten)]
    instance: Instance,
}

/// The validated configuration and its paths (for `start`).
pub(crate) fn load(config: &Path) -> Result<(Config, Paths)> {
    let parsed = Config::load(config, &SCHEMAS).map_err(|e| fail(BAD_INPUT, e.to_string()))?;
    let paths = Paths::new(config, &parsed.supervisor)?;
    Ok((parsed, paths))
}

/// The `[supervisor]` section and paths of a possibly broken file (for the commands that
/// talk to a running instance).
fn locate(instance: &Instance) -> Result<(SupervisorSection, Paths)> {
    let config = instance.running()?;
    let supervisor = state::locate(&config).map_err(|e| fail(BAD_INPUT, e.to_string()))?;
    let paths = Paths::new(&config, &supervisor)?;
    Ok((supervisor, paths))
}

pub(crate) fn no_supervisor(paths: &Paths) -> anyhow::Error {
    fail(
        NO_INSTANCE,
        format!(
            "no supervisor is running (state dir {})",
            paths.state_dir.display()
        ),
    )
}

/// `dapf start`.
pub fn start(args: StartArgs) -> Result<ExitCode> {
    let (config, paths) = load(&args.instance.given())?;
    paths.create_dirs()?;
    if let Some(pid) = paths.running_daemon()? {
        return Err(fail(
            FAILED,
            format!(
                "a supervisor is already running (pid {pid}, state dir {})",
                paths.state_dir.display()
            ),
        ));
    }
    let prefix = &config.supervisor.iceoryx2_prefix;
    let iox = iceoryx2_config(prefix)?;
    wait_for_orphans(&config, &paths, &iox);
    let cleaned = cleanup_dead_nodes(&iox);
    if cleaned > 0 {
        println!("removed the stale resources of {cleaned} dead iceoryx2 nodes");
    }
    let nodes = list_nodes(&iox).alive;
    if !nodes.is_empty() {
        let prefix = prefix.clone();
        return Err(fail(
            FAILED,
            DaemonError::PrefixInUse { prefix, nodes }.to_string(),
        ));
    }
    let _ = std::fs::remove_file(paths.status_file());
    if args.foreground {
        let code = daemon::run(&paths.config_file, &SCHEMAS)?;
        return Ok(ExitCode::from(u8::try_from(code).unwrap_or(1)));
    }
    let exe = std::env::current_exe().context("own executable")?;
    let out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(paths.log_dir.join("supervisor.out"))?;
    let mut command = Command::new(exe);
    command
        .arg("supervise")
        .arg("-c")
        .arg(&paths.config_file)
        .stdin(Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out);
    // SAFETY: setsid is async-signal-safe; it detaches the daemon from our session.
    unsafe {
        command.pre_exec(|| {
            nix::unistd::setsid().map_err(std::io::Error::from)?;
            Ok(())
        });
    }
    let mut child = command.spawn().context("cannot start the supervisor")?;
    let budget = Duration::from_millis(
        config.supervisor.start_timeout_ms * (config.processes.len() as u64 + 1),
    ) + Duration::from_secs(5);
    let begin = Instant::now();
    loop {
        if let Some(exit) = child.try_wait()? {
            if exit.code() == Some(EXIT_ALREADY_RUNNING) {
                return Err(fail(FAILED, "a supervisor is already running"));
            }
            // It may have failed and gone before its status could be read: its log says why.
            if let Some(reason) = logged_start_failure(&paths.log_dir, child.id()) {
                return Err(fail(FAILED, format!("start-up failed: {reason}")));
            }
            return Err(fail(
                FAILED,
                format!(
                    "start-up failed: supervisor exited ({exit}); see {}",
                    paths.log_dir.display()
                ),
            ));
        }
        if let Ok(status) = Status::read(&paths) {
            match status.supervisor.phase {
                Phase::Running => {
                    print_table(&status, &mut std::io::stdout())?;
                    return Ok(ExitCode::SUCCESS);
                }
                Phase::Failed => {
                    let reason = status.supervisor.error.unwrap_or_default();
                    let _ = child.wait();
                    return Err(fail(FAILED, format!("start-up failed: {reason}")));
                }
                Phase::Starting | Phase::Stopping => {}
            }
        }
        if begin.elapsed() > budget {
            let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
            return Err(fail(
                FAILED,
                format!("start-up timed out after {} s", budget.as_secs()),
            ));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// After a supervisor that did not exit cleanly (it left its pid file; it removes it when
/// it exits), waits, at most `stop_timeout_ms` and 1 s, until its processes (those its last
/// status names) and the prefix's iceoryx2 nodes are gone: they got their parent-death
/// signal when it died and may still be stopping. Never signals them (their pids may be
/// reused); what is left is refused as a prefix in use.
fn wait_for_orphans(config: &Config, paths: &Paths, iox: &iceoryx2::config::Config) {
    if !paths.pid_file().exists() {
        return;
    }
    let pids: Vec<i32> = Status::read(paths)
        .map(|s| s.processes.iter().filter_map(|p| p.pid).collect())
        .unwrap_or_default();
    let budget = Duration::from_millis(config.supervisor.stop_timeout_ms) + Duration::from_secs(1);
    let begin = Instant::now();
    loop {
        cleanup_dead_nodes(iox);
        let running: Vec<i32> = pids
            .iter()
            .copied()
            .filter(|&p| state::is_running(p))
            .collect();
        if running.is_empty() && list_nodes(iox).alive.is_empty() {
            break;
        }
        if begin.elapsed() > budget {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    if begin.elapsed() > Duration::from_millis(10) {
        println!(
            "the processes of the last supervisor, which did not exit cleanly, stopped after {} ms",
            begin.elapsed().as_millis()
        );
    }
}

/// `dapf supervise`.
pub fn supervise(args: SuperviseArgs) -> Result<ExitCode> {
    let code = daemon::run(&args.instance.given(), &SCHEMAS)?;
    Ok(ExitCode::from(u8::try_from(code).unwrap_or(1)))
}

/// `dapf stop`.
pub fn stop(args: StopArgs) -> Result<ExitCode> {
    let (supervisor, paths) = locate(&args.instance)?;
    let Some(pid) = paths.running_daemon()? else {
        return Err(no_supervisor(&paths));
    };
    let last = Status::read(&paths).ok();
    kill(Pid::from_raw(pid), Signal::SIGTERM).context("cannot signal the supervisor")?;
    let processes = last.as_ref().map_or(8, |s| s.processes.len()) as u64;
    let budget = Duration::from_millis(supervisor.stop_timeout_ms * (processes + 1))
        + Duration::from_secs(5);
    let begin = Instant::now();
    while paths.running_daemon()?.is_some() {
        if begin.elapsed() > budget {
            eprintln!(
                "dapf: the supervisor did not stop within {} s; killing it and its processes",
                budget.as_secs()
            );
            let _ = kill(Pid::from_raw(pid), Signal::SIGKILL);
            for row in last.iter().flat_map(|s| &s.processes) {
                if let Some(p) = row.pid {
                    let _ = killpg(Pid::from_raw(p), Signal::SIGKILL);
                }
            }
            std::thread::sleep(Duration::from_millis(200));
            let iox = iceoryx2_config(&supervisor.iceoryx2_prefix)?;
            cleanup_dead_nodes(&iox);
            return Ok(ExitCode::from(FAILED));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    println!("stopped");
    Ok(ExitCode::SUCCESS)
}

fn running_status(paths: &Paths) -> Result<Status> {
    if paths.running_daemon()?.is_none() {
        return Err(no_supervisor(paths));
    }
    Status::read(paths).map_err(|e| {
        let e = anyhow::Error::from(e);
        fail(FAILED, format!("supervisor status unavailable: {e:#}"))
    })
}

fn cell(value: Option<String>) -> String {
    value.unwrap_or_else(|| "-".into())
}

fn print_table(status: &Status, out: &mut impl Write) -> Result<()> {
    // loop Hz: main-loop cycles/s (a poll is a cycle); frames/s and frame misses only for
    // the processes that report frames (camera, segmentation, apf).
    writeln!(
        out,
        "{:<16} {:<10} {:>8} {:>10} {:>8} {:>9} {:>10} {:>9} {:>8} {:>12} {:>8} {:>10}  last error",
        "process",
        "state",
        "pid",
        "uptime s",
        "restarts",
        "loop Hz",
        "p99 us",
        "dl misses",
        "frames/s",
        "frame misses",
        "beat ms",
        "probe"
    )?;
    for p in &status.processes {
        writeln!(
            out,
            "{:<16} {:<10} {:>8} {:>10.1} {:>8} {:>9} {:>10} {:>9} {:>8} {:>12} {:>8} {:>10}  {}",
            p.name,
            if p.robot_held && p.state == RowState::Healthy {
                "held".to_owned()
            } else if p.cameras_partial && p.state == RowState::Healthy {
                "partial".to_owned()
            } else {
                serde_json::to_value(p.state)?
                    .as_str()
                    .unwrap_or("?")
                    .to_owned()
            },
            cell(p.pid.map(|v| v.to_string())),
            p.uptime_s,
            p.restarts,
            cell(p.rate_hz.map(|v| format!("{v:.1}"))),
            cell(p.p99_cycle_us.map(|v| format!("{v:.1}"))),
            cell(p.deadline_misses.map(|v| v.to_string())),
            cell(p.frame_rate_hz.map(|v| format!("{v:.1}"))),
            cell(p.frame_misses.map(|v| v.to_string())),
            cell(p.heartbeat_age_ms.map(|v| format!("{v:.0}"))),
            cell(p.probe.map(|v| format!("{v:.3}"))),
            p.last_error.as_deref().unwrap_or(""),
        )?;
    }
    Ok(())
}

/// `dapf status`.
pub fn status(args: StatusArgs) -> Result<ExitCode> {
    let mut out = std::io::stdout().lock();
    // With --json, no instance is a JSON answer too.
    let mut answer = |e: anyhow::Error| -> anyhow::Error {
        if args.json {
            let json =
                serde_json::json!({"supervisor": null, "processes": [], "error": e.to_string()});
            if let Err(write) = writeln!(out, "{json}") {
                return write.into();
            }
        }
        e
    };
    let (_, paths) = locate(&args.instance).map_err(&mut answer)?;
    let first = running_status(&paths).map_err(&mut answer)?;
    let mut out = std::io::stdout().lock();
    // The screen is cleared between refreshes on a terminal only.
    let clear = args.watch && !args.json && out.is_terminal();
    let mut next = Some(first);
    loop {
        let mut status = match next.take() {
            Some(status) => status,
            None => running_status(&paths)?,
        };
        // The file is up to 50 ms old: age the heartbeats by that much.
        let file_age_ms = dapf_runtime::monotonic_ns()
            .saturating_sub(status.supervisor.updated_mono_ns) as f64
            / 1e6;
        for p in &mut status.processes {
            if let Some(age) = &mut p.heartbeat_age_ms {
                *age += file_age_ms;
            }
        }
        if clear {
            write!(out, "\x1b[2J\x1b[H")?;
        } else if args.watch && !args.json {
            writeln!(out)?;
        }
        if args.json {
            writeln!(out, "{}", serde_json::to_string(&status)?)?;
        } else {
            print_table(&status, &mut out)?;
        }
        out.flush()?;
        if !args.watch {
            return Ok(ExitCode::SUCCESS);
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// `dapf reload`.
pub fn reload(args: ReloadArgs) -> Result<ExitCode> {
    let (supervisor, paths) = locate(&args.instance)?;
    let Some(pid) = paths.running_daemon()? else {
        return Err(no_supervisor(&paths));
    };
    let before = running_status(&paths)?;
    let file = before.supervisor.config.clone();
    if let Err(e) = Config::load(&file, &SCHEMAS) {
        // Which running processes the bad key would have reached.
        let section = e.key.split(['.', '[']).next().unwrap_or_default();
        let readers: Vec<String> = Config::load(&paths.running_config(), &[])
            .map(|running| {
                running
                    .processes
                    .iter()
                    .filter(|(_, p)| p.sections.iter().any(|s| s == section))
                    .map(|(name, _)| name.clone())
                    .collect()
            })
            .unwrap_or_default();
        let reach = if readers.is_empty() {
            String::new()
        } else {
            format!(" (read by {})", readers.join(", "))
        };
        return Err(fail(
            BAD_INPUT,
            format!("{e}{reach}\ndapf: reload rejected before anything was sent; the running configuration stays"),
        ));
    }
    kill(Pid::from_raw(pid), Signal::SIGHUP).context("cannot signal the supervisor")?;
    let budget = Duration::from_millis(supervisor.stop_timeout_ms + supervisor.start_timeout_ms)
        * (before.processes.len() as u32 + 1)
        + Duration::from_secs(5);
    let begin = Instant::now();
    while begin.elapsed() < budget {
        if let Ok(now) = Status::read(&paths) {
            if now.supervisor.reload_seq > before.supervisor.reload_seq {
                let message = now.supervisor.last_reload.unwrap_or_default();
                if message.starts_with("rejected") {
                    return Err(fail(FAILED, message));
                }
                println!("{message}");
                return Ok(ExitCode::SUCCESS);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Err(fail(FAILED, "the supervisor did not confirm the reload"))
}

/// `dapf config check`.
pub fn config(args: ConfigArgs) -> Result<ExitCode> {
    let ConfigCommand::Check(args) = args.command;
    let file = args.file.unwrap_or_else(|| args.instance.given());
    let checked = Config::load(&file, &SCHEMAS)
        .map_err(|e| e.to_string())
        .and_then(|config| config.start_order());
    if args.json {
        let json = match &checked {
            Ok(order) => serde_json::json!({"file": file, "valid": true, "start_order": order}),
            Err(e) => serde_json::json!({"file": file, "valid": false, "error": e}),
        };
        println!("{json}");
    }
    let order = checked.map_err(|e| fail(BAD_INPUT, e))?;
    if !args.json {
        println!(
            "{}: valid; processes in start order: {}",
            file.display(),
            order.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The newest log file of `process`: `<name>.<date>.log`.
fn newest_log(dir: &Path, process: &str) -> Result<PathBuf> {
    let prefix = format!("{process}.");
    let suffix = format!(".{}", dapf_runtime::LOG_SUFFIX);
    let mut logs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| {
            fail(
                NO_INSTANCE,
                format!(
                    "no logs: {}: {e} (has the instance ever run?)",
                    dir.display()
                ),
            )
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(&suffix))
        })
        .collect();
    logs.sort();
    logs.pop().ok_or_else(|| {
        fail(
            NO_INSTANCE,
            format!("no log of {process} in {}", dir.display()),
        )
    })
}

/// The processes of the instance (its running configuration, else its file) and the
/// supervisor: the names `dapf logs` takes.
fn process_names(paths: &Paths) -> Vec<String> {
    let config = Config::load(&paths.running_config(), &[])
        .or_else(|_| Config::load(&paths.config_file, &[]));
    std::iter::once("supervisor".to_owned())
        .chain(config.into_iter().flat_map(|c| c.processes.into_keys()))
        .collect()
}

/// `dapf logs`.
pub fn logs(args: LogsArgs) -> Result<ExitCode> {
    let (_, paths) = locate(&args.instance)?;
    let names = process_names(&paths);
    if !names.contains(&args.process) {
        return Err(fail(
            BAD_INPUT,
            format!(
                "no process {:?} in {} (allowed: {})",
                args.process,
                paths.config_file.display(),
                names.join(", ")
            ),
        ));
    }
    let mut out = std::io::stdout().lock();
    // What the process wrote to stdout and stderr (a start-up error before its log
    // opened), then its log.
    let output = paths.log_dir.join(format!("{}.out", args.process));
    let early = std::fs::read(&output).unwrap_or_default();
    let logged = newest_log(&paths.log_dir, &args.process);
    if !early.is_empty() {
        writeln!(out, "==> {} <==", output.display())?;
        out.write_all(&early)?;
        if logged.is_err() && !args.follow {
            return Ok(ExitCode::SUCCESS);
        }
    }
    let mut path = logged?;
    if !early.is_empty() {
        writeln!(out, "==> {} <==", path.display())?;
    }
    let mut file = std::fs::File::open(&path)?;
    let mut buffer = Vec::new();
    loop {
        buffer.clear();
        file.read_to_end(&mut buffer)?;
        out.write_all(&buffer)?;
        out.flush()?;
        if !args.follow {
            return Ok(ExitCode::SUCCESS);
        }
        std::thread::sleep(Duration::from_millis(200));
        // A rotation starts a new file: follow it from its start.
        let newest = newest_log(&paths.log_dir, &args.process)?;
        if newest != path {
            path = newest;
            file = std::fs::File::open(&path)?;
        } else {
            let position = file.stream_position()?;
            file.seek(SeekFrom::Start(position))?;
        }
    }
}
