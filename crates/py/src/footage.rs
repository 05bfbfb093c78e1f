//! `primas.detect_footage`: the box's detection on camera footage (image folders, globs,
//! video files and live streams), the same code `primas detect` runs.

use numpy::IntoPyArray;
use numpy::ndarray::Array2;
use primas_footage::{Channel, DetectOptions, Detector, FrameSource, Preprocess, Saturated, Threshold, open_source};
use pyo3::prelude::*;

use crate::value_error;

fn method(m: &str) -> PyResult<primas_firmware_core::CentreMethod> {
    use primas_firmware_core::CentreMethod as M;
    match m {
        "binary" => Ok(M::Binary),
        "grey" | "gray" => Ok(M::Grey),
        "edge" => Ok(M::Edge),
        "ring" => Ok(M::Ring),
        m => Err(value_error(format!("method: {m:?} is not \"binary\", \"grey\", \"edge\" or \"ring\""))),
    }
}

/// Per camera, per frame: an (N, 4) float64 array of `x, y, area, flags` (see the stub).
#[pyfunction]
#[pyo3(signature = (sources, threshold = "auto".to_string(), method_name = "ring", connectivity = 8, floor = None, highpass = None, min_area = 1, max_area = None, max_aspect = None, saturated = "keep", channel = "luminance", frames = None))]
pub fn detect_footage<'py>(
    py: Python<'py>,
    sources: Vec<String>,
    threshold: String,
    method_name: &str,
    connectivity: i64,
    floor: Option<u16>,
    highpass: Option<usize>,
    min_area: u32,
    max_area: Option<u32>,
    max_aspect: Option<f64>,
    saturated: &str,
    channel: &str,
    frames: Option<usize>,
) -> PyResult<Vec<Vec<Bound<'py, numpy::PyArray2<f64>>>>> {
    let threshold: Threshold = threshold.parse().map_err(|e: String| value_error(format!("threshold: {e}")))?;
    let channel: Channel = channel.parse().map_err(|e: String| value_error(format!("channel: {e}")))?;
    let connectivity = match connectivity {
        8 => primas_firmware_core::Connectivity::Eight,
        4 => primas_firmware_core::Connectivity::Four,
        c => return Err(value_error(format!("connectivity: {c} is not 4 or 8"))),
    };
    let saturated = match saturated {
        "keep" => Saturated::Keep,
        "drop" => Saturated::Drop,
        s => return Err(value_error(format!("saturated: {s:?} is not \"keep\" or \"drop\""))),
    };
    let options = DetectOptions {
        threshold,
        method: method(method_name)?,
        connectivity,
        floor,
        min_area,
        max_area,
        max_aspect,
        saturated,
    };
    let mut out = Vec::with_capacity(sources.len());
    for (c, spec) in sources.iter().enumerate() {
        let rows: Vec<Vec<[f64; 4]>> = py
            .detach(|| -> Result<_, String> {
                let mut source: Box<dyn FrameSource> =
                    open_source(spec, channel).map_err(|e| format!("camera {c}: {e}"))?;
                let pre = Preprocess { highpass, ..Preprocess::default() };
                pre.check(source.info().width, source.info().height).map_err(|e| format!("camera {c}: {e}"))?;
                let mut detector = Detector::new(options).map_err(|e| e.to_string())?;
                let mut rows = Vec::new();
                while frames.is_none_or(|n| rows.len() < n) {
                    let Some(frame) = source.next_frame() else { break };
                    let frame = frame.map_err(|e| format!("camera {c}: {e}"))?;
                    let found = detector.detect(&pre.apply(&frame.image)).map_err(|e| format!("camera {c}: {e}"))?;
                    rows.push(
                        found.markers.iter().map(|m| [m.x(), m.y(), f64::from(m.area), f64::from(m.flags)]).collect(),
                    );
                }
                Ok(rows)
            })
            .map_err(value_error)?;
        out.push(
            rows.into_iter()
                .map(|r| {
                    let a = Array2::from_shape_fn((r.len(), 4), |(i, j)| r[i][j]);
                    a.into_pyarray(py)
                })
                .collect(),
        );
    }
    Ok(out)
}
