//! Processes a frame `N` times with the firmware path, for instruction counting with
//! `valgrind --tool=callgrind` (see `benchmarks/host-instructions`).
//!
//! Usage: `process_frames primas|ring|dark|modern N` (`ring`: the PRIMAS frame with the ring
//! centre's sums, lines pushed with the line above).

use std::hint::black_box;

use primas_firmware_core::pipeline::CountingSink;
use primas_firmware_core::{Config, FrameProcessor};

fn main() {
    let mut args = std::env::args().skip(1);
    let kind = args.next().unwrap_or_else(|| "primas".into());
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let (w, h, count, radius, aspect) = match kind.as_str() {
        "modern" => (2048, 1088, 200, 2.0..8.0, 1.0),
        _ => (604, 288, 30, 1.5..6.0, primas_sim::rig::PRIMAS_PIXEL_ASPECT),
    };
    let frame = if kind == "dark" {
        vec![10u8; w * h]
    } else {
        let spots = primas_sim::scattered_spots(w, h, count, radius, aspect, 1);
        primas_sim::render(w, h, &spots, &primas_sim::RenderSettings::default(), 1).to_u8()
    };
    let ring = kind == "ring";
    let mut config = Config::new(w as u16, h as u16, 60);
    if ring {
        config.weight_floor = primas_firmware_core::blob::ring_weight_floor(10, 2, 60);
    }
    let mut processor = Box::new(FrameProcessor::<1024, 1024>::new(config));
    let mut found = 0;
    for _ in 0..n {
        let mut sink = CountingSink::default();
        let mut above: &[u8] = &[];
        for line in black_box(&frame).chunks(w) {
            if ring {
                processor.push_line_u8_after(line, above, &mut sink);
            } else {
                processor.push_line_u8(line, &mut sink);
            }
            above = line;
        }
        processor.finish_frame(&mut sink);
        found = sink.0;
    }
    println!("{kind}: {w}x{h}, {found} markers, {n} frames");
}
