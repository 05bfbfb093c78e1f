//! Step (2) of the search through refractive windows, as OpenPTV searches: epipolar curves,
//! the graph of epipolar partners, and its cliques (one centre a camera, every two partners).

use nalgebra::Vector2;
use primas_calib::{Camera, Vec3};

use super::faces::{self, Face, FaceTable, TABLE_PROJECTIONS};
use super::{Blob, Candidates, Grid, Matcher, parallel_map, spare};

impl Matcher<'_> {
    /// Through refractive windows: every camera pair's unused centres within the epipolar
    /// tolerance of each other, found along the epipolar curves of the lower camera's rays
    /// (`rays`: each view's ray in the object medium).
    pub(super) fn epipolar_graph(
        &self,
        used: &[Vec<bool>],
        grids: &[Grid],
        rays: &[Vec<Option<(Vec3, Vec3)>>],
        parallel: bool,
    ) -> EpipolarGraph {
        let cams = self.rig.cameras;
        let n_cams = used.len();
        let tol = self.options.epipolar_tol_px;
        let counts: Vec<usize> = used.iter().map(Vec::len).collect();
        let camera_pairs: Vec<(usize, usize)> =
            (0..n_cams).flat_map(|a| (a + 1..n_cams).map(move |b| (a, b))).collect();
        // The centres that can be no partner, used or without a ray: skipped by the grid's
        // search rather than filtered from what it finds.
        let excluded: Vec<Vec<bool>> = used
            .iter()
            .zip(rays)
            .map(|(used, rays)| used.iter().zip(rays).map(|(&u, r)| u || r.is_none()).collect())
            .collect();
        let curve_ends: usize = camera_pairs
            .iter()
            .map(|&(a, _)| 2 * rays[a].iter().zip(&excluded[a]).filter(|&(r, &x)| r.is_some() && !x).count())
            .sum();
        let tables = self.face_tables(curve_ends);
        // Each pair on its own (on the threads when parallel): camera a's rays in order, each
        // one's partners by index, already the adjacency of (a, b); (b, a) is its transpose.
        let forward = parallel_map(parallel, camera_pairs.len(), |p| {
            let (a, b) = camera_pairs[p];
            let mut adjacency = Adjacency::empty(counts[a]);
            let mut near = Vec::new();
            let mut curve = Curve::default();
            for (i, ray) in rays[a].iter().enumerate() {
                if let Some(ray) = ray.filter(|_| !excluded[a][i])
                    && let Some(curve) =
                        self.epipolar_curve(&cams[a], &ray, b, self.straight_curves[a][b], tables, &mut curve)
                {
                    near.clear();
                    for segment in curve.windows(2) {
                        grids[b].near_segment(&segment[0], &segment[1], tol, &excluded[b], &mut near);
                    }
                    if curve.len() == 2 {
                        // One segment: each centre once.
                        near.sort_unstable_by_key(|p| p.0);
                    } else {
                        // A centre near two segments keeps its smaller distance.
                        near.sort_unstable_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
                        near.dedup_by_key(|p| p.0);
                    }
                    adjacency.members.extend_from_slice(&near);
                }
                adjacency.starts[i + 1] = adjacency.members.len();
            }
            adjacency
        });
        let mut pairs: Vec<Vec<Adjacency>> =
            counts.iter().map(|&n| (0..n_cams).map(|_| Adjacency::empty(n)).collect()).collect();
        for ((a, b), adjacency) in camera_pairs.into_iter().zip(forward) {
            pairs[b][a] = adjacency.transpose(counts[b]);
            pairs[a][b] = adjacency;
        }
        EpipolarGraph { counts, pairs }
    }

    /// Candidates through refractive windows, as OpenPTV forms them: every set of `size`
    /// unused centres, at most one per camera, that are pairwise epipolar partners (a clique
    /// of the graph). Each is scored by the RMS of its pairs' epipolar distances, px (with
    /// `blobs`, as OpenPTV scores them: [`Neighbourhood::cliques`]): dense particle images
    /// make tens of ghost cliques for every particle, and triangulating each through the
    /// windows would cost more than all the rest of the search. With `unambiguous_pairs`, of
    /// the pairs (size 2) only those the selection can take: neither centre with another
    /// partner in the other's camera (test_cavity: 4,300 pairs a frame, a handful of them
    /// unambiguous).
    pub(super) fn cliques(
        graph: &EpipolarGraph,
        used: &[Vec<bool>],
        size: usize,
        blobs: Option<&[Vec<Blob>]>,
        scores: ScoreRange,
        unambiguous_pairs: bool,
        parallel: bool,
    ) -> Vec<Candidates> {
        // With blobs the score is no RMS of distances: no bound on them prunes it (and
        // `Matcher::score_rounds` gives one round).
        let scores = if blobs.is_some() { ScoreRange::ALL } else { scores };
        // Each set is met once, from its lowest camera; the starting centres in order, in
        // blocks (on the threads when parallel; small, for the threads' balance), each block's
        // candidates in order.
        let starts: Vec<(usize, usize)> = used
            .iter()
            .enumerate()
            .take(graph.counts.len().saturating_sub(size) + 1)
            .flat_map(|(a, used_a)| (0..graph.counts[a]).filter(|&i| !used_a[i]).map(move |i| (a, i)))
            .collect();
        let block_len = if parallel { 64 } else { starts.len().max(1) };
        parallel_map(parallel, starts.len().div_ceil(block_len), |k| {
            let block = &starts[k * block_len..((k + 1) * block_len).min(starts.len())];
            // Dense particle images make about sixteen ghost cliques for every centre a clique
            // can start from (test_cavity: 24,000 of four views for 1,500 particles): reserved
            // at once instead of grown by doubling, whose copies were a tenth of the search.
            let mut out = Candidates::with_capacity(16 * block.len(), size);
            let mut around = Neighbourhood::default();
            for &(a, i) in block {
                if around.gather(graph, used, a, i, size, scores.edge_limit(size), unambiguous_pairs && size == 2) {
                    around.cliques(graph, size, blobs, scores, &mut out);
                }
            }
            out
        })
    }

    /// The epipolar curve of a view of camera `a` in camera `b`'s observed pixels: the ray in
    /// the object medium, clipped to the observed volume, projected at points chosen so that
    /// the polyline stays within a tenth of the epipolar tolerance of the curve (refraction
    /// bends the line; OpenPTV takes its two ends as straight). `straight`: the pair's curves
    /// are known to be their chords ([`Matcher::straight_curves`]), so only the ends are
    /// projected. The ends from `tables` where they stand for camera b's projection
    /// ([`Matcher::face_tables`]). Made in `buffers` (thousands a frame: their allocations
    /// were a tenth of the graph).
    pub(super) fn epipolar_curve<'c>(
        &self,
        a: &Camera,
        ray: &(Vec3, Vec3),
        b: usize,
        straight: bool,
        tables: Option<&[Vec<Option<FaceTable>>]>,
        buffers: &'c mut Curve,
    ) -> Option<&'c [Vector2<f64>]> {
        const MAX_DEPTH: u32 = 4;
        let (origin, direction) = ray;
        let span = self.ray_span(a, ray)?;
        let (near, far) = (span.near, span.far);
        let sees = self.seen_by(b);
        let at = |t: f64| sees(&(origin + direction * t));
        // An end on a face, from b's table of it where it has one.
        let end = |t: f64, face: Option<Face>| {
            let x = origin + direction * t;
            let table = face.and_then(|f| tables?[b][f.index()].as_ref());
            table.and_then(|table| table.project(&x)).or_else(|| sees(&x))
        };
        let sag = self.curve_sag_px();
        let Curve { points: curve, stack } = buffers;
        curve.clear();
        let (Some(first), Some(last)) = (end(near, span.near_face), end(far, span.far_face)) else {
            // Part of the ray is behind camera b or its window: the part it sees, sampled.
            let samples = 1 << MAX_DEPTH;
            curve.extend((0..=samples).filter_map(|k| at(near + (far - near) * f64::from(k) / f64::from(samples))));
            return (curve.len() >= 2).then_some(&curve[..]);
        };
        curve.push(first);
        if straight {
            curve.push(last);
            return Some(&curve[..]);
        }
        // Depth-first subdivision of [t0, t1] until the midpoint lies on the chord.
        stack.clear();
        stack.push((near, first, far, last, 0u32));
        while let Some((t0, q0, t1, q1, depth)) = stack.pop() {
            let tm = 0.5 * (t0 + t1);
            let Some(qm) = at(tm) else {
                curve.push(q1);
                continue;
            };
            if chord_offset(&q0, &qm, &q1) <= sag || depth >= MAX_DEPTH {
                curve.push(q1);
            } else {
                // The near half first (the stack is last in, first out).
                stack.push((tm, qm, t1, q1, depth + 1));
                stack.push((t0, q0, tm, qm, depth + 1));
            }
        }
        Some(&curve[..])
    }

    /// How far an epipolar polyline may stray from its curve, px: a tenth of the tolerance.
    fn curve_sag_px(&self) -> f64 {
        0.1 * self.options.epipolar_tol_px
    }

    /// The part `[near, far]` of a ray of camera `a` the search follows: inside the observed
    /// volume, out to twice the camera's distance from the origin without one or where the
    /// volume is unbounded along the ray.
    fn ray_span(&self, a: &Camera, (origin, direction): &(Vec3, Vec3)) -> Option<RaySpan> {
        let reach = || 2.0 * a.exterior.centre().norm();
        match &self.options.volume {
            Some([lo, hi]) => clip_to_box(origin, direction, lo, hi).map(|span| {
                if span.far.is_finite() {
                    span
                } else {
                    RaySpan { far: span.near.max(reach()), far_face: None, ..span }
                }
            }),
            None => Some(RaySpan { near: 0.0, far: reach(), near_face: None, far_face: None }),
        }
    }

    /// Per camera, its tables of the observed volume's faces ([`FaceTable`]) where curves of
    /// lower cameras end, when a frame's `curve_ends` outnumber the projections that make
    /// them (the first such frame makes them, unless a matcher of the same cameras and volume
    /// made them before; smaller frames project each end: a frame's points do not depend on
    /// the frames before it). `None` without a bounded volume.
    pub(super) fn face_tables(&self, curve_ends: usize) -> Option<&[Vec<Option<FaceTable>>]> {
        let [lo, hi] = self.options.volume?;
        let cams = self.rig.cameras;
        let faces: Vec<(Face, f64)> = (0..3)
            .flat_map(|axis| [(Face { axis, upper: false }, lo[axis]), (Face { axis, upper: true }, hi[axis])])
            .filter(|(_, v)| v.is_finite())
            .collect();
        let cost = TABLE_PROJECTIONS * faces.len() * cams.len().saturating_sub(1);
        if !self.use_face_tables || faces.is_empty() || curve_ends < cost {
            return None;
        }
        Some(self.face_tables.get_or_init(|| faces::tables(cams, &self.reach, &faces, [lo, hi])).as_slice())
    }

    /// For each camera pair `a < b`, whether a's epipolar curves in b are their chords: on a
    /// 9 × 9 grid of rays over a's image the curve's midpoint lies within half the sag of its
    /// chord (the curves bend smoothly over an image; test_cavity's bow by hundredths of a
    /// pixel). Then a curve costs two projections through the windows instead of three, and
    /// is the same polyline the subdivision makes.
    pub(super) fn straight_curves(&self) -> Vec<Vec<bool>> {
        let cams = self.rig.cameras;
        let margin = 0.5 * self.curve_sag_px();
        (0..cams.len())
            .map(|a| {
                let rays = image_rays(&cams[a]);
                (0..cams.len())
                    .map(|b| {
                        // Without an image size there is no image to sample.
                        if b <= a || cams[a].width == 0 || cams[a].height == 0 {
                            return false;
                        }
                        let mut seen = 0;
                        let bowed = rays.iter().any(|ray| {
                            let Some(RaySpan { near, far, .. }) = self.ray_span(&cams[a], ray) else { return false };
                            let sees = self.seen_by(b);
                            let at = |t: f64| sees(&(ray.0 + ray.1 * t));
                            let (Some(q0), Some(qm), Some(q1)) = (at(near), at(0.5 * (near + far)), at(far)) else {
                                return false;
                            };
                            seen += 1;
                            chord_offset(&q0, &qm, &q1) > margin
                        });
                        !bowed && seen > 0
                    })
                    .collect()
            })
            .collect()
    }
}

/// The buffers an epipolar curve is made in: its points, and the subdivision's stack.
#[derive(Default)]
pub(super) struct Curve {
    points: Vec<Vector2<f64>>,
    stack: Vec<Span>,
}

/// A stretch `[t0, t1]` of the ray still to subdivide: its ends, their pixels, its depth.
type Span = (f64, Vector2<f64>, f64, Vector2<f64>, u32);

/// The epipolar partners of every centre in every other camera: per ordered camera pair
/// `(a, b)`, for each centre of `a` its partners in `b` in ascending order, each with its
/// squared epipolar distance (px²).
pub(super) struct EpipolarGraph {
    /// Centres per camera.
    pub(super) counts: Vec<usize>,
    /// `pairs[a][b]`: camera a's centres' partners in camera b.
    pub(super) pairs: Vec<Vec<Adjacency>>,
}

/// One ordered camera pair's partners: centre i's are `members[starts[i]..starts[i + 1]]`,
/// `(index, squared distance)`.
pub(super) struct Adjacency {
    pub(super) starts: Vec<usize>,
    pub(super) members: Vec<(usize, f64)>,
}

impl Adjacency {
    /// No partners for any of `n` centres.
    pub(super) fn empty(n: usize) -> Self {
        let (mut starts, members) = spare::ADJACENCY.take().unwrap_or_default();
        starts.resize(n + 1, 0);
        Adjacency { starts, members }
    }

    /// The same pairs seen from the other camera (`n` centres there), each list ascending.
    pub(super) fn transpose(&self, n: usize) -> Self {
        let mut out = Adjacency::empty(n);
        let Adjacency { starts, members } = &mut out;
        for &(j, _) in &self.members {
            starts[j + 1] += 1;
        }
        for j in 0..n {
            starts[j + 1] += starts[j];
        }
        let mut fill = starts.clone();
        members.resize(self.members.len(), (0, 0.0));
        // Rows in ascending order, so each transposed list comes out ascending.
        for i in 0..self.starts.len() - 1 {
            for &(j, d2) in &self.members[self.starts[i]..self.starts[i + 1]] {
                members[fill[j]] = (i, d2);
                fill[j] += 1;
            }
        }
        out
    }
}

impl Drop for Adjacency {
    fn drop(&mut self) {
        let mut buffers = (std::mem::take(&mut self.starts), std::mem::take(&mut self.members));
        buffers.0.clear();
        buffers.1.clear();
        spare::ADJACENCY.keep(buffers);
    }
}

impl EpipolarGraph {
    /// Centre i of camera a's partners in camera b with their squared distances, by index.
    pub(super) fn partners(&self, a: usize, i: usize, b: usize) -> &[(usize, f64)] {
        let Adjacency { starts, members } = &self.pairs[a][b];
        &members[starts[i]..starts[i + 1]]
    }
}

/// One starting centre's unused epipolar partners in the later cameras, and which of them are
/// partners of which, as bits: the clique search tests a bit where it searched a partner list
/// (test_cavity: twenty cliques of four a start, each of its edges found by a binary search).
/// A member's bits for a later camera are found when the search first needs them, with the
/// member picked and that camera reached: most members of a start are never extended that far
/// (their partners are too far for the round's scores, or they are the last camera's).
#[derive(Default)]
pub(super) struct Neighbourhood {
    /// The start `(camera, centre)`; the later cameras are `start.0 + 1 + l`, `l` local.
    start: (usize, usize),
    /// Local camera l's members are `members[lists[l]..lists[l + 1]]`, ascending.
    lists: Vec<usize>,
    /// `(camera, centre, squared epipolar distance to the start)`.
    members: Vec<(usize, usize, f64)>,
    /// Per member and later local camera (`member · cameras + l`): where its partner bits
    /// among l's members start in `bits` and its distances to them in `distances`
    /// ([`NOT_FOUND`] until found).
    rows: Vec<(usize, usize)>,
    bits: Vec<u64>,
    /// Squared epipolar distances, px², where the bit is set.
    distances: Vec<f64>,
    /// The longest edge the rows keep (squared, px²).
    edge_limit: f64,
    /// The clique being formed: its member ids after the start.
    picked: Vec<usize>,
    chosen: Vec<(usize, usize)>,
}

/// A row of [`Neighbourhood::rows`] not yet found.
const NOT_FOUND: (usize, usize) = (usize::MAX, usize::MAX);

impl Neighbourhood {
    /// The neighbourhood of centre i of camera a, of the edges no longer than `edge_limit`
    /// (squared, px²; [`ScoreRange::edge_limit`]); `false` when it cannot hold a clique of
    /// `size` (too few later cameras with a partner). `sole`: only partners that are each
    /// other's only one in the other's camera.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn gather(
        &mut self,
        graph: &EpipolarGraph,
        used: &[Vec<bool>],
        a: usize,
        i: usize,
        size: usize,
        edge_limit: f64,
        sole: bool,
    ) -> bool {
        let n_cams = graph.counts.len();
        let local = n_cams - a - 1;
        self.start = (a, i);
        self.lists.clear();
        self.members.clear();
        self.lists.push(0);
        let mut with_partners = 0;
        for c in a + 1..n_cams {
            let before = self.members.len();
            let partners = graph.partners(a, i, c);
            if sole && partners.len() > 1 {
                self.lists.push(self.members.len());
                continue;
            }
            self.members.extend(
                partners
                    .iter()
                    .filter(|&&(j, d2)| {
                        !used[c][j] && d2 <= edge_limit && (!sole || graph.partners(c, j, a).len() <= 1)
                    })
                    .map(|&(j, d2)| (c, j, d2)),
            );
            with_partners += usize::from(self.members.len() > before);
            self.lists.push(self.members.len());
        }
        if with_partners + 1 < size {
            return false;
        }
        self.rows.clear();
        self.rows.resize(self.members.len() * local, NOT_FOUND);
        self.bits.clear();
        self.distances.clear();
        self.edge_limit = edge_limit;
        true
    }

    /// Finds member x's row for later local camera l: which of l's members are its partners,
    /// and their distances.
    fn find_row(&mut self, graph: &EpipolarGraph, x: usize, l: usize) {
        let local = self.lists.len() - 1;
        let (a, (b, k, _)) = (self.start.0, self.members[x]);
        let c = a + 1 + l;
        let theirs = &self.members[self.lists[l]..self.lists[l + 1]];
        let (bits, distances) = (self.bits.len(), self.distances.len());
        self.rows[x * local + l] = (bits, distances);
        self.bits.resize(bits + theirs.len().div_ceil(64), 0);
        self.distances.resize(distances + theirs.len(), f64::NAN);
        // Both lists ascend by centre: merged.
        let mut y = 0;
        for &(j, d2) in graph.partners(b, k, c) {
            while y < theirs.len() && theirs[y].1 < j {
                y += 1;
            }
            if y == theirs.len() {
                break;
            }
            if theirs[y].1 == j && d2 <= self.edge_limit {
                self.bits[bits + y / 64] |= 1 << (y % 64);
                self.distances[distances + y] = d2;
            }
        }
    }

    /// Adds its cliques of `size` to `out`, in the order of taking, camera by camera from the
    /// start's, each partner (ascending) before skipping the camera. Each is scored by the RMS
    /// of its epipolar distances, or with `blobs` by its summed distances over its summed
    /// likeness ([`Blob::likeness`]; OpenPTV's ranking, inverted: lower is better).
    pub(super) fn cliques(
        &mut self,
        graph: &EpipolarGraph,
        size: usize,
        blobs: Option<&[Vec<Blob>]>,
        scores: ScoreRange,
        out: &mut Candidates,
    ) {
        self.picked.clear();
        self.chosen.clear();
        self.chosen.push(self.start);
        self.extend(graph, size, 0, 0.0, blobs, scores, scores.edge_limit(size), out);
    }

    /// The squared epipolar distance of the clique's members `u < v` (0: the start; else
    /// `picked[u - 1]`).
    pub(super) fn edge_distance2(&self, u: usize, v: usize) -> f64 {
        let member = self.picked[v - 1];
        if u == 0 {
            return self.members[member].2;
        }
        let local = self.lists.len() - 1;
        let l = self.members[member].0 - self.start.0 - 1;
        self.distances[self.rows[self.picked[u - 1] * local + l].1 + member - self.lists[l]]
    }

    /// Extends the clique over local cameras `l..`: take a member of camera l that is a partner
    /// of every one picked, or skip camera l. `sum2`: its squared distances so far, which only
    /// grow: past `sum_limit` no clique of the range is left to form.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn extend(
        &mut self,
        graph: &EpipolarGraph,
        size: usize,
        l: usize,
        sum2: f64,
        blobs: Option<&[Vec<Blob>]>,
        scores: ScoreRange,
        sum_limit: f64,
        out: &mut Candidates,
    ) {
        if self.chosen.len() == size {
            let score = match blobs {
                None => (sum2 / (size * (size - 1) / 2) as f64).sqrt(),
                Some(blobs) => {
                    let (mut distance, mut likeness) = (0.0, 0.0);
                    for v in 1..size {
                        let (c, j) = self.chosen[v];
                        for u in 0..v {
                            let (b, k) = self.chosen[u];
                            distance += self.edge_distance2(u, v).sqrt();
                            likeness += blobs[b][k].likeness(&blobs[c][j]);
                        }
                    }
                    distance / likeness
                }
            };
            if scores.holds(score) {
                out.push(&self.chosen, score, None);
            }
            return;
        }
        let local = self.lists.len() - 1;
        if self.chosen.len() + (local - l) < size {
            return;
        }
        let (first, count) = (self.lists[l], self.lists[l + 1] - self.lists[l]);
        for p in 0..self.picked.len() {
            if self.rows[self.picked[p] * local + l] == NOT_FOUND {
                self.find_row(graph, self.picked[p], l);
            }
        }
        for word in 0..count.div_ceil(64) {
            let tail = count - 64 * word;
            let mut candidates = if tail >= 64 { u64::MAX } else { (1 << tail) - 1 };
            for &p in &self.picked {
                candidates &= self.bits[self.rows[p * local + l].0 + word];
            }
            while candidates != 0 {
                let y = 64 * word + candidates.trailing_zeros() as usize;
                candidates &= candidates - 1;
                let (c, j, d2) = self.members[first + y];
                // Summed in the order of the clique (the start's edge first), as ever.
                let mut added = d2;
                for &p in &self.picked {
                    added += self.distances[self.rows[p * local + l].1 + y];
                }
                if sum2 + added > sum_limit {
                    continue;
                }
                self.picked.push(first + y);
                self.chosen.push((c, j));
                self.extend(graph, size, l + 1, sum2 + added, blobs, scores, sum_limit, out);
                self.chosen.pop();
                self.picked.pop();
            }
        }
        self.extend(graph, size, l + 1, sum2, blobs, scores, sum_limit, out);
    }
}

/// The scores `lo < score ≤ hi` one round of the clique search forms. The greedy selection
/// takes candidates in the order of their scores, and a candidate with a used centre can never
/// be taken: so the cliques of the low scores may be formed and taken first, and those of the
/// higher ones formed afterwards among the centres still unused: the same selection, while
/// most ghost cliques, whose centres the low-scoring real ones take, are never formed. (`lo`
/// keeps a later round from offering again the cliques an earlier one found inconsistent.)
#[derive(Clone, Copy, Debug)]
pub(super) struct ScoreRange {
    pub(super) lo: f64,
    pub(super) hi: f64,
}

impl ScoreRange {
    /// Every score.
    pub(super) const ALL: ScoreRange = ScoreRange { lo: f64::NEG_INFINITY, hi: f64::INFINITY };

    /// Whether the range holds `score` (a NaN one only in [`ScoreRange::ALL`]'s place: none
    /// is made where the ranges are split).
    fn holds(self, score: f64) -> bool {
        !(score <= self.lo || score > self.hi)
    }

    /// The largest sum of squared distances (px²) a clique of `size` scored by their RMS can
    /// have within the range (a hair above: the sums only grow, and past it the RMS is above
    /// `hi` whatever the rounding); it also bounds each of its distances.
    fn edge_limit(self, size: usize) -> f64 {
        let edges = (size * (size - 1) / 2) as f64;
        self.hi * self.hi * edges * (1.0 + 1e-12)
    }
}

/// How far `mid` lies from the chord `q0 → q1`, px (from `q0` when the chord is a point).
fn chord_offset(q0: &Vector2<f64>, mid: &Vector2<f64>, q1: &Vector2<f64>) -> f64 {
    let chord = q1 - q0;
    if chord.norm() > 0.0 { (mid - q0).perp(&chord).abs() / chord.norm() } else { (mid - q0).norm() }
}

/// The rays of a 9 × 9 grid over a camera's image, corners included, in the object medium
/// (none without an image size).
pub(super) fn image_rays(camera: &Camera) -> Vec<(Vec3, Vec3)> {
    const GRID: u32 = 9;
    (0..GRID * GRID)
        .filter_map(|k| {
            let (u, v) = (f64::from(k % GRID) / f64::from(GRID - 1), f64::from(k / GRID) / f64::from(GRID - 1));
            let pixel = Vector2::new(u * f64::from(camera.width), v * f64::from(camera.height));
            let normalised = camera.undistort_normalised(&pixel).ok()?;
            camera.ray_from_normalised(&normalised)
        })
        .collect()
}

/// The part `[near, far]` of a ray inside the observed volume, with the faces it enters and
/// leaves by (`None`: it starts inside, or is unbounded there).
#[derive(Clone, Copy, Debug)]
pub(super) struct RaySpan {
    pub(super) near: f64,
    pub(super) far: f64,
    pub(super) near_face: Option<Face>,
    pub(super) far_face: Option<Face>,
}

/// The part of the ray `origin + λ·direction` (λ ≥ 0) inside the box; `None` when it misses.
/// Infinite bounds are allowed (`far` is then infinite where the box is unbounded along the
/// ray).
pub(super) fn clip_to_box(origin: &Vec3, direction: &Vec3, lo: &Vec3, hi: &Vec3) -> Option<RaySpan> {
    let mut span = RaySpan { near: 0.0, far: f64::INFINITY, near_face: None, far_face: None };
    for k in 0..3 {
        if direction[k] == 0.0 {
            if origin[k] < lo[k] || origin[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (t1, t2) = ((lo[k] - origin[k]) / direction[k], (hi[k] - origin[k]) / direction[k]);
        // Entering by the lower face when the ray runs up the axis.
        let (enter, leave, upper_enter) = if t1 <= t2 { (t1, t2, false) } else { (t2, t1, true) };
        if enter > span.near {
            (span.near, span.near_face) = (enter, Some(Face { axis: k, upper: upper_enter }));
        }
        if leave < span.far {
            (span.far, span.far_face) = (leave, leave.is_finite().then_some(Face { axis: k, upper: !upper_enter }));
        }
    }
    (span.near <= span.far && span.near.is_finite()).then_some(span)
}
