//! Probe round trip over Zenoh on loopback: this process (ping) starts a pong process itself,
//! sends probes as robot 1, and the pong decodes each and answers as robot 2 with the same
//! message id; ping decodes the answer. Prints one JSON line:
//! `{"count":…,"p50_us":…,"p99_us":…,"max_us":…}` (plus the mean, the minimum, and `setup_ms`:
//! from opening ping's session to seeing pong's liveliness token). With `--secure` both run as
//! a secure swarm would: certificates made for the run, mutual TLS, the access-control policy.
//!
//! `cargo run --release -p swarm-tests --bin probe-latency -- --count 10000`

use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use serde_json::json;
use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig};
use swarm_protocols::credentials::{Holder, KeyStore};
use swarm_protocols::loopback::{free_loopback_endpoint, free_loopback_quic_endpoint};
use swarm_protocols::{
    decode_on_key, Bus, Covariance3, Pose2, PoseSource, Probe, Received, RobotId, Stamp, Subscriber, SwarmMessage,
    SwarmName, Topic,
};
use swarm_tests::liveliness;
use swarm_tests::process::TestChild;

const PING: RobotId = RobotId(1);
const PONG: RobotId = RobotId(2);

#[derive(Parser)]
#[command(about = "Measure the Probe round trip between two processes over Zenoh on loopback")]
struct Cli {
    /// Round trips to measure.
    #[arg(long, default_value_t = 10_000)]
    count: u64,
    /// Round trips to run first, unmeasured.
    #[arg(long, default_value_t = 1_000)]
    warmup: u64,
    /// How long to wait for one answer before calling it lost, in milliseconds.
    #[arg(long, default_value_t = 2_000)]
    reply_timeout_ms: u64,
    /// Swarm name of the keys used.
    #[arg(long, default_value = "latency")]
    swarm: String,
    /// Send raw bytes of a probe's size instead of probes, skipping our codec on both sides:
    /// Zenoh's own round trip, the floor under ours.
    #[arg(long)]
    raw: bool,
    /// Mutual TLS and the access-control policy, with a key store made for the run (ping holds
    /// robot 1's certificate, pong robot 2's), instead of plain TCP.
    #[arg(long)]
    secure: bool,
    /// Run as the pong side, listening on this endpoint (ping starts it so).
    #[arg(long, hide = true)]
    pong_listen: Option<String>,
    /// The pong side's keys (ping passes them).
    #[arg(long, hide = true)]
    pong_keys: Option<std::path::PathBuf>,
}

/// A key store for the run in the temporary folder, with robots 1 and 2; removed on drop.
struct RunKeys(std::path::PathBuf);

impl RunKeys {
    fn make(swarm: &SwarmName) -> Result<Self> {
        let dir = std::env::temp_dir().join(format!("probe-latency-keys-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut store = KeyStore::init(&dir, swarm.clone())?;
        for id in [PING, PONG] {
            store.issue(Holder::Robot(id), 1)?;
        }
        Ok(RunKeys(dir))
    }

    fn of(&self, id: RobotId) -> std::path::PathBuf {
        self.0.join(Holder::Robot(id).label())
    }
}

impl Drop for RunKeys {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A raw request or reply: the message id in 8 little-endian bytes, padded to a probe's size.
fn raw_payload(message_id: u64, len: usize) -> Vec<u8> {
    let mut bytes = vec![b' '; len.max(8)];
    bytes[..8].copy_from_slice(&message_id.to_le_bytes());
    bytes
}

fn raw_id(payload: &[u8]) -> Option<u64> {
    payload.get(..8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes)
}

fn probe(robot_id: RobotId, message_id: u64, covariance: Covariance3) -> Probe {
    Probe {
        robot_id,
        incarnation: 1,
        message_id,
        stamp: Stamp::now_wall_clock(),
        pose: Pose2::new(1.25, -0.5, 0.75),
        covariance,
        source: PoseSource::Fused,
    }
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    let swarm = SwarmName::new(&cli.swarm)?;
    let covariance = Covariance3::from_diagonal([1e-4, 1e-4, 1e-3])?;
    match &cli.pong_listen {
        Some(endpoint) => pong(&swarm, endpoint, cli.pong_keys.clone(), covariance, cli.raw).await,
        None => ping(&cli, &swarm, covariance).await,
    }
}

async fn pong(
    swarm: &SwarmName,
    endpoint: &str,
    keys: Option<std::path::PathBuf>,
    covariance: Covariance3,
    raw: bool,
) -> Result<()> {
    let bus = ZenohBus::open(&ZenohConfig { keys, ..ZenohConfig::loopback(&[endpoint.to_owned()], &[]) }).await?;
    let mut requests = bus.subscribe(&Topic::Probe(PING).key(swarm)).await?;
    let _token = bus.declare_liveliness(&Topic::Alive(PONG).key(swarm)).await?;
    println!("{}", json!({"event": "ready"}));
    let reply_key = Topic::Probe(PONG).key(swarm);
    while let Some(sample) = requests.recv().await {
        if raw {
            bus.publish(&reply_key, sample.payload).await?;
            continue;
        }
        let Ok((_, Received::Swarm(SwarmMessage::Probe(request)))) = decode_on_key(swarm, &sample.key, &sample.payload)
        else {
            continue;
        };
        let reply = SwarmMessage::from(probe(PONG, request.message_id, covariance)).encode()?;
        bus.publish(&reply_key, reply).await?;
    }
    Ok(())
}

async fn ping(cli: &Cli, swarm: &SwarmName, covariance: Covariance3) -> Result<()> {
    if cli.count == 0 {
        bail!("--count must be at least 1");
    }
    let keys = if cli.secure { Some(RunKeys::make(swarm)?) } else { None };
    let endpoint = if keys.is_some() { free_loopback_quic_endpoint()? } else { free_loopback_endpoint()? };
    let exe = std::env::current_exe().context("cannot find this executable to start the pong")?;
    let mut command = std::process::Command::new(exe);
    command.args(["--swarm", swarm.as_str(), "--pong-listen", &endpoint]);
    if cli.raw {
        command.arg("--raw");
    }
    if let Some(keys) = &keys {
        command.arg("--pong-keys").arg(keys.of(PONG));
    }
    let _pong = TestChild::spawn("pong", command)?;
    _pong.wait_line(Duration::from_secs(20), |l| l.contains("\"ready\"")).map_err(|e| anyhow!(e))?;

    let opening = Instant::now();
    let config = ZenohConfig { keys: keys.as_ref().map(|k| k.of(PING)), ..ZenohConfig::loopback(&[], &[endpoint]) };
    let bus = ZenohBus::open(&config).await?;
    let mut replies = bus.subscribe(&Topic::Probe(PONG).key(swarm)).await?;
    let alive_key = Topic::Alive(PONG).key(swarm);
    let mut watch = bus.watch_liveliness(&alive_key).await?;
    liveliness::wait_for(&mut watch, &alive_key, true, Duration::from_secs(20)).await?;
    let setup_ms = opening.elapsed().as_secs_f64() * 1e3;
    let request_key = Topic::Probe(PING).key(swarm);
    let probe_len = SwarmMessage::from(probe(PING, u64::MAX, covariance)).encode()?.len();
    let reply_timeout = Duration::from_millis(cli.reply_timeout_ms);
    let mut samples_us = Vec::with_capacity(cli.count as usize);
    let mut lost = 0u64;
    let mut message_id = 0u64;
    let mut warm = 0u64;
    while samples_us.len() < cli.count as usize {
        message_id += 1;
        let started = Instant::now();
        let payload = if cli.raw {
            raw_payload(message_id, probe_len)
        } else {
            SwarmMessage::from(probe(PING, message_id, covariance)).encode()?
        };
        bus.publish(&request_key, payload).await?;
        let answered = loop {
            match tokio::time::timeout_at(tokio::time::Instant::from_std(started + reply_timeout), replies.recv()).await
            {
                Ok(Some(sample)) if cli.raw => {
                    if raw_id(&sample.payload) == Some(message_id) {
                        break true;
                    }
                }
                Ok(Some(sample)) => match decode_on_key(swarm, &sample.key, &sample.payload) {
                    Ok((_, Received::Swarm(SwarmMessage::Probe(reply)))) if reply.message_id == message_id => {
                        break true
                    }
                    _ => continue, // a late answer to an earlier, timed-out request
                },
                Ok(None) => bail!("reply subscription closed"),
                Err(_) => break false,
            }
        };
        let rtt_us = started.elapsed().as_secs_f64() * 1e6;
        if warm < cli.warmup {
            // Until the routes are up the first requests may find no subscriber: retry them.
            warm += 1;
            continue;
        }
        if answered {
            samples_us.push(rtt_us);
        } else {
            lost += 1;
            if lost > cli.count / 100 + 10 {
                bail!("{lost} requests unanswered within {reply_timeout:?}");
            }
        }
    }
    samples_us.sort_by(f64::total_cmp);
    let quantile = |q: f64| samples_us[((samples_us.len() - 1) as f64 * q).round() as usize];
    let mean = samples_us.iter().sum::<f64>() / samples_us.len() as f64;
    println!(
        "{}",
        json!({
            "count": samples_us.len(),
            "p50_us": quantile(0.5).round(),
            "p99_us": quantile(0.99).round(),
            "max_us": quantile(1.0).round(),
            "min_us": quantile(0.0).round(),
            "mean_us": mean.round(),
            "lost": lost,
            "setup_ms": (setup_ms * 10.0).round() / 10.0,
            "transport": if cli.secure { "mutual TLS over QUIC, access control" } else { "TCP" },
            "payload": if cli.raw { "raw bytes" } else { "probe, encoded and decoded on both sides" },
            "payload_bytes": probe_len,
        })
    );
    bus.close().await?;
    Ok(())
}
