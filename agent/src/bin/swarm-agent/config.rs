//! The agent's TOML configuration: every key optional, unknown keys refused.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use swarm_agent::localizer::LocalizerConfig;
use swarm_protocols::Pose2;
use swarm_robot::kinematics::{Drive, SEED_003_CENTRE_TO_WHEEL_M, SEED_003_WHEEL_RADIUS_M};

/// The file's contents.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentFile {
    /// Probes per second of sim (or wall) time.
    pub probe_rate_hz: Option<f64>,
    /// Where the robot starts, `[x, y, theta]` in the map frame; without it the agent waits for
    /// its first overhead ground truth.
    pub start_pose: Option<[f64; 3]>,
    /// Standard deviations of the start pose, `[m, m, rad]`.
    pub start_sigma: Option<[f64; 3]>,
    /// The robot's geometry.
    #[serde(default)]
    pub robot: RobotSection,
    /// LiDAR odometry.
    #[serde(default)]
    pub lidar: LidarSection,
    /// Fusion.
    #[serde(default)]
    pub fusion: FusionSection,
    /// The swarm's task (election, formation, path following); without it the agent only
    /// localizes.
    pub task: Option<TaskSection>,
    /// The real robot's devices (`--hardware real`).
    #[serde(default)]
    pub hardware: HardwareSection,
}

/// `[hardware]`: the serial devices of `--hardware real`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HardwareSection {
    /// The wheel servos.
    #[serde(default)]
    pub servos: ServoSection,
    /// The LiDAR.
    #[serde(default)]
    pub lidar: LidarDeviceSection,
}

/// `[hardware.servos]`: four AX-12W in wheel mode on one Dynamixel protocol 1.0 bus.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSection {
    /// Serial device (default /dev/swarm-servos, the udev rule's name).
    pub port: Option<String>,
    /// Baud rate (default 1,000,000, the AX-12W's factory setting).
    pub baud: Option<u32>,
    /// Servo ids in the robot's wheel order (default 1, 2, 3, 4).
    pub ids: Option<Vec<u8>>,
    /// 1, or -1 where a servo is mounted reversed (default all 1).
    pub directions: Option<Vec<i8>>,
    /// Sweeps over every servo per second (default 50).
    pub sample_rate_hz: Option<f64>,
    /// Wait for each answer, milliseconds (default 5).
    pub timeout_ms: Option<u64>,
    /// Further attempts after a missing or corrupt answer (default 2).
    pub retries: Option<u32>,
    /// The wheels stop when commands stop for this long, milliseconds (default 200).
    pub watchdog_ms: Option<u64>,
}

/// `[hardware.lidar]`: the RPLidar S3.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarDeviceSection {
    /// Serial device (default /dev/swarm-lidar).
    pub port: Option<String>,
    /// Baud rate (default 1,000,000, the S3's).
    pub baud: Option<u32>,
    /// Motor speed, rpm (default 600: 10 scans per second).
    pub motor_rpm: Option<u16>,
    /// The express scan mode (default: the device's typical mode).
    pub scan_mode: Option<u16>,
    /// Arrival of a capsule minus its measurement, milliseconds (default 2; calibrate).
    pub latency_ms: Option<f64>,
    /// Shorter returns are dropped, metres (default 0.05).
    pub range_min_m: Option<f64>,
    /// Longer returns are dropped, metres (default 40, the S3's limit).
    pub range_max_m: Option<f64>,
}

/// `[robot]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// Wheel radius, metres.
    pub wheel_radius_m: Option<f64>,
    /// Centre to wheel, metres.
    pub centre_to_wheel_m: Option<f64>,
    /// Each wheel's effective radius over `wheel_radius_m` (`swarm-eval calibrate`).
    pub wheel_radius_factors: Option<Vec<f64>>,
    /// The wheels' systematic speed error as a fraction of the fastest wheel's speed, added to
    /// the wheel odometry's covariance.
    pub speed_slip_fraction: Option<f64>,
    /// The floor's friction coefficient: a wheel whose rim changes speed faster than μ·g
    /// slips, and its motion's covariance takes the slip (default 0.35, a polished floor; 0:
    /// no limit).
    pub floor_friction: Option<f64>,
}

/// `[lidar]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarSection {
    /// Map cell, metres.
    pub voxel_m: Option<f64>,
    /// Returns beyond this are dropped, metres.
    pub range_max_m: Option<f64>,
    /// `[x, y, theta]` of the laser on the robot.
    pub base_from_laser: Option<[f64; 3]>,
    /// Range noise the cylinder detector assumes, metres (default: the S3's ±30 mm accuracy
    /// read as three standard deviations).
    pub range_sigma_m: Option<f64>,
}

/// `[fusion]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusionSection {
    /// Late measurements reach back this far, seconds.
    pub history_s: Option<f64>,
    /// Chi-square gate probability.
    pub gate_probability: Option<f64>,
    /// Factor on LiDAR covariances.
    pub lidar_covariance_scale: Option<f64>,
    /// Gated ground truths in a row after which the filter starts again from the camera (0:
    /// never).
    pub refound_after_gated_fixes: Option<u32>,
    /// The LiDAR position's error that belongs to the place, per axis, metres (default 0.0035,
    /// from the S3's ±30 mm accuracy; 0: none).
    pub lidar_systematic_sigma_m: Option<f64>,
    /// The distance driven over which that error changes, metres (default 5).
    pub lidar_systematic_distance_m: Option<f64>,
    /// Each wheel's slip, standard deviation as a fraction of its speed (default 0.02; 0: the
    /// filter carries no slip states). `eval/wheel_slip_fit.py` identifies it from a run.
    pub wheel_slip_sigma_fraction: Option<f64>,
    /// The slip's correlation time, seconds (default 0.5).
    pub wheel_slip_correlation_s: Option<f64>,
}

/// `[task]`: the collaborative-transport task.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSection {
    /// Every robot of the swarm (a majority of them elects the task master).
    pub swarm: Vec<u32>,
    /// The target cylinder's radius, metres.
    pub target_radius_m: Option<f64>,
    /// How far a fitted circle's radius may be from the target's, metres (keep it under half
    /// the gap to the robots' radius, or a robot not yet sharing its pose looks like the target).
    pub radius_tolerance_m: Option<f64>,
    /// The arena's walls (min x, min y, max x, max y), metres.
    pub arena: Option<[f64; 4]>,
    /// Boxes inside the arena the paths keep clear of, each (min x, min y, max x, max y), metres.
    #[serde(default)]
    pub boxes: Vec<[f64; 4]>,
    /// Posts (cylinders other than the target), each (x, y, radius), metres.
    #[serde(default)]
    pub posts: Vec<[f64; 3]>,
    /// Thin walls, each (x1, y1, x2, y2), metres: the edges of any other obstacle.
    #[serde(default)]
    pub walls: Vec<[f64; 4]>,
    /// Robot radius, metres.
    pub robot_radius_m: Option<f64>,
    /// Gap between the target and the robots in formation, metres.
    pub standoff_m: Option<f64>,
    /// Top speed while following a path, m/s.
    pub max_speed_m_s: Option<f64>,
    /// With no target known this long after start, search the arena for it, seconds (negative:
    /// never search). Default 5.
    pub search_after_s: Option<f64>,
    /// Publish wheel commands to the simulator (`sim/{swarm}/robot/{id}/cmd`).
    #[serde(default)]
    pub drive_sim: bool,
    /// Where the election state (term, vote, object) is kept across restarts; relative to the
    /// working directory. `--state-dir` overrides it; without either, systemd's
    /// `$STATE_DIRECTORY`.
    pub state_dir: Option<PathBuf>,
}

fn positive(name: &str, value: Option<f64>, default: f64) -> Result<f64> {
    match value {
        None => Ok(default),
        Some(v) if v.is_finite() && v > 0.0 => Ok(v),
        Some(v) => bail!("{name} must be a positive number, got {v}"),
    }
}

fn finite3(name: &str, v: [f64; 3]) -> Result<[f64; 3]> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        bail!("{name} must hold three finite numbers, got {v:?}")
    }
}

impl AgentFile {
    /// Reads and checks a file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("{} is not a valid agent config", path.display()))
    }

    /// The probe rate.
    pub fn probe_rate_hz(&self) -> Result<f64> {
        positive("probe_rate_hz", self.probe_rate_hz, 20.0)
    }

    /// The localizer's configuration, with `start` (from the command line) overriding the file.
    pub fn localizer(&self, start: Option<[f64; 3]>) -> Result<LocalizerConfig> {
        let drive = Drive::omni4_x(
            positive("robot.wheel_radius_m", self.robot.wheel_radius_m, SEED_003_WHEEL_RADIUS_M)?,
            positive("robot.centre_to_wheel_m", self.robot.centre_to_wheel_m, SEED_003_CENTRE_TO_WHEEL_M)?,
        )
        .context("the robot's geometry")?;
        let drive = match &self.robot.wheel_radius_factors {
            Some(factors) => drive
                .with_radius_factors(factors)
                .context("robot.wheel_radius_factors: one positive factor per wheel")?,
            None => drive,
        };
        let mut config = LocalizerConfig::new(drive);
        if let Some(f) = self.robot.speed_slip_fraction {
            if !(f.is_finite() && (0.0..1.0).contains(&f)) {
                bail!("robot.speed_slip_fraction must lie in [0, 1), got {f}");
            }
            config.wheel.speed_slip_fraction = f;
        }
        if let Some(f) = self.robot.floor_friction {
            if !(f.is_finite() && (0.0..=2.0).contains(&f)) {
                bail!("robot.floor_friction must lie in [0, 2] (0: no limit), got {f}");
            }
            config.wheel.floor_friction = f;
        }
        let lidar = &mut config.lidar;
        lidar.voxel_m = positive("lidar.voxel_m", self.lidar.voxel_m, lidar.voxel_m)?;
        lidar.range_max_m = positive("lidar.range_max_m", self.lidar.range_max_m, lidar.range_max_m)?;
        lidar.map_radius_m = lidar.range_max_m;
        if let Some(m) = self.lidar.base_from_laser {
            let m = finite3("lidar.base_from_laser", m)?;
            lidar.base_from_laser = Pose2::new(m[0], m[1], m[2]);
        }
        let fusion = &mut config.fusion;
        if let Some(p) = start.or(self.start_pose) {
            let p = finite3("start_pose", p)?;
            let sigma = finite3("start_sigma", self.start_sigma.unwrap_or([0.001, 0.001, 0.002]))?;
            let covariance =
                Matrix3::from_diagonal(&Vector3::new(sigma[0].powi(2), sigma[1].powi(2), sigma[2].powi(2)));
            fusion.initial_pose = Some((Pose2::new(p[0], p[1], p[2]), covariance));
        }
        let gate_probability = self.fusion.gate_probability.unwrap_or(fusion.gate_probability);
        if !(gate_probability > 0.0 && gate_probability < 1.0) {
            bail!("fusion.gate_probability must lie in (0, 1), got {gate_probability}");
        }
        fusion.gate_probability = gate_probability;
        fusion.history_s = positive("fusion.history_s", self.fusion.history_s, fusion.history_s)?;
        fusion.lidar_covariance_scale = positive(
            "fusion.lidar_covariance_scale",
            self.fusion.lidar_covariance_scale,
            fusion.lidar_covariance_scale,
        )?;
        if let Some(n) = self.fusion.refound_after_gated_fixes {
            fusion.refound_after_gated_fixes = n;
        }
        let process = &mut fusion.process;
        let f = &self.fusion;
        // (key, value, default, allowed, what the key must be): zero turns each process off.
        let processes = [
            (
                "fusion.lidar_systematic_sigma_m",
                f.lidar_systematic_sigma_m,
                process.lidar_systematic_sigma_m,
                f64::INFINITY,
                "a finite length >= 0",
            ),
            (
                "fusion.wheel_slip_sigma_fraction",
                f.wheel_slip_sigma_fraction,
                process.wheel_slip_sigma_fraction,
                1.0,
                "a fraction in [0, 1)",
            ),
        ];
        let [lidar_sigma, slip_sigma] = processes.map(|(key, value, default, below, what)| match value {
            None => Ok(default),
            Some(v) if v.is_finite() && v >= 0.0 && v < below => Ok(v),
            Some(v) => bail!("{key} must be {what} (0: none), got {v}"),
        });
        process.lidar_systematic_sigma_m = lidar_sigma?;
        process.wheel_slip_sigma_fraction = slip_sigma?;
        process.lidar_systematic_distance_m = positive(
            "fusion.lidar_systematic_distance_m",
            f.lidar_systematic_distance_m,
            process.lidar_systematic_distance_m,
        )?;
        process.wheel_slip_correlation_s =
            positive("fusion.wheel_slip_correlation_s", f.wheel_slip_correlation_s, process.wheel_slip_correlation_s)?;
        Ok(config)
    }

    /// The task's state directory, when the file has a `[task]` table: `cli` (`--state-dir`),
    /// else `[task] state_dir`, else `env` (systemd's `$STATE_DIRECTORY`, which may list
    /// several: the first is taken).
    pub fn state_dir(&self, cli: Option<&Path>, env: Option<OsString>) -> Result<Option<PathBuf>> {
        if self.task.is_none() {
            return Ok(None);
        }
        let from_env = env.and_then(|v| v.to_str().and_then(|v| v.split(':').next()).map(PathBuf::from));
        let dir = cli
            .map(Path::to_path_buf)
            .or_else(|| self.task.as_ref().and_then(|t| t.state_dir.clone()))
            .or(from_env)
            .filter(|d| !d.as_os_str().is_empty());
        match dir {
            Some(dir) => Ok(Some(dir)),
            None => bail!(
                "a [task] needs a state directory for its election state (term, vote, object), so that a \
                 restarted robot does not vote twice: set [task] state_dir, pass --state-dir, or run under \
                 systemd with StateDirectory="
            ),
        }
    }

    /// The task loop's configuration, when the file has a `[task]` table.
    pub fn task(&self, me: u32) -> Result<Option<swarm_agent::task_loop::TaskLoopConfig>> {
        use swarm_consensus::{
            follow::FollowerConfig,
            formation::FormationConfig,
            paths::{ArenaMap, Obstacle, PlannerConfig},
        };
        let Some(task) = &self.task else { return Ok(None) };
        let mut swarm = task.swarm.clone();
        swarm.sort_unstable();
        swarm.dedup();
        if !swarm.contains(&me) {
            bail!("task.swarm {:?} must list this robot ({me})", task.swarm);
        }
        let arena = task.arena.unwrap_or([-1.05, -0.7, 1.05, 0.7]);
        if !(arena.iter().all(|v| v.is_finite()) && arena[0] < arena[2] && arena[1] < arena[3]) {
            bail!("task.arena must be [min_x, min_y, max_x, max_y], got {arena:?}");
        }
        let mut obstacles = Vec::new();
        for b in &task.boxes {
            if !(b.iter().all(|v| v.is_finite()) && b[0] < b[2] && b[1] < b[3]) {
                bail!("each of task.boxes must be [min_x, min_y, max_x, max_y], got {b:?}");
            }
            obstacles.push(Obstacle::Rect { min: [b[0], b[1]], max: [b[2], b[3]] });
        }
        for w in &task.walls {
            if !w.iter().all(|v| v.is_finite()) {
                bail!("each of task.walls must be [x1, y1, x2, y2], got {w:?}");
            }
            obstacles.push(Obstacle::Segment { a: [w[0], w[1]], b: [w[2], w[3]] });
        }
        for p in &task.posts {
            if !(p.iter().all(|v| v.is_finite()) && p[2] > 0.0) {
                bail!("each of task.posts must be [x, y, radius > 0], got {p:?}");
            }
            obstacles.push(Obstacle::Circle { centre: [p[0], p[1]], radius_m: p[2] });
        }
        let robot_radius_m = positive("task.robot_radius_m", task.robot_radius_m, 0.1)?;
        let formation = FormationConfig {
            standoff_m: positive("task.standoff_m", task.standoff_m, 0.05)?,
            robot_radius_m,
            ..FormationConfig::default()
        };
        let follower = FollowerConfig {
            max_speed_m_s: positive("task.max_speed_m_s", task.max_speed_m_s, 0.25)?,
            ..FollowerConfig::default()
        };
        Ok(Some(swarm_agent::task_loop::TaskLoopConfig {
            swarm,
            target_radius_m: positive("task.target_radius_m", task.target_radius_m, 0.055)?,
            radius_tolerance_m: positive("task.radius_tolerance_m", task.radius_tolerance_m, 0.02)?,
            peer_gate_m: robot_radius_m + 0.02,
            sightings: 3,
            arena: ArenaMap { bounds: arena, obstacles },
            formation,
            planner: PlannerConfig::default(),
            follower,
            // The wheels stop within the servo watchdog of the loop's last command: a new master
            // waits that out too (the simulator's wheels stop on the same default).
            task: swarm_consensus::task::TaskConfig {
                wheel_stop_ms: self.hardware.servos.watchdog_ms.unwrap_or(200),
                ..Default::default()
            },
            peers: Default::default(),
            detector: swarm_agent::lidar::cylinders::CylinderConfig {
                range_sigma_m: positive("lidar.range_sigma_m", self.lidar.range_sigma_m, 0.01)?,
                ..Default::default()
            },
            search_after_ms: match task.search_after_s {
                Some(s) if s < 0.0 => None,
                Some(s) if s.is_finite() => Some((s * 1e3) as u64),
                Some(s) => bail!("task.search_after_s must be a number of seconds, got {s}"),
                None => Some(5_000),
            },
        }))
    }

    /// The devices of `--hardware real`, checked.
    pub fn hardware(&self) -> Result<crate::hardware::HardwareConfig> {
        use crate::hardware::{HardwareConfig, LidarSettings, ServoSettings};
        use std::time::Duration;
        let s = &self.hardware.servos;
        let ids = s.ids.clone().unwrap_or_else(|| vec![1, 2, 3, 4]);
        let directions = s.directions.clone().unwrap_or_else(|| vec![1; ids.len()]);
        let wheels = swarm_agent::dynamixel::wheels::WheelServosConfig {
            ids,
            directions,
            watchdog: Duration::from_millis(s.watchdog_ms.unwrap_or(200)),
        };
        wheels.check().context("hardware.servos")?;
        if s.watchdog_ms == Some(0) {
            bail!("hardware.servos.watchdog_ms must be positive");
        }
        let timeout_ms = s.timeout_ms.unwrap_or(5);
        if timeout_ms == 0 {
            bail!("hardware.servos.timeout_ms must be positive");
        }
        let l = &self.hardware.lidar;
        let motor_rpm = l.motor_rpm.unwrap_or(600);
        if !(60..=1200).contains(&motor_rpm) {
            bail!("hardware.lidar.motor_rpm must lie in 60..=1200, got {motor_rpm}");
        }
        let latency_ms = l.latency_ms.unwrap_or(2.0);
        if !(latency_ms.is_finite() && (0.0..1000.0).contains(&latency_ms)) {
            bail!("hardware.lidar.latency_ms must lie in [0, 1000), got {latency_ms}");
        }
        let range_min_m = l.range_min_m.unwrap_or(0.05);
        let range_max_m = positive("hardware.lidar.range_max_m", l.range_max_m, 40.0)?;
        if !(range_min_m.is_finite() && range_min_m >= 0.0 && range_min_m < range_max_m) {
            bail!("hardware.lidar.range_min_m must lie in [0, range_max_m), got {range_min_m}");
        }
        let baud = |name: &str, b: Option<u32>| -> Result<u32> {
            match b.unwrap_or(1_000_000) {
                0 => bail!("{name} must be positive"),
                b => Ok(b),
            }
        };
        Ok(HardwareConfig {
            servos: ServoSettings {
                port: s.port.clone().unwrap_or_else(|| "/dev/swarm-servos".into()),
                baud: baud("hardware.servos.baud", s.baud)?,
                wheels,
                sample_rate_hz: positive("hardware.servos.sample_rate_hz", s.sample_rate_hz, 50.0)?,
                bus: swarm_agent::dynamixel::bus::BusConfig {
                    timeout: Duration::from_millis(timeout_ms),
                    retries: s.retries.unwrap_or(2),
                },
            },
            lidar: LidarSettings {
                port: l.port.clone().unwrap_or_else(|| "/dev/swarm-lidar".into()),
                baud: baud("hardware.lidar.baud", l.baud)?,
                motor_rpm,
                scan_mode: l.scan_mode,
                turns: swarm_agent::rplidar::turns::TurnConfig {
                    latency_ns: (latency_ms * 1e6) as u64,
                    nominal_period_ns: 60_000_000_000 / u64::from(motor_rpm),
                    min_points: 100,
                    ..Default::default()
                },
                range_min_m,
                range_max_m,
            },
        })
    }

    /// Whether the agent drives the simulator's robot.
    pub fn drive_sim(&self) -> bool {
        self.task.as_ref().is_some_and(|t| t.drive_sim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_config_loads_and_unknown_keys_are_refused() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/agent.example.toml");
        let file = AgentFile::load(&path).expect("the example is valid");
        assert_eq!(file.probe_rate_hz().expect("rate"), 20.0);
        let hw = file.hardware().expect("the example's [hardware] section");
        assert_eq!((hw.servos.sample_rate_hz, hw.lidar.turns.latency_ns), (50.0, 2_000_000));
        let config = file.localizer(None).expect("a localizer");
        let (start, _) = config.fusion.initial_pose.expect("the example has a start pose");
        assert_eq!((start.x, start.y), (-0.75, -0.45));
        let overridden = file.localizer(Some([1.0, 2.0, 0.5])).expect("a localizer");
        assert_eq!(overridden.fusion.initial_pose.expect("start").0, Pose2::new(1.0, 2.0, 0.5));

        assert!(toml::from_str::<AgentFile>("probe_rate = 5").is_err(), "a misspelt key is an error");
        let bad: AgentFile = toml::from_str("probe_rate_hz = -1.0").expect("parses");
        assert!(bad.probe_rate_hz().is_err());
        let nan: AgentFile = toml::from_str("start_pose = [0.0, nan, 0.0]").expect("parses");
        assert!(nan.localizer(None).is_err());

        // The example shows the defaults of the wheels' grip and slip and the LiDAR's place error.
        let defaults = AgentFile::default().localizer(None).expect("a localizer");
        assert_eq!(config.wheel.floor_friction, defaults.wheel.floor_friction);
        assert_eq!(config.fusion.process, defaults.fusion.process);
        for bad in [
            "[robot]\nfloor_friction = -0.1",
            "[robot]\nfloor_friction = nan",
            "[fusion]\nlidar_systematic_sigma_m = -0.001",
            "[fusion]\nlidar_systematic_distance_m = 0.0",
            "[fusion]\nwheel_slip_sigma_fraction = 1.5",
            "[fusion]\nwheel_slip_sigma_fraction = nan",
            "[fusion]\nwheel_slip_correlation_s = 0.0",
        ] {
            let file: AgentFile = toml::from_str(bad).expect("parses");
            assert!(file.localizer(None).is_err(), "{bad} is refused");
        }
        let off: AgentFile =
            toml::from_str("[robot]\nfloor_friction = 0.0\n[fusion]\nlidar_systematic_sigma_m = 0.0").expect("parses");
        let off = off.localizer(None).expect("zero turns them off");
        assert_eq!((off.wheel.floor_friction, off.fusion.process.lidar_systematic_sigma_m), (0.0, 0.0));
        let no_slip: AgentFile = toml::from_str("[fusion]\nwheel_slip_sigma_fraction = 0.0").expect("parses");
        assert_eq!(no_slip.localizer(None).expect("zero turns it off").fusion.process.wheel_slip_sigma_fraction, 0.0);
    }

    #[test]
    fn the_deployment_configs_load_with_their_hardware_and_task() {
        for id in 1..=3u32 {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../deploy/robots/robot-{id}.toml"));
            let file = AgentFile::load(&path).expect("a valid deployment config");
            let hw = file.hardware().expect("a valid [hardware] section");
            assert_eq!(hw.servos.port, "/dev/swarm-servos");
            assert_eq!(hw.lidar.port, "/dev/swarm-lidar");
            assert_eq!(hw.servos.wheels.ids.len(), 4);
            let task = file.task(id).expect("a valid [task]").expect("a task");
            assert_eq!(task.swarm, vec![1, 2, 3]);
            assert!(file.localizer(None).expect("a localizer").fusion.initial_pose.is_some());
        }
    }

    #[test]
    fn bad_hardware_sections_are_refused_with_the_key() {
        for (text, key) in [
            ("[hardware.servos]\nids = [1, 2]\ndirections = [1]", "hardware.servos"),
            ("[hardware.servos]\ndirections = [1, 1, 2, 1]", "hardware.servos"),
            ("[hardware.servos]\nwatchdog_ms = 0", "watchdog_ms"),
            ("[hardware.lidar]\nmotor_rpm = 5000", "motor_rpm"),
            ("[hardware.lidar]\nlatency_ms = nan", "latency_ms"),
            ("[hardware.lidar]\nrange_min_m = 50.0", "range_min_m"),
        ] {
            let file: AgentFile = toml::from_str(text).expect("parses");
            let err = format!("{:#}", file.hardware().expect_err(text));
            assert!(err.contains(key), "{text}: {err}");
        }
        assert!(toml::from_str::<AgentFile>("[hardware.servos]\nport_name = \"x\"").is_err(), "unknown key");
        let defaults = AgentFile::default().hardware().expect("every key has a default");
        assert_eq!((defaults.servos.baud, defaults.lidar.motor_rpm), (1_000_000, 600));
        assert_eq!(defaults.lidar.turns.nominal_period_ns, 100_000_000);
    }
}
