//! OpenPTV's own experiment, test_cavity (real: 4 cameras, particles in water behind glass),
//! through primas' multimedia camera model. Reads `../shared/data/openptv-test-cavity`; skips
//! with a message where it is absent.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use primas_calib::Camera;
use primas_calib::formats::openptv_points::{CorrespondedPoint, Target, read_rt_is, read_targets};
use primas_calib::formats::read_cameras;
use primas_recon::{Rig, TriangulateOptions, View, pairwise_midpoints, triangulate};

const FRAMES: [u32; 4] = [10001, 10002, 10003, 10004];

fn sequence() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/openptv-test-cavity/sequence");
    if p.exists() {
        Some(p)
    } else {
        println!("skipped: {} is not on this machine", p.display());
        None
    }
}

struct Frame {
    targets: Vec<Vec<Target>>,
    stored: Vec<CorrespondedPoint>,
}

fn load(dir: &Path) -> (Vec<Camera>, Vec<Frame>) {
    let cameras = read_cameras(&dir.join("parameters/ptv.par"), None).expect("cameras").cameras;
    let frames = FRAMES
        .iter()
        .map(|f| Frame {
            targets: (1..=4)
                .map(|c| read_targets(&dir.join(format!("img_orig/cam{c}.{f}_targets"))).expect("targets"))
                .collect(),
            stored: read_rt_is(&dir.join(format!("res_orig/rt_is.{f}"))).expect("rt_is"),
        })
        .collect();
    (cameras, frames)
}

fn views(cameras: &[Camera], frame: &Frame, point: &CorrespondedPoint) -> Vec<View> {
    point
        .targets
        .iter()
        .enumerate()
        .filter_map(|(c, t)| {
            let t = &frame.targets[c][(*t)?];
            Some(View::new(cameras, c, Vector2::new(t.x, t.y)).expect("undistorts"))
        })
        .collect()
}

/// Every stored 3D point of the four frames, triangulated from its listed targets as OpenPTV
/// does (the mean of the pairwise ray midpoints), lands on the stored position within its
/// print precision; and the reprojection-optimal triangulation is reported beside it.
#[test]
fn stored_correspondences_triangulate_where_openptv_put_them() {
    let Some(dir) = sequence() else { return };
    let (cameras, frames) = load(&dir);
    assert!(cameras.iter().all(|c| c.window.is_some()), "the tank's window is imported");
    let rig = Rig::new(&cameras, 0.5);
    let (mut rows, mut within, mut worst, mut diffs, mut moved, mut skews) = (0, 0, 0.0_f64, vec![], vec![], vec![]);
    for frame in &frames {
        for point in &frame.stored {
            let v = views(&cameras, frame, point);
            let (mid, skew) = pairwise_midpoints(&rig, &v).expect("rays meet");
            let d = (mid * 1000.0 - point.position_mm).amax();
            rows += 1;
            within += usize::from(d <= 0.0015);
            worst = worst.max(d);
            diffs.push(d);
            skews.push(skew * 1000.0);
            let best = triangulate(&rig, &v, &TriangulateOptions::default()).expect("triangulates");
            moved.push((best.position - mid).norm() * 1000.0);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    println!(
        "test_cavity rt_is: {within}/{rows} rows within 0.0015 mm, median {:.5} mm, worst {worst:.5} mm; \
         median ray skew {:.3} mm; reprojection-optimal points {:.3} mm (median) from OpenPTV's",
        median(&mut diffs),
        median(&mut skews),
        median(&mut moved)
    );
    assert_eq!(rows, 672 + 699 + 711 + 692);
    // optv 0.3.2 itself leaves 3 rows beyond 0.0015 mm (max 0.0029: the stored run used a
    // coarser refraction); the same must hold here, and the rest at print precision.
    assert!(rows - within <= 3, "{} rows beyond 0.0015 mm", rows - within);
    assert!(worst < 0.003, "worst {worst} mm");
    assert!(median(&mut diffs) < 0.0006);
}

/// The cameras see the stored points where their targets are, as optv projects them (median
/// 3.9 px on frame 10001: this sequence's calibration leaves 0.3–0.4 mm of ray skew); straight
/// rays, the window ignored, are many times further off.
#[test]
fn stored_points_reproject_onto_their_targets() {
    let Some(dir) = sequence() else { return };
    let (cameras, frames) = load(&dir);
    let mut errors = Vec::new();
    for frame in &frames {
        for point in &frame.stored {
            for (c, t) in point.targets.iter().enumerate() {
                let Some(t) = t else { continue };
                let seen = Vector2::new(frame.targets[c][*t].x, frame.targets[c][*t].y);
                let q = cameras[c].project(&(point.position_mm / 1000.0)).expect("visible");
                errors.push((q - seen).norm());
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    println!("test_cavity: {} views reproject with median {median:.3} px", errors.len());
    assert!(median < 4.5, "median {median} px");
    // Straight rays (the window ignored) are millimetres off: the model matters here.
    let straight: Vec<Camera> = cameras.iter().map(|c| Camera { window: None, ..c.clone() }).collect();
    let frame = &frames[0];
    let mut off = Vec::new();
    for point in &frame.stored {
        for (c, t) in point.targets.iter().enumerate() {
            let Some(t) = t else { continue };
            let seen = Vector2::new(frame.targets[c][*t].x, frame.targets[c][*t].y);
            off.push((straight[c].project(&(point.position_mm / 1000.0)).expect("visible") - seen).norm());
        }
    }
    off.sort_by(f64::total_cmp);
    println!("test_cavity frame 10001 with straight rays: median {:.1} px", off[off.len() / 2]);
    assert!(off[off.len() / 2] > 5.0 * median, "straight rays: median {} px", off[off.len() / 2]);
}
