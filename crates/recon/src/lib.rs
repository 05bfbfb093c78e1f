//! 3D reconstruction for PRIMAS: triangulation (paper eq. 6–7), correspondence of
//! unlabeled markers across cameras, and 3D target tracking.
//!
//! * [`triangulate`](mod@triangulate): DLT coefficients from a camera (eq. 6), the linear least-squares
//!   estimate (eq. 7) on undistorted centres, Gauss–Newton refinement of the reprojection
//!   error, and each point's covariance; degenerate input fails with a reason, never a
//!   wrong point.
//! * [`correspond`]: which centres in which cameras are the same marker.
//! * [`track`]: persistent track ids over frames, prediction fed back to the matching.
//! * [`link`]: tracks of dense particles in a flow, each first step confirmed by a third frame.
//! * [`markerset`], [`label`]: named markers, links and rigid segments; automatic labelling.
//! * [`rigid`]: a rigid body's pose (6DOF) and its covariance from its markers.

#![warn(missing_docs)]

pub mod assign;
pub mod correspond;
pub mod label;
pub mod link;
pub mod markerset;
pub mod rigid;
pub mod track;
pub mod triangulate;

pub use correspond::{Blob, CorrespondOptions, Matcher, Point, Prediction};
pub use label::{Filled, LabelOptions, Labelled, Labeller, fill_from_model, fill_pattern, label_trial};
pub use link::{LinkOptions, MAX_BRIDGE_GAPS, ParticleLinker, link_particles};
pub use markerset::{LearnOptions, MarkerSet, MarkerSetError};
pub use rigid::{AxisFit, BodyFit, Pose, RigidError, fit_axis, fit_body, kabsch};
pub use track::{
    FrameReport, MANY_CAMERAS, Reconstruction, TrackStatus, TrackedPoint, Tracker, TrackerOptions, fill_gaps,
    reconstruct,
};
pub use triangulate::{
    Dlt, Failure, Rig, TriangulateOptions, Triangulated, View, intersect_rays, pairwise_midpoints, triangulate,
};

#[cfg(test)]
mod tests;
