//! Wand calibration, full mode (exteriors, interiors and radial distortion with the stick
//! constraints), 6 PRIMAS cameras × 3,000, 10,000 and 50,000 frames of a 3-marker 0.5 m wand, σ = 0.1 px:
//! total time from the automatic start and the engine's iterations. The same problem
//! against scipy and Ceres is `benchmarks/wand_vs_scipy_ceres.py`.
//!
//! Run: `cargo bench -p primas-tests --bench wand_calibration` (`-- 40x30000`: the studio's
//! 40 cameras (2048 × 1088 on a 4 m ring) × 30,000 frames instead, timed once; any
//! `CAMERASxFRAMES`; `--solvers`: each configuration with every linear solver, which must
//! reach the same minimum).

use std::time::Instant;

use primas_calib::lsq::{LinearSolver, SolveOptions};
use primas_calib::wand::{StickObservation, WandOptions, calibrate_wand};
use primas_sim::{ObserveSettings, Rig, RingLayout, Sensor, Volume};

fn main() {
    let wand = [0.0, 0.2, 0.5];
    // `CAMERASxFRAMES` arguments replace the default configurations (cargo passes `--bench` too).
    let chosen: Vec<(usize, usize)> = std::env::args()
        .skip(1)
        .filter_map(|a| {
            let (c, f) = a.split_once('x')?;
            Some((c.parse().ok()?, f.parse().ok()?))
        })
        .collect();
    let configurations = if chosen.is_empty() { vec![(6, 3000), (6, 10_000), (6, 50_000)] } else { chosen };
    let solvers = std::env::args().any(|a| a == "--solvers");
    for (cameras, frames) in configurations {
        // The PRIMAS rig in a 3 m volume; more cameras: a studio's (2048 × 1088, 4 m).
        let (volume, sensor) = if cameras <= 8 {
            (Volume::cube_on_floor(3.0), Sensor::primas(70.0))
        } else {
            (Volume::cube_on_floor(4.0), Sensor::modern(60.0))
        };
        let rig = Rig::around(cameras, sensor, &volume, RingLayout::default(), 1);
        let scene = primas_sim::wand_scene(&wand, &volume, frames, rig.rate_hz, 1);
        let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 1);
        let observations: Vec<StickObservation> = obs
            .iter()
            .enumerate()
            .flat_map(|(frame, f)| {
                f.iter().enumerate().flat_map(move |(camera, cam)| {
                    cam.iter().map(move |o| StickObservation { frame, camera, marker: o.marker, pixel: o.pixel })
                })
            })
            .collect();
        // Start from interiors 1 % off with no distortion, as a rough plate calibration would.
        let start: Vec<_> = rig
            .cameras
            .iter()
            .map(|c| {
                let mut c = c.clone();
                c.interior.fx *= 1.01;
                c.interior.fy *= 1.01;
                c.interior.distortion = primas_calib::Distortion::default();
                c
            })
            .collect();
        let options = WandOptions {
            refine_interior: true,
            solve: SolveOptions { loss: primas_calib::lsq::Loss::Squared, ..SolveOptions::default() },
            ..WandOptions::default()
        };
        if solvers {
            // Every linear solver from the same start: the same minimum (the QR solvers hold
            // every residual block; faer's sparse QR is quadratic in the recordings).
            let mut costs = Vec::new();
            for solver in [LinearSolver::Schur, LinearSolver::BlockQr, LinearSolver::SparseQr] {
                let options =
                    WandOptions { solve: SolveOptions { linear_solver: solver, ..options.solve }, ..options.clone() };
                let t = Instant::now();
                let r = calibrate_wand(&start, &observations, &wand, &options).unwrap();
                println!(
                    "{cameras} cameras x {frames} frames, {solver:?}: {:.3} s, final cost {:.9} px^2, {} of {} frames solved first",
                    t.elapsed().as_secs_f64(),
                    r.report.final_cost,
                    r.frames_solved,
                    r.frames_used
                );
                costs.push(r.report.final_cost);
            }
            let spread = costs.iter().fold(0.0f64, |m, c| m.max((c / costs[0] - 1.0).abs()));
            println!("  largest relative difference of the final costs: {spread:.2e}");
            assert!(spread < 1e-9, "the linear solvers reach different minima: {costs:?}");
            continue;
        }
        // Best of five of each (this machine is a shared VM: single runs vary by ±20 %); once
        // for more than a million observations or a studio's rig.
        let runs = if observations.len() > 1_000_000 || cameras > 6 { 1 } else { 5 };
        // The start is not timed alone: a run without iterations leaves the start unsolved,
        // which the retry logic takes for a bad start and tries every other (6 cameras:
        // 7.3 s against 1.6 s for the whole calibration; 24: 278 s against 46 s).
        let mut best = f64::INFINITY;
        let mut result = None;
        for _ in 0..runs {
            let t = Instant::now();
            let r = calibrate_wand(&start, &observations, &wand, &options).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
            result = Some(r);
        }
        let r = result.unwrap();
        // Against the truth (the reference camera is held at its true exterior, the scale is
        // the wand's): each camera's centre and attitude error.
        let mut centre_mm: Vec<f64> = rig
            .cameras
            .iter()
            .zip(&r.cameras)
            .map(|(t, c)| 1000.0 * (t.exterior.centre() - c.exterior.centre()).norm())
            .collect();
        let attitude_mdeg = rig
            .cameras
            .iter()
            .zip(&r.cameras)
            .map(|(t, c)| 1000.0 * t.exterior.rotation.angle_to(&c.exterior.rotation).to_degrees())
            .fold(0.0, f64::max);
        centre_mm.sort_by(f64::total_cmp);
        let iterations = r.report.iterations.len();
        let (mean, std) = r.wand_length.unwrap();
        println!(
            "{cameras} cameras x {frames} frames ({} observations), full mode: {:.3} s total, {iterations} iterations, {} of {} \
             frames solved; final cost {:.3} px^2, rms {:.4} px, wand {mean:.5} +- {std:.5} m (score {:.3})",
            observations.len(),
            best,
            r.frames_solved,
            r.frames_used,
            r.report.final_cost,
            r.rms_px[0],
            100.0 * std / mean
        );
        println!(
            "  against the truth: camera centres median {:.3} mm, max {:.3} mm; attitudes max {attitude_mdeg:.2} mdeg",
            centre_mm[centre_mm.len() / 2],
            centre_mm[centre_mm.len() - 1]
        );
    }
}
