//! Marker sets: what the labeller knows about a subject or a prop.
//!
//! A marker set names the markers and says how they hang together:
//! * **links**: pairs of markers whose distance stays within `[min, max]` (bones, rigid
//!   pairs, skin over a joint), as Qualisys AIM models do;
//! * **segments**: groups of markers that move as one rigid body, with their positions in the
//!   segment frame. A segment's pose is fitted per frame ([`crate::rigid`]); it tells left
//!   from right where distances cannot (a mirror image has the same distances), predicts
//!   its missing markers and is the 6DOF output of tools and props;
//! * **joints** (optional): which segments are linked, for the user's own models.
//!
//! It is a JSON file (`"format": "primas-markerset-1"`, metres) made by hand or learnt from a
//! labelled trial by [`MarkerSet::learn`]. Every field is checked on load, and an error
//! names the field and what is wrong with it.

use std::collections::HashMap;
use std::path::Path;

use primas_calib::Vec3;
use serde::{Deserialize, Serialize};

use crate::rigid::kabsch;

/// The `format` field of a marker-set file this version reads and writes.
pub const MARKERSET_FORMAT: &str = "primas-markerset-1";

/// A pair of markers whose distance stays within `[min, max]` (metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Link {
    /// One marker's name.
    pub a: String,
    /// The other's.
    pub b: String,
    /// Shortest distance seen, metres.
    pub min: f64,
    /// Longest distance seen, metres.
    pub max: f64,
}

/// Markers that move as one rigid body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// The segment's (body's) name.
    pub name: String,
    /// Its markers' names.
    pub markers: Vec<String>,
    /// Marker positions in the segment frame, metres, one per marker.
    pub positions: Vec<[f64; 3]>,
    /// How far a seen marker may lie from its fitted position and still be this marker,
    /// metres (skin motion plus reconstruction noise).
    pub tolerance: f64,
}

/// Two linked segments (informative; kept for the user's models and exports).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    /// The parent segment's name.
    pub parent: String,
    /// The child segment's name.
    pub child: String,
}

/// A marker set as its file holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerSet {
    /// [`MARKERSET_FORMAT`].
    pub format: String,
    /// The set's name (a subject, a prop).
    pub name: String,
    /// Every marker's name, in the order exports list them.
    pub markers: Vec<String>,
    #[serde(default)]
    /// Rigid segments.
    pub segments: Vec<Segment>,
    #[serde(default)]
    /// Pairs at a steady distance.
    pub links: Vec<Link>,
    #[serde(default)]
    /// Linked segments.
    pub joints: Vec<Joint>,
}

/// A marker-set file that cannot be used: which file, which field, what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{path}: {field}: {problem}")]
pub struct MarkerSetError {
    /// The file.
    pub path: String,
    /// The field, e.g. `segments[1].positions`.
    pub field: String,
    /// What is wrong with it.
    pub problem: String,
}

/// What [`MarkerSet::learn`] keeps from a labelled trial.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearnOptions {
    /// Pairs whose distance varies by more than this over the trial are not linked, metres.
    pub max_link_range: f64,
    /// Pairs whose distance has at most this standard deviation are rigid, metres.
    pub rigid_sd: f64,
    /// Frames both markers of a pair must be seen in for it to count.
    pub min_frames: usize,
}

impl Default for LearnOptions {
    fn default() -> Self {
        LearnOptions { max_link_range: 0.06, rigid_sd: 0.003, min_frames: 10 }
    }
}

/// A marker set with names resolved to indices, as the labeller uses it.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// Marker names; a marker's index is its position here.
    pub names: Vec<String>,
    /// `links[m]`: `(other marker, min, max)` for every link of marker m.
    pub links: Vec<Vec<(usize, f64, f64)>>,
    /// Rigid segments by marker index.
    pub segments: Vec<ModelSegment>,
    /// `segment_of[m]`: the segment marker m belongs to, if any.
    pub segment_of: Vec<Option<usize>>,
}

#[derive(Clone, Debug, PartialEq)]
/// A rigid segment with its markers as indices.
pub struct ModelSegment {
    /// The segment's name.
    pub name: String,
    /// Its markers' indices.
    pub markers: Vec<usize>,
    /// Their positions in the segment frame, metres.
    pub positions: Vec<Vec3>,
    /// As [`Segment::tolerance`].
    pub tolerance: f64,
}

impl MarkerSet {
    /// Parses a marker-set file's text; `path` is only used in error messages.
    pub fn from_json(text: &str, path: &Path) -> Result<Self, MarkerSetError> {
        let err = |field: &str, problem: String| MarkerSetError {
            path: path.display().to_string(),
            field: field.to_string(),
            problem,
        };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| err("(file)", format!("not valid JSON: {e}")))?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(MARKERSET_FORMAT) => {}
            Some(other) => {
                return Err(err(
                    "format",
                    format!("\"{other}\" is not supported (this version reads \"{MARKERSET_FORMAT}\")"),
                ));
            }
            None => return Err(err("format", "missing: not a primas marker set".into())),
        }
        let set: MarkerSet = serde_path_to_error::deserialize(&value)
            .map_err(|e| err(&e.path().to_string(), e.into_inner().to_string()))?;
        set.model().map_err(|(field, problem)| err(&field, problem))?;
        Ok(set)
    }

    /// Reads a marker-set file.
    pub fn load(path: &Path) -> Result<Self, MarkerSetError> {
        let text = std::fs::read_to_string(path).map_err(|e| MarkerSetError {
            path: path.display().to_string(),
            field: "(file)".into(),
            problem: e.to_string(),
        })?;
        Self::from_json(&text, path)
    }

    /// The set as its file holds it (pretty JSON).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("marker sets always serialise") + "\n"
    }

    /// Resolves names to indices and checks every field: `(field, problem)` on failure.
    pub fn model(&self) -> Result<Model, (String, String)> {
        let mut index = HashMap::new();
        if self.markers.is_empty() {
            return Err(("markers".into(), "the list is empty".into()));
        }
        for (i, n) in self.markers.iter().enumerate() {
            if n.trim().is_empty() {
                return Err((format!("markers[{i}]"), "empty name".into()));
            }
            if index.insert(n.as_str(), i).is_some() {
                return Err((format!("markers[{i}]"), format!("\"{n}\" is named twice")));
            }
        }
        let find = |field: String, name: &str| {
            index.get(name).copied().ok_or_else(|| (field, format!("\"{name}\" is not in the marker list")))
        };
        let mut links = vec![Vec::new(); self.markers.len()];
        for (i, l) in self.links.iter().enumerate() {
            let a = find(format!("links[{i}].a"), &l.a)?;
            let b = find(format!("links[{i}].b"), &l.b)?;
            if a == b {
                return Err((format!("links[{i}]"), format!("links \"{}\" with itself", l.a)));
            }
            if !(l.min.is_finite() && l.max.is_finite() && l.min >= 0.0 && l.min <= l.max) {
                return Err((
                    format!("links[{i}]"),
                    format!("min {} and max {} must be finite, 0 ≤ min ≤ max", l.min, l.max),
                ));
            }
            links[a].push((b, l.min, l.max));
            links[b].push((a, l.min, l.max));
        }
        let mut segment_of: Vec<Option<usize>> = vec![None; self.markers.len()];
        let mut segments = Vec::new();
        for (s, seg) in self.segments.iter().enumerate() {
            if seg.markers.len() < 3 {
                return Err((
                    format!("segments[{s}].markers"),
                    format!("{} markers: a rigid segment needs 3 or more", seg.markers.len()),
                ));
            }
            if seg.positions.len() != seg.markers.len() {
                return Err((
                    format!("segments[{s}].positions"),
                    format!("{} positions for {} markers", seg.positions.len(), seg.markers.len()),
                ));
            }
            if !(seg.tolerance.is_finite() && seg.tolerance > 0.0) {
                return Err((
                    format!("segments[{s}].tolerance"),
                    format!("{} must be a positive length", seg.tolerance),
                ));
            }
            let mut markers = Vec::new();
            for (k, name) in seg.markers.iter().enumerate() {
                let m = find(format!("segments[{s}].markers[{k}]"), name)?;
                if let Some(other) = segment_of[m] {
                    return Err((
                        format!("segments[{s}].markers[{k}]"),
                        format!("\"{name}\" is already in segment \"{}\"", self.segments[other].name),
                    ));
                }
                segment_of[m] = Some(s);
                markers.push(m);
            }
            let positions: Vec<Vec3> = seg.positions.iter().map(|p| Vec3::new(p[0], p[1], p[2])).collect();
            if positions.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
                return Err((format!("segments[{s}].positions"), "not all finite".into()));
            }
            if kabsch(&positions, &positions, &vec![1.0; positions.len()]).is_err() {
                return Err((format!("segments[{s}].positions"), "the markers are on one line: no orientation".into()));
            }
            segments.push(ModelSegment { name: seg.name.clone(), markers, positions, tolerance: seg.tolerance });
        }
        let names: Vec<&str> = self.segments.iter().map(|s| s.name.as_str()).collect();
        for (j, joint) in self.joints.iter().enumerate() {
            for (field, name) in [("parent", &joint.parent), ("child", &joint.child)] {
                if !names.contains(&name.as_str()) {
                    return Err((format!("joints[{j}].{field}"), format!("\"{name}\" is not a segment")));
                }
            }
        }
        Ok(Model { names: self.markers.clone(), links, segments, segment_of })
    }

    /// Learns a marker set from a labelled trial: `trajectories[frame][m]` is marker
    /// `names[m]`'s position. Every pair whose distance varies by at most
    /// `max_link_range` becomes a link (its observed range); groups of three or more
    /// markers whose pairwise distances are steady (SD ≤ `rigid_sd`) become segments, their
    /// shape the Procrustes mean over the frames that see all of them.
    pub fn learn(name: &str, names: &[String], trajectories: &[Vec<Option<Vec3>>], options: &LearnOptions) -> Self {
        let n = names.len();
        let mut stats = vec![(0usize, 0.0f64, 0.0f64, f64::INFINITY, 0.0f64); n * n]; // count, sum, sum², min, max
        for row in trajectories {
            for a in 0..n.min(row.len()) {
                let Some(pa) = row[a] else { continue };
                for b in a + 1..n.min(row.len()) {
                    let Some(pb) = row[b] else { continue };
                    let d = (pa - pb).norm();
                    let s = &mut stats[a * n + b];
                    *s = (s.0 + 1, s.1 + d, s.2 + d * d, s.3.min(d), s.4.max(d));
                }
            }
        }
        let sd = |a: usize, b: usize| {
            let (a, b) = (a.min(b), a.max(b));
            let s = stats[a * n + b];
            if s.0 < options.min_frames.max(2) {
                return f64::INFINITY;
            }
            let mean = s.1 / s.0 as f64;
            (s.2 / s.0 as f64 - mean * mean).max(0.0).sqrt()
        };
        let mut links = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                let s = stats[a * n + b];
                if s.0 >= options.min_frames.max(2) && s.4 - s.3 <= options.max_link_range {
                    links.push(Link { a: names[a].clone(), b: names[b].clone(), min: s.3, max: s.4 });
                }
            }
        }
        // Rigid groups, greedily: markers with the most rigid partners first.
        let rigid = |a: usize, b: usize| a != b && sd(a, b) <= options.rigid_sd;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&a| std::cmp::Reverse((0..n).filter(|&b| rigid(a, b)).count()));
        let mut taken = vec![false; n];
        let mut segments = Vec::new();
        for &seed in &order {
            if taken[seed] {
                continue;
            }
            let mut group = vec![seed];
            for &m in &order {
                if !taken[m] && !group.contains(&m) && group.iter().all(|&g| rigid(g, m)) {
                    group.push(m);
                }
            }
            if group.len() < 3 {
                continue;
            }
            group.sort_unstable();
            let Some((positions, worst_sd)) = mean_shape(&group, trajectories) else { continue };
            for &m in &group {
                taken[m] = true;
            }
            let pair_sd = group
                .iter()
                .flat_map(|&a| group.iter().map(move |&b| (a, b)))
                .filter(|(a, b)| a < b)
                .map(|(a, b)| sd(a, b));
            let tolerance = (4.0 * pair_sd.fold(worst_sd, f64::max)).max(0.003);
            segments.push(Segment {
                name: format!("segment{}", segments.len() + 1),
                markers: group.iter().map(|&m| names[m].clone()).collect(),
                positions: positions.iter().map(|p| [p.x, p.y, p.z]).collect(),
                tolerance,
            });
        }
        MarkerSet {
            format: MARKERSET_FORMAT.into(),
            name: name.into(),
            markers: names.to_vec(),
            segments,
            links,
            joints: Vec::new(),
        }
    }
}

/// The Procrustes mean shape of markers `group` over the frames that see all of them,
/// centred on its centroid, and the RMS distance of the frames' markers from it.
fn mean_shape(group: &[usize], trajectories: &[Vec<Option<Vec3>>]) -> Option<(Vec<Vec3>, f64)> {
    let frames: Vec<Vec<Vec3>> =
        trajectories.iter().filter_map(|row| group.iter().map(|&m| row.get(m).copied().flatten()).collect()).collect();
    let first = frames.first()?;
    let centre = |v: &[Vec3]| v.iter().sum::<Vec3>() / v.len() as f64;
    let c0 = centre(first);
    let mut mean: Vec<Vec3> = first.iter().map(|p| p - c0).collect();
    let ones = vec![1.0; group.len()];
    let mut rms = 0.0;
    for _ in 0..3 {
        let mut sum = vec![Vec3::zeros(); group.len()];
        let mut sum2 = 0.0;
        for f in &frames {
            let pose = kabsch(&mean, f, &ones).ok()?;
            let inv = pose.rotation.inverse();
            for (k, p) in f.iter().enumerate() {
                let local = inv * (p - pose.translation);
                sum2 += (local - mean[k]).norm_squared();
                sum[k] += local;
            }
        }
        let next: Vec<Vec3> = sum.iter().map(|s| s / frames.len() as f64).collect();
        let c = centre(&next);
        mean = next.iter().map(|p| p - c).collect();
        rms = (sum2 / (frames.len() * group.len()) as f64).sqrt();
    }
    Some((mean, rms))
}
