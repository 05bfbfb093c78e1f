//! Plate (SMAC) calibration on the sim and on Zhang's real data.

use std::path::Path;

use nalgebra::{Rotation3, Vector2};
use primas_calib::plate::{PlateObservation, PlateOptions, calibrate_plate};
use primas_calib::{Camera, DistortionModel, Exterior, Vec3};
use primas_sim::{ObserveSettings, Plate, Rig, RingLayout, Sensor, Volume};

// Its blobs are for the particle tests.
#[allow(dead_code)]
#[path = "support/myptv.rs"]
mod myptv;

struct Case {
    truth: Vec<Camera>,
    plate: Vec<Vec3>,
    observations: Vec<PlateObservation>,
    /// World ← plate frame at pose 0 (the calibration's world frame).
    pose0: (Rotation3<f64>, Vec3),
}

fn sim_case(seed: u64, cameras: usize, poses: usize, noise: f64) -> Case {
    let volume = Volume::cube_on_floor(3.0);
    let rig =
        Rig::around(cameras, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, seed);
    let plate = Plate { spacing: 0.08, marker_radius: 0.01, ..Plate::default() };
    let (scene, true_poses) = primas_sim::plate_scene(&plate, &rig, &volume, poses, seed);
    let obs = primas_sim::observe_scene(
        &rig,
        &scene,
        &ObserveSettings { noise_px: noise, ..ObserveSettings::default() },
        seed,
    );
    let mut observations = Vec::new();
    for (p, frame) in obs.iter().enumerate() {
        for (c, cam) in frame.iter().enumerate() {
            for o in cam {
                observations.push(PlateObservation { camera: c, pose: p, marker: o.marker, pixel: o.pixel });
            }
        }
    }
    Case {
        truth: rig.cameras,
        plate: plate.points(),
        observations,
        pose0: (true_poses[0].rotation, true_poses[0].translation),
    }
}

/// The true camera expressed in the calibration's world frame (the plate at pose 0).
fn truth_in_plate_frame(cam: &Camera, pose0: &(Rotation3<f64>, Vec3)) -> Exterior {
    // X_cam = R (R0 X_p + t0) + t
    let rotation = cam.exterior.rotation * pose0.0;
    let translation = cam.exterior.rotation * pose0.1 + cam.exterior.translation;
    Exterior { rotation, translation }
}

#[test]
fn six_cameras_twelve_poses_residual_equals_noise() {
    let sigma = 0.1;
    let case = sim_case(1, 6, 12, sigma);
    let sizes = vec![(604, 288); 6];
    let result = calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()).unwrap();
    let rows = result.report.residual_count as f64;
    let per_axis = (result.report.final_cost / rows).sqrt();
    let expected = sigma * (1.0 - result.report.parameter_count as f64 / rows).sqrt();
    eprintln!(
        "plate: {} observations, {} iterations, per-axis RMS {per_axis:.4} px (expected {expected:.4}), RMS distance per camera {:?}",
        case.observations.len(),
        result.report.iterations.len(),
        result.rms_px
    );
    assert!((per_axis / expected - 1.0).abs() < 0.05, "{per_axis} vs {expected}");
    for (est, truth) in result.cameras.iter().zip(&case.truth) {
        assert!((est.interior.fx - truth.interior.fx).abs() < 5.0, "fx {} vs {}", est.interior.fx, truth.interior.fx);
        let t = truth_in_plate_frame(truth, &case.pose0);
        let d = (est.exterior.centre() - t.centre()).norm();
        assert!(d < 0.03, "centre off by {d} m: {} vs {}", est.exterior.centre(), t.centre());
    }
}

#[test]
fn reported_std_is_honest_over_many_seeds() {
    let sigma = 0.1;
    let (mut sum2, mut n) = (0.0, 0usize);
    let mut converged = 0;
    for seed in 0..50 {
        let case = sim_case(100 + seed, 6, 12, sigma);
        let sizes = vec![(604, 288); 6];
        let result = match calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("seed {}: {e}", 100 + seed);
                continue;
            }
        };
        converged += 1;
        let before = sum2;
        let n_before = n;
        for ((est, truth), std) in result.cameras.iter().zip(&case.truth).zip(&result.std) {
            let v = est.interior.to_vector();
            let tv = truth.interior.to_vector();
            for (name, s) in std {
                let i = match *name {
                    "fx" => 0,
                    "fy" => 1,
                    "cx" => 2,
                    "cy" => 3,
                    "k1" => 4,
                    "k2" => 5,
                    _ => continue,
                };
                sum2 += ((v[i] - tv[i]) / s).powi(2);
                n += 1;
            }
        }
        let seed_rms = ((sum2 - before) / (n - n_before) as f64).sqrt();
        if seed_rms > 2.0 {
            eprintln!(
                "seed {}: normalised RMS {seed_rms:.2}, {} iterations, converged {}, cost {:.4} -> {:.4}",
                100 + seed,
                result.report.iterations.len(),
                result.report.converged,
                result.report.initial_cost,
                result.report.final_cost
            );
        }
    }
    let rms = (sum2 / n as f64).sqrt();
    eprintln!("50 seeds: {converged} converged; RMS of (error / reported std) over {n} interior parameters: {rms:.3}");
    assert_eq!(converged, 50);
    assert!((0.8..=1.25).contains(&rms), "{rms}");
}

#[test]
fn too_few_poses_is_a_clear_error() {
    let case = sim_case(2, 2, 2, 0.1);
    let err = calibrate_plate(&case.plate, &case.observations, &[(604, 288); 2], &PlateOptions::default()).unwrap_err();
    assert!(err.to_string().contains("at least 3 are needed"), "{err}");
    let bad = [PlateObservation { camera: 5, pose: 0, marker: 0, pixel: Vector2::new(1.0, 1.0) }];
    let err = calibrate_plate(&case.plate, &bad, &[(604, 288)], &PlateOptions::default()).unwrap_err();
    assert!(err.to_string().contains("observation 0: camera 5 does not exist"), "{err}");
}

/// Zhang's real plate data: ours at or below OpenCV's 0.337 px RMS, intrinsics near his.
#[test]
fn zhang_1998_data() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/zhang1998-planar");
    let dir =
        if dir.exists() { dir } else { Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/zhang1998-planar") };
    if !dir.exists() {
        eprintln!("SKIPPED: {} is absent", dir.display());
        return;
    }
    let numbers = |name: &str| -> Vec<f64> {
        std::fs::read_to_string(dir.join(name)).unwrap().split_whitespace().map(|t| t.parse().unwrap()).collect()
    };
    let model = numbers("Model.txt");
    let plate: Vec<Vec3> = model.chunks(2).map(|m| Vec3::new(m[0], m[1], 0.0)).collect();
    let mut observations = Vec::new();
    for view in 0..5 {
        let data = numbers(&format!("data{}.txt", view + 1));
        for (k, d) in data.chunks(2).enumerate() {
            observations.push(PlateObservation { camera: 0, pose: view, marker: k, pixel: Vector2::new(d[0], d[1]) });
        }
    }
    let opts = PlateOptions { distortion: DistortionModel::Radial2, ..PlateOptions::default() };
    let r = calibrate_plate(&plate, &observations, &[(640, 480)], &opts).unwrap();
    let i = r.cameras[0].interior;
    eprintln!(
        "Zhang 1998: RMS {:.4} px; fx {:.2} fy {:.2} cx {:.2} cy {:.2} k1 {:.5} k2 {:.5}; std {:?}",
        r.rms_px[0], i.fx, i.fy, i.cx, i.cy, i.distortion.k1, i.distortion.k2, r.std[0]
    );
    assert!(r.rms_px[0] <= 0.337, "{}", r.rms_px[0]);
    for (ours, zhang) in [(i.fx, 832.5), (i.fy, 832.53), (i.cx, 303.959), (i.cy, 206.585)] {
        assert!((ours - zhang).abs() < 1.0, "{ours} vs {zhang}");
    }
}

#[test]
fn plates_are_identified_from_unlabeled_centres() {
    let volume = Volume::cube_on_floor(3.0);
    let rig = Rig::around(6, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, 3);
    let plate = Plate { spacing: 0.08, marker_radius: 0.01, ..Plate::default() };
    let (scene, _) = primas_sim::plate_scene(&plate, &rig, &volume, 40, 3);
    let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 3);
    let mut rng = 12345u64;
    let mut next = || {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (rng >> 33) as f64 / (1u64 << 31) as f64
    };
    let (mut views, mut found, mut wrong, mut identified) = (0, 0, 0, 0);
    for frame in &obs {
        for cam in frame {
            if cam.len() < 48 {
                continue; // partial views: the orientation marker may be missing
            }
            views += 1;
            // Drop three markers (not the orientation one), add three reflections, shuffle.
            let mut blobs: Vec<(Vector2<f64>, f64, Option<usize>)> = cam
                .iter()
                .map(|o| (o.pixel, std::f64::consts::PI * o.radius_px.x * o.radius_px.y, Some(o.marker)))
                .collect();
            for _ in 0..3 {
                let k = 1 + (next() * (blobs.len() - 1) as f64) as usize;
                blobs.remove(k);
            }
            for _ in 0..3 {
                blobs.push((Vector2::new(next() * 604.0, next() * 288.0), blobs[5].1, None));
            }
            blobs.sort_by(|a, b| a.0.x.total_cmp(&b.0.x));
            let centres: Vec<Vector2<f64>> = blobs.iter().map(|b| b.0).collect();
            let areas: Vec<f64> = blobs.iter().map(|b| b.1).collect();
            let Some(ids) = primas_calib::plate::identify_plate(&centres, &areas, 6, 8) else { continue };
            let (f0, w0) = (found, wrong);
            for (m, k) in ids.iter().enumerate() {
                if let Some(k) = k {
                    if blobs[*k].2 == Some(m) {
                        found += 1;
                    } else {
                        wrong += 1;
                    }
                }
            }
            identified += usize::from(found - f0 == 45 && wrong == w0);
        }
    }
    eprintln!(
        "plate found in {identified} of {views} whole views (3 markers dropped + 3 extra blobs each): {found} markers right, {wrong} wrong"
    );
    assert!(views >= 20);
    assert_eq!(wrong, 0);
    assert!(identified * 100 >= views * 95, "{identified} of {views} views");
    assert!(found >= views * 45 * 95 / 100, "{found} of {}", views * 45);
}

#[test]
fn robust_loss_resists_gross_outliers_and_names_them() {
    use primas_calib::lsq::{Loss, SolveOptions};
    let mut case = sim_case(7, 4, 12, 0.1);
    // Two percent of the centres are reflections 8–20 px away from the true marker image.
    let mut corrupted = Vec::new();
    for (i, o) in case.observations.iter_mut().enumerate() {
        if i % 50 == 17 {
            let a = i as f64 * 0.7;
            o.pixel += Vector2::new(a.cos(), a.sin()) * (8.0 + (i % 13) as f64);
            corrupted.push((o.camera, o.pose, o.marker));
        }
    }
    let sizes = vec![(604, 288); 4];
    let plain = calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()).unwrap();
    let opts = PlateOptions {
        solve: SolveOptions { loss: Loss::Huber(0.3), ..SolveOptions::default() },
        ..PlateOptions::default()
    };
    let robust = calibrate_plate(&case.plate, &case.observations, &sizes, &opts).unwrap();
    let err = |r: &primas_calib::plate::PlateCalibration| {
        r.cameras.iter().zip(&case.truth).map(|(e, t)| (e.interior.fx - t.interior.fx).abs()).fold(0.0, f64::max)
    };
    let named: Vec<(usize, usize, usize)> = robust.outliers.iter().map(|(o, _)| (o.camera, o.pose, o.marker)).collect();
    let recall = corrupted.iter().filter(|c| named.contains(c)).count();
    eprintln!(
        "{} gross outliers: worst fx error {:.2} px plain, {:.2} px Huber; {} outliers reported, {recall} of them the corrupted ones",
        corrupted.len(),
        err(&plain),
        err(&robust),
        named.len()
    );
    assert!(err(&robust) < 0.5 * err(&plain));
    assert!(
        recall == corrupted.len() && named.len() <= corrupted.len() + 2,
        "{recall} of {}, {} named",
        corrupted.len(),
        named.len()
    );
}

#[test]
fn calibration_is_deterministic() {
    let case = sim_case(9, 4, 12, 0.1);
    let sizes = vec![(604, 288); 4];
    let a = calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()).unwrap();
    let b = calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()).unwrap();
    assert_eq!(a.cameras, b.cameras, "same input, same output bit for bit");
    assert_eq!(a.report.final_cost.to_bits(), b.report.final_cost.to_bits());
}

#[test]
fn both_linear_solvers_reach_the_same_calibration() {
    use primas_calib::lsq::{LinearSolver, SolveOptions};
    let case = sim_case(11, 4, 12, 0.1);
    let sizes = vec![(604, 288); 4];
    let schur = calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()).unwrap();
    let opts = PlateOptions {
        solve: SolveOptions { linear_solver: LinearSolver::BlockQr, ..SolveOptions::default() },
        ..PlateOptions::default()
    };
    let qr = calibrate_plate(&case.plate, &case.observations, &sizes, &opts).unwrap();
    for (a, b) in schur.cameras.iter().zip(&qr.cameras) {
        let (va, vb) = (a.interior.to_vector(), b.interior.to_vector());
        assert!(va.iter().zip(&vb).all(|(x, y)| (x - y).abs() <= 1e-6 * (1.0 + x.abs())), "{va:?} vs {vb:?}");
    }
    assert!((schur.report.final_cost - qr.report.final_cost).abs() < 1e-9 * schur.report.final_cost);
}

/// MyPTV's real 3-camera calibration with a 3-D target (three depth levels): the same call
/// takes non-planar control points. Reference: an 11-parameter DLT per camera reaches
/// 0.225 / 0.500 / 0.536 px RMS.
#[test]
fn myptv_three_dimensional_target() {
    let Some(dir) = myptv::dir() else { return };
    let (plate, observations) = myptv::target(&dir);
    for model in [DistortionModel::Radial2, DistortionModel::BrownConrady] {
        let opts = PlateOptions { distortion: model, ..PlateOptions::default() };
        let r = calibrate_plate(&plate, &observations, &[(1280, 1024); 3], &opts).unwrap();
        eprintln!(
            "MyPTV 3-D target, {model:?}: RMS per camera {:.3?} px (DLT reference 0.225 / 0.500 / 0.536)",
            r.rms_px
        );
        let limits = if model == DistortionModel::BrownConrady { [0.225, 0.500, 0.536] } else { [0.6, 0.65, 0.65] };
        assert!(r.rms_px.iter().zip(limits).all(|(a, b)| *a <= b), "{model:?}: {:?}", r.rms_px);
    }
}

#[test]
fn fixed_interior_parameters_stay_put() {
    let case = sim_case(13, 4, 12, 0.1);
    let sizes = vec![(604, 288); 4];
    let mut fixed = [false; primas_calib::camera::INTERIOR_LEN];
    fixed[2] = true; // cx
    fixed[3] = true; // cy
    let opts = PlateOptions { fixed_interior: fixed, ..PlateOptions::default() };
    let r = calibrate_plate(&case.plate, &case.observations, &sizes, &opts).unwrap();
    let free = calibrate_plate(&case.plate, &case.observations, &sizes, &PlateOptions::default()).unwrap();
    assert!(r.std[0].iter().all(|(name, _)| *name != "cx" && *name != "cy"), "{:?}", r.std[0]);
    assert!(free.std[0].iter().any(|(name, _)| *name == "cx"));
    // Held at the linear start, so they differ from the free solution.
    assert!(r.cameras.iter().zip(&free.cameras).any(|(a, b)| a.interior.cx != b.interior.cx));
}
