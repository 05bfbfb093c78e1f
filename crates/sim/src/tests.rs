use nalgebra::Vector2;
use primas_calib::Vec3;

use super::*;
use crate::scene::{TURBINE_BLADE_MARKER_RADII_M, TurbineState};

fn ring(n: usize) -> (Rig, Volume) {
    let volume = Volume::cube_on_floor(3.0);
    (Rig::around(n, Sensor::primas(60.0), &volume, RingLayout::default(), 1), volume)
}

#[test]
fn rigs_are_seeded_and_look_at_the_volume() {
    let (rig, volume) = ring(6);
    assert_eq!(rig, ring(6).0, "same seed, same rig");
    assert_ne!(rig, Rig::around(6, Sensor::primas(60.0), &volume, RingLayout::default(), 2));
    for cam in &rig.cameras {
        let p = cam.project(&volume.centre).unwrap();
        assert!((p.x - 302.0).abs() < 40.0 && (p.y - 144.0).abs() < 30.0, "{} sees the centre at {p}", cam.name);
        assert!((cam.interior.fx / cam.interior.fy - 1.573).abs() < 1e-3, "PRIMAS pixels are not square");
    }
}

#[test]
fn plate_poses_are_seen_and_shared() {
    let (rig, volume) = ring(6);
    let plate = Plate::default();
    assert_eq!(plate.points().len(), 48);
    let (scene, poses) = plate_scene(&plate, &rig, &volume, 12, 3);
    assert_eq!(poses.len(), 12);
    let obs = observe_scene(&rig, &scene, &ObserveSettings::default(), 4);
    let mut full_views_per_camera = vec![0; 6];
    for (f, frame) in obs.iter().enumerate() {
        let seen_by = frame.iter().filter(|c| c.len() == 48).count();
        assert!(seen_by >= 1, "pose {f} is seen whole by some camera");
        for (c, cam) in frame.iter().enumerate() {
            full_views_per_camera[c] += usize::from(cam.len() == 48);
        }
        // The orientation marker is twice the size of the others.
        let p = &scene.frames[f].markers;
        let d01 = (p[1].unwrap() - p[0].unwrap()).norm();
        assert!((d01 - plate.spacing).abs() < 1e-12);
    }
    assert!(full_views_per_camera.iter().all(|&n| n >= 2), "{full_views_per_camera:?}");
    assert_eq!(scene.marker_radius[0], 2.0 * scene.marker_radius[1]);
}

#[test]
fn wand_is_rigid_and_stays_in_the_volume() {
    let volume = Volume::cube_on_floor(3.0);
    let scene = wand_scene(&[0.0, 0.2, 0.5], &volume, 3000, 100.0, 5);
    for f in &scene.frames {
        let m: Vec<Vec3> = f.markers.iter().map(|m| m.unwrap()).collect();
        assert!(((m[1] - m[0]).norm() - 0.2).abs() < 1e-12 && ((m[2] - m[0]).norm() - 0.5).abs() < 1e-12);
        assert!(((m[2] - m[1]).normalize() - (m[1] - m[0]).normalize()).norm() < 1e-9, "collinear");
        for p in &m {
            assert!((p - volume.centre).abs().iter().zip(volume.half_size.iter()).all(|(d, h)| *d <= *h));
        }
    }
    let (rig, _) = ring(4);
    let obs = observe_scene(&rig, &scene, &ObserveSettings::default(), 6);
    let complete = obs.iter().flatten().filter(|c| c.len() == 3).count();
    assert!(complete as f64 > 0.7 * (4.0 * 3000.0), "wand mostly visible: {complete}");
}

#[test]
fn walking_person_has_natural_occlusions() {
    let (rig, volume) = ring(6);
    let scene = walk_scene(&volume, 1.0, 500, 100.0, 7);
    assert_eq!(scene.marker_count(), 30);
    let obs = observe_scene(&rig, &scene, &ObserveSettings::default(), 8);
    let (mut seen_by_two, mut seen_by_all, mut total) = (0, 0, 0);
    for frame in &obs {
        for m in 0..30 {
            let views = frame.iter().filter(|cam| cam.iter().any(|o| o.marker == m)).count();
            total += 1;
            seen_by_two += usize::from(views >= 2);
            seen_by_all += usize::from(views == 6);
        }
    }
    let (two, all) = (seen_by_two as f64 / total as f64, seen_by_all as f64 / total as f64);
    assert!(two > 0.95, "seen by two or more cameras: {two}");
    assert!(all < 0.8, "occlusion hides markers from some cameras: seen by all {all}");
    // Head markers are rigid with respect to each other.
    let d = |f: &scene::Frame| (f.markers[0].unwrap() - f.markers[1].unwrap()).norm();
    assert!(scene.frames.iter().all(|f| (d(f) - d(&scene.frames[0])).abs() < 1e-12));
    // Feet stay near the floor, the head near 1.7 m.
    let z: Vec<f64> = scene.frames.iter().map(|f| f.markers[28].unwrap().z).collect();
    assert!(z.iter().all(|z| *z > -0.05 && *z < 0.5), "heel height");
    assert!(scene.frames.iter().all(|f| (f.markers[0].unwrap().z - 1.72).abs() < 0.1));
}

#[test]
fn walkers_keep_apart_and_hands_are_dense_clusters() {
    let volume = Volume::cube_on_floor(4.0);
    let walkers = Walkers { people: 5, hands: true, path_radius: 1.2 };
    let scene = walkers_scene(&volume, &walkers, 400, 500.0, 3);
    let per_person = 30 + 18;
    assert_eq!(scene.marker_count(), 5 * per_person);
    assert_eq!(scene.marker_names[per_person], "P2:LFHD");
    assert_eq!(scene.marker_names.iter().collect::<std::collections::BTreeSet<_>>().len(), scene.marker_count());
    for frame in &scene.frames {
        let m = |p: usize, k: usize| frame.markers[p * per_person + k].unwrap();
        // Pelvis markers (LASI) of any two people stay more than 0.4 m apart.
        for p in 0..5 {
            for q in p + 1..5 {
                let d = (m(p, 16) - m(q, 16)).norm();
                assert!(d > 0.4, "people {p} and {q} {d:.2} m apart");
            }
        }
        // Each hand's nearest neighbours are 1–2 cm apart; no two markers closer than 1 cm.
        for p in 0..5 {
            for hand in 0..2 {
                let at = |k: usize| m(p, 30 + 9 * hand + k);
                let nearest = (0..9)
                    .map(|k| (0..9).filter(|&j| j != k).map(|j| (at(k) - at(j)).norm()).fold(f64::INFINITY, f64::min))
                    .fold(f64::INFINITY, f64::min);
                assert!((0.01..0.02).contains(&nearest), "hand markers {nearest} m apart");
            }
        }
    }
    // One walker without hands is the walk scene, bit for bit, with its names.
    let one = walkers_scene(&volume, &Walkers { people: 1, hands: false, path_radius: 1.0 }, 50, 100.0, 9);
    assert_eq!(one, walk_scene(&volume, 1.0, 50, 100.0, 9));
    assert_eq!(one.marker_names[0], "LFHD");
    // The hands are seen: most hand markers reach two cameras of a two-ring studio.
    let rings = [
        RingLayout { radius: 4.0, height: 2.8, ..RingLayout::default() },
        RingLayout { radius: 4.0, height: 0.5, ..RingLayout::default() },
    ];
    let rig = Rig::around_rings(16, Sensor::modern(60.0), &volume, &rings, 4);
    let heights: Vec<f64> = rig.cameras.iter().map(|c| c.exterior.centre().z).collect();
    assert!(
        heights.iter().step_by(2).all(|z| (z - 2.8).abs() < 0.2)
            && heights.iter().skip(1).step_by(2).all(|z| (z - 0.5).abs() < 0.2)
    );
    let obs = observe_scene(&rig, &scene, &ObserveSettings::default(), 5);
    let (mut seen, mut total) = (0, 0);
    for frame in &obs {
        for p in 0..5 {
            for k in 30..per_person {
                let marker = p * per_person + k;
                total += 1;
                seen += usize::from(frame.iter().filter(|cam| cam.iter().any(|o| o.marker == marker)).count() >= 2);
            }
        }
    }
    assert!(seen as f64 > 0.9 * total as f64, "hand markers seen by two cameras: {seen} of {total}");
}

#[test]
fn turbine_matches_the_paper_geometry() {
    let rig = Rig::turbine();
    let c = [rig.cameras[0].exterior.centre(), rig.cameras[1].exterior.centre()];
    assert!(((c[0] - c[1]).norm() - 13.0).abs() < 1e-9, "13 m apart");
    let turbine = Turbine::default();
    let (scene, states) = turbine_scene(&turbine, 2000, 100.0);
    let hub = |s: &TurbineState| {
        let yaw = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), s.yaw_rad);
        Vec3::new(0.0, 0.0, 15.0) + yaw * Vec3::new(-1.5, 0.0, 0.0)
    };
    for (f, s) in scene.frames.iter().zip(&states) {
        for b in 0..2 {
            for (k, r) in TURBINE_BLADE_MARKER_RADII_M.iter().enumerate() {
                let d = (f.markers[b * 4 + k].unwrap() - hub(s)).norm();
                assert!((d - r).abs() < 1e-9);
            }
        }
    }
    // Rotor plane about 20 m in front of the cameras.
    assert!(((hub(&states[0]).x - c[0].x) - 20.0).abs() < 1e-9);
    let obs = observe_scene(&rig, &scene, &ObserveSettings::default(), 9);
    for cam in 0..2 {
        let mean = obs.iter().map(|f| f[cam].len()).sum::<usize>() as f64 / obs.len() as f64;
        assert!(mean > 7.5, "camera {cam} sees {mean} of 9 markers on average");
    }
}

#[test]
fn rendered_spots_sit_at_their_true_centres() {
    let spot = |x: f64, y: f64, r: f64| Observation {
        marker: 0,
        pixel: Vector2::new(x, y),
        true_pixel: Vector2::new(x, y),
        radius_px: Vector2::new(r, r / 1.573),
    };
    let spots = [spot(100.3, 50.7, 4.0), spot(400.1, 200.45, 6.0)];
    let settings = RenderSettings { noise_grey: 0.0, ..RenderSettings::default() };
    let img = render(604, 288, &spots, &settings, 1);
    assert_eq!(img, render(604, 288, &spots, &settings, 1));
    for s in &spots {
        let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for r in 0..288 {
            for c in 0..604 {
                let w = f64::from(img.pixels[r * 604 + c]) - settings.background;
                if w > 0.0 && (c as f64 - s.true_pixel.x).abs() < 12.0 && (r as f64 - s.true_pixel.y).abs() < 12.0 {
                    sw += w;
                    sx += w * c as f64;
                    sy += w * r as f64;
                }
            }
        }
        let centre = Vector2::new(sx / sw, sy / sw);
        assert!((centre - s.true_pixel).amax() < 0.02, "{centre} vs {}", s.true_pixel);
    }
    // High gain saturates at max_value.
    let hot = render(604, 288, &spots, &RenderSettings { gain: 3.0, ..settings }, 1);
    assert_eq!(*hot.pixels.iter().max().unwrap(), 255);
}

#[test]
fn sparse_rendering_matches_the_full_renderer() {
    let spots = scattered_spots(604, 288, 40, 1.5..7.0, crate::rig::PRIMAS_PIXEL_ASPECT, 3);
    let settings = RenderSettings { noise_grey: 0.0, ..RenderSettings::default() };
    let full = render(604, 288, &spots, &settings, 1).to_u8();
    let mut sparse = Vec::new();
    render_u8_sparse(604, 288, &spots, &settings, 1, &mut sparse);
    assert_eq!(sparse.len(), full.len());
    let differ = full.iter().zip(&sparse).filter(|(a, b)| a != b).count();
    let worst = full.iter().zip(&sparse).map(|(&a, &b)| (i16::from(a) - i16::from(b)).abs()).max();
    // Only rounding at the integration shortcut can differ, by one grey level at most.
    assert!(worst <= Some(1), "largest difference {worst:?}");
    assert!(differ * 1000 < full.len(), "{differ} pixels differ");
    // With noise the marker pixels are noisy and the background is the plain level.
    render_u8_sparse(604, 288, &spots, &RenderSettings::default(), 1, &mut sparse);
    assert_eq!(sparse[0], 10);
}
