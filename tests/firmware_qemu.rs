//! The firmware really runs on its targets: the UART output of the Cortex-M7 and RV32IMC
//! builds under QEMU (written by `scripts/firmware-qemu`) and of the RV32IMC build on the
//! PicoRV32 and VexRiscv soft-cores' RTL under Verilator (`scripts/softcore`) equals the host build's bytes
//! for the same frame, and the instruction or cycle counts are within the budget.

use primas_firmware_core::blob::ring_weight_floor;
use primas_firmware_core::scan::scan_line_u8;
use primas_firmware_core::wire::{StreamDescription, encode_description};
use primas_firmware_core::{CameraPipeline, CentreMethod, Config, EdgeEvent, Run, RunSink};

/// The packets the firmware sends, computed by the host build of the same code: the stream
/// description, the frame's packet, and its runs' packets as edge events with grey values and
/// from a plain comparator.
struct HostPackets {
    description: Vec<u8>,
    frame: Vec<u8>,
    edge: Vec<u8>,
    edge_binary: Vec<u8>,
}

/// The bytes the firmware sends after the frame from pixels (the QEMU and soft-core images).
fn host_bytes() -> Vec<u8> {
    let p = host_packets();
    [p.description, p.frame, p.edge, p.edge_binary].concat()
}

fn host_packets() -> HostPackets {
    let frame =
        std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../fixtures/frames/primas-604x288-30.gray")).unwrap();
    // The same configuration as crates/firmware-qemu/src/main.rs.
    let config = Config { weight_floor: ring_weight_floor(10, 2, 60), ..Config::new(604, 288, 60) };
    let mut pipeline = CameraPipeline::<128, 64, 64>::new(0, config, CentreMethod::Ring);
    let mut buf = [0u8; 1024];
    let mut d = StreamDescription { rate_millihz: 100_000, camera_count: 1, ..StreamDescription::default() };
    d.cameras[0] = pipeline.description();
    let n = encode_description(&d, &mut buf).unwrap();
    let description = buf[..n].to_vec();
    let n = pipeline.process_u8(&frame, 0, &mut buf).unwrap();
    let frame_packet = buf[..n].to_vec();
    assert_eq!(pipeline.markers().len(), 30, "the frame holds 30 markers");
    // The frame's runs as edge events with grey values, then from a plain comparator.
    let mut events = Vec::new();
    for (y, line) in frame.chunks(604).enumerate() {
        let mut recorder = EventRecorder { events: &mut events, line: y as u16, pixels: line };
        scan_line_u8(line, 60, 255, &mut recorder);
    }
    let [edge, edge_binary] = [true, false].map(|grey| {
        let events: Vec<EdgeEvent> =
            events.iter().map(|e| EdgeEvent { grey: if grey { e.grey } else { None }, ..*e }).collect();
        let method = if grey { CentreMethod::Edge } else { CentreMethod::Binary };
        let mut pipeline = CameraPipeline::<128, 64, 64>::new(0, config, method);
        let n = pipeline.process_edges(&events, 0, &mut buf).unwrap();
        assert_eq!(pipeline.markers().len(), 30, "the events hold 30 markers");
        buf[..n].to_vec()
    });
    HostPackets { description, frame: frame_packet, edge, edge_binary }
}

struct EventRecorder<'a> {
    events: &'a mut Vec<EdgeEvent>,
    line: u16,
    pixels: &'a [u8],
}

impl RunSink for EventRecorder<'_> {
    fn push_run(&mut self, run: Run) -> bool {
        self.events.push(EdgeEvent::with_grey(self.line, &run, self.pixels));
        true
    }
}

fn counts(line: &str) -> std::collections::BTreeMap<String, f64> {
    line.split_whitespace()
        .skip(1)
        .filter_map(|kv| kv.split_once('='))
        .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
        .collect()
}

/// The cost per run, per line and per marker from the four bar counts (30 × 4, 30 × 20,
/// 10 × 4 and 10 × 20 markers × lines): `I = d + b·M + a·M·L + c·L`.
fn bar_costs(line: &str) -> Option<(f64, f64, f64)> {
    let bars = line.split_whitespace().find_map(|kv| kv.strip_prefix("bars="))?;
    let i: Vec<f64> = bars.split(',').map(|v| v.parse().ok()).collect::<Option<_>>()?;
    let [i30_4, i30_20, i10_4, i10_20] = i[..] else { return None };
    let run = ((i30_20 - i30_4) - (i10_20 - i10_4)) / (20.0 * 16.0);
    let per_line = ((i10_20 - i10_4) - 10.0 * 16.0 * run) / 16.0;
    let marker = ((i30_4 - i10_4) - 20.0 * 4.0 * run) / 20.0;
    Some((run, per_line, marker))
}

#[test]
fn qemu_firmware_sends_the_host_bytes_within_budget() {
    let expected = host_bytes();
    let mut ran = 0;
    // QEMU counts instructions; the soft-cores (scripts/softcore) count their RTL's cycles.
    for (var, name, unit, budget_per_pixel) in [
        ("PRIMAS_FIRMWARE_UART_ARM", "Cortex-M7", "instructions", 3.0),
        ("PRIMAS_FIRMWARE_UART_RISCV", "RV32IMC", "instructions", 3.5),
        ("PRIMAS_FIRMWARE_UART_PICORV32", "PicoRV32", "cycles", 16.0),
        ("PRIMAS_FIRMWARE_UART_PICORV32_FAST", "PicoRV32, barrel shifter and fast multiplier", "cycles", 16.0),
        ("PRIMAS_FIRMWARE_UART_VEXRISCV", "VexRiscv (IMAC, 4 KiB caches)", "cycles", 6.0),
    ] {
        let Some(path) = std::env::var_os(var) else {
            eprintln!("SKIPPED {name}: {var} is not set (run scripts/firmware-qemu or scripts/softcore)");
            continue;
        };
        let uart = std::fs::read(&path).unwrap();
        let text_at = uart.windows(7).position(|w| w == b"\nICOUNT").expect("the firmware printed its counts");
        assert_eq!(&uart[..text_at], &expected[..], "{name}: UART bytes equal the host build's");
        let line = String::from_utf8_lossy(&uart[text_at + 1..]).trim().to_string();
        let c = counts(&line);
        let per_pixel = c["frame"] / c["pixels"];
        let dark = c["dark"] / c["pixels"];
        let per_run = c["edge"] / c["events"];
        let per_binary_run = c["edge_binary"] / c["events"];
        println!(
            "{name}: PRIMAS frame {per_pixel:.2} {unit}/pixel, dark frame {dark:.2}, edge events {per_run:.0} {unit} per run with grey values, {per_binary_run:.0} without (events to packet) [{line}]"
        );
        if let Some((run, line_cost, marker)) = bar_costs(&line) {
            println!(
                "{name}: comparator events of bars: {run:.1} {unit} per run, {line_cost:.1} per line, {marker:.1} per marker (encoding included)"
            );
        }
        if unit == "cycles" {
            // At 100 MHz, against the PRIMAS camera's 10 ms frame (604 × 288 at 100 Hz, 30 markers).
            let ms = |cycles: f64| cycles / 100e3;
            println!(
                "{name} at 100 MHz: the frame from pixels {:.1} ms, from edge events with grey values {:.2} ms ({:.1} cameras at 100 Hz a core), from a comparator's events {:.2} ms ({:.1} cameras)",
                ms(c["frame"]),
                ms(c["edge"]),
                10.0 / ms(c["edge"]),
                ms(c["edge_binary"]),
                10.0 / ms(c["edge_binary"])
            );
        }
        assert!(
            per_pixel <= budget_per_pixel && dark <= budget_per_pixel,
            "{name} exceeds {budget_per_pixel} {unit}/pixel"
        );
        ran += 1;
    }
    if std::env::var_os("PRIMAS_FIRMWARE_UART_ARM").is_some() {
        assert_eq!(ran, 2);
    }
}

/// The box co-simulated (`scripts/softcore`): the frame's grey lines played into the edge
/// encoder's RTL, its FIFO read by the firmware on PicoRV32's RTL. The UART carries the stream
/// description and the two packets of the frame's edge events, equal to the host build's; no
/// event was dropped or lost.
#[test]
fn cosimulated_encoder_and_core_send_the_host_packets() {
    let Some(path) = std::env::var_os("PRIMAS_FIRMWARE_UART_COSIM") else {
        eprintln!("SKIPPED the co-simulation: PRIMAS_FIRMWARE_UART_COSIM is not set (run scripts/softcore)");
        return;
    };
    let p = host_packets();
    let uart = std::fs::read(&path).unwrap();
    let text_at = uart.windows(6).position(|w| w == b"\nCOSIM").expect("the firmware printed its counts");
    assert_eq!(
        &uart[..text_at],
        &[p.description, p.edge, p.edge_binary].concat()[..],
        "UART bytes equal the host build's"
    );
    let line = String::from_utf8_lossy(&uart[text_at + 1..]).trim().to_string();
    let c = counts(&line);
    assert_eq!((c["events"], c["dropped"], c["lost"]), (162.0, 0.0, 0.0), "{line}");
    println!(
        "co-simulation: 162 events from the encoder's FIFO while the frame's lines arrived ({:.0} cycles), then {:.0} cycles to the grey edge packet and {:.0} to the comparator's [{line}]",
        c["wait"], c["edge"], c["edge_binary"]
    );
}
