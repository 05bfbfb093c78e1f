//! `primas.Camera`, `primas.load_cameras` and `primas.save_cameras`: the one camera model
//! and its files.

use nalgebra::Matrix3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use primas_calib::{self as calib, Vec3};
use pyo3::exceptions::PyFileNotFoundError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::{checked_array, float_array, value_error, vec3};

/// A calibrated camera in OpenCV's conventions: `X_cam = R·X + t` with `R` from `rvec`,
/// `K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]` (the skew `s` almost always 0),
/// `dist = [k1, k2, p1, p2, k3]`.
#[pyclass(name = "Camera", module = "primas", frozen)]
#[derive(Clone)]
pub(crate) struct PyCamera {
    pub(crate) inner: calib::Camera,
}

#[pymethods]
impl PyCamera {
    #[new]
    #[pyo3(signature = (width, height, K, dist, rvec, tvec, name = None, fisheye = false))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        width: i64,
        height: i64,
        K: &Bound<'_, PyAny>,
        dist: &Bound<'_, PyAny>,
        rvec: &Bound<'_, PyAny>,
        tvec: &Bound<'_, PyAny>,
        name: Option<String>,
        fisheye: bool,
    ) -> PyResult<Self> {
        let size = |n: &str, v: i64| {
            u32::try_from(v)
                .ok()
                .filter(|v| *v > 0)
                .ok_or_else(|| value_error(format!("{n}: {v} must be a positive pixel count")))
        };
        let (width, height) = (size("width", width)?, size("height", height)?);
        let k = checked_array(py, "K", K, &[Some(3), Some(3)], "(3, 3)")?;
        if k[[1, 0]] != 0.0 || k[[2, 0]] != 0.0 || k[[2, 1]] != 0.0 || k[[2, 2]] != 1.0 {
            return Err(value_error("K: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]".to_string()));
        }
        if k[[0, 0]] <= 0.0 || k[[1, 1]] <= 0.0 {
            return Err(value_error(format!("K: fx = {} and fy = {} must be positive", k[[0, 0]], k[[1, 1]])));
        }
        let d = float_array(py, "dist", dist)?;
        let d: Vec<f64> = d.iter().copied().collect();
        if d.iter().any(|x| !x.is_finite()) {
            return Err(value_error(format!("dist: {d:?} contains NaN or infinity")));
        }
        if fisheye && d.len() > 4 {
            return Err(value_error(format!(
                "dist: {} coefficients; OpenCV's fisheye model has 4 (k1, k2, k3, k4)",
                d.len()
            )));
        }
        if matches!(d.len(), 6 | 7 | 9..=11 | 13) || d.len() > 14 {
            return Err(value_error(format!(
                "dist: {} coefficients; OpenCV's vectors have 4, 5, 8, 12 or 14 (or fewer: the rest 0)",
                d.len()
            )));
        }
        if d.len() > 8 && d[8..].iter().any(|x| *x != 0.0) {
            return Err(value_error(format!(
                "dist: {} coefficients given; k1, k2, p1, p2, k3 and the rational k4, k5, k6 are modelled, \
                 OpenCV's thin-prism and tilted terms are not (the rest must be 0)",
                d.len()
            )));
        }
        let kmat = Matrix3::from_fn(|r, c| k[[r, c]]);
        let mut inner = calib::Camera::from_opencv(
            name.unwrap_or_else(|| "cam".into()),
            width,
            height,
            &kmat,
            &d,
            vec3(py, "rvec", rvec)?,
            vec3(py, "tvec", tvec)?,
        );
        // The coefficients given say which a calibration from this camera estimates.
        if fisheye {
            inner.interior.distortion = calib::Distortion::fisheye(&d);
            inner.interior.model = calib::DistortionModel::Fisheye;
        } else if d.len() > 5 {
            inner.interior.model = calib::DistortionModel::Rational;
        } else if d.len() > 2 && inner.interior.model == calib::DistortionModel::Radial2 {
            inner.interior.model = calib::DistortionModel::BrownConrady;
        }
        Ok(PyCamera { inner })
    }

    /// Projects world points (N, 3) to pixels (N, 2); a (3,) point gives a (2,) pixel.
    /// Points not in front of the camera give NaN rows.
    fn project<'py>(&self, py: Python<'py>, points: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let arr = float_array(py, "points", points)?;
        let single = arr.ndim() == 1;
        let arr = if single {
            arr.into_shape_with_order(vec![1, 3])
                .map_err(|_| value_error("points: a single point must have 3 coordinates"))?
        } else {
            arr
        };
        let arr = checked_array(py, "points", &arr.into_pyarray(py).into_any(), &[None, Some(3)], "(N, 3)")?;
        let n = arr.shape()[0];
        let out = py.detach(|| {
            let mut out = Array2::<f64>::from_elem((n, 2), f64::NAN);
            for i in 0..n {
                if let Some(p) = self.inner.project(&Vec3::new(arr[[i, 0]], arr[[i, 1]], arr[[i, 2]])) {
                    out[[i, 0]] = p.x;
                    out[[i, 1]] = p.y;
                }
            }
            out
        });
        if single {
            Ok(PyArray1::from_vec(py, vec![out[[0, 0]], out[[0, 1]]]).into_any())
        } else {
            Ok(out.into_pyarray(py).into_any())
        }
    }

    #[getter]
    #[allow(non_snake_case)]
    fn K<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let k = self.inner.interior.k_matrix();
        Array2::from_shape_fn((3, 3), |(r, c)| k[(r, c)]).into_pyarray(py)
    }

    #[getter]
    fn dist<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.interior.distortion.to_opencv())
    }

    /// The normalised `(x′, y′)` the distortion is centred on: `(0, 0)`, the principal point,
    /// unless the camera came from a file that distorts elsewhere (OpenPTV: the sensor centre).
    #[getter]
    fn distortion_centre(&self) -> (f64, f64) {
        let c = self.inner.interior.distortion_centre;
        (c.x, c.y)
    }

    #[getter]
    fn rvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.exterior.rvec().to_vec())
    }

    #[getter]
    fn tvec<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.inner.exterior.tvec().to_vec())
    }

    /// Rotation matrix R (world → camera).
    #[getter]
    #[allow(non_snake_case)]
    fn R<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let r = self.inner.exterior.rotation.matrix();
        Array2::from_shape_fn((3, 3), |(i, j)| r[(i, j)]).into_pyarray(py)
    }

    /// The projection centre in world coordinates (the paper's Xcr = −Rᵀt).
    #[getter]
    fn centre<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let c = self.inner.exterior.centre();
        PyArray1::from_vec(py, vec![c.x, c.y, c.z])
    }

    #[getter]
    fn width(&self) -> u32 {
        self.inner.width
    }

    #[getter]
    fn height(&self) -> u32 {
        self.inner.height
    }

    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// The flat refractive window the camera looks through, or None: a dict with `normal`
    /// (unit, towards the camera), `distance` (of its object-side surface along the normal,
    /// world units), `thickness`, `n_camera`, `n_window`, `n_object`.
    #[getter]
    fn window<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(w) = self.inner.window else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("normal", w.normal.to_vec())?;
        d.set_item("distance", w.distance)?;
        d.set_item("thickness", w.thickness)?;
        d.set_item("n_camera", w.n_camera)?;
        d.set_item("n_window", w.n_window)?;
        d.set_item("n_object", w.n_object)?;
        Ok(Some(d))
    }

    /// This camera looking through a flat window into another medium (a tank wall): the
    /// window's unit `normal` towards the camera, the `distance` of its object-side surface
    /// from the origin along it, its `thickness` and the three refractive indices.
    #[pyo3(signature = (normal, distance, thickness, n_camera = 1.0, n_window = 1.49, n_object = 1.333))]
    fn with_window(
        &self,
        py: Python<'_>,
        normal: &Bound<'_, PyAny>,
        distance: f64,
        thickness: f64,
        n_camera: f64,
        n_window: f64,
        n_object: f64,
    ) -> PyResult<PyCamera> {
        let n = vec3(py, "normal", normal)?;
        let norm = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(value_error(format!("normal: {n:?} is not a direction")));
        }
        let window = calib::Window {
            normal: [n[0] / norm, n[1] / norm, n[2] / norm],
            distance,
            thickness,
            n_camera,
            n_window,
            n_object,
        };
        if let Some(problem) = window.problem() {
            return Err(value_error(format!("window: {problem}")));
        }
        if window.camera_height(&self.inner.exterior.centre()) <= 0.0 {
            return Err(value_error("window: the camera is not on its camera side (the normal points away from it)"));
        }
        let mut inner = self.inner.clone();
        inner.window = Some(window);
        Ok(PyCamera { inner })
    }

    /// "radial2" (the paper's k1, k2), "brown-conrady" (OpenCV's five coefficients) or
    /// "rational" (and OpenCV's k4, k5, k6).
    #[getter]
    fn distortion_model(&self) -> &'static str {
        match self.inner.interior.model {
            calib::DistortionModel::Radial2 => "radial2",
            calib::DistortionModel::BrownConrady => "brown-conrady",
            calib::DistortionModel::Rational => "rational",
            calib::DistortionModel::Fisheye => "fisheye",
        }
    }

    /// RMS reprojection residual of the calibration that made this camera (px), if known.
    #[getter]
    fn residual_rms_px(&self) -> Option<f64> {
        self.inner.residual_rms_px
    }

    fn __repr__(&self) -> String {
        let i = &self.inner.interior;
        format!(
            "Camera(name={:?}, {}x{}, fx={:.3}, fy={:.3}, cx={:.3}, cy={:.3}, dist={:?}, centre={:?})",
            self.inner.name,
            self.inner.width,
            self.inner.height,
            i.fx,
            i.fy,
            i.cx,
            i.cy,
            i.distortion.to_opencv(),
            <[f64; 3]>::from(self.inner.exterior.centre())
        )
    }
}

pub(crate) fn cameras_from_list(cameras: &Bound<'_, PyAny>) -> PyResult<Vec<calib::Camera>> {
    let list = cameras.try_iter().map_err(|_| value_error("cameras: expected a list of primas.Camera"))?;
    list.enumerate()
        .map(|(i, item)| {
            let item = item?;
            item.cast::<PyCamera>()
                .map(|c| c.get().inner.clone())
                .map_err(|_| value_error(format!("cameras[{i}]: expected primas.Camera, got {}", item.get_type())))
        })
        .collect()
}

/// Writes cameras as "primas" (JSON), "opencv-yaml", "opencv-xml", "anipose", "dlt" or
/// "easywand-profile"; what the format cannot hold comes as warnings.
#[pyfunction]
#[pyo3(signature = (path, cameras, format = "primas"))]
pub(crate) fn save_cameras(
    py: Python<'_>,
    path: std::path::PathBuf,
    cameras: &Bound<'_, PyAny>,
    format: &str,
) -> PyResult<()> {
    let cams = cameras_from_list(cameras)?;
    if cams.is_empty() {
        return Err(value_error("cameras: the list is empty"));
    }
    let format = camera_format(format)?;
    let notes = calib::formats::write_cameras(&path, &cams, format).map_err(|e| value_error(e.to_string()))?;
    warn_notes(py, &notes)
}

/// A camera file format by its name.
pub(crate) fn camera_format(name: &str) -> PyResult<calib::formats::CameraFormat> {
    calib::formats::CameraFormat::from_name(name).ok_or_else(|| {
        value_error(format!(
            "format {name:?}: one of {}",
            calib::formats::CameraFormat::ALL.map(calib::formats::CameraFormat::name).join(", ")
        ))
    })
}

/// Each note of a conversion as a Python `UserWarning`.
pub(crate) fn warn_notes(py: Python<'_>, notes: &[String]) -> PyResult<()> {
    for note in notes {
        let text = std::ffi::CString::new(note.replace('\0', " ")).unwrap_or_default();
        PyErr::warn(py, &py.get_type::<pyo3::exceptions::PyUserWarning>(), &text, 1)?;
    }
    Ok(())
}

/// Reads a camera file of any format primas knows (guessed from the name and content
/// unless `format` is given); what the file holds that primas does not model comes as
/// warnings. Errors name the file, the field and the problem.
/// DLT coefficients need `image_sizes`: `[(width, height)]` for all cameras or one per camera.
#[pyfunction]
#[pyo3(signature = (path, format = None, image_sizes = None))]
pub(crate) fn load_cameras<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
    format: Option<&str>,
    image_sizes: Option<Vec<(u32, u32)>>,
) -> PyResult<Bound<'py, PyList>> {
    if !path.exists() {
        return Err(PyFileNotFoundError::new_err(format!("{}: no such file", path.display())));
    }
    let format = format.map(camera_format).transpose()?;
    let options = calib::formats::ImportOptions { image_sizes: image_sizes.unwrap_or_default() };
    let imported =
        calib::formats::read_cameras_with(&path, format, &options).map_err(|e| value_error(e.to_string()))?;
    warn_notes(py, &imported.notes)?;
    PyList::new(py, imported.cameras.into_iter().map(|inner| PyCamera { inner }))
}
