//! One robot's localization, sans-IO: wheel readings, scans and overhead ground truth in; the
//! fused pose out. Wheel odometry predicts and gives the LiDAR its motion prior and deskew
//! twist, LiDAR odometry measures the motion against its keyframe, and the EKF fuses both with
//! the ground truth. The agent runtime and `swarm-eval` both drive this same type.

use std::collections::VecDeque;

use nalgebra::Matrix3;
use swarm_protocols::{GroundTruth, Pose2, Scan, Stamp, WheelReadings};

use crate::fusion::{Estimate, Fusion, FusionConfig, Rejection};
use crate::lidar::odometry::MotionPrior;
use crate::lidar::{Cloud, LidarError, LidarOdometry, LidarOdometryConfig, LidarStep};
use swarm_robot::kinematics::{BodyTwist, Drive};
use swarm_robot::odometry::{OdometryStep, WheelOdometry, WheelOdometryConfig, WheelOdometryError};
use swarm_robot::se2;

/// Everything a localizer is tuned by.
#[derive(Debug, Clone)]
pub struct LocalizerConfig {
    /// The drive's geometry.
    pub drive: Drive,
    /// Wheel odometry.
    pub wheel: WheelOdometryConfig,
    /// LiDAR odometry.
    pub lidar: LidarOdometryConfig,
    /// Fusion.
    pub fusion: FusionConfig,
}

impl LocalizerConfig {
    /// Default tuning of every part for `drive`, every wheel mounted the positive way, no start
    /// pose (the filter waits for its first ground truth).
    pub fn new(drive: Drive) -> Self {
        let wheels = drive.wheel_count();
        Self {
            drive,
            wheel: WheelOdometryConfig::new(wheels),
            lidar: LidarOdometryConfig::default(),
            fusion: FusionConfig::default(),
        }
    }
}

/// Why an input was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizeError {
    /// Wheel odometry refused the readings.
    #[error("wheel readings: {0}")]
    Wheel(#[from] WheelOdometryError),
    /// LiDAR odometry refused the scan.
    #[error("scan: {0}")]
    Lidar(#[from] LidarError),
    /// The filter refused the input.
    #[error("fusion: {0}")]
    Fusion(#[from] Rejection),
}

/// The shortest stretch of wheel odometry a deskew twist is taken from, nanoseconds.
const MIN_TWIST_SPAN_NS: u64 = 20_000_000;

/// How long the wheel poses are kept for the LiDAR's prior, nanoseconds.
const WHEEL_HISTORY_NS: u64 = 2_000_000_000;

/// Localization of one robot.
#[derive(Debug, Clone)]
pub struct Localizer {
    wheel: WheelOdometry,
    lidar: LidarOdometry,
    fusion: Fusion,
    /// Wheel odometry poses (`odom_from_base`) by time.
    wheel_poses: VecDeque<(Stamp, Pose2)>,
    /// The wheel pose at the previous scan, if there was one and the wheels covered it.
    wheel_at_last_scan: Option<Pose2>,
    /// LiDAR odometry's last step, fused or refused by the filter.
    last_lidar_step: Option<LidarStep>,
}

impl Localizer {
    /// A localizer with nothing seen yet.
    pub fn new(config: LocalizerConfig) -> Self {
        Self {
            wheel: WheelOdometry::new(config.drive, config.wheel),
            lidar: LidarOdometry::new(config.lidar),
            fusion: Fusion::new(config.fusion),
            wheel_poses: VecDeque::new(),
            wheel_at_last_scan: None,
            last_lidar_step: None,
        }
    }

    /// The filter (estimates, counters).
    pub fn fusion(&self) -> &Fusion {
        &self.fusion
    }

    /// Wheel odometry (unwrapper health).
    pub fn wheel_odometry(&self) -> &WheelOdometry {
        &self.wheel
    }

    /// LiDAR odometry (its map).
    pub fn lidar_odometry(&self) -> &LidarOdometry {
        &self.lidar
    }

    /// LiDAR odometry's last registered scan, whether or not the filter took it (a refused
    /// scan's step is otherwise lost with the error).
    pub fn last_lidar_step(&self) -> Option<&LidarStep> {
        self.last_lidar_step.as_ref()
    }

    /// The fused estimate at the latest input.
    pub fn estimate(&self) -> Option<Estimate> {
        self.fusion.estimate()
    }

    /// The fused estimate carried to `stamp`.
    pub fn estimate_at(&self, stamp: Stamp) -> Option<Estimate> {
        self.fusion.estimate_at(stamp)
    }

    /// One set of wheel readings.
    pub fn on_wheels(&mut self, readings: &WheelReadings) -> Result<Option<OdometryStep>, LocalizeError> {
        let Some(step) = self.wheel.update(readings)? else {
            if let Some(origin) = self.wheel.origin() {
                if self.wheel_poses.is_empty() {
                    self.wheel_poses.push_back((origin, Pose2::default()));
                }
            }
            return Ok(None);
        };
        self.wheel_poses.push_back((step.stamp, step.pose));
        while self.wheel_poses.front().is_some_and(|(t, _)| t.as_nanos() + WHEEL_HISTORY_NS < step.stamp.as_nanos()) {
            self.wheel_poses.pop_front();
        }
        self.fusion.wheel(&step)?;
        Ok(Some(step))
    }

    /// The wheel odometry pose at `stamp`, interpolated (`None` outside the history).
    fn wheel_pose_at(&self, stamp: Stamp) -> Option<Pose2> {
        let after = self.wheel_poses.partition_point(|(t, _)| *t <= stamp);
        let (t0, p0) = *self.wheel_poses.get(after.checked_sub(1)?)?;
        if t0 == stamp {
            return Some(p0);
        }
        let (t1, p1) = *self.wheel_poses.get(after)?;
        Some(se2::interpolate(&p0, &p1, stamp.seconds_since(t0) / t1.seconds_since(t0)))
    }

    /// One scan.
    pub fn on_scan(&mut self, scan: &Scan) -> Result<LidarStep, LocalizeError> {
        let config = self.lidar.config();
        let cloud = Cloud::from_scan(scan, config.range_min_m, config.range_max_m);
        let duration_ns = scan.duration_ns();
        let stamp = scan.stamp;
        let wheel_now = self.wheel_pose_at(stamp);
        let motion =
            self.wheel_at_last_scan.zip(wheel_now).map(|(before, now)| se2::compose(&se2::inverse(&before), &now));
        // The wheels' mean twist over the revolution, for deskewing: up to its end, or to the
        // latest readings when they stop short of it (a scan arrives as its revolution ends).
        let end = Stamp(stamp.as_nanos() + duration_ns);
        let until = self.wheel_poses.back().map(|(t, _)| (*t).min(end));
        let twist = match (wheel_now, until) {
            (Some(a), Some(until)) if until.as_nanos() >= stamp.as_nanos() + MIN_TWIST_SPAN_NS => {
                let b = self.wheel_pose_at(until).unwrap_or(a);
                let m = se2::compose(&se2::inverse(&a), &b);
                let dt = until.seconds_since(stamp);
                Some(BodyTwist::covering(&m, dt))
            }
            _ => None,
        };
        let step = self.lidar.process(stamp, &cloud, &MotionPrior { motion, twist })?;
        self.wheel_at_last_scan = wheel_now;
        let fused = self.fusion.lidar(&step);
        self.last_lidar_step = Some(step.clone());
        fused?;
        Ok(step)
    }

    /// One overhead ground truth, gated, never re-founding the filter.
    pub fn on_ground_truth_gated(&mut self, truth: &GroundTruth) -> Result<(), LocalizeError> {
        let covariance = Matrix3::from(&truth.covariance);
        self.fusion.ground_truth_gated(truth.stamp, &truth.pose, &covariance)?;
        Ok(())
    }

    /// Starts the filter again from `truth`.
    pub fn refound(&mut self, truth: &GroundTruth) -> Result<(), LocalizeError> {
        let covariance = Matrix3::from(&truth.covariance);
        self.fusion.refound(truth.stamp, &truth.pose, &covariance)?;
        Ok(())
    }

    /// One overhead ground truth; the filter re-founds on its own after a run of refused ones.
    pub fn on_ground_truth(&mut self, truth: &GroundTruth) -> Result<(), LocalizeError> {
        let covariance = Matrix3::from(&truth.covariance);
        self.fusion.ground_truth(truth.stamp, &truth.pose, &covariance)?;
        Ok(())
    }
}
