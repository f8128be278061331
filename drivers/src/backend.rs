//! Hardware backends, ros2_control style: a lifecycle (`configure`, `activate`,
//! `deactivate`, `on_error`) and a cyclic `read` → (driver step) → `write`.
//!
//! Lifecycle: `Unconfigured` →configure→ `Inactive` →activate→ `Active` →deactivate→
//! `Inactive`; `on_error` from any state returns to `Unconfigured`. `read` is allowed while
//! `Inactive` or `Active`, `write` only while `Active`.
//!
//! Backends: [`SimBackend`], a simulated robot (first-order velocity lag plus a command
//! delay), and [`MirrorBackend`], whose state is the last command.

use serde::{Deserialize, Serialize};

use crate::core::RobotHold;
use crate::N;

/// Measured joint state, filled by [`HardwareBackend::read`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotState {
    /// Joint positions, rad.
    pub q: [f64; N],
    /// Joint velocities, rad/s.
    pub dq: [f64; N],
    /// Why the robot takes no commands now, as its controller reports it (`None`: it
    /// does). A backend with nothing to report (the simulated robot) leaves it `None`.
    pub hold: Option<RobotHold>,
    /// The share of the commanded speed the robot runs at, when its controller scales it
    /// (a UR arm's speed slider or reduced mode: RTDE `speed_scaling`); `None` when the
    /// backend does not know of any.
    pub speed_scaling: Option<f64>,
}

/// One cycle's joint command, sent by [`HardwareBackend::write`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotCommand {
    /// Commanded positions, rad.
    pub q: [f64; N],
    /// Commanded velocities, rad/s.
    pub dq: [f64; N],
    /// Commanded accelerations, rad/s².
    pub ddq: [f64; N],
}

/// How bad a backend error is, i.e. what the caller should do about it.
///
/// What the driver does (`dapf_pipeline::DriverCycle`, docs/safety.md "Backend faults"):
/// a `Retry` holds for the cycle (no new command, the core not stepped on bad data) and a
/// run of more than `dapf_pipeline::MAX_CONSECUTIVE_RETRIES` failed cycles counts as a
/// `Deactivate`; a `Deactivate` runs the core's jerk-limited stop, then deactivates the
/// backend and commands nothing more; a `Fatal` calls `on_error`, and the driver process
/// exits non-zero for the supervisor to restart it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Severity {
    /// Transient: the next cycle may succeed.
    Retry,
    /// The backend must be deactivated (the robot is stopped); it may be activated again.
    Deactivate,
    /// Unrecoverable: call `on_error` and rebuild.
    Fatal,
}

/// Lifecycle state of a backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lifecycle {
    /// Not configured yet, or reset by `on_error`.
    Unconfigured,
    /// Configured; state can be read, commands are refused.
    Inactive,
    /// Reading and writing.
    Active,
}

/// The operation a backend was asked to perform.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendOp {
    /// `configure`
    Configure,
    /// `activate`
    Activate,
    /// `deactivate`
    Deactivate,
    /// `read`
    Read,
    /// `write`
    Write,
}

/// What went wrong in a backend.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BackendErrorKind {
    /// The operation is not allowed in the current lifecycle state.
    #[error("{op:?} is not allowed while {state:?}")]
    Lifecycle {
        /// The operation refused.
        op: BackendOp,
        /// The state the backend was in.
        state: Lifecycle,
    },
    /// A command value is NaN or infinite; the command was not applied.
    #[error("command {field}[{joint}] = {value} is not finite")]
    NonFiniteCommand {
        /// `q`, `dq` or `ddq`.
        field: &'static str,
        /// The joint, 0-based.
        joint: usize,
        /// The value found.
        value: f64,
    },
    /// The robot could not be reached, or did not answer in time (a lost or late packet,
    /// a dropped connection); the backend's severity says whether to retry.
    #[error("{op:?}: robot not reachable: {reason}")]
    Communication {
        /// The operation that failed.
        op: BackendOp,
        /// What the backend saw.
        reason: &'static str,
    },
    /// The robot could not be set up (at `configure`): what was tried and what failed,
    /// naming the configuration key (`driver.ur.host = 10.0.0.2: …`).
    #[error("{reason}")]
    Setup {
        /// What failed.
        reason: String,
    },
    /// The cycle time passed to `read` or `write` is negative or not finite.
    #[error("dt_s = {dt_s} must be finite and >= 0")]
    InvalidDt {
        /// The value passed.
        dt_s: f64,
    },
}

/// A backend error: what happened and how severe it is.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{kind} ({severity:?})")]
pub struct BackendError {
    /// What to do about it.
    pub severity: Severity,
    /// What happened.
    pub kind: BackendErrorKind,
}

/// A robot (real or simulated) the driver commands.
pub trait HardwareBackend {
    /// `Unconfigured` → `Inactive`.
    fn configure(&mut self) -> Result<(), BackendError>;
    /// `Inactive` → `Active`.
    fn activate(&mut self) -> Result<(), BackendError>;
    /// `Active` → `Inactive`.
    fn deactivate(&mut self) -> Result<(), BackendError>;
    /// Any state → `Unconfigured`, releasing whatever the backend holds.
    fn on_error(&mut self) -> Result<(), BackendError>;
    /// The current lifecycle state.
    fn lifecycle(&self) -> Lifecycle;
    /// Fills `state` with the joint state at `t_ns`, `dt_s` after the previous read.
    fn read(&mut self, t_ns: u64, dt_s: f64, state: &mut RobotState) -> Result<(), BackendError>;
    /// Sends one command; a non-finite value is rejected and nothing is applied.
    fn write(&mut self, t_ns: u64, dt_s: f64, cmd: &RobotCommand) -> Result<(), BackendError>;
}

fn lifecycle_error(op: BackendOp, state: Lifecycle) -> BackendError {
    BackendError {
        severity: Severity::Fatal,
        kind: BackendErrorKind::Lifecycle { op, state },
    }
}

fn check_dt(dt_s: f64) -> Result<(), BackendError> {
    if dt_s.is_finite() && dt_s >= 0.0 {
        Ok(())
    } else {
        Err(BackendError {
            severity: Severity::Retry,
            kind: BackendErrorKind::InvalidDt { dt_s },
        })
    }
}

fn check_command(cmd: &RobotCommand) -> Result<(), BackendError> {
    cmd.check_finite()
}

impl RobotCommand {
    /// `Ok` when every value is finite; otherwise the first non-finite one as a
    /// [`BackendErrorKind::NonFiniteCommand`] of severity [`Severity::Deactivate`] — the
    /// error a backend gives for it, so a caller can refuse the command before the write.
    /// Allocates nothing.
    ///
    /// # Errors
    /// The first non-finite value, in the order `q`, `dq`, `ddq`.
    pub fn check_finite(&self) -> Result<(), BackendError> {
        for (field, values) in [("q", &self.q), ("dq", &self.dq), ("ddq", &self.ddq)] {
            if let Some((joint, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(BackendError {
                    severity: Severity::Deactivate,
                    kind: BackendErrorKind::NonFiniteCommand {
                        field,
                        joint,
                        value,
                    },
                });
            }
        }
        Ok(())
    }
}

/// The shared lifecycle state machine of the backends in this crate.
#[derive(Clone, Copy, Debug)]
struct Machine(Lifecycle);

impl Machine {
    fn transition(&mut self, op: BackendOp) -> Result<(), BackendError> {
        let next = match (op, self.0) {
            (BackendOp::Configure, Lifecycle::Unconfigured) => Lifecycle::Inactive,
            (BackendOp::Activate, Lifecycle::Inactive) => Lifecycle::Active,
            (BackendOp::Deactivate, Lifecycle::Active) => Lifecycle::Inactive,
            (BackendOp::Read, Lifecycle::Inactive | Lifecycle::Active) => self.0,
            (BackendOp::Write, Lifecycle::Active) => self.0,
            (op, state) => return Err(lifecycle_error(op, state)),
        };
        self.0 = next;
        Ok(())
    }
}

/// Most cycles a [`SimBackend`] may delay commands.
pub const MAX_LATENCY_CYCLES: usize = 16;

/// The simulated robot, `[driver.sim]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Time constant of the first-order lag with which the joint velocity follows the
    /// command, s (0 = no lag).
    pub tau_s: f64,
    /// Extra delay, cycles, `<= 16`: the velocity written in cycle k drives the interval
    /// that ends at the read of cycle k + 1 + `latency_cycles`.
    pub latency_cycles: usize,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            tau_s: 0.01,
            latency_cycles: 1,
        }
    }
}

/// Why a `[driver.sim]` section is invalid.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimConfigError {
    /// `tau_s` is negative or not finite.
    #[error("driver.sim.tau_s = {0}: must be finite and >= 0")]
    Tau(f64),
    /// `latency_cycles` is above [`MAX_LATENCY_CYCLES`].
    #[error("driver.sim.latency_cycles = {0}: must be <= 16")]
    Latency(usize),
}

impl SimConfig {
    /// Checks both keys.
    pub fn validate(&self) -> Result<(), SimConfigError> {
        if !(self.tau_s.is_finite() && self.tau_s >= 0.0) {
            return Err(SimConfigError::Tau(self.tau_s));
        }
        if self.latency_cycles > MAX_LATENCY_CYCLES {
            return Err(SimConfigError::Latency(self.latency_cycles));
        }
        Ok(())
    }
}

/// A simulated robot: each joint's velocity follows the commanded velocity of
/// `latency_cycles` writes ago through a first-order lag `tau_s`; the position is its exact
/// integral. Deterministic; nothing allocates.
#[derive(Clone, Debug)]
pub struct SimBackend {
    machine: Machine,
    cfg: SimConfig,
    initial_q: [f64; N],
    state: RobotState,
    /// Commanded velocities of the last `latency_cycles + 1` writes (ring buffer).
    ring: [[f64; N]; MAX_LATENCY_CYCLES + 1],
    /// Slot of the most recent write.
    head: usize,
}

impl SimBackend {
    /// A robot at rest at `initial_q`.
    pub fn new(cfg: &SimConfig, initial_q: [f64; N]) -> Result<Self, SimConfigError> {
        cfg.validate()?;
        Ok(Self {
            machine: Machine(Lifecycle::Unconfigured),
            cfg: cfg.clone(),
            initial_q,
            state: RobotState {
                q: initial_q,
                dq: [0.0; N],
                hold: None,
                speed_scaling: None,
            },
            ring: [[0.0; N]; MAX_LATENCY_CYCLES + 1],
            head: 0,
        })
    }

    fn reset(&mut self) {
        self.state = RobotState {
            q: self.initial_q,
            dq: [0.0; N],
            hold: None,
            speed_scaling: None,
        };
        self.ring = [[0.0; N]; MAX_LATENCY_CYCLES + 1];
        self.head = 0;
    }
}

impl HardwareBackend for SimBackend {
    fn configure(&mut self) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Configure)?;
        self.reset();
        Ok(())
    }

    fn activate(&mut self) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Activate)
    }

    fn deactivate(&mut self) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Deactivate)?;
        // A deactivated robot holds still: no stale command acts after reactivation.
        self.ring = [[0.0; N]; MAX_LATENCY_CYCLES + 1];
        self.state.dq = [0.0; N];
        Ok(())
    }

    fn on_error(&mut self) -> Result<(), BackendError> {
        self.machine = Machine(Lifecycle::Unconfigured);
        self.reset();
        Ok(())
    }

    fn lifecycle(&self) -> Lifecycle {
        self.machine.0
    }

    fn read(&mut self, _t_ns: u64, dt_s: f64, state: &mut RobotState) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Read)?;
        check_dt(dt_s)?;
        let slots = MAX_LATENCY_CYCLES + 1;
        let u = self.ring[(self.head + slots - self.cfg.latency_cycles) % slots];
        // Exact solution of τ·v̇ = u − v over dt with u held constant.
        let (decay, gain) = if self.cfg.tau_s > 0.0 {
            let d = (-dt_s / self.cfg.tau_s).exp();
            (d, self.cfg.tau_s * (1.0 - d))
        } else {
            (0.0, 0.0)
        };
        for (j, &uj) in u.iter().enumerate() {
            let dv = self.state.dq[j] - uj;
            self.state.q[j] += uj * dt_s + dv * gain;
            self.state.dq[j] = uj + dv * decay;
        }
        *state = self.state;
        Ok(())
    }

    fn write(&mut self, _t_ns: u64, dt_s: f64, cmd: &RobotCommand) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Write)?;
        check_dt(dt_s)?;
        check_command(cmd)?;
        self.head = (self.head + 1) % (MAX_LATENCY_CYCLES + 1);
        self.ring[self.head] = cmd.dq;
        Ok(())
    }
}

/// A backend whose state is the last command (`q`, `dq`): the ideal robot. Runs every
/// backend-generic test and lets the driver run without a robot.
#[derive(Clone, Debug)]
pub struct MirrorBackend {
    machine: Machine,
    initial_q: [f64; N],
    state: RobotState,
}

impl MirrorBackend {
    /// A mirror at rest at `initial_q`.
    #[must_use]
    pub fn new(initial_q: [f64; N]) -> Self {
        Self {
            machine: Machine(Lifecycle::Unconfigured),
            initial_q,
            state: RobotState {
                q: initial_q,
                dq: [0.0; N],
                hold: None,
                speed_scaling: None,
            },
        }
    }
}

impl HardwareBackend for MirrorBackend {
    fn configure(&mut self) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Configure)?;
        self.state = RobotState {
            q: self.initial_q,
            dq: [0.0; N],
            hold: None,
            speed_scaling: None,
        };
        Ok(())
    }

    fn activate(&mut self) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Activate)
    }

    fn deactivate(&mut self) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Deactivate)?;
        self.state.dq = [0.0; N];
        Ok(())
    }

    fn on_error(&mut self) -> Result<(), BackendError> {
        self.machine = Machine(Lifecycle::Unconfigured);
        self.state = RobotState {
            q: self.initial_q,
            dq: [0.0; N],
            hold: None,
            speed_scaling: None,
        };
        Ok(())
    }

    fn lifecycle(&self) -> Lifecycle {
        self.machine.0
    }

    fn read(&mut self, _t_ns: u64, dt_s: f64, state: &mut RobotState) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Read)?;
        check_dt(dt_s)?;
        *state = self.state;
        Ok(())
    }

    fn write(&mut self, _t_ns: u64, dt_s: f64, cmd: &RobotCommand) -> Result<(), BackendError> {
        self.machine.transition(BackendOp::Write)?;
        check_dt(dt_s)?;
        check_command(cmd)?;
        self.state = RobotState {
            q: cmd.q,
            dq: cmd.dq,
            hold: None,
            speed_scaling: None,
        };
        Ok(())
    }
}
