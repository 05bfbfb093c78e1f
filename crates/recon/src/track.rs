//! 3D target tracking: persistent ids, constant-velocity prediction fed back to the
//! correspondence search, gating, optimal assignment, track birth and end, gap bridging.

use nalgebra::Vector2;
use primas_calib::{Camera, Vec3};

use crate::assign::Assigner;
use crate::correspond::{CorrespondOptions, Matcher, Point, Prediction};

/// Settings of the [`Tracker`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerOptions {
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Frames a track may go unseen (predicted) before it ends.
    pub max_gap_frames: usize,
    /// 3D gate between prediction and point for a track with known velocity, world units.
    pub gate: f64,
    /// Largest marker speed, world units per second: the gate of a track without velocity.
    pub max_speed: f64,
    /// Report a track's points only once it has been seen by three or more cameras (ghost
    /// suppression; used with five or more cameras).
    pub confirm_with_three_views: bool,
    /// A point seen by two cameras only carries on the track whose prediction found it, and
    /// a track that went unseen only within [`TrackerOptions::gate`] of its prediction (not
    /// the gate widened for the gap); used with [`MANY_CAMERAS`] or more cameras and
    /// `confirm_with_three_views`. Any two rays meet within the tolerance somewhere: among
    /// many cameras' leftover centres such chance meetings are common, and tracks that took
    /// them up followed the ghosts for hundreds of frames (most of a 40-camera studio's).
    pub two_views_keep_to_predictions: bool,
    /// The correspondence search's tolerances.
    pub correspond: CorrespondOptions,
}

/// Cameras from which [`TrackerOptions::two_views_keep_to_predictions`] applies. With six
/// cameras a marker seen by two of them is common and rarely a ghost: PRIMAS's walk lost
/// 0.7 % of its markers and broke 40 % more tracks under the rule.
pub const MANY_CAMERAS: usize = 10;

/// How long a track is bridged unseen by default, seconds: 10 frames at PRIMAS's 100 Hz.
pub const DEFAULT_MAX_GAP_S: f64 = 0.1;

impl TrackerOptions {
    /// The defaults for a stream at `rate_hz`: a track bridges [`DEFAULT_MAX_GAP_S`] unseen
    /// whatever the rate (50 frames at 500 Hz), the time a marker stays hidden behind a
    /// swinging arm, not a number of frames.
    pub fn at_rate(rate_hz: f64) -> Self {
        let defaults = TrackerOptions::default();
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return defaults;
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // positive, ≪ usize::MAX
        let max_gap_frames = ((DEFAULT_MAX_GAP_S * rate_hz).round() as usize).max(1);
        TrackerOptions { rate_hz, max_gap_frames, ..defaults }
    }
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            rate_hz: 100.0,
            max_gap_frames: 10,
            gate: 0.03,
            max_speed: 6.0,
            confirm_with_three_views: true,
            two_views_keep_to_predictions: true,
            correspond: CorrespondOptions::default(),
        }
    }
}

/// What happened to a track in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackStatus {
    /// Reconstructed this frame.
    Seen,
    /// Not seen; its position is predicted (the gap is being bridged).
    Predicted,
    /// Not seen for longer than the bridge allows: the track has ended.
    Lost,
}

#[derive(Clone, Debug)]
struct Track {
    id: u64,
    position: Vec3,
    /// World units per frame; `None` until seen twice.
    velocity: Option<Vec3>,
    last_seen: u64,
    missing: usize,
    /// Seen at least once by three or more cameras. Until then the track is tentative:
    /// followed, but its points are not reported, because a point seen by two cameras only
    /// can be a false intersection (a ghost) that a third camera would have refuted.
    confirmed: bool,
}

impl Track {
    fn predict(&self, frame: u64) -> Vec3 {
        let dt = frame.saturating_sub(self.last_seen) as f64;
        self.position + self.velocity.unwrap_or_else(Vec3::zeros) * dt
    }
}

/// A reconstructed point with its track.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackedPoint {
    /// The track's id.
    pub track: u64,
    /// The point and the centres it was made from.
    pub point: Point,
}

/// The tracker's account of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameReport {
    /// The frame's number.
    pub frame: u64,
    /// The points reported in it.
    pub points: Vec<TrackedPoint>,
    /// Every track alive at the start of the frame or born in it, with its status.
    pub tracks: Vec<(u64, TrackStatus)>,
    /// 2D centres that went into a point, and those that did not.
    pub centres_used: usize,
    /// See `centres_used`.
    pub centres_unused: usize,
    /// Points of tentative tracks (seen by two cameras only so far), not reported.
    pub tentative: usize,
}

/// Tracks unlabeled markers through a sequence of frames.
#[derive(Clone, Debug)]
pub struct Tracker<'a> {
    matcher: Matcher<'a>,
    options: TrackerOptions,
    tracks: Vec<Track>,
    next_id: u64,
    frame: u64,
}

impl<'a> Tracker<'a> {
    /// A tracker for `cameras`. With fewer than five cameras markers are too often seen by
    /// two cameras only (measured on the walk: 4 cameras reconstruct 99.7 % without the rule,
    /// 95.2 % with it), so `confirm_with_three_views` is ignored there.
    pub fn new(cameras: &'a [Camera], mut options: TrackerOptions) -> Self {
        if cameras.len() < 5 {
            options.confirm_with_three_views = false;
        }
        if cameras.len() < MANY_CAMERAS || !options.confirm_with_three_views {
            options.two_views_keep_to_predictions = false;
        }
        Tracker {
            matcher: Matcher::new(cameras, options.correspond),
            options,
            tracks: Vec::new(),
            next_id: 0,
            frame: 0,
        }
    }

    /// Processes the next frame: `centres[c]` are camera c's unlabeled centres.
    pub fn process(&mut self, centres: &[Vec<Vector2<f64>>]) -> FrameReport {
        self.process_frame(self.frame, centres)
    }

    /// Processes frame number `frame` of the stream, when frames in between were not
    /// processed (a live view that skips frames it has no time for): predictions, gates,
    /// velocities and gaps go by the frames elapsed, not by the calls. Counting calls, a
    /// track predicted one frame ahead met its marker three frames on, and the live view
    /// of the hour's soak, skipping two frames in three, made 21 times the tracks a full
    /// reconstruction does. A number not after the last frame's is taken as the next.
    pub fn process_frame(&mut self, frame: u64, centres: &[Vec<Vector2<f64>>]) -> FrameReport {
        let frame = frame.max(self.frame);
        // The frame processed before this one: a track not seen in it went unseen (see
        // `two_views_keep_to_predictions`).
        let previous = self.frame.checked_sub(1);
        let interrupted = |t: &Track| previous != Some(t.last_seen);
        self.frame = frame + 1;
        let dt = 1.0 / self.options.rate_hz;
        // Frames since a track was last seen; in order (one call a frame), its `missing`.
        let unseen = |t: &Track| frame.saturating_sub(t.last_seen).saturating_sub(1) as f64;
        let gate_of = |t: &Track| match t.velocity {
            Some(_) => self.options.gate * (1.0 + 0.5 * unseen(t)),
            None => self.options.gate + self.options.max_speed * dt * (frame.saturating_sub(t.last_seen)) as f64,
        };
        let predictions: Vec<Vec3> = self.tracks.iter().map(|t| t.predict(frame)).collect();
        let gated: Vec<Prediction> =
            self.tracks.iter().zip(&predictions).map(|(t, p)| Prediction { position: *p, gate: gate_of(t) }).collect();
        let points = self.matcher.frame(centres, &gated);
        // A point seen by two cameras is weak evidence (see `two_views_keep_to_predictions`).
        // A marker's own two views land near its prediction (the studio: median 4 mm from
        // it after a gap, the ghosts' nearest 5 cm).
        let well_seen = |p: &Point| p.views.len() >= 3 || !self.options.confirm_with_three_views;
        let strict = self.options.two_views_keep_to_predictions;
        let may_take = |t: &Track, p: &Point, d: f64| {
            !strict || well_seen(p) || (p.prediction.is_some() && (!interrupted(t) || d <= self.options.gate))
        };
        let may_join = |p: &Point| !strict || well_seen(p);

        // Points found from a prediction belong to that track when within its gate.
        let mut track_of_point: Vec<Option<usize>> = vec![None; points.len()];
        let mut taken = vec![false; self.tracks.len()];
        for (pi, p) in points.iter().enumerate() {
            let from_prediction = p.prediction.map(|ti| (ti, (p.triangulated.position - predictions[ti]).norm()));
            if let Some((ti, d)) = from_prediction
                && d <= gate_of(&self.tracks[ti])
                && may_take(&self.tracks[ti], p, d)
            {
                track_of_point[pi] = Some(ti);
                taken[ti] = true;
            }
        }
        // The rest: optimal assignment of free points to free tracks within their gates, on
        // each connected group of the gate graph alone (the same assignment as one matrix of
        // them all, whose cubic cost was 94 % of a frame of a thousand particles' tracks that
        // had lost their points).
        let free_points: Vec<usize> = (0..points.len()).filter(|&i| track_of_point[i].is_none()).collect();
        let free_tracks: Vec<usize> = (0..self.tracks.len()).filter(|&i| !taken[i]).collect();
        let mut edges: Vec<(usize, usize, f64)> = Vec::new();
        for &ti in &free_tracks {
            let gate = gate_of(&self.tracks[ti]);
            for &pi in &free_points {
                let d = (points[pi].triangulated.position - predictions[ti]).norm();
                if d <= gate && may_join(&points[pi]) {
                    edges.push((ti, pi, d / gate));
                }
            }
        }
        for (ti, pi) in assign_by_groups(&edges, self.tracks.len(), points.len()) {
            track_of_point[pi] = Some(ti);
            taken[ti] = true;
        }

        // A tentative track's first point of three views or more carries on, instead, the
        // confirmed track it would have taken up without that tentative one: a marker back
        // from hiding seen by two cameras first (which may not take the old track up) keeps
        // its track, and the tentative one, never reported, ends.
        let mut retired = vec![false; self.tracks.len()];
        if self.options.two_views_keep_to_predictions {
            for (pi, p) in points.iter().enumerate() {
                let Some(ti) = track_of_point[pi] else { continue };
                if self.tracks[ti].confirmed || !well_seen(p) {
                    continue;
                }
                let older = (0..self.tracks.len())
                    .filter(|&tj| self.tracks[tj].confirmed && interrupted(&self.tracks[tj]) && !taken[tj])
                    .map(|tj| (tj, (p.triangulated.position - predictions[tj]).norm() / gate_of(&self.tracks[tj])))
                    .filter(|&(_, d)| d <= 1.0)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((tj, _)) = older {
                    track_of_point[pi] = Some(tj);
                    taken[tj] = true;
                    retired[ti] = true;
                }
            }
        }

        // Update, bridge, end and give birth.
        let mut report = FrameReport {
            frame,
            points: Vec::with_capacity(points.len()),
            tracks: Vec::new(),
            centres_used: 0,
            centres_unused: 0,
            tentative: 0,
        };
        for (pi, point) in points.into_iter().enumerate() {
            let position = point.triangulated.position;
            let well_seen = well_seen(&point);
            let (id, confirmed) = if let Some(ti) = track_of_point[pi] {
                let t = &mut self.tracks[ti];
                let frames = frame.saturating_sub(t.last_seen).max(1) as f64;
                t.velocity = Some((position - t.position) / frames);
                t.position = position;
                t.last_seen = frame;
                t.missing = 0;
                t.confirmed |= well_seen;
                (t.id, t.confirmed)
            } else {
                let id = self.next_id;
                self.next_id += 1;
                let track = Track { id, position, velocity: None, last_seen: frame, missing: 0, confirmed: well_seen };
                self.tracks.push(track);
                taken.push(true);
                retired.push(false);
                (id, well_seen)
            };
            report.centres_used += point.views.len();
            if confirmed {
                report.points.push(TrackedPoint { track: id, point });
            } else {
                report.tentative += 1;
            }
        }
        let max_gap = self.options.max_gap_frames;
        for ((t, seen), &retired) in self.tracks.iter_mut().zip(&taken).zip(&retired) {
            let status = if retired {
                t.missing = usize::MAX;
                TrackStatus::Lost
            } else if *seen {
                TrackStatus::Seen
            } else {
                t.missing = usize::try_from(frame.saturating_sub(t.last_seen)).unwrap_or(usize::MAX);
                if t.missing > max_gap { TrackStatus::Lost } else { TrackStatus::Predicted }
            };
            report.tracks.push((t.id, status));
        }
        self.tracks.retain(|t| t.missing <= max_gap);
        let total: usize = centres.iter().map(Vec::len).sum();
        report.centres_unused = total.saturating_sub(report.centres_used);
        report
    }
}

/// Optimal assignment of `(track, point, cost)` edges (costs at most 1), solved on each
/// connected group of tracks and points alone; returns `(track, point)` pairs.
pub(crate) fn assign_by_groups(edges: &[(usize, usize, f64)], tracks: usize, points: usize) -> Vec<(usize, usize)> {
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    // Tracks are nodes 0..T, points T..T+P.
    let mut parent: Vec<usize> = (0..tracks + points).collect();
    for &(t, p, _) in edges {
        let (a, b) = (root(&mut parent, t), root(&mut parent, tracks + p));
        parent[a] = b;
    }
    let mut grouped: Vec<(usize, usize, usize, f64)> =
        edges.iter().map(|&(t, p, c)| (root(&mut parent, t), t, p, c)).collect();
    grouped.sort_unstable_by_key(|&(r, t, p, _)| (r, t, p));
    let (mut rows, mut cols, mut cost, mut pairs) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut assigner = Assigner::default();
    let mut out = Vec::new();
    for group in grouped.chunk_by(|a, b| a.0 == b.0) {
        rows.clear();
        rows.extend(group.iter().map(|e| e.1));
        rows.dedup();
        cols.clear();
        cols.extend(group.iter().map(|e| e.2));
        cols.sort_unstable();
        cols.dedup();
        cost.clear();
        cost.resize(rows.len() * cols.len(), f64::INFINITY);
        for &(_, t, p, c) in group {
            let (r, k) = (rows.binary_search(&t).unwrap_or(0), cols.binary_search(&p).unwrap_or(0));
            cost[r * cols.len() + k] = c;
        }
        pairs.clear();
        assigner.solve(&cost, rows.len(), cols.len(), 1.0 + 1e-9, &mut pairs);
        out.extend(pairs.iter().map(|&(r, k)| (rows[r], cols[k])));
    }
    out
}

/// A whole sequence reconstructed and tracked.
#[derive(Clone, Debug, PartialEq)]
pub struct Reconstruction {
    /// Track ids, in order of birth; column `k` of `points` is track `track_ids[k]`.
    pub track_ids: Vec<u64>,
    /// `points[frame][k]`: the position of track k, `None` where it was not seen.
    pub points: Vec<Vec<Option<Vec3>>>,
    /// Every frame's report.
    pub reports: Vec<FrameReport>,
}

/// Reconstructs and tracks `frames[f][c]` = camera c's centres in frame f.
pub fn reconstruct(cameras: &[Camera], frames: &[Vec<Vec<Vector2<f64>>>], options: TrackerOptions) -> Reconstruction {
    let mut tracker = Tracker::new(cameras, options);
    let reports: Vec<FrameReport> = frames.iter().map(|f| tracker.process(f)).collect();
    let n_tracks = usize::try_from(tracker.next_id).unwrap_or(usize::MAX);
    let points = reports
        .iter()
        .map(|r| {
            let mut row = vec![None; n_tracks];
            for p in &r.points {
                if let Some(slot) = row.get_mut(p.track as usize) {
                    *slot = Some(p.point.triangulated.position);
                }
            }
            row
        })
        .collect();
    Reconstruction { track_ids: (0..tracker.next_id).collect(), points, reports }
}

/// Fills gaps of at most `max_gap` frames in one track's positions with a cubic Hermite
/// spline whose end tangents come from the samples beyond each end. Gaps at either end of
/// the track are left empty.
pub fn fill_gaps(track: &mut [Option<Vec3>], max_gap: usize) {
    let n = track.len();
    let mut i = 0;
    while i < n {
        if track[i].is_some() {
            i += 1;
            continue;
        }
        let start = i;
        while i < n && track[i].is_none() {
            i += 1;
        }
        let (gap, end) = (i - start, i);
        if start == 0 || end == n || gap > max_gap {
            continue;
        }
        let (p0, p1) = (track[start - 1].unwrap_or_default(), track[end].unwrap_or_default());
        let span = (gap + 1) as f64;
        let at = |i: Option<usize>| i.and_then(|i| track.get(i).copied().flatten());
        // Tangents per frame by one-sided differences (second order where two samples are
        // known beyond the gap's end point, first order with one, the chord otherwise).
        let m0 = match (at(start.checked_sub(2)), at(start.checked_sub(3))) {
            (Some(q1), Some(q2)) => (p0 * 3.0 - q1 * 4.0 + q2) / 2.0,
            (Some(q1), None) => p0 - q1,
            _ => (p1 - p0) / span,
        };
        let m1 = match (at(Some(end + 1)), at(Some(end + 2))) {
            (Some(r1), Some(r2)) => (r1 * 4.0 - p1 * 3.0 - r2) / 2.0,
            (Some(r1), None) => r1 - p1,
            _ => (p1 - p0) / span,
        };
        for (k, slot) in track[start..end].iter_mut().enumerate() {
            let s = (k + 1) as f64 / span;
            let (s2, s3) = (s * s, s * s * s);
            let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
            let h10 = s3 - 2.0 * s2 + s;
            let h01 = -2.0 * s3 + 3.0 * s2;
            let h11 = s3 - s2;
            *slot = Some(p0 * h00 + m0 * (h10 * span) + p1 * h01 + m1 * (h11 * span));
        }
    }
}
