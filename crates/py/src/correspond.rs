//! `primas.correspond`: one frame's multi-camera correspondence without tracking (what
//! OpenPTV's `correspondences` does), through refractive windows by epipolar curves;
//! `primas.correspond_frames`: a recording's frames, several at a time.

use numpy::IntoPyArray;
use numpy::ndarray::Array2;
use pyo3::prelude::*;

use crate::cameras::cameras_from_list;
use crate::{float_array, value_error};

/// Matches one frame's centres across cameras and triangulates them: `centres[c]` is camera
/// c's (n, 2) array. Returns `(points (N, 3), views (N, C) int64)`: each point and, per
/// camera, the index of its centre (−1 where that camera has none). `blobs[c]`, an (n, 4)
/// array of each centre's pixels, width, height and summed grey value (OpenPTV's `n nx ny
/// sumg`), ranks the candidates through windows as OpenPTV does. `min_views`: fewest views
/// of a point (OpenPTV's `allCam_flag`: every camera).
#[pyfunction]
#[pyo3(signature = (cameras, centres, epipolar_tol_px = 1.0, reprojection_tol_px = 1.0, volume = None, threads = 1, blobs = None, min_views = 2))]
pub fn correspond<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    centres: &Bound<'py, PyAny>,
    epipolar_tol_px: f64,
    reprojection_tol_px: f64,
    volume: Option<&Bound<'py, PyAny>>,
    threads: usize,
    blobs: Option<&Bound<'py, PyAny>>,
    min_views: usize,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    check_threads(threads)?;
    let cams = cameras_from_list(cameras)?;
    let frame = read_frame(py, "", &cams, centres, blobs)?;
    let options = search_options(py, &cams, epipolar_tol_px, reprojection_tol_px, volume, threads, min_views)?;
    let (points, views) = py.detach(|| {
        let matcher = primas_recon::Matcher::new(&cams, options);
        as_arrays(&frame.matched_by(&matcher), cams.len())
    });
    Ok((points.into_pyarray(py).into_any(), views.into_pyarray(py).into_any()))
}

/// [`correspond`] over a recording: `frames[f]` is frame f's list of per-camera centres
/// (`blobs[f]` its blobs), matched `threads` frames at a time, one thread each, as
/// `reconstruct --particles --threads` matches them. Returns one `(points, views)` a frame,
/// the same as [`correspond`] gives it.
#[pyfunction]
#[pyo3(signature = (cameras, frames, epipolar_tol_px = 1.0, reprojection_tol_px = 1.0, volume = None, threads = 1, blobs = None, min_views = 2))]
pub fn correspond_frames<'py>(
    py: Python<'py>,
    cameras: &Bound<'py, PyAny>,
    frames: &Bound<'py, PyAny>,
    epipolar_tol_px: f64,
    reprojection_tol_px: f64,
    volume: Option<&Bound<'py, PyAny>>,
    threads: usize,
    blobs: Option<&Bound<'py, PyAny>>,
    min_views: usize,
) -> PyResult<Vec<(Bound<'py, PyAny>, Bound<'py, PyAny>)>> {
    check_threads(threads)?;
    let cams = cameras_from_list(cameras)?;
    let frame_list: Vec<Bound<'py, PyAny>> = frames
        .try_iter()
        .map_err(|_| value_error("frames: expected a list over frames, each a list over cameras"))?
        .collect::<PyResult<_>>()?;
    let blob_list: Option<Vec<Bound<'py, PyAny>>> = match blobs {
        None => None,
        Some(b) => {
            let list: Vec<Bound<'py, PyAny>> = b
                .try_iter()
                .map_err(|_| value_error("blobs: expected a list over frames, each a list over cameras"))?
                .collect::<PyResult<_>>()?;
            if list.len() != frame_list.len() {
                return Err(value_error(format!(
                    "blobs: {} frames given, frames has {}",
                    list.len(),
                    frame_list.len()
                )));
            }
            Some(list)
        }
    };
    let parsed = frame_list
        .iter()
        .enumerate()
        .map(|(f, centres)| {
            read_frame(py, &format!("frames[{f}]: "), &cams, centres, blob_list.as_ref().map(|b| &b[f]))
        })
        .collect::<PyResult<Vec<Frame>>>()?;
    // Each frame on one thread: the matcher's own threads would share a frame.
    let options = search_options(py, &cams, epipolar_tol_px, reprojection_tol_px, volume, 1, min_views)?;
    let n_cams = cams.len();
    let matched = py.detach(|| {
        let matcher = primas_recon::Matcher::new(&cams, options);
        let workers = threads.min(parsed.len()).max(1);
        // Each worker takes the next frame not yet taken: frames differ in cost, and a fixed
        // share each left one thread idle at the end.
        let next = std::sync::atomic::AtomicUsize::new(0);
        let mut out: Vec<Option<(Array2<f64>, Array2<i64>)>> = (0..parsed.len()).map(|_| None).collect();
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..workers)
                .map(|_| {
                    let (matcher, parsed, next) = (&matcher, &parsed, &next);
                    scope.spawn(move || {
                        let mut done = Vec::new();
                        loop {
                            let f = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            let Some(frame) = parsed.get(f) else { break done };
                            done.push((f, as_arrays(&frame.matched_by(matcher), n_cams)));
                        }
                    })
                })
                .collect();
            for handle in handles {
                for (f, arrays) in handle.join().unwrap_or_else(|e| std::panic::resume_unwind(e)) {
                    out[f] = Some(arrays);
                }
            }
        });
        out
    });
    Ok(matched
        .into_iter()
        .flatten()
        .map(|(points, views)| (points.into_pyarray(py).into_any(), views.into_pyarray(py).into_any()))
        .collect())
}

/// As `reconstruct` and the CLI bound it: each count asked for keeps a pool for the process.
fn check_threads(threads: usize) -> PyResult<()> {
    if (1..=256).contains(&threads) { Ok(()) } else { Err(value_error(format!("threads: {threads} must be 1 to 256"))) }
}

/// One frame's centres per camera and, when given, their blobs.
struct Frame {
    centres: Vec<Vec<nalgebra::Vector2<f64>>>,
    blobs: Option<Vec<Vec<primas_recon::Blob>>>,
}

impl Frame {
    fn matched_by(&self, matcher: &primas_recon::Matcher<'_>) -> Vec<primas_recon::Point> {
        match &self.blobs {
            Some(blobs) => matcher.frame_with_blobs(&self.centres, blobs, &[]),
            None => matcher.frame(&self.centres, &[]),
        }
    }
}

/// A frame's `centres` (and `blobs`) checked against the rig; `at` starts each error
/// (which frame, for a recording).
fn read_frame(
    py: Python<'_>,
    at: &str,
    cams: &[primas_calib::Camera],
    centres: &Bound<'_, PyAny>,
    blobs: Option<&Bound<'_, PyAny>>,
) -> PyResult<Frame> {
    let mut per_cam = Vec::new();
    for (c, item) in
        centres.try_iter().map_err(|_| value_error(format!("{at}centres: expected a list over cameras")))?.enumerate()
    {
        let a = float_array(py, &format!("{at}centres[{c}]"), &item?)?;
        if !((a.ndim() == 2 && a.shape()[1] == 2) || a.is_empty()) {
            return Err(value_error(format!("{at}centres[{c}]: expected shape (n, 2), got {:?}", a.shape())));
        }
        if a.iter().any(|v| !v.is_finite()) {
            return Err(value_error(format!("{at}centres[{c}]: NaN or infinity")));
        }
        let flat: Vec<f64> = a.iter().copied().collect();
        per_cam.push(flat.chunks_exact(2).map(|p| nalgebra::Vector2::new(p[0], p[1])).collect::<Vec<_>>());
    }
    if per_cam.len() != cams.len() {
        return Err(value_error(format!("{at}centres: {} cameras given, the rig has {}", per_cam.len(), cams.len())));
    }
    let blobs = match blobs {
        None => None,
        Some(list) => {
            let mut lists = Vec::new();
            for (c, item) in list
                .try_iter()
                .map_err(|_| value_error(format!("{at}blobs: expected a list over cameras")))?
                .enumerate()
            {
                let a = float_array(py, &format!("{at}blobs[{c}]"), &item?)?;
                let expected = per_cam.get(c).map_or(0, Vec::len);
                if !((a.ndim() == 2 && a.shape()[1] == 4) || a.is_empty()) || a.len() / 4 != expected {
                    return Err(value_error(format!(
                        "{at}blobs[{c}]: expected shape ({expected}, 4) (pixels, width, height, grey sum per centre), got {:?}",
                        a.shape()
                    )));
                }
                if let Some(v) = a.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                    return Err(value_error(format!(
                        "{at}blobs[{c}]: {v} is not a finite, non-negative size or grey sum"
                    )));
                }
                let flat: Vec<f64> = a.iter().copied().collect();
                lists.push(
                    flat.chunks_exact(4)
                        .map(|b| primas_recon::Blob { pixels: b[0], width: b[1], height: b[2], brightness: b[3] })
                        .collect::<Vec<_>>(),
                );
            }
            if lists.len() != cams.len() {
                return Err(value_error(format!(
                    "{at}blobs: {} cameras given, the rig has {}",
                    lists.len(),
                    cams.len()
                )));
            }
            Some(lists)
        }
    };
    Ok(Frame { centres: per_cam, blobs })
}

/// The search's options: the tolerances and fewest views (checked against the rig) and the
/// volume.
fn search_options(
    py: Python<'_>,
    cams: &[primas_calib::Camera],
    epipolar_tol_px: f64,
    reprojection_tol_px: f64,
    volume: Option<&Bound<'_, PyAny>>,
    threads: usize,
    min_views: usize,
) -> PyResult<primas_recon::CorrespondOptions> {
    let volume = match volume {
        None => None,
        Some(v) => {
            let a = float_array(py, "volume", v)?;
            if a.shape() != [2, 3] || a.iter().any(|x| x.is_nan()) {
                return Err(value_error(format!(
                    "volume: expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] (infinite bounds allowed), got shape {:?}",
                    a.shape()
                )));
            }
            let corner = |r: usize| primas_calib::Vec3::new(a[[r, 0]], a[[r, 1]], a[[r, 2]]);
            Some([corner(0), corner(1)])
        }
    };
    let options = primas_recon::CorrespondOptions {
        epipolar_tol_px,
        reprojection_tol_px,
        volume,
        threads,
        min_views,
        ..Default::default()
    };
    options.validate(cams).map_err(value_error)?;
    Ok(options)
}

/// Points as `(points (N, 3), views (N, C))`, −1 where a camera has no centre.
fn as_arrays(found: &[primas_recon::Point], n_cams: usize) -> (Array2<f64>, Array2<i64>) {
    let mut points = Array2::<f64>::zeros((found.len(), 3));
    let mut views = Array2::<i64>::from_elem((found.len(), n_cams), -1);
    for (i, p) in found.iter().enumerate() {
        for k in 0..3 {
            points[[i, k]] = p.triangulated.position[k];
        }
        for &(c, k) in &p.views {
            views[[i, c]] = i64::try_from(k).unwrap_or(-1);
        }
    }
    (points, views)
}
