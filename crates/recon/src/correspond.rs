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

use nalgebra::{Matrix3, Vector2, Vector3};
use primas_calib::{Camera, Vec3};

use crate::triangulate::{
    Rig, TriangulateOptions, Triangulated, View, triangulate, triangulate_near, triangulate_reprojecting,
};

/// Views from which a straight-ray point is taken as soon as it is found (see
/// [`Matcher::sure_points`]).
const SURE_VIEWS: usize = 5;

/// Centres in a frame from which its search uses [`CorrespondOptions::threads`].
pub const PARALLEL_CENTRES: usize = 1_000;

/// A prediction's point tried on a thread, with the centres it depends on being unused (see
/// [`Matcher::accept`]).
type Try = (Option<Point>, Vec<(usize, usize)>);

/// Parallel tries of predictions' points taken again (the tests check that path is taken).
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
    /// The tolerances of the search.
    pub options: CorrespondOptions,
}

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
        Matcher { rig, fundamental, pool, pairs_by_angle, refractive, options }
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
        let graph = if refractive {
            let rays: Vec<Vec<Option<(Vec3, Vec3)>>> =
                parallel_map(parallel, n_cams, |c| views[c].iter().map(|v| v.and_then(|v| v.ray(&cams[c]))).collect());
            let graph = self.epipolar_graph(&used, centres, &grids, &rays, parallel);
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
            None => self.extended_pairs(&views, &used, centres, &grids, &found, &mut |a, i, b, j| {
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
                (chosen.len() == 2) == two_view && unambiguous(chosen) && !chosen.iter().any(|&(c, k)| used[c][k])
            };
            // Candidates scored by epipolar distances are triangulated only when reached.
            let triangulated_consistent = |id: usize| {
                let all: Vec<View> = candidates.views(id).iter().filter_map(|&(c, k)| views[c][k]).collect();
                triangulate(&self.rig, &all, &opts.triangulation).ok().filter(|t| self.consistent(t))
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
                for size in (3..=n_cams).rev() {
                    let candidates =
                        Candidates::in_order(&Self::cliques(graph, &used, size, blobs, parallel), parallel);
                    select(&candidates, false, &mut used, &mut points);
                }
            }
            None => select(&candidates, false, &mut used, &mut points),
        }
        for pi in deferred {
            let chosen = self.near_prediction(&predictions[pi].position, centres, &grids, &used);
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
                && !point.views.iter().any(|&(c, k)| used[c][k])
            {
                for &(c, k) in &point.views {
                    used[c][k] = true;
                }
                points.push(point);
            }
        }
        match &graph {
            Some(graph) => {
                let candidates = Candidates::in_order(&Self::cliques(graph, &used, 2, blobs, parallel), parallel);
                select(&candidates, true, &mut used, &mut points);
            }
            None => select(&candidates, true, &mut used, &mut points),
        }
        if n_cams >= CONTRADICTING_CAMERAS {
            drop_duplicates(&mut points);
            self.drop_contradicted(&mut points, centres, &grids);
            drop_off_the_noise(&mut points);
        }
        points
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
                    let q = cams[c].project(&position).filter(|q| cams[c].contains(q))?;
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
            for k in grids[c].in_box(q.add_scalar(-reach), q.add_scalar(reach)) {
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

    /// Straight rays, many cameras: the points seen by [`SURE_VIEWS`] or more cameras, taken
    /// as they are found. Camera pair by camera pair (those nearest to right angles first),
    /// each epipolar pair of centres still unused is triangulated and extended to the other
    /// cameras; a point with that many consistent views is no ghost (it would take as many
    /// chance coincidences within the tolerance), so it takes its centres at once, after
    /// growing by any view its better-known position now reaches. The later pairs find most
    /// centres taken: the search costs about one extension a marker instead of one for every
    /// pair of cameras that sees it (cameras² × markers).
    fn sure_points(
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
                let extended = self.extend_pair(views, centres, grids, used, (a, i), (b, j));
                found.extensions.insert((a, i, b, j), extended.clone());
                let Some(mut chosen) = extended else {
                    continue;
                };
                if chosen.len() < SURE_VIEWS {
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
                if point.views.len() < SURE_VIEWS {
                    continue;
                }
                let point = self.grow(views, centres, grids, used, point);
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
    fn extend_pair(
        &self,
        views: &[Vec<Option<View>>],
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        (a, i): (usize, usize),
        (b, j): (usize, usize),
    ) -> Option<Vec<(usize, usize)>> {
        let two = triangulate(&self.rig, &[views[a][i]?, views[b][j]?], &self.options.triangulation).ok()?;
        let mut chosen = vec![(a, i), (b, j)];
        self.add_reached(&two.position, centres, grids, used, &mut chosen);
        Some(chosen)
    }

    /// Adds to `chosen` the unused centre nearest to `position`'s reprojection, within
    /// tolerance, of every camera that has no view in it yet.
    fn add_reached(
        &self,
        position: &Vec3,
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        chosen: &mut Vec<(usize, usize)>,
    ) {
        let before = chosen.len();
        for c in 0..grids.len() {
            if chosen[..before].iter().any(|&(have, _)| have == c) {
                continue;
            }
            let Some(q) = self.rig.cameras[c].project(position) else { continue };
            if let Some(k) = grids[c].nearest_unused(&centres[c], &used[c], &q, self.options.reprojection_tol_px) {
                chosen.push((c, k));
            }
        }
    }

    /// `point` with the unused centre nearest to its reprojection within tolerance in every
    /// camera that has none of its views yet, re-triangulated (kept only if consistent), until
    /// no camera is added or twice.
    fn grow(
        &self,
        views: &[Vec<Option<View>>],
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        mut point: Point,
    ) -> Point {
        for _ in 0..2 {
            let mut chosen = point.views.clone();
            self.add_reached(&point.triangulated.position, centres, grids, used, &mut chosen);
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
    fn extended_pairs(
        &self,
        views: &[Vec<Option<View>>],
        used: &[Vec<bool>],
        centres: &[Vec<Vector2<f64>>],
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
                        None => self.extend_pair(views, centres, grids, used, (a, i), (b, j)),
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
    fn epipolar_pairs(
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

    /// Through refractive windows: every camera pair's unused centres within the epipolar
    /// tolerance of each other, found along the epipolar curves of the lower camera's rays
    /// (`rays`: each view's ray in the object medium).
    fn epipolar_graph(
        &self,
        used: &[Vec<bool>],
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        rays: &[Vec<Option<(Vec3, Vec3)>>],
        parallel: bool,
    ) -> EpipolarGraph {
        let cams = self.rig.cameras;
        let n_cams = used.len();
        let tol = self.options.epipolar_tol_px;
        let counts: Vec<usize> = used.iter().map(Vec::len).collect();
        let camera_pairs: Vec<(usize, usize)> =
            (0..n_cams).flat_map(|a| (a + 1..n_cams).map(move |b| (a, b))).collect();
        // Each pair on its own (on the threads when parallel): camera a's rays in order, each
        // one's partners by index, already the adjacency of (a, b); (b, a) is its transpose.
        let forward = parallel_map(parallel, camera_pairs.len(), |p| {
            let (a, b) = camera_pairs[p];
            let mut adjacency = Adjacency::empty(counts[a]);
            let mut near = Vec::new();
            for (i, ray) in rays[a].iter().enumerate() {
                if let Some(ray) = ray.filter(|_| !used[a][i])
                    && let Some(curve) = self.epipolar_curve(&cams[a], &ray, &cams[b])
                {
                    near.clear();
                    for segment in curve.windows(2) {
                        grids[b].near_segment(&segment[0], &segment[1], tol, &centres[b], &used[b], &mut near);
                    }
                    // A centre near two segments keeps its smaller distance.
                    near.sort_unstable_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
                    near.dedup_by_key(|p| p.0);
                    adjacency.members.extend(near.iter().filter(|&&(j, _)| rays[b][j].is_some()));
                }
                adjacency.starts[i + 1] = adjacency.members.len();
            }
            adjacency
        });
        let mut pairs: Vec<Vec<Adjacency>> =
            counts.iter().map(|&n| (0..n_cams).map(|_| Adjacency::empty(n)).collect()).collect();
        for ((a, b), adjacency) in camera_pairs.into_iter().zip(forward) {
            pairs[b][a] = adjacency.transpose(counts[b]);
            pairs[a][b] = adjacency;
        }
        EpipolarGraph { counts, pairs }
    }

    /// Candidates through refractive windows, as OpenPTV forms them: every set of `size`
    /// unused centres, at most one per camera, that are pairwise epipolar partners (a clique
    /// of the graph). Each is scored by the RMS of its pairs' epipolar distances, px (with
    /// `blobs`, as OpenPTV scores them: [`Neighbourhood::cliques`]): dense particle images
    /// make tens of ghost cliques for every particle, and triangulating each through the
    /// windows would cost more than all the rest of the search.
    fn cliques(
        graph: &EpipolarGraph,
        used: &[Vec<bool>],
        size: usize,
        blobs: Option<&[Vec<Blob>]>,
        parallel: bool,
    ) -> Vec<Candidates> {
        // Each set is met once, from its lowest camera; the starting centres in order, in
        // blocks (on the threads when parallel; small, for the threads' balance), each block's
        // candidates in order.
        let starts: Vec<(usize, usize)> = used
            .iter()
            .enumerate()
            .take(graph.counts.len().saturating_sub(size) + 1)
            .flat_map(|(a, used_a)| (0..graph.counts[a]).filter(|&i| !used_a[i]).map(move |i| (a, i)))
            .collect();
        let block_len = if parallel { 64 } else { starts.len().max(1) };
        parallel_map(parallel, starts.len().div_ceil(block_len), |k| {
            let block = &starts[k * block_len..((k + 1) * block_len).min(starts.len())];
            // Dense particle images make about sixteen ghost cliques for every centre a clique
            // can start from (test_cavity: 24,000 of four views for 1,500 particles): reserved
            // at once instead of grown by doubling, whose copies were a tenth of the search.
            let mut out = Candidates::with_capacity(16 * block.len(), size);
            let mut around = Neighbourhood::default();
            for &(a, i) in block {
                if around.gather(graph, used, a, i, size) {
                    around.cliques(size, blobs, &mut out);
                }
            }
            out
        })
    }

    /// The epipolar curve of a view of camera `a` in camera `b`'s observed pixels: the ray in
    /// the object medium, clipped to the observed volume, projected at points chosen so that
    /// the polyline stays within a tenth of the epipolar tolerance of the curve (refraction
    /// bends the line; OpenPTV takes its two ends as straight).
    fn epipolar_curve(&self, a: &Camera, ray: &(Vec3, Vec3), b: &Camera) -> Option<Vec<Vector2<f64>>> {
        const MAX_DEPTH: u32 = 4;
        let (origin, direction) = ray;
        let (near, far) = match &self.options.volume {
            Some([lo, hi]) => clip_to_box(origin, direction, lo, hi)?,
            None => (0.0, 2.0 * a.exterior.centre().norm()),
        };
        let at = |t: f64| b.project(&(origin + direction * t));
        let sag = 0.1 * self.options.epipolar_tol_px;
        let (Some(first), Some(last)) = (at(near), at(far)) else {
            // Part of the ray is behind camera b or its window: the part it sees, sampled.
            let samples = 1 << MAX_DEPTH;
            let curve: Vec<Vector2<f64>> =
                (0..=samples).filter_map(|k| at(near + (far - near) * f64::from(k) / f64::from(samples))).collect();
            return (curve.len() >= 2).then_some(curve);
        };
        let mut curve = vec![first];
        // Depth-first subdivision of [t0, t1] until the midpoint lies on the chord.
        let mut stack = vec![(near, first, far, last, 0u32)];
        while let Some((t0, q0, t1, q1, depth)) = stack.pop() {
            let tm = 0.5 * (t0 + t1);
            let Some(qm) = at(tm) else {
                curve.push(q1);
                continue;
            };
            let chord = q1 - q0;
            let off = if chord.norm() > 0.0 { (qm - q0).perp(&chord).abs() / chord.norm() } else { (qm - q0).norm() };
            if off <= sag || depth >= MAX_DEPTH {
                curve.push(q1);
            } else {
                // The near half first (the stack is last in, first out).
                stack.push((tm, qm, t1, q1, depth + 1));
                stack.push((t0, q0, tm, qm, depth + 1));
            }
        }
        Some(curve)
    }

    /// For every prediction, the centre it gets in each camera: per camera an optimal
    /// assignment of projected predictions to unused centres within the gate, solved on the
    /// small connected groups of the gate graph (mostly one prediction and one centre).
    fn assign_predictions(
        &self,
        predictions: &[Prediction],
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        parallel: bool,
    ) -> Claimed {
        let per_camera =
            parallel_map(parallel, grids.len(), |c| self.assign_in_camera(predictions, c, centres, grids, used));
        // Each prediction's views in one list, by prediction then camera.
        let mut starts = vec![0usize; predictions.len() + 1];
        for &(pi, _, _) in per_camera.iter().flatten() {
            starts[pi + 1] += 1;
        }
        for pi in 0..predictions.len() {
            starts[pi + 1] += starts[pi];
        }
        let total = starts[predictions.len()];
        let (mut views, mut alone) = (vec![(0, 0); total], vec![None; total]);
        let mut next = starts.clone();
        for (c, assigned) in per_camera.into_iter().enumerate() {
            for (pi, k, at) in assigned {
                views[next[pi]] = (c, k);
                alone[next[pi]] = at;
                next[pi] += 1;
            }
        }
        Claimed { starts, views, alone }
    }

    /// [`Matcher::assign_predictions`] in camera `c`: `(prediction, centre, alone)` where
    /// `alone` is the prediction's projection when that centre was the only unused one
    /// within its gate.
    fn assign_in_camera(
        &self,
        predictions: &[Prediction],
        c: usize,
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
    ) -> Vec<(usize, usize, Alone)> {
        let gate = self.options.prediction_gate_px;
        let gate2 = gate * gate;
        let np = predictions.len();
        let mut out = Vec::with_capacity(centres[c].len().min(np));
        // Edges of the gate graph: (prediction, centre, squared distance, projection).
        let mut edges = Vec::with_capacity(centres[c].len().min(np) + 16);
        for (pi, p) in predictions.iter().enumerate() {
            let Some(q) = self.rig.cameras[c].project(&p.position) else { continue };
            for k in grids[c].in_box(q.add_scalar(-gate), q.add_scalar(gate)) {
                let d2 = (centres[c][k] - q).norm_squared();
                if !used[c][k] && d2 <= gate2 {
                    edges.push((pi, k, d2, q));
                }
            }
        }
        // Edges of degree one at both ends are groups of their own (most of them).
        let mut degree = vec![0u32; np + centres[c].len()];
        for &(pi, k, _, _) in &edges {
            degree[pi] += 1;
            degree[np + k] += 1;
        }
        let alone = |pi: usize, q: Vector2<f64>| (degree[pi] == 1).then_some(q);
        // The others: connected groups by union–find over predictions (0..P) and centres
        // (P..P+K), each assigned optimally.
        let mut parent: Vec<usize> = (0..np + centres[c].len()).collect();
        let mut shared = false;
        for &(pi, k, _, q) in &edges {
            if degree[pi] == 1 && degree[np + k] == 1 {
                out.push((pi, k, Some(q)));
            } else {
                let (a, b) = (root(&mut parent, pi), root(&mut parent, np + k));
                parent[a] = b;
                shared = true;
            }
        }
        if !shared {
            return out;
        }
        // The shared edges by group (their root), each group assigned optimally.
        let mut grouped: Vec<(usize, GateEdge)> = edges
            .iter()
            .filter(|e| degree[e.0] > 1 || degree[np + e.1] > 1)
            .map(|&e| (root(&mut parent, e.0), e))
            .collect();
        grouped.sort_unstable_by_key(|&(r, (pi, k, _, _))| (r, pi, k));
        let (mut preds, mut cents, mut cost) = (Vec::new(), Vec::new(), Vec::new());
        let (mut assigner, mut pairs) = (crate::assign::Assigner::default(), Vec::new());
        for group in grouped.chunk_by(|a, b| a.0 == b.0) {
            preds.clear();
            preds.extend(group.iter().map(|e| e.1.0));
            cents.clear();
            cents.extend(group.iter().map(|e| e.1.1));
            preds.dedup();
            cents.sort_unstable();
            cents.dedup();
            cost.clear();
            cost.resize(preds.len() * cents.len(), f64::INFINITY);
            for &(_, (pi, k, d2, _)) in group {
                let (r, col) = (preds.binary_search(&pi).unwrap_or(0), cents.binary_search(&k).unwrap_or(0));
                cost[r * cents.len() + col] = d2;
            }
            pairs.clear();
            assigner.solve(&cost, preds.len(), cents.len(), gate2 * (1.0 + 1e-9), &mut pairs);
            for &(r, col) in &pairs {
                let (pi, k) = (preds[r], cents[col]);
                // The prediction's projection, from any of its edges.
                let q = group.iter().find(|e| e.1.0 == pi).map_or_else(Vector2::zeros, |e| e.1.3);
                out.push((pi, k, alone(pi, q)));
            }
        }
        out
    }

    /// The nearest unused centre to a prediction's projection in each camera, within the gate.
    fn near_prediction(
        &self,
        pred: &Vec3,
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
    ) -> Vec<(usize, usize)> {
        let gate = self.options.prediction_gate_px;
        (0..grids.len())
            .filter_map(|c| {
                let q = self.rig.cameras[c].project(pred)?;
                grids[c].nearest_unused(&centres[c], &used[c], &q, gate).map(|k| (c, k))
            })
            .collect()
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
                    _ => grids[*c].nearest_unused(&centres[*c], &used[*c], &q, tol),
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
        let all = observed(chosen, centres);
        let t = match triangulated {
            Ok(t) => t,
            Err(near) => triangulate_near(&self.rig, &all, near, options, None).ok()?,
        };
        if self.consistent(&t) {
            return Some(Point { triangulated: t, views: chosen.to_vec(), prediction });
        }
        // Drop the worst view and try again (a wrong nearest centre in one camera).
        let worst = all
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

/// The centres the predictions claimed, by prediction: `views[starts[p]..starts[p + 1]]`,
/// and for each the prediction's projection when it was the only unused centre within the
/// gate (so that [`Matcher::accept`] need not search again near it).
struct Claimed {
    starts: Vec<usize>,
    views: Vec<(usize, usize)>,
    alone: Vec<Alone>,
}

/// A prediction's projection where it was alone with its centre (see [`Claimed`]).
type Alone = Option<Vector2<f64>>;

/// An edge of a camera's gate graph: (prediction, centre, squared distance, projection).
type GateEdge = (usize, usize, f64, Vector2<f64>);

impl Claimed {
    fn of(&self, prediction: usize) -> (&[(usize, usize)], &[Alone]) {
        let range = self.starts[prediction]..self.starts[prediction + 1];
        (&self.views[range.clone()], &self.alone[range])
    }
}

/// What [`Matcher::sure_points`] made that [`Matcher::extended_pairs`] would make again:
/// each camera pair's epipolar pairs and each pair's extension. The centres no prediction
/// claimed were searched twice. Both stay exact as sure points take centres: the pairs with
/// a centre taken since are left out, and an extension whose centres are all still unused is
/// what extending the pair again would give (a camera's nearest unused centre is still the
/// nearest when others have been taken, and none is found where none was).
#[derive(Default)]
struct Found {
    cameras: usize,
    /// By camera pair `a · cameras + b` (a < b).
    pairs: Vec<Option<Vec<(usize, usize)>>>,
    extensions: std::collections::HashMap<(usize, usize, usize, usize), Extension>,
}

/// A pair's views extended to the cameras its point reaches; `None` when the pair does not
/// triangulate.
type Extension = Option<Vec<(usize, usize)>>;

impl Found {
    fn new(cameras: usize) -> Self {
        Found { cameras, pairs: vec![None; cameras * cameras], ..Found::default() }
    }

    fn pairs(&self, a: usize, b: usize) -> Option<&[(usize, usize)]> {
        self.pairs.get(a * self.cameras + b)?.as_deref()
    }

    /// The pair's extension when it is still what extending it again would give.
    fn extension(&self, a: usize, i: usize, b: usize, j: usize, used: &[Vec<bool>]) -> Option<&Extension> {
        self.extensions
            .get(&(a, i, b, j))
            .filter(|extended| extended.as_ref().is_none_or(|chosen| chosen.iter().all(|&(c, k)| !used[c][k])))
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

/// Each camera's centres not used, ascending.
fn unused_lists(used: &[Vec<bool>]) -> Vec<Vec<usize>> {
    used.iter().map(|u| (0..u.len()).filter(|&k| !u[k]).collect()).collect()
}

fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

/// The nearest centre not yet used within `gate` px of `q` by a full scan (what
/// [`Grid::nearest_unused`] is tested against).
#[cfg(test)]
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

/// The part `[near, far]` of the ray `origin + λ·direction` (λ ≥ 0) inside the box; `None`
/// when it misses. Infinite bounds are allowed.
fn clip_to_box(origin: &Vec3, direction: &Vec3, lo: &Vec3, hi: &Vec3) -> Option<(f64, f64)> {
    let (mut near, mut far) = (0.0_f64, f64::INFINITY);
    for k in 0..3 {
        if direction[k] == 0.0 {
            if origin[k] < lo[k] || origin[k] > hi[k] {
                return None;
            }
            continue;
        }
        let (t1, t2) = ((lo[k] - origin[k]) / direction[k], (hi[k] - origin[k]) / direction[k]);
        near = near.max(t1.min(t2));
        far = far.min(t1.max(t2));
    }
    (near <= far && far.is_finite()).then_some((near, far))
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

/// `x`'s bits as an integer that orders as [`f64::total_cmp`] orders the values.
fn total_order_bits(x: f64) -> u64 {
    let bits = x.to_bits();
    if bits >> 63 == 1 { !bits } else { bits | (1 << 63) }
}

/// The value of [`total_order_bits`]' integer.
fn from_total_order_bits(key: u64) -> f64 {
    f64::from_bits(if key >> 63 == 1 { key & !(1 << 63) } else { !key })
}

/// One frame's candidate points: their views in one buffer, each with a score (lower is
/// better) and, where it was made to score it, its triangulation.
#[derive(Default)]
struct Candidates {
    views: Vec<(usize, usize)>,
    /// `(start in views, number of views, score)`.
    items: Vec<(usize, usize, f64)>,
    /// Per candidate when straight rays triangulate every one; empty through windows.
    triangulated: Vec<Triangulated>,
}

/// Buffers of dropped [`Candidates`] and [`Adjacency`] lists kept for the next frame's: through
/// windows a frame's run to megabytes (test_cavity: 24,000 cliques of four, 38,000 epipolar
/// partners), and memory the allocator returned to the system on each frame came back zeroed
/// by page faults on the next (a quarter of the search's time). Kept for the process, not per
/// thread: the threads' blocks of cliques are dropped on the thread that joins them, and
/// buffers kept there never came back to the threads that fill them.
mod spare {
    use std::sync::Mutex;

    /// At most this many of each kind are kept.
    const KEPT: usize = 32;

    pub(super) struct Spares<T>(Mutex<Vec<T>>);

    impl<T> Spares<T> {
        pub(super) const fn new() -> Self {
            Spares(Mutex::new(Vec::new()))
        }
        pub(super) fn take(&self) -> Option<T> {
            self.0.lock().ok()?.pop()
        }
        pub(super) fn keep(&self, spare: T) {
            if let Ok(mut kept) = self.0.lock()
                && kept.len() < KEPT
            {
                kept.push(spare);
            }
        }
    }

    /// A candidate list's buffers: views, items, triangulations.
    pub(super) type CandidateBuffers = (Vec<(usize, usize)>, Vec<(usize, usize, f64)>, Vec<super::Triangulated>);
    /// An adjacency list's buffers: starts, members.
    pub(super) type AdjacencyBuffers = (Vec<usize>, Vec<(usize, f64)>);

    pub(super) static CANDIDATES: Spares<CandidateBuffers> = Spares::new();
    pub(super) static ADJACENCY: Spares<AdjacencyBuffers> = Spares::new();
}

impl Drop for Candidates {
    fn drop(&mut self) {
        if self.views.capacity() + self.items.capacity() + self.triangulated.capacity() == 0 {
            return;
        }
        let mut buffers =
            (std::mem::take(&mut self.views), std::mem::take(&mut self.items), std::mem::take(&mut self.triangulated));
        buffers.0.clear();
        buffers.1.clear();
        buffers.2.clear();
        spare::CANDIDATES.keep(buffers);
    }
}

impl Drop for Adjacency {
    fn drop(&mut self) {
        let mut buffers = (std::mem::take(&mut self.starts), std::mem::take(&mut self.members));
        buffers.0.clear();
        buffers.1.clear();
        spare::ADJACENCY.keep(buffers);
    }
}

impl Candidates {
    /// Room for `n` candidates of `size` views, in a dropped list's buffers where some are kept.
    fn with_capacity(n: usize, size: usize) -> Self {
        let (mut views, mut items, triangulated) = spare::CANDIDATES.take().unwrap_or_default();
        views.reserve(n * size);
        items.reserve(n);
        Candidates { views, items, triangulated }
    }

    fn push(&mut self, views: &[(usize, usize)], score: f64, triangulated: Option<Triangulated>) {
        self.items.push((self.views.len(), views.len(), score));
        self.views.extend_from_slice(views);
        self.triangulated.extend(triangulated);
    }

    fn views(&self, id: usize) -> &[(usize, usize)] {
        let (start, len, _) = self.items[id];
        &self.views[start..start + len]
    }

    /// The candidates of `blocks` as one list in order of selection: most views first, then
    /// lowest score, then as found (block by block). Sorted as one integer key each (views,
    /// score in `f64::total_cmp`'s order, index): dense particle images make tens of thousands
    /// of candidates a frame, and comparing integers sorts them several times faster than
    /// comparing tuples. Their views are then gathered in that order (on the current rayon
    /// pool's threads when `parallel`), so that the selection, which passes over most of them
    /// once or twice, reads them in sequence: in the order of their scores they lay scattered
    /// over megabytes, each a cache miss.
    fn in_order(blocks: &[Candidates], parallel: bool) -> Candidates {
        use rayon::prelude::*;
        // 16 bits of views (no rig has 65,535 cameras), 64 of score, 48 of the block and the
        // index in it (2⁴⁸ candidates would not fit in memory).
        const ID_BITS: u32 = 48;
        const ID_MASK: u128 = (1 << ID_BITS) - 1;
        /// Candidates a thread gathers at a time.
        const CHUNK: usize = 1024;
        let local_bits = usize::BITS - blocks.iter().map(|b| b.items.len()).max().unwrap_or(0).leading_zeros();
        let local_mask = (1usize << local_bits) - 1;
        debug_assert!((blocks.len() as u128) << local_bits <= ID_MASK + 1, "the blocks' indices fit their bits");
        let mut keys: Vec<u128> = Vec::with_capacity(blocks.iter().map(|b| b.items.len()).sum());
        for (b, block) in blocks.iter().enumerate() {
            keys.extend(block.items.iter().enumerate().map(|(k, &(_, len, score))| {
                let fewer_views = u16::MAX - u16::try_from(len).unwrap_or(u16::MAX);
                (u128::from(fewer_views) << (64 + ID_BITS))
                    | (u128::from(total_order_bits(score)) << ID_BITS)
                    | (((b << local_bits) | k) as u128 & ID_MASK)
            }));
        }
        // A block whose candidates all have the same number of views (a clique search's) has
        // candidate k's at k times that: one cache miss a candidate, not two.
        let uniform: Vec<Option<usize>> = blocks
            .iter()
            .map(|b| b.items.first().map(|i| i.1).filter(|&len| b.items.iter().all(|i| i.1 == len)))
            .collect();
        // The keys are distinct (the indices), so either sort gives the one order.
        if parallel {
            keys.par_sort_unstable();
        } else {
            keys.sort_unstable();
        }
        let locate = |key: u128| {
            let id = (key & ID_MASK) as usize;
            (id >> local_bits, id & local_mask)
        };
        let total_views: usize = blocks.iter().map(|b| b.views.len()).sum();
        let mut out = Candidates::with_capacity(keys.len(), 0);
        out.views.resize(total_views, (0, 0));
        // Each one's views and score are in its key.
        let mut start = 0;
        out.items.extend(keys.iter().map(|&key| {
            let len = usize::from(u16::MAX - (key >> (64 + ID_BITS)) as u16);
            let score = from_total_order_bits((key >> ID_BITS) as u64);
            start += len;
            (start - len, len, score)
        }));
        // The views in chunks of candidates, each filling its own part of the list.
        let mut parts = Vec::with_capacity(keys.len().div_ceil(CHUNK));
        let mut rest = &mut out.views[..];
        for (chunk, items) in keys.chunks(CHUNK).zip(out.items.chunks(CHUNK)) {
            let len = items.iter().map(|&(_, len, _)| len).sum();
            let (part, tail) = std::mem::take(&mut rest).split_at_mut(len);
            parts.push((chunk, part));
            rest = tail;
        }
        let fill = |(chunk, part): (&[u128], &mut [(usize, usize)])| {
            let mut at = 0;
            for &key in chunk {
                let (b, id) = locate(key);
                let views = match uniform[b] {
                    Some(len) => &blocks[b].views[id * len..(id + 1) * len],
                    None => blocks[b].views(id),
                };
                // Element by element: a copy call for each few views cost more than the copy.
                for &view in views {
                    part[at] = view;
                    at += 1;
                }
            }
        };
        if parallel {
            parts.into_par_iter().for_each(fill);
        } else {
            parts.into_iter().for_each(fill);
        }
        // Triangulated with every candidate (straight rays) or with none (through windows).
        if !keys.is_empty() && blocks.iter().all(|b| b.triangulated.len() == b.items.len()) {
            out.triangulated.extend(keys.iter().map(|&key| {
                let (b, id) = locate(key);
                blocks[b].triangulated[id]
            }));
        }
        out
    }
}

/// The epipolar partners of every centre in every other camera: per ordered camera pair
/// `(a, b)`, for each centre of `a` its partners in `b` in ascending order, each with its
/// squared epipolar distance (px²).
struct EpipolarGraph {
    /// Centres per camera.
    counts: Vec<usize>,
    /// `pairs[a][b]`: camera a's centres' partners in camera b.
    pairs: Vec<Vec<Adjacency>>,
}

/// One ordered camera pair's partners: centre i's are `members[starts[i]..starts[i + 1]]`,
/// `(index, squared distance)`.
struct Adjacency {
    starts: Vec<usize>,
    members: Vec<(usize, f64)>,
}

impl Adjacency {
    /// No partners for any of `n` centres.
    fn empty(n: usize) -> Self {
        let (mut starts, members) = spare::ADJACENCY.take().unwrap_or_default();
        starts.resize(n + 1, 0);
        Adjacency { starts, members }
    }

    /// The same pairs seen from the other camera (`n` centres there), each list ascending.
    fn transpose(&self, n: usize) -> Self {
        let mut out = Adjacency::empty(n);
        let Adjacency { starts, members } = &mut out;
        for &(j, _) in &self.members {
            starts[j + 1] += 1;
        }
        for j in 0..n {
            starts[j + 1] += starts[j];
        }
        let mut fill = starts.clone();
        members.resize(self.members.len(), (0, 0.0));
        // Rows in ascending order, so each transposed list comes out ascending.
        for i in 0..self.starts.len() - 1 {
            for &(j, d2) in &self.members[self.starts[i]..self.starts[i + 1]] {
                members[fill[j]] = (i, d2);
                fill[j] += 1;
            }
        }
        out
    }
}

impl EpipolarGraph {
    /// Centre i of camera a's partners in camera b with their squared distances, by index.
    fn partners(&self, a: usize, i: usize, b: usize) -> &[(usize, f64)] {
        let Adjacency { starts, members } = &self.pairs[a][b];
        &members[starts[i]..starts[i + 1]]
    }
}

/// One starting centre's unused epipolar partners in the later cameras, and which of them are
/// partners of which, as bits: the clique search tests a bit where it searched a partner list
/// (test_cavity: twenty cliques of four a start, each of its edges found by a binary search).
#[derive(Default)]
struct Neighbourhood {
    /// The start `(camera, centre)`; the later cameras are `start.0 + 1 + l`, `l` local.
    start: (usize, usize),
    /// Local camera l's members are `members[lists[l]..lists[l + 1]]`, ascending.
    lists: Vec<usize>,
    /// `(camera, centre, squared epipolar distance to the start)`.
    members: Vec<(usize, usize, f64)>,
    /// Per member and later local camera (`member · cameras + l`): where its partner bits
    /// among l's members start in `bits` and its distances to them in `distances`.
    rows: Vec<(usize, usize)>,
    bits: Vec<u64>,
    /// Squared epipolar distances, px², where the bit is set.
    distances: Vec<f64>,
    /// The clique being formed: its member ids after the start.
    picked: Vec<usize>,
    chosen: Vec<(usize, usize)>,
}

impl Neighbourhood {
    /// The neighbourhood of centre i of camera a; `false` when it cannot hold a clique of
    /// `size` (too few later cameras with a partner).
    fn gather(&mut self, graph: &EpipolarGraph, used: &[Vec<bool>], a: usize, i: usize, size: usize) -> bool {
        let n_cams = graph.counts.len();
        let local = n_cams - a - 1;
        self.start = (a, i);
        self.lists.clear();
        self.members.clear();
        self.lists.push(0);
        let mut with_partners = 0;
        for c in a + 1..n_cams {
            let before = self.members.len();
            self.members
                .extend(graph.partners(a, i, c).iter().filter(|&&(j, _)| !used[c][j]).map(|&(j, d2)| (c, j, d2)));
            with_partners += usize::from(self.members.len() > before);
            self.lists.push(self.members.len());
        }
        if with_partners + 1 < size {
            return false;
        }
        self.rows.clear();
        self.rows.resize(self.members.len() * local, (0, 0));
        self.bits.clear();
        self.distances.clear();
        for x in 0..self.members.len() {
            let (b, k, _) = self.members[x];
            for l in b - a..local {
                let c = a + 1 + l;
                let theirs = &self.members[self.lists[l]..self.lists[l + 1]];
                self.rows[x * local + l] = (self.bits.len(), self.distances.len());
                self.bits.resize(self.bits.len() + theirs.len().div_ceil(64), 0);
                self.distances.resize(self.distances.len() + theirs.len(), f64::NAN);
                let (bits, distances) = self.rows[x * local + l];
                // Both lists ascend by centre: merged.
                let mut y = 0;
                for &(j, d2) in graph.partners(b, k, c) {
                    while y < theirs.len() && theirs[y].1 < j {
                        y += 1;
                    }
                    if y == theirs.len() {
                        break;
                    }
                    if theirs[y].1 == j {
                        self.bits[bits + y / 64] |= 1 << (y % 64);
                        self.distances[distances + y] = d2;
                    }
                }
            }
        }
        true
    }

    /// Adds its cliques of `size` to `out`, in the order of taking, camera by camera from the
    /// start's, each partner (ascending) before skipping the camera. Each is scored by the RMS
    /// of its epipolar distances, or with `blobs` by its summed distances over its summed
    /// likeness ([`Blob::likeness`]; OpenPTV's ranking, inverted: lower is better).
    fn cliques(&mut self, size: usize, blobs: Option<&[Vec<Blob>]>, out: &mut Candidates) {
        self.picked.clear();
        self.chosen.clear();
        self.chosen.push(self.start);
        self.extend(size, 0, 0.0, blobs, out);
    }

    /// The squared epipolar distance of the clique's members `u < v` (0: the start; else
    /// `picked[u - 1]`).
    fn edge_distance2(&self, u: usize, v: usize) -> f64 {
        let member = self.picked[v - 1];
        if u == 0 {
            return self.members[member].2;
        }
        let local = self.lists.len() - 1;
        let l = self.members[member].0 - self.start.0 - 1;
        self.distances[self.rows[self.picked[u - 1] * local + l].1 + member - self.lists[l]]
    }

    /// Extends the clique over local cameras `l..`: take a member of camera l that is a partner
    /// of every one picked, or skip camera l. `sum2`: its squared distances so far.
    fn extend(&mut self, size: usize, l: usize, sum2: f64, blobs: Option<&[Vec<Blob>]>, out: &mut Candidates) {
        if self.chosen.len() == size {
            let score = match blobs {
                None => (sum2 / (size * (size - 1) / 2) as f64).sqrt(),
                Some(blobs) => {
                    let (mut distance, mut likeness) = (0.0, 0.0);
                    for v in 1..size {
                        let (c, j) = self.chosen[v];
                        for u in 0..v {
                            let (b, k) = self.chosen[u];
                            distance += self.edge_distance2(u, v).sqrt();
                            likeness += blobs[b][k].likeness(&blobs[c][j]);
                        }
                    }
                    distance / likeness
                }
            };
            out.push(&self.chosen, score, None);
            return;
        }
        let local = self.lists.len() - 1;
        if self.chosen.len() + (local - l) < size {
            return;
        }
        let (first, count) = (self.lists[l], self.lists[l + 1] - self.lists[l]);
        for word in 0..count.div_ceil(64) {
            let tail = count - 64 * word;
            let mut candidates = if tail >= 64 { u64::MAX } else { (1 << tail) - 1 };
            for &p in &self.picked {
                candidates &= self.bits[self.rows[p * local + l].0 + word];
            }
            while candidates != 0 {
                let y = 64 * word + candidates.trailing_zeros() as usize;
                candidates &= candidates - 1;
                let (c, j, d2) = self.members[first + y];
                // Summed in the order of the clique (the start's edge first), as ever.
                let mut added = d2;
                for &p in &self.picked {
                    added += self.distances[self.rows[p * local + l].1 + y];
                }
                self.picked.push(first + y);
                self.chosen.push((c, j));
                self.extend(size, l + 1, sum2 + added, blobs, out);
                self.chosen.pop();
                self.picked.pop();
            }
        }
        self.extend(size, l + 1, sum2, blobs, out);
    }
}

/// One camera's centres bucketed in square cells, for searches near a point or a curve that
/// do not scan every centre. Queries skip used centres and give what a full scan would.
struct Grid {
    origin: Vector2<f64>,
    /// 1 / the cells' size: a cell is found by a product, not a division (the queries run for every
    /// prediction in every camera).
    inv_cell: f64,
    /// The grid's size, `cell · (columns, rows)`.
    extent: Vector2<f64>,
    columns: usize,
    rows: usize,
    /// Centre indices by cell, `starts[c]..starts[c + 1]` in `members`, ascending.
    starts: Vec<usize>,
    members: Vec<usize>,
}

impl Grid {
    /// Cells of about `cell` px (larger when the centres spread far: at most ~4 cells a centre).
    fn new(centres: &[Vector2<f64>], cell: f64) -> Self {
        let finite: Vec<usize> = (0..centres.len()).filter(|&k| centres[k].iter().all(|v| v.is_finite())).collect();
        if finite.is_empty() {
            return Grid {
                origin: Vector2::zeros(),
                inv_cell: 1.0,
                extent: Vector2::zeros(),
                columns: 0,
                rows: 0,
                starts: vec![0],
                members: vec![],
            };
        }
        let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
        for &k in &finite {
            lo = lo.inf(&centres[k]);
            hi = hi.sup(&centres[k]);
        }
        let limit = (4 * finite.len()).max(64) as f64;
        let area = ((hi.x - lo.x) / cell + 1.0) * ((hi.y - lo.y) / cell + 1.0);
        let cell = if area > limit { cell * (area / limit).sqrt() } else { cell };
        let columns = ((hi.x - lo.x) / cell) as usize + 1;
        let rows = ((hi.y - lo.y) / cell) as usize + 1;
        let mut grid = Grid {
            origin: lo,
            inv_cell: 1.0 / cell,
            extent: Vector2::new(cell * columns as f64, cell * rows as f64),
            columns,
            rows,
            starts: vec![0; columns * rows + 1],
            members: vec![],
        };
        let cells: Vec<usize> = finite.iter().map(|&k| grid.cell_of(&centres[k])).collect();
        for &c in &cells {
            grid.starts[c + 1] += 1;
        }
        for c in 1..grid.starts.len() {
            grid.starts[c] += grid.starts[c - 1];
        }
        let mut next = grid.starts.clone();
        grid.members = vec![0; finite.len()];
        for (&k, &c) in finite.iter().zip(&cells) {
            grid.members[next[c]] = k;
            next[c] += 1;
        }
        grid
    }

    fn cell_of(&self, p: &Vector2<f64>) -> usize {
        let x = (((p.x - self.origin.x) * self.inv_cell) as usize).min(self.columns - 1);
        let y = (((p.y - self.origin.y) * self.inv_cell) as usize).min(self.rows - 1);
        y * self.columns + x
    }

    /// The centres in the cells overlapping the box `[lo, hi]`.
    fn in_box(&self, lo: Vector2<f64>, hi: Vector2<f64>) -> impl Iterator<Item = usize> + '_ {
        let (lo, hi) = (lo - self.origin, hi - self.origin);
        // Written so that NaN corners count as outside.
        let inside = self.columns != 0 && hi.x >= 0.0 && hi.y >= 0.0 && lo.x < self.extent.x && lo.y < self.extent.y;
        let outside = !(inside && lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite());
        let span = |v: f64, n: usize| ((v.max(0.0) * self.inv_cell) as usize).min(n.saturating_sub(1));
        let (x0, x1, y0, y1) = if outside {
            (1, 0, 1, 0)
        } else {
            (span(lo.x, self.columns), span(hi.x, self.columns), span(lo.y, self.rows), span(hi.y, self.rows))
        };
        (y0..=y1).flat_map(move |y| {
            let row = y * self.columns;
            self.members[self.starts[row + x0]..self.starts[row + x1 + 1]].iter().copied()
        })
    }

    /// [`nearest_unused`] without the full scan: the same centre.
    fn nearest_unused(&self, centres: &[Vector2<f64>], used: &[bool], q: &Vector2<f64>, gate: f64) -> Option<usize> {
        let mut best = None;
        let mut best_d2 = gate * gate;
        for k in self.in_box(q.add_scalar(-gate), q.add_scalar(gate)) {
            if used.get(k).copied().unwrap_or(true) {
                continue;
            }
            let d2 = (centres[k] - q).norm_squared();
            // Ties go to the larger index, as in the scan.
            if d2 < best_d2 || (d2 == best_d2 && best.is_none_or(|b| k > b)) {
                best_d2 = d2;
                best = Some(k);
            }
        }
        best
    }

    /// Adds to `out` every unused centre within `tol` of the segment `p–q`, with its squared
    /// distance from it.
    fn near_segment(
        &self,
        p: &Vector2<f64>,
        q: &Vector2<f64>,
        tol: f64,
        centres: &[Vector2<f64>],
        used: &[bool],
        out: &mut Vec<(usize, f64)>,
    ) {
        let d = q - p;
        let length2 = d.norm_squared();
        for k in self.in_box(p.inf(q).add_scalar(-tol), p.sup(q).add_scalar(tol)) {
            if used[k] {
                continue;
            }
            let r = centres[k] - p;
            let t = if length2 > 0.0 { (r.dot(&d) / length2).clamp(0.0, 1.0) } else { 0.0 };
            let d2 = (r - d * t).norm_squared();
            if d2 <= tol * tol {
                out.push((k, d2));
            }
        }
    }
}

#[cfg(test)]
mod grid_tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The integer keys put the candidates in the order of comparing (views, score, id):
    /// ties in score included, and scores ordered as `total_cmp` orders them.
    #[test]
    fn candidate_order_is_views_then_score_then_id() {
        let specials = [0.0, -0.0, 1.0, -1.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-300, -1e-300];
        for (a, b) in specials.iter().flat_map(|a| specials.iter().map(move |b| (*a, *b))) {
            assert_eq!(total_order_bits(a).cmp(&total_order_bits(b)), a.total_cmp(&b), "{a} vs {b}");
            assert_eq!(from_total_order_bits(total_order_bits(a)).to_bits(), a.to_bits());
        }
        // Three blocks of candidates whose views name them (their number, then the view's); in
        // the last one all of four views.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut blocks = vec![Candidates::default(), Candidates::default(), Candidates::default()];
        let mut all = Vec::new();
        for id in 0..5000 {
            let len = if id * 3 / 5000 == 2 { 4 } else { rng.random_range(2..6) };
            let score = f64::from(rng.random_range(0..50u8)) * 0.25;
            let views: Vec<(usize, usize)> = (0..len).map(|k| (id, k)).collect();
            blocks[id * 3 / 5000].push(&views, score, None);
            all.push((len, score, views));
        }
        // Stable: ties in views and score stay in the order found.
        all.sort_by(|p, q| q.0.cmp(&p.0).then(p.1.total_cmp(&q.1)));
        for parallel in [false, true] {
            let ordered = Candidates::in_order(&blocks, parallel);
            assert_eq!(ordered.items.len(), all.len());
            for (k, (len, score, views)) in all.iter().enumerate() {
                assert_eq!((ordered.items[k].1, ordered.items[k].2.to_bits()), (*len, score.to_bits()));
                assert_eq!(ordered.views(k), &views[..], "candidate {k}, parallel {parallel}");
            }
        }
    }

    /// With blobs the cliques rank as OpenPTV ranks them: a pair slightly further from its
    /// epipolar line but of like images (its brightness, pixels and extent) comes before a
    /// nearer one of unlike images; without, the nearer comes first.
    #[test]
    fn cliques_rank_by_their_images_likeness_with_blobs() {
        // Camera 0's centre 0 is the partner of camera 1's centres 0 (1 px off) and 1 (1.1 px).
        let adjacency = |starts: Vec<usize>, members: Vec<(usize, f64)>| Adjacency { starts, members };
        let graph = EpipolarGraph {
            counts: vec![1, 2],
            pairs: vec![
                vec![adjacency(vec![0, 0], vec![]), adjacency(vec![0, 2], vec![(0, 1.0), (1, 1.21)])],
                vec![adjacency(vec![0, 1, 2], vec![(0, 1.0), (0, 1.21)]), adjacency(vec![0, 0, 0], vec![])],
            ],
        };
        let used = vec![vec![false], vec![false, false]];
        let blob = |brightness: f64| Blob { pixels: 10.0, width: 3.0, height: 4.0, brightness };
        let blobs = vec![vec![blob(100.0)], vec![blob(10.0), blob(95.0)]];
        let first = |blobs: Option<&[Vec<Blob>]>| {
            let ordered = Candidates::in_order(&Matcher::cliques(&graph, &used, 2, blobs, false), false);
            assert_eq!(ordered.items.len(), 2);
            ordered.views(0).to_vec()
        };
        assert_eq!(first(None), vec![(0, 0), (1, 0)], "by distance: the nearer");
        assert_eq!(first(Some(&blobs)), vec![(0, 0), (1, 1)], "by OpenPTV's ranking: the like images");
        // OpenPTV's likeness: 4·(95/100) + 2 + 1 + 1, times 195.
        assert!((blob(100.0).likeness(&blob(95.0)) - (4.0 * 0.95 + 4.0) * 195.0).abs() < 1e-9);
    }

    /// Of two points nearer than any two markers the one of more views stays (then the lower
    /// RMS); points 4 mm apart, and three in a row 2 mm apart of which the middle is the
    /// strongest, keep what they should.
    #[test]
    fn points_nearer_than_any_two_markers_are_one() {
        let point = |x: f64, views: usize, rms_px: f64| Point {
            triangulated: Triangulated {
                position: Vec3::new(x, 1.0, 1.5),
                covariance: Matrix3::identity() * 1e-8,
                rms_px,
                worst_px: rms_px,
                views,
            },
            views: (0..views).map(|c| (c, 0)).collect(),
            prediction: None,
        };
        let kept = |points: Vec<Point>| {
            let mut points = points;
            drop_duplicates(&mut points);
            points.iter().map(|p| (p.triangulated.position.x, p.views.len())).collect::<Vec<_>>()
        };
        // The second point on a marker, 1 mm off, of fewer views (either order).
        assert_eq!(kept(vec![point(0.0, 12, 0.1), point(0.001, 5, 0.1)]), vec![(0.0, 12)]);
        assert_eq!(kept(vec![point(0.001, 5, 0.1), point(0.0, 12, 0.1)]), vec![(0.0, 12)]);
        // As many views: the lower RMS.
        assert_eq!(kept(vec![point(0.0, 6, 0.3), point(0.0005, 6, 0.1)]), vec![(0.0005, 6)]);
        // Two markers 4 mm apart.
        assert_eq!(kept(vec![point(0.0, 6, 0.1), point(0.004, 6, 0.1)]).len(), 2);
        // Three in a row 2 mm apart, the middle strongest: it alone stays.
        assert_eq!(kept(vec![point(-0.002, 5, 0.1), point(0.0, 9, 0.1), point(0.002, 5, 0.1)]), vec![(0.0, 9)]);
    }

    /// The grid finds what a scan of every centre finds: the nearest unused one (ties to the
    /// larger index), and every unused one near a segment.
    #[test]
    fn grid_queries_equal_full_scans() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for round in 0..50 {
            let n = rng.random_range(0..300);
            let mut centres: Vec<Vector2<f64>> =
                (0..n).map(|_| Vector2::new(rng.random_range(-50.0..700.0), rng.random_range(0.0..500.0))).collect();
            if n > 3 {
                centres[1] = centres[0]; // a tie
                centres[2] = Vector2::new(f64::NAN, 1.0);
            }
            let used: Vec<bool> = (0..n).map(|_| rng.random_bool(0.2)).collect();
            let grid = Grid::new(&centres, [8.0, 40.0, 1e-3][round % 3]);
            for _ in 0..100 {
                let q = Vector2::new(rng.random_range(-100.0..800.0), rng.random_range(-100.0..600.0));
                let q = if n > 0 && rng.random_bool(0.2) { centres[0] } else { q };
                let gate = rng.random_range(0.5..60.0);
                assert_eq!(grid.nearest_unused(&centres, &used, &q, gate), nearest_unused(&centres, &used, &q, gate));
                let (dx, dy) = (rng.random_range(-200.0..200.0), rng.random_range(-200.0..200.0));
                // Oblique, level, upright, nearly level, and a point.
                let p2 = q + match rng.random_range(0..8) {
                    0 => Vector2::new(dx, 0.0),
                    1 => Vector2::new(0.0, dy),
                    2 => Vector2::new(dx, 1e-13),
                    3 => Vector2::zeros(),
                    _ => Vector2::new(dx, dy),
                };
                let mut near = Vec::new();
                grid.near_segment(&q, &p2, gate, &centres, &used, &mut near);
                let mut near: Vec<usize> = near.into_iter().map(|(k, _)| k).collect();
                near.sort_unstable();
                let scan: Vec<usize> = (0..n)
                    .filter(|&k| {
                        let (d, r) = (p2 - q, centres[k] - q);
                        let t =
                            if d.norm_squared() > 0.0 { (r.dot(&d) / d.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
                        !used[k] && (r - d * t).norm_squared() <= gate * gate
                    })
                    .collect();
                assert_eq!(near, scan);
            }
        }
    }
}
