//! The configuration of a scenario run: the stage sections of a dapf configuration file
//! (`[robot]`, `[camera]`, `[segmentation]`, `[apf]`, `[driver]`, `[task]`), each parsed by
//! its stage's own schema, plus the `[scenario]` section of the runner itself; and a
//! user-written scene ([`SceneFile`], `dapf scenario run FILE.toml`): the same tables laid
//! over a base configuration, plus `[run]`.

use std::path::Path;

use dapf_apf::ApfSection;
use dapf_camera::{CameraConfig, SourceKind};
use dapf_config::{SchemaError, SectionSchema};
use dapf_driver::{DriverConfig, TaskConfig};
use dapf_pipeline::{NamedCamera, RobotSection};
use dapf_report::Thresholds;
use dapf_segmentation::SegmentationConfig;
use serde::de::DeserializeOwned;
use serde::Deserialize;
use toml::{Table, Value};

/// `[scenario]`: `dapf scenario`'s section (read by no process).
pub const SCENARIO_SCHEMA: SectionSchema = SectionSchema {
    name: "scenario",
    live: &[],
    check: |sections, _| {
        let table = sections.get("scenario").cloned().unwrap_or_default();
        ScenarioSection::from_table(&table)
            .and_then(|s| s.validate())
            .map_err(|e| SchemaError::from_stage("scenario", &e))
    },
};

/// The schema of every section of a dapf configuration file: the pipeline's stages and
/// `[scenario]`. What `dapf config check`, `dapf start`, `dapf reload` and `dapf scenario`
/// check a file with.
pub const SCHEMAS: [SectionSchema; 9] = {
    let [a, b, c, d, e, f, g, h] = dapf_pipeline::schema::SCHEMAS;
    [a, b, c, d, e, f, g, h, SCENARIO_SCHEMA]
};

/// Largest `scenario.perception_delay_frames`.
pub const MAX_PERCEPTION_DELAY_FRAMES: u32 = 16;

/// The `[scenario]` section: the runner's own keys and, beside them, the metric
/// thresholds (dapf-report's [`Thresholds`]: `safety_distance_m`, `stop_distance_m`,
/// `det_j_tcp_min`, `speed_margin`).
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioSection {
    /// Camera frames between a frame's segmentation and its arrival at the APF
    /// (`update_frame`), in `0..=16`. Default 0: the frame is taken in right after it is
    /// segmented.
    pub perception_delay_frames: u32,
    /// Number of seeded obstacle paths of the `random` scenario, `1..=10000`. Default 100.
    pub random_runs: u32,
    /// Shortest length of each `random` run, s, in `[1, 600]` (a slow sphere lengthens its run
    /// until it has left). Default 6.
    pub random_duration_s: f64,
    /// What the metrics judge a run against.
    pub thresholds: Thresholds,
}

/// The runner's keys of `[scenario]`; every other key is a threshold.
const RUNNER_KEYS: [&str; 3] = [
    "perception_delay_frames",
    "random_runs",
    "random_duration_s",
];

impl Default for ScenarioSection {
    fn default() -> Self {
        Self {
            perception_delay_frames: 0,
            random_runs: 100,
            random_duration_s: 6.0,
            thresholds: Thresholds::default(),
        }
    }
}

impl ScenarioSection {
    /// The section from its TOML table: the runner's keys, every other key a threshold.
    ///
    /// # Errors
    /// [`ScenarioConfigError::Section`] for a wrong type or an unknown key.
    pub fn from_table(table: &Table) -> Result<Self, ScenarioConfigError> {
        fn value<T: DeserializeOwned>(key: &str, v: &Value) -> Result<T, ScenarioConfigError> {
            v.clone()
                .try_into()
                .map_err(|e: toml::de::Error| ScenarioConfigError::Section {
                    section: "scenario",
                    reason: format!("{key}: {}", e.message()),
                })
        }
        let mut s = Self::default();
        let mut rest = Table::new();
        for (key, v) in table {
            match key.as_str() {
                "perception_delay_frames" => s.perception_delay_frames = value(key, v)?,
                "random_runs" => s.random_runs = value(key, v)?,
                "random_duration_s" => s.random_duration_s = value(key, v)?,
                _ => {
                    rest.insert(key.clone(), v.clone());
                }
            }
        }
        s.thresholds = Value::Table(rest)
            .try_into()
            .map_err(|e: toml::de::Error| ScenarioConfigError::Section {
                section: "scenario",
                reason: format!(
                    "{} (keys: {}, and the thresholds)",
                    e.message(),
                    RUNNER_KEYS.join(", ")
                ),
            })?;
        Ok(s)
    }
}

impl<'de> Deserialize<'de> for ScenarioSection {
    /// Through [`ScenarioSection::from_table`] (runner keys, every other key a threshold).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let table = Table::deserialize(d)?;
        Self::from_table(&table).map_err(serde::de::Error::custom)
    }
}

/// `[run]` of a scene file.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Scenario time simulated, s, in (0, 86400]. Required.
    pub duration_s: f64,
    /// Hold `task.home` (a one-waypoint task to home's own pose) instead of running the
    /// task loop. Default false.
    #[serde(default)]
    pub hold: bool,
}

/// The tables a scene file may have, each checked against its stage's schema (so that an
/// unknown key or a wrong type names the file, the line and the key).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // Read for the check only: the values are taken from the merged tables.
struct SceneSchema {
    robot: Option<RobotSection>,
    camera: Option<CameraConfig>,
    segmentation: Option<SegmentationConfig>,
    apf: Option<ApfSection>,
    driver: Option<DriverConfig>,
    task: Option<TaskConfig>,
    scenario: Option<ScenarioSection>,
    run: RunSection,
}

/// A user-written scene: a base configuration with the file's tables laid over it (tables
/// merge key by key; values and arrays, such as `camera.operator.path`, replace), and its
/// `[run]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneFile {
    /// The merged sections, validated.
    pub stages: StageConfigs,
    /// `[run]`.
    pub run: RunSection,
}

impl SceneFile {
    /// The scene at `path` laid over the configuration file `base`.
    ///
    /// # Errors
    /// [`ScenarioConfigError::File`] naming `path`, the line and the key for a syntax error,
    /// an unknown table or key, or a wrong type; [`ScenarioConfigError::Invalid`] naming the
    /// `section.key` of a value out of range (or `run.duration_s`).
    pub fn load(path: &Path, base: &Path) -> Result<Self, ScenarioConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioConfigError::Invalid(format!("{file}: cannot read: {e}")))?;
        let schema: SceneSchema = dapf_config::parse_as(&text, &file)?;
        let top: Table = dapf_config::parse_as(&text, &file)?;
        let mut cfg = dapf_config::Config::load(base, &SCHEMAS)?;
        for (name, value) in &top {
            if let (Value::Table(t), false) = (value, name == "run") {
                let section = cfg.sections.entry(name.clone()).or_default();
                dapf_config::stage::overlay(section, t);
            }
        }
        let mut stages = StageConfigs::from_config(&cfg)?;
        if let Some(urdf) = &stages.robot.urdf {
            // Relative to the file that set it.
            let from = if schema.robot.is_some_and(|r| r.urdf.is_some()) {
                path
            } else {
                base
            };
            stages.robot.urdf = Some(dapf_config::Config::resolve(from, urdf));
        }
        stages.validate()?;
        let run = schema.run;
        if !(run.duration_s > 0.0 && run.duration_s <= 86_400.0) {
            return Err(ScenarioConfigError::Invalid(format!(
                "{file}: run.duration_s = {} outside (0, 86400]",
                run.duration_s
            )));
        }
        Ok(Self { stages, run })
    }
}

/// Why a scenario configuration cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScenarioConfigError {
    /// The file could not be read or is not a valid dapf configuration.
    #[error(transparent)]
    File(#[from] dapf_config::ConfigError),
    /// A section does not fit its stage's schema.
    #[error("[{section}]: {reason}")]
    Section {
        /// The section, e.g. `camera`.
        section: &'static str,
        /// What is wrong, with the key.
        reason: String,
    },
    /// A value is out of range; the message names the `section.key`.
    #[error("{0}")]
    Invalid(String),
}

/// Most cameras of a scenario run.
pub const MAX_SCENARIO_CAMERAS: usize = 4;

/// `camera` turned a quarter turn (counter-clockwise) about the robot base's z axis: the
/// robot seen from its side (the second camera, `side`, of `config/two-cameras.toml`).
/// From there the gap between the arm and an operator in front of it, which the first
/// camera cannot see, is in view; a camera opposite the first would look at the operator
/// through the robot (docs/cameras.md).
#[must_use]
pub fn side_camera(camera: &CameraConfig) -> CameraConfig {
    let mut c = camera.clone();
    let [x, y, z] = camera.position;
    c.position = [-y, x, z];
    let r = camera.rotation;
    c.rotation = [r[1].map(|v| -v), r[0], r[2]];
    c
}

/// Every section a run needs, typed.
#[derive(Clone, Debug, PartialEq)]
pub struct StageConfigs {
    /// `[robot]` (a relative URDF path is already resolved against the file).
    pub robot: RobotSection,
    /// `[camera]` (or the first of `[cameras.*]`): the first camera and the simulated scene
    /// every camera renders (must be `source = "sim"`).
    pub camera: CameraConfig,
    /// The other cameras of `[cameras.*]`, in name order (`dapf scenario --cameras`):
    /// each renders the first camera's scene ([`StageConfigs::camera_views`]).
    pub other_cameras: Vec<NamedCamera>,
    /// `[segmentation]`.
    pub segmentation: SegmentationConfig,
    /// `[apf]`.
    pub apf: ApfSection,
    /// `[driver]`.
    pub driver: DriverConfig,
    /// `[task]`.
    pub task: TaskConfig,
    /// `[scenario]`.
    pub scenario: ScenarioSection,
}

fn section<T: DeserializeOwned + Default>(
    cfg: &dapf_config::Config,
    name: &'static str,
) -> Result<T, ScenarioConfigError> {
    match cfg.sections.get(name) {
        None => Ok(T::default()),
        Some(table) => {
            table
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| ScenarioConfigError::Section {
                    section: name,
                    reason: e.message().to_owned(),
                })
        }
    }
}

impl StageConfigs {
    /// The sections of the configuration file at `path`, validated.
    ///
    /// # Errors
    /// [`ScenarioConfigError`] naming the file, section or key at fault.
    pub fn load(path: &Path) -> Result<Self, ScenarioConfigError> {
        let cfg = dapf_config::Config::load(path, &SCHEMAS)?;
        let mut stages = Self::from_config(&cfg)?;
        if let Some(urdf) = &stages.robot.urdf {
            stages.robot.urdf = Some(dapf_config::Config::resolve(path, urdf));
        }
        stages.validate()?;
        Ok(stages)
    }

    /// The sections of a parsed configuration (defaults for missing ones), not validated.
    ///
    /// # Errors
    /// [`ScenarioConfigError::Section`] when a section does not fit its schema.
    pub fn from_config(cfg: &dapf_config::Config) -> Result<Self, ScenarioConfigError> {
        // `[cameras.*]` are laid over `[camera]` (and checked) by the pipeline's reading.
        let cameras = match cfg.sections.contains_key("cameras") {
            true => Some(dapf_pipeline::cameras(&cfg.sections).map_err(|e| {
                ScenarioConfigError::Section {
                    section: "cameras",
                    reason: e.to_string(),
                }
            })?),
            false => None,
        };
        Ok(Self {
            robot: section(cfg, "robot")?,
            camera: match &cameras {
                Some(c) => c[0].config.clone(),
                None => section(cfg, "camera")?,
            },
            other_cameras: cameras.map(|c| c[1..].to_vec()).unwrap_or_default(),
            segmentation: section(cfg, "segmentation")?,
            apf: section(cfg, "apf")?,
            driver: section(cfg, "driver")?,
            task: section(cfg, "task")?,
            scenario: match cfg.sections.get("scenario") {
                Some(table) => ScenarioSection::from_table(table)?,
                None => ScenarioSection::default(),
            },
        })
    }

    /// The configuration of every camera a run renders: the first, then each of
    /// [`StageConfigs::other_cameras`] with its own pose, intrinsics, rate and noise model
    /// but the first camera's scene — its operator, static objects and robot drawing —
    /// which the scenarios lay out, and noise seed `camera.noise.seed + i` for camera `i`.
    #[must_use]
    pub fn camera_views(&self) -> Vec<CameraConfig> {
        let mut views = vec![self.camera.clone()];
        for (i, other) in self.other_cameras.iter().enumerate() {
            let mut c = other.config.clone();
            c.operator = self.camera.operator.clone();
            c.objects = self.camera.objects.clone();
            c.robot = self.camera.robot.clone();
            c.noise.seed = self.camera.noise.seed.wrapping_add(i as u64 + 1);
            views.push(c);
        }
        views
    }

    /// Keeps the first `n` cameras (1 to [`MAX_SCENARIO_CAMERAS`]); with one camera
    /// configured and `n = 2`, adds [`side_camera`] of the first (the second camera of
    /// `config/two-cameras.toml`).
    ///
    /// # Errors
    /// [`ScenarioConfigError::Invalid`] for `n` outside the range, or more cameras than
    /// the file has beyond the one [`side_camera`] adds.
    pub fn set_cameras(&mut self, n: usize) -> Result<(), ScenarioConfigError> {
        let have = 1 + self.other_cameras.len();
        if !(1..=MAX_SCENARIO_CAMERAS).contains(&n) || n > have.max(2) {
            return Err(ScenarioConfigError::Invalid(format!(
                "--cameras {n}: allowed 1 to {}, this configuration has {have} camera{} \
                 (dapf adds a second one at the robot's side)",
                have.clamp(2, MAX_SCENARIO_CAMERAS),
                if have == 1 { "" } else { "s" }
            )));
        }
        if n == 2 && have == 1 {
            self.other_cameras.push(NamedCamera {
                name: "side".into(),
                config: side_camera(&self.camera),
            });
        }
        self.other_cameras.truncate(n - 1);
        Ok(())
    }

    /// Checks every section with its stage's `validate` (the task's IK and the robot
    /// model are checked when a run is built).
    ///
    /// # Errors
    /// [`ScenarioConfigError::Invalid`] naming the first bad `section.key` and its value.
    pub fn validate(&self) -> Result<(), ScenarioConfigError> {
        let invalid = |e: &dyn std::fmt::Display| ScenarioConfigError::Invalid(e.to_string());
        self.camera.validate().map_err(|e| invalid(&e))?;
        for c in &self.other_cameras {
            c.config.validate().map_err(|e| invalid(&e))?;
        }
        let sources =
            std::iter::once(&self.camera).chain(self.other_cameras.iter().map(|c| &c.config));
        let source = match sources.map(|c| c.source).find(|s| *s != SourceKind::Sim) {
            None | Some(SourceKind::Sim) => None,
            Some(SourceKind::Replay) => Some("replay"),
            Some(SourceKind::Mcap) => Some("mcap"),
        };
        if let Some(source) = source {
            return Err(ScenarioConfigError::Invalid(format!(
                "camera.source = \"{source}\": scenarios render their own scene and measure the \
                 robot's separation from its operator, which a recording does not know; use \
                 \"sim\" (replay a recording through the live pipeline, `dapf start`)"
            )));
        }
        self.segmentation.validate().map_err(|e| invalid(&e))?;
        self.apf.validate(6).map_err(|e| {
            ScenarioConfigError::Invalid(format!("apf.{} = {}: {}", e.key, e.value, e.allowed))
        })?;
        self.driver.validate().map_err(|e| invalid(&e))?;
        if self.driver.backend != dapf_driver::BackendKind::Sim {
            return Err(ScenarioConfigError::Invalid(
                "driver.backend = \"ur\": scenarios move their own simulated arm in lockstep, use \"sim\""
                    .into(),
            ));
        }
        self.task.validate().map_err(|e| invalid(&e))?;
        self.scenario.validate()
    }
}

impl ScenarioSection {
    /// Checks the runner's keys and the thresholds.
    ///
    /// # Errors
    /// [`ScenarioConfigError::Invalid`] naming the `scenario.<key>` and its value.
    pub fn validate(&self) -> Result<(), ScenarioConfigError> {
        if self.perception_delay_frames > MAX_PERCEPTION_DELAY_FRAMES {
            return Err(ScenarioConfigError::Invalid(format!(
                "scenario.perception_delay_frames = {} outside [0, {MAX_PERCEPTION_DELAY_FRAMES}]",
                self.perception_delay_frames
            )));
        }
        if !(1..=10_000).contains(&self.random_runs) {
            return Err(ScenarioConfigError::Invalid(format!(
                "scenario.random_runs = {} outside [1, 10000]",
                self.random_runs
            )));
        }
        if !(1.0..=600.0).contains(&self.random_duration_s) {
            return Err(ScenarioConfigError::Invalid(format!(
                "scenario.random_duration_s = {} outside [1, 600]",
                self.random_duration_s
            )));
        }
        self.thresholds
            .validate()
            .map_err(|e| ScenarioConfigError::Invalid(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ScenarioSection, ScenarioConfigError> {
        let table: Table = text.parse().unwrap();
        ScenarioSection::from_table(&table)
    }

    #[test]
    fn scenario_section_splits_runner_keys_from_thresholds() {
        let s = parse("perception_delay_frames = 2\nsafety_distance_m = 0.2\n").unwrap();
        assert_eq!(s.perception_delay_frames, 2);
        assert_eq!(s.random_runs, 100);
        assert_eq!(s.thresholds.safety_distance_m, 0.2);
        assert_eq!(
            s.thresholds.stop_distance_m,
            Thresholds::default().stop_distance_m
        );
        s.validate().unwrap();
        assert_eq!(parse("").unwrap(), ScenarioSection::default());
    }

    /// The shipped UR configurations pass `dapf config check`, but a scenario refuses them
    /// (it moves its own simulated arm).
    #[test]
    fn a_scenario_refuses_the_ur_backend() {
        for file in ["ur10e-ursim.toml", "ur10e-real.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../config")
                .join(file);
            let err = StageConfigs::load(&path).unwrap_err().to_string();
            assert!(err.contains("driver.backend = \"ur\""), "{file}: {err}");
        }
    }

    #[test]
    fn scenario_errors_name_the_key() {
        let err = parse("random_runs = \"many\"\n").unwrap_err().to_string();
        assert!(
            err.contains("[scenario]") && err.contains("random_runs"),
            "{err}"
        );
        let err = parse("colour = 1\n").unwrap_err().to_string();
        assert!(err.contains("colour"), "{err}");
        for (text, key) in [
            (
                "perception_delay_frames = 17",
                "scenario.perception_delay_frames = 17",
            ),
            ("random_runs = 0", "scenario.random_runs = 0"),
            (
                "random_duration_s = 0.5",
                "scenario.random_duration_s = 0.5",
            ),
        ] {
            let err = parse(text).unwrap().validate().unwrap_err().to_string();
            assert!(err.contains(key), "{text}: {err}");
        }
    }

    #[test]
    fn a_scene_file_overlays_its_base_key_by_key() {
        let dir = std::env::temp_dir().join(format!("dapf-scene-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let base = dir.join("base.toml");
        std::fs::write(
            &base,
            "[camera]\nrate_hz = 15.0\nposition = [0.0, -2.0, 1.0]\n\
             [camera.operator]\nstart_s = 2.0\npath = [{ t_s = 0.0, position = [1.0, 0.0, 0.0] }, \
             { t_s = 1.0, position = [2.0, 0.0, 0.0] }]\n[scenario]\nrearm_s = 5.0\n",
        )
        .unwrap();
        let scene = dir.join("scene.toml");
        std::fs::write(
            &scene,
            "[camera]\nposition = [0.5, -2.5, 1.0]\n[camera.operator]\n\
             path = [{ t_s = 0.0, position = [0.0, 0.0, 1.0] }]\n[run]\nduration_s = 3.0\n",
        )
        .unwrap();
        let s = SceneFile::load(&scene, &base).unwrap();
        // The scene's keys win; the base's others stay; arrays are replaced whole.
        assert_eq!(s.stages.camera.position, [0.5, -2.5, 1.0]);
        assert_eq!(s.stages.camera.rate_hz, 15.0);
        assert_eq!(s.stages.camera.operator.start_s, 2.0);
        assert_eq!(s.stages.camera.operator.path.len(), 1);
        assert_eq!(s.stages.scenario.thresholds.rearm_s, 5.0);
        assert_eq!(
            s.run,
            RunSection {
                duration_s: 3.0,
                hold: false
            }
        );
        // A wrong type names the scene file, its line and the key.
        std::fs::write(&scene, "[run]\nduration_s = 3.0\nhold = \"yes\"\n").unwrap();
        let err = SceneFile::load(&scene, &base).unwrap_err().to_string();
        assert!(err.contains("scene.toml:3:1: run.hold"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn stage_sections_are_checked_by_their_schemas() {
        let cfg = dapf_config::Config::parse("[camera]\nrate_hz = 100.0\n", "t.toml", &[]).unwrap();
        let err = StageConfigs::from_config(&cfg)
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains("camera.rate_hz = 100"), "{err}");
        let cfg = dapf_config::Config::parse("[driver]\nrate = 1\n", "t.toml", &[]).unwrap();
        let err = StageConfigs::from_config(&cfg).unwrap_err().to_string();
        assert!(err.contains("[driver]") && err.contains("rate"), "{err}");
    }
}
