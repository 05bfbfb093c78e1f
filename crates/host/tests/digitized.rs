//! A lab's wand calibration from hand-digitized points, as an easyWand user does it: DLTdv's
//! point file (1-based pixels, y up, NaN where missing), a camera profile with nominal focal
//! lengths, one command, the wand score; then the cameras out as DLT coefficients.

use std::process::Command;

use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};

#[path = "support/scratch.rs"]
mod scratch;

fn dir(name: &str) -> scratch::Scratch {
    scratch::Scratch::new(&format!("primas-digitized-{}-{name}", std::process::id()))
}

/// A small deterministic generator in [0, 1).
fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// DLTdv's file of a 2-marker wand: 2.5 px of noise, 6 % of points mis-clicked by 15-50 px,
/// 3 % missing, 5 % of camera frames with the ends swapped.
fn dltdv_csv(rig: &Rig, frames: usize, seed: u64) -> String {
    let volume = Volume::cube_on_floor(3.0);
    let scene = primas_sim::wand_scene(&[0.0, 0.5], &volume, frames, rig.rate_hz, seed);
    let obs = primas_sim::observe_scene(rig, &scene, &ObserveSettings { noise_px: 2.5, ..Default::default() }, seed);
    let n = rig.cameras.len();
    let mut header = Vec::new();
    for p in 1..=2 {
        for c in 1..=n {
            header.push(format!("pt{p}_cam{c}_X"));
            header.push(format!("pt{p}_cam{c}_Y"));
        }
    }
    let mut text = header.join(",") + "\n";
    let mut state = seed;
    for per_camera in &obs {
        let mut cells = vec!["NaN".to_string(); 4 * n];
        for (c, list) in per_camera.iter().enumerate() {
            let swap = uniform(&mut state) < 0.05;
            for o in list {
                if uniform(&mut state) < 0.03 {
                    continue;
                }
                let mut p = o.pixel;
                if uniform(&mut state) < 0.06 {
                    let (r, a) = (15.0 + 35.0 * uniform(&mut state), std::f64::consts::TAU * uniform(&mut state));
                    p += nalgebra::Vector2::new(r * a.cos(), r * a.sin());
                }
                let marker = if swap { 1 - o.marker } else { o.marker };
                let h = f64::from(rig.cameras[c].height);
                cells[marker * 2 * n + 2 * c] = format!("{}", p.x + 1.0);
                cells[marker * 2 * n + 2 * c + 1] = format!("{}", h - p.y);
            }
        }
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    text
}

/// easyWand's profile of the rig with focal lengths 4 % off, written by primas' own writer.
fn profile(rig: &Rig, path: &std::path::Path) {
    let given: Vec<primas_calib::Camera> = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let mut g = cam.clone();
            let f = if c % 2 == 0 { 1.04 } else { 0.96 };
            g.interior.fx *= f;
            g.interior.fy *= f;
            g
        })
        .collect();
    primas_calib::formats::write_cameras(path, &given, primas_calib::formats::CameraFormat::EasywandProfile).unwrap();
}

/// One rig of the sweep in primas-tests' wand_digitized (which measures how often the start
/// reaches the minimum), digitized into `dir`: the rig, its DLTdv point file and its easyWand
/// profile with focal lengths 4 % off.
fn digitized_rig(dir: &std::path::Path) -> (Rig, std::path::PathBuf, std::path::PathBuf) {
    let seed = 4;
    let rig = Rig::around(3, Sensor::modern(60.0), &Volume::cube_on_floor(3.0), RingLayout::default(), seed);
    let (csv, prof) = (dir.join("wand_xypts.csv"), dir.join("profile.txt"));
    std::fs::write(&csv, dltdv_csv(&rig, 120, seed)).unwrap();
    profile(&rig, &prof);
    (rig, csv, prof)
}

/// `primas calibrate POINTS.csv --method wand --wand 0,0.5 --interior PROFILE --refine fx,fy
/// EXTRA… --out OUT`: the one command a DLTdv user runs.
fn calibrate(
    csv: &std::path::Path,
    profile: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["calibrate", csv.to_str().unwrap(), "--method", "wand", "--wand", "0,0.5", "--interior"])
        .arg(profile)
        .args(["--refine", "fx,fy"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn wand_from_dltdv_points_in_one_command() {
    let d = dir("wand");
    let (rig, csv, prof) = digitized_rig(&d);
    let out = d.join("wand.json");
    let run = calibrate(&csv, &prof, &out, &[]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stdout}\n{stderr}");
    println!("{stdout}");
    // The wand score easyWand users judge by, and the gross errors named.
    let score: f64 = stdout
        .split("wand score ")
        .nth(1)
        .and_then(|s| s.split(';').next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no wand score in {stdout}"));
    assert!(score < 2.5, "wand score {score}");
    assert!(stdout.contains("set aside as outliers"), "{stdout}");
    let cams = primas_calib::load_cameras(&out).unwrap();
    // Focal lengths 4 % off in the profile come back to within 2.5 % (their standard
    // deviations from three cameras are 1-2 %).
    for (c, t) in cams.iter().zip(&rig.cameras) {
        let e = (c.interior.fx / t.interior.fx - 1.0).abs();
        assert!(e < 0.025, "{}: focal length {e:.4} off", c.name);
    }
    // And out as easyWand's DLT coefficients: not with the world origin at the reference
    // camera's centre (DLT-11 cannot hold that; the error says so), but once it is moved.
    let dlt = d.join("wand_dltCoefs.csv");
    let convert = |from: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_primas"))
            .args(["convert", from.to_str().unwrap(), "--to", "dlt", "--out", dlt.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let refused = convert(&out);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("principal plane"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let moved: Vec<primas_calib::Camera> = cams
        .iter()
        .map(|c| {
            let mut c = c.clone();
            let centre = c.exterior.centre() + primas_calib::Vec3::new(0.0, 0.0, -1.5);
            c.exterior = primas_calib::Exterior::from_centre(centre, c.exterior.rotation);
            c
        })
        .collect();
    let moved_path = d.join("moved.json");
    primas_calib::save_cameras(&moved_path, &moved).unwrap();
    let conv = convert(&moved_path);
    assert!(conv.status.success(), "{}", String::from_utf8_lossy(&conv.stderr));
    assert!(String::from_utf8_lossy(&conv.stderr).contains("distortion is dropped"));
    let options =
        primas_calib::formats::ImportOptions { image_sizes: cams.iter().map(|c| (c.width, c.height)).collect() };
    let back = primas_calib::formats::read_cameras_with(&dlt, None, &options).unwrap();
    assert_eq!(back.cameras.len(), 3);
    // Without distortion the same centres: a point 3 m in front of each camera projects alike.
    for (a, b) in moved.iter().zip(&back.cameras) {
        assert!((a.exterior.centre() - b.exterior.centre()).norm() < 1e-9);
    }
}

/// The same rig as one camera model: `--fixed-aspect --shared-interior` gives the three
/// cameras one interior (bit-identical) with the profile's aspect, its focal length nearer
/// the truth than the profile's 4 % (three cameras' views fix one focal length better than
/// three), and a bad group list is refused with the flag named.
#[test]
fn one_camera_model_shares_its_interior() {
    let d = dir("shared");
    let (rig, csv, prof) = digitized_rig(&d);
    let out = d.join("wand.json");
    let run = calibrate(&csv, &prof, &out, &["--fixed-aspect", "--shared-interior"]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    println!("{stdout}");
    let cams = primas_calib::load_cameras(&out).unwrap();
    for c in &cams[1..] {
        assert_eq!(c.interior, cams[0].interior, "{}", c.name);
    }
    let truth = &rig.cameras[0].interior;
    assert!((cams[0].interior.fy / cams[0].interior.fx - truth.fy / truth.fx).abs() < 1e-12);
    let e = (cams[0].interior.fx / truth.fx - 1.0).abs();
    println!("the shared focal length is {:.2} % off the truth", 100.0 * e);
    assert!(e < 0.02, "shared focal length {e:.4} off");
    let refused = calibrate(&csv, &prof, &out, &["--shared-interior", "0,1"]);
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("interior groups: 2 labels given for 3 cameras"), "{stderr}");
}

/// A tank's dumbbell, digitized: four cameras in air look through one 8 mm glass wall into
/// water (1.33); DLTdv's file of a 30 mm dumbbell waved through it (0.1 px of noise), and the
/// cameras as roughly placed (three of them 10 mm and 1° off) with the water's index taken
/// as 1.345. Returns (the point file, the camera file).
fn tank_digitized(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    use primas_calib::{Camera, Exterior, Interior, Vec3, Window};
    let window = |n_object| Window {
        normal: [0.0, 0.0, -1.0],
        distance: 0.1,
        thickness: 0.008,
        n_camera: 1.0,
        n_window: 1.49,
        n_object,
    };
    let camera = |i: usize, n_object: f64, off: [f64; 6]| {
        let (x, y) = [(-0.35, -0.2), (0.35, -0.2), (-0.35, 0.2), (0.35, 0.2)][i];
        let exterior = Exterior::look_at(Vec3::new(x, y, -0.7), Vec3::zeros(), Vec3::new(0.0, -1.0, 0.0)).unwrap();
        let mut c = Camera::new(
            format!("cam{i}"),
            1280,
            1024,
            Interior::pinhole(2500.0, 2500.0, 640.0, 512.0),
            exterior.perturbed(&off),
        );
        c.window = Some(window(n_object));
        c
    };
    let truth: Vec<Camera> = (0..4).map(|i| camera(i, 1.33, [0.0; 6])).collect();
    let off = [0.017, -0.01, 0.012, 0.01, -0.008, 0.01];
    let start: Vec<Camera> = (0..4).map(|i| camera(i, 1.345, if i == 0 { [0.0; 6] } else { off })).collect();
    let mut state = 17u64;
    // About 0.1 px: a sum of four uniforms, centred.
    let mut noise = || 0.1 * (0..4).map(|_| uniform(&mut state) - 0.5).sum::<f64>() * 3f64.sqrt();
    let mut text = (1..=2)
        .flat_map(|p| (1..=4).flat_map(move |c| [format!("pt{p}_cam{c}_X"), format!("pt{p}_cam{c}_Y")]))
        .collect::<Vec<_>>()
        .join(",")
        + "\n";
    let mut pick = 99u64;
    for _ in 0..150 {
        let mut u = || 2.0 * uniform(&mut pick) - 1.0;
        let centre = Vec3::new(u(), u(), u()) * 0.04;
        let d = Vec3::new(u(), u(), u()).normalize();
        let mut cells = Vec::new();
        for end in [centre - d * 0.015, centre + d * 0.015] {
            for cam in &truth {
                let p = cam.project(&end).unwrap();
                cells.push(format!("{}", p.x + noise() + 1.0));
                cells.push(format!("{}", f64::from(cam.height) - (p.y + noise())));
            }
        }
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    let (csv, cameras) = (dir.join("tank_xypts.csv"), dir.join("tank-start.json"));
    std::fs::write(&csv, text).unwrap();
    primas_calib::save_cameras(&cameras, &start).unwrap();
    (csv, cameras)
}

/// Through the tank from the command line: the wand calibration refines the given cameras
/// (the automatic start assumes straight rays) and estimates the water's index, one for the
/// four windows; the switches are refused where they cannot apply.
#[test]
fn a_tank_wand_from_given_cameras_estimates_the_water() {
    let d = dir("tank");
    let (csv, start) = tank_digitized(&d);
    let out = d.join("tank-cameras.json");
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_primas"))
            .args(["calibrate", csv.to_str().unwrap(), "--method", "wand", "--wand", "0,0.03", "--interior"])
            .arg(&start)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let done = run(&["--from-given", "--refine-object-index"]);
    let text = String::from_utf8_lossy(&done.stdout).to_string() + &String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success(), "{text}");
    let cameras = primas_calib::load_cameras(&out).unwrap();
    let index: Vec<f64> = cameras.iter().map(|c| c.window.unwrap().n_object).collect();
    assert!(index.iter().all(|n| (n - index[0]).abs() < 1e-12), "one index: {index:?}");
    assert!((index[0] - 1.33).abs() < 0.005, "water index {} (truth 1.33)\n{text}", index[0]);
    assert!(text.contains("wand length 30.0"), "{text}");
    let wand = text.lines().find(|l| l.contains("wand length")).unwrap_or_default();
    println!("tank from the command line: water index {:.5} (truth 1.33, started 1.345); {}", index[0], wand.trim());

    // Straight-ray cameras have no window to move; the plate calibration has no start.
    let straight: Vec<primas_calib::Camera> = primas_calib::load_cameras(&start)
        .unwrap()
        .into_iter()
        .map(|c| primas_calib::Camera { window: None, ..c })
        .collect();
    primas_calib::save_cameras(&start, &straight).unwrap();
    let refused = run(&["--from-given", "--refine-window"]);
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && e.contains("--refine-window: no camera of --interior"), "{e}");
    let plate = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["calibrate", csv.to_str().unwrap(), "--method", "plate", "--interior"])
        .arg(&start)
        .args(["--from-given", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&plate.stderr);
    assert!(!plate.status.success() && e.contains("--from-given is for --method wand"), "{e}");
}
