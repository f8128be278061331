//! The decoupled kinematic model of a non-spherical-wrist arm (thesis ch. 4 and 7.2):
//! wrist spherification, the decoupled Jacobian, the singularity characterisation and the
//! closed-form inverse kinematics.
//!
//! Everything here is derived from the chain itself — no typed-in link lengths. A chain is
//! *UR-type* when joint 1 is perpendicular to joint 2 and meets it, joints 2, 3 and 4 are
//! parallel, joint 5 meets joint 4 at a right angle and joint 6 meets joint 5 at a right
//! angle, with the flange on joint 6's axis. The decoupled model belongs to the flange: a
//! tool ([`Model::tool`]) is a fixed transform after it, anywhere (the IK solves for the
//! flange pose the target TCP pose implies). Then (docs/equations.md's reading of the
//! thesis):
//!
//! * the decoupling point **B** is where the wrist-1 and wrist-2 axes meet. It lies on
//!   joint 4's axis, so it is a point of link 3 and depends on q1..q3 only (eq. 4.6);
//! * |BE| is constant (E, the flange, lies on joint 6's axis; BE is perpendicular to
//!   nothing that moves it), and β is the angle between BE and joint 6's axis;
//! * the decoupled Jacobian stacks the linear velocity of B over the angular velocity of
//!   the end effector (eq. 4.10–4.12), so J12 = 0 *exactly* (B does not move with joints
//!   4–6 by construction, not by round-off) and |J| = |J11|·|J22| (eq. 4.16).
//!
//! **Departure from eq. 4.10/4.11:** the thesis maps the last column through an auxiliary
//! β frame (z_β); we use the end effector's angular velocity directly, as docs/equations.md states.
//! Both give the same J22 determinant up to sign.

use nalgebra::{Matrix3, Matrix6, Vector3};

use crate::fk::{forward_kinematics_unchecked, rotate_joint};
use crate::{Frame, Model, Workspace};

/// 0-based joints that carry a singular factor, in the order h(q2, q3), f(q3), g(q5)
/// (eq. 7.15): the only joints with a non-zero singularity distance.
pub const FACTOR_JOINTS: [usize; 3] = [1, 2, 4];

/// Geometric tolerance for the structure checks (m for distances, unitless for angles).
const STRUCTURE_TOL: f64 = 1e-6;

/// Why a chain cannot be decoupled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DecoupleError {
    /// The decoupled model needs exactly six joints.
    #[error("the decoupled model needs 6 joints; this chain has {got}")]
    JointCount {
        /// Joints in the chain.
        got: usize,
    },
    /// A structural condition of UR-type arms does not hold.
    #[error("not a UR-type arm: it needs that {condition}, but the chain is {measured:.3e} off it (tolerance {tolerance:.0e})")]
    Structure {
        /// The condition that failed.
        condition: &'static str,
        /// How far from it the chain is.
        measured: f64,
        /// The tolerance.
        tolerance: f64,
    },
}

/// Decoupled-model parameters derived from a UR-type [`Model`]. Immutable.
#[derive(Clone, Debug, PartialEq)]
pub struct DecoupledModel {
    /// B in link frame 3 (after joint 3).
    b_in_link3: Vector3<f64>,
    /// W (where joints 5 and 6 meet) in the last link's frame.
    w_in_last_link: Vector3<f64>,
    /// Joint 6's axis in the last link's frame.
    axis6_in_last_link: Vector3<f64>,
    /// A unit vector perpendicular to joint 6's axis, in the last link's frame.
    axis6_normal: Vector3<f64>,
    /// Joint 5's axis in joint 4's frame (before joint 4 rotates), and joint 6's in 5's.
    axis5_in_joint4: Vector3<f64>,
    axis6_in_joint5: Vector3<f64>,
    /// The model's fixed transform from the TCP (flange and tool) back to the last link.
    tcp_to_last_link: Frame,
    be_m: f64,
    beta_rad: f64,
    /// Signed distance from B to W along joint 5's axis.
    b_to_w_m: f64,
    /// Signed distance from joint 1's axis to the arm plane, along joint 2's axis.
    shoulder_offset_m: f64,
    /// A point on joint 1's axis and its direction (fixed in the base frame).
    p1: Vector3<f64>,
    z1: Vector3<f64>,
    /// Joint 2's axis direction at q1 = 0.
    z2_ref: Vector3<f64>,
    /// Upper arm: distance between the axes of joints 2 and 3.
    upper_arm_m: f64,
    /// Forearm: distance from joint 3's axis to B.
    forearm_m: f64,
    /// Elbow angle at q3 = 0 (angle from the upper arm to the forearm about joint 2's axis).
    elbow_phase: Angle,
    /// Joint 1's frame (before its rotation), fixed in the base frame.
    joint1_frame: Frame,
    /// Unit direction from joint 2's axis to joint 3's at q2 = 0, in link 1's frame.
    upper_arm_dir_in_link1: Vector3<f64>,
    /// +1 when joint 3's axis points like joint 2's, −1 when opposite.
    elbow_sign: f64,
}

/// |J11| and |J22| of the decoupled Jacobian (eq. 4.16: |J| = |J11|·|J22|).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecoupledDet {
    /// Determinant of the arm block (linear velocity of B from joints 1–3).
    pub det_j11: f64,
    /// Determinant of the wrist block (angular velocity from joints 4–6).
    pub det_j22: f64,
}

impl DecoupledDet {
    /// |J| = |J11|·|J22| (eq. 4.16).
    #[must_use]
    pub fn det(&self) -> f64 {
        self.det_j11 * self.det_j22
    }
}

/// The singularity characterisation of one configuration (eq. 7.11–7.15 and 6.4–6.7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Singularity {
    /// f(q3): sine of the elbow angle; zero on the elbow singular set (eq. 7.13: sin q3 on
    /// the UR10e, −cos q3 on the SUPSI arm, eq. 7.20).
    pub f_q3: f64,
    /// h(q2, q3), m: distance of B from joint 1's axis measured across the arm plane; zero
    /// on the shoulder ("model", Table 8.3) singular set. The thesis's h carries an extra
    /// constant factor (a2·a3 on the UR10e); we keep that factor in `det_j11` instead.
    pub h_q2q3: f64,
    /// Amplitude of h in q2 (the largest |h| over q2 at this q3), m.
    pub h_amplitude_m: f64,
    /// g(q5) = |J22|: zero on the wrist singular set (eq. 7.14: −sin q5 on the UR10e).
    pub g_q5: f64,
    /// Singularity distance per joint (eq. 6.4–6.7, docs/equations.md): `sqrt(1 − (factor/A)²)`,
    /// 1 on the singular set, 0 farthest from it; 0 for joints without a factor.
    pub d_sing: [f64; 6],
    /// ∂d_sing,j/∂q_j: positive when moving joint j positively goes towards its singular set.
    pub d_sing_gradient: [f64; 6],
    /// |J11| = elbow_sign·upper_arm·forearm·f·h.
    pub det_j11: f64,
    /// |J22| = g.
    pub det_j22: f64,
}

/// Up to eight IK solutions, stored inline (no allocation).
#[derive(Clone, Debug, Default)]
pub struct IkSolutions {
    q: [[f64; 6]; 8],
    len: usize,
}

impl IkSolutions {
    /// An empty set.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// The solutions found by the last call.
    #[must_use]
    pub fn as_slice(&self) -> &[[f64; 6]] {
        &self.q[..self.len]
    }

    fn push_unique(&mut self, q: [f64; 6]) {
        let dup = self
            .as_slice()
            .iter()
            .any(|s| s.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-7));
        if !dup && self.len < 8 {
            self.q[self.len] = q;
            self.len += 1;
        }
    }
}

/// Why a pose has no IK solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IkError {
    /// The target contains NaN or infinity.
    #[error("the target pose is not finite")]
    NonFinite,
    /// The target rotation is not a rotation matrix.
    #[error("the target rotation is not orthonormal with det +1 (error {error:.2e})")]
    NotARotation {
        /// Largest deviation of RᵀR from I, or of det R from 1.
        error: f64,
    },
    /// The wrist point lies inside the cylinder the shoulder offset sweeps around joint 1.
    #[error("unreachable: the wrist is {radius_m:.4} m from joint 1's axis, closer than the shoulder offset {offset_m:.4} m")]
    InsideShoulderOffset {
        /// Distance of the wrist point from joint 1's axis.
        radius_m: f64,
        /// The arm's shoulder offset.
        offset_m: f64,
    },
    /// The decoupling point is out of the arm's reach for every branch.
    #[error("unreachable: the decoupling point would be {distance_m:.4} m from the shoulder axis; the arm reaches {min_m:.4} to {max_m:.4} m")]
    OutOfReach {
        /// Smallest distance over the branches tried.
        distance_m: f64,
        /// Shortest reach.
        min_m: f64,
        /// Longest reach.
        max_m: f64,
    },
    /// Solutions exist but none lies within the joint limits.
    #[error("every solution violates the joint limits")]
    JointLimits,
}

impl DecoupledModel {
    /// Derives the decoupled model from a UR-type chain (see the module docs).
    pub fn new(model: &Model) -> Result<Self, DecoupleError> {
        if model.dof() != 6 {
            return Err(DecoupleError::JointCount { got: model.dof() });
        }
        let mut ws = Workspace::new(model);
        forward_kinematics_unchecked(model, &mut ws, &[0.0; 6]);
        let p = |i: usize| ws.axis_point(i);
        let z = |i: usize| ws.axis_direction(i);
        let check = |condition: &'static str, measured: f64| {
            if measured <= STRUCTURE_TOL {
                Ok(())
            } else {
                Err(DecoupleError::Structure {
                    condition,
                    measured,
                    tolerance: STRUCTURE_TOL,
                })
            }
        };
        check("joints 2 and 3 are parallel", z(1).cross(&z(2)).norm())?;
        check("joints 3 and 4 are parallel", z(2).cross(&z(3)).norm())?;
        check("joint 1 is perpendicular to joint 2", z(0).dot(&z(1)).abs())?;
        check(
            "joint 1 meets joint 2",
            (p(1) - p(0)).dot(&z(0).cross(&z(1)).normalize()).abs(),
        )?;
        check("joint 5 is perpendicular to joint 4", z(3).dot(&z(4)).abs())?;
        check("joint 6 is perpendicular to joint 5", z(4).dot(&z(5)).abs())?;
        let (b, gap45) = line_intersection(p(3), z(3), p(4), z(4));
        check("joint 5 meets joint 4", gap45)?;
        let (w, gap56) = line_intersection(p(4), z(4), p(5), z(5));
        check("joint 6 meets joint 5", gap56)?;
        // The flange, not the TCP: a tool is a fixed transform after the decoupled model.
        let last = *ws.link_frame(5);
        let flange = (last * model.flange()).translation.vector;
        let off = (flange - p(5)) - z(5) * (flange - p(5)).dot(&z(5));
        check("the flange lies on joint 6's axis", off.norm())?;

        let perp = |v: Vector3<f64>| v - z(1) * v.dot(&z(1));
        let upper = perp(p(2) - p(1));
        let fore = perp(b - p(2));
        let (upper_arm_m, forearm_m) = (upper.norm(), fore.norm());
        for (condition, length) in [
            (
                "the upper arm (joint 2 to joint 3) has a length",
                upper_arm_m,
            ),
            ("the forearm (joint 3 to B) has a length", forearm_m),
        ] {
            if length <= STRUCTURE_TOL {
                return Err(DecoupleError::Structure {
                    condition,
                    measured: length,
                    tolerance: STRUCTURE_TOL,
                });
            }
        }
        let e1 = upper / upper_arm_m;
        let e2 = z(1).cross(&e1);
        let elbow_phase = Angle::of(fore.dot(&e1), fore.dot(&e2));
        let elbow_sign = z(1).dot(&z(2)).signum();

        let be = flange - b;
        let axis6_local = last.rotation.inverse() * z(5);
        let axis6_normal = any_perpendicular(&axis6_local);
        Ok(Self {
            b_in_link3: ws.link_frame(2).inverse_transform_point(&b.into()).coords,
            w_in_last_link: last.inverse_transform_point(&w.into()).coords,
            axis6_in_last_link: axis6_local,
            axis6_normal,
            axis5_in_joint4: joint_axis_in_parent(model, 4),
            axis6_in_joint5: joint_axis_in_parent(model, 5),
            tcp_to_last_link: model.last_link_to_tcp().inverse(),
            be_m: be.norm(),
            beta_rad: be.cross(&z(5)).norm().atan2(be.dot(&z(5))),
            b_to_w_m: (w - b).dot(&z(4)),
            shoulder_offset_m: (b - p(0)).dot(&z(1)),
            p1: p(0),
            z1: z(0),
            z2_ref: z(1),
            upper_arm_m,
            forearm_m,
            elbow_phase,
            joint1_frame: *model.base() * model.joints()[0].origin,
            upper_arm_dir_in_link1: ws.link_frame(0).rotation.inverse() * e1,
            elbow_sign,
        })
    }

    /// |BE|, m: constant distance from the decoupling point to the flange (eq. 4.1).
    #[must_use]
    pub fn be_m(&self) -> f64 {
        self.be_m
    }

    /// β, rad: angle between BE and joint 6's axis (eq. 4.1).
    #[must_use]
    pub fn beta_rad(&self) -> f64 {
        self.beta_rad
    }

    /// Distance between the axes of joints 2 and 3, m.
    #[must_use]
    pub fn upper_arm_m(&self) -> f64 {
        self.upper_arm_m
    }

    /// Distance from joint 3's axis to B, m.
    #[must_use]
    pub fn forearm_m(&self) -> f64 {
        self.forearm_m
    }

    /// Decoupling point B in the base frame (eq. 4.6). Needs `forward_kinematics` first.
    #[must_use]
    pub fn decoupling_point(&self, ws: &Workspace) -> Vector3<f64> {
        ws.link_frame(2)
            .transform_point(&self.b_in_link3.into())
            .coords
    }

    /// The decoupled Jacobian into `out` (eq. 4.10–4.12): rows `[v_B; ω_E]`, columns the
    /// joints, base frame; returns |J11| and |J22| (eq. 4.16). Needs `forward_kinematics`.
    pub fn jacobian(&self, ws: &Workspace, out: &mut Matrix6<f64>) -> DecoupledDet {
        let b = self.decoupling_point(ws);
        for i in 0..6 {
            let zi = ws.axis_direction(i);
            let v = if i < 3 {
                zi.cross(&(b - ws.axis_point(i)))
            } else {
                // J12 = 0 exactly: B is a point of link 3 (eq. 4.12).
                Vector3::zeros()
            };
            let mut col = out.column_mut(i);
            col.fixed_rows_mut::<3>(0).copy_from(&v);
            col.fixed_rows_mut::<3>(3).copy_from(&zi);
        }
        let j11: Matrix3<f64> = out.fixed_view::<3, 3>(0, 0).into_owned();
        let j22: Matrix3<f64> = out.fixed_view::<3, 3>(3, 3).into_owned();
        DecoupledDet {
            det_j11: j11.determinant(),
            det_j22: j22.determinant(),
        }
    }

    /// The singular factors f, g, h, the singularity distances and their gradients
    /// (eq. 7.11–7.15, 6.4–6.7 as docs/equations.md reads them). Needs `forward_kinematics`.
    #[must_use]
    pub fn singularity(&self, ws: &Workspace) -> Singularity {
        let b = self.decoupling_point(ws);
        let (z1, z2, z4, z5, z6) = (
            ws.axis_direction(0),
            ws.axis_direction(1),
            ws.axis_direction(3),
            ws.axis_direction(4),
            ws.axis_direction(5),
        );
        let perp = |v: Vector3<f64>| v - z2 * v.dot(&z2);
        let upper = perp(ws.axis_point(2) - ws.axis_point(1));
        let fore = perp(b - ws.axis_point(2));
        let ll = self.upper_arm_m * self.forearm_m;
        // f = sin(elbow angle) (eq. 7.13), ∂f/∂q3 = elbow_sign·cos(elbow angle).
        let f = z2.dot(&upper.cross(&fore)) / ll;
        let df = self.elbow_sign * upper.dot(&fore) / ll;
        // h = (z1 × (B − p1))·z2: the arm's reach across the arm plane; its amplitude over
        // q2 is |B − p2| projected on the arm plane (docs/equations.md: sqrt(a2² + a3² + 2a2a3 cos q3)).
        let n = z2.cross(&z1);
        let h = (b - ws.axis_point(0)).dot(&n);
        let dh = n.dot(&z2.cross(&(b - ws.axis_point(1))));
        let amp = perp(b - ws.axis_point(1)).norm();
        // g = |J22| = z4·(z5 × z6) (eq. 7.14), ∂g/∂q5 = z4·(z5 × (z5 × z6)).
        let g = z4.dot(&z5.cross(&z6));
        let dg = z4.dot(&z5.cross(&z5.cross(&z6)));

        let mut d_sing = [0.0; 6];
        let mut grad = [0.0; 6];
        let (rh, drh) = if amp > 1e-12 {
            (h / amp, dh / amp)
        } else {
            (0.0, 0.0)
        };
        let [jh, jf, jg] = FACTOR_JOINTS;
        for (j, r, dr) in [(jh, rh, drh), (jf, f, df), (jg, g, dg)] {
            let (d, gr) = singularity_distance(r, dr);
            d_sing[j] = d;
            grad[j] = gr;
        }
        Singularity {
            f_q3: f,
            h_q2q3: h,
            h_amplitude_m: amp,
            g_q5: g,
            d_sing,
            d_sing_gradient: grad,
            det_j11: self.elbow_sign * ll * f * h,
            det_j22: g,
        }
    }

    /// Every IK solution (up to 8) for a TCP pose, each wrapped into the joint limits and
    /// verified by forward kinematics (thesis §4.3 steps 1–5, eq. 7.7–7.10, solved on the
    /// chain's own geometry). The model's tool is taken off first: the solve is for the
    /// flange pose the TCP pose implies. Allocates nothing.
    pub fn inverse_kinematics(
        &self,
        model: &Model,
        target: &Frame,
        out: &mut IkSolutions,
    ) -> Result<(), IkError> {
        debug_assert_eq!(model.dof(), 6);
        out.len = 0;
        let r = target.rotation.matrix();
        if r.iter()
            .chain(target.translation.vector.iter())
            .any(|v| !v.is_finite())
        {
            return Err(IkError::NonFinite);
        }
        let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
        let det = (r.determinant() - 1.0).abs();
        if ortho.max(det) > 1e-6 {
            return Err(IkError::NotARotation {
                error: ortho.max(det),
            });
        }
        // The pose of the last link that the target implies (the tool and the flange taken
        // off), shared by all branches.
        let last_target = target * self.tcp_to_last_link;
        // Step 1: the wrist point W and joint 6's axis from the pose (eq. 4.3).
        let w = last_target
            .transform_point(&self.w_in_last_link.into())
            .coords;
        let z6 = last_target.rotation * self.axis6_in_last_link;
        // q1 (eq. 7.7): W lies in the arm plane, at the shoulder offset from joint 1's axis.
        let rel = w - self.p1;
        let u = self.z2_ref;
        let v = self.z1.cross(&u);
        let (ru, rv) = (rel.dot(&u), rel.dot(&v));
        let radius = (ru * ru + rv * rv).sqrt();
        let offset = self.shoulder_offset_m;
        if radius < offset.abs() || radius < 1e-12 {
            return Err(IkError::InsideShoulderOffset {
                radius_m: radius,
                offset_m: offset.abs(),
            });
        }
        // Every joint angle is carried with its cosine and sine, so building the frames of a
        // solution needs no trigonometry beyond the atan2 that gives the angle itself.
        let psi = Angle::of(ru, rv);
        let cd = (offset / radius).clamp(-1.0, 1.0);
        let sd = (1.0 - cd * cd).sqrt();
        let (l2, l3) = (self.upper_arm_m, self.forearm_m);
        let mut closest = f64::INFINITY;
        let mut any_raw = false;
        let joints = model.joints();
        // The target's image of the reference normal of joint 6.
        let n6_target = last_target.rotation * self.axis6_normal;
        for delta in [Angle::from_cs(cd, sd), Angle::from_cs(cd, -sd)] {
            let q1 = psi.add(&delta);
            let lf1 = rotate_joint(&self.joint1_frame, &joints[0].axis, q1.c, q1.s);
            let jf2 = lf1 * joints[1].origin;
            let (p2, z2) = (
                jf2.translation.vector,
                jf2.rotation * joints[1].axis.into_inner(),
            );
            let e1 = lf1.rotation * self.upper_arm_dir_in_link1;
            let e2 = z2.cross(&e1);
            let cross = z2.cross(&z6);
            let norm = cross.norm();
            // Joint 5's axis is perpendicular to joints 4 and 6; both signs are solutions.
            // At the wrist singularity (z6 ∥ z2) any perpendicular works: take one.
            let z5 = if norm > 1e-9 {
                cross / norm
            } else {
                z2.cross(&self.z1).normalize()
            };
            for z5 in [z5, -z5] {
                let b = w - z5 * self.b_to_w_m;
                // q3 (eq. 7.9): law of cosines in the arm plane.
                let d = b - p2;
                let d_perp = d - z2 * d.dot(&z2);
                let dist = d_perp.norm();
                let k = (dist * dist - l2 * l2 - l3 * l3) / (2.0 * l2 * l3);
                if k.abs() > 1.0 + 1e-9 {
                    closest = closest.min(dist);
                    continue;
                }
                let k = k.clamp(-1.0, 1.0);
                let se = (1.0 - k * k).sqrt();
                for se in [se, -se] {
                    // Elbow angle θ = φ + σ·q3 with cos θ = k.
                    let theta = Angle::from_cs(k, se);
                    let q3 = theta.sub(&self.elbow_phase).times_sign(self.elbow_sign);
                    // q2 (eq. 7.8): rotate B (at q2 = 0) about joint 2 onto its target.
                    let b0 = e1 * (l2 + l3 * k) + e2 * (l3 * se);
                    let q2 = Angle::between(&z2, &b0, &d_perp);
                    // Steps 3–5 (eq. 7.10): the wrist joints, one axis at a time.
                    let lf2 = rotate_joint(&jf2, &joints[1].axis, q2.c, q2.s);
                    let jf3 = lf2 * joints[2].origin;
                    let lf3 = rotate_joint(&jf3, &joints[2].axis, q3.c, q3.s);
                    let jf4 = lf3 * joints[3].origin;
                    let q4 = Angle::between(
                        &joints[3].axis,
                        &self.axis5_in_joint4,
                        &(jf4.rotation.inverse() * z5),
                    );
                    let lf4 = rotate_joint(&jf4, &joints[3].axis, q4.c, q4.s);
                    let jf5 = lf4 * joints[4].origin;
                    let q5 = Angle::between(
                        &joints[4].axis,
                        &self.axis6_in_joint5,
                        &(jf5.rotation.inverse() * z6),
                    );
                    let lf5 = rotate_joint(&jf5, &joints[4].axis, q5.c, q5.s);
                    let jf6 = lf5 * joints[5].origin;
                    let q6 = Angle::between(
                        &joints[5].axis,
                        &self.axis6_normal,
                        &(jf6.rotation.inverse() * n6_target),
                    );
                    let lf6 = rotate_joint(&jf6, &joints[5].axis, q6.c, q6.s);
                    any_raw = true;
                    // Verified by forward kinematics: lf6 is the chain product of this very
                    // solution (wrapping by whole turns below changes no cosine or sine),
                    // compared with the last-link pose the target implies.
                    let dp = (lf6.translation.vector - last_target.translation.vector).norm();
                    let dr = (lf6.rotation.matrix() - last_target.rotation.matrix())
                        .abs()
                        .max();
                    if dp > 1e-6 || dr > 1e-6 {
                        continue;
                    }
                    let raw = [q1.rad, q2.rad, q3.rad, q4.rad, q5.rad, q6.rad];
                    let mut sol = [0.0; 6];
                    if raw
                        .iter()
                        .zip(joints)
                        .zip(&mut sol)
                        .all(|((q, j), out)| j.limits.wrap(*q).map(|v| *out = v).is_some())
                    {
                        out.push_unique(sol);
                    }
                }
            }
        }
        if out.len > 0 {
            Ok(())
        } else if any_raw {
            Err(IkError::JointLimits)
        } else {
            Err(IkError::OutOfReach {
                distance_m: closest,
                min_m: (l2 - l3).abs(),
                max_m: l2 + l3,
            })
        }
    }
}

/// An angle with its cosine and sine.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Angle {
    rad: f64,
    c: f64,
    s: f64,
}

impl Angle {
    /// From a cosine and sine that already have unit norm.
    fn from_cs(c: f64, s: f64) -> Self {
        Self {
            rad: s.atan2(c),
            c,
            s,
        }
    }

    /// The angle of the vector (x, y).
    fn of(x: f64, y: f64) -> Self {
        // No overflow at robot scales; `hypot` costs several times more.
        let r = (x * x + y * y).sqrt();
        if r < 1e-300 {
            Self::from_cs(1.0, 0.0)
        } else {
            Self::from_cs(x / r, y / r)
        }
    }

    /// The rotation about `axis` taking `from` onto `to` (both projected on the plane
    /// perpendicular to the axis): Paden–Kahan subproblem 1.
    fn between(a: &Vector3<f64>, from: &Vector3<f64>, to: &Vector3<f64>) -> Self {
        debug_assert!((a.norm() - 1.0).abs() < 1e-9);
        let f = from - a * from.dot(a);
        let t = to - a * to.dot(a);
        Self::of(f.dot(&t), a.dot(&f.cross(&t)))
    }

    fn add(&self, o: &Self) -> Self {
        Self {
            rad: self.rad + o.rad,
            c: self.c * o.c - self.s * o.s,
            s: self.s * o.c + self.c * o.s,
        }
    }

    fn sub(&self, o: &Self) -> Self {
        Self {
            rad: self.rad - o.rad,
            c: self.c * o.c + self.s * o.s,
            s: self.s * o.c - self.c * o.s,
        }
    }

    fn times_sign(&self, sign: f64) -> Self {
        Self {
            rad: self.rad * sign,
            c: self.c,
            s: self.s * sign,
        }
    }
}

/// d = sqrt(1 − r²) and ∂d/∂q = −r·(∂r/∂q)/d for a normalised factor r (eq. 6.4–6.7).
fn singularity_distance(r: f64, dr: f64) -> (f64, f64) {
    let r = r.clamp(-1.0, 1.0);
    let d = (1.0 - r * r).sqrt();
    let grad = if d > 1e-12 { -r * dr / d } else { 0.0 };
    (d, grad)
}

/// Closest point between two lines (midpoint of the common normal) and their distance.
fn line_intersection(
    p: Vector3<f64>,
    u: Vector3<f64>,
    q: Vector3<f64>,
    v: Vector3<f64>,
) -> (Vector3<f64>, f64) {
    let w0 = p - q;
    let (a, b, c, d, e) = (u.dot(&u), u.dot(&v), v.dot(&v), u.dot(&w0), v.dot(&w0));
    let den = a * c - b * b;
    if den.abs() < 1e-12 {
        // Parallel lines never meet in one point.
        return (p, f64::INFINITY);
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    let (x, y) = (p + u * s, q + v * t);
    ((x + y) * 0.5, (x - y).norm())
}

/// Joint `i`'s axis in the frame of joint `i − 1` before that joint rotates.
fn joint_axis_in_parent(model: &Model, i: usize) -> Vector3<f64> {
    let j = &model.joints()[i];
    j.origin.rotation * j.axis.into_inner()
}

fn any_perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let helper = if v.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    v.cross(&helper).normalize()
}
