//! A 3D-PTV project moved from OpenPTV into primas with two commands: OpenPTV's detections of
//! test_cavity (real, particles in water behind glass) as a recording, then reconstructed and
//! tracked through the tank with OpenPTV's search settings. Skips where the data are absent.

use std::path::{Path, PathBuf};
use std::process::Command;

fn sequence() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/openptv-test-cavity/sequence");
    if p.exists() {
        Some(p)
    } else {
        println!("skipped: {} is not on this machine", p.display());
        None
    }
}

fn primas(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_primas")).args(args).output().expect("primas runs");
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "primas {args:?} failed:\n{text}");
    text
}

#[test]
fn openptv_targets_reconstruct_through_the_tank() {
    let Some(seq) = sequence() else { return };
    let dir = std::env::temp_dir().join(format!("primas-openptv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("scratch");
    let (rec, tracks) = (dir.join("particles.mcap"), dir.join("tracks.mcap"));
    let cameras = seq.join("parameters/ptv.par");
    let text = primas(&[
        "import-points",
        seq.join("img_orig").to_str().unwrap(),
        "--cameras",
        cameras.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(text.contains("wrote 4 frames of 4 cameras"), "{text}");
    // OpenPTV's criteria.par: depths Z −20..20 mm (its X −40..40 mm only interpolates them),
    // eps0 0.2 mm (16.7 px).
    let text = primas(&[
        "reconstruct",
        rec.to_str().unwrap(),
        "--cameras",
        cameras.to_str().unwrap(),
        "--epipolar-tol",
        "16.7",
        "--reprojection-tol",
        "12",
        "--volume",
        "-inf,-inf,-0.02,inf,inf,0.02",
        "--out",
        tracks.to_str().unwrap(),
    ]);
    println!("{text}");
    let points: f64 = text
        .split("points (")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .expect("points per frame in the summary");
    assert!(points >= 650.0, "{points} points a frame");
    let csv = dir.join("tracks.csv");
    primas(&["export", tracks.to_str().unwrap(), "--format", "csv", "--out", csv.to_str().unwrap()]);
    assert!(std::fs::metadata(&csv).expect("csv").len() > 10_000);
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap(), "--volume", "1,2,3"])
        .args(["--out", tracks.to_str().unwrap()])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("XMIN,YMIN,ZMIN"));
}
