//! A 3D-PTV project moved from OpenPTV into primas with two commands: OpenPTV's detections of
//! test_cavity (real, particles in water behind glass) as a recording, then reconstructed and
//! tracked through the tank with OpenPTV's search settings. Skips where the data are absent.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "support/scratch.rs"]
mod scratch;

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

/// test_cavity's `_targets` files (`img_orig`) as the recording `rec`, with its `ptv.par`.
fn import_detections(seq: &Path, rec: &Path) {
    let (targets, cameras) = (seq.join("img_orig"), seq.join("parameters/ptv.par"));
    let text = primas(&[
        "import-points",
        targets.to_str().unwrap(),
        "--cameras",
        cameras.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(text.contains("wrote 4 frames of 4 cameras"), "{text}");
}

#[test]
fn openptv_targets_reconstruct_through_the_tank() {
    let Some(seq) = sequence() else { return };
    let dir = scratch::Scratch::new(&format!("primas-openptv-{}", std::process::id()));
    let (rec, tracks) = (dir.join("particles.mcap"), dir.join("tracks.mcap"));
    let cameras = seq.join("parameters/ptv.par");
    import_detections(&seq, &rec);
    // OpenPTV's criteria.par: depths Z −20..20 mm (its X −40..40 mm only interpolates them),
    // eps0 0.2 mm (16.7 px).
    let reconstruct = |out: &Path, extra: &[&str]| {
        let mut args = vec!["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap()];
        args.extend(["--epipolar-tol", "16.7", "--reprojection-tol", "12", "--volume", "-inf,-inf,-0.02,inf,inf,0.02"]);
        args.extend(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        primas(&args)
    };
    let text = reconstruct(&tracks, &[]);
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
    // As particles in a flow, with `track.par`'s bounds: 5.5 mm a frame at the import's
    // 100 Hz, a step's change within 1 mm.
    let particles = dir.join("particles-tracks.mcap");
    let text = reconstruct(&particles, &["--particles", "--max-speed", "0.55", "--gate", "0.001"]);
    println!("{text}");
    assert!(text.contains("reconstructed 4 frames"), "{text}");
    primas(&["export", particles.to_str().unwrap(), "--format", "csv", "--out", csv.to_str().unwrap()]);
    let mut by_track: std::collections::BTreeMap<u64, Vec<(u32, [f64; 3])>> = std::collections::BTreeMap::new();
    for line in std::fs::read_to_string(&csv).expect("csv").lines().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        let xyz = [v[3], v[4], v[5]].map(|x| x.parse::<f64>().expect("a coordinate"));
        by_track.entry(v[2].parse().expect("a track")).or_default().push((v[0].parse().expect("a frame"), xyz));
    }
    let (mut links, mut points) = (0, 0);
    for track in by_track.values() {
        points += track.len();
        for w in track.windows(2) {
            assert_eq!(w[1].0, w[0].0 + 1, "a particle track skips a frame");
            let step = (0..3).map(|k| (w[1].1[k] - w[0].1[k]).powi(2)).sum::<f64>().sqrt();
            assert!(step <= 0.0055 + 1e-9, "a step of {step} m");
            links += 1;
        }
    }
    println!("particles: {points} points, {links} links on {} tracks", by_track.len());
    assert!(points >= 3_600 && links >= 500, "{points} points, {links} links");
    exported_as_openptv_results(&seq, &particles, &dir.join("res"), points, links);
    // Gaps bridged: a count of frames, one when none is given; a count that is no number is
    // refused by name.
    for gaps in [&["--bridge-gaps", "3"][..], &["--bridge-gaps"][..]] {
        let mut args = vec!["--particles", "--max-speed", "0.55", "--gate", "0.001"];
        args.extend(gaps);
        let text = reconstruct(&particles, &args);
        assert!(text.contains("reconstructed 4 frames"), "{gaps:?}: {text}");
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["reconstruct", rec.to_str().unwrap(), "--particles", "--max-speed", "0.55", "--gate", "0.001"])
        .args(["--bridge-gaps", "two", "--out", particles.to_str().unwrap()])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--bridge-gaps"));
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap(), "--particles"])
        .args(["--out", particles.to_str().unwrap()])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--max-speed and --gate"));
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap(), "--volume", "1,2,3"])
        .args(["--out", tracks.to_str().unwrap()])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("XMIN,YMIN,ZMIN"));
    // A band wider than the images would pair every particle image with every other.
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap()])
        .args(["--epipolar-tol", "1000000", "--out", tracks.to_str().unwrap()])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("epipolar_tol_px 1000000 px: wider than"), "{stderr}");
}

/// The same detections found through a project's `sequence.par` (its bases here the stored
/// folder's), and the stored project's own `sequence.par`, whose `img/` folder is not in the
/// data, refused naming the file it looked for.
#[test]
fn openptv_targets_import_through_sequence_par() {
    let Some(seq) = sequence() else { return };
    let dir = scratch::Scratch::new(&format!("primas-openptv-sequence-{}", std::process::id()));
    let cameras = seq.join("parameters/ptv.par");
    std::fs::create_dir_all(dir.join("parameters")).expect("parameters");
    let folder = seq.join("img_orig");
    let bases = (1..=4).map(|c| format!("{}/cam{c}.", folder.display())).collect::<Vec<_>>().join("\n");
    let par = dir.join("parameters/sequence.par");
    std::fs::write(&par, format!("{bases}\n10001\n10004\n")).expect("sequence.par");
    let info = |rec: &Path| primas(&["info", rec.to_str().unwrap(), "--json"]);
    let (by_folder, by_par) = (dir.join("folder.mcap"), dir.join("par.mcap"));
    for (input, rec) in [(seq.join("img_orig"), &by_folder), (par.clone(), &by_par), (dir.to_path_buf(), &by_par)] {
        let args = ["import-points", input.to_str().unwrap(), "--cameras", cameras.to_str().unwrap()];
        let text = primas(&[&args[..], &["--out", rec.to_str().unwrap()]].concat());
        assert!(text.contains("wrote 4 frames of 4 cameras"), "{input:?}: {text}");
    }
    let (a, b) = (info(&by_folder), info(&by_par));
    let field = |t: &str, key: &str| {
        t.split(&format!("\"{key}\":")).nth(1).map(|r| r.split([',', '}']).next().unwrap_or("").to_string())
    };
    for key in ["markers_per_frame", "packets", "frames"] {
        assert!(field(&a, key).is_some() && field(&a, key) == field(&b, key), "{key}: {a}\n{b}");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["import-points", seq.join("parameters/sequence.par").to_str().unwrap()])
        .args(["--cameras", cameras.to_str().unwrap(), "--out", dir.join("x.mcap").to_str().unwrap()])
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("img/cam1.10001_targets"), "{err}");
    // A camera's file missing for a frame: that packet stored as missing, and said.
    let gap = dir.join("gap");
    std::fs::create_dir_all(&gap).expect("gap folder");
    for c in 1..=4 {
        for f in 10001..=10004 {
            if (c, f) != (3, 10002) {
                let name = format!("cam{c}.{f}_targets");
                std::fs::copy(folder.join(&name), gap.join(&name)).expect("copy targets");
            }
        }
    }
    let rec = dir.join("gap.mcap");
    let text = primas(&[
        "import-points",
        gap.to_str().unwrap(),
        "--cameras",
        cameras.to_str().unwrap(),
        "--out",
        rec.to_str().unwrap(),
    ]);
    assert!(text.contains("1 camera packets missing") && text.contains("camera 2, frame 10002"), "{text}");
    let gap_info = info(&rec);
    assert!(field(&gap_info, "dropped_packets").as_deref() == Some("1"), "{gap_info}");
}

/// The particles exported as OpenPTV's results: every point in `rt_is` with the targets it
/// was made from (rows of the stored `_targets`), as many of OpenPTV's own stored `rt_is`
/// rows made again as the search makes, and `ptv_is`' links each other's mirror.
fn exported_as_openptv_results(seq: &Path, tracks: &Path, res: &Path, points: usize, links: usize) {
    use primas_calib::formats::openptv_points::{read_ptv_is, read_rt_is, read_targets};
    let text = primas(&["export", tracks.to_str().unwrap(), "--format", "openptv", "--out", res.to_str().unwrap()]);
    println!("{text}");
    assert!(
        text.contains(&format!("exported 4 frames ({points} points, {points} with their targets, {links} links")),
        "{text}"
    );
    let mut same_rows = Vec::new();
    for frame in 10001..=10004 {
        let ours = read_rt_is(&res.join(format!("rt_is.{frame}"))).expect("our rt_is");
        let stored = read_rt_is(&seq.join(format!("res_orig/rt_is.{frame}"))).expect("stored rt_is");
        let counts: Vec<usize> = (1..=4)
            .map(|c| read_targets(&seq.join(format!("img_orig/cam{c}.{frame}_targets"))).expect("targets").len())
            .collect();
        for p in &ours {
            assert!(p.targets.iter().filter(|t| t.is_some()).count() >= 2, "frame {frame}: {p:?}");
            assert!(p.targets.iter().zip(&counts).all(|(t, &n)| t.is_none_or(|t| t < n)), "frame {frame}: {p:?}");
        }
        let stored_rows: std::collections::HashSet<&Vec<Option<usize>>> = stored.iter().map(|p| &p.targets).collect();
        same_rows.push(ours.iter().filter(|p| stored_rows.contains(&p.targets)).count());
        // Each link to the next frame is that frame's link back.
        let (here, after) = (read_ptv_is(&res.join(format!("ptv_is.{frame}"))).expect("ptv_is"), frame + 1);
        assert_eq!(here.len(), ours.len());
        if let Ok(next) = read_ptv_is(&res.join(format!("ptv_is.{after}"))) {
            for (i, p) in here.iter().enumerate() {
                if let Some(j) = p.next {
                    assert_eq!(next[j].prev, Some(i), "frame {frame}, particle {i}");
                }
            }
        }
    }
    println!("OpenPTV's stored rt_is rows made again with the same targets: {same_rows:?}");
    assert!(same_rows.iter().all(|&n| n >= 200), "{same_rows:?}");
    // And back: imported as a track file and exported again, the same files to the byte.
    // The track file as JSON and as protobuf (the particles' targets in its packed views).
    let cameras = seq.join("parameters/ptv.par");
    for format in ["json", "protobuf"] {
        let back = res.with_file_name(format!("back-{format}.mcap"));
        let text = primas(
            &["import-tracks", res.to_str().unwrap(), "--cameras", cameras.to_str().unwrap()]
                .iter()
                .copied()
                .chain(["--log-format", format, "--out", back.to_str().unwrap()])
                .collect::<Vec<_>>(),
        );
        assert!(text.contains(&format!("imported 4 frames ({points} points on ")), "{text}");
        let again = res.with_file_name(format!("res-again-{format}"));
        primas(&["export", back.to_str().unwrap(), "--format", "openptv", "--out", again.to_str().unwrap()]);
        for frame in 10001..=10004 {
            for name in [format!("rt_is.{frame}"), format!("ptv_is.{frame}")] {
                let (a, b) =
                    (std::fs::read(res.join(&name)).expect("first"), std::fs::read(again.join(&name)).expect("again"));
                assert!(a == b, "{name} differs after the round trip through {format}");
            }
        }
    }
    // OpenPTV's own stored results (rt_is only: no tracker ran), each point a track of its own.
    let back = res.with_file_name("back.mcap");
    let stored = primas(&[
        "import-tracks",
        seq.join("res_orig").to_str().unwrap(),
        "--cameras",
        cameras.to_str().unwrap(),
        "--out",
        back.to_str().unwrap(),
    ]);
    assert!(stored.contains("imported 4 frames") && stored.contains("4 frames without ptv_is"), "{stored}");
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["import-tracks", seq.join("img_orig").to_str().unwrap(), "--cameras", cameras.to_str().unwrap()])
        .args(["--out", back.to_str().unwrap()])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("no OpenPTV results"));
}

/// The project's own settings (`criteria.par`, `track.par`) read with `--openptv-parameters`
/// make the same tracks as the same settings typed out; a folder without them is named.
#[test]
fn openptv_project_settings_drive_the_particle_search() {
    let Some(seq) = sequence() else { return };
    let dir = scratch::Scratch::new(&format!("primas-openptv-settings-{}", std::process::id()));
    let rec = dir.join("particles.mcap");
    let cameras = seq.join("parameters/ptv.par");
    import_detections(&seq, &rec);
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec!["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap()];
        args.extend(["--reprojection-tol", "12"]);
        args.extend(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        let text = primas(&args);
        let csv = out.with_extension("csv");
        primas(&["export", out.to_str().unwrap(), "--format", "csv", "--out", csv.to_str().unwrap()]);
        (text, std::fs::read_to_string(&csv).expect("csv"))
    };
    let parameters = seq.join("parameters");
    let (text, from_project) = run(&dir.join("project.mcap"), &["--openptv-parameters", parameters.to_str().unwrap()]);
    println!("{text}");
    for expected in
        ["eps0 0.2 mm = 16.67 px", "depths Z -20..20 mm", "steps up to 5.5 mm a frame", "dacc 1 mm", "dangle 110"]
    {
        assert!(text.contains(expected), "{expected:?} not in:\n{text}");
    }
    let band = format!("{:?}", 0.2_f64 / 0.012);
    let typed = [
        "--particles",
        "--epipolar-tol",
        &band,
        "--volume",
        "-inf,-inf,-0.02,inf,inf,0.02",
        "--max-speed",
        "0.55",
        "--gate",
        "0.001",
    ];
    let (_, by_hand) = run(&dir.join("typed.mcap"), &typed);
    assert!(from_project.lines().count() > 3_000, "{} rows", from_project.lines().count());
    assert_eq!(from_project, by_hand, "the project's settings and the typed ones differ");
    // A flag given overrides its part of the project's settings.
    let (text, _) =
        run(&dir.join("narrow.mcap"), &["--openptv-parameters", parameters.to_str().unwrap(), "--epipolar-tol", "4"]);
    let points = |t: &str| t.split("points (").nth(1).and_then(|r| r.split(' ').next()).map(str::to_string);
    let wide = run(&dir.join("project2.mcap"), &["--openptv-parameters", parameters.to_str().unwrap()]).0;
    assert_ne!(points(&text), points(&wide), "--epipolar-tol 4 changed nothing");
    // allCam_flag 1 in ptv.par: every camera sees each particle, as `--min-views 4` asks.
    let allcam = dir.join("allcam");
    std::fs::create_dir_all(&allcam).expect("dir");
    for entry in std::fs::read_dir(&parameters).expect("parameters") {
        let path = entry.expect("entry").path();
        std::fs::copy(&path, allcam.join(path.file_name().expect("name"))).expect("copy");
    }
    let par = std::fs::read_to_string(allcam.join("ptv.par")).expect("ptv.par");
    let mut lines: Vec<&str> = par.lines().collect();
    let flag = 1 + 2 * lines[0].trim().parse::<usize>().expect("cameras") + 1;
    lines[flag] = "1";
    std::fs::write(allcam.join("ptv.par"), lines.join("\n") + "\n").expect("write");
    let (text, all_four) = run(&dir.join("allcam.mcap"), &["--openptv-parameters", allcam.to_str().unwrap()]);
    assert!(text.contains("allCam_flag 1 in ptv.par: a particle is seen by all 4 cameras"), "{text}");
    let (fewest, typed_four) =
        run(&dir.join("four.mcap"), &["--openptv-parameters", parameters.to_str().unwrap(), "--min-views", "4"]);
    assert_eq!(all_four, typed_four, "allCam_flag and --min-views 4 differ");
    let count = |t: &str| points(t).and_then(|p| p.parse::<f64>().ok()).expect("points per frame");
    assert!(count(&fewest) < 0.6 * count(&wide), "{} against {} points a frame", count(&fewest), count(&wide));
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).expect("dir");
    let bad = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["reconstruct", rec.to_str().unwrap(), "--cameras", cameras.to_str().unwrap()])
        .args(["--openptv-parameters", empty.to_str().unwrap(), "--out", dir.join("x.mcap").to_str().unwrap()])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("criteria.par"));
}

/// `calibrate --method body` on test_cavity's calibration project: each camera from its four
/// clicked points (the `.ori`'s interior and the window, not its exterior), the body's points
/// found among OpenPTV's detections of the calibration images; refining what `orient.par`
/// frees (the exteriors alone) lands within millimetres of the shipped `.ori` and fits the
/// detections better than it (OpenPTV's own residuals on them: 1.22 / 3.11 / 1.63 / 1.23 px).
/// `--refine` frees interior parameters. Without OpenPTV's detections the calibration images
/// are detected as OpenPTV detects them (`targ_rec.par`); without either, both are named.
#[test]
fn an_openptv_calibration_project_calibrates_from_its_clicked_points() {
    let Some(seq) = sequence() else { return };
    let project = seq.join("../calibration");
    let dir = scratch::Scratch::new(&format!("primas-openptv-body-{}", std::process::id()));
    let shipped =
        primas_calib::formats::read_cameras(&project.join("parameters/ptv.par"), None).expect("ptv.par").cameras;
    let calibrate = |out: &Path, extra: &[&str]| {
        let mut args = vec!["calibrate", project.to_str().unwrap(), "--method", "body", "--out", out.to_str().unwrap()];
        args.extend(extra);
        let text = primas(&args);
        println!("{text}");
        (text, primas_calib::load_cameras(out).expect("written cameras"))
    };
    let (text, cameras) = calibrate(&dir.join("body.json"), &[]);
    assert!(text.contains("refined: the exteriors\n"), "{text}");
    for (c, (ours, theirs)) in cameras.iter().zip(&shipped).enumerate() {
        let apart = (ours.exterior.centre() - theirs.exterior.centre()).norm();
        let rms = ours.residual_rms_px.expect("rms");
        assert!(apart < 0.01 && rms < [1.22, 3.11, 1.63, 1.23][c], "cam{}: {apart} m, {rms} px", c + 1);
        assert_eq!(ours.interior.fx, theirs.interior.fx, "orient.par holds cc");
        assert_eq!(ours.window, theirs.window);
    }
    let (text, freed) = calibrate(&dir.join("freed.json"), &["--refine", "k1,k2,p1,p2"]);
    assert!(text.contains("refined: the exteriors, k1 k2 p1 p2"), "{text}");
    for (c, (free, held)) in freed.iter().zip(&cameras).enumerate() {
        assert!(free.residual_rms_px <= held.residual_rms_px, "cam{}", c + 1);
        assert_ne!(free.interior.distortion.k1, 0.0);
    }
    // Without the calibration images' detections.
    let bare = dir.join("bare");
    for sub in ["parameters", "cal"] {
        std::fs::create_dir_all(bare.join(sub)).expect("dir");
        for entry in std::fs::read_dir(project.join(sub)).expect("folder") {
            let path = entry.expect("entry").path();
            let name = path.file_name().expect("name").to_string_lossy().to_string();
            let image = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("tif"));
            if !name.ends_with("_targets") && !image {
                std::fs::copy(&path, bare.join(sub).join(&name)).expect("copy");
            }
        }
    }
    std::fs::copy(project.join("man_ori.dat"), bare.join("man_ori.dat")).expect("copy");
    let out = Command::new(env!("CARGO_BIN_EXE_primas"))
        .args(["calibrate", bare.to_str().unwrap(), "--method", "body", "--out", dir.join("x.json").to_str().unwrap()])
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("cam1.tif_targets") && err.contains("nor the image"), "{err}");
    // With the calibration images but not their detections: detected as OpenPTV detects them.
    for c in 1..=4 {
        let image = format!("cal/cam{c}.tif");
        std::fs::copy(project.join(&image), bare.join(&image)).expect("copy");
    }
    let written = dir.join("detected.json");
    let text = primas(&["calibrate", bare.to_str().unwrap(), "--method", "body", "--out", written.to_str().unwrap()]);
    let detected = primas_calib::load_cameras(&written).expect("written cameras");
    println!("{text}");
    assert_eq!(text.matches("targets detected in").count(), 4, "{text}");
    for (c, (ours, theirs)) in detected.iter().zip(&shipped).enumerate() {
        let rms = ours.residual_rms_px.expect("rms");
        let apart = (ours.exterior.centre() - theirs.exterior.centre()).norm();
        assert!(apart < 0.01 && rms < [1.22, 3.11, 1.63, 1.23][c], "cam{}: {apart} m, {rms} px", c + 1);
    }
}
