//! `swarm-sim devices`: one simulated robot's wheel servos and RPLidar on pseudo-terminals, so
//! that `swarm-agent --hardware real` runs its real serial code without the robot. The fake
//! AX-12W servos take the agent's moving speeds into the simulated world and answer with its
//! encoders; the fake RPLidar streams the world's scans as dense capsules, each when the device
//! would send it (one revolution after it was measured: the latency the agent must be told).

use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use swarm_protocols::{MessageCounter, RobotId, Stamp, WheelCommands};
use swarm_robot::ax12w::address;
use swarm_sim::engine::{Output, Sim, SimConfig};
use swarm_sim::fake_ax12::FakeAx12;
use swarm_sim::pty_devices::{lock, spawn_lidar, spawn_servos, LidarFeed};

use crate::load_world;

/// Options of `devices`.
#[derive(Debug, clap::Args)]
pub struct DevicesArgs {
    /// World file (TOML); the default arena of seed 003 when omitted.
    #[arg(long)]
    world: Option<PathBuf>,
    /// The robot whose devices are served (the world's other robots stand still).
    #[arg(long, default_value_t = 1)]
    robot: u32,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Corrupt one byte in every this many LiDAR capsules (0: never).
    #[arg(long, default_value_t = 0)]
    corrupt_every: u64,
    /// Write the robot's true pose here, one `t x y theta` line per 20 ms (t: wall clock,
    /// seconds since the Unix epoch, as the agent stamps its probes).
    #[arg(long)]
    truth_out: Option<PathBuf>,
    /// Write an agent config fragment (the [hardware] section for these ptys) here.
    #[arg(long)]
    config_out: Option<PathBuf>,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
}

/// Runs `devices` to the end.
pub fn run(args: DevicesArgs) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(serve(args))
}

async fn serve(args: DevicesArgs) -> Result<()> {
    let (world, source) = load_world(args.world.as_ref())?;
    let id = RobotId(args.robot);
    if !world.robots.iter().any(|r| r.id == id) {
        bail!("--robot {}: {source} has no such robot", args.robot);
    }
    // A real AX-12W has no watchdog: the wheels turn until told otherwise, so the agent's own
    // watchdog and wheel guard are what stop them here too.
    let config = SimConfig { seed: args.seed, wheel_rate_hz: 500.0, command_timeout_ns: None, ..SimConfig::default() };
    let period = Duration::from_nanos(config.lidar.period_ns());
    let mut sim = Sim::new(world, config)?;
    let wheels = sim.robot(id).map(|r| r.wheel_count()).unwrap_or(0);
    let ids: Vec<u8> = (1..=wheels as u8).collect();
    let fakes = Arc::new(Mutex::new(ids.iter().map(|&i| FakeAx12::new(i)).collect::<Vec<_>>()));
    let feed = Arc::new(Mutex::new(LidarFeed { corrupt_every: args.corrupt_every, ..LidarFeed::default() }));
    let servos = spawn_servos(fakes.clone(), false).context("a pty for the servos")?;
    let lidar = spawn_lidar(feed.clone(), args.seed).context("a pty for the LiDAR")?;
    let latency_ms = period.as_secs_f64() * 1e3;
    if let Some(path) = &args.config_out {
        let text = format!(
            "# The [hardware] section for `swarm-sim devices` (written by it).\n[hardware.servos]\nport = \"{}\"\nids = {:?}\n\n[hardware.lidar]\nport = \"{}\"\nlatency_ms = {latency_ms}\n",
            servos.path, ids, lidar.path
        );
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    let mut truth_out = match &args.truth_out {
        Some(p) => Some(std::io::LineWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    println!(
        "{}",
        serde_json::json!({"event": "ready", "world": source, "robot": id.0, "servos": servos.path, "servo_ids": ids,
            "lidar": lidar.path, "lidar_latency_ms": latency_ms})
    );
    let _ = std::io::stdout().flush();
    tracing::info!(servos = %servos.path, lidar = %lidar.path, "devices on pseudo-terminals");

    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let started = Instant::now();
    let wall_start = Stamp::now_wall_clock();
    let mut ticker = tokio::time::interval(Duration::from_millis(1));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut counter = MessageCounter::new(1);
    let mut applied = vec![0u16; wheels];
    let mut commands = 0u64;
    // How far the world fell behind the wall clock at worst (served data is that much old).
    let mut lag_max_ns = 0u64;
    let mut out = Vec::new();
    let end = args.duration_s.map(Duration::from_secs_f64);
    let reason = loop {
        tokio::select! {
            _ = ticker.tick() => {}
            _ = sigint.recv() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
        }
        if end.is_some_and(|e| started.elapsed() >= e) {
            break "duration reached";
        }
        let words: Vec<u16> = lock(&fakes).iter().map(|f| f.word(address::MOVING_SPEED) & 0x07FF).collect();
        if words != applied {
            let command = WheelCommands {
                robot_id: id,
                incarnation: counter.incarnation(),
                message_id: counter.next_id(),
                stamp: sim.now(),
                moving_speed_raw: words.clone(),
            };
            sim.command(&command)?;
            commands += 1;
            println!(
                "{}",
                serde_json::json!({"event": "speeds", "t_s": started.elapsed().as_secs_f64(), "words": words})
            );
            let _ = std::io::stdout().flush();
            applied = words;
        }
        out.clear();
        let target = started.elapsed().as_nanos() as u64;
        lag_max_ns = lag_max_ns.max(target.saturating_sub(sim.now().as_nanos()));
        sim.advance(Stamp(target), &mut out);
        for output in out.drain(..) {
            match output {
                Output::Wheels(w) if w.robot_id == id => {
                    for (fake, r) in lock(&fakes).iter_mut().zip(&w.wheels) {
                        fake.set_present(r.position_raw, r.speed_raw, r.load_raw);
                    }
                }
                Output::Scan(s) if s.robot_id == id => {
                    let Some(first) = s.points.0.first() else { continue };
                    let start_deg = (-f64::from(first.angle_rad).to_degrees()).rem_euclid(360.0);
                    let distances: Vec<u16> = s
                        .points
                        .0
                        .iter()
                        .map(|p| (f64::from(p.range_m) * 1000.0).round().clamp(0.0, 65535.0) as u16)
                        .collect();
                    let capsules = distances.len() / swarm_robot::rplidar::DENSE_CABINS;
                    if capsules == 0 {
                        continue;
                    }
                    let step = period / capsules as u32;
                    let revolution_end = started + Duration::from_nanos(s.stamp.as_nanos()) + period;
                    let mut f = lock(&feed);
                    let bytes = f.fake.turn(start_deg, &distances);
                    f.queue_capsules(&bytes, revolution_end + step, step);
                }
                Output::Truth(t) => {
                    if let (Some(w), Some(pose)) = (truth_out.as_mut(), t.robots.iter().find(|r| r.robot_id == id)) {
                        let wall = (wall_start.as_nanos() + t.stamp.as_nanos()) as f64 * 1e-9;
                        writeln!(w, "{wall:.6} {:.6} {:.6} {:.6}", pose.pose.x, pose.pose.y, pose.pose.theta)?;
                    }
                }
                _ => {}
            }
        }
    };
    if let Some(mut w) = truth_out {
        w.flush()?;
    }
    let (sent, corrupted) = {
        let f = lock(&feed);
        (f.capsules_sent, f.corrupted)
    };
    println!(
        "{}",
        serde_json::json!({"event": "stopped", "reason": reason, "speed_changes": commands, "capsules_sent": sent, "capsules_corrupted": corrupted, "lag_max_ms": lag_max_ns as f64 * 1e-6})
    );
    drop((servos, lidar));
    Ok(())
}
