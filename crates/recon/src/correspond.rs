//! Multi-camera correspondence of unlabeled marker centres.
//!
//! Per frame: (1) every predicted 3D position (from the tracker) is projected into each
//! camera and takes the nearest unused centre within a gate; two or more such views are
//! triangulated and kept if they agree. (2) The remaining centres are paired by epipolar
//! distance over every camera pair, each pair triangulated and extended to every other camera
//! whose nearest unused centre reprojects within tolerance. (3) Candidates are taken
//! greedily — most views first, then lowest reprojection error — each 2D centre used at most
//! once. A two-view candidate is only taken when it is unambiguous (neither of its centres
//! has another epipolar partner left), which is what suppresses ghost points (false
//! intersections) in two-camera set-ups; the tracker's predictions resolve the rest.

use nalgebra::{Matrix3, Vector2, Vector3};
use primas_calib::{Camera, Vec3};

use crate::triangulate::{Rig, TriangulateOptions, Triangulated, View, triangulate};

/// Tolerances of the correspondence search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrespondOptions {
    /// Largest distance of a centre from the epipolar line of its partner, px (undistorted).
    pub epipolar_tol_px: f64,
    /// Largest reprojection error of a view of an accepted point, px.
    pub reprojection_tol_px: f64,
    /// Gate around a predicted position's projection, px.
    pub prediction_gate_px: f64,
    pub triangulation: TriangulateOptions,
}

impl Default for CorrespondOptions {
    fn default() -> Self {
        CorrespondOptions {
            epipolar_tol_px: 1.0,
            reprojection_tol_px: 1.0,
            prediction_gate_px: 4.0,
            triangulation: TriangulateOptions::default(),
        }
    }
}

impl CorrespondOptions {
    /// Tolerances scaled to the centroid noise `sigma_px` (e.g. the calibration residual):
    /// 6σ for epipolar and reprojection distances (at least 0.3 px).
    pub fn for_noise(sigma_px: f64) -> Self {
        let tol = (6.0 * sigma_px).max(0.3);
        CorrespondOptions { epipolar_tol_px: tol, reprojection_tol_px: tol, ..CorrespondOptions::default() }
    }
}

/// Where the tracker expects a marker, and how far from there a point may be to count as it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    pub position: Vec3,
    /// 3D gate, world units.
    pub gate: f64,
}

/// A reconstructed point with the centres it was made from.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub triangulated: Triangulated,
    /// `(camera, index into that camera's centre list)` of every view used.
    pub views: Vec<(usize, usize)>,
    /// Index of the prediction that found it, if any.
    pub prediction: Option<usize>,
}

/// The cameras with everything the per-frame search reuses: DLTs and fundamental matrices.
#[derive(Clone, Debug)]
pub struct Matcher<'a> {
    pub rig: Rig<'a>,
    /// `fundamental[a][b]`: `x_bᵀ F x_a = 0` for undistorted homogeneous pixels.
    fundamental: Vec<Vec<Matrix3<f64>>>,
    pub options: CorrespondOptions,
}

impl<'a> Matcher<'a> {
    pub fn new(cameras: &'a [Camera], options: CorrespondOptions) -> Self {
        let rig = Rig::new(cameras, options.triangulation.sigma_px);
        let fundamental = cameras.iter().map(|a| cameras.iter().map(|b| fundamental(a, b)).collect()).collect();
        Matcher { rig, fundamental, options }
    }

    /// Reconstructs one frame. `centres[c]` are camera c's observed (distorted) centres;
    /// `predictions` are expected 3D positions (may be empty); a point found from a prediction
    /// must lie within its gate.
    pub fn frame(&self, centres: &[Vec<Vector2<f64>>], predictions: &[Prediction]) -> Vec<Point> {
        let cams = self.rig.cameras;
        let n_cams = cams.len().min(centres.len());
        // Undistort every centre once.
        let views: Vec<Vec<Option<View>>> =
            (0..n_cams).map(|c| centres[c].iter().map(|p| View::new(cams, c, *p).ok()).collect()).collect();
        let mut used: Vec<Vec<bool>> = views.iter().map(|v| v.iter().map(Option::is_none).collect()).collect();
        let mut points = Vec::new();
        let opts = &self.options;

        // (1) Predictions seen by three or more cameras first; two-view ones wait until the
        // well-supported points of step (2) have claimed their centres.
        // Each camera's centres go to the predictions by optimal assignment within the gate,
        // so two markers whose images lie close together do not steal each other's centre.
        let claimed = self.assign_predictions(predictions, centres, &used, n_cams);
        let mut deferred = Vec::new();
        for (pi, chosen) in claimed.into_iter().enumerate() {
            if chosen.len() < 3 {
                if chosen.len() == 2 {
                    deferred.push(pi);
                }
                continue;
            }
            let in_gate =
                |p: &Point| (p.triangulated.position - predictions[pi].position).norm() <= predictions[pi].gate;
            match self.accept(&views, &chosen, Some(pi), centres, &used).filter(in_gate) {
                Some(point) if point.views.len() >= 3 => {
                    for &(c, k) in &point.views {
                        used[c][k] = true;
                    }
                    points.push(point);
                }
                Some(_) => deferred.push(pi),
                None => {}
            }
        }

        // (2) Candidates from epipolar pairs, extended to the other cameras.
        let mut candidates: Vec<(Vec<(usize, usize)>, Triangulated)> = Vec::new();
        // Epipolar partners of each unused centre in each other camera, to judge ambiguity:
        // partners[(offset[c] + k) · n_cams + other].
        let mut offset = Vec::with_capacity(n_cams + 1);
        offset.push(0);
        for u in &used {
            offset.push(offset.last().copied().unwrap_or(0) + u.len());
        }
        let mut partners = vec![0u16; offset[n_cams] * n_cams];
        let slot = |c: usize, k: usize, other: usize| (offset[c] + k) * n_cams + other;
        for a in 0..n_cams {
            for b in a + 1..n_cams {
                let f = &self.fundamental[a][b];
                for (i, va) in views[a].iter().enumerate() {
                    let Some(va) = va.filter(|_| !used[a][i]) else { continue };
                    let line = f * homogeneous(&va.ideal_pixel(&cams[a]));
                    let norm = line.x.hypot(line.y);
                    if norm == 0.0 {
                        continue;
                    }
                    for (j, vb) in views[b].iter().enumerate() {
                        let Some(vb) = vb.filter(|_| !used[b][j]) else { continue };
                        let d = line.dot(&homogeneous(&vb.ideal_pixel(&cams[b]))).abs() / norm;
                        if d > opts.epipolar_tol_px {
                            continue;
                        }
                        partners[slot(a, i, b)] += 1;
                        partners[slot(b, j, a)] += 1;
                        let Ok(pair) = triangulate(&self.rig, &[va, vb], &opts.triangulation) else { continue };
                        // Extend to every other camera.
                        let mut chosen = vec![(a, i), (b, j)];
                        for c in (0..n_cams).filter(|&c| c != a && c != b) {
                            let Some(q) = cams[c].project(&pair.position) else { continue };
                            if let Some(k) = nearest_unused(&centres[c], &used[c], &q, opts.reprojection_tol_px) {
                                chosen.push((c, k));
                            }
                        }
                        chosen.sort_unstable();
                        if candidates.iter().any(|(v, _)| *v == chosen) {
                            continue;
                        }
                        let all: Vec<View> = chosen.iter().filter_map(|&(c, k)| views[c][k]).collect();
                        if let Ok(t) = triangulate(&self.rig, &all, &opts.triangulation)
                            && self.consistent(&t, &all)
                        {
                            candidates.push((chosen, t));
                        }
                    }
                }
            }
        }

        // (3) Greedy selection: most views, then lowest error. Three-view and larger points
        // first, then the deferred two-view predictions, then two-view points that are
        // unambiguous (neither centre has another epipolar partner in the other camera).
        candidates.sort_by(|(va, ta), (vb, tb)| vb.len().cmp(&va.len()).then(ta.rms_px.total_cmp(&tb.rms_px)));
        let take = |chosen: &[(usize, usize)], used: &mut Vec<Vec<bool>>| {
            if chosen.iter().any(|&(c, k)| used[c][k]) {
                return false;
            }
            for &(c, k) in chosen {
                used[c][k] = true;
            }
            true
        };
        let (multi, pairs): (Vec<_>, Vec<_>) = candidates.into_iter().partition(|(v, _)| v.len() >= 3);
        for (chosen, t) in multi {
            if take(&chosen, &mut used) {
                points.push(Point { triangulated: t, views: chosen, prediction: None });
            }
        }
        for pi in deferred {
            let chosen = self.near_prediction(&predictions[pi].position, centres, &used, n_cams);
            if let Some(point) = self
                .accept(&views, &chosen, Some(pi), centres, &used)
                .filter(|p| (p.triangulated.position - predictions[pi].position).norm() <= predictions[pi].gate)
                && take(&point.views, &mut used)
            {
                points.push(point);
            }
        }
        for (chosen, t) in pairs {
            if let [(a, i), (b, j)] = chosen[..]
                && (partners[slot(a, i, b)] > 1 || partners[slot(b, j, a)] > 1)
            {
                continue;
            }
            if take(&chosen, &mut used) {
                points.push(Point { triangulated: t, views: chosen, prediction: None });
            }
        }
        points
    }

    /// For every prediction, the centre it gets in each camera: per camera an optimal
    /// assignment of projected predictions to unused centres within the gate, solved on the
    /// small connected groups of the gate graph (mostly one prediction and one centre).
    fn assign_predictions(
        &self,
        predictions: &[Prediction],
        centres: &[Vec<Vector2<f64>>],
        used: &[Vec<bool>],
        n_cams: usize,
    ) -> Vec<Vec<(usize, usize)>> {
        let mut out: Vec<Vec<(usize, usize)>> = vec![Vec::new(); predictions.len()];
        let gate2 = self.options.prediction_gate_px.powi(2);
        for c in 0..n_cams {
            let projected: Vec<Option<Vector2<f64>>> =
                predictions.iter().map(|p| self.rig.cameras[c].project(&p.position)).collect();
            // Edges of the gate graph: (prediction, centre, squared distance).
            let mut edges = Vec::new();
            for (pi, q) in projected.iter().enumerate() {
                let Some(q) = q else { continue };
                for (k, p) in centres[c].iter().enumerate() {
                    let d2 = (p - q).norm_squared();
                    if !used[c][k] && d2 <= gate2 {
                        edges.push((pi, k, d2));
                    }
                }
            }
            // Connected groups by union–find over predictions (0..P) and centres (P..P+K).
            let np = predictions.len();
            let mut parent: Vec<usize> = (0..np + centres[c].len()).collect();
            for &(pi, k, _) in &edges {
                let (a, b) = (root(&mut parent, pi), root(&mut parent, np + k));
                parent[a] = b;
            }
            let mut groups: std::collections::BTreeMap<usize, Vec<(usize, usize, f64)>> =
                std::collections::BTreeMap::new();
            for e in edges {
                let r = root(&mut parent, e.0);
                groups.entry(r).or_default().push(e);
            }
            for group in groups.values() {
                if let [(pi, k, _)] = group[..] {
                    out[pi].push((c, k));
                    continue;
                }
                let mut preds: Vec<usize> = group.iter().map(|e| e.0).collect();
                let mut cents: Vec<usize> = group.iter().map(|e| e.1).collect();
                preds.sort_unstable();
                preds.dedup();
                cents.sort_unstable();
                cents.dedup();
                let mut cost = vec![f64::INFINITY; preds.len() * cents.len()];
                for &(pi, k, d2) in group {
                    let (r, col) = (preds.binary_search(&pi).unwrap_or(0), cents.binary_search(&k).unwrap_or(0));
                    cost[r * cents.len() + col] = d2;
                }
                for (r, col) in crate::assign::assign(&cost, preds.len(), cents.len(), gate2 * (1.0 + 1e-9)) {
                    out[preds[r]].push((c, cents[col]));
                }
            }
        }
        out
    }

    /// The nearest unused centre to a prediction's projection in each camera, within the gate.
    fn near_prediction(
        &self,
        pred: &Vec3,
        centres: &[Vec<Vector2<f64>>],
        used: &[Vec<bool>],
        n_cams: usize,
    ) -> Vec<(usize, usize)> {
        (0..n_cams)
            .filter_map(|c| {
                let q = self.rig.cameras[c].project(pred)?;
                nearest_unused(&centres[c], &used[c], &q, self.options.prediction_gate_px).map(|k| (c, k))
            })
            .collect()
    }

    /// Triangulates the chosen views and keeps the point if every view agrees; views that
    /// disagree are dropped once (the rest re-triangulated).
    fn accept(
        &self,
        views: &[Vec<Option<View>>],
        chosen: &[(usize, usize)],
        prediction: Option<usize>,
        centres: &[Vec<Vector2<f64>>],
        used: &[Vec<bool>],
    ) -> Option<Point> {
        if chosen.len() < 2 {
            return None;
        }
        let all: Vec<View> = chosen.iter().filter_map(|&(c, k)| views[c][k]).collect();
        let t = triangulate(&self.rig, &all, &self.options.triangulation).ok()?;
        // With three or more views the point is better known than the prediction was: in
        // each camera take the unused centre nearest to its reprojection (two close marker
        // images are told apart by the other cameras).
        let mut chosen = chosen.to_vec();
        if chosen.len() >= 3 {
            let mut changed = false;
            for (c, k) in &mut chosen {
                let Some(q) = self.rig.cameras[*c].project(&t.position) else { continue };
                if let Some(best) = nearest_unused(&centres[*c], &used[*c], &q, self.options.reprojection_tol_px)
                    && best != *k
                {
                    *k = best;
                    changed = true;
                }
            }
            if changed {
                chosen.sort_unstable();
                chosen.dedup();
                return self.accept_views(views, &chosen, prediction);
            }
        }
        self.accept_views(views, &chosen, prediction)
    }

    /// The second half of [`Matcher::accept`]: triangulate, check, drop the worst view once.
    fn accept_views(
        &self,
        views: &[Vec<Option<View>>],
        chosen: &[(usize, usize)],
        prediction: Option<usize>,
    ) -> Option<Point> {
        if chosen.len() < 2 {
            return None;
        }
        let all: Vec<View> = chosen.iter().filter_map(|&(c, k)| views[c][k]).collect();
        let t = triangulate(&self.rig, &all, &self.options.triangulation).ok()?;
        if self.consistent(&t, &all) {
            return Some(Point { triangulated: t, views: chosen.to_vec(), prediction });
        }
        // Drop the worst view and try again (a wrong nearest centre in one camera).
        let worst = all
            .iter()
            .enumerate()
            .map(|(i, v)| {
                (i, self.rig.cameras[v.camera].project(&t.position).map_or(f64::INFINITY, |q| (q - v.pixel).norm()))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        let kept: Vec<(usize, usize)> =
            chosen.iter().enumerate().filter(|(i, _)| *i != worst).map(|(_, v)| *v).collect();
        if kept.len() < 2 {
            return None;
        }
        let all: Vec<View> = kept.iter().filter_map(|&(c, k)| views[c][k]).collect();
        let t = triangulate(&self.rig, &all, &self.options.triangulation).ok()?;
        self.consistent(&t, &all).then_some(Point { triangulated: t, views: kept, prediction })
    }

    /// Every view reprojects within tolerance. Two views check each other only through one
    /// degree of freedom (the epipolar distance), so they get half the tolerance.
    fn consistent(&self, t: &Triangulated, views: &[View]) -> bool {
        let tol =
            if views.len() == 2 { 0.5 * self.options.reprojection_tol_px } else { self.options.reprojection_tol_px };
        views
            .iter()
            .all(|v| self.rig.cameras[v.camera].project(&t.position).is_some_and(|q| (q - v.pixel).norm() <= tol))
    }
}

fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

/// The nearest centre not yet used within `gate` px of `q`.
fn nearest_unused(centres: &[Vector2<f64>], used: &[bool], q: &Vector2<f64>, gate: f64) -> Option<usize> {
    let mut best = None;
    let mut best_d2 = gate * gate;
    for (k, p) in centres.iter().enumerate() {
        if used.get(k).copied().unwrap_or(true) {
            continue;
        }
        let d2 = (p - q).norm_squared();
        if d2 <= best_d2 {
            best_d2 = d2;
            best = Some(k);
        }
    }
    best
}

/// Union–find root with path halving.
fn root(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// `F` with `x_bᵀ F x_a = 0` for undistorted pixels of cameras `a` and `b`.
pub fn fundamental(a: &Camera, b: &Camera) -> Matrix3<f64> {
    // X_b = R_ab X_a + t_ab with R_ab = R_b R_aᵀ, t_ab = t_b − R_ab t_a; E = [t_ab]× R_ab.
    let r_ab = b.exterior.rotation.matrix() * a.exterior.rotation.matrix().transpose();
    let t = b.exterior.translation - r_ab * a.exterior.translation;
    let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let e = tx * r_ab;
    let ka_inv = a.interior.k_matrix().try_inverse().unwrap_or_else(Matrix3::zeros);
    let kb_inv = b.interior.k_matrix().try_inverse().unwrap_or_else(Matrix3::zeros);
    kb_inv.transpose() * e * ka_inv
}
