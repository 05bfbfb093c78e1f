//! `primas markerset create` and `primas label`: from anonymous tracks to named markers and
//! rigid bodies.

use std::path::Path;

use anyhow::{Context, Result, bail};
use primas_calib::Vec3;
use primas_recon::{LabelOptions, Labeller, LearnOptions, MarkerSet, fit_body, label_trial};

use crate::log::{
    self, BODIES_SCHEMA, BodiesFrame, BodyPose, FRAME_TRANSFORMS_SCHEMA, Log, LogWriter, MARKERSET_SCHEMA, PointsFrame,
    Time,
};
use crate::record::LogFormat;
use crate::tracks::Trajectories;

/// A labelled trial: marker names, frame rate (Hz) and `[frame][marker]` positions.
pub type LabelledTrial = (Vec<String>, f64, Vec<Vec<Option<Vec3>>>);

/// A labelled trial from a C3D file or a labelled track file (unlabelled tracks count as
/// markers named `T0042`).
pub fn labelled_trial(path: &Path) -> Result<LabelledTrial> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let to_vec = |p: &Option<[f64; 3]>| p.map(|p| Vec3::new(p[0], p[1], p[2]));
    if bytes.starts_with(b"\x89MCAP") {
        let t = Trajectories::from_log(&log::read_log(path)?)?;
        let rows = t.positions.iter().map(|r| r.iter().map(to_vec).collect()).collect();
        return Ok((t.columns, t.rate_hz, rows));
    }
    let c = crate::c3d::read(&bytes, &path.display().to_string())?;
    for w in &c.warnings {
        eprintln!("warning: {}: {w}", path.display());
    }
    let rows = c.positions.iter().map(|r| r.iter().map(to_vec).collect()).collect();
    Ok((c.labels, c.rate_hz, rows))
}

/// Learns a marker set from the first `seconds` of a labelled trial, keeping the markers
/// `names` (all when empty).
pub fn create_markerset(
    path: &Path,
    names: &[String],
    seconds: Option<f64>,
    options: &LearnOptions,
) -> Result<MarkerSet> {
    let (all, rate, rows) = labelled_trial(path)?;
    let keep: Vec<usize> = if names.is_empty() {
        (0..all.len()).collect()
    } else {
        names
            .iter()
            .map(|n| {
                all.iter().position(|a| a == n).ok_or_else(|| {
                    anyhow::anyhow!("{}: no marker named \"{n}\" (it has {})", path.display(), all.join(", "))
                })
            })
            .collect::<Result<_>>()?
    };
    let frames = match seconds {
        Some(s) if !(s.is_finite() && s > 0.0) => bail!("--seconds {s}: must be a positive duration"),
        Some(s) => ((s * rate).round() as usize).clamp(1, rows.len()),
        None => rows.len(),
    };
    let rows: Vec<Vec<Option<Vec3>>> =
        rows[..frames].iter().map(|r| keep.iter().map(|&k| r.get(k).copied().flatten()).collect()).collect();
    let kept: Vec<String> = keep.iter().map(|&k| all[k].clone()).collect();
    let name = path.file_stem().map_or_else(|| "markerset".into(), |s| s.to_string_lossy().into_owned());
    let set = MarkerSet::learn(&name, &kept, &rows, options);
    if set.links.is_empty() {
        bail!(
            "{}: no pair of markers kept a steady distance over {frames} frames (within {} m): no marker set to learn",
            path.display(),
            options.max_link_range
        );
    }
    Ok(set)
}

/// What a labelling did.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelSummary {
    pub frames: usize,
    pub points: usize,
    pub labelled: usize,
    /// Marker names that were given to at least one point.
    pub markers_found: usize,
    pub markers: usize,
    /// Frames with a pose, per rigid body.
    pub body_frames: Vec<(String, usize)>,
    pub seconds: f64,
}

impl LabelSummary {
    pub fn describe(&self, out: &Path) -> String {
        let bodies: Vec<String> = self.body_frames.iter().map(|(n, f)| format!("{n} {f}")).collect();
        format!(
            "labelled {} of {} points ({:.2} %) in {} frames: {} of the {} markers found; rigid-body poses in frames: {}; {:.0} frames/s; wrote {}",
            self.labelled,
            self.points,
            100.0 * self.labelled as f64 / self.points.max(1) as f64,
            self.frames,
            self.markers_found,
            self.markers,
            if bodies.is_empty() { "none (no segments)".into() } else { bodies.join(", ") },
            self.frames as f64 / self.seconds.max(1e-9),
            out.display()
        )
    }
}

/// Every segment's pose in one frame from the labelled points, `(marker, position)`. With no
/// covariance in a track file, each pose's covariance is the fit's own
/// ([`primas_recon::BodyFit::a_posteriori_covariance`]): given with four or more markers.
pub fn body_poses(set: &primas_recon::markerset::Model, labelled: &[(usize, Vec3)]) -> Vec<BodyPose> {
    let mut out = Vec::new();
    for seg in &set.segments {
        let unit = nalgebra::Matrix3::identity();
        let observed: Vec<Option<(Vec3, nalgebra::Matrix3<f64>)>> =
            seg.markers.iter().map(|m| labelled.iter().find(|(l, _)| l == m).map(|(_, p)| (*p, unit))).collect();
        let Ok(fit) = fit_body(&seg.positions, &observed) else { continue };
        let n = fit.markers_used;
        let covariance = fit.a_posteriori_covariance();
        let sd = |i: usize| covariance.map(|c| c[(i, i)].sqrt());
        let triple = |a: usize, scale: f64| Some([sd(a)? * scale, sd(a + 1)? * scale, sd(a + 2)? * scale]);
        let q = fit.pose.quaternion_xyzw();
        out.push(BodyPose {
            name: seg.name.clone(),
            position: fit.pose.translation.into(),
            rotation_xyzw: q,
            euler_xyz_deg: fit.pose.euler_xyz_deg(),
            rms_m: fit.rms,
            markers_used: n,
            residuals_m: fit.residuals.clone(),
            position_sd_m: triple(3, 1.0),
            rotation_sd_deg: triple(0, 1.0_f64.to_degrees()),
        });
    }
    out
}

/// The rigid bodies of a frame as Foxglove frame transforms (`world` → body name).
fn body_transforms(bodies: &[BodyPose], time: Time) -> serde_json::Value {
    let transforms: Vec<serde_json::Value> = bodies
        .iter()
        .map(|b| {
            let [x, y, z, w] = b.rotation_xyzw;
            serde_json::json!({"timestamp": time, "parent_frame_id": "world", "child_frame_id": b.name,
                "translation": {"x": b.position[0], "y": b.position[1], "z": b.position[2]},
                "rotation": {"x": x, "y": y, "z": z, "w": w}})
        })
        .collect();
    serde_json::json!({ "transforms": transforms })
}

/// Labels every frame of the track file `log` with `set` and writes a labelled track file:
/// the points with their names, the rigid bodies' poses (`/primas/bodies` and `/tf`), the
/// marker set itself, and the recording's stream and cameras as they were.
pub fn label_log(log: &Log, set: &MarkerSet, out: &Path, progress: bool, format: LogFormat) -> Result<LabelSummary> {
    if log.points.is_empty() {
        bail!("{}: no reconstructed points to label; make a track file with `primas reconstruct`", log.path.display());
    }
    let started = std::time::Instant::now();
    let labeller = Labeller::new(set, LabelOptions::default()).map_err(|e| anyhow::anyhow!("marker set: {e}"))?;
    let model = labeller.model().clone();
    let input: Vec<Vec<(u64, Vec3)>> = log
        .points
        .iter()
        .map(|f| f.points.iter().map(|p| (p.track, Vec3::new(p.position[0], p.position[1], p.position[2]))).collect())
        .collect();
    let labels = label_trial(&labeller, &input);

    let mut writer = LogWriter::create(out)?;
    let mut frames_out = crate::tracks::TrackFrames::new(format);
    let t0 = log.points[0].timestamp_us;
    log::write_rig(&mut writer, log.stream.as_ref(), log.cameras.as_deref(), t0)?;
    writer.write(log::TOPIC_MARKERSET, MARKERSET_SCHEMA, t0 * 1000, set)?;
    let bar =
        if progress { indicatif::ProgressBar::new(log.points.len() as u64) } else { indicatif::ProgressBar::hidden() };
    let mut summary = LabelSummary {
        frames: log.points.len(),
        points: 0,
        labelled: 0,
        markers_found: 0,
        markers: set.markers.len(),
        body_frames: model.segments.iter().map(|s| (s.name.clone(), 0)).collect(),
        seconds: 0.0,
    };
    let mut found = vec![false; set.markers.len()];
    for (f, frame) in log.points.iter().enumerate() {
        let mut points = frame.points.clone();
        let mut named = Vec::new();
        for (p, l) in points.iter_mut().zip(&labels[f]) {
            p.label = l.map(|m| set.markers[m].clone());
            if let Some(m) = *l {
                found[m] = true;
                named.push((m, Vec3::new(p.position[0], p.position[1], p.position[2])));
            }
        }
        summary.points += points.len();
        summary.labelled += named.len();
        let bodies = body_poses(&model, &named);
        for b in &bodies {
            if let Some(entry) = summary.body_frames.iter_mut().find(|(n, _)| *n == b.name) {
                entry.1 += 1;
            }
        }
        let (time, ns) = (Time::from_us(frame.timestamp_us), frame.timestamp_us * 1000);
        let labelled = PointsFrame { frame: frame.frame, timestamp_us: frame.timestamp_us, points };
        frames_out.write(&mut writer, &labelled, true)?;
        if !bodies.is_empty() {
            writer.write(log::TOPIC_TRANSFORMS, FRAME_TRANSFORMS_SCHEMA, ns, &body_transforms(&bodies, time))?;
        }
        writer.write(
            log::TOPIC_BODIES,
            BODIES_SCHEMA,
            ns,
            &BodiesFrame { frame: frame.frame, timestamp_us: frame.timestamp_us, bodies },
        )?;
        writer.flush_if_due()?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    writer.finish()?;
    summary.markers_found = found.iter().filter(|&&f| f).count();
    summary.seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

/// The rigid bodies of a labelled track file as CSV: one row per body per frame.
pub fn bodies_csv(log: &Log) -> Result<String> {
    use std::fmt::Write as _;
    if log.bodies.is_empty() {
        bail!(
            "{}: no rigid-body poses (topic {}); make them with `primas label`",
            log.path.display(),
            log::TOPIC_BODIES
        );
    }
    let mut s = String::from(
        "frame,time_s,body,x_m,y_m,z_m,qx,qy,qz,qw,rx_deg,ry_deg,rz_deg,rms_m,markers,sd_x_m,sd_y_m,sd_z_m,sd_rx_deg,sd_ry_deg,sd_rz_deg\n",
    );
    let t0 = log.bodies[0].timestamp_us;
    for f in &log.bodies {
        for b in &f.bodies {
            let _ = write!(s, "{},{:.6},{}", f.frame, f.timestamp_us.saturating_sub(t0) as f64 * 1e-6, b.name);
            for v in b.position.iter().chain(&b.rotation_xyzw).chain(&b.euler_xyz_deg) {
                let _ = write!(s, ",{v}");
            }
            let _ = write!(s, ",{},{}", b.rms_m, b.markers_used);
            for v in b.position_sd_m.unwrap_or([f64::NAN; 3]).iter().chain(&b.rotation_sd_deg.unwrap_or([f64::NAN; 3]))
            {
                let _ = write!(s, ",{v}");
            }
            s.push('\n');
        }
    }
    Ok(s)
}
