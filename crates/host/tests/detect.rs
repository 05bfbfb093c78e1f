//! `primas detect` as a user runs it: the sim's frames as PNG and 16-bit TIFF sequences and
//! as lossless video give the virtual box's very centres; every bad-input case is a clear
//! message, never a panic.

use std::path::Path;
use std::process::{Command, Output};

use primas_host::log::{CentresFrame, read_log};

fn primas() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_primas"));
    c.env("RUST_BACKTRACE", "0");
    c
}

#[path = "support/scratch.rs"]
mod scratch;

fn dir(name: &str) -> scratch::Scratch {
    scratch::Scratch::new(&format!("primas-detect-{}-{name}", std::process::id()))
}

fn run(args: &[&str]) -> Output {
    let out = primas().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "primas {args:?} panicked: {stderr}");
    out
}

fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(out.status.success(), "primas {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails(args: &[&str]) -> String {
    let out = run(args);
    assert!(!out.status.success(), "primas {args:?} should have failed");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn has_ffmpeg() -> bool {
    let found = Command::new("ffmpeg").arg("-version").output().is_ok_and(|o| o.status.success());
    if !found {
        eprintln!("skipped the video part: ffmpeg is not installed (apt-get install ffmpeg)");
    }
    found
}

/// Each camera's `dir/img/cam<c>/frame*.EXT` encoded by ffmpeg as lossless FFV1 video in
/// `pix_fmt`: `dir/cam<c>.mkv`, one SOURCE per camera.
fn ffv1_videos(dir: &Path, ext: &str, pix_fmt: &str) -> Vec<String> {
    (0..CAMS)
        .map(|c| {
            let v = dir.join(format!("cam{c}.mkv"));
            let st = Command::new("ffmpeg")
                .args(["-v", "error", "-y", "-framerate", "100", "-i"])
                .arg(dir.join(format!("img/cam{c}/frame%06d.{ext}")))
                .args(["-c:v", "ffv1", "-pix_fmt", pix_fmt])
                .arg(&v)
                .status()
                .unwrap();
            assert!(st.success());
            s(&v).to_string()
        })
        .collect()
}

/// One camera's centres of a frame: x, y, area, flags.
type CameraMarkers = Option<Vec<(f64, f64, u16, u8)>>;

/// The centres of every frame, camera by camera (order as stored).
fn centres(frames: &[CentresFrame]) -> Vec<Vec<CameraMarkers>> {
    frames
        .iter()
        .map(|f| {
            f.cameras
                .iter()
                .map(|c| c.as_ref().map(|c| c.markers.iter().map(|m| (m.0, m.1, m.2, m.3)).collect()))
                .collect()
        })
        .collect()
}

const CAMS: usize = 3;
const FRAMES: &str = "30";

/// The sim's wand as the box's stream recorded, and as image sequences of the same frames.
fn sim(d: &Path, format: &str) -> (Vec<CentresFrame>, u16) {
    let common = ["simulate", "--scene", "wand", "--cameras", "3", "--frames", FRAMES, "--seed", "5"];
    let images = d.join("img");
    let said =
        ok(&[&common[..], &["--images", s(&images), "--image-format", format, "--truth", s(&d.join("t1"))]].concat());
    let floor: u16 = said.split("ring floor ").nth(1).and_then(|r| r.split(',').next()).unwrap().parse().unwrap();
    let bin = d.join("wand.bin");
    ok(&[&common[..], &["--out", s(&bin), "--truth", s(&d.join("t2"))]].concat());
    let rec = d.join("box.mcap");
    ok(&["record", "--input", s(&bin), "--out", s(&rec), "--no-annotations"]);
    (read_log(&rec).unwrap().frames, floor)
}

fn detect_args<'a>(sources: &'a [String], out: &'a str, threshold: &'a str, floor: &'a str) -> Vec<&'a str> {
    let mut a = vec![
        "detect",
        "--out",
        out,
        "--threshold",
        threshold,
        "--floor",
        floor,
        "--wire-precision",
        "--no-annotations",
    ];
    for src in sources {
        a.extend(["--camera", src.as_str()]);
    }
    a
}

#[test]
fn png_tiff16_and_video_footage_give_the_box_centres() {
    let d = dir("same");
    let (boxed, floor) = sim(&d, "png");
    assert_eq!(boxed.len(), 30);
    let floor_s = floor.to_string();
    let folders: Vec<String> = (0..CAMS).map(|c| s(&d.join(format!("img/cam{c}"))).to_string()).collect();
    let out = d.join("png.mcap");
    let said = ok(&detect_args(&folders, s(&out), "60", &floor_s));
    assert!(said.contains("detected 30 frames from 3 cameras"), "{said}");
    let png = read_log(&out).unwrap();
    assert_eq!(centres(&png.frames), centres(&boxed), "PNG footage gives the box's centres bit for bit");
    // Every other command takes the recording as it takes the box's.
    let info = ok(&["info", s(&out)]);
    assert!(info.contains("604x288 px, threshold 60, ring centres") && info.contains("precision \"wire\""), "{info}");

    // A glob, and full precision: the same markers, centres within the wire's rounding.
    let glob = format!("{}/img/cam0/frame*.png", s(&d));
    let sources = vec![glob, folders[1].clone(), folders[2].clone()];
    let full = d.join("full.mcap");
    let mut args = detect_args(&sources, s(&full), "60", &floor_s);
    args.retain(|a| *a != "--wire-precision");
    ok(&args);
    let full = read_log(&full).unwrap();
    for (a, b) in centres(&full.frames).iter().flatten().zip(centres(&boxed).iter().flatten()) {
        let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
        assert_eq!(a.len(), b.len());
        for (p, q) in a.iter().zip(b) {
            assert!((p.0 - q.0).abs() <= 0.5 / 54.0 + 1e-9 && (p.1 - q.1).abs() <= 0.5 / 113.0 + 1e-9, "{p:?} {q:?}");
        }
    }

    // 16-bit TIFF of the same frames (grey × 257, threshold and floor × 257): the same centres.
    let d16 = dir("same16");
    let (_, _) = sim(&d16, "tiff16");
    let folders16: Vec<String> = (0..CAMS).map(|c| s(&d16.join(format!("img/cam{c}"))).to_string()).collect();
    let out16 = d16.join("tiff.mcap");
    ok(&detect_args(&folders16, s(&out16), &(60 * 257).to_string(), &(u32::from(floor) * 257).to_string()));
    assert_eq!(
        centres(&read_log(&out16).unwrap().frames),
        centres(&boxed),
        "16-bit TIFF footage gives the box's centres"
    );

    if !has_ffmpeg() {
        return;
    }
    // Lossless video (FFV1), decoded by ffmpeg: the same centres again.
    let videos = ffv1_videos(&d, "png", "gray");
    let outv = d.join("video.mcap");
    let said = ok(&detect_args(&videos, s(&outv), "60", &floor_s));
    assert!(said.contains("detected 30 frames"), "{said}");
    let video = read_log(&outv).unwrap();
    assert_eq!(centres(&video.frames), centres(&boxed), "FFV1 video gives the box's centres");
    assert_eq!(video.stream.as_ref().map(|s| s.rate_hz), Some(100.0), "the rate is the video's");

    // 16-bit video (FFV1 gray16le of the TIFF frames): read as 16-bit, the same centres.
    let videos16 = ffv1_videos(&d16, "tif", "gray16le");
    let outv16 = d16.join("video16.mcap");
    ok(&detect_args(&videos16, s(&outv16), &(60 * 257).to_string(), &(u32::from(floor) * 257).to_string()));
    assert_eq!(
        centres(&read_log(&outv16).unwrap().frames),
        centres(&boxed),
        "16-bit video is read as 16-bit and gives the box's centres"
    );

    // A late camera: --offset 1:2 puts its frame k at the recording's k + 2.
    let outo = d.join("offset.mcap");
    let mut args = detect_args(&videos, s(&outo), "60", &floor_s);
    args.extend(["--offset", "1:2"]);
    let said = ok(&args);
    let off = read_log(&outo).unwrap();
    assert_eq!(off.frames.len(), 30, "{said}");
    assert!(off.frames[0].cameras[1].is_none() && off.frames[1].cameras[1].is_none());
    assert_eq!(off.frames[2].cameras[1], boxed[0].cameras[1]);
    assert_eq!(off.frames[29].cameras[1], boxed[27].cameras[1]);
}

#[test]
fn bad_footage_is_named_never_a_panic() {
    let d = dir("bad");
    let images = d.join("img");
    ok(&[
        "simulate",
        "--scene",
        "wand",
        "--cameras",
        "2",
        "--frames",
        "6",
        "--images",
        s(&images),
        "--truth",
        s(&d.join("t")),
    ]);
    let cam0 = s(&images.join("cam0")).to_string();
    let out = d.join("o.mcap");
    let o = s(&out);

    let e = fails(&["detect", "--camera", s(&d.join("nope")), "--out", o]);
    assert!(e.contains("camera 0") && e.contains("no such file"), "{e}");
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), "not an image").unwrap();
    let e = fails(&["detect", "--camera", &cam0, "--camera", s(&empty), "--out", o]);
    assert!(e.contains("camera 1") && e.contains("holds no images"), "{e}");
    let e = fails(&["detect", "--camera", &format!("{}/*.jpg", s(&d)), "--out", o]);
    assert!(e.contains("matches no file"), "{e}");
    let e = fails(&["detect", "--camera", &cam0, "--threshold", "300", "--out", o]);
    assert!(e.contains("threshold 300 is above 255"), "{e}");
    let e = fails(&["detect", "--camera", &cam0, "--camera", &cam0, "--threshold", "1,2,3", "--out", o]);
    assert!(e.contains("3 values for 2 cameras"), "{e}");
    let e = fails(&["detect", "--camera", &cam0, "--offset", "4:1", "--out", o]);
    assert!(e.contains("no camera 4"), "{e}");
    let e = fails(&["detect", "--camera", &cam0, "--roi", "0,0,5000,10", "--out", o]);
    assert!(e.contains("leaves the 604 x 288 image"), "{e}");
    let e = fails(&["detect", "--camera", &cam0, "--mask", s(&empty.join("notes.txt")), "--out", o]);
    assert!(e.contains("--mask") && e.contains("notes.txt"), "{e}");

    // A corrupt frame in the middle: named with camera, file and frame; the file stays valid.
    let bad = d.join("badseq");
    std::fs::create_dir_all(&bad).unwrap();
    for f in 0..6 {
        let name = format!("frame{f:06}.png");
        std::fs::copy(images.join("cam0").join(&name), bad.join(&name)).unwrap();
    }
    let third = bad.join("frame000003.png");
    let mut bytes = std::fs::read(&third).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&third, bytes).unwrap();
    let e = fails(&["detect", "--camera", s(&bad), "--threshold", "60", "--out", o]);
    assert!(e.contains("camera 0") && e.contains("frame000003.png") && e.contains("frame 3"), "{e}");
    assert!(e.contains("holds the 3 frames before it"), "{e}");
    assert_eq!(read_log(&out).unwrap().frames.len(), 3, "the frames before the bad one are kept");
    // --skip-bad: stored as missing and counted.
    let said = ok(&["detect", "--camera", s(&bad), "--threshold", "60", "--skip-bad", "--out", o]);
    assert!(said.contains("1 bad"), "{said}");
    let log = read_log(&out).unwrap();
    assert_eq!(log.frames.len(), 6);
    assert!(log.frames[3].cameras[0].is_none() && log.frames[4].cameras[0].is_some());

    // A size change mid-sequence is a bad frame too.
    let odd = primas_footage::GreyImage::from_u8(100, 50, vec![0; 5000]).unwrap();
    primas_footage::write_image(&bad.join("frame000003.png"), &odd).unwrap();
    let e = fails(&["detect", "--camera", s(&bad), "--threshold", "60", "--out", o]);
    assert!(e.contains("100 x 50, the sequence's first 604 x 288"), "{e}");

    // Cameras of different lengths: the shortest wins, with a note saying what was cut.
    std::fs::remove_file(bad.join("frame000003.png")).unwrap();
    let said = ok(&["detect", "--camera", &cam0, "--camera", s(&bad), "--threshold", "60", "--out", o]);
    assert!(said.contains("camera 0: its last 1 frames were cut"), "{said}");
    assert_eq!(read_log(&out).unwrap().frames.len(), 5);

    // 16-bit images with an 8-bit threshold.
    let deep = d.join("deep");
    ok(&[
        "simulate",
        "--scene",
        "wand",
        "--cameras",
        "2",
        "--frames",
        "2",
        "--images",
        s(&deep),
        "--image-format",
        "tiff16",
        "--truth",
        s(&d.join("t4")),
    ]);
    let e = fails(&["detect", "--camera", s(&deep.join("cam0")), "--threshold", "60", "--out", o]);
    assert!(e.contains("8-bit threshold on 16-bit images"), "{e}");
    let said = ok(&["detect", "--camera", s(&deep.join("cam0")), "--threshold", "auto", "--out", o]);
    assert!(said.contains("16 bit"), "{said}");

    if has_ffmpeg() {
        // Not an image, not a video.
        let junk = d.join("junk.mkv");
        std::fs::write(&junk, b"definitely not a video").unwrap();
        let e = fails(&["detect", "--camera", s(&junk), "--out", o]);
        assert!(e.contains("junk.mkv") && e.contains("cannot read it as a video"), "{e}");
    }
}
