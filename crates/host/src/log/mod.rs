//! Recordings and track files: MCAP with JSON messages, one writer and one reader.
//!
//! # Topics
//! | topic | schema (`jsonschema`, messages `json`) | what |
//! |---|---|---|
//! | `/primas/stream` | `primas.StreamDescription` | the box's stream-description packet, each time it arrives |
//! | `/primas/centres` | `primas.Centres` | one per frame: every camera's 2D centres, `null` for a camera whose packet is missing |
//! | `/primas/status` | `primas.RecordStatus` | cumulative link counts, once a second and at the end |
//! | `/primas/cameras` | `primas.Cameras` | the camera file (`primas-cameras/1`) the tracks were made with |
//! | `/primas/points` | `primas.Points` | one per frame: reconstructed 3D markers with track ids |
//! | `/camera<c>/centres` | `foxglove.ImageAnnotations` | camera c's centres as points, for Foxglove's Image panel |
//! | `/camera<c>/image` | `foxglove.RawImage` | one black `mono8` frame of camera c's size, for the annotations to be drawn on |
//! | `/camera<c>/calibration` | `foxglove.CameraCalibration` | camera c (`plumb_bob`), frame `camera<c>` |
//! | `/tf` | `foxglove.FrameTransforms` | `world` → `camera<c>` poses |
//! | `/markers` | `foxglove.SceneUpdate` | the 3D markers as spheres labelled with their track id |
//!
//! Log and publish times are the box's frame timestamps (ns). Chunks are zstd-compressed and
//! closed at least once a second ([`LogWriter::flush_if_due`]), so a killed writer loses at
//! most the last second; [`read_log`] reads a truncated file up to its last whole chunk and
//! says that it was truncated.

mod format;
pub mod proto;
mod read;
mod write;

pub use read::{Entry, LogReader, read_log, read_log_bytes};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

pub const TOPIC_STREAM: &str = "/primas/stream";
pub const TOPIC_CENTRES: &str = "/primas/centres";
pub const TOPIC_STATUS: &str = "/primas/status";
pub const TOPIC_CAMERAS: &str = "/primas/cameras";
pub const TOPIC_POINTS: &str = "/primas/points";
pub const TOPIC_TRANSFORMS: &str = "/tf";
pub const TOPIC_MARKERS: &str = "/markers";
pub const TOPIC_BODIES: &str = "/primas/bodies";
pub const TOPIC_MARKERSET: &str = "/primas/markerset";

/// Camera c's Foxglove image annotations topic.
pub fn annotations_topic(camera: usize) -> String {
    format!("/camera{camera}/centres")
}

/// Camera c's Foxglove image topic: one black frame for the annotations to be drawn on
/// (the box sends centres, not pixels).
pub fn image_topic(camera: usize) -> String {
    format!("/camera{camera}/image")
}

/// Camera c's Foxglove calibration topic.
pub fn calibration_topic(camera: usize) -> String {
    format!("/camera{camera}/calibration")
}

/// A message schema: its name and its JSON Schema text.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schema {
    pub name: &'static str,
    pub json_schema: &'static str,
}

pub const STREAM_SCHEMA: Schema = Schema {
    name: "primas.StreamDescription",
    json_schema: r#"{"type":"object","properties":{"rate_hz":{"type":"number"},"cameras":{"type":"array","items":{"type":"object","properties":{"width":{"type":"integer"},"height":{"type":"integer"},"alpha_x":{"type":"integer"},"alpha_y":{"type":"integer"},"threshold":{"type":"integer"},"method":{"type":"string"},"bits":{"type":"integer"}}}}}}"#,
};
pub const CENTRES_SCHEMA: Schema = Schema {
    name: "primas.Centres",
    json_schema: r#"{"type":"object","description":"cameras[c] is null when camera c's packet is missing; a marker is [x_px, y_px, area_px, flags] (OpenCV pixel convention; flags: 1 border, 2 saturated, 4 merged, 8 incomplete)","properties":{"frame":{"type":"integer"},"timestamp_us":{"type":"integer"},"cameras":{"type":"array","items":{"type":["object","null"],"properties":{"status":{"type":"integer"},"markers":{"type":"array","items":{"type":"array","items":{"type":"number"},"minItems":4,"maxItems":4}}}}}}}"#,
};
pub const STATUS_SCHEMA: Schema = Schema {
    name: "primas.RecordStatus",
    json_schema: r#"{"type":"object","properties":{"bytes":{"type":"integer"},"packets":{"type":"integer"},"frames":{"type":"integer"},"missing_packets":{"type":"integer"},"rejected_fragments":{"type":"integer"},"crc_errors":{"type":"integer"},"late_packets":{"type":"integer"},"restarts":{"type":"integer"},"descriptions":{"type":"integer"}}}"#,
};
pub const CAMERAS_SCHEMA: Schema = Schema {
    name: "primas.Cameras",
    json_schema: r#"{"type":"object","description":"a primas camera file, format primas-cameras/1","properties":{"format":{"type":"string"},"length_unit":{"type":"string"},"cameras":{"type":"array"}}}"#,
};
pub const POINTS_SCHEMA: Schema = Schema {
    name: "primas.Points",
    json_schema: r#"{"type":"object","properties":{"frame":{"type":"integer"},"timestamp_us":{"type":"integer"},"points":{"type":"array","items":{"type":"object","properties":{"track":{"type":"integer"},"position":{"type":"array","items":{"type":"number"},"minItems":3,"maxItems":3},"rms_px":{"type":"number"},"cameras":{"type":"integer"},"label":{"type":"string","description":"the marker's name, once labelled"},"views":{"type":"array","description":"particles: the centres it was made from, [camera, index in the camera's packet]","items":{"type":"array","items":{"type":"integer"},"minItems":2,"maxItems":2}}}}}}}"#,
};
pub const BODIES_SCHEMA: Schema = Schema {
    name: "primas.Bodies",
    json_schema: r#"{"type":"object","description":"rigid-body poses: world = R(rotation) * body + position; sd are standard deviations from the markers' covariance","properties":{"frame":{"type":"integer"},"timestamp_us":{"type":"integer"},"bodies":{"type":"array","items":{"type":"object","properties":{"name":{"type":"string"},"position":{"type":"array","items":{"type":"number"}},"rotation_xyzw":{"type":"array","items":{"type":"number"}},"euler_xyz_deg":{"type":"array","items":{"type":"number"}},"rms_m":{"type":"number"},"markers_used":{"type":"integer"},"residuals_m":{"type":"array","items":{"type":["number","null"]}},"position_sd_m":{"type":"array","items":{"type":"number"}},"rotation_sd_deg":{"type":"array","items":{"type":"number"}}}}}}}"#,
};
pub const MARKERSET_SCHEMA: Schema = Schema {
    name: "primas.MarkerSet",
    json_schema: r#"{"type":"object","description":"a primas marker set, format primas-markerset-1","properties":{"format":{"type":"string"},"name":{"type":"string"},"markers":{"type":"array"},"segments":{"type":"array"},"links":{"type":"array"},"joints":{"type":"array"}}}"#,
};
pub const IMAGE_ANNOTATIONS_SCHEMA: Schema = Schema {
    name: "foxglove.ImageAnnotations",
    json_schema: r#"{"title":"foxglove.ImageAnnotations","type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"type":{"type":"integer"},"points":{"type":"array","items":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}}},"outline_color":{"type":"object"},"outline_colors":{"type":"array"},"fill_color":{"type":"object"},"thickness":{"type":"number"}}}},"texts":{"type":"array"}}}"#,
};
pub const CAMERA_CALIBRATION_SCHEMA: Schema = Schema {
    name: "foxglove.CameraCalibration",
    json_schema: r#"{"title":"foxglove.CameraCalibration","type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"width":{"type":"integer"},"height":{"type":"integer"},"distortion_model":{"type":"string"},"D":{"type":"array","items":{"type":"number"}},"K":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"R":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"P":{"type":"array","items":{"type":"number"},"minItems":12,"maxItems":12}}}"#,
};
pub const FRAME_TRANSFORMS_SCHEMA: Schema = Schema {
    name: "foxglove.FrameTransforms",
    json_schema: r#"{"title":"foxglove.FrameTransforms","type":"object","properties":{"transforms":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object"},"rotation":{"type":"object"}}}}}}"#,
};
pub const RAW_IMAGE_SCHEMA: Schema = Schema {
    name: "foxglove.RawImage",
    json_schema: r#"{"title":"foxglove.RawImage","type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"width":{"type":"integer"},"height":{"type":"integer"},"encoding":{"type":"string"},"step":{"type":"integer"},"data":{"type":"string","contentEncoding":"base64"}}}"#,
};
pub const SCENE_UPDATE_SCHEMA: Schema = Schema {
    name: "foxglove.SceneUpdate",
    json_schema: r#"{"title":"foxglove.SceneUpdate","type":"object","properties":{"deletions":{"type":"array"},"entities":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"type":"object"},"frame_locked":{"type":"boolean"},"metadata":{"type":"array"},"arrows":{"type":"array"},"cubes":{"type":"array"},"spheres":{"type":"array"},"cylinders":{"type":"array"},"lines":{"type":"array"},"triangles":{"type":"array"},"texts":{"type":"array"},"models":{"type":"array"}}}}}}"#,
};

/// One camera in the stream description.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraStream {
    pub width: u16,
    pub height: u16,
    pub alpha_x: u16,
    pub alpha_y: u16,
    pub threshold: u16,
    /// `binary`, `grey`, `edge` or `ring`.
    pub method: String,
    pub bits: u8,
    /// Cameras of `primas detect`: the source and the detection settings (threshold chosen,
    /// background, mask, region, high-pass, blob filters, what was rejected).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub details: Option<serde_json::Value>,
}

/// The stream description as stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StreamInfo {
    pub rate_hz: f64,
    pub cameras: Vec<CameraStream>,
}

/// One centre: `x`, `y` in pixels, area in pixels, the firmware's marker flags.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Centre(pub f64, pub f64, pub u16, pub u8);

/// One camera's packet of a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraCentres {
    /// The firmware's frame flags (capacity overflows, …).
    pub status: u8,
    pub markers: Vec<Centre>,
}

/// One frame of a recording.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CentresFrame {
    pub frame: u32,
    pub timestamp_us: u64,
    /// Indexed by camera; `None` where the camera's packet is missing.
    pub cameras: Vec<Option<CameraCentres>>,
}

/// Cumulative counts of a recording's link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordStatus {
    pub bytes: u64,
    /// Camera packets decoded and stored.
    pub packets: u64,
    pub frames: u64,
    /// Camera packets missing from stored frames (lost on the link).
    pub missing_packets: u64,
    /// Byte runs between delimiters the decoder rejected (one corrupted packet gives one,
    /// two when the corruption hit a delimiter).
    pub rejected_fragments: u64,
    pub crc_errors: u64,
    /// Packets that arrived after their frame was stored (counted, not stored).
    pub late_packets: u64,
    /// Times the box's frame counter went backwards (the box restarted).
    pub restarts: u64,
    pub descriptions: u64,
    /// Frame counters skipped: frames no packet of arrived (a link gap, a port away).
    #[serde(default)]
    pub skipped_frames: u64,
    /// Times the port vanished and was opened again (`record --reconnect`).
    #[serde(default)]
    pub reconnects: u64,
    /// Milliseconds the port was away, in all.
    #[serde(default)]
    pub disconnected_ms: u64,
}

/// How a track file draws a marker in Foxglove (`/markers`, JSON or protobuf alike): a
/// sphere, and above it its name or track id.
pub mod marker_look {
    /// The sphere's diameter, metres.
    pub const SPHERE_M: f64 = 0.02;
    /// The sphere's colour, `[r, g, b, a]`.
    pub const SPHERE_RGBA: [f64; 4] = [0.1, 0.8, 0.2, 1.0];
    /// How far above the centre the label stands, metres.
    pub const LABEL_ABOVE_M: f64 = 0.03;
    /// The label's colour, `[r, g, b, a]`.
    pub const LABEL_RGBA: [f64; 4] = [1.0, 1.0, 1.0, 1.0];
    /// The label's size, Foxglove's font size (scale-invariant, facing the viewer).
    pub const LABEL_FONT: f64 = 12.0;
}

/// One reconstructed marker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackedMarker {
    pub track: u64,
    /// World coordinates, in the camera file's length unit.
    pub position: [f64; 3],
    pub rms_px: f64,
    /// Number of cameras that saw it.
    pub cameras: usize,
    /// The marker's name, once labelled (`primas label`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// The centres it was made from, `[camera, index in that camera's packet]`: kept for
    /// particles (`reconstruct --particles`), whose OpenPTV results list them (`rt_is`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub views: Vec<[u32; 2]>,
}

impl TrackedMarker {
    /// What its label in Foxglove says: its name once labelled, else its track id.
    pub fn caption(&self) -> std::borrow::Cow<'_, str> {
        self.label
            .as_deref()
            .map_or_else(|| std::borrow::Cow::Owned(self.track.to_string()), std::borrow::Cow::Borrowed)
    }
}

/// One rigid body's pose in a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BodyPose {
    pub name: String,
    /// The body origin in world coordinates.
    pub position: [f64; 3],
    /// `world = R · body + position`, R as a unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
    /// R = Rx(a)·Ry(b)·Rz(c), degrees (QTM's default rotation order).
    pub euler_xyz_deg: [f64; 3],
    /// RMS distance of the seen markers from the fitted body.
    pub rms_m: f64,
    pub markers_used: usize,
    /// Per body marker, `None` where not seen.
    pub residuals_m: Vec<Option<f64>>,
    /// Standard deviations of the position and of small rotations about the world axes
    /// (`None` where the fit cannot tell: three markers and no covariance).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_sd_m: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_sd_deg: Option<[f64; 3]>,
}

/// The rigid-body poses of one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BodiesFrame {
    pub frame: u32,
    pub timestamp_us: u64,
    pub bodies: Vec<BodyPose>,
}

/// The 3D markers of one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointsFrame {
    pub frame: u32,
    pub timestamp_us: u64,
    pub points: Vec<TrackedMarker>,
}

/// Writes an MCAP log, with channels made on first use.
pub struct LogWriter {
    writer: write::McapWriter,
    path: PathBuf,
    channels: BTreeMap<String, u16>,
    schemas: BTreeMap<&'static str, u16>,
    sequence: u32,
    last_flush: Instant,
    buffer: Vec<u8>,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter").field("path", &self.path).field("sequence", &self.sequence).finish_non_exhaustive()
    }
}

/// How often [`LogWriter::flush_if_due`] closes the chunk.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);

impl LogWriter {
    /// Creates (or replaces) `path`.
    pub fn create(path: &Path) -> Result<Self> {
        let writer = write::McapWriter::create(path, concat!("primas ", env!("CARGO_PKG_VERSION")))
            .with_context(|| format!("creating {}", path.display()))?;
        Ok(LogWriter {
            writer,
            path: path.to_path_buf(),
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            sequence: 0,
            last_flush: Instant::now(),
            buffer: Vec::with_capacity(1 << 14),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn channel(&mut self, topic: &str, schema: Schema) -> Result<u16> {
        self.channel_of(topic, schema.name, "jsonschema", || schema.json_schema.as_bytes().to_vec(), "json")
    }

    /// The channel of `topic`, added (with its schema, once per schema name) on first use.
    fn channel_of(
        &mut self,
        topic: &str,
        schema_name: &'static str,
        schema_encoding: &str,
        schema_data: impl FnOnce() -> Vec<u8>,
        message_encoding: &str,
    ) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = if let Some(&id) = self.schemas.get(schema_name) {
            id
        } else {
            let id = self.writer.add_schema(schema_name, schema_encoding, &schema_data())?;
            self.schemas.insert(schema_name, id);
            id
        };
        let id = self.writer.add_channel(schema_id, topic, message_encoding)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Writes `value` as JSON on `topic` at `time_ns`.
    pub fn write<T: Serialize>(&mut self, topic: &str, schema: Schema, time_ns: u64, value: &T) -> Result<()> {
        let channel_id = self.channel(topic, schema)?;
        self.buffer.clear();
        serde_json::to_writer(&mut self.buffer, value)?;
        self.write_buffer(channel_id, time_ns)
    }

    /// Writes a frame's centres on [`TOPIC_CENTRES`] in their protobuf form
    /// ([`proto::CentresFrameProto`], the schema a `FileDescriptorSet` in the file).
    pub fn write_centres_protobuf(&mut self, time_ns: u64, frame: &proto::CentresFrameProto) -> Result<()> {
        self.write_protobuf(TOPIC_CENTRES, proto::CENTRES_MESSAGE, proto::centres_descriptor, time_ns, frame)
    }

    /// Writes a protobuf `message` on `topic`; its schema `schema_name`, described by
    /// `descriptor` (a `FileDescriptorSet`, stored once).
    pub fn write_protobuf(
        &mut self,
        topic: &str,
        schema_name: &'static str,
        descriptor: fn() -> Vec<u8>,
        time_ns: u64,
        message: &impl prost::Message,
    ) -> Result<()> {
        let channel_id = self.channel_of(topic, schema_name, "protobuf", descriptor, "protobuf")?;
        self.buffer.clear();
        message.encode(&mut self.buffer)?;
        self.write_buffer(channel_id, time_ns)
    }

    fn write_buffer(&mut self, channel_id: u16, time_ns: u64) -> Result<()> {
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_message(channel_id, self.sequence, time_ns, &self.buffer)
            .with_context(|| format!("writing to {}", self.path.display()))
    }

    /// Stores a metadata record (`name` → key/value pairs).
    pub fn metadata(&mut self, name: &str, values: &BTreeMap<String, String>) -> Result<()> {
        self.writer.write_metadata(name, values).with_context(|| format!("writing to {}", self.path.display()))
    }

    /// Closes the current chunk and flushes it to disk when [`FLUSH_INTERVAL`] has passed
    /// since the last time; returns whether it did.
    pub fn flush_if_due(&mut self) -> Result<bool> {
        if self.last_flush.elapsed() < FLUSH_INTERVAL {
            return Ok(false);
        }
        self.writer.flush().with_context(|| format!("flushing {}", self.path.display()))?;
        self.last_flush = Instant::now();
        Ok(true)
    }

    /// Writes the summary and index and closes the file.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(())
    }
}

/// The start of a track file: the recording's stream description, and the cameras as the
/// camera file, Foxglove frame transforms and per-camera calibrations, all at `t0_us`.
pub fn write_rig(
    writer: &mut LogWriter,
    stream: Option<&StreamInfo>,
    cameras: Option<&[primas_calib::Camera]>,
    t0_us: u64,
) -> Result<()> {
    if let Some(stream) = stream {
        writer.write(TOPIC_STREAM, STREAM_SCHEMA, t0_us * 1000, stream)?;
    }
    let Some(cameras) = cameras else { return Ok(()) };
    let camera_file: serde_json::Value = serde_json::from_str(&primas_calib::file::cameras_to_json(cameras))?;
    writer.write(TOPIC_CAMERAS, CAMERAS_SCHEMA, t0_us * 1000, &camera_file)?;
    writer.write(
        TOPIC_TRANSFORMS,
        FRAME_TRANSFORMS_SCHEMA,
        t0_us * 1000,
        &camera_transforms_json(cameras, Time::from_us(t0_us)),
    )?;
    for (c, cam) in cameras.iter().enumerate() {
        writer.write(
            &calibration_topic(c),
            CAMERA_CALIBRATION_SCHEMA,
            t0_us * 1000,
            &camera_calibration_json(cam, c, Time::from_us(t0_us)),
        )?;
    }
    Ok(())
}

/// A recording's frame rate: its stream description's, else from the first and last
/// frames' counters and timestamps (`(frame, µs)`), else PRIMAS's 100 Hz.
pub fn rate_hz(stream: Option<&StreamInfo>, span: Option<((u32, u64), (u32, u64))>) -> f64 {
    match (stream, span) {
        (Some(s), _) if s.rate_hz > 0.0 => s.rate_hz,
        (_, Some(((a, ta), (b, tb)))) if b > a && tb > ta => f64::from(b - a) / ((tb - ta) as f64 * 1e-6),
        _ => 100.0,
    }
}

/// Everything a command needs from a log.
#[derive(Clone, Debug, Default)]
pub struct Log {
    pub path: PathBuf,
    pub stream: Option<StreamInfo>,
    pub frames: Vec<CentresFrame>,
    pub status: Option<RecordStatus>,
    pub cameras: Option<Vec<primas_calib::Camera>>,
    pub points: Vec<PointsFrame>,
    pub bodies: Vec<BodiesFrame>,
    /// The marker set the points were labelled with.
    pub markerset: Option<primas_recon::MarkerSet>,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    /// Why reading stopped early, when the file is truncated or damaged at its end.
    pub truncated: Option<String>,
}

impl Log {
    /// Camera count: from the stream description, else the widest frame.
    pub fn camera_count(&self) -> usize {
        self.stream
            .as_ref()
            .map_or_else(|| self.frames.iter().map(|f| f.cameras.len()).max().unwrap_or(0), |s| s.cameras.len())
    }

    /// Frame rate: from the stream description, else from the timestamps, else 100 Hz.
    pub fn rate_hz(&self) -> f64 {
        let at = |f: &CentresFrame| (f.frame, f.timestamp_us);
        rate_hz(self.stream.as_ref(), self.frames.first().map(at).zip(self.frames.last().map(at)))
    }

    /// Camera packets stored.
    pub fn packets(&self) -> u64 {
        self.frames.iter().map(|f| f.cameras.iter().filter(|c| c.is_some()).count() as u64).sum()
    }

    /// Camera packets missing from the stored frames.
    pub fn missing_packets(&self) -> u64 {
        self.frames.iter().map(|f| f.cameras.iter().filter(|c| c.is_none()).count() as u64).sum()
    }

    /// Seconds from the first frame to the last (plus one frame period).
    pub fn duration_s(&self) -> f64 {
        match (self.frames.first(), self.frames.last()) {
            (Some(a), Some(b)) => (b.timestamp_us.saturating_sub(a.timestamp_us)) as f64 * 1e-6 + 1.0 / self.rate_hz(),
            _ => self.points.len() as f64 / self.rate_hz(),
        }
    }

    /// Frame `f`'s centres per camera (an empty list for a missing packet), as the
    /// reconstruction takes them: without the centres the firmware flags as merged (two
    /// marker images joined into one blob), which lie between two markers and are right for
    /// neither. With many cameras close pairs of them (hands) made consistent ghosts.
    pub fn pixels(frame: &CentresFrame, cameras: usize) -> Vec<Vec<nalgebra::Vector2<f64>>> {
        (0..cameras)
            .map(|c| {
                frame.cameras.get(c).and_then(Option::as_ref).map_or_else(Vec::new, |cc| {
                    cc.markers
                        .iter()
                        .filter(|m| m.3 & primas_firmware_core::blob::marker_flags::MERGED == 0)
                        .map(|m| nalgebra::Vector2::new(m.0, m.1))
                        .collect()
                })
            })
            .collect()
    }
}

/// Foxglove's `Time`.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_us(us: u64) -> Self {
        Time { sec: us / 1_000_000, nsec: (us % 1_000_000) as u32 * 1000 }
    }
}

/// Foxglove's `ImageAnnotations` of one camera's centres in a frame: written for every
/// camera of every frame, so typed and borrowed (no allocation but the output's) rather
/// than built as a `serde_json::Value` (a map and two keys per marker).
#[derive(Debug, Serialize)]
pub struct CentreAnnotations<'a> {
    circles: [(); 0],
    points: [CentrePoints<'a>; 1],
    texts: [(); 0],
}

#[derive(Debug, Serialize)]
struct CentrePoints<'a> {
    timestamp: Time,
    #[serde(rename = "type")]
    kind: u8,
    points: MarkerPoints<'a>,
    outline_color: Colour,
    outline_colors: [(); 0],
    fill_color: Colour,
    thickness: f64,
}

/// The markers of a camera's packets as Foxglove `Point2`s.
#[derive(Debug)]
struct MarkerPoints<'a>(&'a [CameraCentres]);

impl Serialize for MarkerPoints<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Point2 {
            x: f64,
            y: f64,
        }
        serializer.collect_seq(self.0.iter().flat_map(|c| &c.markers).map(|m| Point2 { x: m.0, y: m.1 }))
    }
}

#[derive(Clone, Copy, Debug, Serialize)]
struct Colour {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

impl<'a> CentreAnnotations<'a> {
    /// The centres of `packets` (one camera's, usually one packet) drawn as green points.
    pub fn new(packets: &'a [CameraCentres], time: Time) -> Self {
        const GREEN: Colour = Colour { r: 0.1, g: 1.0, b: 0.2, a: 1.0 };
        CentreAnnotations {
            circles: [],
            points: [CentrePoints {
                timestamp: time,
                kind: 1, // POINTS
                points: MarkerPoints(packets),
                outline_color: GREEN,
                outline_colors: [],
                fill_color: GREEN,
                thickness: 4.0,
            }],
            texts: [],
        }
    }
}

/// A camera's Foxglove calibration message (OpenCV's `plumb_bob` = k1 k2 p1 p2 k3, or
/// `rational_polynomial` with k4 k5 k6).
pub fn camera_calibration_json(camera: &primas_calib::Camera, index: usize, time: Time) -> serde_json::Value {
    let i = &camera.interior;
    let (k, p) = calibration_k_and_p(i);
    serde_json::json!({
        "timestamp": time,
        "frame_id": format!("camera{index}"),
        "width": camera.width,
        "height": camera.height,
        "distortion_model": foxglove_distortion_model(&i.distortion),
        "D": i.distortion.to_opencv(),
        "K": k,
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": p,
    })
}

/// Foxglove's (ROS's) name of the distortion model of `D = Distortion::to_opencv()`.
pub(crate) fn foxglove_distortion_model(d: &primas_calib::Distortion) -> &'static str {
    if d.fisheye {
        "kannala_brandt"
    } else if d.is_rational() {
        "rational_polynomial"
    } else {
        "plumb_bob"
    }
}

/// Foxglove's `CameraCalibration` `K` (3×3) and `P` (3×4), row-major, of an interior.
pub(crate) fn calibration_k_and_p(i: &primas_calib::Interior) -> ([f64; 9], [f64; 12]) {
    (
        [i.fx, i.skew, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0],
        [i.fx, i.skew, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )
}

/// A black `mono8` image of `width × height` (base64 of zero bytes is all `A`s).
pub fn black_image_json(camera: usize, width: u16, height: u16, time: Time) -> serde_json::Value {
    let bytes = usize::from(width) * usize::from(height);
    let mut data = "A".repeat(bytes.div_ceil(3) * 4);
    // Base64 padding for a length that is not a multiple of 3.
    match bytes % 3 {
        1 => data.replace_range(data.len() - 2.., "=="),
        2 => data.replace_range(data.len() - 1.., "="),
        _ => {}
    }
    serde_json::json!({
        "timestamp": time, "frame_id": format!("camera{camera}"), "width": width, "height": height,
        "encoding": "mono8", "step": width, "data": data,
    })
}

/// `world` → `camera<c>` transforms (the camera frame is OpenCV's: z forward, y down).
pub fn camera_transforms_json(cameras: &[primas_calib::Camera], time: Time) -> serde_json::Value {
    let transforms: Vec<serde_json::Value> = cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let centre = cam.exterior.centre();
            // Camera-to-world rotation.
            let q = nalgebra::UnitQuaternion::from_rotation_matrix(&cam.exterior.rotation.inverse());
            serde_json::json!({
                "timestamp": time,
                "parent_frame_id": "world",
                "child_frame_id": format!("camera{c}"),
                "translation": {"x": centre.x, "y": centre.y, "z": centre.z},
                "rotation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w},
            })
        })
        .collect();
    serde_json::json!({ "transforms": transforms })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reconstructions_centres_leave_out_merged_blobs() {
        let merged = primas_firmware_core::blob::marker_flags::MERGED;
        let saturated = primas_firmware_core::blob::marker_flags::SATURATED;
        let frame = CentresFrame {
            frame: 0,
            timestamp_us: 0,
            cameras: vec![
                Some(CameraCentres {
                    status: 0,
                    markers: vec![Centre(1.0, 2.0, 9, 0), Centre(3.0, 4.0, 20, merged), Centre(5.0, 6.0, 9, saturated)],
                }),
                None,
            ],
        };
        let pixels = Log::pixels(&frame, 3);
        assert_eq!(pixels[0], vec![nalgebra::Vector2::new(1.0, 2.0), nalgebra::Vector2::new(5.0, 6.0)]);
        assert!(pixels[1].is_empty() && pixels[2].is_empty());
    }

    /// The typed annotations are the message Foxglove's schema describes, as a map built
    /// field by field gives it.
    #[test]
    fn centre_annotations_are_foxglove_points() {
        let packets = [CameraCentres { status: 0, markers: vec![Centre(1.5, 2.25, 7, 0), Centre(300.0, 4.0, 9, 1)] }];
        let time = Time::from_us(1_500_002);
        let typed = serde_json::to_value(CentreAnnotations::new(&packets, time)).unwrap();
        let green = serde_json::json!({"r": 0.1, "g": 1.0, "b": 0.2, "a": 1.0});
        let expected = serde_json::json!({
            "circles": [],
            "points": [{
                "timestamp": {"sec": 1, "nsec": 500_002_000},
                "type": 1,
                "points": [{"x": 1.5, "y": 2.25}, {"x": 300.0, "y": 4.0}],
                "outline_color": green,
                "outline_colors": [],
                "fill_color": green,
                "thickness": 4.0
            }],
            "texts": []
        });
        assert_eq!(typed, expected);
        let none = serde_json::to_value(CentreAnnotations::new(&[], time)).unwrap();
        assert_eq!(none["points"][0]["points"], serde_json::json!([]));
    }
}
