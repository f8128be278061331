//! The immutable robot model: a serial chain of revolute joints.
//!
//! A [`Model`] is built once (from standard DH parameters, from a URDF file, or from the
//! built-in UR e-series table) and never changes afterwards. Every algorithm takes the model
//! by shared reference and writes its results into a caller-owned
//! [`Workspace`](crate::Workspace).

use nalgebra::{Rotation3, Translation3, Unit, Vector3};

use crate::Frame;

/// Most joints a [`Model`] may have (7-DoF arms are the largest supported chains).
pub const MAX_JOINTS: usize = 7;

/// Position, speed and effort limits of one joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lowest position, rad (`-inf` for a continuous joint).
    pub lower_rad: f64,
    /// Highest position, rad (`+inf` for a continuous joint).
    pub upper_rad: f64,
    /// Largest speed, rad/s.
    pub velocity_rad_s: f64,
    /// Largest effort, N·m.
    pub effort_nm: f64,
}

impl JointLimits {
    /// Whether `q` lies within `[lower_rad, upper_rad]`.
    #[must_use]
    pub fn contains(&self, q: f64) -> bool {
        q >= self.lower_rad && q <= self.upper_rad
    }

    /// `q` moved by whole turns into the limits, preferring the value closest to 0;
    /// `None` when no such value exists.
    #[must_use]
    pub fn wrap(&self, q: f64) -> Option<f64> {
        use std::f64::consts::{PI, TAU};
        if q.abs() <= PI && self.contains(q) {
            return Some(q);
        }
        let principal = q - TAU * (q / TAU).round();
        [principal, principal - TAU, principal + TAU]
            .into_iter()
            .filter(|c| self.contains(*c))
            .min_by(|a, b| a.abs().total_cmp(&b.abs()))
    }
}

/// One revolute joint: a fixed transform from the previous link, then a rotation about
/// `axis` (expressed in the frame after `origin`).
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Joint name (from the URDF, or `joint_<i>` for DH models).
    pub name: String,
    /// Fixed transform from the previous link frame to this joint's frame at `q = 0`.
    pub origin: Frame,
    /// Rotation axis, unit, in the joint frame.
    pub axis: Unit<Vector3<f64>>,
    /// Limits.
    pub limits: JointLimits,
}

/// One row of standard Denavit–Hartenberg parameters: `Rz(θ + offset)·Tz(d)·Tx(a)·Rx(α)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhRow {
    /// Link length a, m.
    pub a_m: f64,
    /// Link offset d, m.
    pub d_m: f64,
    /// Link twist α, rad.
    pub alpha_rad: f64,
    /// Constant added to the joint variable, rad.
    pub theta_offset_rad: f64,
}

/// Why a [`Model`] could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelBuildError {
    /// The chain has no movable joint, or more than [`MAX_JOINTS`].
    #[error("the chain has {got} movable joints; supported: 1 to {max}")]
    JointCount {
        /// Movable joints found.
        got: usize,
        /// Largest supported count.
        max: usize,
    },
    /// DH rows and limits differ in length.
    #[error("{rows} DH rows but {limits} joint limits")]
    LimitCount {
        /// DH rows given.
        rows: usize,
        /// Limits given.
        limits: usize,
    },
    /// A number in the description is NaN or infinite.
    #[error("{what} is not finite ({value})")]
    NonFinite {
        /// Which value.
        what: String,
        /// The value.
        value: f64,
    },
    /// A joint axis has zero length.
    #[error("joint '{joint}' has a zero-length axis")]
    ZeroAxis {
        /// Joint name.
        joint: String,
    },
    /// A joint's lower limit is above its upper limit, or a speed limit is not positive.
    #[error("joint '{joint}': {reason}")]
    BadLimits {
        /// Joint name.
        joint: String,
        /// What is wrong.
        reason: String,
    },
    /// The URDF text could not be parsed.
    #[error("{path}: not a valid URDF: {reason}")]
    UrdfParse {
        /// File the text came from (`<string>` when parsed from memory).
        path: String,
        /// Parser message.
        reason: String,
    },
    /// The URDF file could not be read.
    #[error("{path}: cannot read the URDF")]
    Io {
        /// File path.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The URDF's links do not form one chain from a root to the requested tip.
    #[error("{path}: {reason}")]
    UrdfChain {
        /// File path.
        path: String,
        /// What is wrong with the tree.
        reason: String,
    },
    /// The URDF uses a joint type the kinematics does not support.
    #[error("{path}: joint '{joint}' is {kind}; only revolute, continuous and fixed joints are supported")]
    UnsupportedJoint {
        /// File path.
        path: String,
        /// Joint name.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// No built-in robot has this name.
    #[error("unknown robot '{name}'; built in: {known}")]
    UnknownRobot {
        /// Requested name.
        name: String,
        /// Comma-separated list of built-in names.
        known: String,
    },
}

/// An immutable serial-chain robot model. `Send + Sync`; build it once, share it freely.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    name: String,
    base: Frame,
    joints: Vec<Joint>,
    flange: Frame,
    tool: Frame,
}

impl Model {
    /// A model from its parts.
    ///
    /// `base` places the first joint's parent frame in the robot base frame, `flange` is the
    /// fixed transform from the last joint's frame to the flange (`tool0`). The TCP starts at
    /// the flange; see [`Model::with_tool`].
    pub fn new(
        name: impl Into<String>,
        base: Frame,
        joints: Vec<Joint>,
        flange: Frame,
    ) -> Result<Self, ModelBuildError> {
        if joints.is_empty() || joints.len() > MAX_JOINTS {
            return Err(ModelBuildError::JointCount {
                got: joints.len(),
                max: MAX_JOINTS,
            });
        }
        check_frame("base", &base)?;
        check_frame("flange", &flange)?;
        for j in &joints {
            check_frame(&format!("joint '{}' origin", j.name), &j.origin)?;
            let l = &j.limits;
            if l.lower_rad.is_nan() || l.upper_rad.is_nan() || l.lower_rad > l.upper_rad {
                return Err(ModelBuildError::BadLimits {
                    joint: j.name.clone(),
                    reason: format!(
                        "position limits [{}, {}] are not an interval",
                        l.lower_rad, l.upper_rad
                    ),
                });
            }
            if !(l.velocity_rad_s.is_finite() && l.velocity_rad_s > 0.0) {
                return Err(ModelBuildError::BadLimits {
                    joint: j.name.clone(),
                    reason: format!("velocity limit {} must be > 0", l.velocity_rad_s),
                });
            }
        }
        Ok(Self {
            name: name.into(),
            base,
            joints,
            flange,
            tool: Frame::identity(),
        })
    }

    /// A model from standard DH rows (one per joint, each joint rotating about its z axis).
    pub fn from_dh(
        name: impl Into<String>,
        rows: &[DhRow],
        limits: &[JointLimits],
    ) -> Result<Self, ModelBuildError> {
        if rows.len() != limits.len() {
            return Err(ModelBuildError::LimitCount {
                rows: rows.len(),
                limits: limits.len(),
            });
        }
        for (i, r) in rows.iter().enumerate() {
            for (what, v) in [
                ("a", r.a_m),
                ("d", r.d_m),
                ("alpha", r.alpha_rad),
                ("theta offset", r.theta_offset_rad),
            ] {
                if !v.is_finite() {
                    return Err(ModelBuildError::NonFinite {
                        what: format!("DH row {} {what}", i + 1),
                        value: v,
                    });
                }
            }
        }
        // Joint i's frame is the previous row's Tz(d)·Tx(a)·Rx(α) followed by Rz(offset_i).
        let post = |r: &DhRow| {
            Frame::from_parts(Translation3::new(0.0, 0.0, r.d_m), Rotation3::identity())
                * Frame::from_parts(
                    Translation3::new(r.a_m, 0.0, 0.0),
                    Rotation3::from_axis_angle(&Vector3::x_axis(), r.alpha_rad),
                )
        };
        let mut joints = Vec::with_capacity(rows.len());
        let mut previous = Frame::identity();
        for (i, (r, l)) in rows.iter().zip(limits).enumerate() {
            let offset = Frame::from_parts(
                Translation3::identity(),
                Rotation3::from_axis_angle(&Vector3::z_axis(), r.theta_offset_rad),
            );
            joints.push(Joint {
                name: format!("joint_{}", i + 1),
                origin: previous * offset,
                axis: Vector3::z_axis(),
                limits: *l,
            });
            previous = post(r);
        }
        Self::new(name, Frame::identity(), joints, previous)
    }

    /// The same model with a TCP offset from the flange (`tool0`).
    #[must_use]
    pub fn with_tool(mut self, tool: Frame) -> Self {
        self.tool = tool;
        self
    }

    /// Model name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of joints.
    #[must_use]
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The joints, base to tip.
    #[must_use]
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Transform from the robot base frame to the first joint's parent frame.
    #[must_use]
    pub fn base(&self) -> &Frame {
        &self.base
    }

    /// Fixed transform from the last joint's frame to the flange.
    #[must_use]
    pub fn flange(&self) -> &Frame {
        &self.flange
    }

    /// TCP offset from the flange (identity unless [`Model::with_tool`] set one).
    #[must_use]
    pub fn tool(&self) -> &Frame {
        &self.tool
    }

    /// Fixed transform from the last joint's frame to the TCP.
    #[must_use]
    pub fn last_link_to_tcp(&self) -> Frame {
        self.flange * self.tool
    }
}

fn check_frame(what: &str, f: &Frame) -> Result<(), ModelBuildError> {
    let t = f.translation.vector;
    for v in t.iter().chain(f.rotation.matrix().iter()) {
        if !v.is_finite() {
            return Err(ModelBuildError::NonFinite {
                what: what.to_string(),
                value: *v,
            });
        }
    }
    Ok(())
}
