//! The driver of the d-APF runtime as a pure library: the per-cycle control law
//! ([`DriverCore`]: attractive PID on the task reference, the APF's repulsion and limits,
//! Ruckig's jerk-limited velocity interface, the safety stops), the looped pick-and-place
//! reference ([`Task`]), the `[driver]` and `[task]` configuration sections and the
//! hardware backends ([`HardwareBackend`]: [`SimBackend`], [`MirrorBackend`]).
//!
//! No IPC, no clock, no logging: the `dapf-driver` process binds [`DriverCore::step`] to
//! iceoryx2 and the real clock, and the lockstep scenario runner calls the same step on a
//! simulated clock. Nothing allocates after construction. This crate does not depend on
//! `dapf-ipc-types`; the process converts an `ApfCommand` into [`ApfTerms`].
//!
//! ```
//! use dapf_driver::{ApfTerms, DriverConfig, DriverCore, DriverInput, DriverOutput, Task, TaskConfig};
//! let model = dapf_kinematics::builtin("ur10e")?;
//! let cfg = DriverConfig::default();
//! let task_cfg = TaskConfig::default();
//! let task = Task::new(&model, &task_cfg, &cfg)?;
//! let mut core = DriverCore::new(&cfg, &task, task_cfg.home)?;
//! let free = ApfTerms {
//!     stamp_ns: 0,
//!     q_dot_rep: [0.0; 6],
//!     q_dot_min: [-3.0; 6],
//!     q_dot_max: [3.0; 6],
//! };
//! let input = DriverInput { t_ns: 0, measured_q: task_cfg.home, measured_dq: [0.0; 6], apf: Some(free), robot_hold: None };
//! let mut out = DriverOutput::default();
//! core.step(&task, &input, &mut out);
//! assert_eq!(out.mode, dapf_driver::DriveMode::Tracking);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod backend;
pub mod config;
pub mod core;
pub mod task;

/// Joints driven (the UR10e).
pub const N: usize = 6;

pub use crate::core::{
    ApfTerms, DriveMode, DriverBuildError, DriverCore, DriverInput, DriverOutput, FaultReason,
    RobotHold, StopReason,
};
pub use backend::{
    BackendError, BackendErrorKind, BackendOp, HardwareBackend, Lifecycle, MirrorBackend,
    RobotCommand, RobotState, Severity, SimBackend, SimConfig, SimConfigError, MAX_LATENCY_CYCLES,
};
pub use config::{
    worst_case_stop_time_s, BackendKind, DriverConfig, DriverConfigError, UrConfig,
    MAX_UR_COMMAND_TIMEOUT_MS,
};
pub use task::{Task, TaskBuildError, TaskConfig, TaskPoint, ToolConfig, WaypointConfig};
