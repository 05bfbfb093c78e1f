use std::path::{Path, PathBuf};

use super::*;
use crate::camera::{Distortion, DistortionModel, Exterior, Interior, Vec3};

fn rig() -> Vec<Camera> {
    (0..3)
        .map(|i| {
            let f = i as f64;
            let interior = Interior {
                fx: 1400.0 + 13.7 * f,
                fy: 1398.25 - 3.1 * f,
                cx: 640.3 + f,
                cy: 511.9 - 2.0 * f,
                skew: 0.0,
                distortion_centre: nalgebra::Vector2::zeros(),
                distortion: Distortion {
                    k1: -0.21 + 0.01 * f,
                    k2: 0.093,
                    p1: 1.3e-4,
                    p2: -2.7e-4,
                    k3: -0.011,
                    ..Distortion::default()
                },
                model: DistortionModel::BrownConrady,
            };
            let centre = Vec3::new(3.0 * (f + 0.3).cos(), 3.0 * (f + 0.3).sin(), 1.2 + 0.1 * f);
            let exterior = Exterior::look_at(centre, Vec3::new(0.1, -0.2, 0.8), Vec3::z()).expect("valid");
            Camera::new(format!("cam{i}"), 1280, 1024, interior, exterior)
        })
        .collect()
}

fn points() -> Vec<Vec3> {
    (0..50)
        .map(|k| Vec3::new(0.7 * (k as f64 * 0.37).sin(), 0.6 * (k as f64 * 0.91).cos(), 0.2 + 0.03 * k as f64))
        .collect()
}

fn largest_disagreement_px(a: &[Camera], b: &[Camera]) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut worst = 0.0f64;
    for (ca, cb) in a.iter().zip(b) {
        assert_eq!((ca.width, ca.height), (cb.width, cb.height));
        for p in points() {
            worst = worst.max((ca.project(&p).expect("in front") - cb.project(&p).expect("in front")).norm());
        }
    }
    worst
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("primas-formats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

/// What primas writes it reads back, in every writable format, to well under 1e-9 px; one
/// camera and a rig, guessed from the name.
#[test]
fn round_trips_of_every_writable_format() {
    let cameras = rig();
    let full = [
        CameraFormat::Primas,
        CameraFormat::OpencvYaml,
        CameraFormat::OpencvXml,
        CameraFormat::Anipose,
        CameraFormat::Qualisys,
    ];
    for format in full {
        let ext = match format {
            CameraFormat::Primas => "json",
            CameraFormat::OpencvYaml => "yml",
            CameraFormat::OpencvXml => "xml",
            CameraFormat::Anipose => "toml",
            CameraFormat::Qualisys => "qca",
            _ => unreachable!(),
        };
        for n in [1, 3] {
            let path = scratch(&format!("rig{n}.{ext}"));
            write_cameras(&path, &cameras[..n], format).expect("written");
            let back = read_cameras(&path, None).expect("read back");
            assert_eq!(back.format, format);
            let d = largest_disagreement_px(&cameras[..n], &back.cameras);
            assert!(d < 1e-9, "{format}, {n} cameras: {d:e} px");
            assert_eq!(back.cameras[n - 1].name, cameras[n - 1].name, "{format}");
        }
    }
}

/// Skewed cameras (a DLT's, OpenPTV's shear, MATLAB's) go through every format that holds a
/// skew to well under 1e-9 px; the formats that do not, or whose tools ignore it, say so.
#[test]
fn skewed_cameras_keep_their_skew_where_the_format_holds_one() {
    let mut cameras = rig();
    for (c, skew) in cameras.iter_mut().zip([0.8, -2.5, 3.1]) {
        c.interior.skew = skew;
    }
    for (format, ext, ignored) in [
        (CameraFormat::Primas, "json", false),
        (CameraFormat::OpencvYaml, "yml", true),
        (CameraFormat::OpencvXml, "xml", true),
        (CameraFormat::Anipose, "toml", true),
    ] {
        let path = scratch(&format!("skewed.{ext}"));
        let notes = write_cameras(&path, &cameras, format).expect("written");
        assert_eq!(notes.iter().any(|n| n.contains("projectPoints")), ignored, "{format}: {notes:?}");
        let back = read_cameras(&path, None).expect("read back");
        let d = largest_disagreement_px(&cameras, &back.cameras);
        assert!(d < 1e-9, "{format}: {d:e} px");
        assert_eq!(back.cameras[1].interior.skew, -2.5, "{format}");
        assert_eq!(back.notes.iter().any(|n| n.contains("K[0][1]")), ignored, "{format}: {:?}", back.notes);
    }
    // The formats that cannot hold it say so.
    for (format, name) in
        [(CameraFormat::Qualisys, "skewed.qca"), (CameraFormat::EasywandProfile, "skewed_profile.txt")]
    {
        let notes = write_cameras(&scratch(name), &cameras, format).expect("written");
        assert!(notes.iter().any(|n| n.contains("skew")), "{format}: {notes:?}");
    }
    // DLT holds K whole: without distortion the skewed rig comes back exactly.
    for c in &mut cameras {
        c.interior.distortion = Distortion::default();
        c.interior.model = DistortionModel::Radial2;
    }
    let path = scratch("skewed_dltCoefs.csv");
    write_cameras(&path, &cameras, CameraFormat::Dlt).expect("written");
    let back = read_cameras_with(&path, None, &ImportOptions { image_sizes: vec![(1280, 1024)] }).expect("read");
    let d = largest_disagreement_px(&cameras, &back.cameras);
    assert!(d < 1e-9, "DLT: {d:e} px");
    assert!((back.cameras[2].interior.skew - 3.1).abs() < 1e-9, "{}", back.cameras[2].interior.skew);
    // OpenPTV's shear: one pixel aspect (ptv.par has one pitch), principal points at the
    // sensor centre (OpenPTV distorts about it; pixel centres at whole numbers, so the
    // centre of 1280 × 1024 is 639.5, 511.5).
    let mut cameras = rig();
    for (c, skew) in cameras.iter_mut().zip([0.8, -2.5, 3.1]) {
        c.interior.skew = skew;
        c.interior.fy = 0.999 * c.interior.fx * (1.0 - (skew / c.interior.fx).powi(2)).sqrt();
        (c.interior.cx, c.interior.cy) = (639.5, 511.5);
    }
    let path = scratch("openptv-skewed/parameters/ptv.par");
    write_cameras(&path, &cameras, CameraFormat::OpenPtv).expect("written");
    let addpar = std::fs::read_to_string(path.parent().unwrap().join("../cal/cam2.tif.addpar")).expect("addpar");
    let she: f64 = addpar.split_whitespace().nth(6).expect("she").parse().expect("a number");
    assert!((she - (-2.5 / cameras[1].interior.fx).asin()).abs() < 1e-15, "she {she}");
    let back = read_cameras(&path, None).expect("read back");
    let d = largest_disagreement_px(&cameras, &back.cameras);
    assert!(d < 1e-9, "OpenPTV: {d:e} px");
    let mut folded = cameras.clone();
    folded[0].interior.skew = 1.5 * folded[0].interior.fx;
    let e = write_cameras(&path, &folded, CameraFormat::OpenPtv).expect_err("no shear gives it");
    assert!(e.to_string().contains("skew"), "{e}");
}

/// OpenCV's rational model (k4, k5, k6: wide-angle lenses) goes through every format that
/// holds eight coefficients; the others say they drop it.
#[test]
fn rational_distortion_kept_where_the_format_holds_it() {
    let mut cameras = rig();
    for c in &mut cameras {
        c.interior.distortion = Distortion { k4: 0.21, k5: -0.013, k6: 0.004, ..c.interior.distortion };
        c.interior.model = DistortionModel::Rational;
    }
    for (format, ext) in [
        (CameraFormat::Primas, "json"),
        (CameraFormat::OpencvYaml, "yml"),
        (CameraFormat::OpencvXml, "xml"),
        (CameraFormat::Anipose, "toml"),
    ] {
        let path = scratch(&format!("rational.{ext}"));
        let notes = write_cameras(&path, &cameras, format).expect("written");
        assert!(!notes.iter().any(|n| n.contains("rational")), "{format}: {notes:?}");
        let back = read_cameras(&path, None).expect("read back").cameras;
        assert!(largest_disagreement_px(&cameras, &back) < 1e-9, "{format}");
        assert_eq!(back[2].interior.model, DistortionModel::Rational, "{format}");
        assert_eq!(back[2].interior.distortion, cameras[2].interior.distortion, "{format}");
    }
    for (format, name) in
        [(CameraFormat::Qualisys, "rational.qca"), (CameraFormat::EasywandProfile, "rational_profile.txt")]
    {
        let notes = write_cameras(&scratch(name), &cameras, format).expect("written");
        assert!(notes.iter().any(|n| n.contains("rational distortion")), "{format}: {notes:?}");
    }
    // A camera file says which model its coefficients belong to.
    let path = scratch("rational.json");
    write_cameras(&path, &cameras, CameraFormat::Primas).expect("written");
    let text = std::fs::read_to_string(&path).expect("text").replace("\"rational\"", "\"brown-conrady\"");
    std::fs::write(&path, text).expect("edited");
    let e = read_cameras(&path, None).expect_err("rational terms under brown-conrady");
    assert!(e.to_string().contains("use \"rational\""), "{e}");
}

/// OpenCV's fisheye model goes through the camera file and anipose; every other format
/// refuses it by name rather than write a lens it would misread.
#[test]
fn fisheye_cameras_kept_by_primas_and_anipose_refused_elsewhere() {
    let mut cameras = rig();
    for (c, k1) in cameras.iter_mut().zip([-0.02, 0.013, 0.0]) {
        c.interior.distortion = Distortion::fisheye(&[k1, 0.004, -0.001, 0.0002]);
        c.interior.model = DistortionModel::Fisheye;
    }
    for (format, ext) in [(CameraFormat::Primas, "json"), (CameraFormat::Anipose, "toml")] {
        let path = scratch(&format!("fisheye.{ext}"));
        write_cameras(&path, &cameras, format).expect("written");
        let back = read_cameras(&path, None).expect("read back").cameras;
        assert!(largest_disagreement_px(&cameras, &back) < 1e-9, "{format}");
        assert_eq!(back[1].interior.distortion, cameras[1].interior.distortion, "{format}");
        assert_eq!(back[1].interior.model, DistortionModel::Fisheye, "{format}");
    }
    for format in [CameraFormat::OpencvYaml, CameraFormat::OpencvXml, CameraFormat::Qualisys, CameraFormat::Dlt] {
        let e = write_cameras(&scratch("fisheye.out"), &cameras, format).expect_err("refused");
        assert!(e.to_string().contains("cam0 uses OpenCV's fisheye model"), "{format}: {e}");
    }
}

/// A distortion centred off the principal point (OpenPTV's sensor centre) is kept by the
/// camera file; formats that centre it on the principal point say how far points move.
#[test]
fn distortion_off_centre_is_kept_or_noted() {
    let mut cameras = rig();
    cameras[1].interior.distortion_centre = nalgebra::Vector2::new(0.004, -0.003);
    let path = scratch("off-centre.json");
    assert!(write_cameras(&path, &cameras, CameraFormat::Primas).expect("written").is_empty());
    let back = read_cameras(&path, None).expect("read back").cameras;
    assert_eq!(back[1].interior, cameras[1].interior);
    assert!(largest_disagreement_px(&cameras, &back) < 1e-9);
    let text = std::fs::read_to_string(&path).expect("text");
    assert_eq!(text.matches("distortion_centre").count(), 1, "only where it is not zero");
    for format in [CameraFormat::OpencvYaml, CameraFormat::Anipose, CameraFormat::Qualisys] {
        let notes = write_cameras(&scratch("off-centre.out"), &cameras, format).expect("written");
        let note = notes.iter().find(|n| n.contains("centred off the principal point")).expect("a note");
        assert!(note.starts_with("cam1:"), "{format}: {note}");
    }
}

/// An OpenPTV project written and read back: the same projections to 1e-9 px, straight rays
/// and through test_cavity's tank; what ptv.par cannot hold is refused.
#[test]
fn openptv_projects_round_trip() {
    let path = scratch("openptv-straight/parameters/ptv.par");
    let e = write_cameras(&path, &rig(), CameraFormat::OpenPtv).expect_err("aspects differ");
    assert!(e.to_string().contains("pixel aspect"), "{e}");
    // One pixel aspect for all cameras, as ptv.par has one pixel size.
    let mut cameras = rig();
    for c in &mut cameras {
        c.interior.fy = 0.999 * c.interior.fx;
    }
    // OpenPTV distorts about the sensor's centre: these cameras, distorted about their
    // principal points off it, are written with a note of how far they move...
    let notes = write_cameras(&path, &cameras, CameraFormat::OpenPtv).expect("written");
    assert!(notes.iter().any(|n| n.contains("about the sensor centre")), "{notes:?}");
    let moved = read_cameras(&path, None).expect("read back").cameras;
    let d = largest_disagreement_px(&cameras, &moved);
    assert!(d > 0.01, "the distortion's centre moved nothing: {d:e} px");
    // ... and OpenPTV's cameras, read with their distortion about the sensor's centre, are
    // written back exactly, as are cameras whose principal points are there.
    assert!(moved.iter().all(|c| c.interior.distortion_centre != nalgebra::Vector2::zeros()));
    let path = scratch("openptv-again/parameters/ptv.par");
    let notes = write_cameras(&path, &moved, CameraFormat::OpenPtv).expect("written");
    assert!(!notes.iter().any(|n| n.contains("about the sensor centre")), "{notes:?}");
    let again = read_cameras(&path, None).expect("read back").cameras;
    assert!(largest_disagreement_px(&moved, &again) < 1e-9);
    let path = scratch("openptv-straight/parameters/ptv.par");
    for c in &mut cameras {
        (c.interior.cx, c.interior.cy) = (639.5, 511.5);
    }
    let notes = write_cameras(&path, &cameras, CameraFormat::OpenPtv).expect("written");
    assert!(notes.iter().any(|n| n.contains("pixel pitch")), "{notes:?}");
    assert!(!notes.iter().any(|n| n.contains("about the sensor centre")), "{notes:?}");
    let back = read_cameras(&path, None).expect("read back");
    assert_eq!(back.format, CameraFormat::OpenPtv);
    assert!(back.cameras.iter().all(|c| c.window.is_none()));
    let d = largest_disagreement_px(&cameras, &back.cameras);
    assert!(d < 1e-9, "straight: {d:e} px");
    let one = read_cameras(&path.parent().unwrap().join("../cal/cam2.tif.ori"), None).expect("one camera");
    assert!(largest_disagreement_px(&cameras[1..2], &one.cameras) < 1e-9);

    // A hand-edited start: the angles changed, the matrix left as it was. liboptv's
    // read_calibration makes the matrix from the angles, and so does primas, with a note.
    let ori = path.parent().unwrap().join("../cal/cam2.tif.ori");
    let text = std::fs::read_to_string(&ori).expect("ori");
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let angles: Vec<f64> = lines[1].split_whitespace().map(|v| v.parse().expect("an angle")).collect();
    lines[1] = format!("{} {} {}", angles[0] + 0.01, angles[1], angles[2]);
    std::fs::write(&ori, lines.join("\n") + "\n").expect("edited");
    let edited = read_cameras(&ori, None).expect("read with the angles");
    assert!(
        edited.notes.iter().any(|n| n.contains("rotation matrix differs") && n.contains("angles are used")),
        "{:?}",
        edited.notes
    );
    let turned = (edited.cameras[0].exterior.rotation.matrix() * cameras[1].exterior.rotation.matrix().transpose())
        .trace()
        .mul_add(0.5, -0.5)
        .clamp(-1.0, 1.0)
        .acos();
    assert!((turned - 0.01).abs() < 1e-9, "turned by {turned} rad, not the edited 0.01");
    std::fs::write(&ori, text).expect("restored");
    // A camera without its .addpar takes the project's addpar.raw, as OpenPTV does.
    let addpar = ori.with_extension("addpar");
    let own = std::fs::read_to_string(&addpar).expect("addpar");
    std::fs::remove_file(&addpar).expect("removed");
    let raw = path.parent().unwrap().join("../addpar.raw");
    std::fs::write(&raw, "1e-4 0 0 0 0 1 0\n").expect("addpar.raw");
    let fallback = read_cameras(&path, None).expect("read with addpar.raw");
    assert!(fallback.notes.iter().any(|n| n.contains("addpar.raw used")), "{:?}", fallback.notes);
    let k1 = fallback.cameras[1].interior.distortion.k1;
    assert!(k1 > 0.0 && fallback.cameras[0].interior.distortion == back.cameras[0].interior.distortion, "k1 {k1}");
    std::fs::remove_file(&raw).expect("removed");
    std::fs::write(&addpar, own).expect("restored");

    let e = write_cameras(&scratch("x.ori"), &cameras, CameraFormat::OpenPtv).expect_err("not ptv.par");
    assert!(e.to_string().contains("parameters/ptv.par"), "{e}");
    let mut mixed = cameras.clone();
    mixed[1].width += 2;
    let e = write_cameras(&path, &mixed, CameraFormat::OpenPtv).expect_err("sizes");
    assert!(e.to_string().contains("one image size"), "{e}");

    let Some(tank) = shared("openptv-test-cavity/calibration/parameters/ptv.par") else { return };
    let cavity = read_cameras(&tank, None).expect("read").cameras;
    let path = scratch("openptv-tank/parameters/ptv.par");
    write_cameras(&path, &cavity, CameraFormat::OpenPtv).expect("written");
    let back = read_cameras(&path, None).expect("read back").cameras;
    let body: Vec<Vec3> =
        (0..50).map(|k| Vec3::new(-0.04 + 0.0016 * f64::from(k), 0.02 - 0.0008 * f64::from(k), 0.004)).collect();
    for (a, b) in cavity.iter().zip(&back) {
        let (wa, wb) = (a.window.expect("window"), b.window.expect("window"));
        assert!((wa.normal() - wb.normal()).norm() < 1e-12 && (wa.distance - wb.distance).abs() < 1e-12);
        for x in &body {
            let d = (a.project(x).expect("a") - b.project(x).expect("b")).amax();
            assert!(d < 1e-9, "{}: {d:e} px", a.name);
        }
    }
    let mut mixed = cavity.clone();
    mixed[2].window = None;
    let e = write_cameras(&path, &mixed, CameraFormat::OpenPtv).expect_err("media");
    assert!(e.to_string().contains("different media"), "{e}");
    // Another format cannot hold the window, and says so.
    let notes = write_cameras(&scratch("tank.yml"), &cavity, CameraFormat::OpencvYaml).expect("written");
    assert!(notes.iter().any(|n| n.contains("refractive window")), "{notes:?}");
}

/// OpenCV's own layouts: the calibration sample's single camera (no exterior, `0.` numbers,
/// data over several lines) and stereo_calib's pair.
#[test]
fn opencv_layouts_as_opencv_writes_them() {
    let yaml = "%YAML:1.0\n---\ncalibration_time: \"Thu 17 Dec\"\nimage_width: 640\nimage_height: 480\n\
        flags: 0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 6.5746697810243404e+02, 0., 3.1950000000000000e+02, 0.,\n       6.5746697810243404e+02, 2.3950000000000000e+02, 0., 0., 1. ]\n\
        distortion_coefficients: !!opencv-matrix\n   rows: 5\n   cols: 1\n   dt: d\n   data: [ -4.1802327018241026e-01,\n       5.0715243805833121e-01, 0., 0., -5.7843596847939704e-01 ]\n\
        avg_reprojection_error: 3.9e-01\n";
    let path = scratch("sample.yml");
    std::fs::write(&path, yaml).expect("written");
    let imported = read_cameras(&path, None).expect("read");
    let c = &imported.cameras[0];
    assert_eq!((c.width, c.height), (640, 480));
    assert!((c.interior.fx - 657.466_978_102_434).abs() < 1e-9 && (c.interior.cy - 239.5).abs() < 1e-12);
    assert!((c.interior.distortion.k3 + 0.578_435_968_479_397).abs() < 1e-15);
    assert!(imported.notes.iter().any(|n| n.contains("no exterior")), "{:?}", imported.notes);
    let xml = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<M1 type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>d</dt>\
        <data>500. 0. 320. 0. 500. 240. 0. 0. 1.</data></M1>\n<D1 type_id=\"opencv-matrix\"><rows>1</rows><cols>5</cols><dt>d</dt><data>0.1 0 0 0 0</data></D1>\n\
        <M2 type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>d</dt><data>510. 0. 322. 0. 510. 241. 0. 0. 1.</data></M2>\n\
        <D2 type_id=\"opencv-matrix\"><rows>1</rows><cols>5</cols><dt>d</dt><data>0 0 0 0 0</data></D2>\n\
        <R type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>d</dt><data>1 0 0 0 1 0 0 0 1</data></R>\n\
        <T type_id=\"opencv-matrix\"><rows>3</rows><cols>1</cols><dt>d</dt><data>-0.12 0 0</data></T>\n</opencv_storage>\n";
    let path = scratch("stereo.xml");
    std::fs::write(&path, xml).expect("written");
    let imported = read_cameras(&path, None).expect("read");
    assert_eq!(imported.cameras.len(), 2);
    assert!((imported.cameras[1].exterior.centre() - Vec3::new(0.12, 0.0, 0.0)).norm() < 1e-15);
    assert!(imported.notes.iter().any(|n| n.contains("no image size")), "{:?}", imported.notes);
}

/// Bad files name the file, the field and the problem.
#[test]
fn bad_files_say_where() {
    let cases: [(&str, &str, &str); 5] = [
        (
            "a.yml",
            "%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1, 0, 2, 0, 1 ]\n",
            "camera_matrix.data",
        ),
        (
            "b.toml",
            "[cam_0]\nname = \"A\"\nsize = [ 640, 480 ]\nmatrix = [ [ 500.0, 0.0, 320.0 ], [ 0.0, 500.0, 240.0 ], [ 0.0, 0.0, 1.0 ] ]\ndistortions = [ 0.0, 0.0 ]\nrotation = [ 0.0, 0.0, 0.0 ]\ntranslation = [ 0.0, 0.0, 0.0 ]\n",
            "cam_0.distortions",
        ),
        (
            "c.toml",
            "[cam_0]\nsize = [ 640, -1 ]\nmatrix = [ [ 500.0, 0.0, 320.0 ], [ 0.0, 500.0, 240.0 ], [ 0.0, 0.0, 1.0 ] ]\ndistortions = [ 0.0, 0.0, 0.0, 0.0 ]\nrotation = [ 0.0, 0.0, 0.0 ]\ntranslation = [ 0.0, 0.0, 0.0 ]\n",
            "cam_0.size",
        ),
        (
            "d.xml",
            "<opencv_storage><camera_matrix type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>d</dt><data>500 0 320 0 500 nan 0 0 1</data></camera_matrix></opencv_storage>",
            "camera_matrix.data[5]",
        ),
        (
            "e.qca",
            "<?xml version='1.0'?><calibration><cameras><camera serial=\"x\"><fov_marker left=\"0\" top=\"0\" right=\"9\" bottom=\"9\"/></camera></cameras></calibration>",
            "cameras.camera[0].transform",
        ),
    ];
    for (name, text, field) in cases {
        let path = scratch(name);
        std::fs::write(&path, text).expect("written");
        let e = read_cameras(&path, None).expect_err(name);
        assert_eq!(e.path, path);
        assert_eq!(e.field.as_deref(), Some(field), "{name}: {e}");
    }
}

fn shared(relative: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data").join(relative);
    if p.exists() {
        Some(p)
    } else {
        println!("skipped: {} is not on this machine", p.display());
        None
    }
}

/// The Qualisys export shared by Pose2Sim: 4 cameras of 1088 × 1920, positions and
/// interiors as the file gives them, each camera looking at the volume near the origin.
#[test]
fn qualisys_sample_imports_with_its_numbers() {
    let Some(path) = shared("pose2sim-qualisys-qca/Calib.qca.txt") else { return };
    let imported = read_cameras(&path, None).expect("read");
    assert_eq!(imported.format, CameraFormat::Qualisys);
    let c = &imported.cameras;
    assert_eq!(c.len(), 4);
    assert_eq!(c[0].name, "cam01");
    assert_eq!((c[0].width, c[0].height), (1088, 1920));
    assert!((c[0].interior.fx - 107_599.671_875 / 64.0).abs() < 1e-9);
    assert!((c[0].interior.cx - 34_110.316_406 / 64.0).abs() < 1e-9);
    assert!(
        (c[0].exterior.centre()
            - Vec3::new(1.460_232_370_921_208_7, -1.909_159_048_245_460_8, 1.896_505_852_409_206_2))
        .norm()
            < 1e-12
    );
    for cam in c {
        // The world origin (the volume's centre on the floor) is in front and in the image.
        let p = cam.project(&Vec3::new(0.0, 0.0, 0.9)).expect("in front");
        assert!(
            p.x > 0.0 && p.x < f64::from(cam.width) && p.y > 0.0 && p.y < f64::from(cam.height),
            "{}: {p:?}",
            cam.name
        );
    }
    assert!(imported.notes.iter().any(|n| n.contains("average residuals")));
    // Written back and read again: the same numbers, in the layout QTM and Pose2Sim read.
    let copy = scratch("copy.qca");
    write_cameras(&copy, c, CameraFormat::Qualisys).expect("written");
    let text = std::fs::read_to_string(&copy).expect("text");
    assert!(text.contains("<fov_video left=\"0\" top=\"0\" right=\"1087\" bottom=\"1919\"/>"), "{text}");
    let back = read_cameras(&copy, None).expect("read back").cameras;
    for (a, b) in c.iter().zip(&back) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.interior, b.interior, "{}", a.name);
        assert!((a.exterior.centre() - b.exterior.centre()).norm() < 1e-12, "{}", a.name);
        assert!((a.exterior.rotation.matrix() - b.exterior.rotation.matrix()).amax() < 1e-15, "{}", a.name);
    }
}

/// OpenPTV's test_cavity: the project's four cameras from `ptv.par`, with X0, cc and the
/// pixel pitch as the files give them, and the window of the tank.
#[test]
fn openptv_test_cavity_imports_with_its_numbers() {
    let Some(path) = shared("openptv-test-cavity/calibration/parameters/ptv.par") else { return };
    let imported = read_cameras(&path, None).expect("read");
    let c = &imported.cameras;
    assert_eq!(c.len(), 4);
    assert_eq!((c[0].width, c[0].height), (1280, 1024));
    // xh = 0: the principal point at the sensor's centre, 639.5 px from the first pixel's centre.
    assert!((c[0].interior.fx - 70.0 / 0.012).abs() < 1e-9 && (c[0].interior.cx - 639.5).abs() < 1e-12);
    assert!((c[0].exterior.centre() - Vec3::new(0.078_115_400_17, 0.015_923_517_39, -0.570_789_915_01)).norm() < 1e-14);
    assert!(imported.notes.iter().any(|n| n.contains("multimedia model is on")), "{:?}", imported.notes);
    let w = c[0].window.expect("a window");
    assert!((w.distance - 0.125).abs() < 1e-15 && (w.thickness - 0.006).abs() < 1e-15);
    assert_eq!((w.n_camera, w.n_window, w.n_object), (1.0, 1.33, 1.46));
    // The cavity's centre is in front of every camera, near the middle of its image.
    for cam in c {
        let p = cam.project(&Vec3::zeros()).expect("in front");
        assert!((p - nalgebra::Vector2::new(640.0, 512.0)).norm() < 400.0, "{}: {p:?}", cam.name);
    }
    let ori = path.parent().and_then(Path::parent).expect("project").join("cal/cam2.tif.ori");
    let one = read_cameras(&ori, None).expect("one camera");
    assert!(largest_disagreement_px(&one.cameras, &c[1..2]) == 0.0);
}

/// The calibration body of test_cavity projected through the imported cameras, window and
/// water included, lands where optv 0.3.2 projects it (`derived/`, 6 decimals), up to optv's
/// stopping rule: liboptv iterates the refraction until its radial step is below 0.001 mm
/// (~7e-4 px here; `tests/python/test_camera_formats.py` shows the same iteration run to
/// convergence equals this exact ray tracing to 1e-9 px).
#[test]
fn openptv_projection_through_the_tank_equals_optv() {
    let Some(path) = shared("openptv-test-cavity/calibration/parameters/ptv.par") else { return };
    let Some(reference) = shared("openptv-test-cavity/derived/optv_projection_of_calibration_points.csv") else {
        return;
    };
    let cameras = read_cameras(&path, None).expect("read").cameras;
    let text = std::fs::read_to_string(reference).expect("csv");
    let mut worst: f64 = 0.0;
    let mut rows = 0;
    for line in text.lines().filter(|l| !l.starts_with('#') && !l.starts_with("cam,")) {
        let v: Vec<&str> = line.split(',').collect();
        let number = |k: usize| v[k].parse::<f64>().expect("number");
        let camera = &cameras[v[0].parse::<usize>().expect("camera") - 1];
        let point = Vec3::new(number(2), number(3), number(4)) / 1000.0;
        // optv's pixels count from the first pixel's corner.
        let ours = camera.project(&point).expect("visible").add_scalar(super::openptv_points::OPENPTV_PIXEL_OFFSET);
        worst = worst.max((ours.x - number(5)).abs().max((ours.y - number(6)).abs()));
        rows += 1;
    }
    assert_eq!(rows, 4 * 73);
    println!("test_cavity body through the tank: largest difference from optv {worst:.2e} px over {rows} projections");
    assert!(worst < 1e-3, "{worst} px");
}

/// DLT-11 both ways: a distortion-free rig through `*_dltCoefs.csv` (DLTdv's 1-based, y-up
/// pixels) comes back to 1e-9 px; distortion is named as dropped; the profile keeps interiors.
#[test]
fn dlt_and_profile_round_trips() {
    let mut cameras = rig();
    for c in &mut cameras {
        c.interior.distortion = Distortion::default();
        c.interior.model = DistortionModel::Radial2;
    }
    let path = scratch("wand_dltCoefs.csv");
    let notes = write_cameras(&path, &cameras, CameraFormat::Dlt).expect("written");
    assert!(notes.is_empty(), "{notes:?}");
    let e = read_cameras(&path, None).expect_err("no image size");
    assert!(e.to_string().contains("image size"), "{e}");
    let options = ImportOptions { image_sizes: vec![(1280, 1024)] };
    let back = read_cameras_with(&path, None, &options).expect("read");
    assert_eq!(back.format, CameraFormat::Dlt);
    let d = largest_disagreement_px(&cameras, &back.cameras);
    assert!(d < 1e-9, "{d:e} px");
    // One DLTdv pixel: the image's top-left pixel centre is (1, H) there.
    let text = std::fs::read_to_string(&path).expect("read");
    let l: Vec<f64> = text.lines().map(|r| r.split(',').next().unwrap().parse().unwrap()).collect();
    let p = cameras[0].project(&Vec3::new(0.1, 0.2, 0.3)).unwrap();
    let (x, y, z) = (0.1, 0.2, 0.3);
    let den = l[8] * x + l[9] * y + l[10] * z + 1.0;
    let (u, v) = ((l[0] * x + l[1] * y + l[2] * z + l[3]) / den, (l[4] * x + l[5] * y + l[6] * z + l[7]) / den);
    assert!((u - (p.x + 1.0)).abs() < 1e-9 && (v - (1024.0 - p.y)).abs() < 1e-9, "{u} {v} vs {p:?}");
    let notes = write_cameras(&path, &rig(), CameraFormat::Dlt).expect("written");
    assert_eq!(notes.iter().filter(|n| n.contains("distortion is dropped")).count(), 3);

    let path = scratch("profile.txt");
    write_cameras(&path, &rig(), CameraFormat::EasywandProfile).expect("written");
    let back = read_cameras(&path, None).expect("read");
    assert_eq!(back.format, CameraFormat::EasywandProfile);
    for (a, b) in rig().iter().zip(&back.cameras) {
        assert_eq!(a.interior.to_vector(), b.interior.to_vector());
        assert_eq!((a.width, a.height), (b.width, b.height));
    }
}

/// Damaged files of every format (cut short, bytes changed) give errors or cameras, never a
/// panic: a quick deterministic mutation run (coverage-guided fuzzing belongs to #21).
/// `good` truncated (every third round) or with a few bytes replaced from `alphabet`.
fn damaged(good: &[u8], round: usize, alphabet: &[u8], next: &mut impl FnMut(usize) -> usize) -> Vec<u8> {
    let mut bytes = good.to_vec();
    if round.is_multiple_of(3) {
        bytes.truncate(next(good.len()));
    } else {
        for _ in 0..=next(4) {
            let i = next(bytes.len());
            if let Some(b) = bytes.get_mut(i) {
                *b = alphabet[next(alphabet.len())];
            }
        }
    }
    bytes
}

#[test]
fn damaged_files_never_panic() {
    let cameras = rig();
    let mut seed = 0x00C0_FFEEu64;
    let mut next = |n: usize| {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((seed >> 33) as usize) % n.max(1)
    };
    let options = ImportOptions { image_sizes: vec![(1280, 1024)] };
    for (format, ext) in [
        (CameraFormat::Primas, "json"),
        (CameraFormat::OpencvYaml, "yml"),
        (CameraFormat::OpencvXml, "xml"),
        (CameraFormat::Anipose, "toml"),
        (CameraFormat::EasywandProfile, "txt"),
        (CameraFormat::Dlt, "csv"),
    ] {
        let path = scratch(&format!("damaged.{ext}"));
        let mut cams = cameras.clone();
        // A refractive window in the files that hold one.
        cams[0].window = Some(crate::Window {
            normal: [0.0, 0.0, -1.0],
            distance: -cams[0].exterior.centre().z - 0.5,
            thickness: 0.01,
            n_camera: 1.0,
            n_window: 1.49,
            n_object: 1.33,
        });
        if format == CameraFormat::Dlt {
            for c in &mut cams {
                c.interior.distortion = Distortion::default();
            }
        }
        write_cameras(&path, &cams, format).expect("written");
        let good = std::fs::read(&path).expect("read");
        for round in 0..150 {
            let bytes = damaged(&good, round, b"0123456789.-e,:[] \n\"x", &mut next);
            std::fs::write(&path, &bytes).expect("written");
            let _ = read_cameras_with(&path, Some(format), &options);
        }
    }
    // An OpenPTV project through the tank: each of its files damaged in turn; and OpenPTV's
    // point files.
    let Some(tank) = shared("openptv-test-cavity/calibration/parameters/ptv.par") else { return };
    let cavity = read_cameras(&tank, None).expect("read").cameras;
    let par = scratch("damaged-openptv/parameters/ptv.par");
    write_cameras(&par, &cavity, CameraFormat::OpenPtv).expect("written");
    let cal = par.parent().expect("parameters").join("../cal");
    let targets = scratch("damaged-cam1.10001_targets");
    let rt_is = scratch("damaged-rt_is.10001");
    let sequence = tank.parent().and_then(Path::parent).expect("project").join("../sequence");
    std::fs::copy(sequence.join("img_orig/cam1.10001_targets"), &targets).expect("copied");
    std::fs::copy(sequence.join("res_orig/rt_is.10001"), &rt_is).expect("copied");
    for file in [par.clone(), cal.join("cam2.tif.ori"), cal.join("cam2.tif.addpar"), targets, rt_is] {
        let good = std::fs::read(&file).expect("read");
        for round in 0..100 {
            let bytes = damaged(&good, round, b"0123456789.-e \n x", &mut next);
            std::fs::write(&file, &bytes).expect("written");
            let _ = read_cameras(&par, None);
            let _ = super::openptv_points::read_targets(&file);
            let _ = super::openptv_points::read_rt_is(&file);
        }
        std::fs::write(&file, &good).expect("restored");
    }
}

/// test_cavity's calibration project read as its calibration reads it (73 body points, four
/// clicked a camera, `orient.par`'s flags); damaged files named by file and line.
#[test]
fn openptv_calibration_project_read_and_its_damage_named() {
    use super::openptv_calibration::{read_calibration_project, read_orient};
    let Some(source) = shared("openptv-test-cavity/calibration") else { return };
    let project = read_calibration_project(&source).expect("the project");
    assert_eq!((project.body.len(), project.views.len()), (73, 4));
    assert_eq!(project.views[0].clicked.len(), 4);
    // man_ori.par's first point is 2 (1-based): body index 1.
    assert_eq!(project.views[0].clicked[0].0, 1);
    assert!(project.orient.fixed_interior.iter().all(|&f| f) && !project.orient.refine_window);
    // A copy to damage: parameters/, cal/ (without the images) and man_ori.dat.
    let copy = scratch("openptv-calibration-project");
    for sub in ["parameters", "cal"] {
        std::fs::create_dir_all(copy.join(sub)).expect("dir");
        for entry in std::fs::read_dir(source.join(sub)).expect("folder") {
            let path = entry.expect("entry").path();
            if !path.extension().is_some_and(|e| e.eq_ignore_ascii_case("tif")) {
                std::fs::copy(&path, copy.join(sub).join(path.file_name().expect("name"))).expect("copy");
            }
        }
    }
    std::fs::copy(source.join("man_ori.dat"), copy.join("man_ori.dat")).expect("copy");
    let damaged = |file: &str, text: &str| {
        let path = copy.join(file);
        let before = std::fs::read_to_string(&path).expect("file");
        std::fs::write(&path, text).expect("write");
        let e = read_calibration_project(&copy).expect_err("damaged").to_string();
        std::fs::write(&path, before).expect("restore");
        e
    };
    let e = damaged("parameters/man_ori.par", "2\n3\n71\n99\n");
    assert!(e.contains("man_ori.par") && e.contains("16 expected"), "{e}");
    let e = damaged("parameters/man_ori.par", &"2\n3\n71\n99\n".repeat(4));
    assert!(e.contains("line 4") && e.contains("point 99 is not one of the body's 73"), "{e}");
    let e = damaged("man_ori.dat", "1 2\n");
    assert!(e.contains("man_ori.dat"), "{e}");
    let e = damaged("parameters/orient.par", "0\n1\nx\n");
    assert!(e.contains("orient.par") && e.contains("12 expected"), "{e}");
    let e = damaged("cal/target_on_a_side.txt", "1 0 0 0\n2 0 0\n");
    assert!(e.contains("target_on_a_side.txt") && e.contains("line 2 (Z)"), "{e}");
    // orient.par's flags as primas' parameters: cc both focal lengths, OpenPTV's p1 primas' p2.
    let orient = copy.join("parameters/orient.par");
    std::fs::write(&orient, "0\n1\n0\n0\n1\n0\n0\n1\n0\n1\n0\n1\n").expect("write");
    let flags = read_orient(&orient).expect("flags");
    let free: Vec<&str> = crate::camera::INTERIOR_NAMES
        .iter()
        .zip(&flags.fixed_interior)
        .filter(|&(_, &fixed)| !fixed)
        .map(|(n, _)| *n)
        .collect();
    assert_eq!(free, ["fx", "fy", "k1", "p2"]);
    assert!(flags.refine_window && !flags.notes.is_empty());
    std::fs::remove_file(&orient).expect("remove");
    let project = read_calibration_project(&copy).expect("without orient.par");
    assert!(project.notes.iter().any(|n| n.contains("orient.par")), "{:?}", project.notes);
}
