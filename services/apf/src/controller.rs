//! The controller step.

use dapf_config::apf::{
    ApfSection, ControllerKind, RepulsionMode, SingularDirection, MAX_CONTROL_POINTS,
};
use dapf_depth_space::{
    reference_distance, Camera, DepthImage, DepthSpace, DistanceQuery, PointDistance,
};
use dapf_kinematics::{
    control_point_jacobian, forward_kinematics_unchecked, tcp_jacobian, BodyModel, ControlPoint,
    DecoupledModel, Model, Wdls, WdlsParams, Workspace, FACTOR_JOINTS,
};
use nalgebra::{
    Matrix3, Matrix3x6, Matrix6, Matrix6xX, RowVector6, SMatrix, SVector, Vector3, Vector6,
};

use crate::equations::{
    influence_weight, repulsion_magnitude, singularity_risk, ssm_allowed_speed, stop_risk,
};

/// `CpReport::link` of the TCP control point.
pub const TCP_LINK: usize = usize::MAX;

/// A joint whose motion moves a control point slower than this, m/rad, does not move it:
/// its influence is round-off, whatever its direction (eq. 5.7's dead-band).
const NEGLIGIBLE_LEVER_M: f64 = 1e-3;

/// |det| below which J22 or the TCP's arm block is treated as singular (exact inverse
/// replaced by the damped one).
const SINGULAR_DET: f64 = 1e-9;

/// Damping of the whole-body task levels, m/rad: bounds the joint speed a level may ask
/// for where its rows are nearly dependent on the higher-priority ones.
const TASK_DAMPING: f64 = 0.02;

/// Links (0–5) plus the TCP: the most repulsion tasks of the whole-body mode.
const MAX_TASKS: usize = 7;

/// Anything that answers depth-space distance queries (eq. 5.3–5.5).
pub trait DistanceField {
    /// The distance from `query.point` to the obstacle space.
    fn distance(&self, query: &DistanceQuery) -> PointDistance;

    /// Whether [`DistanceField::distance`] of `query` is a lower bound on the true distance
    /// to every obstacle within ρ (a camera sees the whole ρ-ball: [`dapf_depth_space::covers`]).
    /// A field that knows the whole scene (an analytic one) always does.
    fn covers(&self, query: &DistanceQuery) -> bool {
        let _ = query;
        true
    }

    /// [`DistanceField::distance`] and [`DistanceField::covers`] of one query together (a
    /// depth space answers both from one projection of the point).
    fn distance_covered(&self, query: &DistanceQuery) -> (PointDistance, bool) {
        (self.distance(query), self.covers(query))
    }

    /// [`DistanceField::distance`] of `query` given this field's answer to the same query
    /// without the mean (a depth space then searches for the mean alone:
    /// [`DepthSpace::with_mean`]).
    fn with_mean(&self, query: &DistanceQuery, nearest: &PointDistance) -> PointDistance {
        let _ = nearest;
        self.distance(query)
    }

    /// Whether this field's camera cannot see `point` (base frame) because the robot is in
    /// the way: what it says of that point is the robot filter's guess, not an observation
    /// ([`crate::visibility`]). A field that knows the whole scene never does.
    fn hides(&self, point: &Vector3<f64>) -> bool {
        let _ = point;
        false
    }

    /// The obstacle surface this field has seen on the line of sight through `point`
    /// (base frame): for a camera the surface it measured there, in front of the space
    /// behind it that it counts as occupied
    /// ([`dapf_depth_space::DepthSpace::surface_on_sight`]). A field that knows the whole
    /// scene has seen `point` itself.
    fn surface_on_sight(&self, point: &Vector3<f64>) -> Option<Vector3<f64>> {
        Some(*point)
    }
}

impl DistanceField for DepthSpace {
    fn distance(&self, query: &DistanceQuery) -> PointDistance {
        self.query(query)
    }

    fn covers(&self, query: &DistanceQuery) -> bool {
        DepthSpace::covers(self, query)
    }

    fn distance_covered(&self, query: &DistanceQuery) -> (PointDistance, bool) {
        self.query_covered(query)
    }

    fn with_mean(&self, query: &DistanceQuery, nearest: &PointDistance) -> PointDistance {
        DepthSpace::with_mean(self, query, nearest)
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

    fn covers(&self, query: &DistanceQuery) -> bool {
        dapf_depth_space::covers(self.camera, self.image.width(), self.image.height(), query)
    }
}

/// What the controller knows about the obstacles.
#[derive(Clone, Copy)]
pub enum Scene<'a> {
    /// A fresh obstacle frame, ready for distance queries.
    Known {
        /// The frame's distance field.
        field: &'a dyn DistanceField,
        /// When the camera took the frame, ns (the clock of [`ApfInput::t_ns`]): the
        /// pivoting term and the closing speed differentiate over these stamps.
        frame_ns: u64,
    },
    /// No fresh frame (stale or missing): the speed limits shrink, nothing is repelled.
    Unknown,
}

/// One step's input.
#[derive(Clone, Copy)]
pub struct ApfInput<'a> {
    /// Time of the step, ns.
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
    /// Surface distance to the nearest obstacle (the point's distance less its link
    /// radius, ≥ 0), m; infinite when none within ρ.
    pub d_min: f64,
    /// Risk that limits the joints moving the point (eq. 5.6 with the stop distance, or the
    /// speed-and-separation risk when larger).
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
    /// Activation factor of the singularity terms (1 while anything repels, eq. 6.12).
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
    /// Links whose closest control point repelled (whole-body mode; the TCP not counted).
    pub repelling_links: u8,
    /// Closing speed of the obstacles, m/s, as speed and separation monitoring measured it.
    pub closing_speed_m_s: f64,
    /// Smallest speed-and-separation factor `v_allowed / v_possible` over the control
    /// points (1 = unrestricted, 0 = no approach allowed).
    pub ssm_scale: f64,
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
            repelling_links: 0,
            closing_speed_m_s: 0.0,
            ssm_scale: 1.0,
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
        self.repelling_links = 0;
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

/// What one control point saw this step (reused buffer, no allocation).
#[derive(Clone, Copy, Debug)]
struct CpState {
    /// Position, base frame, m.
    p: Vector3<f64>,
    /// Point Jacobian (linear, 3×6, wrist columns included: docs/equations.md, eq. 5.7).
    jac: Matrix3x6<f64>,
    /// Surface distance, m (infinite: nothing within ρ).
    d: f64,
    /// Unit vector from the point towards the obstacle; zero when unknown.
    towards: Vector3<f64>,
}

impl Default for CpState {
    fn default() -> Self {
        Self {
            p: Vector3::zeros(),
            jac: Matrix3x6::zeros(),
            d: f64::INFINITY,
            towards: Vector3::zeros(),
        }
    }
}

/// The pivoting term's memory (footnote 16 of ch. 5), kept per obstacle frame.
#[derive(Clone, Copy, Debug)]
struct Pivot {
    /// Camera stamp of the frame the direction was first seen on.
    frame_ns: u64,
    /// Repulsion direction on that frame.
    direction: Vector3<f64>,
    /// Rate of turn between the last two frames, 1/s (held until the next frame).
    rate: Vector3<f64>,
}

/// Speed and separation monitoring's memory.
#[derive(Clone, Copy, Debug, Default)]
struct Closing {
    /// Camera stamp and smallest separation of the last frame, m.
    last: Option<(u64, f64)>,
    /// Peak-held closing speed, m/s.
    speed_m_s: f64,
}

/// The controller: an immutable model plus reusable buffers and the pivoting state.
pub struct ApfController {
    model: Model,
    dec: DecoupledModel,
    ws: Workspace,
    wdls: Wdls,
    /// A 6×6 matrix as a dynamic one, for the damped solves.
    j_dyn: Matrix6xX<f64>,
    cp_jac: nalgebra::Matrix3xX<f64>,
    /// The body the control points lie on.
    body: BodyModel,
    cps: [ControlPoint; MAX_CONTROL_POINTS],
    n_cps: usize,
    has_tcp_cp: bool,
    layout: ([u8; 6], bool),
    robot_speed: [f64; 6],
    states: [CpState; MAX_CONTROL_POINTS],
    /// Last known direction towards the obstacle of each control point (for a point that
    /// is inside the obstacle space, where the distance has no direction).
    last_towards: [Option<Vector3<f64>>; MAX_CONTROL_POINTS],
    pivot: Option<Pivot>,
    closing: Closing,
}

impl ApfController {
    /// A controller for a 6-joint UR-type arm whose control points lie on `body` (built for
    /// the same model). Allocates every buffer the steps use.
    pub fn new(model: Model, body: &BodyModel) -> Result<Self, ApfBuildError> {
        if model.dof() != 6 {
            return Err(ApfBuildError::JointCount(model.dof()));
        }
        let dec = DecoupledModel::new(&model)?;
        let robot_speed = std::array::from_fn(|j| model.joints()[j].limits.velocity_rad_s);
        Ok(Self {
            ws: Workspace::new(&model),
            wdls: Wdls::new(6),
            j_dyn: Matrix6xX::zeros(6),
            cp_jac: nalgebra::Matrix3xX::zeros(6),
            cps: [ControlPoint {
                link: 0,
                local: Vector3::zeros(),
                radius_m: 0.0,
            }; MAX_CONTROL_POINTS],
            body: body.clone(),
            n_cps: 0,
            has_tcp_cp: false,
            layout: ([u8::MAX; 6], false),
            robot_speed,
            states: [CpState::default(); MAX_CONTROL_POINTS],
            last_towards: [None; MAX_CONTROL_POINTS],
            pivot: None,
            closing: Closing::default(),
            dec,
            model,
        })
    }

    /// The robot model.
    #[must_use]
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The control points of the last step's layout (the TCP's last when configured).
    #[must_use]
    pub fn control_points(&self) -> &[ControlPoint] {
        &self.cps[..self.n_cps]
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
        out.closing_speed_m_s = 0.0;
        out.ssm_scale = 1.0;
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
        tcp_jacobian(&self.model, &mut self.ws);
        let j_tcp = Matrix6::from_fn(|r, c| self.ws.jacobian()[(r, c)]);

        // Singularity distance and risk (eq. 6.4–6.8).
        let sing = self.dec.singularity(&self.ws);
        let sg = &params.singularity;
        out.d_sing = sing.d_sing;
        out.f_sing = [0.0; 6];
        for j in FACTOR_JOINTS {
            out.f_sing[j] = singularity_risk(sing.d_sing[j], sg.rho0, sg.alpha, sg.lower, sg.upper);
        }

        // Safe speeds q̇max (eq. 5.8), shrunk while the scene is unknown.
        let scale = if out.scene_unknown {
            params.scene_unknown_speed_scale
        } else {
            1.0
        };
        let q_max: [f64; 6] = std::array::from_fn(|j| {
            let safe = params
                .safe_speed_rad_s
                .get(j)
                .copied()
                .unwrap_or(self.robot_speed[j])
                .min(self.robot_speed[j]);
            safe * scale
        });

        // Control points: surface distance and direction (eq. 5.3–5.5).
        let tcp_distance = self.measure(params, input);
        out.n_control_points = self.n_cps;

        // Speed and separation monitoring: the obstacles' closing speed, per frame.
        let closing = match input.scene {
            Scene::Known { frame_ns, .. } if params.ssm.enabled => {
                self.closing_speed(params, frame_ns, input.dq)
            }
            _ => {
                self.closing = Closing::default();
                0.0
            }
        };
        out.closing_speed_m_s = closing;

        // Risks (eq. 5.6 + stop distance, or SSM) and the limits (eq. 5.7–5.8, 6.1, 6.9).
        let mut f_obs_pos = [0.0f64; 6];
        let mut f_obs_neg = [0.0f64; 6];
        for k in 0..self.n_cps {
            let st = self.states[k];
            let mut f = stop_risk(st.d, params.rho_m, params.alpha, params.stop_distance_m);
            if params.ssm.enabled && st.d.is_finite() {
                let allowed = ssm_allowed_speed(
                    st.d,
                    closing,
                    params.ssm.reaction_time_s,
                    params.ssm.stop_time_s,
                    params.ssm.intrusion_m,
                );
                // The fastest the point can approach under the safe speeds.
                let possible: f64 = (0..6).map(|j| st.jac.column(j).norm() * q_max[j]).sum();
                let k_ssm = if possible > 0.0 {
                    (allowed / possible).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                out.ssm_scale = out.ssm_scale.min(k_ssm);
                f = f.max(1.0 - k_ssm);
            }
            out.control_points[k] = CpReport {
                link: if self.has_tcp_cp && k + 1 == self.n_cps {
                    TCP_LINK
                } else {
                    self.cps[k].link
                },
                position: st.p.into(),
                d_min: st.d,
                f_obs: if st.d.is_finite() { f } else { 0.0 },
            };
            if f <= 0.0 || !st.d.is_finite() {
                continue;
            }
            // At risk 1 (inside the stop distance, or no approach allowed by speed and
            // separation monitoring) every joint beyond the dead-band is blocked whole.
            let strict = f >= 1.0;
            for j in 0..6 {
                let col = st.jac.column(j);
                let lever = col.norm();
                if lever < NEGLIGIBLE_LEVER_M {
                    continue;
                }
                if st.towards == Vector3::zeros() {
                    // Inside the obstacle space with no direction ever seen: the strictest
                    // limit, every joint that moves the point, both ways (docs/equations.md).
                    f_obs_pos[j] = f_obs_pos[j].max(f);
                    f_obs_neg[j] = f_obs_neg[j].max(f);
                    continue;
                }
                // eq. 5.7 normalised: the direction cosine of joint j's motion of the point
                // with the direction towards the obstacle, weighted through the dead-band.
                let cos = col.dot(&st.towards) / lever;
                let (band, full) = (params.influence_dead_band, params.influence_full);
                let full = if strict { band } else { full };
                let w_pos = influence_weight(cos, band, full);
                let w_neg = influence_weight(-cos, band, full);
                f_obs_pos[j] = f_obs_pos[j].max(f * w_pos);
                f_obs_neg[j] = f_obs_neg[j].max(f * w_neg);
            }
        }

        // Repulsive TCP velocity (eq. 5.10, 5.11) with the optional pivoting term.
        let v_rep = self.repulsion(params, input, tcp_distance.as_ref());
        out.tcp_repulsion = [v_rep.x, v_rep.y, v_rep.z];
        let mut tasks = [(0.0f64, RowVector6::zeros(), 0.0f64); MAX_TASKS];
        let n_tasks = if params.repulsion == RepulsionMode::WholeBody && !out.scene_unknown {
            self.link_tasks(params, &mut tasks)
        } else {
            0
        };
        out.repelling_links = n_tasks as u8;
        let repelling = v_rep.norm() > 0.0 || n_tasks > 0;
        // eq. 6.12: the singularity terms act only while the robot avoids an obstacle;
        // §6.3.3 ("active only while avoiding the obstacles"), so the f_sing limits too.
        out.f_act = if dapf && repelling { 1.0 } else { 0.0 };

        // Per joint: the singularity limits (eq. 6.9b's f_sing share) and the speeds the
        // repulsion may take as a whole (the safe speeds, capped towards a singular set).
        let mut sing_box = [(0.0f64, 0.0f64); 6];
        let mut approach: [(f64, f64); 6] = std::array::from_fn(|j| (-q_max[j], q_max[j]));
        for j in 0..6 {
            let g = sing.d_sing_gradient[j];
            // f_act is 0 for the DLS-APF: it has no singularity term.
            let fs = out.f_act * out.f_sing[j];
            let (fs_pos, fs_neg) = (
                if g > 0.0 { fs } else { 0.0 },
                if g < 0.0 { fs } else { 0.0 },
            );
            // eq. 6.1, 6.9b
            out.q_dot_max[j] = q_max[j] * (1.0 - (f_obs_pos[j] + fs_pos).min(1.0));
            out.q_dot_min[j] = -q_max[j] * (1.0 - (f_obs_neg[j] + fs_neg).min(1.0));
            sing_box[j] = (-q_max[j] * (1.0 - fs_neg), q_max[j] * (1.0 - fs_pos));
            // Beyond eq. 6.9: while avoiding, no faster towards the singular set than its
            // angular distance over `approach_time_s` (the factor is A·sin of that angle,
            // so the angle is asin(sqrt(1 − d_sing²))): the sigmoid alone starts too late
            // for a joint the repulsion already drives fast.
            let tau = sg.approach_time_s;
            if out.f_act > 0.0 && tau > 0.0 && g != 0.0 {
                let angle = (1.0 - sing.d_sing[j] * sing.d_sing[j])
                    .max(0.0)
                    .sqrt()
                    .asin();
                let cap = angle / tau;
                if g > 0.0 {
                    out.q_dot_max[j] = out.q_dot_max[j].min(cap);
                    approach[j].1 = approach[j].1.min(cap);
                } else {
                    out.q_dot_min[j] = out.q_dot_min[j].max(-cap);
                    approach[j].0 = approach[j].0.max(-cap);
                }
            }
        }

        // Map the repulsion to the joints.
        if repelling {
            // The TCP twist: linear repulsion (+ the arm's singularity repulsion, eq. 6.11)
            // and the angular velocity of the wrist's own singularity repulsion (d-APF).
            let (v, wrist) = if dapf {
                self.singularity_terms(params, input, &sing, &jd, out.f_act, out.f_sing, v_rep)
            } else {
                (v_rep, Vector3::zeros())
            };
            let q_rep = if n_tasks > 0 {
                Self::prioritized(&tasks[..n_tasks], &j_tcp, v, wrist)
            } else if dapf {
                self.dapf_tcp_mapping(params, &j_tcp, &det, v, wrist, &mut out.damped_fallback)
            } else {
                self.dls_mapping(params, &j_tcp, v)
            };
            // The driver adds the repulsion on top of the limited attraction, so bound it
            // here: scaled as a whole into the safe speeds and the approach caps (keeping
            // its direction; near a singular set an exact inverse asks for more), then
            // each joint held to its singularity limit, which the repulsion may not cross.
            let over = (0..6)
                .map(|j| {
                    let (lo, hi) = approach[j];
                    let room = if q_rep[j] > 0.0 { hi } else { -lo };
                    q_rep[j].abs() / room.max(f64::MIN_POSITIVE)
                })
                .fold(0.0, f64::max);
            let scale = if over > 1.0 { 1.0 / over } else { 1.0 };
            for j in 0..6 {
                let (lo, hi) = sing_box[j];
                out.q_dot_rep[j] = (q_rep[j] * scale).clamp(lo, hi);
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

    /// Every control point's Jacobian, surface distance and direction towards the obstacle
    /// into `self.states`; returns the TCP point's distance (with the mean, eq. 5.10).
    fn measure(&mut self, params: &ApfSection, input: &ApfInput) -> Option<PointDistance> {
        let mut tcp_distance = None;
        for k in 0..self.n_cps {
            let cp = self.cps[k];
            let is_tcp = self.has_tcp_cp && k + 1 == self.n_cps;
            let p = control_point_jacobian(&self.model, &self.ws, cp, &mut self.cp_jac);
            let st = &mut self.states[k];
            st.jac.copy_from(&self.cp_jac);
            st.p = p;
            st.d = f64::INFINITY;
            st.towards = Vector3::zeros();
            let Scene::Known { field, .. } = input.scene else {
                self.last_towards[k] = None;
                continue;
            };
            let radius = cp.radius_m;
            // Surface distances up to ρ: the point sits on the link's axis.
            let mut d = field.distance(&DistanceQuery {
                point: p,
                rho_m: params.rho_m + radius,
                mean: is_tcp,
            });
            if !d.d_min_m.is_finite() {
                self.last_towards[k] = None;
                if is_tcp {
                    tcp_distance = Some(d);
                }
                continue;
            }
            d.d_min_m = (d.d_min_m - radius).max(0.0);
            st.d = d.d_min_m;
            // d̂ points from the control point towards the obstacle; inside the obstacle
            // space (d = 0) the mean, then the last known direction stand in.
            let towards = [-d.nearest, -d.mean]
                .into_iter()
                .find(|v| v.norm() > 1e-9)
                .map(|v| v.normalize())
                .or(self.last_towards[k]);
            if let Some(t) = towards {
                st.towards = t;
                self.last_towards[k] = Some(t);
            }
            if is_tcp {
                tcp_distance = Some(d);
            }
        }
        tcp_distance
    }

    /// The obstacles' closing speed (speed and separation monitoring): on each new frame,
    /// the drop of the smallest separation over the frames' stamps less the robot's own
    /// approach speed at that point, peak-held with decay `ssm.closing_speed_hold_s`.
    fn closing_speed(&mut self, params: &ApfSection, frame_ns: u64, dq: &[f64; 6]) -> f64 {
        let nearest = (0..self.n_cps)
            .filter(|&k| self.states[k].d.is_finite())
            .min_by(|&a, &b| self.states[a].d.total_cmp(&self.states[b].d));
        let Some(k) = nearest else {
            self.closing = Closing::default();
            return 0.0;
        };
        let st = self.states[k];
        match self.closing.last {
            Some((t0, _)) if t0 == frame_ns => {}
            Some((t0, s0)) if frame_ns > t0 => {
                let dt = (frame_ns - t0) as f64 * 1e-9;
                let robot_approach = (st.jac * Vector6::from_column_slice(dq)).dot(&st.towards);
                let raw = ((s0 - st.d) / dt - robot_approach).max(0.0);
                let decay = (-dt / params.ssm.closing_speed_hold_s).exp();
                self.closing.speed_m_s = raw.max(self.closing.speed_m_s * decay);
                self.closing.last = Some((frame_ns, st.d));
            }
            _ => {
                self.closing = Closing {
                    last: Some((frame_ns, st.d)),
                    speed_m_s: 0.0,
                };
            }
        }
        self.closing.speed_m_s
    }

    /// Lays the control points out on the body's links when the configuration changed
    /// (fixed storage: no allocation; [`BodyModel::control_points`] keeps one point per
    /// place).
    fn layout_control_points(&mut self, params: &ApfSection) {
        let cp = &params.control_points;
        let mut per_link = [0u8; 6];
        per_link.copy_from_slice(&cp.per_link[..6]);
        if self.layout == (per_link, cp.tcp) {
            return;
        }
        self.n_cps = self.body.control_points(&per_link, cp.tcp, &mut self.cps);
        self.has_tcp_cp = cp.tcp;
        self.layout = (per_link, cp.tcp);
        self.last_towards = [None; MAX_CONTROL_POINTS];
    }

    /// Eq. 5.10–5.11 plus the pivoting vector of footnote 16 (ch. 5):
    /// `v += gain·(Δû/Δt)·|v|`, with Δû/Δt taken between successive obstacle frames over
    /// their camera stamps (docs/equations.md), then capped at v_max.
    fn repulsion(
        &mut self,
        params: &ApfSection,
        input: &ApfInput,
        tcp: Option<&PointDistance>,
    ) -> Vector3<f64> {
        let (Some(d), Scene::Known { frame_ns, .. }) = (tcp, input.scene) else {
            self.pivot = None;
            return Vector3::zeros();
        };
        let mean_norm = d.mean.norm();
        let magnitude =
            repulsion_magnitude(d.d_min_m, params.rho_m, params.alpha, params.v_max_m_s);
        if d.count == 0 || mean_norm == 0.0 || magnitude == 0.0 {
            self.pivot = None;
            return Vector3::zeros();
        }
        // d.mean is the mean of (P − O): it already points away from the obstacle, in the
        // base frame, so eq. 5.12's rotation from the end-effector frame is not needed.
        let direction = d.mean / mean_norm;
        let pivot = match self.pivot {
            Some(p) if p.frame_ns == frame_ns => p,
            Some(p) if frame_ns > p.frame_ns => Pivot {
                frame_ns,
                direction,
                rate: (direction - p.direction) / ((frame_ns - p.frame_ns) as f64 * 1e-9),
            },
            _ => Pivot {
                frame_ns,
                direction,
                rate: Vector3::zeros(),
            },
        };
        self.pivot = Some(pivot);
        let mut v = direction * magnitude;
        if params.pivoting {
            v += pivot.rate * (params.pivot_gain_s * magnitude);
            let n = v.norm();
            if n > params.v_max_m_s {
                v *= params.v_max_m_s / n;
            }
        }
        v
    }

    /// Whole-body repulsion tasks: per link, its closest control point within ρ (the TCP
    /// point excluded: it has the TCP task), as `(distance, n̂ᵀ·J_cp, |v|)` with n̂ the unit
    /// vector away from the obstacle and |v| eq. 5.11's magnitude at that point's distance,
    /// sorted closest first. Returns the count.
    fn link_tasks(
        &self,
        params: &ApfSection,
        tasks: &mut [(f64, RowVector6<f64>, f64); MAX_TASKS],
    ) -> usize {
        let mut best: [Option<usize>; 6] = [None; 6];
        let n_links = self.n_cps - usize::from(self.has_tcp_cp);
        for k in 0..n_links {
            let st = &self.states[k];
            if !st.d.is_finite() || st.towards == Vector3::zeros() {
                continue;
            }
            let link = self.cps[k].link;
            if best[link].is_none_or(|b| st.d < self.states[b].d) {
                best[link] = Some(k);
            }
        }
        let mut n = 0;
        for k in best.into_iter().flatten() {
            let st = &self.states[k];
            let magnitude = repulsion_magnitude(st.d, params.rho_m, params.alpha, params.v_max_m_s);
            if magnitude <= 0.0 {
                continue;
            }
            let away = -st.towards;
            tasks[n] = (st.d, away.transpose() * st.jac, magnitude);
            n += 1;
        }
        tasks[..n].sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        n
    }

    /// d-APF singularity repulsion (eq. 6.10–6.11): per joint
    /// `f_act·v_sing,max·f_sing,j/l_j`. Returns the TCP's linear target, `v_rep` plus the arm
    /// joints' repulsion mapped to task space with the decoupled J (eq. 6.11, 6.13), and the
    /// wrist joints' own repulsion (joint space), which eq. 6.13's zero angular row would
    /// drop (docs/equations.md: kept, with the arm compensating so the TCP still moves as asked).
    #[allow(clippy::too_many_arguments)]
    fn singularity_terms(
        &self,
        params: &ApfSection,
        input: &ApfInput,
        sing: &dapf_kinematics::Singularity,
        jd: &Matrix6<f64>,
        f_act: f64,
        f_sing: [f64; 6],
        v_rep: Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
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
            if f_sing[j] == 0.0 || lengths[j] <= 0.0 {
                continue;
            }
            let sign = match sg.direction {
                // Away from the singular set: against the gradient of d_sing.
                SingularDirection::Away => -sing.d_sing_gradient[j].signum(),
                SingularDirection::OpposeVelocity => -input.dq[j].signum(),
            };
            q_sing[j] = sign * f_act * sg.v_max_m_s * f_sing[j] / lengths[j]; // eq. 6.10
        }
        // eq. 6.11: the decoupled J has J12 = 0, so the linear part comes from the arm.
        let x_sing = jd * q_sing;
        (
            v_rep + x_sing.fixed_rows::<3>(0),
            q_sing.fixed_rows::<3>(3).into_owned(),
        )
    }

    /// d-APF mapping (eq. 6.13 as docs/equations.md corrects it): the TCP moves exactly at `v` and
    /// the tool turns only by the wrist's own singularity repulsion `wrist`:
    /// `q̇_wrist = wrist − J22⁻¹·J21·q̇_arm` and `(J_E,arm − J_E,wrist·J22⁻¹·J21)·q̇_arm =
    /// v − J_E,wrist·wrist`, with J21, J22 the angular blocks (the same in the decoupled and
    /// the TCP Jacobian). On a singular block the damped solve of the same twist stands in.
    fn dapf_tcp_mapping(
        &mut self,
        params: &ApfSection,
        j_tcp: &Matrix6<f64>,
        det: &dapf_kinematics::DecoupledDet,
        v: Vector3<f64>,
        wrist: Vector3<f64>,
        damped: &mut bool,
    ) -> Vector6<f64> {
        let a: Matrix3<f64> = j_tcp.fixed_view::<3, 3>(0, 0).into_owned();
        let bw: Matrix3<f64> = j_tcp.fixed_view::<3, 3>(0, 3).into_owned();
        let j21: Matrix3<f64> = j_tcp.fixed_view::<3, 3>(3, 0).into_owned();
        let j22: Matrix3<f64> = j_tcp.fixed_view::<3, 3>(3, 3).into_owned();
        let exact = (det.det_j22.abs() > SINGULAR_DET)
            .then(|| j22.try_inverse())
            .flatten()
            .and_then(|i22| {
                let m = a - bw * i22 * j21;
                (m.determinant().abs() > SINGULAR_DET)
                    .then(|| m.try_inverse())
                    .flatten()
                    .map(|im| {
                        let arm = im * (v - bw * wrist);
                        let w = wrist - i22 * (j21 * arm);
                        Vector6::new(arm.x, arm.y, arm.z, w.x, w.y, w.z)
                    })
            });
        exact.unwrap_or_else(|| {
            // On an exact singularity the inverse does not exist: damp instead.
            *damped = true;
            let omega = j22 * wrist;
            let t = Vector6::new(v.x, v.y, v.z, omega.x, omega.y, omega.z);
            self.damped_solve(params, j_tcp, &t, &[1.0; 6])
        })
    }

    /// DLS-APF mapping (eq. 5.9, 5.13–5.15): `q̇ = J†_wDLS·[v; 0]` on the TCP Jacobian.
    fn dls_mapping(
        &mut self,
        params: &ApfSection,
        j_tcp: &Matrix6<f64>,
        v: Vector3<f64>,
    ) -> Vector6<f64> {
        let weights = if params.dls.joint_weights.is_empty() {
            [1.0; 6]
        } else {
            std::array::from_fn(|j| params.dls.joint_weights[j])
        };
        let x = Vector6::new(v.x, v.y, v.z, 0.0, 0.0, 0.0); // eq. 5.9
        self.damped_solve(params, j_tcp, &x, &weights)
    }

    /// Weighted damped least squares of `j·q̇ = t` (eq. 5.13–5.15).
    fn damped_solve(
        &mut self,
        params: &ApfSection,
        j: &Matrix6<f64>,
        t: &Vector6<f64>,
        weights: &[f64; 6],
    ) -> Vector6<f64> {
        let wp = WdlsParams {
            singular_value_threshold: params.dls.singular_value_threshold,
            max_damping: params.dls.max_damping,
        };
        self.j_dyn.copy_from(j);
        let mut q = [0.0; 6];
        let _ = self
            .wdls
            .solve(&self.j_dyn, weights, &[1.0; 6], &wp, t, &mut q);
        Vector6::from(q)
    }

    /// Whole-body mapping (beyond the thesis): task-priority inverse kinematics
    /// (Siciliano & Slotine's recursive null-space projection, each level damped). First
    /// each link task `n̂ᵀ·J_cp·q̇ = |v|` (one-dimensional: the point moves away from its
    /// obstacle at eq. 5.11's speed and is free in the other directions), closest first;
    /// then the TCP's linear velocity `v`; last its angular velocity `J22·wrist` (zero but
    /// for the d-APF's wrist singularity term), each in the null space of all before it.
    /// A six-joint arm cannot move a link with its TCP pose fixed, so the tool's
    /// orientation gives way first, then the TCP position: safety, then the task.
    fn prioritized(
        tasks: &[(f64, RowVector6<f64>, f64)],
        j_tcp: &Matrix6<f64>,
        v: Vector3<f64>,
        wrist: Vector3<f64>,
    ) -> Vector6<f64> {
        let mut q = Vector6::zeros();
        let mut proj = Matrix6::<f64>::identity();
        for (_, row, speed) in tasks {
            push_task(&mut q, &mut proj, row, &nalgebra::Vector1::new(*speed));
        }
        let linear: Matrix3x6<f64> = j_tcp.fixed_view::<3, 6>(0, 0).into_owned();
        push_task(&mut q, &mut proj, &linear, &v);
        let angular: Matrix3x6<f64> = j_tcp.fixed_view::<3, 6>(3, 0).into_owned();
        let j22: Matrix3<f64> = j_tcp.fixed_view::<3, 3>(3, 3).into_owned();
        push_task(&mut q, &mut proj, &angular, &(j22 * wrist));
        q
    }
}

/// One level of the task-priority solve: `a·q̇ = b` in the null space `proj` of the levels
/// before it, damped (`σ/(σ² + λ²)`, λ = [`TASK_DAMPING`]) so a level whose rows have
/// nearly no freedom left cannot ask for unbounded joint speeds; then `proj` loses the
/// directions this level used. Fixed-size: no allocation.
fn push_task<const R: usize>(
    q: &mut Vector6<f64>,
    proj: &mut Matrix6<f64>,
    a_rows: &SMatrix<f64, R, 6>,
    b_rows: &SVector<f64, R>,
) {
    // Padded to 6×6 with zero rows (singular value 0: skipped), for one fixed-size SVD.
    let mut a = Matrix6::zeros();
    a.fixed_view_mut::<R, 6>(0, 0).copy_from(a_rows);
    let mut b = Vector6::zeros();
    b.fixed_rows_mut::<R>(0).copy_from(b_rows);
    let r = a * *proj;
    let err = b - a * *q;
    let svd = r.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return;
    };
    for (i, &sigma) in svd.singular_values.iter().enumerate() {
        if sigma < 1e-9 {
            continue;
        }
        let ui = u.column(i);
        let vi = v_t.row(i).transpose();
        let gain = ui.dot(&err) * sigma / (sigma * sigma + TASK_DAMPING * TASK_DAMPING);
        *proj -= vi * vi.transpose();
        *q += vi * gain;
    }
}
