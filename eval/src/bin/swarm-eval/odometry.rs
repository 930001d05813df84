//! `swarm-eval odometry`: a recorded run through the agent's localizer.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use serde_json::json;
use swarm_agent::calibration::Calibration;
use swarm_eval::median;
use swarm_eval::replay::{mean_chi_square_bounds, nees, nees_every, replay_calibrated, CameraModel, Nees};
use swarm_protocols::RobotId;
use swarm_sim::metrics::{absolute_error, relative_error, Trajectory};

/// Options of `odometry`.
#[derive(Debug, clap::Args)]
pub struct OdometryArgs {
    /// A `swarm-sim record` folder.
    #[arg(long)]
    run: PathBuf,
    /// Fuse overhead fixes simulated from the recorded truth (σ 2 mm and 0.2°, 30 Hz, 80 ms
    /// latency, 2 % dropped).
    #[arg(long)]
    ground_truth: bool,
    /// With --ground-truth: deliver no fix from START seconds for DURATION seconds
    /// (`START:DURATION`).
    #[arg(long, value_name = "START:DURATION")]
    withhold: Option<String>,
    /// The robot to evaluate (default: the one the run drove).
    #[arg(long)]
    robot: Option<u32>,
    /// Seed of the simulated camera's noise and drops.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The robot's calibration (`swarm-eval calibrate`'s keys, or an agent configuration
    /// holding them): its wheel radii and LiDAR mount replace the nominal ones.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// The spacing of sigma.tsv's rows, seconds (0: every estimate, 50 a second).
    #[arg(long, default_value_t = 1.0)]
    sigma_every: f64,
}

fn parse_withhold(text: &str) -> Result<(f64, f64)> {
    let (a, b) = text.split_once(':').with_context(|| format!("--withhold takes START:DURATION, got {text:?}"))?;
    let (start, duration): (f64, f64) = (a.trim().parse()?, b.trim().parse()?);
    if !(start >= 0.0 && duration > 0.0 && start.is_finite() && duration.is_finite()) {
        bail!("--withhold needs START ≥ 0 and DURATION > 0 seconds, got {text:?}");
    }
    Ok((start, duration))
}

/// The robot to evaluate: `robot`, else the one the run in `run` drove.
pub fn run_robot(run: &std::path::Path, robot: Option<u32>) -> Result<RobotId> {
    if let Some(id) = robot {
        return Ok(RobotId(id));
    }
    let path = run.join("run.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let meta: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let id = meta["robot"].as_u64().with_context(|| format!("{} names no robot; pass --robot", path.display()))?;
    Ok(RobotId(u32::try_from(id).context("robot id out of range")?))
}

/// Every `every_s` seconds: the estimate's error against the truth and its claimed σ, along and
/// across the robot's heading (a corridor constrains only across it), and the NEES.
fn sigma_table(result: &swarm_eval::replay::Replay, nees: &[Nees], every_s: f64) -> String {
    let nees: std::collections::BTreeMap<u64, &Nees> = nees.iter().map(|n| ((n.t_s * 1e3).round() as u64, n)).collect();
    let mut out = String::from(
        "t_s\tx_m\ty_m\terror_along_m\terror_across_m\terror_deg\tsigma_along_m\tsigma_across_m\tsigma_deg\t\
         nees\tnees_position\tnees_heading\n",
    );
    let mut last = f64::NEG_INFINITY;
    for ((t, p), c) in result.fixed_lag.samples().iter().zip(&result.fixed_lag_covariances) {
        if *t - last < every_s {
            continue;
        }
        let Some(q) = result.truth.pose_at(*t) else { continue };
        last = *t;
        let (s, co) = q.theta.sin_cos();
        let (ex, ey) = (p.x - q.x, p.y - q.y);
        let along = |a: f64, b: f64| co * a + s * b;
        let across = |a: f64, b: f64| -s * a + co * b;
        let var_along = co * co * c[(0, 0)] + 2.0 * s * co * c[(0, 1)] + s * s * c[(1, 1)];
        let var_across = s * s * c[(0, 0)] - 2.0 * s * co * c[(0, 1)] + co * co * c[(1, 1)];
        let n = nees.get(&((t * 1e3).round() as u64));
        let part = |f: fn(&Nees) -> f64| n.map_or(f64::NAN, |n| f(n));
        out.push_str(&format!(
            "{t:.2}\t{:.4}\t{:.4}\t{:.5}\t{:.5}\t{:.4}\t{:.5}\t{:.5}\t{:.4}\t{:.3}\t{:.3}\t{:.3}\n",
            q.x,
            q.y,
            along(ex, ey),
            across(ex, ey),
            swarm_robot::se2::wrap_angle(p.theta - q.theta).to_degrees(),
            var_along.max(0.0).sqrt(),
            var_across.max(0.0).sqrt(),
            c[(2, 2)].max(0.0).sqrt().to_degrees(),
            part(|n| n.pose),
            part(|n| n.position),
            part(|n| n.heading),
        ));
    }
    out
}

/// Per scan: what LiDAR odometry registered (points, correspondences, iterations, the motion,
/// the claimed σ) and whether the filter took it, refused it or took it with a prior widened.
fn scan_table(result: &swarm_eval::replay::Replay) -> String {
    let mut out = String::from(
        "t_s\tfused\tgated\twidened\tpoints\tcorrespondences\titerations\tdegenerate\tkeyframe\t\
         motion_x_m\tmotion_y_m\tmotion_deg\tsigma_x_m\tsigma_y_m\tsigma_deg\n",
    );
    for r in &result.scans {
        let (m, c) = (&r.step.motion, &r.step.covariance);
        out.push_str(&format!(
            "{:.3}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:.5}\t{:.5}\t{:.4}\t{:.5}\t{:.5}\t{:.4}\n",
            r.step.stamp.as_secs_f64(),
            u8::from(r.fused),
            u8::from(r.gated),
            u8::from(r.widened),
            r.step.points,
            r.step.correspondences,
            r.step.iterations,
            r.step.degenerate_directions,
            r.step.keyframe_id,
            m.x,
            m.y,
            m.theta.to_degrees(),
            c[(0, 0)].max(0.0).sqrt(),
            c[(1, 1)].max(0.0).sqrt(),
            c[(2, 2)].max(0.0).sqrt().to_degrees(),
        ));
    }
    out
}

pub fn run(args: OdometryArgs) -> Result<()> {
    let robot = run_robot(&args.run, args.robot)?;
    let calibration = match &args.calibration {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
            let c = Calibration::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            Some(c)
        }
        None => None,
    };
    if !(args.sigma_every.is_finite() && args.sigma_every >= 0.0) {
        bail!("--sigma-every needs a spacing of at least 0 seconds, got {}", args.sigma_every);
    }
    let withheld = args.withhold.as_deref().map(parse_withhold).transpose()?;
    if withheld.is_some() && !args.ground_truth {
        bail!("--withhold only makes sense with --ground-truth");
    }
    let camera = args.ground_truth.then_some(CameraModel { withheld, ..CameraModel::default() });
    let bar = swarm_protocols::logging::progress(0, "inputs replayed");
    let result =
        replay_calibrated(&args.run, robot, camera.as_ref(), args.seed, calibration.as_ref(), &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })?;
    bar.finish_and_clear();
    let out = args.run.join("estimate.traj");
    std::fs::write(&out, result.fixed_lag.to_text()).with_context(|| format!("cannot write {}", out.display()))?;

    for (name, trajectory) in [
        ("lidar-only.traj", &result.lidar_only),
        ("wheel-only.traj", &result.wheel_only),
        ("truth.traj", &result.truth),
    ] {
        let path = args.run.join(name);
        std::fs::write(&path, trajectory.to_text()).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let sigma_path = args.run.join("sigma.tsv");
    let nees = nees(&result);
    std::fs::write(&sigma_path, sigma_table(&result, &nees, args.sigma_every))
        .with_context(|| format!("cannot write {}", sigma_path.display()))?;
    let scans_path = args.run.join("scans.tsv");
    std::fs::write(&scans_path, scan_table(&result))
        .with_context(|| format!("cannot write {}", scans_path.display()))?;
    let absolute = absolute_error(&result.fixed_lag, &result.truth);
    let relative = relative_error(&result.fixed_lag, &result.truth, 10.0, 0.05);
    let online_absolute = absolute_error(&result.estimate, &result.truth);
    let online_relative = relative_error(&result.estimate, &result.truth, 10.0, 0.05);
    let mut report = json!({
        "run": args.run.display().to_string(),
        "robot": robot.0,
        "ground_truth": args.ground_truth,
        "calibration": args.calibration.as_ref().map(|p| p.display().to_string()),
        "rpe_10s_pct": relative.map(|r| r.mean_pct),
        "rpe_deg_per_10m": relative.map(|r| r.mean_deg_per_10m),
        "rpe_10s_max_pct": relative.map(|r| r.max_pct),
        "rpe_max_deg_per_10m": relative.map(|r| r.max_deg_per_10m),
        "rpe_windows": relative.map(|r| r.windows),
        "ate_rmse_m": absolute.map(|a| a.ate_rmse_m),
        "max_error_m": absolute.map(|a| a.max_error_m),
        "final_error_m": absolute.map(|a| a.final_error_m),
        "final_heading_error_deg": absolute.map(|a| a.final_heading_error_deg),
        "ms_per_scan_median": median(&result.ms_per_scan),
        "online": {
            "rpe_10s_pct": online_relative.map(|r| r.mean_pct),
            "rpe_deg_per_10m": online_relative.map(|r| r.mean_deg_per_10m),
            "ate_rmse_m": online_absolute.map(|a| a.ate_rmse_m),
            "max_error_m": online_absolute.map(|a| a.max_error_m),
        },
        "scans": result.ms_per_scan.len(),
        "lidar_failures": result.lidar_failures,
        "wheel_failures": result.wheel_failures,
        "fixes_delivered": result.fixes_delivered,
        "accepted": result.accepted,
        "rejections": result.rejections,
        "estimate": out.display().to_string(),
        "diagnostic": {
            "wheel_only": relative_error(&result.wheel_only, &result.truth, 10.0, 0.05),
            "lidar_only": relative_error(&result.lidar_only, &result.truth, 10.0, 0.05),
            "fused_at_scans": relative_error(&result.fused_at_scans, &result.truth, 10.0, 0.05),
            "wheel_only_final_error_m": absolute_error(&result.wheel_only, &result.truth).map(|a| a.final_error_m),
            "lidar_only_final_error_m": absolute_error(&result.lidar_only, &result.truth).map(|a| a.final_error_m),
        },
    });
    if let Some((start, duration)) = withheld {
        let in_gap = |t: f64| t >= start && t < start + duration;
        let mut gap = Trajectory::new();
        for (t, p) in result.fixed_lag.samples().iter().filter(|(t, _)| in_gap(*t)) {
            gap.push(*t, *p);
        }
        let gap_error = absolute_error(&gap, &result.truth);
        // NEES once per second of the gap.
        let in_gap_nees: Vec<Nees> = nees.iter().filter(|n| in_gap(n.t_s)).copied().collect();
        let per_second: Vec<f64> = nees_every(&in_gap_nees, 1.0).iter().map(|n| n.pose).collect();
        let mean = per_second.iter().sum::<f64>() / per_second.len().max(1) as f64;
        let (low, high) = mean_chi_square_bounds(3, per_second.len().max(1));
        report["withheld"] = json!({
            "start_s": start,
            "duration_s": duration,
            "max_error_m": gap_error.map(|a| a.max_error_m),
            "final_error_m": gap_error.map(|a| a.final_error_m),
            "nees_mean": mean,
            "nees_samples": per_second.len(),
            "nees_95_bounds": [low, high],
            "nees_within_bounds": mean >= low && mean <= high,
        });
    }
    println!("{report}");
    Ok(())
}
