//! The calibration on a recorded `datasheet` run: a robot drives a figure eight for 180 s in
//! view of the simulated camera; its wheel factors come out near its drawn build less the
//! profile's mean slip, its LiDAR mount near the drawn one, and the calibrated localizer keeps
//! the figure eight's drift without the camera where the campaign measured it.

mod common;

use swarm_agent::calibration::{lidar_mount, wheel_radius_factors, Calibration, CalibrationConfig};
use swarm_eval::replay::{localizer_config, replay_calibrated, CameraModel};
use swarm_protocols::RobotId;
use swarm_sim::metrics::relative_error;
use swarm_sim::script::Trajectory;
use swarm_sim::world::World;

#[test]
fn a_calibration_from_the_camera_finds_the_build() {
    let world = World::default_arena().expect("valid");
    let out = common::record_in("calibration-run", world, "<default arena>", 180.0, Trajectory::FigureEight, 1);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).expect("run.json")).expect("JSON");
    let drawn: Vec<f64> = meta["true_build"]["wheel_radius_factors"]
        .as_array()
        .expect("a datasheet run has its build")
        .iter()
        .filter_map(|v| v.as_f64())
        .collect();
    let mount: Vec<f64> =
        meta["true_build"]["base_from_laser"].as_array().expect("mount").iter().filter_map(|v| v.as_f64()).collect();
    let slip = meta["true_build"]["slip_mean_fraction"].as_f64().expect("slip");

    let robot = RobotId(1);
    let camera = CameraModel::default();
    let replay = replay_calibrated(&out, robot, Some(&camera), 1, None, &mut |_, _| {}).expect("replays");
    let config = localizer_config(None).expect("geometry");
    let settings = CalibrationConfig::default();
    let (factors, _, windows) =
        wheel_radius_factors(&config.drive, &replay.fixes, &replay.wheel_intervals, &settings).expect("wheels");
    let (found, _, _) =
        lidar_mount(&replay.fixes, &replay.fused_lidar_poses(), &config.lidar.base_from_laser, &settings)
            .expect("mount");
    let wheel_errors: Vec<f64> =
        factors.iter().zip(&drawn).map(|(f, d)| 100.0 * (f / (d * (1.0 - slip)) - 1.0)).collect();
    let mount_error = ((found.x - mount[0]) * 1e3, (found.y - mount[1]) * 1e3, (found.theta - mount[2]).to_degrees());
    eprintln!("{windows} windows; wheel factors {wheel_errors:.2?} % from the effective radius; mount off by {mount_error:.2?} (mm, mm, °)");
    // The creep against the free rollers' drag makes the effective radius up to 3 % short of
    // the drawn radius less the mean slip (docs/ACCURACY.md); the mount within about twice the
    // five 180 s runs' worst of 1.9 mm and 0.18°.
    assert!(wheel_errors.iter().all(|e| (-4.5..0.5).contains(e)), "{wheel_errors:?}");
    assert!(mount_error.0.abs() < 4.0 && mount_error.1.abs() < 4.0 && mount_error.2.abs() < 0.4, "{mount_error:?}");

    // Without the camera, the calibrated localizer holds this run's measured drift (0.047 % and
    // 0.43°/10 m) within two and a half times.
    let calibration = Calibration {
        radius_factors: factors,
        base_from_laser: found,
        wheel_windows: windows,
        wheel_residual_rad: 0.0,
        mount_windows: 0,
        mount_residual_m: 0.0,
    };
    let rpe = |c: Option<&Calibration>| {
        let run = replay_calibrated(&out, robot, None, 1, c, &mut |_, _| {}).expect("replays");
        relative_error(&run.fixed_lag, &run.truth, 10.0, 0.05).expect("windows")
    };
    let calibrated = rpe(Some(&calibration));
    eprintln!(
        "RPE without the camera, calibrated: {:.3} % {:.2}°/10 m",
        calibrated.mean_pct, calibrated.mean_deg_per_10m
    );
    assert!(calibrated.mean_pct < 0.12 && calibrated.mean_deg_per_10m < 1.1, "{calibrated:?}");
}
