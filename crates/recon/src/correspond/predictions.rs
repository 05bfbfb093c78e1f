//! Step (1) of the search: the tracker's predictions take their centres, by optimal
//! assignment within each camera's gate.

use nalgebra::Vector2;

use primas_calib::Vec3;

use super::{Grid, Matcher, Prediction, parallel_map, spare};

impl Matcher<'_> {
    /// For every prediction, the centre it gets in each camera: per camera an optimal
    /// assignment of projected predictions to unused centres within the gate, solved on the
    /// small connected groups of the gate graph (mostly one prediction and one centre).
    pub(super) fn assign_predictions(
        &self,
        predictions: &[Prediction],
        centres: &[Vec<Vector2<f64>>],
        grids: &[Grid],
        used: &[Vec<bool>],
        parallel: bool,
    ) -> Claimed {
        let per_camera = parallel_map(parallel, grids.len(), |c| {
            self.assign_in_camera(predictions, c, &centres[c], &grids[c], &used[c])
        });
        // Each prediction's views in one list, by prediction then camera.
        let mut starts = vec![0usize; predictions.len() + 1];
        for &(pi, _, _) in per_camera.iter().flatten() {
            starts[pi + 1] += 1;
        }
        for pi in 0..predictions.len() {
            starts[pi + 1] += starts[pi];
        }
        let total = starts[predictions.len()];
        let (mut views, mut alone) = (vec![(0, 0); total], vec![None; total]);
        let mut next = starts.clone();
        for (c, assigned) in per_camera.into_iter().enumerate() {
            for (pi, k, at) in assigned {
                views[next[pi]] = (c, k);
                alone[next[pi]] = at;
                next[pi] += 1;
            }
        }
        Claimed { starts, views, alone }
    }

    /// [`Matcher::assign_predictions`] in camera `c` (its centres, their grid, which are
    /// used): `(prediction, centre, alone)` where `alone` is the prediction's projection when
    /// that centre was the only unused one within its gate.
    pub(super) fn assign_in_camera(
        &self,
        predictions: &[Prediction],
        c: usize,
        centres: &[Vector2<f64>],
        grid: &Grid,
        used: &[bool],
    ) -> Vec<(usize, usize, Alone)> {
        let mut scratch = spare::GATES.take().unwrap_or_default();
        let out = Self::assign_with(
            self.options.prediction_gate_px,
            predictions,
            self.seen_by(c),
            centres,
            grid,
            used,
            &mut scratch,
        );
        spare::GATES.keep(scratch);
        out
    }

    /// [`Matcher::assign_in_camera`] in `scratch`'s buffers (40 cameras a frame each made
    /// a dozen vectors, a tenth of the studio's tracked frame in the allocator).
    fn assign_with(
        gate: f64,
        predictions: &[Prediction],
        sees: impl Fn(&Vec3) -> Option<Vector2<f64>>,
        centres: &[Vector2<f64>],
        grid: &Grid,
        used: &[bool],
        scratch: &mut GateScratch,
    ) -> Vec<(usize, usize, Alone)> {
        let GateScratch { edges, degree, parent, grouped, preds, cents, cost, assigner, pairs } = scratch;
        let gate2 = gate * gate;
        let np = predictions.len();
        let mut out = Vec::with_capacity(centres.len().min(np));
        // Edges of the gate graph: (prediction, centre, squared distance, projection).
        edges.clear();
        for (pi, p) in predictions.iter().enumerate() {
            let Some(q) = sees(&p.position) else { continue };
            for row in grid.rows_in_box(q.add_scalar(-gate), q.add_scalar(gate)) {
                for &k in row {
                    if used[k] {
                        continue;
                    }
                    let d2 = (centres[k] - q).norm_squared();
                    if d2 <= gate2 {
                        edges.push((pi, k, d2, q));
                    }
                }
            }
        }
        // Edges of degree one at both ends are groups of their own (most of them).
        degree.clear();
        degree.resize(np + centres.len(), 0);
        for &(pi, k, _, _) in edges.iter() {
            degree[pi] += 1;
            degree[np + k] += 1;
        }
        let alone = |pi: usize, q: Vector2<f64>| (degree[pi] == 1).then_some(q);
        // The others: connected groups by union–find over predictions (0..P) and centres
        // (P..P+K), each assigned optimally.
        parent.clear();
        parent.extend(0..np + centres.len());
        let mut shared = false;
        for &(pi, k, _, q) in edges.iter() {
            if degree[pi] == 1 && degree[np + k] == 1 {
                out.push((pi, k, Some(q)));
            } else {
                let (a, b) = (root(parent, pi), root(parent, np + k));
                parent[a] = b;
                shared = true;
            }
        }
        if !shared {
            return out;
        }
        // The shared edges by group (their root) and prediction, each group assigned
        // optimally: `(root, prediction, edge)`, sorted as small keys rather than whole edges.
        grouped.clear();
        grouped.extend(
            edges
                .iter()
                .enumerate()
                .filter(|(_, e)| degree[e.0] > 1 || degree[np + e.1] > 1)
                .map(|(i, e)| (root(parent, e.0), e.0, i)),
        );
        grouped.sort_unstable();
        for group in grouped.chunk_by(|a, b| a.0 == b.0) {
            let group_edges = || group.iter().map(|&(_, _, i)| &edges[i]);
            preds.clear();
            preds.extend(group.iter().map(|&(_, pi, _)| pi));
            cents.clear();
            cents.extend(group_edges().map(|e| e.1));
            preds.dedup();
            cents.sort_unstable();
            cents.dedup();
            cost.clear();
            cost.resize(preds.len() * cents.len(), f64::INFINITY);
            for &(pi, k, d2, _) in group_edges() {
                let (r, col) = (preds.binary_search(&pi).unwrap_or(0), cents.binary_search(&k).unwrap_or(0));
                cost[r * cents.len() + col] = d2;
            }
            pairs.clear();
            assigner.solve(cost, preds.len(), cents.len(), gate2 * (1.0 + 1e-9), pairs);
            for &(r, col) in pairs.iter() {
                let (pi, k) = (preds[r], cents[col]);
                // The prediction's projection, from any of its edges.
                let q = group_edges().find(|e| e.0 == pi).map_or_else(Vector2::zeros, |e| e.3);
                out.push((pi, k, alone(pi, q)));
            }
        }
        out
    }

    /// The nearest unused centre to a prediction's projection in each camera, within the gate.
    pub(super) fn near_prediction(&self, pred: &Vec3, grids: &[Grid], used: &[Vec<bool>]) -> Vec<(usize, usize)> {
        let gate = self.options.prediction_gate_px;
        (0..grids.len())
            .filter_map(|c| {
                let q = self.seen_by(c)(pred)?;
                grids[c].nearest_unused(&used[c], &q, gate).map(|k| (c, k))
            })
            .collect()
    }
}

/// The centres the predictions claimed, by prediction: `views[starts[p]..starts[p + 1]]`,
/// and for each the prediction's projection when it was the only unused centre within the
/// gate (so that [`Matcher::accept`] need not search again near it).
pub(super) struct Claimed {
    starts: Vec<usize>,
    views: Vec<(usize, usize)>,
    alone: Vec<Alone>,
}

/// A prediction's projection where it was alone with its centre (see [`Claimed`]).
pub(super) type Alone = Option<Vector2<f64>>;

/// An edge of a camera's gate graph: (prediction, centre, squared distance, projection).
pub(super) type GateEdge = (usize, usize, f64, Vector2<f64>);

/// The buffers one camera's assignment of predictions works in, kept between cameras and
/// frames ([`spare::GATES`]).
#[derive(Default)]
pub(super) struct GateScratch {
    edges: Vec<GateEdge>,
    degree: Vec<u32>,
    parent: Vec<usize>,
    /// `(group's root, prediction, edge)` of the edges shared within a group.
    grouped: Vec<(usize, usize, usize)>,
    preds: Vec<usize>,
    cents: Vec<usize>,
    cost: Vec<f64>,
    assigner: crate::assign::Assigner,
    pairs: Vec<(usize, usize)>,
}

impl Claimed {
    pub(super) fn of(&self, prediction: usize) -> (&[(usize, usize)], &[Alone]) {
        let range = self.starts[prediction]..self.starts[prediction + 1];
        (&self.views[range.clone()], &self.alone[range])
    }
}

/// Union–find root with path halving.
pub(super) fn root(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}
