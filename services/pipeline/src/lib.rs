//! # dapf-pipeline
//!
//! Each stage's cycle over the wire types, once: the conversions between the messages
//! (`JointState`, `ApfCommand`, frames with their [`FrameHeader`]) and a pure stage's
//! inputs and outputs, the preconditions (a joint state young enough to act on, a colour
//! frame that matches its depth frame, a frame not taken in before), the stage step and the
//! messages it produces — with no transport and no clock of its own.
//!
//! Two bindings use it, and nothing else does this work:
//!
//! * `dapf-processes`: each stage process binds its cycle to iceoryx2 ports (the latest
//!   sample of a subscriber in, a loaned sample out) and the real clock.
//! * `dapf-scenario`: the lockstep runner binds the same cycles to in-memory buffers and a
//!   simulated clock.
//!
//! | cycle | in | out |
//! |---|---|---|
//! | [`CameraCycle`] | latest `JointState` | depth + colour frame headers (pixels into caller buffers) |
//! | [`SegmentationCycle`] | a depth frame, its colour frame, latest `JointState` | obstacle + workpiece frame header |
//! | [`ApfCycle`] | latest obstacle frame, latest `JointState` | `ApfCommand` |
//! | [`DriverCycle`] | latest `ApfCommand`, the hardware backend | `JointState` |
//!
//! Also here: the `[robot]` section and the model and body every stage loads from it
//! ([`RobotSection`]), and the frame-header ↔ camera conversions.

#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod apf;
mod camera;
mod cameras;
mod driver;
mod frame;
mod robot;
pub mod schema;
mod segmentation;

pub use apf::{prepare_frame, ApfCycle, ApfCycleError, JOINT_STATE_TIMEOUT_NS};
pub use camera::{CameraCycle, CameraFrame};
pub use cameras::{camera, camera_among, cameras, frame_phase_ns, NamedCamera};
pub use dapf_apf::PreparedFrame;
pub use driver::{
    BackendFault, BackendHealth, BackendStatus, DriverCycle, DriverCycleBuildError,
    MAX_CONSECUTIVE_RETRIES,
};
pub use frame::{camera_from_header, frame_header, frame_to_pose, pose_to_frame, FrameSizeError};
pub use robot::{load_body, load_model, RobotBodySection, RobotError, RobotSection, ToolSection};
pub use segmentation::{
    JointHistory, Ready, Segmentation, SegmentationBuildError, SegmentationCycle,
    SegmentationCycleError, JOINT_HISTORY_LEN,
};

/// Period of a loop at `rate_hz`, ns.
#[must_use]
pub fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round() as u64
}

/// The first six joints of a wire array (the pipeline drives 6-axis arms).
#[must_use]
pub fn first6(v: &[f64; dapf_ipc_types::MAX_JOINTS]) -> [f64; 6] {
    std::array::from_fn(|j| v[j])
}
