//! Streaming run merging and marker centres (paper eq. 1).
//!
//! Runs on consecutive lines that touch belong to one marker image. Only the previous line's
//! runs are kept; open marker images live in a fixed pool with union–find, so U, W and
//! spiral shapes merge correctly. A marker image is finished as soon as a line arrives that
//! does not continue it; it keeps its exact sums, and a centre or moment is divided out of
//! them when asked ([`Marker::binary_centre_q16`] and the rest), so the box divides out only
//! the centre it sends.
//!
//! # Fixed-point formats and why nothing overflows
//!
//! Sizes are bounded by the largest supported image, [`MAX_SIDE`]² = 4096 × 4096 = 2²⁴
//! pixels of at most 16 bits. With `A ≤ 2²⁴` (area), `x, y < 2¹²`, `w = g − t < 2¹⁶`:
//!
//! | accumulator | bound | type |
//! |---|---|---|
//! | `area = Σ dx` | 2²⁴ | u32 |
//! | `sum_2x = Σ (start + end − 1)·dx` (twice the first moment) | 2¹³ · 2²⁴ = 2³⁷ | u64 |
//! | `sum_y = Σ y·dx` | 2³⁶ | u64 |
//! | `sum_xx12 = 12·Σ x²` over pixels, `sum_yy = Σ y²·dx` | 12 · 2⁴⁸ < 2⁵² | u64 |
//! | `sum_2xy = Σ y·(start + end − 1)·dx` | 2⁴⁹ | u64 |
//! | `weight = Σ w` | 2⁴⁰ | u64 |
//! | `weight_x = Σ w·x`, `weight_y = Σ w·y` | 2⁵² | u64 |
//! | `edge_len = Σ L` (Q8) | 2²⁴ · 2⁸ = 2³² | i64 |
//! | `edge_2x = Σ (lead + trail)·L` (Q16), `edge_y = Σ y·L` (Q8) | 2²¹ · 2³² = 2⁵³ | i64 |
//! | `ring_w = Σ (g − floor)` over marker and ring (each pixel once) | 2²⁴ · 2¹⁶ = 2⁴⁰ | u64 |
//! | `ring_wx`, `ring_wy` | 2⁵² | u64 |
//!
//! Every bound is below 2⁶³. Centres are divided out with the remainder trick of
//! [`div_q16`], so the shifted numerator never exceeds 2⁶⁴; central moments use 128-bit
//! products where 32-bit operands do not suffice. The test `accumulators_hold_at_4096_squared_16_bit`
//! checks the worst case (a saturated 4096 × 4096 frame, threshold 0) against exact
//! 128-bit arithmetic.
//!
//! Centres are in "Q16" pixels (value · 65536) in OpenCV's convention: the centre of the
//! pixel in row r, column c is (c, r).

use crate::scan::{EdgeEvent, Run, RunSink};

/// The largest supported image side, pixels.
pub const MAX_SIDE: u16 = 4096;
/// One pixel in Q16.
pub const Q16_ONE: u32 = 1 << 16;

/// Which pixels touch: 8-connectivity (diagonal neighbours join) or 4-connectivity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Connectivity {
    #[default]
    /// Diagonal neighbours join (the default).
    Eight,
    /// Only horizontal and vertical neighbours join (as OpenPTV's targets).
    Four,
}

/// Settings of a [`FrameProcessor`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Config {
    /// Image width, pixels.
    pub width: u16,
    /// Image height, lines.
    pub height: u16,
    /// A pixel is bright when its grey value is at or above this.
    pub threshold: u16,
    /// Grey value at which a pixel counts as saturated (255 for 8-bit).
    pub saturation: u16,
    /// Which neighbouring pixels join one marker image.
    pub connectivity: Connectivity,
    /// The ring centre's weights are `g − weight_floor` (at least 0) over the marker's pixels
    /// and the dark pixels around them (8-neighbours). Set it a few noise levels above the
    /// background; at or above `threshold` (the default) the ring adds nothing and the ring
    /// centre is the grey centre. Only lines pushed with the line above them
    /// ([`FrameProcessor::push_line_u8_after`]) have a ring.
    pub weight_floor: u16,
}

impl Config {
    /// An 8-bit camera of the given size.
    pub fn new(width: u16, height: u16, threshold: u16) -> Self {
        Config { width, height, threshold, saturation: 255, connectivity: Connectivity::Eight, weight_floor: threshold }
    }
}

/// The ring centre's weight floor for a camera whose dark level is `background` with a
/// noise of `noise` grey levels (standard deviation): five noise levels or a fifth of the
/// way to the threshold above the background, whichever is more, and at most the
/// threshold. Chosen by comparing floors 5–20 grey levels above the background on the
/// sim's spots (noise 2–4, blur 0.5 and 1 px): lower floors let noise in, higher ones cut
/// blurred edges off again. `cargo bench -p primas-firmware-core --bench centroid_accuracy`
/// measures the result against the Cramér–Rao bound.
pub fn ring_weight_floor(background: u16, noise: u16, threshold: u16) -> u16 {
    let lift = noise.saturating_mul(5).max(threshold.saturating_sub(background) / 5);
    background.saturating_add(lift).min(threshold)
}

/// Marker flags.
pub mod marker_flags {
    /// The marker image touches the image border (its centre is biased).
    pub const BORDER: u8 = 1 << 0;
    /// A pixel reached the saturation level (the grey centre is biased).
    pub const SATURATED: u8 = 1 << 1;
    /// Two separately started branches joined (U/W shapes, or touching markers).
    pub const MERGED: u8 = 1 << 2;
    /// Some of its runs were lost to a capacity limit: its centre is not trustworthy.
    pub const INCOMPLETE: u8 = 1 << 3;
}

/// Frame status flags: which capacity was exceeded. The output stays well-formed.
pub mod frame_flags {
    /// A line had more runs than the run buffer holds; the extra runs were dropped.
    pub const RUN_OVERFLOW: u8 = 1 << 0;
    /// More marker images were open at once than the pool holds.
    pub const OPEN_OVERFLOW: u8 = 1 << 1;
    /// More markers finished than the output holds; the extra ones were dropped.
    pub const MARKER_OVERFLOW: u8 = 1 << 2;
    /// A line was longer than the configured width, or more lines than the height arrived.
    pub const GEOMETRY: u8 = 1 << 3;
}

/// A finished marker image: area, bounding box and flags, and the exact sums its centres and
/// moments are divided out of when asked. The box sends one centre per marker, so it divides
/// out two quotients per marker, not the sixteen of every centre and moment.
///
/// Centres are Q16 pixels ([`Q16_ONE`]) in OpenCV's convention.
#[derive(Clone, Copy, Default)]
pub struct Marker {
    /// Number of bright pixels.
    pub area: u32,
    /// Bounding box, inclusive pixel indices.
    /// Left column.
    pub min_x: u16,
    /// Top line.
    pub min_y: u16,
    /// Right column.
    pub max_x: u16,
    /// Bottom line.
    pub max_y: u16,
    /// [`marker_flags`].
    pub flags: u8,
    /// Which of `grey` and `ring` hold sums ([`HAS_GREY`], [`HAS_RING`]); the others are
    /// stale and read as zero. A marker slot is reused without clearing them, so a
    /// comparator's marker costs no stores for sums it never has.
    has: u8,
    // The sums, bounds in the module documentation.
    binary: BinarySums,
    grey: GreySums,
    ring: RingSums,
}

/// [`Marker::has`]: the grey and edge sums hold values.
const HAS_GREY: u8 = 1;
/// [`Marker::has`]: the ring sums hold values.
const HAS_RING: u8 = 2;

/// The ring centre's sums: `Σ (g − floor)` and its `x`, `y` moments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct RingSums {
    w: u64,
    wx: u64,
    wy: u64,
}

impl PartialEq for Marker {
    /// Equal markers have equal extents, flags and sums; stale sums (a slot reused without clearing them) are
    /// not compared.
    fn eq(&self, other: &Self) -> bool {
        (self.area, self.min_x, self.min_y, self.max_x, self.max_y, self.flags)
            == (other.area, other.min_x, other.min_y, other.max_x, other.max_y, other.flags)
            && self.binary == other.binary
            && self.grey_sums() == other.grey_sums()
            && self.ring_sums() == other.ring_sums()
    }
}

impl Eq for Marker {}

impl core::fmt::Debug for Marker {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Marker")
            .field("area", &self.area)
            .field("min_x", &self.min_x)
            .field("min_y", &self.min_y)
            .field("max_x", &self.max_x)
            .field("max_y", &self.max_y)
            .field("flags", &self.flags)
            .field("has", &self.has)
            .field("binary", &self.binary)
            .field("grey", &self.grey_sums())
            .field("ring", &self.ring_sums())
            .finish()
    }
}

/// Central second moments of a marker's binary image, px² in Q8.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SecondMoments {
    /// Σ (x − x̄)² / area, px², Q8.
    pub mu20_q8: u32,
    /// Σ (y − ȳ)² / area, px², Q8.
    pub mu02_q8: u32,
    /// Σ (x − x̄)(y − ȳ) / area, px², Q8.
    pub mu11_q8: i32,
}

impl Marker {
    /// The grey and edge sums (zero when no run had grey values).
    fn grey_sums(&self) -> GreySums {
        if self.has & HAS_GREY != 0 { self.grey } else { GreySums::default() }
    }

    /// The ring sums (zero without a ring).
    fn ring_sums(&self) -> RingSums {
        if self.has & HAS_RING != 0 { self.ring } else { RingSums::default() }
    }

    /// Paper eq. 1: the centre of gravity of the binary image from run lengths.
    pub fn binary_centre_q16(&self) -> (u32, u32) {
        let area = u64::from(self.area).max(1);
        (div_q16(self.binary.sum_2x, 2 * area), div_q16(self.binary.sum_y, area))
    }

    /// Grey-level weighted centre (weights = grey − threshold); eq. 1's centre when the
    /// weights sum to zero (no grey values, or all at the threshold).
    pub fn grey_centre_q16(&self) -> (u32, u32) {
        let g = self.grey_sums();
        if g.weight == 0 {
            return self.binary_centre_q16();
        }
        (div_q16(g.weight_x, g.weight), div_q16(g.weight_y, g.weight))
    }

    /// Centre of gravity with each run's edges at their interpolated threshold crossings;
    /// eq. 1's centre when some run came without grey values.
    pub fn edge_centre_q16(&self) -> (u32, u32) {
        let g = self.grey_sums();
        // Some run had no grey values (its edges are missing): eq. 1's centre.
        if g.edge_len <= 0 || g.area != self.area {
            return self.binary_centre_q16();
        }
        // edge_2x = Σ 2c·L in Q16, edge_len = Σ L in Q8: x = edge_2x / (2·256·len) px, so
        // x_q16 = edge_2x·2⁷ / len.
        let len = g.edge_len as u64;
        let positive = |v: i64| u64::try_from(v).unwrap_or(0);
        (div_shifted(positive(g.edge_2x), len, 7), div_q16(positive(g.edge_y), len))
    }

    /// Grey-weighted centre over the marker and its one-pixel ring of dark neighbours,
    /// weights `g − weight_floor` ([`Config::weight_floor`]): the threshold no longer cuts the
    /// edge pixels off, so sharp spots are not pixel-locked. The grey centre without a ring.
    pub fn ring_centre_q16(&self) -> (u32, u32) {
        let r = self.ring_sums();
        if r.w == 0 {
            return self.grey_centre_q16();
        }
        (div_q16(r.wx, r.w), div_q16(r.wy, r.w))
    }

    /// Central second moments of the binary image (a roundness measure: equal `mu20`,
    /// `mu02` and `mu11 = 0` for a disc).
    pub fn second_moments_q8(&self) -> SecondMoments {
        // 12A²·mu20 = A·(12Σx²) − 3·(2Σx)², 4A²·mu02 = 4A·Σy² − (2Σy)²,
        // 4A²·mu11 = 2A·(2Σxy) − (2Σx)(2Σy); each to px² in Q8.
        let (a, sum_2x, sum_y) = (u64::from(self.area).max(1), self.binary.sum_2x, self.binary.sum_y);
        let mu20 = central_q8((a, self.binary.sum_xx12), (3 * sum_2x, sum_2x), 12 * a * a);
        let mu02 = central_q8((4 * a, self.binary.sum_yy), (4 * sum_y, sum_y), 4 * a * a);
        let mu11 = central_q8((2 * a, self.binary.sum_2xy), (2 * sum_2x, sum_y), 4 * a * a);
        SecondMoments {
            mu20_q8: u32::try_from(mu20.max(0)).unwrap_or(u32::MAX),
            mu02_q8: u32::try_from(mu02.max(0)).unwrap_or(u32::MAX),
            mu11_q8: i32::try_from(mu11).unwrap_or(if mu11 < 0 { i32::MIN } else { i32::MAX }),
        }
    }

    /// `Σ (g − t)` over the marker's pixels.
    pub fn weight(&self) -> u64 {
        self.grey_sums().weight
    }

    /// `Σ (g − weight_floor)` over the marker and its ring (0 without a ring).
    pub fn ring_weight(&self) -> u64 {
        self.ring_sums().w
    }
}

/// Where finished markers go.
pub trait MarkerSink {
    /// Takes one marker; `false` when full (the marker is dropped and the frame flagged).
    fn push_marker(&mut self, marker: &Marker) -> bool;
}

/// A fixed-capacity marker list: the firmware's per-frame output buffer.
#[derive(Clone, Debug)]
pub struct MarkerList<const N: usize> {
    markers: [Marker; N],
    len: usize,
}

impl<const N: usize> Default for MarkerList<N> {
    fn default() -> Self {
        MarkerList { markers: [Marker::default(); N], len: 0 }
    }
}

impl<const N: usize> MarkerList<N> {
    /// The markers of the frame so far, in the order they were finished.
    pub fn as_slice(&self) -> &[Marker] {
        self.markers.get(..self.len).unwrap_or(&[])
    }

    /// Forgets every marker (the next frame's start).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// How many markers are held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no marker is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl<const N: usize> MarkerSink for MarkerList<N> {
    fn push_marker(&mut self, marker: &Marker) -> bool {
        match self.markers.get_mut(self.len) {
            Some(slot) => {
                *slot = *marker;
                self.len += 1;
                true
            }
            None => false,
        }
    }
}

/// One open marker image: the marker it will be, and the bookkeeping of the merging. Its
/// last line is `marker.max_y` (runs arrive in line order).
#[derive(Clone, Copy, Debug, Default)]
struct Blob {
    marker: Marker,
    in_use: bool,
}

/// `a·b` exactly: one widening multiply on 32-bit targets, where a 64 × 64-bit product costs
/// three or four.
fn wide(a: u32, b: u32) -> u64 {
    u64::from(a) * u64::from(b)
}

impl Marker {
    /// The marker image of pixels `start..end` of line `y` alone, without grey values (its
    /// extent and binary sums are the run's; `Blob::start` and `Blob::add` take the rest).
    // Inlined into merge_run: the sums stay in registers.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn of_run(start: u16, end: u16, y: u16) -> Marker {
        Marker {
            // Runs are never empty here (merge_run's callers drop empty ones): end ≥ 1.
            area: u32::from(end.wrapping_sub(start)),
            min_x: start,
            min_y: y,
            max_x: end.wrapping_sub(1),
            max_y: y,
            binary: BinarySums::of_run(start, end, y.into()),
            ..Marker::default()
        }
    }
}

/// The sums of eq. 1 and the second moments of a marker, or one run's contributions to them.
// The names are the module documentation's (its table of bounds).
#[allow(clippy::struct_field_names)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct BinarySums {
    sum_2x: u64,
    sum_y: u64,
    sum_xx12: u64,
    sum_yy: u64,
    sum_2xy: u64,
}

impl BinarySums {
    /// One run's contributions (paper eq. 1 sums and the second moments' ones). With every
    /// coordinate below [`MAX_SIDE`] = 2¹², each product is formed in 32 bits or by one
    /// widening multiply (bounds in the comments).
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn of_run(start: u16, end: u16, y: u32) -> Self {
        // Runs are never empty here (merge_run's callers drop empty ones): end ≥ 1.
        let dx = u32::from(end.wrapping_sub(start)); // ≤ 2¹²
        let two_centre = (u32::from(start) + u32::from(end)).wrapping_sub(1); // < 2¹³
        BinarySums {
            sum_2x: u64::from(two_centre * dx), // < 2²⁵
            sum_y: u64::from(y * dx),           // < 2²⁴ (y < 2¹²)
            // 12·Σ x² = dx·(3·(2c)² + dx² − 1) over the run (its mean x is c): the factor
            // 12 keeps it integral, and 3·(2c)² + dx² < 2²⁹.
            sum_xx12: wide(3 * two_centre * two_centre + dx * dx - 1, dx),
            sum_yy: wide(y * y, dx),
            sum_2xy: wide(y * dx, two_centre),
        }
    }

    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn add(&mut self, o: &BinarySums) {
        self.sum_2x += o.sum_2x;
        self.sum_y += o.sum_y;
        self.sum_xx12 += o.sum_xx12;
        self.sum_yy += o.sum_yy;
        self.sum_2xy += o.sum_2xy;
    }
}

/// The grey and edge sums of a marker, or one run's contributions to them (runs with grey
/// values only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct GreySums {
    /// Pixels of the runs with grey values (all of the marker's, or its edge sums are not
    /// whole).
    area: u32,
    weight: u64,
    weight_x: u64,
    weight_y: u64,
    edge_len: i64,
    edge_2x: i64,
    edge_y: i64,
}

impl GreySums {
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn add(&mut self, o: &GreySums) {
        self.area += o.area;
        self.weight += o.weight;
        self.weight_x += o.weight_x;
        self.weight_y += o.weight_y;
        self.edge_len += o.edge_len;
        self.edge_2x += o.edge_2x;
        self.edge_y += o.edge_y;
    }

    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn of_run(run: &Run, y: u32) -> Self {
        // Q8 edges ≤ 2²⁰: the products are single widening multiplies too.
        let len = run.trail_q8 - run.lead_q8;
        GreySums {
            area: u32::from(run.len()),
            weight: u64::from(run.weight),
            weight_x: run.weight_x,
            weight_y: wide(y, run.weight),
            edge_len: i64::from(len),
            edge_2x: i64::from(run.lead_q8 + run.trail_q8) * i64::from(len),
            edge_y: i64::from(y) * i64::from(len),
        }
    }
}

impl RingSums {
    fn add(&mut self, o: &RingSums) {
        self.w += o.w;
        self.wx += o.wx;
        self.wy += o.wy;
    }
}

impl Blob {
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn start(&mut self, start: u16, end: u16, y: u16, grey: Option<&Run>) {
        // Field by field, leaving the sums the run does not have stale (`Marker::has`).
        let r = Marker::of_run(start, end, y);
        let m = &mut self.marker;
        (m.area, m.min_x, m.min_y, m.max_x, m.max_y) = (r.area, r.min_x, r.min_y, r.max_x, r.max_y);
        m.binary = r.binary;
        if let Some(run) = grey {
            m.grey = GreySums::of_run(run, y.into());
            (m.flags, m.has) = (if run.saturated { marker_flags::SATURATED } else { 0 }, HAS_GREY);
        } else {
            (m.flags, m.has) = (0, 0);
        }
        self.in_use = true;
    }

    /// Adds pixels `start..end` of line `y`, the current line (so `y` is the new `max_y`),
    /// with the grey values of `grey` if it has them. True for its first run on the line.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn add(&mut self, start: u16, end: u16, y: u16, grey: Option<&Run>) -> bool {
        // The run alone, without its grey sums. Taking the run's fields from one `of_run`
        // compiled ~5 instructions shorter per run on the M7 than forming them here again.
        let r = Marker::of_run(start, end, y);
        let m = &mut self.marker;
        m.area += r.area;
        m.binary.add(&r.binary);
        if let Some(run) = grey {
            let g = GreySums::of_run(run, y.into());
            if m.has & HAS_GREY != 0 {
                m.grey.add(&g);
            } else {
                m.grey = g;
                m.has |= HAS_GREY;
            }
            if run.saturated {
                m.flags |= marker_flags::SATURATED;
            }
        }
        m.min_x = m.min_x.min(r.min_x);
        m.max_x = m.max_x.max(r.max_x);
        let first = m.max_y != y;
        m.max_y = y;
        first
    }

    fn absorb(&mut self, other: &Blob) {
        let (m, o) = (&mut self.marker, &other.marker);
        m.area += o.area;
        m.binary.add(&o.binary);
        let (mut grey, mut ring) = (m.grey_sums(), m.ring_sums());
        grey.add(&o.grey_sums());
        ring.add(&o.ring_sums());
        (m.grey, m.ring) = (grey, ring);
        m.has |= o.has;
        m.min_x = m.min_x.min(o.min_x);
        m.min_y = m.min_y.min(o.min_y);
        m.max_x = m.max_x.max(o.max_x);
        m.max_y = m.max_y.max(o.max_y);
        m.flags |= o.flags | marker_flags::MERGED;
    }

    /// Sets the flags known only at the end (border).
    fn finish(&mut self, config: &Config) {
        let m = &mut self.marker;
        if m.min_x == 0 || m.min_y == 0 || m.max_x + 1 >= config.width || m.max_y + 1 >= config.height {
            m.flags |= marker_flags::BORDER;
        }
    }
}

/// `round(num · 2¹⁶ / den)` without overflow for `num < 2⁶⁴`, `0 < den < 2⁴⁸`; saturates.
pub fn div_q16(num: u64, den: u64) -> u32 {
    div_shifted(num, den, 16)
}

/// `round(num · 2^shift / den)`, `shift ≤ 16`, saturating at `u32::MAX`; 0 when `den = 0`.
/// Ordinary markers take a 32-bit path (hardware division on the targets); large ones the
/// 64-bit remainder path, where the shifted numerator never exceeds 2⁶⁴.
fn div_shifted(num: u64, den: u64, shift: u32) -> u32 {
    if den == 0 {
        return 0;
    }
    // 32 bits suffice when the shifted remainder (< den·2^shift) does.
    if let (Ok(n), Ok(d)) = (u32::try_from(num), u32::try_from(den))
        && d <= u32::MAX >> shift
    {
        let (q, r) = (n / d, n % d);
        let frac = ((r << shift) + d / 2) / d;
        return if q >> (32 - shift) != 0 { u32::MAX } else { (q << shift) + frac };
    }
    let (q, r) = (num / den, num % den);
    let frac = ((r << shift) + den / 2) / den;
    u32::try_from((q << shift) + frac).unwrap_or(u32::MAX)
}

/// `round(256·(a·b − c·d) / den)` for a central moment (halves away from zero), saturating
/// at ±`u32::MAX`. Ordinary markers have 32-bit operands: two widening multiplies and
/// [`div_shifted`]'s 32-bit division; otherwise 128-bit arithmetic. `den > 0`.
fn central_q8(first: (u64, u64), second: (u64, u64), den: u64) -> i64 {
    if let (Ok(a), Ok(b), Ok(c), Ok(d)) =
        (u32::try_from(first.0), u32::try_from(first.1), u32::try_from(second.0), u32::try_from(second.1))
    {
        let (f, s) = (wide(a, b), wide(c, d));
        let (magnitude, negative) = if f >= s { (f - s, false) } else { (s - f, true) };
        // |a·b − c·d| < 2⁶⁴ and den < 2⁵³, so the remainder path of div_shifted holds too.
        let q = i64::from(div_shifted(magnitude, den, 8));
        return if negative { -q } else { q };
    }
    let num = i128::from(first.0) * i128::from(first.1) - i128::from(second.0) * i128::from(second.1);
    let (n256, den, half) = (num * 256, i128::from(den), i128::from(den / 2));
    let q = if n256 >= 0 { (n256 + half) / den } else { (n256 - half) / den };
    i64::try_from(q).unwrap_or(if q < 0 { i64::MIN } else { i64::MAX })
}

/// A run of the previous or current line with the marker image it belongs to.
// Eight bytes, not six: an index into a line's runs is one shift on the targets.
#[derive(Clone, Copy, Debug, Default)]
#[repr(align(8))]
struct LabelledRun {
    start: u16,
    end: u16,
    label: u16,
}

/// Label meaning "this run belongs to no marker image" (it was lost to a full pool).
const NO_LABEL: u16 = u16::MAX;

/// The streaming marker detector for one camera.
///
/// `RUNS`: runs per line held (a line may have at most `width/2` runs); `OPEN`: marker images
/// open at once (`OPEN < 65535`). Feed it a frame line by line
/// ([`FrameProcessor::push_line_u8`] or edge events), then call
/// [`FrameProcessor::finish_frame`]. It never allocates and never panics; when a capacity is
/// exceeded it sets a [`frame_flags`] bit and carries on.
#[derive(Clone, Debug)]
pub struct FrameProcessor<const RUNS: usize, const OPEN: usize> {
    config: Config,
    /// 1 for 8-connectivity (diagonal neighbours touch), 0 for 4.
    slack: u16,
    blobs: [Blob; OPEN],
    parent: [u16; OPEN],
    free: [u16; OPEN],
    free_len: usize,
    /// This line's and the previous line's runs; `cur_slot` says which is which (flipped at
    /// each line end instead of copying).
    lines: [[LabelledRun; RUNS]; 2],
    /// Per line (same slots as `lines`): the column intervals whose pixels the ring has
    /// counted on that line, so that the next line's ring above does not count them again.
    cover: [[(u16, u16); RUNS]; 2],
    cover_len: [usize; 2],
    cur_slot: usize,
    prev_len: usize,
    cur_len: usize,
    /// Slots merged into others on the current line, freed at its end.
    merged: [u16; RUNS],
    merged_len: usize,
    /// Open marker images, and how many of them have a run on the current line: a line end
    /// finishes some only when they differ (no scan of the previous line's runs otherwise).
    open: usize,
    touched: usize,
    /// Index into `prev` of the first run that may still touch the next current run.
    prev_cursor: usize,
    /// End of the current line's last run (0 before the first): edge events must not overlap.
    cur_end: u16,
    line: u16,
    line_open: bool,
    flags: u8,
}

impl<const RUNS: usize, const OPEN: usize> FrameProcessor<RUNS, OPEN> {
    /// A processor for `config`; sides beyond [`MAX_SIDE`] are cut to it (the accumulator
    /// bounds rest on it), so the pixels or events past it are dropped and flagged
    /// [`frame_flags::GEOMETRY`].
    pub fn new(mut config: Config) -> Self {
        config.width = config.width.min(MAX_SIDE);
        config.height = config.height.min(MAX_SIDE);
        let mut p = FrameProcessor {
            config,
            slack: u16::from(config.connectivity == Connectivity::Eight),
            blobs: [Blob::default(); OPEN],
            parent: [0; OPEN],
            free: [0; OPEN],
            free_len: 0,
            lines: [[LabelledRun::default(); RUNS]; 2],
            cover: [[(0, 0); RUNS]; 2],
            cover_len: [0; 2],
            cur_slot: 0,
            prev_len: 0,
            cur_len: 0,
            merged: [0; RUNS],
            merged_len: 0,
            open: 0,
            touched: 0,
            prev_cursor: 0,
            cur_end: 0,
            line: 0,
            line_open: false,
            flags: 0,
        };
        p.reset();
        p
    }

    /// The settings this processor runs with.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Changes the threshold (takes effect at the next frame, as on the box).
    pub fn set_threshold(&mut self, threshold: u16) {
        self.config.threshold = threshold;
    }

    /// Changes the ring centre's weight floor ([`Config::weight_floor`]), between frames.
    pub fn set_weight_floor(&mut self, floor: u16) {
        self.config.weight_floor = floor;
    }

    /// Forgets the current frame and starts afresh.
    pub fn reset(&mut self) {
        for (i, slot) in self.free.iter_mut().enumerate() {
            // Reversed so that slot 0 is handed out first.
            *slot = (OPEN - 1 - i) as u16;
        }
        self.free_len = OPEN.min(usize::from(NO_LABEL));
        for b in &mut self.blobs {
            b.in_use = false;
        }
        self.reset_lines();
    }

    fn reset_lines(&mut self) {
        self.cover_len = [0; 2];
        self.prev_len = 0;
        self.cur_len = 0;
        self.cur_end = 0;
        self.merged_len = 0;
        self.open = 0;
        self.touched = 0;
        self.prev_cursor = 0;
        self.line = 0;
        self.line_open = false;
        self.flags = 0;
    }

    /// The frame status flags so far ([`frame_flags`]).
    pub fn flags(&self) -> u8 {
        self.flags
    }

    /// Processes the next line of 8-bit pixels.
    pub fn push_line_u8(&mut self, pixels: &[u8], sink: &mut impl MarkerSink) {
        self.scan_u8(pixels);
        self.end_line(sink);
    }

    /// Processes the next line of 8-bit pixels given the line above it (empty for the
    /// first line), as [`FrameProcessor::push_line_u8`] plus the ring centre's sums
    /// ([`Config::weight_floor`]).
    pub fn push_line_u8_after(&mut self, pixels: &[u8], above: &[u8], sink: &mut impl MarkerSink) {
        self.scan_u8(pixels);
        self.ring_line(self.line_pixels(pixels), above);
        self.end_line(sink);
    }

    /// Processes the next line of 16-bit pixels.
    pub fn push_line_u16(&mut self, pixels: &[u16], sink: &mut impl MarkerSink) {
        self.scan_u16(pixels);
        self.end_line(sink);
    }

    /// [`FrameProcessor::push_line_u8_after`] for 16-bit pixels.
    pub fn push_line_u16_after(&mut self, pixels: &[u16], above: &[u16], sink: &mut impl MarkerSink) {
        self.scan_u16(pixels);
        self.ring_line(self.line_pixels(pixels), above);
        self.end_line(sink);
    }

    fn scan_u8(&mut self, pixels: &[u8]) {
        self.begin_line(pixels.len());
        let threshold = u8::try_from(self.config.threshold).unwrap_or(u8::MAX);
        let saturation = u8::try_from(self.config.saturation).unwrap_or(u8::MAX);
        if !crate::scan::scan_line_u8(self.line_pixels(pixels), threshold, saturation, self) {
            self.flags |= frame_flags::RUN_OVERFLOW;
        }
    }

    fn scan_u16(&mut self, pixels: &[u16]) {
        self.begin_line(pixels.len());
        let (threshold, saturation) = (self.config.threshold, self.config.saturation);
        if !crate::scan::scan_line_u16(self.line_pixels(pixels), threshold, saturation, self) {
            self.flags |= frame_flags::RUN_OVERFLOW;
        }
    }

    /// The ring centre's sums for the line just scanned (`line`, before [`Self::end_line`]):
    /// every pixel within one pixel of a marker's pixel (its 8-neighbourhood) is counted
    /// once, for the marker whose dilated run reaches it first. (A) this line's pixels
    /// around the runs of this line and the previous one — before a marker the previous
    /// line ended is finished; (B) the previous line's pixels around this line's runs that
    /// (A) did not count there. Markers closer than two pixels share no ring pixel.
    fn ring_line<T: Copy + Into<u32>>(&mut self, line: &[T], above: &[T]) {
        let floor = self.config.weight_floor;
        // Nothing near a marker on either line (most lines): no ring, nothing to cover.
        if (self.cur_len == 0 && self.prev_len == 0)
            || floor >= self.config.threshold
            || self.line >= self.config.height
        {
            return;
        }
        let width = u16::try_from(line.len()).unwrap_or(MAX_SIDE).min(self.config.width);
        let dilated = |r: LabelledRun| (r.start.saturating_sub(1), r.end.saturating_add(1).min(width), r.label);
        let (cur, prev) = (self.cur_slot, self.cur_slot ^ 1);
        let y = self.line;
        // (A): the runs of both lines in order of their dilated starts.
        let (mut i, mut j, mut covered, mut n_cover) = (0, 0, 0u16, 0usize);
        loop {
            let p = (i < self.prev_len).then(|| self.lines.get(prev)?.get(i).copied()).flatten();
            let c = (j < self.cur_len).then(|| self.lines.get(cur)?.get(j).copied()).flatten();
            let run = match (p, c) {
                (Some(p), Some(c)) if p.start <= c.start => {
                    i += 1;
                    p
                }
                (_, Some(c)) => {
                    j += 1;
                    c
                }
                (Some(p), None) => {
                    i += 1;
                    p
                }
                (None, None) => break,
            };
            let (a, b, label) = dilated(run);
            let lo = a.max(covered);
            if lo >= b || label == NO_LABEL {
                continue;
            }
            self.add_ring(label, line, lo, b, y);
            covered = b;
            if n_cover > 0
                && let Some(last) = self.cover.get_mut(cur).and_then(|c| c.get_mut(n_cover - 1))
                && last.1 == lo
            {
                last.1 = b;
            } else if let Some(slot) = self.cover.get_mut(cur).and_then(|c| c.get_mut(n_cover)) {
                *slot = (lo, b);
                n_cover += 1;
            } else {
                self.flags |= frame_flags::RUN_OVERFLOW;
            }
        }
        if let Some(n) = self.cover_len.get_mut(cur) {
            *n = n_cover;
        }
        // (B): above this line's runs, what the previous line's (A) left.
        let Some(y_above) = y.checked_sub(1) else {
            return;
        };
        if above.len() < usize::from(width) {
            return;
        }
        let n_prev_cover = self.cover_len.get(prev).copied().unwrap_or(0);
        let (mut k, mut covered) = (0usize, 0u16);
        for j in 0..self.cur_len {
            let Some(run) = self.lines.get(cur).and_then(|l| l.get(j)).copied() else {
                break;
            };
            let (a, b, label) = dilated(run);
            let mut x = a.max(covered);
            covered = covered.max(b);
            if label == NO_LABEL {
                continue;
            }
            while x < b {
                let gap = self.cover.get(prev).and_then(|c| c.get(k)).copied().filter(|_| k < n_prev_cover);
                match gap {
                    Some((_, end)) if end <= x => k += 1,
                    Some((start, end)) if start <= x => x = end,
                    Some((start, _)) => {
                        let stop = start.min(b);
                        self.add_ring(label, above, x, stop, y_above);
                        x = stop;
                    }
                    None => {
                        self.add_ring(label, above, x, b, y_above);
                        x = b;
                    }
                }
            }
        }
    }

    /// Adds `pixels[lo..hi]` of line `y` to the ring sums of `label`'s marker image.
    fn add_ring<T: Copy + Into<u32>>(&mut self, label: u16, pixels: &[T], lo: u16, hi: u16, y: u16) {
        let floor = u32::from(self.config.weight_floor);
        let (mut w, mut wx) = (0u64, 0u64);
        let first = usize::from(lo);
        for (x, &g) in (first..).zip(pixels.get(first..usize::from(hi)).unwrap_or(&[])) {
            // w < 2¹⁶, x < 2¹²: the per-line sums stay below 2²⁸ and 2⁴⁰.
            let g = g.into().saturating_sub(floor);
            w += u64::from(g);
            wx += wide(g, x as u32);
        }
        let root = self.find(label);
        if let Some(b) = self.blobs.get_mut(usize::from(root)) {
            let m = &mut b.marker;
            let mut ring = m.ring_sums();
            ring.add(&RingSums { w, wx, wy: w * u64::from(y) });
            m.ring = ring;
            m.has |= HAS_RING;
        }
    }

    /// Processes one edge event. Events must come in raster order (line by line, left to
    /// right); out-of-order or out-of-image events are dropped and flagged.
    pub fn push_edge(&mut self, event: &EdgeEvent, sink: &mut impl MarkerSink) {
        let valid = event.line < self.config.height
            && event.leading < event.trailing
            && event.trailing <= self.config.width
            && (event.line > self.line || (event.line == self.line && self.cur_end <= event.leading));
        if !valid {
            self.flags |= frame_flags::GEOMETRY;
            return;
        }
        while self.line < event.line {
            if self.cur_len == 0 && self.prev_len == 0 && self.merged_len == 0 {
                // Nothing open: the dark lines up to the event cost nothing each.
                self.line = event.line;
                self.prev_cursor = 0;
                break;
            }
            self.end_line(sink);
        }
        self.line_open = true;
        // A comparator's run is its extent alone: the merge of it compiles without the grey
        // sums (a fifth fewer instructions per run).
        let merged = match event.grey {
            Some(_) => {
                let run = event.to_run(self.config.threshold);
                self.merge_run(run.start, run.end, Some(&run))
            }
            None => self.merge_run(event.leading, event.trailing, None),
        };
        if !merged {
            self.flags |= frame_flags::RUN_OVERFLOW;
        }
    }

    /// Ends the frame: finishes every open marker image and returns the frame flags.
    /// The processor is ready for the next frame afterwards.
    pub fn finish_frame(&mut self, sink: &mut impl MarkerSink) -> u8 {
        if self.line_open {
            self.end_line(sink);
        }
        // Whatever the last line touched is finished now.
        let mut i = 0;
        while let Some(run) = self.prev_run(i) {
            i += 1;
            self.emit(run.label, sink);
        }
        let flags = self.flags;
        if self.free_len == OPEN.min(usize::from(NO_LABEL)) {
            // Every marker image was finished and its slot returned: only the line state
            // needs clearing (cheap, unlike rebuilding a large pool every frame).
            self.reset_lines();
        } else {
            self.reset();
        }
        flags
    }

    /// The previous line's runs and this line's run buffer (`lines` without a bounds check).
    fn lines(&self) -> (&[LabelledRun; RUNS], &[LabelledRun; RUNS]) {
        let [a, b] = &self.lines;
        if self.cur_slot == 0 { (b, a) } else { (a, b) }
    }

    fn lines_mut(&mut self) -> (&mut [LabelledRun; RUNS], &mut [LabelledRun; RUNS]) {
        let [a, b] = &mut self.lines;
        if self.cur_slot == 0 { (b, a) } else { (a, b) }
    }

    fn prev_runs(&self) -> &[LabelledRun] {
        self.lines().0.get(..self.prev_len).unwrap_or(&[])
    }

    /// Run `i` of the previous line, for loops that change `self` (no slice to re-make).
    fn prev_run(&self, i: usize) -> Option<LabelledRun> {
        if i < self.prev_len { self.lines().0.get(i).copied() } else { None }
    }

    fn begin_line(&mut self, len: usize) {
        if len > usize::from(self.config.width) || self.line >= self.config.height {
            self.flags |= frame_flags::GEOMETRY;
        }
        self.line_open = true;
    }

    fn line_pixels<'a, T>(&self, pixels: &'a [T]) -> &'a [T] {
        if self.line >= self.config.height {
            return &[];
        }
        pixels.get(..usize::from(self.config.width)).unwrap_or(pixels)
    }

    fn find(&mut self, mut label: u16) -> u16 {
        // Path halving; labels are always < OPEN, parents too.
        for _ in 0..OPEN {
            let Some(&p) = self.parent.get(usize::from(label)) else {
                return label;
            };
            if p == label {
                return label;
            }
            let grand = self.parent.get(usize::from(p)).copied().unwrap_or(p);
            if let Some(slot) = self.parent.get_mut(usize::from(label)) {
                *slot = grand;
            }
            label = grand;
        }
        label
    }

    fn allocate(&mut self) -> Option<u16> {
        let label = *self.free.get(self.free_len.checked_sub(1)?)?;
        self.free_len -= 1;
        if let Some(p) = self.parent.get_mut(usize::from(label)) {
            *p = label;
        }
        Some(label)
    }

    fn release(&mut self, label: u16) {
        if let Some(b) = self.blobs.get_mut(usize::from(label)) {
            b.in_use = false;
        }
        if let Some(slot) = self.free.get_mut(self.free_len) {
            *slot = label;
            self.free_len += 1;
        }
    }

    /// Joins marker image `other` into `keep` (both roots).
    fn union(&mut self, keep: u16, other: u16) {
        let Some(src) = self.blobs.get(usize::from(other)).copied() else {
            return;
        };
        let line = self.line;
        if let Some(dst) = self.blobs.get_mut(usize::from(keep)) {
            // Two images on the current line become one.
            if dst.marker.max_y == line && src.marker.max_y == line {
                self.touched = self.touched.saturating_sub(1);
            }
            dst.absorb(&src);
        }
        self.open = self.open.saturating_sub(1);
        if let Some(b) = self.blobs.get_mut(usize::from(other)) {
            b.in_use = false;
        }
        if let Some(p) = self.parent.get_mut(usize::from(other)) {
            *p = keep;
        }
        if let Some(slot) = self.merged.get_mut(self.merged_len) {
            *slot = other;
            self.merged_len += 1;
        }
    }

    /// The marker image of a run touching the previous line's runs `first..last`: their
    /// images joined into one (U and W shapes, touching markers). `NO_LABEL` if all were lost.
    #[inline(never)]
    fn join_touching(&mut self, first: usize, last: usize) -> u16 {
        let mut label = NO_LABEL;
        for k in first..last {
            let Some(p) = self.prev_run(k) else {
                break;
            };
            if p.label == NO_LABEL {
                continue;
            }
            // The previous line's labels are roots until marker images join.
            let root = if self.merged_len > 0 { self.find(p.label) } else { p.label };
            if label == NO_LABEL {
                label = root;
            } else if root != label {
                self.union(label, root);
            }
        }
        label
    }

    /// Finishes the marker image `label` (if it is still open) and hands it to `sink`.
    // Out of line: inlined, its registers made every line end pay for saving them.
    #[inline(never)]
    fn emit(&mut self, label: u16, sink: &mut impl MarkerSink) {
        if label == NO_LABEL {
            return;
        }
        let root = self.find(label);
        if self.blobs.get(usize::from(root)).is_some_and(|b| b.in_use) {
            self.finish_open(root, sink);
        }
    }

    /// Finishes the open marker image `root` (a root label) and hands it to `sink`.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn finish_open(&mut self, root: u16, sink: &mut impl MarkerSink) {
        let incomplete = self.flags & (frame_flags::RUN_OVERFLOW | frame_flags::OPEN_OVERFLOW) != 0;
        // Finished in place: the slot is released right after, and a copy of the marker
        // (~140 bytes) is a memcpy call on the targets.
        let Some(blob) = self.blobs.get_mut(usize::from(root)) else {
            return;
        };
        blob.finish(&self.config);
        if incomplete {
            blob.marker.flags |= marker_flags::INCOMPLETE;
        }
        if !sink.push_marker(&blob.marker) {
            self.flags |= frame_flags::MARKER_OVERFLOW;
        }
        self.open = self.open.saturating_sub(1);
        self.release(root);
    }

    /// Ends the current line: finishes the marker images the line did not continue.
    fn end_line(&mut self, sink: &mut impl MarkerSink) {
        if self.merged_len > 0 {
            self.settle_joins();
        }
        debug_assert_eq!(self.open > self.touched, self.any_untouched(), "open/touched counts");
        if self.open > self.touched {
            self.finish_untouched(sink);
        }
        self.touched = 0;
        self.cur_slot ^= 1;
        if let Some(n) = self.cover_len.get_mut(self.cur_slot) {
            *n = 0;
        }
        self.prev_len = self.cur_len;
        self.cur_len = 0;
        self.cur_end = 0;
        self.prev_cursor = 0;
        self.line = self.line.saturating_add(1);
        self.line_open = false;
    }

    /// Whether the previous line touched a marker image this line did not, by a scan (the
    /// counts `open` and `touched` say it without one; debug builds check they agree).
    fn any_untouched(&self) -> bool {
        let line = self.line;
        self.prev_runs()
            .iter()
            .any(|r| self.blobs.get(usize::from(r.label)).is_some_and(|b| b.in_use && b.marker.max_y != line))
    }

    /// Finishes the marker images the previous line touched and this line did not (once,
    /// however many runs they had there). Every label on both lines is a root here.
    // Out of line: dark lines (most of a frame) then do not pay for its registers.
    #[inline(never)]
    fn finish_untouched(&mut self, sink: &mut impl MarkerSink) {
        let line = self.line;
        let mut i = 0;
        while let Some(run) = self.prev_run(i) {
            i += 1;
            // Labels here are roots (settle_joins), so no find.
            if self.blobs.get(usize::from(run.label)).is_some_and(|b| b.in_use && b.marker.max_y != line) {
                self.finish_open(run.label, sink);
            }
        }
    }

    /// After marker images joined on this line: replaces the labels of both lines' runs by
    /// their roots and frees the slots of the joined images.
    #[inline(never)]
    fn settle_joins(&mut self) {
        for current in [false, true] {
            let len = if current { self.cur_len } else { self.prev_len };
            for i in 0..len {
                let (prev, cur) = self.lines();
                let Some(label) = (if current { cur } else { prev }).get(i).map(|r| r.label) else {
                    break;
                };
                if label == NO_LABEL {
                    continue;
                }
                let root = self.find(label);
                let (prev, cur) = self.lines_mut();
                if let Some(r) = (if current { cur } else { prev }).get_mut(i) {
                    r.label = root;
                }
            }
        }
        for i in 0..self.merged_len {
            if let Some(&label) = self.merged.get(i) {
                self.release(label);
            }
        }
        self.merged_len = 0;
    }
}

impl<const RUNS: usize, const OPEN: usize> RunSink for FrameProcessor<RUNS, OPEN> {
    /// Merges one run of the current line with the touching runs of the previous line.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn push_run(&mut self, run: Run) -> bool {
        if run.is_empty() {
            return true;
        }
        self.merge_run(run.start, run.end, run.grey.then_some(&run))
    }
}

impl<const RUNS: usize, const OPEN: usize> FrameProcessor<RUNS, OPEN> {
    /// Merges the run of pixels `start..end` (not empty) of the current line, with the grey
    /// values of `grey` if it has them, with the touching runs of the previous line. `false`
    /// when the line's run buffer is full.
    // Inlined into its callers (the scanners, push_edge twice): out of line, the call's
    // register saves cost ~30 instructions per run on RV32, and inlined, a comparator's
    // merge compiles without the grey sums.
    #[allow(clippy::inline_always)]
    #[inline(always)]
    fn merge_run(&mut self, start: u16, end: u16, grey: Option<&Run>) -> bool {
        // Kept in a register: the store at the end needs no second bounds check.
        let len = self.cur_len;
        if len >= RUNS {
            return false;
        }
        let y = self.line;
        // Runs touch when their column ranges overlap (4-connectivity) or are diagonal
        // neighbours (8-connectivity): with exclusive ends, prev.end + slack > start and
        // prev.start < end + slack. Previous runs ending at or before `left` lie left of this
        // one, those starting at or after `right` right of it (ends < 2¹⁶: no overflow).
        // In 32 bits, signed: no masking to 16 bits and no saturation (left may be −1).
        let slack = i32::from(self.slack);
        let (left, right) = (i32::from(start) - slack, i32::from(end) + slack);
        // One pass: runs left of this one are skipped (they end in increasing order), those
        // up to the first right of it touch it.
        let (mut first, mut touching, mut label) = (self.prev_cursor, 0, NO_LABEL);
        let prev = self.lines().0;
        let mut k = first;
        while k < self.prev_len
            && let Some(p) = prev.get(k)
        {
            if i32::from(p.end) <= left {
                first += 1;
            } else if i32::from(p.start) < right {
                if touching == 0 {
                    label = p.label;
                }
                touching += 1;
            } else {
                break;
            }
            k += 1;
        }
        // One touching run, and its label a root (no images joined on this line yet): the
        // common case, without union–find.
        if touching > 1 || (touching == 1 && self.merged_len > 0) {
            label = self.join_touching(first, first + touching);
        }
        self.prev_cursor = first;
        if label == NO_LABEL {
            match self.allocate() {
                Some(l) => {
                    label = l;
                    if let Some(b) = self.blobs.get_mut(usize::from(l)) {
                        b.start(start, end, y, grey);
                        self.open += 1;
                        self.touched += 1;
                    }
                }
                None => self.flags |= frame_flags::OPEN_OVERFLOW,
            }
        } else if let Some(b) = self.blobs.get_mut(usize::from(label))
            && b.add(start, end, y, grey)
        {
            self.touched += 1;
        }
        if let Some(slot) = self.lines_mut().1.get_mut(len) {
            *slot = LabelledRun { start, end, label };
            self.cur_len = len + 1;
            self.cur_end = end;
        }
        true
    }
}
