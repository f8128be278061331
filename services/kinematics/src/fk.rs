//! Conventional forward kinematics, the geometric TCP Jacobian and control-point Jacobians
//! for any serial chain (thesis eq. 4.5 for the frame products).

use nalgebra::{Matrix3, Matrix3xX, Matrix6xX, Point3, Rotation3, Unit, Vector3};

use crate::{Frame, Model};

/// Why a kinematics call rejected its input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FkError {
    /// `q` has the wrong number of entries.
    #[error("expected {expected} joint values, got {got}")]
    WrongLength {
        /// The model's joint count.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("q[{index}] = {value} is not finite")]
    NonFinite {
        /// Joint index (0-based).
        index: usize,
        /// The value.
        value: f64,
    },
    /// A joint value lies outside the joint's limits by more than [`LIMIT_TOLERANCE_RAD`].
    #[error(
        "q[{index}] (joint '{joint}') = {value} rad lies outside its limits [{lower:.6}, {upper:.6}] rad{}",
        degrees_hint(*value, *lower, *upper)
    )]
    OutOfLimits {
        /// Joint index (0-based).
        index: usize,
        /// Joint name.
        joint: String,
        /// The value, rad.
        value: f64,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
    },
}

/// How far, rad, [`check_q_limits`] lets a joint value pass a limit: round-off of a value
/// printed with 5 decimals (a limit of 2π typed as 6.28319) passes, a mistake does not.
pub const LIMIT_TOLERANCE_RAD: f64 = 1e-4;

/// "; radians expected (… degrees would be … rad)" when `value` looks like degrees: more
/// than 1 rad beyond a limit, and within the limits read as degrees.
fn degrees_hint(value: f64, lower: f64, upper: f64) -> String {
    let rad = value.to_radians();
    let beyond = (lower - value).max(value - upper);
    if beyond > 1.0 && rad >= lower && rad <= upper {
        format!("; radians expected ({value} degrees would be {rad:.6} rad)")
    } else {
        String::new()
    }
}

/// Caller-owned buffers for every kinematics algorithm of one [`Model`].
///
/// `Workspace::new` allocates once; no later call allocates. [`forward_kinematics`] fills the
/// frames that every other call reads, so it must come first for each new `q`.
#[derive(Clone, Debug)]
pub struct Workspace {
    pub(crate) q: Vec<f64>,
    /// Frame of joint i before its rotation (its axis frame), in the base frame.
    pub(crate) joint_frames: Vec<Frame>,
    /// Frame of link i (after joint i's rotation), in the base frame.
    pub(crate) link_frames: Vec<Frame>,
    pub(crate) axes: Vec<Vector3<f64>>,
    pub(crate) tcp: Frame,
    pub(crate) jacobian: Matrix6xX<f64>,
}

impl Workspace {
    /// Buffers sized for `model`.
    #[must_use]
    pub fn new(model: &Model) -> Self {
        let n = model.dof();
        Self {
            q: vec![0.0; n],
            joint_frames: vec![Frame::identity(); n],
            link_frames: vec![Frame::identity(); n],
            axes: vec![Vector3::zeros(); n],
            tcp: Frame::identity(),
            jacobian: Matrix6xX::zeros(n),
        }
    }

    /// The configuration of the last [`forward_kinematics`] call.
    #[must_use]
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// TCP pose in the base frame (after [`forward_kinematics`]).
    #[must_use]
    pub fn tcp(&self) -> &Frame {
        &self.tcp
    }

    /// Frame of link `i`, i.e. after joint `i` rotated (after [`forward_kinematics`]).
    #[must_use]
    pub fn link_frame(&self, i: usize) -> &Frame {
        &self.link_frames[i]
    }

    /// A point on joint `i`'s axis, base frame (after [`forward_kinematics`]).
    #[must_use]
    pub fn axis_point(&self, i: usize) -> Vector3<f64> {
        self.joint_frames[i].translation.vector
    }

    /// Unit direction of joint `i`'s axis, base frame (after [`forward_kinematics`]).
    #[must_use]
    pub fn axis_direction(&self, i: usize) -> Vector3<f64> {
        self.axes[i]
    }

    /// The geometric TCP Jacobian (after [`tcp_jacobian`]): rows `[vx vy vz wx wy wz]`,
    /// one column per joint, base frame.
    #[must_use]
    pub fn jacobian(&self) -> &Matrix6xX<f64> {
        &self.jacobian
    }
}

/// Checks `q` against the model, then runs [`forward_kinematics_unchecked`].
pub fn forward_kinematics(model: &Model, ws: &mut Workspace, q: &[f64]) -> Result<(), FkError> {
    check_q(model, q)?;
    forward_kinematics_unchecked(model, ws, q);
    Ok(())
}

/// Checks that `q` fits `model` and is finite.
pub fn check_q(model: &Model, q: &[f64]) -> Result<(), FkError> {
    if q.len() != model.dof() {
        return Err(FkError::WrongLength {
            expected: model.dof(),
            got: q.len(),
        });
    }
    if let Some((index, &value)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(FkError::NonFinite { index, value });
    }
    Ok(())
}

/// Checks `q` with [`check_q`], then that every value lies within its joint's limits
/// (within [`LIMIT_TOLERANCE_RAD`]): for joint values a user typed.
pub fn check_q_limits(model: &Model, q: &[f64]) -> Result<(), FkError> {
    check_q(model, q)?;
    for (index, (&value, joint)) in q.iter().zip(model.joints()).enumerate() {
        let l = &joint.limits;
        if value < l.lower_rad - LIMIT_TOLERANCE_RAD || value > l.upper_rad + LIMIT_TOLERANCE_RAD {
            return Err(FkError::OutOfLimits {
                index,
                joint: joint.name.clone(),
                value,
                lower: l.lower_rad,
                upper: l.upper_rad,
            });
        }
    }
    Ok(())
}

/// Every joint and link frame and the TCP pose for `q` (eq. 4.5: T = T1·T2···Tn).
/// The real-time twin of [`forward_kinematics`]: `q` must fit (checked in debug builds).
pub fn forward_kinematics_unchecked(model: &Model, ws: &mut Workspace, q: &[f64]) {
    debug_assert_eq!(q.len(), model.dof());
    ws.q.copy_from_slice(q);
    chain_frames(model, q, ws);
    ws.tcp = ws.link_frames[model.dof() - 1] * model.last_link_to_tcp();
}

/// Joint frames, link frames and axes of every joint.
fn chain_frames(model: &Model, q: &[f64], ws: &mut Workspace) {
    let mut parent = *model.base();
    for (i, joint) in model.joints().iter().enumerate() {
        let jf = parent * joint.origin;
        let (s, c) = q[i].sin_cos();
        let lf = rotate_joint(&jf, &joint.axis, c, s);
        ws.axes[i] = jf.rotation * joint.axis.into_inner();
        ws.joint_frames[i] = jf;
        ws.link_frames[i] = lf;
        parent = lf;
    }
}

/// `frame` rotated about its own `axis` by the angle whose cosine and sine are `c`, `s`
/// (a joint's rotation). Axes along +z, the usual case, take a short path.
pub(crate) fn rotate_joint(frame: &Frame, axis: &Unit<Vector3<f64>>, c: f64, s: f64) -> Frame {
    let m = frame.rotation.matrix();
    let rotated = if axis.x == 0.0 && axis.y == 0.0 && axis.z == 1.0 {
        let (c0, c1) = (m.column(0), m.column(1));
        Matrix3::from_columns(&[c0 * c + c1 * s, c1 * c - c0 * s, m.column(2).into_owned()])
    } else {
        // Rodrigues: R = c·I + s·[a]× + (1 − c)·a·aᵀ.
        let a = axis.into_inner();
        let r = Matrix3::identity() * c + a.cross_matrix() * s + a * a.transpose() * (1.0 - c);
        m * r
    };
    Frame::from_parts(frame.translation, Rotation3::from_matrix_unchecked(rotated))
}

/// The geometric Jacobian of the TCP into the workspace: column i is
/// `[z_i × (p_tcp − p_i); z_i]` (the conventional model the DLS-APF controller uses).
/// Needs [`forward_kinematics`] first.
pub fn tcp_jacobian(model: &Model, ws: &mut Workspace) {
    let p = ws.tcp.translation.vector;
    for i in 0..model.dof() {
        let z = ws.axes[i];
        let v = z.cross(&(p - ws.axis_point(i)));
        let mut col = ws.jacobian.column_mut(i);
        col.fixed_rows_mut::<3>(0).copy_from(&v);
        col.fixed_rows_mut::<3>(3).copy_from(&z);
    }
}

/// A point fixed to a link: `local` in link frame `link` ([`Workspace::link_frame`]), on the
/// surface-less axis of a body capsule of radius `radius_m`
/// ([`crate::BodyModel::control_points`] lays them out). 0-based link index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlPoint {
    /// Link index: the point moves with joints `0..=link`.
    pub link: usize,
    /// The point in link frame `link`, m.
    pub local: Vector3<f64>,
    /// Radius of the capsule the point lies on the axis of, m (0: a point on the surface).
    pub radius_m: f64,
}

/// Why a control point is not valid for a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ControlPointError {
    /// The link index is past the last link.
    #[error("control point link {link} does not exist (the model has links 0 to {last})")]
    NoSuchLink {
        /// Requested link.
        link: usize,
        /// Last valid index.
        last: usize,
    },
    /// A coordinate or the radius is not finite, or the radius is negative.
    #[error("control point {what} = {value} must be finite{}", if *what == "radius_m" { " and >= 0" } else { "" })]
    BadNumber {
        /// `local[k]` or `radius_m`.
        what: &'static str,
        /// The value.
        value: f64,
    },
}

impl ControlPoint {
    /// Checks the point against `model`.
    pub fn validate(&self, model: &Model) -> Result<(), ControlPointError> {
        if self.link >= model.dof() {
            return Err(ControlPointError::NoSuchLink {
                link: self.link,
                last: model.dof() - 1,
            });
        }
        const LOCAL: [&str; 3] = ["local[0]", "local[1]", "local[2]"];
        if let Some((k, &value)) = self.local.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ControlPointError::BadNumber {
                what: LOCAL[k],
                value,
            });
        }
        if !(self.radius_m.is_finite() && self.radius_m >= 0.0) {
            return Err(ControlPointError::BadNumber {
                what: "radius_m",
                value: self.radius_m,
            });
        }
        Ok(())
    }
}

/// Position (base frame) of a control point, p = link_frame(link)·local, and its 3×n linear
/// Jacobian into `jac`: column i is z_i × (p − o_i) for i ≤ `cp.link` (z_i, o_i: joint i's
/// axis direction and a point on it), zero after (those joints do not move the point).
/// Needs [`forward_kinematics`] first; `cp` must be valid for the model and `jac` must have
/// `model.dof()` columns (checked in debug builds).
pub fn control_point_jacobian(
    model: &Model,
    ws: &Workspace,
    cp: ControlPoint,
    jac: &mut Matrix3xX<f64>,
) -> Vector3<f64> {
    debug_assert!(cp.validate(model).is_ok());
    debug_assert_eq!(jac.ncols(), model.dof());
    let p = ws.link_frames[cp.link]
        .transform_point(&Point3::from(cp.local))
        .coords;
    for i in 0..model.dof() {
        let col = if i <= cp.link {
            ws.axes[i].cross(&(p - ws.axis_point(i)))
        } else {
            Vector3::zeros()
        };
        jac.column_mut(i).copy_from(&col);
    }
    p
}
