//! Several cameras' obstacle frames as one distance field (not in the thesis, whose
//! controller reads one camera; its SUPSI cell had two, §8.2).
//!
//! A camera's depth-space distance (eq. 5.3–5.5) counts everything it cannot see behind an
//! obstacle as occupied, so where it sees the whole ρ-ball of a control point
//! ([`DistanceField::covers`]) its distance is a lower bound on the true one. The largest
//! of several lower bounds is one too, and the tightest: the fused distance of a control
//! point is the largest distance over the cameras that cover it, with the nearest point
//! and the mean vector (eq. 5.10) of the camera that gives it.
//!
//! Except where the robot is in the way. The robot filter takes what the robot hides from
//! a camera as free, so a camera that sees an obstacle only through the arm reports a
//! distance larger than the true one. A camera's bound is therefore taken only when the
//! nearer obstacles the other cameras have seen for the same control point are not hidden
//! from it by the robot ([`DistanceField::hides`]): then it has looked at them and seen
//! them free. What another camera has seen is the surface it measured on its line of
//! sight to its nearest point ([`DistanceField::surface_on_sight`]) — the space behind
//! that surface counts as occupied but was never seen, so it is no evidence against a
//! camera that sees into it. A surface inside the robot is no obstacle. When a bound is
//! refuted, the next smaller one is tried.
//!
//! A point that no camera covers has no bound; it gets the smallest distance any camera
//! gives (the cautious choice, and with one camera exactly that camera's answer, as
//! before fusion).
//!
//! The mean vector (eq. 5.10, asked for the TCP) is the costliest part of a query, and only
//! the chosen camera's is used: with several cameras it is computed for that camera alone,
//! once the choice is made, without searching its nearest point again
//! ([`DistanceField::with_mean`]).

use dapf_depth_space::{DistanceQuery, PointDistance};

use crate::controller::DistanceField;
use crate::stage::MAX_CAMERAS;

/// The fields of several cameras (their latest fresh frames) as one; at most
/// [`MAX_CAMERAS`] are read.
#[derive(Clone, Copy)]
pub struct FusedField<'a> {
    fields: &'a [&'a dyn DistanceField],
}

impl<'a> FusedField<'a> {
    /// The fusion of `fields` (none: nothing is near).
    #[must_use]
    pub fn new(fields: &'a [&'a dyn DistanceField]) -> Self {
        Self {
            fields: &fields[..fields.len().min(MAX_CAMERAS)],
        }
    }
}

impl DistanceField for FusedField<'_> {
    fn distance(&self, query: &DistanceQuery) -> PointDistance {
        let n = self.fields.len();
        // The choice needs no mean: it is asked of the chosen camera afterwards.
        let nearest_only = DistanceQuery {
            mean: query.mean && n == 1,
            ..*query
        };
        let mut d = [PointDistance::none(); MAX_CAMERAS];
        let mut covers = [false; MAX_CAMERAS];
        for (i, field) in self.fields.iter().enumerate() {
            (d[i], covers[i]) = field.distance_covered(&nearest_only);
        }
        // Camera `b`'s bound stands unless a nearer point another camera reports is one
        // the robot hides from `b`.
        let stands = |b: usize| {
            (0..n).all(|a| {
                // (NaN never refutes: a distance is never NaN.)
                if a == b || d[a].d_min_m.total_cmp(&d[b].d_min_m).is_ge() {
                    return true;
                }
                // What `a` saw on its line of sight to its nearest point: closer than `b`'s
                // bound, and hidden from `b` by the robot, it refutes `b`.
                let seen = self.fields[a].surface_on_sight(&(query.point - d[a].nearest));
                !seen.is_some_and(|o| {
                    (query.point - o).norm() < d[b].d_min_m && self.fields[b].hides(&o)
                })
            })
        };
        let mut bound: Option<usize> = None;
        for b in (0..n).filter(|&b| covers[b]) {
            if bound.is_none_or(|k| d[b].d_min_m > d[k].d_min_m) && stands(b) {
                bound = Some(b);
            }
        }
        let cautious = (0..n).min_by(|&a, &b| d[a].d_min_m.total_cmp(&d[b].d_min_m));
        match bound.or(cautious) {
            None => PointDistance::none(),
            Some(k) if query.mean && n > 1 => self.fields[k].with_mean(query, &d[k]),
            Some(k) => d[k],
        }
    }

    fn covers(&self, query: &DistanceQuery) -> bool {
        self.fields.iter().any(|f| f.covers(query))
    }
}
