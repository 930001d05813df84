//! A recorded run replayed through the agent's localizer in the order the messages would
//! arrive (wheel readings at their stamp, a scan when its revolution ends, overhead fixes a
//! latency after their capture), with the overhead camera simulated from the recorded truth
//! (noise, rate, latency, drops; never the truth itself).

use std::path::Path;
use std::time::Instant;

use nalgebra::{Matrix3, Vector3};
use swarm_agent::calibration::Calibration;
use swarm_agent::fusion::{Accepted, Rejections};
use swarm_agent::lidar::LidarStep;
use swarm_agent::localizer::{LocalizeError, Localizer, LocalizerConfig};
use swarm_protocols::{Covariance3, GroundTruth, Pose2, RobotId, Scan, SimMessage, Stamp, WheelReadings};
use swarm_robot::se2;

use swarm_sim::metrics::Trajectory;
use swarm_sim::recording::{read_messages, RecordingError};
use swarm_sim::rng::SimRng;
use swarm_sim::robot::RobotConfig;

/// The overhead camera as the replay simulates it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Position noise σ, metres.
    pub sigma_xy_m: f64,
    /// Heading noise σ, radians.
    pub sigma_theta_rad: f64,
    /// Frames per second.
    pub rate_hz: f64,
    /// From capture to arrival, seconds.
    pub latency_s: f64,
    /// Fraction of fixes lost.
    pub drop_probability: f64,
    /// No fix is delivered from `start` for `duration` seconds of run time, if set.
    pub withheld: Option<(f64, f64)>,
}

impl Default for CameraModel {
    fn default() -> Self {
        Self {
            sigma_xy_m: 0.002,
            sigma_theta_rad: 0.2f64.to_radians(),
            rate_hz: 30.0,
            latency_s: 0.08,
            drop_probability: 0.02,
            withheld: None,
        }
    }
}

/// Why a run could not be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The run's messages are missing or unreadable.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// The robot's geometry makes no drive.
    #[error("robot geometry: {0}")]
    Geometry(String),
    /// Nothing to replay for the robot.
    #[error("the run holds no {what} for robot {robot}")]
    Empty {
        /// What is missing.
        what: &'static str,
        /// The robot.
        robot: u32,
    },
}

/// What a replay produced.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The fused estimate after each wheel step, as the agent has it then (what it publishes).
    pub estimate: Trajectory,
    /// The fused estimate at each wheel step a fixed lag later (every scan of that moment
    /// received): the filter's trajectory.
    pub fixed_lag: Trajectory,
    /// Its covariance at each sample.
    pub fixed_lag_covariances: Vec<Matrix3<f64>>,
    /// Its covariance at each estimate sample.
    pub covariances: Vec<Matrix3<f64>>,
    /// The robot's true poses.
    pub truth: Trajectory,
    /// Wheel odometry alone, started at the true pose (diagnostic).
    pub wheel_only: Trajectory,
    /// LiDAR odometry alone at each scan, started at the true pose (diagnostic).
    pub lidar_only: Trajectory,
    /// The fused estimate at each scan's stamp, as the filter saw it when the scan arrived.
    pub fused_at_scans: Trajectory,
    /// Milliseconds of LiDAR odometry and fusion per scan.
    pub ms_per_scan: Vec<f64>,
    /// Scans LiDAR odometry refused, wheel readings wheel odometry refused.
    pub lidar_failures: usize,
    /// Wheel readings refused.
    pub wheel_failures: usize,
    /// Overhead fixes delivered.
    pub fixes_delivered: usize,
    /// The filter's refusals.
    pub rejections: Rejections,
    /// The filter's accepted inputs.
    pub accepted: Accepted,
    /// The overhead fixes delivered: capture time and pose.
    pub fixes: Vec<(Stamp, Pose2)>,
    /// Wheel odometry's intervals: from, to, each wheel's mean speed.
    pub wheel_intervals: Vec<swarm_agent::calibration::WheelInterval>,
    /// Each scan LiDAR odometry registered, with what the filter did with it.
    pub scans: Vec<ScanRecord>,
}

/// One registered scan: LiDAR odometry's step and the filter's verdict on it.
#[derive(Debug, Clone)]
pub struct ScanRecord {
    /// The step (pose in the LiDAR's own frame, covariance, points, correspondences, ...).
    pub step: LidarStep,
    /// Whether the filter took it when it arrived.
    pub fused: bool,
    /// Whether the filter's gate refused it when it arrived.
    pub gated: bool,
    /// Whether the filter took it with the pose's or the anchor's prior widened after a run of refusals.
    pub widened: bool,
}

impl Replay {
    /// LiDAR odometry's poses in its own frame of the scans the filter took, by scan stamp.
    pub fn fused_lidar_poses(&self) -> Vec<(Stamp, Pose2)> {
        self.scans.iter().filter(|s| s.fused).map(|s| (s.step.stamp, s.step.pose)).collect()
    }
}

/// The localizer configuration for a simulated robot.
pub fn localizer_config(initial_pose: Option<Pose2>) -> Result<LocalizerConfig, ReplayError> {
    let robot = RobotConfig::default();
    let mut config = LocalizerConfig::new(robot.drive().map_err(|e| ReplayError::Geometry(e.to_string()))?);
    config.fusion.initial_pose = initial_pose.map(|p| (p, Matrix3::from_diagonal(&Vector3::new(1e-8, 1e-8, 1e-8))));
    Ok(config)
}

/// The lag of the fixed-lag trajectory: two scan periods, so that the scan covering a moment
/// has arrived and been fused.
pub const FIXED_LAG_NS: u64 = 250_000_000;

enum Input {
    Wheels(WheelReadings),
    Scan(Scan),
    Fix(GroundTruth),
}

/// Replays robot `robot` of the run in `dir`; `camera` adds simulated overhead fixes.
pub fn replay(dir: &Path, robot: RobotId, camera: Option<&CameraModel>, seed: u64) -> Result<Replay, ReplayError> {
    replay_with_progress(dir, robot, camera, seed, &mut |_, _| {})
}

/// [`replay`], telling `progress` the inputs replayed so far and their number.
pub fn replay_with_progress(
    dir: &Path,
    robot: RobotId,
    camera: Option<&CameraModel>,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Replay, ReplayError> {
    replay_calibrated(dir, robot, camera, seed, None, progress)
}

/// [`replay_with_progress`] with the robot's calibration applied to the localizer.
pub fn replay_calibrated(
    dir: &Path,
    robot: RobotId,
    camera: Option<&CameraModel>,
    seed: u64,
    calibration: Option<&Calibration>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Replay, ReplayError> {
    replay_configured(dir, robot, camera, seed, calibration, &|_| {}, progress)
}

/// [`replay_calibrated`] with `adjust` applied to the localizer's configuration last (a test's
/// contrast: the same run with one part of the model left out).
pub fn replay_configured(
    dir: &Path,
    robot: RobotId,
    camera: Option<&CameraModel>,
    seed: u64,
    calibration: Option<&Calibration>,
    adjust: &dyn Fn(&mut LocalizerConfig),
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Replay, ReplayError> {
    // Wheel readings first, then scans, each family in recorded order: equal times sort by kind.
    let messages = read_messages(dir)?;
    let mut inputs: Vec<(u64, u8, Input)> = Vec::new();
    let mut scans = Vec::new();
    let mut truth = Trajectory::new();
    for message in messages {
        match message {
            SimMessage::WheelReadings(w) if w.robot_id == robot => {
                inputs.push((w.stamp.as_nanos(), 0, Input::Wheels(w)))
            }
            SimMessage::Scan(s) if s.robot_id == robot => {
                scans.push((s.last_point_stamp().as_nanos(), 1, Input::Scan(s)));
            }
            SimMessage::TruePoses(t) => {
                if let Some(r) = t.robots.iter().find(|r| r.robot_id == robot) {
                    truth.push(t.stamp.as_secs_f64(), r.pose);
                }
            }
            _ => {}
        }
    }
    inputs.extend(scans);
    if truth.is_empty() {
        return Err(ReplayError::Empty { what: "true poses", robot: robot.0 });
    }
    if !inputs.iter().any(|(_, _, i)| matches!(i, Input::Scan(_))) {
        return Err(ReplayError::Empty { what: "scans", robot: robot.0 });
    }
    if let Some(camera) = camera {
        let mut rng = SimRng::new(seed);
        let (start, end) = (truth.samples()[0].0, truth.samples()[truth.len() - 1].0);
        let mut k = 0u64;
        loop {
            let t = start + k as f64 / camera.rate_hz;
            if t > end {
                break;
            }
            k += 1;
            let withheld = camera.withheld.is_some_and(|(from, length)| t >= from && t < from + length);
            // Noise is drawn for every frame so that the sequence does not depend on drops.
            let noise = (rng.gaussian(), rng.gaussian(), rng.gaussian());
            if withheld || rng.chance(camera.drop_probability) {
                continue;
            }
            let Some(p) = truth.pose_at(t) else { continue };
            let measured = Pose2::new(
                p.x + camera.sigma_xy_m * noise.0,
                p.y + camera.sigma_xy_m * noise.1,
                se2::wrap_angle(p.theta + camera.sigma_theta_rad * noise.2),
            );
            let (vxy, vt) = (camera.sigma_xy_m.powi(2), camera.sigma_theta_rad.powi(2));
            let Ok(covariance) = Covariance3::from_diagonal([vxy, vxy, vt]) else { continue };
            let stamp = Stamp::from_nanos((t * 1e9).round() as u64);
            let fix = GroundTruth {
                robot_id: robot,
                marker_id: robot.0,
                camera_id: 0,
                incarnation: 1,
                message_id: k,
                stamp,
                pose: measured,
                covariance,
            };
            inputs.push((stamp.as_nanos() + (camera.latency_s * 1e9).round() as u64, 2, Input::Fix(fix)));
        }
    }
    inputs.sort_by_key(|(arrival, order, _)| (*arrival, *order));

    let initial = if camera.is_some() { None } else { truth.pose_at(0.0).or(Some(truth.samples()[0].1)) };
    let mut config = localizer_config(initial)?;
    if let Some(calibration) = calibration {
        calibration.apply(&mut config).map_err(|e| ReplayError::Geometry(e.to_string()))?;
    }
    adjust(&mut config);
    let mut localizer = Localizer::new(config);
    let mut out = Replay {
        estimate: Trajectory::new(),
        covariances: Vec::new(),
        fixed_lag: Trajectory::new(),
        fixed_lag_covariances: Vec::new(),
        truth,
        wheel_only: Trajectory::new(),
        lidar_only: Trajectory::new(),
        fused_at_scans: Trajectory::new(),
        ms_per_scan: Vec::new(),
        lidar_failures: 0,
        wheel_failures: 0,
        fixes_delivered: 0,
        rejections: Rejections::default(),
        accepted: Accepted::default(),
        fixes: Vec::new(),
        wheel_intervals: Vec::new(),
        scans: Vec::new(),
    };
    let (mut wheel_start, mut lidar_start) = (None, None);
    let mut lagged = std::collections::VecDeque::new();
    for (k, (_, _, input)) in inputs.iter().enumerate() {
        progress(k, inputs.len());
        match input {
            Input::Wheels(w) => {
                match localizer.on_wheels(w) {
                    Ok(Some(step)) => {
                        out.wheel_intervals.push((step.previous_stamp, step.stamp, step.wheel_speeds_rad_s.clone()));
                        let start =
                            *wheel_start.get_or_insert_with(|| out.truth.pose_at(step.previous_stamp.as_secs_f64()));
                        if let Some(start) = start {
                            out.wheel_only.push(step.stamp.as_secs_f64(), se2::compose(&start, &step.pose));
                        }
                    }
                    Ok(None) => {}
                    Err(_) => out.wheel_failures += 1,
                }
                if let Some(e) = localizer.estimate() {
                    if out.estimate.push(e.stamp.as_secs_f64(), e.pose) {
                        out.covariances.push(e.covariance);
                    }
                }
                lagged.push_back(w.stamp);
                while lagged.front().is_some_and(|t| t.as_nanos() + FIXED_LAG_NS <= w.stamp.as_nanos()) {
                    let Some(t) = lagged.pop_front() else { break };
                    if let Some(e) = localizer.fusion().estimate_after_input(t) {
                        if out.fixed_lag.push(t.as_secs_f64(), e.pose) {
                            out.fixed_lag_covariances.push(e.covariance);
                        }
                    }
                }
            }
            Input::Scan(s) => {
                let (gated_before, widened_before) =
                    (localizer.fusion().rejections().gated, localizer.fusion().accepted().lidar_widened);
                let started = Instant::now();
                let result = localizer.on_scan(s);
                out.ms_per_scan.push(started.elapsed().as_secs_f64() * 1e3);
                if let Err(LocalizeError::Lidar(_)) = &result {
                    out.lidar_failures += 1;
                }
                if let Some(e) = localizer.fusion().estimate_after_input(s.stamp) {
                    out.fused_at_scans.push(s.stamp.as_secs_f64(), e.pose);
                }
                // A scan the filter refused was still registered: its step is the localizer's last.
                let step = match &result {
                    Ok(step) => Some(step),
                    Err(LocalizeError::Fusion(_)) => localizer.last_lidar_step(),
                    Err(_) => None,
                };
                if let Some(step) = step {
                    out.scans.push(ScanRecord {
                        step: step.clone(),
                        fused: result.is_ok(),
                        gated: localizer.fusion().rejections().gated > gated_before,
                        widened: localizer.fusion().accepted().lidar_widened > widened_before,
                    });
                }
                if let Some(pose) = localizer.lidar_odometry().pose() {
                    let start = *lidar_start.get_or_insert_with(|| out.truth.pose_at(s.stamp.as_secs_f64()));
                    if let Some(start) = start {
                        out.lidar_only.push(s.stamp.as_secs_f64(), se2::compose(&start, &pose));
                    }
                }
            }
            Input::Fix(f) => {
                out.fixes_delivered += 1;
                out.fixes.push((f.stamp, f.pose));
                let _ = localizer.on_ground_truth(f);
            }
        }
    }
    out.rejections = *localizer.fusion().rejections();
    out.accepted = *localizer.fusion().accepted();
    Ok(out)
}

/// The normalised estimation error squared of one estimate sample against the truth: of the
/// whole pose (3 degrees of freedom) and of its position (2) and heading (1) alone, which tell
/// which part the covariance understates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nees {
    /// The sample's time, seconds.
    pub t_s: f64,
    /// (x, y, θ).
    pub pose: f64,
    /// (x, y).
    pub position: f64,
    /// θ.
    pub heading: f64,
}

/// The NEES of each estimate sample whose covariance can be inverted.
pub fn nees(replay: &Replay) -> Vec<Nees> {
    replay
        .fixed_lag
        .samples()
        .iter()
        .zip(&replay.fixed_lag_covariances)
        .filter_map(|((t, p), c)| {
            let q = replay.truth.pose_at(*t)?;
            let e = Vector3::new(p.x - q.x, p.y - q.y, se2::wrap_angle(p.theta - q.theta));
            let pose = (e.transpose() * c.try_inverse()? * e)[(0, 0)];
            let exy = e.fixed_rows::<2>(0).into_owned();
            let position = (exy.transpose() * c.fixed_view::<2, 2>(0, 0).try_inverse()? * exy)[(0, 0)];
            let heading = if c[(2, 2)] > 0.0 { e[2] * e[2] / c[(2, 2)] } else { return None };
            Some(Nees { t_s: *t, pose, position, heading })
        })
        .collect()
}

/// The samples of `nees` at least `spacing_s` apart (neighbouring samples are not independent).
pub fn nees_every(nees: &[Nees], spacing_s: f64) -> Vec<Nees> {
    let mut last = f64::NEG_INFINITY;
    nees.iter()
        .filter(|n| {
            let keep = n.t_s - last >= spacing_s;
            if keep {
                last = n.t_s;
            }
            keep
        })
        .copied()
        .collect()
}

/// Two-sided 95 % bounds of the mean of `samples` independent chi-square variables with `dof`
/// degrees of freedom each (Wilson–Hilferty approximation of the quantiles).
pub fn mean_chi_square_bounds(dof: usize, samples: usize) -> (f64, f64) {
    let k = (dof * samples) as f64;
    let quantile = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
    (quantile(-1.959_964) / samples as f64, quantile(1.959_964) / samples as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi_square_bounds_match_the_tables() {
        // χ²(90): 2.5 % = 65.65, 97.5 % = 118.14.
        let (low, high) = mean_chi_square_bounds(3, 30);
        assert!((low * 30.0 - 65.65).abs() < 0.2 && (high * 30.0 - 118.14).abs() < 0.2, "{low} {high}");
    }
}
