//! Rigid bodies: a body's pose (6DOF) from any subset of its markers.
//!
//! The pose starts from the weighted Kabsch solution (SVD of the weighted cross-covariance,
//! with the determinant fixed so that a mirror image is never returned), then Gauss–Newton
//! on the markers' full triangulation covariances refines it. The inverse of the normal
//! matrix is the pose covariance, so a pose is as trustworthy as the points it came from.

use nalgebra::{Matrix3, Matrix6, Rotation3, SMatrix, Vector3, Vector6};
use primas_calib::Vec3;

/// A body's pose: `world = rotation · local + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Body directions into the world.
    pub rotation: Rotation3<f64>,
    /// The body origin in the world.
    pub translation: Vec3,
}

impl Pose {
    /// The body frame on the world frame.
    pub fn identity() -> Self {
        Pose { rotation: Rotation3::identity(), translation: Vec3::zeros() }
    }

    /// A point of the body in world coordinates.
    pub fn apply(&self, local: &Vec3) -> Vec3 {
        self.rotation * local + self.translation
    }

    /// The rotation as a unit quaternion `[x, y, z, w]` (Foxglove's and QTM's order).
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let q = nalgebra::UnitQuaternion::from_rotation_matrix(&self.rotation);
        [q.i, q.j, q.k, q.w]
    }

    /// Angles in degrees of the rotation `Rx(a) · Ry(b) · Rz(c)`: rotations about the body's
    /// own x, then y, then z axes (QTM's default "roll, pitch, yaw" convention).
    pub fn euler_xyz_deg(&self) -> [f64; 3] {
        let m = self.rotation.matrix();
        // R = Rx(a) Ry(b) Rz(c): m[(0,2)] = sin b, m[(1,2)] = -sin a cos b, m[(2,2)] = cos a cos b,
        // m[(0,1)] = -cos b sin c, m[(0,0)] = cos b cos c.
        let b = m[(0, 2)].clamp(-1.0, 1.0).asin();
        let (a, c) = if m[(0, 2)].abs() < 1.0 - 1e-12 {
            ((-m[(1, 2)]).atan2(m[(2, 2)]), (-m[(0, 1)]).atan2(m[(0, 0)]))
        } else {
            // Gimbal lock: only a ± c is defined; put it all in a.
            (m[(2, 1)].atan2(m[(1, 1)]), 0.0)
        };
        [a.to_degrees(), b.to_degrees(), c.to_degrees()]
    }
}

/// Why a pose could not be found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RigidError {
    /// Fewer than three of the body's markers seen (how many).
    #[error("a body's pose needs 3 or more of its markers, {0} seen")]
    TooFewMarkers(usize),
    /// The seen markers lie (nearly) on one line.
    #[error("the body's seen markers are (nearly) on one line: the rotation about it is unknown")]
    Collinear,
    /// The observations do not match the body's markers in number.
    #[error("the body has {model} markers but {observed} observations were given")]
    Mismatch {
        /// The body's markers.
        model: usize,
        /// Observations given.
        observed: usize,
    },
}

/// A body's pose in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyFit {
    /// The fitted pose.
    pub pose: Pose,
    /// Covariance of `[δθx, δθy, δθz, δtx, δty, δtz]`: a small rotation about world axes
    /// through the body origin (rad), then the translation (world units).
    pub covariance: Matrix6<f64>,
    /// Per body marker: distance of the observed point from the fitted model, `None` where
    /// the marker was not seen.
    pub residuals: Vec<Option<f64>>,
    /// RMS of the residuals of the markers used.
    pub rms: f64,
    /// Markers the fit used.
    pub markers_used: usize,
}

impl BodyFit {
    /// The covariance the markers' own scatter about the body implies, for markers whose
    /// covariance was not known (fitted with unit covariances): `covariance · σ̂²` with
    /// `σ̂² = Σ r² / (3n − 6)`. `None` with three markers (no redundancy to estimate σ̂ from).
    pub fn a_posteriori_covariance(&self) -> Option<Matrix6<f64>> {
        let n = self.markers_used;
        (n > 3).then(|| self.covariance * (self.rms * self.rms * n as f64 / (3 * n - 6) as f64))
    }
}

/// Weighted Kabsch: the proper rotation and translation taking `local[i]` nearest to
/// `world[i]` in the weighted least-squares sense.
pub fn kabsch(local: &[Vec3], world: &[Vec3], weights: &[f64]) -> Result<Pose, RigidError> {
    let n = local.len().min(world.len()).min(weights.len());
    if n < 3 {
        return Err(RigidError::TooFewMarkers(n));
    }
    let total: f64 = weights[..n].iter().sum();
    let mean = |v: &[Vec3]| v[..n].iter().zip(weights).fold(Vec3::zeros(), |s, (p, w)| s + p * *w) / total;
    let (cl, cw) = (mean(local), mean(world));
    let mut h = Matrix3::zeros();
    for i in 0..n {
        h += (local[i] - cl) * (world[i] - cw).transpose() * weights[i];
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else { return Err(RigidError::Collinear) };
    let s = svd.singular_values;
    let mut sorted = [s[0], s[1], s[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    if sorted[1] <= 1e-9 * sorted[0].max(f64::MIN_POSITIVE) {
        return Err(RigidError::Collinear);
    }
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    Ok(Pose { rotation, translation: cw - rotation * cl })
}

/// The pose of a body whose markers sit at `model[i]` in the body frame, from
/// `observed[i]` = marker i's measured position and covariance (`None` where not seen).
pub fn fit_body(model: &[Vec3], observed: &[Option<(Vec3, Matrix3<f64>)>]) -> Result<BodyFit, RigidError> {
    if model.len() != observed.len() {
        return Err(RigidError::Mismatch { model: model.len(), observed: observed.len() });
    }
    let seen: Vec<(usize, Vec3, Matrix3<f64>)> =
        observed.iter().enumerate().filter_map(|(i, o)| o.map(|(p, c)| (i, p, c))).collect();
    let local: Vec<Vec3> = seen.iter().map(|s| model[s.0]).collect();
    let world: Vec<Vec3> = seen.iter().map(|s| s.1).collect();
    // Kabsch weights: the inverse of each point's mean variance.
    let weights: Vec<f64> = seen.iter().map(|s| 3.0 / s.2.trace().max(1e-18)).collect();
    let mut pose = kabsch(&local, &world, &weights)?;
    let info_of: Vec<Matrix3<f64>> =
        seen.iter().map(|s| s.2.try_inverse().unwrap_or_else(|| Matrix3::identity() * weights[0])).collect();
    let mut normal = Matrix6::zeros();
    for _ in 0..4 {
        normal = Matrix6::zeros();
        let mut rhs = Vector6::zeros();
        for ((l, w), info) in local.iter().zip(&world).zip(&info_of) {
            let q = pose.rotation * l;
            let j = jacobian(&q);
            let r = w - (q + pose.translation);
            normal += j.transpose() * info * j;
            rhs += j.transpose() * info * r;
        }
        let Some(step) = normal.try_inverse().map(|inv| inv * rhs) else { return Err(RigidError::Collinear) };
        let dtheta = Vector3::new(step[0], step[1], step[2]);
        pose.rotation = Rotation3::new(dtheta) * pose.rotation;
        pose.translation += Vector3::new(step[3], step[4], step[5]);
        if step.amax() < 1e-13 {
            break;
        }
    }
    let covariance = normal.try_inverse().ok_or(RigidError::Collinear)?;
    let mut residuals = vec![None; model.len()];
    let mut sum2 = 0.0;
    for s in &seen {
        let e = (pose.apply(&model[s.0]) - s.1).norm();
        residuals[s.0] = Some(e);
        sum2 += e * e;
    }
    Ok(BodyFit { pose, covariance, residuals, rms: (sum2 / seen.len() as f64).sqrt(), markers_used: seen.len() })
}

/// A body whose markers lie on one line (a turbine blade's, a wand's): five degrees of
/// freedom, the roll about the line being unobservable.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisFit {
    /// The point of the line at body coordinate 0.
    pub origin: Vec3,
    /// Unit direction of increasing body coordinate.
    pub direction: Vec3,
    /// Covariance of `[δorigin (3), δdirection (2)]`, the direction's two components along
    /// `basis[0]` and `basis[1]` (unit vectors normal to it).
    pub covariance: SMatrix<f64, 5, 5>,
    /// Unit vectors normal to `direction`, the covariance's direction axes.
    pub basis: [Vec3; 2],
    /// RMS distance of the markers used from the fitted line, world units.
    pub rms: f64,
    /// Markers the fit used.
    pub markers_used: usize,
}

impl AxisFit {
    /// Standard deviation of the direction's angle about each basis vector's normal, rad.
    pub fn direction_sd(&self) -> [f64; 2] {
        [self.covariance[(3, 3)].sqrt(), self.covariance[(4, 4)].sqrt()]
    }
}

/// The line of a body whose markers sit at coordinates `along[i]` on it (e.g. their radii on
/// a blade), from `observed[i]` = marker i's position and covariance (`None` where not
/// seen): least squares to start, then Gauss–Newton on the full covariances; the inverse
/// normal matrix is the covariance. Two or more markers at different coordinates.
pub fn fit_axis(along: &[f64], observed: &[Option<(Vec3, Matrix3<f64>)>]) -> Result<AxisFit, RigidError> {
    if along.len() != observed.len() {
        return Err(RigidError::Mismatch { model: along.len(), observed: observed.len() });
    }
    let seen: Vec<(f64, Vec3, Matrix3<f64>)> =
        along.iter().zip(observed).filter_map(|(s, o)| o.map(|(p, c)| (*s, p, c))).collect();
    if seen.len() < 2 {
        return Err(RigidError::TooFewMarkers(seen.len()));
    }
    let n = seen.len() as f64;
    let mean_s = seen.iter().map(|x| x.0).sum::<f64>() / n;
    let mean_p = seen.iter().map(|x| x.1).sum::<Vec3>() / n;
    let spread: f64 = seen.iter().map(|x| (x.0 - mean_s).powi(2)).sum();
    if spread <= 1e-18 {
        return Err(RigidError::Collinear);
    }
    let mut direction = (seen.iter().map(|x| (x.1 - mean_p) * (x.0 - mean_s)).sum::<Vec3>() / spread).normalize();
    let mut origin = mean_p - direction * mean_s;
    let info: Vec<Matrix3<f64>> = seen.iter().map(|x| x.2.try_inverse().unwrap_or_else(Matrix3::identity)).collect();
    let basis_of = |d: &Vec3| {
        let helper = if d.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
        let u = d.cross(&helper).normalize();
        [u, d.cross(&u)]
    };
    for _ in 0..5 {
        let [u, v] = basis_of(&direction);
        let mut normal = SMatrix::<f64, 5, 5>::zeros();
        let mut rhs = SMatrix::<f64, 5, 1>::zeros();
        for ((s, p, _), w) in seen.iter().zip(&info) {
            let mut j = SMatrix::<f64, 3, 5>::zeros();
            j.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
            j.fixed_view_mut::<3, 1>(0, 3).copy_from(&(u * *s));
            j.fixed_view_mut::<3, 1>(0, 4).copy_from(&(v * *s));
            let r = p - (origin + direction * *s);
            normal += j.transpose() * w * j;
            rhs += j.transpose() * w * r;
        }
        let Some(step) = normal.try_inverse().map(|inv| inv * rhs) else { return Err(RigidError::Collinear) };
        origin += Vec3::new(step[0], step[1], step[2]);
        direction = (direction + u * step[3] + v * step[4]).normalize();
        if step.amax() < 1e-14 {
            break;
        }
    }
    let basis = basis_of(&direction);
    // The covariance in the final basis (one more normal matrix there).
    let mut normal_final = SMatrix::<f64, 5, 5>::zeros();
    for ((s, _, _), w) in seen.iter().zip(&info) {
        let mut j = SMatrix::<f64, 3, 5>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
        j.fixed_view_mut::<3, 1>(0, 3).copy_from(&(basis[0] * *s));
        j.fixed_view_mut::<3, 1>(0, 4).copy_from(&(basis[1] * *s));
        normal_final += j.transpose() * w * j;
    }
    let covariance = normal_final.try_inverse().ok_or(RigidError::Collinear)?;
    let rms = (seen.iter().map(|(s, p, _)| (p - (origin + direction * *s)).norm_squared()).sum::<f64>() / n).sqrt();
    Ok(AxisFit { origin, direction, covariance, basis, rms, markers_used: seen.len() })
}

/// `d(R·l + t)/d[δθ, δt]` at `q = R·l`: `[-[q]×, I]`.
fn jacobian(q: &Vec3) -> SMatrix<f64, 3, 6> {
    let mut j = SMatrix::<f64, 3, 6>::zeros();
    let skew = q.cross_matrix();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew));
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
    j
}

/// The angle of the rotation between two poses, radians.
pub fn rotation_angle_between(a: &Pose, b: &Pose) -> f64 {
    (a.rotation.inverse() * b.rotation).angle()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn body() -> Vec<Vec3> {
        vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.12, 0.0, 0.0),
            Vec3::new(0.0, 0.08, 0.0),
            Vec3::new(0.03, 0.02, 0.06),
        ]
    }

    #[test]
    fn kabsch_recovers_an_exact_pose_and_never_a_mirror() {
        let model = body();
        let truth =
            Pose { rotation: Rotation3::from_euler_angles(0.3, -1.1, 2.0), translation: Vec3::new(1.0, -2.0, 0.5) };
        let world: Vec<Vec3> = model.iter().map(|p| truth.apply(p)).collect();
        let pose = kabsch(&model, &world, &[1.0; 4]).unwrap();
        assert!(rotation_angle_between(&pose, &truth) < 1e-12);
        assert!((pose.translation - truth.translation).norm() < 1e-12);
        // A mirror image of the body: the best proper rotation, not a reflection.
        let mirrored: Vec<Vec3> = world.iter().map(|p| Vec3::new(-p.x, p.y, p.z)).collect();
        let m = kabsch(&model, &mirrored, &[1.0; 4]).unwrap();
        assert!((m.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!(matches!(kabsch(&model[..2], &world[..2], &[1.0; 2]), Err(RigidError::TooFewMarkers(2))));
        let line = [Vec3::zeros(), Vec3::x(), Vec3::x() * 2.0];
        assert_eq!(kabsch(&line, &line, &[1.0; 3]), Err(RigidError::Collinear));
    }

    #[test]
    fn pose_covariance_predicts_the_error() {
        let model = body();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut sum, mut n) = (0.0, 0);
        for _ in 0..2000 {
            let truth = Pose {
                rotation: Rotation3::from_euler_angles(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-1.5..1.5),
                    rng.random_range(-3.0..3.0),
                ),
                translation: Vec3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), 1.0),
            };
            // Anisotropic noise, as triangulation gives it (depth worse than lateral).
            let cov: Matrix3<f64> = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 9e-6));
            let observed: Vec<Option<(Vec3, Matrix3<f64>)>> = model
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    if i == 3 && rng.random_bool(0.5) {
                        return None; // any subset of three or more
                    }
                    let e = Vec3::from_fn(|k, _| {
                        let s: f64 = StandardNormal.sample(&mut rng);
                        s * cov[(k, k)].sqrt()
                    });
                    Some((truth.apply(p) + e, cov))
                })
                .collect();
            let fit = fit_body(&model, &observed).unwrap();
            let dr = (fit.pose.rotation * truth.rotation.inverse()).scaled_axis();
            let dt = fit.pose.translation - truth.translation;
            let e = Vector6::new(dr.x, dr.y, dr.z, dt.x, dt.y, dt.z);
            sum += (e.transpose() * fit.covariance.try_inverse().unwrap() * e)[(0, 0)] / 6.0;
            n += 1;
        }
        let rms = (sum / f64::from(n)).sqrt();
        assert!((0.9..1.1).contains(&rms), "normalised pose error RMS {rms}");
    }

    #[test]
    fn axis_covariance_predicts_the_error() {
        let along = [1.7, 2.8, 3.9, 4.8];
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (mut sum, mut n) = (0.0, 0);
        for _ in 0..2000 {
            let d = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                .normalize();
            let o = Vec3::new(0.0, 0.0, 15.0);
            let cov: Matrix3<f64> = Matrix3::from_diagonal(&Vector3::new(4e-6, 4e-6, 1e-4));
            let observed: Vec<Option<(Vec3, Matrix3<f64>)>> = along
                .iter()
                .map(|s| {
                    let e = Vec3::from_fn(|k, _| {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        z * cov[(k, k)].sqrt()
                    });
                    Some((o + d * *s + e, cov))
                })
                .collect();
            let fit = fit_axis(&along, &observed).unwrap();
            let dd = fit.direction - d;
            let e = SMatrix::<f64, 5, 1>::from_column_slice(&[
                fit.origin.x - o.x,
                fit.origin.y - o.y,
                fit.origin.z - o.z,
                dd.dot(&fit.basis[0]),
                dd.dot(&fit.basis[1]),
            ]);
            sum += (e.transpose() * fit.covariance.try_inverse().unwrap() * e)[(0, 0)] / 5.0;
            n += 1;
        }
        let rms = (sum / f64::from(n)).sqrt();
        assert!((0.9..1.1).contains(&rms), "normalised axis error RMS {rms}");
        assert_eq!(fit_axis(&[1.0], &[Some((Vec3::zeros(), Matrix3::identity()))]), Err(RigidError::TooFewMarkers(1)));
    }

    #[test]
    fn euler_angles_follow_the_body_axes() {
        let (a, b, c) = (0.2_f64, -0.4_f64, 1.1_f64);
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), a)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), b)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), c);
        let e = Pose { rotation: r, translation: Vec3::zeros() }.euler_xyz_deg();
        for (got, want) in e.iter().zip([a, b, c]) {
            assert!((got - want.to_degrees()).abs() < 1e-9, "{e:?}");
        }
    }
}
