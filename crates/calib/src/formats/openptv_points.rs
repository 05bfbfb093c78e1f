//! OpenPTV's per-frame point files, both ways: a camera's detections (`camN.FRAME_targets`),
//! the frame's 3D correspondences (`rt_is.FRAME`) and its particles' links to the frames
//! before and after (`ptv_is.FRAME`), so that a project can move between OpenPTV and primas
//! at any step.
//!
//! `_targets`: a count, then one line per target `pnr x y n nx ny sum_grey tnr` (pixels,
//! OpenPTV's image coordinates, which are ours: column, row from the top-left pixel's centre).
//! `rt_is`: a count, then `id X Y Z t1 … tC` per point (mm; `tK` the target's index in camera
//! K's `_targets`, −1 where that camera has none). `ptv_is`: a count, then `prev next X Y Z`
//! per point, in the order of the same frame's `rt_is` (the indices of its particle in the
//! previous and the next frame's files; −1 and −2: none).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::number_named_by;
use crate::camera::Vec3;
use crate::file::{CameraFileError, write_atomically};

/// How far OpenPTV's pixel coordinates are from primas': OpenPTV counts from the first
/// pixel's corner, primas (as OpenCV) from its centre, so a pixel's centre is at `(i + 0.5, j +
/// 0.5)` there and `(i, j)` here. Its files' pixels (`_targets`, `man_ori.dat`) and cameras
/// (`.ori` + `ptv.par`) are moved by it as they are read and written, so that they meet
/// primas' own detections and cameras without a half-pixel bias.
pub const OPENPTV_PIXEL_OFFSET: f64 = 0.5;

/// One detection of an OpenPTV `_targets` file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// The target's number in the file (OpenPTV's `pnr`).
    pub number: i64,
    /// Centre, pixels, in primas' convention (the file's value − [`OPENPTV_PIXEL_OFFSET`]).
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// Area and extent, pixels.
    pub pixels: u32,
    /// Extent in x, pixels.
    pub width: u32,
    /// Extent in y, pixels.
    pub height: u32,
    /// Sum of grey values over the blob.
    pub sum_grey: f64,
    /// The 3D point it belongs to (`tnr`, −1: none).
    pub point: i64,
}

/// One 3D point of an OpenPTV `rt_is` file.
#[derive(Clone, Debug, PartialEq)]
pub struct CorrespondedPoint {
    /// OpenPTV's point number (from 1).
    pub id: i64,
    /// Position, mm.
    pub position_mm: Vec3,
    /// Per camera, the index of its target in that camera's `_targets` (`None`: not seen).
    pub targets: Vec<Option<usize>>,
}

/// The lines after the count, checked against it.
fn rows<'a>(path: &Path, text: &'a str) -> Result<Vec<(usize, Vec<&'a str>)>, CameraFileError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, first)) = lines.next() else { return Err(CameraFileError::new(path, None, "empty")) };
    let count = first
        .trim()
        .parse::<usize>()
        .map_err(|_| CameraFileError::new(path, Some("line 1".into()), format!("{first:?} is not a count")))?;
    let rows: Vec<(usize, Vec<&str>)> = lines.map(|(i, l)| (i + 1, l.split_whitespace().collect())).collect();
    if rows.len() != count {
        return Err(CameraFileError::new(
            path,
            Some("line 1".into()),
            format!("says {count} rows, the file has {}", rows.len()),
        ));
    }
    Ok(rows)
}

/// Reads a `_targets` file.
pub fn read_targets(path: &Path) -> Result<Vec<Target>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    targets(path, &text)
}

/// [`read_targets`] on the file's text; `path` names it in errors.
pub fn targets(path: &Path, text: &str) -> Result<Vec<Target>, CameraFileError> {
    rows(path, text)?
        .into_iter()
        .map(|(line, v)| {
            let at = |k: usize| format!("line {line}, column {}", k + 1);
            if v.len() != 8 {
                return Err(CameraFileError::new(
                    path,
                    Some(format!("line {line}")),
                    format!("{} columns, 8 expected (pnr x y n nx ny sum_grey tnr)", v.len()),
                ));
            }
            let value = |k: usize| number_named_by(v[k], path, || at(k));
            let whole = |k: usize| -> Result<i64, CameraFileError> {
                let x = value(k)?;
                if x.fract() == 0.0 && x.abs() < 1e15 {
                    Ok(x as i64)
                } else {
                    Err(CameraFileError::new(path, Some(at(k)), format!("{x} is not a whole number")))
                }
            };
            let count = |k: usize| -> Result<u32, CameraFileError> {
                u32::try_from(whole(k)?)
                    .map_err(|_| CameraFileError::new(path, Some(at(k)), format!("{} must not be negative", v[k])))
            };
            Ok(Target {
                number: whole(0)?,
                x: value(1)? - OPENPTV_PIXEL_OFFSET,
                y: value(2)? - OPENPTV_PIXEL_OFFSET,
                pixels: count(3)?,
                width: count(4)?,
                height: count(5)?,
                sum_grey: value(6)?,
                point: whole(7)?,
            })
        })
        .collect()
}

/// One frame of a sequence's detections: its number and, per camera, its `_targets` file
/// (`None`: that camera has none for the frame).
pub type TargetsFrame = (u32, Vec<Option<PathBuf>>);

/// Where a sequence's `_targets` files are, frame by frame (ascending) for `cameras` cameras,
/// as OpenPTV names them: `{base}{frame}_targets`, the frame of at least four digits in
/// liboptv's `read_targets` (`cam1.0007_targets`), as printed in older versions'.
///
/// `path` is one of:
/// - the project's `parameters/sequence.par`, or the project folder holding it: its first
///   `cameras` lines are the cameras' bases (relative to the project, such as `img/cam1.`),
///   then the first and last frame;
/// - a folder of `_targets` files, each named by a camera's prefix and the frame's number,
///   the prefix's last number its camera, counted from 1 (`cam1.`, `Cam2_`, `img/c3-`) or from
///   0. Prefixes that do not tell their cameras apart so (`left.`, `right.`) are an error
///   naming them: `sequence.par` says which is which.
///
/// Frames with no file at all are left out.
pub fn find_targets(path: &Path, cameras: usize) -> Result<Vec<TargetsFrame>, CameraFileError> {
    if path.file_name().is_some_and(|n| n == "sequence.par") {
        let project = path.parent().and_then(Path::parent).unwrap_or(Path::new("."));
        return targets_of_sequence(path, project, cameras);
    }
    let par = path.join("parameters").join("sequence.par");
    if par.is_file() {
        return targets_of_sequence(&par, path, cameras);
    }
    targets_in_folder(path, cameras)
}

/// [`find_targets`] from `sequence.par`.
fn targets_of_sequence(par: &Path, project: &Path, cameras: usize) -> Result<Vec<TargetsFrame>, CameraFileError> {
    let text = std::fs::read_to_string(par).map_err(|e| CameraFileError::new(par, None, e.to_string()))?;
    let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    if lines.len() < cameras + 2 {
        return Err(CameraFileError::new(
            par,
            None,
            format!("{} lines; {cameras} cameras' bases and the first and last frame expected", lines.len()),
        ));
    }
    let frame = |i: usize, what: &str| {
        lines[i].parse::<u32>().map_err(|_| {
            CameraFileError::new(
                par,
                Some(format!("line {} ({what})", i + 1)),
                format!("{:?} is not a frame", lines[i]),
            )
        })
    };
    let (first, last) = (frame(cameras, "first frame")?, frame(cameras + 1, "last frame")?);
    if last < first {
        return Err(CameraFileError::new(par, None, format!("the last frame {last} is before the first {first}")));
    }
    let bases = &lines[..cameras];
    let frames: Vec<TargetsFrame> = (first..=last)
        .map(|f| {
            let files = bases.iter().map(|b| {
                [format!("{b}{f:04}_targets"), format!("{b}{f}_targets")]
                    .into_iter()
                    .map(|n| project.join(n))
                    .find(|p| p.is_file())
            });
            (f, files.collect::<Vec<_>>())
        })
        .filter(|(_, files)| files.iter().any(Option::is_some))
        .collect();
    if frames.is_empty() {
        let expected = project.join(format!("{}{first}_targets", bases.first().copied().unwrap_or("")));
        return Err(CameraFileError::new(
            par,
            None,
            format!(
                "none of its {} frames' _targets files exist (the first: {})",
                last - first + 1,
                expected.display()
            ),
        ));
    }
    Ok(frames)
}

/// [`find_targets`] in a folder of `_targets` files.
fn targets_in_folder(dir: &Path, cameras: usize) -> Result<Vec<TargetsFrame>, CameraFileError> {
    let entries = std::fs::read_dir(dir).map_err(|e| CameraFileError::new(dir, None, e.to_string()))?;
    // (prefix, frame, path) of each file named PREFIX FRAME _targets.
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| CameraFileError::new(dir, None, e.to_string()))?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else { continue };
        let Some(stem) = name.strip_suffix("_targets") else { continue };
        let prefix = stem.trim_end_matches(|c: char| c.is_ascii_digit());
        let (Ok(frame), false) = (stem[prefix.len()..].parse::<u32>(), prefix.is_empty()) else { continue };
        files.push((prefix.to_string(), frame, path));
    }
    if files.is_empty() {
        return Err(CameraFileError::new(
            dir,
            None,
            "no OpenPTV _targets files (PREFIX FRAME _targets, such as cam1.10001_targets), and no parameters/sequence.par",
        ));
    }
    let mut prefixes: Vec<String> = files.iter().map(|(p, _, _)| p.clone()).collect();
    prefixes.sort_unstable();
    prefixes.dedup();
    let camera_of = cameras_of_prefixes(&prefixes, cameras).ok_or_else(|| {
        CameraFileError::new(
            dir,
            None,
            format!(
                "_targets files of {} prefixes ({}) for {cameras} cameras: which is which camera cannot be told \
                 (a prefix's last number is its camera, from 1); give the project's parameters/sequence.par",
                prefixes.len(),
                prefixes.join(", ")
            ),
        )
    })?;
    let mut frames = std::collections::BTreeMap::<u32, Vec<Option<PathBuf>>>::new();
    for (prefix, frame, path) in files {
        let camera = camera_of[prefixes.binary_search(&prefix).unwrap_or(0)];
        frames.entry(frame).or_insert_with(|| vec![None; cameras])[camera] = Some(path);
    }
    Ok(frames.into_iter().collect())
}

/// Each prefix's camera (index from 0): its last number, counted from 1 or from 0; `None`
/// when the numbers do not tell the prefixes apart within `cameras`.
fn cameras_of_prefixes(prefixes: &[String], cameras: usize) -> Option<Vec<usize>> {
    let last_number = |p: &str| -> Option<usize> {
        let end = p.rfind(|c: char| c.is_ascii_digit())? + 1;
        let start = p[..end].rfind(|c: char| !c.is_ascii_digit()).map_or(0, |i| i + 1);
        p[start..end].parse().ok()
    };
    let numbers: Vec<usize> = prefixes.iter().map(|p| last_number(p)).collect::<Option<_>>()?;
    let mut distinct = numbers.clone();
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() != numbers.len() {
        return None;
    }
    if numbers.iter().all(|&n| (1..=cameras).contains(&n)) {
        Some(numbers.iter().map(|n| n - 1).collect())
    } else {
        numbers.iter().all(|&n| n < cameras).then_some(numbers)
    }
}

/// Reads an `rt_is` file.
pub fn read_rt_is(path: &Path) -> Result<Vec<CorrespondedPoint>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    rt_is(path, &text)
}

/// [`read_rt_is`] on the file's text; `path` names it in errors.
pub fn rt_is(path: &Path, text: &str) -> Result<Vec<CorrespondedPoint>, CameraFileError> {
    let rows = rows(path, text)?;
    let columns = rows.first().map_or(0, |(_, v)| v.len());
    if rows.iter().any(|(_, v)| v.len() != columns) || (!rows.is_empty() && columns < 6) {
        let (line, v) = rows.iter().find(|(_, v)| v.len() != columns || columns < 6).expect("a bad row");
        return Err(CameraFileError::new(
            path,
            Some(format!("line {line}")),
            format!("{} columns; every row needs id X Y Z and one target per camera (at least 2)", v.len()),
        ));
    }
    rows.into_iter()
        .map(|(line, v)| {
            let at = |k: usize| format!("line {line}, column {}", k + 1);
            let value = |k: usize| number_named_by(v[k], path, || at(k));
            let targets = (4..v.len())
                .map(|k| {
                    let t = value(k)?;
                    if t == -1.0 {
                        Ok(None)
                    } else if t >= 0.0 && t.fract() == 0.0 && t < 1e9 {
                        Ok(Some(t as usize))
                    } else {
                        Err(CameraFileError::new(path, Some(at(k)), format!("{t} is not a target index or -1")))
                    }
                })
                .collect::<Result<_, _>>()?;
            let id = value(0)?;
            Ok(CorrespondedPoint { id: id as i64, position_mm: Vec3::new(value(1)?, value(2)?, value(3)?), targets })
        })
        .collect()
}

/// Writes an `rt_is` file as OpenPTV does (3 decimals, −1 for an unseen camera).
pub fn write_rt_is(path: &Path, points: &[CorrespondedPoint]) -> Result<(), CameraFileError> {
    let mut text = String::new();
    let _ = writeln!(text, "{}", points.len());
    for p in points {
        let _ = write!(text, "{:4} {:9.3} {:9.3} {:9.3}", p.id, p.position_mm.x, p.position_mm.y, p.position_mm.z);
        for t in &p.targets {
            let _ = write!(text, " {:4}", t.map_or(-1, |t| t as i64));
        }
        text.push('\n');
    }
    write_atomically(path, &text)
}

/// One particle of a `ptv_is` file (OpenPTV's tracking result): its links, as indices into
/// the previous and the next frame's lists (`None`: no link), and its position, mm.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkedParticle {
    /// Its index in the previous frame's file.
    pub prev: Option<usize>,
    /// Its index in the next frame's file.
    pub next: Option<usize>,
    /// Position, mm.
    pub position_mm: Vec3,
}

/// Writes a `ptv_is` file as OpenPTV's tracker does (liboptv's `write_path_frame`): a count,
/// then `prev next X Y Z` per particle (mm, 3 decimals), −1 where there is no previous and −2
/// where there is no next.
pub fn write_ptv_is(path: &Path, particles: &[LinkedParticle]) -> Result<(), CameraFileError> {
    let mut text = String::new();
    let _ = writeln!(text, "{}", particles.len());
    for p in particles {
        let (prev, next) = (p.prev.map_or(-1, |i| i as i64), p.next.map_or(-2, |i| i as i64));
        let x = &p.position_mm;
        let _ = writeln!(text, "{prev:4} {next:4} {:10.3} {:10.3} {:10.3}", x.x, x.y, x.z);
    }
    write_atomically(path, &text)
}

/// Reads a `ptv_is` file (any negative link is none).
pub fn read_ptv_is(path: &Path) -> Result<Vec<LinkedParticle>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    ptv_is(path, &text)
}

/// [`read_ptv_is`] on the file's text; `path` names it in errors.
pub fn ptv_is(path: &Path, text: &str) -> Result<Vec<LinkedParticle>, CameraFileError> {
    rows(path, text)?
        .into_iter()
        .map(|(line, v)| {
            if v.len() != 5 {
                return Err(CameraFileError::new(
                    path,
                    Some(format!("line {line}")),
                    format!("{} columns, 5 expected (prev next X Y Z)", v.len()),
                ));
            }
            let at = |k: usize| format!("line {line}, column {}", k + 1);
            let value = |k: usize| number_named_by(v[k], path, || at(k));
            let link = |k: usize| -> Result<Option<usize>, CameraFileError> {
                let x = value(k)?;
                if x.fract() != 0.0 || x.abs() >= 1e9 {
                    return Err(CameraFileError::new(path, Some(at(k)), format!("{x} is not an index")));
                }
                Ok((x >= 0.0).then_some(x as usize))
            };
            Ok(LinkedParticle {
                prev: link(0)?,
                next: link(1)?,
                position_mm: Vec3::new(value(2)?, value(3)?, value(4)?),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("primas-openptv-points-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("scratch dir");
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write");
        p
    }

    #[test]
    fn rt_is_round_trips_and_bad_rows_say_where() {
        let points = vec![
            CorrespondedPoint { id: 1, position_mm: Vec3::new(22.142, 41.03, 9.046), targets: vec![Some(121), None] },
            CorrespondedPoint { id: 2, position_mm: Vec3::new(-1.5, 0.0, 3.25), targets: vec![Some(0), Some(7)] },
        ];
        let p = scratch("rt_is.1", "");
        write_rt_is(&p, &points).expect("write");
        assert_eq!(read_rt_is(&p).expect("read"), points);
        let bad = scratch("rt_is.2", "2\n 1 1.0 2.0 3.0 4 5\n 2 1.0 2.0 x 4 5\n");
        let e = read_rt_is(&bad).expect_err("x");
        assert_eq!(e.field.as_deref(), Some("line 3, column 4"), "{e}");
        let short = scratch("rt_is.3", "3\n 1 1.0 2.0 3.0 4 5\n");
        assert!(read_rt_is(&short).expect_err("count").to_string().contains("says 3 rows"));
        let index = scratch("rt_is.4", "1\n 1 1.0 2.0 3.0 4 -2\n");
        assert!(read_rt_is(&index).expect_err("-2").to_string().contains("not a target index"));
    }

    /// A folder of its own, removed when dropped.
    struct Folder(PathBuf);

    impl Drop for Folder {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    impl std::ops::Deref for Folder {
        type Target = Path;
        fn deref(&self) -> &Path {
            &self.0
        }
    }

    /// A folder of empty `_targets` files named `names`.
    fn targets_folder(case: &str, names: &[&str]) -> Folder {
        let dir = std::env::temp_dir().join(format!("primas-openptv-targets-{case}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        for name in names {
            std::fs::write(dir.join(name), "0\n").expect("write");
        }
        Folder(dir)
    }

    /// Which camera each frame's file is: `(frame, [file name or "-"])`.
    fn layout(frames: &[TargetsFrame]) -> Vec<(u32, Vec<String>)> {
        let name = |f: &Option<PathBuf>| {
            f.as_ref().and_then(|p| p.file_name()).map_or("-".into(), |n| n.to_string_lossy().to_string())
        };
        frames.iter().map(|(frame, files)| (*frame, files.iter().map(name).collect())).collect()
    }

    #[test]
    fn targets_files_are_found_by_any_prefix_that_numbers_the_camera() {
        // OpenPTV's own naming, and others': capitals, underscores, numbers from 0, leading zeros
        // in the frame, a camera missing a frame, files that are not targets.
        let dir =
            targets_folder("own", &["cam1.10001_targets", "cam2.10001_targets", "cam2.10002_targets", "cam1.10002"]);
        let found = find_targets(&dir, 2).expect("found");
        assert_eq!(
            layout(&found),
            vec![
                (10001, vec!["cam1.10001_targets".to_string(), "cam2.10001_targets".to_string()]),
                (10002, vec!["-".to_string(), "cam2.10002_targets".to_string()])
            ]
        );
        let dir = targets_folder("capitals", &["Cam3_0007_targets", "Cam1_0007_targets"]);
        let found = find_targets(&dir, 3).expect("found");
        assert_eq!(layout(&found), vec![(7, vec!["Cam1_0007_targets".into(), "-".into(), "Cam3_0007_targets".into()])]);
        let dir = targets_folder("from0", &["c0-5_targets", "c1-5_targets"]);
        assert_eq!(layout(&find_targets(&dir, 2).expect("found"))[0].1, vec!["c0-5_targets", "c1-5_targets"]);
        // Cameras that cannot be told apart, or more than the camera file has, are named.
        let dir = targets_folder("unnumbered", &["left.1_targets", "right.1_targets"]);
        let e = find_targets(&dir, 2).expect_err("no numbers").to_string();
        assert!(e.contains("left., right.") && e.contains("sequence.par"), "{e}");
        let dir = targets_folder("five", &["cam1.1_targets", "cam5.1_targets"]);
        assert!(find_targets(&dir, 4).expect_err("camera 5 of 4").to_string().contains("2 prefixes"));
        let dir = targets_folder("none", &["notes.txt"]);
        assert!(find_targets(&dir, 4).expect_err("empty").to_string().contains("no OpenPTV _targets files"));
    }

    #[test]
    fn targets_files_are_found_through_sequence_par() {
        // The project's bases need not number their cameras; frames without a file are left out.
        let project = targets_folder("project", &[]);
        std::fs::create_dir_all(project.join("img")).expect("img");
        std::fs::create_dir_all(project.join("parameters")).expect("parameters");
        for name in ["img/left.0020_targets", "img/right.20_targets", "img/right.22_targets"] {
            std::fs::write(project.join(name), "0\n").expect("write");
        }
        let par = project.join("parameters/sequence.par");
        std::fs::write(&par, "img/left.\nimg/right.\n20\n22\n").expect("write");
        let expected = vec![
            (20, vec!["left.0020_targets".to_string(), "right.20_targets".to_string()]),
            (22, vec!["-".to_string(), "right.22_targets".to_string()]),
        ];
        assert_eq!(layout(&find_targets(&par, 2).expect("by the file")), expected);
        assert_eq!(layout(&find_targets(&project, 2).expect("by the project")), expected);
        std::fs::write(&par, "img/left.\nimg/right.\n20\n").expect("write");
        assert!(find_targets(&par, 2).expect_err("short").to_string().contains("3 lines"));
        std::fs::write(&par, "img/left.\nimg/right.\n20\nlast\n").expect("write");
        assert_eq!(find_targets(&par, 2).expect_err("frame").field.as_deref(), Some("line 4 (last frame)"));
        std::fs::write(&par, "img/up.\nimg/down.\n20\n22\n").expect("write");
        assert!(find_targets(&par, 2).expect_err("no files").to_string().contains("img/up.20_targets"));
    }

    #[test]
    fn ptv_is_round_trips_as_openptv_writes_it_and_bad_rows_say_where() {
        let particles = vec![
            LinkedParticle { prev: None, next: Some(3), position_mm: Vec3::new(1.5, -2.25, 30.125) },
            LinkedParticle { prev: Some(0), next: None, position_mm: Vec3::new(0.0, 0.0, 0.0) },
        ];
        let p = scratch("ptv_is.1", "");
        write_ptv_is(&p, &particles).expect("write");
        let text = std::fs::read_to_string(&p).expect("read");
        assert_eq!(text, "2\n  -1    3      1.500     -2.250     30.125\n   0   -2      0.000      0.000      0.000\n");
        assert_eq!(read_ptv_is(&p).expect("read"), particles);
        let bad = scratch("ptv_is.2", "1\n 0 1.5 1 2 3\n");
        assert_eq!(read_ptv_is(&bad).expect_err("1.5").field.as_deref(), Some("line 2, column 2"));
        let short = scratch("ptv_is.3", "1\n 0 1 2 3\n");
        assert!(read_ptv_is(&short).expect_err("columns").to_string().contains("5 expected"));
    }

    #[test]
    fn targets_read_and_bad_rows_say_where() {
        let p = scratch(
            "cam1.1_targets",
            "2\n   0  126.0498    9.5295    10     3     6   271   671\n   1 1 2 3 4 5 6 -1\n",
        );
        let t = read_targets(&p).expect("read");
        assert_eq!(t.len(), 2);
        // OpenPTV counts pixels from the first one's corner, primas from its centre.
        assert_eq!((t[0].x, t[0].y, t[0].pixels, t[0].point), (126.0498 - 0.5, 9.5295 - 0.5, 10, 671));
        let bad = scratch("cam1.2_targets", "1\n 0 1 2 -3 4 5 6 -1\n");
        let e = read_targets(&bad).expect_err("negative size");
        assert_eq!(e.field.as_deref(), Some("line 2, column 4"), "{e}");
        let short = scratch("cam1.3_targets", "1\n 0 1 2 3\n");
        assert!(read_targets(&short).expect_err("columns").to_string().contains("8 expected"));
    }
}
