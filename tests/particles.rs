//! Particle matching and linking on real 3D-PTV data of another tool: MyPTV's example
//! experiment (three cameras, ~40 particles a frame over 7 frames): its blobs matched by
//! primas through cameras primas calibrated on its target, against the particles MyPTV
//! matched; and its own particles linked by primas with MyPTV's own bounds, against the
//! trajectories MyPTV made of them. Reads `../shared/data/myptv-example-3cam`; skips with a
//! message where it is absent.

use std::collections::{HashMap, HashSet};

use nalgebra::Vector2;
use primas_calib::plate::{PlateOptions, calibrate_plate};
use primas_calib::{DistortionModel, Vec3};
use primas_recon::triangulate::{Rig, TriangulateOptions, View, triangulate};
use primas_recon::{CorrespondOptions, LinkOptions, Matcher, link_particles};

#[path = "support/myptv.rs"]
mod myptv;
use myptv::rows;

#[test]
fn myptv_particles_link_as_myptv_links_them() {
    let Some(dir) = myptv::dir() else { return };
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
    let ids = link_particles(frames.clone(), LinkOptions { max_step: 1.0, max_change: 1.0, bridge_gaps: 0 });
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

/// MyPTV's blobs, frame by frame, matched by primas (no tracking, three-view points as MyPTV's
/// `min_cam_match: 3`) through the cameras it calibrates on MyPTV's target (Brown–Conrady;
/// tolerances for 0.5 px of noise, the calibration's worst RMS), against the particles MyPTV
/// matched: its blob triplets, and where they are. MyPTV's cameras are another model (Tsai
/// with a polynomial correction), so their particles lie a little apart; its `ROI` is no
/// bound on them (its particles reach 25 mm beyond it), so none is given.
#[test]
fn myptv_blobs_match_as_myptv_matches_them() {
    let Some(dir) = myptv::dir() else { return };
    let (plate, observations) = myptv::target(&dir);
    let options = PlateOptions { distortion: DistortionModel::BrownConrady, ..PlateOptions::default() };
    let cameras = calibrate_plate(&plate, &observations, &[(1280, 1024); 3], &options).expect("calibrated").cameras;
    // `particles`: X Y Z (mm), the blob of each camera in its frame's list, RMS, frame.
    let particles = rows(&dir.join("particles"));
    let n_frames = particles.iter().map(|r| r[7] as usize + 1).max().expect("frames");
    let blobs: Vec<Vec<Vec<Vector2<f64>>>> = (0..3).map(|c| myptv::blobs(&dir, c, n_frames)).collect();
    let views_of = |r: &[f64]| -> Vec<(usize, usize)> { (0..3).map(|c| (c, r[3 + c] as usize)).collect() };

    // MyPTV's own triplets triangulated by primas: where its cameras put them.
    let rig = Rig::new(&cameras, 0.5);
    let mut apart: Vec<f64> = particles
        .iter()
        .map(|r| {
            let frame = r[7] as usize;
            let views: Vec<View> =
                views_of(r).iter().map(|&(c, k)| View::new(&cameras, c, blobs[c][frame][k]).expect("a view")).collect();
            let t = triangulate(&rig, &views, &TriangulateOptions::default()).expect("triangulated");
            (t.position - Vec3::new(r[0], r[1], r[2])).norm()
        })
        .collect();
    apart.sort_by(f64::total_cmp);

    let matcher = Matcher::new(&cameras, CorrespondOptions::for_noise(0.5));
    let (mut same, mut three_views, mut two_views) = (0, 0, 0);
    let mut frames = Vec::new();
    for frame in 0..n_frames {
        let centres: Vec<Vec<Vector2<f64>>> = (0..3).map(|c| blobs[c][frame].clone()).collect();
        let points = matcher.frame(&centres, &[]);
        let theirs: HashSet<Vec<(usize, usize)>> =
            particles.iter().filter(|r| r[7] as usize == frame).map(|r| views_of(r)).collect();
        for p in &points {
            if p.views.len() == 3 {
                three_views += 1;
                same += usize::from(theirs.contains(&p.views));
            } else {
                two_views += 1;
            }
        }
        frames.push(points.iter().filter(|p| p.views.len() == 3).map(|p| p.triangulated.position).collect::<Vec<_>>());
    }
    // Linked with MyPTV's bounds: the points on a track of two frames or more (a ghost
    // rarely moves on as a particle does), primas' and MyPTV's.
    let on_tracks = |frames: Vec<Vec<Vec3>>| {
        let ids = link_particles(frames, LinkOptions { max_step: 1.0, max_change: 1.0, bridge_gaps: 0 });
        let mut frames_of: HashMap<u64, usize> = HashMap::new();
        for id in ids.iter().flatten() {
            *frames_of.entry(*id).or_default() += 1;
        }
        ids.iter().flatten().filter(|id| frames_of[id] >= 2).count()
    };
    let mut their_frames = vec![Vec::new(); n_frames];
    for r in &particles {
        their_frames[r[7] as usize].push(Vec3::new(r[0], r[1], r[2]));
    }
    let (on_tracks, theirs_on_tracks) = (on_tracks(frames), on_tracks(their_frames));
    println!(
        "MyPTV's example, {n_frames} frames: MyPTV {} particles; primas {three_views} of three views ({same} with MyPTV's \
         blobs, {on_tracks} on a track of 2+ frames; MyPTV's {theirs_on_tracks}) and {two_views} of two; MyPTV's triplets through primas' cameras \
         {:.3} mm (median) / {:.3} mm (max) from MyPTV's positions",
        particles.len(),
        apart[apart.len() / 2],
        apart[apart.len() - 1]
    );
    assert!(particles.len() >= 250, "MyPTV's particles were not read ({})", particles.len());
    assert!(apart[apart.len() / 2] < 0.3, "MyPTV's triplets are {:.3} mm from its positions", apart[apart.len() / 2]);
    assert!(same * 100 >= particles.len() * 97, "{same} of MyPTV's {} particles", particles.len());
    assert!(
        three_views * 100 <= particles.len() * 110,
        "{three_views} three-view points against MyPTV's {}",
        particles.len()
    );
    assert!(on_tracks >= theirs_on_tracks, "{on_tracks} points on tracks, MyPTV's {theirs_on_tracks}");
}
