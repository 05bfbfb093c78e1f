//! 2D points digitized in DLTdv, Argus or easyWand, as a recording: `calibrate --method wand`
//! and `reconstruct` then run on them as on the box's centres.
//!
//! The CSV has a header `pt1_cam1_X, pt1_cam1_Y, pt1_cam2_X, …` (points and cameras counted
//! from 1), one row per frame, `NaN` (or an empty cell) where a point was not digitized.
//! DLTdv's pixels are MATLAB's with the y axis up: ours are `x = X − 1`, `y = H − Y`, so each
//! camera's image height comes from the camera file given with it (a camera profile will do).
//! The digitizer's labels are kept: each centre's flag byte holds its point number (from 1),
//! and the stream's method is [`DIGITIZED`], so a wand calibration takes them as given.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::log::{self, CameraCentres, CameraStream, Centre, CentresFrame, LogWriter, StreamInfo};

/// The stream method of imported points.
pub const DIGITIZED: &str = "digitized";
/// The stream method of OpenPTV detections (unlabeled, as the box's).
pub const OPENPTV_TARGETS: &str = "openptv-targets";

/// OpenPTV's detections of a sequence as a recording: `dir` is a folder of `_targets` files
/// (`cam1.10001_targets`, or any prefix whose last number is the camera), the project folder,
/// or its `parameters/sequence.par` ([`find_targets`](primas_calib::formats::openptv_points::find_targets)),
/// one camera of `cameras` each; frames in order of their numbers, a camera without its file
/// in a frame is a missing packet. The box's frame counter is OpenPTV's frame number.
pub fn read_openptv_targets(dir: &Path, cameras: &[primas_calib::Camera], rate_hz: f64) -> Result<log::Log> {
    use primas_calib::formats::openptv_points::{find_targets, read_targets};
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("the frame rate {rate_hz} must be a positive number of Hz");
    }
    let mut frames = Vec::new();
    for (frame, files) in find_targets(dir, cameras.len())? {
        let cams = files
            .iter()
            .map(|file| {
                let Some(path) = file else { return Ok(None) };
                let markers = read_targets(path)?
                    .iter()
                    .map(|t| Centre(t.x, t.y, u16::try_from(t.pixels).unwrap_or(u16::MAX), 0))
                    .collect();
                Ok(Some(CameraCentres { status: 0, markers }))
            })
            .collect::<Result<Vec<_>, primas_calib::CameraFileError>>()?;
        frames.push((frame, cams));
    }
    let first = frames.first().map_or(0, |f| f.0);
    let frames = frames
        .into_iter()
        .map(|(frame, cams)| CentresFrame {
            frame,
            timestamp_us: (f64::from(frame - first) * 1e6 / rate_hz).round() as u64,
            cameras: cams,
        })
        .collect();
    let stream = stream_info(cameras, rate_hz, OPENPTV_TARGETS, dir)?;
    Ok(log::Log { path: dir.to_path_buf(), stream: Some(stream), frames, ..log::Log::default() })
}

/// The CSV's points per frame and camera, in our pixels, in point order.
pub fn read_points_csv(path: &Path, cameras: &[primas_calib::Camera], rate_hz: f64) -> Result<log::Log> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    points_csv(path, &text, cameras, rate_hz)
}

/// [`read_points_csv`] on the file's text; `path` names it in errors.
pub fn points_csv(path: &Path, text: &str, cameras: &[primas_calib::Camera], rate_hz: f64) -> Result<log::Log> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else { bail!("{}: empty", path.display()) };
    // Column k: (point, camera, axis 0 = X / 1 = Y), all from 0.
    let mut columns = Vec::new();
    for (k, name) in header.split(',').enumerate() {
        let n = name.trim().trim_matches('"').to_ascii_lowercase();
        let parsed = n.strip_prefix("pt").and_then(|rest| {
            let (p, rest) = rest.split_once("_cam")?;
            let (c, axis) = rest.split_once('_')?;
            let axis = match axis {
                "x" => 0,
                "y" => 1,
                _ => return None,
            };
            Some((p.parse::<usize>().ok()?.checked_sub(1)?, c.parse::<usize>().ok()?.checked_sub(1)?, axis))
        });
        let Some(column) = parsed else {
            bail!(
                "{}: header column {} is {name:?}, not ptP_camC_X or ptP_camC_Y (DLTdv's and Argus' point files)",
                path.display(),
                k + 1
            )
        };
        columns.push(column);
    }
    let n_cams = columns.iter().map(|c| c.1 + 1).max().unwrap_or(0);
    let n_points = columns.iter().map(|c| c.0 + 1).max().unwrap_or(0);
    if n_points > 254 {
        bail!("{}: {n_points} points per frame; at most 254 are supported", path.display());
    }
    if n_cams != cameras.len() {
        bail!(
            "{}: the points are from {n_cams} cameras but the camera file has {} (it gives each camera's image height)",
            path.display(),
            cameras.len()
        );
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("the frame rate {rate_hz} must be a positive number of Hz");
    }
    let mut frames = Vec::new();
    for (index, (line_no, line)) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != columns.len() {
            bail!("{}: line {} has {} cells, the header {}", path.display(), line_no + 1, cells.len(), columns.len());
        }
        let mut xy = vec![vec![[f64::NAN; 2]; n_points]; n_cams];
        for (cell, &(p, c, axis)) in cells.iter().zip(&columns) {
            let t = cell.trim();
            let v = if t.is_empty() || t.eq_ignore_ascii_case("nan") {
                f64::NAN
            } else {
                t.parse::<f64>().ok().filter(|v| v.is_finite()).with_context(|| {
                    format!(
                        "{}: line {}: {t:?} (pt{}_cam{}) is not a number",
                        path.display(),
                        line_no + 1,
                        p + 1,
                        c + 1
                    )
                })?
            };
            xy[c][p][axis] = v;
        }
        let frame = u32::try_from(index).context("more than 4 billion frames")?;
        let cams = xy
            .iter()
            .enumerate()
            .map(|(c, points)| {
                let h = f64::from(cameras[c].height);
                let markers = points
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| p[0].is_finite() && p[1].is_finite())
                    .map(|(k, p)| Centre(p[0] - 1.0, h - p[1], 0, u8::try_from(k + 1).unwrap_or(u8::MAX)))
                    .collect();
                Some(CameraCentres { status: 0, markers })
            })
            .collect();
        frames.push(CentresFrame {
            frame,
            timestamp_us: (f64::from(frame) * 1e6 / rate_hz).round() as u64,
            cameras: cams,
        });
    }
    let stream = stream_info(cameras, rate_hz, DIGITIZED, path)?;
    Ok(log::Log { path: path.to_path_buf(), stream: Some(stream), frames, ..log::Log::default() })
}

/// The stream of imported points: each camera's image size, `method`, where they came from.
pub(crate) fn stream_info(
    cameras: &[primas_calib::Camera],
    rate_hz: f64,
    method: &str,
    source: &Path,
) -> Result<StreamInfo> {
    let cameras = cameras
        .iter()
        .map(|c| {
            Ok(CameraStream {
                width: u16::try_from(c.width)
                    .with_context(|| format!("{}: image width {} too large", c.name, c.width))?,
                height: u16::try_from(c.height)
                    .with_context(|| format!("{}: image height {} too large", c.name, c.height))?,
                alpha_x: 0,
                alpha_y: 0,
                threshold: 0,
                method: method.into(),
                bits: 0,
                details: Some(serde_json::json!({ "source": source.display().to_string() })),
            })
        })
        .collect::<Result<_>>()?;
    Ok(StreamInfo { rate_hz, cameras })
}

/// Writes an imported log as a recording.
pub fn write_recording(imported: &log::Log, out: &Path) -> Result<()> {
    let mut writer = LogWriter::create(out)?;
    if let Some(stream) = &imported.stream {
        writer.write(log::TOPIC_STREAM, log::STREAM_SCHEMA, 0, stream)?;
    }
    for f in &imported.frames {
        writer.write(log::TOPIC_CENTRES, log::CENTRES_SCHEMA, f.timestamp_us * 1000, f)?;
        writer.flush_if_due()?;
    }
    writer.finish()
}
