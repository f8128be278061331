#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod noise;
mod render;
mod shape;

pub use noise::{DepthNoise, DepthNoiseConfig, DepthNoiseError};
pub use render::{RenderConfig, RenderConfigError, RenderError, RenderTarget, Renderer};
pub use shape::{BoxShape, Capsule, SceneObject, Shape, ShapeError, Sphere};
