//! The fast, exact depth-space distance: a per-frame block pyramid searched per query.
//!
//! [`DepthSpace::update`] copies each obstacle frame into 8×8 tiles and builds a quadtree of
//! blocks, each with its non-empty pixel count, min/max raw depth and the exact integer sums
//! `Σ raw`, `Σ u·raw`, `Σ v·raw`, `Σ u`, `Σ v` over its non-empty pixels; and, per image row,
//! the count and `Σ u` of the non-empty pixels before each 8-px segment, with each segment's
//! mask of non-empty pixels (so a run of a row has its count and `Σ u` in O(1)).
//!
//! [`DepthSpace::query`] bounds, for each block, the distance from P to every obstacle
//! point its pixels can yield: those points lie in the convex frustum chunk spanned by the
//! block's clamped subpixels (eq. 5.4a–b) and depths `[max(min, p_d), max(max, p_d)]`
//! (eq. 5.4c with occlusion). The lower bound is the distance to that chunk's axis-aligned
//! box, the upper bound the farthest of its 8 vertices.
//!
//! - Nearest: best-first depth-first search; a block whose lower bound exceeds ρ or the best
//!   distance so far (plus 1 nm of slack for rounding) cannot improve the answer and is
//!   skipped. Leaves are evaluated per pixel with the reference's own expression.
//! - Count and mean (eq. 5.10): a block beyond ρ is skipped; a block entirely within ρ
//!   (upper bound below ρ − 1 nm) whose pixels share one clamp case in x and in y (entirely
//!   left of, right of, or in P's column; likewise rows) and one occlusion case (all
//!   occluded, or none) adds its sums in O(1), because there `P − O` is linear in
//!   `u`, `v`, `raw`. The children of a block entirely within ρ need no more bounds, and
//!   such a leaf with mixed cases is summed per pixel without distance checks. Leaves that
//!   straddle ρ are evaluated per pixel with the reference's expression, so the count is
//!   exact; the mean differs from the reference's only by summation order (~1e-15 m).
//! - A block whose every pixel is nearer than P (P in the space it occludes) is summed row by
//!   row instead, whatever its size: all its obstacle points sit at P's depth, so the pixels
//!   within ρ in a row are two runs beside P's column, whose ends the reference's own test
//!   finds and whose sums the row's prefix sums give (`DepthSpace::add_occluded`). This is
//!   the case of a TCP that reaches behind a person, where the mean is costliest.
//!
//! Everything searched lives in fixed-size stack arrays: a query does not allocate.

use crate::distance::{norm_sq, Probe, Rect};
use crate::{Camera, DepthImage, DistanceQuery, PointDistance};

/// Leaf block side, px.
const LEAF: u32 = 8;
const W: usize = LEAF as usize;
const LEAF_SHIFT: u32 = 3;
/// Rounding allowance of the block bounds, m (computed bounds are off by ~1e-14 m).
const SLACK_M: f64 = 1e-9;
// A segment's mask of non-empty pixels is a `u8`.
const _: () = assert!(LEAF == 8);

/// `BITS[m]`: how many bits `m` has set, and the sum of their indices.
const BITS: [[u8; 2]; 256] = {
    let mut t = [[0u8; 2]; 256];
    let mut m = 0;
    while m < 256 {
        let mut k = 0;
        while k < 8 {
            if m & (1 << k) != 0 {
                t[m][0] += 1;
                t[m][1] += k as u8;
            }
            k += 1;
        }
        m += 1;
    }
    t
};
/// Search stack capacity: 1 + 3 per level, 11 levels for 8192 px.
const STACK: usize = 64;

/// Why [`DepthSpace`] rejected its input.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DepthSpaceError {
    /// The size asked of [`DepthSpace::new`] is empty or above 8192 px on a side.
    #[error("depth space size {width}x{height} must be 1..=8192 on each side")]
    Size {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The image does not have the size the depth space was built for.
    #[error("image is {width}x{height}, the depth space was built for {expected_width}x{expected_height}")]
    ImageSize {
        /// Built-for width, px.
        expected_width: u32,
        /// Built-for height, px.
        expected_height: u32,
        /// Image width, px.
        width: u32,
        /// Image height, px.
        height: u32,
    },
    /// The camera's intrinsics describe another image size.
    #[error(
        "camera intrinsics are for {camera_width}x{camera_height}, the image is {width}x{height}"
    )]
    CameraSize {
        /// Intrinsics width, px.
        camera_width: u32,
        /// Intrinsics height, px.
        camera_height: u32,
        /// Image width, px.
        width: u32,
        /// Image height, px.
        height: u32,
    },
}

/// Statistics of the non-empty pixels of one block.
#[derive(Clone, Copy, Debug)]
struct Node {
    n: u32,
    /// `u16::MAX` when empty.
    min_raw: u16,
    max_raw: u16,
    s_raw: u64,
    s_uraw: u64,
    s_vraw: u64,
    s_u: u64,
    s_v: u64,
}

impl Node {
    const EMPTY: Self = Self {
        n: 0,
        min_raw: u16::MAX,
        max_raw: 0,
        s_raw: 0,
        s_uraw: 0,
        s_vraw: 0,
        s_u: 0,
        s_v: 0,
    };

    fn merge(&mut self, o: &Self) {
        self.n += o.n;
        self.min_raw = self.min_raw.min(o.min_raw);
        self.max_raw = self.max_raw.max(o.max_raw);
        self.s_raw += o.s_raw;
        self.s_uraw += o.s_uraw;
        self.s_vraw += o.s_vraw;
        self.s_u += o.s_u;
        self.s_v += o.s_v;
    }
}

/// One pyramid level: `w × h` blocks of `LEAF << level` px at `offset` in `nodes`.
#[derive(Clone, Copy, Debug)]
struct Level {
    w: u32,
    h: u32,
    offset: usize,
}

/// A block on the search stack.
#[derive(Clone, Copy, Debug)]
struct Entry {
    level: u32,
    i: u32,
    j: u32,
    lb_sq: f64,
    /// Entirely within ρ and the region of interest (as its parent was).
    inside: bool,
}

const NO_ENTRY: Entry = Entry {
    level: 0,
    i: 0,
    j: 0,
    lb_sq: 0.0,
    inside: false,
};

/// Flacco's depth space of one obstacle frame, preprocessed for fast exact queries.
///
/// Allocated once for an image size; [`update`](Self::update) once per frame (no
/// allocation), then any number of [`query`](Self::query) calls (no allocation), each equal
/// to [`reference_distance`](crate::reference_distance) on the same frame (see the module
/// docs for the tolerances). Until the first successful update every query finds nothing.
#[derive(Clone, Debug)]
pub struct DepthSpace {
    width: u32,
    height: u32,
    camera: Option<Camera>,
    /// Tiles of `LEAF × LEAF` px, tile-row-major; pixels outside the image are 0.
    tiles: Vec<u16>,
    levels: Vec<Level>,
    nodes: Vec<Node>,
    /// Per image row, one entry per 8-px segment and one past the last: the count and the
    /// sum of the columns of the row's non-empty pixels before that segment.
    before: Vec<[u32; 2]>,
    /// Per image row and segment, bit `k` set when pixel `k` of the segment is non-empty.
    masks: Vec<u8>,
    /// One row's non-empty flags, padded with 0 to whole segments (scratch of `update`).
    flags: Vec<u8>,
}

impl DepthSpace {
    /// Buffers for `width × height` frames.
    pub fn new(width: u32, height: u32) -> Result<Self, DepthSpaceError> {
        // 8192 px keep a row's sum of columns (at most 8192 · 8191 / 2) in u32.
        if width == 0 || height == 0 || width > 8192 || height > 8192 {
            return Err(DepthSpaceError::Size { width, height });
        }
        let (mut w, mut h) = (width.div_ceil(LEAF), height.div_ceil(LEAF));
        let tiles = vec![0; (w * h * LEAF * LEAF) as usize];
        let segments = w;
        let mut levels = Vec::new();
        let mut offset = 0;
        loop {
            levels.push(Level { w, h, offset });
            offset += (w * h) as usize;
            if w == 1 && h == 1 {
                break;
            }
            (w, h) = (w.div_ceil(2), h.div_ceil(2));
        }
        Ok(Self {
            width,
            height,
            camera: None,
            tiles,
            levels,
            nodes: vec![Node::EMPTY; offset],
            before: vec![[0; 2]; (height * (segments + 1)) as usize],
            masks: vec![0; (height * segments) as usize],
            flags: vec![0; (segments * LEAF) as usize],
        })
    }

    /// Width, px.
    #[must_use]
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, px.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The camera of the last successful [`update`](Self::update).
    #[must_use]
    pub fn camera(&self) -> Option<&Camera> {
        self.camera.as_ref()
    }

    /// Preprocesses a new obstacle frame seen by `camera`. On error the previous frame is
    /// kept.
    pub fn update(&mut self, camera: &Camera, image: &DepthImage) -> Result<(), DepthSpaceError> {
        let (width, height) = (image.width(), image.height());
        if (width, height) != (self.width, self.height) {
            return Err(DepthSpaceError::ImageSize {
                expected_width: self.width,
                expected_height: self.height,
                width,
                height,
            });
        }
        let i = camera.intrinsics();
        if (i.width, i.height) != (width, height) {
            return Err(DepthSpaceError::CameraSize {
                camera_width: i.width,
                camera_height: i.height,
                width,
                height,
            });
        }
        self.camera = Some(*camera);
        let leaf = self.levels[0];
        self.nodes[..leaf.w as usize * leaf.h as usize].fill(Node::EMPTY);
        let data = image.data();
        for v in 0..height {
            let row = &data[(v * width) as usize..((v + 1) * width) as usize];
            let (tj, dv) = (v >> LEAF_SHIFT, v & (LEAF - 1));
            // Whole segments as fixed-size arrays (the copy and the sums compile to a few
            // vector instructions); the last, partial one padded with 0, as the tiles are
            // outside the image.
            let mut chunks = row.chunks_exact(W);
            let mut ti = 0;
            for chunk in &mut chunks {
                let seg: [u16; W] = chunk.try_into().expect("a whole segment");
                self.add_segment(leaf, ti, tj, dv, v, &seg);
                ti += 1;
            }
            let rest = chunks.remainder();
            if !rest.is_empty() {
                let mut seg = [0u16; W];
                seg[..rest.len()].copy_from_slice(rest);
                self.add_segment(leaf, ti, tj, dv, v, &seg);
            }
            self.add_row_runs(v, row);
        }
        for l in 1..self.levels.len() {
            let (lo, hi) = (self.levels[l - 1], self.levels[l]);
            for j in 0..hi.h {
                for i in 0..hi.w {
                    let mut acc = Node::EMPTY;
                    for (ci, cj) in children(lo, i, j) {
                        acc.merge(&self.nodes[lo.offset + (cj * lo.w + ci) as usize]);
                    }
                    self.nodes[hi.offset + (j * hi.w + i) as usize] = acc;
                }
            }
        }
        Ok(())
    }

    /// Records the masks of row `v`'s segments and the count and `Σ u` of its non-empty
    /// pixels before each segment.
    fn add_row_runs(&mut self, v: u32, row: &[u16]) {
        let segments = self.levels[0].w as usize;
        let v = v as usize;
        // One flag byte per pixel first (a few vector instructions), then each segment's
        // eight flags gathered into a mask by one multiplication: bit k of the product's
        // top byte is byte k of the flags, and nothing else reaches that byte.
        for (f, &r) in self.flags.iter_mut().zip(row) {
            *f = u8::from(r != 0);
        }
        let masks = &mut self.masks[v * segments..(v + 1) * segments];
        let before = &mut self.before[v * (segments + 1)..(v + 1) * (segments + 1)];
        let mut acc = [0u32; 2];
        for (s, (m, f)) in masks.iter_mut().zip(self.flags.chunks_exact(W)).enumerate() {
            let f: [u8; W] = f.try_into().expect("a whole segment");
            let mask = (u64::from_le_bytes(f).wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8;
            *m = mask;
            before[s] = acc;
            let [n, su] = BITS[usize::from(mask)];
            acc[0] += u32::from(n);
            acc[1] += (s as u32) * LEAF * u32::from(n) + u32::from(su);
        }
        before[segments] = acc;
    }

    /// Copies one 8-px row segment of image row `v` into tile `(ti, tj)` (row `dv` of it)
    /// and adds its statistics to the leaf.
    #[inline(always)]
    fn add_segment(&mut self, leaf: Level, ti: u32, tj: u32, dv: u32, v: u32, seg: &[u16; W]) {
        let t = ((tj * leaf.w + ti) * LEAF * LEAF + dv * LEAF) as usize;
        self.tiles[t..t + W].copy_from_slice(seg);
        if seg.iter().fold(0, |a, &r| a | r) == 0 {
            return;
        }
        // Per-segment sums fit in u32: 8 · 65535 · 7 < 2³².
        let (mut n, mut mn, mut mx, mut sr, mut sur, mut su) =
            (0u32, u16::MAX, 0u16, 0u32, 0u32, 0u32);
        for (du, &r) in seg.iter().enumerate() {
            let nz = u32::from(r != 0);
            n += nz;
            mn = mn.min(if r != 0 { r } else { u16::MAX });
            mx = mx.max(r);
            sr += u32::from(r);
            sur += du as u32 * u32::from(r);
            su += du as u32 * nz;
        }
        let u0 = u64::from(ti * LEAF);
        let node = &mut self.nodes[(tj * leaf.w + ti) as usize];
        node.n += n;
        node.min_raw = node.min_raw.min(mn);
        node.max_raw = node.max_raw.max(mx);
        node.s_raw += u64::from(sr);
        node.s_uraw += u0 * u64::from(sr) + u64::from(sur);
        node.s_vraw += u64::from(v) * u64::from(sr);
        node.s_u += u0 * u64::from(n) + u64::from(su);
        node.s_v += u64::from(v) * u64::from(n);
    }

    /// Whether the last frame's camera sees the whole ρ-ball of `query`
    /// ([`covers`](crate::covers)); `false` before the first frame.
    #[must_use]
    pub fn covers(&self, query: &DistanceQuery) -> bool {
        self.camera
            .as_ref()
            .is_some_and(|c| crate::distance::covers(c, self.width, self.height, query))
    }

    /// The obstacle surface the last frame measured on the line of sight through `point`
    /// (base frame): the point of that line at the depth its pixel measured, base frame.
    /// For a point in the space behind an obstacle pixel, which the depth space counts as
    /// occupied without having seen it (eq. 5.3), the surface in front of it. `None` when
    /// the pixel measured nothing, `point` lies outside the image or behind the camera, or
    /// before the first frame.
    #[must_use]
    pub fn surface_on_sight(
        &self,
        point: &nalgebra::Vector3<f64>,
    ) -> Option<nalgebra::Vector3<f64>> {
        let camera = self.camera.as_ref()?;
        let p = camera.to_camera(point);
        let (u, v) = camera.project(&p)?;
        let (u, v) = (u.floor(), v.floor());
        if !(u >= 0.0 && v >= 0.0 && u < f64::from(self.width) && v < f64::from(self.height)) {
            return None;
        }
        let raw = self.raw(u as u32, v as u32);
        (raw != 0).then(|| camera.to_base(&(p * (f64::from(raw) * camera.depth_scale_m() / p.z))))
    }

    /// The count and `Σ u` of the non-empty pixels of row `v` left of column `u ≤ width`.
    #[inline(always)]
    fn before(&self, u: u32, v: u32) -> [u32; 2] {
        let segments = self.levels[0].w;
        let (s, k) = (u >> LEAF_SHIFT, u & (LEAF - 1));
        let at = self.before[(v * (segments + 1) + s) as usize];
        if k == 0 {
            return at;
        }
        let m = self.masks[(v * segments + s) as usize] & ((1 << k) - 1);
        let [n, su] = BITS[usize::from(m)];
        let n = u32::from(n);
        [at[0] + n, at[1] + s * LEAF * n + u32::from(su)]
    }

    /// The raw depth of pixel `(u, v)`, inside the image.
    fn raw(&self, u: u32, v: u32) -> u16 {
        let leaf = self.levels[0];
        self.tiles[(((v >> LEAF_SHIFT) * leaf.w + (u >> LEAF_SHIFT)) * LEAF * LEAF
            + (v & (LEAF - 1)) * LEAF
            + (u & (LEAF - 1))) as usize]
    }

    /// The distance of `query` to the last frame, exactly as
    /// [`reference_distance`](crate::reference_distance) computes it: `d_min_m` and
    /// `nearest` within 1e-9 m (`nearest` may name another pixel only when two tie within
    /// that), `count` equal, `mean` within 1e-9 m. Does not allocate.
    #[must_use]
    pub fn query(&self, query: &DistanceQuery) -> PointDistance {
        self.query_covered(query).0
    }

    /// [`query`](Self::query) and [`covers`](Self::covers) of `query` together, from one
    /// projection of the point.
    #[must_use]
    pub fn query_covered(&self, query: &DistanceQuery) -> (PointDistance, bool) {
        let Some(camera) = &self.camera else {
            return (PointDistance::none(), false);
        };
        let Some(probe) = Probe::new(camera, self.width, self.height, query) else {
            return (PointDistance::none(), false);
        };
        let (best_sq, best) = self.nearest(&probe);
        let (count, sum) = if query.mean && best_sq.is_finite() {
            self.sums(&probe)
        } else {
            (0, [0.0; 3])
        };
        (probe.finish(best_sq, best, count, sum), probe.covered)
    }

    /// [`query`](Self::query) of a query that asks for the mean, given the answer to the
    /// same query without it (`nearest`, from [`query`](Self::query) on this frame): only
    /// the count and the mean are searched for. Equal to `query(query)` (the nearest point
    /// is searched alike with and without the mean). Does not allocate.
    #[must_use]
    pub fn with_mean(&self, query: &DistanceQuery, nearest: &PointDistance) -> PointDistance {
        let probe = self
            .camera
            .as_ref()
            .and_then(|c| Probe::new(c, self.width, self.height, query));
        match probe {
            Some(probe) if query.mean && nearest.found() => {
                let (count, sum) = self.sums(&probe);
                PointDistance {
                    mean: probe.mean(count, sum),
                    count,
                    ..*nearest
                }
            }
            _ => *nearest,
        }
    }

    fn node(&self, level: u32, i: u32, j: u32) -> &Node {
        let l = self.levels[level as usize];
        &self.nodes[l.offset + (j * l.w + i) as usize]
    }

    /// The block's pixel rectangle, clipped to the image.
    fn rect(&self, level: u32, i: u32, j: u32) -> Rect {
        let s = LEAF << level;
        Rect {
            u0: i * s,
            u1: ((i + 1) * s).min(self.width) - 1,
            v0: j * s,
            v1: ((j + 1) * s).min(self.height) - 1,
        }
    }

    /// Best-first search for the nearest obstacle point: `(|d|², d)`, camera frame.
    fn nearest(&self, p: &Probe) -> (f64, [f64; 3]) {
        let mut best_sq = f64::INFINITY;
        let mut best = [0.0; 3];
        let mut limit_sq = sq(p.rho + SLACK_M);
        let mut stack = [NO_ENTRY; STACK];
        let mut len = self.roots(p, &mut stack);
        // Farthest first on the stack, so the nearest is searched first.
        stack[..len].sort_unstable_by(|a, b| b.lb_sq.total_cmp(&a.lb_sq));
        while len > 0 {
            len -= 1;
            let e = stack[len];
            if e.lb_sq > limit_sq {
                continue;
            }
            if e.level == 0 {
                let r = clip(&self.rect(0, e.i, e.j), &p.roi);
                self.leaf(p, e.i, e.j, &r, |valid, d| {
                    let d_sq = norm_sq(&d);
                    if valid && d_sq <= p.rho_sq && d_sq < best_sq {
                        best_sq = d_sq;
                        best = d;
                        limit_sq = sq(d_sq.sqrt() + SLACK_M);
                    }
                });
                continue;
            }
            let mut kids = [NO_ENTRY; 4];
            let mut k = 0;
            for (ci, cj) in children(self.levels[e.level as usize - 1], e.i, e.j) {
                if let Some(c) = self.entry(p, e.level - 1, ci, cj) {
                    if c.lb_sq <= limit_sq {
                        kids[k] = c;
                        k += 1;
                    }
                }
            }
            // Farthest first on the stack, so the nearest is searched first.
            kids[..k].sort_unstable_by(|a, b| b.lb_sq.total_cmp(&a.lb_sq));
            debug_assert!(len + k <= STACK);
            stack[len..len + k].copy_from_slice(&kids[..k]);
            len += k;
        }
        (best_sq, best)
    }

    /// Count and camera-frame sum of `d` over the obstacle pixels within ρ.
    fn sums(&self, p: &Probe) -> (u32, [f64; 3]) {
        let mut count = 0u32;
        let mut sum = [0.0; 3];
        let limit_sq = sq(p.rho + SLACK_M);
        let inner_sq = sq((p.rho - SLACK_M).max(0.0));
        let mut stack = [NO_ENTRY; STACK];
        let mut len = self.roots(p, &mut stack);
        while len > 0 {
            len -= 1;
            let e = stack[len];
            if e.lb_sq > limit_sq {
                continue;
            }
            let rect = self.rect(e.level, e.i, e.j);
            let node = self.node(e.level, e.i, e.j);
            if e.inside && self.add_block(p, &rect, node, &mut count, &mut sum) {
                continue;
            }
            if f64::from(node.max_raw) * p.scale < p.p.z {
                self.add_occluded(p, &clip(&rect, &p.roi), &mut count, &mut sum);
                continue;
            }
            if e.inside || (contains(&p.roi, &rect) && self.upper_sq(p, &rect, node) < inner_sq) {
                if !e.inside && self.add_block(p, &rect, node, &mut count, &mut sum) {
                    continue;
                }
                if e.level == 0 {
                    self.add_leaf(p, e.i, e.j, &rect, &mut count, &mut sum);
                    continue;
                }
                // Mixed cases: the children are inside too and need no bounds.
                let lo = self.levels[e.level as usize - 1];
                for (ci, cj) in children(lo, e.i, e.j) {
                    if self.node(e.level - 1, ci, cj).n > 0 {
                        debug_assert!(len < STACK);
                        stack[len] = Entry {
                            level: e.level - 1,
                            i: ci,
                            j: cj,
                            lb_sq: 0.0,
                            inside: true,
                        };
                        len += 1;
                    }
                }
                continue;
            }
            if e.level == 0 {
                let r = clip(&rect, &p.roi);
                self.leaf_batch(p, e.i, e.j, &r, |row| {
                    row.add_to(Some(p.rho_sq), &mut count, &mut sum);
                });
                continue;
            }
            for (ci, cj) in children(self.levels[e.level as usize - 1], e.i, e.j) {
                if let Some(c) = self.entry(p, e.level - 1, ci, cj) {
                    if c.lb_sq <= limit_sq {
                        debug_assert!(len < STACK);
                        stack[len] = c;
                        len += 1;
                    }
                }
            }
        }
        (count, sum)
    }

    /// The searches' first entries, into `stack`; returns how many. Rather than the whole
    /// image's block, the (at most 2 × 2) blocks of the lowest level whose blocks the region
    /// of interest spans at most two of in each direction: the levels above would only
    /// narrow down to them.
    fn roots(&self, p: &Probe, stack: &mut [Entry; STACK]) -> usize {
        let r = p.roi;
        let top = self.levels.len() as u32 - 1;
        let level = (0..top)
            .find(|&l| {
                let s = LEAF_SHIFT + l;
                (r.u1 >> s) - (r.u0 >> s) <= 1 && (r.v1 >> s) - (r.v0 >> s) <= 1
            })
            .unwrap_or(top);
        let s = LEAF_SHIFT + level;
        let mut len = 0;
        for j in r.v0 >> s..=r.v1 >> s {
            for i in r.u0 >> s..=r.u1 >> s {
                if let Some(e) = self.entry(p, level, i, j) {
                    stack[len] = e;
                    len += 1;
                }
            }
        }
        len
    }

    /// A search entry for a non-empty block meeting the region of interest.
    fn entry(&self, p: &Probe, level: u32, i: u32, j: u32) -> Option<Entry> {
        let node = self.node(level, i, j);
        if node.n == 0 {
            return None;
        }
        let r = self.rect(level, i, j);
        if r.u1 < p.roi.u0 || r.u0 > p.roi.u1 || r.v1 < p.roi.v0 || r.v0 > p.roi.v1 {
            return None;
        }
        let lb_sq = self.lower_sq(p, &clip(&r, &p.roi), node);
        Some(Entry {
            level,
            i,
            j,
            lb_sq,
            inside: false,
        })
    }

    /// Calls `f(valid, d)` for every pixel of leaf `(i, j)` in the rows of `r`, with `d`
    /// as the reference computes it (eq. 5.3, 5.4) and `valid` when the pixel is non-empty
    /// and in `r`'s columns (`d` is meaningless otherwise).
    #[inline(always)]
    fn leaf(&self, p: &Probe, i: u32, j: u32, r: &Rect, mut f: impl FnMut(bool, [f64; 3])) {
        self.leaf_rows(p, i, j, r, |a, b, cols, raw| {
            for k in 0..W {
                f(cols[k] & (raw[k] != 0), p.offset(a[k], b, raw[k]));
            }
        });
    }

    /// Calls `f(row)` for each row of leaf `(i, j)` in `r` with every pixel's `d` and
    /// `|d|²` evaluated branch-free, as the reference computes them.
    #[inline(always)]
    fn leaf_batch(&self, p: &Probe, i: u32, j: u32, r: &Rect, mut f: impl FnMut(&Row)) {
        let mut row = Row {
            valid: [false; W],
            d: [[0.0; W]; 3],
            d_sq: [0.0; W],
        };
        self.leaf_rows(p, i, j, r, |a, b, cols, raw| {
            for k in 0..W {
                let d = p.offset(a[k], b, raw[k]);
                row.valid[k] = cols[k] & (raw[k] != 0);
                row.d[0][k] = d[0];
                row.d[1][k] = d[1];
                row.d[2][k] = d[2];
                row.d_sq[k] = norm_sq(&d);
            }
            f(&row);
        });
    }

    /// Calls `f(slopes_x, slope_y, in_columns, raw)` for each row of leaf `(i, j)` in `r`.
    #[inline(always)]
    fn leaf_rows(
        &self,
        p: &Probe,
        i: u32,
        j: u32,
        r: &Rect,
        mut f: impl FnMut(&[f64; W], f64, &[bool; W], &[u16; W]),
    ) {
        let base = ((j * self.levels[0].w + i) * LEAF * LEAF) as usize;
        let (tu, tv) = (i * LEAF, j * LEAF);
        let a: [f64; W] = std::array::from_fn(|k| p.slope_x(tu + k as u32));
        let cols: [bool; W] = std::array::from_fn(|k| (r.u0..=r.u1).contains(&(tu + k as u32)));
        for v in r.v0..=r.v1 {
            let at = base + ((v - tv) * LEAF) as usize;
            let raw: &[u16; W] = self.tiles[at..at + W].try_into().expect("tile row");
            f(&a, p.slope_y(v), &cols, raw);
        }
    }

    /// Lower bound of `|P − O|²` over the obstacle points of `node`'s pixels in `r`.
    fn lower_sq(&self, p: &Probe, r: &Rect, node: &Node) -> f64 {
        let c = Chunk::new(p, r, node);
        let gap = |x: f64, lo: f64, hi: f64| {
            if x < lo {
                lo - x
            } else if x > hi {
                x - hi
            } else {
                0.0
            }
        };
        let (x_lo, x_hi) = span(c.a0, c.a1, c.z0, c.z1);
        let (y_lo, y_hi) = span(c.b0, c.b1, c.z0, c.z1);
        sq(gap(p.p.x, x_lo, x_hi)) + sq(gap(p.p.y, y_lo, y_hi)) + sq(gap(p.p.z, c.z0, c.z1))
    }

    /// Upper bound of `|P − O|²`: the farthest vertex of the (convex) frustum chunk.
    fn upper_sq(&self, p: &Probe, r: &Rect, node: &Node) -> f64 {
        let c = Chunk::new(p, r, node);
        let at = |z: f64| {
            sq(p.p.x - c.a0 * z).max(sq(p.p.x - c.a1 * z))
                + sq(p.p.y - c.b0 * z).max(sq(p.p.y - c.b1 * z))
                + sq(p.p.z - z)
        };
        at(c.z0).max(at(c.z1))
    }

    /// Adds a leaf entirely within ρ and the region of interest pixel by pixel, without
    /// the distance check, when its pixels mix clamp or occlusion cases.
    fn add_leaf(&self, p: &Probe, i: u32, j: u32, r: &Rect, count: &mut u32, sum: &mut [f64; 3]) {
        self.leaf_batch(p, i, j, r, |row| row.add_to(None, count, sum));
    }

    /// Adds the pixels within ρ of a block whose every obstacle pixel lies nearer than P,
    /// row by row. Their obstacle points all sit at P's depth (eq. 5.4c, Fig. 5.7), so
    /// whether a pixel is within ρ depends on its column and row alone. In a row, `d_x`
    /// falls from left to right and is positive left of P's column, negative right of it
    /// (eq. 5.4a), so the pixels within ρ left of P's column form a run ending there, those
    /// right of it a run starting there. Each run's far end is found with the reference's
    /// own test, from a guess solved for the ρ-circle; its count and its sum of `d` come
    /// from the row's prefix sums, since `d` is linear in `u` over the run. P's own column
    /// is taken as one pixel. `r` lies within the region of interest.
    fn add_occluded(&self, p: &Probe, r: &Rect, count: &mut u32, sum: &mut [f64; 3]) {
        let i = p.camera.intrinsics();
        let z = p.p.z;
        // The column holding P's image point (clamp(p_x, u − ½, u + ½) = p_x there),
        // clamped into the block's columns widened by one, so that it is a column
        // index whatever P's projection.
        let (lo, hi) = (i64::from(r.u0), i64::from(r.u1));
        let pc = ((p.px + 0.5).floor() as i64).clamp(lo - 1, hi + 1);
        // The two runs' column ranges: left of P's column and right of it.
        let (left_end, right_start) = (hi.min(pc - 1), lo.max(pc + 1));
        // Guesses for the runs' far ends: d_x ≤ h ⇔ u ≥ c_x − ½ + f_x (X − h)/Z on the
        // left, −d_x ≤ h ⇔ u ≤ c_x + ½ + f_x (X + h)/Z on the right.
        let (fz, cu) = (i.fx / z, i.cx + i.fx * p.p.x / z);
        // Counts and column sums, left run, right run; count and Σ d_y of all pixels.
        let (mut nl, mut sl, mut nr, mut sr) = (0u64, 0u64, 0u64, 0u64);
        let (mut n, mut sy) = (0u32, 0.0);
        // Σ d_x of the pixels in P's column.
        let mut centre_x = 0.0;
        for v in r.v0..=r.v1 {
            let b = p.slope_y(v);
            let dy = p.p.y - b * z;
            let dy_sq = dy * dy;
            if dy_sq > p.rho_sq {
                // `|d|² ≥ d_y²` for every pixel of the row.
                continue;
            }
            // The reference's test for column u of this row: any raw depth nearer than P
            // gives the same `d` (0 does).
            let within = |u: i64| norm_sq(&p.offset(p.slope_x(u as u32), b, 0)) <= p.rho_sq;
            let at = |u: i64| self.before(u as u32, v);
            let h = (p.rho_sq - dy_sq).sqrt() * fz;
            let mut row_n = 0;
            if lo <= left_end {
                let mut start = ((cu - h - 0.5) as i64 + 1).clamp(lo, left_end + 1);
                while start > lo && within(start - 1) {
                    start -= 1;
                }
                while start <= left_end && !within(start) {
                    start += 1;
                }
                if start <= left_end {
                    let (e0, e1) = (at(start), at(left_end + 1));
                    nl += u64::from(e1[0] - e0[0]);
                    sl += u64::from(e1[1] - e0[1]);
                    row_n += e1[0] - e0[0];
                }
            }
            if right_start <= hi {
                let mut end = ((cu + h + 0.5) as i64).clamp(right_start - 1, hi);
                while end < hi && within(end + 1) {
                    end += 1;
                }
                while end >= right_start && !within(end) {
                    end -= 1;
                }
                if end >= right_start {
                    let (e0, e1) = (at(right_start), at(end + 1));
                    nr += u64::from(e1[0] - e0[0]);
                    sr += u64::from(e1[1] - e0[1]);
                    row_n += e1[0] - e0[0];
                }
            }
            if (lo..=hi).contains(&pc) && at(pc + 1)[0] > at(pc)[0] {
                let d = p.offset(p.slope_x(pc as u32), b, 0);
                if norm_sq(&d) <= p.rho_sq {
                    row_n += 1;
                    centre_x += d[0];
                }
            }
            n += row_n;
            sy += f64::from(row_n) * dy;
        }
        // Σ (ô_x − c_x) over the runs, ô_x = u + ½ on the left, u − ½ on the right
        // (eq. 5.4a); the sums are exact integers below 2⁵³.
        let (nl, nr) = (nl as f64, nr as f64);
        let runs = sl as f64 + sr as f64 + 0.5 * (nl - nr) - i.cx * (nl + nr);
        *count += n;
        sum[0] += (nl + nr) * p.p.x - runs / i.fx * z + centre_x;
        sum[1] += sy;
    }

    /// Adds a block entirely within ρ in O(1) when `P − O` is linear over its pixels;
    /// `false` (nothing added) when it is not.
    fn add_block(
        &self,
        p: &Probe,
        r: &Rect,
        node: &Node,
        count: &mut u32,
        sum: &mut [f64; 3],
    ) -> bool {
        let (Some(sx), Some(sy)) = (Clamp::of(p.px, r.u0, r.u1), Clamp::of(p.py, r.v0, r.v1))
        else {
            return false;
        };
        let occluded = if f64::from(node.max_raw) * p.scale < p.p.z {
            true
        } else if f64::from(node.min_raw) * p.scale >= p.p.z {
            false
        } else {
            return false;
        };
        let i = p.camera.intrinsics();
        let n = f64::from(node.n);
        // Σ (ô − c)·ô_d over the block, per axis (eq. 5.3, 5.4).
        let axis = |cl: Clamp, c: f64, pc: f64, s_w: u64, s_wraw: u64| -> f64 {
            if occluded {
                p.p.z
                    * match cl {
                        Clamp::Edge(e) => s_w as f64 + (e - c) * n,
                        Clamp::Inside => (pc - c) * n,
                    }
            } else {
                p.scale
                    * match cl {
                        Clamp::Edge(e) => s_wraw as f64 + (e - c) * node.s_raw as f64,
                        Clamp::Inside => (pc - c) * node.s_raw as f64,
                    }
            }
        };
        let tx = axis(sx, i.cx, p.px, node.s_u, node.s_uraw);
        let ty = axis(sy, i.cy, p.py, node.s_v, node.s_vraw);
        let tz = if occluded {
            p.p.z * n
        } else {
            p.scale * node.s_raw as f64
        };
        *count += node.n;
        sum[0] += n * p.p.x - tx / i.fx;
        sum[1] += n * p.p.y - ty / i.fy;
        sum[2] += n * p.p.z - tz;
        true
    }
}

/// One leaf row as [`DepthSpace::leaf_batch`] evaluates it.
struct Row {
    valid: [bool; W],
    /// `d` per axis, camera frame.
    d: [[f64; W]; 3],
    d_sq: [f64; W],
}

impl Row {
    /// Adds the valid pixels with `|d|² ≤ limit_sq` (all valid ones when `None`).
    #[inline(always)]
    fn add_to(&self, limit_sq: Option<f64>, count: &mut u32, sum: &mut [f64; 3]) {
        let mut n = 0;
        let mut s = [0.0; 3];
        for k in 0..W {
            let hit = self.valid[k] & limit_sq.is_none_or(|l| self.d_sq[k] <= l);
            n += u32::from(hit);
            for (s, d) in s.iter_mut().zip(&self.d) {
                *s += if hit { d[k] } else { 0.0 };
            }
        }
        *count += n;
        for (a, b) in sum.iter_mut().zip(s) {
            *a += b;
        }
    }
}

/// The frustum chunk a block's obstacle points lie in, as `O = (a·z, b·z, z)` with
/// `a ∈ [a0, a1]`, `b ∈ [b0, b1]`, `z ∈ [z0, z1]` (camera frame).
struct Chunk {
    a0: f64,
    a1: f64,
    b0: f64,
    b1: f64,
    z0: f64,
    z1: f64,
}

impl Chunk {
    fn new(p: &Probe, r: &Rect, node: &Node) -> Self {
        let (z0, z1) = (
            (f64::from(node.min_raw) * p.scale).max(p.p.z),
            (f64::from(node.max_raw) * p.scale).max(p.p.z),
        );
        // The clamped subpixel is monotone in u and v (eq. 5.4a–b).
        Self {
            a0: p.slope_x(r.u0),
            a1: p.slope_x(r.u1),
            b0: p.slope_y(r.v0),
            b1: p.slope_y(r.v1),
            z0,
            z1,
        }
    }
}

/// How eq. 5.4a (or b) clamps P's coordinate for every pixel of a block.
#[derive(Clone, Copy)]
enum Clamp {
    /// `ô = w + e`: the block lies entirely on one side of P.
    Edge(f64),
    /// `ô = p`: the block is one column (row) containing P.
    Inside,
}

impl Clamp {
    fn of(pc: f64, w0: u32, w1: u32) -> Option<Self> {
        if pc >= f64::from(w1) + 0.5 {
            Some(Self::Edge(0.5))
        } else if pc <= f64::from(w0) - 0.5 {
            Some(Self::Edge(-0.5))
        } else if w0 == w1 {
            Some(Self::Inside)
        } else {
            None
        }
    }
}

/// Range of `a·z` over `a ∈ [a0, a1]`, `z ∈ [z0, z1]`, `0 < z0 ≤ z1`.
fn span(a0: f64, a1: f64, z0: f64, z1: f64) -> (f64, f64) {
    ((a0 * z0).min(a0 * z1), (a1 * z0).max(a1 * z1))
}

fn sq(x: f64) -> f64 {
    x * x
}

fn clip(r: &Rect, roi: &Rect) -> Rect {
    Rect {
        u0: r.u0.max(roi.u0),
        u1: r.u1.min(roi.u1),
        v0: r.v0.max(roi.v0),
        v1: r.v1.min(roi.v1),
    }
}

fn contains(outer: &Rect, r: &Rect) -> bool {
    outer.u0 <= r.u0 && r.u1 <= outer.u1 && outer.v0 <= r.v0 && r.v1 <= outer.v1
}

/// The existing children of block `(i, j)` in the level below, `lo`.
fn children(lo: Level, i: u32, j: u32) -> impl Iterator<Item = (u32, u32)> {
    (0..4)
        .map(move |k| (2 * i + (k & 1), 2 * j + (k >> 1)))
        .filter(move |&(ci, cj)| ci < lo.w && cj < lo.h)
}
