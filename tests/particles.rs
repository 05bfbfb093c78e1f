//! Particle linking on real 3D-PTV data of another tool: MyPTV's example experiment (three
//! cameras, ~40 particles a frame over 7 frames), its own matched particles linked by primas
//! with MyPTV's own bounds, against the trajectories MyPTV made of them. Reads
//! `../shared/data/myptv-example-3cam`; skips with a message where it is absent.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use primas_calib::Vec3;
use primas_recon::{LinkOptions, link_particles};

/// Whitespace-separated numeric rows.
fn rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .expect("readable")
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|v| v.parse().expect("a number")).collect())
        .collect()
}

#[test]
fn myptv_particles_link_as_myptv_links_them() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/myptv-example-3cam");
    if !dir.exists() {
        println!("skipped: {} is not on this machine", dir.display());
        return;
    }
    // `particles`: X Y Z (mm) i1 i2 i3 RMS frame; `trajectories`: id, then the same.
    let particles = rows(&dir.join("particles"));
    let trajectories = rows(&dir.join("trajectories"));
    let n_frames = particles.iter().map(|r| r[7] as usize + 1).max().expect("frames");
    let mut frames: Vec<Vec<Vec3>> = vec![Vec::new(); n_frames];
    for r in &particles {
        frames[r[7] as usize].push(Vec3::new(r[0], r[1], r[2]));
    }
    // MyPTV's track of each particle (its rows carry the particle's printed coordinates).
    let key = |frame: usize, p: &Vec3| {
        (frame, (p.x * 1e3).round() as i64, (p.y * 1e3).round() as i64, (p.z * 1e3).round() as i64)
    };
    let theirs_of: HashMap<_, i64> =
        trajectories.iter().map(|r| (key(r[8] as usize, &Vec3::new(r[1], r[2], r[3])), r[0] as i64)).collect();
    let links_of = |ids: &dyn Fn(usize, usize) -> Option<i64>| -> HashSet<(usize, usize, usize)> {
        let mut out = HashSet::new();
        for f in 0..n_frames - 1 {
            let at: HashMap<i64, usize> = (0..frames[f].len()).filter_map(|i| Some((ids(f, i)?, i))).collect();
            for j in 0..frames[f + 1].len() {
                if let Some(i) = ids(f + 1, j).and_then(|t| at.get(&t)) {
                    out.insert((f, *i, j));
                }
            }
        }
        out
    };
    let theirs = links_of(&|f, i| theirs_of.get(&key(f, &frames[f][i])).copied().filter(|&t| t >= 0));
    // MyPTV's `params_file.yml`: d_max 1.0 mm (the search radius), dv_max 1.0 mm.
    let ids = link_particles(frames.clone(), LinkOptions { max_step: 1.0, max_change: 1.0, bridge_gaps: false });
    let ours = links_of(&|f, i| i64::try_from(ids[f][i]).ok());
    let shared = ours.intersection(&theirs).count();
    println!(
        "MyPTV's example, {} particles over {n_frames} frames: MyPTV {} links, primas {} links, {shared} the same",
        particles.len(),
        theirs.len(),
        ours.len()
    );
    assert!(theirs.len() >= 150, "MyPTV's trajectories were not read ({} links)", theirs.len());
    assert!(shared * 100 >= theirs.len() * 95, "{shared} of MyPTV's {} links", theirs.len());
    assert!(ours.len() * 100 <= theirs.len() * 110, "{} links against MyPTV's {}", ours.len(), theirs.len());
}
