//! The native part of the `primas` Python package: thin wrappers over the library crates.
//! Every argument is checked here and bad ones raise `ValueError` naming the argument.
#![allow(clippy::needless_pass_by_value)] // pyo3 extracts arguments as owned values

use nalgebra::Matrix3;
use numpy::ndarray::{Array2, ArrayD};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn};
use primas_calib::{self as calib, Vec3};
use primas_firmware_core as fw;
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

mod body;
mod correspond;
mod footage;
mod labels;
mod particles;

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

/// A calibrated camera in OpenCV's conventions: `X_cam = R·X + t` with `R` from `rvec`,
/// `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, `dist = [k1, k2, p1, p2, k3]`.
#[pyclass(name = "Camera", module = "primas", frozen)]
#[derive(Clone)]
struct PyCamera {
    inner: calib::Camera,
}

#[pymethods]
impl PyCamera {
    #[new]
    #[pyo3(signature = (width, height, K, dist, rvec, tvec, name = None))]
    #[allow(non_snake_case)]
    fn new(
        py: Python<'_>,
        width: i64,
        height: i64,
        K: &Bound<'_, PyAny>,
        dist: &Bound<'_, PyAny>,
        rvec: &Bound<'_, PyAny>,
        tvec: &Bound<'_, PyAny>,
        name: Option<String>,
    ) -> PyResult<Self> {
        let size = |n: &str, v: i64| {
            u32::try_from(v)
                .ok()
                .filter(|v| *v > 0)
                .ok_or_else(|| value_error(format!("{n}: {v} must be a positive pixel count")))
        };
        let (width, height) = (size("width", width)?, size("height", height)?);
        let k = checked_array(py, "K", K, &[Some(3), Some(3)], "(3, 3)")?;
        if k[[0, 1]] != 0.0 || k[[1, 0]] != 0.0 || k[[2, 0]] != 0.0 || k[[2, 1]] != 0.0 || k[[2, 2]] != 1.0 {
            return Err(value_error(
                "K: must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (skew is not modelled)".to_string(),
            ));
        }
        if k[[0, 0]] <= 0.0 || k[[1, 1]] <= 0.0 {
            return Err(value_error(format!("K: fx = {} and fy = {} must be positive", k[[0, 0]], k[[1, 1]])));
        }
        let d = float_array(py, "dist", dist)?;
        let d: Vec<f64> = d.iter().copied().collect();
        if d.iter().any(|x| !x.is_finite()) {
            return Err(value_error(format!("dist: {d:?} contains NaN or infinity")));
        }
        if d.len() > 5 && d[5..].iter().any(|x| *x != 0.0) {
            return Err(value_error(format!(
                "dist: {} coefficients given; only k1, k2, p1, p2, k3 are modelled (the rest must be 0)",
                d.len()
            )));
        }
        let mut dist5 = [0.0; 5];
        for (slot, v) in dist5.iter_mut().zip(&d) {
            *slot = *v;
        }
        let kmat = Matrix3::from_fn(|r, c| k[[r, c]]);
        let mut inner = calib::Camera::from_opencv(
            name.unwrap_or_else(|| "cam".into()),
            width,
            height,
            &kmat,
            dist5,
            vec3(py, "rvec", rvec)?,
            vec3(py, "tvec", tvec)?,
        );
        if d.len() > 2 {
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
        PyArray1::from_vec(py, self.inner.interior.distortion.to_opencv().to_vec())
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

    /// "radial2" (the paper's k1, k2) or "brown-conrady" (OpenCV's five coefficients).
    #[getter]
    fn distortion_model(&self) -> &'static str {
        match self.inner.interior.model {
            calib::DistortionModel::Radial2 => "radial2",
            calib::DistortionModel::BrownConrady => "brown-conrady",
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
fn save_cameras(py: Python<'_>, path: std::path::PathBuf, cameras: &Bound<'_, PyAny>, format: &str) -> PyResult<()> {
    let cams = cameras_from_list(cameras)?;
    if cams.is_empty() {
        return Err(value_error("cameras: the list is empty"));
    }
    let format = camera_format(format)?;
    let notes = calib::formats::write_cameras(&path, &cams, format).map_err(|e| value_error(e.to_string()))?;
    warn_notes(py, &notes)
}

/// A camera file format by its name.
fn camera_format(name: &str) -> PyResult<calib::formats::CameraFormat> {
    calib::formats::CameraFormat::from_name(name).ok_or_else(|| {
        value_error(format!(
            "format {name:?}: one of {}",
            calib::formats::CameraFormat::ALL.map(calib::formats::CameraFormat::name).join(", ")
        ))
    })
}

/// Each note of a conversion as a Python `UserWarning`.
fn warn_notes(py: Python<'_>, notes: &[String]) -> PyResult<()> {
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
fn load_cameras<'py>(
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

/// Collects the firmware's markers on the host.
struct MarkerVec(Vec<fw::Marker>);

impl fw::MarkerSink for MarkerVec {
    fn push_marker(&mut self, marker: &fw::Marker) -> bool {
        self.0.push(*marker);
        true
    }
}

/// Capacities of the host's detector: enough for any image the firmware supports
/// (a 4096-pixel line has at most 2048 runs).
type HostProcessor = fw::FrameProcessor<2048, 4096>;

/// Marker centres of a grey image with the firmware's own code (paper eq. 1, grey-weighted, edge or
/// ring; see the stub for the methods and the ring's `floor`).
#[pyfunction]
#[pyo3(signature = (image, threshold, method = "binary", connectivity = 8, floor = None))]
fn detect<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    threshold: i64,
    method: &str,
    connectivity: i64,
    floor: Option<i64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let connectivity = match connectivity {
        8 => fw::Connectivity::Eight,
        4 => fw::Connectivity::Four,
        c => return Err(value_error(format!("connectivity: {c} is not 4 or 8"))),
    };
    let method = match method {
        "binary" => fw::CentreMethod::Binary,
        "grey" | "gray" => fw::CentreMethod::Grey,
        "edge" => fw::CentreMethod::Edge,
        "ring" => fw::CentreMethod::Ring,
        m => return Err(value_error(format!("method: {m:?} is not \"binary\", \"grey\", \"edge\" or \"ring\""))),
    };
    let ndim: usize = image.getattr("ndim").map_err(|_| value_error("image: expected a 2-D numpy array"))?.extract()?;
    let shape: Vec<usize> = image.getattr("shape")?.extract()?;
    if ndim != 2 {
        return Err(value_error(format!("image: expected a 2-D array, got shape {shape:?}")));
    }
    let (height, width) = (shape[0], shape[1]);
    let max_side = usize::from(fw::blob::MAX_SIDE);
    if width == 0 || height == 0 || width > max_side || height > max_side {
        return Err(value_error(format!("image: shape {shape:?} is outside 1..={max_side} pixels per side")));
    }
    let dtype: String = image.getattr("dtype")?.str()?.extract()?;
    let (max_value, is_u8) = match dtype.as_str() {
        "uint8" => (255, true),
        "uint16" => (65535, false),
        d => return Err(value_error(format!("image: dtype {d} is not uint8 or uint16"))),
    };
    if !(0..=max_value).contains(&threshold) {
        return Err(value_error(format!("threshold: {threshold} is outside 0..={max_value} for a {dtype} image")));
    }
    if let Some(f) = floor {
        if method != fw::CentreMethod::Ring {
            return Err(value_error("floor: only the ring centre has one (method=\"ring\")"));
        }
        if !(0..=threshold).contains(&f) {
            return Err(value_error(format!("floor: {f} is outside 0..=threshold ({threshold})")));
        }
    }
    let mut config = fw::Config {
        width: width as u16,
        height: height as u16,
        threshold: threshold as u16,
        saturation: max_value as u16,
        connectivity,
        weight_floor: threshold as u16,
    };
    // One processor per thread, reused: its pool is large and costly to build per call.
    thread_local! {
        static PROCESSOR: std::cell::RefCell<Option<Box<HostProcessor>>> = const { std::cell::RefCell::new(None) };
    }
    let mut processor = PROCESSOR
        .with(|p| p.borrow_mut().take())
        .filter(|p| *p.config() == fw::Config { weight_floor: p.config().weight_floor, ..config })
        .unwrap_or_else(|| Box::new(HostProcessor::new(config)));
    let mut sink = MarkerVec(Vec::new());
    let np = py.import("numpy")?;
    let contiguous = np.call_method1("ascontiguousarray", (image,))?;
    // The ring's weight floor: given, or from the image's dark level and noise.
    let ring = method == fw::CentreMethod::Ring;
    let floor_for = |levels: &dyn Fn() -> (f64, f64)| {
        if let Some(f) = floor {
            return f as u16;
        }
        let (background, noise) = levels();
        fw::blob::ring_weight_floor(background.round() as u16, noise.round() as u16, threshold as u16)
    };
    if is_u8 {
        let arr: numpy::PyReadonlyArray2<'_, u8> = contiguous.extract()?;
        let pixels = arr.as_slice().map_err(|_| value_error("image: not contiguous"))?;
        if ring {
            config.weight_floor = floor_for(&|| primas_footage::detect::background_and_noise_of(pixels));
        }
        processor.set_weight_floor(config.weight_floor);
        py.detach(|| {
            let mut above: &[u8] = &[];
            for line in pixels.chunks(width) {
                processor.push_line_u8_after(line, above, &mut sink);
                above = line;
            }
        });
    } else {
        let arr: numpy::PyReadonlyArray2<'_, u16> = contiguous.extract()?;
        let pixels = arr.as_slice().map_err(|_| value_error("image: not contiguous"))?;
        if ring {
            config.weight_floor = floor_for(&|| primas_footage::detect::background_and_noise_of(pixels));
        }
        processor.set_weight_floor(config.weight_floor);
        py.detach(|| {
            let mut above: &[u16] = &[];
            for line in pixels.chunks(width) {
                processor.push_line_u16_after(line, above, &mut sink);
                above = line;
            }
        });
    }
    let flags = processor.finish_frame(&mut sink);
    debug_assert_eq!(flags, 0, "host capacities cover every supported image");
    PROCESSOR.with(|p| *p.borrow_mut() = Some(processor));
    let q16 = f64::from(fw::blob::Q16_ONE);
    let rows = sink.0.len();
    let out = Array2::from_shape_fn((rows, 3), |(i, j)| {
        let m = &sink.0[i];
        let (x, y) = method.centre_q16(m);
        match j {
            0 => f64::from(x) / q16,
            1 => f64::from(y) / q16,
            _ => f64::from(m.area),
        }
    });
    Ok(out.into_pyarray(py))
}

/// Renders `n` round marker spots with the simulator (for tests and benchmarks).
/// Returns `(image, centres)`: a uint8 (or uint16 with `bits > 8`) image and (n, 2) true centres.
#[pyfunction]
#[pyo3(signature = (width, height, n, radius = (1.5, 6.0), aspect = 1.0, noise = 2.0, background = 10.0, peak = 200.0, blur = 0.5, bits = 8, seed = 0))]
fn render_spots(
    py: Python<'_>,
    width: usize,
    height: usize,
    n: usize,
    radius: (f64, f64),
    aspect: f64,
    noise: f64,
    background: f64,
    peak: f64,
    blur: f64,
    bits: u32,
    seed: u64,
) -> PyResult<(Bound<'_, PyAny>, Bound<'_, PyArray2<f64>>)> {
    if !(radius.0 > 0.0 && radius.1 > radius.0) {
        return Err(value_error(format!("radius: {radius:?} must be (min, max) with 0 < min < max")));
    }
    if !(1..=16).contains(&bits) {
        return Err(value_error(format!("bits: {bits} is outside 1..=16")));
    }
    if width == 0 || height == 0 || aspect.is_nan() || aspect <= 0.0 {
        return Err(value_error("width, height and aspect must be positive"));
    }
    let spots = primas_sim::scattered_spots(width, height, n, radius.0..radius.1, aspect, seed);
    let settings = primas_sim::RenderSettings {
        background,
        peak,
        gain: 1.0,
        blur_px: blur,
        noise_grey: noise,
        max_value: ((1u32 << bits) - 1) as u16,
    };
    let img = primas_sim::render(width, height, &spots, &settings, seed);
    let centres = Array2::from_shape_fn((spots.len(), 2), |(i, j)| spots[i].true_pixel[j]);
    let image = if bits <= 8 {
        Array2::from_shape_vec((height, width), img.to_u8())
            .map_err(|e| value_error(e.to_string()))?
            .into_pyarray(py)
            .into_any()
    } else {
        Array2::from_shape_vec((height, width), img.pixels)
            .map_err(|e| value_error(e.to_string()))?
            .into_pyarray(py)
            .into_any()
    };
    Ok((image, centres.into_pyarray(py)))
}

/// The centroid noise (px) per camera: `sigma` if given, else each camera's calibration
/// residual, else 0.1.
fn noise_per_camera(cameras: &mut [calib::Camera], sigma: Option<f64>) -> PyResult<f64> {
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
fn triangulate<'py>(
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
struct PyReconstruction {
    points: Vec<f64>,
    frames: usize,
    tracks: usize,
    track_ids: Vec<u64>,
    used: Vec<u64>,
    unused: Vec<u64>,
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
#[pyo3(signature = (cameras, frames, rate_hz = 100.0, sigma = None, max_gap = 10, threads = 1))]
#[allow(clippy::too_many_arguments)]
fn reconstruct(
    py: Python<'_>,
    cameras: &Bound<'_, PyAny>,
    frames: &Bound<'_, PyAny>,
    rate_hz: f64,
    sigma: Option<f64>,
    max_gap: usize,
    threads: usize,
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
        correspond: primas_recon::CorrespondOptions { threads, ..primas_recon::CorrespondOptions::for_noise(s) },
        ..Default::default()
    };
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
fn sim_walk(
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

/// Per-camera standard deviations as a list of `{name: std}` dicts.
fn std_dicts<'py>(py: Python<'py>, std: &[Vec<(&'static str, f64)>]) -> PyResult<Bound<'py, PyList>> {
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

/// The result of [`calibrate_plate`].
#[pyclass(name = "PlateCalibration", module = "primas", frozen)]
struct PyPlateCalibration {
    cameras: Vec<calib::Camera>,
    rms: Vec<f64>,
    poses: Vec<([f64; 3], [f64; 3])>,
    std: Vec<Vec<(&'static str, f64)>>,
    iterations: usize,
    cost_history: Vec<f64>,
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
    /// (p1, p2, k3 with "brown-conrady"), rx, ry, rz (rotation, rad), tx, ty, tz.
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
fn calibrate_plate(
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
fn seen_pixels(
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

/// The plate options of a Python call: `distortion` by name, `fixed` interior parameters by name.
fn plate_options(distortion: &str, fixed: &[String]) -> PyResult<calib::plate::PlateOptions> {
    let mut fixed_interior = [false; calib::camera::INTERIOR_LEN];
    for name in fixed {
        let i = calib::camera::INTERIOR_NAMES
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| value_error(format!("fixed: {name:?} is not one of {:?}", calib::camera::INTERIOR_NAMES)))?;
        fixed_interior[i] = true;
    }
    let distortion = match distortion {
        "radial2" => calib::DistortionModel::Radial2,
        "brown-conrady" | "opencv" => calib::DistortionModel::BrownConrady,
        d => return Err(value_error(format!("distortion: {d:?} is not \"radial2\" or \"brown-conrady\""))),
    };
    Ok(calib::plate::PlateOptions { distortion, fixed_interior, ..Default::default() })
}

/// Finds the plate among one view's unlabeled centres: `points` (N, 3) rows `x, y, area`
/// (what `detect` returns), `plate` either `(rows, cols)` or the (M, 3) object points of a
/// row-major grid. Returns (M, 2) pixels in plate-marker order, NaN rows where a marker was
/// not found, or `None` when no plate is found. Marker 0 must be the larger orientation marker.
#[pyfunction]
fn identify_plate<'py>(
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

/// The result of [`calibrate_wand`] and [`calibrate_single_marker`].
#[pyclass(name = "WandCalibration", module = "primas", frozen)]
struct PyWandCalibration {
    inner: calib::wand::WandCalibration,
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

fn wand_options(
    cameras: usize,
    reference_camera: usize,
    refine_interior: bool,
    loss: &str,
    loss_scale: f64,
    start: &str,
    max_iterations: usize,
    inlier_threshold_px: Option<f64>,
    (fixed_aspect, interior_groups): (bool, Option<Vec<usize>>),
) -> PyResult<calib::wand::WandOptions> {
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
        ..Default::default()
    };
    options.solve.loss = loss;
    options.solve.max_iterations = max_iterations;
    Ok(options)
}

/// Reads an (F, C, K, 2) array (NaN rows unseen) into observations.
fn stick_observations(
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
/// `refine_interior`. Through refractive windows `refine_window` estimates the glass's
/// position (one for the cameras behind one glass) and `refine_object_index` the object
/// medium's index (one for every window).
#[pyfunction]
#[pyo3(signature = (cameras, observations, wand, reference_camera = 0, refine_interior = false, loss = "huber", loss_scale = 1.0, unordered = false, start = "automatic", max_iterations = 300, inlier_threshold_px = None, fixed_aspect = false, interior_groups = None, refine_window = false, refine_object_index = false))]
// Python's keyword arguments, each a switch of the calibration.
#[allow(clippy::too_many_arguments, clippy::fn_params_excessive_bools)]
fn calibrate_wand(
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
        (fixed_aspect, interior_groups),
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
/// its first linked camera = 1) and `.scale_known` is False. `fixed_aspect` and
/// `interior_groups` as for `calibrate_wand`.
#[pyfunction]
#[pyo3(signature = (cameras, observations, reference_camera = 0, known_length = None, refine_interior = false, loss = "huber", loss_scale = 1.0, start = "automatic", max_iterations = 300, inlier_threshold_px = None, fixed_aspect = false, interior_groups = None))]
#[allow(clippy::too_many_arguments)]
fn calibrate_single_marker(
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
        (fixed_aspect, interior_groups),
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
fn find_wand<'py>(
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
fn set_world_frame<'py>(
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

#[pymodule]
fn _primas(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(identify_plate, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_wand, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_single_marker, m)?)?;
    m.add_function(wrap_pyfunction!(find_wand, m)?)?;
    m.add_function(wrap_pyfunction!(set_world_frame, m)?)?;
    m.add_class::<PyWandCalibration>()?;
    m.add_function(wrap_pyfunction!(calibrate_plate, m)?)?;
    m.add_class::<PyPlateCalibration>()?;
    m.add_function(wrap_pyfunction!(sim_walk, m)?)?;
    m.add_function(wrap_pyfunction!(triangulate, m)?)?;
    m.add_function(wrap_pyfunction!(reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(correspond::correspond, m)?)?;
    m.add_function(wrap_pyfunction!(particles::link_particles, m)?)?;
    m.add_function(wrap_pyfunction!(body::refine_body, m)?)?;
    m.add_function(wrap_pyfunction!(body::resect, m)?)?;
    m.add_class::<PyReconstruction>()?;
    m.add_class::<labels::PyMarkerSet>()?;
    m.add_function(wrap_pyfunction!(labels::label, m)?)?;
    m.add_function(wrap_pyfunction!(labels::rigid_body_poses, m)?)?;
    m.add_function(wrap_pyfunction!(detect, m)?)?;
    m.add_function(wrap_pyfunction!(footage::detect_footage, m)?)?;
    m.add_function(wrap_pyfunction!(render_spots, m)?)?;
    m.add_class::<PyCamera>()?;
    m.add_function(wrap_pyfunction!(save_cameras, m)?)?;
    m.add_function(wrap_pyfunction!(load_cameras, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
