//! `primas.triangulate`, `primas.reconstruct` and `primas.sim_walk`: points from views,
//! tracks from frames, and a simulated walk to try them on.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use primas_calib as calib;
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::cameras::{PyCamera, cameras_from_list};
use crate::{float_array, value_error};

/// The centroid noise (px) per camera: `sigma` if given, else each camera's calibration
/// residual, else 0.1.
pub(crate) fn noise_per_camera(cameras: &mut [calib::Camera], sigma: Option<f64>) -> PyResult<f64> {
    if let Some(s) = sigma {
        if !(s.is_finite() && s > 0.0) {
            return Err(value_error(format!("sigma: {s} must be a positive number of pixels")));
        }
        for c in cameras.iter_mut() {
            c.residual_rms_px = Some(s);
        }
        return Ok(s);
    }
    Ok(0.1)
}

/// Triangulates points seen by several cameras (paper eq. 6–7, then Gauss–Newton; or
/// OpenPTV's mean of pairwise ray midpoints).
#[pyfunction]
#[pyo3(signature = (cameras, points, return_std = false, sigma = None, return_status = false, method = "reprojection"))]
pub(crate) fn triangulate<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    points: &Bound<'py, PyAny>,
    return_std: bool,
    sigma: Option<f64>,
    return_status: bool,
    method: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let midpoints = match method {
        "reprojection" => false,
        "midpoints" => true,
        other => {
            return Err(value_error(format!(
                "method: {other:?} is not \"reprojection\" (optimal) or \"midpoints\" (OpenPTV's)"
            )));
        }
    };
    let mut cams = cameras_from_list(cameras)?;
    let arr = float_array(py, "points", points)?;
    if arr.ndim() != 3 || arr.shape()[0] != cams.len() || arr.shape()[2] != 2 {
        return Err(value_error(format!(
            "points: expected shape (C, N, 2) with C = {} cameras, got {:?}",
            cams.len(),
            arr.shape()
        )));
    }
    if arr.iter().any(|v| v.is_infinite()) {
        return Err(value_error("points: infinity is not allowed (use NaN for unseen)"));
    }
    let default_sigma = noise_per_camera(&mut cams, sigma)?;
    let n = arr.shape()[1];
    let (out, std, status) = py.detach(|| {
        let rig = primas_recon::Rig::new(&cams, default_sigma);
        let opts = primas_recon::TriangulateOptions { sigma_px: default_sigma, ..Default::default() };
        let mut out = Array2::<f64>::from_elem((n, 3), f64::NAN);
        let mut std = Array2::<f64>::from_elem((n, 3), f64::NAN);
        let mut status = Vec::with_capacity(n);
        for i in 0..n {
            let mut views = Vec::new();
            let mut failure = None;
            for c in 0..cams.len() {
                let (x, y) = (arr[[c, i, 0]], arr[[c, i, 1]]);
                if x.is_nan() || y.is_nan() {
                    continue;
                }
                match primas_recon::View::new(&cams, c, nalgebra::Vector2::new(x, y)) {
                    Ok(v) => views.push(v),
                    Err(e) => failure = Some(e),
                }
            }
            let result = match failure {
                Some(e) => Err(e),
                None if midpoints => primas_recon::pairwise_midpoints(&rig, &views)
                    .map(|(p, _)| (p, nalgebra::Matrix3::from_element(f64::NAN))),
                None => primas_recon::triangulate(&rig, &views, &opts).map(|t| (t.position, t.covariance)),
            };
            match result {
                Ok((position, covariance)) => {
                    for k in 0..3 {
                        out[[i, k]] = position[k];
                        std[[i, k]] = covariance[(k, k)].sqrt();
                    }
                    status.push("ok");
                }
                Err(e) => status.push(e.code()),
            }
        }
        (out, std, status)
    });
    let points = out.into_pyarray(py).into_any();
    match (return_std, return_status) {
        (false, false) => Ok(points),
        (true, false) => Ok((points, std.into_pyarray(py)).into_pyobject(py)?.into_any()),
        (false, true) => Ok((points, status).into_pyobject(py)?.into_any()),
        (true, true) => Ok((points, std.into_pyarray(py), status).into_pyobject(py)?.into_any()),
    }
}

/// The result of [`reconstruct`]: tracked 3D markers.
#[pyclass(name = "Reconstruction", module = "primas", frozen)]
pub(crate) struct PyReconstruction {
    pub(crate) points: Vec<f64>,
    pub(crate) frames: usize,
    pub(crate) tracks: usize,
    pub(crate) track_ids: Vec<u64>,
    pub(crate) used: Vec<u64>,
    pub(crate) unused: Vec<u64>,
}

#[pymethods]
impl PyReconstruction {
    /// (F, T, 3) float64: track k's position in frame f, NaN where it was not seen.
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let a = numpy::ndarray::Array3::from_shape_vec((self.frames, self.tracks, 3), self.points.clone())
            .map_err(|e| value_error(e.to_string()))?;
        Ok(a.into_pyarray(py).into_any())
    }

    /// (T,) track ids, the columns of `points`.
    #[getter]
    fn track_ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        PyArray1::from_vec(py, self.track_ids.clone())
    }

    /// (F,) number of 2D centres used in a 3D point, per frame.
    #[getter]
    fn centres_used<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        PyArray1::from_vec(py, self.used.clone())
    }

    /// (F,) number of 2D centres not used, per frame.
    #[getter]
    fn centres_unused<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        PyArray1::from_vec(py, self.unused.clone())
    }

    fn __repr__(&self) -> String {
        format!("Reconstruction({} frames, {} tracks)", self.frames, self.tracks)
    }
}

/// Reconstructs and tracks unlabeled markers: `frames[f][c]` is camera c's (n, 2) centres.
/// `threads` > 1 runs each frame of 1,000 centres or more on that many threads (the same
/// tracks, bit for bit).
#[pyfunction]
#[pyo3(signature = (cameras, frames, rate_hz = 100.0, sigma = None, max_gap = 10, threads = 1, min_views = 2))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn reconstruct(
    py: Python<'_>,
    cameras: &Bound<'_, PyAny>,
    frames: &Bound<'_, PyAny>,
    rate_hz: f64,
    sigma: Option<f64>,
    max_gap: usize,
    threads: usize,
    min_views: usize,
) -> PyResult<PyReconstruction> {
    if !(1..=256).contains(&threads) {
        return Err(value_error(format!("threads: {threads} must be 1 to 256")));
    }
    let mut cams = cameras_from_list(cameras)?;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(value_error(format!("rate_hz: {rate_hz} must be positive")));
    }
    let mut seq: Vec<Vec<Vec<nalgebra::Vector2<f64>>>> = Vec::new();
    for (f, frame) in frames.try_iter().map_err(|_| value_error("frames: expected a list of frames"))?.enumerate() {
        let frame = frame?;
        let mut per_cam = Vec::new();
        for (c, item) in
            frame.try_iter().map_err(|_| value_error(format!("frames[{f}]: expected a list over cameras")))?.enumerate()
        {
            let a = float_array(py, &format!("frames[{f}][{c}]"), &item?)?;
            let ok = (a.ndim() == 2 && a.shape()[1] == 2) || a.is_empty();
            if !ok {
                return Err(value_error(format!("frames[{f}][{c}]: expected shape (n, 2), got {:?}", a.shape())));
            }
            if a.iter().any(|v| !v.is_finite()) {
                return Err(value_error(format!("frames[{f}][{c}]: NaN or infinity in the centres")));
            }
            per_cam.push(
                (0..a.len() / 2)
                    .map(|i| {
                        nalgebra::Vector2::new(
                            a.as_slice().map_or(0.0, |s| s[2 * i]),
                            a.as_slice().map_or(0.0, |s| s[2 * i + 1]),
                        )
                    })
                    .collect(),
            );
        }
        if per_cam.len() != cams.len() {
            return Err(value_error(format!(
                "frames[{f}]: {} cameras given, the rig has {}",
                per_cam.len(),
                cams.len()
            )));
        }
        seq.push(per_cam);
    }
    let s = noise_per_camera(&mut cams, sigma)?;
    let s = cams.iter().filter_map(|c| c.residual_rms_px).fold(s, f64::max);
    let options = primas_recon::TrackerOptions {
        rate_hz,
        max_gap_frames: max_gap,
        correspond: primas_recon::CorrespondOptions {
            threads,
            min_views,
            ..primas_recon::CorrespondOptions::for_noise(s)
        },
        ..Default::default()
    };
    options.correspond.validate(&cams).map_err(value_error)?;
    let rec = py.detach(|| primas_recon::reconstruct(&cams, &seq, options));
    let tracks = rec.track_ids.len();
    let mut points = Vec::with_capacity(seq.len() * tracks * 3);
    for row in &rec.points {
        for p in row {
            match p {
                Some(p) => points.extend_from_slice(&[p.x, p.y, p.z]),
                None => points.extend_from_slice(&[f64::NAN; 3]),
            }
        }
    }
    Ok(PyReconstruction {
        points,
        frames: seq.len(),
        tracks,
        track_ids: rec.track_ids,
        used: rec.reports.iter().map(|r| r.centres_used as u64).collect(),
        unused: rec.reports.iter().map(|r| r.centres_unused as u64).collect(),
    })
}

/// The simulator's walking person seen by a ring of PRIMAS cameras (for tests, examples and
/// benchmarks); with `people`, a group on two lanes (markers `P1:LFHD`, …), with `hands`
/// nine markers more on each hand, 1.7 cm apart. Returns a dict: `cameras` (true cameras),
/// `frames` (`frames[f][c]` = (n, 2) noisy centres), `labels` (`labels[f][c]` = (n,) marker
/// index of each centre: ground truth the firmware does not send), `truth` ((F, M, 3)
/// marker positions, m), `names` (the M marker names, the columns of `truth`).
#[pyfunction]
#[pyo3(signature = (cameras = 6, frames = 1000, noise = 0.1, seed = 1, people = 1, hands = false))]
pub(crate) fn sim_walk(
    py: Python<'_>,
    cameras: usize,
    frames: usize,
    noise: f64,
    seed: u64,
    people: usize,
    hands: bool,
) -> PyResult<Bound<'_, pyo3::types::PyDict>> {
    if !(2..=32).contains(&cameras) {
        return Err(value_error(format!("cameras: {cameras} is outside 2..=32")));
    }
    if !(1..=8).contains(&people) {
        return Err(value_error(format!("people: {people} is outside 1..=8")));
    }
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(value_error(format!("noise: {noise} must be a non-negative number of pixels")));
    }
    let volume = primas_sim::Volume::cube_on_floor(3.0);
    let rig = primas_sim::Rig::around(
        cameras,
        primas_sim::Sensor::primas(60.0),
        &volume,
        primas_sim::RingLayout::default(),
        seed,
    );
    let walkers = primas_sim::Walkers { people, hands, path_radius: 1.0 };
    let scene = primas_sim::walkers_scene(&volume, &walkers, frames, rig.rate_hz, seed);
    let settings = primas_sim::ObserveSettings { noise_px: noise, ..Default::default() };
    let obs = primas_sim::observe_scene(&rig, &scene, &settings, seed);
    let d = pyo3::types::PyDict::new(py);
    d.set_item("cameras", PyList::new(py, rig.cameras.into_iter().map(|inner| PyCamera { inner }))?)?;
    let frames_list = PyList::empty(py);
    let labels_list = PyList::empty(py);
    for f in &obs {
        let fl = PyList::empty(py);
        let ll = PyList::empty(py);
        for cam in f {
            let a = Array2::from_shape_fn((cam.len(), 2), |(i, j)| cam[i].pixel[j]);
            fl.append(a.into_pyarray(py))?;
            ll.append(PyArray1::from_vec(py, cam.iter().map(|o| o.marker as i64).collect()))?;
        }
        frames_list.append(fl)?;
        labels_list.append(ll)?;
    }
    d.set_item("frames", frames_list)?;
    d.set_item("labels", labels_list)?;
    let m = scene.marker_count();
    let truth = numpy::ndarray::Array3::from_shape_fn((scene.frames.len(), m, 3), |(f, k, j)| {
        scene.frames[f].markers[k].map_or(f64::NAN, |p| p[j])
    });
    d.set_item("truth", truth.into_pyarray(py))?;
    d.set_item("names", scene.marker_names.clone())?;
    Ok(d)
}
