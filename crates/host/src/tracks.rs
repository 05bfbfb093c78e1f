//! `primas reconstruct`, `primas export` and `primas info`: from a recording to 3D tracks,
//! from tracks to the files analysis tools read, and what a file holds.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use primas_calib::Camera;
use primas_recon::{CorrespondOptions, Tracker, TrackerOptions};

use crate::log::{self, Log, LogWriter, POINTS_SCHEMA, PointsFrame, SCENE_UPDATE_SCHEMA, Time, TrackedMarker};

/// What a reconstruction did.
#[derive(Clone, Debug, PartialEq)]
pub struct ReconstructSummary {
    pub frames: usize,
    pub tracks: usize,
    pub points: usize,
    pub mean_rms_px: f64,
    pub seconds: f64,
}

impl ReconstructSummary {
    pub fn describe(&self, out: &Path) -> String {
        format!(
            "reconstructed {} frames: {} points ({:.1} per frame) on {} tracks, mean reprojection RMS {:.3} px, {:.0} frames/s; wrote {}",
            self.frames,
            self.points,
            self.points as f64 / self.frames.max(1) as f64,
            self.tracks,
            self.mean_rms_px,
            self.frames as f64 / self.seconds.max(1e-9),
            out.display()
        )
    }
}

/// The tracker's settings for `cameras` at `rate_hz`: the centroid noise the cameras were
/// calibrated with (their residual RMS, else 0.1 px) sets the correspondence tolerances.
pub fn tracker_options(cameras: &[Camera], rate_hz: f64) -> TrackerOptions {
    let r: Vec<f64> = cameras.iter().filter_map(|c| c.residual_rms_px).collect();
    let sigma = if r.is_empty() { 0.1 } else { r.iter().sum::<f64>() / r.len() as f64 };
    TrackerOptions { rate_hz, correspond: CorrespondOptions::for_noise(sigma), ..TrackerOptions::default() }
}

/// A frame's reconstructed points as the logs store them.
pub fn tracked_markers(report: &primas_recon::FrameReport) -> Vec<TrackedMarker> {
    report
        .points
        .iter()
        .map(|p| {
            let t = &p.point.triangulated;
            TrackedMarker {
                track: p.track,
                position: t.position.into(),
                rms_px: t.rms_px,
                cameras: t.views,
                label: None,
            }
        })
        .collect()
}

/// Reconstructs and tracks every frame of `log` with `cameras`; writes the track file.
pub fn reconstruct(log: &Log, cameras: &[Camera], out: &Path, progress: bool) -> Result<ReconstructSummary> {
    reconstruct_with(log, cameras, out, progress, &Search::default())
}

/// Tolerances of the correspondence search that override the ones derived from the
/// cameras' calibration residuals (for data whose calibration is poorer than it says, e.g.
/// OpenPTV's), and the observed volume (for epipolar curves through refractive windows).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Search {
    pub epipolar_tol_px: Option<f64>,
    pub reprojection_tol_px: Option<f64>,
    /// `[min corner, max corner]`, metres.
    pub volume: Option<[primas_calib::Vec3; 2]>,
}

/// [`reconstruct`] with the correspondence search set by hand.
pub fn reconstruct_with(
    log: &Log,
    cameras: &[Camera],
    out: &Path,
    progress: bool,
    search: &Search,
) -> Result<ReconstructSummary> {
    let n = log.camera_count();
    if log.frames.is_empty() {
        bail!("{}: the recording has no frames", log.path.display());
    }
    if cameras.len() != n {
        bail!("the camera file has {} cameras but the recording {} has {n}", cameras.len(), log.path.display());
    }
    if let Some(stream) = &log.stream {
        for (c, (cam, s)) in cameras.iter().zip(&stream.cameras).enumerate() {
            if (cam.width, cam.height) != (u32::from(s.width), u32::from(s.height)) {
                bail!(
                    "camera {c}: the camera file says {}x{} px, the recording {}x{} px",
                    cam.width,
                    cam.height,
                    s.width,
                    s.height
                );
            }
        }
    }
    let started = std::time::Instant::now();
    let mut options = tracker_options(cameras, log.rate_hz());
    if let Some(t) = search.epipolar_tol_px {
        options.correspond.epipolar_tol_px = t;
    }
    if let Some(t) = search.reprojection_tol_px {
        options.correspond.reprojection_tol_px = t;
    }
    options.correspond.volume = search.volume.or(options.correspond.volume);
    let mut tracker = Tracker::new(cameras, options);
    let mut writer = LogWriter::create(out)?;
    let t0 = log.frames[0].timestamp_us;
    log::write_rig(&mut writer, log.stream.as_ref(), Some(cameras), t0)?;
    let bar =
        if progress { indicatif::ProgressBar::new(log.frames.len() as u64) } else { indicatif::ProgressBar::hidden() };
    let (mut points, mut rms_sum, mut tracks) = (0usize, 0.0, std::collections::BTreeSet::new());
    for frame in &log.frames {
        let centres = Log::pixels(frame, n);
        let report = tracker.process(&centres);
        let markers = tracked_markers(&report);
        points += markers.len();
        rms_sum += markers.iter().map(|m| m.rms_px).sum::<f64>();
        tracks.extend(markers.iter().map(|m| m.track));
        let time = Time::from_us(frame.timestamp_us);
        writer.write(
            log::TOPIC_MARKERS,
            SCENE_UPDATE_SCHEMA,
            frame.timestamp_us * 1000,
            &scene_update(&markers, time),
        )?;
        writer.write(
            log::TOPIC_POINTS,
            POINTS_SCHEMA,
            frame.timestamp_us * 1000,
            &PointsFrame { frame: frame.frame, timestamp_us: frame.timestamp_us, points: markers },
        )?;
        writer.flush_if_due()?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    writer.finish()?;
    Ok(ReconstructSummary {
        frames: log.frames.len(),
        tracks: tracks.len(),
        points,
        mean_rms_px: rms_sum / points.max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The markers of a frame as Foxglove spheres (2 cm) with their names (or track ids) as labels.
pub fn scene_update(markers: &[TrackedMarker], time: Time) -> serde_json::Value {
    let pose = |p: &[f64; 3]| serde_json::json!({"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let spheres: Vec<serde_json::Value> = markers
        .iter()
        .map(|m| {
            serde_json::json!({"pose": pose(&m.position), "size": {"x": 0.02, "y": 0.02, "z": 0.02},
                               "color": {"r": 0.1, "g": 0.8, "b": 0.2, "a": 1.0}})
        })
        .collect();
    let texts: Vec<serde_json::Value> = markers
        .iter()
        .map(|m| {
            let mut p = m.position;
            p[2] += 0.03;
            serde_json::json!({"pose": pose(&p), "billboard": true, "font_size": 12.0, "scale_invariant": true,
                               "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": m.label.clone().unwrap_or_else(|| m.track.to_string())})
        })
        .collect();
    serde_json::json!({
        "deletions": [],
        "entities": [{
            "timestamp": time, "frame_id": "world", "id": "markers", "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": false, "metadata": [], "arrows": [], "cubes": [], "spheres": spheres,
            "cylinders": [], "lines": [], "triangles": [], "texts": texts, "models": []
        }]
    })
}

/// Marker-by-frame positions: the shape every export format wants. A column is a named
/// marker (all the tracks it was labelled on, joined) or, where unlabelled, one track.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectories {
    pub rate_hz: f64,
    /// Column names: the marker's label, or `T0042` for unlabelled track 42.
    pub columns: Vec<String>,
    /// Which columns are labelled markers (the others are tracks).
    pub labelled: Vec<bool>,
    /// Box frame counters, one row each.
    pub frames: Vec<u32>,
    /// `positions[row][column]`, in metres.
    pub positions: Vec<Vec<Option<[f64; 3]>>>,
    pub rms_px: Vec<Vec<Option<f64>>>,
    /// The track each sample came from.
    pub track: Vec<Vec<Option<u64>>>,
}

impl Trajectories {
    /// Gathers the markers of a track file: labelled markers first (in the marker set's
    /// order when the file holds one, else by name), then unlabelled tracks by id.
    pub fn from_log(log: &Log) -> Result<Self> {
        if log.points.is_empty() {
            bail!(
                "{}: no reconstructed points (topic {}); make a track file with `primas reconstruct`",
                log.path.display(),
                log::TOPIC_POINTS
            );
        }
        let mut names: std::collections::BTreeSet<&str> = std::collections::BTreeSet::new();
        let mut tracks: std::collections::BTreeSet<u64> = std::collections::BTreeSet::new();
        for p in log.points.iter().flat_map(|f| &f.points) {
            match &p.label {
                Some(l) => names.insert(l.as_str()),
                None => tracks.insert(p.track),
            };
        }
        let mut columns: Vec<String> = Vec::new();
        if let Some(set) = &log.markerset {
            columns.extend(set.markers.iter().filter(|m| names.contains(m.as_str())).cloned());
        }
        for n in &names {
            if !columns.iter().any(|c| c == n) {
                columns.push((*n).to_string());
            }
        }
        let labelled = columns.len();
        columns.extend(tracks.iter().map(|t| format!("T{t:04}")));
        let column_of_label: BTreeMap<&str, usize> =
            columns[..labelled].iter().enumerate().map(|(k, c)| (c.as_str(), k)).collect();
        let column_of_track: BTreeMap<u64, usize> =
            tracks.iter().enumerate().map(|(k, &t)| (t, labelled + k)).collect();
        let (rows, cols) = (log.points.len(), columns.len());
        let mut positions = vec![vec![None; cols]; rows];
        let mut rms_px = vec![vec![None; cols]; rows];
        let mut track = vec![vec![None; cols]; rows];
        for (row, f) in log.points.iter().enumerate() {
            for p in &f.points {
                let k = match &p.label {
                    Some(l) => column_of_label[l.as_str()],
                    None => column_of_track[&p.track],
                };
                positions[row][k] = Some(p.position);
                rms_px[row][k] = Some(p.rms_px);
                track[row][k] = Some(p.track);
            }
        }
        let mut t = Trajectories {
            rate_hz: log.rate_hz(),
            labelled: (0..cols).map(|k| k < labelled).collect(),
            columns,
            frames: log.points.iter().map(|f| f.frame).collect(),
            positions,
            rms_px,
            track,
        };
        t.add_bodies(&log.bodies);
        Ok(t)
    }

    /// Each rigid body as four named virtual points, as C3D readers show bodies: its origin
    /// (`NAME_O`) and the ends of its x, y and z axes 100 mm out (`NAME_X`, `_Y`, `_Z`).
    fn add_bodies(&mut self, bodies: &[log::BodiesFrame]) {
        let mut names: Vec<&str> = Vec::new();
        for b in bodies.iter().flat_map(|f| &f.bodies) {
            if !names.contains(&b.name.as_str()) {
                names.push(&b.name);
            }
        }
        let row_of: BTreeMap<u32, usize> = self.frames.iter().enumerate().map(|(r, &f)| (f, r)).collect();
        let first = self.columns.len();
        for name in &names {
            for axis in ["O", "X", "Y", "Z"] {
                self.columns.push(format!("{name}_{axis}"));
                self.labelled.push(true);
            }
        }
        let extra = self.columns.len() - first;
        for row in 0..self.frames.len() {
            self.positions[row].extend(std::iter::repeat_n(None, extra));
            self.rms_px[row].extend(std::iter::repeat_n(None, extra));
            self.track[row].extend(std::iter::repeat_n(None, extra));
        }
        for f in bodies {
            let Some(&row) = row_of.get(&f.frame) else { continue };
            for b in &f.bodies {
                let Some(k) = names.iter().position(|n| *n == b.name) else { continue };
                let [x, y, z, w] = b.rotation_xyzw;
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
                let origin = primas_calib::Vec3::from(b.position);
                let points = [
                    origin,
                    origin + q * primas_calib::Vec3::x() * 0.1,
                    origin + q * primas_calib::Vec3::y() * 0.1,
                    origin + q * primas_calib::Vec3::z() * 0.1,
                ];
                for (i, p) in points.iter().enumerate() {
                    self.positions[row][first + 4 * k + i] = Some((*p).into());
                }
            }
        }
    }

    pub fn label(&self, k: usize) -> String {
        self.columns[k].clone()
    }

    /// Fills gaps of at most `max_gap` frames in place: named markers from `set`'s rigid
    /// segments where they cover the gap, everything else by the spline. Filled samples
    /// have no track and no reprojection RMS. Returns the samples filled.
    pub fn fill_gaps(&mut self, set: Option<&primas_recon::MarkerSet>, max_gap: usize) -> primas_recon::Filled {
        let mut filled = primas_recon::Filled::default();
        let to_vec = |p: &Option<[f64; 3]>| p.map(|p| primas_calib::Vec3::new(p[0], p[1], p[2]));
        let model = set.and_then(|s| s.model().ok());
        // The set's markers that are columns here, in the set's order.
        let named: Vec<Option<usize>> = model
            .as_ref()
            .map(|m| m.names.iter().map(|n| self.columns.iter().position(|c| c == n)).collect())
            .unwrap_or_default();
        if let Some(model) = &model {
            let mut rows: Vec<Vec<Option<primas_calib::Vec3>>> =
                self.positions.iter().map(|r| named.iter().map(|k| k.and_then(|k| to_vec(&r[k]))).collect()).collect();
            filled = primas_recon::fill_from_model(model, &mut rows, max_gap);
            for (r, row) in self.positions.iter_mut().zip(&rows) {
                for (k, p) in named.iter().zip(row) {
                    if let (Some(k), Some(p)) = (k, p) {
                        r[*k] = Some((*p).into());
                    }
                }
            }
        }
        for k in 0..self.columns.len() {
            if named.contains(&Some(k)) {
                continue;
            }
            let mut column: Vec<Option<primas_calib::Vec3>> = self.positions.iter().map(|r| to_vec(&r[k])).collect();
            let before = column.iter().flatten().count();
            primas_recon::fill_gaps(&mut column, max_gap);
            filled.spline += column.iter().flatten().count() - before;
            for (r, p) in self.positions.iter_mut().zip(column) {
                r[k] = p.map(Into::into);
            }
        }
        filled
    }
}

/// Export formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// C3D (Intel floats, millimetres), as biomechanics tools read it.
    C3d,
    /// OpenSim's marker file (tab-separated, millimetres).
    Trc,
    /// One row per marker per frame: frame, time_s, track, x_m, y_m, z_m, rms_px, label.
    Csv,
    /// Rigid-body poses of a labelled file (`primas label`), one row per body per frame:
    /// position, quaternion, Euler angles (x, y, z body axes), RMS, markers, SDs.
    Bodies,
}

/// Writes `t` to `out` in `format` (for [`Format::Bodies`] use [`crate::labels::bodies_csv`]).
pub fn export(t: &Trajectories, format: Format, out: &Path) -> Result<()> {
    let bytes = match format {
        Format::C3d => crate::c3d::write(t)?,
        Format::Trc => trc(t, out).into_bytes(),
        Format::Csv => csv(t).into_bytes(),
        Format::Bodies => bail!("rigid-body poses are not trajectories: export them from the log"),
    };
    std::fs::write(out, bytes).with_context(|| format!("writing {}", out.display()))
}

fn csv(t: &Trajectories) -> String {
    let mut s = String::from("frame,time_s,track,x_m,y_m,z_m,rms_px,label\n");
    let f0 = t.frames.first().copied().unwrap_or(0);
    for (row, frame) in t.frames.iter().enumerate() {
        for (k, p) in t.positions[row].iter().enumerate() {
            if let Some([x, y, z]) = p {
                let _ = writeln!(
                    s,
                    "{frame},{:.6},{},{},{},{},{:.4},{}",
                    f64::from(frame - f0) / t.rate_hz,
                    t.track[row][k].map_or_else(String::new, |id| id.to_string()),
                    x,
                    y,
                    z,
                    t.rms_px[row][k].unwrap_or(f64::NAN),
                    if t.labelled[k] { t.columns[k].as_str() } else { "" }
                );
            }
        }
    }
    s
}

fn trc(t: &Trajectories, out: &Path) -> String {
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let (frames, markers) = (t.frames.len(), t.columns.len());
    let mut s = format!(
        "PathFileType\t4\t(X/Y/Z)\t{name}\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
         {r}\t{r}\t{frames}\t{markers}\tmm\t{r}\t1\t{frames}\nFrame#\tTime",
        r = t.rate_hz
    );
    for k in 0..markers {
        let _ = write!(s, "\t{}\t\t", t.label(k));
    }
    s.push_str("\n\t");
    for k in 1..=markers {
        let _ = write!(s, "\tX{k}\tY{k}\tZ{k}");
    }
    s.push_str("\n\n");
    for row in 0..frames {
        let _ = write!(s, "{}\t{:.6}", row + 1, row as f64 / t.rate_hz);
        for p in &t.positions[row] {
            match p {
                Some(p) => {
                    let _ = write!(s, "\t{:.4}\t{:.4}\t{:.4}", p[0] * 1e3, p[1] * 1e3, p[2] * 1e3);
                }
                None => s.push_str("\t\t\t"),
            }
        }
        s.push('\n');
    }
    s
}

/// What a file holds, for `primas info`.
pub fn info(log: &Log) -> serde_json::Value {
    let status = log.status.unwrap_or_default();
    serde_json::json!({
        "file": log.path.display().to_string(),
        "kind": if log.points.is_empty() { "recording" } else { "tracks" },
        "cameras": log.camera_count(),
        "frames": if log.frames.is_empty() { log.points.len() } else { log.frames.len() },
        "duration_s": log.duration_s(),
        "rate_hz": log.rate_hz(),
        "packets": log.packets(),
        // Missing camera packets of the stored frames: exact whatever the file's state.
        "dropped_packets": log.missing_packets(),
        "rejected_byte_runs": status.rejected_fragments,
        "crc_errors": status.crc_errors,
        "late_packets": status.late_packets,
        "bytes": status.bytes,
        "markers_per_frame": log.frames.iter().map(|f| f.cameras.iter().flatten().map(|c| c.markers.len()).sum::<usize>()).sum::<usize>() as f64
            / log.frames.len().max(1) as f64,
        "tracks": log.points.iter().flat_map(|f| f.points.iter().map(|p| p.track)).collect::<std::collections::BTreeSet<_>>().len(),
        "points": log.points.iter().map(|f| f.points.len()).sum::<usize>(),
        "calibrated_cameras": log.cameras.is_some(),
        "stream": log.stream,
        "topics": log.topics,
        "truncated": log.truncated,
    })
}

/// `info` for a terminal.
pub fn info_text(v: &serde_json::Value) -> String {
    let g = |k: &str| v.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let mut s = format!(
        "{}: {} from {} cameras, {} frames, {:.2} s at {} Hz\n  {} camera packets stored, {} dropped, {} rejected byte runs, {} late\n",
        g("file").as_str().unwrap_or(""),
        g("kind").as_str().unwrap_or(""),
        g("cameras"),
        g("frames"),
        g("duration_s").as_f64().unwrap_or(0.0),
        g("rate_hz"),
        g("packets"),
        g("dropped_packets"),
        g("rejected_byte_runs"),
        g("late_packets"),
    );
    if g("kind") == "tracks" {
        let _ = writeln!(s, "  {} points on {} tracks", g("points"), g("tracks"));
    }
    if let Some(stream) = v.get("stream").and_then(|s| s.get("cameras")).and_then(|c| c.as_array()) {
        for (c, cam) in stream.iter().enumerate() {
            let _ = writeln!(
                s,
                "  camera {c}: {}x{} px, threshold {}, {} centres",
                cam["width"],
                cam["height"],
                cam["threshold"],
                cam["method"].as_str().unwrap_or("?")
            );
            if let Some(d) = cam.get("details").and_then(|d| d.as_object()) {
                let list: Vec<String> = d.iter().map(|(k, v)| format!("{k} {v}")).collect();
                let _ = writeln!(s, "    {}", list.join(", "));
            }
        }
    }
    if let Some(topics) = v.get("topics").and_then(|t| t.as_object()) {
        let list: Vec<String> = topics.iter().map(|(k, n)| format!("{k} ({n})")).collect();
        let _ = writeln!(s, "  topics: {}", list.join(", "));
    }
    if let Some(t) = v.get("truncated").and_then(|t| t.as_str()) {
        let _ = writeln!(s, "  TRUNCATED: {t}");
    }
    s
}
