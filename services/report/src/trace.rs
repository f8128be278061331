//! What a scenario run records: one [`Sample`] per driver cycle, plus the stage step times.
//!
//! The lockstep runner (`dapf-scenario`) fills a [`Trace`]; everything in this crate
//! (metrics, plots, the report) reads it. Pure data: no clock, no I/O.

use serde::{Deserialize, Serialize};

/// Joints of the arm.
pub const N: usize = 6;

/// Where a run comes from and the limits its metrics are judged against.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunMeta {
    /// Scenario name (`holding`, `tracking`, …) with its variant (`tracking/30%`).
    pub scenario: String,
    /// `dapf` or `dls`.
    pub controller: String,
    /// The seed of the run.
    pub seed: u64,
    /// Driver (sample) rate, Hz.
    pub rate_hz: f64,
    /// Joint position limits, rad.
    pub q_min: [f64; N],
    /// Joint position limits, rad.
    pub q_max: [f64; N],
    /// The robot's joint speed limits, rad/s.
    pub velocity_limit_rad_s: [f64; N],
    /// The speed each joint's task is planned within (the task's share of the limits at
    /// the driver's speed scale), rad/s.
    pub planned_speed_rad_s: [f64; N],
    /// The driver's `speed_scale`: the task timeline's full rate.
    pub timeline_rate: f64,
    /// What the run tests, one line (the scenario table of `dapf-scenario`); empty when
    /// not said.
    #[serde(default)]
    pub purpose: String,
}

impl RunMeta {
    /// The controller as the thesis names it: `d-APF` for `dapf`, `DLS-APF` for `dls`,
    /// anything else as it is.
    pub fn controller_label(&self) -> &str {
        match self.controller.as_str() {
            "dapf" => "d-APF",
            "dls" => "DLS-APF",
            other => other,
        }
    }
}

/// The driver's mode in a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Following the task.
    Tracking,
    /// Bringing the robot to a stop.
    Stopping,
    /// Stopped.
    Stopped,
    /// A fault: holding position.
    Fault,
}

/// One driver cycle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Scenario time, s.
    pub t_s: f64,
    /// Measured joint positions, rad.
    pub q: [f64; N],
    /// Measured joint velocities, rad/s.
    pub dq: [f64; N],
    /// Task reference positions, rad.
    pub q_ref: [f64; N],
    /// Commanded joint velocities, rad/s (driver output).
    pub dq_cmd: [f64; N],
    /// Repulsive joint velocity of the APF, rad/s.
    pub dq_rep: [f64; N],
    /// The APF's lower joint-speed limits, rad/s (eq. 5.7–5.8; 0 blocks the joint's
    /// negative direction).
    #[serde(default)]
    pub dq_min: [f64; N],
    /// The APF's upper joint-speed limits, rad/s (0 blocks the positive direction).
    #[serde(default)]
    pub dq_max: [f64; N],
    /// TCP position in the base frame, m.
    pub tcp: [f64; 3],
    /// Reference TCP position (forward kinematics of `q_ref`), m.
    pub tcp_ref: [f64; 3],
    /// The obstacle's reference position (operator / sphere centre), when present.
    pub obstacle: Option<[f64; 3]>,
    /// Ground-truth surface separation between the robot body and the obstacle, m
    /// (`f64::INFINITY` without an obstacle).
    pub separation_m: f64,
    /// Ground-truth surface separation between the robot's tool (the body part at the TCP)
    /// and the obstacle, m (`f64::INFINITY` without an obstacle).
    pub tcp_separation_m: f64,
    /// Largest speed of any point of the robot body, m/s (its capsule end points, from
    /// the measured joint positions of this and the previous cycle; 0 in the first).
    pub max_point_speed_m_s: f64,
    /// Determinant of the conventional TCP Jacobian.
    pub det_j_tcp: f64,
    /// Elbow factor f(q3) (eq. 7.13).
    pub f_q3: f64,
    /// Shoulder factor h(q2, q3), m (eq. 7.13).
    pub h_q2q3: f64,
    /// Wrist factor g(q5) (eq. 7.14).
    pub g_q5: f64,
    /// Singularity-repulsion activation (eq. 6.10).
    pub f_act: f64,
    /// Whether the obstacle repulsion is non-zero.
    pub repelling: bool,
    /// Whether the APF treated the scene as unknown.
    pub scene_unknown: bool,
    /// Driver mode.
    pub mode: Mode,
    /// Rate at which the task timeline advanced in this cycle (the driver's s).
    pub time_scale: f64,
    /// Completed task loops.
    pub loop_index: u64,
    /// Task waypoint being approached.
    pub waypoint: usize,
}

/// A whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// What ran.
    pub meta: RunMeta,
    /// One sample per driver cycle.
    pub samples: Vec<Sample>,
    /// Wall-clock time of each APF step, ns (not deterministic: kept out of the metrics).
    pub apf_step_ns: Vec<u64>,
    /// Wall-clock time of each driver-core step, ns (likewise).
    pub driver_step_ns: Vec<u64>,
}
