//! The RPLidar S3 model: 360° scans at 10 Hz, a time per point (the robot moves during a
//! revolution), Gaussian range noise, range limits, dropouts, millimetre resolution, and
//! circles for cylinders and other robots. Angles are reported in REP-103 (counter-clockwise
//! from x forward), in the order the device measures them: it spins clockwise, so the angle
//! decreases through a scan.

use swarm_protocols::{Point2, Pose2, RobotId, Scan, ScanPoint, ScanPoints, Stamp};

use swarm_robot::se2::{compose, wrap_angle};

use crate::geometry::{Circle, Scene};
use crate::rng::SimRng;

/// The S3's range resolution as reported: whole millimetres.
const RANGE_RESOLUTION_M: f64 = 0.001;

/// How the simulated LiDAR behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarConfig {
    /// Samples per revolution (the S3 gives 3,200 at 10 Hz in DenseBoost mode).
    pub samples_per_rev: u32,
    /// Revolutions per second.
    pub scan_rate_hz: f64,
    /// Standard deviation of the range noise.
    pub range_sigma_m: f64,
    /// Shorter returns are reported as none.
    pub range_min_m: f64,
    /// Longer returns are reported as none.
    pub range_max_m: f64,
    /// Probability that a point has no return although something is in range.
    pub dropout_probability: f64,
    /// Where the LiDAR sits on the robot.
    pub base_from_laser: Pose2,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            samples_per_rev: 3_200,
            scan_rate_hz: 10.0,
            range_sigma_m: 0.01,
            range_min_m: 0.05,
            range_max_m: 40.0,
            dropout_probability: 0.01,
            base_from_laser: Pose2::default(),
        }
    }
}

impl LidarConfig {
    /// Time of one revolution in nanoseconds (for a positive, finite scan rate).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.scan_rate_hz).round() as u64
    }
}

/// Who sends a scan, in which sequence, and when its revolution starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanHeader {
    /// The robot.
    pub robot_id: RobotId,
    /// Its sender's incarnation.
    pub incarnation: u64,
    /// Its message id.
    pub message_id: u64,
    /// The start of the revolution.
    pub stamp: Stamp,
}

/// The simulated LiDAR of one robot.
#[derive(Debug, Clone)]
pub struct Lidar {
    config: LidarConfig,
    rng: SimRng,
    /// Per return of a revolution: bearing (rad), offset (s) and offset (ns).
    returns: Vec<(f64, f64, u32)>,
}

/// `x.round()` (half away from zero) to the bit, without the library call that `round` is on a
/// CPU baseline without SSE4.1: below 2⁵² the truncation through an integer is exact, and so is
/// the fraction left.
fn round(x: f64) -> f64 {
    if x.abs() >= 4_503_599_627_370_496.0 || x.is_nan() {
        return x.round();
    }
    let whole = ((x as i64) as f64).copysign(x);
    let fraction = x - whole;
    if fraction >= 0.5 {
        whole + 1.0
    } else if fraction <= -0.5 {
        whole - 1.0
    } else {
        whole
    }
}

/// The bearing and time offset of each return of a revolution.
fn returns(config: &LidarConfig) -> Vec<(f64, f64, u32)> {
    let n = config.samples_per_rev.max(1);
    let period_s = 1.0 / config.scan_rate_hz;
    let step_rad = std::f64::consts::TAU / f64::from(n);
    (0..n)
        .map(|k| {
            let offset_s = period_s * f64::from(k) / f64::from(n);
            // The device turns clockwise: in REP-103 the bearing decreases.
            let bearing = wrap_angle(-(f64::from(k) * step_rad));
            (bearing, offset_s, (offset_s * 1e9).round() as u32)
        })
        .collect()
}

impl Lidar {
    /// A LiDAR with its own random stream.
    pub fn new(config: LidarConfig, rng: SimRng) -> Self {
        let returns = returns(&config);
        Self { config, rng, returns }
    }

    /// One revolution starting at `header.stamp` in `scene`, with `others` (the other robots)
    /// as circles. `map_from_base_at(offset_s)` gives the robot's true pose that many seconds
    /// into the scan, so motion during the scan shows in it.
    pub fn scan(
        &mut self,
        header: ScanHeader,
        scene: &Scene,
        others: &[Circle],
        map_from_base_at: impl Fn(f64) -> Pose2,
    ) -> Scan {
        let n = self.config.samples_per_rev.max(1);
        // A laser at the robot's centre, facing forward: its pose is the robot's (the one
        // computation the composition would make with zeros, its sine and cosine skipped).
        let centred = self.config.base_from_laser == Pose2::default();
        let mut points = Vec::with_capacity(n as usize);
        for &(bearing, offset_s, offset_ns) in &self.returns {
            let map_from_base = map_from_base_at(offset_s);
            let map_from_laser = if centred {
                Pose2::new(map_from_base.x, map_from_base.y, wrap_angle(map_from_base.theta + 0.0))
            } else {
                compose(&map_from_base, &self.config.base_from_laser)
            };
            let origin = Point2::new(map_from_laser.x, map_from_laser.y);
            let truth = scene.cast(origin, map_from_laser.theta + bearing, others);
            let range_m = match truth {
                Some(d) if !self.rng.chance(self.config.dropout_probability) => {
                    let noisy = d + self.config.range_sigma_m * self.rng.gaussian();
                    let quantised = round(noisy / RANGE_RESOLUTION_M) * RANGE_RESOLUTION_M;
                    if quantised >= self.config.range_min_m && quantised <= self.config.range_max_m {
                        quantised
                    } else {
                        0.0
                    }
                }
                _ => 0.0,
            };
            points.push(ScanPoint {
                angle_rad: bearing as f32,
                range_m: range_m as f32,
                offset_ns,
                intensity: if range_m > 0.0 { 47 } else { 0 },
            });
        }
        Scan {
            robot_id: header.robot_id,
            incarnation: header.incarnation,
            message_id: header.message_id,
            stamp: header.stamp,
            range_min_m: self.config.range_min_m,
            range_max_m: self.config.range_max_m,
            points: ScanPoints(points),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_is_the_standard_round_to_the_bit() {
        let mut values = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994];
        values.extend([4_503_599_627_370_495.5, 4_503_599_627_370_496.0, 1e300, -1e300, f64::INFINITY]);
        let mut rng = SimRng::new(5);
        values.extend((0..200_000).map(|_| rng.uniform() * 24_000.0 - 2_000.0));
        for v in values {
            assert_eq!(round(v).to_bits(), v.round().to_bits(), "{v:e}");
        }
        assert!(round(f64::NAN).is_nan());
    }
    use crate::world::World;

    fn arena_scene() -> Scene {
        let world = World::default_arena().expect("valid");
        Scene { segments: world.segments(), circles: vec![] }
    }

    #[test]
    fn a_noiseless_scan_from_the_centre_sees_the_walls() {
        let config = LidarConfig {
            range_sigma_m: 0.0,
            dropout_probability: 0.0,
            samples_per_rev: 360,
            ..LidarConfig::default()
        };
        let mut lidar = Lidar::new(config, SimRng::new(1));
        let scan = lidar.scan(
            ScanHeader { robot_id: RobotId(1), incarnation: 1, message_id: 0, stamp: Stamp(0) },
            &arena_scene(),
            &[],
            |_| Pose2::default(),
        );
        assert_eq!(scan.points.0.len(), 360);
        // First point looks forward (+x): the wall at 1.05 m. A quarter turn later (clockwise)
        // it looks to −y: the wall at 0.7 m.
        assert!((scan.points.0[0].range_m - 1.05).abs() < 1e-3);
        assert!((scan.points.0[90].range_m - 0.7).abs() < 1e-3);
        assert!((scan.points.0[90].angle_rad + std::f32::consts::FRAC_PI_2).abs() < 1e-5);
        assert!(scan.points.0.windows(2).all(|w| w[1].offset_ns > w[0].offset_ns));
    }

    #[test]
    fn motion_during_the_scan_shows_in_the_ranges() {
        let config =
            LidarConfig { range_sigma_m: 0.0, dropout_probability: 0.0, samples_per_rev: 4, ..LidarConfig::default() };
        let mut lidar = Lidar::new(config, SimRng::new(1));
        // Driving +x at 1 m/s: the point looking backwards (k = 2, half a revolution = 50 ms
        // later) is 5 cm further from the back wall.
        let scan = lidar.scan(
            ScanHeader { robot_id: RobotId(1), incarnation: 1, message_id: 0, stamp: Stamp(0) },
            &arena_scene(),
            &[],
            |t| Pose2::new(t, 0.0, 0.0),
        );
        assert!((scan.points.0[2].range_m - 1.10).abs() < 1e-3, "{:?}", scan.points.0[2]);
    }
}
