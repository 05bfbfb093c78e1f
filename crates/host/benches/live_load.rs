//! `record --live` under load on loopback: 6 cameras × 30 markers at 100 Hz (and as fast as
//! the pty goes), 4 QTM RT clients streaming 3D, one of them stalled (it never reads).
//! Reports frames lost in the log, link-to-sent latency (median, p99, max) and every
//! client's frames sent and dropped.
//!
//! `cargo bench -p primas-host --bench live_load [-- SECONDS_AT_100HZ FAST_FRAMES]`

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use primas_calib::{Camera, Vec3};
use primas_firmware_core::wire::{
    self, CameraDescription, CentreMethod, FrameHeader, StreamDescription, WireMarker, scale_factor,
};
use primas_host::record::{LiveOptions, RecordOptions, record_port};
use primas_sim::{Rig, RingLayout, Sensor, Volume};
use serialport::SerialPort;

const CAMERAS: usize = 6;
const MARKERS: usize = 30;

fn cameras() -> Vec<Camera> {
    let volume = Volume::cube_on_floor(3.0);
    Rig::around(CAMERAS, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, 1).cameras
}

/// Frame `f`: 30 markers on circles of different radii, heights and speeds (well apart).
fn markers(f: usize) -> Vec<Vec3> {
    let t = f as f64 / 100.0;
    (0..MARKERS)
        .map(|m| {
            let (ring, k) = ((m % 3) as f64, (m / 3) as f64);
            let angle = 0.3 * t * (1.0 + 0.1 * ring) + k * std::f64::consts::TAU / 10.0 + ring * 0.2;
            let r = 0.4 + 0.25 * ring;
            Vec3::new(r * angle.cos(), r * angle.sin(), 0.6 + 0.5 * ring + 0.05 * (t + k).sin())
        })
        .collect()
}

fn description() -> StreamDescription {
    StreamDescription::uniform(100_000, CameraDescription::new(604, 288, 60, CentreMethod::Grey, 8), CAMERAS)
}

/// The packets of frame `f`: exact projections quantised to the wire's 15-bit centres.
fn frame_bytes(cams: &[Camera], f: usize, out: &mut Vec<u8>) {
    let (ax, ay) = (f64::from(scale_factor(604)), f64::from(scale_factor(288)));
    let mut buf = [0u8; wire::MAX_PACKET_BYTES];
    let points = markers(f);
    for (c, cam) in cams.iter().enumerate() {
        let list: Vec<WireMarker> = points
            .iter()
            .filter_map(|x| cam.project(x))
            .filter(|p| p.x >= 0.0 && p.y >= 0.0 && p.x <= 603.0 && p.y <= 287.0)
            .map(|p| WireMarker { x: (p.x * ax).round() as u16, y: (p.y * ay).round() as u16, area: 12, flags: 0 })
            .collect();
        let header = FrameHeader { camera: c as u8, status: 0, frame: f as u32, timestamp_us: f as u64 * 10_000 };
        let n = wire::encode_frame(&header, list, &mut buf).unwrap();
        out.extend_from_slice(&buf[..n]);
    }
}

/// A QTM RT client: version, StreamFrames AllFrames 3D, then reads (or, stalled, never).
fn client(address: SocketAddr, stalled: bool, frames: &AtomicU64, done: &AtomicBool) {
    let mut tcp = loop {
        match TcpStream::connect(address) {
            Ok(t) => break t,
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    let send = |tcp: &mut TcpStream, s: &str| {
        let mut p = ((s.len() + 9) as u32).to_le_bytes().to_vec();
        p.extend_from_slice(&1u32.to_le_bytes());
        p.extend_from_slice(s.as_bytes());
        p.push(0);
        tcp.write_all(&p).unwrap();
    };
    let read_packet = |tcp: &mut TcpStream| -> Option<(u32, Vec<u8>)> {
        let mut h = [0u8; 8];
        tcp.read_exact(&mut h).ok()?;
        let size = u32::from_le_bytes(h[..4].try_into().unwrap()) as usize;
        let mut body = vec![0u8; size - 8];
        tcp.read_exact(&mut body).ok()?;
        Some((u32::from_le_bytes(h[4..].try_into().unwrap()), body))
    };
    read_packet(&mut tcp); // "QTM RT Interface connected"
    send(&mut tcp, "Version 1.25");
    read_packet(&mut tcp);
    send(&mut tcp, "StreamFrames AllFrames 3D");
    if stalled {
        while !done.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(50));
        }
        return;
    }
    tcp.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
    while !done.load(Ordering::Relaxed) {
        if let Some((3, _)) = read_packet(&mut tcp) {
            frames.fetch_add(1, Ordering::Relaxed);
        }
    }
}

fn run(label: &str, frames: usize, paced: bool) {
    let cams = cameras();
    let camera_file = std::env::temp_dir().join("primas-live-bench-cameras.json");
    primas_calib::save_cameras(&camera_file, &cams).unwrap();
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let (mut master, slave) = serialport::TTYPort::pair().expect("a pty");
    let path = slave.name().unwrap();
    let ready = Arc::new(Barrier::new(2));
    let box_ready = ready.clone();
    let writer = std::thread::spawn(move || {
        let _keep_open = slave;
        master.set_timeout(Duration::from_secs(30)).unwrap();
        let mut first = [0u8; 1];
        let _ = master.read(&mut first);
        box_ready.wait(); // the clients are connected
        let mut d = [0u8; wire::MAX_PACKET_BYTES];
        let n = wire::encode_description(&description(), &mut d).unwrap();
        master.write_all(&d[..n]).unwrap();
        let cams = cameras();
        let start = Instant::now();
        let mut out = Vec::new();
        for f in 0..frames {
            out.clear();
            frame_bytes(&cams, f, &mut out);
            if paced {
                let due = start + Duration::from_secs_f64(f as f64 / 100.0);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait);
                }
            }
            if master.write_all(&out).is_err() {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(300));
    });
    let out = std::env::temp_dir().join("primas-live-bench.mcap");
    let options = RecordOptions {
        frames: Some(frames as u64),
        annotations: true,
        cameras: Some(cams),
        live: Some(LiveOptions { qtm: Some(free), foxglove: None, markerset: None }),
        ..RecordOptions::default()
    };
    let recorder = std::thread::spawn(move || record_port(&path, 2_000_000, &out, &options).unwrap());
    let done = Arc::new(AtomicBool::new(false));
    let counts: Vec<Arc<AtomicU64>> = (0..4).map(|_| Arc::new(AtomicU64::new(0))).collect();
    let clients: Vec<_> = (0..4)
        .map(|k| {
            let (n, d) = (counts[k].clone(), done.clone());
            std::thread::spawn(move || client(free, k == 3, &n, &d))
        })
        .collect();
    std::thread::sleep(Duration::from_millis(500)); // the clients connect and ask to stream
    ready.wait();
    let summary = recorder.join().unwrap();
    done.store(true, Ordering::Relaxed);
    for c in clients {
        c.join().unwrap();
    }
    writer.join().unwrap();
    let s = summary.status;
    let live = summary.live.expect("the live report");
    println!("{label}: {frames} frames x {CAMERAS} cameras x {MARKERS} markers, 4 QTM RT clients (one stalled)");
    println!(
        "  log: {} frames stored, {} camera packets missing, {} rejected; {:.0} frames/s",
        s.frames,
        s.missing_packets,
        s.rejected_fragments,
        s.frames as f64 / summary.seconds
    );
    let show = |name: &str, l: Option<primas_host::live::Latency>| {
        if let Some(l) = l {
            println!(
                "  {name}: median {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} samples)",
                l.median_ms, l.p99_ms, l.max_ms, l.count
            );
        }
    };
    show("last byte -> 3D ready", live.ready);
    show("last byte -> sent    ", live.sent);
    println!("  live frames {} (skipped {})", live.frames, live.skipped);
    for (peer, sent, dropped) in &live.clients {
        println!("  client {peer}: {sent} sent, {dropped} dropped");
    }
    let received: Vec<u64> = counts.iter().map(|c| c.load(Ordering::Relaxed)).collect();
    println!("  frames read by the clients: {received:?} (the last one is stalled)");
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let seconds = args.first().copied().unwrap_or(20);
    let fast = args.get(1).copied().unwrap_or(10_000);
    run("100 Hz", seconds * 100, true);
    run("as fast as possible", fast, false);
}
