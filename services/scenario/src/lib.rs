//! # dapf-scenario
//!
//! `dapf scenario`'s engine: the thesis's chapter 8 experiments run by composing the same
//! pure stages the live processes bind to iceoryx2 — [`dapf_camera::SimCamera`],
//! [`dapf_segmentation::Segmenter`], [`dapf_apf::ApfStage`] and
//! [`dapf_driver::DriverCore`] with [`dapf_driver::SimBackend`] — in one process, in
//! lockstep on a simulated clock: deterministic (the same seed gives the same
//! [`dapf_report::Trace`] but for the wall-clock step times) and faster than real time.
//!
//! * [`StageConfigs`]: the stage sections of a configuration file, each parsed by its
//!   stage's schema, and the `[scenario]` section ([`ScenarioSection`]).
//! * [`Scenarios`]: the scenarios and their variants as [`RunSpec`]s (see
//!   [`scenarios`](crate::scenarios) for what each lays over the base configuration).
//! * [`Runner`]: one run, cycle by cycle, into a [`dapf_report::Trace`].
//! * [`geometry`]: where a scene's obstacle may come from without shadowing the arm.
//!
//! ```no_run
//! use dapf_scenario::{Options, Runner, Scenarios, StageConfigs};
//! let base = StageConfigs::load("config/default.toml".as_ref())?;
//! let options = Options { controller: dapf_apf::ControllerKind::Dapf, seed: 1, cycles: 1 };
//! for spec in Scenarios::new(&base, options)?.runs("holding")? {
//!     let trace = Runner::new(&spec)?.run(|_| {})?;
//!     println!("{}: {} samples", spec.name, trace.samples.len());
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod config;
pub mod geometry;
pub mod runner;
pub mod scenarios;

pub use config::{
    side_camera, RunSection, ScenarioConfigError, ScenarioSection, SceneFile, StageConfigs,
    MAX_PERCEPTION_DELAY_FRAMES, MAX_SCENARIO_CAMERAS, SCENARIO_SCHEMA, SCHEMAS,
};
pub use runner::{robot_body, RunSpec, Runner, RunnerBuildError, RunnerStepError, START_NS};
pub use scenarios::{Options, ScenarioBuildError, Scenarios, SCENARIOS};
