//! Per-scan accuracy of LiDAR odometry alone on a simulated figure eight: each scan registered
//! with the true motion since the previous scan as its prior and the true mean twist over its
//! revolution for the deskew (what perfect wheels would give), against the true pose. Prints the
//! heading error's mean and spread over the scans after the first two seconds, the same for the
//! position, and what the registration's covariance claimed (times the fusion's scale).
//!
//! ```sh
//! cargo run --release -p swarm-eval --example lidar_per_scan -- --seconds 40
//! cargo run --release -p swarm-eval --example lidar_per_scan -- --world sim/worlds/cluttered.toml
//! cargo run --release -p swarm-eval --example lidar_per_scan -- --range-sigma-m 0
//! ```

use anyhow::{Context, Result};
use clap::Parser;
use swarm_agent::fusion::timeline::FusionConfig;
use swarm_agent::lidar::{Cloud, LidarOdometry, LidarOdometryConfig};
use swarm_eval::true_motion_prior;
use swarm_protocols::{RobotId, Stamp};
use swarm_robot::se2;
use swarm_sim::engine::SimConfig;
use swarm_sim::script::{scans_with_truth, ScriptConfig, Trajectory};
use swarm_sim::world::World;

#[derive(Parser)]
#[command(about = "Per-scan accuracy of LiDAR odometry with a perfect wheel prior")]
struct Args {
    /// Sim seconds of the figure eight.
    #[arg(long, default_value_t = 40)]
    seconds: u64,
    /// World file; the default arena when omitted.
    #[arg(long)]
    world: Option<std::path::PathBuf>,
    /// Range noise of the simulated LiDAR, metres.
    #[arg(long)]
    range_sigma_m: Option<f64>,
    /// Peak speed, m/s.
    #[arg(long, default_value_t = 0.3)]
    max_speed_m_s: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let world = match &args.world {
        Some(path) => World::load(path).with_context(|| format!("loading {}", path.display()))?,
        None => World::default_arena()?,
    };
    let mut config = SimConfig::default();
    if let Some(sigma) = args.range_sigma_m {
        config.lidar.range_sigma_m = sigma;
    }
    let script = ScriptConfig { max_speed_m_s: args.max_speed_m_s, ..ScriptConfig::default() };
    let until = Stamp(args.seconds * 1_000_000_000);
    let scans = scans_with_truth(world, config, Trajectory::FigureEight, script, until, RobotId(1))?;
    anyhow::ensure!(scans.len() > 30, "only {} scans: run longer", scans.len());

    let lidar = LidarOdometryConfig::default();
    let scale = FusionConfig::default().lidar_covariance_scale;
    let mut odometry = LidarOdometry::new(lidar.clone());
    let start = scans[0].1;
    let (mut heading, mut position, mut claimed_heading, mut claimed_x) = (Vec::new(), Vec::new(), 0.0, 0.0);
    for k in 0..scans.len() - 1 {
        let (scan, pose) = &scans[k];
        let prior = true_motion_prior(&scans, k).context("scan k exists")?;
        let cloud = Cloud::from_scan(scan, lidar.range_min_m, lidar.range_max_m);
        let step = odometry.process(scan.stamp, &cloud, &prior)?;
        let error = se2::compose(&se2::inverse(&se2::compose(&se2::inverse(&start), pose)), &step.pose);
        if scan.stamp >= Stamp(2_000_000_000) {
            heading.push(error.theta.to_degrees());
            position.push(error.x.hypot(error.y) * 1e3);
            claimed_heading += (step.covariance[(2, 2)] * scale).sqrt().to_degrees();
            claimed_x += (step.covariance[(0, 0)] * scale).sqrt() * 1e3;
        }
    }
    let n = heading.len() as f64;
    let mean = heading.iter().sum::<f64>() / n;
    let std = (heading.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
    let rms_position = (position.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    println!(
        "{}",
        serde_json::json!({
            "scans": heading.len(),
            "heading_error_mean_deg": mean,
            "heading_error_std_deg": std,
            "position_error_rms_mm": rms_position,
            "claimed_heading_sigma_deg": claimed_heading / n,
            "claimed_x_sigma_mm": claimed_x / n,
        })
    );
    Ok(())
}
