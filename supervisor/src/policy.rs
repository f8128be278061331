//! The supervision policy as a pure state machine: what to spawn, restart, kill and give
//! up on, and in which order to stop.
//!
//! [`Policy::handle`] takes an [`Event`] (a process exited, a heartbeat arrived, a tick,
//! a reload, a stop request, a spawn that failed) with the time it happened and returns the
//! [`Action`]s to carry out (spawn, signal, and reports to log). It does no I/O and reads
//! no clock: the daemon ([`crate::daemon`]) passes `CLOCK_MONOTONIC` in, the tests any
//! time they like.
//!
//! The rules:
//!
//! - **Start-up** ([`Phase::Starting`]): a process is spawned once every process it
//!   `depends_on` is healthy. The first process that exits (or fails to spawn) fails the
//!   start-up: everything is stopped and the phase stays [`Phase::Failed`]. When every
//!   process is healthy the phase is [`Phase::Running`].
//! - **Health**: a spawned process that sends no healthy heartbeat within
//!   [`Timing::start_timeout`], or a started one silent for longer than
//!   [`Timing::heartbeat_timeout`], is killed with SIGKILL; its exit then counts as a
//!   failure with that reason. A process that reports itself unhealthy is only marked so.
//! - **Restart** (when running): `never` leaves the process failed (stopped after a clean
//!   exit); `on-failure` restarts after a non-zero status, a signal or a kill for missed
//!   heartbeats; `always` also after a clean exit. The n-th restart within
//!   `restart_window_s` waits [`ProcessSpec::backoff_ms`]`(n)`; once `max_restarts`
//!   restarts lie within the window the process is failed for good. Restarts older than
//!   the window no longer count.
//! - **Dependencies** gate the start-up only: when a process dies later, the processes that
//!   depend on it keep running, and it is restarted (or not) by its own policy without
//!   waiting for its own dependencies.
//! - **Stop**: one process at a time in the stop order (`supervisor.stop_first`, the driver,
//!   then the reverse of the start order): SIGTERM, SIGKILL once
//!   [`Timing::stop_timeout`] has passed, the next one after its exit. A process that is
//!   not running (waiting for a restart, never started) is just marked stopped (a failed
//!   one stays failed). Exits during the stop are never restarted.
//! - **Reload** (when running): the removed processes are stopped and forgotten, the
//!   changed ones stopped and spawned again with their new spec (not counted as
//!   restarts), the new ones added and spawned, in that order and one at a time;
//!   [`Action::ReloadDone`] ends it. The other processes are supervised meanwhile.

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use dapf_config::{Config, ProcessSpec, ReloadPlan, RestartPolicy, SupervisorSection};
use dapf_ipc_types::ProcessState;
use nix::sys::signal::Signal;

use crate::state::{Phase, RowState};

/// A point in time: `CLOCK_MONOTONIC` in the daemon, any origin in tests.
pub type Time = Duration;

/// The policy's timeouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// Longest silence of a started process before it is killed.
    pub heartbeat_timeout: Duration,
    /// Longest wait for a spawned process's first healthy heartbeat.
    pub start_timeout: Duration,
    /// Longest wait for an exit after SIGTERM before SIGKILL.
    pub stop_timeout: Duration,
}

impl Timing {
    /// The timing of `[supervisor]`, with heartbeats every `heartbeat_period`.
    #[must_use]
    pub fn new(supervisor: &SupervisorSection, heartbeat_period: Duration) -> Self {
        Self {
            heartbeat_timeout: heartbeat_period * supervisor.heartbeat_timeout_periods,
            start_timeout: Duration::from_millis(supervisor.start_timeout_ms),
            stop_timeout: Duration::from_millis(supervisor.stop_timeout_ms),
        }
    }
}

/// How a process ended, as `waitpid` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// It exited with this status.
    Code(i32),
    /// A signal ended it.
    Signaled(Signal),
}

impl Exit {
    /// Why it is a failure, or `None` for status 0.
    fn failure(self) -> Option<String> {
        match self {
            Exit::Code(0) => None,
            Exit::Code(code) => Some(format!("exited with status {code}")),
            Exit::Signaled(signal) => Some(format!("killed by {signal}")),
        }
    }
}

/// Why no policy or reload can be made of a configuration.
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PolicyError {
    /// The processes have no start order ([`Config::start_order`]'s reason, which names
    /// the processes of the dependency cycle).
    #[error("{reason}")]
    StartOrder {
        /// The reason.
        reason: String,
    },
    /// A process the reload plan restarts or starts is not in the new configuration.
    #[error("{name}: not in the new configuration")]
    NotInNewConfig {
        /// The process.
        name: String,
    },
}

fn start_order(config: &Config) -> Result<Vec<String>, PolicyError> {
    config
        .start_order()
        .map_err(|reason| PolicyError::StartOrder { reason })
}

/// The process set of an accepted reload (see [`ReloadPlan`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Reload {
    /// Processes that are gone: stopped and forgotten, in this order.
    pub stop: Vec<String>,
    /// Processes whose spec or structural keys changed: stopped, then spawned with the new
    /// spec.
    pub restart: Vec<(String, ProcessSpec)>,
    /// New processes: spawned.
    pub start: Vec<(String, ProcessSpec)>,
    /// The new start order.
    pub start_order: Vec<String>,
    /// The new stop order.
    pub stop_order: Vec<String>,
}

impl Reload {
    /// The reload that `plan` makes of the accepted configuration `new`.
    pub fn new(plan: &ReloadPlan, new: &Config) -> Result<Self, PolicyError> {
        let with_spec = |names: &[String]| -> Result<Vec<(String, ProcessSpec)>, PolicyError> {
            names
                .iter()
                .map(|name| {
                    new.processes
                        .get(name)
                        .map(|spec| (name.clone(), spec.clone()))
                        .ok_or_else(|| PolicyError::NotInNewConfig { name: name.clone() })
                })
                .collect()
        };
        Ok(Self {
            stop: plan.stop.clone(),
            restart: with_spec(&plan.restart)?,
            start: with_spec(&plan.start)?,
            start_order: start_order(new)?,
            stop_order: new.stop_order(),
        })
    }
}

/// What happened, at the time passed with it to [`Policy::handle`].
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Time passed: timeouts, start-up progress, due restarts, stop deadlines.
    Tick,
    /// A heartbeat of the running process `name`, with the state it reports (`None`: a
    /// state value this build does not know).
    Heartbeat {
        /// The process.
        name: String,
        /// Its reported state.
        state: Option<ProcessState>,
    },
    /// The running process `name` exited (was reaped).
    Exited {
        /// The process.
        name: String,
        /// How.
        exit: Exit,
        /// The last line it wrote to stderr or stdout (`Error: robot.model = "ur99": …`),
        /// when there is one: it goes into the reason of a failure.
        last_line: Option<String>,
    },
    /// Carrying out [`Action::Spawn`] for `name` failed.
    SpawnFailed {
        /// The process.
        name: String,
        /// Why.
        error: String,
    },
    /// A configuration reload was accepted (only while [`Phase::Running`]).
    Reload(Reload),
    /// Stop everything (SIGTERM/SIGINT to the supervisor).
    StopRequested,
}

/// Why the supervisor signals a process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KillReason {
    /// SIGTERM: it is being stopped.
    Stop,
    /// SIGKILL: it did not exit this long after SIGTERM.
    StopTimeout(Duration),
    /// SIGKILL: it stopped heartbeating, or never reported healthy; the reason becomes its
    /// failure.
    Fault(String),
}

/// What to do, or report, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Spawn `name` with its spec ([`Policy::process`]); report a failure with
    /// [`Event::SpawnFailed`].
    Spawn {
        /// The process.
        name: String,
        /// A restart by the restart policy (not the first start, nor a reload's).
        restart: bool,
    },
    /// Send `signal` to the process group of `name`.
    Kill {
        /// The process.
        name: String,
        /// SIGTERM or SIGKILL.
        signal: Signal,
        /// Why.
        why: KillReason,
    },
    /// Report: `name` reported healthy for the first time, `after` its spawn.
    Healthy {
        /// The process.
        name: String,
        /// Time since its spawn.
        after: Duration,
    },
    /// Report: the healthy `name` reports itself unhealthy.
    Unhealthy {
        /// The process.
        name: String,
    },
    /// Report: `name` ended on its own (or was killed for a fault): a failure, or a clean
    /// exit.
    Exited {
        /// The process.
        name: String,
        /// `exited with status 1`, `killed by SIGSEGV`, `missed heartbeats for 312 ms`,
        /// `exited with status 0`.
        reason: String,
    },
    /// Report: `name` exited as asked (a stop or a reload).
    Stopped {
        /// The process.
        name: String,
    },
    /// Report: `name` will be spawned again after `delay`.
    Restarting {
        /// The process.
        name: String,
        /// The back-off.
        delay: Duration,
    },
    /// Report: `name` reached its restart limit and stays failed.
    GaveUp {
        /// The process.
        name: String,
    },
    /// Report: the start-up failed; everything is being stopped.
    StartupFailed {
        /// `<process>: <why>`.
        reason: String,
    },
    /// Report: every process is healthy; the phase is [`Phase::Running`].
    Running,
    /// Report: the reload fed last is carried out.
    ReloadDone,
    /// Everything is stopped: the supervisor may exit.
    Finished,
}

/// What the policy knows of one process.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessStatus {
    /// Its spec.
    pub spec: ProcessSpec,
    /// Its state.
    pub state: RowState,
    /// Spawned and not yet exited.
    pub running: bool,
    /// When it was last spawned.
    pub started: Option<Time>,
    /// Restarts by the restart policy.
    pub restarts: u32,
    /// Its last heartbeat while running.
    pub last_beat: Option<Time>,
    /// Why it last failed or exited.
    pub last_error: Option<String>,
    /// When the supervisor last detected a failure.
    pub last_failure: Option<Time>,
    /// When it last became healthy after a spawn.
    pub healthy_since: Option<Time>,
}

#[derive(Debug, Clone)]
struct Proc {
    status: ProcessStatus,
    /// Waiting for its first start (start-up phase).
    pending: bool,
    /// Its exit is expected (stop or reload).
    stopping: bool,
    /// Why the supervisor killed it, when it did.
    kill_reason: Option<String>,
    /// Its last spawn was a restart.
    restarted: bool,
    start_deadline: Option<Time>,
    restart_at: Option<Time>,
    /// The restarts within the window, oldest first.
    restart_times: VecDeque<Time>,
}

impl Proc {
    fn new(spec: ProcessSpec) -> Self {
        Self {
            status: ProcessStatus {
                spec,
                state: RowState::Starting,
                running: false,
                started: None,
                restarts: 0,
                last_beat: None,
                last_error: None,
                last_failure: None,
                healthy_since: None,
            },
            pending: true,
            stopping: false,
            kill_reason: None,
            restarted: false,
            start_deadline: None,
            restart_at: None,
            restart_times: VecDeque::new(),
        }
    }
}

/// One step of a stop or a reload; they run one after the other.
#[derive(Debug, Clone)]
enum Job {
    Stop { name: String, forget: bool },
    Replace { name: String, spec: ProcessSpec },
    Add { name: String, spec: ProcessSpec },
    Spawn { name: String },
    ReloadDone,
    Finish,
}

/// The stop in progress: SIGTERM sent, waiting for the exit.
#[derive(Debug, Clone)]
struct Stopping {
    name: String,
    deadline: Time,
    killed: bool,
    forget: bool,
}

/// The supervision state machine (see the module documentation).
#[derive(Debug, Clone)]
pub struct Policy {
    timing: Timing,
    phase: Phase,
    error: Option<String>,
    start_order: Vec<String>,
    stop_order: Vec<String>,
    procs: BTreeMap<String, Proc>,
    jobs: VecDeque<Job>,
    stopping: Option<Stopping>,
    reloads: usize,
    finished: bool,
}

impl Policy {
    /// A policy in [`Phase::Starting`] with nothing spawned yet: the first
    /// [`Event::Tick`] spawns the processes without dependencies.
    pub fn new(
        timing: Timing,
        processes: impl IntoIterator<Item = (String, ProcessSpec)>,
        start_order: Vec<String>,
        stop_order: Vec<String>,
    ) -> Self {
        Self {
            timing,
            phase: Phase::Starting,
            error: None,
            start_order,
            stop_order,
            procs: processes
                .into_iter()
                .map(|(name, spec)| (name, Proc::new(spec)))
                .collect(),
            jobs: VecDeque::new(),
            stopping: None,
            reloads: 0,
            finished: false,
        }
    }

    /// The policy of `config`, with heartbeats every `heartbeat_period`.
    pub fn for_config(config: &Config, heartbeat_period: Duration) -> Result<Self, PolicyError> {
        Ok(Self::new(
            Timing::new(&config.supervisor, heartbeat_period),
            config.processes.clone(),
            start_order(config)?,
            config.stop_order(),
        ))
    }

    /// The phase.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Why the start-up failed.
    #[must_use]
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Everything is stopped ([`Action::Finished`] was returned).
    #[must_use]
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// A reload is being carried out.
    #[must_use]
    pub fn is_reloading(&self) -> bool {
        self.reloads > 0
    }

    /// The timing.
    #[must_use]
    pub fn timing(&self) -> Timing {
        self.timing
    }

    /// The start order.
    #[must_use]
    pub fn start_order(&self) -> &[String] {
        &self.start_order
    }

    /// The process `name`.
    #[must_use]
    pub fn process(&self, name: &str) -> Option<&ProcessStatus> {
        self.procs.get(name).map(|p| &p.status)
    }

    /// Every process, by name.
    pub fn processes(&self) -> impl Iterator<Item = (&str, &ProcessStatus)> {
        self.procs.iter().map(|(n, p)| (n.as_str(), &p.status))
    }

    fn shutting_down(&self) -> bool {
        matches!(self.phase, Phase::Stopping | Phase::Failed)
    }

    /// Applies `event`, which happened at `now`, and returns what to do.
    pub fn handle(&mut self, now: Time, event: Event) -> Vec<Action> {
        let mut out = Vec::new();
        match event {
            Event::Tick => self.tick(now, &mut out),
            Event::Heartbeat { name, state } => self.heartbeat(now, &name, state, &mut out),
            Event::Exited {
                name,
                exit,
                last_line,
            } => self.exited(now, &name, exit, last_line, &mut out),
            Event::SpawnFailed { name, error } => self.spawn_failed(now, &name, error, &mut out),
            Event::Reload(reload) => self.reload(now, reload, &mut out),
            Event::StopRequested => self.stop(now, &mut out),
        }
        out
    }

    fn tick(&mut self, now: Time, out: &mut Vec<Action>) {
        if !self.shutting_down() {
            self.check_timeouts(now, out);
            if self.phase == Phase::Starting {
                self.advance_start(now, out);
            }
        }
        if !self.shutting_down() {
            self.restart_due(now, out);
        }
        if let Some(stop) = &mut self.stopping {
            if !stop.killed && now > stop.deadline {
                stop.killed = true;
                out.push(Action::Kill {
                    name: stop.name.clone(),
                    signal: Signal::SIGKILL,
                    why: KillReason::StopTimeout(self.timing.stop_timeout),
                });
            }
        }
        self.run_jobs(now, out);
    }

    fn heartbeat(
        &mut self,
        now: Time,
        name: &str,
        state: Option<ProcessState>,
        out: &mut Vec<Action>,
    ) {
        if self.shutting_down() {
            return;
        }
        let Some(p) = self.procs.get_mut(name).filter(|p| p.status.running) else {
            return;
        };
        let s = &mut p.status;
        s.last_beat = Some(now);
        match state {
            Some(ProcessState::Healthy)
                if matches!(s.state, RowState::Starting | RowState::Unhealthy) =>
            {
                if s.state == RowState::Starting {
                    out.push(Action::Healthy {
                        name: name.to_owned(),
                        after: now.saturating_sub(s.started.unwrap_or(now)),
                    });
                    s.healthy_since = Some(now);
                }
                s.state = RowState::Healthy;
            }
            Some(ProcessState::Unhealthy) if s.state == RowState::Healthy => {
                s.state = RowState::Unhealthy;
                out.push(Action::Unhealthy {
                    name: name.to_owned(),
                });
            }
            _ => {}
        }
    }

    /// Kills the processes that never reported healthy or stopped heartbeating.
    fn check_timeouts(&mut self, now: Time, out: &mut Vec<Action>) {
        let timing = self.timing;
        for (name, p) in &mut self.procs {
            if !p.status.running || p.stopping || p.kill_reason.is_some() {
                continue;
            }
            let reason = match (p.status.state, p.status.last_beat) {
                (RowState::Starting, _) if p.start_deadline.is_some_and(|d| now > d) => {
                    Some(format!(
                        "no healthy heartbeat within {} ms of its start",
                        timing.start_timeout.as_millis()
                    ))
                }
                (RowState::Healthy | RowState::Unhealthy, Some(beat))
                    if now.saturating_sub(beat) > timing.heartbeat_timeout =>
                {
                    Some(format!(
                        "missed heartbeats for {} ms",
                        now.saturating_sub(beat).as_millis()
                    ))
                }
                _ => None,
            };
            if let Some(reason) = reason {
                p.status.state = RowState::Unhealthy;
                p.status.last_failure = Some(now);
                p.kill_reason = Some(reason.clone());
                out.push(Action::Kill {
                    name: name.clone(),
                    signal: Signal::SIGKILL,
                    why: KillReason::Fault(reason),
                });
            }
        }
    }

    /// Start-up: spawns each process once its dependencies are healthy; fails on the
    /// first process that ended.
    fn advance_start(&mut self, now: Time, out: &mut Vec<Action>) {
        for name in self.start_order.clone() {
            let Some(p) = self.procs.get(&name) else {
                continue;
            };
            if matches!(p.status.state, RowState::Failed | RowState::Restarting) {
                let why = p.status.last_error.as_deref().unwrap_or("failed");
                let reason = format!("{name}: {why}");
                self.fail_start(now, reason, out);
                return;
            }
            if p.pending {
                let ready = p.status.spec.depends_on.iter().all(|d| {
                    self.procs
                        .get(d)
                        .is_some_and(|d| d.status.state == RowState::Healthy)
                });
                if ready {
                    self.spawn(now, &name, false, out);
                }
            }
        }
        if self
            .procs
            .values()
            .all(|p| p.status.state == RowState::Healthy)
        {
            self.phase = Phase::Running;
            out.push(Action::Running);
        }
    }

    fn fail_start(&mut self, now: Time, reason: String, out: &mut Vec<Action>) {
        self.error = Some(reason.clone());
        self.phase = Phase::Failed;
        out.push(Action::StartupFailed { reason });
        self.queue_shutdown();
        self.run_jobs(now, out);
    }

    fn restart_due(&mut self, now: Time, out: &mut Vec<Action>) {
        let due: Vec<String> = self
            .procs
            .iter()
            .filter(|(_, p)| {
                p.status.state == RowState::Restarting && p.restart_at.is_some_and(|t| now >= t)
            })
            .map(|(n, _)| n.clone())
            .collect();
        for name in due {
            if let Some(p) = self.procs.get_mut(&name) {
                p.status.restarts += 1;
            }
            self.spawn(now, &name, true, out);
        }
    }

    fn spawn(&mut self, now: Time, name: &str, restart: bool, out: &mut Vec<Action>) {
        let Some(p) = self.procs.get_mut(name) else {
            return;
        };
        p.pending = false;
        p.stopping = false;
        p.kill_reason = None;
        p.restarted = restart;
        p.start_deadline = Some(now + self.timing.start_timeout);
        p.restart_at = None;
        let s = &mut p.status;
        s.running = true;
        s.state = RowState::Starting;
        s.started = Some(now);
        s.last_beat = None;
        out.push(Action::Spawn {
            name: name.to_owned(),
            restart,
        });
    }

    fn spawn_failed(&mut self, now: Time, name: &str, error: String, out: &mut Vec<Action>) {
        let starting = self.phase == Phase::Starting;
        let Some(p) = self.procs.get_mut(name) else {
            return;
        };
        p.status.running = false;
        p.status.started = None;
        p.start_deadline = None;
        if starting {
            // As if it had never been spawned: the stop marks it stopped.
            p.pending = true;
            self.fail_start(now, format!("{name}: {error}"), out);
            return;
        }
        let what = if p.restarted { "restart" } else { "spawn" };
        p.status.state = RowState::Failed;
        p.status.last_error = Some(format!("{what} failed: {error}"));
    }

    fn exited(
        &mut self,
        now: Time,
        name: &str,
        exit: Exit,
        last_line: Option<String>,
        out: &mut Vec<Action>,
    ) {
        let shutting_down = self.shutting_down();
        let running = self.phase == Phase::Running;
        let Some(p) = self.procs.get_mut(name).filter(|p| p.status.running) else {
            return;
        };
        p.status.running = false;
        p.status.last_beat = None;
        if p.stopping || shutting_down {
            p.stopping = false;
            p.status.state = RowState::Stopped;
            out.push(Action::Stopped {
                name: name.to_owned(),
            });
            if self.stopping.as_ref().is_some_and(|s| s.name == name) {
                if self.stopping.take().is_some_and(|s| s.forget) {
                    self.procs.remove(name);
                }
                self.run_jobs(now, out);
            }
            return;
        }
        let failure = p
            .kill_reason
            .take()
            .or(exit.failure())
            .map(|f| match &last_line {
                Some(line) => format!("{f}: {line}"),
                None => f,
            });
        let restarts = match (p.status.spec.restart, &failure) {
            (RestartPolicy::Always, _) | (RestartPolicy::OnFailure, Some(_)) => true,
            (RestartPolicy::Never, _) | (RestartPolicy::OnFailure, None) => false,
        };
        let reason = failure
            .clone()
            .unwrap_or_else(|| "exited with status 0".into());
        p.status.last_error = Some(reason.clone());
        if failure.is_some() {
            p.status.last_failure = Some(now);
        }
        out.push(Action::Exited {
            name: name.to_owned(),
            reason: reason.clone(),
        });
        if !running {
            // Start-up: the next tick fails it.
            p.status.state = RowState::Failed;
            return;
        }
        if !restarts {
            p.status.state = if failure.is_some() {
                RowState::Failed
            } else {
                RowState::Stopped
            };
            return;
        }
        let window = Duration::from_secs(p.status.spec.restart_window_s);
        while p
            .restart_times
            .front()
            .is_some_and(|t| now.saturating_sub(*t) > window)
        {
            p.restart_times.pop_front();
        }
        if p.restart_times.len() >= p.status.spec.max_restarts as usize {
            p.status.state = RowState::Failed;
            p.status.last_error = Some(format!(
                "{reason}; {} restarts within {} s, giving up",
                p.restart_times.len(),
                p.status.spec.restart_window_s
            ));
            out.push(Action::GaveUp {
                name: name.to_owned(),
            });
            return;
        }
        p.restart_times.push_back(now);
        let attempt = u32::try_from(p.restart_times.len()).unwrap_or(u32::MAX);
        let delay = Duration::from_millis(p.status.spec.backoff_ms(attempt));
        p.restart_at = Some(now + delay);
        p.status.state = RowState::Restarting;
        out.push(Action::Restarting {
            name: name.to_owned(),
            delay,
        });
    }

    fn reload(&mut self, now: Time, reload: Reload, out: &mut Vec<Action>) {
        if self.phase != Phase::Running {
            return;
        }
        self.reloads += 1;
        self.start_order = reload.start_order;
        self.stop_order = reload.stop_order;
        for name in reload.stop {
            self.jobs.push_back(Job::Stop { name, forget: true });
        }
        for (name, spec) in reload.restart {
            self.jobs.push_back(Job::Stop {
                name: name.clone(),
                forget: false,
            });
            self.jobs.push_back(Job::Replace {
                name: name.clone(),
                spec,
            });
            self.jobs.push_back(Job::Spawn { name });
        }
        for (name, spec) in reload.start {
            self.jobs.push_back(Job::Add {
                name: name.clone(),
                spec,
            });
            self.jobs.push_back(Job::Spawn { name });
        }
        self.jobs.push_back(Job::ReloadDone);
        self.run_jobs(now, out);
    }

    fn stop(&mut self, now: Time, out: &mut Vec<Action>) {
        if self.shutting_down() {
            return;
        }
        self.phase = Phase::Stopping;
        self.queue_shutdown();
        self.run_jobs(now, out);
    }

    /// Queues the stop of everything (after a reload in progress), then the finish.
    fn queue_shutdown(&mut self) {
        let mut names = self.stop_order.clone();
        for name in self.procs.keys() {
            if !names.contains(name) {
                names.push(name.clone());
            }
        }
        for name in names {
            self.jobs.push_back(Job::Stop {
                name,
                forget: false,
            });
        }
        self.jobs.push_back(Job::Finish);
    }

    /// Runs the queued jobs until one has to wait for an exit.
    fn run_jobs(&mut self, now: Time, out: &mut Vec<Action>) {
        while self.stopping.is_none() {
            let Some(job) = self.jobs.pop_front() else {
                return;
            };
            match job {
                Job::Stop { name, forget } => {
                    let Some(p) = self.procs.get_mut(&name) else {
                        continue;
                    };
                    p.restart_at = None;
                    if !p.status.running {
                        if p.status.state != RowState::Failed {
                            p.status.state = RowState::Stopped;
                        }
                        p.pending = false;
                        if forget {
                            self.procs.remove(&name);
                        }
                        continue;
                    }
                    p.stopping = true;
                    out.push(Action::Kill {
                        name: name.clone(),
                        signal: Signal::SIGTERM,
                        why: KillReason::Stop,
                    });
                    self.stopping = Some(Stopping {
                        name,
                        deadline: now + self.timing.stop_timeout,
                        killed: false,
                        forget,
                    });
                }
                Job::Replace { name, spec } => {
                    if let Some(p) = self.procs.get_mut(&name) {
                        p.status.spec = spec;
                    }
                }
                Job::Add { name, spec } => {
                    self.procs.insert(name, Proc::new(spec));
                }
                Job::Spawn { name } => self.spawn(now, &name, false, out),
                Job::ReloadDone => {
                    self.reloads = self.reloads.saturating_sub(1);
                    out.push(Action::ReloadDone);
                }
                Job::Finish => {
                    self.finished = true;
                    out.push(Action::Finished);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;
