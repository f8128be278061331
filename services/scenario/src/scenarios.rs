//! The chapter 8 experiments as runs: each scenario, its variants, what each variant lays
//! over the base configuration (`config/default.toml` or `-c FILE`) and what it tests.
//!
//! | scenario | variants | thesis | what | tests |
//! |---|---|---|---|---|
//! | `holding` | `pivoting-off`, `pivoting-on` | 8.4, Figs. 8.12–8.13 | hold the task's home pose while a green sphere (r = 0.1 m) comes along the approach direction of [`crate::geometry`] (the TCP the nearest part, no part of the arm in the sphere's shadow) until its surface is 0.2 m from the TCP, stays 1 s, pushes 0.1 m further at 0.05 m/s (2 s) and leaves; 14 s | the held TCP retreats from a sphere pushed at it and returns; pivoting off/on |
//! | `holding` | `occluded` | — | the pivoting-off push, but from the direction where the sphere at its nearest hides the most of the upper arm from the first camera (at least a quarter; the TCP still the nearest part) | occlusion: with one camera the hidden upper arm reads about 0 and blocks the shoulder and elbow; with two (`--cameras 2`) the second camera sees it and the TCP retreats as in `pivoting-off` |
//! | `holding` | `stretched` | 8.4 | the same at a stretched hold (home's TCP moved along its horizontal radial to where \|f(q3)\| = sin 35°, i.e. q3 ≈ 35° on the UR10e), the sphere coming from the base side (within 60° of the horizontal inward direction), pushing the TCP outwards, towards f(q3) = 0 | the "little arc": retreat without running into the stretched-arm singularity |
//! | `link-aimed` | `forearm-tcp`, `forearm-whole-body` | — | hold home while the sphere comes at the forearm's middle (the forearm the nearest part, nothing shadowed) to 0.2 m, pushes 0.1 m and leaves, as `holding`; with `apf.repulsion` = `tcp` and `whole-body` | whether a link other than the TCP gets out of the way: the thesis's TCP-only repulsion against the whole-body one |
//! | `tracking` | `speed-30`, `speed-100` | 8.5.1, Figs. 8.15–8.17 | 1.5 loops of the task (time for the slowed timeline to finish one) at `task.speed_scale` 0.3 and 1.0, no obstacle | tracking accuracy and the speed limits without obstacle |
//! | `tracking-repulsion` | `one`, `two` | 8.5.2, Figs. 8.18–8.19 | 1.5 loops at 0.3 while a sphere comes to 0.2 m of where the reference TCP will be at 25 % of the loop from the camera's left (and, for `two`, another from above at 65 %); as in the thesis, `one` runs without and `two` with the pivoting term | repulsion while tracking, and the return to the path |
//! | `pickplace` | `none`, `static`, `dynamic` | 8.2, Figs. 8.3–8.5 | the battery-sorting loop `--cycles` times: no obstacle; a green sphere (r = 0.1 m) resting 0.4 m to the camera's left of the place area, 0.25 m above the table; the person of `[camera.operator]` walking in and out (repeating) | the thesis's task with no, a static and a dynamic obstacle |
//! | `reach-30`, `reach-100` | `none`, `static`, `operator` | 8.2 | one cell per loop, picked at the default pick area and placed, tool down, along the place area's azimuth at 99 % of the arm's reach there (at the place and its approach height, 0.25 m above), 1.5 × `--cycles` loop times (room for a slowed timeline) at `task.speed_scale` 0.3 / 1.0: no obstacle; a sphere (r = 0.1 m) resting 0.15 m (surface) from the TCP of the place's approach pose on the base side, pushing it outwards; a person standing 0.2 m (surface) beside the placing arm from the approach to the retreat of every place | near-singular pick & place: singularity stops (|det J_TCP| < `scenario.det_j_tcp_min`) and speed stops, each costing `scenario.rearm_s` in `task_time_rearm_s` |
//! | `random` | `000` … | — | `scenario.random_runs` short holds (`scenario.random_duration_s`) of random poses near home (±0.15/0.25 m, the tool tilted up to 1 rad towards the wrist set g(q5) = 0), each with a sphere (r 0.08–0.15 m) coming at 0.1–1.0 m/s from 0.9 m towards a point drawn uniformly along the body's capsule axes, from the inner or the outer side ±1 rad, stopping where its surface gap to the (unmoved) body is 0.1–0.3 m, staying 0.3–0.8 s and leaving as fast; a run lasts long enough for the sphere to leave; all drawn from `--seed` | avoidance of obstacles aimed anywhere at the arm, at any speed |
//!
//! Every run takes the controller and the seed of the options: `apf.controller` and
//! `camera.noise.seed` are overwritten. The thesis's own experiments (`holding/pivoting-*`,
//! `tracking`, `tracking-repulsion`, `pickplace`) run with its TCP-only repulsion
//! (`apf.repulsion = "tcp"`, eq. 5.10); the others (`holding/stretched`, `reach-*`,
//! `random`) with the configured mode, the product's, and `link-aimed` with both. The held scenes and `reach-*/static` choose their
//! approach direction for the robot and camera of the base configuration
//! ([`crate::geometry`]), so they stay faithful for the SUPSI arm (`[robot] model =
//! "supsi"`) or another camera pose, and refuse to build when no direction keeps the rules.
//!
//! The thesis's Table 8.4 finds d-APF's cycles about 40 % shorter than DLS-APF's with and
//! without an obstacle alike: a property of its simulation's time base, not of the control
//! law. On the lockstep clock both controllers follow the same reference timeline, so that
//! difference is not reproducible here; `reach-*` report what does differ, the stops and
//! their re-arm time.

use dapf_apf::{ControllerKind, RepulsionMode};
use dapf_camera::{OperatorConfig, OperatorShape, Waypoint, PICK_AREA, PLACE_AREA, TABLE_TOP_Z};
use dapf_depth_space::Camera;
use dapf_driver::{Task, WaypointConfig};
use dapf_kinematics::{closest_on_segment, forward_kinematics, roll_pitch_yaw, Frame, Model};
use dapf_scene::min_separation;
use nalgebra::{Rotation3, Translation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{RunSection, StageConfigs};
use crate::geometry::{approach_margin, capsules, shadowed_share, ApproachRules, BodyCapsule};
use crate::runner::{robot_body, RunSpec};

/// The scenario names, in the order `all` runs them.
pub const SCENARIOS: [&str; 8] = [
    "holding",
    "link-aimed",
    "tracking",
    "tracking-repulsion",
    "pickplace",
    "reach-30",
    "reach-100",
    "random",
];

/// Radius of the held scenes' sphere, m.
const HOLD_RADIUS_M: f64 = 0.1;
/// Surface distance of the held scenes' sphere from the aimed point before the push, m.
const HOLD_GAP_M: f64 = 0.2;
/// How far the held scenes' sphere pushes on, m.
const PUSH_M: f64 = 0.1;
/// How fast it pushes, m/s.
const PUSH_M_S: f64 = 0.05;
/// Start distance of an approach (sphere centre from the aimed point), m.
const FAR_M: f64 = 0.9;
/// Surface gap of `reach-*/static`'s sphere from the TCP at the place's approach pose, m.
const STATIC_GAP_M: f64 = 0.15;
/// Share of the arm's reach the `reach-*` scenes place at.
const REACH_SHARE: f64 = 0.99;

/// Where the spheres of `holding` and `tracking-repulsion` come from: the camera's left
/// (base −x), across its line of sight. (A sphere coming along the line of sight would
/// shadow the arm behind it, and the depth space counts occluded space as occupied.)
const SIDE: Vector3<f64> = Vector3::new(-1.0, 0.0, 0.0);

/// What the command line chose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Options {
    /// The controller every run uses.
    pub controller: ControllerKind,
    /// Noise seed and the seed of the random paths.
    pub seed: u64,
    /// Loops of the `pickplace` task, `1..=1000`.
    pub cycles: u32,
}

/// What each scene tests, one line, by run name (the table above says the same).
fn purpose_of(name: &str) -> &'static str {
    match name.split('/').next().unwrap_or_default() {
        "holding" if name.ends_with("/occluded") => {
            "the holding push from where the sphere hides the upper arm from the first camera: frozen with one camera, a retreat as in pivoting-off with two (--cameras 2)"
        }
        "holding" if name.ends_with("/stretched") => {
            "the 'little arc': a stretched hold pushed outwards retreats without running into the stretched-arm singularity"
        }
        "holding" => {
            "the held TCP retreats from a sphere pushed at it (0.1 m at 0.05 m/s) and returns (8.4)"
        }
        "link-aimed" => "a sphere pushed at the forearm, not the TCP, is avoided (whole-body repulsion)",
        "tracking" => "tracking accuracy and the speed limits without obstacle (8.5.1)",
        "tracking-repulsion" => "repulsion while tracking and the return to the path (8.5.2)",
        "pickplace" => "the thesis's pick & place with no, a static and a dynamic obstacle (8.2)",
        "reach-30" | "reach-100" => {
            "near-singular pick & place at 99 % of the reach: singularity and speed stops, re-arms, task time (8.2)"
        }
        "random" => "obstacles aimed anywhere at the arm at 0.1-1.0 m/s",
        _ => "",
    }
}

/// Why the runs of a scenario cannot be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioBuildError {
    /// Not one of [`SCENARIOS`] (nor `all`).
    #[error("unknown scenario {0:?}: expected one of {list}, all", list = SCENARIOS.join(", "))]
    Unknown(String),
    /// `--cycles` out of range.
    #[error("--cycles {0} outside [1, 1000]")]
    Cycles(u32),
    /// The robot model of `[robot]` could not be loaded.
    #[error("{0}")]
    Robot(String),
    /// The task of a scenario could not be built (its IK, its limits), or its scene cannot
    /// be laid out (no approach direction keeps the rules).
    #[error("{scenario}: {reason}")]
    Task {
        /// The run.
        scenario: String,
        /// The task's error, naming the key.
        reason: String,
    },
}

/// A sphere of the operator's colour.
/// The direction with the highest `score` among directions every 5° in azimuth and
/// elevation (−90° … 90°), with its score; `score` leaves a direction out with `None`. The
/// first best on ties.
fn best_direction(
    mut score: impl FnMut(&Vector3<f64>) -> Option<f64>,
) -> Option<(f64, Vector3<f64>)> {
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for elevation in (-18..=18).map(|k| f64::from(k) * 5f64.to_radians()) {
        for azimuth in (0..72).map(|k| f64::from(k) * 5f64.to_radians()) {
            let dir = Vector3::new(
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            );
            if let Some(v) = score(&dir) {
                if best.is_none_or(|(b, _)| v > b) {
                    best = Some((v, dir));
                }
            }
        }
    }
    best
}

fn sphere(
    base: &OperatorConfig,
    radius_m: f64,
    path: Vec<Waypoint>,
    start_s: f64,
) -> OperatorConfig {
    OperatorConfig {
        shape: OperatorShape::Sphere { radius_m },
        color_bgr: base.color_bgr,
        path,
        start_s,
        repeat: false,
    }
}

fn at(t_s: f64, position: Vector3<f64>) -> Waypoint {
    Waypoint {
        t_s,
        position: position.into(),
    }
}

/// TCP pose of `q` on `model`.
fn tcp(model: &Model, q: &[f64; 6]) -> Frame {
    let mut ws = dapf_kinematics::Workspace::new(model);
    // Configurations here come from the task (within limits, finite).
    forward_kinematics(model, &mut ws, q).map_or(Frame::identity(), |()| *ws.tcp())
}

/// The builder of every scenario's runs over one base configuration.
pub struct Scenarios {
    base: StageConfigs,
    model: Model,
    options: Options,
}

impl Scenarios {
    /// Scenarios over `base` (validated) with `options`.
    ///
    /// # Errors
    /// [`ScenarioBuildError`] for bad `--cycles` or an unloadable robot model.
    pub fn new(base: &StageConfigs, options: Options) -> Result<Self, ScenarioBuildError> {
        if !(1..=1000).contains(&options.cycles) {
            return Err(ScenarioBuildError::Cycles(options.cycles));
        }
        let model = dapf_pipeline::load_model(&base.robot, None)
            .map_err(|e| ScenarioBuildError::Robot(format!("{e:#}")))?;
        let mut base = base.clone();
        base.apf.controller = options.controller;
        base.camera.noise.seed = options.seed;
        Ok(Self {
            base,
            model,
            options,
        })
    }

    /// The runs of scenario `name` (one of [`SCENARIOS`]).
    ///
    /// # Errors
    /// [`ScenarioBuildError`] for an unknown name or a task that cannot be built.
    pub fn runs(&self, name: &str) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        match name {
            "holding" => self.holding(),
            "link-aimed" => self.link_aimed(),
            "tracking" => self.tracking(),
            "tracking-repulsion" => self.tracking_repulsion(),
            "pickplace" => self.pickplace(),
            "reach-30" => self.reach(name, 0.3),
            "reach-100" => self.reach(name, 1.0),
            "random" => self.random(),
            other => Err(ScenarioBuildError::Unknown(other.to_owned())),
        }
    }

    /// The run of a user-written scene (`dapf scenario run`): this builder's base is the
    /// scene's merged configuration; it runs for `run.duration_s`, holding `task.home`
    /// (a one-waypoint task to home's own pose) when `run.hold`, else the task loop.
    ///
    /// # Errors
    /// [`ScenarioBuildError::Task`] when the task cannot be built.
    pub fn scene(&self, name: &str, run: &RunSection) -> Result<RunSpec, ScenarioBuildError> {
        let mut s = self.base.clone();
        if run.hold {
            let pose = tcp(&s.task.tooled(&self.model), &s.task.home);
            Self::hold(&mut s, &pose, 2.0 * run.duration_s);
        }
        self.task(name, &s)?;
        Ok(RunSpec {
            name: name.to_owned(),
            seed: self.options.seed,
            duration_s: run.duration_s,
            purpose: format!("the user-written scene {name}"),
            stages: s,
        })
    }

    /// The base as the thesis's experiments run it: only the TCP repels (eq. 5.10).
    fn thesis(&self) -> StageConfigs {
        let mut s = self.base.clone();
        s.apf.repulsion = RepulsionMode::Tcp;
        s
    }

    fn spec(&self, name: String, duration_s: f64, stages: StageConfigs) -> RunSpec {
        let purpose = purpose_of(&name).to_owned();
        RunSpec {
            name,
            seed: self.options.seed,
            duration_s,
            purpose,
            stages,
        }
    }

    fn task(&self, scenario: &str, stages: &StageConfigs) -> Result<Task, ScenarioBuildError> {
        Task::new(&self.model, &stages.task, &stages.driver).map_err(|e| ScenarioBuildError::Task {
            scenario: scenario.to_owned(),
            reason: e.to_string(),
        })
    }

    /// `stages` holding `pose` (a one-waypoint task from home with a dwell of `hold_s`).
    fn hold(stages: &mut StageConfigs, pose: &Frame, hold_s: f64) {
        stages.task.waypoints = vec![WaypointConfig {
            name: "hold".to_owned(),
            position: pose.translation.vector.into(),
            rpy: roll_pitch_yaw(&pose.rotation),
            dwell_s: Some(hold_s),
        }];
    }

    /// The camera and the body of `stages` (for laying out a scene against them).
    fn sight(
        &self,
        scene: &str,
        stages: &StageConfigs,
    ) -> Result<(Camera, dapf_scene::RobotBody), ScenarioBuildError> {
        let fail = |e: &dyn std::fmt::Display| ScenarioBuildError::Task {
            scenario: scene.to_owned(),
            reason: e.to_string(),
        };
        let camera = stages.camera.camera().map_err(|e| fail(&e))?;
        let body = robot_body(&self.model, stages).map_err(|e| fail(&e))?;
        Ok((camera, body))
    }

    /// The approach direction (unit, from `target` out to where the sphere comes from) that
    /// keeps `rules` best with the arm at `q`, among directions every 5° in azimuth and
    /// elevation (−90° … 90°) within `max_angle` of `preferred`; the first best on ties.
    #[allow(clippy::too_many_arguments)]
    fn approach(
        &self,
        scene: &str,
        stages: &StageConfigs,
        q: &[f64; 6],
        target: &Vector3<f64>,
        rules: &ApproachRules,
        preferred: &Vector3<f64>,
        max_angle: f64,
    ) -> Result<Vector3<f64>, ScenarioBuildError> {
        let (camera, mut body) = self.sight(scene, stages)?;
        let body: Vec<BodyCapsule> = capsules(body.update(q));
        let best = best_direction(|dir| {
            (dir.angle(preferred) <= max_angle)
                .then(|| approach_margin(&body, &camera, target, dir, rules))
        });
        match best {
            Some((margin, dir)) if margin > 0.0 => Ok(dir),
            best => Err(ScenarioBuildError::Task {
                scenario: scene.to_owned(),
                reason: format!(
                    "no approach direction keeps the aimed part nearest, the arm out of the \
                     sphere's shadow and the sphere in view and above the table (best margin \
                     {:.3} m); move the camera or the hold pose",
                    best.map_or(f64::NEG_INFINITY, |(m, _)| m)
                ),
            }),
        }
    }

    /// The approach direction towards `target` from which the sphere, at its pushed-in
    /// nearest point, hides the most of the upper arm from the first camera while the
    /// aimed part stays the nearest, the sphere in view and above the table (`rules`
    /// without the shadow rule); among directions every 5°, the first best on ties.
    fn occluding(
        &self,
        scene: &str,
        stages: &StageConfigs,
        q: &[f64; 6],
        target: &Vector3<f64>,
        rules: &ApproachRules,
    ) -> Result<Vector3<f64>, ScenarioBuildError> {
        let (camera, mut robot) = self.sight(scene, stages)?;
        let upper_arm = robot
            .body()
            .capsules()
            .iter()
            .position(|c| c.name == "upper_arm");
        let body: Vec<BodyCapsule> = capsules(robot.update(q));
        let eye = camera.to_base(&Vector3::zeros());
        let relaxed = ApproachRules {
            shadow_margin_m: f64::NEG_INFINITY,
            ..*rules
        };
        let nearest = rules.centre_range_m.0;
        let best = best_direction(|dir| {
            (approach_margin(&body, &camera, target, dir, &relaxed) > 0.0).then(|| {
                let centre = target + dir * nearest;
                upper_arm.map_or(0.0, |k| {
                    shadowed_share(&body[k], &eye, &centre, rules.radius_m)
                })
            })
        });
        match best {
            Some((share, dir)) if share >= 0.25 => Ok(dir),
            best => Err(ScenarioBuildError::Task {
                scenario: scene.to_owned(),
                reason: format!(
                    "no approach direction hides a quarter of the upper arm from the camera \
                     (best {:.0} %) while the TCP stays the nearest part; move the camera or \
                     the hold pose",
                    100.0 * best.map_or(0.0, |(s, _)| s)
                ),
            }),
        }
    }

    /// The rules of the held scenes, aimed part within `aimed_within_m` of the target.
    fn hold_rules(stages: &StageConfigs, aimed_within_m: f64) -> ApproachRules {
        ApproachRules {
            radius_m: HOLD_RADIUS_M,
            centre_range_m: (
                HOLD_RADIUS_M + HOLD_GAP_M - PUSH_M,
                HOLD_RADIUS_M + stages.apf.rho_m,
            ),
            aimed_within_m,
            nearest_margin_m: 0.02,
            shadow_margin_m: 0.02,
            floor_z_m: TABLE_TOP_Z + 0.02,
        }
    }

    /// The held scenes' sphere path along `dir` towards `target`: from 0.9 m in 2.8 s to a
    /// surface gap of 0.2 m, 1 s there, 0.1 m further at 0.05 m/s, back out in 2.8 s.
    fn push_path(target: &Vector3<f64>, dir: &Vector3<f64>) -> Vec<Waypoint> {
        let near = HOLD_RADIUS_M + HOLD_GAP_M;
        let push_s = PUSH_M / PUSH_M_S;
        vec![
            at(0.0, target + dir * FAR_M),
            at(2.8, target + dir * near),
            at(3.8, target + dir * near),
            at(3.8 + push_s, target + dir * (near - PUSH_M)),
            at(6.6 + push_s, target + dir * FAR_M),
        ]
    }

    /// A held scene: `stages` holding `q` while a sphere comes along `dir` at `target`.
    fn held(
        &self,
        name: String,
        mut s: StageConfigs,
        q: [f64; 6],
        target: &Vector3<f64>,
        dir: &Vector3<f64>,
    ) -> Result<RunSpec, ScenarioBuildError> {
        const DURATION_S: f64 = 14.0;
        s.task.home = q;
        let pose = tcp(&s.task.tooled(&self.model), &q);
        Self::hold(&mut s, &pose, 2.0 * DURATION_S);
        let path = Self::push_path(target, dir);
        s.camera.operator = sphere(&self.base.camera.operator, HOLD_RADIUS_M, path, 1.0);
        self.task(&name, &s)?;
        Ok(self.spec(name, DURATION_S, s))
    }

    /// The stretched hold: home's TCP pose moved along its horizontal radial (outwards or
    /// in) to where the elbow factor |f(q3)| is sin 35° (q3 ≈ 35° on the UR10e), in 1 cm
    /// steps within ±0.8 m, by the task's IK.
    fn stretched(&self, scene: &str) -> Result<[f64; 6], ScenarioBuildError> {
        let fail = |reason: String| ScenarioBuildError::Task {
            scenario: scene.to_owned(),
            reason,
        };
        let target = 35f64.to_radians().sin();
        let decoupled =
            dapf_kinematics::DecoupledModel::new(&self.model).map_err(|e| fail(e.to_string()))?;
        let mut ws = dapf_kinematics::Workspace::new(&self.model);
        let home = tcp(&self.base.task.tooled(&self.model), &self.base.task.home);
        let p = home.translation.vector;
        let radial = Vector3::new(p.x, p.y, 0.0).normalize();
        let mut best: Option<(f64, [f64; 6])> = None;
        for k in -80..=80 {
            let pose = Frame::from_parts(
                Translation3::from(p + radial * (f64::from(k) * 0.01)),
                home.rotation,
            );
            let mut s = self.base.clone();
            Self::hold(&mut s, &pose, 1.0);
            let Ok(task) = Task::new(&self.model, &s.task, &s.driver) else {
                continue;
            };
            let q = task.joint_waypoints()[1];
            if forward_kinematics(&self.model, &mut ws, &q).is_err() {
                continue;
            }
            let miss = (decoupled.singularity(&ws).f_q3.abs() - target).abs();
            if best.is_none_or(|(m, _)| miss < m) {
                best = Some((miss, q));
            }
        }
        match best {
            Some((miss, q)) if miss < 0.02 => Ok(q),
            _ => Err(fail(
                "no pose on the radial of task.home's TCP has |f(q3)| = sin 35 deg within reach"
                    .to_owned(),
            )),
        }
    }

    fn holding(&self) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        let home = self.base.task.home;
        let tooled = self.base.task.tooled(&self.model);
        let p = tcp(&tooled, &home).translation.vector;
        let rules = Self::hold_rules(&self.base, 0.08);
        let any = Vector3::new(-1.0, 0.0, 0.0);
        let dir = self.approach(
            "holding",
            &self.base,
            &home,
            &p,
            &rules,
            &any,
            std::f64::consts::PI,
        )?;
        let mut runs = Vec::new();
        for (variant, pivoting) in [("pivoting-off", false), ("pivoting-on", true)] {
            let mut s = self.thesis();
            s.apf.pivoting = pivoting;
            runs.push(self.held(format!("holding/{variant}"), s, home, &p, &dir)?);
        }
        // The occluded hold: the same push, from where the sphere hides the upper arm
        // from the first camera (its points then read about 0; a second camera sees them).
        let name = "holding/occluded";
        let dir = self.occluding(name, &self.base, &home, &p, &rules)?;
        runs.push(self.held(name.to_owned(), self.thesis(), home, &p, &dir)?);
        // The stretched hold, pushed outwards: the sphere on the base side of the TCP.
        let name = "holding/stretched".to_owned();
        let q = self.stretched(&name)?;
        let p = tcp(&tooled, &q).translation.vector;
        let inwards = -Vector3::new(p.x, p.y, 0.0).normalize();
        let dir = self.approach(
            &name,
            &self.base,
            &q,
            &p,
            &rules,
            &inwards,
            75f64.to_radians(),
        )?;
        runs.push(self.held(name, self.base.clone(), q, &p, &dir)?);
        Ok(runs)
    }

    fn link_aimed(&self) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        let home = self.base.task.home;
        let mut ws = dapf_kinematics::Workspace::new(&self.model);
        forward_kinematics(&self.model, &mut ws, &home).map_err(|e| ScenarioBuildError::Task {
            scenario: "link-aimed/forearm".into(),
            reason: e.to_string(),
        })?;
        // The forearm: from the elbow (joint 3) to the first wrist joint.
        let (elbow, wrist) = (ws.axis_point(2), ws.axis_point(3));
        let target = 0.5 * (elbow + wrist);
        let rules = Self::hold_rules(&self.base, 0.35 * (wrist - elbow).norm());
        let name = "link-aimed/forearm".to_owned();
        let any = Vector3::new(-1.0, 0.0, 0.0);
        let dir = self.approach(
            &name,
            &self.base,
            &home,
            &target,
            &rules,
            &any,
            std::f64::consts::PI,
        )?;
        let mut runs = Vec::new();
        for (mode, repulsion) in [
            ("tcp", RepulsionMode::Tcp),
            ("whole-body", RepulsionMode::WholeBody),
        ] {
            let mut s = self.base.clone();
            s.apf.repulsion = repulsion;
            let name = format!("{name}-{mode}");
            runs.push(self.held(name, s, home, &target, &dir)?);
        }
        Ok(runs)
    }

    /// The largest horizontal distance from the base axis along `azimuth` at height `z` the
    /// TCP reaches tool down (bisection on the task's IK, to 1 mm).
    fn reach_at(&self, stages: &StageConfigs, azimuth: f64, z: f64) -> f64 {
        let down = Rotation3::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        let reachable = |r: f64| {
            let mut s = stages.clone();
            let pose = Frame::from_parts(
                Translation3::new(r * azimuth.cos(), r * azimuth.sin(), z),
                down,
            );
            Self::hold(&mut s, &pose, 0.1);
            Task::new(&self.model, &s.task, &s.driver).is_ok()
        };
        let (mut lo, mut hi) = (0.2, 3.0);
        while hi - lo > 1e-3 {
            let mid = 0.5 * (lo + hi);
            if reachable(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    fn reach(&self, scenario: &str, speed: f64) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        const APPROACH_M: f64 = 0.25;
        let z = PLACE_AREA[2];
        let azimuth = PLACE_AREA[1].atan2(PLACE_AREA[0]);
        let r = REACH_SHARE
            * self
                .reach_at(&self.base, azimuth, z + APPROACH_M)
                .min(self.reach_at(&self.base, azimuth, z));
        let (px, py) = (r * azimuth.cos(), r * azimuth.sin());
        let waypoint = |name: &str, x: f64, y: f64, z: f64, dwell_s: Option<f64>| WaypointConfig {
            name: name.to_owned(),
            position: [x, y, z],
            rpy: [std::f64::consts::PI, 0.0, 0.0],
            dwell_s,
        };
        let (kx, ky) = (PICK_AREA[0], PICK_AREA[1]);
        let grip = Some(0.5);
        let mut base = self.base.clone();
        base.task.speed_scale = speed;
        base.task.waypoints = vec![
            waypoint("approach_pick", kx, ky, z + APPROACH_M, None),
            waypoint("pick", kx, ky, z, grip),
            waypoint("retreat_pick", kx, ky, z + APPROACH_M, None),
            waypoint("approach_place", px, py, z + APPROACH_M, None),
            waypoint("place", px, py, z, grip),
            waypoint("retreat_place", px, py, z + APPROACH_M, None),
        ];
        let task = self.task(scenario, &base)?;
        let loop_s = task.loop_duration_s();
        // Room for the slowed timeline of a repelled or paused task.
        let duration = 1.5 * f64::from(self.options.cycles) * loop_s + 1.0;
        let names = task.waypoint_names();
        let index = |n: &str| names.iter().position(|w| w == n).unwrap_or(0);
        let q_approach = task.joint_waypoints()[index("approach_place")];
        let q_place = task.joint_waypoints()[index("place")];
        let tooled = base.task.tooled(&self.model);
        let mut runs = Vec::new();
        for variant in ["none", "static", "operator"] {
            let name = format!("{scenario}/{variant}");
            let mut s = base.clone();
            match variant {
                "none" => s.camera.operator.path.clear(),
                "static" => {
                    // STATIC_GAP_M of surface gap from the TCP at the place's approach pose, on
                    // the base side: it pushes the TCP outwards, towards f(q3) = 0.
                    let p = tcp(&tooled, &q_approach).translation.vector;
                    let rules = ApproachRules {
                        centre_range_m: (
                            HOLD_RADIUS_M + STATIC_GAP_M,
                            HOLD_RADIUS_M + STATIC_GAP_M,
                        ),
                        ..Self::hold_rules(&s, 0.08)
                    };
                    let inwards = -Vector3::new(p.x, p.y, 0.0).normalize();
                    let dir = self.approach(
                        &name,
                        &s,
                        &q_approach,
                        &p,
                        &rules,
                        &inwards,
                        60f64.to_radians(),
                    )?;
                    let c = p + dir * (HOLD_RADIUS_M + STATIC_GAP_M);
                    s.camera.operator = sphere(
                        &self.base.camera.operator,
                        HOLD_RADIUS_M,
                        vec![at(0.0, c)],
                        0.0,
                    );
                }
                _ => {
                    s.camera.operator = self.place_operator(&name, &s, &task, &q_place)?;
                }
            }
            self.task(&name, &s)?;
            runs.push(self.spec(name, duration, s));
        }
        Ok(runs)
    }

    /// A person (the base's `[camera.operator]` shape, or the default person) standing with
    /// 0.2 m of surface separation from the arm at `q_place`, beside it on the side away
    /// from the base and the camera's line of sight, from the approach to the retreat of
    /// the place in every loop; walking 1.5 m in and out in 1.5 s.
    fn place_operator(
        &self,
        name: &str,
        s: &StageConfigs,
        task: &Task,
        q_place: &[f64; 6],
    ) -> Result<OperatorConfig, ScenarioBuildError> {
        const GAP_M: f64 = 0.2;
        let mut operator = self.base.camera.operator.clone();
        if !matches!(operator.shape, OperatorShape::Person { .. }) {
            operator = OperatorConfig::default();
        }
        let (_, mut body) = self.sight(name, s)?;
        let p = tcp(&s.task.tooled(&self.model), q_place).translation.vector;
        let radial = Vector3::new(p.x, p.y, 0.0).normalize();
        // Perpendicular to the arm, on the camera's left (base −x) side.
        let mut side = Vector3::z().cross(&radial);
        if side.x > 0.0 {
            side = -side;
        }
        operator.repeat = false;
        operator.start_s = 0.0;
        let mut probe = operator.clone();
        let objects = body.update(q_place).to_vec();
        let mut separation = |offset: f64| {
            probe.path = vec![at(0.0, p + side * offset)];
            dapf_camera::Operator::new(&probe)
                .map(|mut o| min_separation(&objects, o.shapes_at(0.0)))
                .unwrap_or(f64::NAN)
        };
        // Bisection on the offset: the separation grows with it.
        let (mut lo, mut hi) = (0.0, 2.0);
        if separation(hi).is_nan() || separation(hi) <= GAP_M {
            return Err(ScenarioBuildError::Task {
                scenario: name.to_owned(),
                reason: "the operator cannot stand 0.2 m from the placing arm".into(),
            });
        }
        while hi - lo > 1e-4 {
            let mid = 0.5 * (lo + hi);
            if separation(mid) < GAP_M {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let stand = p + side * hi;
        let out = stand + side * 1.5;
        // From the start of the move to approach_place to the end of retreat_place.
        let names = task.waypoint_names();
        let loop_s = task.loop_duration_s();
        let steps = (loop_s / 0.01).ceil() as usize;
        let in_place = |k: usize| {
            let w = task.sample(k as f64 * 0.01).waypoint;
            matches!(
                names[w].as_str(),
                "approach_place" | "place" | "retreat_place"
            )
        };
        let first = (0..steps).find(|&k| in_place(k)).unwrap_or(0) as f64 * 0.01;
        let last = (0..steps).rev().find(|&k| in_place(k)).unwrap_or(steps) as f64 * 0.01;
        let arrive = (first - 0.5).max(1.6);
        let leave = (last + 1.5).min(loop_s);
        operator.path = vec![
            at(0.0, out),
            at(arrive - 1.5, out),
            at(arrive, stand),
            at(last, stand),
            at(leave, out),
        ];
        // The period of the path is the task loop's.
        if leave < loop_s {
            operator.path.push(at(loop_s, out));
        }
        operator.repeat = true;
        Ok(operator)
    }

    fn tracking(&self) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        let mut runs = Vec::new();
        for (variant, speed) in [("speed-30", 0.3), ("speed-100", 1.0)] {
            let mut s = self.thesis();
            s.task.speed_scale = speed;
            s.camera.operator.path.clear();
            let name = format!("tracking/{variant}");
            let task = self.task(&name, &s)?;
            runs.push(self.spec(name, 1.5 * task.loop_duration_s() + 1.0, s));
        }
        Ok(runs)
    }

    fn tracking_repulsion(&self) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        let mut runs = Vec::new();
        for (variant, approaches, pivoting) in [("one", 1, false), ("two", 2, true)] {
            let mut s = self.thesis();
            s.task.speed_scale = 0.3;
            s.apf.pivoting = pivoting;
            let name = format!("tracking-repulsion/{variant}");
            let task = self.task(&name, &s)?;
            let tooled = s.task.tooled(&self.model);
            let loop_s = task.loop_duration_s();
            let mut path = Vec::new();
            // The second sphere comes from above: from the side it would sweep through
            // the arm on its way to the reference TCP.
            for (share, from) in [(0.25, SIDE), (0.65, Vector3::z())]
                .into_iter()
                .take(approaches)
            {
                let t = share * loop_s;
                let p = tcp(&tooled, &task.sample(t).q).translation.vector;
                let (far, near) = (p + from * 0.9, p + from * 0.2);
                path.extend([
                    at(t - 2.8, far),
                    at(t, near),
                    at(t + 1.0, near),
                    at(t + 3.8, far),
                ]);
            }
            // The approaches are 0.4 loops apart: they overlap only for loops under 17 s.
            if path.windows(2).any(|w| w[1].t_s <= w[0].t_s) || path[0].t_s < 0.0 {
                return Err(ScenarioBuildError::Task {
                    scenario: name,
                    reason: format!(
                        "the task loop of {loop_s:.1} s is too short for the sphere approaches \
                         (needs >= 17 s at task.speed_scale = 0.3)"
                    ),
                });
            }
            s.camera.operator = sphere(&self.base.camera.operator, 0.1, path, 0.0);
            runs.push(self.spec(name, 1.5 * loop_s + 2.0, s));
        }
        Ok(runs)
    }

    fn pickplace(&self) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        let mut runs = Vec::new();
        for variant in ["none", "static", "dynamic"] {
            let mut s = self.thesis();
            let operator = &self.base.camera.operator;
            match variant {
                "none" => s.camera.operator.path.clear(),
                "static" => {
                    let p = Vector3::new(PLACE_AREA[0] - 0.4, PLACE_AREA[1], TABLE_TOP_Z + 0.25);
                    s.camera.operator = sphere(operator, 0.1, vec![at(0.0, p)], 0.0);
                }
                _ => {
                    if operator.path.is_empty() {
                        s.camera.operator = OperatorConfig::default();
                    }
                    s.camera.operator.repeat = true;
                }
            }
            let name = format!("pickplace/{variant}");
            let task = self.task(&name, &s)?;
            let duration = f64::from(self.options.cycles) * task.loop_duration_s() + 1.0;
            runs.push(self.spec(name, duration, s));
        }
        Ok(runs)
    }

    fn random(&self) -> Result<Vec<RunSpec>, ScenarioBuildError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.options.seed);
        let n = self.base.scenario.random_runs;
        let duration = self.base.scenario.random_duration_s;
        let tooled = self.base.task.tooled(&self.model);
        let home = tcp(&tooled, &self.base.task.home);
        let (_, mut body) = self.sight("random", &self.base)?;
        let mut runs = Vec::with_capacity(n as usize);
        let width = (n.max(1) - 1).to_string().len().max(3);
        for i in 0..n {
            let name = format!("random/{i:0width$}");
            // A reachable hold pose near home (a few draws at most).
            let mut drawn = None;
            for _ in 0..20 {
                let offset = Vector3::new(
                    rng.random_range(-0.15..0.15),
                    rng.random_range(-0.25..0.1),
                    rng.random_range(-0.25..0.15),
                );
                let tilt = Rotation3::from_euler_angles(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    0.0,
                );
                let pose = Frame::from_parts(
                    Translation3::from(home.translation.vector + offset),
                    home.rotation * tilt,
                );
                let mut s = self.base.clone();
                Self::hold(&mut s, &pose, 2.0 * duration);
                if let Ok(task) = Task::new(&self.model, &s.task, &s.driver) {
                    drawn = Some((s, task));
                    break;
                }
            }
            let Some((mut s, task)) = drawn else {
                return Err(ScenarioBuildError::Task {
                    scenario: name,
                    reason: "no reachable hold pose near task.home in 20 draws".into(),
                });
            };
            let q = task.joint_waypoints()[1];
            // A point drawn uniformly along the body's capsule axes.
            let body = capsules(body.update(&q));
            let total: f64 = body.iter().map(|c| (c.b - c.a).norm()).sum();
            let mut along = rng.random_range(0.0..total);
            let mut target = body[body.len() - 1].b;
            for c in &body {
                let len = (c.b - c.a).norm();
                if along <= len {
                    target = c.a + (c.b - c.a) * (along / len.max(1e-12));
                    break;
                }
                along -= len;
            }
            // Horizontal unit vector from the base axis out to the target.
            let radial = Vector3::new(target.x, target.y, 0.0);
            let out = if radial.norm() > 1e-6 {
                radial.normalize()
            } else {
                Vector3::new(0.0, -1.0, 0.0)
            };
            // The sphere comes from the inner side (pushing outwards) or the outer side,
            // ±1 rad around it; redrawn (at most 50 times) until it travels 0.3 m or more.
            let mut drawn = None;
            for _ in 0..50 {
                let from = if rng.random_bool(0.5) { -out } else { out };
                let yaw = rng.random_range(-1.0..1.0);
                let pitch = rng.random_range(-0.5..0.8);
                let axis = Vector3::z().cross(&from);
                let dir = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
                    * Rotation3::new(axis.normalize() * pitch)
                    * from;
                let radius = rng.random_range(0.08..0.15);
                // Surface gap to the whole body at the hold pose: the sphere stops there
                // (it touches the arm only if the arm moves into it).
                let gap = rng.random_range(0.1..0.3);
                let clear = |c: &Vector3<f64>| {
                    body.iter()
                        .map(|b| (c - closest_on_segment(c, &b.a, &b.b)).norm() - b.radius)
                        .fold(f64::INFINITY, f64::min)
                        - radius
                };
                // From 0.9 m (farther if another part is nearer there), inwards in 5 mm
                // steps while the gap holds.
                let mut reach = FAR_M;
                while clear(&(target + dir * reach)) < gap && reach < 3.0 {
                    reach += 0.05;
                }
                let far = target + dir * reach;
                while reach > 0.005 && clear(&(target + dir * (reach - 0.005))) >= gap {
                    reach -= 0.005;
                }
                let near = target + dir * reach;
                if (far - near).norm() >= 0.3 {
                    drawn = Some((radius, far, near));
                    break;
                }
            }
            let Some((radius, far, near)) = drawn else {
                return Err(ScenarioBuildError::Task {
                    scenario: name,
                    reason: "no sphere path of 0.3 m or more to the drawn point in 50 draws".into(),
                });
            };
            let speed = rng.random_range(0.1..1.0);
            let stay_s = rng.random_range(0.3..0.8);
            let approach_s = (far - near).norm() / speed;
            let path = vec![
                at(0.0, far),
                at(approach_s, near),
                at(approach_s + stay_s, near),
                at(2.0 * approach_s + stay_s, far),
            ];
            const START_S: f64 = 1.5;
            let needed = START_S + 2.0 * approach_s + stay_s + 0.5;
            s.camera.operator = sphere(&self.base.camera.operator, radius, path, START_S);
            runs.push(self.spec(name, duration.max(needed), s));
        }
        Ok(runs)
    }
}
