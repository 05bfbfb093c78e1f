//! Plate calibration, 6 PRIMAS cameras × 50 poses × 48 markers, σ = 0.1 px: total time from
//! the automatic start and time per engine iteration (linearisation + Schur step + cost).
//!
//! Run: `cargo bench -p primas-tests --bench plate_calibration`

use std::time::Instant;

use primas_calib::lsq::{LinearSolver, SolveOptions};
use primas_calib::plate::{PlateObservation, PlateOptions, calibrate_plate};
use primas_sim::{ObserveSettings, Plate, Rig, RingLayout, Sensor, Volume};

fn main() {
    for (cams, poses) in [(1usize, 20usize), (6, 12), (6, 50), (12, 100)] {
        let volume = Volume::cube_on_floor(3.0);
        let rig = Rig::around(
            cams.max(2),
            Sensor::primas(60.0),
            &volume,
            RingLayout { radius: 2.5, ..RingLayout::default() },
            1,
        );
        let rig = Rig { cameras: rig.cameras[..cams].to_vec(), rate_hz: rig.rate_hz };
        let plate = Plate { spacing: 0.08, marker_radius: 0.01, ..Plate::default() };
        let (scene, _) = primas_sim::plate_scene(&plate, &rig, &volume, poses, 1);
        let obs = primas_sim::observe_scene(&rig, &scene, &ObserveSettings::default(), 1);
        let observations: Vec<PlateObservation> = obs
            .iter()
            .enumerate()
            .flat_map(|(p, f)| {
                f.iter().enumerate().flat_map(move |(c, cam)| {
                    cam.iter().map(move |o| PlateObservation { camera: c, pose: p, marker: o.marker, pixel: o.pixel })
                })
            })
            .collect();
        let sizes = vec![(604, 288); cams];
        for solver in [LinearSolver::Schur, LinearSolver::BlockQr, LinearSolver::SparseQr] {
            if solver == LinearSolver::SparseQr && poses > 50 {
                continue; // faer's numeric phase is quadratic in the recordings: minutes here
            }
            let options = PlateOptions {
                solve: SolveOptions { linear_solver: solver, ..SolveOptions::default() },
                ..PlateOptions::default()
            };
            let mut best = f64::INFINITY;
            let mut result = None;
            for _ in 0..3 {
                let t = Instant::now();
                let r = calibrate_plate(&plate.points(), &observations, &sizes, &options).unwrap();
                best = best.min(t.elapsed().as_secs_f64());
                result = Some(r);
            }
            let r = result.unwrap();
            let iterations = r.report.iterations.len();
            let start_only = PlateOptions { solve: SolveOptions { max_iterations: 0, ..options.solve }, ..options };
            let t = Instant::now();
            let _ = calibrate_plate(&plate.points(), &observations, &sizes, &start_only);
            let start = t.elapsed().as_secs_f64();
            if solver == LinearSolver::Schur {
                println!("   (linear start and covariance alone: {:.2} ms)", start * 1e3);
            }
            println!(
                "{cams:>2} cameras x {poses:>3} poses, {solver:?}: {:>6} observations, {:>3} iterations, total {:>8.2} ms, {:>6.3} ms per iteration (start included), RMS {:.4} px",
                observations.len(),
                iterations,
                best * 1e3,
                best * 1e3 / iterations as f64,
                r.rms_px.iter().sum::<f64>() / cams as f64
            );
        }
    }
}
