//! `swarm-eval calibrate`: a robot's wheel radii and LiDAR mount from a recorded run and the
//! simulated overhead camera, written as the agent configuration's keys.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde_json::json;
use swarm_agent::calibration::{lidar_mount, wheel_radius_factors, Calibration, CalibrationConfig};
use swarm_eval::replay::{localizer_config, replay_calibrated, CameraModel};

use crate::odometry::run_robot;

/// Options of `calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// A `swarm-sim record` folder (the robot should drive and turn in view of the camera).
    #[arg(long)]
    pub run: PathBuf,
    /// The robot (default: the one the run drove).
    #[arg(long)]
    pub robot: Option<u32>,
    /// Seed of the simulated camera's noise and drops.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Length of a calibration window, seconds.
    #[arg(long, default_value_t = CalibrationConfig::default().window_s)]
    pub window_s: f64,
    /// Calibrate on the recorded truth instead of the simulated camera (the method's own error,
    /// without the camera's noise).
    #[arg(long)]
    pub perfect_camera: bool,
    /// Where to write the keys (default: RUN/calibration.toml).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: CalibrateArgs) -> Result<()> {
    let robot = run_robot(&args.run, args.robot)?;
    let camera = if args.perfect_camera {
        CameraModel { sigma_xy_m: 0.0, sigma_theta_rad: 0.0, drop_probability: 0.0, ..CameraModel::default() }
    } else {
        CameraModel::default()
    };
    let replay = replay_calibrated(&args.run, robot, Some(&camera), args.seed, None, &mut |_, _| {})?;
    let config = localizer_config(None)?;
    if !(args.window_s > 0.05 && args.window_s < 60.0) {
        anyhow::bail!("--window-s must lie in (0.05, 60) seconds, got {}", args.window_s);
    }
    let settings = CalibrationConfig { window_s: args.window_s, ..CalibrationConfig::default() };
    let (factors, wheel_rms, wheel_windows) =
        wheel_radius_factors(&config.drive, &replay.fixes, &replay.wheel_intervals, &settings)?;
    let (mount, mount_rms, mount_windows) =
        lidar_mount(&replay.fixes, &replay.fused_lidar_poses(), &config.lidar.base_from_laser, &settings)?;
    let calibration = Calibration {
        radius_factors: factors,
        base_from_laser: mount,
        wheel_windows,
        wheel_residual_rad: wheel_rms,
        mount_windows,
        mount_residual_m: mount_rms,
    };
    let out = args.out.clone().unwrap_or_else(|| args.run.join("calibration.toml"));
    let header = format!(
        "swarm-eval calibrate --run {}: robot {}, {} fixes, {wheel_windows} wheel windows, {mount_windows} mount windows",
        args.run.display(),
        robot.0,
        replay.fixes.len()
    );
    std::fs::write(&out, calibration.to_toml(&header)).with_context(|| format!("cannot write {}", out.display()))?;
    let truth = std::fs::read_to_string(args.run.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .map(|meta| meta["true_build"].clone());
    let mut report = json!({
        "run": args.run.display().to_string(),
        "robot": robot.0,
        "out": out.display().to_string(),
        "wheel_radius_factors": calibration.radius_factors,
        "wheel_windows": wheel_windows,
        "wheel_residual_rad": wheel_rms,
        "base_from_laser": [mount.x, mount.y, mount.theta],
        "mount_windows": mount_windows,
        "mount_residual_m": mount_rms,
    });
    if let Some(truth) = truth.filter(|t| !t["wheel_radius_factors"].is_null()) {
        let true_factors: Vec<f64> =
            truth["wheel_radius_factors"].as_array().into_iter().flatten().filter_map(|v| v.as_f64()).collect();
        let slip = truth["slip_mean_fraction"].as_f64().unwrap_or(0.0);
        // The rolling radius the wheels show is the drawn one less the tyre's mean slip.
        let errors: Vec<f64> = calibration
            .radius_factors
            .iter()
            .zip(&true_factors)
            .map(|(found, drawn)| 100.0 * (found / (drawn * (1.0 - slip)) - 1.0))
            .collect();
        let m = truth["base_from_laser"].as_array().map(|a| a.iter().filter_map(|v| v.as_f64()).collect::<Vec<_>>());
        report["truth"] = truth.clone();
        report["wheel_error_pct_of_effective"] = json!(errors);
        if let Some(m) = m.filter(|m| m.len() == 3) {
            report["mount_error"] = json!({
                "x_mm": (mount.x - m[0]) * 1e3,
                "y_mm": (mount.y - m[1]) * 1e3,
                "theta_deg": (mount.theta - m[2]).to_degrees(),
            });
        }
    }
    println!("{report}");
    Ok(())
}
