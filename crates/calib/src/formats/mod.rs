//! Other tools' camera files, both ways where the format allows: one converter per format,
//! all reached through [`read_cameras`] and [`write_cameras`].
//!
//! | format | read | write | conventions converted |
//! |---|---|---|---|
//! | [`CameraFormat::Primas`] (`.json`) | yes | yes | ours ([`crate::file`]) |
//! | [`CameraFormat::OpencvYaml`], [`CameraFormat::OpencvXml`] (`cv2.FileStorage`) | yes | yes | none: OpenCV's are ours |
//! | [`CameraFormat::Anipose`] (`calibration.toml`: anipose, aniposelib, Pose2Sim) | yes | yes | none; lengths as written (metres here) |
//! | [`CameraFormat::Qualisys`] (`.qca`, QTM's XML export) | yes | yes | QTM camera looks along −Z with +Y up; mm → m; sub-pixel units ÷ 64 |
//! | [`CameraFormat::OpenPtv`] (`.ori` + `.addpar` + `ptv.par`) | yes | yes | mm → m and → pixels; −Z camera; Brown terms in mm; the glass vector and media as the camera's window |
//! | [`CameraFormat::Dlt`] (`*_dltCoefs.csv`: easyWand, DLTdv, Argus) | yes | yes | DLTdv pixels (1-based, y up); no distortion |
//! | [`CameraFormat::EasywandProfile`] (easyWand/Argus camera profile) | yes | yes | interiors only |
//!
//! A read returns notes: everything the file holds that primas does not model (refraction,
//! residuals in other units) or had to assume. Nothing is assumed without a note.

use std::path::Path;

use nalgebra::Vector2;

use crate::camera::{Camera, Interior};
use crate::file::CameraFileError;

mod anipose;
mod dlt;
mod opencv;
mod openptv;
pub mod openptv_calibration;
pub mod openptv_parameters;
pub mod openptv_points;
mod qualisys;

/// A camera file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraFormat {
    /// The primas camera file (JSON).
    Primas,
    /// OpenCV `FileStorage` YAML (`%YAML:1.0`, `!!opencv-matrix`).
    OpencvYaml,
    /// OpenCV `FileStorage` XML (`<opencv_storage>`).
    OpencvXml,
    /// anipose / aniposelib / Pose2Sim `calibration.toml`.
    Anipose,
    /// Qualisys QTM calibration export (`.qca`, `.qca.txt`).
    Qualisys,
    /// OpenPTV `.ori` + `.addpar`, with `ptv.par` for pixel size, image size and media (written
    /// as a project's `parameters/ptv.par` with `cal/camN.tif.ori`).
    OpenPtv,
    /// DLT-11 coefficients (`*_dltCoefs.csv`) of easyWand, DLTdv and Argus; reading needs the
    /// image sizes ([`ImportOptions`]).
    Dlt,
    /// An easyWand/Argus camera profile: `index f width height cx cy aspect k1 k2 p1 p2 k3`
    /// per camera (interiors only).
    EasywandProfile,
}

/// What a reader needs that some formats do not hold.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ImportOptions {
    /// Image sizes (width, height) in pixels: one for all cameras, or one per camera. DLT
    /// coefficients need them (DLTdv counts rows from the bottom).
    pub image_sizes: Vec<(u32, u32)>,
}

impl ImportOptions {
    /// The size of each of `n` cameras, when given for all or for each.
    fn sizes_for(&self, n: usize) -> Option<Vec<(u32, u32)>> {
        match self.image_sizes.len() {
            1 => Some(vec![self.image_sizes[0]; n]),
            k if k == n && n > 0 => Some(self.image_sizes.clone()),
            _ => None,
        }
    }
}

impl CameraFormat {
    /// Every format, in the order of the documentation.
    pub const ALL: [CameraFormat; 8] = [
        CameraFormat::Primas,
        CameraFormat::OpencvYaml,
        CameraFormat::OpencvXml,
        CameraFormat::Anipose,
        CameraFormat::Qualisys,
        CameraFormat::OpenPtv,
        CameraFormat::Dlt,
        CameraFormat::EasywandProfile,
    ];

    /// The name users type (`--to opencv-yaml`, `format="anipose"`).
    pub fn name(self) -> &'static str {
        match self {
            CameraFormat::Primas => "primas",
            CameraFormat::OpencvYaml => "opencv-yaml",
            CameraFormat::OpencvXml => "opencv-xml",
            CameraFormat::Anipose => "anipose",
            CameraFormat::Qualisys => "qualisys",
            CameraFormat::OpenPtv => "openptv",
            CameraFormat::Dlt => "dlt",
            CameraFormat::EasywandProfile => "easywand-profile",
        }
    }

    /// The format of a name from [`CameraFormat::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == name)
    }

    /// The format of a file, from its name and, where the name does not tell, its content.
    #[allow(clippy::case_sensitive_file_extension_comparisons, reason = "the name is lower-cased first")]
    pub fn guess(path: &Path, text: &str) -> Option<Self> {
        let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
        let head = text.trim_start();
        if name.ends_with(".qca")
            || name.ends_with(".qca.txt")
            || (head.starts_with("<?xml") && text.contains("<cameras>"))
        {
            return Some(CameraFormat::Qualisys);
        }
        if name.ends_with(".ori") || name == "ptv.par" {
            return Some(CameraFormat::OpenPtv);
        }
        if name.ends_with("dltcoefs.csv")
            || (name.ends_with(".csv") && text.lines().filter(|l| !l.trim().is_empty()).count() == 11)
        {
            return Some(CameraFormat::Dlt);
        }
        if name.contains("profile") && name.ends_with(".txt") {
            return Some(CameraFormat::EasywandProfile);
        }
        if head.starts_with("%YAML") || name.ends_with(".yml") || name.ends_with(".yaml") {
            return Some(CameraFormat::OpencvYaml);
        }
        if text.contains("<opencv_storage>") || name.ends_with(".xml") {
            return Some(CameraFormat::OpencvXml);
        }
        if name.ends_with(".toml") || text.contains("[cam_") {
            return Some(CameraFormat::Anipose);
        }
        if name.ends_with(".json") || text.contains("\"format\"") {
            return Some(CameraFormat::Primas);
        }
        None
    }
}

impl std::fmt::Display for CameraFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Cameras read from another tool's file, with what the reader could not carry over.
#[derive(Clone, Debug, PartialEq)]
pub struct Imported {
    /// The cameras, in the file's order.
    pub cameras: Vec<Camera>,
    /// The format the file was read as.
    pub format: CameraFormat,
    /// What the file holds that primas does not model, and what had to be assumed.
    pub notes: Vec<String>,
}

/// Reads cameras from a file of any supported format; `format: None` guesses it from the
/// name and content ([`CameraFormat::guess`]).
pub fn read_cameras(path: &Path, format: Option<CameraFormat>) -> Result<Imported, CameraFileError> {
    read_cameras_with(path, format, &ImportOptions::default())
}

/// [`read_cameras`] with what some formats do not hold (image sizes for DLT).
pub fn read_cameras_with(
    path: &Path,
    format: Option<CameraFormat>,
    options: &ImportOptions,
) -> Result<Imported, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    read_cameras_text(path, &text, format, options)
}

/// [`read_cameras_with`] on a file's text already read; `path` names it in errors (and
/// OpenPTV's project files are found beside it).
pub fn read_cameras_text(
    path: &Path,
    text: &str,
    format: Option<CameraFormat>,
    options: &ImportOptions,
) -> Result<Imported, CameraFileError> {
    let text = text.to_string();
    let format = match format {
        Some(f) => f,
        None => CameraFormat::guess(path, &text).ok_or_else(|| {
            CameraFileError::new(
                path,
                None,
                format!(
                    "cannot tell the format from the name or content; name it (one of {})",
                    CameraFormat::ALL.map(CameraFormat::name).join(", ")
                ),
            )
        })?,
    };
    let mut notes = Vec::new();
    let cameras = match format {
        CameraFormat::Primas => crate::file::cameras_from_json(&text, path)?,
        CameraFormat::OpencvYaml => opencv::cameras(&opencv::parse_yaml(&text, path)?, path, &mut notes)?,
        CameraFormat::OpencvXml => opencv::cameras(&opencv::parse_xml(&text, path)?, path, &mut notes)?,
        CameraFormat::Anipose => anipose::read(&text, path, &mut notes)?,
        CameraFormat::Qualisys => qualisys::read(&text, path, &mut notes)?,
        CameraFormat::OpenPtv => openptv::read(path, &text, &mut notes)?,
        CameraFormat::Dlt => dlt::read(&text, path, options, &mut notes)?,
        CameraFormat::EasywandProfile => dlt::read_profile(&text, path, &mut notes)?,
    };
    if cameras.is_empty() {
        return Err(CameraFileError::new(path, None, format!("no cameras found in this {format} file")));
    }
    Ok(Imported { cameras, format, notes })
}

/// Writes cameras in `format`; returns notes on what the format cannot hold.
pub fn write_cameras(path: &Path, cameras: &[Camera], format: CameraFormat) -> Result<Vec<String>, CameraFileError> {
    if !matches!(format, CameraFormat::Primas | CameraFormat::Anipose)
        && let Some(c) = cameras.iter().find(|c| c.interior.distortion.fisheye)
    {
        return Err(CameraFileError::new(
            path,
            None,
            format!(
                "{} uses OpenCV's fisheye model, which {format} cannot hold (primas and anipose files can)",
                c.name
            ),
        ));
    }
    let mut notes = Vec::new();
    let text = match format {
        CameraFormat::Primas => crate::file::cameras_to_json(cameras) + "\n",
        CameraFormat::OpencvYaml => opencv::write_yaml(cameras),
        CameraFormat::OpencvXml => opencv::write_xml(cameras),
        CameraFormat::Anipose => anipose::write(cameras),
        CameraFormat::Dlt => dlt::write(cameras, path, &mut notes)?,
        CameraFormat::EasywandProfile => dlt::write_profile(cameras, &mut notes),
        CameraFormat::OpenPtv => {
            openptv::write(path, cameras, &mut notes)?;
            return Ok(notes);
        }
        CameraFormat::Qualisys => qualisys::write(cameras, &mut notes),
    };
    let refracting: Vec<&str> = cameras.iter().filter(|c| c.window.is_some()).map(|c| c.name.as_str()).collect();
    if !refracting.is_empty() && format != CameraFormat::Primas {
        notes.push(format!(
            "{} look through a refractive window, which {format} cannot hold: its rays will be straight and wrong",
            refracting.join(", ")
        ));
    }
    let rational: Vec<&str> =
        cameras.iter().filter(|c| c.interior.distortion.is_rational()).map(|c| c.name.as_str()).collect();
    if !rational.is_empty()
        && !matches!(
            format,
            CameraFormat::Primas
                | CameraFormat::OpencvYaml
                | CameraFormat::OpencvXml
                | CameraFormat::Anipose
                | CameraFormat::Dlt
        )
    {
        notes.push(format!(
            "{} use OpenCV's rational distortion (k4, k5, k6), which {format} cannot hold: dropped, so their \
             projections change",
            rational.join(", ")
        ));
    }
    let skewed: Vec<&str> = cameras.iter().filter(|c| c.interior.skew != 0.0).map(|c| c.name.as_str()).collect();
    if !skewed.is_empty() {
        match format {
            CameraFormat::OpencvYaml | CameraFormat::OpencvXml | CameraFormat::Anipose => notes.push(format!(
                "{} have a skew, written as K[0][1]: OpenCV's projectPoints and undistortPoints ignore it",
                skewed.join(", ")
            )),
            CameraFormat::EasywandProfile => {
                notes.push(format!("{} have a skew, which a camera profile cannot hold: dropped", skewed.join(", ")));
            }
            _ => {}
        }
    }
    if !matches!(format, CameraFormat::Primas | CameraFormat::OpenPtv | CameraFormat::Dlt) {
        for c in cameras {
            let apart = recentred_distortion_px(c, Vector2::zeros());
            if apart > 0.0 {
                notes.push(format!(
                    "{}: its distortion is centred off the principal point, which {format} cannot hold: written \
                     centred on it, moving points by up to {apart:.2} px over the image",
                    c.name
                ));
            }
        }
    }
    if cameras.iter().any(|c| c.residual_rms_px.is_some()) && format != CameraFormat::Primas {
        notes.push(format!("the per-camera residuals are not kept: {format} has no field for them"));
    }
    crate::file::write_atomically(path, &text)?;
    Ok(notes)
}

/// The largest pixel distance, over a grid across the image, between `camera` and the same
/// camera with its distortion centred on `centre` (normalised): what a format that centres
/// the distortion elsewhere moves points by. Zero without distortion.
fn recentred_distortion_px(camera: &Camera, centre: Vector2<f64>) -> f64 {
    let i = &camera.interior;
    if i.distortion.is_none() || i.distortion_centre == centre {
        return 0.0;
    }
    let moved = Interior { distortion_centre: centre, ..*i };
    let mut worst: f64 = 0.0;
    for gy in 0..=8 {
        for gx in 0..=8 {
            let corner =
                Vector2::new(f64::from(camera.width) * f64::from(gx), f64::from(camera.height) * f64::from(gy));
            let n = i.distorted_normalised(&(corner / 8.0));
            worst = worst.max((i.pixel(&i.distort(&n).0) - moved.pixel(&moved.distort(&n).0)).norm());
        }
    }
    worst
}

/// Parses a number, naming the field when it is not one.
fn number(text: &str, path: &Path, field: &str) -> Result<f64, CameraFileError> {
    number_named_by(text, path, || field.to_string())
}

/// [`number`] with the field's name made only for an error: files of thousands of rows
/// (OpenPTV's targets) spent most of their reading formatting names no one read.
fn number_named_by(text: &str, path: &Path, field: impl FnOnce() -> String) -> Result<f64, CameraFileError> {
    let t = text.trim();
    // OpenCV writes "0." and ".5"; Rust reads both, but not a trailing "e".
    t.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| CameraFileError::new(path, Some(field()), format!("{t:?} is not a finite number")))
}

/// A positive image dimension.
fn dimension(value: f64, path: &Path, field: &str) -> Result<u32, CameraFileError> {
    if value >= 1.0 && value <= f64::from(u32::MAX) && value.fract() == 0.0 {
        Ok(value as u32)
    } else {
        Err(CameraFileError::new(
            path,
            Some(field.to_string()),
            format!("{value} is not a positive whole number of pixels"),
        ))
    }
}

/// An XML document whose root element is `<root>`.
fn xml_document<'a>(text: &'a str, path: &Path, root: &str) -> Result<roxmltree::Document<'a>, CameraFileError> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| CameraFileError::new(path, None, format!("not valid XML: {e}")))?;
    let name = doc.root_element().tag_name().name();
    if name != root {
        return Err(CameraFileError::new(path, None, format!("the root element is <{name}>, not <{root}>")));
    }
    Ok(doc)
}

/// Checks what every reader must: positive focal lengths.
fn checked(camera: Camera, path: &Path, field: &str) -> Result<Camera, CameraFileError> {
    let i = &camera.interior;
    if !(i.fx > 0.0 && i.fy > 0.0) {
        return Err(CameraFileError::new(
            path,
            Some(field.to_string()),
            format!("focal lengths {} and {} px must be positive", i.fx, i.fy),
        ));
    }
    Ok(camera)
}

/// The rotation of a stored matrix, which must be one to the digits a file keeps; the
/// nearest exact rotation is used.
fn rotation(m: &nalgebra::Matrix3<f64>, path: &Path, field: &str) -> Result<nalgebra::Rotation3<f64>, CameraFileError> {
    let orthogonality = (m * m.transpose() - nalgebra::Matrix3::identity()).amax();
    if orthogonality.is_nan() || orthogonality > 1e-5 || m.determinant() < 0.0 {
        return Err(CameraFileError::new(
            path,
            Some(field.to_string()),
            format!("not a rotation matrix (|RRᵀ − I| = {orthogonality:.1e}, det {:.3})", m.determinant()),
        ));
    }
    Ok(nalgebra::Rotation3::from_matrix_eps(m, 1e-15, 100, nalgebra::Rotation3::from_matrix_unchecked(*m)))
}

#[cfg(test)]
mod tests;
