//! Buffers of dropped [`Candidates`](super::candidates::Candidates) and [`Adjacency`](super::refractive::Adjacency) lists kept for the next frame's: through
//! windows a frame's run to megabytes (test_cavity: 24,000 cliques of four, 38,000 epipolar
//! partners), and memory the allocator returned to the system on each frame came back zeroed
//! by page faults on the next (a quarter of the search's time). Kept for the process, not per
//! thread: the threads' blocks of cliques are dropped on the thread that joins them, and
//! buffers kept there never came back to the threads that fill them.

use std::sync::Mutex;

/// At most this many of each kind are kept.
const KEPT: usize = 32;

pub(super) struct Spares<T> {
    list: Mutex<Vec<T>>,
    /// How many are kept at most.
    kept: usize,
}

impl<T> Spares<T> {
    pub(super) const fn new() -> Self {
        Self::keeping(KEPT)
    }
    /// At most `kept` kept.
    pub(super) const fn keeping(kept: usize) -> Self {
        Spares { list: Mutex::new(Vec::new()), kept }
    }
    pub(super) fn take(&self) -> Option<T> {
        self.list.lock().ok()?.pop()
    }
    pub(super) fn keep(&self, spare: T) {
        if let Ok(mut list) = self.list.lock()
            && list.len() < self.kept
        {
            list.push(spare);
        }
    }
}

/// A candidate list's buffers: views, items, triangulations.
pub(super) type CandidateBuffers =
    (Vec<(usize, usize)>, Vec<(usize, usize, f64)>, Vec<crate::triangulate::Triangulated>);
/// An adjacency list's buffers: starts, members.
pub(super) type AdjacencyBuffers = (Vec<usize>, Vec<(usize, f64)>);

pub(super) static CANDIDATES: Spares<CandidateBuffers> = Spares::new();
pub(super) static ADJACENCY: Spares<AdjacencyBuffers> = Spares::new();
/// A grid's buffers: starts, members, and the finite centres and their cells; the members'
/// positions.
pub(super) type GridBuffers = ([Vec<usize>; 4], Vec<nalgebra::Vector2<f64>>);

/// One a camera: a studio's 40 cameras each make one a frame (and a few more on threads).
pub(super) static GRIDS: Spares<GridBuffers> = Spares::keeping(128);
/// One camera's assignment of predictions ([`GateScratch`](super::predictions::GateScratch)):
/// taken and kept by each camera of each frame.
pub(super) static GATES: Spares<super::predictions::GateScratch> = Spares::new();
