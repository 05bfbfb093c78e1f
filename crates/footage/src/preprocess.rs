//! What real footage needs before a threshold works: a background subtracted (fixed bright
//! reflections), a high-pass filter (uneven lighting, as OpenPTV does), a mask and a region of
//! interest. Applied in that order; pixels masked out or outside the region become 0.

use std::borrow::Cow;

use crate::grey::GreyImage;
use crate::{FootageError, Result};

/// A rectangle of the image, pixels `x..x + width`, `y..y + height`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    /// Left column.
    pub x: usize,
    /// Top line.
    pub y: usize,
    /// Width, pixels.
    pub width: usize,
    /// Height, lines.
    pub height: usize,
}

impl std::str::FromStr for Roi {
    type Err = String;
    /// `X,Y,W,H` in pixels.
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        let v: Vec<usize> = s
            .split(',')
            .map(|p| p.trim().parse::<usize>().map_err(|_| format!("{s:?}: {p:?} is not a whole number")))
            .collect::<std::result::Result<_, _>>()?;
        match v[..] {
            [x, y, width, height] if width > 0 && height > 0 => Ok(Roi { x, y, width, height }),
            _ => Err(format!("{s:?}: expected X,Y,WIDTH,HEIGHT with a positive width and height")),
        }
    }
}

/// The corrections of one camera, for images of one size.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Preprocess {
    /// Subtracted per pixel (at least 0 left).
    pub background: Option<Vec<u16>>,
    /// Half-width of the local mean subtracted (a box of `2n + 1` pixels each way).
    pub highpass: Option<usize>,
    /// True = ignore this pixel.
    pub mask: Option<Vec<bool>>,
    /// Only this rectangle is searched.
    pub roi: Option<Roi>,
}

impl Preprocess {
    /// True when nothing is done to the image.
    pub fn is_identity(&self) -> bool {
        self.background.is_none() && self.highpass.is_none() && self.mask.is_none() && self.roi.is_none()
    }

    /// Checks the corrections against an image size.
    pub fn check(&self, width: usize, height: usize) -> Result<()> {
        let n = width * height;
        if let Some(b) = &self.background
            && b.len() != n
        {
            return Err(FootageError::Options(format!(
                "the background has {} pixels, the images {width} x {height} = {n}",
                b.len()
            )));
        }
        if let Some(m) = &self.mask
            && m.len() != n
        {
            return Err(FootageError::Options(format!(
                "the mask has {} pixels, the images {width} x {height} = {n}",
                m.len()
            )));
        }
        if let Some(r) = self.roi
            && (r.x + r.width > width || r.y + r.height > height)
        {
            return Err(FootageError::Options(format!(
                "the region of interest {},{} {} x {} leaves the {width} x {height} image",
                r.x, r.y, r.width, r.height
            )));
        }
        if self.highpass == Some(0) {
            return Err(FootageError::Options("--highpass 0: the half-width must be at least 1".into()));
        }
        Ok(())
    }

    /// The corrected image (the image itself when there is nothing to do).
    pub fn apply<'a>(&self, image: &'a GreyImage) -> Cow<'a, GreyImage> {
        if self.is_identity() {
            return Cow::Borrowed(image);
        }
        let (w, h) = (image.width, image.height);
        let mut v = image.to_u16();
        if let Some(b) = &self.background {
            v.iter_mut().zip(b).for_each(|(p, &b)| *p = p.saturating_sub(b));
        }
        if let Some(n) = self.highpass {
            let mean = box_mean(&v, w, h, n);
            v.iter_mut().zip(&mean).for_each(|(p, &m)| *p = p.saturating_sub(m));
        }
        if let Some(m) = &self.mask {
            v.iter_mut().zip(m).filter(|(_, m)| **m).for_each(|(p, _)| *p = 0);
        }
        if let Some(r) = self.roi {
            for (j, row) in v.chunks_mut(w.max(1)).enumerate() {
                if j < r.y || j >= r.y + r.height {
                    row.fill(0);
                } else {
                    row[..r.x].fill(0);
                    row[r.x + r.width..].fill(0);
                }
            }
        }
        Cow::Owned(image.with_values(&v))
    }
}

/// The mean over a `(2n + 1)²` box about each pixel, the box clipped to the image (so edge
/// pixels average what exists), rounded down as OpenPTV's box blur does.
pub fn box_mean(v: &[u16], w: usize, h: usize, n: usize) -> Vec<u16> {
    // Summed-area table with a zero row and column in front.
    let stride = w + 1;
    let mut table = vec![0u64; stride * (h + 1)];
    for j in 0..h {
        let mut row = 0u64;
        for i in 0..w {
            row += u64::from(v[j * w + i]);
            table[(j + 1) * stride + i + 1] = table[j * stride + i + 1] + row;
        }
    }
    let mut out = vec![0u16; w * h];
    for j in 0..h {
        let (j0, j1) = (j.saturating_sub(n), (j + n + 1).min(h));
        for i in 0..w {
            let (i0, i1) = (i.saturating_sub(n), (i + n + 1).min(w));
            let sum =
                table[j1 * stride + i1] + table[j0 * stride + i0] - table[j0 * stride + i1] - table[j1 * stride + i0];
            let count = ((j1 - j0) * (i1 - i0)) as u64;
            out[j * w + i] = (sum / count) as u16;
        }
    }
    out
}

/// The per-pixel median of `frames` (all of one size): the still background of footage in
/// which the markers move. Even counts take the lower middle value.
pub fn median_background(frames: &[GreyImage]) -> Result<Vec<u16>> {
    let first = frames.first().ok_or_else(|| FootageError::Options("a background needs at least one frame".into()))?;
    let (w, h) = (first.width, first.height);
    if let Some(f) = frames.iter().find(|f| f.width != w || f.height != h) {
        return Err(FootageError::Options(format!(
            "background frames differ in size: {w} x {h} and {} x {}",
            f.width, f.height
        )));
    }
    let mut column = vec![0u16; frames.len()];
    let mut out = vec![0u16; w * h];
    for (i, o) in out.iter_mut().enumerate() {
        for (c, f) in column.iter_mut().zip(frames) {
            *c = f.get(i);
        }
        let mid = (column.len() - 1) / 2;
        *o = *column.select_nth_unstable(mid).1;
    }
    Ok(out)
}

/// A mask image: non-zero pixels are ignored.
pub fn mask_from_image(image: &GreyImage) -> Vec<bool> {
    (0..image.width * image.height).map(|i| image.get(i) != 0).collect()
}
