//! The per-scan LiDAR odometry pipeline: deskew with the motion prior, downsample, register to
//! the local map from the prior's guess, learn the threshold, and add the scan to the map only
//! at keyframes, so that a robot at rest registers every scan to the same map and its noise
//! never integrates into motion.

use nalgebra::Matrix3;
use swarm_protocols::{Pose2, Stamp};

use crate::lidar::cell_means::CellMeans;
use crate::lidar::cloud::{transformer, Cloud};
use crate::lidar::icp::{register, IcpConfig, IcpError, Registration};
use crate::lidar::normals::{normal_at, NormalConfig};
use crate::lidar::search::{best_headings, HeadingSearch};
use crate::lidar::threshold::AdaptiveThreshold;
use crate::lidar::voxel::VoxelMap;
use swarm_robot::kinematics::BodyTwist;
use swarm_robot::se2;

/// Headings of the heading search that ICP starts from.
const HEADING_STARTS: usize = 3;

/// The shortest interval between scans whose motion tells a speed (scanners run below 100 Hz).
const MIN_SPEED_INTERVAL_S: f64 = 1e-3;

/// Without a prior, the last motion is held over at most this many of its intervals.
const MAX_EXTRAPOLATION: f64 = 3.0;

/// Tuning of LiDAR odometry. The defaults suit the RPLidar S3 in a small arena.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarOdometryConfig {
    /// The laser's mounting pose on the robot.
    pub base_from_laser: Pose2,
    /// Returns nearer than this are dropped (the robot itself), metres.
    pub range_min_m: f64,
    /// Returns at or beyond this are dropped, metres.
    pub range_max_m: f64,
    /// Cell size of the local map, metres.
    pub voxel_m: f64,
    /// Points a map cell holds at most.
    pub max_points_per_voxel: usize,
    /// Spacing of the points a keyframe adds to the map, metres.
    pub map_spacing_m: f64,
    /// Spacing of the points registered, metres.
    pub source_spacing_m: f64,
    /// Map cells farther than this from the robot are dropped at each keyframe, metres.
    pub map_radius_m: f64,
    /// Map cells no keyframe's point has fallen in over the last this many metres driven are
    /// dropped (a place left long ago was mapped from poses that have drifted since; met again
    /// after a loop, it would pull the scan out of place). `None`: cells are kept while in the
    /// radius, as the robot's are: its drift over a tour is small enough that the places it
    /// comes back to still hold it (docs/ACCURACY.md has the measurement).
    pub map_memory_m: Option<f64>,
    /// Prediction error assumed before any motion has been seen, metres.
    pub initial_threshold_m: f64,
    /// Motions shorter than this teach the threshold nothing, metres.
    pub min_motion_m: f64,
    /// Floor of the correspondence distance, metres (map spacing and range noise).
    pub min_correspondence_m: f64,
    /// Cap of the correspondence distance, metres: the neighbour search costs the square of
    /// this over the cell size, so keep it within a few cells (a larger prediction error is
    /// pulled in over the iterations by the nearer points).
    pub max_correspondence_m: f64,
    /// Floor of the robust kernel's scale, metres (the range noise).
    pub min_kernel_m: f64,
    /// A new keyframe once the robot is this far from the last one, metres…
    pub keyframe_distance_m: f64,
    /// …or has turned this much, radians.
    pub keyframe_angle_rad: f64,
    /// Factor on the registration's covariance (neighbouring returns are not independent).
    pub covariance_scale: f64,
    /// A scan fits badly when its share of points with a correspondence falls below this
    /// fraction of the recent scans' mean share…
    pub misfit_share_ratio: f64,
    /// …and below that mean by this many of their standard deviations (a sensor whose share
    /// varies much from scan to scan, as a 180-beam scanner's does, is not searched again for
    /// its ordinary variation).
    pub misfit_share_sigmas: f64,
    /// A scan that fits badly and whose returns span time may have stopped in a wrong minimum
    /// (a scan smeared by a wrong deskew, as the wheels' twist is in a hard reversal when they
    /// spin): it is registered again from there with the correspondence distance and the
    /// kernel this many times wider, then refined at the usual ones, and the result is kept
    /// when more points fit and it moved the pose by at most one usual correspondence distance
    /// and `wide_max_turn_rad` (a wrong prior's error, not another place). A scan that still
    /// fits badly does not enter the map. 1: no second search.
    pub wide_correspondence_factor: f64,
    /// The most the second search may turn the pose.
    pub wide_max_turn_rad: f64,
    /// A scan that fits badly is also searched for its heading, up to this far either side of
    /// the prior's (its best few headings by how many points then find a map point are starts
    /// for ICP, and the result that fits most points is kept if it fits more): a prior whose
    /// heading is off by more than ICP pulls in (a fast turn, wheels that slipped in one) is
    /// recovered. 0: no heading search.
    pub heading_search_rad: f64,
    /// The step of the heading search.
    pub heading_step_rad: f64,
    /// A scan given a prior that still fits badly after the searches is also registered from
    /// the LiDAR's own last motion (wheel odometry that stalled and then caught up at once
    /// gives a prior holding motion the LiDAR already followed), and that result is kept if
    /// more of the scan fits.
    pub retry_from_own_motion: bool,
    /// Scans in a row that fit badly after which the bad fit is taken as the world's (a new
    /// place, a lasting occlusion): they enter the map and the recent share follows them.
    pub misfit_run_limit: u32,
    /// Keyframes after its first point over which a map cell takes new points; after that it
    /// only trades its lightest point for a much heavier one ([`VoxelMap::close_cells_after`]).
    /// A pass by a surface fills its cells; the stray single returns that keep landing in the
    /// cells it left short of points, from everywhere the robot goes later, made the map's
    /// heading wander by half a degree in a small arena. `None`: cells stay open.
    pub cell_open_keyframes: Option<u64>,
    /// A search's result (the wider one, the heading search, the retry from the LiDAR's own
    /// motion) that lands farther than this many adaptive-threshold σ from the registration it
    /// would replace must fit more of the scan by at least the recent share's spread; a nearby
    /// one is taken for any gain. Infinite: every result is nearby.
    pub search_far_sigmas: f64,
    /// Normal estimation for map points.
    pub normals: NormalConfig,
    /// ICP limits.
    pub icp: IcpConfig,
}

impl Default for LidarOdometryConfig {
    fn default() -> Self {
        Self {
            base_from_laser: Pose2::default(),
            range_min_m: 0.1,
            range_max_m: 12.0,
            voxel_m: 0.05,
            max_points_per_voxel: 5,
            map_spacing_m: 0.02,
            source_spacing_m: 0.03,
            map_radius_m: 12.0,
            map_memory_m: None,
            initial_threshold_m: 0.1,
            min_motion_m: 0.005,
            min_correspondence_m: 0.05,
            max_correspondence_m: 0.15,
            min_kernel_m: 0.01,
            keyframe_distance_m: 0.05,
            keyframe_angle_rad: 2.5f64.to_radians(),
            covariance_scale: 4.0,
            misfit_share_ratio: 0.9,
            misfit_share_sigmas: 3.0,
            wide_correspondence_factor: 3.0,
            wide_max_turn_rad: 20f64.to_radians(),
            heading_search_rad: 30f64.to_radians(),
            heading_step_rad: 1f64.to_radians(),
            retry_from_own_motion: true,
            misfit_run_limit: 3,
            cell_open_keyframes: Some(10),
            search_far_sigmas: 3.0,
            normals: NormalConfig::default(),
            icp: IcpConfig::default(),
        }
    }
}

/// What the rest of the robot knows about the motion since the previous scan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionPrior {
    /// `previous_from_current` between the two scans' stamps (wheel odometry), if known.
    pub motion: Option<Pose2>,
    /// The body twist while this scan was taken, for deskewing, if known.
    pub twist: Option<BodyTwist>,
}

/// Why a scan was refused (the odometry's state is unchanged).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LidarError {
    /// The scan is not newer than the previous one.
    #[error("scan at {got:?} is not newer than the previous one at {previous:?}")]
    OutOfOrder {
        /// The previous scan's stamp.
        previous: Stamp,
        /// This scan's.
        got: Stamp,
    },
    /// Too few returns in range to register.
    #[error("{points} returns in range, at least {needed} needed")]
    TooFewPoints {
        /// Returns kept.
        points: usize,
        /// The minimum.
        needed: usize,
    },
    /// Registration failed.
    #[error("registration failed: {0}")]
    Registration(#[from] IcpError),
}

/// The result of one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarStep {
    /// The scan's stamp.
    pub stamp: Stamp,
    /// `lidar_odom_from_base` at the stamp.
    pub pose: Pose2,
    /// Its covariance (x, y, θ) relative to the map, odometry frame.
    pub covariance: Matrix3<f64>,
    /// `previous_from_current` since the previous scan.
    pub motion: Pose2,
    /// The last keyframe before this scan (0 is the first scan).
    pub keyframe_id: u64,
    /// The id of the keyframe this scan starts, when its points joined the map (the next
    /// scans are measured against it).
    pub starts_keyframe: Option<u64>,
    /// Points registered.
    pub points: usize,
    /// Correspondences found.
    pub correspondences: usize,
    /// ICP steps.
    pub iterations: usize,
    /// Correspondence distance used, metres.
    pub max_correspondence_m: f64,
    /// Directions the geometry left unconstrained.
    pub degenerate_directions: usize,
    /// Robust RMS of the final residuals, metres.
    pub residual_rms_m: f64,
    /// Whether the registration converged within its iteration limit.
    pub converged: bool,
    /// Whether the scan fitted so badly that it was kept out of the map.
    pub held_out: bool,
}

/// LiDAR odometry of one robot, in its own odometry frame (the first scan's pose is the origin).
#[derive(Debug, Clone)]
pub struct LidarOdometry {
    config: LidarOdometryConfig,
    map: VoxelMap,
    threshold: AdaptiveThreshold,
    last: Option<(Stamp, Pose2)>,
    last_motion: Pose2,
    last_dt_s: f64,
    keyframe: (u64, Pose2),
    /// The recent keyframes' ids with the path driven up to each, metres, oldest first (those
    /// within the map's memory, and the one before).
    keyframe_path: std::collections::VecDeque<(u64, f64)>,
    /// The founding scan's cloud while the map rests on it undeskewed (it came without a
    /// twist): the next scan's registered motion deskews it and the map is founded again.
    provisional: Option<Cloud>,
    /// Scratch space of the cell means, kept from scan to scan.
    means: CellMeans,
    /// The recent scans' share of points with a correspondence: its running mean and variance
    /// (over about ten scans).
    share: Option<(f64, f64)>,
    /// Scans in a row that fitted badly even after the second search.
    misfits: u32,
}

impl LidarOdometry {
    /// Odometry with an empty map.
    pub fn new(config: LidarOdometryConfig) -> Self {
        let map = new_map(&config);
        let threshold = AdaptiveThreshold::new(config.initial_threshold_m, config.min_motion_m, config.range_max_m);
        Self {
            config,
            map,
            threshold,
            last: None,
            last_motion: Pose2::default(),
            last_dt_s: 0.0,
            keyframe: (0, Pose2::default()),
            keyframe_path: std::collections::VecDeque::new(),
            provisional: None,
            means: CellMeans::default(),
            share: None,
            misfits: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LidarOdometryConfig {
        &self.config
    }

    /// The local map.
    pub fn map(&self) -> &VoxelMap {
        &self.map
    }

    /// The latest pose, `lidar_odom_from_base`, if a scan has been registered.
    pub fn pose(&self) -> Option<Pose2> {
        self.last.map(|(_, p)| p)
    }

    /// Registers one scan (`cloud` in the laser frame, times after `stamp`).
    pub fn process(&mut self, stamp: Stamp, cloud: &Cloud, prior: &MotionPrior) -> Result<LidarStep, LidarError> {
        let needed = self.config.icp.min_correspondences;
        if let Some((previous, _)) = self.last {
            if stamp <= previous {
                return Err(LidarError::OutOfOrder { previous, got: stamp });
            }
        }
        let dt_s = self.last.map_or(0.0, |(previous, _)| stamp.seconds_since(previous));
        // Motion guess: the prior, else the last motion scaled to this interval. A last interval
        // too short to carry a speed (a stamp that was moved past a backwards one) predicts no
        // motion, and the scaling is capped: held over many intervals (scans refused in a row,
        // a gap in the stream) the last speed predicts a place the robot may never have gone,
        // and every later scan would be looked for there.
        let guess_motion = prior.motion.or_else(|| self.own_motion(dt_s)).unwrap_or_default();
        let twist = prior.twist.unwrap_or_else(|| {
            if dt_s > 0.0 {
                BodyTwist::covering(&guess_motion, dt_s)
            } else {
                BodyTwist::default()
            }
        });
        let deskewed = cloud.deskewed(&self.config.base_from_laser, &twist);
        if deskewed.len() < needed {
            return Err(LidarError::TooFewPoints { points: deskewed.len(), needed });
        }

        let Some((_, last_pose)) = self.last else {
            // The first scan founds the map at the origin.
            let pose = Pose2::default();
            self.insert(&deskewed, &pose);
            self.last = Some((stamp, pose));
            self.keyframe = (0, pose);
            self.keyframe_path.clear();
            self.keyframe_path.push_back((0, 0.0));
            self.provisional = prior.twist.is_none().then(|| cloud.clone());
            return Ok(LidarStep {
                stamp,
                pose,
                covariance: Matrix3::zeros(),
                motion: Pose2::default(),
                keyframe_id: 0,
                starts_keyframe: Some(0),
                points: 0,
                correspondences: 0,
                iterations: 0,
                max_correspondence_m: 0.0,
                degenerate_directions: 0,
                residual_rms_m: 0.0,
                converged: true,
                held_out: false,
            });
        };

        let source = self.means.means(&deskewed, self.config.source_spacing_m);
        let guess = se2::compose(&last_pose, &guess_motion);
        let sigma = self.threshold.sigma_m();
        let max_correspondence_m =
            (3.0 * sigma).max(self.config.min_correspondence_m).min(self.config.max_correspondence_m);
        let kernel_m = (sigma / 3.0).max(self.config.min_kernel_m);
        // A prior far enough off that too few points find a map point near them gets the
        // heading search before the scan is refused.
        let mut registration =
            match register(&source, &self.map, &guess, max_correspondence_m, kernel_m, &self.config.icp) {
                Err(e @ IcpError::TooFewCorrespondences { .. }) if self.config.heading_search_rad > 0.0 => {
                    self.search_heading(&source, &guess, max_correspondence_m, kernel_m).ok_or(e)?
                }
                other => other?,
            };
        let farthest = farthest_range(&source);
        // Only a scan whose returns span time can have been smeared by its deskew; one taken
        // all at once (a log's) that fits badly is seeing something new, not stuck.
        let spans_time = cloud.points.iter().any(|p| p.t_s > 0.0);
        let mut deskewed = deskewed;
        // The points last registered: the first pass's, or the second deskew's.
        let mut refined = None;
        if prior.twist.is_none() && dt_s > 0.0 && spans_time {
            // No measured twist: deskew again with the motion just registered, and refine.
            let motion = se2::compose(&se2::inverse(&last_pose), &registration.pose);
            deskewed = cloud.deskewed(&self.config.base_from_laser, &BodyTwist::covering(&motion, dt_s));
            let again = self.means.means(&deskewed, self.config.source_spacing_m);
            let start = registration.pose;
            registration = register(&again, &self.map, &start, max_correspondence_m, kernel_m, &self.config.icp)?;
            refined = Some(again);
        }

        if let Some(founding) = &self.provisional {
            let m = se2::compose(&se2::inverse(&last_pose), &registration.pose);
            // How far the founding scan's points moved over its revolution, at most.
            let smear_m = m.x.hypot(m.y) + m.theta.abs() * farthest;
            if dt_s > 0.0 && smear_m > self.config.min_motion_m {
                // The map rests on a scan taken while the robot was moving: deskew it with the
                // motion now registered (the twist held over its revolution), found the map
                // again, and register this scan to that. A robot that was still keeps its map.
                let mut map = new_map(&self.config);
                let founding = founding.deskewed(&self.config.base_from_laser, &BodyTwist::covering(&m, dt_s));
                insert(&mut map, &mut self.means, &self.config, &founding, &last_pose);
                let start = registration.pose;
                let points = refined.as_deref().unwrap_or(&source);
                registration = register(points, &map, &start, max_correspondence_m, kernel_m, &self.config.icp)?;
                self.map = map;
            }
        }
        // Only the scan after the founding one can tell how the founding scan was smeared.
        self.provisional = None;
        let points = refined.as_deref().unwrap_or(&source);
        let share_of = |r: &Registration| r.correspondences as f64 / points.len().max(1) as f64;
        let misfit_at = |share: f64| {
            self.share.is_some_and(|(mean, variance): (f64, f64)| {
                share < self.config.misfit_share_ratio * mean
                    && share < mean - self.config.misfit_share_sigmas * variance.sqrt()
            })
        };
        let misfit = misfit_at(share_of(&registration));
        // A search's result that lands far from the registration it would replace must fit
        // more points by at least the recent scans' spread of the share; one nearby is taken
        // for any gain. Between two poses that fit about as well the one nearer the prior's
        // neighbourhood stands: a scan that sees much the map has not (a door into a new
        // room) can pair a few more points at a wrong place.
        let margin = self.share.map_or(0.0, |(_, variance): (f64, f64)| variance.sqrt());
        let far_m = self.config.search_far_sigmas * self.threshold.sigma_m();
        let threshold = &self.threshold;
        let beats = |a: &Registration, b: &Registration| {
            let far = threshold.apart_m(&b.pose, &a.pose, farthest) > far_m;
            share_of(a) > share_of(b) + if far { margin } else { 0.0 }
        };
        if misfit && spans_time && self.config.wide_correspondence_factor > 1.0 {
            let reach = max_correspondence_m * self.config.wide_correspondence_factor;
            let start = registration.pose;
            let wide = register(points, &self.map, &start, reach, kernel_m.max(reach / 3.0), &self.config.icp)
                .and_then(|w| register(points, &self.map, &w.pose, max_correspondence_m, kernel_m, &self.config.icp));
            if let Ok(fine) = wide {
                let moved = se2::compose(&se2::inverse(&start), &fine.pose);
                let near = moved.x.hypot(moved.y) <= max_correspondence_m
                    && moved.theta.abs() <= self.config.wide_max_turn_rad;
                if near && beats(&fine, &registration) {
                    registration = fine;
                }
            }
        }
        if misfit_at(share_of(&registration)) && self.config.heading_search_rad > 0.0 {
            if let Some(found) = self.search_heading(points, &guess, max_correspondence_m, kernel_m) {
                if beats(&found, &registration) {
                    registration = found;
                }
            }
        }
        // A prior that jumps (wheel odometry that stalled and then caught up at once, so that
        // this scan's prior holds the motion the LiDAR already followed over the last scans), or
        // one far off for any other reason, is beyond the searches around it: the LiDAR's own
        // last motion is tried too.
        let own = prior.motion.filter(|_| self.config.retry_from_own_motion).and_then(|_| self.own_motion(dt_s));
        if let Some(own) = own.filter(|_| misfit_at(share_of(&registration))) {
            let start = se2::compose(&last_pose, &own);
            if let Ok(found) = register(points, &self.map, &start, max_correspondence_m, kernel_m, &self.config.icp) {
                if beats(&found, &registration) {
                    registration = found;
                }
            }
        }
        // A scan that still fits badly is kept out of the map and out of the recent share (it
        // would lower the mean, widen the spread and hide the next bad one), unless bad fits
        // have lasted long enough to be the world's.
        let share = share_of(&registration);
        let held_out = spans_time && misfit_at(share) && self.misfits < self.config.misfit_run_limit;
        self.misfits = if held_out { self.misfits + 1 } else { 0 };
        if !held_out {
            self.share = Some(match self.share {
                None => (share, 0.0),
                Some((mean, variance)) => {
                    let d = share - mean;
                    (mean + 0.1 * d, 0.9 * (variance + 0.1 * d * d))
                }
            });
        }
        let pose = registration.pose;
        let motion = se2::compose(&se2::inverse(&last_pose), &pose);
        self.threshold.update(&guess, &pose, guess_motion.x.hypot(guess_motion.y), farthest);
        let covariance = registration.covariance * self.config.covariance_scale;
        let (keyframe_id, lidar_odom_from_keyframe) = self.keyframe;
        let keyframe_from_base = se2::compose(&se2::inverse(&lidar_odom_from_keyframe), &pose);

        let starts_new = !held_out
            && (keyframe_from_base.x.hypot(keyframe_from_base.y) > self.config.keyframe_distance_m
                || keyframe_from_base.theta.abs() > self.config.keyframe_angle_rad);
        let starts_keyframe = starts_new.then_some(keyframe_id + 1);
        if starts_new {
            if self.config.map_memory_m.is_some() {
                self.map.set_epoch(keyframe_id + 1);
            }
            self.map.set_keyframe(keyframe_id + 1);
            self.insert(&deskewed, &pose);
            self.map.trim([pose.x, pose.y], self.config.map_radius_m);
            if let Some(memory_m) = self.config.map_memory_m {
                let driven = self.keyframe_path.back().map_or(0.0, |&(_, path)| path)
                    + keyframe_from_base.x.hypot(keyframe_from_base.y);
                self.keyframe_path.push_back((keyframe_id + 1, driven));
                // The oldest keyframe still within the memory: cells last seen before it go.
                while self.keyframe_path.get(1).is_some_and(|&(_, path)| driven - path >= memory_m) {
                    self.keyframe_path.pop_front();
                }
                if let Some(&(oldest, path)) = self.keyframe_path.front() {
                    if driven - path >= memory_m {
                        self.map.forget_before(oldest + 1);
                    }
                }
            }
            self.keyframe = (keyframe_id + 1, pose);
        }
        self.last = Some((stamp, pose));
        self.last_motion = motion;
        self.last_dt_s = dt_s;
        Ok(LidarStep {
            stamp,
            pose,
            covariance,
            motion,
            keyframe_id,
            starts_keyframe,
            points: source.len(),
            correspondences: registration.correspondences,
            iterations: registration.iterations,
            max_correspondence_m,
            degenerate_directions: registration.degenerate_directions,
            residual_rms_m: registration.residual_rms_m,
            converged: registration.converged,
            held_out,
        })
    }

    /// The last registered motion held over `dt_s` (the constant-velocity guess), when the last
    /// interval was long enough to tell a speed.
    fn own_motion(&self, dt_s: f64) -> Option<Pose2> {
        (self.last_dt_s >= MIN_SPEED_INTERVAL_S)
            .then(|| scale_motion(&self.last_motion, (dt_s / self.last_dt_s).min(MAX_EXTRAPOLATION)))
    }

    /// ICP from each of the best headings around `guess` ([`best_headings`]): the registration
    /// that paired the most points, if any registered.
    fn search_heading(&self, points: &[[f64; 2]], guess: &Pose2, reach_m: f64, kernel_m: f64) -> Option<Registration> {
        let search = HeadingSearch {
            span_rad: self.config.heading_search_rad,
            step_rad: self.config.heading_step_rad,
            reach_m,
            starts: HEADING_STARTS,
        };
        best_headings(points, &self.map, guess, &search)
            .into_iter()
            .filter_map(|(start, _)| register(points, &self.map, &start, reach_m, kernel_m, &self.config.icp).ok())
            .max_by_key(|r| r.correspondences)
    }

    /// Adds a deskewed scan seen from `lidar_odom_from_base` to the map.
    fn insert(&mut self, deskewed: &[[f64; 2]], lidar_odom_from_base: &Pose2) {
        insert(&mut self.map, &mut self.means, &self.config, deskewed, lidar_odom_from_base);
    }
}

/// An empty map with the configured cells.
fn new_map(config: &LidarOdometryConfig) -> VoxelMap {
    let mut map = VoxelMap::new(config.voxel_m, config.max_points_per_voxel);
    if let Some(open) = config.cell_open_keyframes {
        map.close_cells_after(open);
    }
    map
}

/// Adds a deskewed scan seen from `lidar_odom_from_base` to `map`: cell means at the map spacing, weighed
/// by the returns behind them (a full cell trades its lightest point for a much heavier one), each
/// with the normal of the line through its neighbours.
fn insert(
    map: &mut VoxelMap,
    means: &mut CellMeans,
    config: &LidarOdometryConfig,
    deskewed: &[[f64; 2]],
    lidar_odom_from_base: &Pose2,
) {
    let (s, c) = lidar_odom_from_base.theta.sin_cos();
    let lidar_odom_from_base = transformer(lidar_odom_from_base);
    let counted = means.counted(deskewed, config.map_spacing_m);
    let means: Vec<[f64; 2]> = counted.iter().map(|(m, _)| *m).collect();
    map.add_weighted_with(
        counted.iter().enumerate().map(|(i, (mean, returns))| (lidar_odom_from_base(*mean), *returns as f64, i)),
        |i| normal_at(&means, i, &config.normals).map(|n| [c * n[0] - s * n[1], s * n[0] + c * n[1]]),
    );
}

/// The largest `hypot` of the points' coordinates, asked of only the points whose squared range
/// comes within rounding of the largest: the same value as taking it of every point, for a
/// fraction of the library calls.
fn farthest_range(points: &[[f64; 2]]) -> f64 {
    let square = |p: &[f64; 2]| p[0] * p[0] + p[1] * p[1];
    let largest = points.iter().map(square).fold(0.0, f64::max);
    let bound = largest * (1.0 - 1e-9);
    points.iter().filter(|p| square(p) >= bound).map(|p| p[0].hypot(p[1])).fold(0.0, f64::max)
}

/// The motion scaled by `f` (same twist held `f` times as long, to first order).
fn scale_motion(motion: &Pose2, f: f64) -> Pose2 {
    Pose2::new(motion.x * f, motion.y * f, se2::wrap_angle(motion.theta * f))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_farthest_range_is_the_largest_hypot_to_the_bit() {
        let mut x = 0.123_f64;
        let mut next = || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        };
        for round in 0..200 {
            let scale = 0.1 + f64::from(round) * 0.37;
            let mut points: Vec<[f64; 2]> =
                (0..400).map(|_| [(next() - 0.5) * scale, (next() - 0.5) * scale]).collect();
            // Near-ties: the same range in different directions.
            points.push([points[0][1], points[0][0]]);
            points.push([-points[1][0], points[1][1]]);
            let every = points.iter().map(|p| p[0].hypot(p[1])).fold(0.0, f64::max);
            assert_eq!(farthest_range(&points).to_bits(), every.to_bits(), "round {round}");
        }
        assert_eq!(farthest_range(&[]), 0.0);
    }

    /// Segments of a world, `[a, b]`.
    type World = Vec<[[f64; 2]; 2]>;

    /// The range along a ray from `origin` at `bearing` to the nearest segment, if any.
    fn cast(world: &World, origin: [f64; 2], bearing: f64) -> Option<f64> {
        let d = [bearing.cos(), bearing.sin()];
        world
            .iter()
            .filter_map(|[a, b]| {
                let e = [b[0] - a[0], b[1] - a[1]];
                let denominator = d[0] * e[1] - d[1] * e[0];
                if denominator.abs() < 1e-12 {
                    return None;
                }
                let w = [a[0] - origin[0], a[1] - origin[1]];
                let t = (w[0] * e[1] - w[1] * e[0]) / denominator;
                let u = (w[0] * d[1] - w[1] * d[0]) / denominator;
                (t > 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
            })
            .min_by(f64::total_cmp)
    }

    /// A scan of 720 beams taken all at once from `pose` (laser at the base), returns within
    /// `range_max_m`.
    fn scan_within(world: &World, pose: &Pose2, range_max_m: f64) -> Cloud {
        Cloud::from_polar(
            (0..720).filter_map(|i| {
                let bearing = i as f64 * std::f64::consts::TAU / 720.0;
                cast(world, [pose.x, pose.y], pose.theta + bearing).map(|r| (bearing, r, 0.0))
            }),
            0.1,
            range_max_m,
        )
    }

    /// [`scan_within`] 100 m.
    fn scan(world: &World, pose: &Pose2) -> Cloud {
        scan_within(world, pose, 100.0)
    }

    /// A 20 m hall 2 m wide with a post every metre along each wall.
    fn hall() -> World {
        let mut world = vec![[[-2.0, -1.0], [18.0, -1.0]], [[-2.0, 1.0], [18.0, 1.0]]];
        for i in -2..18 {
            let x = f64::from(i);
            world.push([[x, -1.0], [x, -0.8]]);
            world.push([[x + 0.5, 1.0], [x + 0.5, 0.8]]);
        }
        world
    }

    /// Drives `steps` scans 0.1 m apart along the hall with the true motion as prior.
    fn drive(config: LidarOdometryConfig, steps: u32) -> LidarOdometry {
        let world = hall();
        let mut odometry = LidarOdometry::new(config);
        for k in 0..steps {
            let pose = Pose2::new(0.1 * f64::from(k), 0.0, 0.0);
            let prior = MotionPrior { motion: (k > 0).then(|| Pose2::new(0.1, 0.0, 0.0)), twist: None };
            let cloud = scan_within(&world, &pose, odometry.config().range_max_m);
            odometry.process(Stamp::from_nanos(u64::from(k + 1) * 100_000_000), &cloud, &prior).expect("registers");
        }
        odometry
    }

    #[test]
    fn without_a_prior_a_stamp_squeezed_against_the_last_does_not_send_the_guess_away() {
        // Scans 2 cm and 100 ms apart across the room, no prior; scan 5's stamp lies 1 µs after
        // scan 4's (a logger that stamped it late, then moved it past the one before): its
        // 2 cm in 1 µs is no speed to predict the next scans with.
        let world = room_with_posts();
        let mut odometry = LidarOdometry::new(LidarOdometryConfig::default());
        let none = MotionPrior::default();
        for k in 0..15u64 {
            let pose = Pose2::new(0.02 * k as f64, 0.0, 0.0);
            let nanos = if k == 5 { 400_000_001 + 1_000 } else { k * 100_000_000 + 1 };
            let step = odometry.process(Stamp::from_nanos(nanos), &scan(&world, &pose), &none).expect("registers");
            assert!((step.pose.x - pose.x).abs() < 0.005 && step.pose.y.abs() < 0.005, "scan {k}: {:?}", step.pose);
        }
    }

    #[test]
    fn a_prior_that_stalls_and_then_catches_up_at_once_does_not_throw_the_turn_away() {
        assert!(stalled_prior_worst_heading_deg(true) < 0.5);
        // Without the retry from the LiDAR's own motion the catch-up throws it off.
        assert!(stalled_prior_worst_heading_deg(false) > 10.0);
    }

    /// The worst heading error (degrees) through a turn whose prior stalls and catches up.
    fn stalled_prior_worst_heading_deg(retry_from_own_motion: bool) -> f64 {
        // Turning in place 15° a scan while the wheel odometry reports nothing for four scans
        // and then the whole 75° at once: the LiDAR followed the first 60°, so the prior's
        // catch-up put on top of them is 60° off, past the heading search.
        let world = room_with_posts();
        let mut odometry =
            LidarOdometry::new(LidarOdometryConfig { retry_from_own_motion, ..LidarOdometryConfig::default() });
        let step_rad = 15f64.to_radians();
        let mut worst = 0.0f64;
        for k in 0..8u64 {
            let truth = Pose2::new(0.0, 0.0, step_rad * k as f64);
            let reported = match k {
                0 => None,
                1..=4 => Some(Pose2::default()),
                5 => Some(Pose2::new(0.0, 0.0, 5.0 * step_rad)),
                _ => Some(Pose2::new(0.0, 0.0, step_rad)),
            };
            let prior = MotionPrior { motion: reported, twist: None };
            match odometry.process(Stamp::from_nanos(k * 100_000_000 + 1), &scan(&world, &truth), &prior) {
                Ok(step) => worst = worst.max(se2::wrap_angle(step.pose.theta - truth.theta).to_degrees().abs()),
                Err(_) => worst = f64::INFINITY,
            }
        }
        worst
    }

    #[test]
    fn a_map_with_a_memory_forgets_the_places_left_behind_and_one_without_keeps_them() {
        // Returns reach 3 m: after 6 m the first metres of the hall are out of sight.
        let config = LidarOdometryConfig { range_max_m: 3.0, map_radius_m: 12.0, ..LidarOdometryConfig::default() };
        let forgetful = drive(LidarOdometryConfig { map_memory_m: Some(2.0), ..config.clone() }, 61);
        let keeping = drive(LidarOdometryConfig { map_memory_m: None, ..config }, 61);
        let behind = |o: &LidarOdometry| o.map().points().filter(|p| p.xy[0] < 0.0).count();

        assert!(behind(&keeping) > 50, "kept: {}", behind(&keeping));
        assert_eq!(behind(&forgetful), 0);
        // What is in sight stays: the walls around the robot at 6 m.
        let around = |o: &LidarOdometry| o.map().points().filter(|p| (p.xy[0] - 6.0).abs() < 2.0).count();
        assert!(around(&forgetful) > 50, "{}", around(&forgetful));
        assert!((forgetful.pose().expect("a pose").x - 6.0).abs() < 0.01);
    }

    /// A 7 × 4.5 m room with three cross-shaped posts.
    fn room_with_posts() -> World {
        let mut world: World = vec![
            [[-3.0, -2.0], [4.0, -2.0]],
            [[4.0, -2.0], [4.0, 2.5]],
            [[4.0, 2.5], [-3.0, 2.5]],
            [[-3.0, 2.5], [-3.0, -2.0]],
        ];
        for post in [[1.5, 1.0], [-1.0, -1.2], [2.5, -0.5]] {
            world.push([[post[0] - 0.1, post[1]], [post[0] + 0.1, post[1]]]);
            world.push([[post[0], post[1] - 0.1], [post[0], post[1] + 0.1]]);
        }
        world
    }

    /// A room with posts, a robot standing in it for five scans and then turned 25° while its
    /// prior says it did not turn: the pose registered at the turn.
    fn turn_unseen_by_the_prior(heading_search_deg: f64) -> Result<LidarStep, LidarError> {
        let world = room_with_posts();
        let config = LidarOdometryConfig {
            heading_search_rad: heading_search_deg.to_radians(),
            ..LidarOdometryConfig::default()
        };
        let mut odometry = LidarOdometry::new(config);
        let still = MotionPrior { motion: Some(Pose2::default()), twist: None };
        for k in 0..5 {
            odometry.process(Stamp::from_nanos(k * 100_000_000 + 1), &scan(&world, &Pose2::default()), &still)?;
        }
        let turned = Pose2::new(0.0, 0.0, 25f64.to_radians());
        odometry.process(Stamp::from_nanos(500_000_001), &scan(&world, &turned), &still)
    }

    #[test]
    fn a_turn_the_prior_missed_is_found_by_the_heading_search() {
        let found = turn_unseen_by_the_prior(30.0).expect("registers");
        assert!((found.pose.theta.to_degrees() - 25.0).abs() < 0.1, "{:?}", found.pose);
        assert!(found.pose.x.hypot(found.pose.y) < 0.005, "{:?}", found.pose);
        // Without the search the scan stops near the prior or is refused.
        match turn_unseen_by_the_prior(0.0) {
            Ok(step) => assert!((step.pose.theta.to_degrees() - 25.0).abs() > 5.0, "{:?}", step.pose),
            Err(e) => assert!(matches!(e, LidarError::Registration(_)), "{e}"),
        }
    }
}
