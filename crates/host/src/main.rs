//! `primas`: the command-line program over the primas crates.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use primas_sim::{ObserveSettings, Plate, Rig, RingLayout, Sensor, Turbine, Volume};

#[derive(Parser)]
#[command(name = "primas", version, about = "PRIMAS optical 3D motion measurement")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the built-in simulated rig end to end and print what it measured.
    ///
    /// Example: `primas demo --out primas-demo`
    Demo {
        /// Folder for every output (camera files, …); created if absent.
        #[arg(long, default_value = "primas-demo")]
        out: PathBuf,
        /// Seed of the simulation (same seed, same result).
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Demo { out, seed } => demo(&out, seed),
    }
}

/// One line of the demo's visibility table.
fn visibility_line(name: &str, rig: &Rig, scene: &primas_sim::Scene, seed: u64) -> String {
    let obs = primas_sim::observe_scene(rig, scene, &ObserveSettings::default(), seed);
    let markers = scene.marker_count();
    let (mut seen2, mut centres) = (0usize, 0usize);
    for frame in &obs {
        centres += frame.iter().map(Vec::len).sum::<usize>();
        for m in 0..markers {
            seen2 += usize::from(frame.iter().filter(|c| c.iter().any(|o| o.marker == m)).count() >= 2);
        }
    }
    let slots = (obs.len() * markers).max(1);
    format!(
        "  {name:<8} {:>2} cameras {:>6} frames {:>3} markers  {:>8} centres  seen by >= 2 cameras: {:5.1} %",
        rig.cameras.len(),
        obs.len(),
        markers,
        centres,
        100.0 * seen2 as f64 / slots as f64
    )
}

fn demo(out: &std::path::Path, seed: u64) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating output folder {}", out.display()))?;
    let volume = Volume::cube_on_floor(3.0);
    let rig = Rig::around(6, Sensor::primas(60.0), &volume, RingLayout::default(), seed);
    let turbine_rig = Rig::turbine();
    let cameras_path = out.join("true-cameras.json");
    primas_calib::save_cameras(&cameras_path, &rig.cameras)?;
    primas_calib::save_cameras(&out.join("true-turbine-cameras.json"), &turbine_rig.cameras)?;

    println!("primas demo: the simulated rig (seed {seed})");
    let (plate, _) = primas_sim::plate_scene(&Plate::default(), &rig, &volume, 12, seed);
    let wand = primas_sim::wand_scene(&[0.0, 0.2, 0.5], &volume, 3000, rig.rate_hz, seed);
    let walk = primas_sim::walk_scene(&volume, 1.0, 1000, rig.rate_hz, seed);
    let (turbine, _) = primas_sim::turbine_scene(&Turbine::default(), 1000, turbine_rig.rate_hz);
    for (name, r, scene) in
        [("plate", &rig, &plate), ("wand", &rig, &wand), ("walk", &rig, &walk), ("turbine", &turbine_rig, &turbine)]
    {
        println!("{}", visibility_line(name, r, scene, seed));
    }
    println!("wrote {} and true-turbine-cameras.json", cameras_path.display());

    // Firmware: the box's own code on a rendered PRIMAS frame.
    let spots = primas_sim::scattered_spots(604, 288, 30, 1.5..6.0, primas_sim::rig::PRIMAS_PIXEL_ASPECT, seed);
    let frame = primas_sim::render(604, 288, &spots, &primas_sim::RenderSettings::default(), seed).to_u8();
    let mut pipeline = primas_firmware_core::CameraPipeline::<128, 64, 64>::new(
        0,
        primas_firmware_core::Config::new(604, 288, 60),
        primas_firmware_core::CentreMethod::Grey,
    );
    let mut packet = [0u8; 1024];
    let bytes =
        pipeline.process_u8(&frame, 0, &mut packet).map_err(|e| anyhow::anyhow!("encoding the frame: {e:?}"))?;
    let mut err2 = 0.0;
    for s in &spots {
        let q = |v: u32| f64::from(v) / 65536.0;
        let d = pipeline
            .markers()
            .iter()
            .map(|m| nalgebra::Vector2::new(q(m.grey_x_q16), q(m.grey_y_q16)) - s.true_pixel)
            .min_by(|a, b| a.norm().total_cmp(&b.norm()))
            .unwrap_or_else(|| nalgebra::Vector2::new(f64::NAN, f64::NAN));
        err2 += d.norm_squared() / 2.0;
    }
    println!(
        "firmware: {} of 30 markers in a 604x288 frame, grey-weighted centres {:.4} px RMS per axis, {bytes}-byte wire packet",
        pipeline.markers().len(),
        (err2 / spots.len() as f64).sqrt()
    );

    // Plate calibration from the automatic start, then reconstruction with those cameras.
    let plate_def = Plate { spacing: 0.08, marker_radius: 0.01, ..Plate::default() };
    let close =
        Rig::around(6, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, seed);
    let (plate_scene, _) = primas_sim::plate_scene(&plate_def, &close, &volume, 12, seed);
    let obs = primas_sim::observe_scene(&close, &plate_scene, &ObserveSettings::default(), seed);
    let observations: Vec<primas_calib::plate::PlateObservation> = obs
        .iter()
        .enumerate()
        .flat_map(|(p, f)| {
            f.iter().enumerate().flat_map(move |(c, cam)| {
                cam.iter().map(move |o| primas_calib::plate::PlateObservation {
                    camera: c,
                    pose: p,
                    marker: o.marker,
                    pixel: o.pixel,
                })
            })
        })
        .collect();
    let calibration = primas_calib::plate::calibrate_plate(
        &plate_def.points(),
        &observations,
        &vec![(604, 288); close.cameras.len()],
        &primas_calib::plate::PlateOptions::default(),
    )?;
    println!(
        "plate calibration: 6 cameras x 12 poses, {} iterations, RMS per camera {:.3?} px (injected noise 0.1 px per axis)",
        calibration.report.iterations.len(),
        calibration.rms_px
    );
    // The calibrated world frame is the plate's first pose: express the walk in it.
    let pose0 = primas_sim::plate_scene(&plate_def, &close, &volume, 1, seed).1[0];
    let to_plate = |x: &primas_calib::Vec3| pose0.rotation.inverse() * (x - pose0.translation);
    let calibrated_path = out.join("calibrated-cameras.json");
    primas_calib::save_cameras(&calibrated_path, &calibration.cameras)?;
    // Wand calibration (paper eq. 8), started from the plate's interiors, camera 0 (plate
    // frame) the reference, the other exteriors from the automatic start.
    let wand_positions = [0.0, 0.2, 0.5];
    let wand_scene = primas_sim::wand_scene(&wand_positions, &volume, 3000, close.rate_hz, seed);
    let wand_obs: Vec<primas_calib::wand::StickObservation> =
        primas_sim::observe_scene(&close, &wand_scene, &ObserveSettings::default(), seed)
            .iter()
            .enumerate()
            .flat_map(|(frame, f)| {
                f.iter().enumerate().flat_map(move |(camera, cam)| {
                    cam.iter().map(move |o| primas_calib::wand::StickObservation {
                        frame,
                        camera,
                        marker: o.marker,
                        pixel: o.pixel,
                    })
                })
            })
            .collect();
    let t = std::time::Instant::now();
    let wand = primas_calib::wand::calibrate_wand(
        &calibration.cameras,
        &wand_obs,
        &wand_positions,
        // Full mode: the wand fills the volume better than the plate poses, so it refines
        // the plate's interiors too.
        &primas_calib::wand::WandOptions { refine_interior: true, ..Default::default() },
    )?;
    let (mean, std) = wand.wand_length.unwrap_or((f64::NAN, f64::NAN));
    println!(
        "wand calibration (full mode): 3-marker 0.5 m wand, {} frames used ({} dropped), {} iterations in {:.0} ms, RMS {:.3?} px, \
         wand {:.2} +- {:.2} mm (wand score {:.3}; Argus/easyWand call <= 1 good)",
        wand.frames_used,
        wand.frames_dropped,
        wand.report.iterations.len(),
        t.elapsed().as_secs_f64() * 1e3,
        wand.rms_px,
        mean * 1e3,
        std * 1e3,
        100.0 * std / mean
    );
    // Full mode moves the reference camera's interior, and with it the frame a little: set
    // the world frame from a static L-frame (4 markers, 60 × 40 cm) on the floor, recorded for
    // 100 frames (its centres averaged) and triangulated with the wand cameras.
    let l_frame = [[0.0, 0.0], [0.6, 0.0], [0.0, 0.4], [0.3, 0.0]].map(|[x, y]| primas_calib::Vec3::new(x, y, 0.0));
    let mut rng_state = seed;
    let mut noise = || {
        rng_state = rng_state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        // Uniform with σ = 0.1 px / √100.
        ((rng_state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.01 * 12f64.sqrt()
    };
    let mut measured = Vec::new();
    for x in &l_frame {
        let pixels: Vec<(usize, nalgebra::Vector2<f64>)> = close
            .cameras
            .iter()
            .enumerate()
            .filter_map(|(c, cam)| cam.project(x).map(|p| (c, p + nalgebra::Vector2::new(noise(), noise()))))
            .collect();
        measured.push(
            primas_calib::geometry::triangulate_pixels(&wand.cameras, &pixels)
                .ok_or_else(|| anyhow::anyhow!("the L-frame could not be triangulated"))?,
        );
    }
    let design: Vec<primas_calib::Vec3> = l_frame.iter().map(to_plate).collect();
    let (wand_cameras, frame_rms) = primas_calib::geometry::align_to_world(&wand.cameras, &measured, &design)
        .ok_or_else(|| anyhow::anyhow!("the L-frame does not fix a world frame"))?;
    println!("world frame from a 4-marker L-frame: fit RMS {:.3} mm", frame_rms * 1e3);
    let wand_path = out.join("wand-cameras.json");
    primas_calib::save_cameras(&wand_path, &wand_cameras)?;
    let walk = primas_sim::walk_scene(&volume, 1.0, 2000, close.rate_hz, seed);
    let walk_obs = primas_sim::observe_scene(&close, &walk, &ObserveSettings::default(), seed);
    let centres: Vec<Vec<Vec<nalgebra::Vector2<f64>>>> =
        walk_obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
    let options = primas_recon::TrackerOptions {
        correspond: primas_recon::CorrespondOptions::for_noise(0.1),
        ..primas_recon::TrackerOptions::default()
    };
    // The same walk reconstructed with the true cameras (world frame) and with the plate
    // calibration (the plate's frame): what the calibration costs.
    let true_cameras = close.cameras.clone();
    for (label, cameras, in_frame) in [
        ("true cameras", &true_cameras, false),
        ("plate-calibrated cameras", &calibration.cameras, true),
        ("wand-calibrated cameras", &wand_cameras, true),
    ] {
        let t = std::time::Instant::now();
        let rec = primas_recon::reconstruct(cameras, &centres, options);
        let elapsed = t.elapsed().as_secs_f64();
        let (mut sum2, mut n, mut visible) = (0.0, 0usize, 0usize);
        for (f, report) in rec.reports.iter().enumerate() {
            let truth: Vec<primas_calib::Vec3> =
                walk.frames[f].markers.iter().flatten().map(|x| if in_frame { to_plate(x) } else { *x }).collect();
            visible += (0..walk.marker_count())
                .filter(|&m| walk_obs[f].iter().filter(|cam| cam.iter().any(|o| o.marker == m)).count() >= 2)
                .count();
            for p in &report.points {
                let d = truth.iter().map(|x| (p.point.triangulated.position - x).norm()).fold(f64::INFINITY, f64::min);
                if d < 0.01 {
                    sum2 += d * d;
                    n += 1;
                }
            }
        }
        let rms = (sum2 / n.max(1) as f64 / 3.0).sqrt();
        println!(
            "walk, 30 markers, 2000 frames, {label}: {:.2} % of visible markers within 10 mm, {:.3} mm RMS per coordinate = 1:{:.0} of the 3 m volume height, {:.0} frames/s",
            100.0 * n as f64 / visible.max(1) as f64,
            rms * 1e3,
            volume.height() / rms,
            rec.reports.len() as f64 / elapsed
        );
    }
    println!("wrote {} and {}", calibrated_path.display(), wand_path.display());
    println!("(recording over the serial link and the live server follow as their issues land)");
    Ok(())
}
