//! A wand too large to solve whole from its start (a studio's tens of cameras × tens of
//! thousands of frames): the frames its cameras are first solved from, and the fit of the
//! others to those cameras before every frame is solved together.

use super::{Camera, Screening, StickObservation, StickPose, Vec3, Vector2, lsq, tangent_basis};

/// Camera pairs summed over a problem's frames (a frame's share of a Gauss–Newton step's
/// Schur complement grows with the pairs of cameras that see it) above which the cameras
/// are solved from a selection of the frames: a studio's 40 cameras × 30,000 frames are
/// about 22 M pairs, the PRIMAS rig's 6 × 3,000 about 60,000.
pub const SOLVE_CAMERA_PAIRS: usize = 150_000;

/// For a problem above [`SOLVE_CAMERA_PAIRS`], the frames to solve the cameras from: taken
/// in bit-reversed order (every prefix spread evenly over the recording), a frame joins
/// while one of its cameras has fewer than a quota, the largest quota whose frames stay
/// within the budget; `must` frames always join. `None`: solve every frame.
pub(super) fn select_frames(
    kept: &[(usize, StickObservation)],
    stick_of_frame: &[Option<usize>],
    n_cams: usize,
    must: &[usize],
) -> Option<Vec<bool>> {
    let n_frames = stick_of_frame.len();
    let mut cams: Vec<Vec<usize>> = vec![Vec::new(); n_frames];
    for (_, o) in kept.iter().filter(|(_, o)| stick_of_frame[o.frame].is_some()) {
        cams[o.frame].push(o.camera);
    }
    for c in &mut cams {
        c.sort_unstable();
        c.dedup();
    }
    let pairs = |f: usize| cams[f].len() * (cams[f].len() + 1) / 2;
    if (0..n_frames).map(pairs).sum::<usize>() <= SOLVE_CAMERA_PAIRS {
        return None;
    }
    let bits = usize::BITS - n_frames.leading_zeros();
    let order: Vec<usize> =
        (0..1usize << bits).map(|i| i.reverse_bits() >> (usize::BITS - bits)).filter(|&f| f < n_frames).collect();
    let select = |quota: usize| -> (Vec<bool>, usize) {
        let mut count = vec![0usize; n_cams];
        let mut chosen = vec![false; n_frames];
        let mut cost = 0;
        for &f in must.iter().chain(&order) {
            if f >= n_frames || chosen[f] || cams[f].is_empty() {
                continue;
            }
            if must.contains(&f) || cams[f].iter().any(|&c| count[c] < quota) {
                chosen[f] = true;
                cost += pairs(f);
                for &c in &cams[f] {
                    count[c] += 1;
                }
            }
        }
        (chosen, cost)
    };
    let (mut lo, mut hi) = (1, n_frames);
    while lo < hi {
        let mid = lo + (hi - lo).div_ceil(2);
        if select(mid).1 <= SOLVE_CAMERA_PAIRS {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    Some(select(lo).0)
}

/// A frame fitted to solved cameras: its index, its stick, and each of its observations
/// (input index, observation, whether it is an outlier).
pub(super) type FittedFrame = (usize, StickPose, Vec<(usize, StickObservation, bool)>);

/// The frames a large problem's solve left out ([`select_frames`]), each fitted to the
/// solved cameras: its initial stick fitted with a Huber loss at 1.5 σ of the solve; its
/// observations beyond their camera's outlier distance set aside and the stick fitted again
/// without them. A frame whose kept markers no longer determine its stick (two markers of
/// two views, one for a single marker) is dropped. Swapped ends are not looked for here:
/// both ends of a camera's swapped view are set aside.
pub(super) fn fit_left_frames(
    cameras: &[Camera],
    left: Vec<(usize, StickObservation)>,
    initial_stick: &[Option<StickPose>],
    distances: &[f64],
    screen: &Screening,
) -> Vec<FittedFrame> {
    let Some(&filler) = left.first() else { return Vec::new() };
    // Grouped by frame, in input order within each (a counting sort).
    let n_frames = initial_stick.len();
    let mut starts = vec![0usize; n_frames + 1];
    for (_, o) in &left {
        starts[o.frame + 1] += 1;
    }
    for f in 0..n_frames {
        starts[f + 1] += starts[f];
    }
    let mut next = starts.clone();
    let mut grouped = vec![filler; left.len()];
    for &(i, o) in &left {
        grouped[next[o.frame]] = (i, o);
        next[o.frame] += 1;
    }
    drop(left);
    let frames: Vec<&[(usize, StickObservation)]> =
        (0..n_frames).filter(|&f| starts[f + 1] > starts[f]).map(|f| &grouped[starts[f]..starts[f + 1]]).collect();
    let point_only = distances.len() == 1;
    let huber = (1.5 * screen.sigma).max(1e-6);
    let fit = |start: StickPose, views: &[&(usize, StickObservation)]| {
        let views: Vec<(usize, f64, Vector2<f64>)> =
            views.iter().map(|(_, o)| (o.camera, distances[o.marker], o.pixel)).collect();
        fit_stick_to_cameras(cameras, &views, start, point_only, huber)
    };
    let beyond = |stick: &StickPose, o: &StickObservation| {
        let threshold = screen.thresholds.get(o.camera).copied().unwrap_or(f64::INFINITY);
        cameras[o.camera].project(&stick.marker(distances[o.marker])).is_none_or(|p| (p - o.pixel).norm() > threshold)
    };
    lsq::chunked(frames.len(), |range| {
        let mut out = Vec::new();
        for members in &frames[range] {
            let frame = members[0].1.frame;
            let all: Vec<&(usize, StickObservation)> = members.iter().collect();
            let Some(first) = initial_stick[frame].and_then(|s| fit(s, &all)) else { continue };
            let outlier: Vec<bool> = members.iter().map(|(_, o)| beyond(&first, o)).collect();
            let good: Vec<&(usize, StickObservation)> =
                all.iter().zip(&outlier).filter(|(_, bad)| !**bad).map(|(v, _)| *v).collect();
            let stick = if good.len() == all.len() { Some(first) } else { fit(first, &good) };
            let mut seen = vec![0usize; distances.len()];
            for (_, o) in &good {
                seen[o.marker] += 1;
            }
            let needed = if point_only { 1 } else { 2 };
            if let Some(stick) = stick.filter(|_| seen.iter().filter(|&&n| n >= 2).count() >= needed) {
                let views = members.iter().zip(&outlier).map(|(&(i, o), &bad)| (i, o, bad)).collect();
                out.push((frame, stick, views));
            }
        }
        out
    })
    .into_iter()
    .flatten()
    .collect()
}

/// Gauss–Newton steps of [`fit_stick_to_cameras`] at most: from a start a few centimetres
/// off, a stick seen by calibrated cameras is converged within three (the joint solve
/// that follows polishes it).
const FIT_STICK_STEPS: usize = 3;

/// One stick (or point) fitted to held cameras: damped Gauss–Newton on its five (three)
/// parameters, Huber weights at `huber` px, each step kept only if it lowers the cost (the
/// pass that prices a step also linearises at it).
/// `views`: (camera, distance along the stick, pixel). `None` if no view projects.
fn fit_stick_to_cameras(
    cameras: &[Camera],
    views: &[(usize, f64, Vector2<f64>)],
    start: StickPose,
    point_only: bool,
    huber: f64,
) -> Option<StickPose> {
    type Normal = (f64, nalgebra::SMatrix<f64, 5, 5>, nalgebra::SVector<f64, 5>);
    let dims = if point_only { 3 } else { 5 };
    // One pass over the views: the robust cost and the normal equations at `stick`.
    let evaluate = |stick: &StickPose| -> Option<Normal> {
        let basis = tangent_basis(&stick.direction);
        let (mut cost, mut jtj, mut jtr) =
            (0.0, nalgebra::SMatrix::<f64, 5, 5>::zeros(), nalgebra::SVector::<f64, 5>::zeros());
        for (c, d, px) in views {
            let (pixel, d_point) = cameras[*c].project_with_point_jacobian(&stick.marker(*d))?;
            let r = px - pixel;
            let s = r.norm();
            let (rho, w) = if s <= huber { (s * s, 1.0) } else { (2.0 * huber * s - huber * huber, huber / s) };
            cost += rho;
            let mut j = nalgebra::SMatrix::<f64, 2, 5>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&d_point);
            if !point_only {
                for (k, b) in basis.iter().enumerate() {
                    j.set_column(3 + k, &(d_point * (b * *d)));
                }
            }
            jtj += j.transpose() * j * w;
            jtr += j.transpose() * r * w;
        }
        for i in dims..5 {
            jtj[(i, i)] = 1.0;
        }
        Some((cost, jtj, jtr))
    };
    let (mut stick, mut damping) = (start, 1e-6);
    let (mut current, mut jtj, mut jtr) = evaluate(&start)?;
    for _ in 0..FIT_STICK_STEPS {
        let mut improved = false;
        while damping < 1e6 {
            let mut a = jtj;
            for i in 0..dims {
                a[(i, i)] += damping * jtj[(i, i)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|f| f.solve(&jtr)) else { break };
            let mut next = stick;
            next.origin += Vec3::new(step[0], step[1], step[2]);
            if !point_only {
                let basis = tangent_basis(&stick.direction);
                next.direction = (stick.direction + basis[0] * step[3] + basis[1] * step[4]).normalize();
            }
            match evaluate(&next) {
                Some((c, j, r)) if c < current => {
                    improved = c < current * (1.0 - 1e-9);
                    (stick, current, jtj, jtr, damping) = (next, c, j, r, (damping * 0.1).max(1e-9));
                    break;
                }
                _ => damping *= 10.0,
            }
        }
        if !improved {
            break;
        }
    }
    Some(stick)
}
