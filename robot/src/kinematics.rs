//! Wheeled-base kinematics: body twist ↔ wheel speeds for 4-wheel omni (X), 3-wheel omni,
//! mecanum and differential drives, the least-squares forward solution with its residual (for
//! slip detection), and wheel-noise propagation into the twist covariance. Sans-IO.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use swarm_protocols::Pose2;

/// A velocity of the base in its own frame (`base_link`, REP-103).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyTwist {
    /// Forward speed, m/s.
    pub vx_m_s: f64,
    /// Leftward speed, m/s.
    pub vy_m_s: f64,
    /// Turn rate, rad/s, counter-clockwise.
    pub omega_rad_s: f64,
}

impl BodyTwist {
    /// The twist (vx, vy, ω).
    pub const fn new(vx_m_s: f64, vy_m_s: f64, omega_rad_s: f64) -> Self {
        Self { vx_m_s, vy_m_s, omega_rad_s }
    }

    /// The mean twist of a body that moved by `motion` (`start_from_end`) in `dt_s` seconds, to
    /// first order: the motion divided by the time.
    pub fn covering(motion: &Pose2, dt_s: f64) -> Self {
        Self::new(motion.x / dt_s, motion.y / dt_s, motion.theta / dt_s)
    }

    /// (vx, vy, ω).
    pub fn to_vector(self) -> Vector3<f64> {
        Vector3::new(self.vx_m_s, self.vy_m_s, self.omega_rad_s)
    }

    /// From (vx, vy, ω).
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self::new(v[0], v[1], v[2])
    }
}

/// What went wrong building or using a drive model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// A geometric parameter is not a positive, finite length.
    #[error("{name} must be a positive finite length in metres, got {value}")]
    BadGeometry {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The number of wheel speeds given differs from the number of wheels.
    #[error("expected {expected} wheel speeds, got {got}")]
    WheelCount {
        /// Wheels of the drive.
        expected: usize,
        /// Speeds given.
        got: usize,
    },
}

/// The kind of base, which decides which twists it can make.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveKind {
    /// Four omni wheels at 45°, 135°, 225°, 315° (seed 003's robot).
    Omni4X,
    /// Three omni wheels at 90°, 210°, 330°.
    Omni3,
    /// Four mecanum wheels with 45° rollers in the usual X pattern seen from above.
    Mecanum,
    /// Two wheels on one axle: no sideways motion (vy = 0).
    Differential,
}

/// A wheeled base as a linear map: wheel angular speeds (rad/s) = `J` · (vx, vy, ω).
#[derive(Debug, Clone)]
pub struct Drive {
    kind: DriveKind,
    wheel_from_body: DMatrix<f64>,
    body_from_wheel: DMatrix<f64>,
}

fn positive(name: &'static str, value: f64) -> Result<f64, KinematicsError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(KinematicsError::BadGeometry { name, value })
    }
}

/// Singular values below this (relative to the largest) count as zero in the pseudo-inverse.
const PSEUDO_INVERSE_EPS: f64 = 1e-12;

/// Wheel radius of seed 003's robot (omni wheels on AX-12W servos), metres.
pub const SEED_003_WHEEL_RADIUS_M: f64 = 0.029;
/// Its centre-to-wheel distance, metres.
pub const SEED_003_CENTRE_TO_WHEEL_M: f64 = 0.075;

impl Drive {
    fn from_rows(kind: DriveKind, rows: &[[f64; 3]]) -> Self {
        let wheel_from_body = DMatrix::from_fn(rows.len(), 3, |i, j| rows[i][j]);
        let largest = wheel_from_body.norm();
        // A valid geometry always has a pseudo-inverse; the fallback is never reached.
        let body_from_wheel = wheel_from_body
            .clone()
            .pseudo_inverse(PSEUDO_INVERSE_EPS * largest)
            .unwrap_or_else(|_| DMatrix::zeros(3, rows.len()));
        Self { kind, wheel_from_body, body_from_wheel }
    }

    /// Omni wheels of radius `wheel_radius_m` at `angles_rad` around the centre, each
    /// `centre_to_wheel_m` from it, rolling tangentially (counter-clockwise positive):
    /// `r·ωᵢ = −sin αᵢ·vx + cos αᵢ·vy + R·ω`.
    fn omni(
        kind: DriveKind,
        wheel_radius_m: f64,
        centre_to_wheel_m: f64,
        angles_rad: &[f64],
    ) -> Result<Self, KinematicsError> {
        let r = positive("wheel_radius_m", wheel_radius_m)?;
        let big_r = positive("centre_to_wheel_m", centre_to_wheel_m)?;
        let rows: Vec<[f64; 3]> = angles_rad.iter().map(|a| [-a.sin() / r, a.cos() / r, big_r / r]).collect();
        Ok(Self::from_rows(kind, &rows))
    }

    /// Seed 003's base: four omni wheels at 45°, 135°, 225°, 315°.
    pub fn omni4_x(wheel_radius_m: f64, centre_to_wheel_m: f64) -> Result<Self, KinematicsError> {
        let angles: Vec<f64> = [45.0f64, 135.0, 225.0, 315.0].iter().map(|d| d.to_radians()).collect();
        Self::omni(DriveKind::Omni4X, wheel_radius_m, centre_to_wheel_m, &angles)
    }

    /// Three omni wheels at 90°, 210°, 330°.
    pub fn omni3(wheel_radius_m: f64, centre_to_wheel_m: f64) -> Result<Self, KinematicsError> {
        let angles: Vec<f64> = [90.0f64, 210.0, 330.0].iter().map(|d| d.to_radians()).collect();
        Self::omni(DriveKind::Omni3, wheel_radius_m, centre_to_wheel_m, &angles)
    }

    /// Mecanum wheels, front-left, front-right, rear-left, rear-right, at (±`half_length_m`,
    /// ±`half_width_m`): `r·ω = vx ∓ vy ∓ (a + b)·ω` in the usual sign pattern.
    pub fn mecanum(wheel_radius_m: f64, half_length_m: f64, half_width_m: f64) -> Result<Self, KinematicsError> {
        let r = positive("wheel_radius_m", wheel_radius_m)?;
        let k = positive("half_length_m", half_length_m)? + positive("half_width_m", half_width_m)?;
        let rows = [
            [1.0 / r, -1.0 / r, -k / r],
            [1.0 / r, 1.0 / r, k / r],
            [1.0 / r, 1.0 / r, -k / r],
            [1.0 / r, -1.0 / r, k / r],
        ];
        Ok(Self::from_rows(DriveKind::Mecanum, &rows))
    }

    /// Left and right wheels `half_track_m` either side of the centre.
    pub fn differential(wheel_radius_m: f64, half_track_m: f64) -> Result<Self, KinematicsError> {
        let r = positive("wheel_radius_m", wheel_radius_m)?;
        let b = positive("half_track_m", half_track_m)?;
        Ok(Self::from_rows(DriveKind::Differential, &[[1.0 / r, 0.0, -b / r], [1.0 / r, 0.0, b / r]]))
    }

    /// The kind of base.
    pub fn kind(&self) -> DriveKind {
        self.kind
    }

    /// Number of wheels.
    pub fn wheel_count(&self) -> usize {
        self.wheel_from_body.nrows()
    }

    /// The same drive with only the wheels `keep` (indices, in that order), when they still
    /// determine every motion the full drive can make (a wheel whose encoder is not tracked is
    /// left out of the odometry); `None` when they do not.
    pub fn with_wheels(&self, keep: &[usize]) -> Option<Drive> {
        if keep.len() < self.rank() || keep.iter().any(|&i| i >= self.wheel_count()) {
            return None;
        }
        let rows: Vec<[f64; 3]> = keep
            .iter()
            .map(|&i| [self.wheel_from_body[(i, 0)], self.wheel_from_body[(i, 1)], self.wheel_from_body[(i, 2)]])
            .collect();
        let sub = Drive::from_rows(self.kind, &rows);
        let largest = self.wheel_from_body.norm();
        let rank = sub
            .wheel_from_body
            .clone()
            .svd(false, false)
            .singular_values
            .iter()
            .filter(|&&v| v > 1e-9 * largest)
            .count();
        (rank >= self.rank()).then_some(sub)
    }

    /// The same drive with wheel `i`'s radius scaled by `factors[i]` (a calibrated robot whose
    /// wheels roll a little larger or smaller than the nominal radius).
    pub fn with_radius_factors(&self, factors: &[f64]) -> Result<Drive, KinematicsError> {
        if factors.len() != self.wheel_count() {
            return Err(KinematicsError::WheelCount { expected: self.wheel_count(), got: factors.len() });
        }
        let mut rows = Vec::with_capacity(factors.len());
        for (i, &f) in factors.iter().enumerate() {
            let f = positive("wheel radius factor", f)?;
            rows.push([0, 1, 2].map(|j| self.wheel_from_body[(i, j)] / f));
        }
        Ok(Drive::from_rows(self.kind, &rows))
    }

    /// The row of wheel `i`: its angular speed per unit of body twist (vx, vy, ω).
    pub fn wheel_row(&self, i: usize) -> Option<[f64; 3]> {
        (i < self.wheel_count()).then(|| [0, 1, 2].map(|j| self.wheel_from_body[(i, j)]))
    }

    /// Whether the base can make this twist (a differential base cannot move sideways).
    pub fn can_make(&self, twist: &BodyTwist) -> bool {
        self.kind != DriveKind::Differential || twist.vy_m_s == 0.0
    }

    /// Inverse kinematics: the wheel angular speeds (rad/s) that make `twist`. For a
    /// differential base the sideways part of the twist is ignored.
    pub fn inverse(&self, twist: &BodyTwist) -> Vec<f64> {
        (&self.wheel_from_body * twist.to_vector()).iter().copied().collect()
    }

    /// Forward kinematics: the twist that best explains `wheel_speeds_rad_s` (least squares
    /// where there are more wheels than the base has degrees of freedom), and the residual.
    pub fn forward(&self, wheel_speeds_rad_s: &[f64]) -> Result<ForwardSolution, KinematicsError> {
        if wheel_speeds_rad_s.len() != self.wheel_count() {
            return Err(KinematicsError::WheelCount { expected: self.wheel_count(), got: wheel_speeds_rad_s.len() });
        }
        let measured = DVector::from_column_slice(wheel_speeds_rad_s);
        let solution = &self.body_from_wheel * &measured;
        let twist = Vector3::new(solution[0], solution[1], solution[2]);
        let residual = measured - &self.wheel_from_body * twist;
        Ok(ForwardSolution {
            twist: BodyTwist::from_vector(&twist),
            residual_rad_s: residual.iter().copied().collect(),
        })
    }

    /// The wheel speeds consistent with some twist that are closest to `wheel_speeds_rad_s`:
    /// `inverse(forward(w))`, an orthogonal projection.
    pub fn project(&self, wheel_speeds_rad_s: &[f64]) -> Result<Vec<f64>, KinematicsError> {
        let solution = self.forward(wheel_speeds_rad_s)?;
        Ok(self.inverse(&solution.twist))
    }

    /// How many independent ways the wheels can disagree with every twist: the degrees of
    /// freedom of the residual (1 for four-wheel omni and mecanum, 0 for three-wheel omni and
    /// differential).
    pub fn residual_dof(&self) -> usize {
        self.wheel_count() - self.rank()
    }

    fn rank(&self) -> usize {
        match self.kind {
            DriveKind::Differential => 2,
            _ => 3,
        }
    }

    /// How the forward twist moves per unit of fractional error in each wheel's speed (a wheel
    /// whose ground moves `1 + s` of what it turns): wheel `i`'s column of the forward map times
    /// its speed. Empty when the count of speeds is not the drive's.
    pub fn twist_per_wheel_fraction(&self, wheel_speeds_rad_s: &[f64]) -> Vec<Vector3<f64>> {
        if wheel_speeds_rad_s.len() != self.wheel_count() {
            return Vec::new();
        }
        wheel_speeds_rad_s
            .iter()
            .enumerate()
            .map(|(i, w)| {
                Vector3::new(self.body_from_wheel[(0, i)], self.body_from_wheel[(1, i)], self.body_from_wheel[(2, i)])
                    * *w
            })
            .collect()
    }

    /// Covariance of the forward twist when each wheel speed has independent noise of standard
    /// deviation `wheel_sigma_rad_s`: `J⁺ σ² J⁺ᵀ`.
    pub fn twist_covariance(&self, wheel_sigma_rad_s: f64) -> Matrix3<f64> {
        let product =
            &self.body_from_wheel * self.body_from_wheel.transpose() * (wheel_sigma_rad_s * wheel_sigma_rad_s);
        Matrix3::from_fn(|i, j| product[(i, j)])
    }
}

/// The result of forward kinematics.
#[derive(Debug, Clone, PartialEq)]
pub struct ForwardSolution {
    /// The least-squares twist.
    pub twist: BodyTwist,
    /// Measured minus explained wheel speed, per wheel (rad/s). Zero for consistent wheels;
    /// large when a wheel slips or stalls.
    pub residual_rad_s: Vec<f64>,
}

impl ForwardSolution {
    /// Sum of squared residuals divided by σ²: chi-square with `Drive::residual_dof` degrees of
    /// freedom when the wheels only have noise of standard deviation `wheel_sigma_rad_s`.
    pub fn slip_statistic(&self, wheel_sigma_rad_s: f64) -> f64 {
        self.residual_rad_s.iter().map(|r| r * r).sum::<f64>() / (wheel_sigma_rad_s * wheel_sigma_rad_s)
    }
}

#[cfg(test)]
mod radius_tests {
    use super::*;

    #[test]
    fn a_wheels_fractional_error_moves_the_twist_by_its_column() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("valid");
        let speeds = [3.0, -7.0, 5.5, 1.0];
        let columns = drive.twist_per_wheel_fraction(&speeds);
        let base = drive.forward(&speeds).expect("4 speeds").twist.to_vector();
        for (i, column) in columns.iter().enumerate() {
            let mut slipped = speeds;
            slipped[i] *= 1.0 + 1e-3;
            let moved = drive.forward(&slipped).expect("4 speeds").twist.to_vector() - base;
            assert!((moved - column * 1e-3).norm() < 1e-12, "wheel {i}: {moved} against {}", column * 1e-3);
        }
        assert!(drive.twist_per_wheel_fraction(&speeds[..3]).is_empty(), "a wrong count gives nothing");
    }

    #[test]
    fn a_larger_wheel_turns_slower_for_the_same_motion() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let scaled = drive.with_radius_factors(&[1.01, 1.0, 1.0, 0.99]).expect("positive factors");
        let twist = BodyTwist::new(0.2, -0.1, 0.5);
        let (a, b) = (drive.inverse(&twist), scaled.inverse(&twist));
        assert!((b[0] * 1.01 - a[0]).abs() < 1e-12 && (b[3] * 0.99 - a[3]).abs() < 1e-12 && b[1] == a[1]);
        assert!(
            drive.with_radius_factors(&[1.0; 3]).is_err() && drive.with_radius_factors(&[1.0, 1.0, 0.0, 1.0]).is_err()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_omni_wheels_still_determine_the_twist_and_two_do_not() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let twist = BodyTwist { vx_m_s: 0.2, vy_m_s: -0.1, omega_rad_s: 0.4 };
        let speeds = drive.inverse(&twist);
        let three = drive.with_wheels(&[0, 2, 3]).expect("rank 3");
        let solved = three.forward(&[speeds[0], speeds[2], speeds[3]]).expect("three speeds").twist;
        assert!((solved.vx_m_s - 0.2).abs() < 1e-12 && (solved.vy_m_s + 0.1).abs() < 1e-12);
        assert!((solved.omega_rad_s - 0.4).abs() < 1e-12);
        assert!(drive.with_wheels(&[0, 2]).is_none());
        assert!(drive.with_wheels(&[]).is_none());
        assert!(drive.with_wheels(&[0, 1, 9]).is_none());
        let differential = Drive::differential(0.03, 0.1).expect("geometry");
        assert!(differential.with_wheels(&[1]).is_none());
        assert!(differential.with_wheels(&[0, 1]).is_some());
    }

    #[test]
    fn omni4_moves_forward_with_the_seed_sign_pattern() {
        // Seed 003: forward motion turns wheels 1 and 2 one way and 3 and 4 the other.
        let drive = Drive::omni4_x(0.03, 0.1).expect("valid");
        let w = drive.inverse(&BodyTwist::new(0.1, 0.0, 0.0));
        assert!(w[0] < 0.0 && w[1] < 0.0 && w[2] > 0.0 && w[3] > 0.0, "{w:?}");
        let spin = drive.inverse(&BodyTwist::new(0.0, 0.0, 1.0));
        assert!(spin.iter().all(|s| (s - 0.1 / 0.03).abs() < 1e-12), "{spin:?}");
    }

    #[test]
    fn a_stalled_wheel_shows_in_the_residual() {
        let drive = Drive::omni4_x(0.03, 0.1).expect("valid");
        let mut w = drive.inverse(&BodyTwist::new(0.2, 0.1, 0.5));
        assert!(drive.forward(&w).expect("4 speeds").slip_statistic(0.01) < 1e-12);
        w[2] = 0.0;
        assert!(drive.forward(&w).expect("4 speeds").slip_statistic(0.01) > 100.0);
    }

    #[test]
    fn wrong_wheel_count_is_an_error() {
        let drive = Drive::omni3(0.03, 0.1).expect("valid");
        assert_eq!(drive.forward(&[1.0, 2.0]).unwrap_err(), KinematicsError::WheelCount { expected: 3, got: 2 });
    }

    #[test]
    fn bad_geometry_is_refused() {
        assert!(Drive::omni4_x(0.0, 0.1).is_err());
        assert!(Drive::mecanum(0.03, f64::NAN, 0.1).is_err());
        assert!(Drive::differential(0.03, -0.1).is_err());
    }

    #[test]
    fn more_wheels_mean_a_tighter_twist() {
        let four = Drive::omni4_x(0.03, 0.1).expect("valid").twist_covariance(0.1);
        let three = Drive::omni3(0.03, 0.1).expect("valid").twist_covariance(0.1);
        assert!(four[(0, 0)] < three[(0, 0)] && four[(2, 2)] < three[(2, 2)]);
    }
}
