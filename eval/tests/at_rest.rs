//! A robot standing in the lab on `datasheet`, no camera: the estimate stays where the wheels
//! hold it. The LiDAR's registrations against its founding scan all share that scan's error
//! (1.5-2.5 mm on this seed), and a filter whose pose walked with time while the wheels stood
//! still followed them there within the first seconds and stayed.

mod common;

use swarm_eval::replay::replay;
use swarm_protocols::RobotId;
use swarm_sim::metrics::absolute_error;
use swarm_sim::script::Trajectory;

#[test]
fn a_robot_standing_in_the_lab_stays_where_its_wheels_hold_it() {
    let out = common::record_lab("lab-at-rest", 60.0, Trajectory::Stationary, 3);
    let run = replay(&out, RobotId(1), None, 1).expect("replays");
    let fused = absolute_error(&run.fixed_lag, &run.truth).expect("samples");
    let lidar = absolute_error(&run.lidar_only, &run.truth).expect("samples");
    eprintln!(
        "fused: max {:.2} mm, end {:.2} mm, end heading {:.3}°; LiDAR alone: end {:.2} mm",
        fused.max_error_m * 1e3,
        fused.final_error_m * 1e3,
        fused.final_heading_error_deg,
        lidar.final_error_m * 1e3,
    );
    // Measured (docs/ACCURACY.md, fifth measurement): fused max 0.18 mm, end 0.12 mm and
    // 0.014°, the LiDAR alone 2.13 mm; with a pose that walks while the wheels stand, the
    // fused max was 2.42 mm.
    assert!(lidar.final_error_m > 0.001, "the LiDAR alone is this case's trap: {lidar:?}");
    assert!(fused.max_error_m <= 0.0005, "{fused:?}");
    assert!(fused.final_heading_error_deg.abs() <= 0.03, "{fused:?}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_robot_standing_with_a_wheel_in_the_blind_zone_stays_where_its_other_wheels_hold_it() {
    // Seed 4's robot 1 stands with a wheel parked in the AX-12W's blind zone: that wheel's
    // position reads anything and its bridged angle wanders, and a standing test that needed
    // every wheel still never held the pose.
    let out = common::record_lab("lab-at-rest-parked", 60.0, Trajectory::Stationary, 4);
    let run = replay(&out, RobotId(1), None, 1).expect("replays");
    let fused = absolute_error(&run.fixed_lag, &run.truth).expect("samples");
    eprintln!(
        "fused: max {:.2} mm, end {:.2} mm, end heading {:.3}°",
        fused.max_error_m * 1e3,
        fused.final_error_m * 1e3,
        fused.final_heading_error_deg
    );
    // Measured (docs/ACCURACY.md, fifth measurement): max 0.17 mm, end 0.05 mm and 0.026°;
    // with every wheel required to be still, max 1.49 mm.
    assert!(fused.max_error_m <= 0.0005, "{fused:?}");
    assert!(fused.final_heading_error_deg.abs() <= 0.06, "{fused:?}");
    let _ = std::fs::remove_dir_all(&out);
}
