//! The sparse nonlinear least-squares engine every calibration uses (paper eq. 4–5).
//!
//! Problems have the bundle-adjustment shape of the paper's calibrations: a few **camera
//! blocks** (shared by many observations) and many **nuisance blocks** (a plate pose, a stick
//! pose: each touched by the observations of one recording). Every residual block is two rows
//! (a pixel) that depend on one camera block and at most one nuisance block.
//!
//! The Gauss–Newton step (eq. 5) with Levenberg–Marquardt damping is solved by eliminating
//! the nuisance blocks (Schur complement of the normal equations, each nuisance block a small
//! dense system) and a dense Cholesky factorisation of the reduced camera system: linear in
//! the number of recordings. The linearisation is fused with the normal equations (no
//! residual block is stored) and runs, like the elimination and the cost, on all cores over
//! fixed chunks of nuisance blocks whose sums are added in chunk order: the same input gives
//! the same output bit for bit, however many threads there are.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

/// Largest nuisance block (a pose: 6).
pub const MAX_NUISANCE: usize = 6;
/// Largest camera block: 6 exterior and 12 interior parameters (the rational model's), the
/// window's position and the object medium's index.
pub const MAX_CAMERA: usize = 20;
/// `∂pixel/∂camera`: the first `camera_dims[c]` columns are used.
pub type CameraJacobian = SMatrix<f64, 2, MAX_CAMERA>;
type WBlock = SMatrix<f64, MAX_CAMERA, MAX_NUISANCE>;
type VBlock = SMatrix<f64, MAX_NUISANCE, MAX_NUISANCE>;

/// One linearised residual block: a 2-row residual with its Jacobians.
#[derive(Clone, Debug)]
pub struct ResidualBlock {
    /// The camera block the residual depends on.
    pub camera: usize,
    /// Nuisance block, if the residual depends on one.
    pub nuisance: Option<usize>,
    /// `observed − predicted`, pixels (already weighted by the robust loss, if any).
    pub residual: SVector<f64, 2>,
    /// `∂predicted/∂camera` for the camera block's free parameters (first camera_dim columns).
    pub d_camera: CameraJacobian,
    /// `∂predicted/∂nuisance` (2 × nuisance_dim; unused columns zero).
    pub d_nuisance: SMatrix<f64, 2, MAX_NUISANCE>,
}

impl ResidualBlock {
    /// A block of zeros, for [`Problem::linearize`] to write into.
    pub fn zeros() -> Self {
        ResidualBlock {
            camera: 0,
            nuisance: None,
            residual: SVector::zeros(),
            d_camera: CameraJacobian::zeros(),
            d_nuisance: SMatrix::zeros(),
        }
    }
}

/// A problem the engine can solve.
pub trait Problem: Sync {
    /// Free parameters of each camera block.
    fn camera_dims(&self) -> Vec<usize>;
    /// Number of nuisance blocks and the free parameters of each (≤ [`MAX_NUISANCE`]).
    fn nuisance_dims(&self) -> Vec<usize>;
    /// Number of residual blocks.
    fn residual_count(&self) -> usize;
    /// Writes residual block `i` linearised at the current parameters into `block`, every
    /// field of it (it holds whatever the last call left: written in place, the block is not
    /// copied, which was 7 % of a small calibration). `false` when the parameters are invalid
    /// (e.g. a point behind a camera); the engine then rejects the step. Called from several
    /// threads at once (hence `Sync`), in no particular order.
    fn linearize(&self, i: usize, block: &mut ResidualBlock) -> bool;
    /// The nuisance block of residual block `i` (what [`Problem::linearize`] reports), known
    /// without linearising: the engine groups the blocks by it once, at the start.
    fn nuisance_of(&self, i: usize) -> Option<usize>;
    /// Squared norm of residual block `i` at the current parameters (`None` if invalid);
    /// called from several threads at once.
    fn squared_residual(&self, i: usize) -> Option<f64>;
    /// Applies a step (camera blocks, nuisance blocks), keeping a copy to revert to.
    fn apply(&mut self, camera_steps: &[DVector<f64>], nuisance_steps: &[SVector<f64, MAX_NUISANCE>]);
    /// Undoes the last [`Problem::apply`].
    fn revert(&mut self);
    /// Camera parameters that move with others (shared intrinsics, a held aspect ratio);
    /// none by default.
    fn camera_ties(&self) -> Vec<Tie> {
        Vec::new()
    }
}

/// A camera parameter that is not free but moves with another: its step is `factor` times
/// the step of (`to_camera`, `to_index`). Indices count a camera block's free parameters.
/// Several cameras of one model share their interior this way, and `fy = aspect·fx` holds
/// the aspect ratio, both exactly at every step (the parameters move linearly).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tie {
    /// The tied parameter's camera block.
    pub camera: usize,
    /// The tied parameter, among that block's free parameters.
    pub index: usize,
    /// The camera block of the parameter it moves with.
    pub to_camera: usize,
    /// That parameter, among its block's free parameters.
    pub to_index: usize,
    /// Step of the tied parameter per unit step of the other.
    pub factor: f64,
}

impl Tie {
    /// The ties of the windows' shared parameters, at `column(camera)` in each camera block
    /// that has them (`None`: not a parameter there): each glass's position moves with the
    /// first camera's behind it ([`crate::refraction::glass_leaders`]) when `per_glass`, else
    /// every one with the first one's (the object medium's index).
    pub fn windows(cameras: &[crate::Camera], per_glass: bool, column: impl Fn(usize) -> Option<usize>) -> Vec<Tie> {
        let first = (0..cameras.len()).find(|&c| column(c).is_some());
        let leaders = if per_glass {
            crate::refraction::glass_leaders(&cameras.iter().map(|c| c.window).collect::<Vec<_>>())
        } else {
            vec![first; cameras.len()]
        };
        leaders
            .into_iter()
            .enumerate()
            .filter_map(|(camera, leader)| {
                let to_camera = leader.filter(|&l| l != camera)?;
                Some(Tie { camera, index: column(camera)?, to_camera, to_index: column(to_camera)?, factor: 1.0 })
            })
            .collect()
    }
}

/// The camera parameters in the solve: every column of the reduced camera system maps to a
/// free parameter and a factor, `δcamera = T·δfree` (the identity without ties).
struct Reparam {
    column: Vec<(usize, f64)>,
    free: usize,
}

impl Reparam {
    /// `None` without ties; an error for a tie that names a missing or tied parameter.
    fn new(ties: &[Tie], offsets: &[usize], dims: &[usize]) -> Result<Option<Reparam>, SolveError> {
        if ties.is_empty() {
            return Ok(None);
        }
        let n_c = offsets.last().copied().unwrap_or(0);
        let global = |camera: usize, index: usize| -> Result<usize, SolveError> {
            match dims.get(camera) {
                Some(&d) if index < d => Ok(offsets[camera] + index),
                _ => Err(SolveError::InvalidTie(format!("camera {camera} has no free parameter {index}"))),
            }
        };
        let mut target: Vec<Option<(usize, f64)>> = vec![None; n_c];
        for t in ties {
            let (from, to) = (global(t.camera, t.index)?, global(t.to_camera, t.to_index)?);
            if from == to || target[from].is_some() || !t.factor.is_finite() {
                return Err(SolveError::InvalidTie(format!(
                    "camera {} parameter {} is tied twice, to itself or by a factor that is not finite",
                    t.camera, t.index
                )));
            }
            target[from] = Some((to, t.factor));
        }
        let mut free_index = vec![usize::MAX; n_c];
        let mut free = 0;
        for k in 0..n_c {
            if target[k].is_none() {
                free_index[k] = free;
                free += 1;
            }
        }
        let mut column = Vec::with_capacity(n_c);
        for k in 0..n_c {
            // Follow a chain of ties to its free parameter (at most n_c links: no cycles).
            let (mut at, mut factor) = (k, 1.0);
            for _ in 0..=n_c {
                match target[at] {
                    Some((to, f)) => {
                        at = to;
                        factor *= f;
                    }
                    None => break,
                }
            }
            if target[at].is_some() {
                return Err(SolveError::InvalidTie("the ties form a cycle".into()));
            }
            column.push((free_index[at], factor));
        }
        Ok(Some(Reparam { column, free }))
    }

    /// `Tᵀ S T` and `Tᵀ g`.
    fn reduce(&self, s: &DMatrix<f64>, g: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        let mut sz = DMatrix::zeros(self.free, self.free);
        let mut gz = DVector::zeros(self.free);
        for (i, &(zi, fi)) in self.column.iter().enumerate() {
            gz[zi] += fi * g[i];
            for (j, &(zj, fj)) in self.column.iter().enumerate() {
                sz[(zi, zj)] += fi * fj * s[(i, j)];
            }
        }
        (sz, gz)
    }

    /// The columns of `b` (camera columns first, then any others unchanged) times `T`.
    fn reduce_columns(&self, b: &DMatrix<f64>) -> DMatrix<f64> {
        let n_c = self.column.len();
        let extra = b.ncols() - n_c;
        let mut out = DMatrix::zeros(b.nrows(), self.free + extra);
        for (i, &(zi, fi)) in self.column.iter().enumerate() {
            let mut col = out.column_mut(zi);
            col.axpy(fi, &b.column(i), 1.0);
        }
        for k in 0..extra {
            out.set_column(self.free + k, &b.column(n_c + k));
        }
        out
    }

    /// `T z`.
    fn expand(&self, z: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(self.column.len(), self.column.iter().map(|&(zi, f)| f * z[zi]))
    }

    /// `T C Tᵀ`.
    fn expand_covariance(&self, c: &DMatrix<f64>) -> DMatrix<f64> {
        let n = self.column.len();
        DMatrix::from_fn(n, n, |i, j| {
            let ((zi, fi), (zj, fj)) = (self.column[i], self.column[j]);
            fi * fj * c[(zi, zj)]
        })
    }
}

/// A robust loss on a residual block's squared norm `s` (pixels²), applied as iteratively
/// reweighted least squares: rows are scaled by `√ρ′(s)`, steps judged by `Σ ρ(s)`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Loss {
    /// Plain least squares, `ρ(s) = s`.
    #[default]
    Squared,
    /// Huber with threshold `k` px: quadratic within `k`, linear beyond.
    Huber(f64),
    /// Cauchy with scale `k` px: `ρ(s) = k² ln(1 + s/k²)`.
    Cauchy(f64),
}

impl Loss {
    /// `ρ(s)`.
    pub fn rho(self, s: f64) -> f64 {
        match self {
            Loss::Squared => s,
            Loss::Huber(k) => {
                if s <= k * k {
                    s
                } else {
                    2.0 * k * s.sqrt() - k * k
                }
            }
            Loss::Cauchy(k) => k * k * (s / (k * k)).ln_1p(),
        }
    }

    /// `ρ′(s)`, the weight of the block in the normal equations.
    pub fn weight(self, s: f64) -> f64 {
        match self {
            Loss::Squared => 1.0,
            Loss::Huber(k) => {
                if s <= k * k {
                    1.0
                } else {
                    k / s.sqrt()
                }
            }
            Loss::Cauchy(k) => 1.0 / (1.0 + s / (k * k)),
        }
    }
}

/// Stopping rules and damping of [`solve`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveOptions {
    /// Levenberg–Marquardt iterations at most.
    pub max_iterations: usize,
    /// Stop when the relative decrease of the cost falls below this.
    pub cost_tolerance: f64,
    /// Stop when the step is this small relative to the parameters.
    pub step_tolerance: f64,
    /// Initial Levenberg–Marquardt damping (relative to the diagonal).
    pub initial_damping: f64,
    /// The robust loss on each residual block.
    pub loss: Loss,
    /// How each step's linear system is solved.
    pub linear_solver: LinearSolver,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            max_iterations: 300,
            cost_tolerance: 1e-10,
            step_tolerance: 1e-12,
            initial_damping: 1e-6,
            loss: Loss::Squared,
            linear_solver: LinearSolver::Schur,
        }
    }
}

/// One iteration as reported for progress displays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iteration {
    /// The cost after the step (Σ of the loss over the residual blocks).
    pub cost: f64,
    /// `√(cost / rows)`, pixels.
    pub rms_px: f64,
    /// The damping the step was taken with.
    pub damping: f64,
    /// Length of the step.
    pub step_norm: f64,
    /// Whether the step lowered the cost (else it was undone).
    pub accepted: bool,
}

/// What [`solve`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveReport {
    /// Every iteration, accepted or not.
    pub iterations: Vec<Iteration>,
    /// The cost at the start.
    pub initial_cost: f64,
    /// The cost at the solution.
    pub final_cost: f64,
    /// Residual rows (two per residual block).
    pub residual_count: usize,
    /// Free parameters (tied ones not counted).
    pub parameter_count: usize,
    /// Whether a stopping rule was met before `max_iterations`.
    pub converged: bool,
    /// Covariance of every camera block (for unit observation variance; multiply by
    /// [`SolveReport::variance`]): the inverse of the reduced camera system at the solution.
    pub camera_covariance: Vec<DMatrix<f64>>,
    /// The robust weight `ρ′(s)` of every residual block at the solution (1 without a loss):
    /// the blocks the loss turned down are the outliers.
    pub weights: Vec<f64>,
}

impl SolveReport {
    /// Estimated observation variance per residual row: `cost / (rows − parameters)`.
    pub fn variance(&self) -> f64 {
        let dof = self.residual_count.saturating_sub(self.parameter_count).max(1);
        self.final_cost / dof as f64
    }
}

/// Why the engine failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// The start's residuals cannot be computed.
    #[error("the initial parameters are invalid (a point behind a camera or not finite)")]
    InvalidStart,
    /// No step can be solved for, even heavily damped.
    #[error("the reduced camera system is singular: some parameters are not determined by the data")]
    Singular,
    /// A [`Tie`] names a missing parameter, is given twice or forms a cycle.
    #[error("a tie between camera parameters is invalid: {0}")]
    InvalidTie(String),
}

/// The normal equations reduced to the camera blocks.
struct Reduced {
    /// Offsets and sizes of each camera block in the reduced system.
    offsets: Vec<usize>,
    dims: Vec<usize>,
    s: DMatrix<f64>,
    g: DVector<f64>,
    /// Per nuisance block: V (6×6), g_n (6), and W (camera-params × 6) rows by camera.
    v: Vec<SMatrix<f64, MAX_NUISANCE, MAX_NUISANCE>>,
    gn: Vec<SVector<f64, MAX_NUISANCE>>,
    w: Vec<WBlocks>,
    /// Diagonal of the undamped normal equations, for Marquardt scaling.
    diag_c: DVector<f64>,
    diag_n: Vec<SVector<f64, MAX_NUISANCE>>,
}

/// One nuisance block's `W` blocks, by camera.
type WBlocks = Vec<(usize, WBlock)>;

/// One chunk's share of the normal equations: per camera `JᵀJ` (upper triangle) and `Jᵀr`,
/// per nuisance block of the chunk's range `V`, `gₙ` and the `W` blocks.
struct Part {
    u: Vec<SMatrix<f64, MAX_CAMERA, MAX_CAMERA>>,
    g: Vec<SVector<f64, MAX_CAMERA>>,
    first: usize,
    v: Vec<VBlock>,
    gn: Vec<SVector<f64, MAX_NUISANCE>>,
    w: Vec<WBlocks>,
}

impl Part {
    /// `views(n)`: how many cameras nuisance block `n` may see at most (its `W` blocks'
    /// room, so that a block seen by forty cameras is not reallocated five times).
    fn new(cameras: usize, nuisance: std::ops::Range<usize>, views: impl Fn(usize) -> usize) -> Self {
        Self::reusing(cameras, nuisance, views, Vec::new())
    }

    /// [`Part::new`] in the `W` storage of a previous build (`recycled[k]` for nuisance
    /// block `first + k`, emptied here): a studio's W blocks are most of a gigabyte, and
    /// allocated afresh each build they were faulted in and zeroed by the kernel again, half
    /// of each relinearisation.
    fn reusing(
        cameras: usize,
        nuisance: std::ops::Range<usize>,
        views: impl Fn(usize) -> usize,
        mut recycled: Vec<WBlocks>,
    ) -> Self {
        let n = nuisance.len();
        let first = nuisance.start;
        recycled.truncate(n);
        for w in &mut recycled {
            w.clear();
        }
        let fresh = recycled.len();
        recycled.extend((first + fresh..nuisance.end).map(|k| Vec::with_capacity(views(k).min(cameras))));
        Part {
            u: vec![SMatrix::zeros(); cameras],
            g: vec![SVector::zeros(); cameras],
            first,
            v: vec![VBlock::zeros(); n],
            gn: vec![SVector::zeros(); n],
            w: recycled,
        }
    }
}

/// Adds one residual block to a part: the hot loop of every step. Columns are updated in
/// whole groups of four rows from contiguous copies of the Jacobian's two rows, so that the
/// loops are fixed-length and vectorise: `U`'s columns up to the first multiple of four past
/// the diagonal (the rows below it are never read), `W`'s over all its rows (the Jacobian's
/// unused columns are zero).
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn accumulate(part: &mut Part, b: &ResidualBlock, d: usize) {
    const LANES: usize = 4;
    let jc = &b.d_camera;
    let (r0, r1) = (b.residual[0], b.residual[1]);
    let row0: [f64; MAX_CAMERA] = std::array::from_fn(|i| jc[(0, i)]);
    let row1: [f64; MAX_CAMERA] = std::array::from_fn(|i| jc[(1, i)]);
    let update = |dst: &mut [f64], b0: f64, b1: f64| {
        for ((dst, a0), a1) in dst.chunks_exact_mut(LANES).zip(row0.chunks_exact(LANES)).zip(row1.chunks_exact(LANES)) {
            for k in 0..LANES {
                dst[k] += a0[k] * b0 + a1[k] * b1;
            }
        }
    };
    let ub = part.u[b.camera].as_mut_slice();
    for j in 0..d {
        update(&mut ub[j * MAX_CAMERA..][..(j / LANES + 1) * LANES], row0[j], row1[j]);
    }
    let gb = &mut part.g[b.camera];
    for i in 0..d {
        gb[i] += row0[i] * r0 + row1[i] * r1;
    }
    if let Some(n) = b.nuisance {
        let n = n - part.first;
        let jn = &b.d_nuisance;
        let (n0, n1): ([f64; MAX_NUISANCE], [f64; MAX_NUISANCE]) =
            (std::array::from_fn(|i| jn[(0, i)]), std::array::from_fn(|i| jn[(1, i)]));
        let (v, gn) = (part.v[n].as_mut_slice(), &mut part.gn[n]);
        for j in 0..MAX_NUISANCE {
            for i in 0..MAX_NUISANCE {
                v[j * MAX_NUISANCE + i] += n0[i] * n0[j] + n1[i] * n1[j];
            }
            gn[j] += n0[j] * r0 + n1[j] * r1;
        }
        let w = &mut part.w[n];
        let slot = w.iter().position(|(c, _)| *c == b.camera).unwrap_or_else(|| {
            w.push((b.camera, WBlock::zeros()));
            w.len() - 1
        });
        let wb = w[slot].1.as_mut_slice();
        for j in 0..MAX_NUISANCE {
            update(&mut wb[j * MAX_CAMERA..][..MAX_CAMERA], n0[j], n1[j]);
        }
    }
}

/// The reduced system from the parts, summed in chunk order.
fn assemble(parts: Vec<Part>, camera_dims: &[usize]) -> Reduced {
    let mut offsets = Vec::with_capacity(camera_dims.len() + 1);
    offsets.push(0);
    for d in camera_dims {
        offsets.push(offsets.last().copied().unwrap_or(0) + d);
    }
    let n_c = offsets[camera_dims.len()];
    let mut u = DMatrix::zeros(n_c, n_c);
    let mut g = DVector::zeros(n_c);
    let (mut v, mut gn, mut w) = (Vec::new(), Vec::new(), Vec::new());
    for part in parts {
        for (c, &d) in camera_dims.iter().enumerate() {
            let o = offsets[c];
            for j in 0..d {
                for i in 0..=j {
                    u[(o + i, o + j)] += part.u[c][(i, j)];
                }
                g[o + j] += part.g[c][j];
            }
        }
        v.extend(part.v);
        gn.extend(part.gn);
        w.extend(part.w);
    }
    for j in 0..n_c {
        for i in (j + 1)..n_c {
            u[(i, j)] = u[(j, i)];
        }
    }
    let diag_c = u.diagonal();
    let diag_n = v.iter().map(SMatrix::diagonal).collect();
    Reduced { offsets, dims: camera_dims.to_vec(), s: u, g, v, gn, w, diag_c, diag_n }
}

/// The normal equations from stored residual blocks (for the QR solvers and tests).
fn build(blocks: &[ResidualBlock], camera_dims: &[usize], nuisance_dims: &[usize]) -> Reduced {
    let mut part = Part::new(camera_dims.len(), 0..nuisance_dims.len(), |_| 8);
    for b in blocks {
        accumulate(&mut part, b, camera_dims[b.camera]);
    }
    assemble(vec![part], camera_dims)
}

/// The residual blocks grouped by nuisance block: those of block `n` are
/// `order[starts[n]..starts[n + 1]]`, the camera-only ones come last.
struct Layout {
    order: Vec<usize>,
    starts: Vec<usize>,
}

impl Layout {
    fn new(nuisance_of: &[Option<usize>], n_nuisance: usize) -> Self {
        let mut counts = vec![0usize; n_nuisance + 1];
        for n in nuisance_of {
            counts[n.unwrap_or(n_nuisance)] += 1;
        }
        let mut starts = vec![0usize; n_nuisance + 2];
        for k in 0..=n_nuisance {
            starts[k + 1] = starts[k] + counts[k];
        }
        let mut next = starts.clone();
        let mut order = vec![0usize; nuisance_of.len()];
        for (i, n) in nuisance_of.iter().enumerate() {
            let k = n.unwrap_or(n_nuisance);
            order[next[k]] = i;
            next[k] += 1;
        }
        Layout { order, starts }
    }
}

/// Linearisation fused with the normal equations, in parallel over fixed chunks of nuisance
/// blocks: no residual block is stored. `None` when a block is invalid.
fn build_fused<P: Problem>(
    problem: &P,
    loss: Loss,
    layout: &Layout,
    camera_dims: &[usize],
    nuisance_dims: &[usize],
    recycled: Vec<WBlocks>,
) -> Option<Reduced> {
    let n_n = nuisance_dims.len();
    // The previous build's W storage, handed to the chunks that fill the same blocks.
    let mut recycled = recycled.into_iter();
    let storage: Vec<std::sync::Mutex<Vec<WBlocks>>> =
        (0..n_n).step_by(CHUNK).map(|_| std::sync::Mutex::new(recycled.by_ref().take(CHUNK).collect())).collect();
    let run = |range: std::ops::Range<usize>, residuals: &[usize]| -> Option<Part> {
        let reuse = storage
            .get(range.start / CHUNK)
            .filter(|_| !range.is_empty())
            .map(|m| std::mem::take(&mut *m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)))
            .unwrap_or_default();
        let mut part = Part::reusing(camera_dims.len(), range, |n| layout.starts[n + 1] - layout.starts[n], reuse);
        let mut b = ResidualBlock::zeros();
        for &i in residuals {
            if !weighted(problem, loss, i, &mut b) {
                return None;
            }
            accumulate(&mut part, &b, camera_dims[b.camera]);
        }
        Some(part)
    };
    let mut parts: Vec<Option<Part>> = chunked(n_n, |range| {
        let residuals = &layout.order[layout.starts[range.start]..layout.starts[range.end]];
        run(range, residuals)
    });
    parts.push(run(n_n..n_n, &layout.order[layout.starts[n_n]..]));
    Some(assemble(parts.into_iter().collect::<Option<Vec<Part>>>()?, camera_dims))
}

/// Residual block `i` with the robust loss applied as a row weight `√ρ′(s)`, into `b`;
/// `false` when it is invalid.
fn weighted<P: Problem>(problem: &P, loss: Loss, i: usize, b: &mut ResidualBlock) -> bool {
    if !problem.linearize(i, b) {
        return false;
    }
    if loss != Loss::Squared {
        let w = loss.weight(b.residual.norm_squared()).sqrt();
        b.residual *= w;
        b.d_camera *= w;
        b.d_nuisance *= w;
    }
    true
}

/// The linear solver of each Gauss–Newton step. Both give the same step (tested).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinearSolver {
    /// Schur complement of the normal equations, dense Cholesky of the camera system: the
    /// fastest; the default.
    #[default]
    Schur,
    /// The paper's Householder approach made linear in the recordings ("square-root bundle
    /// adjustment"): a Householder QR of each nuisance block's rows, then a dense QR of the
    /// reduced camera rows. Never forms JᵀJ, so it keeps twice the digits on
    /// ill-conditioned problems.
    BlockQr,
    /// faer's sparse QR of the whole damped Jacobian (the design's reference solver; the
    /// symbolic analysis is done once per solve, the numeric factorisation per step). Needs
    /// no block structure; slow for many recordings (faer's numeric phase is quadratic in the
    /// number of child fronts).
    SparseQr,
}

/// The damped least-squares step by faer's sparse QR of `[J; √(λD)]`.
fn step_sparse_qr(
    blocks: &[ResidualBlock],
    r: &Reduced,
    nuisance_dims: &[usize],
    damping: f64,
    symbolic: &mut Option<faer::sparse::linalg::solvers::SymbolicQr<usize>>,
    ties: Option<&Reparam>,
) -> Option<(DVector<f64>, Vec<SVector<f64, MAX_NUISANCE>>)> {
    use faer::prelude::SolveLstsq;
    use faer::sparse::{SparseColMat, Triplet};
    let n_c = r.s.nrows();
    // The unknown and factor of each camera column (itself without ties).
    let column = |k: usize| ties.map_or((k, 1.0), |t| t.column[k]);
    let n_cz = ties.map_or(n_c, |t| t.free);
    let mut noff = Vec::with_capacity(nuisance_dims.len());
    let mut n_total = n_cz;
    for d in nuisance_dims {
        noff.push(n_total);
        n_total += d;
    }
    let rows = 2 * blocks.len() + n_c + (n_total - n_cz);
    let mut triplets = Vec::with_capacity(blocks.len() * 2 * (MAX_CAMERA + MAX_NUISANCE) + n_total);
    let mut rhs = faer::Mat::<f64>::zeros(rows, 1);
    for (k, b) in blocks.iter().enumerate() {
        for i in 0..2 {
            let row = 2 * k + i;
            for j in 0..r.dims[b.camera] {
                let (z, f) = column(r.offsets[b.camera] + j);
                triplets.push(Triplet::new(row, z, f * b.d_camera[(i, j)]));
            }
            if let Some(n) = b.nuisance {
                for j in 0..nuisance_dims[n] {
                    triplets.push(Triplet::new(row, noff[n] + j, b.d_nuisance[(i, j)]));
                }
            }
            rhs[(row, 0)] = b.residual[i];
        }
    }
    let mut row = 2 * blocks.len();
    for i in 0..n_c {
        let (z, f) = column(i);
        triplets.push(Triplet::new(row, z, f * (damping * r.diag_c[i].max(1e-12)).sqrt()));
        row += 1;
    }
    for (n, d) in nuisance_dims.iter().enumerate() {
        for j in 0..*d {
            // A block no residual touches gets unit rows: its step is then zero.
            let w = if r.w[n].is_empty() { 1.0 } else { (damping * r.diag_n[n][j].max(1e-12)).sqrt() };
            triplets.push(Triplet::new(row, noff[n] + j, w));
            row += 1;
        }
    }
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(rows, n_total, &triplets).ok()?;
    if symbolic.is_none() {
        *symbolic = faer::sparse::linalg::solvers::SymbolicQr::try_new(a.symbolic()).ok();
    }
    let qr = faer::sparse::linalg::solvers::Qr::try_new_with_symbolic(symbolic.clone()?, a.as_ref()).ok()?;
    qr.solve_lstsq_in_place(rhs.as_mut());
    let z = DVector::from_fn(n_cz, |i, _| rhs[(i, 0)]);
    let dc = ties.map_or(z.clone(), |t| t.expand(&z));
    let dn = nuisance_dims
        .iter()
        .enumerate()
        .map(|(n, d)| SVector::<f64, MAX_NUISANCE>::from_fn(|j, _| if j < *d { rhs[(noff[n] + j, 0)] } else { 0.0 }))
        .collect();
    Some((dc, dn))
}

/// [`LinearSolver::BlockQr`]: the same damped step as [`step`], by orthogonal transforms.
fn step_qr(
    blocks: &[ResidualBlock],
    r: &Reduced,
    nuisance_dims: &[usize],
    damping: f64,
    ties: Option<&Reparam>,
) -> Option<(DVector<f64>, Vec<SVector<f64, MAX_NUISANCE>>)> {
    let n_c = r.s.nrows();
    let mut by_nuisance: Vec<Vec<&ResidualBlock>> = vec![Vec::new(); nuisance_dims.len()];
    let mut camera_only = Vec::new();
    for b in blocks {
        match b.nuisance {
            Some(n) => by_nuisance[n].push(b),
            None => camera_only.push(b),
        }
    }
    // Rows of the reduced camera problem, [B | b], in global camera columns.
    let mut reduced_rows: Vec<DVector<f64>> = Vec::new();
    // Per nuisance block: R_n (dim × dim), R_nc (dim × local cameras), q_n, local camera list.
    let mut eliminated = Vec::with_capacity(nuisance_dims.len());
    for (n, rows) in by_nuisance.iter().enumerate() {
        let dim = nuisance_dims[n];
        let cams: Vec<usize> = r.w[n].iter().map(|(c, _)| *c).collect();
        let mut local = Vec::with_capacity(cams.len());
        let mut width = dim;
        for &c in &cams {
            local.push(width);
            width += r.dims[c];
        }
        if rows.is_empty() || dim == 0 {
            eliminated.push(None);
            continue;
        }
        let m = 2 * rows.len() + dim;
        let mut a = DMatrix::zeros(m, width + 1);
        for (k, b) in rows.iter().enumerate() {
            let lc = local[cams.iter().position(|c| *c == b.camera)?];
            for i in 0..2 {
                for j in 0..dim {
                    a[(2 * k + i, j)] = b.d_nuisance[(i, j)];
                }
                for j in 0..r.dims[b.camera] {
                    a[(2 * k + i, lc + j)] = b.d_camera[(i, j)];
                }
                a[(2 * k + i, width)] = b.residual[i];
            }
        }
        for j in 0..dim {
            a[(2 * rows.len() + j, j)] = (damping * r.diag_n[n][j].max(1e-12)).sqrt();
        }
        let rq = a.qr().r();
        // Rows below the nuisance block are the block's contribution to the cameras.
        for i in dim..rq.nrows() {
            let mut row = DVector::zeros(n_c + 1);
            for (ci, &c) in cams.iter().enumerate() {
                for j in 0..r.dims[c] {
                    row[r.offsets[c] + j] = rq[(i, local[ci] + j)];
                }
            }
            row[n_c] = rq[(i, width)];
            reduced_rows.push(row);
        }
        eliminated.push(Some((rq.rows(0, dim).clone_owned(), cams, local, width)));
    }
    for b in camera_only {
        for i in 0..2 {
            let mut row = DVector::zeros(n_c + 1);
            let o = r.offsets[b.camera];
            for j in 0..r.dims[b.camera] {
                row[o + j] = b.d_camera[(i, j)];
            }
            row[n_c] = b.residual[i];
            reduced_rows.push(row);
        }
    }
    for i in 0..n_c {
        let mut row = DVector::zeros(n_c + 1);
        row[i] = (damping * r.diag_c[i].max(1e-12)).sqrt();
        reduced_rows.push(row);
    }
    let mut b = DMatrix::zeros(reduced_rows.len(), n_c + 1);
    for (i, row) in reduced_rows.iter().enumerate() {
        b.set_row(i, &row.transpose());
    }
    // With ties the columns are the free parameters' (`B·T`; the damping rows too).
    let b = match ties {
        Some(t) => t.reduce_columns(&b),
        None => b,
    };
    let n_free = b.ncols() - 1;
    let rb = b.qr().r();
    let z = rb
        .view((0, 0), (n_free, n_free))
        .solve_upper_triangular(&rb.view((0, n_free), (n_free, 1)).clone_owned())?
        .column(0)
        .clone_owned();
    let dc = match ties {
        Some(t) => t.expand(&z),
        None => z,
    };
    let dn = eliminated
        .iter()
        .enumerate()
        .map(|(n, e)| {
            let mut out = SVector::<f64, MAX_NUISANCE>::zeros();
            if let Some((rn, cams, local, width)) = e {
                let dim = nuisance_dims[n];
                let mut rhs = rn.column(*width).clone_owned();
                for (ci, &c) in cams.iter().enumerate() {
                    let d = r.dims[c];
                    rhs -= rn.view((0, local[ci]), (dim, d)) * dc.rows(r.offsets[c], d);
                }
                if let Some(x) = rn.view((0, 0), (dim, dim)).solve_upper_triangular(&rhs) {
                    for j in 0..dim {
                        out[j] = x[j];
                    }
                }
            }
            out
        })
        .collect();
    Some((dc, dn))
}

/// Nuisance blocks per chunk of the parallel loops. The chunks are fixed by the problem
/// alone and their sums added in order, so the result is the same bit for bit however many
/// threads run them.
const CHUNK: usize = 256;

/// The machine's cores, asked once: [`std::thread::available_parallelism`] reads the
/// cgroup files on every call, which cost 7 % of a one-camera plate calibration.
fn core_count() -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, std::num::NonZero::get))
}

/// `f` over fixed chunks of `0..n`, on up to [`core_count`]
/// threads; results in chunk order.
pub(crate) fn chunked<T: Send>(n: usize, f: impl Fn(std::ops::Range<usize>) -> T + Sync) -> Vec<T> {
    chunked_by(n, CHUNK, f)
}

/// `f(i)` for every `i < n`, on the cores, in order (for a few costly independent tasks).
pub(crate) fn each<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    chunked_by(n, 1, |range| f(range.start))
}

/// [`chunked`] with chunks of `size`.
fn chunked_by<T: Send>(n: usize, size: usize, f: impl Fn(std::ops::Range<usize>) -> T + Sync) -> Vec<T> {
    let chunks: Vec<std::ops::Range<usize>> = (0..n).step_by(size).map(|s| s..(s + size).min(n)).collect();
    let threads = core_count().min(chunks.len());
    if threads <= 1 {
        return chunks.into_iter().map(f).collect();
    }
    let f = &f;
    let chunks = &chunks;
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                scope.spawn(move || chunks.iter().skip(t).step_by(threads).map(|r| f(r.clone())).collect::<Vec<T>>())
            })
            .collect();
        let mut per_worker: Vec<std::vec::IntoIter<T>> = workers
            .into_iter()
            .map(|w| w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)).into_iter())
            .collect();
        (0..chunks.len()).filter_map(|i| per_worker[i % threads].next()).collect()
    })
}

/// One chunk's share of the Schur complement: `Σ Wₙ Vₙ⁻¹ Wₙᵀ` (upper triangle),
/// `Σ Wₙ Vₙ⁻¹ gₙ` and the chunk's `Vₙ⁻¹`; `None` if a block is not positive definite.
type SchurPart = Option<(DMatrix<f64>, DVector<f64>, Vec<VBlock>)>;

/// Each nuisance block is factored once (`V = L Lᵀ`); with `Yₐ = L⁻¹ Wₐᵀ` the update of
/// camera pair (a, b) is `Yₐᵀ Y_b` over the used rows and columns only, upper block
/// triangle only: this loop is most of the time of a large problem.
///
/// With `dense`, the `Yₐ` of all the chunk's blocks are instead written side by side into
/// one matrix `Y` (a row per nuisance parameter, a column per camera parameter) and the
/// update is `YᵀY` by faer's blocked kernel, which runs at about three times the pair
/// updates' rate where most blocks see most cameras (see [`dense_schur`]).
#[multiversion::multiversion(targets("x86_64+avx2+fma", "x86_64+avx"))]
fn schur_part(
    r: &Reduced,
    nuisance_dims: &[usize],
    damping: f64,
    blocks: std::ops::Range<usize>,
    dense: Option<&mut DenseScratch>,
) -> SchurPart {
    let n_c = r.s.nrows();
    // The dense path adds its update into the scratch's S; the pair updates into their own.
    let (dense_s, dense_y) = match dense {
        Some(DenseScratch { s, y }) => (Some(s), Some(y)),
        None => (None, None),
    };
    let mut s = if dense_s.is_some() { DMatrix::<f64>::zeros(0, 0) } else { DMatrix::<f64>::zeros(n_c, n_c) };
    let mut rhs = DVector::<f64>::zeros(n_c);
    let mut v_inv = Vec::with_capacity(blocks.len());
    let mut y: Vec<WBlock> = Vec::new();
    let dense_rows: usize = if dense_s.is_some() { blocks.clone().map(|n| nuisance_dims[n]).sum() } else { 0 };
    let mut no_scratch = faer::Mat::<f64>::zeros(0, 0);
    let mut y_dense = match dense_y {
        Some(y) => {
            if y.nrows() < dense_rows {
                *y = faer::Mat::zeros(dense_rows, n_c);
            }
            let mut rows = y.as_mut().subrows_mut(0, dense_rows);
            rows.fill(0.0);
            rows
        }
        None => no_scratch.as_mut(),
    };
    let mut dense_row = 0;
    for n in blocks {
        let dim = nuisance_dims[n];
        if r.w[n].is_empty() {
            // A block no residual touches has no step (and no say in the cameras).
            v_inv.push(VBlock::zeros());
            continue;
        }
        let mut vd = r.v[n];
        for i in 0..MAX_NUISANCE {
            if i < dim {
                vd[(i, i)] += damping * r.diag_n[n][i].max(1e-12);
            } else {
                vd[(i, i)] = 1.0; // unused columns
            }
        }
        let l_inv = vd.cholesky()?.l().solve_lower_triangular(&VBlock::identity())?;
        let z = l_inv * r.gn[n];
        // Yₐᵀ = Wₐ L⁻ᵀ (camera rows × 6), column k contiguous; unused columns are zero.
        y.clear();
        for (c, wc) in &r.w[n] {
            let (o, d) = (r.offsets[*c], r.dims[*c]);
            // Column k of Yₐᵀ = Σ_{m ≤ k} L⁻¹[k, m]·(column m of Wₐ), over the used rows.
            let mut yc = WBlock::zeros();
            {
                let (dst, src) = (yc.as_mut_slice(), wc.as_slice());
                for k in 0..dim {
                    for m in 0..=k {
                        let f = l_inv[(k, m)];
                        for (a, b) in dst[k * MAX_CAMERA..][..d].iter_mut().zip(&src[m * MAX_CAMERA..][..d]) {
                            *a += f * b;
                        }
                    }
                }
            }
            for i in 0..d {
                rhs[o + i] += yc.row(i).transpose().dot(&z);
            }
            y.push(yc);
        }
        if dense_rows > 0 {
            for ((c, _), yc) in r.w[n].iter().zip(&y) {
                let (o, d) = (r.offsets[*c], r.dims[*c]);
                for k in 0..dim {
                    for (i, v) in yc.as_slice()[k * MAX_CAMERA..][..d].iter().enumerate() {
                        y_dense[(dense_row + k, o + i)] = *v;
                    }
                }
            }
            dense_row += dim;
            v_inv.push(l_inv.transpose() * l_inv);
            continue;
        }
        let data = s.as_mut_slice();
        for (ia, (ca, _)) in r.w[n].iter().enumerate() {
            let (oa, da) = (r.offsets[*ca], r.dims[*ca]);
            let ya = y[ia].as_slice();
            for (ib, (cb, _)) in r.w[n].iter().enumerate() {
                let (ob, db) = (r.offsets[*cb], r.dims[*cb]);
                if oa > ob {
                    continue;
                }
                let yb = y[ib].as_slice();
                let column_of = |j: usize| (ob + j) * n_c + oa;
                // Σₖ unrolled over the block's own dimension; the rows vectorise.
                match dim {
                    3 => pair_update::<3>(data, ya, yb, da, db, oa == ob, column_of),
                    5 => pair_update::<5>(data, ya, yb, da, db, oa == ob, column_of),
                    _ => pair_update::<MAX_NUISANCE>(data, ya, yb, da, db, oa == ob, column_of),
                }
            }
        }
        v_inv.push(l_inv.transpose() * l_inv);
    }
    if let Some(dense_s) = dense_s {
        use faer::linalg::matmul::triangular::{BlockStructure, matmul};
        let upper = faer::MatMut::from_column_major_slice_mut(dense_s.as_mut_slice(), n_c, n_c);
        let y_dense = y_dense.as_ref();
        matmul(
            upper,
            BlockStructure::TriangularUpper,
            faer::Accum::Add,
            y_dense.transpose(),
            BlockStructure::Rectangular,
            y_dense,
            BlockStructure::Rectangular,
            1.0,
            faer::Par::Seq,
        );
    }
    Some((s, rhs, v_inv))
}

/// The dense path's working memory, kept over a group of chunks: each chunk of a studio's
/// wand made an n_c² update and a dense Y of its rows afresh (7.5 MB), 880 MB faulted in and
/// zeroed by the kernel at every elimination.
struct DenseScratch {
    /// The group's `Σ YᵀY` (upper triangle).
    s: DMatrix<f64>,
    /// One chunk's Y, rows by nuisance dimension, columns by camera parameter.
    y: faer::Mat<f64>,
}

/// Groups of chunks the dense elimination sums in: fixed, so that the result does not
/// depend on the thread count, and few, so that there are few updates of n_c² to add.
const DENSE_GROUPS: usize = 8;

/// [`schur_part`] densely over `blocks` a chunk at a time, into one working memory.
fn dense_group(r: &Reduced, nuisance_dims: &[usize], damping: f64, blocks: std::ops::Range<usize>) -> SchurPart {
    let n_c = r.s.nrows();
    let mut scratch = DenseScratch { s: DMatrix::zeros(n_c, n_c), y: faer::Mat::zeros(0, n_c) };
    let mut rhs = DVector::<f64>::zeros(n_c);
    let mut v_inv = Vec::with_capacity(blocks.len());
    for start in blocks.clone().step_by(CHUNK) {
        let chunk = start..(start + CHUNK).min(blocks.end);
        let (_, dg, vi) = schur_part(r, nuisance_dims, damping, chunk, Some(&mut scratch))?;
        rhs += dg;
        v_inv.extend(vi);
    }
    Some((scratch.s, rhs, v_inv))
}

/// Camera parameters from which on [`schur_part`] may form the updates densely.
const DENSE_SCHUR_PARAMETERS: usize = 128;

/// Whether [`schur_part`] forms the updates of `blocks` densely: a camera system of at
/// least [`DENSE_SCHUR_PARAMETERS`] (smaller ones keep the pair updates, bit for bit),
/// whose blocks see on average a third or more of its parameter pairs (a studio's wand
/// frame is seen by most of its cameras; a large site's points by a few). Fixed by the
/// problem alone, so the result does not depend on the thread count.
fn dense_schur(r: &Reduced, blocks: std::ops::Range<usize>) -> bool {
    let n_c = r.s.nrows();
    if n_c < DENSE_SCHUR_PARAMETERS || blocks.is_empty() {
        return false;
    }
    let seen: usize = blocks
        .clone()
        .map(|n| {
            let p: usize = r.w[n].iter().map(|(c, _)| r.dims[*c]).sum();
            p * p
        })
        .sum();
    3 * seen >= blocks.len() * n_c * n_c
}

/// `S[a, b] += Yₐᵀ Y_b` for one camera pair, `K` the nuisance block's dimension (the
/// columns beyond it are zero); on the diagonal (`same`) only the upper triangle.
// Always inlined: it must be compiled into the AVX2 clone of its caller.
#[allow(clippy::inline_always)]
#[inline(always)]
fn pair_update<const K: usize>(
    data: &mut [f64],
    ya: &[f64],
    yb: &[f64],
    da: usize,
    db: usize,
    same: bool,
    column_of: impl Fn(usize) -> usize,
) {
    for j in 0..db {
        let rows = if same { j + 1 } else { da };
        let f: [f64; K] = std::array::from_fn(|k| yb[k * MAX_CAMERA + j]);
        let cols: [&[f64]; K] = std::array::from_fn(|k| &ya[k * MAX_CAMERA..][..rows]);
        for (i, dst) in data[column_of(j)..][..rows].iter_mut().enumerate() {
            let mut acc = 0.0;
            for k in 0..K {
                acc += cols[k][i] * f[k];
            }
            *dst += acc;
        }
    }
}

/// The reduced camera system `S − Σₙ Wₙ Vₙ⁻¹ Wₙᵀ`, `g − Σₙ Wₙ Vₙ⁻¹ gₙ` with the damping on
/// the diagonals, and every `Vₙ⁻¹` for the back-substitution.
fn eliminate(r: &Reduced, nuisance_dims: &[usize], damping: f64) -> Option<(DMatrix<f64>, DVector<f64>, Vec<VBlock>)> {
    let n_c = r.s.nrows();
    let mut s = r.s.clone();
    for i in 0..n_c {
        s[(i, i)] += damping * r.diag_c[i].max(1e-12);
    }
    let mut rhs = r.g.clone();
    let mut v_inv = Vec::with_capacity(r.v.len());
    let parts = if dense_schur(r, 0..r.v.len()) {
        let group = r.v.len().div_ceil(CHUNK).div_ceil(DENSE_GROUPS) * CHUNK;
        chunked_by(r.v.len(), group, |blocks| dense_group(r, nuisance_dims, damping, blocks))
    } else {
        chunked(r.v.len(), |blocks| schur_part(r, nuisance_dims, damping, blocks, None))
    };
    for part in parts {
        let (ds, dg, vi) = part?;
        s -= ds;
        rhs -= dg;
        v_inv.extend(vi);
    }
    for j in 0..n_c {
        for i in (j + 1)..n_c {
            s[(i, j)] = s[(j, i)];
        }
    }
    Some((s, rhs, v_inv))
}

/// The Cholesky factor of a reduced camera system (of its free part, with ties).
type CameraFactor = nalgebra::linalg::Cholesky<f64, nalgebra::Dyn>;

/// Solves the damped system; returns the camera and nuisance steps and the factor of the
/// camera system (undamped, it gives the covariance: [`camera_covariance`]).
fn step(
    r: &Reduced,
    nuisance_dims: &[usize],
    damping: f64,
    ties: Option<&Reparam>,
) -> Option<(DVector<f64>, Vec<SVector<f64, MAX_NUISANCE>>, CameraFactor)> {
    let (s, rhs, v_inv) = eliminate(r, nuisance_dims, damping)?;
    let (dc, factor) = match ties {
        None => {
            let factor = s.cholesky()?;
            (factor.solve(&rhs), factor)
        }
        Some(t) => {
            let (sz, gz) = t.reduce(&s, &rhs);
            let factor = sz.cholesky()?;
            (t.expand(&factor.solve(&gz)), factor)
        }
    };
    // Back-substitution: δn = V⁻¹ (g_n − Wᵀ δc), independent per block, so in parallel
    // over the fixed chunks (the result does not depend on the thread count).
    let back = |n: usize| {
        let mut rhs_n = r.gn[n];
        for (c, wc) in &r.w[n] {
            let (o, d) = (r.offsets[*c], r.dims[*c]);
            let x = &dc.as_slice()[o..o + d];
            for k in 0..MAX_NUISANCE {
                rhs_n[k] -= wc.as_slice()[k * MAX_CAMERA..][..d].iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
            }
        }
        v_inv[n] * rhs_n
    };
    let dn = chunked(r.gn.len(), |range| range.map(back).collect::<Vec<_>>()).into_iter().flatten().collect();
    Some((dc, dn, factor))
}

/// Minimises the problem's cost by Levenberg–Marquardt; `on_iteration` sees each iteration.
pub fn solve<P: Problem>(
    problem: &mut P,
    options: &SolveOptions,
    mut on_iteration: impl FnMut(&Iteration),
) -> Result<SolveReport, SolveError> {
    let camera_dims = problem.camera_dims();
    let nuisance_dims = problem.nuisance_dims();
    let camera_ties = problem.camera_ties();
    let offsets: Vec<usize> = std::iter::once(0)
        .chain(camera_dims.iter().scan(0, |sum, d| {
            *sum += d;
            Some(*sum)
        }))
        .collect();
    let ties = Reparam::new(&camera_ties, &offsets, &camera_dims)?;
    let loss = options.loss;
    // Σ ρ(sᵢ) in parallel over fixed chunks, summed in order.
    let robust_cost = |problem: &P| -> Option<f64> {
        chunked_by(problem.residual_count(), 16 * CHUNK, |range| {
            range.map(|i| problem.squared_residual(i).map(|s| loss.rho(s))).sum::<Option<f64>>()
        })
        .into_iter()
        .sum()
    };
    let n_res = problem.residual_count();
    // The grouping of the fused build (the start's linearisation below checks the start).
    let nuisance_of: Vec<Option<usize>> = (0..n_res).map(|i| problem.nuisance_of(i)).collect();
    let layout = Layout::new(&nuisance_of, nuisance_dims.len());
    // The QR solvers need the residual blocks themselves; the Schur solver only their sums.
    let keep_blocks = options.linear_solver != LinearSolver::Schur;
    let relinearize = |problem: &P, recycled: Vec<WBlocks>| -> Option<(Reduced, Vec<ResidualBlock>)> {
        if keep_blocks {
            let blocks = (0..n_res)
                .map(|i| {
                    let mut b = ResidualBlock::zeros();
                    weighted(problem, loss, i, &mut b).then_some(b)
                })
                .collect::<Option<Vec<ResidualBlock>>>()?;
            Some((build(&blocks, &camera_dims, &nuisance_dims), blocks))
        } else {
            Some((build_fused(problem, loss, &layout, &camera_dims, &nuisance_dims, recycled)?, Vec::new()))
        }
    };
    let (mut reduced, mut blocks) = relinearize(problem, Vec::new()).ok_or(SolveError::InvalidStart)?;
    let mut cost = robust_cost(problem).ok_or(SolveError::InvalidStart)?;
    if !cost.is_finite() {
        return Err(SolveError::InvalidStart);
    }
    let initial_cost = cost;
    let rows = 2 * n_res;
    let params: usize = camera_dims.iter().sum::<usize>() - camera_ties.len() + nuisance_dims.iter().sum::<usize>();
    let mut damping = options.initial_damping;
    let mut iterations = Vec::new();
    let mut converged = false;
    // Nielsen's damping update: ν doubles on every rejected step in a row.
    let mut nu = 2.0;
    let mut symbolic = None;
    // Near the minimum (the last step decreased the cost by less than NEAR_MINIMUM of it,
    // as the model predicted) the steps are Gauss–Newton's: undamped, the system of the
    // step that finds nothing left to gain is the covariance's too.
    let mut near_minimum = false;
    let mut undamped_failed = false;
    let mut factor_here: Option<CameraFactor> = None;
    for _ in 0..options.max_iterations {
        let lambda = if near_minimum && !undamped_failed { 0.0 } else { damping };
        let solved = match options.linear_solver {
            LinearSolver::Schur => {
                step(&reduced, &nuisance_dims, lambda, ties.as_ref()).map(|(dc, dn, f)| (dc, dn, Some(f)))
            }
            LinearSolver::BlockQr => {
                step_qr(&blocks, &reduced, &nuisance_dims, lambda, ties.as_ref()).map(|(dc, dn)| (dc, dn, None))
            }
            LinearSolver::SparseQr => {
                step_sparse_qr(&blocks, &reduced, &nuisance_dims, lambda, &mut symbolic, ties.as_ref())
                    .map(|(dc, dn)| (dc, dn, None))
            }
        };
        let Some((dc, dn, factor)) = solved else {
            if lambda == 0.0 {
                undamped_failed = true;
                continue;
            }
            damping *= nu;
            nu *= 2.0;
            if damping > 1e12 {
                return Err(SolveError::Singular);
            }
            continue;
        };
        // Decrease predicted by the linear model: δᵀg + λ·δᵀDδ (cost = Σ r²).
        let mut predicted = dc.dot(&reduced.g)
            + lambda * dc.iter().zip(reduced.diag_c.iter()).map(|(d, w)| d * d * w.max(1e-12)).sum::<f64>();
        for (n, d) in dn.iter().enumerate() {
            predicted += d.dot(&reduced.gn[n])
                + lambda * d.iter().zip(reduced.diag_n[n].iter()).map(|(x, w)| x * x * w.max(1e-12)).sum::<f64>();
        }
        // A Gauss–Newton step that would gain less than the tolerance is not taken: the
        // point is the minimum (a studio's wand saves a linearisation of millions of
        // residuals and an elimination this way).
        if lambda == 0.0 && predicted.abs() <= options.cost_tolerance * cost {
            converged = true;
            factor_here = factor;
            break;
        }
        let camera_steps: Vec<DVector<f64>> =
            camera_dims.iter().enumerate().map(|(c, d)| dc.rows(reduced.offsets[c], *d).clone_owned()).collect();
        let step_norm = (dc.norm_squared() + dn.iter().map(SVector::norm_squared).sum::<f64>()).sqrt();
        problem.apply(&camera_steps, &dn);
        let new_cost = robust_cost(problem).filter(|c| c.is_finite());
        let accepted = new_cost.is_some_and(|c| c <= cost);
        let it = Iteration {
            cost: new_cost.unwrap_or(f64::INFINITY),
            rms_px: (new_cost.unwrap_or(f64::INFINITY) / rows.max(1) as f64).sqrt(),
            damping,
            step_norm,
            accepted,
        };
        on_iteration(&it);
        iterations.push(it);
        if accepted {
            let new_cost = new_cost.unwrap_or(cost);
            let decrease = (cost - new_cost) / cost.max(1e-300);
            let rho = if predicted > 0.0 { (cost - new_cost) / predicted } else { 1.0 };
            near_minimum = decrease < NEAR_MINIMUM && rho > 0.5;
            cost = new_cost;
            damping = (damping * 0.1f64.max(1.0 - (2.0 * rho - 1.0).powi(3))).max(1e-15);
            nu = 2.0;
            // The old system's W storage refilled, the rest freed first.
            let recycled = std::mem::take(&mut reduced.w);
            drop(reduced);
            drop(blocks);
            (reduced, blocks) = relinearize(problem, recycled).ok_or(SolveError::InvalidStart)?;
            if decrease < options.cost_tolerance || step_norm < options.step_tolerance {
                converged = true;
                break;
            }
        } else {
            problem.revert();
            near_minimum = false;
            damping *= nu;
            nu *= 2.0;
            if damping > 1e12 {
                converged = true; // no step decreases the cost: a minimum to machine precision
                break;
            }
        }
    }
    // Covariance of the camera blocks: inverse of the undamped reduced system.
    let dc_cov = match &factor_here {
        Some(factor) => camera_covariance(factor, ties.as_ref()),
        None => reduced_inverse(&reduced, &nuisance_dims, ties.as_ref()).ok_or(SolveError::Singular)?,
    };
    let camera_covariance = camera_dims
        .iter()
        .enumerate()
        .map(|(c, d)| dc_cov.view((reduced.offsets[c], reduced.offsets[c]), (*d, *d)).clone_owned())
        .collect();
    let weights = chunked_by(n_res, 16 * CHUNK, |range| {
        range.map(|i| problem.squared_residual(i).map_or(0.0, |s| loss.weight(s))).collect::<Vec<_>>()
    })
    .into_iter()
    .flatten()
    .collect();
    Ok(SolveReport {
        weights,
        iterations,
        initial_cost,
        final_cost: cost,
        residual_count: rows,
        parameter_count: params,
        converged,
        camera_covariance,
    })
}

/// The inverse of the undamped reduced camera system (the camera blocks' covariance for
/// unit observation variance).
fn reduced_inverse(r: &Reduced, nuisance_dims: &[usize], ties: Option<&Reparam>) -> Option<DMatrix<f64>> {
    let (s, g, _) = eliminate(r, nuisance_dims, 0.0)?;
    let factor = match ties {
        None => s.cholesky()?,
        Some(t) => t.reduce(&s, &g).0.cholesky()?,
    };
    Some(camera_covariance(&factor, ties))
}

/// The inverse of a factored undamped camera system, every camera parameter's row and
/// column (tied ones expanded).
fn camera_covariance(factor: &CameraFactor, ties: Option<&Reparam>) -> DMatrix<f64> {
    let n = factor.l_dirty().nrows();
    let inverse = factor.solve(&DMatrix::identity(n, n));
    match ties {
        None => inverse,
        Some(t) => t.expand_covariance(&inverse),
    }
}

/// The relative decrease of the cost below which the steps are taken undamped.
const NEAR_MINIMUM: f64 = 1e-6;

#[cfg(test)]
mod tests {
    use super::*;

    fn random_blocks(camera_dims: &[usize], nuisance_dims: &[usize]) -> Vec<ResidualBlock> {
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut blocks = Vec::new();
        for k in 0..60 {
            let camera = k % 3;
            let nuisance = if k % 7 == 0 { None } else { Some(k % 4) };
            let mut d_camera = CameraJacobian::zeros();
            for i in 0..2 {
                for j in 0..camera_dims[camera] {
                    d_camera[(i, j)] = rnd();
                }
            }
            let mut d_nuisance = SMatrix::<f64, 2, MAX_NUISANCE>::zeros();
            if let Some(n) = nuisance {
                for i in 0..2 {
                    for j in 0..nuisance_dims[n] {
                        d_nuisance[(i, j)] = rnd();
                    }
                }
            }
            blocks.push(ResidualBlock {
                camera,
                nuisance,
                residual: SVector::<f64, 2>::new(rnd(), rnd()),
                d_camera,
                d_nuisance,
            });
        }
        blocks
    }

    /// The damped step by a dense solve in the free parameters `δcamera = T·z`: Marquardt's
    /// damping on `Σ f²·diag(JᵀJ)` of the columns each free parameter moves.
    fn dense_step(
        blocks: &[ResidualBlock],
        reduced: &Reduced,
        nuisance_dims: &[usize],
        damping: f64,
        t: &DMatrix<f64>,
    ) -> DVector<f64> {
        let n_c = t.nrows();
        let n_total = n_c + nuisance_dims.iter().sum::<usize>();
        let mut noff = vec![n_c];
        for d in nuisance_dims {
            noff.push(noff.last().unwrap() + d);
        }
        let mut j = DMatrix::zeros(2 * blocks.len(), n_total);
        let mut r = DVector::zeros(2 * blocks.len());
        for (k, b) in blocks.iter().enumerate() {
            let o = reduced.offsets[b.camera];
            let d = reduced.dims[b.camera];
            j.view_mut((2 * k, o), (2, d)).copy_from(&b.d_camera.view((0, 0), (2, d)));
            if let Some(n) = b.nuisance {
                for c in 0..nuisance_dims[n] {
                    j[(2 * k, noff[n] + c)] = b.d_nuisance[(0, c)];
                    j[(2 * k + 1, noff[n] + c)] = b.d_nuisance[(1, c)];
                }
            }
            r[2 * k] = b.residual[0];
            r[2 * k + 1] = b.residual[1];
        }
        let diag: Vec<f64> = (0..n_total).map(|i| j.column(i).norm_squared()).collect();
        let n_z = t.ncols();
        let mut full_t = DMatrix::zeros(n_total, n_z + n_total - n_c);
        full_t.view_mut((0, 0), (n_c, n_z)).copy_from(t);
        for i in n_c..n_total {
            full_t[(i, n_z + i - n_c)] = 1.0;
        }
        let jz = &j * &full_t;
        let mut h = jz.transpose() * &jz;
        for z in 0..full_t.ncols() {
            h[(z, z)] += damping * (0..n_total).map(|i| full_t[(i, z)].powi(2) * diag[i].max(1e-12)).sum::<f64>();
        }
        full_t * h.cholesky().unwrap().solve(&(jz.transpose() * r))
    }

    /// A solver's step (camera, nuisance) with its name.
    type NamedStep<'a> = (&'a DVector<f64>, &'a Vec<SVector<f64, MAX_NUISANCE>>, &'a str);

    fn assert_steps_equal(x: &DVector<f64>, n_c: usize, nuisance_dims: &[usize], steps: [NamedStep<'_>; 3]) {
        for (dc, dn, name) in steps {
            assert!((x.rows(0, n_c) - dc).amax() < 1e-10, "{name}: camera step");
            let mut o = n_c;
            for (n, d) in nuisance_dims.iter().enumerate() {
                for c in 0..*d {
                    assert!((x[o + c] - dn[n][c]).abs() < 1e-10, "{name}: nuisance step");
                }
                o += d;
            }
        }
    }

    /// The Schur-complement step equals the dense solution of the damped normal equations,
    /// and so do both QR solvers.
    #[test]
    fn schur_step_equals_dense_solve() {
        let camera_dims = vec![4, 7, 5];
        let nuisance_dims = vec![6, 6, 3, 6];
        let blocks = random_blocks(&camera_dims, &nuisance_dims);
        let damping = 0.3;
        let reduced = build(&blocks, &camera_dims, &nuisance_dims);
        let n_c: usize = camera_dims.iter().sum();
        let x = dense_step(&blocks, &reduced, &nuisance_dims, damping, &DMatrix::identity(n_c, n_c));
        let (dc, dn, _) = step(&reduced, &nuisance_dims, damping, None).unwrap();
        let (qc, qn) = step_qr(&blocks, &reduced, &nuisance_dims, damping, None).unwrap();
        let (fc, fn_) = step_sparse_qr(&blocks, &reduced, &nuisance_dims, damping, &mut None, None).unwrap();
        assert_steps_equal(
            &x,
            n_c,
            &nuisance_dims,
            [(&dc, &dn, "Schur"), (&qc, &qn, "block QR"), (&fc, &fn_, "faer sparse QR")],
        );
    }

    /// The dense `YᵀY` form of a chunk's Schur update equals the pair updates (to rounding),
    /// and a studio-sized camera system with every block seeing most cameras takes it.
    #[test]
    fn dense_schur_update_equals_the_pair_updates() {
        const N: usize = 300;
        let mut seed = 5u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        // 12 cameras of 13 parameters (156 ≥ DENSE_SCHUR_PARAMETERS), 300 sticks of 5, each
        // seen by 10 of the cameras with two residual rows each.
        let camera_dims = vec![13; 12];
        let nuisance_dims = vec![5; N];
        let mut blocks = Vec::new();
        for n in 0..N {
            for c in (0..12).filter(|c| (c + n) % 6 != 0) {
                let mut d_camera = CameraJacobian::zeros();
                let mut d_nuisance = SMatrix::<f64, 2, MAX_NUISANCE>::zeros();
                for i in 0..2 {
                    for j in 0..13 {
                        d_camera[(i, j)] = rnd();
                    }
                    for j in 0..5 {
                        d_nuisance[(i, j)] = rnd();
                    }
                }
                let residual = SVector::<f64, 2>::new(rnd(), rnd());
                blocks.push(ResidualBlock { camera: c, nuisance: Some(n), residual, d_camera, d_nuisance });
            }
        }
        let reduced = build(&blocks, &camera_dims, &nuisance_dims);
        assert!(dense_schur(&reduced, 0..N), "most cameras see every block: dense");
        let (pair_s, pair_g, pair_v) = schur_part(&reduced, &nuisance_dims, 0.1, 0..N, None).unwrap();
        // Over more than one chunk, so that the group's working memory is reused.
        let (dense_s, dense_g, dense_v) = dense_group(&reduced, &nuisance_dims, 0.1, 0..N).unwrap();
        let n_c = 12 * 13;
        let scale = pair_s.amax();
        for j in 0..n_c {
            for i in 0..=j {
                assert!((pair_s[(i, j)] - dense_s[(i, j)]).abs() < 1e-12 * scale, "S[{i}, {j}]");
            }
        }
        let g_scale = pair_g.amax();
        assert!((pair_g - dense_g).amax() < 1e-12 * g_scale);
        assert_eq!(pair_v, dense_v);
        // A few cameras per block: the pair updates.
        let sparse: Vec<ResidualBlock> = blocks.iter().filter(|b| b.camera < 3).cloned().collect();
        assert!(!dense_schur(&build(&sparse, &camera_dims, &nuisance_dims), 0..N));
    }

    /// With ties (camera 1's first two parameters move with camera 0's, camera 2's second
    /// by 1.5 times its first, chained) every solver takes the dense step in the free
    /// parameters, and the tied parameters move by their factors exactly.
    #[test]
    fn tied_step_equals_dense_solve_in_the_free_parameters() {
        let camera_dims = vec![4, 7, 5];
        let nuisance_dims = vec![6, 6, 3, 6];
        let blocks = random_blocks(&camera_dims, &nuisance_dims);
        let damping = 0.3;
        let reduced = build(&blocks, &camera_dims, &nuisance_dims);
        let tie = |camera, index, to_camera, to_index, factor| Tie { camera, index, to_camera, to_index, factor };
        let ties = [tie(1, 0, 0, 0, 1.0), tie(1, 1, 0, 1, 1.0), tie(2, 1, 2, 0, 1.5), tie(2, 0, 0, 2, -2.0)];
        let reparam = Reparam::new(&ties, &reduced.offsets, &camera_dims).unwrap().unwrap();
        let n_c: usize = camera_dims.iter().sum();
        assert_eq!(reparam.free, n_c - ties.len());
        let mut t = DMatrix::zeros(n_c, reparam.free);
        for (k, &(z, f)) in reparam.column.iter().enumerate() {
            t[(k, z)] = f;
        }
        let x = dense_step(&blocks, &reduced, &nuisance_dims, damping, &t);
        let r = Some(&reparam);
        let (dc, dn, _) = step(&reduced, &nuisance_dims, damping, r).unwrap();
        let (qc, qn) = step_qr(&blocks, &reduced, &nuisance_dims, damping, r).unwrap();
        let (fc, fn_) = step_sparse_qr(&blocks, &reduced, &nuisance_dims, damping, &mut None, r).unwrap();
        assert_steps_equal(
            &x,
            n_c,
            &nuisance_dims,
            [(&dc, &dn, "Schur"), (&qc, &qn, "block QR"), (&fc, &fn_, "faer sparse QR")],
        );
        let o = &reduced.offsets;
        assert_eq!(dc[o[1]], dc[0]);
        assert_eq!(dc[o[1] + 1], dc[1]);
        assert!((dc[o[2] + 1] - 1.5 * dc[o[2]]).abs() < 1e-15);
        assert!((dc[o[2]] + 2.0 * dc[2]).abs() < 1e-15);
        // A parameter tied twice, or to one that does not exist, is refused.
        assert!(Reparam::new(&[tie(1, 0, 0, 0, 1.0), tie(1, 0, 0, 1, 1.0)], o, &camera_dims).is_err());
        assert!(Reparam::new(&[tie(1, 9, 0, 0, 1.0)], o, &camera_dims).is_err());
        assert!(Reparam::new(&[tie(1, 0, 0, 0, 1.0), tie(0, 0, 1, 0, 1.0)], o, &camera_dims).is_err());
    }
}
