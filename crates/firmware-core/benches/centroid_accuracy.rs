//! Centre accuracy of the firmware against the sim's known sub-pixel positions, beside the
//! Cramér–Rao bound of the sim's spot model.
//!
//! Spots: round discs of radius r, edge blur σ_b = 0.5 px, background 10, peak 200 above it,
//! 8-bit, Gaussian pixel noise σ_n, rounding; centres uniform within a pixel. Thresholds at
//! 25 % and 50 % of the peak above the background.
//!
//! Cramér–Rao bound: the expected pixel values are μ_i(x0, y0) = b + A·P̄_i(x0, y0) (see
//! `primas_sim::render`), the noise Gaussian with variance σ² = σ_n² + 1/12 (rounding), so
//! the Fisher information is I = Σ_i ∇μ_i ∇μ_iᵀ / σ² (b, A and r known) and
//! CRB(x0) = (I⁻¹)₁₁. ∇μ_i is taken by central differences. The bound is averaged (as a
//! variance) over the spot positions. For σ_n = 0 it is shown as "-".
//!
//! Run: `cargo bench -p primas-firmware-core --bench centroid_accuracy`

use nalgebra::{Matrix2, Vector2};
use primas_firmware_core::blob::ring_weight_floor;
use primas_firmware_core::{Config, FrameProcessor, MarkerList};
use primas_sim::Observation;
use primas_sim::render::{RenderSettings, expected_image, render};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SPOTS: usize = 400;

fn crb_variance(size: usize, spot: &Observation, settings: &RenderSettings, sigma2: f64) -> Matrix2<f64> {
    let h = 1e-4;
    let shifted = |dx: f64, dy: f64| {
        let mut s = *spot;
        s.true_pixel += Vector2::new(dx, dy);
        expected_image(size, size, &[s], settings)
    };
    let (xp, xm, yp, ym) = (shifted(h, 0.0), shifted(-h, 0.0), shifted(0.0, h), shifted(0.0, -h));
    let mut info = Matrix2::zeros();
    for i in 0..size * size {
        let g = Vector2::new((xp[i] - xm[i]) / (2.0 * h), (yp[i] - ym[i]) / (2.0 * h));
        info += g * g.transpose() / sigma2;
    }
    info.try_inverse().unwrap_or_else(Matrix2::zeros)
}

fn main() {
    println!("Centre error (RMS per axis, px) over {SPOTS} spots per row; peak 200 above background 10, 8-bit.");
    println!("binary = paper eq. 1, grey = grey-weighted (w = g − t), edge = eq. 1 with interpolated x edges,");
    println!(
        "ring = grey-weighted over the marker and its one-pixel ring (w = g − floor, floor from ring_weight_floor)."
    );
    println!(
        "{:>6} {:>6} {:>6} | {:>8} {:>8} | {:>8} {:>8} | {:>8} {:>8} | {:>8} {:>8} | {:>8} {:>8} {:>8}",
        "radius",
        "noise",
        "thr",
        "binary x",
        "binary y",
        "grey x",
        "grey y",
        "edge x",
        "edge y",
        "ring x",
        "ring y",
        "CRB x",
        "grey/CRB",
        "ring/CRB"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for &(frac, blur) in &[(0.25f64, 0.5f64), (0.5, 0.5), (0.25, 0.75), (0.25, 1.0)] {
        println!("-- threshold {:.0} % of the peak, edge blur {blur} px", frac * 100.0);
        for &r in &[1.5f64, 2.0, 3.0, 5.0, 7.0, 10.0] {
            for &noise in &[0.0f64, 2.0, 4.0, 8.0] {
                let settings = RenderSettings { noise_grey: noise, blur_px: blur, ..RenderSettings::default() };
                let threshold = (settings.background + frac * settings.peak).round() as u16;
                let size = (2.0 * r + 12.0).ceil() as usize;
                let mut sums = [0.0f64; 8];
                let mut crb = 0.0;
                let mut found = 0usize;
                for k in 0..SPOTS {
                    let c = Vector2::new(
                        size as f64 / 2.0 + rng.random_range(-0.5..0.5),
                        size as f64 / 2.0 + rng.random_range(-0.5..0.5),
                    );
                    let spot = Observation { marker: 0, pixel: c, true_pixel: c, radius_px: Vector2::new(r, r) };
                    let img = render(size, size, &[spot], &settings, k as u64 + 1000 * (r * 10.0) as u64);
                    let floor = ring_weight_floor(settings.background as u16, noise.round() as u16, threshold);
                    let config = Config { weight_floor: floor, ..Config::new(size as u16, size as u16, threshold) };
                    let mut p = FrameProcessor::<64, 64>::new(config);
                    let mut out = MarkerList::<64>::default();
                    let pixels = img.to_u8();
                    let mut above: &[u8] = &[];
                    for line in pixels.chunks(size) {
                        p.push_line_u8_after(line, above, &mut out);
                        above = line;
                    }
                    p.finish_frame(&mut out);
                    let Some(m) = out.as_slice().iter().max_by_key(|m| m.area) else { continue };
                    found += 1;
                    let q = |v: u32| f64::from(v) / 65536.0;
                    let errs = [
                        q(m.binary_centre_q16().0) - c.x,
                        q(m.binary_centre_q16().1) - c.y,
                        q(m.grey_centre_q16().0) - c.x,
                        q(m.grey_centre_q16().1) - c.y,
                        q(m.edge_centre_q16().0) - c.x,
                        q(m.edge_centre_q16().1) - c.y,
                        q(m.ring_centre_q16().0) - c.x,
                        q(m.ring_centre_q16().1) - c.y,
                    ];
                    for (s, e) in sums.iter_mut().zip(errs) {
                        *s += e * e;
                    }
                    if noise > 0.0 && k < 40 {
                        crb += crb_variance(size, &spot, &settings, noise * noise + 1.0 / 12.0)[(0, 0)];
                    }
                }
                let rms: Vec<f64> = sums.iter().map(|s| (s / found.max(1) as f64).sqrt()).collect();
                let crb_x = (crb / 40.0).sqrt();
                let (crb_s, ratio, ring_ratio) = if noise > 0.0 {
                    (format!("{crb_x:8.4}"), format!("{:8.2}", rms[2] / crb_x), format!("{:8.2}", rms[6] / crb_x))
                } else {
                    ("       -".into(), "       -".into(), "       -".into())
                };
                println!(
                    "{r:6.1} {noise:6.1} {:>5.0}% | {:8.4} {:8.4} | {:8.4} {:8.4} | {:8.4} {:8.4} | {:8.4} {:8.4} | {crb_s} {ratio} {ring_ratio}{}",
                    frac * 100.0,
                    rms[0],
                    rms[1],
                    rms[2],
                    rms[3],
                    rms[4],
                    rms[5],
                    rms[6],
                    rms[7],
                    if found < SPOTS { format!("  (found {found}/{SPOTS})") } else { String::new() }
                );
            }
        }
    }
}
