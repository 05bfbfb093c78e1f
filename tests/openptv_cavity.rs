//! OpenPTV's own experiment, test_cavity (real: 4 cameras, particles in water behind glass),
//! through primas' multimedia camera model. Reads `../shared/data/openptv-test-cavity`; skips
//! with a message where it is absent.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use primas_calib::DistortionModel;
use primas_calib::formats::openptv_calibration::read_calibration_project;
use primas_calib::formats::openptv_points::{
    CorrespondedPoint, OPENPTV_PIXEL_OFFSET, Target, read_rt_is, read_targets,
};
use primas_calib::formats::read_cameras;
use primas_calib::plate::{PlateObservation, PlateOptions, refine_body};
use primas_calib::{Camera, Vec3};
use primas_recon::{Rig, TriangulateOptions, View, pairwise_midpoints, triangulate};

#[path = "support/cavity.rs"]
mod cavity;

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

/// Correspondence through the tank by epipolar curves, no tracking, with OpenPTV's search
/// settings for this experiment (`cavity::search_options`).
/// optv 0.3.2 on the same frames (`derived/`): 1049–1085 points, 0.38–0.41 mm median ray
/// skew, 469–495 of the stored rows.
#[test]
fn particles_correspond_through_the_tank() {
    let Some(dir) = sequence() else { return };
    let (cameras, frames) = load(&dir);
    let options = cavity::search_options();
    let matcher = primas_recon::Matcher::new(&cameras, options);
    let threaded = primas_recon::Matcher::new(&cameras, primas_recon::CorrespondOptions { threads: 2, ..options });
    for (f, frame) in frames.iter().enumerate() {
        let centres: Vec<Vec<Vector2<f64>>> =
            frame.targets.iter().map(|t| t.iter().map(|t| Vector2::new(t.x, t.y)).collect()).collect();
        // The best of five runs: the figure is the search's, not the machine's other work.
        let best_of_five = |matcher: &primas_recon::Matcher| {
            let mut took = std::time::Duration::MAX;
            let mut points = Vec::new();
            for _ in 0..5 {
                let start = std::time::Instant::now();
                points = matcher.frame(&centres, &[]);
                took = took.min(start.elapsed());
            }
            (points, took)
        };
        let (points, took) = best_of_five(&matcher);
        // On two threads: the same points, to the bit.
        let (on_threads, took_threaded) = best_of_five(&threaded);
        assert_eq!(on_threads.len(), points.len());
        for (p, q) in points.iter().zip(&on_threads) {
            assert_eq!(p.views, q.views);
            assert_eq!(p.triangulated.position, q.triangulated.position);
        }
        println!("  on two threads (best of five): {:.1} ms", took_threaded.as_secs_f64() * 1000.0);
        let mut counts = [0usize; 5];
        let mut skews = Vec::new();
        let mut found = std::collections::HashSet::new();
        for p in &points {
            counts[p.views.len()] += 1;
            let v: Vec<View> =
                p.views.iter().map(|&(c, k)| View::new(&cameras, c, centres[c][k]).expect("undistorts")).collect();
            skews.push(pairwise_midpoints(&matcher.rig, &v).expect("rays").1 * 1000.0);
            let mut ids = vec![None; 4];
            for &(c, k) in &p.views {
                ids[c] = Some(k);
            }
            found.insert(ids);
        }
        skews.sort_by(f64::total_cmp);
        let skew = skews[skews.len() / 2];
        let same = frame.stored.iter().filter(|s| found.contains(&s.targets)).count();
        println!(
            "test_cavity frame {}: {} points ({} quadruplets, {} triplets, {} pairs), median ray skew {skew:.3} mm, \
             {same} of {} stored rows with the same targets, {:.1} ms",
            FRAMES[f],
            points.len(),
            counts[4],
            counts[3],
            counts[2],
            frame.stored.len(),
            took.as_secs_f64() * 1000.0
        );
        assert!(points.len() >= 950, "{} points", points.len());
        assert!(counts[4] >= 480, "{} quadruplets", counts[4]);
        assert!(skew < 0.37, "median skew {skew} mm");
        assert!(same >= 270, "{same} stored rows");
        // Every target is used at most once.
        let mut used = std::collections::HashSet::new();
        assert!(points.iter().flat_map(|p| p.views.iter()).all(|v| used.insert(*v)));
    }
}

/// The 73-point calibration body of test_cavity, each camera refined through the tank from
/// the shipped `.ori` with Brown's distortion terms (k1, k2, k3, p1, p2) and the interior
/// free: it converges (optv's `full_calibration` fails with any of those terms, upstream
/// OpenPTV/openptv#188), on optv's own matching of the detections (`derived/`, within 25 px).
#[test]
fn calibration_body_refines_with_distortion_through_the_tank() {
    let Some(sequence) = sequence() else { return };
    let project = sequence.join("../calibration");
    let cameras = read_cameras(&project.join("parameters/ptv.par"), None).expect("cameras").cameras;
    let text = std::fs::read_to_string(project.join("../derived/optv_projection_of_calibration_points.csv"))
        .expect("derived projections");
    let mut body = vec![Vec3::zeros(); 73];
    let mut observations = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#') && !l.starts_with("cam,")) {
        let v: Vec<&str> = line.split(',').collect();
        let number = |k: usize| v[k].parse::<f64>().expect("number");
        let marker = v[1].parse::<usize>().expect("id") - 1;
        body[marker] = Vec3::new(number(2), number(3), number(4)) / 1000.0;
        if !v[7].is_empty() {
            let camera = v[0].parse::<usize>().expect("camera") - 1;
            // optv's pixels count from the first pixel's corner.
            let pixel = Vector2::new(number(7), number(8)).add_scalar(-OPENPTV_PIXEL_OFFSET);
            observations.push(PlateObservation { camera, pose: 0, marker, pixel });
        }
    }
    let rms = |cams: &[Camera], observations: &[PlateObservation], c: usize| {
        let r: Vec<f64> = observations
            .iter()
            .filter(|o| o.camera == c)
            .map(|o| (cams[c].project(&body[o.marker]).expect("visible") - o.pixel).norm_squared())
            .collect();
        (r.iter().sum::<f64>() / r.len() as f64).sqrt()
    };
    let shipped: Vec<f64> = (0..4).map(|c| rms(&cameras, &observations, c)).collect();
    let options = PlateOptions { distortion: DistortionModel::BrownConrady, ..PlateOptions::default() };
    let refined = refine_body(&body, &observations, &cameras, &options).expect("converges");
    let after: Vec<f64> = (0..4).map(|c| rms(&refined.cameras, &observations, c)).collect();
    println!(
        "test_cavity body: RMS from the shipped .ori {:.2?} px → {:.2?} px with free interiors and Brown terms \
         ({} iterations, {} outliers named)",
        shipped,
        after,
        refined.report.iterations.len(),
        refined.outliers.len()
    );
    // The .ori values as the data's README gives them (optv's matching, 44/46/73/72 points).
    for (c, expected) in [1.22, 3.11, 1.63, 1.23].iter().enumerate() {
        assert!((shipped[c] - expected).abs() < 0.01, "cam{}: shipped {} px", c + 1, shipped[c]);
        assert!(after[c] < shipped[c], "cam{}: {} px", c + 1, after[c]);
    }
    assert!(refined.cameras.iter().zip(&cameras).all(|(a, b)| a.window == b.window), "windows kept");

    // With the refined cameras each body point a camera sees finds its detection among all
    // the blobs of the calibration image (OpenPTV's sortgrid step, here within 3 px; cameras
    // 1 and 2 see 42-43 of the 73 from their side), and the body is refined again on them.
    let mut matched = Vec::new();
    for (c, camera) in refined.cameras.iter().enumerate() {
        let blobs = read_targets(&project.join(format!("cal/cam{}.tif_targets", c + 1))).expect("targets");
        for (marker, x) in body.iter().enumerate() {
            let q = camera.project(x).expect("visible");
            let nearest = blobs
                .iter()
                .map(|b| Vector2::new(b.x, b.y))
                .min_by(|a, b| (a - q).norm_squared().total_cmp(&(b - q).norm_squared()));
            if let Some(p) = nearest.filter(|p| (p - q).norm() < 3.0) {
                matched.push(PlateObservation { camera: c, pose: 0, marker, pixel: p });
            }
        }
    }
    let again = refine_body(&body, &matched, &refined.cameras, &options).expect("converges");
    let counts: Vec<usize> = (0..4).map(|c| matched.iter().filter(|o| o.camera == c).count()).collect();
    let last: Vec<f64> = (0..4).map(|c| rms(&again.cameras, &matched, c)).collect();
    println!("test_cavity body re-matched within 3 px: {counts:?} of 73 points, RMS {last:.2?} px");
    for c in 0..4 {
        assert!(counts[c] >= 40, "cam{}: {} points", c + 1, counts[c]);
        assert!(last[c] < 0.6, "cam{}: {} px", c + 1, last[c]);
        assert!(last[c] < shipped[c], "cam{}: {} px", c + 1, last[c]);
    }
}

/// OpenPTV's calibration as a user starts it: four points clicked by hand per camera
/// (`man_ori.dat`, body ids in `man_ori.par`), the nominal interior (70 mm lens, 12 µm pixels,
/// centred) and the tank's window; no orientation given. primas resects each camera from the
/// four points, finds the body's other points among all detected blobs, and calibrates with
/// Brown's terms. With the focal length and principal point held (as OpenPTV holds cc) the
/// cameras land within millimetres of the shipped `.ori`; freed, the fit improves while the
/// camera slides along the focal-length/distance ambiguity of one view of a shallow body.
#[test]
fn calibration_body_identified_from_four_clicked_points() {
    let Some(sequence) = sequence() else { return };
    let project = read_calibration_project(&sequence.join("../calibration")).expect("the calibration project");
    assert_eq!((project.body.len(), project.views.len()), (73, 4));
    for hold_focal in [true, false] {
        let mut fixed_interior = [false; primas_calib::camera::INTERIOR_LEN];
        fixed_interior[..4].copy_from_slice(&[hold_focal; 4]);
        let options =
            PlateOptions { distortion: DistortionModel::BrownConrady, fixed_interior, ..PlateOptions::default() };
        for (c, view) in project.views.iter().enumerate() {
            // Nothing of the shipped orientation: the nominal interior, the window, any exterior.
            let shipped = &view.camera;
            let mut nominal = shipped.clone();
            nominal.interior = primas_calib::Interior::pinhole(70.0 / 0.012, 70.0 / 0.012, 640.0, 512.0);
            nominal.exterior = primas_calib::Exterior::from_rvec_tvec([0.0; 3], [0.0, 0.0, 1.0]);
            let blobs: Vec<Vector2<f64>> = read_targets(&PathBuf::from(format!("{}_targets", view.image.display())))
                .expect("targets")
                .iter()
                .map(|t| Vector2::new(t.x, t.y))
                .collect();
            let (cal, matched) =
                primas_calib::plate::calibrate_from_clicked(&nominal, &project.body, &view.clicked, &blobs, &options)
                    .expect("calibrates");
            let camera = &cal.cameras[0];
            let rms = (matched
                .iter()
                .map(|o| (camera.project(&project.body[o.marker]).expect("visible") - o.pixel).norm_squared())
                .sum::<f64>()
                / matched.len() as f64)
                .sqrt();
            let apart = (camera.exterior.centre() - shipped.exterior.centre()).norm() * 1000.0;
            println!(
                "test_cavity cam{} from 4 clicked points ({}): {} of 73 body points, RMS {rms:.2} px, \
                 centre {apart:.1} mm from the shipped .ori's, fx {:.0} px",
                c + 1,
                if hold_focal { "fx fy cx cy held" } else { "all free" },
                matched.len(),
                camera.interior.fx
            );
            assert!(matched.len() >= 40, "cam{}: {} points", c + 1, matched.len());
            if hold_focal {
                assert!(apart < 10.0 && rms < 1.0, "cam{}: {apart} mm, {rms} px", c + 1);
            } else {
                assert!(rms < 0.6, "cam{}: {rms} px", c + 1);
            }
        }
    }
}

/// How far each link's step is from the median step of the six nearest links of the same
/// frame pair (per coordinate), mm: a flow is smooth on the scale of the particles' spacing,
/// so a right link moves with its neighbours and a wrong one, in a field this dense, does
/// not. `links[k]`: `(a, b)`, point a of frame k linked to point b of frame k + 1.
fn step_deviations(points: &[Vec<Vec3>], links: &[Vec<(usize, usize)>]) -> Vec<f64> {
    let mut out = Vec::new();
    for (k, pairs) in links.iter().enumerate() {
        let at: Vec<Vec3> = pairs.iter().map(|&(a, _)| points[k][a]).collect();
        let step: Vec<Vec3> = pairs.iter().map(|&(a, b)| points[k + 1][b] - points[k][a]).collect();
        for (i, p) in at.iter().enumerate() {
            let mut near: Vec<(f64, usize)> =
                at.iter().enumerate().filter(|(j, _)| *j != i).map(|(j, q)| ((q - p).norm(), j)).collect();
            near.sort_by(|x, y| x.0.total_cmp(&y.0));
            let median = Vec3::from_fn(|r, _| {
                let mut v: Vec<f64> = near.iter().take(6).map(|&(_, j)| step[j][r]).collect();
                v.sort_by(f64::total_cmp);
                f64::midpoint(v[2], v[3])
            });
            out.push((step[i] - median).norm());
        }
    }
    out
}

/// The particles OpenPTV tracked (the stored `rt_is` points of frames 10001–10004), linked
/// with its `track.par` bounds: steps within 5.5 mm, a step's change within `dacc` 1 mm.
/// liboptv's own test of the same run counts 132 + 176 + 144 = 452 links; ours must be as
/// many within a quarter, and move with their neighbours (the flow is smooth), unlike the
/// nearest neighbours a track without a velocity would take.
#[test]
fn stored_particles_link_as_openptvs_tracker_does() {
    let Some(dir) = sequence() else { return };
    let (_, frames) = load(&dir);
    let points: Vec<Vec<Vec3>> = frames.iter().map(|f| f.stored.iter().map(|p| p.position_mm).collect()).collect();
    let options = primas_recon::LinkOptions { max_step: 5.5, max_change: 1.0, bridge_gaps: 0 };
    let ids = primas_recon::link_particles(points.clone(), options);
    let links: Vec<Vec<(usize, usize)>> = (0..points.len() - 1)
        .map(|k| {
            let at: std::collections::HashMap<u64, usize> = ids[k].iter().enumerate().map(|(i, t)| (*t, i)).collect();
            ids[k + 1].iter().enumerate().filter_map(|(b, t)| at.get(t).map(|&a| (a, b))).collect()
        })
        .collect();
    let nearest: Vec<Vec<(usize, usize)>> = (0..points.len() - 1)
        .map(|k| {
            let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
            for (a, p) in points[k].iter().enumerate() {
                for (b, q) in points[k + 1].iter().enumerate() {
                    if (q - p).norm() <= options.max_step {
                        pairs.push(((q - p).norm(), a, b));
                    }
                }
            }
            pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
            let (mut used_a, mut used_b) = (vec![false; points[k].len()], vec![false; points[k + 1].len()]);
            let mut taken = Vec::new();
            for (_, a, b) in pairs {
                if !used_a[a] && !used_b[b] {
                    used_a[a] = true;
                    used_b[b] = true;
                    taken.push((a, b));
                }
            }
            taken
        })
        .collect();
    let coherent = |links: &[Vec<(usize, usize)>]| {
        let d = step_deviations(&points, links);
        d.iter().filter(|&&v| v <= 1.0).count() as f64 / d.len() as f64
    };
    let counts: Vec<usize> = links.iter().map(Vec::len).collect();
    let total: usize = counts.iter().sum();
    println!(
        "test_cavity's stored particles linked: {counts:?} = {total} links (liboptv: 132 + 176 + 144 = 452); \
         {:.0} % within 1 mm of their neighbours' step; nearest neighbours within 5.5 mm: {} links, {:.0} %",
        100.0 * coherent(&links),
        nearest.iter().map(Vec::len).sum::<usize>(),
        100.0 * coherent(&nearest)
    );
    assert!((339..=565).contains(&total), "{total} links against liboptv's 452");
    assert!(coherent(&links) >= 0.8, "the links do not move with the flow");
    assert!(coherent(&nearest) < 0.6, "the field is not dense enough to tell");
}
