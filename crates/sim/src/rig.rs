//! Sensors and camera rigs placed around a measurement volume.

use primas_calib::{Camera, Distortion, DistortionModel, Exterior, Interior, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A camera sensor: resolution, lens field of view, frame rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, lines.
    pub height: u32,
    /// Camera constant along x, pixels.
    pub fx: f64,
    /// Camera constant along y, pixels (differs from `fx` for non-square pixels).
    pub fy: f64,
    /// Frame rate, Hz.
    pub rate_hz: f64,
}

impl Sensor {
    /// The PRIMAS CCD: 604 × 288 pixels (non-interlaced), 100 Hz. The 4:3 chip divided into
    /// 604 × 288 pixels makes them 1.573 times taller than wide, so `fy = fx / 1.573`.
    /// `horizontal_fov_deg` is the lens' full horizontal field of view.
    pub fn primas(horizontal_fov_deg: f64) -> Self {
        let fx = 302.0 / (horizontal_fov_deg.to_radians() / 2.0).tan();
        Sensor { width: 604, height: 288, fx, fy: fx / PRIMAS_PIXEL_ASPECT, rate_hz: 100.0 }
    }

    /// A modern 2048 × 1088 machine-vision sensor with square pixels.
    pub fn modern(horizontal_fov_deg: f64) -> Self {
        let fx = 1024.0 / (horizontal_fov_deg.to_radians() / 2.0).tan();
        Sensor { width: 2048, height: 1088, fx, fy: fx, rate_hz: 100.0 }
    }

    /// An ideal interior for this sensor: principal point at the image centre.
    pub fn interior(&self, distortion: Distortion, model: DistortionModel) -> Interior {
        Interior {
            fx: self.fx,
            fy: self.fy,
            cx: (f64::from(self.width) - 1.0) / 2.0,
            cy: (f64::from(self.height) - 1.0) / 2.0,
            skew: 0.0,
            distortion_centre: nalgebra::Vector2::zeros(),
            distortion,
            model,
        }
    }
}

/// Pixel height / pixel width of the PRIMAS CCD: (3/288) / (4/604).
pub const PRIMAS_PIXEL_ASPECT: f64 = (3.0 / 288.0) / (4.0 / 604.0);

/// A box-shaped measurement volume.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Volume {
    /// The volume's centre, world units.
    pub centre: Vec3,
    /// Half the edge lengths along x, y, z.
    pub half_size: Vec3,
}

impl Volume {
    /// A cube of edge `size` with its floor at z = 0 and its centre above the origin.
    pub fn cube_on_floor(size: f64) -> Self {
        Volume { centre: Vec3::new(0.0, 0.0, size / 2.0), half_size: Vec3::repeat(size / 2.0) }
    }

    /// The height of the volume (the paper's reference for 1:3000).
    pub fn height(&self) -> f64 {
        2.0 * self.half_size.z
    }
}

/// A set of synchronised cameras.
#[derive(Clone, Debug, PartialEq)]
pub struct Rig {
    /// The true cameras.
    pub cameras: Vec<Camera>,
    /// Their common frame rate, Hz.
    pub rate_hz: f64,
}

/// How a [`Rig::around`] places its cameras.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RingLayout {
    /// Horizontal distance of the cameras from the volume centre, world units.
    pub radius: f64,
    /// Height of the cameras above the floor (z = 0).
    pub height: f64,
    /// Random jitter of each camera's position (world units) and aim point.
    pub jitter: f64,
    /// Radial distortion `k1` of every lens (each gets ±30 % of it at random); `k2 = −k1/5`.
    pub k1: f64,
}

impl Default for RingLayout {
    fn default() -> Self {
        RingLayout { radius: 4.0, height: 2.5, jitter: 0.1, k1: -0.08 }
    }
}

impl Rig {
    /// `n` cameras evenly on a circle around `volume`, each aimed at a point near its centre.
    /// Seeded: the same arguments give the same rig.
    pub fn around(n: usize, sensor: Sensor, volume: &Volume, layout: RingLayout, seed: u64) -> Self {
        Self::around_rings(n, sensor, volume, &[layout], seed)
    }

    /// `n` cameras evenly spaced in azimuth around `volume`, camera `i` on ring
    /// `i % rings.len()`: with a high and a low ring, as studios hang them, neighbours
    /// alternate between the two. One ring is exactly [`Rig::around`].
    pub fn around_rings(n: usize, sensor: Sensor, volume: &Volume, rings: &[RingLayout], seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5249_4721);
        let rings = if rings.is_empty() { &[RingLayout::default()][..] } else { rings };
        let cameras = (0..n)
            .map(|i| {
                let layout = rings[i % rings.len()];
                let azimuth = std::f64::consts::TAU * (i as f64) / (n as f64) + rng.random_range(-0.1..0.1);
                let mut jitter = || Vec3::from_fn(|_, _| rng.random_range(-1.0..1.0) * layout.jitter);
                let centre = Vec3::new(
                    volume.centre.x + layout.radius * azimuth.cos(),
                    volume.centre.y + layout.radius * azimuth.sin(),
                    layout.height,
                ) + jitter();
                let target = volume.centre + jitter();
                let exterior = Exterior::look_at(centre, target, Vec3::z()).expect("ring cameras are never vertical");
                let k1 = layout.k1 * rng.random_range(0.7..1.3);
                let mut interior = sensor
                    .interior(Distortion { k1, k2: -k1 / 5.0, ..Distortion::default() }, DistortionModel::Radial2);
                interior.cx += rng.random_range(-4.0..4.0);
                interior.cy += rng.random_range(-3.0..3.0);
                Camera::new(format!("cam{i}"), sensor.width, sensor.height, interior, exterior)
            })
            .collect();
        Rig { cameras, rate_hz: sensor.rate_hz }
    }

    /// The paper's wind-turbine set-up (its figure 1): two PRIMAS cameras 20 m in front of the
    /// rotor, 13 m apart, 1.5 m above the ground, both aimed at the hub 15 m up.
    /// The tower stands at the origin, the rotor faces −x (towards the cameras).
    pub fn turbine() -> Self {
        let sensor = Sensor::primas(44.0);
        let hub = Vec3::new(-TURBINE_OVERHANG_M, 0.0, TURBINE_HUB_HEIGHT_M);
        let cameras = [-6.5, 6.5]
            .iter()
            .enumerate()
            .map(|(i, &y)| {
                let centre = Vec3::new(-TURBINE_OVERHANG_M - 20.0, y, 1.5);
                let exterior = Exterior::look_at(centre, hub, Vec3::z()).expect("not vertical");
                let interior = sensor
                    .interior(Distortion { k1: -0.05, k2: 0.01, ..Distortion::default() }, DistortionModel::Radial2);
                Camera::new(format!("cam{i}"), sensor.width, sensor.height, interior, exterior)
            })
            .collect();
        Rig { cameras, rate_hz: sensor.rate_hz }
    }
}

/// Height of the turbine's rotor axis above the ground, metres (the paper: 15 m).
pub const TURBINE_HUB_HEIGHT_M: f64 = 15.0;
/// Horizontal distance from the tower axis to the rotor plane, metres.
pub const TURBINE_OVERHANG_M: f64 = 1.5;
