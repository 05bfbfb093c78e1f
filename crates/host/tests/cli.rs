//! The `primas` program as a user runs it: every command, bad input, and faults on the link.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn primas() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_primas"));
    c.env("RUST_BACKTRACE", "0");
    c
}

#[path = "support/scratch.rs"]
mod scratch;

fn dir(name: &str) -> scratch::Scratch {
    scratch::Scratch::new(&format!("primas-cli-{}-{name}", std::process::id()))
}

fn run(args: &[&str]) -> Output {
    let out = primas().args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "primas {args:?} panicked: {stderr}");
    out
}

fn ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(out.status.success(), "primas {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs a command that must fail; returns its error text.
fn fails(args: &[&str]) -> String {
    let out = primas().env("RUST_BACKTRACE", "1").args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "primas {args:?} should have failed");
    assert!(!stderr.contains("panicked"), "primas {args:?} panicked: {stderr}");
    // A clear message, not a stack trace, even with RUST_BACKTRACE set.
    assert!(stderr.starts_with("error: ") && !stderr.contains("backtrace"), "{stderr}");
    stderr
}

fn info(path: &Path) -> serde_json::Value {
    serde_json::from_str(&ok(&["info", "--json", path.to_str().unwrap()])).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn every_command_has_help_with_an_example() {
    for command in ["demo", "simulate", "record", "calibrate", "reconstruct", "export", "info", "label"] {
        let help = ok(&[command, "--help"]);
        assert!(help.contains("Example"), "{command} --help has no example:\n{help}");
    }
}

#[test]
fn simulate_record_calibrate_reconstruct_export() {
    let d = dir("chain");
    // The plate: a capture file, replayed into a recording, calibrated from raw centres.
    ok(&["simulate", "--scene", "plate", "--frames", "12", "--out", s(&d.join("plate.bin"))]);
    assert!(d.join("plate.truth/true-cameras.json").exists());
    ok(&["record", "--input", s(&d.join("plate.bin")), "--out", s(&d.join("plate.mcap"))]);
    let i = info(&d.join("plate.mcap"));
    assert_eq!(i["cameras"], 6);
    assert_eq!(i["frames"], 12);
    assert_eq!(i["packets"], 72);
    assert_eq!(i["dropped_packets"], 0);
    let report = ok(&[
        "calibrate",
        s(&d.join("plate.mcap")),
        "--method",
        "plate",
        "--out",
        s(&d.join("cameras.json")),
        "--report",
        s(&d.join("report")),
    ]);
    assert!(report.contains("RMS"), "{report}");
    let cameras = primas_calib::load_cameras(&d.join("cameras.json")).unwrap();
    assert_eq!(cameras.len(), 6);
    for c in &cameras {
        assert!(c.residual_rms_px.unwrap() < 0.2, "{}: {:?}", c.name, c.residual_rms_px);
    }
    let html = std::fs::read_to_string(d.join("report/index.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("cam5"));

    // A wand with the plate's interiors.
    ok(&["simulate", "--scene", "wand", "--frames", "600", "--out", s(&d.join("wand.bin"))]);
    ok(&["record", "--input", s(&d.join("wand.bin")), "--out", s(&d.join("wand.mcap")), "--no-annotations"]);
    let wand = ok(&[
        "calibrate",
        s(&d.join("wand.mcap")),
        "--method",
        "wand",
        "--wand",
        "0,0.2,0.5",
        "--interior",
        s(&d.join("cameras.json")),
        "--out",
        s(&d.join("wand.json")),
    ]);
    // The known 500 mm within three of its reported standard deviations.
    let length = wand.split("wand length ").nth(1).and_then(|r| {
        let mut words = r.split_whitespace();
        let value: f64 = words.next()?.parse().ok()?;
        let std: f64 = words.nth(1)?.parse().ok()?;
        Some((value, std))
    });
    assert!(length.is_some_and(|(l, std)| (l - 500.0).abs() <= 3.0 * std + 0.005), "{wand}");

    // One marker moved through the volume: exteriors without a scale.
    ok(&["simulate", "--scene", "marker", "--frames", "600", "--out", s(&d.join("marker.bin"))]);
    ok(&["record", "--input", s(&d.join("marker.bin")), "--out", s(&d.join("marker.mcap")), "--no-annotations"]);
    let single = ok(&[
        "calibrate",
        s(&d.join("marker.mcap")),
        "--method",
        "single-marker",
        "--interior",
        s(&d.join("cameras.json")),
        "--out",
        s(&d.join("single.json")),
    ]);
    assert!(single.contains("scale unknown") && single.contains("600 frames used"), "{single}");

    // A walk, reconstructed with the true cameras and exported three ways.
    ok(&["simulate", "--scene", "walk", "--frames", "200", "--out", s(&d.join("walk.bin"))]);
    let truth = d.join("walk.truth/true-cameras.json");
    ok(&["record", "--input", s(&d.join("walk.bin")), "--cameras", s(&truth), "--out", s(&d.join("walk.mcap"))]);
    assert_eq!(info(&d.join("walk.mcap"))["calibrated_cameras"], true);
    // The cameras come from the recording.
    ok(&["reconstruct", s(&d.join("walk.mcap")), "--out", s(&d.join("tracks.mcap"))]);
    let t = info(&d.join("tracks.mcap"));
    assert_eq!(t["kind"], "tracks");
    assert!(t["points"].as_u64().unwrap() > 200 * 15, "{t}");
    for format in ["c3d", "trc", "csv"] {
        let out = d.join(format!("walk.{format}"));
        ok(&["export", s(&d.join("tracks.mcap")), "--format", format, "--out", s(&out)]);
        assert!(std::fs::metadata(&out).unwrap().len() > 1000);
    }
    // The points as protobuf: the same tracks read back by every command, in fewer bytes.
    ok(&["reconstruct", s(&d.join("walk.mcap")), "--log-format", "protobuf", "--out", s(&d.join("tracks-pb.mcap"))]);
    let pb = info(&d.join("tracks-pb.mcap"));
    assert_eq!((pb["kind"].clone(), pb["points"].clone()), (t["kind"].clone(), t["points"].clone()), "{pb}");
    ok(&["export", s(&d.join("tracks-pb.mcap")), "--format", "csv", "--out", s(&d.join("walk-pb.csv"))]);
    assert!(
        std::fs::read(d.join("walk-pb.csv")).unwrap() == std::fs::read(d.join("walk.csv")).unwrap(),
        "the protobuf track file exports other points"
    );
    let size = |p: &str| std::fs::metadata(d.join(p)).unwrap().len();
    println!("track file: JSON {} bytes, protobuf {} bytes", size("tracks.mcap"), size("tracks-pb.mcap"));
    assert!(size("tracks-pb.mcap") < size("tracks.mcap"));
    // As particles, each frame matched alone: with threads the frames are matched several
    // at a time (batches of frames across threads, a partial batch last), the same tracks.
    let particles = |threads: &str| {
        let (tracks, csv) = (d.join(format!("particles-{threads}.mcap")), d.join(format!("particles-{threads}.csv")));
        let args = ["--particles", "--max-speed", "6", "--gate", "0.05", "--threads", threads];
        ok(&[&["reconstruct", s(&d.join("walk.mcap")), "--out", s(&tracks)][..], &args[..]].concat());
        ok(&["export", s(&tracks), "--format", "csv", "--out", s(&csv)]);
        std::fs::read_to_string(&csv).unwrap()
    };
    let alone = particles("1");
    assert!(alone.lines().count() > 200 * 15, "{} particle rows", alone.lines().count());
    for threads in ["2", "3"] {
        assert!(particles(threads) == alone, "{threads} threads made other particle tracks");
    }
    // The CSV against the truth: every reconstructed point is near a true marker.
    let truth_csv = std::fs::read_to_string(d.join("walk.truth/markers.csv")).unwrap();
    let mut truth_by_frame: std::collections::BTreeMap<u32, Vec<[f64; 3]>> = std::collections::BTreeMap::new();
    for line in truth_csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        truth_by_frame.entry(f[0].parse().unwrap()).or_default().push([
            f[4].parse().unwrap(),
            f[5].parse().unwrap(),
            f[6].parse().unwrap(),
        ]);
    }
    let csv = std::fs::read_to_string(d.join("walk.csv")).unwrap();
    let (mut near, mut total) = (0, 0);
    for line in csv.lines().skip(1) {
        let f: Vec<f64> = line.split(',').take(7).map(|v| v.parse().unwrap()).collect();
        let truth = &truth_by_frame[&(f[0] as u32)];
        let d = truth.iter().map(|t| ((t[0] - f[3]).powi(2) + (t[1] - f[4]).powi(2) + (t[2] - f[5]).powi(2)).sqrt());
        near += usize::from(d.fold(f64::INFINITY, f64::min) < 0.005);
        total += 1;
    }
    assert!(near * 100 >= total * 99, "{near} of {total} points within 5 mm of a true marker");
}

#[test]
fn bad_input_gets_a_clear_error() {
    let d = dir("bad");
    std::fs::write(d.join("text.mcap"), "not a recording").unwrap();
    let e = fails(&["info", s(&d.join("text.mcap"))]);
    assert!(e.contains("not an MCAP file"), "{e}");
    let e = fails(&["info", s(&d.join("absent.mcap"))]);
    assert!(e.contains("absent.mcap"), "{e}");

    // A recording with no frames (an empty capture).
    std::fs::write(d.join("empty.bin"), b"").unwrap();
    ok(&["record", "--input", s(&d.join("empty.bin")), "--out", s(&d.join("empty.mcap"))]);
    assert_eq!(info(&d.join("empty.mcap"))["frames"], 0);
    let e = fails(&["calibrate", s(&d.join("empty.mcap")), "--method", "plate", "--out", s(&d.join("c.json"))]);
    assert!(e.contains("no frames"), "{e}");

    // A camera file with a missing field.
    ok(&["simulate", "--scene", "walk", "--frames", "5", "--out", s(&d.join("walk.bin"))]);
    ok(&["record", "--input", s(&d.join("walk.bin")), "--out", s(&d.join("walk.mcap"))]);
    let text = std::fs::read_to_string(d.join("walk.truth/true-cameras.json")).unwrap();
    let broken = text.replacen("\"focal_length_px\"", "\"focal_length\"", 1);
    std::fs::write(d.join("broken.json"), broken).unwrap();
    let e = fails(&["reconstruct", s(&d.join("walk.mcap")), "--cameras", s(&d.join("broken.json")), "--out", "x.mcap"]);
    assert!(e.contains("broken.json") && e.contains("focal_length"), "{e}");

    // A plate that is not in the recording, and a calibration that cannot converge.
    let e = fails(&["calibrate", s(&d.join("walk.mcap")), "--method", "plate", "--out", s(&d.join("c.json"))]);
    assert!(e.contains("plate was found in"), "{e}");
    ok(&["simulate", "--scene", "plate", "--frames", "8", "--out", s(&d.join("plate.bin"))]);
    ok(&["record", "--input", s(&d.join("plate.bin")), "--out", s(&d.join("plate.mcap"))]);
    let e = fails(&[
        "calibrate",
        s(&d.join("plate.mcap")),
        "--method",
        "plate",
        "--max-iterations",
        "1",
        "--out",
        s(&d.join("c.json")),
    ]);
    assert!(e.contains("did not converge"), "{e}");
    assert!(!d.join("c.json").exists(), "an unconverged calibration must not be written");
    // Wand calibration without interiors, and arguments out of range.
    let e = fails(&["calibrate", s(&d.join("plate.mcap")), "--method", "wand", "--out", s(&d.join("c.json"))]);
    assert!(e.contains("--interior"), "{e}");
    let e = fails(&["simulate", "--cameras", "65", "--out", s(&d.join("x.bin"))]);
    assert!(e.contains("--cameras 65"), "{e}");
    let e = fails(&["calibrate", s(&d.join("plate.mcap")), "--method", "plate", "--plate", "6by8", "--out", "c.json"]);
    assert!(e.contains("ROWSxCOLS"), "{e}");
    // A recording exported as tracks.
    let e = fails(&["export", s(&d.join("walk.mcap")), "--format", "csv", "--out", s(&d.join("x.csv"))]);
    assert!(e.contains("primas reconstruct"), "{e}");
}

#[test]
fn a_group_of_walkers_with_hands_among_two_rings_of_cameras() {
    let d = dir("studio");
    let bin = d.join("group.bin");
    ok(&[
        "simulate",
        "--scene",
        "walk",
        "--people",
        "3",
        "--hands",
        "--cameras",
        "10",
        "--rings",
        "2",
        "--rate",
        "200",
        "--frames",
        "40",
        "--out",
        s(&bin),
    ]);
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("group.truth/scene.json")).unwrap()).unwrap();
    assert_eq!(scene["markers"].as_array().unwrap().len(), 3 * 48);
    assert_eq!(scene["markers"][48], "P2:LFHD");
    assert_eq!(scene["rate_hz"], 200.0);
    let cameras: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("group.truth/true-cameras.json")).unwrap()).unwrap();
    assert_eq!(cameras["cameras"].as_array().unwrap().len(), 10);
    ok(&["record", "--input", s(&bin), "--out", s(&d.join("group.mcap"))]);
    let recording = info(&d.join("group.mcap"));
    assert_eq!(recording["frames"], 40);
    let out = ok(&[
        "reconstruct",
        s(&d.join("group.mcap")),
        "--cameras",
        s(&d.join("group.truth/true-cameras.json")),
        "--out",
        s(&d.join("group-tracks.mcap")),
    ]);
    // "reconstructed 40 frames: N points (P per frame) on T tracks, …": the 3 × 30 body
    // markers and most hand markers (4 mm discs, 1.7 cm apart, under a pixel on the PRIMAS
    // sensor) are reconstructed.
    let per_frame: f64 = out.split('(').nth(1).and_then(|t| t.split(' ').next()).and_then(|t| t.parse().ok()).unwrap();
    assert!(per_frame > 90.0, "{out}");
    let unused = d.join("x.bin");
    for (args, expected) in [
        (&["--people", "0"][..], "--people 0"),
        (&["--people", "9"][..], "--people 9"),
        (&["--scene", "plate", "--people", "2"][..], "--people and --hands"),
        (&["--rings", "5"][..], "--rings 5"),
        (&["--rate=-100"][..], "--rate -100"),
    ] {
        let mut all = vec!["simulate", "--frames", "2", "--out", s(&unused)];
        all.extend_from_slice(args);
        let e = fails(&all);
        assert!(e.contains(expected), "{args:?}: {e}");
    }
}

/// Starts `primas simulate --pty` and returns it with the pty path it printed.
fn start_box(args: &[&str]) -> (Child, String) {
    let mut child =
        primas().args(["simulate", "--pty"]).args(args).stdout(Stdio::piped()).stderr(Stdio::null()).spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let path = line.split_whitespace().find(|w| w.starts_with("/dev/")).unwrap_or_else(|| panic!("{line}")).to_string();
    let path = path.trim_end_matches(':').to_string();
    (child, path)
}

fn wait_for(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    while t.elapsed() < limit {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    None
}

#[test]
fn recording_over_a_pty_with_commands_and_a_kill() {
    let d = dir("pty");
    let truth = d.join("truth");
    // Paced at 100 Hz: 3000 frames take 30 s, longer than this test waits.
    let (mut vbox, port) = start_box(&["--scene", "wand", "--frames", "3000", "--truth", s(&truth)]);
    let out = d.join("killed.mcap");
    let raw = d.join("killed.bin");
    let mut recorder = primas()
        .args(["record", "--port", &port, "--threshold", "70", "--out", s(&out), "--raw-out", s(&raw)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2600));
    recorder.kill().unwrap(); // SIGKILL: no chance to finish the file
    recorder.wait().unwrap();
    let _ = vbox.kill();
    let _ = vbox.wait();
    let i = info(&out);
    assert!(i["truncated"].is_string(), "{i}");
    let frames = i["frames"].as_u64().unwrap();
    // What reached the recorder (its raw bytes, written as they came) against what the
    // killed log kept: chunks are flushed once a second, so at most the last second (100
    // frames, plus the few still being assembled) is lost.
    let replay = d.join("replay.mcap");
    ok(&["record", "--input", s(&raw), "--out", s(&replay)]);
    let arrived = info(&replay)["frames"].as_u64().unwrap();
    assert!(arrived > 50, "only {arrived} frames arrived in 2.6 s");
    assert!(frames + 105 >= arrived && frames <= arrived, "{frames} frames kept of {arrived} that arrived");
    // The host's threshold command reached the box and came back in its description.
    assert_eq!(i["stream"]["cameras"][0]["threshold"], 70, "{i}");
}

#[test]
fn a_port_that_vanishes_ends_the_recording_with_a_valid_file() {
    let d = dir("vanish");
    let (mut vbox, port) = start_box(&["--scene", "wand", "--frames", "3000", "--truth", s(&d.join("truth"))]);
    let out = d.join("vanished.mcap");
    let recorder = primas()
        .args(["record", "--port", &port, "--out", s(&out)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    vbox.kill().unwrap(); // the box is unplugged
    vbox.wait().unwrap();
    let mut recorder = recorder;
    let status = wait_for(&mut recorder, Duration::from_secs(10)).expect("the recorder did not notice the port going");
    let output = recorder.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("the port went away"), "{stdout}");
    let i = info(&out);
    assert!(i["truncated"].is_null(), "a cleanly ended file: {i}");
    assert!(i["frames"].as_u64().unwrap() > 50, "{i}");
}

#[test]
fn ctrl_c_ends_the_file_cleanly() {
    let d = dir("ctrlc");
    let (mut vbox, port) = start_box(&["--scene", "wand", "--frames", "3000", "--truth", s(&d.join("truth"))]);
    let out = d.join("interrupted.mcap");
    let raw = d.join("raw.bin");
    let mut recorder = primas()
        .args(["record", "--port", &port, "--out", s(&out), "--raw-out", s(&raw)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let sent = Command::new("kill").args(["-INT", &recorder.id().to_string()]).status().unwrap();
    assert!(sent.success());
    wait_for(&mut recorder, Duration::from_secs(10)).expect("Ctrl-C did not end the recording");
    let output = recorder.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).contains("interrupted"));
    let i = info(&out);
    assert!(i["truncated"].is_null(), "{i}");
    let frames = i["frames"].as_u64().unwrap();
    assert!(frames > 50, "{i}");
    // The raw bytes replay into the same frames (at least those the live log stored).
    let replay = d.join("replay.mcap");
    ok(&["record", "--input", s(&raw), "--out", s(&replay)]);
    assert!(info(&replay)["frames"].as_u64().unwrap() >= frames);
    let _ = vbox.kill();
    let _ = vbox.wait();
}

#[test]
fn the_demo_runs_end_to_end() {
    let d = dir("demo");
    let out = ok(&["demo", "--out", s(&d)]);
    for file in ["plate.mcap", "wand.mcap", "walk.mcap", "walk-tracks.mcap", "walk.c3d", "wand-cameras.json"] {
        assert!(d.join(file).exists(), "the demo did not write {file}:\n{out}");
    }
    // The wand cameras reconstruct the walk to better than a millimetre against the truth.
    let line = out.lines().find(|l| l.starts_with("reconstruct walk, wand cameras")).unwrap_or_else(|| panic!("{out}"));
    let rms: f64 = line.split(" mm RMS").next().and_then(|a| a.rsplit(' ').next()).unwrap().parse().unwrap();
    assert!(rms < 1.0, "{line}");
    assert!(out.contains("0 packets missing"), "{out}");
    // The walk comes out labelled: nearly every point named, and named right.
    let line = out.lines().find(|l| l.starts_with("label   walk")).unwrap_or_else(|| panic!("{out}"));
    let share = |after: &str| -> f64 {
        line.split(after)
            .next()
            .and_then(|a| a.rsplit([' ', '('].as_ref()).next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0.0)
    };
    assert!(share(" % of ") >= 99.5, "{line}");
    assert!(share(" % of them at their marker") >= 99.5, "{line}");
}

#[test]
fn a_marker_set_names_the_walk_and_its_rigid_bodies() {
    let d = dir("label");
    ok(&["simulate", "--scene", "walk", "--frames", "400", "--out", s(&d.join("walk.bin"))]);
    ok(&["record", "--input", s(&d.join("walk.bin")), "--out", s(&d.join("walk.mcap"))]);
    let cams = d.join("walk.truth/true-cameras.json");
    ok(&["reconstruct", s(&d.join("walk.mcap")), "--cameras", s(&cams), "--out", s(&d.join("tracks.mcap"))]);
    // The sim's truth is a labelled trial, as a lab's system exports one.
    let truth = d.join("walk.truth/markers.c3d");
    let created = ok(&["markerset", "create", s(&truth), "--seconds", "1", "--out", s(&d.join("set.json"))]);
    assert!(created.contains("marker set of 30 markers"), "{created}");
    let labelled = ok(&[
        "label",
        s(&d.join("tracks.mcap")),
        "--markerset",
        s(&d.join("set.json")),
        "--out",
        s(&d.join("labelled.mcap")),
    ]);
    let share: f64 = labelled.split(" %)").next().and_then(|a| a.rsplit('(').next()).unwrap().parse().unwrap();
    assert!(share >= 99.0, "{labelled}");
    // Named trajectories in the C3D, one per marker seen, and poses per rigid segment.
    ok(&["export", s(&d.join("labelled.mcap")), "--format", "csv", "--out", s(&d.join("labelled.csv"))]);
    let csv = std::fs::read_to_string(d.join("labelled.csv")).unwrap();
    // From and into protobuf track files (the names in the points' labels): the same file.
    let (tracks_pb, set, labelled_pb) = (d.join("tracks-pb.mcap"), d.join("set.json"), d.join("labelled-pb.mcap"));
    let walk = d.join("walk.mcap");
    ok(&["reconstruct", s(&walk), "--cameras", s(&cams), "--log-format", "protobuf", "--out", s(&tracks_pb)]);
    ok(&["label", s(&tracks_pb), "--markerset", s(&set), "--log-format", "protobuf", "--out", s(&labelled_pb)]);
    ok(&["export", s(&labelled_pb), "--format", "csv", "--out", s(&d.join("labelled-pb.csv"))]);
    assert!(
        std::fs::read_to_string(d.join("labelled-pb.csv")).unwrap() == csv,
        "labelled through protobuf, other names"
    );
    let truth_csv = std::fs::read_to_string(d.join("walk.truth/markers.csv")).unwrap();
    let truth: std::collections::HashMap<(u32, String), [f64; 3]> = truth_csv
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            let p = |i: usize| v[i].parse::<f64>().unwrap();
            ((v[0].parse().unwrap(), v[3].to_string()), [p(4), p(5), p(6)])
        })
        .collect();
    let (mut named, mut right) = (0, 0);
    for l in csv.lines().skip(1) {
        let v: Vec<&str> = l.split(',').collect();
        // Rigid bodies' origin and axis points are named too (segment1_O, …): not markers.
        if v[7].is_empty() || v[7].starts_with("segment") {
            continue;
        }
        named += 1;
        let t = truth[&(v[0].parse().unwrap(), v[7].to_string())];
        let e = (0..3).map(|k| (v[3 + k].parse::<f64>().unwrap() - t[k]).powi(2)).sum::<f64>().sqrt();
        right += usize::from(e < 0.01);
    }
    assert!(named > 0 && right as f64 >= 0.995 * f64::from(named), "{right} of {named} named points at their marker");
    ok(&["export", s(&d.join("labelled.mcap")), "--format", "c3d", "--out", s(&d.join("labelled.c3d"))]);
    let c3d = primas_host::c3d::read(&std::fs::read(d.join("labelled.c3d")).unwrap(), "labelled.c3d").unwrap();
    assert!(c3d.labels.iter().any(|l| l == "LASI") && c3d.labels.iter().any(|l| l == "LFHD"), "{:?}", c3d.labels);
    // Each rigid body as its origin and axis points, 100 mm apart.
    let (o, x) = (c3d.labels.iter().position(|l| l == "segment1_O"), c3d.labels.iter().position(|l| l == "segment1_X"));
    let (Some(o), Some(x)) = (o, x) else { panic!("no body points in {:?}", c3d.labels) };
    let row = c3d.positions.iter().find(|r| r[o].is_some()).unwrap();
    let axis = (0..3).map(|k| (row[o].unwrap()[k] - row[x].unwrap()[k]).powi(2)).sum::<f64>().sqrt();
    assert!((axis - 0.1).abs() < 1e-6, "{axis}");
    let filled = ok(&[
        "export",
        s(&d.join("labelled.mcap")),
        "--format",
        "csv",
        "--fill-gaps",
        "10",
        "--out",
        s(&d.join("filled.csv")),
    ]);
    assert!(filled.contains("samples from rigid segments"), "{filled}");
    let rows = |p: &str| std::fs::read_to_string(d.join(p)).unwrap().lines().count();
    assert!(rows("filled.csv") > rows("labelled.csv"), "{filled}");
    ok(&["export", s(&d.join("labelled.mcap")), "--format", "bodies", "--out", s(&d.join("bodies.csv"))]);
    let bodies = std::fs::read_to_string(d.join("bodies.csv")).unwrap();
    assert!(bodies.lines().count() > 400, "{}", bodies.lines().count());
    // A marker set that is not one fails with the field.
    std::fs::write(d.join("bad.json"), r#"{"format": "primas-markerset-1", "name": "x", "markers": ["A", "A"]}"#)
        .unwrap();
    let e = fails(&[
        "label",
        s(&d.join("tracks.mcap")),
        "--markerset",
        s(&d.join("bad.json")),
        "--out",
        s(&d.join("x.mcap")),
    ]);
    assert!(e.contains("markers[1]") && e.contains("named twice"), "{e}");
}
