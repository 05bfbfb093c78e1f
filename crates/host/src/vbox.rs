//! `primas simulate`: the virtual PRIMAS box.
//!
//! The sim's scene is projected into each camera, rendered as grey-level lines, and run
//! through the real firmware pipeline ([`CameraPipeline`], the code the box would run); the
//! packets it encodes are the byte stream a box sends. The box honours the host's commands
//! (threshold, start/stop, describe) as the firmware does, and sends its stream description
//! at start, on request and once a second.

use std::fmt::Write as _;
use std::io::{Read, Write};
use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use primas_calib::Vec3;
use primas_firmware_core::wire::{
    self, CentreMethod, Command, Decoder, MAX_CAMERAS, MAX_PACKET_BYTES, Packet, StreamDescription,
};
use primas_firmware_core::{CameraPipeline, Config};
use primas_sim::{
    Observation, ObserveSettings, Plate, PlatePose, RenderSettings, Rig, RingLayout, Scene, Sensor, Volume,
};
use serde::Serialize;

/// The firmware's capacities in the virtual box: runs per line, open marker images, markers
/// per frame.
pub type BoxPipeline = CameraPipeline<256, 128, 256>;

/// How the box's frames are written as footage ([`VirtualBox::write_footage`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FootageFormat {
    /// 8-bit PNG sequences.
    Png,
    /// 16-bit TIFF sequences, grey values × 257.
    Tiff16,
    /// Lossless FFV1 video (Matroska), one file per camera, by ffmpeg.
    Ffv1,
}

/// Which scene the box films.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    /// The 6 × 8 calibration plate (8 cm spacing), one pose per frame.
    Plate,
    /// A 3-marker wand (0, 0.2, 0.5 m) waved through the volume.
    Wand,
    /// One marker moved through the volume (for single-marker calibration).
    Marker,
    /// A person with 30 markers walking round the volume.
    Walk,
    /// The paper's wind turbine with its two cameras (`--cameras` is ignored).
    Turbine,
}

/// What to simulate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimSettings {
    pub scene: SceneKind,
    pub cameras: usize,
    pub frames: usize,
    /// Extra centroid noise: each marker image is rendered this far (σ per axis, pixels)
    /// from its true position, on top of what pixel noise does to the firmware's centres.
    pub noise_px: f64,
    pub seed: u64,
    pub method: CentreMethod,
    pub threshold: u16,
    /// People walking (the walk scene): 1 to [`MAX_PEOPLE`], on two lanes.
    pub people: usize,
    /// Nine markers on each walker's hand as well, 1.7 cm apart (the walk scene).
    pub hands: bool,
    /// Camera rings: 1 (2.5 m high), or 2 and more alternating with a low one (0.5 m).
    pub rings: usize,
    pub sensor: SensorKind,
    /// The cameras' frame rate, Hz (default the sensor's: 100).
    pub rate_hz: Option<f64>,
}

/// The walkers that fit the box's 3 m floor on its two lanes.
pub const MAX_PEOPLE: usize = 8;

/// Frames behind its rate a paced box catches up on by sending them at once (a loaded
/// machine's jitter); further behind, it goes on from now.
const CATCH_UP_FRAMES: u32 = 4;

/// The box's camera sensor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// The PRIMAS CCD: 604 × 288 pixels, 60° lens.
    #[default]
    Primas,
    /// A 2048 × 1088 machine-vision sensor with square pixels, 60° lens (studio cameras).
    Modern,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            scene: SceneKind::Walk,
            cameras: 6,
            frames: 1000,
            noise_px: 0.0,
            seed: 1,
            method: CentreMethod::Ring,
            threshold: 60,
            people: 1,
            hands: false,
            rings: 1,
            sensor: SensorKind::Primas,
            rate_hz: None,
        }
    }
}

/// The 3 markers of the simulated wand, metres along the stick.
pub const WAND_POSITIONS: [f64; 3] = [0.0, 0.2, 0.5];

/// The simulated plate: 6 × 8 markers, 8 cm apart, 1 cm discs (marker 0 twice the size).
pub fn sim_plate() -> Plate {
    Plate { spacing: 0.08, marker_radius: 0.01, ..Plate::default() }
}

/// The ground truth of a simulation.
#[derive(Clone, Debug)]
pub struct Truth {
    pub rig: Rig,
    pub scene: Scene,
    /// The plate's poses, for the plate scene.
    pub plate_poses: Vec<PlatePose>,
    pub settings: SimSettings,
}

impl Truth {
    /// Builds the rig and the scene.
    pub fn new(settings: SimSettings) -> Result<Self> {
        if settings.frames == 0 {
            bail!("--frames must be at least 1");
        }
        if settings.scene != SceneKind::Turbine && !(2..=MAX_CAMERAS).contains(&settings.cameras) {
            bail!("--cameras {} is outside 2..={MAX_CAMERAS} (the wire format's limit)", settings.cameras);
        }
        if !(settings.noise_px.is_finite() && settings.noise_px >= 0.0) {
            bail!("--noise {} must be a non-negative number of pixels", settings.noise_px);
        }
        if settings.scene != SceneKind::Walk && (settings.people != 1 || settings.hands) {
            bail!("--people and --hands are for --scene walk");
        }
        if !(1..=MAX_PEOPLE).contains(&settings.people) {
            bail!(
                "--people {} is outside 1..={MAX_PEOPLE} (the walkers that fit the box's 3 m floor)",
                settings.people
            );
        }
        if !(1..=4).contains(&settings.rings) {
            bail!("--rings {} is outside 1..=4", settings.rings);
        }
        let mut sensor = match settings.sensor {
            SensorKind::Primas => Sensor::primas(60.0),
            SensorKind::Modern => Sensor::modern(60.0),
        };
        if let Some(rate) = settings.rate_hz {
            if !(rate.is_finite() && rate > 0.0 && rate <= 10_000.0) {
                bail!("--rate {rate} Hz is outside (0, 10000]");
            }
            sensor.rate_hz = rate;
        }
        let volume = Volume::cube_on_floor(3.0);
        let ring = || {
            let high = RingLayout { radius: 2.5, ..RingLayout::default() };
            let low = RingLayout { height: 0.5, ..high };
            let rings: Vec<RingLayout> = (0..settings.rings).map(|r| if r % 2 == 0 { high } else { low }).collect();
            Rig::around_rings(settings.cameras, sensor, &volume, &rings, settings.seed)
        };
        let (rig, scene, plate_poses) = match settings.scene {
            SceneKind::Plate => {
                let rig = ring();
                let (scene, poses) =
                    primas_sim::plate_scene(&sim_plate(), &rig, &volume, settings.frames, settings.seed);
                (rig, scene, poses)
            }
            SceneKind::Wand => {
                let rig = ring();
                let scene =
                    primas_sim::wand_scene(&WAND_POSITIONS, &volume, settings.frames, rig.rate_hz, settings.seed);
                (rig, scene, Vec::new())
            }
            SceneKind::Marker => {
                let rig = ring();
                let mut scene = primas_sim::wand_scene(&[0.0], &volume, settings.frames, rig.rate_hz, settings.seed);
                scene.name = "marker".into();
                (rig, scene, Vec::new())
            }
            SceneKind::Walk => {
                let rig = ring();
                let walkers = primas_sim::Walkers { people: settings.people, hands: settings.hands, path_radius: 1.0 };
                let scene = primas_sim::walkers_scene(&volume, &walkers, settings.frames, rig.rate_hz, settings.seed);
                (rig, scene, Vec::new())
            }
            SceneKind::Turbine => {
                let rig = Rig::turbine();
                let (scene, _) =
                    primas_sim::turbine_scene(&primas_sim::Turbine::default(), settings.frames, rig.rate_hz);
                (rig, scene, Vec::new())
            }
        };
        Ok(Truth { rig, scene, plate_poses, settings })
    }

    /// Writes `true-cameras.json`, `markers.csv` (frame, time, marker, name, x, y, z; rows
    /// only where the marker exists), `markers.c3d` (the same, a labelled trial) and
    /// `scene.json` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        primas_calib::save_cameras(&dir.join("true-cameras.json"), &self.rig.cameras)?;
        let mut csv = String::from("frame,time_s,marker,name,x,y,z\n");
        for (f, frame) in self.scene.frames.iter().enumerate() {
            for (m, x) in frame.markers.iter().enumerate() {
                if let Some(x) = x {
                    let _ = writeln!(
                        csv,
                        "{f},{:.6},{m},{},{},{},{}",
                        f as f64 / self.scene.rate_hz,
                        self.scene.marker_names[m],
                        x.x,
                        x.y,
                        x.z
                    );
                }
            }
        }
        std::fs::write(dir.join("markers.csv"), csv)?;
        // The same as a labelled trial, as motion-capture systems export one.
        let frames = self.scene.frames.len();
        let trajectories = crate::tracks::Trajectories {
            rate_hz: self.scene.rate_hz,
            columns: self.scene.marker_names.clone(),
            labelled: vec![true; self.scene.marker_count()],
            frames: (0..frames as u32).collect(),
            positions: self
                .scene
                .frames
                .iter()
                .map(|f| f.markers.iter().map(|m| m.map(Into::into)).collect())
                .collect(),
            rms_px: vec![vec![None; self.scene.marker_count()]; frames],
            track: vec![vec![None; self.scene.marker_count()]; frames],
        };
        std::fs::write(dir.join("markers.c3d"), crate::c3d::write(&trajectories)?)?;
        let plate = sim_plate();
        let poses: Vec<serde_json::Value> = self
            .plate_poses
            .iter()
            .map(|p| {
                serde_json::json!({
                    "rotation_vector_rad": primas_calib::camera::rotation_vector(&p.rotation).as_slice(),
                    "translation": p.translation.as_slice(),
                })
            })
            .collect();
        let scene = serde_json::json!({
            "scene": self.settings.scene,
            "rate_hz": self.scene.rate_hz,
            "frames": self.scene.frames.len(),
            "seed": self.settings.seed,
            "noise_px": self.settings.noise_px,
            "people": self.settings.people,
            "hands": self.settings.hands,
            "rings": self.settings.rings,
            "sensor": self.settings.sensor,
            "markers": self.scene.marker_names,
            "wand_positions_m": if self.settings.scene == SceneKind::Wand { WAND_POSITIONS.to_vec() } else { Vec::new() },
            "plate": if self.settings.scene == SceneKind::Plate {
                serde_json::json!({"rows": plate.rows, "cols": plate.cols, "spacing_m": plate.spacing,
                                   "poses (X_world = R X_plate + t)": poses})
            } else { serde_json::Value::Null },
        });
        std::fs::write(dir.join("scene.json"), serde_json::to_string_pretty(&scene)?)?;
        Ok(())
    }

    /// Marker `m`'s true position in frame `f`.
    pub fn marker(&self, f: usize, m: usize) -> Option<Vec3> {
        self.scene.frames.get(f)?.markers.get(m).copied().flatten()
    }
}

/// The virtual box: the scene, one firmware pipeline per camera, the host's commands.
pub struct VirtualBox {
    truth: Truth,
    observations: Vec<Vec<Vec<Observation>>>,
    pipelines: Vec<BoxPipeline>,
    render: RenderSettings,
    next: usize,
    image: Vec<u8>,
    commands: Box<Decoder<64>>,
    describe_requested: bool,
    last_description: Option<usize>,
    /// The scene is played this many times, the frame counter running on.
    repeats: usize,
    /// Each scene frame's packets per camera from the first play, re-sent with new
    /// counters and times on the repeats (the same images give the same markers).
    replay: Vec<Vec<u8>>,
}

impl std::fmt::Debug for VirtualBox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VirtualBox")
            .field("scene", &self.truth.settings.scene)
            .field("next", &self.next)
            .finish_non_exhaustive()
    }
}

impl VirtualBox {
    pub fn new(truth: Truth) -> Self {
        let s = truth.settings;
        let observe = ObserveSettings { noise_px: s.noise_px, ..ObserveSettings::default() };
        let observations = primas_sim::observe_scene(&truth.rig, &truth.scene, &observe, s.seed);
        let render = RenderSettings::default();
        let pipelines = truth
            .rig
            .cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                let mut config = Config::new(cam.width as u16, cam.height as u16, s.threshold);
                // The box knows its dark level and noise (as a real one would from a dark frame).
                config.weight_floor = primas_firmware_core::blob::ring_weight_floor(
                    render.background.round() as u16,
                    render.noise_grey.round() as u16,
                    s.threshold,
                );
                BoxPipeline::new(c as u8, config, s.method)
            })
            .collect();
        VirtualBox {
            truth,
            observations,
            pipelines,
            render,
            next: 0,
            image: Vec::new(),
            commands: Box::default(),
            describe_requested: true,
            last_description: None,
            repeats: 1,
            replay: Vec::new(),
        }
    }

    /// Plays the scene `repeats` times over, the frame counter and timestamps running on
    /// (hour-long streams from a short scene, without holding an hour of observations).
    #[must_use]
    pub fn with_repeats(mut self, repeats: usize) -> Self {
        self.repeats = repeats.max(1);
        self
    }

    /// Frames the box runs through while nothing hears it (the link is down): their
    /// counters are skipped, as a running box's are.
    pub fn skip_frames(&mut self, frames: usize) {
        let frames = frames.min(self.total_frames() - self.next);
        self.next += frames;
        for p in &mut self.pipelines {
            p.skip_frames(frames as u32);
        }
    }

    /// Frames in the whole stream: the scene's times its repeats.
    pub fn total_frames(&self) -> usize {
        self.observations.len() * self.repeats
    }

    pub fn truth(&self) -> &Truth {
        &self.truth
    }

    pub fn rate_hz(&self) -> f64 {
        self.truth.scene.rate_hz
    }

    /// Frames sent so far.
    pub fn frames_sent(&self) -> usize {
        self.next
    }

    pub fn is_finished(&self) -> bool {
        self.next >= self.total_frames()
    }

    /// False after a `Stop` command, until `Start`.
    pub fn is_running(&self) -> bool {
        self.pipelines.first().is_none_or(BoxPipeline::is_running)
    }

    /// The stream description as the box sends it.
    pub fn description(&self) -> StreamDescription {
        let mut d = StreamDescription {
            rate_millihz: (self.rate_hz() * 1000.0).round() as u32,
            camera_count: self.pipelines.len() as u8,
            ..StreamDescription::default()
        };
        for (slot, p) in d.cameras.iter_mut().zip(&self.pipelines) {
            *slot = p.description();
        }
        d
    }

    /// Host → box bytes: commands are decoded with the firmware's decoder and applied at the
    /// next frame, as the firmware does. Anything else is ignored.
    /// Returns the number of commands it applied.
    pub fn receive(&mut self, bytes: &[u8]) -> usize {
        let mut applied = 0;
        for &b in bytes {
            if let Some(Ok(Packet::Command(c))) = self.commands.push(b) {
                if c == Command::Describe {
                    self.describe_requested = true;
                }
                for p in &mut self.pipelines {
                    p.apply(&c);
                }
                if matches!(c, Command::SetThreshold { .. }) {
                    self.describe_requested = true; // the description changes with it
                    self.replay.clear(); // and so do the markers
                }
                applied += 1;
            }
        }
        applied
    }

    /// Appends the next frame's packets (all cameras, and the description when it is due)
    /// to `out`; returns false when the scene is over or the box is stopped.
    pub fn next_frame(&mut self, out: &mut Vec<u8>) -> Result<bool> {
        let rate = self.rate_hz();
        let due = self.last_description.is_none_or(|f| self.next >= f + rate.round().max(1.0) as usize);
        if self.describe_requested || due {
            self.describe_requested = false;
            self.last_description = Some(self.next);
            let mut buf = [0u8; MAX_PACKET_BYTES];
            let n = wire::encode_description(&self.description(), &mut buf)
                .map_err(|e| anyhow::anyhow!("encoding the stream description: {e:?}"))?;
            out.extend_from_slice(&buf[..n]);
        }
        if self.is_finished() || !self.is_running() {
            return Ok(false);
        }
        let f = self.next;
        self.next += 1;
        let timestamp_us = (f as f64 * 1e6 / rate).round() as u64;
        let mut packet = [0u8; MAX_PACKET_BYTES];
        let scene_frame = f % self.observations.len();
        let cameras = self.pipelines.len();
        for c in 0..cameras {
            let slot = scene_frame * cameras + c;
            let n = if let Some(first) = self.replay.get(slot).filter(|b| !b.is_empty()) {
                let frame = self.pipelines[c].frame();
                self.pipelines[c].skip_frames(1);
                resend(first, frame, timestamp_us, &mut packet)
                    .map_err(|e| anyhow::anyhow!("camera {c}, frame {f}: re-encoding: {e}"))?
            } else {
                self.render_into_image(scene_frame, c);
                let n = self.pipelines[c]
                    .process_u8(&self.image, timestamp_us, &mut packet)
                    .map_err(|e| anyhow::anyhow!("camera {c}, frame {f}: encoding: {e:?}"))?;
                if self.repeats > 1 {
                    self.replay.resize(self.observations.len() * cameras, Vec::new());
                    self.replay[slot] = packet[..n].to_vec();
                }
                n
            };
            out.extend_from_slice(&packet[..n]);
        }
        Ok(true)
    }

    /// Renders camera `c`'s frame `f` into `self.image`: the marker images where the (noisy)
    /// centres are, with the box's dark level and noise.
    fn render_into_image(&mut self, f: usize, c: usize) {
        let cam = &self.truth.rig.cameras[c];
        let spots: Vec<Observation> =
            self.observations[f][c].iter().map(|o| Observation { true_pixel: o.pixel, ..*o }).collect();
        let seed = self.truth.settings.seed ^ ((f as u64) << 8) ^ c as u64;
        primas_sim::render_u8_sparse(
            cam.width as usize,
            cam.height as usize,
            &spots,
            &self.render,
            seed,
            &mut self.image,
        );
    }

    /// Camera `c`'s frame `f` as the box's sensor sees it (8-bit grey, row-major): the very
    /// pixels its firmware processes, for footage of the sim (`simulate --images`).
    pub fn frame_image(&mut self, f: usize, c: usize) -> &[u8] {
        self.render_into_image(f, c);
        &self.image
    }

    /// Writes every camera's frames as footage for `primas detect` (`simulate --images`,
    /// `demo --footage`): `dir/cam<c>/frame<f>.png|.tif`, or `dir/cam<c>.mkv` encoded
    /// losslessly (FFV1) by an `ffmpeg` child fed raw frames on a pipe. Returns one SOURCE
    /// per camera, in camera order.
    pub fn write_footage(
        &mut self,
        dir: &Path,
        format: FootageFormat,
        bar: &indicatif::ProgressBar,
    ) -> Result<Vec<std::path::PathBuf>> {
        let frames = self.frame_count();
        let sizes: Vec<(usize, usize)> =
            self.truth.rig.cameras.iter().map(|c| (c.width as usize, c.height as usize)).collect();
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        bar.set_length(frames as u64);
        let mut sources = Vec::with_capacity(sizes.len());
        let mut encoders = Vec::new();
        for (c, &(w, h)) in sizes.iter().enumerate() {
            if format == FootageFormat::Ffv1 {
                let path = dir.join(format!("cam{c}.mkv"));
                let child = std::process::Command::new("ffmpeg")
                    .args(["-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "gray", "-s", &format!("{w}x{h}")])
                    .args(["-r", &format!("{}", self.rate_hz()), "-i", "-", "-c:v", "ffv1", "-level", "3"])
                    .arg(&path)
                    .stdin(std::process::Stdio::piped())
                    .spawn()
                    .map_err(|e| match e.kind() {
                        std::io::ErrorKind::NotFound => {
                            anyhow::anyhow!("ffmpeg was not found: install it (Debian/Ubuntu: apt-get install ffmpeg)")
                        }
                        _ => anyhow::anyhow!("starting ffmpeg for {}: {e}", path.display()),
                    })?;
                encoders.push(child);
                sources.push(path);
            } else {
                let folder = dir.join(format!("cam{c}"));
                std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
                sources.push(folder);
            }
        }
        for f in 0..frames {
            for (c, &(w, h)) in sizes.iter().enumerate() {
                let pixels = self.frame_image(f, c);
                match format {
                    FootageFormat::Ffv1 => {
                        let stdin = encoders[c].stdin.as_mut().context("ffmpeg's input pipe")?;
                        stdin
                            .write_all(pixels)
                            .with_context(|| format!("writing frame {f} to ffmpeg ({})", sources[c].display()))?;
                    }
                    FootageFormat::Png | FootageFormat::Tiff16 => {
                        let (image, ext) = if format == FootageFormat::Tiff16 {
                            let wide = pixels.iter().map(|&p| u16::from(p) * 257).collect();
                            (primas_footage::GreyImage::from_u16(w, h, wide), "tif")
                        } else {
                            (primas_footage::GreyImage::from_u8(w, h, pixels.to_vec()), "png")
                        };
                        let image = image.context("a rendered frame of the wrong size")?;
                        primas_footage::write_image(&sources[c].join(format!("frame{f:06}.{ext}")), &image)?;
                    }
                }
            }
            bar.inc(1);
        }
        for (c, mut child) in encoders.into_iter().enumerate() {
            drop(child.stdin.take());
            let status = child.wait().with_context(|| format!("waiting for ffmpeg ({})", sources[c].display()))?;
            if !status.success() {
                bail!("ffmpeg failed to encode {} ({status})", sources[c].display());
            }
        }
        bar.finish_and_clear();
        Ok(sources)
    }

    /// The frames of the scene.
    pub fn frame_count(&self) -> usize {
        self.observations.len()
    }

    /// The ring centre's weight floor each camera's firmware uses.
    pub fn ring_floor(&self) -> u16 {
        primas_firmware_core::blob::ring_weight_floor(
            self.render.background.round() as u16,
            self.render.noise_grey.round() as u16,
            self.truth.settings.threshold,
        )
    }

    /// The whole stream, as fast as possible (for captures and tests).
    pub fn stream_all(&mut self) -> Result<Vec<u8>> {
        self.stream_all_with(&indicatif::ProgressBar::hidden())
    }

    /// [`VirtualBox::stream_all`], advancing `bar` by one per frame.
    pub fn stream_all_with(&mut self, bar: &indicatif::ProgressBar) -> Result<Vec<u8>> {
        bar.set_length(self.total_frames() as u64);
        let mut out = Vec::new();
        while self.next_frame(&mut out)? {
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(out)
    }
}

/// A packet as first sent, again with frame counter `frame` and time `timestamp_us`.
fn resend(first: &[u8], frame: u32, timestamp_us: u64, out: &mut [u8]) -> Result<usize, String> {
    let mut decoder = Decoder::<MAX_PACKET_BYTES>::default();
    for &b in first {
        if let Some(packet) = decoder.push(b) {
            let Ok(Packet::Frame { header, markers }) = packet else { return Err("not a frame packet".into()) };
            let markers: Vec<wire::WireMarker> = markers.iter().collect();
            let header = wire::FrameHeader { frame, timestamp_us, ..header };
            return wire::encode_frame(&header, markers, out).map_err(|e| format!("{e:?}"));
        }
    }
    Err("an unterminated packet".into())
}

/// Where the box's bytes go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BoxOutput {
    /// A new pseudo-terminal; its path is printed (and passed to `on_ready`).
    Pty,
    /// A serial port.
    Port { path: String, baud: u32 },
    /// Listening on the network (`host:port`, port 0 picks one): TCP carries the byte
    /// stream, UDP one datagram per camera packet.
    Net { transport: crate::net::Transport, address: String },
}

/// Faults the box's link suffers on purpose, for soak tests: bursts of corrupted packets
/// and the port vanishing (a cable pulled) and coming back.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinkFaults {
    /// A burst of corrupted packets starts after this many frames on average.
    pub corrupt_every: Option<u64>,
    /// Packets per burst: 1 to this many, each a different packet, in a row.
    pub burst_packets: usize,
    /// The port vanishes after every this many frames (a pseudo-terminal only).
    pub vanish_every: Option<u64>,
    /// How long it stays away; the box runs on meanwhile, its frames unheard.
    pub vanish_for: Duration,
    /// A symbolic link kept pointing at the current pseudo-terminal (as udev's
    /// `/dev/serial/by-id` links are), so that the host can open it again.
    pub link: Option<std::path::PathBuf>,
    /// Send at this frame rate instead of the scene's (load tests of a network link; the
    /// timestamps stay the scene's).
    pub pace_hz: Option<f64>,
    /// Packets lost whole, one in about this many (a network dropping datagrams; on a
    /// serial link, a packet that never arrived).
    pub lose_every: Option<u64>,
    /// In about one frame in this many, the last camera packet arrives after the next
    /// frame's (datagrams overtaking each other on a network).
    pub reorder_every: Option<u64>,
    pub seed: u64,
}

/// What the box sent and what it did to the link, to compare with the recording's counts.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkReport {
    /// Frames whose packets were written to the link.
    pub frames_sent: u64,
    /// Camera packets written.
    pub packets_sent: u64,
    /// Of those, packets corrupted on purpose.
    pub packets_corrupted: u64,
    /// Frames with at least one corrupted packet.
    pub frames_hit: u64,
    /// Times the port vanished.
    pub vanished: u64,
    /// Frames the box ran through while the port was away (never written).
    pub frames_unheard: u64,
    /// Packets left out on purpose ([`LinkFaults::lose_every`]).
    pub packets_lost: u64,
    /// Packets sent after the next frame's ([`LinkFaults::reorder_every`]).
    pub packets_reordered: u64,
}

/// Runs the box on a serial link until the scene is over and the host has stopped it (or
/// `linger` has passed since the last frame). `on_ready` gets the path the host should open.
/// Paced at the frame rate unless `fast`; waits for the host's `Start` before the first
/// frame when `wait_for_start`.
pub fn run_on_link(
    vbox: VirtualBox,
    output: &BoxOutput,
    fast: bool,
    wait_for_start: bool,
    linger: Duration,
    on_ready: impl FnOnce(&str),
) -> Result<usize> {
    let report = run_on_link_with(vbox, output, fast, wait_for_start, linger, &LinkFaults::default(), on_ready)?;
    Ok(report.frames_sent as usize)
}

/// The box's end of a link: the port it writes, the pty's slave it holds open (so the link
/// survives the host reopening it) and the thread reading the host's commands.
struct LinkEnd {
    port: BoxPort,
    slave: Option<serialport::TTYPort>,
    commands: mpsc::Receiver<Vec<u8>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    reader: Option<std::thread::JoinHandle<()>>,
}

/// What the box writes to.
enum BoxPort {
    Serial(Box<dyn serialport::SerialPort>),
    Net(crate::net::NetEnd),
}

impl Drop for LinkEnd {
    /// Closes the port for good: the reader's copy of it too, so that a pseudo-terminal
    /// really hangs up.
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}

fn open_link(output: &BoxOutput, link: Option<&Path>) -> Result<(LinkEnd, String)> {
    let (port, slave, path): (Box<dyn serialport::SerialPort>, _, String) = match output {
        BoxOutput::Pty => {
            let (master, slave) = serialport::TTYPort::pair().context("creating a pseudo-terminal")?;
            let name = serialport::SerialPort::name(&slave).unwrap_or_default();
            (Box::new(master), Some(slave), name)
        }
        BoxOutput::Port { path, baud } => (
            serialport::new(path, *baud)
                .timeout(Duration::from_millis(50))
                .open()
                .with_context(|| format!("opening {path} at {baud} baud"))?,
            None,
            path.clone(),
        ),
        BoxOutput::Net { transport, address } => {
            let (end, commands, path) = crate::net::NetEnd::open(*transport, address)?;
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            return Ok((LinkEnd { port: BoxPort::Net(end), slave: None, commands, stop, reader: None }, path));
        }
    };
    let path = match (link, output) {
        (Some(link), BoxOutput::Pty) => {
            // Replaced atomically: a host reopening it finds the new terminal or none.
            let fresh = link.with_extension("new");
            let _ = std::fs::remove_file(&fresh);
            std::os::unix::fs::symlink(&path, &fresh).with_context(|| format!("linking {}", fresh.display()))?;
            std::fs::rename(&fresh, link).with_context(|| format!("linking {}", link.display()))?;
            link.display().to_string()
        }
        _ => path,
    };
    let mut reader = port.try_clone().context("sharing the link")?;
    reader.set_timeout(Duration::from_millis(20)).context("setting the link's timeout")?;
    let (tx, commands) = mpsc::channel::<Vec<u8>>();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop_reader = stop.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        while !stop_reader.load(std::sync::atomic::Ordering::Relaxed) {
            match reader.read(&mut buf) {
                Ok(n) if n > 0 => {
                    if tx.send(buf[..n].to_vec()).is_err() {
                        return;
                    }
                }
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(_) => return,
            }
        }
    });
    Ok((LinkEnd { port: BoxPort::Serial(port), slave, commands, stop, reader: Some(reader) }, path))
}

impl LinkEnd {
    /// Writes all of `bytes`, waiting while the host is slow to read (a recorder starting
    /// under a profiler, a disk stall) and giving up only after `patience` without progress:
    /// the pty's timeouts are short, and one of them must not end the box.
    fn send(&mut self, bytes: &[u8], patience: Duration) -> Result<()> {
        let port = match &mut self.port {
            BoxPort::Serial(port) => port,
            BoxPort::Net(end) => {
                end.send(bytes);
                return Ok(());
            }
        };
        let mut at = 0;
        let mut progress = Instant::now();
        while at < bytes.len() {
            match port.write(&bytes[at..]) {
                Ok(n) if n > 0 => {
                    at += n;
                    progress = Instant::now();
                }
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted | std::io::ErrorKind::WouldBlock
                    ) => {}
                Err(e) => return Err(e).context("writing to the link"),
            }
            if progress.elapsed() > patience {
                bail!("writing to the link: the host read nothing for {} s", patience.as_secs());
            }
        }
        Ok(())
    }

    /// Waits (up to `limit`) until the host has read everything written, so that closing
    /// the port loses no frame the box counts as sent. The count of bytes waiting is the line
    /// discipline's (4 kB at most); what the kernel has not yet moved there from its buffers
    /// is not in it, so the count must stay 0 for a while: a single 0 read between two of
    /// the kernel's moves lost the frames still in its buffers (14 frames in one soak run).
    fn drain(&mut self, limit: Duration) {
        const QUIET: Duration = Duration::from_millis(50);
        let until = Instant::now() + limit;
        if let BoxPort::Serial(port) = &mut self.port {
            let _ = port.flush();
        }
        let mut empty_since: Option<Instant> = None;
        while Instant::now() < until {
            let waiting = self.slave.as_ref().map_or(0, |s| serialport::SerialPort::bytes_to_read(s).unwrap_or(0));
            if waiting > 0 {
                empty_since = None;
            } else if empty_since.get_or_insert_with(Instant::now).elapsed() >= QUIET {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// The fault injector's random numbers (xorshift64: reproducible from the seed).
fn xorshift(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

/// Corrupts one byte of each of `packets` (byte ranges of `out`): never into or out of a
/// delimiter, so that each corrupted packet is exactly one rejected byte run.
fn corrupt(out: &mut [u8], packets: &[std::ops::Range<usize>], rng: &mut u64) {
    let mut next = || xorshift(rng);
    for range in packets {
        let body: Vec<usize> = range.clone().filter(|&i| out[i] != 0).collect();
        if body.is_empty() {
            continue;
        }
        let at = body[(next() % body.len() as u64) as usize];
        let old = out[at];
        let mut new = (next() % 255 + 1) as u8;
        if new == old {
            new = new.wrapping_add(1).max(1);
        }
        out[at] = new;
    }
}

/// [`run_on_link`] with faults injected on the link; returns what was sent and done.
pub fn run_on_link_with(
    mut vbox: VirtualBox,
    output: &BoxOutput,
    fast: bool,
    wait_for_start: bool,
    linger: Duration,
    faults: &LinkFaults,
    on_ready: impl FnOnce(&str),
) -> Result<LinkReport> {
    if faults.vanish_every.is_some() && (output != &BoxOutput::Pty || faults.link.is_none()) {
        bail!("a vanishing port needs a pseudo-terminal and a link path for the host to reopen");
    }
    let (mut end, path) = open_link(output, faults.link.as_deref())?;
    on_ready(&path);
    let mut report = LinkReport::default();
    let mut rng = faults.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next_burst = faults.corrupt_every.map(|n| 1 + xorshift(&mut rng) % (2 * n.max(1)));
    let mut since_vanish = 0u64;
    let mut started = !wait_for_start;
    let mut stopped_by_host = false;
    let period =
        Duration::from_secs_f64(1.0 / faults.pace_hz.filter(|r| r.is_finite() && *r > 0.0).unwrap_or(vbox.rate_hz()));
    let mut clock = Instant::now();
    let mut out = Vec::with_capacity(1 << 14);
    let mut packets: Vec<std::ops::Range<usize>> = Vec::new();
    // A packet held back to arrive after the next frame's ([`LinkFaults::reorder_every`]).
    let mut late: Vec<u8> = Vec::new();
    // How long a slow host is waited for before the box gives up on it.
    let patience = linger.max(Duration::from_secs(30));
    let mut last_frame = Instant::now();
    loop {
        while let Ok(bytes) = end.commands.try_recv() {
            let before = vbox.is_running();
            if vbox.receive(&bytes) > 0 {
                started |= vbox.is_running();
            }
            if before && !vbox.is_running() {
                stopped_by_host = true;
            }
        }
        if !started {
            std::thread::sleep(Duration::from_millis(5));
            clock = Instant::now();
            continue;
        }
        if faults.vanish_every.is_some_and(|n| since_vanish >= n) && !vbox.is_finished() {
            since_vanish = 0;
            if !late.is_empty() {
                end.send(&late, patience)?;
                late.clear();
            }
            end.drain(patience);
            // The link goes with the port, as udev's `/dev/serial/by-id` links do: left
            // pointing at the closed pseudo-terminal, the host could open whatever terminal
            // takes its number next (another box's, in tests running side by side).
            if let Some(link) = &faults.link {
                let _ = std::fs::remove_file(link);
            }
            drop(end);
            report.vanished += 1;
            std::thread::sleep(faults.vanish_for);
            end = open_link(output, faults.link.as_deref())?.0;
            // Until the host opens the port again and speaks, nothing hears the box: it
            // runs on at its rate and those frames are lost (a UART does not wait).
            let gone = Instant::now();
            let heard = loop {
                if let Ok(bytes) = end.commands.recv_timeout(Duration::from_millis(10)) {
                    break Some(bytes);
                }
                if gone.elapsed() > linger.max(Duration::from_secs(60)) {
                    break None;
                }
            };
            // The stream's last frame is always sent after the gap: a host slow to come back
            // (a loaded machine) would otherwise find the stream over while it was away, with
            // no later frame counter to tell it how many it missed.
            let away = faults.vanish_for + gone.elapsed();
            let unheard = ((away.as_secs_f64() * vbox.rate_hz()).round() as usize)
                .min((vbox.total_frames() - vbox.frames_sent()).saturating_sub(1));
            vbox.skip_frames(unheard);
            report.frames_unheard += unheard as u64;
            let Some(bytes) = heard else { break };
            vbox.receive(&bytes);
            clock = Instant::now();
            last_frame = Instant::now();
            continue;
        }
        out.clear();
        let sent = vbox.next_frame(&mut out)?;
        if sent {
            // The frame's packets: delimiter to delimiter (the description, when sent, is
            // before them and never corrupted).
            let cameras = vbox.pipelines.len();
            packets.clear();
            let mut at = out.len();
            // Walk back over the frame's `cameras` packets, each ending in a delimiter.
            for _ in 0..cameras {
                let end_at = at;
                let mut i = end_at.saturating_sub(1);
                while i > 0 && out[i - 1] != 0 {
                    i -= 1;
                }
                packets.push(i..end_at - 1);
                at = i;
            }
            report.packets_sent += cameras as u64;
            let hit_before = report.frames_hit;
            if let Some(left) = next_burst.as_mut() {
                *left = left.saturating_sub(1);
                if *left == 0 {
                    let n = 1 + (xorshift(&mut rng) % faults.burst_packets.max(1) as u64) as usize;
                    let hit: Vec<std::ops::Range<usize>> = packets.iter().take(n.min(cameras)).cloned().collect();
                    corrupt(&mut out, &hit, &mut rng);
                    report.packets_corrupted += hit.len() as u64;
                    report.frames_hit += 1;
                    let every = faults.corrupt_every.unwrap_or(1).max(1);
                    *left = 1 + xorshift(&mut rng) % (2 * every);
                }
            }
            let hit = report.frames_hit > hit_before;
            let lost_before = report.packets_lost;
            if let Some(every) = faults.lose_every.filter(|_| !hit) {
                // A frame with a corrupted packet loses none (each packet one fault).
                // `packets` runs from the last packet back: removing in that order keeps the
                // earlier ranges valid.
                for range in &packets {
                    if xorshift(&mut rng).is_multiple_of(every.max(1)) {
                        out.drain(range.start..=range.end);
                        report.packets_lost += 1;
                    }
                }
            }
            // The packet held back from the frame before arrives after this frame's.
            out.append(&mut late);
            let untouched = !hit && report.packets_lost == lost_before;
            if let Some(every) = faults.reorder_every.filter(|_| untouched && !vbox.is_finished()) {
                // This frame's last packet held back for one frame (a datagram overtaken).
                if let Some(last) = packets.first()
                    && xorshift(&mut rng).is_multiple_of(every.max(1))
                {
                    late.extend(out.drain(last.start..=last.end));
                    report.packets_reordered += 1;
                }
            }
            report.frames_sent += 1;
            since_vanish += 1;
        } else {
            out.append(&mut late);
        }
        if !out.is_empty() {
            end.send(&out, patience)?;
        }
        if sent {
            last_frame = Instant::now();
            if !fast {
                clock += period;
                let now = Instant::now();
                if let Some(wait) = clock.checked_duration_since(now) {
                    std::thread::sleep(wait);
                } else if now.duration_since(clock) > CATCH_UP_FRAMES * period {
                    // Far behind (frames that took long to render): on from now, as a
                    // camera's next exposure is a period after its last. Catching up sent
                    // the backlog as one burst, which a real box never does.
                    clock = now;
                }
            }
        } else {
            if stopped_by_host && vbox.is_finished() || last_frame.elapsed() > linger {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    if let BoxPort::Serial(port) = &mut end.port {
        port.flush()?;
    }
    end.drain(Duration::from_secs(2));
    // The slave stays open (as before): a host still reading sees the end of the data,
    // not a hang-up, until it stops the box.
    std::mem::forget(end.slave.take());
    Ok(report)
}
