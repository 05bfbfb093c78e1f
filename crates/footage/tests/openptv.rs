//! The box's detection on OpenPTV's own real images (`../shared/data/openptv-test-cavity`),
//! against OpenPTV's stored detections on exactly these images. Skips where the data are
//! absent.
//!
//! Conventions (stated in the README): OpenPTV's pixel origin is the corner of the first
//! pixel (its centres are ours + 0.5); a pixel is bright there when `g > t`, here when
//! `g ≥ t` (so our threshold is OpenPTV's + 1); OpenPTV grows its targets 4-connected; the
//! stored targets weight the high-passed grey values `g` (not `g − t`).

use std::path::{Path, PathBuf};

use primas_footage::{Channel, TargetRecognition, read_image, recognise_targets};

fn data() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/openptv-test-cavity/calibration");
    if d.join("cal/cam1.tif").exists() {
        Some(d)
    } else {
        eprintln!("skipped: {} is absent", d.display());
        None
    }
}

/// OpenPTV's `_targets` file: (x, y, n, nx, ny, sumg), OpenPTV's pixel convention.
fn targets(path: &Path) -> Vec<(f64, f64, u32, u32, u32, u64)> {
    let text = std::fs::read_to_string(path).expect("targets file");
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<&str> = l.split_whitespace().collect();
            Some((
                v[1].parse().ok()?,
                v[2].parse().ok()?,
                v[3].parse().ok()?,
                v[4].parse().ok()?,
                v[5].parse().ok()?,
                v[6].parse().ok()?,
            ))
        })
        .collect()
}

/// targ_rec.par: thresholds per camera, then discont, nnmin, nnmax, nxmin, nxmax, nymin, nymax, sumg_min.
fn targ_rec(dir: &Path) -> (Vec<u16>, [u64; 8]) {
    let v: Vec<u64> = std::fs::read_to_string(dir.join("parameters/targ_rec.par"))
        .expect("targ_rec.par")
        .split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect();
    (v[..4].iter().map(|&t| t as u16).collect(), v[4..12].try_into().expect("8 limits"))
}

#[test]
fn openptv_calibration_images_give_openptv_targets() {
    let Some(dir) = data() else { return };
    let (thresholds, limits) = targ_rec(&dir);
    let [_disco, nn_min, nn_max, nx_min, nx_max, ny_min, ny_max, sumg_min] = limits;
    let mut worst_median = 0.0f64;
    for cam in 0..4 {
        let image = read_image(&dir.join(format!("cal/cam{}.tif", cam + 1)), Channel::Luminance).expect("image");
        assert_eq!((image.width, image.height, image.bits()), (1280, 1024, 8));
        let settings = TargetRecognition {
            threshold: thresholds[cam],
            pixels: [nn_min as u32, nn_max as u32],
            width: [nx_min as u32, nx_max as u32],
            height: [ny_min as u32, ny_max as u32],
            sum_grey_min: sumg_min,
        };
        let ours = recognise_targets(&image, &settings).expect("detect");
        let theirs = targets(&dir.join(format!("cal/cam{}.tif_targets", cam + 1)));
        // Match each of theirs to our nearest centre within 1 px.
        let mut used = vec![false; ours.len()];
        let mut diffs = Vec::new();
        let mut missed = 0;
        for t in &theirs {
            let (tx, ty) = (t.0 - 0.5, t.1 - 0.5);
            let best = ours
                .iter()
                .enumerate()
                .map(|(i, m)| (i, (m.x() - tx).hypot(m.y() - ty)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((i, d)) if d < 1.0 && !used[i] => {
                    used[i] = true;
                    if t.2 >= 4 {
                        diffs.push((d, t.2, ours[i].area));
                    }
                }
                _ => {
                    missed += 1;
                    if std::env::var("PTV_DEBUG").is_ok() && missed < 15 {
                        let near = ours
                            .iter()
                            .min_by(|a, b| (a.x() - tx).hypot(a.y() - ty).total_cmp(&(b.x() - tx).hypot(b.y() - ty)));
                        println!("  missed {t:?} nearest {near:?}");
                    }
                }
            }
        }
        let extra = used.iter().filter(|u| !**u).count();
        let same_pixels: Vec<f64> = diffs.iter().filter(|d| d.1 == d.2).map(|d| d.0).collect();
        let mut all: Vec<f64> = diffs.iter().map(|d| d.0).collect();
        all.sort_by(f64::total_cmp);
        let mut same = same_pixels.clone();
        same.sort_by(f64::total_cmp);
        let q = |v: &[f64], p: f64| v.get(((v.len() as f64 - 1.0) * p) as usize).copied().unwrap_or(f64::NAN);
        println!(
            "camera {}: OpenPTV {} targets, ours {}: matched {}, missed {missed}, extra {extra}; centre difference median {:.4} px, 90 % {:.4} px; same pixel count {} targets: median {:.4} px, 90 % {:.4} px",
            cam + 1,
            theirs.len(),
            ours.len(),
            theirs.len() - missed,
            q(&all, 0.5),
            q(&all, 0.9),
            same.len(),
            q(&same, 0.5),
            q(&same, 0.9)
        );
        worst_median = worst_median.max(q(&same, 0.5));
        assert!(
            missed * 10 < theirs.len() * 3,
            "camera {}: {missed} of {} OpenPTV targets missed",
            cam + 1,
            theirs.len()
        );
    }
    assert!(worst_median < 0.1, "targets of the same pixels differ by a median {worst_median:.4} px");
}
