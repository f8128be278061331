//! The simulated depth + colour camera: the configured static scene, the robot at the
//! latest joint state and the operator at scenario time, ray-cast by [`dapf_scene::Renderer`]
//! into caller-owned buffers, then depth noise and disparity quantisation. The camera does
//! not move, so the static scene is drawn once, as the renderer's backdrop, and each frame
//! casts only the rays of the robot and the operator.

use dapf_depth_space::Camera;
use dapf_kinematics::{BodyModel, Model};
use dapf_scene::{
    BufferSizeError, DepthNoise, DepthNoiseError, RenderConfig, RenderConfigError, RenderError,
    RenderTarget, Renderer, RobotBody, RobotBodyError, SceneObject,
};

use crate::config::{CameraConfig, CameraConfigError, NoiseConfig};
use crate::operator::{Operator, OperatorConfigError};

/// Caller-owned outputs of one frame, row-major, `width·height` pixels.
#[derive(Debug)]
pub struct FrameOut<'a> {
    /// Depth in depth units (`depth_scale_m`), 0 = no measurement.
    pub depth: &'a mut [u16],
    /// BGR8, 3 bytes per pixel.
    pub color: &'a mut [u8],
    /// Optional ground-truth label image (see [`crate::LABEL_STATIC`] and friends; 0 =
    /// nothing; all 0 from a replay).
    pub labels: Option<&'a mut [u8]>,
}

impl<'a> FrameOut<'a> {
    /// Depth and colour, no labels.
    #[must_use]
    pub fn new(depth: &'a mut [u16], color: &'a mut [u8]) -> Self {
        Self {
            depth,
            color,
            labels: None,
        }
    }
}

/// What a step produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[must_use]
pub struct FrameInfo {
    /// Frames this source has produced before this one.
    pub seq: u64,
    /// Index of the frame in its source: `seq` for the simulation, the file index
    /// (`depth_<index>.png`) for a replay.
    pub source_index: u64,
    /// Whether the robot was drawn (simulation with a joint state and `robot.draw`).
    pub robot_drawn: bool,
    /// The header the frame was recorded with, its stamps mapped to the live clock (an
    /// MCAP replay; `None` for frames made now).
    pub recorded: Option<dapf_ipc_types::SampleHeader>,
}

/// Why [`SimCamera::new`] (or [`crate::CameraSource::new`]) failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CameraBuildError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] CameraConfigError),
    /// The robot body does not fit the model.
    #[error("camera.robot: {0}")]
    Robot(RobotBodyError),
    /// The operator configuration is invalid.
    #[error("camera.operator.{0}")]
    Operator(OperatorConfigError),
    /// The renderer refused `camera.max_range_m`.
    #[error("camera.max_range_m: {0}")]
    Render(RenderConfigError),
    /// The noise settings were refused.
    #[error("camera.noise: {0}")]
    Noise(DepthNoiseError),
    /// The replay directory could not be opened.
    #[error(transparent)]
    Replay(#[from] crate::replay::ReplayOpenError),
    /// The MCAP recording could not be opened.
    #[error(transparent)]
    Mcap(#[from] crate::mcap::McapOpenError),
}

/// Why a camera step produced no frame. Nothing meaningful is in the buffers then.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CameraStepError {
    /// The `depth`, `color` or `labels` buffer does not have the image's size.
    #[error(transparent)]
    BufferSize(#[from] BufferSizeError),
    /// The scenario time or a joint value is NaN or infinite.
    #[error("{what} = {value} is not finite")]
    NotFinite {
        /// `t_s` or `q[i]`.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// The renderer refused the frame (its own buffer check).
    #[error(transparent)]
    Render(#[from] RenderError),
    /// A replay file could not be read or does not match the configuration.
    #[error("{path}: {reason}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A replay without `loop` has given its last frame.
    #[error("replay exhausted after {frames} frames (camera.replay.loop = false)")]
    Exhausted {
        /// Frames in the directory.
        frames: usize,
    },
}

/// Checks the sizes of `out` for a `width`×`height` frame.
pub(crate) fn check_out(
    out: &FrameOut<'_>,
    width: u32,
    height: u32,
) -> Result<(), CameraStepError> {
    let check =
        |buffer, len, channels| BufferSizeError::check(buffer, len, channels, width, height);
    check("depth", out.depth.len(), 1)?;
    check("color", out.color.len(), 3)?;
    if let Some(l) = &out.labels {
        check("labels", l.len(), 1)?;
    }
    Ok(())
}

/// Depth unit → depth unit after disparity quantisation, for every u16 (config
/// [`NoiseConfig`]): d = fx·b / z, rounded to a multiple of `subpixel_px`, back to z. A
/// disparity that rounds to 0 (beyond the stereo range) reads 0.
fn quantisation_table(noise: &NoiseConfig, fx: f64, depth_scale_m: f64) -> Box<[u16]> {
    let fb = fx * noise.baseline_m;
    let step = noise.subpixel_px;
    (0..=u16::MAX)
        .map(|unit| {
            if unit == 0 {
                return 0;
            }
            let z = f64::from(unit) * depth_scale_m;
            let disparity = ((fb / z) / step).round() * step;
            if disparity <= 0.0 {
                return 0;
            }
            let units = (fb / disparity / depth_scale_m).round();
            if units > f64::from(u16::MAX) {
                0
            } else {
                units.max(1.0) as u16
            }
        })
        .collect()
}

/// The simulated camera. Allocates only in [`SimCamera::new`].
#[derive(Debug)]
pub struct SimCamera {
    camera: Camera,
    renderer: Renderer,
    noise: Option<DepthNoise>,
    /// Disparity quantisation, indexed by depth unit (`None`: off).
    quantise: Option<Box<[u16]>>,
    /// This frame's objects (over the static backdrop); capacity for robot + operator.
    scene: Vec<SceneObject>,
    robot: Option<RobotBody>,
    operator: Operator,
    seq: u64,
}

impl SimCamera {
    /// A camera rendering the scene of `cfg` with `model`'s arm, its shape `body`.
    ///
    /// # Errors
    /// [`CameraBuildError`] when `cfg` is invalid or the robot body does not fit `model`.
    pub fn new(
        cfg: &CameraConfig,
        model: &Model,
        body: &BodyModel,
    ) -> Result<Self, CameraBuildError> {
        cfg.validate()?;
        let camera = cfg.camera().map_err(CameraConfigError::Camera)?;
        let render = RenderConfig {
            max_range_m: cfg.max_range_m,
            ..RenderConfig::default()
        };
        let mut renderer =
            Renderer::with_config(&camera, render).map_err(CameraBuildError::Render)?;
        let n = &cfg.noise;
        let noise = if n.sigma_at_1m_m > 0.0 || n.dropout > 0.0 {
            Some(DepthNoise::new(n.depth_noise()).map_err(CameraBuildError::Noise)?)
        } else {
            None
        };
        let quantise =
            (n.subpixel_px > 0.0).then(|| quantisation_table(n, cfg.fx, cfg.depth_scale_m));
        let robot = if cfg.robot.draw {
            Some(
                RobotBody::new(model, body, 0.0, cfg.robot.color_bgr)
                    .map_err(CameraBuildError::Robot)?,
            )
        } else {
            None
        };
        let operator = Operator::new(&cfg.operator).map_err(CameraBuildError::Operator)?;
        let statics: Vec<SceneObject> = cfg.objects.iter().map(|o| o.scene_object()).collect();
        renderer.set_backdrop(&statics);
        let robot_objects = robot.as_ref().map_or(0, |r| r.objects().len());
        let scene = Vec::with_capacity(robot_objects + 2);
        Ok(Self {
            camera,
            renderer,
            noise,
            quantise,
            scene,
            robot,
            operator,
            seq: 0,
        })
    }

    /// The camera model (intrinsics, pose in the base frame, depth scale).
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The operator (its shapes at any time, e.g. for separation metrics).
    #[must_use]
    pub fn operator(&self) -> &Operator {
        &self.operator
    }

    /// Renders the frame at scenario time `t_s`: static objects, the robot at `q` (not drawn
    /// when `None` or `camera.robot.draw = false`) and the operator, then noise. The noise
    /// stream continues from frame to frame: the same configuration (seed) and the same
    /// calls give the same frames. Does not allocate.
    ///
    /// # Errors
    /// [`CameraStepError::BufferSize`] for a wrongly sized buffer,
    /// [`CameraStepError::NotFinite`] for a non-finite `t_s` or `q`; nothing is written then.
    pub fn step(
        &mut self,
        t_s: f64,
        q: Option<&[f64; 6]>,
        out: FrameOut<'_>,
    ) -> Result<FrameInfo, CameraStepError> {
        let i = self.camera.intrinsics();
        check_out(&out, i.width, i.height)?;
        if !t_s.is_finite() {
            return Err(CameraStepError::NotFinite {
                what: "t_s",
                value: t_s,
            });
        }
        if let Some(&value) = q.and_then(|q| q.iter().find(|v| !v.is_finite())) {
            return Err(CameraStepError::NotFinite {
                what: "q[i]",
                value,
            });
        }
        self.scene.clear();
        let robot_drawn = match (self.robot.as_mut(), q) {
            (Some(body), Some(q)) => {
                self.scene.extend_from_slice(body.update(q));
                true
            }
            _ => false,
        };
        self.scene.extend_from_slice(self.operator.shapes_at(t_s));
        let FrameOut {
            depth,
            color,
            labels,
        } = out;
        let target = RenderTarget {
            depth: &mut *depth,
            color: Some(color),
            labels,
        };
        self.renderer.render(&self.scene, target)?;
        if let Some(noise) = self.noise.as_mut() {
            noise.apply(depth, self.camera.depth_scale_m());
        }
        if let Some(table) = self.quantise.as_deref() {
            for d in depth.iter_mut() {
                *d = table[usize::from(*d)];
            }
        }
        let seq = self.seq;
        self.seq += 1;
        Ok(FrameInfo {
            seq,
            source_index: seq,
            robot_drawn,
            recorded: None,
        })
    }
}
