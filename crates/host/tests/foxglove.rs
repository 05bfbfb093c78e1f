//! The Foxglove WebSocket live server (`--features foxglove-ws`), driven by a minimal
//! WebSocket client written here on std (handshake, frames, a masked subscribe).
#![cfg(feature = "foxglove-ws")]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use primas_host::foxglove_live::FoxgloveLive;
use primas_host::live::LiveFrame;
use primas_host::log::{CameraCentres, Centre, TrackedMarker};
use primas_sim::{Rig, RingLayout, Sensor, Volume};

/// Reads one WebSocket frame (server frames are not masked): (opcode, payload).
fn frame(tcp: &mut TcpStream) -> Option<(u8, Vec<u8>)> {
    let mut h = [0u8; 2];
    tcp.read_exact(&mut h).ok()?;
    let mut len = u64::from(h[1] & 0x7f);
    if len == 126 {
        let mut b = [0u8; 2];
        tcp.read_exact(&mut b).ok()?;
        len = u64::from(u16::from_be_bytes(b));
    } else if len == 127 {
        let mut b = [0u8; 8];
        tcp.read_exact(&mut b).ok()?;
        len = u64::from_be_bytes(b);
    }
    let mut payload = vec![0u8; len as usize];
    tcp.read_exact(&mut payload).ok()?;
    Some((h[0] & 0x0f, payload))
}

fn send_text(tcp: &mut TcpStream, text: &str) {
    let mask = [1u8, 2, 3, 4];
    let mut f = vec![0x81u8];
    assert!(text.len() < 126);
    f.push(0x80 | text.len() as u8);
    f.extend_from_slice(&mask);
    f.extend(text.bytes().enumerate().map(|(i, b)| b ^ mask[i % 4]));
    tcp.write_all(&f).unwrap();
}

#[test]
fn a_foxglove_client_sees_the_topics_and_receives_markers() {
    let volume = Volume::cube_on_floor(3.0);
    let cameras =
        Rig::around(6, Sensor::primas(60.0), &volume, RingLayout { radius: 2.5, ..RingLayout::default() }, 1).cameras;
    let mut server = FoxgloveLive::start("127.0.0.1:0".parse().unwrap(), cameras).unwrap();
    let mut tcp = TcpStream::connect(("127.0.0.1", server.port())).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(
        tcp,
        "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
    )
    .unwrap();
    let mut response = Vec::new();
    let mut byte = [0u8; 1];
    while !response.ends_with(b"\r\n\r\n") {
        tcp.read_exact(&mut byte).unwrap();
        response.push(byte[0]);
    }
    let response = String::from_utf8_lossy(&response);
    assert!(response.starts_with("HTTP/1.1 101"), "{response}");

    // serverInfo, then the channels advertised.
    let mut markers_channel = None;
    let mut topics = Vec::new();
    let t = Instant::now();
    while markers_channel.is_none() && t.elapsed() < Duration::from_secs(5) {
        let Some((opcode, payload)) = frame(&mut tcp) else { break };
        if opcode != 1 {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&payload).unwrap();
        if v["op"] == "advertise" {
            for c in v["channels"].as_array().unwrap() {
                topics.push(c["topic"].as_str().unwrap().to_string());
                if c["topic"] == "/markers" {
                    assert_eq!(c["schemaName"], "foxglove.SceneUpdate");
                    markers_channel = c["id"].as_u64();
                }
            }
        }
    }
    let id = markers_channel.unwrap_or_else(|| panic!("no /markers among {topics:?}"));
    assert!(topics.iter().any(|t| t == "/camera5/centres") && topics.iter().any(|t| t == "/tf"), "{topics:?}");
    send_text(&mut tcp, &format!(r#"{{"op":"subscribe","subscriptions":[{{"id":7,"channelId":{id}}}]}}"#));
    std::thread::sleep(Duration::from_millis(200));

    let live = LiveFrame {
        frame: 3,
        timestamp_us: 30_000,
        received: Instant::now(),
        points: vec![(
            0,
            TrackedMarker {
                track: 42,
                position: [0.1, 0.2, 0.3],
                rms_px: 0.05,
                cameras: 4,
                label: None,
                views: vec![],
            },
        )],
        bodies: Vec::new(),
        centres: vec![Some(CameraCentres { status: 0, markers: vec![Centre(10.0, 20.0, 12, 0)] }); 6],
    };
    server.publish(&live);
    // A binary message-data frame: op 1, subscription id 7, the log time, the protobuf.
    let t = Instant::now();
    loop {
        assert!(t.elapsed() < Duration::from_secs(5), "no message data arrived");
        let (opcode, payload) = frame(&mut tcp).expect("a frame");
        if opcode == 2 && payload.first() == Some(&1) {
            assert_eq!(u32::from_le_bytes(payload[1..5].try_into().unwrap()), 7);
            // The track id's label is in the SceneUpdate's text primitive.
            assert!(payload.windows(2).any(|w| w == b"42"));
            break;
        }
    }
}
