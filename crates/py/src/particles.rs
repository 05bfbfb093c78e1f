//! `primas.link_particles`: tracks of dense particles in a flow from each frame's 3D points
//! (what OpenPTV's tracker does with its `rt_is` files), each first step confirmed by the
//! frame after.

use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;

use crate::{float_array, value_error};

/// Links `frames[f]`, frame f's (n, 3) points, into tracks; returns one (n,) uint64 array of
/// track ids per frame. `max_step`: the largest step of a particle in a frame (OpenPTV's
/// search box); `max_change`: the largest change of its step from one frame to the next
/// (OpenPTV's `dacc`); both in the points' units. `bridge_gaps`: a moving particle missing
/// from up to that many frames carries on after them (`True`: one).
#[pyfunction]
#[pyo3(signature = (frames, max_step, max_change, bridge_gaps = 0))]
pub fn link_particles<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    max_step: f64,
    max_change: f64,
    bridge_gaps: i64,
) -> PyResult<Vec<Bound<'py, PyArray1<u64>>>> {
    let bridge_gaps = usize::try_from(bridge_gaps)
        .map_err(|_| value_error(format!("bridge_gaps: {bridge_gaps} must be a number of frames, 0 or more")))?;
    let options = primas_recon::LinkOptions { max_step, max_change, bridge_gaps };
    options.validate().map_err(value_error)?;
    let mut points: Vec<Vec<primas_calib::Vec3>> = Vec::new();
    for (f, frame) in
        frames.try_iter().map_err(|_| value_error("frames: expected a list of (n, 3) arrays"))?.enumerate()
    {
        let name = format!("frames[{f}]");
        let a = float_array(py, &name, &frame?)?;
        if !(a.is_empty() || (a.ndim() == 2 && a.shape()[1] == 3)) {
            return Err(value_error(format!("{name}: expected shape (n, 3), got {:?}", a.shape())));
        }
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(value_error(format!("{name}: row {} is not finite", i / 3)));
        }
        let flat: Vec<f64> = a.iter().copied().collect();
        points.push(flat.chunks_exact(3).map(|p| primas_calib::Vec3::new(p[0], p[1], p[2])).collect());
    }
    let ids = py.detach(|| primas_recon::link_particles(points, options));
    Ok(ids.into_iter().map(|f| f.into_pyarray(py)).collect())
}
