//! The segmentation step: robot filter, colour filter, background model, cleaning.

use dapf_depth_space::Camera;
use dapf_scene::{BufferSizeError, RenderError, RenderTarget, Renderer, SceneObject, Shape};
use opencv::core::{self, Mat, Point, Ptr, Rect, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::video::{self, BackgroundSubtractorMOG2, BackgroundSubtractorMOG2Trait};

use crate::config::{HsvRange, SegmentationConfig, SegmentationConfigError};

/// Calls `$f::<A, B, C>($args)` with the const flags equal to the runtime ones.
macro_rules! specialise {
    ($f:ident, ($a:expr, $b:expr, $c:expr), ($($arg:expr),*)) => {
        match ($a, $b, $c) {
            (false, false, false) => $f::<false, false, false>($($arg),*),
            (false, false, true) => $f::<false, false, true>($($arg),*),
            (false, true, false) => $f::<false, true, false>($($arg),*),
            (false, true, true) => $f::<false, true, true>($($arg),*),
            (true, false, false) => $f::<true, false, false>($($arg),*),
            (true, false, true) => $f::<true, false, true>($($arg),*),
            (true, true, false) => $f::<true, true, false>($($arg),*),
            (true, true, true) => $f::<true, true, true>($($arg),*),
        }
    };
}

/// Largest image side [`Segmenter::new`] accepts, px.
pub const MAX_SIDE_PX: u32 = 8192;

/// Share of a foreground region's pixels that must be static for the region to be a
/// workpiece; below it the whole region is an obstacle (a moving object's interior can look
/// still for a few frames, its rim cannot).
const STATIC_SHARE: f64 = 0.75;

/// The MOG2 model sees depth in centimetres.
const MODEL_UNITS_PER_M: f64 = 100.0;
/// MOG2's per-pixel variance floor and start, cm² (σ ≥ 5 mm, 1 cm at first). OpenCV's
/// defaults (4 and 15) suit 8-bit grey levels; in centimetres they would hide any surface
/// within 8 cm of the background. The ceiling stays OpenCV's 75 cm² (σ 8.7 cm).
const MODEL_VAR_MIN: f64 = 0.25;
const MODEL_VAR_INIT: f64 = 1.0;

/// One frame to segment. All images are row-major, `width·height` pixels.
#[derive(Clone, Copy, Debug)]
pub struct SegmentInput<'a> {
    /// The camera that took the frame (intrinsics, pose in the robot base frame, depth
    /// scale). Its image size must be the segmenter's.
    pub camera: &'a Camera,
    /// Depth in the camera's depth units, 0 = no measurement.
    pub depth: &'a [u16],
    /// BGR8 colour aligned with `depth` (3 bytes per pixel); required by the `hsv` modes
    /// and by `hsv.workpiece`.
    pub color: Option<&'a [u8]>,
    /// The robot's shapes at the frame's joint state, in the robot base frame.
    pub robot: &'a [SceneObject],
}

/// Caller-owned outputs, `width·height` pixels each, in the input's depth units.
#[derive(Debug)]
pub struct SegmentOutput<'a> {
    /// The input depth where a pixel is an obstacle, else 0.
    pub obstacles: &'a mut [u16],
    /// The input depth where a pixel is a workpiece, else 0.
    pub workpieces: &'a mut [u16],
}

/// What one [`Segmenter::step`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[must_use]
pub struct SegmentReport {
    /// Non-zero pixels written to `obstacles`.
    pub obstacle_px: u32,
    /// Non-zero pixels written to `workpieces`.
    pub workpiece_px: u32,
    /// Measured pixels recognised as robot and removed.
    pub robot_px: u32,
    /// The background model is still in its warm-up (`background.warmup_frames`): it
    /// learnt from this frame but reported no foreground, so the obstacle output holds only
    /// colour-filtered obstacles. Treat such frames as "scene unknown". Always false in
    /// `hsv` mode.
    pub warming_up: bool,
}

/// Why [`Segmenter::new`] failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SegmenterBuildError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] SegmentationConfigError),
    /// The image size is empty or too large.
    #[error("image size {width}x{height} must be 1..={MAX_SIDE_PX} on each side")]
    Size {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// OpenCV could not allocate a buffer or create the background model.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Why [`Segmenter::apply_config`] refused a configuration; the running one stays.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigApplyError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] SegmentationConfigError),
    /// OpenCV could not build a kernel or the background model.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Why [`Segmenter::step`] failed; the outputs are then unspecified.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentError {
    /// The `depth`, `color`, `obstacles` or `workpieces` buffer does not have the image's
    /// size.
    #[error(transparent)]
    BufferSize(#[from] BufferSizeError),
    /// The camera's image size is not the segmenter's.
    #[error(
        "camera image is {got_width}x{got_height}, the segmenter was built for {width}x{height}"
    )]
    CameraSize {
        /// The camera's width, px.
        got_width: u32,
        /// The camera's height, px.
        got_height: u32,
        /// The segmenter's width, px.
        width: u32,
        /// The segmenter's height, px.
        height: u32,
    },
    /// The configuration needs the colour image and the input has none.
    #[error("{key} needs the colour image, the input has none")]
    ColorMissing {
        /// The key that needs it: `segmentation.mode` or `segmentation.hsv.workpiece`.
        key: &'static str,
    },
    /// The robot could not be rendered.
    #[error("robot render: {0}")]
    Render(#[from] RenderError),
    /// An OpenCV call failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// The segmentation stage (thesis 5.2.1, 7.2.3). Build once per image size with
/// [`Segmenter::new`], then call [`Segmenter::step`] on every frame.
///
/// Per frame:
///
/// 1. **Robot filter.** The robot's shapes, inflated by `robot.margin_m`, are rendered
///    with [`Renderer`] into a depth image and eroded (grey-level minimum, i.e. the mask
///    dilated by `robot.dilate_px`, each pixel taking the nearest robot surface around
///    it). A pixel is robot when it lies inside that mask **and** its measured depth is
///    not in front of the rendered surface by more than `margin_m`. This departs from the
///    thesis's pure URDF mask (7.2.3, Fig. 7.18), which erases everything within the
///    robot's silhouette: here a person between the camera and the robot stays an
///    obstacle. A surface less than about 2·`margin_m` in front of the true robot surface
///    still counts as robot.
/// 2. **Colour** (`hsv` modes): BGR → HSV, `hsv.lower..=hsv.upper` are operator pixels
///    (the thesis's simulation filter for the green sphere); `hsv.workpiece`, if set,
///    marks workpiece pixels in every mode.
/// 3. **Background** (`background` modes): a MOG2 model of the depth image (Fig. 7.19 uses
///    the colour image; depth works without colour and does not confuse a person with a
///    same-coloured background). Robot and unmeasured pixels are fed to the model with
///    their last seen value, so the robot never enters the background. Its foreground is
///    split by a per-pixel frame buffer: a pixel is static once its depth has stayed
///    within `background.static_tolerance_m` of where it first appeared for
///    `background.static_frames` frames; a foreground region (8-connected) with at least
///    75 % static pixels is a workpiece, any other is an obstacle. A person who stands
///    still that long therefore becomes a workpiece, and a workpiece is absorbed into the
///    background after about 0.105·`history` frames (then it is scene): the inherent limits of
///    the thesis's buffer filter, and the reason `hsv` is the default.
/// 4. **Cleaning.** Each mask is opened with a (2·`open_px` + 1)² square and its
///    8-connected regions smaller than `min_area_px` are dropped.
/// 5. The outputs get the input depth where the final masks are set, 0 elsewhere.
///
/// Allocation: [`Segmenter::new`] allocates every buffer. `step` allocates nothing itself
/// except when the camera differs from the previous frame's (the renderer is rebuilt: on
/// the first frame and after a camera change) or the robot has more shapes than any frame
/// before; the OpenCV calls allocate small headers and scratch space internally.
pub struct Segmenter {
    config: SegmentationConfig,
    width: u32,
    height: u32,
    renderer: Option<Renderer>,
    inflated: Vec<SceneObject>,
    robot_kernel: Mat,
    open_kernel: Mat,
    border: Scalar,
    /// Rendered inflated robot depth (CV_16U, 0 = none); within `robot_roi` 0 is replaced
    /// by `u16::MAX`.
    robot_depth: Mat,
    /// `robot_depth` eroded: the nearest robot surface around each pixel (CV_16U).
    /// Computed within `robot_roi` only; `u16::MAX` (no robot) everywhere else.
    robot_near: Mat,
    /// The rendered robot's bounding box grown by `robot.dilate_px` (clipped to the image):
    /// outside it no pixel is within the dilation of a robot pixel. `None`: no robot pixel.
    robot_roi: Option<Roi>,
    /// Operator-colour, workpiece-colour and foreground masks (CV_8U, 0/255).
    operator_mask: Mat,
    workpiece_color_mask: Mat,
    foreground: Mat,
    /// Erosion output of the opening; all 0 between [`Segmenter::clean`] calls.
    scratch: Mat,
    /// Connected-component labels (CV_32S).
    labels: Mat,
    /// Per label: area, static pixels and the mask value it gets (sized for the largest
    /// possible label count).
    area: Vec<u32>,
    static_area: Vec<u32>,
    label_value: Vec<u8>,
    background: BackgroundModel,
}

/// The MOG2 model and the per-pixel frame buffer.
struct BackgroundModel {
    mog2: Ptr<BackgroundSubtractorMOG2>,
    /// The model's input, cm (CV_32F).
    fed: Mat,
    /// Depth where each pixel's current static run started.
    anchor: Vec<u16>,
    /// Frames of the current static run (0 = not foreground).
    run: Vec<u16>,
    /// Frames learnt since the model was created.
    frames: u32,
}

impl BackgroundModel {
    fn new(config: &SegmentationConfig, width: u32, height: u32) -> opencv::Result<Self> {
        let b = &config.background;
        let mut mog2 =
            video::create_background_subtractor_mog2(b.history as i32, b.var_threshold, false)?;
        mog2.set_detect_shadows(false)?;
        mog2.set_var_min(MODEL_VAR_MIN)?;
        mog2.set_var_init(MODEL_VAR_INIT)?;
        let n = width as usize * height as usize;
        Ok(Self {
            mog2,
            fed: zeros(width, height, core::CV_32F)?,
            anchor: vec![0; n],
            run: vec![0; n],
            frames: 0,
        })
    }
}

fn zeros(width: u32, height: u32, typ: i32) -> opencv::Result<Mat> {
    Mat::new_rows_cols_with_default(height as i32, width as i32, typ, Scalar::all(0.0))
}

fn square_kernel(radius_px: u32) -> opencv::Result<Mat> {
    let side = 2 * radius_px as i32 + 1;
    imgproc::get_structuring_element(
        imgproc::MORPH_RECT,
        Size::new(side, side),
        Point::new(-1, -1),
    )
}

/// `shape` grown by `margin_m` on every side.
fn inflate(object: &SceneObject, margin_m: f64) -> SceneObject {
    let mut out = *object;
    match &mut out.shape {
        Shape::Sphere(s) => s.radius += margin_m,
        Shape::Capsule(c) => c.radius += margin_m,
        Shape::Box(b) => b.size.iter_mut().for_each(|s| *s += 2.0 * margin_m),
    }
    out
}

impl Segmenter {
    /// Validates `config` and allocates every buffer for `width`×`height` images.
    ///
    /// # Errors
    /// [`SegmenterBuildError`] for an invalid configuration or size, or when OpenCV fails.
    pub fn new(
        config: &SegmentationConfig,
        width: u32,
        height: u32,
    ) -> Result<Self, SegmenterBuildError> {
        config.validate()?;
        if width == 0 || height == 0 || width > MAX_SIDE_PX || height > MAX_SIDE_PX {
            return Err(SegmenterBuildError::Size { width, height });
        }
        // 8-connected regions are at most one per 2×2 block, plus the background label.
        let max_labels = width.div_ceil(2) as usize * height.div_ceil(2) as usize + 1;
        let z8 = || zeros(width, height, core::CV_8U);
        Ok(Self {
            config: *config,
            width,
            height,
            renderer: None,
            inflated: Vec::with_capacity(64),
            robot_kernel: square_kernel(config.robot.dilate_px)?,
            open_kernel: square_kernel(config.open_px)?,
            border: imgproc::morphology_default_border_value()?,
            robot_depth: zeros(width, height, core::CV_16U)?,
            robot_near: Mat::new_rows_cols_with_default(
                height as i32,
                width as i32,
                core::CV_16U,
                Scalar::all(f64::from(u16::MAX)),
            )?,
            robot_roi: None,
            operator_mask: z8()?,
            workpiece_color_mask: z8()?,
            foreground: z8()?,
            scratch: z8()?,
            labels: zeros(width, height, core::CV_32S)?,
            area: vec![0; max_labels],
            static_area: vec![0; max_labels],
            label_value: vec![0; max_labels],
            background: BackgroundModel::new(config, width, height)?,
        })
    }

    /// The running configuration.
    #[must_use]
    pub fn config(&self) -> &SegmentationConfig {
        &self.config
    }

    /// Image width, px.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height, px.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Applies a new configuration between frames (live retuning). Thresholds, ranges and
    /// margins take effect on the next frame; new kernel radii rebuild the kernels; MOG2's
    /// history and threshold are updated in place. Switching from `hsv` to a mode with the
    /// background model restarts the model and its warm-up.
    ///
    /// # Errors
    /// [`ConfigApplyError`]; the running configuration then stays.
    pub fn apply_config(&mut self, config: &SegmentationConfig) -> Result<(), ConfigApplyError> {
        config.validate()?;
        let robot_kernel = if config.robot.dilate_px == self.config.robot.dilate_px {
            None
        } else {
            Some(square_kernel(config.robot.dilate_px)?)
        };
        let open_kernel = if config.open_px == self.config.open_px {
            None
        } else {
            Some(square_kernel(config.open_px)?)
        };
        let restart = config.mode.uses_background() && !self.config.mode.uses_background();
        if restart {
            self.background = BackgroundModel::new(config, self.width, self.height)?;
        } else {
            let mog2 = &mut self.background.mog2;
            mog2.set_history(config.background.history as i32)?;
            mog2.set_var_threshold(config.background.var_threshold)?;
        }
        if let Some(k) = robot_kernel {
            self.robot_kernel = k;
        }
        if let Some(k) = open_kernel {
            self.open_kernel = k;
        }
        self.config = *config;
        Ok(())
    }

    fn check(&self, input: &SegmentInput<'_>, out: &SegmentOutput<'_>) -> Result<(), SegmentError> {
        let (width, height) = (self.width, self.height);
        let i = input.camera.intrinsics();
        if (i.width, i.height) != (width, height) {
            return Err(SegmentError::CameraSize {
                got_width: i.width,
                got_height: i.height,
                width,
                height,
            });
        }
        let size =
            |buffer, len, channels| BufferSizeError::check(buffer, len, channels, width, height);
        size("depth", input.depth.len(), 1)?;
        size("obstacles", out.obstacles.len(), 1)?;
        size("workpieces", out.workpieces.len(), 1)?;
        match input.color {
            Some(c) => size("color", c.len(), 3)?,
            None if self.config.mode.uses_hsv() => {
                return Err(SegmentError::ColorMissing {
                    key: "segmentation.mode",
                })
            }
            None if self.config.hsv.workpiece.is_some() => {
                return Err(SegmentError::ColorMissing {
                    key: "segmentation.hsv.workpiece",
                })
            }
            None => {}
        }
        Ok(())
    }

    /// Segments one frame into `out` (see [`Segmenter`] for the algorithm).
    ///
    /// # Errors
    /// [`SegmentError`] when a buffer or the camera does not match the segmenter's size,
    /// the colour image is needed but missing, or OpenCV fails. Size errors are reported
    /// before anything is written.
    pub fn step(
        &mut self,
        input: &SegmentInput<'_>,
        out: &mut SegmentOutput<'_>,
    ) -> Result<SegmentReport, SegmentError> {
        self.check(input, out)?;
        let camera = input.camera;
        let scale_m = camera.depth_scale_m();
        let margin_units = (self.config.robot.margin_m / scale_m).round().min(65535.0) as u32;
        let n = self.width as usize * self.height as usize;

        self.robot_filter(input)?;

        let mode = self.config.mode;
        let workpiece_range = self.config.hsv.workpiece;
        let (use_op, use_wc, use_bg) = (
            mode.uses_hsv(),
            workpiece_range.is_some(),
            mode.uses_background(),
        );
        let depth = &input.depth[..n];
        let robot_near = &self.robot_near.data_typed::<u16>()?[..n];

        // Per-pixel cues. Masks are 0/255; robot and unmeasured pixels are cleared.
        let warming_up = if use_bg {
            let bg = &mut self.background;
            let to_model = (scale_m * MODEL_UNITS_PER_M) as f32;
            // Robot and unmeasured pixels keep their last value: the robot never becomes
            // background, and revealed background is already known.
            for ((&d, &near), fed) in depth
                .iter()
                .zip(robot_near)
                .zip(bg.fed.data_typed_mut::<f32>()?)
            {
                if d != 0 && !is_robot(d, near, margin_units) {
                    *fed = f32::from(d) * to_model;
                }
            }
            let b = &self.config.background;
            let warming_up = bg.frames < b.warmup_frames;
            // Automatic rate: OpenCV's fast start (1 / min(2·frames, history)) during the
            // warm-up, 1 / history after it, so a new static object takes about
            // −ln(0.9)·history frames to become background, not a few.
            let rate = if b.learning_rate >= 0.0 {
                b.learning_rate
            } else if warming_up {
                -1.0
            } else {
                1.0 / f64::from(b.history)
            };
            BackgroundSubtractorMOG2Trait::apply(
                &mut bg.mog2,
                &bg.fed,
                &mut self.foreground,
                rate,
            )?;
            bg.frames = bg.frames.saturating_add(1);
            warming_up
        } else {
            false
        };
        let pixels = CuePixels {
            depth,
            robot_near,
            robot_rows: self.robot_roi.map_or(0..0, |r| {
                r.y0 * self.width as usize..r.y1 * self.width as usize
            }),
            // `check` guarantees the colour image whenever a colour range is used; it is
            // only read then.
            color: input.color.unwrap_or_default(),
            operator: &mut self.operator_mask.data_typed_mut::<u8>()?[..n],
            workpiece: &mut self.workpiece_color_mask.data_typed_mut::<u8>()?[..n],
            foreground: &mut self.foreground.data_typed_mut::<u8>()?[..n],
            run: &mut self.background.run[..n],
            anchor: &mut self.background.anchor[..n],
        };
        let colour = ColourTest::new(self.config.hsv.operator(), workpiece_range);
        let tolerance = (self.config.background.static_tolerance_m / scale_m).round() as i32;
        let robot_px = specialise!(
            cues,
            (use_op, use_wc, use_bg),
            (pixels, colour, margin_units, tolerance, warming_up)
        );

        // Cleaning, then the static/moving decision per foreground region. Each cue's mask
        // is 0 outside the rectangle `clean` returns.
        let open = self.config.open_px > 0;
        let min_area = self.config.min_area_px;
        let static_frames = self
            .config
            .background
            .static_frames
            .min(u32::from(u16::MAX)) as u16;
        let use_fg = use_bg && !warming_up;
        let op_roi = if use_op {
            self.clean(Cue::Operator, open, min_area, None)?
        } else {
            None
        };
        let wc_roi = if use_wc {
            self.clean(Cue::WorkpieceColor, open, min_area, None)?
        } else {
            None
        };
        let fg_roi = if use_fg {
            self.clean(Cue::Foreground, open, min_area, Some(static_frames))?
        } else {
            None
        };

        // Outputs: 255 in `foreground` = moving region, 128 = static region. Rows outside
        // every used mask's rectangle hold neither.
        let w = self.width as usize;
        let (y0, y1) = [op_roi, wc_roi, fg_roi]
            .into_iter()
            .flatten()
            .map(|r| (r.y0, r.y1))
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
            .unwrap_or((0, 0));
        let (obstacles, workpieces) = (&mut out.obstacles[..n], &mut out.workpieces[..n]);
        for o in [&mut *obstacles, &mut *workpieces] {
            o[..y0 * w].fill(0);
            o[y1 * w..].fill(0);
        }
        let rows = y0 * w..y1 * w;
        let pixels = OutputPixels {
            depth: &depth[rows.clone()],
            operator: &self.operator_mask.data_typed::<u8>()?[rows.clone()],
            workpiece: &self.workpiece_color_mask.data_typed::<u8>()?[rows.clone()],
            foreground: &self.foreground.data_typed::<u8>()?[rows.clone()],
            obstacles: &mut obstacles[rows.clone()],
            workpieces: &mut workpieces[rows],
        };
        let (obstacle_px, workpiece_px) = specialise!(outputs, (use_op, use_wc, use_fg), (pixels));
        Ok(SegmentReport {
            obstacle_px,
            workpiece_px,
            robot_px,
            warming_up,
        })
    }

    /// Renders the inflated robot and erodes it into `robot_near`, within `robot_roi`.
    fn robot_filter(&mut self, input: &SegmentInput<'_>) -> Result<(), SegmentError> {
        let camera = input.camera;
        if self.renderer.as_ref().is_some_and(|r| r.camera() != camera) {
            self.renderer = None;
        }
        let renderer = self.renderer.get_or_insert_with(|| Renderer::new(camera));
        let margin_m = self.config.robot.margin_m;
        self.inflated.clear();
        self.inflated
            .extend(input.robot.iter().map(|o| inflate(o, margin_m)));
        let (w, h) = (self.width as usize, self.height as usize);
        let depth = self.robot_depth.data_typed_mut::<u16>()?;
        renderer.render(&self.inflated, RenderTarget::depth(depth))?;

        // The last frame's erosion back to "no robot".
        if let Some(roi) = self.robot_roi.take() {
            let near = self.robot_near.data_typed_mut::<u16>()?;
            for row in roi.rows(w) {
                near[row].fill(u16::MAX);
            }
        }
        let Some(drawn) = bounds(depth, w) else {
            return Ok(());
        };
        // Outside `roi` the erosion is u16::MAX: every pixel within `dilate_px` of one there
        // is unrendered. Inside, it is the erosion of the whole image: the isolated border
        // (u16::MAX beyond the ROI) is what the image holds there once 0 reads u16::MAX.
        let roi = drawn.grow(self.config.robot.dilate_px as usize, w, h);
        for row in roi.rows(w) {
            // Without a branch, so it vectorises.
            for d in &mut depth[row] {
                *d = if *d == 0 { u16::MAX } else { *d };
            }
        }
        self.robot_roi = Some(roi);
        let src = Mat::roi(&self.robot_depth, roi.rect())?;
        let mut dst = Mat::roi_mut(&mut self.robot_near, roi.rect())?;
        imgproc::erode(
            &src,
            &mut dst,
            &self.robot_kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT | core::BORDER_ISOLATED,
            self.border,
        )?;
        Ok(())
    }

    /// Opens the cue's mask and drops its small regions; for the foreground, marks each
    /// kept region 255 (moving) or 128 (static) by its share of pixels whose static run
    /// reached `static_frames`. Returns the rectangle outside which the mask is 0 (`None`:
    /// all 0).
    ///
    /// Works on the bounding box of the mask's set pixels only, with the same result as on
    /// the whole image: OpenCV's (non-isolated) erosion and dilation of a ROI read the
    /// image around it, where the mask, its erosion and so `scratch` are 0; the opening
    /// lies within the mask, and so does every region.
    fn clean(
        &mut self,
        cue: Cue,
        open: bool,
        min_area: u32,
        static_frames: Option<u16>,
    ) -> Result<Option<Roi>, SegmentError> {
        let w = self.width as usize;
        let mask = match cue {
            Cue::Operator => &mut self.operator_mask,
            Cue::WorkpieceColor => &mut self.workpiece_color_mask,
            Cue::Foreground => &mut self.foreground,
        };
        let Some(roi) = bounds(mask.data_typed::<u8>()?, w) else {
            return Ok(None);
        };
        let rect = roi.rect();
        if open {
            let anchor = Point::new(-1, -1);
            let (kernel, border) = (&self.open_kernel, self.border);
            let opened = (|| {
                imgproc::erode(
                    &Mat::roi(&*mask, rect)?,
                    &mut Mat::roi_mut(&mut self.scratch, rect)?,
                    kernel,
                    anchor,
                    1,
                    core::BORDER_CONSTANT,
                    border,
                )?;
                imgproc::dilate(
                    &Mat::roi(&self.scratch, rect)?,
                    &mut Mat::roi_mut(&mut *mask, rect)?,
                    kernel,
                    anchor,
                    1,
                    core::BORDER_CONSTANT,
                    border,
                )
            })();
            // Back to all 0, even after an error.
            let scratch = self.scratch.data_typed_mut::<u8>()?;
            for row in roi.rows(w) {
                scratch[row].fill(0);
            }
            opened?;
        }
        if min_area <= 1 && static_frames.is_none() {
            return Ok(Some(roi));
        }
        let count = imgproc::connected_components(
            &Mat::roi(&*mask, rect)?,
            &mut Mat::roi_mut(&mut self.labels, rect)?,
            8,
            core::CV_32S,
        )?;
        let count = count.max(0) as usize;
        let labels = self.labels.data_typed::<i32>()?;
        let area = &mut self.area[..count];
        let static_area = &mut self.static_area[..count];
        area.fill(0);
        static_area.fill(0);
        // Label 0 is the mask's 0 pixels; its counts are not used.
        let runs = &self.background.run;
        for row in roi.rows(w) {
            let labels = &labels[row.clone()];
            if let Some(frames) = static_frames {
                for (&l, &run) in labels.iter().zip(&runs[row]) {
                    area[l as usize] += 1;
                    static_area[l as usize] += u32::from(run >= frames);
                }
            } else {
                // Labels come in runs: one addition per run, one test per block within
                // a run.
                let mut current = labels[0];
                let mut length = 0;
                let blocks = labels.chunks_exact(BLOCK);
                let tail = blocks.remainder();
                for block in blocks {
                    if block.iter().fold(0, |a, &l| a | (l ^ current)) == 0 {
                        length += BLOCK as u32;
                        continue;
                    }
                    for &l in block {
                        if l != current {
                            area[current as usize] += length;
                            (current, length) = (l, 0);
                        }
                        length += 1;
                    }
                }
                for &l in tail {
                    if l != current {
                        area[current as usize] += length;
                        (current, length) = (l, 0);
                    }
                    length += 1;
                }
                area[current as usize] += length;
            }
        }
        let value = &mut self.label_value[..count];
        for ((v, &a), &st) in value.iter_mut().zip(&*area).zip(&*static_area) {
            *v = if a < min_area {
                0
            } else if static_frames.is_some() && f64::from(st) >= STATIC_SHARE * f64::from(a) {
                128
            } else {
                255
            };
        }
        value[0] = 0;
        // The opened mask is 255 exactly where the label is not 0: only other values, and
        // only blocks with a region, change it.
        if value[1..].iter().all(|&v| v == 255) {
            return Ok(Some(roi));
        }
        let mask = mask.data_typed_mut::<u8>()?;
        for row in roi.rows(w) {
            let pixels = mask[row.clone()].chunks_mut(BLOCK);
            for (p, l) in pixels.zip(labels[row].chunks(BLOCK)) {
                if l.iter().fold(0, |a, &l| a | l) == 0 {
                    continue;
                }
                for (p, &l) in p.iter_mut().zip(l) {
                    *p = value[l as usize];
                }
            }
        }
        Ok(Some(roi))
    }
}

/// The per-pixel inputs and outputs of [`cues`], `width·height` each (`color` 3 bytes per
/// pixel, or empty when no colour range is used).
struct CuePixels<'a> {
    depth: &'a [u16],
    robot_near: &'a [u16],
    /// The pixels of the rows where `robot_near` may be below `u16::MAX`.
    robot_rows: std::ops::Range<usize>,
    color: &'a [u8],
    operator: &'a mut [u8],
    workpiece: &'a mut [u8],
    foreground: &'a mut [u8],
    run: &'a mut [u16],
    anchor: &'a mut [u16],
}

/// Pixels per block of [`cues`]: a block of one colour is classified once.
const BLOCK: usize = 16;

/// The per-pixel cues, for the cues used (`OP` operator colour, `WC` workpiece colour,
/// `BG` background model; the masks of unused cues are left alone): robot and unmeasured
/// pixels are cleared from every mask, operator pixels from the others; `foreground`
/// (MOG2's output on entry) updates the static runs and is cleared during the warm-up.
/// Returns the robot pixels.
///
/// Works in blocks of [`BLOCK`] pixels. A block whose pixels all have one colour (most
/// blocks of a rendered image) classifies it once; if that colour is in no range and the
/// background model is off, the block only clears its colour masks and counts its robot
/// pixels. Any other block classifies pixel by pixel.
fn cues<const OP: bool, const WC: bool, const BG: bool>(
    mut px: CuePixels<'_>,
    mut colour: ColourTest,
    margin_units: u32,
    tolerance: i32,
    warming_up: bool,
) -> u32 {
    let n = px.depth.len();
    let rule = CueRule {
        margin_units,
        tolerance,
        warming_up,
    };
    // Whole blocks have a constant length, so their loops can be unrolled.
    let whole = n - n % BLOCK;
    let mut robot_px = 0u32;
    for start in (0..whole).step_by(BLOCK) {
        robot_px += cue_range::<OP, WC, BG>(&mut px, &mut colour, rule, start..start + BLOCK);
    }
    if whole < n {
        robot_px += cue_range::<OP, WC, BG>(&mut px, &mut colour, rule, whole..n);
    }
    robot_px
}

/// [`cues`] on the pixels `at` (at most a few blocks' worth for the fast path to apply).
#[inline(always)]
fn cue_range<const OP: bool, const WC: bool, const BG: bool>(
    px: &mut CuePixels<'_>,
    colour: &mut ColourTest,
    rule: CueRule,
    at: std::ops::Range<usize>,
) -> u32 {
    let rows = &px.robot_rows;
    let block = CueBlock {
        depth: &px.depth[at.clone()],
        robot_near: &px.robot_near[at.clone()],
        robot: at.start < rows.end && rows.start < at.end,
        operator: &mut px.operator[at.clone()],
        workpiece: &mut px.workpiece[at.clone()],
        foreground: &mut px.foreground[at.clone()],
        run: &mut px.run[at.clone()],
        anchor: &mut px.anchor[at.clone()],
    };
    if OP || WC {
        let bgr = &px.color[3 * at.start..3 * at.end];
        if one_colour(bgr) {
            let bits = colour.classify(&bgr[..3]);
            if bits == 0 && !BG {
                // In no range (most blocks): the colour masks are 0 whatever the depth.
                if OP {
                    block.operator.fill(0);
                }
                if WC {
                    block.workpiece.fill(0);
                }
                return if block.robot {
                    robot_pixels(block.depth, block.robot_near, rule.margin_units)
                } else {
                    0
                };
            }
            cue_block::<OP, WC, BG>(block, rule, |_| bits)
        } else {
            cue_block::<OP, WC, BG>(block, rule, |j| colour.classify(&bgr[3 * j..3 * j + 3]))
        }
    } else {
        cue_block::<OP, WC, BG>(block, rule, |_| 0)
    }
}

/// The pixels of a block that [`is_robot`] tells are robot.
#[inline(always)]
fn robot_pixels(depth: &[u16], robot_near: &[u16], margin_units: u32) -> u32 {
    depth
        .iter()
        .zip(robot_near)
        .map(|(&d, &near)| u32::from(is_robot(d, near, margin_units)))
        .sum()
}

/// Whether the BGR pixels `bgr` all have one colour (each equals the one before it).
#[inline(always)]
fn one_colour(bgr: &[u8]) -> bool {
    bgr[3..].iter().zip(bgr).fold(0, |a, (x, y)| a | (x ^ y)) == 0
}

/// One block of [`cues`]' pixels, of equal length.
struct CueBlock<'a> {
    depth: &'a [u16],
    robot_near: &'a [u16],
    /// Whether the block meets the rows where `robot_near` may be below `u16::MAX`.
    robot: bool,
    operator: &'a mut [u8],
    workpiece: &'a mut [u8],
    foreground: &'a mut [u8],
    run: &'a mut [u16],
    anchor: &'a mut [u16],
}

/// The per-frame constants of [`cues`].
#[derive(Clone, Copy)]
struct CueRule {
    margin_units: u32,
    tolerance: i32,
    warming_up: bool,
}

/// [`cues`] on one block; `classify(j)` gives the [`ColourTest::classify`] bits of pixel
/// `j`, asked only for measured, non-robot pixels. Returns the block's robot pixels.
#[inline(always)]
fn cue_block<const OP: bool, const WC: bool, const BG: bool>(
    px: CueBlock<'_>,
    rule: CueRule,
    mut classify: impl FnMut(usize) -> u8,
) -> u32 {
    let n = px.depth.len();
    let near = &px.robot_near[..n];
    let (op, wc, fg) = (
        &mut px.operator[..n],
        &mut px.workpiece[..n],
        &mut px.foreground[..n],
    );
    let (run, anchor) = (&mut px.run[..n], &mut px.anchor[..n]);
    let mut robot_px = 0u32;
    for (i, &d) in px.depth.iter().enumerate() {
        let robot = px.robot && is_robot(d, near[i], rule.margin_units);
        robot_px += u32::from(robot);
        let valid = d != 0 && !robot;
        // The colour of a pixel that is no cue's candidate does not matter.
        let in_range = if (OP || WC) && valid { classify(i) } else { 0 };
        let operator = OP && in_range & IN_OPERATOR != 0;
        if OP {
            op[i] = if operator { 255 } else { 0 };
        }
        if WC {
            wc[i] = if !operator && in_range & IN_WORKPIECE != 0 {
                255
            } else {
                0
            };
        }
        if BG {
            // A static run goes on while the depth stays within `tolerance` of where it
            // started, restarts elsewhere, ends off the foreground.
            let foreground = valid && !operator && fg[i] != 0;
            let goes_on = foreground
                && run[i] > 0
                && (i32::from(d) - i32::from(anchor[i])).abs() <= rule.tolerance;
            anchor[i] = if foreground && !goes_on { d } else { anchor[i] };
            run[i] = if goes_on {
                run[i].saturating_add(1)
            } else {
                u16::from(foreground)
            };
            fg[i] = if foreground && !rule.warming_up {
                255
            } else {
                0
            };
        }
    }
    robot_px
}

/// The per-pixel inputs and outputs of [`outputs`], of equal length.
struct OutputPixels<'a> {
    depth: &'a [u16],
    operator: &'a [u8],
    workpiece: &'a [u8],
    foreground: &'a [u8],
    obstacles: &'a mut [u16],
    workpieces: &'a mut [u16],
}

/// The outputs from the cleaned masks of the cues used (`OP` operator colour, `WC`
/// workpiece colour, `FG` foreground: 255 moving, 128 static); returns the non-zero
/// obstacle and workpiece pixels.
fn outputs<const OP: bool, const WC: bool, const FG: bool>(px: OutputPixels<'_>) -> (u32, u32) {
    let n = px.depth.len();
    let (op, wc, fg) = (&px.operator[..n], &px.workpiece[..n], &px.foreground[..n]);
    let (obstacles, workpieces) = (&mut px.obstacles[..n], &mut px.workpieces[..n]);
    let (mut obstacle_px, mut workpiece_px) = (0u32, 0u32);
    for (i, &d) in px.depth.iter().enumerate() {
        let f = if FG { fg[i] } else { 0 };
        let obstacle = (OP && op[i] != 0) | (f == 255);
        let workpiece = !obstacle & ((WC && wc[i] != 0) | (f == 128));
        obstacles[i] = if obstacle { d } else { 0 };
        workpieces[i] = if workpiece { d } else { 0 };
        obstacle_px += u32::from(obstacle & (d != 0));
        workpiece_px += u32::from(workpiece & (d != 0));
    }
    (obstacle_px, workpiece_px)
}

/// A measured pixel inside the dilated robot mask that is not in front of the rendered
/// (inflated) robot surface by more than the margin.
#[inline]
fn is_robot(depth: u16, robot_near: u16, margin_units: u32) -> bool {
    depth != 0 && robot_near != u16::MAX && u32::from(depth) + margin_units >= u32::from(robot_near)
}

/// The masks [`Segmenter::clean`] works on.
#[derive(Clone, Copy)]
enum Cue {
    Operator,
    WorkpieceColor,
    Foreground,
}

/// A pixel rectangle, columns `x0..x1`, rows `y0..y1` (non-empty).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Roi {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Roi {
    /// Grown by `by` on every side, clipped to a `w`×`h` image.
    fn grow(self, by: usize, w: usize, h: usize) -> Self {
        Self {
            x0: self.x0.saturating_sub(by),
            y0: self.y0.saturating_sub(by),
            x1: (self.x1 + by).min(w),
            y1: (self.y1 + by).min(h),
        }
    }

    /// As an OpenCV rectangle (the image is at most [`MAX_SIDE_PX`] on a side).
    fn rect(self) -> Rect {
        Rect::new(
            self.x0 as i32,
            self.y0 as i32,
            (self.x1 - self.x0) as i32,
            (self.y1 - self.y0) as i32,
        )
    }

    /// The index range of each of its rows in a row-major image `w` pixels wide.
    fn rows(self, w: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
        (self.y0..self.y1).map(move |y| y * w + self.x0..y * w + self.x1)
    }
}

/// The bounding box of the non-zero pixels of a row-major image `w` pixels wide.
fn bounds<T>(pixels: &[T], w: usize) -> Option<Roi>
where
    T: Copy + Default + PartialEq + std::ops::BitOr<Output = T>,
{
    let mut out: Option<Roi> = None;
    for (y, row) in pixels.chunks_exact(w).enumerate() {
        // Most rows are empty.
        if !any_set(row) {
            continue;
        }
        // Starts empty; only the columns outside the box so far can widen it.
        let r = out.get_or_insert(Roi {
            x0: w,
            y0: y,
            x1: 0,
            y1: y,
        });
        r.y1 = y + 1;
        if let Some(x) = first_set(&row[..r.x0]) {
            r.x0 = x;
        }
        if let Some(x) = last_set(&row[r.x1..]) {
            r.x1 += x + 1;
        }
    }
    out
}

/// Whether any pixel is non-zero; branch-free, so it vectorises.
#[inline]
fn any_set<T>(pixels: &[T]) -> bool
where
    T: Copy + Default + PartialEq + std::ops::BitOr<Output = T>,
{
    pixels.iter().fold(T::default(), |a, &p| a | p) != T::default()
}

/// The first non-zero pixel of `row`, skipping whole zero blocks of [`BLOCK`] pixels.
fn first_set<T>(row: &[T]) -> Option<usize>
where
    T: Copy + Default + PartialEq + std::ops::BitOr<Output = T>,
{
    let mut blocks = row.chunks_exact(BLOCK);
    let tail = row.len() - blocks.remainder().len();
    let from = blocks.position(any_set).map_or(tail, |k| k * BLOCK);
    let x = row[from..].iter().position(|&p| p != T::default())?;
    Some(from + x)
}

/// The last non-zero pixel of `row`, skipping whole zero blocks of [`BLOCK`] pixels.
fn last_set<T>(row: &[T]) -> Option<usize>
where
    T: Copy + Default + PartialEq + std::ops::BitOr<Output = T>,
{
    let mut blocks = row.rchunks_exact(BLOCK);
    let head = blocks.remainder().len();
    let to = blocks
        .position(any_set)
        .map_or(head, |k| row.len() - k * BLOCK);
    row[..to].iter().rposition(|&p| p != T::default())
}

/// [`ColourTest::classify`] bits.
const IN_OPERATOR: u8 = 1;
const IN_WORKPIECE: u8 = 2;

/// The HSV range tests of one frame, with the last colour's answer kept (neighbouring
/// pixels often share a colour).
struct ColourTest {
    operator: HsvRange,
    workpiece: Option<HsvRange>,
    /// The last colour as `b | g << 8 | r << 16` (`u32::MAX`: none yet) and its bits.
    last: u32,
    last_bits: u8,
}

impl ColourTest {
    fn new(operator: HsvRange, workpiece: Option<HsvRange>) -> Self {
        Self {
            operator,
            workpiece,
            last: u32::MAX,
            last_bits: 0,
        }
    }

    /// [`IN_OPERATOR`] | [`IN_WORKPIECE`] for the ranges the BGR pixel `bgr` lies in, as
    /// `cv::inRange` on `cv::cvtColor(.., COLOR_BGR2HSV)` would tell (the bounds are
    /// validated integers within the channels' ranges, so `inRange` is `lower ≤ x ≤ upper`).
    #[inline(always)]
    fn classify(&mut self, bgr: &[u8]) -> u8 {
        let key = u32::from(bgr[0]) | u32::from(bgr[1]) << 8 | u32::from(bgr[2]) << 16;
        if key != self.last {
            self.last = key;
            self.last_bits = self.test(bgr[0], bgr[1], bgr[2]);
        }
        self.last_bits
    }

    #[inline(never)]
    fn test(&self, b: u8, g: u8, r: u8) -> u8 {
        let hsv = bgr_to_hsv(b, g, r);
        let inside = |r: &HsvRange| (0..3).all(|c| (r.lower[c]..=r.upper[c]).contains(&hsv[c]));
        (u8::from(inside(&self.operator)) * IN_OPERATOR)
            | (u8::from(self.workpiece.as_ref().is_some_and(inside)) * IN_WORKPIECE)
    }
}

/// Fixed-point fraction bits of OpenCV's 8-bit BGR → HSV conversion.
const HSV_SHIFT: u32 = 12;
/// Its reciprocal tables: `round((255 << 12) / i)` and `round((180 << 12) / (6·i))`, 0 at
/// 0. Neither quotient is ever a tie (the numerators' factors of 2 exceed any i < 256).
const SDIV: [i32; 256] = reciprocals(255 << HSV_SHIFT, 1);
const HDIV: [i32; 256] = reciprocals(180 << HSV_SHIFT, 6);

const fn reciprocals(numerator: i32, per: i32) -> [i32; 256] {
    let mut table = [0; 256];
    let mut i = 1;
    while i < 256 {
        let den = per * i as i32;
        table[i] = (2 * numerator + den) / (2 * den);
        i += 1;
    }
    table
}

/// One pixel of `cv::cvtColor(.., COLOR_BGR2HSV)` on 8-bit images (H in [0, 180)):
/// OpenCV's integer algorithm (imgproc `RGB2HSV_b`, the same in its SIMD and scalar
/// paths), so the result is bit-identical; `hsv_matches_opencv_for_every_colour` checks
/// all 2²⁴ colours.
#[inline]
fn bgr_to_hsv(b: u8, g: u8, r: u8) -> [i32; 3] {
    let (b, g, r) = (i32::from(b), i32::from(g), i32::from(r));
    let v = b.max(g).max(r);
    let diff = v - b.min(g).min(r);
    let half = 1 << (HSV_SHIFT - 1);
    let s = (diff * SDIV[v as usize] + half) >> HSV_SHIFT;
    let h = if v == r {
        g - b
    } else if v == g {
        b - r + 2 * diff
    } else {
        r - g + 4 * diff
    };
    let h = (h * HDIV[diff as usize] + half) >> HSV_SHIFT;
    let h = if h < 0 { h + 180 } else { h };
    [h.clamp(0, 255), s, v]
}

#[cfg(test)]
#[path = "../tests/common/mod.rs"]
mod common;

#[cfg(test)]
mod tests {
    //! The fast paths against the straightforward computation: OpenCV's colour conversion
    //! for every colour, and whole frames against a whole-image reference (cvtColor,
    //! inRange, erosion, opening and labelling of the full image), in every mode.

    use super::common::*;
    use super::*;
    use crate::config::Mode;
    use dapf_scene::{DepthNoise, DepthNoiseConfig, Sphere};
    use opencv::core::Vec3b;

    /// All 2²⁴ BGR colours, one per pixel of a 4096×4096 image.
    fn every_colour() -> Vec<u8> {
        (0..1u32 << 24)
            .flat_map(|c| [c as u8, (c >> 8) as u8, (c >> 16) as u8])
            .collect()
    }

    fn scalar(hsv: [i32; 3]) -> Scalar {
        Scalar::new(f64::from(hsv[0]), f64::from(hsv[1]), f64::from(hsv[2]), 0.0)
    }

    #[test]
    fn hsv_matches_opencv_for_every_colour() {
        let bgr = every_colour();
        let image = Mat::new_rows_cols_with_bytes::<Vec3b>(4096, 4096, &bgr).unwrap();
        let mut hsv = Mat::default();
        imgproc::cvt_color(&image, &mut hsv, imgproc::COLOR_BGR2HSV, 0).unwrap();
        let hsv = hsv.data_bytes().unwrap();
        for (c, (bgr, want)) in bgr.chunks_exact(3).zip(hsv.chunks_exact(3)).enumerate() {
            let got = bgr_to_hsv(bgr[0], bgr[1], bgr[2]);
            let want = [want[0], want[1], want[2]].map(i32::from);
            assert_eq!(got, want, "BGR {:06x}", c);
        }

        // And the range tests against inRange, edges included.
        let ranges = [
            SegmentationConfig::default().hsv.operator(),
            HsvRange {
                lower: [100, 150, 100],
                upper: [125, 255, 255],
            },
            HsvRange {
                lower: [0, 0, 0],
                upper: [180, 255, 255],
            },
            HsvRange {
                lower: [179, 1, 254],
                upper: [180, 255, 255],
            },
            HsvRange {
                lower: [0, 0, 0],
                upper: [0, 0, 0],
            },
        ];
        let image = Mat::new_rows_cols_with_bytes::<Vec3b>(4096, 4096, &bgr).unwrap();
        let mut hsv = Mat::default();
        imgproc::cvt_color(&image, &mut hsv, imgproc::COLOR_BGR2HSV, 0).unwrap();
        for pair in ranges.windows(2) {
            let (op, wc) = (pair[0], pair[1]);
            let (mut want_op, mut want_wc) = (Mat::default(), Mat::default());
            core::in_range(&hsv, &scalar(op.lower), &scalar(op.upper), &mut want_op).unwrap();
            core::in_range(&hsv, &scalar(wc.lower), &scalar(wc.upper), &mut want_wc).unwrap();
            let mut test = ColourTest::new(op, Some(wc));
            let pixels = bgr
                .chunks_exact(3)
                .zip(want_op.data_bytes().unwrap())
                .zip(want_wc.data_bytes().unwrap());
            for (c, ((bgr, &o), &w)) in pixels.enumerate() {
                let want = (u8::from(o != 0) * IN_OPERATOR) | (u8::from(w != 0) * IN_WORKPIECE);
                assert_eq!(
                    test.classify(bgr),
                    want,
                    "BGR {c:06x}, ranges {op:?} {wc:?}"
                );
            }
        }
    }

    /// The segmentation as first written: every step on the whole image.
    struct Reference {
        config: SegmentationConfig,
        renderer: Option<Renderer>,
        mog2: Ptr<BackgroundSubtractorMOG2>,
        fed: Mat,
        run: Vec<u16>,
        anchor: Vec<u16>,
        frames: u32,
    }

    impl Reference {
        fn new(config: &SegmentationConfig) -> Self {
            let b = &config.background;
            let mut mog2 =
                video::create_background_subtractor_mog2(b.history as i32, b.var_threshold, false)
                    .unwrap();
            mog2.set_detect_shadows(false).unwrap();
            mog2.set_var_min(MODEL_VAR_MIN).unwrap();
            mog2.set_var_init(MODEL_VAR_INIT).unwrap();
            Self {
                config: *config,
                renderer: None,
                mog2,
                fed: zeros(W as u32, H as u32, core::CV_32F).unwrap(),
                run: vec![0; N],
                anchor: vec![0; N],
                frames: 0,
            }
        }

        fn step(&mut self, input: &SegmentInput<'_>) -> (Vec<u16>, Vec<u16>, SegmentReport) {
            let c = self.config;
            let border = imgproc::morphology_default_border_value().unwrap();
            let scale_m = input.camera.depth_scale_m();
            let margin_units = (c.robot.margin_m / scale_m).round().min(65535.0) as u32;

            // Robot filter.
            let renderer = self
                .renderer
                .get_or_insert_with(|| Renderer::new(input.camera));
            let inflated: Vec<_> = input
                .robot
                .iter()
                .map(|o| inflate(o, c.robot.margin_m))
                .collect();
            let mut depth = vec![0u16; N];
            renderer
                .render(&inflated, RenderTarget::depth(&mut depth))
                .unwrap();
            for d in depth.iter_mut().filter(|d| **d == 0) {
                *d = u16::MAX;
            }
            let robot_depth = Mat::new_rows_cols_with_data(H as i32, W as i32, &depth).unwrap();
            let mut robot_near = Mat::default();
            imgproc::erode(
                &robot_depth,
                &mut robot_near,
                &square_kernel(c.robot.dilate_px).unwrap(),
                Point::new(-1, -1),
                1,
                core::BORDER_CONSTANT,
                border,
            )
            .unwrap();
            let near = robot_near.data_typed::<u16>().unwrap();

            // Colour.
            let (use_op, use_wc, use_bg) = (
                c.mode.uses_hsv(),
                c.hsv.workpiece.is_some(),
                c.mode.uses_background(),
            );
            let mut op = vec![0u8; N];
            let mut wc = vec![0u8; N];
            let mut fg = vec![0u8; N];
            if let Some(color) = input.color {
                let color =
                    Mat::new_rows_cols_with_bytes::<Vec3b>(H as i32, W as i32, color).unwrap();
                let mut hsv = Mat::default();
                imgproc::cvt_color(&color, &mut hsv, imgproc::COLOR_BGR2HSV, 0).unwrap();
                let in_range = |r: HsvRange, out: &mut [u8]| {
                    let mut m = Mat::default();
                    core::in_range(&hsv, &scalar(r.lower), &scalar(r.upper), &mut m).unwrap();
                    out.copy_from_slice(m.data_bytes().unwrap());
                };
                if use_op {
                    in_range(c.hsv.operator(), &mut op);
                }
                if let Some(r) = c.hsv.workpiece {
                    in_range(r, &mut wc);
                }
            }

            // Background.
            let warming_up = use_bg && self.frames < c.background.warmup_frames;
            if use_bg {
                let to_model = (scale_m * MODEL_UNITS_PER_M) as f32;
                for ((&d, &n), fed) in input
                    .depth
                    .iter()
                    .zip(near)
                    .zip(self.fed.data_typed_mut::<f32>().unwrap())
                {
                    if d != 0 && !is_robot(d, n, margin_units) {
                        *fed = f32::from(d) * to_model;
                    }
                }
                let b = &c.background;
                let rate = if b.learning_rate >= 0.0 {
                    b.learning_rate
                } else if warming_up {
                    -1.0
                } else {
                    1.0 / f64::from(b.history)
                };
                let mut m = Mat::default();
                BackgroundSubtractorMOG2Trait::apply(&mut self.mog2, &self.fed, &mut m, rate)
                    .unwrap();
                fg.copy_from_slice(m.data_bytes().unwrap());
                self.frames += 1;
            }

            // Per-pixel cues.
            let tolerance = (c.background.static_tolerance_m / scale_m).round() as i32;
            let mut robot_px = 0;
            for i in 0..N {
                let d = input.depth[i];
                let robot = is_robot(d, near[i], margin_units);
                robot_px += u32::from(robot);
                let valid = d != 0 && !robot;
                let operator = use_op && valid && op[i] != 0;
                op[i] = if operator { 255 } else { 0 };
                wc[i] = if use_wc && valid && !operator && wc[i] != 0 {
                    255
                } else {
                    0
                };
                let foreground = use_bg && valid && !operator && fg[i] != 0;
                if use_bg {
                    if !foreground {
                        self.run[i] = 0;
                    } else if self.run[i] > 0
                        && (i32::from(d) - i32::from(self.anchor[i])).abs() <= tolerance
                    {
                        self.run[i] = self.run[i].saturating_add(1);
                    } else {
                        self.anchor[i] = d;
                        self.run[i] = 1;
                    }
                }
                fg[i] = if foreground && !warming_up { 255 } else { 0 };
            }

            // Cleaning.
            let static_frames = c.background.static_frames.min(65535) as u16;
            let clean = |mask: &mut Vec<u8>, static_frames: Option<u16>| {
                if c.open_px > 0 {
                    let m = Mat::new_rows_cols_with_data(H as i32, W as i32, mask).unwrap();
                    let mut opened = Mat::default();
                    imgproc::morphology_ex(
                        &m,
                        &mut opened,
                        imgproc::MORPH_OPEN,
                        &square_kernel(c.open_px).unwrap(),
                        Point::new(-1, -1),
                        1,
                        core::BORDER_CONSTANT,
                        border,
                    )
                    .unwrap();
                    let opened = opened.data_bytes().unwrap().to_vec();
                    *mask = opened;
                }
                if c.min_area_px <= 1 && static_frames.is_none() {
                    return;
                }
                let m = Mat::new_rows_cols_with_data(H as i32, W as i32, mask).unwrap();
                let mut labels = Mat::default();
                let count =
                    imgproc::connected_components(&m, &mut labels, 8, core::CV_32S).unwrap();
                let labels = labels.data_typed::<i32>().unwrap().to_vec();
                let mut area = vec![0u32; count as usize];
                let mut static_area = vec![0u32; count as usize];
                for i in 0..N {
                    if mask[i] != 0 {
                        area[labels[i] as usize] += 1;
                        if static_frames.is_some_and(|f| self.run[i] >= f) {
                            static_area[labels[i] as usize] += 1;
                        }
                    }
                }
                for i in 0..N {
                    if mask[i] != 0 {
                        let l = labels[i] as usize;
                        mask[i] = if area[l] < c.min_area_px {
                            0
                        } else if static_frames.is_some()
                            && f64::from(static_area[l]) >= STATIC_SHARE * f64::from(area[l])
                        {
                            128
                        } else {
                            255
                        };
                    }
                }
            };
            if use_op {
                clean(&mut op, None);
            }
            if use_wc {
                clean(&mut wc, None);
            }
            let use_fg = use_bg && !warming_up;
            if use_fg {
                clean(&mut fg, Some(static_frames));
            }

            let mut obstacles = vec![0u16; N];
            let mut workpieces = vec![0u16; N];
            let (mut obstacle_px, mut workpiece_px) = (0, 0);
            for i in 0..N {
                let d = input.depth[i];
                let f = if use_fg { fg[i] } else { 0 };
                let obstacle = (use_op && op[i] != 0) || f == 255;
                let workpiece = !obstacle && ((use_wc && wc[i] != 0) || f == 128);
                obstacles[i] = if obstacle { d } else { 0 };
                workpieces[i] = if workpiece { d } else { 0 };
                obstacle_px += u32::from(obstacle && d != 0);
                workpiece_px += u32::from(workpiece && d != 0);
            }
            let report = SegmentReport {
                obstacle_px,
                workpiece_px,
                robot_px,
                warming_up,
            };
            (obstacles, workpieces, report)
        }
    }

    /// A sphere of `radius_m` whose centre is seen at pixel (u, v), `z_m` away.
    fn sphere_at(camera: &Camera, u: f64, v: f64, z_m: f64, radius_m: f64) -> SceneObject {
        let c = camera.to_base(&camera.backproject(u, v, z_m));
        SceneObject::new(
            Shape::Sphere(Sphere {
                center: [c.x, c.y, c.z],
                radius: radius_m,
            }),
            GREEN,
            SPHERE,
        )
    }

    /// Frame `k` of a sequence: the arm moving, the person walking, the sphere, a green
    /// ball at the image's corner, depth noise and speckles of random colour (some green);
    /// from frame 12 on a workpiece-coloured box stands still. The robot's shapes include a
    /// ball cut by the image's left edge on even frames, none on every seventh frame.
    fn frame(k: usize, camera: &Camera) -> (Frame3, Vec<SceneObject>) {
        let mut renderer = Renderer::new(camera);
        let t = k as f64;
        let q = [
            Q[0] + 0.05 * t,
            Q[1] + 0.03 * (0.7 * t).sin(),
            Q[2],
            Q[3] - 0.04 * t,
            Q[4],
            Q[5],
        ];
        let mut robot = if k % 7 == 6 {
            Vec::new()
        } else {
            robot(&q, GREY)
        };
        if k.is_multiple_of(2) && !robot.is_empty() {
            let mut ball = sphere_at(camera, 5.0, 300.0, 2.0, 0.15);
            ball.color_bgr = GREY;
            ball.label = ROBOT;
            robot.push(ball);
        }
        let mut scene = static_scene();
        scene.extend_from_slice(&robot);
        scene.push(sphere(SPHERE_AT));
        let mut p = person();
        if let Shape::Capsule(c) = &mut p.shape {
            c.a[0] += 0.03 * t;
            c.b[0] += 0.03 * t;
        }
        scene.push(p);
        scene.push(sphere_at(camera, 636.0, 2.0, 1.5, 0.1));
        if k >= 12 {
            scene.push(SceneObject::new(
                Shape::Box(dapf_scene::BoxShape::axis_aligned(
                    [-0.9, -0.4, 0.1],
                    [0.2, 0.2, 0.2],
                )),
                [220, 80, 20],
                WORKPIECE,
            ));
        }
        let mut f = render(&mut renderer, &scene);
        DepthNoise::new(DepthNoiseConfig::default())
            .unwrap()
            .apply(&mut f.depth, camera.depth_scale_m());
        // Deterministic speckles: single pixels and 3×3 blots, about 1 in 40 pixels.
        let mut x = 0x9e37_79b9_u32.wrapping_mul(k as u32 + 1);
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        for _ in 0..N / 40 {
            let (i, c) = ((next() as usize) % N, next());
            let bgr = if c % 3 == 0 {
                [0, 200 + (c >> 8) as u8 % 56, (c >> 16) as u8 % 40]
            } else {
                [c as u8, (c >> 8) as u8, (c >> 16) as u8]
            };
            let blot = c % 5 == 0;
            for (du, dv) in (0..if blot { 9 } else { 1 }).map(|j| (j % 3, j / 3)) {
                let j = i + du + dv * W;
                if j < N {
                    f.color[3 * j..3 * j + 3].copy_from_slice(&bgr);
                }
            }
        }
        (f, robot)
    }

    fn compare(config: &SegmentationConfig, frames: usize) {
        let camera = camera();
        let mut seg = Segmenter::new(config, W as u32, H as u32).unwrap();
        let mut reference = Reference::new(config);
        let (mut obstacles, mut workpieces) = (vec![0u16; N], vec![0u16; N]);
        let mut seen = SegmentReport {
            obstacle_px: 0,
            workpiece_px: 0,
            robot_px: 0,
            warming_up: false,
        };
        for k in 0..frames {
            let (f, robot) = frame(k, &camera);
            let input = SegmentInput {
                camera: &camera,
                depth: &f.depth,
                color: Some(&f.color),
                robot: &robot,
            };
            // Stale output, to see that every pixel is written.
            obstacles.fill(7);
            workpieces.fill(7);
            let mut out = SegmentOutput {
                obstacles: &mut obstacles,
                workpieces: &mut workpieces,
            };
            let got = seg.step(&input, &mut out).unwrap();
            let (want_o, want_w, want) = reference.step(&input);
            assert_eq!(got, want, "{config:?}, frame {k}");
            assert!(
                obstacles == want_o,
                "{config:?}, frame {k}: obstacles differ"
            );
            assert!(
                workpieces == want_w,
                "{config:?}, frame {k}: workpieces differ"
            );
            seen.obstacle_px = seen.obstacle_px.max(got.obstacle_px);
            seen.workpiece_px = seen.workpiece_px.max(got.workpiece_px);
            seen.robot_px = seen.robot_px.max(got.robot_px);
        }
        assert!(
            seen.obstacle_px > 1000 && seen.robot_px > 1000,
            "{config:?}"
        );
    }

    fn config(mode: Mode) -> SegmentationConfig {
        let mut c = SegmentationConfig {
            mode,
            ..SegmentationConfig::default()
        };
        c.background.warmup_frames = 3;
        c.background.static_frames = 4;
        c
    }

    #[test]
    fn default_hsv_matches_the_whole_image_computation() {
        compare(&config(Mode::Hsv), 16);
    }

    #[test]
    fn every_mode_and_kernel_matches_the_whole_image_computation() {
        let workpiece = Some(HsvRange {
            lower: [100, 150, 100],
            upper: [125, 255, 255],
        });
        for mode in [Mode::Hsv, Mode::Background, Mode::HsvBackground] {
            for (open_px, dilate_px, min_area_px) in [(1, 3, 30), (0, 0, 0), (2, 7, 1)] {
                let mut c = config(mode);
                c.hsv.workpiece = workpiece;
                c.open_px = open_px;
                c.robot.dilate_px = dilate_px;
                c.min_area_px = min_area_px;
                compare(&c, 16);
            }
        }
    }

    #[test]
    fn the_corner_ball_and_the_edge_ball_touch_the_border() {
        // The frames above exercise the image border only if these land there.
        let camera = camera();
        let (f, robot) = frame(0, &camera);
        assert_eq!(f.labels[W - 1], SPHERE);
        let mut renderer = Renderer::new(&camera);
        let mut depth = vec![0u16; N];
        renderer
            .render(&robot[robot.len() - 1..], RenderTarget::depth(&mut depth))
            .unwrap();
        assert!((0..H).any(|v| depth[v * W] != 0));
    }
}
