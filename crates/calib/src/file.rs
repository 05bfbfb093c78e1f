//! The camera file: JSON, versioned by its `"format"` field, written by the CLI and read by
//! everything else.
//!
//! ```json
//! {
//!   "format": "primas-cameras/1",
//!   "length_unit": "m",
//!   "cameras": [{
//!     "name": "cam0",
//!     "image_size_px": [604, 288],
//!     "focal_length_px": [900.0, 572.0],
//!     "principal_point_px": [302.0, 144.0],
//!     "distortion_model": "radial2",
//!     "distortion": { "k1": -0.05, "k2": 0.01, "p1": 0.0, "p2": 0.0, "k3": 0.0 },
//!     "rotation_vector_rad": [0.1, 0.2, 0.3],
//!     "translation": [0.0, 0.0, 4.0],
//!     "residual_rms_px": 0.1
//!   }]
//! }
//! ```
//!
//! A camera looking through a flat window into water (the multimedia model of
//! [`crate::refraction`]) has a `window` too: `{"normal": [0, 0, -1], "distance": 0.125,
//! "thickness": 0.006, "n_camera": 1.0, "n_window": 1.49, "n_object": 1.33}` (unit normal
//! towards the camera, the object-side surface at `normal·X = distance`, lengths in
//! `length_unit`).
//!
//! The conventions are those of [`crate::camera`] (OpenCV's): `X_cam = R·X + t` with `R`
//! from `rotation_vector_rad`; `translation` is `t` in `length_unit`; distortion
//! coefficients are dimensionless (normalised image coordinates). `residual_rms_px` is
//! optional. Unknown fields are rejected so that typos do not pass silently.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Distortion, DistortionModel, Exterior, Interior};
use crate::refraction::Window;

/// The value of the `"format"` field this version writes and reads.
pub const CAMERA_FILE_FORMAT: &str = "primas-cameras/1";

/// A camera file that could not be read or written: which file, which field, what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}: {}{problem}", path.display(), field.as_ref().map(|f| format!("field `{f}`: ")).unwrap_or_default())]
pub struct CameraFileError {
    /// The file.
    pub path: PathBuf,
    /// The JSON path of the offending field, e.g. `cameras[1].focal_length_px`.
    pub field: Option<String>,
    /// What is wrong with it.
    pub problem: String,
}

impl CameraFileError {
    pub(crate) fn new(path: &Path, field: Option<String>, problem: impl Into<String>) -> Self {
        CameraFileError { path: path.to_path_buf(), field, problem: problem.into() }
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRecord {
    format: String,
    length_unit: String,
    cameras: Vec<CameraRecord>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraRecord {
    name: String,
    image_size_px: [u32; 2],
    focal_length_px: [f64; 2],
    principal_point_px: [f64; 2],
    /// `K[0][1]`; written only when not zero, as almost every camera has none.
    #[serde(default, skip_serializing_if = "is_zero")]
    skew_px: f64,
    /// The normalised `(x′, y′)` the distortion is centred on; written only when not the
    /// principal point (an OpenPTV camera's sensor centre).
    #[serde(default, skip_serializing_if = "is_origin")]
    distortion_centre: [f64; 2],
    distortion_model: DistortionModel,
    distortion: DistortionRecord,
    rotation_vector_rad: [f64; 3],
    translation: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    residual_rms_px: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    window: Option<Window>,
}

#[derive(Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct DistortionRecord {
    #[serde(default)]
    k1: f64,
    #[serde(default)]
    k2: f64,
    #[serde(default)]
    p1: f64,
    #[serde(default)]
    p2: f64,
    #[serde(default)]
    k3: f64,
    /// The rational model's denominator; written only when not zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    k4: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    k5: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    k6: f64,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes a reference
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_origin(v: &[f64; 2]) -> bool {
    *v == [0.0, 0.0]
}

impl CameraRecord {
    fn from_camera(c: &Camera) -> Self {
        let d = c.interior.distortion;
        CameraRecord {
            name: c.name.clone(),
            image_size_px: [c.width, c.height],
            focal_length_px: [c.interior.fx, c.interior.fy],
            principal_point_px: [c.interior.cx, c.interior.cy],
            skew_px: c.interior.skew,
            distortion_centre: c.interior.distortion_centre.into(),
            distortion_model: c.interior.model,
            distortion: DistortionRecord {
                k1: d.k1,
                k2: d.k2,
                p1: d.p1,
                p2: d.p2,
                k3: d.k3,
                k4: d.k4,
                k5: d.k5,
                k6: d.k6,
            },
            rotation_vector_rad: c.exterior.rvec(),
            translation: c.exterior.tvec(),
            residual_rms_px: c.residual_rms_px,
            window: c.window,
        }
    }

    /// Checks the values serde cannot; returns `(field, problem)` on failure.
    fn to_camera(&self, index: usize) -> Result<Camera, (String, String)> {
        let at = |f: &str| format!("cameras[{index}].{f}");
        let finite = |f: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err((at(f), format!("{v:?} is not finite"))) }
        };
        if self.image_size_px.contains(&0) {
            return Err((at("image_size_px"), format!("{:?} must be positive", self.image_size_px)));
        }
        finite("focal_length_px", &self.focal_length_px)?;
        if self.focal_length_px.iter().any(|f| *f <= 0.0) {
            return Err((at("focal_length_px"), format!("{:?} must be positive", self.focal_length_px)));
        }
        finite("principal_point_px", &self.principal_point_px)?;
        finite("skew_px", &[self.skew_px])?;
        finite("distortion_centre", &self.distortion_centre)?;
        let d = &self.distortion;
        finite("distortion", &[d.k1, d.k2, d.p1, d.p2, d.k3, d.k4, d.k5, d.k6])?;
        let fisheye = self.distortion_model == DistortionModel::Fisheye;
        let distortion =
            Distortion { k1: d.k1, k2: d.k2, p1: d.p1, p2: d.p2, k3: d.k3, k4: d.k4, k5: d.k5, k6: d.k6, fisheye };
        if fisheye && (d.p1 != 0.0 || d.p2 != 0.0 || d.k5 != 0.0 || d.k6 != 0.0) {
            return Err((
                at("distortion"),
                "p1, p2, k5 and k6 must be 0 with distortion_model \"fisheye\" (its terms are k1 to k4)".into(),
            ));
        }
        if self.distortion_model == DistortionModel::Radial2 && !distortion.is_radial2() {
            return Err((
                at("distortion"),
                "p1, p2, k3, k4, k5 and k6 must be 0 with distortion_model \"radial2\" (use \"brown-conrady\" or \"rational\")"
                    .into(),
            ));
        }
        if self.distortion_model == DistortionModel::BrownConrady && distortion.is_rational() {
            return Err((
                at("distortion"),
                "k4, k5 and k6 must be 0 with distortion_model \"brown-conrady\" (use \"rational\")".into(),
            ));
        }
        finite("rotation_vector_rad", &self.rotation_vector_rad)?;
        finite("translation", &self.translation)?;
        if let Some(r) = self.residual_rms_px
            && !(r.is_finite() && r >= 0.0)
        {
            return Err((at("residual_rms_px"), format!("{r} must be a non-negative number")));
        }
        let interior = Interior {
            fx: self.focal_length_px[0],
            fy: self.focal_length_px[1],
            cx: self.principal_point_px[0],
            cy: self.principal_point_px[1],
            skew: self.skew_px,
            distortion_centre: self.distortion_centre.into(),
            distortion,
            model: self.distortion_model,
        };
        let exterior = Exterior::from_rvec_tvec(self.rotation_vector_rad, self.translation);
        let mut camera =
            Camera::new(self.name.clone(), self.image_size_px[0], self.image_size_px[1], interior, exterior);
        camera.residual_rms_px = self.residual_rms_px;
        if let Some(w) = &self.window {
            if let Some(problem) = w.problem() {
                return Err((at("window"), problem));
            }
            if w.camera_height(&camera.exterior.centre()) <= 0.0 {
                return Err((
                    at("window"),
                    "the camera is not on the window's camera side (normal points away from it)".into(),
                ));
            }
            camera.window = Some(*w);
        }
        Ok(camera)
    }
}

/// The cameras of a rig as JSON text (the camera file's content).
pub fn cameras_to_json(cameras: &[Camera]) -> String {
    let record = FileRecord {
        format: CAMERA_FILE_FORMAT.into(),
        length_unit: "m".into(),
        cameras: cameras.iter().map(CameraRecord::from_camera).collect(),
    };
    serde_json::to_string_pretty(&record).expect("camera records always serialise")
}

/// Parses a camera file's text; `path` is only used in error messages.
pub fn cameras_from_json(text: &str, path: &Path) -> Result<Vec<Camera>, CameraFileError> {
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| CameraFileError::new(path, None, format!("not valid JSON: {e}")))?;
    match value.get("format") {
        None => {
            return Err(CameraFileError::new(path, Some("format".into()), "missing: not a primas camera file"));
        }
        Some(serde_json::Value::String(f)) if f == CAMERA_FILE_FORMAT => {}
        Some(other) => {
            return Err(CameraFileError::new(
                path,
                Some("format".into()),
                format!("{other} is not supported (this version reads \"{CAMERA_FILE_FORMAT}\")"),
            ));
        }
    }
    let record: FileRecord = serde_path_to_error::deserialize(&value).map_err(|e| {
        let field = e.path().to_string();
        CameraFileError::new(path, Some(field), e.into_inner().to_string())
    })?;
    if record.length_unit != "m" {
        return Err(CameraFileError::new(
            path,
            Some("length_unit".into()),
            format!("\"{}\" is not supported (use \"m\")", record.length_unit),
        ));
    }
    if record.cameras.is_empty() {
        return Err(CameraFileError::new(path, Some("cameras".into()), "the list is empty"));
    }
    record
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| c.to_camera(i).map_err(|(field, problem)| CameraFileError::new(path, Some(field), problem)))
        .collect()
}

/// Reads a camera file.
pub fn load_cameras(path: &Path) -> Result<Vec<Camera>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    cameras_from_json(&text, path)
}

/// Writes a camera file (via a temporary file and a rename, so a crash never leaves half a file).
pub fn save_cameras(path: &Path, cameras: &[Camera]) -> Result<(), CameraFileError> {
    write_atomically(path, &(cameras_to_json(cameras) + "\n"))
}

/// Writes `text` to `path` via a temporary file and a rename.
pub(crate) fn write_atomically(path: &Path, text: &str) -> Result<(), CameraFileError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".part");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|e| CameraFileError::new(path, None, e.to_string()))
}
