//! Speed of detection on footage, one core, on 1280 × 1024 8-bit frames with 30 markers
//! (the sim's renderer: radius 2–6 px, noise 2, background 10), beside the floors it is
//! judged against in the same run:
//! * detection alone ([`Detector::detect`] on a decoded frame: the firmware core's
//!   line-by-line pipeline, the ring centre), with the floor fixed, from each image, and
//!   with the automatic threshold;
//! * a PNG folder through [`open_source`] + detection against decoding the same PNGs alone;
//! * an FFV1 and an x264 (`-qp 0`) video through [`open_source`] (ffmpeg on a pipe) +
//!   detection against `ffmpeg` decoding the same file to /dev/null.
//!
//! OpenCV and optv are timed on the same kind of frames by `benchmarks/footage_vs_peers.py`;
//! `primas detect` as a whole (threads, MCAP writing) by `benchmarks/footage_speed.sh`.
//!
//! Run: `cargo bench -p primas-footage --bench footage_speed`

use std::hint::black_box;
use std::process::Command;
use std::time::Instant;

use primas_footage::grey::decode_image;
use primas_footage::{Channel, DetectOptions, Detector, GreyImage, Threshold, open_source, write_image};
use primas_sim::render::{RenderSettings, render, scattered_spots};

const W: usize = 1280;
const H: usize = 1024;
const MARKERS: usize = 30;
const FRAMES: usize = 200;

/// Best-of-5 time of `f`, seconds.
fn best_s(mut f: impl FnMut()) -> f64 {
    (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn frame(seed: u64) -> GreyImage {
    let spots = scattered_spots(W, H, MARKERS, 2.0..6.0, 1.0, seed);
    let image = render(W, H, &spots, &RenderSettings::default(), seed);
    GreyImage::from_u8(W, H, image.pixels.iter().map(|&p| p as u8).collect()).unwrap()
}

fn options(threshold: Threshold, floor: Option<u16>) -> DetectOptions {
    DetectOptions { threshold, floor, ..DetectOptions::default() }
}

/// Every frame of `source` detected; returns the markers found.
fn detect_source(spec: &str, opts: DetectOptions) -> usize {
    let mut source = open_source(spec, Channel::Luminance).unwrap();
    let mut detector = Detector::new(opts).unwrap();
    let mut found = 0;
    while let Some(f) = source.next_frame() {
        found += detector.detect(&f.unwrap().image).unwrap().markers.len();
    }
    found
}

fn ffmpeg(args: &[&str]) -> bool {
    Command::new("ffmpeg").args(["-v", "error", "-y"]).args(args).status().is_ok_and(|s| s.success())
}

fn main() {
    let frames: Vec<GreyImage> = (0..FRAMES as u64).map(frame).collect();
    let fixed = options(Threshold::Fixed(60), Some(25));
    println!("footage_speed: {W} x {H} 8-bit, {MARKERS} markers, {FRAMES} frames, one core");

    // Detection alone.
    for (label, opts) in [
        ("threshold 60, floor 25", fixed),
        ("threshold 60, floor from each image", options(Threshold::Fixed(60), None)),
        ("auto threshold and floor", DetectOptions::default()),
    ] {
        let mut detector = Detector::new(opts).unwrap();
        let mut found = 0;
        let t = best_s(|| {
            found = frames.iter().map(|f| detector.detect(black_box(f)).unwrap().markers.len()).sum::<usize>();
        });
        println!(
            "detection alone, {label:<36} {:7.3} ms/frame = {:6.0} frames/s ({} of {} markers)",
            t * 1e3 / FRAMES as f64,
            FRAMES as f64 / t,
            found,
            MARKERS * FRAMES
        );
    }

    // PNG: open_source + detection against decoding alone.
    let dir = std::env::temp_dir().join(format!("primas-footage-bench-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("png")).unwrap();
    for (k, f) in frames.iter().enumerate() {
        write_image(&dir.join(format!("png/frame{k:06}.png")), f).unwrap();
    }
    let files: Vec<Vec<u8>> =
        (0..FRAMES).map(|k| std::fs::read(dir.join(format!("png/frame{k:06}.png"))).unwrap()).collect();
    let decode_alone = best_s(|| {
        for bytes in &files {
            black_box(decode_image(bytes, Channel::Luminance).unwrap());
        }
    });
    let read_alone = best_s(|| {
        for k in 0..FRAMES {
            let bytes = std::fs::read(dir.join(format!("png/frame{k:06}.png"))).unwrap();
            black_box(decode_image(&bytes, Channel::Luminance).unwrap());
        }
    });
    let png_spec = dir.join("png").display().to_string();
    let png_detect = best_s(|| {
        black_box(detect_source(&png_spec, fixed));
    });
    println!(
        "PNG folder: decoding alone {:.2} ms/frame (with reading the files {:.2}); open_source + detection {:.2} ms/frame = {:.3}x decoding",
        decode_alone * 1e3 / FRAMES as f64,
        read_alone * 1e3 / FRAMES as f64,
        png_detect * 1e3 / FRAMES as f64,
        png_detect / read_alone
    );

    // Video through ffmpeg on a pipe against ffmpeg to /dev/null.
    let pattern = dir.join("png/frame%06d.png").display().to_string();
    for (label, codec) in [("FFV1", &["-c:v", "ffv1"][..]), ("x264 -qp 0", &["-c:v", "libx264", "-qp", "0"][..])] {
        let video = dir.join(format!("video-{}.mkv", codec[1]));
        let video_s = video.display().to_string();
        let mut args = vec!["-framerate", "100", "-i", &pattern];
        args.extend_from_slice(codec);
        args.extend(["-pix_fmt", "gray", &video_s]);
        if codec[1] == "libx264" {
            // x264 has no grey format; its lossless 4:2:0 keeps the luma exactly.
            let n = args.len();
            args[n - 2] = "yuv420p";
        }
        if !ffmpeg(&args) {
            println!("{label}: skipped (ffmpeg missing or without this encoder)");
            continue;
        }
        let null = best_s(|| {
            assert!(ffmpeg(&["-i", &video_s, "-f", "rawvideo", "-pix_fmt", "gray", "/dev/null"]));
        });
        let ours = best_s(|| {
            black_box(detect_source(&video_s, fixed));
        });
        println!(
            "{label} video: ffmpeg to /dev/null {:.2} ms/frame; open_source + detection {:.2} ms/frame = {:.3}x ffmpeg",
            null * 1e3 / FRAMES as f64,
            ours * 1e3 / FRAMES as f64,
            ours / null
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
