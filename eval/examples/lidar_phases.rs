//! Where the LiDAR odometry's time per scan goes: the scans of the criterion bench
//! (`benches/lidar_odometry.rs`: default arena, robot 1's figure eight at 0.3 m/s, map built from
//! the first second, true wheel prior and deskew twist), each phase of the pipeline timed alone
//! over every scan, repeated, and the whole path (the cloud from the scan message, then `process`)
//! for comparison, both on a copy of the odometry made before each scan and on one odometry that
//! lives through the scans in order (as the agent's does). Also prints what drives the
//! cost: points registered, ICP steps, correspondences and the share of scans that are keyframes.
//!
//! ```sh
//! cargo run --release -p swarm-eval --example lidar_phases -- --repeat 20
//! ```

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use swarm_agent::lidar::cell_means::CellMeans;
use swarm_agent::lidar::icp::register;
use swarm_agent::lidar::normals::normal_at;
use swarm_agent::lidar::odometry::MotionPrior;
use swarm_agent::lidar::{Cloud, LidarOdometry, LidarOdometryConfig};
use swarm_eval::true_motion_prior;
use swarm_protocols::{RobotId, Scan, Stamp};
use swarm_robot::se2;
use swarm_sim::engine::SimConfig;
use swarm_sim::script::{scans_with_truth, ScriptConfig, Trajectory};
use swarm_sim::world::World;

#[derive(Parser)]
#[command(about = "Time per phase of the LiDAR odometry on the bench's scans")]
struct Args {
    /// Passes over the scans for each phase.
    #[arg(long, default_value_t = 10)]
    repeat: usize,
    /// Sim seconds of the figure eight (the first one builds the map).
    #[arg(long, default_value_t = 12)]
    seconds: u64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let world = World::default_arena()?;
    let script = ScriptConfig { max_speed_m_s: 0.3, ..ScriptConfig::default() };
    let until = Stamp(args.seconds * 1_000_000_000);
    let scans = scans_with_truth(world, SimConfig::default(), Trajectory::FigureEight, script, until, RobotId(1))?;
    anyhow::ensure!(scans.len() > 12, "only {} scans: run longer", scans.len());
    let config = LidarOdometryConfig::default();
    let clouds: Vec<Cloud> =
        scans.iter().map(|(scan, _)| Cloud::from_scan(scan, config.range_min_m, config.range_max_m)).collect();

    // Each scan from 10 on, with the odometry as it stood before it and what it made of it.
    let mut odometry = LidarOdometry::new(config.clone());
    let mut cases = Vec::new();
    for (k, (scan, _)) in scans.iter().enumerate().take(scans.len() - 1) {
        let prior = true_motion_prior(&scans, k).context("scan k exists")?;
        let before = (k >= 10).then(|| odometry.clone());
        let step = odometry.process(scan.stamp, &clouds[k], &prior)?;
        if let Some(before) = before {
            cases.push((k, before, prior, step));
        }
    }
    let n = cases.len() as f64;
    let timed = |f: &mut dyn FnMut()| -> f64 {
        let start = Instant::now();
        for _ in 0..args.repeat {
            f();
        }
        start.elapsed().as_secs_f64() * 1e6 / (n * args.repeat as f64)
    };

    let mut sink = 0usize;
    // The whole path of one scan (the cloud from the message, then `process`), timed.
    let mut path = |state: &mut LidarOdometry, scan: &Scan, prior: &MotionPrior| -> Result<Duration> {
        let start = Instant::now();
        let cloud = Cloud::from_scan(scan, config.range_min_m, config.range_max_m);
        sink += state.process(scan.stamp, &cloud, prior)?.iterations;
        drop(cloud);
        Ok(start.elapsed())
    };
    let per_scan = |total: Duration| total.as_secs_f64() * 1e6 / (n * args.repeat as f64);
    let mut whole = Duration::ZERO;
    for _ in 0..args.repeat {
        for (k, before, prior, _) in &cases {
            whole += path(&mut before.clone(), &scans[*k].0, prior)?;
        }
    }
    // The same path on one odometry that lives from scan to scan, as the agent's does (no copy
    // of its state before each scan): its map, scratch grids and allocations stay warm.
    let mut sequential = Duration::ZERO;
    for _ in 0..args.repeat {
        let mut live = LidarOdometry::new(config.clone());
        for (k, (scan, _)) in scans.iter().enumerate().take(scans.len() - 1) {
            let prior = true_motion_prior(&scans, k).context("scan k exists")?;
            let took = path(&mut live, scan, &prior)?;
            if k >= 10 {
                sequential += took;
            }
        }
    }
    let (whole, sequential) = (per_scan(whole), per_scan(sequential));
    let cloud = timed(&mut || {
        for (k, _, _, _) in &cases {
            sink += Cloud::from_scan(&scans[*k].0, config.range_min_m, config.range_max_m).len();
        }
    });
    let deskew = timed(&mut || {
        for (k, _, prior, _) in &cases {
            let twist = prior.twist.unwrap_or_default();
            sink += clouds[*k].deskewed(&config.base_from_laser, &twist).len();
        }
    });
    let deskewed: Vec<Vec<[f64; 2]>> = cases
        .iter()
        .map(|(k, _, prior, _)| clouds[*k].deskewed(&config.base_from_laser, &prior.twist.unwrap_or_default()))
        .collect();
    let mut scratch = CellMeans::default();
    let source_means = timed(&mut || {
        for d in &deskewed {
            sink += scratch.means(d, config.source_spacing_m).len();
        }
    });
    let sources: Vec<Vec<[f64; 2]>> = deskewed.iter().map(|d| scratch.means(d, config.source_spacing_m)).collect();
    // The robust kernel's scale as `process` derives it from the same threshold (exact unless the
    // correspondence distance was capped).
    let kernel = |step: &swarm_agent::lidar::LidarStep| (step.max_correspondence_m / 9.0).max(config.min_kernel_m);
    let registration = timed(&mut || {
        for ((_, before, prior, step), source) in cases.iter().zip(&sources) {
            let (last, motion) = (before.pose().unwrap_or_default(), prior.motion.unwrap_or_default());
            let guess = se2::compose(&last, &motion);
            let result = register(source, before.map(), &guess, step.max_correspondence_m, kernel(step), &config.icp)
                .map(|r| r.iterations);
            sink += result.unwrap_or(0);
        }
    });
    let keyframes: Vec<&Vec<[f64; 2]>> = cases
        .iter()
        .zip(&deskewed)
        .filter(|((_, _, _, step), _)| step.starts_keyframe.is_some())
        .map(|(_, d)| d)
        .collect();
    let per_keyframe = |f: &mut dyn FnMut(&[[f64; 2]])| {
        timed(&mut || {
            for d in &keyframes {
                f(d);
            }
        })
    };
    let map_means = per_keyframe(&mut |d| sink += scratch.counted(d, config.map_spacing_m).len());
    let normals = per_keyframe(&mut |d| {
        let means = scratch.means(d, config.map_spacing_m);
        sink += (0..means.len()).filter(|&i| normal_at(&means, i, &config.normals).is_some()).count();
    }) - map_means;
    let mean =
        |f: &dyn Fn(&swarm_agent::lidar::LidarStep) -> f64| cases.iter().map(|(_, _, _, s)| f(s)).sum::<f64>() / n;
    println!(
        "{}",
        serde_json::json!({
            "scans": cases.len(),
            "us_per_scan": {
                "cloud_and_process": whole,
                "cloud_and_process_live_state": sequential,
                "cloud": cloud,
                "deskew": deskew,
                "source_means": source_means,
                "registration": registration,
                "keyframe_map_means": map_means,
                "keyframe_normals": normals,
                "rest_of_process": whole - cloud - deskew - source_means - registration - map_means - normals,
            },
            "raw_points": clouds.iter().map(Cloud::len).sum::<usize>() as f64 / clouds.len() as f64,
            "source_points": mean(&|s| s.points as f64),
            "correspondences": mean(&|s| s.correspondences as f64),
            "icp_steps": mean(&|s| s.iterations as f64),
            "keyframe_share": keyframes.len() as f64 / n,
            "checksum": sink,
        })
    );
    Ok(())
}
