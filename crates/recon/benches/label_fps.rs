//! Labelling speed: the walking person (30 markers, 6 cameras) reconstructed once, then
//! labelled offline (`label_trial`: both passes) and online (`Labeller::frame`, per-frame
//! latency). No open peer labels markers, so the ratio given is against the reconstruction
//! and tracking of the same frames in the same run.
//!
//! Run: `cargo bench -p primas-recon --bench label_fps`

use std::time::Instant;

use nalgebra::Vector2;
use primas_calib::Vec3;
use primas_recon::{
    CorrespondOptions, LabelOptions, Labeller, LearnOptions, MarkerSet, TrackerOptions, label_trial, reconstruct,
};
use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};

fn main() {
    let frames = 10_000;
    let volume = Volume::cube_on_floor(3.0);
    let rig = Rig::around(6, Sensor::primas(60.0), &volume, RingLayout::default(), 1);
    let scene = primas_sim::walk_scene(&volume, 1.0, frames, 100.0, 1);
    let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 1);
    let centres: Vec<Vec<Vec<Vector2<f64>>>> =
        obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
    let options = TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() };
    let t = Instant::now();
    let rec = reconstruct(&rig.cameras, &centres, options);
    let reconstruct_s = t.elapsed().as_secs_f64();
    let input: Vec<Vec<(u64, Vec3)>> = rec
        .reports
        .iter()
        .map(|r| r.points.iter().map(|p| (p.track, p.point.triangulated.position)).collect())
        .collect();
    // The marker set from the first second of a second walk.
    let training = primas_sim::walk_scene(&volume, 1.0, 100, 100.0, 2);
    let rows: Vec<Vec<Option<Vec3>>> = training.frames.iter().map(|f| f.markers.clone()).collect();
    let set = MarkerSet::learn("walk", &training.marker_names, &rows, &LearnOptions::default());
    let labeller = Labeller::new(&set, LabelOptions::default()).expect("a learnt set is valid");

    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        std::hint::black_box(label_trial(&labeller, &input));
        best = best.min(t.elapsed().as_secs_f64());
    }
    let mut online = labeller.clone();
    let mut latency: Vec<f64> = input
        .iter()
        .map(|f| {
            let t = Instant::now();
            std::hint::black_box(online.frame(f));
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    latency.sort_by(f64::total_cmp);
    let at = |q: f64| latency[((latency.len() - 1) as f64 * q) as usize];
    let points: usize = input.iter().map(Vec::len).sum();
    println!(
        "walking person, 30 markers, 6 cameras, {frames} frames ({:.1} points/frame), one core",
        points as f64 / frames as f64
    );
    println!(
        "offline label_trial (forwards and backwards): {:.0} frames/s ({:.1} µs/frame; reconstruction + tracking of the same frames: {:.0} frames/s, labelling costs {:.2}x of it)",
        frames as f64 / best,
        best / frames as f64 * 1e6,
        frames as f64 / reconstruct_s,
        best / reconstruct_s
    );
    println!(
        "online Labeller::frame: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs per frame",
        at(0.5),
        at(0.99),
        latency[latency.len() - 1]
    );
}
