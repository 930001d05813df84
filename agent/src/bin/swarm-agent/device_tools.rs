//! The real robot's tools: the wheel guard the agent starts beside itself, `stop-wheels` (for
//! systemd's ExecStopPost) and `check`, the one-line health check of a robot.

use std::io::Read;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use swarm_agent::dynamixel::bus::{Bus, BusConfig};
use swarm_agent::serial;
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::bus::zenoh_args::ZenohArgs;
use swarm_protocols::{Bus as _, Liveliness, LivelinessWatcher, Pattern, Stamp, SwarmName};

use crate::config::AgentFile;
use crate::hardware::{setup_servos, start_lidar};

/// Options of the wheel guard (started by the agent, not by hand).
#[derive(Debug, clap::Args)]
pub struct GuardArgs {
    /// The servo bus.
    #[arg(long)]
    port: String,
    /// Its baud rate.
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
}

/// Options of `stop-wheels`.
#[derive(Debug, clap::Args)]
pub struct StopArgs {
    /// The agent's configuration (its [hardware.servos] port and baud).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// Options of `check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The agent's configuration (its [hardware] section).
    #[arg(long)]
    config: Option<PathBuf>,
    /// How long to sample the servos and the LiDAR, seconds.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Swarm name used in every key.
    #[arg(long, default_value = "swarm")]
    swarm: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn load(config: &Option<PathBuf>) -> Result<AgentFile> {
    match config {
        Some(path) => AgentFile::load(path),
        None => Ok(AgentFile::default()),
    }
}

/// Moving speed 0 to every servo of the bus, three times; waits up to 2 s for the port (the
/// agent that held it may still be exiting).
fn stop_wheels_on(port: &str, baud: u32) -> Result<()> {
    let port = serial::open_waiting(port, baud, Duration::from_secs(2))?;
    let mut bus = Bus::new(port, BusConfig::default());
    for _ in 0..3 {
        bus.stop_all()?;
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// The wheel guard: waits for its stdin (a pipe from the agent) to close, then stops the
/// wheels. SIGINT and SIGTERM do not end it early: it outlives the agent by design.
pub fn guard(args: &GuardArgs) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    runtime.block_on(async {
        use tokio::signal::unix::{signal, SignalKind};
        let mut sigint = signal(SignalKind::interrupt())?;
        let mut sigterm = signal(SignalKind::terminate())?;
        let mut agent = tokio::task::spawn_blocking(|| {
            let mut stdin = std::io::stdin();
            let mut b = [0u8; 64];
            while matches!(stdin.read(&mut b), Ok(n) if n > 0) {}
        });
        loop {
            tokio::select! {
                _ = &mut agent => break,
                _ = sigint.recv() => {}
                _ = sigterm.recv() => {}
            }
        }
        anyhow::Ok(())
    })?;
    stop_wheels_on(&args.port, args.baud).context("the wheel guard could not stop the wheels")?;
    tracing::info!(port = %args.port, "the agent is gone: wheel guard stopped the wheels");
    Ok(())
}

/// `stop-wheels`.
pub fn stop_wheels(args: &StopArgs) -> Result<()> {
    let hw = load(&args.config)?.hardware()?;
    stop_wheels_on(&hw.servos.port, hw.servos.baud)?;
    println!("{}", serde_json::json!({"event": "wheels_stopped", "port": hw.servos.port}));
    Ok(())
}

/// `check`: every device and the swarm, one JSON line; fails when something is missing.
pub fn check(args: &CheckArgs) -> Result<()> {
    let hw = load(&args.config)?.hardware()?;
    let window = Duration::from_secs_f64(args.seconds.clamp(0.5, 60.0));
    let servos = check_servos(&hw, window);
    let lidar = check_lidar(&hw, window);
    let zenoh = check_zenoh(args);
    let ok = servos["ok"] == true && lidar["ok"] == true && zenoh["ok"] == true;
    println!("{}", serde_json::json!({"event": "check", "ok": ok, "servos": servos, "lidar": lidar, "zenoh": zenoh}));
    if !ok {
        std::process::exit(1);
    }
    Ok(())
}

fn check_servos(hw: &crate::hardware::HardwareConfig, window: Duration) -> serde_json::Value {
    let s = &hw.servos;
    let port = match serial::open(&s.port, s.baud) {
        Ok(p) => p,
        Err(e) => return serde_json::json!({"ok": false, "port": s.port, "error": e.to_string()}),
    };
    let mut bus = Bus::new(port, s.bus);
    let (found, missing): (Vec<u8>, Vec<u8>) = s.wheels.ids.iter().partition(|&&id| bus.ping(id).is_ok());
    if !missing.is_empty() {
        return serde_json::json!({"ok": false, "port": s.port, "found": found, "missing": missing});
    }
    // The same port, now for the wheels.
    let mut wheels = match setup_servos(bus, s) {
        Ok(w) => w,
        Err(e) => return serde_json::json!({"ok": false, "port": s.port, "found": found, "error": format!("{e:#}")}),
    };
    // Free-running: the fastest sweep the bus allows (the agent paces itself at sample_rate_hz).
    let started = Instant::now();
    let mut last = Vec::new();
    while started.elapsed() < window {
        last = wheels.sweep(Stamp::now_wall_clock).0;
    }
    let stats = wheels.stats();
    let sweep_hz = stats.sweeps as f64 / started.elapsed().as_secs_f64();
    let positions: Vec<Option<u16>> = last.iter().map(|r| r.map(|r| r.position_raw)).collect();
    serde_json::json!({
        "ok": stats.incomplete_sweeps == 0 && sweep_hz >= s.sample_rate_hz,
        "port": s.port, "found": found, "missing": missing,
        "sweep_hz_max": (sweep_hz * 10.0).round() / 10.0, "sample_rate_hz": s.sample_rate_hz,
        "incomplete_sweeps": stats.incomplete_sweeps, "retries": wheels.bus().stats().retries,
        "positions_raw": positions,
    })
}

fn check_lidar(hw: &crate::hardware::HardwareConfig, window: Duration) -> serde_json::Value {
    let l = &hw.lidar;
    let (mut scanner, about) = match start_lidar(l) {
        Ok(s) => s,
        Err(e) => return serde_json::json!({"ok": false, "port": l.port, "error": format!("{e:#}")}),
    };
    let started = Instant::now();
    let mut quiet = Instant::now();
    let mut points = Vec::new();
    let mut error = None;
    while started.elapsed() < window {
        match scanner.poll(Duration::from_millis(20), || Stamp::now_wall_clock().as_nanos(), &mut quiet) {
            Ok(turns) => points.extend(turns.iter().map(|t| t.points.len())),
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        }
    }
    let scan_hz = points.len() as f64 / started.elapsed().as_secs_f64();
    let skipped = scanner.stream_stats().skipped_bytes;
    let _ = scanner.stop();
    points.sort_unstable();
    let median = points.get(points.len() / 2).copied().unwrap_or(0);
    let mut out = about;
    out["ok"] = (error.is_none() && scan_hz > 0.5 * f64::from(l.motor_rpm) / 60.0).into();
    out["scan_hz"] = ((scan_hz * 10.0).round() / 10.0).into();
    out["points_per_scan"] = median.into();
    out["skipped_bytes"] = skipped.into();
    if let Some(e) = error {
        out["error"] = e.into();
    }
    out
}

fn check_zenoh(args: &CheckArgs) -> serde_json::Value {
    let swarm = match SwarmName::new(&args.swarm) {
        Ok(s) => s,
        Err(e) => return serde_json::json!({"ok": false, "error": e.to_string()}),
    };
    let run = async {
        let bus = ZenohBus::open(&args.zenoh.to_config()).await?;
        let mut alive = bus.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await?;
        let mut seen = std::collections::BTreeSet::new();
        let until = tokio::time::Instant::now() + Duration::from_millis(1500);
        while let Ok(Some(change)) = tokio::time::timeout_at(until, alive.recv()).await {
            if let Liveliness::Alive(key) = change {
                seen.insert(key);
            }
        }
        bus.close().await?;
        anyhow::Ok(seen.into_iter().collect::<Vec<_>>())
    };
    let result = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(anyhow::Error::from)
        .and_then(|rt| rt.block_on(run));
    match result {
        Ok(agents) => serde_json::json!({"ok": true, "agents_alive": agents}),
        Err(e) => serde_json::json!({"ok": false, "error": format!("{e:#}")}),
    }
}
