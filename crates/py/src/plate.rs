//! `primas.calibrate_plate` and `primas.identify_plate`: calibration from views of a planar
//! target.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use primas_calib::{self as calib, Vec3};
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::cameras::PyCamera;
use crate::{checked_array, float_array, std_dicts, value_error};

/// The result of [`calibrate_plate`].
#[pyclass(name = "PlateCalibration", module = "primas", frozen)]
pub(crate) struct PyPlateCalibration {
    pub(crate) cameras: Vec<calib::Camera>,
    pub(crate) rms: Vec<f64>,
    pub(crate) poses: Vec<([f64; 3], [f64; 3])>,
    pub(crate) std: Vec<Vec<(&'static str, f64)>>,
    pub(crate) iterations: usize,
    pub(crate) cost_history: Vec<f64>,
}

#[pymethods]
impl PyPlateCalibration {
    /// The calibrated cameras (world frame = the plate in its first pose).
    #[getter]
    fn cameras<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(py, self.cameras.iter().map(|c| PyCamera { inner: c.clone() }))
    }

    /// RMS reprojection distance per camera, px (as OpenCV reports it).
    #[getter]
    fn rms(&self) -> Vec<f64> {
        self.rms.clone()
    }

    /// Plate pose per recording as (rvec, tvec): X_world = R·X_plate + t.
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(
            py,
            self.poses.iter().map(|(r, t)| (PyArray1::from_vec(py, r.to_vec()), PyArray1::from_vec(py, t.to_vec()))),
        )
    }

    /// Per camera, the standard deviation of each free parameter: fx, fy, cx, cy, k1, k2
    /// (p1, p2, k3 with "brown-conrady", and k4, k5, k6 with "rational"), rx, ry, rz (rotation, rad), tx, ty, tz.
    #[getter]
    fn std<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        std_dicts(py, &self.std)
    }

    #[getter]
    fn iterations(&self) -> usize {
        self.iterations
    }

    /// Cost (sum of squared residuals, px²) after each accepted iteration, starting value first.
    #[getter]
    fn cost_history(&self) -> Vec<f64> {
        self.cost_history.clone()
    }
}

/// Plate (SMAC) calibration: `object_points` (M, 3) on the plate (z = 0) or on a 3-D
/// calibration body, `image_points` a list over cameras of lists over poses of (M, 2) arrays
/// with NaN rows for unseen markers.
#[pyfunction]
#[pyo3(signature = (object_points, image_points, image_size, distortion = "radial2", fixed = Vec::new()))]
pub(crate) fn calibrate_plate(
    py: Python<'_>,
    object_points: &Bound<'_, PyAny>,
    image_points: &Bound<'_, PyAny>,
    image_size: &Bound<'_, PyAny>,
    distortion: &str,
    fixed: Vec<String>,
) -> PyResult<PyPlateCalibration> {
    let options = plate_options(distortion, &fixed)?;
    let obj = checked_array(py, "object_points", object_points, &[None, Some(3)], "(M, 3)")?;
    let plate: Vec<Vec3> = (0..obj.shape()[0]).map(|i| Vec3::new(obj[[i, 0]], obj[[i, 1]], obj[[i, 2]])).collect();
    let m = plate.len();
    let mut observations = Vec::new();
    let cams_iter = image_points.try_iter().map_err(|_| value_error("image_points: expected a list over cameras"))?;
    let mut n_cams = 0;
    for (c, poses) in cams_iter.enumerate() {
        n_cams += 1;
        let poses = poses?;
        for (p, arr) in poses
            .try_iter()
            .map_err(|_| value_error(format!("image_points[{c}]: expected a list over poses")))?
            .enumerate()
        {
            for (marker, pixel) in seen_pixels(py, &format!("image_points[{c}][{p}]"), &arr?, m)? {
                observations.push(calib::plate::PlateObservation { camera: c, pose: p, marker, pixel });
            }
        }
    }
    let sizes: Vec<(u32, u32)> = if let Ok((w, h)) = image_size.extract::<(u32, u32)>() {
        vec![(w, h); n_cams]
    } else {
        let v: Vec<(u32, u32)> =
            image_size.extract().map_err(|_| value_error("image_size: expected (width, height) or a list of them"))?;
        if v.len() != n_cams {
            return Err(value_error(format!("image_size: {} sizes for {n_cams} cameras", v.len())));
        }
        v
    };
    let result = py
        .detach(|| calib::plate::calibrate_plate(&plate, &observations, &sizes, &options))
        .map_err(|e| value_error(e.to_string()))?;
    Ok(PyPlateCalibration::from(result))
}

impl From<calib::plate::PlateCalibration> for PyPlateCalibration {
    fn from(result: calib::plate::PlateCalibration) -> Self {
        let mut cost_history = vec![result.report.initial_cost];
        cost_history.extend(result.report.iterations.iter().filter(|i| i.accepted).map(|i| i.cost));
        PyPlateCalibration {
            poses: result
                .poses
                .iter()
                .map(|p| (calib::camera::rotation_vector(&p.rotation).into(), p.translation.into()))
                .collect(),
            rms: result.rms_px,
            std: result.std,
            iterations: result.report.iterations.len(),
            cost_history,
            cameras: result.cameras,
        }
    }
}

/// An `(m, 2)` array of pixels with NaN rows where a point is not seen: `(row, pixel)` of
/// the seen ones.
pub(crate) fn seen_pixels(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
    m: usize,
) -> PyResult<Vec<(usize, nalgebra::Vector2<f64>)>> {
    let a = float_array(py, name, obj)?;
    if a.shape() != [m, 2] {
        return Err(value_error(format!("{name}: expected shape ({m}, 2), got {:?}", a.shape())));
    }
    let mut seen = Vec::new();
    for k in 0..m {
        let (x, y) = (a[[k, 0]], a[[k, 1]]);
        if x.is_nan() || y.is_nan() {
            continue;
        }
        if !(x.is_finite() && y.is_finite()) {
            return Err(value_error(format!("{name}[{k}]: infinity")));
        }
        seen.push((k, nalgebra::Vector2::new(x, y)));
    }
    Ok(seen)
}

/// Interior parameters held, by name ([`calib::camera::INTERIOR_NAMES`]).
pub(crate) fn fixed_interior(names: &[String]) -> PyResult<[bool; calib::camera::INTERIOR_LEN]> {
    let mut fixed = [false; calib::camera::INTERIOR_LEN];
    for name in names {
        let i = calib::camera::INTERIOR_NAMES
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| value_error(format!("fixed: {name:?} is not one of {:?}", calib::camera::INTERIOR_NAMES)))?;
        fixed[i] = true;
    }
    Ok(fixed)
}

/// The plate options of a Python call: `distortion` by name, `fixed` interior parameters by name.
pub(crate) fn plate_options(distortion: &str, fixed: &[String]) -> PyResult<calib::plate::PlateOptions> {
    let fixed_interior = fixed_interior(fixed)?;
    let distortion = match distortion {
        "radial2" => calib::DistortionModel::Radial2,
        "brown-conrady" | "opencv" => calib::DistortionModel::BrownConrady,
        "rational" => calib::DistortionModel::Rational,
        "fisheye" => calib::DistortionModel::Fisheye,
        d => {
            return Err(value_error(format!(
                "distortion: {d:?} is not \"radial2\", \"brown-conrady\", \"rational\" or \"fisheye\""
            )));
        }
    };
    Ok(calib::plate::PlateOptions { distortion, fixed_interior, ..Default::default() })
}

/// Finds the plate among one view's unlabeled centres: `points` (N, 3) rows `x, y, area`
/// (what `detect` returns), `plate` either `(rows, cols)` or the (M, 3) object points of a
/// row-major grid. Returns (M, 2) pixels in plate-marker order, NaN rows where a marker was
/// not found, or `None` when no plate is found. Marker 0 must be the larger orientation marker.
#[pyfunction]
pub(crate) fn identify_plate<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    plate: &Bound<'py, PyAny>,
) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    let pts = checked_array(py, "points", points, &[None, Some(3)], "(N, 3) rows x, y, area")?;
    let (rows, cols) = if let Ok(rc) = plate.extract::<(usize, usize)>() {
        rc
    } else {
        let obj = checked_array(py, "plate", plate, &[None, Some(3)], "(rows, cols) or (M, 3)")?;
        let distinct = |k: usize| {
            let mut v: Vec<f64> = (0..obj.shape()[0]).map(|i| obj[[i, k]]).collect();
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
            v.len()
        };
        let (r, c) = (distinct(1), distinct(0));
        if r * c != obj.shape()[0] {
            return Err(value_error(format!("plate: {} points are not a full {r} x {c} grid", obj.shape()[0])));
        }
        (r, c)
    };
    if rows < 2 || cols < 2 {
        return Err(value_error(format!("plate: a {rows} x {cols} grid is too small")));
    }
    let centres: Vec<nalgebra::Vector2<f64>> =
        (0..pts.shape()[0]).map(|i| nalgebra::Vector2::new(pts[[i, 0]], pts[[i, 1]])).collect();
    let areas: Vec<f64> = (0..pts.shape()[0]).map(|i| pts[[i, 2]]).collect();
    let Some(ids) = calib::plate::identify_plate(&centres, &areas, rows, cols) else { return Ok(None) };
    let out = Array2::from_shape_fn((rows * cols, 2), |(m, j)| ids[m].map_or(f64::NAN, |k| centres[k][j]));
    Ok(Some(out.into_pyarray(py)))
}
