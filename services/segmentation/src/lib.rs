#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod config;
mod segmenter;

pub use config::{
    BackgroundConfig, HsvConfig, HsvRange, Mode, RobotFilterConfig, SegmentationConfig,
    SegmentationConfigError, MAX_KERNEL_RADIUS_PX, MAX_STATIC_FRAMES,
};
pub use segmenter::{
    ConfigApplyError, SegmentError, SegmentInput, SegmentOutput, SegmentReport, Segmenter,
    SegmenterBuildError, MAX_SIDE_PX,
};
