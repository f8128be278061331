//! The `[segmentation]` configuration section.

use serde::{Deserialize, Serialize};

/// Which cue makes a pixel an obstacle (`segmentation.mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// `"hsv"`: the operator-colour filter of the thesis's simulation (7.2.3). Needs the
    /// colour image. The default: on the simulated scene it is exact, needs no warm-up and
    /// cannot mistake a person standing still for a workpiece.
    #[serde(rename = "hsv")]
    Hsv,
    /// `"background"`: the thesis's real-camera filter (7.2.3, Fig. 7.19): a MOG2 model of
    /// the depth image; new surfaces that move are obstacles, new surfaces that stay put for
    /// `background.static_frames` frames are workpieces. Needs no colour image.
    #[serde(rename = "background")]
    Background,
    /// `"hsv+background"`: both; operator-coloured pixels are always obstacles.
    #[serde(rename = "hsv+background")]
    HsvBackground,
}

impl Mode {
    /// Whether the colour filter runs.
    #[must_use]
    pub fn uses_hsv(self) -> bool {
        matches!(self, Mode::Hsv | Mode::HsvBackground)
    }

    /// Whether the background model runs.
    #[must_use]
    pub fn uses_background(self) -> bool {
        matches!(self, Mode::Background | Mode::HsvBackground)
    }

    /// The name used in the configuration file.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Mode::Hsv => "hsv",
            Mode::Background => "background",
            Mode::HsvBackground => "hsv+background",
        }
    }
}

/// An inclusive HSV box in OpenCV's 8-bit ranges: H in [0, 180], S and V in [0, 255].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HsvRange {
    /// Lowest `[h, s, v]` that matches.
    pub lower: [i32; 3],
    /// Highest `[h, s, v]` that matches.
    pub upper: [i32; 3],
}

/// `[segmentation.hsv]`: the operator colour and, optionally, the workpiece colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HsvConfig {
    /// Lowest `[h, s, v]` of the operator colour. Default `[50, 100, 50]`.
    pub lower: [i32; 3],
    /// Highest `[h, s, v]` of the operator colour. Default `[70, 255, 255]`: with `lower`,
    /// saturated green BGR (0, 255, 0) (H = 60) ± 10° of hue, shaded down to V = 50.
    pub upper: [i32; 3],
    /// `workpiece = { lower = [..], upper = [..] }`: pixels of this colour (and not of the
    /// operator colour) go to the workpiece output in every mode. Default: none.
    pub workpiece: Option<HsvRange>,
}

impl Default for HsvConfig {
    fn default() -> Self {
        Self {
            lower: [50, 100, 50],
            upper: [70, 255, 255],
            workpiece: None,
        }
    }
}

/// `[segmentation.robot]`: the robot filter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotFilterConfig {
    /// Inflation of every robot shape before it is rendered, and the depth tolerance in
    /// front of the rendered surface within which a pixel still counts as robot, m.
    /// Default 0.03.
    pub margin_m: f64,
    /// Dilation radius of the rendered robot mask, px (square kernel of 2r + 1). Default 3.
    pub dilate_px: u32,
}

impl Default for RobotFilterConfig {
    fn default() -> Self {
        Self {
            margin_m: 0.03,
            dilate_px: 3,
        }
    }
}

/// `[segmentation.background]`: the MOG2 background model of the depth image and the
/// static/moving test.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BackgroundConfig {
    /// MOG2 history, frames: after the warm-up the automatic learning rate is 1 / history,
    /// and a new static surface becomes background (scene) after about 0.105·history
    /// frames (MOG2's background ratio 0.9). Default 2000 (≈ 7 s at 30 Hz).
    pub history: u32,
    /// MOG2 threshold on the squared Mahalanobis distance. The model sees depth in
    /// centimetres. Default 16 (4 σ).
    pub var_threshold: f64,
    /// MOG2 learning rate in [0, 1]; negative = automatic (OpenCV's fast start during the
    /// warm-up, 1 / history after it). Default −1.
    pub learning_rate: f64,
    /// Frames that only train the model before it reports foreground. Default 30.
    pub warmup_frames: u32,
    /// A foreground pixel whose depth stays within `static_tolerance_m` of where it first
    /// appeared for this many frames is static (workpiece); until then it is moving
    /// (obstacle). Default 15 (0.5 s at 30 Hz).
    pub static_frames: u32,
    /// Depth change that makes a foreground pixel moving, m. Default 0.02.
    pub static_tolerance_m: f64,
}

impl Default for BackgroundConfig {
    fn default() -> Self {
        Self {
            history: 2000,
            var_threshold: 16.0,
            learning_rate: -1.0,
            warmup_frames: 30,
            static_frames: 15,
            static_tolerance_m: 0.02,
        }
    }
}

/// The `[segmentation]` section.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentationConfig {
    /// Which cue finds obstacles. Default [`Mode::Hsv`].
    pub mode: Mode,
    /// Radius of the morphological opening applied to both output masks, px (square
    /// kernel of 2r + 1; 0 = none). Default 1.
    pub open_px: u32,
    /// Connected regions (8-connected) smaller than this are dropped from both outputs,
    /// px (0 = keep all). Default 30.
    pub min_area_px: u32,
    /// The colour filter.
    pub hsv: HsvConfig,
    /// The robot filter.
    pub robot: RobotFilterConfig,
    /// The background model.
    pub background: BackgroundConfig,
}

impl SegmentationConfig {
    /// The keys a running segmentation applies without a restart
    /// (`Segmenter::apply_config`).
    pub const LIVE: &'static [&'static str] = &["hsv", "open_px", "min_area_px", "robot"];
}

impl Default for SegmentationConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Hsv,
            open_px: 1,
            min_area_px: 30,
            hsv: HsvConfig::default(),
            robot: RobotFilterConfig::default(),
            background: BackgroundConfig::default(),
        }
    }
}

/// Largest accepted `open_px` and `robot.dilate_px`.
pub const MAX_KERNEL_RADIUS_PX: u32 = 50;
/// Largest accepted `background.static_frames` (the per-pixel counters are `u16`).
pub const MAX_STATIC_FRAMES: u32 = 10_000;

/// Why a [`SegmentationConfig`] is invalid; every variant names the `segmentation.*` key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentationConfigError {
    /// A value lies outside its allowed range (or is not finite).
    #[error("{key} = {value} outside [{min}, {max}]")]
    OutOfRange {
        /// The key, e.g. `segmentation.hsv.lower[0]`.
        key: String,
        /// Its value.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// A lower bound exceeds its upper bound.
    #[error("{key} = {value} > {upper_key} = {upper}")]
    Order {
        /// The lower bound's key, e.g. `segmentation.hsv.lower[1]`.
        key: String,
        /// Its value.
        value: i32,
        /// The upper bound's key.
        upper_key: String,
        /// Its value.
        upper: i32,
    },
}

fn in_range(key: &str, value: f64, min: f64, max: f64) -> Result<(), SegmentationConfigError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(SegmentationConfigError::OutOfRange {
            key: key.to_owned(),
            value,
            min,
            max,
        })
    }
}

impl HsvRange {
    /// Checks H in [0, 180], S and V in [0, 255], `lower ≤ upper`; `key` is the table's
    /// key (e.g. `segmentation.hsv`).
    fn validate(&self, key: &str) -> Result<(), SegmentationConfigError> {
        const MAX: [f64; 3] = [180.0, 255.0, 255.0];
        for (name, bound) in [("lower", &self.lower), ("upper", &self.upper)] {
            for (i, (&v, &max)) in bound.iter().zip(&MAX).enumerate() {
                in_range(&format!("{key}.{name}[{i}]"), f64::from(v), 0.0, max)?;
            }
        }
        for i in 0..3 {
            if self.lower[i] > self.upper[i] {
                return Err(SegmentationConfigError::Order {
                    key: format!("{key}.lower[{i}]"),
                    value: self.lower[i],
                    upper_key: format!("{key}.upper[{i}]"),
                    upper: self.upper[i],
                });
            }
        }
        Ok(())
    }
}

impl HsvConfig {
    /// The operator-colour range.
    #[must_use]
    pub fn operator(&self) -> HsvRange {
        HsvRange {
            lower: self.lower,
            upper: self.upper,
        }
    }
}

impl SegmentationConfig {
    /// Checks every key.
    ///
    /// # Errors
    /// [`SegmentationConfigError`] naming the first bad key and its value.
    pub fn validate(&self) -> Result<(), SegmentationConfigError> {
        let kernel = f64::from(MAX_KERNEL_RADIUS_PX);
        in_range("segmentation.open_px", f64::from(self.open_px), 0.0, kernel)?;
        self.hsv.operator().validate("segmentation.hsv")?;
        if let Some(w) = &self.hsv.workpiece {
            w.validate("segmentation.hsv.workpiece")?;
        }
        in_range("segmentation.robot.margin_m", self.robot.margin_m, 0.0, 1.0)?;
        in_range(
            "segmentation.robot.dilate_px",
            f64::from(self.robot.dilate_px),
            0.0,
            kernel,
        )?;
        let b = &self.background;
        in_range(
            "segmentation.background.history",
            f64::from(b.history),
            1.0,
            f64::from(i32::MAX),
        )?;
        in_range(
            "segmentation.background.var_threshold",
            b.var_threshold,
            f64::MIN_POSITIVE,
            1e6,
        )?;
        if !(b.learning_rate.is_finite() && b.learning_rate <= 1.0) {
            return Err(SegmentationConfigError::OutOfRange {
                key: "segmentation.background.learning_rate".to_owned(),
                value: b.learning_rate,
                min: f64::NEG_INFINITY,
                max: 1.0,
            });
        }
        in_range(
            "segmentation.background.static_frames",
            f64::from(b.static_frames),
            1.0,
            f64::from(MAX_STATIC_FRAMES),
        )?;
        in_range(
            "segmentation.background.static_tolerance_m",
            b.static_tolerance_m,
            f64::MIN_POSITIVE,
            1.0,
        )?;
        Ok(())
    }
}
