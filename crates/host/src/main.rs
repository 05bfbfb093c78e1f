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
    println!("(calibration, reconstruction and recording follow as their issues land)");
    Ok(())
}
