//! `overhead-cam`: the overhead camera's ground truth. Subcommands detect markers in image
//! files, calibrate a camera from ChArUco views, evaluate the whole pipeline on rendered frames
//! and run the service that publishes `GroundTruth` over Zenoh.

mod calibrate;
mod config;
mod detect;
mod eval;
mod render_frames;
mod render_views;
mod run;
mod sources;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Options.
#[derive(Debug, Parser)]
#[command(
    name = "overhead-cam",
    version,
    about = "Overhead camera ground truth: calibrated, parallax-corrected marker poses"
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Detect markers in image files: one line per image.
    Detect(detect::DetectArgs),
    /// Calibrate a camera from a folder of ChArUco images; writes OpenCV's YAML.
    Calibrate(calibrate::CalibrateArgs),
    /// Measure the whole pipeline on rendered frames: one JSON line of errors and timings.
    Eval(eval::EvalArgs),
    /// Write the ChArUco calibration views the simulated camera of a config sees.
    RenderViews(render_views::RenderViewsArgs),
    /// Write frames of the simulated camera (robots circling) as PNG files and a video.
    RenderFrames(render_frames::RenderFramesArgs),
    /// Run the ground-truth service: frames in, GroundTruth on Zenoh out.
    Run(run::RunArgs),
}

fn main() -> Result<()> {
    swarm_protocols::logging::init("info,zenoh=warn");
    match Args::parse().command {
        Command::Detect(args) => detect::run(&args),
        Command::Calibrate(args) => calibrate::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Run(args) => run::run(args),
        Command::RenderViews(args) => render_views::run(&args),
        Command::RenderFrames(args) => render_frames::run(&args),
    }
}
