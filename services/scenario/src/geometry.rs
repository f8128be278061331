//! Where the scenes' obstacles may come from: an approach direction towards a point of the
//! robot body that keeps the aimed part the nearest one and puts no part of the arm in the
//! obstacle's shadow as the camera sees it (the depth space counts occluded space as
//! occupied, so a shadowed link would read a distance of 0 and the script, not the
//! controller, would set the result).

use dapf_depth_space::Camera;
use dapf_kinematics::closest_on_segment;
use dapf_scene::{SceneObject, Shape};
use nalgebra::Vector3;

/// A body capsule: axis end points and radius, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyCapsule {
    /// One end of the axis.
    pub a: Vector3<f64>,
    /// The other end.
    pub b: Vector3<f64>,
    /// Radius, m.
    pub radius: f64,
}

/// The capsules of a body's scene objects (spheres as zero-length capsules; boxes, which
/// no robot body has, are skipped).
#[must_use]
pub fn capsules(objects: &[SceneObject]) -> Vec<BodyCapsule> {
    objects
        .iter()
        .filter_map(|o| match o.shape {
            Shape::Capsule(c) => Some(BodyCapsule {
                a: c.a.into(),
                b: c.b.into(),
                radius: c.radius,
            }),
            Shape::Sphere(s) => Some(BodyCapsule {
                a: s.center.into(),
                b: s.center.into(),
                radius: s.radius,
            }),
            Shape::Box(_) => None,
        })
        .collect()
}

/// What an approach must keep, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ApproachRules {
    /// The obstacle sphere's radius.
    pub radius_m: f64,
    /// Nearest and farthest distance of the sphere's centre from the aimed point that are
    /// checked (the pushed-in end and the edge of the APF's range).
    pub centre_range_m: (f64, f64),
    /// The aimed part is the body within this distance of the aimed point.
    pub aimed_within_m: f64,
    /// Every other part must be this much farther from the sphere than the aimed part.
    pub nearest_margin_m: f64,
    /// Every part of the arm must clear the sphere's shadow by this much (and the sphere's
    /// centre must be in view, not hidden by the arm).
    pub shadow_margin_m: f64,
    /// The sphere's lowest point stays this high or higher.
    pub floor_z_m: f64,
}

/// How well direction `dir` (unit) towards `target` keeps `rules` with `body` seen from
/// `camera`: the smallest margin over the checked centres (negative when a rule is broken).
#[must_use]
pub fn approach_margin(
    body: &[BodyCapsule],
    camera: &Camera,
    target: &Vector3<f64>,
    dir: &Vector3<f64>,
    rules: &ApproachRules,
) -> f64 {
    let eye = camera.to_base(&Vector3::zeros());
    let r = rules.radius_m;
    let (near, far) = rules.centre_range_m;
    let steps = ((far - near) / 0.02).ceil().max(1.0) as usize;
    let mut margin = f64::INFINITY;
    for k in 0..=steps {
        let c = target + dir * (near + (far - near) * k as f64 / steps as f64);
        margin = margin.min(c.z - r - rules.floor_z_m);
        // In view: in front of the camera and inside the image.
        let p = camera.to_camera(&c);
        let i = camera.intrinsics();
        let Some((u, v)) = camera.project(&p) else {
            return -1.0;
        };
        // Pixels from the image border, as metres at the sphere's depth.
        let border = u
            .min(f64::from(i.width) - u)
            .min(v)
            .min(f64::from(i.height) - v);
        margin = margin.min(border * p.z / i.fx);
        // The aimed part is the nearest.
        let mut aimed = f64::INFINITY;
        let mut other = f64::INFINITY;
        for cap in body {
            let q = closest_on_segment(&c, &cap.a, &cap.b);
            let d = (c - q).norm() - cap.radius - r;
            if (q - target).norm() <= rules.aimed_within_m {
                aimed = aimed.min(d);
            } else {
                other = other.min(d);
            }
        }
        margin = margin.min(other - aimed - rules.nearest_margin_m);
        for cap in body {
            // No part in the shadow: every ray from the camera to the capsule's axis
            // passes the sphere by more than both radii; and the sphere's centre is in
            // sight: the capsule's axis keeps more than its radius from the ray to it.
            let n = ((cap.b - cap.a).norm() / 0.01).ceil().max(1.0) as usize;
            for j in 0..=n {
                let s = cap.a + (cap.b - cap.a) * (j as f64 / n as f64);
                let shadow = (c - closest_on_segment(&c, &eye, &s)).norm();
                let sight = (s - closest_on_segment(&s, &eye, &c)).norm();
                margin = margin
                    .min(shadow - r - cap.radius - rules.shadow_margin_m)
                    .min(sight - cap.radius - rules.shadow_margin_m);
            }
        }
    }
    margin
}

/// The share of capsule `cap`'s axis (sampled every 1 cm) that a sphere of radius `r` at
/// `centre` hides from a camera at `eye`: the ray from the eye to the axis point passes
/// within `r` of the centre, the sphere in front of the point.
#[must_use]
pub fn shadowed_share(cap: &BodyCapsule, eye: &Vector3<f64>, centre: &Vector3<f64>, r: f64) -> f64 {
    let n = ((cap.b - cap.a).norm() / 0.01).ceil().max(1.0) as usize;
    let hidden = (0..=n)
        .filter(|&j| {
            let s = cap.a + (cap.b - cap.a) * (j as f64 / n as f64);
            (centre - eye).norm() < (s - eye).norm()
                && (centre - closest_on_segment(centre, eye, &s)).norm() < r
        })
        .count();
    hidden as f64 / (n + 1) as f64
}
