//! OpenCV `FileStorage` files, YAML and XML: what `cv2.FileStorage` writes and reads.
//!
//! OpenCV's conventions are ours (`X_cam = R·X + t`, pixel centres at integers, Brown–Conrady
//! `[k1, k2, p1, p2, k3]`), so nothing is converted. Three layouts are read:
//! * one camera: `camera_matrix` (or `cameraMatrix`, `K`, `M`), `distortion_coefficients`
//!   (or `dist_coeffs`, `distCoeffs`, `D`), `image_width`/`image_height` (or `image_size`), and
//!   optionally `rotation_matrix`/`R` or `rvec`, with `translation_vector`/`T`/`tvec`;
//! * a stereo pair as OpenCV's `stereo_calib` writes it: `M1 D1 M2 D2` (or `K1`…) and `R T`,
//!   the second camera `X₂ = R·X₁ + T`;
//! * a rig, as primas writes it: `camera_count` and the single-camera keys with `_<i>`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Matrix3;

use super::{checked, dimension, number, rotation};
use crate::camera::{Camera, Exterior, Vec3};
use crate::file::CameraFileError;

/// A `FileStorage` node: a scalar (as text) or a matrix.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Node {
    Scalar(String),
    Matrix {
        rows: usize,
        cols: usize,
        data: Vec<f64>,
    },
    /// A sequence of scalars (`[ 640, 480 ]`), as `image_size` is written.
    Sequence(Vec<String>),
}

pub(super) type Storage = BTreeMap<String, Node>;

fn err(path: &Path, field: &str, problem: impl Into<String>) -> CameraFileError {
    CameraFileError::new(path, Some(field.to_string()), problem)
}

/// The top-level keys of a `FileStorage` YAML file (nested maps other than matrices are
/// skipped: OpenCV's calibration sample writes some, e.g. per-view data, that no camera needs).
pub(super) fn parse_yaml(text: &str, path: &Path) -> Result<Storage, CameraFileError> {
    let mut out = Storage::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        i += 1;
        let trimmed = line.trim_end();
        if trimmed.is_empty() || trimmed.starts_with('%') || trimmed.starts_with("---") || trimmed.starts_with('#') {
            continue;
        }
        if line.starts_with(' ') || line.starts_with('\t') || line.starts_with('-') {
            continue; // inside a block we skip
        }
        let Some((key, rest)) = trimmed.split_once(':') else {
            return Err(err(path, &format!("line {i}"), format!("expected `key: value`, found {trimmed:?}")));
        };
        let key = key.trim().to_string();
        let rest = rest.trim();
        if rest.starts_with("!!opencv-matrix") {
            let mut fields: BTreeMap<String, String> = BTreeMap::new();
            while i < lines.len() && (lines[i].starts_with(' ') || lines[i].starts_with('\t')) {
                let l = lines[i].trim();
                i += 1;
                let Some((k, v)) = l.split_once(':') else {
                    // A continuation line of `data`.
                    if let Some(d) = fields.get_mut("data") {
                        d.push(' ');
                        d.push_str(l);
                    }
                    continue;
                };
                fields.insert(k.trim().to_string(), v.trim().to_string());
            }
            out.insert(key.clone(), matrix_from_fields(&fields, path, &key)?);
        } else if rest.is_empty() || rest.starts_with("!!") {
            // A nested map or sequence block: skipped with its indented lines.
            while i < lines.len()
                && (lines[i].starts_with(' ') || lines[i].starts_with('\t') || lines[i].starts_with('-'))
            {
                i += 1;
            }
        } else if let Some(inner) = rest.strip_prefix('[') {
            let mut body = inner.to_string();
            while !body.contains(']') && i < lines.len() {
                body.push(' ');
                body.push_str(lines[i].trim());
                i += 1;
            }
            let body = body.split(']').next().unwrap_or_default();
            out.insert(
                key,
                Node::Sequence(body.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect()),
            );
        } else {
            out.insert(key, Node::Scalar(unquote(rest)));
        }
    }
    Ok(out)
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    s.strip_prefix('"').and_then(|s| s.strip_suffix('"')).unwrap_or(s).to_string()
}

fn matrix_from_fields(fields: &BTreeMap<String, String>, path: &Path, key: &str) -> Result<Node, CameraFileError> {
    let get = |f: &str| fields.get(f).ok_or_else(|| err(path, &format!("{key}.{f}"), "missing"));
    let rows = number(get("rows")?, path, &format!("{key}.rows"))?;
    let cols = number(get("cols")?, path, &format!("{key}.cols"))?;
    let data_text = get("data")?;
    let body = data_text.trim().trim_start_matches('[').trim_end_matches(']');
    let data = body
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .enumerate()
        .map(|(k, v)| number(v, path, &format!("{key}.data[{k}]")))
        .collect::<Result<Vec<f64>, _>>()?;
    matrix_node(rows, cols, data, path, key)
}

fn matrix_node(rows: f64, cols: f64, data: Vec<f64>, path: &Path, key: &str) -> Result<Node, CameraFileError> {
    let (rows, cols) = (rows as usize, cols as usize);
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(err(path, &format!("{key}.data"), format!("{} values for a {rows}×{cols} matrix", data.len())));
    }
    Ok(Node::Matrix { rows, cols, data })
}

/// The top-level elements of a `FileStorage` XML file.
pub(super) fn parse_xml(text: &str, path: &Path) -> Result<Storage, CameraFileError> {
    let doc = super::xml_document(text, path, "opencv_storage")?;
    let root = doc.root_element();
    let mut out = Storage::new();
    for node in root.children().filter(roxmltree::Node::is_element) {
        let key = node.tag_name().name().to_string();
        if node.attribute("type_id") == Some("opencv-matrix") {
            let child = |f: &str| {
                node.children()
                    .find(|c| c.tag_name().name() == f)
                    .and_then(|c| c.text())
                    .ok_or_else(|| err(path, &format!("{key}.{f}"), "missing"))
            };
            let rows = number(child("rows")?, path, &format!("{key}.rows"))?;
            let cols = number(child("cols")?, path, &format!("{key}.cols"))?;
            let data = child("data")?
                .split_whitespace()
                .enumerate()
                .map(|(k, v)| number(v, path, &format!("{key}.data[{k}]")))
                .collect::<Result<Vec<f64>, _>>()?;
            out.insert(key.clone(), matrix_node(rows, cols, data, path, &key)?);
        } else if !node.children().any(|c| c.is_element()) {
            // (Nested maps are not camera data.)
            let text = node.text().unwrap_or_default().trim();
            let items: Vec<String> = text.split_whitespace().map(unquote).collect();
            if items.len() > 1 && !text.starts_with('"') {
                out.insert(key, Node::Sequence(items));
            } else {
                out.insert(key, Node::Scalar(unquote(text)));
            }
        }
    }
    Ok(out)
}

/// The first of `keys` the storage holds.
fn first<'a>(storage: &Storage, keys: &[&'a str]) -> Option<&'a str> {
    keys.iter().copied().find(|k| storage.contains_key(*k))
}

/// The cameras a storage describes, in one of the three layouts.
pub(super) fn cameras(storage: &Storage, path: &Path, notes: &mut Vec<String>) -> Result<Vec<Camera>, CameraFileError> {
    if let Some(count) = storage.get("camera_count") {
        let Node::Scalar(count) = count else { return Err(err(path, "camera_count", "must be a number")) };
        let n = dimension(number(count, path, "camera_count")?, path, "camera_count")?;
        return (0..n as usize).map(|i| one_camera(storage, &format!("_{i}"), i, path, notes)).collect();
    }
    if let (Some(k1), Some(k2)) = (first(storage, &["M1", "K1"]), first(storage, &["M2", "K2"])) {
        // OpenCV's stereo_calib: the first camera defines the world.
        let r = matrix(storage, "R", 3, 3, path)?;
        let t = matrix(storage, "T", 3, 1, path)?;
        let mut a = intrinsics(storage, k1, first(storage, &["D1"]), path, notes, 0)?;
        let mut b = intrinsics(storage, k2, first(storage, &["D2"]), path, notes, 1)?;
        a.name = "cam0".into();
        b.name = "cam1".into();
        b.exterior = Exterior { rotation: rotation(&mat3(&r), path, "R")?, translation: Vec3::new(t[0], t[1], t[2]) };
        notes.push("a stereo pair: the first camera defines the world frame".into());
        return Ok(vec![checked(a, path, k1)?, checked(b, path, k2)?]);
    }
    Ok(vec![one_camera(storage, "", 0, path, notes)?])
}

fn one_camera(
    storage: &Storage,
    suffix: &str,
    index: usize,
    path: &Path,
    notes: &mut Vec<String>,
) -> Result<Camera, CameraFileError> {
    let key = |names: &[&str]| names.iter().map(|n| format!("{n}{suffix}")).find(|k| storage.contains_key(k));
    let k = key(&["camera_matrix", "cameraMatrix", "K", "M"])
        .ok_or_else(|| err(path, &format!("camera_matrix{suffix}"), "missing: no camera matrix in this file"))?;
    let d = key(&["distortion_coefficients", "dist_coeffs", "distCoeffs", "D"]);
    let mut camera = intrinsics(storage, &k, d.as_deref(), path, notes, index)?;
    if let Some(Node::Scalar(name)) = storage.get(&format!("name{suffix}")) {
        camera.name.clone_from(name);
    }
    let r = key(&["rotation_matrix", "R"]);
    let rv = key(&["rotation_vector", "rvec"]);
    let t = key(&["translation_vector", "T", "tvec"]);
    let rotation = match (r, rv) {
        (Some(r), _) => Some(rotation(&mat3(&matrix(storage, &r, 3, 3, path)?), path, &r)?),
        (None, Some(rv)) => {
            let v = matrix(storage, &rv, 3, 1, path)?;
            Some(nalgebra::Rotation3::from_scaled_axis(Vec3::new(v[0], v[1], v[2])))
        }
        (None, None) => None,
    };
    match (rotation, t) {
        (Some(rotation), Some(t)) => {
            let t = matrix(storage, &t, 3, 1, path)?;
            camera.exterior = Exterior { rotation, translation: Vec3::new(t[0], t[1], t[2]) };
        }
        (None, None) => notes.push(format!(
            "camera {index}: no exterior orientation in the file (intrinsics only); placed at the origin looking along +Z"
        )),
        _ => {
            return Err(err(path, &format!("translation_vector{suffix}"), "a rotation without a translation or the reverse"));
        }
    }
    checked(camera, path, &k)
}

/// A camera with the interior of `k` and `d`, the image size of the storage, at the origin.
fn intrinsics(
    storage: &Storage,
    k: &str,
    d: Option<&str>,
    path: &Path,
    notes: &mut Vec<String>,
    index: usize,
) -> Result<Camera, CameraFileError> {
    let km = mat3(&matrix(storage, k, 3, 3, path)?);
    if km[(1, 0)] != 0.0 || km[(2, 0)] != 0.0 || km[(2, 1)] != 0.0 || km[(2, 2)] != 1.0 {
        return Err(err(path, k, "not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"));
    }
    if km[(0, 1)] != 0.0 {
        notes.push(format!("camera {index}: {}", skew_note(km[(0, 1)])));
    }
    let dist = match d {
        None => {
            notes.push(format!("camera {index}: no distortion coefficients; none assumed"));
            Vec::new()
        }
        Some(d) => {
            let Some(Node::Matrix { data, .. }) = storage.get(d) else { return Err(err(path, d, "must be a matrix")) };
            if data.len() > 8 && data[8..].iter().any(|v| *v != 0.0) {
                return Err(err(
                    path,
                    d,
                    format!(
                        "{} coefficients: OpenCV's thin-prism (s1–s4) and tilted (τx, τy) terms are not supported",
                        data.len()
                    ),
                ));
            }
            if data.len() < 4 {
                return Err(err(path, d, format!("{} coefficients (4, 5, 8, 12 or 14 expected)", data.len())));
            }
            data.clone()
        }
    };
    let suffix = k.rsplit_once('_').filter(|(_, s)| s.parse::<usize>().is_ok()).map(|(_, s)| format!("_{s}"));
    let suffix = suffix.unwrap_or_default();
    let size = image_size(storage, &suffix, path)?;
    let (width, height) = size.unwrap_or_else(|| {
        let s = ((2.0 * km[(0, 2)] + 1.0).round().max(1.0) as u32, (2.0 * km[(1, 2)] + 1.0).round().max(1.0) as u32);
        notes.push(format!(
            "camera {index}: no image size in the file; {}×{} px assumed from the principal point",
            s.0, s.1
        ));
        s
    });
    // At the origin until the file's exterior (if any) is read.
    Ok(Camera::from_opencv(format!("cam{index}"), width, height, &km, &dist, [0.0; 3], [0.0; 3]))
}

fn image_size(storage: &Storage, suffix: &str, path: &Path) -> Result<Option<(u32, u32)>, CameraFileError> {
    let scalar = |k: &str| -> Result<Option<f64>, CameraFileError> {
        match storage.get(k) {
            Some(Node::Scalar(s)) => number(s, path, k).map(Some),
            Some(_) => Err(err(path, k, "must be a number")),
            None => Ok(None),
        }
    };
    let (w, h) = (format!("image_width{suffix}"), format!("image_height{suffix}"));
    if let (Some(a), Some(b)) = (scalar(&w)?, scalar(&h)?) {
        return Ok(Some((dimension(a, path, &w)?, dimension(b, path, &h)?)));
    }
    let size = format!("image_size{suffix}");
    let values: Option<Vec<f64>> = match storage.get(&size) {
        Some(Node::Sequence(items)) => {
            Some(items.iter().map(|s| number(s, path, &size)).collect::<Result<Vec<f64>, _>>()?)
        }
        Some(Node::Matrix { data, .. }) => Some(data.clone()),
        _ => None,
    };
    match values {
        Some(v) if v.len() == 2 => Ok(Some((dimension(v[0], path, &size)?, dimension(v[1], path, &size)?))),
        Some(v) => Err(err(path, &size, format!("{} values, 2 expected (width, height)", v.len()))),
        None => Ok(None),
    }
}

fn matrix(storage: &Storage, key: &str, rows: usize, cols: usize, path: &Path) -> Result<Vec<f64>, CameraFileError> {
    match storage.get(key) {
        Some(Node::Matrix { rows: r, cols: c, data })
            if r.checked_mul(*c) == Some(rows * cols) && (*r == rows || *r == cols) =>
        {
            Ok(data.clone())
        }
        Some(Node::Matrix { rows: r, cols: c, .. }) => Err(err(path, key, format!("{r}×{c}, {rows}×{cols} expected"))),
        Some(_) => Err(err(path, key, "must be a matrix (!!opencv-matrix)")),
        None => Err(err(path, key, "missing")),
    }
}

/// What a skewed `K` means to OpenCV, which stores `K[0][1]` but projects without it.
pub(super) fn skew_note(skew: f64) -> String {
    format!(
        "K[0][1] = {skew} px: the skew is kept, as K says; OpenCV's own projectPoints and undistortPoints \
         ignore it (and so every tool projecting through them), so a camera OpenCV calibrated has none"
    )
}

fn mat3(d: &[f64]) -> Matrix3<f64> {
    Matrix3::from_row_slice(&d[..9])
}

/// Each camera's entries: (key, matrix or scalar), in writing order.
fn entries(cameras: &[Camera]) -> Vec<(String, Node)> {
    let mut out = Vec::new();
    let single = cameras.len() == 1;
    if !single {
        out.push(("camera_count".to_string(), Node::Scalar(cameras.len().to_string())));
    }
    for (i, c) in cameras.iter().enumerate() {
        let s = if single { String::new() } else { format!("_{i}") };
        let k = c.interior.k_matrix();
        let r = c.exterior.rotation.matrix();
        out.push((format!("name{s}"), Node::Scalar(format!("\"{}\"", c.name.replace('"', "'")))));
        out.push((format!("image_width{s}"), Node::Scalar(c.width.to_string())));
        out.push((format!("image_height{s}"), Node::Scalar(c.height.to_string())));
        out.push((
            format!("camera_matrix{s}"),
            Node::Matrix { rows: 3, cols: 3, data: k.transpose().as_slice().to_vec() },
        ));
        let dist = c.interior.distortion.to_opencv();
        out.push((format!("distortion_coefficients{s}"), Node::Matrix { rows: 1, cols: dist.len(), data: dist }));
        out.push((
            format!("rotation_matrix{s}"),
            Node::Matrix { rows: 3, cols: 3, data: r.transpose().as_slice().to_vec() },
        ));
        out.push((
            format!("translation_vector{s}"),
            Node::Matrix { rows: 3, cols: 1, data: c.exterior.translation.as_slice().to_vec() },
        ));
    }
    out
}

/// Shortest text that reads back to the same f64 (OpenCV parses it with `strtod`).
fn float(v: f64) -> String {
    format!("{v:?}")
}

pub(super) fn write_yaml(cameras: &[Camera]) -> String {
    let mut s = String::from("%YAML:1.0\n---\n");
    for (key, node) in entries(cameras) {
        match node {
            Node::Scalar(v) => {
                let _ = writeln!(s, "{key}: {v}");
            }
            Node::Matrix { rows, cols, data } => {
                let values: Vec<String> = data.iter().map(|v| float(*v)).collect();
                let _ = write!(
                    s,
                    "{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
                    values.join(", ")
                );
            }
            Node::Sequence(items) => {
                let _ = writeln!(s, "{key}: [ {} ]", items.join(", "));
            }
        }
    }
    s
}

pub(super) fn write_xml(cameras: &[Camera]) -> String {
    let mut s = String::from("<?xml version=\"1.0\"?>\n<opencv_storage>\n");
    for (key, node) in entries(cameras) {
        match node {
            Node::Scalar(v) => {
                let v = v.replace('&', "&amp;").replace('<', "&lt;");
                let _ = writeln!(s, "<{key}>{v}</{key}>");
            }
            Node::Matrix { rows, cols, data } => {
                let values: Vec<String> = data.iter().map(|v| float(*v)).collect();
                let _ = write!(
                    s,
                    "<{key} type_id=\"opencv-matrix\">\n  <rows>{rows}</rows>\n  <cols>{cols}</cols>\n  <dt>d</dt>\n  <data>\n    {}</data></{key}>\n",
                    values.join(" ")
                );
            }
            Node::Sequence(items) => {
                let _ = writeln!(s, "<{key}>{}</{key}>", items.join(" "));
            }
        }
    }
    s.push_str("</opencv_storage>\n");
    s
}
