//! `primas.detect` and `primas.render_spots`: the firmware's marker detection over images,
//! and spots to try it on.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use primas_firmware_core as fw;
use pyo3::prelude::*;

use crate::value_error;

/// Collects the firmware's markers on the host.
pub(crate) struct MarkerVec(Vec<fw::Marker>);

impl fw::MarkerSink for MarkerVec {
    fn push_marker(&mut self, marker: &fw::Marker) -> bool {
        self.0.push(*marker);
        true
    }
}

/// Capacities of the host's detector: enough for any image the firmware supports
/// (a 4096-pixel line has at most 2048 runs).
pub(crate) type HostProcessor = fw::FrameProcessor<2048, 4096>;

/// Marker centres of a grey image with the firmware's own code (paper eq. 1, grey-weighted, edge or
/// ring; see the stub for the methods and the ring's `floor`).
#[pyfunction]
#[pyo3(signature = (image, threshold, method = "binary", connectivity = 8, floor = None))]
pub(crate) fn detect<'py>(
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
pub(crate) fn render_spots(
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
