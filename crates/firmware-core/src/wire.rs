//! The wire format between the PRIMAS box and the host: one format, encoder and decoder.
//!
//! # Framing
//! Every packet is `payload ‖ CRC-32 (ISO-HDLC, little endian)`, COBS-encoded, followed by
//! one `0x00` delimiter. A decoder that starts mid-stream or meets corruption throws away
//! bytes up to the next delimiter and carries on: a corrupted byte costs the packet it hit
//! (two if it hit a delimiter), and the CRC catches it. Payloads are little endian.
//!
//! # Packets (payload byte 0 = [`PROTOCOL_VERSION`], byte 1 = type)
//! * `0x01` camera frame, box → host, one per camera per frame:
//!   `camera u8, status u8 (frame_flags), frame u32, timestamp_us u64, count u16`, then
//!   `count` markers of 6 bytes: `x u16, y u16, size u16`. `x`, `y` are the centre times the
//!   camera's scale factors αx, αy (the paper's 15-bit integers: `x_px = x / αx`); `size` is
//!   the area in pixels (12 bits, 4095 = "4095 or more") with the four marker flags
//!   ([`crate::blob::marker_flags`]) in its top 4 bits.
//! * `0x02` stream description, box → host, periodically and on request:
//!   `rate_millihz u32, camera_count u8`, then per camera
//!   `width u16, height u16, alpha_x u16, alpha_y u16, threshold u16, method u8, bits u8`.
//! * `0x10` command, host → box: `command u8, camera u8 (0xFF = all), value u16`.
//!
//! # Bandwidth
//! A camera frame with `n` markers is 18 + 6n payload bytes, + 4 CRC, + 1 COBS code byte per
//! 254 bytes, + 1 delimiter: 205 bytes for n = 30. Six cameras × 30 markers × 100 Hz are
//! 123,000 bytes/s, 1.23 Mbit/s of UART line rate at 10 bits per byte (8N1): the link needs
//! 1.5 Mbaud or more (2 Mbaud leaves 38 % headroom for the description packets).

use crate::blob::{Marker, marker_flags};

/// Version byte of every payload.
pub const PROTOCOL_VERSION: u8 = 1;
/// Bytes of one marker on the wire.
pub const MARKER_BYTES: usize = 6;
/// Bytes of a camera-frame payload before its markers.
pub const FRAME_HEADER_BYTES: usize = 18;
/// The largest number of cameras a stream description carries: a studio's 40–60 cameras on
/// one box's network link (12 bytes each, 775 bytes for all 64).
pub const MAX_CAMERAS: usize = 64;
/// Largest marker count in one camera packet.
pub const MAX_MARKERS_PER_PACKET: usize = 1024;
/// Largest encoded packet (a camera frame with [`MAX_MARKERS_PER_PACKET`] markers), bytes.
pub const MAX_PACKET_BYTES: usize = {
    let raw = FRAME_HEADER_BYTES + MAX_MARKERS_PER_PACKET * MARKER_BYTES + 4;
    raw + raw / 254 + 2
};

const TYPE_FRAME: u8 = 0x01;
const TYPE_DESCRIPTION: u8 = 0x02;
const TYPE_COMMAND: u8 = 0x10;
const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Which centre a camera sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CentreMethod {
    /// The paper's eq. 1: binary centre of gravity from run lengths.
    #[default]
    Binary = 0,
    /// Grey-level weighted centre (weights = grey − threshold).
    Grey = 1,
    /// Binary centre with edges interpolated to the threshold crossing.
    Edge = 2,
    /// Grey-weighted over the marker and its one-pixel ring (weights = grey − the weight
    /// floor): for sharp spots, which the threshold would pixel-lock.
    Ring = 3,
}

impl CentreMethod {
    /// The centre this method gives for `m`, Q16 pixels.
    pub fn centre_q16(self, m: &Marker) -> (u32, u32) {
        match self {
            CentreMethod::Binary => m.binary_centre_q16(),
            CentreMethod::Grey => m.grey_centre_q16(),
            CentreMethod::Edge => m.edge_centre_q16(),
            CentreMethod::Ring => m.ring_centre_q16(),
        }
    }

    /// The method of its wire code (binary 0, grey 1, edge 2, ring 3); `None` for another.
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(CentreMethod::Binary),
            1 => Some(CentreMethod::Grey),
            2 => Some(CentreMethod::Edge),
            3 => Some(CentreMethod::Ring),
            _ => None,
        }
    }
}

/// The paper's scale factor α for an image side: the largest integer with
/// `(side − 1)·α < 2¹⁵`, so every centre fits a 15-bit integer.
pub fn scale_factor(side: u16) -> u16 {
    (0x7fff / u32::from(side.max(2) - 1)).min(u32::from(u16::MAX)) as u16
}

/// One marker as sent: the centre in 15-bit scaled units, area and flags.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct WireMarker {
    /// x in units of 1/αx pixel (15 bits).
    pub x: u16,
    /// y in units of 1/αy pixel (15 bits).
    pub y: u16,
    /// Area in pixels, at most 4095 (4095 = "4095 or more").
    pub area: u16,
    /// [`marker_flags`] (4 bits).
    pub flags: u8,
}

impl WireMarker {
    /// The wire form of a marker with centre (`x_q16`, `y_q16`) in Q16 pixels, scaled by
    /// `alpha_x`, `alpha_y` (the paper's 15-bit integers).
    pub fn scaled(x_q16: u32, y_q16: u32, area: u32, flags: u8, alpha_x: u16, alpha_y: u16) -> Self {
        // round(q16·α / 2¹⁶) from the integer and fraction parts: two 32-bit products (exact:
        // the integer part's product is a whole multiple of 2¹⁶), not a 64-bit one.
        let scale = |q16: u32, alpha: u16| {
            let alpha = u32::from(alpha);
            let whole = (q16 >> 16).saturating_mul(alpha);
            let frac = ((q16 & 0xffff) * alpha + 0x8000) >> 16;
            whole.saturating_add(frac).min(0x7fff) as u16
        };
        WireMarker {
            x: scale(x_q16, alpha_x),
            y: scale(y_q16, alpha_y),
            area: area.min(4095) as u16,
            flags: flags & 0x0f,
        }
    }

    fn to_bytes(self) -> [u8; MARKER_BYTES] {
        let size = (self.area & 0x0fff) | (u16::from(self.flags & 0x0f) << 12);
        let [x0, x1] = self.x.to_le_bytes();
        let [y0, y1] = self.y.to_le_bytes();
        let [s0, s1] = size.to_le_bytes();
        [x0, x1, y0, y1, s0, s1]
    }

    fn from_bytes(b: [u8; MARKER_BYTES]) -> Self {
        let size = u16::from_le_bytes([b[4], b[5]]);
        WireMarker {
            x: u16::from_le_bytes([b[0], b[1]]),
            y: u16::from_le_bytes([b[2], b[3]]),
            area: size & 0x0fff,
            flags: (size >> 12) as u8,
        }
    }

    /// True when the marker touches the image border.
    pub fn touches_border(&self) -> bool {
        self.flags & marker_flags::BORDER != 0
    }
}

/// The fixed part of a camera-frame packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct FrameHeader {
    /// The camera's number in the box (0-based).
    pub camera: u8,
    /// [`crate::blob::frame_flags`] of the frame.
    pub status: u8,
    /// The box's frame counter (the host assembles frames by it).
    pub frame: u32,
    /// The frame's time on the box's clock, µs.
    pub timestamp_us: u64,
}

/// What the box tells a host about its stream, for one camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct CameraDescription {
    /// Image width, pixels.
    pub width: u16,
    /// Image height, lines.
    pub height: u16,
    /// Wire units per pixel in x (the paper's αx).
    pub alpha_x: u16,
    /// Wire units per pixel in y (the paper's αy).
    pub alpha_y: u16,
    /// The grey threshold in use.
    pub threshold: u16,
    /// Which centre the markers carry.
    pub method: CentreMethod,
    /// Bits per pixel of the camera (8 or 16).
    pub bits: u8,
}

/// The stream-description packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamDescription {
    /// Frame rate in milli-hertz (100 Hz = 100,000).
    pub rate_millihz: u32,
    /// Cameras in use: the first entries of `cameras`.
    pub camera_count: u8,
    /// Each camera's description.
    pub cameras: [CameraDescription; MAX_CAMERAS],
}

impl CameraDescription {
    /// A camera of the given size, with the paper's scale factors αx, αy for it.
    pub fn new(width: u16, height: u16, threshold: u16, method: CentreMethod, bits: u8) -> Self {
        CameraDescription {
            width,
            height,
            alpha_x: scale_factor(width),
            alpha_y: scale_factor(height),
            threshold,
            method,
            bits,
        }
    }
}

impl Default for StreamDescription {
    fn default() -> Self {
        StreamDescription { rate_millihz: 0, camera_count: 0, cameras: [CameraDescription::default(); MAX_CAMERAS] }
    }
}

impl StreamDescription {
    /// `count` cameras (at most [`MAX_CAMERAS`]) described alike.
    pub fn uniform(rate_millihz: u32, camera: CameraDescription, count: usize) -> Self {
        let count = count.min(MAX_CAMERAS);
        let mut d = StreamDescription { rate_millihz, camera_count: count as u8, ..StreamDescription::default() };
        d.cameras.iter_mut().take(count).for_each(|c| *c = camera);
        d
    }

    /// The described cameras.
    pub fn cameras(&self) -> &[CameraDescription] {
        self.cameras.get(..usize::from(self.camera_count)).unwrap_or(&self.cameras)
    }
}

/// A host → box command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// Set the threshold of `camera` (0xFF = all) from the next frame on.
    SetThreshold {
        /// The camera's number, or 0xFF for all.
        camera: u8,
        /// The new grey threshold.
        threshold: u16,
    },
    /// Start sending frames.
    Start,
    /// Stop sending frames (the box keeps listening).
    Stop,
    /// Send the stream description now.
    Describe,
}

/// Why an encoder refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer is too small.
    BufferTooSmall,
    /// More markers than [`MAX_MARKERS_PER_PACKET`], or more cameras than [`MAX_CAMERAS`].
    TooMany,
}

/// Streaming COBS encoder with a running CRC, writing straight into the output buffer.
struct CobsWriter<'a> {
    out: &'a mut [u8],
    pos: usize,
    code_pos: usize,
    /// The open block's code byte, 1..=0xff (a word: no masking per byte on the targets).
    code: u32,
    crc: crc::Digest<'static, u32>,
    overflow: bool,
}

impl<'a> CobsWriter<'a> {
    fn new(out: &'a mut [u8]) -> Self {
        CobsWriter { out, pos: 1, code_pos: 0, code: 1, crc: CRC32.digest(), overflow: false }
    }

    fn put(&mut self, at: usize, b: u8) {
        match self.out.get_mut(at) {
            Some(slot) => *slot = b,
            None => self.overflow = true,
        }
    }

    fn end_block(&mut self) {
        self.put(self.code_pos, self.code as u8);
        self.code_pos = self.pos;
        self.pos += 1;
        self.code = 1;
    }

    fn raw_byte(&mut self, b: u8) {
        if b == 0 {
            self.end_block();
        } else {
            self.put(self.pos, b);
            self.pos += 1;
            self.code += 1;
            if self.code == 0xff {
                self.end_block();
            }
        }
    }

    fn bytes(&mut self, bytes: &[u8]) {
        self.crc.update(bytes);
        for &b in bytes {
            self.raw_byte(b);
        }
    }

    /// Appends the CRC, closes the COBS frame and the delimiter; returns the length.
    fn finish(mut self) -> Result<usize, EncodeError> {
        let crc = self.crc.clone().finalize();
        for b in crc.to_le_bytes() {
            self.raw_byte(b);
        }
        self.put(self.code_pos, self.code as u8);
        self.put(self.pos, 0);
        if self.overflow { Err(EncodeError::BufferTooSmall) } else { Ok(self.pos + 1) }
    }
}

/// Encodes a camera-frame packet into `out`; returns the number of bytes written.
pub fn encode_frame<I>(header: &FrameHeader, markers: I, out: &mut [u8]) -> Result<usize, EncodeError>
where
    I: IntoIterator<Item = WireMarker>,
    I::IntoIter: ExactSizeIterator,
{
    let markers = markers.into_iter();
    if markers.len() > MAX_MARKERS_PER_PACKET {
        return Err(EncodeError::TooMany);
    }
    let mut w = CobsWriter::new(out);
    w.bytes(&[PROTOCOL_VERSION, TYPE_FRAME, header.camera, header.status]);
    w.bytes(&header.frame.to_le_bytes());
    w.bytes(&header.timestamp_us.to_le_bytes());
    w.bytes(&(markers.len() as u16).to_le_bytes());
    for m in markers {
        w.bytes(&m.to_bytes());
    }
    w.finish()
}

/// Encodes a stream-description packet into `out`.
pub fn encode_description(d: &StreamDescription, out: &mut [u8]) -> Result<usize, EncodeError> {
    if usize::from(d.camera_count) > MAX_CAMERAS {
        return Err(EncodeError::TooMany);
    }
    let mut w = CobsWriter::new(out);
    w.bytes(&[PROTOCOL_VERSION, TYPE_DESCRIPTION]);
    w.bytes(&d.rate_millihz.to_le_bytes());
    w.bytes(&[d.camera_count]);
    for c in d.cameras() {
        for v in [c.width, c.height, c.alpha_x, c.alpha_y, c.threshold] {
            w.bytes(&v.to_le_bytes());
        }
        w.bytes(&[c.method as u8, c.bits]);
    }
    w.finish()
}

/// Encodes a host → box command packet into `out`.
pub fn encode_command(c: &Command, out: &mut [u8]) -> Result<usize, EncodeError> {
    let (code, camera, value) = match *c {
        Command::SetThreshold { camera, threshold } => (1u8, camera, threshold),
        Command::Start => (2, 0xff, 0),
        Command::Stop => (3, 0xff, 0),
        Command::Describe => (4, 0xff, 0),
    };
    let mut w = CobsWriter::new(out);
    w.bytes(&[PROTOCOL_VERSION, TYPE_COMMAND, code, camera]);
    w.bytes(&value.to_le_bytes());
    w.finish()
}

/// The markers of a decoded camera frame, read in place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Markers<'a> {
    bytes: &'a [u8],
}

impl<'a> Markers<'a> {
    /// Markers in the packet.
    pub fn len(&self) -> usize {
        self.bytes.len() / MARKER_BYTES
    }

    /// Whether the packet holds no marker.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The markers, decoded.
    pub fn iter(&self) -> impl Iterator<Item = WireMarker> + 'a {
        self.bytes
            .chunks_exact(MARKER_BYTES)
            .map(|c| <[u8; MARKER_BYTES]>::try_from(c).map_or(WireMarker::default(), WireMarker::from_bytes))
    }
}

/// A decoded packet.
// A description (up to 64 cameras, 776 bytes) makes every packet that size when returned
// by value; boxing it needs an allocator, which the firmware has none of. Descriptions come
// once a second, and the box only decodes commands.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Packet<'a> {
    /// A camera's frame: its header and markers.
    Frame {
        /// The frame's camera, status, counter and time.
        header: FrameHeader,
        /// Its markers.
        markers: Markers<'a>,
    },
    /// The stream description.
    Description(StreamDescription),
    /// A host command.
    Command(Command),
}

/// Why a packet was rejected. Each rejection costs exactly that packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// More bytes between delimiters than the decoder's buffer holds.
    TooLong,
    /// The COBS code bytes do not add up.
    Framing,
    /// The CRC does not match: the packet was corrupted.
    Crc,
    /// A protocol version this decoder does not know.
    Version(u8),
    /// An unknown packet type.
    Type(u8),
    /// The payload's length does not fit its type.
    Length,
}

/// Counts kept by a [`Decoder`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Packets decoded.
    pub packets: u64,
    /// Byte runs between delimiters that were not a valid packet.
    pub rejected: u64,
    /// Of those, packets whose CRC-32 did not match.
    pub crc_errors: u64,
    /// Bytes read.
    pub bytes: u64,
}

/// Streaming, allocation-free decoder; `N` is its buffer (at least the longest packet).
#[derive(Clone, Debug)]
pub struct Decoder<const N: usize> {
    buf: [u8; N],
    len: usize,
    overflowed: bool,
    stats: DecoderStats,
}

impl<const N: usize> Default for Decoder<N> {
    fn default() -> Self {
        Decoder { buf: [0; N], len: 0, overflowed: false, stats: DecoderStats::default() }
    }
}

impl<const N: usize> Decoder<N> {
    /// What the decoder has seen so far.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Drops a partly received packet, as after the link was cut mid-packet (its bytes
    /// would otherwise run into the next packet and spoil it too); a dropped part counts as
    /// one rejected byte run. Returns whether there was one.
    pub fn discard_partial(&mut self) -> bool {
        let partial = self.len > 0 || self.overflowed;
        if partial {
            self.stats.rejected += 1;
        }
        self.len = 0;
        self.overflowed = false;
        partial
    }

    /// Feeds one byte. At each delimiter returns the packet that ended, or why it was bad.
    pub fn push(&mut self, byte: u8) -> Option<Result<Packet<'_>, DecodeError>> {
        self.stats.bytes += 1;
        if byte != 0 {
            match self.buf.get_mut(self.len) {
                Some(slot) => {
                    *slot = byte;
                    self.len += 1;
                }
                None => self.overflowed = true,
            }
            return None;
        }
        let (len, overflowed) = (self.len, self.overflowed);
        self.len = 0;
        self.overflowed = false;
        if len == 0 && !overflowed {
            return None; // back-to-back delimiters: nothing lost
        }
        let result = if overflowed { Err(DecodeError::TooLong) } else { self.decode_frame(len) };
        match result {
            Ok(_) => self.stats.packets += 1,
            Err(e) => {
                self.stats.rejected += 1;
                if e == DecodeError::Crc {
                    self.stats.crc_errors += 1;
                }
            }
        }
        // Re-borrow for the return value (decode_frame checked everything).
        Some(result.and_then(|n| parse(self.buf.get(..n).unwrap_or(&[]))))
    }

    /// COBS-decodes `buf[..len]` in place and checks the CRC; returns the payload length.
    fn decode_frame(&mut self, len: usize) -> Result<usize, DecodeError> {
        let (mut read, mut write) = (0usize, 0usize);
        while read < len {
            let code = usize::from(*self.buf.get(read).ok_or(DecodeError::Framing)?);
            if code == 0 || read + code > len {
                return Err(DecodeError::Framing);
            }
            read += 1;
            for _ in 1..code {
                let b = *self.buf.get(read).ok_or(DecodeError::Framing)?;
                *self.buf.get_mut(write).ok_or(DecodeError::Framing)? = b;
                read += 1;
                write += 1;
            }
            if code < 0xff && read < len {
                *self.buf.get_mut(write).ok_or(DecodeError::Framing)? = 0;
                write += 1;
            }
        }
        let body_len = write.checked_sub(4).ok_or(DecodeError::Length)?;
        let body = self.buf.get(..body_len).ok_or(DecodeError::Length)?;
        let crc = self.buf.get(body_len..write).ok_or(DecodeError::Length)?;
        let crc = u32::from_le_bytes(<[u8; 4]>::try_from(crc).map_err(|_| DecodeError::Length)?);
        if CRC32.checksum(body) != crc {
            return Err(DecodeError::Crc);
        }
        parse(body)?;
        Ok(body_len)
    }
}

fn le16(b: &[u8], at: usize) -> Result<u16, DecodeError> {
    let s = b.get(at..at + 2).ok_or(DecodeError::Length)?;
    Ok(u16::from_le_bytes(<[u8; 2]>::try_from(s).map_err(|_| DecodeError::Length)?))
}

fn le32(b: &[u8], at: usize) -> Result<u32, DecodeError> {
    let s = b.get(at..at + 4).ok_or(DecodeError::Length)?;
    Ok(u32::from_le_bytes(<[u8; 4]>::try_from(s).map_err(|_| DecodeError::Length)?))
}

fn byte(b: &[u8], at: usize) -> Result<u8, DecodeError> {
    b.get(at).copied().ok_or(DecodeError::Length)
}

/// Parses a checked payload.
fn parse(p: &[u8]) -> Result<Packet<'_>, DecodeError> {
    let version = byte(p, 0)?;
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version(version));
    }
    match byte(p, 1)? {
        TYPE_FRAME => {
            let header = FrameHeader {
                camera: byte(p, 2)?,
                status: byte(p, 3)?,
                frame: le32(p, 4)?,
                timestamp_us: u64::from(le32(p, 8)?) | (u64::from(le32(p, 12)?) << 32),
            };
            let count = usize::from(le16(p, 16)?);
            let bytes = p.get(FRAME_HEADER_BYTES..).ok_or(DecodeError::Length)?;
            if bytes.len() != count * MARKER_BYTES {
                return Err(DecodeError::Length);
            }
            Ok(Packet::Frame { header, markers: Markers { bytes } })
        }
        TYPE_DESCRIPTION => {
            let rate_millihz = le32(p, 2)?;
            let camera_count = byte(p, 6)?;
            if usize::from(camera_count) > MAX_CAMERAS || p.len() != 7 + 12 * usize::from(camera_count) {
                return Err(DecodeError::Length);
            }
            let mut d = StreamDescription { rate_millihz, camera_count, ..StreamDescription::default() };
            for (i, c) in d.cameras.iter_mut().take(usize::from(camera_count)).enumerate() {
                let at = 7 + 12 * i;
                *c = CameraDescription {
                    width: le16(p, at)?,
                    height: le16(p, at + 2)?,
                    alpha_x: le16(p, at + 4)?,
                    alpha_y: le16(p, at + 6)?,
                    threshold: le16(p, at + 8)?,
                    method: CentreMethod::from_u8(byte(p, at + 10)?).ok_or(DecodeError::Length)?,
                    bits: byte(p, at + 11)?,
                };
            }
            Ok(Packet::Description(d))
        }
        TYPE_COMMAND => {
            if p.len() != 6 {
                return Err(DecodeError::Length);
            }
            let (camera, value) = (byte(p, 3)?, le16(p, 4)?);
            let c = match byte(p, 2)? {
                1 => Command::SetThreshold { camera, threshold: value },
                2 => Command::Start,
                3 => Command::Stop,
                4 => Command::Describe,
                _ => return Err(DecodeError::Length),
            };
            Ok(Packet::Command(c))
        }
        t => Err(DecodeError::Type(t)),
    }
}
