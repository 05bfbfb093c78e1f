//! `primas demo`: the whole chain on the simulated rig, through the real serial path.
//!
//! For each trial the virtual box runs on a pseudo-terminal in a thread, `record` reads it
//! through the serial port code into an MCAP log, and the commands' own functions calibrate,
//! reconstruct and export; the result is compared with the sim's ground truth.
//!
//! With `--footage FORMAT` the box's cameras are filmed instead: every frame is written as
//! PNG or 16-bit TIFF sequences or FFV1 video, `primas detect` turns the footage into the
//! recording, and the box's own stream of the same frames is recorded beside it to check
//! that the centres are bit for bit the box's.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use primas_calib::{Camera, Vec3};

use crate::calibrate::{CalibrateSettings, Method};
use crate::record::{RecordOptions, RecordSummary};
use crate::tracks::{Format, Trajectories};
use crate::vbox::{BoxOutput, FootageFormat, SceneKind, SimSettings, Truth, VirtualBox};

/// Runs the box for `settings` on a pty and records it into `out`; returns the truth too.
pub fn record_over_pty(settings: SimSettings, out: &Path) -> Result<(Truth, RecordSummary)> {
    let truth = Truth::new(settings)?;
    let vbox = VirtualBox::new(truth.clone());
    let (path_tx, path_rx) = std::sync::mpsc::channel();
    let box_thread = std::thread::spawn(move || {
        crate::vbox::run_on_link(vbox, &BoxOutput::Pty, true, true, Duration::from_secs(2), |p| {
            let _ = path_tx.send(p.to_string());
        })
    });
    let path = path_rx.recv_timeout(Duration::from_secs(10)).map_err(|_| anyhow!("the virtual box did not start"))?;
    let options = RecordOptions { frames: Some(settings.frames as u64), annotations: true, ..RecordOptions::default() };
    let summary = crate::record::record_port(&path, 2_000_000, out, &options)?;
    box_thread.join().map_err(|_| anyhow!("the virtual box panicked"))??;
    Ok((truth, summary))
}

/// Films the box's cameras as `format` footage in `work`, detects it into `out` with the
/// box's own settings (threshold, centre method, ring floor, wire precision), records the
/// box's own stream of the same frames beside it, and says how many camera frames agree
/// bit for bit.
pub fn record_from_footage(
    settings: SimSettings,
    format: FootageFormat,
    work: &Path,
    out: &Path,
) -> Result<(Truth, String)> {
    let truth = Truth::new(settings)?;
    let mut vbox = VirtualBox::new(truth.clone());
    let t = Instant::now();
    let sources = vbox.write_footage(work, format, &indicatif::ProgressBar::hidden())?;
    let written = t.elapsed().as_secs_f64();
    let bytes: u64 = sources.iter().map(|s| dir_size(s)).sum();
    let options = RecordOptions { frames: Some(settings.frames as u64), annotations: true, ..RecordOptions::default() };
    let mut detect = primas_footage::DetectOptions {
        threshold: primas_footage::Threshold::Fixed(settings.threshold),
        method: settings.method,
        floor: Some(vbox.ring_floor()),
        ..Default::default()
    };
    if format == FootageFormat::Tiff16 {
        detect.threshold = primas_footage::Threshold::Fixed(settings.threshold * 257);
        detect.floor = detect.floor.map(|f| f * 257);
    }
    let detect_settings = crate::detect::DetectSettings {
        sources: sources.iter().map(|s| s.display().to_string()).collect(),
        channel: primas_footage::Channel::Luminance,
        offsets: Vec::new(),
        rate_hz: Some(vbox.rate_hz()),
        detect: vec![detect],
        background: None,
        masks: Vec::new(),
        rois: Vec::new(),
        highpass: None,
        skip_bad: false,
        wire_precision: true,
        record: options.clone(),
    };
    let summary = crate::detect::detect(&detect_settings, out)?;
    // The box's own stream of the same frames, as `record` stores it.
    let capture = work.join("box-stream.bin");
    let stream = VirtualBox::new(truth.clone()).stream_all()?;
    std::fs::write(&capture, &stream).with_context(|| format!("writing {}", capture.display()))?;
    let boxed = crate::record::record_file(&capture, &work.join("box.mcap"), &options)?;
    let (ours, theirs) = (crate::log::read_log(out)?, crate::log::read_log(&work.join("box.mcap"))?);
    let (mut same, mut total, mut markers) = (0usize, 0usize, 0usize);
    for (a, b) in ours.frames.iter().zip(&theirs.frames) {
        for (x, y) in a.cameras.iter().zip(&b.cameras) {
            total += 1;
            if let (Some(x), Some(y)) = (x, y)
                && x.markers == y.markers
            {
                same += 1;
                markers += x.markers.len();
            }
        }
    }
    let text = format!(
        "{format:?} footage: {} frames x {} cameras written in {written:.1} s ({:.1} MB) to {}\n\
         detect: {} frames in {:.1} s = {:.0} frames/s; {same} of {total} camera frames ({markers} markers) \
         bit-identical to the box's own stream ({} frames recorded from it)",
        settings.frames,
        sources.len(),
        bytes as f64 / 1e6,
        work.display(),
        summary.frames,
        summary.seconds,
        summary.frames as f64 / summary.seconds.max(1e-9),
        boxed.status.frames,
    );
    if same != total || ours.frames.len() != theirs.frames.len() {
        bail!("{text}\nthe footage's centres differ from the box's");
    }
    Ok((truth, text))
}

/// Bytes in a file or, recursively, a folder.
fn dir_size(path: &Path) -> u64 {
    match std::fs::read_dir(path) {
        Ok(entries) => entries.flatten().map(|e| dir_size(&e.path())).sum(),
        Err(_) => std::fs::metadata(path).map_or(0, |m| m.len()),
    }
}

/// Reconstructed points against the truth (expressed by `to_frame` in the cameras' world
/// frame): share of markers seen by ≥ 2 cameras found within 10 mm, RMS per coordinate.
fn accuracy(tracks: &crate::log::Log, truth: &Truth, to_frame: &dyn Fn(&Vec3) -> Vec3) -> (f64, f64) {
    let observations = primas_sim::observe_scene(
        &truth.rig,
        &truth.scene,
        &primas_sim::ObserveSettings { noise_px: 0.0, ..Default::default() },
        0,
    );
    let (mut sum2, mut matched, mut visible) = (0.0, 0usize, 0usize);
    for points in &tracks.points {
        let f = points.frame as usize;
        let Some(frame) = truth.scene.frames.get(f) else { continue };
        visible += (0..truth.scene.marker_count())
            .filter(|&m| observations[f].iter().filter(|cam| cam.iter().any(|o| o.marker == m)).count() >= 2)
            .count();
        let true_points: Vec<Vec3> = frame.markers.iter().flatten().map(to_frame).collect();
        for p in &points.points {
            let x = Vec3::from(p.position);
            let d = true_points.iter().map(|t| (x - t).norm()).fold(f64::INFINITY, f64::min);
            if d < 0.01 {
                sum2 += d * d;
                matched += 1;
            }
        }
    }
    (100.0 * matched as f64 / visible.max(1) as f64, (sum2 / matched.max(1) as f64 / 3.0).sqrt())
}

/// How a labelled track file compares with the truth: points named right (within 10 mm of
/// the marker of that name), points named, and the tracks each named marker was joined from.
fn label_accuracy(labelled: &crate::log::Log, truth: &Truth, to_frame: &dyn Fn(&Vec3) -> Vec3) -> (usize, usize, f64) {
    let names = &truth.scene.marker_names;
    let (mut right, mut named) = (0, 0);
    let mut tracks: std::collections::BTreeMap<&str, std::collections::BTreeSet<u64>> =
        std::collections::BTreeMap::new();
    for points in &labelled.points {
        let Some(frame) = truth.scene.frames.get(points.frame as usize) else { continue };
        for p in &points.points {
            let Some(label) = &p.label else { continue };
            named += 1;
            tracks.entry(label.as_str()).or_default().insert(p.track);
            let at = names.iter().position(|n| n == label).and_then(|m| frame.markers[m]).map(|t| to_frame(&t));
            right += usize::from(at.is_some_and(|t| (Vec3::from(p.position) - t).norm() < 0.01));
        }
    }
    let per_marker =
        tracks.values().map(std::collections::BTreeSet::len).sum::<usize>() as f64 / tracks.len().max(1) as f64;
    (right, named, per_marker)
}

/// The firmware's centres in a recording against the exact projections (nearest within
/// 1 px), RMS per axis.
fn centre_error(log: &crate::log::Log, truth: &Truth) -> f64 {
    let exact = primas_sim::observe_scene(
        &truth.rig,
        &truth.scene,
        &primas_sim::ObserveSettings { noise_px: 0.0, ..Default::default() },
        0,
    );
    let (mut sum2, mut n) = (0.0, 0usize);
    for frame in &log.frames {
        let Some(views) = exact.get(frame.frame as usize) else { continue };
        for (c, cam) in frame.cameras.iter().enumerate() {
            for m in cam.iter().flat_map(|cc| &cc.markers) {
                let p = nalgebra::Vector2::new(m.0, m.1);
                let d2 = views[c].iter().map(|o| (o.true_pixel - p).norm_squared()).fold(f64::INFINITY, f64::min);
                if d2 < 1.0 {
                    sum2 += d2;
                    n += 1;
                }
            }
        }
    }
    (sum2 / n.max(1) as f64 / 2.0).sqrt()
}

/// Records one trial: over the pty, or filmed as `footage` and detected.
fn record_trial(settings: SimSettings, out: &Path, footage: Option<FootageFormat>) -> Result<(Truth, String)> {
    match footage {
        None => record_over_pty(settings, out).map(|(truth, rec)| (truth, rec.describe())),
        Some(format) => {
            let work = out.with_extension("footage");
            let _ = std::fs::remove_dir_all(&work);
            record_from_footage(settings, format, &work, out)
        }
    }
}

pub fn run(out: &Path, seed: u64, footage: Option<FootageFormat>) -> Result<()> {
    let started = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating the output folder {}", out.display()))?;
    let file = |name: &str| -> PathBuf { out.join(name) };
    match footage {
        None => println!(
            "primas demo (seed {seed}): the virtual PRIMAS box on a pseudo-terminal, recorded through the serial port code"
        ),
        Some(f) => println!(
            "primas demo (seed {seed}): the virtual box's cameras filmed as {f:?} footage, through primas detect"
        ),
    }
    let base = SimSettings { seed, ..SimSettings::default() };

    // 1. Plate: 12 poses, identified in the raw centres, calibrated with no initial estimate.
    let (plate_truth, rec) =
        record_trial(SimSettings { scene: SceneKind::Plate, frames: 12, ..base }, &file("plate.mcap"), footage)?;
    plate_truth.write(&file("truth"))?;
    println!("record  plate: {}", rec.replace('\n', "\n        "));
    let plate_log = crate::log::read_log(&file("plate.mcap"))?;
    let settings = CalibrateSettings {
        method: Method::Plate,
        plate: (6, 8, crate::vbox::sim_plate().spacing),
        wand: crate::vbox::WAND_POSITIONS.to_vec(),
        interior: None,
        refine_interior: false,
        refine_only: None,
        fixed_aspect: false,
        interior_groups: None,
        reference_camera: 0,
        max_iterations: 300,
        inlier_threshold_px: None,
        start_from_given: false,
        refine_window: false,
        refine_object_index: false,
    };
    let plate_cal = crate::calibrate::calibrate(&plate_log, &settings)?;
    primas_calib::save_cameras(&file("plate-cameras.json"), &plate_cal.cameras)?;
    plate_cal.write_report(&file("plate-report"), Method::Plate, &file("plate.mcap"))?;
    println!(
        "calibrate plate: {} poses, {} iterations, RMS per camera {:.3?} px -> plate-cameras.json, plate-report/index.html",
        plate_cal.frames_used, plate_cal.iterations, plate_cal.rms_px
    );

    // 2. Wand, the paper's mode: the plate's interiors held, camera 0 (in the plate's frame)
    // the reference, the other exteriors from the automatic start. (Full mode would refine
    // the interiors too, but camera 0's moving interior turns the frame slightly: a world
    // frame from an L-frame then has to follow.)
    let (_, rec) =
        record_trial(SimSettings { scene: SceneKind::Wand, frames: 3000, ..base }, &file("wand.mcap"), footage)?;
    println!("record  wand:  {}", rec.replace('\n', "\n        "));
    let wand_log = crate::log::read_log(&file("wand.mcap"))?;
    let t = Instant::now();
    let wand_cal = crate::calibrate::calibrate(
        &wand_log,
        &CalibrateSettings { method: Method::Wand, interior: Some(plate_cal.cameras.clone()), ..settings.clone() },
    )?;
    primas_calib::save_cameras(&file("wand-cameras.json"), &wand_cal.cameras)?;
    println!(
        "calibrate wand: {} frames used ({} dropped), {} iterations in {:.2} s, RMS {:.3?} px; {} -> wand-cameras.json",
        wand_cal.frames_used,
        wand_cal.frames_dropped,
        wand_cal.iterations,
        t.elapsed().as_secs_f64(),
        wand_cal.rms_px,
        wand_cal.notes.last().map_or("", String::as_str)
    );

    // 3. Walk: recorded, reconstructed and tracked, exported.
    let (walk_truth, rec) =
        record_trial(SimSettings { scene: SceneKind::Walk, frames: 1000, ..base }, &file("walk.mcap"), footage)?;
    println!("record  walk:  {}", rec.replace('\n', "\n        "));
    let walk_log = crate::log::read_log(&file("walk.mcap"))?;
    println!(
        "firmware: ring centres of the walk {:.4} px RMS per axis from the true projections",
        centre_error(&walk_log, &walk_truth)
    );
    // The calibrations' world frame is the plate in its first pose.
    let pose0 = plate_truth.plate_poses[0];
    let to_plate = move |x: &Vec3| pose0.rotation.inverse() * (x - pose0.translation);
    let identity = |x: &Vec3| *x;
    let volume_height = primas_sim::Volume::cube_on_floor(3.0).height();
    // The true cameras carry the wand calibration's residuals as their centroid noise, as the
    // calibrated ones do: the correspondence tolerances scale with it, so all three reconstruct
    // at the same tolerances (with the 0.1 px default the true cameras' gates were 7× looser
    // and their walk 0.377 mm RMS instead of 0.204).
    let true_cameras: Vec<Camera> = walk_truth
        .rig
        .cameras
        .iter()
        .zip(&wand_cal.cameras)
        .map(|(c, w)| Camera { residual_rms_px: w.residual_rms_px, ..c.clone() })
        .collect();
    for (label, cameras, name, frame) in [
        ("true cameras", &true_cameras, "walk-tracks-true.mcap", &identity as &dyn Fn(&Vec3) -> Vec3),
        ("plate cameras", &plate_cal.cameras, "walk-tracks-plate.mcap", &to_plate),
        ("wand cameras", &wand_cal.cameras, "walk-tracks.mcap", &to_plate),
    ] {
        let summary = crate::tracks::reconstruct(&walk_log, cameras, &file(name), false)?;
        let tracks = crate::log::read_log(&file(name))?;
        let (found, rms) = accuracy(&tracks, &walk_truth, frame);
        println!(
            "reconstruct walk, {label}: {found:.2} % of markers seen by >= 2 cameras within 10 mm, {:.3} mm RMS per coordinate \
             = 1:{:.0} of the 3 m volume (paper: 1:3000); {} tracks, {:.0} frames/s -> {name}",
            rms * 1e3,
            volume_height / rms,
            summary.tracks,
            summary.frames as f64 / summary.seconds.max(1e-9)
        );
    }

    // 4. Labelling: a marker set learnt from the first second of the truth (a labelled trial,
    // as a lab's system exports one), the wand cameras' tracks named with it and exported.
    walk_truth.write(&file("walk-truth"))?;
    let set = crate::labels::create_markerset(
        &file("walk-truth/markers.c3d"),
        &[],
        Some(1.0),
        &primas_recon::LearnOptions::default(),
    )?;
    std::fs::write(file("walk-markerset.json"), set.to_json())?;
    let tracks = crate::log::read_log(&file("walk-tracks.mcap"))?;
    let summary =
        crate::labels::label_log(&tracks, &set, &file("walk-labelled.mcap"), false, crate::record::LogFormat::Json)?;
    let labelled = crate::log::read_log(&file("walk-labelled.mcap"))?;
    let (right, named, tracks_per_marker) = label_accuracy(&labelled, &walk_truth, &to_plate);
    println!(
        "label   walk: {:.2} % of {} points named ({:.2} % of them at their marker), {} of {} markers found, \
         {tracks_per_marker:.2} tracks per marker joined into one named trajectory each; {:.0} frames/s -> walk-labelled.mcap",
        100.0 * summary.labelled as f64 / summary.points.max(1) as f64,
        summary.points,
        100.0 * right as f64 / named.max(1) as f64,
        summary.markers_found,
        summary.markers,
        summary.frames as f64 / summary.seconds.max(1e-9)
    );
    let trajectories = Trajectories::from_log(&labelled)?;
    crate::tracks::export(&trajectories, Format::C3d, &file("walk.c3d"))?;
    crate::tracks::export(&trajectories, Format::Csv, &file("walk.csv"))?;
    println!(
        "export: walk.c3d and walk.csv ({} trajectories, {} of them named markers); ground truth in truth/ and walk-truth/; all in {} ({:.1} s)",
        trajectories.columns.len(),
        trajectories.columns.iter().filter(|c| set.markers.contains(c)).count(),
        out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
