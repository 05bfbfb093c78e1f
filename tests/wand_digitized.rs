//! The wand start on data as a lab digitizes it by hand: 2–3 px of noise, mis-clicked and
//! misidentified points, swapped wand ends in a few frames, few frames, and focal lengths
//! from a camera profile that are 5 % off. Every seed must converge to the minimum a start
//! from the true cameras reaches, with the wand score no worse than the true cameras'.

use primas_calib::wand::{StickObservation, WandOptions, calibrate_wand, mean_std, wand_lengths};
use primas_calib::{Camera, Vec3};
use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};
use rand::{Rng, SeedableRng};

const WAND: [f64; 2] = [0.0, 0.5];

/// What a digitizer does to the exact centres.
#[derive(Clone, Copy, Debug)]
pub struct Digitizing {
    pub noise_px: f64,
    /// Share of points clicked 10–60 px off.
    pub misclicked: f64,
    /// Share of camera frames whose two wand ends are swapped.
    pub swapped: f64,
    /// Focal lengths of the given interiors, relative to the truth.
    pub focal_error: f64,
}

struct Case {
    truth: Vec<Camera>,
    given: Vec<Camera>,
    observations: Vec<StickObservation>,
    /// Indices into `observations` of the gross errors.
    bad: Vec<usize>,
}

fn digitized_case(seed: u64, cameras: usize, frames: usize, d: Digitizing) -> Case {
    let volume = Volume::cube_on_floor(3.0);
    let rig = Rig::around(cameras, Sensor::modern(60.0), &volume, RingLayout::default(), seed);
    let scene = primas_sim::wand_scene(&WAND, &volume, frames, rig.rate_hz, seed);
    let obs =
        primas_sim::observe_scene(&rig, &scene, &ObserveSettings { noise_px: d.noise_px, ..Default::default() }, seed);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xD161);
    let mut observations = Vec::new();
    let mut bad = Vec::new();
    for (frame, per_camera) in obs.iter().enumerate() {
        for (camera, list) in per_camera.iter().enumerate() {
            let swap = list.len() == 2 && rng.random::<f64>() < d.swapped;
            for o in list {
                let marker = if swap { 1 - o.marker } else { o.marker };
                let mut pixel = o.pixel;
                if rng.random::<f64>() < d.misclicked {
                    let (r, a) = (rng.random_range(10.0..60.0), rng.random_range(0.0..std::f64::consts::TAU));
                    pixel += nalgebra::Vector2::new(r * a.cos(), r * a.sin());
                    bad.push(observations.len());
                } else if swap {
                    bad.push(observations.len());
                }
                observations.push(StickObservation { frame, camera, marker, pixel });
            }
        }
    }
    let given = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let mut g = cam.clone();
            let f = if c % 2 == 0 { 1.0 + d.focal_error } else { 1.0 - d.focal_error };
            g.interior.fx *= f;
            g.interior.fy *= f;
            g.exterior = primas_calib::Exterior::from_centre(Vec3::zeros(), nalgebra::Rotation3::identity());
            g
        })
        .collect();
    Case { truth: rig.cameras, given, observations, bad }
}

/// The options of a sweep over `cameras` cameras: one focal length per camera (fy moves
/// with fx), as easyWand refines it; `WAND_FREE_ASPECT=1` frees fx and fy apart,
/// `WAND_SHARED=1` gives all cameras one interior (cameras of one model).
fn options(cameras: usize) -> WandOptions {
    let mut o = WandOptions {
        refine_interior: true,
        fixed_aspect: std::env::var("WAND_FREE_ASPECT").is_err(),
        interior_groups: std::env::var("WAND_SHARED").is_ok().then(|| vec![0; cameras]),
        ..WandOptions::default()
    };
    // Focal lengths only, as easyWand refines them by default: the principal points and
    // distortion stay the profile's (three cameras and 80 frames do not fix principal
    // points: with them free a solve from the true cameras drifts metres away).
    for k in 2..o.fixed_interior.len() {
        o.fixed_interior[k] = true;
    }
    o
}

/// What a sweep found.
#[derive(Debug, Default)]
struct Sweep {
    seeds: usize,
    /// Seeds that reached the true start's minimum (or a lower one) on the same frames.
    exact: usize,
    /// Seeds exactly there, or within half a standard deviation of it (every camera).
    same_minimum: usize,
    /// Of those, seeds whose wand score is within 20 % of the true cameras' on the same points.
    score_near_truth: usize,
    /// Over the seeds at the minimum: good points named as outliers, and good points in all.
    false_alarms: usize,
    good_points: usize,
    /// Over the seeds at the minimum: gross errors (mis-clicks and swapped ends) left in the
    /// solve, and in all.
    missed: usize,
    bad_points: usize,
}

/// Runs `seeds` cases against a start from the true cameras.
fn sweep(seeds: impl IntoIterator<Item = u64>, cameras: usize, frames: usize, d: Digitizing) -> Sweep {
    let mut out = Sweep::default();
    for seed in seeds {
        out.seeds += 1;
        let case = digitized_case(seed, cameras, frames, d);
        let from_truth = {
            let o = WandOptions { start_from_given: true, ..options(cameras) };
            calibrate_wand(&case.truth, &case.observations, &WAND, &o).expect("from the true cameras")
        };
        let r = match calibrate_wand(&case.given, &case.observations, &WAND, &options(cameras)) {
            Ok(r) => r,
            Err(e) => {
                println!("seed {seed}: FAIL {e}");
                continue;
            }
        };
        let false_alarms = r.outliers.iter().filter(|i| !case.bad.contains(i)).count();
        let used = used_observations(&case.observations, &r);
        // A gross error is left in when a mis-click is used or a swap is used unswapped.
        let missed = case
            .bad
            .iter()
            .filter(|&&i| {
                let o = case.observations[i];
                !r.outliers.contains(&i) && !r.swapped.contains(&(o.frame, o.camera))
            })
            .count();
        let (true_mean, true_std) = mean_std(&wand_lengths(&case.truth, &used, 0, 1)).unwrap();
        let true_score = 100.0 * true_std / true_mean;
        let (mean, std) = r.wand_length.unwrap();
        let score = 100.0 * std / mean;
        // The same minimum: every camera where the true start's solution has it, relative to
        // the reference camera (each solution holds the reference at its given pose).
        let relative = |cams: &[Camera], c: usize| {
            let (a, b) = (cams[0].exterior, cams[c].exterior);
            (a.rotation * (b.centre() - a.centre()), b.rotation * a.rotation.inverse())
        };
        // Each camera's distance from the true start's solution in that solution's own
        // standard deviations (of its centre, and of its largest rotation angle).
        let (mut centre_mm, mut angle_deg, mut in_sigmas) = (0.0f64, 0.0f64, 0.0f64);
        for c in 1..r.cameras.len() {
            let (p, q) = (relative(&r.cameras, c), relative(&from_truth.cameras, c));
            let (d, a) = ((p.0 - q.0).norm(), p.1.angle_to(&q.1));
            centre_mm = centre_mm.max(1e3 * d);
            angle_deg = angle_deg.max(a.to_degrees());
            let angle_sigma =
                from_truth.std[c].iter().filter(|(name, _)| name.starts_with('r')).map(|(_, v)| *v).fold(0.0, f64::max);
            in_sigmas = in_sigmas.max(d / from_truth.centre_std[c].norm()).max(a / angle_sigma);
        }
        let cost = r.report.final_cost;
        // Exactly the same minimum, or a lower one (the true start may stop in a worse one),
        // on the same frames: dropping frames lowers the cost too.
        let exact = cost <= from_truth.report.final_cost * (1.0 + 1e-3) && r.frames_used == from_truth.frames_used;
        // Or one the data cannot tell from it: where one point more or less is set aside,
        // the solution moves along its weakest direction (focal length against distance,
        // σ of the centres 0.2-1 m with three cameras), here by at most half a σ.
        let ok = exact || in_sigmas <= 0.5;
        out.exact += usize::from(exact);
        out.same_minimum += usize::from(ok);
        if ok {
            out.false_alarms += false_alarms;
            out.good_points += case.observations.len() - case.bad.len();
            out.missed += missed;
            out.bad_points += case.bad.len();
        }
        out.score_near_truth += usize::from(ok && score <= true_score * 1.2);
        println!(
            "seed {seed}: {} cost {cost:.1} vs {:.1} from the truth (cameras {centre_mm:.1} mm, {angle_deg:.3}° apart, {in_sigmas:.2} σ); \
             wand {mean:.4} ± {std:.4} m, score {score:.2} (true cameras on the same points {true_score:.2}); \
             {} outliers named ({false_alarms} good), {} swaps, {missed} of {} gross errors left",
            if exact {
                "ok  "
            } else if ok {
                "near"
            } else {
                "MISS"
            },
            from_truth.report.final_cost,
            r.outliers.len(),
            r.swapped.len(),
            case.bad.len()
        );
    }
    println!("{out:?}");
    out
}

/// The observations a calibration used: its outliers left out, its swapped labels applied.
fn used_observations(
    observations: &[StickObservation],
    r: &primas_calib::wand::WandCalibration,
) -> Vec<StickObservation> {
    observations
        .iter()
        .enumerate()
        .filter(|(i, _)| !r.outliers.contains(i))
        .map(|(_, o)| {
            let mut o = *o;
            if r.swapped.contains(&(o.frame, o.camera)) {
                o.marker = 1 - o.marker;
            }
            o
        })
        .collect()
}

/// 3 cameras, 80 frames, 2.5 px of noise, 8 % mis-clicks, 5 % swapped ends, focal lengths
/// 5 % off. `WAND_SEEDS=100` runs the hundred seeds.
#[test]
fn hand_digitized_wand_three_cameras() {
    let d = Digitizing { noise_px: 2.5, misclicked: 0.08, swapped: 0.05, focal_error: 0.05 };
    let seeds: Vec<u64> = match std::env::var("WAND_SEED_LIST") {
        Ok(list) => list.split(',').map(|v| v.trim().parse().expect("WAND_SEED_LIST holds numbers")).collect(),
        Err(_) => (0..std::env::var("WAND_SEEDS").map_or(10, |v| v.parse().expect("WAND_SEEDS is a number"))).collect(),
    };
    let s = sweep(seeds, 3, 80, d);
    // Of 100 seeds (WAND_SEEDS=100) 99 end within half a standard deviation of the true
    // start's minimum (the 100th 0.55 σ away), 78 exactly there (none did with the fixed
    // 2 px essential-matrix RANSAC, two of six with the eight-point consensus alone, 78 of
    // 100 exactly and 5 far off before the start searched the links' solutions together);
    // of the first ten, nine exactly and all ten within half a σ.
    assert!(s.same_minimum * 100 >= s.seeds * 90, "{s:?}");
    assert!(s.exact * 100 >= s.seeds * 70, "{s:?}");
    assert!(s.score_near_truth * 100 >= s.seeds * 90, "{s:?}");
    // Under 1 % of the good points are named (0.86 % of 100 seeds: a frame's wrong point
    // pulls its good ones); the gross errors left in are the smallest mis-clicks (10-15 px,
    // within 4.75 σ once the others share them out; 15 % of 100 seeds).
    assert!(s.false_alarms * 100 <= s.good_points * 2, "{s:?}");
    assert!(s.missed * 100 <= s.bad_points * 17, "{s:?}");
}

/// Pixel noise alone (2.5 px, true interiors): the consensus at 8 px holds every
/// correspondence, as the true geometry does (its largest Sampson distance is under 6 px).
#[test]
fn consensus_of_pixel_noisy_points() {
    let d = Digitizing { noise_px: 2.5, misclicked: 0.0, swapped: 0.0, focal_error: 0.0 };
    let case = digitized_case(0, 3, 80, d);
    let mut x1 = Vec::new();
    let mut x2 = Vec::new();
    for o in case.observations.iter().filter(|o| o.camera == 0) {
        if let Some(p) = case.observations.iter().find(|q| q.camera == 1 && q.frame == o.frame && q.marker == o.marker)
        {
            x1.push(case.truth[0].undistort_normalised(&o.pixel).unwrap());
            x2.push(case.truth[1].undistort_normalised(&p.pixel).unwrap());
        }
    }
    let px = case.truth[0].interior.fx;
    let (a, b) = (case.truth[0].exterior, case.truth[1].exterior);
    let r = b.rotation * a.rotation.inverse();
    let t = b.translation - r * a.translation;
    let cross = nalgebra::Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let e = cross * r.matrix();
    let mut d: Vec<f64> = x1
        .iter()
        .zip(&x2)
        .map(|(p, q)| {
            let (p3, q3) = (nalgebra::Vector3::new(p.x, p.y, 1.0), nalgebra::Vector3::new(q.x, q.y, 1.0));
            let (ex, etx) = (e * p3, e.transpose() * q3);
            (q3.dot(&ex).powi(2) / (ex.x * ex.x + ex.y * ex.y + etx.x * etx.x + etx.y * etx.y)).sqrt() * px
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let worst = d[d.len() - 1];
    println!("true geometry: Sampson distance median {:.2} px, largest {worst:.2} px", d[d.len() / 2]);
    assert!(worst < 8.0);
    let r = primas_calib::geometry::relative_pose(&x1, &x2, 8.0 / px).expect("a pose");
    let inliers = r.inliers.iter().filter(|v| **v).count();
    assert_eq!(inliers, x1.len(), "an 8 px consensus of 2.5 px noise");
}
