//! The APF process (`dapf-apf`): [`dapf_pipeline::ApfCycle`] at `apf.rate_hz` on the
//! latest obstacle frame of every camera (`scene/obstacles`, or `scene/<name>/obstacles`
//! for each of `[cameras.*]`) and `robot/joint_state`, its command sent on
//! `apf/command`, its diagnostics (control-point distances, repulsion) on `apf/state`.
//!
//! A camera whose latest frame is older than `apf.frame_timeout_ms` drops out of the
//! fusion; with several cameras the heartbeat then carries the `CAMERAS_PARTIAL` warning
//! and names the cameras in use (`dapf status` shows the process as `partial`). With no
//! fresh frame at all the scene is unknown: the command then carries shrunken limits
//! (fail safe). Without a joint state younger than
//! [`dapf_pipeline::JOINT_STATE_TIMEOUT_NS`] nothing is published, so the driver's own
//! command timeout stops the robot. The health probe is the smallest control-point
//! distance, m (no figure, `NO_PROBE`, when nothing is within ρ). The heartbeat's frames
//! are the obstacle frames taken in, of the first camera (frames/s, and obstacle frames
//! never taken in because a newer one came first); every cycle has its period as
//! deadline, frame or not.

use crate::{apply_live_section, config_err, tooled_robot, ProcessError};
use dapf_apf::ApfSection;
use dapf_ipc_types::{services, warnings, ApfCommand, ApfState, JointState};
use dapf_pipeline::{period_ns, ApfCycle, NamedCamera};
use dapf_runtime::{
    Cycle, LatestFrameReader, LatestReader, Runtime, RuntimeOptions, Stage, StageError,
};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

/// The APF shell: [`ApfCycle`] bound to every camera's obstacle frames,
/// `robot/joint_state`, `apf/command` and `apf/state`.
pub struct ApfProcess {
    cycle: ApfCycle,
    obstacles: Vec<LatestFrameReader<u16>>,
    /// The `CAMERAS_PARTIAL` message of each set of cameras in use (bit `i`: camera `i`),
    /// written at start so that the loop formats nothing; `None` for all of them.
    partial: Vec<Option<String>>,
    joints: LatestReader<JointState>,
    commands: Publisher<ipc::Service, ApfCommand, ()>,
    states: Publisher<ipc::Service, ApfState, ()>,
    rejected: u64,
}

impl Stage for ApfProcess {
    fn period_ns(&self) -> u64 {
        period_ns(self.cycle.params().rate_hz)
    }

    fn apply_live(&mut self, toml: &str) -> Result<(), StageError> {
        let mut next = self.cycle.params().clone();
        if apply_live_section(&mut next, "apf", toml, |p: &ApfSection| p.validate(6))? {
            self.cycle.apply_params(next);
            tracing::info!(params = ?self.cycle.params(), "apf parameters applied");
        }
        Ok(())
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.joints.poll();
        let mut rejected = self.joints.rejected();
        for (i, reader) in self.obstacles.iter_mut().enumerate() {
            reader.poll();
            rejected += reader.rejected();
            let frame = reader.latest();
            let seq = frame.map(|(header, _)| header.header.seq);
            // The heartbeat's frames are the first camera's (one sequence per heartbeat).
            if let (true, Some(seq), 0) = (self.cycle.take_frame(i, frame)?, seq, i) {
                cycle.frame_processed(seq);
            }
        }
        cycle.count_rejected(&mut self.rejected, rejected);
        // Stamped when sent: the joint state may be younger than the cycle's start.
        if let Some(command) = self
            .cycle
            .step(cycle.now_ns, self.joints.latest(), || cycle.clock_ns())?
        {
            self.commands
                .send_copy(command)
                .map_err(|e| format!("apf/command could not be sent: {e:?}"))?;
            // The diagnostics of the same step (1.7 kB).
            let state = self.cycle.state(command.header)?;
            self.states
                .send_copy(state)
                .map_err(|e| format!("apf/state could not be sent: {e:?}"))?;
            match self.cycle.probe() {
                Some(d) => cycle.set_probe(d),
                None => cycle.clear_probe(),
            }
        }
        if self.partial.len() > 1 {
            let used = self.cycle.cameras_used() as usize;
            cycle.report_condition(warnings::CAMERAS_PARTIAL, self.partial[used].as_deref());
        }
        Ok(())
    }
}

impl ApfProcess {
    /// The cycle (stage, parameters, last output).
    #[must_use]
    pub fn cycle(&self) -> &ApfCycle {
        &self.cycle
    }

    /// The shell of `runtime`'s configuration (`[apf]`, `[camera]` / `[cameras.*]` for the
    /// cameras and their frame sizes, `[robot]` and `[task]`'s tool), its ports open.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn new(runtime: &Runtime) -> Result<Self, ProcessError> {
        let params: ApfSection = runtime.section("apf")?;
        params.validate(6).map_err(config_err("apf"))?;
        let cameras = crate::cameras(runtime)?;
        let sizes: Vec<(u32, u32)> = cameras
            .iter()
            .map(|c| (c.config.width, c.config.height))
            .collect();
        let (model, body) = tooled_robot(runtime)?;
        Ok(Self {
            cycle: ApfCycle::new(params, model, &body, &sizes).map_err(config_err("apf"))?,
            obstacles: cameras
                .iter()
                .map(|c| runtime.frame_reader(&c.services().obstacles))
                .collect::<Result<_, _>>()?,
            partial: partial_messages(&cameras),
            joints: runtime.reader(services::ROBOT_JOINT_STATE)?,
            commands: runtime.publisher(services::APF_COMMAND)?,
            states: runtime.publisher(services::APF_STATE)?,
            rejected: 0,
        })
    }
}

/// The `CAMERAS_PARTIAL` message of each set of cameras in use (index: bit `i` for camera
/// `i`): `cameras in use: front; no fresh frame from: back`; `None` when all are in use.
fn partial_messages(cameras: &[NamedCamera]) -> Vec<Option<String>> {
    let all = (1_usize << cameras.len()) - 1;
    (0..=all)
        .map(|used| {
            let names = |want: bool| {
                cameras
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| (used >> i & 1 == 1) == want)
                    .map(|(_, c)| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            match used {
                u if u == all => None,
                0 => Some(format!(
                    "scene unknown: no fresh frame from any camera ({})",
                    names(false)
                )),
                _ => Some(format!(
                    "cameras in use: {}; no fresh frame from: {}",
                    names(true),
                    names(false)
                )),
            }
        })
        .collect()
}

/// Runs the APF process until SIGTERM.
///
/// # Errors
/// [`ProcessError`] naming what failed at start-up or in the loop.
pub fn main() -> Result<(), ProcessError> {
    let mut runtime = Runtime::new(RuntimeOptions::from_env()?)?;
    let mut process = ApfProcess::new(&runtime)?;
    runtime.run(&mut process)?;
    Ok(())
}
