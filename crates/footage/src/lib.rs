//! Camera footage → the box's detection.
//!
//! The labs that use primas own cameras, not a PRIMAS box. This crate gives their footage
//! the box: frames from image sequences, video files and live streams ([`source`]), the
//! corrections real footage needs before a threshold works ([`preprocess`]: background,
//! mask, region of interest, high-pass), and marker detection on whole images with the
//! firmware core's own code, line by line as the board runs it ([`detect`]).
//!
//! Images are read with the `image` crate, recognised by content (OpenPTV's frames are named
//! `cam1.10001`); video and live streams are decoded by `ffmpeg` run as a child process that
//! writes raw grey frames (`gray`, `gray16le`) to a pipe. The host's `primas detect` and the
//! Python package's `detect` / `detect_footage` both run this crate.
//!
//! Pixel convention: as everywhere in primas, pixel `(i, j)`'s centre is at `x = i`, `y = j`
//! (OpenCV's convention), `x` along a row.

pub mod detect;
pub mod grey;
pub mod preprocess;
pub mod source;

pub use detect::{DetectOptions, Detected, DetectedMarker, Detector, Saturated, Threshold};
pub use grey::{Channel, GreyImage, Pixels, read_image, write_image};
pub use preprocess::{Preprocess, Roi};
pub use source::{FrameSource, SourceFrame, SourceInfo, open_source};

/// What went wrong with footage, naming the file, frame and problem.
#[derive(Debug, thiserror::Error)]
pub enum FootageError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("{source_name}, frame {frame}: {message}")]
    Frame { source_name: String, frame: usize, message: String },
    #[error("{0}")]
    Source(String),
    #[error(
        "ffmpeg was not found on PATH ({0}); install it (Debian/Ubuntu: `apt-get install ffmpeg`, macOS: `brew install ffmpeg`)"
    )]
    NoFfmpeg(String),
    #[error("{0}")]
    Options(String),
}

pub type Result<T, E = FootageError> = std::result::Result<T, E>;
