//! Correspondence + triangulation + tracking of the walking person, frames per second on
//! one core (PRIMAS needs 100). Peers are timed on the same points by
//! `benchmarks/recon_vs_peers.py`.
//!
//! Run: `cargo bench -p primas-recon --bench walk_fps`

use std::time::Instant;

use nalgebra::Vector2;
use primas_recon::{CorrespondOptions, TrackerOptions, reconstruct};
use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};

fn main() {
    let frames = 10_000;
    println!("walking person, 30 markers, sigma 0.1 px, {frames} frames, one core");
    for cams in [2usize, 3, 6, 12] {
        let volume = Volume::cube_on_floor(3.0);
        let rig = Rig::around(cams, Sensor::primas(60.0), &volume, RingLayout::default(), 1);
        let scene = primas_sim::walk_scene(&volume, 1.0, frames, 100.0, 1);
        let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 1);
        let centres: Vec<Vec<Vec<Vector2<f64>>>> =
            obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
        let options = TrackerOptions { correspond: CorrespondOptions::for_noise(0.1), ..TrackerOptions::default() };
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = Instant::now();
            let rec = reconstruct(&rig.cameras, &centres, options);
            best = best.min(t.elapsed().as_secs_f64());
            std::hint::black_box(rec);
        }
        let n: usize = centres.iter().flatten().map(Vec::len).sum();
        println!(
            "{cams:>2} cameras: {:>8.0} frames/s ({:.1} µs/frame, {:.0}x the 100 Hz of PRIMAS; {:.1} centres/frame)",
            frames as f64 / best,
            best / frames as f64 * 1e6,
            frames as f64 / best / 100.0,
            n as f64 / frames as f64
        );
    }
}
