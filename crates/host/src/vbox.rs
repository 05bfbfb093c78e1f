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
        let volume = Volume::cube_on_floor(3.0);
        let ring = || {
            Rig::around(
                settings.cameras,
                Sensor::primas(60.0),
                &volume,
                RingLayout { radius: 2.5, ..RingLayout::default() },
                settings.seed,
            )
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
                let scene = primas_sim::walk_scene(&volume, 1.0, settings.frames, rig.rate_hz, settings.seed);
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
        }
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
        self.next >= self.observations.len()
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
            let mut buf = [0u8; 512];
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
        for c in 0..self.pipelines.len() {
            self.render_into_image(f, c);
            let n = self.pipelines[c]
                .process_u8(&self.image, timestamp_us, &mut packet)
                .map_err(|e| anyhow::anyhow!("camera {c}, frame {f}: encoding: {e:?}"))?;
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
        bar.set_length(self.observations.len() as u64);
        let mut out = Vec::new();
        while self.next_frame(&mut out)? {
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(out)
    }
}

/// Where the box's bytes go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BoxOutput {
    /// A new pseudo-terminal; its path is printed (and passed to `on_ready`).
    Pty,
    /// A serial port.
    Port { path: String, baud: u32 },
}

/// Runs the box on a serial link until the scene is over and the host has stopped it (or
/// `linger` has passed since the last frame). `on_ready` gets the path the host should open.
/// Paced at the frame rate unless `fast`; waits for the host's `Start` before the first
/// frame when `wait_for_start`.
pub fn run_on_link(
    mut vbox: VirtualBox,
    output: &BoxOutput,
    fast: bool,
    wait_for_start: bool,
    linger: Duration,
    on_ready: impl FnOnce(&str),
) -> Result<usize> {
    let (mut port, path): (Box<dyn serialport::SerialPort>, String) = match output {
        BoxOutput::Pty => {
            let (master, slave) = serialport::TTYPort::pair().context("creating a pseudo-terminal")?;
            let name = serialport::SerialPort::name(&slave).unwrap_or_default();
            // The slave stays open here too, so the link survives the host reopening it.
            std::mem::forget(slave);
            (Box::new(master), name)
        }
        BoxOutput::Port { path, baud } => (
            serialport::new(path, *baud)
                .timeout(Duration::from_millis(50))
                .open()
                .with_context(|| format!("opening {path} at {baud} baud"))?,
            path.clone(),
        ),
    };
    let mut reader = port.try_clone().context("sharing the link")?;
    let (tx, rx) = mpsc::channel::<Vec<u8>>();
    std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        loop {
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
    on_ready(&path);
    let mut started = !wait_for_start;
    let mut stopped_by_host = false;
    let period = Duration::from_secs_f64(1.0 / vbox.rate_hz());
    let mut clock = Instant::now();
    let mut out = Vec::with_capacity(1 << 14);
    let mut last_frame = Instant::now();
    loop {
        while let Ok(bytes) = rx.try_recv() {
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
        out.clear();
        let sent = vbox.next_frame(&mut out)?;
        if !out.is_empty() {
            port.write_all(&out).context("writing to the link")?;
        }
        if sent {
            last_frame = Instant::now();
            if !fast {
                clock += period;
                if let Some(wait) = clock.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
        } else {
            if stopped_by_host && vbox.is_finished() || last_frame.elapsed() > linger {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    port.flush()?;
    Ok(vbox.frames_sent())
}
