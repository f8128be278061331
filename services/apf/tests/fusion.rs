//! The fusion of several cameras ([`FusedField`]) on constructed frames: a box seen by two
//! cameras, each frame ray-cast here, independently of the renderer.
//!
//! - A point the box hides from camera A (its depth-space distance ≈ 0: occluded space is
//!   occupied) but camera B sees clear of it gets B's larger bound.
//! - A point inside the box gets 0 from both, and 0 fused.
//! - A camera's larger bound is refuted when the robot hides from it a nearer obstacle
//!   another camera saw (answers constructed by hand).
//! - Over 2000 random points: each camera that covers a point gives a lower bound on its
//!   true distance to the box (within the frames' half-pixel sampling), and the fused
//!   distance is the largest of those bounds (the smallest answer when no camera covers
//!   the point).

use dapf_apf::{DistanceField, FusedField};
use dapf_depth_space::{Camera, DepthImage, DepthSpace, DistanceQuery, Intrinsics};
use dapf_testkit::camera::{look_at, mm_camera};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const INTRINSICS: Intrinsics = Intrinsics {
    fx: 150.0,
    fy: 150.0,
    cx: 159.5,
    cy: 119.5,
    width: 320,
    height: 240,
};

/// The obstacle: an axis-aligned box, base frame, m.
const LO: [f64; 3] = [-0.15, -0.6, 0.85];
const HI: [f64; 3] = [0.15, -0.5, 1.15];

fn true_distance(p: &Vector3<f64>) -> f64 {
    (0..3)
        .map(|i| (LO[i] - p[i]).max(0.0).max(p[i] - HI[i]))
        .map(|d| d * d)
        .sum::<f64>()
        .sqrt()
}

/// The box in `camera`'s depth image (mm; 0 = nothing): the slab intersection of every
/// pixel's ray.
fn frame(camera: &Camera) -> Vec<u16> {
    let (w, h) = (INTRINSICS.width, INTRINSICS.height);
    let pose = camera.pose();
    let eye = pose.translation.vector;
    let mut depth = vec![0u16; (w * h) as usize];
    for v in 0..h {
        for u in 0..w {
            let ray_cam = Vector3::new(
                (f64::from(u) - INTRINSICS.cx) / INTRINSICS.fx,
                (f64::from(v) - INTRINSICS.cy) / INTRINSICS.fy,
                1.0,
            );
            let dir = pose.rotation * ray_cam;
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            for i in 0..3 {
                let (a, b) = ((LO[i] - eye[i]) / dir[i], (HI[i] - eye[i]) / dir[i]);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
            // Camera-frame depth of the hit is t (the ray's z component is 1).
            if t0 <= t1 && t0 > 0.0 {
                depth[(v * w + u) as usize] = (t0 * 1000.0).round() as u16;
            }
        }
    }
    depth
}

fn space(camera: &Camera) -> DepthSpace {
    let data = frame(camera);
    assert!(data.iter().any(|&d| d > 0), "the box is in view");
    let mut space = DepthSpace::new(INTRINSICS.width, INTRINSICS.height).unwrap();
    let image = DepthImage::new(INTRINSICS.width, INTRINSICS.height, &data).unwrap();
    space.update(camera, &image).unwrap();
    space
}

fn cameras() -> (DepthSpace, DepthSpace) {
    let target = Vector3::new(0.0, 0.0, 1.0);
    // A looks along +y: the box stands between it and the target.
    let a = mm_camera(INTRINSICS, look_at(Vector3::new(0.0, -2.0, 1.0), target));
    // B looks along −x: it sees the box beside the target.
    let b = mm_camera(INTRINSICS, look_at(Vector3::new(2.0, 0.0, 1.0), target));
    (space(&a), space(&b))
}

fn query(p: Vector3<f64>) -> DistanceQuery {
    DistanceQuery {
        point: p,
        rho_m: 0.8,
        mean: true,
    }
}

#[test]
fn a_point_hidden_from_one_camera_gets_the_bound_of_the_camera_that_sees_it() {
    let (a, b) = cameras();
    let fields: [&dyn DistanceField; 2] = [&a, &b];
    let fused = FusedField::new(&fields);
    let q = query(Vector3::new(0.0, 0.0, 1.0));
    assert!(a.covers(&q) && b.covers(&q));
    let (da, db, df) = (a.query(&q), b.query(&q), fused.distance(&q));
    println!(
        "A {:.3} m, B {:.3} m, fused {:.3} m, true 0.5 m",
        da.d_min_m, db.d_min_m, df.d_min_m
    );
    assert!(
        da.d_min_m < 0.05,
        "the box hides the point from A: {}",
        da.d_min_m
    );
    assert!(
        db.d_min_m > 0.4 && db.d_min_m <= 0.5 + 1e-3,
        "B sees it clear: {}",
        db.d_min_m
    );
    assert_eq!(df, db, "B's distance, nearest point and mean");
    // The repulsion direction is B's: away from the box, along +y.
    assert!(df.nearest.y > 0.0 && df.nearest.y > df.nearest.x.abs());
    // What A saw on its line of sight to the point is the box's face towards it, 0.5 m
    // in front of the point (the space behind it A only counts as occupied); B's line of
    // sight through the point measures nothing.
    let s = a.surface_on_sight(&q.point).expect("A sees the box there");
    assert!((s.y - LO[1]).abs() < 0.01 && s.x.abs() < 0.01, "{s:?}");
    assert_eq!(b.surface_on_sight(&q.point), None);
}

#[test]
fn a_point_inside_the_obstacle_is_at_zero_in_every_camera_and_fused() {
    let (a, b) = cameras();
    let fields: [&dyn DistanceField; 2] = [&a, &b];
    let q = query(Vector3::new(0.0, -0.55, 1.0));
    assert_eq!(a.query(&q).d_min_m, 0.0);
    assert_eq!(b.query(&q).d_min_m, 0.0);
    assert_eq!(FusedField::new(&fields).distance(&q).d_min_m, 0.0);
}

#[test]
fn the_fused_distance_is_the_largest_lower_bound() {
    let (a, b) = cameras();
    let fields: [&dyn DistanceField; 2] = [&a, &b];
    let fused = FusedField::new(&fields);
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let (mut covered_by_both, mut by_one, mut by_none) = (0, 0, 0);
    let mut excess = f64::NEG_INFINITY;
    for _ in 0..2000 {
        let p = Vector3::new(
            rng.random_range(-0.8..0.8),
            rng.random_range(-1.2..0.6),
            rng.random_range(0.3..1.7),
        );
        let q = query(p);
        let truth = true_distance(&p);
        let answers: Vec<_> = [&a, &b]
            .iter()
            .map(|s| (s.covers(&q), s.query(&q)))
            .collect();
        for (covers, d) in &answers {
            // Within the sampling of the frames: a pixel holds the box where its centre ray
            // hits it, so a face seen at a grazing angle ends in the image up to half a
            // pixel's stretch along it short of its edge (a few cm at these ranges).
            if *covers && truth + 0.05 <= q.rho_m {
                excess = excess.max(d.d_min_m - truth);
                assert!(
                    d.d_min_m <= truth + 0.05,
                    "{p:?}: {} > true {truth}",
                    d.d_min_m
                );
            }
        }
        let bounds: Vec<f64> = answers
            .iter()
            .filter(|(c, _)| *c)
            .map(|(_, d)| d.d_min_m)
            .collect();
        let expected = if bounds.is_empty() {
            answers
                .iter()
                .map(|(_, d)| d.d_min_m)
                .fold(f64::INFINITY, f64::min)
        } else {
            bounds.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        };
        let f = fused.distance(&q);
        assert_eq!(f.d_min_m, expected, "{p:?}");
        // The nearest point, the mean vector and the count all come from the camera chosen.
        assert!(answers.iter().any(|(_, d)| *d == f), "{p:?}: {f:?}");
        match bounds.len() {
            2 => covered_by_both += 1,
            1 => by_one += 1,
            _ => by_none += 1,
        }
    }
    println!(
        "covered by both {covered_by_both}, by one {by_one}, by none {by_none}; \
         largest excess of a camera's distance over the true one {excess:.4} m"
    );
    assert!(
        covered_by_both > 100 && by_one > 100,
        "the sample exercises both rules"
    );
}

#[test]
fn one_camera_fused_is_that_camera() {
    let (a, _) = cameras();
    let fields: [&dyn DistanceField; 1] = [&a];
    let fused = FusedField::new(&fields);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..500 {
        let q = query(Vector3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-1.0..3.0),
        ));
        assert_eq!(fused.distance(&q), a.query(&q));
    }
}

/// A camera reduced to its answers: a distance, whether it covers the point, what the
/// robot hides from it, the surface it saw.
struct Answers {
    d: f64,
    nearest: Vector3<f64>,
    covers: bool,
    /// Points within this distance of `hidden_at` are hidden from it by the robot.
    hidden_at: Option<Vector3<f64>>,
}

impl DistanceField for Answers {
    fn distance(&self, _: &DistanceQuery) -> dapf_depth_space::PointDistance {
        dapf_depth_space::PointDistance {
            d_min_m: self.d,
            nearest: self.nearest,
            mean: self.nearest,
            count: 1,
        }
    }
    fn covers(&self, _: &DistanceQuery) -> bool {
        self.covers
    }
    fn hides(&self, point: &Vector3<f64>) -> bool {
        self.hidden_at.is_some_and(|h| (h - point).norm() < 0.01)
    }
}

#[test]
fn a_bound_that_sees_a_nearer_obstacle_only_through_the_robot_is_refuted() {
    let q = query(Vector3::new(0.0, 0.0, 1.0));
    // A: an obstacle surface 0.1 m from the point (nearest vector P − O). B: nothing
    // within 0.3 m.
    let o = Vector3::new(0.0, 0.1, 1.0);
    let a = Answers {
        d: 0.1,
        nearest: q.point - o,
        covers: true,
        hidden_at: None,
    };
    let b_sees = Answers {
        d: 0.3,
        nearest: Vector3::new(0.3, 0.0, 0.0),
        covers: true,
        hidden_at: None,
    };
    // B looked at A's obstacle and saw it free: B's larger bound stands.
    let fields: [&dyn DistanceField; 2] = [&a, &b_sees];
    assert_eq!(FusedField::new(&fields).distance(&q).d_min_m, 0.3);
    // The robot hides A's obstacle from B: B's bound is refuted, A's stands.
    let b_blind = Answers {
        hidden_at: Some(o),
        ..b_sees
    };
    let fields: [&dyn DistanceField; 2] = [&a, &b_blind];
    let fused = FusedField::new(&fields).distance(&q);
    assert_eq!(fused.d_min_m, 0.1);
    assert_eq!(fused.nearest, q.point - o, "A's nearest point");
    // An obstacle A saw farther than B's bound does not refute it.
    let far = Vector3::new(0.0, 0.5, 1.0);
    let a_far = Answers {
        d: 0.1,
        nearest: q.point - far,
        covers: true,
        hidden_at: None,
    };
    let b_blind_far = Answers {
        hidden_at: Some(far),
        ..b_sees
    };
    let fields: [&dyn DistanceField; 2] = [&a_far, &b_blind_far];
    assert_eq!(FusedField::new(&fields).distance(&q).d_min_m, 0.3);
}
