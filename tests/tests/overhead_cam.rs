//! `overhead-cam run --source sim` against `swarm-sim serve`, with a separate subscriber
//! process (`bus-peer echo`), all on loopback Zenoh: the camera renders frames from the
//! simulator's true poses, registers itself from the floor anchors with the calibration file
//! (never the renderer's numbers), and the ground truth arriving over Zenoh matches the true
//! poses at its capture stamp within millimetres, for every robot, at camera rate.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_protocols::{decode_on_key, Pose2, Received, RobotId, SimMessage, SwarmMessage, SwarmName};
use swarm_tests::process::TestChild;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");

/// A workspace binary, built by `cargo build --workspace` next to this crate's.
fn binary(name: &str) -> PathBuf {
    let path = PathBuf::from(BUS_PEER).with_file_name(name);
    assert!(path.exists(), "{} is missing: build the workspace first (scripts/test.sh does)", path.display());
    path
}

fn config_file() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/overhead-cam.example.toml")
}

const DURATION_S: f64 = 16.0;
/// The sim clock runs at half real time: the camera renders and detects 30 frames per second of
/// sim time, 1280×720 each, which a slow two-core machine does not keep up with in real time
/// (docs/PERFORMANCE.md has the frame rates measured).
const RATE: f64 = 0.5;

#[test]
fn ground_truth_over_zenoh_matches_the_true_poses() {
    let swarm_name = "camtest";
    let swarm = SwarmName::new(swarm_name).expect("valid");
    let (sim_endpoint, cam_endpoint) =
        (free_loopback_endpoint().expect("port"), free_loopback_endpoint().expect("port"));

    // The camera first: it waits for the simulator's poses to render and register.
    let mut cam_command = Command::new(binary("overhead-cam"));
    cam_command.args(["run", "--config"]).arg(config_file()).args([
        "--source",
        "sim",
        "--swarm",
        swarm_name,
        "--listen",
        &cam_endpoint,
    ]);
    let mut cam = TestChild::spawn("overhead-cam", cam_command).expect("overhead-cam starts");

    let mut echo_command = Command::new(BUS_PEER);
    echo_command.args([
        "--swarm",
        swarm_name,
        "echo",
        "--key",
        &format!("swarm/{swarm_name}/groundtruth/*"),
        "--key",
        &format!("sim/{swarm_name}/truth"),
        "--duration-s",
        &(DURATION_S / RATE + 20.0).to_string(),
        "--connect",
        &cam_endpoint,
        "--listen",
        &sim_endpoint,
    ]);
    let echo = TestChild::spawn("bus-peer echo", echo_command).expect("echo starts");
    echo.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("echo ready");

    let mut sim_command = Command::new(binary("swarm-sim"));
    sim_command.args([
        "serve",
        "--swarm",
        swarm_name,
        "--drive",
        "figure-eight",
        "--max-speed-m-s",
        "0.3",
        "--duration-s",
        &DURATION_S.to_string(),
        "--rate",
        &RATE.to_string(),
        "--connect",
        &sim_endpoint,
        "--connect",
        &cam_endpoint,
    ]);
    let mut sim = TestChild::spawn("swarm-sim serve", sim_command).expect("swarm-sim starts");

    let ready = cam.wait_line(Duration::from_secs(60), |l| l.contains("\"ready\"")).expect("the camera registers");
    let ready: Value = serde_json::from_str(&ready).expect("JSON");
    assert!(ready["anchors"].as_u64().expect("count") >= 4, "{ready}");
    assert!(ready["registration_rms_px"].as_f64().expect("rms") < 0.5, "{ready}");

    // Collect until the simulator's last pose.
    let mut truths: HashMap<u64, HashMap<u32, Pose2>> = HashMap::new();
    let mut ground_truth = Vec::new();
    let mut last_truth_s = 0.0;
    while last_truth_s < DURATION_S - 0.2 {
        let line = echo.wait_line(Duration::from_secs(30), |l| l.contains("\"sample\"")).expect("samples keep coming");
        let sample: Value = serde_json::from_str(&line).expect("JSON");
        let key = sample["key"].as_str().expect("key");
        let payload = sample["payload"].as_str().expect("payload");
        match decode_on_key(&swarm, key, payload.as_bytes()).expect("valid messages on the swarm's keys") {
            (_, Received::Sim(SimMessage::TruePoses(t))) => {
                last_truth_s = t.stamp.as_secs_f64();
                truths.insert(t.stamp.0, t.robots.iter().map(|r| (r.robot_id.0, r.pose)).collect());
            }
            (_, Received::Swarm(SwarmMessage::GroundTruth(g))) => ground_truth.push(g),
            other => panic!("unexpected {other:?}"),
        }
    }
    sim.wait_exit(Duration::from_secs(30)).expect("serve stops at its duration");
    cam.signal(libc::SIGTERM).expect("signal");
    let stopped = cam.wait_line(Duration::from_secs(20), |l| l.contains("\"stopped\"")).expect("summary");
    let stopped: Value = serde_json::from_str(&stopped).expect("JSON");
    assert_eq!(stopped["reason"], "SIGTERM", "{stopped}");
    assert!(cam.wait_exit(Duration::from_secs(10)).expect("exits").success());

    // Every robot, at about the camera's rate once registered (30 frames/s of sim time).
    let mut per_robot: HashMap<RobotId, usize> = HashMap::new();
    let (mut worst_position, mut worst_heading, mut matched) = (0.0f64, 0.0f64, 0);
    let mut normalized = Vec::new();
    for g in &ground_truth {
        *per_robot.entry(g.robot_id).or_default() += 1;
        // Frames are rendered from one true-poses message and carry its stamp.
        let truth =
            truths.get(&g.stamp.0).and_then(|t| t.get(&g.robot_id.0)).expect("a true pose at the capture stamp");
        let error = (g.pose.x - truth.x).hypot(g.pose.y - truth.y);
        let heading = swarm_protocols::wrap_angle(g.pose.theta - truth.theta);
        worst_position = worst_position.max(error);
        worst_heading = worst_heading.max(heading.abs());
        let sigma = ((g.covariance.get(0, 0) + g.covariance.get(1, 1)) / 2.0).sqrt();
        normalized.push(error / sigma);
        matched += 1;
    }
    assert_eq!(per_robot.len(), 3, "{per_robot:?}");
    for (robot, count) in &per_robot {
        assert!(*count as f64 >= 0.8 * 30.0 * (DURATION_S - 4.0), "robot {robot:?}: {count} ground truths");
    }
    assert!(worst_position < 0.004, "worst position error {worst_position} m over {matched}");
    assert!(worst_heading.to_degrees() < 0.6, "worst heading error {}°", worst_heading.to_degrees());
    // The covariance is honest: errors mostly within 3 σ.
    let within = normalized.iter().filter(|&&n| n < 3.0).count() as f64 / normalized.len() as f64;
    assert!(within > 0.95, "only {within} of errors within 3σ");
    let stats = &stopped["stats"];
    // A misread of an id no robot has is ignored and counted (seen: one in ~500 frames); a
    // misread that took a robot's id would have shown in the position check above.
    let frames = stats["frames"].as_u64().expect("frames");
    assert!(stats["unknown_id"].as_u64().expect("count") * 100 <= frames, "{stopped}");
    assert_eq!(stats["gated"], 0, "{stopped}");
}
