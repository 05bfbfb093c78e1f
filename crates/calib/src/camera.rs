//! The camera model: the paper's eq. 2 and 3 with lens distortion, in one place.
//!
//! # Conventions (written down once, used everywhere)
//!
//! * **World → camera** (paper eq. 2): `X_cam = R·X + t`, the OpenCV convention. The camera
//!   looks along its +Z axis, +X is to the right in the image and +Y is down. `R` is stored
//!   as a rotation matrix and exchanged as a rotation vector (`rvec`, Rodrigues, radians);
//!   the projection centre is `Xcr = −Rᵀ·t`.
//! * **Pixels** (paper eq. 3): `x = cx + fx·x″ + s·y″`, `y = cy + fy·y″` where `(x″, y″)` are
//!   the distorted normalised coordinates of `(x′, y′) = (X_cam/Z_cam, Y_cam/Z_cam)` and `s`
//!   the skew, OpenCV's `K[0][1]` (zero for nearly every camera; a DLT, OpenPTV's shear or
//!   MATLAB's calibration can give one, and calibration holds it where it is). The centre
//!   of the pixel in row `r`, column `c` is at `(x, y) = (c, r)` (OpenCV's convention).
//!   `fx ≠ fy` is normal: PRIMAS pixels are not square.
//! * **Distortion** (the paper's `Δx, Δy`): Brown–Conrady as in OpenCV,
//!   `x″ = x′·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x′y′ + p2 (r² + 2x′²)`,
//!   `y″ = y′·(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y′²) + 2 p2 x′y′`, `r² = x′² + y′²`;
//!   OpenCV's rational model ([`DistortionModel::Rational`]) divides the radial factor by
//!   `1 + k4 r² + k5 r⁴ + k6 r⁶`; its fisheye model ([`DistortionModel::Fisheye`]) maps the
//!   angle from the axis `θ = atan r` to `θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸)` and
//!   `(x″, y″) = (θ_d / r)·(x′, y′)`.
//!   The paper's default model is [`DistortionModel::Radial2`]: only `k1, k2`, the rest zero.
//!   It is centred on the principal point unless the camera says otherwise
//!   ([`Interior::distortion_centre`] `c`: `x″ = c + D(x′ − c)`; OpenPTV distorts about the
//!   sensor's centre).
//! * **The paper's own parameters** ([`PaperCamera`]): its camera frame is the
//!   photogrammetric one, looking along −Z with +Y up, i.e. our camera frame turned 180°
//!   about X: `Xc_paper = diag(1, −1, −1)·X_cam`. Then `M = Rᵀ·diag(1, −1, −1)`,
//!   `Xcr = −Rᵀ t`, `x0 = cx`, `y0 = cy`, the paper's `cx = fx` and, because its image
//!   y axis points up while our pixel rows go down, the paper's `cy = −fy`.
//! * **Local updates** for solvers: the exterior parameter vector is `(δω, δt)` with
//!   `R ← Exp(δω)·R`, `t ← Exp(δω)·t + δt` ([`Exterior::perturbed`]: a turn about the
//!   projection centre); no singularities.
//!   The interior parameter vector is `[fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]`.

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Rotation3, SMatrix, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::refraction::Window;

/// A 3-vector in world or camera coordinates.
pub type Vec3 = Vector3<f64>;
/// A 3×3 matrix.
pub type Mat3 = Matrix3<f64>;
/// Jacobian of a pixel with respect to the 6 exterior parameters `(δω, δt)`.
pub type ExteriorJacobian = SMatrix<f64, 2, 6>;
/// Jacobian of a pixel with respect to the 12 interior parameters
/// `[fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]`.
pub type InteriorJacobian = SMatrix<f64, 2, INTERIOR_LEN>;

/// Number of interior parameters in [`Interior::to_vector`].
pub const INTERIOR_LEN: usize = 12;
/// Names of the interior parameters, in vector order.
pub const INTERIOR_NAMES: [&str; INTERIOR_LEN] =
    ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"];
/// Names of the exterior parameters of the local chart, in vector order.
pub const EXTERIOR_NAMES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// Which distortion coefficients a camera uses (and a calibration estimates).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DistortionModel {
    /// The paper's model: two radial coefficients `k1, k2`.
    #[default]
    Radial2,
    /// OpenCV's five coefficients `k1, k2, p1, p2, k3`.
    BrownConrady,
    /// OpenCV's rational model (`CALIB_RATIONAL_MODEL`): the five and a radial denominator
    /// `k4, k5, k6`, for wide-angle lenses (GoPro's wide modes).
    Rational,
    /// OpenCV's fisheye model (`cv2.fisheye`, Kannala–Brandt; anipose's `fisheye = true`):
    /// `k1, k2, k3, k4` of the angle from the axis.
    Fisheye,
}

impl DistortionModel {
    /// Indices (into the interior vector) of the distortion coefficients this model uses.
    pub fn coefficient_indices(self) -> &'static [usize] {
        match self {
            DistortionModel::Radial2 => &[4, 5],
            DistortionModel::BrownConrady => &[4, 5, 6, 7, 8],
            DistortionModel::Rational => &[4, 5, 6, 7, 8, 9, 10, 11],
            DistortionModel::Fisheye => &[4, 5, 8, 9],
        }
    }
}

/// Lens distortion coefficients in OpenCV's order and meaning.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Distortion {
    /// Radial, r².
    pub k1: f64,
    /// Radial, r⁴.
    pub k2: f64,
    /// Tangential (decentring), first.
    pub p1: f64,
    /// Tangential (decentring), second.
    pub p2: f64,
    /// Radial, r⁶.
    pub k3: f64,
    /// Radial denominator, r² (the rational model).
    pub k4: f64,
    /// Radial denominator, r⁴.
    pub k5: f64,
    /// Radial denominator, r⁶.
    pub k6: f64,
    /// OpenCV's fisheye model instead: `k1, k2, k3, k4` are the θ³, θ⁵, θ⁷, θ⁹ terms (the
    /// rest zero), and even with them all zero the projection is equidistant, not a pinhole.
    pub fisheye: bool,
}

impl Distortion {
    /// OpenCV's `dist` vector: `[k1, k2, p1, p2, k3]`, and `k4, k5, k6` after them when the
    /// rational terms are not all zero; for the fisheye model `cv2.fisheye`'s `[k1, k2, k3, k4]`.
    pub fn to_opencv(&self) -> Vec<f64> {
        if self.fisheye {
            return vec![self.k1, self.k2, self.k3, self.k4];
        }
        let mut d = vec![self.k1, self.k2, self.p1, self.p2, self.k3];
        if self.is_rational() {
            d.extend([self.k4, self.k5, self.k6]);
        }
        d
    }

    /// From OpenCV's `[k1, k2, p1, p2, k3, k4, k5, k6]` or a prefix of it (the rest zero);
    /// values beyond the eighth are not read (the caller checks they are zero).
    pub fn from_opencv(d: &[f64]) -> Self {
        let at = |i: usize| d.get(i).copied().unwrap_or(0.0);
        Distortion {
            k1: at(0),
            k2: at(1),
            p1: at(2),
            p2: at(3),
            k3: at(4),
            k4: at(5),
            k5: at(6),
            k6: at(7),
            fisheye: false,
        }
    }

    /// OpenCV's fisheye model from `cv2.fisheye`'s `[k1, k2, k3, k4]` or a prefix of it.
    pub fn fisheye(d: &[f64]) -> Self {
        let at = |i: usize| d.get(i).copied().unwrap_or(0.0);
        Distortion { k1: at(0), k2: at(1), k3: at(2), k4: at(3), fisheye: true, ..Distortion::default() }
    }

    /// True when the lens maps every point to itself: a pinhole (every Brown–Conrady and
    /// rational coefficient zero; the fisheye model's zero is the equidistant projection).
    pub fn is_none(&self) -> bool {
        *self == Distortion::default()
    }

    /// The normalised radius (about the distortion centre) out to which the lens's radial map
    /// grows. Beyond it the model folds back and images points far off the axis inside the
    /// image: a barrel lens's `k1 < 0` folds at `r = 1/√(−3 k1)` (the sim's ring lens, −0.08,
    /// at 64°), and a fitted polynomial often folds just outside the image it was fitted on.
    /// A point beyond the reach is not one the lens sees ([`Camera::project_within`]).
    /// Infinite where the map grows out to 89.9° off the axis; the tangential terms are left
    /// out. Found on a grid of 2 % steps in the radius, then bisected.
    pub fn reach(&self) -> f64 {
        /// tan 89.94°.
        const LIMIT: f64 = 1000.0;
        if self.is_none() {
            return f64::INFINITY;
        }
        // dρ/dr of the radial map ρ(r) = r·g(r²) (the fisheye's dθ_d/dθ, of the same sign).
        let slope = |r: f64| -> f64 {
            if self.fisheye {
                let Distortion { k1, k2, k3, k4, .. } = *self;
                let t2 = r.atan().powi(2);
                return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
            }
            let r2 = r * r;
            let (g, dg, denominator) = self.radial(r2);
            // The rational model's denominator through zero is a fold too.
            if denominator > 0.0 { g + 2.0 * r2 * dg } else { -1.0 }
        };
        let (mut grown, mut r) = (0.0, 1e-3);
        while r <= LIMIT {
            // A fold, or no value (NaN): the map stops growing here.
            if slope(r).partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                let (mut a, mut b) = (grown, r);
                for _ in 0..60 {
                    let m = 0.5 * (a + b);
                    if slope(m) > 0.0 {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                return a;
            }
            grown = r;
            r *= 1.02;
        }
        f64::INFINITY
    }

    /// True when only `k1, k2` are non-zero (representable by the paper's model).
    pub fn is_radial2(&self) -> bool {
        self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0 && !self.is_rational() && !self.fisheye
    }

    /// True when a rational term `k4, k5, k6` is not zero (not the fisheye model's `k4`).
    pub fn is_rational(&self) -> bool {
        !self.fisheye && (self.k4 != 0.0 || self.k5 != 0.0 || self.k6 != 0.0)
    }

    /// The smallest model that holds these coefficients.
    pub fn smallest_model(&self) -> DistortionModel {
        if self.fisheye {
            DistortionModel::Fisheye
        } else if self.is_radial2() {
            DistortionModel::Radial2
        } else if self.is_rational() {
            DistortionModel::Rational
        } else {
            DistortionModel::BrownConrady
        }
    }

    /// The radial factor `(1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)`, its
    /// derivative by `r²`, and the denominator (1 without the rational terms: then computed
    /// as the polynomial alone, bit for bit what it was before the rational model).
    fn radial(&self, r2: f64) -> (f64, f64, f64) {
        let Distortion { k1, k2, k3, k4, k5, k6, .. } = *self;
        let numerator = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let d_numerator = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        if !self.is_rational() {
            return (numerator, d_numerator, 1.0);
        }
        let denominator = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
        let d_denominator = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2);
        let radial = numerator / denominator;
        (radial, (d_numerator - radial * d_denominator) / denominator, denominator)
    }

    /// The fisheye model's `θ_d / r` and `θ^(2i+1) / r` for `k1 … k4` (`∂(θ_d / r)/∂kᵢ`), and
    /// `(d(θ_d / r)/dr) / r`, at `r² = x′² + y′²` (`r > 0`).
    fn fisheye_factors(&self, r2: f64) -> (f64, [f64; 4], f64) {
        let Distortion { k1, k2, k3, k4, .. } = *self;
        let r = r2.sqrt();
        let theta = r.atan();
        let t2 = theta * theta;
        let theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
        let d_theta_d = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
        let scale = theta_d / r;
        let d_scale = (d_theta_d / (1.0 + r2) * r - theta_d) / r2;
        let t3 = theta * t2 / r;
        (scale, [t3, t3 * t2, t3 * t2 * t2, t3 * t2 * t2 * t2], d_scale / r)
    }

    /// Distorts normalised coordinates; returns `(x″, y″)` and `∂(x″, y″)/∂(x′, y′)`.
    pub fn apply(&self, x: f64, y: f64) -> (Vector2<f64>, Matrix2<f64>) {
        if self.fisheye {
            let r2 = x * x + y * y;
            // On the axis θ_d / r → 1 and the map is the identity to first order.
            if r2 < 1e-24 {
                return (Vector2::new(x, y), Matrix2::identity());
            }
            let (s, _, c) = self.fisheye_factors(r2);
            return (Vector2::new(s * x, s * y), Matrix2::new(s + c * x * x, c * x * y, c * x * y, s + c * y * y));
        }
        let Distortion { p1, p2, .. } = *self;
        let r2 = x * x + y * y;
        let (radial, dradial, _) = self.radial(r2);
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let cross = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
        let jac = Matrix2::new(
            radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x,
        );
        (Vector2::new(xd, yd), jac)
    }
}

/// Interior orientation: principal point, scaled camera constants and distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interior {
    /// Camera constant along x, in pixels (OpenCV `fx`).
    pub fx: f64,
    /// Camera constant along y, in pixels (OpenCV `fy`).
    pub fy: f64,
    /// Principal point x (paper `x0`), in pixels.
    pub cx: f64,
    /// Principal point y (paper `y0`), in pixels.
    pub cy: f64,
    /// Skew, OpenCV's `K[0][1]`, in pixels: `x = cx + fx·x″ + skew·y″`. Not a calibration
    /// parameter: calibration keeps the value it starts from (zero unless a file gave one).
    pub skew: f64,
    /// The normalised coordinates `c = (x′, y′)` the distortion is centred on:
    /// `x″ = c + D(x′ − c)`. Zero (the principal point) for nearly every camera; OpenPTV
    /// distorts about the sensor's centre, which an import keeps here. Not a calibration
    /// parameter: calibration keeps it where it is.
    pub distortion_centre: Vector2<f64>,
    /// The lens distortion's coefficients (those the model does not use are zero).
    pub distortion: Distortion,
    /// Which coefficients are in use.
    pub model: DistortionModel,
}

impl Interior {
    /// An interior without distortion.
    pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Interior {
            fx,
            fy,
            cx,
            cy,
            skew: 0.0,
            distortion_centre: Vector2::zeros(),
            distortion: Distortion::default(),
            model: DistortionModel::Radial2,
        }
    }

    /// Distorts normalised coordinates about [`Interior::distortion_centre`]: `(x″, y″)` and
    /// `∂(x″, y″)/∂(x′, y′)`.
    pub fn distort(&self, n: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        // A pinhole's: what the polynomial gives with zeros, without evaluating it (OpenPTV's
        // cameras often have none, and its particle search projects tens of thousands of
        // points a frame).
        if self.distortion.is_none() {
            return (*n, Matrix2::identity());
        }
        let c = self.distortion_centre;
        let (d, jac) = self.distortion.apply(n.x - c.x, n.y - c.y);
        (d + c, jac)
    }

    /// OpenCV's camera matrix `K`.
    pub fn k_matrix(&self) -> Mat3 {
        Mat3::new(self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// The pixel of distorted normalised coordinates `(x″, y″)`: `K·(x″, y″, 1)` (eq. 3).
    pub fn pixel(&self, distorted: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(self.cx + self.fx * distorted.x + self.skew * distorted.y, self.cy + self.fy * distorted.y)
    }

    /// The inverse of [`Interior::pixel`]: `K⁻¹·(x, y, 1)`.
    pub fn distorted_normalised(&self, pixel: &Vector2<f64>) -> Vector2<f64> {
        let y = (pixel.y - self.cy) / self.fy;
        Vector2::new((pixel.x - self.cx - self.skew * y) / self.fx, y)
    }

    /// `∂pixel/∂(x″, y″)`: the upper-left 2×2 of `K`.
    fn scale(&self) -> Matrix2<f64> {
        Matrix2::new(self.fx, self.skew, 0.0, self.fy)
    }

    /// `[fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]`: the parameters a calibration may
    /// estimate (the skew and the distortion's centre are held).
    pub fn to_vector(&self) -> [f64; INTERIOR_LEN] {
        let d = self.distortion;
        [self.fx, self.fy, self.cx, self.cy, d.k1, d.k2, d.p1, d.p2, d.k3, d.k4, d.k5, d.k6]
    }

    /// This interior with the parameters of `v` (see [`Interior::to_vector`]), keeping its
    /// `model`, `skew` and `distortion_centre`.
    pub fn with_vector(&self, v: &[f64; INTERIOR_LEN]) -> Self {
        Interior {
            fx: v[0],
            fy: v[1],
            cx: v[2],
            cy: v[3],
            distortion: Distortion {
                k1: v[4],
                k2: v[5],
                p1: v[6],
                p2: v[7],
                k3: v[8],
                k4: v[9],
                k5: v[10],
                k6: v[11],
                fisheye: self.distortion.fisheye,
            },
            ..*self
        }
    }
}

/// Exterior orientation: `X_cam = R·X + t` (paper eq. 2 with `M = Rᵀ·diag(1,−1,−1)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exterior {
    /// `R`: world directions into the camera frame.
    pub rotation: Rotation3<f64>,
    /// `t`: the world origin in the camera frame (world units).
    pub translation: Vec3,
}

impl Exterior {
    /// From OpenCV's `rvec` (rotation vector, radians) and `tvec`.
    pub fn from_rvec_tvec(rvec: [f64; 3], tvec: [f64; 3]) -> Self {
        Exterior { rotation: Rotation3::from_scaled_axis(Vec3::from(rvec)), translation: Vec3::from(tvec) }
    }

    /// From the projection centre `Xcr` (world) and the world→camera rotation `R`.
    pub fn from_centre(centre: Vec3, rotation: Rotation3<f64>) -> Self {
        Exterior { rotation, translation: -(rotation * centre) }
    }

    /// A camera at `centre` looking at `target`, with world `up` pointing up in the image.
    /// Returns `None` when the viewing direction is parallel to `up` or zero.
    pub fn look_at(centre: Vec3, target: Vec3, up: Vec3) -> Option<Self> {
        let forward = (target - centre).try_normalize(1e-12)?;
        let right = forward.cross(&up).try_normalize(1e-9)?;
        let down = forward.cross(&right);
        let r = Mat3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
        Some(Exterior::from_centre(centre, Rotation3::from_matrix_unchecked(r)))
    }

    /// OpenCV's `rvec`.
    pub fn rvec(&self) -> [f64; 3] {
        rotation_vector(&self.rotation).into()
    }

    /// OpenCV's `tvec`.
    pub fn tvec(&self) -> [f64; 3] {
        self.translation.into()
    }

    /// The projection centre `Xcr = −Rᵀ t` in world coordinates.
    pub fn centre(&self) -> Vec3 {
        -(self.rotation.inverse() * self.translation)
    }

    /// World point → camera coordinates (eq. 2).
    pub fn to_camera(&self, world: &Vec3) -> Vec3 {
        self.rotation * world + self.translation
    }

    /// The local update used by every solver: `R ← Exp(δω)·R`, `t ← Exp(δω)·t + δt`, i.e.
    /// `X_cam ← Exp(δω)·X_cam + δt`: the rotation turns the camera about its own projection
    /// centre, which stays put, so rotation and position are nearly uncorrelated in a solver.
    pub fn perturbed(&self, delta: &[f64; 6]) -> Self {
        let dw = Rotation3::new(Vec3::new(delta[0], delta[1], delta[2]));
        Exterior {
            rotation: dw * self.rotation,
            translation: dw * self.translation + Vec3::new(delta[3], delta[4], delta[5]),
        }
    }
}

/// The rotation vector (axis · angle, angle in `[0, π]`) of a rotation: the log map,
/// accurate to rounding also near π where the textbook formula loses all precision.
pub fn rotation_vector(rotation: &Rotation3<f64>) -> Vec3 {
    let r = rotation.matrix();
    let s = 0.5 * Vec3::new(r[(2, 1)] - r[(1, 2)], r[(0, 2)] - r[(2, 0)], r[(1, 0)] - r[(0, 1)]);
    let c = 0.5 * (r.trace() - 1.0);
    let sin = s.norm();
    let angle = sin.atan2(c);
    if c > -0.5 {
        // Away from π: axis·sin θ is well conditioned.
        return if sin < 1e-300 { s } else { s * (angle / sin) };
    }
    // Near π: the symmetric part (R + Rᵀ)/2 − c·I = (1 − c)·a·aᵀ gives the axis.
    let i = (0..3).max_by(|&a, &b| r[(a, a)].total_cmp(&r[(b, b)])).unwrap_or(0);
    let one_minus_c = 1.0 - c;
    let ai = ((r[(i, i)] - c) / one_minus_c).max(0.0).sqrt();
    let mut axis = Vec3::zeros();
    for j in 0..3 {
        axis[j] = if j == i { ai } else { 0.5 * (r[(i, j)] + r[(j, i)]) / (one_minus_c * ai) };
    }
    axis = axis.normalize();
    if axis.dot(&s) < 0.0 {
        axis = -axis;
    }
    axis * angle
}

/// `[v]×`: the matrix of `v × ·`.
fn cross_matrix(v: &Vec3) -> Mat3 {
    Mat3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A projection with its analytic Jacobians.
#[derive(Clone, Copy, Debug)]
pub struct Projection {
    /// The pixel `(x, y)`.
    pub pixel: Vector2<f64>,
    /// `∂pixel/∂X` for the world point.
    pub d_point: Matrix2x3<f64>,
    /// `∂pixel/∂(δω, δt)` in the local chart of [`Exterior::perturbed`].
    pub d_exterior: ExteriorJacobian,
    /// `∂pixel/∂[fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6]`.
    pub d_interior: InteriorJacobian,
    /// `∂pixel/∂distance` of the camera's window along its normal (zero without one).
    pub d_window: Vector2<f64>,
    /// `∂pixel/∂n_object`, the refractive index behind the camera's window (zero without one).
    pub d_object_index: Vector2<f64>,
}

/// Why a pixel could not be undistorted.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum UndistortError {
    /// The pixel (x, y) is NaN or infinite.
    #[error("pixel ({0}, {1}) is not finite")]
    NotFinite(f64, f64),
    /// At pixel (x, y) the distortion has no unique inverse.
    #[error("undistortion did not converge at pixel ({0}, {1}): the distortion model folds over here")]
    NoConvergence(f64, f64),
}

/// Smallest camera-frame depth accepted as "in front of the camera", in world units.
pub const MIN_DEPTH: f64 = 1e-9;

/// One calibrated camera: image size, interior and exterior orientation.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// A label for reports and files (e.g. `"cam0"`).
    pub name: String,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Camera constants, principal point and distortion (paper eq. 3).
    pub interior: Interior,
    /// Position and attitude (paper eq. 2).
    pub exterior: Exterior,
    /// RMS reprojection residual per axis of the calibration that made this camera, pixels
    /// (the centroid noise the reconstruction assumes for it).
    pub residual_rms_px: Option<f64>,
    /// A flat refractive window the camera looks through ([`crate::refraction`]); `None`:
    /// straight rays.
    pub window: Option<Window>,
}

impl Camera {
    /// A camera from its parts.
    pub fn new(name: impl Into<String>, width: u32, height: u32, interior: Interior, exterior: Exterior) -> Self {
        Camera { name: name.into(), width, height, interior, exterior, residual_rms_px: None, window: None }
    }

    /// From OpenCV's `K` (its skew `K[0][1]` kept), `dist = [k1, k2, p1, p2, k3, k4, k5, k6]`
    /// or a prefix of it, `rvec`, `tvec`; the smallest model that holds `dist`.
    pub fn from_opencv(
        name: impl Into<String>,
        width: u32,
        height: u32,
        k: &Mat3,
        dist: &[f64],
        rvec: [f64; 3],
        tvec: [f64; 3],
    ) -> Self {
        let distortion = Distortion::from_opencv(dist);
        let model = distortion.smallest_model();
        let interior = Interior {
            fx: k[(0, 0)],
            fy: k[(1, 1)],
            cx: k[(0, 2)],
            cy: k[(1, 2)],
            skew: k[(0, 1)],
            distortion_centre: Vector2::zeros(),
            distortion,
            model,
        };
        Camera::new(name, width, height, interior, Exterior::from_rvec_tvec(rvec, tvec))
    }

    /// Normalised (undistorted) image coordinates `(x′, y′)` of a world point, or `None`
    /// when the point is not in front of the camera.
    pub fn normalised(&self, world: &Vec3) -> Option<Vector2<f64>> {
        let pc = match &self.window {
            None => self.exterior.to_camera(world),
            Some(w) => self.exterior.rotation * w.trace_direction(&self.exterior.centre(), world)?,
        };
        (pc.z > MIN_DEPTH).then(|| Vector2::new(pc.x / pc.z, pc.y / pc.z))
    }

    /// Normalised coordinates → pixel, applying distortion and the interior (eq. 3).
    pub fn pixel_from_normalised(&self, n: &Vector2<f64>) -> Vector2<f64> {
        let (d, _) = self.interior.distort(n);
        self.interior.pixel(&d)
    }

    /// Projects a world point to a pixel (eq. 2 and 3); `None` if it is not in front of the
    /// camera. Points outside the image are still projected.
    pub fn project(&self, world: &Vec3) -> Option<Vector2<f64>> {
        self.normalised(world).map(|n| self.pixel_from_normalised(&n))
    }

    /// [`Camera::project`] for what the lens sees: `None` as well beyond `reach`, the
    /// normalised radius about the distortion centre where the lens model folds
    /// ([`Distortion::reach`], computed once per camera by the caller), where `project`
    /// would put a point far off the axis inside the image.
    pub fn project_within(&self, world: &Vec3, reach: f64) -> Option<Vector2<f64>> {
        let n = self.normalised(world)?;
        ((n - self.interior.distortion_centre).norm_squared() <= reach * reach).then(|| self.pixel_from_normalised(&n))
    }

    /// Projects a world point and returns the analytic Jacobians; `None` behind the camera
    /// (or, through a window, when the point is not behind the window).
    pub fn project_with_jacobians(&self, world: &Vec3) -> Option<Projection> {
        let Some(window) = &self.window else {
            let pc = self.exterior.to_camera(world);
            let (pixel, d_cam, d_interior) = self.pinhole_with_jacobians(&pc)?;
            let d_point = d_cam * self.exterior.rotation.matrix();
            // X_cam = Exp(δω)·(R·X + t) + δt  ⇒  ∂X_cam/∂δω = −[X_cam]×, ∂X_cam/∂δt = I.
            let mut d_exterior = ExteriorJacobian::zeros();
            d_exterior.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-(d_cam * cross_matrix(&pc))));
            d_exterior.fixed_view_mut::<2, 3>(0, 3).copy_from(&d_cam);
            let none = Vector2::zeros();
            return Some(Projection { pixel, d_point, d_exterior, d_interior, d_window: none, d_object_index: none });
        };
        // Through a window the camera images the direction D of the ray's first segment:
        // X_cam ∝ R·D(X, C). A local update turns R (∂/∂δω as above, with R·D for X_cam) and
        // moves the centre by ∂C/∂δt = −Rᵀ.
        let traced = window.trace(&self.exterior.centre(), world)?;
        let r = self.exterior.rotation.matrix();
        let pc = r * traced.direction;
        let (pixel, d_cam, d_interior) = self.pinhole_with_jacobians(&pc)?;
        let d_point = d_cam * r * traced.d_point;
        let mut d_exterior = ExteriorJacobian::zeros();
        d_exterior.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-(d_cam * cross_matrix(&pc))));
        d_exterior.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-(d_cam * r * traced.d_centre * r.transpose())));
        let d_window = d_cam * r * traced.d_distance;
        let d_object_index = d_cam * r * traced.d_n_object;
        Some(Projection { pixel, d_point, d_exterior, d_interior, d_window, d_object_index })
    }

    /// Projects a world point with the Jacobian for the point alone (what triangulation
    /// needs: the calibration's Jacobians of [`Camera::project_with_jacobians`] are not made).
    /// The same values as that function's `pixel` and `d_point`.
    pub fn project_with_point_jacobian(&self, world: &Vec3) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
        let r = self.exterior.rotation.matrix();
        let Some(window) = &self.window else {
            let pc = self.exterior.to_camera(world);
            let (pixel, d_cam) = self.pinhole_with_point_jacobian(&pc)?;
            return Some((pixel, d_cam * r));
        };
        let (direction, d_point) = window.trace_point(&self.exterior.centre(), world)?;
        let (pixel, d_cam) = self.pinhole_with_point_jacobian(&(r * direction))?;
        Some((pixel, d_cam * r * d_point))
    }

    /// Eq. 3 for a point `pc` in the camera frame: the pixel and `∂pixel/∂pc`; `None` behind
    /// the camera.
    fn pinhole_with_point_jacobian(&self, pc: &Vec3) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
        self.pinhole_distorted(pc).map(|(pixel, d_cam, _)| (pixel, d_cam))
    }

    /// [`Camera::pinhole_with_point_jacobian`] with the distorted normalised coordinates
    /// `(x″, y″)` it made on the way.
    fn pinhole_distorted(&self, pc: &Vec3) -> Option<(Vector2<f64>, Matrix2x3<f64>, Vector2<f64>)> {
        if pc.z <= MIN_DEPTH {
            return None;
        }
        let inv_z = 1.0 / pc.z;
        let (x, y) = (pc.x / pc.z, pc.y / pc.z);
        let (d, d_dist) = self.interior.distort(&Vector2::new(x, y));
        let pixel = self.interior.pixel(&d);
        let d_norm = Matrix2x3::new(inv_z, 0.0, -x * inv_z, 0.0, inv_z, -y * inv_z);
        Some((pixel, self.interior.scale() * d_dist * d_norm, d))
    }

    /// Eq. 3 for a point `pc` in the camera frame: the pixel, `∂pixel/∂pc` and the interior
    /// Jacobian; `None` behind the camera.
    fn pinhole_with_jacobians(&self, pc: &Vec3) -> Option<(Vector2<f64>, Matrix2x3<f64>, InteriorJacobian)> {
        let (pixel, d_cam, d) = self.pinhole_distorted(pc)?;
        let n = Vector2::new(pc.x / pc.z, pc.y / pc.z);
        // The coefficients act on the offset from the distortion's centre.
        let (x, y) = (n.x - self.interior.distortion_centre.x, n.y - self.interior.distortion_centre.y);
        let r2 = x * x + y * y;
        let Interior { fx, fy, skew: s, .. } = self.interior;
        if self.interior.distortion.fisheye {
            // ∂(x″, y″)/∂kᵢ = (x′, y′)·θ^(2i+1)/r, k1 … k4 in columns 4, 5, 8, 9.
            let mut d_interior = InteriorJacobian::zeros();
            (d_interior[(0, 0)], d_interior[(1, 1)], d_interior[(0, 2)], d_interior[(1, 3)]) = (d.x, d.y, 1.0, 1.0);
            if r2 >= 1e-24 {
                let (_, powers, _) = self.interior.distortion.fisheye_factors(r2);
                for (column, p) in [4, 5, 8, 9].into_iter().zip(powers) {
                    d_interior[(0, column)] = fx * x * p + s * y * p;
                    d_interior[(1, column)] = fy * y * p;
                }
            }
            return Some((pixel, d_cam, d_interior));
        }
        let (r4, r6) = (r2 * r2, r2 * r2 * r2);
        // The radial numerator's coefficients act through 1/denominator, the denominator's
        // through −radial/denominator (the denominator is 1 without the rational terms).
        let (radial, _, den) = self.interior.distortion.radial(r2);
        let (xn, yn) = (x / den, y / den);
        let (xr, yr) = (-x * radial / den, -y * radial / den);
        // Row x carries the skew's share of y″ (zero for almost every camera).
        #[rustfmt::skip]
        let d_interior = InteriorJacobian::from_row_slice(&[
            d.x, 0.0, 1.0, 0.0,
            fx * xn * r2 + s * yn * r2, fx * xn * r4 + s * yn * r4, fx * 2.0 * x * y + s * (r2 + 2.0 * y * y),
            fx * (r2 + 2.0 * x * x) + s * 2.0 * x * y, fx * xn * r6 + s * yn * r6,
            fx * xr * r2 + s * yr * r2, fx * xr * r4 + s * yr * r4, fx * xr * r6 + s * yr * r6,
            0.0, d.y, 0.0, 1.0, fy * yn * r2, fy * yn * r4, fy * (r2 + 2.0 * y * y), fy * 2.0 * x * y, fy * yn * r6,
            fy * yr * r2, fy * yr * r4, fy * yr * r6,
        ]);
        Some((pixel, d_cam, d_interior))
    }

    /// Removes distortion: observed pixel → normalised undistorted `(x′, y′)`.
    ///
    /// Newton's method on the distortion function, converging to better than 1e-9 px; an
    /// error where the model has no unique inverse (it folds over) instead of a wrong value.
    pub fn undistort_normalised(&self, pixel: &Vector2<f64>) -> Result<Vector2<f64>, UndistortError> {
        if !pixel.x.is_finite() || !pixel.y.is_finite() {
            return Err(UndistortError::NotFinite(pixel.x, pixel.y));
        }
        let Interior { fx, fy, distortion, .. } = self.interior;
        let target = self.interior.distorted_normalised(pixel);
        if distortion.is_none() {
            return Ok(target);
        }
        let tolerance = 1e-10 / fx.abs().max(fy.abs()).max(1.0);
        let mut n = target;
        for _ in 0..50 {
            let (d, jac) = self.interior.distort(&n);
            let residual = d - target;
            if residual.amax() < tolerance {
                return Ok(n);
            }
            let Some(inv) = jac.try_inverse() else {
                break;
            };
            if jac.determinant() <= 0.0 {
                break;
            }
            n -= inv * residual;
            if !n.x.is_finite() || !n.y.is_finite() {
                break;
            }
        }
        Err(UndistortError::NoConvergence(pixel.x, pixel.y))
    }

    /// Observed pixel → the pixel an ideal (distortion-free) camera would have seen.
    pub fn undistort_pixel(&self, pixel: &Vector2<f64>) -> Result<Vector2<f64>, UndistortError> {
        let n = self.undistort_normalised(pixel)?;
        Ok(self.interior.pixel(&n))
    }

    /// The viewing ray of an observed pixel: `(origin, unit direction)` in world coordinates;
    /// through a window, the ray in the object medium from where it leaves the window
    /// (`Ok(None)` when the ray does not reach the window's object side).
    pub fn ray(&self, pixel: &Vector2<f64>) -> Result<Option<(Vec3, Vec3)>, UndistortError> {
        let n = self.undistort_normalised(pixel)?;
        Ok(self.ray_from_normalised(&n))
    }

    /// The viewing ray of undistorted normalised coordinates (see [`Camera::ray`]).
    pub fn ray_from_normalised(&self, n: &Vector2<f64>) -> Option<(Vec3, Vec3)> {
        let direction = self.exterior.rotation.inverse() * Vec3::new(n.x, n.y, 1.0).normalize();
        let centre = self.exterior.centre();
        match &self.window {
            None => Some((centre, direction)),
            Some(w) => w.refract_ray(&centre, &direction),
        }
    }

    /// True when `pixel` lies inside the image (pixel centres span `[0, w−1] × [0, h−1]`;
    /// the image area is `[−0.5, w−0.5) × [−0.5, h−0.5)`).
    pub fn contains(&self, pixel: &Vector2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < f64::from(self.width) - 0.5
            && pixel.y < f64::from(self.height) - 0.5
    }

    /// The paper's parameters of this camera (see the module docs for the mapping).
    /// Fails when the camera uses distortion terms or a skew the paper's model does not have.
    pub fn to_paper(&self) -> Result<PaperCamera, String> {
        let d = self.interior.distortion;
        if self.interior.skew != 0.0 {
            return Err(format!(
                "camera {}: skew {} px has no equivalent in the paper's model",
                self.name, self.interior.skew
            ));
        }
        if self.interior.distortion_centre != Vector2::zeros() && !d.is_none() {
            return Err(format!(
                "camera {}: the paper's distortion is centred on the principal point, this camera's on {:?}",
                self.name,
                <[f64; 2]>::from(self.interior.distortion_centre)
            ));
        }
        if !d.is_radial2() {
            return Err(format!(
                "camera {}: p1, p2, k3, k4, k5, k6 = {}, {}, {}, {}, {}, {} have no equivalent in the paper's radial-2 model",
                self.name, d.p1, d.p2, d.k3, d.k4, d.k5, d.k6
            ));
        }
        let m = self.exterior.rotation.matrix().transpose() * FLIP_YZ;
        Ok(PaperCamera {
            xcr: self.exterior.centre(),
            m,
            x0: self.interior.cx,
            y0: self.interior.cy,
            cx: self.interior.fx,
            cy: -self.interior.fy,
            k1: d.k1,
            k2: d.k2,
        })
    }

    /// A camera from the paper's parameters (the inverse of [`Camera::to_paper`]).
    pub fn from_paper(name: impl Into<String>, width: u32, height: u32, p: &PaperCamera) -> Self {
        let r = FLIP_YZ * p.m.transpose();
        // Bounded iterations (nalgebra's `from_matrix` loops until it converges).
        let rotation = Rotation3::from_matrix_eps(&r, 1e-15, 100, Rotation3::from_matrix_unchecked(r));
        let interior = Interior {
            fx: p.cx,
            fy: -p.cy,
            cx: p.x0,
            cy: p.y0,
            skew: 0.0,
            distortion_centre: Vector2::zeros(),
            distortion: Distortion { k1: p.k1, k2: p.k2, ..Distortion::default() },
            model: DistortionModel::Radial2,
        };
        Camera::new(name, width, height, interior, Exterior::from_centre(p.xcr, rotation))
    }
}

/// `diag(1, −1, −1)`: our camera frame ↔ the paper's photogrammetric camera frame.
const FLIP_YZ: Mat3 = Mat3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);

/// A camera in the paper's own parameters (eq. 2 and 3).
///
/// `Xc = Mᵀ(X − Xcr)`, `x = x0 − cx·Xc/Zc + cx·Δx`, `y = y0 − cy·Yc/Zc + cy·Δy`, with
/// `Δ = (k1 ρ² + k2 ρ⁴)·(−Xc/Zc, −Yc/Zc)` and `ρ² = (Xc² + Yc²)/Zc²`. The camera looks along
/// −Zc; `cy` is negative because pixel rows count downwards.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperCamera {
    /// Projection centre `Xcr`, world units.
    pub xcr: Vec3,
    /// Orientation `M`: its columns are the paper camera's axes in world coordinates.
    pub m: Mat3,
    /// Principal point, pixels.
    pub x0: f64,
    /// See `x0`.
    pub y0: f64,
    /// Scaled camera constants, pixels (`cy < 0`, see above).
    pub cx: f64,
    /// See `cx`.
    pub cy: f64,
    /// Radial distortion coefficients.
    pub k1: f64,
    /// See `k1`.
    pub k2: f64,
}

impl PaperCamera {
    /// Projects a world point with the paper's equations literally (eq. 2, eq. 3).
    pub fn project(&self, world: &Vec3) -> Option<Vector2<f64>> {
        let xc = self.m.transpose() * (world - self.xcr);
        if xc.z >= -MIN_DEPTH {
            return None;
        }
        let (u, v) = (-xc.x / xc.z, -xc.y / xc.z);
        let rho2 = u * u + v * v;
        let radial = self.k1 * rho2 + self.k2 * rho2 * rho2;
        let (dx, dy) = (radial * u, radial * v);
        Some(Vector2::new(
            self.x0 - self.cx * xc.x / xc.z + self.cx * dx,
            self.y0 - self.cy * xc.y / xc.z + self.cy * dy,
        ))
    }

    /// The three angles `(ω, φ, κ)` in radians with `M = Rx(ω)·Ry(φ)·Rz(κ)`.
    pub fn angles(&self) -> [f64; 3] {
        let m = &self.m;
        let phi = m[(0, 2)].clamp(-1.0, 1.0).asin();
        if phi.cos() > 1e-9 {
            [(-m[(1, 2)]).atan2(m[(2, 2)]), phi, (-m[(0, 1)]).atan2(m[(0, 0)])]
        } else {
            // Gimbal lock: only ω ± κ is defined; put it all in ω.
            [m[(2, 1)].atan2(m[(1, 1)]), phi, 0.0]
        }
    }

    /// `M = Rx(ω)·Ry(φ)·Rz(κ)` from the three angles in radians.
    pub fn m_from_angles(angles: [f64; 3]) -> Mat3 {
        let [w, p, k] = angles;
        let rx = Rotation3::from_axis_angle(&Vec3::x_axis(), w);
        let ry = Rotation3::from_axis_angle(&Vec3::y_axis(), p);
        let rz = Rotation3::from_axis_angle(&Vec3::z_axis(), k);
        (rx * ry * rz).into_inner()
    }
}
