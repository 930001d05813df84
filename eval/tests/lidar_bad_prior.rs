//! LiDAR odometry through a few scans whose wheel prior is far off, as in a hard reversal on a
//! slippery floor where the wheels spin (measured in the lab tour: the wheels reported 0.3 m/s
//! backwards while the body was still, and turned 3.9° more than it did in one revolution). The
//! smeared scan registers some degrees off, and the next scans, starting from there, stay off:
//! the map then takes them, and the error is there for good. With the second, wider search, the
//! heading search and the retry from the LiDAR's own motion of a scan that fits badly, and such a
//! scan kept out of the map, the pose comes back within a fraction of a degree; without them, it
//! stays off.

use swarm_agent::lidar::odometry::MotionPrior;
use swarm_agent::lidar::{Cloud, LidarOdometry, LidarOdometryConfig};
use swarm_eval::true_motion_prior;
use swarm_protocols::{Pose2, RobotId, Scan, Stamp};
use swarm_robot::kinematics::BodyTwist;
use swarm_robot::se2;
use swarm_sim::profile::Profile;
use swarm_sim::script::{scans_with_truth, ScriptConfig, Trajectory};
use swarm_sim::world::World;

/// Robot 1's scans over the first `seconds` of a 0.3 m/s figure eight in the lab world on
/// `profile`, with their true poses.
fn scans(profile: &str, seconds: u64) -> Vec<(Scan, Pose2)> {
    let world = World::load(std::path::Path::new("../sim/worlds/lab.toml")).expect("the lab world loads");
    let config = Profile::load(profile).expect("a built-in profile").sim_config(1);
    let script = ScriptConfig { max_speed_m_s: 0.3, ..ScriptConfig::default() };
    let until = Stamp(seconds * 1_000_000_000);
    scans_with_truth(world, config, Trajectory::FigureEight, script, until, RobotId(1)).expect("the drive runs")
}

/// The worst heading error (degrees) over the scans from three after the bad ones, with
/// `config`; the wheels' prior of scans `bad` is turned by `extra_rad` too much, and its twist
/// by `extra_rad` per revolution too much (the smear).
fn worst_heading_after(
    scans: &[(Scan, Pose2)],
    config: &LidarOdometryConfig,
    bad: std::ops::Range<usize>,
    extra_rad: f64,
) -> f64 {
    let start = scans[0].1;
    let mut odometry = LidarOdometry::new(config.clone());
    let mut worst = 0.0f64;
    for k in 0..scans.len() - 1 {
        let (scan, pose) = &scans[k];
        let mut prior = if k == 0 { MotionPrior::default() } else { true_motion_prior(scans, k).expect("scan k") };
        if bad.contains(&k) {
            let dt = scans[k + 1].0.stamp.seconds_since(scan.stamp);
            prior.motion = prior.motion.map(|m| Pose2::new(m.x, m.y, m.theta + extra_rad));
            prior.twist = prior.twist.map(|t| BodyTwist { omega_rad_s: t.omega_rad_s + extra_rad / dt, ..t });
        }
        let cloud = Cloud::from_scan(scan, config.range_min_m, config.range_max_m);
        let step = odometry.process(scan.stamp, &cloud, &prior).expect("registers");
        if k >= bad.end + 3 {
            let truth = se2::compose(&se2::inverse(&start), pose);
            worst = worst.max(se2::compose(&se2::inverse(&truth), &step.pose).theta.to_degrees().abs());
        }
    }
    worst
}

/// For six places of the figure eight, two scans each, with the wheels' prior 8° off: the
/// worst heading error after them with the guard and without it (no second search, no heading
/// search, no retry from the LiDAR's own motion, every scan into the map, and the map's cells
/// left open: closed cells alone keep most of the smeared scans' points out of the map, which
/// on `ideal` brings the unguarded pose back at five places of six).
fn guarded_and_not(profile: &str) -> Vec<(f64, f64)> {
    let scans = scans(profile, 16);
    let extra = 8f64.to_radians();
    let unguarded = LidarOdometryConfig {
        wide_correspondence_factor: 1.0,
        misfit_run_limit: 0,
        heading_search_rad: 0.0,
        retry_from_own_motion: false,
        cell_open_keyframes: None,
        ..LidarOdometryConfig::default()
    };
    [20..22, 40..42, 60..62, 80..82, 100..102, 120..122]
        .into_iter()
        .map(|bad| {
            let guarded = worst_heading_after(&scans, &LidarOdometryConfig::default(), bad.clone(), extra);
            let without = worst_heading_after(&scans, &unguarded, bad.clone(), extra);
            eprintln!(
                "{profile}, scans {bad:?}: worst heading error after them {guarded:.3}° guarded, {without:.3}° not"
            );
            (guarded, without)
        })
        .collect()
}

/// Checks that the bad prior broke the unguarded odometry at three places at least (else the
/// test means nothing) and that with the guard the heading error stays under `bound_deg`
/// everywhere.
fn assert_comes_back(profile: &str, bound_deg: f64) {
    let results = guarded_and_not(profile);
    let broken = results.iter().filter(|(_, without)| *without > 5.0).count();
    assert!(broken >= 3, "the bad prior must break the unguarded odometry for this test to mean anything: {results:?}");
    assert!(results.iter().all(|(guarded, _)| *guarded < bound_deg), "{results:?}");
}

#[test]
fn a_pose_carried_off_by_a_wrong_prior_comes_back_on_the_datasheet_profile() {
    // Measured: 6.0–16.2° without the guard at four places of six, 0.63–0.76° with it
    // everywhere (the profile's own heading error).
    assert_comes_back("datasheet", 1.5);
}

#[test]
fn a_pose_carried_off_by_a_wrong_prior_comes_back_on_the_ideal_profile() {
    // Measured: 5.4–14.9° without the guard at three places of six, 0.160–0.180° with it.
    assert_comes_back("ideal", 0.35);
}
