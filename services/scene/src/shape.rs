//! Solid shapes in the robot base frame and the objects a scene is made of.

use serde::{Deserialize, Serialize};

/// A solid shape in the robot base frame (metres).
///
/// Serialised externally tagged, e.g. `{"sphere":{"center":[1,0,0.5],"radius":0.1}}`,
/// `{"box":{"center":[..],"size":[sx,sy,sz]}}` (with an optional `"rotation"`) or
/// `{"capsule":{"a":[..],"b":[..],"radius":r}}`; in TOML `sphere = { center = [..], radius = r }`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// A ball.
    Sphere(Sphere),
    /// A rectangular box, axis-aligned unless rotated.
    Box(BoxShape),
    /// A segment swept by a ball: robot links, a simple person.
    Capsule(Capsule),
}

/// A ball of `radius` m around `center`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sphere {
    /// Centre in the base frame, m.
    pub center: [f64; 3],
    /// Radius, m (> 0).
    pub radius: f64,
}

/// A box of edge lengths `size` around `center`, with its edges along the columns of
/// `rotation`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxShape {
    /// Centre in the base frame, m.
    pub center: [f64; 3],
    /// Full edge lengths along the box's own x, y, z axes, m (each > 0).
    pub size: [f64; 3],
    /// Orientation of the box in the base frame, row-major (`rotation[i][j]` = R_ij, so
    /// column j is the box's j-th axis in base coordinates). Defaults to the identity:
    /// an axis-aligned box.
    #[serde(default = "identity")]
    pub rotation: [[f64; 3]; 3],
}

/// The points within `radius` m of the segment `a`–`b`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capsule {
    /// One end of the axis in the base frame, m.
    pub a: [f64; 3],
    /// The other end of the axis in the base frame, m (may equal `a`: a ball).
    pub b: [f64; 3],
    /// Radius, m (> 0).
    pub radius: f64,
}

/// The 3×3 identity, row-major.
fn identity() -> [[f64; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

/// Why a shape is invalid. `field` names the offending value, e.g. `box.size[1]`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ShapeError {
    /// A coordinate, radius or size is NaN or infinite.
    #[error("{field} = {value} is not finite")]
    NotFinite {
        /// The field, e.g. `sphere.center[2]`.
        field: String,
        /// Its value.
        value: f64,
    },
    /// A radius or edge length is not strictly positive.
    #[error("{field} = {value} must be > 0")]
    NotPositive {
        /// The field, e.g. `capsule.radius`.
        field: String,
        /// Its value.
        value: f64,
    },
    /// The box rotation is not a proper rotation (orthonormal, determinant +1).
    #[error(
        "box.rotation is not a rotation: |RᵀR − I|max = {orthogonality_error}, det = {determinant} \
         (limits 1e-6 and 1 ± 1e-6)"
    )]
    Rotation {
        /// Largest entry of |RᵀR − I|.
        orthogonality_error: f64,
        /// det R.
        determinant: f64,
    },
}

fn finite(shape: &str, field: &str, values: &[f64]) -> Result<(), ShapeError> {
    for (i, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            let field = if values.len() == 1 {
                format!("{shape}.{field}")
            } else {
                format!("{shape}.{field}[{i}]")
            };
            return Err(ShapeError::NotFinite { field, value });
        }
    }
    Ok(())
}

fn positive(shape: &str, field: &str, values: &[f64]) -> Result<(), ShapeError> {
    finite(shape, field, values)?;
    for (i, &value) in values.iter().enumerate() {
        if value <= 0.0 {
            let field = if values.len() == 1 {
                format!("{shape}.{field}")
            } else {
                format!("{shape}.{field}[{i}]")
            };
            return Err(ShapeError::NotPositive { field, value });
        }
    }
    Ok(())
}

impl Shape {
    /// Checks that every number is finite, radii and sizes are > 0 and a box rotation is
    /// a proper rotation (tolerance 1e-6).
    ///
    /// # Errors
    /// [`ShapeError`] naming the first offending field and its value.
    pub fn validate(&self) -> Result<(), ShapeError> {
        match self {
            Shape::Sphere(s) => {
                finite("sphere", "center", &s.center)?;
                positive("sphere", "radius", &[s.radius])
            }
            Shape::Box(b) => {
                finite("box", "center", &b.center)?;
                positive("box", "size", &b.size)?;
                for (i, row) in b.rotation.iter().enumerate() {
                    if row.iter().any(|v| !v.is_finite()) {
                        finite("box", &format!("rotation[{i}]"), row)?;
                    }
                }
                let r = b.rotation_matrix();
                let orthogonality_error = (r.transpose() * r - nalgebra::Matrix3::identity())
                    .abs()
                    .max();
                let determinant = r.determinant();
                if orthogonality_error > 1e-6 || (determinant - 1.0).abs() > 1e-6 {
                    return Err(ShapeError::Rotation {
                        orthogonality_error,
                        determinant,
                    });
                }
                Ok(())
            }
            Shape::Capsule(c) => {
                finite("capsule", "a", &c.a)?;
                finite("capsule", "b", &c.b)?;
                positive("capsule", "radius", &[c.radius])
            }
        }
    }
}

impl BoxShape {
    /// An axis-aligned box.
    #[must_use]
    pub fn axis_aligned(center: [f64; 3], size: [f64; 3]) -> Self {
        Self {
            center,
            size,
            rotation: identity(),
        }
    }

    /// `rotation` as a matrix.
    #[must_use]
    pub fn rotation_matrix(&self) -> nalgebra::Matrix3<f64> {
        let r = &self.rotation;
        nalgebra::Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }
}

/// One thing in the scene: a shape, the colour it is drawn in and its label.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneObject {
    /// What and where.
    pub shape: Shape,
    /// Colour in the BGR8 image (default grey `[128, 128, 128]`).
    #[serde(default = "default_color")]
    pub color_bgr: [u8; 3],
    /// Written to the label image where this object is the nearest surface (default 1).
    /// 0 means "nothing", so an object labelled 0 cannot be told from the background there.
    #[serde(default = "default_label")]
    pub label: u8,
}

fn default_color() -> [u8; 3] {
    [128, 128, 128]
}

fn default_label() -> u8 {
    1
}

impl SceneObject {
    /// An object with the given look and label.
    #[must_use]
    pub fn new(shape: Shape, color_bgr: [u8; 3], label: u8) -> Self {
        Self {
            shape,
            color_bgr,
            label,
        }
    }

    /// [`Shape::validate`] of its shape.
    ///
    /// # Errors
    /// As [`Shape::validate`].
    pub fn validate(&self) -> Result<(), ShapeError> {
        self.shape.validate()
    }
}
