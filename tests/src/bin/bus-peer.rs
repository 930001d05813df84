//! A Zenoh peer for multi-process bus tests and measurements: a probe sink that checks order
//! and loss per publisher, a probe source, a liveliness holder, and a liveliness-detection
//! measurement that freezes or kills a peer and times how long until it is seen gone.
//!
//! Every command prints JSON lines on stdout: `{"event":"ready",…}` once set up, then its result.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;
use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig, ZENOH_DEFAULT_LEASE_MS};
use swarm_protocols::bus::zenoh_args::ZenohArgs;
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_protocols::{
    decode_on_key, Arrival, Bus, Covariance3, Pattern, Pose2, PoseSource, Probe, Received, RobotId, SequenceTracker,
    Stamp, Subscriber, SwarmMessage, SwarmName, Topic,
};
use swarm_tests::liveliness;
use swarm_tests::process::TestChild;

#[derive(Parser)]
#[command(about = "Zenoh peer for the swarm's multi-process bus tests and measurements")]
struct Cli {
    /// Swarm name used in every key.
    #[arg(long, default_value = "bustest", global = true)]
    swarm: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Receive probes and report, per publisher, how many arrived, were lost or out of order.
    Sink {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Stop after this many valid probes.
        #[arg(long)]
        expect: u64,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 120)]
        timeout_s: u64,
        /// Robot id of this peer's liveliness token (sources wait for it).
        #[arg(long, default_value_t = 900)]
        id: u32,
    },
    /// Publish probes as fast as congestion control Block lets them go.
    Source {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Probes to publish in all.
        #[arg(long)]
        count: u64,
        /// Publish as this many robots (ids 1..=N), round robin.
        #[arg(long, default_value_t = 1)]
        robots: u32,
        /// Wait for this robot's liveliness token before publishing, and until it goes after.
        #[arg(long, default_value_t = 900)]
        wait_for: u32,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 120)]
        timeout_s: u64,
    },
    /// Hold a liveliness token until killed.
    /// Print every message on the given key expressions as a JSON line
    /// `{"event":"sample","key":…,"payload":…}` (payload as received), then a count at the end.
    Echo {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Key expression to subscribe to (repeatable).
        #[arg(long = "key", required = true)]
        key_exprs: Vec<String>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration_s: f64,
    },
    Alive {
        #[command(flatten)]
        zenoh: ZenohArgs,
        /// Robot id of the token.
        #[arg(long)]
        id: u32,
    },
    /// Start an `alive` peer, signal it, and time how long until its token is seen gone.
    LivelinessDetect {
        /// What to do to the peer.
        #[arg(long, value_enum)]
        signal: PeerSignal,
        /// Link lease in milliseconds for both peers (Zenoh's default when absent).
        #[arg(long)]
        lease_ms: Option<u64>,
        /// Give up waiting for the token to go after this many seconds.
        #[arg(long, default_value_t = 60)]
        timeout_s: u64,
        /// Measure this many times (a fresh peer each time) and add a summary line.
        #[arg(long, default_value_t = 1)]
        repeat: u32,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum PeerSignal {
    /// SIGKILL: the process dies and its kernel closes its sockets.
    Kill,
    /// SIGSTOP: the process freezes with its sockets open, as a robot that drops off the network.
    Stop,
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    let swarm = SwarmName::new(&cli.swarm)?;
    match cli.command {
        Command::Sink { zenoh, expect, timeout_s, id } => {
            sink(&swarm, &zenoh.to_config(), expect, timeout_s, RobotId(id)).await
        }
        Command::Source { zenoh, count, robots, wait_for, timeout_s } => {
            source(&swarm, &zenoh.to_config(), count, robots, RobotId(wait_for), timeout_s).await
        }
        Command::Echo { zenoh, key_exprs, duration_s } => echo(&zenoh.to_config(), &key_exprs, duration_s).await,
        Command::Alive { zenoh, id } => alive(&swarm, &zenoh.to_config(), RobotId(id)).await,
        Command::LivelinessDetect { signal, lease_ms, timeout_s, repeat } => {
            detect_repeatedly(&swarm, signal, lease_ms, timeout_s, repeat).await
        }
    }
}

/// Subscribes to `keys` and prints every sample until `duration_s` has passed.
async fn echo(config: &ZenohConfig, keys: &[String], duration_s: f64) -> Result<()> {
    let bus = ZenohBus::open(config).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    for key in keys {
        let mut subscriber = bus.subscribe(key).await?;
        let tx = tx.clone();
        tokio::spawn(async move {
            while let Some(sample) = subscriber.recv().await {
                if tx.send(sample).is_err() {
                    break;
                }
            }
        });
    }
    print(json!({"event": "ready", "keys": keys, "zenoh_id": bus.id()}));
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(duration_s);
    let mut count = 0u64;
    loop {
        tokio::select! {
            sample = rx.recv() => {
                let Some(sample) = sample else { break };
                count += 1;
                print(json!({"event": "sample", "key": sample.key, "payload": String::from_utf8_lossy(&sample.payload)}));
            }
            _ = tokio::time::sleep_until(deadline) => break,
        }
    }
    print(json!({"event": "done", "samples": count}));
    Ok(())
}

fn print(value: serde_json::Value) {
    println!("{value}");
}

#[derive(Default)]
struct PublisherStats {
    received: u64,
    last_id: u64,
    lost: u64,
    reordered: u64,
}

async fn sink(swarm: &SwarmName, config: &ZenohConfig, expect: u64, timeout_s: u64, id: RobotId) -> Result<()> {
    let bus = ZenohBus::open(config).await?;
    let mut probes = bus.subscribe(&Pattern::AllProbes.key_expr(swarm)).await?;
    let _token = bus.declare_liveliness(&Topic::Alive(id).key(swarm)).await?;
    print(json!({"event": "ready", "zid": bus.id()}));
    let mut stats: HashMap<(RobotId, u64), PublisherStats> = HashMap::new();
    let mut sequence = SequenceTracker::new();
    let (mut valid, mut decode_errors) = (0u64, 0u64);
    let started = Instant::now();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(timeout_s);
    let mut first_arrival: Option<Instant> = None;
    while valid < expect {
        let Ok(Some(sample)) = tokio::time::timeout_at(deadline, probes.recv()).await else { break };
        first_arrival.get_or_insert_with(Instant::now);
        match decode_on_key(swarm, &sample.key, &sample.payload) {
            Ok((_, Received::Swarm(SwarmMessage::Probe(probe)))) => {
                valid += 1;
                let entry = stats.entry((probe.robot_id, probe.incarnation)).or_default();
                entry.received += 1;
                match sequence.observe(probe.robot_id, probe.incarnation, probe.message_id) {
                    // Ids count from 0 in every incarnation: a first message above 0 means the
                    // ones before it were lost.
                    Arrival::First | Arrival::Restarted => entry.lost += probe.message_id,
                    Arrival::Newer { skipped } => entry.lost += skipped,
                    // An id at or below one already seen: a duplicate, or one that arrived out
                    // of order (and was counted lost when the newer one skipped it).
                    Arrival::Old | Arrival::StaleIncarnation => entry.reordered += 1,
                }
                entry.last_id = entry.last_id.max(probe.message_id);
            }
            _ => decode_errors += 1,
        }
    }
    let elapsed_s = first_arrival.map(|t| t.elapsed().as_secs_f64()).unwrap_or(0.0);
    let publishers: Vec<_> = stats
        .iter()
        .map(|((robot, incarnation), s)| {
            json!({"robot_id": robot.0, "incarnation": incarnation, "received": s.received, "lost": s.lost,
                   "reordered": s.reordered, "last_id": s.last_id})
        })
        .collect();
    print(json!({
        "event": "result",
        "received": valid,
        "expected": expect,
        "lost": stats.values().map(|s| s.lost).sum::<u64>(),
        "reordered": stats.values().map(|s| s.reordered).sum::<u64>(),
        "decode_errors": decode_errors,
        "publishers": publishers,
        "elapsed_s": elapsed_s,
        "rate_per_s": if elapsed_s > 0.0 { valid as f64 / elapsed_s } else { 0.0 },
        "timed_out": valid < expect,
        "wall_s": started.elapsed().as_secs_f64(),
    }));
    bus.close().await?;
    if valid < expect {
        bail!("received {valid} of {expect} probes within {timeout_s} s");
    }
    Ok(())
}

async fn source(
    swarm: &SwarmName,
    config: &ZenohConfig,
    count: u64,
    robots: u32,
    wait_for: RobotId,
    timeout_s: u64,
) -> Result<()> {
    if robots == 0 {
        bail!("--robots must be at least 1");
    }
    let bus = ZenohBus::open(config).await?;
    let sink_key = Topic::Alive(wait_for).key(swarm);
    let mut watch = bus.watch_liveliness(&sink_key).await?;
    print(json!({"event": "ready", "zid": bus.id()}));
    let timeout = Duration::from_secs(timeout_s);
    // The sink declares its subscriber before its token, on the same link: once the token is
    // here, so is the subscription.
    liveliness::wait_for(&mut watch, &sink_key, true, timeout).await?;
    let incarnation = swarm_protocols::incarnation_at(Stamp::now_wall_clock());
    let covariance = Covariance3::from_diagonal([1e-4, 1e-4, 1e-3])?;
    let keys: Vec<String> = (1..=robots).map(|r| Topic::Probe(RobotId(r)).key(swarm)).collect();
    let started = Instant::now();
    for i in 0..count {
        let robot = (i % u64::from(robots)) as u32;
        let probe = Probe {
            robot_id: RobotId(robot + 1),
            incarnation,
            message_id: i / u64::from(robots),
            stamp: Stamp::now_wall_clock(),
            pose: Pose2::new(i as f64 * 1e-3, -(i as f64) * 1e-3, 0.1),
            covariance,
            source: PoseSource::Fused,
        };
        let payload = SwarmMessage::from(probe).encode()?;
        bus.publish(&keys[robot as usize], payload).await?;
    }
    let sent_s = started.elapsed().as_secs_f64();
    print(json!({"event": "sent", "sent": count, "elapsed_s": sent_s}));
    // Stay until the sink has everything (it then drops its token), so no queued sample is
    // lost by closing early.
    liveliness::wait_for(&mut watch, &sink_key, false, timeout).await?;
    bus.close().await?;
    Ok(())
}

async fn alive(swarm: &SwarmName, config: &ZenohConfig, id: RobotId) -> Result<()> {
    let bus = ZenohBus::open(config).await?;
    let _token = bus.declare_liveliness(&Topic::Alive(id).key(swarm)).await?;
    print(json!({"event": "ready", "zid": bus.id()}));
    std::future::pending::<()>().await;
    Ok(())
}

async fn detect_repeatedly(
    swarm: &SwarmName,
    signal: PeerSignal,
    lease_ms: Option<u64>,
    timeout_s: u64,
    repeat: u32,
) -> Result<()> {
    let mut times_ms = Vec::new();
    for _ in 0..repeat.max(1) {
        times_ms.push(detect(swarm, signal, lease_ms, timeout_s).await?);
    }
    if times_ms.len() > 1 {
        times_ms.sort_by(f64::total_cmp);
        print(json!({
            "event": "summary",
            "signal": signal_name(signal),
            "lease_ms": lease_ms.unwrap_or(ZENOH_DEFAULT_LEASE_MS),
            "runs": times_ms.len(),
            "min_ms": times_ms[0],
            "median_ms": times_ms[times_ms.len() / 2],
            "max_ms": times_ms[times_ms.len() - 1],
        }));
    }
    Ok(())
}

fn signal_name(signal: PeerSignal) -> &'static str {
    match signal {
        PeerSignal::Kill => "SIGKILL",
        PeerSignal::Stop => "SIGSTOP",
    }
}

/// One measurement: the time from the signal until the peer's token is reported gone.
async fn detect(swarm: &SwarmName, signal: PeerSignal, lease_ms: Option<u64>, timeout_s: u64) -> Result<f64> {
    let endpoint = free_loopback_endpoint()?;
    let exe = std::env::current_exe().context("cannot find this executable to start the peer")?;
    let mut command = std::process::Command::new(exe);
    command.args(["--swarm", swarm.as_str(), "alive", "--id", "7", "--listen", &endpoint]);
    if let Some(lease) = lease_ms {
        command.args(["--lease-ms", &lease.to_string()]);
    }
    let mut peer = TestChild::spawn("alive peer", command)?;
    peer.wait_line(Duration::from_secs(20), |l| l.contains("\"ready\"")).map_err(|e| anyhow!(e))?;

    let config = ZenohConfig { lease_ms, ..ZenohConfig::loopback(&[], &[endpoint]) };
    let bus = ZenohBus::open(&config).await?;
    let key = Topic::Alive(RobotId(7)).key(swarm);
    let mut watch = bus.watch_liveliness(&key).await?;
    liveliness::wait_for(&mut watch, &key, true, Duration::from_secs(20)).await?;
    // Let the link settle into its keep-alive rhythm before acting.
    tokio::time::sleep(Duration::from_millis(500)).await;

    let signal_number = match signal {
        PeerSignal::Kill => libc::SIGKILL,
        PeerSignal::Stop => libc::SIGSTOP,
    };
    let started = Instant::now();
    peer.signal(signal_number).map_err(|e| anyhow!(e))?;
    let outcome = liveliness::wait_for(&mut watch, &key, false, Duration::from_secs(timeout_s)).await;
    let detection_ms = started.elapsed().as_secs_f64() * 1e3;
    peer.kill();
    print(json!({
        "event": "result",
        "signal": signal_name(signal),
        "lease_ms": lease_ms.unwrap_or(ZENOH_DEFAULT_LEASE_MS),
        "detected": outcome.is_ok(),
        "detection_ms": detection_ms,
    }));
    bus.close().await?;
    Ok(outcome.map(|()| detection_ms)?)
}
