//! A simulated tank: four cameras in air look through an 8 mm glass wall at particles in
//! water. Triangulation through the multimedia model is as accurate as its covariance says;
//! a straight-ray calibration of the same views cannot fit them and leaves a bias.

use nalgebra::Vector2;
use primas_calib::plate::{PlateObservation, PlateOptions, refine_body};
use primas_calib::{Camera, DistortionModel, Exterior, Interior, Vec3, Window};
use primas_recon::{Rig, TriangulateOptions, View, triangulate};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

const NOISE_PX: f64 = 0.1;

fn tank_rig() -> Vec<Camera> {
    let window = Window {
        normal: [0.0, 0.0, -1.0],
        distance: 0.1, // the water side of the glass at z = −0.1 m
        thickness: 0.008,
        n_camera: 1.0,
        n_window: 1.49,
        n_object: 1.33,
    };
    [(-0.35, -0.2), (0.35, -0.2), (-0.35, 0.2), (0.35, 0.2)]
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| {
            let exterior =
                Exterior::look_at(Vec3::new(x, y, -0.7), Vec3::zeros(), Vec3::new(0.0, -1.0, 0.0)).expect("look at");
            let mut c =
                Camera::new(format!("cam{i}"), 1280, 1024, Interior::pinhole(2500.0, 2500.0, 640.0, 512.0), exterior);
            c.window = Some(window);
            c
        })
        .collect()
}

fn observe(cameras: &[Camera], x: &Vec3, rng: &mut impl Rng) -> Vec<View> {
    let noise = Normal::new(0.0, NOISE_PX).expect("normal");
    cameras
        .iter()
        .enumerate()
        .filter_map(|(c, cam)| {
            let p = cam.project(x)?;
            let seen = p + Vector2::new(noise.sample(rng), noise.sample(rng));
            cam.contains(&seen).then(|| View::new(cameras, c, seen).expect("undistorts"))
        })
        .collect()
}

/// A 7 × 7 × 3 calibration body filling the volume, seen by every camera with noise.
fn body_seen(cameras: &[Camera], rng: &mut impl Rng) -> (Vec<Vec3>, Vec<PlateObservation>) {
    let body: Vec<Vec3> = (0..147)
        .map(|k| {
            Vec3::new(
                -0.045 + 0.015 * (k % 7) as f64,
                -0.045 + 0.015 * (k / 7 % 7) as f64,
                -0.04 + 0.04 * (k / 49) as f64,
            )
        })
        .collect();
    let noise = Normal::new(0.0, NOISE_PX).expect("normal");
    let mut observations = Vec::new();
    for (c, cam) in cameras.iter().enumerate() {
        for (marker, x) in body.iter().enumerate() {
            let p = cam.project(x).expect("visible") + Vector2::new(noise.sample(rng), noise.sample(rng));
            observations.push(PlateObservation { camera: c, pose: 0, marker, pixel: p });
        }
    }
    (body, observations)
}

/// `cameras` with `change` made to each one's window.
fn with_windows(cameras: &[Camera], change: impl Fn(&mut Window)) -> Vec<Camera> {
    cameras
        .iter()
        .map(|c| {
            let mut c = c.clone();
            if let Some(w) = c.window.as_mut() {
                change(w);
            }
            c
        })
        .collect()
}

/// The root mean square of `values`.
fn rms(values: &[f64]) -> f64 {
    (values.iter().map(|x| x * x).sum::<f64>() / values.len() as f64).sqrt()
}

/// The RMS error, m, of `n` particles between the body's points seen through the `truth`
/// and triangulated with `cameras` (a calibration of them).
fn particle_error(truth: &[Camera], cameras: &[Camera], n: usize, rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let rig = Rig::new(cameras, NOISE_PX);
    let errors: Vec<f64> = (0..n)
        .map(|_| {
            let x = particle(rng);
            let views = observe(truth, &x, rng);
            let views: Vec<View> =
                views.iter().map(|v| View::new(cameras, v.camera, v.pixel).expect("undistorts")).collect();
            (triangulate(&rig, &views, &TriangulateOptions::default()).expect("triangulates").position - x).norm()
        })
        .collect();
    rms(&errors)
}

fn particle(rng: &mut impl Rng) -> Vec3 {
    Vec3::new(rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05), rng.random_range(-0.05..0.05))
}

/// 2,000 particles: the error against the truth has the size the covariance predicts.
#[test]
fn triangulation_through_the_window_matches_its_covariance() {
    let cameras = tank_rig();
    let rig = Rig::new(&cameras, NOISE_PX);
    let options = TriangulateOptions { sigma_px: NOISE_PX, ..TriangulateOptions::default() };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
    let (mut squared, mut predicted, mut nees, mut n) = (0.0, 0.0, 0.0, 0.0);
    for _ in 0..2000 {
        let x = particle(&mut rng);
        let views = observe(&cameras, &x, &mut rng);
        assert_eq!(views.len(), 4);
        let t = triangulate(&rig, &views, &options).expect("triangulates");
        let e = t.position - x;
        squared += e.norm_squared();
        predicted += t.covariance.trace();
        nees += (e.transpose() * t.covariance.try_inverse().expect("invertible") * e)[0] / 3.0;
        n += 1.0;
    }
    let ratio = (squared / predicted).sqrt();
    println!(
        "tank: RMS error {:.2} µm, predicted {:.2} µm (ratio {ratio:.3}), NEES/3 {:.3}",
        (squared / n).sqrt() * 1e6,
        (predicted / n).sqrt() * 1e6,
        nees / n
    );
    assert!((0.9..1.1).contains(&ratio), "ratio {ratio}");
    assert!((0.9..1.1).contains(&(nees / n)), "NEES {}", nees / n);
}

/// A calibration body in the tank seen through the glass: the multimedia model fits it to the
/// noise; straight rays with free interiors and Brown's terms cannot, and their particles
/// come out further off.
#[test]
fn straight_rays_cannot_fit_a_tank() {
    let truth = tank_rig();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (body, observations) = body_seen(&truth, &mut rng);
    let start: Vec<Camera> = truth
        .iter()
        .map(|c| Camera { exterior: c.exterior.perturbed(&[0.002, -0.001, 0.001, 0.002, 0.001, -0.003]), ..c.clone() })
        .collect();
    let options = PlateOptions { distortion: DistortionModel::BrownConrady, ..PlateOptions::default() };
    let modelled = refine_body(&body, &observations, &start, &options).expect("converges");
    let straight_start: Vec<Camera> = start.iter().map(|c| Camera { window: None, ..c.clone() }).collect();
    let straight = refine_body(&body, &observations, &straight_start, &options).expect("converges");
    let (with, without) = (rms(&modelled.rms_px), rms(&straight.rms_px));
    let (e_with, e_without) = (
        particle_error(&truth, &modelled.cameras, 500, &mut rng),
        particle_error(&truth, &straight.cameras, 500, &mut rng),
    );
    println!(
        "tank body: residual RMS {with:.3} px with the window, {without:.2} px with straight rays; particles \
         {:.1} µm vs {:.0} µm RMS off",
        e_with * 1e6,
        e_without * 1e6
    );
    assert!(with < 1.2 * NOISE_PX * 2f64.sqrt(), "{with} px");
    // Free interiors and Brown's terms absorb much of a flat window's effect, not its
    // dependence on depth: over twice the noise left, particles over twice as far off.
    assert!(without > 2.0 * with, "straight rays fit too well: {without} px");
    assert!(e_without > 2.0 * e_with, "{e_without} vs {e_with} m");
}

/// The window's position is a calibration parameter: started 5 mm off, the body calibration
/// estimates it within a few of its standard deviations and fits to the noise. From one view
/// of a body per camera it is weakly determined (std ~1 mm: the camera's distance and focal
/// length trade against it), which the reported std says.
#[test]
fn body_calibration_estimates_the_window() {
    let truth = tank_rig();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
    let (body, observations) = body_seen(&truth, &mut rng);
    let start = with_windows(&truth, |w| w.distance += 0.005);
    let held = PlateOptions { distortion: DistortionModel::Radial2, ..PlateOptions::default() };
    let fixed = refine_body(&body, &observations, &start, &held).expect("converges");
    let free =
        refine_body(&body, &observations, &start, &PlateOptions { refine_window: true, ..held }).expect("converges");
    for (c, (cam, t)) in free.cameras.iter().zip(&truth).enumerate() {
        let error = cam.window.expect("window").distance - t.window.expect("window").distance;
        let std = free.std[c].iter().find(|(n, _)| *n == "window").expect("window std").1;
        println!(
            "tank cam{c}: window found {:.1} µm off (std {:.1} µm); RMS {:.3} px, {:.3} px with it held 5 mm off",
            error * 1e6,
            std * 1e6,
            free.rms_px[c],
            fixed.rms_px[c]
        );
        assert!(error.abs() < 4.0 * std, "cam{c}: {error} m off, std {std}");
        // One glass: the four cameras move one position.
        assert_eq!(cam.window.expect("window").distance, free.cameras[0].window.expect("window").distance);
        assert!(free.rms_px[c] < 1.2 * NOISE_PX * 2f64.sqrt(), "cam{c}: {} px", free.rms_px[c]);
    }
}

/// The water's refractive index is a calibration parameter, one for all four cameras: started
/// at 1.345 (the truth 1.33; water's varies by parts in a thousand with its temperature and
/// the light), the body calibration finds it within a few standard deviations and fits to
/// the noise; held at 1.345 it leaves the residuals above it and the particles further off.
#[test]
fn body_calibration_estimates_the_water_index() {
    let truth = tank_rig();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(29);
    let (body, observations) = body_seen(&truth, &mut rng);
    let start = with_windows(&truth, |w| w.n_object = 1.345);
    let held = PlateOptions { distortion: DistortionModel::Radial2, ..PlateOptions::default() };
    let fixed = refine_body(&body, &observations, &start, &held).expect("converges");
    let free = refine_body(&body, &observations, &start, &PlateOptions { refine_object_index: true, ..held })
        .expect("converges");
    let index: Vec<f64> = free.cameras.iter().map(|c| c.window.expect("window").n_object).collect();
    let std = free.std[0].iter().find(|(n, _)| *n == "n_object").expect("n_object std").1;
    let (e_free, e_fixed) =
        (particle_error(&truth, &free.cameras, 300, &mut rng), particle_error(&truth, &fixed.cameras, 300, &mut rng));
    println!(
        "tank: water index found {:.5} (truth 1.33, std {std:.5}); RMS {:.3} px, {:.3} px with it held at 1.345; \
         particles {:.1} µm vs {:.1} µm RMS off",
        index[0],
        rms(&free.rms_px),
        rms(&fixed.rms_px),
        e_free * 1e6,
        e_fixed * 1e6
    );
    assert!(index.iter().all(|n| (n - index[0]).abs() < 1e-12), "one index for all: {index:?}");
    assert!((index[0] - 1.33).abs() < 4.0 * std && std < 0.005, "{} off, std {std}", index[0] - 1.33);
    assert!(rms(&free.rms_px) < 1.2 * NOISE_PX * 2f64.sqrt(), "{:?} px", free.rms_px);
    assert!(e_free < e_fixed, "particles {e_free} m off with the index free, {e_fixed} m held");
}

/// Resection through the window from four roughly coplanar body points and no starting
/// value: the exact camera back from exact pixels.
#[test]
fn cameras_resect_from_four_points_through_the_window() {
    let four = [
        Vec3::new(-0.04, -0.025, 0.008),
        Vec3::new(-0.04, 0.025, -0.008),
        Vec3::new(0.04, -0.02, 0.0),
        Vec3::new(0.035, 0.025, 0.008),
    ];
    for truth in tank_rig() {
        let pixels: Vec<Vector2<f64>> = four.iter().map(|x| truth.project(x).expect("visible")).collect();
        let blind = Camera { exterior: Exterior::from_rvec_tvec([0.0; 3], [0.0, 0.0, 1.0]), ..truth.clone() };
        let found = primas_calib::plate::resect(&blind, &four, &pixels).expect("resects");
        let apart = (found.exterior.centre() - truth.exterior.centre()).norm();
        assert!(apart < 1e-9, "{}: {apart} m", truth.name);
    }
}

/// A 30 mm dumbbell waved through the tank for 150 frames, seen by `cameras` with the noise,
/// and the start: the reference camera (0) as given, the others 10 mm and 1° off.
fn dumbbell_seen(cameras: &[Camera], seed: u64) -> (Vec<primas_calib::wand::StickObservation>, Vec<Camera>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, NOISE_PX).expect("normal");
    let mut observations = Vec::new();
    for frame in 0..150 {
        for (marker, x) in dumbbell_ends(&mut rng).iter().enumerate() {
            for (camera, cam) in cameras.iter().enumerate() {
                let p = cam.project(x).expect("visible") + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                observations.push(primas_calib::wand::StickObservation { frame, camera, marker, pixel: p });
            }
        }
    }
    let start = cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let off = if i == 0 { [0.0; 6] } else { [0.017, -0.01, 0.012, 0.01, -0.008, 0.01] };
            Camera { exterior: c.exterior.perturbed(&off), ..c.clone() }
        })
        .collect();
    (observations, start)
}

/// The dumbbell's length, m.
const DUMBBELL_M: f64 = 0.03;

/// How far the farthest of `cameras` stands from its true place, m.
fn farthest_centre(cameras: &[Camera], truth: &[Camera]) -> f64 {
    cameras.iter().zip(truth).map(|(a, b)| (a.exterior.centre() - b.exterior.centre()).norm()).fold(0.0, f64::max)
}

/// The dumbbell's two ends in one frame: anywhere in most of the particles' volume, turned
/// any way.
fn dumbbell_ends(rng: &mut impl Rng) -> [Vec3; 2] {
    let centre = particle(rng) * 0.8;
    let d =
        Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize();
    [centre - d * (DUMBBELL_M / 2.0), centre + d * (DUMBBELL_M / 2.0)]
}

/// The wand score, %: the wand length's std over its mean.
fn score(c: &primas_calib::wand::WandCalibration) -> f64 {
    let (mean, std) = c.wand_length.expect("wand length");
    100.0 * std / mean
}

/// A dumbbell (OpenPTV's wand) waved through the tank: the wand calibration refines the
/// cameras through the window from a start centimetres off, to the wand length's noise; with
/// straight rays the same data leave a wand score several times worse.
#[test]
fn dumbbell_calibration_through_the_window() {
    use primas_calib::wand::{WandOptions, calibrate_wand};
    let truth = tank_rig();
    let length = DUMBBELL_M;
    let (observations, start) = dumbbell_seen(&truth, 31);
    let options = WandOptions { start_from_given: true, ..WandOptions::default() };
    let cal = calibrate_wand(&start, &observations, &[0.0, length], &options).expect("calibrates");
    let (mean, std) = cal.wand_length.expect("wand length");
    let worst = farthest_centre(&cal.cameras, &truth);
    let straight: Vec<Camera> = start.iter().map(|c| Camera { window: None, ..c.clone() }).collect();
    let flat = calibrate_wand(&straight, &observations, &[0.0, length], &options).expect("calibrates");
    let (flat_mean, flat_std) = flat.wand_length.expect("wand length");
    println!(
        "tank dumbbell: wand {:.3} ± {:.1} µm ({:.3} %), cameras within {:.0} µm; straight rays {:.3} ± {:.1} µm ({:.3} %)",
        mean * 1000.0,
        std * 1e6,
        100.0 * std / mean,
        worst * 1e6,
        flat_mean * 1000.0,
        flat_std * 1e6,
        100.0 * flat_std / flat_mean
    );
    assert!(worst < 1e-3, "cameras {worst} m off");
    assert!(100.0 * std / mean < 0.5, "wand score {}", 100.0 * std / mean);
    assert!(flat_std > 2.0 * std, "straight rays: {flat_std} vs {std}");
}

/// The dumbbell calibration estimates the water's index too (one for the four windows):
/// started at 1.345 with the cameras off as above, it finds the truth, 1.33, within a few
/// standard deviations, the wand to its noise.
#[test]
fn dumbbell_calibration_estimates_the_water_index() {
    use primas_calib::wand::{WandOptions, calibrate_wand};
    let truth = tank_rig();
    let (observations, start) = dumbbell_seen(&truth, 37);
    let start = with_windows(&start, |w| w.n_object = 1.345);
    let options = WandOptions { start_from_given: true, refine_object_index: true, ..WandOptions::default() };
    let cal = calibrate_wand(&start, &observations, &[0.0, DUMBBELL_M], &options).expect("calibrates");
    let held = calibrate_wand(
        &start,
        &observations,
        &[0.0, DUMBBELL_M],
        &WandOptions { refine_object_index: false, ..options },
    )
    .expect("calibrates");
    let index: Vec<f64> = cal.cameras.iter().map(|c| c.window.expect("window").n_object).collect();
    let std = cal.std[0].iter().find(|(n, _)| *n == "n_object").expect("n_object std").1;
    println!(
        "tank dumbbell: water index found {:.5} (truth 1.33, std {std:.5}); wand score {:.3} %, {:.3} % with it held at 1.345",
        index[0],
        score(&cal),
        score(&held)
    );
    assert!(index.iter().all(|n| (n - index[0]).abs() < 1e-12), "one index for all: {index:?}");
    assert!((index[0] - 1.33).abs() < 4.0 * std && std < 0.005, "{} off, std {std}", index[0] - 1.33);
    assert!(score(&cal) < 0.5 && score(&cal) < score(&held), "{} % vs {} %", score(&cal), score(&held));
}

/// The dumbbell calibration estimates the window's position too: the four cameras look
/// through one glass, so they move one position. Started 5 mm off (the cameras 10 mm and 1°
/// off as above), it finds the truth within a few standard deviations; held there, the wand
/// score is worse.
#[test]
fn dumbbell_calibration_estimates_the_window() {
    use primas_calib::wand::{WandOptions, calibrate_wand};
    let truth = tank_rig();
    let (observations, start) = dumbbell_seen(&truth, 41);
    let start = with_windows(&start, |w| w.distance += 0.005);
    let options = WandOptions { start_from_given: true, refine_window: true, ..WandOptions::default() };
    let cal = calibrate_wand(&start, &observations, &[0.0, DUMBBELL_M], &options).expect("calibrates");
    let held =
        calibrate_wand(&start, &observations, &[0.0, DUMBBELL_M], &WandOptions { refine_window: false, ..options })
            .expect("calibrates");
    let found: Vec<f64> = cal.cameras.iter().map(|c| c.window.expect("window").distance).collect();
    let std = cal.std[0].iter().find(|(n, _)| *n == "window").expect("window std").1;
    let error = found[0] - truth[0].window.expect("window").distance;
    println!(
        "tank dumbbell: window found {:.1} µm off (std {:.1} µm); wand score {:.3} %, {:.3} % with it held 5 mm off",
        error * 1e6,
        std * 1e6,
        score(&cal),
        score(&held)
    );
    assert!(found.iter().all(|d| (d - found[0]).abs() < 1e-12), "one glass, one position: {found:?}");
    assert!(error.abs() < 4.0 * std && std < 1e-3, "{error} m off, std {std}");
    assert!(score(&cal) < 0.5 && score(&cal) < score(&held), "{} % vs {} %", score(&cal), score(&held));
}

/// Correspondence through the window by epipolar curves at the noise's tolerance: 300
/// particles in the tank, 4 cameras, unlabeled and shuffled: nearly every particle found from
/// its own four images, hardly a ghost.
#[test]
fn particles_correspond_by_epipolar_curves() {
    use rand::seq::SliceRandom;
    let cameras = tank_rig();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
    let noise = Normal::new(0.0, NOISE_PX).expect("normal");
    let particles: Vec<Vec3> = (0..300).map(|_| particle(&mut rng)).collect();
    // Per camera: the shuffled images and, for each, the particle it is of.
    let mut centres = Vec::new();
    let mut owner = Vec::new();
    for cam in &cameras {
        let mut seen: Vec<(Vector2<f64>, usize)> = particles
            .iter()
            .enumerate()
            .map(|(k, x)| {
                (cam.project(x).expect("visible") + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)), k)
            })
            .collect();
        seen.shuffle(&mut rng);
        centres.push(seen.iter().map(|s| s.0).collect::<Vec<_>>());
        owner.push(seen.iter().map(|s| s.1).collect::<Vec<_>>());
    }
    let options = primas_recon::CorrespondOptions {
        volume: Some([Vec3::repeat(-0.06), Vec3::repeat(0.06)]),
        ..primas_recon::CorrespondOptions::for_noise(NOISE_PX)
    };
    let matcher = primas_recon::Matcher::new(&cameras, options);
    let points = matcher.frame(&centres, &[]);
    let right = points
        .iter()
        .filter(|p| {
            p.views.len() == 4 && p.views.iter().all(|&(c, k)| owner[c][k] == owner[p.views[0].0][p.views[0].1])
        })
        .count();
    let ghosts = points
        .iter()
        .filter(|p| p.views.iter().any(|&(c, k)| owner[c][k] != owner[p.views[0].0][p.views[0].1]))
        .count();
    println!("tank: {right} of 300 particles from their own four images, {ghosts} ghosts, {} points", points.len());
    assert!(right >= 290, "{right} right");
    assert!(ghosts <= 3, "{ghosts} ghosts");
}

/// A dumbbell waved through a tank filmed through two opposite walls (two cameras behind each,
/// 10 mm glass, cameras 40° off the walls' normal), σ = 0.3 px and 1 % of the points 36 px
/// off: the automatic start needs no cameras' positions. It assumes straight rays, which
/// place the cameras close enough for the solve through the windows to reach the data's noise
/// (the same data with straight rays throughout: a wand score of 5.0 %).
#[test]
fn dumbbell_calibration_through_two_walls_needs_no_start() {
    use primas_calib::wand::{WandOptions, calibrate_wand};
    const NOISE: f64 = 0.3;
    let truth: Vec<Camera> = [(-0.45, -0.2, -1.0), (0.45, -0.2, -1.0), (-0.45, 0.2, 1.0), (0.45, 0.2, 1.0)]
        .iter()
        .enumerate()
        .map(|(i, &(x, y, side))| {
            let exterior = Exterior::look_at(Vec3::new(x, y, 0.7 * side), Vec3::zeros(), Vec3::new(0.0, -1.0, 0.0))
                .expect("look at");
            let mut c =
                Camera::new(format!("cam{i}"), 1280, 1024, Interior::pinhole(2500.0, 2500.0, 640.0, 512.0), exterior);
            c.window = Some(Window {
                normal: [0.0, 0.0, side],
                distance: 0.1,
                thickness: 0.010,
                n_camera: 1.0,
                n_window: 1.49,
                n_object: 1.33,
            });
            c
        })
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, NOISE).expect("normal");
    let (mut observations, mut gross) = (Vec::new(), Vec::new());
    for frame in 0..300 {
        for (marker, x) in dumbbell_ends(&mut rng).iter().enumerate() {
            for (camera, cam) in truth.iter().enumerate() {
                let Some(p) = cam.project(x) else { continue };
                let mut pixel = p + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                if rng.random_range(0.0..1.0) < 0.01 {
                    pixel += Vector2::new(30.0, -20.0);
                    gross.push(observations.len());
                }
                observations.push(primas_calib::wand::StickObservation { frame, camera, marker, pixel });
            }
        }
    }
    // Interiors and windows known (a lens's data sheet, the tank's drawing); where the
    // cameras stand is what the wand finds.
    let cal = calibrate_wand(&truth, &observations, &[0.0, DUMBBELL_M], &WandOptions::default()).expect("calibrates");
    let worst = farthest_centre(&cal.cameras, &truth);
    let named = gross.iter().filter(|i| cal.outliers.binary_search(i).is_ok()).count();
    println!(
        "two walls, no start: wand score {:.3} %, cameras within {:.3} mm, RMS {:?} px, {named} of {} gross errors \
         named",
        score(&cal),
        worst * 1000.0,
        cal.rms_px,
        gross.len()
    );
    assert!(worst < 1e-3, "cameras {worst} m off");
    assert!(score(&cal) < 0.6, "wand score {} %", score(&cal));
    assert!(named * 10 >= gross.len() * 9, "{named} of {} gross errors named", gross.len());
    assert!(cal.outliers.len() < 2 * gross.len() + 10, "{} points named outliers", cal.outliers.len());
}
