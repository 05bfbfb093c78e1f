//! The refractive correspondence on OpenPTV's test_cavity (4 cameras behind glass, 1,100–1,900
//! particle images a camera), frames 10001–10004 in turn: time a frame on one thread and on
//! two (the same points, checked), then frames two (or `--threads`) at a time, one thread
//! each, as a recording is matched. The peer's figure (optv) comes from
//! `benchmarks/ptv_vs_optv.py`; this bench is for profiling the search on its own.
//!
//! `cargo bench -p primas-tests --bench ptv_cavity -- [--frames=N] [--threads=T]`
//! (default 100 frames, both thread counts). Skips where `../shared/data` is absent.

use std::path::Path;
use std::time::Instant;

use nalgebra::Vector2;
use primas_calib::formats::openptv_points::read_targets;
use primas_calib::formats::read_cameras;
use primas_recon::{CorrespondOptions, Matcher};

#[path = "../support/cavity.rs"]
mod cavity;

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/openptv-test-cavity/sequence");
    if !dir.exists() {
        println!("skipped: {} is not on this machine", dir.display());
        return;
    }
    let arg = |name: &str| {
        std::env::args().find_map(|a| a.strip_prefix(&format!("--{name}=")).and_then(|v| v.parse::<usize>().ok()))
    };
    let frames = arg("frames").unwrap_or(100);
    let threads: Vec<usize> = arg("threads").map_or(vec![1, 2], |t| vec![t]);
    let cameras = read_cameras(&dir.join("parameters/ptv.par"), None).expect("cameras").cameras;
    let centres: Vec<Vec<Vec<Vector2<f64>>>> = (10001..=10004)
        .map(|f| {
            (1..=4)
                .map(|c| {
                    let targets = read_targets(&dir.join(format!("img_orig/cam{c}.{f}_targets"))).expect("targets");
                    targets.iter().map(|t| Vector2::new(t.x, t.y)).collect()
                })
                .collect()
        })
        .collect();
    let options = cavity::search_options();
    let mut reference: Option<(Vec<usize>, u64)> = None;
    for t in threads {
        let matcher = Matcher::new(&cameras, CorrespondOptions { threads: t, ..options });
        let start = Instant::now();
        let mut found = Vec::new();
        let mut fingerprint = Fingerprint::default();
        for k in 0..frames {
            let points = matcher.frame(&centres[k % 4], &[]);
            if k < 4 {
                found.push(points.len());
                for p in &points {
                    fingerprint.add(p.views.iter().flat_map(|&(c, i)| [c as u64, i as u64]));
                    fingerprint.add(p.triangulated.position.iter().map(|x| x.to_bits()));
                }
            }
        }
        let per_frame = start.elapsed().as_secs_f64() / frames as f64;
        if let Some(reference) = &reference {
            assert_eq!(reference, &(found.clone(), fingerprint.0), "{t} threads found other points");
        }
        println!(
            "test_cavity, {t} thread(s): {:.2} ms a frame over {frames} frames; points {found:?}, fingerprint {:016x}",
            per_frame * 1e3,
            fingerprint.0
        );
        reference = Some((found, fingerprint.0));
    }
    // A recording's frames are independent: each thread matches its own frames, one thread a
    // frame (as `reconstruct --particles --threads T` does); the points checked against the
    // one-thread run's.
    let parallel = arg("threads").unwrap_or(2).max(2);
    let matcher = Matcher::new(&cameras, CorrespondOptions { threads: 1, ..options });
    let start = Instant::now();
    let counts: Vec<Vec<usize>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..parallel)
            .map(|t| {
                let (matcher, centres) = (&matcher, &centres);
                scope.spawn(move || {
                    (t..frames).step_by(parallel).map(|k| matcher.frame(&centres[k % 4], &[]).len()).collect::<Vec<_>>()
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("a worker")).collect()
    });
    let per_frame = start.elapsed().as_secs_f64() / frames as f64;
    if let Some((found, _)) = &reference {
        for (t, counts) in counts.iter().enumerate() {
            for (n, k) in counts.iter().zip((t..frames).step_by(parallel)) {
                assert_eq!(*n, found[k % 4], "frame {k} on thread {t}");
            }
        }
    }
    println!(
        "test_cavity, frames {parallel} at a time, one thread each: {:.2} ms a frame over {frames} frames",
        per_frame * 1e3
    );
}

/// FNV-1a over the first four frames' views and positions' bits: a change of the search that
/// changes any point changes it.
struct Fingerprint(u64);

impl Default for Fingerprint {
    fn default() -> Self {
        Fingerprint(0xcbf2_9ce4_8422_2325)
    }
}

impl Fingerprint {
    fn add(&mut self, words: impl Iterator<Item = u64>) {
        for w in words {
            for byte in w.to_le_bytes() {
                self.0 = (self.0 ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
}
