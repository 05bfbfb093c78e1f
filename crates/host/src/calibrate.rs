//! `primas calibrate`: identification of the calibration object in a recording's raw
//! centres, then the plate, wand or single-marker calibration of `primas-calib`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use nalgebra::Vector2;
use primas_calib::plate::{PlateObservation, PlateOptions};
use primas_calib::wand::{StickObservation, WandOptions};
use primas_calib::{Camera, Vec3};

use crate::log::Log;

/// Which calibration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// The paper's plate (SMAC): a grid of markers in several poses; no prior cameras.
    Plate,
    /// A stick of markers (paper eq. 8) waved through the volume; interiors from --interior.
    Wand,
    /// One marker moved through the volume; interiors from --interior; scale left free.
    SingleMarker,
    /// A 3-D calibration body seen once by each camera, as an OpenPTV calibration project
    /// holds it: the four points clicked in each camera (`man_ori`) as the start, the body's
    /// points found among the calibration images' detections (`<image>_targets`).
    Body,
}

/// The calibration's settings.
#[derive(Clone, Debug)]
// Independent switches, as the command line's flags are.
#[allow(clippy::struct_excessive_bools)]
pub struct CalibrateSettings {
    pub method: Method,
    /// Plate: rows, columns, spacing (world units).
    pub plate: (usize, usize, f64),
    /// Wand: marker positions along the stick.
    pub wand: Vec<f64>,
    /// Wand, single marker: the cameras whose interiors are known (and, with
    /// `start_from_given`, exteriors).
    pub interior: Option<Vec<Camera>>,
    pub refine_interior: bool,
    /// With `refine_interior`, only these interior parameters (indices into
    /// [`primas_calib::camera::INTERIOR_NAMES`]); `None` refines them all.
    pub refine_only: Option<Vec<usize>>,
    /// With `refine_interior`, fy moves with fx ([`WandOptions::fixed_aspect`]).
    pub fixed_aspect: bool,
    /// With `refine_interior`, cameras that share their interior.
    pub interior_groups: Option<InteriorGroups>,
    pub reference_camera: usize,
    pub max_iterations: usize,
    /// Wand, single marker: the start's inlier distance in pixels; `None` reads it from the
    /// data ([`WandOptions::inlier_threshold_px`]).
    pub inlier_threshold_px: Option<f64>,
    /// Wand, single marker: refine the exteriors of `interior` instead of the automatic start
    /// ([`WandOptions::start_from_given`]).
    pub start_from_given: bool,
    /// Wand, single marker, through windows: [`WandOptions::refine_window`].
    pub refine_window: bool,
    /// Wand, single marker, through windows: [`WandOptions::refine_object_index`].
    pub refine_object_index: bool,
}

/// Cameras that share their interior ([`WandOptions::interior_groups`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum InteriorGroups {
    /// Every camera: one model.
    All,
    /// A group label per camera.
    Labels(Vec<usize>),
}

/// A calibration's outcome, with what the report needs.
#[derive(Clone, Debug)]
pub struct Calibrated {
    pub cameras: Vec<Camera>,
    pub rms_px: Vec<f64>,
    pub std: Vec<Vec<(&'static str, f64)>>,
    pub frames_used: usize,
    pub frames_dropped: usize,
    pub iterations: usize,
    pub converged: bool,
    /// Per camera: residual vectors (pixels) of every observation used.
    pub residuals: Vec<Vec<Vector2<f64>>>,
    /// Per camera: the observed pixel of each of those residuals.
    pub observed: Vec<Vec<Vector2<f64>>>,
    /// World points the calibration placed (plate markers, wand markers), for the layout.
    pub points: Vec<Vec3>,
    /// Free-text lines for the summary (wand length, scale, …).
    pub notes: Vec<String>,
}

/// Every camera's centres and areas of one frame.
fn views(frame: &crate::log::CentresFrame, cameras: usize) -> Vec<(Vec<Vector2<f64>>, Vec<f64>)> {
    (0..cameras)
        .map(|c| {
            frame.cameras.get(c).and_then(Option::as_ref).map_or_else(Default::default, |cc| {
                (
                    cc.markers.iter().map(|m| Vector2::new(m.0, m.1)).collect(),
                    cc.markers.iter().map(|m| f64::from(m.2)).collect(),
                )
            })
        })
        .collect()
}

/// Runs the calibration on a recording.
pub fn calibrate(log: &Log, settings: &CalibrateSettings) -> Result<Calibrated> {
    let cameras = log.camera_count();
    if log.frames.is_empty() {
        bail!("{}: the recording has no frames", log.path.display());
    }
    if cameras == 0 {
        bail!("{}: the recording describes no cameras", log.path.display());
    }
    let sizes: Vec<(u32, u32)> = match &log.stream {
        Some(s) => s.cameras.iter().map(|c| (u32::from(c.width), u32::from(c.height))).collect(),
        None => bail!("{}: no stream description, so the image sizes are unknown", log.path.display()),
    };
    if settings.method == Method::Plate
        && let Some(flag) = [
            (settings.start_from_given, "--from-given"),
            (settings.refine_window, "--refine-window"),
            (settings.refine_object_index, "--refine-object-index"),
        ]
        .iter()
        .find_map(|&(set, flag)| set.then_some(flag))
    {
        bail!("{flag} is for --method wand or single-marker: the plate calibration starts from nothing");
    }
    match settings.method {
        Method::Plate => plate(log, settings, cameras, &sizes),
        Method::Wand | Method::SingleMarker => stick(log, settings, cameras),
        Method::Body => bail!("--method body takes an OpenPTV calibration project, not a recording"),
    }
}

fn plate(log: &Log, settings: &CalibrateSettings, cameras: usize, sizes: &[(u32, u32)]) -> Result<Calibrated> {
    let (rows, cols, spacing) = settings.plate;
    let points: Vec<Vec3> = (0..rows)
        .flat_map(|r| (0..cols).map(move |c| Vec3::new(c as f64 * spacing, r as f64 * spacing, 0.0)))
        .collect();
    let mut observations = Vec::new();
    let (mut poses, mut views_found, mut views_total) = (0usize, 0usize, 0usize);
    for frame in &log.frames {
        let mut any = false;
        for (c, (centres, areas)) in views(frame, cameras).into_iter().enumerate() {
            if centres.is_empty() {
                continue;
            }
            views_total += 1;
            if let Some(ids) = primas_calib::plate::identify_plate(&centres, &areas, rows, cols) {
                views_found += 1;
                any = true;
                for (marker, id) in ids.iter().enumerate() {
                    if let Some(k) = id {
                        observations.push(PlateObservation { camera: c, pose: poses, marker, pixel: centres[*k] });
                    }
                }
            }
        }
        poses += usize::from(any);
    }
    if poses < 3 {
        bail!(
            "{}: the {rows} x {cols} plate was found in {poses} frame(s) ({views_found} of {views_total} camera views); \
             a plate calibration needs 3 or more poses (right --plate size?)",
            log.path.display()
        );
    }
    let mut options = PlateOptions::default();
    options.solve.max_iterations = settings.max_iterations;
    let cal = primas_calib::plate::calibrate_plate(&points, &observations, sizes, &options)?;
    let mut residuals = vec![Vec::new(); cameras];
    let mut observed = vec![Vec::new(); cameras];
    for o in &observations {
        let pose = &cal.poses[o.pose];
        let x = pose.rotation * points[o.marker] + pose.translation;
        if let Some(p) = cal.cameras[o.camera].project(&x) {
            residuals[o.camera].push(o.pixel - p);
            observed[o.camera].push(o.pixel);
        }
    }
    let placed: Vec<Vec3> =
        cal.poses.iter().flat_map(|p| points.iter().map(move |x| p.rotation * x + p.translation)).collect();
    Ok(Calibrated {
        cameras: cal.cameras.clone(),
        rms_px: cal.rms_px.clone(),
        std: cal.std.clone(),
        frames_used: poses,
        frames_dropped: log.frames.len() - poses,
        iterations: cal.report.iterations.len(),
        converged: cal.report.converged,
        residuals,
        observed,
        points: placed,
        notes: vec![format!(
            "plate {rows} x {cols} at {spacing} m found in {views_found} of {views_total} camera views; {} outliers; world frame = the plate in its first pose",
            cal.outliers.len()
        )],
    })
}

fn stick(log: &Log, settings: &CalibrateSettings, cameras: usize) -> Result<Calibrated> {
    let Some(initial) = settings.interior.clone() else {
        bail!(
            "--method wand and single-marker need the cameras' interiors: give --interior CAMERAS.json (e.g. from a plate calibration)"
        );
    };
    if initial.len() != cameras {
        bail!("--interior has {} cameras but the recording {} has {cameras}", initial.len(), log.path.display());
    }
    if (settings.refine_window || settings.refine_object_index) && initial.iter().all(|c| c.window.is_none()) {
        let flag = if settings.refine_window { "--refine-window" } else { "--refine-object-index" };
        bail!("{flag}: no camera of --interior looks through a refractive window");
    }
    let single = settings.method == Method::SingleMarker;
    let positions = if single { vec![0.0] } else { settings.wand.clone() };
    let mut observations = Vec::new();
    let mut two_marker = Vec::new();
    let digitized = log.stream.as_ref().is_some_and(|s| s.cameras.iter().all(|c| c.method == crate::import::DIGITIZED));
    for (f, frame) in log.frames.iter().enumerate() {
        if digitized {
            // The digitizer's labels (point numbers from 1) as given; the solve finds
            // swapped ends and mis-clicks itself.
            for (c, cc) in frame.cameras.iter().enumerate().take(cameras) {
                for m in cc.iter().flat_map(|cc| &cc.markers) {
                    let marker = usize::from(m.3).wrapping_sub(1);
                    if marker < positions.len() {
                        observations.push(StickObservation {
                            frame: f,
                            camera: c,
                            marker,
                            pixel: Vector2::new(m.0, m.1),
                        });
                    }
                }
            }
            continue;
        }
        for (c, (centres, _)) in views(frame, cameras).into_iter().enumerate() {
            if single {
                if centres.len() == 1 {
                    observations.push(StickObservation { frame: f, camera: c, marker: 0, pixel: centres[0] });
                }
            } else if positions.len() == 2 {
                if centres.len() == 2 {
                    for (marker, &pixel) in centres.iter().enumerate() {
                        two_marker.push(StickObservation { frame: f, camera: c, marker, pixel });
                    }
                }
            } else if let Some(ids) = primas_calib::wand::find_wand(&centres, &positions) {
                for (marker, &k) in ids.iter().enumerate() {
                    observations.push(StickObservation { frame: f, camera: c, marker, pixel: centres[k] });
                }
            }
        }
    }
    let mut notes = Vec::new();
    if positions.len() == 2 && !digitized {
        let (ordered, dropped) = primas_calib::wand::order_two_marker_wand(
            &initial,
            &two_marker,
            settings.reference_camera,
            settings.inlier_threshold_px,
        );
        notes.push(format!("2-marker wand: order resolved across cameras, {dropped} views dropped as inconsistent"));
        observations = ordered;
    }
    let views_used = {
        let mut v: Vec<(usize, usize)> = observations.iter().map(|o| (o.frame, o.camera)).collect();
        v.dedup();
        v.len()
    };
    let mut options = WandOptions {
        reference_camera: settings.reference_camera,
        refine_interior: settings.refine_interior,
        inlier_threshold_px: settings.inlier_threshold_px,
        fixed_aspect: settings.fixed_aspect,
        interior_groups: settings.interior_groups.as_ref().map(|g| match g {
            InteriorGroups::All => vec![0; initial.len()],
            InteriorGroups::Labels(labels) => labels.clone(),
        }),
        start_from_given: settings.start_from_given,
        refine_window: settings.refine_window,
        refine_object_index: settings.refine_object_index,
        ..WandOptions::default()
    };
    options.solve.max_iterations = settings.max_iterations;
    if let Some(only) = &settings.refine_only {
        for (k, fixed) in options.fixed_interior.iter_mut().enumerate() {
            *fixed = !only.contains(&k);
        }
    }
    let cal = if single {
        primas_calib::wand::calibrate_single_marker(&initial, &observations, None, &options)?
    } else {
        primas_calib::wand::calibrate_wand(&initial, &observations, &positions, &options)?
    };
    notes.insert(0, format!("the object was identified in {views_used} camera views"));
    if let Some((mean, std)) = cal.wand_length {
        notes.push(format!(
            "wand length {:.2} +- {:.2} mm (wand score {:.3}; Argus/easyWand call <= 1 good)",
            mean * 1e3,
            std * 1e3,
            100.0 * std / mean
        ));
    }
    if cal.frames_solved < cal.frames_used {
        notes.push(format!(
            "cameras first solved from an even selection of {} of the {} frames, then from every frame",
            cal.frames_solved, cal.frames_used
        ));
    }
    if !cal.outliers.is_empty() || !cal.swapped.is_empty() {
        notes.push(format!(
            "{} observations set aside as outliers (beyond {} px), {} camera frames with the wand ends swapped",
            cal.outliers.len(),
            cal.outlier_threshold_px.iter().map(|t| format!("{t:.1}")).collect::<Vec<_>>().join("/"),
            cal.swapped.len()
        ));
    }
    if !cal.scale_known {
        notes
            .push("scale unknown: the distance from the reference camera to the first other camera is set to 1".into());
    }
    // Residuals and placed points from the sticks.
    let mut residuals = vec![Vec::new(); cameras];
    let mut observed = vec![Vec::new(); cameras];
    let mut points = Vec::new();
    for (_, o) in observations.iter().enumerate().filter(|(i, _)| cal.outliers.binary_search(i).is_err()) {
        if let Some(Some(stick)) = cal.sticks.get(o.frame) {
            let marker =
                if cal.swapped.contains(&(o.frame, o.camera)) { cal.positions.len() - 1 - o.marker } else { o.marker };
            let x = stick.marker(cal.positions[marker] - cal.positions[0]);
            if let Some(p) = cal.cameras[o.camera].project(&x) {
                residuals[o.camera].push(o.pixel - p);
                observed[o.camera].push(o.pixel);
            }
        }
    }
    for stick in cal.sticks.iter().flatten().step_by(10) {
        points.extend(cal.positions.iter().map(|d| stick.marker(d - cal.positions[0])));
    }
    Ok(Calibrated {
        cameras: cal.cameras.clone(),
        rms_px: cal.rms_px.clone(),
        std: cal.std.clone(),
        frames_used: cal.frames_used,
        frames_dropped: cal.frames_dropped + log.frames.len().saturating_sub(cal.sticks.len()),
        iterations: cal.report.iterations.len(),
        converged: cal.report.converged,
        residuals,
        observed,
        points,
        notes,
    })
}

/// Each camera of an OpenPTV calibration project (`project`: its folder, its `parameters/` or
/// a file in it) from one view of its body: resected from its four clicked points from the
/// `.ori`'s interior and the window (its exterior is not used), the body's points found among
/// the calibration image's detections (`<image>_targets`) and the camera refined on them
/// ([`primas_calib::plate::calibrate_from_clicked`]), with Brown's terms. What is refined:
/// `orient.par`'s flags, unless `--refine` names the interior parameters or
/// `--refine-interior` frees them all; the window's position with its `interfflag` or
/// `--refine-window`.
pub fn openptv_body(project: &Path, settings: &CalibrateSettings) -> Result<Calibrated> {
    use primas_calib::formats::openptv_calibration::read_calibration_project;
    let p = read_calibration_project(project)?;
    let mut notes = p.notes.clone();
    let fixed_interior = match (&settings.refine_only, settings.refine_interior) {
        (Some(only), _) => {
            let mut fixed = [true; primas_calib::camera::INTERIOR_LEN];
            for &k in only {
                fixed[k] = false;
            }
            fixed
        }
        (None, true) => [false; primas_calib::camera::INTERIOR_LEN],
        (None, false) => {
            notes.extend(p.orient.notes.iter().map(|n| format!("orient.par: {n}")));
            p.orient.fixed_interior
        }
    };
    let free: Vec<&str> = primas_calib::camera::INTERIOR_NAMES
        .iter()
        .zip(&fixed_interior)
        .filter(|&(_, &fixed)| !fixed)
        .map(|(n, _)| *n)
        .collect();
    let refine_window = settings.refine_window || p.orient.refine_window;
    notes.push(format!(
        "refined: the exteriors{}{}",
        if free.is_empty() { String::new() } else { format!(", {}", free.join(" ")) },
        if refine_window { ", the windows' positions" } else { "" }
    ));
    let mut options = PlateOptions {
        distortion: primas_calib::DistortionModel::BrownConrady,
        fixed_interior,
        refine_window,
        ..PlateOptions::default()
    };
    options.solve.max_iterations = settings.max_iterations;
    let n = p.views.len();
    let mut out = Calibrated {
        cameras: Vec::with_capacity(n),
        rms_px: Vec::with_capacity(n),
        std: Vec::with_capacity(n),
        frames_used: 1,
        frames_dropped: 0,
        iterations: 0,
        converged: true,
        residuals: Vec::with_capacity(n),
        observed: Vec::with_capacity(n),
        points: p.body.clone(),
        notes,
    };
    for (c, view) in p.views.iter().enumerate() {
        let detections = PathBuf::from(format!("{}_targets", view.image.display()));
        let blobs: Vec<Vector2<f64>> = if detections.is_file() {
            primas_calib::formats::openptv_points::read_targets(&detections)?
                .iter()
                .map(|t| Vector2::new(t.x, t.y))
                .collect()
        } else if view.image.is_file() {
            let found = detect_as_openptv(&view.image, &p.folder.join("parameters/targ_rec.par"), c)?;
            out.notes.push(format!(
                "{}: no {}; {} targets detected in {} with targ_rec.par's settings",
                view.camera.name,
                detections.display(),
                found.len(),
                view.image.display()
            ));
            found
        } else {
            bail!(
                "camera {c}: neither {} (the calibration image's detections, which OpenPTV writes) nor the image {} \
                 is there",
                detections.display(),
                view.image.display()
            );
        };
        let (cal, matched) =
            primas_calib::plate::calibrate_from_clicked(&view.camera, &p.body, &view.clicked, &blobs, &options)
                .map_err(|e| anyhow::anyhow!("camera {c} ({}): {e}", view.camera.name))?;
        let camera = cal.cameras[0].clone();
        let (residuals, observed): (Vec<_>, Vec<_>) =
            matched.iter().filter_map(|o| camera.project(&p.body[o.marker]).map(|q| (o.pixel - q, o.pixel))).unzip();
        out.notes.push(format!(
            "{}: {} of the body's {} points found among {} detections",
            camera.name,
            matched.len(),
            p.body.len(),
            blobs.len()
        ));
        out.iterations = out.iterations.max(cal.report.iterations.len());
        out.converged &= cal.report.converged;
        out.rms_px.push(cal.rms_px[0]);
        out.std.push(cal.std[0].clone());
        out.residuals.push(residuals);
        out.observed.push(observed);
        out.cameras.push(camera);
    }
    Ok(out)
}

/// The targets of an OpenPTV calibration image (camera `c`), found as OpenPTV finds them with
/// its `targ_rec.par` ([`primas_footage::recognise_targets`]).
fn detect_as_openptv(image: &Path, targ_rec: &Path, c: usize) -> Result<Vec<Vector2<f64>>> {
    let text = std::fs::read_to_string(targ_rec).map_err(|e| {
        anyhow::anyhow!("{}: {e} (OpenPTV's detection settings, to detect {})", targ_rec.display(), image.display())
    })?;
    // Four thresholds (one a camera, OpenPTV's four at most), then discont, nnmin, nnmax,
    // nxmin, nxmax, nymin, nymax, sumg_min.
    let v: Vec<u32> = text
        .split_whitespace()
        .map(|t| {
            t.parse::<u16>()
                .map(u32::from)
                .map_err(|_| anyhow::anyhow!("{}: {t:?} is not a whole number of 0 to 65535", targ_rec.display()))
        })
        .collect::<Result<_>>()?;
    if v.len() < 12 || c >= 4 {
        bail!(
            "{}: {} values for camera {c}: 4 thresholds, then discont nnmin nnmax nxmin nxmax nymin nymax sumg_min \
             (OpenPTV's four cameras at most)",
            targ_rec.display(),
            v.len()
        );
    }
    let settings = primas_footage::TargetRecognition {
        threshold: u16::try_from(v[c]).unwrap_or(u16::MAX),
        pixels: [v[5], v[6]],
        width: [v[7], v[8]],
        height: [v[9], v[10]],
        sum_grey_min: u64::from(v[11]),
    };
    let grey = primas_footage::read_image(image, primas_footage::Channel::Luminance)?;
    Ok(primas_footage::recognise_targets(&grey, &settings)?.iter().map(|m| Vector2::new(m.x(), m.y())).collect())
}

impl Calibrated {
    /// The summary printed at the end.
    pub fn describe(&self, method: Method) -> String {
        let mut s = format!(
            "{method:?} calibration: {} cameras, {} frames used ({} dropped), {} iterations{}\n",
            self.cameras.len(),
            self.frames_used,
            self.frames_dropped,
            self.iterations,
            if self.converged { "" } else { " (NOT converged)" }
        );
        for note in &self.notes {
            let _ = writeln!(s, "  {note}");
        }
        for (c, cam) in self.cameras.iter().enumerate() {
            let std: Vec<String> = self.std[c]
                .iter()
                .filter(|(n, _)| ["fx", "fy", "cx", "cy", "tx", "ty", "tz"].contains(n))
                .map(|(n, v)| format!("{n} {v:.2e}"))
                .collect();
            let _ = writeln!(
                s,
                "  {:<6} RMS {:.3} px  f {:.1} {:.1} px  centre ({:.3}, {:.3}, {:.3})  std: {}",
                cam.name,
                self.rms_px[c],
                cam.interior.fx,
                cam.interior.fy,
                cam.exterior.centre().x,
                cam.exterior.centre().y,
                cam.exterior.centre().z,
                if std.is_empty() { "-".to_string() } else { std.join(", ") }
            );
        }
        s
    }

    /// Writes the report's `index.html` into `dir`: residuals and image coverage per camera,
    /// the camera layout ([`crate::report::calibration_report`]).
    pub fn write_report(&self, dir: &Path, method: Method, recording: &Path) -> Result<PathBuf> {
        let summary = format!(
            "Recording <code>{}</code>: {} cameras, {} frames used, {} dropped, {} iterations{}.",
            crate::report::escape(&recording.display().to_string()),
            self.cameras.len(),
            self.frames_used,
            self.frames_dropped,
            self.iterations,
            if self.converged { "" } else { " — <b>not converged</b>" }
        );
        crate::report::calibration_report(
            dir,
            &crate::report::CalibrationPage {
                title: format!("{method:?} calibration"),
                summary,
                notes: &self.notes,
                cameras: &self.cameras,
                rms_px: &self.rms_px,
                observed: &self.observed,
                residuals: &self.residuals,
                points: &self.points,
            },
        )
    }
}
