//! An OpenPTV calibration project as its calibration reads it: `parameters/cal_ori.par` (the
//! body's file, each camera's calibration image and `.ori`), `parameters/man_ori.par` (the
//! four body points clicked in each camera, 1-based), `man_ori.dat` beside `parameters/`
//! (their pixels, four lines a camera), `parameters/orient.par` (which parameters the
//! orientation refines) and `parameters/ptv.par` (the cameras' image size, pitch and media).
//!
//! The body file has one point a line, `id X Y Z` in mm. `orient.par` has one flag a line:
//! `useflag ccflag xhflag yhflag k1flag k2flag k3flag p1flag p2flag scxflag sheflag
//! interfflag`, as liboptv's `read_orient_par` reads it.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;

use super::number;
use super::openptv_parameters::parameters_folder;
use crate::camera::{Camera, INTERIOR_LEN, Vec3};
use crate::file::CameraFileError;

/// What OpenPTV's orientation refines (`orient.par`), as primas' interior parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct OrientFlags {
    /// Interior parameters held, indexed like [`crate::camera::INTERIOR_NAMES`].
    pub fixed_interior: [bool; INTERIOR_LEN],
    /// `interfflag`: the window's position along its normal.
    pub refine_window: bool,
    /// What of the file has no counterpart (`useflag`, `scx`, `she`).
    pub notes: Vec<&'static str>,
}

/// One camera of the project: its calibration image's detections and its clicked points.
#[derive(Clone, Debug)]
pub struct CalibrationView {
    /// The camera as `ptv.par` and its `.ori` give it: the interior (cc, xh, yh and the
    /// `.addpar`), the window; its exterior is the `.ori`'s, which the clicked points replace.
    pub camera: Camera,
    /// The calibration image, as `cal_ori.par` names it (relative to the project).
    pub image: PathBuf,
    /// The body points clicked in it (indices into [`CalibrationProject::body`]) and their pixels.
    pub clicked: Vec<(usize, Vector2<f64>)>,
}

/// An OpenPTV calibration project (see the [module](self) docs).
#[derive(Clone, Debug)]
pub struct CalibrationProject {
    /// The project folder (the one holding `parameters/`).
    pub folder: PathBuf,
    /// The calibration body's points, metres, in the file's order.
    pub body: Vec<Vec3>,
    /// Their ids in the file.
    pub body_ids: Vec<i64>,
    /// Each camera's view of the body.
    pub views: Vec<CalibrationView>,
    /// What the orientation refines.
    pub orient: OrientFlags,
    /// What was read, and how.
    pub notes: Vec<String>,
}

/// Non-empty lines of a file, trimmed, with their line numbers.
fn lines(path: &Path) -> Result<Vec<(usize, String)>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    Ok(text.lines().enumerate().map(|(i, l)| (i + 1, l.trim().to_string())).filter(|(_, l)| !l.is_empty()).collect())
}

/// The `k`-th whitespace-separated number of a line.
fn field(path: &Path, (line, text): &(usize, String), k: usize, what: &str) -> Result<f64, CameraFileError> {
    let token = text
        .split_whitespace()
        .nth(k)
        .ok_or_else(|| CameraFileError::new(path, Some(format!("line {line} ({what})")), "missing"))?;
    number(token, path, &format!("line {line} ({what})"))
}

/// Reads the calibration project at `path`: the project folder, its `parameters/` folder or
/// a file in it.
///
/// # Errors
/// A missing or malformed file, named with its line; a clicked point that is not on the body.
pub fn read_calibration_project(path: &Path) -> Result<CalibrationProject, CameraFileError> {
    let parameters = parameters_folder(path);
    let folder = parameters.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let mut notes = Vec::new();
    let cameras = super::read_cameras(&parameters.join("ptv.par"), None)?;
    notes.extend(cameras.notes);
    let cameras = cameras.cameras;
    let n = cameras.len();

    let cal_ori = parameters.join("cal_ori.par");
    let cal = lines(&cal_ori)?;
    if cal.len() < 1 + 2 * n {
        return Err(CameraFileError::new(
            &cal_ori,
            None,
            format!(
                "{} lines, {} expected (the body's file, then an image and an .ori for each of {n} cameras)",
                cal.len(),
                1 + 2 * n
            ),
        ));
    }
    let body_file = folder.join(&cal[0].1);
    let mut body = Vec::new();
    let mut body_ids = Vec::new();
    for line in lines(&body_file)? {
        body_ids.push(field(&body_file, &line, 0, "id")? as i64);
        body.push(
            Vec3::new(
                field(&body_file, &line, 1, "X")?,
                field(&body_file, &line, 2, "Y")?,
                field(&body_file, &line, 3, "Z")?,
            ) / 1000.0,
        );
    }
    if body.len() < 4 {
        return Err(CameraFileError::new(&body_file, None, format!("{} points: four or more are needed", body.len())));
    }

    let man_ori = parameters.join("man_ori.par");
    let ids = lines(&man_ori)?;
    let dat_path = folder.join("man_ori.dat");
    let dat = lines(&dat_path)?;
    for (file, got) in [(&man_ori, ids.len()), (&dat_path, dat.len())] {
        if got < 4 * n {
            return Err(CameraFileError::new(
                file,
                None,
                format!("{got} lines, {} expected (four clicked points for each of {n} cameras)", 4 * n),
            ));
        }
    }
    let mut views = Vec::with_capacity(n);
    for (c, camera) in cameras.into_iter().enumerate() {
        let mut clicked = Vec::with_capacity(4);
        for k in 4 * c..4 * c + 4 {
            let id = field(&man_ori, &ids[k], 0, "point number")?;
            let index =
                (id as usize).checked_sub(1).filter(|&i| id.fract() == 0.0 && i < body.len()).ok_or_else(|| {
                    CameraFileError::new(
                        &man_ori,
                        Some(format!("line {}", ids[k].0)),
                        format!("point {id} is not one of the body's {} (numbered from 1)", body.len()),
                    )
                })?;
            let pixel = Vector2::new(field(&dat_path, &dat[k], 0, "x")?, field(&dat_path, &dat[k], 1, "y")?)
                .add_scalar(-super::openptv_points::OPENPTV_PIXEL_OFFSET);
            clicked.push((index, pixel));
        }
        views.push(CalibrationView { camera, image: folder.join(&cal[1 + 2 * c].1), clicked });
    }

    let orient_path = parameters.join("orient.par");
    let orient = if orient_path.is_file() {
        read_orient(&orient_path)?
    } else {
        notes.push(format!("no {}: the exteriors refined, the interiors held", orient_path.display()));
        OrientFlags { fixed_interior: [true; INTERIOR_LEN], refine_window: false, notes: Vec::new() }
    };
    Ok(CalibrationProject { folder, body, body_ids, views, orient, notes })
}

/// Reads `orient.par` (see the [module](self) docs).
///
/// # Errors
/// A missing file or value, named with its line.
pub fn read_orient(path: &Path) -> Result<OrientFlags, CameraFileError> {
    const NAMES: [&str; 12] = [
        "useflag",
        "ccflag",
        "xhflag",
        "yhflag",
        "k1flag",
        "k2flag",
        "k3flag",
        "p1flag",
        "p2flag",
        "scxflag",
        "sheflag",
        "interfflag",
    ];
    let lines = lines(path)?;
    if lines.len() < NAMES.len() {
        return Err(CameraFileError::new(
            path,
            None,
            format!("{} values, {} expected ({})", lines.len(), NAMES.len(), NAMES.join(" ")),
        ));
    }
    let flag = |k: usize| field(path, &lines[k], 0, NAMES[k]).map(|v| v != 0.0);
    // INTERIOR_NAMES: fx fy cx cy k1 k2 p1 p2 k3 k4 k5 k6. OpenPTV's p1, p2 are primas' p2, p1.
    let mut fixed_interior = [true; INTERIOR_LEN];
    let free = |k: usize| flag(k).map(|f| !f);
    fixed_interior[0] = free(1)?;
    fixed_interior[1] = fixed_interior[0];
    fixed_interior[2] = free(2)?;
    fixed_interior[3] = free(3)?;
    fixed_interior[4] = free(4)?;
    fixed_interior[5] = free(5)?;
    fixed_interior[8] = free(6)?;
    fixed_interior[7] = free(7)?;
    fixed_interior[6] = free(8)?;
    let mut notes = Vec::new();
    if field(path, &lines[0], 0, NAMES[0])? != 0.0 {
        notes.push("useflag (a subset of the body's points): every point is used");
    }
    if flag(9)? || flag(10)? {
        notes.push("scxflag, sheflag: the pixel aspect and shear are held");
    }
    Ok(OrientFlags { fixed_interior, refine_window: flag(11)?, notes })
}
