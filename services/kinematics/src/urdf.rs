//! Building a [`Model`] from a URDF description (via `urdf-rs`).
//!
//! The chain runs from the URDF's root link to a tip link: the one named by the caller, else
//! `tool0` when it exists, else the only leaf. Fixed joints are folded into the next movable
//! joint's origin (or into the flange after the last one); revolute and continuous joints
//! become [`Joint`]s. Any other joint type on the chain is an error.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Rotation3, Translation3, Unit, Vector3};

use crate::model::{Joint, JointLimits, Model, ModelBuildError};
use crate::Frame;

impl Model {
    /// Reads a URDF file; see [`Model::from_urdf_str`].
    pub fn from_urdf_file(path: &Path, tip: Option<&str>) -> Result<Self, ModelBuildError> {
        let text = std::fs::read_to_string(path).map_err(|source| ModelBuildError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_urdf_str(&text, &path.display().to_string(), tip)
    }

    /// Parses URDF text. `origin` names the text's source in error messages.
    pub fn from_urdf_str(
        text: &str,
        origin: &str,
        tip: Option<&str>,
    ) -> Result<Self, ModelBuildError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| ModelBuildError::UrdfParse {
            path: origin.to_string(),
            reason: e.to_string(),
        })?;
        let chain_err = |reason: String| ModelBuildError::UrdfChain {
            path: origin.to_string(),
            reason,
        };
        if robot.joints.is_empty() {
            return Err(chain_err("the URDF has no joints".into()));
        }
        let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
        for j in &robot.joints {
            if parent_joint.insert(j.child.link.as_str(), j).is_some() {
                return Err(chain_err(format!(
                    "link '{}' is the child of more than one joint",
                    j.child.link
                )));
            }
        }
        let has_children: std::collections::HashSet<&str> = robot
            .joints
            .iter()
            .map(|j| j.parent.link.as_str())
            .collect();
        let tip_link: String = match tip {
            Some(t) => {
                if !parent_joint.contains_key(t) {
                    return Err(chain_err(format!(
                        "tip link '{t}' is not the child of any joint"
                    )));
                }
                t.to_string()
            }
            None if parent_joint.contains_key("tool0") => "tool0".to_string(),
            None => {
                let leaves: Vec<&str> = parent_joint
                    .keys()
                    .copied()
                    .filter(|l| !has_children.contains(l))
                    .collect();
                match leaves.as_slice() {
                    [one] => (*one).to_string(),
                    // Every link is the child of a joint: no root, no leaf.
                    [] => return Err(chain_err("the joints form a cycle (no root link)".into())),
                    _ => {
                        let mut leaves = leaves;
                        leaves.sort_unstable();
                        return Err(chain_err(format!(
                            "the tree has {} leaf links ({}); name the tip link",
                            leaves.len(),
                            leaves.join(", ")
                        )));
                    }
                }
            }
        };
        // Walk tip → root.
        let mut chain: Vec<&urdf_rs::Joint> = Vec::new();
        let mut link = tip_link.as_str();
        while let Some(j) = parent_joint.get(link) {
            if chain.len() > robot.joints.len() {
                return Err(chain_err("the joints form a cycle".into()));
            }
            chain.push(j);
            link = j.parent.link.as_str();
        }
        chain.reverse();

        let mut joints = Vec::new();
        let mut pending = Frame::identity();
        for j in chain {
            let joint_origin = pose_to_frame(&j.origin, &j.name, origin)?;
            match j.joint_type {
                urdf_rs::JointType::Fixed => pending *= joint_origin,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    let axis = Vector3::from(j.axis.xyz.0);
                    let axis =
                        Unit::try_new(axis, 1e-12).ok_or_else(|| ModelBuildError::ZeroAxis {
                            joint: j.name.clone(),
                        })?;
                    let continuous = j.joint_type == urdf_rs::JointType::Continuous;
                    let limits = JointLimits {
                        lower_rad: if continuous {
                            f64::NEG_INFINITY
                        } else {
                            j.limit.lower
                        },
                        upper_rad: if continuous {
                            f64::INFINITY
                        } else {
                            j.limit.upper
                        },
                        velocity_rad_s: j.limit.velocity,
                        effort_nm: j.limit.effort,
                    };
                    joints.push(Joint {
                        name: j.name.clone(),
                        origin: pending * joint_origin,
                        axis,
                        limits,
                    });
                    pending = Frame::identity();
                }
                ref other => {
                    return Err(ModelBuildError::UnsupportedJoint {
                        path: origin.to_string(),
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    })
                }
            }
        }
        let name = if robot.name.is_empty() {
            "urdf".to_string()
        } else {
            robot.name.clone()
        };
        if joints.is_empty() {
            return Err(ModelBuildError::JointCount {
                got: 0,
                max: crate::MAX_JOINTS,
            });
        }
        Model::new(name, Frame::identity(), joints, pending)
    }
}

fn pose_to_frame(p: &urdf_rs::Pose, joint: &str, origin: &str) -> Result<Frame, ModelBuildError> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    for v in [x, y, z, r, pi, ya] {
        if !v.is_finite() {
            return Err(ModelBuildError::NonFinite {
                what: format!("{origin}: joint '{joint}' origin"),
                value: v,
            });
        }
    }
    // URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll), exactly nalgebra's `from_euler_angles`.
    Ok(Frame::from_parts(
        Translation3::new(x, y, z),
        Rotation3::from_euler_angles(r, pi, ya),
    ))
}
