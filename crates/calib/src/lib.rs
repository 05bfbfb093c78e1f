//! Camera model, camera files and calibration for PRIMAS.
//!
//! [`camera`] holds the one camera model of the project (paper eq. 2 and 3 with lens
//! distortion), with analytic Jacobians, undistortion and the exact mappings to OpenCV's and
//! the paper's parameters. [`file`](mod@file) reads and writes the versioned JSON camera file,
//! [`formats`] other tools' camera files (OpenCV, anipose, Qualisys, OpenPTV).
//! [`lsq`] is the least-squares engine (paper eq. 4–5); [`plate`] (SMAC) and [`wand`] (stick,
//! eq. 8, and single marker) are the calibrations built on it, [`geometry`] their linear starts.
#![warn(missing_docs)]

pub mod camera;
pub mod file;
pub mod formats;
pub mod geometry;
pub mod lsq;
pub mod plate;
pub mod refraction;
pub mod wand;

pub use camera::{
    Camera, Distortion, DistortionModel, Exterior, Interior, PaperCamera, Projection, UndistortError, Vec3,
};
pub use file::{CameraFileError, load_cameras, save_cameras};
pub use refraction::Window;

#[cfg(test)]
mod tests;
