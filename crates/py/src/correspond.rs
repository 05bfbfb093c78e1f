//! `primas.correspond`: one frame's multi-camera correspondence without tracking (what
//! OpenPTV's `correspondences` does), through refractive windows by epipolar curves.

use numpy::IntoPyArray;
use numpy::ndarray::Array2;
use pyo3::prelude::*;

use crate::cameras::cameras_from_list;
use crate::{float_array, value_error};

/// Matches one frame's centres across cameras and triangulates them: `centres[c]` is camera
/// c's (n, 2) array. Returns `(points (N, 3), views (N, C) int64)`: each point and, per
/// camera, the index of its centre (−1 where that camera has none). `blobs[c]`, an (n, 4)
/// array of each centre's pixels, width, height and summed grey value (OpenPTV's `n nx ny
/// sumg`), ranks the candidates through windows as OpenPTV does.
#[pyfunction]
#[pyo3(signature = (cameras, centres, epipolar_tol_px = 1.0, reprojection_tol_px = 1.0, volume = None, threads = 1, blobs = None))]
pub fn correspond<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    centres: &Bound<'py, PyAny>,
    epipolar_tol_px: f64,
    reprojection_tol_px: f64,
    volume: Option<&Bound<'py, PyAny>>,
    threads: usize,
    blobs: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    // As `reconstruct` and the CLI bound it: each count asked for keeps a pool for the process.
    if !(1..=256).contains(&threads) {
        return Err(value_error(format!("threads: {threads} must be 1 to 256")));
    }
    let cams = cameras_from_list(cameras)?;
    let mut per_cam = Vec::new();
    for (c, item) in centres.try_iter().map_err(|_| value_error("centres: expected a list over cameras"))?.enumerate() {
        let a = float_array(py, &format!("centres[{c}]"), &item?)?;
        if !((a.ndim() == 2 && a.shape()[1] == 2) || a.is_empty()) {
            return Err(value_error(format!("centres[{c}]: expected shape (n, 2), got {:?}", a.shape())));
        }
        if a.iter().any(|v| !v.is_finite()) {
            return Err(value_error(format!("centres[{c}]: NaN or infinity")));
        }
        let flat: Vec<f64> = a.iter().copied().collect();
        per_cam.push(flat.chunks_exact(2).map(|p| nalgebra::Vector2::new(p[0], p[1])).collect::<Vec<_>>());
    }
    if per_cam.len() != cams.len() {
        return Err(value_error(format!("centres: {} cameras given, the rig has {}", per_cam.len(), cams.len())));
    }
    let volume = match volume {
        None => None,
        Some(v) => {
            let a = float_array(py, "volume", v)?;
            if a.shape() != [2, 3] || a.iter().any(|x| x.is_nan()) {
                return Err(value_error(format!(
                    "volume: expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] (infinite bounds allowed), got shape {:?}",
                    a.shape()
                )));
            }
            let corner = |r: usize| primas_calib::Vec3::new(a[[r, 0]], a[[r, 1]], a[[r, 2]]);
            Some([corner(0), corner(1)])
        }
    };
    let blobs = match blobs {
        None => None,
        Some(list) => {
            let mut lists = Vec::new();
            for (c, item) in
                list.try_iter().map_err(|_| value_error("blobs: expected a list over cameras"))?.enumerate()
            {
                let a = float_array(py, &format!("blobs[{c}]"), &item?)?;
                let expected = per_cam.get(c).map_or(0, Vec::len);
                if !((a.ndim() == 2 && a.shape()[1] == 4) || a.is_empty()) || a.len() / 4 != expected {
                    return Err(value_error(format!(
                        "blobs[{c}]: expected shape ({expected}, 4) (pixels, width, height, grey sum per centre), got {:?}",
                        a.shape()
                    )));
                }
                if let Some(v) = a.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                    return Err(value_error(format!("blobs[{c}]: {v} is not a finite, non-negative size or grey sum")));
                }
                let flat: Vec<f64> = a.iter().copied().collect();
                lists.push(
                    flat.chunks_exact(4)
                        .map(|b| primas_recon::Blob { pixels: b[0], width: b[1], height: b[2], brightness: b[3] })
                        .collect::<Vec<_>>(),
                );
            }
            if lists.len() != cams.len() {
                return Err(value_error(format!("blobs: {} cameras given, the rig has {}", lists.len(), cams.len())));
            }
            Some(lists)
        }
    };
    let options =
        primas_recon::CorrespondOptions { epipolar_tol_px, reprojection_tol_px, volume, threads, ..Default::default() };
    options.validate(&cams).map_err(value_error)?;
    let n_cams = cams.len();
    let (points, views) = py.detach(|| {
        let matcher = primas_recon::Matcher::new(&cams, options);
        let found = match &blobs {
            Some(blobs) => matcher.frame_with_blobs(&per_cam, blobs, &[]),
            None => matcher.frame(&per_cam, &[]),
        };
        let mut points = Array2::<f64>::zeros((found.len(), 3));
        let mut views = Array2::<i64>::from_elem((found.len(), n_cams), -1);
        for (i, p) in found.iter().enumerate() {
            for k in 0..3 {
                points[[i, k]] = p.triangulated.position[k];
            }
            for &(c, k) in &p.views {
                views[[i, c]] = i64::try_from(k).unwrap_or(-1);
            }
        }
        (points, views)
    });
    Ok((points.into_pyarray(py).into_any(), views.into_pyarray(py).into_any()))
}
