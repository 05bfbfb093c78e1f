//! Triangulation: the paper's DLT (eq. 6) and linear least squares (eq. 7), refined by a
//! few Gauss–Newton steps on the reprojection error, with each point's covariance. Through a
//! refractive window (the multimedia model) the start is the rays' least-squares intersection.

use nalgebra::{Matrix2x3, Matrix3, SMatrix, Vector2, Vector3};
use primas_calib::{Camera, Vec3};

/// The eleven DLT coefficients of a camera (paper eq. 6), for undistorted pixels:
/// `x = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)`, `y` likewise with L5–L8.
///
/// From the camera model: `P = K·[R | t]` scaled so that `P₃₄ = 1`; `L = P / P₃₄`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dlt {
    /// The paper's L1…L11 (eq. 6).
    pub l: [f64; 11],
}

impl Dlt {
    /// The DLT coefficients of `camera`; `None` when the world origin lies in the camera's
    /// principal plane (`P₃₄ = t_z = 0`), where the normalisation `L12 = 1` is impossible.
    pub fn from_camera(camera: &Camera) -> Option<Self> {
        let p = projection_matrix(camera);
        let s = p[(2, 3)];
        if s.abs() < 1e-12 {
            return None;
        }
        let mut l = [0.0; 11];
        for (k, slot) in l.iter_mut().enumerate() {
            *slot = p[(k / 4, k % 4)] / s;
        }
        Some(Dlt { l })
    }

    /// Eq. 6: the undistorted pixel of a world point (`None` on the vanishing plane).
    pub fn project(&self, x: &Vec3) -> Option<Vector2<f64>> {
        let l = &self.l;
        let d = l[8] * x.x + l[9] * x.y + l[10] * x.z + 1.0;
        (d.abs() > 1e-15).then(|| {
            Vector2::new(
                (l[0] * x.x + l[1] * x.y + l[2] * x.z + l[3]) / d,
                (l[4] * x.x + l[5] * x.y + l[6] * x.z + l[7]) / d,
            )
        })
    }

    /// The two rows of eq. 7's `A·X = b` for an observed undistorted pixel `(x, y)`:
    /// `(L1 − x L9) X + (L2 − x L10) Y + (L3 − x L11) Z = x − L4`, and with L5–L8 for `y`.
    pub fn rows(&self, pixel: &Vector2<f64>) -> [([f64; 3], f64); 2] {
        let l = &self.l;
        let (x, y) = (pixel.x, pixel.y);
        [
            ([l[0] - x * l[8], l[1] - x * l[9], l[2] - x * l[10]], x - l[3]),
            ([l[4] - y * l[8], l[5] - y * l[9], l[6] - y * l[10]], y - l[7]),
        ]
    }
}

/// `P = K·[R | t]` of a camera (for undistorted pixels).
pub fn projection_matrix(camera: &Camera) -> SMatrix<f64, 3, 4> {
    let k = camera.interior.k_matrix();
    let r = camera.exterior.rotation.matrix();
    let mut rt = SMatrix::<f64, 3, 4>::zeros();
    rt.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&camera.exterior.translation);
    k * rt
}

/// Why a point could not be triangulated. The point is then NaN, never a wrong value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Failure {
    /// Fewer than two cameras saw it.
    TooFewViews,
    /// The rays are (nearly) parallel: the intersection is undetermined.
    ParallelRays,
    /// The solution lies behind (or on) a camera that saw it.
    BehindCamera,
    /// An observed centre could not be undistorted (outside the valid lens model).
    Undistortion,
    /// A DLT could not be formed for a camera (world origin in its principal plane).
    Degenerate,
}

impl Failure {
    /// A short code for tables and Python (`"too-few-views"`, …).
    pub fn code(self) -> &'static str {
        match self {
            Failure::TooFewViews => "too-few-views",
            Failure::ParallelRays => "parallel-rays",
            Failure::BehindCamera => "behind-camera",
            Failure::Undistortion => "undistortion",
            Failure::Degenerate => "degenerate",
        }
    }
}

/// A triangulated point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangulated {
    /// World position.
    pub position: Vec3,
    /// Covariance of `position` for the given centroid noise, world units².
    pub covariance: Matrix3<f64>,
    /// RMS reprojection error over the views used, pixels.
    pub rms_px: f64,
    /// The largest reprojection error of one view, pixels.
    pub worst_px: f64,
    /// Views used.
    pub views: usize,
}

/// One observation for triangulation: camera index, observed (distorted) pixel, and its
/// undistorted normalised coordinates (computed once by [`View::new`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// The camera.
    pub camera: usize,
    /// The observed (distorted) centre, pixels.
    pub pixel: Vector2<f64>,
    /// Its undistorted normalised coordinates.
    pub normalised: Vector2<f64>,
}

impl View {
    /// Undistorts `pixel` of camera `camera`.
    pub fn new(cameras: &[Camera], camera: usize, pixel: Vector2<f64>) -> Result<Self, Failure> {
        let cam = cameras.get(camera).ok_or(Failure::Degenerate)?;
        let normalised = cam.undistort_normalised(&pixel).map_err(|_| Failure::Undistortion)?;
        Ok(View { camera, pixel, normalised })
    }

    /// The undistorted (ideal pinhole) pixel.
    pub fn ideal_pixel(&self, camera: &Camera) -> Vector2<f64> {
        camera.interior.pixel(&self.normalised)
    }

    /// The viewing ray's unit direction in world coordinates (on the camera's side of a window).
    pub fn direction(&self, camera: &Camera) -> Vec3 {
        camera.exterior.rotation.inverse() * Vec3::new(self.normalised.x, self.normalised.y, 1.0).normalize()
    }

    /// The viewing ray where the point is: `(origin, unit direction)`, through the camera's
    /// window into the object medium if it has one; `None` when the ray misses the window.
    pub fn ray(&self, camera: &Camera) -> Option<(Vec3, Vec3)> {
        camera.ray_from_normalised(&self.normalised)
    }
}

/// Options of [`triangulate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangulateOptions {
    /// Gauss–Newton steps on the reprojection error after eq. 7 (0 = the paper's linear
    /// estimate only).
    pub refine_steps: usize,
    /// Centroid noise per axis, px, for the covariance (per camera: `sigma_px[camera]`
    /// if given, else this).
    pub sigma_px: f64,
    /// Smallest angle between two rays, degrees, below which the rays count as parallel.
    pub min_ray_angle_deg: f64,
}

impl Default for TriangulateOptions {
    fn default() -> Self {
        TriangulateOptions { refine_steps: 3, sigma_px: 0.1, min_ray_angle_deg: 0.5 }
    }
}

/// Cameras prepared for triangulation: their DLTs (eq. 6) and noise levels.
#[derive(Clone, Debug)]
pub struct Rig<'a> {
    /// The cameras.
    pub cameras: &'a [Camera],
    dlt: Vec<Option<Dlt>>,
    /// The cameras' projection centres (world).
    centres: Vec<Vec3>,
    /// Centroid noise per camera, px: the calibration's residual RMS where known.
    pub sigma_px: Vec<f64>,
}

impl<'a> Rig<'a> {
    /// Prepares `cameras`; the noise of each is its calibration residual, else `default_sigma_px`.
    pub fn new(cameras: &'a [Camera], default_sigma_px: f64) -> Self {
        Rig {
            cameras,
            dlt: cameras.iter().map(Dlt::from_camera).collect(),
            centres: cameras.iter().map(|c| c.exterior.centre()).collect(),
            sigma_px: cameras.iter().map(|c| c.residual_rms_px.unwrap_or(default_sigma_px)).collect(),
        }
    }

    /// The DLT of camera `c`.
    pub fn dlt(&self, c: usize) -> Option<&Dlt> {
        self.dlt.get(c).and_then(Option::as_ref)
    }
}

/// Triangulates one point from two or more views: undistortion, eq. 7, then Gauss–Newton on
/// the reprojection error, then the covariance `(Jᵀ Σ⁻¹ J)⁻¹`.
///
/// Through refractive windows the DLT does not hold: the start is then the least-squares
/// intersection of the rays in the object medium ([`intersect_rays`]).
pub fn triangulate(rig: &Rig<'_>, views: &[View], options: &TriangulateOptions) -> Result<Triangulated, Failure> {
    triangulate_reprojecting(rig, views, options, None)
}

/// [`triangulate`], also giving the point's reprojection in each view (in `views` order),
/// from the Gauss–Newton's last pass: the matcher compares them with the centres near them.
pub(crate) fn triangulate_reprojecting(
    rig: &Rig<'_>,
    views: &[View],
    options: &TriangulateOptions,
    reprojected: Option<&mut Vec<Vector2<f64>>>,
) -> Result<Triangulated, Failure> {
    if views.len() < 2 {
        return Err(Failure::TooFewViews);
    }
    if views.iter().any(|v| rig.cameras.get(v.camera).is_some_and(|c| c.window.is_some())) {
        let rays = object_rays(rig, views)?;
        return triangulate_from_rays(rig, views, &rays, options, reprojected);
    }
    // Eq. 7 on undistorted pixels: A·X = b, X = (AᵀA)⁻¹ Aᵀ b, each row scaled to unit norm
    // so that no camera dominates by the size of its coefficients.
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    // Ray directions of (up to) the first 32 views, for the parallel-rays test.
    let mut directions = [Vec3::zeros(); 32];
    for v in views {
        let cam = rig.cameras.get(v.camera).ok_or(Failure::Degenerate)?;
        let ideal = v.ideal_pixel(cam);
        let dlt = rig.dlt(v.camera).ok_or(Failure::Degenerate)?;
        for (a, b) in dlt.rows(&ideal) {
            let a = Vector3::from(a);
            let n = a.norm();
            if n == 0.0 {
                return Err(Failure::Degenerate);
            }
            ata += a * a.transpose() / (n * n);
            atb += a * (b / (n * n));
        }
    }
    for (d, v) in directions.iter_mut().zip(views) {
        *d = v.direction(&rig.cameras[v.camera]);
    }
    if !spread(views.len().min(32), |i| directions[i], options.min_ray_angle_deg) {
        return Err(Failure::ParallelRays);
    }
    let x = ata.try_inverse().ok_or(Failure::ParallelRays)? * atb;
    if !x.iter().all(|v| v.is_finite()) {
        return Err(Failure::ParallelRays);
    }
    refine(rig, views, x, options, reprojected)
}

/// [`triangulate_reprojecting`] through refractive windows, with the views' rays in the
/// object medium given (`rays[i]` is `views[i]`'s, as [`View::ray`] makes it): the start is
/// their weighted least-squares intersection.
pub(crate) fn triangulate_from_rays(
    rig: &Rig<'_>,
    views: &[View],
    rays: &[(Vec3, Vec3)],
    options: &TriangulateOptions,
    reprojected: Option<&mut Vec<Vector2<f64>>>,
) -> Result<Triangulated, Failure> {
    let first = intersect_rays(rays, options.min_ray_angle_deg)?;
    // Each ray weighted as the reprojection error weighs it: an offset δ across a ray at
    // distance z from its camera moves its image by about f·δ/z, so the ray counts
    // (f / (σ z))². From there Gauss–Newton ends after its first pass more often
    // (test_cavity: 1.15 passes a point instead of 1.42).
    let weights = views.iter().map(|v| {
        let camera = &rig.cameras[v.camera];
        let sigma = rig.sigma_px.get(v.camera).copied().unwrap_or(options.sigma_px).max(1e-12);
        let z = (first - rig.centres[v.camera]).norm();
        (camera.interior.fx / (sigma * z)).powi(2)
    });
    let start = weighted_intersection(rays, weights).unwrap_or(first);
    refine(rig, views, start, options, reprojected)
}

/// Some two of the `n` unit directions `direction(0..n)` at least `min_angle_deg` apart (else
/// the rays count as parallel).
fn spread(n: usize, direction: impl Fn(usize) -> Vec3, min_angle_deg: f64) -> bool {
    let min_cos = min_angle_deg.to_radians().cos();
    (0..n).any(|i| (i + 1..n).any(|j| direction(i).dot(&direction(j)).abs() < min_cos))
}

/// What Gauss–Newton needs of a view: its camera and its observed (distorted) pixel.
pub(crate) trait Observed {
    fn camera(&self) -> usize;
    fn pixel(&self) -> Vector2<f64>;
}

impl Observed for View {
    fn camera(&self) -> usize {
        self.camera
    }
    fn pixel(&self) -> Vector2<f64> {
        self.pixel
    }
}

/// `(camera, observed pixel)`.
impl Observed for (usize, Vector2<f64>) {
    fn camera(&self) -> usize {
        self.0
    }
    fn pixel(&self) -> Vector2<f64> {
        self.1
    }
}

/// [`triangulate_reprojecting`] from a point already near (a track's prediction, or the point
/// of most of the same views): Gauss–Newton starts there, so neither eq. 7 nor the centres'
/// undistortion is needed. The rays' spread is judged from the camera centres to `start`.
/// With no refinement steps asked for, the paper's linear estimate as before.
pub(crate) fn triangulate_near(
    rig: &Rig<'_>,
    observed: &[(usize, Vector2<f64>)],
    start: Vec3,
    options: &TriangulateOptions,
    reprojected: Option<&mut Vec<Vector2<f64>>>,
) -> Result<Triangulated, Failure> {
    if observed.len() < 2 {
        return Err(Failure::TooFewViews);
    }
    if options.refine_steps == 0 || !start.iter().all(|v| v.is_finite()) {
        let views = observed.iter().map(|&(c, p)| View::new(rig.cameras, c, p)).collect::<Result<Vec<_>, _>>()?;
        return triangulate_reprojecting(rig, &views, options, reprojected);
    }
    if observed.iter().any(|&(c, _)| c >= rig.cameras.len()) {
        return Err(Failure::Degenerate);
    }
    // The parallel-rays test on (up to) the first 32 views' rays, each direction made when the
    // test asks for it: nearly always the first two are apart, and no other is made.
    let direction = |i: usize| (start - rig.centres[observed[i].0]).normalize();
    if !spread(observed.len().min(32), direction, options.min_ray_angle_deg) {
        return Err(Failure::ParallelRays);
    }
    refine(rig, observed, start, options, reprojected)
}

/// Gauss–Newton on the reprojection error from `x`, then the covariance `(Jᵀ Σ⁻¹ J)⁻¹`.
/// Stops early once a step is small enough that the next would not change the figures (see
/// below): from eq. 7 or from a track's prediction that is after the first step.
/// `reprojected`, when given, receives the projections of the final point.
fn refine<O: Observed>(
    rig: &Rig<'_>,
    views: &[O],
    mut x: Vec3,
    options: &TriangulateOptions,
    mut reprojected: Option<&mut Vec<Vector2<f64>>>,
) -> Result<Triangulated, Failure> {
    // Gauss–Newton on the reprojection error (3 unknowns), weighted by each camera's noise.
    let sigma = |c: usize| rig.sigma_px.get(c).copied().unwrap_or(options.sigma_px).max(1e-12);
    let mut info = Matrix3::zeros();
    let (mut sum2, mut worst2) = (0.0, 0.0_f64);
    // Each view's residual and Jacobian of the last pass.
    let mut linear: Vec<(Vector2<f64>, Matrix2x3<f64>)> = Vec::with_capacity(views.len());
    // The distance from the nearest camera: the scale of the projection's curvature.
    let reach = views
        .iter()
        .filter_map(|v| rig.centres.get(v.camera()))
        .map(|c| (x - c).norm_squared())
        .fold(f64::INFINITY, f64::min)
        .sqrt();
    for step in 0..=options.refine_steps {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        (sum2, worst2) = (0.0, 0.0);
        linear.clear();
        if let Some(r) = reprojected.as_deref_mut() {
            r.clear();
        }
        for v in views {
            let cam = &rig.cameras[v.camera()];
            let (pixel, d_point) = cam.project_with_point_jacobian(&x).ok_or(Failure::BehindCamera)?;
            if let Some(r) = reprojected.as_deref_mut() {
                r.push(pixel);
            }
            let r = v.pixel() - pixel;
            let s = sigma(v.camera());
            let w = 1.0 / (s * s);
            jtj += d_point.transpose() * d_point * w;
            jtr += d_point.transpose() * r * w;
            sum2 += r.norm_squared();
            worst2 = worst2.max(r.norm_squared());
            linear.push((r, d_point));
        }
        info = jtj;
        if step == options.refine_steps {
            break;
        }
        let Some(delta) = jtj.try_inverse().map(|inv| inv * jtr) else { break };
        x += delta;
        let step_length = delta.norm();
        if step_length <= 1e-7 * (1.0 + x.norm()) || step_length <= 1e-4 * reach {
            // Converged. A step δ for a point at distance z from a camera leaves an error of
            // about |δ|²/z (the projection's curvature) plus |δ| times the residuals' relative
            // size (~1e-4): a step of 1e-4·z leaves ~1e-8·z, 40 nm at 4 m, far below any
            // ray's noise. The residuals and reprojections at the new position follow from
            // this pass's Jacobians (their second-order term, f·(|δ|/z)², is ≤ 1e-8·f px), so
            // no pass of projections is spent on evaluating them again.
            (sum2, worst2) = (0.0, 0.0);
            for (k, (r, d_point)) in linear.iter().enumerate() {
                let moved = d_point * delta;
                let r = r - moved;
                sum2 += r.norm_squared();
                worst2 = worst2.max(r.norm_squared());
                if let Some(pixel) = reprojected.as_deref_mut().and_then(|p| p.get_mut(k)) {
                    *pixel += moved;
                }
            }
            break;
        }
    }
    let covariance = info.try_inverse().ok_or(Failure::ParallelRays)?;
    Ok(Triangulated {
        position: x,
        covariance,
        rms_px: (sum2 / views.len() as f64).sqrt(),
        worst_px: worst2.sqrt(),
        views: views.len(),
    })
}

fn object_rays(rig: &Rig<'_>, views: &[View]) -> Result<Vec<(Vec3, Vec3)>, Failure> {
    views
        .iter()
        .map(|v| v.ray(rig.cameras.get(v.camera).ok_or(Failure::Degenerate)?).ok_or(Failure::BehindCamera))
        .collect()
}

/// The point nearest to all rays `(origin, unit direction)` in least squares:
/// `Σ (I − d dᵀ)·X = Σ (I − d dᵀ)·o`. Fails when no two rays are `min_angle_deg` apart.
pub fn intersect_rays(rays: &[(Vec3, Vec3)], min_angle_deg: f64) -> Result<Vec3, Failure> {
    if rays.len() < 2 {
        return Err(Failure::TooFewViews);
    }
    if !spread(rays.len(), |i| rays[i].1, min_angle_deg) {
        return Err(Failure::ParallelRays);
    }
    weighted_intersection(rays, std::iter::repeat(1.0)).ok_or(Failure::ParallelRays)
}

/// The point nearest to the rays in least squares, ray i weighted by `weights[i]`
/// (`Σ wᵢ (I − d dᵀ)·X = Σ wᵢ (I − d dᵀ)·o`); `None` when the weighted system is singular
/// or a weight is not finite.
fn weighted_intersection(rays: &[(Vec3, Vec3)], weights: impl IntoIterator<Item = f64>) -> Option<Vec3> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for ((o, d), w) in rays.iter().zip(weights) {
        let p = (Matrix3::identity() - d * d.transpose()) * w;
        a += p;
        b += p * o;
    }
    let x = a.try_inverse()? * b;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// OpenPTV's estimate of a point (liboptv's `point_position`): the mean of the midpoints of
/// the shortest segments between every pair of rays, and the mean length of those segments
/// (its "ray convergence"). Not optimal (the reprojection error is what [`triangulate`]
/// minimises); it is here so that results can be compared with OpenPTV's exactly.
pub fn pairwise_midpoints(rig: &Rig<'_>, views: &[View]) -> Result<(Vec3, f64), Failure> {
    if views.len() < 2 {
        return Err(Failure::TooFewViews);
    }
    let rays = object_rays(rig, views)?;
    let (mut sum, mut skew, mut pairs) = (Vec3::zeros(), 0.0, 0.0);
    for (i, a) in rays.iter().enumerate() {
        for b in &rays[i + 1..] {
            let (midpoint, distance) = skew_midpoint(a, b).ok_or(Failure::ParallelRays)?;
            sum += midpoint;
            skew += distance;
            pairs += 1.0;
        }
    }
    Ok((sum / pairs, skew / pairs))
}

/// The midpoint of the shortest segment between two rays `(origin, unit direction)` and the
/// segment's length; `None` for parallel rays.
pub(crate) fn skew_midpoint((o1, d1): &(Vec3, Vec3), (o2, d2): &(Vec3, Vec3)) -> Option<(Vec3, f64)> {
    let across = d1.cross(d2);
    let scale = across.norm_squared();
    if scale < 1e-24 {
        return None;
    }
    let gap = o2 - o1;
    let on1 = o1 + d1 * (gap.cross(d2).dot(&across) / scale);
    let on2 = o2 + d2 * (gap.cross(d1).dot(&across) / scale);
    Some(((on1 + on2) * 0.5, (on1 - on2).norm()))
}
