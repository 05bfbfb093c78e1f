//! The candidates of step (3), gathered in the order the greedy selection takes them.

use super::{Triangulated, spare};

/// `x`'s bits as an integer that orders as [`f64::total_cmp`] orders the values.
pub(super) fn total_order_bits(x: f64) -> u64 {
    let bits = x.to_bits();
    if bits >> 63 == 1 { !bits } else { bits | (1 << 63) }
}

/// The value of [`total_order_bits`]' integer.
pub(super) fn from_total_order_bits(key: u64) -> f64 {
    f64::from_bits(if key >> 63 == 1 { key & !(1 << 63) } else { !key })
}

/// One frame's candidate points: their views in one buffer, each with a score (lower is
/// better) and, where it was made to score it, its triangulation.
#[derive(Default)]
pub(super) struct Candidates {
    pub(super) views: Vec<(usize, usize)>,
    /// `(start in views, number of views, score)`.
    pub(super) items: Vec<(usize, usize, f64)>,
    /// Per candidate when straight rays triangulate every one; empty through windows.
    pub(super) triangulated: Vec<Triangulated>,
}

impl Drop for Candidates {
    fn drop(&mut self) {
        if self.views.capacity() + self.items.capacity() + self.triangulated.capacity() == 0 {
            return;
        }
        let mut buffers =
            (std::mem::take(&mut self.views), std::mem::take(&mut self.items), std::mem::take(&mut self.triangulated));
        buffers.0.clear();
        buffers.1.clear();
        buffers.2.clear();
        spare::CANDIDATES.keep(buffers);
    }
}

impl Candidates {
    /// Room for `n` candidates of `size` views, in a dropped list's buffers where some are kept.
    pub(super) fn with_capacity(n: usize, size: usize) -> Self {
        let (mut views, mut items, triangulated) = spare::CANDIDATES.take().unwrap_or_default();
        views.reserve(n * size);
        items.reserve(n);
        Candidates { views, items, triangulated }
    }

    pub(super) fn push(&mut self, views: &[(usize, usize)], score: f64, triangulated: Option<Triangulated>) {
        self.items.push((self.views.len(), views.len(), score));
        self.views.extend_from_slice(views);
        self.triangulated.extend(triangulated);
    }

    pub(super) fn views(&self, id: usize) -> &[(usize, usize)] {
        let (start, len, _) = self.items[id];
        &self.views[start..start + len]
    }

    /// The candidates of `blocks` as one list in order of selection: most views first, then
    /// lowest score, then as found (block by block). Sorted as one integer key each (views,
    /// score in `f64::total_cmp`'s order, index): dense particle images make tens of thousands
    /// of candidates a frame, and comparing integers sorts them several times faster than
    /// comparing tuples. Their views are then gathered in that order (on the current rayon
    /// pool's threads when `parallel`), so that the selection, which passes over most of them
    /// once or twice, reads them in sequence: in the order of their scores they lay scattered
    /// over megabytes, each a cache miss.
    pub(super) fn in_order(blocks: &[Candidates], parallel: bool) -> Candidates {
        let (keyed, mut keys) = Keyed::new(blocks);
        sort_keys(&mut keys, parallel);
        keyed.gather(&keys, parallel)
    }

    /// The greedy selection over `blocks` in the order of [`Candidates::in_order`], a part at
    /// a time: `take` gets the best quarter in order (and marks in `used` the centres it
    /// takes), then the candidates left whose centres are all still unused go on the same
    /// way. A candidate with a used centre can never be taken, so `take` sees, in order, every
    /// candidate it could take from the whole list: the same selection, while the many that
    /// lose a centre to a better one are neither sorted nor gathered (test_cavity: 96 % of the
    /// cliques of four left after the first part, 89 % of those of three).
    pub(super) fn take_in_order(
        blocks: &[Candidates],
        used: &mut Vec<Vec<bool>>,
        parallel: bool,
        mut take: impl FnMut(&Candidates, &mut Vec<Vec<bool>>),
    ) {
        /// Fewer than this many are taken in one part (the split would cost more than it saves).
        const LEAST_PART: usize = 2048;
        let (keyed, mut keys) = Keyed::new(blocks);
        while !keys.is_empty() {
            let part = if keys.len() > 2 * LEAST_PART { keys.len() / 4 } else { keys.len() };
            if part < keys.len() {
                keys.select_nth_unstable(part);
            }
            let best = &mut keys[..part];
            sort_keys(best, parallel);
            take(&keyed.gather(best, parallel), used);
            keys.drain(..part);
            keys.retain(|&key| keyed.views(key).iter().all(|&(c, k)| !used[c][k]));
        }
    }
}

/// Sorts candidates' keys: distinct (their indices), so either sort gives the one order.
fn sort_keys(keys: &mut [u128], parallel: bool) {
    use rayon::prelude::*;
    if parallel {
        keys.par_sort_unstable();
    } else {
        keys.sort_unstable();
    }
}

// 16 bits of views (no rig has 65,535 cameras), 64 of score, 48 of the block and the index in
// it (2⁴⁸ candidates would not fit in memory).
const ID_BITS: u32 = 48;
const ID_MASK: u128 = (1 << ID_BITS) - 1;

/// Blocks of candidates, found again from the integer keys that order them for selection.
struct Keyed<'b> {
    blocks: &'b [Candidates],
    /// The bits of a candidate's index in its block.
    local_bits: u32,
    /// Per block, the number of views of every candidate where they all have the same: then
    /// candidate k's views are at k times that, one cache miss a candidate, not two (a
    /// clique search's).
    uniform: Vec<Option<usize>>,
}

impl<'b> Keyed<'b> {
    /// The blocks and their candidates' keys, in ascending index order.
    fn new(blocks: &'b [Candidates]) -> (Self, Vec<u128>) {
        let local_bits = usize::BITS - blocks.iter().map(|b| b.items.len()).max().unwrap_or(0).leading_zeros();
        debug_assert!((blocks.len() as u128) << local_bits <= ID_MASK + 1, "the blocks' indices fit their bits");
        let mut keys: Vec<u128> = Vec::with_capacity(blocks.iter().map(|b| b.items.len()).sum());
        for (b, block) in blocks.iter().enumerate() {
            keys.extend(block.items.iter().enumerate().map(|(k, &(_, len, score))| {
                let fewer_views = u16::MAX - u16::try_from(len).unwrap_or(u16::MAX);
                (u128::from(fewer_views) << (64 + ID_BITS))
                    | (u128::from(total_order_bits(score)) << ID_BITS)
                    | (((b << local_bits) | k) as u128 & ID_MASK)
            }));
        }
        let uniform = blocks
            .iter()
            .map(|b| b.items.first().map(|i| i.1).filter(|&len| b.items.iter().all(|i| i.1 == len)))
            .collect();
        (Keyed { blocks, local_bits, uniform }, keys)
    }

    /// The block and index of a key's candidate.
    fn locate(&self, key: u128) -> (usize, usize) {
        let id = (key & ID_MASK) as usize;
        (id >> self.local_bits, id & ((1usize << self.local_bits) - 1))
    }

    /// A key's candidate's views.
    fn views(&self, key: u128) -> &'b [(usize, usize)] {
        let (b, id) = self.locate(key);
        match self.uniform[b] {
            Some(len) => &self.blocks[b].views[id * len..(id + 1) * len],
            None => self.blocks[b].views(id),
        }
    }

    /// The candidates of `keys`, in their order, as one list.
    fn gather(&self, keys: &[u128], parallel: bool) -> Candidates {
        use rayon::prelude::*;
        /// Candidates a thread gathers at a time.
        const CHUNK: usize = 1024;
        let total_views: usize = keys.iter().map(|&key| usize::from(u16::MAX - (key >> (64 + ID_BITS)) as u16)).sum();
        let mut out = Candidates::with_capacity(keys.len(), 0);
        out.views.resize(total_views, (0, 0));
        // Each one's views and score are in its key.
        let mut start = 0;
        out.items.extend(keys.iter().map(|&key| {
            let len = usize::from(u16::MAX - (key >> (64 + ID_BITS)) as u16);
            let score = from_total_order_bits((key >> ID_BITS) as u64);
            start += len;
            (start - len, len, score)
        }));
        // The views in chunks of candidates, each filling its own part of the list.
        let mut parts = Vec::with_capacity(keys.len().div_ceil(CHUNK));
        let mut rest = &mut out.views[..];
        for (chunk, items) in keys.chunks(CHUNK).zip(out.items.chunks(CHUNK)) {
            let len = items.iter().map(|&(_, len, _)| len).sum();
            let (part, tail) = std::mem::take(&mut rest).split_at_mut(len);
            parts.push((chunk, part));
            rest = tail;
        }
        let fill = |(chunk, part): (&[u128], &mut [(usize, usize)])| {
            let mut at = 0;
            for &key in chunk {
                // Element by element: a copy call for each few views cost more than the copy.
                for &view in self.views(key) {
                    part[at] = view;
                    at += 1;
                }
            }
        };
        if parallel {
            parts.into_par_iter().for_each(fill);
        } else {
            parts.into_iter().for_each(fill);
        }
        // Triangulated with every candidate (straight rays) or with none (through windows).
        if !keys.is_empty() && self.blocks.iter().all(|b| b.triangulated.len() == b.items.len()) {
            out.triangulated.extend(keys.iter().map(|&key| {
                let (b, id) = self.locate(key);
                self.blocks[b].triangulated[id]
            }));
        }
        out
    }
}
