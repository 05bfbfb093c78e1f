//! OpenPTV camera files, read only: `camN.tif.ori` (exterior, principal point offset and
//! distance, glass vector) beside `camN.tif.addpar` (`k1 k2 k3 p1 p2 scx she`), with the
//! image size, pixel pitch and media from the project's `parameters/ptv.par`.
//!
//! liboptv projects (`img_coord`, `metric_to_pixel`) with `c = Dᵀ(X − X₀)` for the stored
//! rotation `D` (from ω, φ, κ), `x = −cc·c₀/c₂`, `y = −cc·c₁/c₂` in mm, then Brown's terms
//! and the affine scale in mm, then `+ (xh, yh)`, then `u = x/pix_x + imx/2`,
//! `v = imy/2 − y/pix_y`. In ours that is `R = diag(1, −1, −1)·Dᵀ`, `t = −R·X₀` (in metres),
//! `fx = scx·cc/pix_x`, `fy = cc/pix_y`, `cx = imx/2 + xh/pix_x`, `cy = imy/2 − yh/pix_y`,
//! `k1 = k1′·cc²`, `k2 = k2′·cc⁴`, `k3 = k3′·cc⁶`, `p1 = −p2′·cc`, `p2 = p1′·cc`.
//! Shear is not modelled (an error when not 0). With media in `ptv.par` (n1, n2, n3 not all 1)
//! each camera gets the [`Window`] of its glass vector `G` (mm): normal `G/|G|`, the
//! object-side surface at `|G|`, the glass `d` thick on the camera's side of it, as liboptv's
//! `trans_Cam_Point` places it.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;

use super::{checked, dimension, number};
use crate::camera::{Camera, Distortion, DistortionModel, Exterior, Interior, Vec3};
use crate::file::CameraFileError;
use crate::refraction::Window;

/// What `ptv.par` says: cameras' calibration images, image size, pixel pitch, media.
struct Control {
    path: PathBuf,
    calibration_images: Vec<String>,
    size: (u32, u32),
    pixel_mm: (f64, f64),
    /// n1 (camera side), n2 (glass), n3 (object side), glass thickness (mm).
    media: [f64; 4],
}

fn read_control(path: &Path) -> Result<Control, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    let lines: Vec<&str> = text.lines().map(str::trim).collect();
    let line = |i: usize, what: &str| {
        lines
            .get(i)
            .copied()
            .ok_or_else(|| CameraFileError::new(path, Some(format!("line {} ({what})", i + 1)), "missing"))
    };
    let n = number(line(0, "number of cameras")?, path, "line 1 (number of cameras)")?;
    let n = dimension(n, path, "line 1 (number of cameras)")? as usize;
    let calibration_images =
        (0..n).map(|c| line(2 + 2 * c, "calibration image").map(str::to_string)).collect::<Result<_, _>>()?;
    let at = 1 + 2 * n; // hp flag, allcam flag, tiff flag, imx, imy, pix_x, pix_y, chfield, n1, n2, n3, d
    let value = |k: usize, what: &str| -> Result<f64, CameraFileError> {
        number(line(at + k, what)?, path, &format!("line {} ({what})", at + k + 1))
    };
    let size = (
        dimension(value(3, "imx")?, path, &format!("line {} (imx)", at + 4))?,
        dimension(value(4, "imy")?, path, &format!("line {} (imy)", at + 5))?,
    );
    let pixel_mm = (value(5, "pix_x")?, value(6, "pix_y")?);
    if !(pixel_mm.0 > 0.0 && pixel_mm.1 > 0.0) {
        return Err(CameraFileError::new(path, Some(format!("line {} (pix_x, pix_y)", at + 6)), "must be positive"));
    }
    let media = [value(8, "n1")?, value(9, "n2")?, value(10, "n3")?, value(11, "d")?];
    Ok(Control { path: path.to_path_buf(), calibration_images, size, pixel_mm, media })
}

/// `ptv.par` for an `.ori`: the project's `parameters/` next to the `.ori`'s folder, or beside it.
fn find_control(ori: &Path) -> Option<PathBuf> {
    let dir = ori.parent()?;
    [dir.join("../parameters/ptv.par"), dir.join("parameters/ptv.par"), dir.join("ptv.par")]
        .into_iter()
        .find(|p| p.is_file())
}

pub(super) fn read(path: &Path, text: &str, notes: &mut Vec<String>) -> Result<Vec<Camera>, CameraFileError> {
    let is_control = path.file_name().is_some_and(|n| n == "ptv.par");
    if is_control {
        // Every camera of the project: its calibration images' `.ori`, relative to the
        // project folder (the parent of `parameters/`).
        let control = read_control(path)?;
        let project = path.parent().and_then(Path::parent).unwrap_or(Path::new("."));
        let mut cameras = Vec::new();
        for (i, image) in control.calibration_images.iter().enumerate() {
            let ori = project.join(format!("{image}.ori"));
            let text = std::fs::read_to_string(&ori).map_err(|e| CameraFileError::new(&ori, None, e.to_string()))?;
            cameras.push(one_camera(&ori, &text, &control, i, notes)?);
        }
        media_note(&control, notes);
        return Ok(cameras);
    }
    let control_path = find_control(path).ok_or_else(|| {
        CameraFileError::new(
            path,
            None,
            "the image size and pixel pitch are in the project's parameters/ptv.par, which is not beside it or in ../parameters",
        )
    })?;
    let control = read_control(&control_path)?;
    let name = path.file_name().map(|n| n.to_string_lossy().trim_end_matches(".ori").to_string()).unwrap_or_default();
    let index = control.calibration_images.iter().position(|i| i.ends_with(&name)).unwrap_or(0);
    let camera = one_camera(path, text, &control, index, notes)?;
    media_note(&control, notes);
    Ok(vec![camera])
}

fn media_note(control: &Control, notes: &mut Vec<String>) {
    let [n1, n2, n3, d] = control.media;
    if has_media(control) {
        notes.push(format!(
            "the cameras look through a window (n1 {n1}, glass n2 {n2} of {d} mm, n3 {n3}): the multimedia model is on"
        ));
    }
}

fn has_media(control: &Control) -> bool {
    control.media[..3].iter().any(|n| (n - 1.0).abs() > 1e-12)
}

fn one_camera(
    path: &Path,
    text: &str,
    control: &Control,
    index: usize,
    notes: &mut Vec<String>,
) -> Result<Camera, CameraFileError> {
    let values: Vec<&str> = text.split_whitespace().collect();
    let v = |k: usize, what: &str| -> Result<f64, CameraFileError> {
        let t = values.get(k).ok_or_else(|| CameraFileError::new(path, Some(what.to_string()), "missing"))?;
        number(t, path, what)
    };
    let x0 = Vec3::new(v(0, "X0")?, v(1, "Y0")?, v(2, "Z0")?);
    let (omega, phi, kappa) = (v(3, "omega")?, v(4, "phi")?, v(5, "kappa")?);
    let mut stored = Matrix3::zeros();
    for k in 0..9 {
        stored[(k / 3, k % 3)] = v(6 + k, "rotation matrix")?;
    }
    let (xh, yh, cc) = (v(15, "xh")?, v(16, "yh")?, v(17, "cc")?);
    let glass =
        if values.len() >= 21 { Some(Vec3::new(v(18, "glass")?, v(19, "glass")?, v(20, "glass")?)) } else { None };
    // liboptv's rotation_matrix(ω, φ, κ).
    let (so, co, sp, cp, sk, ck) = (omega.sin(), omega.cos(), phi.sin(), phi.cos(), kappa.sin(), kappa.cos());
    let d = Matrix3::new(
        cp * ck,
        -cp * sk,
        sp,
        co * sk + so * sp * ck,
        co * ck - so * sp * sk,
        -so * cp,
        so * sk - co * sp * ck,
        so * ck + co * sp * sk,
        co * cp,
    );
    let mismatch = (d - stored).amax();
    if mismatch > 1e-5 {
        return Err(CameraFileError::new(
            path,
            Some("rotation matrix".into()),
            format!("disagrees with omega, phi, kappa by {mismatch:.1e}"),
        ));
    }
    if cc.is_nan() || cc <= 0.0 {
        return Err(CameraFileError::new(path, Some("cc".into()), format!("{cc} mm must be positive")));
    }
    let addpar_path = PathBuf::from(path.to_string_lossy().trim_end_matches(".ori").to_string() + ".addpar");
    let added = if let Ok(t) = std::fs::read_to_string(&addpar_path) {
        let a: Vec<f64> = t
            .split_whitespace()
            .enumerate()
            .map(|(k, s)| number(s, &addpar_path, &format!("value {}", k + 1)))
            .collect::<Result<_, _>>()?;
        if a.len() < 7 {
            return Err(CameraFileError::new(
                &addpar_path,
                None,
                format!("{} values, 7 expected (k1 k2 k3 p1 p2 scx she)", a.len()),
            ));
        }
        a
    } else {
        notes.push(format!("camera {index}: no {} (no distortion, scale 1 assumed)", addpar_path.display()));
        vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    };
    let [k1, k2, k3, p1, p2, scx, she] = [added[0], added[1], added[2], added[3], added[4], added[5], added[6]];
    if she.abs() > 1e-12 {
        return Err(CameraFileError::new(&addpar_path, Some("she".into()), format!("shear {she} is not supported")));
    }
    let (px, py) = control.pixel_mm;
    let (w, h) = control.size;
    let distortion =
        Distortion { k1: k1 * cc.powi(2), k2: k2 * cc.powi(4), k3: k3 * cc.powi(6), p1: -p2 * cc, p2: p1 * cc };
    let model = if distortion.is_radial2() { DistortionModel::Radial2 } else { DistortionModel::BrownConrady };
    let interior = Interior {
        fx: scx * cc / px,
        fy: cc / py,
        cx: f64::from(w) / 2.0 + xh / px,
        cy: f64::from(h) / 2.0 - yh / py,
        distortion,
        model,
    };
    let r = Matrix3::from_diagonal(&Vec3::new(1.0, -1.0, -1.0)) * d.transpose();
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(r);
    let name = path
        .file_name()
        .map_or_else(|| format!("cam{index}"), |n| n.to_string_lossy().trim_end_matches(".ori").to_string());
    let mut camera = Camera::new(name, w, h, interior, Exterior::from_centre(x0 / 1000.0, rotation));
    if has_media(control) {
        let [n1, n2, n3, d] = control.media;
        let glass = glass.ok_or_else(|| {
            CameraFileError::new(
                path,
                Some("glass vector".into()),
                "missing, and ptv.par has media (n1, n2, n3 not all 1)",
            )
        })?;
        let window = Window::from_glass_vector(glass / 1000.0, d / 1000.0, n1, n2, n3)
            .ok_or_else(|| CameraFileError::new(path, Some("glass vector".into()), "must not be zero with media"))?;
        if let Some(problem) = window.problem() {
            return Err(CameraFileError::new(&control.path, Some("media (n1, n2, n3, d)".into()), problem));
        }
        if window.camera_height(&camera.exterior.centre()) <= 0.0 {
            return Err(CameraFileError::new(
                path,
                Some("glass vector".into()),
                format!("({}, {}, {}) mm puts the camera behind its own window", glass.x, glass.y, glass.z),
            ));
        }
        camera.window = Some(window);
    }
    checked(camera, path, "cc")
}
