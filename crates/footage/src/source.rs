//! Where frames come from: a folder of images, a glob, a video file, or a live stream.
//!
//! A SOURCE string is read as:
//! * a **folder**: every file in it that is an image by its content, in natural order
//!   (`cam1.9` before `cam1.10`); other files are passed over and counted;
//! * a **glob** (`*`, `?` or `[` in it): the matching image files, in natural order;
//! * an **image file**: a sequence of one;
//! * a **live stream**: `v4l2:/dev/video0`, or a URL (`udp://`, `rtsp://`, `tcp://`,
//!   `http://`, …), opened by ffmpeg with low-delay flags; timestamps are arrival times;
//! * any other **file**: a video, decoded by ffmpeg.
//!
//! ffmpeg writes raw `gray` (8-bit) or `gray16le` (sources deeper than 8 bits) frames to a
//! pipe; its messages are kept and shown when it fails.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use crate::grey::{Channel, GreyImage, is_image_file, read_image};
use crate::{FootageError, Result};

/// What a source is.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceInfo {
    /// The SOURCE as given.
    pub name: String,
    /// `images`, `video` or `live`.
    pub kind: &'static str,
    /// Frame width, pixels.
    pub width: usize,
    /// Frame height, lines.
    pub height: usize,
    /// 8 or 16.
    pub bits: u8,
    /// The stream's frame rate, when it has one.
    pub rate_hz: Option<f64>,
    /// The number of frames when known (exact for images, estimated for video).
    pub frames: Option<usize>,
    /// What the reader passed over or guessed, for the user.
    pub notes: Vec<String>,
}

/// One frame from a source.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceFrame {
    /// Index in the source, from 0.
    pub index: usize,
    /// The frame.
    pub image: GreyImage,
    /// Live sources: the arrival time since the first frame.
    pub timestamp_us: Option<u64>,
}

/// A source of grey frames.
pub trait FrameSource: Send {
    /// What the source is: name, kind, size, depth, rate, frames.
    fn info(&self) -> &SourceInfo;
    /// The next frame; `None` at the end. An error names the frame; the next call goes on
    /// with the frame after it where the source can (image files), so a caller may skip it.
    fn next_frame(&mut self) -> Option<Result<SourceFrame>>;
}

/// Opens a SOURCE (see the module docs).
pub fn open_source(spec: &str, channel: Channel) -> Result<Box<dyn FrameSource>> {
    if spec.starts_with("v4l2:") || spec.contains("://") {
        return Ok(Box::new(FfmpegSource::open(spec, channel, true)?));
    }
    let path = Path::new(spec);
    if path.is_dir() {
        return Ok(Box::new(ImageSequence::folder(spec, path, channel)?));
    }
    if spec.contains(['*', '?', '[']) && !path.exists() {
        return Ok(Box::new(ImageSequence::glob(spec, channel)?));
    }
    if !path.exists() {
        return Err(FootageError::File { path: spec.into(), message: "no such file or folder".into() });
    }
    if is_image_file(path) {
        return Ok(Box::new(ImageSequence::new(spec, vec![path.to_path_buf()], channel, Vec::new())?));
    }
    Ok(Box::new(FfmpegSource::open(spec, channel, false)?))
}

/// Natural order: runs of digits compare as numbers (`cam1.9` < `cam1.10`).
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    let chunks = |s: &str| -> Vec<(bool, String)> {
        let mut out: Vec<(bool, String)> = Vec::new();
        for c in s.chars() {
            let digit = c.is_ascii_digit();
            match out.last_mut() {
                Some((d, run)) if *d == digit => run.push(c),
                _ => out.push((digit, c.to_string())),
            }
        }
        out
    };
    let (ca, cb) = (chunks(a), chunks(b));
    for (x, y) in ca.iter().zip(&cb) {
        let o = match (x.0, y.0) {
            (true, true) => {
                let (tx, ty) = (x.1.trim_start_matches('0'), y.1.trim_start_matches('0'));
                tx.len().cmp(&ty.len()).then_with(|| tx.cmp(ty)).then_with(|| x.1.len().cmp(&y.1.len()))
            }
            _ => x.1.cmp(&y.1),
        };
        if o != std::cmp::Ordering::Equal {
            return o;
        }
    }
    ca.len().cmp(&cb.len())
}

/// A sequence of image files.
#[derive(Debug)]
pub struct ImageSequence {
    paths: Vec<PathBuf>,
    next: usize,
    channel: Channel,
    info: SourceInfo,
}

impl ImageSequence {
    fn new(name: &str, paths: Vec<PathBuf>, channel: Channel, notes: Vec<String>) -> Result<Self> {
        let first = paths.first().ok_or_else(|| FootageError::Source(format!("{name}: no images")))?;
        let image = read_image(first, channel)?;
        let info = SourceInfo {
            name: name.to_string(),
            kind: "images",
            width: image.width,
            height: image.height,
            bits: image.bits(),
            rate_hz: None,
            frames: Some(paths.len()),
            notes,
        };
        Ok(ImageSequence { paths, next: 0, channel, info })
    }

    fn sorted(mut paths: Vec<PathBuf>) -> Vec<PathBuf> {
        paths.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
        paths
    }

    fn folder(name: &str, dir: &Path, channel: Channel) -> Result<Self> {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| FootageError::File { path: name.into(), message: format!("cannot list the folder: {e}") })?;
        let files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_file()).collect();
        let total = files.len();
        let images = Self::sorted(files.into_iter().filter(|p| is_image_file(p)).collect());
        if images.is_empty() {
            return Err(FootageError::Source(format!(
                "{name}: the folder holds no images ({total} files, none of them PNG, TIFF, JPEG, PNM or BMP by content)"
            )));
        }
        let mut notes = Vec::new();
        if images.len() < total {
            notes.push(format!(
                "{name}: {} of its {total} files are not images and were passed over",
                total - images.len()
            ));
        }
        Self::new(name, images, channel, notes)
    }

    fn glob(pattern: &str, channel: Channel) -> Result<Self> {
        let matches = glob::glob(pattern)
            .map_err(|e| FootageError::Source(format!("{pattern}: not a valid glob pattern: {e}")))?;
        let files: Vec<PathBuf> = matches.filter_map(std::result::Result::ok).filter(|p| p.is_file()).collect();
        if files.is_empty() {
            return Err(FootageError::Source(format!("{pattern}: the glob matches no file")));
        }
        let total = files.len();
        let images = Self::sorted(files.into_iter().filter(|p| is_image_file(p)).collect());
        if images.is_empty() {
            return Err(FootageError::Source(format!("{pattern}: none of the {total} matching files is an image")));
        }
        let mut notes = Vec::new();
        if images.len() < total {
            notes.push(format!(
                "{pattern}: {} of the {total} matching files are not images and were passed over",
                total - images.len()
            ));
        }
        Self::new(pattern, images, channel, notes)
    }
}

impl FrameSource for ImageSequence {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Option<Result<SourceFrame>> {
        let index = self.next;
        let path = self.paths.get(index)?;
        self.next += 1;
        let frame_err = |message: String| FootageError::Frame {
            source_name: format!("{} ({})", self.info.name, path.display()),
            frame: index,
            message,
        };
        Some(match read_image(path, self.channel) {
            Err(FootageError::File { message, .. }) => Err(frame_err(message)),
            Err(e) => Err(e),
            Ok(image) if image.width != self.info.width || image.height != self.info.height => Err(frame_err(format!(
                "the image is {} x {}, the sequence's first {} x {}",
                image.width, image.height, self.info.width, self.info.height
            ))),
            Ok(image) if image.bits() != self.info.bits => Err(frame_err(format!(
                "the image has {} bits per pixel, the sequence's first {}",
                image.bits(),
                self.info.bits
            ))),
            Ok(image) => Ok(SourceFrame { index, image, timestamp_us: None }),
        })
    }
}

/// ffmpeg's messages: the stream header parsed from them, and the last lines for errors.
#[derive(Debug, Default)]
struct FfmpegLog {
    lines: VecDeque<String>,
    /// The input video's pixel format (`gray`, `yuv420p10le`, …), as ffmpeg names it.
    input_pix_fmt: Option<String>,
    /// ffmpeg has begun describing its output.
    in_output: bool,
    /// (width, height, fps) of the raw output stream, once ffmpeg has said it.
    output: Option<(usize, usize, Option<f64>)>,
    duration_s: Option<f64>,
}

fn parse_output_stream(line: &str) -> Option<(usize, usize, Option<f64>)> {
    if !line.contains("Video: rawvideo") {
        return None;
    }
    let size = line.split([' ', ',']).find_map(|t| {
        let (w, h) = t.split_once('x')?;
        Some((w.parse::<usize>().ok()?, h.parse::<usize>().ok()?))
    })?;
    let words: Vec<&str> = line.split([' ', ',']).filter(|t| !t.is_empty()).collect();
    let fps = words.windows(2).find(|w| w[1] == "fps").and_then(|w| w[0].parse::<f64>().ok());
    Some((size.0, size.1, fps))
}

/// The pixel format of a `Stream #0:0: Video: codec (…), pix_fmt(…), WxH, …` line.
fn parse_stream_pix_fmt(line: &str) -> Option<String> {
    let rest = line.split_once("Video: ")?.1;
    // Parenthesised details hold commas of their own: leave them out, then take field 2.
    let mut flat = String::with_capacity(rest.len());
    let mut depth = 0usize;
    for ch in rest.chars() {
        match ch {
            '(' => depth += 1,
            ')' => depth = depth.saturating_sub(1),
            _ if depth == 0 => flat.push(ch),
            _ => {}
        }
    }
    let fmt = flat.split(',').nth(1)?.trim();
    (!fmt.is_empty() && !fmt.contains(' ')).then(|| fmt.to_string())
}

fn parse_duration(line: &str) -> Option<f64> {
    let rest = line.trim().strip_prefix("Duration: ")?;
    let hms = rest.split(',').next()?;
    let mut parts = hms.split(':');
    let (h, m, s) =
        (parts.next()?.parse::<f64>().ok()?, parts.next()?.parse::<f64>().ok()?, parts.next()?.parse::<f64>().ok()?);
    Some(h * 3600.0 + m * 60.0 + s)
}

/// Is the pixel format deeper than 8 bits per sample?
fn is_deep(pix_fmt: &str) -> bool {
    [
        "9le", "9be", "10le", "10be", "12le", "12be", "14le", "14be", "16le", "16be", "48le", "48be", "64le", "64be",
        "gray16", "f32",
    ]
    .iter()
    .any(|s| pix_fmt.contains(s))
}

/// A video file or live stream, decoded by an ffmpeg child process.
pub struct FfmpegSource {
    child: Child,
    /// Whole frames from the thread that drains ffmpeg's pipe.
    frames: mpsc::Receiver<Piped>,
    log: Arc<Mutex<FfmpegLog>>,
    info: SourceInfo,
    next: usize,
    first_at: Option<Instant>,
    ended: bool,
}

/// What the pipe's reader thread hands over.
enum Piped {
    /// One frame's bytes and when they had all arrived.
    Frame(Vec<u8>, Instant),
    /// The pipe closed after this many bytes of a frame (0: cleanly between frames).
    End(usize),
    Failed(std::io::Error),
}

/// Frames read from ffmpeg's pipe ahead of the caller, so that ffmpeg never waits while a
/// frame is detected. The channel holds a few frames: memory stays bounded.
#[allow(clippy::needless_pass_by_value)] // owned by the thread: dropped, it closes the channel
fn drain_pipe(mut stdout: ChildStdout, frame_bytes: usize, frames: mpsc::SyncSender<Piped>) {
    loop {
        let mut buf = vec![0u8; frame_bytes];
        let mut got = 0;
        while got < frame_bytes {
            match stdout.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(k) => got += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => {
                    let _ = frames.send(Piped::Failed(e));
                    return;
                }
            }
        }
        if got < frame_bytes {
            let _ = frames.send(Piped::End(got));
            return;
        }
        if frames.send(Piped::Frame(buf, Instant::now())).is_err() {
            return;
        }
    }
}

/// Widens the pipe to the system's largest (usually 1 MiB): with the default 64 KiB ffmpeg
/// stops some twenty times per megapixel frame, which costs a third of its decoding time.
fn widen_pipe(stdout: &ChildStdout) {
    #[cfg(target_os = "linux")]
    {
        let max = std::fs::read_to_string("/proc/sys/fs/pipe-max-size")
            .ok()
            .and_then(|s| s.trim().parse::<usize>().ok())
            .unwrap_or(1 << 20);
        // Best effort: a smaller pipe is only slower.
        let _ = rustix::pipe::fcntl_setpipe_size(stdout, max.min(16 << 20));
    }
    #[cfg(not(target_os = "linux"))]
    let _ = stdout;
}

impl std::fmt::Debug for FfmpegSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FfmpegSource").field("info", &self.info).field("next", &self.next).finish_non_exhaustive()
    }
}

impl FfmpegSource {
    /// Starts ffmpeg on `spec` and waits (up to 30 s for live streams) for it to say the
    /// frame size.
    pub fn open(spec: &str, channel: Channel, live: bool) -> Result<Self> {
        // Decoded as 8-bit first; a file whose video is deeper (ffmpeg names its pixel format
        // before it starts) is opened again as 16-bit. Live streams stay 8-bit: a restart
        // would lose their first frames.
        let (mut child, mut stdout, mut log) = Self::start(spec, channel, live, false)?;
        let mut deep = false;
        let input_is_deep =
            log.lock().unwrap_or_else(std::sync::PoisonError::into_inner).input_pix_fmt.as_deref().is_some_and(is_deep);
        if input_is_deep && !live {
            let _ = child.kill();
            let _ = child.wait();
            (child, stdout, log) = Self::start(spec, channel, live, true)?;
            deep = true;
        }
        let l = log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let Some((width, height, fps)) = l.output else {
            return Err(FootageError::Source("ffmpeg: the output stream vanished".into()));
        };
        let frames = match (l.duration_s, fps) {
            (Some(d), Some(f)) if !live => Some((d * f).round() as usize),
            _ => None,
        };
        drop(l);
        let info = SourceInfo {
            name: spec.to_string(),
            kind: if live { "live" } else { "video" },
            width,
            height,
            bits: if deep { 16 } else { 8 },
            rate_hz: fps,
            frames,
            notes: Vec::new(),
        };
        widen_pipe(&stdout);
        let frame_bytes = width * height * if deep { 2 } else { 1 };
        let (to_caller, frames) = mpsc::sync_channel(3);
        std::thread::spawn(move || drain_pipe(stdout, frame_bytes, to_caller));
        Ok(FfmpegSource { child, frames, log, info, next: 0, first_at: None, ended: false })
    }

    /// Runs ffmpeg on `spec` writing `gray` (or, `deep`, `gray16le`) frames to a pipe, and
    /// waits (up to 30 s for live streams) for it to say the frame size.
    fn start(
        spec: &str,
        channel: Channel,
        live: bool,
        deep: bool,
    ) -> Result<(Child, ChildStdout, Arc<Mutex<FfmpegLog>>)> {
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-hide_banner", "-nostdin", "-nostats", "-v", "info"]);
        if live {
            // Probe half a second, not ffmpeg's 5 MB: a camera's low-rate stream would
            // otherwise give its first frame only after tens of seconds.
            cmd.args([
                "-fflags",
                "nobuffer",
                "-flags",
                "low_delay",
                "-probesize",
                "500000",
                "-analyzeduration",
                "500000",
            ]);
        }
        match spec.strip_prefix("v4l2:") {
            Some(device) => cmd.args(["-f", "v4l2", "-i", device]),
            None => cmd.args(["-i", spec]),
        };
        cmd.args(["-map", "0:v:0"]);
        let channel_filter = match channel {
            Channel::Luminance => None,
            Channel::Red => Some("extractplanes=r"),
            Channel::Green => Some("extractplanes=g"),
            Channel::Blue => Some("extractplanes=b"),
        };
        if let Some(f) = channel_filter {
            cmd.args(["-vf", &format!("format={},{f}", if deep { "gbrp16le" } else { "gbrp" })]);
        }
        cmd.args(["-f", "rawvideo", "-pix_fmt", if deep { "gray16le" } else { "gray" }, "pipe:1"]);
        cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
        let mut child = cmd.spawn().map_err(|e| FootageError::NoFfmpeg(format!("ffmpeg: {e}")))?;
        let stdout = child.stdout.take().ok_or_else(|| FootageError::Source("ffmpeg: no output pipe".into()))?;
        let stderr = child.stderr.take().ok_or_else(|| FootageError::Source("ffmpeg: no error pipe".into()))?;
        let log = Arc::new(Mutex::new(FfmpegLog::default()));
        let (said_size, size_known) = mpsc::channel::<()>();
        {
            let log = Arc::clone(&log);
            std::thread::spawn(move || {
                let mut said = Some(said_size);
                for line in BufReader::new(stderr).lines() {
                    let Ok(line) = line else { break };
                    let mut l = log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                    if l.duration_s.is_none() {
                        l.duration_s = parse_duration(&line);
                    }
                    if line.starts_with("Output #") {
                        l.in_output = true;
                    }
                    if !l.in_output && l.input_pix_fmt.is_none() {
                        l.input_pix_fmt = parse_stream_pix_fmt(&line);
                    }
                    if l.in_output
                        && l.output.is_none()
                        && let Some(o) = parse_output_stream(&line)
                    {
                        l.output = Some(o);
                        if let Some(s) = said.take() {
                            let _ = s.send(());
                        }
                    }
                    l.lines.push_back(line);
                    if l.lines.len() > 30 {
                        l.lines.pop_front();
                    }
                }
                // ffmpeg ended: whoever waits for the size stops waiting.
                drop(said);
            });
        }
        let wait = if live { Duration::from_secs(30) } else { Duration::from_secs(60) };
        let _ = size_known.recv_timeout(wait);
        let l = log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if l.output.is_none() {
            let said: Vec<String> = l.lines.iter().rev().take(4).rev().cloned().collect();
            drop(l);
            let _ = child.kill();
            let _ = child.wait();
            let what = if live {
                "ffmpeg could not open it as a live stream"
            } else {
                "not an image, and ffmpeg cannot read it as a video"
            };
            return Err(FootageError::File { path: spec.into(), message: format!("{what}: {}", said.join(" | ")) });
        }
        drop(l);
        Ok((child, stdout, log))
    }

    fn failure(&mut self, index: usize, what: &str) -> FootageError {
        let status = self.child.wait().ok();
        let l = self.log.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let said: Vec<String> = l.lines.iter().rev().take(3).rev().cloned().collect();
        FootageError::Frame {
            source_name: self.info.name.clone(),
            frame: index,
            message: format!(
                "{what} (ffmpeg {}: {})",
                status.map_or_else(|| "ended".to_string(), |s| s.to_string()),
                said.join(" | ")
            ),
        }
    }
}

impl FrameSource for FfmpegSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Option<Result<SourceFrame>> {
        if self.ended {
            return None;
        }
        let index = self.next;
        let (buf, arrived) = match self.frames.recv() {
            Ok(Piped::Frame(buf, arrived)) => (buf, arrived),
            Ok(Piped::Failed(e)) => {
                self.ended = true;
                return Some(Err(self.failure(index, &format!("reading ffmpeg's output: {e}"))));
            }
            Ok(Piped::End(got)) => {
                self.ended = true;
                let status = self.child.wait().ok();
                if got == 0 && status.is_some_and(|s| s.success()) {
                    return None;
                }
                let what = if got == 0 { "the stream broke off" } else { "the last frame is cut short" };
                return Some(Err(self.failure(index, what)));
            }
            Err(_) => {
                self.ended = true;
                return Some(Err(self.failure(index, "the pipe's reader stopped")));
            }
        };
        self.next += 1;
        let first = *self.first_at.get_or_insert(arrived);
        let timestamp_us = (self.info.kind == "live").then(|| arrived.duration_since(first).as_micros() as u64);
        let (w, h) = (self.info.width, self.info.height);
        let image = if self.info.bits > 8 {
            GreyImage::from_u16(w, h, buf.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect())
        } else {
            GreyImage::from_u8(w, h, buf)
        };
        image.map(|image| Ok(SourceFrame { index, image, timestamp_us }))
    }
}

impl Drop for FfmpegSource {
    fn drop(&mut self) {
        if !self.ended {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["cam1.10", "cam1.9", "cam1.100", "cam1.09a", "a"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["a", "cam1.9", "cam1.09a", "cam1.10", "cam1.100"]);
    }

    #[test]
    fn ffmpeg_lines() {
        let l = "  Stream #0:0: Video: rawvideo (Y800 / 0x30303859), gray, 640x480 [SAR 1:1 DAR 4:3], q=2-31, 73728 kb/s, 25 fps, 25 tbn";
        assert_eq!(parse_output_stream(l), Some((640, 480, Some(25.0))));
        assert_eq!(parse_duration("  Duration: 00:01:02.50, start: 0.000000, bitrate: 1 kb/s"), Some(62.5));
        let input = "  Stream #0:0(und): Video: h264 (High 10) (avc1 / 0x31637661), yuv420p10le(tv, bt709, progressive), 1920x1080 [SAR 1:1 DAR 16:9], 25 fps";
        assert_eq!(parse_stream_pix_fmt(input).as_deref(), Some("yuv420p10le"));
        let ffv1 = "  Stream #0:0: Video: ffv1 (FFV1 / 0x31564646), gray16le, 604x288, SAR 1:1 DAR 151:72, 100 fps";
        assert_eq!(parse_stream_pix_fmt(ffv1).as_deref(), Some("gray16le"));
        assert_eq!(parse_stream_pix_fmt("  Duration: 00:00:01.00"), None);
        assert!(is_deep("yuv420p10le") && is_deep("gray16le") && !is_deep("yuv420p") && !is_deep("gray"));
    }
}
