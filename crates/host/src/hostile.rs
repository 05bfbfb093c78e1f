//! Every parser of primas on arbitrary input, as the fuzz targets (`fuzz/`, `scripts/fuzz`)
//! and the hostile-input tests drive them: each function takes bytes nobody vouches for,
//! must return (an error is fine), never panic, hang or grow without bound, and checks what
//! holds for any input it accepts.

use std::path::Path;

use primas_firmware_core::Decoder;

/// The wire decoder on link bytes: the byte count adds up and the packets are counted.
pub fn wire_decoder(data: &[u8]) {
    let mut decoder = Decoder::<4096>::default();
    let mut packets = 0u64;
    for &b in data {
        if let Some(Ok(_)) = decoder.push(b) {
            packets += 1;
        }
    }
    let stats = decoder.stats();
    assert_eq!(stats.bytes, data.len() as u64);
    assert_eq!(stats.packets, packets);
}

/// Every camera-file reader: the first byte picks a format (≥ 8: guess it), the rest is the
/// text. What is read can be written again and projected with.
pub fn camera_file(data: &[u8]) {
    use primas_calib::formats::{CameraFormat, ImportOptions, read_cameras_text};
    let Some((&which, rest)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(rest) else { return };
    let format = CameraFormat::ALL.get(usize::from(which)).copied();
    let path = Path::new("/nonexistent/hostile/cameras.txt");
    if let Ok(imported) = read_cameras_text(path, text, format, &ImportOptions::default()) {
        let json = primas_calib::file::cameras_to_json(&imported.cameras);
        let _ = primas_calib::file::cameras_from_json(&json, path);
        for cam in &imported.cameras {
            let _ = cam.project(&primas_calib::Vec3::new(0.1, 0.2, 3.0));
        }
    }
}

/// The MCAP reader behind `info`, `reconstruct`, `export` and `label`, and what those
/// commands then do with the log.
pub fn mcap_log(data: &[u8]) {
    let Ok(log) = crate::log::read_log_bytes(Path::new("hostile.mcap"), data) else { return };
    let info = crate::tracks::info(&log);
    let _ = crate::tracks::info_text(&info);
    if let Ok(mut t) = crate::tracks::Trajectories::from_log(&log) {
        let _ = t.fill_gaps(log.markerset.as_ref(), 5);
        let _ = crate::c3d::write(&t);
    }
    let _ = crate::labels::bodies_csv(&log);
    for frame in log.frames.iter().take(50) {
        let _ = crate::log::Log::pixels(frame, log.camera_count().min(64));
    }
}

/// The C3D reader: every frame has one entry per label.
pub fn c3d(data: &[u8]) {
    if let Ok(c) = crate::c3d::read(data, "hostile.c3d") {
        assert!(c.positions.iter().all(|row| row.len() == c.labels.len()));
    }
}

/// Marker-set files; a set that loads labels a few frames of points made from the bytes.
pub fn markerset(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(set) = primas_recon::MarkerSet::from_json(text, Path::new("hostile.json")) else { return };
    let Ok(mut labeller) = primas_recon::Labeller::new(&set, primas_recon::LabelOptions::default()) else { return };
    let points: Vec<(u64, primas_calib::Vec3)> = data
        .chunks(3)
        .take(40)
        .enumerate()
        .map(|(i, c)| {
            let v = |k: usize| f64::from(c.get(k).copied().unwrap_or(0)) * 0.01;
            (i as u64, primas_calib::Vec3::new(v(0), v(1), v(2)))
        })
        .collect();
    for _ in 0..3 {
        let _ = labeller.frame(&points);
    }
}

/// The QTM RT server's command handling, one command per line.
pub fn qtm_command(data: &[u8]) {
    let state = crate::live::LiveState::new(100.0, Vec::new());
    let mut version = "1.25".to_string();
    for line in data.split(|&b| b == b'\n').take(16) {
        let _ = crate::qtm::handle_command(&String::from_utf8_lossy(line), &mut version, &state, None);
    }
}

/// Points digitized in DLTdv or Argus (`calibrate`'s `.csv` input) for a rig of three
/// 640 × 480 cameras: every frame read has one entry per camera, its points inside the
/// count the header allows.
pub fn points_csv(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let interior = primas_calib::Interior::pinhole(800.0, 800.0, 320.0, 240.0);
    let cameras: Vec<primas_calib::Camera> = (0..3)
        .map(|c| {
            let exterior = primas_calib::Exterior::from_rvec_tvec([0.0, 0.1 * f64::from(c), 0.0], [0.0, 0.0, 3.0]);
            primas_calib::Camera::new(format!("cam{c}"), 640, 480, interior, exterior)
        })
        .collect();
    if let Ok(log) = crate::import::points_csv(Path::new("hostile.csv"), text, &cameras, 100.0) {
        for f in &log.frames {
            assert_eq!(f.cameras.len(), 3);
            assert!(f.cameras.iter().flatten().all(|c| c.markers.len() <= 254));
        }
    }
}

/// OpenPTV's point files: `_targets` (its detections, read as a recording), `rt_is` and `ptv_is`
/// (its correspondences and links), each parsed from the same text.
pub fn openptv_targets(data: &[u8]) {
    use primas_calib::formats::openptv_points::{ptv_is, rt_is, targets};
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(found) = targets(Path::new("cam1.10001_targets"), text) {
        assert!(found.iter().all(|t| t.x.is_finite() && t.y.is_finite()), "{found:?}");
    }
    if let Ok(points) = rt_is(Path::new("rt_is.10001"), text) {
        assert!(points.iter().all(|p| p.position_mm.iter().all(|v| v.is_finite()) && p.targets.len() >= 2));
    }
    if let Ok(particles) = ptv_is(Path::new("ptv_is.10001"), text) {
        assert!(particles.iter().all(|p| p.position_mm.iter().all(|v| v.is_finite())));
    }
}

/// Footage frames: an image file's bytes (PNG, TIFF, JPEG, PNM, BMP) decoded as `detect`
/// decodes them, then the box's detection on it. Images above a megapixel are decoded but
/// not detected in (the detection's cost grows with the pixels, not with the bytes).
pub fn image(data: &[u8]) {
    let Ok(image) = primas_footage::grey::decode_image(data, primas_footage::Channel::Luminance) else { return };
    if image.width * image.height > 1 << 20 {
        return;
    }
    let Ok(mut detector) = primas_footage::Detector::new(primas_footage::DetectOptions::default()) else { return };
    if let Ok(found) = detector.detect(&image) {
        for m in &found.markers {
            assert!(m.x() >= -1.0 && m.x() <= image.width as f64 + 1.0, "{m:?}");
        }
    }
}

/// A target: a parser's name (as `fuzz/` knows it) and its entry point.
pub type Target = (&'static str, fn(&[u8]));

/// The targets by name, as `fuzz/` and the tests know them.
pub const TARGETS: [Target; 9] = [
    ("wire_decoder", wire_decoder),
    ("camera_file", camera_file),
    ("mcap_log", mcap_log),
    ("c3d", c3d),
    ("markerset", markerset),
    ("qtm_command", qtm_command),
    ("points_csv", points_csv),
    ("openptv_targets", openptv_targets),
    ("image", image),
];
