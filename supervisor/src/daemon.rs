//! The supervisor daemon: the I/O around [`Policy`]. It spawns and signals the processes,
//! reaps their exits, reads their heartbeats, applies configuration reloads and writes the
//! status file; what to do when is the policy's.

use std::collections::{BTreeMap, VecDeque};
use std::fmt;
use std::fs;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use dapf_config::{Config, ConfigError, ReloadPlan, SectionSchema};
use dapf_ipc_types::services::{self, create_publisher, PortCreateError, ServiceOpenError};
use dapf_ipc_types::{warnings, Health, LiveConfig, SampleHeader, ValidationError};
use dapf_runtime::{
    cleanup_dead_nodes, iceoryx2_config, install_signal_handlers, list_nodes, monotonic_ns,
    remove_instance_segment, shutdown_requested, take_hangup, IoxConfigError, LatestReader,
    ReaderCreateError, Trust, HEARTBEAT_PERIOD_NS,
};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use nix::errno::Errno;
use nix::sys::signal::{killpg, Signal};
use nix::sys::wait::{waitpid, WaitPidFlag, WaitStatus};
use nix::unistd::Pid;

use crate::policy::{Action, Event, Exit, KillReason, Policy, PolicyError, Reload, Time};
use crate::spawn::{resolve_binary, spawn, SpawnError, SpawnSpec};
use crate::state::{write_atomic, Paths, Phase, ProcessRow, StateError, Status, SupervisorRow};

/// Main-loop period: bounds the time to notice an exit (waitpid) or a heartbeat.
const POLL: Duration = Duration::from_millis(2);
/// Status file refresh period.
const STATUS_PERIOD: Duration = Duration::from_millis(50);
/// How long a reload waits, once its process changes are done, for every running process
/// to acknowledge its live configuration (10 heartbeats).
const ACK_TIMEOUT: Duration = Duration::from_secs(1);
/// Quiet time after a file event before reloading (editors write in several steps).
const WATCH_DEBOUNCE: Duration = Duration::from_millis(100);

/// Exit code of a daemon that found another daemon holding the lock.
pub const EXIT_ALREADY_RUNNING: i32 = 3;

/// A failure of the daemon's start-up, of a reload, or of a spawn; each names the file,
/// process or service involved (the wrapped errors name theirs).
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// The configuration file is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The state directory, its lock, or one of its files.
    #[error(transparent)]
    State(#[from] StateError),
    /// The configuration's processes make no policy (no start order), or a reload's
    /// process set is inconsistent.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// A process's binary could not be found or spawned.
    #[error(transparent)]
    Spawn(#[from] SpawnError),
    /// `supervisor.iceoryx2_prefix` is invalid.
    #[error(transparent)]
    Iceoryx2Config(#[from] IoxConfigError),
    /// Another instance (or a tool) runs on this instance's iceoryx2 services.
    #[error(
        "supervisor.iceoryx2_prefix = \"{prefix}\" is in use by live iceoryx2 nodes [{}] \
         (another dapf instance or a tool): give this instance its own prefix",
        nodes.join(", ")
    )]
    PrefixInUse {
        /// The prefix.
        prefix: String,
        /// The names of its live nodes.
        nodes: Vec<String>,
    },
    /// A process's heartbeat reader could not be created.
    #[error(transparent)]
    HeartbeatReader(#[from] ReaderCreateError),
    /// The live-configuration service could not be opened.
    #[error(transparent)]
    Service(#[from] ServiceOpenError),
    /// The live-configuration publisher could not be created.
    #[error(transparent)]
    Publisher(#[from] PortCreateError),
    /// The configuration's live keys make no valid live-configuration sample.
    #[error(transparent)]
    LiveConfig(#[from] ValidationError),
    /// The pid file could not be written.
    #[error("{}: cannot write", path.display())]
    WritePid {
        /// The pid file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The configuration file could not be read.
    #[error("{}: cannot read", path.display())]
    ReadConfig {
        /// The configuration file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The SIGTERM/SIGINT/SIGHUP handlers could not be installed.
    #[error("signal handlers")]
    SignalHandlers {
        /// The reason.
        source: Errno,
    },
    /// The daemon's iceoryx2 node name is invalid.
    #[error("{name}: not an iceoryx2 node name: {reason}")]
    NodeName {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The daemon's iceoryx2 node could not be created.
    #[error("iceoryx2 node: {reason}")]
    Node {
        /// iceoryx2's reason.
        reason: String,
    },
    /// A sample could not be sent on a service.
    #[error("{service}: {reason}")]
    Send {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The configuration file has no parent directory to watch.
    #[error("{}: no directory", path.display())]
    NoDirectory {
        /// The configuration file.
        path: PathBuf,
    },
    /// No file watcher could be created.
    #[error("cannot create a file watcher")]
    Watcher {
        /// The reason.
        source: notify::Error,
    },
    /// The configuration file's directory could not be watched.
    #[error("{}: cannot watch", path.display())]
    Watch {
        /// The directory.
        path: PathBuf,
        /// The reason.
        source: notify::Error,
    },
    /// The policy asked to spawn a process it does not know.
    #[error("{name}: not a process")]
    NotAProcess {
        /// The process.
        name: String,
    },
    /// The policy asked to spawn a process that has no heartbeat reader.
    #[error("{name}: no heartbeat port")]
    NoHeartbeatPort {
        /// The process.
        name: String,
    },
}

/// An error and its sources, `: `-separated (what the daemon logs and reports).
struct Chain<'a>(&'a dyn std::error::Error);

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(e) = source {
            write!(f, ": {e}")?;
            source = e.source();
        }
        Ok(())
    }
}

/// What the daemon keeps of a process beside the policy's view: its pid and heartbeats.
struct Port {
    pid: Option<Pid>,
    reader: LatestReader<Health>,
    /// Its last heartbeat (of its current pid).
    health: Option<Health>,
    /// Its output file (stdout and stderr), and that file's length when the current pid
    /// was spawned: what it wrote lies beyond.
    output: Option<(PathBuf, u64)>,
}

/// Longest last output line quoted in a failure's reason, bytes.
const LAST_LINE_MAX: usize = 400;

impl Port {
    fn new(node: &Node<ipc::Service>, name: &str) -> Result<Self, DaemonError> {
        Ok(Self {
            pid: None,
            // Heartbeats count only from the supervisor's own children.
            reader: LatestReader::new(node, &services::health_service(name), Trust::Children)?,
            health: None,
            output: None,
        })
    }

    /// The last non-empty line the current process wrote to its output file.
    fn last_line(&self) -> Option<String> {
        let (path, offset) = self.output.as_ref()?;
        let mut file = fs::File::open(path).ok()?;
        file.seek(SeekFrom::Start(*offset)).ok()?;
        let mut text = String::new();
        file.read_to_string(&mut text).ok()?;
        let line = text.lines().rev().map(str::trim).find(|l| !l.is_empty())?;
        let mut end = line.len().min(LAST_LINE_MAX);
        while !line.is_char_boundary(end) {
            end -= 1;
        }
        Some(line[..end].to_owned())
    }
}

/// An accepted reload the policy is carrying out.
struct PendingReload {
    /// The message once it is done.
    applied: String,
    /// The processes it removes; their ports go when it is done.
    removed: Vec<String>,
    /// Its first spawn that failed.
    error: Option<String>,
    /// The live configuration generation it published: each running process acknowledges
    /// it in its heartbeat (`config_generation`) or reports that it rejected it.
    generation: u64,
    /// For a reload of live keys only, the configuration (and its text) it replaced: what
    /// is restored, everywhere, when a process rejects the new values.
    previous: Option<(Config, String)>,
    /// When the process changes are done: until when the acknowledgements may take.
    acks_due: Option<Instant>,
}

struct Daemon {
    paths: Paths,
    config: Config,
    /// What every configuration is checked with, at start and on each reload.
    schemas: &'static [SectionSchema],
    iox: IoxConfig,
    policy: Policy,
    ports: BTreeMap<String, Port>,
    live: Publisher<ipc::Service, LiveConfig, ()>,
    live_seq: u64,
    generation: u64,
    reload_seq: u64,
    last_reload: Option<String>,
    pending_reload: Option<PendingReload>,
    // Dropped last: every port above belongs to it.
    node: Node<ipc::Service>,
}

type IoxConfig = iceoryx2::config::Config;

/// The policy's clock: `CLOCK_MONOTONIC`, the clock of the heartbeats' and the status
/// file's stamps.
fn now() -> Time {
    Duration::from_nanos(monotonic_ns())
}

fn nanos(t: Time) -> u64 {
    u64::try_from(t.as_nanos()).unwrap_or(u64::MAX)
}

/// Runs the daemon for `config_file` until SIGTERM/SIGINT (or a failed start-up). Returns
/// the process exit code.
pub fn run(config_file: &Path, schemas: &'static [SectionSchema]) -> Result<i32, DaemonError> {
    let config = Config::load(config_file, schemas)?;
    let paths = Paths::new(config_file, &config.supervisor)?;
    paths.create_dirs()?;
    let Some(_lock) = paths.lock()? else {
        eprintln!(
            "dapf: a supervisor is already running for {}",
            paths.state_dir.display()
        );
        return Ok(EXIT_ALREADY_RUNNING);
    };
    // The pid right after the lock: until it is written, `dapf status` waits for it.
    let pid_file = PidFile::write(paths.pid_file())?;
    // One system per set of services: a second one would command the same robot.
    let prefix = &config.supervisor.iceoryx2_prefix;
    let iox = iceoryx2_config(prefix)?;
    cleanup_dead_nodes(&iox);
    let nodes = list_nodes(&iox).alive;
    if !nodes.is_empty() {
        return Err(DaemonError::PrefixInUse {
            prefix: prefix.clone(),
            nodes,
        });
    }
    let _log = dapf_runtime::init_logging(
        "supervisor",
        Some(&paths.log_dir),
        config.supervisor.log_max_files,
    );
    install_signal_handlers().map_err(|source| DaemonError::SignalHandlers { source })?;
    tracing::info!(pid = std::process::id(), config = %paths.config_file.display(), "supervisor starting");

    let iox = iceoryx2_config(&config.supervisor.iceoryx2_prefix)?;
    let result = Daemon::new(paths.clone(), config, schemas).and_then(|mut daemon| daemon.run());
    // The daemon and its node are gone: remove what iceoryx2 keeps of the instance.
    cleanup_dead_nodes(&iox);
    remove_instance_segment(&iox);
    let code = match result {
        Ok(code) => code,
        Err(e) => {
            tracing::error!("supervisor failed: {}", Chain(&e));
            eprintln!("dapf: supervisor failed: {}", Chain(&e));
            1
        }
    };
    drop(pid_file);
    tracing::info!("supervisor exits with {code}");
    Ok(code)
}

/// The pid file of the daemon that holds the lock; removed when dropped (before the lock
/// is released), so one that is left names a supervisor that did not exit cleanly.
struct PidFile(PathBuf);

impl PidFile {
    fn write(path: PathBuf) -> Result<Self, DaemonError> {
        match fs::write(&path, format!("{}\n", std::process::id())) {
            Ok(()) => Ok(Self(path)),
            Err(source) => Err(DaemonError::WritePid { path, source }),
        }
    }
}

impl Drop for PidFile {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.0);
    }
}

impl Daemon {
    fn new(
        paths: Paths,
        config: Config,
        schemas: &'static [SectionSchema],
    ) -> Result<Self, DaemonError> {
        let iox = iceoryx2_config(&config.supervisor.iceoryx2_prefix)?;
        let cleaned = cleanup_dead_nodes(&iox);
        if cleaned > 0 {
            tracing::info!("removed the stale resources of {cleaned} dead iceoryx2 nodes");
        }
        const NODE_NAME: &str = "supervisor";
        let name = NodeName::new(NODE_NAME).map_err(|e| DaemonError::NodeName {
            name: NODE_NAME.into(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&iox)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| DaemonError::Node {
                reason: format!("{e:?}"),
            })?;
        let live_service = services::open_live_config_service(&node, services::CONFIG_LIVE)?;
        let live = create_publisher(&live_service)?;
        let policy = Policy::for_config(&config, Duration::from_nanos(HEARTBEAT_PERIOD_NS))?;
        let text = read_config(&paths.config_file)?;
        write_atomic(&paths.running_config(), &text)?;
        let mut ports = BTreeMap::new();
        for name in policy.start_order() {
            ports.insert(name.clone(), Port::new(&node, name)?);
        }
        let mut daemon = Self {
            paths,
            schemas,
            iox,
            policy,
            ports,
            live,
            live_seq: 0,
            generation: 1,
            reload_seq: 0,
            last_reload: None,
            pending_reload: None,
            node,
            config,
        };
        daemon.publish_live()?;
        Ok(daemon)
    }

    fn publish_live(&mut self) -> Result<(), DaemonError> {
        self.live_seq += 1;
        let sample = LiveConfig::new(
            SampleHeader::origin(self.live_seq, monotonic_ns()),
            self.generation,
            &self.config.live_toml(),
        )?;
        self.live.send_copy(sample).map_err(|e| DaemonError::Send {
            service: services::CONFIG_LIVE.into(),
            reason: format!("{e:?}"),
        })?;
        Ok(())
    }

    fn run(&mut self) -> Result<i32, DaemonError> {
        let (watch_tx, watch_rx) = mpsc::channel();
        let _watcher = if self.config.supervisor.watch {
            Some(watch_config(&self.paths.config_file, watch_tx)?)
        } else {
            None
        };
        let mut file_event: Option<Instant> = None;
        let mut reload_wanted = false;
        let mut stop_requested = false;
        let mut next_status = Instant::now();
        let mut next_housekeeping = Instant::now();
        loop {
            if !stop_requested && shutdown_requested() {
                tracing::info!("stop requested");
                stop_requested = true;
                self.feed(Event::StopRequested);
            }
            self.reap();
            self.poll_health();
            self.feed(Event::Tick);
            if self.policy.is_finished() {
                break;
            }
            while let Ok(event) = watch_rx.try_recv() {
                if event {
                    file_event = Some(Instant::now());
                }
            }
            let reload_file = file_event.is_some_and(|t| t.elapsed() >= WATCH_DEBOUNCE);
            if take_hangup() || reload_file {
                file_event = None;
                // Outside the running phase a reload request is dropped; during a reload
                // it waits for its end.
                reload_wanted = self.policy.phase() == Phase::Running;
            }
            self.check_reload_acks();
            if reload_wanted && !self.policy.is_reloading() && self.pending_reload.is_none() {
                reload_wanted = false;
                if self.policy.phase() == Phase::Running {
                    self.reload();
                }
            }
            let now = Instant::now();
            if now >= next_housekeeping {
                // Late subscribers get the live configuration; nodes of processes that
                // died outside the supervisor's children (tools) are cleaned up.
                next_housekeeping = now + Duration::from_millis(100);
                let _ = self.live.update_connections();
                let cleaned = cleanup_dead_nodes(&self.iox);
                if cleaned > 0 {
                    tracing::info!("removed the stale resources of {cleaned} dead nodes");
                }
            }
            if now >= next_status {
                next_status = now + STATUS_PERIOD;
                self.write_status();
            }
            std::thread::sleep(POLL);
        }
        self.write_status();
        cleanup_dead_nodes(&self.iox);
        let _ = fs::remove_file(self.paths.status_file());
        Ok(i32::from(self.policy.phase() == Phase::Failed))
    }

    /// Feeds `event` to the policy and carries out its actions, and those of the events
    /// that carrying them out makes (a failed spawn).
    fn feed(&mut self, event: Event) {
        let mut queue: VecDeque<Action> = self.policy.handle(now(), event).into();
        while let Some(action) = queue.pop_front() {
            if let Some(event) = self.execute(action) {
                queue.extend(self.policy.handle(now(), event));
            }
        }
    }

    /// Carries out one action; returns the event of its failure.
    fn execute(&mut self, action: Action) -> Option<Event> {
        match action {
            Action::Spawn { name, restart } => {
                if restart {
                    // What the crashed process left is gone before its successor starts.
                    cleanup_dead_nodes(&self.iox);
                }
                let Err(e) = self.spawn_process(&name) else {
                    return None;
                };
                let error = Chain(&e).to_string();
                if restart {
                    tracing::error!("{name}: restart failed: {error}");
                } else {
                    tracing::error!("{name}: spawn failed: {error}");
                    if let Some(reload) = &mut self.pending_reload {
                        reload
                            .error
                            .get_or_insert_with(|| format!("{name}: {error}"));
                    }
                }
                return Some(Event::SpawnFailed { name, error });
            }
            Action::Kill { name, signal, why } => {
                let pid = self.ports.get(&name).and_then(|p| p.pid);
                let raw = pid.map(Pid::as_raw);
                match why {
                    KillReason::Stop => tracing::info!(pid = raw, "{name}: stopping"),
                    KillReason::StopTimeout(after) => tracing::warn!(
                        "{name}: no exit {} ms after SIGTERM; SIGKILL",
                        after.as_millis()
                    ),
                    KillReason::Fault(reason) => tracing::warn!("{name}: {reason}; killing it"),
                }
                if let Some(pid) = pid {
                    let _ = killpg(pid, signal);
                }
            }
            Action::Healthy { name, after } => {
                tracing::info!("{name}: healthy {} ms after spawn", after.as_millis());
            }
            Action::Unhealthy { name } => {
                let error = self
                    .ports
                    .get(&name)
                    .and_then(|p| p.health.as_ref())
                    .and_then(|h| h.last_error().ok())
                    .unwrap_or_default();
                tracing::warn!("{name}: reports unhealthy: {error}");
            }
            Action::Exited { name, reason } => tracing::warn!("{name}: {reason}"),
            Action::Stopped { name } => tracing::info!("{name}: stopped"),
            Action::Restarting { name, delay } => {
                tracing::info!("{name}: restarting in {} ms", delay.as_millis());
            }
            Action::GaveUp { name } => tracing::error!("{name}: restart limit reached"),
            Action::StartupFailed { reason } => {
                tracing::error!("start-up failed: {reason}");
                // `dapf start` reads the reason before the stop ends and the file goes.
                self.write_status();
            }
            Action::Running => {
                tracing::info!("all {} processes healthy", self.policy.processes().count());
                self.write_status();
            }
            Action::ReloadDone => {
                // Done once the processes acknowledge (`check_reload_acks`).
                if let Some(reload) = &mut self.pending_reload {
                    reload.acks_due = Some(Instant::now() + ACK_TIMEOUT);
                }
            }
            Action::Finished => {
                let census = list_nodes(&self.iox);
                tracing::info!(
                    "all processes stopped; iceoryx2 nodes left: {:?} alive (this one), {} dead",
                    census.alive,
                    census.dead
                );
            }
        }
        None
    }

    fn spawn_process(&mut self, name: &str) -> Result<(), DaemonError> {
        let paths = &self.paths;
        let p = self
            .policy
            .process(name)
            .ok_or_else(|| DaemonError::NotAProcess {
                name: name.to_owned(),
            })?;
        if !self.ports.contains_key(name) {
            return Err(DaemonError::NoHeartbeatPort {
                name: name.to_owned(),
            });
        }
        let program = resolve_binary(&p.spec.binary, &paths.config_file)?;
        let spec = SpawnSpec {
            program,
            args: p.spec.args.clone(),
            env: vec![
                (dapf_runtime::env::NAME.into(), name.to_owned()),
                (
                    dapf_runtime::env::CONFIG.into(),
                    paths.running_config().display().to_string(),
                ),
                (
                    dapf_runtime::env::IOX_PREFIX.into(),
                    self.config.supervisor.iceoryx2_prefix.clone(),
                ),
                (
                    dapf_runtime::env::LOG_DIR.into(),
                    paths.log_dir.display().to_string(),
                ),
            ],
            output: paths.log_dir.join(format!("{name}.out")),
        };
        let offset = fs::metadata(&spec.output).map_or(0, |m| m.len());
        let pid = spawn(&spec)?;
        if let Some(port) = self.ports.get_mut(name) {
            port.pid = Some(pid);
            port.health = None;
            port.output = Some((spec.output.clone(), offset));
        }
        tracing::info!(
            pid = pid.as_raw(),
            "{name}: spawned {}",
            spec.program.display()
        );
        Ok(())
    }

    /// Reaps every exited child and tells the policy.
    fn reap(&mut self) {
        loop {
            let status = match waitpid(Pid::from_raw(-1), Some(WaitPidFlag::WNOHANG)) {
                Ok(WaitStatus::StillAlive) | Err(_) => return,
                Ok(status) => status,
            };
            let (pid, exit) = match status {
                WaitStatus::Exited(pid, code) => (pid, Exit::Code(code)),
                WaitStatus::Signaled(pid, signal, _) => (pid, Exit::Signaled(signal)),
                _ => continue,
            };
            let Some((name, port)) = self.ports.iter_mut().find(|(_, p)| p.pid == Some(pid)) else {
                continue;
            };
            let name = name.clone();
            port.pid = None;
            // What a process that failed said last (a stage's `Error: …`).
            let last_line = matches!(exit, Exit::Code(code) if code != 0)
                .then(|| port.last_line())
                .flatten();
            let _ = killpg(pid, Signal::SIGKILL); // anything it left in its group
            let cleaned = cleanup_dead_nodes(&self.iox);
            tracing::debug!(
                pid = pid.as_raw(),
                cleaned_nodes = cleaned,
                "{name}: reaped"
            );
            self.feed(Event::Exited {
                name,
                exit,
                last_line,
            });
        }
    }

    /// Reads the heartbeats of the running processes and tells the policy.
    fn poll_health(&mut self) {
        let mut beats = Vec::new();
        for (name, port) in &mut self.ports {
            let beat = port.reader.poll().copied();
            let (Some(pid), Some(h)) = (port.pid, beat) else {
                continue;
            };
            if h.pid == pid.as_raw() as u32 {
                port.health = Some(h);
                beats.push((name.clone(), h.state().ok()));
            }
        }
        for (name, state) in beats {
            self.feed(Event::Heartbeat { name, state });
        }
    }

    /// Re-reads the configuration file and applies it, or rejects it and keeps the
    /// running one.
    fn reload(&mut self) {
        match self.accept_reload() {
            Ok(Some(message)) => self.finish_reload(Ok(message)),
            // The policy carries it out; its `ReloadDone` finishes it.
            Ok(None) => {}
            Err(e) => self.finish_reload(Err(Chain(&e).to_string())),
        }
    }

    /// Validates the file and hands its process changes to the policy; `Some` when there
    /// is nothing more to do.
    fn accept_reload(&mut self) -> Result<Option<String>, DaemonError> {
        let file = self.paths.config_file.clone();
        let text = read_config(&file)?;
        let mut new = Config::parse(&text, &file.display().to_string(), self.schemas)?;
        let plan = self.config.plan_reload(&new);
        let live_only = plan.restart.is_empty() && plan.start.is_empty() && plan.stop.is_empty();
        let previous = live_only
            .then(|| read_config(&self.paths.running_config()).ok())
            .flatten()
            .map(|old_text| (self.config.clone(), old_text));
        if plan == ReloadPlan::default() {
            return Ok(Some("no change".into()));
        }
        if plan.supervisor_changed {
            tracing::warn!("[supervisor] changes apply from the next dapf start");
        }
        new.supervisor = self.config.supervisor.clone();
        let reload = Reload::new(&plan, &new)?;
        let mut ports = Vec::new();
        for name in &plan.start {
            ports.push((name.clone(), Port::new(&self.node, name)?));
        }
        write_atomic(&self.paths.running_config(), &text)?;
        self.config = new;
        self.generation += 1;
        self.ports.extend(ports);
        self.publish_live()?;
        self.pending_reload = Some(PendingReload {
            applied: format!(
                "applied generation {}: live keys {}, restarted [{}], started [{}], stopped [{}]",
                self.generation,
                if plan.live_changed {
                    "changed"
                } else {
                    "unchanged"
                },
                plan.restart.join(", "),
                plan.start.join(", "),
                plan.stop.join(", ")
            ),
            removed: plan.stop,
            error: None,
            generation: self.generation,
            previous,
            acks_due: None,
        });
        self.feed(Event::Reload(reload));
        Ok(None)
    }

    /// Finishes the pending reload once every running process acknowledged its live
    /// generation, one rejected it, or the acknowledgements are overdue. A rejection of a
    /// live-only reload restores the previous configuration everywhere: its live keys go
    /// out again as a new generation, so the processes that took the new values drop them.
    fn check_reload_acks(&mut self) {
        let Some(reload) = &self.pending_reload else {
            return;
        };
        let Some(due) = reload.acks_due else {
            return;
        };
        let generation = reload.generation;
        let rejected_prefix = format!("live configuration {generation} rejected: ");
        let (mut waiting, mut rejected) = (Vec::new(), Vec::new());
        for (name, port) in &self.ports {
            if port.pid.is_none() || reload.removed.contains(name) {
                continue;
            }
            let error = port
                .health
                .and_then(|h| h.last_error().ok().map(str::to_owned));
            match (port.health, error) {
                (Some(h), _) if h.config_generation >= generation => {}
                (_, Some(e)) if e.starts_with(&rejected_prefix) => {
                    rejected.push(format!("{name}: {}", &e[rejected_prefix.len()..]));
                }
                _ => waiting.push(name.clone()),
            }
        }
        if rejected.is_empty() && !waiting.is_empty() && Instant::now() < due {
            return;
        }
        let Some(reload) = self.pending_reload.take() else {
            return;
        };
        for name in &reload.removed {
            self.ports.remove(name);
        }
        let outcome = if let Some(error) = reload.error {
            Err(error)
        } else if !rejected.is_empty() {
            let what = format!(
                "live configuration {generation} rejected by {}",
                rejected.join("; ")
            );
            match reload.previous {
                Some((config, text)) => match self.roll_back(config, &text) {
                    Ok(()) => Err(format!(
                        "{what}; every process is back on the previous values (generation {})",
                        self.generation
                    )),
                    Err(e) => Err(format!("{what}; the roll-back failed: {}", Chain(&e))),
                },
                None => Err(format!(
                    "{what}; the processes it restarted or started run the new file"
                )),
            }
        } else if !waiting.is_empty() {
            Err(format!(
                "no acknowledgement of live configuration {generation} from {} within {} ms",
                waiting.join(", "),
                ACK_TIMEOUT.as_millis()
            ))
        } else {
            Ok(reload.applied)
        };
        self.finish_reload(outcome);
    }

    /// Makes `config` (with its file `text`) the running configuration again and sends its
    /// live keys as a new generation.
    fn roll_back(&mut self, config: Config, text: &str) -> Result<(), DaemonError> {
        write_atomic(&self.paths.running_config(), text)?;
        self.config = config;
        self.generation += 1;
        self.publish_live()
    }

    /// Publishes the outcome of a reload: what it did, or why it was rejected.
    fn finish_reload(&mut self, outcome: Result<String, String>) {
        self.reload_seq += 1;
        let message = match outcome {
            Ok(message) => {
                tracing::info!("reload: {message}");
                message
            }
            Err(e) => {
                let message = format!("rejected: {e}; the running configuration stays");
                tracing::error!("reload {message}");
                message
            }
        };
        self.last_reload = Some(message);
        self.write_status();
    }

    fn write_status(&self) {
        let now = now();
        let processes = self
            .policy
            .start_order()
            .iter()
            .filter_map(|name| Some((name, self.policy.process(name)?, self.ports.get(name)?)))
            .map(|(name, p, port)| {
                let h = port.health.as_ref().filter(|_| port.pid.is_some());
                let own_error = h
                    .and_then(|h| h.last_error().ok())
                    .filter(|e| !e.is_empty())
                    .map(str::to_owned);
                ProcessRow {
                    name: name.clone(),
                    state: p.state,
                    pid: port.pid.map(Pid::as_raw),
                    uptime_s: match (port.pid, p.started) {
                        (Some(_), Some(s)) => now.saturating_sub(s).as_secs_f64(),
                        _ => 0.0,
                    },
                    restarts: p.restarts,
                    rate_hz: h.map(|h| h.rate_hz),
                    p50_cycle_us: h.map(|h| h.cycle_p50_us),
                    p99_cycle_us: h.map(|h| h.cycle_p99_us),
                    max_cycle_us: h.map(|h| h.cycle_max_us),
                    deadline_misses: h.map(|h| h.deadline_misses),
                    frame_rate_hz: h.filter(|h| h.frames > 0).map(|h| h.frame_rate_hz),
                    frames: h.filter(|h| h.frames > 0).map(|h| h.frames),
                    frame_misses: h.filter(|h| h.frames > 0).map(|h| h.frame_misses),
                    rejected_samples: h.map(|h| h.rejected_samples),
                    heartbeat_age_ms: p
                        .last_beat
                        .filter(|_| port.pid.is_some())
                        .map(|b| now.saturating_sub(b).as_secs_f64() * 1e3),
                    last_error: own_error.or_else(|| p.last_error.clone()),
                    config_generation: h.map(|h| h.config_generation),
                    probe: h
                        .filter(|h| h.warnings & warnings::NO_PROBE == 0)
                        .map(|h| h.probe),
                    robot_held: h.is_some_and(|h| h.warnings & warnings::ROBOT_HELD != 0),
                    cameras_partial: h.is_some_and(|h| h.warnings & warnings::CAMERAS_PARTIAL != 0),
                    last_failure_mono_ns: p.last_failure.map(nanos),
                    healthy_since_mono_ns: p.healthy_since.map(nanos),
                }
            })
            .collect();
        let status = Status {
            supervisor: SupervisorRow {
                pid: std::process::id(),
                phase: self.policy.phase(),
                error: self.policy.error().map(str::to_owned),
                config: self.paths.config_file.clone(),
                config_generation: self.generation,
                reload_seq: self.reload_seq,
                last_reload: self.last_reload.clone(),
                updated_mono_ns: monotonic_ns(),
            },
            processes,
        };
        match serde_json::to_string_pretty(&status) {
            Ok(text) => {
                if let Err(e) = write_atomic(&self.paths.status_file(), &text) {
                    tracing::warn!("status: {}", Chain(&e));
                }
            }
            Err(e) => tracing::warn!("status: {e}"),
        }
    }
}

/// Watches the configuration file's directory (editors that save by renaming a new file
/// over the old one replace the watched inode) and sends `true` on each change of the
/// file.
fn watch_config(
    file: &Path,
    tx: mpsc::Sender<bool>,
) -> Result<notify::RecommendedWatcher, DaemonError> {
    use notify::Watcher;
    let dir = file
        .parent()
        .ok_or_else(|| DaemonError::NoDirectory {
            path: file.to_owned(),
        })?
        .to_owned();
    let name = file.file_name().map(ToOwned::to_owned);
    let mut watcher = notify::recommended_watcher(move |event: notify::Result<notify::Event>| {
        if let Ok(event) = event {
            let ours = event
                .paths
                .iter()
                .any(|p| p.file_name().map(ToOwned::to_owned) == name);
            if ours && !event.kind.is_access() {
                let _ = tx.send(true);
            }
        }
    })
    .map_err(|source| DaemonError::Watcher { source })?;
    watcher
        .watch(&dir, notify::RecursiveMode::NonRecursive)
        .map_err(|source| DaemonError::Watch { path: dir, source })?;
    Ok(watcher)
}

/// Reads the configuration file's text.
fn read_config(file: &Path) -> Result<String, DaemonError> {
    fs::read_to_string(file).map_err(|source| DaemonError::ReadConfig {
        path: file.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use std::io;

    use super::*;

    #[test]
    fn a_chain_is_the_message_then_each_source() {
        let e = DaemonError::ReadConfig {
            path: "/x/dapf.toml".into(),
            source: io::Error::new(io::ErrorKind::NotFound, "gone"),
        };
        assert_eq!(Chain(&e).to_string(), "/x/dapf.toml: cannot read: gone");
        // A transparent variant shows its inner error once.
        let e = DaemonError::State(StateError::Replace {
            path: "/x/status.json".into(),
            source: io::Error::other("busy"),
        });
        assert_eq!(
            Chain(&e).to_string(),
            "/x/status.json: cannot replace: busy"
        );
        let e = DaemonError::Spawn(SpawnError::NotFound {
            binary: "dapf-camera".into(),
        });
        assert_eq!(
            Chain(&e).to_string(),
            "dapf-camera: not found next to dapf nor on PATH"
        );
    }
}
