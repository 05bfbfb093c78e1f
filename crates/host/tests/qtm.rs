//! The QTM RT server's protocol surface: negotiation, errors, parameters, current frame,
//! TCP and UDP streaming of 3D, 3D without labels and 2D, a client that disconnects.

use std::io::{Read, Write};
use std::net::{TcpStream, UdpSocket};
use std::time::{Duration, Instant};

use primas_host::live::{Live, LiveState};
use primas_host::log::{CameraCentres, Centre, CentresFrame};
use primas_host::qtm::QtmServer;
use primas_sim::{Rig, RingLayout, Sensor, Volume};

fn send(tcp: &mut TcpStream, s: &str) {
    let mut p = ((s.len() + 9) as u32).to_le_bytes().to_vec();
    p.extend_from_slice(&1u32.to_le_bytes());
    p.extend_from_slice(s.as_bytes());
    p.push(0);
    tcp.write_all(&p).unwrap();
}

fn read(tcp: &mut TcpStream) -> (u32, Vec<u8>) {
    let mut h = [0u8; 8];
    tcp.read_exact(&mut h).unwrap();
    let size = u32::from_le_bytes(h[..4].try_into().unwrap()) as usize;
    let mut body = vec![0u8; size - 8];
    tcp.read_exact(&mut body).unwrap();
    (u32::from_le_bytes(h[4..].try_into().unwrap()), body)
}

fn reply(tcp: &mut TcpStream, command: &str) -> (u32, String) {
    send(tcp, command);
    let (kind, body) = read(tcp);
    (kind, String::from_utf8_lossy(&body).trim_end_matches('\0').to_string())
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

/// A frame of 10 markers projected into the rig's cameras.
fn frame(cameras: &[primas_calib::Camera], f: u32) -> CentresFrame {
    let points: Vec<primas_calib::Vec3> = (0..10)
        .map(|k| {
            let a = f64::from(k) * 0.6 + f64::from(f) * 0.002;
            primas_calib::Vec3::new(0.8 * a.cos(), 0.8 * a.sin(), 0.8 + 0.1 * f64::from(k))
        })
        .collect();
    let cams = cameras
        .iter()
        .map(|c| {
            Some(CameraCentres {
                status: 0,
                markers: points.iter().filter_map(|x| c.project(x)).map(|p| Centre(p.x, p.y, 20, 0)).collect(),
            })
        })
        .collect();
    CentresFrame { frame: f, timestamp_us: u64::from(f) * 10_000, cameras: cams }
}

#[test]
fn qtm_rt_server_speaks_the_protocol() {
    let volume = Volume::cube_on_floor(3.0);
    let cameras =
        Rig::around(6, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, 1).cameras;
    let state = LiveState::new(100.0, cameras.clone());
    let server = QtmServer::start("127.0.0.1:0".parse().unwrap(), state.clone()).unwrap();
    let mut live = Live::start(state.clone());
    let mut tcp = TcpStream::connect(server.address).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    assert_eq!(read(&mut tcp), (1, b"QTM RT Interface connected\0".to_vec()));
    assert_eq!(reply(&mut tcp, "Version 2.0"), (0, "Version NOT supported".into()));
    assert_eq!(reply(&mut tcp, "Version 1.20"), (1, "Version set to 1.20".into()));
    assert_eq!(reply(&mut tcp, "ByteOrder"), (1, "Byte order is little endian".into()));
    assert_eq!(reply(&mut tcp, "Calibrate"), (0, "Command not supported".into()));
    assert_eq!(reply(&mut tcp, "Frobnicate now"), (0, "Parse error".into()));
    assert_eq!(reply(&mut tcp, "StreamFrames AllFrames Bogus"), (0, "Unsupported component: bogus".into()));
    // Nothing reconstructed yet.
    send(&mut tcp, "GetCurrentFrame 3D");
    assert_eq!(read(&mut tcp).0, 4);
    let (kind, xml) = reply(&mut tcp, "GetParameters General 3D");
    assert_eq!(kind, 2);
    assert!(xml.starts_with("<QTM_Parameters_Ver_1.20>") && xml.contains("<Frequency>100</Frequency>"), "{xml}");
    assert_eq!(xml.matches("<Camera>").count(), 6);
    assert!(xml.contains("<Marker_Res><Width>38656</Width>"), "604 px × 64 subpixels");

    // UDP streaming of 3D without labels and 2D.
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    send(&mut tcp, &format!("StreamFrames AllFrames UDP:{} 3DNoLabels 2D", udp.local_addr().unwrap().port()));
    std::thread::sleep(Duration::from_millis(100));
    let sent: Vec<CentresFrame> = (0..20).map(|f| frame(&cameras, f)).collect();
    let mut buf = vec![0u8; 65536];
    // One frame at a time, each sent before the next is handed over (the live thread
    // reconstructs the newest frame: frames handed over while it is busy replace each other).
    for (k, f) in sent.iter().enumerate() {
        live.offer(f, Instant::now());
        let n = udp.recv(&mut buf).expect("a UDP data packet");
        let p = &buf[..n];
        assert_eq!(u32_at(p, 0) as usize, n);
        assert_eq!(u32_at(p, 4), 3, "a data packet");
        let frame_no = u32_at(p, 16);
        assert_eq!(frame_no as usize, k, "the frame handed over");
        assert_eq!(u32_at(p, 20), 2, "two components");
        // 3D without labels: 10 markers, positions in mm with the track id.
        let (size, kind) = (u32_at(p, 24) as usize, u32_at(p, 28));
        assert_eq!(kind, 2);
        let count = u32_at(p, 32) as usize;
        assert_eq!(count, 10, "frame {frame_no}");
        assert_eq!(size, 16 + 16 * count);
        for k in 0..count {
            let at = 40 + 16 * k;
            let z = f32_at(p, at + 8);
            assert!((800.0..1800.0).contains(&z), "{z} mm");
        }
        // 2D: per camera the centres in 1/64 px.
        let at2 = 24 + size;
        assert_eq!(u32_at(p, at2 + 4), 7);
        assert_eq!(u32_at(p, at2 + 8), 6, "six cameras");
        let expected = &sent[frame_no as usize].cameras[0].as_ref().unwrap().markers;
        let first = at2 + 16;
        assert_eq!(u32_at(p, first) as usize, expected.len());
        let x = i32::from_le_bytes(p[first + 5..first + 9].try_into().unwrap());
        assert_eq!(x, (expected[0].0 * 64.0).round() as i32);
    }
    send(&mut tcp, "StreamFrames Stop");
    // The current frame over TCP, labelled: one slot per track, all seen.
    let (kind, body) = {
        send(&mut tcp, "GetCurrentFrame 3D");
        read(&mut tcp)
    };
    assert_eq!(kind, 3);
    assert_eq!(u32_at(&body, 12), 1);
    assert_eq!(u32_at(&body, 20), 1, "3D");
    let labels = u32_at(&body, 24) as usize;
    assert_eq!(labels, state.labels.lock().unwrap().len());
    assert!(labels >= 10);
    drop(tcp); // the client goes; the server carries on
    let mut again = TcpStream::connect(server.address).unwrap();
    again.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    assert_eq!(read(&mut again).0, 1);
    assert_eq!(reply(&mut again, "Version 1.25").1, "Version set to 1.25");
    let (rest, ready) = live.stop();
    assert_eq!(ready.latency().map(|l| l.count), Some(20));
    assert!(rest.len() <= 20);
}

/// A live thread slower than the link reconstructs the newest frame each time: frames handed
/// over while it is busy replace each other (counted as skipped), every frame is either
/// reconstructed or skipped, those reconstructed come in order, and the last is always
/// reconstructed (a queue of old frames had made the studio's live view 0.3 s late).
#[test]
fn a_live_thread_behind_the_link_takes_the_newest_frame() {
    let volume = Volume::cube_on_floor(3.0);
    let cameras =
        Rig::around(6, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, 1).cameras;
    let mut live = Live::start(LiveState::new(100.0, cameras.clone()));
    let burst: Vec<CentresFrame> = (0..300).map(|f| frame(&cameras, f)).collect();
    for f in &burst {
        live.offer(f, Instant::now());
    }
    let mut done: Vec<u32> = live.ready().into_iter().map(|(p, _)| p.frame).collect();
    let (rest, ready) = live.stop();
    done.extend(rest.into_iter().map(|(p, _)| p.frame));
    let reconstructed = ready.latency().map_or(0, |l| l.count);
    assert_eq!(reconstructed, done.len());
    assert_eq!(live.frames, 300);
    assert_eq!(live.frames - live.skipped, reconstructed as u64, "each frame reconstructed or skipped");
    assert!(done.windows(2).all(|w| w[0] < w[1]), "in order: {done:?}");
    assert_eq!(done.last(), Some(&299), "the newest frame is reconstructed");
    println!("{} of 300 frames handed over at once reconstructed, {} skipped", reconstructed, live.skipped);

    // A mailbox closed with an item waiting gives it, then nothing.
    let mailbox = primas_host::live::Newest::default();
    assert!(!mailbox.put(1) && mailbox.put(2), "the second replaces the first");
    mailbox.close();
    assert_eq!((mailbox.take(), mailbox.take()), (Some(2), None));
}

#[test]
fn latencies_are_tallied_to_a_percent_in_fixed_memory() {
    use primas_host::live::{Latency, LatencyTally};
    let samples: Vec<f64> = (1..=10_000).map(|k| 1e-4 * (1.0 + f64::from(k % 997) * 0.05)).collect();
    let mut tally = LatencyTally::default();
    for &s in &samples {
        tally.add(s);
    }
    let (exact, binned) = (Latency::of(&samples).unwrap(), tally.latency().unwrap());
    assert_eq!(binned.count, exact.count);
    assert_eq!(binned.max_ms, exact.max_ms);
    for (a, b) in [(binned.median_ms, exact.median_ms), (binned.p99_ms, exact.p99_ms)] {
        assert!((a / b - 1.0).abs() < 0.01, "{a} ms against {b} ms");
    }
    for _ in 0..100_000 {
        tally.add(2e-3);
    }
    let after = tally.latency().unwrap();
    assert!((after.median_ms / 2.0 - 1.0).abs() < 0.01 && after.count == 110_000, "{after:?}");
}

#[test]
fn the_server_caps_clients_and_command_length() {
    use primas_host::qtm::{MAX_CLIENTS, MAX_COMMAND_BYTES};
    let state = LiveState::new(100.0, Vec::new());
    let server = QtmServer::start("127.0.0.1:0".parse().unwrap(), state).unwrap();
    let connect = || {
        let mut tcp = TcpStream::connect(server.address).unwrap();
        tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let first = read(&mut tcp);
        (tcp, first)
    };
    let mut held = Vec::new();
    for _ in 0..MAX_CLIENTS {
        let (tcp, first) = connect();
        assert_eq!(first, (1, b"QTM RT Interface connected\0".to_vec()));
        held.push(tcp);
    }
    let (_, refused) = connect();
    assert_eq!(refused.0, 0);
    assert!(String::from_utf8_lossy(&refused.1).contains("Too many clients"), "{refused:?}");
    // One leaves: a new client is served again.
    drop(held.pop());
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let (_, first) = connect();
        if first.0 == 1 {
            break;
        }
        assert!(Instant::now() < deadline, "the server stayed full after a client left");
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(held);
    // A command longer than the limit is refused with a reason.
    let (mut tcp, _) = loop {
        let c = connect();
        if c.1.0 == 1 {
            break c;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let size = (8 + MAX_COMMAND_BYTES + 1) as u32;
    let mut p = size.to_le_bytes().to_vec();
    p.extend_from_slice(&1u32.to_le_bytes());
    tcp.write_all(&p).unwrap();
    let (kind, body) = read(&mut tcp);
    assert_eq!(kind, 0);
    assert!(String::from_utf8_lossy(&body).contains("Command too long"), "{}", String::from_utf8_lossy(&body));
}
