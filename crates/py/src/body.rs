//! `primas.refine_body` and `primas.resect`: a 3-D calibration body seen by given cameras,
//! through their refractive windows when they have them (OpenPTV's calibration).

use pyo3::prelude::*;

use crate::cameras::{PyCamera, cameras_from_list};
use crate::plate::{PyPlateCalibration, plate_options, seen_pixels};
use crate::{calib, checked_array, value_error};
use primas_calib::Vec3;

/// `(M, 3)` object points and a list over cameras of `(M, 2)` pixels (NaN rows: unseen).
fn body_and_views(
    py: Python<'_>,
    object_points: &Bound<'_, PyAny>,
    image_points: &Bound<'_, PyAny>,
) -> PyResult<(Vec<Vec3>, Vec<calib::plate::PlateObservation>)> {
    let obj = checked_array(py, "object_points", object_points, &[None, Some(3)], "(M, 3)")?;
    let body: Vec<Vec3> = (0..obj.shape()[0]).map(|i| Vec3::new(obj[[i, 0]], obj[[i, 1]], obj[[i, 2]])).collect();
    let mut observations = Vec::new();
    let cams = image_points.try_iter().map_err(|_| value_error("image_points: expected a list over cameras"))?;
    for (c, arr) in cams.enumerate() {
        let arr = arr?;
        for (marker, pixel) in seen_pixels(py, &format!("image_points[{c}]"), &arr, body.len())? {
            observations.push(calib::plate::PlateObservation { camera: c, pose: 0, marker, pixel });
        }
    }
    Ok((body, observations))
}

/// Refines `cameras` that see a 3-D calibration body in the world frame (`object_points`
/// (M, 3); `image_points` a list over cameras of (M, 2), NaN rows unseen): exterior, interior
/// and distortion, through each camera's window, whose position is estimated too with
/// `refine_window`, and the object medium's index (one for every window) with
/// `refine_object_index`.
#[pyfunction]
#[pyo3(signature = (cameras, object_points, image_points, distortion = "radial2", fixed = Vec::new(), refine_window = false, refine_object_index = false))]
#[allow(clippy::too_many_arguments)]
pub fn refine_body(
    py: Python<'_>,
    cameras: &Bound<'_, PyAny>,
    object_points: &Bound<'_, PyAny>,
    image_points: &Bound<'_, PyAny>,
    distortion: &str,
    fixed: Vec<String>,
    refine_window: bool,
    refine_object_index: bool,
) -> PyResult<PyPlateCalibration> {
    let cams = cameras_from_list(cameras)?;
    let options =
        calib::plate::PlateOptions { refine_window, refine_object_index, ..plate_options(distortion, &fixed)? };
    let (body, observations) = body_and_views(py, object_points, image_points)?;
    let n_views = image_points.len().unwrap_or(0);
    if n_views != cams.len() {
        return Err(value_error(format!("image_points: {n_views} cameras given, {} cameras", cams.len())));
    }
    let result = py
        .detach(|| calib::plate::refine_body(&body, &observations, &cams, &options))
        .map_err(|e| value_error(e.to_string()))?;
    Ok(PyPlateCalibration::from(result))
}

/// `camera` placed from four or more body points it sees (`object_points` (N, 3), pixels
/// (N, 2)), its interior and window kept: no starting orientation needed (OpenPTV's four
/// hand-clicked points are enough).
#[pyfunction]
pub fn resect(
    py: Python<'_>,
    camera: PyRef<'_, PyCamera>,
    object_points: &Bound<'_, PyAny>,
    image_points: &Bound<'_, PyAny>,
) -> PyResult<PyCamera> {
    let obj = checked_array(py, "object_points", object_points, &[None, Some(3)], "(N, 3)")?;
    let n = obj.shape()[0];
    let px = checked_array(py, "image_points", image_points, &[Some(n), Some(2)], "(N, 2)")?;
    let body: Vec<Vec3> = (0..n).map(|i| Vec3::new(obj[[i, 0]], obj[[i, 1]], obj[[i, 2]])).collect();
    let pixels: Vec<nalgebra::Vector2<f64>> = (0..n).map(|i| nalgebra::Vector2::new(px[[i, 0]], px[[i, 1]])).collect();
    let inner = calib::plate::resect(&camera.inner, &body, &pixels).map_err(|e| value_error(e.to_string()))?;
    Ok(PyCamera { inner })
}
