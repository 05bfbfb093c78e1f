//! End-to-end checks across crates: the camera file on disk, the sim's rigs through it, and the
//! camera model against real third-party data.

use std::path::{Path, PathBuf};

#[path = "../crates/host/tests/support/scratch.rs"]
mod scratch;

use nalgebra::{Matrix3, Rotation3, Vector2};
use primas_calib::{Camera, Distortion, DistortionModel, Exterior, Interior, Vec3, load_cameras};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

#[test]
fn turbine_fixture_loads_and_sees_the_rotor() {
    let cams = load_cameras(&repo().join("fixtures/cameras/turbine-2cam.json")).unwrap();
    assert_eq!(cams.len(), 2);
    let (scene, _) = primas_sim::turbine_scene(&primas_sim::Turbine::default(), 50, 100.0);
    for cam in &cams {
        for frame in &scene.frames {
            for m in frame.markers.iter().flatten() {
                let p = cam.project(m).unwrap();
                assert!(cam.contains(&p), "{} sees {m} at {p}", cam.name);
            }
        }
    }
}

#[test]
fn bad_camera_fixtures_give_clear_errors() {
    for (file, expected) in [
        ("missing-translation.json", "field `cameras[1]`: missing field `translation`"),
        ("negative-focal.json", "field `cameras[0].focal_length_px`: [747.4762297317213, -5.0] must be positive"),
    ] {
        let path = repo().join("fixtures/cameras").join(file);
        let err = load_cameras(&path).unwrap_err().to_string();
        assert!(err.starts_with(&path.display().to_string()), "{err}");
        assert!(err.contains(expected), "expected `{expected}` in `{err}`");
    }
}

#[test]
fn sim_rigs_survive_the_camera_file() {
    let volume = primas_sim::Volume::cube_on_floor(3.0);
    let rig =
        primas_sim::Rig::around(12, primas_sim::Sensor::modern(50.0), &volume, primas_sim::RingLayout::default(), 4);
    let dir = scratch::Scratch::new(&format!("primas-e2e-{}", std::process::id()));
    let path = dir.join("rig.json");
    primas_calib::save_cameras(&path, &rig.cameras).unwrap();
    let back = load_cameras(&path).unwrap();
    let x = Vec3::new(0.3, -0.2, 1.1);
    for (a, b) in rig.cameras.iter().zip(&back) {
        assert!((a.project(&x).unwrap() - b.project(&x).unwrap()).amax() < 1e-9);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Zhang's 1998 plate data, with his published parameters, reprojects at 0.336 px RMS (his
/// and OpenCV's figure). Our camera model must give the same: it checks the model and the
/// pixel convention on data nobody here made, his skew (0.2 px) included.
#[test]
fn zhang_published_parameters_reproject_at_the_published_rms() {
    let dir = repo().join("../shared/data/zhang1998-planar");
    if !dir.exists() {
        eprintln!("SKIPPED: {} is absent", dir.display());
        return;
    }
    let numbers = |name: &str| -> Vec<f64> {
        std::fs::read_to_string(dir.join(name)).unwrap().split_whitespace().map(|t| t.parse::<f64>().unwrap()).collect()
    };
    let model = numbers("Model.txt");
    let result = numbers("calibration-result-zhang-withdistortion.txt");
    let (alpha, gamma, beta, u0, v0) = (result[0], result[1], result[2], result[3], result[4]);
    let (k1, k2) = (result[5], result[6]);
    let interior = Interior {
        fx: alpha,
        fy: beta,
        cx: u0,
        cy: v0,
        skew: gamma,
        distortion_centre: nalgebra::Vector2::zeros(),
        distortion: Distortion { k1, k2, ..Distortion::default() },
        model: DistortionModel::Radial2,
    };
    let (mut sum2, mut n) = (0.0, 0usize);
    for view in 0..5 {
        let b = 7 + view * 12;
        let r = Matrix3::from_row_slice(&result[b..b + 9]);
        let exterior = Exterior {
            rotation: Rotation3::from_matrix(&r),
            translation: Vec3::new(result[b + 9], result[b + 10], result[b + 11]),
        };
        let cam = Camera::new("zhang", 640, 480, interior, exterior);
        let data = numbers(&format!("data{}.txt", view + 1));
        assert_eq!(data.len(), model.len());
        for (m, d) in model.chunks(2).zip(data.chunks(2)) {
            let p = cam.project(&Vec3::new(m[0], m[1], 0.0)).unwrap();
            sum2 += (p - Vector2::new(d[0], d[1])).norm_squared();
            n += 1;
        }
    }
    let rms = (sum2 / n as f64).sqrt();
    eprintln!("Zhang 1998, published parameters: RMS reprojection {rms:.4} px over {n} corners");
    assert_eq!(n, 5 * 256);
    assert!((rms - 0.336).abs() < 0.002, "RMS {rms}");
}

/// The frame the QEMU firmware processes: rendered by the sim, committed so that the
/// firmware image can hold it. Regenerate with `PRIMAS_BLESS=1 cargo test -p primas-tests`.
pub fn firmware_frame() -> (Vec<u8>, Vec<primas_sim::Observation>) {
    let spots = primas_sim::scattered_spots(604, 288, 30, 1.5..6.0, primas_sim::rig::PRIMAS_PIXEL_ASPECT, 1);
    let img = primas_sim::render(604, 288, &spots, &primas_sim::RenderSettings::default(), 1);
    (img.to_u8(), spots)
}

#[test]
fn firmware_frame_fixture_is_the_sim_frame() {
    let path = repo().join("fixtures/frames/primas-604x288-30.gray");
    let (frame, spots) = firmware_frame();
    assert_eq!(spots.len(), 30);
    if std::env::var_os("PRIMAS_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, &frame).unwrap();
    }
    let stored = std::fs::read(&path).unwrap();
    assert!(
        stored == frame,
        "{} differs from the sim's rendering (bless it after a deliberate change)",
        path.display()
    );
}
