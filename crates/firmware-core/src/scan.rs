//! Input stage: one video line → bright runs (paper, "Hardware": threshold, leading and
//! trailing edge of each bright run). Two inputs produce the same [`Run`]s: a line of grey
//! pixels ([`scan_line_u8`], [`scan_line_u16`]) or edge events as a comparator or FPGA would
//! deliver them ([`EdgeEvent`]).

/// Sub-pixel edge positions are in units of 1/256 pixel ("Q8").
pub const EDGE_ONE: i32 = 256;

/// One bright run on a video line, with everything the centre computations need.
///
/// Pixels `start..end` are at or above the threshold (`end` exclusive: the paper's trailing
/// edge `x_i`, its `dx_i = end − start`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Run {
    /// First bright pixel (the leading edge).
    pub start: u16,
    /// One past the last bright pixel (the trailing edge).
    pub end: u16,
    /// Leading and trailing edge as threshold crossings, Q8 pixels in OpenCV coordinates
    /// (pixel `c` spans `[c − ½, c + ½)`). Without grey values they are the pixel borders
    /// `start − ½` and `end − ½`.
    pub lead_q8: i32,
    /// See `lead_q8`.
    pub trail_q8: i32,
    /// `Σ (g − t)` over the run's pixels (0 without grey values). At most 4096 · 65535 < 2²⁸.
    pub weight: u32,
    /// `Σ (g − t)·x` over the run's pixels. At most 2²⁸ · 4095 < 2⁴⁰.
    pub weight_x: u64,
    /// A pixel of the run reached the saturation level.
    pub saturated: bool,
    /// The run carries grey values (`weight`, `weight_x`, interpolated edges): always from
    /// pixels, from edge events only when they have [`EdgeGrey`]. Runs without them skip the
    /// grey and edge sums, the cheaper path of a plain comparator.
    pub grey: bool,
}

impl Run {
    /// A run with integer edges and no grey values (binary input).
    pub fn binary(start: u16, end: u16) -> Self {
        Run {
            start,
            end,
            lead_q8: i32::from(start) * EDGE_ONE - EDGE_ONE / 2,
            trail_q8: i32::from(end) * EDGE_ONE - EDGE_ONE / 2,
            ..Run::default()
        }
    }

    /// Number of bright pixels (the paper's `dx_i`).
    pub fn len(&self) -> u16 {
        self.end.saturating_sub(self.start)
    }

    /// True for an empty run (never produced by the scanners).
    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }
}

/// An edge event for one run, as thresholding hardware delivers it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeEvent {
    /// Video line (image row).
    pub line: u16,
    /// First bright pixel (leading edge).
    pub leading: u16,
    /// One past the last bright pixel (trailing edge).
    pub trailing: u16,
    /// Grey values where the hardware provides them.
    pub grey: Option<EdgeGrey>,
}

/// Optional grey-level information of an [`EdgeEvent`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EdgeGrey {
    /// `Σ (g − t)` over the run.
    pub weight: u32,
    /// `Σ (g − t)·x` over the run.
    pub weight_x: u64,
    /// Grey value of the pixel before the leading edge (`None` at the image border).
    pub before: Option<u16>,
    /// Grey values of the first and last bright pixel.
    pub first: u16,
    /// See `first`.
    pub last: u16,
    /// Grey value of the pixel after the trailing edge (`None` at the image border).
    pub after: Option<u16>,
    /// A pixel of the run reached the saturation level.
    pub saturated: bool,
}

/// Position of the threshold crossing between a dark pixel and its bright neighbour, in Q8
/// from the dark pixel's centre towards the bright one: `256·(t − dark)/(bright − dark)`.
/// One integer division per edge. The callers have `dark < threshold ≤ 2¹⁶`; a `bright`
/// below `dark` (corrupt edge-event input) wraps to a huge span and a crossing near the dark
/// pixel: a wrong edge for that run, never a panic.
fn crossing_q8(dark: u32, bright: u32, threshold: u32) -> i32 {
    let span = bright.wrapping_sub(dark).max(1);
    (threshold.wrapping_sub(dark) * EDGE_ONE as u32 / span) as i32
}

impl EdgeEvent {
    /// The event a front end with grey values sends for `run` of `line`, whose pixels are
    /// `pixels` (the inverse of [`EdgeEvent::to_run`]; simulates such hardware).
    pub fn with_grey<T: Copy + Into<u16>>(line: u16, run: &Run, pixels: &[T]) -> Self {
        let px = |x: usize| pixels.get(x).map(|&g| g.into());
        let (start, end) = (usize::from(run.start), usize::from(run.end));
        let grey = EdgeGrey {
            weight: run.weight,
            weight_x: run.weight_x,
            before: start.checked_sub(1).and_then(px),
            first: px(start).unwrap_or(0),
            last: end.checked_sub(1).and_then(px).unwrap_or(0),
            after: px(end),
            saturated: run.saturated,
        };
        EdgeEvent { line, leading: run.start, trailing: run.end, grey: Some(grey) }
    }

    /// The run of this event; `threshold` is needed to interpolate the edges.
    pub fn to_run(&self, threshold: u16) -> Run {
        let mut run = Run::binary(self.leading, self.trailing);
        if let Some(g) = self.grey {
            run.grey = true;
            // Sums from hardware are held to what pixels could give (w < 2¹⁶ each, x < end):
            // corrupt ones then cannot overflow a marker's accumulators. Valid ones pass as is.
            run.weight = g.weight.min(u32::from(run.len()) * 0xffff);
            run.weight_x = g.weight_x.min(u64::from(run.weight) * u64::from(self.trailing.saturating_sub(1)));
            run.saturated = g.saturated;
            interpolate_edges(&mut run, g.before, g.first, g.last, g.after, threshold);
        }
        run
    }
}

/// Moves the edges of `run` to the interpolated threshold crossings where the neighbouring
/// dark pixels are known.
fn interpolate_edges(run: &mut Run, before: Option<u16>, first: u16, last: u16, after: Option<u16>, threshold: u16) {
    let t = u32::from(threshold);
    if let Some(b) = before
        && u32::from(b) < t
    {
        run.lead_q8 = (i32::from(run.start) - 1) * EDGE_ONE + crossing_q8(b.into(), first.into(), t);
    }
    if let Some(a) = after
        && u32::from(a) < t
    {
        // From the last bright pixel towards the dark one: end − (t − a)/(last − a).
        run.trail_q8 = i32::from(run.end) * EDGE_ONE - crossing_q8(a.into(), last.into(), t);
    }
}

/// Where the runs of one line go. The frame processor implements it; so can a test.
pub trait RunSink {
    /// Takes one run; returns `false` when it has no room (the run is lost and flagged).
    fn push_run(&mut self, run: Run) -> bool;
}

/// Width of the word used to skip dark pixels (4 bytes on 32-bit targets, 8 on 64-bit).
type Word = usize;
const WORD_BYTES: usize = core::mem::size_of::<Word>();
/// Words examined per step of the dark-pixel skip.
const BLOCK_WORDS: usize = 8;
const LOW7: Word = Word::from_ne_bytes([0x7f; WORD_BYTES]);
const HIGH: Word = Word::from_ne_bytes([0x80; WORD_BYTES]);
const ONES: Word = Word::from_ne_bytes([0x01; WORD_BYTES]);

/// Tests "some byte of a word is `>= t`" with no carries between bytes (SWAR).
#[derive(Clone, Copy)]
struct ByteThreshold {
    add: Word,
    low_threshold: bool,
}

impl ByteThreshold {
    fn new(t: u8) -> Self {
        // t ≤ 128: b ≥ t ⇔ b ≥ 128 or (b & 127) + (128 − t) ≥ 128.
        // t > 128: b ≥ t ⇔ b ≥ 128 and (b & 127) + (256 − t) ≥ 128.
        let add = if t <= 0x80 { 0x80 - t } else { 0u8.wrapping_sub(t) };
        ByteThreshold { add: ONES * Word::from(add), low_threshold: t <= 0x80 }
    }

    #[inline]
    fn any(self, w: Word) -> bool {
        let probe = (w & LOW7) + self.add;
        if self.low_threshold { (probe | w) & HIGH != 0 } else { probe & w & HIGH != 0 }
    }
}

/// Index of the first pixel at or after `from` that is `>= t` (or `line.len()`).
///
/// The hot loop of the whole firmware: aligned words, eight at a time, OR-ed together
/// before one SWAR test (the OR of bytes is at least each byte, so a block that passes is
/// dark for sure; one that fails is re-checked word by word).
fn first_bright(line: &[u8], from: usize, t: u8) -> usize {
    let Some(rest) = line.get(from..) else { return line.len() };
    let (head, body, tail) = bytemuck::pod_align_to::<u8, Word>(rest);
    if let Some(i) = head.iter().position(|&p| p >= t) {
        return from + i;
    }
    let base = from + head.len();
    let test = ByteThreshold::new(t);
    let mut wi = 0;
    while wi < body.len() {
        while let Some(block) = body.get(wi..wi + BLOCK_WORDS) {
            let any = block.iter().fold(0, |acc, &w| acc | w);
            if test.any(any) {
                break;
            }
            wi += BLOCK_WORDS;
        }
        let end = (wi + BLOCK_WORDS).min(body.len());
        for k in wi..end {
            let w = body.get(k).copied().unwrap_or(0);
            if test.any(w) {
                let offset = w.to_ne_bytes().iter().position(|&p| p >= t).unwrap_or(0);
                return base + k * WORD_BYTES + offset;
            }
        }
        wi = end;
    }
    let tail_start = base + body.len() * WORD_BYTES;
    tail.iter().position(|&p| p >= t).map_or(line.len(), |i| tail_start + i)
}

/// Finds the bright runs (`pixel >= threshold`) of an 8-bit line, with grey weights and
/// interpolated edges, and hands them to `sink`. Dark stretches are skipped a machine word
/// at a time.
///
/// Returns `false` if `sink` refused a run or the line is longer than 65,535 pixels (the
/// rest of the line is then ignored); the caller flags the frame.
pub fn scan_line_u8(line: &[u8], threshold: u8, saturation: u8, sink: &mut impl RunSink) -> bool {
    scan_runs(line, threshold, saturation, |l, x| first_bright(l, x, threshold), sink)
}

/// Finds the bright runs of a 16-bit line (10-, 12- and 16-bit sensors); see [`scan_line_u8`].
pub fn scan_line_u16(line: &[u16], threshold: u16, saturation: u16, sink: &mut impl RunSink) -> bool {
    let find = |l: &[u16], x: usize| {
        l.get(x..).and_then(|r| r.iter().position(|&p| p >= threshold)).map_or(l.len(), |o| x + o)
    };
    scan_runs(line, threshold, saturation, find, sink)
}

/// The run loop shared by both pixel widths: `find(line, x)` gives the first bright pixel at
/// or after `x` (or the line length); each run's grey weights are summed pixel by pixel.
fn scan_runs<T: Copy + PartialOrd + Into<u16>>(
    line: &[T],
    threshold: T,
    saturation: T,
    find: impl Fn(&[T], usize) -> usize,
    sink: &mut impl RunSink,
) -> bool {
    let (line, mut ok) = match line.get(..usize::from(u16::MAX)) {
        Some(l) if l.len() < line.len() => (l, false),
        _ => (line, true),
    };
    let t = u32::from(threshold.into());
    let mut x = 0usize;
    loop {
        let start = find(line, x);
        let Some(bright) = line.get(start..).filter(|b| !b.is_empty()) else { break };
        let mut end = start;
        let (mut weight, mut weight_x) = (0u32, 0u64);
        let mut saturated = false;
        for &p in bright {
            if p < threshold {
                break;
            }
            let w = u32::from(p.into()) - t;
            weight += w;
            weight_x += u64::from(w) * end as u64;
            saturated |= p >= saturation;
            end += 1;
        }
        let mut run = Run::binary(start as u16, end as u16);
        run.weight = weight;
        run.weight_x = weight_x;
        run.saturated = saturated;
        run.grey = true;
        let pixel = |i: usize| line.get(i).map(|&p| p.into());
        let (first, last) =
            (pixel(start).unwrap_or(threshold.into()), pixel(end.wrapping_sub(1)).unwrap_or(threshold.into()));
        interpolate_edges(&mut run, start.checked_sub(1).and_then(pixel), first, last, pixel(end), threshold.into());
        ok &= sink.push_run(run);
        x = end;
    }
    ok
}

#[cfg(test)]
pub(crate) fn first_bright_for_tests(line: &[u8], from: usize, t: u8) -> usize {
    first_bright(line, from, t)
}
