//! The lab tour without the camera on `datasheet`, its first two laps: the fused estimate is
//! no worse than LiDAR odometry alone. The anchor of the LiDAR's frame, when the filter
//! estimated it from the disagreements between wheels and LiDAR, took in the wheels' errors in
//! the turns and turned the whole estimate: the fused heading drifted about 0.2° a lap while
//! the LiDAR's stayed within a few hundredths, and the fused error reached tens of millimetres
//! at the far end of the lab. Only the camera observes the anchor now.
//!
//! The same run's covariance: the position's NEES lies near its two degrees of freedom once
//! the LiDAR's place-dependent error is carried in the LiDAR frame's uncertainty, and far above
//! them without it.

mod common;

use swarm_eval::replay::{nees, nees_every, replay, replay_configured, Replay};
use swarm_protocols::RobotId;
use swarm_sim::metrics::absolute_error;
use swarm_sim::script::Trajectory;

#[test]
fn without_the_camera_the_fused_tour_is_no_worse_than_the_lidar_alone() {
    let out = common::record_lab("lab-tour", 200.0, Trajectory::Tour, 1);
    let run = replay(&out, RobotId(1), None, 1).expect("replays");
    let fused = absolute_error(&run.fixed_lag, &run.truth).expect("samples");
    let lidar = absolute_error(&run.lidar_only, &run.truth).expect("samples");
    eprintln!(
        "fused: ATE {:.1} mm, max {:.1} mm, end heading {:.3}°; LiDAR alone: ATE {:.1} mm, end heading {:.3}°",
        fused.ate_rmse_m * 1e3,
        fused.max_error_m * 1e3,
        fused.final_heading_error_deg,
        lidar.ate_rmse_m * 1e3,
        lidar.final_heading_error_deg
    );
    // Measured (docs/ACCURACY.md): fused ATE 5.3 mm and end heading 0.025°, the LiDAR alone
    // 6.0 mm; with the anchor estimated the fused ATE was 29.5 mm and its heading 0.334°.
    assert!(fused.ate_rmse_m <= 1.5 * lidar.ate_rmse_m, "fused {fused:?}, LiDAR alone {lidar:?}");
    assert!(fused.ate_rmse_m <= 0.012, "{fused:?}");
    assert!(fused.final_heading_error_deg <= 0.06, "{fused:?}");

    let (position, heading) = mean_nees(&run);
    let without = replay_configured(
        &out,
        RobotId(1),
        None,
        1,
        None,
        &|config| config.fusion.process.lidar_systematic_sigma_m = 0.0,
        &mut |_, _| {},
    )
    .expect("replays");
    let (position_without, _) = mean_nees(&without);
    eprintln!("NEES once a second: position {position:.2} (without the place error {position_without:.2}), heading {heading:.2}");
    // Measured (docs/ACCURACY.md): position 1.28, 3.42 without the place error; heading 0.22
    // (conservative between scans: the wheels' claim grows faster than their error).
    assert!(position > 0.5 && position < 2.5, "position NEES {position}");
    assert!(position_without > 1.8 * position, "{position_without} against {position}");
    assert!(heading < 0.6, "heading NEES {heading}");
    let _ = std::fs::remove_dir_all(&out);
}

/// The ideal lab tour of seed 2 comes through a door at 337.7 s where a scan sees much that the
/// map has not: its first registration is right, but pairs too few points, and the searches
/// that follow each pair a few more at a place 37 mm and 2° off. Taken, that scan enters the
/// map and the map holds the error for the rest of the tour. A search's result that lands far
/// from the registration it would replace must fit clearly more of the scan.
#[test]
fn a_search_that_lands_far_away_must_fit_clearly_better() {
    let world_path = std::path::Path::new("../sim/worlds/lab.toml");
    let world = swarm_sim::world::World::load(world_path).expect("the lab world loads");
    let source = world_path.display().to_string();
    let out = common::record_on("ideal", "lab-tour-door", world, &source, 340.0, Trajectory::Tour, 2);
    let run = |far_sigmas: f64| {
        let run = replay_configured(
            &out,
            RobotId(1),
            None,
            1,
            None,
            &|config| config.lidar.search_far_sigmas = far_sigmas,
            &mut |_, _| {},
        )
        .expect("replays");
        let lidar = absolute_error(&run.lidar_only, &run.truth).expect("samples");
        let fused = absolute_error(&run.fixed_lag, &run.truth).expect("samples");
        (lidar, fused)
    };
    let ((lidar, fused), (lidar_any, fused_any)) = (run(3.0), run(f64::INFINITY));
    eprintln!(
        "past the door, with the rule: LiDAR alone {:.1} mm at the end, fused ATE {:.1} mm; taking any gain: {:.1} mm, {:.1} mm",
        lidar.final_error_m * 1e3,
        fused.ate_rmse_m * 1e3,
        lidar_any.final_error_m * 1e3,
        fused_any.ate_rmse_m * 1e3
    );
    // Measured (docs/ACCURACY.md): with the rule the LiDAR alone ends 4.2 mm off and the fused
    // ATE is 2.2 mm; taking any gain the LiDAR alone ends 46 mm off.
    assert!(lidar.final_error_m < 0.01 && fused.ate_rmse_m < 0.005, "{lidar:?} {fused:?}");
    assert!(lidar_any.final_error_m > 0.02, "the jump is no longer there to catch: {lidar_any:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// The mean NEES of the position (2 degrees of freedom) and of the heading (1), once a second.
fn mean_nees(run: &Replay) -> (f64, f64) {
    let samples = nees_every(&nees(run), 1.0);
    let n = samples.len().max(1) as f64;
    (samples.iter().map(|s| s.position).sum::<f64>() / n, samples.iter().map(|s| s.heading).sum::<f64>() / n)
}
