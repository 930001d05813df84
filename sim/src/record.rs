//! `swarm-sim record`: a scripted drive without Zenoh, written to a folder.
//!
//! - `run.mcap` (or, with [`Format::Jsonl`], `scans.jsonl`, `wheels.jsonl`, `truth.jsonl`):
//!   every `scan`, `wheel_readings` and `true_poses` message, byte for byte as `swarm-sim serve`
//!   publishes them (docs/protocol.md), on the keys it publishes them on; see [`crate::recording`].
//! - `run.clf`: one robot's run as a CARMEN log, one `ROBOTLASER1` line per scan. The scan is
//!   binned into readings from −180° counter-clockwise at 360°/samples, no return written as the
//!   maximum range; both pose triples come from wheel odometry integrated from the simulated
//!   encoders (the odometry frame starts at the first wheel readings); the timestamp is the
//!   scan's stamp (the start of the revolution), in seconds. Scans before enough
//!   wheels' encoders are tracked to determine the motion (three of four: a wheel that starts
//!   in its blind zone is left out until it turns) have no odometry and are left out (counted
//!   in run.json). The truth stays out of it.
//! - `run.relations`: the true motion between pairs of run.clf's scans (consecutive ones, and
//!   ones `relation_gap_s` apart), in the format of Kümmerle et al. 2009.
//! - `run.json`: what was recorded and how.
//!
//! The messages and the CARMEN log are encoded and written on the recording's writer thread
//! while the simulation runs on the calling one.

use std::path::PathBuf;
use std::time::Instant;

use swarm_protocols::{Pose2, RobotId, Scan, Stamp, SwarmName};
use swarm_robot::se2;

use crate::engine::{Output, Sim, SimConfig, SimError};
use crate::logs::carmen::LaserRecord;
use crate::logs::relations::Relation;
pub use crate::recording::Format;
use crate::recording::{remove_if_present, LineFile, RecordingError, RunWriter, JSONL_FILES, MCAP_FILE};
use crate::script::{ScriptConfig, ScriptedDriver, Trajectory};
use crate::world::World;

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The world.
    pub world: World,
    /// Where the world came from (for run.json).
    pub world_source: String,
    /// Sim seconds to record.
    pub seconds: f64,
    /// What the robots do.
    pub trajectory: Trajectory,
    /// The folder to write (created if missing).
    pub out: PathBuf,
    /// The simulation.
    pub sim: SimConfig,
    /// The robot whose run goes into run.clf and run.relations (default: the world's first).
    pub robot: Option<RobotId>,
    /// The long pairs of run.relations are this far apart, seconds.
    pub relation_gap_s: f64,
    /// The scripted drive's limits.
    pub script: ScriptConfig,
    /// How the messages are stored.
    pub format: Format,
    /// The swarm whose keys the messages are recorded on (as `swarm-sim serve --swarm`).
    pub swarm: SwarmName,
}

/// What a recording wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    /// The robot of run.clf.
    pub robot: RobotId,
    /// Scans written (every robot).
    pub scans: usize,
    /// Wheel-reading messages written.
    pub wheel_messages: usize,
    /// True-pose messages written.
    pub truth_messages: usize,
    /// Lines of run.clf.
    pub clf_records: usize,
    /// Scans of the logged robot left out of run.clf because its odometry had not started
    /// (an encoder not yet tracked).
    pub clf_skipped: usize,
    /// Lines of run.relations.
    pub relations: usize,
    /// Sim time recorded, seconds.
    pub sim_seconds: f64,
    /// Wall time it took, seconds.
    pub wall_seconds: f64,
}

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The simulation refused its set-up.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The robot asked for is not in the world.
    #[error("no robot {0} in the world (its robots: {1})")]
    NoSuchRobot(RobotId, String),
    /// The world has no robots.
    #[error("the world has no robots to record")]
    NoRobots,
    /// A duration that is not positive and finite.
    #[error("{name} must be positive and finite, got {value}")]
    BadDuration {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// Writing failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Writing the messages or the CARMEN log failed.
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

/// The pose at `stamp` from a time-ordered history (linear between neighbours; the first or
/// last outside it).
pub fn pose_at(history: &[(Stamp, Pose2)], stamp: Stamp) -> Option<Pose2> {
    let after = history.partition_point(|(t, _)| *t < stamp);
    match (after.checked_sub(1).and_then(|i| history.get(i)), history.get(after)) {
        (_, Some(&(t, p))) if t == stamp => Some(p),
        (Some(&(t0, p0)), Some(&(t1, p1))) => {
            let f = stamp.seconds_since(t0) / t1.seconds_since(t0);
            let dtheta = se2::wrap_angle(p1.theta - p0.theta);
            Some(Pose2::new(p0.x + f * (p1.x - p0.x), p0.y + f * (p1.y - p0.y), se2::wrap_angle(p0.theta + f * dtheta)))
        }
        (None, Some(&(_, p))) | (Some(&(_, p)), None) => Some(p),
        (None, None) => None,
    }
}

/// The CARMEN record of one scan, binned into equal steps from −180°.
pub fn laser_record(scan: &Scan, odom_from_base: Pose2, base_from_laser: &Pose2, twist: (f64, f64)) -> LaserRecord {
    let n = scan.points.0.len().max(1);
    let resolution = std::f64::consts::TAU / n as f64;
    let start = -std::f64::consts::PI;
    let mut ranges = vec![scan.range_max_m; n];
    for point in &scan.points.0 {
        if point.range_m <= 0.0 {
            continue;
        }
        let index = ((f64::from(point.angle_rad) - start) / resolution).round() as i64;
        let slot = index.rem_euclid(n as i64) as usize;
        ranges[slot] = ranges[slot].min(f64::from(point.range_m));
    }
    LaserRecord {
        start_angle_rad: start,
        resolution_rad: resolution,
        field_of_view_rad: std::f64::consts::TAU,
        max_range_m: scan.range_max_m,
        ranges_m: ranges,
        laser_pose: se2::compose(&odom_from_base, base_from_laser),
        robot_pose: odom_from_base,
        tv_m_s: twist.0,
        rv_rad_s: twist.1,
        timestamp_s: scan.stamp.as_secs_f64(),
    }
}

/// Runs the recording.
pub fn record(options: &RecordOptions) -> Result<RecordSummary, RecordError> {
    record_with_progress(options, &mut |_| {})
}

/// [`record`], telling `progress` the sim seconds recorded so far as it goes.
pub fn record_with_progress(
    options: &RecordOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<RecordSummary, RecordError> {
    if !(options.seconds.is_finite() && options.seconds > 0.0) {
        return Err(RecordError::BadDuration { name: "seconds", value: options.seconds });
    }
    if !(options.relation_gap_s.is_finite() && options.relation_gap_s > 0.0) {
        return Err(RecordError::BadDuration { name: "relation_gap_s", value: options.relation_gap_s });
    }
    let world = &options.world;
    let first = world.robots.first().ok_or(RecordError::NoRobots)?;
    let robot = options.robot.unwrap_or(first.id);
    if world.robot(robot).is_none() {
        let ids: Vec<String> = world.robots.iter().map(|r| r.id.to_string()).collect();
        return Err(RecordError::NoSuchRobot(robot, ids.join(", ")));
    }
    std::fs::create_dir_all(&options.out)
        .map_err(|source| RecordError::Io { path: options.out.display().to_string(), source })?;
    let started = Instant::now();
    let config = options.sim.clone();
    let mut driver = ScriptedDriver::new(world, options.trajectory, options.script.clone(), &config)?;
    driver.keep_odometry(robot);
    let base_from_laser = config.lidar.base_from_laser;
    let mut sim = Sim::new(world.clone(), config)?;

    // An earlier recording's summary would describe files this one replaces.
    remove_if_present(&options.out.join("run.json"))?;
    let clf_header = [
        format!("# swarm-sim record: robot {robot}, world {:?}, seed {}", world.name, options.sim.seed),
        "# ROBOTLASER1 poses are wheel odometry from the simulated AX-12W encoders; timestamps are sim seconds"
            .to_owned(),
    ];
    let mut writer =
        RunWriter::create(&options.out, options.format, &options.swarm, &options.out.join("run.clf"), &clf_header)?;

    let mut summary = RecordSummary {
        robot,
        scans: 0,
        wheel_messages: 0,
        truth_messages: 0,
        clf_records: 0,
        clf_skipped: 0,
        relations: 0,
        sim_seconds: 0.0,
        wall_seconds: 0.0,
    };
    // Odometry (poses, and forward speed and turn rate alongside) and truth of the logged
    // robot, and its logged scan times.
    let mut odometry_poses: Vec<(Stamp, Pose2)> = Vec::new();
    let mut odometry_twists: Vec<(f64, f64)> = Vec::new();
    let mut truth_history: Vec<(Stamp, Pose2)> = Vec::new();
    let mut scan_stamps: Vec<Stamp> = Vec::new();
    let mut odometry_origin: Option<Stamp> = None;
    // Whole physics steps, in chunks of a tenth of a second.
    let step_ns = options.sim.physics_step_ns.max(1);
    let until = Stamp((options.seconds * 1e9 / step_ns as f64).floor() as u64 * step_ns);
    let chunk_ns = step_ns * (100_000_000 / step_ns).max(1);
    let mut out = Vec::new();
    while sim.now() < until {
        progress(sim.now().as_secs_f64());
        let next = Stamp((sim.now().0 + chunk_ns).min(until.0));
        out.clear();
        driver.run(&mut sim, next, &mut out)?;
        // The driver's odometry of the logged robot: the origin once enough wheels are tracked,
        // then each step.
        let (origin, steps) = driver.take_odometry(robot);
        if let (None, Some(origin)) = (odometry_origin, origin) {
            odometry_origin = Some(origin);
            odometry_poses.push((origin, Pose2::default()));
            odometry_twists.push((0.0, 0.0));
        }
        for step in steps {
            odometry_poses.push((step.stamp, step.pose));
            odometry_twists.push((step.twist.vx_m_s, step.twist.omega_rad_s));
        }
        for output in out.drain(..) {
            match output {
                Output::Wheels(readings) => {
                    summary.wheel_messages += 1;
                    writer.message(Output::Wheels(readings))?;
                }
                Output::Truth(poses) => {
                    if let Some(p) = poses.robots.iter().find(|p| p.robot_id == robot) {
                        truth_history.push((poses.stamp, p.pose));
                    }
                    summary.truth_messages += 1;
                    writer.message(Output::Truth(poses))?;
                }
                Output::Scan(scan) => {
                    if scan.robot_id == robot {
                        // Until enough wheels' encoders are tracked there is no odometry to
                        // log (a wheel in its blind zone reads garbage until it turns).
                        let pose = match odometry_origin {
                            Some(origin) if origin <= scan.stamp => pose_at(&odometry_poses, scan.stamp),
                            _ => None,
                        };
                        match pose {
                            None => summary.clf_skipped += 1,
                            Some(pose) => {
                                let twist = odometry_poses
                                    .iter()
                                    .position(|(t, _)| *t >= scan.stamp)
                                    .map_or((0.0, 0.0), |i| odometry_twists[i]);
                                let record = laser_record(&scan, pose, &base_from_laser, twist);
                                writer.clf_line(record, options.sim.lidar.range_sigma_m, "swarm-sim")?;
                                summary.clf_records += 1;
                                scan_stamps.push(scan.stamp);
                                // Keep only the odometry a later scan can still need.
                                let keep_from =
                                    odometry_poses.partition_point(|(t, _)| *t < scan.stamp).saturating_sub(1);
                                odometry_poses.drain(..keep_from);
                                odometry_twists.drain(..keep_from);
                            }
                        }
                    }
                    summary.scans += 1;
                    writer.message(Output::Scan(scan))?;
                }
                Output::Clock(_) => {}
            }
        }
    }
    writer.finish()?;
    // The published format has eight numbers a line and nothing else: no header line.
    let mut relations = LineFile::create(&options.out.join("run.relations"))?;
    let relation = |t1: Stamp, t2: Stamp| -> Option<Relation> {
        let a = pose_at(&truth_history, t1)?;
        let b = pose_at(&truth_history, t2)?;
        let mut m = se2::compose(&se2::inverse(&a), &b);
        m.theta = se2::wrap_angle(m.theta);
        Some(Relation { t1_s: t1.as_secs_f64(), t2_s: t2.as_secs_f64(), t1_from_t2: m })
    };
    let period_ns = options.sim.lidar.period_ns();
    let gap_ns = (options.relation_gap_s * 1e9).round() as u64;
    for pair in scan_stamps.windows(2) {
        if let Some(r) = relation(pair[0], pair[1]) {
            relations.line(r.to_line().as_bytes())?;
            summary.relations += 1;
        }
    }
    for (i, &t1) in scan_stamps.iter().enumerate() {
        let target = t1.0 + gap_ns;
        let found = scan_stamps[i..].iter().find(|t| t.0 + period_ns / 2 >= target);
        if let Some(&t2) = found.filter(|t| t.0 <= target + period_ns / 2) {
            if let Some(r) = relation(t1, t2) {
                relations.line(r.to_line().as_bytes())?;
                summary.relations += 1;
            }
        }
    }
    relations.finish()?;
    summary.sim_seconds = sim.now().as_secs_f64();
    summary.wall_seconds = started.elapsed().as_secs_f64();
    let files = match options.format {
        Format::Mcap => serde_json::json!({ "messages": MCAP_FILE, "clf": "run.clf", "relations": "run.relations" }),
        Format::Jsonl => serde_json::json!({
            "scans": JSONL_FILES[0],
            "wheels": JSONL_FILES[1],
            "truth": JSONL_FILES[2],
            "clf": "run.clf",
            "relations": "run.relations",
        }),
    };
    // The recorded robot's true build (a realistic profile draws it): what a calibration
    // should find.
    let nominal_radius = options.sim.robot.wheel_radius_m;
    let true_wheels = sim
        .robot(robot)
        .and_then(|r| r.true_wheels())
        .map(|wheels| wheels.iter().map(|w| w.radius_m / nominal_radius).collect::<Vec<_>>());
    let true_mount = sim.base_from_laser(robot).map(|m| [m.x, m.y, m.theta]);
    let meta = serde_json::json!({
        "true_build": {
            "wheel_radius_factors": true_wheels,
            "slip_mean_fraction": options.sim.robot.slip.mean_fraction,
            "base_from_laser": true_mount,
        },
        "world": world.name,
        "world_source": options.world_source,
        "seed": options.sim.seed,
        "profile": options.sim.profile,
        "trajectory": options.trajectory.to_string(),
        "seconds": summary.sim_seconds,
        "max_speed_m_s": options.script.max_speed_m_s,
        "robot": robot.0,
        "robots": world.robots.iter().map(|r| r.id.0).collect::<Vec<_>>(),
        "lidar": {
            "samples_per_rev": options.sim.lidar.samples_per_rev,
            "scan_rate_hz": options.sim.lidar.scan_rate_hz,
            "range_sigma_m": options.sim.lidar.range_sigma_m,
            "range_min_m": options.sim.lidar.range_min_m,
            "range_max_m": options.sim.lidar.range_max_m,
            "dropout_probability": options.sim.lidar.dropout_probability,
        },
        "wheel_rate_hz": options.sim.wheel_rate_hz,
        "truth_rate_hz": options.sim.truth_rate_hz,
        "relation_gap_s": options.relation_gap_s,
        "swarm": options.swarm.as_str(),
        "files": files,
        "counts": {
            "scans": summary.scans,
            "wheel_messages": summary.wheel_messages,
            "truth_messages": summary.truth_messages,
            "clf_records": summary.clf_records,
            "clf_skipped_before_odometry": summary.clf_skipped,
            "relations": summary.relations,
        },
    });
    let meta_path = options.out.join("run.json");
    let text = serde_json::to_vec_pretty(&meta)
        .map_err(|e| RecordError::Io { path: meta_path.display().to_string(), source: std::io::Error::other(e) })?;
    let mut meta_sink = LineFile::create(&meta_path)?;
    meta_sink.line(&text)?;
    meta_sink.finish()?;
    Ok(summary)
}
