//! The synthetic PRIMAS rig: ground truth for every test and benchmark.
//!
//! * [`rig`]: sensors (the PRIMAS 604 × 288 CCD, a modern 2048 × 1088 one) and rigs of cameras
//!   placed around a volume, plus the paper's two-camera wind-turbine set-up.
//! * [`scene`]: known 3D motion — the 48-marker calibration plate in random poses, a wand,
//!   walking people with 30 markers each (and 18 on the hands) and occluding body segments,
//!   the wind turbine.
//! * [`observe`]: exact projections, visibility, Gaussian centroid noise.
//! * [`render`](mod@render): grey-level images of the marker spots, for the firmware path.
//!
//! Everything is seeded: the same arguments give the same result, bit for bit.

#![warn(missing_docs)]

pub mod observe;
pub mod render;
pub mod rig;
pub mod scene;

pub use observe::{Observation, ObserveSettings, observe_scene, visible_image};
pub use render::{Image, RenderSettings, render, render_u8_sparse, scattered_spots};
pub use rig::{Rig, RingLayout, Sensor, Volume};
pub use scene::{
    Plate, PlatePose, Scene, Turbine, TurbineState, Walkers, plate_scene, turbine_scene, walk_scene, walkers_scene,
    wand_scene,
};

#[cfg(test)]
mod tests;
