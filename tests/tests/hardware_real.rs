//! `swarm-agent --hardware real` on its real serial code, against `swarm-sim devices`: fake
//! AX-12W servos and a fake RPLidar S3 on pseudo-terminals, driven by the simulated default
//! arena, with LiDAR capsules corrupted on the way. The agent alone in its swarm localizes and
//! drives the task; the emergency stop zeroes its wheels; a SIGKILLed agent leaves its wheel
//! guard to stop them (the fake servos, like real AX-12Ws, turn until told otherwise); a third
//! agent finishes the task from where the others left the robot. Every way an agent ends, on
//! SIGTERM, on SIGKILL (its guard) and after the task, leaves the wheels standing.
//! There is no overhead camera here: the probes must track the truth within 3 cm, the bound
//! the camera-outage test holds the simulator's agents to without it (the scans' stamps, rebuilt
//! from when their capsules arrived, were measured within 3 ms of the simulator's).

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;
use swarm_protocols::{
    decode_on_key, incarnation_at, Bus, Estop, MessageCounter, Pattern, Pose2, Received, RobotId, RobotPose, Stamp,
    Subscriber, SwarmMessage, SwarmName, Topic, TruePoses,
};
use swarm_tests::process::TestChild;
use swarm_tests::swarm::{assert_in_formation, Swarm};
use swarm_tests::truth::truth_at;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");
/// The default arena's target and the formation's ring (robot radius 0.1 m, standoff 0.05 m).
const TARGET: [f64; 2] = [0.45, 0.2];
const RING_M: f64 = 0.055 + 0.05 + 0.1;
/// Distances in one dense capsule of the RPLidar S3 (the fake LiDAR's).
const DENSE_CABINS: f64 = 40.0;

/// The robot's true poses from `swarm-sim devices --truth-out`: (wall seconds, pose).
fn read_truth(path: &Path) -> Vec<(f64, Pose2)> {
    let text = std::fs::read_to_string(path).expect("the truth file");
    text.lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split_whitespace().filter_map(|x| x.parse().ok()).collect();
            (v.len() == 4).then(|| (v[0], Pose2::new(v[1], v[2], v[3])))
        })
        .collect()
}

/// The words of a `speeds` line of the devices.
fn words(line: &str) -> Vec<u64> {
    let json = line.find('{').map_or("", |at| &line[at..]);
    serde_json::from_str::<Value>(json)
        .ok()
        .and_then(|v| v["words"].as_array().map(|a| a.iter().filter_map(Value::as_u64).collect()))
        .unwrap_or_default()
}

fn moving(line: &str) -> bool {
    line.contains("\"speeds\"") && words(line).iter().any(|w| w & 0x3FF != 0)
}

fn stopped(line: &str) -> bool {
    line.contains("\"speeds\"") && !words(line).is_empty() && words(line).iter().all(|w| w & 0x3FF == 0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_agent_drives_the_robot_through_its_serial_devices() {
    let mut swarm = Swarm::beside(BUS_PEER, "hwreal").expect("the workspace's binaries");
    let dir = std::env::temp_dir().join(format!("swarm-hardware-real-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let (fragment, truth_path) = (dir.join("hardware.toml"), dir.join("truth.txt"));
    let mut devices_cmd = std::process::Command::new(swarm.binary("swarm-sim"));
    devices_cmd.args(["devices", "--corrupt-every", "50", "--duration-s", "120", "--config-out"]).arg(&fragment);
    devices_cmd.arg("--truth-out").arg(&truth_path);
    let devices = TestChild::spawn("devices", devices_cmd).expect("swarm-sim devices starts");
    devices.wait_line(Duration::from_secs(20), |l| l.contains("\"ready\"")).expect("the devices are ready");

    // The task config of the default arena with this robot alone in its swarm, and the ptys.
    let task = std::fs::read_to_string(swarm.repo_file("config/agent-task.example.toml")).expect("the example");
    let task = task.replace("swarm = [1, 2, 3]", "swarm = [1]").replace("drive_sim = true", "");
    let hardware = std::fs::read_to_string(&fragment).expect("the fragment");
    let config = dir.join("agent.toml");
    std::fs::write(&config, format!("{task}\n{hardware}")).expect("the agent config");

    let bus = swarm.session().await.expect("the test's session");
    let name = SwarmName::new(swarm.name()).expect("a name");
    let mut probes = bus.subscribe(&Topic::Probe(RobotId(1)).key(&name)).await.expect("probes");
    let mut tasks = bus.subscribe(&Pattern::AllTasks.key_expr(&name)).await.expect("tasks");
    swarm.provision(1).expect("the state directory");
    let start_agent = |swarm: &mut Swarm, member: &str, start: Pose2| {
        let mut command = std::process::Command::new(swarm.binary("swarm-agent"));
        command.args(["--id", "1", "--hardware", "real", "--swarm", swarm.name(), "--config"]).arg(&config);
        command.arg("--state-dir").arg(swarm.state_dir(1));
        command.arg(format!("--start-pose={},{},{}", start.x, start.y, start.theta));
        swarm.start(member, command).expect("the agent starts");
        swarm.wait_line(member, Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("the agent is ready");
    };
    start_agent(&mut swarm, "agent", Pose2::new(-0.75, -0.45, 0.0));

    // It finds the target, elects itself and drives.
    devices.wait_line(Duration::from_secs(40), moving).expect("the wheels turn");
    let mut seen = Vec::new();
    let mut collect = async |seen: &mut Vec<(f64, Pose2)>, seconds: f64| {
        let until = tokio::time::Instant::now() + Duration::from_secs_f64(seconds);
        while let Ok(Some(sample)) = tokio::time::timeout_at(until, probes.recv()).await {
            if let Ok((_, Received::Swarm(SwarmMessage::Probe(p)))) = decode_on_key(&name, &sample.key, &sample.payload)
            {
                seen.push((p.stamp.as_secs_f64(), p.pose));
            }
        }
    };
    collect(&mut seen, 2.0).await;

    // The emergency stop zeroes the wheels; its release lets the task go on.
    let mut counter = MessageCounter::new(incarnation_at(Stamp::now_wall_clock()));
    let mut estop = async |engaged: bool| {
        let message = Estop {
            robot_id: RobotId(0),
            incarnation: counter.incarnation(),
            message_id: counter.next_id(),
            stamp: Stamp::now_wall_clock(),
            engaged,
        };
        bus.publish(
            &Topic::Estop(swarm_protocols::EstopAction::of(message.engaged)).key(&name),
            SwarmMessage::from(message).encode().expect("encodes"),
        )
        .await
        .expect("sent");
    };
    devices.drain_lines();
    let engaged = Instant::now();
    estop(true).await;
    devices.wait_line(Duration::from_secs(2), stopped).expect("the wheels stop on the emergency stop");
    let estop_ms = engaged.elapsed().as_secs_f64() * 1e3;
    estop(false).await;
    devices.wait_line(Duration::from_secs(5), moving).expect("the task resumes after the release");
    collect(&mut seen, 1.0).await;

    // SIGTERM while driving: the agent stops the wheels and exits cleanly.
    devices.wait_line(Duration::from_secs(5), moving).expect("driving again");
    devices.drain_lines();
    let terminated = Instant::now();
    let first = swarm.stop("agent").expect("a clean stop on SIGTERM");
    devices.wait_line(Duration::from_secs(3), stopped).expect("the wheels stop when the agent exits");
    let term_ms = terminated.elapsed().as_secs_f64() * 1e3;
    assert!(first["devices"]["wheels"]["commands"].as_u64().unwrap_or(0) > 10, "the agent drove the servos: {first}");

    // A second agent from where the robot stands; SIGKILL while driving: the guard stops the
    // wheels.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let here = read_truth(&truth_path).last().map(|(_, p)| *p).expect("true poses");
    start_agent(&mut swarm, "agent 2", here);
    devices.wait_line(Duration::from_secs(30), moving).expect("the second agent drives");
    collect(&mut seen, 1.0).await;
    devices.drain_lines();
    let killed = Instant::now();
    swarm.kill("agent 2").expect("killed");
    devices.wait_line(Duration::from_secs(3), stopped).expect("the wheel guard stops the wheels after a SIGKILL");
    let guard_ms = killed.elapsed().as_secs_f64() * 1e3;

    // A new agent, from where the robot stands, finishes the task.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let here = read_truth(&truth_path).last().map(|(_, p)| *p).expect("true poses");
    start_agent(&mut swarm, "agent 3", here);
    let until = tokio::time::Instant::now() + Duration::from_secs(60);
    let mut done = false;
    while !done {
        let sample = tokio::select! {
            s = tasks.recv() => s.expect("the session"),
            _ = tokio::time::sleep_until(until) => panic!("no task_done within 60 s"),
        };
        done = matches!(
            decode_on_key(&name, &sample.key, &sample.payload),
            Ok((_, Received::Swarm(SwarmMessage::TaskDone(_))))
        );
    }
    collect(&mut seen, 1.0).await;
    let speeds = |l: &str| l.contains("\"speeds\"");
    let words_before = devices.drain_last(speeds);
    let summary = swarm.stop("agent 3").expect("a clean stop on SIGTERM");
    // The last command the wheels got, once the agent is gone (it may still have nudged them in
    // its slot between the drain and the signal: only the last one counts).
    tokio::time::sleep(Duration::from_millis(500)).await;
    let words_after = devices.drain_last(speeds).or(words_before);
    assert!(words_after.as_deref().is_some_and(stopped), "the wheels stand after SIGTERM: {words_after:?}");
    devices.signal(libc::SIGTERM).expect("signalled");
    let end = devices.wait_line(Duration::from_secs(10), |l| l.contains("\"stopped\"")).expect("the devices stop");

    // The robot stands on the ring; every probe tracked the truth within 3 cm.
    let truth = read_truth(&truth_path);
    let last = truth.last().map(|(_, p)| *p).expect("true poses");
    let poses = TruePoses {
        incarnation: 1,
        message_id: 1,
        stamp: Stamp(0),
        robots: vec![RobotPose { robot_id: RobotId(1), pose: last }],
    };
    assert_in_formation(&poses, TARGET, RING_M, &[]);
    let errors: Vec<f64> =
        seen.iter().filter_map(|(t, p)| truth_at(&truth, *t).map(|q| (p.x - q.x).hypot(p.y - q.y))).collect();
    assert!(errors.len() >= 60, "{} probes compared", errors.len());
    let worst = errors.iter().copied().fold(0.0, f64::max);
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(worst <= 0.03, "largest probe error {worst:.4} m");

    // The scans came through the corruption; the sweep kept its rate.
    let counters = &summary["counters"];
    let devices_stats = &summary["devices"];
    assert!(summary["fusion_accepted"]["lidar"].as_u64().unwrap_or(0) > 20, "{summary}");
    assert_eq!(counters["scans_refused"], 0, "{summary}");
    assert!(devices_stats["stream"]["skipped_bytes"].as_u64().unwrap_or(0) > 0, "{devices_stats}");
    assert!(devices_stats["sweep_hz"].as_f64().unwrap_or(0.0) >= 49.0, "{devices_stats}");
    assert_eq!(devices_stats["wheels"]["incomplete_sweeps"], 0, "{devices_stats}");
    // A corrupted capsule that carried a turn's start flag must not merge two turns into one: a
    // turn is 80 capsules (3,200 points), and the capsules before the first flag and of the turn
    // still open at the end make up at most one more (a merged turn would count 160).
    let count = |v: &Value| v.as_f64().unwrap_or(0.0);
    let leading_capsules = count(&devices_stats["turns"]["leading_points"]) / DENSE_CABINS;
    let capsules_per_turn = (count(&devices_stats["stream"]["capsules"]) - leading_capsules)
        / count(&devices_stats["turns"]["turns"]).max(1.0);
    assert!(capsules_per_turn <= 84.0, "{capsules_per_turn:.1} capsules per turn: {devices_stats}");
    assert!(end.contains("capsules_corrupted"), "{end}");
    println!(
        "hardware_real: {} probes, error RMSE {:.2} mm, largest {:.2} mm; estop→wheels 0 in {estop_ms:.0} ms; SIGTERM→wheels 0 in {term_ms:.0} ms; SIGKILL→wheels 0 in {guard_ms:.0} ms; sweep {:.1} Hz; final {:?}; after SIGTERM {:?}; devices {end}; last agent: scans at {:.1} Hz, fused {}, refused {}",
        errors.len(), rmse * 1e3, worst * 1e3, devices_stats["sweep_hz"].as_f64().unwrap_or(0.0), last, words_after,
        devices_stats["scan_hz"].as_f64().unwrap_or(0.0), summary["fusion_accepted"], summary["fusion_rejections"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
