//! OpenPTV's test_cavity experiment as the tests and the bench search it (shared by
//! `tests/openptv_cavity.rs` and `tests/benches/ptv_cavity.rs`).

use primas_calib::Vec3;
use primas_recon::CorrespondOptions;

/// The correspondence settings OpenPTV uses for this experiment (`criteria.par`: depths
/// Z −20..20 mm, its X −40..40 mm only the abscissae between which OpenPTV interpolates those
/// depths, not a bound; a band of eps0 = 0.2 mm on the sensor = 16.7 px; this sequence's
/// calibration leaves stored correspondences 4–12 px off in their worst view, so the
/// reprojection gate is 12 px).
pub fn search_options() -> CorrespondOptions {
    CorrespondOptions {
        epipolar_tol_px: 0.2 / 0.012,
        reprojection_tol_px: 12.0,
        volume: Some([
            Vec3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, -0.02),
            Vec3::new(f64::INFINITY, f64::INFINITY, 0.02),
        ]),
        ..Default::default()
    }
}
