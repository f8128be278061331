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
//!
//! The frame update stays off the control path. A frame worker thread, with its own
//! iceoryx2 node (`<name>-frames`) and obstacle readers, wakes when a segmentation
//! announces a frame ([`dapf_runtime::FrameWaiter`]), and every [`FRAME_POLL_NS`]
//! besides, and prepares each new frame (on normal scheduling, whatever real-time
//! priority the control loop has) ([`dapf_pipeline::prepare_frame`], 0.2–0.35 ms
//! for 640×480) into a buffer of its own; it then swaps it into the camera's slot. A
//! control cycle takes in what the slots hold by swapping once more (O(1): no copy, no
//! allocation, and a slot the worker holds at that moment waits for the next cycle). Three
//! buffers per camera go round: the one in use, the one in the slot, the one being
//! prepared. [`ApfProcess::inline`] keeps the update in the cycle instead, for runs on a
//! simulated clock (the lockstep test).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::{apply_live_section, config_err, tooled_robot, ProcessError};
use dapf_apf::ApfSection;
use dapf_ipc_types::{services, warnings, ApfCommand, ApfState, JointState};
use dapf_pipeline::{
    period_ns, prepare_frame, ApfCycle, ApfCycleError, NamedCamera, PreparedFrame,
};
use dapf_runtime::{
    create_node, monotonic_ns, normal_scheduling_for_this_thread, Cycle, FrameWaiter,
    LatestFrameReader, LatestReader, Runtime, RuntimeInitError, RuntimeOptions, Stage, StageError,
};
use iceoryx2::config::Config;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

/// How often the frame worker looks for new obstacle frames besides the segmentations'
/// announcements, ns (5 ms: a frame whose announcement was missed waits at most that long
/// before it is prepared).
pub const FRAME_POLL_NS: u64 = 5_000_000;

/// The APF shell: [`ApfCycle`] bound to every camera's obstacle frames,
/// `robot/joint_state`, `apf/command` and `apf/state`.
pub struct ApfProcess {
    cycle: ApfCycle,
    frames: Frames,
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
        let rejected = self.joints.rejected() + self.frames.take_in(&mut self.cycle, cycle)?;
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
    /// cameras and their frame sizes, `[robot]` and `[task]`'s tool), its ports open and its
    /// frame worker running: what the process runs.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn new(runtime: &Runtime) -> Result<Self, ProcessError> {
        Self::build(runtime, true)
    }

    /// As [`ApfProcess::new`], taking each obstacle frame in within the control cycle
    /// that first sees it (no worker thread): the same frames at the same cycles on a
    /// simulated clock, as the lockstep scenario runner does.
    ///
    /// # Errors
    /// As [`ApfProcess::new`].
    pub fn inline(runtime: &Runtime) -> Result<Self, ProcessError> {
        Self::build(runtime, false)
    }

    /// The sequence number of the newest obstacle frame of camera `camera` the frame
    /// worker has handled (prepared and handed over, or found to be no camera image);
    /// `None` before the first, and always without a worker ([`ApfProcess::inline`]).
    /// What a run on a simulated clock waits for before the next cycle.
    ///
    /// # Panics
    /// When `camera` is not one of the cameras.
    #[must_use]
    pub fn frame_handled(&self, camera: usize) -> Option<u64> {
        match &self.frames {
            Frames::Inline(_) => None,
            Frames::Worker(w) => w.shared.handled[camera]
                .load(Ordering::Acquire)
                .checked_sub(1),
        }
    }

    fn build(runtime: &Runtime, worker: bool) -> Result<Self, ProcessError> {
        let params: ApfSection = runtime.section("apf")?;
        params.validate(6).map_err(config_err("apf"))?;
        let cameras = crate::cameras(runtime)?;
        let sizes: Vec<(u32, u32)> = cameras
            .iter()
            .map(|c| (c.config.width, c.config.height))
            .collect();
        let (model, body) = tooled_robot(runtime)?;
        let names: Vec<String> = cameras.iter().map(|c| c.services().obstacles).collect();
        Ok(Self {
            cycle: ApfCycle::new(params, model, &body, &sizes).map_err(config_err("apf"))?,
            frames: if worker {
                Frames::Worker(FrameWorker::start(runtime, &names, &sizes)?)
            } else {
                Frames::Inline(
                    names
                        .iter()
                        .map(|name| runtime.frame_reader(name))
                        .collect::<Result<_, _>>()?,
                )
            },
            partial: partial_messages(&cameras),
            joints: runtime.reader(services::ROBOT_JOINT_STATE)?,
            commands: runtime.publisher(services::APF_COMMAND)?,
            states: runtime.publisher(services::APF_STATE)?,
            rejected: 0,
        })
    }
}

/// Where the obstacle frames are prepared.
enum Frames {
    /// In the control cycle that first sees them, from these readers.
    Inline(Vec<LatestFrameReader<u16>>),
    /// Off the control path, by a worker thread.
    Worker(FrameWorker),
}

impl Frames {
    /// Takes in every camera's newest frame, if new, into `apf`; the heartbeat's frames
    /// are the first camera's (one sequence per heartbeat). The frames rejected so far.
    ///
    /// # Errors
    /// The error of a frame that could not be prepared (that camera drops out), or the
    /// worker's end.
    fn take_in(&mut self, apf: &mut ApfCycle, cycle: &mut Cycle<'_>) -> Result<u64, StageError> {
        let mut rejected = 0;
        match self {
            Frames::Inline(readers) => {
                for (i, reader) in readers.iter_mut().enumerate() {
                    reader.poll();
                    rejected += reader.rejected();
                    let frame = reader.latest();
                    let seq = frame.map(|(header, _)| header.header.seq);
                    if let (true, Some(seq), 0) = (apf.take_frame(i, frame)?, seq, i) {
                        cycle.frame_processed(seq);
                    }
                }
            }
            Frames::Worker(worker) => {
                if worker.thread.as_ref().is_none_or(JoinHandle::is_finished) {
                    return Err("the frame worker thread has stopped".into());
                }
                let mut failed = None;
                for (i, slot) in worker.shared.slots.iter().enumerate() {
                    rejected += worker.shared.rejected[i].load(Ordering::Relaxed);
                    // The worker holds a slot only for a swap: if now, the next cycle.
                    let Ok(mut slot) = slot.try_lock() else {
                        continue;
                    };
                    let slot = &mut *slot;
                    if let Some(e) = slot.error.take() {
                        apf.drop_frame(i);
                        failed = Some(e);
                    } else if std::mem::take(&mut slot.ready) {
                        if let (Some(stamp), 0) = (apf.install_frame(i, &mut slot.frame), i) {
                            cycle.frame_processed(stamp.seq);
                        }
                    }
                }
                if let Some(e) = failed {
                    return Err(e.into());
                }
            }
        }
        Ok(rejected)
    }
}

/// One camera's handover between the frame worker and the control loop.
struct Slot {
    /// A prepared frame when `ready`; otherwise a spare buffer for the worker.
    frame: PreparedFrame,
    /// `frame` holds a frame not yet taken in.
    ready: bool,
    /// The newest frame could not be prepared: the camera drops out.
    error: Option<ApfCycleError>,
}

/// What the worker thread and the control loop share.
struct Shared {
    slots: Vec<Mutex<Slot>>,
    /// Frames each camera's reader rejected so far.
    rejected: Vec<AtomicU64>,
    /// 1 + the sequence number of each camera's newest frame the worker has handled
    /// (prepared or failed to); 0 before the first.
    handled: Vec<AtomicU64>,
    stop: AtomicBool,
}

/// The thread that prepares the obstacle frames off the control path.
struct FrameWorker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl FrameWorker {
    /// Starts the worker on the obstacle services `names` (camera `i`: frames of
    /// `sizes[i]`), once its node and readers are open.
    fn start(
        runtime: &Runtime,
        names: &[String],
        sizes: &[(u32, u32)],
    ) -> Result<Self, ProcessError> {
        let buffers = || {
            sizes
                .iter()
                .map(|&(w, h)| PreparedFrame::new(w, h))
                .collect::<Result<Vec<_>, _>>()
                .map_err(config_err("apf"))
        };
        let shared = Arc::new(Shared {
            slots: buffers()?
                .into_iter()
                .map(|frame| {
                    Mutex::new(Slot {
                        frame,
                        ready: false,
                        error: None,
                    })
                })
                .collect(),
            rejected: names.iter().map(|_| AtomicU64::new(0)).collect(),
            handled: names.iter().map(|_| AtomicU64::new(0)).collect(),
            stop: AtomicBool::new(false),
        });
        let work = buffers()?;
        let (node_name, config) = (
            format!("{}-frames", runtime.name()),
            runtime.iceoryx2_config(),
        );
        let (config, names) = (config.clone(), names.to_vec());
        let (opened, started) = mpsc::channel();
        let thread_shared = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("frames".into())
            .spawn(move || {
                // Throughput work: it must not compete with the control loop, whatever
                // priority `[processes.apf.rt]` gives the process.
                if let Err(e) = normal_scheduling_for_this_thread() {
                    tracing::warn!("frame worker: normal scheduling refused: {e}");
                }
                open_and_prepare(&node_name, &config, &names, &thread_shared, work, &opened);
            })
            .map_err(|e| ProcessError::Worker(e.to_string()))?;
        match started.recv() {
            Ok(Ok(())) => Ok(Self {
                shared,
                thread: Some(thread),
            }),
            Ok(Err(e)) => Err(e.into()),
            Err(_) => Err(ProcessError::Worker(
                "the frame worker thread ended before its ports were open".into(),
            )),
        }
    }
}

impl Drop for FrameWorker {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The worker thread: its node and readers opened (said on `opened`), then
/// [`prepare_frames`] until told to stop.
fn open_and_prepare(
    node_name: &str,
    config: &Config,
    names: &[String],
    shared: &Shared,
    work: Vec<PreparedFrame>,
    opened: &mpsc::Sender<Result<(), RuntimeInitError>>,
) {
    match open_readers(node_name, config, names) {
        Ok((_node, readers, waiter)) => {
            let _ = opened.send(Ok(()));
            prepare_frames(shared, readers, &waiter, work);
        }
        Err(e) => {
            let _ = opened.send(Err(e));
        }
    }
}

/// The worker's ports: its node (named `node_name`), a reader of each obstacle service of
/// `names`, and the waiter for their announcements.
type WorkerPorts = (Node<ipc::Service>, Vec<LatestFrameReader<u16>>, FrameWaiter);

/// Opens the worker's ports.
fn open_readers(
    node_name: &str,
    config: &Config,
    names: &[String],
) -> Result<WorkerPorts, RuntimeInitError> {
    let node = create_node(node_name, config)?;
    let readers = names
        .iter()
        .map(|name| LatestFrameReader::new(&node, name, dapf_runtime::Trust::Siblings))
        .collect::<Result<_, _>>()?;
    let services: Vec<&str> = names.iter().map(String::as_str).collect();
    let waiter = FrameWaiter::new(&node, &services)?;
    Ok((node, readers, waiter))
}

/// The worker's loop until told to stop: on each announcement and every
/// [`FRAME_POLL_NS`], each camera's newest frame, if new, prepared into `work` and swapped
/// into its slot.
fn prepare_frames(
    shared: &Shared,
    mut readers: Vec<LatestFrameReader<u16>>,
    waiter: &FrameWaiter,
    mut work: Vec<PreparedFrame>,
) {
    let mut next = monotonic_ns();
    while !shared.stop.load(Ordering::Relaxed) {
        for (i, reader) in readers.iter_mut().enumerate() {
            let fresh = reader.poll();
            shared.rejected[i].store(reader.rejected(), Ordering::Relaxed);
            let Some((header, pixels)) = reader.latest().filter(|_| fresh) else {
                continue;
            };
            let seq = header.header.seq;
            let prepared = prepare_frame(header, pixels, &mut work[i]);
            // A poisoned slot (the control loop panicked) ends nothing here: the process
            // is on its way out.
            let mut slot = shared.slots[i].lock().unwrap_or_else(|e| e.into_inner());
            match prepared {
                Ok(()) => {
                    // What the slot held (a frame never taken in, or the buffer of an
                    // older one) is the next frame's buffer.
                    std::mem::swap(&mut slot.frame, &mut work[i]);
                    slot.ready = true;
                    slot.error = None;
                }
                Err(e) => {
                    slot.ready = false;
                    slot.error = Some(e);
                }
            }
            // Said once the slot is free again.
            drop(slot);
            shared.handled[i].store(seq + 1, Ordering::Release);
        }
        let now = monotonic_ns();
        if now >= next {
            // After a long stall, poll again from now rather than catch up.
            next = next.max(now - FRAME_POLL_NS) + FRAME_POLL_NS;
        }
        // After a failed wait the waiter only sleeps: the worker polls.
        waiter.wait(Duration::from_nanos(next - now));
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
