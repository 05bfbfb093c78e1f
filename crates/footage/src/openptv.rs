//! OpenPTV's target recognition (`targ_rec.par`) done by the box's detection, so that an
//! OpenPTV project's images give the targets OpenPTV finds in them (its calibration images:
//! the same blobs' centres within 1e-5 px of optv's, `tests/openptv.rs`).

use crate::{DetectOptions, DetectedMarker, Detector, GreyImage, Preprocess, Result, Threshold};
use primas_firmware_core::{CentreMethod, Connectivity, marker_flags};

/// One camera's settings of OpenPTV's `targ_rec.par`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetRecognition {
    /// The grey threshold: OpenPTV's pixel is bright above it.
    pub threshold: u16,
    /// Least and most pixels of a target (`nnmin`, `nnmax`).
    pub pixels: [u32; 2],
    /// Least and most extent across (`nxmin`, `nxmax`) and down (`nymin`, `nymax`), pixels.
    pub width: [u32; 2],
    /// See `width`.
    pub height: [u32; 2],
    /// A target's grey sum must exceed this (`sumg_min`).
    pub sum_grey_min: u64,
}

/// The targets OpenPTV's recognition finds in `image`, in primas' pixels: its high-pass (the
/// image less its mean over 25 × 25 pixels, pyptv's `dim_lp` 12), pixels above the threshold
/// (at or above threshold + 1 here), 4-connected, weighted by their grey above the threshold
/// (the ring centre with its floor there), within the size limits, none touching the border.
///
/// # Errors
/// A threshold above the image's depth, or an image the firmware cannot take.
pub fn recognise_targets(image: &GreyImage, settings: &TargetRecognition) -> Result<Vec<DetectedMarker>> {
    let high = Preprocess { highpass: Some(12), ..Preprocess::default() }.apply(image);
    let mut detector = Detector::new(DetectOptions {
        threshold: Threshold::Fixed(settings.threshold.saturating_add(1)),
        // Weights g − t over the pixels above OpenPTV's threshold t: the ring centre with its
        // floor at t (the ring's own pixels, all at or below t, weigh nothing).
        method: CentreMethod::Ring,
        floor: Some(settings.threshold),
        connectivity: Connectivity::Four,
        min_area: settings.pixels[0],
        max_area: Some(settings.pixels[1]),
        ..DetectOptions::default()
    })?;
    let found = detector.detect(&high)?;
    let within = |v: u16, [lo, hi]: [u32; 2]| (lo..=hi).contains(&u32::from(v));
    Ok(found
        .markers
        .into_iter()
        .filter(|m| {
            within(m.max_x - m.min_x + 1, settings.width)
                && within(m.max_y - m.min_y + 1, settings.height)
                && m.sum_grey > settings.sum_grey_min
                && m.flags & marker_flags::BORDER == 0
        })
        .collect())
}
