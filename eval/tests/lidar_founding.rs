//! LiDAR odometry on a robot that turns from its first scan, whose wheel odometry has no twist yet
//! for that scan (as on the agent: the wheels need readings before they give one) and an exact
//! one for every later scan: the map's founding scan is deskewed once the next scan has shown the
//! motion, so the heading carries no smear-induced offset (an undeskewed founding scan left
//! −1.5° to −2° in the whole map).

use swarm_agent::lidar::odometry::MotionPrior;
use swarm_agent::lidar::{Cloud, LidarOdometry, LidarOdometryConfig};
use swarm_eval::true_motion_prior;
use swarm_protocols::{Pose2, RobotId, Scan, Stamp};
use swarm_robot::se2;
use swarm_sim::engine::SimConfig;
use swarm_sim::script::{scans_with_truth, ScriptConfig, Trajectory};
use swarm_sim::world::World;

/// Robot 1's scans over the first `seconds` of a 0.3 m/s figure eight, each with its true pose.
fn figure_eight_scans(seconds: u64) -> Vec<(Scan, Pose2)> {
    let world = World::default_arena().expect("the default arena is valid");
    let script = ScriptConfig { max_speed_m_s: 0.3, ..ScriptConfig::default() };
    let until = Stamp(seconds * 1_000_000_000);
    scans_with_truth(world, SimConfig::default(), Trajectory::FigureEight, script, until, RobotId(1))
        .expect("the drive runs")
}

#[test]
fn a_robot_turning_from_its_first_scan_keeps_an_unbiased_heading() {
    let scans = figure_eight_scans(6);
    let start = scans.first().expect("scans").1;
    let first_turn = se2::compose(&se2::inverse(&start), &scans[1].1).theta.to_degrees();
    assert!(first_turn.abs() > 1.0, "the robot turns during the first revolution ({first_turn:.2}°)");
    let config = LidarOdometryConfig::default();
    let mut odometry = LidarOdometry::new(config.clone());
    let mut errors = Vec::new();
    for (k, (scan, pose)) in scans.iter().enumerate().take(scans.len() - 1) {
        let prior = if k == 0 { MotionPrior::default() } else { true_motion_prior(&scans, k).expect("scan k exists") };
        let cloud = Cloud::from_scan(scan, config.range_min_m, config.range_max_m);
        let step = odometry.process(scan.stamp, &cloud, &prior).expect("registers");
        let truth = se2::compose(&se2::inverse(&start), pose);
        let error = se2::compose(&se2::inverse(&truth), &step.pose);
        if scan.stamp >= Stamp(2_000_000_000) {
            errors.push(error.theta.to_degrees());
        }
    }
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let worst = errors.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    assert!(errors.len() >= 35, "{} scans after 2 s", errors.len());
    assert!(mean.abs() < 0.3, "mean heading error {mean:.3}° over 2–6 s");
    assert!(worst < 1.5, "worst heading error {worst:.3}°");
}
