//! `overhead-cam run` on its file sources: frames written by `overhead-cam render-frames` (the
//! robots circling, true poses in truth.jsonl) played from a folder and from an MJPG video. A
//! separate subscriber process receives the ground truth over loopback Zenoh; every pose lies
//! on its robot's true path, and the service reports every frame it was given.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_protocols::{decode_on_key, Received, SwarmMessage, SwarmName};
use swarm_tests::process::TestChild;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");
const FRAMES: usize = 45;

fn overhead_cam() -> PathBuf {
    let path = PathBuf::from(BUS_PEER).with_file_name("overhead-cam");
    assert!(path.exists(), "{} is missing: build the workspace first (scripts/test.sh does)", path.display());
    path
}

fn config_file() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/overhead-cam.example.toml")
}

/// Distance from (x, y) to the polyline through `path`.
fn distance_to_path(path: &[(f64, f64)], x: f64, y: f64) -> f64 {
    path.windows(2)
        .map(|w| {
            let ((ax, ay), (bx, by)) = (w[0], w[1]);
            let (dx, dy) = (bx - ax, by - ay);
            let t = (((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy).max(1e-18)).clamp(0.0, 1.0);
            (x - ax - t * dx).hypot(y - ay - t * dy)
        })
        .fold(f64::INFINITY, f64::min)
}

fn run_source(source: &str, swarm_name: &str) -> (Value, Vec<swarm_protocols::GroundTruth>) {
    let swarm = SwarmName::new(swarm_name).expect("valid");
    let endpoint = free_loopback_endpoint().expect("port");
    let mut echo_command = Command::new(BUS_PEER);
    echo_command.args([
        "--swarm",
        swarm_name,
        "echo",
        "--key",
        &format!("swarm/{swarm_name}/groundtruth/*"),
        "--duration-s",
        "60",
        "--listen",
        &endpoint,
    ]);
    let echo = TestChild::spawn("bus-peer echo", echo_command).expect("echo starts");
    echo.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("echo ready");
    // Let the subscription settle before the camera starts publishing.
    let mut cam_command = Command::new(overhead_cam());
    cam_command.args(["run", "--config"]).arg(config_file()).args([
        "--source",
        source,
        "--swarm",
        swarm_name,
        "--connect",
        &endpoint,
    ]);
    let mut cam = TestChild::spawn("overhead-cam", cam_command).expect("overhead-cam starts");
    let stopped = cam
        .wait_line(Duration::from_secs(60), |l| l.contains("\"stopped\""))
        .expect("the source ends and the service stops");
    assert!(cam.wait_exit(Duration::from_secs(10)).expect("exits").success());
    let stopped: Value = serde_json::from_str(&stopped).expect("JSON");
    let published = stopped["published"].as_u64().expect("count") as usize;
    let mut messages = Vec::new();
    while messages.len() < published {
        let line = echo
            .wait_line(Duration::from_secs(10), |l| l.contains("\"sample\""))
            .expect("every published ground truth arrives");
        let sample: Value = serde_json::from_str(&line).expect("JSON");
        match decode_on_key(
            &swarm,
            sample["key"].as_str().expect("key"),
            sample["payload"].as_str().expect("payload").as_bytes(),
        ) {
            Ok((_, Received::Swarm(SwarmMessage::GroundTruth(g)))) => messages.push(g),
            other => panic!("unexpected {other:?}"),
        }
    }
    (stopped, messages)
}

#[test]
fn folder_and_video_sources_publish_poses_on_the_true_paths() {
    let dir = std::env::temp_dir().join(format!("overhead-cam-frames-{}", std::process::id()));
    let status = Command::new(overhead_cam())
        .args(["render-frames", "--config"])
        .arg(config_file())
        .arg("--out")
        .arg(&dir)
        .args(["--frames", &FRAMES.to_string(), "--video"])
        .status()
        .expect("render-frames runs");
    assert!(status.success());
    let mut paths: HashMap<u32, Vec<(f64, f64)>> = HashMap::new();
    for line in std::fs::read_to_string(dir.join("truth.jsonl")).expect("truth").lines() {
        let frame: Value = serde_json::from_str(line).expect("JSON");
        for robot in frame["robots"].as_array().expect("robots") {
            let pose = &robot["pose"];
            paths
                .entry(robot["robot_id"].as_u64().expect("id") as u32)
                .or_default()
                .push((pose[0].as_f64().expect("x"), pose[1].as_f64().expect("y")));
        }
    }

    for (source, swarm) in [
        (format!("folder:{}", dir.display()), "camfolder"),
        (format!("video:{}", dir.join("frames.avi").display()), "camvideo"),
    ] {
        let (stopped, messages) = run_source(&source, swarm);
        assert_eq!(stopped["reason"], "the source ended", "{stopped}");
        assert_eq!(stopped["frames_produced"], FRAMES as u64, "{stopped}");
        let stats = &stopped["stats"];
        // The first frames register the camera; every later frame is processed or counted dropped.
        let processed =
            stats["frames"].as_u64().expect("frames") + stopped["frames_dropped_busy"].as_u64().expect("dropped");
        assert!(processed + 3 >= FRAMES as u64, "{stopped}");
        assert!(
            messages.len() as u64 >= 3 * (stats["frames"].as_u64().expect("frames") - 4),
            "{source}: {} poses, {stopped}",
            messages.len()
        );
        let mut worst = 0.0f64;
        for g in &messages {
            let path = paths.get(&g.robot_id.0).expect("a robot of the config");
            worst = worst.max(distance_to_path(path, g.pose.x, g.pose.y));
        }
        // MJPG compression costs a little; both stay within millimetres of the true path.
        assert!(worst < 0.004, "{source}: a pose {worst} m off its robot's path");
    }
    std::fs::remove_dir_all(&dir).ok();
}
