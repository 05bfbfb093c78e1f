//! `primas reconstruct`, `primas export` and `primas info`: from a recording to 3D tracks,
//! from tracks to the files analysis tools read, and what a file holds.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use primas_calib::Camera;
use primas_recon::{CorrespondOptions, LinkOptions, Matcher, ParticleLinker, Point, Tracker, TrackerOptions};
use serde::Serialize;

use crate::frame_matchers::FrameMatchers;
use crate::log::proto::{
    POINTS_MESSAGE, PointsFrameProto, SCENE_MESSAGE, SceneUpdateProto, points_descriptor, scene_descriptor,
};
use crate::log::{
    self, CentresFrame, Log, LogWriter, POINTS_SCHEMA, PointsFrame, SCENE_UPDATE_SCHEMA, Time, TrackedMarker,
    marker_look as look,
};
use crate::record::LogFormat;

/// What a reconstruction did.
#[derive(Clone, Debug, PartialEq)]
pub struct ReconstructSummary {
    pub frames: usize,
    pub tracks: usize,
    pub points: usize,
    pub mean_rms_px: f64,
    pub seconds: f64,
}

impl ReconstructSummary {
    pub fn describe(&self, out: &Path) -> String {
        format!(
            "reconstructed {} frames: {} points ({:.1} per frame) on {} tracks, mean reprojection RMS {:.3} px, {:.0} frames/s; wrote {}",
            self.frames,
            self.points,
            self.points as f64 / self.frames.max(1) as f64,
            self.tracks,
            self.mean_rms_px,
            self.frames as f64 / self.seconds.max(1e-9),
            out.display()
        )
    }
}

/// The tracker's settings for `cameras` at `rate_hz`: the centroid noise the cameras were
/// calibrated with (their residual RMS, else 0.1 px) sets the correspondence tolerances.
pub fn tracker_options(cameras: &[Camera], rate_hz: f64) -> TrackerOptions {
    let r: Vec<f64> = cameras.iter().filter_map(|c| c.residual_rms_px).collect();
    let sigma = if r.is_empty() { 0.1 } else { r.iter().sum::<f64>() / r.len() as f64 };
    TrackerOptions { correspond: CorrespondOptions::for_noise(sigma), ..TrackerOptions::at_rate(rate_hz) }
}

/// A frame's reconstructed points as the logs store them.
pub fn tracked_markers(report: &primas_recon::FrameReport) -> Vec<TrackedMarker> {
    report
        .points
        .iter()
        .map(|p| {
            let t = &p.point.triangulated;
            TrackedMarker {
                track: p.track,
                position: t.position.into(),
                rms_px: t.rms_px,
                cameras: t.views,
                label: None,
                views: Vec::new(),
            }
        })
        .collect()
}

/// A frame's particles with the tracks [`ParticleLinker`] gave them, as the logs store them.
fn particle_markers(points: &[Point], tracks: &[u64]) -> Vec<TrackedMarker> {
    points
        .iter()
        .zip(tracks)
        .map(|(p, &track)| {
            let t = &p.triangulated;
            let views = p.views.iter().map(|&(c, k)| [c, k].map(|i| u32::try_from(i).unwrap_or(u32::MAX))).collect();
            TrackedMarker { track, position: t.position.into(), rms_px: t.rms_px, cameras: t.views, label: None, views }
        })
        .collect()
}

/// Reconstructs and tracks every frame of `log` with `cameras`; writes the track file.
pub fn reconstruct(log: &Log, cameras: &[Camera], out: &Path, progress: bool) -> Result<ReconstructSummary> {
    reconstruct_with(log, cameras, out, progress, &Search::default())
}

/// Tolerances of the correspondence search that override the ones derived from the
/// cameras' calibration residuals (for data whose calibration is poorer than it says, e.g.
/// OpenPTV's), and the observed volume (for epipolar curves through refractive windows; with
/// straight rays no point is made outside it).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Search {
    pub epipolar_tol_px: Option<f64>,
    pub reprojection_tol_px: Option<f64>,
    /// `[min corner, max corner]`, metres.
    pub volume: Option<[primas_calib::Vec3; 2]>,
    /// Threads for each frame's search (None or 1: one); with `particles`, threads matching
    /// a frame each ([`FrameMatchers`]). The tracks are the same with any.
    pub threads: Option<usize>,
    /// [`TrackerOptions::max_speed`], m/s.
    pub max_speed: Option<f64>,
    /// With `particles`: the longest step a frame, metres, instead of `max_speed` / rate (an
    /// OpenPTV project's search box, given per frame).
    pub max_step_m: Option<f64>,
    /// [`TrackerOptions::gate`], metres.
    pub gate: Option<f64>,
    /// Dense particles in a flow: each frame's points found without predictions, then
    /// linked by [`ParticleLinker`] (steps up to `max_speed` / rate, changes up to `gate`).
    pub particles: bool,
    /// With `particles`: [`LinkOptions::bridge_gaps`].
    pub bridge_gaps: usize,
    /// [`CorrespondOptions::min_views`] (None: 2).
    pub min_views: Option<usize>,
    /// How the points (`/primas/points`) and the Foxglove spheres (`/markers`) are stored.
    pub log_format: LogFormat,
}

/// [`reconstruct`] with the correspondence search set by hand.
pub fn reconstruct_with(
    log: &Log,
    cameras: &[Camera],
    out: &Path,
    progress: bool,
    search: &Search,
) -> Result<ReconstructSummary> {
    let n = log.camera_count();
    if log.frames.is_empty() {
        bail!("{}: the recording has no frames", log.path.display());
    }
    if cameras.len() != n {
        bail!("the camera file has {} cameras but the recording {} has {n}", cameras.len(), log.path.display());
    }
    let mut run = Reconstruction::start(&log.path, log.stream.as_ref(), cameras, log.rate_hz(), out, search)?;
    let bar =
        if progress { indicatif::ProgressBar::new(log.frames.len() as u64) } else { indicatif::ProgressBar::hidden() };
    for frame in &log.frames {
        run.frame(frame)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    run.finish()
}

/// Reconstructs a recording file as it is read, in memory that does not grow with its
/// length: the cameras are `cameras`, else the recording's own. Returns what was done and,
/// for a truncated file, why reading stopped.
pub fn reconstruct_file(
    recording: &Path,
    cameras: Option<Vec<Camera>>,
    out: &Path,
    progress: bool,
    search: &Search,
) -> Result<(ReconstructSummary, Option<String>)> {
    let mut reader = log::LogReader::open(recording)?;
    let length = std::fs::metadata(recording).map_or(0, |m| m.len());
    // Everything before the first frames: the description and the rig. Without a
    // description the rate comes from the first frames' timestamps.
    let mut header = Log { path: recording.to_path_buf(), ..Log::default() };
    loop {
        match reader.next_entry()? {
            Some(log::Entry::Centres(f)) => {
                header.frames.push(f);
                let described = header.stream.as_ref().is_some_and(|s| s.rate_hz > 0.0);
                if described || header.frames.len() >= RATE_FRAMES {
                    break;
                }
            }
            Some(entry) => header.add(entry),
            None => break,
        }
    }
    if header.frames.is_empty() {
        bail!("{}: the recording has no frames", recording.display());
    }
    let Some(cameras) = cameras.or_else(|| header.cameras.take()) else {
        bail!("{} holds no cameras: give --cameras CAMERAS.json (or record with --cameras)", recording.display())
    };
    let mut run = Reconstruction::start(recording, header.stream.as_ref(), &cameras, header.rate_hz(), out, search)?;
    let bar = if progress { indicatif::ProgressBar::new(length) } else { indicatif::ProgressBar::hidden() };
    for frame in &header.frames {
        run.frame(frame)?;
    }
    // The rest of the log is read and decoded on a thread of its own, a few frames ahead:
    // decompressing and decoding a studio's centres on the reconstruction's thread cost
    // a third of its time.
    std::thread::scope(|scope| {
        let (ahead, frames) = std::sync::mpsc::sync_channel::<Result<(log::CentresFrame, u64)>>(READ_AHEAD);
        let reading = scope.spawn(move || {
            loop {
                let read = match reader.next_entry() {
                    Ok(Some(log::Entry::Centres(frame))) => Ok((frame, reader.position())),
                    Ok(Some(_)) => continue,
                    Ok(None) => break,
                    Err(e) => Err(e),
                };
                let failed = read.is_err();
                // The reconstruction has stopped (an error) when no one receives.
                if ahead.send(read).is_err() || failed {
                    break;
                }
            }
            reader.truncated.take()
        });
        for read in frames {
            let (frame, position) = read?;
            run.frame(&frame)?;
            if run.frames % 256 == 0 {
                bar.set_position(position);
            }
        }
        let truncated = reading.join().map_err(|_| anyhow::anyhow!("{}: its reader failed", recording.display()))?;
        bar.finish_and_clear();
        Ok((run.finish()?, truncated))
    })
}

/// Frames read ahead for the rate of a recording without a stream description.
const RATE_FRAMES: usize = 100;

/// Frames decoded ahead of the reconstruction (a studio's are a few hundred kB each).
const READ_AHEAD: usize = 16;

/// How a reconstruction finds its points and tracks.
enum Engine<'a> {
    /// Markers: the tracker's predictions guide each frame's search.
    Markers(Tracker<'a>),
    /// Particles in a flow: each frame matched alone, then linked; a frame's tracks are
    /// known once the next frame is in, so one frame is held back. With more than one
    /// thread the frames are matched on [`FrameMatchers`] ahead of the linking, `waiting`
    /// their numbers and timestamps in order.
    Particles {
        matching: ParticleMatching<'a>,
        linker: ParticleLinker,
        held: Option<(u32, u64, Vec<Point>)>,
        waiting: std::collections::VecDeque<(u32, u64)>,
    },
    /// Every frame written.
    Finished,
}

/// Where particle frames are matched.
enum ParticleMatching<'a> {
    /// On the reconstruction's thread (one thread asked for).
    Here(Box<Matcher<'a>>),
    /// On threads of their own, a frame each at a time.
    Threads(FrameMatchers),
}

/// A reconstruction under way: frames in, the track file written as they come.
pub struct Reconstruction<'a> {
    engine: Engine<'a>,
    writer: LogWriter,
    stream: Option<log::StreamInfo>,
    cameras: &'a [Camera],
    recording: std::path::PathBuf,
    rig_written: bool,
    frames: usize,
    points: usize,
    rms_sum: f64,
    tracks: std::collections::BTreeSet<u64>,
    started: std::time::Instant,
    /// How each frame's spheres and points are written.
    frames_out: TrackFrames,
}

impl std::fmt::Debug for Reconstruction<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Reconstruction")
            .field("recording", &self.recording)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl<'a> Reconstruction<'a> {
    /// Starts the track file `out` for a recording (named `recording` in errors) of
    /// `stream` at `rate_hz`, reconstructed with `cameras`.
    pub fn start(
        recording: &Path,
        stream: Option<&log::StreamInfo>,
        cameras: &'a [Camera],
        rate_hz: f64,
        out: &Path,
        search: &Search,
    ) -> Result<Self> {
        if let Some(stream) = stream {
            if stream.cameras.len() != cameras.len() {
                bail!(
                    "the camera file has {} cameras but the recording {} has {}",
                    cameras.len(),
                    recording.display(),
                    stream.cameras.len()
                );
            }
            for (c, (cam, s)) in cameras.iter().zip(&stream.cameras).enumerate() {
                if (cam.width, cam.height) != (u32::from(s.width), u32::from(s.height)) {
                    bail!(
                        "camera {c}: the camera file says {}x{} px, the recording {}x{} px",
                        cam.width,
                        cam.height,
                        s.width,
                        s.height
                    );
                }
            }
        }
        let mut options = tracker_options(cameras, rate_hz);
        if let Some(t) = search.epipolar_tol_px {
            options.correspond.epipolar_tol_px = t;
        }
        if let Some(t) = search.reprojection_tol_px {
            options.correspond.reprojection_tol_px = t;
        }
        options.correspond.volume = search.volume.or(options.correspond.volume);
        options.correspond.min_views = search.min_views.unwrap_or(options.correspond.min_views);
        options.correspond.validate(cameras).map_err(|e| anyhow::anyhow!("the search: {e}"))?;
        options.correspond.threads = search.threads.unwrap_or(1);
        options.max_speed = search.max_speed.unwrap_or(options.max_speed);
        options.gate = search.gate.unwrap_or(options.gate);
        let engine = if search.particles {
            let max_step = search.max_step_m.or(search.max_speed.map(|v| v / rate_hz));
            let (Some(max_step), Some(gate)) = (max_step, search.gate) else {
                bail!("particles in a flow need their largest speed and step change (--max-speed and --gate)");
            };
            let link = LinkOptions { max_step, max_change: gate, bridge_gaps: search.bridge_gaps };
            link.validate().map_err(|e| {
                anyhow::anyhow!(
                    "{e} (from a step of {max_step} m a frame at {rate_hz} Hz, --gate {gate}, --bridge-gaps {})",
                    search.bridge_gaps
                )
            })?;
            let matching = match options.correspond.threads {
                0 | 1 => ParticleMatching::Here(Box::new(Matcher::new(cameras, options.correspond))),
                threads => ParticleMatching::Threads(FrameMatchers::new(cameras, options.correspond, threads)?),
            };
            Engine::Particles {
                matching,
                linker: ParticleLinker::new(link),
                held: None,
                waiting: std::collections::VecDeque::new(),
            }
        } else {
            Engine::Markers(Tracker::new(cameras, options))
        };
        Ok(Reconstruction {
            engine,
            writer: LogWriter::create(out)?,
            stream: stream.cloned(),
            cameras,
            recording: recording.to_path_buf(),
            rig_written: false,
            frames: 0,
            points: 0,
            rms_sum: 0.0,
            tracks: std::collections::BTreeSet::new(),
            started: std::time::Instant::now(),
            frames_out: TrackFrames::new(search.log_format),
        })
    }

    /// Reconstructs and tracks one frame and writes its points.
    pub fn frame(&mut self, frame: &CentresFrame) -> Result<()> {
        let n = self.cameras.len();
        if frame.cameras.len() > n {
            bail!(
                "{}: frame {} has {} cameras but the camera file {n}",
                self.recording.display(),
                frame.frame,
                frame.cameras.len()
            );
        }
        if !self.rig_written {
            log::write_rig(&mut self.writer, self.stream.as_ref(), Some(self.cameras), frame.timestamp_us)?;
            self.rig_written = true;
        }
        let centres = Log::pixels(frame, n);
        match &mut self.engine {
            Engine::Markers(tracker) => {
                let markers = tracked_markers(&tracker.process(&centres));
                self.write(frame.frame, frame.timestamp_us, markers)
            }
            Engine::Finished => Ok(()),
            Engine::Particles { matching: ParticleMatching::Here(matcher), .. } => {
                let points = matcher.frame(&centres, &[]);
                self.link_particles(frame.frame, frame.timestamp_us, points)
            }
            Engine::Particles { matching: ParticleMatching::Threads(matchers), waiting, .. } => {
                waiting.push_back((frame.frame, frame.timestamp_us));
                matchers.submit(centres)?;
                self.link_matched(false)
            }
        }
    }

    /// Links the frames the matching threads have handed back, in order: those back
    /// already, and more while as many frames as they hold are in flight (all with `all`).
    fn link_matched(&mut self, all: bool) -> Result<()> {
        loop {
            let Engine::Particles { matching: ParticleMatching::Threads(matchers), waiting, .. } = &mut self.engine
            else {
                return Ok(());
            };
            let wait = all || matchers.full();
            let Some(points) = matchers.next(wait)? else { return Ok(()) };
            let Some((number, timestamp_us)) = waiting.pop_front() else { return Ok(()) };
            self.link_particles(number, timestamp_us, points)?;
        }
    }

    /// Links a frame's particles to the frame before, and writes that one (its tracks now
    /// known).
    fn link_particles(&mut self, number: u32, timestamp_us: u64, points: Vec<Point>) -> Result<()> {
        let Engine::Particles { linker, held, .. } = &mut self.engine else { return Ok(()) };
        let ids = linker.push(points.iter().map(|p| p.triangulated.position).collect());
        match (held.replace((number, timestamp_us, points)), ids) {
            (Some((number, timestamp_us, points)), Some(ids)) => {
                self.write(number, timestamp_us, particle_markers(&points, &ids))
            }
            _ => Ok(()),
        }
    }

    /// Writes one frame's tracked points.
    fn write(&mut self, number: u32, timestamp_us: u64, markers: Vec<TrackedMarker>) -> Result<()> {
        self.frames += 1;
        self.points += markers.len();
        self.rms_sum += markers.iter().map(|m| m.rms_px).sum::<f64>();
        self.tracks.extend(markers.iter().map(|m| m.track));
        let points = PointsFrame { frame: number, timestamp_us, points: markers };
        self.frames_out.write(&mut self.writer, &points, true)?;
        self.writer.flush_if_due()?;
        Ok(())
    }

    /// Writes the frame held back, if any, and closes the track file.
    pub fn finish(mut self) -> Result<ReconstructSummary> {
        self.link_matched(true)?;
        let engine = std::mem::replace(&mut self.engine, Engine::Finished);
        if let Engine::Particles { linker, held: Some((number, timestamp_us, points)), .. } = engine {
            let ids = linker.finish();
            self.write(number, timestamp_us, particle_markers(&points, &ids))?;
        }
        self.writer.finish()?;
        Ok(ReconstructSummary {
            frames: self.frames,
            tracks: self.tracks.len(),
            points: self.points,
            mean_rms_px: self.rms_sum / self.points.max(1) as f64,
            seconds: self.started.elapsed().as_secs_f64(),
        })
    }
}

/// The one writer of a track file's frames: `/markers` (Foxglove spheres) and
/// `/primas/points`, as JSON or as protobuf ([`LogFormat`]; the messages kept between frames).
#[derive(Debug, Default)]
pub struct TrackFrames {
    protobuf: Option<Box<(PointsFrameProto, SceneUpdateProto)>>,
}

impl TrackFrames {
    pub fn new(format: LogFormat) -> Self {
        TrackFrames { protobuf: (format == LogFormat::Protobuf).then(Box::default) }
    }

    /// Writes `frame`'s points, and its spheres first when `spheres`.
    pub fn write(&mut self, writer: &mut LogWriter, frame: &PointsFrame, spheres: bool) -> Result<()> {
        let (timestamp_us, time_ns) = (frame.timestamp_us, frame.timestamp_us * 1000);
        if let Some(messages) = &mut self.protobuf {
            let (points, scene) = &mut **messages;
            if spheres {
                scene.fill(&frame.points, timestamp_us);
                writer.write_protobuf(log::TOPIC_MARKERS, SCENE_MESSAGE, scene_descriptor, time_ns, scene)?;
            }
            points.fill(frame);
            writer.write_protobuf(log::TOPIC_POINTS, POINTS_MESSAGE, points_descriptor, time_ns, points)
        } else {
            if spheres {
                let scene = scene_update(&frame.points, Time::from_us(timestamp_us));
                writer.write(log::TOPIC_MARKERS, SCENE_UPDATE_SCHEMA, time_ns, &scene)?;
            }
            writer.write(log::TOPIC_POINTS, POINTS_SCHEMA, time_ns, frame)
        }
    }
}

/// The markers of a frame as Foxglove spheres (2 cm) with their names (or track ids) as
/// labels: a `foxglove.SceneUpdate`, typed (a `serde_json::Value` of maps cost a tenth of a
/// studio reconstruction). Fields in alphabetical order: the bytes `json!` wrote before.
pub fn scene_update(markers: &[TrackedMarker], time: Time) -> SceneUpdate<'_> {
    let pose =
        |p: [f64; 3]| Pose { orientation: Quaternion { w: 1.0, x: 0.0, y: 0.0, z: 0.0 }, position: Xyz::from(p) };
    let rgba = |[r, g, b, a]: [f64; 4]| Rgba { a, b, g, r };
    let d = look::SPHERE_M;
    let spheres = markers
        .iter()
        .map(|m| Sphere { color: rgba(look::SPHERE_RGBA), pose: pose(m.position), size: Xyz { x: d, y: d, z: d } })
        .collect();
    let texts = markers
        .iter()
        .map(|m| {
            let mut p = m.position;
            p[2] += look::LABEL_ABOVE_M;
            Text {
                billboard: true,
                color: rgba(look::LABEL_RGBA),
                font_size: look::LABEL_FONT,
                pose: pose(p),
                scale_invariant: true,
                text: m.caption(),
            }
        })
        .collect();
    SceneUpdate {
        deletions: [],
        entities: [SceneEntity {
            arrows: [],
            cubes: [],
            cylinders: [],
            frame_id: "world",
            frame_locked: false,
            id: "markers",
            lifetime: SortedTime { nsec: 0, sec: 0 },
            lines: [],
            metadata: [],
            models: [],
            spheres,
            texts,
            timestamp: SortedTime { nsec: time.nsec, sec: time.sec },
            triangles: [],
        }],
    }
}

/// [`scene_update`]'s message.
#[derive(Debug, Serialize)]
pub struct SceneUpdate<'a> {
    deletions: [(); 0],
    entities: [SceneEntity<'a>; 1],
}

#[derive(Debug, Serialize)]
struct SceneEntity<'a> {
    arrows: [(); 0],
    cubes: [(); 0],
    cylinders: [(); 0],
    frame_id: &'static str,
    frame_locked: bool,
    id: &'static str,
    lifetime: SortedTime,
    lines: [(); 0],
    metadata: [(); 0],
    models: [(); 0],
    spheres: Vec<Sphere>,
    texts: Vec<Text<'a>>,
    timestamp: SortedTime,
    triangles: [(); 0],
}

/// Foxglove's `Time` with its fields in alphabetical order.
#[derive(Debug, Serialize)]
struct SortedTime {
    nsec: u32,
    sec: u64,
}

#[derive(Debug, Serialize)]
struct Sphere {
    color: Rgba,
    pose: Pose,
    size: Xyz,
}

#[derive(Debug, Serialize)]
#[allow(clippy::struct_field_names)] // Foxglove's `TextPrimitive` names its field `text`.
struct Text<'a> {
    billboard: bool,
    color: Rgba,
    font_size: f64,
    pose: Pose,
    scale_invariant: bool,
    text: std::borrow::Cow<'a, str>,
}

#[derive(Debug, Serialize)]
struct Pose {
    orientation: Quaternion,
    position: Xyz,
}

#[derive(Debug, Serialize)]
struct Quaternion {
    w: f64,
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Debug, Serialize)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

impl From<[f64; 3]> for Xyz {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Xyz { x, y, z }
    }
}

#[derive(Debug, Serialize)]
struct Rgba {
    a: f64,
    b: f64,
    g: f64,
    r: f64,
}

/// Marker-by-frame positions: the shape every export format wants. A column is a named
/// marker (all the tracks it was labelled on, joined) or, where unlabelled, one track.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectories {
    pub rate_hz: f64,
    /// Column names: the marker's label, or `T0042` for unlabelled track 42.
    pub columns: Vec<String>,
    /// Which columns are labelled markers (the others are tracks).
    pub labelled: Vec<bool>,
    /// Box frame counters, one row each.
    pub frames: Vec<u32>,
    /// `positions[row][column]`, in metres.
    pub positions: Vec<Vec<Option<[f64; 3]>>>,
    pub rms_px: Vec<Vec<Option<f64>>>,
    /// The track each sample came from.
    pub track: Vec<Vec<Option<u64>>>,
}

/// The columns of a track file, gathered from its points and bodies in one pass: labelled
/// markers first (in the marker set's order when the file holds one, else by name), then
/// unlabelled tracks by id, then each rigid body's four virtual points. Memory grows with
/// the columns, not the frames.
#[derive(Clone, Debug, Default)]
struct Layout {
    names: std::collections::BTreeSet<String>,
    /// The unlabelled tracks met while adding frames.
    tracks: std::collections::BTreeSet<u64>,
    bodies: Vec<String>,
    rows: usize,
    columns: Vec<String>,
    labelled: usize,
    column_of_label: BTreeMap<String, usize>,
    /// Once finished, the unlabelled tracks in column order (sorted: a track's column is
    /// found by binary search). An hour of tracks is tens of thousands of columns, so each
    /// costs one id here and one name in the sheet, nothing more.
    track_ids: Vec<u64>,
}

impl Layout {
    fn add_points(&mut self, f: &PointsFrame) {
        self.rows += 1;
        for p in &f.points {
            match &p.label {
                Some(l) => {
                    if !self.names.contains(l) {
                        self.names.insert(l.clone());
                    }
                }
                None => {
                    self.tracks.insert(p.track);
                }
            }
        }
    }

    fn add_bodies(&mut self, f: &log::BodiesFrame) {
        for b in &f.bodies {
            if !self.bodies.contains(&b.name) {
                self.bodies.push(b.name.clone());
            }
        }
    }

    /// Fixes the columns once every frame was added.
    fn finish(&mut self, markerset: Option<&primas_recon::MarkerSet>) {
        let mut columns: Vec<String> = Vec::new();
        if let Some(set) = markerset {
            columns.extend(set.markers.iter().filter(|m| self.names.contains(m.as_str())).cloned());
        }
        for n in &self.names {
            if !columns.iter().any(|c| c == n) {
                columns.push(n.clone());
            }
        }
        self.labelled = columns.len();
        self.track_ids = std::mem::take(&mut self.tracks).into_iter().collect();
        columns.extend(self.track_ids.iter().map(|t| format!("T{t:04}")));
        self.column_of_label = columns[..self.labelled].iter().enumerate().map(|(k, c)| (c.clone(), k)).collect();
        for name in &self.bodies {
            for axis in ["O", "X", "Y", "Z"] {
                columns.push(format!("{name}_{axis}"));
            }
        }
        self.columns = columns;
    }

    /// The sheet of the finished layout (its columns move into it).
    fn sheet(&mut self, rate_hz: f64) -> Sheet {
        let tracks = self.labelled + self.track_ids.len();
        let columns = std::mem::take(&mut self.columns);
        Sheet {
            rate_hz,
            labelled: (0..columns.len()).map(|k| k < self.labelled || k >= tracks).collect(),
            columns,
            rows: self.rows,
        }
    }

    /// One frame's samples, by column: its points, and its bodies' virtual points.
    fn row(&self, f: &PointsFrame, bodies: Option<&log::BodiesFrame>) -> Vec<Sample> {
        let mut row: Vec<Sample> = f
            .points
            .iter()
            .filter_map(|p| {
                let k = match &p.label {
                    Some(l) => self.column_of_label.get(l.as_str()).copied(),
                    None => self.track_ids.binary_search(&p.track).ok().map(|i| self.labelled + i),
                };
                Some(Sample { column: k?, position: p.position, rms_px: Some(p.rms_px), track: Some(p.track) })
            })
            .collect();
        let first = self.labelled + self.track_ids.len();
        for b in bodies.iter().flat_map(|f| &f.bodies) {
            let Some(k) = self.bodies.iter().position(|n| *n == b.name) else { continue };
            let [x, y, z, w] = b.rotation_xyzw;
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let origin = primas_calib::Vec3::from(b.position);
            let points = [
                origin,
                origin + q * primas_calib::Vec3::x() * 0.1,
                origin + q * primas_calib::Vec3::y() * 0.1,
                origin + q * primas_calib::Vec3::z() * 0.1,
            ];
            for (i, p) in points.iter().enumerate() {
                row.push(Sample { column: first + 4 * k + i, position: (*p).into(), rms_px: None, track: None });
            }
        }
        // One sample per column (the last, as a dense row would keep), in column order.
        row.reverse();
        row.sort_by_key(|s| s.column);
        row.dedup_by_key(|s| s.column);
        row
    }
}

/// One marker of one frame in an export: its column and what is known of it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sample {
    column: usize,
    position: [f64; 3],
    rms_px: Option<f64>,
    track: Option<u64>,
}

/// What an export format's header needs: the rate, the columns and which are named
/// markers (or rigid-body points) rather than tracks, and the number of rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Sheet {
    pub rate_hz: f64,
    pub columns: Vec<String>,
    pub labelled: Vec<bool>,
    pub rows: usize,
}

pub(crate) fn no_points(path: &Path) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: no reconstructed points (topic {}); make a track file with `primas reconstruct`",
        path.display(),
        log::TOPIC_POINTS
    )
}

impl Trajectories {
    /// Gathers the markers of a track file: labelled markers first (in the marker set's
    /// order when the file holds one, else by name), then unlabelled tracks by id, then
    /// each rigid body as four named virtual points, as C3D readers show bodies: its origin
    /// (`NAME_O`) and the ends of its x, y and z axes 100 mm out (`NAME_X`, `_Y`, `_Z`).
    pub fn from_log(log: &Log) -> Result<Self> {
        if log.points.is_empty() {
            return Err(no_points(&log.path));
        }
        let mut layout = Layout::default();
        log.points.iter().for_each(|f| layout.add_points(f));
        log.bodies.iter().for_each(|f| layout.add_bodies(f));
        layout.finish(log.markerset.as_ref());
        let bodies_of: BTreeMap<u32, &log::BodiesFrame> = log.bodies.iter().map(|b| (b.frame, b)).collect();
        let sheet = layout.sheet(log.rate_hz());
        let mut t = Trajectories {
            rate_hz: sheet.rate_hz,
            labelled: sheet.labelled,
            columns: sheet.columns,
            frames: Vec::with_capacity(log.points.len()),
            positions: Vec::with_capacity(log.points.len()),
            rms_px: Vec::with_capacity(log.points.len()),
            track: Vec::with_capacity(log.points.len()),
        };
        let cols = t.columns.len();
        for f in &log.points {
            let (mut positions, mut rms_px, mut track) = (vec![None; cols], vec![None; cols], vec![None; cols]);
            for s in layout.row(f, bodies_of.get(&f.frame).copied()) {
                positions[s.column] = Some(s.position);
                rms_px[s.column] = s.rms_px;
                track[s.column] = s.track;
            }
            t.frames.push(f.frame);
            t.positions.push(positions);
            t.rms_px.push(rms_px);
            t.track.push(track);
        }
        Ok(t)
    }

    /// The header every export format writes.
    pub fn sheet(&self) -> Sheet {
        Sheet {
            rate_hz: self.rate_hz,
            columns: self.columns.clone(),
            labelled: self.labelled.clone(),
            rows: self.frames.len(),
        }
    }

    pub fn label(&self, k: usize) -> String {
        self.columns[k].clone()
    }

    /// Fills gaps of at most `max_gap` frames in place: named markers from `set`'s rigid
    /// segments where they cover the gap, everything else by the spline. Filled samples
    /// have no track and no reprojection RMS. Returns the samples filled.
    pub fn fill_gaps(&mut self, set: Option<&primas_recon::MarkerSet>, max_gap: usize) -> primas_recon::Filled {
        let mut filled = primas_recon::Filled::default();
        let to_vec = |p: &Option<[f64; 3]>| p.map(|p| primas_calib::Vec3::new(p[0], p[1], p[2]));
        let model = set.and_then(|s| s.model().ok());
        // The set's markers that are columns here, in the set's order.
        let named: Vec<Option<usize>> = model
            .as_ref()
            .map(|m| m.names.iter().map(|n| self.columns.iter().position(|c| c == n)).collect())
            .unwrap_or_default();
        if let Some(model) = &model {
            let mut rows: Vec<Vec<Option<primas_calib::Vec3>>> =
                self.positions.iter().map(|r| named.iter().map(|k| k.and_then(|k| to_vec(&r[k]))).collect()).collect();
            filled = primas_recon::fill_from_model(model, &mut rows, max_gap);
            for (r, row) in self.positions.iter_mut().zip(&rows) {
                for (k, p) in named.iter().zip(row) {
                    if let (Some(k), Some(p)) = (k, p) {
                        r[*k] = Some((*p).into());
                    }
                }
            }
        }
        for k in 0..self.columns.len() {
            if named.contains(&Some(k)) {
                continue;
            }
            let mut column: Vec<Option<primas_calib::Vec3>> = self.positions.iter().map(|r| to_vec(&r[k])).collect();
            let before = column.iter().flatten().count();
            primas_recon::fill_gaps(&mut column, max_gap);
            filled.spline += column.iter().flatten().count() - before;
            for (r, p) in self.positions.iter_mut().zip(column) {
                r[k] = p.map(Into::into);
            }
        }
        filled
    }
}

/// Export formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// C3D (Intel floats, millimetres), as biomechanics tools read it.
    C3d,
    /// OpenSim's marker file (tab-separated, millimetres).
    Trc,
    /// One row per marker per frame: frame, time_s, track, x_m, y_m, z_m, rms_px, label.
    Csv,
    /// Rigid-body poses of a labelled file (`primas label`), one row per body per frame:
    /// position, quaternion, Euler angles (x, y, z body axes), RMS, markers, SDs.
    Bodies,
    /// OpenPTV's results, `rt_is.FRAME` and `ptv_is.FRAME` per frame in the folder `--out`
    /// (millimetres; [`crate::openptv`]).
    Openptv,
}

/// Writes `t` to `out` in `format` (for [`Format::Bodies`] use [`crate::labels::bodies_csv`]).
pub fn export(t: &Trajectories, format: Format, out: &Path) -> Result<()> {
    let file = std::fs::File::create(out).with_context(|| format!("writing {}", out.display()))?;
    let mut exporter = Exporter::begin(format, t.sheet(), std::io::BufWriter::new(file), out)?;
    let mut samples = Vec::new();
    for row in 0..t.frames.len() {
        samples.clear();
        samples.extend(t.positions[row].iter().enumerate().filter_map(|(column, p)| {
            Some(Sample { column, position: (*p)?, rms_px: t.rms_px[row][column], track: t.track[row][column] })
        }));
        exporter.row(t.frames[row], &samples)?;
    }
    exporter.finish().map(drop)
}

/// What [`export_file`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportSummary {
    pub sheet: Sheet,
}

/// Exports a track file as it is read, in two passes (the columns, then the rows), in
/// memory that grows with the columns, not the frames: for recordings of any length.
pub fn export_file(tracks: &Path, format: Format, out: &Path) -> Result<ExportSummary> {
    match format {
        Format::Bodies => bail!("rigid-body poses are not trajectories: export them from the log"),
        Format::Openptv => bail!("OpenPTV's results are a folder of files per frame: crate::openptv::export"),
        _ => {}
    }
    let mut reader = log::LogReader::open(tracks)?;
    let mut layout = Layout::default();
    let (mut markerset, mut stream) = (None, None);
    let mut span: Option<((u32, u64), (u32, u64))> = None;
    while let Some(entry) = reader.next_entry()? {
        match entry {
            log::Entry::Points(f) => layout.add_points(&f),
            // The rate as `Log::rate_hz` gives it (from the centres, where the file has them).
            log::Entry::Centres(f) => {
                let here = (f.frame, f.timestamp_us);
                span = Some(span.map_or((here, here), |(first, _)| (first, here)));
            }
            log::Entry::Bodies(f) => layout.add_bodies(&f),
            log::Entry::Markerset(m) => markerset = Some(m),
            log::Entry::Stream(s) => stream = Some(s),
            _ => {}
        }
    }
    if layout.rows == 0 {
        return Err(no_points(tracks));
    }
    layout.finish(markerset.as_ref());
    let sheet = layout.sheet(log::rate_hz(stream.as_ref(), span));
    let file = std::fs::File::create(out).with_context(|| format!("writing {}", out.display()))?;
    let mut exporter = Exporter::begin(format, sheet, std::io::BufWriter::new(file), out)?;
    // Second pass. A frame's bodies are written just before or just after its points:
    // a row goes out when the next frame's points arrive.
    let mut reader = log::LogReader::open(tracks)?;
    let mut held: Option<PointsFrame> = None;
    let mut bodies: BTreeMap<u32, log::BodiesFrame> = BTreeMap::new();
    let mut emit = |held: PointsFrame, bodies: &mut BTreeMap<u32, log::BodiesFrame>| -> Result<()> {
        let b = bodies.remove(&held.frame);
        bodies.retain(|&f, _| f > held.frame);
        exporter.row(held.frame, &layout.row(&held, b.as_ref()))
    };
    while let Some(entry) = reader.next_entry()? {
        match entry {
            log::Entry::Points(f) => {
                if let Some(h) = held.replace(f) {
                    emit(h, &mut bodies)?;
                }
            }
            // Bounded: only frames near the held one are waited for.
            log::Entry::Bodies(f) if bodies.len() < 64 => {
                bodies.insert(f.frame, f);
            }
            _ => {}
        }
    }
    if let Some(h) = held.take() {
        emit(h, &mut bodies)?;
    }
    Ok(ExportSummary { sheet: exporter.finish()? })
}

/// Writes an export format row by row.
struct Exporter<W: std::io::Write> {
    format: Format,
    sheet: Sheet,
    out: W,
    rows: usize,
    first_frame: Option<u32>,
    bytes: usize,
    line: String,
}

impl<W: std::io::Write> Exporter<W> {
    /// Writes the header of `format` for `sheet` (`path` names the file in TRC's header
    /// and in errors).
    fn begin(format: Format, sheet: Sheet, mut out: W, path: &Path) -> Result<Self> {
        let header: Vec<u8> = match format {
            Format::C3d => crate::c3d::header(&sheet)?,
            Format::Trc => trc_header(&sheet, path).into_bytes(),
            Format::Csv => b"frame,time_s,track,x_m,y_m,z_m,rms_px,label\n".to_vec(),
            Format::Bodies => bail!("rigid-body poses are not trajectories: export them from the log"),
            Format::Openptv => bail!("OpenPTV's results are a folder of files per frame: crate::openptv::export"),
        };
        out.write_all(&header).with_context(|| format!("writing {}", path.display()))?;
        Ok(Exporter { format, sheet, out, rows: 0, first_frame: None, bytes: header.len(), line: String::new() })
    }

    /// Writes one frame: its samples in column order (the columns without one are empty).
    fn row(&mut self, frame: u32, samples: &[Sample]) -> Result<()> {
        let f0 = *self.first_frame.get_or_insert(frame);
        let (s, t) = (&self.sheet, &mut self.line);
        t.clear();
        // A dense row's cell k: the sample for column k, if any.
        let dense = || {
            let mut next = samples.iter().peekable();
            (0..s.columns.len()).map(move |k| next.next_if(|x| x.column == k).map(|x| x.position))
        };
        match self.format {
            Format::Csv => {
                for x in samples {
                    let _ = writeln!(
                        t,
                        "{frame},{:.6},{},{},{},{},{:.4},{}",
                        (f64::from(frame) - f64::from(f0)) / s.rate_hz,
                        x.track.map_or_else(String::new, |id| id.to_string()),
                        x.position[0],
                        x.position[1],
                        x.position[2],
                        x.rms_px.unwrap_or(f64::NAN),
                        if s.labelled[x.column] { s.columns[x.column].as_str() } else { "" }
                    );
                }
            }
            Format::Trc => {
                let _ = write!(t, "{}\t{:.6}", self.rows + 1, self.rows as f64 / s.rate_hz);
                for p in dense() {
                    match p {
                        Some(p) => {
                            let _ = write!(t, "\t{:.4}\t{:.4}\t{:.4}", p[0] * 1e3, p[1] * 1e3, p[2] * 1e3);
                        }
                        None => t.push_str("\t\t\t"),
                    }
                }
                t.push('\n');
            }
            Format::C3d => {
                let positions: Vec<Option<[f64; 3]>> = dense().collect();
                let mut bytes = Vec::with_capacity(16 * positions.len());
                crate::c3d::row(&positions, &mut bytes);
                self.out.write_all(&bytes)?;
                self.bytes += bytes.len();
            }
            Format::Bodies | Format::Openptv => {}
        }
        self.out.write_all(self.line.as_bytes())?;
        self.bytes += self.line.len();
        self.rows += 1;
        Ok(())
    }

    /// Ends the file; gives its sheet back.
    fn finish(mut self) -> Result<Sheet> {
        if self.format == Format::C3d {
            let pad = crate::c3d::padding(self.bytes);
            self.out.write_all(&vec![0u8; pad])?;
        }
        self.out.flush()?;
        Ok(self.sheet)
    }
}

fn trc_header(s: &Sheet, out: &Path) -> String {
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let (frames, markers) = (s.rows, s.columns.len());
    let mut h = format!(
        "PathFileType\t4\t(X/Y/Z)\t{name}\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
         {r}\t{r}\t{frames}\t{markers}\tmm\t{r}\t1\t{frames}\nFrame#\tTime",
        r = s.rate_hz
    );
    for c in &s.columns {
        let _ = write!(h, "\t{c}\t\t");
    }
    h.push_str("\n\t");
    for k in 1..=markers {
        let _ = write!(h, "\tX{k}\tY{k}\tZ{k}");
    }
    h.push_str("\n\n");
    h
}

/// What a file holds, for `primas info`.
pub fn info(log: &Log) -> serde_json::Value {
    let mut tally = InfoTally::default();
    log.frames.iter().for_each(|f| tally.frame(f));
    log.points.iter().for_each(|f| tally.points(f));
    tally.value(
        &log.path,
        log.stream.as_ref(),
        log.status,
        log.cameras.is_some(),
        &log.topics,
        log.truncated.as_deref(),
    )
}

/// [`info`] of a file as it is read, in memory that does not grow with its length.
pub fn info_file(path: &Path) -> Result<serde_json::Value> {
    let mut reader = log::LogReader::open(path)?;
    let mut tally = InfoTally::default();
    let (mut stream, mut status, mut cameras) = (None, None, false);
    while let Some(entry) = reader.next_entry()? {
        match entry {
            log::Entry::Centres(f) => tally.frame(&f),
            log::Entry::Points(f) => tally.points(&f),
            log::Entry::Stream(s) => stream = Some(s),
            log::Entry::Status(s) => status = Some(s),
            log::Entry::Cameras(_) => cameras = true,
            _ => {}
        }
    }
    let mut value = tally.value(path, stream.as_ref(), status, cameras, &reader.topics, reader.truncated.as_deref());
    value["centres_encoding"] = reader.message_encoding(log::TOPIC_CENTRES).into();
    Ok(value)
}

/// The counts behind [`info`], gathered frame by frame.
#[derive(Debug, Default)]
struct InfoTally {
    frames: usize,
    /// First and last frame counter and time of the centres.
    span: Option<((u32, u64), (u32, u64))>,
    packets: u64,
    missing: u64,
    complete: u64,
    widest: usize,
    markers: usize,
    point_frames: usize,
    points: usize,
    tracks: std::collections::BTreeSet<u64>,
}

impl InfoTally {
    fn frame(&mut self, f: &CentresFrame) {
        self.frames += 1;
        let here = (f.frame, f.timestamp_us);
        self.span = Some(self.span.map_or((here, here), |(first, _)| (first, here)));
        let present = f.cameras.iter().filter(|c| c.is_some()).count() as u64;
        self.packets += present;
        self.missing += f.cameras.len() as u64 - present;
        self.complete += u64::from(present == f.cameras.len() as u64);
        self.widest = self.widest.max(f.cameras.len());
        self.markers += f.cameras.iter().flatten().map(|c| c.markers.len()).sum::<usize>();
    }

    fn points(&mut self, f: &PointsFrame) {
        self.point_frames += 1;
        self.points += f.points.len();
        self.tracks.extend(f.points.iter().map(|p| p.track));
    }

    fn value(
        &self,
        path: &Path,
        stream: Option<&log::StreamInfo>,
        status: Option<log::RecordStatus>,
        calibrated: bool,
        topics: &BTreeMap<String, u64>,
        truncated: Option<&str>,
    ) -> serde_json::Value {
        let status = status.unwrap_or_default();
        // As `Log::rate_hz` and `Log::duration_s` give them.
        let rate_hz = log::rate_hz(stream, self.span);
        let duration_s = match self.span {
            Some(((_, ta), (_, tb))) => tb.saturating_sub(ta) as f64 * 1e-6 + 1.0 / rate_hz,
            None => self.point_frames as f64 / rate_hz,
        };
        serde_json::json!({
            "file": path.display().to_string(),
            "kind": if self.point_frames == 0 { "recording" } else { "tracks" },
            "cameras": stream.map_or(self.widest, |s| s.cameras.len()),
            "frames": if self.frames == 0 { self.point_frames } else { self.frames },
            "duration_s": duration_s,
            "rate_hz": rate_hz,
            "packets": self.packets,
            // Missing camera packets of the stored frames: exact whatever the file's state.
            "dropped_packets": self.missing,
            // Frames with every camera's packet.
            "complete_frames": self.complete,
            "rejected_byte_runs": status.rejected_fragments,
            "crc_errors": status.crc_errors,
            "late_packets": status.late_packets,
            "skipped_frames": status.skipped_frames,
            "reconnects": status.reconnects,
            "bytes": status.bytes,
            "markers_per_frame": self.markers as f64 / self.frames.max(1) as f64,
            "tracks": self.tracks.len(),
            "points": self.points,
            "calibrated_cameras": calibrated,
            "stream": stream,
            "topics": topics,
            "truncated": truncated,
        })
    }
}

/// `info` for a terminal.
pub fn info_text(v: &serde_json::Value) -> String {
    let g = |k: &str| v.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let mut s = format!(
        "{}: {} from {} cameras, {} frames, {:.2} s at {} Hz\n  {} camera packets stored, {} dropped, {} rejected byte runs, {} late\n",
        g("file").as_str().unwrap_or(""),
        g("kind").as_str().unwrap_or(""),
        g("cameras"),
        g("frames"),
        g("duration_s").as_f64().unwrap_or(0.0),
        g("rate_hz"),
        g("packets"),
        g("dropped_packets"),
        g("rejected_byte_runs"),
        g("late_packets"),
    );
    if g("kind") == "tracks" {
        let _ = writeln!(s, "  {} points on {} tracks", g("points"), g("tracks"));
    }
    if g("centres_encoding") == "protobuf" {
        let _ = writeln!(s, "  centres stored as protobuf (primas.CentresFrame)");
    }
    if let Some(stream) = v.get("stream").and_then(|s| s.get("cameras")).and_then(|c| c.as_array()) {
        for (c, cam) in stream.iter().enumerate() {
            let _ = writeln!(
                s,
                "  camera {c}: {}x{} px, threshold {}, {} centres",
                cam["width"],
                cam["height"],
                cam["threshold"],
                cam["method"].as_str().unwrap_or("?")
            );
            if let Some(d) = cam.get("details").and_then(|d| d.as_object()) {
                let list: Vec<String> = d.iter().map(|(k, v)| format!("{k} {v}")).collect();
                let _ = writeln!(s, "    {}", list.join(", "));
            }
        }
    }
    if let Some(topics) = v.get("topics").and_then(|t| t.as_object()) {
        let list: Vec<String> = topics.iter().map(|(k, n)| format!("{k} ({n})")).collect();
        let _ = writeln!(s, "  topics: {}", list.join(", "));
    }
    if let Some(t) = v.get("truncated").and_then(|t| t.as_str()) {
        let _ = writeln!(s, "  TRUNCATED: {t}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The typed scene update writes the bytes the `json!` map did (sorted keys).
    #[test]
    fn scene_updates_are_the_bytes_of_the_map() {
        let markers = [
            TrackedMarker {
                track: 7,
                position: [0.1, -0.25, 1.5],
                rms_px: 0.02,
                cameras: 3,
                label: None,
                views: vec![],
            },
            TrackedMarker {
                track: 9,
                position: [1.0, 2.0, 3.0],
                rms_px: 0.1,
                cameras: 5,
                label: Some("LASI".into()),
                views: vec![],
            },
        ];
        let time = Time::from_us(1_500_002);
        let pose = |p: &[f64; 3]| serde_json::json!({"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
        let spheres: Vec<serde_json::Value> = markers
            .iter()
            .map(|m| {
                serde_json::json!({"pose": pose(&m.position), "size": {"x": 0.02, "y": 0.02, "z": 0.02},
                                   "color": {"r": 0.1, "g": 0.8, "b": 0.2, "a": 1.0}})
            })
            .collect();
        let texts: Vec<serde_json::Value> = markers
            .iter()
            .map(|m| {
                let mut p = m.position;
                p[2] += 0.03;
                serde_json::json!({"pose": pose(&p), "billboard": true, "font_size": 12.0, "scale_invariant": true,
                                   "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": m.label.clone().unwrap_or_else(|| m.track.to_string())})
            })
            .collect();
        let map = serde_json::json!({
            "deletions": [],
            "entities": [{
                "timestamp": time, "frame_id": "world", "id": "markers", "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": false, "metadata": [], "arrows": [], "cubes": [], "spheres": spheres,
                "cylinders": [], "lines": [], "triangles": [], "texts": texts, "models": []
            }]
        });
        let typed = serde_json::to_string(&scene_update(&markers, time)).unwrap();
        assert_eq!(typed, serde_json::to_string(&map).unwrap());
    }
}
