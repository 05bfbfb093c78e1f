use nalgebra::{Matrix3, Vector2};
use primas_calib::{Camera, Vec3};
use primas_sim::{ObserveSettings, Rig as SimRig, RingLayout, Sensor, Volume};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use std::collections::HashMap;

use super::*;

fn ring(n: usize, seed: u64) -> (Vec<Camera>, Volume) {
    let volume = Volume::cube_on_floor(3.0);
    (SimRig::around(n, Sensor::primas(60.0), &volume, RingLayout::default(), seed).cameras, volume)
}

fn noisy(rng: &mut ChaCha8Rng, p: Vector2<f64>, sigma: f64) -> Vector2<f64> {
    let (a, b): (f64, f64) = (StandardNormal.sample(rng), StandardNormal.sample(rng));
    p + Vector2::new(a, b) * sigma
}

#[test]
fn dlt_reproduces_the_undistorted_projection() {
    let (cams, volume) = ring(4, 1);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for cam in &cams {
        let dlt = Dlt::from_camera(cam).unwrap();
        let mut ideal = cam.clone();
        ideal.interior.distortion = primas_calib::Distortion::default();
        for _ in 0..100 {
            let x = volume.centre + Vec3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            assert!((dlt.project(&x).unwrap() - ideal.project(&x).unwrap()).amax() < 1e-9);
        }
    }
}

#[test]
fn covariance_predicts_the_error() {
    let sigma = 0.1;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut sum_mahalanobis, mut n) = (0.0, 0);
    for seed in 0..20 {
        let (cams, volume) = ring(2 + seed % 4, seed as u64);
        let rig = Rig::new(&cams, sigma);
        let opts = TriangulateOptions { sigma_px: sigma, ..TriangulateOptions::default() };
        for _ in 0..560 {
            let x = volume.centre + Vec3::from_fn(|k, _| rng.random_range(-0.8..0.8) * volume.half_size[k]);
            let views: Vec<View> = cams
                .iter()
                .enumerate()
                .filter_map(|(c, cam)| {
                    let p = cam.project(&x).filter(|p| cam.contains(p))?;
                    View::new(&cams, c, noisy(&mut rng, p, sigma)).ok()
                })
                .collect();
            if views.len() < 2 {
                continue;
            }
            let t = triangulate(&rig, &views, &opts).unwrap();
            let e = t.position - x;
            let m = (e.transpose() * t.covariance.try_inverse().unwrap() * e)[(0, 0)];
            sum_mahalanobis += m / 3.0;
            n += 1;
        }
    }
    let rms = (sum_mahalanobis / f64::from(n)).sqrt();
    assert!(n >= 10_000, "{n} points");
    assert!((0.9..=1.1).contains(&rms), "RMS of normalised errors {rms} over {n} points");
}

#[test]
fn two_primas_cameras_reach_one_in_3000() {
    // Two PRIMAS cameras 90° apart around a 2 m volume, σ = 0.1 px.
    let volume = Volume::cube_on_floor(2.0);
    let layout = RingLayout { radius: 3.5, height: 1.5, jitter: 0.0, k1: -0.05 };
    let cams = SimRig::around(4, Sensor::primas(50.0), &volume, layout, 3).cameras;
    let cams = vec![cams[0].clone(), cams[1].clone()];
    let rig = Rig::new(&cams, 0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut sum2, mut n) = (0.0, 0);
    for _ in 0..5000 {
        let x = volume.centre + Vec3::from_fn(|k, _| rng.random_range(-0.7..0.7) * volume.half_size[k]);
        let views: Vec<View> = cams
            .iter()
            .enumerate()
            .filter_map(|(c, cam)| View::new(&cams, c, noisy(&mut rng, cam.project(&x)?, 0.1)).ok())
            .collect();
        let t = triangulate(&rig, &views, &TriangulateOptions::default()).unwrap();
        sum2 += (t.position - x).norm_squared();
        n += 1;
    }
    // The paper's figure is an RMS per coordinate; the 3D (vector) RMS is √3 larger.
    let rms3 = (sum2 / f64::from(n)).sqrt();
    let rms = rms3 / 3f64.sqrt();
    let ratio = volume.height() / rms;
    eprintln!(
        "two PRIMAS cameras, sigma 0.1 px: RMS {:.3} mm per coordinate = 1:{ratio:.0} of the volume height (3D RMS {:.3} mm = 1:{:.0})",
        rms * 1e3,
        rms3 * 1e3,
        volume.height() / rms3
    );
    assert!(ratio >= 3000.0, "1:{ratio:.0}");
}

#[test]
fn degenerate_input_fails_with_a_reason() {
    let (cams, volume) = ring(3, 4);
    let rig = Rig::new(&cams, 0.1);
    let opts = TriangulateOptions::default();
    let x = volume.centre;
    let view = |c: usize, x: &Vec3| View::new(&cams, c, cams[c].project(x).unwrap()).unwrap();
    assert_eq!(triangulate(&rig, &[view(0, &x)], &opts), Err(Failure::TooFewViews));
    assert_eq!(triangulate(&rig, &[], &opts), Err(Failure::TooFewViews));
    // The same camera twice: parallel rays.
    assert_eq!(triangulate(&rig, &[view(0, &x), view(0, &x)], &opts), Err(Failure::ParallelRays));
    // Two cameras on one line with the point: parallel rays too.
    let mut c1 = cams[0].clone();
    let back = cams[0].exterior.centre() + (cams[0].exterior.centre() - x) * 0.5;
    c1.exterior = primas_calib::Exterior::look_at(back, x, Vec3::z()).unwrap();
    let pair = vec![cams[0].clone(), c1];
    let rig2 = Rig::new(&pair, 0.1);
    let v = |c: usize| View::new(&pair, c, pair[c].project(&x).unwrap()).unwrap();
    assert_eq!(triangulate(&rig2, &[v(0), v(1)], &opts), Err(Failure::ParallelRays));
    // Rays that meet behind the cameras.
    let behind = [0, 1].map(|c| {
        let mut v = view(c, &x);
        let p = cams[c].project(&x).unwrap();
        v.normalised = -v.normalised; // mirror the ray through the principal point
        v.pixel = Vector2::new(2.0 * cams[c].interior.cx - p.x, 2.0 * cams[c].interior.cy - p.y);
        v
    });
    let r = triangulate(&rig, &behind, &opts);
    assert!(r.is_err() || cams.iter().take(2).all(|c| c.exterior.to_camera(&r.unwrap().position).z > 0.0));
    // A centre that cannot be undistorted.
    assert_eq!(View::new(&cams, 0, Vector2::new(f64::NAN, 0.0)), Err(Failure::Undistortion));
    assert_eq!(View::new(&cams, 9, Vector2::new(0.0, 0.0)), Err(Failure::Degenerate));
    let _ = Matrix3::<f64>::zeros();
}

#[test]
fn gap_filling_follows_a_smooth_path() {
    let truth: Vec<Vec3> =
        (0..40).map(|i| Vec3::new((i as f64 * 0.1).sin(), (i as f64 * 0.07).cos(), 0.01 * i as f64)).collect();
    let mut track: Vec<Option<Vec3>> = truth.iter().copied().map(Some).collect();
    for i in 10..15 {
        track[i] = None;
    }
    for i in 30..40 {
        track[i] = None;
    }
    fill_gaps(&mut track, 6);
    for i in 10..15 {
        assert!((track[i].unwrap() - truth[i]).norm() < 2e-3, "frame {i}");
    }
    assert!(track[30..].iter().all(Option::is_none), "a gap at the end stays empty");
}

/// Reconstructs a walking person and scores it against the sim's labels.
pub(crate) struct WalkScore {
    pub visible: usize,
    pub reconstructed: usize,
    pub ghosts: usize,
    pub ghosts_held: usize,
    pub id_switches: usize,
    pub frames: usize,
    pub rms_mm: f64,
}

pub(crate) fn walk_score(n_cams: usize, frames: usize, seed: u64) -> WalkScore {
    let volume = Volume::cube_on_floor(3.0);
    let rig = SimRig::around(n_cams, Sensor::primas(60.0), &volume, RingLayout::default(), seed);
    let scene = primas_sim::walk_scene(&volume, 1.0, frames, 100.0, seed);
    let obs =
        primas_sim::observe_scene(&rig, &scene, &ObserveSettings { noise_px: 0.1, ..ObserveSettings::default() }, seed);
    let centres: Vec<Vec<Vec<Vector2<f64>>>> =
        obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
    let options = TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() };
    let rec = reconstruct(&rig.cameras, &centres, options);
    let mut score =
        WalkScore { visible: 0, reconstructed: 0, ghosts: 0, ghosts_held: 0, id_switches: 0, frames, rms_mm: 0.0 };
    let mut last_track_of_marker: Vec<Option<u64>> = vec![None; scene.marker_count()];
    let mut ghost_tracks_prev: Vec<u64> = Vec::new();
    let mut sum2 = 0.0;
    for (f, report) in rec.reports.iter().enumerate() {
        let mut seen = vec![false; scene.marker_count()];
        let mut ghost_tracks = Vec::new();
        for tp in &report.points {
            // A point is the marker, among those whose centres it was made from, that it lies
            // nearest to, if within 10 mm; otherwise it is a ghost (a false intersection).
            // (Two markers whose images coincide in one camera may lend a point one centre of
            // the other: its position is still right.)
            let labels: Vec<usize> = tp.point.views.iter().map(|&(c, k)| obs[f][c][k].marker).collect();
            let distance = |l: usize| (tp.point.triangulated.position - scene.frames[f].markers[l].unwrap()).norm();
            let nearest = labels.iter().copied().min_by(|a, b| distance(*a).total_cmp(&distance(*b))).unwrap();
            let truth = scene.frames[f].markers[nearest].unwrap();
            if distance(nearest) < 0.01 {
                let majority = nearest;
                let m = majority;
                seen[m] = true;
                sum2 += (tp.point.triangulated.position - truth).norm_squared();
                if let Some(prev) = last_track_of_marker[m]
                    && prev != tp.track
                {
                    score.id_switches += 1;
                }
                last_track_of_marker[m] = Some(tp.track);
            } else {
                score.ghosts += 1;
                if ghost_tracks_prev.contains(&tp.track) {
                    score.ghosts_held += 1;
                }
                ghost_tracks.push(tp.track);
            }
        }
        ghost_tracks_prev = ghost_tracks;
        for m in 0..scene.marker_count() {
            let views = obs[f].iter().filter(|cam| cam.iter().any(|o| o.marker == m)).count();
            if views >= 2 {
                score.visible += 1;
                score.reconstructed += usize::from(seen[m]);
            }
        }
    }
    score.rms_mm = (sum2 / score.reconstructed.max(1) as f64).sqrt() * 1e3;
    score
}

#[test]
fn walking_person_six_cameras() {
    let s = walk_score(6, 10_000, 1);
    let rate = s.reconstructed as f64 / s.visible as f64;
    let switches_per_1000 = s.id_switches as f64 * 1000.0 / s.frames as f64;
    eprintln!(
        "walk, 6 cameras, 10,000 frames: {:.3} % of visible markers reconstructed, {} ghosts ({} held > 1 frame), {:.2} id switches / 1000 frames, 3D RMS {:.3} mm",
        100.0 * rate,
        s.ghosts,
        s.ghosts_held,
        switches_per_1000,
        s.rms_mm
    );
    assert!(rate >= 0.999, "{rate}");
    assert_eq!(s.ghosts_held, 0);
    assert!(switches_per_1000 < 1.0, "{switches_per_1000}");
}

#[test]
fn walking_person_two_three_and_four_cameras() {
    for (n, min_rate) in [(4, 0.99), (3, 0.99), (2, 0.95)] {
        let s = walk_score(n, 10_000, 1);
        let rate = s.reconstructed as f64 / s.visible as f64;
        eprintln!(
            "walk, {n} cameras, 10,000 frames: {:.3} % of visible markers reconstructed, {} ghosts ({} held > 1 frame), {:.2} id switches / 1000 frames, 3D RMS {:.3} mm",
            100.0 * rate,
            s.ghosts,
            s.ghosts_held,
            s.id_switches as f64 * 1000.0 / s.frames as f64,
            s.rms_mm
        );
        assert!(rate >= min_rate, "{n} cameras: {rate}");
    }
}

/// How well a trial's points were labelled, against the sim's truth.
#[derive(Debug, Default)]
pub(crate) struct LabelScore {
    /// Reconstructed marker-frames (points that are a marker, not a ghost).
    pub points: usize,
    pub labelled: usize,
    pub correct: usize,
    /// Longest run of frames one track carried a wrong label.
    pub longest_swap: usize,
    /// Mean number of output trajectories (a label, or an unlabelled track) per marker.
    pub trajectories_per_marker: f64,
    /// Share of each marker's visible frames on its one main trajectory, overall.
    pub on_main_trajectory: f64,
}

/// A marker set learnt from a second, independent walk (the first second of it, positions
/// with 0.5 mm of noise as a reconstruction has them).
pub(crate) fn walk_markerset(seed: u64) -> MarkerSet {
    let volume = Volume::cube_on_floor(3.0);
    let scene = primas_sim::walk_scene(&volume, 1.0, 100, 100.0, seed ^ 0x7e57);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let trajectories: Vec<Vec<Option<Vec3>>> = scene
        .frames
        .iter()
        .map(|f| f.markers.iter().map(|m| m.map(|p| p + Vec3::from_fn(|_, _| noisy_scalar(&mut rng, 5e-4)))).collect())
        .collect();
    MarkerSet::learn("walk", &scene.marker_names, &trajectories, &LearnOptions::default())
}

fn noisy_scalar(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    let s: f64 = StandardNormal.sample(rng);
    s * sigma
}

/// Reconstructs, tracks and labels the walk with `n_cams` cameras, a share `drop` of all
/// views lost at random and the centres shuffled per camera; scores it against the truth.
pub(crate) fn walk_label_score(n_cams: usize, frames: usize, drop: f64, seed: u64) -> LabelScore {
    let volume = Volume::cube_on_floor(3.0);
    let rig = SimRig::around(n_cams, Sensor::primas(60.0), &volume, RingLayout::default(), seed);
    let scene = primas_sim::walk_scene(&volume, 1.0, frames, 100.0, seed);
    let mut obs =
        primas_sim::observe_scene(&rig, &scene, &ObserveSettings { noise_px: 0.1, ..ObserveSettings::default() }, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd409);
    for f in &mut obs {
        for cam in f.iter_mut() {
            cam.retain(|_| !rng.random_bool(drop));
            for i in (1..cam.len()).rev() {
                cam.swap(i, rng.random_range(0..=i));
            }
        }
    }
    let centres: Vec<Vec<Vec<Vector2<f64>>>> =
        obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
    let options = TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() };
    let rec = reconstruct(&rig.cameras, &centres, options);
    let set = walk_markerset(seed);
    let labeller = Labeller::new(&set, LabelOptions::default()).unwrap();
    let input: Vec<Vec<(u64, Vec3)>> = rec
        .reports
        .iter()
        .map(|r| r.points.iter().map(|p| (p.track, p.point.triangulated.position)).collect())
        .collect();
    let labels = label_trial(&labeller, &input);
    // The trial's marker order is the set's (both come from the sim's names).
    assert_eq!(set.markers, scene.marker_names);
    let mut score = LabelScore::default();
    let mut wrong_run: HashMap<u64, usize> = HashMap::new();
    let mut on: Vec<HashMap<String, usize>> = vec![HashMap::new(); scene.marker_count()];
    for (f, report) in rec.reports.iter().enumerate() {
        for (i, tp) in report.points.iter().enumerate() {
            let truth = tp
                .point
                .views
                .iter()
                .map(|&(c, k)| obs[f][c][k].marker)
                .map(|m| (m, (tp.point.triangulated.position - scene.frames[f].markers[m].unwrap()).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|&(_, d)| d < 0.01)
                .map(|(m, _)| m);
            let Some(m) = truth else { continue };
            score.points += 1;
            let trajectory = match labels[f][i] {
                Some(l) => {
                    score.labelled += 1;
                    if l == m {
                        score.correct += 1;
                        wrong_run.remove(&tp.track);
                    } else {
                        let run = wrong_run.entry(tp.track).or_insert(0);
                        *run += 1;
                        score.longest_swap = score.longest_swap.max(*run);
                    }
                    set.markers[l].clone()
                }
                None => format!("track {}", tp.track),
            };
            *on[m].entry(trajectory).or_insert(0) += 1;
        }
    }
    let main: usize = on.iter().map(|t| t.values().copied().max().unwrap_or(0)).sum();
    score.on_main_trajectory = main as f64 / score.points.max(1) as f64;
    score.trajectories_per_marker = on.iter().map(HashMap::len).sum::<usize>() as f64 / on.len() as f64;
    score
}

#[test]
fn walk_is_labelled_with_the_sims_names() {
    for (n_cams, drop) in [(6, 0.0), (4, 0.05)] {
        let s = walk_label_score(n_cams, 2000, drop, 3);
        let (labelled, correct) = (s.labelled as f64 / s.points as f64, s.correct as f64 / s.points as f64);
        eprintln!(
            "walk, {n_cams} cameras, {:.0} % of views dropped, 2000 frames: {} marker-frames, {:.3} % labelled, {:.3} % labelled right, longest swap {} frames, {:.2} trajectories per marker, {:.3} % on the marker's main one",
            drop * 100.0,
            s.points,
            100.0 * labelled,
            100.0 * correct,
            s.longest_swap,
            s.trajectories_per_marker,
            100.0 * s.on_main_trajectory
        );
        assert!(correct >= 0.995, "{s:?}");
        assert!(s.longest_swap <= 5, "{s:?}");
    }
}

#[test]
fn rigid_body_pose_error_matches_its_covariance() {
    // A five-marker tool, 20 cm across, anywhere in the volume, seen by six PRIMAS cameras
    // with 0.1 px centroid noise; each marker triangulated with its covariance.
    let (cams, volume) = ring(6, 9);
    let sigma = 0.1;
    let rig = Rig::new(&cams, sigma);
    let opts = TriangulateOptions { sigma_px: sigma, ..TriangulateOptions::default() };
    let model = [
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.2, 0.0, 0.0),
        Vec3::new(0.0, 0.12, 0.0),
        Vec3::new(0.05, 0.04, 0.09),
        Vec3::new(0.15, 0.1, 0.03),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut sum, mut n, mut pos2, mut ang2) = (0.0, 0, 0.0, 0.0);
    for _ in 0..1500 {
        let truth = Pose {
            rotation: nalgebra::Rotation3::from_euler_angles(
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.0..3.0),
            ),
            translation: volume.centre + Vec3::from_fn(|k, _| rng.random_range(-0.6..0.6) * volume.half_size[k]),
        };
        let observed: Vec<Option<(Vec3, Matrix3<f64>)>> = model
            .iter()
            .map(|p| {
                let x = truth.apply(p);
                let views: Vec<View> = cams
                    .iter()
                    .enumerate()
                    .filter_map(|(c, cam)| {
                        let px = cam.project(&x).filter(|q| cam.contains(q))?;
                        View::new(&cams, c, noisy(&mut rng, px, sigma)).ok()
                    })
                    .collect();
                let t = triangulate(&rig, &views, &opts).ok()?;
                Some((t.position, t.covariance))
            })
            .collect();
        let Ok(fit) = fit_body(&model, &observed) else { continue };
        let dr = (fit.pose.rotation * truth.rotation.inverse()).scaled_axis();
        let dt = fit.pose.translation - truth.translation;
        let e = nalgebra::Vector6::new(dr.x, dr.y, dr.z, dt.x, dt.y, dt.z);
        sum += (e.transpose() * fit.covariance.try_inverse().unwrap() * e)[(0, 0)] / 6.0;
        pos2 += dt.norm_squared();
        ang2 += dr.norm_squared();
        n += 1;
    }
    let rms = (sum / f64::from(n)).sqrt();
    eprintln!(
        "rigid body through 6 cameras (0.1 px), {n} poses: position error {:.4} mm RMS, rotation {:.4}° RMS, error / predicted {rms:.3}",
        (pos2 / f64::from(n)).sqrt() * 1e3,
        (ang2 / f64::from(n)).sqrt().to_degrees()
    );
    assert!(n >= 1400, "{n} poses");
    assert!((0.85..=1.2).contains(&rms), "normalised pose error RMS {rms}");
}

#[test]
fn pattern_fill_follows_the_donor() {
    // Two markers 5 cm apart on a body moving on a circle: the target's gap follows the
    // donor exactly, where the spline cuts the corner.
    let rows_true: Vec<Vec<Option<Vec3>>> = (0..100)
        .map(|f| {
            let a = f as f64 * 0.08;
            let d = Vec3::new(a.cos(), a.sin(), 1.0);
            vec![Some(d + Vec3::new(0.0, 0.0, 0.05)), Some(d)]
        })
        .collect();
    let mut rows = rows_true.clone();
    for row in &mut rows[40..70] {
        row[0] = None;
    }
    let mut spline = rows.clone();
    let mut column: Vec<Option<Vec3>> = spline.iter().map(|r| r[0]).collect();
    fill_gaps(&mut column, 40);
    for (r, p) in spline.iter_mut().zip(column) {
        r[0] = p;
    }
    assert_eq!(fill_pattern(&mut rows, 0, 1, 40), 30);
    let err = |rows: &[Vec<Option<Vec3>>]| {
        (40..70).map(|f| (rows[f][0].unwrap() - rows_true[f][0].unwrap()).norm()).fold(0.0, f64::max)
    };
    assert!(err(&rows) < 1e-3, "pattern {}", err(&rows));
    assert!(err(&spline) > 3.0 * err(&rows), "spline {} pattern {}", err(&spline), err(&rows));
    // A donor missing in the gap fills nothing.
    let mut both = rows_true.clone();
    for row in &mut both[40..70] {
        row[0] = None;
    }
    both[50][1] = None;
    assert_eq!(fill_pattern(&mut both, 0, 1, 40), 0);
}

/// Share of the visible marker-frames on each marker's main track (no labelling), and the
/// mean number of tracks per marker, for `n` smoothly moving markers far apart seen by
/// `n_cams` cameras with a share `drop` of the views lost at random.
pub(crate) fn track_continuity(n_cams: usize, n: usize, frames: usize, drop: f64, seed: u64) -> (f64, f64) {
    let volume = Volume::cube_on_floor(3.0);
    let rig = SimRig::around(n_cams, Sensor::primas(60.0), &volume, RingLayout::default(), seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let params: Vec<(Vec3, Vec3, Vec3, Vec3)> = (0..n)
        .map(|i| {
            let centre = volume.centre
                + Vec3::new(
                    ((i % 5) as f64 - 2.0) * 0.4,
                    ((i / 5 % 4) as f64 - 1.5) * 0.4,
                    rng.random_range(-0.4..0.4),
                );
            let amp = Vec3::from_fn(|_, _| rng.random_range(0.05..0.3));
            let omega = Vec3::from_fn(|_, _| rng.random_range(2.0..10.0));
            let phase = Vec3::from_fn(|_, _| rng.random_range(0.0..6.3));
            (centre, amp, omega, phase)
        })
        .collect();
    let truth: Vec<Vec<Vec3>> = (0..frames)
        .map(|f| {
            let t = f as f64 / 100.0;
            params.iter().map(|(c, a, w, p)| c + Vec3::from_fn(|k, _| a[k] * (w[k] * t + p[k]).sin())).collect()
        })
        .collect();
    let mut marker_of: Vec<Vec<Vec<usize>>> = Vec::new();
    let centres: Vec<Vec<Vec<Vector2<f64>>>> = truth
        .iter()
        .map(|row| {
            let mut ids = Vec::new();
            let per_cam = rig
                .cameras
                .iter()
                .map(|cam| {
                    let mut seen: Vec<(Vector2<f64>, usize)> = row
                        .iter()
                        .enumerate()
                        .filter_map(|(m, x)| cam.project(x).filter(|p| cam.contains(p)).map(|p| (p, m)))
                        .collect();
                    seen.retain(|_| !rng.random_bool(drop));
                    for i in (1..seen.len()).rev() {
                        seen.swap(i, rng.random_range(0..=i));
                    }
                    let out: Vec<Vector2<f64>> = seen.iter().map(|s| noisy(&mut rng, s.0, 0.1)).collect();
                    ids.push(seen.iter().map(|s| s.1).collect());
                    out
                })
                .collect();
            marker_of.push(ids);
            per_cam
        })
        .collect();
    let options = TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() };
    let rec = reconstruct(&rig.cameras, &centres, options);
    let mut on: Vec<HashMap<u64, usize>> = vec![HashMap::new(); n];
    let mut visible = 0usize;
    for (f, report) in rec.reports.iter().enumerate() {
        visible += (0..n).filter(|&m| marker_of[f].iter().filter(|c| c.contains(&m)).count() >= 2).count();
        for tp in &report.points {
            let m = tp.point.views.iter().map(|&(c, k)| marker_of[f][c][k]).min_by(|a, b| {
                let d = |m: usize| (tp.point.triangulated.position - truth[f][m]).norm();
                d(*a).total_cmp(&d(*b))
            });
            if let Some(m) = m.filter(|&m| (tp.point.triangulated.position - truth[f][m]).norm() < 0.01) {
                *on[m].entry(tp.track).or_insert(0) += 1;
            }
        }
    }
    let main: usize = on.iter().map(|t| t.values().copied().max().unwrap_or(0)).sum();
    (main as f64 / visible.max(1) as f64, on.iter().map(HashMap::len).sum::<usize>() as f64 / n as f64)
}

#[test]
fn tracks_do_not_break_on_a_wrong_or_missing_view() {
    // Up to 3 m/s, markers 0.4 m apart; with three cameras a marker is often seen by two only
    // and then not always reconstructed (ambiguous pairs are left), which the share counts.
    for (cams, drop, seed, min_share) in [(4usize, 0.05, 5u64, 0.995), (4, 0.1, 6, 0.995), (3, 0.05, 7, 0.98)] {
        let (share, per_marker) = track_continuity(cams, 20, 3000, drop, seed);
        eprintln!(
            "20 markers, {cams} cameras, {:.0} % of views dropped, 3000 frames: {:.3} % of visible marker-frames on their marker's main track, {per_marker:.2} tracks per marker",
            100.0 * drop,
            100.0 * share
        );
        assert!(share >= min_share, "{cams} cameras, {drop}: {share}");
    }
}

/// A dense cloud (300 markers in half a metre, images often within the tolerance of each
/// other) seen by 24 cameras, some views missing: tracked on one thread and on three, the
/// reports are equal, bit for bit, and some parallel tries had to be taken again.
#[test]
fn threads_change_nothing_but_the_time() {
    let volume = Volume::cube_on_floor(3.0);
    let rig = SimRig::around(24, Sensor::primas(60.0), &volume, RingLayout::default(), 5);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let start: Vec<Vec3> =
        (0..300).map(|_| volume.centre + Vec3::from_fn(|_, _| rng.random_range(-0.25..0.25))).collect();
    let velocity: Vec<Vec3> = (0..300).map(|_| Vec3::from_fn(|_, _| rng.random_range(-0.002..0.002))).collect();
    let mut centres: Vec<Vec<Vec<Vector2<f64>>>> = Vec::new();
    for f in 0..12 {
        let mut frame = Vec::new();
        for cam in &rig.cameras {
            let mut seen = Vec::new();
            for (x, v) in start.iter().zip(&velocity) {
                if let Some(p) = cam.project(&(x + v * f as f64)).filter(|p| cam.contains(p))
                    && !rng.random_bool(0.05)
                {
                    seen.push(noisy(&mut rng, p, 0.1));
                }
            }
            frame.push(seen);
        }
        centres.push(frame);
    }
    assert!(centres[0].iter().map(Vec::len).sum::<usize>() >= crate::correspond::PARALLEL_CENTRES);
    let run = |threads: usize| {
        let mut correspond = CorrespondOptions::for_noise(0.1);
        correspond.threads = threads;
        let mut tracker = Tracker::new(&rig.cameras, TrackerOptions { correspond, ..TrackerOptions::default() });
        centres.iter().map(|frame| tracker.process(frame)).collect::<Vec<_>>()
    };
    let one = run(1);
    let before = crate::correspond::TRIED_AGAIN.load(std::sync::atomic::Ordering::Relaxed);
    let three = run(3);
    let again = crate::correspond::TRIED_AGAIN.load(std::sync::atomic::Ordering::Relaxed) - before;
    assert_eq!(one, three);
    let points: usize = one.iter().map(|r| r.points.len()).sum();
    assert!(points > 250 * 10, "{points} points in 12 frames");
    assert!(again > 0, "no parallel try was taken again: the test does not reach that path");
    eprintln!("{points} points, {again} parallel tries taken again");
}

/// A live view skips the frames it has no time for (here one to three in a row, at random):
/// tracked by the frames' own numbers, the walk's 30 markers make 57 tracks (33 with every
/// frame); counted by calls, the predictions miss and they made 1,522. (Skipping every other
/// frame, both ways hold: 34 and 32.)
#[test]
fn tracks_hold_across_skipped_frames_by_the_frames_numbers() {
    let volume = Volume::cube_on_floor(3.0);
    let rig = SimRig::around(6, Sensor::primas(60.0), &volume, RingLayout::default(), 3);
    let scene = primas_sim::walk_scene(&volume, 1.0, 3000, 100.0, 3);
    let obs =
        primas_sim::observe_scene(&rig, &scene, &ObserveSettings { noise_px: 0.1, ..ObserveSettings::default() }, 3);
    let centres: Vec<Vec<Vec<Vector2<f64>>>> =
        obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut kept = Vec::new();
    let mut f = 0;
    while f < centres.len() {
        kept.push(f);
        f += 1 + rng.random_range(1..=3);
    }
    let options = || TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() };
    let tracks_of = |by_number: bool| {
        let mut tracker = Tracker::new(&rig.cameras, options());
        let mut ids = std::collections::BTreeSet::new();
        let mut points = 0;
        for &f in &kept {
            let report =
                if by_number { tracker.process_frame(f as u64, &centres[f]) } else { tracker.process(&centres[f]) };
            points += report.points.len();
            ids.extend(report.points.iter().map(|p| p.track));
        }
        (ids.len(), points)
    };
    let every = reconstruct(&rig.cameras, &centres, options()).track_ids.len();
    let (by_number, points) = tracks_of(true);
    let (by_call, _) = tracks_of(false);
    let markers = scene.marker_count();
    eprintln!(
        "{markers} markers, {} of {} frames: {by_number} tracks by the frames' numbers, {by_call} by calls, {every} with every frame",
        kept.len(),
        centres.len()
    );
    assert!(points >= kept.len() * markers * 9 / 10, "{points} points");
    assert!(by_number <= 2 * every, "{by_number} tracks against {every} with every frame");
    assert!(by_call > 5 * by_number, "counting calls must break tracks here, or the test misses the path");
}

#[test]
fn the_tracks_bridge_the_same_time_at_any_rate() {
    let at_100 = TrackerOptions::at_rate(100.0);
    assert_eq!(at_100.max_gap_frames, TrackerOptions::default().max_gap_frames);
    assert_eq!(at_100.rate_hz, 100.0);
    assert_eq!(TrackerOptions::at_rate(500.0).max_gap_frames, 50);
    assert_eq!(TrackerOptions::at_rate(1.0).max_gap_frames, 1);
    assert_eq!(TrackerOptions::at_rate(f64::NAN).max_gap_frames, 10);
}

/// Two markers 1.7 cm apart that three cameras see as one blob (its centre between them),
/// nine cameras apart: the merged centres make a consistent three-view point between the
/// two, which the nine cameras contradict (their centres near it belong to the two
/// markers). It is dropped; the two markers, and a marker three cameras alone see, stay.
#[test]
fn a_point_between_two_markers_the_other_cameras_see_apart_is_dropped() {
    // Through 60° lenses, and through 25° ones that image the two markers 18–20 px apart
    // (each beyond 6 px of the point between them).
    for lens_deg in [60.0, 25.0] {
        point_between_two_markers(lens_deg);
    }
}

/// The same with the merged blob in four cameras and the two markers seen apart by three
/// only, the rest seeing neither: three cameras contradict a four-view point, too few to drop
/// it, but each of the three sees it straddled by the two markers' centres.
#[test]
fn a_point_two_cameras_see_straddled_by_two_markers_is_dropped() {
    for lens_deg in [60.0, 25.0] {
        let merged = |i: usize| i < 4;
        let apart = |i: usize| (4..7).contains(&i);
        point_between(lens_deg, &merged, &apart);
    }
}

fn point_between_two_markers(lens_deg: f64) {
    point_between(lens_deg, &|i| i < 3, &|i| i >= 3);
}

/// Two markers 1.7 cm apart, imaged as one blob by the cameras `merged` and apart by `apart`,
/// and a marker seen by the `merged` cameras and those that see neither.
fn point_between(lens_deg: f64, merged: &dyn Fn(usize) -> bool, apart: &dyn Fn(usize) -> bool) {
    let volume = Volume::cube_on_floor(4.0);
    let rig = SimRig::around(12, Sensor::modern(lens_deg), &volume, RingLayout::default(), 3);
    let cams = &rig.cameras;
    let a = volume.centre + Vec3::new(0.05, 0.1, -0.1);
    let b = a + Vec3::new(0.0, 0.0, 0.017);
    let between = (a + b) / 2.0;
    let alone = volume.centre + Vec3::new(-0.2, 0.15, 0.1);
    let centres: Vec<Vec<Vector2<f64>>> = cams
        .iter()
        .enumerate()
        .map(|(i, cam)| {
            let seen: Vec<&Vec3> = if merged(i) {
                vec![&between, &alone]
            } else if apart(i) {
                vec![&a, &b]
            } else {
                vec![&alone]
            };
            seen.into_iter().map(|x| cam.project(x).filter(|p| cam.contains(p)).expect("in view")).collect()
        })
        .collect();
    let matcher = Matcher::new(cams, CorrespondOptions::for_noise(0.1));
    let points = matcher.frame(&centres, &[]);
    let near = |x: &Vec3, d: f64| points.iter().filter(|p| (p.triangulated.position - x).norm() < d).count();
    let apart: Vec<f64> = cams.iter().map(|c| (c.project(&a).unwrap() - c.project(&b).unwrap()).norm()).collect();
    eprintln!("{lens_deg}° lenses: the markers {apart:.1?} px apart");
    assert_eq!((near(&a, 0.002), near(&b, 0.002), near(&alone, 0.002)), (1, 1, 1), "{lens_deg}°: {points:?}");
    assert_eq!(near(&between, 0.004), 0, "{lens_deg}°, the point between the markers: {points:?}");
}

/// Six cameras, five markers in the volume and a reflection 0.5 m beyond its top, seen by
/// all: with the volume given the reflection makes no point, without it it does; the five
/// are found either way.
#[test]
fn no_point_is_made_outside_the_observed_volume() {
    let (cams, volume) = ring(6, 5);
    let inside: Vec<Vec3> = (0..5).map(|k| volume.centre + Vec3::new(0.2 * f64::from(k) - 0.4, 0.1, 0.0)).collect();
    let beyond = volume.centre + Vec3::new(0.0, 0.0, volume.half_size.z + 0.5);
    let centres: Vec<Vec<Vector2<f64>>> =
        cams.iter().map(|cam| inside.iter().chain([&beyond]).map(|x| cam.project(x).unwrap()).collect()).collect();
    let bounds = [volume.centre - volume.half_size, volume.centre + volume.half_size];
    for (given, expected) in [(None, 6), (Some(bounds), 5)] {
        let matcher = Matcher::new(&cams, CorrespondOptions { volume: given, ..CorrespondOptions::for_noise(0.1) });
        let points = matcher.frame(&centres, &[]);
        let found =
            inside.iter().filter(|x| points.iter().any(|p| (p.triangulated.position - *x).norm() < 1e-3)).count();
        assert_eq!((points.len(), found), (expected, 5), "volume {given:?}: {points:?}");
    }
}

/// Twelve cameras, twenty markers each seen by all of them with 0.02 px of noise, and a
/// marker two cameras alone see, its second view moved across the epipolar line: by 0.01 px
/// it is kept, by 0.25 px (within the tolerance, 0.6 px from the 0.1 px the cameras' file
/// would give, but several times this frame's noise) it is dropped as a chance intersection.
#[test]
fn a_two_view_point_far_off_the_frames_noise_is_dropped() {
    let (cams, volume) = ring(12, 8);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let markers: Vec<Vec3> = (0..20)
        .map(|_| volume.centre + Vec3::from_fn(|k, _| rng.random_range(-0.5..0.5) * volume.half_size[k]))
        .collect();
    let lone = volume.centre + Vec3::new(0.1, -0.2, 0.05);
    let matcher = Matcher::new(&cams, CorrespondOptions::for_noise(0.1));
    let run = |across_px: f64| {
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let mut centres: Vec<Vec<Vector2<f64>>> = cams
            .iter()
            .map(|cam| markers.iter().map(|x| noisy(&mut rng, cam.project(x).unwrap(), 0.02)).collect())
            .collect();
        // Camera 1's image of camera 0's ray through the marker runs along `along`.
        let at = cams[1].project(&lone).unwrap();
        let ray = (lone - cams[0].exterior.centre()).normalize();
        let along = (cams[1].project(&(lone + ray * 1e-3)).unwrap() - at).normalize();
        centres[0].push(cams[0].project(&lone).unwrap());
        centres[1].push(at + Vector2::new(-along.y, along.x) * across_px);
        let points = matcher.frame(&centres, &[]);
        let found = points.iter().filter(|p| (p.triangulated.position - lone).norm() < 0.01).count();
        (points.len(), found)
    };
    assert_eq!(run(0.01), (21, 1), "0.01 px across the epipolar line");
    assert_eq!(run(0.25), (20, 0), "0.25 px across the epipolar line");
}

/// Gauss–Newton from a prediction (no eq. 7, no undistortion) ends at the point eq. 7's start
/// reaches: within 0.1 µm, 2–5 m from the cameras, from starts up to 2 cm off, through
/// distortion (measured: at most 68 nm).
#[test]
fn a_point_from_its_prediction_is_the_point_from_eq_7() {
    let volume = Volume::cube_on_floor(3.0);
    let layout = RingLayout { radius: 3.5, height: 1.5, jitter: 0.0, k1: -0.05 };
    let cams = SimRig::around(6, Sensor::primas(50.0), &volume, layout, 3).cameras;
    let rig = Rig::new(&cams, 0.1);
    let opts = TriangulateOptions::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst = 0.0_f64;
    for _ in 0..500 {
        let x = volume.centre + Vec3::from_fn(|k, _| rng.random_range(-0.7..0.7) * volume.half_size[k]);
        let observed: Vec<(usize, Vector2<f64>)> =
            cams.iter().enumerate().filter_map(|(c, cam)| Some((c, noisy(&mut rng, cam.project(&x)?, 0.1)))).collect();
        let views: Vec<View> = observed.iter().filter_map(|&(c, p)| View::new(&cams, c, p).ok()).collect();
        let linear = triangulate(&rig, &views, &opts).unwrap();
        let start = x + Vec3::from_fn(|_, _| rng.random_range(-0.02..0.02));
        let near = crate::triangulate::triangulate_near(&rig, &observed, start, &opts, None).unwrap();
        worst = worst.max((near.position - linear.position).norm());
        assert!((near.rms_px - linear.rms_px).abs() < 1e-6, "{} vs {}", near.rms_px, linear.rms_px);
        assert_eq!(near.views, linear.views);
    }
    eprintln!("from a start up to 2 cm off: at most {worst:.2e} m from eq. 7's point");
    assert!(worst < 1e-7, "{worst}");
}

/// Many cameras: a marker tracked, then hidden for six frames. Where it went, two cameras
/// alone see a point (as two rays of other markers meeting by chance make one) 10 cm from
/// its prediction, within the gate widened for the gap: it must not take the track up (it
/// would have been reported as the marker). The marker comes back 5 cm off its prediction,
/// seen by two cameras for two frames (not reported: a two-view point away from the
/// prediction does not take the track up either), then by all twelve: it carries on its
/// old track. With six cameras the two-view point still takes the track up.
#[test]
fn two_views_do_not_take_up_a_hidden_track_among_many_cameras() {
    let run = |n_cams: usize| {
        let (cams, volume) = ring(n_cams, 4);
        let marker = |f: usize| volume.centre + Vec3::new(0.01 * f as f64, 0.0, 0.0);
        let seen_by = |x: &Vec3, which: &[usize]| -> Vec<Vec<Vector2<f64>>> {
            (0..cams.len())
                .map(|c| if which.contains(&c) { vec![cams[c].project(x).unwrap()] } else { Vec::new() })
                .collect()
        };
        let all: Vec<usize> = (0..cams.len()).collect();
        let mut tracker = Tracker::new(
            &cams,
            TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() },
        );
        let mut reports = Vec::new();
        for f in 0..20 {
            let drift = Vec3::new(0.0, 0.05, 0.0);
            let centres = match f {
                0..10 => seen_by(&marker(f), &all),
                10..16 => seen_by(&marker(f), &[]),
                16 => seen_by(&(marker(f) + Vec3::new(0.0, 0.10, 0.0)), &[0, 1]),
                17 | 18 => seen_by(&(marker(f) + drift), &[2, 3]),
                _ => seen_by(&(marker(f) + drift), &all),
            };
            reports.push(tracker.process(&centres));
        }
        for f in 0..10 {
            assert_eq!(reports[f].points.len(), 1, "frame {f}");
        }
        let id = reports[0].points[0].track;
        let ids = |f: usize| reports[f].points.iter().map(|p| p.track).collect::<Vec<_>>();
        (id, ids(16), ids(17), ids(18), ids(19))
    };
    let (id, ghost, back_1, back_2, back) = run(12);
    assert!(ghost.is_empty() && back_1.is_empty() && back_2.is_empty(), "{ghost:?} {back_1:?} {back_2:?}");
    assert_eq!(back, vec![id], "the marker back from hiding is on its old track");
    let (id, ghost, ..) = run(6);
    assert_eq!(ghost, vec![id], "six cameras: the two-view point takes the hidden track up");
}

/// A dense seeded flow: particles ~3 mm from their nearest neighbour, turning about the y
/// axis at up to 4 mm a frame, 0.05 mm of noise, 5 % of the points missing in each frame and
/// 2 % ghosts. Returns every frame's points (mm) and the particle each came from (`None`: a
/// ghost).
fn seeded_flow(seed: u64, particles: usize, frames: usize) -> Vec<(Vec<Vec3>, Vec<Option<usize>>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let start: Vec<Vec3> = (0..particles)
        .map(|_| Vec3::new(rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0), rng.random_range(-20.0..20.0)))
        .collect();
    let omega = 0.08; // rad a frame: 4 mm a frame at 50 mm from the axis
    (0..frames)
        .map(|f| {
            let angle = omega * f as f64;
            let (s, c) = angle.sin_cos();
            let mut points = Vec::new();
            let mut truth = Vec::new();
            for (i, p) in start.iter().enumerate() {
                if rng.random_bool(0.05) {
                    continue;
                }
                let lift = 1.5 * (angle + p.x / 20.0).sin();
                let moved = Vec3::new(c * p.x + s * p.z, p.y + lift, -s * p.x + c * p.z);
                let noise = Vec3::from_fn(|_, _| {
                    0.05 * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut rng)
                });
                points.push(moved + noise);
                truth.push(Some(i));
            }
            for _ in 0..particles / 50 {
                let x = Vec3::new(
                    rng.random_range(-60.0..60.0),
                    rng.random_range(-50.0..50.0),
                    rng.random_range(-60.0..60.0),
                );
                points.push(x);
                truth.push(None);
            }
            (points, truth)
        })
        .collect()
}

/// Links made between consecutive frames: (right, wrong), and the links there were to make.
fn score_links(frames: &[(Vec<Vec3>, Vec<Option<usize>>)], ids: &[Vec<u64>]) -> (usize, usize, usize) {
    let (mut right, mut wrong, mut possible) = (0, 0, 0);
    for f in 1..frames.len() {
        let before: HashMap<u64, Option<usize>> =
            ids[f - 1].iter().copied().zip(frames[f - 1].1.iter().copied()).collect();
        let seen_before: std::collections::HashSet<usize> = frames[f - 1].1.iter().flatten().copied().collect();
        possible += frames[f].1.iter().flatten().filter(|p| seen_before.contains(p)).count();
        for (id, particle) in ids[f].iter().zip(&frames[f].1) {
            match before.get(id) {
                Some(prev) if prev.is_some() && prev == particle => right += 1,
                Some(_) => wrong += 1,
                None => {}
            }
        }
    }
    (right, wrong, possible)
}

#[test]
fn dense_particles_link_with_their_first_steps_confirmed() {
    let frames = seeded_flow(3, 2000, 8);
    let options = LinkOptions { max_step: 5.5, max_change: 1.0, bridge_gaps: 0 };
    let ids = link_particles(frames.iter().map(|f| f.0.clone()).collect(), options);
    assert_eq!(ids.len(), frames.len());
    for (f, frame) in ids.iter().zip(&frames) {
        assert_eq!(f.len(), frame.0.len());
        let distinct: std::collections::HashSet<_> = f.iter().collect();
        assert_eq!(distinct.len(), f.len(), "a track holds two points of one frame");
    }
    let (right, wrong, possible) = score_links(&frames, &ids);
    // Nearest neighbours within the step, as a track without a velocity takes them.
    let nearest = {
        let mut ids: Vec<Vec<u64>> = Vec::new();
        let mut next = 0u64;
        for (f, (points, _)) in frames.iter().enumerate() {
            let mut row: Vec<Option<u64>> = vec![None; points.len()];
            if f > 0 {
                let prev = &frames[f - 1].0;
                let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
                for (a, pa) in prev.iter().enumerate() {
                    for (b, pb) in points.iter().enumerate() {
                        let d = (pb - pa).norm();
                        if d <= options.max_step {
                            pairs.push((d, a, b));
                        }
                    }
                }
                pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
                let mut used = vec![false; prev.len()];
                for (_, a, b) in pairs {
                    if !used[a] && row[b].is_none() {
                        used[a] = true;
                        row[b] = Some(ids[f - 1][a]);
                    }
                }
            }
            ids.push(
                row.into_iter()
                    .map(|t| {
                        t.unwrap_or_else(|| {
                            next += 1;
                            next - 1
                        })
                    })
                    .collect(),
            );
        }
        score_links(&frames, &ids)
    };
    println!(
        "2,000 particles, 8 frames: {right} right and {wrong} wrong links of {possible} to make; nearest \
         neighbours: {} right, {} wrong",
        nearest.0, nearest.1
    );
    assert!(wrong * 100 <= right, "{wrong} wrong links against {right} right");
    assert!(right * 100 >= possible * 85, "{right} of {possible} links made");
    assert!(nearest.1 * 10 > nearest.0, "the flow is not dense enough to need the third frame");

    // Bridging the frames a particle is missing from: each particle on fewer tracks, as few
    // wrong links.
    let bridged =
        link_particles(frames.iter().map(|f| f.0.clone()).collect(), LinkOptions { bridge_gaps: 1, ..options });
    let (right_b, wrong_b, _) = score_links(&frames, &bridged);
    let tracks_per_particle = |ids: &[Vec<u64>]| {
        let mut of: HashMap<usize, std::collections::HashSet<u64>> = HashMap::new();
        for (f, frame) in frames.iter().enumerate() {
            for (id, particle) in ids[f].iter().zip(&frame.1) {
                if let Some(p) = particle {
                    of.entry(*p).or_default().insert(*id);
                }
            }
        }
        of.values().map(std::collections::HashSet::len).sum::<usize>() as f64 / of.len() as f64
    };
    let (plain, with_gaps) = (tracks_per_particle(&ids), tracks_per_particle(&bridged));
    println!(
        "bridging gaps: {right_b} right and {wrong_b} wrong links; tracks a particle {plain:.3} -> {with_gaps:.3}"
    );
    assert!(with_gaps < plain - 0.05, "{plain} -> {with_gaps} tracks a particle");
    assert!(right_b >= right && wrong_b * 100 <= right_b, "{right_b} right, {wrong_b} wrong");
}

/// The dense flow with one particle in twenty missing from frames 4–5 and another from frames
/// 4–6 (besides the 5 % missing anywhere): with `bridge_gaps` 3 most of both go on on one
/// track, with 2 the first group, with 1 neither; tracks that join two particles stay rare.
#[test]
fn gaps_of_several_frames_are_bridged_up_to_bridge_gaps() {
    let mut frames = seeded_flow(12, 2000, 10);
    let gap_of = |p: usize| match p % 20 {
        0 => 2,
        1 => 3,
        _ => 0,
    };
    for (f, (points, truth)) in frames.iter_mut().enumerate() {
        let keep: Vec<bool> = truth.iter().map(|t| t.is_none_or(|p| !(4..4 + gap_of(p)).contains(&f))).collect();
        let mut k = keep.iter();
        points.retain(|_| *k.next().unwrap_or(&true));
        let mut k = keep.iter();
        truth.retain(|_| *k.next().unwrap_or(&true));
    }
    let options = LinkOptions { max_step: 5.5, max_change: 1.0, bridge_gaps: 0 };
    let run = |bridge_gaps: usize| {
        let ids = link_particles(frames.iter().map(|f| f.0.clone()).collect(), LinkOptions { bridge_gaps, ..options });
        let mut tracks_of: HashMap<usize, std::collections::HashSet<u64>> = HashMap::new();
        let mut particles_of: HashMap<u64, std::collections::HashSet<usize>> = HashMap::new();
        for (f, (_, truth)) in frames.iter().enumerate() {
            for (id, particle) in ids[f].iter().zip(truth) {
                if let Some(p) = particle {
                    tracks_of.entry(*p).or_default().insert(*id);
                    particles_of.entry(*id).or_default().insert(*p);
                }
            }
        }
        // Of each group, the share on one track before and after its gap (a particle seen
        // around frame 4 on both sides).
        let one_track = |gap: usize| {
            let group: Vec<usize> = (0..2000).filter(|&p| gap_of(p) == gap).collect();
            let whole = group.iter().filter(|p| tracks_of.get(p).is_some_and(|t| t.len() == 1)).count();
            whole as f64 / group.len() as f64
        };
        let joined = particles_of.values().filter(|p| p.len() > 1).count();
        (one_track(2), one_track(3), joined, particles_of.len())
    };
    let mut shares = Vec::new();
    for bridge_gaps in 0..=3 {
        let (two, three, joined, tracks) = run(bridge_gaps);
        println!(
            "bridge_gaps {bridge_gaps}: on one track {:.1} % of the particles missing 2 frames, {:.1} % of those \
             missing 3; {joined} of {tracks} tracks join two particles",
            100.0 * two,
            100.0 * three
        );
        assert!(joined * 100 <= tracks, "bridge_gaps {bridge_gaps}: {joined} of {tracks} tracks join particles");
        shares.push((two, three));
    }
    assert!(shares[1].0 < 0.2 && shares[1].1 < 0.2, "one frame bridged: {:?}", shares[1]);
    assert!(shares[2].0 > 0.6 && shares[2].1 < 0.2, "two frames bridged: {:?}", shares[2]);
    assert!(shares[3].0 > 0.6 && shares[3].1 > 0.6, "three frames bridged: {:?}", shares[3]);
}

#[test]
fn a_linker_takes_frames_without_points_and_odd_values() {
    let options = LinkOptions { max_step: 1.0, max_change: 0.1, bridge_gaps: 1 };
    assert!(LinkOptions { max_step: f64::NAN, ..options }.validate().unwrap_err().contains("max_step"));
    assert!(LinkOptions { max_change: 0.0, ..options }.validate().unwrap_err().contains("max_change"));
    let odd = vec![Vec3::new(f64::NAN, 0.0, 0.0), Vec3::new(1e300, 0.0, 0.0), Vec3::zeros()];
    let ids = link_particles(vec![vec![], odd.clone(), vec![], odd.clone(), odd.clone()], options);
    assert_eq!(ids.iter().map(Vec::len).collect::<Vec<_>>(), [0, 3, 0, 3, 3]);
    // Any bound on the gaps, a moving point among them: no more work than the gaps there are.
    let moving: Vec<Vec<Vec3>> = (0..6).map(|f| vec![Vec3::new(0.1 * f64::from(f), 0.0, 0.0)]).collect();
    let mut frames = moving.clone();
    frames[3].clear();
    frames[4].clear();
    for bridge_gaps in [2, MAX_BRIDGE_GAPS, usize::MAX] {
        let ids = link_particles(frames.clone(), LinkOptions { bridge_gaps, ..options });
        assert_eq!(ids[5], ids[0], "bridge_gaps {bridge_gaps}: {ids:?}");
    }
    assert!(
        LinkOptions { bridge_gaps: MAX_BRIDGE_GAPS + 1, ..options }.validate().unwrap_err().contains("bridge_gaps")
    );
    assert!(ParticleLinker::new(options).finish().is_empty());
}

#[test]
fn assignment_by_groups_equals_one_matrix_of_them_all() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..200 {
        let (tracks, points) = (rng.random_range(1..30), rng.random_range(1..30));
        let mut edges = Vec::new();
        let mut cost = vec![f64::INFINITY; tracks * points];
        for t in 0..tracks {
            for p in 0..points {
                if rng.random_bool(0.08) {
                    let c: f64 = rng.random_range(0.0..1.0);
                    edges.push((t, p, c));
                    cost[t * points + p] = c;
                }
            }
        }
        let whole = crate::assign::assign(&cost, tracks, points, 1.0 + 1e-9);
        let grouped = crate::track::assign_by_groups(&edges, tracks, points);
        let total = |pairs: &[(usize, usize)]| pairs.iter().map(|&(t, p)| cost[t * points + p]).sum::<f64>();
        assert_eq!(whole.len(), grouped.len(), "as many pairs");
        assert!((total(&whole) - total(&grouped)).abs() < 1e-9, "the same total cost");
        let mut seen = std::collections::HashSet::new();
        assert!(grouped.iter().all(|&(t, p)| seen.insert((0, t)) && seen.insert((1, p))), "each once");
    }
}

/// `min_views` with straight rays: four cameras, the walk with a fifth of the views lost (so
/// that many markers are seen by two cameras only), each frame matched alone: with three
/// views asked for, the points are the full search's points of three or more views (larger
/// candidates are taken first), and none of fewer.
#[test]
fn the_fewest_views_leave_the_larger_points_as_they_were() {
    let volume = Volume::cube_on_floor(3.0);
    let rig = SimRig::around(4, Sensor::primas(60.0), &volume, RingLayout::default(), 3);
    let cameras = &rig.cameras;
    let scene = primas_sim::walk_scene(&volume, 1.0, 40, 100.0, 3);
    let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 3);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let options = CorrespondOptions::for_noise(0.1);
    let every = Matcher::new(cameras, options);
    let three = Matcher::new(cameras, CorrespondOptions { min_views: 3, ..options });
    let (mut two_view, mut compared) = (0, 0);
    for f in &obs {
        let centres: Vec<Vec<Vector2<f64>>> =
            f.iter().map(|c| c.iter().filter(|_| !rng.random_bool(0.2)).map(|o| o.pixel).collect()).collect();
        let all = every.frame(&centres, &[]);
        two_view += all.iter().filter(|p| p.views.len() == 2).count();
        let larger: Vec<&Point> = all.iter().filter(|p| p.views.len() >= 3).collect();
        let found = three.frame(&centres, &[]);
        assert_eq!(found.iter().collect::<Vec<_>>(), larger);
        compared += found.len();
    }
    assert!(two_view > 50 && compared > 300, "{two_view} two-view points, {compared} compared");
    let e = CorrespondOptions { min_views: 5, ..options }.validate(cameras).unwrap_err();
    assert!(e.contains("min_views 5") && e.contains("4 cameras"), "{e}");
    assert!(CorrespondOptions { min_views: 1, ..options }.validate(cameras).is_err());
}
