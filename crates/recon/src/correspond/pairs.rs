//! Step (2) of the search with straight rays: epipolar pairs over every camera pair, each
//! extended to the other cameras, and the sure points of five or more views taken at once.

use nalgebra::{Vector2, Vector3};
use primas_calib::Vec3;

use super::{Candidates, Grid, Matcher, Point, SURE_VIEWS, Start, View, triangulate};

impl Matcher<'_> {
    /// Straight rays, many cameras: the points seen by [`SURE_VIEWS`] or more cameras, taken
    /// as they are found. Camera pair by camera pair (those nearest to right angles first),
    /// each epipolar pair of centres still unused is triangulated and extended to the other
    /// cameras; a point with that many consistent views is no ghost (it would take as many
    /// chance coincidences within the tolerance), so it takes its centres at once, after
    /// growing by any view its better-known position now reaches. The later pairs find most
    /// centres taken: the search costs about one extension a marker instead of one for every
    /// pair of cameras that sees it (cameras² × markers).
    pub(super) fn sure_points(
        &self,
        views: &[Vec<Option<View>>],
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &mut [Vec<bool>],
        points: &mut Vec<Point>,
    ) -> Found {
        let n_cams = views.len();
        let unused = unused_lists(used);
        let mut found = Found::new(n_cams);
        // View sets found inconsistent once, not tried again from their other pairs.
        let mut failed: std::collections::HashSet<Vec<(usize, usize)>> = std::collections::HashSet::new();
        for &(a, b) in self.pairs_by_angle.iter().filter(|&&(a, b)| a < n_cams && b < n_cams) {
            let pairs = self.epipolar_pairs(a, b, views, &unused, used);
            for &(i, j) in &pairs {
                if used[a][i] || used[b][j] {
                    continue;
                }
                let extended = self.extend_pair(views, grids, used, (a, i), (b, j));
                found.extensions.insert((a, i, b, j), extended.clone());
                let Some(mut chosen) = extended else {
                    continue;
                };
                let sure_views = SURE_VIEWS.max(self.options.min_views);
                if chosen.len() < sure_views {
                    continue;
                }
                chosen.sort_unstable();
                if failed.contains(&chosen) {
                    continue;
                }
                // Each view re-chosen as the centre nearest to the reprojection of all of
                // them: the pair's point is too poorly known to tell two close images apart.
                let Some(point) =
                    self.accept(&chosen, &[], Start::Linear(views), None, centres, grids, used, &mut Vec::new())
                else {
                    failed.insert(chosen);
                    continue;
                };
                if point.views.len() < sure_views {
                    continue;
                }
                let point = self.grow(views, grids, used, point);
                for &(c, k) in &point.views {
                    used[c][k] = true;
                }
                points.push(point);
            }
            found.pairs[a * n_cams + b] = Some(pairs);
        }
        found
    }

    /// The epipolar pair of centre `i` in camera `a` and `j` in `b`, triangulated and
    /// extended by every other camera's view its point reaches ([`Matcher::add_reached`]).
    pub(super) fn extend_pair(
        &self,
        views: &[Vec<Option<View>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        (a, i): (usize, usize),
        (b, j): (usize, usize),
    ) -> Option<Vec<(usize, usize)>> {
        let two = triangulate(&self.rig, &[views[a][i]?, views[b][j]?], &self.options.triangulation).ok()?;
        let mut chosen = vec![(a, i), (b, j)];
        self.add_reached(&two.position, grids, used, &mut chosen);
        Some(chosen)
    }

    /// Adds to `chosen` the unused centre nearest to `position`'s reprojection, within
    /// tolerance, of every camera that has no view in it yet.
    pub(super) fn add_reached(
        &self,
        position: &Vec3,
        grids: &[Grid],
        used: &[Vec<bool>],
        chosen: &mut Vec<(usize, usize)>,
    ) {
        let before = chosen.len();
        for c in 0..grids.len() {
            if chosen[..before].iter().any(|&(have, _)| have == c) {
                continue;
            }
            let Some(q) = self.seen_by(c)(position) else { continue };
            if let Some(k) = grids[c].nearest_unused(&used[c], &q, self.options.reprojection_tol_px) {
                chosen.push((c, k));
            }
        }
    }

    /// `point` with the unused centre nearest to its reprojection within tolerance in every
    /// camera that has none of its views yet, re-triangulated (kept only if consistent), until
    /// no camera is added or twice.
    pub(super) fn grow(
        &self,
        views: &[Vec<Option<View>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        mut point: Point,
    ) -> Point {
        for _ in 0..2 {
            let mut chosen = point.views.clone();
            self.add_reached(&point.triangulated.position, grids, used, &mut chosen);
            if chosen.len() == point.views.len() {
                break;
            }
            chosen.sort_unstable();
            let all: Vec<View> = chosen.iter().filter_map(|&(c, k)| views[c][k]).collect();
            match triangulate(&self.rig, &all, &self.options.triangulation) {
                Ok(t) if self.consistent(&t) => point = Point { triangulated: t, views: chosen, ..point },
                _ => break,
            }
        }
        point
    }

    /// Straight rays: every epipolar pair of unused centres (`pair(a, i, b, j)` hears of
    /// each), triangulated and extended to every other camera's nearest unused centre to the
    /// pair's point; kept when every view reprojects within tolerance, scored by the RMS.
    pub(super) fn extended_pairs(
        &self,
        views: &[Vec<Option<View>>],
        used: &[Vec<bool>],
        grids: &[Grid],
        found: &Found,
        pair: &mut dyn FnMut(usize, usize, usize, usize),
    ) -> Candidates {
        let opts = &self.options;
        let n_cams = views.len();
        let mut candidates = Candidates::default();
        let mut seen: std::collections::HashSet<Vec<(usize, usize)>> = std::collections::HashSet::new();
        let unused = unused_lists(used);
        for a in 0..n_cams {
            for b in a + 1..n_cams {
                let pairs = match found.pairs(a, b) {
                    Some(pairs) => pairs.iter().copied().filter(|&(i, j)| !used[a][i] && !used[b][j]).collect(),
                    None => self.epipolar_pairs(a, b, views, &unused, used),
                };
                for (i, j) in pairs {
                    pair(a, i, b, j);
                    let extended = match found.extension(a, i, b, j, used) {
                        Some(extended) => extended.clone(),
                        None => self.extend_pair(views, grids, used, (a, i), (b, j)),
                    };
                    let Some(mut chosen) = extended else {
                        continue;
                    };
                    chosen.sort_unstable();
                    if !seen.insert(chosen.clone()) {
                        continue;
                    }
                    let all: Vec<View> = chosen.iter().filter_map(|&(c, k)| views[c][k]).collect();
                    if let Ok(t) = triangulate(&self.rig, &all, &opts.triangulation)
                        && self.consistent(&t)
                    {
                        candidates.push(&chosen, t.rms_px, Some(t));
                    }
                }
            }
        }
        candidates
    }

    /// The unused centres `(i in a, j in b)` within the epipolar tolerance of each other by
    /// the fundamental matrix (straight rays), in order of `i` then `j`. `unused` lists each
    /// camera's centres unused when it was made (most are used once tracks run: scanning
    /// them all for every camera pair cost more than the rest of the frame).
    pub(super) fn epipolar_pairs(
        &self,
        a: usize,
        b: usize,
        views: &[Vec<Option<View>>],
        unused: &[Vec<usize>],
        used: &[Vec<bool>],
    ) -> Vec<(usize, usize)> {
        let cams = self.rig.cameras;
        let tol = self.options.epipolar_tol_px;
        let mut out = Vec::new();
        let f = &self.fundamental[a][b];
        // Camera b's unused ideal pixels once, not once for each centre of a.
        let in_b: Vec<(usize, Vector3<f64>)> = unused[b]
            .iter()
            .filter_map(|&j| views[b][j].filter(|_| !used[b][j]).map(|v| (j, homogeneous(&v.ideal_pixel(&cams[b])))))
            .collect();
        if in_b.is_empty() {
            return out;
        }
        for &i in &unused[a] {
            let Some(va) = views[a][i].filter(|_| !used[a][i]) else { continue };
            let line = f * homogeneous(&va.ideal_pixel(&cams[a]));
            let norm = line.x.hypot(line.y);
            if norm == 0.0 {
                continue;
            }
            // The distance |l·x| / |l_xy| within the band, without a division a pair.
            let bound = tol * norm;
            out.extend(in_b.iter().filter(|(_, x)| line.dot(x).abs() <= bound).map(|&(j, _)| (i, j)));
        }
        out
    }
}

/// What [`Matcher::sure_points`] made that [`Matcher::extended_pairs`] would make again:
/// each camera pair's epipolar pairs and each pair's extension. The centres no prediction
/// claimed were searched twice. Both stay exact as sure points take centres: the pairs with
/// a centre taken since are left out, and an extension whose centres are all still unused is
/// what extending the pair again would give (a camera's nearest unused centre is still the
/// nearest when others have been taken, and none is found where none was).
#[derive(Default)]
pub(super) struct Found {
    cameras: usize,
    /// By camera pair `a · cameras + b` (a < b).
    pairs: Vec<Option<Vec<(usize, usize)>>>,
    extensions: std::collections::HashMap<(usize, usize, usize, usize), Extension>,
}

/// A pair's views extended to the cameras its point reaches; `None` when the pair does not
/// triangulate.
pub(super) type Extension = Option<Vec<(usize, usize)>>;

impl Found {
    pub(super) fn new(cameras: usize) -> Self {
        Found { cameras, pairs: vec![None; cameras * cameras], ..Found::default() }
    }

    pub(super) fn pairs(&self, a: usize, b: usize) -> Option<&[(usize, usize)]> {
        self.pairs.get(a * self.cameras + b)?.as_deref()
    }

    /// The pair's extension when it is still what extending it again would give.
    pub(super) fn extension(&self, a: usize, i: usize, b: usize, j: usize, used: &[Vec<bool>]) -> Option<&Extension> {
        self.extensions
            .get(&(a, i, b, j))
            .filter(|extended| extended.as_ref().is_none_or(|chosen| chosen.iter().all(|&(c, k)| !used[c][k])))
    }
}

/// Each camera's centres not used, ascending.
pub(super) fn unused_lists(used: &[Vec<bool>]) -> Vec<Vec<usize>> {
    used.iter().map(|u| (0..u.len()).filter(|&k| !u[k]).collect()).collect()
}

pub(super) fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}
