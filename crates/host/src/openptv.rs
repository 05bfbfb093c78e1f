//! A track file as OpenPTV's results: per frame `rt_is.FRAME` (the points and the targets
//! each was made from) and `ptv_is.FRAME` (each point's links to the frames before and
//! after), so that OpenPTV's tools and the analyses written for them read primas' tracks.
//!
//! Positions go from the camera file's metres to OpenPTV's millimetres. Particles
//! (`reconstruct --particles`) keep the centres they were made from, so their `rt_is` lists
//! each camera's target (the centre's index in that camera's packet: for a recording
//! imported from OpenPTV's `_targets`, its row in that file); other track files keep only
//! how many cameras saw a point, and their targets are −1. A link joins a track's points in
//! consecutive frames, as OpenPTV's tracker links them.
//!
//! And back ([`import`]): OpenPTV's results as a track file, each point on the track its
//! `ptv_is` links give it, for `export`, `label`, `report` and Foxglove.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use primas_calib::formats::openptv_points::{
    CorrespondedPoint, LinkedParticle, read_ptv_is, read_rt_is, write_ptv_is, write_rt_is,
};
use primas_calib::{Camera, Vec3};

use crate::log::{self, LogWriter, PointsFrame, TrackedMarker};
use crate::record::LogFormat;

/// Targets a row of `rt_is` has at least: OpenPTV reads four.
const OPENPTV_CAMERAS: usize = 4;
/// Cameras beyond which a point's view is taken for a damaged file.
const MAX_CAMERAS: usize = 1024;

/// What [`export`] wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenptvExport {
    /// Frames, each an `rt_is` and a `ptv_is` file.
    pub frames: usize,
    /// Points over all frames.
    pub points: usize,
    /// Links to the next frame over all frames.
    pub links: usize,
    /// Points whose targets are listed (particles).
    pub with_targets: usize,
}

/// Writes `tracks`' frames as OpenPTV's `rt_is.FRAME` and `ptv_is.FRAME` in the folder
/// `dir` (made if missing), reading the file once, three frames at a time.
pub fn export(tracks: &Path, dir: &Path) -> Result<OpenptvExport> {
    std::fs::create_dir_all(dir).with_context(|| format!("making {}", dir.display()))?;
    let mut reader = log::LogReader::open(tracks)?;
    let mut cameras = 0;
    let (mut before, mut held): (Option<PointsFrame>, Option<PointsFrame>) = (None, None);
    let mut done = OpenptvExport::default();
    while let Some(entry) = reader.next_entry()? {
        match entry {
            log::Entry::Points(next) => {
                if let Some(frame) = held.take() {
                    write_frame(dir, before.as_ref(), &frame, Some(&next), cameras, &mut done)?;
                    before = Some(frame);
                }
                held = Some(next);
            }
            log::Entry::Stream(s) => cameras = cameras.max(s.cameras.len()),
            log::Entry::Cameras(c) => cameras = cameras.max(c.len()),
            _ => {}
        }
    }
    let Some(last) = held else { return Err(crate::tracks::no_points(tracks)) };
    write_frame(dir, before.as_ref(), &last, None, cameras, &mut done)?;
    Ok(done)
}

/// One frame's two files; `before` and `after` are the neighbouring frames in the file
/// (linked only when they are the frames just before and just after).
fn write_frame(
    dir: &Path,
    before: Option<&PointsFrame>,
    frame: &PointsFrame,
    after: Option<&PointsFrame>,
    cameras: usize,
    done: &mut OpenptvExport,
) -> Result<()> {
    let index_of = |f: Option<&PointsFrame>, number: Option<u32>| -> HashMap<u64, usize> {
        f.filter(|f| Some(f.frame) == number)
            .map(|f| f.points.iter().enumerate().map(|(i, p)| (p.track, i)).collect())
            .unwrap_or_default()
    };
    let previous = index_of(before, frame.frame.checked_sub(1));
    let next = index_of(after, frame.frame.checked_add(1));
    let columns = frame.points.iter().flat_map(|p| &p.views).map(|v| v[0] as usize + 1).max().unwrap_or(0);
    if columns > MAX_CAMERAS {
        anyhow::bail!(
            "frame {}: a point's centre is in camera {}, more cameras than any rig",
            frame.frame,
            columns - 1
        );
    }
    let columns = columns.max(cameras).max(OPENPTV_CAMERAS);
    let mm = |p: &[f64; 3]| Vec3::new(p[0], p[1], p[2]) * 1000.0;
    let mut corresponded = Vec::with_capacity(frame.points.len());
    let mut linked = Vec::with_capacity(frame.points.len());
    for (i, p) in frame.points.iter().enumerate() {
        let mut targets = vec![None; columns];
        for v in &p.views {
            targets[v[0] as usize] = Some(v[1] as usize);
        }
        done.with_targets += usize::from(!p.views.is_empty());
        corresponded.push(CorrespondedPoint { id: i as i64 + 1, position_mm: mm(&p.position), targets });
        let link = LinkedParticle {
            prev: previous.get(&p.track).copied(),
            next: next.get(&p.track).copied(),
            position_mm: mm(&p.position),
        };
        done.links += usize::from(link.next.is_some());
        linked.push(link);
    }
    write_rt_is(&dir.join(format!("rt_is.{}", frame.frame)), &corresponded)?;
    write_ptv_is(&dir.join(format!("ptv_is.{}", frame.frame)), &linked)?;
    done.frames += 1;
    done.points += frame.points.len();
    Ok(())
}

/// What [`import`] read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenptvImport {
    /// Frames: `rt_is` files.
    pub frames: usize,
    /// Points over all frames.
    pub points: usize,
    /// Tracks the links make (a point without a link to the frame before starts one).
    pub tracks: usize,
    /// Frames without a `ptv_is` beside their `rt_is` (their points start tracks).
    pub unlinked_frames: usize,
}

/// OpenPTV's results in the folder `dir` as a track file at `out`: every `rt_is.FRAME` (mm,
/// to metres), each point on the track its `ptv_is.FRAME` link to the frame before gives it,
/// its targets kept as its views; timestamps from the frame numbers at `rate_hz`.
pub fn import(dir: &Path, cameras: &[Camera], rate_hz: f64, out: &Path, format: LogFormat) -> Result<OpenptvImport> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        bail!("the frame rate {rate_hz} must be a positive number of Hz");
    }
    let mut frames: Vec<u32> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok()?.file_name().to_str()?.strip_prefix("rt_is.")?.parse().ok())
        .collect();
    frames.sort_unstable();
    let Some(&first) = frames.first() else {
        bail!("{}: no OpenPTV results (rt_is.FRAME files)", dir.display());
    };
    let mut writer = LogWriter::create(out)?;
    let mut frames_out = crate::tracks::TrackFrames::new(format);
    let stream = crate::import::stream_info(cameras, rate_hz, "openptv-results", dir)?;
    log::write_rig(&mut writer, Some(&stream), Some(cameras), 0)?;
    let mut done = OpenptvImport::default();
    // The previous frame's number and its points' tracks.
    let mut before: Option<(u32, Vec<u64>)> = None;
    for frame in frames {
        let rt_is = dir.join(format!("rt_is.{frame}"));
        let points = read_rt_is(&rt_is)?;
        let ptv_is = dir.join(format!("ptv_is.{frame}"));
        let links = if ptv_is.is_file() {
            let links = read_ptv_is(&ptv_is)?;
            if links.len() != points.len() {
                bail!(
                    "{}: {} particles, but {} has {} points",
                    ptv_is.display(),
                    links.len(),
                    rt_is.display(),
                    points.len()
                );
            }
            Some(links)
        } else {
            done.unlinked_frames += 1;
            None
        };
        let previous = before.as_ref().filter(|(number, _)| number + 1 == frame).map(|(_, tracks)| tracks);
        let mut tracks = Vec::with_capacity(points.len());
        let mut markers = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            let linked = links.as_ref().and_then(|l| l[i].prev).and_then(|j| previous?.get(j).copied());
            let track = linked.unwrap_or_else(|| {
                done.tracks += 1;
                done.tracks as u64
            });
            tracks.push(track);
            let views: Vec<[u32; 2]> = p
                .targets
                .iter()
                .enumerate()
                .filter_map(|(c, t)| Some([u32::try_from(c).ok()?, u32::try_from((*t)?).ok()?]))
                .collect();
            markers.push(TrackedMarker {
                track,
                position: (p.position_mm / 1000.0).into(),
                rms_px: 0.0,
                cameras: views.len(),
                label: None,
                views,
            });
        }
        let timestamp_us = (f64::from(frame - first) * 1e6 / rate_hz).round() as u64;
        done.frames += 1;
        done.points += markers.len();
        frames_out.write(&mut writer, &PointsFrame { frame, timestamp_us, points: markers }, true)?;
        writer.flush_if_due()?;
        before = Some((frame, tracks));
    }
    writer.finish()?;
    Ok(done)
}
