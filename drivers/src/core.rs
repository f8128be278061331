//! The per-cycle control law of the driver: attractive PID on the task reference, the
//! APF's repulsion and velocity limits, and Ruckig's jerk-limited velocity interface.
//!
//! One [`DriverCore::step`] per control period `dt = 1/rate_hz`:
//!
//! 1. r = task.sample(τ): the reference at the core's own task time τ.
//! 2. e = q_ref − q_meas; ė = s·q̇_ref − q̇_meas (the derivative of the time-scaled
//!    reference, so no differencing of noisy measurements).
//! 3. q̇_att = s·q̇_ref + Kp·e + Ki·∫e + Kd·ė (§5.2.6: "the attractive joint velocity ...
//!    goes through a PID controller to track the precomputed trajectory"), with ∫e clamped
//!    to ±`integral_limit_rad` and frozen while the output saturates in e's direction
//!    (anti-windup). The PID part is capped per joint at the speed from which a stop within
//!    |e| at half the acceleration/jerk limits is possible (a departure: a linear P term
//!    through the jerk-limited stage below overshoots and oscillates on large errors).
//! 4. q̇_t = clamp(q̇_att, q̇⁻, q̇⁺) + q̇_rep (eq. 5.16 and 6.3, limited as eq. 5.8 / 6.1;
//!    a departure from clamping the sum: the APF's limits keep the attraction back to the
//!    reference from driving the arm towards the obstacle, while the repulsion, which moves
//!    the threatened points away by construction, is not cut by them — with the sum
//!    clamped, the attraction cancels the repulsion and a held arm yields only
//!    |q̇_rep|/Kp), then to ±`velocity_limit_rad_s`, then a joint-position guard (a departure: the
//!    thesis leaves the position limits to Ruckig) that lowers the speed towards a joint
//!    limit to what can still stop before it. Outside repulsion the attraction is also
//!    clamped to ± the task's planned speed `driver.speed_scale` ×
//!    [`Task::planned_speed_rad_s`] (issue 18): catching up never drives a joint faster
//!    than the task was planned at. While some joint is repelled the attraction keeps its
//!    strength (it holds the arm against the push, within the APF's limits; held to the
//!    planned speed, it let the DLS-APF's repulsion push the arm through the wrist
//!    singular set in 40 of the 100 `random` runs instead of 15).
//! 5. Ruckig's velocity interface, from the previous *commanded* state (q, q̇, q̈) to q̇_t
//!    with the jerk and acceleration limits (§5.2.6, §6.2.2), each joint time-optimal on
//!    its own (no time synchronisation, so a small correction on one joint is not slowed
//!    by a large one on another), gives the command at t + dt. The target acceleration is
//!    the reference's feed-forward s²·q̈_ref + ṡ·q̇_ref, clamped to the speed envelope below.
//! 6. The trajectory supervisor (thesis §9.3's first future work; a departure: the thesis's
//!    MoveIt executes its trajectory open loop in time). τ advances by dt·s, and the rate s
//!    follows what the robot is allowed to do: its target is `speed_scale`·g(|e|)·α, where
//!    g = 1 for |e| ≤ p/2, 0 for |e| ≥ p and linear between (p = `pause_error_rad`: the
//!    timeline waits while the APF holds the arm off the path), and α ∈ [0, 1] is the share
//!    of the time-scaled feed-forward `speed_scale`·q̇_ref that the attraction's bounds of
//!    step 4 allow (the APF's limits, the scene-unknown slow-down: the reference slows with
//!    them instead of running away from an arm that cannot follow). s moves to its target
//!    through a one-dimensional Ruckig velocity profile, with the rate acceleration and
//!    jerk that keep every joint's ṡ·q̇_ref within its acceleration and jerk limits — half
//!    the acceleration limit when rising, so the arm has room to follow; the full limit
//!    when falling, as fast as the arm brakes along the path. While the driver brakes to a
//!    stop the rate falls the same way, so the arm stops on its reference; at rest it is 0.
//! 7. Re-join (issue 18). When the commanded state lies more than
//!    `task.replan_error_rad` from the reference (a repulsion pushed it off, or it braked
//!    away from it) and no repulsion acts, the core plans a time-optimal, jerk-limited,
//!    time-synchronised segment (Ruckig's position interface) from the commanded state to
//!    a point of the path ahead, arriving with the reference's velocity and acceleration
//!    at `speed_scale`, within the attraction's bounds of step 4 — so at no more than the
//!    planned speed — instead of the PID closing the gap. The point lies on the current
//!    move (never past its waypoint, never into the next dwell), from the one nearest to
//!    the commanded position up to 1 s of task time beyond it; of 9 candidates it takes the
//!    one that costs the task least time (segment duration less task time covered). While
//!    the segment runs, its samples are the command and τ moves linearly to the target
//!    point; it ends there with s = `speed_scale`. A repulsion, a velocity outside the
//!    cycle's bounds (the APF's limits fell) or a stop drops it, and the velocity interface
//!    takes over from the commanded state; when the bounds rise well above those it was
//!    planned within, it is planned again.
//!
//! Speed limits (issue 10 item 7; DESIGN "Dynamics": q̇_t clamped to [q̇⁻, q̇⁺], then a
//! jerk-limited generator "with the robot's joint limits"). Ruckig's velocity interface has
//! no velocity limit: from a state (v, a) its velocity still moves by a²/2J while the
//! acceleration is braked to zero, and on the way to a target (v_t, a_t) it passes
//! v_t + a_t²/2J (a_t < 0, reached from below) or v_t − a_t²/2J (a_t > 0, from above),
//! whatever the sign of a_t — the old check v_t + a_t|a_t|/2J missed the first; after
//! reaching the target within the cycle it keeps a_t for the rest of the cycle. So with
//! Φ = v + max(a, 0)²/2J and Ψ = v − min(a, 0)²/2J (the velocities at which braking the
//! current acceleration at full jerk ends), the core keeps the invariant
//! −v_lim ≤ Ψ ≤ v ≤ Φ ≤ v_lim at the end of every cycle, v_lim = `velocity_limit_rad_s`:
//! - q̇_t ∈ [lo, hi] ⊆ [−v_lim, v_lim], where lo/hi are the APF limits, the robot limit
//!   and the joint-position guard;
//! - a_t lies in the two-sided acceleration envelope at q̇_t (the issue's
//!   min(A, √(2J(v_lim − v))), with one cycle's look-ahead for the constant-a_t tail):
//!   a_t²/2J + max(a_t, 0)·dt ≤ hi − q̇_t and a_t²/2J + max(−a_t, 0)·dt ≤ q̇_t − lo
//!   (`accel_envelope`). A limited target (q̇_t = hi or lo) therefore gets a_t = 0, and so
//!   does a target on the single jerk phase from the current state, which Ruckig's
//!   velocity step 1 can fail to plan through rounding (`on_one_jerk_phase`).
//!
//! Then every velocity Ruckig's profile passes during the cycle is at most
//! max(Φ, q̇_t + a_t²/2J, q̇_t + a_t·dt) ≤ max(Φ, hi) (and symmetrically at least
//! min(Ψ, lo)), and the new state satisfies the invariant again: by induction from rest,
//! |q̇_cmd| ≤ v_lim in every cycle, jerk-limited, whatever the APF sends. The envelope
//! bounds the target acceleration, not Ruckig's acceleration limit (a departure from the
//! issue's wording): a per-cycle acceleration limit evaluated at the current v lags one
//! cycle and overshoots by about a·dt, while the time-optimal profile to a target inside
//! the envelope needs no limit of its own. The task reference keeps `task.reference_margin`
//! of every limit free (see [`crate::task`]), so the envelope and the clamp rarely bite
//! while tracking.
//!
//! APF limits (policy): q̇⁻/q̇⁺ may jump or flicker from one command to the next. They are
//! respected exactly in every cycle that starts from a state that can respect them
//! (Ψ ≥ q̇⁻ and Φ ≤ q̇⁺). A limit that drops faster than the jerk and acceleration limits
//! allow is met by Ruckig's time-optimal jerk-limited brake towards it — the speed rises by
//! at most a²/2J while the acceleration is braked, then falls at up to the acceleration
//! limit — so the jumps are rate-limited where they act, on the commanded velocity, never
//! by the robot exceeding its own limit; a limit that rises again is followed the same way.
//! The limits themselves are not filtered: a filtered limit would only obey a drop later.
//!
//! Safety (DESIGN "Safety behaviour"): an APF command that is missing, not finite, out of
//! range (q̇⁻ > 0, q̇⁺ < 0) or older than `apf_timeout_ms` makes the target velocity 0 through
//! the same Ruckig call — a jerk-limited stop — while the timeline brakes with it (step 6):
//! [`DriveMode::Stopping`], then [`DriveMode::Stopped`] once the commanded velocity is 0,
//! with τ frozen. A robot that takes no commands ([`DriverInput::robot_hold`]: a protective
//! or emergency stop, no program running) stops the commanded state the same way
//! ([`StopReason::Robot`]). A fresh command resumes tracking with a reset integrator; the rate rises
//! from 0 as in step 6, and an arm that ended up off its reference re-joins it (step 7).
//! [`DriverCore::request_stop`] stops the same way for good. A non-finite measurement or
//! result, or a Ruckig failure, holds the last finite commanded position with zero velocity
//! and reports [`DriveMode::Fault`] for good.

use rsruckig::prelude::*;

use crate::config::{DriverConfig, DriverConfigError};
use crate::task::{Task, TaskPoint};
use crate::N;

/// The APF's contribution to one cycle (from `dapf_ipc_types::ApfCommand`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ApfTerms {
    /// When the command was computed, ns (same clock as [`DriverInput::t_ns`]).
    pub stamp_ns: u64,
    /// Repulsive joint velocity q̇_rep, rad/s (eq. 6.3).
    pub q_dot_rep: [f64; N],
    /// Lower velocity limit q̇⁻ (≤ 0), rad/s (eq. 5.8, 6.1).
    pub q_dot_min: [f64; N],
    /// Upper velocity limit q̇⁺ (≥ 0), rad/s.
    pub q_dot_max: [f64; N],
}

/// Inputs of one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DriverInput {
    /// Time of this cycle, ns.
    pub t_ns: u64,
    /// Measured joint positions, rad.
    pub measured_q: [f64; N],
    /// Measured joint velocities, rad/s.
    pub measured_dq: [f64; N],
    /// The latest APF command, if any was ever received.
    pub apf: Option<ApfTerms>,
    /// Why the robot itself takes no commands now (read from the hardware, e.g. a UR
    /// arm's protective stop); `None` when it does. While it is set the core stops as for
    /// a missing command and resumes once it clears.
    pub robot_hold: Option<RobotHold>,
}

/// Why the robot does not take commands, as its controller reports it
/// ([`crate::RobotState::hold`]). The driver stops its own commands (a jerk-limited stop of
/// the commanded state, [`StopReason::Robot`]) and resumes only once the robot is ready
/// again.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotHold {
    /// A protective stop (UR safety mode 3); cleared by unlocking it.
    ProtectiveStop,
    /// An emergency stop (UR safety modes 6, 7).
    EmergencyStop,
    /// A safeguard stop (UR safety modes 5, 12, 13).
    SafeguardStop,
    /// Any other safety state that is not normal or reduced (recovery, violation, fault).
    SafetyFault,
    /// The arm is not powered on with its brakes released (UR robot mode not RUNNING).
    NotRunning,
    /// The controller does not run the program that takes the driver's commands.
    ProgramNotRunning,
    /// The controller's state stream stopped: the state is not current.
    StateStale,
}

impl RobotHold {
    /// A one-line description, for logs and the heartbeat (no allocation).
    #[must_use]
    pub const fn describe(self) -> &'static str {
        match self {
            Self::ProtectiveStop => {
                "robot in protective stop; commands held until it is unlocked"
            }
            Self::EmergencyStop => "robot in emergency stop; commands held until it is released",
            Self::SafeguardStop => {
                "robot in safeguard stop; commands held until the safeguard is reset"
            }
            Self::SafetyFault => {
                "robot safety system not normal (recovery, violation or fault); commands held"
            }
            Self::NotRunning => {
                "robot arm not running (power off, idle or brakes engaged); commands held"
            }
            Self::ProgramNotRunning => {
                "robot program not running (waiting for the control script to connect); commands held"
            }
            Self::StateStale => "robot state stream lost; commands held until it is back",
        }
    }
}

/// Why the driver stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// No APF command has arrived.
    NoCommand,
    /// The latest APF command is older than `apf_timeout_ms`.
    StaleCommand,
    /// The latest APF command holds non-finite or out-of-range values.
    InvalidCommand,
    /// [`DriverCore::request_stop`] (SIGTERM): never resumes.
    Shutdown,
    /// The robot takes no commands ([`DriverInput::robot_hold`]).
    Robot(RobotHold),
}

/// Why the driver faulted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultReason {
    /// The measured joint state holds NaN or infinity.
    NonFiniteMeasurement,
    /// The control law produced a non-finite value.
    NonFiniteResult,
    /// Ruckig could not compute the velocity trajectory.
    Trajectory,
}

/// What the driver is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveMode {
    /// Following the task with the APF's terms.
    Tracking,
    /// Braking to rest (jerk-limited).
    Stopping(StopReason),
    /// At rest.
    Stopped(StopReason),
    /// Holding the last finite commanded position with zero velocity, for good.
    Fault(FaultReason),
}

/// Outputs of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriverOutput {
    /// Commanded positions at t + dt, rad.
    pub q_cmd: [f64; N],
    /// Commanded velocities at t + dt, rad/s.
    pub dq_cmd: [f64; N],
    /// Commanded accelerations at t + dt, rad/s².
    pub ddq_cmd: [f64; N],
    /// The velocity Ruckig was asked to reach, q̇_t, rad/s.
    pub dq_target: [f64; N],
    /// e = q_ref − q_meas, rad.
    pub tracking_error: [f64; N],
    /// s: rate at which the task timeline advanced this cycle.
    pub time_scale: f64,
    /// Whether this cycle's command came from a re-join segment (module docs, step 7).
    pub rejoining: bool,
    /// Task time τ after this cycle, s.
    pub task_time_s: f64,
    /// Completed task loops at τ.
    pub loop_index: u64,
    /// The mode after this cycle.
    pub mode: DriveMode,
}

impl Default for DriverOutput {
    fn default() -> Self {
        Self {
            q_cmd: [0.0; N],
            dq_cmd: [0.0; N],
            ddq_cmd: [0.0; N],
            dq_target: [0.0; N],
            tracking_error: [0.0; N],
            time_scale: 0.0,
            rejoining: false,
            task_time_s: 0.0,
            loop_index: 0,
            mode: DriveMode::Stopped(StopReason::NoCommand),
        }
    }
}

/// Why a [`DriverCore`] cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DriverBuildError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] DriverConfigError),
    /// The initial configuration is not finite or outside the joint limits.
    #[error("initial q[{joint}] = {value} is not within the joint limits [{lower}, {upper}]")]
    InitialQ {
        /// The joint, 0-based.
        joint: usize,
        /// The value.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
}

/// Commanded velocity below which a stopping arm counts as at rest, rad/s (and rad/s²).
const REST_EPS: f64 = 1e-9;

/// Distance kept from a joint limit by the joint-position guard, rad.
const GUARD_MARGIN_RAD: f64 = 1e-3;

/// Largest speed, from rest acceleration, from which a jerk-limited stop fits in `d`:
/// the inverse of d(v) = v·(v/a + a/j)/2 for v ≥ a²/j and d(v) = v·sqrt(v/j) below.
fn stop_speed(d: f64, a: f64, j: f64) -> f64 {
    if d <= 0.0 {
        return 0.0;
    }
    if d >= a * a * a / (j * j) {
        let c = a * a / (2.0 * j);
        -c + (c * c + 2.0 * a * d).sqrt()
    } else {
        (d * j.sqrt()).powf(2.0 / 3.0)
    }
}

/// Largest acceleration a ≥ 0 towards a velocity bound `room` away (room = hi − v_t for
/// a > 0, v_t − lo for a < 0) that can be held for one more cycle `dt` and then braked at
/// jerk `j` without passing the bound: the root of a²/2j + a·dt = room, written without
/// cancellation (the issue's √(2J(v_lim − v)) for dt → 0).
fn accel_envelope(room: f64, dt: f64, j: f64) -> f64 {
    if room > 0.0 {
        2.0 * room / ((dt * dt + 2.0 * room / j).sqrt() + dt)
    } else {
        0.0
    }
}

/// Whether the target (v_t, a_t) lies on the single jerk phase from (v0, a0), to within
/// `ONE_PHASE_TOL_RAD_S`. Ruckig's velocity step 1 has no tolerance for a zero-length
/// phase: for such a target (e.g. state and target both on the envelope's boundary) both
/// candidate profiles can round to a duration below zero and the calculation fails
/// (seen in the flickering-limits test). The core then targets (v_t, 0) instead, which
/// lies inside the envelope too.
fn on_one_jerk_phase(v0: f64, a0: f64, v_t: f64, a_t: f64, j: f64) -> bool {
    if a_t == 0.0 || a_t == a0 {
        return false;
    }
    let jerk = if a_t > a0 { j } else { -j };
    (v_t - v0 - (a_t * a_t - a0 * a0) / (2.0 * jerk)).abs() <= ONE_PHASE_TOL_RAD_S
}

/// See [`on_one_jerk_phase`], rad/s.
const ONE_PHASE_TOL_RAD_S: f64 = 1e-9;

/// The driver's control law (see the module docs). Allocates only in [`DriverCore::new`].
#[derive(Debug)]
pub struct DriverCore {
    cfg: DriverConfig,
    dt_s: f64,
    limits: [(f64, f64); N],
    otg: Ruckig<N, ThrowErrorHandler>,
    input: InputParameter<N>,
    traj: Trajectory<N>,
    q: [f64; N],
    dq: [f64; N],
    ddq: [f64; N],
    integral: [f64; N],
    task_time_s: f64,
    /// s and ds/dt of the last cycle: the timeline's rate moves towards its target
    /// through `rate_otg`, jerk-limited.
    rate: f64,
    rate_dot: f64,
    rate_otg: Ruckig<1, ThrowErrorHandler>,
    rate_input: InputParameter<1>,
    rate_traj: Trajectory<1>,
    rejoin: Option<Rejoin>,
    /// Cycles left before a re-join may be planned again after one failed or was cut off.
    rejoin_backoff: u32,
    rejoin_otg: Ruckig<N, ThrowErrorHandler>,
    rejoin_input: InputParameter<N>,
    rejoin_traj: Trajectory<N>,
    mode: DriveMode,
    shutdown: bool,
}

/// A re-join segment in progress (module docs, step 7).
#[derive(Clone, Copy, Debug)]
struct Rejoin {
    /// Time into the segment reached so far, s.
    elapsed_s: f64,
    /// The segment's duration, s.
    duration_s: f64,
    /// Task time when the segment was planned, s.
    from_tau_s: f64,
    /// Task time of the path point the segment ends on, s.
    to_tau_s: f64,
    /// The attraction's bounds it was planned within, rad/s.
    att_lo: [f64; N],
    att_hi: [f64; N],
}

impl Rejoin {
    /// Whether `bounds` allow clearly more than the segment was planned within (the APF's
    /// limits rose since): then a new segment gets there sooner.
    fn outgrown(&self, bounds: &[Bounds; N]) -> bool {
        (0..N).any(|j| {
            bounds[j].att_hi > REJOIN_REPLAN_GROWTH * self.att_hi[j] + REJOIN_REPLAN_MARGIN_RAD_S
                || bounds[j].att_lo
                    < REJOIN_REPLAN_GROWTH * self.att_lo[j] - REJOIN_REPLAN_MARGIN_RAD_S
        })
    }
}

/// A re-join segment is planned again once the attraction's bounds exceed the ones it was
/// planned within by this factor plus [`REJOIN_REPLAN_MARGIN_RAD_S`].
const REJOIN_REPLAN_GROWTH: f64 = 1.2;

/// See [`REJOIN_REPLAN_GROWTH`], rad/s.
const REJOIN_REPLAN_MARGIN_RAD_S: f64 = 0.01;

/// Cycles between two re-join attempts after one failed or was cut off.
const REJOIN_BACKOFF_CYCLES: u32 = 10;

/// Tolerance of the per-cycle check that a re-join segment's state respects the cycle's
/// bounds, rad/s.
const REJOIN_TOL_RAD_S: f64 = 1e-9;

/// The per-joint velocity bounds of one tracking cycle (module docs, steps 4 and 6).
#[derive(Clone, Copy, Debug)]
struct Bounds {
    /// The attraction's bounds: the APF limits within ± the planned speed, rad/s.
    att_lo: f64,
    att_hi: f64,
    /// The target's bounds: the attraction's plus the repulsion, within the robot limit and
    /// the joint-position guard, rad/s.
    lo: f64,
    hi: f64,
}

impl DriverCore {
    /// A core at rest at `initial_q` (commanded state = `initial_q`, zero velocity and
    /// acceleration), task time 0, mode `Stopped(NoCommand)` until a command arrives.
    pub fn new(
        cfg: &DriverConfig,
        task: &Task,
        initial_q: [f64; N],
    ) -> Result<Self, DriverBuildError> {
        cfg.validate()?;
        let limits = *task.joint_limits();
        for j in 0..N {
            let (lower, upper) = limits[j];
            if !(initial_q[j] >= lower && initial_q[j] <= upper) {
                return Err(DriverBuildError::InitialQ {
                    joint: j,
                    value: initial_q[j],
                    lower,
                    upper,
                });
            }
        }
        let dt_s = cfg.dt_s();
        let mut input = InputParameter::<N>::new(None);
        input.control_interface = ControlInterface::Velocity;
        input.synchronization = Synchronization::None;
        let mut rate_input = InputParameter::<1>::new(None);
        rate_input.control_interface = ControlInterface::Velocity;
        let mut rejoin_input = InputParameter::<N>::new(None);
        rejoin_input.control_interface = ControlInterface::Position;
        rejoin_input.synchronization = Synchronization::Time;
        let mut core = Self {
            cfg: cfg.clone(),
            dt_s,
            limits,
            otg: Ruckig::new(None, dt_s),
            input,
            traj: Trajectory::new(None),
            q: initial_q,
            dq: [0.0; N],
            ddq: [0.0; N],
            integral: [0.0; N],
            task_time_s: 0.0,
            rate: 0.0,
            rate_dot: 0.0,
            rate_otg: Ruckig::new(None, dt_s),
            rate_input,
            rate_traj: Trajectory::new(None),
            rejoin: None,
            rejoin_backoff: 0,
            rejoin_otg: Ruckig::new(None, dt_s),
            rejoin_input,
            rejoin_traj: Trajectory::new(None),
            mode: DriveMode::Stopped(StopReason::NoCommand),
            shutdown: false,
        };
        core.set_limits();
        Ok(core)
    }

    fn set_limits(&mut self) {
        for j in 0..N {
            self.input.max_velocity[j] = self.cfg.velocity_limit_rad_s[j];
            self.input.max_acceleration[j] = self.cfg.acceleration_limit_rad_s2[j];
            self.input.max_jerk[j] = self.cfg.jerk_limit_rad_s3[j];
            self.rejoin_input.max_acceleration[j] = self.cfg.acceleration_limit_rad_s2[j];
            self.rejoin_input.max_jerk[j] = self.cfg.jerk_limit_rad_s3[j];
        }
    }

    /// Applies the live keys of `cfg` (gains, integral limit, pause error, speed scale)
    /// without a reset; structural keys are ignored.
    pub fn apply_config(&mut self, cfg: &DriverConfig) -> Result<(), DriverConfigError> {
        self.cfg.apply_live(cfg)
    }

    /// The configuration in use.
    #[must_use]
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// Controlled stop for good (SIGTERM): the next steps brake to rest and never resume.
    pub fn request_stop(&mut self) {
        self.shutdown = true;
    }

    /// Whether the commanded motion is at rest for now (`Stopped`) or for good (`Fault`).
    #[must_use]
    pub fn is_stopped(&self) -> bool {
        matches!(self.mode, DriveMode::Stopped(_) | DriveMode::Fault(_))
    }

    /// The current mode.
    #[must_use]
    pub fn mode(&self) -> DriveMode {
        self.mode
    }

    /// Why the APF terms cannot be used this cycle, if they cannot.
    fn command_problem(&self, input: &DriverInput) -> Option<StopReason> {
        if let Some(hold) = input.robot_hold {
            return Some(StopReason::Robot(hold));
        }
        let Some(apf) = input.apf else {
            return Some(StopReason::NoCommand);
        };
        for j in 0..N {
            let (rep, lo, hi) = (apf.q_dot_rep[j], apf.q_dot_min[j], apf.q_dot_max[j]);
            if !(rep.is_finite() && lo.is_finite() && hi.is_finite()) || lo > 0.0 || hi < 0.0 {
                return Some(StopReason::InvalidCommand);
            }
        }
        let age_ns = input.t_ns.saturating_sub(apf.stamp_ns) as f64;
        if age_ns > self.cfg.apf_timeout_ms * 1e6 {
            return Some(StopReason::StaleCommand);
        }
        None
    }

    fn fault(&mut self, reason: FaultReason, out: &mut DriverOutput) {
        self.mode = DriveMode::Fault(reason);
        self.dq = [0.0; N];
        self.ddq = [0.0; N];
        out.q_cmd = self.q;
        out.dq_cmd = [0.0; N];
        out.ddq_cmd = [0.0; N];
        out.dq_target = [0.0; N];
        out.time_scale = 0.0;
        out.rejoining = false;
        out.task_time_s = self.task_time_s;
        out.mode = self.mode;
    }

    /// One control cycle (see the module docs). Allocates nothing; `out` is always finite.
    pub fn step(&mut self, task: &Task, input: &DriverInput, out: &mut DriverOutput) {
        if let DriveMode::Fault(reason) = self.mode {
            self.fault(reason, out);
            return;
        }
        let measured_ok = input
            .measured_q
            .iter()
            .chain(&input.measured_dq)
            .all(|v| v.is_finite());
        if !measured_ok {
            self.fault(FaultReason::NonFiniteMeasurement, out);
            return;
        }

        // Mode transitions (DESIGN "Safety behaviour").
        let problem = if self.shutdown {
            Some(StopReason::Shutdown)
        } else {
            self.command_problem(input)
        };
        self.mode = match (self.mode, problem) {
            (DriveMode::Tracking, Some(r)) => DriveMode::Stopping(r),
            (DriveMode::Stopping(_), Some(r)) => DriveMode::Stopping(r),
            (DriveMode::Stopped(_), Some(r)) => DriveMode::Stopped(r),
            (DriveMode::Stopping(_) | DriveMode::Stopped(_), None) => {
                self.integral = [0.0; N];
                DriveMode::Tracking
            }
            (mode, None) => mode,
            (DriveMode::Fault(r), _) => DriveMode::Fault(r),
        };

        let r = task.sample(self.task_time_s);
        let (mut err_sq, mut dev_sq) = (0.0, 0.0);
        for j in 0..N {
            out.tracking_error[j] = r.q[j] - input.measured_q[j];
            err_sq += out.tracking_error[j] * out.tracking_error[j];
            dev_sq += (r.q[j] - self.q[j]).powi(2);
        }
        let mut target = [0.0; N];
        let mut target_acc = [0.0; N];
        let mut s;
        let mut segment = None;
        self.rejoin_backoff = self.rejoin_backoff.saturating_sub(1);
        if self.mode == DriveMode::Tracking {
            let apf = input.apf.unwrap_or_default();
            let repelled = apf.q_dot_rep.iter().any(|v| *v != 0.0);
            let bounds: [Bounds; N] = std::array::from_fn(|j| self.bounds(j, task, &apf, repelled));
            // Step 7: re-join the path after a large deviation of the commanded state, once
            // the repulsion has let go.
            if repelled {
                self.rejoin = None;
            } else if self.rejoin.is_some_and(|rj| rj.outgrown(&bounds)) {
                self.rejoin = None;
                self.rejoin_backoff = 0;
            }
            if self.rejoin.is_none()
                && !repelled
                && self.rejoin_backoff == 0
                && dev_sq.sqrt() > task.replan_error_rad()
            {
                self.rejoin = self.plan_rejoin(task, &bounds);
                if self.rejoin.is_none() {
                    self.rejoin_backoff = REJOIN_BACKOFF_CYCLES;
                }
            }
            if let Some(rejoin) = self.rejoin {
                segment = self.follow_rejoin(rejoin, &bounds);
            }
            if let Some((next, tau)) = segment {
                target = next.dq;
                s = (tau - self.task_time_s) / self.dt_s;
                self.rate_dot = 0.0;
            } else {
                s = self.track(
                    input,
                    &r,
                    err_sq.sqrt(),
                    &bounds,
                    &mut target,
                    &mut target_acc,
                );
            }
        } else {
            self.rejoin = None;
            // Braking to a stop, the reference slows with the arm (as fast as the arm can
            // brake along the path); at rest, it waits.
            s = if matches!(self.mode, DriveMode::Stopping(_)) {
                self.advance_rate(&r, 0.0)
            } else {
                self.rate_dot = 0.0;
                0.0
            };
        }
        // A completed re-join arrives with the reference's velocity at full rate.
        self.rate = if segment.is_some() && self.rejoin.is_none() {
            self.cfg.speed_scale
        } else {
            s
        };

        if let Some((next, tau)) = segment {
            // The re-join segment is itself a jerk-limited trajectory from the commanded
            // state: its next sample is the command.
            self.q = next.q;
            self.dq = next.dq;
            self.ddq = next.ddq;
            self.task_time_s = tau;
        } else {
            // Ruckig velocity interface from the previous commanded state (§5.2.6, §6.2.2).
            self.input.current_position.copy_from_slice(&self.q);
            self.input.current_velocity.copy_from_slice(&self.dq);
            self.input.current_acceleration.copy_from_slice(&self.ddq);
            self.input.target_velocity.copy_from_slice(&target);
            self.input.target_acceleration.copy_from_slice(&target_acc);
            if self.otg.calculate(&self.input, &mut self.traj).is_err() {
                self.fault(FaultReason::Trajectory, out);
                return;
            }
            let Setpoint {
                q: p,
                dq: v,
                ddq: a,
            } = sample_at(&self.traj, self.dt_s);
            if !p
                .iter()
                .chain(v.iter())
                .chain(a.iter())
                .all(|x| x.is_finite())
            {
                self.fault(FaultReason::NonFiniteResult, out);
                return;
            }
            self.q = p;
            self.dq = v;
            self.ddq = a;
            self.task_time_s += self.dt_s * s;
        }

        if let DriveMode::Stopping(reason) = self.mode {
            let rest = self.dq.iter().chain(&self.ddq).all(|x| x.abs() <= REST_EPS);
            if rest {
                self.dq = [0.0; N];
                self.ddq = [0.0; N];
                self.mode = DriveMode::Stopped(reason);
                // At rest the timeline waits.
                (s, self.rate, self.rate_dot) = (0.0, 0.0, 0.0);
            }
        }

        out.q_cmd = self.q;
        out.dq_cmd = self.dq;
        out.ddq_cmd = self.ddq;
        out.dq_target = target;
        out.time_scale = s;
        out.rejoining = segment.is_some();
        out.task_time_s = self.task_time_s;
        out.loop_index = (self.task_time_s / task.loop_duration_s()).floor() as u64;
        out.mode = self.mode;
    }

    /// Joint `j`'s velocity bounds this cycle (module docs, step 4); `repelled`: some
    /// joint's repulsion is non-zero, and the attraction is not held to the planned speed.
    fn bounds(&self, j: usize, task: &Task, apf: &ApfTerms, repelled: bool) -> Bounds {
        let planned = if repelled {
            f64::INFINITY
        } else {
            self.cfg.speed_scale * task.planned_speed_rad_s()[j]
        };
        let rep = apf.q_dot_rep[j];
        let (a, jk) = (
            self.cfg.acceleration_limit_rad_s2[j],
            self.cfg.jerk_limit_rad_s3[j],
        );
        let att_hi = apf.q_dot_max[j].min(planned);
        let att_lo = apf.q_dot_min[j].max(-planned);
        let vmax = self.cfg.velocity_limit_rad_s[j];
        // Joint-position guard: no faster towards a limit than a stop at half the limits
        // allows, from where the arm will be once the current velocity and acceleration
        // have been braked.
        let lead = self.dq[j].abs() * (2.0 * self.dt_s + self.ddq[j].abs() / jk) + GUARD_MARGIN_RAD;
        let (lower, upper) = self.limits[j];
        Bounds {
            att_lo,
            att_hi,
            hi: (att_hi + rep.max(0.0)).min(vmax).min(stop_speed(
                upper - self.q[j] - lead,
                0.5 * a,
                0.5 * jk,
            )),
            lo: (att_lo + rep.min(0.0)).max(-vmax).max(-stop_speed(
                self.q[j] - lower - lead,
                0.5 * a,
                0.5 * jk,
            )),
        }
    }

    /// Steps 1–6 of a tracking cycle on the velocity interface: fills the target velocity
    /// and acceleration, returns the timeline's rate s.
    fn track(
        &mut self,
        input: &DriverInput,
        r: &TaskPoint,
        err: f64,
        bounds: &[Bounds; N],
        target: &mut [f64; N],
        target_acc: &mut [f64; N],
    ) -> f64 {
        let apf = input.apf.unwrap_or_default();
        // Step 6, the trajectory supervisor: s follows what the robot is allowed to do.
        // g(|e|) pauses the timeline while the arm is held off the path; α is the share of
        // the time-scaled feed-forward that the attraction's bounds allow, so the reference
        // slows with the APF's limits (scene unknown, proximity, singularity) instead of
        // running away from an arm that cannot follow it.
        let p = self.cfg.pause_error_rad;
        let g = ((p - err) / (0.5 * p)).clamp(0.0, 1.0);
        let mut alpha = 1.0f64;
        for (b, dq) in bounds.iter().zip(&r.dq) {
            let v_ref = self.cfg.speed_scale * dq;
            if v_ref > 0.0 {
                alpha = alpha.min(b.att_hi.min(b.hi) / v_ref);
            } else if v_ref < 0.0 {
                alpha = alpha.min(b.att_lo.max(b.lo) / v_ref);
            }
        }
        let s = self.advance_rate(r, self.cfg.speed_scale * g * alpha.clamp(0.0, 1.0));
        let s_dot = self.rate_dot;
        for j in 0..N {
            let b = &bounds[j];
            let e = r.q[j] - input.measured_q[j];
            let ff = s * r.dq[j];
            let de = ff - input.measured_dq[j];
            let (a, jk) = (
                self.cfg.acceleration_limit_rad_s2[j],
                self.cfg.jerk_limit_rad_s3[j],
            );
            // PID on the tracking error, no faster than a stop within |e| at half the limits
            // allows (a departure: a linear P term through the jerk-limited Ruckig stage
            // overshoots and oscillates on large errors).
            let pid = self.cfg.kp[j] * e + self.cfg.ki[j] * self.integral[j] + self.cfg.kd[j] * de;
            let cap = stop_speed(e.abs(), 0.5 * a, 0.5 * jk);
            // q̇_att: feed-forward plus PID (§5.2.6).
            let att = ff + pid.clamp(-cap, cap);
            // eq. 5.16 / 6.3: q̇_t = q̇_att + q̇_rep, limited by eq. 5.8 / 6.1 — the limits
            // (and the planned speed) bound the attraction, the repulsion comes on top.
            let rep = apf.q_dot_rep[j];
            let att_limited = att.clamp(b.att_lo, b.att_hi);
            let sum = att_limited + rep;
            let v = sum.min(b.hi).max(b.lo);
            // Anti-windup: integrate only while not saturated in e's direction.
            let saturated = (sum - v) * e > 0.0 || (att - att_limited) * e > 0.0 || pid.abs() > cap;
            if !saturated {
                let lim = self.cfg.integral_limit_rad[j];
                self.integral[j] = (self.integral[j] + e * self.dt_s).clamp(-lim, lim);
            }
            target[j] = v;
            // Feed-forward acceleration of the time-scaled reference (d²q/dt² = s²·q'' +
            // ṡ·q'), clamped to the two-sided envelope at v (module docs, "Speed limits"):
            // with it, neither the approach to (v, a_t) nor a_t held to the end of the cycle
            // nor braking a_t afterwards leaves [lo, hi].
            let (room_up, room_down) = ((b.hi - v).max(0.0), (v - b.lo).max(0.0));
            let up = accel_envelope(room_up, self.dt_s, jk)
                .min((2.0 * jk * room_down).sqrt())
                .min(a);
            let down = accel_envelope(room_down, self.dt_s, jk)
                .min((2.0 * jk * room_up).sqrt())
                .min(a);
            let acc = (s * s * r.ddq[j] + s_dot * r.dq[j]).clamp(-down, up);
            target_acc[j] = if on_one_jerk_phase(self.dq[j], self.ddq[j], v, acc, jk) {
                0.0
            } else {
                acc
            };
        }
        s
    }

    /// Moves the timeline's rate one cycle towards `target` (module docs, step 6): returns
    /// s and leaves ds/dt in `rate_dot`. Time-optimal and jerk-limited (Ruckig's velocity interface on
    /// s), within the rate changes that keep every joint's reference acceleration ṡ·q̇_ref
    /// and jerk within its limits — half the acceleration limit when rising, so that the
    /// arm, resuming, has room to follow; the full limit when falling, as fast as the arm
    /// can brake along the path.
    fn advance_rate(&mut self, r: &TaskPoint, target: f64) -> f64 {
        // At its target and steady (most cycles): nothing to plan.
        if self.rate == target && self.rate_dot == 0.0 {
            return target;
        }
        let (mut acc, mut jerk) = (RATE_ACC_MAX, RATE_JERK_MAX);
        for j in 0..N {
            let v = r.dq[j].abs();
            if v > 0.0 {
                acc = acc.min(self.cfg.acceleration_limit_rad_s2[j] / v);
                jerk = jerk.min(self.cfg.jerk_limit_rad_s3[j] / v);
            }
        }
        let input = &mut self.rate_input;
        input.current_velocity[0] = self.rate;
        input.current_acceleration[0] = self.rate_dot.clamp(-acc, 0.5 * acc);
        input.target_velocity[0] = target;
        input.target_acceleration[0] = 0.0;
        input.max_acceleration[0] = 0.5 * acc;
        input.min_acceleration = Some(DataArrayOrVec::Stack([-acc]));
        input.max_jerk[0] = jerk;
        let (s, s_dot) = match self.rate_otg.calculate(input, &mut self.rate_traj) {
            Ok(_) => {
                let mut v = DataArrayOrVec::<f64, 1>::Stack([0.0]);
                let mut a = DataArrayOrVec::<f64, 1>::Stack([0.0]);
                self.rate_traj.at_time(
                    self.dt_s,
                    &mut None,
                    &mut Some(&mut v),
                    &mut Some(&mut a),
                    &mut None,
                    &mut None,
                );
                (v[0], a[0])
            }
            // No profile (rounding at a degenerate state): the rate takes its target at once.
            Err(_) => (target, 0.0),
        };
        let (s, s_dot) = if s.is_finite() && s_dot.is_finite() {
            (s.clamp(0.0, 1.0), s_dot)
        } else {
            (target, 0.0)
        };
        self.rate_dot = s_dot;
        s
    }

    /// Plans a re-join segment (module docs, step 7): from the commanded state to a point
    /// of the path ahead on the current move, arriving with the reference's velocity and
    /// acceleration at `speed_scale`, time-optimal and jerk-limited within the attraction's
    /// bounds (at most the planned speed). Of the points from the one nearest the commanded
    /// position to [`REJOIN_HORIZON_S`] beyond it, it takes the one that costs the task
    /// least time: the segment's duration less the task time it covers. `None` when Ruckig
    /// finds no segment (e.g. the APF's limits exclude the target velocity).
    fn plan_rejoin(&mut self, task: &Task, bounds: &[Bounds; N]) -> Option<Rejoin> {
        let from = self.task_time_s;
        let end = task.move_end_s(from);
        let distance = |t: f64| {
            let q = task.sample(t).q;
            (0..N).map(|j| (q[j] - self.q[j]).powi(2)).sum::<f64>()
        };
        let (mut nearest, mut best_d) = (from, distance(from));
        let step = REJOIN_SEARCH_CYCLES * self.dt_s;
        let mut k = 1.0;
        while from + k * step < end {
            let t = from + k * step;
            let d = distance(t);
            if d < best_d {
                (nearest, best_d) = (t, d);
            }
            k += 1.0;
        }
        if distance(end) < best_d {
            nearest = end;
        }
        let sc = self.cfg.speed_scale;
        let mut min_velocity = [0.0; N];
        for j in 0..N {
            self.rejoin_input.current_position[j] = self.q[j];
            self.rejoin_input.current_velocity[j] = self.dq[j];
            self.rejoin_input.current_acceleration[j] = self.ddq[j];
            self.rejoin_input.max_velocity[j] = bounds[j].att_hi;
            min_velocity[j] = bounds[j].att_lo;
        }
        self.rejoin_input.min_velocity = Some(DataArrayOrVec::Stack(min_velocity));
        let last = end.min(nearest + REJOIN_HORIZON_S);
        let mut best: Option<(f64, f64)> = None;
        for k in 0..=REJOIN_CANDIDATES {
            let to = nearest + (last - nearest) * k as f64 / REJOIN_CANDIDATES as f64;
            if let Some(duration) = self.rejoin_to(task, to, sc) {
                let lost = duration - (to - from) / sc;
                if best.is_none_or(|(_, l)| lost < l) {
                    best = Some((to, lost));
                }
            }
            if last <= nearest {
                break;
            }
        }
        let (to, _) = best?;
        let duration_s = self.rejoin_to(task, to, sc)?;
        self.integral = [0.0; N];
        Some(Rejoin {
            elapsed_s: 0.0,
            duration_s,
            from_tau_s: from,
            to_tau_s: to,
            att_lo: min_velocity,
            att_hi: std::array::from_fn(|j| bounds[j].att_hi),
        })
    }

    /// Plans the re-join segment to the path point at task time `to` into `rejoin_traj`;
    /// its duration, s, or `None` when Ruckig finds none.
    fn rejoin_to(&mut self, task: &Task, to: f64, sc: f64) -> Option<f64> {
        let r = task.sample(to);
        for j in 0..N {
            self.rejoin_input.target_position[j] = r.q[j];
            self.rejoin_input.target_velocity[j] = sc * r.dq[j];
            self.rejoin_input.target_acceleration[j] = sc * sc * r.ddq[j];
        }
        self.rejoin_otg
            .calculate(&self.rejoin_input, &mut self.rejoin_traj)
            .ok()?;
        let duration = self.rejoin_traj.get_duration();
        duration.is_finite().then_some(duration)
    }

    /// The next sample of the re-join segment (its state and task time) if that state
    /// respects this cycle's bounds (Φ ≤ hi, Ψ ≥ lo); otherwise the segment is dropped and
    /// the velocity interface takes over from the commanded state.
    fn follow_rejoin(
        &mut self,
        mut rejoin: Rejoin,
        bounds: &[Bounds; N],
    ) -> Option<(Setpoint, f64)> {
        let t = (rejoin.elapsed_s + self.dt_s).min(rejoin.duration_s);
        let next = sample_at(&self.rejoin_traj, t);
        let (p, v, a) = (next.q, next.dq, next.ddq);
        // The core's invariant (module docs, "Speed limits"): braking the acceleration at
        // full jerk must end within the bounds, Ψ ≥ lo and Φ ≤ hi — a velocity just inside
        // them with an acceleration towards one would carry past it after a drop.
        let within = (0..N).all(|j| {
            let brake = 0.5 * a[j] * a[j] / self.cfg.jerk_limit_rad_s3[j];
            let (phi, psi) = (
                v[j] + brake * f64::from(a[j] > 0.0),
                v[j] - brake * f64::from(a[j] < 0.0),
            );
            phi <= bounds[j].hi + REJOIN_TOL_RAD_S && psi >= bounds[j].lo - REJOIN_TOL_RAD_S
        });
        let finite = p.iter().chain(&v).chain(&a).all(|x| x.is_finite());
        if !(within && finite) {
            self.rejoin = None;
            self.rejoin_backoff = REJOIN_BACKOFF_CYCLES;
            return None;
        }
        rejoin.elapsed_s = t;
        let done = t >= rejoin.duration_s;
        let share = if done { 1.0 } else { t / rejoin.duration_s };
        let tau = rejoin.from_tau_s + (rejoin.to_tau_s - rejoin.from_tau_s) * share;
        self.rejoin = (!done).then_some(rejoin);
        Some((next, tau))
    }
}

/// A commanded state: positions, velocities and accelerations.
#[derive(Clone, Copy, Debug)]
struct Setpoint {
    q: [f64; N],
    dq: [f64; N],
    ddq: [f64; N],
}

/// The state of `traj` at `t`.
fn sample_at(traj: &Trajectory<N>, t: f64) -> Setpoint {
    let mut p = DataArrayOrVec::<f64, N>::Stack([0.0; N]);
    let mut v = DataArrayOrVec::<f64, N>::Stack([0.0; N]);
    let mut a = DataArrayOrVec::<f64, N>::Stack([0.0; N]);
    traj.at_time(
        t,
        &mut Some(&mut p),
        &mut Some(&mut v),
        &mut Some(&mut a),
        &mut None,
        &mut None,
    );
    let mut out = Setpoint {
        q: [0.0; N],
        dq: [0.0; N],
        ddq: [0.0; N],
    };
    out.q.copy_from_slice(&p);
    out.dq.copy_from_slice(&v);
    out.ddq.copy_from_slice(&a);
    out
}

/// Bounds on the timeline rate's change while the reference stands still (no joint
/// limits the rate then), 1/s² and 1/s³.
const RATE_ACC_MAX: f64 = 100.0;
const RATE_JERK_MAX: f64 = 1e4;

/// Cycles between two path points the re-join's nearest-point search compares.
const REJOIN_SEARCH_CYCLES: f64 = 4.0;

/// How far beyond the nearest path point a re-join may aim, task s.
const REJOIN_HORIZON_S: f64 = 1.0;

/// Intervals between the re-join targets compared, from the nearest point to the horizon.
const REJOIN_CANDIDATES: usize = 8;
