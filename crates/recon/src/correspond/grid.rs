//! Each camera's centres in a uniform grid of cells, for the searches near a point or along
//! a segment.

use nalgebra::Vector2;

use super::spare;

/// One camera's centres bucketed in square cells, for searches near a point or a curve that
/// do not scan every centre. Queries skip used centres and give what a full scan would.
pub(super) struct Grid {
    origin: Vector2<f64>,
    /// 1 / the cells' size: a cell is found by a product, not a division (the queries run for every
    /// prediction in every camera).
    inv_cell: f64,
    /// The grid's size, `cell · (columns, rows)`.
    extent: Vector2<f64>,
    columns: usize,
    rows: usize,
    /// Centre indices by cell, `starts[c]..starts[c + 1]` in `members`, ascending.
    starts: Vec<usize>,
    members: Vec<usize>,
    /// The members' positions, in the same order: a search along a segment reads them in
    /// sequence, not each through its index.
    positions: Vec<Vector2<f64>>,
    /// The finite centres and their cells while the grid is filled, kept with it for the
    /// next grid's (see [`spare::GRIDS`]).
    finite: Vec<usize>,
    cells: Vec<usize>,
}

impl Drop for Grid {
    fn drop(&mut self) {
        let buffers = [&mut self.starts, &mut self.members, &mut self.finite, &mut self.cells].map(std::mem::take);
        if buffers.iter().any(|b| b.capacity() > 0) {
            spare::GRIDS.keep((buffers, std::mem::take(&mut self.positions)));
        }
    }
}

impl Grid {
    /// Cells of about `cell` px (larger when the centres spread far: at most ~4 cells a centre).
    /// In a dropped grid's buffers where some are kept (every camera of every frame makes
    /// one: their zeroed allocations were a fiftieth of the studio's tracked frame).
    pub(super) fn new(centres: &[Vector2<f64>], cell: f64) -> Self {
        let ([mut starts, mut members, mut finite, mut cells], mut positions) = spare::GRIDS.take().unwrap_or_default();
        finite.clear();
        positions.clear();
        finite.extend((0..centres.len()).filter(|&k| centres[k].iter().all(|v| v.is_finite())));
        if finite.is_empty() {
            starts.clear();
            starts.push(0);
            members.clear();
            return Grid {
                origin: Vector2::zeros(),
                inv_cell: 1.0,
                extent: Vector2::zeros(),
                columns: 0,
                rows: 0,
                starts,
                members,
                positions,
                finite,
                cells,
            };
        }
        let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
        for &k in &finite {
            lo = lo.inf(&centres[k]);
            hi = hi.sup(&centres[k]);
        }
        let limit = (4 * finite.len()).max(64) as f64;
        let area = ((hi.x - lo.x) / cell + 1.0) * ((hi.y - lo.y) / cell + 1.0);
        let cell = if area > limit { cell * (area / limit).sqrt() } else { cell };
        let columns = ((hi.x - lo.x) / cell) as usize + 1;
        let rows = ((hi.y - lo.y) / cell) as usize + 1;
        let mut grid = Grid {
            origin: lo,
            inv_cell: 1.0 / cell,
            extent: Vector2::new(cell * columns as f64, cell * rows as f64),
            columns,
            rows,
            starts,
            members,
            positions,
            finite: Vec::new(),
            cells: Vec::new(),
        };
        grid.starts.clear();
        grid.starts.resize(columns * rows + 1, 0);
        // A counting sort: each cell's count, summed to where each cell ends, then the centres
        // placed from the last back, so that each cell's start is left where it begins and its
        // centres ascend (no copy of the starts to fill by).
        cells.clear();
        cells.extend(finite.iter().map(|&k| grid.cell_of(&centres[k])));
        for &c in &cells {
            grid.starts[c] += 1;
        }
        for c in 1..grid.starts.len() {
            grid.starts[c] += grid.starts[c - 1];
        }
        grid.members.clear();
        grid.members.resize(finite.len(), 0);
        for (&k, &c) in finite.iter().zip(&cells).rev() {
            grid.starts[c] -= 1;
            grid.members[grid.starts[c]] = k;
        }
        grid.positions.extend(grid.members.iter().map(|&k| centres[k]));
        (grid.finite, grid.cells) = (finite, cells);
        grid
    }

    pub(super) fn cell_of(&self, p: &Vector2<f64>) -> usize {
        let x = (((p.x - self.origin.x) * self.inv_cell) as usize).min(self.columns - 1);
        let y = (((p.y - self.origin.y) * self.inv_cell) as usize).min(self.rows - 1);
        y * self.columns + x
    }

    /// The centres in the cells overlapping the box `[lo, hi]`, a row of cells at a time
    /// (loops over rows of slices are the inner loops of the searches: tighter than one
    /// flattened iterator).
    pub(super) fn rows_in_box(&self, lo: Vector2<f64>, hi: Vector2<f64>) -> impl Iterator<Item = &[usize]> + '_ {
        self.ranges_in_box(lo, hi).map(|range| &self.members[range])
    }

    /// Where in `members` (and `positions`) the rows of [`Grid::rows_in_box`] lie.
    fn ranges_in_box(&self, lo: Vector2<f64>, hi: Vector2<f64>) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let (lo, hi) = (lo - self.origin, hi - self.origin);
        // Written so that NaN corners count as outside.
        let inside = self.columns != 0 && hi.x >= 0.0 && hi.y >= 0.0 && lo.x < self.extent.x && lo.y < self.extent.y;
        let outside = !(inside && lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite());
        let span = |v: f64, n: usize| ((v.max(0.0) * self.inv_cell) as usize).min(n.saturating_sub(1));
        let (x0, x1, y0, y1) = if outside {
            (1, 0, 1, 0)
        } else {
            (span(lo.x, self.columns), span(hi.x, self.columns), span(lo.y, self.rows), span(hi.y, self.rows))
        };
        (y0..=y1).map(move |y| {
            let row = y * self.columns;
            self.starts[row + x0]..self.starts[row + x1 + 1]
        })
    }

    /// The nearest unused centre within `gate` px of `q`, ties to the larger index: a full
    /// scan's answer (the tests check), from the cells near `q` only.
    pub(super) fn nearest_unused(&self, used: &[bool], q: &Vector2<f64>, gate: f64) -> Option<usize> {
        let mut best = None;
        let mut best_d2 = gate * gate;
        for range in self.ranges_in_box(q.add_scalar(-gate), q.add_scalar(gate)) {
            for (&k, position) in self.members[range.clone()].iter().zip(&self.positions[range]) {
                if used.get(k).copied().unwrap_or(true) {
                    continue;
                }
                let d2 = (position - q).norm_squared();
                // Ties go to the larger index, as in the scan.
                if d2 < best_d2 || (d2 == best_d2 && best.is_none_or(|b| k > b)) {
                    best_d2 = d2;
                    best = Some(k);
                }
            }
        }
        best
    }

    /// Adds to `out` every unused centre within `tol` of the segment `p–q`, with its squared
    /// distance from it. Not inlined: in the epipolar graph's loop its inner loop kept its
    /// constants on the stack, not in registers (test_cavity: 1.3 % of the search's
    /// instructions).
    #[inline(never)]
    pub(super) fn near_segment(
        &self,
        p: &Vector2<f64>,
        q: &Vector2<f64>,
        tol: f64,
        used: &[bool],
        out: &mut Vec<(usize, f64)>,
    ) {
        let d = q - p;
        let length2 = d.norm_squared();
        // Multiplied, not divided, in the loop: a division per centre tested was a tenth of
        // test_cavity's search.
        let inv_length2 = if length2 > 0.0 { 1.0 / length2 } else { 0.0 };
        for range in self.ranges_in_box(p.inf(q).add_scalar(-tol), p.sup(q).add_scalar(tol)) {
            for (&k, position) in self.members[range.clone()].iter().zip(&self.positions[range]) {
                let r = position - p;
                let t = (r.dot(&d) * inv_length2).clamp(0.0, 1.0);
                let d2 = (r - d * t).norm_squared();
                if d2 <= tol * tol && !used[k] {
                    out.push((k, d2));
                }
            }
        }
    }
}
