//! `dapf record` and `dapf view`: the recorder of `dapf_processes::recorder` in the
//! foreground (or detached, `record start|stop`), against a running instance.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use dapf_config::Config;
use dapf_processes::recorder::{
    timestamped_file, Capture, CaptureTrust, Outputs, RecorderStats, RecorderThread, POLL_PERIOD_NS,
};
use dapf_recording::{FileInfo, RecorderConfig};
use dapf_runtime::{install_signal_handlers, shutdown_requested, Trust};
use dapf_supervisor::state::Paths;

use crate::exit::{fail, BAD_INPUT, FAILED, NO_INSTANCE};
use crate::supervise::{load, no_supervisor, Instance};

/// `dapf record …`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct RecordArgs {
    #[command(subcommand)]
    command: Option<RecordCommand>,
    #[command(flatten)]
    now: RecordNow,
}

#[derive(Subcommand, Debug)]
enum RecordCommand {
    /// Prints a recording's channels, message counts, rates and time span.
    Info(InfoArgs),
    /// Starts recording the running instance in the background (`dapf record stop` ends
    /// it).
    Start(StartArgs),
    /// Stops the background recording and prints what it wrote.
    Stop(StopArgs),
}

/// `dapf record [--out FILE] [--seconds N]`: records the running instance in the
/// foreground until N seconds have passed or Ctrl-C.
#[derive(Args, Debug)]
struct RecordNow {
    #[command(flatten)]
    instance: Instance,
    /// The MCAP file to write (default: `recorder.dir/dapf-<UTC time>.mcap`, relative to
    /// the configuration file).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Stop after this many seconds, > 0 (default: at Ctrl-C or SIGTERM).
    #[arg(long, allow_negative_numbers = true)]
    seconds: Option<f64>,
    /// Also serve the live Foxglove view (`recorder.view_host`, `recorder.view_port`).
    #[arg(long)]
    view: bool,
}

#[derive(Args, Debug)]
struct InfoArgs {
    /// The MCAP file.
    file: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args, Debug)]
struct StartArgs {
    #[command(flatten)]
    instance: Instance,
    /// The MCAP file to write (default: `recorder.dir/dapf-<UTC time>.mcap`).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct StopArgs {
    #[command(flatten)]
    instance: Instance,
}

/// `dapf view`: serves the running instance to Foxglove until Ctrl-C.
#[derive(Args, Debug)]
pub struct ViewArgs {
    #[command(flatten)]
    instance: Instance,
    /// Port to listen on (default `recorder.view_port`, 8765).
    #[arg(long)]
    port: Option<u16>,
    /// Address to listen on (default `recorder.view_host`, 127.0.0.1).
    #[arg(long)]
    host: Option<String>,
}

/// Runs `dapf record`.
pub fn run(args: RecordArgs) -> Result<ExitCode> {
    match args.command {
        Some(RecordCommand::Info(a)) => info(&a),
        Some(RecordCommand::Start(a)) => start(&a),
        Some(RecordCommand::Stop(a)) => stop(&a),
        None => {
            let now = args.now;
            if let Some(s) = now.seconds {
                if !(s.is_finite() && s > 0.0) {
                    return Err(fail(BAD_INPUT, format!("--seconds = {s}: must be > 0")));
                }
            }
            let (config, paths, recorder) = instance(&now.instance.running()?)?;
            let file = now.out.clone().unwrap_or_else(|| {
                timestamped_file(&Config::resolve(&paths.config_file, &recorder.dir))
            });
            check_writable(&file)?;
            let view = now
                .view
                .then(|| (recorder.view_host.clone(), recorder.view_port));
            record(
                &config,
                &paths.config_file,
                &recorder,
                &Outputs {
                    file: Some(file),
                    view,
                },
                now.seconds.map(Duration::from_secs_f64),
            )
        }
    }
}

/// Runs `dapf view`.
pub fn view(args: ViewArgs) -> Result<ExitCode> {
    let (config, paths, recorder) = instance(&args.instance.running()?)?;
    let host = args.host.unwrap_or_else(|| recorder.view_host.clone());
    let port = args.port.unwrap_or(recorder.view_port);
    record(
        &config,
        &paths.config_file,
        &recorder,
        &Outputs {
            file: None,
            view: Some((host, port)),
        },
        None,
    )
}

/// The running instance's configuration, paths and `[recorder]`.
fn instance(config: &Path) -> Result<(Config, Paths, RecorderConfig)> {
    let (config, paths) = load(config)?;
    if paths.running_daemon()?.is_none() {
        return Err(no_supervisor(&paths));
    }
    let recorder: RecorderConfig = dapf_config::schema::typed(&config.sections, "recorder")
        .map_err(|e| fail(BAD_INPUT, format!("{}: {e}", paths.config_file.display())))?;
    Ok((config, paths, recorder))
}

/// Fails (exit 2) before anything runs when `file`'s directory cannot take a file.
fn check_writable(file: &Path) -> Result<()> {
    let dir = file
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    check_writable_dir(dir)
}

/// Fails (exit 2) when the directory `dir` cannot be created or cannot take a file.
pub(crate) fn check_writable_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .and_then(|()| tempfile_in(dir))
        .map_err(|e| {
            fail(
                BAD_INPUT,
                format!("{}: cannot write there: {e}", dir.display()),
            )
        })
}

fn tempfile_in(dir: &Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".dapf-record-{}", std::process::id()));
    std::fs::write(&probe, b"")?;
    std::fs::remove_file(probe)
}

fn record(
    config: &Config,
    config_file: &Path,
    recorder: &RecorderConfig,
    outputs: &Outputs,
    seconds: Option<Duration>,
) -> Result<ExitCode> {
    let robot: dapf_pipeline::RobotSection = dapf_config::schema::typed(&config.sections, "robot")
        .map_err(|e| fail(BAD_INPUT, e.to_string()))?;
    let file = Some(config_file);
    let model = dapf_pipeline::load_model(&robot, file)?;
    let body = dapf_pipeline::load_body(&robot, &model, file)?;
    install_signal_handlers().context("signal handlers")?;
    // The capture is this thread; below the stages, as in the recorder process.
    dapf_processes::recorder::set_thread_nice(recorder.nice);
    let node = crate::record::tool_node(config)?;
    let stats = Arc::new(RecorderStats::default());
    let (thread, tx) = RecorderThread::start(model, body, recorder, outputs, stats.clone())
        .map_err(|e| fail(BAD_INPUT, e.to_string()))?;
    let processes: Vec<String> = config.processes.keys().cloned().collect();
    let trust = CaptureTrust {
        stages: Trust::Any,
        config: Trust::Any,
    };
    let mut capture = Capture::new(&node, &processes, recorder, trust, tx, stats.clone())
        .map_err(|e| fail(BAD_INPUT, e.to_string()))?;
    let mut out = std::io::stdout();
    if let Some(view) = thread.view() {
        writeln!(out, "live view: {}", view.url())?;
        writeln!(
            out,
            "open in Foxglove: Open connection → Foxglove WebSocket → {}",
            view.url()
        )?;
        writeln!(out, "or: {}", view.app_url())?;
    }
    if let Some(path) = thread.path() {
        writeln!(out, "recording to {}", path.display())?;
    }
    out.flush()?;
    let started = Instant::now();
    let period = Duration::from_nanos(POLL_PERIOD_NS);
    let mut next = Instant::now();
    while !shutdown_requested() && seconds.is_none_or(|s| started.elapsed() < s) {
        capture.poll();
        next += period;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    capture.poll();
    capture.close();
    let path = thread.path().map(Path::to_owned);
    thread.finish().map_err(|e| fail(FAILED, e.to_string()))?;
    let get = RecorderStats::get;
    writeln!(
        out,
        "{} messages written in {:.1} s ({:.1} MB of samples); dropped: {} frames, {} messages; joint states missed: {}",
        get(&stats.written),
        started.elapsed().as_secs_f64(),
        get(&stats.bytes) as f64 / 1e6,
        get(&stats.frames_dropped),
        get(&stats.messages_dropped),
        get(&stats.joint_state_gaps)
    )?;
    if let Some(path) = path {
        write!(out, "{}", FileInfo::read(&path)?)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn info(args: &InfoArgs) -> Result<ExitCode> {
    let info = FileInfo::read(&args.file).map_err(|e| fail(BAD_INPUT, e.to_string()))?;
    if args.json {
        let channels: Vec<_> = info
            .channels
            .iter()
            .map(|c| {
                serde_json::json!({
                    "topic": c.topic, "schema": c.schema, "encoding": c.encoding,
                    "messages": c.messages, "rate_hz": c.rate_hz,
                    "first_ns": c.first_ns, "last_ns": c.last_ns,
                })
            })
            .collect();
        let json = serde_json::json!({
            "file": info.path, "bytes": info.bytes, "profile": info.profile,
            "messages": info.messages, "start_ns": info.start_ns, "end_ns": info.end_ns,
            "span_s": info.span_s(), "indexed": info.indexed, "channels": channels,
        });
        writeln!(
            std::io::stdout(),
            "{}",
            serde_json::to_string_pretty(&json)?
        )?;
    } else {
        write!(std::io::stdout(), "{info}")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The background recorder's pid file: its pid and its file, one per line.
fn pid_file(paths: &Paths) -> PathBuf {
    paths.state_dir.join("record.pid")
}

fn read_pid_file(path: &Path) -> Option<(i32, PathBuf)> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut lines = text.lines();
    let pid = lines.next()?.trim().parse().ok()?;
    let file = PathBuf::from(lines.next()?);
    alive(pid).then_some((pid, file))
}

fn alive(pid: i32) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None).is_ok()
}

fn start(args: &StartArgs) -> Result<ExitCode> {
    let (_, paths, recorder) = instance(&args.instance.running()?)?;
    let pid_path = pid_file(&paths);
    if let Some((pid, file)) = read_pid_file(&pid_path) {
        return Err(fail(
            FAILED,
            format!(
                "already recording to {} (pid {pid}); `dapf record stop` first",
                file.display()
            ),
        ));
    }
    let file = args
        .out
        .clone()
        .map(|f| std::path::absolute(&f).unwrap_or(f))
        .unwrap_or_else(|| timestamped_file(&Config::resolve(&paths.config_file, &recorder.dir)));
    check_writable(&file)?;
    std::fs::create_dir_all(&paths.log_dir)?;
    let log = paths.log_dir.join("record.out");
    let out = std::fs::File::create(&log).with_context(|| log.display().to_string())?;
    let mut command = std::process::Command::new(std::env::current_exe()?);
    command
        .arg("record")
        .arg("-c")
        .arg(&paths.config_file)
        .arg("--out")
        .arg(&file)
        .stdin(std::process::Stdio::null())
        .stdout(out.try_clone()?)
        .stderr(out);
    // Its own session: a terminal's Ctrl-C does not reach it.
    std::os::unix::process::CommandExt::process_group(&mut command, 0);
    let child = command.spawn().context("starting the recorder")?;
    std::fs::write(&pid_path, format!("{}\n{}\n", child.id(), file.display()))
        .with_context(|| pid_path.display().to_string())?;
    writeln!(
        std::io::stdout(),
        "recording to {} (pid {}; `dapf record stop` ends it)",
        file.display(),
        child.id()
    )?;
    Ok(ExitCode::SUCCESS)
}

fn stop(args: &StopArgs) -> Result<ExitCode> {
    let (_, paths) = load(&args.instance.running()?)?;
    let pid_path = pid_file(&paths);
    let Some((pid, file)) = read_pid_file(&pid_path) else {
        let _ = std::fs::remove_file(&pid_path);
        return Err(fail(NO_INSTANCE, "no background recording is running"));
    };
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(pid),
        nix::sys::signal::Signal::SIGTERM,
    )
    .with_context(|| format!("stopping recorder pid {pid}"))?;
    let deadline = Instant::now() + Duration::from_secs(30);
    while alive(pid) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = std::fs::remove_file(&pid_path);
    if alive(pid) {
        return Err(fail(
            FAILED,
            format!("recorder pid {pid} did not stop within 30 s"),
        ));
    }
    write!(std::io::stdout(), "{}", FileInfo::read(&file)?)?;
    Ok(ExitCode::SUCCESS)
}
