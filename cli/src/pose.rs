//! A pose as the tools read and print it: `{"position": [x, y, z], "rotation": [[…], …]}`
//! (a rotation matrix, rows first) or `{"position": [x, y, z], "rpy": [roll, pitch, yaw]}`
//! (ZYX: R = Rz(yaw)·Ry(pitch)·Rx(roll)), metres and radians, in the robot base frame. The
//! tools print the matrix form.

use anyhow::{bail, Result};
use dapf_ipc_types::Pose;
use dapf_kinematics::Frame;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Largest orthonormality error (max |RᵀR − I| and |det R − 1|) a given rotation matrix
/// may have: a matrix printed with 5 decimals (error ~1e-5) passes and is replaced by the
/// nearest rotation; beyond it the matrix is refused.
pub(crate) const ORTHONORMAL_TOLERANCE: f64 = 1e-3;

#[derive(Serialize, Deserialize, Debug, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub(crate) struct PoseJson {
    pub(crate) position: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) rotation: Option<[[f64; 3]; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) rpy: Option<[f64; 3]>,
}

/// What a pose must look like, for the error messages of the tools that read one.
pub(crate) const POSE_FORMAT: &str = r#"{"position":[x,y,z],"rotation":[[r11,r12,r13],[..],[..]]} or {"position":[x,y,z],"rpy":[roll,pitch,yaw]}"#;

impl PoseJson {
    pub(crate) fn from_frame(f: &Frame) -> Self {
        let Pose { position, rotation } = dapf_pipeline::frame_to_pose(f);
        Self {
            position,
            rotation: Some(rotation),
            rpy: None,
        }
    }

    /// The frame: from `rpy`, or from `rotation` replaced by the nearest rotation matrix
    /// (the polar factor of its SVD) when its orthonormality error is within
    /// [`ORTHONORMAL_TOLERANCE`].
    ///
    /// # Errors
    /// Neither or both of `rotation` and `rpy`, a non-finite value, or a matrix too far
    /// from a rotation (naming the error and the tolerance).
    pub(crate) fn to_frame(self) -> Result<Frame> {
        if let Some(v) = self
            .position
            .iter()
            .chain(self.rotation.iter().flatten().flatten())
            .chain(self.rpy.iter().flatten())
            .find(|v| !v.is_finite())
        {
            bail!("the pose holds {v}, not a finite number");
        }
        let rotation = match (self.rotation, self.rpy) {
            (Some(_), Some(_)) => bail!("the pose has both \"rotation\" and \"rpy\": give one"),
            (None, None) => bail!("the pose has neither \"rotation\" nor \"rpy\": give one"),
            (None, Some(rpy)) => return Ok(dapf_kinematics::from_xyz_rpy(self.position, rpy)),
            (Some(rows), None) => nearest_rotation(&rows)?,
        };
        Ok(dapf_pipeline::pose_to_frame(&Pose {
            position: self.position,
            rotation,
        }))
    }
}

/// The rotation matrix nearest `rows` (Frobenius norm: U·Vᵀ of its SVD), when `rows` is
/// within [`ORTHONORMAL_TOLERANCE`] of one.
fn nearest_rotation(rows: &[[f64; 3]; 3]) -> Result<[[f64; 3]; 3]> {
    let m = Matrix3::from_fn(|i, j| rows[i][j]);
    let ortho = (m.transpose() * m - Matrix3::identity()).abs().max();
    let error = ortho.max((m.determinant() - 1.0).abs());
    if error > ORTHONORMAL_TOLERANCE {
        bail!(
            "\"rotation\" is not a rotation matrix: its orthonormality error (largest of \
             |RᵀR − I| and |det R − 1|) is {error:.2e}, beyond the tolerance \
             {ORTHONORMAL_TOLERANCE:.0e}"
        );
    }
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.expect("asked for U"), svd.v_t.expect("asked for Vᵀ"));
    // det m > 0 within the tolerance, so U·Vᵀ is a rotation, not a reflection.
    let r = u * v_t;
    Ok(std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])))
}
