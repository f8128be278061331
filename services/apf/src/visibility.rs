//! What the robot hides from a camera (not in the thesis, whose controller reads one
//! camera).
//!
//! The segmentation removes the robot's own pixels, and the depth space takes the space
//! behind them as free (Flacco's reading: a link does not occlude obstacles for itself).
//! With one camera nothing can be done about that. With several, a camera that sees an
//! obstacle only *through* the robot — the obstacle's rim around an arm, while another
//! camera shows the obstacle in front of it — reports a distance larger than the true
//! one, and the fusion, which takes the largest lower bound, must not take it
//! ([`crate::FusedField`]). [`robot_hides`] tells whether the robot stands between a
//! camera and a point another camera reports as an obstacle.

use dapf_kinematics::{closest_on_segment, WorldCapsule};
use nalgebra::Vector3;

/// Added to every capsule's radius: the segmentation's robot filter removes a margin
/// around the robot (`segmentation.robot.margin_m`, 0.03 m, and `dilate_px`), m.
pub const SHADOW_MARGIN_M: f64 = 0.05;

/// The point of segment `a`–`b` nearest to the line through `eye` along unit `u`.
fn closest_to_line(
    eye: &Vector3<f64>,
    u: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
) -> Vector3<f64> {
    let d = b - a;
    let w = a - eye;
    let (dd, du) = (d.dot(&d), d.dot(u));
    let denom = dd - du * du;
    if denom < 1e-12 {
        return *a;
    }
    let s = ((w.dot(u) * du - w.dot(&d)) / denom).clamp(0.0, 1.0);
    a + d * s
}

/// Whether the robot's capsules `robot` (each grown by [`SHADOW_MARGIN_M`]) stand between
/// a camera at `eye` and `point`, so that the camera cannot see it. A point inside the
/// robot (within a capsule's own radius) is no obstacle: nothing hides it. A capsule
/// counts when the line of sight passes through it before reaching the point.
#[must_use]
pub fn robot_hides(eye: &Vector3<f64>, robot: &[WorldCapsule], point: &Vector3<f64>) -> bool {
    let to_point = point - eye;
    let l = to_point.norm();
    if !l.is_finite() {
        return true; // No number: nothing is certain.
    }
    if l < 1e-9 {
        return false;
    }
    if robot
        .iter()
        .any(|c| (point - closest_on_segment(point, &c.a, &c.b)).norm() <= c.radius_m)
    {
        return false;
    }
    let u = to_point / l;
    robot.iter().any(|c| {
        let x = closest_to_line(eye, &u, &c.a, &c.b);
        let along = (x - eye).dot(&u).clamp(0.0, l);
        let on_sight = eye + u * along;
        // The capsule's axis point nearest the sight line; the sight line's point
        // nearest that (within the segment eye–point, not beyond the point).
        let gap = (closest_on_segment(&x, eye, point) - x)
            .norm()
            .min((on_sight - x).norm());
        gap < c.radius_m + SHADOW_MARGIN_M && along < l
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capsule(a: [f64; 3], b: [f64; 3], radius_m: f64) -> WorldCapsule {
        WorldCapsule {
            a: a.into(),
            b: b.into(),
            radius_m,
        }
    }

    #[test]
    fn a_link_on_the_line_of_sight_hides_a_point_one_beside_or_behind_does_not() {
        let eye = Vector3::new(0.0, -3.0, 0.0);
        let p = Vector3::zeros();
        // A link 1 m in front of the point, across the line of sight: hidden.
        let front = capsule([-0.2, -1.0, 0.0], [0.2, -1.0, 0.0], 0.05);
        assert!(robot_hides(&eye, &[front], &p));
        // 0.2 m beside the line of sight (more than 0.05 + the margin): seen.
        let beside = capsule([0.2, -1.0, -0.2], [0.2, -1.0, 0.2], 0.05);
        assert!(!robot_hides(&eye, &[beside], &p));
        // Behind the point: it hides nothing in front of it.
        let behind = capsule([-0.2, 1.0, 0.0], [0.2, 1.0, 0.0], 0.05);
        assert!(!robot_hides(&eye, &[behind], &p));
        // A point inside a link is no obstacle to hide.
        let around = capsule([-0.2, 0.0, 0.0], [0.2, 0.0, 0.0], 0.05);
        assert!(!robot_hides(&eye, &[front, around], &p));
        // Just beyond the link's surface, behind it as the camera sees it: hidden.
        assert!(robot_hides(&eye, &[around], &Vector3::new(0.0, 0.06, 0.0)));
        // No number, no trust.
        assert!(robot_hides(&eye, &[], &Vector3::new(f64::NAN, 0.0, 0.0)));
    }
}
