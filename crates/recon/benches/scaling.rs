//! The scaling table of studio-scale reconstruction: the cost of one frame against cameras
//! (6, 12, 24, 40 on a ring, 2048 × 1088) and markers (30, 100, 200, 400 moving through a
//! 4 m volume), for correspondence + triangulation + tracking (`reconstruct`, predictions
//! claim most centres) and for correspondence alone (`Matcher::frame`, no predictions), with
//! the exponents of a least-squares fit `cost ∝ camerasᵃ · markersᵇ`.
//!
//! Run: `cargo bench -p primas-recon --bench scaling`

use std::f64::consts::TAU;
use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use primas_recon::{CorrespondOptions, Matcher, TrackerOptions, reconstruct};
use primas_sim::scene::{Frame, Scene};
use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};
use rand::{Rng, SeedableRng};

/// `markers` markers, each swinging on its own ellipse (0.1–0.3 m, 0.2–1 Hz) about a point of
/// the volume's middle, for `frames` frames at 500 Hz.
fn swarm(volume: &Volume, markers: usize, frames: usize, seed: u64) -> Scene {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let h = volume.height();
    let paths: Vec<[f64; 9]> = (0..markers)
        .map(|_| {
            [
                volume.centre.x + rng.random_range(-0.3..0.3) * h,
                volume.centre.y + rng.random_range(-0.3..0.3) * h,
                rng.random_range(0.2..0.8) * h,
                rng.random_range(0.1..0.3),
                rng.random_range(0.1..0.3),
                rng.random_range(0.05..0.15),
                rng.random_range(0.2..1.0),
                rng.random_range(0.0..TAU),
                rng.random_range(0.0..TAU),
            ]
        })
        .collect();
    let rate_hz = 500.0;
    let frames = (0..frames)
        .map(|i| {
            let t = i as f64 / rate_hz;
            let markers = paths
                .iter()
                .map(|&[x, y, z, ax, ay, az, f, p, q]| {
                    let w = TAU * f * t;
                    Some(Vector3::new(x + ax * (w + p).cos(), y + ay * (w + p).sin(), z + az * (w + q).sin()))
                })
                .collect();
            Frame { markers, occluders: Vec::new(), normals: vec![None; paths.len()] }
        })
        .collect();
    Scene {
        name: "swarm".into(),
        rate_hz,
        marker_names: (0..markers).map(|m| format!("m{m}")).collect(),
        marker_radius: vec![0.007; markers],
        frames,
    }
}

/// Least squares `ln cost = c + a ln cameras + b ln markers`: `(a, b)`.
fn fit(rows: &[(f64, f64, f64)]) -> (f64, f64) {
    let (mut ata, mut atb) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for &(cams, markers, cost) in rows {
        let x = Vector3::new(1.0, cams.ln(), markers.ln());
        ata += x * x.transpose();
        atb += x * cost.ln();
    }
    let p = ata.try_inverse().map_or(Vector3::zeros(), |inv| inv * atb);
    (p.y, p.z)
}

fn main() {
    let volume = Volume::cube_on_floor(4.0);
    let options = CorrespondOptions::for_noise(0.1);
    println!(
        "cost per frame, µs, one core (tracked: reconstruct over the frames; alone: Matcher::frame without predictions)"
    );
    println!("cameras markers  seen/cam  tracked   alone  points  points (tracked, alone: a frame)");
    let (mut tracked_rows, mut alone_rows) = (Vec::new(), Vec::new());
    for cams in [6usize, 12, 24, 40] {
        let rig = Rig::around(cams, Sensor::modern(60.0), &volume, RingLayout::default(), 1);
        for markers in [30usize, 100, 200, 400] {
            // Fewer frames where a frame costs more: each configuration about a second.
            let frames = (400_000 / (cams * markers)).clamp(20, 500);
            let scene = swarm(&volume, markers, frames, 7);
            let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 1);
            let centres: Vec<Vec<Vec<Vector2<f64>>>> =
                obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
            let t = Instant::now();
            let rec = reconstruct(
                &rig.cameras,
                &centres,
                TrackerOptions { correspond: options, ..TrackerOptions::default() },
            );
            let tracked = t.elapsed().as_secs_f64() / frames as f64;
            let points: usize = rec.points.iter().map(|f| f.iter().flatten().count()).sum();
            let matcher = Matcher::new(&rig.cameras, options);
            let alone_frames = frames.min(20);
            let t = Instant::now();
            let mut alone_points = 0;
            for frame in centres.iter().take(alone_frames) {
                alone_points += matcher.frame(frame, &[]).len();
            }
            let alone = t.elapsed().as_secs_f64() / alone_frames as f64;
            let seen = centres.iter().flatten().map(Vec::len).sum::<usize>() as f64 / (frames * cams) as f64;
            println!(
                "{cams:>7} {markers:>7} {seen:>9.1} {:>8.0} {:>6.0} {:>7.1} {:>7.1}   ({frames} frames)",
                tracked * 1e6,
                alone * 1e6,
                points as f64 / frames as f64,
                alone_points as f64 / alone_frames as f64
            );
            tracked_rows.push((cams as f64, markers as f64, tracked));
            alone_rows.push((cams as f64, markers as f64, alone));
        }
    }
    let (a, b) = fit(&tracked_rows);
    println!("tracked: cost ∝ cameras^{a:.2} · markers^{b:.2}");
    let (a, b) = fit(&alone_rows);
    println!("alone:   cost ∝ cameras^{a:.2} · markers^{b:.2}");
}
