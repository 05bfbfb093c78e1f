//! Automatic labelling: which tracked point is which named marker of a [`MarkerSet`].
//!
//! Per frame ([`Labeller::frame`]), as Qualisys AIM and Vicon's labelling skeletons work:
//! 1. a track keeps the label it had: the tracker already says which point continues
//!    which marker;
//! 2. every kept label is checked against the model: a rigid segment's markers against its
//!    fitted pose, every marker against its links to the other labelled markers. A label
//!    that breaks them (a track that swapped to a neighbouring marker, a wrong pairing) is
//!    taken off, worst first;
//! 3. segments with no labelled marker are searched for among the unlabelled points
//!    (triples whose distances fit the segment, a rigid fit, the rest of its markers
//!    predicted and counted): that finds a subject from nothing and tells left from right;
//! 4. the remaining points and missing labels are assigned optimally, each pair scored by the
//!    fitted segment's prediction or by the marker's links to labelled markers. A pair is
//!    only taken when no other label or point scores nearly as well: ambiguous stretches stay
//!    unlabelled rather than wrong.
//!
//! [`label_trial`] runs that over a whole trial forwards and backwards in time and keeps
//! what the two passes agree on.

use std::collections::HashMap;

use primas_calib::Vec3;

use crate::assign::assign;
use crate::markerset::{MarkerSet, Model};
use crate::rigid::{Pose, kabsch};

/// Point triples a segment search may try in one frame (see `segment_hypotheses`).
const MAX_SEGMENT_TRIPLES: usize = 4000;

/// Settings of the [`Labeller`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelOptions {
    /// Slack on a link's range, metres (reconstruction noise and a short training trial).
    pub margin: f64,
    /// Links to labelled markers a new label needs when its segment has no pose (one
    /// distance leaves a whole sphere of places).
    pub min_links: usize,
    /// How much worse (in squared units of tolerance) the next best label or point must score
    /// for a label to be given.
    pub ambiguity_gap: f64,
}

impl Default for LabelOptions {
    fn default() -> Self {
        LabelOptions { margin: 0.005, min_links: 2, ambiguity_gap: 0.05 }
    }
}

/// Labels points frame by frame, online.
#[derive(Clone, Debug)]
pub struct Labeller {
    model: Model,
    options: LabelOptions,
    /// Label of each track seen so far.
    track_label: HashMap<u64, usize>,
    /// Per segment: the three markers spanning the largest triangle (the search's triple).
    search_triples: Vec<[usize; 3]>,
}

/// A point's label and how it was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Labelled {
    /// The track's label from earlier frames, confirmed.
    Kept(usize),
    /// Given this frame.
    New(usize),
}

impl Labelled {
    /// The marker, however it was labelled.
    pub fn marker(self) -> usize {
        match self {
            Labelled::Kept(m) | Labelled::New(m) => m,
        }
    }
}

impl Labeller {
    /// A labeller for `set`; an error names the set's field that cannot be used.
    pub fn new(set: &MarkerSet, options: LabelOptions) -> Result<Self, String> {
        let model = set.model().map_err(|(field, problem)| format!("{field}: {problem}"))?;
        Ok(Self::from_model(model, options))
    }

    /// A labeller for a set already resolved to indices.
    pub fn from_model(model: Model, options: LabelOptions) -> Self {
        let search_triples = model
            .segments
            .iter()
            .map(|s| {
                let n = s.markers.len();
                let mut best = ([0, 1, 2], -1.0);
                for i in 0..n {
                    for j in i + 1..n {
                        for k in j + 1..n {
                            let (a, b, c) = (s.positions[i], s.positions[j], s.positions[k]);
                            let area = (b - a).cross(&(c - a)).norm();
                            if area > best.1 {
                                best = ([i, j, k], area);
                            }
                        }
                    }
                }
                best.0
            })
            .collect();
        Labeller { model, options, track_label: HashMap::new(), search_triples }
    }

    /// The marker set it labels with.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Labels one frame's points, `(track id, position)`; returns one entry per point.
    pub fn frame(&mut self, points: &[(u64, Vec3)]) -> Vec<Option<Labelled>> {
        let n_markers = self.model.names.len();
        let mut label: Vec<Option<usize>> = points.iter().map(|(t, _)| self.track_label.get(t).copied()).collect();
        let mut kept = label.iter().map(Option::is_some).collect::<Vec<_>>();
        // Two tracks with one label (an old track back after a new one took its label): the
        // one that fits the links better keeps it.
        let mut holder: Vec<Option<usize>> = vec![None; n_markers];
        for i in 0..points.len() {
            let Some(m) = label[i] else { continue };
            match holder[m] {
                None => holder[m] = Some(i),
                Some(j) => {
                    let (ci, cj) = (
                        self.link_cost(m, &points[i].1, points, &holder),
                        self.link_cost(m, &points[j].1, points, &holder),
                    );
                    let loser = if ci.0 < cj.0 { j } else { i };
                    holder[m] = Some(if loser == i { j } else { i });
                    label[loser] = None;
                }
            }
        }
        self.fix_swaps(points, &mut label, &mut holder);
        self.verify(points, &mut label, &mut holder);

        for _round in 0..4 {
            let before = holder.iter().filter(|h| h.is_some()).count();
            self.search_segments(points, &mut label, &mut holder);
            self.assign_free(points, &mut label, &mut holder);
            if holder.iter().filter(|h| h.is_some()).count() == before {
                break;
            }
        }
        for (i, (track, _)) in points.iter().enumerate() {
            match label[i] {
                Some(m) => {
                    self.track_label.insert(*track, m);
                }
                None => {
                    self.track_label.remove(track);
                }
            }
        }
        for (k, l) in kept.iter_mut().zip(&label) {
            *k &= l.is_some();
        }
        // A track whose label changed this frame counts as new.
        label.iter().zip(&kept).map(|(l, k)| l.map(|m| if *k { Labelled::Kept(m) } else { Labelled::New(m) })).collect()
    }

    /// Mean normalised link cost of marker `m` at `p` against the labelled markers, and the
    /// number of links used; infinite cost where a link is broken.
    fn link_cost(&self, m: usize, p: &Vec3, points: &[(u64, Vec3)], holder: &[Option<usize>]) -> (f64, usize) {
        let (mut sum, mut n) = (0.0, 0);
        for &(o, min, max) in &self.model.links[m] {
            let Some(j) = holder[o] else { continue };
            let d = (points[j].1 - p).norm();
            let tol = self.options.margin + 0.25 * (max - min);
            if d < min - tol || d > max + tol {
                return (f64::INFINITY, n + 1);
            }
            let (mid, half) = (0.5 * (min + max), 0.5 * (max - min) + tol);
            sum += ((d - mid) / half).powi(2);
            n += 1;
        }
        (if n == 0 { 0.0 } else { sum / n as f64 }, n)
    }

    /// Takes off labels that break the model, worst first.
    fn verify(&self, points: &[(u64, Vec3)], label: &mut [Option<usize>], holder: &mut [Option<usize>]) {
        // Rigid segments: the marker farthest from the fit goes while it is beyond tolerance.
        for seg in &self.model.segments {
            loop {
                let present: Vec<(usize, usize)> =
                    seg.markers.iter().enumerate().filter_map(|(k, &m)| holder[m].map(|i| (k, i))).collect();
                if present.len() < 4 {
                    break;
                }
                let Some(pose) = fit(seg.positions.as_slice(), &present, points) else { break };
                let (worst, e) = present
                    .iter()
                    .map(|&(k, i)| (i, (pose.apply(&seg.positions[k]) - points[i].1).norm()))
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap_or((0, 0.0));
                if e <= seg.tolerance.max(self.options.margin) {
                    break;
                }
                if let Some(m) = label[worst].take() {
                    holder[m] = None;
                }
            }
        }
        // Links: the label with the most broken links goes while it breaks more than it keeps.
        loop {
            let mut worst: Option<(usize, usize)> = None; // (point, broken)
            for (i, l) in label.iter().enumerate() {
                let Some(m) = *l else { continue };
                let (mut broken, mut kept) = (0usize, 0usize);
                for &(o, min, max) in &self.model.links[m] {
                    let Some(j) = holder[o] else { continue };
                    let d = (points[j].1 - points[i].1).norm();
                    let tol = self.options.margin + 0.25 * (max - min);
                    if d < min - tol || d > max + tol { broken += 1 } else { kept += 1 }
                }
                if broken >= kept.max(1) && worst.is_none_or(|w| broken > w.1) {
                    worst = Some((i, broken));
                }
            }
            let Some((i, _)) = worst else { break };
            if let Some(m) = label[i].take() {
                holder[m] = None;
            }
        }
    }

    /// Exchanges the labels of two linked markers' points where the exchange fits the
    /// links clearly better (a track that jumped to its neighbour's marker, or a pair of
    /// tracks that crossed over).
    fn fix_swaps(&self, points: &[(u64, Vec3)], label: &mut [Option<usize>], holder: &mut [Option<usize>]) {
        let total = |m: usize, p: &Vec3, holder: &[Option<usize>]| {
            let (mean, n) = self.link_cost(m, p, points, holder);
            mean * n as f64
        };
        for a in 0..self.model.names.len() {
            for &(b, _, _) in &self.model.links[a] {
                let (Some(i), Some(j)) = (holder[a], holder[b]) else { continue };
                if b < a {
                    continue;
                }
                let now = total(a, &points[i].1, holder) + total(b, &points[j].1, holder);
                let mut swapped_holder = holder.to_vec();
                swapped_holder.swap(a, b);
                let swapped = total(b, &points[i].1, &swapped_holder) + total(a, &points[j].1, &swapped_holder);
                if swapped.is_finite() && swapped + 1.0 < now {
                    holder.swap(a, b);
                    label[i] = Some(b);
                    label[j] = Some(a);
                }
            }
        }
    }

    /// Finds segments with no labelled marker among the unlabelled points. Each such
    /// segment's best hypothesis (most markers, then least RMS) is kept when no other
    /// labelling fits it nearly as well and its links to labelled markers hold; the
    /// hypotheses of all segments are then taken, most markers first, without sharing points.
    fn search_segments(&self, points: &[(u64, Vec3)], label: &mut [Option<usize>], holder: &mut [Option<usize>]) {
        let free: Vec<usize> = (0..points.len()).filter(|&i| label[i].is_none()).collect();
        if free.len() < 3 {
            return;
        }
        let mut found: Vec<(usize, Vec<Option<usize>>, usize, f64)> = Vec::new();
        for (s, seg) in self.model.segments.iter().enumerate() {
            if seg.markers.iter().any(|&m| holder[m].is_some()) {
                continue;
            }
            let hypotheses = self.segment_hypotheses(s, &free, points);
            let Some(best) = hypotheses.iter().max_by(|x, y| x.1.cmp(&y.1).then(y.2.total_cmp(&x.2))) else { continue };
            // Three seen markers identify a segment of three; larger ones need four, since a
            // triangle of some size is found by chance among many points.
            if best.1 < seg.markers.len().min(4) {
                continue;
            }
            let tol = seg.tolerance.max(self.options.margin);
            if hypotheses.iter().any(|h| h.1 == best.1 && h.0 != best.0 && h.2 < 2.0 * best.2 + 0.25 * tol) {
                continue;
            }
            let links_hold = best.0.iter().enumerate().all(|(k, i)| {
                i.is_none_or(|i| self.link_cost(seg.markers[k], &points[i].1, points, holder).0.is_finite())
            });
            if links_hold {
                found.push((s, best.0.clone(), best.1, best.2 / tol));
            }
        }
        found.sort_by(|x, y| y.2.cmp(&x.2).then(x.3.total_cmp(&y.3)));
        let mut claimed = vec![false; points.len()];
        for (h, (s, chosen, count, rms)) in found.iter().enumerate() {
            let overlaps = |other: &(usize, Vec<Option<usize>>, usize, f64)| {
                other.1.iter().flatten().any(|i| chosen.contains(&Some(*i)))
            };
            // Two segments' hypotheses on the same points, equally good: neither is sure.
            let contested =
                found.iter().enumerate().any(|(g, o)| g != h && overlaps(o) && o.2 == *count && o.3 < 2.0 * rms + 0.25);
            if contested || chosen.iter().flatten().any(|&i| claimed[i]) {
                continue;
            }
            for (k, i) in chosen.iter().enumerate() {
                if let Some(i) = *i {
                    let m = self.model.segments[*s].markers[k];
                    label[i] = Some(m);
                    holder[m] = Some(i);
                    claimed[i] = true;
                }
            }
        }
    }

    /// Every way segment `s` fits the `free` points: from each triple of its markers matched
    /// by distances, a rigid fit predicts the others, which take the nearest free point
    /// within tolerance. `(point of each marker, markers found, RMS)`.
    fn segment_hypotheses(
        &self,
        s: usize,
        free: &[usize],
        points: &[(u64, Vec3)],
    ) -> Vec<(Vec<Option<usize>>, usize, f64)> {
        let seg = &self.model.segments[s];
        let tol = seg.tolerance.max(self.options.margin);
        let n = seg.markers.len();
        let near = |i: usize, j: usize, d: f64| ((points[i].1 - points[j].1).norm() - d).abs() <= 1.5 * tol;
        let mut hypotheses: Vec<(Vec<Option<usize>>, usize, f64)> = Vec::new();
        // The hypotheses' assignments, each kept once (a scan of those before for every new
        // one made a frame of a crowd of points quadratic in the budget: 80 ms).
        let mut distinct: std::collections::HashSet<Vec<Option<usize>>> = std::collections::HashSet::new();
        // A bounded search: a segment whose triangles fit this many point triples (a loose
        // tolerance, a crowd of points) is not distinctive in this frame, and the frame's
        // time must stay bounded whatever the marker set says.
        let first = self.search_triples[s];
        let mut triangles = vec![first];
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    if [a, b, c] != first && triangles.len() < 10 {
                        triangles.push([a, b, c]);
                    }
                }
            }
        }
        // The point triples that fit a triangle's distances, all found before any is fitted:
        // past the budget the segment is given up, and the fits would have been for nothing.
        let mut triples: Vec<[(usize, usize); 3]> = Vec::new();
        for [a, b, c] in triangles {
            let (pa, pb, pc) = (seg.positions[a], seg.positions[b], seg.positions[c]);
            let (dab, dac, dbc) = ((pa - pb).norm(), (pa - pc).norm(), (pb - pc).norm());
            // Each free point's partners at the distances a–b and a–c, in the order of `free`:
            // the triples are those of trying every u, v, w in that order, found in time
            // quadratic in the points instead of cubic.
            let partners = |d: f64| -> Vec<Vec<usize>> {
                free.iter().map(|&u| free.iter().copied().filter(|&v| v != u && near(u, v, d)).collect()).collect()
            };
            let (at_ab, at_ac) = (partners(dab), partners(dac));
            for (iu, &u) in free.iter().enumerate() {
                for &v in &at_ab[iu] {
                    for &w in &at_ac[iu] {
                        if w == v || !near(v, w, dbc) {
                            continue;
                        }
                        if triples.len() == MAX_SEGMENT_TRIPLES {
                            return Vec::new();
                        }
                        triples.push([(a, u), (b, v), (c, w)]);
                    }
                }
            }
        }
        for triple in triples {
            let Some(pose) = fit(&seg.positions, &triple, points) else { continue };
            let mut chosen: Vec<Option<usize>> = vec![None; n];
            for &(k, i) in &triple {
                chosen[k] = Some(i);
            }
            for k in 0..n {
                if chosen[k].is_some() {
                    continue;
                }
                let predicted = pose.apply(&seg.positions[k]);
                chosen[k] = free
                    .iter()
                    .copied()
                    .filter(|i| !chosen.contains(&Some(*i)))
                    .map(|i| (i, (points[i].1 - predicted).norm()))
                    .filter(|&(_, d)| d <= tol)
                    .min_by(|x, y| x.1.total_cmp(&y.1))
                    .map(|(i, _)| i);
            }
            let present: Vec<(usize, usize)> =
                chosen.iter().enumerate().filter_map(|(k, i)| i.map(|i| (k, i))).collect();
            let Some(pose) = fit(&seg.positions, &present, points) else { continue };
            let errors: Vec<f64> =
                present.iter().map(|&(k, i)| (pose.apply(&seg.positions[k]) - points[i].1).norm()).collect();
            if errors.iter().all(|&e| e <= tol) && distinct.insert(chosen.clone()) {
                let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
                hypotheses.push((chosen, present.len(), rms));
            }
        }
        hypotheses
    }

    /// Optimal assignment of unlabelled points to missing labels, unambiguous pairs only.
    fn assign_free(&self, points: &[(u64, Vec3)], label: &mut [Option<usize>], holder: &mut [Option<usize>]) {
        let free: Vec<usize> = (0..points.len()).filter(|&i| label[i].is_none()).collect();
        let missing: Vec<usize> = (0..self.model.names.len()).filter(|&m| holder[m].is_none()).collect();
        if free.is_empty() || missing.is_empty() {
            return;
        }
        // Poses of the segments with three or more labelled markers predict their others.
        let poses: Vec<Option<Pose>> = self
            .model
            .segments
            .iter()
            .map(|seg| {
                let present: Vec<(usize, usize)> =
                    seg.markers.iter().enumerate().filter_map(|(k, &m)| holder[m].map(|i| (k, i))).collect();
                if present.len() >= 3 { fit(&seg.positions, &present, points) } else { None }
            })
            .collect();
        let mut cost = vec![f64::INFINITY; missing.len() * free.len()];
        for (r, &m) in missing.iter().enumerate() {
            let predicted = self.model.segment_of[m].and_then(|s| {
                let seg = &self.model.segments[s];
                let k = seg.markers.iter().position(|&x| x == m)?;
                poses[s].map(|pose| (pose.apply(&seg.positions[k]), seg.tolerance.max(self.options.margin)))
            });
            for (c, &i) in free.iter().enumerate() {
                let p = &points[i].1;
                let (links, n) = self.link_cost(m, p, points, holder);
                cost[r * free.len() + c] = if let Some((q, tol)) = predicted {
                    let d = (p - q).norm();
                    if d <= tol && links.is_finite() { (d / tol).powi(2) } else { f64::INFINITY }
                } else if n >= self.options.min_links {
                    links
                } else {
                    f64::INFINITY
                };
            }
        }
        let cols = free.len();
        for (r, c) in assign(&cost, missing.len(), cols, 1.0 + 1e-9) {
            let best = cost[r * cols + c];
            let row_rival = (0..cols).filter(|&x| x != c).map(|x| cost[r * cols + x]).fold(f64::INFINITY, f64::min);
            let col_rival =
                (0..missing.len()).filter(|&x| x != r).map(|x| cost[x * cols + c]).fold(f64::INFINITY, f64::min);
            if row_rival.min(col_rival) < 2.0 * best + self.options.ambiguity_gap {
                continue;
            }
            let (m, i) = (missing[r], free[c]);
            label[i] = Some(m);
            holder[m] = Some(i);
        }
    }
}

/// Rigid fit of a segment from `(segment marker, point)` pairs.
fn fit(positions: &[Vec3], present: &[(usize, usize)], points: &[(u64, Vec3)]) -> Option<Pose> {
    let local: Vec<Vec3> = present.iter().map(|&(k, _)| positions[k]).collect();
    let world: Vec<Vec3> = present.iter().map(|&(_, i)| points[i].1).collect();
    kabsch(&local, &world, &vec![1.0; local.len()]).ok()
}

/// Labels a whole trial offline: `frames[f]` are frame f's `(track, position)` points.
/// Returns each point's marker. The trial is labelled forwards and backwards in time by
/// fresh copies of `labeller` (so a poor first or last frame cannot decide alone); a label
/// stands where both passes give it or one gives it and the other none, and a label that
/// would then sit on two points of one frame is given to neither.
pub fn label_trial(labeller: &Labeller, frames: &[Vec<(u64, Vec3)>]) -> Vec<Vec<Option<usize>>> {
    let fresh = || Labeller::from_model(labeller.model.clone(), labeller.options);
    let pass = |order: &mut dyn Iterator<Item = usize>| {
        let mut l = fresh();
        let mut out: Vec<Vec<Option<usize>>> = vec![Vec::new(); frames.len()];
        for f in order {
            out[f] = l.frame(&frames[f]).into_iter().map(|x| x.map(Labelled::marker)).collect();
        }
        out
    };
    let forward = pass(&mut (0..frames.len()));
    let backward = pass(&mut (0..frames.len()).rev());
    forward
        .iter()
        .zip(&backward)
        .map(|(a, b)| {
            let mut row: Vec<Option<usize>> = a
                .iter()
                .zip(b)
                .map(|(x, y)| match (x, y) {
                    (Some(x), Some(y)) if x != y => None,
                    _ => x.or(*y),
                })
                .collect();
            let mut count: HashMap<usize, usize> = HashMap::new();
            for m in row.iter().flatten() {
                *count.entry(*m).or_insert(0) += 1;
            }
            for slot in &mut row {
                if slot.is_some_and(|m| count[&m] > 1) {
                    *slot = None;
                }
            }
            row
        })
        .collect()
}

/// How gaps were filled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Filled {
    /// Samples from the marker's rigid segment fitted to its other markers.
    pub rigid: usize,
    /// Samples from the spline, where no segment covered the gap.
    pub spline: usize,
}

/// Model-based gap filling of labelled trajectories `rows[frame][marker]` (the set's marker
/// order), in place, for gaps of at most `max_gap` frames with the marker seen on both
/// sides: a marker of a segment whose other markers (three or more) are seen across the
/// whole gap is put where the segment's fitted pose places it, corrected by the model's
/// misfit at the gap's ends; other gaps get the spline of [`crate::fill_gaps`].
///
/// On real walking (Qualisys.c3d, one 5–50 frame gap per marker) the rigid fill is the
/// better of the two where a segment covers the gap; following a linked marker
/// ([`fill_pattern`]) is not, in general, so it is left to the user's choice of donor.
pub fn fill_from_model(model: &Model, rows: &mut [Vec<Option<Vec3>>], max_gap: usize) -> Filled {
    let mut filled = Filled::default();
    for m in 0..model.names.len() {
        for (start, end) in short_gaps(rows, m, max_gap) {
            if let Some(fill) = rigid_fill(model, rows, m, start, end) {
                for (g, p) in (start..end).zip(fill) {
                    rows[g][m] = Some(p);
                }
                filled.rigid += end - start;
            }
        }
        let mut column: Vec<Option<Vec3>> = rows.iter().map(|r| r.get(m).copied().flatten()).collect();
        let before = column.iter().flatten().count();
        crate::track::fill_gaps(&mut column, max_gap);
        filled.spline += column.iter().flatten().count() - before;
        for (r, p) in rows.iter_mut().zip(column) {
            if let Some(slot) = r.get_mut(m) {
                *slot = p;
            }
        }
    }
    filled
}

/// Pattern fill (as Vicon's): marker `target`'s gaps of at most `max_gap` frames follow
/// `donor`, a marker that moves like it and is seen across the gap: the target's spline
/// plus the donor's departure from its own spline over the same frames. Returns the
/// samples filled.
pub fn fill_pattern(rows: &mut [Vec<Option<Vec3>>], target: usize, donor: usize, max_gap: usize) -> usize {
    let mut filled = 0;
    for (start, end) in short_gaps(rows, target, max_gap) {
        if !(start - 1..=end).all(|g| rows[g].get(donor).copied().flatten().is_some()) {
            continue;
        }
        let spline = |k: usize| {
            let mut column: Vec<Option<Vec3>> = rows.iter().map(|r| r.get(k).copied().flatten()).collect();
            for c in &mut column[start..end] {
                *c = None;
            }
            crate::track::fill_gaps(&mut column, max_gap);
            column
        };
        let (t, d) = (spline(target), spline(donor));
        for g in start..end {
            if let (Some(t), Some(ds), Some(dv)) = (t[g], d[g], rows[g][donor]) {
                rows[g][target] = Some(t + (dv - ds));
                filled += 1;
            }
        }
    }
    filled
}

/// Marker `m` over frames `start..end` from its segment's pose, fitted to three or more of
/// the segment's other markers in every frame from `start − 1` to `end`. The model's
/// misfit at the gap's two ends (skin motion, an imperfect shape) is carried across it
/// linearly, so the fill meets the real trajectory at both ends.
fn rigid_fill(model: &Model, rows: &[Vec<Option<Vec3>>], m: usize, start: usize, end: usize) -> Option<Vec<Vec3>> {
    let seg = &model.segments[model.segment_of[m]?];
    let k = seg.markers.iter().position(|&x| x == m)?;
    let predict = |g: usize| {
        let present: Vec<(Vec3, Vec3)> = seg
            .markers
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != k)
            .filter_map(|(j, &o)| rows[g][o].map(|p| (seg.positions[j], p)))
            .collect();
        if present.len() < 3 {
            return None;
        }
        let (local, world): (Vec<Vec3>, Vec<Vec3>) = present.into_iter().unzip();
        kabsch(&local, &world, &vec![1.0; local.len()]).ok().map(|pose| pose.apply(&seg.positions[k]))
    };
    let before = rows[start - 1][m]? - predict(start - 1)?;
    let after = rows[end][m]? - predict(end)?;
    let span = (end - start + 1) as f64;
    (start..end)
        .map(|g| {
            let s = (g - start + 1) as f64 / span;
            predict(g).map(|p| p + before * (1.0 - s) + after * s)
        })
        .collect()
}

/// The gaps `(start, end)` of marker `m` (missing over `start..end`) of at most `max_gap`
/// frames with the marker seen on both sides.
fn short_gaps(rows: &[Vec<Option<Vec3>>], m: usize, max_gap: usize) -> Vec<(usize, usize)> {
    let seen = |f: usize| rows[f].get(m).copied().flatten().is_some();
    let mut out = Vec::new();
    let mut f = 0;
    while f < rows.len() {
        if seen(f) {
            f += 1;
            continue;
        }
        let start = f;
        while f < rows.len() && !seen(f) {
            f += 1;
        }
        if start > 0 && f < rows.len() && f - start <= max_gap {
            out.push((start, f));
        }
    }
    out
}
