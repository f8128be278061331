//! Depth-space distance: hand-computed cases, the fast path against the reference on
//! random rendered scenes, and no allocation in `DepthSpace::query`.

mod common;

use common::{render, Shape};
use dapf_depth_space::{
    reference_distance, Camera, DepthImage, DepthSpace, DepthSpaceError, DistanceQuery, Frame,
    Intrinsics, PointDistance,
};
use dapf_testkit::{count_thread_allocations, look_at, look_at_rolled, CountingAlloc};
use nalgebra::{Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// fx = fy = 100, principal point (cx, cy), millimetre depth.
fn camera(width: u32, height: u32, cx: f64, cy: f64, pose: Frame) -> Camera {
    let i = Intrinsics {
        fx: 100.0,
        fy: 100.0,
        cx,
        cy,
        width,
        height,
    };
    Camera::new(i, pose, 0.001).unwrap()
}

/// A 9×9 camera at the base origin (optical frame = base frame), principal point (4, 4).
fn small() -> Camera {
    camera(9, 9, 4.0, 4.0, Frame::identity())
}

/// An image with the given `(u, v, raw)` pixels.
fn pixels(cam: &Camera, set: &[(u32, u32, u16)]) -> Vec<u16> {
    let w = cam.intrinsics().width;
    let mut data = vec![0; (w * cam.intrinsics().height) as usize];
    for &(u, v, raw) in set {
        data[(v * w + u) as usize] = raw;
    }
    data
}

fn q(point: Vector3<f64>, rho_m: f64, mean: bool) -> DistanceQuery {
    DistanceQuery { point, rho_m, mean }
}

/// Both paths on one frame.
fn both(cam: &Camera, data: &[u16], query: &DistanceQuery) -> (PointDistance, PointDistance) {
    let i = cam.intrinsics();
    let image = DepthImage::new(i.width, i.height, data).unwrap();
    let mut space = DepthSpace::new(i.width, i.height).unwrap();
    space.update(cam, &image).unwrap();
    (reference_distance(cam, &image, query), space.query(query))
}

fn assert_vec(got: &Vector3<f64>, want: [f64; 3]) {
    let want = Vector3::from(want);
    assert!((got - want).norm() < 1e-12, "got {got:?}, want {want:?}");
}

/// Checks both paths against a hand-computed nearest `d = P − O` (camera = base frame).
fn assert_nearest(cam: &Camera, data: &[u16], p: [f64; 3], rho: f64, want: [f64; 3]) {
    for mean in [false, true] {
        let (r, f) = both(cam, data, &q(Vector3::from(p), rho, mean));
        for got in [r, f] {
            assert!(got.found(), "{got:?}");
            assert_vec(&got.nearest, want);
            assert!((got.d_min_m - Vector3::from(want).norm()).abs() < 1e-12);
        }
    }
}

#[test]
fn pixel_behind_the_point() {
    // P on the ray of pixel (4, 4), 0.2 m in front of its surface.
    let cam = small();
    assert_nearest(
        &cam,
        &pixels(&cam, &[(4, 4, 1000)]),
        [0.0, 0.0, 0.8],
        0.4,
        [0.0, 0.0, -0.2],
    );
}

#[test]
fn frustum_clamp_inside_the_cell() {
    // P projects to (4.125, 3.75), inside pixel (4, 4)'s cell: ô = (4.125, 3.75) (eq. 5.4),
    // O = (0.125·1.0/100, −0.25·1.0/100, 1.0).
    let cam = small();
    assert_nearest(
        &cam,
        &pixels(&cam, &[(4, 4, 1000)]),
        [0.001, -0.002, 0.8],
        0.4,
        [0.001 - 0.00125, -0.002 + 0.0025, -0.2],
    );
}

#[test]
fn frustum_clamp_to_the_nearer_cell_edge() {
    // Pixel (6, 4) at P's depth: ô = (5.5, 4), O = (1.5·0.8/100, 0, 0.8).
    let cam = small();
    assert_nearest(
        &cam,
        &pixels(&cam, &[(6, 4, 800)]),
        [0.0, 0.0, 0.8],
        0.4,
        [-0.012, 0.0, 0.0],
    );
    // Pixel (4, 1), farther: ô = (4, 1.5), O = (0, −2.5·1.0/100, 1.0).
    assert_nearest(
        &cam,
        &pixels(&cam, &[(4, 1, 1000)]),
        [0.0, 0.0, 0.8],
        0.4,
        [0.0, 0.025, -0.2],
    );
}

#[test]
fn occluded_space_counts_as_occupied() {
    let cam = small();
    let p = [0.0, 0.0, 0.8];
    // Pixel (6, 4) at 0.5 m occludes the space behind it: ô_d = p_d (Fig. 5.7), not 0.5.
    assert_nearest(
        &cam,
        &pixels(&cam, &[(6, 4, 500)]),
        p,
        0.4,
        [-0.012, 0.0, 0.0],
    );
    // The same pixel behind P is not: O = (1.5·1.0/100, 0, 1.0).
    assert_nearest(
        &cam,
        &pixels(&cam, &[(6, 4, 1000)]),
        p,
        0.4,
        [-0.015, 0.0, -0.2],
    );
    // P in the shadow of its own pixel: distance 0.
    assert_nearest(&cam, &pixels(&cam, &[(4, 4, 500)]), p, 0.4, [0.0, 0.0, 0.0]);
}

#[test]
fn distance_above_rho_is_ignored() {
    let cam = small();
    let data = pixels(&cam, &[(6, 4, 800)]); // 0.012 m from P
    let p = Vector3::new(0.0, 0.0, 0.8);
    for mean in [false, true] {
        let (r, f) = both(&cam, &data, &q(p, 0.0119, mean));
        assert_eq!(r, PointDistance::none());
        assert_eq!(f, PointDistance::none());
        let (r, f) = both(&cam, &data, &q(p, 0.0121, mean));
        assert!(r.found() && f.found());
        assert_eq!((r.count, f.count), (u32::from(mean), u32::from(mean)));
    }
}

#[test]
fn mean_and_count() {
    let cam = small();
    // d = (0, 0, −0.2) and (−0.012, 0, 0); pixel (0, 8) at 3 m is beyond ρ.
    let data = pixels(&cam, &[(4, 4, 1000), (6, 4, 800), (0, 8, 3000)]);
    let p = Vector3::new(0.0, 0.0, 0.8);
    let (r, f) = both(&cam, &data, &q(p, 0.3, true));
    for got in [r, f] {
        assert_eq!(got.count, 2);
        assert_vec(&got.mean, [-0.006, 0.0, -0.1]);
        assert_vec(&got.nearest, [-0.012, 0.0, 0.0]);
    }
    let (r, f) = both(&cam, &data, &q(p, 0.3, false));
    for got in [r, f] {
        assert_eq!((got.count, got.mean), (0, Vector3::zeros()));
        assert_vec(&got.nearest, [-0.012, 0.0, 0.0]);
    }
}

#[test]
fn vectors_are_in_the_base_frame() {
    // Camera at (2, 0, 1) looking along −x: optical z = −x, x = +y, y = −z (base).
    let pose = look_at(Vector3::new(2.0, 0.0, 1.0), Vector3::new(0.0, 0.0, 1.0));
    let cam = camera(9, 9, 4.0, 4.0, pose);
    let data = pixels(&cam, &[(4, 4, 1000), (6, 4, 800)]);
    let p = Vector3::new(1.2, 0.0, 1.0); // (0, 0, 0.8) in the camera frame
    let (r, f) = both(&cam, &data, &q(p, 0.3, true));
    for got in [r, f] {
        // Camera-frame nearest (−0.012, 0, 0) is −0.012 along base y.
        assert_vec(&got.nearest, [0.0, -0.012, 0.0]);
        // Camera-frame mean (−0.006, 0, −0.1): −0.006 along y, 0.1 along +x.
        assert_vec(&got.mean, [0.1, -0.006, 0.0]);
    }
}

#[test]
fn point_nearer_than_rho_to_the_camera() {
    // p_d − ρ ≤ 0 (eq. 5.5 would search the whole image). Pixel (0, 0) at 0.2 m: ô = (0.5, 0.5), O = (−3.5·0.2/100, same, 0.2).
    let cam = small();
    assert_nearest(
        &cam,
        &pixels(&cam, &[(0, 0, 200)]),
        [0.0, 0.0, 0.05],
        0.3,
        [0.007, 0.007, -0.15],
    );
}

#[test]
fn region_of_interest_is_a_superset_off_the_axis() {
    // P 45° off the axis: p_x = 150. Pixel 163 at 1.07 m yields ô = (162.5, 4) (eq. 5.4),
    // O = (−0.875·1.07, 0, 1.07), 0.0947 m from P: within ρ = 0.1, but its cell lies outside
    // p_x + ρ·f_x/(p_d − ρ) = 161.1 (eq. 5.5 read as a half-width on each side).
    let cam = camera(500, 9, 250.0, 4.0, Frame::identity());
    let data = pixels(&cam, &[(163, 4, 1070)]);
    let (px, _) = cam.project(&Vector3::new(-1.0, 0.0, 1.0)).unwrap();
    assert!(163.0 - 0.5 > px + 0.1 * cam.intrinsics().fx / (1.0 - 0.1));
    let d = [-1.0 + 0.875 * 1.07, 0.0, 1.0 - 1.07];
    assert!(Vector3::from(d).norm() < 0.1);
    assert_nearest(&cam, &data, [-1.0, 0.0, 1.0], 0.1, d);
}

#[test]
fn invalid_queries_find_nothing() {
    let cam = small();
    let data = pixels(&cam, &[(4, 4, 1000), (0, 0, 300)]);
    let p = Vector3::new(0.0, 0.0, 0.8);
    let bad = [
        q(Vector3::new(f64::NAN, 0.0, 0.8), 0.4, true),
        q(Vector3::new(0.0, f64::INFINITY, 0.8), 0.4, true),
        q(p, f64::NAN, true),
        q(p, f64::INFINITY, true),
        q(p, -0.1, true),
        q(Vector3::new(0.0, 0.0, -0.1), 0.4, true), // behind the camera
        q(Vector3::new(0.0, 0.0, 0.0), 0.4, true),  // on the camera plane
        q(Vector3::new(100.0, 0.0, 1.0), 0.4, true), // far outside the field of view
        q(Vector3::new(0.0, 0.0, 1e-300), 0.0, true),
    ];
    for query in bad {
        let (r, f) = both(&cam, &data, &query);
        assert_eq!(r, PointDistance::none(), "{query:?}");
        assert_eq!(f, PointDistance::none(), "{query:?}");
    }
    // ρ = 0 finds only a zero distance (P in a pixel's shadow).
    let (r, f) = both(&cam, &data, &q(Vector3::new(0.0, 0.0, 1.5), 0.0, true));
    assert_eq!((r.d_min_m, r.count), (0.0, 1));
    assert_eq!((f.d_min_m, f.count), (0.0, 1));
    // No frame yet.
    let space = DepthSpace::new(9, 9).unwrap();
    assert_eq!(space.query(&q(p, 0.4, true)), PointDistance::none());
}

#[test]
fn size_errors() {
    assert_eq!(
        DepthSpace::new(0, 480).unwrap_err(),
        DepthSpaceError::Size {
            width: 0,
            height: 480
        }
    );
    assert!(DepthSpace::new(8193, 1).is_err());
    let cam = small();
    let data = pixels(&cam, &[(4, 4, 1000)]);
    let image = DepthImage::new(9, 9, &data).unwrap();
    let mut space = DepthSpace::new(9, 9).unwrap();
    space.update(&cam, &image).unwrap();
    let other = vec![0; 80];
    let err = space
        .update(&cam, &DepthImage::new(10, 8, &other).unwrap())
        .unwrap_err();
    assert_eq!(
        err,
        DepthSpaceError::ImageSize {
            expected_width: 9,
            expected_height: 9,
            width: 10,
            height: 8
        }
    );
    let cam10 = camera(10, 8, 4.0, 4.0, Frame::identity());
    let mut space10 = DepthSpace::new(9, 9).unwrap();
    assert!(matches!(
        space10.update(&cam10, &image),
        Err(DepthSpaceError::CameraSize { .. })
    ));
    // The previous frame survives a rejected update.
    assert!(space
        .query(&q(Vector3::new(0.0, 0.0, 0.8), 0.4, false))
        .found());
}

/// A random scene: camera looking at the workspace, 1–5 spheres and boxes, some speckle;
/// `width × height` px.
fn scene(rng: &mut ChaCha8Rng, data: &mut [u16], width: u32, height: u32) -> Camera {
    let centre = Vector3::new(0.0, 0.0, 0.8);
    let (dist, az, el) = (
        rng.random_range(1.2..3.5),
        rng.random_range(-3.2..3.2f64),
        rng.random_range(-0.2..0.7f64),
    );
    let eye = centre + dist * Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
    let target = centre + Vector3::from_fn(|_, _| rng.random_range(-0.3..0.3));
    let pose = look_at_rolled(eye, target, rng.random_range(-0.3..0.3));
    let intrinsics = Intrinsics {
        fx: rng.random_range(580.0..640.0),
        fy: rng.random_range(580.0..640.0),
        cx: f64::from(width / 2) + rng.random_range(-20.0..20.0),
        cy: f64::from(height / 2) + rng.random_range(-20.0..20.0),
        width,
        height,
    };
    let scale = if rng.random_bool(0.5) {
        0.001
    } else {
        0.000_25
    };
    let cam = Camera::new(intrinsics, pose, scale).unwrap();
    let shapes: Vec<Shape> = (0..rng.random_range(1..=5))
        .map(|_| {
            let c = centre + Vector3::from_fn(|_, _| rng.random_range(-0.8..0.8));
            if rng.random_bool(0.4) {
                Shape::Sphere {
                    centre: c,
                    radius: rng.random_range(0.05..0.4),
                }
            } else {
                let axis =
                    Unit::new_normalize(Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)));
                Shape::Cuboid {
                    centre: c,
                    half: Vector3::from_fn(|_, _| rng.random_range(0.03..0.5)),
                    rotation: Rotation3::from_axis_angle(&axis, rng.random_range(-3.2..3.2)),
                }
            }
        })
        .collect();
    render(&cam, &shapes, data);
    // Speckle and holes.
    for _ in 0..rng.random_range(0..200) {
        let k = rng.random_range(0..data.len());
        data[k] = if rng.random_bool(0.5) {
            0
        } else {
            rng.random_range(1..(4.0 / scale) as u16)
        };
    }
    cam
}

/// Query points: near rendered surfaces, in the workspace, far away, behind the camera,
/// nearer than ρ to the camera, and on a pixel edge.
fn queries(rng: &mut ChaCha8Rng, cam: &Camera, data: &[u16]) -> Vec<DistanceQuery> {
    let i = *cam.intrinsics();
    let mut points = Vec::new();
    let filled: Vec<usize> = (0..data.len()).filter(|&k| data[k] != 0).collect();
    for _ in 0..5 {
        if let Some(&k) = filled.get(rng.random_range(0..filled.len().max(1))) {
            let (u, v) = ((k as u32 % i.width) as f64, (k as u32 / i.width) as f64);
            let o = cam.backproject(u, v, f64::from(data[k]) * cam.depth_scale_m());
            let off = Vector3::from_fn(|_, _| rng.random_range(-0.4..0.4));
            points.push(cam.to_base(&(o + off)));
        }
    }
    // In the occluded space behind a surface, where whole blocks lie nearer than the
    // point (DepthSpace's row-by-row sums), once on a pixel edge.
    for edge in [0.0, 0.0, 0.5] {
        if let Some(&k) = filled.get(rng.random_range(0..filled.len().max(1))) {
            let (u, v) = ((k as u32 % i.width) as f64, (k as u32 / i.width) as f64);
            let behind = f64::from(data[k]) * cam.depth_scale_m() + rng.random_range(0.02..0.6);
            points.push(cam.to_base(&cam.backproject(u + edge, v, behind)));
        }
    }
    points.push(Vector3::from_fn(|r, _| {
        rng.random_range(-1.0..1.0) + if r == 2 { 0.8 } else { 0.0 }
    }));
    points.push(Vector3::new(5.0, -4.0, 3.0));
    points.push(cam.to_base(&Vector3::new(0.1, 0.0, -0.3)));
    points.push(cam.to_base(&Vector3::new(
        rng.random_range(-0.05..0.05),
        rng.random_range(-0.05..0.05),
        rng.random_range(0.01..0.1),
    )));
    // On the edge between columns 300 and 301 and rows 200 and 201.
    let z = rng.random_range(0.8..2.5);
    points.push(cam.to_base(&cam.backproject(300.5, 200.5, z)));
    points
        .into_iter()
        .map(|point| q(point, rng.random_range(0.1..0.6), true))
        .collect()
}

fn assert_same(fast: &PointDistance, reference: &PointDistance, mean: bool, what: &str) {
    if reference.found() {
        assert!(
            (fast.d_min_m - reference.d_min_m).abs() <= 1e-9,
            "{what}: d_min {} vs reference {}",
            fast.d_min_m,
            reference.d_min_m
        );
        let same = (fast.nearest - reference.nearest).norm() <= 1e-9;
        let tie = (fast.nearest.norm() - reference.d_min_m).abs() <= 1e-9;
        assert!(
            same || tie,
            "{what}: nearest {:?} vs reference {:?}",
            fast.nearest,
            reference.nearest
        );
    } else {
        assert!(
            !fast.found(),
            "{what}: fast found {fast:?}, reference nothing"
        );
        assert_eq!(fast.nearest, Vector3::zeros(), "{what}");
    }
    if mean {
        assert_eq!(fast.count, reference.count, "{what}: count");
        assert!(
            (fast.mean - reference.mean).norm() <= 1e-9,
            "{what}: mean {:?} vs reference {:?}",
            fast.mean,
            reference.mean
        );
    } else {
        assert_eq!((fast.count, fast.mean), (0, Vector3::zeros()), "{what}");
    }
}

/// A brute-force scan of the whole image, written independently of the crate, to check
/// that the reference's region of interest never drops a pixel within ρ.
fn brute_force(cam: &Camera, data: &[u16], query: &DistanceQuery) -> (f64, u32) {
    let i = cam.intrinsics();
    let p = cam.to_camera(&query.point);
    if p.z <= 0.0 {
        return (f64::INFINITY, 0);
    }
    let (px, py) = (i.fx * p.x / p.z + i.cx, i.fy * p.y / p.z + i.cy);
    let (mut best, mut count) = (f64::INFINITY, 0);
    for (k, &raw) in data.iter().enumerate() {
        if raw == 0 {
            continue;
        }
        let (u, v) = ((k as u32 % i.width) as f64, (k as u32 / i.width) as f64);
        let od = f64::from(raw) * cam.depth_scale_m();
        let z = od.max(p.z);
        let x = (px.max(u - 0.5).min(u + 0.5) - i.cx) * z / i.fx;
        let y = (py.max(v - 0.5).min(v + 0.5) - i.cy) * z / i.fy;
        let d = (p - Vector3::new(x, y, z)).norm();
        if d <= query.rho_m {
            count += 1;
            best = best.min(d);
        }
    }
    (best, count)
}

#[test]
fn fast_path_equals_reference_on_random_scenes() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut data = vec![0u16; 640 * 480];
    let mut space = DepthSpace::new(640, 480).unwrap();
    let (mut found, mut total) = (0, 0);
    for s in 0..200 {
        let cam = scene(&mut rng, &mut data, 640, 480);
        let image = DepthImage::new(640, 480, &data).unwrap();
        space.update(&cam, &image).unwrap();
        for (k, query) in queries(&mut rng, &cam, &data).into_iter().enumerate() {
            let reference = reference_distance(&cam, &image, &query);
            total += 1;
            found += usize::from(reference.found());
            assert_same(
                &space.query(&query),
                &reference,
                true,
                &format!("scene {s} query {k}"),
            );
            // One projection answers both.
            assert_eq!(
                space.query_covered(&query),
                (space.query(&query), space.covers(&query)),
                "scene {s} query {k}"
            );
            let nearest_only = DistanceQuery {
                mean: false,
                ..query
            };
            assert_same(
                &space.query(&nearest_only),
                &reference,
                false,
                &format!("scene {s} query {k}, no mean"),
            );
            // The mean alone, given the nearest point, is the whole answer.
            assert_eq!(
                space.with_mean(&query, &space.query(&nearest_only)),
                space.query(&query),
                "scene {s} query {k}, mean given the nearest point"
            );
            if s % 10 == 0 && k % 3 == 0 {
                let (best, count) = brute_force(&cam, &data, &query);
                assert_eq!(
                    count, reference.count,
                    "scene {s} query {k}: brute-force count"
                );
                assert!(best == reference.d_min_m || (best - reference.d_min_m).abs() <= 1e-9);
            }
        }
    }
    // The scenes must exercise both outcomes.
    assert!(
        found > total / 3 && found < total,
        "{found} of {total} queries found something"
    );
}

/// A frame whose sides are no multiple of the 8-px tiles (the last tile column and row
/// lie partly outside the image) gives the reference's answers too.
#[test]
fn fast_path_equals_reference_on_frames_of_odd_size() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (w, h) = (613, 457);
    let mut data = vec![0u16; (w * h) as usize];
    let mut space = DepthSpace::new(w, h).unwrap();
    let mut found = 0;
    for s in 0..40 {
        let cam = scene(&mut rng, &mut data, w, h);
        let image = DepthImage::new(w, h, &data).unwrap();
        space.update(&cam, &image).unwrap();
        // Something in the last, partial tile column and row.
        data[(h * w - 1) as usize] = 1000;
        let image = DepthImage::new(w, h, &data).unwrap();
        space.update(&cam, &image).unwrap();
        let mut all = queries(&mut rng, &cam, &data);
        all.push(DistanceQuery {
            point: cam.to_base(&cam.backproject(f64::from(w - 1), f64::from(h - 1), 1.1)),
            rho_m: 0.3,
            mean: true,
        });
        for (k, query) in all.into_iter().enumerate() {
            let reference = reference_distance(&cam, &image, &query);
            found += usize::from(reference.found());
            assert_same(
                &space.query(&query),
                &reference,
                true,
                &format!("odd-size scene {s} query {k}"),
            );
        }
    }
    assert!(found > 40, "{found} queries found something");
}

#[test]
fn query_does_not_allocate() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut data = vec![0u16; 640 * 480];
    let mut space = DepthSpace::new(640, 480).unwrap();
    let mut checked = 0;
    for _ in 0..5 {
        let cam = scene(&mut rng, &mut data, 640, 480);
        let qs = queries(&mut rng, &cam, &data);
        let image = DepthImage::new(640, 480, &data).unwrap();
        let (found, allocations) = count_thread_allocations(|| {
            space.update(&cam, &image).unwrap();
            let mut found = 0;
            for query in &qs {
                found += usize::from(space.query(query).found());
                found += usize::from(
                    space
                        .query(&DistanceQuery {
                            mean: false,
                            ..*query
                        })
                        .found(),
                );
            }
            found
        });
        assert_eq!(allocations, 0, "update or query allocated");
        checked += found;
    }
    assert!(checked > 0);
}
