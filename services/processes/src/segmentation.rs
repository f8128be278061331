//! The segmentation process (`dapf-segmentation [--camera <name>]`).
//!
//! Reads `camera/depth` and `camera/color` (camera `<name>`: `camera/<name>/depth`, …,
//! writing `scene/<name>/obstacles` and `scene/<name>/workpieces`) as soon as the camera
//! announces a frame ([`dapf_runtime::FrameNotifier`]), and every [`POLL_PERIOD_NS`]
//! besides; each camera frame
//! [`dapf_pipeline::SegmentationCycle::ready`] accepts (new, with its colour frame when
//! the mode needs one, a joint state to filter the robot by: the newest at or before the
//! frame's exposure, from every `robot/joint_state` kept for 128 ms, or from the camera's
//! `replay/joint_state` in an MCAP replay) is segmented straight into
//! loaned `scene/obstacles` and `scene/workpieces` samples, which keep the camera frame's
//! exposure stamp and name it as their source. The health probe is the obstacle pixel
//! count.
//!
//! The heartbeat's frames are the camera frames segmented (frames/s, and camera frames
//! never segmented because a newer one came first). Each obstacle frame sent is announced
//! in turn, which wakes the APF's frame worker. A poll is no deadline
//! ([`Deadline::PerFrame`]): a poll that finds no new frame is only a poll, and a frame is
//! late when segmenting it takes longer than one camera frame period.

use dapf_camera::SourceKind;
use dapf_ipc_types::{services, FrameHeader, JointState};
use dapf_pipeline::{period_ns, JointHistory, SegmentationCycle};
use dapf_runtime::{
    Cycle, Deadline, FrameNotifier, LatestFrameReader, QueueReader, Runtime, RuntimeOptions, Stage,
    StageError,
};
use dapf_segmentation::SegmentationConfig;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::{apply_live_section, config_err, robot, ProcessError};

/// How often the process looks for a new camera frame besides the camera's announcements,
/// ns (5 ms: a frame whose announcement was missed waits at most that long; an empty poll
/// costs about 20 µs).
pub const POLL_PERIOD_NS: u64 = 5_000_000;

type FramePublisher = Publisher<ipc::Service, [u16], FrameHeader>;

/// The segmentation shell: [`SegmentationCycle`] bound to `camera/depth`, `camera/color`,
/// `robot/joint_state`, `scene/obstacles` and `scene/workpieces`.
pub struct SegmentationProcess {
    cycle: SegmentationCycle,
    depth: LatestFrameReader<u16>,
    color: LatestFrameReader<u8>,
    joints: QueueReader<JointState>,
    history: JointHistory,
    obstacles: FramePublisher,
    workpieces: FramePublisher,
    /// Announces each obstacle frame (with its workpieces) to the APF.
    announce: FrameNotifier,
    /// The camera's depth service, whose announcements wake the process.
    camera_depth: String,
    rejected: u64,
    /// One camera frame period, ns: the time a frame may take.
    frame_period_ns: u64,
}

impl Stage for SegmentationProcess {
    fn period_ns(&self) -> u64 {
        POLL_PERIOD_NS
    }

    fn deadline(&self) -> Deadline {
        Deadline::PerFrame {
            budget_ns: self.frame_period_ns,
        }
    }

    fn wake_on(&self) -> Vec<String> {
        vec![self.camera_depth.clone()]
    }

    fn apply_live(&mut self, toml: &str) -> Result<(), StageError> {
        let mut next = *self.cycle.config();
        if apply_live_section(
            &mut next,
            "segmentation",
            toml,
            SegmentationConfig::validate,
        )? {
            self.cycle.apply_config(&next)?;
            tracing::info!(config = ?self.cycle.config(), "segmentation parameters applied");
        }
        Ok(())
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.depth.poll();
        self.color.poll();
        let history = &mut self.history;
        self.joints.drain(|js| history.push(js));
        let rejected = self.depth.rejected() + self.color.rejected() + self.joints.rejected();
        cycle.count_rejected(&mut self.rejected, rejected);

        let Some((depth_header, depth)) = self.depth.latest() else {
            return Ok(());
        };
        let color = self.color.latest();
        // The robot as the frame shows it: the joint state at its exposure.
        let joints = self.history.at_or_before(depth_header.header.stamp_ns);
        let Some(ready) = self
            .cycle
            .ready(depth_header, color.map(|(h, _)| h), joints)
        else {
            return Ok(());
        };
        let mut obstacles = self
            .obstacles
            .loan_slice(depth.len())
            .map_err(|e| format!("scene/obstacles loan: {e:?}"))?;
        let mut workpieces = self
            .workpieces
            .loan_slice(depth.len())
            .map_err(|e| format!("scene/workpieces loan: {e:?}"))?;
        let out = self.cycle.step(
            &ready,
            depth,
            color.map(|(_, c)| c),
            obstacles.payload_mut(),
            workpieces.payload_mut(),
        )?;
        // Segmented, even while a background model warms up on it.
        cycle.frame_processed(depth_header.header.seq);
        let Some(out) = out else {
            return Ok(()); // A background model warming up.
        };
        *obstacles.user_header_mut() = out.header;
        *workpieces.user_header_mut() = out.header;
        obstacles
            .send()
            .map_err(|e| format!("scene/obstacles send: {e:?}"))?;
        workpieces
            .send()
            .map_err(|e| format!("scene/workpieces send: {e:?}"))?;
        self.announce.notify()?;
        cycle.set_probe(f64::from(out.obstacle_px));
        Ok(())
    }
}

impl SegmentationProcess {
    /// The shell of `runtime`'s configuration (`[segmentation]`, its camera — `[camera]`,
    /// or `camera` named: `[cameras.<camera>]` over it — and `[robot]`), its ports
    /// open.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn new(runtime: &Runtime, camera: &str) -> Result<Self, ProcessError> {
        let config: SegmentationConfig = runtime.section("segmentation")?;
        config.validate().map_err(config_err("segmentation"))?;
        let own = crate::camera_named(runtime, camera)?;
        let names = own.services();
        let camera = own.config;
        let (model, body) = robot(runtime)?;
        Ok(Self {
            cycle: SegmentationCycle::new(&config, &camera, &model, &body)
                .map_err(config_err("segmentation"))?,
            depth: runtime.frame_reader(&names.depth)?,
            color: runtime.frame_reader(&names.color)?,
            // A replay's frames show the recorded robot, which its camera publishes.
            joints: runtime.queue_reader(if camera.source == SourceKind::Mcap {
                services::REPLAY_JOINT_STATE
            } else {
                services::ROBOT_JOINT_STATE
            })?,
            history: JointHistory::default(),
            obstacles: runtime.frame_publisher(&names.obstacles, camera.width, camera.height)?,
            workpieces: runtime.frame_publisher(&names.workpieces, camera.width, camera.height)?,
            announce: runtime.frame_notifier(&names.obstacles)?,
            camera_depth: names.depth.clone(),
            rejected: 0,
            frame_period_ns: period_ns(camera.rate_hz),
        })
    }
}

/// Runs the segmentation process until SIGTERM.
///
/// # Errors
/// [`ProcessError`] naming what failed at start-up or in the loop.
pub fn main() -> Result<(), ProcessError> {
    let mut runtime = Runtime::new(RuntimeOptions::from_env()?)?;
    let mut process = SegmentationProcess::new(&runtime, &crate::camera_arg()?)?;
    runtime.run(&mut process)?;
    Ok(())
}
