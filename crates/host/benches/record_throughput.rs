//! `record` over a pseudo-terminal at the highest rate the pty allows: 6 cameras × 30
//! markers, 60,000 frames (10 minutes of PRIMAS at 100 Hz), against the pty's own raw
//! throughput measured in the same run (a reader that only counts bytes).
//!
//! `cargo bench -p primas-host --bench record_throughput [-- FRAMES]`

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use primas_firmware_core::wire::{self, CameraDescription, CentreMethod, FrameHeader, StreamDescription, WireMarker};
use primas_host::record::{RecordOptions, record_port};
use serialport::SerialPort;

const CAMERAS: usize = 6;
const MARKERS: usize = 30;

/// The box's byte stream: a description, then `frames` frames of 6 packets of 30 markers
/// moving across the image.
fn stream(frames: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(frames * CAMERAS * 210 + 512);
    let d = StreamDescription::uniform(100_000, CameraDescription::new(604, 288, 60, CentreMethod::Grey, 8), CAMERAS);
    let mut buf = [0u8; wire::MAX_PACKET_BYTES];
    let n = wire::encode_description(&d, &mut buf).unwrap();
    out.extend_from_slice(&buf[..n]);
    for f in 0..frames {
        for c in 0..CAMERAS {
            let header = FrameHeader { camera: c as u8, status: 0, frame: f as u32, timestamp_us: f as u64 * 10_000 };
            let markers = (0..MARKERS).map(|m| WireMarker {
                x: ((m * 1000 + f * 7 + c * 13) % 32000) as u16,
                y: ((m * 900 + f * 3) % 32000) as u16,
                area: 20 + (m % 7) as u16,
                flags: 0,
            });
            let n = wire::encode_frame(&header, markers.collect::<Vec<_>>(), &mut buf).unwrap();
            out.extend_from_slice(&buf[..n]);
        }
    }
    out
}

/// A pty whose master side writes `bytes` as fast as the reader takes them, starting when
/// the host's first command arrives. Returns the slave path and the writer thread.
fn serve(bytes: std::sync::Arc<Vec<u8>>) -> (String, std::thread::JoinHandle<()>) {
    let (mut master, slave) = serialport::TTYPort::pair().expect("a pty");
    let path = slave.name().unwrap();
    let thread = std::thread::spawn(move || {
        let _keep_open = slave;
        master.set_timeout(Duration::from_secs(30)).unwrap();
        let mut first = [0u8; 1];
        let _ = master.read(&mut first); // the host's first command byte
        for piece in bytes.chunks(4096) {
            if master.write_all(piece).is_err() {
                return;
            }
        }
        let _ = master.flush();
        std::thread::sleep(Duration::from_millis(500));
    });
    (path, thread)
}

fn main() {
    let frames: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(60_000);
    let bytes = std::sync::Arc::new(stream(frames));
    println!(
        "record over a pty: {frames} frames x {CAMERAS} cameras x {MARKERS} markers = {:.1} MB on the link",
        bytes.len() as f64 / 1e6
    );

    // The peer: the pty's raw throughput to a reader that only counts bytes.
    let (path, writer) = serve(bytes.clone());
    let mut port = serialport::new(&path, 2_000_000).timeout(Duration::from_millis(200)).open().unwrap();
    port.write_all(&[0]).unwrap();
    let t = Instant::now();
    let (mut got, mut buf) = (0usize, vec![0u8; 1 << 16]);
    while got < bytes.len() {
        match port.read(&mut buf) {
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => break,
            Err(e) => panic!("{e}"),
        }
    }
    let raw_s = t.elapsed().as_secs_f64();
    writer.join().unwrap();
    let raw_fps = frames as f64 * got as f64 / bytes.len() as f64 / raw_s;

    // record: decode, assemble, write the MCAP log (with the Foxglove annotations).
    let out = std::env::temp_dir().join("primas-record-bench.mcap");
    let (path, writer) = serve(bytes.clone());
    let options = RecordOptions { frames: Some(frames as u64), annotations: true, ..RecordOptions::default() };
    let summary = record_port(&path, 2_000_000, &out, &options).unwrap();
    writer.join().unwrap();
    let s = summary.status;
    let fps = s.frames as f64 / summary.seconds;
    let size = std::fs::metadata(&out).map_or(0, |m| m.len());
    println!("  pty raw (count bytes only): {raw_fps:>8.0} frames/s ({:.1} MB/s)", got as f64 / raw_s / 1e6);
    println!(
        "  primas record:              {fps:>8.0} frames/s = {:.2} of the raw pty, {:.0}x the 100 Hz PRIMAS needs",
        fps / raw_fps,
        fps / 100.0
    );
    println!(
        "  stored {} frames, {} camera packets; missing {}, rejected {}, late {}; log {:.1} MB ({:.0} bytes/frame)",
        s.frames,
        s.packets,
        s.missing_packets,
        s.rejected_fragments,
        s.late_packets,
        size as f64 / 1e6,
        size as f64 / s.frames.max(1) as f64
    );
    let lost = frames as u64 * CAMERAS as u64 - s.packets;
    println!("  loss: {lost} camera packets of {}", frames * CAMERAS);
    let _ = std::fs::remove_file(out);
}
