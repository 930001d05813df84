//! `overhead-cam eval`: the whole pipeline on rendered frames, one JSON line of figures.

use anyhow::Result;
use overhead_cam::detect::{DetectorConfig, FamilySpec};
use overhead_cam::eval::{evaluate_with_progress, EvalConfig};

/// Options of `eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Frames of robots at random poses.
    #[arg(long, default_value_t = 500)]
    frames: usize,
    /// The robots' marker family (tag36h11, aruco:DICT_6X6_250…).
    #[arg(long, default_value = "tag36h11")]
    family: String,
    /// Robots per frame.
    #[arg(long, default_value_t = 4)]
    robots: usize,
    /// Seed of poses, views and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// plane (ours), or a baseline to compare with: pnp (6-DoF PnP per marker, IPPE_SQUARE) or
    /// linear (the seed team's affine pixel-to-floor map from the anchors).
    #[arg(long, default_value = "plane")]
    method: overhead_cam::eval::EvalMethod,
    /// Fit the markers on the floor plane (shows what the height correction buys).
    #[arg(long)]
    ignore_height: bool,
    /// AprilTag quad decimation.
    #[arg(long, default_value_t = DetectorConfig::default().decimation)]
    decimation: f32,
    /// Library threads.
    #[arg(long, default_value_t = 1)]
    threads: u8,
    /// ArUco corner refinement: subpix, contour or apriltag.
    #[arg(long, default_value = "subpix")]
    aruco_refinement: overhead_cam::detect::ArucoRefinement,
    /// ArUco sub-pixel window half-size, pixels.
    #[arg(long, default_value_t = DetectorConfig::default().refine_window_px)]
    refine_window_px: i32,
    /// Measure the tracking service instead: robots circling smoothly at 30 frames/s, search
    /// windows around predicted markers, full-frame searches every so often.
    #[arg(long)]
    tracking: bool,
    /// The camera profile: ideal (the regression baseline), datasheet (a C920-class webcam) or
    /// harsh, or a profile file.
    #[arg(long, default_value = overhead_cam::profile::DEFAULT_PROFILE)]
    profile: overhead_cam::profile::ProfileArg,
    /// The robots' speed during the exposure, m/s (default: 0, still; with --tracking 0.4).
    #[arg(long)]
    speed_m_s: Option<f64>,
    /// Do not tell the pipeline the robots' velocities (as a track would), so a rolling
    /// shutter's shear is left in the fixes: shows what undoing it buys.
    #[arg(long)]
    velocity_unknown: bool,
    /// Print the JSON line only (the default prints it too, after a summary on stderr).
    #[arg(long)]
    json: bool,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let family: FamilySpec = args.family.parse()?;
    let mut config = EvalConfig::standard(family, args.frames, args.profile.0.clone());
    if let Some(speed) = args.speed_m_s {
        if !(speed.is_finite() && (0.0..=3.0).contains(&speed)) {
            anyhow::bail!("--speed-m-s {speed}: expected 0 to 3 m/s");
        }
    }
    config.speed_m_s = args.speed_m_s.unwrap_or(0.0);
    config.robots = args.robots;
    config.seed = args.seed;
    config.ignore_height = args.ignore_height;
    config.velocity_known = !args.velocity_unknown;
    config.method = args.method;
    config.detector.decimation = args.decimation;
    config.detector.threads = args.threads;
    config.detector.aruco_refinement = args.aruco_refinement;
    config.detector.refine_window_px = args.refine_window_px;
    if args.tracking {
        let report = overhead_cam::eval::evaluate_tracking(
            &config,
            overhead_cam::tracker::TrackerConfig::default(),
            args.speed_m_s.unwrap_or(0.4),
        )?;
        if !args.json {
            eprintln!(
                "{} tracking: {:.2} ms per frame median, {:.2} p99, sustained {:.0} frames/s; {} of {} poses; {} full searches",
                report.family, report.ms_per_frame_median, report.ms_per_frame_p99, report.sustained_fps, report.detected, report.expected, report.full_searches
            );
        }
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    let bar = swarm_protocols::logging::progress(config.frames as u64, "frames evaluated");
    let report = evaluate_with_progress(&config, &mut |done, _| bar.set_position(done as u64))?;
    bar.finish_and_clear();
    if !args.json {
        eprintln!(
            "{} ({:?}, {} profile, {} m/s): position median {:.2} mm, p99 {:.2} mm; heading median {:.3}°; {} of {} markers, {} misread; NEES {:.2} (95 % bounds {:.2}-{:.2}); {} frames corrupt, {} undecodable; {:.1} ms per frame",
            report.family,
            args.method,
            report.profile,
            report.speed_m_s,
            report.position_err_mm_median,
            report.position_err_mm_p99,
            report.heading_err_deg_median,
            report.detected,
            report.expected,
            report.misread,
            report.nees_mean,
            report.nees_bounds[0],
            report.nees_bounds[1],
            report.frames_corrupt,
            report.frames_undecodable,
            report.ms_per_frame_median
        );
    }
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
