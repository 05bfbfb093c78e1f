//! Qualisys QTM calibration export (`.qca`, `.qca.txt`), both ways.
//!
//! Per `<camera>`: `<transform x y z r11 … r33>` is the camera's position (mm) and the
//! rotation `M` taking world directions into QTM's camera frame, which looks along −Z with
//! +Y up, so `X_cam = diag(1, −1, −1)·M·(X − position)` in ours; `<intrinsic>` holds focal
//! lengths and principal point in QTM's sub-pixel units (64 per pixel) of the sensor, whose
//! marker field of view `<fov_marker>` gives the image (the principal point is moved to
//! its origin). The same reading as Pose2Sim's `calib_qca_to_toml`, including its
//! distortion coefficients divided by 64 (QTM does not document their units; a note says so).
//! [`write`] is the exact inverse: what it writes reads back to the same cameras.

use std::path::Path;

use nalgebra::Matrix3;

use super::{checked, number, rotation};
use crate::camera::{Camera, Distortion, Exterior, Interior, Vec3};
use crate::file::CameraFileError;

/// QTM's sub-pixel units per pixel.
const SUBPIXELS: f64 = 64.0;

pub(super) fn read(text: &str, path: &Path, notes: &mut Vec<String>) -> Result<Vec<Camera>, CameraFileError> {
    let doc = super::xml_document(text, path, "calibration")?;
    let root = doc.root_element();
    let Some(list) = root.children().find(|n| n.tag_name().name() == "cameras") else {
        return Err(CameraFileError::new(path, Some("calibration.cameras".into()), "missing"));
    };
    let mut cameras = Vec::new();
    let mut residuals = Vec::new();
    for (i, cam) in list.children().filter(|n| n.tag_name().name() == "camera").enumerate() {
        let at = format!("cameras.camera[{i}]");
        let child = |name: &str| {
            cam.children()
                .find(|n| n.tag_name().name() == name)
                .ok_or_else(|| CameraFileError::new(path, Some(format!("{at}.{name}")), "missing"))
        };
        let attr = |node: roxmltree::Node<'_, '_>, name: &str| -> Result<f64, CameraFileError> {
            let field = format!("{at}.{}@{name}", node.tag_name().name());
            let v = node.attribute(name).ok_or_else(|| CameraFileError::new(path, Some(field.clone()), "missing"))?;
            number(v, path, &field)
        };
        if cam.attribute("active") == Some("0") {
            notes.push(format!(
                "camera {i} ({}) is inactive in QTM; read all the same",
                cam.attribute("serial").unwrap_or("?")
            ));
        }
        if let Some(v) = cam.attribute("viewrotation").filter(|v| *v != "0") {
            return Err(CameraFileError::new(
                path,
                Some(format!("{at}@viewrotation")),
                format!("{v}: rotated views are not supported"),
            ));
        }
        let transform = child("transform")?;
        let position = Vec3::new(attr(transform, "x")?, attr(transform, "y")?, attr(transform, "z")?) / 1000.0;
        let mut m = Matrix3::zeros();
        for r in 0..3 {
            for c in 0..3 {
                m[(r, c)] = attr(transform, &format!("r{}{}", r + 1, c + 1))?;
            }
        }
        let flip = Matrix3::from_diagonal(&Vec3::new(1.0, -1.0, -1.0));
        let rotation = rotation(&(flip * m), path, &format!("{at}.transform"))?;
        let intrinsic = child("intrinsic")?;
        let fov = child("fov_marker")?;
        let (left, top) = (attr(fov, "left")?, attr(fov, "top")?);
        let (right, bottom) = (attr(fov, "right")?, attr(fov, "bottom")?);
        let (width, height) = (right - left + 1.0, bottom - top + 1.0);
        if !(width >= 1.0 && height >= 1.0) {
            return Err(CameraFileError::new(path, Some(format!("{at}.fov_marker")), "an empty field of view"));
        }
        let skew = intrinsic.attribute("skew").map(|s| number(s, path, &format!("{at}.intrinsic@skew"))).transpose()?;
        if skew.is_some_and(|s| s != 0.0) {
            return Err(CameraFileError::new(
                path,
                Some(format!("{at}.intrinsic@skew")),
                "a skew other than 0 is refused: QTM documents neither its unit nor which way its y axis runs",
            ));
        }
        let d = |name: &str| attr(intrinsic, name).map(|v| v / SUBPIXELS);
        let distortion = Distortion {
            k1: d("radialDistortion1")?,
            k2: d("radialDistortion2")?,
            k3: d("radialDistortion3")?,
            p1: d("tangentalDistortion1")?,
            p2: d("tangentalDistortion2")?,
            ..Distortion::default()
        };
        let model = distortion.smallest_model();
        let interior = Interior {
            fx: attr(intrinsic, "focalLengthU")? / SUBPIXELS,
            fy: attr(intrinsic, "focalLengthV")? / SUBPIXELS,
            cx: attr(intrinsic, "centerPointU")? / SUBPIXELS - left,
            cy: attr(intrinsic, "centerPointV")? / SUBPIXELS - top,
            skew: 0.0,
            distortion_centre: nalgebra::Vector2::zeros(),
            distortion,
            model,
        };
        let name = cam.attribute("serial").map_or_else(|| format!("cam{i}"), str::to_string);
        let camera =
            Camera::new(name, width as u32, height as u32, interior, Exterior::from_centre(position, rotation));
        if let Some(r) = cam.attribute("avg-residual") {
            residuals.push(format!("{} {r} mm", camera.name));
        }
        cameras.push(checked(camera, path, &format!("{at}.intrinsic"))?);
    }
    notes.push(
        "Qualisys distortion coefficients divided by 64 as Pose2Sim reads them (QTM does not document their units)"
            .into(),
    );
    if !residuals.is_empty() {
        notes.push(format!("QTM's average residuals (in mm, not kept): {}", residuals.join(", ")));
    }
    Ok(cameras)
}

/// The cameras as a QTM calibration export: the inverse of [`read`] (the marker field of
/// view from the origin, the principal point and focal lengths in sub-pixels, distortion
/// times 64, the position in mm). Every number is written in full (shortest round-trip).
pub(super) fn write(cameras: &[Camera], notes: &mut Vec<String>) -> String {
    use std::fmt::Write as _;
    let escape = |v: &str| v.replace('&', "&amp;").replace('<', "&lt;").replace('"', "&quot;");
    let mut s = String::from(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<calibration source=\"primas\" type=\"regular\">\n  <cameras>\n",
    );
    let flip = Matrix3::from_diagonal(&Vec3::new(1.0, -1.0, -1.0));
    for camera in cameras {
        let (w, h) = (camera.width, camera.height);
        let _ = writeln!(s, "    <camera active=\"1\" serial=\"{}\" viewrotation=\"0\">", escape(&camera.name));
        for fov in ["fov_marker", "fov_marker_max", "fov_video", "fov_video_max"] {
            let _ = writeln!(s, "      <{fov} left=\"0\" top=\"0\" right=\"{}\" bottom=\"{}\"/>", w - 1, h - 1);
        }
        // QTM's M = diag(1, −1, −1)·R (the flip is its own inverse).
        let m = flip * camera.exterior.rotation.matrix();
        let c = camera.exterior.centre() * 1000.0;
        let mut transform = format!("x=\"{}\" y=\"{}\" z=\"{}\"", c.x, c.y, c.z);
        for r in 0..3 {
            for k in 0..3 {
                let _ = write!(transform, " r{}{}=\"{}\"", r + 1, k + 1, m[(r, k)]);
            }
        }
        let _ = writeln!(s, "      <transform {transform}/>");
        let i = &camera.interior;
        let d = &i.distortion;
        let _ = writeln!(
            s,
            "      <intrinsic focalLengthU=\"{}\" focalLengthV=\"{}\" centerPointU=\"{}\" centerPointV=\"{}\" \
             radialDistortion1=\"{}\" radialDistortion2=\"{}\" radialDistortion3=\"{}\" \
             tangentalDistortion1=\"{}\" tangentalDistortion2=\"{}\" skew=\"0\" \
             sensorMinU=\"0\" sensorMaxU=\"{}\" sensorMinV=\"0\" sensorMaxV=\"{}\"/>",
            i.fx * SUBPIXELS,
            i.fy * SUBPIXELS,
            i.cx * SUBPIXELS,
            i.cy * SUBPIXELS,
            d.k1 * SUBPIXELS,
            d.k2 * SUBPIXELS,
            d.k3 * SUBPIXELS,
            d.p1 * SUBPIXELS,
            d.p2 * SUBPIXELS,
            f64::from(w) * SUBPIXELS,
            f64::from(h) * SUBPIXELS,
        );
        s.push_str("    </camera>\n");
    }
    s.push_str("  </cameras>\n</calibration>\n");
    let skewed: Vec<&str> = cameras.iter().filter(|c| c.interior.skew != 0.0).map(|c| c.name.as_str()).collect();
    if !skewed.is_empty() {
        notes.push(format!(
            "{}: skew written as 0 (QTM documents neither its unit nor which way its y axis runs)",
            skewed.join(", ")
        ));
    }
    notes.push(
        "Qualisys distortion coefficients written times 64, as Pose2Sim reads them (QTM does not document their units)"
            .into(),
    );
    s
}
