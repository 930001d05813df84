//! A rogue on the swarm's keys, for the multi-process robustness test: it waits for the robots'
//! liveliness tokens, then publishes malformed payloads (garbage, not an object, a future
//! version, NaN, a negative variance, a kind the key does not carry), oversized ones, and
//! messages that lie about their sender (a payload id that is not the key's, a robot's own id
//! under an old incarnation, a robot outside the swarm, a release on the engage key), a few
//! milliseconds apart. It prints
//! what each receiver should have counted: `{"event":"done","expect":{"robot 1":{"malformed":…,
//! "spoofed":…,…},…,"serve":{"commands_malformed":…}}}`.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use serde_json::json;
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::bus::zenoh_args::ZenohArgs;
use swarm_protocols::{
    Bus, Covariance3, Estop, EstopAction, GroundTruth, Liveliness, LivelinessWatcher, Pattern, Point2, Pose2,
    PoseSource, Probe, RobotId, Stamp, SwarmMessage, SwarmName, Task, Topic, SIM_PAYLOAD_LIMIT_BYTES,
    SWARM_PAYLOAD_LIMIT_BYTES,
};

#[derive(Parser)]
#[command(about = "Publishes malformed, oversized and spoofed messages on a swarm's keys")]
struct Cli {
    /// Swarm name used in every key.
    #[arg(long)]
    swarm: String,
    /// The swarm's robots (comma separated): their keys are attacked.
    #[arg(long, value_delimiter = ',', required = true)]
    robots: Vec<u32>,
    /// A robot id outside the swarm, to publish as.
    #[arg(long, default_value_t = 99)]
    outsider: u32,
    /// Pause between two messages, milliseconds.
    #[arg(long, default_value_t = 5)]
    gap_ms: u64,
    /// Give up waiting for the robots' tokens after this many seconds.
    #[arg(long, default_value_t = 30)]
    timeout_s: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// Who hears a key, and what each of them counts for a payload on it.
struct Ledger {
    robots: Vec<u32>,
    expect: BTreeMap<String, BTreeMap<&'static str, u64>>,
}

impl Ledger {
    fn count(&mut self, who: &str, counter: &'static str) {
        *self.expect.entry(who.to_owned()).or_default().entry(counter).or_default() += 1;
    }

    /// Every agent hears probe, task and estop keys (with the task configured).
    fn everyone(&mut self, counter: &'static str) {
        for id in self.robots.clone() {
            self.count(&format!("robot {id}"), counter);
        }
    }
}

fn probe(id: u32, incarnation: u64, message_id: u64) -> Result<Probe> {
    Ok(Probe {
        robot_id: RobotId(id),
        incarnation,
        message_id,
        stamp: Stamp(1_000_000_000),
        pose: Pose2::new(0.9, -0.6, 3.0),
        covariance: Covariance3::from_diagonal([1e-4, 1e-4, 1e-3])?,
        source: PoseSource::Fused,
    })
}

/// A valid payload with one number replaced by `replacement` (NaN, a negative variance).
fn with_number(payload: &[u8], from: &str, replacement: &str) -> Result<Vec<u8>> {
    let text = std::str::from_utf8(payload)?;
    if !text.contains(from) {
        bail!("{from} is not in {text}");
    }
    Ok(text.replacen(from, replacement, 1).into_bytes())
}

#[tokio::main]
async fn main() -> Result<()> {
    let cli = Cli::parse();
    let swarm = SwarmName::new(&cli.swarm).context("--swarm")?;
    let bus = ZenohBus::open(&cli.zenoh.to_config()).await.context("opening the Zenoh session")?;
    let mut alive = bus.watch_liveliness(&Pattern::AllAlive.key_expr(&swarm)).await?;
    let mut waiting: BTreeSet<String> = cli.robots.iter().map(|&id| Topic::Alive(RobotId(id)).key(&swarm)).collect();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(cli.timeout_s);
    while !waiting.is_empty() {
        match tokio::time::timeout_at(deadline, alive.recv()).await {
            Ok(Some(Liveliness::Alive(key))) => {
                waiting.remove(&key);
            }
            Ok(Some(_)) => {}
            Ok(None) => bail!("the Zenoh session closed"),
            Err(_) => bail!("robots not seen within {} s: {waiting:?}", cli.timeout_s),
        }
    }
    println!("{}", json!({"event": "ready", "zenoh_id": bus.id()}));

    let mut ledger = Ledger { robots: cli.robots.clone(), expect: BTreeMap::new() };
    let mut sent: Vec<(String, Vec<u8>)> = Vec::new();
    let valid_probe = SwarmMessage::Probe(probe(cli.robots[0], 1, 0)?).encode()?;
    let swarm_garbage: Vec<Vec<u8>> = vec![
        b"\x00\xff not json at all".to_vec(),
        b"[1, 2, 3]".to_vec(),
        with_number(&valid_probe, "\"v\":3", "\"v\":4")?,
        with_number(&valid_probe, "0.9", "NaN")?,
        with_number(&valid_probe, "0.0001", "-0.0001")?,
        vec![b' '; SWARM_PAYLOAD_LIMIT_BYTES + 1],
    ];
    // Malformed on every robot's probe and task keys, and on the emergency stop's.
    for &id in &cli.robots {
        for key in [Topic::Probe(RobotId(id)).key(&swarm), Topic::Task(RobotId(id)).key(&swarm)] {
            for payload in &swarm_garbage {
                sent.push((key.clone(), payload.clone()));
                ledger.everyone("malformed");
            }
        }
        // A probe where task messages go: a kind the key does not carry.
        sent.push((Topic::Task(RobotId(id)).key(&swarm), SwarmMessage::Probe(probe(id, 1, 0)?).encode()?));
        ledger.everyone("malformed");
        // Only robot `id` hears its ground-truth key.
        for payload in &swarm_garbage {
            sent.push((Topic::GroundTruth(RobotId(id)).key(&swarm), payload.clone()));
            ledger.count(&format!("robot {id}"), "malformed");
        }
        // The simulator hears the wheel-command keys.
        for payload in [b"{\"v\":3,\"kind\":\"wheel_commands\"}".to_vec(), vec![b'x'; SIM_PAYLOAD_LIMIT_BYTES + 1]] {
            sent.push((Topic::SimCommand(RobotId(id)).key(&swarm), payload));
            ledger.count("serve", "commands_malformed");
        }
    }
    for payload in &swarm_garbage {
        sent.push((Topic::Estop(EstopAction::Engage).key(&swarm), payload.clone()));
        ledger.everyone("malformed");
    }
    // Lies about the sender.
    let object = Point2::new(-0.5, 0.5);
    for (i, &id) in cli.robots.iter().enumerate() {
        let other = cli.robots[(i + 1) % cli.robots.len()];
        // The next robot's probe on this robot's key; a candidacy for a far term likewise.
        sent.push((Topic::Probe(RobotId(id)).key(&swarm), SwarmMessage::Probe(probe(other, 1, 0)?).encode()?));
        ledger.everyone("spoofed");
        let task =
            Task { robot_id: RobotId(other), incarnation: 1, message_id: 0, term: 1_000, stamp: Stamp(0), object };
        sent.push((Topic::Task(RobotId(id)).key(&swarm), SwarmMessage::Task(task).encode()?));
        ledger.everyone("spoofed");
        // Ground truth of another robot on this robot's key.
        let truth = GroundTruth {
            robot_id: RobotId(other),
            marker_id: other,
            camera_id: 0,
            incarnation: 1,
            message_id: 0,
            stamp: Stamp(0),
            pose: Pose2::new(0.0, 0.0, 0.0),
            covariance: Covariance3::from_diagonal([1e-6; 3])?,
        };
        sent.push((Topic::GroundTruth(RobotId(id)).key(&swarm), SwarmMessage::GroundTruth(truth).encode()?));
        ledger.count(&format!("robot {id}"), "spoofed");
        // This robot's own id under an old incarnation: the robot itself knows it did not send
        // it, the others see an incarnation older than the one they follow.
        sent.push((Topic::Probe(RobotId(id)).key(&swarm), SwarmMessage::Probe(probe(id, 1, 5)?).encode()?));
        for &hearer in &cli.robots {
            let counter = if hearer == id { "spoofed" } else { "out_of_sequence" };
            ledger.count(&format!("robot {hearer}"), counter);
        }
    }
    // A robot outside the swarm: its probe and its candidacy.
    let outsider = RobotId(cli.outsider);
    sent.push((Topic::Probe(outsider).key(&swarm), SwarmMessage::Probe(probe(cli.outsider, 1, 0)?).encode()?));
    ledger.everyone("unknown_robot");
    let task = Task { robot_id: outsider, incarnation: 1, message_id: 0, term: 1_000, stamp: Stamp(0), object };
    sent.push((Topic::Task(outsider).key(&swarm), SwarmMessage::Task(task).encode()?));
    ledger.everyone("unknown_robot");

    // A release on the engage key (the key is what an access-control policy judges).
    let release = Estop { robot_id: RobotId(0), incarnation: 1, message_id: 0, stamp: Stamp(0), engaged: false };
    sent.push((Topic::Estop(EstopAction::Engage).key(&swarm), SwarmMessage::Estop(release).encode()?));
    ledger.everyone("spoofed");

    for (key, payload) in &sent {
        bus.publish(key, payload.clone()).await.with_context(|| format!("publishing on {key}"))?;
        tokio::time::sleep(Duration::from_millis(cli.gap_ms)).await;
    }
    // Let the last ones leave before the session closes.
    tokio::time::sleep(Duration::from_millis(500)).await;
    println!("{}", json!({"event": "done", "published": sent.len(), "expect": ledger.expect}));
    bus.close().await?;
    Ok(())
}
