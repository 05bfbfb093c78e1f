//! Multi-camera correspondence of unlabeled marker centres.
//!
//! Per frame: (1) every predicted 3D position (from the tracker) is projected into each
//! camera and takes the nearest unused centre within a gate; two or more such views are
//! triangulated and kept if they agree. (2) The remaining centres are paired by epipolar
//! distance over every camera pair, each pair triangulated and extended to every other camera
//! whose nearest unused centre reprojects within tolerance; with five or more cameras a point
//! of five or more consistent views takes its centres as soon as it is found
//! (`Matcher::sure_points`), so the search grows with the views, not with camera pairs.
//! Through refractive windows the pairs come from epipolar curves and the candidates are, as
//! in OpenPTV, the cliques of that epipolar graph (one centre per camera, every two
//! partners), scored by their epipolar distances. (3) Candidates are taken greedily — most
//! views first, then lowest error — each 2D centre used at most once; through windows each is
//! triangulated when it is reached. A two-view candidate is only taken when it is unambiguous
//! (neither of its centres has another epipolar partner left), which is what suppresses ghost
//! points (false intersections) in two-camera set-ups; the tracker's predictions resolve the
//! rest. Large frames may run on threads ([`CorrespondOptions::threads`]) with the same
//! points, bit for bit.

use nalgebra::{Matrix3, Vector2};
use primas_calib::{Camera, Vec3};

use crate::triangulate::{
    Failure, Rig, TriangulateOptions, Triangulated, View, triangulate, triangulate_from_rays, triangulate_near,
    triangulate_reprojecting,
};

mod candidates;
mod faces;
mod grid;
mod pairs;
mod predictions;
mod refractive;
mod spare;
#[cfg(test)]
mod tests;

use candidates::Candidates;
use grid::Grid;
use pairs::Found;
use predictions::Alone;
use refractive::ScoreRange;

/// Views from which a straight-ray point is taken as soon as it is found (see
/// [`Matcher::sure_points`]).
const SURE_VIEWS: usize = 5;

/// Centres in a frame from which its search uses [`CorrespondOptions::threads`].
pub const PARALLEL_CENTRES: usize = 1_000;

/// A prediction's point tried on a thread, with the centres it depends on being unused (see
/// [`Matcher::accept`]).
type Try = (Option<Point>, Vec<(usize, usize)>);

/// Cameras from which [`Matcher::drop_contradicted`] runs: enough that a merged blob's
/// point has far fewer views than the cameras that see its two markers apart.
const CONTRADICTING_CAMERAS: usize = 10;
/// Nearer than this two points are one marker, world units: no two markers' centres are
/// closer than their diameter (the smallest, a face's, 3 mm).
const DUPLICATE_M: f64 = 0.003;
/// Views up to which a point can be dropped as contradicted.
const FEW_VIEWS: usize = 7;
/// How near another point's centre contradicts a projection, px, at the least: two markers
/// 1.7 cm apart image 3–4 px either side of their midpoint at 4 m through a 60° lens on 2048
/// pixels.
const CONTRADICTION_PX: f64 = 6.0;
/// How near, in space at the point's depth, another point's centre contradicts its
/// projection, world units: half the spacing of close markers (hands: 1.5–2 cm), so that the
/// cameras nearer than 4 m, which image the two markers further apart, count too. At 6 px
/// alone a 40-camera studio kept four in ten of its merged-blob points (0.33 % ghosts); with
/// this 0.16 %, with 1.25 cm 0.12 % but 1 % fewer markers found.
const CONTRADICTION_M: f64 = 0.01;
/// A two-view point's worst reprojection error may be this many times the median RMS of the
/// frame's points of four or more views (see [`drop_off_the_noise`]): in the box's studio the
/// real two-view points reached 1.14 times it, the two-view ghosts 4.3–13.
const TWO_VIEW_NOISE_RATIO: f64 = 3.0;
/// Points of four or more views a frame needs for [`drop_off_the_noise`] to judge by them.
const NOISE_SAMPLE: usize = 10;
/// Views up to which a point two other cameras see straddled is dropped (see
/// [`Matcher::drop_contradicted`]): in the box's studio every merged-blob point of 3–5 views
/// was straddled in two or more cameras, no real point of at most 5 views in any.
const STRADDLED_VIEWS: usize = 5;
// The straddled points are among those whose other cameras [`Matcher::drop_contradicted`] projects.
const _: () = assert!(STRADDLED_VIEWS <= FEW_VIEWS);
/// How far, in space at the point's depth, each of two straddling centres may lie from its
/// projection, world units: half the spacing of markers whose images merge (up to 3 cm).
const STRADDLE_M: f64 = 0.015;

/// Parallel tries of predictions' points taken again (the tests check that path is taken).
#[cfg(test)]
pub(crate) static TRIED_AGAIN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// The process's pool of `threads` threads, made at its first use and shared by every matcher
/// asking for that many: a matcher made for each frame (as Python's `correspond` makes one)
/// would otherwise start its threads, and their allocators' memory, afresh every frame.
/// `None` when the system refuses the threads (the search then runs on the caller's).
fn shared_pool(threads: usize) -> Option<std::sync::Arc<rayon::ThreadPool>> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let mut pools = POOLS.get_or_init(Mutex::default).lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(pool) = pools.get(&threads) {
        return Some(Arc::clone(pool));
    }
    let pool = Arc::new(rayon::ThreadPoolBuilder::new().num_threads(threads).build().ok()?);
    pools.insert(threads, Arc::clone(&pool));
    Some(pool)
}

/// `f(0..n)` in order; on the current rayon pool's threads when `parallel`.
fn parallel_map<T: Send>(parallel: bool, n: usize, f: impl Fn(usize) -> T + Sync + Send) -> Vec<T> {
    use rayon::prelude::*;
    if parallel { (0..n).into_par_iter().map(f).collect() } else { (0..n).map(f).collect() }
}

/// Tolerances of the correspondence search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrespondOptions {
    /// Largest distance of a centre from the epipolar line of its partner, px (undistorted).
    pub epipolar_tol_px: f64,
    /// Largest reprojection error of a view of an accepted point, px.
    pub reprojection_tol_px: f64,
    /// Gate around a predicted position's projection, px.
    pub prediction_gate_px: f64,
    /// How each accepted point is triangulated.
    pub triangulation: TriangulateOptions,
    /// The observed volume `[min corner, max corner]` (world units; infinite bounds allowed).
    /// Through refractive windows the epipolar curves are drawn only where the rays cross it
    /// (without it: up to twice each camera's distance from the world origin), as OpenPTV
    /// draws them; with straight rays a point outside it is no candidate (a studio's capture
    /// volume: reflections beyond it, and rays of two markers that meet there, make no
    /// points).
    pub volume: Option<[Vec3; 2]>,
    /// Threads a frame's search may use (0 or 1: the calling thread only). The points are the
    /// same, bit for bit, with any count; frames with fewer than [`PARALLEL_CENTRES`] centres
    /// stay on the calling thread (starting threads would cost more than it saves).
    pub threads: usize,
    /// Fewest views of a point (2 by default, the fewest that triangulate): a rig's
    /// "minimum cameras", or OpenPTV's `allCam_flag`, which asks for every camera. Candidates
    /// of fewer views are not taken, so they leave their centres to larger ones.
    pub min_views: usize,
}

impl Default for CorrespondOptions {
    fn default() -> Self {
        CorrespondOptions {
            epipolar_tol_px: 1.0,
            reprojection_tol_px: 1.0,
            prediction_gate_px: 4.0,
            triangulation: TriangulateOptions::default(),
            volume: None,
            threads: 1,
            min_views: 2,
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

    /// Checks that both tolerances are positive and no wider than the widest image of
    /// `cameras` (its diagonal, where their sizes are known): a band as wide as the image
    /// makes every centre a partner of every other, and the search through windows then
    /// forms every combination of a camera's centres with the others' (a frame of a thousand
    /// particles would not end).
    ///
    /// Checks too that `min_views` is at least 2 and no more than the cameras.
    ///
    /// # Errors
    /// Names the tolerance that is not, and the image it exceeds; or `min_views`.
    pub fn validate(&self, cameras: &[Camera]) -> Result<(), String> {
        if self.min_views < 2 || self.min_views > cameras.len().max(2) {
            return Err(format!(
                "min_views {}: a point needs 2 views or more, and this rig has {} cameras",
                self.min_views,
                cameras.len()
            ));
        }
        let widest = cameras.iter().map(|c| f64::from(c.width).hypot(f64::from(c.height))).fold(0.0_f64, f64::max);
        for (name, v) in [("epipolar_tol_px", self.epipolar_tol_px), ("reprojection_tol_px", self.reprojection_tol_px)]
        {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} {v}: must be a positive number of pixels"));
            }
            if widest > 0.0 && v > widest {
                return Err(format!("{name} {v} px: wider than the widest image's diagonal ({widest:.0} px)"));
            }
        }
        Ok(())
    }
}

/// Where the tracker expects a marker, and how far from there a point may be to count as it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// The predicted position.
    pub position: Vec3,
    /// 3D gate, world units.
    pub gate: f64,
}

/// A reconstructed point with the centres it was made from.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Its position, covariance and reprojection error.
    pub triangulated: Triangulated,
    /// `(camera, index into that camera's centre list)` of every view used.
    pub views: Vec<(usize, usize)>,
    /// Index of the prediction that found it, if any.
    pub prediction: Option<usize>,
}

/// What a particle's image is besides its centre, as OpenPTV's detections give it (a
/// `_targets` row's `n`, `nx`, `ny` and `sumg`). Through refractive windows
/// [`Matcher::frame_with_blobs`] ranks the candidates by them as OpenPTV does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Its pixels.
    pub pixels: f64,
    /// Its extent across, px.
    pub width: f64,
    /// Its extent down, px.
    pub height: f64,
    /// Its summed grey value.
    pub brightness: f64,
}

impl Blob {
    /// OpenPTV's likeness of two images of one particle (its `find_candidate`): four times
    /// the ratio of their brightness, twice that of their pixels, and the ratios of their
    /// widths and heights, each ratio the smaller over the larger; times their summed
    /// brightness, so that bright pairs come first.
    pub fn likeness(&self, other: &Blob) -> f64 {
        let ratio = |a: f64, b: f64| if a.max(b) > 0.0 { a.min(b) / a.max(b) } else { 1.0 };
        (4.0 * ratio(self.brightness, other.brightness)
            + 2.0 * ratio(self.pixels, other.pixels)
            + ratio(self.width, other.width)
            + ratio(self.height, other.height))
            * (self.brightness + other.brightness)
    }
}

/// The cameras with everything the per-frame search reuses: DLTs and fundamental matrices.
#[derive(Clone, Debug)]
pub struct Matcher<'a> {
    /// The cameras, prepared for triangulation.
    pub rig: Rig<'a>,
    /// `fundamental[a][b]`: `x_bᵀ F x_a = 0` for undistorted homogeneous pixels.
    fundamental: Vec<Vec<Matrix3<f64>>>,
    /// The threads of [`CorrespondOptions::threads`], the process's pool of that many (see
    /// [`shared_pool`]): starting threads for each frame would cost about 0.1 ms each.
    pool: Option<std::sync::Arc<rayon::ThreadPool>>,
    /// Camera pairs `(a < b)`, those whose optical axes are nearest to right angles first:
    /// their two-view points are the best conditioned (see [`Matcher::sure_points`]).
    pairs_by_angle: Vec<(usize, usize)>,
    /// Some camera looks through a refractive window (the search by epipolar curves).
    refractive: bool,
    /// Through windows, `straight_curves[a][b]` (`a < b`): camera a's epipolar curves in camera
    /// b bow less than their subdivision's sag everywhere on a's image, so each is its chord
    /// ([`Matcher::straight_curves`]).
    straight_curves: Vec<Vec<bool>>,
    /// Through windows, each camera's projections of the observed volume's faces where the
    /// epipolar curves end (`[camera][Face::index]`), made by the first frame large enough to
    /// pay for them ([`Matcher::face_tables`]), or by an earlier matcher of the same cameras
    /// and volume.
    face_tables: std::sync::OnceLock<std::sync::Arc<faces::Tables>>,
    /// Whether the search may use [`Matcher::face_tables`] (the tests compare it without).
    use_face_tables: bool,
    /// Per camera, the normalised radius out to which its lens model does not fold
    /// ([`primas_calib::Distortion::reach`]): beyond it a point is not one it sees.
    reach: Vec<f64>,
    /// Through windows, the fraction of the epipolar tolerance the cliques' first round of
    /// scores ends at ([`Matcher::score_rounds`]; `None`: one round).
    first_round: Option<f64>,
    /// The tolerances of the search.
    pub options: CorrespondOptions,
}

/// Where the clique search's first round of scores ends, as a fraction of the epipolar
/// tolerance ([`Matcher::score_rounds`]).
const FIRST_ROUND_OF_TOLERANCE: f64 = 0.25;

impl<'a> Matcher<'a> {
    /// Prepares `cameras` for the per-frame search (their DLTs and every pair's fundamental matrix).
    pub fn new(cameras: &'a [Camera], options: CorrespondOptions) -> Self {
        let rig = Rig::new(cameras, options.triangulation.sigma_px);
        let fundamental = cameras.iter().map(|a| cameras.iter().map(|b| fundamental(a, b)).collect()).collect();
        let axes: Vec<Vec3> = cameras.iter().map(|c| c.exterior.rotation.inverse() * Vec3::z()).collect();
        let mut pairs_by_angle: Vec<(f64, usize, usize)> = (0..cameras.len())
            .flat_map(|a| (a + 1..cameras.len()).map(move |b| (a, b)))
            .map(|(a, b)| (axes[a].cross(&axes[b]).norm(), a, b))
            .collect();
        pairs_by_angle.sort_by(|p, q| q.0.total_cmp(&p.0).then((p.1, p.2).cmp(&(q.1, q.2))));
        let pairs_by_angle = pairs_by_angle.into_iter().map(|(_, a, b)| (a, b)).collect();
        let pool = (options.threads > 1).then(|| shared_pool(options.threads)).flatten();
        let refractive = cameras.iter().any(|c| c.window.is_some());
        let reach = cameras.iter().map(|c| c.interior.distortion.reach()).collect();
        let mut matcher = Matcher {
            rig,
            fundamental,
            pool,
            pairs_by_angle,
            refractive,
            straight_curves: Vec::new(),
            face_tables: std::sync::OnceLock::new(),
            use_face_tables: true,
            reach,
            first_round: Some(FIRST_ROUND_OF_TOLERANCE),
            options,
        };
        if refractive {
            matcher.straight_curves = matcher.straight_curves();
        }
        matcher
    }

    /// Camera `c`'s projection of what its lens sees: none beyond the radius where its
    /// model folds ([`Camera::project_within`]), where a point far off the axis would land
    /// inside the image and claim, or be contradicted by, a centre there.
    pub(super) fn seen_by(&self, c: usize) -> impl Fn(&Vec3) -> Option<Vector2<f64>> + '_ {
        let (camera, reach) = (&self.rig.cameras[c], self.reach[c]);
        move |x| camera.project_within(x, reach)
    }

    /// Reconstructs one frame. `centres[c]` are camera c's observed (distorted) centres;
    /// `predictions` are expected 3D positions (may be empty); a point found from a prediction
    /// must lie within its gate.
    pub fn frame(&self, centres: &[Vec<Vector2<f64>>], predictions: &[Prediction]) -> Vec<Point> {
        self.run(centres, None, predictions)
    }

    /// [`Matcher::frame`] with each centre's image (`blobs[c][k]` is `centres[c][k]`'s).
    /// Through refractive windows the candidates are then ranked as OpenPTV ranks them: by
    /// the summed [`Blob::likeness`] of their pairs over their summed epipolar distances, not
    /// by those distances alone, so that OpenPTV's choices among ambiguous candidates are
    /// made again. With straight rays, or unless every camera has one blob a centre, it is
    /// [`Matcher::frame`].
    pub fn frame_with_blobs(
        &self,
        centres: &[Vec<Vector2<f64>>],
        blobs: &[Vec<Blob>],
        predictions: &[Prediction],
    ) -> Vec<Point> {
        let n_cams = self.rig.cameras.len().min(centres.len());
        let blobs = (blobs.len() >= n_cams && (0..n_cams).all(|c| blobs[c].len() == centres[c].len()))
            .then_some(&blobs[..n_cams]);
        self.run(centres, blobs, predictions)
    }

    /// The frame's search, on the pool when there is one and the frame is large enough.
    fn run(
        &self,
        centres: &[Vec<Vector2<f64>>],
        blobs: Option<&[Vec<Blob>]>,
        predictions: &[Prediction],
    ) -> Vec<Point> {
        let n_cams = self.rig.cameras.len().min(centres.len());
        let total: usize = centres[..n_cams].iter().map(Vec::len).sum();
        match self.pool.as_deref() {
            // The whole frame runs on the pool, its sequential parts too: the caller's thread
            // would otherwise compete for the cores with the pool's threads waiting for work.
            Some(pool) if total >= PARALLEL_CENTRES => pool.install(|| self.search(centres, blobs, predictions, true)),
            _ => self.search(centres, blobs, predictions, false),
        }
    }

    /// [`Matcher::frame`], its parallel parts on the current rayon pool when `parallel`.
    fn search(
        &self,
        centres: &[Vec<Vector2<f64>>],
        blobs: Option<&[Vec<Blob>]>,
        predictions: &[Prediction],
        parallel: bool,
    ) -> Vec<Point> {
        let cams = self.rig.cameras;
        let n_cams = cams.len().min(centres.len());
        let opts = &self.options;
        // Each camera's grid of its centres. The centres are undistorted only once the
        // predictions have claimed theirs: Gauss–Newton from a prediction needs no
        // undistortion (at studio scale that was a tenth of the frame).
        let cell = (2.0 * opts.epipolar_tol_px.max(opts.reprojection_tol_px)).max(8.0);
        let grids: Vec<Grid> = parallel_map(parallel, n_cams, |c| Grid::new(&centres[c], cell));
        let mut used: Vec<Vec<bool>> = centres[..n_cams]
            .iter()
            .map(|c| c.iter().map(|p| !(p.x.is_finite() && p.y.is_finite())).collect())
            .collect();
        let mut points = Vec::new();

        // (1) Predictions seen by three or more cameras first; two-view ones wait until the
        // well-supported points of step (2) have claimed their centres.
        // Each camera's centres go to the predictions by optimal assignment within the gate,
        // so two markers whose images lie close together do not steal each other's centre.
        let claimed = self.assign_predictions(predictions, centres, &grids, &used, parallel);
        // Each prediction's point is tried on the threads against the centres unused before
        // this step, then taken in order: a try stands unless a centre it chose has been
        // taken by an earlier point since (then it is tried again), so the points are those
        // of trying them one after the other.
        let before = &used;
        let mut tries: Vec<Option<Try>> = if parallel {
            parallel_map(true, predictions.len(), |pi| {
                let mut depends = Vec::new();
                let (chosen, alone) = claimed.of(pi);
                (chosen.len() >= 3).then(|| {
                    let start = Start::Near(predictions[pi].position);
                    (self.accept(chosen, alone, start, Some(pi), centres, &grids, before, &mut depends), depends)
                })
            })
        } else {
            Vec::new()
        };
        let mut deferred = Vec::new();
        let mut depends = Vec::new();
        for pi in 0..predictions.len() {
            let (chosen, alone) = claimed.of(pi);
            if chosen.len() < 3 {
                if chosen.len() == 2 {
                    deferred.push(pi);
                }
                continue;
            }
            let in_gate =
                |p: &Point| (p.triangulated.position - predictions[pi].position).norm() <= predictions[pi].gate;
            let tried = match tries.get_mut(pi).and_then(Option::take) {
                Some((point, depends)) if depends.iter().all(|&(c, k)| !used[c][k]) => point,
                _ => {
                    #[cfg(test)]
                    if !tries.is_empty() {
                        TRIED_AGAIN.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    depends.clear();
                    let start = Start::Near(predictions[pi].position);
                    self.accept(chosen, alone, start, Some(pi), centres, &grids, &used, &mut depends)
                }
            };
            match tried.filter(in_gate) {
                Some(point) if point.views.len() >= opts.min_views.max(3) => {
                    for &(c, k) in &point.views {
                        used[c][k] = true;
                    }
                    points.push(point);
                }
                Some(_) => deferred.push(pi),
                None => {}
            }
        }

        // The centres left, undistorted (those that cannot be are set aside).
        let views: Vec<Vec<Option<View>>> = parallel_map(parallel, n_cams, |c| {
            centres[c]
                .iter()
                .zip(&used[c])
                .map(|(p, &taken)| if taken { None } else { View::new(cams, c, *p).ok() })
                .collect()
        });
        for (used, views) in used.iter_mut().zip(&views) {
            for (used, view) in used.iter_mut().zip(views) {
                *used |= view.is_none();
            }
        }

        // (2) Candidates: straight rays, epipolar pairs extended to the other cameras; through
        // windows, the cliques of the epipolar graph (formed in step 3).
        let refractive = self.refractive;
        let mut found = Found::default();
        if !refractive && n_cams >= SURE_VIEWS {
            found = self.sure_points(&views, centres, &grids, &mut used, &mut points);
        }
        // Epipolar partners of each unused centre in each other camera, to judge ambiguity:
        // partners[rank[c][k] · n_cams + other], the centres ranked among those unused now
        // (the only ones a candidate takes). With the tracks running few are: a table of
        // every centre was a studio frame's largest allocation.
        let mut unused_now = 0usize;
        let rank: Vec<Vec<usize>> = used
            .iter()
            .map(|u| {
                u.iter()
                    .map(|&taken| {
                        unused_now += usize::from(!taken);
                        if taken { usize::MAX } else { unused_now - 1 }
                    })
                    .collect()
            })
            .collect();
        let mut partners = vec![0u16; unused_now * n_cams];
        let slot = |c: usize, k: usize, other: usize| match rank[c][k] {
            usize::MAX => None,
            r => Some(r * n_cams + other),
        };
        // Through windows each view's ray in the object medium, for the graph and the
        // triangulations.
        let rays: Vec<Vec<Option<(Vec3, Vec3)>>> = if refractive {
            parallel_map(parallel, n_cams, |c| views[c].iter().map(|v| v.and_then(|v| v.ray(&cams[c]))).collect())
        } else {
            Vec::new()
        };
        let graph = if refractive {
            let graph = self.epipolar_graph(&used, &grids, &rays, parallel);
            for a in 0..n_cams {
                for b in 0..n_cams {
                    for i in 0..centres[a].len() {
                        if let Some(s) = slot(a, i, b) {
                            partners[s] = u16::try_from(graph.partners(a, i, b).len()).unwrap_or(u16::MAX);
                        }
                    }
                }
            }
            Some(graph)
        } else {
            None
        };
        let candidates = match &graph {
            Some(_) => Candidates::default(),
            None => self.extended_pairs(&views, &used, &grids, &found, &mut |a, i, b, j| {
                for s in [slot(a, i, b), slot(b, j, a)].into_iter().flatten() {
                    partners[s] = partners[s].saturating_add(1);
                }
            }),
        };

        // (3) Greedy selection: most views, then lowest error. Three-view and larger points
        // first, then the deferred two-view predictions, then two-view points that are
        // unambiguous (neither centre has another epipolar partner in the other camera).
        // Through windows each size's candidates are formed when the larger ones have taken
        // their centres (the same choice, with far fewer ghost cliques to form).
        let unambiguous = |chosen: &[(usize, usize)]| match chosen[..] {
            [(a, i), (b, j)] => [slot(a, i, b), slot(b, j, a)].into_iter().flatten().all(|s| partners[s] <= 1),
            _ => true,
        };
        // `candidates` in order of selection ([`Candidates::in_order`]).
        let select = |candidates: &Candidates, two_view: bool, used: &mut Vec<Vec<bool>>, points: &mut Vec<Point>| {
            let eligible = |chosen: &[(usize, usize)], used: &[Vec<bool>]| {
                (chosen.len() == 2) == two_view
                    && chosen.len() >= opts.min_views
                    && unambiguous(chosen)
                    && !chosen.iter().any(|&(c, k)| used[c][k])
            };
            // Candidates scored by epipolar distances are triangulated only when reached.
            let triangulated_consistent = |id: usize| {
                let all: Vec<View> = candidates.views(id).iter().filter_map(|&(c, k)| views[c][k]).collect();
                let triangulated = if refractive {
                    let all_rays: Option<Vec<(Vec3, Vec3)>> =
                        candidates.views(id).iter().map(|&(c, k)| rays[c][k]).collect();
                    all_rays.ok_or(Failure::BehindCamera).and_then(|all_rays| {
                        triangulate_from_rays(&self.rig, &all, &all_rays, &opts.triangulation, None)
                    })
                } else {
                    triangulate(&self.rig, &all, &opts.triangulation)
                };
                triangulated.ok().filter(|t| self.consistent(t))
            };
            let n = candidates.items.len();
            // On threads: those the selection takes if every one it reaches is consistent (nearly
            // all are), triangulated beforehand. The selection below is still the one of taking
            // them one by one: it uses these where it reaches them and triangulates any other
            // it reaches (one whose centres an inconsistent one left free).
            let mut ahead_slot = Vec::new();
            let mut ahead = Vec::new();
            if parallel && candidates.triangulated.is_empty() {
                let mut taken = used.clone();
                let picks: Vec<usize> = (0..n)
                    .filter(|&id| {
                        let chosen = candidates.views(id);
                        let pick = eligible(chosen, &taken);
                        if pick {
                            for &(c, k) in chosen {
                                taken[c][k] = true;
                            }
                        }
                        pick
                    })
                    .collect();
                ahead = parallel_map(true, picks.len(), |k| Some(triangulated_consistent(picks[k])));
                ahead_slot = vec![usize::MAX; n];
                for (k, &id) in picks.iter().enumerate() {
                    ahead_slot[id] = k;
                }
            }
            for id in 0..n {
                let chosen = candidates.views(id);
                if !eligible(chosen, used) {
                    continue;
                }
                let triangulated = match (candidates.triangulated.get(id), ahead_slot.get(id)) {
                    (Some(t), _) => Some(*t),
                    (None, Some(&k)) if k != usize::MAX => ahead[k].take().flatten(),
                    (None, _) => triangulated_consistent(id),
                };
                if let Some(t) = triangulated {
                    for &(c, k) in chosen {
                        used[c][k] = true;
                    }
                    points.push(Point { triangulated: t, views: chosen.to_vec(), prediction: None });
                }
            }
        };
        let candidates = Candidates::in_order(std::slice::from_ref(&candidates), parallel);
        match &graph {
            Some(graph) => {
                for size in (opts.min_views.max(3)..=n_cams).rev() {
                    for scores in self.score_rounds(blobs.is_some()) {
                        let cliques = Self::cliques(graph, &used, size, blobs, scores, false, parallel);
                        Candidates::take_in_order(&cliques, &mut used, parallel, |candidates, used| {
                            select(candidates, false, used, &mut points);
                        });
                    }
                }
            }
            None => select(&candidates, false, &mut used, &mut points),
        }
        for pi in deferred {
            let chosen = self.near_prediction(&predictions[pi].position, &grids, &used);
            depends.clear();
            if let Some(point) = self
                .accept(
                    &chosen,
                    &[],
                    Start::Near(predictions[pi].position),
                    Some(pi),
                    centres,
                    &grids,
                    &used,
                    &mut depends,
                )
                .filter(|p| (p.triangulated.position - predictions[pi].position).norm() <= predictions[pi].gate)
                && point.views.len() >= opts.min_views
                && !point.views.iter().any(|&(c, k)| used[c][k])
            {
                for &(c, k) in &point.views {
                    used[c][k] = true;
                }
                points.push(point);
            }
        }
        match &graph {
            Some(_) if opts.min_views > 2 => {}
            Some(graph) => {
                // One round: the unambiguous pairs are too few for a second to save anything.
                let cliques = Self::cliques(graph, &used, 2, blobs, ScoreRange::ALL, true, parallel);
                Candidates::take_in_order(&cliques, &mut used, parallel, |candidates, used| {
                    select(candidates, true, used, &mut points);
                });
            }
            None => select(&candidates, true, &mut used, &mut points),
        }
        if n_cams >= CONTRADICTING_CAMERAS {
            drop_duplicates(&mut points);
            self.drop_contradicted(&mut points, centres, &grids);
            drop_off_the_noise(&mut points);
        }
        // A point re-chosen with fewer views than its candidate (every step above takes none
        // of fewer) is no point of this rig.
        points.retain(|p| p.views.len() >= opts.min_views);
        points
    }

    /// The rounds of the clique search ([`ScoreRange`]): the scores up to
    /// [`Matcher::first_round`] of the tolerance, then the rest. Real particles' scores
    /// gather low in the band, ghosts' spread across it (test_cavity: −13 % of the search's
    /// instructions with the split at a quarter of its 16.7 px band, a fifth or a third
    /// 0.4–2 % more; the same points wherever it lies). Ranked by the blobs (`by_blobs`) the
    /// score is no distance a round can bound: one round.
    fn score_rounds(&self, by_blobs: bool) -> Vec<ScoreRange> {
        match self.first_round {
            Some(fraction) if !by_blobs => {
                let split = fraction * self.options.epipolar_tol_px;
                vec![ScoreRange { lo: f64::NEG_INFINITY, hi: split }, ScoreRange { lo: split, hi: f64::INFINITY }]
            }
            _ => vec![ScoreRange::ALL],
        }
    }

    /// Many cameras: drops the points of few views (at most [`FEW_VIEWS`]) that more of the
    /// other cameras contradict than see them. A camera contradicts a point when no centre
    /// lies within the tolerance of its projection but a centre of another point lies within
    /// [`CONTRADICTION_PX`] or [`CONTRADICTION_M`] of it: the cameras that image two close
    /// markers (a hand's) apart contradict the point their merged blobs in other cameras make
    /// between them. A marker hidden from most cameras is contradicted only where another
    /// marker's image happens to be that close.
    ///
    /// A point of at most [`STRADDLED_VIEWS`] views is dropped as well when two or more of the
    /// other cameras see it straddled: no centre at its projection, but two centres (within
    /// [`CONTRADICTION_PX`] or [`STRADDLE_M`]) whose midpoint is, within the tolerance. That is
    /// what the two markers of a merged blob look like where they are imaged apart, from any
    /// side, however many cameras see the blob; a real marker hidden between two others in
    /// two cameras at once, each pair symmetric about it to the tolerance, is rare. The
    /// straddled points go first, and their centres contradict no other point: the two
    /// markers, seen apart by few cameras, are not dropped for the cameras that merged them.
    fn drop_contradicted(&self, points: &mut Vec<Point>, centres: &[Vec<Vector2<f64>>], grids: &[Grid]) {
        let cams = self.rig.cameras;
        let tol = self.options.reprojection_tol_px;
        // Each camera (not among the point's views, seeing its position) with its projection
        // and the two radii there: CONTRADICTION_M's and STRADDLE_M's, px.
        let other_cameras = |p: &Point| -> Vec<(usize, Vector2<f64>, f64, f64)> {
            let position = p.triangulated.position;
            (0..grids.len())
                .filter(|&c| !p.views.iter().any(|v| v.0 == c))
                .filter_map(|c| {
                    let q = self.seen_by(c)(&position).filter(|q| cams[c].contains(q))?;
                    let depth = cams[c].exterior.to_camera(&position).z;
                    let at_depth = |m: f64| {
                        if depth > 0.0 {
                            CONTRADICTION_PX.max(cams[c].interior.fx * m / depth)
                        } else {
                            CONTRADICTION_PX
                        }
                    };
                    Some((c, q, at_depth(CONTRADICTION_M), at_depth(STRADDLE_M)))
                })
                .collect()
        };
        // Fills `out` with the centres within `reach` of `q` (index, offset from `q`); false
        // when one lies within the tolerance (the camera sees the point).
        let near = |c: usize, q: Vector2<f64>, reach: f64, out: &mut Vec<(usize, Vector2<f64>)>| {
            out.clear();
            for k in grids[c].rows_in_box(q.add_scalar(-reach), q.add_scalar(reach)).flatten().copied() {
                let offset = centres[c][k] - q;
                if offset.norm() <= tol {
                    return false;
                }
                if offset.norm() <= reach {
                    out.push((k, offset));
                }
            }
            true
        };
        let mut found = Vec::new();
        // The other cameras of each point of few views, projected once for both tests.
        let seen_from: Vec<_> =
            points.iter().map(|p| if p.views.len() <= FEW_VIEWS { other_cameras(p) } else { Vec::new() }).collect();
        // First the straddled points: their centres are the merged images of two markers, which
        // contradict nothing.
        let straddled: Vec<bool> = points
            .iter()
            .zip(&seen_from)
            .map(|(p, cameras)| {
                p.views.len() <= STRADDLED_VIEWS
                    && cameras
                        .iter()
                        .filter(|&&(c, q, _, straddle)| {
                            near(c, q, straddle, &mut found)
                                && found
                                    .iter()
                                    .enumerate()
                                    .any(|(i, (_, u))| found[i + 1..].iter().any(|(_, v)| (u + v).norm() <= 2.0 * tol))
                        })
                        .nth(1)
                        .is_some()
            })
            .collect();
        let mut owner: Vec<Vec<usize>> = centres.iter().map(|c| vec![usize::MAX; c.len()]).collect();
        for (pi, p) in points.iter().enumerate().filter(|&(pi, _)| !straddled[pi]) {
            for &(c, k) in &p.views {
                owner[c][k] = pi;
            }
        }
        let keep: Vec<bool> = points
            .iter()
            .enumerate()
            .map(|(pi, p)| {
                if straddled[pi] {
                    return false;
                }
                if p.views.len() > FEW_VIEWS {
                    return true;
                }
                let against = seen_from[pi]
                    .iter()
                    .filter(|&&(c, q, radius, _)| {
                        near(c, q, radius, &mut found)
                            && found.iter().any(|&(k, _)| owner[c][k] != usize::MAX && owner[c][k] != pi)
                    })
                    .count();
                against <= p.views.len()
            })
            .collect();
        let mut keep = keep.into_iter();
        points.retain(|_| keep.next().unwrap_or(true));
    }

    /// Triangulates the chosen views and keeps the point if every view agrees; views that
    /// disagree are dropped once (the rest re-triangulated). `depends` hears of every centre
    /// the result depends on being unused (those re-chosen by the reprojection): with more
    /// centres used the result is the same unless one of those is.
    #[allow(clippy::too_many_arguments)]
    fn accept(
        &self,
        chosen: &[(usize, usize)],
        alone: &[Alone],
        start: Start<'_>,
        prediction: Option<usize>,
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        depends: &mut Vec<(usize, usize)>,
    ) -> Option<Point> {
        if chosen.len() < 2 {
            return None;
        }
        let options = &self.options.triangulation;
        let mut reprojected = Vec::with_capacity(chosen.len());
        let t = match start {
            Start::Near(x) => {
                triangulate_near(&self.rig, &observed(chosen, centres), x, options, Some(&mut reprojected))
            }
            Start::Linear(views) => {
                let all: Vec<View> = chosen.iter().filter_map(|&(c, k)| views[c][k]).collect();
                triangulate_reprojecting(&self.rig, &all, options, Some(&mut reprojected))
            }
        }
        .ok()?;
        // With three or more views the point is better known than the prediction was: in
        // each camera take the unused centre nearest to its reprojection (two close marker
        // images are told apart by the other cameras).
        if chosen.len() >= 3 {
            let mut chosen = chosen.to_vec();
            let mut changed = false;
            let aligned = reprojected.len() == chosen.len();
            let (tol, gate) = (self.options.reprojection_tol_px, self.options.prediction_gate_px);
            for (i, (c, k)) in chosen.iter_mut().enumerate() {
                let q = if aligned { Some(reprojected[i]) } else { self.rig.cameras[*c].project(&t.position) };
                let Some(q) = q else { continue };
                let best = match alone.get(i).copied().flatten() {
                    // The tolerance about the reprojection lies inside the prediction's gate,
                    // where this centre was the only one unused: no grid search is needed.
                    Some(at) if (q - at).norm() + tol <= gate => {
                        (!used[*c][*k] && (centres[*c][*k] - q).norm_squared() < tol * tol).then_some(*k)
                    }
                    _ => grids[*c].nearest_unused(&used[*c], &q, tol),
                };
                if let Some(best) = best {
                    depends.push((*c, best));
                    if best != *k {
                        *k = best;
                        changed = true;
                    }
                }
            }
            if changed {
                chosen.sort_unstable();
                chosen.dedup();
                return self.accept_views(&chosen, prediction, centres, Err(t.position));
            }
        }
        self.accept_views(chosen, prediction, centres, Ok(t))
    }

    /// The second half of [`Matcher::accept`]: triangulate from near the point (unless it is
    /// given as these views' `Ok`), check, drop the worst view once.
    fn accept_views(
        &self,
        chosen: &[(usize, usize)],
        prediction: Option<usize>,
        centres: &[Vec<Vector2<f64>>],
        triangulated: Result<Triangulated, Vec3>,
    ) -> Option<Point> {
        if chosen.len() < 2 {
            return None;
        }
        let options = &self.options.triangulation;
        let t = match triangulated {
            Ok(t) => t,
            Err(near) => triangulate_near(&self.rig, &observed(chosen, centres), near, options, None).ok()?,
        };
        if self.consistent(&t) {
            return Some(Point { triangulated: t, views: chosen.to_vec(), prediction });
        }
        // Drop the worst view and try again (a wrong nearest centre in one camera).
        let worst = observed(chosen, centres)
            .iter()
            .enumerate()
            .map(|(i, (c, pixel))| {
                (i, self.rig.cameras[*c].project(&t.position).map_or(f64::INFINITY, |q| (q - pixel).norm()))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))?
            .0;
        let kept: Vec<(usize, usize)> =
            chosen.iter().enumerate().filter(|(i, _)| *i != worst).map(|(_, v)| *v).collect();
        if kept.len() < 2 {
            return None;
        }
        let t = triangulate_near(&self.rig, &observed(&kept, centres), t.position, options, None).ok()?;
        self.consistent(&t).then_some(Point { triangulated: t, views: kept, prediction })
    }

    /// Every view reprojects within tolerance. Two views check each other only through one
    /// degree of freedom (the epipolar distance), so they get half the tolerance. With
    /// straight rays the point lies in the observed volume, where one is given.
    fn consistent(&self, t: &Triangulated) -> bool {
        let tol = if t.views == 2 { 0.5 * self.options.reprojection_tol_px } else { self.options.reprojection_tol_px };
        let inside = match (&self.options.volume, self.refractive) {
            (Some([lo, hi]), false) => (0..3).all(|k| t.position[k] >= lo[k] && t.position[k] <= hi[k]),
            _ => true,
        };
        t.worst_px <= tol && inside
    }
}

/// Where [`Matcher::accept`]'s Gauss–Newton starts: near the point (a prediction), or from
/// eq. 7 on the undistorted views.
#[derive(Clone, Copy)]
enum Start<'v> {
    Near(Vec3),
    Linear(&'v [Vec<Option<View>>]),
}

/// The chosen centres as Gauss–Newton sees them: `(camera, observed pixel)`.
fn observed(chosen: &[(usize, usize)], centres: &[Vec<Vector2<f64>>]) -> Vec<(usize, Vector2<f64>)> {
    chosen.iter().map(|&(c, k)| (c, centres[c][k])).collect()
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

/// Many cameras: of two points nearer than [`DUPLICATE_M`] keeps the one of more views (then
/// the lower RMS, then the earlier). Centres a point took from a marker but did not
/// reproject within the tolerance (biased by a neighbour's or an edge's light) are left
/// over and make a second point on the marker: 0.2 % of a 40-camera studio's points, a
/// median 0.6 mm from the first.
fn drop_duplicates(points: &mut Vec<Point>) {
    // `Less` when `a` is kept over `b`.
    let rank = |a: &Point, b: &Point| {
        b.views.len().cmp(&a.views.len()).then(a.triangulated.rms_px.total_cmp(&b.triangulated.rms_px))
    };
    // Along x, each point against those within the distance there.
    let mut by_x: Vec<usize> = (0..points.len()).collect();
    by_x.sort_unstable_by(|&a, &b| points[a].triangulated.position.x.total_cmp(&points[b].triangulated.position.x));
    let mut dropped = vec![false; points.len()];
    for (k, &i) in by_x.iter().enumerate() {
        let pi = &points[i].triangulated.position;
        for &j in &by_x[k + 1..] {
            let pj = &points[j].triangulated.position;
            if pj.x - pi.x > DUPLICATE_M {
                break;
            }
            if (pj - pi).norm() < DUPLICATE_M {
                let weaker = match rank(&points[i], &points[j]) {
                    std::cmp::Ordering::Less => j,
                    std::cmp::Ordering::Greater => i,
                    std::cmp::Ordering::Equal => i.max(j),
                };
                dropped[weaker] = true;
            }
        }
    }
    let mut dropped = dropped.into_iter();
    points.retain(|_| !dropped.next().unwrap_or(false));
}

/// Drops the two-view points whose worst reprojection error is more than
/// [`TWO_VIEW_NOISE_RATIO`] times the frame's noise, measured as the median reprojection RMS
/// of its points of four or more views (when it has [`NOISE_SAMPLE`] of them). The tolerance
/// is set for the worst calibration a user may bring; the frame's own points show what this
/// one leaves. Two views check each other through one degree of freedom only, so a chance
/// intersection of two other markers' rays within the tolerance passes the tolerance, but
/// rarely within a few times the real noise.
fn drop_off_the_noise(points: &mut Vec<Point>) {
    let mut rms: Vec<f64> = points.iter().filter(|p| p.views.len() >= 4).map(|p| p.triangulated.rms_px).collect();
    if rms.len() < NOISE_SAMPLE {
        return;
    }
    let middle = rms.len() / 2;
    let (_, median, _) = rms.select_nth_unstable_by(middle, f64::total_cmp);
    let gate = TWO_VIEW_NOISE_RATIO * *median;
    points.retain(|p| p.views.len() != 2 || p.triangulated.worst_px <= gate);
}
