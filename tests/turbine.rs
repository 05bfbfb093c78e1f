//! The paper's measurement reproduced: the wind turbine calibrated with the stick method from
//! its own blade markers (eq. 8), then reconstructed; RMS of the rotor marker positions and
//! the standard deviations of the flap and lead/lag angles, beside the paper's 3.5 mm, 0.1°
//! and 0.06°.

use nalgebra::Vector2;
use primas_calib::wand::{StickObservation, WandOptions, calibrate_wand};
use primas_calib::{Camera, Vec3};
use primas_recon::triangulate::{Rig as ReconRig, TriangulateOptions, View, triangulate};
use primas_sim::scene::TURBINE_BLADE_MARKER_RADII_M;
use primas_sim::{ObserveSettings, RenderSettings, Rig, Scene, Turbine, TurbineState};

/// How the marker centres are measured.
#[derive(Clone, Copy, Debug)]
enum Centres {
    /// Exact projections plus Gaussian noise of this σ per axis, px.
    Gaussian(f64),
    /// The firmware's centres on rendered 8-bit images: grey-weighted, or the paper's
    /// binary eq. 1 centres.
    Firmware(primas_firmware_core::CentreMethod),
}

/// Labelled centres `[frame][camera][marker]` of the turbine scene.
fn measure(rig: &Rig, scene: &Scene, centres: Centres, seed: u64) -> Vec<Vec<Vec<Option<Vector2<f64>>>>> {
    let noise = match centres {
        Centres::Gaussian(s) => s,
        Centres::Firmware(_) => 0.0,
    };
    let obs = primas_sim::observe_scene(rig, scene, &ObserveSettings { noise_px: noise, ..Default::default() }, seed);
    obs.iter()
        .enumerate()
        .map(|(f, per_camera)| {
            per_camera
                .iter()
                .enumerate()
                .map(|(c, list)| {
                    let mut out = vec![None; scene.marker_count()];
                    match centres {
                        Centres::Gaussian(_) => {
                            for o in list {
                                out[o.marker] = Some(o.pixel);
                            }
                        }
                        Centres::Firmware(method) => {
                            let cam = &rig.cameras[c];
                            let (w, h) = (cam.width as usize, cam.height as usize);
                            let image =
                                primas_sim::render(w, h, list, &RenderSettings::default(), seed ^ (f * 7 + c) as u64)
                                    .to_u8();
                            // The sim's background 10 and noise 2 give the ring's floor.
                            let config = primas_firmware_core::Config {
                                weight_floor: primas_firmware_core::blob::ring_weight_floor(10, 2, 60),
                                ..primas_firmware_core::Config::new(w as u16, h as u16, 60)
                            };
                            let mut pipeline =
                                primas_firmware_core::CameraPipeline::<128, 64, 64>::new(c as u8, config, method);
                            let mut packet = [0u8; 2048];
                            pipeline.process_u8(&image, 0, &mut packet).expect("packet fits");
                            // Label each firmware centre by the marker whose image it is.
                            for m in pipeline.markers() {
                                let q = |v: u32| f64::from(v) / 65536.0;
                                let p = Vector2::new(q(m.x_q16), q(m.y_q16));
                                if let Some(o) = list.iter().find(|o| (o.true_pixel - p).norm() < 2.0) {
                                    out[o.marker] = Some(p);
                                }
                            }
                        }
                    }
                    out
                })
                .collect()
        })
        .collect()
}

/// Each blade in each frame is a stick: markers at 1.7, 2.8, 3.9, 4.8 m from the hub.
fn blade_sticks(centres: &[Vec<Vec<Option<Vector2<f64>>>>]) -> Vec<StickObservation> {
    let mut out = Vec::new();
    for (f, per_camera) in centres.iter().enumerate() {
        for (camera, markers) in per_camera.iter().enumerate() {
            for blade in 0..2 {
                for m in 0..4 {
                    if let Some(pixel) = markers[blade * 4 + m] {
                        out.push(StickObservation { frame: 2 * f + blade, camera, marker: m, pixel });
                    }
                }
            }
        }
    }
    out
}

struct Figures {
    rms_mm: f64,
    flap_std_deg: f64,
    lead_lag_std_deg: f64,
    calibration_rms_px: Vec<f64>,
    points: usize,
    /// The same with the true cameras: what the centres alone allow.
    true_rms_mm: f64,
    true_flap_std_deg: f64,
}

/// Rotor marker errors and blade angle errors of a reconstruction with `cameras`.
fn reconstruct(
    cameras: &[Camera],
    scene: &Scene,
    states: &[TurbineState],
    centres: &[Vec<Vec<Option<Vector2<f64>>>>],
) -> (f64, f64, f64, usize) {
    let rig = ReconRig::new(cameras, 0.1);
    let (mut se, mut n) = (0.0, 0);
    let (mut flap_err, mut lag_err) = (Vec::new(), Vec::new());
    for ((frame, state), per_camera) in scene.frames.iter().zip(states).zip(centres) {
        let yaw = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), state.yaw_rad);
        for blade in 0..2 {
            // Each blade is a body whose four markers lie on its axis at known radii: its
            // direction (5DOF; the roll about the axis is unobservable) from the markers'
            // triangulated positions and covariances.
            let mut observed = vec![None; 4];
            for (m, slot) in observed.iter_mut().enumerate() {
                let k = blade * 4 + m;
                let views: Vec<View> = per_camera
                    .iter()
                    .enumerate()
                    .filter_map(|(c, markers)| View::new(cameras, c, markers[k]?).ok())
                    .collect();
                let Ok(t) = triangulate(&rig, &views, &TriangulateOptions::default()) else { continue };
                let truth = frame.markers[k].expect("turbine markers exist");
                se += (t.position - truth).norm_squared();
                n += 1;
                *slot = Some((t.position, t.covariance));
            }
            if observed.iter().any(Option::is_none) {
                continue;
            }
            let Ok(axis) = primas_recon::fit_axis(&TURBINE_BLADE_MARKER_RADII_M, &observed) else { continue };
            let dir = axis.direction;
            let local = yaw.inverse() * dir;
            let flap = (-local.x).asin();
            let azimuth = local.z.atan2(local.y);
            let lead_lag = (azimuth - state.rotor_rad - std::f64::consts::PI * blade as f64 + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            flap_err.push(flap - state.flap_rad[blade]);
            lag_err.push(lead_lag - state.lead_lag_rad[blade]);
        }
    }
    let std_deg = |v: &[f64]| primas_calib::wand::mean_std(v).map_or(f64::NAN, |(_, s)| s.to_degrees());
    ((se / n.max(1) as f64).sqrt() * 1000.0, std_deg(&flap_err), std_deg(&lag_err), n)
}

fn paper_measurement(centres: Centres) -> Figures {
    let rig = Rig::turbine();
    let turbine = Turbine::default();
    // The calibration set: one whole yaw cycle (the nacelle turned both ways), every 10th frame.
    let rate = rig.rate_hz / 10.0;
    let (cal_scene, _) = primas_sim::turbine_scene(&turbine, (turbine.yaw_period_s * rate) as usize, rate);
    let cal_centres = measure(&rig, &cal_scene, centres, 1);
    let observations = blade_sticks(&cal_centres);
    // The paper's mode: interiors known from a plate calibration, camera 0 the reference.
    // The other camera starts 2 m and 8° away from the truth; the start is automatic anyway.
    let mut start = rig.cameras.clone();
    start[1].exterior = primas_calib::Exterior::from_centre(
        start[1].exterior.centre() + Vec3::new(2.0, 0.0, 0.0),
        nalgebra::Rotation3::from_euler_angles(0.0, 8f64.to_radians(), 0.0) * start[1].exterior.rotation,
    );
    let wand = [0.0, 1.1, 2.2, 3.1];
    let result = calibrate_wand(&start, &observations, &wand, &WandOptions::default()).expect("calibrated");
    // A separate measurement: 20 s of the turning rotor at the full rate.
    let (scene, states) = primas_sim::turbine_scene(&turbine, 2000, rig.rate_hz);
    let meas_centres = measure(&rig, &scene, centres, 2);
    let (rms_mm, flap_std_deg, lead_lag_std_deg, points) = reconstruct(&result.cameras, &scene, &states, &meas_centres);
    let (true_rms, true_flap, true_lag, _) = reconstruct(&rig.cameras, &scene, &states, &meas_centres);
    println!(
        "{centres:?}: {} calibration sticks ({} dropped), calibration RMS {:.4?} px, baseline error {:.1} mm; \
         rotor markers {rms_mm:.2} mm RMS over {points} positions, flap σ {flap_std_deg:.4}°, lead/lag σ \
         {lead_lag_std_deg:.4}° (true cameras: {true_rms:.2} mm, {true_flap:.4}°, {true_lag:.4}°)",
        result.frames_used,
        result.frames_dropped,
        result.rms_px,
        1000.0 * (result.cameras[1].exterior.centre() - rig.cameras[1].exterior.centre()).norm(),
    );
    Figures {
        rms_mm,
        flap_std_deg,
        lead_lag_std_deg,
        calibration_rms_px: result.rms_px,
        points,
        true_rms_mm: true_rms,
        true_flap_std_deg: true_flap,
    }
}

#[test]
fn turbine_with_gaussian_centres() {
    let f = paper_measurement(Centres::Gaussian(0.1));
    assert!(f.points > 10_000);
    assert!(f.calibration_rms_px.iter().all(|r| (0.1..0.16).contains(r)), "{:?}", f.calibration_rms_px);
    // At 0.1 px the geometry (20 m, 13 m base, 604 × 288) allows about 10 mm; the stick
    // calibration must cost almost nothing on top of that.
    assert!(f.rms_mm < 1.05 * f.true_rms_mm, "{} mm vs {} mm with true cameras", f.rms_mm, f.true_rms_mm);
    assert!(f.flap_std_deg < 1.05 * f.true_flap_std_deg);
    assert!(f.rms_mm < 15.0 && f.flap_std_deg < 0.3 && f.lead_lag_std_deg < 0.2);
}

#[test]
fn turbine_with_firmware_centres() {
    let f = paper_measurement(Centres::Firmware(primas_firmware_core::CentreMethod::Ring));
    assert!(f.points > 10_000);
    assert!(f.rms_mm < 1.05 * f.true_rms_mm, "{} mm vs {} mm with true cameras", f.rms_mm, f.true_rms_mm);
    // The paper: 3.5 mm, 0.1° flap, 0.06° lead/lag; the firmware's ring centres beat that.
    assert!(f.rms_mm < 3.5, "{} mm", f.rms_mm);
    assert!(f.flap_std_deg < 0.1 && f.lead_lag_std_deg < 0.06, "{} {}", f.flap_std_deg, f.lead_lag_std_deg);
}

/// The paper's own centre (eq. 1, binary run lengths) on the same rendered images.
#[test]
fn turbine_with_binary_firmware_centres() {
    let f = paper_measurement(Centres::Firmware(primas_firmware_core::CentreMethod::Binary));
    // Binary centres lock to the pixel grid: their errors are partly systematic, and the
    // calibration absorbs a little of that (measured 6 %).
    assert!(f.rms_mm < 1.10 * f.true_rms_mm, "{} mm vs {} mm with true cameras", f.rms_mm, f.true_rms_mm);
    assert!(f.rms_mm < 15.0, "{} mm", f.rms_mm);
}
