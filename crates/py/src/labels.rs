//! `primas.MarkerSet`, `primas.label` and `primas.rigid_body_poses`: named markers and rigid
//! bodies from tracked points, numpy in and out.

use numpy::IntoPyArray;
use numpy::ndarray::{Array1, Array2, Array3};
use primas_calib::Vec3;
use primas_recon::{LabelOptions, Labeller, LearnOptions, MarkerSet};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::{float_array, value_error};

/// A marker set: named markers, links (pairs whose distance stays within a range) and rigid
/// segments (bodies). Made by `MarkerSet.learn` from a labelled trial, or read from a
/// marker-set file (`primas markerset create` writes them).
#[pyclass(name = "MarkerSet", module = "primas", frozen)]
#[derive(Debug)]
pub struct PyMarkerSet {
    pub inner: MarkerSet,
}

/// `(F, M, 3)` positions with NaN where unseen, as `[frame][marker]`.
fn trajectories(py: Python<'_>, name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<Option<Vec3>>>> {
    let a = float_array(py, name, obj)?;
    if a.ndim() != 3 || a.shape()[2] != 3 {
        return Err(value_error(format!("{name}: expected shape (frames, markers, 3), got {:?}", a.shape())));
    }
    let (frames, markers) = (a.shape()[0], a.shape()[1]);
    let mut out = Vec::with_capacity(frames);
    for f in 0..frames {
        let mut row = Vec::with_capacity(markers);
        for m in 0..markers {
            let p = Vec3::new(a[[f, m, 0]], a[[f, m, 1]], a[[f, m, 2]]);
            if p.iter().all(|v| v.is_finite()) {
                row.push(Some(p));
            } else if p.iter().all(|v| v.is_nan()) {
                row.push(None);
            } else {
                return Err(value_error(format!(
                    "{name}[{f}, {m}]: {p:?} is partly NaN or infinite (NaN in all three means unseen)"
                )));
            }
        }
        out.push(row);
    }
    Ok(out)
}

#[pymethods]
impl PyMarkerSet {
    /// Learns a marker set from a labelled trial: `trajectories` is (F, M, 3) metres, NaN
    /// where unseen, column m being marker `names[m]`. Pairs whose distance varies by at
    /// most `max_link_range` (m) are linked; groups of three or more whose distances have
    /// an SD of at most `rigid_sd` (m) become rigid segments.
    #[staticmethod]
    #[pyo3(signature = (names, trajectories, name = "markerset", rigid_sd = 0.003, max_link_range = 0.06))]
    fn learn(
        py: Python<'_>,
        names: Vec<String>,
        trajectories: &Bound<'_, PyAny>,
        name: &str,
        rigid_sd: f64,
        max_link_range: f64,
    ) -> PyResult<Self> {
        let rows = self::trajectories(py, "trajectories", trajectories)?;
        if rows.first().is_some_and(|r| r.len() != names.len()) {
            return Err(value_error(format!(
                "names: {} names for {} columns of trajectories",
                names.len(),
                rows[0].len()
            )));
        }
        for (v, what) in [(rigid_sd, "rigid_sd"), (max_link_range, "max_link_range")] {
            if !(v.is_finite() && v > 0.0) {
                return Err(value_error(format!("{what}: {v} must be a positive length")));
            }
        }
        let options = LearnOptions { rigid_sd, max_link_range, ..LearnOptions::default() };
        let inner = MarkerSet::learn(name, &names, &rows, &options);
        inner.model().map_err(|(field, problem)| value_error(format!("{field}: {problem}")))?;
        Ok(PyMarkerSet { inner })
    }

    /// Reads a marker-set file.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        if !path.exists() {
            return Err(pyo3::exceptions::PyFileNotFoundError::new_err(path.display().to_string()));
        }
        MarkerSet::load(&path).map(|inner| PyMarkerSet { inner }).map_err(|e| value_error(e.to_string()))
    }

    /// Parses a marker set from its JSON text.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        MarkerSet::from_json(text, std::path::Path::new("(text)"))
            .map(|inner| PyMarkerSet { inner })
            .map_err(|e| value_error(e.to_string()))
    }

    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        std::fs::write(&path, self.inner.to_json())
            .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", path.display())))
    }

    /// The marker names, in column order.
    #[getter]
    fn markers(&self) -> Vec<String> {
        self.inner.markers.clone()
    }

    /// The rigid segments: a list of dicts `{name, markers, positions (K, 3), tolerance}`.
    #[getter]
    fn segments<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for s in &self.inner.segments {
            let d = PyDict::new(py);
            d.set_item("name", &s.name)?;
            d.set_item("markers", &s.markers)?;
            let positions = Array2::from_shape_fn((s.positions.len(), 3), |(i, j)| s.positions[i][j]);
            d.set_item("positions", positions.into_pyarray(py))?;
            d.set_item("tolerance", s.tolerance)?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// Number of links.
    #[getter]
    fn link_count(&self) -> usize {
        self.inner.links.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "MarkerSet({:?}: {} markers, {} links, {} segments)",
            self.inner.name,
            self.inner.markers.len(),
            self.inner.links.len(),
            self.inner.segments.len()
        )
    }
}

/// Labels tracked points with a marker set. `points` is (F, T, 3): track t's position in
/// frame f, NaN where unseen (`Reconstruction.points`). Returns `(labelled, track_of)`:
/// (F, M, 3) positions of marker m (the set's order), NaN where it was not seen or not
/// labelled, and (F, M) int64 the track each came from (−1 for none). Ambiguous stretches
/// stay unlabelled rather than wrong.
#[pyfunction]
#[pyo3(signature = (markerset, points, margin = 0.005))]
pub fn label<'py>(
    py: Python<'py>,
    markerset: &PyMarkerSet,
    points: &Bound<'py, PyAny>,
    margin: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    if !(margin.is_finite() && margin > 0.0) {
        return Err(value_error(format!("margin: {margin} must be a positive length")));
    }
    let rows = trajectories(py, "points", points)?;
    let options = LabelOptions { margin, ..LabelOptions::default() };
    let labeller = Labeller::new(&markerset.inner, options).map_err(value_error)?;
    let markers = markerset.inner.markers.len();
    let (labelled, track_of) = py.detach(|| {
        let input: Vec<Vec<(u64, Vec3)>> =
            rows.iter().map(|r| r.iter().enumerate().filter_map(|(t, p)| p.map(|p| (t as u64, p))).collect()).collect();
        let labels = primas_recon::label_trial(&labeller, &input);
        let mut labelled = Array3::from_elem((rows.len(), markers, 3), f64::NAN);
        let mut track_of = Array2::from_elem((rows.len(), markers), -1i64);
        for (f, (frame, l)) in input.iter().zip(&labels).enumerate() {
            for ((track, p), m) in frame.iter().zip(l) {
                if let Some(m) = *m {
                    for k in 0..3 {
                        labelled[[f, m, k]] = p[k];
                    }
                    track_of[[f, m]] = *track as i64;
                }
            }
        }
        (labelled, track_of)
    });
    Ok((labelled.into_pyarray(py).into_any(), track_of.into_pyarray(py).into_any()))
}

/// The pose of every rigid segment of `markerset` per frame, from `labelled` (F, M, 3)
/// marker positions (NaN where unseen; `label`'s output). `sigma` is each marker
/// position's standard deviation (m, isotropic), for the pose covariance; without it the
/// fit's own scatter is used (four or more markers). Returns `{segment name: dict}` with
/// `position` (F, 3), `rotation` (F, 3, 3) (world = R · body + position), `quaternion_xyzw`
/// (F, 4), `euler_xyz_deg` (F, 3), `rms` (F,), `markers_used` (F,), `position_sd` (F, 3),
/// `rotation_sd_deg` (F, 3); NaN where a frame has fewer than 3 of the body's markers.
#[pyfunction]
#[pyo3(signature = (markerset, labelled, sigma = None))]
pub fn rigid_body_poses<'py>(
    py: Python<'py>,
    markerset: &PyMarkerSet,
    labelled: &Bound<'py, PyAny>,
    sigma: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let rows = trajectories(py, "labelled", labelled)?;
    let model = markerset.inner.model().map_err(|(f, p)| value_error(format!("{f}: {p}")))?;
    if rows.first().is_some_and(|r| r.len() != model.names.len()) {
        return Err(value_error(format!(
            "labelled: {} columns, the marker set has {} markers",
            rows[0].len(),
            model.names.len()
        )));
    }
    if let Some(s) = sigma
        && !(s.is_finite() && s > 0.0)
    {
        return Err(value_error(format!("sigma: {s} must be a positive length")));
    }
    let out = PyDict::new(py);
    let n = rows.len();
    for seg in &model.segments {
        let mut position = Array2::from_elem((n, 3), f64::NAN);
        let mut rotation = Array3::from_elem((n, 3, 3), f64::NAN);
        let mut quaternion = Array2::from_elem((n, 4), f64::NAN);
        let mut euler = Array2::from_elem((n, 3), f64::NAN);
        let mut rms = Array1::from_elem(n, f64::NAN);
        let mut used = Array1::from_elem(n, 0i64);
        let mut position_sd = Array2::from_elem((n, 3), f64::NAN);
        let mut rotation_sd = Array2::from_elem((n, 3), f64::NAN);
        for (f, row) in rows.iter().enumerate() {
            let cov = nalgebra::Matrix3::identity() * sigma.map_or(1.0, |s| s * s);
            let observed: Vec<Option<(Vec3, nalgebra::Matrix3<f64>)>> =
                seg.markers.iter().map(|&m| row[m].map(|p| (p, cov))).collect();
            let Ok(fit) = primas_recon::fit_body(&seg.positions, &observed) else { continue };
            let k = fit.markers_used;
            let covariance = if sigma.is_some() { Some(fit.covariance) } else { fit.a_posteriori_covariance() };
            let var = |i: usize| covariance.map_or(f64::NAN, |c| c[(i, i)]);
            for i in 0..3 {
                position[[f, i]] = fit.pose.translation[i];
                for j in 0..3 {
                    rotation[[f, i, j]] = fit.pose.rotation[(i, j)];
                }
                euler[[f, i]] = fit.pose.euler_xyz_deg()[i];
                position_sd[[f, i]] = var(3 + i).sqrt();
                rotation_sd[[f, i]] = var(i).sqrt().to_degrees();
            }
            for (i, q) in fit.pose.quaternion_xyzw().iter().enumerate() {
                quaternion[[f, i]] = *q;
            }
            rms[f] = fit.rms;
            used[f] = k as i64;
        }
        let d = PyDict::new(py);
        d.set_item("position", position.into_pyarray(py))?;
        d.set_item("rotation", rotation.into_pyarray(py))?;
        d.set_item("quaternion_xyzw", quaternion.into_pyarray(py))?;
        d.set_item("euler_xyz_deg", euler.into_pyarray(py))?;
        d.set_item("rms", rms.into_pyarray(py))?;
        d.set_item("markers_used", used.into_pyarray(py))?;
        d.set_item("position_sd", position_sd.into_pyarray(py))?;
        d.set_item("rotation_sd_deg", rotation_sd.into_pyarray(py))?;
        out.set_item(&seg.name, d)?;
    }
    Ok(out)
}
