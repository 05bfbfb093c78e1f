//! Marker detection on whole images with the firmware core's own code: each line goes
//! through [`FrameProcessor`] exactly as the box pushes it (with the line above, for the ring
//! centre), and each marker's centre is the camera method's ([`CentreMethod::centre_q16`]),
//! the numbers the box would send before its 15-bit wire scaling. Then the filters real
//! footage needs: area, elongation (from the second moments the firmware computes) and
//! saturation.

use primas_firmware_core::blob::{Q16_ONE, ring_weight_floor};
use primas_firmware_core::{CentreMethod, Config, Connectivity, FrameProcessor, Marker, MarkerSink, marker_flags};
use serde::Serialize;

use crate::grey::{GreyImage, Pixels};
use crate::{FootageError, Result};

/// Capacities of the host's detector: enough for any image the firmware supports (a
/// 4096-pixel line has at most 2048 runs) and for PTV frames of thousands of particles.
pub type HostProcessor = FrameProcessor<2048, 4096>;

/// How a camera's threshold is set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Threshold {
    /// This grey level (a pixel is bright at or above it).
    Fixed(u16),
    /// From each image: the background (the median) plus `k` robust noise levels (1.4826 ×
    /// the median absolute deviation), and at least [`AUTO_MIN_LIFT`] of full scale above
    /// the background, so a noise-free image still has a threshold between dark and bright.
    Auto {
        /// Robust noise levels above the background.
        k: f64,
    },
}

/// The default `k` of [`Threshold::Auto`].
pub const AUTO_K: f64 = 6.0;
/// The least lift of an automatic threshold over the background, as a share of full scale
/// (255 or 65535).
pub const AUTO_MIN_LIFT: f64 = 0.03;

impl std::str::FromStr for Threshold {
    type Err = String;
    /// `60`, `auto` or `auto:K`.
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let s = s.trim();
        if s == "auto" {
            return Ok(Threshold::Auto { k: AUTO_K });
        }
        if let Some(k) = s.strip_prefix("auto:") {
            return match k.parse::<f64>() {
                Ok(k) if k.is_finite() && k > 0.0 => Ok(Threshold::Auto { k }),
                _ => Err(format!("{s:?}: auto:K needs a positive number of noise levels K")),
            };
        }
        s.parse::<u16>()
            .map(Threshold::Fixed)
            .map_err(|_| format!("{s:?} is not a threshold (a grey level 0..=65535, `auto` or `auto:K`)"))
    }
}

/// What happens to markers with a saturated pixel (their grey centre is biased where the
/// spot's top is clipped).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Saturated {
    /// Kept, with the firmware's saturated flag.
    #[default]
    Keep,
    /// Left out (counted).
    Drop,
}

/// Detection settings of one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectOptions {
    /// The grey threshold, fixed or read from each image.
    pub threshold: Threshold,
    /// Which centre the firmware computes.
    pub method: CentreMethod,
    /// Which neighbouring pixels join one marker.
    pub connectivity: Connectivity,
    /// The ring centre's weight floor; `None`: from each image's background and noise
    /// ([`ring_weight_floor`]).
    pub floor: Option<u16>,
    /// Markers of fewer pixels are left out.
    pub min_area: u32,
    /// Markers of more pixels are left out.
    pub max_area: Option<u32>,
    /// Markers longer than this many times their width (the ratio of the axes of their
    /// second-moment ellipse) are left out: streaks, edges, merged markers.
    pub max_aspect: Option<f64>,
    /// Whether markers with saturated pixels are kept.
    pub saturated: Saturated,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            threshold: Threshold::Auto { k: AUTO_K },
            method: CentreMethod::Ring,
            connectivity: Connectivity::Eight,
            floor: None,
            min_area: 1,
            max_area: None,
            max_aspect: None,
            saturated: Saturated::Keep,
        }
    }
}

/// One detected marker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectedMarker {
    /// The centre in Q16 pixels, as the firmware computed it.
    pub x_q16: u32,
    /// See `x_q16`.
    pub y_q16: u32,
    /// Bright pixels.
    pub area: u32,
    /// [`marker_flags`].
    pub flags: u8,
    /// Axis ratio of the marker's second-moment ellipse (1 for a disc).
    pub aspect: f64,
    /// Σ grey over the marker's pixels (as OpenPTV's `sum_grey`), when the method had grey
    /// values; 0 for the binary centre.
    pub sum_grey: u64,
    /// Bounding box: left column.
    pub min_x: u16,
    /// Top line.
    pub min_y: u16,
    /// Right column.
    pub max_x: u16,
    /// Bottom line.
    pub max_y: u16,
}

impl DetectedMarker {
    /// The centre's x, pixels.
    pub fn x(&self) -> f64 {
        f64::from(self.x_q16) / f64::from(Q16_ONE)
    }
    /// The centre's y, pixels.
    pub fn y(&self) -> f64 {
        f64::from(self.y_q16) / f64::from(Q16_ONE)
    }
}

/// Markers left out by the filters, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Rejected {
    /// Outside `min_area`..`max_area`.
    pub area: u64,
    /// Longer than `max_aspect`.
    pub aspect: u64,
    /// Saturated, with `--saturated drop`.
    pub saturated: u64,
}

impl Rejected {
    /// All markers left out.
    pub fn total(&self) -> u64 {
        self.area + self.aspect + self.saturated
    }
    /// Adds another count to this one.
    pub fn add(&mut self, o: &Rejected) {
        self.area += o.area;
        self.aspect += o.aspect;
        self.saturated += o.saturated;
    }
}

/// One image's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Detected {
    /// The markers kept, in the order the firmware finished them.
    pub markers: Vec<DetectedMarker>,
    /// The firmware's frame flags (capacity overflows).
    pub status: u8,
    /// The threshold used (chosen, for `auto`).
    pub threshold: u16,
    /// The ring centre's weight floor used.
    pub floor: u16,
    /// What the filters left out.
    pub rejected: Rejected,
}

/// Collects the firmware's finished markers.
struct Collect {
    method: CentreMethod,
    markers: Vec<DetectedMarker>,
}

impl MarkerSink for Collect {
    fn push_marker(&mut self, m: &Marker) -> bool {
        let (x_q16, y_q16) = self.method.centre_q16(m);
        let mm = m.second_moments_q8();
        // The binary image's moments, each pixel a unit square (+1/12 px² per axis).
        let (a, b, c) = (
            f64::from(mm.mu20_q8) / 256.0 + 1.0 / 12.0,
            f64::from(mm.mu02_q8) / 256.0 + 1.0 / 12.0,
            f64::from(mm.mu11_q8) / 256.0,
        );
        let (mean, diff) = (f64::midpoint(a, b), (((a - b) / 2.0).powi(2) + c * c).sqrt());
        let aspect = ((mean + diff) / (mean - diff).max(1e-12)).sqrt();
        // Σ (g − t); the caller adds the threshold back per pixel.
        let sum_grey = m.weight();
        self.markers.push(DetectedMarker {
            x_q16,
            y_q16,
            area: m.area,
            flags: m.flags,
            aspect,
            sum_grey,
            min_x: m.min_x,
            min_y: m.min_y,
            max_x: m.max_x,
            max_y: m.max_y,
        });
        true
    }
}

/// The dark level and noise of an image from a sample of its pixels: see
/// [`background_and_noise_of`].
pub fn background_and_noise(image: &GreyImage) -> (f64, f64) {
    match &image.pixels {
        crate::grey::Pixels::U8(p) => background_and_noise_of(p),
        crate::grey::Pixels::U16(p) => background_and_noise_of(p),
    }
}

/// The dark level and noise of grey values, from a sample of at most 65,536 of them: the
/// median (markers cover a small part of an image) and 1.4826 × the median absolute
/// deviation, both read from the sample's histogram with each grey level spread over its
/// unit bin. Without the spread a camera's whole grey levels give a whole-level MAD: noise
/// of 2 levels reads as 1.48, and a threshold 6 noise levels up lets noise spots through.
pub fn background_and_noise_of<T: Copy + Into<u32>>(pixels: &[T]) -> (f64, f64) {
    let step = (pixels.len() / 65_536).max(1);
    let top = pixels.iter().step_by(step).map(|&p| p.into()).max();
    let Some(top) = top else { return (0.0, 0.0) };
    let mut histogram = vec![0u32; top as usize + 1];
    for &p in pixels.iter().step_by(step) {
        histogram[p.into() as usize] += 1;
    }
    // below[v]: samples under grey level v; level v spreads uniformly over [v − ½, v + ½).
    let mut below = Vec::with_capacity(histogram.len() + 1);
    let mut sum = 0u64;
    below.push(0u64);
    for &h in &histogram {
        sum += u64::from(h);
        below.push(sum);
    }
    let n = sum as f64;
    let share_below = |x: f64| -> f64 {
        let bin = (x + 0.5).floor();
        if bin < 0.0 {
            return 0.0;
        }
        if bin > f64::from(top) {
            return n;
        }
        let b = bin as usize;
        below[b] as f64 + (x - (bin - 0.5)) * f64::from(histogram[b])
    };
    let half = n / 2.0;
    let b = below.partition_point(|&c| (c as f64) < half).saturating_sub(1).min(top as usize);
    let median = b as f64 - 0.5 + (half - below[b] as f64) / f64::from(histogram[b].max(1));
    // The MAD: the half-width around the median that holds half the samples (bisection).
    let (mut lo, mut hi) = (0.0f64, f64::from(top) + 1.0);
    for _ in 0..60 {
        let d = f64::midpoint(lo, hi);
        if share_below(median + d) - share_below(median - d) >= half {
            hi = d;
        } else {
            lo = d;
        }
    }
    (median, 1.4826 * hi)
}

/// The threshold `auto:k` picks for an image.
pub fn auto_threshold(image: &GreyImage, k: f64) -> u16 {
    threshold_from(image, background_and_noise(image), k)
}

fn threshold_from(image: &GreyImage, (background, noise): (f64, f64), k: f64) -> u16 {
    let full = f64::from(image.max_value());
    let t = background + (k * noise).max(AUTO_MIN_LIFT * full);
    t.round().clamp(1.0, full) as u16
}

/// The box's detection on whole images, for one camera (its processor is kept between
/// images: its marker pool is large and costly to build).
pub struct Detector {
    options: DetectOptions,
    processor: Option<Box<HostProcessor>>,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector").field("options", &self.options).finish_non_exhaustive()
    }
}

impl Detector {
    /// A detector with `options`; an error names an option that cannot be used.
    pub fn new(options: DetectOptions) -> Result<Self> {
        if let Some(a) = options.max_aspect
            && !(a.is_finite() && a >= 1.0)
        {
            return Err(FootageError::Options(format!("max aspect {a}: must be a number >= 1")));
        }
        if let Some(m) = options.max_area
            && m < options.min_area
        {
            return Err(FootageError::Options(format!(
                "max area {m} is below min area {}: no marker could pass",
                options.min_area
            )));
        }
        if options.floor.is_some() && options.method != CentreMethod::Ring {
            return Err(FootageError::Options("a weight floor is for the ring centre only (method ring)".into()));
        }
        Ok(Detector { options, processor: None })
    }

    /// The options it detects with.
    pub fn options(&self) -> &DetectOptions {
        &self.options
    }

    /// The threshold for `image`: fixed or chosen from it; a fixed one above the image's
    /// depth is an error.
    pub fn threshold_for(&self, image: &GreyImage) -> Result<u16> {
        self.threshold_with(image, &mut None)
    }

    /// [`Self::threshold_for`], reading the image's dark level and noise at most once into
    /// `levels` (the ring's floor wants them too).
    fn threshold_with(&self, image: &GreyImage, levels: &mut Option<(f64, f64)>) -> Result<u16> {
        match self.options.threshold {
            Threshold::Fixed(t) => {
                if t > image.max_value() {
                    return Err(FootageError::Options(format!(
                        "threshold {t} is above {}, the largest value of {}-bit images",
                        image.max_value(),
                        image.bits()
                    )));
                }
                Ok(t)
            }
            Threshold::Auto { k } => {
                Ok(threshold_from(image, *levels.get_or_insert_with(|| background_and_noise(image)), k))
            }
        }
    }

    /// Detects the markers of one image.
    pub fn detect(&mut self, image: &GreyImage) -> Result<Detected> {
        let (w, h) = (image.width, image.height);
        let max_side = usize::from(primas_firmware_core::blob::MAX_SIDE);
        if w == 0 || h == 0 || w > max_side || h > max_side {
            return Err(FootageError::Options(format!(
                "a {w} x {h} image is outside the firmware's 1..={max_side} pixels per side"
            )));
        }
        let mut levels = None;
        let threshold = self.threshold_with(image, &mut levels)?;
        let floor = match (self.options.method, self.options.floor) {
            (CentreMethod::Ring, Some(f)) => f.min(threshold),
            (CentreMethod::Ring, None) => {
                let (background, noise) = levels.unwrap_or_else(|| background_and_noise(image));
                ring_weight_floor(background.round() as u16, noise.round() as u16, threshold)
            }
            _ => threshold,
        };
        let config = Config {
            width: w as u16,
            height: h as u16,
            threshold,
            saturation: image.max_value(),
            connectivity: self.options.connectivity,
            weight_floor: floor,
        };
        let mut processor = match self.processor.take() {
            Some(mut p)
                if *p.config()
                    == Config { threshold: p.config().threshold, weight_floor: p.config().weight_floor, ..config } =>
            {
                p.set_threshold(threshold);
                p.set_weight_floor(floor);
                p
            }
            _ => Box::new(HostProcessor::new(config)),
        };
        let mut sink = Collect { method: self.options.method, markers: Vec::new() };
        match &image.pixels {
            Pixels::U8(p) => {
                let mut above: &[u8] = &[];
                for line in p.chunks(w) {
                    processor.push_line_u8_after(line, above, &mut sink);
                    above = line;
                }
            }
            Pixels::U16(p) => {
                let mut above: &[u16] = &[];
                for line in p.chunks(w) {
                    processor.push_line_u16_after(line, above, &mut sink);
                    above = line;
                }
            }
        }
        let status = processor.finish_frame(&mut sink);
        self.processor = Some(processor);
        let mut rejected = Rejected::default();
        let o = self.options;
        let markers = sink
            .markers
            .into_iter()
            .map(|mut m| {
                m.sum_grey += u64::from(m.area) * u64::from(threshold);
                m
            })
            .filter(|m| {
                if m.area < o.min_area || o.max_area.is_some_and(|a| m.area > a) {
                    rejected.area += 1;
                    false
                } else if o.max_aspect.is_some_and(|a| m.aspect > a) {
                    rejected.aspect += 1;
                    false
                } else if o.saturated == Saturated::Drop && m.flags & marker_flags::SATURATED != 0 {
                    rejected.saturated += 1;
                    false
                } else {
                    true
                }
            })
            .collect();
        Ok(Detected { markers, status, threshold, floor, rejected })
    }
}
