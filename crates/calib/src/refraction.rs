//! The multimedia model: a camera looking through a flat window into another medium
//! (particles in a water tank behind a glass wall, OpenPTV's case).
//!
//! The ray from the projection centre `C` to an object point `X` bends twice, at the
//! window's camera-side surface and at its object-side surface (Snell's law,
//! `n₁ sin θ₁ = n₂ sin θ₂ = n₃ sin θ₃`, angles from the window normal). All three segments lie
//! in the plane through `C`, `X` and the normal, so the refraction point is one unknown: with
//! `h₁` the camera's height above the window, `d` its thickness, `h₃` the point's depth
//! behind it and `R` their distance along the window,
//!
//! `f(s) = h₁ tan θ₁ + d tan θ₂ + h₃ tan θ₃ − R = 0`, `s = sin θ₁`,
//!
//! increasing and convex in `s`, solved by safeguarded Newton to machine precision (not a
//! radial approximation, nor a tolerance in millimetres). The camera then sees `X` along the
//! first segment's direction `D = s·ê − cos θ₁·n̂`; the pinhole model (eq. 2–3) images that
//! direction. Jacobians of `D` by the implicit-function theorem on `f`.
//!
//! A camera without a window is the straight-ray model of the rest of the crate, unchanged.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::camera::Vec3;

/// A flat refractive window between a camera and the object medium.
///
/// The window's object-side surface is the plane `n̂·X = distance`, its camera-side surface
/// `n̂·X = distance + thickness`; the camera is on the side `n̂` points to. OpenPTV's glass
/// vector `G` is `n̂ = G/|G|`, `distance = |G|`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// Unit normal of the window, pointing from the object medium towards the camera.
    pub normal: [f64; 3],
    /// Signed distance of the object-side surface from the world origin along `normal`,
    /// world units.
    pub distance: f64,
    /// Thickness of the window, world units (0: a single interface).
    pub thickness: f64,
    /// Refractive index on the camera's side (air: 1).
    pub n_camera: f64,
    /// Refractive index of the window (glass: about 1.5).
    pub n_window: f64,
    /// Refractive index of the object medium (water: 1.33).
    pub n_object: f64,
}

/// The direction a camera sees an object point in, with its derivatives.
#[derive(Clone, Copy, Debug)]
pub struct Traced {
    /// Unit direction of the ray's first segment (from the camera into the window).
    pub direction: Vec3,
    /// `∂direction/∂X` for the object point.
    pub d_point: Matrix3<f64>,
    /// `∂direction/∂C` for the projection centre.
    pub d_centre: Matrix3<f64>,
    /// `∂direction/∂distance`: the window moved along its normal.
    pub d_distance: Vec3,
    /// `∂direction/∂n_object`: the object medium's refractive index.
    pub d_n_object: Vec3,
}

impl Window {
    /// A window from OpenPTV's glass vector and media, in world units.
    pub fn from_glass_vector(glass: Vec3, thickness: f64, n_camera: f64, n_window: f64, n_object: f64) -> Option<Self> {
        let distance = glass.norm();
        (distance > 0.0 && distance.is_finite()).then(|| {
            let n = glass / distance;
            Window { normal: [n.x, n.y, n.z], distance, thickness, n_camera, n_window, n_object }
        })
    }

    /// The unit normal as a vector.
    pub fn normal(&self) -> Vec3 {
        Vec3::from(self.normal)
    }

    /// Whether `other` is the same glass: the same plane and thickness (to a nanometre in
    /// world metres). The cameras behind one tank wall look through one window, and a
    /// calibration moves it for them all.
    pub fn same_glass(&self, other: &Window) -> bool {
        const SAME: f64 = 1e-9;
        (self.normal() - other.normal()).norm() <= SAME
            && (self.distance - other.distance).abs() <= SAME
            && (self.thickness - other.thickness).abs() <= SAME
    }

    /// What is wrong with these values, if anything (for file readers).
    pub fn problem(&self) -> Option<String> {
        let n = self.normal();
        if !n.iter().chain([self.distance, self.thickness].iter()).all(|v| v.is_finite()) {
            return Some("normal, distance and thickness must be finite".into());
        }
        if (n.norm() - 1.0).abs() > 1e-9 {
            return Some(format!("normal {:?} is not a unit vector", self.normal));
        }
        if self.thickness < 0.0 {
            return Some(format!("thickness {} must not be negative", self.thickness));
        }
        for (name, v) in [("n_camera", self.n_camera), ("n_window", self.n_window), ("n_object", self.n_object)] {
            if !(v.is_finite() && v >= 1.0) {
                return Some(format!("{name} {v} must be a refractive index (at least 1)"));
            }
        }
        None
    }

    /// The camera's height above the window's camera-side surface (positive when the camera
    /// is on its side).
    pub fn camera_height(&self, centre: &Vec3) -> f64 {
        self.normal().dot(centre) - self.distance - self.thickness
    }

    /// How far behind the window's object-side surface a point lies (positive in the object
    /// medium).
    pub fn depth(&self, point: &Vec3) -> f64 {
        self.distance - self.normal().dot(point)
    }

    /// Ratios `n_camera / n` for the three media, camera side first.
    fn ratios(&self) -> [f64; 3] {
        [1.0, self.n_camera / self.n_window, self.n_camera / self.n_object]
    }

    /// The direction the camera at `centre` sees `point` in, through the window, with its
    /// Jacobians. `None` when the camera is not on its side of the window or the point is not
    /// behind it.
    pub fn trace(&self, centre: &Vec3, point: &Vec3) -> Option<Traced> {
        let parts = self.trace_parts(centre, point)?;
        let ratios = self.ratios();
        let (n, e, s, slope) = (self.normal(), parts.e, parts.s, parts.slope);
        let tan = |k: f64| k * s / (1.0 - k * k * s * s).sqrt();
        let ds_dc = (-e - n * tan(ratios[0])).transpose() / slope;
        // Moving the window by δ along n̂: dh₁ = −δ, dh₃ = +δ.
        let ds_dd = (tan(ratios[0]) - tan(ratios[2])) / slope;
        // The object index through k₃ = n₁/n₃: ∂f/∂k₃ = h₃ s (1 − k₃²s²)^(−3/2), ∂k₃/∂n₃ = −k₃/n₃.
        let k3 = ratios[2];
        let q3 = 1.0 - k3 * k3 * s * s;
        let ds_dn3 = self.depth(point) * s * k3 / (self.n_object * q3 * q3.sqrt() * slope);
        Some(Traced {
            direction: parts.direction,
            d_point: parts.d_point,
            d_centre: parts.a * ds_dc - parts.across * parts.s_over_r,
            d_distance: parts.a * ds_dd,
            d_n_object: parts.a * ds_dn3,
        })
    }

    /// The direction of [`Window::trace`] and its Jacobian for the object point alone (what
    /// triangulation needs).
    pub fn trace_point(&self, centre: &Vec3, point: &Vec3) -> Option<(Vec3, Matrix3<f64>)> {
        self.trace_parts(centre, point).map(|p| (p.direction, p.d_point))
    }

    /// The direction and what every Jacobian of it shares:
    /// dD = a·ds + s·dê, ds = (dR − tan θ₁ dh₁ − tan θ₃ dh₃) / f′(s),
    /// dR = êᵀ(dX − dC), dê = (P⊥ − êêᵀ)(dX − dC)/R, dh₁ = n̂ᵀdC, dh₃ = −n̂ᵀdX.
    fn trace_parts(&self, centre: &Vec3, point: &Vec3) -> Option<TraceParts> {
        let Solved { s, slope, e, s_over_r } = self.solve(centre, point)?;
        let n = self.normal();
        let ratios = self.ratios();
        let c = (1.0 - s * s).sqrt();
        let tan = |k: f64| k * s / (1.0 - k * k * s * s).sqrt();
        let a = e + n * (s / c);
        let across = Matrix3::identity() - n * n.transpose() - e * e.transpose();
        let ds_dx = (e + n * tan(ratios[2])).transpose() / slope;
        Some(TraceParts {
            direction: e * s - n * c,
            d_point: a * ds_dx + across * s_over_r,
            a,
            across,
            e,
            s,
            slope,
            s_over_r,
        })
    }

    /// The direction alone of [`Window::trace`] (no Jacobians).
    pub fn trace_direction(&self, centre: &Vec3, point: &Vec3) -> Option<Vec3> {
        let Solved { s, e, .. } = self.solve(centre, point)?;
        Some(e * s - self.normal() * (1.0 - s * s).sqrt())
    }

    /// The refraction in the plane of `centre`, `point` and the normal: `sin θ₁`, `f′`, the
    /// unit vector `ê` along the window towards the point, and `sin θ₁ / R`.
    fn solve(&self, centre: &Vec3, point: &Vec3) -> Option<Solved> {
        let n = self.normal();
        let heights = [self.camera_height(centre), self.thickness, self.depth(point)];
        if heights[0] <= 0.0 || heights[2] < 0.0 || !heights.iter().all(|h| h.is_finite()) {
            return None;
        }
        let along = (point - centre) - n * n.dot(&(point - centre));
        let radius = along.norm();
        let ratios = self.ratios();
        // Largest sin θ₁ a ray can have in every medium (no total internal reflection).
        let s_max = ratios.iter().fold(1.0_f64, |m, k| m.min(1.0 / k));
        let (s, slope) = solve_refraction(&heights, &ratios, radius, s_max)?;
        // ê: any unit vector along the window when the ray is the normal.
        let scale = heights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        let (e, s_over_r) = if radius > 1e-12 * scale {
            (along / radius, s / radius)
        } else {
            let helper = if n.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
            (n.cross(&helper).normalize(), 1.0 / slope)
        };
        Some(Solved { s, slope, e, s_over_r })
    }

    /// A camera-side ray (origin at the projection centre, unit `direction`) continued into
    /// the object medium: `(point on the object-side surface, unit direction there)`. `None`
    /// when it does not reach the window or is reflected totally.
    pub fn refract_ray(&self, centre: &Vec3, direction: &Vec3) -> Option<(Vec3, Vec3)> {
        let n = self.normal();
        let outer = self.distance + self.thickness;
        let towards = -n.dot(direction);
        if towards <= 0.0 || self.camera_height(centre) <= 0.0 {
            return None;
        }
        let on_outer = centre + direction * ((n.dot(centre) - outer) / towards);
        let in_window = snell(direction, &n, self.n_camera / self.n_window)?;
        let on_inner = on_outer + in_window * (self.thickness / -n.dot(&in_window));
        let in_object = snell(&in_window, &n, self.n_window / self.n_object)?;
        Some((on_inner, in_object))
    }
}

/// Per camera, the first camera looking through the same glass ([`Window::same_glass`]),
/// itself for the first; `None` without a window. A calibration that moves the windows ties
/// each one's position to its leader's.
pub fn glass_leaders(windows: &[Option<Window>]) -> Vec<Option<usize>> {
    (0..windows.len())
        .map(|c| {
            let w = windows[c].as_ref()?;
            (0..=c).find(|&k| windows[k].as_ref().is_some_and(|o| o.same_glass(w)))
        })
        .collect()
}

/// What [`Window::trace_parts`] finds.
struct TraceParts {
    direction: Vec3,
    d_point: Matrix3<f64>,
    a: Vec3,
    across: Matrix3<f64>,
    e: Vec3,
    s: f64,
    slope: f64,
    s_over_r: f64,
}

/// What [`Window::solve`] finds.
struct Solved {
    s: f64,
    slope: f64,
    e: Vec3,
    s_over_r: f64,
}

/// Solves `f(s) = Σ hᵢ tan θᵢ − R = 0` with `sin θᵢ = kᵢ s` on `[0, s_max)`: Halley's method
/// (cubic convergence: mostly one step from the start at test_cavity's angles), kept inside a
/// bracket by bisection. Returns `s` and `f′(s)`.
fn solve_refraction(heights: &[f64; 3], ratios: &[f64; 3], radius: f64, s_max: f64) -> Option<(f64, f64)> {
    // f, f′, f″ with tanθ = k s q^(−1/2), q = 1 − k²s².
    let derivatives = |s: f64| {
        heights.iter().zip(ratios).fold((-radius, 0.0, 0.0), |(f, df, ddf), (h, k)| {
            let inv = 1.0 / (1.0 - k * k * s * s).sqrt();
            let inv3 = inv * inv * inv;
            (f + h * k * s * inv, df + h * k * inv3, ddf + 3.0 * h * k * k * k * s * inv3 * inv * inv)
        })
    };
    let (mut lo, mut hi) = (0.0, s_max);
    // The paraxial solution: the first Newton step from s = 0 (f′(0) = Σ hᵢkᵢ).
    let slope0: f64 = heights.iter().zip(ratios).map(|(h, k)| h * k).sum();
    if slope0 <= 0.0 {
        return None;
    }
    let no_total_reflection = ratios.iter().all(|k| *k <= 1.0);
    // The start: the series reversion of f to seventh order. With tan θ = k s + k³s³/2 +
    // 3k⁵s⁵/8 + 5k⁷s⁷/16 + …, f(s) + R = c₁(s + a s³ + b s⁵ + c s⁷ + …), whose inverse at
    // u = R/c₁ is s = u − a u³ + (3a² − b) u⁵ − (12a³ − 8ab + c) u⁷ + O(u⁹): at test_cavity's
    // angles within 1e-5 of the root, so that one Halley step ends most solves (2.05 → 1.10
    // evaluations a solve on its correspondence).
    let (a, b, c) = heights.iter().zip(ratios).fold((0.0, 0.0, 0.0), |(a, b, c), (h, k)| {
        let (hk3, k2) = (h * k * k * k, k * k);
        (a + 0.5 * hk3, b + 0.375 * hk3 * k2, c + 0.3125 * hk3 * k2 * k2)
    });
    let (a, b, c) = (a / slope0, b / slope0, c / slope0);
    let paraxial = radius / slope0;
    let u2 = paraxial * paraxial;
    let reverted = paraxial * (1.0 + u2 * (-a + u2 * (3.0 * a * a - b - u2 * (12.0 * a * a * a - 8.0 * a * b + c))));
    let mut s = if reverted.is_finite() && reverted > 0.0 { reverted } else { paraxial }.min(0.5 * s_max);
    for _ in 0..100 {
        let (f, df, ddf) = derivatives(s);
        if f == 0.0 {
            return Some((s, df));
        }
        if f < 0.0 {
            lo = s;
        } else {
            hi = s;
        }
        let halley = s - 2.0 * f * df / (2.0 * df * df - f * ddf);
        let inside = halley > lo && halley < hi;
        let next = if inside { halley } else { 0.5 * (lo + hi) };
        // After a Halley step δ the error is of order (f″/f′)²·δ³ (f‴/f′ grows as (f″/f′)²
        // towards grazing rays): below 1e-15 in sin θ₁, 1e-11 px in a 7,000 px camera, `next`
        // is final (test_cavity: a step of ≤ 8e-6).
        let step = (next - s).abs();
        let converged = inside && no_total_reflection && (1.0 + (ddf / df) * (ddf / df)) * step * step * step <= 1e-15;
        if converged || step <= 4.0 * f64::EPSILON * s.max(f64::MIN_POSITIVE) || hi - lo <= f64::EPSILON * hi {
            // f′ at `next` to second order (the Jacobians use it).
            return Some((next, df + ddf * (next - s)));
        }
        s = next;
    }
    None
}

/// Snell's law in vector form: unit `incident` through a surface with unit `normal` facing
/// it, `eta = n_from / n_to`. `None` on total internal reflection.
fn snell(incident: &Vec3, normal: &Vec3, eta: f64) -> Option<Vec3> {
    let cos_i = -normal.dot(incident);
    let k = 1.0 - eta * eta * (1.0 - cos_i * cos_i);
    (k >= 0.0).then(|| (incident * eta + normal * (eta * cos_i - k.sqrt())).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tank() -> Window {
        Window::from_glass_vector(Vec3::new(0.0, 0.0, -0.125), 0.006, 1.0, 1.49, 1.33).unwrap()
    }

    #[test]
    fn traced_direction_obeys_snell_and_meets_the_point() {
        let w = tank();
        let centre = Vec3::new(0.08, 0.02, -0.57);
        for point in [Vec3::new(0.02, -0.03, 0.01), Vec3::new(-0.04, 0.04, -0.02), Vec3::new(0.08, 0.02, 0.0)] {
            let t = w.trace(&centre, &point).unwrap();
            let (origin, dir) = w.refract_ray(&centre, &t.direction).unwrap();
            // The refracted ray passes through the point.
            let off = (point - origin) - dir * dir.dot(&(point - origin));
            assert!(off.norm() < 1e-13, "ray misses the point by {} m", off.norm());
            // Snell: n sin θ is the same in every medium.
            let n = w.normal();
            let sin = |v: &Vec3| v.cross(&n).norm();
            assert!((w.n_camera * sin(&t.direction) - w.n_object * sin(&dir)).abs() < 1e-14);
        }
    }

    #[test]
    fn jacobians_match_central_differences() {
        let w = tank();
        let centre = Vec3::new(0.08, 0.02, -0.57);
        let point = Vec3::new(0.02, -0.03, 0.01);
        let t = w.trace(&centre, &point).unwrap();
        let h = 1e-6;
        for k in 0..3 {
            let mut dp = Vec3::zeros();
            dp[k] = h;
            let num = (w.trace(&centre, &(point + dp)).unwrap().direction
                - w.trace(&centre, &(point - dp)).unwrap().direction)
                / (2.0 * h);
            assert!((num - t.d_point.column(k)).amax() < 1e-7, "d_point col {k}: {num} vs {}", t.d_point.column(k));
            let num = (w.trace(&(centre + dp), &point).unwrap().direction
                - w.trace(&(centre - dp), &point).unwrap().direction)
                / (2.0 * h);
            assert!((num - t.d_centre.column(k)).amax() < 1e-7, "d_centre col {k}");
        }
        let moved = |d: f64| Window { distance: w.distance + d, ..w }.trace(&centre, &point).unwrap().direction;
        let num = (moved(h) - moved(-h)) / (2.0 * h);
        assert!((num - t.d_distance).amax() < 1e-7, "d_distance: {num} vs {}", t.d_distance);
        let index = |d: f64| Window { n_object: w.n_object + d, ..w }.trace(&centre, &point).unwrap().direction;
        let num = (index(h) - index(-h)) / (2.0 * h);
        assert!((num - t.d_n_object).amax() < 1e-7, "d_n_object: {num} vs {}", t.d_n_object);
    }

    #[test]
    fn straight_below_and_without_media() {
        let w = tank();
        let centre = Vec3::new(0.0, 0.0, -0.5);
        let t = w.trace(&centre, &Vec3::new(0.0, 0.0, 0.01)).unwrap();
        assert!((t.direction - Vec3::z()).norm() < 1e-15);
        assert!(t.d_point.iter().all(|v| v.is_finite()));
        // Equal indices: the ray is straight.
        let air = Window { n_window: 1.0, n_object: 1.0, ..w };
        let p = Vec3::new(0.03, -0.02, 0.04);
        let d = air.trace(&centre, &p).unwrap().direction;
        assert!((d - (p - centre).normalize()).norm() < 1e-14);
    }

    #[test]
    fn points_on_the_wrong_side_are_refused() {
        let w = tank();
        assert!(w.trace(&Vec3::new(0.0, 0.0, 0.3), &Vec3::zeros()).is_none(), "camera inside the tank");
        assert!(w.trace(&Vec3::new(0.0, 0.0, -0.5), &Vec3::new(0.0, 0.0, -0.2)).is_none(), "point before the window");
        assert!(w.refract_ray(&Vec3::new(0.0, 0.0, -0.5), &-Vec3::z()).is_none(), "ray away from the window");
    }
}
