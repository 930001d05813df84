//! `swarm-agent` against `swarm-sim serve`, both real processes on loopback Zenoh: while the
//! robot drives a figure eight, the agent's probes (wheel and LiDAR odometry fused, no overhead
//! camera) track the simulator's truth, at the configured rate of sim time, with its liveliness
//! token up while it runs and a clean summary on SIGTERM. On the `datasheet` profile (the
//! default: the robot's true build off the configured one, the S3's errors) within 25 mm; on
//! `ideal`, the regression baseline, within 1 cm.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig};
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_protocols::{
    decode_on_key, Bus, Pose2, Received, RobotId, SimMessage, Stamp, Subscriber, SwarmMessage, SwarmName, Topic,
};
use swarm_robot::se2;
use swarm_tests::liveliness::wait_for;
use swarm_tests::process::TestChild;

const SWARM_SIM: &str = env!("CARGO_BIN_EXE_swarm-sim");

/// The agent binary, built by `cargo build --workspace` next to this crate's binaries.
fn swarm_agent() -> PathBuf {
    let path = PathBuf::from(SWARM_SIM).with_file_name("swarm-agent");
    assert!(
        path.exists(),
        "{} is missing: build the workspace first (cargo build --workspace --all-targets, as scripts/test.sh does)",
        path.display()
    );
    path
}

/// Sim seconds the robots hold still while the agent comes up, then drive.
const HOLD_S: f64 = 2.0;
const DURATION_S: f64 = 22.0;

/// The worst probe error over the datasheet run, metres: measured 16.2 and 16.4 mm (the robot's
/// build is fixed, so the figure repeats); the bound is 1.5 times that.
const DATASHEET_BOUND_M: f64 = 0.025;
/// On the ideal profile the agent's model is the simulator's.
const IDEAL_BOUND_M: f64 = 0.01;

/// One after the other: two runs at once would share two cores four ways at real time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn probes_track_the_truth_on_the_datasheet_and_ideal_profiles() {
    track("datasheet", "agenttrackds", DATASHEET_BOUND_M).await;
    track("ideal", "agenttrack", IDEAL_BOUND_M).await;
}

async fn track(profile: &str, swarm_name: &str, bound_m: f64) {
    let swarm = SwarmName::new(swarm_name).expect("valid");
    let (sim_endpoint, agent_endpoint) =
        (free_loopback_endpoint().expect("a port"), free_loopback_endpoint().expect("a port"));

    // The agent first, so that it hears the simulator from its first message.
    let mut agent_command = Command::new(swarm_agent());
    agent_command.args([
        "--id",
        "1",
        "--hardware",
        "sim",
        "--swarm",
        swarm_name,
        "--start-pose=-0.75,-0.45,0",
        "--listen",
        &agent_endpoint,
    ]);
    let mut agent = TestChild::spawn("swarm-agent", agent_command).expect("swarm-agent starts");
    agent.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("agent says ready");

    let bus = ZenohBus::open(&ZenohConfig::loopback(&[], std::slice::from_ref(&agent_endpoint))).await.expect("bus");
    let mut alive = bus.watch_liveliness(&format!("swarm/{swarm_name}/alive/*")).await.expect("watch");
    wait_for(&mut alive, &Topic::Alive(RobotId(1)).key(&swarm), true, Duration::from_secs(10))
        .await
        .expect("the agent's liveliness token");
    let mut probes = bus.subscribe(&Topic::Probe(RobotId(1)).key(&swarm)).await.expect("subscribe probes");
    let mut truth = bus.subscribe(&Topic::SimTruth.key(&swarm)).await.expect("subscribe truth");

    let mut sim_command = Command::new(SWARM_SIM);
    sim_command.args([
        "serve",
        "--swarm",
        swarm_name,
        "--profile",
        profile,
        "--rate",
        "1",
        "--drive",
        "figure-eight",
        "--max-speed-m-s",
        "0.3",
        "--drive-after-s",
        &HOLD_S.to_string(),
        "--duration-s",
        &DURATION_S.to_string(),
        "--listen",
        &sim_endpoint,
        "--connect",
        &agent_endpoint,
    ]);
    let mut sim = TestChild::spawn("swarm-sim serve", sim_command).expect("swarm-sim starts");
    sim.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("serve says ready");

    let mut estimates: Vec<(Stamp, Pose2)> = Vec::new();
    let mut true_poses: Vec<(Stamp, Pose2)> = Vec::new();
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(DURATION_S * 3.0 + 30.0);
    let mut last_truth = Stamp(0);
    while last_truth.as_secs_f64() < DURATION_S - 0.1 {
        let sample = tokio::select! {
            s = probes.recv() => s,
            s = truth.recv() => s,
            _ = tokio::time::sleep_until(deadline) => panic!("the run did not finish in time (truth up to {last_truth:?})"),
        };
        let sample = sample.expect("the session stays open");
        match decode_on_key(&swarm, &sample.key, &sample.payload).expect("valid messages") {
            (_, Received::Swarm(SwarmMessage::Probe(p))) => {
                assert_eq!(p.robot_id, RobotId(1));
                estimates.push((p.stamp, p.pose));
            }
            (_, Received::Sim(SimMessage::TruePoses(t))) => {
                last_truth = t.stamp;
                let pose = t.robots.iter().find(|r| r.robot_id == RobotId(1)).expect("robot 1").pose;
                true_poses.push((t.stamp, pose));
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    sim.wait_exit(Duration::from_secs(30)).expect("serve stops at its duration");

    // Probes at 20 Hz of sim time.
    let span = estimates.last().expect("probes").0.seconds_since(estimates[0].0);
    assert!(span > DURATION_S - 3.0, "probes cover {span} s");
    let rate = (estimates.len() - 1) as f64 / span;
    assert!((rate - 20.0).abs() < 2.0, "probe rate {rate} Hz");

    // Every probe within the bound of the truth at its stamp, and the robot really drove.
    let mut worst = (0.0f64, Stamp(0));
    let mut driven = 0.0;
    for pair in true_poses.windows(2) {
        driven += (pair[1].1.x - pair[0].1.x).hypot(pair[1].1.y - pair[0].1.y);
    }
    for (stamp, pose) in &estimates {
        let Some(i) = true_poses.iter().rposition(|(t, _)| t <= stamp) else { continue };
        let Some(next) = true_poses.get(i + 1) else { continue };
        let (t0, p0) = true_poses[i];
        let at = se2::interpolate(&p0, &next.1, stamp.seconds_since(t0) / next.0.seconds_since(t0));
        let error = (pose.x - at.x).hypot(pose.y - at.y);
        if error > worst.0 {
            worst = (error, *stamp);
        }
    }
    assert!(driven > 2.0, "the robot drove {driven} m");
    eprintln!("{profile}: worst probe error {:.4} m at {:?} ({} probes)", worst.0, worst.1, estimates.len());
    assert!(
        worst.0 <= bound_m,
        "{profile}: worst probe error {:.4} m at {:?} ({} probes)",
        worst.0,
        worst.1,
        estimates.len()
    );

    agent.signal(libc::SIGTERM).expect("signal");
    let summary = agent.wait_line(Duration::from_secs(10), |l| l.contains("\"stopped\"")).expect("summary");
    let summary: Value = serde_json::from_str(&summary).expect("JSON");
    assert_eq!(summary["reason"], "SIGTERM");
    let counters = &summary["counters"];
    // A realistic S3 turns at 10 Hz ± its wander, so 22 s hold 190 scans or more on any profile.
    assert!(counters["scans"].as_u64().expect("count") >= 190, "{counters}");
    // LiDAR and wheel odometry took everything; the filter's gate may refuse the odd scan.
    assert_eq!(counters["scans_refused"], 0, "{counters}");
    assert_eq!(counters["wheel_readings_refused"], 0, "{counters}");
    assert_eq!(counters["wheel_readings_not_fused"], 0, "{counters}");
    // On ideal 4 at most; on datasheet 10 in one of four runs (the others 4 or fewer): the gate
    // refuses more of the realistic S3's scans.
    let not_fused_limit = if profile == "ideal" { 4 } else { 20 };
    assert!(counters["scans_not_fused"].as_u64().expect("count") <= not_fused_limit, "{profile}: {counters}");
    assert!(agent.wait_exit(Duration::from_secs(10)).expect("exits").success());
}
