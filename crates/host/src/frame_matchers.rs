//! Frames matched alone (particles in a flow) on threads of their own, ahead of the thread
//! that links them and writes the track file: frames are independent, so this scales with
//! the cores where one frame's search on several threads does not, and linking and writing
//! (a quarter of a particle frame's time) run beside the matching instead of after it.

use std::collections::BTreeMap;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use anyhow::{Result, anyhow};
use nalgebra::Vector2;
use primas_calib::Camera;
use primas_recon::{CorrespondOptions, Matcher, Point};

/// Frames in flight a thread: enough that no thread waits while another finishes a dense
/// frame, few enough that memory stays a few frames'.
const AHEAD_PER_THREAD: usize = 4;

/// A frame to match: its place in the order given, each camera's centres.
type Job = (usize, Vec<Vec<Vector2<f64>>>);

/// A frame's points, or why its thread failed.
type Matched = (usize, Result<Vec<Point>, String>);

/// Threads each with its own [`Matcher`], taking frames in the order given and handing their
/// points back in that order.
pub struct FrameMatchers {
    jobs: Option<SyncSender<Job>>,
    results: Receiver<Matched>,
    workers: Vec<JoinHandle<()>>,
    /// Points that came back before an earlier frame's.
    early: BTreeMap<usize, Vec<Point>>,
    submitted: usize,
    returned: usize,
}

impl std::fmt::Debug for FrameMatchers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameMatchers")
            .field("threads", &self.workers.len())
            .field("submitted", &self.submitted)
            .field("returned", &self.returned)
            .finish_non_exhaustive()
    }
}

impl FrameMatchers {
    /// `threads` threads matching with `cameras` and `options` (each frame on one thread).
    pub fn new(cameras: &[Camera], options: CorrespondOptions, threads: usize) -> Result<Self> {
        let threads = threads.max(1);
        let (jobs, queue) = sync_channel::<Job>(threads * AHEAD_PER_THREAD);
        let (done, results) = sync_channel::<Matched>(threads * AHEAD_PER_THREAD);
        let queue = Arc::new(Mutex::new(queue));
        let options = CorrespondOptions { threads: 1, ..options };
        let workers = (0..threads)
            .map(|k| {
                let (cameras, queue, done) = (cameras.to_vec(), Arc::clone(&queue), done.clone());
                std::thread::Builder::new()
                    .name(format!("primas-match-{k}"))
                    .spawn(move || {
                        let matcher = Matcher::new(&cameras, options);
                        loop {
                            // The lock is held only while taking a frame.
                            let job = queue.lock().map_err(|_| ()).and_then(|q| q.recv().map_err(|_| ()));
                            let Ok((seq, centres)) = job else { break };
                            let points =
                                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| matcher.frame(&centres, &[])))
                                    .map_err(|e| panic_message(e.as_ref()));
                            if done.send((seq, points)).is_err() {
                                break;
                            }
                        }
                    })
                    .map_err(|e| anyhow!("cannot start a matching thread: {e}"))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(FrameMatchers { jobs: Some(jobs), results, workers, early: BTreeMap::new(), submitted: 0, returned: 0 })
    }

    /// Frames given whose points have not been taken.
    pub fn in_flight(&self) -> usize {
        self.submitted - self.returned
    }

    /// Whether as many frames are in flight as the threads are meant to hold.
    pub fn full(&self) -> bool {
        self.in_flight() >= self.workers.len() * AHEAD_PER_THREAD
    }

    /// Gives the next frame's centres (each camera's) to the threads.
    pub fn submit(&mut self, centres: Vec<Vec<Vector2<f64>>>) -> Result<()> {
        let jobs = self.jobs.as_ref().ok_or_else(|| anyhow!("the matching threads have stopped"))?;
        jobs.send((self.submitted, centres)).map_err(|_| anyhow!("the matching threads have stopped"))?;
        self.submitted += 1;
        Ok(())
    }

    /// The points of the earliest frame not yet taken: waiting for them when `wait`, else
    /// only if they are back. `None` when none is in flight (or, without `wait`, not back).
    pub fn next(&mut self, wait: bool) -> Result<Option<Vec<Point>>> {
        if self.in_flight() == 0 {
            return Ok(None);
        }
        loop {
            if let Some(points) = self.early.remove(&self.returned) {
                self.returned += 1;
                return Ok(Some(points));
            }
            let (seq, points) = if wait {
                self.results.recv().map_err(|_| anyhow!("the matching threads stopped"))?
            } else {
                match self.results.try_recv() {
                    Ok(matched) => matched,
                    Err(std::sync::mpsc::TryRecvError::Empty) => return Ok(None),
                    Err(std::sync::mpsc::TryRecvError::Disconnected) => {
                        return Err(anyhow!("the matching threads stopped"));
                    }
                }
            };
            let points = points.map_err(|why| anyhow!("matching frame {seq} failed: {why}"))?;
            self.early.insert(seq, points);
        }
    }
}

impl Drop for FrameMatchers {
    fn drop(&mut self) {
        // No more frames: each thread ends once it has taken none (the results' channel
        // is drained so that none waits to hand back a frame).
        self.jobs = None;
        while self.results.recv().is_ok() {}
        for worker in self.workers.drain(..) {
            let _ = worker.join();
        }
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}
