//! `swarm-eval carmen`: LiDAR odometry over a CARMEN log.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::json;
use swarm_agent::lidar::LidarOdometryConfig;
use swarm_eval::carmen::{consecutive_errors, run_with_progress, split};
use swarm_eval::median;
use swarm_sim::logs::carmen::parse_entries;
use swarm_sim::logs::relations::parse_relations;
use swarm_sim::metrics::{relation_errors, summarize_relations, Trajectory};

/// Options of `carmen`.
#[derive(Debug, clap::Args)]
pub struct CarmenArgs {
    /// The log (`.gz` is decompressed).
    #[arg(long)]
    log: PathBuf,
    /// Relations in the format of Kümmerle et al. 2009 (`t1 t2 x y z roll pitch yaw`): prints
    /// their metric, over all relations and over those less than 1 s apart.
    #[arg(long)]
    relations: Option<PathBuf>,
    /// Where to write the estimate, one `t x y theta` line per scan.
    #[arg(long)]
    traj_out: PathBuf,
    /// Map cell size, metres.
    #[arg(long, default_value_t = 0.1)]
    voxel_m: f64,
    /// Returns at or beyond this range are dropped, metres.
    #[arg(long, default_value_t = 30.0)]
    max_range_m: f64,
}

/// The LiDAR settings for a building-sized log with a 1° scanner.
fn config(args: &CarmenArgs) -> Result<LidarOdometryConfig> {
    if !(args.voxel_m > 0.0 && args.voxel_m.is_finite()) {
        bail!("--voxel-m must be a positive number of metres, got {}", args.voxel_m);
    }
    if !(args.max_range_m > 0.0 && args.max_range_m.is_finite()) {
        bail!("--max-range-m must be a positive number of metres, got {}", args.max_range_m);
    }
    let mut c = LidarOdometryConfig {
        range_max_m: args.max_range_m,
        map_radius_m: args.max_range_m,
        voxel_m: args.voxel_m,
        map_spacing_m: args.voxel_m * 0.5,
        source_spacing_m: args.voxel_m * 0.5,
        initial_threshold_m: 0.3,
        min_motion_m: 0.02,
        min_correspondence_m: args.voxel_m,
        max_correspondence_m: args.voxel_m * 3.0,
        min_kernel_m: 0.03,
        keyframe_distance_m: 0.3,
        keyframe_angle_rad: 10f64.to_radians(),
        ..LidarOdometryConfig::default()
    };
    c.normals.radius_m = 0.5;
    c.normals.half_window = 3;
    c.normals.max_flatness = 0.1;
    Ok(c)
}

/// Reads a file, gunzipping `.gz`.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    if path.extension().is_some_and(|e| e == "gz") {
        let mut text = String::new();
        flate2::read::MultiGzDecoder::new(&bytes[..])
            .read_to_string(&mut text)
            .with_context(|| format!("{} is not gzip text", path.display()))?;
        Ok(text)
    } else {
        String::from_utf8(bytes).with_context(|| format!("{} is not UTF-8 text", path.display()))
    }
}

/// Mean/std of consecutive-scan errors as JSON.
fn summary(errors: &[(f64, f64)]) -> serde_json::Value {
    serde_json::to_value(summarize_relations(errors)).unwrap_or(serde_json::Value::Null)
}

pub fn run(args: CarmenArgs) -> Result<()> {
    let config = config(&args)?;
    let text = read_text(&args.log)?;
    let entries = parse_entries(&text).with_context(|| format!("{} is not a CARMEN log", args.log.display()))?;
    let streams = split(&entries);
    if streams.scans.is_empty() {
        bail!("{} holds no FLASER or ROBOTLASER1 line", args.log.display());
    }
    tracing::info!(
        scans = streams.scans.len(),
        odom_lines = streams.odom_lines,
        odom_echoes_dropped = streams.odom_echoes,
        odom_stale_dropped = streams.odom_stale,
        prior_from_scan_lines = streams.prior_from_scan_lines,
        "log read"
    );
    let bar = swarm_protocols::logging::progress(streams.scans.len() as u64, "scans registered");
    let result = run_with_progress(&streams, &config, &mut |done, _| bar.set_position(done as u64));
    bar.finish_and_clear();
    for (k, reason) in result.failures.iter().take(5) {
        tracing::warn!(scan = k, %reason, "scan not registered (wheel prior used)");
    }

    let mut text = String::with_capacity(result.estimate.len() * 48);
    for (scan, pose) in streams.scans.iter().zip(&result.estimate) {
        text.push_str(&format!("{:.6} {:.6} {:.6} {:.6}\n", scan.timestamp_s, pose.x, pose.y, pose.theta));
    }
    std::fs::write(&args.traj_out, text).with_context(|| format!("cannot write {}", args.traj_out.display()))?;

    let mut report = json!({
        "log": args.log.display().to_string(),
        "scans": streams.scans.len(),
        "failures": result.failures.len(),
        "stamps_backwards": result.stamps_backwards,
        "odom_lines": streams.odom_lines,
        "odom_echoes_dropped": streams.odom_echoes,
        "odom_stale_dropped": streams.odom_stale,
        "prior": if streams.prior_from_scan_lines { "scan-line odometry" } else { "ODOM lines" },
        "ms_per_scan_median": median(&result.ms_per_scan),
        "consecutive": {
            "lidar": summary(&consecutive_errors(&result.estimate, &streams.reference)),
            "wheel_odometry": summary(&consecutive_errors(&streams.wheel, &streams.reference)),
        },
        "settings": {"voxel_m": config.voxel_m, "max_range_m": config.range_max_m},
    });
    if let Some(path) = &args.relations {
        let relations = parse_relations(&read_text(path)?).with_context(|| format!("in {}", path.display()))?;
        let mut estimate = Trajectory::new();
        for (scan, pose) in streams.scans.iter().zip(&result.estimate) {
            estimate.push(scan.timestamp_s, *pose);
        }
        let all = relation_errors(&estimate, &relations);
        let short: Vec<_> = relations.iter().filter(|r| (r.t2_s - r.t1_s).abs() < 1.0).copied().collect();
        let under_1s = relation_errors(&estimate, &short);
        report["relations"] = json!({
            "given": relations.len(),
            "all": summary(&all),
            "under_1s": summary(&under_1s),
        });
    }
    println!("{report}");
    Ok(())
}
