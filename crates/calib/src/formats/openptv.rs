//! OpenPTV camera files, both ways: `camN.tif.ori` (exterior, principal point offset and
//! distance, glass vector) beside `camN.tif.addpar` (`k1 k2 k3 p1 p2 scx she`), with the
//! image size, pixel pitch and media from the project's `parameters/ptv.par`.
//!
//! optv 0.3.2 projects (`img_coord`, `metric_to_pixel`) with `c = Dᵀ(X − X₀)` for the stored
//! rotation `D` (from ω, φ, κ), `x = −cc·c₀/c₂`, `y = −cc·c₁/c₂` in mm, then `+ (xh, yh)`,
//! then Brown's terms in mm about the sensor centre, then the affine `x ← scx·(x − sin(she)·y)`,
//! `y ← scx·cos(she)·y`, then `u = x/pix_x + imx/2`, `v = imy/2 − y/pix_y`. In ours that is
//! `R = diag(1, −1, −1)·Dᵀ`, `t = −R·X₀` (in metres), `fx = scx·cc/pix_x`,
//! `fy = scx·cos(she)·cc/pix_y`, `skew = fx·sin(she)`, `cx = imx/2 + scx·(xh − sin(she)·yh)/pix_x`,
//! `cy = imy/2 − scx·cos(she)·yh/pix_y`, `k1 = k1′·cc²`, `k2 = k2′·cc⁴`,
//! `k3 = k3′·cc⁶`, `p1 = −p2′·cc`, `p2 = p1′·cc` — exact when the principal point is at the
//! sensor centre or there is no distortion; otherwise our distortion is about the principal
//! point and the notes give the largest difference over the image. Older liboptv scaled x
//! only by `scx`; the writer keeps `scx = 1`, puts the pixel aspect into `pix_x` and the skew
//! into `she`. With media in `ptv.par` (n1, n2, n3 not all 1) each
//! camera gets the [`Window`] of its glass vector `G` (mm): normal `G/|G|`, the object-side
//! surface at `|G|`, the glass `d` thick on the camera's side of it, as liboptv's
//! `trans_Cam_Point` places it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector2};

use super::openptv_points::OPENPTV_PIXEL_OFFSET;
use super::{checked, dimension, number};
use crate::camera::{Camera, Distortion, Exterior, Interior, Vec3};
use crate::file::CameraFileError;
use crate::refraction::Window;

/// What `ptv.par` says: cameras' calibration images, image size, pixel pitch, media.
struct Control {
    path: PathBuf,
    calibration_images: Vec<String>,
    size: (u32, u32),
    pixel_mm: (f64, f64),
    /// `chfield`: 0 for whole frames; for an interlaced camera's fields, the frame row of
    /// field row 0 (1: the odd lines, OpenPTV's `y = 2·y_field + 1`; 2: the even ones, `2·y_field`).
    field: Field,
    /// n1 (camera side), n2 (glass), n3 (object side), glass thickness (mm).
    media: [f64; 4],
    /// `allCam_flag`: a particle must be seen by every camera.
    all_cameras: bool,
}

/// Which image rows the pixels are of (`ptv.par`'s `chfield`).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Field {
    Frame,
    Odd,
    Even,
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
    let field = match value(7, "chfield")? {
        0.0 => Field::Frame,
        1.0 => Field::Odd,
        2.0 => Field::Even,
        other => {
            return Err(CameraFileError::new(
                path,
                Some(format!("line {} (chfield)", at + 8)),
                format!("{other}: 0 (frames), 1 (odd fields) or 2 (even fields) expected"),
            ));
        }
    };
    let media = [value(8, "n1")?, value(9, "n2")?, value(10, "n3")?, value(11, "d")?];
    let all_cameras = value(1, "allCam_flag")? != 0.0;
    Ok(Control { path: path.to_path_buf(), calibration_images, size, pixel_mm, field, media, all_cameras })
}

/// `ptv.par`'s pixel pitch `(pix_x, pix_y)`, mm, and with `allCam_flag` set its number of
/// cameras (every one must see a particle).
pub(super) fn pitch_and_all_cameras(path: &Path) -> Result<((f64, f64), Option<usize>), CameraFileError> {
    read_control(path).map(|c| (c.pixel_mm, c.all_cameras.then_some(c.calibration_images.len())))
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
    // liboptv's `read_calibration` makes the matrix again from the angles (a hand-edited
    // start often changes only them): so does primas, and says when the stored one differs.
    let mismatch = (d - stored).amax();
    if mismatch > 1e-5 || mismatch.is_nan() {
        notes.push(format!(
            "camera {index}: {}'s rotation matrix differs from its omega, phi, kappa by {mismatch:.1e}: \
             the angles are used, as OpenPTV's read_calibration uses them",
            path.display()
        ));
    }
    if cc.is_nan() || cc <= 0.0 {
        return Err(CameraFileError::new(path, Some("cc".into()), format!("{cc} mm must be positive")));
    }
    let own_addpar = PathBuf::from(path.to_string_lossy().trim_end_matches(".ori").to_string() + ".addpar");
    // Without its own, OpenPTV reads the project's `addpar.raw` (in its working folder, the
    // one holding `parameters/`).
    let fallback = control.path.parent().and_then(Path::parent).map(|project| project.join("addpar.raw"));
    let addpar_path = match fallback {
        Some(raw) if !own_addpar.is_file() && raw.is_file() => {
            notes.push(format!(
                "camera {index}: no {}; {} used, as OpenPTV uses it",
                own_addpar.display(),
                raw.display()
            ));
            raw
        }
        _ => own_addpar,
    };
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
    if she.abs() >= std::f64::consts::FRAC_PI_2 {
        return Err(CameraFileError::new(
            &addpar_path,
            Some("she".into()),
            format!("shear {she} rad folds the image axes onto each other (|she| must be below π/2)"),
        ));
    }
    let (sin_she, cos_she) = she.sin_cos();
    let (px, py) = control.pixel_mm;
    let (w, h) = control.size;
    let distortion = Distortion {
        k1: k1 * cc.powi(2),
        k2: k2 * cc.powi(4),
        k3: k3 * cc.powi(6),
        p1: -p2 * cc,
        p2: p1 * cc,
        ..Distortion::default()
    };
    let model = distortion.smallest_model();
    // optv 0.3.2 (PyPI) scales both axes by scx and shears, after the distortion.
    let fx = scx * cc / px;
    let interior = Interior {
        fx,
        fy: scx * cc * cos_she / py,
        cx: f64::from(w) / 2.0 + scx * (xh - sin_she * yh) / px,
        cy: f64::from(h) / 2.0 - scx * cos_she * yh / py,
        skew: fx * sin_she,
        // OpenPTV distorts about the sensor's centre, (xh, yh) from the principal point.
        distortion_centre: if distortion.is_none() { Vector2::zeros() } else { Vector2::new(-xh / cc, yh / cc) },
        distortion,
        model,
    };
    if (scx - 1.0).abs() > 1e-12 {
        notes.push(format!(
            "camera {index}: scx {scx} scales both axes, as optv 0.3.2 does (older liboptv scaled x only)"
        ));
    }
    // An interlaced camera's fields: OpenPTV maps field row y to frame row 2y + 1 (odd) or 2y
    // (even) before its metric coordinates, so the camera's pixels are the field's: half the
    // rows, half the vertical focal length.
    let (interior, h) = match control.field {
        Field::Frame => (interior, h),
        Field::Odd | Field::Even => {
            let first_row = if control.field == Field::Odd { 1.0 } else { 0.0 };
            notes.push(format!(
                "camera {index}: chfield {} in {}: its pixels are the {} field's rows (OpenPTV's frame row {}), \
                 so the camera is {w}x{} with half the vertical focal length",
                if control.field == Field::Odd { 1 } else { 2 },
                control.path.display(),
                if control.field == Field::Odd { "odd" } else { "even" },
                if control.field == Field::Odd { "2y + 1" } else { "2y" },
                field_rows(h, control.field)
            ));
            (
                Interior { fy: interior.fy / 2.0, cy: (interior.cy - first_row) / 2.0, ..interior },
                field_rows(h, control.field),
            )
        }
    };
    // OpenPTV's pixels count from the first pixel's corner, primas' from its centre.
    let interior =
        Interior { cx: interior.cx - OPENPTV_PIXEL_OFFSET, cy: interior.cy - OPENPTV_PIXEL_OFFSET, ..interior };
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

/// The rows of one field of a frame `h` rows high: the odd lines 1, 3, … or the even 0, 2, ….
fn field_rows(h: u32, field: Field) -> u32 {
    match field {
        Field::Frame => h,
        Field::Odd => h / 2,
        Field::Even => h.div_ceil(2),
    }
}

/// The pixel pitch written to `ptv.par`, mm: OpenPTV's metric values (cc, xh, yh) scale with
/// it, its pixels do not.
const WRITTEN_PITCH_MM: f64 = 0.01;

/// Writes an OpenPTV project's cameras: `path` is its `parameters/ptv.par` (image size, pitch,
/// media), each camera's `cal/<name>.tif.ori` and `.addpar` beside `parameters/`.
pub(super) fn write(path: &Path, cameras: &[Camera], notes: &mut Vec<String>) -> Result<(), CameraFileError> {
    if path.file_name().is_none_or(|n| n != "ptv.par") {
        return Err(CameraFileError::new(path, None, "an OpenPTV project is written as its parameters/ptv.par"));
    }
    let Some(first) = cameras.first() else { return Err(CameraFileError::new(path, None, "no cameras to write")) };
    let (w, h) = (first.width, first.height);
    if let Some(c) = cameras.iter().find(|c| (c.width, c.height) != (w, h)) {
        return Err(CameraFileError::new(
            path,
            None,
            format!("{} is {}x{}, {} is {w}x{h}: ptv.par holds one image size", c.name, c.width, c.height, first.name),
        ));
    }
    let media = |c: &Camera| c.window.map(|w| [w.n_camera, w.n_window, w.n_object, w.thickness]);
    if let Some(c) = cameras.iter().find(|c| media(c) != media(first)) {
        return Err(CameraFileError::new(
            path,
            None,
            format!(
                "{} and {} look through different media: ptv.par holds one set for all cameras",
                first.name, c.name
            ),
        ));
    }
    let project = path.parent().and_then(Path::parent).unwrap_or(Path::new("."));
    let cal = project.join("cal");
    std::fs::create_dir_all(&cal)
        .and_then(|()| std::fs::create_dir_all(path.parent().unwrap_or(Path::new("."))))
        .map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    let (pix_x, pix_y) = pitch(first);
    if let Some(c) = cameras.iter().find(|c| (pitch(c).0 - pix_x).abs() > 1e-12 * pix_x) {
        return Err(CameraFileError::new(
            path,
            None,
            format!(
                "{} and {} differ in fx/fy (pixel aspect): ptv.par holds one pixel size for all cameras",
                first.name, c.name
            ),
        ));
    }
    for c in cameras {
        let sensor_centre = c.interior.distorted_normalised(
            &Vector2::new(f64::from(w) / 2.0, f64::from(h) / 2.0).add_scalar(-OPENPTV_PIXEL_OFFSET),
        );
        let apart = super::recentred_distortion_px(c, sensor_centre);
        if apart > 1e-9 {
            notes.push(format!(
                "{}: OpenPTV distorts about the sensor centre, this camera about another point: \
                 the written camera differs by up to {apart:.2} px over the image",
                c.name
            ));
        }
    }
    let [n1, n2, n3, d] = media(first).unwrap_or([1.0, 1.0, 1.0, 0.0]);
    let mut par = format!("{}\n", cameras.len());
    let names: Vec<String> = (1..=cameras.len()).map(|i| format!("cam{i}")).collect();
    for name in &names {
        let _ = write!(par, "img/{name}.\ncal/{name}.tif\n");
    }
    let _ = write!(par, "1\n0\n1\n{w}\n{h}\n{pix_x}\n{pix_y}\n0\n{n1}\n{n2}\n{n3}\n{}\n", d * 1000.0);
    for (camera, name) in cameras.iter().zip(&names) {
        let (ori, addpar) = camera_files(camera, path)?;
        let base = cal.join(format!("{name}.tif"));
        crate::file::write_atomically(&PathBuf::from(format!("{}.ori", base.display())), &ori)?;
        crate::file::write_atomically(&PathBuf::from(format!("{}.addpar", base.display())), &addpar)?;
    }
    crate::file::write_atomically(path, &par)?;
    notes.push(format!(
        "pixel pitch {WRITTEN_PITCH_MM} mm written to ptv.par (OpenPTV's mm values scale with it); cameras as cal/cam1.tif.ori …"
    ));
    Ok(())
}

/// The pixel pitch `(pix_x, pix_y)` written for a camera: [`WRITTEN_PITCH_MM`] in y, and in x
/// what gives its `fx` with the same `cc` (`fy = cos(she)·cc/pix_y`).
fn pitch(camera: &Camera) -> (f64, f64) {
    let i = &camera.interior;
    (WRITTEN_PITCH_MM * i.fy / (i.fx * shear(i).1), WRITTEN_PITCH_MM)
}

/// `(sin(she), cos(she))` of OpenPTV's shear for a camera's skew: `skew = fx·sin(she)`.
fn shear(interior: &Interior) -> (f64, f64) {
    let sin = interior.skew / interior.fx;
    (sin, (1.0 - sin * sin).sqrt())
}

/// One camera's `.ori` and `.addpar` text (see the module docs for the mapping).
fn camera_files(camera: &Camera, path: &Path) -> Result<(String, String), CameraFileError> {
    let i = &camera.interior;
    let (px, py) = pitch(camera);
    let (sin_she, cos_she) = shear(i);
    if sin_she.is_nan() || sin_she.abs() >= 1.0 {
        return Err(CameraFileError::new(
            path,
            Some(format!("{} skew", camera.name)),
            format!("{} px is not below fx = {} px: no OpenPTV shear gives it", i.skew, i.fx),
        ));
    }
    let cc = i.fy * py / cos_she;
    // The principal point in OpenPTV's pixels, counted from the first pixel's corner.
    let (cx, cy) = (i.cx + OPENPTV_PIXEL_OFFSET, i.cy + OPENPTV_PIXEL_OFFSET);
    let yh = (f64::from(camera.height) / 2.0 - cy) * py / cos_she;
    let xh = (cx - f64::from(camera.width) / 2.0) * px + sin_she * yh;
    let dist = i.distortion;
    let (k1, k2, k3) = (dist.k1 / cc.powi(2), dist.k2 / cc.powi(4), dist.k3 / cc.powi(6));
    let (p1, p2) = (dist.p2 / cc, -dist.p1 / cc);
    // D = Rᵀ·diag(1, −1, −1), and ω, φ, κ of liboptv's rotation_matrix.
    let d = camera.exterior.rotation.matrix().transpose() * Matrix3::from_diagonal(&Vec3::new(1.0, -1.0, -1.0));
    let phi = d[(0, 2)].clamp(-1.0, 1.0).asin();
    let (omega, kappa) = ((-d[(1, 2)]).atan2(d[(2, 2)]), (-d[(0, 1)]).atan2(d[(0, 0)]));
    let x0 = camera.exterior.centre() * 1000.0;
    let glass = match camera.window {
        Some(w) if w.distance > 0.0 => w.normal() * w.distance * 1000.0,
        Some(w) => {
            return Err(CameraFileError::new(
                path,
                Some(format!("{} window", camera.name)),
                format!(
                    "its object-side surface is at {} m along the normal: OpenPTV's glass vector needs the world origin on the object side",
                    w.distance
                ),
            ));
        }
        // Straight rays: any glass vector (the media are all 1); liboptv divides by its length.
        None => Vec3::new(0.0, 0.0, 1.0),
    };
    let mut ori = format!("{:.12} {:.12} {:.12}\n    {:.15} {:.15} {:.15}\n\n", x0.x, x0.y, x0.z, omega, phi, kappa);
    for r in 0..3 {
        let _ = writeln!(ori, "    {:.15} {:.15} {:.15}", d[(r, 0)], d[(r, 1)], d[(r, 2)]);
    }
    let _ =
        write!(ori, "\n    {xh:.15} {yh:.15}\n    {cc:.15}\n\n    {:.15} {:.15} {:.15}\n", glass.x, glass.y, glass.z);
    // scx stays 1 (liboptv versions differ on what it scales): fx ≠ fy goes into pix_x.
    let she = sin_she.asin();
    let addpar = if she == 0.0 {
        format!("{k1:.16e} {k2:.16e} {k3:.16e} {p1:.16e} {p2:.16e} 1 0\n")
    } else {
        format!("{k1:.16e} {k2:.16e} {k3:.16e} {p1:.16e} {p2:.16e} 1 {she:.16e}\n")
    };
    Ok((ori, addpar))
}
