//! DLT-11 coefficients as easyWand, DLTdv and Argus write them (`*_dltCoefs.csv`: 11 rows,
//! one column per camera), and easyWand/Argus camera profiles (one row per camera:
//! `index f width height cx cy aspect k1 k2 p1 p2 k3`).
//!
//! DLTdv's image coordinates are MATLAB's with the y axis up: `u = x + 1`, `v = H − y` for
//! ours `(x, y)` (pixel centres at integers from the top-left), so `H`, the image height, is
//! needed both ways ([`ImportOptions::image_sizes`]). The camera is recovered from
//! `P = A·[L1 L2 L3 L4; L5 … L8; L9 L10 L11 1]`, `A` that change of pixel axes, by the RQ
//! decomposition of the plate calibration, its skew kept, so the camera projects as the DLT
//! does; DLT has no lens distortion. The profiles' principal points and coefficients are
//! OpenCV's (Argus undistorts with OpenCV).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Matrix3, SMatrix};

use super::{ImportOptions, checked, dimension, number};
use crate::camera::{Camera, Distortion, Exterior, Interior, Vec3};
use crate::file::CameraFileError;

/// The numbers of a comma- or space-separated table, row by row.
fn table(text: &str, path: &Path) -> Result<Vec<Vec<f64>>, CameraFileError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|(i, l)| {
            l.split(|c: char| c == ',' || c.is_whitespace())
                .filter(|s| !s.is_empty())
                .enumerate()
                .map(|(k, v)| number(v, path, &format!("line {} value {}", i + 1, k + 1)))
                .collect()
        })
        .collect()
}

/// `A`: DLTdv's pixel coordinates → ours.
fn from_dltdv(height: u32) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, -1.0, 0.0, -1.0, f64::from(height), 0.0, 0.0, 1.0)
}

pub(super) fn read(
    text: &str,
    path: &Path,
    options: &ImportOptions,
    notes: &mut Vec<String>,
) -> Result<Vec<Camera>, CameraFileError> {
    let rows = table(text, path)?;
    if rows.len() != 11 {
        return Err(CameraFileError::new(
            path,
            None,
            format!("{} rows; DLT-11 coefficients have 11 (one column per camera)", rows.len()),
        ));
    }
    let n = rows[0].len();
    if let Some(i) = rows.iter().position(|r| r.len() != n) {
        return Err(CameraFileError::new(
            path,
            Some(format!("line {}", i + 1)),
            format!("{} values, line 1 has {n}", rows[i].len()),
        ));
    }
    let sizes = options.sizes_for(n).ok_or_else(|| {
        CameraFileError::new(
            path,
            None,
            format!("DLT coefficients need each camera's image size (DLTdv's y axis points up from the bottom row): give {n} sizes or one for all"),
        )
    })?;
    let mut cameras = Vec::with_capacity(n);
    for c in 0..n {
        let l: Vec<f64> = rows.iter().map(|r| r[c]).collect();
        let p = SMatrix::<f64, 3, 4>::new(l[0], l[1], l[2], l[3], l[4], l[5], l[6], l[7], l[8], l[9], l[10], 1.0);
        let (w, h) = sizes[c];
        let ours = from_dltdv(h) * p;
        let field = format!("column {}", c + 1);
        let (interior, exterior) = crate::plate::split_projection_skewed(&ours)
            .ok_or_else(|| CameraFileError::new(path, Some(field.clone()), "not a camera: the 3×3 part is singular"))?;
        let camera = checked(Camera::new(format!("cam{c}"), w, h, interior, exterior), path, &field)?;
        notes.push(format!(
            "camera {c}: DLT has no lens distortion; its skew, {:.2e} of fx, is kept",
            interior.skew / interior.fx
        ));
        cameras.push(camera);
    }
    Ok(cameras)
}

pub(super) fn write(cameras: &[Camera], path: &Path, notes: &mut Vec<String>) -> Result<String, CameraFileError> {
    let mut columns = Vec::with_capacity(cameras.len());
    for (c, cam) in cameras.iter().enumerate() {
        if !cam.interior.distortion.is_none() {
            notes.push(format!("camera {c}: its lens distortion is dropped (DLT has none)"));
        }
        let r = cam.exterior.rotation.matrix();
        let mut rt = SMatrix::<f64, 3, 4>::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
        rt.set_column(3, &cam.exterior.translation);
        let a_inv = from_dltdv(cam.height).try_inverse().unwrap_or_else(Matrix3::identity);
        let p = a_inv * cam.interior.k_matrix() * rt;
        // DLT-11 fixes L12 = 1: the world origin must not lie in the camera's principal plane.
        if p[(2, 3)].abs() < 1e-9 * p.fixed_view::<3, 3>(0, 0).amax() {
            return Err(CameraFileError::new(
                path,
                Some(format!("column {}", c + 1)),
                format!(
                    "camera {c} ({}) has the world origin in its principal plane (e.g. at its own centre, as a wand \
                     calibration's reference camera), which DLT-11 cannot hold: move the world frame first",
                    cam.name
                ),
            ));
        }
        let p = p / p[(2, 3)];
        columns.push([
            p[(0, 0)],
            p[(0, 1)],
            p[(0, 2)],
            p[(0, 3)],
            p[(1, 0)],
            p[(1, 1)],
            p[(1, 2)],
            p[(1, 3)],
            p[(2, 0)],
            p[(2, 1)],
            p[(2, 2)],
        ]);
    }
    let mut s = String::new();
    for k in 0..11 {
        let row: Vec<String> = columns.iter().map(|c| format!("{:?}", c[k])).collect();
        let _ = writeln!(s, "{}", row.join(","));
    }
    Ok(s)
}

/// An easyWand/Argus camera profile: intrinsics only, each camera at the origin.
pub(super) fn read_profile(text: &str, path: &Path, notes: &mut Vec<String>) -> Result<Vec<Camera>, CameraFileError> {
    let rows = table(text, path)?;
    let mut cameras = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let field = format!("line {}", i + 1);
        if r.len() != 12 {
            return Err(CameraFileError::new(
                path,
                Some(field),
                format!("{} values; a profile row has 12 (index f width height cx cy aspect k1 k2 p1 p2 k3)", r.len()),
            ));
        }
        let (w, h) = (dimension(r[2], path, &field)?, dimension(r[3], path, &field)?);
        if r[6] <= 0.0 {
            return Err(CameraFileError::new(path, Some(field), format!("aspect ratio {} must be positive", r[6])));
        }
        let distortion = Distortion { k1: r[7], k2: r[8], p1: r[9], p2: r[10], k3: r[11], ..Distortion::default() };
        let model = distortion.smallest_model();
        let interior = Interior {
            fx: r[1],
            fy: r[1] * r[6],
            cx: r[4],
            cy: r[5],
            skew: 0.0,
            distortion_centre: nalgebra::Vector2::zeros(),
            distortion,
            model,
        };
        let exterior = Exterior { rotation: nalgebra::Rotation3::identity(), translation: Vec3::zeros() };
        cameras.push(checked(Camera::new(format!("cam{}", r[0]), w, h, interior, exterior), path, &field)?);
    }
    notes.push("a camera profile holds interiors only: every camera at the origin".into());
    Ok(cameras)
}

pub(super) fn write_profile(cameras: &[Camera], notes: &mut Vec<String>) -> String {
    let mut s = String::new();
    for (c, cam) in cameras.iter().enumerate() {
        let i = &cam.interior;
        let d = i.distortion;
        let _ = writeln!(
            s,
            "{} {:?} {} {} {:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
            c + 1,
            i.fx,
            cam.width,
            cam.height,
            i.cx,
            i.cy,
            i.fy / i.fx,
            d.k1,
            d.k2,
            d.p1,
            d.p2,
            d.k3
        );
    }
    notes.push("a camera profile holds interiors only: the exteriors are not written".into());
    s
}
