//! What the cameras see: exact projections, visibility, and Gaussian centroid noise.

use nalgebra::Vector2;
use primas_calib::{Camera, Vec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::rig::Rig;
use crate::scene::{Frame, Scene};

/// One marker image in one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Index of the marker in the scene (ground truth; the firmware does not send it).
    pub marker: usize,
    /// The centre as measured: the exact projection plus noise.
    pub pixel: Vector2<f64>,
    /// The exact projection of the marker centre.
    pub true_pixel: Vector2<f64>,
    /// Semi-axes of the marker image along x and y, pixels.
    pub radius_px: Vector2<f64>,
}

/// Settings of [`observe_scene`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserveSettings {
    /// Standard deviation of the centroid noise per axis, pixels.
    pub noise_px: f64,
    /// Flat markers are seen only when the angle between their normal and the viewing ray is
    /// below this, degrees.
    pub max_view_angle_deg: f64,
}

impl Default for ObserveSettings {
    fn default() -> Self {
        ObserveSettings { noise_px: 0.1, max_view_angle_deg: 75.0 }
    }
}

/// The exact image of marker `m` of `frame` in `camera`, or `None` where the camera cannot see
/// it: behind the camera, beyond `reach` (the camera's [`Distortion::reach`], where its lens
/// model folds a point far off the axis back into the image), not wholly inside the image,
/// hidden by an occluder, or a flat marker seen from behind or too obliquely.
///
/// [`Distortion::reach`]: primas_calib::Distortion::reach
pub fn visible_image(
    camera: &Camera,
    reach: f64,
    frame: &Frame,
    m: usize,
    radius: f64,
    max_view_angle_deg: f64,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let x = frame.markers.get(m).copied().flatten()?;
    let centre = camera.exterior.centre();
    let depth = camera.exterior.to_camera(&x).z;
    if depth <= radius {
        return None;
    }
    let pixel = camera.project_within(&x, reach)?;
    let r = Vector2::new(camera.interior.fx * radius / depth, camera.interior.fy * radius / depth);
    let inside = pixel.x - r.x >= -0.5
        && pixel.y - r.y >= -0.5
        && pixel.x + r.x < f64::from(camera.width) - 0.5
        && pixel.y + r.y < f64::from(camera.height) - 0.5;
    if !inside {
        return None;
    }
    if let Some(Some(normal)) = frame.normals.get(m) {
        let to_cam: Vec3 = (centre - x).normalize();
        if normal.dot(&to_cam) < max_view_angle_deg.to_radians().cos() {
            return None;
        }
    }
    // Stop the ray one marker radius short of the marker so its own body does not count.
    let dir = x - centre;
    let end = x - dir.normalize() * radius;
    if frame.occluders.iter().any(|c| c.blocks(&centre, &end)) {
        return None;
    }
    Some((pixel, r))
}

/// Observations of every frame of `scene` by every camera of `rig`: `[frame][camera]`, each
/// a list in marker order. Seeded: the same arguments give the same noise.
pub fn observe_scene(rig: &Rig, scene: &Scene, settings: &ObserveSettings, seed: u64) -> Vec<Vec<Vec<Observation>>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4f42_5345);
    let reaches: Vec<f64> = rig.cameras.iter().map(|c| c.interior.distortion.reach()).collect();
    scene
        .frames
        .iter()
        .map(|frame| {
            rig.cameras
                .iter()
                .zip(&reaches)
                .map(|(cam, &reach)| {
                    (0..scene.marker_count())
                        .filter_map(|m| {
                            let (true_pixel, radius_px) = visible_image(
                                cam,
                                reach,
                                frame,
                                m,
                                scene.marker_radius[m],
                                settings.max_view_angle_deg,
                            )?;
                            let nx: f64 = StandardNormal.sample(&mut rng);
                            let ny: f64 = StandardNormal.sample(&mut rng);
                            let pixel = true_pixel + Vector2::new(nx, ny) * settings.noise_px;
                            Some(Observation { marker: m, pixel, true_pixel, radius_px })
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}
