//! `primas record`: the wire stream → frames → an MCAP log.
//!
//! [`Recorder`] is the whole path from bytes to the log and knows nothing of where the bytes
//! come from; [`record_port`] and [`record_file`] feed it from a serial port or a capture.
//! Packets are decoded by firmware-core's own [`Decoder`], assembled into frames by frame
//! counter ([`Assembler`]), and written as they complete.

use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use primas_firmware_core::wire::{
    self, CentreMethod, Command, Decoder, FrameHeader, MAX_PACKET_BYTES, Packet, StreamDescription, WireMarker,
};

use crate::log::{
    self, CENTRES_SCHEMA, CameraCentres, CameraStream, Centre, CentresFrame, IMAGE_ANNOTATIONS_SCHEMA, LogWriter,
    RecordStatus, STATUS_SCHEMA, STREAM_SCHEMA, StreamInfo, Time,
};

/// Frames kept open waiting for late camera packets before they are stored as they are.
const OPEN_FRAMES: usize = 3;
/// Packets held while no stream description has arrived yet.
const MAX_HELD_PACKETS: usize = 4096;
/// A frame-counter jump beyond this is a discontinuity, not lost frames to record as missing.
const MAX_GAP_FRAMES: u32 = 1000;

/// One decoded camera packet.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraPacket {
    pub header: FrameHeader,
    pub markers: Vec<WireMarker>,
}

/// Assembles camera packets into frames by frame counter.
///
/// A frame is complete when every camera's packet has arrived; it is stored as it is (with the
/// missing cameras marked) once `OPEN_FRAMES` (3) newer frames are open. Whole frames that no
/// packet of arrived (a counter jump of up to `MAX_GAP_FRAMES`, 1000) are stored as all-missing.
#[derive(Clone, Debug)]
pub struct Assembler {
    cameras: usize,
    open: BTreeMap<u32, Vec<Option<CameraPacket>>>,
    /// The last frame counter stored.
    last: Option<u32>,
    pub late_packets: u64,
    pub restarts: u64,
    /// Frame counters jumped over (stored as all-missing frames up to `MAX_GAP_FRAMES`).
    pub skipped_frames: u64,
}

impl Assembler {
    pub fn new(cameras: usize) -> Self {
        Assembler { cameras, open: BTreeMap::new(), last: None, late_packets: 0, restarts: 0, skipped_frames: 0 }
    }

    /// Adds a packet; returns the frames it completed, oldest first.
    pub fn push(&mut self, packet: CameraPacket) -> Vec<(u32, Vec<Option<CameraPacket>>)> {
        let mut done = Vec::new();
        let (frame, camera) = (packet.header.frame, usize::from(packet.header.camera));
        if camera >= self.cameras {
            self.late_packets += 1; // a camera the description does not have: counted, not stored
            return done;
        }
        if let Some(last) = self.last
            && frame <= last
        {
            if last - frame > MAX_GAP_FRAMES {
                // The counter went backwards a long way: the box restarted.
                self.restarts += 1;
                done.extend(self.drain_all());
                self.last = None;
            } else {
                self.late_packets += 1;
                return done;
            }
        }
        let cameras = self.cameras;
        let slots = self.open.entry(frame).or_insert_with(|| vec![None; cameras]);
        if slots[camera].is_some() {
            self.late_packets += 1; // a duplicate
        } else {
            slots[camera] = Some(packet);
        }
        // Store complete frames at the front, and anything pushed out of the window.
        while let Some((&first, slots)) = self.open.first_key_value() {
            let complete = slots.iter().all(Option::is_some);
            if complete || self.open.len() > OPEN_FRAMES {
                let slots = self.open.remove(&first).unwrap_or_default();
                done.extend(self.store(first, slots));
            } else {
                break;
            }
        }
        done
    }

    /// Stores every open frame (at the end of the stream).
    pub fn drain_all(&mut self) -> Vec<(u32, Vec<Option<CameraPacket>>)> {
        let open = std::mem::take(&mut self.open);
        let mut done = Vec::new();
        for (frame, slots) in open {
            done.extend(self.store(frame, slots));
        }
        done
    }

    fn store(&mut self, frame: u32, slots: Vec<Option<CameraPacket>>) -> Vec<(u32, Vec<Option<CameraPacket>>)> {
        let mut out = Vec::new();
        if let Some(last) = self.last
            && frame > last + 1
        {
            self.skipped_frames += u64::from(frame - last - 1);
            if frame - last - 1 <= MAX_GAP_FRAMES {
                out.extend((last + 1..frame).map(|f| (f, vec![None; self.cameras])));
            }
        }
        self.last = Some(frame);
        out.push((frame, slots));
        out
    }
}

/// Bytes → decoded packets → assembled frames → the log.
pub struct Recorder {
    decoder: Box<Decoder<MAX_PACKET_BYTES>>,
    log: LogWriter,
    stream: Option<StreamDescription>,
    assembler: Option<Assembler>,
    held: VecDeque<CameraPacket>,
    status: RecordStatus,
    markers_per_camera: Vec<u64>,
    /// Also write `foxglove.ImageAnnotations` per camera.
    annotations: bool,
    last_timestamp_us: u64,
    first_frame: Option<u32>,
    /// Store at most this many frames (`--frames`).
    limit: Option<u64>,
    /// The live path (`--live`).
    live: Option<crate::live::Live>,
    /// When the bytes being fed were read from the link.
    received: Instant,
    /// Per camera: where its frames came from and how they were detected (`primas detect`).
    camera_details: Vec<serde_json::Value>,
    /// Centres (and annotations) in their protobuf form (`--log-format protobuf`): the
    /// messages reused frame after frame.
    protobuf: Option<(log::proto::CentresFrameProto, log::proto::ImageAnnotationsProto)>,
    /// The live path's points, in the centres' format.
    points_out: crate::tracks::TrackFrames,
}

/// The rig's camera file as the log stores it (message and metadata).
fn write_rig(log: &mut LogWriter, cameras: &[primas_calib::Camera]) -> Result<()> {
    let text = primas_calib::file::cameras_to_json(cameras);
    let value: serde_json::Value = serde_json::from_str(&text)?;
    log.write(log::TOPIC_CAMERAS, log::CAMERAS_SCHEMA, 0, &value)?;
    log.metadata("primas.rig", &BTreeMap::from([("cameras".to_string(), text)]))
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").field("log", &self.log).field("status", &self.status).finish_non_exhaustive()
    }
}

/// What the live path did in a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveReport {
    pub frames: u64,
    /// Frames a newer one replaced before the live thread was free for them (the log has them).
    pub skipped: u64,
    /// From the last byte of a frame's packets to its 3D points ready.
    pub ready: Option<crate::live::Latency>,
    /// From the last byte to the data packet written to a client (per client and frame).
    pub sent: Option<crate::live::Latency>,
    /// Per client: address, frames sent, frames dropped.
    pub clients: Vec<(String, u64, u64)>,
}

impl LiveReport {
    pub fn describe(&self) -> String {
        let lat = |l: &Option<crate::live::Latency>| {
            l.map_or_else(
                || "-".to_string(),
                |l| format!("median {:.3} ms, p99 {:.3} ms, max {:.3} ms", l.median_ms, l.p99_ms, l.max_ms),
            )
        };
        let mut s = format!(
            "live: {} frames reconstructed ({} skipped); last byte -> 3D ready: {}; last byte -> sent: {}",
            self.frames,
            self.skipped,
            lat(&self.ready),
            lat(&self.sent)
        );
        for (peer, sent, dropped) in &self.clients {
            let _ = write!(s, "\n  client {peer}: {sent} frames sent, {dropped} dropped");
        }
        s
    }
}

/// What a recording ended with.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordSummary {
    pub path: PathBuf,
    pub status: RecordStatus,
    pub cameras: usize,
    pub markers_per_camera: Vec<f64>,
    pub seconds: f64,
    /// Why it ended.
    pub ended: String,
    pub live: Option<LiveReport>,
}

impl RecordSummary {
    /// The end-of-recording lines.
    pub fn describe(&self) -> String {
        let s = &self.status;
        format!(
            "recorded {} frames from {} cameras ({} camera packets, {:.1} markers per camera per frame) in {:.1} s = {:.0} frames/s into {}\n\
             link: {} bytes, {} packets missing, {} rejected byte runs ({} CRC errors), {} late or duplicate packets, {} restarts, {} frames skipped{}; ended: {}",
            s.frames,
            self.cameras,
            s.packets,
            self.markers_per_camera.iter().sum::<f64>() / self.markers_per_camera.len().max(1) as f64,
            self.seconds,
            s.frames as f64 / self.seconds.max(1e-9),
            self.path.display(),
            s.bytes,
            s.missing_packets,
            s.rejected_fragments,
            s.crc_errors,
            s.late_packets,
            s.restarts,
            s.skipped_frames,
            if s.reconnects > 0 {
                format!(", the port reopened {} times ({:.1} s away)", s.reconnects, s.disconnected_ms as f64 / 1e3)
            } else {
                String::new()
            },
            self.ended
        ) + &self.live.as_ref().map(|l| format!("\n{}", l.describe())).unwrap_or_default()
    }
}

fn method_name(m: CentreMethod) -> &'static str {
    match m {
        CentreMethod::Binary => "binary",
        CentreMethod::Grey => "grey",
        CentreMethod::Edge => "edge",
        CentreMethod::Ring => "ring",
    }
}

/// The stream description as the log stores it.
pub fn stream_info(d: &StreamDescription) -> StreamInfo {
    StreamInfo {
        rate_hz: f64::from(d.rate_millihz) / 1000.0,
        cameras: d
            .cameras()
            .iter()
            .map(|c| CameraStream {
                width: c.width,
                height: c.height,
                alpha_x: c.alpha_x,
                alpha_y: c.alpha_y,
                threshold: c.threshold,
                method: method_name(c.method).to_string(),
                bits: c.bits,
                details: None,
            })
            .collect(),
    }
}

impl Recorder {
    pub fn new(log: LogWriter, annotations: bool) -> Self {
        Recorder {
            decoder: Box::default(),
            log,
            stream: None,
            assembler: None,
            held: VecDeque::new(),
            status: RecordStatus::default(),
            markers_per_camera: Vec::new(),
            annotations,
            last_timestamp_us: 0,
            first_frame: None,
            limit: None,
            live: None,
            received: Instant::now(),
            camera_details: Vec::new(),
            protobuf: None,
            points_out: crate::tracks::TrackFrames::default(),
        }
    }

    /// Stores the centres (and the live path's points) in `format`.
    #[must_use]
    pub fn with_format(mut self, format: LogFormat) -> Self {
        self.protobuf = (format == LogFormat::Protobuf).then(Default::default);
        self.points_out = crate::tracks::TrackFrames::new(format);
        self
    }

    /// The recorder `record` sets up from its options: the log at `out`, the frame limit, the
    /// rig's cameras and the live path.
    pub fn for_options(out: &Path, options: &RecordOptions) -> Result<Self> {
        Ok(Recorder::new(LogWriter::create(out)?, options.annotations)
            .with_format(options.log_format)
            .with_limit(options.frames)
            .with_cameras(options.cameras.as_deref())?
            .with_live(start_live(options)?))
    }

    /// Reconstructs every stored frame live as well (see [`crate::live`]).
    pub fn with_live(mut self, live: Option<crate::live::Live>) -> Self {
        self.live = live;
        self
    }

    /// Stores the rig's cameras in the log (topic and metadata), for the commands after.
    pub fn with_cameras(mut self, cameras: Option<&[primas_calib::Camera]>) -> Result<Self> {
        if let Some(c) = cameras {
            write_rig(&mut self.log, c)?;
        }
        Ok(self)
    }

    /// Stores at most `frames` frames; later ones are decoded and counted but not stored.
    pub fn with_limit(mut self, frames: Option<u64>) -> Self {
        self.limit = frames;
        self
    }

    pub fn status(&self) -> RecordStatus {
        self.status
    }

    /// Mean markers per camera packet so far, per camera.
    pub fn markers_per_camera(&self) -> Vec<f64> {
        let frames = self.status.frames.max(1) as f64;
        self.markers_per_camera.iter().map(|&n| n as f64 / frames).collect()
    }

    pub fn camera_count(&self) -> usize {
        self.assembler.as_ref().map_or(0, |a| a.cameras)
    }

    /// Feeds link bytes.
    pub fn feed(&mut self, bytes: &[u8]) -> Result<()> {
        self.feed_at(bytes, Instant::now())
    }

    /// Feeds link bytes read at `received` (the live path's latency starts there).
    pub fn feed_at(&mut self, bytes: &[u8], received: Instant) -> Result<()> {
        self.received = received;
        for &b in bytes {
            let packet = match self.decoder.push(b) {
                None => continue,
                // Rejected fragments are counted by the decoder; our own commands echoed
                // back on a loop-back link are ignored.
                Some(Err(_) | Ok(Packet::Command(_))) => None,
                Some(Ok(Packet::Frame { header, markers })) => {
                    Some(Err(CameraPacket { header, markers: markers.iter().collect() }))
                }
                Some(Ok(Packet::Description(d))) => Some(Ok(d)),
            };
            match packet {
                Some(Ok(description)) => self.description(&description)?,
                Some(Err(packet)) => self.packet(packet)?,
                None => {}
            }
        }
        self.write_live_points()?;
        let stats = self.decoder.stats();
        self.status.bytes = stats.bytes;
        self.status.rejected_fragments = stats.rejected;
        self.status.crc_errors = stats.crc_errors;
        if self.log.flush_if_due()? {
            self.write_status()?;
        }
        Ok(())
    }

    /// Starts (or changes) the stream as a stream-description packet would; `details`
    /// (one JSON object per camera: its source, its detection settings) go into the stored
    /// description beside each camera's wire fields. For sources other than the box.
    pub fn describe(&mut self, d: StreamDescription, details: Vec<serde_json::Value>) -> Result<()> {
        self.camera_details = details;
        self.description(&d)
    }

    /// Replaces the per-camera details of [`Recorder::describe`] (the final ones go into the
    /// file's summary metadata).
    pub fn set_camera_details(&mut self, details: Vec<serde_json::Value>) {
        self.camera_details = details;
    }

    /// The stream description as stored: the wire fields and the per-camera details.
    fn stream_record(&self, d: &StreamDescription) -> StreamInfo {
        let mut info = stream_info(d);
        for (c, detail) in info.cameras.iter_mut().zip(&self.camera_details) {
            c.details = Some(detail.clone());
        }
        info
    }

    fn description(&mut self, d: &StreamDescription) -> Result<()> {
        self.status.descriptions += 1;
        let time = self.last_timestamp_us * 1000;
        if self.stream.as_ref() != Some(d) {
            if let Some(old) = &self.stream
                && old.camera_count != d.camera_count
            {
                // A different rig: store what is open and start over with the new count.
                self.flush_assembler()?;
                self.assembler = None;
            }
            let record = self.stream_record(d);
            self.log.write(log::TOPIC_STREAM, STREAM_SCHEMA, time, &record)?;
            if let Some(live) = &self.live {
                live.state.set_rate_hz(f64::from(d.rate_millihz) / 1000.0);
            }
            self.stream = Some(*d);
        }
        if self.assembler.is_none() {
            if self.annotations {
                for (c, cam) in d.cameras().iter().enumerate() {
                    let image = log::black_image_json(c, cam.width, cam.height, Time::from_us(self.last_timestamp_us));
                    self.log.write(&log::image_topic(c), log::RAW_IMAGE_SCHEMA, time, &image)?;
                }
            }
            self.assembler = Some(Assembler::new(usize::from(d.camera_count)));
            self.markers_per_camera.resize(usize::from(d.camera_count), 0);
            while let Some(p) = self.held.pop_front() {
                self.packet(p)?;
            }
        }
        Ok(())
    }

    fn packet(&mut self, packet: CameraPacket) -> Result<()> {
        let Some(assembler) = self.assembler.as_mut() else {
            // No description yet: hold the packet (bounded; the oldest go first and count as
            // late) until one arrives.
            if self.held.len() >= MAX_HELD_PACKETS {
                self.held.pop_front();
                self.status.late_packets += 1;
            }
            self.held.push_back(packet);
            return Ok(());
        };
        let frames = assembler.push(packet);
        for (frame, slots) in frames {
            self.store(frame, slots)?;
        }
        Ok(())
    }

    fn flush_assembler(&mut self) -> Result<()> {
        if let Some(a) = self.assembler.as_mut() {
            let frames = a.drain_all();
            for (frame, slots) in frames {
                self.store(frame, slots)?;
            }
        }
        Ok(())
    }

    fn store(&mut self, frame: u32, slots: Vec<Option<CameraPacket>>) -> Result<()> {
        if self.limit.is_some_and(|n| self.status.frames >= n) {
            return Ok(());
        }
        let description = self.stream.unwrap_or_default();
        let timestamp_us = slots.iter().flatten().map(|p| p.header.timestamp_us).max().unwrap_or_else(|| {
            // A frame no packet of arrived: its time from the frame rate.
            let period = 1e9 / f64::from(description.rate_millihz.max(1));
            self.last_timestamp_us + period.round() as u64
        });
        let cameras: Vec<Option<CameraCentres>> = slots
            .into_iter()
            .enumerate()
            .map(|(c, slot)| {
                slot.map(|p| {
                    let d = description.cameras.get(c).copied().unwrap_or_default();
                    let (ax, ay) = (f64::from(d.alpha_x.max(1)), f64::from(d.alpha_y.max(1)));
                    CameraCentres {
                        status: p.header.status,
                        markers: p
                            .markers
                            .iter()
                            .map(|m| Centre(f64::from(m.x) / ax, f64::from(m.y) / ay, m.area, m.flags))
                            .collect(),
                    }
                })
            })
            .collect();
        self.store_centres(frame, timestamp_us, cameras)
    }

    /// Stores one frame of centres in pixels (what [`Recorder::feed`] makes of the packets;
    /// `primas detect` calls it directly, at full precision). Frames go in order, after
    /// [`Recorder::describe`].
    pub fn store_centres(&mut self, frame: u32, timestamp_us: u64, cameras: Vec<Option<CameraCentres>>) -> Result<()> {
        if self.limit.is_some_and(|n| self.status.frames >= n) {
            return Ok(());
        }
        self.last_timestamp_us = timestamp_us;
        self.first_frame.get_or_insert(frame);
        self.status.frames += 1;
        for (c, slot) in cameras.iter().enumerate() {
            match slot {
                Some(cc) => {
                    self.status.packets += 1;
                    if let Some(n) = self.markers_per_camera.get_mut(c) {
                        *n += cc.markers.len() as u64;
                    }
                }
                None => self.status.missing_packets += 1,
            }
        }
        let time_ns = timestamp_us * 1000;
        let record = CentresFrame { frame, timestamp_us, cameras };
        // The live path first: the log's writing must not delay it.
        if let Some(live) = self.live.as_mut() {
            live.offer(&record, self.received);
        }
        if let Some((message, _)) = self.protobuf.as_mut() {
            message.fill(&record);
            self.log.write_centres_protobuf(time_ns, message)?;
        } else {
            self.log.write(log::TOPIC_CENTRES, CENTRES_SCHEMA, time_ns, &record)?;
        }
        if self.annotations {
            for (c, slot) in record.cameras.iter().enumerate() {
                let topic = log::annotations_topic(c);
                if let Some((_, annotations)) = self.protobuf.as_mut() {
                    annotations.fill(slot.as_slice(), timestamp_us);
                    let schema = log::proto::ANNOTATIONS_MESSAGE;
                    self.log.write_protobuf(
                        &topic,
                        schema,
                        log::proto::annotations_descriptor,
                        time_ns,
                        annotations,
                    )?;
                } else {
                    let message = log::CentreAnnotations::new(slot.as_slice(), Time::from_us(timestamp_us));
                    self.log.write(&topic, IMAGE_ANNOTATIONS_SCHEMA, time_ns, &message)?;
                }
            }
        }
        Ok(())
    }

    /// The port came back after `gap` away (`--reconnect`): a packet cut off by the loss is
    /// dropped (it would spoil the first one after), and the gap is counted.
    pub fn reconnected(&mut self, gap: Duration) {
        self.decoder.discard_partial();
        self.status.reconnects += 1;
        self.status.disconnected_ms += gap.as_millis() as u64;
    }

    /// Writes the live path's reconstructed frames into the log.
    fn write_live_points(&mut self) -> Result<()> {
        let ready = self.live.as_ref().map(crate::live::Live::ready).unwrap_or_default();
        self.write_points(ready)
    }

    /// Writes reconstructed frames (and their rigid bodies) into the log.
    fn write_points(&mut self, frames: Vec<(log::PointsFrame, Option<log::BodiesFrame>)>) -> Result<()> {
        for (p, bodies) in frames {
            self.points_out.write(&mut self.log, &p, false)?;
            if let Some(b) = bodies {
                self.log.write(log::TOPIC_BODIES, log::BODIES_SCHEMA, b.timestamp_us * 1000, &b)?;
            }
        }
        Ok(())
    }

    fn write_status(&mut self) -> Result<()> {
        let status = self.status;
        self.log.write(log::TOPIC_STATUS, STATUS_SCHEMA, self.last_timestamp_us * 1000, &status)
    }

    /// Stores what is still open, writes the final status and the summary; returns the counts
    /// (and the live path's report when it ran).
    pub fn finish(self) -> Result<RecordStatus> {
        Ok(self.finish_with_live()?.0)
    }

    /// [`Recorder::finish`] with the live report.
    pub fn finish_with_live(mut self) -> Result<(RecordStatus, Option<LiveReport>)> {
        if self.assembler.is_none() && !self.held.is_empty() {
            // No description ever came: infer the cameras from the packets.
            let cameras = self.held.iter().map(|p| usize::from(p.header.camera) + 1).max().unwrap_or(1);
            eprintln!(
                "warning: no stream-description packet arrived; assuming {cameras} cameras and scale factors from 604 x 288"
            );
            let camera = wire::CameraDescription::new(604, 288, 0, wire::CentreMethod::default(), 0);
            self.description(&StreamDescription::uniform(100_000, camera, cameras))?;
        }
        self.flush_assembler()?;
        if let Some(a) = &self.assembler {
            self.status.late_packets += a.late_packets;
            self.status.restarts += a.restarts;
            self.status.skipped_frames += a.skipped_frames;
        }
        let mut live_report = None;
        if let Some(mut live) = self.live.take() {
            let (rest, ready) = live.stop();
            self.write_points(rest)?;
            let sent = live.state.sent_latency.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
            let mut clients: Vec<(String, u64, u64)> =
                live.state.finished_clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clone();
            for c in live.state.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner).iter() {
                clients.push((
                    c.peer.clone(),
                    c.sent.load(std::sync::atomic::Ordering::Relaxed),
                    c.dropped.load(std::sync::atomic::Ordering::Relaxed),
                ));
            }
            live_report = Some(LiveReport {
                frames: live.frames - live.skipped,
                skipped: live.skipped,
                ready: ready.latency(),
                sent: sent.latency(),
                clients,
            });
        }
        self.write_status()?;
        let status = self.status;
        let mut meta = BTreeMap::new();
        meta.insert("status".to_string(), serde_json::to_string(&status)?);
        if let Some(d) = &self.stream {
            meta.insert("stream".to_string(), serde_json::to_string(&self.stream_record(d))?);
        }
        self.log.metadata("primas.recording", &meta)?;
        self.log.finish()?;
        Ok((status, live_report))
    }
}

/// When a recording stops.
#[derive(Clone, Debug, Default)]
pub struct RecordOptions {
    pub frames: Option<u64>,
    pub duration: Option<Duration>,
    /// Set every camera's threshold at the start.
    pub threshold: Option<u16>,
    /// Keep the raw link bytes in this file too.
    pub raw_out: Option<PathBuf>,
    /// Write `foxglove.ImageAnnotations` per camera (on by default in the CLI).
    pub annotations: bool,
    /// Show the live status line (on a terminal).
    pub progress: bool,
    /// The rig's calibrated cameras, stored with the recording.
    pub cameras: Option<Vec<primas_calib::Camera>>,
    /// Reconstruct live (needs `cameras`) and serve the QTM RT protocol at this address.
    pub live: Option<LiveOptions>,
    /// Reopen a port that vanished, trying for up to this long each time.
    pub reconnect: Option<Duration>,
    /// How the centres are stored.
    pub log_format: LogFormat,
}

/// How a recording stores its centres (`--log-format`); `info`, `reconstruct`, `export` and
/// `calibrate` read either.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// JSON messages (readable as text, in Foxglove and with any JSON parser).
    #[default]
    Json,
    /// Protobuf messages with their schema in the file (Foxglove reads them natively): about
    /// half the bytes, and much less work for the recorder.
    Protobuf,
}

/// `--live`: where the servers listen.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    pub qtm: Option<std::net::SocketAddr>,
    /// Label live with this marker set (names, rigid bodies; QTM RT `6D` components).
    pub markerset: Option<primas_recon::MarkerSet>,
    /// The Foxglove WebSocket server's address (cargo feature `foxglove-ws`).
    pub foxglove: Option<std::net::SocketAddr>,
}

/// Set by Ctrl-C: every running recording ends cleanly.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// True once Ctrl-C was pressed (after [`install_interrupt_handler`]).
pub(crate) fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Installs the Ctrl-C handler once per process.
pub(crate) fn install_interrupt_handler() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // If another handler is already installed, Ctrl-C keeps its default meaning.
        let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));
    });
}

fn progress_bar(show: bool) -> indicatif::ProgressBar {
    if show {
        let bar = indicatif::ProgressBar::new_spinner();
        bar.enable_steady_tick(Duration::from_millis(200));
        bar
    } else {
        indicatif::ProgressBar::hidden()
    }
}

fn status_line(r: &Recorder, started: Instant) -> String {
    let s = r.status();
    let per_camera: Vec<String> = r.markers_per_camera().iter().map(|m| format!("{m:.0}")).collect();
    format!(
        "{} frames, {:.0} frames/s, markers per camera [{}], {} packets missing, {} rejected",
        s.frames,
        s.frames as f64 / started.elapsed().as_secs_f64().max(1e-9),
        per_camera.join(" "),
        s.missing_packets,
        s.rejected_fragments
    )
}

fn done(recorder: &Recorder, options: &RecordOptions, started: Instant) -> Option<String> {
    if INTERRUPTED.load(Ordering::SeqCst) {
        return Some("interrupted (Ctrl-C)".into());
    }
    if let Some(n) = options.frames
        && recorder.status().frames >= n
    {
        return Some(format!("{n} frames recorded"));
    }
    if let Some(d) = options.duration
        && started.elapsed() >= d
    {
        return Some(format!("{:.1} s recorded", d.as_secs_f64()));
    }
    None
}

/// Replays a raw byte capture into a log.
pub fn record_file(input: &Path, out: &Path, options: &RecordOptions) -> Result<RecordSummary> {
    let mut file = std::fs::File::open(input).with_context(|| format!("opening the capture {}", input.display()))?;
    let started = Instant::now();
    let mut recorder = Recorder::for_options(out, options)?;
    let mut raw = options.raw_out.as_ref().map(std::fs::File::create).transpose()?;
    let mut buf = vec![0u8; 1 << 16];
    let bar = progress_bar(options.progress);
    let ended = loop {
        let n = file.read(&mut buf).with_context(|| format!("reading {}", input.display()))?;
        if n == 0 {
            break "end of the capture".to_string();
        }
        if let Some(raw) = raw.as_mut() {
            raw.write_all(&buf[..n])?;
        }
        recorder.feed(&buf[..n])?;
        bar.set_message(status_line(&recorder, started));
        if let Some(why) = done(&recorder, options, started) {
            break why;
        }
    };
    bar.finish_and_clear();
    finish(recorder, out, started, ended)
}

fn finish(recorder: Recorder, out: &Path, started: Instant, ended: String) -> Result<RecordSummary> {
    let markers_per_camera = recorder.markers_per_camera();
    let cameras = recorder.camera_count();
    let (status, live) = recorder.finish_with_live()?;
    if status.packets == 0 && status.bytes > 0 {
        bail!(
            "no valid packet in {} bytes ({} rejected byte runs): is the baud rate right, and is this a PRIMAS box? \
             ({} written, empty)",
            status.bytes,
            status.rejected_fragments,
            out.display()
        );
    }
    Ok(RecordSummary {
        path: out.to_path_buf(),
        status,
        cameras,
        markers_per_camera,
        seconds: started.elapsed().as_secs_f64(),
        ended,
        live,
    })
}

/// Starts the live thread and its servers when `--live` asks for them.
fn start_live(options: &RecordOptions) -> Result<Option<crate::live::Live>> {
    let Some(live) = &options.live else { return Ok(None) };
    let Some(cameras) = options.cameras.clone() else {
        bail!("--live needs the calibrated cameras: give --cameras CAMERAS.json");
    };
    // The rate is the box's; until its description arrives the PRIMAS 100 Hz is assumed.
    let state = crate::live::LiveState::labelled(100.0, cameras, live.markerset.clone());
    if let Some(address) = live.qtm {
        let server = crate::qtm::QtmServer::start(address, state.clone())?;
        // Printed (and flushed) so that a user, or a test, knows the port it got.
        println!("live: QTM RT server listening on {}", server.address);
        let _ = std::io::stdout().flush();
    }
    let publishers = match live.foxglove {
        Some(address) => vec![foxglove_publisher(address, &state)?],
        None => Vec::new(),
    };
    Ok(Some(crate::live::Live::start_with(state, publishers)))
}

/// The Foxglove WebSocket server as a live publisher.
#[cfg(feature = "foxglove-ws")]
fn foxglove_publisher(address: std::net::SocketAddr, state: &crate::live::LiveState) -> Result<crate::live::Publisher> {
    let mut server = crate::foxglove_live::FoxgloveLive::start(address, state.cameras.clone())?;
    println!("live: Foxglove WebSocket server on ws://{}:{}", address.ip(), server.port());
    let _ = std::io::stdout().flush();
    Ok(Box::new(move |frame| server.publish(frame)))
}

#[cfg(not(feature = "foxglove-ws"))]
fn foxglove_publisher(
    address: std::net::SocketAddr,
    _state: &crate::live::LiveState,
) -> Result<crate::live::Publisher> {
    bail!(
        "--foxglove {address}: this primas was built without the Foxglove server; \
         build it with `cargo build --release -p primas-host --features foxglove-ws`"
    )
}

fn send(port: &mut dyn Write, command: Command) -> Result<()> {
    let mut buf = [0u8; 32];
    let n = wire::encode_command(&command, &mut buf).map_err(|e| anyhow::anyhow!("encoding {command:?}: {e:?}"))?;
    port.write_all(&buf[..n]).with_context(|| format!("sending {command:?} to the box"))?;
    port.flush()?;
    Ok(())
}

/// Where the box is: a serial port (or pseudo-terminal), or the network, where the same
/// wire packets travel as the COBS byte stream over TCP or one datagram per camera packet
/// over UDP (the frame counter orders them; a lost datagram is a missing packet).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BoxLink {
    Serial {
        path: String,
        baud: u32,
    },
    /// The box's TCP address (`host:port`); the host connects.
    Tcp(String),
    /// The box's UDP address; the host sends its commands there and takes datagrams from
    /// it alone.
    Udp(String),
}

impl std::fmt::Display for BoxLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BoxLink::Serial { path, .. } => write!(f, "{path}"),
            BoxLink::Tcp(a) => write!(f, "tcp://{a}"),
            BoxLink::Udp(a) => write!(f, "udp://{a}"),
        }
    }
}

/// The box's end for commands.
enum CommandPort {
    Serial(Box<dyn serialport::SerialPort>),
    Tcp(std::net::TcpStream),
    Udp(std::net::UdpSocket),
}

impl Write for CommandPort {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            CommandPort::Serial(p) => p.write(buf),
            CommandPort::Tcp(s) => s.write(buf),
            // One command a datagram (each is a whole COBS frame).
            CommandPort::Udp(s) => s.send(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            CommandPort::Serial(p) => p.flush(),
            CommandPort::Tcp(s) => s.flush(),
            CommandPort::Udp(_) => Ok(()),
        }
    }
}

/// Appends the datagrams already waiting on `socket` to `chunk` (the first one is in it),
/// up to 64 kB: thousands of datagrams a second go to the recorder as a few dozen reads.
/// A datagram is one whole packet: one cut short is ended with a delimiter here, rejected,
/// instead of spoiling the next.
fn take_waiting_datagrams(socket: &std::net::UdpSocket, chunk: &mut Vec<u8>, buf: &mut [u8]) {
    if chunk.last() != Some(&0) {
        chunk.push(0);
    }
    if socket.set_nonblocking(true).is_err() {
        return;
    }
    while chunk.len() < READ_SIZE {
        match socket.recv(buf) {
            Ok(n) => {
                chunk.extend_from_slice(&buf[..n]);
                if n > 0 && chunk.last() != Some(&0) {
                    chunk.push(0);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            // WouldBlock: nothing more waiting (or ConnectionRefused: no box yet).
            Err(_) => break,
        }
    }
    let _ = socket.set_nonblocking(false);
}

/// Kernel receive buffer asked for a UDP link: 40 cameras at 500 Hz send about 25 MB/s, so
/// a recorder thread descheduled for tens of milliseconds must not cost datagrams. (The
/// kernel caps it at `net.core.rmem_max`.)
const UDP_RECEIVE_BUFFER: usize = 16 << 20;

/// Datagrams of a UDP link waiting for the recorder, at most (about 5 MB of 40 × 200).
const UDP_QUEUE: usize = 4096;

/// A link that did not open: which step failed, and how.
#[derive(Debug)]
struct OpenFailure {
    step: OpenStep,
    error: std::io::Error,
}

/// The steps of opening a link.
#[derive(Clone, Copy, Debug)]
enum OpenStep {
    Open,
    Share,
    Connect,
    Configure,
    Address,
    Socket,
}

impl OpenFailure {
    /// The error as the user reads it.
    fn into_error(self, link: &BoxLink) -> anyhow::Error {
        let what = match (self.step, link) {
            (OpenStep::Open, BoxLink::Serial { path, baud }) => {
                format!("opening the serial port {path} at {baud} baud")
            }
            (OpenStep::Share, _) => format!("sharing {link} with the link's reader"),
            (OpenStep::Connect, _) => format!("connecting to the box at {link}"),
            (OpenStep::Address, _) => format!("the box's address {link}"),
            (OpenStep::Socket, _) => "opening a UDP socket for the box".to_string(),
            (OpenStep::Configure | OpenStep::Open, _) => format!("setting up {link}"),
        };
        anyhow::Error::new(self.error).context(what)
    }
}

/// The host's end of a link: the port (for commands) and the thread that owns its input, so
/// a slow disk never stalls the link.
struct PortLink {
    /// `None` once closed: the device node of a vanished port must not be held open.
    port: Option<CommandPort>,
    bytes: mpsc::Receiver<std::io::Result<(Instant, Vec<u8>)>>,
    /// Buffers read and recorded, going back to the reader.
    spare: mpsc::SyncSender<Vec<u8>>,
    stop: std::sync::Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Nothing has come from the box yet (over UDP the first commands may be lost, and are
    /// sent again).
    silent: bool,
}

/// What a link's reader reads from.
enum LinkInput {
    Serial(Box<dyn serialport::SerialPort>),
    Tcp(std::net::TcpStream),
    Udp(std::net::UdpSocket),
}

impl LinkInput {
    /// One read: `Ok(None)` when the read timed out.
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<Option<usize>> {
        let r = match self {
            LinkInput::Serial(p) => p.read(buf),
            LinkInput::Tcp(s) => s.read(buf),
            LinkInput::Udp(s) => match s.recv(buf) {
                // An empty datagram is not the end of anything.
                Ok(0) => return Ok(None),
                // No box listening yet (ICMP port unreachable): the commands are sent again.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => return Ok(None),
                r => r,
            },
        };
        match r {
            Ok(n) => Ok(Some(n)),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }
}

impl PortLink {
    /// Opens the link, starts its reader and asks the box to describe itself and start
    /// (and sets the threshold first, when given).
    fn open(link: &BoxLink, threshold: Option<u16>) -> Result<Self> {
        let mut opened = PortLink::try_open(link).map_err(|failure| failure.into_error(link))?;
        opened.request(threshold)?;
        Ok(opened)
    }

    /// Opens the link and starts its reader. A failure is not put into words here: the
    /// recorder retries a vanished port ten times a second, and an `anyhow` error captures
    /// a backtrace each time when `RUST_BACKTRACE` is set (its unwinding also brings in code
    /// pages an hour's recording otherwise never touches).
    fn try_open(link: &BoxLink) -> std::result::Result<Self, OpenFailure> {
        use OpenStep::{Address, Configure, Connect, Open, Share, Socket};
        let fail = |step: OpenStep| move |error: std::io::Error| OpenFailure { step, error };
        let read_timeout = Duration::from_millis(50);
        let (port, input, queue) = match link {
            BoxLink::Serial { path, baud } => {
                let port =
                    serialport::new(path, *baud).timeout(read_timeout).open().map_err(|e| fail(Open)(e.into()))?;
                let reader = port.try_clone().map_err(|e| fail(Share)(e.into()))?;
                (CommandPort::Serial(port), LinkInput::Serial(reader), LINK_QUEUE)
            }
            BoxLink::Tcp(address) => {
                let stream = std::net::TcpStream::connect(address.as_str()).map_err(fail(Connect))?;
                stream.set_nodelay(true).map_err(fail(Configure))?;
                stream.set_read_timeout(Some(read_timeout)).map_err(fail(Configure))?;
                let reader = stream.try_clone().map_err(fail(Share))?;
                (CommandPort::Tcp(stream), LinkInput::Tcp(reader), LINK_QUEUE)
            }
            BoxLink::Udp(address) => {
                use std::net::ToSocketAddrs as _;
                let to = address.to_socket_addrs().map_err(fail(Address))?.next().ok_or_else(|| {
                    fail(Address)(std::io::Error::new(std::io::ErrorKind::NotFound, "it resolves to no address"))
                })?;
                let local: std::net::SocketAddr =
                    if to.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { (std::net::Ipv6Addr::UNSPECIFIED, 0).into() };
                let socket = std::net::UdpSocket::bind(local).map_err(fail(Socket))?;
                let _ = socket2::SockRef::from(&socket).set_recv_buffer_size(UDP_RECEIVE_BUFFER);
                socket.connect(to).map_err(fail(Connect))?;
                socket.set_read_timeout(Some(read_timeout)).map_err(fail(Configure))?;
                let reader = socket.try_clone().map_err(fail(Share))?;
                (CommandPort::Udp(socket), LinkInput::Udp(reader), UDP_QUEUE)
            }
        };
        Ok(PortLink::start(port, input, queue))
    }

    /// Asks the box for its description and to start (threshold first, when given).
    fn request(&mut self, threshold: Option<u16>) -> Result<()> {
        let Some(port) = self.port.as_mut() else { return Ok(()) };
        if let Some(t) = threshold {
            send(port, Command::SetThreshold { camera: 0xff, threshold: t })?;
        }
        send(port, Command::Describe)?;
        send(port, Command::Start)
    }

    /// Starts the reader. Bounded: (16 reads of at most 64 kB, 1 MB; or 4,096 datagrams): a
    /// recorder that falls behind holds the link back, or the port's own buffer overflows
    /// and the loss is counted; memory stays flat. Each read is copied into a buffer the
    /// recorder handed back ([`PortLink::recycle`]), so an hour's reads allocate nothing: a
    /// fresh buffer a read, freed on the recorder's thread, slowly spread the reader's heap.
    fn start(port: CommandPort, mut input: LinkInput, queue: usize) -> Self {
        let (tx, bytes) = mpsc::sync_channel::<std::io::Result<(Instant, Vec<u8>)>>(queue);
        // Every buffer a full queue can hold (a UDP link's first 16), made and written once
        // now: a recorder that falls behind later takes no memory it did not have from the
        // start.
        let buffers = queue.min(LINK_QUEUE) + SPARE_READS;
        let (spare_tx, spare) = mpsc::sync_channel::<Vec<u8>>(buffers);
        for _ in 0..buffers {
            let mut chunk = vec![1u8; READ_SIZE];
            chunk.clear();
            let _ = spare_tx.try_send(chunk);
        }
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let stop_reader = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut buf = vec![0u8; READ_SIZE];
            while !stop_reader.load(Ordering::Relaxed) {
                match input.read(&mut buf) {
                    // A serial port times out rather than returning 0: 0 is end of file, a pty
                    // whose other side has gone (or a closed TCP connection).
                    Ok(Some(0)) => {
                        let _ = tx.send(Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "end of file")));
                        return;
                    }
                    Ok(Some(n)) => {
                        let mut chunk = spare.try_recv().unwrap_or_default();
                        chunk.clear();
                        chunk.extend_from_slice(&buf[..n]);
                        if let LinkInput::Udp(socket) = &input {
                            take_waiting_datagrams(socket, &mut chunk, &mut buf);
                        }
                        if tx.send(Ok((Instant::now(), chunk))).is_err() {
                            return;
                        }
                    }
                    Ok(None) => {}
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                }
            }
        });
        PortLink { port: Some(port), bytes, spare: spare_tx, stop, thread: Some(thread), silent: true }
    }

    /// Hands a read's buffer back to the reader (dropped when the pool is full: a UDP
    /// link's reads beyond the pool's are freed).
    fn recycle(&self, chunk: Vec<u8>) {
        let _ = self.spare.try_send(chunk);
    }

    /// Stops the reader; tells the box to stop sending when `stop_box` (a vanished port
    /// cannot hear it).
    fn close(&mut self, stop_box: bool) {
        self.stop.store(true, Ordering::Relaxed);
        if stop_box && let Some(port) = self.port.as_mut() {
            let _ = send(port, Command::Stop);
        }
        // The reader sees the flag within its 50 ms read timeout (a full queue is emptied
        // here, so that it is not stuck sending).
        while self.bytes.try_recv().is_ok() {}
        if let Some(thread) = self.thread.take() {
            while !thread.is_finished() {
                while self.bytes.try_recv().is_ok() {}
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = thread.join();
        }
        self.port = None;
    }
}

/// Reads of the link waiting for the recorder, at most.
const LINK_QUEUE: usize = 16;

/// The most a read of the link asks for.
const READ_SIZE: usize = 1 << 16;

/// Buffers for the reader beyond those a full queue holds (the one being read, the one
/// being recorded, and slack).
const SPARE_READS: usize = 4;

/// Records from a serial port (or a pseudo-terminal's slave side): [`record_link`].
pub fn record_port(port_path: &str, baud: u32, out: &Path, options: &RecordOptions) -> Result<RecordSummary> {
    record_link(&BoxLink::Serial { path: port_path.to_string(), baud }, out, options)
}

/// Records from the box over a serial port, TCP or UDP.
///
/// A reader thread owns the link's input so a slow disk never stalls the link; the main
/// thread decodes and writes. At the start the box is asked for its description (and given
/// the threshold), again every half second over UDP until it answers; at the end it is told
/// to stop. With [`RecordOptions::reconnect`] a port that vanishes (or a TCP connection
/// that closes) is opened again (and the box asked again) until it is back.
pub fn record_link(box_link: &BoxLink, out: &Path, options: &RecordOptions) -> Result<RecordSummary> {
    install_interrupt_handler();
    let mut link = PortLink::open(box_link, options.threshold)?;
    let mut asked = Instant::now();
    let started = Instant::now();
    let mut recorder = Recorder::for_options(out, options)?;
    let mut raw = options.raw_out.as_ref().map(std::fs::File::create).transpose()?;
    let bar = progress_bar(options.progress);
    let mut last_line = Instant::now();
    let (ended, stop_box) = loop {
        match link.bytes.recv_timeout(Duration::from_millis(100)) {
            Ok(Ok((at, bytes))) => {
                link.silent = false;
                recorder.feed_at(&bytes, at)?;
                if let Some(raw) = raw.as_mut() {
                    raw.write_all(&bytes)?;
                }
                link.recycle(bytes);
            }
            Ok(Err(e)) => {
                let Some(patience) = options.reconnect else {
                    break (format!("the port went away ({e}): unplugged, or the box was switched off"), false);
                };
                link.close(false);
                let gone = Instant::now();
                bar.set_message(format!("the port went away ({e}): reopening {box_link}"));
                match reopen(box_link, options, patience, &recorder, started) {
                    Ok(Some(l)) => {
                        link = l;
                        recorder.reconnected(gone.elapsed());
                        continue;
                    }
                    Ok(None) => break ("interrupted while the port was away".to_string(), false),
                    Err(e) => {
                        // Reopening failed for good: what was recorded is kept.
                        let why = format!("{e:#}");
                        bar.finish_and_clear();
                        let mut summary = finish(recorder, out, started, why)?;
                        summary.ended = format!("the port did not come back: {}", summary.ended);
                        return Ok(summary);
                    }
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if link.silent && matches!(box_link, BoxLink::Udp(_)) && asked.elapsed() > Duration::from_millis(500) {
                    link.request(options.threshold)?;
                    asked = Instant::now();
                }
                recorder.feed(&[])?;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break ("the port's reader ended".to_string(), false),
        }
        if last_line.elapsed() > Duration::from_millis(250) {
            bar.set_message(status_line(&recorder, started));
            last_line = Instant::now();
        }
        if let Some(why) = done(&recorder, options, started) {
            break (why, true);
        }
    };
    link.close(stop_box);
    bar.finish_and_clear();
    finish(recorder, out, started, ended)
}

/// Tries to open the port again every 100 ms for up to `patience`: the new link, or `None`
/// when the recording ended meanwhile (Ctrl-C, its duration).
fn reopen(
    box_link: &BoxLink,
    options: &RecordOptions,
    patience: Duration,
    recorder: &Recorder,
    started: Instant,
) -> Result<Option<PortLink>> {
    let gone = Instant::now();
    loop {
        if done(recorder, options, started).is_some() {
            return Ok(None);
        }
        // The failure is put into words only when it is the last (see `PortLink::try_open`).
        let last = gone.elapsed() >= patience;
        let failure = match PortLink::try_open(box_link) {
            Ok(mut link) => match link.request(options.threshold) {
                Ok(()) => return Ok(Some(link)),
                Err(e) => e,
            },
            Err(failure) if last => failure.into_error(box_link),
            Err(_) => {
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
        };
        if last {
            bail!("{box_link} did not come back within {:.0} s: {failure:#}", patience.as_secs_f64())
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}
