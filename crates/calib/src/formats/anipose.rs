//! anipose / aniposelib / Pose2Sim `calibration.toml`: one table per camera with `name`,
//! `size = [w, h]`, `matrix` (OpenCV's K), `distortions` (OpenCV's, 4 or 5), `rotation`
//! (OpenCV's rvec) and `translation` (tvec), and a `[metadata]` table.
//!
//! The conventions are OpenCV's, so ours. The file has no length unit: its translations
//! are read and written as they stand (primas' are metres). Cameras are taken in the order
//! aniposelib's `CameraGroup.load` takes them: its tables sorted by name.

use std::fmt::Write as _;
use std::path::Path;

use super::{checked, dimension};
use crate::camera::{Camera, Distortion, Exterior, Interior};
use crate::file::CameraFileError;

fn err(path: &Path, field: &str, problem: impl Into<String>) -> CameraFileError {
    CameraFileError::new(path, Some(field.to_string()), problem)
}

fn numbers(table: &toml::Table, key: &str, n: &[usize], path: &Path, at: &str) -> Result<Vec<f64>, CameraFileError> {
    let field = format!("{at}.{key}");
    let value = table.get(key).ok_or_else(|| err(path, &field, "missing"))?;
    let mut out = Vec::new();
    let mut push = |v: &toml::Value| -> Result<(), CameraFileError> {
        let x = match v {
            toml::Value::Float(f) => *f,
            toml::Value::Integer(i) => *i as f64,
            other => return Err(err(path, &field, format!("{} is not a number", other.type_str()))),
        };
        if !x.is_finite() {
            return Err(err(path, &field, format!("{x} is not finite")));
        }
        out.push(x);
        Ok(())
    };
    let toml::Value::Array(items) = value else { return Err(err(path, &field, "must be an array")) };
    for item in items {
        match item {
            toml::Value::Array(row) => row.iter().try_for_each(&mut push)?,
            v => push(v)?,
        }
    }
    if !n.contains(&out.len()) {
        return Err(err(path, &field, format!("{} numbers, {n:?} expected", out.len())));
    }
    Ok(out)
}

pub(super) fn read(text: &str, path: &Path, notes: &mut Vec<String>) -> Result<Vec<Camera>, CameraFileError> {
    let doc: toml::Table =
        text.parse().map_err(|e| CameraFileError::new(path, None, format!("not valid TOML: {e}")))?;
    let mut cameras = Vec::new();
    // A BTreeMap: keys come sorted, as aniposelib sorts them.
    for (key, value) in &doc {
        if key == "metadata" {
            continue;
        }
        let toml::Value::Table(table) = value else { continue };
        // aniposelib projects a fisheye camera with cv2.fisheye (four coefficients).
        let fisheye = table.get("fisheye").and_then(toml::Value::as_bool) == Some(true);
        let k = numbers(table, "matrix", &[9], path, key)?;
        if k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
            return Err(err(
                path,
                &format!("{key}.matrix"),
                "not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]",
            ));
        }
        let d = numbers(table, "distortions", if fisheye { &[4] } else { &[4, 5, 8] }, path, key)?;
        let size = numbers(table, "size", &[2], path, key)?;
        let r = numbers(table, "rotation", &[3], path, key)?;
        let t = numbers(table, "translation", &[3], path, key)?;
        let name = table.get("name").and_then(toml::Value::as_str).map_or_else(|| key.clone(), str::to_string);
        let distortion = if fisheye { Distortion::fisheye(&d) } else { Distortion::from_opencv(&d) };
        let model = distortion.smallest_model();
        if k[1] != 0.0 {
            notes.push(format!("{key}: {}", super::opencv::skew_note(k[1])));
        }
        let interior = Interior {
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            skew: k[1],
            distortion_centre: nalgebra::Vector2::zeros(),
            distortion,
            model,
        };
        let exterior = Exterior::from_rvec_tvec([r[0], r[1], r[2]], [t[0], t[1], t[2]]);
        let at = format!("{key}.size");
        let camera =
            Camera::new(name, dimension(size[0], path, &at)?, dimension(size[1], path, &at)?, interior, exterior);
        cameras.push(checked(camera, path, &format!("{key}.matrix"))?);
    }
    if !cameras.is_empty() {
        notes.push("anipose files carry no length unit: translations read as metres".into());
    }
    Ok(cameras)
}

pub(super) fn write(cameras: &[Camera]) -> String {
    // Names that sort in the cameras' order, as aniposelib reads them back.
    let width = cameras.len().saturating_sub(1).to_string().len();
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ");
    let mut s = String::new();
    for (i, c) in cameras.iter().enumerate() {
        let k = c.interior.k_matrix();
        let _ = writeln!(s, "[cam_{i:0width$}]");
        let _ = writeln!(s, "name = \"{}\"", c.name.replace('\\', "\\\\").replace('"', "\\\""));
        let _ = writeln!(s, "size = [ {}, {} ]", c.width, c.height);
        if c.interior.distortion.fisheye {
            let _ = writeln!(s, "fisheye = true");
        }
        let rows: Vec<String> = (0..3).map(|r| format!("[ {} ]", list(&[k[(r, 0)], k[(r, 1)], k[(r, 2)]]))).collect();
        let _ = writeln!(s, "matrix = [ {} ]", rows.join(", "));
        let _ = writeln!(s, "distortions = [ {} ]", list(&c.interior.distortion.to_opencv()));
        let _ = writeln!(s, "rotation = [ {} ]", list(&c.exterior.rvec()));
        let _ = writeln!(s, "translation = [ {} ]\n", list(&c.exterior.tvec()));
    }
    s.push_str("[metadata]\nadjusted = false\nerror = 0.0\n");
    s
}
