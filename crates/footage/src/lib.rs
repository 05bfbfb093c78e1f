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

#![warn(missing_docs)]

pub mod detect;
pub mod grey;
pub mod openptv;
pub mod preprocess;
pub mod source;

pub use detect::{DetectOptions, Detected, DetectedMarker, Detector, Saturated, Threshold};
pub use grey::{Channel, GreyImage, Pixels, read_image, write_image};
pub use openptv::{TargetRecognition, recognise_targets};
pub use preprocess::{Preprocess, Roi};
pub use source::{FrameSource, SourceFrame, SourceInfo, open_source};

/// What went wrong with footage, naming the file, frame and problem.
#[derive(Debug, thiserror::Error)]
pub enum FootageError {
    /// A file cannot be read or is not an image.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A frame of a source cannot be decoded.
    #[error("{source_name}, frame {frame}: {message}")]
    Frame {
        /// The source, as given.
        source_name: String,
        /// The frame.
        frame: usize,
        /// What is wrong.
        message: String,
    },
    /// A source cannot be opened (what and why).
    #[error("{0}")]
    Source(String),
    /// ffmpeg is needed and not found.
    #[error(
        "ffmpeg was not found on PATH ({0}); install it (Debian/Ubuntu: `apt-get install ffmpeg`, macOS: `brew install ffmpeg`)"
    )]
    NoFfmpeg(String),
    /// The detection options cannot be used.
    #[error("{0}")]
    Options(String),
}

/// The result of footage operations.
pub type Result<T, E = FootageError> = std::result::Result<T, E>;
