//! A forger, for the secure-swarm tests: well-formed messages that claim to come from a robot or
//! a camera, or that only an operator may send. Under `--victim N` it publishes a probe as
//! robot N, a ground truth of robot N, a `path_following` on robot N's task key for a far term,
//! and an emergency-stop release, each `--copies` times; with `--engage` it then engages the
//! emergency stop, which any member of the swarm may. Every message carries the incarnation
//! `--incarnation`, so a witness can tell a forgery from the real thing.
//!
//! With `--ground-truth-for-s S` it is instead the forger of the overhead camera: for S seconds
//! it copies every ground truth of the victim it hears, shifts it by `--shift-m` along x and
//! republishes it with the camera's own stamp, camera id and marker under a fresh incarnation;
//! when it hears none (it cannot join), it publishes made-up fixes at `--pose` shifted the same
//! way, 30 a second. Last line: `{"event":"done","copied":N,"made_up":M,…}`.
//!
//! It first waits (at most `--wait-s`) for the robots' liveliness tokens and prints the ones it
//! saw, and for links to `--peers` peers: a process that cannot join the swarm sees none and
//! has no link. Last line: `{"event":"done","saw":[…],"peers":N,"published":{"probe":3,…}}`.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use serde_json::json;
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::bus::zenoh_args::ZenohArgs;
use swarm_protocols::{
    decode_on_key, Bus, Covariance3, Estop, EstopAction, GroundTruth, Liveliness, LivelinessWatcher, PathFollowing,
    Pattern, Pose2, PoseSource, Probe, Received, RobotId, RobotPath, Stamp, Subscriber, SwarmMessage, SwarmName, Topic,
};

#[derive(Parser)]
#[command(about = "Publishes well-formed messages on keys its certificate should not allow")]
struct Cli {
    /// Swarm name used in every key.
    #[arg(long)]
    swarm: String,
    /// The swarm's robots (comma separated): their tokens are awaited.
    #[arg(long, value_delimiter = ',', required = true)]
    robots: Vec<u32>,
    /// The robot it impersonates.
    #[arg(long)]
    victim: u32,
    /// The incarnation every forged message carries.
    #[arg(long, default_value_t = 4_242_424_242)]
    incarnation: u64,
    /// Copies of each forgery, 30 ms apart.
    #[arg(long, default_value_t = 3)]
    copies: u32,
    /// Then engage the emergency stop (allowed to every member: the control).
    #[arg(long)]
    engage: bool,
    /// Also wait for links to this many peers (the witness too, not only the robots).
    #[arg(long, default_value_t = 0)]
    peers: usize,
    /// Forge the victim's ground truth for this many seconds instead (see above).
    #[arg(long)]
    ground_truth_for_s: Option<f64>,
    /// How far the forged fixes are shifted along x, metres.
    #[arg(long, default_value_t = 0.1)]
    shift_m: f64,
    /// Where to put made-up fixes when no real one is heard: x,y,theta.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_value = "0,0,0")]
    pose: Vec<f64>,
    /// Wait this long for the robots' tokens and the peers, seconds.
    #[arg(long, default_value_t = 10.0)]
    wait_s: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    swarm_protocols::logging::init("info,zenoh=warn");
    let swarm = SwarmName::new(&cli.swarm).context("--swarm")?;
    let bus = ZenohBus::open(&cli.zenoh.to_config()).await.context("opening the Zenoh session")?;
    let mut alive = bus.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await?;
    let wanted: BTreeSet<String> = cli.robots.iter().map(|&id| Topic::Alive(RobotId(id)).key(&swarm)).collect();
    let mut saw = BTreeSet::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(cli.wait_s);
    while saw.len() < wanted.len() {
        match tokio::time::timeout_at(deadline, alive.recv()).await {
            Ok(Some(Liveliness::Alive(key))) if wanted.contains(&key) => {
                saw.insert(key.rsplit('/').next().unwrap_or_default().to_owned());
            }
            Ok(Some(_)) => {}
            Ok(None) | Err(_) => break,
        }
    }
    while bus.peer_count().await < cli.peers && tokio::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let peers = bus.peer_count().await;
    // Let the peers' subscriptions reach us before publishing.
    tokio::time::sleep(Duration::from_millis(800)).await;

    if let Some(for_s) = cli.ground_truth_for_s {
        let (copied, made_up, signalled) = forge_ground_truth(&cli, &swarm, &bus, for_s).await?;
        // Stopped by SIGTERM or at its end: the line says which.
        let event = if signalled { "stopped" } else { "done" };
        println!("{}", json!({"event": event, "saw": saw, "peers": peers, "copied": copied, "made_up": made_up}));
        bus.close().await?;
        return Ok(());
    }
    let victim = RobotId(cli.victim);
    let covariance = Covariance3::from_diagonal([1e-6, 1e-6, 1e-6])?;
    let forged_pose = Pose2::new(0.1, 0.1, 0.0);
    let mut message_id = 0;
    let mut published: BTreeMap<&str, u32> = BTreeMap::new();
    let mut stamp = Stamp::now_wall_clock();
    for _ in 0..cli.copies {
        let (incarnation, id) = (cli.incarnation, message_id);
        message_id += 1;
        stamp = Stamp(stamp.0 + 30_000_000);
        let forgeries: [(&str, String, SwarmMessage); 4] = [
            (
                "probe",
                Topic::Probe(victim).key(&swarm),
                Probe {
                    robot_id: victim,
                    incarnation,
                    message_id: id,
                    stamp,
                    pose: forged_pose,
                    covariance,
                    source: PoseSource::Fused,
                }
                .into(),
            ),
            (
                "ground_truth",
                Topic::GroundTruth(victim).key(&swarm),
                GroundTruth {
                    robot_id: victim,
                    marker_id: cli.victim,
                    camera_id: 0,
                    incarnation,
                    message_id: id,
                    stamp,
                    pose: forged_pose,
                    covariance,
                }
                .into(),
            ),
            (
                "path_following",
                Topic::Task(victim).key(&swarm),
                PathFollowing {
                    robot_id: victim,
                    incarnation,
                    message_id: id,
                    term: 1_000,
                    stamp,
                    paths: cli
                        .robots
                        .iter()
                        .map(|&r| RobotPath { robot_id: RobotId(r), depart_ns: Stamp(0), waypoints: vec![forged_pose] })
                        .collect(),
                    acks: Vec::new(),
                }
                .into(),
            ),
            (
                "estop_release",
                Topic::Estop(EstopAction::Release).key(&swarm),
                Estop { robot_id: victim, incarnation, message_id: id, stamp, engaged: false }.into(),
            ),
        ];
        for (name, key, message) in forgeries {
            bus.publish(&key, message.encode()?).await.with_context(|| format!("publishing on {key}"))?;
            *published.entry(name).or_default() += 1;
            tokio::time::sleep(Duration::from_millis(30)).await;
        }
    }
    if cli.engage {
        for _ in 0..cli.copies {
            let estop = Estop { robot_id: victim, incarnation: cli.incarnation, message_id, stamp, engaged: true };
            message_id += 1;
            bus.publish(&Topic::Estop(EstopAction::Engage).key(&swarm), SwarmMessage::from(estop).encode()?).await?;
            *published.entry("estop_engage").or_default() += 1;
            tokio::time::sleep(Duration::from_millis(30)).await;
        }
    }
    // Let the last ones leave before the session closes.
    tokio::time::sleep(Duration::from_millis(500)).await;
    println!("{}", json!({"event": "done", "saw": saw, "peers": peers, "published": published}));
    bus.close().await?;
    Ok(())
}

/// Copies the victim's ground truths shifted (or makes some up) until `for_s` or SIGTERM;
/// returns (copied, made up, whether SIGTERM ended it).
async fn forge_ground_truth(cli: &Cli, swarm: &SwarmName, bus: &ZenohBus, for_s: f64) -> Result<(u64, u64, bool)> {
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut signalled = false;
    let victim = RobotId(cli.victim);
    let key = Topic::GroundTruth(victim).key(swarm);
    let mut real = bus.subscribe(&key).await?;
    let [x, y, theta] = cli.pose[..] else { anyhow::bail!("--pose takes x,y,theta") };
    let mut made_up_from = GroundTruth {
        robot_id: victim,
        marker_id: cli.victim,
        camera_id: 0,
        incarnation: cli.incarnation,
        message_id: 0,
        stamp: Stamp::now_wall_clock(),
        pose: Pose2::new(x, y, theta),
        covariance: Covariance3::from_diagonal([1e-6, 1e-6, 1e-4])?,
    };
    let (mut copied, mut made_up, mut message_id) = (0u64, 0u64, 0u64);
    let end = tokio::time::Instant::now() + Duration::from_secs_f64(for_s);
    let mut tick = tokio::time::interval(Duration::from_millis(33));
    let mut heard_since_tick = false;
    // Made-up fixes carry the camera's clock as last heard, run on: a forger that copies the
    // camera's stamps does not give itself away by them.
    let mut last_heard: Option<(Stamp, tokio::time::Instant)> = None;
    loop {
        let fix = tokio::select! {
            _ = tokio::time::sleep_until(end) => break,
            _ = sigterm.recv() => { signalled = true; break }
            sample = real.recv() => {
                let Some(sample) = sample else { break };
                let Ok((_, Received::Swarm(SwarmMessage::GroundTruth(fix)))) = decode_on_key(swarm, &sample.key, &sample.payload)
                else { continue };
                if fix.incarnation == cli.incarnation {
                    continue; // our own, come back
                }
                heard_since_tick = true;
                last_heard = Some((fix.stamp, tokio::time::Instant::now()));
                made_up_from = fix.clone();
                copied += 1;
                fix
            }
            _ = tick.tick() => {
                if std::mem::take(&mut heard_since_tick) {
                    continue;
                }
                made_up += 1;
                made_up_from.stamp = match last_heard {
                    Some((stamp, at)) => Stamp(stamp.as_nanos() + at.elapsed().as_nanos() as u64),
                    None => Stamp::now_wall_clock(),
                };
                made_up_from.clone()
            }
        };
        let forged = GroundTruth {
            incarnation: cli.incarnation,
            message_id,
            pose: Pose2::new(fix.pose.x + cli.shift_m, fix.pose.y, fix.pose.theta),
            ..fix
        };
        message_id += 1;
        bus.publish(&key, SwarmMessage::from(forged).encode()?).await?;
    }
    Ok((copied, made_up, signalled))
}
