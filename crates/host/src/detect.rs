//! `primas detect`: real cameras' footage → the box's detection → the same recording `record`
//! makes, so `calibrate`, `reconstruct`, `export`, `info` and `--live` work unchanged.
//!
//! One thread per camera reads its source ([`primas_footage::source`]), corrects each frame
//! ([`Preprocess`]) and detects its markers with the firmware core's code ([`Detector`]);
//! the main thread pairs the cameras' frames by index (shifted by `--offset`) and stores
//! them with the [`Recorder`]. Centres are stored at the firmware's full Q16 precision, or
//! with `--wire-precision` exactly as the box's 15-bit wire sends them.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use primas_firmware_core::wire::{CameraDescription, MAX_CAMERAS, StreamDescription, WireMarker, scale_factor};
use primas_footage::detect::Rejected;
use primas_footage::preprocess::{mask_from_image, median_background};
use primas_footage::{
    Channel, DetectOptions, Detected, Detector, FrameSource, GreyImage, Preprocess, Roi, Threshold, open_source,
    read_image,
};

use crate::log::{CameraCentres, Centre};
use crate::record::{RecordOptions, Recorder};

/// A background to subtract.
#[derive(Clone, Debug, PartialEq)]
pub enum Background {
    /// The per-pixel median of this many frames spread through each camera's footage.
    Frames(usize),
    /// An image file per camera (or one for all).
    Files(Vec<PathBuf>),
}

/// Everything `primas detect` is asked to do.
#[derive(Clone, Debug)]
pub struct DetectSettings {
    /// One SOURCE per camera, in camera order.
    pub sources: Vec<String>,
    pub channel: Channel,
    /// Per camera: its frame k is the recording's frame k + offset.
    pub offsets: Vec<i64>,
    /// Frame rate; default the first video's, else 100 Hz.
    pub rate_hz: Option<f64>,
    /// Per camera.
    pub detect: Vec<DetectOptions>,
    pub background: Option<Background>,
    /// One mask file for all cameras or one per camera; non-zero pixels are ignored.
    pub masks: Vec<PathBuf>,
    /// One region for all cameras or one per camera.
    pub rois: Vec<Roi>,
    pub highpass: Option<usize>,
    /// Store a bad frame as a missing camera packet (counted) instead of stopping.
    pub skip_bad: bool,
    /// Store centres as the box's 15-bit wire would (bit-identical to `record`).
    pub wire_precision: bool,
    /// Frames, cameras, live, annotations, progress: as for `record`.
    pub record: RecordOptions,
}

/// What `detect` did, per camera and in all.
#[derive(Clone, Debug, Default)]
pub struct DetectSummary {
    pub out: PathBuf,
    pub frames: u64,
    pub seconds: f64,
    pub cameras: Vec<CameraSummary>,
    /// Warnings for the user (frames cut, files passed over).
    pub notes: Vec<String>,
    /// Why it ended.
    pub ended: String,
    pub live: Option<crate::record::LiveReport>,
}

/// One camera's part of a [`DetectSummary`].
#[derive(Clone, Debug, Default)]
pub struct CameraSummary {
    pub source: String,
    pub width: usize,
    pub height: usize,
    pub bits: u8,
    pub markers: u64,
    pub frames: u64,
    /// The smallest and largest threshold used (they differ with `auto`).
    pub threshold: Option<(u16, u16)>,
    pub rejected: Rejected,
    /// Frames stored as missing: bad (with `--skip-bad`), late (live) or before the offset.
    pub bad_frames: u64,
    pub late_frames: u64,
    /// Frames of the firmware's capacity overflow flags.
    pub overflow_frames: u64,
}

impl DetectSummary {
    pub fn describe(&self) -> String {
        use std::fmt::Write as _;
        let mut s = format!(
            "detected {} frames from {} cameras in {:.1} s = {:.0} frames/s into {}; ended: {}",
            self.frames,
            self.cameras.len(),
            self.seconds,
            self.frames as f64 / self.seconds.max(1e-9),
            self.out.display(),
            self.ended
        );
        for (c, cam) in self.cameras.iter().enumerate() {
            let t = cam
                .threshold
                .map_or_else(|| "-".to_string(), |(a, b)| if a == b { a.to_string() } else { format!("{a}..{b}") });
            let _ = write!(
                s,
                "\n  camera {c}: {} ({} x {}, {} bit): {:.1} markers per frame, threshold {t}; rejected {} by area, {} by aspect, {} saturated; {} bad, {} late, {} overflowing frames",
                cam.source,
                cam.width,
                cam.height,
                cam.bits,
                cam.markers as f64 / cam.frames.max(1) as f64,
                cam.rejected.area,
                cam.rejected.aspect,
                cam.rejected.saturated,
                cam.bad_frames,
                cam.late_frames,
                cam.overflow_frames
            );
        }
        for n in &self.notes {
            let _ = write!(s, "\nnote: {n}");
        }
        if let Some(l) = &self.live {
            let _ = write!(s, "\n{}", l.describe());
        }
        s
    }
}

/// `n` values from a list of one (for every camera) or one per camera.
fn per_camera<T: Clone>(what: &str, values: &[T], n: usize) -> Result<Vec<Option<T>>> {
    match values.len() {
        0 => Ok(vec![None; n]),
        1 => Ok(vec![Some(values[0].clone()); n]),
        k if k == n => Ok(values.iter().cloned().map(Some).collect()),
        k => bail!("{what}: {k} given for {n} cameras (give one for all, or one per camera)"),
    }
}

/// One camera's frame as the worker hands it over.
struct Message {
    /// The recording's frame index.
    frame: u64,
    result: std::result::Result<(Detected, Option<u64>), String>,
}

/// The background of a camera from `n` frames spread through its footage.
fn background_of(spec: &str, channel: Channel, n: usize, frames_hint: Option<usize>) -> Result<Vec<u16>> {
    let mut source = open_source(spec, channel)?;
    if source.info().kind == "live" {
        bail!("--background {n}: a live source has no footage to take it from; give --background FILE");
    }
    let step = frames_hint.map_or(1, |f| (f / n.max(1)).max(1));
    let mut frames: Vec<GreyImage> = Vec::new();
    let mut k = 0usize;
    while let Some(frame) = source.next_frame() {
        if k.is_multiple_of(step)
            && let Ok(f) = frame
        {
            frames.push(f.image);
            if frames.len() >= n {
                break;
            }
        }
        k += 1;
    }
    Ok(median_background(&frames)?)
}

/// Runs `primas detect`.
pub fn detect(settings: &DetectSettings, out: &std::path::Path) -> Result<DetectSummary> {
    let n = settings.sources.len();
    if n == 0 {
        bail!("give at least one --camera SOURCE");
    }
    if n > MAX_CAMERAS {
        bail!("{n} cameras: a recording holds at most {MAX_CAMERAS}");
    }
    let offsets = if settings.offsets.is_empty() { vec![0; n] } else { settings.offsets.clone() };
    let detect_options = per_camera("--threshold/--method", &settings.detect, n)?;
    let masks = per_camera("--mask", &settings.masks, n)?;
    let rois = per_camera("--roi", &settings.rois, n)?;
    let background_files = match &settings.background {
        Some(Background::Files(f)) => per_camera("--background", f, n)?,
        _ => vec![None; n],
    };
    // Open every source first, all at once: a bad one is named before anything is written,
    // and live streams all start listening together (one opened after another would miss
    // the first frames of the others, and pairing by index would pair different moments).
    let opened: Vec<Result<Box<dyn FrameSource>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = settings
            .sources
            .iter()
            .enumerate()
            .map(|(c, spec)| {
                let channel = settings.channel;
                scope.spawn(move || open_source(spec, channel).with_context(|| format!("camera {c} ({spec})")))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow!("opening a source panicked")))).collect()
    });
    let mut sources: Vec<Box<dyn FrameSource>> = Vec::with_capacity(n);
    let mut notes = Vec::new();
    for s in opened {
        let s = s?;
        notes.extend(s.info().notes.iter().cloned());
        sources.push(s);
    }
    let live = sources.iter().any(|s| s.info().kind == "live");
    let rate_hz = settings.rate_hz.or_else(|| sources.iter().find_map(|s| s.info().rate_hz)).unwrap_or(100.0);
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("--rate {rate_hz}: must be a positive number of frames per second");
    }
    // Each camera's corrections and detector.
    let mut workers = Vec::with_capacity(n);
    let mut details = Vec::with_capacity(n);
    for (c, source) in sources.into_iter().enumerate() {
        let info = source.info().clone();
        let name = || format!("camera {c} ({})", info.name);
        let options = detect_options[c].unwrap_or_default();
        let detector = Detector::new(options).with_context(name)?;
        let mut pre = Preprocess { highpass: settings.highpass, roi: rois[c], ..Preprocess::default() };
        if let Some(path) = &masks[c] {
            let m = read_image(path, Channel::Luminance).with_context(|| format!("{}: --mask", name()))?;
            pre.mask = Some(mask_from_image(&m));
        }
        match &settings.background {
            Some(Background::Frames(k)) => {
                pre.background = Some(background_of(&info.name, settings.channel, *k, info.frames).with_context(name)?);
            }
            Some(Background::Files(_)) => {
                if let Some(path) = &background_files[c] {
                    let b =
                        read_image(path, Channel::Luminance).with_context(|| format!("{}: --background", name()))?;
                    pre.background = Some(b.to_u16());
                }
            }
            None => {}
        }
        pre.check(info.width, info.height).with_context(name)?;
        details.push(serde_json::json!({
            "source": info.name,
            "source_kind": info.kind,
            "threshold": match options.threshold { Threshold::Fixed(t) => serde_json::json!(t), Threshold::Auto { k } => serde_json::json!(format!("auto:{k}")) },
            "ring_floor": options.floor.map_or_else(|| serde_json::json!("auto"), |f| serde_json::json!(f)),
            "connectivity": match options.connectivity { primas_firmware_core::Connectivity::Four => 4, primas_firmware_core::Connectivity::Eight => 8 },
            "background": match &settings.background { Some(Background::Frames(k)) => serde_json::json!(format!("median of {k} frames")), Some(Background::Files(_)) => serde_json::json!(background_files[c].as_ref().map(|p| p.display().to_string())), None => serde_json::Value::Null },
            "mask": masks[c].as_ref().map(|p| p.display().to_string()),
            "roi": rois[c].map(|r| [r.x, r.y, r.width, r.height]),
            "highpass": settings.highpass,
            "min_area": options.min_area,
            "max_area": options.max_area,
            "max_aspect": options.max_aspect,
            "saturated": options.saturated,
            "precision": if settings.wire_precision { "wire" } else { "q16" },
        }));
        workers.push((source, pre, detector, info));
    }
    // The recording's length where every source's length is known: the shortest wins.
    let lengths: Vec<Option<i64>> =
        workers.iter().zip(&offsets).map(|((_, _, _, i), &o)| i.frames.map(|f| f as i64 + o)).collect();
    let known_total = if lengths.iter().all(Option::is_some) { lengths.iter().flatten().min().copied() } else { None };
    if let Some(total) = known_total {
        if total <= 0 {
            bail!("with these offsets no frame has every camera");
        }
        for (c, l) in lengths.iter().enumerate() {
            if let Some(l) = l
                && *l > total
            {
                notes.push(format!(
                    "camera {c}: its last {} frames were cut (the shortest camera has {total} frames)",
                    l - total
                ));
            }
        }
    }
    let limit = match (known_total, settings.record.frames) {
        (Some(t), Some(f)) => Some((t as u64).min(f)),
        (t, f) => t.map(|t| t as u64).or(f),
    };

    // The workers: read, correct, detect, hand over.
    let stop = Arc::new(AtomicBool::new(false));
    let late: Vec<Arc<AtomicU64>> = (0..n).map(|_| Arc::new(AtomicU64::new(0))).collect();
    let mut receivers: Vec<Receiver<Message>> = Vec::with_capacity(n);
    let mut cams: Vec<CameraSummary> = Vec::with_capacity(n);
    let mut handles = Vec::with_capacity(n);
    for (c, (mut source, pre, mut detector, info)) in workers.into_iter().enumerate() {
        let (tx, rx): (SyncSender<Message>, Receiver<Message>) = mpsc::sync_channel(4);
        receivers.push(rx);
        cams.push(CameraSummary {
            source: info.name.clone(),
            width: info.width,
            height: info.height,
            bits: info.bits,
            ..CameraSummary::default()
        });
        let (stop, late, offset, is_live) = (Arc::clone(&stop), Arc::clone(&late[c]), offsets[c], info.kind == "live");
        let first_check = detector.options().threshold;
        handles.push(std::thread::spawn(move || {
            let mut checked = false;
            while !stop.load(Ordering::Relaxed) {
                let Some(next) = source.next_frame() else { break };
                let result = next.map_err(|e| e.to_string()).and_then(|f| {
                    let index = f.index as i64 + offset;
                    let image = pre.apply(&f.image);
                    if !checked {
                        checked = true;
                        check_depth(&image, first_check)?;
                    }
                    detector.detect(&image).map(|d| (index, d, f.timestamp_us)).map_err(|e| e.to_string())
                });
                let message = match result {
                    Ok((index, _, _)) if index < 0 => continue, // before the recording starts
                    Ok((index, d, t)) => Message { frame: index as u64, result: Ok((d, t)) },
                    Err(e) => Message { frame: u64::MAX, result: Err(e) },
                };
                if is_live {
                    match tx.try_send(message) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => {
                            late.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(TrySendError::Disconnected(_)) => break,
                    }
                } else if tx.send(message).is_err() {
                    break;
                }
            }
        }));
    }

    crate::record::install_interrupt_handler();
    let mut recorder = Recorder::for_options(out, &RecordOptions { frames: limit, ..settings.record.clone() })?;
    let bar = if settings.record.progress {
        let b = limit.map_or_else(indicatif::ProgressBar::new_spinner, indicatif::ProgressBar::new);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} frames {per_sec} ETA {eta} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let started = Instant::now();
    let period_us = 1e6 / rate_hz;
    let wait_live = Duration::from_secs_f64((3.0 / rate_hz).max(0.5));
    let mut pending: Vec<Option<Message>> = (0..n).map(|_| None).collect();
    let mut described = false;
    let mut error: Option<anyhow::Error> = None;
    let mut ended = String::from("every frame detected");
    let mut stored = 0u64;
    let mut frame: u64 = 0;
    'frames: loop {
        if limit.is_some_and(|l| frame >= l) {
            if settings.record.frames.is_some_and(|f| f == frame) {
                ended = format!("{frame} frames recorded");
            }
            break;
        }
        if crate::record::interrupted() {
            ended = "interrupted (Ctrl-C)".into();
            break;
        }
        let mut slots: Vec<Option<(Detected, Option<u64>)>> = Vec::with_capacity(n);
        for c in 0..n {
            // This camera's message for `frame`: pending, or the next ones (late ones passed over).
            let message = loop {
                let m = if let Some(m) = pending[c].take() {
                    m
                } else {
                    {
                        let got = if live {
                            receivers[c].recv_timeout(wait_live)
                        } else {
                            receivers[c].recv().map_err(|_| RecvTimeoutError::Disconnected)
                        };
                        match got {
                            Ok(m) => m,
                            Err(RecvTimeoutError::Timeout) => {
                                cams[c].late_frames += 1;
                                break None;
                            }
                            Err(RecvTimeoutError::Disconnected) => {
                                if i64::try_from(frame).unwrap_or(i64::MAX) < offsets[c] {
                                    break None;
                                }
                                ended =
                                    format!("camera {c} ({}) ended after frame {}", cams[c].source, frame as i64 - 1);
                                break 'frames;
                            }
                        }
                    }
                };
                if m.result.is_err() || m.frame == frame {
                    break Some(m);
                }
                if m.frame > frame {
                    pending[c] = Some(m);
                    break None;
                }
                cams[c].late_frames += 1; // an older frame than the recording's
            };
            match message.map(|m| m.result) {
                Some(Ok(d)) => slots.push(Some(d)),
                Some(Err(e)) if settings.skip_bad => {
                    eprintln!("warning: camera {c}: {e}; stored as missing (--skip-bad)");
                    cams[c].bad_frames += 1;
                    slots.push(None);
                }
                Some(Err(e)) => {
                    error = Some(anyhow!("camera {c}: {e} (--skip-bad stores such frames as missing)"));
                    ended = format!("camera {c}'s frame {frame} is bad");
                    break 'frames;
                }
                None => slots.push(None),
            }
        }
        if !described {
            described = true;
            let mut d = StreamDescription {
                rate_millihz: (rate_hz * 1000.0).round() as u32,
                camera_count: n as u8,
                ..StreamDescription::default()
            };
            for (c, slot) in d.cameras.iter_mut().take(n).enumerate() {
                let threshold = slots[c].as_ref().map_or(0, |(det, _)| det.threshold);
                let method = detect_options[c].unwrap_or_default().method;
                *slot = CameraDescription::new(
                    cams[c].width as u16,
                    cams[c].height as u16,
                    threshold,
                    method,
                    cams[c].bits,
                );
            }
            recorder.describe(d, details.clone())?;
        }
        let timestamp_us = if live {
            slots.iter().flatten().filter_map(|(_, t)| *t).max().unwrap_or((frame as f64 * period_us).round() as u64)
        } else {
            (frame as f64 * period_us).round() as u64
        };
        let centres: Vec<Option<CameraCentres>> = slots
            .into_iter()
            .enumerate()
            .map(|(c, slot)| {
                slot.map(|(det, _)| {
                    let cam = &mut cams[c];
                    cam.frames += 1;
                    cam.markers += det.markers.len() as u64;
                    cam.rejected.add(&det.rejected);
                    cam.overflow_frames += u64::from(det.status != 0);
                    cam.threshold =
                        Some(cam.threshold.map_or((det.threshold, det.threshold), |(a, b)| {
                            (a.min(det.threshold), b.max(det.threshold))
                        }));
                    let (ax, ay) = (scale_factor(cam.width as u16), scale_factor(cam.height as u16));
                    let markers = det
                        .markers
                        .iter()
                        .map(|m| {
                            if settings.wire_precision {
                                let w = WireMarker::scaled(m.x_q16, m.y_q16, m.area, m.flags, ax, ay);
                                Centre(f64::from(w.x) / f64::from(ax), f64::from(w.y) / f64::from(ay), w.area, w.flags)
                            } else {
                                Centre(m.x(), m.y(), m.area.min(u32::from(u16::MAX)) as u16, m.flags & 0x0f)
                            }
                        })
                        .collect();
                    CameraCentres { status: det.status, markers }
                })
            })
            .collect();
        recorder.store_centres(frame as u32, timestamp_us, centres)?;
        stored += 1;
        bar.inc(1);
        frame += 1;
    }
    bar.finish_and_clear();
    stop.store(true, Ordering::Relaxed);
    drop(receivers); // unblocks workers waiting to hand over
    for h in handles {
        let _ = h.join();
    }
    for (c, l) in late.iter().enumerate() {
        cams[c].late_frames += l.load(Ordering::Relaxed);
    }
    if !described {
        // Not one frame: still a valid file that says what it is.
        let d = StreamDescription {
            rate_millihz: (rate_hz * 1000.0).round() as u32,
            camera_count: n as u8,
            ..StreamDescription::default()
        };
        recorder.describe(d, details.clone())?;
    }
    // The final description carries what each camera's detection did.
    for (detail, cam) in details.iter_mut().zip(&cams) {
        if let Some(o) = detail.as_object_mut() {
            o.insert("threshold_used".into(), serde_json::json!(cam.threshold.map(|(a, b)| [a, b])));
            o.insert("rejected".into(), serde_json::json!(cam.rejected));
            o.insert("bad_frames".into(), serde_json::json!(cam.bad_frames));
            o.insert("late_frames".into(), serde_json::json!(cam.late_frames));
        }
    }
    recorder.set_camera_details(details);
    let (_, live_report) = recorder.finish_with_live()?;
    if let Some(e) = error {
        return Err(e.context(format!("{} holds the {stored} frames before it", out.display())));
    }
    Ok(DetectSummary {
        out: out.to_path_buf(),
        frames: stored,
        seconds: started.elapsed().as_secs_f64(),
        cameras: cams,
        notes,
        ended,
        live: live_report,
    })
}

/// A fixed threshold that cannot be meant for these images: one of 8-bit size on 16-bit
/// images that most pixels exceed.
fn check_depth(image: &GreyImage, threshold: Threshold) -> std::result::Result<(), String> {
    let Threshold::Fixed(t) = threshold else { return Ok(()) };
    if image.bits() != 16 || t > 255 {
        return Ok(());
    }
    let n = image.width * image.height;
    let step = (n / 65_536).max(1);
    let (mut bright, mut total) = (0usize, 0usize);
    for i in (0..n).step_by(step) {
        total += 1;
        bright += usize::from(image.get(i) >= t);
    }
    if bright * 4 > total {
        return Err(format!(
            "threshold {t} looks like an 8-bit threshold on 16-bit images ({:.0} % of the pixels are above it): give a 16-bit value, or --threshold auto",
            100.0 * bright as f64 / total.max(1) as f64
        ));
    }
    Ok(())
}
