//! `primas`: the command-line program over the primas crates.

use std::io::{IsTerminal, Write as _};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use primas_firmware_core::wire::CentreMethod;
use primas_host::calibrate::{CalibrateSettings, Method};
use primas_host::net::Transport;
use primas_host::record::RecordOptions;
use primas_host::record::{BoxLink, LogFormat};
use primas_host::tracks::Format;
use primas_host::vbox::{BoxOutput, SceneKind, SimSettings, Truth, VirtualBox};

#[derive(Parser)]
#[command(name = "primas", version, about = "PRIMAS optical 3D motion measurement")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Centres {
    Binary,
    Grey,
    Edge,
    Ring,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole chain on the simulated rig over a pseudo-terminal and print what it measured.
    ///
    /// Example: `primas demo --out primas-demo`
    Demo {
        /// Folder for every output (recordings, camera files, tracks, C3D); created if absent.
        #[arg(long, default_value = "primas-demo")]
        out: PathBuf,
        /// Seed of the simulation (same seed, same result).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Film the box's cameras instead: write every frame as png, tiff16 or ffv1 footage
        /// and record it with `primas detect` (checked bit for bit against the box's stream).
        #[arg(long, value_enum)]
        footage: Option<primas_host::vbox::FootageFormat>,
    },
    /// The virtual PRIMAS box: the sim through the real firmware code, as the box's byte stream.
    ///
    /// Example: `primas simulate --scene walk --frames 2000 --pty` (prints the port to record
    /// from), or `primas simulate --scene wand --out wand.bin` for a capture file.
    Simulate {
        #[arg(long, value_enum, default_value = "walk")]
        scene: SceneKind,
        #[arg(long, default_value_t = 6)]
        cameras: usize,
        #[arg(long, default_value_t = 1000)]
        frames: usize,
        /// Extra centroid noise, pixels (σ per axis), on top of the firmware's own error.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// People walking (--scene walk), each with 30 markers, on two lanes.
        #[arg(long, default_value_t = 1)]
        people: usize,
        /// Nine markers on each walker's hand too, 1.7 cm apart (--scene walk).
        #[arg(long)]
        hands: bool,
        /// Camera rings: 2 alternates the cameras between 2.5 m and 0.5 m high.
        #[arg(long, default_value_t = 1)]
        rings: usize,
        /// The cameras: the PRIMAS CCD (604 × 288) or a 2048 × 1088 studio sensor.
        #[arg(long, value_enum, default_value = "primas")]
        sensor: primas_host::vbox::SensorKind,
        /// The cameras' frame rate, Hz (default 100).
        #[arg(long, value_name = "HZ")]
        rate: Option<f64>,
        /// Which centre the firmware sends ("ring": grey-weighted over the marker and its ring,
        /// the most accurate; "grey": weights above the threshold; "binary": the paper's eq. 1).
        #[arg(long, value_enum, default_value = "ring")]
        method: Centres,
        /// The cameras' initial threshold (grey levels); the host can change it.
        #[arg(long, default_value_t = 60)]
        threshold: u16,
        /// Write the stream to this file (as fast as possible).
        #[arg(long, conflicts_with_all = ["pty", "port", "tcp", "udp"])]
        out: Option<PathBuf>,
        /// Serve the stream on a new pseudo-terminal (its path is printed).
        #[arg(long)]
        pty: bool,
        /// Send the stream to this serial port.
        #[arg(long)]
        port: Option<String>,
        /// Serve the stream over TCP on this address (`127.0.0.1:0` picks a port; printed).
        #[arg(long, value_name = "ADDR:PORT")]
        tcp: Option<String>,
        /// Serve the stream over UDP on this address, one datagram per camera packet, to
        /// the host that sends the commands.
        #[arg(long, value_name = "ADDR:PORT")]
        udp: Option<String>,
        #[arg(long, default_value_t = 2_000_000)]
        baud: u32,
        /// On a link: as fast as possible instead of at the frame rate.
        #[arg(long)]
        fast: bool,
        /// Folder for the ground truth (true cameras, marker trajectories, scene); default
        /// `<out>.truth` or `primas-truth`.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Write the cameras' frames as image sequences instead of a stream:
        /// `DIR/cam<c>/frame<f>.png` (footage for `primas detect`).
        #[arg(long, conflicts_with_all = ["out", "pty", "port"])]
        images: Option<PathBuf>,
        /// The footage's format: png (8-bit), tiff16 (16-bit TIFF, grey values × 257) or
        /// ffv1 (lossless video `DIR/cam<c>.mkv`, encoded by ffmpeg).
        #[arg(long, value_enum, default_value = "png")]
        image_format: primas_host::vbox::FootageFormat,
        /// Play the scene this many times, the frame counter running on (long streams).
        #[arg(long, default_value_t = 1)]
        repeat: usize,
        /// With --pty: keep this symbolic link pointing at the pseudo-terminal (as udev's
        /// /dev/serial/by-id links do), for `record --reconnect`.
        #[arg(long, requires = "pty")]
        link: Option<PathBuf>,
        /// Corrupt a burst of packets after about every N frames (soak tests).
        #[arg(long)]
        corrupt_every: Option<u64>,
        /// Packets per corrupted burst: 1 to this many, in one frame.
        #[arg(long, default_value_t = 3)]
        burst: usize,
        /// Make the port vanish after every N frames (needs --pty --link).
        #[arg(long, requires = "link")]
        vanish_every: Option<u64>,
        /// How long the port stays away, milliseconds; the box runs on unheard.
        #[arg(long, default_value_t = 500)]
        vanish_ms: u64,
        /// Lose one camera packet in about every N (a network dropping datagrams).
        #[arg(long)]
        lose_every: Option<u64>,
        /// In about one frame in N, send the last camera packet after the next frame's.
        #[arg(long)]
        reorder_every: Option<u64>,
        /// Send at up to this many frames a second instead of the scene's rate (load tests).
        /// Fallen behind by more than 4 frames (rendering is slow), the box goes on from
        /// then: no burst to catch up, as no real box sends one.
        #[arg(long, value_name = "HZ", conflicts_with = "fast")]
        pace: Option<f64>,
        /// Write what the box sent and injected (frames, packets, corrupted, vanished) here
        /// as JSON, to compare with the recording's counts.
        #[arg(long)]
        link_report: Option<PathBuf>,
    },
    /// Record the box's stream from a serial port (or a capture file) into an MCAP log.
    ///
    /// Example: `primas record --port /dev/ttyUSB0 --baud 2000000 --threshold 60 --out trial.mcap`;
    /// live 3D to Qualisys clients: `primas record --port PTY --cameras cams.json --live --out t.mcap`
    Record {
        /// Serial port (e.g. /dev/ttyUSB0, or the pty `primas simulate --pty` printed).
        #[arg(long, required_unless_present_any = ["input", "tcp", "udp"], conflicts_with_all = ["input", "tcp", "udp"])]
        port: Option<String>,
        #[arg(long, default_value_t = 2_000_000)]
        baud: u32,
        /// The box over TCP: its address (the byte stream of the serial link).
        #[arg(long, value_name = "ADDR:PORT", conflicts_with_all = ["input", "udp"])]
        tcp: Option<String>,
        /// The box over UDP: its address (one datagram per camera packet; lost datagrams are
        /// counted as missing packets, reordered ones put back in their frame).
        #[arg(long, value_name = "ADDR:PORT", conflicts_with = "input")]
        udp: Option<String>,
        /// A raw byte capture to replay instead of a port.
        #[arg(long)]
        input: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many frames.
        #[arg(long)]
        frames: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Set every camera's threshold (grey levels) at the start.
        #[arg(long)]
        threshold: Option<u16>,
        /// Keep the raw link bytes in this file too.
        #[arg(long)]
        raw_out: Option<PathBuf>,
        /// Leave out the per-camera Foxglove image annotations (smaller files).
        #[arg(long)]
        no_annotations: bool,
        /// The rig's camera file, stored with the recording (then `reconstruct` needs no
        /// --cameras).
        #[arg(long)]
        cameras: Option<PathBuf>,
        /// Reconstruct and track every frame as it arrives (needs --cameras) and serve it
        /// over the Qualisys real-time protocol; the 3D goes into the log too.
        #[arg(long, requires = "cameras")]
        live: bool,
        /// Address of the QTM RT server (TCP, and UDP streaming on request); loopback unless
        /// you name another, e.g. 0.0.0.0:22223.
        #[arg(long, default_value = "127.0.0.1:22223")]
        qtm: std::net::SocketAddr,
        /// Also serve the live data to Foxglove over its WebSocket protocol at this address
        /// (e.g. 127.0.0.1:8765; needs a build with `--features foxglove-ws`).
        #[arg(long, requires = "live")]
        foxglove: Option<std::net::SocketAddr>,
        /// Label live with this marker set: named 3D and rigid bodies (QTM RT `3D` by name,
        /// `6D`, `6DEuler`), both also in the log.
        #[arg(long, requires = "live")]
        markerset: Option<PathBuf>,
        /// When the port vanishes (a cable pulled, a USB adapter reset) or the TCP
        /// connection closes, keep trying to open it again and record on; the gaps are counted. Ends on Ctrl-C, --frames or
        /// --duration, or after --reconnect-timeout seconds without a port.
        #[arg(long)]
        reconnect: bool,
        #[arg(long, default_value_t = 60.0, requires = "reconnect")]
        reconnect_timeout: f64,
        /// How the centres are stored: JSON (readable as text) or protobuf (Foxglove reads
        /// it natively; about half the size and a fraction of the recorder's work).
        #[arg(long, value_enum, default_value_t = LogFormat::Json)]
        log_format: LogFormat,
    },
    /// Detect markers in real cameras' footage with the box's own code, into a recording.
    ///
    /// One --camera per camera, in camera order: a folder of images, a quoted glob, an image
    /// or video file, or a live stream (v4l2:/dev/video0, udp://…, rtsp://…, tcp://…).
    /// Example: `primas detect --camera cam1/ --camera cam2/ --threshold auto --out trial.mcap`;
    /// `primas detect --camera c0.mkv --camera c1.mkv --offset 1:3 --background 50 --out t.mcap`
    Detect {
        /// A camera's SOURCE (repeat per camera, in camera order).
        #[arg(long = "camera", required = true)]
        cameras_in: Vec<String>,
        #[arg(long)]
        out: PathBuf,
        /// Colour footage to grey: luminance (BT.601), or one channel r, g or b.
        #[arg(long, default_value = "luminance")]
        channel: String,
        /// CAM:FRAMES, for a camera that started late: its frame k is the recording's frame
        /// k + FRAMES (negative: its first frames are passed over). Repeatable.
        #[arg(long, allow_hyphen_values = true)]
        offset: Vec<String>,
        /// Frame rate, Hz (default: the first video's, else 100).
        #[arg(long)]
        rate: Option<f64>,
        /// Threshold: a grey level, `auto` (background + 6 robust noise levels) or `auto:K`;
        /// one for all cameras or comma-separated per camera.
        #[arg(long, default_value = "auto")]
        threshold: String,
        /// Which centre ("ring": grey-weighted over the marker and its ring; "grey": weights
        /// grey − threshold; "binary": the paper's eq. 1; "edge": interpolated edges).
        #[arg(long, value_enum, default_value = "ring")]
        method: Centres,
        /// Pixel connectivity of a marker image, 4 or 8.
        #[arg(long, default_value_t = 8)]
        connectivity: u8,
        /// The ring centre's weight floor (default: from each image's dark level and noise);
        /// one for all cameras or comma-separated per camera.
        #[arg(long)]
        floor: Option<String>,
        /// Subtract a background: N = the per-pixel median of N frames spread through each
        /// camera's footage; or an image file (one for all, or comma-separated per camera).
        #[arg(long)]
        background: Option<String>,
        /// Ignore the non-zero pixels of this image (one for all cameras, or repeat per camera).
        #[arg(long)]
        mask: Vec<PathBuf>,
        /// Only this region, X,Y,WIDTH,HEIGHT in pixels (one for all, or repeat per camera).
        #[arg(long)]
        roi: Vec<String>,
        /// Subtract the local mean of half-width N first (uneven lighting; OpenPTV's filter).
        #[arg(long)]
        highpass: Option<usize>,
        /// Leave out markers of fewer pixels.
        #[arg(long, default_value_t = 1)]
        min_area: u32,
        /// Leave out markers of more pixels.
        #[arg(long)]
        max_area: Option<u32>,
        /// Leave out markers longer than this many times their width (second moments).
        #[arg(long)]
        max_aspect: Option<f64>,
        /// Markers with saturated pixels: keep (flagged) or drop.
        #[arg(long, default_value = "keep", value_parser = ["keep", "drop"])]
        saturated: String,
        /// Store a missing, unreadable or corrupt frame as a missing camera packet (counted)
        /// instead of stopping.
        #[arg(long)]
        skip_bad: bool,
        /// Store centres exactly as the box's 15-bit wire sends them (default: the firmware's
        /// full Q16 precision).
        #[arg(long)]
        wire_precision: bool,
        /// Stop after this many frames.
        #[arg(long)]
        frames: Option<u64>,
        /// The rig's camera file, stored with the recording.
        #[arg(long)]
        cameras: Option<PathBuf>,
        /// Reconstruct every frame as it is detected and serve it over the Qualisys real-time
        /// protocol (needs --cameras), as `record --live` does.
        #[arg(long, requires = "cameras")]
        live: bool,
        #[arg(long, default_value = "127.0.0.1:22223")]
        qtm: std::net::SocketAddr,
        #[arg(long, requires = "live")]
        foxglove: Option<std::net::SocketAddr>,
        /// Label live with this marker set, as `record --live --markerset` does.
        #[arg(long, requires = "live")]
        markerset: Option<PathBuf>,
        /// Leave out the per-camera Foxglove image annotations (smaller files).
        #[arg(long)]
        no_annotations: bool,
    },
    /// Calibrate the cameras from a recording of a plate, a wand or a single marker (or from
    /// points digitized in DLTdv or Argus: a .csv with --interior giving the image sizes), or
    /// from an OpenPTV calibration project's body (`--method body`: the project's folder).
    ///
    /// Example: `primas calibrate plate.mcap --method plate --out cameras.json --report report/`;
    /// `primas calibrate calibration/ --method body --out cameras.json`;
    /// `primas calibrate wand.mcap --method wand --wand 0,0.2,0.5 --interior cameras.json --out wand.json`;
    /// `primas calibrate wand_xypts.csv --method wand --wand 0,0.5 --interior profile.txt --refine fx,fy --out wand.json`
    Calibrate {
        recording: PathBuf,
        #[arg(long, value_enum)]
        method: Method,
        /// Plate grid, rows x columns (marker 0, the larger one, at row 0, column 0).
        #[arg(long, default_value = "6x8")]
        plate: String,
        /// Plate grid spacing, metres.
        #[arg(long, default_value_t = 0.08)]
        spacing: f64,
        /// Wand marker positions along the stick, metres, comma-separated.
        #[arg(long, default_value = "0,0.2,0.5")]
        wand: String,
        /// Known interiors (a camera file), for wand and single-marker calibration.
        #[arg(long)]
        interior: Option<PathBuf>,
        /// Full mode: refine interiors and distortion with the exteriors (wand).
        #[arg(long)]
        refine_interior: bool,
        /// Refine only these interior parameters, comma-separated (`fx,fy`: easyWand's focal
        /// lengths; `fx,fy,cx,cy` with the principal points); implies --refine-interior.
        #[arg(long)]
        refine: Option<String>,
        /// With refined interiors, fy moves with fx (their ratio held): one focal length per
        /// camera, as easyWand refines it.
        #[arg(long)]
        fixed_aspect: bool,
        /// With refined interiors, cameras of one model share them: alone, all cameras;
        /// or a group label per camera, comma-separated (`0,0,1,1`: two models).
        #[arg(long, num_args = 0..=1, default_missing_value = "all")]
        shared_interior: Option<String>,
        /// The frame rate of a digitized .csv, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// The camera whose exterior defines the coordinate system (wand, single marker).
        #[arg(long, default_value_t = 0)]
        reference: usize,
        #[arg(long, default_value_t = 300)]
        max_iterations: usize,
        /// Wand, single marker: the automatic start's inlier distance in pixels (default: read
        /// from the data, from 8 px down to three times the residuals' spread).
        #[arg(long = "inlier-threshold")]
        inlier_threshold: Option<f64>,
        /// Wand, single marker: refine the exteriors of the --interior file instead of the
        /// automatic start (which assumes straight rays: through refractive windows, give
        /// cameras placed roughly, e.g. an OpenPTV `.ori`).
        #[arg(long)]
        from_given: bool,
        /// Wand, through refractive windows: estimate each glass's position along its normal,
        /// one for the cameras behind one glass.
        #[arg(long)]
        refine_window: bool,
        /// Wand, through refractive windows: estimate the object medium's refractive index,
        /// one for every window.
        #[arg(long)]
        refine_object_index: bool,
        #[arg(long)]
        out: PathBuf,
        /// Write an HTML report (residuals per camera, camera layout) into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Reconstruct and track the 3D markers of a recording.
    ///
    /// Example: `primas reconstruct walk.mcap --cameras cameras.json --out walk-tracks.mcap`
    Reconstruct {
        recording: PathBuf,
        /// The camera file; default: the cameras stored in the recording (`record --cameras`).
        #[arg(long)]
        cameras: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Epipolar band, px (default: 6 × the cameras' calibration residual, at least 0.3).
        #[arg(long = "epipolar-tol")]
        epipolar_tol: Option<f64>,
        /// Largest reprojection error of a view, px (default as the band).
        #[arg(long = "reprojection-tol")]
        reprojection_tol: Option<f64>,
        /// The observed volume XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX in metres (inf allowed): where
        /// epipolar curves through a refractive window are drawn; with straight rays, points
        /// outside it are not made (reflections beyond the capture volume).
        #[arg(long, allow_hyphen_values = true)]
        volume: Option<String>,
        /// Write an HTML report into this folder: per marker its frames, gaps and
        /// reprojection RMS, the track lengths, and the volume the points fill.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Threads for each frame's search (frames of 1,000 centres or more; the tracks are
        /// the same, bit for bit, with any count). With --particles, frames are matched this
        /// many at a time instead, each on a thread of its own, ahead of the linking.
        #[arg(long, value_parser = clap::value_parser!(u16).range(1..=256))]
        threads: Option<u16>,
        /// Fastest a marker moves, m/s (default 6): how far from its last position a track
        /// without a velocity yet looks for its next point. For particles in a flow, the
        /// flow's largest speed (OpenPTV's search box `dv` per frame × the frame rate).
        #[arg(long = "max-speed")]
        max_speed: Option<f64>,
        /// How far from its predicted position a moving track takes a point, metres (default
        /// 0.03): the largest change of a marker's step from one frame to the next. For
        /// particles in a flow, OpenPTV's `dacc` (e.g. 0.001).
        #[arg(long)]
        gate: Option<f64>,
        /// Dense particles in a flow (3D-PTV) rather than markers: each frame's points are
        /// matched without predictions, then linked into tracks, a particle's first step
        /// confirmed by the frame after (as OpenPTV's tracker does). Needs `--max-speed` and
        /// `--gate`.
        #[arg(long)]
        particles: bool,
        /// With `--particles`: a moving particle missing from up to FRAMES frames (1 when
        /// not given) carries on after them (MyPTV's `max_dt`; OpenPTV's default does not).
        #[arg(long, requires = "particles", value_name = "FRAMES", num_args = 0..=1, default_missing_value = "1")]
        bridge_gaps: Option<usize>,
        /// An OpenPTV project's search settings, for particles (implies `--particles`): its
        /// `parameters/` folder (or the project, or its `ptv.par`), whose `criteria.par` gives
        /// the band (`eps0`) and depths and `track.par` the longest step and `dacc`. Any of
        /// `--epipolar-tol`, `--volume`, `--max-speed`, `--gate` given overrides its part.
        #[arg(long = "openptv-parameters", value_name = "DIR")]
        openptv_parameters: Option<PathBuf>,
        /// Fewest cameras a point is seen by (default 2): candidates of fewer views are not
        /// taken. An OpenPTV project's `allCam_flag` 1 (with `--openptv-parameters`) asks for
        /// every camera.
        #[arg(long = "min-views", value_name = "N")]
        min_views: Option<usize>,
        /// How the points and the Foxglove spheres are stored: JSON (readable as text) or
        /// protobuf (Foxglove reads it natively; about a quarter smaller, read twice as fast).
        /// Every command reads either.
        #[arg(long, value_enum, default_value_t = LogFormat::Json)]
        log_format: LogFormat,
    },
    /// Export a track file to C3D, TRC (OpenSim), CSV, or OpenPTV's results (`rt_is` and
    /// `ptv_is` per frame in a folder).
    ///
    /// Example: `primas export walk-tracks.mcap --format c3d --out walk.c3d`,
    /// `primas export particles-tracks.mcap --format openptv --out res`
    Export {
        tracks: PathBuf,
        #[arg(long, value_enum)]
        format: Format,
        #[arg(long)]
        out: PathBuf,
        /// Fill gaps of up to N frames: named markers from their rigid segment where it
        /// covers the gap (a labelled file's marker set), the rest by a cubic spline.
        #[arg(long = "fill-gaps", value_name = "N")]
        fill_gaps: Option<usize>,
    },
    /// Marker sets (named markers, their links and rigid segments) for `primas label`.
    ///
    /// Example: `primas markerset create walk.truth/markers.c3d --seconds 1 --out walk-set.json`
    Markerset {
        #[command(subcommand)]
        action: MarkersetAction,
    },
    /// Label a track file with a marker set: each track named, tracks of one marker joined,
    /// the rigid segments' poses (6DOF) per frame; `export` then writes named trajectories.
    ///
    /// Example: `primas label walk-tracks.mcap --markerset walk-set.json --out walk-labelled.mcap`
    Label {
        tracks: PathBuf,
        #[arg(long)]
        markerset: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// How the points and spheres are stored: JSON or protobuf (as `reconstruct`).
        #[arg(long, value_enum, default_value_t = LogFormat::Json)]
        log_format: LogFormat,
    },
    /// Convert camera files between tools: primas, opencv-yaml, opencv-xml, anipose, dlt,
    /// easywand-profile and openptv (.ori, or a project's parameters/ptv.par) both ways;
    /// qualisys (.qca) read. Every command
    /// that takes a camera file reads all of them.
    ///
    /// Example: `primas convert cameras.json --to anipose --out calibration.toml`
    Convert {
        input: PathBuf,
        /// The input's format; guessed from its name and content when not given.
        #[arg(long)]
        from: Option<String>,
        #[arg(long)]
        to: String,
        #[arg(long)]
        out: PathBuf,
        /// Image size WIDTHxHEIGHT, for DLT coefficients (once for all cameras, or once per camera).
        #[arg(long = "image-size")]
        image_size: Vec<String>,
    },
    /// Points digitized in DLTdv, Argus or easyWand (`pt1_cam1_X, pt1_cam1_Y, …`, NaN where
    /// missing, y up from the bottom row) as a recording, for `calibrate` and `reconstruct`;
    /// or OpenPTV's detections, unlabeled: a folder of `_targets` files (`cam1.10001_targets`,
    /// any prefix whose last number is the camera), or the project's `parameters/sequence.par`
    /// (or the project folder) naming them.
    ///
    /// Example: `primas import-points wand_xypts.csv --cameras profile.txt --out wand.mcap`,
    /// `primas import-points img_orig --cameras parameters/ptv.par --out particles.mcap`
    ImportPoints {
        /// The CSV file, the folder of `_targets` files, or OpenPTV's `sequence.par`.
        csv: PathBuf,
        /// A camera file or profile of the same cameras (for each image's height).
        #[arg(long)]
        cameras: PathBuf,
        /// Frame rate, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        #[arg(long)]
        out: PathBuf,
    },
    /// OpenPTV's results (a folder of `rt_is.FRAME`, with `ptv_is.FRAME` where its tracker
    /// ran) as a track file: metres, each point on the track its links give it, its targets
    /// kept, for `export`, `label`, `report` and Foxglove.
    ///
    /// Example: `primas import-tracks res --cameras parameters/ptv.par --out tracks.mcap`
    ImportTracks {
        /// The folder of `rt_is` (and `ptv_is`) files.
        results: PathBuf,
        /// The project's cameras (`ptv.par` or any camera file).
        #[arg(long)]
        cameras: PathBuf,
        /// Frame rate, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        #[arg(long)]
        out: PathBuf,
        /// How the points and spheres are stored: JSON or protobuf (as `reconstruct`).
        #[arg(long, value_enum, default_value_t = LogFormat::Json)]
        log_format: LogFormat,
    },
    /// What a recording or track file holds.
    ///
    /// Example: `primas info trial.mcap --json`
    Info {
        file: PathBuf,
        /// One JSON object (keys include cameras, frames, packets, dropped_packets).
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum MarkersetAction {
    /// Learn a marker set from a labelled trial: a C3D file (Vicon, Qualisys, OptiTrack,
    /// or `simulate`'s `markers.c3d`) or a labelled track file. Pairs of markers whose
    /// distance stays steady become links; groups whose distances hardly vary become rigid
    /// segments (bodies, with 6DOF poses).
    ///
    /// Example: `primas markerset create trial.c3d --seconds 2 --names LASI,RASI,LPSI,RPSI --out set.json`
    Create {
        input: PathBuf,
        /// The markers to keep (comma-separated, or repeated); default all.
        #[arg(long)]
        names: Vec<String>,
        /// Learn from the first SECONDS of the trial; default all of it.
        #[arg(long)]
        seconds: Option<f64>,
        /// Largest SD of a rigid pair's distance, mm.
        #[arg(long = "rigid-sd-mm", default_value_t = 3.0)]
        rigid_sd_mm: f64,
        /// Largest variation of a linked pair's distance, mm.
        #[arg(long = "max-link-range-mm", default_value_t = 60.0)]
        max_link_range_mm: f64,
        #[arg(long)]
        out: PathBuf,
    },
}

fn centre_method(c: Centres) -> CentreMethod {
    match c {
        Centres::Binary => CentreMethod::Binary,
        Centres::Grey => CentreMethod::Grey,
        Centres::Edge => CentreMethod::Edge,
        Centres::Ring => CentreMethod::Ring,
    }
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // The cause chain, without a backtrace: these are the user's errors, not ours.
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    let progress = std::io::stderr().is_terminal();
    match cli.command {
        Command::Demo { out, seed, footage } => primas_host::demo::run(&out, seed, footage),
        Command::Simulate {
            scene,
            cameras,
            frames,
            noise,
            seed,
            people,
            hands,
            rings,
            sensor,
            rate,
            method,
            threshold,
            out,
            pty,
            port,
            tcp,
            udp,
            baud,
            fast,
            truth,
            images,
            image_format,
            repeat,
            link,
            corrupt_every,
            burst,
            vanish_every,
            vanish_ms,
            lose_every,
            reorder_every,
            pace,
            link_report,
        } => {
            let method = centre_method(method);
            let settings = SimSettings {
                scene,
                cameras,
                frames,
                noise_px: noise,
                seed,
                method,
                threshold,
                people,
                hands,
                rings,
                sensor,
                rate_hz: rate,
            };
            let t = Truth::new(settings)?;
            let truth_dir = truth.unwrap_or_else(|| match &out {
                Some(o) => o.with_extension("truth"),
                None => PathBuf::from("primas-truth"),
            });
            t.write(&truth_dir)?;
            let mut vbox = VirtualBox::new(t).with_repeats(repeat);
            if let Some(dir) = images {
                let bar = if progress { indicatif::ProgressBar::new(0) } else { indicatif::ProgressBar::hidden() };
                let sources = vbox.write_footage(&dir, image_format, &bar)?;
                println!(
                    "simulated {scene:?}: {} frames from {} cameras as {image_format:?} footage in {} (ring floor {}, threshold {}); ground truth in {}",
                    vbox.frame_count(),
                    sources.len(),
                    dir.display(),
                    vbox.ring_floor(),
                    settings.threshold,
                    truth_dir.display()
                );
                return Ok(());
            }
            if let Some(out) = out {
                let bar = if progress { indicatif::ProgressBar::new(0) } else { indicatif::ProgressBar::hidden() };
                let bytes = vbox.stream_all_with(&bar)?;
                std::fs::write(&out, &bytes).with_context(|| format!("writing {}", out.display()))?;
                println!(
                    "simulated {scene:?}: {} frames from {} cameras, {} bytes into {}; ground truth in {}",
                    vbox.frames_sent(),
                    vbox.truth().rig.cameras.len(),
                    bytes.len(),
                    out.display(),
                    truth_dir.display()
                );
                return Ok(());
            }
            if let Some(hz) = pace
                && !(hz.is_finite() && hz > 0.0)
            {
                bail!("--pace {hz} must be a positive number of frames a second");
            }
            let output = match (pty, port, tcp, udp) {
                (true, None, None, None) => BoxOutput::Pty,
                (false, Some(path), None, None) => BoxOutput::Port { path, baud },
                (false, None, Some(address), None) => BoxOutput::Net { transport: Transport::Tcp, address },
                (false, None, None, Some(address)) => BoxOutput::Net { transport: Transport::Udp, address },
                _ => bail!("give one of --out FILE, --pty, --port PATH, --tcp ADDR:PORT or --udp ADDR:PORT"),
            };
            let cams = vbox.truth().rig.cameras.len();
            let faults = primas_host::vbox::LinkFaults {
                corrupt_every,
                burst_packets: burst,
                vanish_every,
                vanish_for: Duration::from_millis(vanish_ms),
                link,
                lose_every,
                reorder_every,
                pace_hz: pace,
                seed,
            };
            let report = primas_host::vbox::run_on_link_with(
                vbox,
                &output,
                fast,
                true,
                Duration::from_secs(2),
                &faults,
                |path| {
                    let flag = match path.split_once("://") {
                        Some(("tcp", address)) => format!("--tcp {address}"),
                        Some(("udp", address)) => format!("--udp {address}"),
                        _ => format!("--port {path}"),
                    };
                    println!("virtual PRIMAS box on {path}: record with `primas record {flag} --out FILE.mcap`");
                    let _ = std::io::stdout().flush();
                },
            )?;
            println!(
                "simulated {scene:?}: sent {} frames from {cams} cameras ({} packets, {} corrupted in {} frames; the port vanished {} times, {} frames unheard); ground truth in {}",
                report.frames_sent,
                report.packets_sent,
                report.packets_corrupted,
                report.frames_hit,
                report.vanished,
                report.frames_unheard,
                truth_dir.display()
            );
            if let Some(path) = link_report {
                std::fs::write(&path, serde_json::to_string_pretty(&report)?)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(())
        }
        Command::Record {
            port,
            baud,
            tcp,
            udp,
            input,
            out,
            frames,
            duration,
            threshold,
            raw_out,
            no_annotations,
            cameras,
            live,
            qtm,
            foxglove,
            markerset,
            reconnect,
            reconnect_timeout,
            log_format,
        } => {
            if !(reconnect_timeout.is_finite() && reconnect_timeout > 0.0) {
                bail!("--reconnect-timeout {reconnect_timeout} must be a positive number of seconds");
            }
            if let Some(d) = duration
                && !(d.is_finite() && d > 0.0)
            {
                bail!("--duration {d} must be a positive number of seconds");
            }
            let options = RecordOptions {
                frames,
                duration: duration.map(Duration::from_secs_f64),
                threshold,
                raw_out,
                annotations: !no_annotations,
                progress,
                cameras: cameras.map(|p| load_any_cameras(&p)).transpose()?,
                live: live.then_some(primas_host::record::LiveOptions {
                    qtm: Some(qtm),
                    foxglove,
                    markerset: markerset.as_deref().map(primas_recon::MarkerSet::load).transpose()?,
                }),
                reconnect: reconnect.then(|| Duration::from_secs_f64(reconnect_timeout)),
                log_format,
            };
            let link = match (port, tcp, udp) {
                (Some(path), None, None) => Some(BoxLink::Serial { path, baud }),
                (None, Some(address), None) => Some(BoxLink::Tcp(address)),
                (None, None, Some(address)) => Some(BoxLink::Udp(address)),
                _ => None,
            };
            let summary = match (link, input) {
                (Some(link), None) => primas_host::record::record_link(&link, &out, &options)?,
                (None, Some(input)) => {
                    if threshold.is_some() {
                        eprintln!("note: --threshold needs a live box; a capture is replayed as it is");
                    }
                    primas_host::record::record_file(&input, &out, &options)?
                }
                _ => bail!("give --port PATH, --tcp ADDR:PORT, --udp ADDR:PORT or --input FILE"),
            };
            println!("{}", summary.describe());
            Ok(())
        }
        Command::Detect {
            cameras_in,
            out,
            channel,
            offset,
            rate,
            threshold,
            method,
            connectivity,
            floor,
            background,
            mask,
            roi,
            highpass,
            min_area,
            max_area,
            max_aspect,
            saturated,
            skip_bad,
            wire_precision,
            frames,
            cameras,
            live,
            qtm,
            foxglove,
            markerset,
            no_annotations,
        } => {
            use primas_footage::{DetectOptions, Saturated, Threshold};
            let n = cameras_in.len();
            let channel: primas_footage::Channel =
                channel.parse().map_err(|e: String| anyhow::anyhow!("--channel {e}"))?;
            let mut offsets = vec![0i64; n];
            for o in &offset {
                let (c, f) = o
                    .split_once(':')
                    .and_then(|(c, f)| Some((c.trim().parse::<usize>().ok()?, f.trim().parse::<i64>().ok()?)))
                    .with_context(|| format!("--offset {o:?}: expected CAMERA:FRAMES, e.g. 1:3"))?;
                if c >= n {
                    bail!("--offset {o:?}: there is no camera {c} ({n} cameras, numbered from 0)");
                }
                offsets[c] = f;
            }
            let thresholds: Vec<Threshold> = threshold
                .split(',')
                .map(|t| t.parse::<Threshold>().map_err(|e| anyhow::anyhow!("--threshold {e}")))
                .collect::<Result<_>>()?;
            let connectivity = match connectivity {
                4 => primas_firmware_core::Connectivity::Four,
                8 => primas_firmware_core::Connectivity::Eight,
                c => bail!("--connectivity {c}: give 4 or 8"),
            };
            let base = DetectOptions {
                threshold: Threshold::Auto { k: primas_footage::detect::AUTO_K },
                method: centre_method(method),
                connectivity,
                floor: None,
                min_area,
                max_area,
                max_aspect,
                saturated: if saturated == "drop" { Saturated::Drop } else { Saturated::Keep },
            };
            let floors: Vec<u16> = floor
                .iter()
                .flat_map(|f| f.split(','))
                .map(|f| f.trim().parse::<u16>().with_context(|| format!("--floor {f:?} is not a grey level")))
                .collect::<Result<_>>()?;
            let per = |k: usize, len: usize, what: &str| -> Result<usize> {
                match len {
                    1 => Ok(0),
                    l if l == n => Ok(k),
                    l => bail!("{what}: {l} values for {n} cameras (give one for all, or one per camera)"),
                }
            };
            let mut detect = Vec::with_capacity(n);
            for c in 0..n {
                let threshold = thresholds[per(c, thresholds.len(), "--threshold")?];
                let floor = if floors.is_empty() { None } else { Some(floors[per(c, floors.len(), "--floor")?]) };
                detect.push(DetectOptions { threshold, floor, ..base });
            }
            let background = background
                .map(|b| match b.trim().parse::<usize>() {
                    Ok(k) if k > 0 => Ok(primas_host::detect::Background::Frames(k)),
                    Ok(_) => bail!("--background 0: give a number of frames (at least 1) or an image file"),
                    Err(_) => Ok(primas_host::detect::Background::Files(b.split(',').map(PathBuf::from).collect())),
                })
                .transpose()?;
            let rois: Vec<primas_footage::Roi> = roi
                .iter()
                .map(|r| r.parse().map_err(|e: String| anyhow::anyhow!("--roi {e}")))
                .collect::<Result<_>>()?;
            if let Some(r) = rate
                && !(r.is_finite() && r > 0.0)
            {
                bail!("--rate {r}: must be a positive number of frames per second");
            }
            let settings = primas_host::detect::DetectSettings {
                sources: cameras_in,
                channel,
                offsets,
                rate_hz: rate,
                detect,
                background,
                masks: mask,
                rois,
                highpass,
                skip_bad,
                wire_precision,
                record: RecordOptions {
                    frames,
                    annotations: !no_annotations,
                    progress,
                    cameras: cameras.map(|p| load_any_cameras(&p)).transpose()?,
                    live: live.then_some(primas_host::record::LiveOptions {
                        qtm: Some(qtm),
                        foxglove,
                        markerset: markerset.as_deref().map(primas_recon::MarkerSet::load).transpose()?,
                    }),
                    ..RecordOptions::default()
                },
            };
            let summary = primas_host::detect::detect(&settings, &out)?;
            println!("{}", summary.describe());
            Ok(())
        }
        Command::Calibrate {
            recording,
            method,
            plate,
            spacing,
            wand,
            interior,
            refine_interior,
            refine,
            fixed_aspect,
            shared_interior,
            rate,
            reference,
            max_iterations,
            inlier_threshold,
            from_given,
            refine_window,
            refine_object_index,
            out,
            report,
        } => {
            let interior_groups = match shared_interior.as_deref() {
                None => None,
                Some("all") => Some(primas_host::calibrate::InteriorGroups::All),
                Some(list) => Some(primas_host::calibrate::InteriorGroups::Labels(
                    list.split(',')
                        .map(|v| {
                            v.trim()
                                .parse::<usize>()
                                .with_context(|| format!("--shared-interior {list:?}: {v:?} is not a group number"))
                        })
                        .collect::<Result<Vec<usize>>>()?,
                )),
            };
            let refine_only = refine
                .map(|list| {
                    list.split(',')
                        .map(|name| {
                            let name = name.trim();
                            primas_calib::camera::INTERIOR_NAMES.iter().position(|n| *n == name).with_context(|| {
                                format!(
                                    "--refine {list:?}: {name:?} is not an interior parameter (one of {})",
                                    primas_calib::camera::INTERIOR_NAMES.join(", ")
                                )
                            })
                        })
                        .collect::<Result<Vec<usize>>>()
                })
                .transpose()?;
            let (rows, cols) = plate
                .split_once(['x', 'X'])
                .and_then(|(r, c)| Some((r.trim().parse::<usize>().ok()?, c.trim().parse::<usize>().ok()?)))
                .with_context(|| format!("--plate {plate:?}: expected ROWSxCOLS, e.g. 6x8"))?;
            let wand: Vec<f64> = wand
                .split(',')
                .map(|v| v.trim().parse::<f64>().with_context(|| format!("--wand {wand:?}: {v:?} is not a number")))
                .collect::<Result<_>>()?;
            let interior = interior.map(|p| load_any_cameras(&p)).transpose()?;
            let settings = CalibrateSettings {
                method,
                plate: (rows, cols, spacing),
                wand,
                interior,
                refine_interior: refine_interior || refine_only.is_some() || fixed_aspect || interior_groups.is_some(),
                refine_only,
                fixed_aspect,
                interior_groups,
                reference_camera: reference,
                max_iterations,
                inlier_threshold_px: inlier_threshold,
                start_from_given: from_given,
                refine_window,
                refine_object_index,
            };
            let cal = if method == primas_host::calibrate::Method::Body {
                primas_host::calibrate::openptv_body(&recording, &settings)?
            } else {
                calibrate_recording(&recording, rate, &settings)?
            };
            print!("{}", cal.describe(method));
            if let Some(dir) = report {
                let page = cal.write_report(&dir, method, &recording)?;
                println!("report: {}", page.display());
            }
            if !cal.converged {
                bail!(
                    "the calibration did not converge in {} iterations; {} not written (more --max-iterations, or check the recording)",
                    cal.iterations,
                    out.display()
                );
            }
            primas_calib::save_cameras(&out, &cal.cameras)?;
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Reconstruct {
            recording,
            cameras,
            out,
            epipolar_tol,
            reprojection_tol,
            volume,
            report,
            threads,
            max_speed,
            gate,
            particles,
            bridge_gaps,
            openptv_parameters,
            min_views,
            log_format,
        } => {
            for (name, v, unit) in [
                ("--epipolar-tol", epipolar_tol, "pixels"),
                ("--reprojection-tol", reprojection_tol, "pixels"),
                ("--max-speed", max_speed, "m/s"),
                ("--gate", gate, "metres"),
            ] {
                if let Some(v) = v
                    && !(v.is_finite() && v > 0.0)
                {
                    bail!("{name} {v}: must be a positive number of {unit}");
                }
            }
            let volume = volume.as_deref().map(parse_volume).transpose()?;
            let openptv = openptv_parameters
                .as_deref()
                .map(primas_calib::formats::openptv_parameters::search_settings)
                .transpose()?;
            if let (Some(o), Some(dir)) = (&openptv, &openptv_parameters) {
                println!("OpenPTV's settings from {}:", dir.display());
                for note in &o.notes {
                    println!("  {note}");
                }
            }
            let particles = particles || openptv.is_some();
            let search = primas_host::tracks::Search {
                epipolar_tol_px: epipolar_tol.or(openptv.as_ref().map(|o| o.epipolar_tol_px)),
                reprojection_tol_px: reprojection_tol,
                volume: volume.or(openptv.as_ref().map(|o| o.volume)),
                threads: threads.map(usize::from),
                max_speed,
                max_step_m: openptv.as_ref().filter(|_| max_speed.is_none()).map(|o| o.max_step_m),
                gate: gate.or(openptv.as_ref().map(|o| o.max_change_m)),
                particles,
                bridge_gaps: bridge_gaps.unwrap_or(0),
                min_views: min_views.or(openptv.as_ref().and_then(|o| o.min_views)),
                log_format,
            };
            let cameras = cameras.map(|p| load_any_cameras(&p)).transpose()?;
            let behind_windows = cameras.as_ref().is_some_and(|c| c.iter().any(|c| c.window.is_some()));
            if behind_windows && !particles {
                eprintln!(
                    "note: the cameras look through a window; for particles in a flow, --particles with \
                     --max-speed and --gate links them as OpenPTV does (docs/refraction.md)"
                );
            }
            let (summary, truncated) =
                primas_host::tracks::reconstruct_file(&recording, cameras, &out, progress, &search)?;
            if let Some(t) = truncated {
                eprintln!(
                    "warning: {} is truncated ({t}); used its {} whole frames",
                    recording.display(),
                    summary.frames
                );
            }
            println!("{}", summary.describe(&out));
            if let Some(dir) = report {
                let tracks = primas_host::log::read_log(&out)?;
                let trajectories = primas_host::tracks::Trajectories::from_log(&tracks)?;
                let cams = tracks.cameras.clone().unwrap_or_default();
                let page = primas_host::report::tracks_report(&dir, &out, &trajectories, &cams)?;
                println!("report: {}", page.display());
            }
            Ok(())
        }
        Command::Export { tracks, format, out, fill_gaps } => {
            if format == Format::Openptv {
                if fill_gaps.is_some() {
                    bail!(
                        "--fill-gaps: OpenPTV's results hold the points as tracked; export CSV, TRC or C3D to fill gaps"
                    );
                }
                let done = primas_host::openptv::export(&tracks, &out)?;
                println!(
                    "exported {} frames ({} points, {} with their targets, {} links to the next frame) as OpenPTV's rt_is and ptv_is to {}",
                    done.frames,
                    done.points,
                    done.with_targets,
                    done.links,
                    out.display()
                );
                return Ok(());
            }
            if fill_gaps.is_none() && format != Format::Bodies {
                // Streamed: files of any length in memory that grows with the columns.
                let done = primas_host::tracks::export_file(&tracks, format, &out)?;
                let s = &done.sheet;
                println!(
                    "exported {} trajectories ({} named, rigid bodies as origin and axis points) x {} frames at {} Hz as {format:?} to {}",
                    s.columns.len(),
                    s.labelled.iter().filter(|&&l| l).count(),
                    s.rows,
                    s.rate_hz,
                    out.display()
                );
                return Ok(());
            }
            let log = primas_host::log::read_log(&tracks)?;
            if format == Format::Bodies {
                let csv = primas_host::labels::bodies_csv(&log)?;
                std::fs::write(&out, csv).with_context(|| format!("writing {}", out.display()))?;
                println!("exported the rigid-body poses of {} frames to {}", log.bodies.len(), out.display());
                return Ok(());
            }
            let mut t = primas_host::tracks::Trajectories::from_log(&log)?;
            if let Some(n) = fill_gaps {
                let f = t.fill_gaps(log.markerset.as_ref(), n);
                println!(
                    "filled gaps of up to {n} frames: {} samples from rigid segments, {} by the spline",
                    f.rigid, f.spline
                );
            }
            primas_host::tracks::export(&t, format, &out)?;
            let named = t.labelled.iter().filter(|&&l| l).count();
            println!(
                "exported {} trajectories ({named} named, rigid bodies as origin and axis points) x {} frames at {} Hz as {format:?} to {}",
                t.columns.len(),
                t.frames.len(),
                t.rate_hz,
                out.display()
            );
            Ok(())
        }
        Command::Markerset {
            action: MarkersetAction::Create { input, names, seconds, rigid_sd_mm, max_link_range_mm, out },
        } => {
            let options = primas_recon::LearnOptions {
                rigid_sd: rigid_sd_mm * 1e-3,
                max_link_range: max_link_range_mm * 1e-3,
                ..primas_recon::LearnOptions::default()
            };
            if !(options.rigid_sd.is_finite()
                && options.rigid_sd > 0.0
                && options.max_link_range.is_finite()
                && options.max_link_range > 0.0)
            {
                bail!("--rigid-sd-mm and --max-link-range-mm must be positive lengths");
            }
            let names: Vec<String> = names
                .iter()
                .flat_map(|n| n.split(','))
                .map(|n| n.trim().to_string())
                .filter(|n| !n.is_empty())
                .collect();
            let set = primas_host::labels::create_markerset(&input, &names, seconds, &options)?;
            std::fs::write(&out, set.to_json()).with_context(|| format!("writing {}", out.display()))?;
            let segments: Vec<String> =
                set.segments.iter().map(|s| format!("{} ({})", s.name, s.markers.join(" "))).collect();
            println!(
                "marker set of {} markers, {} links, {} rigid segments{}{}; wrote {}",
                set.markers.len(),
                set.links.len(),
                set.segments.len(),
                if segments.is_empty() { "" } else { ": " },
                segments.join(", "),
                out.display()
            );
            Ok(())
        }
        Command::Label { tracks, markerset, out, log_format } => {
            let set = primas_recon::MarkerSet::load(&markerset)?;
            let log = primas_host::log::read_log(&tracks)?;
            let summary = primas_host::labels::label_log(&log, &set, &out, progress, log_format)?;
            println!("{}", summary.describe(&out));
            Ok(())
        }
        Command::ImportPoints { csv, cameras, rate, out } => {
            let cams = load_any_cameras(&cameras)?;
            let log = if csv.is_dir() || csv.file_name().is_some_and(|n| n == "sequence.par") {
                primas_host::import::read_openptv_targets(&csv, &cams, rate)?
            } else {
                primas_host::import::read_points_csv(&csv, &cams, rate)?
            };
            primas_host::import::write_recording(&log, &out)?;
            let points: usize =
                log.frames.iter().flat_map(|f| f.cameras.iter().flatten()).map(|c| c.markers.len()).sum();
            // A camera without a file (or a column) for a frame: a missing packet, said here.
            let missing: Vec<(u32, usize)> = log
                .frames
                .iter()
                .flat_map(|f| {
                    (0..cams.len()).filter(|&c| f.cameras.get(c).is_none_or(Option::is_none)).map(|c| (f.frame, c))
                })
                .collect();
            let gaps = match missing.first() {
                None => String::new(),
                Some((frame, c)) => format!(
                    "; {} camera packets missing, stored as missing (the first: camera {c}, frame {frame})",
                    missing.len()
                ),
            };
            println!(
                "wrote {} frames of {} cameras ({points} points{gaps}) to {}",
                log.frames.len(),
                cams.len(),
                out.display()
            );
            Ok(())
        }
        Command::ImportTracks { results, cameras, rate, out, log_format } => {
            let cams = load_any_cameras(&cameras)?;
            let done = primas_host::openptv::import(&results, &cams, rate, &out, log_format)?;
            println!(
                "imported {} frames ({} points on {} tracks{}) from {} to {}",
                done.frames,
                done.points,
                done.tracks,
                if done.unlinked_frames > 0 {
                    format!("; {} frames without ptv_is, their points unlinked", done.unlinked_frames)
                } else {
                    String::new()
                },
                results.display(),
                out.display()
            );
            Ok(())
        }
        Command::Convert { input, from, to, out, image_size } => {
            let format = |name: &str| {
                primas_calib::formats::CameraFormat::from_name(name).with_context(|| {
                    format!(
                        "{name:?} is not a camera file format (one of {})",
                        primas_calib::formats::CameraFormat::ALL
                            .map(primas_calib::formats::CameraFormat::name)
                            .join(", ")
                    )
                })
            };
            let from = from.as_deref().map(format).transpose()?;
            let to = format(&to)?;
            let image_sizes = image_size
                .iter()
                .map(|s| {
                    s.split_once(['x', 'X'])
                        .and_then(|(w, h)| Some((w.trim().parse::<u32>().ok()?, h.trim().parse::<u32>().ok()?)))
                        .with_context(|| format!("--image-size {s:?}: expected WIDTHxHEIGHT, e.g. 1920x1080"))
                })
                .collect::<Result<Vec<_>>>()?;
            let options = primas_calib::formats::ImportOptions { image_sizes };
            let imported = primas_calib::formats::read_cameras_with(&input, from, &options)?;
            for note in &imported.notes {
                eprintln!("note: {note}");
            }
            for note in primas_calib::formats::write_cameras(&out, &imported.cameras, to)? {
                eprintln!("note: {note}");
            }
            println!(
                "wrote {} cameras from {} ({}) to {} ({to})",
                imported.cameras.len(),
                input.display(),
                imported.format,
                out.display()
            );
            Ok(())
        }
        Command::Info { file, json } => {
            let v = primas_host::tracks::info_file(&file)?;
            if json {
                println!("{v}");
            } else {
                print!("{}", primas_host::tracks::info_text(&v));
            }
            Ok(())
        }
    }
}

/// `calibrate` on a recording (or DLTdv/Argus points with `--interior`).
fn calibrate_recording(
    recording: &std::path::Path,
    rate: f64,
    settings: &CalibrateSettings,
) -> Result<primas_host::calibrate::Calibrated> {
    let digitized = recording.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let log = if digitized {
        let Some(cams) = &settings.interior else {
            bail!(
                "{}: digitized points need --interior (a camera file or profile with each camera's image size)",
                recording.display()
            )
        };
        primas_host::import::read_points_csv(recording, cams, rate)?
    } else {
        primas_host::log::read_log(recording)?
    };
    if let Some(t) = &log.truncated {
        eprintln!("warning: {} is truncated ({t}); using its {} whole frames", recording.display(), log.frames.len());
    }
    primas_host::calibrate::calibrate(&log, settings)
}

/// A camera file of any format primas reads, its notes on stderr.
fn load_any_cameras(path: &std::path::Path) -> Result<Vec<primas_calib::Camera>> {
    let imported = primas_calib::formats::read_cameras(path, None)?;
    for note in &imported.notes {
        eprintln!("note: {}: {note}", path.display());
    }
    Ok(imported.cameras)
}

/// `XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX` (metres, `inf` allowed) as two corners.
fn parse_volume(text: &str) -> Result<[primas_calib::Vec3; 2]> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>().with_context(|| format!("--volume: {t:?} is not a number")))
        .collect::<Result<_>>()?;
    if v.len() != 6 || v.iter().any(|x| x.is_nan()) || v[0] > v[3] || v[1] > v[4] || v[2] > v[5] {
        bail!("--volume {text}: give XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX in metres, each minimum at most its maximum");
    }
    Ok([primas_calib::Vec3::new(v[0], v[1], v[2]), primas_calib::Vec3::new(v[3], v[4], v[5])])
}
