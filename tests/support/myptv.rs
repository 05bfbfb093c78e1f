//! MyPTV's example experiment (`../shared/data/myptv-example-3cam`: three cameras, a 3-D
//! target on three depth levels, particles over 7 frames) as the tests read it (shared by
//! `tests/calibration.rs` and `tests/particles.rs`).

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use primas_calib::Vec3;
use primas_calib::plate::PlateObservation;

/// The experiment's folder, `None` (with a message) where it is not on this machine.
pub fn dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/myptv-example-3cam");
    let dir = if dir.exists() {
        dir
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/myptv-example-3cam")
    };
    if dir.exists() {
        Some(dir)
    } else {
        println!("skipped: {} is not on this machine", dir.display());
        None
    }
}

/// Whitespace-separated numeric rows.
pub fn rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|v| v.parse().expect("a number")).collect())
        .collect()
}

/// The target's points (mm) and every camera's view of them (`Calibration/camN_cal_points`:
/// `x_px y_px X Y Z`), as one pose of a 3-D plate.
pub fn target(dir: &Path) -> (Vec<Vec3>, Vec<PlateObservation>) {
    let mut plate: Vec<Vec3> = Vec::new();
    let mut observations = Vec::new();
    for camera in 0..3 {
        for v in rows(&dir.join(format!("Calibration/cam{}_cal_points", camera + 1))) {
            let x = Vec3::new(v[2], v[3], v[4]);
            let marker = plate.iter().position(|p| (p - x).norm() < 1e-9).unwrap_or_else(|| {
                plate.push(x);
                plate.len() - 1
            });
            observations.push(PlateObservation { camera, pose: 0, marker, pixel: Vector2::new(v[0], v[1]) });
        }
    }
    (plate, observations)
}

/// Camera `camera`'s blobs by frame (`blobs_camN`: two coordinates, sizes, mass, frame), in
/// the calibration points' pixel convention. The blob files give a centre's two coordinates
/// in the other order: their second column spans the segmentation's first ROI range
/// (227–1050 px, `params_file.yml`), and taken in the files' order MyPTV's own particles
/// re-triangulate 34 mm (median) from its coordinates, in this order 0.2 mm.
pub fn blobs(dir: &Path, camera: usize, frames: usize) -> Vec<Vec<Vector2<f64>>> {
    let mut by_frame = vec![Vec::new(); frames];
    for b in rows(&dir.join(format!("blobs_cam{}", camera + 1))) {
        by_frame[b[5] as usize].push(Vector2::new(b[1], b[0]));
    }
    by_frame
}
