//! OpenPTV's search settings, read so that a project's own parameters drive primas'
//! correspondence and linking: `criteria.par` (the observation volume and the epipolar band)
//! and `track.par` (the tracker's search box and acceleration limit), in the project's
//! `parameters/` beside `ptv.par`.
//!
//! `criteria.par` has one value a line, as liboptv's `read_volume_par` reads it:
//! `X_lay[0] Zmin_lay[0] Zmax_lay[0] X_lay[1] Zmin_lay[1] Zmax_lay[1] cnx cny cn csumg corrmin
//! eps0` (mm: the depth limits at two X positions, interpolated between them for a ray's X, then
//! the candidates' size and brightness ratios, the least correlation and the band's half-width
//! on the sensor). `track.par`, as `read_track_par` reads it: `dvxmin dvxmax dvymin dvymax
//! dvzmin dvzmax dangle dacc add` (mm a frame, degrees, mm, a flag).

use std::path::{Path, PathBuf};

use super::number;
use crate::camera::Vec3;
use crate::file::CameraFileError;

/// What `criteria.par` says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Criteria {
    /// The two X positions the depth limits are given at, mm.
    pub x_mm: [f64; 2],
    /// The nearest depth (Z) at each X position, mm.
    pub z_min_mm: [f64; 2],
    /// The farthest depth (Z) at each X position, mm.
    pub z_max_mm: [f64; 2],
    /// Least ratios of the candidates' pixel counts in x, y and in all, and of their grey sums.
    pub size_ratios: [f64; 4],
    /// Least correlation of a candidate (`corrmin`).
    pub corrmin: f64,
    /// Half-width of the epipolar band on the sensor, mm (`eps0`).
    pub eps0_mm: f64,
}

impl Criteria {
    /// The depths every ray is searched between: the least and the greatest of both layers.
    pub fn depth_range_mm(&self) -> [f64; 2] {
        [self.z_min_mm[0].min(self.z_min_mm[1]), self.z_max_mm[0].max(self.z_max_mm[1])]
    }
}

/// What `track.par` says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackLimits {
    /// The search box about a particle's predicted position, mm a frame: `[min, max]` in x, y, z.
    pub dv_mm: [[f64; 2]; 3],
    /// Largest turn of a track from one step to the next, degrees.
    pub dangle_deg: f64,
    /// Largest change of a step from one frame to the next, mm.
    pub dacc_mm: f64,
    /// Whether the tracker adds particles from unused targets (`add`).
    pub add_particles: bool,
}

impl TrackLimits {
    /// The largest step a frame along any axis, mm: the half-width of the search box.
    pub fn largest_step_mm(&self) -> f64 {
        self.dv_mm.iter().flatten().fold(0.0_f64, |m, v| m.max(v.abs()))
    }
}

/// The `parameters/` folder of `path`: the folder itself, the project holding it, or the
/// folder of a file in it (`ptv.par`).
pub fn parameters_folder(path: &Path) -> PathBuf {
    if path.is_file() {
        return path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    }
    let inner = path.join("parameters");
    if inner.is_dir() { inner } else { path.to_path_buf() }
}

/// The first `names.len()` non-empty lines of `path`, a number each.
fn values(path: &Path, names: &[&str]) -> Result<Vec<f64>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    let lines: Vec<(usize, &str)> =
        text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty()).collect();
    if lines.len() < names.len() {
        return Err(CameraFileError::new(
            path,
            None,
            format!("{} values, {} expected ({})", lines.len(), names.len(), names.join(" ")),
        ));
    }
    names
        .iter()
        .zip(&lines)
        .map(|(name, (line, text))| {
            let first = text.split_whitespace().next().unwrap_or(text);
            number(first, path, &format!("line {line} ({name})"))
        })
        .collect()
}

/// Reads `criteria.par`.
pub fn read_criteria(path: &Path) -> Result<Criteria, CameraFileError> {
    const NAMES: [&str; 12] = [
        "X_lay[0]",
        "Zmin_lay[0]",
        "Zmax_lay[0]",
        "X_lay[1]",
        "Zmin_lay[1]",
        "Zmax_lay[1]",
        "cnx",
        "cny",
        "cn",
        "csumg",
        "corrmin",
        "eps0",
    ];
    let v = values(path, &NAMES)?;
    let criteria = Criteria {
        x_mm: [v[0], v[3]],
        z_min_mm: [v[1], v[4]],
        z_max_mm: [v[2], v[5]],
        size_ratios: [v[6], v[7], v[8], v[9]],
        corrmin: v[10],
        eps0_mm: v[11],
    };
    for layer in 0..2 {
        if criteria.z_min_mm[layer] > criteria.z_max_mm[layer] {
            return Err(CameraFileError::new(
                path,
                Some(format!("Zmin_lay[{layer}], Zmax_lay[{layer}]")),
                format!(
                    "{} > {}: the nearest depth is beyond the farthest",
                    criteria.z_min_mm[layer], criteria.z_max_mm[layer]
                ),
            ));
        }
    }
    if criteria.eps0_mm <= 0.0 {
        return Err(CameraFileError::new(
            path,
            Some("eps0".into()),
            format!("{} mm must be positive", criteria.eps0_mm),
        ));
    }
    Ok(criteria)
}

/// Reads `track.par`.
pub fn read_track(path: &Path) -> Result<TrackLimits, CameraFileError> {
    const NAMES: [&str; 9] = ["dvxmin", "dvxmax", "dvymin", "dvymax", "dvzmin", "dvzmax", "dangle", "dacc", "add"];
    let v = values(path, &NAMES)?;
    let limits = TrackLimits {
        dv_mm: [[v[0], v[1]], [v[2], v[3]], [v[4], v[5]]],
        dangle_deg: v[6],
        dacc_mm: v[7],
        add_particles: v[8] != 0.0,
    };
    for (axis, [lo, hi]) in ["x", "y", "z"].iter().zip(limits.dv_mm) {
        if lo > hi {
            return Err(CameraFileError::new(
                path,
                Some(format!("dv{axis}min, dv{axis}max")),
                format!("{lo} > {hi}: an empty search box"),
            ));
        }
    }
    if limits.largest_step_mm() <= 0.0 {
        return Err(CameraFileError::new(path, Some("dv".into()), "the search box is a point: no particle can move"));
    }
    if limits.dacc_mm <= 0.0 {
        return Err(CameraFileError::new(path, Some("dacc".into()), format!("{} mm must be positive", limits.dacc_mm)));
    }
    Ok(limits)
}

/// An OpenPTV project's search settings as primas' particle search takes them (`reconstruct
/// --openptv-parameters`, Python's `read_openptv_parameters`): the band and
/// depths of `criteria.par`, the search box and `dacc` of `track.par`, `ptv.par`'s pixel
/// pitch for the band in pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchSettings {
    /// `eps0` on the sensor, in pixels of the finer pitch (never narrower than OpenPTV's band).
    pub epipolar_tol_px: f64,
    /// Depths (Z) from `criteria.par`, metres; X and Y unbounded, as OpenPTV's epipolar
    /// search bounds only the depth (its `X_lay` pair interpolates the depth limits).
    pub volume: [Vec3; 2],
    /// The search box's half-width, metres a frame: the longest step of a particle.
    pub max_step_m: f64,
    /// `dacc`, metres: the largest change of a step.
    pub max_change_m: f64,
    /// Fewest views of a particle: every camera with `ptv.par`'s `allCam_flag` set, else
    /// `None` (two).
    pub min_views: Option<usize>,
    /// What was read and how it was taken, and what primas does not use.
    pub notes: Vec<String>,
}

/// Reads an OpenPTV project's `criteria.par`, `track.par` and `ptv.par` from its
/// `parameters/` folder (`path` is the folder, the project holding it, or a file in it).
pub fn search_settings(path: &Path) -> Result<SearchSettings, CameraFileError> {
    let dir = parameters_folder(path);
    let criteria = read_criteria(&dir.join("criteria.par"))?;
    let track = read_track(&dir.join("track.par"))?;
    let ((pix_x, pix_y), min_views) = super::openptv::pitch_and_all_cameras(&dir.join("ptv.par"))?;
    let pitch = pix_x.min(pix_y);
    let [z_min, z_max] = criteria.depth_range_mm();
    let mut notes = vec![format!(
        "band: eps0 {} mm = {:.2} px at the pixel pitch {pitch} mm; depths Z {z_min}..{z_max} mm (X and Y \
         unbounded: OpenPTV's X_lay only interpolates the depth limits)",
        criteria.eps0_mm,
        criteria.eps0_mm / pitch
    )];
    if criteria.z_min_mm[0] != criteria.z_min_mm[1] || criteria.z_max_mm[0] != criteria.z_max_mm[1] {
        notes.push(format!(
            "the depth limits differ between X = {} and {} mm ({}..{} and {}..{} mm): the widest, {z_min}..{z_max} mm, \
             bounds every ray",
            criteria.x_mm[0],
            criteria.x_mm[1],
            criteria.z_min_mm[0],
            criteria.z_max_mm[0],
            criteria.z_min_mm[1],
            criteria.z_max_mm[1]
        ));
    }
    if let Some(n) = min_views {
        notes.push(format!("allCam_flag 1 in ptv.par: a particle is seen by all {n} cameras (no triplets or pairs)"));
    }
    notes.push(format!(
        "linking: steps up to {} mm a frame (track.par's search box, as a sphere of its half-width), step changes up \
         to dacc {} mm",
        track.largest_step_mm(),
        track.dacc_mm
    ));
    let [cnx, cny, cn, csumg] = criteria.size_ratios;
    notes.push(format!(
        "not used: dangle {}°, the candidates' size ratios (cnx {cnx}, cny {cny}, cn {cn}, csumg {csumg}), corrmin {}{}",
        track.dangle_deg,
        criteria.corrmin,
        if track.add_particles { ", add 1 (primas matches every frame's targets in full)" } else { "" }
    ));
    Ok(SearchSettings {
        epipolar_tol_px: criteria.eps0_mm / pitch,
        volume: [
            Vec3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, z_min / 1000.0),
            Vec3::new(f64::INFINITY, f64::INFINITY, z_max / 1000.0),
        ],
        max_step_m: track.largest_step_mm() / 1000.0,
        max_change_m: track.dacc_mm / 1000.0,
        min_views,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("primas-openptv-parameters-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join(name);
        std::fs::write(&path, text).expect("written");
        path
    }

    #[test]
    fn test_cavity_settings_read_and_bad_ones_named() {
        let criteria =
            read_criteria(&scratch("criteria.par", "-40\n-20\n20\n40\n-25\n15\n0.02\n0.02\n0.02\n0.02\n33\n0.2\n"))
                .expect("read");
        assert_eq!(criteria.depth_range_mm(), [-25.0, 20.0]);
        assert_eq!((criteria.eps0_mm, criteria.corrmin, criteria.x_mm), (0.2, 33.0, [-40.0, 40.0]));
        let track = read_track(&scratch("track.par", "-5.5\n5.5\n-4\n6.5\n-5.5\n5.5\n110\n1.0\n0\n")).expect("read");
        assert_eq!((track.largest_step_mm(), track.dacc_mm, track.add_particles), (6.5, 1.0, false));

        let e = read_criteria(&scratch("short.par", "-40\n-20\n20\n")).expect_err("short");
        assert!(e.to_string().contains("3 values, 12 expected"), "{e}");
        let e = read_criteria(&scratch("bad.par", "-40\n-20\n20\n40\n-20\nx\n0\n0\n0\n0\n33\n0.2\n")).expect_err("bad");
        assert!(e.to_string().contains("line 6 (Zmax_lay[1])"), "{e}");
        let e = read_criteria(&scratch("inverted.par", "-40\n20\n-20\n40\n-20\n20\n0\n0\n0\n0\n33\n0.2\n"))
            .expect_err("inverted");
        assert!(e.to_string().contains("Zmin_lay[0]"), "{e}");
        let e = read_track(&scratch("box.par", "5\n-5\n-5\n5\n-5\n5\n110\n1\n0\n")).expect_err("empty box");
        assert!(e.to_string().contains("dvxmin"), "{e}");
        let e = read_track(&scratch("dacc.par", "-5\n5\n-5\n5\n-5\n5\n110\n0\n0\n")).expect_err("dacc");
        assert!(e.to_string().contains("dacc"), "{e}");
    }
}
