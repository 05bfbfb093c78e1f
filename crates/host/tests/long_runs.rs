//! What long recordings need: the box played on and on, the port vanishing and coming back
//! under `record --reconnect` with every gap counted, and `reconstruct` and `export`
//! streamed over a file instead of holding it (their results equal the in-memory ones).

use std::path::PathBuf;
use std::time::Duration;

use primas_host::log::{BodiesFrame, BodyPose, LogWriter, POINTS_SCHEMA, PointsFrame, TrackedMarker, read_log};
use primas_host::record::{RecordOptions, record_file, record_port};
use primas_host::tracks::{Format, Search, Trajectories, export, export_file, reconstruct_file, reconstruct_with};
use primas_host::vbox::{BoxOutput, LinkFaults, SceneKind, SimSettings, Truth, VirtualBox, run_on_link_with};

#[path = "support/scratch.rs"]
mod scratch;

/// `name` in this process's scratch folder.
fn temp(name: &str) -> PathBuf {
    scratch::process_folder("primas-long").join(name)
}

fn walk(frames: usize) -> Truth {
    Truth::new(SimSettings { scene: SceneKind::Walk, frames, ..SimSettings::default() }).unwrap()
}

#[test]
fn a_repeated_scene_sends_the_same_markers_with_the_counter_running_on() {
    let bytes = VirtualBox::new(walk(40)).with_repeats(3).stream_all().unwrap();
    let capture = temp("repeat.bin");
    std::fs::write(&capture, bytes).unwrap();
    let out = temp("repeat.mcap");
    record_file(&capture, &out, &RecordOptions::default()).unwrap();
    let log = read_log(&out).unwrap();
    assert_eq!(log.frames.len(), 120);
    for (k, f) in log.frames.iter().enumerate() {
        assert_eq!(f.frame as usize, k, "the counter runs on");
        assert_eq!(f.cameras, log.frames[k % 40].cameras, "frame {k}: the scene's markers again");
    }
    assert!(log.frames[80].timestamp_us > log.frames[40].timestamp_us);
}

#[test]
fn record_reconnects_to_a_vanishing_port_and_counts_what_the_box_injected() {
    let link = temp("box-link");
    let report_file = temp("link-report.json");
    let faults = LinkFaults {
        corrupt_every: Some(30),
        burst_packets: 3,
        vanish_every: Some(150),
        vanish_for: Duration::from_millis(300),
        link: Some(link.clone()),
        lose_every: None,
        reorder_every: None,
        pace_hz: None,
        seed: 7,
    };
    let total = 400u64;
    let (tx, rx) = std::sync::mpsc::channel();
    let vbox = VirtualBox::new(walk(200)).with_repeats(2);
    let boxed = std::thread::spawn(move || {
        run_on_link_with(vbox, &BoxOutput::Pty, true, true, Duration::from_secs(5), &faults, |p| {
            tx.send(p.to_string()).unwrap();
        })
        .unwrap()
    });
    let port = rx.recv().unwrap();
    let out = temp("reconnect.mcap");
    let options =
        RecordOptions { frames: Some(total), reconnect: Some(Duration::from_secs(10)), ..RecordOptions::default() };
    let summary = record_port(&port, 2_000_000, &out, &options).unwrap();
    let sent = boxed.join().unwrap();
    std::fs::write(&report_file, serde_json::to_string(&sent).unwrap()).unwrap();
    let s = summary.status;
    eprintln!("{}\nbox: {sent:?}", summary.describe());
    assert!(sent.vanished >= 2 && sent.packets_corrupted > 0, "{sent:?}");
    assert_eq!(s.reconnects, sent.vanished);
    assert_eq!(s.frames, total, "every counter stored, the unheard ones as missing");
    assert_eq!(s.skipped_frames, sent.frames_unheard);
    assert_eq!(s.frames, sent.frames_sent + sent.frames_unheard);
    assert_eq!(s.rejected_fragments, sent.packets_corrupted, "each corrupted packet one rejected run");
    assert_eq!(s.missing_packets, sent.packets_corrupted + 6 * sent.frames_unheard);
    assert_eq!(s.packets, sent.packets_sent - sent.packets_corrupted);
    let log = read_log(&out).unwrap();
    let complete = log.frames.iter().filter(|f| f.cameras.iter().all(Option::is_some)).count() as u64;
    assert_eq!(complete, sent.frames_sent - sent.frames_hit, "every frame the corruption missed is whole");
}

#[test]
fn a_port_that_does_not_come_back_ends_the_recording_by_name_and_keeps_it() {
    let link = temp("box-link-gone");
    let faults = LinkFaults {
        vanish_every: Some(100),
        vanish_for: Duration::from_secs(3),
        link: Some(link.clone()),
        corrupt_every: None,
        burst_packets: 1,
        lose_every: None,
        reorder_every: None,
        pace_hz: None,
        seed: 1,
    };
    let (tx, rx) = std::sync::mpsc::channel();
    // The box waits for a host after its port returns; the test does not wait for it.
    std::thread::spawn(move || {
        let _ = run_on_link_with(
            VirtualBox::new(walk(300)),
            &BoxOutput::Pty,
            true,
            true,
            Duration::from_secs(1),
            &faults,
            |p| {
                tx.send(p.to_string()).unwrap();
            },
        );
    });
    let port = rx.recv().unwrap();
    let out = temp("gone.mcap");
    let options = RecordOptions { reconnect: Some(Duration::from_millis(500)), ..RecordOptions::default() };
    let summary = record_port(&port, 2_000_000, &out, &options).unwrap();
    assert!(summary.ended.contains("did not come back"), "{}", summary.ended);
    assert!(summary.ended.contains(&link.display().to_string()), "names the port: {}", summary.ended);
    assert_eq!(summary.status.frames, 100, "{}", summary.describe());
    assert_eq!(read_log(&out).unwrap().frames.len(), 100, "what came before the loss is kept");
}

#[test]
fn reconstruct_streamed_over_the_file_equals_reconstruct_in_memory() {
    let truth = walk(150);
    let cameras = truth.rig.cameras.clone();
    let capture = temp("walk.bin");
    std::fs::write(&capture, VirtualBox::new(truth).stream_all().unwrap()).unwrap();
    let recording = temp("walk.mcap");
    record_file(&capture, &recording, &RecordOptions::default()).unwrap();
    let (a, b) = (temp("streamed-tracks.mcap"), temp("memory-tracks.mcap"));
    let (streamed, truncated) =
        reconstruct_file(&recording, Some(cameras.clone()), &a, false, &Search::default()).unwrap();
    assert!(truncated.is_none());
    let log = read_log(&recording).unwrap();
    let memory = reconstruct_with(&log, &cameras, &b, false, &Search::default()).unwrap();
    assert_eq!((streamed.frames, streamed.points, streamed.tracks), (memory.frames, memory.points, memory.tracks));
    assert!(streamed.points > 150 * 20, "{streamed:?}");
    assert_eq!(read_log(&a).unwrap().points, read_log(&b).unwrap().points);
    // A recording without cameras, and none given, is a clear error.
    let err = reconstruct_file(&recording, None, &temp("none.mcap"), false, &Search::default()).unwrap_err();
    assert!(format!("{err:#}").contains("holds no cameras"), "{err:#}");
}

/// A recording cut short (a full disk, a crash): `reconstruct` reads it on its own thread,
/// ahead of the reconstruction, up to its last whole chunk, reconstructs those frames and
/// says it was cut.
#[test]
fn reconstruct_of_a_cut_recording_keeps_its_whole_chunks_and_says_so() {
    let truth = walk(150);
    let cameras = truth.rig.cameras.clone();
    let capture = temp("cut-walk.bin");
    std::fs::write(&capture, VirtualBox::new(truth).with_repeats(10).stream_all().unwrap()).unwrap();
    let recording = temp("cut-walk.mcap");
    record_file(&capture, &recording, &RecordOptions::default()).unwrap();
    let bytes = std::fs::read(&recording).unwrap();
    let cut = temp("cut-walk-cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let kept = read_log(&cut).unwrap();
    assert!(kept.truncated.is_some() && !kept.frames.is_empty() && kept.frames.len() < 1500, "{}", kept.frames.len());
    let (summary, truncated) =
        reconstruct_file(&cut, Some(cameras), &temp("cut-walk-tracks.mcap"), false, &Search::default()).unwrap();
    assert!(truncated.is_some(), "the cut is reported");
    assert_eq!(summary.frames, kept.frames.len());
}

/// A track file as `label` and `record --live` write them: named markers, unlabelled
/// tracks, rigid bodies before their points in some frames and after in others.
fn labelled_tracks() -> PathBuf {
    let path = temp("labelled.mcap");
    let mut w = LogWriter::create(&path).unwrap();
    let body = |f: u32| BodiesFrame {
        frame: f,
        timestamp_us: u64::from(f) * 10_000,
        bodies: vec![BodyPose {
            name: "pelvis".into(),
            position: [0.1, 0.2, f64::from(f) * 1e-3],
            rotation_xyzw: [0.0, 0.0, (0.01 * f64::from(f)).sin(), (0.01 * f64::from(f)).cos()],
            euler_xyz_deg: [0.0; 3],
            rms_m: 1e-4,
            markers_used: 3,
            residuals_m: vec![Some(1e-4); 3],
            position_sd_m: None,
            rotation_sd_deg: None,
        }],
    };
    for f in 0..120u32 {
        let points: Vec<TrackedMarker> = (0..5u64)
            .filter(|&m| !(f + m as u32).is_multiple_of(7))
            .map(|m| TrackedMarker {
                track: m + u64::from(f / 50) * 10,
                position: [m as f64 * 0.1, f64::from(f) * 0.01, 1.0],
                rms_px: 0.1 + m as f64 * 0.01,
                cameras: 3,
                label: (m < 3).then(|| ["LASI", "RASI", "SACR"][m as usize].to_string()),
                views: vec![],
            })
            .collect();
        let frame = PointsFrame { frame: f + 1000, timestamp_us: u64::from(f) * 10_000, points };
        let b = body(f + 1000);
        let (ns, bodies) = (u64::from(f) * 10_000_000, !f.is_multiple_of(3));
        if bodies && f.is_multiple_of(2) {
            w.write(primas_host::log::TOPIC_BODIES, primas_host::log::BODIES_SCHEMA, ns, &b).unwrap();
        }
        w.write(primas_host::log::TOPIC_POINTS, POINTS_SCHEMA, ns, &frame).unwrap();
        if bodies && !f.is_multiple_of(2) {
            w.write(primas_host::log::TOPIC_BODIES, primas_host::log::BODIES_SCHEMA, ns, &b).unwrap();
        }
        w.flush_if_due().unwrap();
    }
    w.finish().unwrap();
    path
}

#[test]
fn export_streamed_over_the_file_equals_export_in_memory() {
    let tracks = labelled_tracks();
    let t = Trajectories::from_log(&read_log(&tracks).unwrap()).unwrap();
    assert_eq!(t.columns.len(), 3 + 6 + 4, "{:?}", t.columns);
    for (format, ext) in [(Format::Csv, "csv"), (Format::Trc, "trc"), (Format::C3d, "c3d")] {
        // One file name in two folders: TRC's header names the file.
        let (a, b) = (temp(&format!("streamed.{ext}")), temp("memory").join(format!("streamed.{ext}")));
        std::fs::create_dir_all(b.parent().unwrap()).unwrap();
        let done = export_file(&tracks, format, &a).unwrap();
        export(&t, format, &b).unwrap();
        assert_eq!(done.sheet, t.sheet());
        let (sa, sb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(sa == sb, "{format:?}: the streamed file differs from the in-memory one");
    }
    // The C3D reads back with the bodies' points where the bodies were.
    let c3d = primas_host::c3d::read(&std::fs::read(temp("streamed.c3d")).unwrap(), "streamed.c3d").unwrap();
    let origin = c3d.labels.iter().position(|l| l == "pelvis_O").unwrap();
    let with_body = c3d.positions.iter().filter(|row| row[origin].is_some()).count();
    assert_eq!(with_body, (0..120u32).filter(|f| !f.is_multiple_of(3)).count());
}

#[test]
fn a_protobuf_log_reads_as_the_json_log_and_is_smaller() {
    use primas_host::record::LogFormat;
    let capture = temp("formats.bin");
    std::fs::write(&capture, VirtualBox::new(walk(120)).stream_all().unwrap()).unwrap();
    let (json, binary) = (temp("json.mcap"), temp("protobuf.mcap"));
    let plain = RecordOptions { annotations: false, ..RecordOptions::default() };
    record_file(&capture, &json, &plain).unwrap();
    record_file(&capture, &binary, &RecordOptions { log_format: LogFormat::Protobuf, ..plain }).unwrap();
    let (a, b) = (read_log(&json).unwrap(), read_log(&binary).unwrap());
    assert_eq!(a.frames.len(), 120);
    assert_eq!(a.frames, b.frames, "the same centres, bit for bit");
    assert_eq!(a.stream, b.stream);
    let size = |p: &PathBuf| std::fs::metadata(p).unwrap().len();
    eprintln!("JSON {} bytes, protobuf {} bytes", size(&json), size(&binary));
    assert!(size(&binary) < size(&json));
    let info = primas_host::tracks::info_file(&binary).unwrap();
    assert_eq!(info["centres_encoding"], "protobuf");
    assert_eq!(info["frames"], 120);
    assert_eq!(primas_host::tracks::info_file(&json).unwrap()["centres_encoding"], "json");
}
