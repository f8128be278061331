//! Distances between shapes: the metric behind "the robot keeps more than the safety
//! distance from the operator" (thesis ch. 8 reports the minimum robot–obstacle distance).
//!
//! Spheres and capsules are swept spheres (a segment, possibly a point, grown by a radius),
//! so the distance of two of them is exact: the distance of their core segments minus both
//! radii (closest points of two segments after Ericson, *Real-Time Collision Detection*
//! §5.1.9). Boxes get a conservative value, never above the true distance:
//!
//! * box–sphere/capsule: the point–box distance is convex along the core segment, so a
//!   golden-section search brackets its minimum; the value returned is the best sample minus
//!   the Lipschitz bound of the remaining bracket (≤ 1e-9 m below the true distance);
//! * box–box: the largest gap along the 15 separating axes (3 + 3 face normals, 9 edge
//!   cross products). A projection cannot lengthen a distance, so each gap is a lower bound;
//!   by the separating-axis theorem one of them is positive whenever the boxes are disjoint.
//!   It is exact when the closest features are a face and anything else, or two edges.
//!
//! Values ≤ 0 mean the shapes touch or overlap: for spheres and capsules they are minus the
//! overlap of the radii along the closest core points; for boxes they are 0 or negative.

use nalgebra::{Matrix3, Vector3};

use crate::shape::{BoxShape, SceneObject, Shape};

type V3 = Vector3<f64>;

/// Golden-section steps for a box against a segment: the bracket shrinks to 0.618⁶⁰ ≈ 3e-13
/// of the segment.
const GOLDEN_STEPS: usize = 60;

/// The distance between the surfaces of `a` and `b`, m: exact for spheres and capsules,
/// a lower bound when a box is involved (see the module docs); ≤ 0 when they intersect.
/// NaN when a shape has NaN coordinates.
#[must_use]
pub fn shape_distance(a: &Shape, b: &Shape) -> f64 {
    match (Kind::of(a), Kind::of(b)) {
        (Kind::Swept(p0, p1, ra), Kind::Swept(q0, q1, rb)) => {
            segment_distance(&p0, &p1, &q0, &q1) - ra - rb
        }
        (Kind::Swept(p0, p1, r), Kind::Box(bx)) | (Kind::Box(bx), Kind::Swept(p0, p1, r)) => {
            segment_box_lower_bound(&p0, &p1, bx) - r
        }
        (Kind::Box(x), Kind::Box(y)) => box_box_lower_bound(x, y),
    }
}

/// The smallest [`shape_distance`] between an object of `a` and one of `b`, m; +∞ when
/// either list is empty. E.g. the robot's capsules against the operator's shapes.
#[must_use]
pub fn min_separation(a: &[SceneObject], b: &[SceneObject]) -> f64 {
    let mut min = f64::INFINITY;
    for x in a {
        for y in b {
            min = min.min(shape_distance(&x.shape, &y.shape));
        }
    }
    min
}

/// A shape as the distance code sees it.
enum Kind<'a> {
    /// A sphere or capsule: core segment and radius.
    Swept(V3, V3, f64),
    Box(&'a BoxShape),
}

impl<'a> Kind<'a> {
    fn of(shape: &'a Shape) -> Self {
        match shape {
            Shape::Sphere(s) => Kind::Swept(V3::from(s.center), V3::from(s.center), s.radius),
            Shape::Capsule(c) => Kind::Swept(V3::from(c.a), V3::from(c.b), c.radius),
            Shape::Box(b) => Kind::Box(b),
        }
    }
}

/// The distance between segments p0–p1 and q0–q1 (either may be a point).
fn segment_distance(p0: &V3, p1: &V3, q0: &V3, q1: &V3) -> f64 {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    let eps = 1e-300;
    let (s, t) = if a <= eps && e <= eps {
        (0.0, 0.0)
    } else if a <= eps {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= eps {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            // Closest point of the infinite lines, clamped to the first segment (any s for
            // parallel lines).
            let mut s = if denom > 0.0 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    ((p0 + d1 * s) - (q0 + d2 * t)).norm()
}

/// A box in its own frame: base → box rotation, centre and half extents.
struct BoxFrame {
    to_box: Matrix3<f64>,
    center: V3,
    half: V3,
}

impl BoxFrame {
    fn new(b: &BoxShape) -> Self {
        Self {
            to_box: b.rotation_matrix().transpose(),
            center: V3::from(b.center),
            half: V3::from(b.size) * 0.5,
        }
    }

    /// Exact distance from a base-frame point to the solid box (0 inside).
    fn point_distance(&self, p: &V3) -> f64 {
        let local = self.to_box * (p - self.center);
        let excess = local.abs() - self.half;
        excess.sup(&V3::zeros()).norm()
    }
}

/// A lower bound of the distance from segment p0–p1 to the box, within 1e-9 m of the true
/// value: golden-section search on the convex t ↦ dist(p0 + t·(p1 − p0), box), then the
/// best value minus |p1 − p0| times the half-width of the last bracket (the function is
/// |p1 − p0|-Lipschitz in t).
fn segment_box_lower_bound(p0: &V3, p1: &V3, b: &BoxShape) -> f64 {
    let bx = BoxFrame::new(b);
    let d = p1 - p0;
    let len = d.norm();
    let f = |t: f64| bx.point_distance(&(p0 + d * t));
    if len == 0.0 {
        return f(0.0);
    }
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let mut x1 = hi - ratio * (hi - lo);
    let mut x2 = lo + ratio * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..GOLDEN_STEPS {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - ratio * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + ratio * (hi - lo);
            f2 = f(x2);
        }
    }
    let best = f1.min(f2).min(f(0.0)).min(f(1.0));
    (best - len * (hi - lo)).max(0.0)
}

/// The largest separating-axis gap of two boxes (a lower bound of their distance; ≤ 0 when
/// they overlap).
fn box_box_lower_bound(x: &BoxShape, y: &BoxShape) -> f64 {
    let (rx, ry) = (x.rotation_matrix(), y.rotation_matrix());
    let (hx, hy) = (V3::from(x.size) * 0.5, V3::from(y.size) * 0.5);
    let between = V3::from(y.center) - V3::from(x.center);
    let radius = |r: &Matrix3<f64>, h: &V3, n: &V3| {
        (0..3).map(|i| h[i] * r.column(i).dot(n).abs()).sum::<f64>()
    };
    let gap = |n: &V3| between.dot(n).abs() - radius(&rx, &hx, n) - radius(&ry, &hy, n);
    let mut best = f64::NEG_INFINITY;
    for i in 0..3 {
        best = best.max(gap(&rx.column(i).into_owned()));
        best = best.max(gap(&ry.column(i).into_owned()));
        for j in 0..3 {
            let n = rx.column(i).cross(&ry.column(j));
            let norm = n.norm();
            // Parallel edges: their cross product is no axis (the face normals cover it).
            if norm > 1e-9 {
                best = best.max(gap(&(n / norm)));
            }
        }
    }
    best
}
