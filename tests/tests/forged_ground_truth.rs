//! A forged overhead camera during the task, with real processes on loopback: `swarm-sim serve`,
//! `overhead-cam --source sim`, three agents that start from the camera, and a forger that copies
//! the camera's fixes of robot 1, shifts them 10 cm and republishes them with the camera's own
//! stamps under a fresh incarnation, newer than the camera's, as a process started after it
//! would have (it makes fixes up when it hears none).
//!
//! - Open swarm: the alarm fires (two sources as camera 0), robot 1's filter is never started
//!   again from the forged fixes, and robot 1 ends within 5 mm of its formation slot.
//! - Secure swarm: the forger, without a certificate, cannot connect; nothing it sends arrives
//!   anywhere (no alarm, no contested fix at any agent, nothing at the test's own session), and
//!   robot 1 ends within 5 mm of its slot.

use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::{Bus, Pattern, Pose2, RobotId, SwarmMessage, SwarmName};
use swarm_tests::swarm::{Seen, Swarm, Watch};
use swarm_tests::witness::Witness;

const FORGER: &str = env!("CARGO_BIN_EXE_forger");
const VICTIM: u32 = 1;
/// How far robot 1 may end from its slot, metres.
const SLOT_M: f64 = 0.005;
/// The two runs, one at a time: each is seven processes with a camera rendering frames.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Runs the task with the forger beside it; returns each agent's summary, robot 1's distance
/// from its slot at the end, the forger's last line and the forged fixes the test's session got.
/// The forger's incarnation is a second newer than anything started before it.
async fn run(secure: bool) -> (Vec<Value>, f64, Value, u64) {
    let _one = ONE_AT_A_TIME.lock().await;
    let name = format!("forged{}{}", if secure { "s" } else { "o" }, std::process::id());
    let mut swarm = if secure { Swarm::beside_secure(FORGER, &name) } else { Swarm::beside(FORGER, &name) }
        .expect("the binaries are built");
    let key_swarm = SwarmName::new(&name).expect("valid");
    let bus = swarm.session().await.expect("the test's session");
    let mut watch = Watch::open(&bus, &name).await.expect("watch");
    let forged_incarnation = swarm_protocols::Stamp::now_wall_clock().as_nanos() + 1_000_000_000;
    let fixes = bus.subscribe(&Pattern::AllGroundTruth.key_expr(&key_swarm)).await.expect("fixes");
    let witness = Witness::start(fixes, key_swarm.clone(), forged_incarnation);
    swarm.start_camera().expect("the camera starts");
    for id in swarm.robots() {
        swarm.start_agent(id, true).expect("the agent starts");
    }
    swarm.start_serve_at(0.5, 200.0, &[]).expect("serve starts");

    // The forger: with the swarm's keys it would be a member; here it has none.
    let mut forger = Command::new(FORGER);
    forger.args(["--swarm", &name, "--robots", "1,2,3", "--victim", &VICTIM.to_string(), "--wait-s", "3"]);
    forger.args(["--incarnation", &forged_incarnation.to_string(), "--ground-truth-for-s", "120", "--shift-m", "0.1"]);
    forger.arg("--pose=-0.75,-0.45,0");
    if secure {
        forger.arg("--zenoh-config").arg(swarm.no_certificate_config().expect("written"));
        for endpoint in swarm.endpoints() {
            forger.args(["--connect", &endpoint]);
        }
        swarm.start_unlisted("forger", forger).expect("the forger starts");
    } else {
        swarm.start("forger", forger).expect("the forger starts");
    }

    // The task, and robot 1's slot: the last waypoint of its path in the last plan.
    let mut slot: Option<Pose2> = None;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(240);
    loop {
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        match watch.next(left).await.expect("the task goes on") {
            Seen::Task(SwarmMessage::PathFollowing(plan)) => {
                if let Some(path) = plan.paths.iter().find(|p| p.robot_id == RobotId(VICTIM)) {
                    slot = path.waypoints.last().copied();
                }
            }
            Seen::Task(SwarmMessage::TaskDone(_)) => break,
            _ => {}
        }
    }
    let truth = watch.settle(3.0).await.expect("truth");
    let slot = slot.expect("robot 1 was given a path");
    let at = truth.robots.iter().find(|r| r.robot_id == RobotId(VICTIM)).expect("robot 1").pose;
    let off = (at.x - slot.x).hypot(at.y - slot.y);
    eprintln!("robot 1 ends {:.2} mm from its slot ({secure:?} swarm)", off * 1e3);
    let done = swarm.stop("forger").unwrap_or_else(|e| panic!("the forger: {e}"));
    let mut summaries = Vec::new();
    for id in swarm.robots() {
        let summary = swarm.stop(&format!("agent {id}")).expect("the agent stops cleanly");
        eprintln!("robot {id}: {}", summary["counters"]);
        summaries.push(summary);
    }
    let forged_seen: u32 = witness.forgeries(0.0).await.values().sum();
    (summaries, off, done, u64::from(forged_seen))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_an_open_swarm_the_forged_camera_raises_the_alarm_and_moves_no_robot() {
    let (summaries, off, forger, _) = run(false).await;
    eprintln!("forger: {forger}");
    // Measured 281–289 copied, 815–862 contested fixes (docs/ACCURACY.md): bounds at half.
    assert!(forger["copied"].as_u64().unwrap_or(0) > 140, "the forger copied the camera: {forger}");
    let robot1 = &summaries[0];
    assert!(robot1["counters"]["two_sources"].as_u64().unwrap_or(0) >= 1, "no alarm: {robot1}");
    assert!(robot1["counters"]["contested_fixes"].as_u64().unwrap_or(0) > 400, "{robot1}");
    assert_eq!(robot1["fusion_accepted"]["refounded"], 0, "started again from the forger: {robot1}");
    assert!(off <= SLOT_M, "robot 1 ends {off} m from its slot");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_a_secure_swarm_the_forger_cannot_connect_and_nothing_it_sends_arrives() {
    let (summaries, off, forger, forged_seen) = run(true).await;
    eprintln!("forger: {forger}");
    assert_eq!(forger["peers"], 0, "the forger linked to someone: {forger}");
    assert_eq!(forger["copied"], 0, "the forger heard the camera: {forger}");
    // Measured 464–478 made up: the bound at half.
    assert!(forger["made_up"].as_u64().unwrap_or(0) > 230, "the forger sent: {forger}");
    assert_eq!(forged_seen, 0, "forged fixes reached the test's session");
    for summary in &summaries {
        for counter in ["two_sources", "contested_fixes", "spoofed", "out_of_sequence"] {
            assert_eq!(summary["counters"][counter], 0, "{counter}: {summary}");
        }
        assert_eq!(summary["fusion_accepted"]["refounded"], 0, "{summary}");
    }
    assert!(off <= SLOT_M, "robot 1 ends {off} m from its slot");
}
