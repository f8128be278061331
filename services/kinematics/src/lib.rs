//! Kinematics of serial-chain robot arms, and the decoupled kinematic model of
//! non-spherical-wrist arms from the d-APF thesis (chapters 4 and 7.2).
//!
//! * [`Model`]: an immutable chain, from standard DH rows ([`Model::from_dh`]), a URDF file
//!   ([`Model::from_urdf_file`]) or the built-in UR e-series table ([`builtin`]).
//! * [`Workspace`]: caller-owned buffers. [`forward_kinematics`] fills it; the Jacobians
//!   read it. Nothing allocates after `Workspace::new`.
//! * [`DecoupledModel`]: wrist spherification derived from the chain's own geometry —
//!   decoupling point B, |BE|, β, the decoupled Jacobian with J12 = 0 and
//!   |J| = |J11|·|J22|, the singular factors f(q3), h(q2, q3), g(q5) and the singularity
//!   distances, and the closed-form inverse kinematics (up to 8 solutions).
//! * [`BodyModel`]: the robot's body as capsules on the physical links (UR's published
//!   offsets and radii for the built-ins, or a URDF's `<collision>` shapes), evaluated into
//!   caller-owned buffers, and the APF [`ControlPoint`]s on its link axes.
//! * [`Wdls`]: the weighted damped least-squares inverse of the DLS-APF controller.
//! * [`singularity_study`]: the thesis's Tables 8.1–8.3.
//!
//! Units: metres and radians; poses in the robot base frame (UR's Base frame for UR arms).
//!
//! ```
//! use dapf_kinematics::{builtin, forward_kinematics, DecoupledModel, IkSolutions, Workspace};
//! let model = builtin("ur10e")?;
//! let dec = DecoupledModel::new(&model)?;
//! let mut ws = Workspace::new(&model);
//! forward_kinematics(&model, &mut ws, &[0.3, -1.2, 1.4, -1.0, 1.2, 0.5])?;
//! let pose = *ws.tcp();
//! let mut sols = IkSolutions::new();
//! dec.inverse_kinematics(&model, &pose, &mut sols)?;
//! assert_eq!(sols.as_slice().len(), 8);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![forbid(unsafe_code)]

mod body;
mod decoupled;
mod dls;
mod fk;
mod model;
mod robots;
mod study;
mod urdf;

pub use body::{
    closest_on_segment, BodyBuildError, BodyCapsule, BodyFrame, BodyModel, BodyOverrides,
    ToolCapsule, WorldCapsule, MAX_CAPSULES, TOOL_CAPSULE,
};
pub use decoupled::{
    DecoupleError, DecoupledDet, DecoupledModel, IkError, IkSolutions, Singularity, FACTOR_JOINTS,
};
pub use dls::{Wdls, WdlsParams, WdlsReport};
pub use fk::{
    check_q, check_q_limits, control_point_jacobian, forward_kinematics,
    forward_kinematics_unchecked, tcp_jacobian, ControlPoint, ControlPointError, FkError,
    Workspace, LIMIT_TOLERANCE_RAD,
};
pub use model::{DhRow, Joint, JointLimits, Model, ModelBuildError, MAX_JOINTS};
pub use robots::{builtin, BUILTIN_ROBOTS, SUPSI_URDF};
pub use study::{singularity_study, DetStats, SetStudy, StudyConfig, StudyError, StudyReport};

/// A rigid transform (rotation matrix + translation), base frame unless said otherwise.
pub type Frame = nalgebra::IsometryMatrix3<f64>;

/// The frame at `xyz`, m, turned by roll, pitch, yaw `rpy`, rad (ZYX Euler angles:
/// R = Rz(yaw)·Ry(pitch)·Rx(roll), the inverse of [`roll_pitch_yaw`]): how tools and
/// waypoints are written.
#[must_use]
pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Frame {
    Frame::from_parts(
        nalgebra::Translation3::from(nalgebra::Vector3::from(xyz)),
        nalgebra::Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Roll, pitch, yaw (ZYX Euler angles: R = Rz(yaw)·Ry(pitch)·Rx(roll)) of a rotation
/// (eq. 4.7a–c).
#[must_use]
pub fn roll_pitch_yaw(r: &nalgebra::Rotation3<f64>) -> [f64; 3] {
    let m = r.matrix();
    let roll = m[(2, 1)].atan2(m[(2, 2)]); // eq. 4.7a
    let pitch = (-m[(2, 0)]).atan2(m[(2, 1)].hypot(m[(2, 2)])); // eq. 4.7b
    let yaw = m[(1, 0)].atan2(m[(0, 0)]); // eq. 4.7c
    [roll, pitch, yaw]
}
