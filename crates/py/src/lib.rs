//! The native part of the `primas` Python package: thin wrappers over the library crates.
//! Every argument is checked here and bad ones raise `ValueError` naming the argument.
#![allow(clippy::needless_pass_by_value)] // pyo3 extracts arguments as owned values

use numpy::PyReadonlyArrayDyn;
use numpy::ndarray::ArrayD;
use primas_calib as calib;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyList;

mod body;
mod cameras;
mod correspond;
mod detect;
mod footage;
mod labels;
mod openptv;
mod particles;
mod plate;
mod reconstruct;
mod wand;

fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// Reads any array-like of real numbers as a float64 array; `name` goes in the error.
pub(crate) fn float_array(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<ArrayD<f64>> {
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| value_error(format!("{name}: cannot be read as an array ({e})")))?;
    let dtype = arr.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "i" | "u" | "f") {
        return Err(value_error(format!("{name}: dtype {dtype} is not a real number type (use float64)")));
    }
    let arr = np.call_method1("ascontiguousarray", (arr, "float64"))?;
    let arr: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    Ok(arr.as_array().to_owned())
}

/// Like [`float_array`], also checking the shape (`None` = any length) and finiteness.
fn checked_array(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
    shape: &[Option<usize>],
    what: &str,
) -> PyResult<ArrayD<f64>> {
    let arr = float_array(py, name, obj)?;
    let ok = arr.ndim() == shape.len() && arr.shape().iter().zip(shape).all(|(n, s)| s.is_none_or(|s| s == *n));
    if !ok {
        return Err(value_error(format!("{name}: expected shape {what}, got {:?}", arr.shape())));
    }
    if let Some(i) = arr.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!(
            "{name}: element {i} is {} (NaN or infinity not allowed)",
            arr.as_slice().map_or(f64::NAN, |s| s[i])
        )));
    }
    Ok(arr)
}

fn vec3(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let a = float_array(py, name, obj)?;
    if a.len() != 3 || !(a.ndim() == 1 || (a.ndim() == 2 && (a.shape()[0] == 1 || a.shape()[1] == 1))) {
        return Err(value_error(format!("{name}: expected 3 numbers, got shape {:?}", a.shape())));
    }
    let v: Vec<f64> = a.iter().copied().collect();
    if v.iter().any(|x| !x.is_finite()) {
        return Err(value_error(format!("{name}: {v:?} contains NaN or infinity")));
    }
    Ok([v[0], v[1], v[2]])
}

/// Per-camera standard deviations as a list of `{name: std}` dicts.
pub(crate) fn std_dicts<'py>(py: Python<'py>, std: &[Vec<(&'static str, f64)>]) -> PyResult<Bound<'py, PyList>> {
    let list = PyList::empty(py);
    for cam in std {
        let d = pyo3::types::PyDict::new(py);
        for (k, v) in cam {
            d.set_item(*k, *v)?;
        }
        list.append(d)?;
    }
    Ok(list)
}

#[pymodule]
fn _primas(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(plate::identify_plate, m)?)?;
    m.add_function(wrap_pyfunction!(wand::calibrate_wand, m)?)?;
    m.add_function(wrap_pyfunction!(wand::calibrate_single_marker, m)?)?;
    m.add_function(wrap_pyfunction!(wand::find_wand, m)?)?;
    m.add_function(wrap_pyfunction!(wand::set_world_frame, m)?)?;
    m.add_class::<wand::PyWandCalibration>()?;
    m.add_function(wrap_pyfunction!(plate::calibrate_plate, m)?)?;
    m.add_class::<plate::PyPlateCalibration>()?;
    m.add_function(wrap_pyfunction!(reconstruct::sim_walk, m)?)?;
    m.add_function(wrap_pyfunction!(reconstruct::triangulate, m)?)?;
    m.add_function(wrap_pyfunction!(reconstruct::reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(correspond::correspond, m)?)?;
    m.add_function(wrap_pyfunction!(correspond::correspond_frames, m)?)?;
    m.add_function(wrap_pyfunction!(particles::link_particles, m)?)?;
    m.add_function(wrap_pyfunction!(openptv::read_openptv_parameters, m)?)?;
    m.add_function(wrap_pyfunction!(openptv::read_targets, m)?)?;
    m.add_function(wrap_pyfunction!(openptv::read_rt_is, m)?)?;
    m.add_function(wrap_pyfunction!(openptv::write_rt_is, m)?)?;
    m.add_function(wrap_pyfunction!(openptv::read_ptv_is, m)?)?;
    m.add_function(wrap_pyfunction!(openptv::write_ptv_is, m)?)?;
    m.add_function(wrap_pyfunction!(body::refine_body, m)?)?;
    m.add_function(wrap_pyfunction!(body::resect, m)?)?;
    m.add_class::<reconstruct::PyReconstruction>()?;
    m.add_class::<labels::PyMarkerSet>()?;
    m.add_function(wrap_pyfunction!(labels::label, m)?)?;
    m.add_function(wrap_pyfunction!(labels::rigid_body_poses, m)?)?;
    m.add_function(wrap_pyfunction!(detect::detect, m)?)?;
    m.add_function(wrap_pyfunction!(footage::detect_footage, m)?)?;
    m.add_function(wrap_pyfunction!(detect::render_spots, m)?)?;
    m.add_class::<cameras::PyCamera>()?;
    m.add_function(wrap_pyfunction!(cameras::save_cameras, m)?)?;
    m.add_function(wrap_pyfunction!(cameras::load_cameras, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
