//! Two-view and point geometry for linear starts: the essential matrix with outlier
//! rejection and its decomposition into a relative orientation, linear triangulation from
//! calibrated views, and the rigid fit that moves a calibration into a user's world frame.
//!
//! Everything works on normalised (undistorted) image coordinates `(x′, y′)` of the one
//! camera model, so it serves every calibration method the same way.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

use crate::camera::{Camera, Exterior, Vec3};

/// The relative orientation of two cameras: `X₂ = R·X₁ + t` for camera coordinates, with
/// `|t| = 1` (two views alone do not give the scale).
#[derive(Clone, Debug, PartialEq)]
pub struct RelativePose {
    /// The second camera's attitude relative to the first's.
    pub rotation: Rotation3<f64>,
    /// The second camera's translation, unit length.
    pub translation: Vec3,
    /// Which correspondences agree with it (Sampson distance within the threshold).
    pub inliers: Vec<bool>,
}

/// A small deterministic generator for sampling (the same input gives the same start).
pub(crate) struct Lcg(pub(crate) u64);

impl Lcg {
    /// A sample of `0..n`.
    pub(crate) fn below(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 33) % n as u64) as usize
    }
}

/// The linear eight-point essential matrix from correspondences `indices` (`x₂ᵀ E x₁ = 0`),
/// projected onto the essential manifold (singular values 1, 1, 0).
pub(crate) fn essential_linear(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    indices: impl Iterator<Item = usize>,
) -> Option<Matrix3<f64>> {
    fundamental_linear(x1, x2, indices).and_then(|f| to_essential(&f))
}

/// The nearest essential matrix (singular values 1, 1, 0) to `f`.
fn to_essential(f: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = f.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let e = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0)) * v_t;
    e.iter().all(|v| v.is_finite()).then_some(e)
}

/// The linear eight-point fundamental matrix of normalised coordinates, rank 2 but not
/// forced to be essential: with focal lengths a few percent off (a camera profile's
/// nominal ones) no essential matrix fits to within pixels, but a fundamental one does,
/// so the consensus is found with it and only the pose is taken from its nearest
/// essential matrix.
fn fundamental_linear(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    indices: impl Iterator<Item = usize>,
) -> Option<Matrix3<f64>> {
    fundamental_weighted(x1, x2, &indices.collect::<Vec<_>>(), None)
}

/// The eight-point fit with Hartley's normalisation (each view's points centred and scaled
/// to a mean distance of √2), its rows weighted by `1 / Sampson denominator` of `previous`
/// when given: the algebraic error then approximates the geometric one, which is what a
/// consensus of pixel-noisy points needs (the plain algebraic fit of 2.5 px noise left a
/// sixth of the inliers of the true geometry outside an 8 px threshold).
fn fundamental_weighted(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    indices: &[usize],
    previous: Option<&Matrix3<f64>>,
) -> Option<Matrix3<f64>> {
    if indices.len() < 8 {
        return None;
    }
    let normaliser = |x: &[Vector2<f64>]| -> Matrix3<f64> {
        let k = indices.len() as f64;
        let centre = indices.iter().map(|&i| x[i]).sum::<Vector2<f64>>() / k;
        let mean = indices.iter().map(|&i| (x[i] - centre).norm()).sum::<f64>() / k;
        let s = if mean > 0.0 { std::f64::consts::SQRT_2 / mean } else { 1.0 };
        Matrix3::new(s, 0.0, -s * centre.x, 0.0, s, -s * centre.y, 0.0, 0.0, 1.0)
    };
    let (t1, t2) = (normaliser(x1), normaliser(x2));
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for &i in indices {
        let (a, b) = (t1 * Vector3::new(x1[i].x, x1[i].y, 1.0), t2 * Vector3::new(x2[i].x, x2[i].y, 1.0));
        let weight = previous.map_or(1.0, |f| {
            let (p, q) = (Vector3::new(x1[i].x, x1[i].y, 1.0), Vector3::new(x2[i].x, x2[i].y, 1.0));
            let (fp, ftq) = (f * p, f.transpose() * q);
            let den = fp.x * fp.x + fp.y * fp.y + ftq.x * ftq.x + ftq.y * ftq.y;
            if den > 0.0 { 1.0 / den } else { 0.0 }
        });
        let row = SVector::<f64, 9>::from([b.x * a.x, b.x * a.y, b.x, b.y * a.x, b.y * a.y, b.y, a.x, a.y, 1.0]);
        ata += weight * row * row.transpose();
    }
    let eigen = ata.symmetric_eigen();
    let smallest = eigen.eigenvalues.imin();
    let e = eigen.eigenvectors.column(smallest);
    let e = Matrix3::new(e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8]);
    let svd = e.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let s = svd.singular_values;
    let f = t2.transpose() * (u * Matrix3::from_diagonal(&Vector3::new(s[0], s[1], 0.0)) * v_t) * t1;
    // Scale-free: Sampson distances do not depend on it, the decomposition normalises.
    let f = f / f.norm().max(1e-300);
    f.iter().all(|v| v.is_finite()).then_some(f)
}

/// Squared Sampson distance of a correspondence to the epipolar constraint.
pub(crate) fn sampson(e: &Matrix3<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let (x1, x2) = (Vector3::new(a.x, a.y, 1.0), Vector3::new(b.x, b.y, 1.0));
    let ex1 = e * x1;
    let etx2 = e.transpose() * x2;
    let num = x2.dot(&ex1);
    let den = ex1.x * ex1.x + ex1.y * ex1.y + etx2.x * etx2.x + etx2.y * etx2.y;
    if den > 0.0 { num * num / den } else { f64::INFINITY }
}

/// The relative orientation of two calibrated views from `n ≥ 8` correspondences of
/// normalised coordinates, at one inlier `threshold` (normalised units: pixels / focal
/// length): MSAC over eight-point samples (each sample scored by its truncated squared
/// Sampson distances, so a model that fits its inliers better wins over one that merely
/// counts more), each new best polished by re-estimating from its inliers (LO-RANSAC), and
/// the one of the four decompositions of `E` that puts the points in front of both cameras.
/// `None` when there are too few correspondences or no consistent solution.
pub fn relative_pose(x1: &[Vector2<f64>], x2: &[Vector2<f64>], threshold: f64) -> Option<RelativePose> {
    relative_pose_candidates(x1, x2, threshold).into_iter().next()
}

/// [`relative_pose`]'s distinct local solutions, best (lowest truncated Sampson cost over
/// all correspondences) first. With pixels of noise and a wrong point or two, a second
/// solution can fit two views nearly as well as the true one (two views fix a rotation
/// only to a few degrees, and a reversed structure fits almost as well); a caller with
/// more knowledge (a wand's known length, a third camera) chooses among them.
pub fn relative_pose_candidates(x1: &[Vector2<f64>], x2: &[Vector2<f64>], threshold: f64) -> Vec<RelativePose> {
    let n = x1.len();
    if n < 8 || x2.len() != n || threshold.is_nan() || threshold <= 0.0 {
        return Vec::new();
    }
    let t2 = threshold * threshold;
    let consensus: Vec<usize> = match epipolar_msac(x1, x2, threshold) {
        Some(f) => (0..n).filter(|&i| sampson(&f, &x1[i], &x2[i]) < t2).collect(),
        None => Vec::new(),
    };
    let mut found: Vec<(f64, RelativePose)> = Vec::new();
    // Starts from the epipolar consensus and, in case a wrong consensus formed, from all.
    let all: Vec<usize> = (0..n).collect();
    let mut starts = pose_by_rotation_search(x1, x2, &consensus, threshold);
    starts.extend(pose_by_rotation_search(x1, x2, &all, threshold));
    for (mut rotation, mut translation) in starts {
        let mut indices = consensus.clone();
        // The consensus of the calibrated pose itself, refined on it until it settles.
        for _ in 0..4 {
            let e = translation.cross_matrix() * rotation.matrix();
            let next: Vec<usize> = (0..n).filter(|&i| sampson(&e, &x1[i], &x2[i]) < t2).collect();
            if next == indices || next.len() < 8 {
                break;
            }
            indices = next;
            (rotation, translation, _) = refine_pose(x1, x2, &indices, rotation, translation);
        }
        let e = translation.cross_matrix() * rotation.matrix();
        let cost: f64 = (0..n).map(|i| sampson(&e, &x1[i], &x2[i]).min(t2)).sum();
        let mut inliers = vec![false; n];
        for &i in &indices {
            inliers[i] = true;
        }
        if found.iter().all(|(_, p)| p.rotation.angle_to(&rotation) > 1e-3 || p.translation.dot(&translation) < 0.999) {
            found.push((cost, RelativePose { rotation, translation, inliers }));
        }
    }
    found.sort_by(|a, b| a.0.total_cmp(&b.0));
    found.into_iter().map(|(_, p)| p).collect()
}

/// Grid steps per π of rotation angle in [`pose_by_rotation_search`] (18° apart).
const GRID_STEPS: i32 = 10;

/// The calibrated relative orientation that best fits the correspondences `indices`
/// (the consensus of the epipolar search), found globally rather than from the nearest
/// essential matrix of a fundamental one: the eight-point fit of pixel-noisy points has
/// two degrees of freedom too many, which absorb the noise and can turn the rotation tens
/// of degrees (42–63° on hand-digitized wand points with 2.5 px of noise).
///
/// For a fixed rotation `R` the best baseline direction is the eigenvector of the smallest
/// eigenvalue of `Σ mᵢmᵢᵀ`, `mᵢ = R·f₁ᵢ × f₂ᵢ` with unit bearings `f` (the epipolar
/// constraint `f₂ᵀ[t]×R f₁ = t·mᵢ`), and that eigenvalue is the rotation's cost (Kneip and
/// Lynen, ICCV 2013). It is evaluated on a grid over all rotations (18° apart), the best
/// distinct minima are refined by Levenberg–Marquardt on the Sampson distances over the
/// five degrees of freedom, and those that put the points in front of both cameras are
/// returned, lowest cost first.
fn pose_by_rotation_search(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    indices: &[usize],
    threshold: f64,
) -> Vec<(Rotation3<f64>, Vec3)> {
    if indices.len() < 5 {
        return Vec::new();
    }
    let t2 = threshold * threshold;
    let bearing = |x: &Vector2<f64>| Vector3::new(x.x, x.y, 1.0).normalize();
    // The grid needs no more than a few hundred correspondences, evenly spread.
    let step = indices.len().div_ceil(300);
    let sample: Vec<usize> = indices.iter().step_by(step).copied().collect();
    let bearings: Vec<(Vec3, Vec3)> = sample.iter().map(|&i| (bearing(&x1[i]), bearing(&x2[i]))).collect();
    // Each rotation's baseline from the eigenvector; its costs the eigenvalue and, so that
    // wrong points do not choose the rotation, the truncated squared Sampson distances
    // (MSAC's score; all saturated where the grid is far from every solution, so both rank).
    let cost_of = |r: &Matrix3<f64>| -> (f64, f64, Vec3) {
        let mut m = Matrix3::<f64>::zeros();
        for (a, b) in &bearings {
            let v = (r * a).cross(b);
            m += v * v.transpose();
        }
        let eigen = m.symmetric_eigen();
        let k = eigen.eigenvalues.imin();
        let t = eigen.eigenvectors.column(k).clone_owned();
        let e = t.cross_matrix() * r;
        (eigen.eigenvalues[k], sample.iter().map(|&i| sampson(&e, &x1[i], &x2[i]).min(t2)).sum(), t)
    };
    let h = std::f64::consts::PI / f64::from(GRID_STEPS);
    let mut grid = Vec::new();
    for i in -GRID_STEPS..=GRID_STEPS {
        for j in -GRID_STEPS..=GRID_STEPS {
            for k in -GRID_STEPS..=GRID_STEPS {
                let v = Vec3::new(f64::from(i), f64::from(j), f64::from(k)) * h;
                if v.norm() <= std::f64::consts::PI + 1e-9 {
                    let r = Rotation3::new(v);
                    let (algebraic, truncated, t) = cost_of(r.matrix());
                    grid.push((algebraic, truncated, r, t));
                }
            }
        }
    }
    let mut starts: Vec<(Rotation3<f64>, Vec3)> = Vec::new();
    for by_truncated in [false, true] {
        if by_truncated {
            grid.sort_by(|a, b| a.1.total_cmp(&b.1));
        } else {
            grid.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let mut taken: Vec<Rotation3<f64>> = Vec::new();
        for (_, _, r, t) in &grid {
            if taken.iter().all(|s| s.angle_to(r) > 2.0 * h) {
                taken.push(*r);
                if starts.iter().all(|(s, _)| s.angle_to(r) > 1e-9) {
                    starts.push((*r, *t));
                }
                if taken.len() == 8 {
                    break;
                }
            }
        }
    }
    let mut refined = Vec::new();
    // Each start refined on the points it explains; if none explains five (a small true
    // rotation far from every grid point at a threshold of pixels: two cameras side by side
    // on a studio's ring), on the whole consensus instead.
    for whole_consensus in [false, true] {
        if whole_consensus && !refined.is_empty() {
            break;
        }
        for &(r, t) in &starts {
            let e = t.cross_matrix() * r.matrix();
            let inliers: Vec<usize> = if whole_consensus {
                indices.to_vec()
            } else {
                indices.iter().copied().filter(|&i| sampson(&e, &x1[i], &x2[i]) < t2).collect()
            };
            if inliers.len() < 5 {
                continue;
            }
            refined.extend(refine_start(x1, x2, indices, &inliers, (r, t), t2));
        }
    }
    refined.sort_by(|a, b| a.0.total_cmp(&b.0));
    refined.into_iter().map(|(_, r, t)| (r, t)).collect()
}

/// [`pose_by_rotation_search`]'s refinement of one start on `inliers`: each decomposition
/// that puts nearly every inlier in front of both cameras, with its truncated cost over
/// `indices`.
fn refine_start(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    indices: &[usize],
    inliers: &[usize],
    (r, t): (Rotation3<f64>, Vec3),
    t2: f64,
) -> Vec<(f64, Rotation3<f64>, Vec3)> {
    let first = Exterior { rotation: Rotation3::identity(), translation: Vec3::zeros() };
    let (r, t, _) = refine_pose(x1, x2, inliers, r, t);
    let e = t.cross_matrix() * r.matrix();
    let cost: f64 = indices.iter().map(|&i| sampson(&e, &x1[i], &x2[i]).min(t2)).sum();
    [t, -t]
        .into_iter()
        .filter(|t| {
            let second = Exterior { rotation: r, translation: *t };
            let front =
                inliers.iter().filter(|&&i| triangulate(&[(&first, x1[i]), (&second, x2[i])]).is_some()).count();
            // Of the four decompositions, the one with (nearly) every point in front.
            10 * front >= 9 * inliers.len()
        })
        .map(|t| (cost, r, t))
        .collect()
}

/// Levenberg–Marquardt on the Sampson distances of `indices` over a relative orientation's
/// five degrees of freedom (a rotation increment, the baseline direction in its tangent
/// plane); returns the pose and its sum of squared distances.
fn refine_pose(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    indices: &[usize],
    mut r: Rotation3<f64>,
    mut t: Vec3,
) -> (Rotation3<f64>, Vec3, f64) {
    let essential = |r: &Rotation3<f64>, t: &Vec3| t.cross_matrix() * r.matrix();
    let residuals = |e: &Matrix3<f64>, out: &mut Vec<f64>| {
        out.clear();
        for &i in indices {
            let (a, b) = (Vector3::new(x1[i].x, x1[i].y, 1.0), Vector3::new(x2[i].x, x2[i].y, 1.0));
            let (ea, etb) = (e * a, e.transpose() * b);
            let den = ea.x * ea.x + ea.y * ea.y + etb.x * etb.x + etb.y * etb.y;
            out.push(if den > 0.0 { b.dot(&ea) / den.sqrt() } else { 0.0 });
        }
    };
    let moved = |r: &Rotation3<f64>, t: &Vec3, d: &SVector<f64, 5>| -> (Rotation3<f64>, Vec3) {
        let axis = if t.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
        let b1 = t.cross(&axis).normalize();
        let b2 = t.cross(&b1);
        (Rotation3::new(Vec3::new(d[0], d[1], d[2])) * r, (t + b1 * d[3] + b2 * d[4]).normalize())
    };
    let (mut res, mut probe_plus, mut probe_minus) = (Vec::new(), Vec::new(), Vec::new());
    residuals(&essential(&r, &t), &mut res);
    let mut cost: f64 = res.iter().map(|v| v * v).sum();
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let mut jtj = SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = SVector::<f64, 5>::zeros();
        let mut columns = vec![[0.0f64; 5]; indices.len()];
        for p in 0..5 {
            let mut d = SVector::<f64, 5>::zeros();
            d[p] = 1e-6;
            let (rp, tp) = moved(&r, &t, &d);
            residuals(&essential(&rp, &tp), &mut probe_plus);
            let (rm, tm) = moved(&r, &t, &(-d));
            residuals(&essential(&rm, &tm), &mut probe_minus);
            for (k, column) in columns.iter_mut().enumerate() {
                column[p] = (probe_plus[k] - probe_minus[k]) / 2e-6;
            }
        }
        for (k, column) in columns.iter().enumerate() {
            let j = SVector::<f64, 5>::from(*column);
            jtj += j * j.transpose();
            jtr += j * res[k];
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for p in 0..5 {
                a[(p, p)] *= 1.0 + lambda;
                a[(p, p)] += 1e-15;
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&(-jtr))) else { break };
            let (rn, tn) = moved(&r, &t, &step);
            residuals(&essential(&rn, &tn), &mut probe_plus);
            let next: f64 = probe_plus.iter().map(|v| v * v).sum();
            if next < cost {
                let relative = (cost - next) / cost.max(1e-300);
                (r, t, cost) = (rn, tn, next);
                std::mem::swap(&mut res, &mut probe_plus);
                lambda = (lambda * 0.3).max(1e-9);
                improved = relative > 1e-14;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (r, t, cost)
}

/// What [`relative_pose_adaptive`] tried: each threshold (normalised units) with the
/// inliers it found, of how many correspondences.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseSearch {
    /// Each threshold tried (normalised units) with the inliers its best pose had.
    pub tried: Vec<(f64, usize)>,
    /// The correspondences searched.
    pub correspondences: usize,
    /// The threshold of the returned pose.
    pub threshold: f64,
}

/// [`relative_pose_candidates`] with the threshold read from the data: a first consensus at a
/// generous `start` (real digitizing has pixels of noise, which a threshold made for the
/// sim's tenths of a pixel splits into a hundred small "consensuses"), then the threshold set
/// to three times the robust spread (1.4826 × median) of the best pose's Sampson distances,
/// not below `floor`, and the poses found again; twice, so that the inliers settle. Returns
/// the candidates at the last threshold tried (`search.threshold`), best first.
pub fn relative_pose_adaptive(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    floor: f64,
    start: f64,
) -> (Vec<RelativePose>, PoseSearch) {
    let n = x1.len();
    let mut search = PoseSearch { correspondences: n, ..PoseSearch::default() };
    let mut threshold = start.max(floor);
    let mut best = Vec::new();
    for _ in 0..3 {
        let candidates = relative_pose_candidates(x1, x2, threshold);
        let Some(rel) = candidates.first() else {
            search.tried.push((threshold, 0));
            break;
        };
        search.tried.push((threshold, rel.inliers.iter().filter(|v| **v).count()));
        search.threshold = threshold;
        let e = rel.translation.cross_matrix() * rel.rotation.matrix();
        let mut d: Vec<f64> = (0..n).map(|i| sampson(&e, &x1[i], &x2[i]).sqrt()).collect();
        best = candidates;
        let mid = d.len() / 2;
        let spread = 1.4826 * *d.select_nth_unstable_by(mid, f64::total_cmp).1;
        let next = (3.0 * spread).max(floor);
        if (next / threshold - 1.0).abs() < 0.05 {
            break;
        }
        threshold = next;
    }
    (best, search)
}

/// The epipolar geometry (a rank-2 fundamental matrix of normalised coordinates) by MSAC
/// with local optimisation, at `threshold`.
fn epipolar_msac(x1: &[Vector2<f64>], x2: &[Vector2<f64>], threshold: f64) -> Option<Matrix3<f64>> {
    let n = x1.len();
    let t2 = threshold * threshold;
    let cost = |e: &Matrix3<f64>| -> (f64, usize) {
        let mut c = 0.0;
        let mut k = 0;
        for i in 0..n {
            let d = sampson(e, &x1[i], &x2[i]);
            if d < t2 {
                c += d;
                k += 1;
            } else {
                c += t2;
            }
        }
        (c, k)
    };
    // Re-estimates from the inliers while the cost falls.
    let polish = |mut e: Matrix3<f64>, mut best: (f64, usize)| -> (Matrix3<f64>, (f64, usize)) {
        for _ in 0..6 {
            let inliers: Vec<usize> = (0..n).filter(|&i| sampson(&e, &x1[i], &x2[i]) < t2).collect();
            let Some(next) = fundamental_weighted(x1, x2, &inliers, Some(&e)) else { break };
            let c = cost(&next);
            if c.0 >= best.0 * (1.0 - 1e-9) {
                break;
            }
            (e, best) = (next, c);
        }
        (e, best)
    };
    let mut rng = Lcg(0x5EED);
    let mut best: Option<(Matrix3<f64>, (f64, usize))> = None;
    let (max_iterations, mut needed, mut iteration) = (5000usize, 5000usize, 0usize);
    while iteration < needed.min(max_iterations) {
        iteration += 1;
        let mut sample = [0usize; 8];
        for k in 0..8 {
            loop {
                let i = rng.below(n);
                if !sample[..k].contains(&i) {
                    sample[k] = i;
                    break;
                }
            }
        }
        let Some(e) = fundamental_linear(x1, x2, sample.iter().copied()) else { continue };
        let c = cost(&e);
        if best.as_ref().is_none_or(|b| c.0 < b.1.0) {
            let (e, c) = polish(e, c);
            // Iterations for 99.9 % confidence of one all-inlier sample at this inlier ratio.
            let w = (c.1 as f64 / n as f64).powi(8);
            needed = if w >= 1.0 { 1 } else { ((1e-3f64).ln() / (1.0 - w).ln()).ceil().max(50.0) as usize };
            best = Some((e, c));
        }
    }
    let (e, (_, inliers)) = best?;
    (inliers >= 8).then_some(e)
}

/// Linear triangulation of one point from two or more calibrated views (exterior and
/// normalised coordinates), reweighted by depth so that it minimises (nearly) the image
/// distances rather than an algebraic error. `None` when the rays are parallel or the
/// point is not in front of every view.
pub fn triangulate(views: &[(&Exterior, Vector2<f64>)]) -> Option<Vec3> {
    if views.len() < 2 {
        return None;
    }
    let mut weights = vec![1.0; views.len()];
    let mut point = None;
    for _ in 0..3 {
        let mut ata = Matrix3::<f64>::zeros();
        let mut atb = Vec3::zeros();
        for ((exterior, x), w) in views.iter().zip(&weights) {
            let r = exterior.rotation.matrix();
            let t = exterior.translation;
            // x′ = (r₁·X + t₁)/(r₃·X + t₃)  ⇒  (x′ r₃ − r₁)·X = t₁ − x′ t₃, likewise for y′.
            for (row, xi, ti) in [(0, x.x, t.x), (1, x.y, t.y)] {
                let a = (r.row(2) * xi - r.row(row)).transpose() * *w;
                ata += a * a.transpose();
                atb += a * ((ti - xi * t.z) * *w);
            }
        }
        let p = ata.try_inverse().map(|inv| inv * atb)?;
        for ((exterior, _), w) in views.iter().zip(weights.iter_mut()) {
            let z = exterior.to_camera(&p).z;
            if z <= 0.0 {
                return None;
            }
            *w = 1.0 / z;
        }
        point = Some(p);
    }
    point.filter(|p| p.iter().all(|v| v.is_finite()))
}

/// [`triangulate`] that survives a view the point is behind (a start's camera that is
/// still far off, or a wrongly identified marker): with every view when that works,
/// otherwise from the pair whose point lies in front of most views, re-triangulated from
/// those views.
pub fn triangulate_in_front(views: &[(&Exterior, Vector2<f64>)]) -> Option<Vec3> {
    if let Some(p) = triangulate(views) {
        return Some(p);
    }
    let mut best: Option<(usize, Vec3)> = None;
    for i in 0..views.len() {
        for j in i + 1..views.len() {
            let Some(p) = triangulate(&[views[i], views[j]]) else { continue };
            let front = views.iter().filter(|(e, _)| e.to_camera(&p).z > 0.0).count();
            if best.is_none_or(|b| front > b.0) {
                best = Some((front, p));
            }
        }
    }
    let (_, p) = best?;
    let front: Vec<(&Exterior, Vector2<f64>)> =
        views.iter().copied().filter(|(e, _)| e.to_camera(&p).z > 0.0).collect();
    triangulate(&front).or(Some(p))
}

/// Triangulates one point from pixels seen by `cameras` (pairs of camera index and pixel):
/// undistortion, then [`triangulate`]; through refractive windows the rays' least-squares
/// intersection in the object medium refined by Gauss–Newton on the reprojection error.
/// `None` with fewer than two usable views.
pub fn triangulate_pixels(cameras: &[Camera], pixels: &[(usize, Vector2<f64>)]) -> Option<Vec3> {
    if pixels.iter().any(|(c, _)| cameras.get(*c).is_some_and(|c| c.window.is_some())) {
        return triangulate_refracted(cameras, pixels);
    }
    let views: Vec<(&Exterior, Vector2<f64>)> = pixels
        .iter()
        .filter_map(|(c, p)| {
            let camera = cameras.get(*c)?;
            camera.undistort_normalised(p).ok().map(|n| (&camera.exterior, n))
        })
        .collect();
    triangulate(&views)
}

/// [`triangulate_pixels`] through refractive windows.
fn triangulate_refracted(cameras: &[Camera], pixels: &[(usize, Vector2<f64>)]) -> Option<Vec3> {
    let views: Vec<(&Camera, Vector2<f64>, (Vec3, Vec3))> = pixels
        .iter()
        .filter_map(|(c, p)| {
            let camera = cameras.get(*c)?;
            Some((camera, *p, camera.ray(p).ok()??))
        })
        .collect();
    if views.len() < 2 {
        return None;
    }
    let (mut a, mut b) = (Matrix3::<f64>::zeros(), Vec3::zeros());
    for (_, _, (origin, direction)) in &views {
        let across = Matrix3::identity() - direction * direction.transpose();
        a += across;
        b += across * origin;
    }
    let mut x = a.try_inverse()? * b;
    for _ in 0..3 {
        let (mut jtj, mut jtr) = (Matrix3::<f64>::zeros(), Vec3::zeros());
        for (camera, pixel, _) in &views {
            let p = camera.project_with_jacobians(&x)?;
            jtj += p.d_point.transpose() * p.d_point;
            jtr += p.d_point.transpose() * (pixel - p.pixel);
        }
        x += jtj.try_inverse()? * jtr;
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Fewest points [`resect_normalised`] accepts: a six-point DLT sample needs a margin of
/// others to be told right from wrong.
pub const MIN_RESECTION_POINTS: usize = 12;

/// Six-point samples [`resect_normalised`] tries.
const RESECTION_SAMPLES: usize = 200;

/// A calibrated camera's exterior from world points and their normalised image coordinates
/// (the interior known, no starting value): the registration of a new camera against points
/// that cameras already placed triangulate, as incremental structure from motion does.
/// Six-point DLT samples are scored by the points they put within `threshold` (normalised
/// units) in front of the camera; the best sample's points are solved again by DLT, then
/// Gauss–Newton on the reprojection error with a Huber loss at `threshold`. `None` with
/// fewer than [`MIN_RESECTION_POINTS`] points, or when no sample explains half of them.
pub fn resect_normalised(points: &[Vec3], image: &[Vector2<f64>], threshold: f64) -> Option<Exterior> {
    let n = points.len();
    if n < MIN_RESECTION_POINTS || image.len() != n || threshold.is_nan() || threshold <= 0.0 {
        return None;
    }
    let inliers = |e: &Exterior| -> Vec<usize> {
        (0..n)
            .filter(|&i| {
                let x = e.to_camera(&points[i]);
                x.z > 0.0 && (x.xy() / x.z - image[i]).norm() < threshold
            })
            .collect()
    };
    let mut rng = Lcg(0x5E_C7);
    let mut best: Option<Vec<usize>> = None;
    for _ in 0..RESECTION_SAMPLES {
        let mut sample: Vec<usize> = Vec::with_capacity(6);
        while sample.len() < 6 {
            let i = rng.below(n);
            if !sample.contains(&i) {
                sample.push(i);
            }
        }
        let (obj, img): (Vec<Vec3>, Vec<Vector2<f64>>) = sample.iter().map(|&i| (points[i], image[i])).unzip();
        let Some(e) = crate::plate::dlt(&obj, &img).and_then(|p| exterior_of_projection(&p)) else { continue };
        let found = inliers(&e);
        if best.as_ref().is_none_or(|b| found.len() > b.len()) {
            best = Some(found);
        }
    }
    let best = best.filter(|b| 2 * b.len() >= n && b.len() >= 6)?;
    let (obj, img): (Vec<Vec3>, Vec<Vector2<f64>>) = best.iter().map(|&i| (points[i], image[i])).unzip();
    let start = crate::plate::dlt(&obj, &img).and_then(|p| exterior_of_projection(&p))?;
    Some(refine_exterior(start, points, image, threshold))
}

/// `[R | t]` from a DLT projection of normalised coordinates (`P = λ·[R | t]`): the sign of
/// λ from `det`, `R` the nearest rotation, `λ` the mean singular value.
fn exterior_of_projection(p: &SMatrix<f64, 3, 4>) -> Option<Exterior> {
    let m = p.fixed_view::<3, 3>(0, 0).into_owned();
    let sign = if m.determinant() < 0.0 { -1.0 } else { 1.0 };
    let svd = (m * sign).svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let r = u * v_t;
    let scale = svd.singular_values.sum() / 3.0;
    if scale.is_nan() || scale <= 0.0 || r.determinant() <= 0.0 {
        return None;
    }
    let translation = p.column(3).into_owned() * (sign / scale);
    translation
        .iter()
        .all(|v| v.is_finite())
        .then(|| Exterior { rotation: Rotation3::from_matrix_unchecked(r), translation })
}

/// Damped Gauss–Newton steps of the exterior alone in [`Exterior::perturbed`]'s chart,
/// Huber weights at `threshold`, each step kept only if it lowers the robust cost.
fn refine_exterior(start: Exterior, points: &[Vec3], image: &[Vector2<f64>], threshold: f64) -> Exterior {
    let huber =
        |s: f64| if s <= threshold * threshold { s } else { 2.0 * threshold * s.sqrt() - threshold * threshold };
    let cost = |e: &Exterior| -> f64 {
        points
            .iter()
            .zip(image)
            .map(|(p, x)| {
                let c = e.to_camera(p);
                if c.z <= 0.0 { huber(1.0) } else { huber((c.xy() / c.z - x).norm_squared()) }
            })
            .sum()
    };
    let (mut e, mut current, mut damping) = (start, cost(&start), 1e-6);
    for _ in 0..20 {
        let mut jtj = SMatrix::<f64, 6, 6>::zeros();
        let mut jtr = SVector::<f64, 6>::zeros();
        for (p, x) in points.iter().zip(image) {
            let c = e.to_camera(p);
            if c.z <= 0.0 {
                continue;
            }
            let r = x - c.xy() / c.z;
            let s = r.norm();
            let w = if s <= threshold { 1.0 } else { threshold / s };
            // ∂(x/z, y/z)/∂X_cam, then ∂X_cam/∂(δω, δt) = [−[X_cam]× | I].
            let d = SMatrix::<f64, 2, 3>::new(1.0 / c.z, 0.0, -c.x / (c.z * c.z), 0.0, 1.0 / c.z, -c.y / (c.z * c.z));
            let cross = Matrix3::new(0.0, -c.z, c.y, c.z, 0.0, -c.x, -c.y, c.x, 0.0);
            let mut j = SMatrix::<f64, 2, 6>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-d * cross));
            j.fixed_view_mut::<2, 3>(0, 3).copy_from(&d);
            jtj += j.transpose() * j * w;
            jtr += j.transpose() * r * w;
        }
        let mut improved = false;
        while damping < 1e6 {
            let mut a = jtj;
            for i in 0..6 {
                a[(i, i)] += damping * jtj[(i, i)].max(1e-12);
            }
            let Some(delta) = a.cholesky().map(|c| c.solve(&jtr)) else { break };
            let next = e.perturbed(&std::array::from_fn(|i| delta[i]));
            let c = cost(&next);
            if c < current {
                let small = delta.norm() < 1e-12;
                (e, current, damping) = (next, c, (damping * 0.1).max(1e-9));
                improved = !small;
                break;
            }
            damping *= 10.0;
        }
        if !improved {
            break;
        }
    }
    e
}

/// The rigid motion that maps `from` onto `to` in the least-squares sense (Kabsch/Umeyama
/// without scale): `to ≈ R·from + t`. `None` with fewer than three points or when they are
/// collinear.
pub fn rigid_fit(from: &[Vec3], to: &[Vec3]) -> Option<(Rotation3<f64>, Vec3)> {
    let n = from.len();
    if n < 3 || to.len() != n {
        return None;
    }
    let mean = |p: &[Vec3]| p.iter().sum::<Vec3>() / n as f64;
    let (mf, mt) = (mean(from), mean(to));
    let mut h = Matrix3::<f64>::zeros();
    for (a, b) in from.iter().zip(to) {
        h += (a - mf) * (b - mt).transpose();
    }
    let svd = h.svd(true, true);
    // Rank 2 at least: three points not on one line.
    if svd.singular_values[1] < 1e-12 * svd.singular_values[0].max(1e-300) {
        return None;
    }
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = v_t.transpose() * d * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    Some((rotation, mt - rotation * mf))
}

/// Moves a calibration into a user's world frame: `measured` are points triangulated with
/// `cameras` (e.g. the markers of a static L-frame), `design` the same points in the wanted
/// frame. Returns the cameras in the new frame and the RMS distance of the fit (metres),
/// which tells whether the frame was measured well; `None` when the points cannot fix the
/// frame (fewer than three, or collinear).
pub fn align_to_world(cameras: &[Camera], measured: &[Vec3], design: &[Vec3]) -> Option<(Vec<Camera>, f64)> {
    let (rotation, translation) = rigid_fit(measured, design)?;
    let rms = (measured.iter().zip(design).map(|(m, d)| (rotation * m + translation - d).norm_squared()).sum::<f64>()
        / measured.len() as f64)
        .sqrt();
    let moved = cameras
        .iter()
        .map(|c| {
            // X_new = Q·X_old + q  ⇒  X_cam = R·Qᵀ·X_new + (t − R·Qᵀ·q).
            let r = c.exterior.rotation * rotation.inverse();
            let mut moved = c.clone();
            moved.exterior = Exterior { rotation: r, translation: c.exterior.translation - r * translation };
            moved
        })
        .collect();
    Some((moved, rms))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pseudo(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    /// A camera is resected from points it sees without a start: exactly from clean points,
    /// within the noise with 0.1 px of noise and 30 % of the points wrong.
    #[test]
    fn resection_with_outliers() {
        let mut seed = 11;
        let camera = Exterior::look_at(Vec3::new(3.0, -1.0, 1.5), Vec3::new(0.0, 0.0, 1.0), Vec3::z()).expect("valid");
        let points: Vec<Vec3> = (0..300)
            .map(|_| Vec3::new(2.0 * pseudo(&mut seed), 2.0 * pseudo(&mut seed), 1.0 + 2.0 * pseudo(&mut seed)))
            .collect();
        let clean: Vec<Vector2<f64>> = points
            .iter()
            .map(|p| {
                let c = camera.to_camera(p);
                c.xy() / c.z
            })
            .collect();
        let f = 1500.0; // px
        let exact = resect_normalised(&points, &clean, 2.0 / f).expect("resected");
        assert!((exact.rotation.matrix() - camera.rotation.matrix()).amax() < 1e-9);
        assert!((exact.centre() - camera.centre()).norm() < 1e-9, "centre {:?}", exact.centre());
        let noisy: Vec<Vector2<f64>> = clean
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let noise = Vector2::new(pseudo(&mut seed), pseudo(&mut seed)) * (0.35 / f);
                let wrong = Vector2::new(pseudo(&mut seed), pseudo(&mut seed)) * (400.0 / f);
                if i % 10 < 3 { x + wrong } else { x + noise }
            })
            .collect();
        let e = resect_normalised(&points, &noisy, 2.0 / f).expect("resected");
        assert!((e.centre() - camera.centre()).norm() < 2e-3, "centre {:?} vs {:?}", e.centre(), camera.centre());
        // Too few points, or none consistent: no answer rather than a wrong one.
        assert!(resect_normalised(&points[..8], &clean[..8], 2.0 / f).is_none());
        let scrambled: Vec<Vector2<f64>> = clean.iter().rev().copied().collect();
        assert!(resect_normalised(&points, &scrambled, 2.0 / f).is_none());
    }

    /// The relative orientation is recovered exactly from clean points, and still with 20 %
    /// of the correspondences replaced by wrong ones.
    #[test]
    fn relative_pose_with_outliers() {
        let mut seed = 3;
        let second = Exterior::look_at(Vec3::new(2.0, 0.3, 0.2), Vec3::new(0.0, 0.0, 5.0), Vec3::new(0.0, -1.0, 0.0))
            .expect("valid");
        let first = Exterior { rotation: Rotation3::identity(), translation: Vec3::zeros() };
        let points: Vec<Vec3> = (0..200)
            .map(|_| Vec3::new(3.0 * pseudo(&mut seed), 3.0 * pseudo(&mut seed), 5.0 + 3.0 * pseudo(&mut seed)))
            .collect();
        let project = |e: &Exterior, p: &Vec3| {
            let c = e.to_camera(p);
            Vector2::new(c.x / c.z, c.y / c.z)
        };
        let x1: Vec<Vector2<f64>> = points.iter().map(|p| project(&first, p)).collect();
        let clean: Vec<Vector2<f64>> = points.iter().map(|p| project(&second, p)).collect();
        let t = second.translation.normalize();
        let rel = relative_pose(&x1, &clean, 1e-3).expect("a solution");
        assert!((rel.rotation.matrix() - second.rotation.matrix()).amax() < 1e-9, "rotation from clean points");
        assert!((rel.translation - t).norm() < 1e-9, "translation direction {:?} vs {t:?}", rel.translation);
        let mut x2 = clean.clone();
        for x in x2.iter_mut().step_by(5) {
            *x += Vector2::new(0.05 + 0.1 * pseudo(&mut seed), 0.1 * pseudo(&mut seed));
        }
        let rel = relative_pose(&x1, &x2, 1e-3).expect("a solution");
        // A wrong point that happens to lie within the threshold of its epipolar line is
        // kept; it moves the linear estimate a little (the engine refines it later).
        assert!(rel.rotation.angle_to(&second.rotation) < 1e-4, "rotation with outliers");
        assert!((rel.translation - t).norm() < 1e-3);
        let flagged: Vec<usize> = (0..x2.len()).filter(|&i| !rel.inliers[i]).collect();
        assert!(flagged.iter().all(|i| i % 5 == 0), "only wrong correspondences are rejected");
        assert!(flagged.len() >= 36, "{} of the 40 wrong correspondences rejected", flagged.len());
        let x2 = clean;
        // Triangulation in the recovered frame puts the points in front at the true depth ratio.
        let p = triangulate(&[(&first, x1[1]), (&second, x2[1])]).expect("in front");
        assert!((p - points[1]).norm() < 1e-9);
    }

    /// The rigid fit recovers a known motion and moving cameras keeps every projection.
    #[test]
    fn rigid_fit_and_world_alignment() {
        let q = Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let qt = Vec3::new(1.0, -2.0, 0.5);
        let from = [Vec3::zeros(), Vec3::x(), Vec3::new(0.0, 0.6, 0.0), Vec3::new(0.2, 0.1, 0.0)];
        let to: Vec<Vec3> = from.iter().map(|p| q * p + qt).collect();
        let (r, t) = rigid_fit(&from, &to).expect("fit");
        assert!((r.matrix() - q.matrix()).amax() < 1e-12 && (t - qt).norm() < 1e-12, "{r:?} {t:?}");
        assert!(rigid_fit(&[Vec3::zeros(), Vec3::x(), 2.0 * Vec3::x()], &to[..3]).is_none(), "collinear");
        let interior = crate::camera::Interior::pinhole(800.0, 800.0, 320.0, 240.0);
        let exterior = Exterior::look_at(Vec3::new(0.0, -3.0, 1.0), Vec3::zeros(), Vec3::z()).expect("valid");
        let camera = Camera::new("c", 640, 480, interior, exterior);
        let (moved, rms) = align_to_world(std::slice::from_ref(&camera), &from, &to).expect("aligned");
        assert!(rms < 1e-12);
        for p in &from {
            let a = camera.project(p).expect("in front");
            let b = moved[0].project(&(q * p + qt)).expect("in front");
            assert!((a - b).norm() < 1e-9);
        }
    }
}
