//! The camera cycle: one frame of the configured source into caller-owned buffers.

use dapf_camera::{
    CameraBuildError, CameraConfig, CameraSource, CameraStepError, FrameOut, McapSource,
};
use dapf_depth_space::Camera;
use dapf_ipc_types::{FrameEncoding, FrameHeader, JointState, SampleHeader};
use dapf_kinematics::{BodyModel, Model};

use crate::{first6, frame_header};

/// The headers of the frame a [`CameraCycle::step`] wrote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraFrame {
    /// Of the depth pixels (`camera/depth`).
    pub depth: FrameHeader,
    /// Of the colour pixels (`camera/color`), same stamps.
    pub color: FrameHeader,
    /// Scenario time the frame shows, s (the health probe).
    pub t_s: f64,
}

/// `camera.source` and its frame counter.
///
/// Scenario time — where the scripted operator is — advances one frame period per frame:
/// frame `seq` shows the scene at `t = (seq − 1) / rate_hz + phase`, stamped with the
/// cycle's start (its exposure time). So a frame's sequence number and stamp tie scenario
/// time to the clock, and an observer knows where the operator was in every frame. The
/// phase ([`CameraCycle::phased`], 0 by default) is where the camera's frames fall in its
/// period ([`crate::frame_phase_ns`]): cameras whose frames interleave show one scene.
#[derive(Debug)]
pub struct CameraCycle {
    source: CameraSource,
    rate_hz: f64,
    phase_s: f64,
    seq: u64,
}

impl CameraCycle {
    /// The source of a validated `cfg`; `model` and `body` draw the robot in simulation.
    ///
    /// # Errors
    /// [`CameraBuildError`] of the source.
    pub fn new(
        cfg: &CameraConfig,
        model: &Model,
        body: &BodyModel,
    ) -> Result<Self, CameraBuildError> {
        Ok(Self {
            source: CameraSource::new(cfg, model, body)?,
            rate_hz: cfg.rate_hz,
            phase_s: 0.0,
            seq: 0,
        })
    }

    /// The cycle of a camera whose frames are taken `phase_ns` after the multiples of its
    /// period ([`crate::frame_phase_ns`]): its scenario time starts at that phase.
    #[must_use]
    pub fn phased(mut self, phase_ns: u64) -> Self {
        self.phase_s = phase_ns as f64 * 1e-9;
        self
    }

    /// Pixels of a frame (`width × height`; colour has three bytes per pixel).
    #[must_use]
    pub fn pixels(&self) -> usize {
        let k = self.source.camera().intrinsics();
        k.width as usize * k.height as usize
    }

    /// The MCAP recording when `camera.source = "mcap"`: the process sends a frame only
    /// when [`McapSource::advance`] says one is due, and the recorded joint states beside.
    #[must_use]
    pub fn mcap(&mut self) -> Option<&mut McapSource> {
        self.source.mcap()
    }

    /// The camera model.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        self.source.camera()
    }

    /// The next frame, taken at `now_ns`, with the robot at `joints` (none drawn without),
    /// into `depth` and `color`.
    ///
    /// # Errors
    /// [`CameraStepError`] of the source (e.g. wrongly sized buffers).
    pub fn step(
        &mut self,
        now_ns: u64,
        joints: Option<&JointState>,
        depth: &mut [u16],
        color: &mut [u8],
    ) -> Result<CameraFrame, CameraStepError> {
        let q = joints.map(|js| first6(&js.position));
        let t_s = self.seq as f64 / self.rate_hz + self.phase_s;
        let info = self
            .source
            .step(t_s, q.as_ref(), FrameOut::new(depth, color))?;
        self.seq += 1;
        // A replayed recording keeps its frames' sequence numbers and (remapped) stamps.
        let header = info
            .recorded
            .unwrap_or_else(|| SampleHeader::origin(self.seq, now_ns));
        let camera = self.source.camera();
        Ok(CameraFrame {
            depth: frame_header(camera, header, FrameEncoding::Depth16),
            color: frame_header(camera, header, FrameEncoding::Bgr8),
            t_s,
        })
    }
}
