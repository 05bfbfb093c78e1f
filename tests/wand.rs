//! Stick (wand) and single-marker calibration on the sim (issue: paper eq. 8).

use primas_calib::wand::{
    KnownLength, StickObservation, WandOptions, calibrate_single_marker, calibrate_wand, wand_lengths,
};
use primas_calib::{Camera, Exterior, Vec3};
use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};

const WAND: [f64; 3] = [0.0, 0.2, 0.5];

struct Case {
    truth: Vec<Camera>,
    observations: Vec<StickObservation>,
}

/// Four PRIMAS cameras around a 3 m volume, a 3-marker 0.5 m wand waved for `frames`.
fn wand_case(seed: u64, cameras: usize, frames: usize, noise: f64) -> Case {
    let volume = Volume::cube_on_floor(3.0);
    let rig = Rig::around(cameras, Sensor::primas(70.0), &volume, RingLayout::default(), seed);
    let scene = primas_sim::wand_scene(&WAND, &volume, frames, rig.rate_hz, seed);
    let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings { noise_px: noise, ..Default::default() }, seed);
    let mut observations = Vec::new();
    for (frame, per_camera) in obs.iter().enumerate() {
        for (camera, list) in per_camera.iter().enumerate() {
            for o in list {
                observations.push(StickObservation { frame, camera, marker: o.marker, pixel: o.pixel });
            }
        }
    }
    Case { truth: rig.cameras, observations }
}

/// The starting cameras: true interiors, exteriors 0.5 m and 10° off (the reference's true).
fn perturbed_start(truth: &[Camera]) -> Vec<Camera> {
    truth
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut c = c.clone();
            if i > 0 {
                let turn = nalgebra::Rotation3::from_axis_angle(&Vec3::y_axis(), 10f64.to_radians());
                let centre = c.exterior.centre() + Vec3::new(0.3, -0.3, 0.3);
                c.exterior = Exterior::from_centre(centre, turn * c.exterior.rotation);
            }
            c
        })
        .collect()
}

/// A studio (`cameras` at 2048 × 1088 on a 4 m ring) and the wand waved for `frames`, σ = 0.1 px.
fn studio_case(cameras: usize, frames: usize, seed: u64) -> (Rig, primas_sim::Scene, Vec<StickObservation>) {
    let volume = Volume::cube_on_floor(4.0);
    let rig = Rig::around(cameras, Sensor::modern(60.0), &volume, RingLayout::default(), seed);
    let scene = primas_sim::wand_scene(&WAND, &volume, frames, rig.rate_hz, seed);
    let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), seed);
    let mut observations = Vec::new();
    for (frame, per_camera) in obs.iter().enumerate() {
        for (camera, list) in per_camera.iter().enumerate() {
            for o in list {
                observations.push(StickObservation { frame, camera, marker: o.marker, pixel: o.pixel });
            }
        }
    }
    (rig, scene, observations)
}

#[test]
fn four_cameras_three_thousand_frames_from_the_automatic_start() {
    for seed in [1, 2, 3] {
        let case = wand_case(seed, 4, 3000, 0.1);
        let start = perturbed_start(&case.truth);
        let result = calibrate_wand(&start, &case.observations, &WAND, &WandOptions::default())
            .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert!(result.report.converged, "seed {seed}: converged");
        // The calibration costs almost nothing: the wand length varies as with true cameras.
        let true_lengths = wand_lengths(&case.truth, &case.observations, 0, 2);
        let (mean_true, std_true) = primas_calib::wand::mean_std(&true_lengths).unwrap();
        let (mean, std) = result.wand_length.unwrap();
        let score = 100.0 * std / mean;
        println!(
            "seed {seed}: frames {} used, {} dropped; rms px {:?}; wand {mean:.5} ± {std:.5} m (true cams \
             {mean_true:.5} ± {std_true:.5}); wand score {score:.3}; iterations {}",
            result.frames_used,
            result.frames_dropped,
            result.rms_px,
            result.report.iterations.len()
        );
        assert!(
            (std / std_true - 1.0).abs() < 0.10,
            "seed {seed}: wand length std {std} vs {std_true} with true cameras"
        );
        assert!((mean - 0.5).abs() < 3.0 * std, "seed {seed}: wand length mean {mean}");
        for (c, cam) in result.cameras.iter().enumerate().skip(1) {
            let err = cam.exterior.centre() - case.truth[c].exterior.centre();
            let s = result.centre_std[c];
            let z = err.component_div(&s);
            println!("  camera {c}: centre error {err:.5?} m, std {s:.5?}, normalised {z:.2?}");
            assert!(z.amax() < 3.0, "seed {seed} camera {c}: centre {err:?} vs std {s:?}");
        }
    }
}

/// A studio's wand: 16 cameras (2048 × 1088 on a 4 m ring) × 2,000 frames, 0.3 px of
/// noise, 1 % of the points 15-60 px off and 1 % of the camera frames with the wand's ends
/// swapped. Too large to solve whole from the start, it is solved from a selection of its
/// frames, then from every frame together: the cameras must be as good as the whole
/// problem's covariance says (a selection's solution alone is several of its σ off), and
/// the gross errors of the frames left out of the selection are named as those inside it.
#[test]
fn a_studio_wand_is_solved_from_a_selection_then_from_every_frame() {
    let volume = Volume::cube_on_floor(4.0);
    let rig = Rig::around(16, Sensor::modern(60.0), &volume, RingLayout::default(), 4);
    let scene = primas_sim::wand_scene(&WAND, &volume, 2000, rig.rate_hz, 4);
    let settings = ObserveSettings { noise_px: 0.3, ..Default::default() };
    let obs = primas_sim::observe_scene(&rig, &scene, &settings, 4);
    let mut observations = Vec::new();
    let mut gross = Vec::new();
    let mut state = 17u64;
    let mut uniform = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for (frame, per_camera) in obs.iter().enumerate() {
        for (camera, list) in per_camera.iter().enumerate() {
            let swap = list.len() == 3 && uniform() < 0.01;
            for o in list {
                let marker = if swap { 2 - o.marker } else { o.marker };
                let mut pixel = o.pixel;
                if uniform() < 0.01 {
                    let (r, a) = (15.0 + 45.0 * uniform(), std::f64::consts::TAU * uniform());
                    pixel += nalgebra::Vector2::new(r * a.cos(), r * a.sin());
                    gross.push(observations.len());
                }
                observations.push(StickObservation { frame, camera, marker, pixel });
            }
        }
    }
    let start: Vec<Camera> = rig
        .cameras
        .iter()
        .map(|c| {
            let mut c = c.clone();
            c.interior.fx *= 1.01;
            c.interior.fy *= 1.01;
            c
        })
        .collect();
    let options = WandOptions { refine_interior: true, ..WandOptions::default() };
    let result = calibrate_wand(&start, &observations, &WAND, &options).unwrap();
    println!(
        "{} observations, {} frames solved of {} used ({} dropped), {} outliers ({} gross errors made), {} swapped, \
         rms {:.3} px, wand {:?}",
        observations.len(),
        result.frames_solved,
        result.frames_used,
        result.frames_dropped,
        result.outliers.len(),
        gross.len(),
        result.swapped.len(),
        result.rms_px[1],
        result.wand_length
    );
    assert!(result.frames_solved < result.frames_used, "a selection of the frames was solved first");
    assert!(result.frames_used > 1990, "every frame is used: {}", result.frames_used);
    // The last solve held every point of every used frame that was not set aside.
    let in_used_frames = observations.iter().filter(|o| result.sticks[o.frame].is_some()).count();
    assert_eq!(
        result.report.residual_count / 2 + result.outliers.len() + result.observations_dropped,
        in_used_frames,
        "the final solve's points"
    );
    let mut worst = 0.0f64;
    for (c, cam) in result.cameras.iter().enumerate().skip(1) {
        let err = cam.exterior.centre() - rig.cameras[c].exterior.centre();
        let z = err.component_div(&result.centre_std[c]).amax();
        worst = worst.max(z);
        assert!(z < 3.5, "camera {c}: centre {err:?} vs std {:?}", result.centre_std[c]);
    }
    println!("worst centre error {worst:.2} σ");
    // The gross errors are named wherever they are (those the noise hides are under 15 px
    // from the truth only when the error lies along the wand, so nearly all are found).
    let named = gross.iter().filter(|i| result.outliers.binary_search(i).is_ok()).count();
    println!("{named} of {} gross errors named", gross.len());
    assert!(named as f64 > 0.9 * gross.len() as f64, "{named} of {} gross errors named", gross.len());
    assert!(result.outliers.len() < 2 * gross.len() + 50, "few good points named: {}", result.outliers.len());
}

/// Two cameras side by side on a studio's ring (0.33 m apart, 4° of relative rotation),
/// their shared markers as the start sees them (the lenses' distortion not yet known): no
/// point of the relative-orientation search's rotation grid explained five of them at
/// 8 px, so the link had no solution; refined from the whole epipolar consensus, it does.
#[test]
fn neighbours_on_a_ring_have_a_relative_orientation() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/wand/neighbours-38-39.csv"))
        .expect("fixture");
    let (mut x1, mut x2) = (Vec::new(), Vec::new());
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().expect("number")).collect();
        x1.push(nalgebra::Vector2::new(v[0], v[1]));
        x2.push(nalgebra::Vector2::new(v[2], v[3]));
    }
    let volume = Volume::cube_on_floor(4.0);
    let rig = Rig::around(40, Sensor::modern(60.0), &volume, RingLayout::default(), 1);
    let (a, b) = (&rig.cameras[38].exterior, &rig.cameras[39].exterior);
    let truth = b.rotation * a.rotation.inverse();
    let baseline = (b.translation - truth * a.translation).normalize();
    let px = 1.01 * rig.cameras[38].interior.fx;
    let candidates = primas_calib::geometry::relative_pose_candidates(&x1, &x2, 8.0 / px);
    let best = candidates.first().expect("a relative orientation");
    let (angle, along) = (best.rotation.angle_to(&truth).to_degrees(), best.translation.dot(&baseline));
    println!("{} candidates; the best {angle:.3}° from the truth, baseline cosine {along:.5}", candidates.len());
    assert!(angle < 1.0 && along > 0.98, "{angle}° off, baseline cosine {along}");
}

/// With no starting exterior at all (every camera at the origin) the start is the same.
#[test]
fn no_starting_exterior_and_full_mode() {
    let case = wand_case(7, 4, 1500, 0.1);
    let start: Vec<Camera> = case
        .truth
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut c = c.clone();
            if i > 0 {
                c.exterior = Exterior::from_centre(Vec3::zeros(), nalgebra::Rotation3::identity());
                // Full mode from a wrong interior: focal 3 % off, distortion zero.
                c.interior.fx *= 1.03;
                c.interior.fy *= 1.03;
                c.interior.distortion = primas_calib::Distortion::default();
            }
            c
        })
        .collect();
    let options = WandOptions { refine_interior: true, inlier_threshold_px: Some(8.0), ..WandOptions::default() };
    let result = calibrate_wand(&start, &case.observations, &WAND, &options).unwrap();
    for (c, cam) in result.cameras.iter().enumerate() {
        let df = cam.interior.fx / case.truth[c].interior.fx - 1.0;
        let err = (cam.exterior.centre() - case.truth[c].exterior.centre()).norm();
        println!("camera {c}: fx error {:.4} %, centre error {err:.4} m, rms {:.4} px", 100.0 * df, result.rms_px[c]);
        assert!(df.abs() < 0.005, "camera {c}: focal refined");
        assert!(err < 0.01, "camera {c}: centre");
        assert!(result.rms_px[c] < 0.2, "camera {c}: rms {}", result.rms_px[c]);
    }
}

/// One marker at unknown positions: exteriors up to scale, then the scale from one length.
#[test]
fn single_marker_with_and_without_a_known_length() {
    let case = wand_case(4, 4, 1500, 0.1);
    // Only the first marker of the wand: a single moving marker.
    let single: Vec<StickObservation> = case.observations.iter().filter(|o| o.marker == 0).copied().collect();
    let free = calibrate_single_marker(&case.truth, &single, None, &WandOptions::default()).unwrap();
    assert!(!free.scale_known);
    // Known length: the true distance between the marker in two frames.
    let volume = Volume::cube_on_floor(3.0);
    let scene = primas_sim::wand_scene(&WAND, &volume, 1500, 100.0, 4);
    let (a, b) = (10, 900);
    let length = (scene.frames[a].markers[0].unwrap() - scene.frames[b].markers[0].unwrap()).norm();
    let known = KnownLength { frames: (a, b), length };
    let scaled = calibrate_single_marker(&case.truth, &single, Some(known), &WandOptions::default()).unwrap();
    assert!(scaled.scale_known);
    let base = case.truth[0].exterior.centre();
    for c in 1..4 {
        let truth = case.truth[c].exterior.centre();
        let got = scaled.cameras[c].exterior.centre();
        println!("camera {c}: centre error {:.4} m, rms {:.4} px", (got - truth).norm(), scaled.rms_px[c]);
        assert!((got - truth).norm() < 0.02, "camera {c}");
        // Without the length the layout is the same up to one scale.
        let ratio = (free.cameras[c].exterior.centre() - base).norm() / (truth - base).norm();
        let ratio1 =
            (free.cameras[1].exterior.centre() - base).norm() / (case.truth[1].exterior.centre() - base).norm();
        assert!((ratio / ratio1 - 1.0).abs() < 0.01, "camera {c}: same shape up to scale");
    }
}

/// One marker waved through a studio (16 cameras × 6,000 frames): too large to solve whole
/// from its start, it is solved from a selection of frames that keeps the two frames of the
/// known length, then from every frame, and the length sets the scale.
#[test]
fn a_single_marker_through_a_studio_keeps_its_known_length() {
    let (rig, scene, observations) = studio_case(16, 6000, 6);
    let single: Vec<StickObservation> = observations.into_iter().filter(|o| o.marker == 0).collect();
    // Two frames far apart in time: the selection keeps them whatever its quota.
    let (a, b) = (17, 4321);
    let length = (scene.frames[a].markers[0].unwrap() - scene.frames[b].markers[0].unwrap()).norm();
    let known = KnownLength { frames: (a, b), length };
    let result = calibrate_single_marker(&rig.cameras, &single, Some(known), &WandOptions::default()).unwrap();
    println!(
        "{} observations: {} frames solved of {} used; rms {:.3} px",
        single.len(),
        result.frames_solved,
        result.frames_used,
        result.rms_px[1]
    );
    assert!(result.scale_known);
    assert!(result.frames_solved < result.frames_used && result.frames_used > 5900);
    let mut worst = 0.0f64;
    for c in 1..16 {
        worst = worst.max((result.cameras[c].exterior.centre() - rig.cameras[c].exterior.centre()).norm());
    }
    println!("worst camera centre error {:.3} mm", 1e3 * worst);
    assert!(worst < 5e-3, "worst camera centre {worst} m from the truth");
}

/// A wand marker at an unknown position, in a studio too large to solve whole: estimated on
/// the selection of frames, held while every frame is solved.
#[test]
fn an_unknown_distance_in_a_studio() {
    let (rig, _, observations) = studio_case(16, 2000, 8);
    let t = std::time::Instant::now();
    let result = calibrate_wand(&rig.cameras, &observations, &[0.0, f64::NAN, 0.5], &WandOptions::default()).unwrap();
    println!(
        "middle marker at {:.6} m (true 0.2); {} of {} frames solved first; {:.1} s",
        result.positions[1],
        result.frames_solved,
        result.frames_used,
        t.elapsed().as_secs_f64()
    );
    assert!(result.frames_solved < result.frames_used);
    assert!((result.positions[1] - 0.2).abs() < 2e-4, "middle marker at {}", result.positions[1]);
}

/// Bad input names what and where.
#[test]
fn bad_input_is_named() {
    let case = wand_case(1, 3, 200, 0.1);
    let mut obs = case.observations.clone();
    obs[5].marker = 7;
    let err = calibrate_wand(&case.truth, &obs, &WAND, &WandOptions::default()).unwrap_err().to_string();
    assert!(err.contains("observation 5") && err.contains("marker 7"), "{err}");
    let err = calibrate_wand(&case.truth, &case.observations, &[0.0, 0.0, 0.5], &WandOptions::default()).unwrap_err();
    assert!(err.to_string().contains("same position"), "{err}");
    // A camera that never sees the wand.
    let without: Vec<StickObservation> = case.observations.iter().filter(|o| o.camera != 2).copied().collect();
    let err = calibrate_wand(&case.truth, &without, &WAND, &WandOptions::default()).unwrap_err().to_string();
    assert!(err.contains("camera 2"), "{err}");
    let options = WandOptions { reference_camera: 9, ..WandOptions::default() };
    let err = calibrate_wand(&case.truth, &case.observations, &WAND, &options).unwrap_err().to_string();
    assert!(err.contains("reference camera 9"), "{err}");
}

/// From unlabeled centres with reflections: the wand is identified view by view, frames
/// where it cannot be are dropped and counted, and the calibration is as good.
#[test]
fn from_unlabeled_centres_with_reflections() {
    let case = wand_case(11, 4, 1500, 0.1);
    let frames = case.observations.iter().map(|o| o.frame + 1).max().unwrap();
    let mut seed = 99u64;
    let mut next = move || {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut identified = Vec::new();
    let (mut views, mut found, mut wrong) = (0, 0, 0);
    for frame in 0..frames {
        for camera in 0..4 {
            let mut centres: Vec<(usize, nalgebra::Vector2<f64>)> = case
                .observations
                .iter()
                .filter(|o| o.frame == frame && o.camera == camera)
                .map(|o| (o.marker, o.pixel))
                .collect();
            if centres.is_empty() {
                continue;
            }
            views += 1;
            // A reflection in every third view, anywhere in the image; order scrambled.
            if next() < 0.33 {
                centres.push((usize::MAX, nalgebra::Vector2::new(604.0 * next(), 288.0 * next())));
            }
            centres.sort_by(|a, b| a.1.y.total_cmp(&b.1.y));
            let pixels: Vec<nalgebra::Vector2<f64>> = centres.iter().map(|c| c.1).collect();
            if let Some(assignment) = primas_calib::wand::find_wand(&pixels, &WAND) {
                found += 1;
                for (marker, &i) in assignment.iter().enumerate() {
                    if centres[i].0 != marker {
                        wrong += 1;
                    }
                    identified.push(StickObservation { frame, camera, marker, pixel: pixels[i] });
                }
            }
        }
    }
    println!("{found} of {views} views identified, {wrong} markers mislabelled");
    assert!(found as f64 > 0.85 * views as f64, "{found} of {views}");
    assert!(wrong * 1000 < found, "{wrong} mislabelled markers");
    let result = calibrate_wand(&case.truth, &identified, &WAND, &WandOptions::default()).unwrap();
    let (mean, std) = result.wand_length.unwrap();
    println!("frames used {}, dropped {}; wand {mean:.5} ± {std:.5} m", result.frames_used, result.frames_dropped);
    assert!((mean - 0.5).abs() < 0.001 && std < 0.002);
}

/// A two-marker wand, its ends labelled at random in every view: the order is made
/// consistent across cameras, then the calibration is as with labelled data.
#[test]
fn two_marker_wand_order_by_consistency() {
    let wand = [0.0, 0.6];
    let volume = Volume::cube_on_floor(3.0);
    let rig = Rig::around(4, Sensor::primas(70.0), &volume, RingLayout::default(), 5);
    let scene = primas_sim::wand_scene(&wand, &volume, 1500, rig.rate_hz, 5);
    let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 5);
    let mut scrambled = Vec::new();
    let mut truth_label = std::collections::HashMap::new();
    for (frame, per_camera) in obs.iter().enumerate() {
        for (camera, list) in per_camera.iter().enumerate() {
            let swap = (frame * 7 + camera * 3) % 5 < 2;
            for o in list {
                let marker = if swap { 1 - o.marker } else { o.marker };
                scrambled.push(StickObservation { frame, camera, marker, pixel: o.pixel });
                truth_label.insert((frame, camera, marker), o.marker);
            }
        }
    }
    let (ordered, dropped) = primas_calib::wand::order_two_marker_wand(&rig.cameras, &scrambled, 0, None);
    // Consistent: in every frame, each camera's marker 0 is the same physical end as the
    // reference camera's marker 0.
    let mut inconsistent = 0;
    let mut reference_end = std::collections::HashMap::new();
    for o in ordered.iter().filter(|o| o.camera == 0 && o.marker == 0) {
        let raw = scrambled.iter().find(|s| s.frame == o.frame && s.camera == 0 && s.pixel == o.pixel).unwrap();
        reference_end.insert(o.frame, truth_label[&(raw.frame, raw.camera, raw.marker)]);
    }
    for o in ordered.iter().filter(|o| o.marker == 0) {
        let raw = scrambled.iter().find(|s| s.frame == o.frame && s.camera == o.camera && s.pixel == o.pixel).unwrap();
        if reference_end.get(&o.frame) != Some(&truth_label[&(raw.frame, raw.camera, raw.marker)]) {
            inconsistent += 1;
        }
    }
    println!("{} views ordered, {dropped} dropped, {inconsistent} inconsistent", ordered.len() / 2);
    assert_eq!(inconsistent, 0);
    assert!(dropped * 20 < ordered.len() / 2, "{dropped} views dropped");
    let result = calibrate_wand(&rig.cameras, &ordered, &wand, &WandOptions::default()).unwrap();
    let (mean, std) = result.wand_length.unwrap();
    println!("wand {mean:.5} ± {std:.5} m");
    assert!((mean - 0.6).abs() < 0.001 && std < 0.002);
}

/// An unknown marker distance (eq. 8's extra parameter) is estimated with the cameras, and
/// the calibration is as good as with it known.
#[test]
fn unknown_distance_is_estimated() {
    let case = wand_case(8, 4, 1500, 0.1);
    let known = calibrate_wand(&case.truth, &case.observations, &WAND, &WandOptions::default()).unwrap();
    let free = calibrate_wand(&case.truth, &case.observations, &[0.0, f64::NAN, 0.5], &WandOptions::default()).unwrap();
    let (_, std_known) = known.wand_length.unwrap();
    let (mean, std) = free.wand_length.unwrap();
    println!("estimated middle marker at {:.5} m (true 0.2); wand {mean:.5} ± {std:.5} m", free.positions[1]);
    assert!((free.positions[1] - 0.2).abs() < 3e-4, "{}", free.positions[1]);
    assert!((std / std_known - 1.0).abs() < 0.05);
    let err = calibrate_wand(&case.truth, &case.observations, &[f64::NAN, 0.2, 0.5], &WandOptions::default());
    assert!(err.unwrap_err().to_string().contains("first marker"));
}
