//! Flacco et al.'s depth-space distance as the thesis uses it (section 5.2.2, eq. 5.3–5.5,
//! and the mean of eq. 5.10), with the plain region-of-interest scan as the reference.
//!
//! Readings and departures from the thesis text:
//!
//! - **Pixel frustum (eq. 5.4).** The thesis's pixel spans `[ō_x, ō_x + 1]`; with pixel
//!   centres at integer coordinates (see [`crate::Camera`]) pixel `(u, v)` spans
//!   `[u − ½, u + ½] × [v − ½, v + ½]`, so the closest subpixel is
//!   `ô = (clamp(p_x, u − ½, u + ½), clamp(p_y, v − ½, v + ½))`.
//! - **Occlusion (Fig. 5.7).** Eq. 5.4c writes `ô_d = ō_d`, but the occluded frustum behind
//!   the pixel counts as occupied, so its closest point lies at the query's depth:
//!   `ô_d = p_d` when `ō_d < p_d`, else `ō_d`.
//! - **Sign (eq. 5.3).** Eq. 5.3 gives `o − p`; we report `d = P − O`, from the obstacle to
//!   the query point, which is the direction of repulsion.
//! - **Region of interest (eq. 5.5).** Eq. 5.5 uses `x_s = ρ·f_x/(p_d − ρ)` as the *full*
//!   width, which does not cover the ρ-sphere; even `p_x ± ρ·f_x/(p_d − ρ)` (the half-width
//!   on each side) misses pixels within ρ off the optical axis (a test shows one). We use
//!   a region that provably holds every pixel within ρ: since `ô_d ≥ p_d` (occlusion), any
//!   counted obstacle point O has `O_x ∈ [X − ρ, X + ρ]`, `O_z ∈ [Z, Z + ρ]` (camera frame
//!   `P = (X, Y, Z)`), so its image lies in
//!   `u ∈ c_x + f_x·[min((X−ρ)/Z, (X−ρ)/(Z+ρ)), max((X+ρ)/Z, (X+ρ)/(Z+ρ))]`, likewise in v.
//!   On the optical axis that is `p_x ± ρ·f_x/p_d`, inside eq. 5.5's half-width region, and
//!   it needs no whole-image special case for `p_d ≤ ρ`. A pixel belongs to the region when
//!   its cell meets it; the region is clipped to the image.
//! - **Depth range (eq. 5.5).** The depth interval `[p_d − ρ, p_d + ρ]` is not applied to
//!   the raw depth: a pixel nearer than `p_d − ρ` still occludes the space around P. It
//!   follows from the final check `|d| ≤ ρ` (distances above ρ are ignored), which is exact.
//! - **Mean (eq. 5.10).** The mean of `d` over every obstacle pixel within ρ, computed for
//!   any query point that asks for it (the thesis computes it for the TCP).
//! - **Invalid queries.** A non-finite point, a non-finite or negative ρ, a point on or
//!   behind the camera plane (`p_d ≤ 0`, which the depth space cannot represent) or one
//!   whose region of interest misses the image gives [`PointDistance::none`].

use nalgebra::Vector3;

use crate::{Camera, DepthImage};

/// One control point's request (thesis section 5.2.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DistanceQuery {
    /// The control point, robot base frame, m.
    pub point: Vector3<f64>,
    /// Influence distance ρ, m (eq. 5.5): obstacle points farther away are ignored. Must be
    /// finite and ≥ 0, else the answer is [`PointDistance::none`].
    pub rho_m: f64,
    /// Also compute the count and the mean distance vector (eq. 5.10).
    pub mean: bool,
}

/// The depth-space distance from one control point to the obstacle pixels within ρ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointDistance {
    /// Smallest distance `|P − O|` over the obstacle pixels, m; `f64::INFINITY` when no
    /// obstacle point lies within ρ.
    pub d_min_m: f64,
    /// `P − O` for the nearest obstacle point, base frame, m (points away from the obstacle,
    /// the opposite sign of eq. 5.3); zero when there is none.
    pub nearest: Vector3<f64>,
    /// Mean of `P − O` over all obstacle pixels within ρ (eq. 5.10), base frame, m; zero when
    /// there are none or the query did not ask for it.
    pub mean: Vector3<f64>,
    /// Obstacle pixels within ρ; 0 when the query did not ask for the mean.
    pub count: u32,
}

impl PointDistance {
    /// Nothing within ρ.
    #[must_use]
    pub fn none() -> Self {
        Self {
            d_min_m: f64::INFINITY,
            nearest: Vector3::zeros(),
            mean: Vector3::zeros(),
            count: 0,
        }
    }

    /// Whether an obstacle point lies within ρ.
    #[must_use]
    pub fn found(&self) -> bool {
        self.d_min_m.is_finite()
    }
}

/// Inclusive pixel rectangle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Rect {
    pub u0: u32,
    pub u1: u32,
    pub v0: u32,
    pub v1: u32,
}

/// A validated query in camera coordinates, shared by the reference and the fast path so
/// that both evaluate a pixel with the very same floating-point operations.
pub(crate) struct Probe<'a> {
    pub camera: &'a Camera,
    /// Query point, camera frame.
    pub p: Vector3<f64>,
    /// Its image coordinates (eq. 5.1b).
    pub px: f64,
    pub py: f64,
    pub rho: f64,
    pub rho_sq: f64,
    pub roi: Rect,
    /// The whole ρ-ball lies in front of the camera and its region of interest inside the
    /// image: the answer is a lower bound on the distance to anything within ρ.
    pub covered: bool,
    /// Metres per depth unit.
    pub scale: f64,
    cx: f64,
    cy: f64,
    inv_fx: f64,
    inv_fy: f64,
}

impl<'a> Probe<'a> {
    /// `None` for the invalid queries listed in the module docs.
    pub fn new(camera: &'a Camera, width: u32, height: u32, q: &DistanceQuery) -> Option<Self> {
        let rho = q.rho_m;
        if !(rho.is_finite() && rho >= 0.0 && q.point.iter().all(|c| c.is_finite())) {
            return None;
        }
        if width == 0 || height == 0 {
            return None;
        }
        let p = camera.to_camera(&q.point);
        let (px, py) = camera.project(&p)?;
        let i = camera.intrinsics();
        // eq. 5.5, widened as the module docs say.
        let range = |c: f64, f: f64, pc: f64, n: u32| -> Option<(u32, u32, bool)> {
            let last = f64::from(n - 1);
            let (near, far) = (p.z, p.z + rho);
            let lo = ((pc - rho) / near).min((pc - rho) / far);
            let hi = ((pc + rho) / near).max((pc + rho) / far);
            let (lo, hi) = ((c + f * lo - 0.5).ceil(), (c + f * hi + 0.5).floor());
            // Also rejects NaN bounds.
            if !(lo <= last && hi >= 0.0 && lo <= hi) {
                return None;
            }
            // Saturating casts after clamping into the image; `true` when nothing was cut.
            Some((
                lo.max(0.0) as u32,
                hi.min(last) as u32,
                lo >= 0.0 && hi <= last,
            ))
        };
        let (u0, u1, whole_u) = range(i.cx, i.fx, p.x, width)?;
        let (v0, v1, whole_v) = range(i.cy, i.fy, p.y, height)?;
        Some(Self {
            camera,
            p,
            px,
            py,
            rho,
            rho_sq: rho * rho,
            roi: Rect { u0, u1, v0, v1 },
            covered: whole_u && whole_v && p.z > rho,
            scale: camera.depth_scale_m(),
            cx: i.cx,
            cy: i.cy,
            inv_fx: 1.0 / i.fx,
            inv_fy: 1.0 / i.fy,
        })
    }

    /// Slope `(ô_x − c_x)/f_x` of the closest subpixel of column `u` (eq. 5.4a).
    #[inline(always)]
    pub fn slope_x(&self, u: u32) -> f64 {
        let u = f64::from(u);
        (self.px.clamp(u - 0.5, u + 0.5) - self.cx) * self.inv_fx
    }

    /// Slope `(ô_y − c_y)/f_y` of the closest subpixel of row `v` (eq. 5.4b).
    #[inline(always)]
    pub fn slope_y(&self, v: u32) -> f64 {
        let v = f64::from(v);
        (self.py.clamp(v - 0.5, v + 0.5) - self.cy) * self.inv_fy
    }

    /// `d = P − O` (camera frame) for a pixel with closest-subpixel slopes `a`, `b` and raw
    /// depth `raw > 0`: eq. 5.4c with occluded space occupied, then eq. 5.3 (O is the
    /// back-projection of ô; `Camera::backproject` up to rounding), with the sign of the
    /// module docs.
    #[inline(always)]
    pub fn offset(&self, a: f64, b: f64, raw: u16) -> [f64; 3] {
        let od = f64::from(raw) * self.scale;
        let oz = if od < self.p.z { self.p.z } else { od }; // eq. 5.4c, Fig. 5.7
        [self.p.x - a * oz, self.p.y - b * oz, self.p.z - oz]
    }

    /// The answer in the base frame from camera-frame results.
    pub fn finish(&self, best_sq: f64, best: [f64; 3], count: u32, sum: [f64; 3]) -> PointDistance {
        if !best_sq.is_finite() {
            return PointDistance::none();
        }
        PointDistance {
            d_min_m: best_sq.sqrt(),
            nearest: self.camera.pose().rotation * Vector3::from(best),
            mean: self.mean(count, sum),
            count,
        }
    }

    /// The mean in the base frame of `count` camera-frame vectors summing to `sum`; zero
    /// when there are none.
    pub fn mean(&self, count: u32, sum: [f64; 3]) -> Vector3<f64> {
        if count == 0 {
            return Vector3::zeros();
        }
        let n = f64::from(count);
        self.camera.pose().rotation * Vector3::new(sum[0] / n, sum[1] / n, sum[2] / n)
    }
}

/// `|d|²`, the one expression both paths use.
#[inline(always)]
pub(crate) fn norm_sq(d: &[f64; 3]) -> f64 {
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Whether `camera`'s `width × height` image sees all of the ρ-ball around the query point:
/// the ball lies in front of the camera and its region of interest (eq. 5.5) inside the
/// image. Only then is the depth-space distance a lower bound on the true distance to every
/// obstacle within ρ (the occluded space counts as occupied); a camera that sees part of
/// the ball can miss an obstacle outside its image.
#[must_use]
pub fn covers(camera: &Camera, width: u32, height: u32, query: &DistanceQuery) -> bool {
    Probe::new(camera, width, height, query).is_some_and(|p| p.covered)
}

/// The reference: a plain scan of the whole region of interest (eq. 5.5) evaluating every
/// non-empty pixel's frustum distance (eq. 5.3, 5.4) and keeping those within ρ, the mean
/// as eq. 5.10. Ties for the nearest go to the first pixel in row-major order.
///
/// `image` should have the camera's size; the region of interest is clipped to the image.
#[must_use]
pub fn reference_distance(
    camera: &Camera,
    image: &DepthImage,
    query: &DistanceQuery,
) -> PointDistance {
    let Some(probe) = Probe::new(camera, image.width(), image.height(), query) else {
        return PointDistance::none();
    };
    let r = probe.roi;
    let mut best_sq = f64::INFINITY;
    let mut best = [0.0; 3];
    let mut count = 0u32;
    let mut sum = [0.0; 3];
    for v in r.v0..=r.v1 {
        let b = probe.slope_y(v);
        for u in r.u0..=r.u1 {
            let raw = image.at(u, v);
            if raw == 0 {
                continue;
            }
            let d = probe.offset(probe.slope_x(u), b, raw);
            let d_sq = norm_sq(&d);
            if d_sq > probe.rho_sq {
                continue;
            }
            if d_sq < best_sq {
                best_sq = d_sq;
                best = d;
            }
            if query.mean {
                count += 1;
                for (s, c) in sum.iter_mut().zip(d) {
                    *s += c;
                }
            }
        }
    }
    probe.finish(best_sq, best, count, sum)
}
