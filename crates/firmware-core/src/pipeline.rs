//! One camera's whole path in the box: frame lines → markers → one wire packet.
//! The QEMU firmware, the host's virtual box and the Python package all run this.

use crate::blob::{Config, FrameProcessor, Marker, MarkerSink};
use crate::scan::EdgeEvent;
use crate::wire::{
    CameraDescription, CentreMethod, Command, EncodeError, FrameHeader, WireMarker, encode_frame, scale_factor,
};

/// A marker as the pipeline sends it: the centre of the camera's [`CentreMethod`] in Q16
/// pixels, area and flags. Only this centre is divided out of the marker's sums, once, when
/// the marker is finished: the box's whole per-marker arithmetic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SentMarker {
    /// Centre x, Q16 pixels (OpenCV's convention: pixel c's centre at c).
    pub x_q16: u32,
    /// Centre y, Q16 pixels.
    pub y_q16: u32,
    /// Bright pixels.
    pub area: u32,
    /// [`crate::marker_flags`].
    pub flags: u8,
}

/// The pipeline's per-frame output: finished markers as they are sent.
#[derive(Clone, Debug)]
struct SentMarkers<const N: usize> {
    method: CentreMethod,
    markers: [SentMarker; N],
    len: usize,
}

impl<const N: usize> MarkerSink for SentMarkers<N> {
    fn push_marker(&mut self, marker: &Marker) -> bool {
        let Some(slot) = self.markers.get_mut(self.len) else {
            return false;
        };
        let (x_q16, y_q16) = self.method.centre_q16(marker);
        *slot = SentMarker { x_q16, y_q16, area: marker.area, flags: marker.flags };
        self.len += 1;
        true
    }
}

impl<const N: usize> SentMarkers<N> {
    fn as_slice(&self) -> &[SentMarker] {
        self.markers.get(..self.len).unwrap_or(&[])
    }
}

/// The marker pipeline of one camera with fixed capacities: `RUNS` runs per line, `OPEN`
/// marker images open at once, `MARKERS` markers per frame.
#[derive(Clone, Debug)]
pub struct CameraPipeline<const RUNS: usize, const OPEN: usize, const MARKERS: usize> {
    camera: u8,
    method: CentreMethod,
    alpha_x: u16,
    alpha_y: u16,
    processor: FrameProcessor<RUNS, OPEN>,
    markers: SentMarkers<MARKERS>,
    frame: u32,
    pending_threshold: Option<u16>,
    running: bool,
}

impl<const RUNS: usize, const OPEN: usize, const MARKERS: usize> CameraPipeline<RUNS, OPEN, MARKERS> {
    /// A pipeline for camera number `camera` with `config`, sending `method`'s centres.
    pub fn new(camera: u8, config: Config, method: CentreMethod) -> Self {
        CameraPipeline {
            camera,
            method,
            alpha_x: scale_factor(config.width),
            alpha_y: scale_factor(config.height),
            processor: FrameProcessor::new(config),
            markers: SentMarkers { method, markers: [SentMarker::default(); MARKERS], len: 0 },
            frame: 0,
            pending_threshold: None,
            running: true,
        }
    }

    /// What the stream description says about this camera.
    pub fn description(&self) -> CameraDescription {
        let c = self.processor.config();
        CameraDescription {
            width: c.width,
            height: c.height,
            alpha_x: self.alpha_x,
            alpha_y: self.alpha_y,
            threshold: c.threshold,
            method: self.method,
            bits: if c.saturation > 255 { 16 } else { 8 },
        }
    }

    /// Applies a host command addressed to this camera (or to all). Threshold changes take
    /// effect at the next frame.
    pub fn apply(&mut self, command: &Command) {
        match *command {
            Command::SetThreshold { camera, threshold } if camera == self.camera || camera == 0xff => {
                self.pending_threshold = Some(threshold);
            }
            Command::Start => self.running = true,
            Command::Stop => self.running = false,
            _ => {}
        }
    }

    /// False after a `Stop` command: the box sends no frames until `Start`.
    pub fn is_running(&self) -> bool {
        self.running
    }

    /// Processes a whole 8-bit frame (row-major, `width · height` pixels) and encodes its
    /// packet into `out`; returns the packet length.
    pub fn process_u8(&mut self, image: &[u8], timestamp_us: u64, out: &mut [u8]) -> Result<usize, EncodeError> {
        let width = usize::from(self.processor.config().width).max(1);
        self.begin_frame();
        let mut above: &[u8] = &[];
        for line in image.chunks(width) {
            self.processor.push_line_u8_after(line, above, &mut self.markers);
            above = line;
        }
        self.end_frame(timestamp_us, out)
    }

    /// Processes a whole 16-bit frame; see [`CameraPipeline::process_u8`].
    pub fn process_u16(&mut self, image: &[u16], timestamp_us: u64, out: &mut [u8]) -> Result<usize, EncodeError> {
        let width = usize::from(self.processor.config().width).max(1);
        self.begin_frame();
        let mut above: &[u16] = &[];
        for line in image.chunks(width) {
            self.processor.push_line_u16_after(line, above, &mut self.markers);
            above = line;
        }
        self.end_frame(timestamp_us, out)
    }

    /// Processes a whole frame of edge events (raster order, as a comparator or FPGA front
    /// end delivers them; see [`FrameProcessor::push_edge`]) and encodes its packet into
    /// `out`; returns the packet length.
    pub fn process_edges(
        &mut self,
        events: &[EdgeEvent],
        timestamp_us: u64,
        out: &mut [u8],
    ) -> Result<usize, EncodeError> {
        self.begin_frame();
        for event in events {
            self.processor.push_edge(event, &mut self.markers);
        }
        self.end_frame(timestamp_us, out)
    }

    /// The markers of the last processed frame as sent, in emission order.
    pub fn markers(&self) -> &[SentMarker] {
        self.markers.as_slice()
    }

    /// The frame counter of the next frame.
    pub fn frame(&self) -> u32 {
        self.frame
    }

    /// Counts `n` frames that were not processed (the sensor ran on while nothing was
    /// sent), so the counter keeps telling the host how many frames it missed.
    pub fn skip_frames(&mut self, n: u32) {
        self.frame = self.frame.wrapping_add(n);
    }

    fn begin_frame(&mut self) {
        if let Some(t) = self.pending_threshold.take() {
            self.processor.set_threshold(t);
        }
        self.markers.len = 0;
    }

    fn end_frame(&mut self, timestamp_us: u64, out: &mut [u8]) -> Result<usize, EncodeError> {
        let status = self.processor.finish_frame(&mut self.markers);
        let header = FrameHeader { camera: self.camera, status, frame: self.frame, timestamp_us };
        self.frame = self.frame.wrapping_add(1);
        let (ax, ay) = (self.alpha_x, self.alpha_y);
        let wire = |m: &SentMarker| WireMarker::scaled(m.x_q16, m.y_q16, m.area, m.flags, ax, ay);
        encode_frame(&header, self.markers.as_slice().iter().map(wire), out)
    }
}

/// A marker sink that only counts (for measuring the pipeline without output).
#[derive(Clone, Copy, Debug, Default)]
pub struct CountingSink(pub usize);

impl MarkerSink for CountingSink {
    fn push_marker(&mut self, _: &Marker) -> bool {
        self.0 += 1;
        true
    }
}
