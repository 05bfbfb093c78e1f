//! Labelling real human motion: the 55 labelled markers of a Qualisys trial (ezc3d's test
//! file, real skin motion), projected through a simulated rig with noise, dropped views and
//! the centres shuffled, reconstructed and tracked, then labelled from a marker set learnt
//! from the trial's first second. Also the C3D reader on real files.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use primas_calib::Vec3;
use primas_host::c3d;
use primas_recon::{CorrespondOptions, LabelOptions, Labeller, LearnOptions, MarkerSet, TrackerOptions, label_trial};
use primas_sim::{Rig, RingLayout, Sensor, Volume};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn data(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/c3d-ezc3d-testfiles").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipped: {} is absent", p.display());
        None
    }
}

#[test]
fn c3d_reader_reads_real_files() {
    let Some(path) = data("Qualisys.c3d") else { return };
    let q = c3d::read(&std::fs::read(&path).unwrap(), "Qualisys.c3d").unwrap();
    assert_eq!((q.labels.len(), q.positions.len(), q.rate_hz, q.first_frame), (55, 340, 200.0, 705));
    assert_eq!(&q.labels[..5], ["L_IAS", "L_IPS", "R_IPS", "R_IAS", "SNJ"]);
    // ezc3d 1.5's values for the first and last samples, in metres.
    let first = q.positions[0][0].unwrap();
    for (got, want) in first.iter().zip([-0.22012261963, 0.30642480469, 0.84633612061]) {
        assert!((got - want).abs() < 1e-9, "{first:?}");
    }
    let last = q.positions[339][54].unwrap();
    for (got, want) in last.iter().zip([2.19834741211, 0.0121504097, 1.30231555176]) {
        assert!((got - want).abs() < 1e-9, "{last:?}");
    }
    assert!(q.warnings.is_empty(), "{:?}", q.warnings);
    // Optotrak's file says 1,149 frames and holds 29: read them and say so.
    let Some(path) = data("Optotrak.c3d") else { return };
    let o = c3d::read(&std::fs::read(&path).unwrap(), "Optotrak.c3d").unwrap();
    assert_eq!((o.labels.len(), o.positions.len()), (54, 29));
    assert!(o.warnings.iter().any(|w| w.contains("1149 frames")), "{:?}", o.warnings);
    // Damaged files fail with a reason, never a panic.
    let bytes = std::fs::read(data("Qualisys.c3d").unwrap()).unwrap();
    for cut in [0, 10, 511, 512, 600, 2000, 14_000] {
        let _ = c3d::read(&bytes[..cut], "cut");
    }
    let mut garbled = bytes.clone();
    for b in garbled.iter_mut().skip(512).step_by(7).take(400) {
        *b = b.wrapping_mul(31).wrapping_add(7);
    }
    let _ = c3d::read(&garbled, "garbled");
}

/// The trial's truth as `[frame][marker]`.
type Trial = (Vec<String>, f64, Vec<Vec<Option<Vec3>>>);

fn trial() -> Option<Trial> {
    let path = data("Qualisys.c3d")?;
    let q = c3d::read(&std::fs::read(path).unwrap(), "Qualisys.c3d").unwrap();
    let truth =
        q.positions.iter().map(|row| row.iter().map(|p| p.map(|p| Vec3::new(p[0], p[1], p[2]))).collect()).collect();
    Some((q.labels, q.rate_hz, truth))
}

#[test]
fn real_human_motion_is_labelled() {
    // A well-set-up lab, and a poor one: five cameras, noisy centres, a fifth of all views
    // lost; and a studio's sixteen as poorly set up (where two-view points keep to their
    // tracks' predictions and near points are one: 1.05 tracks a marker, 1.11 without).
    for (cameras, noise_px, drop) in [(8, 0.2, 0.05), (5, 0.5, 0.2), (16, 0.5, 0.2)] {
        labelling_through_a_rig(cameras, noise_px, drop);
    }
}

fn labelling_through_a_rig(cameras: usize, noise_px: f64, drop: f64) {
    let Some((names, rate, truth)) = trial() else { return };
    // The marker set from the first second, as a lab would make it from a labelled trial.
    let set = MarkerSet::learn("qualisys", &names, &truth[..rate as usize], &LearnOptions::default());
    eprintln!("marker set: {} markers, {} links, {} segments", set.markers.len(), set.links.len(), set.segments.len());
    // Eight cameras round the 3 m walkway.
    let volume = Volume { centre: Vec3::new(0.92, 0.2, 0.75), half_size: Vec3::new(1.6, 0.5, 0.8) };
    let layout = RingLayout { radius: 5.0, height: 2.2, jitter: 0.1, k1: -0.05 };
    let rig = Rig::around(cameras, Sensor::modern(70.0), &volume, layout, 11);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // centres[f][c], and which marker each centre is.
    let mut centres: Vec<Vec<Vec<Vector2<f64>>>> = Vec::new();
    let mut marker_of: Vec<Vec<Vec<usize>>> = Vec::new();
    for row in &truth {
        let (mut cs, mut ms) = (Vec::new(), Vec::new());
        for cam in &rig.cameras {
            let mut seen: Vec<(Vector2<f64>, usize)> = row
                .iter()
                .enumerate()
                .filter_map(|(m, p)| {
                    let pixel = cam.project(&(*p)?).filter(|px| cam.contains(px))?;
                    let (a, b): (f64, f64) = (StandardNormal.sample(&mut rng), StandardNormal.sample(&mut rng));
                    Some((pixel + Vector2::new(a, b) * noise_px, m))
                })
                .collect();
            seen.retain(|_| !rng.random_bool(drop));
            for i in (1..seen.len()).rev() {
                seen.swap(i, rng.random_range(0..=i));
            }
            cs.push(seen.iter().map(|s| s.0).collect());
            ms.push(seen.iter().map(|s| s.1).collect());
        }
        centres.push(cs);
        marker_of.push(ms);
    }
    let options = TrackerOptions {
        rate_hz: rate,
        correspond: CorrespondOptions::for_noise(noise_px),
        ..TrackerOptions::default()
    };
    let rec = primas_recon::reconstruct(&rig.cameras, &centres, options);
    let input: Vec<Vec<(u64, Vec3)>> = rec
        .reports
        .iter()
        .map(|r| r.points.iter().map(|p| (p.track, p.point.triangulated.position)).collect())
        .collect();
    let labeller = Labeller::new(&set, LabelOptions::default()).unwrap();
    let labels = label_trial(&labeller, &input);

    let (mut points, mut labelled, mut correct, mut longest_swap) = (0usize, 0usize, 0usize, 0usize);
    let mut wrong_run: HashMap<u64, usize> = HashMap::new();
    let mut tracks_of: Vec<HashSet<u64>> = vec![HashSet::new(); names.len()];
    for (f, report) in rec.reports.iter().enumerate() {
        for (i, tp) in report.points.iter().enumerate() {
            // The marker this point is: the nearest of the markers its centres came from.
            let Some(m) = tp
                .point
                .views
                .iter()
                .map(|&(c, k)| marker_of[f][c][k])
                .min_by(|a, b| {
                    let d = |m: usize| (tp.point.triangulated.position - truth[f][m].unwrap()).norm();
                    d(*a).total_cmp(&d(*b))
                })
                .filter(|&m| (tp.point.triangulated.position - truth[f][m].unwrap()).norm() < 0.01)
            else {
                continue;
            };
            points += 1;
            tracks_of[m].insert(tp.track);
            if let Some(l) = labels[f][i] {
                labelled += 1;
                if l == m {
                    correct += 1;
                    wrong_run.remove(&tp.track);
                } else {
                    let run = wrong_run.entry(tp.track).or_insert(0);
                    *run += 1;
                    longest_swap = longest_swap.max(*run);
                }
            }
        }
    }
    let (share, right) = (labelled as f64 / points as f64, correct as f64 / points as f64);
    let tracks_per_marker = tracks_of.iter().map(HashSet::len).sum::<usize>() as f64 / names.len() as f64;
    eprintln!(
        "Qualisys.c3d through {cameras} simulated cameras ({noise_px} px, {:.0} % of views dropped): {points} marker-frames, {:.3} % labelled, {:.3} % labelled right, longest swap {longest_swap} frames, {tracks_per_marker:.2} tracks per marker before labelling",
        drop * 100.0,
        100.0 * share,
        100.0 * right
    );
    assert!(right >= 0.995, "{right}");
    assert!(longest_swap <= 5, "{longest_swap}");
    if cameras >= primas_recon::MANY_CAMERAS {
        assert!(tracks_per_marker <= 1.08, "{tracks_per_marker} tracks a marker");
    }
}

#[test]
fn gaps_in_real_motion_are_filled_from_the_model() {
    // Spans of 5-50 frames cut from every marker of the real trial, refilled by the spline
    // alone and by the model (rigid segment, then pattern), against the real positions.
    let Some((names, rate, truth)) = trial() else { return };
    let set = MarkerSet::learn("qualisys", &names, &truth[..rate as usize], &LearnOptions::default());
    let model = set.model().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut cut = truth.clone();
    let mut holes = Vec::new();
    for m in 0..names.len() {
        let len = rng.random_range(5..=50);
        let start = rng.random_range(10..truth.len() - len - 10);
        for row in &mut cut[start..start + len] {
            row[m] = None;
        }
        holes.push((m, start, len));
    }
    let error = |filled: &[Vec<Option<Vec3>>]| {
        let (mut sum2, mut n, mut missing) = (0.0, 0usize, 0usize);
        for &(m, start, len) in &holes {
            for f in start..start + len {
                match filled[f][m] {
                    Some(p) => {
                        sum2 += (p - truth[f][m].unwrap()).norm_squared();
                        n += 1;
                    }
                    None => missing += 1,
                }
            }
        }
        ((sum2 / n.max(1) as f64).sqrt() * 1e3, missing)
    };
    let spline_only = {
        let mut rows = cut.clone();
        for m in 0..names.len() {
            let mut column: Vec<Option<Vec3>> = rows.iter().map(|r| r[m]).collect();
            primas_recon::fill_gaps(&mut column, 50);
            for (r, p) in rows.iter_mut().zip(column) {
                r[m] = p;
            }
        }
        rows
    };
    let mut by_model = cut.clone();
    let filled = primas_recon::fill_from_model(&model, &mut by_model, 50);
    let (spline_mm, spline_missing) = error(&spline_only);
    let (model_mm, model_missing) = error(&by_model);
    // The samples the rigid fill took, against the spline on the same samples.
    let (mut rigid2, mut spline2, mut rigid_n) = (0.0, 0.0, 0usize);
    for &(m, start, len) in &holes {
        if model.segment_of[m].is_none() {
            continue;
        }
        for f in start..start + len {
            let t = truth[f][m].unwrap();
            let (r, s) = (by_model[f][m].unwrap() - t, spline_only[f][m].unwrap() - t);
            if (r - s).norm() > 1e-12 {
                rigid2 += r.norm_squared();
                spline2 += s.norm_squared();
                rigid_n += 1;
            }
        }
    }
    let rms = |s: f64| (s / rigid_n.max(1) as f64).sqrt() * 1e3;
    eprintln!(
        "Qualisys.c3d, one 5-50 frame gap per marker ({} samples): spline {spline_mm:.2} mm RMS, model {model_mm:.2} mm RMS \
         ({} rigid: {:.2} mm where the spline gives {:.2} mm; {} spline)",
        holes.iter().map(|h| h.2).sum::<usize>(),
        filled.rigid,
        rms(rigid2),
        rms(spline2),
        filled.spline
    );
    assert_eq!((spline_missing, model_missing), (0, 0));
    assert_eq!(filled.rigid, rigid_n);
    assert!(filled.rigid > 500, "{filled:?}");
    assert!(rms(rigid2) < 0.95 * rms(spline2), "rigid {} mm, spline {} mm", rms(rigid2), rms(spline2));
    assert!(model_mm < spline_mm, "model {model_mm} mm, spline {spline_mm} mm");
}
