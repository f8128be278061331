//! The APF cycle: the latest obstacle frame and joint state in, an `ApfCommand` out.

use dapf_apf::{
    ApfOutput, ApfSection, ApfStage, ApfStageBuildError, ApfStepError, ControllerKind, FrameStamp,
    PreparedFrame,
};
use dapf_depth_space::{Camera, CameraError, DepthImage, DepthSpaceError};
use dapf_ipc_types::{
    ApfCommand, ApfState, ControlPointState, FrameHeader, JointState, SampleHeader,
    ValidationError, MAX_STATE_POINTS, TCP_POINT,
};
use dapf_kinematics::{BodyModel, Model};

use crate::frame::depth_image;
use crate::{camera_from_header, first6, FrameSizeError};

/// A joint state older than this is not acted on, ns: without a younger one nothing is
/// commanded, so the driver's own command timeout stops the robot.
pub const JOINT_STATE_TIMEOUT_NS: u64 = 100_000_000;

/// Why an [`ApfCycle`] step or frame failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ApfCycleError {
    /// The obstacle frame's header is not a camera.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The obstacle frame's pixels do not match its header.
    #[error(transparent)]
    FrameSize(#[from] FrameSizeError),
    /// The depth space refused the frame.
    #[error(transparent)]
    DepthSpace(#[from] DepthSpaceError),
    /// The controller step failed.
    #[error(transparent)]
    Step(#[from] ApfStepError),
    /// The command is not a valid message (never sent).
    #[error(transparent)]
    Command(#[from] ValidationError),
}

/// The APF stage, its parameters and its output.
///
/// A frame older than `apf.frame_timeout_ms` (or none yet) makes the scene unknown: the
/// command then carries shrunken limits (fail safe, in [`ApfStage::step`]).
pub struct ApfCycle {
    stage: ApfStage,
    params: ApfSection,
    out: ApfOutput,
    /// The header of the last obstacle frame taken in, per camera.
    frames: Vec<Option<SampleHeader>>,
    /// The cameras the last step used (bit `i`: camera `i`).
    cameras_used: u32,
    seq: u64,
}

impl ApfCycle {
    /// The stage of validated `params` for `model` with control points on `body`, fusing
    /// the obstacle frames of the cameras of sizes `cameras` (`width × height` of camera
    /// `i`, in the order of [`crate::cameras`]).
    ///
    /// # Errors
    /// [`ApfStageBuildError`].
    pub fn new(
        params: ApfSection,
        model: Model,
        body: &BodyModel,
        cameras: &[(u32, u32)],
    ) -> Result<Self, ApfStageBuildError> {
        Ok(Self {
            stage: ApfStage::with_cameras(model, body, cameras)?,
            params,
            out: ApfOutput::default(),
            frames: vec![None; cameras.len()],
            cameras_used: 0,
            seq: 0,
        })
    }

    /// The cameras the last step used: bit `i` for camera `i` (0 while the scene is
    /// unknown).
    #[must_use]
    pub fn cameras_used(&self) -> u32 {
        self.cameras_used
    }

    /// The parameters in use.
    #[must_use]
    pub fn params(&self) -> &ApfSection {
        &self.params
    }

    /// Replaces the parameters with validated `next`, except the rate (structural: a change
    /// restarts the process).
    pub fn apply_params(&mut self, next: ApfSection) {
        let rate_hz = self.params.rate_hz;
        self.params = next;
        self.params.rate_hz = rate_hz;
    }

    /// The output of the last step.
    pub fn output(&self) -> &ApfOutput {
        &self.out
    }

    /// The health probe: the smallest control-point distance of the last step, m; `None`
    /// when nothing is within ρ.
    #[must_use]
    pub fn probe(&self) -> Option<f64> {
        let d = self
            .out
            .control_points()
            .iter()
            .map(|c| c.d_min)
            .fold(f64::INFINITY, f64::min);
        (d < self.params.rho_m).then_some(d)
    }

    /// The diagnostics of the last step as an `apf/state` message with the header of the
    /// command it came with: every control point (position, distance, risk), the TCP
    /// repulsion and the singularity terms.
    ///
    /// # Errors
    /// [`ValidationError`] when the output holds a value the message does not allow
    /// (never for a step that succeeded).
    pub fn state(&self, header: SampleHeader) -> Result<ApfState, ValidationError> {
        const _: () = assert!(dapf_apf::MAX_CONTROL_POINTS <= MAX_STATE_POINTS);
        let o = &self.out;
        let mut state = ApfState {
            header,
            n_joints: 6,
            n_points: o.n_control_points as u32,
            flags: u32::from(o.scene_unknown) * ApfState::SCENE_UNKNOWN
                + u32::from(o.damped_fallback) * ApfState::DAMPED_FALLBACK,
            repelling_links: o.repelling_links.into(),
            f_act: o.f_act,
            ssm_scale: o.ssm_scale,
            closing_speed_m_s: o.closing_speed_m_s,
            tcp_repulsion: o.tcp_repulsion,
            ..ApfState::default()
        };
        state.d_sing[..6].copy_from_slice(&o.d_sing);
        state.f_sing[..6].copy_from_slice(&o.f_sing);
        for (slot, cp) in state.points.iter_mut().zip(o.control_points()) {
            *slot = ControlPointState {
                link: if cp.link == dapf_apf::TCP_LINK {
                    TCP_POINT
                } else {
                    cp.link as u32
                },
                reserved: 0,
                position: cp.position,
                d_min_m: cp.d_min,
                f_obs: cp.f_obs,
            };
        }
        state.validate()?;
        Ok(state)
    }

    /// Takes in camera `index`'s latest obstacle frame (header and pixels) if it is not
    /// the one taken in last, preparing it in place ([`prepare_frame`]); `Ok(true)` when it
    /// was new. On error that camera drops out (the scene turns unknown when it was the
    /// only one).
    ///
    /// # Errors
    /// [`ApfCycleError`] for a frame that is not a camera image.
    ///
    /// # Panics
    /// When `index` is not one of the cycle's cameras.
    pub fn take_frame(
        &mut self,
        index: usize,
        frame: Option<(&FrameHeader, &[u16])>,
    ) -> Result<bool, ApfCycleError> {
        let Some((header, pixels)) = frame else {
            return Ok(false);
        };
        if self.frames[index] == Some(header.header) {
            return Ok(false);
        }
        self.frames[index] = Some(header.header);
        let taken = frame_input(header, pixels).and_then(|(camera, image, stamp)| {
            Ok(self.stage.update_frame(index, &camera, &image, stamp)?)
        });
        if taken.is_err() {
            self.stage.drop_frame(index);
        }
        taken.map(|()| true)
    }

    /// Takes in camera `index`'s frame `prepared` by [`prepare_frame`] (off the control
    /// path: an O(1) swap, see [`ApfStage::install_frame`]); `prepared` gets the camera's
    /// previous frame back, for its buffers. The stamp of the frame taken in; `None` when
    /// `prepared` held none (the camera then drops out).
    ///
    /// # Panics
    /// When `index` is not one of the cycle's cameras.
    pub fn install_frame(
        &mut self,
        index: usize,
        prepared: &mut PreparedFrame,
    ) -> Option<FrameStamp> {
        let stamp = prepared.stamp();
        self.stage.install_frame(index, prepared);
        stamp
    }

    /// Drops camera `index`'s frame (one that could not be prepared): it drops out of the
    /// fusion until its next frame.
    ///
    /// # Panics
    /// When `index` is not one of the cycle's cameras.
    pub fn drop_frame(&mut self, index: usize) {
        self.stage.drop_frame(index);
    }

    /// One controller step at `now_ns` on the latest joint state: the command to send,
    /// stamped by `send_ns` (when it is sent; never before its source), or `None` without a
    /// joint state younger than [`JOINT_STATE_TIMEOUT_NS`].
    ///
    /// # Errors
    /// [`ApfCycleError`] of the step or the command.
    pub fn step(
        &mut self,
        now_ns: u64,
        joints: Option<&JointState>,
        send_ns: impl FnOnce() -> u64,
    ) -> Result<Option<ApfCommand>, ApfCycleError> {
        let Some(js) =
            joints.filter(|js| now_ns.saturating_sub(js.header.stamp_ns) <= JOINT_STATE_TIMEOUT_NS)
        else {
            return Ok(None);
        };
        let (q, dq) = (first6(&js.position), first6(&js.velocity));
        let used = self
            .stage
            .step(&self.params, now_ns, &q, &dq, &mut self.out)?;
        self.cameras_used = used.cameras_used;
        let source = match used.frame {
            Some(f) => SampleHeader {
                seq: f.seq,
                stamp_ns: f.camera_stamp_ns,
                source_seq: f.camera_seq,
                source_stamp_ns: f.camera_stamp_ns,
            },
            None => js.header,
        };
        self.seq += 1;
        let o = &self.out;
        Ok(Some(ApfCommand::from_slices(
            SampleHeader::derived_from(self.seq, send_ns().max(source.stamp_ns), &source),
            match o.controller {
                ControllerKind::Dapf => dapf_ipc_types::ControllerKind::DApf,
                ControllerKind::Dls => dapf_ipc_types::ControllerKind::DlsApf,
            },
            &o.q_dot_rep,
            &o.q_dot_min,
            &o.q_dot_max,
            o.f_act,
            o.scene_unknown,
        )?))
    }
}

/// Prepares the obstacle frame `header` + `pixels` into `into` for the distance queries,
/// as [`ApfCycle::take_frame`] does in place: what a process runs off its control path,
/// handing the result to [`ApfCycle::install_frame`]. On error `into` holds no frame.
///
/// # Errors
/// [`ApfCycleError`] for a frame that is not a camera image.
pub fn prepare_frame(
    header: &FrameHeader,
    pixels: &[u16],
    into: &mut PreparedFrame,
) -> Result<(), ApfCycleError> {
    let prepared = frame_input(header, pixels)
        .and_then(|(camera, image, stamp)| Ok(into.prepare(&camera, &image, stamp)?));
    if prepared.is_err() {
        // A frame that is no camera image leaves nothing prepared either.
        into.clear();
    }
    prepared
}

/// The camera, the depth image and the stamp of an obstacle frame.
fn frame_input<'a>(
    header: &FrameHeader,
    pixels: &'a [u16],
) -> Result<(Camera, DepthImage<'a>, FrameStamp), ApfCycleError> {
    let camera = camera_from_header(header)?;
    let image = depth_image(header, pixels)?;
    let stamp = FrameStamp {
        seq: header.header.seq,
        camera_stamp_ns: header.header.stamp_ns,
        camera_seq: header.header.source_seq,
    };
    Ok((camera, image, stamp))
}
