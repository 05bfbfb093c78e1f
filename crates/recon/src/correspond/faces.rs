//! Through windows, a camera's projection of the points on a face of the observed volume,
//! from a table. Every epipolar curve ends where its ray leaves or enters the volume, on a
//! face, and each end is a refraction solve through the other camera's window (on
//! test_cavity a fifth of the search). The projection of a plane is smooth: a bicubic Hermite
//! table of [`CELLS`]² cells stands for it to within [`TABLE_TOL_PX`], checked at every cell's
//! centre when it is made. A cell that fails the check, or where the camera does not see the
//! face, is left to the exact projection.

use std::sync::{Arc, Mutex};

use nalgebra::{Matrix2x3, Vector2};
use primas_calib::{Camera, Vec3};

use super::refractive::{clip_to_box, image_rays};

/// Cells a side of a face's first table; where more than [`MISSES`] of the cells the camera
/// sees miss the tolerance, twice as many, up to [`MOST_CELLS`] (the error falls as the
/// cells' size to the fourth).
pub(super) const CELLS: usize = 16;
const MOST_CELLS: usize = 64;
const MISSES: f64 = 0.05;

/// How far a table may stray from the exact projection at a cell's centre, px: five orders
/// below the curves' own straightness allowance and OpenPTV's projection (6.7e-4 px).
pub(super) const TABLE_TOL_PX: f64 = 1e-5;

/// Projections a first table costs to make: its nodes' pixels with Jacobians, its cells'
/// checks.
pub(super) const TABLE_PROJECTIONS: usize = 2 * (CELLS + 1) * (CELLS + 1) + CELLS * CELLS;

/// A face of the observed box: the points where coordinate `axis` is its lower or `upper`
/// bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Face {
    pub(super) axis: usize,
    pub(super) upper: bool,
}

impl Face {
    /// The six faces' order in a camera's tables.
    pub(super) fn index(self) -> usize {
        2 * self.axis + usize::from(self.upper)
    }
}

/// Per camera (`[camera][Face::index]`), its tables of the faces.
pub(super) type Tables = Vec<Vec<Option<FaceTable>>>;

/// The tables made for the latest rigs, by their cameras and volume: a program that makes a
/// matcher for each frame (`primas.correspond` is called so) makes a rig's tables once.
static MADE: Mutex<Vec<Made>> = Mutex::new(Vec::new());

/// A rig's cameras and volume, and the tables made for them.
type Made = (Vec<Camera>, [Vec3; 2], Arc<Tables>);

/// Rigs whose tables [`MADE`] keeps.
const KEPT_RIGS: usize = 4;

/// The cameras' tables of the volume `[lo, hi]`'s finite `faces` (each with its coordinate)
/// where the curves of lower cameras may end, made or as made before for the same cameras and
/// volume; `reach`: each camera's normalised radius its lens model holds to.
pub(super) fn tables(cams: &[Camera], reach: &[f64], faces: &[(Face, f64)], volume: [Vec3; 2]) -> Arc<Tables> {
    let same = |(c, v, _): &&Made| c == cams && *v == volume;
    if let Some((_, _, made)) = MADE.lock().ok().as_ref().and_then(|m| m.iter().find(same)) {
        return Arc::clone(made);
    }
    let made = Arc::new(make_tables(cams, reach, faces, volume));
    if let Ok(mut kept) = MADE.lock() {
        if kept.len() >= KEPT_RIGS {
            kept.remove(0);
        }
        kept.push((cams.to_vec(), volume, Arc::clone(&made)));
    }
    made
}

/// [`tables`] made.
fn make_tables(cams: &[Camera], reach: &[f64], faces: &[(Face, f64)], [lo, hi]: [Vec3; 2]) -> Tables {
    // Where the rays of each camera's image meet each face (a 9 × 9 grid over it).
    let hits: Vec<Vec<Vec3>> = (0..cams.len())
        .map(|a| {
            image_rays(&cams[a])
                .iter()
                .filter_map(|ray| clip_to_box(&ray.0, &ray.1, &lo, &hi).map(|span| (ray, span)))
                .flat_map(|(ray, span)| {
                    [(span.near, span.near_face), (span.far, span.far_face)]
                        .into_iter()
                        .filter(|(t, face)| face.is_some() && t.is_finite())
                        .map(|(t, _)| ray.0 + ray.1 * t)
                })
                .collect()
        })
        .collect();
    (0..cams.len())
        .map(|b| {
            let mut tables = vec![None; 6];
            // The first camera is no pair's second: its curves are not drawn.
            for &(face, value) in faces.iter().filter(|_| b > 0) {
                let axes = [(face.axis + 1) % 3, (face.axis + 2) % 3];
                // The face's rectangle; where it is unbounded, as far as the lower
                // cameras' rays and b's own meet it, each a tenth wider (centres a little
                // off their images): curves end there.
                let on_face = |x: &&Vec3| (x[face.axis] - value).abs() <= 1e-9 * (1.0 + value.abs());
                let bounds = |hits: &mut dyn Iterator<Item = &Vec3>| {
                    let (mut from, mut to) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
                    for x in hits.filter(on_face) {
                        for k in 0..2 {
                            from[k] = from[k].min(x[axes[k]]);
                            to[k] = to[k].max(x[axes[k]]);
                        }
                    }
                    for k in 0..2 {
                        let margin = 0.05 * (to[k] - from[k]);
                        (from[k], to[k]) = (from[k] - margin, to[k] + margin);
                    }
                    (from, to)
                };
                let (lower_from, lower_to) = bounds(&mut hits[..b].iter().flatten());
                let (own_from, own_to) = bounds(&mut hits[b].iter());
                let bounded = |k: usize| lo[axes[k]].is_finite() && hi[axes[k]].is_finite();
                let from = [0, 1]
                    .map(|k| if bounded(k) { lo[axes[k]] } else { lower_from[k].max(own_from[k]).max(lo[axes[k]]) });
                let to =
                    [0, 1].map(|k| if bounded(k) { hi[axes[k]] } else { lower_to[k].min(own_to[k]).min(hi[axes[k]]) });
                let (camera, reach) = (&cams[b], reach[b]);
                tables[face.index()] = FaceTable::new(face, value, from, to, |x| {
                    camera.project_within(x, reach)?;
                    camera.project_with_point_jacobian(x)
                });
            }
            tables
        })
        .collect()
}

/// One camera's projection of one face, over a rectangle of the face's two other coordinates.
#[derive(Clone, Debug)]
pub(super) struct FaceTable {
    /// The face's coordinates the table runs over, in order.
    axes: [usize; 2],
    origin: [f64; 2],
    inv_step: [f64; 2],
    /// Cells a side.
    cells: usize,
    /// Per node (`(cells + 1)²`, the first coordinate fastest): the pixel and its derivatives
    /// along the two coordinates and across, each times the cells' steps (the Hermite form).
    nodes: Vec<[Vector2<f64>; 4]>,
    /// Per cell (the first coordinate fastest): whether the table stands for the projection.
    valid: Vec<bool>,
}

impl FaceTable {
    /// The table of the face `axis = value` over `[lo, hi]` of its other coordinates, from
    /// the camera's projection with its Jacobian (`project`; `None` where it does not see).
    /// `None` when the rectangle is empty or no cell holds.
    pub(super) fn new(
        face: Face,
        value: f64,
        lo: [f64; 2],
        hi: [f64; 2],
        project: impl Fn(&Vec3) -> Option<(Vector2<f64>, Matrix2x3<f64>)>,
    ) -> Option<Self> {
        let mut cells = CELLS;
        loop {
            let (table, seen) = Self::with_cells(cells, face, value, lo, hi, &project)?;
            let valid = table.valid.iter().filter(|&&v| v).count();
            if cells >= MOST_CELLS || (seen - valid) as f64 <= MISSES * seen as f64 {
                return (valid > 0).then_some(table);
            }
            cells *= 2;
        }
    }

    /// The table of `cells` a side, and how many of its cells the camera sees (all four
    /// corners): `None` when the rectangle is empty.
    fn with_cells(
        cells: usize,
        face: Face,
        value: f64,
        lo: [f64; 2],
        hi: [f64; 2],
        project: &impl Fn(&Vec3) -> Option<(Vector2<f64>, Matrix2x3<f64>)>,
    ) -> Option<(Self, usize)> {
        let axes = [(face.axis + 1) % 3, (face.axis + 2) % 3];
        let step = [(hi[0] - lo[0]) / cells as f64, (hi[1] - lo[1]) / cells as f64];
        if !(step[0] > 0.0 && step[1] > 0.0 && step.iter().all(|s| s.is_finite())) {
            return None;
        }
        let point = |u: f64, v: f64| {
            let mut x = Vec3::zeros();
            x[face.axis] = value;
            x[axes[0]] = u;
            x[axes[1]] = v;
            x
        };
        let n = cells + 1;
        // Each node's pixel and derivatives along the face (times the steps).
        let seen: Vec<Option<[Vector2<f64>; 3]>> = (0..n * n)
            .map(|k| {
                let (i, j) = (k % n, k / n);
                let (pixel, jacobian) = project(&point(lo[0] + i as f64 * step[0], lo[1] + j as f64 * step[1]))?;
                let all_finite = pixel.iter().chain(jacobian.iter()).all(|v| v.is_finite());
                all_finite.then(|| [pixel, jacobian.column(axes[0]) * step[0], jacobian.column(axes[1]) * step[1]])
            })
            .collect();
        // The cross derivative by differences of the derivatives along the other coordinate
        // (central inside, one-sided at the edges): its error is of the table's own order.
        let along = |i: usize, j: usize, which: usize| seen[j * n + i].map(|s| s[which]);
        let cross = |i: usize, j: usize| -> Option<Vector2<f64>> {
            let (i0, i1) = (i.saturating_sub(1), (i + 1).min(cells));
            let (j0, j1) = (j.saturating_sub(1), (j + 1).min(cells));
            let by_u = (along(i1, j, 2)? - along(i0, j, 2)?) / (i1 - i0) as f64;
            let by_v = (along(i, j1, 1)? - along(i, j0, 1)?) / (j1 - j0) as f64;
            Some(0.5 * (by_u + by_v))
        };
        let mut nodes = vec![[Vector2::repeat(f64::NAN); 4]; n * n];
        let mut node_ok = vec![false; n * n];
        for j in 0..n {
            for i in 0..n {
                if let (Some([p, du, dv]), Some(duv)) = (seen[j * n + i], cross(i, j)) {
                    nodes[j * n + i] = [p, du, dv, duv];
                    node_ok[j * n + i] = true;
                }
            }
        }
        let mut table = FaceTable {
            axes,
            origin: lo,
            inv_step: [1.0 / step[0], 1.0 / step[1]],
            cells,
            nodes,
            valid: vec![false; cells * cells],
        };
        let mut seen_cells = 0;
        for j in 0..cells {
            for i in 0..cells {
                let corners = [j * n + i, j * n + i + 1, (j + 1) * n + i, (j + 1) * n + i + 1];
                if !corners.iter().all(|&c| node_ok[c]) {
                    continue;
                }
                seen_cells += 1;
                let centre = point(lo[0] + (i as f64 + 0.5) * step[0], lo[1] + (j as f64 + 0.5) * step[1]);
                let interpolated = table.interpolate(i, j, 0.5, 0.5);
                table.valid[j * cells + i] =
                    project(&centre).is_some_and(|(exact, _)| (exact - interpolated).norm() <= TABLE_TOL_PX);
            }
        }
        Some((table, seen_cells))
    }

    /// The projection of `x`, a point of the face, where the table stands for it; `None`
    /// elsewhere (the exact projection decides).
    pub(super) fn project(&self, x: &Vec3) -> Option<Vector2<f64>> {
        let fu = (x[self.axes[0]] - self.origin[0]) * self.inv_step[0];
        let fv = (x[self.axes[1]] - self.origin[1]) * self.inv_step[1];
        // Written so that NaN is outside.
        let cells = self.cells as f64;
        if !(fu >= 0.0 && fv >= 0.0 && fu < cells && fv < cells) {
            return None;
        }
        let (i, j) = (fu as usize, fv as usize);
        self.valid[j * self.cells + i].then(|| self.interpolate(i, j, fu - i as f64, fv - j as f64))
    }

    /// The bicubic Hermite interpolant in cell `(i, j)` at `(t, s) ∈ [0, 1]²`.
    fn interpolate(&self, i: usize, j: usize, t: f64, s: f64) -> Vector2<f64> {
        // Values' and derivatives' weights at the cell's two ends.
        let hermite = |t: f64| {
            let (t2, t3) = (t * t, t * t * t);
            ([2.0 * t3 - 3.0 * t2 + 1.0, 3.0 * t2 - 2.0 * t3], [t3 - 2.0 * t2 + t, t3 - t2])
        };
        let ((value_u, slope_u), (value_v, slope_v)) = (hermite(t), hermite(s));
        let n = self.cells + 1;
        let mut out = Vector2::zeros();
        for b in 0..2 {
            for a in 0..2 {
                let [p, du, dv, duv] = &self.nodes[(j + b) * n + i + a];
                out += p * (value_u[a] * value_v[b])
                    + du * (slope_u[a] * value_v[b])
                    + dv * (value_u[a] * slope_v[b])
                    + duv * (slope_u[a] * slope_v[b]);
            }
        }
        out
    }
}
