//! The scaling table of studio-scale reconstruction: the cost of one frame against cameras
//! (6, 12, 24, 40 on a ring, 2048 × 1088) and markers (30, 100, 200, 400 moving through a
//! 4 m volume), for correspondence + triangulation + tracking (`Tracker::process` once the
//! tracks run: predictions claim most centres; again on two threads, the speed-up printed and
//! the reports checked equal) and for correspondence alone (`Matcher::frame`, no
//! predictions), with the exponents of a least-squares fit `cost ∝ camerasᵃ · markersᵇ`. Each
//! point is scored against the simulation's truth.
//!
//! Run: `cargo bench -p primas-recon --bench scaling` (`-- 40x200` for one configuration,
//! `-- --tracked-only` without the correspondence alone, `-- --frames=N`: to profile them;
//! `-- --studio=4` for the studio instead: 4 people walking with hand markers among 40
//! cameras on two rings, 500 Hz, every body occluding). `SCALING_DEBUG=1` names the markers
//! that are not on exactly one track. `-- --studio=4 --every=K` also tracks only every K-th
//! frame, as the live view does when it falls behind.

use std::f64::consts::TAU;
use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use std::collections::BTreeSet;

use primas_recon::{CorrespondOptions, Matcher, Point, Tracker, TrackerOptions};
use primas_sim::scene::{Frame, Scene};
use primas_sim::{Observation, ObserveSettings, Rig, RingLayout, Sensor, Volume, Walkers, walkers_scene};
use rand::{Rng, SeedableRng};

/// `markers` markers, each swinging on its own ellipse (0.1–0.3 m, 0.2–1 Hz) about a point of
/// the volume's middle, for `frames` frames at 500 Hz.
fn swarm(volume: &Volume, markers: usize, frames: usize, seed: u64) -> Scene {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let h = volume.height();
    let paths: Vec<[f64; 9]> = (0..markers)
        .map(|_| {
            [
                volume.centre.x + rng.random_range(-0.3..0.3) * h,
                volume.centre.y + rng.random_range(-0.3..0.3) * h,
                rng.random_range(0.2..0.8) * h,
                rng.random_range(0.1..0.3),
                rng.random_range(0.1..0.3),
                rng.random_range(0.05..0.15),
                rng.random_range(0.2..1.0),
                rng.random_range(0.0..TAU),
                rng.random_range(0.0..TAU),
            ]
        })
        .collect();
    let rate_hz = 500.0;
    let frames = (0..frames)
        .map(|i| {
            let t = i as f64 / rate_hz;
            let markers = paths
                .iter()
                .map(|&[x, y, z, ax, ay, az, f, p, q]| {
                    let w = TAU * f * t;
                    Some(Vector3::new(x + ax * (w + p).cos(), y + ay * (w + p).sin(), z + az * (w + q).sin()))
                })
                .collect();
            Frame { markers, occluders: Vec::new(), normals: vec![None; paths.len()] }
        })
        .collect();
    Scene {
        name: "swarm".into(),
        rate_hz,
        marker_names: (0..markers).map(|m| format!("m{m}")).collect(),
        marker_radius: vec![0.007; markers],
        frames,
    }
}

/// Frames a tracker runs before the other takes its turn (see [`measure`]).
const BLOCK_FRAMES: usize = 25;

/// The marker more than half of a point's views are images of, and how many views are not.
fn marker_of(point: &Point, truth: &[Vec<Observation>]) -> Option<(usize, usize)> {
    let markers: Vec<usize> =
        point.views.iter().filter_map(|&(c, k)| truth.get(c).and_then(|o| o.get(k)).map(|o| o.marker)).collect();
    let of = |m: usize| markers.iter().filter(|&&n| n == m).count();
    let (m, n) = markers.iter().map(|&m| (m, of(m))).max_by_key(|&(m, n)| (n, std::cmp::Reverse(m)))?;
    (2 * n > point.views.len()).then_some((m, point.views.len() - n))
}

/// Points scored against the simulation's truth: markers seen by two or more cameras that
/// have a point made mostly of their own images; ghosts (points with no such marker, or a
/// marker's second point); and views taken from another marker (two images within the
/// tolerance of each other in one camera).
#[derive(Default)]
struct Tally {
    visible: usize,
    found: usize,
    points: usize,
    ghosts: usize,
    views: usize,
    foreign_views: usize,
}

impl Tally {
    fn frame<'p>(&mut self, points: impl Iterator<Item = &'p Point>, truth: &[Vec<Observation>], markers: usize) {
        let mut cameras = vec![0usize; markers];
        for o in truth.iter().flatten() {
            cameras[o.marker] += 1;
        }
        self.visible += cameras.iter().filter(|&&n| n >= 2).count();
        let mut found = vec![false; markers];
        for point in points {
            self.points += 1;
            self.views += point.views.len();
            match marker_of(point, truth) {
                Some((m, foreign)) if !found[m] => {
                    found[m] = true;
                    self.foreign_views += foreign;
                }
                _ => self.ghosts += 1,
            }
        }
        self.found += found.iter().filter(|&&f| f).count();
    }

    fn found_percent(&self) -> f64 {
        100.0 * self.found as f64 / self.visible.max(1) as f64
    }

    fn ghost_percent(&self) -> f64 {
        100.0 * self.ghosts as f64 / self.points.max(1) as f64
    }

    fn foreign_percent(&self) -> f64 {
        100.0 * self.foreign_views as f64 / self.views.max(1) as f64
    }
}

/// Least squares `ln cost = c + a ln cameras + b ln markers`: `(a, b)`.
fn fit(rows: &[(f64, f64, f64)]) -> (f64, f64) {
    let (mut ata, mut atb) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
    for &(cams, markers, cost) in rows {
        let x = Vector3::new(1.0, cams.ln(), markers.ln());
        ata += x * x.transpose();
        atb += x * cost.ln();
    }
    let p = ata.try_inverse().map_or(Vector3::zeros(), |inv| inv * atb);
    (p.y, p.z)
}

/// One configuration measured: costs per frame (seconds) and the scores against the truth.
struct Measured {
    frames: usize,
    seen_per_camera: f64,
    tracked: f64,
    tracked_2: f64,
    alone: f64,
    points: f64,
    alone_points: f64,
    tally: Tally,
    alone_tally: Tally,
    /// Markers found on exactly one track over the run.
    one_track: usize,
    /// Markers found at all (on one track or more).
    tracked_markers: usize,
    /// Markers seen by two cameras or more in some frame.
    visible_markers: usize,
    /// FNV-1a over the tracked frames' points (track, views, position bits): a faster search
    /// that finds the same points prints the same.
    fingerprint: u64,
}

/// FNV-1a of `words`' little-endian bytes.
fn fingerprint(words: impl Iterator<Item = u64>) -> u64 {
    words
        .flat_map(u64::to_le_bytes)
        .fold(0xcbf2_9ce4_8422_2325, |h, byte| (h ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3))
}

/// Tracks (one thread, then two: the reports must be equal) and matches `scene` as `rig`
/// sees it, scoring every frame after the first two against the truth.
fn measure(rig: &Rig, scene: &Scene, options: CorrespondOptions, alone_frames: usize) -> Measured {
    let frames = scene.frames.len();
    let markers = scene.marker_count();
    let obs = primas_sim::observe_scene(rig, scene, &ObserveSettings::default(), 1);
    let centres: Vec<Vec<Vec<Vector2<f64>>>> =
        obs.iter().map(|f| f.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect()).collect();
    // The first frames start the tracks from correspondence alone (measured below): the
    // tracked cost is that of the frames after them.
    let warm_up = 2;
    // One thread and two track the same frames in alternating blocks, each timed: this
    // machine's speed drifts by a third over seconds, and a ratio of two runs minutes apart
    // measured the drift as much as the threads.
    let tracker = |threads: usize| {
        let mut options = options;
        options.threads = threads;
        let mut tracker = Tracker::new(
            &rig.cameras,
            TrackerOptions { correspond: options, ..TrackerOptions::at_rate(scene.rate_hz) },
        );
        for frame in &centres[..warm_up] {
            tracker.process(frame);
        }
        tracker
    };
    let (mut one, mut two) = (tracker(1), tracker(2));
    let (mut reports, mut reports_2) = (Vec::new(), Vec::new());
    let (mut tracked, mut tracked_2) = (0.0, 0.0);
    for block in centres[warm_up..].chunks(BLOCK_FRAMES) {
        let t = Instant::now();
        reports.extend(block.iter().map(|frame| one.process(frame)));
        tracked += t.elapsed().as_secs_f64();
        let t = Instant::now();
        reports_2.extend(block.iter().map(|frame| two.process(frame)));
        tracked_2 += t.elapsed().as_secs_f64();
    }
    let (tracked, tracked_2) = (tracked / (frames - warm_up) as f64, tracked_2 / (frames - warm_up) as f64);
    let mut tally = Tally::default();
    let mut tracks_of: Vec<BTreeSet<u64>> = vec![BTreeSet::new(); markers];
    for (report, truth) in reports.iter().zip(&obs[warm_up..]) {
        tally.frame(report.points.iter().map(|p| &p.point), truth, markers);
        for p in &report.points {
            if let Some((m, _)) = marker_of(&p.point, truth) {
                tracks_of[m].insert(p.track);
            }
        }
    }
    if std::env::var_os("SCALING_DEBUG").is_some() {
        // The markers the tracking breaks or misses, with the runs of frames in which fewer
        // than two cameras see them.
        for m in 0..markers {
            let views: Vec<usize> =
                obs[warm_up..].iter().map(|f| f.iter().filter(|c| c.iter().any(|o| o.marker == m)).count()).collect();
            let hidden: Vec<usize> = views.split(|&v| v >= 2).map(<[usize]>::len).filter(|&n| n > 0).collect();
            if tracks_of[m].len() != 1 && views.iter().any(|&v| v >= 2) {
                eprintln!("{}: {} tracks, hidden for {hidden:?} frames", scene.marker_names[m], tracks_of[m].len());
            }
        }
    }
    assert!(reports_2 == reports, "two threads changed the reports");
    let matcher = Matcher::new(&rig.cameras, options);
    let alone_frames = alone_frames.min(frames);
    let t = Instant::now();
    let alone_found: Vec<Vec<Point>> =
        centres.iter().take(alone_frames).map(|frame| matcher.frame(frame, &[])).collect();
    let alone = t.elapsed().as_secs_f64() / alone_frames.max(1) as f64;
    let mut alone_tally = Tally::default();
    for (found, truth) in alone_found.iter().zip(&obs) {
        alone_tally.frame(found.iter(), truth, markers);
    }
    let fingerprint = fingerprint(reports.iter().flat_map(|r| &r.points).flat_map(|p| {
        let views = p.point.views.iter().flat_map(|&(c, k)| [c as u64, k as u64]);
        std::iter::once(p.track).chain(views).chain(p.point.triangulated.position.iter().map(|x| x.to_bits()))
    }));
    Measured {
        fingerprint,
        frames,
        seen_per_camera: centres.iter().flatten().map(Vec::len).sum::<usize>() as f64
            / (frames * rig.cameras.len()) as f64,
        tracked,
        tracked_2,
        alone,
        points: reports.iter().map(|r| r.points.len()).sum::<usize>() as f64 / (frames - warm_up) as f64,
        alone_points: alone_found.iter().map(Vec::len).sum::<usize>() as f64 / alone_frames.max(1) as f64,
        tally,
        alone_tally,
        one_track: tracks_of.iter().filter(|t| t.len() == 1).count(),
        tracked_markers: tracks_of.iter().filter(|t| !t.is_empty()).count(),
        visible_markers: (0..markers)
            .filter(|&m| {
                obs[warm_up..].iter().any(|f| f.iter().filter(|c| c.iter().any(|o| o.marker == m)).count() >= 2)
            })
            .count(),
    }
}

const HEADER: [&str; 2] = [
    "cameras markers  seen/cam  tracked 2 thr.   alone  points  points  found %  ghost % swapped  found %  ghost % swapped  one track (found, visible)",
    "                                                   (tracked, alone: a frame)   (tracked: % points, % views)    (alone)",
];

fn print_row(cams: usize, markers: usize, m: &Measured) {
    println!(
        "{cams:>7} {markers:>7} {:>9.1} {:>8.0} {:>5.2}× {:>6.0} {:>7.1} {:>7.1} {:>8.2} {:>7.3} {:>7.3} {:>7.2} {:>7.3} {:>7.3} {:>5}/{} of {}   ({} frames, fingerprint {:016x})",
        m.seen_per_camera,
        m.tracked * 1e6,
        m.tracked / m.tracked_2,
        m.alone * 1e6,
        m.points,
        m.alone_points,
        m.tally.found_percent(),
        m.tally.ghost_percent(),
        m.tally.foreign_percent(),
        m.alone_tally.found_percent(),
        m.alone_tally.ghost_percent(),
        m.alone_tally.foreign_percent(),
        m.one_track,
        m.tracked_markers,
        m.visible_markers,
        m.frames,
        m.fingerprint,
    );
}

/// The studio: `people` walkers with hand markers (48 markers each, hands 1.7 cm apart)
/// among 40 cameras on a high and a low ring, at 500 Hz, every body occluding.
fn studio(people: usize, frames: usize, options: CorrespondOptions, alone_frames: usize) {
    // A 5 m × 5 m floor, 2 m high: the cameras aim at its centre, 1 m up.
    let volume = Volume { centre: Vector3::new(0.0, 0.0, 1.0), half_size: Vector3::new(2.5, 2.5, 1.0) };
    let mut sensor = Sensor::modern(60.0);
    sensor.rate_hz = 500.0;
    let high = RingLayout { radius: 4.0, height: 2.8, ..RingLayout::default() };
    let low = RingLayout { radius: 4.0, height: 0.5, ..RingLayout::default() };
    let rig = Rig::around_rings(40, sensor, &volume, &[high, low], 1);
    let walkers = Walkers { people, hands: true, path_radius: 1.2 };
    let scene = walkers_scene(&volume, &walkers, frames, sensor.rate_hz, 7);
    println!("studio: {people} people walking with hand markers, 40 cameras on two rings (2.8 m and 0.5 m), 500 Hz");
    let m = measure(&rig, &scene, options, alone_frames);
    print_row(40, scene.marker_count(), &m);
    machine_ceiling();
    if let Some(every) = std::env::args().find_map(|a| a.strip_prefix("--every=")?.parse::<usize>().ok()) {
        every_kth(&rig, &scene, options, every.max(1));
    }
}

/// What two threads give a task with nothing to share, on this machine and in this run: 40
/// pieces of pure arithmetic of about 25 µs each (a tracked studio frame's size), timed on
/// one thread and on a pool of two in turn, 200 times: each burst reaches the pool after a
/// millisecond of the caller's own work, as a tracker's frames reach `Matcher::frame`'s pool.
/// The `2 thr.` column's ceiling. On this VM it is 1.1–1.3× where the same bursts back to
/// back scale 1.8–1.9×: after the caller's millisecond the pool's threads are asleep, and
/// each burst wakes them. Phases inside one burst scale nearly fully (a frame-shaped probe
/// of sequential and parallel phases in one `install`: 3.3 ms on two threads against 4.8 ms
/// on one, 3.0 ms ideal); keeping the second thread spinning through a frame
/// (`rayon::yield_now`) gained nothing on the studio.
fn machine_ceiling() {
    use rayon::prelude::*;
    fn piece(seed: usize) -> f64 {
        let mut x = seed as f64 * 1e-3 + 1.0;
        for i in 0..2_500 {
            x = (x * 1.000_001 + f64::from(i) * 1e-9).sqrt() + 0.5;
        }
        x
    }
    let Ok(pool) = rayon::ThreadPoolBuilder::new().num_threads(2).build() else { return };
    let (mut one, mut two, mut sum) = (0.0, 0.0, 0.0);
    for round in 0..200 {
        let t = Instant::now();
        sum += (0..40).map(|k| piece(k + round)).sum::<f64>();
        one += t.elapsed().as_secs_f64();
        let t = Instant::now();
        sum += pool.install(|| (0..40).into_par_iter().map(|k| piece(k + round)).sum::<f64>());
        two += t.elapsed().as_secs_f64();
    }
    // The same bursts back to back, the second thread never idle for long.
    let t = Instant::now();
    for round in 0..200 {
        sum += pool.install(|| (0..40).into_par_iter().map(|k| piece(k + round)).sum::<f64>());
    }
    let back_to_back = t.elapsed().as_secs_f64();
    println!(
        "this machine, 40 pieces of {:.0} µs with nothing shared: {:.2}× on two threads taking turns with one (the \
         ceiling of `2 thr.`), {:.2}× back to back ({sum:.0})",
        one / 200.0 / 40.0 * 1e6,
        one / two,
        one / back_to_back
    );
}

/// Tracks only every `every`-th frame by its number, as the live view does when it falls
/// behind (`Tracker::process_frame`): the cost of such a frame and what is found in it.
fn every_kth(rig: &Rig, scene: &Scene, options: CorrespondOptions, every: usize) {
    let obs = primas_sim::observe_scene(rig, scene, &ObserveSettings::default(), 1);
    let mut tracker =
        Tracker::new(&rig.cameras, TrackerOptions { correspond: options, ..TrackerOptions::at_rate(scene.rate_hz) });
    let (mut took, mut tally, mut processed) = (0.0, Tally::default(), 0usize);
    for (f, truth) in obs.iter().enumerate().step_by(every) {
        let centres: Vec<Vec<Vector2<f64>>> = truth.iter().map(|c| c.iter().map(|o| o.pixel).collect()).collect();
        let t = Instant::now();
        let report = tracker.process_frame(f as u64, &centres);
        // The first frames start the tracks from correspondence alone.
        if f >= 2 * every {
            took += t.elapsed().as_secs_f64();
            processed += 1;
            tally.frame(report.points.iter().map(|p| &p.point), truth, scene.marker_count());
        }
    }
    let (found, ghosts) = (tally.found_percent(), tally.ghost_percent());
    println!(
        "every {every}th frame tracked: {:.0} µs a frame (one core), {found:.2} % found, {ghosts:.3} % ghosts ({processed} frames)",
        took / processed.max(1) as f64 * 1e6
    );
}

fn main() {
    // `CAMERASxMARKERS` arguments pick configurations (cargo passes `--bench` too).
    let only: Vec<(usize, usize)> = std::env::args()
        .skip(1)
        .filter_map(|a| {
            let (c, m) = a.split_once('x')?;
            Some((c.parse().ok()?, m.parse().ok()?))
        })
        .collect();
    let tracked_only = std::env::args().any(|a| a == "--tracked-only");
    let frames_given: Option<usize> = std::env::args().find_map(|a| a.strip_prefix("--frames=")?.parse().ok());
    let studio_people: Option<usize> = std::env::args().find_map(|a| a.strip_prefix("--studio=")?.parse().ok());
    let options = CorrespondOptions::for_noise(0.1);
    let alone_frames = if tracked_only { 0 } else { 20 };
    println!(
        "cost per frame, µs, one core (tracked: Tracker::process once the tracks run; alone: Matcher::frame without predictions)"
    );
    if let Some(people) = studio_people {
        println!("{}\n{}", HEADER[0], HEADER[1]);
        studio(people, frames_given.unwrap_or(1000).max(3), options, alone_frames);
        return;
    }
    println!("{}\n{}", HEADER[0], HEADER[1]);
    let volume = Volume::cube_on_floor(4.0);
    let (mut tracked_rows, mut alone_rows) = (Vec::new(), Vec::new());
    for cams in [6usize, 12, 24, 40] {
        let rig = Rig::around(cams, Sensor::modern(60.0), &volume, RingLayout::default(), 1);
        for markers in [30usize, 100, 200, 400] {
            if !only.is_empty() && !only.contains(&(cams, markers)) {
                continue;
            }
            // Fewer frames where a frame costs more: each configuration about a second.
            let frames = frames_given.unwrap_or((400_000 / (cams * markers)).clamp(20, 500)).max(3);
            let m = measure(&rig, &swarm(&volume, markers, frames, 7), options, alone_frames);
            print_row(cams, markers, &m);
            tracked_rows.push((cams as f64, markers as f64, m.tracked));
            alone_rows.push((cams as f64, markers as f64, m.alone));
        }
    }
    if tracked_rows.len() < 3 {
        return;
    }
    let (a, b) = fit(&tracked_rows);
    println!("tracked: cost ∝ cameras^{a:.2} · markers^{b:.2}");
    let (a, b) = fit(&alone_rows);
    println!("alone:   cost ∝ cameras^{a:.2} · markers^{b:.2}");
    machine_ceiling();
}
