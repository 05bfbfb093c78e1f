//! Stick (wand) calibration, the paper's new method for large volumes (eq. 8), and
//! single-marker calibration (its ref. \[10\]).
//!
//! A stick carries markers at known distances along it; marker `n` is at
//! `X₁ + D₁ₙ·d` with `d` the stick's unit direction (eq. 8 writes `d` with the angles φ, ξ;
//! the solver updates `d` in its tangent plane instead, which has no singularity at ξ = 0
//! or π). Per recorded frame the stick's `X₁` and `d` are nuisance parameters. One
//! *reference camera* keeps its exterior orientation and so defines the coordinate system;
//! the exteriors of all other cameras are estimated, and in full mode the interiors too.
//!
//! No manual initial estimate: the relative orientation of camera pairs from the stick
//! markers (essential matrix with outlier rejection), the scale from the known distances,
//! cameras chained from the reference through the pairs that share most markers, sticks
//! from triangulated markers; then the engine ([`crate::lsq`]).
//!
//! Single-marker calibration is the same problem with one marker and no known distance: the
//! scale is then fixed by holding the distance between the reference camera and its first
//! linked camera, and set afterwards from a known length if the user has one.

use nalgebra::{DVector, Matrix3, SVector, Vector2};

use crate::camera::{Camera, EXTERIOR_NAMES, INTERIOR_LEN, INTERIOR_NAMES, Vec3};
use crate::geometry::{triangulate, triangulate_in_front};
use crate::lsq::{self, Loss, MAX_NUISANCE, Problem, ResidualBlock, SolveOptions, SolveReport};

mod selection;
mod start;

pub use selection::SOLVE_CAMERA_PAIRS;
use selection::{fit_left_frames, select_frames};
use start::{START_BEAM, start_from_relative_orientations};

/// One observed stick marker: frame, camera, marker index along the stick, pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StickObservation {
    /// The frame (0-based).
    pub frame: usize,
    /// The observing camera.
    pub camera: usize,
    /// The marker's index along the stick (0 = the first position).
    pub marker: usize,
    /// Its observed centre, pixels.
    pub pixel: Vector2<f64>,
}

/// A stick in one frame: marker `n` is at `origin + D₁ₙ·direction` (eq. 8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StickPose {
    /// Marker 1's position.
    pub origin: Vec3,
    /// Unit vector from marker 1 towards the others.
    pub direction: Vec3,
}

impl StickPose {
    /// The position of a marker `distance` along the stick from marker 1.
    pub fn marker(&self, distance: f64) -> Vec3 {
        self.origin + self.direction * distance
    }

    /// The paper's angles `(φ, ξ)` of eq. 8: `d = (cos φ sin ξ, sin φ sin ξ, cos ξ)`.
    pub fn angles(&self) -> (f64, f64) {
        let d = self.direction;
        (d.y.atan2(d.x).rem_euclid(std::f64::consts::TAU), d.z.clamp(-1.0, 1.0).acos())
    }
}

/// A fixed orthonormal basis of the plane perpendicular to a unit vector.
fn tangent_basis(d: &Vec3) -> [Vec3; 2] {
    let axis = if d.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    let b1 = d.cross(&axis).normalize();
    [b1, d.cross(&b1)]
}

/// Options of [`calibrate_wand`] and [`calibrate_single_marker`].
#[derive(Clone, Debug, PartialEq)]
// Independent switches, as OpenCV's calibration flags are.
#[allow(clippy::struct_excessive_bools)]
pub struct WandOptions {
    /// The camera whose exterior orientation is kept and defines the coordinate system.
    pub reference_camera: usize,
    /// Full mode: refine every camera's interior and distortion with the exteriors. Off is
    /// the paper's mode (interiors known from a plate calibration).
    pub refine_interior: bool,
    /// In full mode, interior parameters held at their given values (indexed like
    /// [`INTERIOR_NAMES`]). Parameters the camera's distortion model does not use are
    /// always held.
    pub fixed_interior: [bool; INTERIOR_LEN],
    /// In full mode, `fy` moves with `fx` (their given ratio held): one focal length per
    /// camera, as easyWand refines it and OpenCV's `CALIB_FIX_ASPECT_RATIO` does. A few
    /// cameras do not determine two focal lengths each.
    pub fixed_aspect: bool,
    /// In full mode, cameras of one model share their free interior parameters: a group
    /// label per camera (cameras with the same label share). Each group starts from the
    /// mean of its members' given values.
    pub interior_groups: Option<Vec<usize>>,
    /// Inlier distance of the initial relative orientations, pixels; `None` (the default):
    /// read from the data, from a first consensus at 8 px down to three times the spread
    /// of its residuals (not below 0.5 px), so hand-digitized pixels of noise and the sim's
    /// tenths of a pixel both find their consensus.
    pub inlier_threshold_px: Option<f64>,
    /// Start from the given cameras' exteriors instead of the automatic estimate (to
    /// refine an existing calibration, or to compare solvers from one start).
    pub start_from_given: bool,
    /// Estimate the position of each camera's refractive window along its normal, with the
    /// cameras behind one glass sharing it (see [`crate::plate::PlateOptions::refine_window`]).
    pub refine_window: bool,
    /// Estimate the object medium's refractive index behind the cameras' windows, one for
    /// them all (see [`crate::plate::PlateOptions::refine_object_index`]).
    pub refine_object_index: bool,
    /// The engine's options; by default a Huber loss of 1 px, so that a wrongly identified
    /// marker cannot pull the cameras.
    pub solve: SolveOptions,
}

impl Default for WandOptions {
    fn default() -> Self {
        WandOptions {
            reference_camera: 0,
            refine_interior: false,
            fixed_interior: [false; INTERIOR_LEN],
            fixed_aspect: false,
            interior_groups: None,
            inlier_threshold_px: None,
            start_from_given: false,
            refine_window: false,
            refine_object_index: false,
            solve: SolveOptions { loss: Loss::Huber(1.0), ..SolveOptions::default() },
        }
    }
}

/// Why a stick calibration could not be done; each names the camera or input and the cause.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WandError {
    /// The wand's positions are unusable.
    #[error("the wand: {0}")]
    BadWand(String),
    /// The reference camera does not exist.
    #[error("reference camera {reference} does not exist ({cameras} cameras)")]
    BadReference {
        /// The camera asked for.
        reference: usize,
        /// Cameras given.
        cameras: usize,
    },
    /// The interior groups do not match the cameras.
    #[error("interior groups: {0}")]
    BadGroups(String),
    /// An observation names a missing camera or marker, or is not finite.
    #[error("observation {index}: {problem}")]
    BadObservation {
        /// The observation's index in the input.
        index: usize,
        /// What is wrong with it.
        problem: String,
    },
    /// A camera shares too few observations with the placed ones.
    #[error(
        "camera {camera}: it shares no more than {shared} marker observations with the cameras already placed; \
         at least {needed} are needed to place it (is it seeing the wand at all?)"
    )]
    Unlinked {
        /// The camera.
        camera: usize,
        /// Observations it shares with the placed cameras.
        shared: usize,
        /// Observations needed.
        needed: usize,
    },
    /// No two-view consensus was found for a link.
    #[error(
        "camera {camera}: no relative orientation to camera {other} fits the {shared} shared marker observations \
         (tried inlier thresholds {tried}); check the interiors (focal lengths in pixels) and the marker labels, \
         or set the threshold (inlier_threshold_px) above the digitizing noise"
    )]
    RelativeOrientation {
        /// The camera.
        camera: usize,
        /// The link's placed camera.
        other: usize,
        /// Observations it shares with the placed cameras.
        shared: usize,
        /// The thresholds tried, each with its inlier count.
        tried: String,
    },
    /// A link's scale is undetermined.
    #[error(
        "camera {camera}: the scale of its link to camera {other} is undetermined (no frame shows two markers in both)"
    )]
    NoScale {
        /// The camera.
        camera: usize,
        /// The link's placed camera.
        other: usize,
    },
    /// Too few frames could be triangulated.
    #[error("only {frames} frame(s) could be triangulated; more are needed to calibrate")]
    TooFewFrames {
        /// Frames triangulated.
        frames: usize,
    },
    /// A known length's frame was not in the solution.
    #[error("the known length refers to frame {frame}, which was not usable")]
    UnusableLengthFrame {
        /// The frame.
        frame: usize,
    },
    /// The engine failed.
    #[error("the least-squares refinement failed: {0}")]
    Solver(#[from] lsq::SolveError),
    /// A retry asked for a start that does not exist.
    #[error("no other two-view solution to start from")]
    NoAlternative,
}

/// A known distance between the single marker's positions in two frames, to set the scale
/// of a single-marker calibration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KnownLength {
    /// The two frames.
    pub frames: (usize, usize),
    /// The marker's distance between them, world units.
    pub length: f64,
}

/// The result of a stick or single-marker calibration.
#[derive(Clone, Debug)]
pub struct WandCalibration {
    /// Calibrated cameras (`residual_rms_px` set to each one's per-axis RMS residual).
    pub cameras: Vec<Camera>,
    /// RMS reprojection distance per camera, px (as OpenCV reports it).
    pub rms_px: Vec<f64>,
    /// Standard deviation of each free camera parameter, by name (`fx`, …, `rx`, …, `tz`).
    pub std: Vec<Vec<(&'static str, f64)>>,
    /// Standard deviation of each projection centre along the world axes (zero for the
    /// reference camera, which is held).
    pub centre_std: Vec<Vec3>,
    /// The stick in every input frame; `None` for frames that were not used.
    pub sticks: Vec<Option<StickPose>>,
    /// Frames in the solution, and frames dropped (fewer than two cameras, or the markers
    /// could not be triangulated with the initial cameras).
    pub frames_used: usize,
    /// See `frames_used`.
    pub frames_dropped: usize,
    /// Frames the cameras were solved from: all used frames, or for a large problem an even
    /// selection that gives every camera as many as it allows ([`SOLVE_CAMERA_PAIRS`]); the
    /// others were each fitted to the solved cameras and screened at their outlier distances.
    pub frames_solved: usize,
    /// Observations dropped before the solve because they could not be undistorted.
    pub observations_dropped: usize,
    /// Frames with an observation the robust loss turned down (residual beyond 5 σ).
    pub frames_downweighted: usize,
    /// Observations set aside as outliers (mis-clicked or misidentified points), by their
    /// index in the input: each lies farther from the solution than 4.75 σ of its camera's
    /// residuals ([`WandCalibration::outlier_threshold_px`]).
    pub outliers: Vec<usize>,
    /// (frame, camera) pairs whose marker labels were found reversed (the wand's ends
    /// swapped) and used reversed.
    pub swapped: Vec<(usize, usize)>,
    /// Per camera, the distance beyond which an observation is an outlier, px.
    pub outlier_threshold_px: Vec<f64>,
    /// Mean and standard deviation of the distance between the first and last marker,
    /// triangulated frame by frame with the calibrated cameras (free of the stick model):
    /// the wand score of Argus/easyWand is `100·std/mean`. `None` for one marker.
    pub wand_length: Option<(f64, f64)>,
    /// The marker positions along the stick (the given ones, and the estimates of those
    /// given as NaN).
    pub positions: Vec<f64>,
    /// Whether the scale is known (always for a stick; for one marker only with a
    /// [`KnownLength`]; otherwise the reference-to-first-camera distance is 1).
    pub scale_known: bool,
    /// What the engine did in the last solve.
    pub report: SolveReport,
    /// Frames a large problem's solve left out (fitted by solving once more with every frame).
    frames_left_out: usize,
    /// Whether the screening between the solves set points aside or swapped ends (what
    /// makes a solution depend on its path; the frames fitted to a solution after its
    /// selection's solve are screened by the solution alone).
    set_aside_by_screening: bool,
}

/// Whether [`solve_sticks`] goes on from a large problem's selection of frames to every frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum EveryFrame {
    Never,
    Always,
    /// When the selection's screening set nothing aside (the solution is then final).
    IfNothingSetAside,
}

/// How a camera's exterior orientation enters the solve.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Freedom {
    /// The reference camera: held.
    Held,
    /// All six parameters free.
    Free,
    /// Free but its projection centre stays at `radius` from `about` (fixes the scale of
    /// a problem that has none): three rotation and two position parameters.
    OnSphere { about: Vec3, radius: f64 },
}

impl Freedom {
    fn dims(self) -> usize {
        match self {
            Freedom::Held => 0,
            Freedom::Free => 6,
            Freedom::OnSphere { .. } => 5,
        }
    }
}

/// One observation as the solver holds it: the frame index is that of the used frames.
#[derive(Clone, Copy, Debug)]
struct Obs {
    stick: usize,
    camera: usize,
    marker: usize,
    distance: f64,
    pixel: Vector2<f64>,
}

impl Obs {
    /// An input observation as the solver holds it; `None` when its frame's stick is not
    /// in the solve.
    fn of(
        o: &StickObservation,
        stick_of_frame: &[Option<usize>],
        slot_of_stick: &[Option<usize>],
        distances: &[f64],
    ) -> Option<Obs> {
        Some(Obs {
            stick: slot_of_stick[stick_of_frame[o.frame]?]?,
            camera: o.camera,
            marker: o.marker,
            distance: distances[o.marker],
            pixel: o.pixel,
        })
    }
}

// Independent switches of the solve, as the options' are.
#[allow(clippy::struct_excessive_bools)]
struct StickProblem {
    observations: Vec<Obs>,
    cameras: Vec<Camera>,
    sticks: Vec<StickPose>,
    freedom: Vec<Freedom>,
    free_interior: Vec<Vec<usize>>,
    /// Per camera, the camera whose free interior it shares (itself if none).
    interior_leader: Vec<usize>,
    fixed_aspect: bool,
    /// One marker: nuisance is the point only.
    point_only: bool,
    /// The window position of cameras with a window is a parameter (after the free
    /// interior), one for the cameras behind one glass (tied).
    window_free: bool,
    /// The object medium's index is a parameter of cameras with a window (after the window
    /// position), one for them all (tied).
    index_free: bool,
    saved: Option<(Vec<Camera>, Vec<StickPose>)>,
}

impl StickProblem {
    /// Camera `c`'s window position among its block's free parameters, if it has one.
    fn window_column(&self, c: usize) -> Option<usize> {
        (self.window_free && self.cameras[c].window.is_some())
            .then(|| self.freedom[c].dims() + self.free_interior[c].len())
    }

    /// Camera `c`'s object index among its block's free parameters, if it has one.
    fn index_column(&self, c: usize) -> Option<usize> {
        (self.index_free && self.cameras[c].window.is_some()).then(|| {
            self.freedom[c].dims() + self.free_interior[c].len() + usize::from(self.window_column(c).is_some())
        })
    }

    fn residual(&self, o: &Obs) -> Option<Vector2<f64>> {
        self.cameras[o.camera].project(&self.sticks[o.stick].marker(o.distance)).map(|p| o.pixel - p)
    }

    /// The directions in which an [`Freedom::OnSphere`] camera's centre may move.
    fn sphere_basis(camera: &Camera, about: &Vec3) -> [Vec3; 2] {
        tangent_basis(&(camera.exterior.centre() - about).normalize())
    }
}

impl Problem for StickProblem {
    fn camera_dims(&self) -> Vec<usize> {
        (0..self.cameras.len())
            .map(|c| {
                self.freedom[c].dims()
                    + self.free_interior[c].len()
                    + usize::from(self.window_column(c).is_some())
                    + usize::from(self.index_column(c).is_some())
            })
            .collect()
    }

    fn nuisance_dims(&self) -> Vec<usize> {
        vec![if self.point_only { 3 } else { 5 }; self.sticks.len()]
    }

    fn camera_ties(&self) -> Vec<lsq::Tie> {
        let column =
            |c: usize, i: usize| self.free_interior[c].iter().position(|&k| k == i).map(|j| self.freedom[c].dims() + j);
        let mut ties = Vec::new();
        for c in 0..self.cameras.len() {
            let leader = self.interior_leader[c];
            for &i in &self.free_interior[c] {
                let own = column(c, i);
                // A member's parameter moves with its group leader's; a leader's (or a lone
                // camera's) fy with its fx.
                let target = if leader != c {
                    column(leader, i).map(|k| (leader, k, 1.0))
                } else if self.fixed_aspect && i == 1 {
                    let interior = &self.cameras[c].interior;
                    column(c, 0).map(|k| (c, k, interior.fy / interior.fx))
                } else {
                    None
                };
                if let (Some(index), Some((to_camera, to_index, factor))) = (own, target) {
                    ties.push(lsq::Tie { camera: c, index, to_camera, to_index, factor });
                }
            }
        }
        // One position for each glass, one object index for every window.
        ties.extend(lsq::Tie::windows(&self.cameras, true, |c| self.window_column(c)));
        ties.extend(lsq::Tie::windows(&self.cameras, false, |c| self.index_column(c)));
        ties
    }

    fn residual_count(&self) -> usize {
        self.observations.len()
    }

    fn linearize(&self, i: usize, block: &mut ResidualBlock) -> bool {
        let o = &self.observations[i];
        let stick = &self.sticks[o.stick];
        let camera = &self.cameras[o.camera];
        let Some(p) = camera.project_with_jacobians(&stick.marker(o.distance)) else {
            return false;
        };
        block.camera = o.camera;
        block.nuisance = Some(o.stick);
        block.residual = o.pixel - p.pixel;
        let d_camera = &mut block.d_camera;
        d_camera.fill(0.0);
        let freedom = self.freedom[o.camera];
        match freedom {
            Freedom::Held => {}
            Freedom::Free => d_camera.fixed_view_mut::<2, 6>(0, 0).copy_from(&p.d_exterior),
            Freedom::OnSphere { about, .. } => {
                d_camera.fixed_view_mut::<2, 3>(0, 0).copy_from(&p.d_exterior.fixed_view::<2, 3>(0, 0));
                // Centre C ← C + a·b₁ + b·b₂ is δt = −R·(a·b₁ + b·b₂) in the chart.
                let r = camera.exterior.rotation.matrix();
                for (k, b) in Self::sphere_basis(camera, &about).iter().enumerate() {
                    let col = p.d_exterior.fixed_view::<2, 3>(0, 3) * (-(r * b));
                    d_camera.set_column(3 + k, &col);
                }
            }
        }
        let offset = freedom.dims();
        for (j, &i) in self.free_interior[o.camera].iter().enumerate() {
            d_camera.set_column(offset + j, &p.d_interior.column(i));
        }
        if let Some(k) = self.window_column(o.camera) {
            d_camera.set_column(k, &p.d_window);
        }
        if let Some(k) = self.index_column(o.camera) {
            d_camera.set_column(k, &p.d_object_index);
        }
        let d_nuisance = &mut block.d_nuisance;
        d_nuisance.fill(0.0);
        d_nuisance.fixed_view_mut::<2, 3>(0, 0).copy_from(&p.d_point);
        if !self.point_only {
            // ∂X/∂(direction in its tangent plane) = D₁ₙ·bₖ.
            for (k, b) in tangent_basis(&stick.direction).iter().enumerate() {
                d_nuisance.set_column(3 + k, &(p.d_point * (b * o.distance)));
            }
        }
        true
    }

    fn nuisance_of(&self, i: usize) -> Option<usize> {
        Some(self.observations[i].stick)
    }

    fn squared_residual(&self, i: usize) -> Option<f64> {
        self.residual(&self.observations[i]).map(|r| r.norm_squared())
    }

    fn apply(&mut self, camera_steps: &[DVector<f64>], nuisance_steps: &[SVector<f64, MAX_NUISANCE>]) {
        self.saved = Some((self.cameras.clone(), self.sticks.clone()));
        for (c, step) in camera_steps.iter().enumerate() {
            let camera = &mut self.cameras[c];
            let freedom = self.freedom[c];
            match freedom {
                Freedom::Held => {}
                Freedom::Free => {
                    camera.exterior = camera.exterior.perturbed(&std::array::from_fn(|i| step[i]));
                }
                Freedom::OnSphere { about, radius } => {
                    let [b1, b2] = Self::sphere_basis(camera, &about);
                    let dt = -(camera.exterior.rotation * (b1 * step[3] + b2 * step[4]));
                    let moved = camera.exterior.perturbed(&[step[0], step[1], step[2], dt.x, dt.y, dt.z]);
                    // Back onto the sphere exactly (the step is tangent only to first order).
                    let centre = about + (moved.centre() - about).normalize() * radius;
                    camera.exterior = crate::camera::Exterior::from_centre(centre, moved.rotation);
                }
            }
            let offset = freedom.dims();
            let mut v = camera.interior.to_vector();
            for (j, &i) in self.free_interior[c].iter().enumerate() {
                v[i] += step[offset + j];
            }
            camera.interior = camera.interior.with_vector(&v);
            let (window_column, index_column) = (self.window_column(c), self.index_column(c));
            let camera = &mut self.cameras[c];
            if let (Some(w), Some(k)) = (camera.window.as_mut(), window_column) {
                w.distance += step[k];
            }
            if let (Some(w), Some(k)) = (camera.window.as_mut(), index_column) {
                w.n_object += step[k];
            }
        }
        for (stick, step) in self.sticks.iter_mut().zip(nuisance_steps) {
            stick.origin += Vec3::new(step[0], step[1], step[2]);
            if !self.point_only {
                let [b1, b2] = tangent_basis(&stick.direction);
                stick.direction = (stick.direction + b1 * step[3] + b2 * step[4]).normalize();
            }
        }
    }

    fn revert(&mut self) {
        if let Some((c, s)) = self.saved.take() {
            self.cameras = c;
            self.sticks = s;
        }
    }
}

/// Per camera, the first camera of its interior group (itself without groups).
fn interior_leaders(groups: Option<&[usize]>, n_cams: usize) -> Result<Vec<usize>, WandError> {
    let Some(groups) = groups else { return Ok((0..n_cams).collect()) };
    if groups.len() != n_cams {
        return Err(WandError::BadGroups(format!("{} labels given for {n_cams} cameras", groups.len())));
    }
    Ok(groups.iter().map(|g| groups.iter().position(|h| h == g).unwrap_or(0)).collect())
}

/// The cameras with each interior group's members at the group's mean interior (a
/// coefficient of a member's distortion model that its leader's model lacks stays its own,
/// and is not tied).
fn share_interiors(cameras: &[Camera], leader: &[usize]) -> Vec<Camera> {
    let mut out = cameras.to_vec();
    for l in 0..cameras.len() {
        let members: Vec<usize> = (0..cameras.len()).filter(|&c| leader[c] == l).collect();
        if members.len() < 2 {
            continue;
        }
        let uses = |c: usize, k: usize| k < 4 || cameras[c].interior.model.coefficient_indices().contains(&k);
        let mean = |k: usize| {
            let values: Vec<f64> =
                members.iter().filter(|&&c| uses(c, k)).map(|&c| cameras[c].interior.to_vector()[k]).collect();
            values.iter().sum::<f64>() / values.len().max(1) as f64
        };
        for &c in &members {
            let mut v = cameras[c].interior.to_vector();
            for (k, value) in v.iter_mut().enumerate() {
                if uses(c, k) && uses(l, k) {
                    *value = mean(k);
                }
            }
            out[c].interior = cameras[c].interior.with_vector(&v);
        }
    }
    out
}

/// Fewest marker observations two cameras must share to be linked.
const MIN_SHARED: usize = 16;

/// Calibrates cameras from a stick with markers at `positions` (metres along the stick;
/// at least two distinct) seen in many frames: the paper's stick method (eq. 8). A NaN
/// position is unknown and estimated with the cameras (eq. 8's extra parameters); the first
/// marker's and one other must be known.
///
/// `cameras` give the interiors (known, or the start of full mode) and the reference
/// camera's exterior; the other cameras' exteriors are found without any starting value.
pub fn calibrate_wand(
    cameras: &[Camera],
    observations: &[StickObservation],
    positions: &[f64],
    options: &WandOptions,
) -> Result<WandCalibration, WandError> {
    if positions.len() < 2 {
        return Err(WandError::BadWand(format!(
            "{} marker position(s) given; a stick needs two or more (use calibrate_single_marker for one)",
            positions.len()
        )));
    }
    calibrate_sticks(cameras, observations, positions, options, None)
}

/// Calibrates the cameras' exterior orientations from one marker moved through the volume
/// at unknown positions (the paper's ref. \[10\]); interiors are known (or refined in full
/// mode). Without `known_length` the scale is arbitrary (the distance from the reference
/// camera to its first linked camera is 1) and the result says so.
pub fn calibrate_single_marker(
    cameras: &[Camera],
    observations: &[StickObservation],
    known_length: Option<KnownLength>,
    options: &WandOptions,
) -> Result<WandCalibration, WandError> {
    if let Some(k) = known_length
        && !(k.length.is_finite() && k.length > 0.0)
    {
        return Err(WandError::BadWand(format!("the known length {} is not a positive distance", k.length)));
    }
    calibrate_sticks(cameras, observations, &[0.0], options, known_length)
}

/// A start whose solution sets aside more than this share of the observations, or whose
/// wand length varies by more than [`SUSPICIOUS_WAND_SCORE`] %, is tried again from the
/// next-best complete starts (hand-digitized data set aside 7-10 %; a wrong start 15-20 %).
const SUSPICIOUS_OUTLIER_SHARE: f64 = 0.12;
const SUSPICIOUS_WAND_SCORE: f64 = 3.0;
/// Problems of up to this many observations (hand-digitized wands: 50-200 frames of a few
/// cameras) always compare the best [`START_BEAM`] starts: few, noisy views leave the most
/// room for a wrong two-view solution (a tenth of hand-digitized three-camera wands end in
/// another minimum from the first start alone), and their solves are cheap.
const SMALL_PROBLEM: usize = 5_000;

/// The calibration from the automatic start, each solution polished ([`polish`]); for
/// small problems, or when the solution looks wrong, also from the next-best complete starts,
/// keeping the solution with the lowest cost truncated at a common outlier distance over
/// all the observations.
fn calibrate_sticks(
    cameras: &[Camera],
    observations: &[StickObservation],
    positions: &[f64],
    options: &WandOptions,
    known_length: Option<KnownLength>,
) -> Result<WandCalibration, WandError> {
    // A large problem's solution is solved once more from its cameras with every frame
    // (the frames left out fitted to it first).
    let finish = |r: Result<WandCalibration, WandError>| match r {
        Ok(c) if c.frames_left_out > 0 => {
            let again = WandOptions { start_from_given: true, ..options.clone() };
            solve_sticks(&c.cameras, observations, positions, &again, known_length, 0, EveryFrame::Always)
        }
        r => r,
    };
    // A large problem whose selection's screening sets nothing aside is final once every
    // frame is solved (polish has nothing to do), so its first solve goes on to every frame.
    let first = solve_sticks(cameras, observations, positions, options, known_length, 0, EveryFrame::IfNothingSetAside);
    let first = polish(observations, positions, options, known_length, first);
    let suspicious = match &first {
        Err(WandError::Solver(_) | WandError::TooFewFrames { .. }) => true,
        Err(_) => false,
        Ok(c) => {
            c.outliers.len() as f64 > SUSPICIOUS_OUTLIER_SHARE * observations.len() as f64
                || c.wand_length.is_some_and(|(m, s)| 100.0 * s / m > SUSPICIOUS_WAND_SCORE)
        }
    };
    if options.start_from_given || !(suspicious || observations.len() <= SMALL_PROBLEM) || cameras.len() < 2 {
        return finish(first);
    }
    // The starts are compared on their selections' frames alone.
    let first = match first {
        Ok(c) if c.frames_solved < c.frames_used => {
            let again = WandOptions { start_from_given: true, ..options.clone() };
            solve_sticks(&c.cameras, observations, positions, &again, known_length, 0, EveryFrame::Never)
        }
        r => r,
    };
    let mut tried = vec![first];
    for choice in 1..START_BEAM {
        match solve_sticks(cameras, observations, positions, options, known_length, choice, EveryFrame::Never) {
            Err(WandError::NoAlternative) => break,
            r => tried.push(polish(observations, positions, options, known_length, r)),
        }
    }
    // A common distance: the finest of the solutions' own outlier distances.
    let common = tried
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .flat_map(|c| c.outlier_threshold_px.iter().copied())
        .filter(|t| t.is_finite() && *t > 0.0)
        .fold(f64::INFINITY, f64::min);
    let score = |c: &WandCalibration| truncated_cost(c, observations, common);
    let mut best: Option<(f64, Result<WandCalibration, WandError>)> = None;
    for r in tried {
        let s = r.as_ref().map_or(f64::INFINITY, score);
        if best.as_ref().is_none_or(|b| s < b.0 || (b.1.is_err() && r.is_ok())) {
            best = Some((s, r));
        }
    }
    finish(best.map_or_else(|| Err(WandError::NoAlternative), |(_, r)| r))
}

/// Most restarts of [`polish`].
const MAX_POLISH: usize = 4;

/// The solution solved again from its own cameras, the screening begun afresh, while that
/// lowers the cost truncated at the solution's outlier distance over all observations. The
/// screening sets points aside one at a time along the way, so two starts that reach the
/// same cameras can end with different points set aside; solved again from the cameras
/// alone, they end at the same solution.
fn polish(
    observations: &[StickObservation],
    positions: &[f64],
    options: &WandOptions,
    known_length: Option<KnownLength>,
    solution: Result<WandCalibration, WandError>,
) -> Result<WandCalibration, WandError> {
    let Ok(mut best) = solution else { return solution };
    if !best.set_aside_by_screening {
        // Nothing was set aside: there is no path to depend on.
        return Ok(best);
    }
    let again = WandOptions { start_from_given: true, ..options.clone() };
    for _ in 0..MAX_POLISH {
        let Ok(next) = solve_sticks(&best.cameras, observations, positions, &again, known_length, 0, EveryFrame::Never)
        else {
            break;
        };
        let common =
            best.outlier_threshold_px.iter().chain(&next.outlier_threshold_px).copied().fold(f64::INFINITY, f64::min);
        let (was, now) = (truncated_cost(&best, observations, common), truncated_cost(&next, observations, common));
        if now >= was * (1.0 - 1e-9) {
            break;
        }
        best = next;
    }
    Ok(best)
}

/// Σ min(r², T²) over every observation (T² where its frame is not in the solution).
fn truncated_cost(c: &WandCalibration, observations: &[StickObservation], t: f64) -> f64 {
    let t2 = if t.is_finite() { t * t } else { 1e12 };
    let n = c.positions.len();
    observations
        .iter()
        .map(|o| {
            let Some(Some(stick)) = c.sticks.get(o.frame) else { return t2 };
            let marker = if c.swapped.contains(&(o.frame, o.camera)) { n - 1 - o.marker } else { o.marker };
            let Some(&d) = c.positions.get(marker) else { return t2 };
            c.cameras
                .get(o.camera)
                .and_then(|cam| cam.project(&stick.marker(d - c.positions[0])))
                .map_or(t2, |p| (p - o.pixel).norm_squared().min(t2))
        })
        .sum()
}

fn solve_sticks(
    cameras: &[Camera],
    observations: &[StickObservation],
    positions: &[f64],
    options: &WandOptions,
    known_length: Option<KnownLength>,
    choice: usize,
    every_frame: EveryFrame,
) -> Result<WandCalibration, WandError> {
    let n_cams = cameras.len();
    let reference = options.reference_camera;
    if reference >= n_cams {
        return Err(WandError::BadReference { reference, cameras: n_cams });
    }
    let interior_leader = interior_leaders(options.interior_groups.as_deref(), n_cams)?;
    let shared_start;
    let cameras = if options.refine_interior && interior_leader.iter().enumerate().any(|(c, l)| *l != c) {
        shared_start = share_interiors(cameras, &interior_leader);
        &shared_start[..]
    } else {
        cameras
    };
    if let Some(i) = positions.iter().position(|p| p.is_infinite()) {
        return Err(WandError::BadWand(format!("marker {i}: position {} is not finite", positions[i])));
    }
    // NaN marks a distance to estimate; marker 1 and at least one other must be known.
    let unknown: Vec<bool> = positions.iter().map(|p| p.is_nan()).collect();
    if positions.len() >= 2 && (unknown[0] || unknown.iter().filter(|u| !**u).count() < 2) {
        return Err(WandError::BadWand(
            "the first marker's position and at least one other must be known (NaN marks unknown ones)".into(),
        ));
    }
    // Distances from marker 1 (the paper's D₁ₙ); NaN where unknown.
    let mut distances: Vec<f64> = positions.iter().map(|p| p - positions[0]).collect();
    for i in 0..distances.len() {
        for j in 0..i {
            if (distances[i] - distances[j]).abs() < 1e-9 {
                return Err(WandError::BadWand(format!("markers {j} and {i} are at the same position")));
            }
        }
    }
    let point_only = positions.len() == 1;
    let n_frames = observations.iter().map(|o| o.frame + 1).max().unwrap_or(0);
    for (index, o) in observations.iter().enumerate() {
        let problem = if o.camera >= n_cams {
            Some(format!("camera {} does not exist ({n_cams} cameras)", o.camera))
        } else if o.marker >= positions.len() {
            Some(format!("marker {} does not exist ({} on the wand)", o.marker, positions.len()))
        } else if !(o.pixel.x.is_finite() && o.pixel.y.is_finite()) {
            Some("the pixel is not finite".to_string())
        } else {
            None
        };
        if let Some(problem) = problem {
            return Err(WandError::BadObservation { index, problem });
        }
    }
    let key = |frame: usize, marker: usize| frame * positions.len() + marker;
    let n_keys = n_frames * positions.len();

    // Normalised coordinates of every observation, by (frame, marker) and camera.
    let mut normalised: Vec<Vec<Option<Vector2<f64>>>> = vec![vec![None; n_cams]; n_keys];
    let mut observations_dropped = 0;
    let mut kept = Vec::with_capacity(observations.len());
    for (index, o) in observations.iter().enumerate() {
        match cameras[o.camera].undistort_normalised(&o.pixel) {
            Ok(n) => {
                normalised[key(o.frame, o.marker)][o.camera] = Some(n);
                kept.push((index, *o));
            }
            Err(_) => observations_dropped += 1,
        }
    }

    // Cameras chained from the reference, each time by the link sharing most markers.
    let mut placed = cameras.to_vec();
    let mut is_placed = vec![false; n_cams];
    is_placed[reference] = true;
    let mut freedom = vec![Freedom::Free; n_cams];
    freedom[reference] = Freedom::Held;
    // Markers each pair of cameras shares, from one bit set of markers per camera (reading
    // every marker per candidate link cost 40 cameras ~16,000 passes over the recording).
    let words = n_keys.div_ceil(64);
    let mut seen_by = vec![0u64; n_cams * words];
    for (k, views) in normalised.iter().enumerate() {
        for (c, v) in views.iter().enumerate() {
            if v.is_some() {
                seen_by[c * words + k / 64] |= 1 << (k % 64);
            }
        }
    }
    let shared = |a: usize, b: usize| -> usize {
        let (a, b) = (&seen_by[a * words..][..words], &seen_by[b * words..][..words]);
        a.iter().zip(b).map(|(x, y)| (x & y).count_ones() as usize).sum()
    };
    let mut links = Vec::with_capacity(n_cams.saturating_sub(1));
    for _ in 1..n_cams {
        let mut best: Option<(usize, usize, usize)> = None; // (count, parent, child)
        for p in (0..n_cams).filter(|&p| is_placed[p]) {
            for c in (0..n_cams).filter(|&c| !is_placed[c]) {
                let s = shared(p, c);
                if best.is_none_or(|b| s > b.0) {
                    best = Some((s, p, c));
                }
            }
        }
        let Some((count, parent, child)) = best else { break };
        if count < MIN_SHARED {
            return Err(WandError::Unlinked { camera: child, shared: count, needed: MIN_SHARED });
        }
        links.push((parent, child));
        is_placed[child] = true;
    }
    if !options.start_from_given {
        placed = start_from_relative_orientations(
            &placed,
            &kept,
            reference,
            &links,
            &normalised,
            &distances,
            options.inlier_threshold_px,
            choice,
        )?;
    } else if choice > 0 {
        return Err(WandError::NoAlternative);
    }
    if point_only && let Some(&(_, child)) = links.first() {
        let about = placed[reference].exterior.centre();
        let radius = (placed[child].exterior.centre() - about).norm();
        freedom[child] = Freedom::OnSphere { about, radius };
    }

    // Sticks from the markers triangulated with the initial cameras.
    let (mut stick_of_frame, mut sticks, triangulated) =
        initial_sticks(&placed, &vec![true; n_cams], &normalised, &distances);
    // Unknown distances start from the triangulated markers along the fitted sticks.
    for m in (0..distances.len()).filter(|&m| unknown[m]) {
        let mut along: Vec<f64> = (0..n_frames)
            .filter_map(|f| {
                let s = sticks[stick_of_frame[f]?];
                triangulated[key(f, m)].map(|x| (x - s.origin).dot(&s.direction))
            })
            .collect();
        distances[m] = median(&mut along).ok_or_else(|| {
            WandError::BadWand(format!("marker {m}: its unknown position cannot be estimated (never triangulated)"))
        })?;
    }
    if sticks.len() < 3 {
        return Err(WandError::TooFewFrames { frames: sticks.len() });
    }
    let mut seen = vec![false; n_frames];
    for (_, o) in &kept {
        seen[o.frame] = true;
    }
    let frames_seen = seen.iter().filter(|s| **s).count();
    let free_interior: Vec<Vec<usize>> = cameras
        .iter()
        .map(|c| {
            if !options.refine_interior {
                return Vec::new();
            }
            let mut free = vec![0, 1, 2, 3];
            free.extend_from_slice(c.interior.model.coefficient_indices());
            free.retain(|&i| !options.fixed_interior[i]);
            free
        })
        .collect();
    // A large problem's cameras are solved from a selection of its frames; the rest are
    // fitted to the solution afterwards.
    let must_solve: Vec<usize> = known_length.map(|k| vec![k.frames.0, k.frames.1]).unwrap_or_default();
    let solved_frames = select_frames(&kept, &stick_of_frame, n_cams, &must_solve);
    let in_solve = |frame: usize| stick_of_frame[frame].is_some() && solved_frames.as_ref().is_none_or(|s| s[frame]);
    let mut screen = Screening::new(kept.iter().filter(|(_, o)| in_solve(o.frame)).copied().collect(), positions.len());
    screen.active = screen
        .candidates
        .iter()
        .map(|(_, o)| {
            stick_of_frame[o.frame]
                .is_some_and(|s| placed[o.camera].project(&sticks[s].marker(distances[o.marker])).is_some())
        })
        .collect();
    let mut rounds = 0;
    let mut solve = options.solve;
    let (mut problem, mut report, slot_of_stick) = loop {
        rounds += 1;
        // Sticks the active observations still determine well.
        let active = screen.candidates.iter().zip(&screen.active).filter(|(_, a)| **a).map(|((_, o), _)| o);
        let (slot_of_stick, in_use) = determined_sticks(active, &stick_of_frame, &sticks, positions.len());
        if in_use.len() < 3 {
            return Err(WandError::TooFewFrames { frames: in_use.len() });
        }
        let solver_obs: Vec<Obs> = screen
            .candidates
            .iter()
            .zip(&screen.active)
            .filter(|(_, a)| **a)
            .filter_map(|((_, o), _)| Obs::of(o, &stick_of_frame, &slot_of_stick, &distances))
            .collect();
        let mut problem = StickProblem {
            observations: solver_obs,
            cameras: placed.clone(),
            sticks: in_use,
            freedom: freedom.clone(),
            // The interiors only once the first screening has set the gross errors aside: free
            // focal lengths let a solve through wrong points run off towards the far, flat
            // (affine) limit of a camera, where zoom and distance trade.
            free_interior: if rounds == 1 { vec![Vec::new(); n_cams] } else { free_interior.clone() },
            interior_leader: interior_leader.clone(),
            fixed_aspect: options.fixed_aspect,
            point_only,
            // As the interiors, once the gross errors are set aside.
            window_free: options.refine_window && rounds > 1,
            index_free: options.refine_object_index && rounds > 1,
            saved: None,
        };
        let report = match lsq::solve(&mut problem, &solve, |_| {}) {
            Ok(report) => report,
            // Free focal lengths can still run off from a rough first solution (towards the
            // affine limit): that round is solved again with the interiors held.
            Err(lsq::SolveError::Singular) if rounds > 1 && problem.free_interior.iter().any(|f| !f.is_empty()) => {
                problem.cameras.clone_from(&placed);
                problem.sticks = (0..sticks.len()).filter_map(|s| slot_of_stick[s].map(|_| sticks[s])).collect();
                problem.free_interior = vec![Vec::new(); n_cams];
                lsq::solve(&mut problem, &solve, |_| {})?
            }
            Err(e) => return Err(e.into()),
        };
        placed.clone_from(&problem.cameras);
        for (s, slot) in slot_of_stick.iter().enumerate() {
            if let Some(slot) = slot {
                sticks[s] = problem.sticks[*slot];
            }
        }
        let changed = screen.review(&placed, &sticks, &stick_of_frame, &distances, &slot_of_stick);
        // A robust loss's scale no finer than the data's noise: far below it, it turns into
        // least absolute deviations, which fit a few points per frame exactly and spread the
        // rest (good points then look like outliers).
        solve.loss = match options.solve.loss {
            Loss::Huber(k) => Loss::Huber(k.max(1.5 * screen.sigma)),
            Loss::Cauchy(k) => Loss::Cauchy(k.max(1.5 * screen.sigma)),
            Loss::Squared => Loss::Squared,
        };
        if (!changed && rounds > 1) || rounds == MAX_SCREENING_ROUNDS {
            break (problem, report, slot_of_stick);
        }
    };
    // The frames' sticks before the remap: the starts of the frames left out of the solve.
    let initial_stick: Vec<Option<StickPose>> = stick_of_frame.iter().map(|s| s.map(|s| sticks[s])).collect();
    // From here on a frame's stick is its slot in the solved problem.
    for s in &mut stick_of_frame {
        *s = s.and_then(|s| slot_of_stick[s]);
    }
    // Unknown distances: alternately the exact 1-D least-squares update of each (Gauss–
    // Newton on all its observations) and the engine, until they no longer move: a
    // stationary point of the joint problem (a large problem's on its selection of frames;
    // every frame is then solved with the estimates held).
    if unknown.iter().any(|u| *u) {
        for _ in 0..20 {
            let mut largest = 0.0f64;
            for m in (0..distances.len()).filter(|&m| unknown[m]) {
                for _ in 0..3 {
                    let (mut num, mut den) = (0.0, 0.0);
                    for o in problem.observations.iter().filter(|o| o.marker == m) {
                        let s = &problem.sticks[o.stick];
                        let Some(p) = problem.cameras[o.camera].project_with_jacobians(&s.marker(o.distance)) else {
                            continue;
                        };
                        let j = p.d_point * s.direction;
                        num += j.dot(&(o.pixel - p.pixel));
                        den += j.norm_squared();
                    }
                    if den <= 0.0 {
                        break;
                    }
                    let step = num / den;
                    distances[m] += step;
                    largest = largest.max(step.abs());
                    for o in problem.observations.iter_mut().filter(|o| o.marker == m) {
                        o.distance = distances[m];
                    }
                }
            }
            report = lsq::solve(&mut problem, &solve, |_| {})?;
            if largest < 1e-9 {
                break;
            }
        }
    }

    let frames_solved = problem.sticks.len();
    let mut frames_left_out = 0;
    let set_aside_by_screening = screen.active.iter().any(|a| !*a) || !screen.swapped.is_empty();
    if let Some(solved) = &solved_frames {
        let left: Vec<(usize, StickObservation)> =
            kept.iter().filter(|(_, o)| initial_stick[o.frame].is_some() && !solved[o.frame]).copied().collect();
        let go_on = match every_frame {
            EveryFrame::Never => false,
            EveryFrame::Always => true,
            EveryFrame::IfNothingSetAside => !set_aside_by_screening,
        };
        if go_on {
            // The frames left out, each fitted to the solved cameras, then every frame solved
            // together from there (the screening's decisions kept).
            let fitted = fit_left_frames(&problem.cameras, left, &initial_stick, &distances, &screen);
            let added: usize = fitted.iter().map(|(_, _, views)| views.len()).sum();
            screen.candidates.reserve(added);
            screen.active.reserve(added);
            problem.observations.reserve(added);
            problem.sticks.reserve(fitted.len());
            for (frame, stick, views) in fitted {
                stick_of_frame[frame] = Some(problem.sticks.len());
                for (i, o, outlier) in views {
                    screen.candidates.push((i, o));
                    screen.active.push(!outlier);
                    if !outlier {
                        let (stick, distance) = (problem.sticks.len(), distances[o.marker]);
                        problem.observations.push(Obs {
                            stick,
                            camera: o.camera,
                            marker: o.marker,
                            distance,
                            pixel: o.pixel,
                        });
                    }
                }
                problem.sticks.push(stick);
            }
            report = lsq::solve(&mut problem, &solve, |_| {})?;
        } else {
            frames_left_out = left.iter().map(|(_, o)| o.frame).collect::<std::collections::BTreeSet<_>>().len();
        }
    }
    // The scale of a single-marker calibration from the known length, about the reference.
    let mut scale_known = !point_only;
    if let Some(k) = known_length {
        let stick =
            |f: usize| stick_of_frame.get(f).copied().flatten().ok_or(WandError::UnusableLengthFrame { frame: f });
        let (a, b) = (stick(k.frames.0)?, stick(k.frames.1)?);
        let measured = (problem.sticks[a].origin - problem.sticks[b].origin).norm();
        if measured <= 0.0 {
            return Err(WandError::UnusableLengthFrame { frame: k.frames.1 });
        }
        let s = k.length / measured;
        let about = problem.cameras[reference].exterior.centre();
        for camera in &mut problem.cameras {
            let centre = about + (camera.exterior.centre() - about) * s;
            camera.exterior = crate::camera::Exterior::from_centre(centre, camera.exterior.rotation);
        }
        for stick in &mut problem.sticks {
            stick.origin = about + (stick.origin - about) * s;
        }
        scale_known = true;
    }
    // Per-camera RMS, parameter standard deviations, centre standard deviations.
    let variance = report.variance();
    let sigma = variance.sqrt();
    let mut rms_px = vec![0.0; n_cams];
    let mut counts = vec![0usize; n_cams];
    let mut worst_by_stick = vec![0.0f64; problem.sticks.len()];
    // The residuals on the cores (a studio's 3.5 M of them were a fifth of a second), each
    // chunk's sums added in order.
    let residuals = lsq::chunked(problem.observations.len(), |range| {
        problem.observations[range]
            .iter()
            .filter_map(|o| problem.residual(o).map(|r| (o.camera, o.stick, r.norm_squared())))
            .collect::<Vec<_>>()
    });
    for (camera, stick, r2) in residuals.into_iter().flatten() {
        rms_px[camera] += r2;
        counts[camera] += 1;
        worst_by_stick[stick] = worst_by_stick[stick].max(r2.sqrt());
    }
    let frames_downweighted = worst_by_stick.iter().filter(|&&r| r > 5.0 * sigma).count();
    let mut std = Vec::with_capacity(n_cams);
    let mut centre_std = Vec::with_capacity(n_cams);
    for (c, cov) in report.camera_covariance.iter().enumerate() {
        let freedom = problem.freedom[c];
        let offset = freedom.dims();
        let mut out: Vec<(&'static str, f64)> = problem.free_interior[c]
            .iter()
            .enumerate()
            .map(|(j, &i)| (INTERIOR_NAMES[i], (cov[(offset + j, offset + j)] * variance).sqrt()))
            .collect();
        if let Some(k) = problem.window_column(c).filter(|&k| k < cov.nrows()) {
            out.push(("window", (cov[(k, k)] * variance).sqrt()));
        }
        if let Some(k) = problem.index_column(c).filter(|&k| k < cov.nrows()) {
            out.push(("n_object", (cov[(k, k)] * variance).sqrt()));
        }
        let camera = &problem.cameras[c];
        let centre_cov = match freedom {
            Freedom::Held => nalgebra::Matrix3::zeros(),
            Freedom::Free => {
                out.extend((0..6).map(|i| (EXTERIOR_NAMES[i], (cov[(i, i)] * variance).sqrt())));
                // The centre moves by −Rᵀ·δt to first order.
                let r = camera.exterior.rotation.matrix();
                r.transpose() * cov.fixed_view::<3, 3>(3, 3) * r * variance
            }
            Freedom::OnSphere { about, .. } => {
                out.extend((0..3).map(|i| (EXTERIOR_NAMES[i], (cov[(i, i)] * variance).sqrt())));
                let [b1, b2] = StickProblem::sphere_basis(camera, &about);
                let b = nalgebra::Matrix3x2::from_columns(&[b1, b2]);
                b * cov.fixed_view::<2, 2>(3, 3) * b.transpose() * variance
            }
        };
        std.push(out);
        centre_std.push(centre_cov.diagonal().map(|v| v.max(0.0).sqrt()));
    }
    let mut cameras_out = problem.cameras.clone();
    for (c, cam) in cameras_out.iter_mut().enumerate() {
        rms_px[c] = (rms_px[c] / counts[c].max(1) as f64).sqrt();
        cam.residual_rms_px = Some(rms_px[c] / std::f64::consts::SQRT_2);
    }
    let wand_length = (!point_only).then(|| {
        let last = (0..positions.len()).max_by(|&a, &b| distances[a].total_cmp(&distances[b])).unwrap_or(0);
        let first = (0..positions.len()).min_by(|&a, &b| distances[a].total_cmp(&distances[b])).unwrap_or(0);
        let used: Vec<StickObservation> = screen
            .candidates
            .iter()
            .zip(&screen.active)
            .filter(|((_, o), a)| **a && stick_of_frame[o.frame].is_some())
            .map(|((_, o), _)| *o)
            .collect();
        mean_std(&wand_lengths(&cameras_out, &used, first, last))
    });
    let mut sticks_out = vec![None; n_frames];
    for (f, s) in stick_of_frame.iter().enumerate() {
        sticks_out[f] = s.map(|i| problem.sticks[i]);
    }
    let frames_used = problem.sticks.len();
    Ok(WandCalibration {
        cameras: cameras_out,
        rms_px,
        std,
        centre_std,
        sticks: sticks_out,
        frames_used,
        frames_solved,
        frames_dropped: frames_seen.saturating_sub(frames_used),
        observations_dropped,
        frames_downweighted,
        outliers: {
            let mut o: Vec<usize> =
                screen.candidates.iter().zip(&screen.active).filter(|(_, a)| !**a).map(|((i, _), _)| *i).collect();
            o.sort_unstable();
            o
        },
        swapped: {
            let mut s = screen.swapped.clone();
            s.sort_unstable();
            s
        },
        outlier_threshold_px: screen.thresholds.clone(),
        wand_length: wand_length.flatten(),
        positions: distances.iter().map(|d| d + positions[0]).collect(),
        scale_known,
        report,
        frames_left_out,
        set_aside_by_screening,
    })
}

/// Rounds of solving and screening the observations at most (each round re-solves from the
/// last solution and sets aside at most one point per frame).
const MAX_SCREENING_ROUNDS: usize = 12;

/// Residuals beyond this many standard deviations of their camera are outliers: for
/// Gaussian pixel noise a 2-D residual exceeds 4.75 σ with probability e^(−4.75²/2) ≈ 0.001 %
/// (0.86 % of good points are still named on hand-digitized data: a frame's wrong point pulls
/// its good ones; at 4.5 σ 1.03 %, at 5 σ 0.76 % but more starts end elsewhere).
const OUTLIER_SIGMAS: f64 = 4.75;

/// The screening of the observations between solves: mis-clicked or misidentified points
/// are set aside (and taken back if a later solution explains them), and a camera's frame
/// whose wand ends are swapped gets its labels reversed. Every decision is by index, so
/// the caller can report it.
struct Screening {
    /// Observations that may enter the solve: index in the input, and the observation
    /// with its marker label as currently believed.
    candidates: Vec<(usize, StickObservation)>,
    /// Whether each candidate is in the solve.
    active: Vec<bool>,
    /// (frame, camera) whose marker labels are reversed.
    swapped: Vec<(usize, usize)>,
    /// Per camera, the outlier distance of the last review, px.
    thresholds: Vec<f64>,
    /// The pooled noise per axis of the last review, px.
    sigma: f64,
    markers: usize,
}

impl Screening {
    fn new(candidates: Vec<(usize, StickObservation)>, markers: usize) -> Self {
        let active = vec![true; candidates.len()];
        Screening { candidates, active, swapped: Vec::new(), thresholds: Vec::new(), sigma: 0.0, markers }
    }

    /// Reviews every candidate against a solution; returns whether anything changed.
    fn review(
        &mut self,
        cameras: &[Camera],
        sticks: &[StickPose],
        stick_of_frame: &[Option<usize>],
        distances: &[f64],
        slot_of_stick: &[Option<usize>],
    ) -> bool {
        let n_cams = cameras.len();
        let residual = |o: &StickObservation| -> Option<f64> {
            let s = stick_of_frame[o.frame]?;
            slot_of_stick[s]?;
            cameras[o.camera].project(&sticks[s].marker(distances[o.marker])).map(|p| (o.pixel - p).norm())
        };
        let residuals: Vec<Option<f64>> = self.candidates.iter().map(|(_, o)| residual(o)).collect();
        // Each camera's noise per axis from the RMS of all its residuals, set aside or not,
        // trimmed at the outlier distance until it settles (the kept ones alone would
        // shrink round by round; a median would read the exact zeros that a robust loss
        // leaves on a few points per frame); pooled for cameras with few.
        let sigma_of = |camera: Option<usize>| -> Option<f64> {
            let r: Vec<f64> = residuals
                .iter()
                .zip(&self.candidates)
                .filter(|(_, (_, o))| camera.is_none_or(|c| o.camera == c))
                .filter_map(|(r, _)| *r)
                .collect();
            if r.len() < 10 {
                return None;
            }
            let mut sigma = (r.iter().map(|v| v * v).sum::<f64>() / (2 * r.len()) as f64).sqrt();
            for _ in 0..10 {
                let within: Vec<f64> = r.iter().copied().filter(|v| *v <= OUTLIER_SIGMAS * sigma).collect();
                // The RMS of a 2-D Gaussian cut at k σ, relative to the full one.
                let h = OUTLIER_SIGMAS * OUTLIER_SIGMAS / 2.0;
                let cut = (1.0 - h * (-h).exp() / (1.0 - (-h).exp())).sqrt();
                let next = (within.iter().map(|v| v * v).sum::<f64>() / (2 * within.len().max(1)) as f64).sqrt() / cut;
                if (next / sigma - 1.0).abs() < 1e-3 {
                    sigma = next;
                    break;
                }
                sigma = next;
            }
            Some(sigma)
        };
        let pooled = sigma_of(None).unwrap_or(f64::INFINITY);
        self.sigma = if pooled.is_finite() { pooled } else { 0.0 };
        self.thresholds = (0..n_cams).map(|c| OUTLIER_SIGMAS * sigma_of(Some(c)).unwrap_or(pooled)).collect();
        let mut changed = false;
        // Swapped ends: a camera's frame whose reversed labels re-triangulate the frame's
        // markers much better than its given ones.
        if self.markers >= 2 {
            let mut by_frame = std::collections::BTreeMap::<usize, Vec<usize>>::new();
            for (i, (_, o)) in self.candidates.iter().enumerate() {
                by_frame.entry(o.frame).or_default().push(i);
            }
            for (frame, members) in by_frame {
                let cams: Vec<usize> = {
                    let mut c: Vec<usize> = members.iter().map(|&i| self.candidates[i].1.camera).collect();
                    c.sort_unstable();
                    c.dedup();
                    c
                };
                for camera in cams {
                    let own: Vec<usize> =
                        members.iter().copied().filter(|&i| self.candidates[i].1.camera == camera).collect();
                    if own.len() < 2 || own.iter().all(|&i| residuals[i].is_some_and(|r| r <= self.thresholds[camera]))
                    {
                        continue;
                    }
                    let before = self.frame_cost(&members, cameras, None);
                    let after = self.frame_cost(&members, cameras, Some(camera));
                    if after.is_some_and(|a| before.is_none_or(|b| a < 0.25 * b)) {
                        for &i in &own {
                            let o = &mut self.candidates[i].1;
                            o.marker = self.markers - 1 - o.marker;
                            self.active[i] = true;
                        }
                        match self.swapped.iter().position(|s| *s == (frame, camera)) {
                            Some(k) => {
                                self.swapped.remove(k);
                            }
                            None => self.swapped.push((frame, camera)),
                        }
                        changed = true;
                    }
                }
            }
        }
        if changed {
            // The swapped frames' sticks are re-fitted by the next solve; outliers are
            // judged once the labels hold still.
            return true;
        }
        // One wrong point pulls its frame's stick, and with it the residuals of the frame's
        // good points: per frame only the worst point beyond its threshold is set aside in
        // a round (Baarda's data snooping), while points set aside before come back when
        // the new solution explains them.
        let mut worst = std::collections::BTreeMap::<usize, (f64, usize)>::new();
        for (i, (_, o)) in self.candidates.iter().enumerate() {
            let Some(r) = residuals[i] else { continue };
            let ratio = r / self.thresholds[o.camera];
            if self.active[i] && ratio > 1.0 {
                let w = worst.entry(o.frame).or_insert((ratio, i));
                if ratio > w.0 {
                    *w = (ratio, i);
                }
            } else if !self.active[i] && ratio <= 1.0 {
                self.active[i] = true;
                changed = true;
            }
        }
        for (_, i) in worst.into_values() {
            self.active[i] = false;
            changed = true;
        }
        changed
    }

    /// Sum of squared reprojection distances of a frame's markers, each triangulated from
    /// every view of it, with `reversed` camera's labels reversed; `None` when a marker
    /// does not triangulate.
    fn frame_cost(&self, members: &[usize], cameras: &[Camera], reversed: Option<usize>) -> Option<f64> {
        let mut cost = 0.0;
        for m in 0..self.markers {
            let views: Vec<(usize, Vector2<f64>)> = members
                .iter()
                .map(|&i| &self.candidates[i].1)
                .filter(|o| {
                    let label = if reversed == Some(o.camera) { self.markers - 1 - o.marker } else { o.marker };
                    label == m
                })
                .map(|o| (o.camera, o.pixel))
                .collect();
            if views.len() < 2 {
                continue;
            }
            let x = crate::geometry::triangulate_pixels(cameras, &views)?;
            for (c, p) in &views {
                cost += (cameras[*c].project(&x)? - p).norm_squared();
            }
        }
        Some(cost)
    }
}

/// Sticks from the markers triangulated with the cameras in `include`: per frame the index
/// of its stick (if one fits), the sticks, and every triangulated marker by key. NaN
/// distances (markers to estimate) are triangulated but do not fit the stick.
fn initial_sticks(
    cameras: &[Camera],
    include: &[bool],
    normalised: &[Vec<Option<Vector2<f64>>>],
    distances: &[f64],
) -> (Vec<Option<usize>>, Vec<StickPose>, Vec<Option<Vec3>>) {
    let markers = distances.len();
    let n_frames = normalised.len() / markers;
    let mut stick_of_frame: Vec<Option<usize>> = vec![None; n_frames];
    let mut sticks = Vec::new();
    let mut triangulated: Vec<Option<Vec3>> = vec![None; normalised.len()];
    for (frame, slot) in stick_of_frame.iter_mut().enumerate() {
        let mut points: Vec<(f64, Vec3)> = Vec::new();
        for (m, &distance) in distances.iter().enumerate() {
            let k = frame * markers + m;
            let views: Vec<(&crate::camera::Exterior, Vector2<f64>)> = normalised[k]
                .iter()
                .enumerate()
                .filter(|(c, _)| include[*c])
                .filter_map(|(c, n)| n.map(|n| (&cameras[c].exterior, n)))
                .collect();
            if let Some(x) = triangulate_in_front(&views) {
                points.push((distance, x));
                triangulated[k] = Some(x);
            }
        }
        points.retain(|p| p.0.is_finite());
        let stick = if markers == 1 {
            points.first().map(|(_, x)| StickPose { origin: *x, direction: Vec3::z() })
        } else {
            fit_stick(&points)
        };
        if let Some(stick) = stick {
            *slot = Some(sticks.len());
            sticks.push(stick);
        }
    }
    (stick_of_frame, sticks, triangulated)
}

/// The sticks that `observations` determine well: two markers (one for a single marker) each
/// seen by two cameras (one marker's ray against a sphere about the other fixes the direction
/// only where they meet at an angle, and near-singular frames spoil the whole solve). Returns
/// each stick's slot among those kept, and the kept sticks.
fn determined_sticks<'a>(
    observations: impl Iterator<Item = &'a StickObservation>,
    stick_of_frame: &[Option<usize>],
    sticks: &[StickPose],
    markers: usize,
) -> (Vec<Option<usize>>, Vec<StickPose>) {
    let mut views = vec![vec![0usize; markers]; sticks.len()];
    for o in observations {
        if let Some(s) = stick_of_frame[o.frame] {
            views[s][o.marker] += 1;
        }
    }
    let needed = if markers == 1 { 1 } else { 2 };
    let mut slot_of_stick = vec![None; sticks.len()];
    let mut in_use = Vec::new();
    for (s, v) in views.iter().enumerate() {
        if v.iter().filter(|&&n| n >= 2).count() >= needed {
            slot_of_stick[s] = Some(in_use.len());
            in_use.push(sticks[s]);
        }
    }
    (slot_of_stick, in_use)
}

/// The least-squares line `X(D) = origin + D·direction` through triangulated markers at
/// known distances `D` (at least two distinct).
fn fit_stick(points: &[(f64, Vec3)]) -> Option<StickPose> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mean_d = points.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_x = points.iter().map(|p| p.1).sum::<Vec3>() / n;
    let sdd: f64 = points.iter().map(|p| (p.0 - mean_d).powi(2)).sum();
    if sdd <= 0.0 {
        return None;
    }
    let slope = points.iter().map(|p| (p.1 - mean_x) * (p.0 - mean_d)).sum::<Vec3>() / sdd;
    let direction = slope.try_normalize(1e-12)?;
    // Keep the known distances exact: X₁ is where the fitted line has D = 0.
    let origin = mean_x - direction * mean_d;
    Some(StickPose { origin, direction })
}

fn median(values: &mut Vec<f64>) -> Option<f64> {
    values.retain(|v| v.is_finite());
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    Some(values[values.len() / 2])
}

/// Mean and (sample) standard deviation; `None` for fewer than two values.
pub fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    if values.len() < 2 {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Some((mean, var.sqrt()))
}

/// Pixels of one marker in one frame, by camera.
type Views = Vec<(usize, Vector2<f64>)>;

/// The distance between markers `first` and `last`, triangulated independently with
/// `cameras` in every frame where both are seen by two or more cameras: the quality check
/// of a wand calibration (and, on the same observations with other cameras, a fair
/// comparison of calibrations).
pub fn wand_lengths(cameras: &[Camera], observations: &[StickObservation], first: usize, last: usize) -> Vec<f64> {
    let n_frames = observations.iter().map(|o| o.frame + 1).max().unwrap_or(0);
    let mut pixels: Vec<[Views; 2]> = vec![[Vec::new(), Vec::new()]; n_frames];
    for o in observations {
        if o.marker == first {
            pixels[o.frame][0].push((o.camera, o.pixel));
        } else if o.marker == last {
            pixels[o.frame][1].push((o.camera, o.pixel));
        }
    }
    // Frame by frame on the cores (a studio's 30,000 frames of 40 views were 0.4 s).
    lsq::chunked(n_frames, |range| {
        pixels[range]
            .iter()
            .filter_map(|[a, b]| {
                let pa = crate::geometry::triangulate_pixels(cameras, a)?;
                let pb = crate::geometry::triangulate_pixels(cameras, b)?;
                Some((pa - pb).norm())
            })
            .collect::<Vec<_>>()
    })
    .into_iter()
    .flatten()
    .collect()
}

/// Finds a wand of collinear markers at `positions` (at least three, not symmetric) among
/// one view's unlabeled centres, as the firmware sends them: returns, for each wand marker,
/// the index of its centre. Extra blobs (reflections) are passed over.
///
/// The centres must lie on a line (within 1.5 px + 2 % of the wand's image length) at the
/// fractions of the wand's length that `positions` give, within 0.08 (perspective moves
/// them a little). The unequal spacing orders the markers. `None` when no set fits, or
/// when two sets or both orders fit about equally well (the frame is then better dropped
/// than guessed).
pub fn find_wand(centres: &[Vector2<f64>], positions: &[f64]) -> Option<Vec<usize>> {
    const FRACTION_TOLERANCE: f64 = 0.08;
    const MARGIN: f64 = 1.0;
    let k = positions.len();
    if k < 3 || centres.len() < k || positions.iter().any(|p| !p.is_finite()) {
        return None;
    }
    let first = (0..k).min_by(|&a, &b| positions[a].total_cmp(&positions[b]))?;
    let last = (0..k).max_by(|&a, &b| positions[a].total_cmp(&positions[b]))?;
    let span = positions[last] - positions[first];
    if span <= 0.0 {
        return None;
    }
    let inner: Vec<(usize, f64)> =
        (0..k).filter(|&m| m != first && m != last).map(|m| (m, (positions[m] - positions[first]) / span)).collect();
    // (score, assignment) of the best and the second-best candidate.
    let mut best: Option<(f64, Vec<usize>)> = None;
    let mut second = f64::INFINITY;
    for i in 0..centres.len() {
        for j in 0..centres.len() {
            let axis = centres[j] - centres[i];
            let length = axis.norm();
            if i == j || length < 3.0 {
                continue;
            }
            let u = axis / length;
            let perp_tolerance = 1.5 + 0.02 * length;
            let mut assignment = vec![usize::MAX; k];
            assignment[first] = i;
            assignment[last] = j;
            let mut score = 0.0;
            let mut complete = true;
            for &(m, fraction) in &inner {
                let mut pick: Option<(f64, usize)> = None;
                for (c, centre) in centres.iter().enumerate() {
                    if assignment.contains(&c) {
                        continue;
                    }
                    let d = centre - centres[i];
                    let along = d.dot(&u) / length;
                    let across = (d.x * u.y - d.y * u.x).abs();
                    if across > perp_tolerance || (along - fraction).abs() > FRACTION_TOLERANCE {
                        continue;
                    }
                    let s = ((along - fraction) / FRACTION_TOLERANCE).powi(2) + (across / perp_tolerance).powi(2);
                    if pick.is_none_or(|p| s < p.0) {
                        pick = Some((s, c));
                    }
                }
                if let Some((s, c)) = pick {
                    assignment[m] = c;
                    score += s;
                } else {
                    complete = false;
                    break;
                }
            }
            if !complete {
                continue;
            }
            match &best {
                Some((b, _)) if score >= *b => second = second.min(score),
                _ => {
                    if let Some((b, _)) = &best {
                        second = second.min(*b);
                    }
                    best = Some((score, assignment));
                }
            }
        }
    }
    let (score, assignment) = best?;
    (second - score > MARGIN).then_some(assignment)
}

/// The default inlier distance of [`order_two_marker_wand`], pixels.
pub const ORDER_THRESHOLD_PX: f64 = 2.0;

/// A frame two cameras share: its index, the resolved camera's two points, the other's.
type SharedFrame = (usize, [Vector2<f64>; 2], [Vector2<f64>; 2]);

/// Makes the labels of a two-marker wand consistent across cameras. One view cannot tell
/// the two ends apart, so `observations` may label them either way in every view (marker 0
/// or 1, two per view); this relabels each camera's views to agree with the reference
/// camera, by consistency: for each camera, an essential matrix with a camera already
/// resolved is found by RANSAC in which every frame may be swapped, and each frame takes
/// the order that fits it. Views that no order fits unambiguously, or that show one marker
/// only, are dropped; returns the relabelled observations and the number of views dropped.
/// `threshold_px`: the inlier distance; `None`: [`ORDER_THRESHOLD_PX`] (not yet read from
/// the data as the start's is).
pub fn order_two_marker_wand(
    cameras: &[Camera],
    observations: &[StickObservation],
    reference: usize,
    threshold_px: Option<f64>,
) -> (Vec<StickObservation>, usize) {
    let n_cams = cameras.len();
    let n_frames = observations.iter().map(|o| o.frame + 1).max().unwrap_or(0);
    // Per frame and camera: the two normalised points and their observations.
    let mut views: Vec<Vec<Vec<StickObservation>>> = vec![vec![Vec::new(); n_cams]; n_frames];
    for o in observations.iter().filter(|o| o.camera < n_cams && o.marker < 2) {
        views[o.frame][o.camera].push(*o);
    }
    let normalise = |o: &StickObservation| cameras[o.camera].undistort_normalised(&o.pixel).ok();
    let pair = |f: usize, c: usize| -> Option<[Vector2<f64>; 2]> {
        let v = &views[f][c];
        (v.len() == 2).then(|| Some([normalise(&v[0])?, normalise(&v[1])?])).flatten()
    };
    let mut dropped = 0;
    // resolved[f][c]: the view's two observations in agreed order (marker 0, marker 1).
    let mut resolved: Vec<Vec<Option<[StickObservation; 2]>>> = vec![vec![None; n_cams]; n_frames];
    if reference >= n_cams {
        return (Vec::new(), observations.len());
    }
    for f in 0..n_frames {
        let v = &views[f][reference];
        if v.len() == 2 && pair(f, reference).is_some() {
            resolved[f][reference] = Some([v[0], v[1]]);
        }
    }
    let mut done = vec![false; n_cams];
    done[reference] = true;
    for _ in 1..n_cams {
        // The unresolved camera sharing most two-marker frames with a resolved one.
        let shared =
            |p: usize, c: usize| (0..n_frames).filter(|&f| resolved[f][p].is_some() && pair(f, c).is_some()).count();
        let Some((c, _)) = (0..n_cams)
            .filter(|&c| !done[c])
            .map(|c| (c, (0..n_cams).filter(|&p| done[p]).map(|p| shared(p, c)).max().unwrap_or(0)))
            .max_by_key(|x| x.1)
        else {
            break;
        };
        done[c] = true;
        let focal = 0.5 * (cameras[c].interior.fx.abs() + cameras[c].interior.fy.abs()).max(1e-9);
        let t2 = (threshold_px.unwrap_or(ORDER_THRESHOLD_PX) / focal).powi(2);
        for p in (0..n_cams).filter(|&p| done[p] && p != c) {
            let frames: Vec<SharedFrame> = (0..n_frames)
                .filter(|&f| resolved[f][c].is_none())
                .filter_map(|f| {
                    let [a, b] = resolved[f][p]?;
                    Some((f, [normalise(&a)?, normalise(&b)?], pair(f, c)?))
                })
                .collect();
            if frames.len() < 8 {
                continue;
            }
            // Cost of a frame under E with c's two points straight (false) or swapped (true).
            let fit = |e: &Matrix3<f64>, (_, a, b): &SharedFrame, swap: bool| {
                let (b0, b1) = if swap { (b[1], b[0]) } else { (b[0], b[1]) };
                crate::geometry::sampson(e, &a[0], &b0).max(crate::geometry::sampson(e, &a[1], &b1))
            };
            let mut rng = crate::geometry::Lcg(0x2);
            let (mut best, mut best_count) = (None, 0);
            for _ in 0..300 {
                let sample: [usize; 4] = std::array::from_fn(|_| rng.below(frames.len()));
                for swaps in 0..16u32 {
                    let (mut x1, mut x2) = (Vec::with_capacity(8), Vec::with_capacity(8));
                    for (k, &i) in sample.iter().enumerate() {
                        let (_, a, b) = &frames[i];
                        let swap = swaps >> k & 1 == 1;
                        x1.extend_from_slice(a);
                        x2.extend_from_slice(&if swap { [b[1], b[0]] } else { *b });
                    }
                    let Some(e) = crate::geometry::essential_linear(&x1, &x2, 0..8) else { continue };
                    let count = frames.iter().filter(|fr| fit(&e, fr, false).min(fit(&e, fr, true)) < t2).count();
                    if count > best_count {
                        best_count = count;
                        best = Some(e);
                    }
                }
            }
            let Some(e) = best else { continue };
            for fr in &frames {
                let (straight, swapped) = (fit(&e, fr, false) < t2, fit(&e, fr, true) < t2);
                if straight == swapped {
                    continue; // neither or both: left for another camera, else dropped
                }
                let v = &views[fr.0][c];
                let (m0, m1) = if swapped { (v[1], v[0]) } else { (v[0], v[1]) };
                resolved[fr.0][c] = Some([m0, m1]);
            }
        }
    }
    let mut out = Vec::with_capacity(observations.len());
    for f in 0..n_frames {
        for c in 0..n_cams {
            match resolved[f][c] {
                Some([a, b]) => {
                    out.push(StickObservation { marker: 0, ..a });
                    out.push(StickObservation { marker: 1, ..b });
                }
                None => dropped += usize::from(!views[f][c].is_empty()),
            }
        }
    }
    (out, dropped)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The wand is found among reflections, in the right order, in any orientation; a
    /// symmetric wand or a missing marker gives `None`.
    #[test]
    fn find_wand_in_raw_centres() {
        let wand = [0.0, 0.2, 0.5];
        for angle in [0.0f64, 0.7, 2.0, 3.5, 5.0] {
            let (o, u) = (Vector2::new(300.0, 140.0), Vector2::new(angle.cos(), angle.sin()));
            let markers: Vec<Vector2<f64>> = wand.iter().map(|p| o + u * (p * 160.0)).collect();
            // Reflections: one beside the wand (25 px off its line), two elsewhere.
            let beside = o + u * 40.0 + Vector2::new(-u.y, u.x) * 25.0;
            let mut centres = vec![Vector2::new(50.0, 20.0), markers[2], beside];
            centres.push(markers[0]);
            centres.push(Vector2::new(520.0, 30.0));
            centres.push(markers[1]);
            let found = find_wand(&centres, &wand).unwrap_or_else(|| panic!("found at angle {angle}"));
            assert_eq!(found, vec![3, 5, 1], "angle {angle}");
            // Perspective moves the middle marker a little along the line: still found.
            let mut tilted = centres.clone();
            tilted[5] += u * 4.0;
            assert_eq!(find_wand(&tilted, &wand), Some(vec![3, 5, 1]));
            // Missing middle marker: nothing to find.
            let missing: Vec<Vector2<f64>> =
                centres.iter().enumerate().filter(|(i, _)| *i != 5).map(|p| *p.1).collect();
            assert_eq!(find_wand(&missing, &wand), None);
        }
        let symmetric = [0.0, 0.25, 0.5];
        let centres: Vec<Vector2<f64>> = symmetric.iter().map(|p| Vector2::new(100.0 + 300.0 * p, 50.0)).collect();
        assert_eq!(find_wand(&centres, &symmetric), None, "a symmetric wand has no order");
    }

    /// The stick's tangent-plane update has no singularity where eq. 8's angles have one.
    #[test]
    fn stick_direction_through_the_pole() {
        let mut stick = StickPose { origin: Vec3::zeros(), direction: Vec3::z() };
        let (_, xi) = stick.angles();
        assert!(xi.abs() < 1e-12);
        let [b1, b2] = tangent_basis(&stick.direction);
        assert!(b1.dot(&stick.direction).abs() < 1e-15 && b2.dot(&stick.direction).abs() < 1e-15);
        stick.direction = (stick.direction + b1 * 1e-3).normalize();
        let (_, xi) = stick.angles();
        assert!((xi - 1e-3).abs() < 1e-9, "a small step away from the pole is a small angle");
        let d = Vec3::new(1.0, 2.0, -0.5).normalize();
        let s = StickPose { origin: Vec3::zeros(), direction: d };
        let (phi, xi) = s.angles();
        let back = Vec3::new(phi.cos() * xi.sin(), phi.sin() * xi.sin(), xi.cos());
        assert!((back - d).norm() < 1e-12, "eq. 8 from the angles");
    }
}
