//! A rogue process on the swarm's keys, with real processes on loopback Zenoh: `swarm-sim serve`,
//! three `swarm-agent`s with the task, and `rogue-peer`. Once the task is done, the rogue
//! publishes malformed, oversized and spoofed-id messages on the probe, task, ground-truth,
//! emergency-stop and wheel-command keys. Nothing changes: no robot moves, the task stays done
//! under the same master and term, no emergency stop engages, no estimate moves, no process
//! crashes, and every agent's drop counters (and the simulator's) show exactly
//! what the rogue says it sent each of them.

use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use std::collections::BTreeMap;

use swarm_protocols::{decode_on_key, Bus, Pose2, Received, Subscriber, SwarmMessage, SwarmName};
use swarm_tests::swarm::{Swarm, Watch};

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");
const ROGUE: &str = env!("CARGO_BIN_EXE_rogue-peer");

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rogue_publisher_changes_nothing_and_every_drop_is_counted() {
    let name = format!("rogue{}", std::process::id());
    let mut swarm = Swarm::beside(BUS_PEER, &name).expect("the binaries are built");
    let bus = swarm.session().await.expect("bus");
    let mut watch = Watch::open(&bus, &name).await.expect("watch");
    let key_swarm = SwarmName::new(&name).expect("valid");
    for id in swarm.robots() {
        swarm.start_agent(id, false).expect("agent starts");
    }
    swarm.start_serve(120.0, &[]).expect("serve starts");
    let (master, term) = watch.until_done(Duration::from_secs(120)).await.expect("the task completes");
    let before = watch.settle(1.0).await.expect("truth");
    let estimates_before = latest_estimates(&bus, &key_swarm).await;
    eprintln!("task done by robot {master} in term {term} at {:.2} s: the rogue starts", watch.sim_s);

    let robots: Vec<String> = swarm.robots().iter().map(u32::to_string).collect();
    let mut rogue = Command::new(ROGUE);
    rogue.args(["--swarm", &name, "--robots", &robots.join(",")]);
    swarm.start("rogue", rogue).expect("the rogue starts");
    let done = swarm.wait_line("rogue", Duration::from_secs(60), |l| l.contains("\"done\"")).expect("the rogue ends");
    let expect: Value = serde_json::from_str::<Value>(&done).expect("JSON")["expect"].clone();
    eprintln!("the rogue's ledger: {expect}");
    let after = watch.settle(2.0).await.expect("truth");
    let estimates_after = latest_estimates(&bus, &key_swarm).await;

    // No robot moved.
    for (b, a) in before.robots.iter().zip(&after.robots) {
        let moved = (a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y);
        assert!(moved <= 0.003, "robot {} moved {moved} m", a.robot_id.0);
    }
    for id in swarm.robots() {
        let who = format!("robot {id}");
        let summary = swarm.stop(&format!("agent {id}")).expect("the agent is alive and stops cleanly");
        let counters = &summary["counters"];
        eprintln!("{who}: {counters}");
        for counter in ["malformed", "spoofed", "unknown_robot"] {
            let expected = expect[&who][counter].as_u64().unwrap_or(0);
            assert!(expected > 0, "{who}: the rogue sent no {counter} message");
            assert_eq!(counters[counter].as_u64(), Some(expected), "{who}: {counter} in {summary}");
        }
        let stale = expect[&who]["out_of_sequence"].as_u64().unwrap_or(0);
        assert!(counters["out_of_sequence"].as_u64().unwrap_or(0) >= stale, "{who}: {summary}");
        // The decoder's reasons add up and name the kinds sent.
        let dropped = counters["dropped"].as_object().expect("reasons");
        for reason in ["syntax", "not_an_object", "unsupported_version", "non_finite", "too_large", "key_id_mismatch"] {
            assert!(dropped.get(reason).and_then(Value::as_u64).unwrap_or(0) > 0, "{who}: no {reason} in {dropped:?}");
        }
        assert_eq!(summary["task"]["done"], true, "{summary}");
        assert_eq!(summary["task"]["master"], master, "{summary}");
        assert_eq!(summary["task"]["term"], term, "{summary}");
        assert_eq!(summary["estopped"], false, "{summary}");
        // The estimate did not jump: the robot stood still, so must its estimate.
        let (b, a) = (estimates_before.get(&id).expect("a probe before"), estimates_after.get(&id).expect("after"));
        let jump = (a.x - b.x).hypot(a.y - b.y);
        eprintln!("{who}: estimate moved {:.2} mm during the attack", jump * 1e3);
        assert!(jump <= 0.003, "{who}: the estimate moved {jump} m: {summary}");
    }
    let serve = swarm.stop("serve").expect("serve is alive and stops cleanly");
    assert_eq!(serve["commands_malformed"], expect["serve"]["commands_malformed"], "{serve}");
    assert_eq!(serve["contacts"], 0, "{serve}");
    let _ = bus.close().await;
}

/// The latest probe of each robot over the next 300 ms (a subscription of its own, dropped after:
/// one left unread would fill up and stall the session's other subscriptions).
async fn latest_estimates<B: Bus>(bus: &B, swarm: &SwarmName) -> BTreeMap<u32, Pose2> {
    let mut probes = bus.subscribe(&swarm_protocols::Pattern::AllProbes.key_expr(swarm)).await.expect("probes");
    let mut latest = BTreeMap::new();
    let until = tokio::time::Instant::now() + Duration::from_millis(300);
    while let Ok(Some(sample)) = tokio::time::timeout_at(until, probes.recv()).await {
        if let Ok((_, Received::Swarm(SwarmMessage::Probe(p)))) = decode_on_key(swarm, &sample.key, &sample.payload) {
            latest.insert(p.robot_id.0, p.pose);
        }
    }
    latest
}
