//! A pinhole depth camera: intrinsics, the pose of its optical frame (z forward, x right,
//! y down) in the robot base frame, and the depth scale of its 16-bit images.
//!
//! Pixel convention (OpenCV's): the pixel in column `u`, row `v` has its centre at image
//! coordinates (u, v); a camera-frame point (x, y, z), z > 0, projects to
//! (fx·x/z + cx, fy·y/z + cy). Depth is the z coordinate (not the range along the ray);
//! 0 means "no measurement / empty".

use nalgebra::Vector3;

use crate::Frame;

/// Focal lengths and principal point in pixels, image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x, px.
    pub fx: f64,
    /// Focal length along y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
}

/// Why a camera description is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// A focal length is not a positive finite number.
    #[error("{field} = {value} must be finite and > 0")]
    Focal {
        /// `fx` or `fy`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// The image is empty or larger than 8192 px on a side.
    #[error("image size {width}x{height} must be 1..=8192 on each side")]
    Size {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The principal point is outside the image or not finite.
    #[error("principal point ({cx}, {cy}) lies outside the {width}x{height} image")]
    PrincipalPoint {
        /// cx.
        cx: f64,
        /// cy.
        cy: f64,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// The depth scale is not a positive finite number.
    #[error("depth scale {0} m per unit must be finite and > 0")]
    DepthScale(f64),
    /// The pose has NaN or infinite entries, or its rotation is not orthonormal.
    #[error("camera pose is not a finite rigid transform")]
    Pose,
}

/// A calibrated depth camera in the robot base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    intrinsics: Intrinsics,
    /// Optical frame in the robot base frame.
    pose: Frame,
    inverse: Frame,
    depth_scale_m: f64,
}

impl Camera {
    /// A validated camera.
    pub fn new(
        intrinsics: Intrinsics,
        pose: Frame,
        depth_scale_m: f64,
    ) -> Result<Self, CameraError> {
        let i = intrinsics;
        for (field, value) in [("fx", i.fx), ("fy", i.fy)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::Focal { field, value });
            }
        }
        if i.width == 0 || i.height == 0 || i.width > 8192 || i.height > 8192 {
            return Err(CameraError::Size {
                width: i.width,
                height: i.height,
            });
        }
        let inside = |c: f64, n: u32| c.is_finite() && c >= 0.0 && c <= f64::from(n);
        if !inside(i.cx, i.width) || !inside(i.cy, i.height) {
            return Err(CameraError::PrincipalPoint {
                cx: i.cx,
                cy: i.cy,
                width: i.width,
                height: i.height,
            });
        }
        if !(depth_scale_m.is_finite() && depth_scale_m > 0.0) {
            return Err(CameraError::DepthScale(depth_scale_m));
        }
        let r = pose.rotation.matrix();
        let finite = r
            .iter()
            .chain(pose.translation.vector.iter())
            .all(|v| v.is_finite());
        let ortho = (r.transpose() * r - nalgebra::Matrix3::identity())
            .abs()
            .max();
        if !finite || ortho > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
            return Err(CameraError::Pose);
        }
        Ok(Self {
            intrinsics,
            pose,
            inverse: pose.inverse(),
            depth_scale_m,
        })
    }

    /// The intrinsics.
    #[must_use]
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// Optical frame in the robot base frame.
    #[must_use]
    pub fn pose(&self) -> &Frame {
        &self.pose
    }

    /// Metres per depth unit.
    #[must_use]
    pub fn depth_scale_m(&self) -> f64 {
        self.depth_scale_m
    }

    /// A base-frame point in camera coordinates.
    #[must_use]
    pub fn to_camera(&self, p_base: &Vector3<f64>) -> Vector3<f64> {
        self.inverse.transform_point(&(*p_base).into()).coords
    }

    /// A camera-frame point in base coordinates.
    #[must_use]
    pub fn to_base(&self, p_cam: &Vector3<f64>) -> Vector3<f64> {
        self.pose.transform_point(&(*p_cam).into()).coords
    }

    /// Image coordinates (u, v) of a camera-frame point; `None` behind the camera (z ≤ 0).
    #[must_use]
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<(f64, f64)> {
        (p_cam.z > 0.0).then(|| {
            let i = &self.intrinsics;
            (
                i.fx * p_cam.x / p_cam.z + i.cx,
                i.fy * p_cam.y / p_cam.z + i.cy,
            )
        })
    }

    /// The camera-frame point at image coordinates (u, v) and depth `z_m`.
    #[must_use]
    pub fn backproject(&self, u: f64, v: f64, z_m: f64) -> Vector3<f64> {
        let i = &self.intrinsics;
        Vector3::new((u - i.cx) * z_m / i.fx, (v - i.cy) * z_m / i.fy, z_m)
    }
}

/// A borrowed 16-bit depth image, row-major, `0` = empty.
#[derive(Clone, Copy, Debug)]
pub struct DepthImage<'a> {
    width: u32,
    height: u32,
    data: &'a [u16],
}

impl<'a> DepthImage<'a> {
    /// Wraps `data`; `None` when its length is not `width·height`.
    #[must_use]
    pub fn new(width: u32, height: u32, data: &'a [u16]) -> Option<Self> {
        (data.len() == width as usize * height as usize).then_some(Self {
            width,
            height,
            data,
        })
    }

    /// Width, px.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, px.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The raw pixels, row-major.
    #[must_use]
    pub fn data(&self) -> &'a [u16] {
        self.data
    }

    /// Depth unit at column `u`, row `v` (panics out of bounds).
    #[must_use]
    pub fn at(&self, u: u32, v: u32) -> u16 {
        self.data[v as usize * self.width as usize + u as usize]
    }
}
