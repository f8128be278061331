//! The `[task]` section and the looped pick-and-place reference trajectory.
//!
//! [`Task::new`] solves the inverse kinematics of every Cartesian waypoint (nearest solution
//! to the previous configuration, starting at `home`) and joins consecutive configurations
//! by one time-optimal, jerk-limited, rest-to-rest segment (Ruckig's position interface,
//! all joints time-synchronised), with a dwell at each waypoint. The loop starts at `home`,
//! visits the waypoints in order and returns to `home`; [`Task::sample`] reads it at any
//! time without allocating.
//!
//! The thesis planned these paths with MoveIt (§5.2.6); here the plan is the joint-space
//! Ruckig profile, so the reference is jerk-limited by construction. It uses the share
//! min(`speed_scale`, 1 − `reference_margin`) of the driver's velocity, acceleration and
//! jerk limits (a departure: MoveIt's 100 % uses the full limits). The driver adds the PID
//! correction and the APF's repulsion to the reference's velocity and clamps the sum at the
//! limits (DESIGN "Dynamics"); a reference planned at the limits would leave the PID no
//! room to catch up a lag at full speed, so at 100 % task speed the arm would fall behind
//! the timeline and the repulsion could act only by braking. The margin keeps that room.

use dapf_kinematics::{
    from_xyz_rpy, DecoupleError, DecoupledModel, Frame, IkError, IkSolutions, Model,
};
use rsruckig::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{DriverConfig, DriverConfigError};
use crate::N;

/// One Cartesian waypoint of the task, in the robot base frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointConfig {
    /// Name used in errors and logs.
    pub name: String,
    /// TCP position, m.
    pub position: [f64; 3],
    /// TCP orientation, roll-pitch-yaw (ZYX: R = Rz(yaw)·Ry(pitch)·Rx(roll)), rad.
    pub rpy: [f64; 3],
    /// Dwell at this waypoint, s; `task.dwell_s` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dwell_s: Option<f64>,
}

/// The `[task]` TOML section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// Start configuration, rad: the loop starts and ends here; the first IK seed.
    pub home: [f64; N],
    /// Share of the driver's velocity, acceleration and jerk limits the reference uses,
    /// in `(0, 1]`, capped at 1 − `reference_margin`.
    pub speed_scale: f64,
    /// Share of each driver limit the reference never uses, left to the PID and the
    /// repulsion, in `[0, 0.5]` (issue 10 item 7). Default 0.2: on the sim robot at 100 %
    /// task speed the error stays at 0.024 rad with it, but reaches 0.34 rad (and pauses
    /// the timeline) with 0.1 and 0.51 rad with 0.
    pub reference_margin: f64,
    /// Default dwell at each waypoint (and at `home`), s.
    pub dwell_s: f64,
    /// Tool length along the flange z axis, m: shorthand for `tool = { xyz = [0, 0, ℓ] }`
    /// (the TCP the waypoints place). Only one of the two may be set.
    pub tcp_offset_m: f64,
    /// The tool: the TCP's transform from the flange (`tool = { xyz = [..], rpy = [..] }`),
    /// the TCP the waypoints place, the APF repels and the scenario metrics measure.
    /// Default none: the TCP is at the flange (or `tcp_offset_m` along its z axis).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tool: Option<ToolConfig>,
    /// Tracking-error norm, rad, beyond which the driver re-joins the path with a
    /// jerk-limited segment at no more than the planned speed instead of letting the PID
    /// close the gap (issue 18; see `DriverCore`), in `(0, 1]`.
    pub replan_error_rad: f64,
    /// The waypoints, visited in order after `home`.
    pub waypoints: Vec<WaypointConfig>,
}

/// `task.tool`: the TCP's fixed transform from the flange, in the flange frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolConfig {
    /// The TCP's offset from the flange, m, each within [-1, 1].
    pub xyz: [f64; 3],
    /// The TCP's turn from the flange, roll-pitch-yaw (ZYX: R = Rz(yaw)·Ry(pitch)·Rx(roll)),
    /// rad; default none.
    #[serde(default)]
    pub rpy: [f64; 3],
}

fn down(name: &str, x: f64, y: f64, z: f64, dwell_s: Option<f64>) -> WaypointConfig {
    WaypointConfig {
        name: name.to_string(),
        position: [x, y, z],
        // Tool z pointing down (−z of the base).
        rpy: [std::f64::consts::PI, 0.0, 0.0],
        dwell_s,
    }
}

impl Default for TaskConfig {
    /// The thesis's battery-cell sorting (Fig. 8.3) scaled to our cell: the robot base at
    /// the origin on a table whose top is z = 0; two cells per loop are picked around
    /// (0.45, −0.75, 0.02) and placed around (−0.45, −0.75, 0.02), tool pointing down,
    /// through approach poses 0.25 m above each.
    fn default() -> Self {
        use std::f64::consts::{FRAC_PI_2, PI};
        const Z: f64 = 0.02;
        const APPROACH: f64 = Z + 0.25;
        const GRIP_S: Option<f64> = Some(0.5);
        let cells = [
            ((0.40, -0.70), (-0.40, -0.70)),
            ((0.50, -0.80), (-0.50, -0.80)),
        ];
        let mut waypoints = Vec::new();
        for (k, ((px, py), (lx, ly))) in cells.into_iter().enumerate() {
            let k = k + 1;
            waypoints.push(down(&format!("approach_pick_{k}"), px, py, APPROACH, None));
            waypoints.push(down(&format!("pick_{k}"), px, py, Z, GRIP_S));
            waypoints.push(down(&format!("retreat_pick_{k}"), px, py, APPROACH, None));
            waypoints.push(down(&format!("approach_place_{k}"), lx, ly, APPROACH, None));
            waypoints.push(down(&format!("place_{k}"), lx, ly, Z, GRIP_S));
            waypoints.push(down(&format!("retreat_place_{k}"), lx, ly, APPROACH, None));
        }
        Self {
            // TCP 0.68 m above the table at (0.17, −0.69), tool pointing down; q6 = −π keeps
            // the wrist within 0.75 rad of its pick and place angles.
            home: [
                FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, -PI,
            ],
            speed_scale: 0.5,
            reference_margin: 0.2,
            dwell_s: 0.1,
            tcp_offset_m: 0.0,
            tool: None,
            replan_error_rad: 0.05,
            waypoints,
        }
    }
}

/// Why a `[task]` section or its trajectory cannot be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TaskBuildError {
    /// `task.tcp_offset_m` and `task.tool` are both set.
    #[error(
        "task.tcp_offset_m = {0} and task.tool are both set: tcp_offset_m is shorthand for \
         tool = {{ xyz = [0, 0, {0}] }}; write the whole tool in task.tool and drop tcp_offset_m"
    )]
    ToolTwice(f64),
    /// A scalar key is out of range.
    #[error("task.{key} = {value}: {allowed}")]
    OutOfRange {
        /// The key, with its index for arrays.
        key: String,
        /// The value found.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// No waypoints.
    #[error("task.waypoints is empty: at least one waypoint is needed")]
    NoWaypoints,
    /// A waypoint has an empty name or one used before.
    #[error("task.waypoints[{index}] \"{name}\": names must be non-empty and unique")]
    BadName {
        /// Its index in `task.waypoints`.
        index: usize,
        /// The name.
        name: String,
    },
    /// A waypoint value is out of range.
    #[error("task.waypoints[{index}] \"{name}\": {key} = {value}: {allowed}")]
    WaypointValue {
        /// Its index in `task.waypoints`.
        index: usize,
        /// Its name.
        name: String,
        /// The offending key (`position[1]`, `dwell_s`, ...).
        key: String,
        /// The value found.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// The driver limits are invalid.
    #[error(transparent)]
    Driver(#[from] DriverConfigError),
    /// The robot model is not a UR-type 6-joint arm.
    #[error("the task needs a 6-joint UR-type arm: {0}")]
    Model(#[from] DecoupleError),
    /// `home` is outside the joint limits.
    #[error("task.home[{joint}] = {value} lies outside the joint limits [{lower}, {upper}]")]
    HomeOutOfLimits {
        /// The joint, 0-based.
        joint: usize,
        /// The value.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
    /// A waypoint has no IK solution.
    #[error("task.waypoints[{index}] \"{name}\": no IK solution: {source}")]
    NoIk {
        /// Its index in `task.waypoints`.
        index: usize,
        /// Its name.
        name: String,
        /// Why.
        source: IkError,
    },
    /// Ruckig could not plan a segment.
    #[error("{target}: the segment to it cannot be planned: {message}")]
    Segment {
        /// The segment's target: `task.waypoints[i] "name"` or `task.home`.
        target: String,
        /// Ruckig's message.
        message: String,
    },
    /// A segment leaves the joint limits.
    #[error(
        "the segment to \"{name}\" moves joint {joint} to {value}, outside its limits [{lower}, {upper}]"
    )]
    JointLimits {
        /// The segment target's name.
        name: String,
        /// The joint, 0-based.
        joint: usize,
        /// The extreme position reached, rad.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
}

impl TaskConfig {
    /// The share of the driver's limits the reference is planned with:
    /// min(`speed_scale`, 1 − `reference_margin`).
    #[must_use]
    pub fn limit_share(&self) -> f64 {
        self.speed_scale.min(1.0 - self.reference_margin)
    }

    /// The TCP's transform from the flange: `tool`, else `tcp_offset_m` along the flange's
    /// z axis.
    #[must_use]
    pub fn tool_frame(&self) -> Frame {
        match &self.tool {
            Some(t) => from_xyz_rpy(t.xyz, t.rpy),
            None => from_xyz_rpy([0.0, 0.0, self.tcp_offset_m], [0.0; 3]),
        }
    }

    /// `model` with this task's tool after its own ([`TaskConfig::tool_frame`]): the model
    /// whose TCP the waypoints place, the APF's TCP control point and the metrics use.
    #[must_use]
    pub fn tooled(&self, model: &Model) -> Model {
        model.clone().with_tool(model.tool() * self.tool_frame())
    }

    /// Checks every key (IK and limits are checked by [`Task::new`]).
    pub fn validate(&self) -> Result<(), TaskBuildError> {
        let out = |key: String, value: f64, allowed: &'static str| TaskBuildError::OutOfRange {
            key,
            value,
            allowed,
        };
        for (j, &v) in self.home.iter().enumerate() {
            if !v.is_finite() {
                return Err(out(format!("home[{j}]"), v, "must be finite"));
            }
        }
        let s = self.speed_scale;
        // Below 1 % the plan's segments take so long that Ruckig cannot compute them.
        if !(s.is_finite() && (0.01..=1.0).contains(&s)) {
            return Err(out("speed_scale".into(), s, "must lie in [0.01, 1]"));
        }
        let m = self.reference_margin;
        if !(m.is_finite() && (0.0..=0.5).contains(&m)) {
            return Err(out("reference_margin".into(), m, "must lie in [0, 0.5]"));
        }
        if !(self.dwell_s.is_finite() && self.dwell_s >= 0.0) {
            return Err(out(
                "dwell_s".into(),
                self.dwell_s,
                "must be finite and >= 0",
            ));
        }
        if !(self.tcp_offset_m.is_finite() && self.tcp_offset_m.abs() <= 1.0) {
            return Err(out(
                "tcp_offset_m".into(),
                self.tcp_offset_m,
                "must lie in [-1, 1]",
            ));
        }
        if let Some(tool) = &self.tool {
            if self.tcp_offset_m != 0.0 {
                return Err(TaskBuildError::ToolTwice(self.tcp_offset_m));
            }
            for (k, &v) in tool.xyz.iter().enumerate() {
                if !(v.is_finite() && v.abs() <= 1.0) {
                    return Err(out(format!("tool.xyz[{k}]"), v, "must lie in [-1, 1]"));
                }
            }
            for (k, &v) in tool.rpy.iter().enumerate() {
                if !v.is_finite() {
                    return Err(out(format!("tool.rpy[{k}]"), v, "must be finite"));
                }
            }
        }
        let r = self.replan_error_rad;
        if !(r.is_finite() && r > 0.0 && r <= 1.0) {
            return Err(out("replan_error_rad".into(), r, "must lie in (0, 1]"));
        }
        if self.waypoints.is_empty() {
            return Err(TaskBuildError::NoWaypoints);
        }
        for (index, w) in self.waypoints.iter().enumerate() {
            if w.name.is_empty() || self.waypoints[..index].iter().any(|o| o.name == w.name) {
                return Err(TaskBuildError::BadName {
                    index,
                    name: w.name.clone(),
                });
            }
            let bad = |key: String, value: f64, allowed| TaskBuildError::WaypointValue {
                index,
                name: w.name.clone(),
                key,
                value,
                allowed,
            };
            for (k, &v) in w.position.iter().enumerate() {
                if !v.is_finite() {
                    return Err(bad(format!("position[{k}]"), v, "must be finite"));
                }
            }
            for (k, &v) in w.rpy.iter().enumerate() {
                if !v.is_finite() {
                    return Err(bad(format!("rpy[{k}]"), v, "must be finite"));
                }
            }
            if let Some(d) = w.dwell_s {
                if !(d.is_finite() && d >= 0.0) {
                    return Err(bad("dwell_s".into(), d, "must be finite and >= 0"));
                }
            }
        }
        Ok(())
    }
}

/// The reference at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TaskPoint {
    /// Reference position, rad.
    pub q: [f64; N],
    /// Reference velocity, rad/s.
    pub dq: [f64; N],
    /// Reference acceleration, rad/s².
    pub ddq: [f64; N],
    /// Completed loops before this instant.
    pub loop_index: u64,
    /// Index into [`Task::joint_waypoints`] of the waypoint dwelt at or moved towards.
    pub waypoint: usize,
}

/// Dwell at one waypoint, then the move to the next.
#[derive(Clone, Debug)]
struct Segment {
    start_s: f64,
    dwell_s: f64,
    traj: Trajectory<N>,
}

/// The looped reference trajectory (see the module docs).
#[derive(Clone, Debug)]
pub struct Task {
    names: Vec<String>,
    joint_waypoints: Vec<[f64; N]>,
    segments: Vec<Segment>,
    loop_s: f64,
    limits: [(f64, f64); N],
    planned_speed: [f64; N],
    replan_error_rad: f64,
}

/// `q` with each joint moved by whole turns (within the limits) as close as possible to
/// `near`.
fn nearest_turn(q: &[f64; N], near: &[f64; N], limits: &[(f64, f64); N]) -> [f64; N] {
    use std::f64::consts::TAU;
    let mut out = *q;
    for j in 0..N {
        for c in [q[j] - TAU, q[j] + TAU] {
            if c >= limits[j].0
                && c <= limits[j].1
                && (c - near[j]).abs() < (out[j] - near[j]).abs()
            {
                out[j] = c;
            }
        }
    }
    out
}

fn distance(a: &[f64; N], b: &[f64; N]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

impl Task {
    /// Builds the trajectory (see the module docs) on the robot's `model`, with the task's
    /// tool added here ([`TaskConfig::tooled`]); allocates, once.
    pub fn new(
        model: &Model,
        cfg: &TaskConfig,
        limits: &DriverConfig,
    ) -> Result<Task, TaskBuildError> {
        cfg.validate()?;
        limits.validate()?;
        let tooled = cfg.tooled(model);
        let dec = DecoupledModel::new(&tooled)?;
        let mut joint_limits = [(0.0, 0.0); N];
        for (j, joint) in tooled.joints().iter().enumerate() {
            joint_limits[j] = (joint.limits.lower_rad, joint.limits.upper_rad);
        }
        for (j, &(lower, upper)) in joint_limits.iter().enumerate() {
            if !(cfg.home[j] >= lower && cfg.home[j] <= upper) {
                return Err(TaskBuildError::HomeOutOfLimits {
                    joint: j,
                    value: cfg.home[j],
                    lower,
                    upper,
                });
            }
        }

        let mut names = vec!["home".to_string()];
        let mut joint_waypoints = vec![cfg.home];
        let mut dwells = vec![cfg.dwell_s];
        let mut sols = IkSolutions::new();
        for (index, w) in cfg.waypoints.iter().enumerate() {
            let pose = from_xyz_rpy(w.position, w.rpy);
            let no_ik = |source| TaskBuildError::NoIk {
                index,
                name: w.name.clone(),
                source,
            };
            dec.inverse_kinematics(&tooled, &pose, &mut sols)
                .map_err(no_ik)?;
            let previous = joint_waypoints[joint_waypoints.len() - 1];
            let best = sols
                .as_slice()
                .iter()
                .map(|s| nearest_turn(s, &previous, &joint_limits))
                .min_by(|a, b| distance(a, &previous).total_cmp(&distance(b, &previous)))
                .ok_or(no_ik(IkError::JointLimits))?;
            names.push(w.name.clone());
            joint_waypoints.push(best);
            dwells.push(w.dwell_s.unwrap_or(cfg.dwell_s));
        }

        let mut otg = Ruckig::<N, ThrowErrorHandler>::new(None, limits.dt_s());
        let mut input = InputParameter::<N>::new(None);
        input.control_interface = ControlInterface::Position;
        input.synchronization = Synchronization::Time;
        let share = cfg.limit_share();
        for j in 0..N {
            input.max_velocity[j] = share * limits.velocity_limit_rad_s[j];
            input.max_acceleration[j] = share * limits.acceleration_limit_rad_s2[j];
            input.max_jerk[j] = share * limits.jerk_limit_rad_s3[j];
        }
        let m = joint_waypoints.len();
        let mut segments = Vec::with_capacity(m);
        let mut start_s = 0.0;
        for i in 0..m {
            let next = (i + 1) % m;
            let name = names[next].clone();
            let target = if next == 0 {
                "task.home".to_string()
            } else {
                format!("task.waypoints[{}] \"{name}\"", next - 1)
            };
            input.current_position.copy_from_slice(&joint_waypoints[i]);
            input
                .target_position
                .copy_from_slice(&joint_waypoints[next]);
            let mut traj = Trajectory::<N>::new(None);
            otg.calculate(&input, &mut traj)
                .map_err(|e| TaskBuildError::Segment {
                    target,
                    message: e.to_string(),
                })?;
            let extrema = traj.get_position_extrema();
            for (j, &(lower, upper)) in joint_limits.iter().enumerate() {
                for value in [extrema[j].min, extrema[j].max] {
                    if !(value >= lower && value <= upper) {
                        return Err(TaskBuildError::JointLimits {
                            name,
                            joint: j,
                            value,
                            lower,
                            upper,
                        });
                    }
                }
            }
            let duration = traj.get_duration();
            segments.push(Segment {
                start_s,
                dwell_s: dwells[i],
                traj,
            });
            start_s += dwells[i] + duration;
        }
        Ok(Task {
            names,
            joint_waypoints,
            segments,
            loop_s: start_s,
            limits: joint_limits,
            planned_speed: std::array::from_fn(|j| {
                cfg.speed_scale * limits.velocity_limit_rad_s[j]
            }),
            replan_error_rad: cfg.replan_error_rad,
        })
    }

    /// The speed the task may drive each joint at: `task.speed_scale` × the driver's
    /// `velocity_limit_rad_s`, rad/s (before `driver.speed_scale`). The reference itself
    /// is planned within `limit_share` ≤ `speed_scale`, so above 1 − `reference_margin`
    /// the difference is the PID's room to catch up a lag; the driver caps the attraction
    /// at this speed, and only the repulsion drives a joint faster (issue 18).
    #[must_use]
    pub fn planned_speed_rad_s(&self) -> &[f64; N] {
        &self.planned_speed
    }

    /// The reference at task time `t_s` (wrapped modulo [`Task::loop_duration_s`];
    /// negative times read as 0). Allocates nothing.
    #[must_use]
    pub fn sample(&self, t_s: f64) -> TaskPoint {
        let (loops, i, local) = self.locate(t_s);
        let seg = &self.segments[i];
        let mut point = TaskPoint {
            loop_index: loops as u64,
            ..TaskPoint::default()
        };
        if local < seg.dwell_s {
            point.q = self.joint_waypoints[i];
            point.waypoint = i;
            return point;
        }
        let mut p = DataArrayOrVec::<f64, N>::Stack([0.0; N]);
        let mut v = DataArrayOrVec::<f64, N>::Stack([0.0; N]);
        let mut a = DataArrayOrVec::<f64, N>::Stack([0.0; N]);
        let t_in = (local - seg.dwell_s).min(seg.traj.get_duration());
        seg.traj.at_time(
            t_in,
            &mut Some(&mut p),
            &mut Some(&mut v),
            &mut Some(&mut a),
            &mut None,
            &mut None,
        );
        point.q.copy_from_slice(&p);
        point.dq.copy_from_slice(&v);
        point.ddq.copy_from_slice(&a);
        point.waypoint = (i + 1) % self.segments.len();
        point
    }

    /// (completed loops, segment index, time into the segment) at task time `t_s`, read as
    /// [`Task::sample`] reads it.
    fn locate(&self, t_s: f64) -> (f64, usize, f64) {
        let t = if t_s.is_finite() { t_s.max(0.0) } else { 0.0 };
        let loops = (t / self.loop_s).floor();
        let tau = (t - loops * self.loop_s).clamp(0.0, self.loop_s);
        // Last segment starting at or before tau.
        let i = self
            .segments
            .partition_point(|s| s.start_s <= tau)
            .saturating_sub(1);
        (loops, i, tau - self.segments[i].start_s)
    }

    /// The task time, on the same unwrapped timeline as `t_s`, at which the move that `t_s`
    /// lies in reaches its waypoint; `t_s` itself during a dwell. The driver's re-join
    /// looks for the nearest point of the path in `[t_s, move_end_s(t_s)]`, so it never
    /// skips a waypoint or shortens a dwell.
    #[must_use]
    pub fn move_end_s(&self, t_s: f64) -> f64 {
        let (_, i, local) = self.locate(t_s);
        let seg = &self.segments[i];
        if local < seg.dwell_s {
            return t_s;
        }
        t_s + (seg.dwell_s + seg.traj.get_duration() - local).max(0.0)
    }

    /// `task.replan_error_rad`: the tracking-error norm beyond which the driver re-joins
    /// the path with a planned segment, rad.
    #[must_use]
    pub fn replan_error_rad(&self) -> f64 {
        self.replan_error_rad
    }

    /// Duration of one loop, s.
    #[must_use]
    pub fn loop_duration_s(&self) -> f64 {
        self.loop_s
    }

    /// The joint configurations of the loop: `[0]` is `home`, `[i + 1]` is
    /// `task.waypoints[i]`.
    #[must_use]
    pub fn joint_waypoints(&self) -> &[[f64; N]] {
        &self.joint_waypoints
    }

    /// Names matching [`Task::joint_waypoints`] (`"home"` first).
    #[must_use]
    pub fn waypoint_names(&self) -> &[String] {
        &self.names
    }

    /// The model's joint position limits `(lower, upper)`, rad.
    #[must_use]
    pub fn joint_limits(&self) -> &[(f64, f64); N] {
        &self.limits
    }
}
