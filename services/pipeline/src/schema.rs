//! The schemas of the stage sections (`[camera]`, `[cameras.*]`, `[segmentation]`, `[apf]`, `[driver]`,
//! `[task]`, `[robot]`): each reads its section into the stage's own typed struct and
//! runs the stage's own `validate`, so `dapf config check`, `dapf start` and `dapf reload`
//! refuse exactly what the stage would (docs/safety.md, "What the configuration may say").

use std::path::Path;

use dapf_config::schema::typed;
use dapf_config::{SchemaError, SectionSchema, Sections};
use dapf_driver::{DriverConfig, Task, TaskConfig};
use dapf_segmentation::SegmentationConfig;

use crate::cameras::cameras;
use crate::robot::{load_body, load_model, RobotSection};

fn stage<T>(
    section: &str,
    check: impl FnOnce(&T) -> Result<(), String>,
    value: T,
) -> Result<T, SchemaError> {
    check(&value).map_err(|e| SchemaError::from_stage(section, &e))?;
    Ok(value)
}

fn driver(sections: &Sections) -> Result<DriverConfig, SchemaError> {
    let driver: DriverConfig = typed(sections, "driver")?;
    stage(
        "driver",
        |d: &DriverConfig| d.validate().map_err(|e| e.to_string()),
        driver,
    )
}

fn robot(sections: &Sections, file: &Path) -> Result<dapf_kinematics::Model, SchemaError> {
    let robot: RobotSection = typed(sections, "robot")?;
    let model = load_model(&robot, Some(file)).map_err(|e| SchemaError::from_stage("robot", &e))?;
    load_body(&robot, &model, Some(file)).map_err(|e| SchemaError::from_stage("robot", &e))?;
    Ok(model)
}

/// `[camera]`: the single camera, or what the cameras of `[cameras.*]` share (no live
/// keys: a change restarts the camera processes).
pub const CAMERA: SectionSchema = SectionSchema {
    name: "camera",
    live: &[],
    check: |sections, _| cameras(sections).map(|_| ()),
};

/// `[cameras.<name>]`: several cameras, each over `[camera]` ([`crate::cameras`]).
pub const CAMERAS: SectionSchema = SectionSchema {
    name: "cameras",
    live: &[],
    check: |sections, _| cameras(sections).map(|_| ()),
};

/// `[segmentation]`.
pub const SEGMENTATION: SectionSchema = SectionSchema {
    name: "segmentation",
    live: SegmentationConfig::LIVE,
    check: |sections, _| {
        let config: SegmentationConfig = typed(sections, "segmentation")?;
        config
            .validate()
            .map_err(|e| SchemaError::from_stage("segmentation", &e))
    },
};

/// `[apf]`, and its frame timeout against the camera's period: a timeout shorter than one
/// frame would call every scene unknown between two frames.
pub const APF: SectionSchema = SectionSchema {
    name: "apf",
    live: dapf_config::apf::LIVE,
    check: |sections, _| {
        let apf = dapf_config::apf::check(sections)?;
        // A bad camera section is the camera schema's to report.
        for camera in cameras(sections).unwrap_or_default() {
            let period_ms = 1e3 / camera.config.rate_hz;
            if apf.frame_timeout_ms < period_ms {
                let rate = if camera.name.is_empty() {
                    "camera.rate_hz".to_owned()
                } else {
                    format!("the rate_hz of cameras.{}", camera.name)
                };
                return Err(SchemaError {
                    key: "apf.frame_timeout_ms".into(),
                    reason: format!(
                        "apf.frame_timeout_ms = {}: must be at least one camera period, \
                         1000 / {rate} = {period_ms:.1} ms",
                        apf.frame_timeout_ms
                    ),
                });
            }
        }
        Ok(())
    },
};

/// `[driver]`.
pub const DRIVER: SectionSchema = SectionSchema {
    name: "driver",
    live: DriverConfig::LIVE,
    check: |sections, _| driver(sections).map(|_| ()),
};

/// `[task]`: its keys, and (with a valid `[robot]` and `[driver]`) the whole plan: every
/// waypoint reachable, every segment planned within the driver's limits.
pub const TASK: SectionSchema = SectionSchema {
    name: "task",
    live: &[],
    check: |sections, file| {
        let task: TaskConfig = typed(sections, "task")?;
        task.validate()
            .map_err(|e| SchemaError::from_stage("task", &e))?;
        // A bad robot or driver section is their schema's to report.
        if let (Ok(model), Ok(driver)) = (robot(sections, file), driver(sections)) {
            Task::new(&model, &task, &driver).map_err(|e| SchemaError::from_stage("task", &e))?;
        }
        Ok(())
    },
};

/// `[robot]`: the model (built-in name or URDF, relative to the configuration file) and
/// its body.
pub const ROBOT: SectionSchema = SectionSchema {
    name: "robot",
    live: &[],
    check: |sections, file| robot(sections, file).map(|_| ()),
};

/// `[recorder]`: the recorder process's section (no live keys).
pub const RECORDER: SectionSchema = SectionSchema {
    name: "recorder",
    live: &[],
    check: |sections, _| {
        let config: dapf_recording::RecorderConfig = typed(sections, "recorder")?;
        config
            .validate()
            .map_err(|e| SchemaError::from_stage("recorder", &e))
    },
};

/// Every stage section of the pipeline.
pub const SCHEMAS: [SectionSchema; 8] = [
    CAMERA,
    CAMERAS,
    SEGMENTATION,
    APF,
    DRIVER,
    TASK,
    ROBOT,
    RECORDER,
];
