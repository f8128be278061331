//! The ray caster: shapes → depth (+ colour, labels) through a pinhole [`Camera`].
//!
//! Every pixel's ray leaves the optical centre with direction d = ((u − cx)/fx,
//! (v − cy)/fy, 1) in the camera frame, so the ray parameter t of a hit *is* its depth z.
//! Because the camera is an ideal pinhole, d separates into a per-column x and a per-row y;
//! [`Renderer::new`] precomputes both tables once.
//!
//! Each object is moved into the camera frame once per frame and bounded by a pixel
//! rectangle: the exact image-space bounds of a sphere (its tangent planes), the union of the
//! two end-sphere bounds of a capsule (the capsule is their convex hull), the projected
//! corners of a box. A shape that crosses the near plane falls back to the projection of its
//! camera-frame bounding box clipped to z ≥ `near_m`; one wholly behind it is skipped. Only
//! the pixels of that rectangle are intersected, exactly (quadratics for spheres and the
//! cylinder, slabs for boxes), and the nearest hit in front of the near plane wins.
//!
//! Every shape is convex, so a ray meets it in one interval [t_in, t_out]; the visible depth
//! is t_in, or t_out when t_in lies before the near plane (the shape is then seen cut open,
//! as a real camera inside an object would see its inner surface).
//!
//! A fixed camera sees the static part of a scene the same in every frame:
//! [`Renderer::set_backdrop`] draws it once, and every later [`render`](Renderer::render)
//! starts from that picture instead of an empty one and casts only the rays of the objects
//! it is given. The result is the same, pixel for pixel, as drawing the backdrop's objects
//! first and the frame's after them.

use dapf_depth_space::Camera;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::buffer::BufferSizeError;
use crate::shape::{SceneObject, Shape};

type V3 = Vector3<f64>;

/// Renderer settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Hits with depth z ≥ this read 0 ("no measurement"), m. Default 6.
    pub max_range_m: f64,
    /// Near clipping plane, m: surfaces at depth ≤ this are not seen. Default 0.01.
    pub near_m: f64,
    /// Colour image background where nothing is hit, BGR. Default black.
    pub background_bgr: [u8; 3],
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            max_range_m: 6.0,
            near_m: 0.01,
            background_bgr: [0, 0, 0],
        }
    }
}

/// Why a [`RenderConfig`] is invalid.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RenderConfigError {
    /// `near_m` is not finite and > 0.
    #[error("near_m = {0} must be finite and > 0")]
    Near(f64),
    /// `max_range_m` is not finite or not beyond `near_m`.
    #[error("max_range_m = {max_range_m} must be finite and > near_m = {near_m}")]
    MaxRange {
        /// The maximum range, m.
        max_range_m: f64,
        /// The near plane, m.
        near_m: f64,
    },
}

impl RenderConfig {
    /// Checks `0 < near_m < max_range_m < ∞`.
    ///
    /// # Errors
    /// [`RenderConfigError`] naming the bad setting.
    pub fn validate(&self) -> Result<(), RenderConfigError> {
        if !(self.near_m.is_finite() && self.near_m > 0.0) {
            return Err(RenderConfigError::Near(self.near_m));
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > self.near_m) {
            return Err(RenderConfigError::MaxRange {
                max_range_m: self.max_range_m,
                near_m: self.near_m,
            });
        }
        Ok(())
    }
}

/// Caller-owned output buffers of one frame, row-major, `width·height` pixels.
#[derive(Debug)]
pub struct RenderTarget<'a> {
    /// Depth in depth units, round(z / depth_scale); 0 = nothing within range.
    pub depth: &'a mut [u16],
    /// BGR8, 3 bytes per pixel; the background colour where nothing is hit.
    pub color: Option<&'a mut [u8]>,
    /// The label of the nearest object; 0 where nothing is hit.
    pub labels: Option<&'a mut [u8]>,
}

impl<'a> RenderTarget<'a> {
    /// A depth-only target.
    #[must_use]
    pub fn depth(depth: &'a mut [u16]) -> Self {
        Self {
            depth,
            color: None,
            labels: None,
        }
    }
}

/// Why [`Renderer::render`] refused a target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// The `depth`, `color` or `labels` buffer does not have the image's size.
    #[error(transparent)]
    BufferSize(#[from] BufferSizeError),
}

/// Renders [`SceneObject`]s as seen by one camera. Allocates only in the constructors.
#[derive(Clone, Debug)]
pub struct Renderer {
    camera: Camera,
    config: RenderConfig,
    width: usize,
    height: usize,
    /// Ray direction x per column, y per row (z = 1).
    ray_x: Vec<f64>,
    ray_y: Vec<f64>,
    /// Nearest hit depth per pixel, m (`z_limit` = none); `z_limit` outside `drawn`.
    z_buffer: Vec<f32>,
    /// The bounding box of the rectangles the last render cast rays in (`None`: none).
    drawn: Option<Rect>,
    /// Depths at or beyond this read 0: min(max range, the largest depth a u16 holds).
    z_limit: f32,
    /// Base frame → camera frame rotation.
    rot_cam_base: Matrix3<f64>,
    /// What every frame starts from; `None`: nothing (depth 0, the background colour).
    backdrop: Option<Box<Backdrop>>,
}

/// The picture of the static objects ([`Renderer::set_backdrop`]), full-size buffers.
#[derive(Clone, Debug)]
struct Backdrop {
    z: Vec<f32>,
    depth: Vec<u16>,
    color: Vec<u8>,
    labels: Vec<u8>,
}

impl Renderer {
    /// A renderer with the default [`RenderConfig`].
    #[must_use]
    pub fn new(camera: &Camera) -> Self {
        Self::build(camera, RenderConfig::default())
    }

    /// A renderer with the given settings.
    ///
    /// # Errors
    /// [`RenderConfigError`] when `config` is invalid.
    pub fn with_config(camera: &Camera, config: RenderConfig) -> Result<Self, RenderConfigError> {
        config.validate()?;
        Ok(Self::build(camera, config))
    }

    fn build(camera: &Camera, config: RenderConfig) -> Self {
        let i = camera.intrinsics();
        let (width, height) = (i.width as usize, i.height as usize);
        let ray_x = (0..width).map(|u| (u as f64 - i.cx) / i.fx).collect();
        let ray_y = (0..height).map(|v| (v as f64 - i.cy) / i.fy).collect();
        let u16_limit_m = (f64::from(u16::MAX) + 0.5) * camera.depth_scale_m();
        let z_limit = config.max_range_m.min(u16_limit_m) as f32;
        Self {
            camera: *camera,
            config,
            width,
            height,
            ray_x,
            ray_y,
            z_buffer: vec![z_limit; width * height],
            drawn: None,
            z_limit,
            rot_cam_base: camera.pose().rotation.matrix().transpose(),
            backdrop: None,
        }
    }

    /// Draws `objects` once as what every later frame starts from, so that
    /// [`render`](Self::render) casts only the rays of the objects it is then given (the
    /// static scene of a fixed camera). `render(b)` after `set_backdrop(a)` writes exactly
    /// what `render(a ++ b)` writes without a backdrop. An empty `objects` removes the
    /// backdrop. Allocates the backdrop's buffers (depth, colour, labels, z).
    pub fn set_backdrop(&mut self, objects: &[SceneObject]) {
        self.backdrop = None;
        self.drawn = None;
        self.z_buffer.fill(self.z_limit);
        if objects.is_empty() {
            return;
        }
        let n = self.width * self.height;
        let mut b = Backdrop {
            z: Vec::new(),
            depth: vec![0; n],
            color: vec![0; 3 * n],
            labels: vec![0; n],
        };
        self.render(
            objects,
            RenderTarget {
                depth: &mut b.depth,
                color: Some(&mut b.color),
                labels: Some(&mut b.labels),
            },
        )
        .expect("the buffers have the image size");
        // From here on the z-buffer outside `drawn` is the backdrop's.
        b.z = self.z_buffer.clone();
        self.drawn = None;
        self.backdrop = Some(Box::new(b));
    }

    /// The camera.
    #[must_use]
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    /// Renders `objects` into `out`, overwriting every pixel of every buffer given.
    ///
    /// Shapes are not validated here (do it once with [`Shape::validate`]); one with NaN or
    /// infinite coordinates draws nothing, and no input makes this panic. Does not allocate.
    ///
    /// # Errors
    /// [`RenderError::BufferSize`] when a buffer does not match the image size; nothing is
    /// written then.
    pub fn render(
        &mut self,
        objects: &[SceneObject],
        out: RenderTarget<'_>,
    ) -> Result<(), RenderError> {
        // The size came from the camera's u32 intrinsics.
        let (width, height) = (self.width as u32, self.height as u32);
        let check =
            |buffer, len, channels| BufferSizeError::check(buffer, len, channels, width, height);
        check("depth", out.depth.len(), 1)?;
        if let Some(c) = &out.color {
            check("color", c.len(), 3)?;
        }
        if let Some(l) = &out.labels {
            check("labels", l.len(), 1)?;
        }
        let RenderTarget {
            depth,
            mut color,
            mut labels,
        } = out;

        // Only the last frame's rectangles hold hits of their own.
        let backdrop = self.backdrop.as_deref();
        if let Some(r) = self.drawn.take() {
            for v in r.v0..=r.v1 {
                let row = v * self.width + r.u0..=v * self.width + r.u1;
                match backdrop {
                    Some(b) => self.z_buffer[row.clone()].copy_from_slice(&b.z[row]),
                    None => self.z_buffer[row].fill(self.z_limit),
                }
            }
        }
        if let Some(l) = labels.as_deref_mut() {
            match backdrop {
                Some(b) => l.copy_from_slice(&b.labels),
                None => l.fill(0),
            }
        }
        if let Some(c) = color.as_deref_mut() {
            match backdrop {
                Some(b) => c.copy_from_slice(&b.color),
                None => {
                    for px in c.chunks_exact_mut(3) {
                        px.copy_from_slice(&self.config.background_bgr);
                    }
                }
            }
        }

        for object in objects {
            let Some((solid, slopes)) = self.prepare(&object.shape) else {
                continue;
            };
            let Some(rect) = self.rect(slopes) else {
                continue;
            };
            self.drawn = Some(self.drawn.map_or(rect, |d| d.union(rect)));
            let mut target = Target {
                z: &mut self.z_buffer,
                color: color.as_deref_mut(),
                labels: labels.as_deref_mut(),
                width: self.width,
                bgr: object.color_bgr,
                label: object.label,
            };
            let rays = Rays {
                x: &self.ray_x,
                y: &self.ray_y,
                near: self.config.near_m,
            };
            match &solid {
                Solid::Sphere(s) => rays.draw(s, rect, &mut target),
                Solid::Capsule(c) => rays.draw(c, rect, &mut target),
                Solid::Box(b) => rays.draw(b, rect, &mut target),
            }
        }

        // Outside `drawn` the z-buffer is the backdrop's (or `z_limit`: depth 0).
        let backdrop = self.backdrop.as_deref();
        let keep = |d: &mut [u16], at: usize| match backdrop {
            Some(b) => d.copy_from_slice(&b.depth[at..at + d.len()]),
            None => d.fill(0),
        };
        let Some(r) = self.drawn else {
            keep(depth, 0);
            return Ok(());
        };
        let inv_scale = (1.0 / self.camera.depth_scale_m()) as f32;
        let z_limit = self.z_limit;
        let w = self.width;
        keep(&mut depth[..r.v0 * w], 0);
        keep(&mut depth[(r.v1 + 1) * w..], (r.v1 + 1) * w);
        for v in r.v0..=r.v1 {
            let row = v * w..(v + 1) * w;
            let (z, d) = (&self.z_buffer[row.clone()], &mut depth[row]);
            keep(&mut d[..r.u0], v * w);
            keep(&mut d[r.u1 + 1..], v * w + r.u1 + 1);
            for (d, &z) in d[r.u0..=r.u1].iter_mut().zip(&z[r.u0..=r.u1]) {
                // Through i32 (the same value: it is clamped to the u16 range, and NaN gives
                // 0 either way), which vectorises.
                *d = if z < z_limit {
                    (z * inv_scale + 0.5).clamp(1.0, 65535.0) as i32 as u16
                } else {
                    0
                };
            }
        }
        Ok(())
    }

    /// The shape in the camera frame and the slopes (x/z and y/z, min and max) bounding its
    /// visible part; `None` when it is wholly behind the near plane or not finite.
    fn prepare(&self, shape: &Shape) -> Option<(Solid, [f64; 4])> {
        let near = self.config.near_m;
        let to_cam = |p: &[f64; 3]| self.camera.to_camera(&V3::from(*p));
        let (solid, slopes) = match shape {
            Shape::Sphere(s) => {
                let c = to_cam(&s.center);
                let slopes = sphere_slopes(&c, s.radius, near)?;
                (Solid::Sphere(SphereCam::new(c, s.radius)), slopes)
            }
            Shape::Capsule(cap) => {
                let (a, b, r) = (to_cam(&cap.a), to_cam(&cap.b), cap.radius);
                let slopes = if a.z - r > near && b.z - r > near {
                    let sa = sphere_slopes(&a, r, near)?;
                    let sb = sphere_slopes(&b, r, near)?;
                    [
                        sa[0].min(sb[0]),
                        sa[1].max(sb[1]),
                        sa[2].min(sb[2]),
                        sa[3].max(sb[3]),
                    ]
                } else {
                    let rv = V3::repeat(r);
                    aabb_slopes(&(a.inf(&b) - rv), &(a.sup(&b) + rv), near)?
                };
                (Solid::Capsule(CapsuleCam::new(a, b, r)), slopes)
            }
            Shape::Box(bx) => {
                let c = to_cam(&bx.center);
                let rot = self.rot_cam_base * bx.rotation_matrix();
                let half = V3::from(bx.size) * 0.5;
                let mut lo = [f64::INFINITY; 2];
                let mut hi = [f64::NEG_INFINITY; 2];
                let mut in_front = true;
                for k in 0..8 {
                    let sign = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
                    let corner_box = V3::new(sign(1) * half.x, sign(2) * half.y, sign(4) * half.z);
                    let p = c + rot * corner_box;
                    if p.z <= near {
                        in_front = false;
                        break;
                    }
                    for (j, s) in [p.x / p.z, p.y / p.z].into_iter().enumerate() {
                        lo[j] = lo[j].min(s);
                        hi[j] = hi[j].max(s);
                    }
                }
                let slopes = if in_front {
                    [lo[0], hi[0], lo[1], hi[1]]
                } else {
                    let extent = rot.abs() * half;
                    aabb_slopes(&(c - extent), &(c + extent), near)?
                };
                (Solid::Box(BoxCam::new(c, rot, half)), slopes)
            }
        };
        slopes
            .iter()
            .all(|s| s.is_finite())
            .then_some((solid, slopes))
    }

    /// The pixels whose centres lie within the slope bounds, clipped to the image.
    fn rect(&self, [sx0, sx1, sy0, sy1]: [f64; 4]) -> Option<Rect> {
        let i = self.camera.intrinsics();
        let span = |s0: f64, s1: f64, f: f64, c: f64, n: usize| {
            let lo = (f * s0 + c).floor().max(0.0);
            let hi = (f * s1 + c).ceil().min(n as f64 - 1.0);
            (lo <= hi).then_some((lo as usize, hi as usize))
        };
        let (u0, u1) = span(sx0, sx1, i.fx, i.cx, self.width)?;
        let (v0, v1) = span(sy0, sy1, i.fy, i.cy, self.height)?;
        Some(Rect { u0, u1, v0, v1 })
    }
}

/// Inclusive pixel rectangle.
#[derive(Clone, Copy, Debug)]
struct Rect {
    u0: usize,
    u1: usize,
    v0: usize,
    v1: usize,
}

impl Rect {
    /// The bounding box of both.
    fn union(self, other: Rect) -> Rect {
        Rect {
            u0: self.u0.min(other.u0),
            u1: self.u1.max(other.u1),
            v0: self.v0.min(other.v0),
            v1: self.v1.max(other.v1),
        }
    }
}

/// Exact slope bounds of a sphere wholly in front of the near plane (its tangent planes
/// through the camera's x or y axis); otherwise those of its bounding box.
fn sphere_slopes(c: &V3, r: f64, near: f64) -> Option<[f64; 4]> {
    if c.z - r > near {
        let den = c.z * c.z - r * r;
        let bound = |cx: f64| {
            let root = r * (cx * cx + den).sqrt();
            ((cx * c.z - root) / den, (cx * c.z + root) / den)
        };
        let (x0, x1) = bound(c.x);
        let (y0, y1) = bound(c.y);
        Some([x0, x1, y0, y1])
    } else {
        let rv = V3::repeat(r);
        aabb_slopes(&(c - rv), &(c + rv), near)
    }
}

/// Slope bounds of the part of a camera-frame box [lo, hi] with z ≥ near (x/z over a box
/// with z > 0 is extreme at its corners).
fn aabb_slopes(lo: &V3, hi: &V3, near: f64) -> Option<[f64; 4]> {
    if hi.z <= near {
        return None;
    }
    let (z0, z1) = (lo.z.max(near), hi.z);
    let min = |l: f64| l / if l < 0.0 { z0 } else { z1 };
    let max = |h: f64| h / if h > 0.0 { z0 } else { z1 };
    Some([min(lo.x), max(hi.x), min(lo.y), max(hi.y)])
}

/// Roots of a·t² − 2·b·t + k = 0 (a > 0), ascending, computed without cancellation.
#[inline]
fn roots(a: f64, b: f64, k: f64) -> Option<(f64, f64)> {
    let disc = b * b - a * k;
    if disc < 0.0 {
        return None;
    }
    let q = b + disc.sqrt().copysign(b);
    if q == 0.0 {
        return Some((0.0, 0.0));
    }
    let (t0, t1) = (q / a, k / q);
    Some(if t0 <= t1 { (t0, t1) } else { (t1, t0) })
}

/// Whether [`roots`] of the same arguments has any: the same test (a NaN discriminant
/// passes it too), without the roots.
#[inline]
fn has_roots(a: f64, b: f64, k: f64) -> bool {
    let disc = b * b - a * k;
    disc >= 0.0 || disc.is_nan()
}

/// The depth a ray sees in the interval [t_in, t_out] of a convex solid (module docs):
/// t_in, or t_out when t_in lies before the near plane; `None` when that is not beyond it.
#[inline]
fn seen(t_in: f64, t_out: f64, near: f64) -> Option<f64> {
    let t = if t_in > near { t_in } else { t_out };
    (t > near).then_some(t)
}

/// A shape in the camera frame that rays can be cast against.
trait Intersect {
    /// Per-row precomputation.
    type Row;
    /// The precomputation for rays with direction y `y`.
    fn row(&self, y: f64) -> Self::Row;
    /// The interval [t_in, t_out] of the ray (x, y, 1)·t inside the solid.
    fn interval(&self, row: &Self::Row, x: f64) -> Option<(f64, f64)>;
    /// What the ray sees of the solid: [`seen`] of its [`interval`](Self::interval).
    #[inline]
    fn depth(&self, row: &Self::Row, x: f64, near: f64) -> Option<f64> {
        let (t_in, t_out) = self.interval(row, x)?;
        seen(t_in, t_out, near)
    }
}

enum Solid {
    Sphere(SphereCam),
    Capsule(CapsuleCam),
    Box(BoxCam),
}

struct SphereCam {
    c: V3,
    /// |c|² − r².
    k: f64,
}

impl SphereCam {
    fn new(c: V3, r: f64) -> Self {
        Self {
            c,
            k: c.norm_squared() - r * r,
        }
    }
}

impl Intersect for SphereCam {
    /// (|d|² − x², d·c − x·cx).
    type Row = (f64, f64);

    #[inline]
    fn row(&self, y: f64) -> (f64, f64) {
        (y * y + 1.0, y * self.c.y + self.c.z)
    }

    #[inline]
    fn interval(&self, &(dd_y, dc_y): &(f64, f64), x: f64) -> Option<(f64, f64)> {
        roots(x * x + dd_y, x * self.c.x + dc_y, self.k)
    }
}

/// A capsule in the camera frame: the infinite cylinder around the axis cut where the
/// axis coordinate s leaves [0, len], capped by the end spheres.
struct CapsuleCam {
    a: V3,
    /// Unit axis a → b (any unit vector when a = b).
    w: V3,
    len: f64,
    /// The camera centre relative to a: its axis coordinate and perpendicular part.
    e_w: f64,
    e_perp: V3,
    /// |e⊥|² − r².
    k_cyl: f64,
    /// |a|² − r², |b|² − r².
    k_a: f64,
    k_b: f64,
}

impl CapsuleCam {
    fn new(a: V3, b: V3, r: f64) -> Self {
        let axis = b - a;
        let len = axis.norm();
        let w = if len > 0.0 { axis / len } else { V3::z() };
        let e = -a;
        let e_w = e.dot(&w);
        let e_perp = e - w * e_w;
        Self {
            a,
            w,
            len,
            e_w,
            e_perp,
            k_cyl: e_perp.norm_squared() - r * r,
            k_a: a.norm_squared() - r * r,
            k_b: b.norm_squared() - r * r,
        }
    }
}

/// Per-row parts of |d|², d·w, d·e⊥, d·a.
struct CapsuleRow {
    dd: f64,
    dw: f64,
    de: f64,
    da: f64,
}

impl Intersect for CapsuleCam {
    type Row = CapsuleRow;

    #[inline]
    fn row(&self, y: f64) -> CapsuleRow {
        CapsuleRow {
            dd: y * y + 1.0,
            dw: y * self.w.y + self.w.z,
            de: y * self.e_perp.y + self.e_perp.z,
            da: y * self.a.y + self.a.z,
        }
    }

    #[inline]
    fn interval(&self, row: &CapsuleRow, x: f64) -> Option<(f64, f64)> {
        let dd = x * x + row.dd;
        let dw = x * self.w.x + row.dw;
        let da = x * self.a.x + row.da;
        let sphere_a = || roots(dd, da, self.k_a);
        // d·b = d·a + len·(d·w).
        let sphere_b = || roots(dd, da + self.len * dw, self.k_b);
        let perp = dd - dw * dw;
        if perp <= 1e-12 * dd {
            // Along the axis: through both caps, or nothing.
            if self.k_cyl > 0.0 {
                return None;
            }
            let (first, last) = if dw > 0.0 {
                (sphere_a()?, sphere_b()?)
            } else {
                (sphere_b()?, sphere_a()?)
            };
            return Some((first.0, last.1));
        }
        // |t·d⊥ + e⊥|² = r²  ⇔  perp·t² + 2(d·e⊥)t + k_cyl = 0.
        let de = x * self.e_perp.x + row.de;
        let (t0, t1) = roots(perp, -de, self.k_cyl)?;
        let end = |t: f64, pick: fn((f64, f64)) -> f64| {
            let s = dw * t + self.e_w;
            if s < 0.0 {
                sphere_a().map(pick)
            } else if s > self.len {
                sphere_b().map(pick)
            } else {
                Some(t)
            }
        };
        Some((end(t0, |r| r.0)?, end(t1, |r| r.1)?))
    }

    /// [`interval`](Self::interval) with the same arithmetic, except that where the exit
    /// lies on an end sphere its depth is computed only when t_in is before the near plane
    /// (else only whether the ray meets that sphere matters): one square root and two
    /// divisions fewer for most rays that leave through a cap.
    #[inline]
    fn depth(&self, row: &CapsuleRow, x: f64, near: f64) -> Option<f64> {
        let dd = x * x + row.dd;
        let dw = x * self.w.x + row.dw;
        let perp = dd - dw * dw;
        if perp <= 1e-12 * dd {
            let (t_in, t_out) = self.interval(row, x)?;
            return seen(t_in, t_out, near);
        }
        let da = x * self.a.x + row.da;
        let db = da + self.len * dw;
        let de = x * self.e_perp.x + row.de;
        let (t0, t1) = roots(perp, -de, self.k_cyl)?;
        let s0 = dw * t0 + self.e_w;
        let t_in = if s0 < 0.0 {
            roots(dd, da, self.k_a)?.0
        } else if s0 > self.len {
            roots(dd, db, self.k_b)?.0
        } else {
            t0
        };
        let s1 = dw * t1 + self.e_w;
        if t_in > near {
            let exits = if s1 < 0.0 {
                has_roots(dd, da, self.k_a)
            } else if s1 > self.len {
                has_roots(dd, db, self.k_b)
            } else {
                true
            };
            return exits.then_some(t_in);
        }
        let t_out = if s1 < 0.0 {
            roots(dd, da, self.k_a)?.1
        } else if s1 > self.len {
            roots(dd, db, self.k_b)?.1
        } else {
            t1
        };
        seen(t_in, t_out, near)
    }
}

/// A box in the camera frame, intersected in its own frame.
struct BoxCam {
    /// Camera → box rotation (rows: box axes in the camera frame).
    m: Matrix3<f64>,
    /// The camera centre in box coordinates.
    origin: V3,
    half: V3,
}

impl BoxCam {
    fn new(c: V3, rot: Matrix3<f64>, half: V3) -> Self {
        let m = rot.transpose();
        Self {
            origin: -(m * c),
            m,
            half,
        }
    }
}

impl Intersect for BoxCam {
    /// The box-frame direction of the ray with x = 0.
    type Row = V3;

    #[inline]
    fn row(&self, y: f64) -> V3 {
        self.m.column(1) * y + self.m.column(2)
    }

    #[inline]
    fn interval(&self, row: &V3, x: f64) -> Option<(f64, f64)> {
        let d = self.m.column(0) * x + row;
        let mut t_in = f64::NEG_INFINITY;
        let mut t_out = f64::INFINITY;
        for k in 0..3 {
            // Division by 0 gives ±∞: the slab then bounds nothing or excludes everything.
            let inv = 1.0 / d[k];
            let ta = (-self.half[k] - self.origin[k]) * inv;
            let tb = (self.half[k] - self.origin[k]) * inv;
            t_in = t_in.max(ta.min(tb));
            t_out = t_out.min(ta.max(tb));
        }
        (t_in <= t_out).then_some((t_in, t_out))
    }
}

/// The ray tables and the near plane.
struct Rays<'a> {
    x: &'a [f64],
    y: &'a [f64],
    near: f64,
}

/// Where one object is drawn.
struct Target<'a> {
    z: &'a mut [f32],
    color: Option<&'a mut [u8]>,
    labels: Option<&'a mut [u8]>,
    width: usize,
    bgr: [u8; 3],
    label: u8,
}

impl Target<'_> {
    /// Keeps depth `t` at pixel `i` if it is the nearest so far.
    #[inline]
    fn write(&mut self, i: usize, t: f64) {
        if t < f64::from(self.z[i]) {
            self.z[i] = t as f32;
            if let Some(l) = self.labels.as_deref_mut() {
                l[i] = self.label;
            }
            if let Some(c) = self.color.as_deref_mut() {
                c[3 * i..3 * i + 3].copy_from_slice(&self.bgr);
            }
        }
    }
}

impl Rays<'_> {
    /// Casts the rays of `rect` against `solid`.
    ///
    /// The visible part of a convex solid (clipped by the near plane, still convex) projects
    /// to a convex region, so each row's hits form one run of pixels. Each row therefore
    /// searches outwards from the middle of the previous row's run for a hit and walks left
    /// and right from it until the first misses: about the run plus its edges' shift are
    /// tested, not the whole rectangle.
    fn draw<S: Intersect>(&self, solid: &S, rect: Rect, target: &mut Target<'_>) {
        let near = self.near;
        let mut guess = (rect.u0 + rect.u1) / 2;
        for v in rect.v0..=rect.v1 {
            let row = solid.row(self.y[v]);
            let start = v * target.width;
            let mut visit = |u: usize| {
                let Some(t) = solid.depth(&row, self.x[u], near) else {
                    return false;
                };
                target.write(start + u, t);
                true
            };
            let Some(first) = search(guess, rect.u0, rect.u1, &mut visit) else {
                continue;
            };
            let mut left = first;
            while left > rect.u0 && visit(left - 1) {
                left -= 1;
            }
            let mut right = first;
            while right < rect.u1 && visit(right + 1) {
                right += 1;
            }
            guess = (left + right) / 2;
        }
    }
}

/// The first `u` in `lo..=hi`, trying `guess`, then `guess ∓ 1`, `guess ∓ 2`, …, for which
/// `hit(u)` holds.
#[inline]
fn search(
    guess: usize,
    lo: usize,
    hi: usize,
    hit: &mut impl FnMut(usize) -> bool,
) -> Option<usize> {
    if hit(guess) {
        return Some(guess);
    }
    for k in 1..=(hi - lo) {
        let left = guess.checked_sub(k).filter(|&u| u >= lo);
        let right = Some(guess + k).filter(|&u| u <= hi);
        if left.is_none() && right.is_none() {
            break;
        }
        if let Some(u) = left.filter(|&u| hit(u)) {
            return Some(u);
        }
        if let Some(u) = right.filter(|&u| hit(u)) {
            return Some(u);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{BoxShape, Capsule, Sphere};
    use dapf_depth_space::{Frame, Intrinsics};

    fn objects(k: usize) -> Vec<SceneObject> {
        let t = k as f64;
        let mut out = vec![
            SceneObject::new(
                Shape::Sphere(Sphere {
                    center: [-0.4 + 0.3 * t, 0.1, 1.5],
                    radius: 0.2,
                }),
                [0, 255, 0],
                1,
            ),
            SceneObject::new(
                Shape::Capsule(Capsule {
                    a: [0.2, -0.3 + 0.2 * t, 2.0],
                    b: [0.5, 0.3, 2.5],
                    radius: 0.1,
                }),
                [255, 0, 0],
                2,
            ),
        ];
        if k == 1 {
            out.push(SceneObject::new(
                Shape::Box(BoxShape::axis_aligned([0.0, 0.0, 3.0], [4.0, 4.0, 0.1])),
                [9, 9, 9],
                3,
            ));
        }
        out
    }

    /// A 320 × 240 camera at the origin, looking along +z.
    fn camera() -> Camera {
        let intrinsics = Intrinsics {
            fx: 300.0,
            fy: 300.0,
            cx: 160.0,
            cy: 120.0,
            width: 320,
            height: 240,
        };
        Camera::new(intrinsics, Frame::identity(), 0.001).unwrap()
    }

    /// The capsule's shortcut depth (the exit cap's depth computed only when it is seen)
    /// is what the full interval gives: random capsules around and across the near plane,
    /// rays through and past them (cap, cylinder and grazing exits).
    #[test]
    fn a_capsule_depth_is_what_its_interval_sees() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let near = 0.2;
        let (mut hits, mut through_near, mut misses) = (0, 0, 0);
        for _ in 0..2_000 {
            let mut point = || {
                V3::new(
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.3..2.5),
                )
            };
            let (a, b) = (point(), point());
            let r = rng.random_range(0.02..0.4);
            let capsule = CapsuleCam::new(a, b, r);
            for _ in 0..50 {
                let (x, y) = (rng.random_range(-0.8..0.8), rng.random_range(-0.8..0.8));
                let row = capsule.row(y);
                let interval = capsule.interval(&row, x);
                let expected = interval.and_then(|(t_in, t_out)| seen(t_in, t_out, near));
                let got = capsule.depth(&row, x, near);
                assert_eq!(
                    got.map(f64::to_bits),
                    expected.map(f64::to_bits),
                    "a {a:?} b {b:?} r {r} ray ({x}, {y})"
                );
                match (got, interval) {
                    (Some(_), Some((t_in, _))) if t_in <= near => through_near += 1,
                    (Some(_), _) => hits += 1,
                    (None, _) => misses += 1,
                }
            }
        }
        assert!(hits > 1_000 && through_near > 100 && misses > 1_000);
    }

    #[test]
    fn a_frame_after_others_is_the_frame_alone() {
        let camera = camera();
        let mut reused = Renderer::new(&camera);
        let n = 320 * 240;
        for k in [0, 1, 2, 3, 0, 2] {
            let (mut got, mut want) = (vec![7u16; n], vec![0u16; n]);
            reused
                .render(&objects(k), RenderTarget::depth(&mut got))
                .unwrap();
            Renderer::new(&camera)
                .render(&objects(k), RenderTarget::depth(&mut want))
                .unwrap();
            assert!(got == want, "frame {k}");
            assert!(want.iter().any(|&d| d != 0), "frame {k}");
        }
        let mut got = vec![7u16; n];
        reused.render(&[], RenderTarget::depth(&mut got)).unwrap();
        assert!(got.iter().all(|&d| d == 0));
    }

    /// Three buffers of one frame.
    fn frame(renderer: &mut Renderer, objects: &[SceneObject]) -> (Vec<u16>, Vec<u8>, Vec<u8>) {
        let n = renderer.width * renderer.height;
        let (mut depth, mut color, mut labels) = (vec![7u16; n], vec![7u8; 3 * n], vec![7u8; n]);
        renderer
            .render(
                objects,
                RenderTarget {
                    depth: &mut depth,
                    color: Some(&mut color),
                    labels: Some(&mut labels),
                },
            )
            .unwrap();
        (depth, color, labels)
    }

    #[test]
    fn a_backdrop_gives_the_frame_of_all_objects() {
        let camera = camera();
        let config = RenderConfig {
            background_bgr: [1, 2, 3],
            ..RenderConfig::default()
        };
        // A wall behind, and a sphere the moving objects pass in front of and behind.
        let statics = [
            SceneObject::new(
                Shape::Box(BoxShape::axis_aligned([0.3, 0.0, 2.2], [1.5, 1.0, 0.1])),
                [9, 9, 9],
                7,
            ),
            SceneObject::new(
                Shape::Sphere(Sphere {
                    center: [-0.2, 0.2, 1.8],
                    radius: 0.3,
                }),
                [0, 0, 200],
                8,
            ),
        ];
        let mut backdrop = Renderer::with_config(&camera, config).unwrap();
        backdrop.set_backdrop(&statics);
        let mut plain = Renderer::with_config(&camera, config).unwrap();
        for k in [0, 1, 2, 3, 1, 0] {
            let all: Vec<SceneObject> = statics.iter().cloned().chain(objects(k)).collect();
            let want = frame(&mut plain, &all);
            assert!(frame(&mut backdrop, &objects(k)) == want, "frame {k}");
            // Some of the wall, of the sphere and of a moving object are all in view.
            for label in [1, 7, 8] {
                assert!(want.2.contains(&label), "frame {k}: label {label}");
            }
        }
        assert!(frame(&mut backdrop, &[]) == frame(&mut plain, &statics));
        // Removing the backdrop gives the empty frame again.
        backdrop.set_backdrop(&[]);
        let (depth, color, labels) = frame(&mut backdrop, &[]);
        assert!(depth.iter().all(|&d| d == 0) && labels.iter().all(|&l| l == 0));
        assert!(color.chunks(3).all(|c| c == [1, 2, 3]));
    }
}
