//! The thesis's two controllers as one step: the reference DLS-APF (chapter 5) and the
//! dual APF, d-APF (chapter 6), selectable by configuration.
//!
//! [`ApfController::step`] takes the latest obstacle depth space (or "scene unknown"), the
//! joint state, the live parameters ([`ApfSection`]) and a time, and fills an
//! [`ApfOutput`]: the repulsive joint velocity, the joint velocity limits and per-control-point
//! diagnostics. No I/O, no clock, no allocation after [`ApfController::new`]; the live
//! process and the lockstep scenario runner call the very same step.
//!
//! The equations, read as `docs/controllers.md` states them (with its departures):
//!
//! | what | equation |
//! |---|---|
//! | obstacle risk of control point c at surface distance d_c: `f_c = 1/(1 + exp((d_c/ρ − 1)·α))`, 1 within the stop distance | 5.6 |
//! | joint influence `s_c = J_cpᵀ·d̂_c·f_c` (d̂: towards the obstacle; true point Jacobians), weighted by its direction cosine through a dead-band | 5.7 |
//! | limits `q̇⁺_j = q̇max_j·(1 − min(1, f⁺_obs,j + f_act·f⁺_sing,j))`, `q̇⁻_j` likewise | 5.8, 6.1, 6.9 |
//! | repulsion direction: mean of the distance vectors in the TCP's region of interest | 5.10 |
//! | repulsion magnitude `v_max/(1 + exp((2·d_min/ρ − 1)·α))`, pivoting over frame stamps | 5.11 |
//! | DLS-APF mapping `q̇ = J†_wDLS·[v; 0]` | 5.9, 5.13–5.15 |
//! | singularity distance, risk, repulsion, activation; the TCP moves at `v_obs + v_sing`, the tool turns only by the wrist's own singularity term | 6.4–6.13 |
//! | whole-body repulsion (task priority) and speed and separation monitoring (ISO/TS 15066) | beyond the thesis |
//!
//! [`ApfStage`] wraps the controller with the latest obstacle frame and its freshness: what
//! the apf process and the scenario runner drive.
//!
//! Distances come from any [`DistanceField`]: the fast preprocessed
//! [`DepthSpace`](dapf_depth_space::DepthSpace) or the plain full-ROI reference scan
//! ([`ReferenceScan`]); both give the same distances.

#![forbid(unsafe_code)]

mod controller;
mod equations;
mod fusion;
mod stage;
pub mod visibility;

pub use controller::{
    ApfBuildError, ApfController, ApfInput, ApfOutput, ApfStepError, CpReport, DistanceField,
    ReferenceScan, Scene, TCP_LINK,
};
pub use dapf_config::apf::{
    ApfSection, ControlPointsSection, ControllerKind, DlsSection, RepulsionMode, SingularDirection,
    SingularitySection, SsmSection, MAX_CONTROL_POINTS,
};
pub use equations::{
    influence_weight, obstacle_risk, repulsion_magnitude, singularity_risk, ssm_allowed_speed,
    stop_risk,
};
pub use fusion::FusedField;
pub use stage::{ApfStage, ApfStageBuildError, FrameStamp, PreparedFrame, StageStep, MAX_CAMERAS};
