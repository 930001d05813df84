//! The coordination pieces together in the simulator, in one process: every robot runs the
//! LiDAR cylinder detector on its scans, its task node (messages over an in-process network
//! with a 5 ms delay), and, once it has a master's command, its path follower through its wheel
//! loop. The first robot to see the target stands, the swarm elects it, it plans the formation,
//! and all three robots end in their slots within 2 cm and 2°, without contact.
//!
//! Poses come from the simulator's truth here (the localizer is tested elsewhere); the planned
//! paths reach the robots the way `path_following` carries them on the wire, by the master's
//! term.

use std::collections::BTreeMap;

use swarm_agent::control::{TwistDrive, WheelSpeedConfig};
use swarm_agent::kinematics::BodyTwist;
use swarm_agent::lidar::cloud::Cloud;
use swarm_agent::lidar::cylinders::{classify, detect, fit_circle, CylinderConfig, Identity};
use swarm_consensus::follow::{FollowStatus, FollowerConfig, PathFollower};
use swarm_consensus::formation::{plan, FormationConfig, FormationPlan};
use swarm_consensus::paths::{ArenaMap, PlannerConfig};
use swarm_consensus::task::{Command, Message, Persistent, TaskConfig, TaskNode};
use swarm_protocols::Stamp;
use swarm_sim::engine::{Output, Sim, SimConfig};
use swarm_sim::world::World;

#[test]
fn the_swarm_detects_elects_plans_and_forms_up() {
    let world = World::default_arena().expect("valid");
    let target = world.cylinders.iter().find(|c| c.target).expect("a target").circle;
    let (half_w, half_h) = (world.width_m / 2.0, world.height_m / 2.0);
    let map = ArenaMap { bounds: [-half_w, -half_h, half_w, half_h], obstacles: vec![] };
    let ids: Vec<u32> = world.robots.iter().map(|r| r.id.0).collect();
    let config = SimConfig::default();
    let mut drives: Vec<TwistDrive> = world.robots.iter().map(|r| TwistDrive::new(r.id, config.robot.drive().expect("drive"), config.incarnation, &WheelSpeedConfig::default())).collect();
    let mut nodes: Vec<TaskNode> = ids.iter().map(|&id| TaskNode::new(id, &ids, TaskConfig::default(), Persistent::default(), 0)).collect();
    let mut followers: Vec<Option<PathFollower>> = vec![None; ids.len()];
    let mut driving = vec![false; ids.len()];
    let mut last_t = vec![0.0; ids.len()];
    // The master's plan per term: what path_following carries.
    let mut plans: BTreeMap<u64, (FormationPlan, f64)> = BTreeMap::new();
    let mut in_flight: Vec<(u64, usize, Message)> = Vec::new();
    let mut sim = Sim::new(world, config).expect("sim");
    let step_ns = sim.config().physics_step_ns;
    let sure = [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]];
    let detector = CylinderConfig::default();
    let mut next_tick_ms = 0;
    let mut out = Vec::new();
    let mut detected_by = None;
    while sim.now().as_secs_f64() < 60.0 {
        out.clear();
        sim.advance(Stamp(sim.now().0 + step_ns), &mut out);
        let now_ms = sim.now().0 / 1_000_000;
        let poses: Vec<[f64; 3]> = ids
            .iter()
            .map(|&id| {
                let p = sim.robot(swarm_protocols::RobotId(id)).expect("robot").world_from_base();
                [p.x, p.y, p.theta]
            })
            .collect();
        for output in &out {
            match output {
                Output::Scan(scan) => {
                    let i = ids.iter().position(|&id| id == scan.robot_id.0).expect("robot");
                    let pose = poses[i];
                    let (s, c) = pose[2].sin_cos();
                    let to_world = |p: [f64; 2]| [pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1]];
                    let points: Vec<[f64; 2]> = Cloud::from_scan(scan, 0.05, 12.0).points.iter().map(|p| p.xy).collect();
                    let peers: Vec<(u32, [f64; 2])> = ids.iter().zip(&poses).filter(|(&id, _)| id != scan.robot_id.0).map(|(&id, p)| (id, [p[0], p[1]])).collect();
                    for circle in detect(&points, &detector) {
                        if classify(to_world(circle.centre), &circle, target.radius_m, 0.02, &peers, 0.12) == Identity::Target {
                            let run: Vec<[f64; 2]> = points.iter().filter(|p| (p[0] - circle.centre[0]).hypot(p[1] - circle.centre[1]) < circle.radius_m + 0.05).copied().collect();
                            if let Some(refined) = fit_circle(&run, Some(target.radius_m), detector.range_sigma_m) {
                                let centre = to_world(refined.centre);
                                if detected_by.is_none() {
                                    detected_by = Some((ids[i], centre));
                                }
                                nodes[i].on_object_detected(centre, now_ms);
                            }
                        }
                    }
                }
                Output::Wheels(readings) => {
                    let i = ids.iter().position(|&id| id == readings.robot_id.0).expect("robot");
                    let t = readings.stamp_ns.as_secs_f64();
                    let twist = match (&mut followers[i], driving[i]) {
                        (Some(follower), true) => {
                            let (twist, status) = follower.step(poses[i], &sure, t, t - last_t[i]);
                            nodes[i].on_arrived(status == FollowStatus::Arrived, now_ms);
                            BodyTwist { vx_m_s: twist.vx_m_s, vy_m_s: twist.vy_m_s, omega_rad_s: twist.omega_rad_s }
                        }
                        _ => BodyTwist::default(),
                    };
                    last_t[i] = t;
                    let (command, _) = drives[i].command(readings, &twist);
                    sim.command(&command).expect("applies");
                }
                _ => {}
            }
        }
        // The network: deliver what is due.
        in_flight.sort_by_key(|(at, _, _)| *at);
        while in_flight.first().is_some_and(|(at, _, _)| *at <= now_ms) {
            let (_, to, message) = in_flight.remove(0);
            nodes[to].on_message(&message, now_ms);
        }
        if now_ms >= next_tick_ms {
            next_tick_ms = now_ms + 10;
            for node in nodes.iter_mut() {
                node.on_tick(now_ms);
            }
        }
        for i in 0..nodes.len() {
            // A new master plans the formation from where everyone is now.
            if nodes[i].commanding(now_ms) && !plans.contains_key(&nodes[i].term()) {
                let object = nodes[i].persistent().object.expect("a master knows the object");
                let starts: Vec<[f64; 2]> = poses.iter().map(|p| [p[0], p[1]]).collect();
                let formation = plan(&map, object, target.radius_m, &starts, &FormationConfig::default(), &PlannerConfig::default()).expect("a formation");
                plans.insert(nodes[i].term(), (formation, sim.now().as_secs_f64()));
            }
            for command in nodes[i].take_commands() {
                match command {
                    Command::Drive { term, .. } => {
                        let (formation, planned_at) = plans.get(&term).expect("path_following carries the master's plan");
                        let path = &formation.paths[i];
                        let slot = formation.slots[formation.slot_of[i]];
                        followers[i] = Some(PathFollower::new(FollowerConfig::default(), path.waypoints.clone(), slot.theta, planned_at + path.depart_s));
                        driving[i] = true;
                    }
                    Command::Stop => driving[i] = false,
                }
            }
            for message in nodes[i].take_messages() {
                for to in 0..nodes.len() {
                    if to != i {
                        in_flight.push((now_ms + 5, to, message.clone()));
                    }
                }
            }
        }
        if nodes.iter().all(TaskNode::done) {
            break;
        }
    }
    let (detector_id, centre) = detected_by.expect("someone saw the target");
    assert!((centre[0] - target.center.x).hypot(centre[1] - target.center.y) < 0.01, "detected at {centre:?}");
    assert!(nodes.iter().all(TaskNode::done), "the formation did not complete by {:.1} s", sim.now().as_secs_f64());
    let master = nodes[0].master().expect("a master");
    assert!(nodes.iter().all(|n| n.master() == Some(master)), "one master for everyone");
    assert_eq!(master, detector_id, "the first to see the target stood and won");
    let (formation, _) = plans.get(&nodes[0].term()).expect("the plan");
    for (i, &id) in ids.iter().enumerate() {
        let pose = sim.robot(swarm_protocols::RobotId(id)).expect("robot").world_from_base();
        let slot = formation.slots[formation.slot_of[i]];
        let error = (pose.x - slot.x).hypot(pose.y - slot.y);
        let heading = (pose.theta - slot.theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        eprintln!("robot {id}: {:.1} mm, {:.2}° from its slot at {:.1} s", error * 1e3, heading.to_degrees(), sim.now().as_secs_f64());
        assert!(error <= 0.02 && heading.abs().to_degrees() <= 2.0, "robot {id}: {error} m, {}°", heading.to_degrees());
    }
    assert_eq!(sim.robots().map(|r| r.contacts()).sum::<u64>(), 0, "no contact");
}
