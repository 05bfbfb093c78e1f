//! `primas.calibrate_wand`, `primas.calibrate_single_marker`, `primas.find_wand` and
//! `primas.set_world_frame`: calibration from a wand or a single marker waved through the
//! volume, and the world frame set afterwards.

use numpy::ndarray::{Array2, ArrayD};
use numpy::{IntoPyArray, PyArray2};
use primas_calib::{self as calib, Vec3};
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::cameras::{PyCamera, cameras_from_list};
use crate::{checked_array, float_array, std_dicts, value_error};

/// The result of [`calibrate_wand`] and [`calibrate_single_marker`].
#[pyclass(name = "WandCalibration", module = "primas", frozen)]
pub(crate) struct PyWandCalibration {
    pub(crate) inner: calib::wand::WandCalibration,
}

#[pymethods]
impl PyWandCalibration {
    /// The calibrated cameras (world frame = the reference camera's, as given).
    #[getter]
    fn cameras<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        PyList::new(py, self.inner.cameras.iter().map(|c| PyCamera { inner: c.clone() }))
    }

    /// RMS reprojection distance per camera, px (as OpenCV reports it).
    #[getter]
    fn rms(&self) -> Vec<f64> {
        self.inner.rms_px.clone()
    }

    /// (mean, std) of the first-to-last marker distance triangulated frame by frame with the
    /// calibrated cameras; `100 * std / mean` is Argus/easyWand's wand score. `None` for one marker.
    #[getter]
    fn wand_length(&self) -> Option<(f64, f64)> {
        self.inner.wand_length
    }

    /// The wand's marker positions, with the estimates of those given as NaN.
    #[getter]
    fn wand_positions(&self) -> Vec<f64> {
        self.inner.positions.clone()
    }

    /// Argus/easyWand's wand score, `100 * std / mean` of the wand length (≤ 1 is good).
    #[getter]
    fn wand_score(&self) -> Option<f64> {
        self.inner.wand_length.map(|(m, s)| 100.0 * s / m)
    }

    #[getter]
    fn frames_used(&self) -> usize {
        self.inner.frames_used
    }

    /// Frames the cameras were first solved from: all used frames, or for a studio-sized
    /// problem an even selection, before every frame was solved together.
    #[getter]
    fn frames_solved(&self) -> usize {
        self.inner.frames_solved
    }

    /// Frames with observations that could not be used (fewer than two cameras, or not
    /// triangulable with the initial cameras).
    #[getter]
    fn frames_dropped(&self) -> usize {
        self.inner.frames_dropped
    }

    /// Frames with a residual beyond 5 sigma (turned down by the robust loss).
    #[getter]
    fn frames_downweighted(&self) -> usize {
        self.inner.frames_downweighted
    }

    /// Indices (into the observations given) set aside as outliers: farther from the
    /// solution than 4.5 sigma of their camera's residuals (`outlier_threshold_px`).
    #[getter]
    fn outliers(&self) -> Vec<usize> {
        self.inner.outliers.clone()
    }

    /// (frame, camera) pairs whose wand-end labels were found swapped and used reversed.
    #[getter]
    fn swapped(&self) -> Vec<(usize, usize)> {
        self.inner.swapped.clone()
    }

    /// Per camera, the residual beyond which an observation is an outlier, px.
    #[getter]
    fn outlier_threshold_px(&self) -> Vec<f64> {
        self.inner.outlier_threshold_px.clone()
    }

    /// Whether the scale is known (a stick, or one marker with `known_length`).
    #[getter]
    fn scale_known(&self) -> bool {
        self.inner.scale_known
    }

    /// Per camera, the standard deviation of each free parameter (rx, ry, rz in rad,
    /// tx, ty, tz, and fx, fy, cx, cy, k1, ... when the interior was refined).
    #[getter]
    fn std<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        std_dicts(py, &self.inner.std)
    }

    /// (C, 3) standard deviation of each projection centre along the world axes (zero for the
    /// reference camera).
    #[getter]
    fn centre_std<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c = &self.inner.centre_std;
        Array2::from_shape_fn((c.len(), 3), |(i, j)| c[i][j]).into_pyarray(py)
    }

    /// (F, 2, 3): per input frame the stick's first marker and unit direction (eq. 8); NaN
    /// for frames not used.
    #[getter]
    fn sticks<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let s = &self.inner.sticks;
        numpy::ndarray::Array3::from_shape_fn((s.len(), 2, 3), |(f, k, j)| {
            s[f].map_or(f64::NAN, |p| if k == 0 { p.origin[j] } else { p.direction[j] })
        })
        .into_pyarray(py)
        .into_any()
    }

    #[getter]
    fn iterations(&self) -> usize {
        self.inner.report.iterations.len()
    }

    /// Robust cost after each accepted iteration, starting value first.
    #[getter]
    fn cost_history(&self) -> Vec<f64> {
        let r = &self.inner.report;
        std::iter::once(r.initial_cost).chain(r.iterations.iter().filter(|i| i.accepted).map(|i| i.cost)).collect()
    }

    fn __repr__(&self) -> String {
        let score = self.wand_score().map_or(String::new(), |s| format!(", wand score {s:.3}"));
        format!(
            "WandCalibration({} cameras, {} frames used, {} dropped, rms {:?} px{score})",
            self.inner.cameras.len(),
            self.inner.frames_used,
            self.inner.frames_dropped,
            self.inner.rms_px
        )
    }
}

pub(crate) fn wand_options(
    cameras: usize,
    reference_camera: usize,
    refine_interior: bool,
    loss: &str,
    loss_scale: f64,
    start: &str,
    max_iterations: usize,
    inlier_threshold_px: Option<f64>,
    (fixed_aspect, interior_groups, fixed): (bool, Option<Vec<usize>>, Vec<String>),
) -> PyResult<calib::wand::WandOptions> {
    let fixed_interior = crate::plate::fixed_interior(&fixed)?;
    if let Some(g) = &interior_groups
        && g.len() != cameras
    {
        return Err(value_error(format!("interior_groups: {} labels for {cameras} cameras", g.len())));
    }
    if let Some(t) = inlier_threshold_px
        && !(t.is_finite() && t > 0.0)
    {
        return Err(value_error(format!("inlier_threshold_px: {t} is not a positive number of pixels")));
    }
    if reference_camera >= cameras {
        return Err(value_error(format!("reference_camera: {reference_camera} is not one of the {cameras} cameras")));
    }
    if !(loss_scale.is_finite() && loss_scale > 0.0) {
        return Err(value_error(format!("loss_scale: {loss_scale} is not a positive number of pixels")));
    }
    let loss = match loss {
        "huber" => calib::lsq::Loss::Huber(loss_scale),
        "cauchy" => calib::lsq::Loss::Cauchy(loss_scale),
        "linear" | "squared" => calib::lsq::Loss::Squared,
        l => return Err(value_error(format!("loss: {l:?} is not \"huber\", \"cauchy\" or \"linear\""))),
    };
    let start_from_given = match start {
        "automatic" => false,
        "given" => true,
        s => return Err(value_error(format!("start: {s:?} is not \"automatic\" or \"given\""))),
    };
    let mut options = calib::wand::WandOptions {
        reference_camera,
        refine_interior: refine_interior || fixed_aspect || interior_groups.is_some(),
        start_from_given,
        inlier_threshold_px,
        fixed_aspect,
        interior_groups,
        fixed_interior,
        ..Default::default()
    };
    options.solve.loss = loss;
    options.solve.max_iterations = max_iterations;
    Ok(options)
}

/// Reads an (F, C, K, 2) array (NaN rows unseen) into observations.
pub(crate) fn stick_observations(
    py: Python<'_>,
    name: &str,
    obj: &Bound<'_, PyAny>,
    cameras: usize,
    markers: Option<usize>,
) -> PyResult<Vec<calib::wand::StickObservation>> {
    let mut a = float_array(py, name, obj)?;
    if markers.is_none() && a.ndim() == 3 {
        a = a.insert_axis(numpy::ndarray::Axis(2));
    }
    let shape = a.shape().to_vec();
    let k = markers.unwrap_or(1);
    if shape.len() != 4 || shape[1] != cameras || shape[2] != k || shape[3] != 2 {
        let want = if markers.is_some() { format!("(F, {cameras}, {k}, 2)") } else { format!("(F, {cameras}, 2)") };
        return Err(value_error(format!("{name}: expected shape {want}, got {shape:?}")));
    }
    let mut out = Vec::new();
    for f in 0..shape[0] {
        for c in 0..cameras {
            for m in 0..k {
                let (x, y) = (a[[f, c, m, 0]], a[[f, c, m, 1]]);
                if x.is_nan() || y.is_nan() {
                    continue;
                }
                if !(x.is_finite() && y.is_finite()) {
                    return Err(value_error(format!("{name}[{f}, {c}, {m}]: infinity")));
                }
                out.push(calib::wand::StickObservation {
                    frame: f,
                    camera: c,
                    marker: m,
                    pixel: nalgebra::Vector2::new(x, y),
                });
            }
        }
    }
    Ok(out)
}

/// Stick (wand) calibration, the paper's eq. 8: `cameras` give the interiors (known) and
/// the reference camera's exterior (the coordinate system); `observations` (F, C, K, 2)
/// labelled wand marker centres with NaN where unseen; `wand` (K,) marker positions along
/// the stick, metres (NaN for one to estimate: `.wand_positions` gives it). No starting exterior is needed for the other cameras. With
/// `refine_interior=True` all interiors and distortions are refined too (full mode). With a
/// two-marker wand whose ends are not labelled consistently, pass `unordered=True`.
/// `start="given"` refines the given exteriors instead of the automatic start;
/// `max_iterations=0` returns the start itself. `fixed_aspect=True` refines one focal
/// length per camera (fy moves with fx, as easyWand does); `interior_groups` (a label per
/// camera, e.g. `[0, 0, 0]`) makes cameras of one model share their interior. Both imply
/// `refine_interior`. `fixed`: interior parameters held where they are when interiors are
/// refined ("cx", "k3", "k4", …; e.g. a rational model's denominator). Through refractive
/// windows `refine_window` estimates the glass's position (one for the cameras behind one
/// glass) and `refine_object_index` the object medium's index (one for every window).
#[pyfunction]
#[pyo3(signature = (cameras, observations, wand, reference_camera = 0, refine_interior = false, loss = "huber", loss_scale = 1.0, unordered = false, start = "automatic", max_iterations = 300, inlier_threshold_px = None, fixed_aspect = false, interior_groups = None, refine_window = false, refine_object_index = false, fixed = Vec::new()))]
// Python's keyword arguments, each a switch of the calibration.
#[allow(clippy::too_many_arguments, clippy::fn_params_excessive_bools)]
pub(crate) fn calibrate_wand(
    py: Python<'_>,
    cameras: &Bound<'_, PyAny>,
    observations: &Bound<'_, PyAny>,
    wand: &Bound<'_, PyAny>,
    reference_camera: usize,
    refine_interior: bool,
    loss: &str,
    loss_scale: f64,
    unordered: bool,
    start: &str,
    max_iterations: usize,
    inlier_threshold_px: Option<f64>,
    fixed_aspect: bool,
    interior_groups: Option<Vec<usize>>,
    refine_window: bool,
    refine_object_index: bool,
    fixed: Vec<String>,
) -> PyResult<PyWandCalibration> {
    let cams = cameras_from_list(cameras)?;
    let positions: Vec<f64> = float_array(py, "wand", wand)?.iter().copied().collect();
    if let Some(i) = positions.iter().position(|p| p.is_infinite()) {
        return Err(value_error(format!("wand[{i}]: infinity (NaN marks an unknown position)")));
    }
    if positions.len() < 2 {
        return Err(value_error(format!("wand: {} marker position(s); a wand needs two or more", positions.len())));
    }
    if unordered && positions.len() != 2 {
        return Err(value_error(
            "unordered: only a two-marker wand needs its order resolved (find_wand orders longer ones)",
        ));
    }
    let mut options = wand_options(
        cams.len(),
        reference_camera,
        refine_interior,
        loss,
        loss_scale,
        start,
        max_iterations,
        inlier_threshold_px,
        (fixed_aspect, interior_groups, fixed),
    )?;
    options.refine_window = refine_window;
    options.refine_object_index = refine_object_index;
    let mut obs = stick_observations(py, "observations", observations, cams.len(), Some(positions.len()))?;
    let result = py
        .detach(|| {
            if unordered {
                obs = calib::wand::order_two_marker_wand(&cams, &obs, reference_camera, options.inlier_threshold_px).0;
            }
            calib::wand::calibrate_wand(&cams, &obs, &positions, &options)
        })
        .map_err(|e| value_error(e.to_string()))?;
    Ok(PyWandCalibration { inner: result })
}

/// Single-marker calibration (the paper's ref. [10]): one marker moved through the volume
/// at unknown positions, `observations` (F, C, 2) with NaN where unseen; interiors known.
/// `known_length=(frame_a, frame_b, metres)` sets the scale from the distance between the
/// marker's positions in two frames; without it the scale is arbitrary (reference camera to
/// its first linked camera = 1) and `.scale_known` is False. `fixed_aspect`,
/// `interior_groups` and `fixed` as for `calibrate_wand`.
#[pyfunction]
#[pyo3(signature = (cameras, observations, reference_camera = 0, known_length = None, refine_interior = false, loss = "huber", loss_scale = 1.0, start = "automatic", max_iterations = 300, inlier_threshold_px = None, fixed_aspect = false, interior_groups = None, fixed = Vec::new()))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn calibrate_single_marker(
    py: Python<'_>,
    cameras: &Bound<'_, PyAny>,
    observations: &Bound<'_, PyAny>,
    reference_camera: usize,
    known_length: Option<(usize, usize, f64)>,
    refine_interior: bool,
    loss: &str,
    loss_scale: f64,
    start: &str,
    max_iterations: usize,
    inlier_threshold_px: Option<f64>,
    fixed_aspect: bool,
    interior_groups: Option<Vec<usize>>,
    fixed: Vec<String>,
) -> PyResult<PyWandCalibration> {
    let cams = cameras_from_list(cameras)?;
    let options = wand_options(
        cams.len(),
        reference_camera,
        refine_interior,
        loss,
        loss_scale,
        start,
        max_iterations,
        inlier_threshold_px,
        (fixed_aspect, interior_groups, fixed),
    )?;
    let obs = stick_observations(py, "observations", observations, cams.len(), None)?;
    let known = known_length.map(|(a, b, length)| calib::wand::KnownLength { frames: (a, b), length });
    let result = py
        .detach(|| calib::wand::calibrate_single_marker(&cams, &obs, known, &options))
        .map_err(|e| value_error(e.to_string()))?;
    Ok(PyWandCalibration { inner: result })
}

/// Finds the wand among one view's unlabeled centres: `points` (N, 2) or (N, 3) (what
/// `detect` returns; only x, y are used), `wand` (K,) marker positions along the stick.
/// Returns (K, 2) pixels in wand-marker order, or `None` when the wand is not found
/// unambiguously. Three or more markers with unequal spacing are ordered by the spacing; a
/// two-marker wand is returned in image order when exactly two points are given (pass
/// `unordered=True` to `calibrate_wand` to resolve it across cameras).
#[pyfunction]
pub(crate) fn find_wand<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    wand: &Bound<'py, PyAny>,
) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    let pts = float_array(py, "points", points)?;
    if pts.ndim() != 2 || !(pts.shape()[1] == 2 || pts.shape()[1] == 3) {
        return Err(value_error(format!("points: expected shape (N, 2) or (N, 3), got {:?}", pts.shape())));
    }
    if let Some(i) = pts.iter().position(|v| !v.is_finite()) {
        return Err(value_error(format!("points: element {i} is not finite")));
    }
    let positions: Vec<f64> = checked_array(py, "wand", wand, &[None], "(K,)")?.iter().copied().collect();
    let centres: Vec<nalgebra::Vector2<f64>> =
        (0..pts.shape()[0]).map(|i| nalgebra::Vector2::new(pts[[i, 0]], pts[[i, 1]])).collect();
    let ids = match positions.len() {
        0 | 1 => {
            return Err(value_error(format!("wand: {} marker position(s); a wand needs two or more", positions.len())));
        }
        2 => (centres.len() == 2).then(|| vec![0, 1]),
        _ => calib::wand::find_wand(&centres, &positions),
    };
    Ok(ids.map(|ids| Array2::from_shape_fn((ids.len(), 2), |(m, j)| centres[ids[m]][j]).into_pyarray(py)))
}

/// Moves cameras into a user's world frame: `measured` (N, 3) points triangulated with
/// `cameras` (e.g. an L-frame's markers), `design` (N, 3) the same points in the wanted
/// frame (N ≥ 3, not collinear). Returns (cameras, rms) with the fit's RMS distance.
#[pyfunction]
pub(crate) fn set_world_frame<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    measured: &Bound<'py, PyAny>,
    design: &Bound<'py, PyAny>,
) -> PyResult<(Bound<'py, PyList>, f64)> {
    let cams = cameras_from_list(cameras)?;
    let m = checked_array(py, "measured", measured, &[None, Some(3)], "(N, 3)")?;
    let d = checked_array(py, "design", design, &[Some(m.shape()[0]), Some(3)], &format!("({}, 3)", m.shape()[0]))?;
    let rows = |a: &ArrayD<f64>| -> Vec<Vec3> {
        (0..a.shape()[0]).map(|i| Vec3::new(a[[i, 0]], a[[i, 1]], a[[i, 2]])).collect()
    };
    let (moved, rms) = calib::geometry::align_to_world(&cams, &rows(&m), &rows(&d))
        .ok_or_else(|| value_error("measured: fewer than three points, or all on one line: they cannot fix a frame"))?;
    Ok((PyList::new(py, moved.into_iter().map(|c| PyCamera { inner: c }))?, rms))
}
