//! The camera process (`dapf-camera`): [`dapf_pipeline::CameraCycle`] at `camera.rate_hz`,
//! rendering (simulation) or reading (replay) one depth + colour frame straight into
//! loaned `camera/depth` and `camera/color` shared-memory samples, the robot drawn at the
//! latest `robot/joint_state`. Frame `seq` shows the scene at `t = (seq − 1) / rate_hz`,
//! stamped with the cycle's start (the exposure time); the health probe is `t`, s. The
//! heartbeat's frames are the frames sent.

use dapf_camera::CameraConfig;
use dapf_ipc_types::{services, FrameHeader, JointState};
use dapf_pipeline::{period_ns, CameraCycle};
use dapf_runtime::{Cycle, LatestReader, Runtime, RuntimeOptions, Stage, StageError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::{config_err, robot, ProcessError};

/// The camera shell: [`CameraCycle`] bound to `robot/joint_state`, `camera/depth` and
/// `camera/color`.
pub struct CameraProcess {
    rate_hz: f64,
    cycle: CameraCycle,
    depth: Publisher<ipc::Service, [u16], FrameHeader>,
    color: Publisher<ipc::Service, [u8], FrameHeader>,
    joints: LatestReader<JointState>,
    rejected: u64,
}

impl Stage for CameraProcess {
    fn period_ns(&self) -> u64 {
        period_ns(self.rate_hz)
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.joints.poll();
        let rejected = self.joints.rejected();
        cycle.count_rejected(&mut self.rejected, rejected);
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
        cycle.frame_processed(frame.depth.header.seq);
        cycle.set_probe(frame.t_s);
        Ok(())
    }
}

impl CameraProcess {
    /// The shell of `runtime`'s configuration (`[camera]`, `[robot]`), its ports open.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn new(runtime: &Runtime) -> Result<Self, ProcessError> {
        let mut cfg: CameraConfig = runtime.section("camera")?;
        // A relative replay directory is relative to the configuration file.
        if let (Some(file), false) = (crate::config_file(), cfg.replay.dir.as_os_str().is_empty()) {
            cfg.replay.dir = dapf_config::Config::resolve(&file, &cfg.replay.dir);
        }
        cfg.validate().map_err(config_err("camera"))?;
        let (model, body) = robot(runtime)?;
        Ok(Self {
            rate_hz: cfg.rate_hz,
            cycle: CameraCycle::new(&cfg, &model, &body).map_err(config_err("camera"))?,
            depth: runtime.frame_publisher(services::CAMERA_DEPTH, cfg.width, cfg.height)?,
            color: runtime.frame_publisher(services::CAMERA_COLOR, cfg.width, cfg.height)?,
            joints: runtime.reader(services::ROBOT_JOINT_STATE)?,
            rejected: 0,
        })
    }
}

/// Runs the camera process until SIGTERM.
///
/// # Errors
/// [`ProcessError`] naming what failed at start-up or in the loop.
pub fn main() -> Result<(), ProcessError> {
    let mut runtime = Runtime::new(RuntimeOptions::from_env()?)?;
    let mut process = CameraProcess::new(&runtime)?;
    runtime.run(&mut process)?;
    Ok(())
}
