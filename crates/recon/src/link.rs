//! Linking of dense particles in a flow (3D particle tracking velocimetry).
//!
//! The marker [`Tracker`](crate::Tracker) links a point to a new track by its distance
//! alone: right for markers a hand's width apart, wrong for a flow seeded with particles
//! as close as they move in a frame. On OpenPTV's test_cavity (particles 4.3 mm from their
//! nearest neighbour, moving 0–7 mm a frame) such links are coin tosses. A particle's first
//! step is therefore chosen over three frames, as OpenPTV's tracker does (Malik, Dracos and
//! Papantoniou 1993): the step `a → b` is taken only if some point `c` of the frame after
//! lies within [`LinkOptions::max_change`] of the straight continuation `2b − a`, and the
//! candidate triples are taken best first. A track with a step then goes on to the point
//! nearest its constant-velocity prediction, within the same bound (and a step of at most
//! [`LinkOptions::max_step`]).
//!
//! With [`LinkOptions::bridge_gaps`] a moving track carries on across gaps of up to that
//! many frames its particle is missing from.
//!
//! The decision about a frame's points needs the next frame, so [`ParticleLinker`] hands
//! each frame's track ids out one frame late; memory is three frames and the moving tracks
//! lost within the last `bridge_gaps` frames, whatever the length.

use std::collections::HashMap;

use primas_calib::Vec3;

/// The bounds of a particle's motion, in world units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkOptions {
    /// The largest step of a particle in one frame: the flow's fastest speed over the frame
    /// rate (OpenPTV's search box `dv`).
    pub max_step: f64,
    /// The largest change of a particle's step from one frame to the next, `|x₊ − 2x + x₋|`
    /// (OpenPTV's `dacc`): the noise of the points plus the flow's acceleration over a
    /// frame.
    pub max_change: f64,
    /// The longest gap, in frames, a moving track carries on across (0: none). A track whose
    /// particle is missing from `g` frames (lost by the correspondence there) takes the
    /// point nearest its position `g + 1` steps on, within `(g + 2)` × `max_change` of it and
    /// `(g + 1)` × `max_step` of its last point, once the tracks seen since, and those of
    /// shorter gaps, have taken theirs. MyPTV bridges such gaps (`max_dt`); OpenPTV adds the
    /// particle from the images instead.
    pub bridge_gaps: usize,
}

/// The longest gap [`LinkOptions::bridge_gaps`] may ask for, frames: the lost tracks are kept
/// and searched for that long (MyPTV's example bridges 3).
pub const MAX_BRIDGE_GAPS: usize = 100;

impl LinkOptions {
    /// Checks that both bounds are positive and finite, and the gaps at most
    /// [`MAX_BRIDGE_GAPS`].
    ///
    /// # Errors
    /// Names the bound that is not.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("max_step", self.max_step), ("max_change", self.max_change)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} {v}: must be a positive distance"));
            }
        }
        if self.bridge_gaps > MAX_BRIDGE_GAPS {
            return Err(format!("bridge_gaps {}: at most {MAX_BRIDGE_GAPS} frames", self.bridge_gaps));
        }
        Ok(())
    }
}

/// One frame's points while their links are being decided.
#[derive(Clone, Debug, Default)]
struct Held {
    positions: Vec<Vec3>,
    /// The track of each point, once decided.
    track: Vec<Option<u64>>,
    /// The point's predecessor on its track, for the velocity (across a bridged gap, the
    /// point halfway).
    previous: Vec<Option<Vec3>>,
    /// Whether its track goes on in the next frame or after a gap.
    continued: Vec<bool>,
}

impl Held {
    fn new(positions: Vec<Vec3>) -> Self {
        let n = positions.len();
        Held { positions, track: vec![None; n], previous: vec![None; n], continued: vec![false; n] }
    }
}

/// Links the points of a sequence of frames into tracks (see the [module](self) docs).
///
/// ```
/// use primas_recon::link::{LinkOptions, ParticleLinker};
/// use primas_calib::Vec3;
/// let mut linker = ParticleLinker::new(LinkOptions { max_step: 0.5, max_change: 0.05, bridge_gaps: 0 });
/// let mut ids = Vec::new();
/// for f in 0..4 {
///     let x = f64::from(f);
///     ids.extend(linker.push(vec![Vec3::new(0.3 * x, 0.0, 0.0), Vec3::new(1.0, 0.3 * x, 0.0)]));
/// }
/// ids.push(linker.finish());
/// assert!(ids.iter().all(|frame| frame == &ids[0]));
/// ```
#[derive(Clone, Debug)]
pub struct ParticleLinker {
    options: LinkOptions,
    /// The frame before last, its tracks decided.
    before: Option<Held>,
    /// The last frame: its points taken by tracks with a step are decided, the rest wait
    /// for the next frame.
    last: Option<Held>,
    /// Moving tracks last seen before `before`, within [`LinkOptions::bridge_gaps`].
    lost: Vec<Lost>,
    /// Frames pushed.
    frames: usize,
    next_id: u64,
}

/// A moving track not seen since frame `frame`, waiting to be taken up across a gap.
#[derive(Clone, Copy, Debug)]
struct Lost {
    track: u64,
    frame: usize,
    position: Vec3,
    /// Its last step.
    velocity: Vec3,
}

impl ParticleLinker {
    /// A linker with no frames yet.
    pub fn new(options: LinkOptions) -> Self {
        ParticleLinker { options, before: None, last: None, lost: Vec::new(), frames: 0, next_id: 0 }
    }

    /// Takes the next frame's points; returns the track ids of the frame before it (one
    /// per point, in order), or `None` for the first frame.
    pub fn push(&mut self, positions: Vec<Vec3>) -> Option<Vec<u64>> {
        let mut incoming = Held::new(positions);
        let done = self.last.take().map(|mut last| {
            let mut before = self.before.take();
            if let Some(before) = &mut before {
                self.first_steps(before, &mut last, &incoming.positions);
            }
            let ids = self.settle(&mut last);
            self.continue_tracks(&mut last, &mut incoming);
            if self.options.bridge_gaps >= 1
                && let Some(before) = &mut before
            {
                self.bridge(before, &mut incoming);
            }
            if self.options.bridge_gaps >= 2 {
                self.bridge_longer(&mut incoming);
                // `before`'s moving tracks that went on neither to `last` nor here.
                if let Some(before) = &before {
                    let frame = self.frames - 2;
                    self.lost.extend((0..before.positions.len()).filter(|&b| !before.continued[b]).filter_map(|b| {
                        let velocity = before.positions[b] - before.previous[b]?;
                        Some(Lost { track: before.track[b]?, frame, position: before.positions[b], velocity })
                    }));
                }
            }
            self.before = Some(last);
            ids
        });
        self.last = Some(incoming);
        self.frames += 1;
        done
    }

    /// The track ids of the last frame pushed (empty if none): its particles not taken by
    /// a track start new ones, since no frame follows to confirm a first step.
    pub fn finish(mut self) -> Vec<u64> {
        match self.last.take() {
            Some(mut last) => self.settle(&mut last),
            None => Vec::new(),
        }
    }

    /// Gives the points no track took a new track each; returns every point's track.
    fn settle(&mut self, frame: &mut Held) -> Vec<u64> {
        frame
            .track
            .iter_mut()
            .map(|t| {
                *t.get_or_insert_with(|| {
                    self.next_id += 1;
                    self.next_id - 1
                })
            })
            .collect()
    }

    /// The first steps from `before`'s track starts (points without a predecessor) to the
    /// points of `last` no track took, each confirmed by a point of `next` near its
    /// straight continuation; the triples that continue straightest first.
    fn first_steps(&self, before: &mut Held, last: &mut Held, next: &[Vec3]) {
        let LinkOptions { max_step, max_change, .. } = self.options;
        let free = Grid::new(max_step, last.positions.iter().enumerate().filter(|(i, _)| last.track[*i].is_none()));
        let confirm = Grid::new(max_change, next.iter().enumerate());
        let mut triples: Vec<(f64, usize, usize)> = Vec::new();
        for (a, pa) in before.positions.iter().enumerate() {
            if before.previous[a].is_some() {
                continue;
            }
            free.near(pa, max_step, |b, pb| {
                let straight = 2.0 * pb - pa;
                let mut best = f64::INFINITY;
                confirm.near(&straight, max_change, |_, pc| best = best.min((pc - straight).norm()));
                if best <= max_change {
                    triples.push((best, a, b));
                }
            });
        }
        take_best_first(triples, before, last, 1.0);
    }

    /// Tracks with a step (their last point in `last`) take the points of `next` nearest
    /// their constant-velocity predictions, within [`LinkOptions::max_change`] of them and
    /// [`LinkOptions::max_step`] of the last point, best first.
    fn continue_tracks(&self, last: &mut Held, next: &mut Held) {
        let LinkOptions { max_step, max_change, .. } = self.options;
        let grid = Grid::new(max_change, next.positions.iter().enumerate());
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (b, pb) in last.positions.iter().enumerate() {
            let Some(pa) = last.previous[b] else { continue };
            let predicted = 2.0 * pb - pa;
            grid.near(&predicted, max_change, |c, pc| {
                if (pc - pb).norm() <= max_step {
                    pairs.push(((pc - predicted).norm(), b, c));
                }
            });
        }
        take_best_first(pairs, last, next, 1.0);
    }

    /// Moving tracks lost two to [`LinkOptions::bridge_gaps`] frames ago take the points of
    /// `next` no track took, nearest their positions that many steps and one on: the
    /// shorter gaps first, each best first.
    fn bridge_longer(&mut self, next: &mut Held) {
        let LinkOptions { max_step, max_change, bridge_gaps } = self.options;
        // `next` is frame `self.frames`; a track lost after frame f has missed frames f + 1
        // up to `self.frames − 1`.
        let now = self.frames;
        self.lost.retain(|l| now - l.frame - 1 <= bridge_gaps);
        // Only the gaps the lost tracks have (a bound of a million frames costs no more).
        let longest = self.lost.iter().map(|l| now - l.frame - 1).max().unwrap_or(0);
        for gap in 2..=longest {
            let steps = (gap + 1) as f64;
            let reach = (steps + 1.0) * max_change;
            let grid = Grid::new(reach, next.positions.iter().enumerate().filter(|(c, _)| next.track[*c].is_none()));
            let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
            for (k, l) in self.lost.iter().enumerate().filter(|(_, l)| now - l.frame - 1 == gap) {
                let predicted = l.position + l.velocity * steps;
                grid.near(&predicted, reach, |c, pc| {
                    if (pc - l.position).norm() <= steps * max_step {
                        pairs.push(((pc - predicted).norm(), k, c));
                    }
                });
            }
            pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
            let mut taken = vec![false; self.lost.len()];
            for (_, k, c) in pairs {
                if !taken[k] && next.track[c].is_none() {
                    taken[k] = true;
                    let l = &self.lost[k];
                    next.track[c] = Some(l.track);
                    let pc = next.positions[c];
                    next.previous[c] = Some(pc - (pc - l.position) / steps);
                }
            }
            let mut taken = taken.into_iter();
            self.lost.retain(|_| !taken.next().unwrap_or(false));
        }
    }

    /// Moving tracks last seen in `before` and not in the frame after take the points of
    /// `next` no track took, nearest their positions two steps on (see
    /// [`LinkOptions::bridge_gaps`]), best first.
    fn bridge(&self, before: &mut Held, next: &mut Held) {
        let LinkOptions { max_step, max_change, .. } = self.options;
        let reach = 3.0 * max_change;
        let grid = Grid::new(reach, next.positions.iter().enumerate().filter(|(c, _)| next.track[*c].is_none()));
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (b, pb) in before.positions.iter().enumerate() {
            let Some(pa) = before.previous[b].filter(|_| !before.continued[b]) else { continue };
            let predicted = pb + 2.0 * (pb - pa);
            grid.near(&predicted, reach, |c, pc| {
                if (pc - pb).norm() <= 2.0 * max_step {
                    pairs.push(((pc - predicted).norm(), b, c));
                }
            });
        }
        take_best_first(pairs, before, next, 2.0);
    }
}

/// Links `(cost, i, j)`, point i of `from` to point j of `to` `frames` on, taken lowest cost
/// first (ties by index), each point at most once: point j joins point i's track, with the
/// velocity of the steps between them.
fn take_best_first(mut links: Vec<(f64, usize, usize)>, from: &mut Held, to: &mut Held, frames: f64) {
    links.sort_by(|x, y| x.0.total_cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    for (_, i, j) in links {
        if !from.continued[i] && to.track[j].is_none() {
            from.continued[i] = true;
            to.track[j] = from.track[i];
            let (pi, pj) = (from.positions[i], to.positions[j]);
            to.previous[j] = Some(pj - (pj - pi) / frames);
        }
    }
}

/// Links a whole sequence: `frames[f]` are frame f's points; returns their track ids.
pub fn link_particles(frames: Vec<Vec<Vec3>>, options: LinkOptions) -> Vec<Vec<u64>> {
    let mut linker = ParticleLinker::new(options);
    let mut ids: Vec<Vec<u64>> = frames.into_iter().filter_map(|f| linker.push(f)).collect();
    ids.push(linker.finish());
    ids
}

/// Points bucketed in cubes, for the points within a distance of a position.
struct Grid<'a> {
    cell: f64,
    cells: HashMap<[i64; 3], Vec<(usize, &'a Vec3)>>,
}

impl<'a> Grid<'a> {
    fn new(cell: f64, points: impl Iterator<Item = (usize, &'a Vec3)>) -> Self {
        let mut cells: HashMap<[i64; 3], Vec<(usize, &'a Vec3)>> = HashMap::new();
        for (i, p) in points {
            if let Some(key) = Self::key(cell, p) {
                cells.entry(key).or_default().push((i, p));
            }
        }
        Grid { cell, cells }
    }

    /// The cube of `p`; `None` for a point not finite or beyond the grid's reach.
    #[allow(clippy::cast_possible_truncation)] // bounded below
    fn key(cell: f64, p: &Vec3) -> Option<[i64; 3]> {
        let k = p.map(|v| (v / cell).floor());
        k.iter().all(|v| v.abs() < 1e15).then(|| [k.x as i64, k.y as i64, k.z as i64])
    }

    /// Calls `f(index, point)` for every point within `radius` (at most the cell) of `p`.
    fn near(&self, p: &Vec3, radius: f64, mut f: impl FnMut(usize, &Vec3)) {
        let Some([x, y, z]) = Self::key(self.cell, p) else { return };
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(bucket) = self.cells.get(&[x + dx, y + dy, z + dz]) else { continue };
                    for &(i, q) in bucket {
                        if (q - p).norm() <= radius {
                            f(i, q);
                        }
                    }
                }
            }
        }
    }
}
