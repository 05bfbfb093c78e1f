//! Speed of the whole firmware path (threshold, runs, merging, centres) on one core, in ns
//! per pixel, beside the floors of the same frame: counting bright pixels and memcpy.
//! OpenCV is timed on the same frames by `benchmarks/detect_vs_opencv.py`.
//!
//! Run: `cargo bench -p primas-firmware-core --bench pipeline_speed`

use std::hint::black_box;
use std::time::Instant;

use primas_firmware_core::blob::ring_weight_floor;
use primas_firmware_core::pipeline::CountingSink;
use primas_firmware_core::{Config, FrameProcessor};
use primas_sim::render::{RenderSettings, render, scattered_spots};

/// Best-of-7 time of `f` per call, in ns, with enough repetitions for ≥ 20 ms a batch.
fn best_ns(mut f: impl FnMut()) -> f64 {
    let mut reps = 1;
    loop {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        if t.elapsed().as_millis() >= 20 {
            break;
        }
        reps *= 2;
    }
    (0..7)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_nanos() as f64 / reps as f64
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let frames = [
        ("PRIMAS 604x288, 30 markers", 604usize, 288usize, 30usize, 1.5..6.0, primas_sim::rig::PRIMAS_PIXEL_ASPECT),
        ("modern 2048x1088, 200 markers", 2048, 1088, 200, 2.0..8.0, 1.0),
    ];
    println!(
        "{:<32} {:>10} {:>10} {:>10} {:>10} {:>10} {:>12}",
        "frame", "pipeline", "with ring", "count>=t", "memcpy", "dark", "pipe/count"
    );
    for (name, w, h, n, radius, aspect) in frames {
        let spots = scattered_spots(w, h, n, radius, aspect, 1);
        let frame = render(w, h, &spots, &RenderSettings::default(), 1).to_u8();
        let dark = vec![10u8; w * h];
        let threshold = 60u8;
        let config = Config::new(w as u16, h as u16, u16::from(threshold));
        let mut processor = Box::new(FrameProcessor::<1024, 1024>::new(config));
        let mut run = |img: &[u8]| {
            let mut sink = CountingSink::default();
            for line in img.chunks(w) {
                processor.push_line_u8(line, &mut sink);
            }
            processor.finish_frame(&mut sink);
            black_box(sink.0)
        };
        assert_eq!(run(&frame), spots.len(), "{name}: every marker found");
        let pixels = (w * h) as f64;
        let pipeline = best_ns(|| {
            black_box(run(black_box(&frame)));
        }) / pixels;
        // The same with the ring centre's sums (the line above passed along).
        let ring_config = Config { weight_floor: ring_weight_floor(10, 2, u16::from(threshold)), ..config };
        let mut ring_processor = Box::new(FrameProcessor::<1024, 1024>::new(ring_config));
        let with_ring = best_ns(|| {
            let mut sink = CountingSink::default();
            let mut above: &[u8] = &[];
            for line in black_box(&frame).chunks(w) {
                ring_processor.push_line_u8_after(line, above, &mut sink);
                above = line;
            }
            ring_processor.finish_frame(&mut sink);
            black_box(sink.0);
        }) / pixels;
        let dark_ns = best_ns(|| {
            black_box(run(black_box(&dark)));
        }) / pixels;
        let count = best_ns(|| {
            // Vectorised: u8 lane sums over chunks of 255 pixels.
            let n: usize = black_box(&frame)
                .chunks(255)
                .map(|c| usize::from(c.iter().map(|&p| u8::from(p >= threshold)).sum::<u8>()))
                .sum();
            black_box(n);
        }) / pixels;
        let mut copy = vec![0u8; w * h];
        let memcpy = best_ns(|| {
            copy.copy_from_slice(black_box(&frame));
            black_box(&copy);
        }) / pixels;
        println!(
            "{name:<32} {pipeline:>7.4} ns {with_ring:>7.4} ns {count:>7.4} ns {memcpy:>7.4} ns {dark_ns:>7.4} ns {:>11.2}x",
            pipeline / count
        );
    }
}
