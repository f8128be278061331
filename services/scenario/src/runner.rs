//! The lockstep runner: the pipeline's pure stages in one process on a simulated clock.
//!
//! Every driver period (`driver.rate_hz`), at scenario clock `t_ns` (starting at
//! [`START_NS`]), the stage cycles of [`dapf_pipeline`] — the same code the `dapf-driver`,
//! `dapf-apf`, `dapf-camera` and `dapf-segmentation` processes bind to iceoryx2 — bound to
//! in-memory buffers:
//!
//! 1. [`DriverCycle::read`] of the [`SimBackend`] → the joint state, published;
//! 2. when due (`apf.rate_hz`), [`ApfCycle::step`] on that joint state → the latest
//!    `ApfCommand`, stamped `t_ns`;
//! 3. [`DriverCycle::control`] with the latest command.
//!
//! Then, camera by camera (`[camera]`, or each of `[cameras.*]` — `dapf scenario
//! --cameras`), every camera period (its `rate_hz`) that has come due: [`CameraCycle::step`]
//! with the latest joint state, [`SegmentationCycle::ready`] and
//! [`SegmentationCycle::step`] on that frame, and, `scenario.perception_delay_frames`
//! camera periods later, [`ApfCycle::take_frame`] of the segmented frame for that camera. Frames pass
//! as the processes send them (the same [`FrameHeader`]s and pixels), so the APF sees
//! exactly what it would see over iceoryx2.
//!
//! Departures from the live system, all deterministic and all in the binding: no IPC
//! latency (the APF acts on the joint state of the same driver cycle; the live APF sees it
//! up to one APF period later), the APF takes in a frame when it arrives rather than at
//! its next cycle (the same frame either way: its next step is the first to use it), and no
//! scheduling jitter. `dapf-processes`' lockstep test drives the process shells over
//! iceoryx2 in this order and gets this trace bit for bit. Each cycle is recorded as a [`Sample`] with ground truth the
//! processes cannot see: the surface separation between the robot body and the operator
//! ([`dapf_scene::min_separation`]), det of the TCP Jacobian and the singular factors.
//! Only the wall-clock step times ([`std::time::Instant`] around the APF and driver steps)
//! differ between two runs of the same configuration.

use std::time::Instant;

use dapf_camera::Operator;
use dapf_driver::{DriveMode, SimBackend, Task};
use dapf_ipc_types::{ApfCommand, FrameHeader, JointState};
use dapf_kinematics::{forward_kinematics, tcp_jacobian, DecoupledModel, Model, Workspace};
use dapf_pipeline::{
    frame_phase_ns, load_body, load_model, period_ns, ApfCycle, CameraCycle, DriverCycle,
    SegmentationCycle,
};
use dapf_report::{Mode, RunMeta, Sample, Trace};
use dapf_scene::{min_separation, RobotBody};
use nalgebra::Matrix6;

use crate::config::StageConfigs;

/// Scenario clock at the first cycle, ns (1 s: stamps of 0 never occur).
pub const START_NS: u64 = 1_000_000_000;

/// One run to do: what, with which configuration, for how long.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSpec {
    /// `scenario/variant`, e.g. `holding/pivoting-off`.
    pub name: String,
    /// The seed (already applied to the configuration's noise and paths).
    pub seed: u64,
    /// Scenario time simulated, s.
    pub duration_s: f64,
    /// What the run tests, one line (for the report).
    pub purpose: String,
    /// The stage configurations of the run.
    pub stages: StageConfigs,
}

/// Why a [`Runner`] could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunnerBuildError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ScenarioConfigError),
    /// The robot model could not be loaded (`robot.model` / `robot.urdf`).
    #[error("{0}")]
    Robot(String),
    /// A stage refused its configuration.
    #[error("{stage}: {reason}")]
    Stage {
        /// `camera`, `segmentation`, `apf`, `task`, `driver` or `driver.sim`.
        stage: &'static str,
        /// The stage's error, naming the key.
        reason: String,
    },
    /// `duration_s` is not a positive finite number of at most a day.
    #[error("duration_s = {0} must be in (0, 86400]")]
    Duration(f64),
}

/// Why a cycle failed (the run stops there).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunnerStepError {
    /// A stage step returned an error.
    #[error("t = {t_s:.3} s: {stage}: {reason}")]
    Stage {
        /// Scenario time, s.
        t_s: f64,
        /// The stage.
        stage: &'static str,
        /// Its error.
        reason: String,
    },
}

/// One camera of the run: its camera and segmentation cycles (a camera process and a
/// segmentation process of the live system), its buffers and the frames in flight.
struct View {
    camera: CameraCycle,
    segmentation: SegmentationCycle,
    period_ns: u64,
    /// Where its frames fall in the period ([`frame_phase_ns`]).
    phase_ns: u64,
    /// Frames taken so far.
    frame_index: u64,
    depth: Vec<u16>,
    color: Vec<u8>,
    workpieces: Vec<u16>,
    delayed: Vec<ObstacleFrame>,
}

/// A frame between the segmentation and the APF (`scene/obstacles`): header and obstacle
/// depth; `None` when the segmentation produced nothing for that camera frame.
struct ObstacleFrame {
    header: Option<FrameHeader>,
    depth: Vec<u16>,
}

/// The composed pipeline of one run. Allocates in [`Runner::new`] (and the trace grows
/// by one sample per cycle); the stage cycles allocate nothing.
pub struct Runner {
    meta: RunMeta,
    cycles: u64,
    cycle: u64,
    // Periods and clock.
    driver_period_ns: u64,
    apf_period_ns: u64,
    dt_s: f64,
    next_apf_ns: u64,
    // Stage cycles.
    driver: DriverCycle<SimBackend>,
    apf: ApfCycle,
    /// Every camera with its segmentation and frames in flight.
    views: Vec<View>,
    // In-memory "services": the latest sample of each.
    command: Option<ApfCommand>,
    joint_state: Option<JointState>,
    // Ground truth.
    model: Model,
    ws: Workspace,
    decoupled: DecoupledModel,
    truth_body: RobotBody,
    truth_operator: Operator,
    ws_ref: Workspace,
    /// Body points (capsule ends) of the previous cycle, for the point speeds.
    body_points: Vec<[f64; 3]>,
    trace: Trace,
}

/// The robot body of a run's configuration (`[robot]`, `[robot.body]`, drawn in
/// `camera.robot.color_bgr`): the capsules the camera draws, the segmentation filters out
/// and the ground truth measures (the scenes are laid out against it too).
///
/// # Errors
/// [`RunnerBuildError::Robot`] when the body cannot be loaded or does not fit the model.
pub fn robot_body(model: &Model, stages: &StageConfigs) -> Result<RobotBody, RunnerBuildError> {
    let body = load_body(&stages.robot, model, None)
        .map_err(|e| RunnerBuildError::Robot(e.to_string()))?;
    RobotBody::new(model, &body, 0.0, stages.camera.robot.color_bgr)
        .map_err(|e| RunnerBuildError::Robot(format!("robot.body: {e}")))
}

/// The points that bound the speed of a body part: a capsule's two ends (every point of a
/// rigid segment moves at most as fast as the faster end), another shape's centre.
fn anchors(object: &dapf_scene::SceneObject) -> [[f64; 3]; 2] {
    match object.shape {
        dapf_scene::Shape::Capsule(c) => [c.a, c.b],
        dapf_scene::Shape::Sphere(s) => [s.center; 2],
        dapf_scene::Shape::Box(b) => [b.center; 2],
    }
}

fn stage_err(stage: &'static str) -> impl Fn(&dyn std::fmt::Display) -> RunnerBuildError {
    move |e| RunnerBuildError::Stage {
        stage,
        reason: e.to_string(),
    }
}

impl Runner {
    /// Builds every stage of `spec` (as the processes' `main`s do) at the task's home.
    ///
    /// # Errors
    /// [`RunnerBuildError`] naming the stage and key that refused the configuration.
    pub fn new(spec: &RunSpec) -> Result<Self, RunnerBuildError> {
        let s = &spec.stages;
        s.validate()?;
        if !(spec.duration_s > 0.0 && spec.duration_s <= 86_400.0) {
            return Err(RunnerBuildError::Duration(spec.duration_s));
        }
        let robot =
            load_model(&s.robot, None).map_err(|e| RunnerBuildError::Robot(e.to_string()))?;
        // The task's tool on the robot: the TCP the APF repels and the metrics measure (the
        // driver's task adds the tool itself).
        let model = s.task.tooled(&robot);
        let truth_body = robot_body(&model, s)?;
        let body = truth_body.body().clone();
        let backend =
            SimBackend::new(&s.driver.sim, s.task.home).map_err(|e| stage_err("driver.sim")(&e))?;
        let driver = DriverCycle::new(s.driver.clone(), &s.task, &robot, backend)
            .map_err(|e| stage_err("driver")(&e))?;
        let cameras = s.camera_views();
        let sizes: Vec<(u32, u32)> = cameras.iter().map(|c| (c.width, c.height)).collect();
        let apf = ApfCycle::new(s.apf.clone(), model.clone(), &body, &sizes)
            .map_err(|e| stage_err("apf")(&e))?;
        let delay = s.scenario.perception_delay_frames as usize;
        let views = cameras
            .iter()
            .enumerate()
            .map(|(index, c)| {
                let pixels = c.pixels();
                // The cameras' frames interleave, as the camera processes' do.
                let phase_ns = frame_phase_ns(index, cameras.len(), period_ns(c.rate_hz));
                Ok(View {
                    camera: CameraCycle::new(c, &model, &body)
                        .map_err(|e| stage_err("camera")(&e))?
                        .phased(phase_ns),
                    segmentation: SegmentationCycle::new(&s.segmentation, c, &model, &body)
                        .map_err(|e| stage_err("segmentation")(&e))?,
                    period_ns: period_ns(c.rate_hz),
                    phase_ns,
                    frame_index: 0,
                    depth: vec![0; pixels],
                    color: vec![0; 3 * pixels],
                    workpieces: vec![0; pixels],
                    delayed: (0..=delay)
                        .map(|_| ObstacleFrame {
                            header: None,
                            depth: vec![0; pixels],
                        })
                        .collect(),
                })
            })
            .collect::<Result<Vec<_>, RunnerBuildError>>()?;
        let truth_operator =
            Operator::new(&s.camera.operator).map_err(|e| stage_err("camera")(&e))?;
        let decoupled = DecoupledModel::new(&model).map_err(|e| stage_err("robot")(&e))?;
        let driver_period_ns = period_ns(s.driver.rate_hz);
        let cycles = (spec.duration_s * 1e9 / driver_period_ns as f64).round() as u64;
        let limits = driver.task().joint_limits();
        let meta = RunMeta {
            scenario: spec.name.clone(),
            controller: match s.apf.controller {
                dapf_apf::ControllerKind::Dapf => "dapf",
                dapf_apf::ControllerKind::Dls => "dls",
            }
            .to_owned(),
            seed: spec.seed,
            rate_hz: s.driver.rate_hz,
            q_min: std::array::from_fn(|j| limits[j].0),
            q_max: std::array::from_fn(|j| limits[j].1),
            velocity_limit_rad_s: s.driver.velocity_limit_rad_s,
            planned_speed_rad_s: std::array::from_fn(|j| {
                s.driver.speed_scale * driver.task().planned_speed_rad_s()[j]
            }),
            timeline_rate: s.driver.speed_scale,
            purpose: spec.purpose.clone(),
        };
        let n = cycles as usize;
        Ok(Self {
            trace: Trace {
                meta: meta.clone(),
                samples: Vec::with_capacity(n),
                apf_step_ns: Vec::with_capacity(n),
                driver_step_ns: Vec::with_capacity(n),
            },
            meta,
            cycles,
            cycle: 0,
            driver_period_ns,
            apf_period_ns: period_ns(s.apf.rate_hz),
            dt_s: 1.0 / s.driver.rate_hz,
            next_apf_ns: START_NS,
            driver,
            apf,
            views,
            command: None,
            joint_state: None,
            ws: Workspace::new(&model),
            ws_ref: Workspace::new(&model),
            body_points: Vec::new(),
            model,
            decoupled,
            truth_body,
            truth_operator,
        })
    }

    /// What the run is.
    #[must_use]
    pub fn meta(&self) -> &RunMeta {
        &self.meta
    }

    /// Driver cycles in the whole run.
    #[must_use]
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// Driver cycles done.
    #[must_use]
    pub fn cycles_done(&self) -> u64 {
        self.cycle
    }

    /// The task being followed.
    #[must_use]
    pub fn task(&self) -> &Task {
        self.driver.task()
    }

    /// The trace so far.
    #[must_use]
    pub fn trace(&self) -> &Trace {
        &self.trace
    }

    /// Runs every remaining cycle; `progress` is called with the cycles done after each
    /// camera frame.
    ///
    /// # Errors
    /// The first [`RunnerStepError`]; the trace up to it is lost.
    pub fn run(mut self, mut progress: impl FnMut(u64)) -> Result<Trace, RunnerStepError> {
        while self.cycle < self.cycles {
            let frames = self.views[0].frame_index;
            self.step()?;
            if self.views[0].frame_index != frames {
                progress(self.cycle);
            }
        }
        Ok(self.trace)
    }

    /// One driver cycle (and the camera frames that came due in it, camera by camera);
    /// records its sample.
    ///
    /// # Errors
    /// [`RunnerStepError`] when a stage step fails.
    pub fn step(&mut self) -> Result<(), RunnerStepError> {
        let t_ns = START_NS + self.cycle * self.driver_period_ns;
        let t_s = (t_ns - START_NS) as f64 * 1e-9;
        let fail = |stage: &'static str| {
            move |e: &dyn std::fmt::Display| RunnerStepError::Stage {
                t_s,
                stage,
                reason: e.to_string(),
            }
        };
        // dapf-driver: read the robot.
        let measured = self.driver.read(t_ns).map_err(|e| fail("driver")(&e))?;
        // dapf-apf: when due, on that joint state.
        if t_ns >= self.next_apf_ns {
            self.next_apf_ns += self.apf_period_ns;
            let started = Instant::now();
            let command = self.apf.step(t_ns, Some(&measured), || t_ns);
            self.trace
                .apf_step_ns
                .push(started.elapsed().as_nanos() as u64);
            if let Some(command) = command.map_err(|e| fail("apf")(&e))? {
                self.command = Some(command);
            }
        }
        // dapf-driver: the core, then the robot.
        let started = Instant::now();
        let written = self.driver.control(t_ns, self.command.as_ref());
        self.trace
            .driver_step_ns
            .push(started.elapsed().as_nanos() as u64);
        written.map_err(|e| fail("driver")(&e))?;
        self.joint_state = Some(measured);
        self.record(t_s).map_err(|e| fail("kinematics")(&e))?;
        // dapf-camera and dapf-segmentation of each camera: every frame that came due.
        for index in 0..self.views.len() {
            loop {
                let view = &self.views[index];
                let stamp_ns = START_NS + view.phase_ns + view.frame_index * view.period_ns;
                if stamp_ns > t_ns {
                    break;
                }
                self.frame(index, stamp_ns)
                    .map_err(|(stage, reason)| RunnerStepError::Stage { t_s, stage, reason })?;
            }
        }
        self.cycle += 1;
        Ok(())
    }

    /// Renders, segments and (after the perception delay) hands to the APF one frame of
    /// camera `index` taken at `stamp_ns`.
    fn frame(&mut self, index: usize, stamp_ns: u64) -> Result<(), (&'static str, String)> {
        let view = &mut self.views[index];
        // dapf-camera.
        let frame = view
            .camera
            .step(
                stamp_ns,
                self.joint_state.as_ref(),
                &mut view.depth,
                &mut view.color,
            )
            .map_err(|e| ("camera", e.to_string()))?;
        view.frame_index += 1;
        // dapf-segmentation, into this frame's slot of the frames in flight.
        let slots = view.delayed.len();
        let slot = &mut view.delayed[(view.frame_index as usize) % slots];
        slot.header = None;
        let ready =
            view.segmentation
                .ready(&frame.depth, Some(&frame.color), self.joint_state.as_ref());
        if let Some(ready) = ready {
            let out = view
                .segmentation
                .step(
                    &ready,
                    &view.depth,
                    Some(&view.color),
                    &mut slot.depth,
                    &mut view.workpieces,
                )
                .map_err(|e| ("segmentation", e.to_string()))?;
            slot.header = out.map(|o| o.header);
        }
        // dapf-apf: the frame segmented `perception_delay_frames` frames ago arrives now.
        let delay = slots - 1;
        if view.frame_index as usize > delay {
            let arriving = &view.delayed[(view.frame_index as usize - delay) % slots];
            let frame = arriving.header.as_ref().map(|h| (h, &arriving.depth[..]));
            self.apf
                .take_frame(index, frame)
                .map_err(|e| ("apf", e.to_string()))?;
        }
        Ok(())
    }

    /// The sample of the cycle just done.
    fn record(&mut self, t_s: f64) -> Result<(), dapf_kinematics::FkError> {
        let state = *self.driver.state();
        let q = state.q;
        forward_kinematics(&self.model, &mut self.ws, &q)?;
        tcp_jacobian(&self.model, &mut self.ws);
        let j = self.ws.jacobian();
        let det_j_tcp = Matrix6::from_fn(|r, c| j[(r, c)]).determinant();
        let sing = self.decoupled.singularity(&self.ws);
        let tcp = self.ws.tcp().translation.vector;
        let out = self.driver.output();
        let q_ref: [f64; 6] = std::array::from_fn(|i| q[i] + out.tracking_error[i]);
        forward_kinematics(&self.model, &mut self.ws_ref, &q_ref)?;
        let tcp_ref = self.ws_ref.tcp().translation.vector;
        let obstacle = self.truth_operator.position_at(t_s);
        let body = self.truth_body.update(&q);
        let shapes = self.truth_operator.shapes_at(t_s);
        let separation_m = min_separation(body, shapes);
        // The tool, the body's last part, is the TCP's surface.
        let tcp_separation_m = min_separation(&body[body.len() - 1..], shapes);
        let first = self.body_points.is_empty();
        let mut max_point_speed_m_s = 0.0f64;
        for (k, p) in body.iter().flat_map(anchors).enumerate() {
            if first {
                self.body_points.push(p);
            } else {
                let prev = &mut self.body_points[k];
                let d = (0..3).map(|i| (p[i] - prev[i]).powi(2)).sum::<f64>().sqrt();
                max_point_speed_m_s = max_point_speed_m_s.max(d / self.dt_s);
                *prev = p;
            }
        }
        let o = self.apf.output();
        self.trace.samples.push(Sample {
            t_s,
            q,
            dq: state.dq,
            q_ref,
            dq_cmd: out.dq_cmd,
            dq_rep: o.q_dot_rep,
            dq_min: o.q_dot_min,
            dq_max: o.q_dot_max,
            tcp: [tcp.x, tcp.y, tcp.z],
            tcp_ref: [tcp_ref.x, tcp_ref.y, tcp_ref.z],
            obstacle,
            separation_m,
            tcp_separation_m,
            max_point_speed_m_s,
            det_j_tcp,
            f_q3: sing.f_q3,
            h_q2q3: sing.h_q2q3,
            g_q5: sing.g_q5,
            f_act: o.f_act,
            repelling: o.tcp_repulsion.iter().any(|v| *v != 0.0),
            scene_unknown: o.scene_unknown,
            mode: match out.mode {
                DriveMode::Tracking => Mode::Tracking,
                DriveMode::Stopping(_) => Mode::Stopping,
                DriveMode::Stopped(_) => Mode::Stopped,
                DriveMode::Fault(_) => Mode::Fault,
            },
            time_scale: out.time_scale,
            loop_index: out.loop_index,
            waypoint: self.driver.task().sample(out.task_time_s).waypoint,
        });
        Ok(())
    }
}
