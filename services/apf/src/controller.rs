//! The controller step.

use dapf_config::apf::{ApfSection, ControllerKind, SingularDirection, MAX_CONTROL_POINTS};
use dapf_depth_space::{
    reference_distance, Camera, DepthImage, DepthSpace, DistanceQuery, PointDistance,
};
use dapf_kinematics::{
    control_point_jacobian, forward_kinematics_unchecked, tcp_jacobian, ControlPoint,
    DecoupledModel, Model, Wdls, WdlsParams, Workspace, FACTOR_JOINTS,
};
use nalgebra::{Matrix3, Matrix3xX, Matrix6, Matrix6xX, Vector3, Vector6};

use crate::equations::{obstacle_risk, repulsion_magnitude, singularity_risk};

/// `CpReport::link` of the TCP control point.
pub const TCP_LINK: usize = usize::MAX;

/// Anything that answers depth-space distance queries (eq. 5.3–5.5).
pub trait DistanceField {
    /// The distance from `query.point` to the obstacle space.
    fn distance(&self, query: &DistanceQuery) -> PointDistance;
}

impl DistanceField for DepthSpace {
    fn distance(&self, query: &DistanceQuery) -> PointDistance {
        self.query(query)
    }
}

/// The plain full-region-of-interest scan (the reference implementation).
#[derive(Clone, Copy, Debug)]
pub struct ReferenceScan<'a> {
    /// The camera that took the image.
    pub camera: &'a Camera,
    /// The obstacle-only depth image.
    pub image: &'a DepthImage<'a>,
}

impl DistanceField for ReferenceScan<'_> {
    fn distance(&self, query: &DistanceQuery) -> PointDistance {
        reference_distance(self.camera, self.image, query)
    }
}

/// What the controller knows about the obstacles.
#[derive(Clone, Copy)]
pub enum Scene<'a> {
    /// A fresh obstacle frame, ready for distance queries.
    Known(&'a dyn DistanceField),
    /// No fresh frame (stale or missing): the speed limits shrink, nothing is repelled.
    Unknown,
}

/// One step's input.
#[derive(Clone, Copy)]
pub struct ApfInput<'a> {
    /// Time of the step, ns (for the pivoting term's rate of turn).
    pub t_ns: u64,
    /// Joint positions, rad.
    pub q: &'a [f64; 6],
    /// Joint velocities, rad/s.
    pub dq: &'a [f64; 6],
    /// The obstacle scene.
    pub scene: Scene<'a>,
}

/// Diagnostics of one control point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CpReport {
    /// Link index (0-based), or [`TCP_LINK`].
    pub link: usize,
    /// Position, base frame, m.
    pub position: [f64; 3],
    /// Distance to the nearest obstacle, m (infinite when none within ρ).
    pub d_min: f64,
    /// Obstacle risk (eq. 5.6).
    pub f_obs: f64,
}

/// One step's output, all in the robot base frame.
#[derive(Clone, Debug, PartialEq)]
#[must_use]
pub struct ApfOutput {
    /// Which controller produced it.
    pub controller: ControllerKind,
    /// Repulsive joint velocity, rad/s.
    pub q_dot_rep: [f64; 6],
    /// Lower joint velocity limits (≤ 0), rad/s.
    pub q_dot_min: [f64; 6],
    /// Upper joint velocity limits (≥ 0), rad/s.
    pub q_dot_max: [f64; 6],
    /// Activation factor of the singularity repulsion (1 while the obstacle repels).
    pub f_act: f64,
    /// Repulsive TCP velocity after pivoting, m/s (eq. 5.11).
    pub tcp_repulsion: [f64; 3],
    /// Singularity distances (eq. 6.4–6.7), 0 for joints without a factor.
    pub d_sing: [f64; 6],
    /// Singularity risks (eq. 6.8); only the d-APF uses them.
    pub f_sing: [f64; 6],
    /// Control-point diagnostics; the first `n_control_points` are valid.
    pub control_points: [CpReport; MAX_CONTROL_POINTS],
    /// Valid entries of `control_points`.
    pub n_control_points: usize,
    /// The step ran with an unknown scene.
    pub scene_unknown: bool,
    /// The exact inverse was singular and a damped one was used instead.
    pub damped_fallback: bool,
}

impl Default for ApfOutput {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Dapf,
            q_dot_rep: [0.0; 6],
            q_dot_min: [0.0; 6],
            q_dot_max: [0.0; 6],
            f_act: 0.0,
            tcp_repulsion: [0.0; 3],
            d_sing: [0.0; 6],
            f_sing: [0.0; 6],
            control_points: [CpReport::default(); MAX_CONTROL_POINTS],
            n_control_points: 0,
            scene_unknown: false,
            damped_fallback: false,
        }
    }
}

impl ApfOutput {
    /// The valid control-point reports.
    #[must_use]
    pub fn control_points(&self) -> &[CpReport] {
        &self.control_points[..self.n_control_points]
    }

    /// A stop: no repulsion, zero speed allowed.
    fn stop(&mut self) {
        self.q_dot_rep = [0.0; 6];
        self.q_dot_min = [0.0; 6];
        self.q_dot_max = [0.0; 6];
        self.tcp_repulsion = [0.0; 3];
        self.f_act = 0.0;
    }
}

/// Why a controller could not be built for a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ApfBuildError {
    /// Both controllers work on 6-joint arms.
    #[error("the APF controllers need a 6-joint arm; this one has {0}")]
    JointCount(usize),
    /// The d-APF needs the decoupled model.
    #[error(transparent)]
    Decouple(#[from] dapf_kinematics::DecoupleError),
}

/// Why a step refused its input. The caller must then command a stop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ApfStepError {
    /// A joint position or velocity is NaN or infinite.
    #[error("{what}[{index}] = {value} is not finite")]
    NonFinite {
        /// `q` or `dq`.
        what: &'static str,
        /// Joint index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The parameters are out of range.
    #[error(transparent)]
    Params(#[from] dapf_config::apf::ApfParamError),
}

/// The controller: an immutable model plus reusable buffers and the pivoting state.
pub struct ApfController {
    model: Model,
    dec: DecoupledModel,
    ws: Workspace,
    wdls: Wdls,
    /// The decoupled Jacobian as a dynamic matrix, for the damped fallback.
    jd_dyn: Matrix6xX<f64>,
    cp_jac: Matrix3xX<f64>,
    cps: [ControlPoint; MAX_CONTROL_POINTS],
    n_cps: usize,
    has_tcp_cp: bool,
    layout: ([u8; 6], bool),
    robot_speed: [f64; 6],
    /// Direction of the last non-zero repulsion and its time (pivoting, footnote 16).
    last_direction: Option<(Vector3<f64>, u64)>,
}

impl ApfController {
    /// A controller for a 6-joint UR-type arm. Allocates every buffer the steps use.
    pub fn new(model: Model) -> Result<Self, ApfBuildError> {
        if model.dof() != 6 {
            return Err(ApfBuildError::JointCount(model.dof()));
        }
        let dec = DecoupledModel::new(&model)?;
        let robot_speed = std::array::from_fn(|j| model.joints()[j].limits.velocity_rad_s);
        Ok(Self {
            ws: Workspace::new(&model),
            wdls: Wdls::new(6),
            jd_dyn: Matrix6xX::zeros(6),
            cp_jac: Matrix3xX::zeros(6),
            cps: [ControlPoint {
                link: 0,
                fraction: 0.0,
            }; MAX_CONTROL_POINTS],
            n_cps: 0,
            has_tcp_cp: false,
            layout: ([u8::MAX; 6], false),
            robot_speed,
            last_direction: None,
            dec,
            model,
        })
    }

    /// The robot model.
    #[must_use]
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// One control step (see the crate docs for the equations). On error `out` holds a
    /// stop command.
    pub fn step(
        &mut self,
        params: &ApfSection,
        input: &ApfInput,
        out: &mut ApfOutput,
    ) -> Result<(), ApfStepError> {
        out.stop();
        out.controller = params.controller;
        out.n_control_points = 0;
        out.damped_fallback = false;
        out.scene_unknown = matches!(input.scene, Scene::Unknown);
        for (what, v) in [("q", input.q), ("dq", input.dq)] {
            if let Some((index, &value)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(ApfStepError::NonFinite { what, index, value });
            }
        }
        params.validate(6)?;
        self.layout_control_points(params);
        let dapf = params.controller == ControllerKind::Dapf;

        forward_kinematics_unchecked(&self.model, &mut self.ws, input.q);
        let mut jd = Matrix6::zeros();
        let det = self.dec.jacobian(&self.ws, &mut jd);

        // Singularity distance and risk (eq. 6.4–6.8).
        let sing = self.dec.singularity(&self.ws);
        let sg = &params.singularity;
        out.d_sing = sing.d_sing;
        out.f_sing = [0.0; 6];
        for j in FACTOR_JOINTS {
            out.f_sing[j] = singularity_risk(sing.d_sing[j], sg.rho0, sg.alpha, sg.lower, sg.upper);
        }

        // Control points: distance, risk (eq. 5.6), joint influence (eq. 5.7).
        let mut f_obs_pos = [0.0f64; 6];
        let mut f_obs_neg = [0.0f64; 6];
        let mut tcp_distance = None;
        let b_jac = jd.fixed_view::<3, 3>(0, 0).into_owned();
        for k in 0..self.n_cps {
            let cp = self.cps[k];
            let is_tcp = self.has_tcp_cp && k + 1 == self.n_cps;
            let p = control_point_jacobian(&self.model, &self.ws, cp, &mut self.cp_jac);
            if dapf && cp.link >= 3 {
                // d-APF: the wrist moves with B in the decoupled model (J12 = 0), so the
                // control points past the arm take B's linear Jacobian (§6.2.1).
                self.cp_jac.fill(0.0);
                self.cp_jac.fixed_view_mut::<3, 3>(0, 0).copy_from(&b_jac);
            }
            let mut report = CpReport {
                link: if is_tcp { TCP_LINK } else { cp.link },
                position: [p.x, p.y, p.z],
                d_min: f64::INFINITY,
                f_obs: 0.0,
            };
            if let Scene::Known(field) = input.scene {
                let d = field.distance(&DistanceQuery {
                    point: p,
                    rho_m: params.rho_m,
                    mean: is_tcp,
                });
                // eq. 5.6; below the stop distance the risk is 1 (a departure from the
                // thesis: the limits then block every joint motion towards the obstacle
                // instead of letting it creep at (1 − f)·q̇max).
                let f = if d.d_min_m <= params.stop_distance_m {
                    1.0
                } else {
                    obstacle_risk(d.d_min_m, params.rho_m, params.alpha)
                };
                report.d_min = d.d_min_m;
                report.f_obs = f;
                let norm = d.nearest.norm();
                if f > 0.0 && norm > 0.0 {
                    // d̂ points from the control point towards the obstacle.
                    let towards = -d.nearest / norm;
                    for j in 0..6 {
                        let s = self.cp_jac.column(j).dot(&towards) * f;
                        if s > 0.0 {
                            f_obs_pos[j] = f_obs_pos[j].max(f);
                        } else if s < 0.0 {
                            f_obs_neg[j] = f_obs_neg[j].max(f);
                        }
                    }
                }
                if is_tcp {
                    tcp_distance = Some(d);
                }
            }
            out.control_points[k] = report;
        }
        out.n_control_points = self.n_cps;

        // Repulsive TCP velocity (eq. 5.10, 5.11) with the optional pivoting term.
        let v_rep = self.repulsion(params, input.t_ns, tcp_distance.as_ref());
        out.tcp_repulsion = [v_rep.x, v_rep.y, v_rep.z];
        let repelling = v_rep.norm() > 0.0;
        out.f_act = if dapf && repelling { 1.0 } else { 0.0 }; // eq. 6.10

        // Limits (eq. 5.8, 6.1, 6.9).
        let scale = if out.scene_unknown {
            params.scene_unknown_speed_scale
        } else {
            1.0
        };
        for j in 0..6 {
            let safe = params
                .safe_speed_rad_s
                .get(j)
                .copied()
                .unwrap_or(self.robot_speed[j])
                .min(self.robot_speed[j]);
            let q_max = safe * scale;
            let g = sing.d_sing_gradient[j];
            let (fs_pos, fs_neg) = if dapf {
                (
                    if g > 0.0 { out.f_sing[j] } else { 0.0 },
                    if g < 0.0 { out.f_sing[j] } else { 0.0 },
                )
            } else {
                (0.0, 0.0)
            };
            out.q_dot_max[j] = q_max * (1.0 - (f_obs_pos[j] + fs_pos).min(1.0));
            out.q_dot_min[j] = -q_max * (1.0 - (f_obs_neg[j] + fs_neg).min(1.0));
        }

        // Map the repulsion to the joints.
        if repelling {
            if dapf {
                self.dapf_mapping(params, input, &sing, &jd, &det, v_rep, out);
            } else {
                tcp_jacobian(&self.model, &mut self.ws);
                let weights = if params.dls.joint_weights.is_empty() {
                    [1.0; 6]
                } else {
                    std::array::from_fn(|j| params.dls.joint_weights[j])
                };
                let wp = WdlsParams {
                    singular_value_threshold: params.dls.singular_value_threshold,
                    max_damping: params.dls.max_damping,
                };
                let x = Vector6::new(v_rep.x, v_rep.y, v_rep.z, 0.0, 0.0, 0.0); // eq. 5.9
                let _ = self.wdls.solve(
                    self.ws.jacobian(),
                    &weights,
                    &[1.0; 6],
                    &wp,
                    &x,
                    &mut out.q_dot_rep,
                );
            }
        }

        // Nothing non-finite ever leaves the step.
        let finite = out
            .q_dot_rep
            .iter()
            .chain(&out.q_dot_min)
            .chain(&out.q_dot_max)
            .chain(&out.tcp_repulsion)
            .all(|v| v.is_finite());
        if !finite {
            out.stop();
        }
        Ok(())
    }

    /// Lays the control points out along the links when the configuration changed
    /// (fixed storage: no allocation).
    fn layout_control_points(&mut self, params: &ApfSection) {
        let cp = &params.control_points;
        let mut per_link = [0u8; 6];
        per_link.copy_from_slice(&cp.per_link[..6]);
        if self.layout == (per_link, cp.tcp) {
            return;
        }
        let mut n = 0;
        for (link, &count) in per_link.iter().enumerate() {
            for k in 1..=count {
                self.cps[n] = ControlPoint {
                    link,
                    fraction: f64::from(k) / f64::from(count),
                };
                n += 1;
            }
        }
        if cp.tcp {
            self.cps[n] = ControlPoint {
                link: 5,
                fraction: 1.0,
            };
            n += 1;
        }
        self.n_cps = n;
        self.has_tcp_cp = cp.tcp;
        self.layout = (per_link, cp.tcp);
    }

    /// Eq. 5.10–5.11 plus the pivoting vector of footnote 16 (ch. 5):
    /// `v += gain·(Δû/Δt)·|v|`, then capped at v_max.
    fn repulsion(
        &mut self,
        params: &ApfSection,
        t_ns: u64,
        tcp: Option<&PointDistance>,
    ) -> Vector3<f64> {
        let Some(d) = tcp else {
            self.last_direction = None;
            return Vector3::zeros();
        };
        let mean_norm = d.mean.norm();
        let magnitude =
            repulsion_magnitude(d.d_min_m, params.rho_m, params.alpha, params.v_max_m_s);
        if d.count == 0 || mean_norm == 0.0 || magnitude == 0.0 {
            self.last_direction = None;
            return Vector3::zeros();
        }
        // d.mean is the mean of (P − O): it already points away from the obstacle, in the
        // base frame, so eq. 5.12's rotation from the end-effector frame is not needed.
        let direction = d.mean / mean_norm;
        let mut v = direction * magnitude;
        if params.pivoting {
            if let Some((previous, t0)) = self.last_direction {
                let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
                if dt > 0.0 {
                    v += (direction - previous) / dt * (params.pivot_gain_s * magnitude);
                    let n = v.norm();
                    if n > params.v_max_m_s {
                        v *= params.v_max_m_s / n;
                    }
                }
            }
        }
        self.last_direction = Some((direction, t_ns));
        v
    }

    /// d-APF mapping (eq. 6.10–6.13): per-joint singularity repulsion
    /// `f_act·v_sing,max·f_sing,j/l_j`, mapped to task space with J, linear part added to the
    /// obstacle repulsion, mapped back with J⁻¹ and zero angular velocity.
    #[allow(clippy::too_many_arguments)]
    fn dapf_mapping(
        &mut self,
        params: &ApfSection,
        input: &ApfInput,
        sing: &dapf_kinematics::Singularity,
        jd: &Matrix6<f64>,
        det: &dapf_kinematics::DecoupledDet,
        v_rep: Vector3<f64>,
        out: &mut ApfOutput,
    ) {
        let sg = &params.singularity;
        // Characteristic lengths turning m/s into rad/s: the reach of B about joint 2, the
        // forearm for joint 3, |BE| for joint 5.
        let lengths = [
            0.0,
            sing.h_amplitude_m,
            self.dec.forearm_m(),
            0.0,
            self.dec.be_m(),
            0.0,
        ];
        let mut q_sing = Vector6::zeros();
        for j in FACTOR_JOINTS {
            if out.f_sing[j] == 0.0 || lengths[j] <= 0.0 {
                continue;
            }
            let sign = match sg.direction {
                // Away from the singular set: against the gradient of d_sing.
                SingularDirection::Away => -sing.d_sing_gradient[j].signum(),
                SingularDirection::OpposeVelocity => -input.dq[j].signum(),
            };
            q_sing[j] = sign * out.f_act * sg.v_max_m_s * out.f_sing[j] / lengths[j];
        }
        let x_sing = jd * q_sing;
        let v = v_rep + x_sing.fixed_rows::<3>(0);
        // J·q̇ = [v; 0]: J11·q̇_arm = v, then J21·q̇_arm + J22·q̇_wrist = 0 (J12 = 0).
        let j11: Matrix3<f64> = jd.fixed_view::<3, 3>(0, 0).into_owned();
        let j21: Matrix3<f64> = jd.fixed_view::<3, 3>(3, 0).into_owned();
        let j22: Matrix3<f64> = jd.fixed_view::<3, 3>(3, 3).into_owned();
        const SINGULAR: f64 = 1e-9;
        let exact = if det.det_j11.abs() > SINGULAR && det.det_j22.abs() > SINGULAR {
            j11.try_inverse().and_then(|i11| {
                let arm = i11 * v;
                j22.try_inverse().map(|i22| (arm, -(i22 * (j21 * arm))))
            })
        } else {
            None
        };
        match exact {
            Some((arm, wrist)) => {
                out.q_dot_rep[..3].copy_from_slice(arm.as_slice());
                out.q_dot_rep[3..].copy_from_slice(wrist.as_slice());
            }
            None => {
                // On an exact singularity J⁻¹ does not exist: damp instead.
                out.damped_fallback = true;
                let wp = WdlsParams {
                    singular_value_threshold: params.dls.singular_value_threshold,
                    max_damping: params.dls.max_damping,
                };
                self.jd_dyn.copy_from(jd);
                let x = Vector6::new(v.x, v.y, v.z, 0.0, 0.0, 0.0);
                let _ = self.wdls.solve(
                    &self.jd_dyn,
                    &[1.0; 6],
                    &[1.0; 6],
                    &wp,
                    &x,
                    &mut out.q_dot_rep,
                );
            }
        }
    }
}
