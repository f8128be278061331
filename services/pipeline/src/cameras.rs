//! The cameras of a configuration: `[camera]` alone (one camera, today's files), or
//! `[cameras.<name>]` tables, each laid over `[camera]` (which then holds what the cameras
//! share: the scene, the operator, the noise, the intrinsics) — the cell of the thesis's
//! §8.2 had two cameras.
//!
//! ```toml
//! [camera]                      # shared by both
//! rate_hz = 30.0
//! [cameras.front]
//! position = [-0.5, -3.0, 0.8]
//! [cameras.back]
//! position = [0.5, 3.0, 0.8]
//! rotation = [[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]
//! ```
//!
//! Camera `<name>` runs as its own camera and segmentation process (`dapf-camera --camera
//! <name>`, `dapf-segmentation --camera <name>`) on its own services
//! ([`CameraServices::of`]); the APF fuses every camera's obstacle frame.

use dapf_camera::{CameraConfig, SourceKind};
use dapf_config::schema::typed;
use dapf_config::{SchemaError, Sections};
use dapf_ipc_types::services::{CameraServices, MAX_CAMERAS, MAX_CAMERA_NAME_LEN};
use toml::{Table, Value};

/// One camera of a configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedCamera {
    /// `<name>` of `[cameras.<name>]`; `""` for the single camera of `[camera]`.
    pub name: String,
    /// Its configuration, validated.
    pub config: CameraConfig,
}

impl NamedCamera {
    /// Its services.
    #[must_use]
    pub fn services(&self) -> CameraServices {
        CameraServices::of(&self.name)
    }

    /// How it is called in messages: `camera` or `camera "<name>"`.
    #[must_use]
    pub fn label(&self) -> String {
        if self.name.is_empty() {
            "camera".into()
        } else {
            format!("camera \"{}\"", self.name)
        }
    }
}

/// When camera `index` of `count` takes its frames, within its frame period of
/// `period_ns`: at `index / count` of the period (ns after a multiple of the period on the
/// monotonic clock). The cameras' frames interleave instead of arriving together: the APF
/// gets a new view `count` times per period, and the camera and segmentation processes of
/// different cameras do not compete for the cores at the same moment. The scenario runner
/// stamps its frames alike.
#[must_use]
pub fn frame_phase_ns(index: usize, count: usize, period_ns: u64) -> u64 {
    period_ns * index as u64 / count.max(1) as u64
}

/// `table` with `over` laid over it: keys of `over` replace those of `table`, tables are
/// merged key by key (so `[cameras.back.noise] seed = 1` keeps the shared noise's σ).
fn overlay(table: &Table, over: &Table) -> Table {
    let mut out = table.clone();
    for (key, value) in over {
        let merged = match (out.get(key), value) {
            (Some(Value::Table(a)), Value::Table(b)) => Value::Table(overlay(a, b)),
            _ => value.clone(),
        };
        out.insert(key.clone(), merged);
    }
    out
}

fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= MAX_CAMERA_NAME_LEN
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

/// Every camera of `sections`, in name order: the named cameras of `[cameras.*]` (each
/// over `[camera]`), or, without `[cameras]`, the single camera of `[camera]`.
///
/// # Errors
/// [`SchemaError`] naming the key: a bad name, more than [`MAX_CAMERAS`] cameras, a wrong
/// type or value in a camera (`cameras.<name>.<key>`), or an MCAP replay among several
/// cameras (a recording holds one camera).
pub fn cameras(sections: &Sections) -> Result<Vec<NamedCamera>, SchemaError> {
    let base = sections.get("camera").cloned().unwrap_or_default();
    let Some(named) = sections.get("cameras") else {
        let config: CameraConfig = typed(sections, "camera")?;
        config
            .validate()
            .map_err(|e| SchemaError::from_stage("camera", &e))?;
        return Ok(vec![NamedCamera {
            name: String::new(),
            config,
        }]);
    };
    if named.is_empty() || named.len() > MAX_CAMERAS {
        return Err(SchemaError {
            key: "cameras".into(),
            reason: format!(
                "{} cameras: allowed 1 to {MAX_CAMERAS} [cameras.<name>] tables",
                named.len()
            ),
        });
    }
    let mut out = Vec::with_capacity(named.len());
    for (name, value) in named {
        let key = format!("cameras.{name}");
        if !valid_name(name) {
            return Err(SchemaError {
                key,
                reason: format!(
                    "camera names are 1 to {MAX_CAMERA_NAME_LEN} characters of a-z, 0-9, '_' \
                     and '-'"
                ),
            });
        }
        let Value::Table(over) = value else {
            return Err(SchemaError {
                key,
                reason: "must be a table ([cameras.<name>]) of camera keys".into(),
            });
        };
        let mut one = Sections::new();
        one.insert(key.clone(), overlay(&base, over));
        let config: CameraConfig = typed(&one, &key)?;
        config.validate().map_err(|e| {
            // The camera's keys are named `camera.<key>`: here they are this camera's.
            let reason = e.to_string();
            let reason = match reason.strip_prefix("camera") {
                Some(rest) => format!("{key}{rest}"),
                None => reason,
            };
            SchemaError::from_stage(&key, &reason)
        })?;
        if config.source == SourceKind::Mcap && named.len() > 1 {
            return Err(SchemaError {
                key: format!("{key}.source"),
                reason: "an MCAP recording holds one camera: replay it with [camera] alone".into(),
            });
        }
        out.push(NamedCamera {
            name: name.clone(),
            config,
        });
    }
    Ok(out)
}

/// Camera `name` of `sections` (`""`: the single camera of `[camera]`).
///
/// # Errors
/// [`cameras`]' errors, or a name that is none of the configuration's cameras.
pub fn camera(sections: &Sections, name: &str) -> Result<NamedCamera, SchemaError> {
    let (index, mut all) = camera_among(sections, name)?;
    Ok(all.swap_remove(index))
}

/// Every camera of `sections` ([`cameras`]) and the index of camera `name` among them
/// (`""`: the single camera of `[camera]`).
///
/// # Errors
/// As [`camera`].
pub fn camera_among(
    sections: &Sections,
    name: &str,
) -> Result<(usize, Vec<NamedCamera>), SchemaError> {
    let all = cameras(sections)?;
    let names: Vec<String> = all.iter().map(|c| format!("\"{}\"", c.name)).collect();
    all.iter()
        .position(|c| c.name == name)
        .map(|index| (index, all))
        .ok_or_else(|| SchemaError {
            key: if name.is_empty() {
                "camera".into()
            } else {
                format!("cameras.{name}")
            },
            reason: if name.is_empty() {
                format!(
                    "this file has [cameras.*] ({}): name the camera with --camera",
                    names.join(", ")
                )
            } else if names == ["\"\""] {
                format!("no camera \"{name}\": this file has only [camera] (no --camera)")
            } else {
                format!("no camera \"{name}\": the cameras are {}", names.join(", "))
            },
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sections(text: &str) -> Sections {
        let doc: Table = text.parse().expect("toml");
        doc.into_iter()
            .map(|(k, v)| (k, v.as_table().expect("table").clone()))
            .collect()
    }

    #[test]
    fn one_camera_without_cameras_tables() {
        let all = cameras(&sections("[camera]\nrate_hz = 15.0\n")).expect("valid");
        assert_eq!(all.len(), 1);
        assert_eq!(all[0].name, "");
        assert_eq!(all[0].config.rate_hz, 15.0);
        assert_eq!(all[0].services().depth, "camera/depth");
        let all = cameras(&Sections::new()).expect("defaults");
        assert_eq!(all[0].config, CameraConfig::default());
    }

    #[test]
    fn named_cameras_lie_over_the_shared_table() {
        let s = sections(
            "[camera]\nrate_hz = 15.0\n[camera.noise]\nsigma_at_1m_m = 0.002\n\
             [cameras.front]\n[cameras.back]\nposition = [0.5, 3.0, 0.8]\n\
             [cameras.back.noise]\nseed = 7\n",
        );
        let all = cameras(&s).expect("valid");
        let names: Vec<&str> = all.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["back", "front"]);
        let back = &all[0].config;
        assert_eq!(back.rate_hz, 15.0);
        assert_eq!(back.position, [0.5, 3.0, 0.8]);
        assert_eq!(back.noise.seed, 7);
        assert_eq!(back.noise.sigma_at_1m_m, 0.002);
        assert_eq!(all[1].config.position, CameraConfig::default().position);
        assert_eq!(all[0].services().obstacles, "scene/back/obstacles");
        assert_eq!(camera(&s, "front").expect("named").name, "front");
    }

    #[test]
    fn errors_name_the_cameras_key() {
        let e = cameras(&sections("[cameras.back]\nfx = -1.0\n")).unwrap_err();
        assert_eq!(e.key, "cameras.back.fx", "{e}");
        assert!(e.reason.contains("-1"), "{e}");
        let e = cameras(&sections("[cameras.back]\nfz = 1.0\n")).unwrap_err();
        assert_eq!(e.key, "cameras.back.fz", "{e}");
        let e = cameras(&sections("[cameras.Back]\n")).unwrap_err();
        assert_eq!(e.key, "cameras.Back", "{e}");
        let e = cameras(&sections("[cameras]\nback = 1\n")).unwrap_err();
        assert_eq!(e.key, "cameras.back", "{e}");
        let e = cameras(&sections(
            "[cameras.a]\n[cameras.b]\n[cameras.c]\n[cameras.d]\n[cameras.e]\n",
        ))
        .unwrap_err();
        assert!(e.reason.contains("allowed 1 to 4"), "{e}");
        let e = cameras(&sections(
            "[camera]\nsource = \"mcap\"\n[camera.mcap]\nfile = \"x.mcap\"\n[cameras.a]\n[cameras.b]\n",
        ))
        .unwrap_err();
        assert_eq!(e.key, "cameras.a.source", "{e}");
        let two = sections("[cameras.a]\n[cameras.b]\n");
        let e = camera(&two, "c").unwrap_err();
        assert!(e.reason.contains("the cameras are \"a\", \"b\""), "{e}");
        let e = camera(&two, "").unwrap_err();
        assert!(e.reason.contains("--camera"), "{e}");
        let e = camera(&Sections::new(), "a").unwrap_err();
        assert!(e.reason.contains("only [camera]"), "{e}");
    }
}
