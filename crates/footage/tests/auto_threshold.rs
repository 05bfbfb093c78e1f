//! The automatic threshold on rendered frames of known noise: the dark level and the noise
//! are read right from whole grey levels (where a plain median absolute deviation reads
//! noise of 2 levels as 1.48), so `auto` finds the markers and no noise spots.

use primas_footage::detect::{background_and_noise, background_and_noise_of};
use primas_footage::{DetectOptions, Detector, GreyImage};
use primas_sim::render::{RenderSettings, render, scattered_spots};

fn frame(noise: f64, background: f64, seed: u64) -> GreyImage {
    let (w, h) = (1280, 1024);
    let spots = scattered_spots(w, h, 30, 2.0..6.0, 1.0, seed);
    let settings = RenderSettings { noise_grey: noise, background, ..RenderSettings::default() };
    let image = render(w, h, &spots, &settings, seed);
    GreyImage::from_u8(w, h, image.pixels.iter().map(|&p| p as u8).collect()).unwrap()
}

#[test]
fn noise_and_dark_level_from_whole_grey_levels() {
    for (noise, background) in [(0.7, 8.0), (1.0, 10.0), (2.0, 10.0), (3.5, 20.0), (6.0, 30.0)] {
        let (b, n) = background_and_noise(&frame(noise, background, 3));
        // Spreading each level over its bin undoes most of the rounding: the sensor's own noise.
        let expected = noise;
        assert!((b - background).abs() < 0.15, "noise {noise}: dark level {b}, rendered {background}");
        assert!((n / expected - 1.0).abs() < 0.12, "noise {noise}: read {n:.3}, expected {expected:.3}");
    }
    // 16-bit: the same image × 257 reads 257 × as much.
    let image = frame(2.0, 10.0, 4);
    let (b8, n8) = background_and_noise(&image);
    let wide: Vec<u16> = image.to_u16().iter().map(|&p| p * 257).collect();
    let (b16, n16) = background_and_noise_of(&wide);
    assert!((b16 / 257.0 - b8).abs() < 0.6 && (n16 / 257.0 / n8 - 1.0).abs() < 0.4, "{b16} {n16} vs {b8} {n8}");
    // Degenerate input: nothing, or one grey level.
    assert_eq!(background_and_noise_of::<u8>(&[]), (0.0, 0.0));
    let (b, n) = background_and_noise_of(&[7u8; 1000]);
    assert!((b - 7.0).abs() < 1e-9 && n < 0.5, "{b} {n}");
}

#[test]
fn auto_threshold_finds_every_marker_and_no_noise() {
    for noise in [1.0, 2.0, 4.0] {
        let mut detector = Detector::new(DetectOptions::default()).unwrap();
        for seed in 0..5 {
            let found = detector.detect(&frame(noise, 10.0, seed)).unwrap();
            assert_eq!(found.markers.len(), 30, "noise {noise}, frame {seed}: threshold {}", found.threshold);
        }
    }
}
