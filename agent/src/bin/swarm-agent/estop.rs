//! `swarm-agent estop`: the emergency stop from the command line. Publishes `estop` on
//! `swarm/{swarm}/estop/engage` (or `…/release`) a few times (a lost message must not leave a robot driving) and exits.

use std::time::Duration;

use anyhow::{Context, Result};
use swarm_protocols::bus::zenoh::ZenohBus;
use swarm_protocols::bus::zenoh_args::ZenohArgs;
use swarm_protocols::{
    incarnation_at, Bus, Estop, EstopAction, MessageCounter, RobotId, Stamp, SwarmMessage, SwarmName, Topic,
};

/// Options of `estop`.
#[derive(Debug, clap::Args)]
pub struct EstopArgs {
    /// Release the stop instead of engaging it.
    #[arg(long)]
    release: bool,
    /// Swarm name used in every key.
    #[arg(long, default_value = "swarm")]
    swarm: String,
    /// The id this tool signs with (0: an operator).
    #[arg(long, default_value_t = 0)]
    sender: u32,
    /// Copies sent, 20 ms apart.
    #[arg(long, default_value_t = 5)]
    repeat: u32,
    /// Wait this long for the Zenoh session to reach its peers before sending, milliseconds.
    #[arg(long, default_value_t = 300)]
    settle_ms: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

pub fn run(args: &EstopArgs) -> Result<()> {
    let swarm = SwarmName::new(&args.swarm).context("--swarm")?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    runtime.block_on(async {
        let bus = ZenohBus::open(&args.zenoh.to_config()).await.context("opening the Zenoh session")?;
        tokio::time::sleep(Duration::from_millis(args.settle_ms)).await;
        let mut counter = MessageCounter::new(incarnation_at(Stamp::now_wall_clock()));
        let key = Topic::Estop(EstopAction::of(!args.release)).key(&swarm);
        for _ in 0..args.repeat.max(1) {
            let message = Estop {
                robot_id: RobotId(args.sender),
                incarnation: counter.incarnation(),
                message_id: counter.next_id(),
                stamp: Stamp::now_wall_clock(),
                engaged: !args.release,
            };
            bus.publish(&key, SwarmMessage::from(message).encode()?).await?;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        println!("{}", serde_json::json!({"event": if args.release { "released" } else { "engaged" }, "key": key, "copies": args.repeat.max(1)}));
        bus.close().await?;
        Ok(())
    })
}
