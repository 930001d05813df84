//! `swarm-agent`: one robot's localization process. Thin glue around the sans-IO localizer:
//! scans and wheel readings of its robot and its overhead ground truth in over Zenoh, the fused
//! pose out as `Probe` at a fixed rate of the robot's clock, a liveliness token held while it
//! runs.

mod config;
mod device_tools;
mod durable;
mod estop;
mod hardware;
mod runtime;
mod sources;

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Parser, ValueEnum};
use swarm_protocols::bus::zenoh_args::ZenohArgs;

/// Where the sensor data comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Hardware {
    /// `swarm-sim serve` over Zenoh; time is the sim clock.
    Sim,
    /// The RPLidar and the AX-12W servos on serial ports ([hardware] in the config); time is
    /// the wall clock.
    Real,
}

/// Options.
#[derive(Debug, Parser)]
#[command(
    name = "swarm-agent",
    version,
    about = "One robot's localization (wheel and LiDAR odometry fused in an EKF) and its part in the swarm's task",
    subcommand_negates_reqs = true
)]
pub struct Args {
    /// Tools instead of running an agent.
    #[command(subcommand)]
    pub tool: Option<Tool>,
    /// This robot's id.
    #[arg(long, required = true)]
    pub id: Option<u32>,
    /// Sensor source.
    #[arg(long, value_enum, required = true)]
    pub hardware: Option<Hardware>,
    /// TOML configuration (see config/agent.example.toml); every key has a default.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Start pose `x,y,theta` in the map frame (overrides the file's start_pose); without one
    /// the agent waits for its first overhead ground truth.
    #[arg(long, value_name = "X,Y,THETA", value_parser = parse_pose, allow_hyphen_values = true)]
    pub start_pose: Option<[f64; 3]>,
    /// Swarm name used in every key.
    #[arg(long, default_value = "swarm")]
    pub swarm: String,
    /// Stop after this many seconds of the robot's clock (default: until SIGINT or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Where the task's election state is kept across restarts (overrides `[task] state_dir`;
    /// default: systemd's `$STATE_DIRECTORY`). Needed with a `[task]` table.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// For the tests of the state file only: abort the process right after a state write that
    /// records a vote, before the vote is published.
    #[arg(long, hide = true)]
    pub abort_after_vote_write: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Tools.
#[derive(Debug, clap::Subcommand)]
pub enum Tool {
    /// Send the emergency stop to every agent of the swarm (or release it).
    Estop(estop::EstopArgs),
    /// Check a robot's devices and its Zenoh session: one JSON line; exit 1 when something is
    /// missing.
    Check(device_tools::CheckArgs),
    /// Stop the wheels: moving speed 0 to every servo on the bus (for systemd's ExecStopPost).
    StopWheels(device_tools::StopArgs),
    /// The wheel guard the agent starts beside itself: stops the wheels when its stdin closes.
    #[command(hide = true)]
    WheelGuard(device_tools::GuardArgs),
    /// Provision a new robot's state directory with the task's initial election state, once, at
    /// install: its first start then needs no amnesia wait. Refuses to replace a state file.
    InitState(durable::InitStateArgs),
}

/// `x,y,theta` as three finite numbers.
fn parse_pose(text: &str) -> Result<[f64; 3], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>().map_err(|e| format!("{v:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match values[..] {
        [x, y, theta] if values.iter().all(|v| v.is_finite()) => Ok([x, y, theta]),
        _ => Err(format!("expected X,Y,THETA (three finite numbers), got {text:?}")),
    }
}

fn main() -> Result<()> {
    swarm_protocols::logging::init("info,zenoh=warn");
    let args = Args::parse();
    match &args.tool {
        Some(Tool::Estop(a)) => return estop::run(a),
        Some(Tool::Check(a)) => return device_tools::check(a),
        Some(Tool::StopWheels(a)) => return device_tools::stop_wheels(a),
        Some(Tool::WheelGuard(a)) => return device_tools::guard(a),
        Some(Tool::InitState(a)) => return durable::init_state(a),
        None => {}
    }
    let (Some(id), Some(hardware)) = (args.id, args.hardware) else {
        bail!("--id and --hardware are required to run an agent");
    };
    if let Some(d) = args.duration_s {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration-s must be positive, got {d}");
        }
    }
    let file = match &args.config {
        Some(path) => config::AgentFile::load(path)?,
        None => config::AgentFile::default(),
    };
    let real = hardware == Hardware::Real;
    let setup = runtime::Setup {
        localizer: file.localizer(args.start_pose)?,
        probe_rate_hz: file.probe_rate_hz()?,
        task: file.task(id)?,
        state_dir: file.state_dir(args.state_dir.as_deref(), std::env::var_os("STATE_DIRECTORY"))?,
        // On the real robot a task always drives its wheels.
        drive: real || file.drive_sim(),
        hardware: if real { Some(file.hardware()?) } else { None },
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("starting the async runtime: {e}"))?;
    runtime.block_on(runtime::run(args, setup))
}
