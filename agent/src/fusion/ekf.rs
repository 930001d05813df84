//! The filter's algebra: a 13-dimensional state (pose x, y, θ in the map frame; body velocity
//! vx, vy, ω; the anchor `map_from_lidar_odom`, where the LiDAR odometry's own frame lies in the
//! map; and the slip of up to four wheels), predicted with wheel odometry or constant velocity,
//! updated with absolute poses and with LiDAR poses in the LiDAR's frame.
//!
//! A wheel's slip (its ground moving a fraction more or less than it turns) lasts: a tyre's
//! compression and the rollers' contact change over a fraction of a second, not from one
//! 20 ms reading to the next. Taken as white noise on each step, the variance that covers a
//! second's error overstates a tenth of a second's several times over, which is the span the
//! LiDAR corrects. Each wheel's slip is therefore a first-order Gauss–Markov state that the
//! wheels' speeds map into the twist; the LiDAR's corrections estimate it.
//!
//! LiDAR odometry registers each scan to its local map, so its poses are anchored to that map
//! and their errors do not chain from scan to scan. The anchor state turns such a pose into a
//! measurement of the map pose; it is found at the first scan and may wander slowly (process
//! noise) as the LiDAR's map drifts over long distances.
//!
//! Only absolute poses observe the anchor. Without one holding it, a LiDAR pose (or the wheels'
//! twist) that disagrees with the prediction says the wheels erred, not that the LiDAR's map
//! moved, and the anchor is a consider state (Schmidt): its uncertainty and correlations are
//! carried, so the pose's covariance includes the map's drift, but the update does not move
//! it. Estimated instead, it took in the wheels' systematic errors in the turns, amplified by
//! the lever arm between the robot and the LiDAR frame's origin.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use swarm_protocols::{Pose2, Stamp};

use crate::fusion::gate::{check_measurement, Rejection};
use swarm_robot::kinematics::BodyTwist;
use swarm_robot::se2;

/// State dimension.
pub const N: usize = 13;
/// How many wheels' slip the state carries (a drive with more leaves the rest to the wheels'
/// own covariance).
pub const SLIP_WHEELS: usize = 4;
/// The state vector.
pub type State = SVector<f64, N>;
/// The state covariance.
pub type Cov = SMatrix<f64, N, N>;

const POSE: usize = 0;
const VEL: usize = 3;
const CLONE: usize = 6;
const SLIP: usize = 9;

/// Per wheel, how the twist moves per unit of that wheel's fractional slip (columns beyond the
/// drive's wheels are zero).
pub type SlipJacobian = SMatrix<f64, 3, SLIP_WHEELS>;

/// What the filter says now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The time of the estimate.
    pub stamp: Stamp,
    /// `map_from_base`.
    pub pose: Pose2,
    /// Its covariance (x, y, θ).
    pub covariance: Matrix3<f64>,
    /// Body velocity.
    pub twist: BodyTwist,
}

/// The filter state at one time.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    /// Time of the state.
    pub stamp: Stamp,
    /// The state vector.
    pub x: State,
    /// Its covariance.
    pub p: Cov,
    /// Whether the LiDAR anchor has been set.
    pub anchored: bool,
    /// Whether the anchor still awaits the first registration against the LiDAR's map.
    pub awaits_registration: bool,
}

/// Noise the models leave out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// Pose random walk added to every prediction: position m²/s.
    pub position_m2_per_s: f64,
    /// Heading rad²/s.
    pub heading_rad2_per_s: f64,
    /// Velocity random walk under constant-velocity prediction: (m/s)²/s.
    pub velocity_m2_per_s3: f64,
    /// Turn-rate random walk: (rad/s)²/s.
    pub turn_rate_rad2_per_s3: f64,
    /// Random walk of the LiDAR anchor (the LiDAR map's drift): position m²/s.
    pub anchor_position_m2_per_s: f64,
    /// Heading rad²/s.
    pub anchor_heading_rad2_per_s: f64,
    /// The LiDAR position's error that belongs to the place rather than to the scan, per axis
    /// (m): a surface's range bias shifts it along its normal by the bias times the cosine of
    /// the incidence, so a map made from one place and a scan from another disagree by a
    /// fraction of the bias that depends on where the robot stands. It is carried in the
    /// anchor (the LiDAR frame's error in the map) as a first-order Gauss–Markov process over
    /// the distance driven: bounded, unlike a walk, and the same everywhere a scan sees alike.
    pub lidar_systematic_sigma_m: f64,
    /// The distance driven over which that error decorrelates (m): about the range to the
    /// surfaces, over which their incidence angles change by order one. Zero: none.
    pub lidar_systematic_distance_m: f64,
    /// Each wheel's slip as a fraction of its speed, standard deviation of the Gauss–Markov
    /// process. Zero: no slip states (the wheels' covariance alone).
    pub wheel_slip_sigma_fraction: f64,
    /// Its correlation time, seconds.
    pub wheel_slip_correlation_s: f64,
}

impl Default for ProcessNoise {
    fn default() -> Self {
        Self {
            position_m2_per_s: 1e-6,
            heading_rad2_per_s: 1e-6,
            velocity_m2_per_s3: 0.25,
            turn_rate_rad2_per_s3: 1.0,
            anchor_position_m2_per_s: 5e-9,
            anchor_heading_rad2_per_s: 5e-9,
            // The S3's ranging accuracy of ±30 mm taken as a 3σ per-surface bias of 10 mm; a
            // change of viewpoint changes a surface's projected offset by about half of it,
            // and the pose averages the surfaces on either side: 10 × 0.5 / √2 ≈ 3.5 mm.
            lidar_systematic_sigma_m: 0.0035,
            // Indoor ranges of a few metres (a room, a corridor's walls and ends).
            lidar_systematic_distance_m: 5.0,
            wheel_slip_sigma_fraction: 0.02,
            wheel_slip_correlation_s: 0.5,
        }
    }
}

impl ProcessNoise {
    /// The noise of a step the wheels say was `standing`: no pose walk then (the anchor's
    /// walk, the LiDAR map's, goes on).
    pub fn during(&self, standing: bool) -> ProcessNoise {
        if standing {
            ProcessNoise { position_m2_per_s: 0.0, heading_rad2_per_s: 0.0, ..*self }
        } else {
            *self
        }
    }
}

impl Ekf {
    /// A filter at `pose` with `covariance`, at rest.
    pub fn new(stamp: Stamp, pose: &Pose2, covariance: &Matrix3<f64>) -> Self {
        let mut x = State::zeros();
        x.fixed_rows_mut::<3>(POSE).copy_from(&se2::to_vector(pose));
        let mut p = Cov::zeros();
        p.fixed_view_mut::<3, 3>(POSE, POSE).copy_from(covariance);
        p.fixed_view_mut::<3, 3>(VEL, VEL).copy_from(&Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.01)));
        Self { stamp, x, p, anchored: false, awaits_registration: false }
    }

    /// A filter at `pose` with `covariance`, standing: its velocity is zero to within a
    /// millimetre per second (a robot placed at its start pose), not merely unknown around zero
    /// as for a robot a fix finds. Until the wheels' first step the filter predicts at constant
    /// velocity, and an unknown velocity would let the first scans move it.
    pub fn standing(stamp: Stamp, pose: &Pose2, covariance: &Matrix3<f64>) -> Self {
        let mut ekf = Self::new(stamp, pose, covariance);
        ekf.p.fixed_view_mut::<3, 3>(VEL, VEL).copy_from(&Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-6)));
        ekf
    }

    /// This filter with the wheels' slip at its stationary spread around zero (a filter that
    /// starts knows nothing of the slip of the moment).
    pub fn with_slip(mut self, q: &ProcessNoise) -> Self {
        let variance = q.wheel_slip_sigma_fraction.powi(2);
        for i in SLIP..N {
            self.p[(i, i)] = variance;
        }
        self
    }

    /// Each wheel's slip estimate (fraction of its speed).
    pub fn slip(&self) -> [f64; SLIP_WHEELS] {
        std::array::from_fn(|i| self.x[SLIP + i])
    }

    /// The pose.
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.x[0], self.x[1], self.x[2])
    }

    /// The velocity.
    pub fn twist(&self) -> BodyTwist {
        BodyTwist { vx_m_s: self.x[3], vy_m_s: self.x[4], omega_rad_s: self.x[5] }
    }

    /// The estimate.
    pub fn estimate(&self) -> Estimate {
        Estimate {
            stamp: self.stamp,
            pose: self.pose(),
            covariance: self.p.fixed_view::<3, 3>(POSE, POSE).into_owned(),
            twist: self.twist(),
        }
    }

    /// Moves the pose by `twist` held for `dt_s` (the wheels' measured twist with its
    /// covariance), corrected by the slip estimate through `slip_jacobian`: the velocity becomes
    /// that twist.
    pub fn predict_with_twist(
        &mut self,
        twist: &BodyTwist,
        twist_covariance: &Matrix3<f64>,
        slip_jacobian: &SlipJacobian,
        dt_s: f64,
        q: &ProcessNoise,
    ) {
        if dt_s <= 0.0 {
            return;
        }
        let corrected = twist.to_vector() + slip_jacobian * self.x.fixed_rows::<SLIP_WHEELS>(SLIP);
        let twist = BodyTwist::from_vector(&corrected);
        let step = se2::integrate(&self.pose(), &twist, dt_s);
        let mut f = Cov::identity();
        f.fixed_view_mut::<3, 3>(POSE, POSE).copy_from(&step.wrt_pose);
        f.fixed_view_mut::<3, SLIP_WHEELS>(POSE, SLIP).copy_from(&(step.wrt_twist * slip_jacobian));
        // The velocity is replaced by the input.
        f.fixed_view_mut::<3, 3>(VEL, VEL).fill(0.0);
        f.fixed_view_mut::<3, SLIP_WHEELS>(VEL, SLIP).copy_from(slip_jacobian);
        let mut g = SMatrix::<f64, N, 3>::zeros();
        g.fixed_view_mut::<3, 3>(POSE, 0).copy_from(&step.wrt_twist);
        g.fixed_view_mut::<3, 3>(VEL, 0).copy_from(&Matrix3::identity());
        self.p = f * self.p * f.transpose() + g * twist_covariance * g.transpose();
        self.add_pose_noise(dt_s, twist.vx_m_s.hypot(twist.vy_m_s) * dt_s, q);
        self.x.fixed_rows_mut::<3>(POSE).copy_from(&Vector3::new(step.pose.x, step.pose.y, step.pose.theta));
        self.x.fixed_rows_mut::<3>(VEL).copy_from(&corrected);
        self.symmetrize();
    }

    /// Moves the pose by the filter's own velocity over `dt_s` (no wheel input).
    pub fn predict_constant_velocity(&mut self, dt_s: f64, q: &ProcessNoise) {
        if dt_s <= 0.0 {
            return;
        }
        let twist = self.twist();
        let step = se2::integrate(&self.pose(), &twist, dt_s);
        let mut f = Cov::identity();
        f.fixed_view_mut::<3, 3>(POSE, POSE).copy_from(&step.wrt_pose);
        f.fixed_view_mut::<3, 3>(POSE, VEL).copy_from(&step.wrt_twist);
        self.p = f * self.p * f.transpose();
        self.p[(3, 3)] += q.velocity_m2_per_s3 * dt_s;
        self.p[(4, 4)] += q.velocity_m2_per_s3 * dt_s;
        self.p[(5, 5)] += q.turn_rate_rad2_per_s3 * dt_s;
        self.add_pose_noise(dt_s, twist.vx_m_s.hypot(twist.vy_m_s) * dt_s, q);
        self.x.fixed_rows_mut::<3>(POSE).copy_from(&Vector3::new(step.pose.x, step.pose.y, step.pose.theta));
        self.symmetrize();
    }

    /// The walks of a step of `dt_s` over which the base drove `distance_m`.
    fn add_pose_noise(&mut self, dt_s: f64, distance_m: f64, q: &ProcessNoise) {
        self.add_slip_decay(dt_s, q);
        self.p[(0, 0)] += q.position_m2_per_s * dt_s;
        self.p[(1, 1)] += q.position_m2_per_s * dt_s;
        self.p[(2, 2)] += q.heading_rad2_per_s * dt_s;
        if self.anchored {
            self.p[(6, 6)] += q.anchor_position_m2_per_s * dt_s;
            self.p[(7, 7)] += q.anchor_position_m2_per_s * dt_s;
            self.p[(8, 8)] += q.anchor_heading_rad2_per_s * dt_s;
            self.add_place_error(distance_m, q);
        }
    }

    /// The Gauss–Markov step of the wheels' slip over `dt_s`: each slip keeps a fraction
    /// φ = exp(−dt / τ) of itself, estimate and covariance, and takes (1 − φ²) σ² new.
    fn add_slip_decay(&mut self, dt_s: f64, q: &ProcessNoise) {
        let (sigma, tau) = (q.wheel_slip_sigma_fraction, q.wheel_slip_correlation_s);
        if !(sigma > 0.0 && tau > 0.0 && dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let phi = (-dt_s / tau).exp();
        for i in SLIP..N {
            self.x[i] *= phi;
            for j in 0..N {
                self.p[(i, j)] *= phi;
                self.p[(j, i)] *= phi;
            }
            self.p[(i, i)] += (1.0 - phi * phi) * sigma * sigma;
        }
    }

    /// The Gauss–Markov step of the LiDAR's place-dependent error over `distance_m`: the
    /// anchor position's deviation keeps a fraction φ = exp(−d / L) of itself (its covariance
    /// rows and columns scale by φ) and takes (1 − φ²) σ² new. The anchor's estimate is taken
    /// as the process's mean, so only the covariance moves.
    fn add_place_error(&mut self, distance_m: f64, q: &ProcessNoise) {
        let (sigma, length) = (q.lidar_systematic_sigma_m, q.lidar_systematic_distance_m);
        if !(sigma > 0.0 && length > 0.0 && distance_m.is_finite() && distance_m > 0.0) {
            return;
        }
        let phi = (-distance_m / length).exp();
        for i in [CLONE, CLONE + 1] {
            for j in 0..N {
                self.p[(i, j)] *= phi;
                self.p[(j, i)] *= phi;
            }
            self.p[(i, i)] += (1.0 - phi * phi) * sigma * sigma;
        }
    }

    /// Multiplies the pose's covariance by `factor` (≥ 1) with the added part independent of
    /// the rest of the state: the wheels moved the pose by more than they claimed, which tells
    /// nothing of the anchor or the velocity.
    pub fn widen_pose(&mut self, factor: f64) {
        self.widen_block(POSE, factor);
    }

    /// Multiplies the anchor's covariance by `factor` (≥ 1), the added part independent of the
    /// rest: the LiDAR's frame moved against the map by more than its walk allows.
    pub fn widen_anchor(&mut self, factor: f64) {
        self.widen_block(CLONE, factor);
    }

    fn widen_block(&mut self, start: usize, factor: f64) {
        if !(factor.is_finite() && factor > 1.0) {
            return;
        }
        let block = self.p.fixed_view::<3, 3>(start, start) * factor;
        self.p.fixed_view_mut::<3, 3>(start, start).copy_from(&block);
        self.symmetrize();
    }

    fn symmetrize(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }

    /// Sets the anchor from the first LiDAR pose `z` (`lidar_from_base`): `map_from_lidar_odom =
    /// map_from_base ∘ z⁻¹`, correlated with the pose (z itself is taken as exact: the first
    /// scan founds the LiDAR's frame).
    pub fn anchor(&mut self, z: &Pose2) {
        let pose = self.pose();
        let z_inv = se2::inverse(z);
        let anchor = se2::compose(&pose, &z_inv);
        // ∂anchor/∂pose for a ∘ b with b fixed: the lever arm of b rotated into the map.
        let (s, c) = pose.theta.sin_cos();
        let arm = (c * z_inv.x - s * z_inv.y, s * z_inv.x + c * z_inv.y);
        let j = Matrix3::new(1.0, 0.0, -arm.1, 0.0, 1.0, arm.0, 0.0, 0.0, 1.0);
        let mut t = Cov::identity();
        t.fixed_view_mut::<3, 3>(CLONE, CLONE).fill(0.0);
        t.fixed_view_mut::<3, 3>(CLONE, POSE).copy_from(&j);
        self.p = t * self.p * t.transpose();
        self.x.fixed_rows_mut::<3>(CLONE).copy_from(&se2::to_vector(&anchor));
        self.anchored = true;
        self.awaits_registration = true;
        self.symmetrize();
    }

    /// Updates the body velocity with the wheels' twist (a measurement of (vx, vy, ω)), ungated:
    /// slip shows in the residual but the wheels are the only velocity sensor. With
    /// `anchor_held` false (no absolute pose holds the anchor) the anchor is left where it is.
    pub fn update_velocity(
        &mut self,
        twist: &BodyTwist,
        covariance: &Matrix3<f64>,
        anchor_held: bool,
    ) -> Result<(), Rejection> {
        let z = Vector3::new(twist.vx_m_s, twist.vy_m_s, twist.omega_rad_s);
        let r = check_measurement(&z, covariance)?;
        self.update_velocity_valid(twist, &r, anchor_held)
    }

    /// [`Self::update_velocity`] for a covariance already through `check_measurement` (the
    /// timeline checks each input once, not at every replay).
    pub(crate) fn update_velocity_valid(
        &mut self,
        twist: &BodyTwist,
        r: &Matrix3<f64>,
        anchor_held: bool,
    ) -> Result<(), Rejection> {
        let z = Vector3::new(twist.vx_m_s, twist.vy_m_s, twist.omega_rad_s);
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, VEL).copy_from(&Matrix3::identity());
        let y = z - self.x.fixed_rows::<3>(VEL).into_owned();
        self.update(&y, &h, r, f64::INFINITY, !anchor_held).map(|_| ())
    }

    /// Updates with an absolute pose `map_from_base` (overhead ground truth). Returns the
    /// squared Mahalanobis distance of the innovation.
    pub fn update_pose(&mut self, z: &Pose2, covariance: &Matrix3<f64>, gate: f64) -> Result<f64, Rejection> {
        let r = check_measurement(&se2::to_vector(z), covariance)?;
        self.update_pose_valid(z, &r, gate)
    }

    /// [`Self::update_pose`] for a checked covariance.
    pub(crate) fn update_pose_valid(&mut self, z: &Pose2, r: &Matrix3<f64>, gate: f64) -> Result<f64, Rejection> {
        let zv = se2::to_vector(z);
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, POSE).copy_from(&Matrix3::identity());
        let predicted = self.x.fixed_rows::<3>(POSE).into_owned();
        let mut y = zv - predicted;
        y[2] = se2::wrap_angle(y[2]);
        self.update(&y, &h, r, gate, false)
    }

    /// Updates with `lidar_from_base` measured by LiDAR odometry (its pose in its own frame).
    /// Returns the squared Mahalanobis distance of the innovation. With `anchor_held` false (no
    /// absolute pose holds the anchor) the anchor is left where it is.
    pub fn update_lidar(
        &mut self,
        z: &Pose2,
        covariance: &Matrix3<f64>,
        gate: f64,
        anchor_held: bool,
    ) -> Result<f64, Rejection> {
        let r = check_measurement(&se2::to_vector(z), covariance)?;
        self.update_lidar_valid(z, &r, gate, anchor_held)
    }

    /// [`Self::update_lidar`] for a checked covariance.
    pub(crate) fn update_lidar_valid(
        &mut self,
        z: &Pose2,
        r: &Matrix3<f64>,
        gate: f64,
        anchor_held: bool,
    ) -> Result<f64, Rejection> {
        let zv = se2::to_vector(z);
        let (px, py, pt) = (self.x[0], self.x[1], self.x[2]);
        let (cx, cy, ct) = (self.x[6], self.x[7], self.x[8]);
        let (s, c) = ct.sin_cos();
        let (dx, dy) = (px - cx, py - cy);
        let predicted = Vector3::new(c * dx + s * dy, -s * dx + c * dy, se2::wrap_angle(pt - ct));
        let mut h = SMatrix::<f64, 3, N>::zeros();
        // ∂/∂pose
        h[(0, 0)] = c;
        h[(0, 1)] = s;
        h[(1, 0)] = -s;
        h[(1, 1)] = c;
        h[(2, 2)] = 1.0;
        // ∂/∂clone
        h[(0, 6)] = -c;
        h[(0, 7)] = -s;
        h[(0, 8)] = -s * dx + c * dy;
        h[(1, 6)] = s;
        h[(1, 7)] = -c;
        h[(1, 8)] = -c * dx - s * dy;
        h[(2, 8)] = -1.0;
        if self.awaits_registration {
            self.found_map_error(&h, r);
        }
        let mut y = zv - predicted;
        y[2] = se2::wrap_angle(y[2]);
        self.update(&y, &h, r, gate, !anchor_held)
    }

    /// Adds to the anchor's covariance the error of the LiDAR's map, set at its first
    /// registration. The map is the founding scan, whose noise shifts every registration
    /// against it alike: the poses that follow share that error, which therefore belongs to
    /// the frame (the anchor), not to each scan. Its size is the first registration's
    /// covariance `r`, carried into the anchor through the measurement's Jacobian `h`.
    fn found_map_error(&mut self, h: &SMatrix<f64, 3, N>, r: &Matrix3<f64>) {
        self.awaits_registration = false;
        let Some(inverse) = h.fixed_view::<3, 3>(0, CLONE).try_inverse() else {
            return;
        };
        let added = inverse * r * inverse.transpose();
        let block = self.p.fixed_view::<3, 3>(CLONE, CLONE) + added;
        self.p.fixed_view_mut::<3, 3>(CLONE, CLONE).copy_from(&block);
        self.symmetrize();
    }

    /// The Kalman update with innovation `y`; with `consider_anchor` the anchor's rows of the
    /// gain are zero (a Schmidt update: the anchor stays, its covariance and correlations follow).
    fn update(
        &mut self,
        y: &Vector3<f64>,
        h: &SMatrix<f64, 3, N>,
        r: &Matrix3<f64>,
        gate: f64,
        consider_anchor: bool,
    ) -> Result<f64, Rejection> {
        let s = h * self.p * h.transpose() + r;
        let s_inv = s.try_inverse().ok_or(Rejection::NegativeCovariance)?;
        let d2 = (y.transpose() * s_inv * y)[(0, 0)];
        if !d2.is_finite() {
            return Err(Rejection::NonFinite);
        }
        if d2 > gate {
            return Err(Rejection::Gated);
        }
        let mut k = self.p * h.transpose() * s_inv;
        if consider_anchor {
            k.fixed_rows_mut::<3>(CLONE).fill(0.0);
        }
        self.x += k * y;
        self.x[2] = se2::wrap_angle(self.x[2]);
        self.x[8] = se2::wrap_angle(self.x[8]);
        // Joseph form: stays symmetric and positive semi-definite, and holds for any gain.
        let i_kh = Cov::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        self.symmetrize();
        Ok(d2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise() -> ProcessNoise {
        ProcessNoise::default()
    }

    #[test]
    fn prediction_moves_the_pose_and_grows_the_covariance() {
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &Matrix3::zeros());
        let twist = BodyTwist { vx_m_s: 0.3, vy_m_s: 0.0, omega_rad_s: 0.0 };
        let q = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4));
        for _ in 0..10 {
            ekf.predict_with_twist(&twist, &q, &SlipJacobian::zeros(), 0.1, &noise());
        }
        assert!((ekf.pose().x - 0.3).abs() < 1e-12);
        assert!(ekf.p[(0, 0)] > 0.0 && ekf.p[(1, 1)] > 0.0);
        assert_eq!(ekf.twist(), twist);
    }

    #[test]
    fn an_absolute_update_pulls_the_pose_and_shrinks_the_covariance() {
        let prior = Matrix3::from_diagonal(&Vector3::new(1e-2, 1e-2, 1e-2));
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &prior);
        let r = Matrix3::from_diagonal(&Vector3::new(1e-2, 1e-2, 1e-2));
        let d2 = ekf.update_pose(&Pose2::new(0.1, 0.0, 0.0), &r, 16.0).expect("inside the gate");
        assert!((d2 - 0.5).abs() < 1e-9, "{d2}");
        assert!((ekf.pose().x - 0.05).abs() < 1e-12);
        assert!((ekf.p[(0, 0)] - 5e-3).abs() < 1e-12);
        // Far outside the gate: refused, nothing changes.
        let before = ekf.clone();
        assert_eq!(ekf.update_pose(&Pose2::new(5.0, 0.0, 0.0), &r, 16.0), Err(Rejection::Gated));
        assert_eq!(ekf, before);
    }

    #[test]
    fn a_lidar_update_constrains_the_motion_since_the_anchor() {
        // Anchor at the origin with a 1 cm σ, drive 1 m on wheels with large noise, then a
        // precise LiDAR measurement says the motion was 0.95 m.
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4)));
        ekf.anchor(&Pose2::default());
        let twist = BodyTwist { vx_m_s: 1.0, vy_m_s: 0.0, omega_rad_s: 0.0 };
        ekf.predict_with_twist(
            &twist,
            &Matrix3::from_diagonal(&Vector3::new(1e-2, 1e-2, 1e-2)),
            &SlipJacobian::zeros(),
            1.0,
            &noise(),
        );
        let r = Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8));
        ekf.update_lidar(&Pose2::new(0.95, 0.0, 0.0), &r, 1e9, false).expect("accepted");
        // The relative motion now matches, and the absolute pose keeps the clone's uncertainty.
        let motion = se2::compose(&se2::inverse(&Pose2::new(ekf.x[6], ekf.x[7], ekf.x[8])), &ekf.pose());
        assert!((motion.x - 0.95).abs() < 1e-4, "{motion:?}");
        assert!(ekf.p[(0, 0)] > 0.5e-4, "the pose cannot be surer than the anchor: {}", ekf.p[(0, 0)]);
    }

    #[test]
    fn the_anchor_maps_the_lidar_frame_into_the_map() {
        // The robot at (1, 2, 90°) in the map sees itself at (0.5, 0, 0) in the LiDAR frame: the
        // LiDAR frame's origin lies 0.5 m behind it, at (1, 1.5, 90°).
        let mut ekf = Ekf::new(Stamp(0), &Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2), &Matrix3::identity());
        ekf.anchor(&Pose2::new(0.5, 0.0, 0.0));
        assert!((ekf.x[6] - 1.0).abs() < 1e-12 && (ekf.x[7] - 1.5).abs() < 1e-12);
        assert!((ekf.x[8] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // The same measurement again is no news.
        let d2 =
            ekf.update_lidar(&Pose2::new(0.5, 0.0, 0.0), &(Matrix3::identity() * 1e-6), 16.0, false).expect("fits");
        assert!(d2 < 1e-9, "{d2}");
    }

    /// Drives 10 m along x in 100 steps on wheels that slip 2 cm/s to the left, a LiDAR pose
    /// at each step saying the truth (y = 0), with the anchor held by a camera or not; returns
    /// the state.
    fn lidar_correcting_slipping_wheels(camera: bool) -> Ekf {
        let small = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-6));
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &small);
        ekf.anchor(&Pose2::default());
        let twist = BodyTwist { vx_m_s: 1.0, vy_m_s: 0.02, omega_rad_s: 0.0 };
        let wheels = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4));
        for k in 1..=100 {
            ekf.predict_with_twist(&twist, &wheels, &SlipJacobian::zeros(), 0.1, &noise());
            ekf.update_lidar(&Pose2::new(0.1 * f64::from(k), 0.0, 0.0), &small, 1e9, camera).expect("accepted");
        }
        ekf
    }

    #[test]
    fn unless_a_camera_holds_it_the_lidar_moves_the_pose_and_not_the_anchor() {
        let ekf = lidar_correcting_slipping_wheels(false);
        assert_eq!(ekf.x.fixed_rows::<3>(CLONE).into_owned(), Vector3::zeros(), "the anchor moved");
        // The wheels alone end 0.2 m left; each step's 2 mm slip is split with the LiDAR, which
        // leaves the pose about 1.25 mm left of it.
        assert!(ekf.pose().y.abs() < 3e-3, "the pose follows the LiDAR: {:?}", ekf.pose());
        // The anchor's walk is still in the pose's covariance.
        let walk = noise().anchor_position_m2_per_s * 10.0;
        assert!(ekf.p[(0, 0)] > walk && ekf.p[(1, 1)] > walk, "{}", ekf.p);
    }

    #[test]
    fn with_a_camera_holding_it_the_lidar_estimates_the_anchor() {
        let ekf = lidar_correcting_slipping_wheels(true);
        let anchor = ekf.x.fixed_rows::<3>(CLONE).into_owned();
        assert!(anchor.norm() > 1e-6, "the anchor took part of the wheels' slip: {anchor}");
    }

    #[test]
    fn a_lidar_map_founded_off_does_not_pull_a_robot_its_wheels_hold_still() {
        // The founding scan's noise shifted the map: every registration says 2 mm along x. The
        // pose has no walk of its own here, so that only the wheels and the LiDAR move it.
        let still = ProcessNoise { position_m2_per_s: 0.0, heading_rad2_per_s: 0.0, ..noise() };
        let run = |founding_error: bool| {
            let mut ekf =
                Ekf::new(Stamp(0), &Pose2::default(), &Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8)));
            ekf.anchor(&Pose2::default());
            ekf.awaits_registration = founding_error;
            let r = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-6));
            let wheels = Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8));
            for _ in 0..100 {
                ekf.predict_with_twist(&BodyTwist::default(), &wheels, &SlipJacobian::zeros(), 0.1, &still);
                ekf.update_lidar(&Pose2::new(0.002, 0.0, 0.0), &r, 1e9, false).expect("accepted");
            }
            ekf
        };
        let held = run(true);
        assert!(held.pose().x.abs() < 0.06e-3, "{:?}", held.pose());
        // The anchor's covariance keeps the map's error, the pose's stays the wheels'.
        assert!(held.p[(6, 6)] > 0.5e-6 && held.p[(0, 0)] < 0.1e-6, "{}", held.p);
        // Each scan's error taken as its own, the hundred scans pull the pose a fifth of the way.
        let pulled = run(false);
        assert!(pulled.pose().x > 0.25e-3, "{:?}", pulled.pose());
    }

    /// Drives `metres` along x at 0.3 m/s without a camera, a precise LiDAR pose every 0.1 s
    /// saying the truth; returns the pose's position variance along x, m² (across the drive the
    /// anchor's heading walk, times the lever arm, would dominate).
    fn lidar_position_variance_after(metres: f64, q: &ProcessNoise) -> f64 {
        let small = Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8));
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &small);
        ekf.anchor(&Pose2::default());
        let twist = BodyTwist { vx_m_s: 0.3, vy_m_s: 0.0, omega_rad_s: 0.0 };
        let wheels = Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4));
        let steps = (metres / 0.03).round() as u32;
        for k in 1..=steps {
            ekf.predict_with_twist(&twist, &wheels, &SlipJacobian::zeros(), 0.1, q);
            ekf.update_lidar(&Pose2::new(0.03 * f64::from(k), 0.0, 0.0), &small, 1e9, false).expect("accepted");
        }
        ekf.p[(0, 0)]
    }

    #[test]
    fn the_lidars_place_error_bounds_what_a_long_drive_claims_from_below_and_above() {
        let q = noise();
        let sigma2 = q.lidar_systematic_sigma_m.powi(2);
        // Far beyond the correlation distance the pose claims the place error, and of the
        // anchor's walk what the same decay leaves of it: q·L / 2v.
        let walk = q.anchor_position_m2_per_s * q.lidar_systematic_distance_m / (2.0 * 0.3);
        let far = lidar_position_variance_after(60.0, &q);
        assert!((far - sigma2 - walk).abs() < 0.05 * sigma2, "{far} against {sigma2} + {walk}");
        // Bounded, unlike a walk: twice the drive, the same claim.
        let farther = lidar_position_variance_after(120.0, &q);
        assert!((farther - far).abs() < 0.01 * sigma2, "{farther} {far}");
        // A metre in, the error has had a fifth of its correlation distance to appear.
        let near = lidar_position_variance_after(1.0, &q);
        let expected = sigma2 * (1.0 - (-2.0 / q.lidar_systematic_distance_m).exp());
        assert!((near - expected).abs() < 0.25 * expected, "{near} against {expected}");
        // Without it the precise scans claim the pose to a fraction of a millimetre.
        let without = ProcessNoise { lidar_systematic_sigma_m: 0.0, ..q };
        assert!(lidar_position_variance_after(60.0, &without) < 0.2 * sigma2);
    }

    #[test]
    fn a_robot_that_does_not_drive_takes_no_place_error() {
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &Matrix3::zeros());
        ekf.anchor(&Pose2::default());
        let spin = BodyTwist { vx_m_s: 0.0, vy_m_s: 0.0, omega_rad_s: 1.0 };
        for _ in 0..100 {
            ekf.predict_with_twist(&spin, &Matrix3::zeros(), &SlipJacobian::zeros(), 0.1, &noise());
        }
        // Turning on the spot changes no surface's incidence: only the anchor's walk.
        let walk = noise().anchor_position_m2_per_s * 10.0;
        assert!((ekf.p[(6, 6)] - walk).abs() < 1e-15, "{}", ekf.p[(6, 6)]);
    }

    /// Drives a four-wheel omni base along x at 0.3 m/s for 5 s, its wheels' ground moving
    /// `1 + slip` of what they turn (the wheels report the turn), a precise LiDAR pose every
    /// 0.1 s saying the truth; returns the RMS of the predicted heading's error over the last
    /// 2 s just before each scan, radians (what the wheels alone carried since the last scan).
    fn heading_error_before_scans(q: &ProcessNoise) -> (f64, f64) {
        let drive = swarm_robot::kinematics::Drive::omni4_x(0.029, 0.075).expect("valid");
        let speeds = drive.inverse(&BodyTwist { vx_m_s: 0.3, vy_m_s: 0.0, omega_rad_s: 0.0 });
        let slip = [0.02, -0.01, 0.015, -0.02];
        let ground: Vec<f64> = speeds.iter().zip(slip).map(|(w, s)| w * (1.0 + s)).collect();
        let truth_twist = drive.forward(&ground).expect("four speeds").twist;
        let measured = drive.forward(&speeds).expect("four speeds").twist;
        let mut jacobian = SlipJacobian::zeros();
        for (i, column) in drive.twist_per_wheel_fraction(&speeds).iter().enumerate() {
            jacobian.set_column(i, column);
        }
        let small = Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8));
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &small).with_slip(q);
        ekf.anchor(&Pose2::default());
        let wheels = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, 1e-5));
        let mut truth = Pose2::default();
        let mut squares = Vec::new();
        for k in 1..=250 {
            ekf.predict_with_twist(&measured, &wheels, &jacobian, 0.02, q);
            truth = se2::integrate(&truth, &truth_twist, 0.02).pose;
            if k % 5 == 0 {
                if k > 150 {
                    squares.push(se2::wrap_angle(ekf.pose().theta - truth.theta).powi(2));
                }
                let lidar = Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8));
                ekf.update_lidar(&truth, &lidar, 1e9, false).expect("accepted");
            }
        }
        let rms = (squares.iter().sum::<f64>() / squares.len() as f64).sqrt();
        (rms, (truth_twist.omega_rad_s - measured.omega_rad_s).abs() * 0.1)
    }

    #[test]
    fn the_slip_states_learn_a_lasting_slip_from_the_lidar() {
        let (with, _) = heading_error_before_scans(&noise());
        let (without, carried) =
            heading_error_before_scans(&ProcessNoise { wheel_slip_sigma_fraction: 0.0, ..noise() });
        // Without the states, each 0.1 s between scans carries the slip's whole turn-rate error.
        assert!((without - carried).abs() < 0.1 * carried, "{without} against {carried}");
        // With them the LiDAR's corrections estimate the slip and the prediction carries it.
        assert!(with < 0.25 * without, "{with} against {without}");
    }

    #[test]
    fn the_slip_decays_to_its_spread_and_stays_out_of_a_standing_robot() {
        let q = noise();
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &Matrix3::zeros()).with_slip(&q);
        ekf.x[SLIP] = 0.05;
        ekf.p[(SLIP, SLIP)] = 0.0;
        // Standing: no wheel turns, so the slip moves nothing, and it forgets itself over τ.
        for _ in 0..50 {
            ekf.predict_with_twist(&BodyTwist::default(), &Matrix3::zeros(), &SlipJacobian::zeros(), 0.02, &q);
        }
        assert_eq!(ekf.pose(), Pose2::default());
        let phi = (-1.0 / q.wheel_slip_correlation_s).exp();
        assert!((ekf.slip()[0] - 0.05 * phi).abs() < 1e-12, "{:?}", ekf.slip());
        let spread = q.wheel_slip_sigma_fraction.powi(2) * (1.0 - phi * phi);
        assert!((ekf.p[(SLIP, SLIP)] - spread).abs() < 1e-12, "{}", ekf.p[(SLIP, SLIP)]);
        assert!((ekf.p[(SLIP + 1, SLIP + 1)] - q.wheel_slip_sigma_fraction.powi(2)).abs() < 1e-12);
    }

    #[test]
    fn nan_measurements_change_nothing() {
        let mut ekf = Ekf::new(Stamp(0), &Pose2::default(), &Matrix3::identity());
        let before = ekf.clone();
        assert_eq!(
            ekf.update_pose(&Pose2::new(f64::NAN, 0.0, 0.0), &Matrix3::identity(), 16.0),
            Err(Rejection::NonFinite)
        );
        assert_eq!(ekf, before);
    }
}
