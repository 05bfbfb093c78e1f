//! Scenes with known 3D motion: the calibration plate, a wand, a walking person and the
//! paper's wind turbine. Every scene is a list of frames of marker positions (ground truth).

use std::f64::consts::{PI, TAU};

use nalgebra::Rotation3;
use primas_calib::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::rig::{Rig, TURBINE_HUB_HEIGHT_M, TURBINE_OVERHANG_M, Volume};

/// A body part that hides markers behind it: the set of points within `radius` of the
/// segment `a`–`b` (a capsule).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    /// One end of the axis.
    pub a: Vec3,
    /// The other end.
    pub b: Vec3,
    /// Radius around the axis, world units.
    pub radius: f64,
}

impl Capsule {
    /// True when the open segment `p`–`q` passes through the capsule.
    pub fn blocks(&self, p: &Vec3, q: &Vec3) -> bool {
        segment_distance(p, q, &self.a, &self.b) < self.radius
    }
}

/// Shortest distance between segments `p0`–`p1` and `q0`–`q1`.
fn segment_distance(p0: &Vec3, p1: &Vec3, q0: &Vec3, q1: &Vec3) -> f64 {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let (c, b) = (d1.dot(&r), d1.dot(&d2));
    let denom = a * e - b * b;
    let mut s = if denom > 1e-12 { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
    let mut t = if e > 1e-12 { (b * s + f) / e } else { 0.0 };
    if t < 0.0 {
        t = 0.0;
        s = if a > 1e-12 { (-c / a).clamp(0.0, 1.0) } else { 0.0 };
    } else if t > 1.0 {
        t = 1.0;
        s = if a > 1e-12 { ((b - c) / a).clamp(0.0, 1.0) } else { 0.0 };
    }
    ((p0 + d1 * s) - (q0 + d2 * t)).norm()
}

/// One instant of a scene.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Frame {
    /// Marker centres in world coordinates; `None` where a marker does not exist this frame.
    pub markers: Vec<Option<Vec3>>,
    /// Bodies that occlude markers behind them.
    pub occluders: Vec<Capsule>,
    /// For flat (disc) markers, the outward normal: visible only from its front side.
    pub normals: Vec<Option<Vec3>>,
}

/// A scene: ground-truth marker positions over time.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The scene's name (plate, wand, walk, turbine, …).
    pub name: String,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Marker names, one per marker index.
    pub marker_names: Vec<String>,
    /// Physical marker radius in world units (sets the size of its image).
    pub marker_radius: Vec<f64>,
    /// Every frame's marker positions.
    pub frames: Vec<Frame>,
}

impl Scene {
    /// How many markers the scene has.
    pub fn marker_count(&self) -> usize {
        self.marker_names.len()
    }
}

/// The planar calibration object of the paper: markers in a rectangular grid at known
/// positions, `z = 0` in the plate frame.
///
/// Orientation feature: the marker at grid position (row 0, column 0) is twice the size of
/// the others, so its image has four times the area. With it an unlabeled view of the plate
/// can be identified without the 180° ambiguity of a plain grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Plate {
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Grid spacing, world units.
    pub spacing: f64,
    /// Radius of the ordinary markers; marker 0 has twice this radius.
    pub marker_radius: f64,
}

impl Default for Plate {
    /// The PRIMAS plate: 48 markers, 6 rows × 8 columns, 5 cm apart, 8 mm discs.
    fn default() -> Self {
        Plate { rows: 6, cols: 8, spacing: 0.05, marker_radius: 0.008 }
    }
}

impl Plate {
    /// Marker positions in the plate frame, row-major: index = row · cols + col.
    pub fn points(&self) -> Vec<Vec3> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (r, c)))
            .map(|(r, c)| Vec3::new(c as f64 * self.spacing, r as f64 * self.spacing, 0.0))
            .collect()
    }

    /// The plate's centre in its own frame.
    pub fn centre(&self) -> Vec3 {
        Vec3::new((self.cols - 1) as f64 * self.spacing / 2.0, (self.rows - 1) as f64 * self.spacing / 2.0, 0.0)
    }

    /// Marker radii (marker 0 carries the orientation feature).
    pub fn radii(&self) -> Vec<f64> {
        let mut r = vec![self.marker_radius; self.rows * self.cols];
        r[0] *= 2.0;
        r
    }
}

/// A plate pose: `X_world = R·X_plate + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlatePose {
    /// `R`: plate directions into the world.
    pub rotation: Rotation3<f64>,
    /// `t`: the plate's origin in the world.
    pub translation: Vec3,
}

/// `n` random plate poses in the central part of `volume`, each facing one of the rig's
/// cameras (taken in turn) within ±45°, so every camera sees several poses and neighbouring
/// cameras share some. One frame per pose.
pub fn plate_scene(plate: &Plate, rig: &Rig, volume: &Volume, n: usize, seed: u64) -> (Scene, Vec<PlatePose>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x504c_4154);
    let local = plate.points();
    let mut poses = Vec::with_capacity(n);
    let mut frames = Vec::with_capacity(n);
    for i in 0..n {
        let cam = &rig.cameras[i % rig.cameras.len()];
        let centre = volume.centre + Vec3::from_fn(|k, _| rng.random_range(-0.4..0.4) * volume.half_size[k]);
        let to_cam = (cam.exterior.centre() - centre).normalize();
        // Tilt the normal away from the camera direction by up to 45°, spin it at random.
        let perp = to_cam.cross(&Vec3::z()).try_normalize(1e-9).unwrap_or_else(Vec3::x);
        let tilt = Rotation3::new(perp * rng.random_range(-0.8..0.8));
        let spin = Rotation3::new(to_cam * rng.random_range(-0.8..0.8));
        let normal = (spin * tilt) * to_cam;
        let x_axis = normal.cross(&Vec3::z()).try_normalize(1e-9).unwrap_or_else(Vec3::y);
        let x_axis = Rotation3::new(normal * rng.random_range(-PI..PI)) * x_axis;
        let y_axis = normal.cross(&x_axis);
        let rotation = Rotation3::from_basis_unchecked(&[x_axis, y_axis, normal]);
        let translation = centre - rotation * plate.centre();
        let pose = PlatePose { rotation, translation };
        frames.push(Frame {
            markers: local.iter().map(|p| Some(rotation * p + translation)).collect(),
            occluders: Vec::new(),
            normals: vec![Some(normal); local.len()],
        });
        poses.push(pose);
    }
    let scene = Scene {
        name: "plate".into(),
        rate_hz: rig.rate_hz,
        marker_names: (0..local.len()).map(|i| format!("P{i:02}")).collect(),
        marker_radius: plate.radii(),
        frames,
    };
    (scene, poses)
}

/// A wand of markers at `positions` (world units along the stick from marker 0, e.g.
/// `[0.0, 0.2, 0.5]`), waved through `volume` for `n` frames at `rate_hz`: its centre follows
/// a smooth random path filling the central 70 % of the volume, its direction turns smoothly.
pub fn wand_scene(positions: &[f64], volume: &Volume, n: usize, rate_hz: f64, seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5741_4e44);
    // Sums of three sinusoids per axis with random periods of 2–9 s.
    let waves: Vec<[(f64, f64, f64); 3]> = (0..6)
        .map(|_| {
            std::array::from_fn(|_| {
                (TAU / rng.random_range(2.0..9.0), rng.random_range(0.0..TAU), rng.random_range(0.5..1.0))
            })
        })
        .collect();
    let eval = |w: &[(f64, f64, f64); 3], t: f64| {
        let total: f64 = w.iter().map(|(_, _, a)| a).sum();
        w.iter().map(|(f, p, a)| a * (f * t + p).sin()).sum::<f64>() / total
    };
    let span = positions.iter().copied().fold(0.0, f64::max);
    let frames = (0..n)
        .map(|i| {
            let t = i as f64 / rate_hz;
            let centre = volume.centre + Vec3::from_fn(|k, _| 0.7 * volume.half_size[k] * eval(&waves[k], t));
            let azimuth = PI * eval(&waves[3], t) * 2.0;
            let elevation = 1.2 * eval(&waves[4], t);
            let dir = Vec3::new(elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin());
            let start = centre - dir * (span / 2.0);
            Frame { markers: positions.iter().map(|d| Some(start + dir * *d)).collect(), ..Frame::default() }
        })
        .collect();
    Scene {
        name: "wand".into(),
        rate_hz,
        marker_names: (0..positions.len()).map(|i| format!("W{i}")).collect(),
        marker_radius: vec![0.0125; positions.len()],
        frames,
    }
}

/// The body segments of [`walk_scene`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Segment {
    Pelvis,
    Torso,
    Head,
    Thigh(Side),
    Shank(Side),
    Foot(Side),
    UpperArm(Side),
    Forearm(Side),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

impl Side {
    /// +1 for left (body +y), −1 for right.
    fn sign(self) -> f64 {
        if self == Side::Left { 1.0 } else { -1.0 }
    }
}

/// The 30 markers of the walking person: name, segment, offset in the segment frame
/// (x forward, y left, z along the segment's up direction; right-side offsets are mirrored).
const WALK_MARKERS: [(&str, Segment, [f64; 3]); 30] = {
    use Segment::{Foot, Forearm, Head, Pelvis, Shank, Thigh, Torso, UpperArm};
    use Side::{Left, Right};
    [
        ("LFHD", Head, [0.09, 0.05, 0.05]),
        ("RFHD", Head, [0.09, -0.05, 0.05]),
        ("LBHD", Head, [-0.09, 0.05, 0.05]),
        ("RBHD", Head, [-0.09, -0.05, 0.05]),
        ("C7", Torso, [-0.14, 0.0, 0.48]),
        ("T10", Torso, [-0.17, 0.0, 0.25]),
        ("CLAV", Torso, [0.14, 0.0, 0.45]),
        ("STRN", Torso, [0.17, 0.0, 0.28]),
        ("LSHO", UpperArm(Left), [0.0, 0.06, 0.02]),
        ("RSHO", UpperArm(Right), [0.0, 0.06, 0.02]),
        ("LELB", UpperArm(Left), [-0.06, 0.0, -0.29]),
        ("RELB", UpperArm(Right), [-0.06, 0.0, -0.29]),
        ("LWRA", Forearm(Left), [0.0, 0.055, -0.26]),
        ("LWRB", Forearm(Left), [0.0, -0.055, -0.26]),
        ("RWRA", Forearm(Right), [0.0, 0.055, -0.26]),
        ("RWRB", Forearm(Right), [0.0, -0.055, -0.26]),
        ("LASI", Pelvis, [0.13, 0.11, 0.0]),
        ("RASI", Pelvis, [0.13, -0.11, 0.0]),
        ("LPSI", Pelvis, [-0.14, 0.05, 0.02]),
        ("RPSI", Pelvis, [-0.14, -0.05, 0.02]),
        ("LTHI", Thigh(Left), [0.0, 0.09, -0.22]),
        ("RTHI", Thigh(Right), [0.0, 0.09, -0.22]),
        ("LKNE", Thigh(Left), [0.0, 0.085, -0.44]),
        ("RKNE", Thigh(Right), [0.0, 0.085, -0.44]),
        ("LTIB", Shank(Left), [0.0, 0.07, -0.2]),
        ("RTIB", Shank(Right), [0.0, 0.07, -0.2]),
        ("LANK", Shank(Left), [0.0, 0.065, -0.42]),
        ("RANK", Shank(Right), [0.0, 0.065, -0.42]),
        ("LHEE", Foot(Left), [-0.07, 0.0, 0.03]),
        ("RHEE", Foot(Right), [-0.07, 0.0, 0.03]),
    ]
};

/// A person walking round a circle of `path_radius` about the volume centre at 1.2 m/s
/// (gait cycle 1.1 s), with 30 markers (a plug-in-gait-like set, names as usual) and body
/// segments that occlude markers behind them. Marker radius 7 mm.
pub fn walk_scene(volume: &Volume, path_radius: f64, n: usize, rate_hz: f64, seed: u64) -> Scene {
    walkers_scene(volume, &Walkers { people: 1, hands: false, path_radius }, n, rate_hz, seed)
}

/// Who walks in [`walkers_scene`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Walkers {
    /// How many people (at least one).
    pub people: usize,
    /// Nine markers on each hand as well (4 knuckles, 4 fingers, the thumb; 4 mm markers,
    /// 1.7 cm apart across the hand): the dense clusters of hand capture.
    pub hands: bool,
    /// Radius of the outer lane, world units; the inner lane is at 45 % of it.
    pub path_radius: f64,
}

/// Several people walking round the volume centre, each with the 30 markers of
/// [`walk_scene`] (and with `hands`, 18 more), every body occluding markers of everyone.
/// Even-numbered people walk the outer lane anticlockwise at 1.2 m/s, odd-numbered the inner
/// lane clockwise at 0.9 m/s, evenly spaced along their lane, so nobody collides. Marker
/// names carry the person: `P1:LFHD`, `P2:LFHD`, … (plain `LFHD` for one person).
/// `people: 1, hands: false` is exactly [`walk_scene`].
pub fn walkers_scene(volume: &Volume, walkers: &Walkers, n: usize, rate_hz: f64, seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5741_4c4b);
    let people = walkers.people.max(1);
    let lanes = [people.div_ceil(2), people / 2];
    let paths: Vec<(f64, f64, f64, f64, f64)> = (0..people)
        .map(|k| {
            let (lane, place) = (k % 2, k / 2);
            let phase0 = rng.random_range(0.0..TAU) / lanes[lane] as f64 + TAU * place as f64 / lanes[lane] as f64;
            let cycle_s = 1.1 * rng.random_range(0.95..1.05);
            // (radius, direction, speed, start phase, gait cycle)
            if lane == 0 {
                (walkers.path_radius, 1.0, 1.2, phase0, cycle_s)
            } else {
                (0.45 * walkers.path_radius, -1.0, 0.9, phase0, cycle_s)
            }
        })
        .collect();
    let frames = (0..n)
        .map(|i| {
            let t = i as f64 / rate_hz;
            let mut frame = Frame::default();
            for &(radius, direction, speed, phase0, cycle_s) in &paths {
                let heading = phase0 + direction * speed * t / radius;
                let gait = TAU * t / cycle_s;
                let base = Vec3::new(volume.centre.x, volume.centre.y, 0.0)
                    + radius * Vec3::new(heading.cos(), heading.sin(), 0.0);
                // Forward is the tangent in the direction of walking.
                let body = Rotation3::from_axis_angle(&Vec3::z_axis(), heading + direction * PI / 2.0);
                let person = walk_frame(&base, &body, gait, walkers.hands);
                frame.markers.extend(person.markers);
                frame.occluders.extend(person.occluders);
            }
            frame
        })
        .collect();
    let mut names: Vec<String> = WALK_MARKERS.iter().map(|m| m.0.to_string()).collect();
    let mut radii = vec![0.007; WALK_MARKERS.len()];
    if walkers.hands {
        for side in ["L", "R"] {
            names.extend(HAND_MARKERS.iter().map(|(name, _)| format!("{side}{name}")));
            radii.extend([HAND_MARKER_RADIUS_M; HAND_MARKERS.len()]);
        }
    }
    let (marker_names, marker_radius) = if people == 1 {
        (names, radii)
    } else {
        let named = (1..=people).flat_map(|p| names.iter().map(move |n| format!("P{p}:{n}"))).collect();
        (named, radii.repeat(people))
    };
    Scene { name: "walk".into(), rate_hz, marker_names, marker_radius, frames }
}

/// Radius of the hand markers, metres.
pub const HAND_MARKER_RADIUS_M: f64 = 0.004;

/// The nine hand markers of [`Walkers::hands`], after the side's letter: name and offset in
/// the forearm frame from the wrist (x forward, y outward: the back of the hand, z up the
/// forearm). The fingers curl with the gait, moving the finger row relative to the knuckles.
const HAND_MARKERS: [(&str, [f64; 3]); 9] = [
    ("KN2", [0.0255, 0.022, -0.08]),
    ("KN3", [0.0085, 0.022, -0.08]),
    ("KN4", [-0.0085, 0.022, -0.08]),
    ("KN5", [-0.0255, 0.022, -0.08]),
    ("FG2", [0.0255, 0.02, -0.115]),
    ("FG3", [0.0085, 0.02, -0.12]),
    ("FG4", [-0.0085, 0.02, -0.115]),
    ("FG5", [-0.0255, 0.02, -0.105]),
    ("THB", [0.045, 0.0, -0.045]),
];

/// The body at one instant: segment frames from simple gait kinematics, then markers and
/// occluding capsules.
fn walk_frame(base: &Vec3, body: &Rotation3<f64>, gait: f64, hands: bool) -> Frame {
    let pitch = |a: f64| Rotation3::from_axis_angle(&Vec3::y_axis(), a);
    let pelvis_pos = base + Vec3::new(0.0, 0.0, 0.95 + 0.02 * (2.0 * gait).cos());
    let leg = |side: Side| {
        let phase = gait + if side == Side::Left { 0.0 } else { PI };
        let hip = 0.45 * phase.sin(); // flexion, rad
        let knee = 0.1 + 0.5 * (phase - 1.0).sin().max(0.0);
        let ankle = 0.15 * (phase + 0.5).sin();
        let hip_pos = pelvis_pos + body * Vec3::new(0.0, 0.09 * side.sign(), -0.05);
        let thigh = body * pitch(-hip);
        let knee_pos = hip_pos + thigh * Vec3::new(0.0, 0.0, -0.45);
        let shank = thigh * pitch(knee);
        let ankle_pos = knee_pos + shank * Vec3::new(0.0, 0.0, -0.43);
        let foot = shank * pitch(ankle);
        ((hip_pos, thigh), (knee_pos, shank), (ankle_pos, foot))
    };
    let arm = |side: Side| {
        let phase = gait + if side == Side::Left { PI } else { 0.0 };
        let shoulder_pos = pelvis_pos + body * Vec3::new(0.0, 0.19 * side.sign(), 0.5);
        let upper = body * pitch(-0.3 * phase.sin());
        let elbow_pos = shoulder_pos + upper * Vec3::new(0.0, 0.0, -0.3);
        let fore = upper * pitch(-(0.35 + 0.15 * phase.sin()));
        ((shoulder_pos, upper), (elbow_pos, fore))
    };
    let head_pos = pelvis_pos + body * Vec3::new(0.0, 0.0, 0.72);
    let frame_of = |seg: Segment| -> (Vec3, Rotation3<f64>, f64) {
        // (origin, orientation, mirror sign for y offsets)
        match seg {
            Segment::Pelvis | Segment::Torso => (pelvis_pos, *body, 1.0),
            Segment::Head => (head_pos, *body, 1.0),
            Segment::Thigh(s) => (leg(s).0.0, leg(s).0.1, s.sign()),
            Segment::Shank(s) => (leg(s).1.0, leg(s).1.1, s.sign()),
            Segment::Foot(s) => (leg(s).2.0, leg(s).2.1, s.sign()),
            Segment::UpperArm(s) => (arm(s).0.0, arm(s).0.1, s.sign()),
            Segment::Forearm(s) => (arm(s).1.0, arm(s).1.1, s.sign()),
        }
    };
    let mut markers: Vec<Option<Vec3>> = WALK_MARKERS
        .iter()
        .map(|(_, seg, off)| {
            let (origin, rot, mirror) = frame_of(*seg);
            Some(origin + rot * Vec3::new(off[0], off[1] * mirror, off[2]))
        })
        .collect();
    let hand = |side: Side| {
        let (elbow, fore) = arm(side).1;
        let wrist = elbow + fore * Vec3::new(0.0, 0.0, -0.26);
        // The fingers curl by up to 2.5 cm towards the palm, with the arm's swing.
        let curl = 0.0125 * (1.0 + (gait + if side == Side::Left { PI } else { 0.0 }).sin());
        (wrist, fore, curl)
    };
    if hands {
        for side in [Side::Left, Side::Right] {
            let (wrist, fore, curl) = hand(side);
            markers.extend(HAND_MARKERS.iter().map(|(name, off)| {
                let curled = if name.starts_with("FG") { curl } else { 0.0 };
                Some(wrist + fore * Vec3::new(off[0], (off[1] - curled) * side.sign(), off[2] + 0.5 * curled))
            }));
        }
    }
    let mut occluders = vec![
        Capsule {
            a: pelvis_pos + body * Vec3::new(0.0, 0.0, 0.1),
            b: pelvis_pos + body * Vec3::new(0.0, 0.0, 0.45),
            radius: 0.13,
        },
        Capsule { a: head_pos, b: head_pos + Vec3::new(0.0, 0.0, 0.06), radius: 0.085 },
    ];
    for side in [Side::Left, Side::Right] {
        let ((hip, _), (knee, _), (ankle, _)) = leg(side);
        let ((shoulder, _), (elbow, fore)) = arm(side);
        let wrist = elbow + fore * Vec3::new(0.0, 0.0, -0.26);
        occluders.push(Capsule { a: hip, b: knee, radius: 0.065 });
        occluders.push(Capsule { a: knee, b: ankle, radius: 0.045 });
        occluders.push(Capsule { a: shoulder, b: elbow, radius: 0.04 });
        occluders.push(Capsule { a: elbow, b: wrist, radius: 0.035 });
        if hands {
            // The palm, thinner than the markers' offset from it.
            let (wrist, fore, _) = hand(side);
            occluders.push(Capsule { a: wrist, b: wrist + fore * Vec3::new(0.0, 0.0, -0.08), radius: 0.016 });
        }
    }
    Frame { markers, occluders, normals: Vec::new() }
}

/// Motion and geometry of the paper's wind turbine (the OARRF of TU Delft: a two-bladed
/// 10 m rotor, axis 15 m up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Turbine {
    /// Rotor speed, revolutions per second.
    pub rotor_rev_per_s: f64,
    /// Nacelle yaw amplitude (it yaws clockwise and anticlockwise), degrees.
    pub yaw_amplitude_deg: f64,
    /// Period of one yaw cycle, seconds.
    pub yaw_period_s: f64,
    /// Mean flap (coning) angle of the blades and its once-per-revolution variation, degrees.
    pub flap_mean_deg: f64,
    /// See `flap_mean_deg`.
    pub flap_amplitude_deg: f64,
    /// Lead/lag amplitude (in the rotor plane, once per revolution), degrees.
    pub lead_lag_amplitude_deg: f64,
}

impl Default for Turbine {
    fn default() -> Self {
        Turbine {
            rotor_rev_per_s: 1.0,
            yaw_amplitude_deg: 30.0,
            yaw_period_s: 60.0,
            flap_mean_deg: 1.0,
            flap_amplitude_deg: 0.5,
            lead_lag_amplitude_deg: 0.3,
        }
    }
}

/// Radii of the four markers on each blade, metres (rotor radius 5 m).
pub const TURBINE_BLADE_MARKER_RADII_M: [f64; 4] = [1.7, 2.8, 3.9, 4.8];
/// Height of the tower marker, metres.
pub const TURBINE_TOWER_MARKER_HEIGHT_M: f64 = 10.0;

/// Ground truth of the turbine at one instant: blade angles as well as marker positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurbineState {
    /// The nacelle's yaw, radians.
    pub yaw_rad: f64,
    /// The rotor's angle, radians.
    pub rotor_rad: f64,
    /// Flap and lead/lag angle per blade, radians.
    pub flap_rad: [f64; 2],
    /// See `flap_rad`.
    pub lead_lag_rad: [f64; 2],
}

impl Turbine {
    /// The state at time `t` (seconds).
    pub fn state(&self, t: f64) -> TurbineState {
        let rotor = TAU * self.rotor_rev_per_s * t;
        let per_blade = |b: usize, mean: f64, amp: f64| (mean + amp * (rotor + PI * b as f64).sin()).to_radians();
        TurbineState {
            yaw_rad: self.yaw_amplitude_deg.to_radians() * (TAU * t / self.yaw_period_s).sin(),
            rotor_rad: rotor,
            flap_rad: [0, 1].map(|b| per_blade(b, self.flap_mean_deg, self.flap_amplitude_deg)),
            lead_lag_rad: [0, 1].map(|b| per_blade(b, 0.0, self.lead_lag_amplitude_deg)),
        }
    }

    /// Marker positions for a state: 4 markers on blade 0, 4 on blade 1, then the tower marker.
    pub fn markers(&self, s: &TurbineState) -> Vec<Vec3> {
        let yaw = Rotation3::from_axis_angle(&Vec3::z_axis(), s.yaw_rad);
        let hub = Vec3::new(0.0, 0.0, TURBINE_HUB_HEIGHT_M) + yaw * Vec3::new(-TURBINE_OVERHANG_M, 0.0, 0.0);
        // Rotor frame: axis along −x (upwind, towards the cameras) before yaw.
        let mut out = Vec::with_capacity(9);
        for b in 0..2 {
            let azimuth = s.rotor_rad + PI * b as f64 + s.lead_lag_rad[b];
            // Blade direction in the rotor plane (y-z), coned by the flap angle towards −x.
            let radial = Vec3::new(0.0, azimuth.cos(), azimuth.sin());
            let dir = radial * s.flap_rad[b].cos() + Vec3::new(-1.0, 0.0, 0.0) * s.flap_rad[b].sin();
            for r in TURBINE_BLADE_MARKER_RADII_M {
                out.push(hub + yaw * (dir * r));
            }
        }
        out.push(Vec3::new(-0.75, 0.0, TURBINE_TOWER_MARKER_HEIGHT_M));
        out
    }
}

/// The wind turbine seen for `n` frames at `rate_hz`; returns the scene and the states.
/// Marker diameter 22 cm (the paper's).
pub fn turbine_scene(turbine: &Turbine, n: usize, rate_hz: f64) -> (Scene, Vec<TurbineState>) {
    let states: Vec<TurbineState> = (0..n).map(|i| turbine.state(i as f64 / rate_hz)).collect();
    let frames = states
        .iter()
        .map(|s| {
            let yaw = Rotation3::from_axis_angle(&Vec3::z_axis(), s.yaw_rad);
            // The tower marker is a flat disc on the tower facing −x; the blades' are spheres.
            let mut normals = vec![None; 8];
            normals.push(Some(Vec3::new(-1.0, 0.0, 0.0)));
            Frame {
                markers: turbine.markers(s).into_iter().map(Some).collect(),
                occluders: vec![
                    Capsule { a: Vec3::zeros(), b: Vec3::new(0.0, 0.0, TURBINE_HUB_HEIGHT_M), radius: 0.6 },
                    Capsule {
                        a: Vec3::new(0.0, 0.0, TURBINE_HUB_HEIGHT_M)
                            + yaw * Vec3::new(-TURBINE_OVERHANG_M + 0.4, 0.0, 0.0),
                        b: Vec3::new(0.0, 0.0, TURBINE_HUB_HEIGHT_M) + yaw * Vec3::new(1.5, 0.0, 0.0),
                        radius: 0.7,
                    },
                ],
                normals,
            }
        })
        .collect();
    let mut names: Vec<String> = (0..2).flat_map(|b| (0..4).map(move |m| format!("B{b}M{m}"))).collect();
    names.push("TOWER".into());
    (Scene { name: "turbine".into(), rate_hz, marker_names: names, marker_radius: vec![0.11; 9], frames }, states)
}
