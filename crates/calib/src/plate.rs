//! Plate calibration: the paper's standard method (Simultaneous Multi-frame Analytical
//! Calibration, refs. \[4\]–\[6\]): a planar object with markers at known positions recorded in
//! three or more poses by all cameras; unknowns are every camera's interior, distortion and
//! exterior parameters and the plate's pose per recording ("nuisance parameters").
//!
//! No manual initial estimate: per view a homography, Zhang's closed-form interior estimate
//! (zero skew), exteriors from the homographies, cameras linked through the poses they
//! share; then the engine ([`crate::lsq`]). The world frame is the plate's frame in its first
//! pose. Control points need not be planar for the refinement, but the linear start needs
//! them to be (z = 0).

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

use crate::camera::{Camera, Distortion, DistortionModel, Exterior, INTERIOR_LEN, Interior, Vec3};
use crate::lsq::{self, MAX_NUISANCE, Problem, ResidualBlock, SolveOptions, SolveReport, Tie};

/// One observed marker: camera, pose (recording), marker index, pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateObservation {
    /// The observing camera.
    pub camera: usize,
    /// The plate's pose (recording).
    pub pose: usize,
    /// The marker's index in the object points.
    pub marker: usize,
    /// Its observed centre, pixels.
    pub pixel: Vector2<f64>,
}

/// A plate pose: `X_world = R·X_plate + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// `R`: plate directions into the world.
    pub rotation: Rotation3<f64>,
    /// `t`: the plate's origin in the world.
    pub translation: Vec3,
}

impl Pose {
    fn identity() -> Self {
        Pose { rotation: Rotation3::identity(), translation: Vec3::zeros() }
    }

    fn apply(&self, x: &Vec3) -> Vec3 {
        self.rotation * x + self.translation
    }
}

/// Why a plate calibration could not be done; each names the camera or pose and the cause.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlateError {
    /// A camera saw the plate in fewer than three poses.
    #[error("camera {camera}: it sees the plate in {poses} pose(s) with 4 or more markers; at least 3 are needed")]
    TooFewPoses {
        /// The camera.
        camera: usize,
        /// Poses with four or more of its markers seen.
        poses: usize,
    },
    /// A camera's views do not determine its interior.
    #[error(
        "camera {camera}: its views of the plate do not determine the interior orientation (poses nearly parallel?)"
    )]
    Degenerate {
        /// The camera.
        camera: usize,
    },
    /// A camera shares no pose with the others.
    #[error("camera {camera}: it shares no pose with the other cameras, so it cannot be placed in the world frame")]
    Unlinked {
        /// The camera.
        camera: usize,
    },
    /// No camera saw the first pose, which defines the world frame.
    #[error("pose 0 (the world frame) is seen by no camera")]
    NoWorldPose,
    /// An observation names a missing camera, pose or marker, or is not finite.
    #[error("observation {index}: {problem}")]
    BadObservation {
        /// The observation's index in the input.
        index: usize,
        /// What is wrong with it.
        problem: String,
    },
    /// The engine failed.
    #[error("the least-squares refinement failed: {0}")]
    Solver(#[from] lsq::SolveError),
}

/// Options of [`calibrate_plate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlateOptions {
    /// The distortion model to fit.
    pub distortion: DistortionModel,
    /// Interior parameters held at their starting values, indexed like
    /// [`crate::camera::INTERIOR_NAMES`] (`fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6`); e.g. the
    /// principal point when the data cannot determine it.
    pub fixed_interior: [bool; INTERIOR_LEN],
    /// The engine's options.
    pub solve: SolveOptions,
    /// Estimate the position of each camera's refractive window along its normal (cameras
    /// with a window; OpenPTV's glass vector length). The cameras behind one glass (the same
    /// plane and thickness to start with: one tank wall) share its position.
    pub refine_window: bool,
    /// Estimate the refractive index of the object medium (the water's, which its
    /// temperature, salinity and the light's wavelength move by parts in a thousand), one
    /// for all the cameras with a window: every window's index moves by the same step.
    pub refine_object_index: bool,
}

impl Default for PlateOptions {
    fn default() -> Self {
        PlateOptions {
            distortion: DistortionModel::Radial2,
            fixed_interior: [false; INTERIOR_LEN],
            solve: SolveOptions::default(),
            refine_window: false,
            refine_object_index: false,
        }
    }
}

/// The result of a plate calibration.
#[derive(Clone, Debug)]
pub struct PlateCalibration {
    /// Calibrated cameras (`residual_rms_px` set to each one's RMS reprojection distance).
    pub cameras: Vec<Camera>,
    /// Plate pose per recording; pose 0 is the identity (the world frame).
    pub poses: Vec<Pose>,
    /// RMS reprojection distance per camera, px (as OpenCV reports it).
    pub rms_px: Vec<f64>,
    /// Standard deviation of each free camera parameter, by name (`fx`, …, `rx`, …, `tz`).
    pub std: Vec<Vec<(&'static str, f64)>>,
    /// Observations whose residual exceeds five times the estimated noise (or three times
    /// the robust loss's scale): camera, pose, marker and residual in px, worst first.
    pub outliers: Vec<(PlateObservation, f64)>,
    /// What the engine did.
    pub report: SolveReport,
}

/// Normalised DLT homography `image ~ H · (X, Y, 1)`; `None` if degenerate.
pub fn homography(object: &[Vector2<f64>], image: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if object.len() < 4 || object.len() != image.len() {
        return None;
    }
    let normaliser = |pts: &[Vector2<f64>]| {
        let n = pts.len() as f64;
        let mean = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
        let spread = pts.iter().map(|p| (p - mean).norm()).sum::<f64>() / n;
        let s = if spread > 0.0 { std::f64::consts::SQRT_2 / spread } else { 1.0 };
        Matrix3::new(s, 0.0, -s * mean.x, 0.0, s, -s * mean.y, 0.0, 0.0, 1.0)
    };
    let (to, ti) = (normaliser(object), normaliser(image));
    let mut a = DMatrix::zeros(2 * object.len(), 9);
    for (k, (o, i)) in object.iter().zip(image).enumerate() {
        let o = to * Vector3::new(o.x, o.y, 1.0);
        let i = ti * Vector3::new(i.x, i.y, 1.0);
        let (x, y, u, v) = (o.x / o.z, o.y / o.z, i.x / i.z, i.y / i.z);
        let r0 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let r1 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for j in 0..9 {
            a[(2 * k, j)] = r0[j];
            a[(2 * k + 1, j)] = r1[j];
        }
    }
    let h = null_vector(&a)?;
    let hn = Matrix3::from_row_slice(h.as_slice());
    let h = ti.try_inverse()? * hn * to;
    (h[(2, 2)].abs() > 1e-300).then(|| h / h[(2, 2)])
}

/// The right singular vector of the smallest singular value.
fn null_vector(a: &DMatrix<f64>) -> Option<DVector<f64>> {
    // Through AᵀA (small: 9×9 or 6×6) for speed; adequate with the normalisation above.
    let ata = a.tr_mul(a);
    // Inverse iteration through one Cholesky factorisation: the smallest eigenvalue (the
    // noise) is far below the next (the signal), so a few steps converge — a tenth of the
    // eigen decomposition, which remains for when they do not (close eigenvalues).
    let n = ata.nrows();
    let shift = 1e-13 * ata.trace().abs().max(f64::MIN_POSITIVE);
    if let Some(factor) = (&ata + DMatrix::identity(n, n) * shift).cholesky() {
        let mut x = DVector::from_element(n, 1.0 / (n as f64).sqrt());
        for _ in 0..8 {
            let mut next = factor.solve(&x);
            let norm = next.norm();
            if !(norm.is_finite() && norm > 0.0) {
                break;
            }
            next /= norm;
            let change = 1.0 - next.dot(&x).abs();
            x = next;
            if change < 1e-15 {
                return Some(x);
            }
        }
    }
    let eig = ata.symmetric_eigen();
    let (i, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(eig.eigenvectors.column(i).clone_owned())
}

/// Zhang's closed-form interior (zero skew) from three or more homographies.
fn zhang_interior(hs: &[Matrix3<f64>]) -> Option<(f64, f64, f64, f64)> {
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut a = DMatrix::zeros(2 * hs.len() + 1, 6);
    for (k, h) in hs.iter().enumerate() {
        // Scale each homography so the rows are comparable.
        let h = h / h.column(0).norm().max(1e-300);
        let v12 = v(&h, 0, 1);
        let (v11, v22) = (v(&h, 0, 0), v(&h, 1, 1));
        for j in 0..6 {
            a[(2 * k, j)] = v12[j];
            a[(2 * k + 1, j)] = v11[j] - v22[j];
        }
    }
    // Zero skew: B12 = 0 (weighted strongly).
    a[(2 * hs.len(), 1)] = 1e3;
    let b = null_vector(&a)?;
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let d = b11 * b22 - b12 * b12;
    if d.abs() < 1e-300 || b11.abs() < 1e-300 {
        return None;
    }
    let v0 = (b12 * b13 - b11 * b23) / d;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let alpha2 = lambda / b11;
    let beta2 = lambda * b11 / d;
    if !(alpha2 > 0.0 && beta2 > 0.0) {
        return None;
    }
    let (alpha, beta) = (alpha2.sqrt(), beta2.sqrt());
    let u0 = -b13 * alpha2 / lambda;
    Some((alpha, beta, u0, v0)).filter(|p| [p.0, p.1, p.2, p.3].iter().all(|x| x.is_finite()))
}

/// Focal lengths from homographies with the principal point assumed at `(cx, cy)` (Zhang's
/// constraints with the image of the absolute conic `diag(1/fx², 1/fy², 1)`): the robust
/// fallback when the full closed form is ill-conditioned.
fn focal_with_known_centre(hs: &[Matrix3<f64>], cx: f64, cy: f64) -> Option<(f64, f64)> {
    let shift = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    let (mut ata, mut atb) = (nalgebra::Matrix2::<f64>::zeros(), Vector2::<f64>::zeros());
    for h in hs {
        let h = shift * h;
        let h = h / h.column(0).norm().max(1e-300);
        let (a, b) = (h.column(0), h.column(1));
        for (row, rhs) in [
            (Vector2::new(a[0] * b[0], a[1] * b[1]), -a[2] * b[2]),
            (Vector2::new(a[0] * a[0] - b[0] * b[0], a[1] * a[1] - b[1] * b[1]), -(a[2] * a[2] - b[2] * b[2])),
        ] {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    let x = ata.try_inverse()? * atb;
    (x.x > 0.0 && x.y > 0.0).then(|| (1.0 / x.x.sqrt(), 1.0 / x.y.sqrt()))
}

/// Camera ← plate transform from a homography and the interior.
fn view_from_homography(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<Exterior> {
    let kinv = k.try_inverse()?;
    let (h1, h2, h3) = (kinv * h.column(0), kinv * h.column(1), kinv * h.column(2));
    let mut lambda = 1.0 / h1.norm();
    if (lambda * h3).z < 0.0 {
        lambda = -lambda; // the plate is in front of the camera
    }
    let (r1, r2) = (h1 * lambda, h2 * lambda);
    let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = r.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut rot = u * vt;
    if rot.determinant() < 0.0 {
        rot = -rot;
    }
    Some(Exterior { rotation: Rotation3::from_matrix_unchecked(rot), translation: h3 * lambda })
}

/// The calibration as a problem for the engine.
struct PlateProblem<'a> {
    plate: &'a [Vec3],
    observations: &'a [PlateObservation],
    cameras: Vec<Camera>,
    poses: Vec<Pose>,
    /// Free interior indices (into [`crate::camera::INTERIOR_NAMES`]).
    free_interior: Vec<usize>,
    /// The window distance of cameras with a window is a parameter (after the interior's).
    window_free: bool,
    /// The object medium's index is a parameter of cameras with a window (after the window
    /// distance), one for them all (tied).
    index_free: bool,
    saved: Option<(Vec<Camera>, Vec<Pose>)>,
}

impl PlateProblem<'_> {
    fn moves_window(&self, camera: &Camera) -> bool {
        self.window_free && camera.window.is_some()
    }

    fn moves_index(&self, camera: &Camera) -> bool {
        self.index_free && camera.window.is_some()
    }

    /// Camera `c`'s object index among its block's free parameters, if it has one.
    fn index_column(&self, c: usize) -> Option<usize> {
        let camera = &self.cameras[c];
        self.moves_index(camera).then(|| 6 + self.free_interior.len() + usize::from(self.moves_window(camera)))
    }

    fn residual(&self, o: &PlateObservation) -> Option<Vector2<f64>> {
        let x = self.poses[o.pose].apply(&self.plate[o.marker]);
        self.cameras[o.camera].project(&x).map(|p| o.pixel - p)
    }
}

impl Problem for PlateProblem<'_> {
    fn camera_dims(&self) -> Vec<usize> {
        self.cameras
            .iter()
            .map(|c| {
                6 + self.free_interior.len() + usize::from(self.moves_window(c)) + usize::from(self.moves_index(c))
            })
            .collect()
    }

    fn nuisance_dims(&self) -> Vec<usize> {
        vec![6; self.poses.len().saturating_sub(1)]
    }

    fn residual_count(&self) -> usize {
        self.observations.len()
    }

    fn linearize(&self, i: usize, block: &mut ResidualBlock) -> bool {
        let o = &self.observations[i];
        let pose = &self.poses[o.pose];
        let local = self.plate[o.marker];
        let x = pose.apply(&local);
        let Some(p) = self.cameras[o.camera].project_with_jacobians(&x) else {
            return false;
        };
        block.camera = o.camera;
        block.residual = o.pixel - p.pixel;
        let d_camera = &mut block.d_camera;
        d_camera.fill(0.0);
        d_camera.fixed_view_mut::<2, 6>(0, 0).copy_from(&p.d_exterior);
        for (j, &i) in self.free_interior.iter().enumerate() {
            d_camera.set_column(6 + j, &p.d_interior.column(i));
        }
        if self.moves_window(&self.cameras[o.camera]) {
            d_camera.set_column(6 + self.free_interior.len(), &p.d_window);
        }
        if let Some(k) = self.index_column(o.camera) {
            d_camera.set_column(k, &p.d_object_index);
        }
        let d_nuisance = &mut block.d_nuisance;
        d_nuisance.fill(0.0);
        block.nuisance = (o.pose > 0).then(|| {
            // X = Exp(δ)·R·X_p + t + δt ⇒ ∂X/∂δ = −[R X_p]×, ∂X/∂δt = I.
            let rx = pose.rotation * local;
            let skew = Matrix3::new(0.0, -rx.z, rx.y, rx.z, 0.0, -rx.x, -rx.y, rx.x, 0.0);
            d_nuisance.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-(p.d_point * skew)));
            d_nuisance.fixed_view_mut::<2, 3>(0, 3).copy_from(&p.d_point);
            o.pose - 1
        });
        true
    }

    fn nuisance_of(&self, i: usize) -> Option<usize> {
        // The first pose is the world frame (held), the others are nuisance blocks 0, 1, ….
        self.observations[i].pose.checked_sub(1)
    }

    fn squared_residual(&self, i: usize) -> Option<f64> {
        self.residual(&self.observations[i]).map(|r| r.norm_squared())
    }

    fn apply(&mut self, camera_steps: &[DVector<f64>], nuisance_steps: &[SVector<f64, MAX_NUISANCE>]) {
        self.saved = Some((self.cameras.clone(), self.poses.clone()));
        let (n_interior, window_free, index_free) = (self.free_interior.len(), self.window_free, self.index_free);
        for (cam, step) in self.cameras.iter_mut().zip(camera_steps) {
            let ext: [f64; 6] = std::array::from_fn(|i| step[i]);
            cam.exterior = cam.exterior.perturbed(&ext);
            let mut v = cam.interior.to_vector();
            for (j, &i) in self.free_interior.iter().enumerate() {
                v[i] += step[6 + j];
            }
            cam.interior = cam.interior.with_vector(&v);
            if let Some(w) = cam.window.as_mut().filter(|_| window_free) {
                w.distance += step[6 + n_interior];
            }
            if let Some(w) = cam.window.as_mut().filter(|_| index_free) {
                w.n_object += step[6 + n_interior + usize::from(window_free)];
            }
        }
        for (pose, step) in self.poses.iter_mut().skip(1).zip(nuisance_steps) {
            pose.rotation = Rotation3::new(Vector3::new(step[0], step[1], step[2])) * pose.rotation;
            pose.translation += Vector3::new(step[3], step[4], step[5]);
        }
    }

    fn revert(&mut self) {
        if let Some((c, p)) = self.saved.take() {
            self.cameras = c;
            self.poses = p;
        }
    }

    /// One object index for every camera with a window: each moves with the first one's. The
    /// cameras behind one glass move it together ([`crate::refraction::glass_leaders`]).
    fn camera_ties(&self) -> Vec<Tie> {
        let window_column = |c: usize| self.moves_window(&self.cameras[c]).then(|| 6 + self.free_interior.len());
        let mut ties = Tie::windows(&self.cameras, true, window_column);
        ties.extend(Tie::windows(&self.cameras, false, |c| self.index_column(c)));
        ties
    }
}

/// Calibrates cameras from views of a plate: `plate` are the marker positions in the plate
/// frame (z = 0 for the linear start), `observations` what each camera saw in each pose.
/// `sizes` are the image sizes `(width, height)` of the cameras.
pub fn calibrate_plate(
    plate: &[Vec3],
    observations: &[PlateObservation],
    sizes: &[(u32, u32)],
    options: &PlateOptions,
) -> Result<PlateCalibration, PlateError> {
    let n_cams = sizes.len();
    let n_poses = observations.iter().map(|o| o.pose + 1).max().unwrap_or(0);
    check_observations(observations, n_cams, plate.len(), None)?;
    // Per (camera, pose): homography from the plate to the image.
    // Observations grouped by (camera, pose), once.
    let mut by_view: Vec<Vec<Vec<&PlateObservation>>> = vec![vec![Vec::new(); n_poses]; n_cams];
    for o in observations {
        by_view[o.camera][o.pose].push(o);
    }
    let counts: Vec<Vec<usize>> = by_view.iter().map(|row| row.iter().map(Vec::len).collect()).collect();
    let mut views: Vec<Vec<Option<Matrix3<f64>>>> = vec![vec![None; n_poses]; n_cams];
    for (c, row) in views.iter_mut().enumerate() {
        for (p, slot) in row.iter_mut().enumerate() {
            let (obj, img): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) =
                by_view[c][p].iter().map(|o| (plate[o.marker].xy(), o.pixel)).unzip();
            if obj.len() >= 4 {
                *slot = homography(&obj, &img);
            }
        }
    }
    // A 3-D calibration body (control points off the plane z = 0): each view gives the
    // whole camera at once by the 11-parameter DLT, split into K·[R | t].
    let planar = plate.iter().all(|p| p.z == 0.0);
    if !planar {
        return calibrate_body(plate, observations, sizes, options, &by_view);
    }
    // Interior per camera (Zhang), then camera ← plate per view.
    let mut interiors = Vec::with_capacity(n_cams);
    for (c, row) in views.iter().enumerate() {
        let all: Vec<(usize, Matrix3<f64>)> =
            row.iter().enumerate().filter_map(|(p, h)| h.map(|h| (counts[c][p], h))).collect();
        if all.len() < 3 {
            return Err(PlateError::TooFewPoses { camera: c, poses: all.len() });
        }
        // The interior from the well-covered views (a homography from a few markers in a
        // corner of the image constrains it poorly); all views if fewer than three are.
        let most = all.iter().map(|v| v.0).max().unwrap_or(0);
        let good: Vec<Matrix3<f64>> = all.iter().filter(|v| 2 * v.0 >= most).map(|v| v.1).collect();
        let hs: Vec<Matrix3<f64>> = if good.len() >= 3 { good } else { all.iter().map(|v| v.1).collect() };
        let (w, h) = (f64::from(sizes[c].0), f64::from(sizes[c].1));
        let inside = |p: &(f64, f64, f64, f64)| {
            p.2 > 0.0 && p.2 < w && p.3 > 0.0 && p.3 < h && p.0 < 100.0 * w && p.1 < 100.0 * w
        };
        let (fx, fy, cx, cy) = if let Some(p) = zhang_interior(&hs).filter(inside) {
            p
        } else {
            let (cx, cy) = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
            let (fx, fy) = focal_with_known_centre(&hs, cx, cy).ok_or(PlateError::Degenerate { camera: c })?;
            (fx, fy, cx, cy)
        };
        let mut interior = Interior::pinhole(fx, fy, cx, cy);
        interior.model = options.distortion;
        interiors.push(interior);
    }
    let mut cam_from_plate: Vec<Vec<Option<Exterior>>> = vec![vec![None; n_poses]; n_cams];
    for c in 0..n_cams {
        for p in 0..n_poses {
            if let Some(h) = views[c][p] {
                cam_from_plate[c][p] = view_from_homography(&interiors[c].k_matrix(), &h);
            }
        }
    }
    // Link cameras and poses breadth-first from pose 0 (the world frame).
    let mut exteriors: Vec<Option<Exterior>> = vec![None; n_cams];
    let mut poses: Vec<Option<Pose>> = vec![None; n_poses];
    if n_poses == 0 || (0..n_cams).all(|c| cam_from_plate[c][0].is_none()) {
        return Err(PlateError::NoWorldPose);
    }
    poses[0] = Some(Pose::identity());
    // Greedy maximum spanning tree of the camera–pose graph: always link through the view
    // with the most markers among those that connect a placed node to an unplaced one.
    loop {
        let mut best: Option<(usize, usize, usize)> = None;
        for c in 0..n_cams {
            for p in 0..n_poses {
                if cam_from_plate[c][p].is_some()
                    && (exteriors[c].is_some() != poses[p].is_some())
                    && best.is_none_or(|b| counts[c][p] > b.2)
                {
                    best = Some((c, p, counts[c][p]));
                }
            }
        }
        let Some((c, p, _)) = best else { break };
        let Some(cp) = cam_from_plate[c][p] else { break };
        match (exteriors[c], poses[p]) {
            (None, Some(pose)) => {
                // camera ← world = camera ← plate_p ∘ (world ← plate_p)⁻¹
                let rotation = cp.rotation * pose.rotation.inverse();
                let translation = cp.translation - rotation * pose.translation;
                exteriors[c] = Some(Exterior { rotation, translation });
            }
            (Some(e), None) => {
                // world ← plate_p = (camera ← world)⁻¹ ∘ camera ← plate_p
                let rinv = e.rotation.inverse();
                poses[p] =
                    Some(Pose { rotation: rinv * cp.rotation, translation: rinv * (cp.translation - e.translation) });
            }
            _ => break,
        }
    }
    let cameras: Vec<Camera> = (0..n_cams)
        .map(|c| {
            let e = exteriors[c].ok_or(PlateError::Unlinked { camera: c })?;
            Ok(Camera::new(format!("cam{c}"), sizes[c].0, sizes[c].1, interiors[c], e))
        })
        .collect::<Result<_, PlateError>>()?;
    // Poses seen by no linked camera keep the identity; they have no observations anyway.
    let poses: Vec<Pose> = poses.into_iter().map(|p| p.unwrap_or_else(Pose::identity)).collect();
    refine(plate, observations, options, cameras, poses, true)
}

/// From a linear start: distortion by linear least squares, then the engine, then the report.
/// Every observation names an existing camera and marker and a finite pixel; with
/// `single_pose` (the reason), only pose 0.
fn check_observations(
    observations: &[PlateObservation],
    n_cams: usize,
    n_markers: usize,
    single_pose: Option<&str>,
) -> Result<(), PlateError> {
    for (index, o) in observations.iter().enumerate() {
        let problem = if o.camera >= n_cams {
            Some(format!("camera {} does not exist ({n_cams} cameras)", o.camera))
        } else if let Some(why) = single_pose.filter(|_| o.pose != 0) {
            Some(format!("pose {}: {why}", o.pose))
        } else if o.marker >= n_markers {
            Some(format!("marker {} does not exist ({n_markers} markers)", o.marker))
        } else if !(o.pixel.x.is_finite() && o.pixel.y.is_finite()) {
            Some("pixel is not finite".into())
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(PlateError::BadObservation { index, problem });
        }
    }
    Ok(())
}

/// Refines cameras that already see a 3-D calibration body (control points in the world
/// frame, one recording): exterior, interior and the distortion terms of `options`, from the
/// given cameras (their refractive windows kept, fixed in the world). For a start another
/// tool calibrated (an OpenPTV `.ori`), or a re-calibration; `calibrate_plate` finds a start
/// itself but only with straight rays.
pub fn refine_body(
    body: &[Vec3],
    observations: &[PlateObservation],
    cameras: &[Camera],
    options: &PlateOptions,
) -> Result<PlateCalibration, PlateError> {
    check_observations(observations, cameras.len(), body.len(), Some("a body in the world frame has one pose (0)"))?;
    let cameras = cameras
        .iter()
        .map(|c| {
            let mut c = c.clone();
            c.interior.model = options.distortion;
            c
        })
        .collect();
    refine(body, observations, options, cameras, vec![Pose::identity()], false)
}

/// A camera's exterior from four or more body points it sees (OpenPTV's four hand-clicked
/// `man_ori` points, say), its interior and window known: no starting value needed. The start
/// is a homography on the points' best-fit plane (they need only be roughly coplanar, as
/// four points of a calibration body seen from one side are), then Gauss–Newton on the
/// exterior through the window.
pub fn resect(camera: &Camera, body: &[Vec3], pixels: &[Vector2<f64>]) -> Result<Camera, PlateError> {
    if body.len() != pixels.len() || body.len() < 4 {
        return Err(PlateError::BadObservation {
            index: 0,
            problem: format!("{} body points and {} pixels: four or more pairs are needed", body.len(), pixels.len()),
        });
    }
    let n = body.len() as f64;
    let centroid = body.iter().sum::<Vec3>() / n;
    let scatter = body.iter().fold(Matrix3::zeros(), |m, x| m + (x - centroid) * (x - centroid).transpose());
    let eigen = scatter.symmetric_eigen();
    let mut order: Vec<usize> = (0..3).collect();
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let (u, v) = (eigen.eigenvectors.column(order[0]).into_owned(), eigen.eigenvectors.column(order[1]).into_owned());
    // World → plane frame, a proper rotation with rows u, v, u × v.
    let frame = Matrix3::from_rows(&[u.transpose(), v.transpose(), u.cross(&v).transpose()]);
    let plane: Vec<Vector2<f64>> = body.iter().map(|x| (frame * (x - centroid)).xy()).collect();
    let ideal: Vec<Vector2<f64>> = pixels
        .iter()
        .enumerate()
        .map(|(index, p)| {
            camera.undistort_pixel(p).map_err(|e| PlateError::BadObservation { index, problem: e.to_string() })
        })
        .collect::<Result<_, _>>()?;
    let degenerate = PlateError::Degenerate { camera: 0 };
    let h = homography(&plane, &ideal).ok_or(degenerate.clone())?;
    let view = view_from_homography(&camera.interior.k_matrix(), &h).ok_or(degenerate.clone())?;
    // A small object seen in near-affine perspective has two poses that fit a plane almost
    // alike (the plane tilted either way about the line of sight): both are refined.
    let normal = view.rotation * Vec3::z();
    let sight = view.translation.normalize();
    let mirrored = sight * (2.0 * sight.dot(&normal)) - normal;
    let flip = Rotation3::rotation_between(&normal, &mirrored).unwrap_or_else(Rotation3::identity);
    let observations: Vec<PlateObservation> = pixels
        .iter()
        .enumerate()
        .map(|(marker, &pixel)| PlateObservation { camera: 0, pose: 0, marker, pixel })
        .collect();
    let held = PlateOptions {
        distortion: camera.interior.model,
        fixed_interior: [true; INTERIOR_LEN],
        ..PlateOptions::default()
    };
    let mut best: Option<(f64, Camera)> = None;
    let mut last_error = degenerate;
    for turn in [Rotation3::identity(), flip] {
        let rotation = Rotation3::from_matrix_unchecked((turn * view.rotation).matrix() * frame);
        let translation = view.translation - rotation * centroid;
        let mut start = camera.clone();
        start.exterior = Exterior { rotation, translation };
        if let Some(w) = &camera.window
            && w.camera_height(&start.exterior.centre()) <= 0.0
        {
            last_error = PlateError::BadObservation {
                index: 0,
                problem: "the points put the camera behind its window (wrong points, or the window's normal?)".into(),
            };
            continue;
        }
        match refine_body(body, &observations, &[start], &held) {
            Ok(mut refined) if best.as_ref().is_none_or(|(rms, _)| refined.rms_px[0] < *rms) => {
                best = Some((refined.rms_px[0], refined.cameras.remove(0)));
            }
            Ok(_) => {}
            Err(e) => last_error = e,
        }
    }
    let (_, mut out) = best.ok_or(last_error)?;
    out.interior = camera.interior;
    out.residual_rms_px = camera.residual_rms_px;
    Ok(out)
}

/// The gates, px, within which a body point's projection takes its nearest detection in
/// [`calibrate_from_clicked`]: wide enough for a resection from four clicks with a nominal
/// interior, then tight once the camera is refined on what the wide gate found.
pub const BODY_GATES_PX: [f64; 2] = [15.0, 3.0];

/// One camera from one view of a 3-D calibration body, as OpenPTV calibrates: resected from
/// four or more clicked body points (`clicked`: body index and pixel; no starting exterior),
/// then each body point's nearest detection among `blobs` within [`BODY_GATES_PX`] of its
/// projection taken, and the camera refined on them ([`refine_body`] with `options`), once a
/// gate. Returns the camera's calibration and the observations it was refined on.
///
/// # Errors
/// Too few clicked points, a resection or refinement that fails, or fewer than six body
/// points found (a camera has six degrees of freedom).
pub fn calibrate_from_clicked(
    start: &Camera,
    body: &[Vec3],
    clicked: &[(usize, Vector2<f64>)],
    blobs: &[Vector2<f64>],
    options: &PlateOptions,
) -> Result<(PlateCalibration, Vec<PlateObservation>), PlateError> {
    if let Some(&(k, _)) = clicked.iter().find(|(k, _)| *k >= body.len()) {
        return Err(PlateError::BadObservation {
            index: k,
            problem: format!("clicked point {k} is not one of the body's {} points", body.len()),
        });
    }
    let points: Vec<Vec3> = clicked.iter().map(|&(k, _)| body[k]).collect();
    let pixels: Vec<Vector2<f64>> = clicked.iter().map(|&(_, p)| p).collect();
    // The body's points found near their projections through `camera`, and the camera
    // refined on them.
    let refined_at = |camera: &Camera, gate: f64| {
        let matched: Vec<PlateObservation> = body
            .iter()
            .enumerate()
            .filter_map(|(marker, x)| {
                let q = camera.project(x)?;
                let p = *blobs.iter().min_by(|a, b| (*a - q).norm_squared().total_cmp(&(*b - q).norm_squared()))?;
                ((p - q).norm() < gate).then_some(PlateObservation { camera: 0, pose: 0, marker, pixel: p })
            })
            .collect();
        if matched.len() < 6 {
            return Err(PlateError::BadObservation {
                index: matched.len(),
                problem: format!(
                    "{} of the body's {} points found within {gate} px of their projection: six or more are needed \
                     (are the clicked points right?)",
                    matched.len(),
                    body.len()
                ),
            });
        }
        Ok((refine_body(body, &matched, std::slice::from_ref(camera), options)?, matched))
    };
    let mut found = refined_at(&resect(start, &points, &pixels)?, BODY_GATES_PX[0])?;
    for &gate in &BODY_GATES_PX[1..] {
        found = refined_at(&found.0.cameras[0], gate)?;
    }
    Ok(found)
}

/// Cameras that are to have OpenCV's fisheye model and do not yet: the equidistant model,
/// and at the linear start its `k1, k2` by linear least squares as Zhang's radial start
/// (`θ_d − θ = k1 θ³ + k2 θ⁵`, `θ` the angle of the start's pinhole ray, `θ_d` the observed
/// pixel's radius through `K⁻¹`).
fn fisheye_start(
    cameras: &mut [Camera],
    plate: &[Vec3],
    observations: &[PlateObservation],
    poses: &[Pose],
    linear_radial_start: bool,
) {
    for (c, cam) in cameras.iter_mut().enumerate() {
        if cam.interior.distortion.fisheye {
            continue;
        }
        let (mut ata, mut atb) = (nalgebra::Matrix2::<f64>::zeros(), Vector2::<f64>::zeros());
        for o in observations.iter().filter(|o| o.camera == c && linear_radial_start) {
            let x = poses[o.pose].apply(&plate[o.marker]);
            let Some(n) = cam.normalised(&x) else { continue };
            let theta = n.norm().atan();
            let observed = cam.interior.distorted_normalised(&o.pixel).norm();
            let row = Vector2::new(theta.powi(3), theta.powi(5));
            ata += row * row.transpose();
            atb += row * (observed - theta);
        }
        let k = ata.try_inverse().map(|inv| inv * atb).filter(|k| k.iter().all(|v| v.is_finite() && v.abs() < 10.0));
        cam.interior.distortion = Distortion::fisheye(&k.map_or([0.0; 2], |k| [k.x, k.y]));
        cam.interior.model = DistortionModel::Fisheye;
    }
}

fn refine(
    plate: &[Vec3],
    observations: &[PlateObservation],
    options: &PlateOptions,
    cameras: Vec<Camera>,
    poses: Vec<Pose>,
    linear_radial_start: bool,
) -> Result<PlateCalibration, PlateError> {
    let n_cams = cameras.len();
    let mut cameras = cameras;
    if options.distortion == DistortionModel::Fisheye {
        fisheye_start(&mut cameras, plate, observations, &poses, linear_radial_start);
    }
    // Radial distortion by linear least squares at the linear start (Zhang 1998, §3.3):
    // (u − u0)·(k1 r² + k2 r⁴) = ǔ − u, likewise for v, with (u, v) the ideal projection.
    let polynomial_start = linear_radial_start && options.distortion != DistortionModel::Fisheye;
    for (c, cam) in cameras.iter_mut().enumerate().filter(|_| polynomial_start) {
        let (mut ata, mut atb) = (nalgebra::Matrix2::<f64>::zeros(), Vector2::<f64>::zeros());
        for o in observations.iter().filter(|o| o.camera == c) {
            let x = poses[o.pose].apply(&plate[o.marker]);
            let (Some(n), Some(ideal)) = (cam.normalised(&x), cam.project(&x)) else { continue };
            let r2 = n.norm_squared();
            let i = &cam.interior;
            for (d, obs, id) in [(ideal.x - i.cx, o.pixel.x, ideal.x), (ideal.y - i.cy, o.pixel.y, ideal.y)] {
                let row = Vector2::new(d * r2, d * r2 * r2);
                ata += row * row.transpose();
                atb += row * (obs - id);
            }
        }
        if let Some(k) = ata.try_inverse().map(|inv| inv * atb)
            && k.iter().all(|v| v.is_finite() && v.abs() < 10.0)
        {
            cam.interior.distortion.k1 = k.x;
            cam.interior.distortion.k2 = k.y;
        }
    }
    let mut free_interior = vec![0, 1, 2, 3];
    free_interior.extend_from_slice(options.distortion.coefficient_indices());
    free_interior.retain(|&i| !options.fixed_interior[i]);
    let mut problem = PlateProblem {
        plate,
        observations,
        cameras,
        poses,
        free_interior,
        window_free: options.refine_window,
        index_free: options.refine_object_index,
        saved: None,
    };
    let report = lsq::solve(&mut problem, &options.solve, |_| {})?;

    // Per-camera RMS and parameter standard deviations.
    let variance = report.variance();
    let mut rms_px = vec![0.0; n_cams];
    let mut counts = vec![0usize; n_cams];
    for o in observations {
        if let Some(r) = problem.residual(o) {
            rms_px[o.camera] += r.norm_squared();
            counts[o.camera] += 1;
        }
    }
    let names_ext = crate::camera::EXTERIOR_NAMES;
    let std = report
        .camera_covariance
        .iter()
        .map(|cov| {
            let mut out: Vec<(&'static str, f64)> = problem
                .free_interior
                .iter()
                .enumerate()
                .map(|(j, &i)| (crate::camera::INTERIOR_NAMES[i], (cov[(6 + j, 6 + j)] * variance).sqrt()))
                .collect();
            out.extend((0..6).map(|i| (names_ext[i], (cov[(i, i)] * variance).sqrt())));
            let w = 6 + problem.free_interior.len();
            if problem.window_free && cov.nrows() > w {
                out.push(("window", (cov[(w, w)] * variance).sqrt()));
            }
            let i = w + usize::from(problem.window_free);
            if problem.index_free && cov.nrows() > i {
                out.push(("n_object", (cov[(i, i)] * variance).sqrt()));
            }
            out
        })
        .collect();
    let sigma = variance.sqrt();
    let limit = match options.solve.loss {
        lsq::Loss::Squared => 5.0 * sigma,
        lsq::Loss::Huber(k) | lsq::Loss::Cauchy(k) => (3.0 * k).max(5.0 * sigma),
    };
    let mut outliers: Vec<(PlateObservation, f64)> = observations
        .iter()
        .filter_map(|o| problem.residual(o).map(|r| (*o, r.norm())))
        .filter(|(_, r)| *r > limit)
        .collect();
    outliers.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut cameras = problem.cameras;
    for (c, cam) in cameras.iter_mut().enumerate() {
        rms_px[c] = (rms_px[c] / counts[c].max(1) as f64).sqrt();
        cam.residual_rms_px = Some(rms_px[c] / std::f64::consts::SQRT_2);
    }
    Ok(PlateCalibration { cameras, poses: problem.poses, rms_px, std, outliers, report })
}

/// The 11-parameter DLT `x ~ P·(X, 1)` from six or more non-coplanar points.
pub(crate) fn dlt(object: &[Vec3], image: &[Vector2<f64>]) -> Option<SMatrix<f64, 3, 4>> {
    if object.len() < 6 {
        return None;
    }
    let n = object.len() as f64;
    let mean = object.iter().fold(Vec3::zeros(), |a, p| a + p) / n;
    let spread = (object.iter().map(|p| (p - mean).norm()).sum::<f64>() / n).max(1e-300);
    let imean = image.iter().fold(Vector2::zeros(), |a, p| a + p) / n;
    let ispread = (image.iter().map(|p| (p - imean).norm()).sum::<f64>() / n).max(1e-300);
    let (so, si) = (3f64.sqrt() / spread, std::f64::consts::SQRT_2 / ispread);
    let mut a = DMatrix::zeros(2 * object.len(), 12);
    for (k, (o, i)) in object.iter().zip(image).enumerate() {
        let x = (o - mean) * so;
        let u = (i - imean) * si;
        let xh = [x.x, x.y, x.z, 1.0];
        for j in 0..4 {
            a[(2 * k, j)] = xh[j];
            a[(2 * k, 8 + j)] = -u.x * xh[j];
            a[(2 * k + 1, 4 + j)] = xh[j];
            a[(2 * k + 1, 8 + j)] = -u.y * xh[j];
        }
    }
    let v = null_vector(&a)?;
    let pn = SMatrix::<f64, 3, 4>::from_row_slice(v.as_slice());
    // Undo the normalisations: P = Ti⁻¹ · Pn · To.
    let ti_inv = Matrix3::new(1.0 / si, 0.0, imean.x, 0.0, 1.0 / si, imean.y, 0.0, 0.0, 1.0);
    let mut to = SMatrix::<f64, 4, 4>::identity() * so;
    to[(3, 3)] = 1.0;
    for j in 0..3 {
        to[(j, 3)] = -so * mean[j];
    }
    Some(ti_inv * pn * to)
}

/// Splits `P = λ·K·[R | t]` by an RQ decomposition, dropping `K`'s skew: a calibration's
/// start, whose cameras have none.
fn split_projection(p: &SMatrix<f64, 3, 4>) -> Option<(Interior, Exterior)> {
    split_projection_skewed(p).map(|(interior, exterior)| (Interior { skew: 0.0, ..interior }, exterior))
}

/// Splits `P = λ·K·[R | t]` by an RQ decomposition, `K` whole (its skew kept).
pub(crate) fn split_projection_skewed(p: &SMatrix<f64, 3, 4>) -> Option<(Interior, Exterior)> {
    let mut p = *p;
    let m = p.fixed_view::<3, 3>(0, 0).clone_owned();
    if m.determinant() < 0.0 {
        p = -p;
    }
    let m = p.fixed_view::<3, 3>(0, 0).clone_owned();
    // RQ via QR of the row-reversed transpose.
    let flip = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (flip * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let mut k = flip * r.transpose() * flip;
    let mut rot = flip * q.transpose();
    // Make K's diagonal positive.
    for i in 0..3 {
        if k[(i, i)] < 0.0 {
            for row in 0..3 {
                k[(row, i)] = -k[(row, i)];
            }
            for col in 0..3 {
                rot[(i, col)] = -rot[(i, col)];
            }
        }
    }
    let scale = k[(2, 2)];
    if scale.abs() < 1e-300 {
        return None;
    }
    let k = k / scale;
    let t = k.try_inverse()? * p.column(3) / scale;
    if rot.determinant() < 0.0 {
        return None;
    }
    let interior = Interior { skew: k[(0, 1)], ..Interior::pinhole(k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]) };
    if !(rot.iter().all(|v| v.is_finite()) && t.iter().all(|v| v.is_finite()) && k.iter().all(|v| v.is_finite())) {
        return None;
    }
    // Bounded iterations: nalgebra's `from_matrix` loops until it converges, which a
    // matrix of huge or odd numbers (a damaged DLT file) never does.
    let rotation = Rotation3::from_matrix_eps(&rot, 1e-15, 100, Rotation3::from_matrix_unchecked(rot));
    Some((interior, Exterior { rotation, translation: t }))
}

/// Calibration from a 3-D calibration body: every (camera, pose) view with six or more
/// points gives that camera by DLT; the world frame is the body in its first pose.
fn calibrate_body(
    plate: &[Vec3],
    observations: &[PlateObservation],
    sizes: &[(u32, u32)],
    options: &PlateOptions,
    by_view: &[Vec<Vec<&PlateObservation>>],
) -> Result<PlateCalibration, PlateError> {
    let n_cams = sizes.len();
    let n_poses = by_view.first().map_or(0, Vec::len);
    let mut cameras = Vec::with_capacity(n_cams);
    let mut poses = vec![Pose::identity(); n_poses];
    let mut placed = vec![false; n_poses];
    placed[0] = true;
    for c in 0..n_cams {
        // The camera from its best view of the body in the world pose (pose 0).
        let view = &by_view[c][0];
        let (obj, img): (Vec<Vec3>, Vec<Vector2<f64>>) = view.iter().map(|o| (plate[o.marker], o.pixel)).unzip();
        let (mut interior, exterior) =
            dlt(&obj, &img).and_then(|p| split_projection(&p)).ok_or(PlateError::Degenerate { camera: c })?;
        interior.model = options.distortion;
        cameras.push(Camera::new(format!("cam{c}"), sizes[c].0, sizes[c].1, interior, exterior));
    }
    // Further poses, placed through the first camera that sees them.
    for p in 1..n_poses {
        for c in 0..n_cams {
            let (obj, img): (Vec<Vec3>, Vec<Vector2<f64>>) =
                by_view[c][p].iter().map(|o| (plate[o.marker], o.pixel)).unzip();
            if let Some((_, cp)) = dlt(&obj, &img).and_then(|m| split_projection(&m)) {
                let e = cameras[c].exterior;
                let rinv = e.rotation.inverse();
                poses[p] = Pose { rotation: rinv * cp.rotation, translation: rinv * (cp.translation - e.translation) };
                placed[p] = true;
                break;
            }
        }
    }
    if let Some(p) = placed.iter().position(|x| !x) {
        return Err(PlateError::BadObservation {
            index: 0,
            problem: format!("pose {p} is seen by no camera with 6 or more points"),
        });
    }
    refine(plate, observations, options, cameras, poses, true)
}

/// Finds a rectangular marker plate (`rows × cols`, row-major, marker 0 at grid (0, 0) being
/// the orientation feature: a larger marker) among one view's unlabeled centres.
///
/// `centres` are pixel positions, `areas` their image areas (the firmware sends both).
/// Returns for each plate marker the index of its centre, or `None` where it was not found;
/// `None` overall when no plate is found. Extra blobs (reflections) and a few missing markers
/// are tolerated; at least 3/4 of the markers must be found. Method: the largest blob is marker 0; every pair of its near neighbours is
/// tried as the first column and row steps; the grid is grown outwards, refitting a
/// homography as it goes; the hypothesis that explains the most centres wins.
pub fn identify_plate(centres: &[Vector2<f64>], areas: &[f64], rows: usize, cols: usize) -> Option<Vec<Option<usize>>> {
    if centres.len() < 4 || centres.len() != areas.len() || rows < 2 || cols < 2 {
        return None;
    }
    let origin = (0..centres.len()).max_by(|&a, &b| areas[a].total_cmp(&areas[b]))?;
    let mut sorted_areas = areas.to_vec();
    sorted_areas.sort_by(f64::total_cmp);
    let median = sorted_areas[sorted_areas.len() / 2];
    if areas[origin] < 2.0 * median {
        return None; // no orientation marker in view
    }
    let o = centres[origin];
    let mut near: Vec<usize> = (0..centres.len()).filter(|&i| i != origin).collect();
    near.sort_by(|&a, &b| (centres[a] - o).norm_squared().total_cmp(&(centres[b] - o).norm_squared()));
    near.truncate(8);
    let mut best: Option<(usize, f64, Vec<Option<usize>>)> = None;
    for &a in &near {
        for &b in &near {
            if a == b {
                continue;
            }
            let (da, db) = (centres[a] - o, centres[b] - o);
            let cos = da.dot(&db) / (da.norm() * db.norm());
            if cos.abs() > 0.95 {
                continue;
            }
            // a and b are grid (0, ka) and (kb, 0): ka, kb = 2 when a neighbour of the
            // orientation marker is missing.
            for (ka, kb) in [(1, 1), (2, 1), (1, 2), (2, 2)] {
                if let Some((count, residual, assignment)) = grow_grid(centres, origin, (a, ka), (b, kb), rows, cols)
                    && best.as_ref().is_none_or(|(n, r, _)| count > *n || (count == *n && residual < *r))
                {
                    best = Some((count, residual, assignment));
                }
            }
        }
    }
    // Most of the plate must be explained: a partial grid is more likely a wrong hypothesis
    // than a plate with many markers missing.
    let (count, _, assignment) = best?;
    (count * 4 >= rows * cols * 3).then_some(assignment)
}

/// Grows a grid hypothesis (`a.0` at grid (0, a.1), `b.0` at grid (b.1, 0)); returns
/// (assigned, residual, map).
fn grow_grid(
    centres: &[Vector2<f64>],
    origin: usize,
    a: (usize, usize),
    b: (usize, usize),
    rows: usize,
    cols: usize,
) -> Option<(usize, f64, Vec<Option<usize>>)> {
    if a.1 >= cols || b.1 >= rows {
        return None;
    }
    let o = centres[origin];
    let (step_c, step_r) = ((centres[a.0] - o) / a.1 as f64, (centres[b.0] - o) / b.1 as f64);
    let spacing = step_c.norm().min(step_r.norm());
    let mut assignment: Vec<Option<usize>> = vec![None; rows * cols];
    assignment[0] = Some(origin);
    assignment[a.1] = Some(a.0);
    assignment[b.1 * cols] = Some(b.0);
    // Grid nodes in the plate frame (unit spacing): column = x, row = y.
    let node = |i: usize| Vector2::new((i % cols) as f64, (i / cols) as f64);
    let mut residual = 0.0;
    for reach in [1usize, 2, 3, 5, 8, rows.max(cols)] {
        let (obj, img): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) =
            assignment.iter().enumerate().filter_map(|(i, k)| k.map(|k| (node(i), centres[k]))).unzip();
        let predict: Box<dyn Fn(Vector2<f64>) -> Vector2<f64>> = if obj.len() >= 4 {
            let h = homography(&obj, &img)?;
            Box::new(move |n: Vector2<f64>| {
                let p = h * Vector3::new(n.x, n.y, 1.0);
                Vector2::new(p.x / p.z, p.y / p.z)
            })
        } else {
            Box::new(move |n: Vector2<f64>| o + step_c * n.x + step_r * n.y)
        };
        let mut used = vec![false; centres.len()];
        let mut next: Vec<Option<usize>> = vec![None; rows * cols];
        residual = 0.0;
        for i in 0..rows * cols {
            let n = node(i);
            if (n.x as usize).max(n.y as usize) > reach {
                continue;
            }
            let q = predict(n);
            // Local spacing at this node, for the tolerance.
            let local = (predict(n + Vector2::new(1.0, 0.0)) - q)
                .norm()
                .min((predict(n + Vector2::new(0.0, 1.0)) - q).norm())
                .max(1e-9);
            let tol = 0.3 * local.min(3.0 * spacing);
            let found = (0..centres.len())
                .filter(|&k| !used[k])
                .map(|k| (k, (centres[k] - q).norm()))
                .filter(|(_, d)| *d < tol)
                .min_by(|x, y| x.1.total_cmp(&y.1));
            if let Some((k, d)) = found {
                used[k] = true;
                next[i] = Some(k);
                residual += d * d;
            }
        }
        if next[0] != Some(origin) {
            return None;
        }
        assignment = next;
    }
    let count = assignment.iter().flatten().count();
    Some((count, residual / count.max(1) as f64, assignment))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The problem's Jacobians agree with the change of the residuals under `apply`.
    #[test]
    fn linearisation_matches_apply() {
        let plate: Vec<Vec3> =
            (0..20).map(|i| Vec3::new(f64::from(i % 5) * 0.05, f64::from(i / 5) * 0.05, 0.0)).collect();
        let mut interior = Interior::pinhole(800.0, 700.0, 320.0, 240.0);
        interior.distortion.k1 = -0.2;
        interior.distortion.p1 = 0.001;
        interior.model = DistortionModel::BrownConrady;
        let e =
            Exterior::look_at(Vec3::new(0.3, -0.4, -1.0), Vec3::new(0.1, 0.1, 0.0), Vec3::new(0.0, -1.0, 0.0)).unwrap();
        let cam = Camera::new("c", 640, 480, interior, e);
        let poses = vec![
            Pose::identity(),
            Pose { rotation: Rotation3::new(Vector3::new(0.2, -0.1, 0.3)), translation: Vec3::new(0.05, 0.02, 0.1) },
        ];
        let observations: Vec<PlateObservation> = (0..2)
            .flat_map(|p| (0..20).map(move |m| (p, m)))
            .map(|(p, m)| PlateObservation { camera: 0, pose: p, marker: m, pixel: Vector2::new(300.0, 200.0) })
            .collect();
        let mut problem = PlateProblem {
            plate: &plate,
            observations: &observations,
            cameras: vec![cam],
            poses,
            free_interior: vec![0, 1, 2, 3, 4, 5, 6, 7, 8],
            window_free: false,
            index_free: false,
            saved: None,
        };
        let blocks: Vec<ResidualBlock> = (0..observations.len())
            .map(|i| {
                let mut b = ResidualBlock::zeros();
                assert!(problem.linearize(i, &mut b));
                b
            })
            .collect();
        let h = 1e-6;
        let dc = DVector::from_fn(15, |i, _| {
            h * (1.0 + i as f64 * 0.37).sin() * if (6..10).contains(&i) { 100.0 } else { 1.0 }
        });
        let dn = vec![SVector::<f64, MAX_NUISANCE>::from_fn(|i, _| h * (0.5 + i as f64).cos())];
        let before: Vec<Vector2<f64>> = observations.iter().map(|o| problem.residual(o).unwrap()).collect();
        problem.apply(std::slice::from_ref(&dc), &dn);
        for ((o, b), blk) in observations.iter().zip(&before).zip(&blocks) {
            let after = problem.residual(o).unwrap();
            let mut predicted = blk.d_camera.columns(0, 15) * &dc;
            if blk.nuisance.is_some() {
                predicted += blk.d_nuisance * dn[0];
            }
            let actual = b - after;
            assert!(
                (actual - Vector2::new(predicted[0], predicted[1])).amax() < 1e-3 * actual.amax().max(1e-9) + 1e-9,
                "{actual} vs {predicted}"
            );
        }
    }
}
