//! `record --live`: every frame reconstructed and tracked as it arrives, and handed to the
//! servers ([`crate::qtm`]) while the log is written.
//!
//! The recorder hands each stored frame to the live thread through a one-frame mailbox
//! ([`Newest`]): the log never waits for the live path, and a frame that arrives while the
//! live thread is busy replaces the one waiting (counted as skipped), so that a live thread
//! slower than the link reconstructs the newest frame each time instead of falling a queue
//! behind (the studio at 500 Hz on two cores: p99 303 ms with a 32-frame queue). Each
//! server client has its own bounded queue; a slow or dead client loses frames (counted per
//! client) and stalls nothing.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Instant;

use primas_calib::Camera;
use primas_recon::Tracker;

use crate::log::{BodiesFrame, BodyPose, CameraCentres, CentresFrame, PointsFrame, TrackedMarker};

/// Frames waiting for one client.
pub const CLIENT_QUEUE: usize = 16;
/// Clients gone that the summary names one by one.
const MAX_FINISHED_CLIENTS: usize = 64;

/// A frame as the live path sends it.
#[derive(Clone, Debug)]
pub struct LiveFrame {
    pub frame: u32,
    pub timestamp_us: u64,
    /// When the last bytes of the frame's packets were read from the link.
    pub received: Instant,
    /// Reconstructed markers with their slot in [`LiveState::labels`]; with a marker set,
    /// unlabelled markers have no slot (`usize::MAX`) and go only to unlabelled streams.
    pub points: Vec<(usize, TrackedMarker)>,
    /// With a marker set: each rigid segment's pose, in [`LiveState::bodies`] order.
    pub bodies: Vec<Option<BodyPose>>,
    /// The 2D centres per camera (`None` = missing packet).
    pub centres: Vec<Option<CameraCentres>>,
}

/// What a client is sent.
#[derive(Clone, Debug)]
pub enum Outgoing {
    /// Bytes to write as they are (command replies).
    Reply(Vec<u8>),
    Frame(Arc<LiveFrame>),
}

/// One connected client, as the broadcaster sees it.
#[derive(Debug)]
pub struct Client {
    pub queue: SyncSender<Outgoing>,
    /// Streaming frames at the moment.
    pub streaming: Arc<AtomicBool>,
    pub dropped: Arc<AtomicU64>,
    pub sent: Arc<AtomicU64>,
    pub alive: Arc<AtomicBool>,
    pub peer: String,
}

/// What the live thread and the servers share.
#[derive(Debug)]
pub struct LiveState {
    /// The frame rate (f64 bits): the box's, from its stream description.
    rate_hz_bits: AtomicU64,
    pub cameras: Vec<Camera>,
    /// Label slots: the marker set's names, or without one `T<track id>` in order of first
    /// appearance (QTM's labelled 3D order).
    pub labels: Mutex<Vec<String>>,
    /// The marker set live frames are labelled with (`record --live --markerset`).
    pub markerset: Option<primas_recon::MarkerSet>,
    /// The rigid bodies (the marker set's segments), in the order frames give their poses.
    pub bodies: Vec<String>,
    pub clients: Mutex<Vec<Client>>,
    /// Clients gone, with their counts, for the summary.
    pub finished_clients: Mutex<Vec<(String, u64, u64)>>,
    pub latest: Mutex<Option<Arc<LiveFrame>>>,
    /// Link-to-sent latencies (one per frame per client it was written to).
    pub sent_latency: Mutex<LatencyTally>,
}

impl LiveState {
    pub fn new(rate_hz: f64, cameras: Vec<Camera>) -> Arc<Self> {
        Self::labelled(rate_hz, cameras, None)
    }

    /// [`LiveState::new`], labelling live with `markerset` when given.
    pub fn labelled(rate_hz: f64, cameras: Vec<Camera>, markerset: Option<primas_recon::MarkerSet>) -> Arc<Self> {
        let labels = markerset.as_ref().map(|s| s.markers.clone()).unwrap_or_default();
        let bodies =
            markerset.as_ref().map(|s| s.segments.iter().map(|g| g.name.clone()).collect()).unwrap_or_default();
        Arc::new(LiveState {
            rate_hz_bits: AtomicU64::new(rate_hz.to_bits()),
            cameras,
            labels: Mutex::new(labels),
            markerset,
            bodies,
            clients: Mutex::new(Vec::new()),
            finished_clients: Mutex::new(Vec::new()),
            latest: Mutex::new(None),
            sent_latency: Mutex::new(LatencyTally::default()),
        })
    }

    pub fn rate_hz(&self) -> f64 {
        f64::from_bits(self.rate_hz_bits.load(Ordering::Relaxed))
    }

    /// Takes the box's frame rate (before the first frame is reconstructed).
    pub fn set_rate_hz(&self, rate_hz: f64) {
        if rate_hz.is_finite() && rate_hz > 0.0 {
            self.rate_hz_bits.store(rate_hz.to_bits(), Ordering::Relaxed);
        }
    }

    /// Forgets the clients that have gone (their counts go to the summary), which also
    /// ends their writer threads.
    pub fn prune_clients(&self) {
        let mut clients = self.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        clients.retain(|c| {
            let alive = c.alive.load(Ordering::Relaxed);
            if !alive {
                let mut done = self.finished_clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                // Bounded over hours of clients coming and going: the oldest are summed
                // into one entry.
                if done.len() >= MAX_FINISHED_CLIENTS {
                    let (_, sent, dropped) = done.remove(1);
                    let earlier = &mut done[0];
                    earlier.0 = "(earlier clients)".into();
                    earlier.1 += sent;
                    earlier.2 += dropped;
                }
                done.push((c.peer.clone(), c.sent.load(Ordering::Relaxed), c.dropped.load(Ordering::Relaxed)));
            }
            alive
        });
    }

    fn broadcast(&self, frame: &Arc<LiveFrame>) {
        self.prune_clients();
        let clients = self.clients.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        for c in clients.iter().filter(|c| c.streaming.load(Ordering::Relaxed)) {
            match c.queue.try_send(Outgoing::Frame(frame.clone())) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    c.dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => c.alive.store(false, Ordering::Relaxed),
            }
        }
    }
}

/// Latency figures, milliseconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Latency {
    pub count: usize,
    pub median_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Latency {
    /// The figures of samples (seconds), exactly.
    pub fn of(samples: &[f64]) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        let mut v = samples.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] * 1e3;
        Some(Latency { count: v.len(), median_ms: at(0.5), p99_ms: at(0.99), max_ms: at(1.0) })
    }
}

/// Latencies tallied in buckets 1 % wide from 1 µs to 1,000 s (the maximum exact): the
/// figures of [`Latency`] to 1 % in fixed memory, however long the recording runs.
#[derive(Clone, Debug, PartialEq)]
pub struct LatencyTally {
    buckets: Vec<u64>,
    count: u64,
    max_s: f64,
}

/// Bucket k ≥ 1 holds latencies in `[1 µs · 1.01^(k−1), 1 µs · 1.01^k)`; bucket 0 below 1 µs.
const LATENCY_STEP: f64 = 1.01;
const LATENCY_FLOOR_S: f64 = 1e-6;
const LATENCY_BUCKETS: usize = 2_084; // 1.01^2083 ≈ 1e9: up to 1,000 s

impl Default for LatencyTally {
    fn default() -> Self {
        LatencyTally { buckets: vec![0; LATENCY_BUCKETS], count: 0, max_s: 0.0 }
    }
}

impl LatencyTally {
    /// Counts one latency, seconds (negative or NaN counts as 0).
    pub fn add(&mut self, seconds: f64) {
        let s = if seconds.is_finite() { seconds.max(0.0) } else { 0.0 };
        let k =
            if s < LATENCY_FLOOR_S { 0 } else { ((s / LATENCY_FLOOR_S).ln() / LATENCY_STEP.ln()).floor() as usize + 1 };
        self.buckets[k.min(LATENCY_BUCKETS - 1)] += 1;
        self.count += 1;
        self.max_s = self.max_s.max(s);
    }

    /// Median, 99th percentile (each the middle of its bucket, so within 0.5 %) and the
    /// maximum, as [`Latency::of`] ranks them.
    pub fn latency(&self) -> Option<Latency> {
        if self.count == 0 {
            return None;
        }
        let at = |q: f64| {
            let rank = ((self.count - 1) as f64 * q).round() as u64;
            let mut seen = 0u64;
            for (k, &n) in self.buckets.iter().enumerate() {
                seen += n;
                if seen > rank {
                    let mid = if k == 0 { 0.0 } else { LATENCY_FLOOR_S * LATENCY_STEP.powf(k as f64 - 0.5) };
                    return mid.min(self.max_s) * 1e3;
                }
            }
            self.max_s * 1e3
        };
        Some(Latency {
            count: usize::try_from(self.count).unwrap_or(usize::MAX),
            median_ms: at(0.5),
            p99_ms: at(0.99),
            max_ms: self.max_s * 1e3,
        })
    }
}

/// Something else the live frames go to (the Foxglove server), called on the live thread.
pub type Publisher = Box<dyn FnMut(&LiveFrame) + Send>;

/// The live thread's handle, owned by the recorder.
#[derive(Debug)]
pub struct Live {
    pub state: Arc<LiveState>,
    input: Arc<Newest<(CentresFrame, Instant)>>,
    results: Receiver<(PointsFrame, Option<BodiesFrame>)>,
    thread: Option<JoinHandle<LatencyTally>>,
    /// Frames replaced by a newer one before the live thread was free for them.
    pub skipped: u64,
    /// Frames handed over (reconstructed or skipped).
    pub frames: u64,
}

impl Live {
    /// Starts the live thread for the state's cameras.
    pub fn start(state: Arc<LiveState>) -> Self {
        Self::start_with(state, Vec::new())
    }

    /// [`Live::start`], also handing every frame to `publishers`.
    pub fn start_with(state: Arc<LiveState>, mut publishers: Vec<Publisher>) -> Self {
        let input = Arc::new(Newest::default());
        let (results_tx, results) = mpsc::channel();
        let (thread_state, thread_input) = (state.clone(), input.clone());
        let thread =
            std::thread::spawn(move || live_thread(&thread_state, &thread_input, &results_tx, &mut publishers));
        Live { state, input, results, thread: Some(thread), skipped: 0, frames: 0 }
    }

    /// Hands a stored frame to the live path without waiting.
    pub fn offer(&mut self, frame: &CentresFrame, received: Instant) {
        self.frames += 1;
        if self.input.put((frame.clone(), received)) {
            self.skipped += 1;
        }
    }

    /// Reconstructed frames (and, labelled, their rigid bodies) ready for the log.
    pub fn ready(&self) -> Vec<(PointsFrame, Option<BodiesFrame>)> {
        self.results.try_iter().collect()
    }

    /// Ends the live thread; returns the remaining results and the link-to-ready latencies.
    pub fn stop(&mut self) -> (Vec<(PointsFrame, Option<BodiesFrame>)>, LatencyTally) {
        self.input.close();
        let ready = self.thread.take().and_then(|t| t.join().ok()).unwrap_or_default();
        (self.results.try_iter().collect(), ready)
    }
}

/// Labelled-3D slots of an unlabelled live stream: one per track (`T<id>`), at most
/// [`MAX_TRACK_SLOTS`]; once all are taken, a new track takes the slot of the track gone
/// longest (and its label), so that frames and memory stay bounded over hours of tracks.
#[derive(Debug, Default)]
struct TrackSlots {
    slot_of_track: BTreeMap<u64, usize>,
    /// Per slot: its track and the frame it was last seen in.
    holder: Vec<(u64, u64)>,
    frame: u64,
}

/// Labelled-3D slots for tracks without a marker set.
pub const MAX_TRACK_SLOTS: usize = 256;

impl TrackSlots {
    fn slot_of(&mut self, track: u64, labels: &mut Vec<String>) -> usize {
        if let Some(&slot) = self.slot_of_track.get(&track) {
            self.holder[slot].1 = self.frame;
            return slot;
        }
        let slot = if self.holder.len() < MAX_TRACK_SLOTS {
            self.holder.push((track, self.frame));
            labels.push(String::new());
            self.holder.len() - 1
        } else {
            // The slot seen longest ago (never one of this frame's: their tracks are live).
            let (slot, _) = self.holder.iter().enumerate().min_by_key(|(_, h)| h.1).unwrap_or((0, &(0, 0)));
            self.slot_of_track.remove(&self.holder[slot].0);
            self.holder[slot] = (track, self.frame);
            slot
        };
        if let Some(label) = labels.get_mut(slot) {
            *label = format!("T{track:04}");
        }
        self.slot_of_track.insert(track, slot);
        slot
    }
}

/// A one-item mailbox: the item put replaces the one waiting, [`Newest::take`] waits for one.
#[derive(Debug)]
pub struct Newest<T> {
    /// The item waiting, and whether the mailbox is closed.
    slot: Mutex<(Option<T>, bool)>,
    filled: Condvar,
}

impl<T> Default for Newest<T> {
    fn default() -> Self {
        Newest { slot: Mutex::new((None, false)), filled: Condvar::new() }
    }
}

impl<T> Newest<T> {
    /// Puts `item` in; `true` when it replaced one not taken.
    pub fn put(&self, item: T) -> bool {
        let mut slot = self.slot.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let replaced = slot.0.replace(item).is_some();
        self.filled.notify_one();
        replaced
    }

    /// The item waiting, once there is one; `None` once closed and empty.
    pub fn take(&self) -> Option<T> {
        let mut slot = self.slot.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        loop {
            if let Some(item) = slot.0.take() {
                return Some(item);
            }
            if slot.1 {
                return None;
            }
            slot = self.filled.wait(slot).unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }

    /// No more items: [`Newest::take`] returns the one waiting, then `None`.
    pub fn close(&self) {
        self.slot.lock().unwrap_or_else(std::sync::PoisonError::into_inner).1 = true;
        self.filled.notify_all();
    }
}

fn live_thread(
    state: &LiveState,
    input: &Newest<(CentresFrame, Instant)>,
    results: &mpsc::Sender<(PointsFrame, Option<BodiesFrame>)>,
    publishers: &mut [Publisher],
) -> LatencyTally {
    // Made at the first frame, when the box's description (its rate) has arrived.
    let mut tracker: Option<Tracker<'_>> = None;
    // A marker set was checked when it was loaded; a set that fails here labels nothing.
    let mut labeller = state
        .markerset
        .as_ref()
        .and_then(|s| primas_recon::Labeller::new(s, primas_recon::LabelOptions::default()).ok());
    let mut slots = TrackSlots::default();
    let mut ready_latency = LatencyTally::default();
    while let Some((frame, received)) = input.take() {
        let centres = crate::log::Log::pixels(&frame, state.cameras.len());
        let tracker = tracker.get_or_insert_with(|| {
            Tracker::new(&state.cameras, crate::tracks::tracker_options(&state.cameras, state.rate_hz()))
        });
        // By the frame's own number: the live view skips the frames it has no time for.
        let mut markers = crate::tracks::tracked_markers(&tracker.process_frame(u64::from(frame.frame), &centres));
        let mut points = Vec::with_capacity(markers.len());
        let mut bodies = Vec::new();
        if let Some(labeller) = labeller.as_mut() {
            let input: Vec<(u64, primas_calib::Vec3)> = markers.iter().map(|m| (m.track, m.position.into())).collect();
            let mut named = Vec::new();
            for (m, l) in markers.iter_mut().zip(labeller.frame(&input)) {
                let marker = l.map(primas_recon::Labelled::marker);
                m.label = marker.map(|i| labeller.model().names[i].clone());
                if let Some(i) = marker {
                    named.push((i, primas_calib::Vec3::from(m.position)));
                }
                points.push((marker.unwrap_or(usize::MAX), m.clone()));
            }
            let posed = crate::labels::body_poses(labeller.model(), &named);
            bodies = state.bodies.iter().map(|n| posed.iter().find(|b| &b.name == n).cloned()).collect();
        } else {
            let mut labels = state.labels.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            slots.frame += 1;
            for m in &markers {
                points.push((slots.slot_of(m.track, &mut labels), m.clone()));
            }
        }
        let live = Arc::new(LiveFrame {
            frame: frame.frame,
            timestamp_us: frame.timestamp_us,
            received,
            points,
            bodies: bodies.clone(),
            centres: frame.cameras,
        });
        *state.latest.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(live.clone());
        state.broadcast(&live);
        for p in publishers.iter_mut() {
            p(&live);
        }
        ready_latency.add(received.elapsed().as_secs_f64());
        let bodies = labeller.is_some().then(|| BodiesFrame {
            frame: frame.frame,
            timestamp_us: frame.timestamp_us,
            bodies: bodies.into_iter().flatten().collect(),
        });
        let _ = results
            .send((PointsFrame { frame: frame.frame, timestamp_us: frame.timestamp_us, points: markers }, bodies));
    }
    ready_latency
}
