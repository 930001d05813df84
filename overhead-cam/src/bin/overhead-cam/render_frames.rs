//! `overhead-cam render-frames`: frames of the simulated camera of a config, the robots circling
//! in the arena, written as a folder of PNG files or a video, with their true poses, for the
//! folder and video sources (and for trying a set-up without a camera).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::videoio;
use overhead_cam::detect::{FamilySpec, MarkerDetector};
use overhead_cam::eval::circling_pose;
use overhead_cam::rig::{ArenaSpec, MarkerPrinter};
use overhead_cam::sim_camera::SimCamera;

use crate::config::ServiceFile;

/// Options of `render-frames`.
#[derive(Debug, clap::Args)]
pub struct RenderFramesArgs {
    /// The service configuration: its [sim] camera, anchors and robots.
    #[arg(long)]
    config: PathBuf,
    /// Folder for frame-NNNNN.png and truth.jsonl (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Frames to render, at the config's rate_hz.
    #[arg(long, default_value_t = 90)]
    frames: usize,
    /// Also write the frames as an MJPG video, OUT/frames.avi.
    #[arg(long)]
    video: bool,
    /// The robots' speed on their circles, m/s.
    #[arg(long, default_value_t = 0.3)]
    speed_m_s: f64,
}

pub fn run(args: &RenderFramesArgs) -> Result<()> {
    if !(args.speed_m_s.is_finite() && args.speed_m_s >= 0.0) {
        bail!("--speed-m-s must be a speed, got {}", args.speed_m_s);
    }
    let file = ServiceFile::load(&args.config)?;
    let family: FamilySpec = file.family.parse()?;
    let detector = MarkerDetector::new(&family, &file.detector)?;
    let rig = file.sim.camera;
    let arena =
        ArenaSpec { bounds: file.sim.arena, anchors: file.anchors.clone(), robot_radius_m: file.sim.robot_radius_m };
    let mut printer = MarkerPrinter::default();
    let static_scene = arena.scene(&detector, &mut printer, &[])?;
    let mut camera =
        SimCamera::new(rig.camera(), rig.map_from_camera(), &static_scene, file.sim.effects, file.sim.seed);
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut truth = std::io::BufWriter::new(std::fs::File::create(args.out.join("truth.jsonl"))?);
    let mut writer = if args.video {
        let path = args.out.join("frames.avi");
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?;
        let writer = videoio::VideoWriter::new(
            &path,
            fourcc,
            file.rate_hz,
            Size::new(rig.width as i32, rig.height as i32),
            false,
        )?;
        if !writer.is_opened()? {
            bail!("OpenCV cannot write {}", path.display());
        }
        Some(writer)
    } else {
        None
    };
    for index in 0..args.frames {
        let t = index as f64 / file.rate_hz;
        let placed: Vec<_> =
            file.robots.iter().enumerate().map(|(i, r)| (*r, circling_pose(i, t, args.speed_m_s))).collect();
        let scene = arena.scene(&detector, &mut printer, &placed)?;
        let image = camera.frame(&scene);
        overhead_cam::cv::write_gray(&args.out.join(format!("frame-{index:05}.png")), &image)?;
        if let Some(writer) = writer.as_mut() {
            let mat = Mat::new_rows_cols_with_data::<u8>(image.height() as i32, image.width() as i32, image.pixels())?;
            writer.write(&mat)?;
        }
        let robots: Vec<_> = placed
            .iter()
            .map(|(r, p)| serde_json::json!({"robot_id": r.robot_id, "pose": [p.x, p.y, p.theta]}))
            .collect();
        writeln!(truth, "{}", serde_json::json!({"frame": index, "t_s": t, "robots": robots}))?;
    }
    if let Some(mut writer) = writer {
        writer.release()?;
    }
    truth.flush()?;
    println!("wrote {} frames to {}", args.frames, args.out.display());
    Ok(())
}
