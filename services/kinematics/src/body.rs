//! The robot's body: capsules (spheres are zero-length capsules) on the physical links.
//!
//! A [`BodyModel`] is built once and never changes; each capsule is attached to the base
//! frame or to link frame `i` ([`Workspace::link_frame`], the frame after joint `i`'s
//! rotation) with its end points in that frame. [`BodyModel::world_capsules`] writes the
//! capsules in the base frame into a caller-owned buffer (no allocation), and
//! [`BodyModel::control_points`] lays the APF control points out on the link capsules' axes.
//!
//! Sources (see `docs/body.md`):
//! * **UR e-Series** ([`BodyModel::builtin`]): the link offsets of Universal Robots' ROS 2
//!   description, `Universal_Robots_ROS2_Description` 2.4.5 (commit
//!   `2221ec0f720fb1af99339eb891639b499b62f1da`), `config/<model>/physical_parameters.yaml`
//!   (`offsets.shoulder_offset`, `offsets.elbow_offset`), applied as `urdf/ur_macro.xacro`
//!   places the visual and collision meshes: the upper arm at `z = shoulder_offset` of
//!   `upper_arm_link` (z = the shoulder-lift axis), the forearm at `z = elbow_offset` of
//!   `forearm_link` (z = the elbow axis; the side `wrist_1_joint`'s d4 offset goes to).
//!   Radii: the same files' `shoulder_radius`, `upper_arm_radius`, `elbow_radius`,
//!   `forearm_radius`, `wrist_radius` ("manually measured") and `links.base.radius` for the
//!   UR3e and UR5e; the UR10e and UR16e files mark their arm radii "FROM UR5 DON'T USE", so
//!   theirs are dapf's estimates (see [`BodyModel::builtin`]).
//! * **A URDF's `<collision>` shapes** ([`BodyModel::from_urdf_str`]).
//! * **The SUPSI arm**: the collision cylinders of `config/robots/supsi.urdf`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Point3, Rotation3, Translation3, Vector3};

use crate::fk::ControlPoint;
use crate::robots::SUPSI_URDF;
use crate::{Frame, Model, Workspace, BUILTIN_ROBOTS};

/// Two control points closer than this, m, are one.
const DUPLICATE_POINT_M: f64 = 1e-3;

/// Most capsules a [`BodyModel`] may have (fixed-size buffers hold them all).
pub const MAX_CAPSULES: usize = 24;

/// Name of the tool capsule [`BodyOverrides::tool`] adds.
pub const TOOL_CAPSULE: &str = "tool";

/// The frame a capsule moves with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyFrame {
    /// The robot base frame (does not move).
    Base,
    /// Link frame `i` (0-based): moves with joints `0..=i`.
    Link(usize),
}

/// One capsule of a body: the points within `radius_m` of the segment `a`–`b`, both
/// expressed in `frame`. `a == b` is a sphere.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyCapsule {
    /// Name (`upper_arm`, or the URDF collision's name / link name).
    pub name: String,
    /// The frame the end points are expressed in.
    pub frame: BodyFrame,
    /// First end point (the link's proximal end for link capsules), m.
    pub a: Vector3<f64>,
    /// Second end point, m.
    pub b: Vector3<f64>,
    /// Radius, m (> 0).
    pub radius_m: f64,
}

/// The point of segment `a`–`b` nearest to `p` (`a` when the segment is a point): a
/// capsule's core point nearest to `p`.
#[must_use]
pub fn closest_on_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 < 1e-18 {
        return *a;
    }
    a + ab * ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
}

/// A capsule in the base frame ([`BodyModel::world_capsules`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WorldCapsule {
    /// First end point, base frame, m.
    pub a: Vector3<f64>,
    /// Second end point, base frame, m.
    pub b: Vector3<f64>,
    /// Radius, m.
    pub radius_m: f64,
}

/// The axis control points of one link are laid on (in link frame `i`).
#[derive(Clone, Copy, Debug, PartialEq)]
struct LinkAxis {
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius_m: f64,
}

/// Overrides of a body's geometry (the `[robot.body]` configuration section).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BodyOverrides {
    /// New radius per capsule name, m.
    pub radii_m: Vec<(String, f64)>,
    /// An extra tool capsule on the flange.
    pub tool: Option<ToolCapsule>,
}

/// A tool capsule: from the flange `length_m` towards the TCP (the model's tool offset,
/// [`Model::tool`]), or along the flange's z axis when the TCP is on the flange; 0 gives a
/// ball on the flange.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolCapsule {
    /// Length beyond the flange, m (≥ 0).
    pub length_m: f64,
    /// Radius, m (> 0).
    pub radius_m: f64,
}

/// Why a [`BodyModel`] could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BodyBuildError {
    /// The URDF file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// File path.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The URDF text could not be parsed.
    #[error("{path}: not a valid URDF: {reason}")]
    UrdfParse {
        /// Where the text came from.
        path: String,
        /// Parser message.
        reason: String,
    },
    /// A collision shape is a mesh.
    #[error(
        "{path}: link '{link}': collision mesh '{filename}' is not supported (meshes are not \
         loaded); give the link cylinder, capsule, sphere or box collision shapes"
    )]
    Mesh {
        /// Where the URDF came from.
        path: String,
        /// The link.
        link: String,
        /// The mesh's file name.
        filename: String,
    },
    /// The URDF has no collision shape at all.
    #[error(
        "{path}: no link has a <collision> shape; the robot's body needs cylinder, capsule, \
         sphere or box collision shapes"
    )]
    NoCollision {
        /// Where the URDF came from.
        path: String,
    },
    /// A link with collision shapes does not move with the model's chain.
    #[error("{path}: link '{link}' with collision shapes {reason}")]
    OffChain {
        /// Where the URDF came from.
        path: String,
        /// The link.
        link: String,
        /// Why it is not on the chain.
        reason: String,
    },
    /// A capsule's number is NaN, infinite or out of range.
    #[error("capsule '{capsule}': {what} = {value} {expected}")]
    BadNumber {
        /// Capsule name.
        capsule: String,
        /// Which number (`radius_m`, `a[1]`, `length`, …).
        what: String,
        /// The value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// A capsule is attached to a link the model does not have.
    #[error("capsule '{capsule}' is on link {link}; the model has links 0 to {last}")]
    NoSuchLink {
        /// Capsule name.
        capsule: String,
        /// Requested link.
        link: usize,
        /// Last valid link.
        last: usize,
    },
    /// More capsules than [`MAX_CAPSULES`].
    #[error("the body has {got} capsules; at most {max} are supported")]
    TooMany {
        /// Capsules given.
        got: usize,
        /// The limit.
        max: usize,
    },
    /// An override names a capsule the body does not have.
    #[error("radii_m: the body has no capsule '{name}'; its capsules: {known}")]
    UnknownCapsule {
        /// The name given.
        name: String,
        /// Comma-separated list of the body's capsule names.
        known: String,
    },
    /// A URDF collision shape is invalid (a [`BodyBuildError::BadNumber`] or
    /// [`BodyBuildError::TooMany`] of that URDF).
    #[error("{path}: {source}")]
    InUrdf {
        /// Where the URDF came from.
        path: String,
        /// What is wrong.
        source: Box<BodyBuildError>,
    },
    /// No built-in body has this name.
    #[error("no built-in body for robot '{name}'; built in: {known}")]
    UnknownRobot {
        /// Requested name.
        name: String,
        /// Comma-separated list of built-in names.
        known: String,
    },
}

/// An immutable robot body. `Send + Sync`; build it once, share it freely.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyModel {
    capsules: Vec<BodyCapsule>,
    /// Per link, the axis its control points lie on.
    axes: Vec<LinkAxis>,
    /// The TCP in the last link frame (`Model::last_link_to_tcp` when built).
    tcp_local: Vector3<f64>,
    /// Radius of the TCP control point: the tool capsule's, else 0.
    tcp_radius_m: f64,
}

/// The published geometry of one UR e-Series arm (see the module docs).
struct UrBody {
    shoulder_offset_m: f64,
    elbow_offset_m: f64,
    base_radius_m: f64,
    shoulder_radius_m: f64,
    upper_arm_radius_m: f64,
    elbow_radius_m: f64,
    forearm_radius_m: f64,
    wrist_radius_m: f64,
    wrist_3_radius_m: f64,
}

/// UR3e and UR5e radii as published in their `physical_parameters.yaml`
/// (`shoulder_radius` 0.060, `upper_arm_radius` 0.054, `elbow_radius` 0.060,
/// `forearm_radius` 0.040, `wrist_radius` 0.045: "manually measured").
const UR_SMALL_RADII: [f64; 6] = [0.060, 0.054, 0.060, 0.040, 0.045, 0.045];

/// UR10e and UR16e radii: UR publishes none (their files carry the UR5's, marked "DON'T
/// USE"). dapf's estimates, kept from its earlier body (the UR10e's outer diameters
/// rounded up, joint-housing sized along the tubes, so conservative): shoulder 0.09,
/// upper arm 0.075, elbow 0.075, forearm 0.065, wrists 1–2 0.06, wrist 3 0.05 m.
const UR_LARGE_RADII: [f64; 6] = [0.09, 0.075, 0.075, 0.065, 0.06, 0.05];

fn ur_body(name: &str) -> Option<UrBody> {
    // (shoulder_offset, elbow_offset, links.base.radius) of each physical_parameters.yaml.
    let (so, eo, base, r) = match name {
        "ur3e" => (0.120, 0.027, 0.075, UR_SMALL_RADII),
        "ur5e" => (0.138, 0.007, 0.06, UR_SMALL_RADII),
        "ur10e" => (0.1762, 0.0393, 0.075, UR_LARGE_RADII),
        "ur16e" => (0.176, 0.040, 0.075, UR_LARGE_RADII),
        _ => return None,
    };
    Some(UrBody {
        shoulder_offset_m: so,
        elbow_offset_m: eo,
        base_radius_m: base,
        shoulder_radius_m: r[0],
        upper_arm_radius_m: r[1],
        elbow_radius_m: r[2],
        forearm_radius_m: r[3],
        wrist_radius_m: r[4],
        wrist_3_radius_m: r[5],
    })
}

impl BodyModel {
    /// A body from its capsules for `model`. Link `i`'s control-point axis is its longest
    /// capsule (the first of equal ones; the tool capsule never), from `a` to `b`; a link
    /// without capsules takes the segment from its frame's origin to the next joint's
    /// origin (the TCP for the last link) with radius 0.
    ///
    /// # Errors
    /// [`BodyBuildError`] for a non-finite number, a radius ≤ 0, an unknown link or too many
    /// capsules.
    pub fn new(model: &Model, capsules: Vec<BodyCapsule>) -> Result<Self, BodyBuildError> {
        if capsules.len() > MAX_CAPSULES {
            return Err(BodyBuildError::TooMany {
                got: capsules.len(),
                max: MAX_CAPSULES,
            });
        }
        let dof = model.dof();
        for c in &capsules {
            let bad = |what: String, value: f64, expected| BodyBuildError::BadNumber {
                capsule: c.name.clone(),
                what,
                value,
                expected,
            };
            if !(c.radius_m.is_finite() && c.radius_m > 0.0) {
                return Err(bad("radius_m".into(), c.radius_m, "must be finite and > 0"));
            }
            for (end, p) in [("a", &c.a), ("b", &c.b)] {
                if let Some((k, &v)) = p.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                    return Err(bad(format!("{end}[{k}]"), v, "must be finite"));
                }
            }
            if let BodyFrame::Link(link) = c.frame {
                if link >= dof {
                    return Err(BodyBuildError::NoSuchLink {
                        capsule: c.name.clone(),
                        link,
                        last: dof - 1,
                    });
                }
            }
        }
        let tcp_local = model.last_link_to_tcp().translation.vector;
        let axes = (0..dof)
            .map(|i| {
                capsules
                    .iter()
                    .filter(|c| c.frame == BodyFrame::Link(i) && c.name != TOOL_CAPSULE)
                    .fold(None::<&BodyCapsule>, |best, c| match best {
                        Some(b) if (b.b - b.a).norm() >= (c.b - c.a).norm() => Some(b),
                        _ => Some(c),
                    })
                    .map_or_else(
                        || LinkAxis {
                            a: Vector3::zeros(),
                            b: if i + 1 < dof {
                                model.joints()[i + 1].origin.translation.vector
                            } else {
                                tcp_local
                            },
                            radius_m: 0.0,
                        },
                        |c| LinkAxis {
                            a: c.a,
                            b: c.b,
                            radius_m: c.radius_m,
                        },
                    )
            })
            .collect();
        let tcp_radius_m = capsules
            .iter()
            .find(|c| c.name == TOOL_CAPSULE)
            .map_or(0.0, |c| c.radius_m);
        Ok(Self {
            capsules,
            axes,
            tcp_local,
            tcp_radius_m,
        })
    }

    /// The built-in body of robot `name` (case-insensitive; see [`BUILTIN_ROBOTS`]) on
    /// `model` (that robot's built-in model, or one with the same link frames).
    ///
    /// UR e-Series, in the DH link frames of [`crate::builtin`] (d1, a2, a3, d4, d5, d6 its
    /// DH parameters; so, eo the published `shoulder_offset`, `elbow_offset`):
    ///
    /// | capsule | frame | from | to |
    /// |---|---|---|---|
    /// | `base` | base | (0, 0, r) | (0, 0, d1) |
    /// | `shoulder` | link 0 | (0, 0, d1) | (0, −so, d1) (along the shoulder-lift axis) |
    /// | `upper_arm` | link 1 | (0, 0, so) | (a2, 0, so) |
    /// | `elbow` | link 2 | (0, 0, so) | (0, 0, eo) |
    /// | `forearm` | link 2 | (0, 0, eo) | (a3, 0, eo) |
    /// | `wrist_1` | link 3 | (0, 0, eo) | (0, 0, d4) |
    /// | `wrist_2` | link 4 | (0, 0, 0) | (0, 0, d5) |
    /// | `wrist_3` | link 5 | (0, 0, 0) | (0, 0, d6) (the flange) |
    ///
    /// Radii: see the module docs; UR10e/UR16e are dapf's estimates. `supsi`: the collision
    /// cylinders of `config/robots/supsi.urdf`.
    ///
    /// # Errors
    /// [`BodyBuildError::UnknownRobot`], or the model does not fit the body.
    pub fn builtin(name: &str, model: &Model) -> Result<Self, BodyBuildError> {
        let lower = name.to_ascii_lowercase();
        if lower == "supsi" {
            return Self::from_urdf_str(SUPSI_URDF, "config/robots/supsi.urdf", model);
        }
        let Some(ur) = ur_body(&lower) else {
            return Err(BodyBuildError::UnknownRobot {
                name: name.to_owned(),
                known: BUILTIN_ROBOTS.join(", "),
            });
        };
        let dh = crate::robots::ur_dh(&lower).expect("every UR body has DH parameters");
        let (so, eo) = (ur.shoulder_offset_m, ur.elbow_offset_m);
        let v = Vector3::new;
        let cap = |name: &str, frame, a, b, radius_m| BodyCapsule {
            name: name.to_owned(),
            frame,
            a,
            b,
            radius_m,
        };
        let link = BodyFrame::Link;
        let capsules = vec![
            cap(
                "base",
                BodyFrame::Base,
                v(0.0, 0.0, ur.base_radius_m),
                v(0.0, 0.0, dh.d1),
                ur.base_radius_m,
            ),
            cap(
                "shoulder",
                link(0),
                v(0.0, 0.0, dh.d1),
                v(0.0, -so, dh.d1),
                ur.shoulder_radius_m,
            ),
            cap(
                "upper_arm",
                link(1),
                v(0.0, 0.0, so),
                v(dh.a2, 0.0, so),
                ur.upper_arm_radius_m,
            ),
            cap(
                "elbow",
                link(2),
                v(0.0, 0.0, so),
                v(0.0, 0.0, eo),
                ur.elbow_radius_m,
            ),
            cap(
                "forearm",
                link(2),
                v(0.0, 0.0, eo),
                v(dh.a3, 0.0, eo),
                ur.forearm_radius_m,
            ),
            cap(
                "wrist_1",
                link(3),
                v(0.0, 0.0, eo),
                v(0.0, 0.0, dh.d4),
                ur.wrist_radius_m,
            ),
            cap(
                "wrist_2",
                link(4),
                Vector3::zeros(),
                v(0.0, 0.0, dh.d5),
                ur.wrist_radius_m,
            ),
            cap(
                "wrist_3",
                link(5),
                Vector3::zeros(),
                v(0.0, 0.0, dh.d6),
                ur.wrist_3_radius_m,
            ),
        ];
        Self::new(model, capsules)
    }

    /// Reads a URDF file; see [`BodyModel::from_urdf_str`].
    ///
    /// # Errors
    /// [`BodyBuildError::Io`] or those of [`BodyModel::from_urdf_str`].
    pub fn from_urdf_file(path: &Path, model: &Model) -> Result<Self, BodyBuildError> {
        let text = std::fs::read_to_string(path).map_err(|source| BodyBuildError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_urdf_str(&text, &path.display().to_string(), model)
    }

    /// The body a URDF's `<collision>` shapes describe, on `model` (built from the same
    /// URDF: its joints are matched by name). `origin` names the text in errors.
    ///
    /// Each collision shape's origin is relative to its URDF link's frame; a link is the
    /// child of one of the model's joints (link frame `i`), or hangs below one through
    /// fixed joints (their origins are folded in), or below the root (the base frame).
    /// Shapes:
    /// * `cylinder` (along its z axis, centred on its origin): the capsule on the same
    ///   axis segment with the same radius (it contains the cylinder; its end caps reach
    ///   `radius` beyond the flat ends); the −z end is `a`, the +z end `b`, so control points
    ///   run from −z to +z: write a link's main cylinder with its proximal end at −z;
    /// * `capsule` (urdf-rs: `length` of the cylindrical part along z): the same capsule;
    /// * `sphere`: a zero-length capsule;
    /// * `box`: its bounding capsule, along its longest edge (the segment as long as that
    ///   edge, the radius half the diagonal of the other two): it contains the box;
    /// * `mesh`: refused ([`BodyBuildError::Mesh`]).
    ///
    /// A collision's `name` names the capsule; without one, the link's name (with `[k]`
    /// for its k-th shape when it has several).
    ///
    /// # Errors
    /// [`BodyBuildError`]: unparsable text, a mesh, no collision shape at all, a link that
    /// does not move with the chain, or an invalid shape.
    pub fn from_urdf_str(text: &str, origin: &str, model: &Model) -> Result<Self, BodyBuildError> {
        Self::from_urdf_unnamed(text, origin, model).map_err(|e| match e {
            e @ (BodyBuildError::BadNumber { .. } | BodyBuildError::TooMany { .. }) => {
                BodyBuildError::InUrdf {
                    path: origin.to_owned(),
                    source: Box::new(e),
                }
            }
            e => e,
        })
    }

    /// [`BodyModel::from_urdf_str`] with the shapes' number errors not yet naming `origin`.
    fn from_urdf_unnamed(text: &str, origin: &str, model: &Model) -> Result<Self, BodyBuildError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| BodyBuildError::UrdfParse {
            path: origin.to_owned(),
            reason: e.to_string(),
        })?;
        let parent_joint: HashMap<&str, &urdf_rs::Joint> = robot
            .joints
            .iter()
            .map(|j| (j.child.link.as_str(), j))
            .collect();
        let chain: HashMap<&str, usize> = model
            .joints()
            .iter()
            .enumerate()
            .map(|(i, j)| (j.name.as_str(), i))
            .collect();
        let off_chain = |link: &str, reason: String| BodyBuildError::OffChain {
            path: origin.to_owned(),
            link: link.to_owned(),
            reason,
        };
        // The root the chain hangs from.
        let mut chain_root = robot
            .joints
            .iter()
            .find(|j| chain.get(j.name.as_str()) == Some(&0))
            .map(|j| j.parent.link.as_str());
        for _ in 0..robot.joints.len() {
            match chain_root.and_then(|l| parent_joint.get(l)) {
                Some(j) => chain_root = Some(j.parent.link.as_str()),
                None => break,
            }
        }
        let mut capsules = Vec::new();
        for link in &robot.links {
            if link.collision.is_empty() {
                continue;
            }
            // Walk up through fixed joints to a chain joint or the root.
            let mut to_link = Frame::identity();
            let mut at = link.name.as_str();
            let mut steps = 0;
            let frame = loop {
                steps += 1;
                if steps > robot.joints.len() + 1 {
                    return Err(off_chain(&link.name, "lies on a cycle of joints".into()));
                }
                match parent_joint.get(at) {
                    None if Some(at) == chain_root => break BodyFrame::Base,
                    None => {
                        return Err(off_chain(
                            &link.name,
                            format!("hangs below '{at}', which is not the chain's root"),
                        ))
                    }
                    Some(j) => {
                        if let Some(&i) = chain.get(j.name.as_str()) {
                            break BodyFrame::Link(i);
                        }
                        if j.joint_type != urdf_rs::JointType::Fixed {
                            return Err(off_chain(
                                &link.name,
                                format!(
                                    "hangs below joint '{}', a movable joint the model does \
                                     not have",
                                    j.name
                                ),
                            ));
                        }
                        to_link = pose(&j.origin, &link.name)? * to_link;
                        at = j.parent.link.as_str();
                    }
                }
            };
            let several = link.collision.len() > 1;
            for (k, c) in link.collision.iter().enumerate() {
                let name = match &c.name {
                    Some(n) if !n.is_empty() => n.clone(),
                    _ if several => format!("{}[{k}]", link.name),
                    _ => link.name.clone(),
                };
                let f = to_link * pose(&c.origin, &name)?;
                let bad = |what: &str, value: f64| BodyBuildError::BadNumber {
                    capsule: name.clone(),
                    what: what.to_owned(),
                    value,
                    expected: "must be finite and >= 0",
                };
                let nonneg = |what: &str, value: f64| {
                    if value.is_finite() && value >= 0.0 {
                        Ok(value)
                    } else {
                        Err(bad(what, value))
                    }
                };
                let (half, radius_m) = match &c.geometry {
                    urdf_rs::Geometry::Cylinder { radius, length }
                    | urdf_rs::Geometry::Capsule { radius, length } => (
                        Vector3::new(0.0, 0.0, nonneg("length", *length)? / 2.0),
                        *radius,
                    ),
                    urdf_rs::Geometry::Sphere { radius } => (Vector3::zeros(), *radius),
                    urdf_rs::Geometry::Box { size } => {
                        let s = size.0;
                        for (k, &v) in s.iter().enumerate() {
                            nonneg(&format!("size[{k}]"), v)?;
                        }
                        let long = (0..3).fold(0, |m, k| if s[k] > s[m] { k } else { m });
                        let (u, w) = ((long + 1) % 3, (long + 2) % 3);
                        let mut half = Vector3::zeros();
                        half[long] = s[long] / 2.0;
                        (half, s[u].hypot(s[w]) / 2.0)
                    }
                    urdf_rs::Geometry::Mesh { filename, .. } => {
                        return Err(BodyBuildError::Mesh {
                            path: origin.to_owned(),
                            link: link.name.clone(),
                            filename: filename.clone(),
                        })
                    }
                };
                capsules.push(BodyCapsule {
                    name,
                    frame,
                    a: f.transform_point(&Point3::from(-half)).coords,
                    b: f.transform_point(&Point3::from(half)).coords,
                    radius_m,
                });
            }
        }
        if capsules.is_empty() {
            return Err(BodyBuildError::NoCollision {
                path: origin.to_owned(),
            });
        }
        Self::new(model, capsules)
    }

    /// This body with `overrides` applied (radii by capsule name; a tool capsule added on
    /// the last link, from the flange towards the TCP, [`ToolCapsule`]). `model` is the
    /// body's model, with its tool.
    ///
    /// # Errors
    /// [`BodyBuildError::UnknownCapsule`] for a name the body does not have, or an invalid
    /// radius or length.
    pub fn with_overrides(
        &self,
        model: &Model,
        overrides: &BodyOverrides,
    ) -> Result<Self, BodyBuildError> {
        let mut capsules = self.capsules.clone();
        if let Some(tool) = overrides.tool {
            if !(tool.length_m.is_finite() && tool.length_m >= 0.0) {
                return Err(BodyBuildError::BadNumber {
                    capsule: TOOL_CAPSULE.to_owned(),
                    what: "length_m".to_owned(),
                    value: tool.length_m,
                    expected: "must be finite and >= 0",
                });
            }
            let flange = model.flange();
            // The tool's axis: towards the TCP (a gripper offset from the flange axis), else
            // the flange's z axis.
            let offset = model.tool().translation.vector;
            let axis = if offset.norm() > 1e-9 {
                offset.normalize()
            } else {
                Vector3::z()
            };
            capsules.retain(|c| c.name != TOOL_CAPSULE);
            capsules.push(BodyCapsule {
                name: TOOL_CAPSULE.to_owned(),
                frame: BodyFrame::Link(model.dof() - 1),
                a: flange.translation.vector,
                b: flange
                    .transform_point(&Point3::from(axis * tool.length_m))
                    .coords,
                radius_m: tool.radius_m,
            });
        }
        for (name, radius) in &overrides.radii_m {
            let Some(c) = capsules.iter_mut().find(|c| &c.name == name) else {
                return Err(BodyBuildError::UnknownCapsule {
                    name: name.clone(),
                    known: capsules
                        .iter()
                        .map(|c| c.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            };
            c.radius_m = *radius;
        }
        Self::new(model, capsules)
    }

    /// The capsules, in their own frames.
    #[must_use]
    pub fn capsules(&self) -> &[BodyCapsule] {
        &self.capsules
    }

    /// Number of links the body was built for (the model's joint count).
    #[must_use]
    pub fn links(&self) -> usize {
        self.axes.len()
    }

    /// Writes the capsules in the base frame into `out` (in [`BodyModel::capsules`] order)
    /// and returns how many it wrote (`out` should hold [`MAX_CAPSULES`]). Needs
    /// [`crate::forward_kinematics`] first, on the body's model. Does not allocate.
    pub fn world_capsules(&self, ws: &Workspace, out: &mut [WorldCapsule]) -> usize {
        debug_assert!(out.len() >= self.capsules.len());
        for (c, o) in self.capsules.iter().zip(out.iter_mut()) {
            *o = match c.frame {
                BodyFrame::Base => WorldCapsule {
                    a: c.a,
                    b: c.b,
                    radius_m: c.radius_m,
                },
                BodyFrame::Link(i) => {
                    let f = ws.link_frame(i);
                    WorldCapsule {
                        a: f.transform_point(&Point3::from(c.a)).coords,
                        b: f.transform_point(&Point3::from(c.b)).coords,
                        radius_m: c.radius_m,
                    }
                }
            };
        }
        self.capsules.len().min(out.len())
    }

    /// Lays control points out into `out` and returns how many it wrote: for each link `i`,
    /// `per_link[i]` points along its axis (its longest capsule, see [`BodyModel::new`]) from
    /// `a` to `b`: one point at the far end `b`, or n ≥ 2 points at fractions k/(n − 1),
    /// k = 0..n, both ends included (so the short capsules between two axes, such as the
    /// UR elbow housing, have a point at each end), each with
    /// that capsule's radius; then, if `tcp`, one at the TCP on the last link with the tool
    /// capsule's radius when the body has one (the TCP is taken to lie on the tool's axis),
    /// else 0 (the TCP is then the flange face's centre), and a link point at the TCP's
    /// place is dropped for it, the TCP taking the larger radius. Entries of
    /// `per_link` past the last link are ignored; points beyond `out`'s length are dropped.
    /// Does not allocate.
    pub fn control_points(&self, per_link: &[u8], tcp: bool, out: &mut [ControlPoint]) -> usize {
        let mut n = 0;
        for (link, (&count, axis)) in per_link.iter().zip(&self.axes).enumerate() {
            for k in 0..count {
                if n == out.len() {
                    return n;
                }
                let t = if count == 1 {
                    1.0
                } else {
                    f64::from(k) / f64::from(count - 1)
                };
                out[n] = ControlPoint {
                    link,
                    local: axis.a + (axis.b - axis.a) * t,
                    radius_m: axis.radius_m,
                };
                n += 1;
            }
        }
        if tcp {
            let mut point = ControlPoint {
                link: self.axes.len() - 1,
                local: self.tcp_local,
                radius_m: self.tcp_radius_m,
            };
            // A link point at the TCP's place (wrist 3's far end without a tool) is the TCP:
            // one place, one point, with the larger radius (the flange's around the TCP).
            let mut kept = 0;
            for k in 0..n {
                let c = out[k];
                if c.link == point.link && (c.local - point.local).norm() < DUPLICATE_POINT_M {
                    point.radius_m = point.radius_m.max(c.radius_m);
                } else {
                    out[kept] = c;
                    kept += 1;
                }
            }
            n = kept;
            if n < out.len() {
                out[n] = point;
                n += 1;
            }
        }
        n
    }

    /// `model`'s chain and this body as a URDF document: links `base`, `link_1` … `link_n`
    /// (link frame i − 1) and `tool0` (the flange), the model's joints with their names,
    /// origins, axes and limits, and each capsule as a `<collision>` cylinder (a sphere when
    /// its length is 0) named after it. [`Model::from_urdf_str`] and
    /// [`BodyModel::from_urdf_str`] read it back to the same model and body.
    #[must_use]
    pub fn to_urdf(&self, model: &Model) -> String {
        let link_name = |frame: BodyFrame| match frame {
            BodyFrame::Base => "base".to_owned(),
            BodyFrame::Link(i) => format!("link_{}", i + 1),
        };
        let mut s = String::new();
        let _ = writeln!(s, "<?xml version=\"1.0\"?>");
        let _ = writeln!(
            s,
            "<!-- {}: kinematic chain and body (collision cylinders) written by dapf -->",
            model.name()
        );
        let _ = writeln!(s, "<robot name=\"{}\">", model.name());
        let frames = std::iter::once(BodyFrame::Base).chain((0..model.dof()).map(BodyFrame::Link));
        for frame in frames {
            let _ = writeln!(s, "  <link name=\"{}\">", link_name(frame));
            for c in self.capsules.iter().filter(|c| c.frame == frame) {
                let axis = c.b - c.a;
                let length = axis.norm();
                let (geometry, rotation) = if length == 0.0 {
                    (
                        format!("<sphere radius=\"{:?}\"/>", c.radius_m),
                        Rotation3::identity(),
                    )
                } else {
                    (
                        format!(
                            "<cylinder radius=\"{:?}\" length=\"{length:?}\"/>",
                            c.radius_m
                        ),
                        Rotation3::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
                            Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                        }),
                    )
                };
                let centre = (c.a + c.b) / 2.0;
                let _ = writeln!(
                    s,
                    "    <collision name=\"{}\"><origin {}/><geometry>{geometry}</geometry>\
                     </collision>",
                    c.name,
                    origin_attrs(&Frame::from_parts(Translation3::from(centre), rotation)),
                );
            }
            let _ = writeln!(s, "  </link>");
        }
        let _ = writeln!(s, "  <link name=\"tool0\"/>");
        for (i, j) in model.joints().iter().enumerate() {
            let origin = if i == 0 {
                model.base() * j.origin
            } else {
                j.origin
            };
            let l = &j.limits;
            let continuous = l.lower_rad == f64::NEG_INFINITY && l.upper_rad == f64::INFINITY;
            let parent = if i == 0 {
                "base".to_owned()
            } else {
                format!("link_{i}")
            };
            let _ = writeln!(
                s,
                "  <joint name=\"{}\" type=\"{}\"><parent link=\"{parent}\"/>\
                 <child link=\"link_{}\"/><origin {}/><axis xyz=\"{:?} {:?} {:?}\"/>\
                 <limit lower=\"{:?}\" upper=\"{:?}\" velocity=\"{:?}\" effort=\"{:?}\"/></joint>",
                j.name,
                if continuous { "continuous" } else { "revolute" },
                i + 1,
                origin_attrs(&origin),
                j.axis.x,
                j.axis.y,
                j.axis.z,
                if continuous { 0.0 } else { l.lower_rad },
                if continuous { 0.0 } else { l.upper_rad },
                l.velocity_rad_s,
                l.effort_nm,
            );
        }
        let _ = writeln!(
            s,
            "  <joint name=\"flange\" type=\"fixed\"><parent link=\"link_{}\"/>\
             <child link=\"tool0\"/><origin {}/></joint>",
            model.dof(),
            origin_attrs(model.flange()),
        );
        let _ = writeln!(s, "</robot>");
        s
    }
}

/// `xyz="…" rpy="…"` of a frame (URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll)).
fn origin_attrs(f: &Frame) -> String {
    let t = f.translation.vector;
    let (r, p, y) = f.rotation.euler_angles();
    format!(
        "xyz=\"{:?} {:?} {:?}\" rpy=\"{r:?} {p:?} {y:?}\"",
        t.x, t.y, t.z
    )
}

/// A URDF origin as a frame (URDF rpy is nalgebra's `from_euler_angles`).
fn pose(p: &urdf_rs::Pose, what: &str) -> Result<Frame, BodyBuildError> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    for (k, v) in [x, y, z, r, pi, ya].into_iter().enumerate() {
        if !v.is_finite() {
            return Err(BodyBuildError::BadNumber {
                capsule: what.to_owned(),
                what: if k < 3 {
                    format!("origin xyz[{k}]")
                } else {
                    format!("origin rpy[{}]", k - 3)
                },
                value: v,
                expected: "must be finite",
            });
        }
    }
    Ok(Frame::from_parts(
        Translation3::new(x, y, z),
        Rotation3::from_euler_angles(r, pi, ya),
    ))
}
