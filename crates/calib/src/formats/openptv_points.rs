//! OpenPTV's per-frame point files, both ways: a camera's detections (`camN.FRAME_targets`)
//! and the frame's 3D correspondences (`rt_is.FRAME`), so that a project can move between
//! OpenPTV and primas at any step.
//!
//! `_targets`: a count, then one line per target `pnr x y n nx ny sum_grey tnr` (pixels,
//! OpenPTV's image coordinates, which are ours: column, row from the top-left pixel's centre).
//! `rt_is`: a count, then `id X Y Z t1 … tC` per point (mm; `tK` the target's index in camera
//! K's `_targets`, −1 where that camera has none).

use std::fmt::Write as _;
use std::path::Path;

use super::number_named_by;
use crate::camera::Vec3;
use crate::file::{CameraFileError, write_atomically};

/// One detection of an OpenPTV `_targets` file.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// The target's number in the file (OpenPTV's `pnr`).
    pub number: i64,
    /// Centre, pixels.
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
                x: value(1)?,
                y: value(2)?,
                pixels: count(3)?,
                width: count(4)?,
                height: count(5)?,
                sum_grey: value(6)?,
                point: whole(7)?,
            })
        })
        .collect()
}

/// Reads an `rt_is` file.
pub fn read_rt_is(path: &Path) -> Result<Vec<CorrespondedPoint>, CameraFileError> {
    let text = std::fs::read_to_string(path).map_err(|e| CameraFileError::new(path, None, e.to_string()))?;
    let rows = rows(path, &text)?;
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

    #[test]
    fn targets_read_and_bad_rows_say_where() {
        let p = scratch(
            "cam1.1_targets",
            "2\n   0  126.0498    9.5295    10     3     6   271   671\n   1 1 2 3 4 5 6 -1\n",
        );
        let t = read_targets(&p).expect("read");
        assert_eq!(t.len(), 2);
        assert_eq!((t[0].x, t[0].y, t[0].pixels, t[0].point), (126.0498, 9.5295, 10, 671));
        let bad = scratch("cam1.2_targets", "1\n 0 1 2 -3 4 5 6 -1\n");
        let e = read_targets(&bad).expect_err("negative size");
        assert_eq!(e.field.as_deref(), Some("line 2, column 4"), "{e}");
        let short = scratch("cam1.3_targets", "1\n 0 1 2 3\n");
        assert!(read_targets(&short).expect_err("columns").to_string().contains("8 expected"));
    }
}
