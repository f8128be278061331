//! # dapf-runtime
//!
//! The shell every dapf stage process runs in. A stage binary is this runtime plus one
//! pure stage type implementing [`Stage`]:
//!
//! - an iceoryx2 node in the instance's namespace ([`iceoryx2_config`]), with iceoryx2's
//!   own signal handling off;
//! - typed publishers ([`Runtime::publisher`]) with the limits of
//!   [`dapf_ipc_types::services`], and validating latest-sample readers
//!   ([`Runtime::reader`], [`LatestReader`]);
//! - a 10 Hz heartbeat on `health/<name>`: pid, state, cycles, measured rate, cycle-time
//!   p50/p99/max, deadline misses, the frames a frame-driven stage reports
//!   ([`Cycle::frame_processed`]: frames/s, frames missed), rejected samples, config
//!   generation, last error;
//! - the live configuration from `config/live`, handed to [`Stage::apply_live`];
//! - SIGTERM/SIGINT: the loop ends and [`Stage::stop_step`] runs until the stage is done
//!   (the driver's controlled stop);
//! - real-time set-up from the configuration (SCHED_FIFO, CPU affinity, `mlockall`):
//!   refusals become health warnings and log lines, never errors ([`apply_rt`]);
//! - an absolute-time periodic clock ([`PeriodicClock`], `clock_nanosleep` with
//!   `TIMER_ABSTIME`);
//! - `tracing` into a rotated per-process log file ([`init_logging`]).
//!
//! The supervisor passes a process its identity in the environment ([`env`]);
//! [`RuntimeOptions::from_env`] reads it.
//!
//! ```no_run
//! use dapf_runtime::{Cycle, Runtime, RuntimeOptions, Stage, StageError};
//!
//! struct Blink {
//!     on: bool,
//! }
//!
//! impl Stage for Blink {
//!     fn period_ns(&self) -> u64 {
//!         10_000_000 // 100 Hz
//!     }
//!     fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
//!         self.on = !self.on;
//!         cycle.set_probe(f64::from(u8::from(self.on)));
//!         Ok(())
//!     }
//! }
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut runtime = Runtime::new(RuntimeOptions::from_env()?)?;
//! runtime.run(&mut Blink { on: false })?;
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]

mod clock;
mod iox;
mod logging;
mod reader;
mod rt;
mod signals;
mod stats;
mod trust;
mod wake;

use std::path::PathBuf;

use dapf_config::{Config as DapfConfig, ConfigError};
use dapf_ipc_types::services::{
    self, create_frame_publisher, create_publisher, open_frame_service, open_service, Message,
    PortCreateError, ServiceOpenError,
};
use dapf_ipc_types::FrameHeader;
use dapf_ipc_types::{Health, LiveConfig, ProcessState, SampleHeader, ValidationError};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

pub use clock::{monotonic_ns, sleep_until_ns, PeriodicClock, Tick};
pub use iox::{
    cleanup_dead_nodes, iceoryx2_config, list_nodes, remove_instance_segment, IoxConfigError,
    NodeCensus,
};
pub use logging::{init_logging, LogGuard, LOG_SUFFIX};
pub use reader::{LatestFrameReader, LatestReader, QueueReader, ReaderCreateError};
pub use rt::{apply_rt, normal_scheduling_for_this_thread, RtReport, RtRequest};
pub use signals::{install_signal_handlers, request_shutdown, shutdown_requested, take_hangup};
pub use stats::{CycleReport, CycleStats, FrameReport, FrameStats};
pub use trust::Trust;
pub use wake::{FrameNotifier, FrameWaiter, WakeCreateError, WakeError};

/// Heartbeat period, ns (10 Hz).
pub const HEARTBEAT_PERIOD_NS: u64 = 100_000_000;

/// The environment through which the supervisor tells a process who it is.
pub mod env {
    /// The process name: `<name>` of `health/<name>` and of `[processes.<name>]`.
    pub const NAME: &str = "DAPF_PROCESS_NAME";
    /// Path of the configuration file the process runs with.
    pub const CONFIG: &str = "DAPF_CONFIG";
    /// Prefix of the instance's iceoryx2 resources.
    pub const IOX_PREFIX: &str = "DAPF_IOX_PREFIX";
    /// Directory of the log files; unset = log to stderr.
    pub const LOG_DIR: &str = "DAPF_LOG_DIR";
}

/// A stage's error: what went wrong, for the log and `Health::last_error`.
pub type StageError = Box<dyn std::error::Error + Send + Sync>;

/// Failure to set up a process.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum RuntimeInitError {
    /// A variable of [`env`] is missing or invalid.
    #[error("environment variable {var}: {reason}")]
    Env {
        /// The variable.
        var: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The configuration file is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The configuration has no `[processes.<name>]` for this process.
    #[error("the configuration has no [processes.{0}]")]
    UnknownProcess(String),
    /// A stage section is missing or does not match the stage's schema.
    #[error("[{section}]: {reason}")]
    Section {
        /// The section.
        section: String,
        /// What is wrong, with the key.
        reason: String,
    },
    /// The iceoryx2 prefix is invalid.
    #[error(transparent)]
    Iox(#[from] IoxConfigError),
    /// The process name does not fit a heartbeat.
    #[error("process name: {0}")]
    Name(#[from] ValidationError),
    /// iceoryx2 could not create the node.
    #[error("iceoryx2 node could not be created: {0:?}")]
    Node(NodeCreationFailure),
    /// A service could not be opened.
    #[error(transparent)]
    Service(#[from] ServiceOpenError),
    /// A publisher could not be created.
    #[error(transparent)]
    Port(#[from] PortCreateError),
    /// A subscriber could not be created.
    #[error(transparent)]
    Reader(#[from] ReaderCreateError),
    /// A frame notifier or waiter could not be created.
    #[error(transparent)]
    Wake(#[from] WakeCreateError),
    /// The signal handlers could not be installed.
    #[error("signal handlers could not be installed: {0}")]
    Signals(nix::Error),
    /// The first heartbeat could not be sent.
    #[error(transparent)]
    Heartbeat(#[from] RunError),
}

/// Failure while running: the heartbeat could not be sent, or the stage's frames could
/// not be waited for.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// iceoryx2 refused to send a heartbeat.
    #[error("heartbeat could not be sent: {0:?}")]
    Heartbeat(iceoryx2::port::SendError),
    /// The waiter of [`Stage::wake_on`]'s frame services could not be created.
    #[error(transparent)]
    Wake(#[from] WakeCreateError),
}

/// Who a process is and how it is set up; usually from [`RuntimeOptions::from_env`].
#[derive(Debug, Clone)]
pub struct RuntimeOptions {
    /// Process name.
    pub name: String,
    /// Prefix of the instance's iceoryx2 resources.
    pub iceoryx2_prefix: String,
    /// The configuration the process runs with, when it has one.
    pub config: Option<DapfConfig>,
    /// Real-time set-up.
    pub rt: RtRequest,
    /// Log directory; `None` = stderr.
    pub log_dir: Option<PathBuf>,
    /// Rotated log files to keep.
    pub log_max_files: usize,
}

impl RuntimeOptions {
    /// A process `name` with the default prefix, no configuration, no real-time set-up,
    /// logging to stderr.
    #[must_use]
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            iceoryx2_prefix: dapf_config::SupervisorSection::default().iceoryx2_prefix,
            config: None,
            rt: RtRequest::default(),
            log_dir: None,
            log_max_files: 5,
        }
    }

    /// Reads [`env`]: the name, the configuration file (and from it this process's
    /// real-time set-up), the iceoryx2 prefix and the log directory.
    pub fn from_env() -> Result<Self, RuntimeInitError> {
        let var = |var: &'static str| {
            std::env::var(var).map_err(|e| RuntimeInitError::Env {
                var,
                reason: e.to_string(),
            })
        };
        let mut options = Self::new(&var(env::NAME)?);
        if let Ok(path) = var(env::CONFIG) {
            // The stage checks its own sections, with the same schema the supervisor used.
            let config = DapfConfig::load(path.as_ref(), &[])?;
            let spec = config
                .processes
                .get(&options.name)
                .ok_or_else(|| RuntimeInitError::UnknownProcess(options.name.clone()))?;
            options.rt = RtRequest {
                priority: spec.rt.priority,
                cpus: spec.rt.cpus.clone(),
                mlock: spec.rt.mlock,
            };
            options.iceoryx2_prefix = config.supervisor.iceoryx2_prefix.clone();
            options.log_max_files = config.supervisor.log_max_files;
            options.config = Some(config);
        }
        if let Ok(prefix) = var(env::IOX_PREFIX) {
            options.iceoryx2_prefix = prefix;
        }
        options.log_dir = var(env::LOG_DIR).ok().map(PathBuf::from);
        Ok(options)
    }
}

/// What a stage's [`Stage::stop_step`] says about its shutdown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub enum StopProgress {
    /// Stopped; the process may exit.
    Done,
    /// Still stopping (the robot is still moving): call again next cycle.
    Continue,
}

/// One cycle's context, handed to [`Stage::step`].
#[derive(Debug)]
pub struct Cycle<'a> {
    /// When the cycle started, `CLOCK_MONOTONIC` ns.
    pub now_ns: u64,
    /// When the cycle was due, ns.
    pub release_ns: u64,
    /// Cycles before this one.
    pub index: u64,
    /// The simulated time of a [`Runtime::cycle_at`] cycle; `None` on the real clock.
    simulated_ns: Option<u64>,
    health: &'a mut Health,
    frames: &'a mut FrameStats,
    /// Whether this cycle processed a new frame.
    framed: bool,
    /// Whether the stage reported a standing fault ([`Cycle::report_fault`]).
    fault: bool,
}

impl Cycle<'_> {
    /// The time now, ns: `CLOCK_MONOTONIC` in a live cycle, `now_ns` in a
    /// [`Runtime::cycle_at`] cycle. For stamping what a cycle sends when it sends it.
    #[must_use]
    pub fn clock_ns(&self) -> u64 {
        self.simulated_ns.unwrap_or_else(monotonic_ns)
    }

    /// Sets the figure reported in `Health::probe`.
    pub fn set_probe(&mut self, value: f64) {
        if value.is_finite() {
            self.health.probe = value;
            self.health.warnings &= !dapf_ipc_types::warnings::NO_PROBE;
        }
    }

    /// Reports that the probe has no figure this cycle (the
    /// [`dapf_ipc_types::warnings::NO_PROBE`] bit), until the next [`Cycle::set_probe`].
    pub fn clear_probe(&mut self) {
        self.health.warnings |= dapf_ipc_types::warnings::NO_PROBE;
    }

    /// Reports that this cycle processed the frame with sequence number `seq`: a source
    /// (the camera) the frame it produced, a stage the frame it consumed. The heartbeat
    /// carries the frames per second and the frames missed: when `seq` is more than one
    /// past the frame reported before, the frames in between were never processed (a newer
    /// one came first). Reporting the frame reported last again does nothing. In a stage
    /// with [`Deadline::PerFrame`] this makes the cycle a frame cycle rather than a poll.
    pub fn frame_processed(&mut self, seq: u64) {
        self.framed |= self.frames.record(seq);
    }

    /// Reports a standing fault without failing the cycle (which would format an error
    /// every cycle): the process is unhealthy with `message` as its last error, copied into
    /// the heartbeat without allocating, until a cycle reports none.
    pub fn report_fault(&mut self, message: &str) {
        self.fault = true;
        self.health.set_last_error(message);
    }

    /// Reports a standing condition that is not a fault of the process (the driver's robot
    /// held by its own safety system): with `Some(message)` the heartbeat carries the
    /// [`dapf_ipc_types::warnings`] bit `bit` and `message` as its last error, and the
    /// process stays healthy; with `None` the bit is cleared, and the last error with it if
    /// the bit was set. Copies without allocating.
    pub fn report_condition(&mut self, bit: u32, message: Option<&str>) {
        match message {
            Some(m) => {
                self.health.warnings |= bit;
                self.health.set_last_error(m);
            }
            None if self.health.warnings & bit != 0 => {
                self.health.warnings &= !bit;
                self.health.set_last_error("");
            }
            None => {}
        }
    }

    /// Whether [`Cycle::frame_processed`] recorded a new frame in this cycle.
    #[must_use]
    pub fn processed_frame(&self) -> bool {
        self.framed
    }

    /// Counts input samples the stage rejected: `total` is the sum of its readers'
    /// [`LatestReader::rejected`] counters, `seen` what an earlier cycle already counted
    /// (the stage keeps it; it is updated here).
    pub fn count_rejected(&mut self, seen: &mut u64, total: u64) {
        self.health.rejected_samples += total.saturating_sub(*seen);
        *seen = total;
    }
}

/// What a cycle of a stage must finish by; a cycle that does not is a deadline miss.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Deadline {
    /// The period is the deadline: every cycle must end by the next tick, and a cycle
    /// released after skipped ticks (the previous one overran) is late too. A control loop
    /// (the APF, the driver) or a source (the camera).
    Period,
    /// The period is only how often the stage polls for a new frame. A cycle that processed
    /// none ([`Cycle::frame_processed`]) is a poll, never a miss, however late it ran; a
    /// cycle that processed one misses when it ends more than `budget_ns` after its
    /// release (segmentation: one camera frame period, after which it falls behind).
    PerFrame {
        /// The time a frame may take, ns.
        budget_ns: u64,
    },
}

impl Deadline {
    /// Whether a cycle released at `tick` that ended at `end_ns` (having processed a frame
    /// when `framed`) missed its deadline.
    #[must_use]
    pub fn missed(self, tick: &Tick, end_ns: u64, framed: bool) -> bool {
        match self {
            Deadline::Period => end_ns > tick.deadline_ns || tick.skipped > 0,
            Deadline::PerFrame { budget_ns } => {
                framed && end_ns.saturating_sub(tick.release_ns) > budget_ns
            }
        }
    }
}

/// A stage as the runtime drives it: periodic steps, live configuration, a shutdown.
pub trait Stage {
    /// Period of the main loop, ns.
    fn period_ns(&self) -> u64;

    /// What a cycle must finish by; the default is the period.
    fn deadline(&self) -> Deadline {
        Deadline::Period
    }

    /// Where the cycles fall within the period: `Some(phase)` puts them `phase` ns after
    /// the multiples of the period on the monotonic clock ([`PeriodicClock::with_phase`]);
    /// the default, `None`, starts the first cycle at once.
    fn phase_ns(&self) -> Option<u64> {
        None
    }

    /// Frame services whose announced frames ([`FrameNotifier`]) start a cycle at once,
    /// between the periodic ones: a stage that reads frames waits for them instead of
    /// finding them at its next poll. The default, none: periodic cycles only.
    fn wake_on(&self) -> Vec<String> {
        Vec::new()
    }

    /// Applies a new live configuration (TOML of stage sections, see
    /// `dapf_config::Config::live_toml`); an error keeps the previous values.
    fn apply_live(&mut self, toml: &str) -> Result<(), StageError> {
        let _ = toml;
        Ok(())
    }

    /// One cycle. An error makes the process report unhealthy with that error until a
    /// cycle succeeds again.
    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError>;

    /// One cycle of the shutdown after SIGTERM/SIGINT; the default stops at once.
    fn stop_step(&mut self, cycle: &mut Cycle<'_>) -> StopProgress {
        let _ = cycle;
        StopProgress::Done
    }
}

/// An iceoryx2 node named `name` in the instance of `config`, with iceoryx2's own signal
/// handling off (the runtime installs its own): the node of a [`Runtime`], or of a thread
/// of the process that needs ports of its own (iceoryx2's `ipc` ports stay on the thread
/// that made them).
pub fn create_node(name: &str, config: &Config) -> Result<Node<ipc::Service>, RuntimeInitError> {
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| RuntimeInitError::Env {
            var: env::NAME,
            reason: format!("{name:?} is not a node name: {e:?}"),
        })?)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(RuntimeInitError::Node)
}

/// The runtime of one process: node, heartbeat, live configuration, logging.
pub struct Runtime {
    name: String,
    config: Option<DapfConfig>,
    iox_config: Config,
    node: Node<ipc::Service>,
    health_publisher: Publisher<ipc::Service, Health, ()>,
    health: Health,
    live: LatestReader<LiveConfig>,
    live_seen: u64,
    live_rejected: u64,
    stats: CycleStats,
    frames: FrameStats,
    seq: u64,
    next_heartbeat_ns: u64,
    _log: LogGuard,
}

impl core::fmt::Debug for Runtime {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Runtime")
            .field("name", &self.name)
            .field("health", &self.health)
            .finish_non_exhaustive()
    }
}

impl Runtime {
    /// Sets the process up: logging, signal handlers, real-time set-up, node, heartbeat
    /// (first one: starting), live-configuration subscription.
    pub fn new(options: RuntimeOptions) -> Result<Self, RuntimeInitError> {
        let log = init_logging(
            &options.name,
            options.log_dir.as_deref(),
            options.log_max_files,
        );
        install_signal_handlers().map_err(RuntimeInitError::Signals)?;
        let rt = apply_rt(&options.rt);
        for message in &rt.messages {
            tracing::warn!("{message}; running without it");
        }
        let iox_config = iceoryx2_config(&options.iceoryx2_prefix)?;
        let node = create_node(&options.name, &iox_config)?;
        let health_service =
            open_service::<ipc::Service, Health>(&node, &services::health_service(&options.name))?;
        let health_publisher = create_publisher(&health_service)?;
        let _ = health_publisher.update_connections();
        let now = monotonic_ns();
        let mut health = Health::new(
            SampleHeader::origin(0, now),
            std::process::id(),
            &options.name,
            ProcessState::Starting,
        )?;
        health.warnings = rt.warnings;
        health.set_last_error(&rt.messages.join("; "));
        // Only the supervisor that started this process configures it.
        let live = LatestReader::new(&node, services::CONFIG_LIVE, Trust::Parent)?;
        let mut runtime = Self {
            name: options.name,
            config: options.config,
            iox_config,
            node,
            health_publisher,
            health,
            live,
            live_seen: 0,
            live_rejected: 0,
            stats: CycleStats::new(now),
            frames: FrameStats::new(now),
            seq: 0,
            next_heartbeat_ns: now,
            _log: log,
        };
        runtime.heartbeat(now)?;
        tracing::info!(pid = std::process::id(), "{} starting", runtime.name);
        Ok(runtime)
    }

    /// The process name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The iceoryx2 node, for ports the runtime has no helper for (frames).
    #[must_use]
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The iceoryx2 configuration of the instance.
    #[must_use]
    pub fn iceoryx2_config(&self) -> &Config {
        &self.iox_config
    }

    /// The configuration the process was started with, if any.
    #[must_use]
    pub fn config(&self) -> Option<&DapfConfig> {
        self.config.as_ref()
    }

    /// The stage section `[section]` as the stage's typed schema (which should reject
    /// unknown fields); an absent section is `T::default()`-like only if `T` accepts an
    /// empty table.
    pub fn section<T: serde::de::DeserializeOwned>(
        &self,
        section: &str,
    ) -> Result<T, RuntimeInitError> {
        let table = self
            .config
            .as_ref()
            .and_then(|c| c.section(section))
            .cloned()
            .unwrap_or_default();
        table
            .try_into()
            .map_err(|e: toml::de::Error| RuntimeInitError::Section {
                section: section.to_owned(),
                reason: e.message().to_owned(),
            })
    }

    /// A publisher on the message service `service` with `T`'s limits, connected.
    pub fn publisher<T: Message>(
        &self,
        service: &str,
    ) -> Result<Publisher<ipc::Service, T, ()>, RuntimeInitError> {
        let factory = open_service::<ipc::Service, T>(&self.node, service)?;
        let publisher = create_publisher(&factory)?;
        let _ = publisher.update_connections();
        Ok(publisher)
    }

    /// A publisher of `width × height` frames on the frame service `service` (depth `u16`
    /// or BGR8 `u8`), with the explicit frame limits (two loans), connected.
    pub fn frame_publisher<P: services::FramePixel>(
        &self,
        service: &str,
        width: u32,
        height: u32,
    ) -> Result<Publisher<ipc::Service, [P], FrameHeader>, RuntimeInitError> {
        let factory = open_frame_service::<ipc::Service, P>(&self.node, service)?;
        let publisher = create_frame_publisher(&factory, width, height)?;
        let _ = publisher.update_connections();
        Ok(publisher)
    }

    /// The announcer of the frame service `service`'s frames ([`FrameNotifier`]): notify
    /// it once a frame and its companions are sent.
    pub fn frame_notifier(&self, service: &str) -> Result<FrameNotifier, RuntimeInitError> {
        Ok(FrameNotifier::new(&self.node, service)?)
    }

    /// A validating latest-sample reader of the message service `service` that takes
    /// only the samples of this process's siblings (the other stages of its supervisor)
    /// and its own ([`Trust::Siblings`]).
    pub fn reader<T: Message>(&self, service: &str) -> Result<LatestReader<T>, RuntimeInitError> {
        Ok(LatestReader::new(&self.node, service, Trust::Siblings)?)
    }

    /// A reader of every sample of the message service `service` (the largest buffer it
    /// allows) from the processes of this one's supervisor.
    pub fn queue_reader<T: Message>(
        &self,
        service: &str,
    ) -> Result<QueueReader<T>, RuntimeInitError> {
        Ok(QueueReader::new(&self.node, service, Trust::Siblings)?)
    }

    /// A validating latest-frame reader of the frame service `service` (depth `u16` or
    /// BGR8 `u8` pixels).
    pub fn frame_reader<P: services::FramePixel>(
        &self,
        service: &str,
    ) -> Result<LatestFrameReader<P>, RuntimeInitError> {
        Ok(LatestFrameReader::new(
            &self.node,
            service,
            Trust::Siblings,
        )?)
    }

    /// The heartbeat as it will be sent next.
    #[must_use]
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Sends a heartbeat now (stamped `now_ns`) with the current statistics.
    pub fn heartbeat(&mut self, now_ns: u64) -> Result<(), RunError> {
        let report = self.stats.report(now_ns);
        self.seq += 1;
        let h = &mut self.health;
        h.header = SampleHeader::origin(self.seq, now_ns);
        h.cycles = report.cycles;
        h.rate_hz = report.rate_hz;
        h.cycle_p50_us = report.p50_us;
        h.cycle_p99_us = report.p99_us;
        h.cycle_max_us = report.max_us;
        h.deadline_misses = report.deadline_misses;
        let frames = self.frames.report(now_ns);
        h.frames = frames.frames;
        h.frame_rate_hz = frames.rate_hz;
        h.frame_misses = frames.misses;
        self.health_publisher
            .send_copy(*h)
            .map_err(RunError::Heartbeat)?;
        self.next_heartbeat_ns = now_ns + HEARTBEAT_PERIOD_NS;
        Ok(())
    }

    fn set_state(&mut self, state: ProcessState) {
        self.health.state = state.into();
    }

    fn poll_live<S: Stage>(&mut self, stage: &mut S) {
        let Some(live) = self.live.poll().copied() else {
            return;
        };
        if live.generation <= self.live_seen {
            return;
        }
        self.live_seen = live.generation;
        match live
            .toml()
            .map_err(StageError::from)
            .and_then(|text| stage.apply_live(text))
        {
            Ok(()) => {
                self.health.config_generation = live.generation;
                tracing::info!(generation = live.generation, "live configuration applied");
            }
            Err(e) => {
                let message = format!("live configuration {} rejected: {e}", live.generation);
                tracing::warn!("{message}");
                self.health.set_last_error(&message);
            }
        }
    }

    /// `f` on a cycle at the simulated time `now_ns` (also its release time and its
    /// [`Cycle::clock_ns`]): no sleeping, no live configuration, no heartbeat. What a
    /// lockstep test drives the process shells with, over their real ports.
    pub fn cycle_at<R>(
        &mut self,
        now_ns: u64,
        index: u64,
        f: impl FnOnce(&mut Cycle<'_>) -> R,
    ) -> R {
        let mut cycle = Cycle {
            now_ns,
            release_ns: now_ns,
            index,
            simulated_ns: Some(now_ns),
            health: &mut self.health,
            frames: &mut self.frames,
            framed: false,
            fault: false,
        };
        f(&mut cycle)
    }

    /// Waits on `waiter` until `until_ns`: the time a frame was announced, or `None`
    /// (`until_ns` is reached or a signal came; after a failed wait the waiter only
    /// sleeps, and the periodic cycles go on alone).
    fn wait_for_frame(waiter: &FrameWaiter, until_ns: u64) -> Option<u64> {
        let left = until_ns.checked_sub(monotonic_ns()).filter(|&l| l > 0)?;
        if shutdown_requested() {
            return None;
        }
        waiter
            .wait(std::time::Duration::from_nanos(left))
            .then(monotonic_ns)
    }

    /// Runs `stage` until SIGTERM/SIGINT: periodic steps on absolute deadlines, live
    /// configuration between steps, a heartbeat every 100 ms and at each change between
    /// healthy and unhealthy; then the stage's shutdown
    /// and a last heartbeat saying stopped.
    pub fn run<S: Stage>(&mut self, stage: &mut S) -> Result<(), RunError> {
        let mut clock = match stage.phase_ns() {
            Some(phase) => PeriodicClock::with_phase(stage.period_ns(), phase),
            None => PeriodicClock::new(stage.period_ns()),
        };
        let deadline = stage.deadline();
        let wake = stage.wake_on();
        let waiter = if wake.is_empty() {
            None
        } else {
            let services: Vec<&str> = wake.iter().map(String::as_str).collect();
            Some(FrameWaiter::new(&self.node, &services)?)
        };
        let mut index = 0;
        loop {
            // Slow loops still heartbeat at 10 Hz; an announced frame starts a cycle at
            // once.
            let early = loop {
                if shutdown_requested() {
                    break None;
                }
                let release = clock.next_release_ns();
                let heartbeat_first = self.next_heartbeat_ns < release;
                let until = release.min(self.next_heartbeat_ns);
                if let Some(now) = waiter.as_ref().and_then(|w| Self::wait_for_frame(w, until)) {
                    break Some(clock.tick_now(now));
                }
                if !heartbeat_first {
                    break None;
                }
                sleep_until_ns(self.next_heartbeat_ns);
                let now = monotonic_ns();
                if now >= self.next_heartbeat_ns {
                    self.heartbeat(now)?;
                }
            };
            let Some(tick) = early.or_else(|| clock.wait_unless(shutdown_requested)) else {
                break;
            };
            let start = monotonic_ns();
            self.poll_live(stage);
            let live_rejected = self.live.rejected();
            let mut cycle = Cycle {
                now_ns: start,
                release_ns: tick.release_ns,
                index,
                simulated_ns: None,
                health: &mut self.health,
                frames: &mut self.frames,
                framed: false,
                fault: false,
            };
            cycle.count_rejected(&mut self.live_rejected, live_rejected);
            let result = stage.step(&mut cycle);
            let (framed, fault) = (cycle.framed, cycle.fault);
            index += 1;
            let mut changed = false;
            match result {
                Ok(()) if fault => {
                    if self.health.state != u32::from(ProcessState::Unhealthy) {
                        tracing::warn!(
                            "{} unhealthy: {}",
                            self.name,
                            self.health.last_error().unwrap_or_default()
                        );
                        self.set_state(ProcessState::Unhealthy);
                        changed = true;
                    }
                }
                Ok(()) => {
                    if self.health.state != u32::from(ProcessState::Healthy) {
                        tracing::info!("{} healthy", self.name);
                        self.set_state(ProcessState::Healthy);
                        changed = true;
                    }
                }
                Err(e) => {
                    if self.health.state != u32::from(ProcessState::Unhealthy) {
                        tracing::warn!("{} unhealthy: {e}", self.name);
                        self.set_state(ProcessState::Unhealthy);
                        changed = true;
                    }
                    self.health.set_last_error(&e.to_string());
                }
            }
            let end = monotonic_ns();
            self.stats
                .record(end - start, deadline.missed(&tick, end, framed));
            // A state change is reported at once, the rest at 10 Hz.
            if changed || end >= self.next_heartbeat_ns {
                self.heartbeat(end)?;
            }
        }
        tracing::info!("{} stopping", self.name);
        self.set_state(ProcessState::Stopping);
        self.heartbeat(monotonic_ns())?;
        loop {
            let tick = clock.wait();
            let mut cycle = Cycle {
                now_ns: monotonic_ns(),
                release_ns: tick.release_ns,
                index,
                simulated_ns: None,
                health: &mut self.health,
                frames: &mut self.frames,
                framed: false,
                fault: false,
            };
            index += 1;
            let now_ns = cycle.now_ns;
            if stage.stop_step(&mut cycle) == StopProgress::Done {
                break;
            }
            if now_ns >= self.next_heartbeat_ns {
                self.heartbeat(now_ns)?;
            }
        }
        self.set_state(ProcessState::Stopped);
        self.heartbeat(monotonic_ns())?;
        tracing::info!("{} stopped", self.name);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_poll_is_never_a_deadline_miss() {
        // A 2 ms poll: released at 10 ms, due by 12 ms.
        let on_time = Tick {
            release_ns: 10_000_000,
            deadline_ns: 12_000_000,
            skipped: 0,
        };
        // Released after a 5 ms frame cycle made it skip two ticks.
        let after_a_frame = Tick {
            skipped: 2,
            ..on_time
        };
        let period = Deadline::Period;
        assert!(!period.missed(&on_time, 11_000_000, false));
        assert!(period.missed(&on_time, 15_000_000, true), "a 5 ms cycle");
        assert!(period.missed(&after_a_frame, 10_100_000, false));

        // Polling for 30 Hz frames: only a frame cycle over 33 ms is late.
        let per_frame = Deadline::PerFrame {
            budget_ns: 33_333_333,
        };
        assert!(!per_frame.missed(&after_a_frame, 10_100_000, false));
        assert!(
            !per_frame.missed(&on_time, 60_000_000, false),
            "a slow poll"
        );
        assert!(
            !per_frame.missed(&on_time, 15_000_000, true),
            "a 5 ms frame"
        );
        assert!(!per_frame.missed(&after_a_frame, 15_000_000, true));
        assert!(
            per_frame.missed(&on_time, 45_000_000, true),
            "a 35 ms frame"
        );
    }
}
