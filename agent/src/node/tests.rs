//! The decision core's rules, one input at a time: admission, the emergency stop, task routing,
//! probes, device faults.

use nalgebra::Matrix3;
use swarm_consensus::follow::FollowerConfig;
use swarm_consensus::formation::FormationConfig;
use swarm_consensus::paths::{ArenaMap, PlannerConfig};
use swarm_consensus::peers::PeerConfig;
use swarm_consensus::task::TaskConfig;
use swarm_protocols::{Covariance, Point2, SimClock, Task, TaskVote, WheelReading, SWARM_PAYLOAD_LIMIT_BYTES};
use swarm_robot::kinematics::Drive;

use super::*;
use crate::lidar::cylinders::CylinderConfig;

const ME: RobotId = RobotId(1);
const INCARNATION: u64 = 1_000;
/// A sensor's incarnation (the simulator's or a peer's).
const THEIRS: u64 = 500;

fn swarm() -> SwarmName {
    SwarmName::new("test").expect("valid name")
}

fn localizer(start: Option<Pose2>) -> LocalizerConfig {
    let mut config = LocalizerConfig::new(Drive::omni4_x(0.029, 0.075).expect("geometry"));
    config.fusion.initial_pose = start.map(|p| (p, Matrix3::from_diagonal_element(1e-4)));
    config
}

fn task_config() -> TaskLoopConfig {
    TaskLoopConfig {
        swarm: vec![1, 2, 3],
        target_radius_m: 0.1,
        radius_tolerance_m: 0.02,
        peer_gate_m: 0.12,
        sightings: 3,
        arena: ArenaMap { bounds: [-1.05, -0.7, 1.05, 0.7], obstacles: vec![] },
        formation: FormationConfig::default(),
        planner: PlannerConfig::default(),
        follower: FollowerConfig::default(),
        task: TaskConfig::default(),
        peers: PeerConfig::default(),
        detector: CylinderConfig::default(),
        search_after_ms: None,
    }
}

/// A node without a task, waiting for its first ground truth.
fn alone() -> AgentNode {
    AgentNode::new(NodeConfig {
        id: ME,
        swarm: swarm(),
        incarnation: INCARNATION,
        localizer: localizer(None),
        probe_rate_hz: 20.0,
        task: None,
        drive: false,
        task_state: None,
    })
}

/// A node of swarm {1, 2, 3} that takes part in the task and drives its wheels, starting at the
/// origin.
fn in_task() -> AgentNode {
    AgentNode::new(NodeConfig {
        id: ME,
        swarm: swarm(),
        incarnation: INCARNATION,
        localizer: localizer(Some(Pose2::default())),
        probe_rate_hz: 20.0,
        task: Some(task_config()),
        drive: true,
        // Restored from a state file that has seen nothing yet: no amnesia wait.
        task_state: Some(Default::default()),
    })
}

fn ms(t: u64) -> Stamp {
    Stamp::from_millis(t)
}

fn truth(robot: RobotId, message_id: u64, at: Stamp, pose: Pose2) -> GroundTruth {
    GroundTruth {
        robot_id: robot,
        marker_id: robot.0,
        camera_id: 0,
        incarnation: THEIRS,
        message_id,
        stamp: at,
        pose,
        covariance: Covariance::new([[2.5e-5, 0.0, 0.0], [0.0, 2.5e-5, 0.0], [0.0, 0.0, 1.0e-4]]).expect("valid"),
    }
}

fn probe(robot: RobotId, incarnation: u64, message_id: u64, at: Stamp) -> Probe {
    Probe {
        robot_id: robot,
        incarnation,
        message_id,
        stamp: at,
        pose: Pose2::new(0.5, 0.2, 0.0),
        covariance: Covariance::new([[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-3]]).expect("valid"),
        source: PoseSource::Fused,
    }
}

fn estop(message_id: u64, engaged: bool) -> Estop {
    Estop { robot_id: RobotId(9), incarnation: THEIRS, message_id, stamp: ms(message_id), engaged }
}

fn candidacy(robot: RobotId, incarnation: u64, message_id: u64, term: u64) -> SwarmMessage {
    Task { robot_id: robot, incarnation, message_id, term, stamp: ms(10), object: Point2::new(0.5, 0.3) }.into()
}

/// Wheels at rest.
fn wheels(message_id: u64, at: Stamp) -> WheelReadings {
    WheelReadings {
        robot_id: ME,
        incarnation: THEIRS,
        message_id,
        stamp: at,
        wheels: (0..4u16)
            .map(|i| WheelReading { stamp: at, position_raw: 100 + 200 * i, speed_raw: 0, load_raw: 0 })
            .collect(),
    }
}

fn scan(robot: RobotId, message_id: u64, at: Stamp) -> Scan {
    Scan {
        robot_id: robot,
        incarnation: THEIRS,
        message_id,
        stamp: at,
        range_min_m: 0.05,
        range_max_m: 12.0,
        points: swarm_protocols::ScanPoints(vec![]),
    }
}

fn encoded(message: impl Into<SwarmMessage>) -> Vec<u8> {
    message.into().encode().expect("encodes")
}

fn key(topic: Topic) -> String {
    topic.key(&swarm())
}

fn events(outputs: &[Output]) -> Vec<&Event> {
    outputs.iter().filter_map(|o| if let Output::Event(e) = o { Some(e) } else { None }).collect()
}

fn probes(outputs: &[Output]) -> Vec<&Probe> {
    outputs.iter().filter_map(|o| if let Output::Probe(p) = o { Some(p) } else { None }).collect()
}

fn task_messages(outputs: &[Output]) -> Vec<&SwarmMessage> {
    outputs.iter().filter_map(|o| if let Output::Task(m) = o { Some(m) } else { None }).collect()
}

fn wheel_commands(outputs: &[Output]) -> Vec<&WheelCommands> {
    outputs.iter().filter_map(|o| if let Output::WheelCommand(c) = o { Some(c) } else { None }).collect()
}

#[test]
fn a_sample_on_another_swarms_key_is_dropped_as_malformed() {
    let mut node = alone();
    let payload = encoded(truth(ME, 1, ms(10), Pose2::default()));
    node.on_sample("swarm/other/groundtruth/1", &payload);
    assert_eq!(node.counters().malformed, 1);
    assert_eq!(node.counters().ground_truth, 0);
    assert_eq!(node.counters().dropped.values().sum::<u64>(), 1);
    assert!(matches!(events(&node.drain())[..], [Event::Malformed { .. }]));
    assert!(node.localizer().estimate().is_none());
}

#[test]
fn a_payload_whose_robot_id_is_not_its_keys_is_spoofed() {
    let mut node = alone();
    let payload = encoded(truth(RobotId(2), 1, ms(10), Pose2::default()));
    node.on_sample(&key(Topic::GroundTruth(ME)), &payload);
    assert_eq!(node.counters().spoofed, 1);
    assert_eq!(node.counters().dropped.get("key_id_mismatch"), Some(&1));
    assert!(matches!(events(&node.drain())[..], [Event::Spoofed { .. }]));
    assert!(node.localizer().estimate().is_none());
}

#[test]
fn an_oversized_payload_is_dropped_before_it_is_parsed() {
    let mut node = alone();
    let mut payload = encoded(truth(ME, 1, ms(10), Pose2::default()));
    payload.resize(SWARM_PAYLOAD_LIMIT_BYTES + 1, b' ');
    node.on_sample(&key(Topic::GroundTruth(ME)), &payload);
    assert_eq!(node.counters().malformed, 1);
    assert_eq!(node.counters().ground_truth, 0);
    assert!(node.localizer().estimate().is_none());
}

#[test]
fn a_non_finite_pose_is_dropped() {
    let mut node = alone();
    let text = String::from_utf8(encoded(truth(ME, 1, ms(10), Pose2::new(0.25, 0.0, 0.0)))).expect("utf-8");
    assert!(text.contains("0.25"));
    let payload = text.replacen("0.25", "1e999", 1);
    node.on_sample(&key(Topic::GroundTruth(ME)), payload.as_bytes());
    assert_eq!(node.counters().malformed, 1);
    assert_eq!(node.counters().ground_truth, 0);
    assert!(node.localizer().estimate().is_none());
}

#[test]
fn a_payload_that_is_not_json_is_dropped() {
    let mut node = alone();
    node.on_sample(&key(Topic::GroundTruth(ME)), b"\xff{not json");
    assert_eq!(node.counters().malformed, 1);
    assert!(matches!(events(&node.drain())[..], [Event::Malformed { .. }]));
}

#[test]
fn a_kind_that_does_not_belong_on_its_key_is_dropped() {
    let mut node = alone();
    let payload = encoded(probe(ME, INCARNATION, 1, ms(10)));
    node.on_sample(&key(Topic::GroundTruth(ME)), &payload);
    assert_eq!(node.counters().malformed, 1);
    assert_eq!(node.counters().ground_truth, 0);
    assert_eq!(node.counters().spoofed, 0);
}

#[test]
fn a_ground_truth_for_another_robot_is_refused() {
    let mut node = alone();
    node.handle(Input::GroundTruth(truth(RobotId(2), 1, ms(10), Pose2::default())));
    assert_eq!(node.counters().wrong_robot, 1);
    assert_eq!(node.counters().ground_truth, 0);
    assert!(node.localizer().estimate().is_none());
}

#[test]
fn a_scan_of_another_robot_is_refused() {
    let mut node = alone();
    node.handle(Input::Scan(scan(RobotId(3), 1, ms(10))));
    assert_eq!(node.counters().wrong_robot, 1);
    assert_eq!(node.counters().scans, 0);
}

#[test]
fn the_first_ground_truth_founds_the_filter() {
    let mut node = alone();
    node.handle(Input::GroundTruth(truth(ME, 1, ms(10), Pose2::new(0.3, -0.2, 0.5))));
    assert_eq!(node.counters().ground_truth, 1);
    let estimate = node.localizer().estimate().expect("founded");
    assert!((estimate.pose.x - 0.3).abs() < 1e-9 && (estimate.pose.y + 0.2).abs() < 1e-9);
}

#[test]
fn a_replayed_ground_truth_is_refused() {
    let mut node = alone();
    let fix = truth(ME, 7, ms(10), Pose2::default());
    node.handle(Input::GroundTruth(fix.clone()));
    node.handle(Input::GroundTruth(fix));
    assert_eq!(node.counters().ground_truth, 1);
    assert_eq!(node.counters().out_of_sequence, 1);
}

#[test]
fn a_stale_incarnation_is_refused_and_a_new_one_admitted() {
    let mut node = alone();
    node.handle(Input::GroundTruth(truth(ME, 50, ms(10), Pose2::default())));
    let mut stale = truth(ME, 51, ms(20), Pose2::default());
    stale.incarnation = THEIRS - 1;
    node.handle(Input::GroundTruth(stale));
    assert_eq!(node.counters().out_of_sequence, 1);
    let mut restarted = truth(ME, 1, ms(30), Pose2::default());
    restarted.incarnation = THEIRS + 1;
    node.handle(Input::GroundTruth(restarted));
    assert_eq!(node.counters().ground_truth, 2);
    assert_eq!(node.counters().out_of_sequence, 1);
}

#[test]
fn no_probe_before_the_filter_has_an_estimate() {
    let mut node = alone();
    node.handle(Input::Tick(ms(100)));
    assert!(probes(&node.drain()).is_empty());
    assert_eq!(node.counters().probes_skipped_uninitialised, 1);
    assert_eq!(node.counters().probes, 0);
}

#[test]
fn probes_carry_the_estimate_at_the_configured_rate() {
    let mut node = alone();
    node.handle(Input::GroundTruth(truth(ME, 1, ms(0), Pose2::new(0.4, 0.1, 0.0))));
    let mut sent = Vec::new();
    for t in (0..1000).step_by(10) {
        node.handle(Input::Tick(ms(t)));
        sent.extend(probes(&node.drain()).into_iter().cloned());
    }
    assert_eq!(sent.len(), 20, "20 Hz over one second");
    assert!(sent.windows(2).all(|w| w[1].message_id == w[0].message_id + 1));
    assert!(sent.iter().all(|p| p.robot_id == ME && p.incarnation == INCARNATION && (p.pose.x - 0.4).abs() < 1e-6));
    assert_eq!(node.counters().probes, 20);
}

#[test]
fn a_sim_clock_sample_moves_the_clock_forward_only() {
    let mut node = alone();
    let clock = |t: u64| SimMessage::SimClock(SimClock { incarnation: THEIRS, message_id: t, stamp: ms(t) });
    node.on_sample(&key(Topic::SimClock), &clock(500).encode().expect("encodes"));
    assert_eq!(node.clock(), Some(ms(500)));
    node.handle(Input::Tick(ms(200)));
    assert_eq!(node.clock(), Some(ms(500)));
}

#[test]
fn wheel_readings_the_odometry_refuses_are_counted() {
    let mut node = alone();
    let mut readings = wheels(1, ms(10));
    readings.wheels.pop();
    node.handle(Input::Wheels(readings));
    assert_eq!(node.counters().wheel_readings, 1);
    assert_eq!(node.counters().wheel_readings_refused, 1);
    assert!(matches!(events(&node.drain())[..], [Event::Refused { what: "wheel readings", .. }]));
}

#[test]
fn a_probe_that_claims_this_robots_id_is_spoofed() {
    let mut node = alone();
    node.on_sample(&key(Topic::Probe(ME)), &encoded(probe(ME, INCARNATION + 1, 1, ms(10))));
    assert_eq!(node.counters().spoofed, 1);
    assert!(matches!(events(&node.drain())[..], [Event::Spoofed { .. }]));
}

#[test]
fn this_robots_own_probe_coming_back_is_not_spoofed() {
    let mut node = alone();
    node.handle(Input::GroundTruth(truth(ME, 1, ms(0), Pose2::default())));
    node.handle(Input::Tick(ms(0)));
    let sent = probes(&node.drain()).into_iter().next().cloned().expect("a probe");
    node.on_sample(&key(Topic::Probe(ME)), &encoded(sent.clone()));
    assert_eq!(node.counters().spoofed, 0);
    // One with the same incarnation but an id this process has not used yet is not ours.
    let mut ahead = sent;
    ahead.message_id += 5;
    node.on_sample(&key(Topic::Probe(ME)), &encoded(ahead));
    assert_eq!(node.counters().spoofed, 1);
}

#[test]
fn without_a_task_peer_probes_are_unexpected() {
    let mut node = alone();
    node.handle(Input::Probe(probe(RobotId(2), THEIRS, 1, ms(10))));
    assert_eq!(node.counters().peer_probes, 0);
    assert_eq!(node.counters().malformed, 1);
    assert!(matches!(events(&node.drain())[..], [Event::Unexpected { .. }]));
}

#[test]
fn a_probe_from_outside_the_swarm_is_refused() {
    let mut node = in_task();
    node.handle(Input::Probe(probe(RobotId(7), THEIRS, 1, ms(10))));
    assert_eq!(node.counters().unknown_robot, 1);
    assert_eq!(node.counters().peer_probes, 0);
    assert!(matches!(events(&node.drain())[..], [Event::OutsideSwarm { robot: RobotId(7), .. }]));
}

#[test]
fn a_peer_probe_reaches_the_task_once() {
    let mut node = in_task();
    let peer = probe(RobotId(2), THEIRS, 4, ms(10));
    node.handle(Input::Probe(peer.clone()));
    node.handle(Input::Probe(peer));
    assert_eq!(node.counters().peer_probes, 1);
    assert_eq!(node.counters().out_of_sequence, 1);
}

#[test]
fn a_task_message_from_outside_the_swarm_is_refused() {
    let mut node = in_task();
    node.handle(Input::Task(candidacy(RobotId(8), THEIRS, 1, 1)));
    assert_eq!(node.counters().unknown_robot, 1);
    assert_eq!(node.counters().task_messages_in, 0);
}

#[test]
fn a_task_message_that_claims_this_robots_id_is_spoofed() {
    let mut node = in_task();
    node.handle(Input::Task(candidacy(ME, INCARNATION + 3, 1, 1)));
    assert_eq!(node.counters().spoofed, 1);
    assert_eq!(node.counters().task_messages_in, 0);
    // This process's own message coming back is neither.
    node.handle(Input::Task(candidacy(ME, INCARNATION, 2, 1)));
    assert_eq!(node.counters().spoofed, 1);
    assert_eq!(node.counters().task_messages_in, 0);
}

#[test]
fn a_peers_candidacy_is_answered_with_a_vote_at_the_next_wheel_step() {
    let mut node = in_task();
    node.handle(Input::Tick(ms(5)));
    node.handle(Input::Task(candidacy(RobotId(2), THEIRS, 1, 1)));
    assert_eq!(node.counters().task_messages_in, 1);
    // The task steps once the filter has an estimate at a reading, a few readings on (the
    // encoders' unwrappers lock on first).
    for k in 1..=10 {
        node.handle(Input::Wheels(wheels(k, ms(20 * k))));
    }
    let outputs = node.drain();
    let votes: Vec<&TaskVote> = task_messages(&outputs)
        .into_iter()
        .filter_map(|m| if let SwarmMessage::TaskVote(v) = m { Some(v) } else { None })
        .collect();
    assert_eq!(votes.len(), 1, "{outputs:?}");
    assert_eq!((votes[0].candidate, votes[0].granted, votes[0].term), (RobotId(2), true, 1));
    assert_eq!(votes[0].robot_id, ME);
    assert_eq!(node.counters().task_messages_out, 1);
    // A replay of the candidacy is refused.
    node.handle(Input::Task(candidacy(RobotId(2), THEIRS, 1, 1)));
    assert_eq!(node.counters().out_of_sequence, 1);
}

#[test]
fn the_estop_engages_the_brake_and_pauses_the_task() {
    let mut node = in_task();
    node.handle(Input::Estop(estop(1, true)));
    let outputs = node.drain();
    assert!(outputs.contains(&Output::Estop(true)));
    assert!(matches!(events(&outputs)[..], [Event::EstopEngaged { sender: RobotId(9) }]));
    assert_eq!(wheel_commands(&outputs).len(), 1, "braked at once, not at the next reading");
    assert!(node.estopped());
    assert!(node.task().expect("task").paused());
    assert_eq!(node.counters().estops, 1);
}

#[test]
fn the_estop_holds_the_wheels_at_rest_while_engaged() {
    let mut node = in_task();
    node.handle(Input::Estop(estop(1, true)));
    node.drain();
    for k in 1..=5 {
        node.handle(Input::Wheels(wheels(k, ms(20 * k))));
    }
    let outputs = node.drain();
    let commands = wheel_commands(&outputs);
    assert_eq!(commands.len(), 5);
    assert!(commands.iter().all(|c| c.moving_speed_raw.iter().all(|&w| w == 0)), "{commands:?}");
    assert!(task_messages(&outputs).is_empty(), "no task step while stopped");
    // Engaged again by someone else: still stopped, no new event.
    node.handle(Input::Estop(estop(2, true)));
    let outputs = node.drain();
    assert!(events(&outputs).is_empty());
    assert!(node.estopped());
}

#[test]
fn releasing_the_estop_resumes_the_task() {
    let mut node = in_task();
    node.handle(Input::Estop(estop(1, true)));
    node.handle(Input::Estop(estop(2, false)));
    let outputs = node.drain();
    assert!(outputs.contains(&Output::Estop(false)));
    assert!(matches!(events(&outputs)[..], [Event::EstopEngaged { .. }, Event::EstopReleased { .. }]));
    assert!(!node.estopped());
    assert!(!node.task().expect("task").paused());
    assert_eq!((node.counters().estops, node.counters().estop_releases), (1, 1));
}

#[test]
fn a_replayed_estop_release_does_not_release() {
    let mut node = alone();
    node.handle(Input::Estop(estop(10, false)));
    node.handle(Input::Estop(estop(11, true)));
    node.handle(Input::Estop(estop(10, false)));
    assert!(node.estopped());
    assert_eq!(node.counters().out_of_sequence, 1);
    assert_eq!(node.counters().estop_releases, 1);
}

#[test]
fn a_device_fault_shuts_the_agent_down_and_nothing_more_is_taken() {
    let mut node = alone();
    node.handle(Input::GroundTruth(truth(ME, 1, ms(0), Pose2::default())));
    node.handle(Input::DeviceFault("the LiDAR stopped answering".into()));
    node.handle(Input::Tick(ms(100)));
    node.handle(Input::GroundTruth(truth(ME, 2, ms(90), Pose2::default())));
    let outputs = node.drain();
    assert!(outputs.contains(&Output::Shutdown("the LiDAR stopped answering".into())));
    assert_eq!(events(&outputs).iter().filter(|e| e.level() == Level::Error).count(), 1);
    assert!(probes(&outputs).is_empty(), "a robot whose devices failed no longer claims a pose");
    assert_eq!(node.counters().ground_truth, 1);
    assert_eq!(node.counters().after_fault, 2);
    assert_eq!(node.report()["fault"], "the LiDAR stopped answering");
}

#[test]
fn a_wheel_command_on_the_command_key_is_not_for_the_agent() {
    let mut node = alone();
    let command = SimMessage::WheelCommands(WheelCommands {
        robot_id: ME,
        incarnation: THEIRS,
        message_id: 1,
        stamp: ms(10),
        moving_speed_raw: vec![0, 0, 0, 0],
    });
    node.on_sample(&key(Topic::SimCommand(ME)), &command.encode().expect("encodes"));
    assert_eq!(node.counters().malformed, 1);
    assert!(matches!(events(&node.drain())[..], [Event::Unexpected { .. }]));
}

/// The clock at `at`, and the wheels at rest then: the filter's motion, as on a robot.
fn tick_at_rest(node: &mut AgentNode, at_ms: u64) {
    node.handle(Input::Tick(ms(at_ms)));
    node.handle(Input::Wheels(wheels(at_ms, ms(at_ms))));
}

/// Robot 1's fixes at `pose`, `count` of them 33 ms apart from `from_ms`, from `incarnation`,
/// with the clock and the wheels ticking along; `first_id` numbers them.
fn fixes(node: &mut AgentNode, incarnation: u64, first_id: u64, from_ms: u64, count: u64, pose: Pose2) {
    for i in 0..count {
        let at = ms(from_ms + 33 * i);
        tick_at_rest(node, from_ms + 33 * i);
        let mut fix = truth(ME, first_id + i, at, pose);
        fix.incarnation = incarnation;
        node.handle(Input::GroundTruth(fix));
    }
}

fn forged_and_real(node: &mut AgentNode, from_ms: u64, count: u64, real: Pose2, forged: Pose2) -> Vec<Output> {
    let mut outputs = Vec::new();
    for i in 0..count {
        let at = ms(from_ms + 33 * i);
        tick_at_rest(node, from_ms + 33 * i);
        for (incarnation, pose) in [(THEIRS, real), (THEIRS + 1, forged)] {
            let mut fix = truth(ME, 1_000 + i, at, pose);
            fix.incarnation = incarnation;
            node.handle(Input::GroundTruth(fix));
        }
        outputs.extend(node.drain());
    }
    outputs
}

#[test]
fn a_second_process_speaking_as_the_camera_raises_the_alarm_and_never_refounds_the_filter() {
    let mut node = alone();
    let real = Pose2::new(0.3, -0.2, 0.5);
    fixes(&mut node, THEIRS, 1, 0, 30, real);
    let forged = Pose2::new(0.4, -0.2, 0.5);
    let outputs = forged_and_real(&mut node, 1_000, 100, real, forged);
    let alarms = events(&outputs).into_iter().filter(|e| matches!(e, Event::TwoSources { .. })).count();
    assert_eq!(alarms, 1, "one alarm per contest");
    let counters = node.counters();
    assert_eq!(counters.two_sources, 1);
    // Both sources' fixes are heard once the contest starts; the forged ones are gated.
    assert!(counters.contested_fixes > 150, "{counters:?}");
    assert_eq!(node.localizer().fusion().accepted().refounded, 0);
    let estimate = node.localizer().estimate().expect("an estimate").pose;
    assert!((estimate.x - real.x).abs() < 1e-3, "the estimate followed the forger: {estimate:?}");
}

#[test]
fn a_forger_with_a_newer_incarnation_does_not_silence_the_real_camera() {
    let mut node = alone();
    let real = Pose2::new(0.0, 0.0, 0.0);
    fixes(&mut node, THEIRS, 1, 0, 10, real);
    let fused_before = node.localizer().fusion().accepted().ground_truth;
    forged_and_real(&mut node, 1_000, 60, real, Pose2::new(0.1, 0.0, 0.0));
    let fused = node.localizer().fusion().accepted().ground_truth - fused_before;
    assert!(fused >= 50, "the real camera's fixes were fused only {fused} times");
}

#[test]
fn a_camera_that_restarts_is_not_an_alarm() {
    let mut node = alone();
    let pose = Pose2::new(0.3, -0.2, 0.5);
    fixes(&mut node, THEIRS, 1, 0, 30, pose);
    fixes(&mut node, THEIRS + 1, 0, 1_000, 30, pose);
    assert_eq!(node.counters().two_sources, 0);
    assert_eq!(node.counters().contested_fixes, 0);
    assert_eq!(node.counters().ground_truth_not_fused, 0);
}

#[test]
fn one_camera_at_a_steady_offset_refounds_the_filter_with_an_alarm() {
    let mut node = alone();
    fixes(&mut node, THEIRS, 1, 0, 30, Pose2::new(0.0, 0.0, 0.0));
    node.drain();
    // The robot was carried away (or the filter lost its place): the camera says 0.2 m on.
    fixes(&mut node, THEIRS, 100, 1_000, 20, Pose2::new(0.2, 0.0, 0.0));
    let outputs = node.drain();
    let steady: Vec<&Event> =
        events(&outputs).into_iter().filter(|e| matches!(e, Event::SteadyOffset { .. })).collect();
    assert_eq!(steady.len(), 1, "{steady:?}");
    let Event::SteadyOffset { offset, .. } = steady[0] else { unreachable!() };
    assert!((offset[0] - 0.2).abs() < 0.01, "{offset:?}");
    assert_eq!(node.counters().steady_offsets, 1);
    assert_eq!(node.localizer().fusion().accepted().refounded, 1);
    let estimate = node.localizer().estimate().expect("an estimate").pose;
    assert!((estimate.x - 0.2).abs() < 1e-3, "{estimate:?}");
}

#[test]
fn fixes_that_scatter_never_refound_the_filter() {
    let mut node = alone();
    fixes(&mut node, THEIRS, 1, 0, 30, Pose2::new(0.0, 0.0, 0.0));
    for i in 0..60u64 {
        let x = if i % 2 == 0 { 0.3 } else { -0.3 };
        fixes(&mut node, THEIRS, 100 + i, 1_000 + 33 * i, 1, Pose2::new(x, 0.0, 0.0));
    }
    assert_eq!(node.localizer().fusion().accepted().refounded, 0);
    assert_eq!(node.counters().steady_offsets, 0);
}

#[test]
fn a_second_process_speaking_as_a_peer_has_its_probes_and_the_peers_dropped() {
    let mut node = in_task();
    let peer = RobotId(2);
    for i in 0..10 {
        node.handle(Input::Tick(ms(33 * i)));
        node.handle(Input::Probe(probe(peer, THEIRS, i, ms(33 * i))));
    }
    assert_eq!(node.counters().peer_probes, 10);
    for i in 10..40 {
        let at = ms(33 * i);
        node.handle(Input::Tick(at));
        node.handle(Input::Probe(probe(peer, THEIRS + 1, i, at)));
        node.handle(Input::Probe(probe(peer, THEIRS, i, at)));
    }
    let counters = node.counters();
    assert_eq!(counters.two_sources, 1, "{counters:?}");
    assert!(counters.contested_probes > 30, "{counters:?}");
    // Only the forger's first few, before the real one was heard past the grace, got in.
    assert!(counters.peer_probes < 25, "{counters:?}");
}

#[test]
fn a_fix_stamped_ahead_of_the_clock_is_refused_and_does_not_poison_the_history() {
    let mut node = alone();
    fixes(&mut node, THEIRS, 1, 0, 30, Pose2::new(0.0, 0.0, 0.0));
    let mut ahead = truth(ME, 200, ms(1_000 + 60_000), Pose2::new(0.0, 0.0, 0.0));
    ahead.incarnation = THEIRS;
    node.handle(Input::GroundTruth(ahead));
    assert_eq!(node.counters().from_the_future, 1);
    // What comes next on the robot's own time is still fused.
    let not_fused = node.counters().wheel_readings_not_fused + node.counters().ground_truth_not_fused;
    fixes(&mut node, THEIRS, 300, 1_000, 10, Pose2::new(0.0, 0.0, 0.0));
    let counters = node.counters();
    assert_eq!(counters.wheel_readings_not_fused + counters.ground_truth_not_fused, not_fused, "{counters:?}");
}

/// Robot 1's fix from `camera` and `incarnation`.
fn fix_from(camera: u32, incarnation: u64, message_id: u64, at: Stamp, pose: Pose2) -> GroundTruth {
    GroundTruth { camera_id: camera, incarnation, ..truth(ME, message_id, at, pose) }
}

#[test]
fn a_burst_of_forged_fixes_under_a_newer_incarnation_cannot_refound_before_the_contest_is_seen() {
    let mut node = alone();
    let real = Pose2::new(0.0, 0.0, 0.0);
    fixes(&mut node, THEIRS, 1, 0, 30, real);
    // 40 forged fixes in 40 ms, before the real camera's next one: past the re-found count,
    // inside a restart's grace.
    tick_at_rest(&mut node, 1_000);
    for i in 0..40 {
        node.handle(Input::GroundTruth(fix_from(0, THEIRS + 1, i, ms(1_000 + i), Pose2::new(0.1, 0.0, 0.0))));
    }
    assert_eq!(node.localizer().fusion().accepted().refounded, 0);
    assert_eq!(node.counters().steady_offsets, 0);
}

#[test]
fn a_forger_under_another_camera_id_silences_nothing_and_never_refounds() {
    let mut node = alone();
    let real = Pose2::new(0.0, 0.0, 0.0);
    fixes(&mut node, THEIRS, 1, 0, 30, real);
    let fused_before = node.localizer().fusion().accepted().ground_truth;
    let mut outputs = Vec::new();
    for i in 0..100 {
        let at_ms = 1_000 + 33 * i;
        tick_at_rest(&mut node, at_ms);
        node.handle(Input::GroundTruth(fix_from(1, THEIRS + 1, i, ms(at_ms), Pose2::new(0.1, 0.0, 0.0))));
        node.handle(Input::GroundTruth(fix_from(0, THEIRS, 100 + i, ms(at_ms), real)));
        outputs.extend(node.drain());
    }
    assert_eq!(node.localizer().fusion().accepted().ground_truth - fused_before, 100, "every real fix fused");
    assert_eq!(node.localizer().fusion().accepted().refounded, 0);
    let conflicts = events(&outputs).into_iter().filter(|e| matches!(e, Event::ConflictingFixes { .. })).count();
    assert_eq!((conflicts, node.counters().conflicting_fixes), (1, 1), "one alarm for the run");
}

#[test]
fn a_copy_of_the_cameras_incarnation_with_higher_ids_raises_the_alarm() {
    let mut node = alone();
    let real = Pose2::new(0.0, 0.0, 0.0);
    fixes(&mut node, THEIRS, 1, 0, 30, real);
    for i in 0..30 {
        let at_ms = 1_000 + 33 * i;
        tick_at_rest(&mut node, at_ms);
        node.handle(Input::GroundTruth(fix_from(0, THEIRS, 10_000 + i, ms(at_ms), Pose2::new(0.1, 0.0, 0.0))));
        node.handle(Input::GroundTruth(fix_from(0, THEIRS, 100 + i, ms(at_ms), real)));
    }
    assert_eq!(node.counters().two_sources, 1, "{:?}", node.counters());
    assert_eq!(node.localizer().fusion().accepted().refounded, 0);
}

#[test]
fn an_engage_stops_whatever_its_sequence_and_a_sender_with_a_huge_incarnation_blocks_no_one() {
    let mut node = in_task();
    // A sender that claims the largest incarnation there is.
    let hog = Estop { robot_id: RobotId(7), incarnation: u64::MAX, message_id: u64::MAX, stamp: ms(1), engaged: true };
    node.handle(Input::Estop(hog.clone()));
    assert!(node.estopped());
    // The operator's release, from its own sequence, lets go.
    node.handle(Input::Estop(estop(1, false)));
    assert!(!node.estopped(), "another sender's incarnation blocked the release");
    // A tool whose clock is behind (an old incarnation) still stops the robot.
    let behind = Estop { robot_id: RobotId(9), incarnation: 1, message_id: 0, stamp: ms(2), engaged: true };
    node.handle(Input::Estop(behind));
    assert!(node.estopped(), "an engage was refused for its sequence");
    // But a replayed release does not release.
    node.handle(Input::Estop(estop(1, false)));
    assert!(node.estopped());
}
