//! `swarm-eval`: accuracy and speed of the agent's odometry and fusion, on CARMEN laser logs and
//! on recorded simulator runs. Each command prints one JSON line on stdout.

mod calibrate;
mod carmen;
mod odometry;
mod score;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "swarm-eval", version, about = "Evaluate the agent's LiDAR odometry and fusion")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// LiDAR odometry over a CARMEN log (FLASER and ROBOTLASER1 lines, plain or gzip), with the
    /// log's wheel odometry as the prior; compares with the log's reference poses.
    Carmen(carmen::CarmenArgs),
    /// Relations (Kümmerle et al. 2009) from a CARMEN log's corrected poses: for each scan the
    /// nearest later scan under 1 s, 1 to 5 s and over 5 s apart.
    Relations(carmen::RelationsArgs),
    /// Trajectories scored on the same relations, in the bands under 1 s, 1 to 5 s and over 5 s.
    Score(score::ScoreArgs),
    /// Wheel and LiDAR odometry, and with --ground-truth the fusion with simulated overhead
    /// fixes, over a `swarm-sim record` folder; writes DIR/estimate.traj.
    Odometry(odometry::OdometryArgs),
    /// A robot's wheel radii and LiDAR mount from a `swarm-sim record` folder and the simulated
    /// overhead camera; writes the agent configuration's keys (RUN/calibration.toml).
    Calibrate(calibrate::CalibrateArgs),
}

fn main() -> Result<()> {
    swarm_protocols::logging::init("info");
    match Cli::parse().command {
        Command::Carmen(args) => carmen::run(args),
        Command::Relations(args) => carmen::relations(args),
        Command::Score(args) => score::run(args),
        Command::Odometry(args) => odometry::run(args),
        Command::Calibrate(args) => calibrate::run(args),
    }
}
