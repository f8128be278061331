//! The apf stage: the controller plus every camera's latest obstacle frame and its
//! freshness.
//!
//! What the apf process (and the lockstep scenario runner) drive: frames arrive at camera
//! rate through [`ApfStage::update_frame`] (or are prepared elsewhere and swapped in by
//! [`ApfStage::install_frame`]), steps run at the APF rate through
//! [`ApfStage::step`]. A camera whose latest frame is older than `apf.frame_timeout_ms`
//! drops out of the fusion of the cameras' distances ([`FusedField`]); when no camera has
//! a fresh frame (or none has sent one) the scene is unknown: the controller then limits
//! speed instead of trusting old distances (fail safe, docs/safety.md).

use dapf_depth_space::{
    Camera, DepthImage, DepthSpace, DepthSpaceError, DistanceQuery, PointDistance,
};
use dapf_kinematics::{forward_kinematics_unchecked, BodyModel, Model, Workspace, WorldCapsule};
use nalgebra::Vector3;

use crate::controller::{
    ApfBuildError, ApfController, ApfInput, ApfOutput, ApfStepError, DistanceField, Scene,
};
use crate::fusion::FusedField;
use crate::visibility::robot_hides;
use crate::ApfSection;

/// The frame a step used, for tracing latency end to end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameStamp {
    /// Sequence number of the obstacle frame.
    pub seq: u64,
    /// When the camera took it (the frame's source stamp), ns.
    pub camera_stamp_ns: u64,
    /// The camera frame's own sequence number.
    pub camera_seq: u64,
}

/// What one [`ApfStage::step`] used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub struct StageStep {
    /// The newest frame whose distances the step used; `None` while the scene is unknown.
    pub frame: Option<FrameStamp>,
    /// Age of the newest frame of any camera at the step (`t_ns − camera stamp`), ns;
    /// `None` before the first frame.
    pub frame_age_ns: Option<u64>,
    /// The cameras whose frames the step used: bit `i` for camera `i`.
    pub cameras_used: u32,
}

/// Most cameras a stage fuses.
pub const MAX_CAMERAS: usize = 4;

/// One camera's obstacle frame preprocessed for the distance queries: its depth space,
/// where the camera is, and the frame's stamp.
///
/// What [`ApfStage`] holds per camera, and what a process prepares off its control path:
/// [`PreparedFrame::prepare`] takes 0.2–0.35 ms for 640×480 on the project's VM,
/// [`ApfStage::install_frame`] then swaps it in in O(1). Preparing reuses the buffers
/// (a frame of another size re-allocates them once).
pub struct PreparedFrame {
    space: DepthSpace,
    eye: Vector3<f64>,
    frame: Option<FrameStamp>,
}

impl PreparedFrame {
    /// An empty frame (no stamp) for images of `width × height`.
    ///
    /// # Errors
    /// [`DepthSpaceError`] for an image size the depth space refuses.
    pub fn new(width: u32, height: u32) -> Result<Self, DepthSpaceError> {
        Ok(Self {
            space: DepthSpace::new(width, height)?,
            eye: Vector3::zeros(),
            frame: None,
        })
    }

    /// Preprocesses the obstacle image `image` seen by `model`, stamped `stamp`. On error
    /// the frame is left without a stamp (nothing prepared).
    ///
    /// # Errors
    /// [`DepthSpaceError`] for an image the depth space refuses.
    pub fn prepare(
        &mut self,
        model: &Camera,
        image: &DepthImage<'_>,
        stamp: FrameStamp,
    ) -> Result<(), DepthSpaceError> {
        self.frame = None;
        let (w, h) = (image.width(), image.height());
        if self.space.width() != w || self.space.height() != h {
            self.space = DepthSpace::new(w, h)?;
        }
        self.space.update(model, image)?;
        self.eye = model.to_base(&Vector3::zeros());
        self.frame = Some(stamp);
        Ok(())
    }

    /// The stamp of the frame prepared; `None` when nothing is (or the last
    /// [`PreparedFrame::prepare`] failed).
    #[must_use]
    pub fn stamp(&self) -> Option<FrameStamp> {
        self.frame
    }

    /// Forgets the frame prepared (one that turned out not to be a camera image).
    pub fn clear(&mut self) {
        self.frame = None;
    }
}

/// The controller, the depth space of every camera's latest obstacle frame and its stamp,
/// and the robot's body for what it hides from each camera.
pub struct ApfStage {
    controller: ApfController,
    cameras: Vec<PreparedFrame>,
    body: BodyModel,
    ws: Workspace,
    /// The body's capsules at the step's joint positions (several cameras only).
    robot: Vec<WorldCapsule>,
}

/// One camera's field in a fusion: its depth space, and what the robot at the step's
/// joint positions hides from it ([`robot_hides`]).
struct Seen<'a> {
    space: &'a DepthSpace,
    eye: Vector3<f64>,
    robot: &'a [WorldCapsule],
}

impl DistanceField for Seen<'_> {
    fn distance(&self, query: &DistanceQuery) -> PointDistance {
        self.space.query(query)
    }

    fn covers(&self, query: &DistanceQuery) -> bool {
        self.space.covers(query)
    }

    fn distance_covered(&self, query: &DistanceQuery) -> (PointDistance, bool) {
        self.space.query_covered(query)
    }

    fn with_mean(&self, query: &DistanceQuery, nearest: &PointDistance) -> PointDistance {
        self.space.with_mean(query, nearest)
    }

    fn hides(&self, point: &Vector3<f64>) -> bool {
        robot_hides(&self.eye, self.robot, point)
    }

    fn surface_on_sight(&self, point: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.space.surface_on_sight(point)
    }
}

/// Why a stage could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ApfStageBuildError {
    /// The controller refused the model.
    #[error(transparent)]
    Controller(#[from] ApfBuildError),
    /// The depth space refused the image size.
    #[error(transparent)]
    DepthSpace(#[from] DepthSpaceError),
    /// No camera, or more than [`MAX_CAMERAS`].
    #[error("{0} cameras: a stage fuses 1 to {MAX_CAMERAS}")]
    Cameras(usize),
}

/// A field that is never near (fills the unused slots of the fusion's fixed array).
struct Nothing;

impl DistanceField for Nothing {
    fn distance(&self, _: &DistanceQuery) -> PointDistance {
        PointDistance::none()
    }
}

impl ApfStage {
    /// A stage for `model` with control points on `body` and one camera of obstacle frames
    /// of `width × height` (a frame of another size later re-allocates the depth space
    /// once).
    ///
    /// # Errors
    /// [`ApfStageBuildError`].
    pub fn new(
        model: Model,
        body: &BodyModel,
        width: u32,
        height: u32,
    ) -> Result<Self, ApfStageBuildError> {
        Self::with_cameras(model, body, &[(width, height)])
    }

    /// A stage fusing the obstacle frames of several cameras, of the sizes `frames`
    /// (`width × height` of camera `i`; 1 to [`MAX_CAMERAS`]).
    ///
    /// # Errors
    /// [`ApfStageBuildError`].
    pub fn with_cameras(
        model: Model,
        body: &BodyModel,
        frames: &[(u32, u32)],
    ) -> Result<Self, ApfStageBuildError> {
        if frames.is_empty() || frames.len() > MAX_CAMERAS {
            return Err(ApfStageBuildError::Cameras(frames.len()));
        }
        let cameras = frames
            .iter()
            .map(|&(w, h)| PreparedFrame::new(w, h))
            .collect::<Result<_, DepthSpaceError>>()?;
        Ok(Self {
            ws: Workspace::new(&model),
            controller: ApfController::new(model, body)?,
            cameras,
            body: body.clone(),
            robot: vec![WorldCapsule::default(); body.capsules().len()],
        })
    }

    /// The robot model.
    #[must_use]
    pub fn model(&self) -> &Model {
        self.controller.model()
    }

    /// The number of cameras.
    #[must_use]
    pub fn cameras(&self) -> usize {
        self.cameras.len()
    }

    /// The latest frame taken in from `camera`, if any.
    #[must_use]
    pub fn frame(&self, camera: usize) -> Option<FrameStamp> {
        self.cameras.get(camera).and_then(|c| c.frame)
    }

    /// Takes in a new obstacle frame of `camera`, preprocessing it in place
    /// ([`PreparedFrame::prepare`]). On error that camera's previous frame is dropped too,
    /// so it drops out of the fusion rather than keep distances that no longer match.
    ///
    /// # Panics
    /// When `camera` is not below [`Self::cameras`].
    pub fn update_frame(
        &mut self,
        camera: usize,
        model: &Camera,
        image: &DepthImage<'_>,
        stamp: FrameStamp,
    ) -> Result<(), DepthSpaceError> {
        self.cameras[camera].prepare(model, image, stamp)
    }

    /// Takes in the frame `prepared` for `camera` elsewhere (a swap: O(1), no copy).
    /// `prepared` gets the camera's previous frame back, whose buffers the next
    /// [`PreparedFrame::prepare`] reuses. A `prepared` without a stamp drops the camera
    /// out of the fusion, as a failed [`Self::update_frame`] does.
    ///
    /// # Panics
    /// When `camera` is not below [`Self::cameras`].
    pub fn install_frame(&mut self, camera: usize, prepared: &mut PreparedFrame) {
        std::mem::swap(&mut self.cameras[camera], prepared);
    }

    /// Forgets `camera`'s frame (one that could not be taken in): it drops out of the
    /// fusion until its next frame.
    ///
    /// # Panics
    /// When `camera` is not below [`Self::cameras`].
    pub fn drop_frame(&mut self, camera: usize) {
        self.cameras[camera].clear();
    }

    /// One controller step at `t_ns` (the same clock as the camera stamps) on the latest
    /// frame of every camera that is fresh (at most `apf.frame_timeout_ms` old), fused
    /// ([`FusedField`]: the largest lower bound of a camera from which the robot hides
    /// none of the nearer obstacle points the others report, [`robot_hides`]); on an
    /// unknown scene when no camera is fresh. One camera's frame is used as it is.
    ///
    /// The pivoting term and the closing speed differentiate over the stamp of the newest
    /// fresh frame (not in the thesis, which has one camera: with several, the fused
    /// distance changes whenever any camera's frame does).
    pub fn step(
        &mut self,
        params: &ApfSection,
        t_ns: u64,
        q: &[f64; 6],
        dq: &[f64; 6],
        out: &mut ApfOutput,
    ) -> Result<StageStep, ApfStepError> {
        let timeout_ns = (params.frame_timeout_ms * 1e6) as u64;
        let (mut n, mut used, mut newest, mut age) = (0, 0_u32, None::<FrameStamp>, None);
        let mut fresh = [0_usize; MAX_CAMERAS];
        for (i, c) in self.cameras.iter().enumerate() {
            let Some(f) = c.frame else { continue };
            let a = t_ns.saturating_sub(f.camera_stamp_ns);
            age = Some(age.map_or(a, |b: u64| b.min(a)));
            if a > timeout_ns {
                continue;
            }
            fresh[n] = i;
            n += 1;
            used |= 1 << i;
            if newest.is_none_or(|b| f.camera_stamp_ns > b.camera_stamp_ns) {
                newest = Some(f);
            }
        }
        if n > 1 {
            // Where the robot is, for what it hides from each camera (a q the controller
            // refuses is refused before any distance is asked for).
            forward_kinematics_unchecked(self.controller.model(), &mut self.ws, q);
            self.body.world_capsules(&self.ws, &mut self.robot);
        }
        let seen: [Seen<'_>; MAX_CAMERAS] = std::array::from_fn(|k| {
            let c = &self.cameras[fresh[k].min(self.cameras.len() - 1)];
            Seen {
                space: &c.space,
                eye: c.eye,
                robot: &self.robot,
            }
        });
        let mut fields: [&dyn DistanceField; MAX_CAMERAS] = [&Nothing; MAX_CAMERAS];
        for (field, s) in fields.iter_mut().zip(&seen).take(n) {
            *field = s;
        }
        let fused = FusedField::new(&fields[..n]);
        let scene = match (n, newest) {
            (1, Some(f)) => Scene::Known {
                field: &self.cameras[fresh[0]].space,
                frame_ns: f.camera_stamp_ns,
            },
            (_, Some(f)) => Scene::Known {
                field: &fused,
                frame_ns: f.camera_stamp_ns,
            },
            (_, None) => Scene::Unknown,
        };
        self.controller
            .step(params, &ApfInput { t_ns, q, dq, scene }, out)?;
        Ok(StageStep {
            frame: newest,
            frame_age_ns: age,
            cameras_used: used,
        })
    }
}
