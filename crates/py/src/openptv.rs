//! OpenPTV's per-frame files read into arrays: `_targets` (its detections, in the shape
//! `primas.correspond` takes), `rt_is` (its 3D points with their targets, the shape
//! `correspond` returns) and `ptv_is` (its tracker's links); and written back. And a
//! project's search settings (`criteria.par`, `track.par`) as `correspond`'s and
//! `link_particles`' arguments.

use std::path::PathBuf;

use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use primas_calib::formats::openptv_points as files;
use pyo3::exceptions::PyFileNotFoundError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{checked_array, value_error};

/// An (n, k) float64 array handed to Python.
type Floats<'py> = Bound<'py, PyArray2<f64>>;

/// An (n,) int64 array handed to Python.
type Indices<'py> = Bound<'py, PyArray1<i64>>;

fn existing(path: PathBuf) -> PyResult<PathBuf> {
    if path.is_file() {
        Ok(path)
    } else {
        Err(PyFileNotFoundError::new_err(format!("{}: no such file", path.display())))
    }
}

/// Reads an OpenPTV project's search settings from its `parameters/` folder (or the project,
/// or a file in the folder): a dict whose keys are the arguments they are for,
/// `epipolar_tol_px`, `volume` (2, 3) in metres and `min_views` (every camera with
/// `ptv.par`'s `allCam_flag`, else 2) for `correspond`, `max_step` and `max_change` in metres
/// for `link_particles`, and `notes`, what was read and what is not used.
#[pyfunction]
pub fn read_openptv_parameters(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    if !path.exists() {
        return Err(PyFileNotFoundError::new_err(format!("{}: no such file or folder", path.display())));
    }
    let s =
        primas_calib::formats::openptv_parameters::search_settings(&path).map_err(|e| value_error(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("epipolar_tol_px", s.epipolar_tol_px)?;
    let volume = Array2::from_shape_fn((2, 3), |(r, k)| s.volume[r][k]);
    d.set_item("volume", volume.into_pyarray(py))?;
    d.set_item("min_views", s.min_views.unwrap_or(2))?;
    d.set_item("max_step", s.max_step_m)?;
    d.set_item("max_change", s.max_change_m)?;
    d.set_item("notes", s.notes)?;
    Ok(d)
}

/// Reads an OpenPTV `_targets` file (`cam1.10001_targets`): returns `(pixels (n, 2), blobs
/// (n, 4), points (n,) int64)`: each target's centre (in primas' pixels, the file's less 0.5:
/// [`primas_calib::formats::openptv_points::OPENPTV_PIXEL_OFFSET`]), its pixels, width, height and summed
/// grey value (what `correspond(blobs=...)` ranks by), and the row of the `rt_is` point it
/// belongs to (−1: none), in the file's order.
#[pyfunction]
pub fn read_targets(py: Python<'_>, path: PathBuf) -> PyResult<(Floats<'_>, Floats<'_>, Indices<'_>)> {
    let path = existing(path)?;
    let targets = files::read_targets(&path).map_err(|e| value_error(e.to_string()))?;
    let n = targets.len();
    let pixels = Array2::from_shape_fn((n, 2), |(i, k)| if k == 0 { targets[i].x } else { targets[i].y });
    let blobs = Array2::from_shape_fn((n, 4), |(i, k)| {
        let t = &targets[i];
        [f64::from(t.pixels), f64::from(t.width), f64::from(t.height), t.sum_grey][k]
    });
    let points = Array1::from_iter(targets.iter().map(|t| t.point));
    Ok((pixels.into_pyarray(py), blobs.into_pyarray(py), points.into_pyarray(py)))
}

/// Reads an OpenPTV `rt_is` file (its 3D points of a frame): returns `(points (n, 3) mm,
/// targets (n, C) int64)`: each point and, per camera, the row of its target in that
/// camera's `_targets` (−1: not seen), as `correspond` returns its matches (in metres).
#[pyfunction]
pub fn read_rt_is(py: Python<'_>, path: PathBuf) -> PyResult<(Floats<'_>, Bound<'_, PyArray2<i64>>)> {
    let path = existing(path)?;
    let rows = files::read_rt_is(&path).map_err(|e| value_error(e.to_string()))?;
    let cams = rows.first().map_or(0, |r| r.targets.len());
    let points = Array2::from_shape_fn((rows.len(), 3), |(i, k)| rows[i].position_mm[k]);
    let targets = Array2::from_shape_fn((rows.len(), cams), |(i, c)| {
        rows[i].targets.get(c).copied().flatten().map_or(-1, |t| i64::try_from(t).unwrap_or(i64::MAX))
    });
    Ok((points.into_pyarray(py), targets.into_pyarray(py)))
}

/// Writes an OpenPTV `rt_is` file from `points (n, 3)` in mm and `targets (n, C)` (−1: not
/// seen), numbering the points from 1 as OpenPTV does.
#[pyfunction]
pub fn write_rt_is(
    py: Python<'_>,
    path: PathBuf,
    points: &Bound<'_, PyAny>,
    targets: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let p = checked_array(py, "points", points, &[None, Some(3)], "(n, 3)")?;
    let t = checked_array(py, "targets", targets, &[Some(p.shape()[0]), None], "(n, C), n as in points")?;
    let mut rows = Vec::with_capacity(p.shape()[0]);
    for i in 0..p.shape()[0] {
        let mut seen = Vec::with_capacity(t.shape()[1]);
        for c in 0..t.shape()[1] {
            let v = t[[i, c]];
            seen.push(match v {
                -1.0 => None,
                v if v >= 0.0 && v.fract() == 0.0 && v < 1e15 => Some(v as usize),
                v => return Err(value_error(format!("targets[{i}, {c}]: {v} is not a row number or -1"))),
            });
        }
        let id = i64::try_from(i + 1).unwrap_or(i64::MAX);
        rows.push(files::CorrespondedPoint {
            id,
            position_mm: primas_calib::Vec3::new(p[[i, 0]], p[[i, 1]], p[[i, 2]]),
            targets: seen,
        });
    }
    files::write_rt_is(&path, &rows).map_err(|e| value_error(e.to_string()))
}

/// Reads an OpenPTV `ptv_is` file (its tracker's result for a frame): returns `(prev (n,)
/// int64, next (n,) int64, points (n, 3) mm)`: each particle's row in the previous and the
/// next frame's file (−1: no link; OpenPTV writes −2 for a missing next) and its position.
#[pyfunction]
pub fn read_ptv_is(py: Python<'_>, path: PathBuf) -> PyResult<(Indices<'_>, Indices<'_>, Floats<'_>)> {
    let path = existing(path)?;
    let rows = files::read_ptv_is(&path).map_err(|e| value_error(e.to_string()))?;
    let index = |v: Option<usize>| v.map_or(-1, |k| i64::try_from(k).unwrap_or(i64::MAX));
    let prev = Array1::from_iter(rows.iter().map(|r| index(r.prev)));
    let next = Array1::from_iter(rows.iter().map(|r| index(r.next)));
    let points = Array2::from_shape_fn((rows.len(), 3), |(i, k)| rows[i].position_mm[k]);
    Ok((prev.into_pyarray(py), next.into_pyarray(py), points.into_pyarray(py)))
}

/// Writes an OpenPTV `ptv_is` file from each particle's `prev (n,)` and `next (n,)` rows
/// (negative: no link; written as OpenPTV writes them, −1 and −2) and `points (n, 3)` in mm.
#[pyfunction]
pub fn write_ptv_is(
    py: Python<'_>,
    path: PathBuf,
    prev: &Bound<'_, PyAny>,
    next: &Bound<'_, PyAny>,
    points: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let p = checked_array(py, "points", points, &[None, Some(3)], "(n, 3)")?;
    let n = p.shape()[0];
    let links = |name: &str, obj: &Bound<'_, PyAny>| -> PyResult<Vec<Option<usize>>> {
        let a = checked_array(py, name, obj, &[Some(n)], "(n,), n as in points")?;
        a.iter()
            .enumerate()
            .map(|(i, &v)| match v {
                v if v < 0.0 && v.fract() == 0.0 => Ok(None),
                v if v.fract() == 0.0 && v < 1e15 => Ok(Some(v as usize)),
                v => Err(value_error(format!("{name}[{i}]: {v} is not a row number"))),
            })
            .collect()
    };
    let (prev, next) = (links("prev", prev)?, links("next", next)?);
    let particles: Vec<files::LinkedParticle> = (0..n)
        .map(|i| files::LinkedParticle {
            prev: prev[i],
            next: next[i],
            position_mm: primas_calib::Vec3::new(p[[i, 0]], p[[i, 1]], p[[i, 2]]),
        })
        .collect();
    files::write_ptv_is(&path, &particles).map_err(|e| value_error(e.to_string()))
}
