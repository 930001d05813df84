//! Wheel odometry: each servo's readings unwrapped into a wheel angle, the angle increments
//! turned into a body twist by forward kinematics, integrated exactly on SE(2), with the pose
//! covariance grown from each wheel's angle variance and the slip statistic exposed.

use nalgebra::{Matrix3, Vector3};
use swarm_protocols::{Pose2, Stamp, WheelReadings};

use crate::encoders::{Ax12Config, Ax12Unwrapper, WheelAngle};
use crate::kinematics::{BodyTwist, Drive};
use crate::odometry::traction::Traction;
use crate::se2;

/// Tuning of wheel odometry.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelOdometryConfig {
    /// Each wheel's unwrapper.
    pub encoder: Ax12Config,
    /// Per wheel: +1 when the servo's positive sense is the drive's positive wheel speed, −1
    /// when mounted the other way round.
    pub directions: Vec<f64>,
    /// Floor of each wheel's angle-increment variance, rad² per second (unmodelled slip and
    /// backlash: the encoder's own variance says nothing of the ground). The default, with the
    /// fusion's LiDAR scale and anchor walk, makes the fused covariance cover the error of the
    /// simulated 2 % slip over camera gaps (the NEES check in docs/ACCURACY.md).
    pub slip_variance_rad2_per_s: f64,
    /// While a wheel is left out (parked in its blind zone since the odometry started), the
    /// standard deviation added to each wheel's speed, as a fraction of the fastest wheel's: the
    /// wheels left just determine the motion, so nothing averages their slip and no residual
    /// shows it. It grows with the speed, as slip does, and adds nothing at rest. Measured in
    /// the demo: robot 3 started turning at up to 1.45 rad/s on three wheels, its heading ran
    /// 2.5° off within 0.3 s, and the filter, sure of the wheels, gated the scans and the camera.
    pub reduced_drive_slip_fraction: f64,
    /// The standard deviation added to each wheel's speed as a fraction of the fastest wheel's,
    /// always: the base's systematic errors grow with speed (a wheel's true radius ±1 % of the
    /// configured one, tyre slip of 2 ± 2 %, the free rollers' drag making the driven axes
    /// creep), and a floor alone makes a fast robot's wheels look surer than they are. Zero at
    /// rest.
    pub speed_slip_fraction: f64,
    /// The robot stands when, over this long, every wheel's tracked angle stayed within
    /// `standing_span_rad`; a standing step has no slip floor (seconds).
    pub standing_window_s: f64,
    /// How far a standing wheel's tracked angle may move over the window, radians: the read
    /// noise at rest moves the tracked angle by a fraction of the AX-12W's 0.29° step, a wheel
    /// turning at 0.01 rad/s (0.25 mm/s on a 25 mm wheel) crosses two steps in a second.
    pub standing_span_rad: f64,
    /// The floor's friction coefficient, below which a wheel's rim cannot accelerate its
    /// contact ([`crate::odometry::traction`]): a wheel that changes speed faster slips, and
    /// its step's variance takes the slip. The default is a polished floor's 0.35, the low end
    /// of rubber on indoor floors (0.35 polished to 0.6–0.85 dry concrete), so that no floor
    /// makes the wheels look surer than they are; zero or less: no limit.
    pub floor_friction: f64,
}

impl WheelOdometryConfig {
    /// Every wheel mounted the positive way.
    pub fn new(wheels: usize) -> Self {
        Self {
            encoder: Ax12Config::default(),
            directions: vec![1.0; wheels],
            slip_variance_rad2_per_s: 0.002,
            reduced_drive_slip_fraction: 0.15,
            speed_slip_fraction: 0.05,
            standing_window_s: 1.0,
            standing_span_rad: 2.0 * crate::ax12w::position_angle_rad(1),
            floor_friction: 0.35,
        }
    }
}

/// Why a set of readings was refused (nothing changes).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WheelOdometryError {
    /// The message has a different number of wheels from the drive.
    #[error("the drive has {expected} wheels, the readings have {got}")]
    WheelCount {
        /// The drive's.
        expected: usize,
        /// The message's.
        got: usize,
    },
    /// The readings are not newer than the previous ones.
    #[error("readings at {got:?} are not newer than {previous:?}")]
    OutOfOrder {
        /// The previous stamp.
        previous: Stamp,
        /// This one.
        got: Stamp,
    },
}

/// One odometry step.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryStep {
    /// The previous readings' time: the step covers `previous_stamp..stamp`.
    pub previous_stamp: Stamp,
    /// The readings' time.
    pub stamp: Stamp,
    /// `odom_from_base` after the step.
    pub pose: Pose2,
    /// Its covariance (x, y, θ), grown since the start.
    pub covariance: Matrix3<f64>,
    /// The body twist over the step.
    pub twist: BodyTwist,
    /// Its covariance (vx, vy, ω), from the wheels' angle variances and the slip floor.
    pub twist_covariance: Matrix3<f64>,
    /// Each wheel's speed estimate, in the drive's sense, rad/s.
    pub wheel_speeds_rad_s: Vec<f64>,
    /// Per wheel, how the twist moves per unit of fractional error in that wheel's speed (its
    /// ground moving `1 + s` of what it turns): a filter that carries each wheel's slip as a
    /// state maps it into the motion with these. Zero for a wheel left out of the step.
    pub twist_per_wheel_fraction: Vec<Vector3<f64>>,
    /// Mahalanobis size of the wheels' disagreement with any rigid motion (large: slip).
    pub slip_statistic: f64,
    /// Whether any wheel was bridging its blind zone.
    pub bridging: bool,
    /// Whether the robot stands: every wheel tracked and still over the standing window up to
    /// this step. The wheels' absolute encoders then hold the pose; nothing slips.
    pub standing: bool,
}

/// Readings kept before the odometry starts: more than any track needs to start.
const START_READINGS_KEPT: usize = 8;

/// What the standing test keeps of one wheel at a step's end.
#[derive(Debug, Clone, Copy)]
struct Kept {
    /// The tracked angle, when tracked out of the blind zone (not bridged).
    angle: Option<f64>,
    /// The present-speed register's speed.
    register: Option<f64>,
}

/// The readings a step starts from.
#[derive(Debug, Clone)]
struct Previous {
    stamp: Stamp,
    /// Each wheel's angle, none while it is not tracked.
    angles: Vec<Option<WheelAngle>>,
    /// Each wheel's present-speed register, rad/s, none where it said nothing.
    registered: Vec<Option<f64>>,
}

/// Wheel odometry of one robot, in its own odometry frame (the pose at the first readings is
/// the origin).
#[derive(Debug, Clone)]
pub struct WheelOdometry {
    drive: Drive,
    config: WheelOdometryConfig,
    unwrappers: Vec<Ax12Unwrapper>,
    /// The previous readings, as far as a step needs them.
    last: Option<Previous>,
    /// Until the first step (`None` after it): the recent readings' stamps, the sweep's and
    /// each servo's.
    before_start: Option<Vec<(Stamp, Vec<Stamp>)>>,
    /// The wheels' tracked angles and registers at the steps' ends over the standing window
    /// (and the entry just before it).
    recent: std::collections::VecDeque<(Stamp, Vec<Kept>)>,
    /// Whether `recent` holds every step since the odometry started.
    recent_since_start: bool,
    origin: Option<Stamp>,
    pose: Pose2,
    covariance: Matrix3<f64>,
    traction: Traction,
}

impl WheelOdometry {
    /// Odometry for `drive`; `config.directions` must have one entry per wheel (missing ones
    /// count as +1).
    pub fn new(drive: Drive, config: WheelOdometryConfig) -> Self {
        let traction = Traction::new(drive.wheel_count(), config.floor_friction);
        let unwrappers = (0..drive.wheel_count()).map(|_| Ax12Unwrapper::new(config.encoder.clone())).collect();
        Self {
            drive,
            config,
            unwrappers,
            last: None,
            before_start: Some(Vec::new()),
            recent: std::collections::VecDeque::new(),
            recent_since_start: true,
            origin: None,
            pose: Pose2::default(),
            covariance: Matrix3::zeros(),
            traction,
        }
    }

    /// When enough wheels were first tracked: the time of the odometry frame's origin.
    pub fn origin(&self) -> Option<Stamp> {
        self.origin
    }

    /// The pose now.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Its covariance.
    pub fn covariance(&self) -> Matrix3<f64> {
        self.covariance
    }

    /// Each wheel's unwrapper (for counters and health).
    pub fn unwrappers(&self) -> &[Ax12Unwrapper] {
        &self.unwrappers
    }

    /// Takes one set of readings. Returns the step once enough wheels are tracked to determine
    /// the motion; the first step reaches back to the first of the readings that started their
    /// tracks (or, when it cannot, those readings only start the odometry and give `None`). A wheel
    /// whose encoder is not tracked yet (one parked in the blind zone when the agent starts) or
    /// any more is left out while the others still determine the twist. When they do not, a
    /// wheel not tracked at both ends of the interval enters with the mean of its present-speed
    /// register's speeds at both ends, which stay valid in the blind zone: two wheels parked in
    /// the zone at start (one time in eight for four wheels placed at random) would otherwise
    /// leave the robot with no odometry until it moves.
    pub fn update(&mut self, readings: &WheelReadings) -> Result<Option<OdometryStep>, WheelOdometryError> {
        let expected = self.drive.wheel_count();
        if readings.wheels.len() != expected {
            return Err(WheelOdometryError::WheelCount { expected, got: readings.wheels.len() });
        }
        if let Some(previous) = &self.last {
            if readings.stamp <= previous.stamp {
                return Err(WheelOdometryError::OutOfOrder { previous: previous.stamp, got: readings.stamp });
            }
        }
        if let Some(kept) = &mut self.before_start {
            kept.push((readings.stamp, readings.wheels.iter().map(|w| w.stamp).collect()));
            if kept.len() > START_READINGS_KEPT {
                kept.remove(0);
            }
        }
        let angles: Vec<Option<WheelAngle>> = self
            .unwrappers
            .iter_mut()
            .zip(&readings.wheels)
            .map(|(unwrapper, reading)| {
                // Every outcome leaves the unwrapper's state as the wheel's angle (none until tracked).
                unwrapper.step(reading);
                unwrapper.state()
            })
            .collect();
        let tracked: Vec<usize> = (0..expected).filter(|&i| angles[i].is_some()).collect();
        // Each wheel's speed as its present-speed register gives it, decoded once.
        let registered: Vec<Option<f64>> =
            (0..expected).map(|i| self.unwrappers[i].register_speed_rad_s(&readings.wheels[i])).collect();
        // The register speaks only when the tracked wheels alone do not determine the motion.
        let usable: Vec<usize> = if self.drive_of(&tracked).is_some() {
            tracked.clone()
        } else {
            (0..expected).filter(|&i| angles[i].is_some() || registered[i].is_some()).collect()
        };
        let Some(drive_now) = self.drive_of(&usable) else {
            return Ok(None);
        };
        let now = Previous { stamp: readings.stamp, angles: angles.clone(), registered: registered.clone() };
        let replaced = self.last.replace(now);
        // The first step covers the readings that started the tracks.
        let start = self.start_of_tracks(&usable, &tracked);
        let previous = match (start, replaced) {
            (Some(start), _) => {
                self.origin = Some(start.stamp);
                start
            }
            (None, Some(previous)) => previous,
            (None, None) => {
                self.origin = Some(readings.stamp);
                return Ok(None);
            }
        };
        let Previous { stamp: previous_stamp, angles: previous, registered: previous_registered } = previous;
        // The wheels tracked at both readings make this step, with those the register speaks for.
        let both: Vec<usize> = tracked.iter().copied().filter(|&i| previous[i].is_some()).collect();
        // Not at start-up either, when no wheel is tracked yet: the unwrappers track every wheel
        // out of the zone within a few readings, and their angle increments are far surer than
        // a register's speed of the moment.
        let by_register: Vec<usize> = if both.is_empty() || self.drive_of(&both).is_some() {
            Vec::new()
        } else {
            (0..expected)
                .filter(|&i| !both.contains(&i) && registered[i].is_some() && previous_registered[i].is_some())
                .collect()
        };
        let mut used: Vec<usize> = both.iter().chain(&by_register).copied().collect();
        used.sort_unstable();
        let drive = if used == usable {
            drive_now
        } else {
            match self.drive_of(&used) {
                Some(d) => d,
                None => return Ok(None),
            }
        };
        let pairs: Vec<(usize, WheelAngle, WheelAngle)> =
            both.iter().filter_map(|&i| Some((i, angles[i]?, previous[i]?))).collect();
        // Standing wheels do not slip: their absolute encoders hold the pose, and they alone
        // make a standing step (a wheel parked in the blind zone adds only its bridge's
        // wander). The step's own increments count too: the first step reaches back past the
        // kept angles.
        let still = self.still_wheels(readings.stamp, &angles, &registered).filter(|still| {
            still.iter().all(|i| {
                pairs
                    .iter()
                    .any(|(j, a, b)| j == i && (a.angle_rad - b.angle_rad).abs() <= self.config.standing_span_rad)
            })
        });
        let standing = still.is_some();
        let still_drive = still.filter(|still| *still != used).and_then(|still| Some((self.drive_of(&still)?, still)));
        let (used, drive, pairs, by_register) = match still_drive {
            Some((still_drive, still)) => {
                let pairs = pairs.into_iter().filter(|(i, _, _)| still.contains(i)).collect();
                (still, still_drive, pairs, Vec::new())
            }
            None => (used, drive, pairs, by_register),
        };
        let dt = readings.stamp.seconds_since(previous_stamp);
        let direction = |i: usize| self.config.directions.get(i).copied().unwrap_or(1.0);
        // The mean wheel speed over the interval: the angle increment over the time; for a wheel
        // not tracked, the mean of its register's speeds at the interval's two ends (the register
        // is the speed of the moment: its value at one end alone is off by half the interval's
        // change while the wheel accelerates).
        let speeds: Vec<f64> = used
            .iter()
            .map(|&i| match pairs.iter().find(|(j, _, _)| *j == i) {
                Some((_, a, b)) => direction(i) * (a.angle_rad - b.angle_rad) / dt,
                None => direction(i) * 0.5 * (registered[i].unwrap_or(0.0) + previous_registered[i].unwrap_or(0.0)),
            })
            .collect();
        let solution =
            drive.forward(&speeds).map_err(|_| WheelOdometryError::WheelCount { expected, got: speeds.len() })?;
        // Variance of each wheel's speed over the interval: what the tracked angle's variance
        // gained or lost over it (the tracker's errors at consecutive readings are all but the
        // same, so a steady variance adds nothing, while the growth over a blind-zone bridge and
        // the correction that ends it do), and the slip floor.
        let slip_floor = if standing { 0.0 } else { self.config.slip_variance_rad2_per_s / dt };
        let wheel_variance = pairs
            .iter()
            .map(|(_, a, b)| (a.angle_variance_rad2 - b.angle_variance_rad2).abs() / (dt * dt) + slip_floor)
            .fold(0.0, f64::max);
        let register_variance = by_register
            .iter()
            .map(|&i| self.unwrappers[i].register_sigma_rad_s().powi(2) + slip_floor)
            .fold(0.0, f64::max);
        let wheel_variance = wheel_variance.max(register_variance);
        let fastest = speeds.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let wheel_variance = wheel_variance + (self.config.speed_slip_fraction * fastest).powi(2);
        let wheel_variance = if used.len() < expected {
            wheel_variance + (self.config.reduced_drive_slip_fraction * fastest).powi(2)
        } else {
            wheel_variance
        };
        let wheel_variance = wheel_variance + traction_slip(&self.drive, &mut self.traction, &used, &speeds, dt);
        let twist_covariance = drive.twist_covariance(wheel_variance.sqrt());
        let step = se2::integrate(&self.pose, &solution.twist, dt);
        self.covariance = se2::propagate_covariance(&self.covariance, &step, &twist_covariance);
        self.pose = Pose2::new(step.pose.x, step.pose.y, se2::wrap_angle(step.pose.theta));
        // A wheel left out gets the speed the twist gives it.
        let implied = self.drive.inverse(&solution.twist);
        let per_used = drive.twist_per_wheel_fraction(&speeds);
        let twist_per_wheel_fraction = (0..expected)
            .map(|i| used.iter().position(|&u| u == i).and_then(|k| per_used.get(k).copied()).unwrap_or_default())
            .collect();
        self.before_start = None;
        Ok(Some(OdometryStep {
            previous_stamp,
            stamp: readings.stamp,
            pose: self.pose,
            covariance: self.covariance,
            twist: solution.twist,
            twist_covariance,
            wheel_speeds_rad_s: (0..expected)
                .map(|i| angles[i].map_or(implied[i], |a| direction(i) * a.speed_rad_s))
                .collect(),
            twist_per_wheel_fraction,
            slip_statistic: solution.slip_statistic(wheel_variance.sqrt()),
            bridging: pairs.len() < expected || angles.iter().flatten().any(|a| a.bridging),
            standing,
        }))
    }

    /// Keeps the wheels' state at `stamp` (a step's end) and, when the robot stands, says which
    /// wheels hold it: those out of the blind zone that moved less than the standing span over
    /// the standing window, or, before the window has filled, since the odometry started (the
    /// robot stands when it starts, and shows it moves within a reading or two when it does
    /// not). They must determine the motion, and every other wheel (parked in the blind zone,
    /// its angle bridged on the speed register, or never tracked) must have its register read
    /// zero within three standard errors over the same time. A still wheel must be tracked
    /// throughout, save before its track started at start-up.
    fn still_wheels(
        &mut self,
        stamp: Stamp,
        angles: &[Option<WheelAngle>],
        registered: &[Option<f64>],
    ) -> Option<Vec<usize>> {
        let window_ns = (self.config.standing_window_s * 1e9) as u64;
        let window_start = stamp.as_nanos().saturating_sub(window_ns);
        let state = angles
            .iter()
            .zip(registered)
            .map(|(a, r)| Kept { angle: a.filter(|a| !a.bridging).map(|a| a.angle_rad), register: *r });
        self.recent.push_back((stamp, state.collect()));
        while self.recent.get(1).is_some_and(|(at, _)| at.as_nanos() <= window_start) {
            self.recent.pop_front();
            self.recent_since_start = false;
        }
        let full = self.recent.front().is_some_and(|(at, _)| at.as_nanos() <= window_start);
        if window_ns == 0 || !(full || self.recent_since_start) {
            return None;
        }
        let still_wheel = |i: usize| {
            let mut span = (f64::INFINITY, f64::NEG_INFINITY);
            for (_, kept) in &self.recent {
                match kept.get(i).and_then(|k| k.angle) {
                    Some(angle) => span = (span.0.min(angle), span.1.max(angle)),
                    // Untracked after it was tracked, or in a full window: not known to stand.
                    None if full || span.0.is_finite() => return false,
                    None => {}
                }
            }
            span.0.is_finite() && span.1 - span.0 <= self.config.standing_span_rad
        };
        let register_reads_zero = |i: usize| {
            let speeds: Option<Vec<f64>> = self.recent.iter().map(|(_, kept)| kept.get(i)?.register).collect();
            let speeds = speeds.filter(|v| !v.is_empty())?;
            let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
            let standard_error = self.unwrappers.get(i)?.register_sigma_rad_s() / (speeds.len() as f64).sqrt();
            Some(mean.abs() <= 3.0 * standard_error)
        };
        let still: Vec<usize> = (0..angles.len()).filter(|&i| still_wheel(i)).collect();
        let others_read_zero =
            (0..angles.len()).filter(|i| !still.contains(i)).all(|i| register_reads_zero(i) == Some(true));
        (others_read_zero && self.drive_of(&still).is_some()).then_some(still)
    }

    /// The earliest recent readings at which every wheel in `usable` was among the readings
    /// that started its track, with those wheels' angles then: where the odometry can start
    /// rather than at the readings it first determines the motion at (a track starts only
    /// once several readings agree, and the robot may move in the meantime). `None` when a
    /// usable wheel is not tracked (its register speaks for it) or its track began later,
    /// and after the first step.
    fn start_of_tracks(&self, usable: &[usize], tracked: &[usize]) -> Option<Previous> {
        let kept = self.before_start.as_ref()?;
        if usable.iter().any(|i| !tracked.contains(i)) {
            return None;
        }
        let expected = self.drive.wheel_count();
        // The newest entry is the present readings: a start there is no earlier than today's.
        let earlier = &kept[..kept.len().saturating_sub(1)];
        earlier.iter().find_map(|(stamp, wheel_stamps)| {
            let mut angles = vec![None; expected];
            for &i in usable {
                angles[i] = Some(self.unwrappers[i].angle_at_start(*wheel_stamps.get(i)?)?);
            }
            Some(Previous { stamp: *stamp, angles, registered: vec![None; expected] })
        })
    }

    /// The drive made of the wheels `tracked`: the whole drive when all are, a reduced one when
    /// they still determine the motion, else `None`.
    fn drive_of(&self, tracked: &[usize]) -> Option<Drive> {
        if tracked.len() == self.drive.wheel_count() {
            Some(self.drive.clone())
        } else {
            self.drive.with_wheels(tracked)
        }
    }
}

/// The variance of wheel speed (rad/s)² that slip against the floor's grip adds over a step of
/// `dt_s` in which the `used` wheels of `drive` turned at `speeds`: the largest wheel's, as the
/// drive's covariance takes one spread for all wheels.
fn traction_slip(drive: &Drive, traction: &mut Traction, used: &[usize], speeds: &[f64], dt_s: f64) -> f64 {
    // A wheel's rim speed along its driven axis per rad/s: the length of its row's translation
    // part is 1 / r.
    let per_rad = |i: usize| drive.wheel_row(i).map(|row| row[0].hypot(row[1])).filter(|n| *n > 0.0);
    let rims: Vec<Option<f64>> = (0..drive.wheel_count())
        .map(|i| {
            let k = used.iter().position(|&u| u == i)?;
            Some(speeds[k] / per_rad(i)?)
        })
        .collect();
    traction
        .step(&rims, dt_s)
        .iter()
        .enumerate()
        .map(|(i, v)| v * per_rad(i).unwrap_or(0.0).powi(2))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ax12w::{position_ticks, signed_word, RANGE_DEG, SPEED_UNIT_RAD_S};
    use swarm_protocols::{RobotId, WheelReading};

    /// Noise-free readings of wheels at `angles` turning at `speeds` (garbage 1023 in the zone).
    fn readings(stamp: Stamp, angles: &[f64], speeds: &[f64]) -> WheelReadings {
        let wheels = angles
            .iter()
            .zip(speeds)
            .map(|(&a, &v)| {
                let wrapped = a.rem_euclid(std::f64::consts::TAU);
                let position_raw =
                    if wrapped <= RANGE_DEG.to_radians() { position_ticks(wrapped).round() as u16 } else { 1023 };
                let speed_raw = signed_word((v / SPEED_UNIT_RAD_S).round() as i32);
                WheelReading { stamp, position_raw, speed_raw, load_raw: 0 }
            })
            .collect();
        WheelReadings { robot_id: RobotId(1), incarnation: 1, message_id: 0, stamp, wheels }
    }

    #[test]
    fn the_first_step_covers_the_readings_that_started_the_tracks() {
        // A robot driving off from its first reading: the tracks start only once four readings
        // agree, and the motion before that is in the first step, not lost.
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let twist = BodyTwist { vx_m_s: 0.2, vy_m_s: 0.0, omega_rad_s: 0.5 };
        let speeds = drive.inverse(&twist);
        let mut odometry = WheelOdometry::new(drive, WheelOdometryConfig::new(4));
        let mut angles = vec![0.5, 1.0, 1.5, 2.0];
        let mut first = None;
        for k in 0..10u64 {
            if k > 0 {
                angles.iter_mut().zip(&speeds).for_each(|(a, v)| *a += v * 0.02);
            }
            let stamp = Stamp(1_000_000_000 + k * 20_000_000);
            if let Some(step) = odometry.update(&readings(stamp, &angles, &speeds)).expect("valid readings") {
                first.get_or_insert((k, step));
            }
        }
        let (k, step) = first.expect("odometry ran");
        assert!(k <= 4, "the first step came at reading {k}");
        assert_eq!(step.previous_stamp, Stamp(1_000_000_000), "it starts at the first reading");
        assert_eq!(odometry.origin(), Some(Stamp(1_000_000_000)));
        let expected = se2::integrate(&Pose2::default(), &twist, step.stamp.seconds_since(step.previous_stamp)).pose;
        assert!((step.pose.x - expected.x).hypot(step.pose.y - expected.y) < 1e-3, "{:?} vs {expected:?}", step.pose);
        assert!((step.pose.theta - expected.theta).abs() < 0.01, "{:?} vs {expected:?}", step.pose);
    }

    #[test]
    fn a_constant_twist_integrates_to_its_arc() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let twist = BodyTwist { vx_m_s: 0.1, vy_m_s: 0.05, omega_rad_s: 0.3 };
        let speeds = drive.inverse(&twist);
        let mut odometry = WheelOdometry::new(drive, WheelOdometryConfig::new(4));
        let mut angles = vec![0.5, 1.0, 1.5, 2.0];
        let (dt, steps) = (0.02, 250);
        let mut last = None;
        for k in 0..=steps {
            if k > 0 {
                angles.iter_mut().zip(&speeds).for_each(|(a, v)| *a += v * dt);
            }
            let stamp = Stamp(1_000_000_000 + k * 20_000_000);
            last = odometry.update(&readings(stamp, &angles, &speeds)).expect("valid readings").or(last);
        }
        let last = last.expect("odometry ran");
        // The odometry frame starts at the first of the readings that started the tracks.
        let origin = odometry.origin().expect("started");
        assert_eq!(origin, Stamp(1_000_000_000));
        let expected = se2::integrate(&Pose2::default(), &twist, last.stamp.seconds_since(origin)).pose;
        let error = (last.pose.x - expected.x).hypot(last.pose.y - expected.y);
        assert!(error < 0.01, "{:?} vs {expected:?}", last.pose);
        assert!(se2::wrap_angle(last.pose.theta - expected.theta).abs() < 0.01);
        assert!(last.covariance[(0, 0)] > 0.0 && last.covariance[(2, 2)] > 0.0);
    }

    /// Spins at +1 rad/s, reverses to −1 rad/s between two readings and holds it; the heading
    /// variance the odometry claims over the 0.3 s from the reversal on.
    fn heading_variance_over_a_reversal(floor_friction: f64) -> f64 {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let config = WheelOdometryConfig { floor_friction, ..WheelOdometryConfig::new(4) };
        let mut odometry = WheelOdometry::new(drive.clone(), config);
        let mut angles = vec![0.5, 1.0, 1.5, 2.0];
        let (mut before, mut after) = (None, None);
        for k in 0..=60u64 {
            let omega = if k <= 40 { 1.0 } else { -1.0 };
            let speeds = drive.inverse(&BodyTwist { vx_m_s: 0.0, vy_m_s: 0.0, omega_rad_s: omega });
            if k > 0 {
                angles.iter_mut().zip(&speeds).for_each(|(a, v)| *a += v * 0.02);
            }
            let step = odometry.update(&readings(Stamp(k * 20_000_000), &angles, &speeds)).expect("valid readings");
            if let Some(step) = step {
                if k == 40 {
                    before = Some(step.covariance[(2, 2)]);
                }
                if k == 55 {
                    after = Some(step.covariance[(2, 2)]);
                }
            }
        }
        after.expect("odometry ran") - before.expect("odometry ran")
    }

    #[test]
    fn a_reversal_faster_than_the_floor_allows_claims_the_slip() {
        // The rims reverse by 0.15 m/s, which the encoders' tracks show over two readings; a
        // floor of μ 0.35 lets the contacts follow at 3.4 m/s², so the rims lead by about 1 mm:
        // 0.43° of heading on this base, beside the 0.29° the wheels claim over 0.3 s anyway.
        let with = heading_variance_over_a_reversal(0.35);
        let without = heading_variance_over_a_reversal(0.0);
        let slip = (with - without).sqrt().to_degrees();
        assert!(slip > 0.3 && slip < 0.6, "{slip}°");
        assert!(without.sqrt().to_degrees() < 0.4, "{without}");
    }

    /// Wheel 0 rests deep in the zone (330°) and reads garbage; the robot stands for 10 readings,
    /// then drives along x at 0.15 m/s: 100 readings 20 ms apart, and whether it drives.
    fn parked_wheel_stream(drive: &Drive) -> Vec<(WheelReadings, bool)> {
        let speeds = drive.inverse(&BodyTwist { vx_m_s: 0.15, vy_m_s: 0.0, omega_rad_s: 0.0 });
        let mut angles = vec![330f64.to_radians(), 1.0, 2.0, 3.0];
        let mut garbage = 12345u64;
        (0..100u64)
            .map(|k| {
                let driving = k >= 10;
                if driving {
                    angles.iter_mut().zip(&speeds).for_each(|(a, v)| *a += v * 0.02);
                }
                let stamp = Stamp(1_000_000_000 + k * 20_000_000);
                let now_speeds: Vec<f64> = if driving { speeds.clone() } else { vec![0.0; 4] };
                let mut r = readings(stamp, &angles, &now_speeds);
                if angles[0].rem_euclid(std::f64::consts::TAU) > RANGE_DEG.to_radians() {
                    garbage = garbage.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    r.wheels[0].position_raw = ((garbage >> 33) % 1024) as u16;
                }
                (r, driving)
            })
            .collect()
    }

    #[test]
    fn a_wheel_parked_in_the_blind_zone_is_left_out_until_it_is_tracked() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let mut odometry = WheelOdometry::new(drive.clone(), WheelOdometryConfig::new(4));
        let mut first_step = None;
        let mut last = None;
        for (k, (r, _)) in parked_wheel_stream(&drive).iter().enumerate() {
            if let Some(step) = odometry.update(r).expect("valid readings") {
                first_step.get_or_insert(k);
                last = Some(step);
            }
        }
        // Three wheels determine the twist: the odometry runs before wheel 0 leaves the zone.
        assert!(first_step.expect("odometry ran") < 10, "{first_step:?}");
        let last = last.expect("steps");
        // 90 steps of 20 ms at 0.15 m/s along x.
        assert!((last.pose.x - 0.15 * 1.8).abs() < 0.005 && last.pose.y.abs() < 0.005, "{:?}", last.pose);
        assert!(odometry.unwrappers()[0].state().is_some(), "wheel 0 tracked once it left the zone");
    }

    /// Wheels 0 and 1 parked in the blind zone (reading garbage), 2 and 3 out of it; at rest for
    /// 10 readings, then the robot accelerates along x at `a` m/s², the parked wheels turning
    /// towards the zone's far end so they stay in it: the steps from the start of the motion.
    fn accelerating_with_two_parked(odometry: &mut WheelOdometry, drive: &Drive, a: f64) -> Vec<(f64, OdometryStep)> {
        let per_m_s = drive.inverse(&BodyTwist { vx_m_s: 1.0, vy_m_s: 0.0, omega_rad_s: 0.0 });
        let start: Vec<f64> = per_m_s
            .iter()
            .enumerate()
            .map(|(i, w)| match i {
                0 | 1 if *w > 0.0 => 302f64.to_radians(),
                0 | 1 => 358f64.to_radians(),
                _ => 1.0 + i as f64,
            })
            .collect();
        let (dt, mut garbage, mut steps) = (0.02, 12345u64, Vec::new());
        for k in 0..18u64 {
            let t = k.saturating_sub(10) as f64 * dt;
            let angles: Vec<f64> = start.iter().zip(&per_m_s).map(|(s, w)| s + w * 0.5 * a * t * t).collect();
            let speeds: Vec<f64> = per_m_s.iter().map(|w| w * a * t).collect();
            let mut r = readings(Stamp(1_000_000_000 + k * 20_000_000), &angles, &speeds);
            for wheel in &mut r.wheels[..2] {
                garbage = garbage.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                wheel.position_raw = ((garbage >> 33) % 1024) as u16;
            }
            if let Some(step) = odometry.update(&r).expect("valid readings") {
                if k > 10 {
                    steps.push((t, step));
                }
            }
        }
        steps
    }

    #[test]
    fn a_wheel_the_register_speaks_for_moves_by_the_mean_speed_of_the_interval_not_its_end() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let mut odometry = WheelOdometry::new(drive.clone(), WheelOdometryConfig::new(4));
        let a = 2.0;
        let steps = accelerating_with_two_parked(&mut odometry, &drive, a);
        assert_eq!(steps.len(), 7, "a step at every reading of the motion");
        assert!(odometry.unwrappers()[0].state().is_none() && odometry.unwrappers()[1].state().is_none());
        // Each interval's mean speed is a·(t − dt/2); its end's is a·t, 20 mm/s more, which the
        // two register wheels would carry into the twist.
        for (t, step) in &steps {
            let mean = a * (t - 0.01);
            assert!((step.twist.vx_m_s - mean).abs() < 4e-3, "at {t} s: {} against {mean}", step.twist.vx_m_s);
        }
    }

    #[test]
    fn at_start_up_the_registers_wait_for_the_unwrappers() {
        // Every wheel out of the zone, accelerating from the first reading: the first steps come
        // from tracked angles (those that started the tracks), not from the registers of wheels
        // not yet tracked, which give the speed at the interval's end.
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let per_m_s = drive.inverse(&BodyTwist { vx_m_s: 1.0, vy_m_s: 0.0, omega_rad_s: 0.0 });
        let mut odometry = WheelOdometry::new(drive, WheelOdometryConfig::new(4));
        let a = 2.0;
        for k in 0..10u64 {
            let t = k as f64 * 0.02;
            let angles: Vec<f64> =
                per_m_s.iter().enumerate().map(|(i, w)| 0.5 + i as f64 * 0.5 + w * 0.5 * a * t * t).collect();
            let speeds: Vec<f64> = per_m_s.iter().map(|w| w * a * t).collect();
            let step = odometry.update(&readings(Stamp(1_000_000_000 + k * 20_000_000), &angles, &speeds));
            if let Some(step) = step.expect("valid readings") {
                let tracked = odometry.unwrappers().iter().filter(|u| u.state().is_some()).count();
                assert!(tracked >= 3, "a step at reading {k} with {tracked} wheels tracked");
                let ends = [step.previous_stamp, step.stamp].map(|s| s.seconds_since(Stamp(1_000_000_000)));
                let mean = a * 0.5 * (ends[0] + ends[1]);
                assert!((step.twist.vx_m_s - mean).abs() < 5e-3, "{} m/s against the mean {mean}", step.twist.vx_m_s);
                return;
            }
        }
        panic!("no step in 10 readings");
    }

    #[test]
    fn with_two_wheels_parked_in_the_blind_zone_the_registers_carry_the_odometry() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let mut odometry = WheelOdometry::new(drive.clone(), WheelOdometryConfig::new(4));
        // The control: the same wheels with the registers not used give no odometry at all.
        let mut config = WheelOdometryConfig::new(4);
        config.encoder.use_present_speed = false;
        let mut without_registers = WheelOdometry::new(drive, config);
        let mut control_steps = 0;
        // Wheels 0 and 1 rest deep in the zone, reading garbage positions and a zero speed.
        let angles = [330f64.to_radians(), 320f64.to_radians(), 1.0, 2.0];
        let (mut steps, mut garbage) = (Vec::new(), 12345u64);
        for k in 0..50u64 {
            let mut r = readings(Stamp(1_000_000_000 + k * 20_000_000), &angles, &[0.0; 4]);
            for wheel in &mut r.wheels[..2] {
                garbage = garbage.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                wheel.position_raw = ((garbage >> 33) % 1024) as u16;
            }
            steps.extend(odometry.update(&r).expect("valid readings"));
            control_steps += usize::from(without_registers.update(&r).expect("valid readings").is_some());
        }
        assert_eq!(control_steps, 0, "two wheels do not determine the motion");
        assert!(steps.len() > 40, "{} steps at rest", steps.len());
        let last = steps.last().expect("steps");
        assert_eq!((last.twist.vx_m_s, last.twist.vy_m_s, last.twist.omega_rad_s), (0.0, 0.0, 0.0));
        assert!(last.twist_covariance[(0, 0)] > 0.0, "the registers' noise is in the covariance");
        assert!(odometry.unwrappers()[0].state().is_none() && odometry.unwrappers()[1].state().is_none());
    }

    #[test]
    fn on_three_wheels_the_twist_is_less_sure_while_driving_and_as_sure_at_rest() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let stream = parked_wheel_stream(&drive);
        // The turn rate's variance at each step, with and without the three-wheel rule, and
        // whether the step was driven on three wheels (wheel 0 not yet tracked).
        let run = |fraction: f64| {
            let config = WheelOdometryConfig { reduced_drive_slip_fraction: fraction, ..WheelOdometryConfig::new(4) };
            let mut odometry = WheelOdometry::new(drive.clone(), config);
            let mut out = Vec::new();
            for (r, driving) in &stream {
                if let Some(step) = odometry.update(r).expect("valid readings") {
                    let on_three = odometry.unwrappers()[0].state().is_none();
                    out.push((step.twist_covariance[(2, 2)], *driving, on_three));
                }
            }
            out
        };
        let (with, without) = (run(WheelOdometryConfig::new(4).reduced_drive_slip_fraction), run(0.0));
        assert_eq!(with.len(), without.len());
        let mut driven_on_three = 0;
        for ((a, driving, on_three), (b, ..)) in with.iter().zip(&without) {
            match (driving, on_three) {
                (true, true) => {
                    driven_on_three += 1;
                    assert!(*a > 2.0 * b, "driving on three wheels: {a} vs {b} without the rule");
                }
                (false, _) => assert_eq!(a, b, "at rest the rule adds nothing"),
                _ => {}
            }
        }
        assert!(driven_on_three > 3, "{driven_on_three} steps driven on three wheels");
    }

    #[test]
    fn bad_readings_are_refused_and_change_nothing() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let mut odometry = WheelOdometry::new(drive, WheelOdometryConfig::new(4));
        let three = readings(Stamp(10), &[0.5, 0.5, 0.5], &[0.0; 3]);
        assert!(matches!(odometry.update(&three), Err(WheelOdometryError::WheelCount { expected: 4, got: 3 })));
        // The encoders need a few agreeing readings to start, then the odometry runs.
        let mut stamp = 0;
        let started = std::iter::from_fn(|| {
            stamp += 10_000_000;
            Some(odometry.update(&readings(Stamp(stamp), &[0.5; 4], &[0.0; 4])))
        })
        .take(10)
        .position(|r| matches!(r, Ok(Some(_))));
        assert!(started.is_some_and(|i| i >= 1), "{started:?}");
        assert!(matches!(
            odometry.update(&readings(Stamp(stamp), &[0.6; 4], &[0.0; 4])),
            Err(WheelOdometryError::OutOfOrder { .. })
        ));
        assert_eq!(odometry.pose(), Pose2::default());
    }

    /// Readings of wheels at `ticks` (raw positions), the register reading `speed_units`.
    fn raw_readings(stamp: Stamp, ticks: &[u16], speed_units: i32) -> WheelReadings {
        let wheels = ticks
            .iter()
            .map(|&position_raw| WheelReading { stamp, position_raw, speed_raw: signed_word(speed_units), load_raw: 0 })
            .collect();
        WheelReadings { robot_id: RobotId(1), incarnation: 1, message_id: 0, stamp, wheels }
    }

    /// Ten seconds of a robot at rest whose position readings hop between neighbouring steps
    /// (and its speed registers by a unit), under `config`; each step's `standing` and the
    /// pose covariance at the end.
    fn at_rest(config: WheelOdometryConfig) -> (Vec<bool>, Matrix3<f64>) {
        at_rest_parked(config, false)
    }

    /// [`at_rest`], with wheel 0 parked in the blind zone when `parked` (its position reads
    /// anything).
    fn at_rest_parked(config: WheelOdometryConfig, parked: bool) -> (Vec<bool>, Matrix3<f64>) {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        let mut odometry = WheelOdometry::new(drive, config);
        let mut standing = Vec::new();
        for k in 0..500u64 {
            let hop = [(k % 3 == 0) as u16, (k % 5 == 0) as u16, (k % 2) as u16, (k % 7 == 1) as u16];
            let mut ticks: Vec<u16> = [200, 400, 600, 800].iter().zip(hop).map(|(t, h)| t + h).collect();
            if parked {
                ticks[0] = ((k * 337 + 91) % 1024) as u16;
            }
            let units = [0, 1, -1][(k % 3) as usize];
            let stamp = Stamp(1_000_000_000 + k * 20_000_000);
            if let Some(step) = odometry.update(&raw_readings(stamp, &ticks, units)).expect("valid readings") {
                standing.push(step.standing);
            }
        }
        (standing, odometry.covariance())
    }

    #[test]
    fn wheels_that_hold_still_stand_and_their_pose_does_not_grow_uncertain() {
        let (standing, held) = at_rest(WheelOdometryConfig::new(4));
        assert!(
            standing.len() > 450 && standing.iter().all(|s| *s),
            "{} of {} steps standing",
            standing.iter().filter(|s| **s).count(),
            standing.len()
        );
        let (_, floored) = at_rest(WheelOdometryConfig { standing_window_s: 0.0, ..WheelOdometryConfig::new(4) });
        // Ten seconds of the slip floor: 8.4e-6 m² and 7.5e-4 rad²; standing, what the trackers'
        // variances do: 3.2e-8 m² and 2.8e-6 rad².
        assert!(floored[(0, 0)] > 4e-6 && floored[(2, 2)] > 4e-4, "{floored}");
        assert!(held[(0, 0)] < 1e-7 && held[(2, 2)] < 1e-5, "{held}");
    }

    #[test]
    fn a_wheel_parked_in_the_blind_zone_does_not_keep_the_others_from_standing() {
        let (standing, held) = at_rest_parked(WheelOdometryConfig::new(4), true);
        let count = standing.iter().filter(|s| **s).count();
        assert!(standing.len() > 450 && count == standing.len(), "{count} of {} steps standing", standing.len());
        let (_, floored) =
            at_rest_parked(WheelOdometryConfig { standing_window_s: 0.0, ..WheelOdometryConfig::new(4) }, true);
        eprintln!("parked: held {} {}, floored {} {}", held[(0, 0)], held[(2, 2)], floored[(0, 0)], floored[(2, 2)]);
        assert!(held[(0, 0)] < 1e-7 && held[(2, 2)] < 1e-5, "{held}");
        assert!(floored[(0, 0)] > 4e-6, "{floored}");
    }

    #[test]
    fn a_robot_creeping_or_driving_off_does_not_stand() {
        let drive = Drive::omni4_x(0.029, 0.075).expect("geometry");
        for twist in [
            // 1.5 mm/s: two position steps in a fifth of a second.
            BodyTwist { vx_m_s: 0.0015, vy_m_s: 0.0, omega_rad_s: 0.0 },
            // A fast turn from the first reading, as the demo's robots start.
            BodyTwist { vx_m_s: 0.0, vy_m_s: 0.0, omega_rad_s: 1.45 },
        ] {
            let speeds = drive.inverse(&twist);
            let mut odometry = WheelOdometry::new(drive.clone(), WheelOdometryConfig::new(4));
            let mut angles = vec![0.5, 1.0, 1.5, 2.0];
            let mut standing_at = Vec::new();
            for k in 0..150u64 {
                if k > 0 {
                    angles.iter_mut().zip(&speeds).for_each(|(a, v)| *a += v * 0.02);
                }
                let stamp = Stamp(1_000_000_000 + k * 20_000_000);
                if let Some(step) = odometry.update(&readings(stamp, &angles, &speeds)).expect("valid readings") {
                    if step.standing {
                        standing_at.push(k);
                    }
                }
            }
            let last = standing_at.last().copied().unwrap_or(0);
            assert!(last <= 15, "{twist:?}: standing at readings {standing_at:?}");
            if twist.omega_rad_s != 0.0 {
                assert!(standing_at.is_empty(), "a fast start stands at readings {standing_at:?}");
            }
        }
    }
}
