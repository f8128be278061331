//! The depth camera model shared by the camera simulator, the segmenter and the APF
//! controller, and the depth-space distance of Flacco et al. (thesis eq. 5.3–5.5).

mod camera;

pub use camera::{Camera, CameraError, DepthImage, Intrinsics};

/// A rigid transform (rotation matrix + translation).
pub type Frame = nalgebra::IsometryMatrix3<f64>;
