use nalgebra::{Rotation3, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::camera::INTERIOR_LEN;

fn random_camera(rng: &mut ChaCha8Rng, model: DistortionModel) -> Camera {
    let mut d = Distortion { k1: rng.random_range(-0.3..0.1), k2: rng.random_range(-0.05..0.05), ..Default::default() };
    if model != DistortionModel::Radial2 {
        d.p1 = rng.random_range(-0.003..0.003);
        d.p2 = rng.random_range(-0.003..0.003);
        d.k3 = rng.random_range(-0.01..0.01);
    }
    if model == DistortionModel::Rational {
        d.k4 = rng.random_range(-0.1..0.3);
        d.k5 = rng.random_range(-0.05..0.05);
        d.k6 = rng.random_range(-0.01..0.01);
    }
    if model == DistortionModel::Fisheye {
        d = Distortion::fisheye(&[
            rng.random_range(-0.1..0.1),
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.005..0.005),
        ]);
    }
    let interior = Interior {
        fx: rng.random_range(500.0..1500.0),
        fy: rng.random_range(400.0..1500.0),
        cx: rng.random_range(250.0..350.0),
        cy: rng.random_range(120.0..170.0),
        // Half the cameras skewed (DLT files and OpenPTV's shear give one).
        skew: if rng.random_bool(0.5) { rng.random_range(-6.0..6.0) } else { 0.0 },
        // And half distorted about a point off the principal point (OpenPTV's sensor centre).
        distortion_centre: if rng.random_bool(0.5) {
            Vector2::new(rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02))
        } else {
            Vector2::zeros()
        },
        distortion: d,
        model,
    };
    let rvec = [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
    let tvec = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(3.0..6.0)];
    Camera::new("cam", 604, 288, interior, Exterior::from_rvec_tvec(rvec, tvec))
}

/// A world point that lands near the image centre of `cam` at a random depth.
fn point_in_view(rng: &mut ChaCha8Rng, cam: &Camera) -> Vec3 {
    let z = rng.random_range(2.0..5.0);
    let pc = Vec3::new(rng.random_range(-0.3..0.3) * z, rng.random_range(-0.2..0.2) * z, z);
    cam.exterior.rotation.inverse() * (pc - cam.exterior.translation)
}

#[test]
fn hand_computed_projection_and_paper_equations_agree() {
    // R = I, t = 0, fx = 800, fy = 500, (cx, cy) = (300, 150), k1 = 0.1, X = (0.2, −0.1, 2):
    // x′ = 0.1, y′ = −0.05, r² = 0.0125, 1 + k1 r² = 1.00125,
    // x = 300 + 800·0.100125 = 380.1, y = 150 − 500·0.0500625 = 124.96875.
    let mut interior = Interior::pinhole(800.0, 500.0, 300.0, 150.0);
    interior.distortion.k1 = 0.1;
    let cam = Camera::new("c", 604, 288, interior, Exterior::from_rvec_tvec([0.0; 3], [0.0; 3]));
    let x = Vec3::new(0.2, -0.1, 2.0);
    let p = cam.project(&x).unwrap();
    assert!((p.x - 380.1).abs() < 1e-12 && (p.y - 124.96875).abs() < 1e-12, "{p}");
    // The paper's literal equations give the same pixel; its cy is −fy.
    let paper = cam.to_paper().unwrap();
    assert_eq!((paper.cx, paper.cy), (800.0, -500.0));
    let q = paper.project(&x).unwrap();
    assert!((q - p).amax() < 1e-12, "{q} vs {p}");
    assert!(cam.project(&Vec3::new(0.0, 0.0, -1.0)).is_none(), "behind the camera");
}

#[test]
fn paper_parameters_round_trip_and_project_identically() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        let mut cam = random_camera(&mut rng, DistortionModel::Radial2);
        if cam.interior.skew != 0.0 {
            assert!(cam.to_paper().expect_err("skewed").contains("skew"));
            cam.interior.skew = 0.0;
        }
        if cam.interior.distortion_centre != Vector2::zeros() {
            assert!(cam.to_paper().expect_err("off centre").contains("centred"));
            cam.interior.distortion_centre = Vector2::zeros();
        }
        let paper = cam.to_paper().unwrap();
        assert!((paper.xcr - cam.exterior.centre()).norm() < 1e-12);
        let m2 = PaperCamera::m_from_angles(paper.angles());
        assert!((m2 - paper.m).amax() < 1e-12, "angles round trip");
        let back = Camera::from_paper("cam", 604, 288, &paper);
        for _ in 0..5 {
            let x = point_in_view(&mut rng, &cam);
            let a = cam.project(&x).unwrap();
            assert!((paper.project(&x).unwrap() - a).amax() < 1e-9);
            assert!((back.project(&x).unwrap() - a).amax() < 1e-9);
        }
    }
    let mut bc = random_camera(&mut rng, DistortionModel::BrownConrady);
    bc.interior.distortion.p1 = 0.001;
    assert!(bc.to_paper().is_err(), "tangential terms have no paper equivalent");
}

#[test]
fn opencv_mapping_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..100 {
        let model = [DistortionModel::BrownConrady, DistortionModel::Rational][rng.random_range(0..2)];
        let mut cam = random_camera(&mut rng, model);
        // OpenCV distorts about the principal point.
        cam.interior.distortion_centre = Vector2::zeros();
        let k = cam.interior.k_matrix();
        let back = Camera::from_opencv(
            "cam",
            604,
            288,
            &k,
            &cam.interior.distortion.to_opencv(),
            cam.exterior.rvec(),
            cam.exterior.tvec(),
        );
        assert_eq!(back.interior, cam.interior);
        assert!((back.exterior.rotation.matrix() - cam.exterior.rotation.matrix()).amax() < 1e-14);
        assert_eq!(back.exterior.translation, cam.exterior.translation);
    }
    // Rotation vectors survive the round trip at every angle, π and 0 included.
    for k in 0..200 {
        let axis = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
            .normalize();
        let angle = match k % 4 {
            0 => std::f64::consts::PI,
            1 => std::f64::consts::PI - 10f64.powi(-(k % 13)),
            2 => 10f64.powi(-(k % 17)),
            _ => rng.random_range(0.0..std::f64::consts::PI),
        };
        let rvec: [f64; 3] = (axis * angle).into();
        let e = Exterior::from_rvec_tvec(rvec, [0.0; 3]);
        let e2 = Exterior::from_rvec_tvec(e.rvec(), [0.0; 3]);
        assert!((e.rotation.matrix() - e2.rotation.matrix()).amax() < 1e-14, "angle {angle}");
    }
}

fn relative_error(analytic: f64, numeric: f64) -> f64 {
    (analytic - numeric).abs() / analytic.abs().max(numeric.abs()).max(1.0)
}

/// A tilted glass window with water behind it, between a camera and a point.
fn window_between(rng: &mut ChaCha8Rng, centre: &Vec3, point: &Vec3) -> Window {
    let gap = (centre - point).norm();
    let tilt = Vec3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
    let normal = ((centre - point) / gap + tilt).normalize();
    Window {
        normal: normal.into(),
        distance: normal.dot(point) + rng.random_range(0.05..0.5) * gap,
        thickness: rng.random_range(0.0..0.02) * gap,
        n_camera: 1.0,
        n_window: 1.49,
        n_object: 1.33,
    }
}

#[test]
fn jacobians_match_central_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for model in
        [DistortionModel::Radial2, DistortionModel::BrownConrady, DistortionModel::Rational, DistortionModel::Fisheye]
    {
        for k in 0..200 {
            let mut cam = random_camera(&mut rng, model);
            let x = point_in_view(&mut rng, &cam);
            if k % 2 == 1 {
                cam.window = Some(window_between(&mut rng, &cam.exterior.centre(), &x));
            }
            let proj = cam.project_with_jacobians(&x).unwrap();
            assert!((proj.pixel - cam.project(&x).unwrap()).amax() == 0.0);
            // The point-only projection triangulation uses gives the same values, bit for bit.
            assert_eq!(cam.project_with_point_jacobian(&x), Some((proj.pixel, proj.d_point)));
            for j in 0..3 {
                let h = 1e-6;
                let mut dx = Vec3::zeros();
                dx[j] = h;
                let num = (cam.project(&(x + dx)).unwrap() - cam.project(&(x - dx)).unwrap()) / (2.0 * h);
                for i in 0..2 {
                    worst = worst.max(relative_error(proj.d_point[(i, j)], num[i]));
                }
            }
            for j in 0..6 {
                // Through a window the solved refraction point adds rounding: a wider step.
                let h = if cam.window.is_some() { 1e-5 } else { 1e-7 };
                let mut delta = [0.0; 6];
                delta[j] = h;
                let plus = Camera { exterior: cam.exterior.perturbed(&delta), ..cam.clone() };
                delta[j] = -h;
                let minus = Camera { exterior: cam.exterior.perturbed(&delta), ..cam.clone() };
                let num = (plus.project(&x).unwrap() - minus.project(&x).unwrap()) / (2.0 * h);
                for i in 0..2 {
                    worst = worst.max(relative_error(proj.d_exterior[(i, j)], num[i]));
                }
            }
            for j in 0..INTERIOR_LEN {
                let h = if j < 4 { 1e-4 } else { 1e-7 };
                let v = cam.interior.to_vector();
                let (mut vp, mut vm) = (v, v);
                vp[j] += h;
                vm[j] -= h;
                let plus = Camera { interior: cam.interior.with_vector(&vp), ..cam.clone() };
                let minus = Camera { interior: cam.interior.with_vector(&vm), ..cam.clone() };
                let num = (plus.project(&x).unwrap() - minus.project(&x).unwrap()) / (2.0 * h);
                for i in 0..2 {
                    worst = worst.max(relative_error(proj.d_interior[(i, j)], num[i]));
                }
            }
        }
    }
    assert!(worst < 1e-6, "worst relative Jacobian error {worst:e}");
}

#[test]
fn undistortion_inverts_projection_over_the_whole_image() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for model in
        [DistortionModel::Radial2, DistortionModel::BrownConrady, DistortionModel::Rational, DistortionModel::Fisheye]
    {
        for _ in 0..50 {
            let cam = random_camera(&mut rng, model);
            // A grid over the whole image, corners included.
            for gy in 0..=8 {
                for gx in 0..=12 {
                    let ideal = Vector2::new(
                        -0.5 + f64::from(cam.width) * f64::from(gx) / 12.0,
                        -0.5 + f64::from(cam.height) * f64::from(gy) / 8.0,
                    );
                    // Build the observed pixel by distorting an ideal normalised point.
                    let n = cam.interior.distorted_normalised(&ideal);
                    let observed = cam.pixel_from_normalised(&n);
                    let back = cam.undistort_pixel(&observed).unwrap();
                    assert!((back - ideal).amax() < 1e-6, "{model:?}: {back} vs {ideal}");
                }
            }
        }
    }
}

#[test]
fn undistortion_refuses_where_the_model_folds_over() {
    // Strong barrel distortion folds back beyond r² = 1/(3·|k1|); far outside no inverse exists.
    let mut interior = Interior::pinhole(500.0, 500.0, 300.0, 150.0);
    interior.distortion.k1 = -0.5;
    let cam = Camera::new("c", 604, 288, interior, Exterior::from_rvec_tvec([0.0; 3], [0.0; 3]));
    assert!(cam.undistort_pixel(&Vector2::new(300.0 + 500.0 * 1.0, 150.0)).is_err());
    assert!(matches!(cam.undistort_pixel(&Vector2::new(f64::NAN, 1.0)), Err(UndistortError::NotFinite(..))));
}

/// A lens's reach is where its radial map stops growing: a barrel lens's at 1/√(−3 k1), the
/// fisheye's where dθ_d/dθ = 0, a rational model's where its denominator reaches zero, none
/// for a pinhole or a map that only grows. Beyond it `project` puts a point 70° off the axis
/// back inside the image; `project_within` says the lens does not see it.
#[test]
fn a_lens_reaches_out_to_where_its_model_folds() {
    let barrel = Distortion { k1: -0.08, ..Distortion::default() };
    assert!((barrel.reach() - 1.0 / (3.0 * 0.08_f64).sqrt()).abs() < 1e-9, "{}", barrel.reach());
    assert_eq!(Distortion::default().reach(), f64::INFINITY);
    assert_eq!(Distortion { k1: 0.1, k2: 0.01, ..Distortion::default() }.reach(), f64::INFINITY);
    let fisheye = Distortion { k1: -0.3, fisheye: true, ..Distortion::default() };
    let theta = (1.0 / 0.9_f64).sqrt();
    assert!((fisheye.reach() - theta.tan()).abs() < 1e-9, "{}", fisheye.reach());
    // 1 − 0.5 r² reaches zero at r = √2, before the numerator's map folds.
    let rational = Distortion { k4: -0.5, ..Distortion::default() };
    assert!((rational.reach() - 2.0_f64.sqrt()).abs() < 1e-9, "{}", rational.reach());

    let mut interior = Interior::pinhole(800.0, 800.0, 640.0, 512.0);
    interior.distortion = barrel;
    let cam = Camera::new("c", 1280, 1024, interior, Exterior::from_rvec_tvec([0.0; 3], [0.0; 3]));
    let reach = cam.interior.distortion.reach();
    // 74° off the axis, folded back to 0.67 of the axis-to-edge distance.
    let far = Vec3::new(3.4, 0.0, 1.0);
    let folded = cam.project(&far).expect("in front");
    assert!(cam.contains(&folded), "{folded:?}");
    assert_eq!(cam.project_within(&far, reach), None);
    let near = Vec3::new(0.5, -0.3, 1.0);
    assert_eq!(cam.project_within(&near, reach), cam.project(&near));
}

#[test]
fn look_at_points_the_optical_axis_at_the_target() {
    let e = Exterior::look_at(Vec3::new(5.0, 1.0, 2.0), Vec3::new(0.0, 0.0, 1.0), Vec3::z()).unwrap();
    let cam = Camera::new("c", 604, 288, Interior::pinhole(800.0, 800.0, 302.0, 144.0), e);
    let p = cam.project(&Vec3::new(0.0, 0.0, 1.0)).unwrap();
    assert!((p - Vector2::new(302.0, 144.0)).amax() < 1e-9);
    // World up appears up in the image (smaller row).
    assert!(cam.project(&Vec3::new(0.0, 0.0, 1.5)).unwrap().y < 144.0);
    assert!(Exterior::look_at(Vec3::zeros(), Vec3::z(), Vec3::z()).is_none());
    let r: Rotation3<f64> = e.rotation;
    assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
}

#[test]
fn camera_file_round_trips_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut cams: Vec<Camera> = (0..3).map(|_| random_camera(&mut rng, DistortionModel::BrownConrady)).collect();
    cams[1] = random_camera(&mut rng, DistortionModel::Radial2);
    cams[2].residual_rms_px = Some(0.1);
    let dir = std::env::temp_dir().join(format!("primas-calib-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cams.json");
    save_cameras(&path, &cams).unwrap();
    let back = load_cameras(&path).unwrap();
    assert_eq!(back.len(), 3);
    for (a, b) in cams.iter().zip(&back) {
        assert_eq!(a.interior, b.interior);
        assert_eq!(a.residual_rms_px, b.residual_rms_px);
        assert!((a.exterior.rotation.matrix() - b.exterior.rotation.matrix()).amax() < 1e-15);
        assert_eq!(a.exterior.translation, b.exterior.translation);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_camera_files_name_file_field_and_problem() {
    let good = file::cameras_to_json(&[random_camera(&mut ChaCha8Rng::seed_from_u64(1), DistortionModel::Radial2)]);
    let path = std::path::Path::new("rig.json");
    let cases: Vec<(String, &str, &str)> = vec![
        ("not json".into(), "rig.json", "not valid JSON"),
        (good.replace("\"format\"", "\"fmt\""), "`format`", "missing"),
        (good.replace("primas-cameras/1", "primas-cameras/9"), "`format`", "not supported"),
        (good.replace("\"focal_length_px\"", "\"focal_px\""), "`cameras[0]", "unknown field"),
        (good.replace("\"name\": \"cam\",", ""), "`cameras[0]`", "missing field `name`"),
        (good.replace("604", "0"), "cameras[0].image_size_px", "positive"),
        (good.replace("\"radial2\"", "\"fish-eye\""), "cameras[0].distortion_model", "unknown variant"),
        (
            good.replace("\"radial2\"", "\"fisheye\"").replace("\"p1\": 0.0", "\"p1\": 0.5"),
            "cameras[0].distortion",
            "k1 to k4",
        ),
        (good.replace("\"p1\": 0.0", "\"p1\": 0.5"), "cameras[0].distortion", "brown-conrady"),
        (good.replace("\"m\"", "\"mm\""), "length_unit", "not supported"),
    ];
    for (text, field, problem) in cases {
        let err = file::cameras_from_json(&text, path).unwrap_err().to_string();
        assert!(err.starts_with("rig.json: "), "{err}");
        assert!(err.contains(field) && err.contains(problem), "expected {field} / {problem} in: {err}");
    }
    let missing = load_cameras(std::path::Path::new("/nonexistent/cams.json")).unwrap_err().to_string();
    assert!(missing.contains("/nonexistent/cams.json"), "{missing}");
}
