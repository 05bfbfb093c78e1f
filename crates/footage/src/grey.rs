//! Grey images as the detection takes them, and reading them from files.

use std::io::Read;
use std::path::Path;

use crate::{FootageError, Result};

/// The pixels of a grey image, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Pixels {
    /// 8 bits per pixel.
    U8(Vec<u8>),
    /// 16 bits per pixel.
    U16(Vec<u16>),
}

/// A grey image: 8 or 16 bits per pixel, `width · height` pixels row by row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GreyImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, lines.
    pub height: usize,
    /// The grey values.
    pub pixels: Pixels,
}

impl GreyImage {
    /// An 8-bit image; `None` when `pixels` is not `width · height` long.
    pub fn from_u8(width: usize, height: usize, pixels: Vec<u8>) -> Option<Self> {
        (pixels.len() == width * height).then_some(GreyImage { width, height, pixels: Pixels::U8(pixels) })
    }

    /// A 16-bit image; `None` when `pixels` is not `width · height` long.
    pub fn from_u16(width: usize, height: usize, pixels: Vec<u16>) -> Option<Self> {
        (pixels.len() == width * height).then_some(GreyImage { width, height, pixels: Pixels::U16(pixels) })
    }

    /// 8 or 16.
    pub fn bits(&self) -> u8 {
        match self.pixels {
            Pixels::U8(_) => 8,
            Pixels::U16(_) => 16,
        }
    }

    /// The largest grey value of the pixel type (255 or 65535).
    pub fn max_value(&self) -> u16 {
        match self.pixels {
            Pixels::U8(_) => 255,
            Pixels::U16(_) => u16::MAX,
        }
    }

    /// Grey value of pixel `i` (row-major index).
    pub fn get(&self, i: usize) -> u16 {
        match &self.pixels {
            Pixels::U8(p) => u16::from(p[i]),
            Pixels::U16(p) => p[i],
        }
    }

    /// The pixels widened to 16 bits (a copy).
    pub fn to_u16(&self) -> Vec<u16> {
        match &self.pixels {
            Pixels::U8(p) => p.iter().map(|&v| u16::from(v)).collect(),
            Pixels::U16(p) => p.clone(),
        }
    }

    /// The same size and depth, from 16-bit values (clamped to the depth).
    pub fn with_values(&self, values: &[u16]) -> GreyImage {
        let pixels = match self.pixels {
            Pixels::U8(_) => Pixels::U8(values.iter().map(|&v| v.min(255) as u8).collect()),
            Pixels::U16(_) => Pixels::U16(values.to_vec()),
        };
        GreyImage { width: self.width, height: self.height, pixels }
    }
}

/// Which colour channel a colour image gives (luminance by default).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Channel {
    /// ITU-R BT.601 luma, `0.299 R + 0.587 G + 0.114 B`: what OpenCV's `cvtColor` and
    /// ffmpeg's `gray` conversion give.
    #[default]
    Luminance,
    /// The red channel alone.
    Red,
    /// The green channel alone.
    Green,
    /// The blue channel alone.
    Blue,
}

impl std::str::FromStr for Channel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "luminance" | "luma" | "grey" | "gray" => Ok(Channel::Luminance),
            "r" | "red" => Ok(Channel::Red),
            "g" | "green" => Ok(Channel::Green),
            "b" | "blue" => Ok(Channel::Blue),
            _ => Err(format!("{s:?} is not a channel (r, g, b or luminance)")),
        }
    }
}

/// Is this file an image the reader knows, by its first bytes (not its name)?
pub fn is_image_file(path: &Path) -> bool {
    let mut head = [0u8; 16];
    let Ok(mut f) = std::fs::File::open(path) else { return false };
    let Ok(n) = f.read(&mut head) else { return false };
    image::guess_format(&head[..n]).is_ok()
}

/// Reads an image file (PNG, TIFF, JPEG, PNM, BMP; 8 or 16 bit; grey or colour), recognised
/// by content. Colour becomes grey by `channel`; an alpha channel is dropped.
pub fn read_image(path: &Path, channel: Channel) -> Result<GreyImage> {
    let err = |message: String| FootageError::File { path: path.display().to_string(), message };
    let reader = image::ImageReader::open(path)
        .map_err(|e| err(format!("cannot open: {e}")))?
        .with_guessed_format()
        .map_err(|e| err(format!("cannot read: {e}")))?;
    if reader.format().is_none() {
        return Err(err("not an image (PNG, TIFF, JPEG, PNM or BMP) by its content".into()));
    }
    let mut reader = reader;
    reader.limits(image_limits());
    let img = reader.decode().map_err(|e| err(format!("corrupt or unsupported image: {e}")))?;
    from_dynamic(img, channel).map_err(err)
}

/// What a decoder may allocate for one image: a 16-bit colour frame of 16,384 × 16,384
/// pixels and no more, so that a damaged header claiming a larger one is an error naming
/// the file, not an allocation that aborts the process.
fn image_limits() -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(1 << 14);
    limits.max_image_height = Some(1 << 14);
    limits.max_alloc = Some(2 << 30);
    limits
}

/// Decodes image bytes in memory (the format from the content), within the same limits
/// as [`read_image`].
pub fn decode_image(bytes: &[u8], channel: Channel) -> std::result::Result<GreyImage, String> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("cannot read: {e}"))?;
    reader.limits(image_limits());
    let img = reader.decode().map_err(|e| format!("corrupt or unsupported image: {e}"))?;
    from_dynamic(img, channel)
}

fn weigh(channel: Channel, r: f64, g: f64, b: f64) -> f64 {
    match channel {
        Channel::Luminance => 0.299 * r + 0.587 * g + 0.114 * b,
        Channel::Red => r,
        Channel::Green => g,
        Channel::Blue => b,
    }
}

fn from_dynamic(img: image::DynamicImage, channel: Channel) -> std::result::Result<GreyImage, String> {
    use image::DynamicImage as D;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let grey = match img {
        D::ImageLuma8(b) => GreyImage::from_u8(width, height, b.into_raw()),
        D::ImageLumaA8(b) => GreyImage::from_u8(width, height, b.pixels().map(|p| p.0[0]).collect()),
        D::ImageLuma16(b) => GreyImage::from_u16(width, height, b.into_raw()),
        D::ImageLumaA16(b) => GreyImage::from_u16(width, height, b.pixels().map(|p| p.0[0]).collect()),
        D::ImageRgb8(_) | D::ImageRgba8(_) => {
            let rgb = img.to_rgb8();
            let grey = rgb.pixels().map(|p| weigh(channel, p.0[0].into(), p.0[1].into(), p.0[2].into()));
            GreyImage::from_u8(width, height, grey.map(|g| g.round().min(255.0) as u8).collect())
        }
        D::ImageRgb16(_) | D::ImageRgba16(_) => {
            let rgb = img.to_rgb16();
            let grey = rgb.pixels().map(|p| weigh(channel, p.0[0].into(), p.0[1].into(), p.0[2].into()));
            GreyImage::from_u16(width, height, grey.map(|g| g.round().min(65535.0) as u16).collect())
        }
        other => return Err(format!("{:?} pixels are not supported (8 or 16-bit grey or colour)", other.color())),
    };
    grey.ok_or_else(|| "the decoded pixel count does not match the image size".to_string())
}

/// Writes a grey image; the format from the extension (`.png`, `.tif`/`.tiff`, `.pgm`,
/// `.bmp`), 8 or 16 bit as the image is.
pub fn write_image(path: &Path, image: &GreyImage) -> Result<()> {
    let err = |message: String| FootageError::File { path: path.display().to_string(), message };
    let (w, h) = (image.width as u32, image.height as u32);
    let result = match &image.pixels {
        Pixels::U8(p) => image::GrayImage::from_raw(w, h, p.clone()).map(|b| b.save(path)),
        Pixels::U16(p) => {
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, p.clone()).map(|b| b.save(path))
        }
    };
    match result {
        None => Err(err("the pixel count does not match the image size".into())),
        Some(r) => r.map_err(|e| err(format!("cannot write: {e}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_becomes_grey_by_luminance_or_channel() {
        let path = std::env::temp_dir().join(format!("primas-grey-{}.png", std::process::id()));
        let rgb = image::RgbImage::from_fn(4, 2, |x, y| image::Rgb([200, 100 + x as u8, 10 * y as u8]));
        rgb.save(&path).unwrap();
        let luma = read_image(&path, Channel::Luminance).unwrap();
        assert_eq!((luma.width, luma.height, luma.bits()), (4, 2, 8));
        // 0.299·200 + 0.587·101 + 0.114·10 = 119.83
        assert_eq!(luma.get(4 + 1), 120);
        let red = read_image(&path, Channel::Red).unwrap();
        assert!((0..8).all(|i| red.get(i) == 200));
        let wide = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_pixel(3, 3, image::Rgb([1000, 2000, 3000]));
        wide.save(&path).unwrap();
        let deep = read_image(&path, Channel::Blue).unwrap();
        assert_eq!((deep.bits(), deep.get(0)), (16, 3000));
        std::fs::write(&path, b"not a png at all").unwrap();
        let e = read_image(&path, Channel::Luminance).unwrap_err().to_string();
        assert!(e.contains("corrupt or unsupported image") && e.contains("primas-grey"), "{e}");
        let _ = std::fs::remove_file(&path);
    }
}
