//! The link into the log: corruption, garbage, lost bytes, truncated files.

use std::path::PathBuf;

use primas_firmware_core::wire::{Decoder, MAX_PACKET_BYTES, Packet};
use primas_host::log::{Log, LogWriter, read_log};
use primas_host::record::{RecordOptions, Recorder, record_file};
use primas_host::vbox::{SceneKind, SimSettings, Truth, VirtualBox};

#[path = "support/scratch.rs"]
mod scratch;

/// `name` in this process's scratch folder.
fn temp(name: &str) -> PathBuf {
    scratch::process_folder("primas-link").join(name)
}

/// A walk stream from the virtual box, split into its packets (each with its delimiter).
fn walk_packets(frames: usize) -> Vec<Vec<u8>> {
    let truth = Truth::new(SimSettings { scene: SceneKind::Walk, frames, ..SimSettings::default() }).unwrap();
    let bytes = VirtualBox::new(truth).stream_all().unwrap();
    bytes.split_inclusive(|&b| b == 0).map(<[u8]>::to_vec).collect()
}

fn is_camera_packet(packet: &[u8]) -> bool {
    let mut d = Decoder::<MAX_PACKET_BYTES>::default();
    packet.iter().any(|&b| matches!(d.push(b), Some(Ok(Packet::Frame { .. }))))
}

fn record_bytes(bytes: &[u8], name: &str) -> Log {
    let path = temp(name);
    let mut r = Recorder::new(LogWriter::create(&path).unwrap(), false);
    // Feed in uneven pieces, as a serial port delivers them.
    for piece in bytes.chunks(777) {
        r.feed(piece).unwrap();
    }
    r.finish().unwrap();
    read_log(&path).unwrap()
}

/// A small deterministic generator for the tests' choices.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
}

#[test]
fn ten_percent_corrupted_packets_are_exactly_the_lost_ones() {
    let packets = walk_packets(200);
    let clean = record_bytes(&packets.concat(), "clean.mcap");
    assert_eq!(clean.frames.len(), 200);
    assert_eq!(clean.missing_packets(), 0);

    // Corrupt one byte (not the delimiter) in 10 % of the camera packets.
    let mut rng = Lcg(7);
    let mut hit = std::collections::BTreeSet::new();
    let mut stream = Vec::new();
    let mut camera_index = 0usize; // running index over camera packets = frame * 6 + camera
    for p in &packets {
        let mut p = p.clone();
        if is_camera_packet(&p) {
            if rng.next().is_multiple_of(10) {
                let at = (rng.next() as usize) % (p.len() - 1);
                p[at] ^= 1 + (rng.next() % 255) as u8;
                hit.insert((camera_index / 6, camera_index % 6));
            }
            camera_index += 1;
        }
        stream.extend_from_slice(&p);
    }
    assert!(hit.len() > 80, "only {} packets corrupted", hit.len());
    let damaged = record_bytes(&stream, "damaged.mcap");
    assert_eq!(damaged.frames.len(), 200, "every frame is still stored");
    assert_eq!(damaged.missing_packets(), hit.len() as u64, "exactly the hit packets are missing");
    let status = damaged.status.unwrap();
    assert!(status.rejected_fragments >= hit.len() as u64);
    for (f, (a, b)) in clean.frames.iter().zip(&damaged.frames).enumerate() {
        assert_eq!(a.frame, b.frame);
        for c in 0..6 {
            if hit.contains(&(f, c)) {
                assert!(b.cameras[c].is_none(), "frame {f} camera {c} should be missing");
            } else {
                assert_eq!(a.cameras[c], b.cameras[c], "frame {f} camera {c} differs");
            }
        }
    }
}

#[test]
fn garbage_and_dropped_bytes_cost_only_the_packets_they_touch() {
    let packets = walk_packets(100);
    let clean = record_bytes(&packets.concat(), "clean2.mcap");
    let mut rng = Lcg(11);
    // Garbage before the stream (a host joining mid-stream), then bytes dropped from 5 % of
    // the packets (an overrun UART).
    let mut stream: Vec<u8> = (0..5000).map(|_| rng.next() as u8).collect();
    let mut dropped = 0usize;
    let mut camera_index = 0usize;
    let mut hit = std::collections::BTreeSet::new();
    for p in &packets {
        let mut p = p.clone();
        if is_camera_packet(&p) {
            if rng.next().is_multiple_of(20) {
                let at = (rng.next() as usize) % (p.len() - 1);
                p.remove(at);
                dropped += 1;
                hit.insert((camera_index / 6, camera_index % 6));
            }
            camera_index += 1;
        }
        stream.extend_from_slice(&p);
    }
    let damaged = record_bytes(&stream, "dropped.mcap");
    assert!(dropped > 10);
    assert_eq!(damaged.frames.len(), 100);
    assert_eq!(damaged.missing_packets(), hit.len() as u64);
    for (f, (a, b)) in clean.frames.iter().zip(&damaged.frames).enumerate() {
        for c in 0..6 {
            if !hit.contains(&(f, c)) {
                assert_eq!(a.cameras[c], b.cameras[c], "frame {f} camera {c}");
            }
        }
    }
}

#[test]
fn a_wrong_baud_rate_is_a_clear_error() {
    // At the wrong baud rate a UART delivers bytes with no valid packet among them.
    let mut rng = Lcg(3);
    let noise: Vec<u8> = (0..20_000).map(|_| (rng.next() as u8) | 1).collect();
    let input = temp("noise.bin");
    std::fs::write(&input, &noise).unwrap();
    let err = record_file(&input, &temp("noise.mcap"), &RecordOptions::default()).unwrap_err();
    let text = format!("{err:#}");
    assert!(text.contains("baud rate"), "{text}");
    // The output is still a valid, empty MCAP file.
    let log = read_log(&temp("noise.mcap")).unwrap();
    assert!(log.frames.is_empty() && log.truncated.is_none());
}

#[test]
fn missing_whole_frames_are_recorded_as_missing() {
    let packets = walk_packets(50);
    // Drop every packet of frames 20..23: the assembler stores them as all-missing.
    let mut camera_index = 0usize;
    let mut stream = Vec::new();
    for p in &packets {
        if is_camera_packet(p) {
            let frame = camera_index / 6;
            camera_index += 1;
            if (20..23).contains(&frame) {
                continue;
            }
        }
        stream.extend_from_slice(p);
    }
    let log = record_bytes(&stream, "gap.mcap");
    assert_eq!(log.frames.len(), 50);
    assert_eq!(log.missing_packets(), 18);
    assert!(log.frames[21].cameras.iter().all(Option::is_none));
    assert_eq!(log.frames[21].frame, 21);
}

#[test]
fn a_truncated_log_is_read_up_to_its_last_whole_chunk() {
    let packets = walk_packets(300);
    let path = temp("full.mcap");
    let mut r = Recorder::new(LogWriter::create(&path).unwrap(), true);
    for (i, piece) in packets.concat().chunks(4096).enumerate() {
        r.feed(piece).unwrap();
        if i % 40 == 0 {
            // Stand in for the once-a-second flush of a live recording.
            std::thread::sleep(primas_host::log::FLUSH_INTERVAL);
        }
    }
    r.finish().unwrap();
    let full = read_log(&path).unwrap();
    assert_eq!(full.frames.len(), 300);
    let bytes = std::fs::read(&path).unwrap();
    let cut = temp("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let partial = read_log(&cut).unwrap();
    assert!(partial.truncated.is_some());
    assert!(!partial.frames.is_empty() && partial.frames.len() < 300, "{} frames", partial.frames.len());
    // What was read is exactly the start of the full recording.
    assert_eq!(partial.frames[..], full.frames[..partial.frames.len()]);
}

#[test]
fn a_file_that_is_not_mcap_is_refused_by_name() {
    let path = temp("not.mcap");
    std::fs::write(&path, b"hello, I am a text file").unwrap();
    let err = read_log(&path).unwrap_err().to_string();
    assert!(err.contains("not an MCAP file") && err.contains("not.mcap"), "{err}");
}
