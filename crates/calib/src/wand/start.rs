//! The automatic start: every camera's exterior with no starting value, from the links'
//! two-view relative orientations (searched over their ambiguities) and, in a larger rig,
//! by resection against the markers the placed cameras triangulate.

use super::{
    Camera, Freedom, Loss, Obs, SolveOptions, StickObservation, StickProblem, Vec3, Vector2, WandError,
    determined_sticks, initial_sticks, lsq, median, triangulate, triangulate_in_front,
};

/// How well a partial start explains the observations of its placed cameras (`include`)
/// once refined a little, and the refined cameras: the sticks triangulated, a few damped Gauss–Newton steps with
/// the interiors held and a Huber loss, then Σ min(r², T²) over every observation of the
/// placed cameras (T² where its frame has no stick). Two-view solutions are tens of degrees
/// off under pixels of noise; refined, the right one explains the third view and the
/// others do not.
fn refined_start_cost(
    cameras: &[Camera],
    include: &[bool],
    reference: usize,
    sphere: Option<usize>,
    observations: &[(usize, StickObservation)],
    normalised: &[Vec<Option<Vector2<f64>>>],
    distances: &[f64],
) -> (f64, Option<Vec<Camera>>) {
    let t2 = START_TRUNCATION_PX * START_TRUNCATION_PX;
    let markers = distances.len();
    let point_only = markers == 1;
    let (stick_of_frame, sticks, _) = initial_sticks(cameras, include, normalised, distances);
    // An even sample of the frames is enough to tell the solutions apart.
    let stride = stick_of_frame.len().div_ceil(START_SAMPLE_FRAMES).max(1);
    let own: Vec<&StickObservation> =
        observations.iter().map(|(_, o)| o).filter(|o| include[o.camera] && o.frame % stride == 0).collect();
    let (slot_of_stick, in_use) = determined_sticks(own.iter().copied(), &stick_of_frame, &sticks, markers);
    let solver_obs: Vec<Obs> = own
        .iter()
        .filter(|o| distances[o.marker].is_finite())
        .filter_map(|o| Obs::of(o, &stick_of_frame, &slot_of_stick, distances))
        .collect();
    if in_use.len() < 3 {
        return (f64::INFINITY, None);
    }
    let freedom = (0..cameras.len())
        .map(|c| {
            if c == reference || !include[c] {
                Freedom::Held
            } else if sphere == Some(c) {
                let about = cameras[reference].exterior.centre();
                Freedom::OnSphere { about, radius: (cameras[c].exterior.centre() - about).norm() }
            } else {
                Freedom::Free
            }
        })
        .collect();
    let mut problem = StickProblem {
        observations: solver_obs,
        cameras: cameras.to_vec(),
        sticks: in_use,
        freedom,
        free_interior: vec![Vec::new(); cameras.len()],
        interior_leader: (0..cameras.len()).collect(),
        fixed_aspect: false,
        point_only,
        window_free: false,
        index_free: false,
        saved: None,
    };
    let options =
        SolveOptions { max_iterations: START_REFINEMENT_STEPS, loss: Loss::Huber(2.0), ..SolveOptions::default() };
    if lsq::solve(&mut problem, &options, |_| {}).is_err() {
        return (f64::INFINITY, None);
    }
    let cost = own
        .iter()
        .map(|o| {
            let Some(slot) = stick_of_frame[o.frame].and_then(|s| slot_of_stick[s]) else { return t2 };
            let stick = &problem.sticks[slot];
            if !distances[o.marker].is_finite() {
                return 0.0;
            }
            problem.cameras[o.camera]
                .project(&stick.marker(distances[o.marker]))
                .map_or(t2, |p| (p - o.pixel).norm_squared().min(t2))
        })
        .sum();
    (cost, Some(problem.cameras))
}

/// Damped Gauss–Newton steps of [`refined_start_cost`].
const START_REFINEMENT_STEPS: usize = 15;
/// Frames (an even sample) that [`refined_start_cost`] solves.
const START_SAMPLE_FRAMES: usize = 200;
/// Shared markers a link's two-view search reads at most (see [`link_consensus`]).
const START_PAIRS: usize = 300;

/// States kept by the start's search over the links' two-view solutions, and the most
/// complete starts tried when the first one's solution looks wrong.
pub(super) const START_BEAM: usize = 6;

/// Reprojection distance at which the start's search truncates a point's cost, px: above
/// hand-digitized noise, so good points count in full and gross errors alike.
const START_TRUNCATION_PX: f64 = 8.0;

/// The start: every camera placed along `links` from its relative orientation to a placed
/// one. A link's two views alone often admit several solutions that fit nearly as well (a
/// reversed or twisted structure, or one bent by focal lengths a few per cent off), so the
/// choice is searched: up to [`START_BEAM`] partial starts are kept, each extended by every
/// solution of the next link and ranked by what that camera adds to the truncated
/// reprojection cost of the points it sees with the cameras placed before it (the first
/// link, two views alone, by the steadiness of the wand's length). `choice` > 0 asks for a
/// later complete start (a retry after a start that ended badly).
pub(super) fn start_from_relative_orientations(
    cameras: &[Camera],
    observations: &[(usize, StickObservation)],
    reference: usize,
    links: &[(usize, usize)],
    normalised: &[Vec<Option<Vector2<f64>>>],
    distances: &[f64],
    inlier_threshold_px: Option<f64>,
    choice: usize,
) -> Result<Vec<Camera>, WandError> {
    let mut is_placed = vec![false; cameras.len()];
    is_placed[reference] = true;
    // The partial starts are scored on an even sample of the frames (renumbered): scoring
    // reads no other frame, and triangulating all of them for every score made the start
    // grow with cameras² × frames.
    let markers = distances.len().max(1);
    let stride = (normalised.len() / markers).div_ceil(START_SAMPLE_FRAMES).max(1);
    let (sample_observations, sample_normalised): (Vec<_>, Vec<_>) = if stride > 1 {
        (
            observations
                .iter()
                .filter(|(_, o)| o.frame % stride == 0)
                .map(|&(i, o)| (i, StickObservation { frame: o.frame / stride, ..o }))
                .collect(),
            normalised.chunks(markers).step_by(stride).flatten().cloned().collect(),
        )
    } else {
        (observations.to_vec(), normalised.to_vec())
    };
    let mut states: Vec<(f64, Vec<Camera>)> = vec![(0.0, cameras.to_vec())];
    // The first links are solved from their two views whatever the states: all at once, on
    // the cores.
    let mut two_view: Vec<Option<Result<LinkConsensus, WandError>>> =
        crate::lsq::each(links.len().min(RESECTION_AFTER_LINKS), |k| {
            Some(link_consensus(cameras, normalised, markers, links[k], inlier_threshold_px))
        });
    for (k, &(parent, child)) in links.iter().enumerate() {
        let mut next = Vec::new();
        // Enough cameras placed: the child is resected against the markers they triangulate
        // (each state on its own, on the cores).
        let resected = crate::lsq::each(states.len(), |i| {
            (k >= RESECTION_AFTER_LINKS)
                .then(|| {
                    resected_child(&states[i].1, &is_placed, child, &sample_observations, &sample_normalised, distances)
                })
                .flatten()
        });
        let mut unresected = Vec::new();
        for ((score, state), resected) in states.iter().zip(resected) {
            match resected {
                Some((cost, exterior)) => {
                    let mut extended = state.clone();
                    extended[child].exterior = exterior;
                    next.push((score + cost, extended));
                }
                None => unresected.push(state),
            }
        }
        let link = if unresected.is_empty() {
            None
        } else {
            let solved = two_view.get_mut(k).and_then(Option::take);
            Some(solved.unwrap_or_else(|| {
                link_consensus(cameras, normalised, markers, (parent, child), inlier_threshold_px)
            })?)
        };
        let mut extensions = Vec::new();
        for state in unresected {
            let Some(link) = &link else { break };
            for (spread, exterior) in placements(state, &is_placed, normalised, link, distances, k == 0) {
                extensions.push((state, spread, exterior));
            }
        }
        // Each extension scored on its own, on the cores (the beam's refinements were most
        // of a studio's start), and kept in order.
        next.extend(crate::lsq::each(extensions.len(), |i| {
            let (state, spread, exterior) = extensions[i];
            let mut extended = state.clone();
            extended[child].exterior = exterior;
            let score = if k == 0 {
                spread
            } else {
                let mut include = is_placed.clone();
                include[child] = true;
                let sphere = (distances.len() == 1).then_some(links[0].1);
                let (score, refined) = refined_start_cost(
                    &extended,
                    &include,
                    reference,
                    sphere,
                    &sample_observations,
                    &sample_normalised,
                    distances,
                );
                // The cameras that later ones are resected against: refined, since
                // chained two-view solutions misplace the markers by centimetres.
                if k + 1 == RESECTION_AFTER_LINKS
                    && links.len() > RESECTION_AFTER_LINKS
                    && let Some(refined) = refined
                {
                    extended = refined;
                }
                score
            };
            (score, extended)
        }));
        if next.is_empty() {
            return Err(WandError::NoScale { camera: child, other: parent });
        }
        next.sort_by(|a, b| a.0.total_cmp(&b.0));
        next.truncate(START_BEAM);
        states = next;
        is_placed[child] = true;
    }
    states.into_iter().nth(choice).map(|(_, s)| s).ok_or(WandError::NoAlternative)
}

/// Links solved from their two views before the next cameras are resected instead: six
/// cameras placed (the PRIMAS rig's whole start), their markers triangulate well enough to
/// place every further camera directly, without a two-view ambiguity to search.
const RESECTION_AFTER_LINKS: usize = 5;

/// The child's exterior resected against the markers of the sample's frames that the placed
/// cameras triangulate (two views or more), with the child's truncated reprojection cost
/// (px², [`START_TRUNCATION_PX`]); `None` when too few are seen or no consistent pose is
/// found (the link is then solved from its two views).
fn resected_child(
    state: &[Camera],
    is_placed: &[bool],
    child: usize,
    observations: &[(usize, StickObservation)],
    normalised: &[Vec<Option<Vector2<f64>>>],
    distances: &[f64],
) -> Option<(f64, crate::camera::Exterior)> {
    let markers = distances.len().max(1);
    let mut points = Vec::new();
    let mut image = Vec::new();
    let mut views = Vec::new();
    for (_, o) in observations.iter().filter(|(_, o)| o.camera == child) {
        let key = o.frame * markers + o.marker;
        let Some(n) = normalised.get(key).and_then(|v| v[child]) else { continue };
        views.clear();
        views.extend(
            (0..state.len())
                .filter(|&c| is_placed[c])
                .filter_map(|c| normalised[key][c].map(|m| (&state[c].exterior, m))),
        );
        if views.len() < 2 {
            continue;
        }
        if let Some(x) = triangulate_in_front(&views) {
            points.push(x);
            image.push(n);
        }
    }
    let px = focal_px(&state[child]).max(1e-9);
    let exterior = crate::geometry::resect_normalised(&points, &image, START_TRUNCATION_PX / px);
    let exterior = exterior?;
    let t2 = START_TRUNCATION_PX * START_TRUNCATION_PX;
    let cost = points
        .iter()
        .zip(&image)
        .map(|(x, n)| {
            let c = exterior.to_camera(x);
            if c.z <= 0.0 { t2 } else { ((c.xy() / c.z - n) * px).norm_squared().min(t2) }
        })
        .sum();
    Some((cost, exterior))
}

/// The two-view solutions of one link, with the correspondences they were found from.
struct LinkConsensus {
    parent: usize,
    /// (key, parent's normalised point, child's normalised point).
    pairs: Vec<(usize, Vector2<f64>, Vector2<f64>)>,
    candidates: Vec<crate::geometry::RelativePose>,
}

/// The relative orientations of `child` to `parent` that the markers they share admit.
fn link_consensus(
    cameras: &[Camera],
    normalised: &[Vec<Option<Vector2<f64>>>],
    markers: usize,
    (parent, child): (usize, usize),
    inlier_threshold_px: Option<f64>,
) -> Result<LinkConsensus, WandError> {
    let px = focal_px(&cameras[parent]).min(focal_px(&cameras[child])).max(1e-9);
    let mut pairs: Vec<(usize, Vector2<f64>, Vector2<f64>)> =
        normalised.iter().enumerate().filter_map(|(k, v)| Some((k, v[parent]?, v[child]?))).collect();
    // The markers of an even sample of the frames, about START_PAIRS of them: the two-view
    // search costs in proportion, and a clean wand's thousands of shared points say no more
    // about the start than this many (whole frames: the scale comes from markers' distances).
    if pairs.len() > START_PAIRS {
        let stride = pairs.len().div_ceil(START_PAIRS);
        pairs.retain(|(k, _, _)| (k / markers).is_multiple_of(stride));
    }
    let x1: Vec<Vector2<f64>> = pairs.iter().map(|p| p.1).collect();
    let x2: Vec<Vector2<f64>> = pairs.iter().map(|p| p.2).collect();
    let (candidates, search) = match inlier_threshold_px {
        Some(t) => {
            let candidates = crate::geometry::relative_pose_candidates(&x1, &x2, t / px);
            let found = candidates.first().map_or(0, |r| r.inliers.iter().filter(|v| **v).count());
            let search = crate::geometry::PoseSearch {
                tried: vec![(t / px, found)],
                correspondences: x1.len(),
                threshold: t / px,
            };
            (candidates, search)
        }
        None => crate::geometry::relative_pose_adaptive(&x1, &x2, 0.5 / px, START_TRUNCATION_PX / px),
    };
    if candidates.is_empty() {
        return Err(WandError::RelativeOrientation {
            camera: child,
            other: parent,
            shared: x1.len(),
            tried: search
                .tried
                .iter()
                .map(|(t, k)| format!("{:.2} px: {k} inliers", t * px))
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    Ok(LinkConsensus { parent, pairs, candidates })
}

/// A camera's focal length in pixels (the mean of both axes').
fn focal_px(camera: &Camera) -> f64 {
    0.5 * (camera.interior.fx.abs() + camera.interior.fy.abs())
}

/// The child's exterior for each two-view solution of a link, given the placed cameras:
/// scale from the known distances (or, for one marker, from the depths of points the
/// placed cameras triangulate), ranked by the spread of the scale ratios (a solution whose
/// triangulated wand has the steadiest length first; for one marker, the consensus' own
/// order). Solutions without a scale are left out.
fn placements(
    placed: &[Camera],
    is_placed: &[bool],
    normalised: &[Vec<Option<Vector2<f64>>>],
    link: &LinkConsensus,
    distances: &[f64],
    first_link: bool,
) -> Vec<(f64, crate::camera::Exterior)> {
    let n_cams = placed.len();
    let point_only = distances.len() == 1;
    let n_frames = normalised.len() / distances.len();
    let (parent, pairs) = (link.parent, &link.pairs);
    // Each candidate's scale ratios: known length over triangulated length (or, for one
    // marker, depths of points the placed cameras triangulate).
    let ratios_of = |rel: &crate::geometry::RelativePose| -> Vec<f64> {
        // Points in the parent's camera frame at unit baseline.
        let identity =
            crate::camera::Exterior { rotation: nalgebra::Rotation3::identity(), translation: Vec3::zeros() };
        let second = crate::camera::Exterior { rotation: rel.rotation, translation: rel.translation };
        let local: Vec<Option<Vec3>> = pairs
            .iter()
            .zip(&rel.inliers)
            .map(|((_, a, b), inlier)| if *inlier { triangulate(&[(&identity, *a), (&second, *b)]) } else { None })
            .collect();
        let mut ratios = Vec::new();
        if point_only {
            if first_link {
                ratios.push(1.0);
            } else {
                // Depths in the parent's frame of points the placed cameras triangulate.
                let views_of = |k: usize| -> Vec<(&crate::camera::Exterior, Vector2<f64>)> {
                    (0..n_cams)
                        .filter(|&c| is_placed[c])
                        .filter_map(|c| normalised[k][c].map(|n| (&placed[c].exterior, n)))
                        .collect()
                };
                for ((k, _, _), y) in pairs.iter().zip(&local) {
                    let (Some(y), Some(w)) = (y, triangulate(&views_of(*k))) else { continue };
                    let depth = placed[parent].exterior.to_camera(&w).norm();
                    ratios.push(depth / y.norm());
                }
            }
        } else {
            // Known distances: per frame the two farthest-apart markers seen by both.
            let mut by_frame: Vec<Vec<(usize, Vec3)>> = vec![Vec::new(); n_frames];
            for ((k, _, _), y) in pairs.iter().zip(&local) {
                if let Some(y) = y
                    && distances[k % distances.len()].is_finite()
                {
                    by_frame[k / distances.len()].push((k % distances.len(), *y));
                }
            }
            for markers in by_frame.iter().filter(|m| m.len() >= 2) {
                let (lo, hi) = (
                    markers.iter().min_by(|a, b| distances[a.0].total_cmp(&distances[b.0])),
                    markers.iter().max_by(|a, b| distances[a.0].total_cmp(&distances[b.0])),
                );
                if let (Some(lo), Some(hi)) = (lo, hi) {
                    let d = (hi.1 - lo.1).norm();
                    if d > 0.0 {
                        ratios.push((distances[hi.0] - distances[lo.0]) / d);
                    }
                }
            }
        }
        ratios
    };
    let mut ranked: Vec<(f64, crate::camera::Exterior)> = link
        .candidates
        .iter()
        .enumerate()
        .filter_map(|(k, candidate)| {
            let mut ratios = ratios_of(candidate);
            ratios.retain(|r| r.is_finite());
            let scale = median(&mut ratios)?;
            let spread = if point_only {
                k as f64
            } else {
                let mut deviations: Vec<f64> = ratios.iter().map(|r| (r / scale - 1.0).abs()).collect();
                median(&mut deviations).unwrap_or(f64::INFINITY)
            };
            let p = placed[parent].exterior;
            let rotation = candidate.rotation * p.rotation;
            let translation = candidate.rotation * p.translation + candidate.translation * scale;
            Some((spread, crate::camera::Exterior { rotation, translation }))
        })
        .collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    ranked
}
