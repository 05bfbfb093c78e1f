//! The code that runs inside the PRIMAS box (paper, "Hardware" and eq. 1).
//!
//! Per camera and per video line: threshold the pixels and find the leading and trailing
//! edge of each bright run ([`scan`]); join runs on consecutive lines into marker images and
//! compute each one's centre in fixed point ([`blob`]); send the centres of every camera to
//! the host in the [`wire`] format.
//!
//! `no_std`, no allocation, no floating point, fixed capacities (const generics) whose
//! overflow is flagged, never a panic. The host and the Python package run this same code.
#![no_std]
#![warn(missing_docs)]

pub mod blob;
pub mod pipeline;
pub mod scan;
pub mod wire;

pub use blob::{
    Config, Connectivity, FrameProcessor, Marker, MarkerList, MarkerSink, SecondMoments, frame_flags, marker_flags,
};
pub use pipeline::{CameraPipeline, SentMarker};
pub use scan::{EdgeEvent, EdgeGrey, Run, RunSink};
pub use wire::{
    CameraDescription, CentreMethod, Command, DecodeError, Decoder, FrameHeader, Packet, StreamDescription, WireMarker,
    scale_factor,
};

#[cfg(test)]
extern crate std;
#[cfg(test)]
mod tests;
