//! The firmware pipeline at its fixed capacities on arbitrary images (8- and 16-bit), edge
//! events, thresholds, sizes and centre methods: bounded, overflow flagged, never a panic;
//! every packet it encodes decodes again.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use primas_firmware_core::{CameraPipeline, CentreMethod, Config, Connectivity, Decoder, EdgeEvent, EdgeGrey};

#[derive(Arbitrary, Debug)]
struct Grey {
    weight: u32,
    weight_x: u64,
    before: Option<u16>,
    first: u16,
    last: u16,
    after: Option<u16>,
    saturated: bool,
}

#[derive(Arbitrary, Debug)]
struct Edge {
    line: u16,
    leading: u16,
    trailing: u16,
    grey: Option<Grey>,
}

#[derive(Arbitrary, Debug)]
enum Frame {
    Eight(Vec<u8>),
    Sixteen(Vec<u16>),
    Edges(Vec<Edge>),
}

#[derive(Arbitrary, Debug)]
struct Input {
    width: u8,
    height: u8,
    threshold: u16,
    saturation: u16,
    weight_floor: u16,
    four: bool,
    method: u8,
    frames: Vec<Frame>,
}

fuzz_target!(|input: Input| {
    let (w, h) = (u16::from(input.width).max(1), u16::from(input.height).max(1));
    let config = Config {
        saturation: input.saturation,
        weight_floor: input.weight_floor,
        connectivity: if input.four { Connectivity::Four } else { Connectivity::Eight },
        ..Config::new(w, h, input.threshold)
    };
    let method = CentreMethod::from_u8(input.method % 4).unwrap_or_default();
    // Small capacities, so that overflow is reached.
    let mut pipeline = CameraPipeline::<16, 8, 8>::new(0, config, method);
    let mut out = [0u8; 512];
    for (f, frame) in input.frames.iter().take(8).enumerate() {
        let result = match frame {
            Frame::Eight(pixels) => pipeline.process_u8(pixels, f as u64, &mut out),
            Frame::Sixteen(pixels) => pipeline.process_u16(pixels, f as u64, &mut out),
            Frame::Edges(edges) => {
                let events: Vec<EdgeEvent> = edges
                    .iter()
                    .map(|e| EdgeEvent {
                        line: e.line,
                        leading: e.leading,
                        trailing: e.trailing,
                        grey: e.grey.as_ref().map(|g| EdgeGrey {
                            weight: g.weight,
                            weight_x: g.weight_x,
                            before: g.before,
                            first: g.first,
                            last: g.last,
                            after: g.after,
                            saturated: g.saturated,
                        }),
                    })
                    .collect();
                pipeline.process_edges(&events, f as u64, &mut out)
            }
        };
        if let Ok(n) = result {
            // What the box sends, the host reads.
            let mut decoder = Decoder::<1024>::default();
            let mut decoded = 0;
            for &b in &out[..n] {
                if let Some(p) = decoder.push(b) {
                    assert!(p.is_ok(), "the firmware's own packet does not decode: {p:?}");
                    decoded += 1;
                }
            }
            assert_eq!(decoded, 1);
        }
    }
});
