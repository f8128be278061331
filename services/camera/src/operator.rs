//! The operator: a green sphere (the thesis's simulated obstacle, §8, found by its HSV
//! colour filter) or a person (capsule body + sphere head standing on the floor) moving
//! along a piecewise-linear path in scenario time.

use dapf_scene::{Capsule, SceneObject, Shape, Sphere};
use serde::{Deserialize, Serialize};

use crate::config::{FLOOR_Z, LABEL_OPERATOR, PLACE_AREA};

/// What the operator looks like.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum OperatorShape {
    /// A ball centred on the path position (`shape = { sphere = { radius_m = 0.1 } }`).
    Sphere {
        /// Radius, m.
        radius_m: f64,
    },
    /// A standing person on the floor below the path position (the path's z is ignored).
    Person {
        /// Height from the floor to the top of the head, m.
        height_m: f64,
        /// Body (capsule) radius, m.
        radius_m: f64,
        /// Head (sphere) radius, m.
        head_radius_m: f64,
        /// Height of the floor the person stands on, m.
        floor_z_m: f64,
    },
}

/// One path point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Time after `start_s`, s.
    pub t_s: f64,
    /// Position in the base frame, m.
    pub position: [f64; 3],
}

/// `[camera.operator]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorConfig {
    /// Default: a person 1.75 m tall, body radius 0.2 m, head radius 0.11 m, on the floor at
    /// z = −0.75.
    pub shape: OperatorShape,
    /// Colour, BGR. Default pure green `[0, 255, 0]`: saturated, as the thesis's HSV filter
    /// expects.
    pub color_bgr: [u8; 3],
    /// Waypoints, in increasing `t_s` (the first at `t_s` = 0 or later); linear in between.
    /// Empty: no operator. Default: starts out of view at x = −2.5, walks in at 0.8 m/s to
    /// 0.65 m beside the place area, stands there 4 s and walks back out.
    pub path: Vec<Waypoint>,
    /// Scenario time of the path's t_s = 0, s. Before it the operator waits at the first
    /// waypoint. Default 3.
    pub start_s: f64,
    /// After the last waypoint, start the path again (its period is the last `t_s`, which
    /// must then be > 0); otherwise stay at the last waypoint. Default false.
    pub repeat: bool,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        let (x_out, x_in, y) = (-2.5, PLACE_AREA[0] - 0.65, PLACE_AREA[1]);
        let walk_s = (x_in - x_out) / 0.8;
        let point = |t_s: f64, x: f64| Waypoint {
            t_s,
            position: [x, y, 0.0],
        };
        Self {
            shape: OperatorShape::Person {
                height_m: 1.75,
                radius_m: 0.2,
                head_radius_m: 0.11,
                floor_z_m: FLOOR_Z,
            },
            color_bgr: [0, 255, 0],
            path: vec![
                point(0.0, x_out),
                point(walk_s, x_in),
                point(walk_s + 4.0, x_in),
                point(2.0 * walk_s + 4.0, x_out),
            ],
            start_s: 3.0,
            repeat: false,
        }
    }
}

/// Why an [`OperatorConfig`] is invalid. `Display` names the key relative to
/// `[camera.operator]`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OperatorConfigError {
    /// A size is not finite and > 0.
    #[error("{key} = {value} must be finite and > 0")]
    NotPositive {
        /// E.g. `shape.person.radius_m`.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// A time or coordinate is NaN or infinite, or a time is negative.
    #[error("{key} = {value} must be finite (and >= 0 for times)")]
    Invalid {
        /// E.g. `path[2].t_s`.
        key: String,
        /// Its value.
        value: f64,
    },
    /// Waypoint times do not increase.
    #[error("path[{index}].t_s = {t_s} must be greater than path[{}].t_s = {previous}", index - 1)]
    PathOrder {
        /// Index of the offending waypoint.
        index: usize,
        /// Its time, s.
        t_s: f64,
        /// The previous waypoint's time, s.
        previous: f64,
    },
    /// The person is too short for their body and head radii.
    #[error(
        "shape.person.height_m = {height_m} must be at least 2·radius_m + 2·head_radius_m = {min}"
    )]
    PersonHeight {
        /// Height, m.
        height_m: f64,
        /// Smallest height that fits the radii, m.
        min: f64,
    },
    /// `repeat` with a path that takes no time.
    #[error("repeat = true needs a last path[..].t_s > 0 (got {0})")]
    RepeatPeriod(f64),
}

impl OperatorConfig {
    /// Checks sizes (> 0), times (finite, ≥ 0, strictly increasing), coordinates (finite)
    /// and that a person is tall enough for the radii.
    ///
    /// # Errors
    /// [`OperatorConfigError`] naming the first bad key.
    pub fn validate(&self) -> Result<(), OperatorConfigError> {
        let positive = |key: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(OperatorConfigError::NotPositive { key, value })
            }
        };
        match self.shape {
            OperatorShape::Sphere { radius_m } => positive("shape.sphere.radius_m", radius_m)?,
            OperatorShape::Person {
                height_m,
                radius_m,
                head_radius_m,
                floor_z_m,
            } => {
                positive("shape.person.height_m", height_m)?;
                positive("shape.person.radius_m", radius_m)?;
                positive("shape.person.head_radius_m", head_radius_m)?;
                if !floor_z_m.is_finite() {
                    return Err(OperatorConfigError::Invalid {
                        key: "shape.person.floor_z_m".into(),
                        value: floor_z_m,
                    });
                }
                let min = 2.0 * radius_m + 2.0 * head_radius_m;
                if height_m < min {
                    return Err(OperatorConfigError::PersonHeight { height_m, min });
                }
            }
        }
        if !(self.start_s.is_finite() && self.start_s >= 0.0) {
            return Err(OperatorConfigError::Invalid {
                key: "start_s".into(),
                value: self.start_s,
            });
        }
        for (i, w) in self.path.iter().enumerate() {
            if !(w.t_s.is_finite() && w.t_s >= 0.0) {
                return Err(OperatorConfigError::Invalid {
                    key: format!("path[{i}].t_s"),
                    value: w.t_s,
                });
            }
            if let Some((k, &value)) = w.position.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(OperatorConfigError::Invalid {
                    key: format!("path[{i}].position[{k}]"),
                    value,
                });
            }
            if i > 0 && w.t_s <= self.path[i - 1].t_s {
                return Err(OperatorConfigError::PathOrder {
                    index: i,
                    t_s: w.t_s,
                    previous: self.path[i - 1].t_s,
                });
            }
        }
        if let (true, Some(last)) = (self.repeat, self.path.last()) {
            if last.t_s <= 0.0 {
                return Err(OperatorConfigError::RepeatPeriod(last.t_s));
            }
        }
        Ok(())
    }
}

/// The operator of a validated [`OperatorConfig`]: its shapes at any scenario time, from a
/// fixed buffer (no allocation after [`Operator::new`]).
#[derive(Clone, Debug)]
pub struct Operator {
    config: OperatorConfig,
    objects: [SceneObject; 2],
}

impl Operator {
    /// The operator of `config`.
    ///
    /// # Errors
    /// [`OperatorConfigError`] when `config` is invalid.
    pub fn new(config: &OperatorConfig) -> Result<Self, OperatorConfigError> {
        config.validate()?;
        let placeholder = SceneObject::new(
            Shape::Sphere(Sphere {
                center: [0.0; 3],
                radius: 1.0,
            }),
            config.color_bgr,
            LABEL_OPERATOR,
        );
        Ok(Self {
            config: config.clone(),
            objects: [placeholder; 2],
        })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &OperatorConfig {
        &self.config
    }

    /// The path position at scenario time `t_s` (linear between waypoints; the first
    /// waypoint before `start_s`, the last after the end unless `repeat`); `None` without a
    /// path.
    #[must_use]
    pub fn position_at(&self, t_s: f64) -> Option<[f64; 3]> {
        let path = &self.config.path;
        let (first, last) = (path.first()?, path.last()?);
        let mut tau = t_s - self.config.start_s;
        if self.config.repeat && tau > last.t_s {
            tau = tau.rem_euclid(last.t_s);
        }
        if tau <= first.t_s {
            return Some(first.position);
        }
        if tau >= last.t_s {
            return Some(last.position);
        }
        let k = path.partition_point(|w| w.t_s <= tau);
        let (a, b) = (&path[k - 1], &path[k]);
        let s = (tau - a.t_s) / (b.t_s - a.t_s);
        Some(std::array::from_fn(|i| {
            a.position[i] + (b.position[i] - a.position[i]) * s
        }))
    }

    /// The operator's shapes at scenario time `t_s` (empty without a path): the sphere, or
    /// the person's body capsule (resting on the floor, up to the neck at
    /// height − 2·head radius) and head sphere. Label [`LABEL_OPERATOR`]. Does not allocate.
    pub fn shapes_at(&mut self, t_s: f64) -> &[SceneObject] {
        let Some(p) = self.position_at(t_s) else {
            return &[];
        };
        match self.config.shape {
            OperatorShape::Sphere { radius_m } => {
                self.objects[0].shape = Shape::Sphere(Sphere {
                    center: p,
                    radius: radius_m,
                });
                &self.objects[..1]
            }
            OperatorShape::Person {
                height_m,
                radius_m,
                head_radius_m,
                floor_z_m,
            } => {
                let neck = floor_z_m + height_m - 2.0 * head_radius_m;
                self.objects[0].shape = Shape::Capsule(Capsule {
                    a: [p[0], p[1], floor_z_m + radius_m],
                    b: [p[0], p[1], neck - radius_m],
                    radius: radius_m,
                });
                self.objects[1].shape = Shape::Sphere(Sphere {
                    center: [p[0], p[1], neck + head_radius_m],
                    radius: head_radius_m,
                });
                &self.objects
            }
        }
    }
}
