//! The camera process (`dapf-camera [--camera <name>]`): [`dapf_pipeline::CameraCycle`] at
//! `camera.rate_hz`, rendering (simulation) or reading (replay) one depth + colour frame
//! straight into loaned `camera/depth` and `camera/color` shared-memory samples (camera
//! `<name>` of `[cameras.*]`: `camera/<name>/depth`, `camera/<name>/color`), the robot drawn at the
//! latest `robot/joint_state`. Frame `seq` shows the scene at `t = (seq − 1) / rate_hz`
//! (plus the camera's phase), stamped with the cycle's start (the exposure time); the
//! health probe is `t`, s. The heartbeat's frames are the frames sent.
//!
//! With several cameras, camera `i` of `n` takes its frames `i/n` of a frame period after
//! the multiples of the period on the monotonic clock
//! ([`dapf_pipeline::frame_phase_ns`]): the cameras' frames interleave.
//!
//! With `camera.source = "mcap"` the process polls every [`MCAP_POLL_PERIOD_NS`] and sends
//! each recorded frame when it is due (its recorded timing, `camera.mcap.speed`), keeping
//! its recorded `seq`, and before it the joint states recorded up to then on
//! `replay/joint_state` (the robot the frames show). When the file ends it sends nothing
//! more and says so in its heartbeat (the APF then finds the scene unknown).

use dapf_camera::SourceKind;
use dapf_ipc_types::{FrameHeader, JointState};
use dapf_pipeline::{period_ns, CameraCycle};
use dapf_runtime::{
    Cycle, Deadline, FrameNotifier, LatestReader, Runtime, RuntimeOptions, Stage, StageError,
};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::{config_err, robot, ProcessError};

/// The camera shell: [`CameraCycle`] bound to `robot/joint_state`, `camera/depth` and
/// `camera/color`.
pub struct CameraProcess {
    rate_hz: f64,
    /// Where its frames fall in the period ([`dapf_pipeline::frame_phase_ns`]).
    phase_ns: u64,
    cycle: CameraCycle,
    depth: Publisher<ipc::Service, [u16], FrameHeader>,
    color: Publisher<ipc::Service, [u8], FrameHeader>,
    /// Announces each frame pair on the depth service's event service.
    announce: FrameNotifier,
    joints: LatestReader<JointState>,
    rejected: u64,
    /// `replay/joint_state`, and the recorded states due this cycle (an MCAP replay).
    replay: Option<(Publisher<ipc::Service, JointState, ()>, Vec<JointState>)>,
}

/// How often an MCAP replay looks for a due frame, ns (1 ms: a frame is sent at most that
/// late).
pub const MCAP_POLL_PERIOD_NS: u64 = 1_000_000;

impl Stage for CameraProcess {
    fn period_ns(&self) -> u64 {
        if self.replay.is_some() {
            MCAP_POLL_PERIOD_NS
        } else {
            period_ns(self.rate_hz)
        }
    }

    fn phase_ns(&self) -> Option<u64> {
        // A replay is timed by its recording.
        self.replay.is_none().then_some(self.phase_ns)
    }

    fn deadline(&self) -> Deadline {
        if self.replay.is_some() {
            // A poll that sends nothing is no deadline; a frame has its period.
            Deadline::PerFrame {
                budget_ns: period_ns(self.rate_hz),
            }
        } else {
            Deadline::Period
        }
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.joints.poll();
        let rejected = self.joints.rejected();
        cycle.count_rejected(&mut self.rejected, rejected);
        if let (Some(mcap), Some((publisher, due))) = (self.cycle.mcap(), &mut self.replay) {
            due.clear();
            let ready = mcap.advance(cycle.now_ns, due)?;
            for js in due.iter() {
                publisher
                    .send_copy(*js)
                    .map_err(|e| format!("replay/joint_state send: {e:?}"))?;
            }
            if mcap.ended() {
                cycle.report_fault(&format!("{}: replay ended", mcap.path().display()));
            }
            if !ready {
                return Ok(());
            }
        }
        let pixels = self.cycle.pixels();
        let mut depth = self
            .depth
            .loan_slice(pixels)
            .map_err(|e| format!("camera/depth loan: {e:?}"))?;
        let mut color = self
            .color
            .loan_slice(pixels * 3)
            .map_err(|e| format!("camera/color loan: {e:?}"))?;
        let frame = self.cycle.step(
            cycle.now_ns,
            self.joints.latest(),
            depth.payload_mut(),
            color.payload_mut(),
        )?;
        *depth.user_header_mut() = frame.depth;
        *color.user_header_mut() = frame.color;
        depth
            .send()
            .map_err(|e| format!("camera/depth send: {e:?}"))?;
        color
            .send()
            .map_err(|e| format!("camera/color send: {e:?}"))?;
        // Both sent: the segmentation wakes.
        self.announce.notify()?;
        cycle.frame_processed(frame.depth.header.seq);
        cycle.set_probe(frame.t_s);
        Ok(())
    }
}

impl CameraProcess {
    /// The shell of `runtime`'s configuration (its camera: `[camera]`, or `camera` named: `[cameras.<camera>]`
    /// over `[camera]`; `[robot]`), its ports open.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn new(runtime: &Runtime, camera: &str) -> Result<Self, ProcessError> {
        let (index, mut all) = crate::camera_among(runtime, camera)?;
        let count = all.len();
        let own = all.swap_remove(index);
        let phase_ns = dapf_pipeline::frame_phase_ns(index, count, period_ns(own.config.rate_hz));
        let services = own.services();
        let mut cfg = own.config;
        // Relative replay paths are relative to the configuration file.
        if let Some(file) = crate::config_file() {
            for path in [&mut cfg.replay.dir, &mut cfg.mcap.file] {
                if !path.as_os_str().is_empty() {
                    *path = dapf_config::Config::resolve(&file, path);
                }
            }
        }
        cfg.validate().map_err(config_err("camera"))?;
        let (model, body) = robot(runtime)?;
        Ok(Self {
            rate_hz: cfg.rate_hz,
            phase_ns,
            cycle: CameraCycle::new(&cfg, &model, &body)
                .map_err(config_err("camera"))?
                .phased(phase_ns),
            depth: runtime.frame_publisher(&services.depth, cfg.width, cfg.height)?,
            color: runtime.frame_publisher(&services.color, cfg.width, cfg.height)?,
            announce: runtime.frame_notifier(&services.depth)?,
            joints: runtime.reader(dapf_ipc_types::services::ROBOT_JOINT_STATE)?,
            rejected: 0,
            replay: if cfg.source == SourceKind::Mcap {
                Some((
                    runtime.publisher(dapf_ipc_types::services::REPLAY_JOINT_STATE)?,
                    Vec::with_capacity(1024),
                ))
            } else {
                None
            },
        })
    }
}

/// Runs the camera process until SIGTERM.
///
/// # Errors
/// [`ProcessError`] naming what failed at start-up or in the loop.
pub fn main() -> Result<(), ProcessError> {
    let mut runtime = Runtime::new(RuntimeOptions::from_env()?)?;
    let mut process = CameraProcess::new(&runtime, &crate::camera_arg()?)?;
    runtime.run(&mut process)?;
    Ok(())
}
