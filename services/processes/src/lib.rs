//! # dapf-processes
//!
//! The stage processes: `dapf-camera`, `dapf-segmentation`, `dapf-apf` and `dapf-driver`,
//! and the recorder (`dapf-recorder`, `dapf record`, `dapf view`).
//! Each binds one stage cycle of [`dapf_pipeline`] — the conversions, preconditions and
//! pure step it shares with the lockstep scenario runner — to [`dapf_runtime`]: iceoryx2
//! ports, the real clock, heartbeat, live configuration. A shell adds no control logic of
//! its own: it polls its subscribers, hands the latest samples to the cycle, and sends
//! what the cycle produced in loaned samples.

#![warn(missing_docs)]

pub mod apf;
pub mod camera;
pub mod driver;
pub mod recorder;
pub mod segmentation;

use std::path::Path;

use dapf_config::stage::overlay_live;
use dapf_kinematics::{BodyModel, Model};
use dapf_pipeline::{load_body, load_model, NamedCamera, RobotError, RobotSection};
use dapf_runtime::{env, RunError, Runtime, RuntimeInitError, StageError};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// Why a stage process could not start or stopped with an error.
#[derive(thiserror::Error)]
#[non_exhaustive]
pub enum ProcessError {
    /// The runtime could not start (environment, iceoryx2, configuration section).
    #[error(transparent)]
    Init(#[from] RuntimeInitError),
    /// The runtime's loop failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// `[robot]` could not be loaded.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// A stage refused its configuration: the section and the stage's reason.
    #[error("{section}: {source}")]
    Config {
        /// The configuration section, e.g. `apf`.
        section: &'static str,
        /// The stage's reason, naming the key.
        source: StageError,
    },
    /// The driver could not be built (`[task]`, the backend, `[driver]`).
    #[error(transparent)]
    Driver(#[from] dapf_pipeline::DriverCycleBuildError),
    /// The cameras of `[camera]` / `[cameras.*]`, or the `--camera` argument, are wrong.
    #[error("{0}")]
    Cameras(dapf_config::SchemaError),
    /// A thread of the process could not be started.
    #[error("thread: {0}")]
    Worker(String),
    /// The hardware backend failed at shutdown.
    #[error("driver backend: {0}")]
    Backend(#[from] dapf_driver::BackendError),
}

/// As its `Display`: a stage binary's `main` returning the error prints `Error: <reason>`.
impl std::fmt::Debug for ProcessError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(self, f)
    }
}

/// `Err(ProcessError::Config)` for `section` from a stage's own error.
fn config_err<E>(section: &'static str) -> impl FnOnce(E) -> ProcessError
where
    E: std::error::Error + Send + Sync + 'static,
{
    move |e| ProcessError::Config {
        section,
        source: Box::new(e),
    }
}

/// The configuration file the supervisor started the process with.
fn config_file() -> Option<std::path::PathBuf> {
    std::env::var_os(env::CONFIG).map(Into::into)
}

/// The `[robot]` section, its model and its body (a URDF path is relative to the
/// configuration file).
///
/// # Errors
/// [`ProcessError::Init`] for the section, [`ProcessError::Robot`] for the model or body.
pub fn robot(runtime: &Runtime) -> Result<(Model, BodyModel), ProcessError> {
    robot_with(runtime, None)
}

/// As [`robot`], the model carrying `[task]`'s tool ([`dapf_driver::TaskConfig::tooled`]):
/// the TCP the APF's TCP control point and TCP Jacobian use.
///
/// # Errors
/// As [`robot`]; [`ProcessError::Init`] for the `[task]` section.
pub fn tooled_robot(runtime: &Runtime) -> Result<(Model, BodyModel), ProcessError> {
    let task: dapf_driver::TaskConfig = runtime.section("task")?;
    task.validate().map_err(config_err("task"))?;
    robot_with(runtime, Some(&task))
}

fn robot_with(
    runtime: &Runtime,
    task: Option<&dapf_driver::TaskConfig>,
) -> Result<(Model, BodyModel), ProcessError> {
    let section: RobotSection = runtime.section("robot")?;
    let file = config_file();
    let mut model = load_model(&section, file.as_deref().map(Path::new))?;
    if let Some(task) = task {
        model = task.tooled(&model);
    }
    let body = load_body(&section, &model, file.as_deref().map(Path::new))?;
    Ok((model, body))
}

/// Every camera of the configuration ([`dapf_pipeline::cameras`]).
///
/// # Errors
/// [`ProcessError::Cameras`] naming the key.
pub fn cameras(runtime: &Runtime) -> Result<Vec<NamedCamera>, ProcessError> {
    let sections = runtime
        .config()
        .map(|c| c.sections.clone())
        .unwrap_or_default();
    dapf_pipeline::cameras(&sections).map_err(ProcessError::Cameras)
}

/// The camera a camera or segmentation process serves, from its command line: none (the
/// single camera of `[camera]`, `""`) or `--camera <name>` (of `[cameras.*]`).
///
/// # Errors
/// [`ProcessError::Cameras`] for other arguments.
pub fn camera_arg() -> Result<String, ProcessError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.as_slice() {
        [] => Ok(String::new()),
        [flag, name] if flag == "--camera" => Ok(name.clone()),
        _ => Err(ProcessError::Cameras(dapf_config::SchemaError {
            key: "args".into(),
            reason: format!(
                "\"{}\": the arguments are none (the camera of [camera]) or --camera <name> \
                 (one of [cameras.*])",
                args.join(" ")
            ),
        })),
    }
}

/// Camera `name` of the configuration (`""`: the single camera of `[camera]`).
///
/// # Errors
/// [`ProcessError::Cameras`] for a name the configuration lacks, or a bad camera.
fn camera_named(runtime: &Runtime, name: &str) -> Result<NamedCamera, ProcessError> {
    let (index, mut all) = camera_among(runtime, name)?;
    Ok(all.swap_remove(index))
}

/// Every camera of the configuration and the index of camera `name` among them
/// ([`dapf_pipeline::camera_among`]).
///
/// # Errors
/// As [`camera_named`].
fn camera_among(runtime: &Runtime, name: &str) -> Result<(usize, Vec<NamedCamera>), ProcessError> {
    let sections = runtime
        .config()
        .map(|c| c.sections.clone())
        .unwrap_or_default();
    dapf_pipeline::camera_among(&sections, name).map_err(ProcessError::Cameras)
}

/// `current` with the live keys of `[section]` from a `config/live` document laid over it,
/// then checked by `validate`; any error leaves `current` as it was (the caller keeps it).
/// `Ok(false)` when the document does not touch the section.
///
/// # Errors
/// The overlay's or `validate`'s error.
pub fn apply_live_section<T, E>(
    current: &mut T,
    section: &str,
    live_toml: &str,
    validate: impl FnOnce(&T) -> Result<(), E>,
) -> Result<bool, StageError>
where
    T: Serialize + DeserializeOwned,
    E: std::error::Error + Send + Sync + 'static,
{
    let Some(next) = overlay_live(current, section, live_toml)? else {
        return Ok(false);
    };
    validate(&next)?;
    *current = next;
    Ok(true)
}
