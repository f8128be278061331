//! The robot arm as capsules at a joint state: the one body geometry the simulated camera
//! draws and the segmentation stage filters out, so that both agree to the bit.
//!
//! The capsules follow the kinematic chain, in this order:
//!
//! 1. the **base column**, from the base frame origin to the first joint's axis point
//!    (a ball at the origin for DH models, whose first axis point *is* the origin; the
//!    column under the shoulder for URDF models, whose first joint sits above it);
//! 2. one capsule per **link** `i`, from joint `i`'s axis point to joint `i + 1`'s (the last
//!    link ends at the TCP): exactly the segments the APF control points lie on
//!    ([`dapf_kinematics::ControlPoint`], thesis §5.2.2 places them on the links);
//! 3. the **tool/flange** capsule, from the flange `tool_length_m` along the flange's z axis.
//!
//! The thesis models the arm only through its control points; the capsule radii are ours
//! (UR10e outer diameters, rounded up).

use dapf_kinematics::{forward_kinematics_unchecked, Model, Workspace};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::shape::{Capsule, SceneObject, Shape};

/// The label of every robot capsule in rendered label images.
pub const LABEL_ROBOT: u8 = 3;

/// Joints of the arms [`RobotBody`] supports (`update` takes `[f64; 6]`).
const DOF: usize = 6;

/// Capsules of a body: base column, one per link, tool.
const N_CAPSULES: usize = DOF + 2;

/// How thick the arm is drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotBodyConfig {
    /// Radius of each link capsule, m, one per joint (link `i` runs from joint `i` to joint
    /// `i + 1`, the last to the TCP). Default (UR10e) `[0.09, 0.075, 0.065, 0.06, 0.06, 0.05]`.
    pub radii_m: Vec<f64>,
    /// Radius of the base column, m. Default 0.095 (the UR10e base is 190 mm across).
    pub base_radius_m: f64,
    /// Radius of the tool/flange capsule, m. Default 0.045.
    pub tool_radius_m: f64,
    /// Length of the tool/flange capsule beyond the flange along its z axis, m (≥ 0; 0 gives
    /// a ball on the flange). Default 0.04.
    pub tool_length_m: f64,
    /// Colour of the arm, BGR. Default UR light grey `[200, 200, 190]`.
    pub color_bgr: [u8; 3],
}

impl Default for RobotBodyConfig {
    fn default() -> Self {
        Self {
            radii_m: vec![0.09, 0.075, 0.065, 0.06, 0.06, 0.05],
            base_radius_m: 0.095,
            tool_radius_m: 0.045,
            tool_length_m: 0.04,
            color_bgr: [200, 200, 190],
        }
    }
}

/// Why a [`RobotBodyConfig`] or a [`RobotBody`] is invalid. `Display` names the key relative
/// to the section (`radii_m[2]`); callers prefix their section.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RobotBodyError {
    /// `radii_m` does not have one entry per joint.
    #[error("radii_m has {got} entries; the model has {expected} links")]
    RadiiCount {
        /// The model's joint count.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// A radius is not finite and > 0.
    #[error("{key} = {value} must be finite and > 0")]
    Radius {
        /// `radii_m[i]`, `base_radius_m` or `tool_radius_m`.
        key: String,
        /// The value.
        value: f64,
    },
    /// `tool_length_m` is negative or not finite.
    #[error("tool_length_m = {0} must be finite and >= 0")]
    ToolLength(f64),
    /// The model does not have six joints.
    #[error("the robot model has {0} joints; RobotBody supports 6")]
    JointCount(usize),
}

impl RobotBodyConfig {
    /// Checks that every radius is finite and > 0 and the tool length finite and ≥ 0 (the
    /// count of `radii_m` is checked against the model by [`RobotBody::new`]).
    ///
    /// # Errors
    /// [`RobotBodyError`] naming the first bad key.
    pub fn validate(&self) -> Result<(), RobotBodyError> {
        let radii = self
            .radii_m
            .iter()
            .enumerate()
            .map(|(i, &r)| (format!("radii_m[{i}]"), r))
            .chain([
                ("base_radius_m".to_owned(), self.base_radius_m),
                ("tool_radius_m".to_owned(), self.tool_radius_m),
            ]);
        for (key, value) in radii {
            if !(value.is_finite() && value > 0.0) {
                return Err(RobotBodyError::Radius { key, value });
            }
        }
        if !(self.tool_length_m.is_finite() && self.tool_length_m >= 0.0) {
            return Err(RobotBodyError::ToolLength(self.tool_length_m));
        }
        Ok(())
    }
}

/// The arm as [`SceneObject`] capsules (label [`LABEL_ROBOT`]), recomputed per joint state
/// without allocating: it owns its kinematics [`Workspace`] and its object buffer.
#[derive(Clone, Debug)]
pub struct RobotBody {
    model: Model,
    ws: Workspace,
    /// Base column, links, tool.
    radii: [f64; N_CAPSULES],
    tool_length_m: f64,
    objects: [SceneObject; N_CAPSULES],
}

impl RobotBody {
    /// A body for `model` (six joints) drawn as `cfg` says; its capsules start at q = 0.
    ///
    /// # Errors
    /// [`RobotBodyError`] when `cfg` is invalid or does not fit the model.
    pub fn new(model: &Model, cfg: &RobotBodyConfig) -> Result<Self, RobotBodyError> {
        if model.dof() != DOF {
            return Err(RobotBodyError::JointCount(model.dof()));
        }
        cfg.validate()?;
        if cfg.radii_m.len() != DOF {
            return Err(RobotBodyError::RadiiCount {
                expected: DOF,
                got: cfg.radii_m.len(),
            });
        }
        let mut radii = [0.0; N_CAPSULES];
        radii[0] = cfg.base_radius_m;
        radii[1..=DOF].copy_from_slice(&cfg.radii_m);
        radii[DOF + 1] = cfg.tool_radius_m;
        let placeholder = Shape::Capsule(Capsule {
            a: [0.0; 3],
            b: [0.0; 3],
            radius: 1.0,
        });
        let mut body = Self {
            model: model.clone(),
            ws: Workspace::new(model),
            radii,
            tool_length_m: cfg.tool_length_m,
            objects: [SceneObject::new(placeholder, cfg.color_bgr, LABEL_ROBOT); N_CAPSULES],
        };
        body.update(&[0.0; DOF]);
        Ok(body)
    }

    /// This body with every radius grown by `margin_m` (≥ 0), e.g. the dilated robot mask of
    /// the segmentation's robot filter. Its capsules start at q = 0.
    #[must_use]
    pub fn inflated(&self, margin_m: f64) -> Self {
        debug_assert!(margin_m.is_finite() && margin_m >= 0.0);
        let mut body = self.clone();
        for r in &mut body.radii {
            *r += margin_m;
        }
        body.update(&[0.0; DOF]);
        body
    }

    /// The capsules at joint state `q` (rad; must be finite, as every joint state that has
    /// passed the readers' validation is). Does not allocate.
    pub fn update(&mut self, q: &[f64; 6]) -> &[SceneObject] {
        self.update_inflated(q, 0.0)
    }

    /// As [`RobotBody::update`], with every radius grown by `margin_m` for this call only.
    /// Does not allocate.
    pub fn update_inflated(&mut self, q: &[f64; 6], margin_m: f64) -> &[SceneObject] {
        debug_assert!(q.iter().all(|v| v.is_finite()));
        forward_kinematics_unchecked(&self.model, &mut self.ws, q);
        let ws = &self.ws;
        let point = |i: usize| -> Vector3<f64> {
            if i < DOF {
                ws.axis_point(i)
            } else {
                ws.tcp().translation.vector
            }
        };
        let flange = ws.link_frame(DOF - 1) * self.model.flange();
        let flange_origin = flange.translation.vector;
        let tool_end = flange_origin + flange.rotation * Vector3::z() * self.tool_length_m;
        for (k, object) in self.objects.iter_mut().enumerate() {
            let (a, b) = match k {
                0 => (Vector3::zeros(), point(0)),
                k if k <= DOF => (point(k - 1), point(k)),
                _ => (flange_origin, tool_end),
            };
            object.shape = Shape::Capsule(Capsule {
                a: a.into(),
                b: b.into(),
                radius: self.radii[k] + margin_m,
            });
        }
        &self.objects
    }

    /// The capsules of the last update (base column, links 0–5, tool).
    #[must_use]
    pub fn objects(&self) -> &[SceneObject] {
        &self.objects
    }

    /// The kinematics workspace of the last update (TCP, link frames).
    #[must_use]
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }
}
