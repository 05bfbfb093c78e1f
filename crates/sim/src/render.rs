//! Grey-level camera images of marker spots, for testing the firmware path on pixels.
//!
//! # The spot model
//! A marker image is an ellipse with semi-axes `(rx, ry)` centred at `(x0, y0)`, its edge
//! blurred by a Gaussian of `blur_px`. At a point at offset `(dx, dy)` from the centre, with
//! `d = |(dx, dy)|` and `ρ = |(dx/rx, dy/ry)|`, the edge distance is `s = d·(1 − 1/ρ)` (exact
//! for a circle) and the profile is `P = ½·erfc(s / (√2·blur_px))`. A pixel integrates the
//! profile over its area: the mean of `P` over a 4 × 4 grid of sample points inside the pixel.
//! The expected grey value is `background + gain·peak·P̄`; the rendered value adds Gaussian
//! noise of `noise_grey`, rounds, and clips to `[0, max_value]` (clipping = saturation).

use nalgebra::Vector2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::observe::Observation;

/// How images are rendered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Grey level of the dark background.
    pub background: f64,
    /// Grey level a marker reaches above the background at unit gain.
    pub peak: f64,
    /// Sensor gain: multiplies the marker signal.
    pub gain: f64,
    /// Standard deviation of the edge blur, pixels.
    pub blur_px: f64,
    /// Standard deviation of the pixel noise, grey levels.
    pub noise_grey: f64,
    /// The largest grey value (255 for 8-bit, 1023 for 10-bit, …).
    pub max_value: u16,
}

impl Default for RenderSettings {
    /// An 8-bit PRIMAS-like image: background 10, markers 200 above it, mild blur and noise.
    fn default() -> Self {
        RenderSettings { background: 10.0, peak: 200.0, gain: 1.0, blur_px: 0.5, noise_grey: 2.0, max_value: 255 }
    }
}

/// A grey-level image, row-major: pixel `(row r, column c)` is `pixels[r·width + c]`, and its
/// centre is at image coordinates `(x, y) = (c, r)`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, lines.
    pub height: usize,
    /// Grey values, row by row.
    pub pixels: Vec<u16>,
}

impl Image {
    /// One row of the image.
    pub fn row(&self, r: usize) -> &[u16] {
        &self.pixels[r * self.width..(r + 1) * self.width]
    }

    /// The image as 8-bit grey values (values above 255 clip).
    pub fn to_u8(&self) -> Vec<u8> {
        self.pixels.iter().map(|&p| p.min(255) as u8).collect()
    }
}

/// The blurred spot profile `P` at offset `(dx, dy)` from an ellipse's centre (module docs).
pub fn spot_profile(dx: f64, dy: f64, radius: Vector2<f64>, blur_px: f64) -> f64 {
    let d = dx.hypot(dy);
    let rho = (dx / radius.x).hypot(dy / radius.y);
    let s = if rho > 0.0 { d * (1.0 - 1.0 / rho) } else { -radius.x.min(radius.y) };
    if blur_px <= 0.0 {
        return if s <= 0.0 { 1.0 } else { 0.0 };
    }
    0.5 * libm::erfc(s / (std::f64::consts::SQRT_2 * blur_px))
}

/// The noise-free mean profile `P̄` of the pixel whose centre is at `(x, y)`.
pub fn pixel_coverage(x: f64, y: f64, centre: Vector2<f64>, radius: Vector2<f64>, blur_px: f64) -> f64 {
    const N: usize = 4;
    let mut sum = 0.0;
    for j in 0..N {
        for i in 0..N {
            let sx = x - 0.5 + (i as f64 + 0.5) / N as f64;
            let sy = y - 0.5 + (j as f64 + 0.5) / N as f64;
            sum += spot_profile(sx - centre.x, sy - centre.y, radius, blur_px);
        }
    }
    sum / (N * N) as f64
}

/// The expected (noise-free, unclipped, unrounded) image of a set of marker images.
pub fn expected_image(width: usize, height: usize, spots: &[Observation], settings: &RenderSettings) -> Vec<f64> {
    let mut img = vec![settings.background; width * height];
    let reach = 0.5 + 4.0 * settings.blur_px.max(0.0) + 1.0;
    for spot in spots {
        let (c, r) = (spot.true_pixel, spot.radius_px);
        let x0 = (c.x - r.x - reach).floor().max(0.0) as usize;
        let x1 = ((c.x + r.x + reach).ceil().max(0.0) as usize).min(width.saturating_sub(1));
        let y0 = (c.y - r.y - reach).floor().max(0.0) as usize;
        let y1 = ((c.y + r.y + reach).ceil().max(0.0) as usize).min(height.saturating_sub(1));
        for y in y0..=y1 {
            for x in x0..=x1 {
                let cover = pixel_coverage(x as f64, y as f64, c, r, settings.blur_px);
                img[y * width + x] += settings.gain * settings.peak * cover;
            }
        }
    }
    img
}

/// Renders one camera's view of its marker images (at their exact positions) with noise.
pub fn render(width: usize, height: usize, spots: &[Observation], settings: &RenderSettings, seed: u64) -> Image {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x494d_4147);
    let max = f64::from(settings.max_value);
    let pixels = expected_image(width, height, spots, settings)
        .into_iter()
        .map(|v| {
            let n: f64 = StandardNormal.sample(&mut rng);
            (v + settings.noise_grey * n).round().clamp(0.0, max) as u16
        })
        .collect();
    Image { width, height, pixels }
}

/// Renders an 8-bit frame into `out` (resized to `width · height`) the fast way, for the
/// virtual PRIMAS box: the same spot model, pixel integration and noise as [`render`], but
/// only in a window around each marker image; elsewhere the frame is the plain background.
/// Skipping the background's noise changes no detection: it lies 20σ or more below any
/// useful threshold (background 10 ± 2 against thresholds of 40 and up). Pixels far inside or
/// outside an edge skip the 4 × 4 integration. Seeded like [`render`].
pub fn render_u8_sparse(
    width: usize,
    height: usize,
    spots: &[Observation],
    settings: &RenderSettings,
    seed: u64,
    out: &mut Vec<u8>,
) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5350_4152);
    let max = f64::from(settings.max_value.min(255));
    let background = settings.background.round().clamp(0.0, max) as u8;
    out.clear();
    out.resize(width * height, background);
    let blur = settings.blur_px.max(0.0);
    let reach = 0.5 + 4.0 * blur + 1.0;
    // Beyond this edge distance at the pixel centre all 4 × 4 samples are 4 blur σ or more
    // from the edge (samples lie within 0.53 px of the centre; on an ellipse the edge
    // distance changes by up to about twice the step).
    let settled = 1.1 + 4.0 * blur;
    let window = |s: &Observation| {
        let (c, r) = (s.true_pixel, s.radius_px);
        let x0 = (c.x - r.x - reach).floor().max(0.0) as usize;
        let x1 = ((c.x + r.x + reach).ceil().max(0.0) as usize).min(width.saturating_sub(1));
        let y0 = (c.y - r.y - reach).floor().max(0.0) as usize;
        let y1 = ((c.y + r.y + reach).ceil().max(0.0) as usize).min(height.saturating_sub(1));
        (x0, x1, y0, y1)
    };
    let windows: Vec<_> = spots.iter().map(window).collect();
    let coverage = |x: f64, y: f64, s: &Observation| {
        let (dx, dy) = (x - s.true_pixel.x, y - s.true_pixel.y);
        let d = dx.hypot(dy);
        let rho = (dx / s.radius_px.x).hypot(dy / s.radius_px.y);
        let edge = if rho > 0.0 { d * (1.0 - 1.0 / rho) } else { -s.radius_px.x.min(s.radius_px.y) };
        if edge > settled {
            0.0
        } else if edge < -settled {
            1.0
        } else {
            pixel_coverage(x, y, s.true_pixel, s.radius_px, blur)
        }
    };
    for &(x0, x1, y0, y1) in &windows {
        if x0 > x1 || y0 > y1 || x0 >= width || y0 >= height {
            continue;
        }
        for y in y0..=y1 {
            for x in x0..=x1 {
                // Every spot whose window holds this pixel (overlaps add, as in `render`).
                let mut value = settings.background;
                for (s, &(a0, a1, b0, b1)) in spots.iter().zip(&windows) {
                    if (a0..=a1).contains(&x) && (b0..=b1).contains(&y) {
                        value += settings.gain * settings.peak * coverage(x as f64, y as f64, s);
                    }
                }
                let n: f64 = StandardNormal.sample(&mut rng);
                out[y * width + x] = (value + settings.noise_grey * n).round().clamp(0.0, max) as u8;
            }
        }
    }
}

/// `n` round marker images of radius `radius_px` (a range, drawn uniformly) at random
/// sub-pixel positions, at least 3 px apart and 2 px from the border; `aspect` = fx/fy of
/// the sensor (the images are ellipses on non-square pixels). For firmware tests and
/// benchmarks. Seeded.
pub fn scattered_spots(
    width: usize,
    height: usize,
    n: usize,
    radius_px: core::ops::Range<f64>,
    aspect: f64,
    seed: u64,
) -> Vec<Observation> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5350_4f54);
    let mut spots: Vec<Observation> = Vec::with_capacity(n);
    let mut attempts = 0;
    while spots.len() < n && attempts < 100_000 {
        attempts += 1;
        let r = rng.random_range(radius_px.clone());
        let radius = Vector2::new(r, r / aspect);
        let margin = radius + Vector2::new(2.5, 2.5);
        if 2.0 * margin.x >= width as f64 || 2.0 * margin.y >= height as f64 {
            continue;
        }
        let c = Vector2::new(
            rng.random_range(margin.x..width as f64 - margin.x),
            rng.random_range(margin.y..height as f64 - margin.y),
        );
        let clear = spots.iter().all(|s| {
            let d = s.true_pixel - c;
            let (gx, gy) = (d.x.abs() - s.radius_px.x - radius.x, d.y.abs() - s.radius_px.y - radius.y);
            gx > 3.0 || gy > 3.0
        });
        if clear {
            spots.push(Observation { marker: spots.len(), pixel: c, true_pixel: c, radius_px: radius });
        }
    }
    spots
}
