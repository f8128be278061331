//! The driver cycle: the hardware backend read, the latest `ApfCommand`, the driver core,
//! the backend write, and the `JointState` to publish.
//!
//! Backend faults (docs/safety.md, "Backend faults"): the cycle acts on each
//! [`BackendError`]'s [`Severity`], with no clock or I/O of its own, so the process and
//! the lockstep runner share it.
//!
//! - [`Severity::Retry`]: the cycle holds — after a failed read the core is not stepped
//!   and nothing is written (no new command reaches the robot, the core is not advanced
//!   from data it did not get); a failed write is not repeated. A cycle that reads and
//!   writes resets the count; more than [`MAX_CONSECUTIVE_RETRIES`] failed cycles in a
//!   row count as a `Deactivate`.
//! - [`Severity::Deactivate`] (or a retry storm): the core's controlled stop
//!   ([`DriverCore::request_stop`], jerk- and acceleration-limited, for good) runs on the
//!   last state read; once the commanded motion is at rest, or as soon as a write of the
//!   stop fails, the backend is deactivated. From then on the cycle still reads (the joint
//!   state stays published) but commands nothing: [`BackendStatus::Deactivated`].
//! - [`Severity::Fatal`]: `on_error` is called and the error returned, by this call and
//!   by every later one: [`BackendStatus::Failed`]. The driver process exits non-zero on
//!   it and the supervisor restarts it.
//!
//! A command that is not finite is never written: it counts as the backend's own
//! `Deactivate` error for it, and the backend is deactivated at once (the core, whose
//! output is finite by construction, could not be trusted with a stop).

use dapf_driver::{
    ApfTerms, BackendError, DriverBuildError, DriverConfig, DriverConfigError, DriverCore,
    DriverInput, DriverOutput, HardwareBackend, Lifecycle, RobotCommand, RobotState, Severity,
    Task, TaskBuildError, TaskConfig,
};
use dapf_ipc_types::{ApfCommand, JointState, SampleHeader};
use dapf_kinematics::Model;

use crate::first6;

/// Why a [`DriverCycle`] could not be built; names the section.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverCycleBuildError {
    /// `[task]` does not give a task for the model.
    #[error("task: {0}")]
    Task(#[from] TaskBuildError),
    /// The backend failed to configure, activate or give a first state.
    #[error("driver backend: {0}")]
    Backend(#[from] BackendError),
    /// The driver core refused `[driver]`.
    #[error("driver: {0}")]
    Core(#[from] DriverBuildError),
}

/// Most consecutive cycles whose read or write failed with [`Severity::Retry`] that a
/// [`DriverCycle`] rides through; one more failed cycle counts as a
/// [`Severity::Deactivate`] (controlled stop, then deactivate).
///
/// 10 cycles, 20 ms at the default 500 Hz. While it holds, no new command reaches the
/// robot, which keeps acting on its last one (the simulated robot keeps its last commanded
/// velocity): a lost packet or two is ridden through, but a link that has been down for
/// 20 ms is not treated as transient. That is well inside the 50 ms
/// (`driver.apf_timeout_ms`) for which the core already trusts an old APF command before it
/// stops, so the driver never coasts on a failing backend longer than on a silent APF; at
/// the UR10e's fastest joint speed (3.14 rad/s) a 20 ms coast moves a joint at most
/// 0.063 rad before the jerk-limited stop begins.
pub const MAX_CONSECUTIVE_RETRIES: u32 = 10;

/// What the backend's errors have made of the cycle (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendStatus {
    /// The last cycle read and wrote the backend.
    Active,
    /// The last [`BackendHealth::consecutive_retries`] cycles failed with
    /// [`Severity::Retry`] errors (at most [`MAX_CONSECUTIVE_RETRIES`]): holding.
    Retrying,
    /// A fault ([`BackendHealth::fault`]): the core's controlled stop runs; the backend
    /// is deactivated when the commanded motion is at rest or a write of the stop fails.
    Stopping,
    /// Deactivated after a fault: the cycle reads on and commands nothing more.
    Deactivated,
    /// A [`Severity::Fatal`] error: `on_error` was called, every call returns the error.
    Failed,
}

/// Why the cycle stopped the robot (and deactivated or gave up the backend).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BackendFault {
    /// A backend error of severity [`Severity::Deactivate`] or [`Severity::Fatal`], or a
    /// command that is not finite (never written).
    #[error("{0}")]
    Error(BackendError),
    /// More than [`MAX_CONSECUTIVE_RETRIES`] cycles in a row failed; the last error.
    #[error("more than {MAX_CONSECUTIVE_RETRIES} consecutive cycles failed, the last with: {0}")]
    RetriesExhausted(BackendError),
}

/// The cycle's account of the backend's errors. Allocates nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct BackendHealth {
    /// What the cycle does about them now.
    pub status: BackendStatus,
    /// Cycles in a row whose read or write failed with a [`Severity::Retry`] error.
    pub consecutive_retries: u32,
    /// Cycles that failed with a [`Severity::Retry`] error, in all.
    pub failed_cycles: u64,
    /// The most recent backend error, whatever its severity.
    pub last_error: Option<BackendError>,
    /// Why the robot was stopped: set with [`BackendStatus::Stopping`] and kept.
    pub fault: Option<BackendFault>,
}

/// The driver core, the task, the hardware backend and their buffers. After
/// [`DriverCycle::new`] a cycle allocates nothing, backend errors included.
///
/// A cycle is [`DriverCycle::read`] then [`DriverCycle::control`]; all safety logic (stale
/// command → jerk-limited stop, resume on fresh commands, the controlled stop on request)
/// lives in [`DriverCore`]; what a backend error does is decided here (module docs).
pub struct DriverCycle<B: HardwareBackend> {
    cfg: DriverConfig,
    core: DriverCore,
    task: Task,
    backend: B,
    state: RobotState,
    out: DriverOutput,
    dt_s: f64,
    seq: u64,
    /// The joint state of the last successful read.
    joint_state: JointState,
    /// This cycle's read succeeded.
    fresh: bool,
    /// This cycle's `Retry` error of the read or the write, if any.
    retried: Option<BackendError>,
    /// The fatal error, once there was one.
    failed: Option<BackendError>,
    /// Failed attempts to deactivate the backend after a fault.
    deactivate_attempts: u32,
    health: BackendHealth,
}

impl<B: HardwareBackend> DriverCycle<B> {
    /// Configures and activates `backend`, reads its first state and builds the core on
    /// validated `cfg` for `[task]` `task_cfg` of `model`.
    ///
    /// # Errors
    /// [`DriverCycleBuildError`].
    pub fn new(
        cfg: DriverConfig,
        task_cfg: &TaskConfig,
        model: &Model,
        mut backend: B,
    ) -> Result<Self, DriverCycleBuildError> {
        let task = Task::new(model, task_cfg, &cfg)?;
        backend.configure()?;
        backend.activate()?;
        let mut state = RobotState::default();
        backend.read(0, 0.0, &mut state)?;
        let out = DriverOutput::default();
        Ok(Self {
            core: DriverCore::new(&cfg, &task, state.q)?,
            dt_s: 1.0 / cfg.rate_hz,
            cfg,
            task,
            backend,
            joint_state: joint_state(0, 0, &state, &out),
            state,
            out,
            seq: 0,
            fresh: false,
            retried: None,
            failed: None,
            deactivate_attempts: 0,
            health: BackendHealth {
                status: BackendStatus::Active,
                consecutive_retries: 0,
                failed_cycles: 0,
                last_error: None,
                fault: None,
            },
        })
    }

    /// The configuration in use.
    #[must_use]
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// Applies a validated live configuration.
    ///
    /// # Errors
    /// [`DriverConfigError`]; the running configuration stays.
    pub fn apply_config(&mut self, next: DriverConfig) -> Result<(), DriverConfigError> {
        self.core.apply_config(&next)?;
        self.cfg = next;
        Ok(())
    }

    /// The task followed.
    #[must_use]
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The core.
    #[must_use]
    pub fn core(&self) -> &DriverCore {
        &self.core
    }

    /// The state last read.
    #[must_use]
    pub fn state(&self) -> &RobotState {
        &self.state
    }

    /// The output of the last [`Self::control`].
    #[must_use]
    pub fn output(&self) -> &DriverOutput {
        &self.out
    }

    /// The hardware backend.
    #[must_use]
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// What the backend's errors have made of the cycle.
    #[must_use]
    pub fn backend_health(&self) -> &BackendHealth {
        &self.health
    }

    /// Whether this cycle's [`Self::read`] got a new state (otherwise it returned the
    /// previous joint state unchanged, which should not be sent again).
    #[must_use]
    pub fn state_is_fresh(&self) -> bool {
        self.fresh
    }

    /// Asks the core for a controlled stop (every later cycle brakes).
    pub fn request_stop(&mut self) {
        self.core.request_stop();
    }

    /// Whether the robot stands still after a stop: the commanded motion is at rest, or
    /// the backend was deactivated or failed after a fault (nothing is commanded any more).
    #[must_use]
    pub fn is_stopped(&self) -> bool {
        matches!(
            self.health.status,
            BackendStatus::Deactivated | BackendStatus::Failed
        ) || self.core.is_stopped()
    }

    /// Deactivates the backend (at exit); nothing to do when it is not active (deactivated
    /// after a fault, or reset by `on_error`).
    ///
    /// # Errors
    /// [`BackendError`].
    pub fn deactivate(&mut self) -> Result<(), BackendError> {
        if self.backend.lifecycle() == Lifecycle::Active {
            self.backend.deactivate()?;
        }
        Ok(())
    }

    /// Reads the robot at `now_ns`: the joint state to publish at once (measured position
    /// and velocity, stamped `now_ns`, with the acceleration last commanded), so the APF
    /// acts on the freshest state. After a failed read that is not fatal it is the previous
    /// joint state, unchanged (its old stamp and sequence number; see
    /// [`Self::state_is_fresh`]), and the error is acted on (module docs).
    ///
    /// # Errors
    /// A [`Severity::Fatal`] [`BackendError`], of this read or an earlier call.
    pub fn read(&mut self, now_ns: u64) -> Result<JointState, BackendError> {
        self.fresh = false;
        self.retried = None;
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let mut state = RobotState::default();
        match self.backend.read(now_ns, self.dt_s, &mut state) {
            Ok(()) => {
                self.state = state;
                self.fresh = true;
                self.seq += 1;
                self.joint_state = joint_state(self.seq, now_ns, &self.state, &self.out);
            }
            Err(e) => self.on_error(e)?,
        }
        Ok(self.joint_state)
    }

    /// The core's step at `now_ns` on the state [`Self::read`] and the latest `command`,
    /// then the backend write — or, as the backend's errors require (module docs), a hold,
    /// a step of the controlled stop, the deactivation, or nothing once deactivated.
    ///
    /// # Errors
    /// A [`Severity::Fatal`] [`BackendError`], of this cycle or an earlier call.
    pub fn control(
        &mut self,
        now_ns: u64,
        command: Option<&ApfCommand>,
    ) -> Result<(), BackendError> {
        if let Some(e) = &self.failed {
            return Err(e.clone());
        }
        let stopping = match self.health.status {
            BackendStatus::Deactivated | BackendStatus::Failed => return Ok(()),
            BackendStatus::Stopping => true,
            BackendStatus::Active | BackendStatus::Retrying => {
                if !self.fresh {
                    // Hold: no state, no step, no command.
                    self.count_cycle();
                    return Ok(());
                }
                false
            }
        };
        let apf = command.map(|c| ApfTerms {
            stamp_ns: c.header.stamp_ns,
            q_dot_rep: first6(&c.q_dot_rep),
            q_dot_min: first6(&c.q_dot_min),
            q_dot_max: first6(&c.q_dot_max),
        });
        // The stop runs on the last state read when this cycle's read failed: it brakes the
        // commanded state, which does not depend on the measurement.
        self.core.step(
            &self.task,
            &DriverInput {
                t_ns: now_ns,
                measured_q: self.state.q,
                measured_dq: self.state.dq,
                apf,
                robot_hold: self.state.hold,
            },
            &mut self.out,
        );
        let cmd = RobotCommand {
            q: self.out.q_cmd,
            dq: self.out.dq_cmd,
            ddq: self.out.ddq_cmd,
        };
        if let Err(e) = cmd.check_finite() {
            // Never written; the core that produced it cannot be trusted with a stop.
            self.health.last_error = Some(e.clone());
            self.begin_stop(BackendFault::Error(e));
            return self.deactivate_after_fault();
        }
        match self.backend.write(now_ns, self.dt_s, &cmd) {
            Ok(()) => {}
            Err(e) if e.severity == Severity::Fatal => return Err(self.fail(e)),
            Err(e) => {
                self.health.last_error = Some(e.clone());
                if stopping {
                    // The stop cannot be written: deactivate now.
                    return self.deactivate_after_fault();
                }
                if e.severity == Severity::Deactivate {
                    self.begin_stop(BackendFault::Error(e));
                } else {
                    self.retried = Some(e);
                }
            }
        }
        if self.health.status == BackendStatus::Stopping {
            if self.core.is_stopped() {
                return self.deactivate_after_fault();
            }
            return Ok(());
        }
        self.count_cycle();
        Ok(())
    }

    /// Acts on a failed read: `Err` only for a fatal error.
    fn on_error(&mut self, e: BackendError) -> Result<(), BackendError> {
        self.health.last_error = Some(e.clone());
        match e.severity {
            Severity::Fatal => Err(self.fail(e)),
            Severity::Deactivate => {
                self.begin_stop(BackendFault::Error(e));
                Ok(())
            }
            Severity::Retry => {
                self.retried = Some(e);
                Ok(())
            }
        }
    }

    /// A fatal error: `on_error` (its own failure changes nothing: the backend is given up
    /// either way), status `Failed`; returns the error.
    fn fail(&mut self, e: BackendError) -> BackendError {
        self.health.last_error = Some(e.clone());
        self.health.status = BackendStatus::Failed;
        self.health.fault = Some(BackendFault::Error(e.clone()));
        self.failed = Some(e.clone());
        let _ = self.backend.on_error();
        e
    }

    /// Starts the controlled stop after a fault, unless one already runs or is over.
    fn begin_stop(&mut self, fault: BackendFault) {
        if matches!(
            self.health.status,
            BackendStatus::Active | BackendStatus::Retrying
        ) {
            self.health.status = BackendStatus::Stopping;
            self.health.fault = Some(fault);
            self.core.request_stop();
        }
    }

    /// End of a cycle while active or retrying: counts it as failed or succeeded.
    fn count_cycle(&mut self) {
        let Some(e) = self.retried.take() else {
            self.health.consecutive_retries = 0;
            self.health.status = BackendStatus::Active;
            return;
        };
        self.health.consecutive_retries += 1;
        self.health.failed_cycles += 1;
        if self.health.consecutive_retries > MAX_CONSECUTIVE_RETRIES {
            self.begin_stop(BackendFault::RetriesExhausted(e));
        } else {
            self.health.status = BackendStatus::Retrying;
        }
    }

    /// Deactivates the backend after a fault: `Deactivated`. A `Retry` error of the
    /// deactivation is tried again next cycle, [`MAX_CONSECUTIVE_RETRIES`] times; any other
    /// error, or one retry more, is fatal.
    fn deactivate_after_fault(&mut self) -> Result<(), BackendError> {
        if self.backend.lifecycle() != Lifecycle::Active {
            self.health.status = BackendStatus::Deactivated;
            return Ok(());
        }
        match self.backend.deactivate() {
            Ok(()) => {
                self.health.status = BackendStatus::Deactivated;
                Ok(())
            }
            Err(e) => {
                self.deactivate_attempts += 1;
                if e.severity == Severity::Retry
                    && self.deactivate_attempts <= MAX_CONSECUTIVE_RETRIES
                {
                    self.health.last_error = Some(e);
                    Ok(())
                } else {
                    Err(self.fail(e))
                }
            }
        }
    }
}

/// The joint state of `state` as sample `seq` stamped `now_ns`, with the acceleration last
/// commanded.
fn joint_state(seq: u64, now_ns: u64, state: &RobotState, out: &DriverOutput) -> JointState {
    let mut js = JointState {
        header: SampleHeader::origin(seq, now_ns),
        n_joints: 6,
        ..JointState::default()
    };
    js.position[..6].copy_from_slice(&state.q);
    js.velocity[..6].copy_from_slice(&state.dq);
    js.acceleration[..6].copy_from_slice(&out.ddq_cmd);
    js
}
